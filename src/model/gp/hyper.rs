//! Hyperparameters of the squared-exponential ARD kernel: the log marginal likelihood (LML)
//! with its analytic gradient, and its maximisation by L-BFGS (argmin) in bounded
//! log-parameters.
//!
//! Log-parameters `θ = [ln ℓ_1, …, ln ℓ_d, ln σ_f, ln σ_n]` (length `d + 2`), all in
//! standardised units (see [`super::Standardisation`]). With `C = K_f + σ_n² I`,
//! `α = C⁻¹ y` and `W = ααᵀ − C⁻¹` (Rasmussen & Williams 2006, eq. 5.8–5.9):
//!
//! * `LML = −½ yᵀα − Σ_a ln L_aa − (n/2) ln 2π` (`C = L Lᵀ`);
//! * `∂LML/∂ ln ℓ_j = Σ_{a>b} W_ab K_f,ab (x_aj − x_bj)²/ℓ_j²`;
//! * `∂LML/∂ ln σ_f = Σ_{a,b} W_ab K_f,ab`;
//! * `∂LML/∂ ln σ_n = σ_n² tr W`.
//!
//! The gradient needs `C⁻¹` in full (`n³` flops after the `n³/3` of the Cholesky factor), then
//! one `O(n² d)` pass over the pairs that recomputes `K_f` instead of storing it (the
//! exponentials cost less than another `n × n` matrix of memory traffic).
//!
//! **Box.** L-BFGS is unconstrained, so each log-parameter is the image of a free variable
//! `z` under a scaled logistic, `θ = lo + (hi − lo) / (1 + e^{−z})`: every point the optimiser
//! visits lies inside [`HyperBounds`], an interior optimum is unchanged, and a parameter that
//! runs to its bound only stops the search when its gradient (in `z`) vanishes there. The box
//! keeps `C` well conditioned (`σ_n ≥ 1e-3` of the target sd, `σ_f²/σ_n² ≤ 1e10`) and rules
//! out the degenerate optima of an unbounded search (`ℓ → 0`: interpolate noise; `ℓ, σ_f → ∞`
//! together: the kernel's polynomial limit). The simulated pendulum data is noise-free and
//! smooth, so its optimum does sit on the box: `σ_n` at its lower and `σ_f` at its upper end on
//! the double pendulum, for scikit-learn's L-BFGS-B on the same box too (same LML to 5e-8).

use std::cell::{Cell, RefCell};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use argmin::core::{CostFunction, Executor, Gradient, State};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::{Mat, Par};
use rand::Rng as _;
use serde::{Deserialize, Serialize};

use super::GpError;
use crate::rng::PhiloxRng;

/// Hyperparameters of one GP, in standardised units (inputs of unit sd, target of unit sd).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GpHyper {
    /// `ℓ_j > 0`, one per input dimension.
    pub length_scales: Vec<f64>,
    /// `σ_f > 0`: the kernel is `σ_f² exp(−½ Σ_j (x_j − x'_j)²/ℓ_j²)`.
    pub signal_sd: f64,
    /// `σ_n > 0`: `σ_n²` is added to the kernel's diagonal.
    pub noise_sd: f64,
}

impl GpHyper {
    /// The first start of every search: `ℓ_j = 1` (the inputs' sd), `σ_f = 1` (the target's
    /// sd), `σ_n = 0.1` (a tenth of the target's sd).
    pub fn default_start(dim: usize) -> Self {
        Self { length_scales: vec![1.0; dim], signal_sd: 1.0, noise_sd: 0.1 }
    }

    /// Input dimension `d`.
    pub fn dim(&self) -> usize {
        self.length_scales.len()
    }

    /// `θ = [ln ℓ_1, …, ln ℓ_d, ln σ_f, ln σ_n]`.
    pub fn to_log(&self) -> Vec<f64> {
        let mut theta: Vec<f64> = self.length_scales.iter().map(|l| l.ln()).collect();
        theta.push(self.signal_sd.ln());
        theta.push(self.noise_sd.ln());
        theta
    }

    /// Inverse of [`to_log`](Self::to_log); `theta.len() = d + 2 ≥ 2`.
    pub fn from_log(theta: &[f64]) -> Self {
        let d = theta.len() - 2;
        Self {
            length_scales: theta[..d].iter().map(|t| t.exp()).collect(),
            signal_sd: theta[d].exp(),
            noise_sd: theta[d + 1].exp(),
        }
    }
}

/// The box of the hyperparameter search, `[lo, hi]` per kind, standardised units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HyperBounds {
    /// `ℓ_j` (every input); the inputs have unit sd.
    pub length_scale: [f64; 2],
    /// `σ_f`; the target has unit sd.
    pub signal_sd: [f64; 2],
    /// `σ_n`; its lower end bounds the condition number of `C` by `n σ_f²/σ_n²`.
    pub noise_sd: [f64; 2],
}

impl Default for HyperBounds {
    /// `ℓ ∈ [1e-2, 1e3]` (from far below the sample spacing to "irrelevant input"),
    /// `σ_f ∈ [1e-2, 1e2]`, `σ_n ∈ [1e-3, 1e1]`.
    fn default() -> Self {
        Self { length_scale: [1e-2, 1e3], signal_sd: [1e-2, 1e2], noise_sd: [1e-3, 1e1] }
    }
}

impl HyperBounds {
    /// Each `[lo, hi]` must be finite with `0 < lo < hi`.
    pub fn validate(&self) -> Result<(), GpError> {
        let ok = |b: [f64; 2]| b[0].is_finite() && b[1].is_finite() && 0.0 < b[0] && b[0] < b[1];
        for (field, b) in [
            ("bounds.length_scale", self.length_scale),
            ("bounds.signal_sd", self.signal_sd),
            ("bounds.noise_sd", self.noise_sd),
        ] {
            if !ok(b) {
                return Err(GpError::InvalidConfig { field, reason: "needs finite 0 < lo < hi" });
            }
        }
        Ok(())
    }

    /// `(lo, hi)` of the log-parameters, `d + 2` each.
    fn log_box(&self, dim: usize) -> (Vec<f64>, Vec<f64>) {
        let mut lo = vec![self.length_scale[0].ln(); dim];
        let mut hi = vec![self.length_scale[1].ln(); dim];
        lo.extend([self.signal_sd[0].ln(), self.noise_sd[0].ln()]);
        hi.extend([self.signal_sd[1].ln(), self.noise_sd[1].ln()]);
        (lo, hi)
    }
}

/// The result of one search (or the best of several).
#[derive(Clone, Debug, PartialEq)]
pub struct HyperFit {
    pub hyper: GpHyper,
    /// LML at `hyper` of the data searched on (nats).
    pub lml: f64,
    /// L-BFGS iterations.
    pub iterations: u64,
    /// LML evaluations (each one Cholesky factor and one inverse).
    pub evaluations: usize,
    /// Why the (best) search stopped, argmin's words.
    pub stop: String,
}

/// `z_aj = x_aj / ℓ_j` (n × d row-major).
fn scale_inputs(x: &[f64], ell: &[f64]) -> Vec<f64> {
    let d = ell.len();
    let inv: Vec<f64> = ell.iter().map(|l| 1.0 / l).collect();
    let mut z = x.to_vec();
    for row in z.chunks_exact_mut(d) {
        for (v, w) in row.iter_mut().zip(&inv) {
            *v *= w;
        }
    }
    z
}

/// `exp(−½ ‖z_a − z_b‖²)` for rows of length `d`.
#[inline]
pub(super) fn unit_kernel(za: &[f64], zb: &[f64]) -> f64 {
    let r: f64 = za.iter().zip(zb).map(|(a, b)| (a - b) * (a - b)).sum();
    (-0.5 * r).exp()
}

/// Cholesky factor of `C = σ_f² exp(−½‖z_a − z_b‖²) + σ_n² I` in place (lower triangle).
pub(super) fn factor_covariance(z: &[f64], dim: usize, sf2: f64, sn2: f64) -> Result<Mat<f64>, GpError> {
    let n = z.len() / dim;
    let mut c = Mat::<f64>::zeros(n, n);
    for b in 0..n {
        let zb = &z[b * dim..(b + 1) * dim];
        let col = c.col_as_slice_mut(b);
        col[b] = sf2 + sn2;
        for (a, za) in z.chunks_exact(dim).enumerate().skip(b + 1) {
            col[a] = sf2 * unit_kernel(za, zb);
        }
    }
    let params = Default::default();
    let mut buf = MemBuffer::new(llt::factor::cholesky_in_place_scratch::<f64>(n, Par::Seq, params));
    llt::factor::cholesky_in_place(c.as_mut(), Default::default(), Par::Seq, MemStack::new(&mut buf), params)
        .map_err(|_| GpError::NotPositiveDefinite { signal_sd: sf2.sqrt(), noise_sd: sn2.sqrt() })?;
    Ok(c)
}

/// `C⁻¹ y` from the factor `L`.
pub(super) fn solve(l: &Mat<f64>, y: &[f64]) -> Vec<f64> {
    let mut rhs = Mat::<f64>::from_fn(y.len(), 1, |a, _| y[a]);
    let mut buf = MemBuffer::new(llt::solve::solve_in_place_scratch::<f64>(y.len(), 1, Par::Seq));
    llt::solve::solve_in_place(l.as_ref(), rhs.as_mut(), Par::Seq, MemStack::new(&mut buf));
    rhs.col_as_slice(0).to_vec()
}

/// `−½ yᵀα − Σ ln L_aa − (n/2) ln 2π`.
pub(super) fn lml_from_factor(l: &Mat<f64>, y: &[f64], alpha: &[f64]) -> f64 {
    let n = y.len();
    let fit: f64 = y.iter().zip(alpha).map(|(a, b)| a * b).sum();
    let half_logdet: f64 = (0..n).map(|a| l[(a, a)].ln()).sum();
    -0.5 * fit - half_logdet - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln()
}

/// LML of standardised inputs `x` (n × d row-major) and targets `y` (n) at the
/// log-parameters `theta` (d + 2), and, if `gradient`, its gradient in `theta` (else empty).
///
/// Errors: `NotPositiveDefinite` if `C` does not factor (only outside a sane box).
pub fn log_marginal_likelihood(
    x: &[f64],
    y: &[f64],
    theta: &[f64],
    gradient: bool,
) -> Result<(f64, Vec<f64>), GpError> {
    let (n, d) = (y.len(), theta.len() - 2);
    let ell: Vec<f64> = theta[..d].iter().map(|t| t.exp()).collect();
    let (sf2, sn2) = ((2.0 * theta[d]).exp(), (2.0 * theta[d + 1]).exp());
    let z = scale_inputs(x, &ell);
    let l = factor_covariance(&z, d, sf2, sn2)?;
    let alpha = solve(&l, y);
    let lml = lml_from_factor(&l, y, &alpha);
    if !gradient {
        return Ok((lml, Vec::new()));
    }
    let mut cinv = Mat::<f64>::zeros(n, n);
    let mut buf = MemBuffer::new(llt::inverse::inverse_scratch::<f64>(n, Par::Seq));
    llt::inverse::inverse(cinv.as_mut(), l.as_ref(), Par::Seq, MemStack::new(&mut buf));
    drop(l);
    // One pass over the lower triangle of W = ααᵀ − C⁻¹ (only that triangle of C⁻¹ is written).
    let (mut g_len, mut s) = (vec![0.0; d], vec![0.0; d]);
    let (mut g_sf, mut trace_w) = (0.0, 0.0);
    for b in 0..n {
        let (col, zb, ab) = (cinv.col_as_slice(b), &z[b * d..(b + 1) * d], alpha[b]);
        let w_bb = ab * ab - col[b];
        trace_w += w_bb;
        g_sf += w_bb * sf2;
        for (a, za) in z.chunks_exact(d).enumerate().skip(b + 1) {
            let mut r = 0.0;
            for ((sj, &p), &q) in s.iter_mut().zip(za).zip(zb) {
                *sj = (p - q) * (p - q);
                r += *sj;
            }
            let wk = (alpha[a] * ab - col[a]) * sf2 * (-0.5 * r).exp();
            g_sf += 2.0 * wk;
            for (g, sj) in g_len.iter_mut().zip(&s) {
                *g += wk * sj;
            }
        }
    }
    g_len.extend([g_sf, sn2 * trace_w]);
    Ok((lml, g_len))
}

/// `−LML / n` as a function of the free variables `z` of the logistic map onto the box, with
/// a one-entry cache: the line search asks for the cost and then the gradient at one point,
/// and both come from the same factorisation.
///
/// The box and the counter are borrowed: argmin does not hand the problem back when a line
/// search fails.
struct NegLml<'a> {
    x: &'a [f64],
    y: &'a [f64],
    lo: &'a [f64],
    hi: &'a [f64],
    cache: RefCell<Option<Evaluated>>,
    evaluations: &'a Cell<usize>,
    /// The watched search this start belongs to, with its joint.
    watch: Option<(&'a Tracker<'a>, usize)>,
}

/// `(z, cost, ∇cost)` of the last evaluation.
type Evaluated = (Vec<f64>, f64, Vec<f64>);

fn logistic(z: f64) -> f64 {
    1.0 / (1.0 + (-z).exp())
}

/// `θ = lo + (hi − lo) logistic(z)`.
fn to_box(z: &[f64], lo: &[f64], hi: &[f64]) -> Vec<f64> {
    z.iter().zip(lo.iter().zip(hi)).map(|(&z, (&lo, &hi))| lo + (hi - lo) * logistic(z)).collect()
}

/// `z` of `theta`, kept 1e-6 of the box's width inside it so the map is invertible.
fn from_box(theta: &[f64], lo: &[f64], hi: &[f64]) -> Vec<f64> {
    theta
        .iter()
        .zip(lo.iter().zip(hi))
        .map(|(&t, (&lo, &hi))| {
            let u = ((t - lo) / (hi - lo)).clamp(1e-6, 1.0 - 1e-6);
            (u / (1.0 - u)).ln()
        })
        .collect()
}

impl NegLml<'_> {
    fn eval(&self, z: &[f64]) -> Result<(f64, Vec<f64>), GpError> {
        if let Some((at, cost, grad)) = self.cache.borrow().as_ref()
            && at.as_slice() == z
        {
            return Ok((*cost, grad.clone()));
        }
        if let Some((tracker, _)) = self.watch {
            tracker.check()?;
        }
        let theta = to_box(z, self.lo, self.hi);
        let (lml, g) = log_marginal_likelihood(self.x, self.y, &theta, true)?;
        self.evaluations.set(self.evaluations.get() + 1);
        if let Some((tracker, joint)) = self.watch {
            tracker.evaluated(joint, lml);
        }
        let n = self.y.len() as f64;
        let grad: Vec<f64> = g
            .iter()
            .zip(z)
            .zip(self.lo.iter().zip(self.hi))
            .map(|((&gp, &zp), (&lo, &hi))| {
                let s = logistic(zp);
                -gp / n * (hi - lo) * s * (1.0 - s)
            })
            .collect();
        let cost = -lml / n;
        *self.cache.borrow_mut() = Some((z.to_vec(), cost, grad.clone()));
        Ok((cost, grad))
    }
}

impl CostFunction for NegLml<'_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, z: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        Ok(self.eval(z)?.0)
    }
}

impl Gradient for NegLml<'_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;

    fn gradient(&self, z: &Vec<f64>) -> Result<Vec<f64>, argmin::core::Error> {
        Ok(self.eval(z)?.1)
    }
}

/// L-BFGS memory (scipy's default).
const LBFGS_MEMORY: usize = 10;
/// Stop when `‖∇(−LML/n)‖ < 1e-6` in `z`, or when `−LML/n` (O(1)–O(10)) changes by less than
/// 1e-8 in an iteration: about scipy's `factr = 1e7` (relative change 2.2e-9), sklearn's
/// default. A hyperparameter running to its bound (`σ_n` on noise-free simulated data) only
/// creeps there through the saturating logistic; a tighter cost tolerance spent 3-10× the
/// evaluations for the last 1e-8 of relative LML (1500 pendulum samples).
const TOL_GRAD: f64 = 1e-6;
const TOL_COST: f64 = 1e-8;
/// Moré–Thuente's sufficient-decrease and curvature constants and its relative interval width,
/// as scipy's L-BFGS-B calls it (`dcsrch` with ftol 1e-3, gtol 0.9, xtol 0.1). argmin's default
/// width 1e-10 lets one line search spend tens of evaluations near the optimum, where the LML
/// is flat to rounding.
const LINE_SEARCH_C: [f64; 2] = [1e-3, 0.9];
const LINE_SEARCH_WIDTH: f64 = 0.1;

/// One L-BFGS search from `start` (clamped into the box) of the LML of standardised inputs
/// `x` (n × d row-major) and targets `y` (n), at most `max_iters` iterations.
///
/// A trial point whose `C` does not factor ends the search at the best point so far;
/// `NotPositiveDefinite` only if the start itself does not factor.
pub fn search_from(
    x: &[f64],
    y: &[f64],
    bounds: &HyperBounds,
    start: &GpHyper,
    max_iters: u64,
) -> Result<HyperFit, GpError> {
    search_watched(x, y, bounds, start, max_iters, None)
}

/// [`search_from`], reporting each evaluation to `watch` (the search's tracker and this
/// start's joint) and ending with `Cancelled` as soon as it asks.
pub(super) fn search_watched(
    x: &[f64],
    y: &[f64],
    bounds: &HyperBounds,
    start: &GpHyper,
    max_iters: u64,
    watch: Option<(&Tracker<'_>, usize)>,
) -> Result<HyperFit, GpError> {
    let (lo, hi) = bounds.log_box(start.dim());
    let evaluations = Cell::new(0);
    let problem = NegLml { x, y, lo: &lo, hi: &hi, cache: RefCell::new(None), evaluations: &evaluations, watch };
    let z0 = from_box(&start.to_log(), &lo, &hi);
    let optimiser_error = |e: argmin::core::Error| match e.downcast::<GpError>() {
        Ok(gp) => gp,
        Err(e) => GpError::Optimiser(e.to_string()),
    };
    let solver = MoreThuenteLineSearch::new()
        .with_c(LINE_SEARCH_C[0], LINE_SEARCH_C[1])
        .and_then(|ls| ls.with_width_tolerance(LINE_SEARCH_WIDTH))
        .and_then(|ls| LBFGS::new(ls, LBFGS_MEMORY).with_tolerance_grad(TOL_GRAD))
        .and_then(|s| s.with_tolerance_cost(TOL_COST))
        .map_err(optimiser_error)?;
    let result = Executor::new(problem, solver)
        .configure(|state| state.param(z0).max_iters(max_iters))
        .timer(false)
        .run()
        .map_err(optimiser_error);
    // The line search takes a failed evaluation for a bad trial point and ends the search at
    // the best point so far: a stop is known by the tracker, not by argmin's result.
    if watch.is_some_and(|(tracker, _)| tracker.stopped()) {
        return Err(GpError::Cancelled);
    }
    let result = result?;
    let state = result.state();
    let best = state.get_best_param().ok_or_else(|| GpError::Optimiser("no best point".into()))?;
    Ok(HyperFit {
        hyper: GpHyper::from_log(&to_box(best, &lo, &hi)),
        lml: -state.get_best_cost() * y.len() as f64,
        iterations: state.get_iter(),
        evaluations: evaluations.get(),
        stop: state.get_termination_reason().map_or_else(|| "running".into(), |r| r.text().to_string()),
    })
}

/// Where random restarts start: log-uniform in `ℓ ∈ [0.25, 8]`, `σ_f ∈ [0.3, 3]`,
/// `σ_n ∈ [0.01, 0.3]`, an inner part of the default box. Starting from anywhere in the full
/// box (scikit-learn's rule) wastes restarts on flat corners (all `ℓ` at 1e-2: `K_f ≈ σ_f² I`).
const START_BOX: [[f64; 2]; 3] = [[0.25, 8.0], [0.3, 3.0], [0.01, 0.3]];

/// The starts of a search: [`GpHyper::default_start`], then `restarts` draws from
/// `START_BOX` (clamped into `bounds`), in the order drawn from `rng`.
pub fn draw_starts(dim: usize, restarts: usize, bounds: &HyperBounds, rng: &mut PhiloxRng) -> Vec<GpHyper> {
    let mut draw = |b: [f64; 2], limit: [f64; 2]| {
        let v = rng.random_range(b[0].ln()..b[1].ln()).exp();
        v.clamp(limit[0], limit[1])
    };
    let mut starts = vec![GpHyper::default_start(dim)];
    for _ in 0..restarts {
        let length_scales = (0..dim).map(|_| draw(START_BOX[0], bounds.length_scale)).collect();
        let signal_sd = draw(START_BOX[1], bounds.signal_sd);
        let noise_sd = draw(START_BOX[2], bounds.noise_sd);
        starts.push(GpHyper { length_scales, signal_sd, noise_sd });
    }
    starts
}

/// The best of several searches (highest LML; the first on ties), or the first error if every
/// search failed; `Cancelled` if any search was (a stopped search is not a result).
/// `evaluations` and `iterations` are summed over all searches.
pub fn best_of(fits: Vec<Result<HyperFit, GpError>>) -> Result<HyperFit, GpError> {
    if fits.iter().any(|f| f.as_ref().err() == Some(&GpError::Cancelled)) {
        return Err(GpError::Cancelled);
    }
    let (mut best, mut first_err, mut evaluations, mut iterations) = (None::<HyperFit>, None, 0, 0);
    for fit in fits {
        match fit {
            Ok(f) => {
                evaluations += f.evaluations;
                iterations += f.iterations;
                if best.as_ref().is_none_or(|b| f.lml > b.lml) {
                    best = Some(f);
                }
            }
            Err(e) => {
                first_err.get_or_insert(e);
            }
        }
    }
    match best {
        Some(b) => Ok(HyperFit { evaluations, iterations, ..b }),
        None => Err(first_err.unwrap_or(GpError::Optimiser("no start".into()))),
    }
}

/// Watches a hyperparameter search from outside
/// ([`GpInverseDynamics::fit_watched`](super::GpInverseDynamics::fit_watched)): told how far it
/// has come, asked whether to stop. Called from the search's worker threads, hence `Sync`;
/// it sees the search but never changes its result.
pub trait SearchWatch: Sync {
    /// The search so far: after every LML evaluation and every finished start.
    fn report(&self, _progress: &SearchProgress) {}
    /// Whether to stop; asked before every LML evaluation (each a Cholesky factor and an
    /// inverse, 0.05–1 s), so the search ends with [`GpError::Cancelled`] within about one.
    fn cancelled(&self) -> bool {
        false
    }
}

/// No watch.
pub struct Unwatched;
impl SearchWatch for Unwatched {}

/// How far a search of every joint has come.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SearchProgress {
    /// Starts (one L-BFGS run of one joint from one start) finished.
    pub starts_done: u64,
    /// Starts in all: joints × (1 + restarts).
    pub starts: u64,
    /// LML evaluations so far, over every start.
    pub evaluations: u64,
    /// Per joint, the highest LML evaluated so far (nats, on its hyperparameter subset);
    /// `None` before its first evaluation.
    pub best_lml: Vec<Option<f64>>,
}

/// One watched search's shared state: the watch and the progress its starts update (under a
/// lock: an evaluation takes far longer than the lock is held).
pub(super) struct Tracker<'a> {
    watch: &'a dyn SearchWatch,
    progress: Mutex<SearchProgress>,
    /// Whether the watch asked to stop (then every start ends with `Cancelled`).
    stopped: AtomicBool,
}

impl<'a> Tracker<'a> {
    pub(super) fn new(watch: &'a dyn SearchWatch, joints: usize, starts: usize) -> Self {
        let progress = SearchProgress { starts: starts as u64, best_lml: vec![None; joints], ..Default::default() };
        Self { watch, progress: Mutex::new(progress), stopped: AtomicBool::new(false) }
    }

    /// `Cancelled` once the watch asks to stop.
    fn check(&self) -> Result<(), GpError> {
        if self.stopped() || self.watch.cancelled() {
            self.stopped.store(true, Ordering::Relaxed);
            return Err(GpError::Cancelled);
        }
        Ok(())
    }

    fn stopped(&self) -> bool {
        self.stopped.load(Ordering::Relaxed)
    }

    fn update(&self, change: impl FnOnce(&mut SearchProgress)) {
        let mut p = self.progress.lock().unwrap_or_else(|e| e.into_inner());
        change(&mut p);
        self.watch.report(&p);
    }

    fn evaluated(&self, joint: usize, lml: f64) {
        self.update(|p| {
            p.evaluations += 1;
            let best = &mut p.best_lml[joint];
            if lml.is_finite() && best.is_none_or(|b| lml > b) {
                *best = Some(lml);
            }
        });
    }

    /// One start finished (with a result or an error).
    pub(super) fn finished(&self) {
        self.update(|p| p.starts_done += 1);
    }
}
