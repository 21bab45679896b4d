//! Bayesian linear regression of the dynamics shared by the global and the weighted model
//! (thesis §3.1.1–§3.1.2).
//!
//! Regression input `x = [y; u; 1]` (length `p = 3D + 1`), target `ẏ` (length `n = 2D`), one
//! regression per output row, parameters `θ = [A B c]` (`n × p`) so that `ẏ ≈ θ x`. Each row
//! `r` has a Gaussian prior `N(μ_r, σ_r² I)`:
//!
//! * rows of `q̇_i` (even rows `2i`): `μ_r = e_{q̇_i}` (a 1 in column `2i + 1`, the column of
//!   `q̇_i` in `x`), `σ_r² = qdot_prior_var`, because `d/dt q_i = q̇_i` is known kinematics;
//! * rows of `q̈_i` (odd rows `2i + 1`): `μ_r = 0`, `σ_r² = prior_var` (uninformative).
//!
//! The weighted MAP estimate is `θ_r = (σ_r⁻² I + ΦᵀWΦ)⁻¹ (ΦᵀW y_r + σ_r⁻² μ_r)`. All rows of
//! one group share the matrix, so one Cholesky factorisation per group serves the whole group.

use nalgebra::{DMatrix, SMatrix, SVD};
use serde::{Deserialize, Serialize};

use super::{LocalModel, ModelError, Samples};
use crate::scalar::Real;
use crate::system::{MAX_LINKS, MAX_STATE};

mod fixed;
pub(crate) use fixed::FixedNormalEquations;

/// Hyper-parameters of the learned models (thesis §3.1.2–§3.1.3).
///
/// There is no `Default`: the one source of default values is `configs/default.toml`
/// (`Config::embedded().model.regression()`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RegressionConfig {
    /// `K`: samples with positive weight in the weighted regression (more only where distances
    /// tie, see [`super::local`]); the bandwidth is the distance to the `(K+1)`-th nearest
    /// stored state. 0 acts as 1. Unused by the global model.
    pub neighbours: usize,
    /// Prior variance `σ²` of every parameter of a `q̇_i` row (around `e_{q̇_i}`).
    pub qdot_prior_var: f64,
    /// Prior variance `σ²` of every parameter of a `q̈_i` row (around 0).
    pub prior_var: f64,
    /// Relative cut-off of the pseudo-inverse: singular values of `B` at or below
    /// `pinv_rcond · σ_max` are dropped.
    pub pinv_rcond: f64,
    /// `0`: the thesis' prior mean `e_{q̇_i}` of a position row. `dt > 0`: the prior mean
    /// consistent with the forward-difference label `(q_{k+1} − q_k)/dt ≈ q̇_k + dt/2 · q̈_k`,
    /// `e_{q̇_i} + dt/2 · θ_{q̈_i}` with the MAP `q̈_i` row (solved first).
    pub position_prior_step: f64,
}

impl RegressionConfig {
    /// Both prior variances must be finite and `> 0` (a positive prior precision is what keeps
    /// the normal equations positive definite for any data).
    pub fn validate(&self) -> Result<(), ModelError> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if ok(self.qdot_prior_var) && ok(self.prior_var) { Ok(()) } else { Err(ModelError::NotPositiveDefinite) }
    }
}

/// Length `p = 3D + 1` of the regression input `x = [y; u; 1]`.
#[inline]
pub fn input_dim(dof: usize) -> usize {
    3 * dof + 1
}

/// `dof` must lie in `1..=MAX_LINKS` (the fixed capacity of [`LocalModel`]), else
/// `UnsupportedDof`.
pub fn check_dof(dof: usize) -> Result<(), ModelError> {
    if (1..=MAX_LINKS).contains(&dof) { Ok(()) } else { Err(ModelError::UnsupportedDof { dof, max: MAX_LINKS }) }
}

/// Checks every sample before any is used, so a failing `fit`/`absorb` changes nothing.
///
/// A non-empty buffer must have `samples.dof() == dof` (else `DimensionMismatch`); an empty
/// one is accepted whatever its `D`. `index` in `NonFiniteSample` is the position in
/// `samples`. A sample counts as non-finite also when its squared norm overflows, because its
/// outer product would poison `ΦᵀWΦ`.
pub fn check_samples(dof: usize, samples: &Samples) -> Result<(), ModelError> {
    if samples.is_empty() {
        return Ok(());
    }
    if samples.dof() != dof {
        return Err(ModelError::DimensionMismatch { got: samples.dof(), expected: dof });
    }
    for (index, s) in samples.iter().enumerate() {
        let sq = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>();
        if !(sq(s.y) + sq(s.u)).is_finite() || !sq(s.ydot).is_finite() {
            return Err(ModelError::NonFiniteSample { index });
        }
    }
    Ok(())
}

/// Writes `x = [y; u; 1]` into `x` (length `p`).
#[inline]
pub fn regression_input(y: &[f64], u: &[f64], x: &mut [f64]) {
    let n = y.len();
    x[..n].copy_from_slice(y);
    x[n..n + u.len()].copy_from_slice(u);
    x[n + u.len()] = 1.0;
}

/// The data part of the normal equations, `ΦᵀWΦ` (`p × p`) and `ΦᵀWY` (`p × n`).
///
/// These are sufficient statistics: adding samples never needs the earlier ones again.
#[derive(Clone, Debug, PartialEq)]
pub struct NormalEquations {
    dof: usize,
    /// `ΦᵀWΦ`; only the lower triangle (row ≥ column) is accumulated, which is all Cholesky
    /// reads.
    gram: DMatrix<f64>,
    /// `ΦᵀWY`, column `r` belongs to output row `r`.
    moment: DMatrix<f64>,
}

impl NormalEquations {
    /// Empty statistics (no data: the MAP estimate is the prior mean).
    pub fn new(dof: usize) -> Self {
        let p = input_dim(dof);
        Self { dof, gram: DMatrix::zeros(p, p), moment: DMatrix::zeros(p, 2 * dof) }
    }

    /// Adds one sample `x = [y; u; 1]` (length `p`), target `ẏ` (length `n`), weight `w ≥ 0`.
    #[inline]
    pub fn add(&mut self, x: &[f64], ydot: &[f64], w: f64) {
        let p = self.gram.nrows();
        let gram = self.gram.as_mut_slice();
        for j in 0..p {
            let wxj = w * x[j];
            let col = &mut gram[j * p..(j + 1) * p];
            for i in j..p {
                col[i] += wxj * x[i];
            }
        }
        let moment = self.moment.as_mut_slice();
        for (r, &t) in ydot.iter().enumerate() {
            let wt = w * t;
            let col = &mut moment[r * p..(r + 1) * p];
            for i in 0..p {
                col[i] += wt * x[i];
            }
        }
    }

    /// The MAP parameters `θ` (`n × p`), one factorisation per precision group, by
    /// `FixedNormalEquations::solve` at this `D` (the one algorithm; it replays nalgebra's
    /// Cholesky, so `θ` is what a nalgebra solve gives, bit for bit).
    ///
    /// Cholesky of `σ⁻² I + ΦᵀWΦ` cannot fail in exact arithmetic once the prior is valid; if
    /// rounding makes it fail anyway (statistics many orders above `σ⁻²`), the same system is
    /// solved by SVD. `NotPositiveDefinite` is returned for an invalid prior or when neither
    /// yields a finite `θ`; `UnsupportedDof` for `D` outside `1..=MAX_LINKS`.
    pub fn solve(&self, cfg: &RegressionConfig) -> Result<DMatrix<f64>, ModelError> {
        let (gram, moment) = (self.gram.as_slice(), self.moment.as_slice());
        macro_rules! fixed {
            ($($d:literal, $n:literal, $p:literal);*) => {
                match self.dof {
                    $($d => FixedNormalEquations::<$n, $p>::from_columns(gram, moment)
                        .solve::<$d>(cfg)
                        .map(|theta| DMatrix::from_column_slice($n, $p, theta.as_slice())),)*
                    dof => return Err(ModelError::UnsupportedDof { dof, max: MAX_LINKS }),
                }
            };
        }
        fixed!(1, 2, 4; 2, 4, 7; 3, 6, 10; 4, 8, 13; 5, 10, 16; 6, 12, 19; 7, 14, 22; 8, 16, 25)
            .ok_or(ModelError::NotPositiveDefinite)
    }
}

/// The fallback of a failed Cholesky factorisation: `m x = rhs` by SVD, `m` symmetric with
/// its lower triangle filled (`lam` is the prior precision, which sets the singular-value
/// cut-off). `None` when the SVD fails.
pub(crate) fn svd_solve(mut m: DMatrix<f64>, rhs: &DMatrix<f64>, lam: f64) -> Option<DMatrix<f64>> {
    m.fill_upper_triangle_with_lower_triangle();
    SVD::try_new(m, true, true, 5.0 * f64::EPSILON, SVD_MAX_ITER)
        .and_then(|svd| svd.solve(rhs, f64::EPSILON * lam).ok())
}

/// Iteration cap of nalgebra's SVD so that a pathological input cannot loop forever; small
/// matrices converge in a few dozen iterations.
const SVD_MAX_ITER: usize = 10_000;

/// Writes `B` (the `u` columns of `θ`) into `out.b` and `h = A y + c` into `out.h`; sets
/// `out.n`, `out.d`. Leaves `out.b_pinv` alone. `theta` is `θ` column-major (`n = y.len()`
/// rows, `p` columns: a `DMatrix`'s or `SMatrix`'s `as_slice()`).
///
/// A non-finite `h` (only possible when `A y` overflows) is replaced by 0.
pub fn fill_input_and_drift(theta: &[f64], y: &[f64], out: &mut LocalModel<f64>) {
    let n = y.len();
    let d = n / 2;
    let at = |r: usize, c: usize| theta[c * n + r];
    out.n = n;
    out.d = d;
    for i in 0..n {
        for j in 0..d {
            out.b[i * d + j] = at(i, n + j);
        }
        let mut h = at(i, n + d);
        for (k, &yk) in y.iter().enumerate() {
            h += at(i, k) * yk;
        }
        out.h[i] = h;
    }
    if out.h[..n].iter().any(|v| !v.is_finite()) {
        out.h[..n].fill(0.0);
    }
}

/// Robust pseudo-inverse `B⁺` (`d × n`, row-major, written to `out[..d * n]`) of `B`
/// (`n × d`, row-major), by SVD `B = U Σ Vᵀ`, `B⁺ = V Σ⁺ Uᵀ`.
///
/// * Singular values `σ_k ≤ rcond · σ_max` are dropped (truncated SVD), so a rank-deficient
///   or ill-conditioned `B` gives the pseudo-inverse of its well-conditioned part: the
///   controller does not push along directions the model barely controls. Its entries are
///   bounded by `1 / (rcond · σ_max)`.
/// * `rcond ≤ 0` or NaN keeps every `σ_k > 0`; `rcond ≥ 1` drops everything.
/// * `B` all zero, non-finite, an SVD that fails to converge, or a result that overflows give
///   `B⁺ = 0`: the model-based part of the control is then zero and only the PD backup acts.
///
/// The output is always finite.
pub fn robust_pinv(b: &[f64], n: usize, d: usize, rcond: f64, out: &mut [f64]) {
    let out = &mut out[..d * n];
    out.fill(0.0);
    let b = &b[..n * d];
    if b.iter().any(|v| !v.is_finite()) || b.iter().all(|&v| v == 0.0) {
        return;
    }
    // The shapes of the engine (`n = 2d`, d ≤ MAX_LINKS) on the stack, without allocating;
    // nalgebra's SVD runs the same operations for fixed and dynamic sizes (bit for bit, see
    // the test `fixed_size_pinv_equals_the_dynamic_one`).
    macro_rules! fixed {
        ($($dd:literal => $nn:literal),*) => {
            match (n, d) {
                $(($nn, $dd) => {
                    if let Some(svd) =
                        SVD::try_new(SMatrix::<f64, $nn, $dd>::from_row_slice(b), true, true, 5.0 * f64::EPSILON, SVD_MAX_ITER)
                        && let (Some(u), Some(v_t)) = (&svd.u, &svd.v_t)
                    {
                        accumulate_pinv(svd.singular_values.as_slice(), |i, k| u[(i, k)], |k, j| v_t[(k, j)], n, d, rcond, out);
                    }
                })*
                _ => pinv_dynamic(b, n, d, rcond, out),
            }
        };
    }
    fixed!(1 => 2, 2 => 4, 3 => 6, 4 => 8, 5 => 10, 6 => 12, 7 => 14, 8 => 16);
    if out.iter().any(|v| !v.is_finite()) {
        out.fill(0.0);
    }
}

/// [`robust_pinv`]'s SVD and accumulation for any shape, on the heap.
fn pinv_dynamic(b: &[f64], n: usize, d: usize, rcond: f64, out: &mut [f64]) {
    if let Some(svd) = SVD::try_new(DMatrix::from_row_slice(n, d, b), true, true, 5.0 * f64::EPSILON, SVD_MAX_ITER)
        && let (Some(u), Some(v_t)) = (&svd.u, &svd.v_t)
    {
        accumulate_pinv(svd.singular_values.as_slice(), |i, k| u[(i, k)], |k, j| v_t[(k, j)], n, d, rcond, out);
    }
}

/// `B⁺ = Σ_{σ_k > cut} v_k σ_k⁻¹ u_kᵀ` into `out` (`d × n` row-major, zeroed by the caller)
/// from the SVD factors (`u(i, k)`, `v_t(k, j)`, singular values `s`).
#[inline]
fn accumulate_pinv(
    s: &[f64],
    u: impl Fn(usize, usize) -> f64,
    v_t: impl Fn(usize, usize) -> f64,
    n: usize,
    d: usize,
    rcond: f64,
    out: &mut [f64],
) {
    let s_max = s.iter().fold(0.0f64, |a, &b| a.max(b));
    let cut = rcond.max(0.0) * s_max;
    for (k, &sk) in s.iter().enumerate() {
        if sk > cut && sk > 0.0 {
            let inv = 1.0 / sk;
            for j in 0..d {
                let vj = v_t(k, j) * inv;
                for i in 0..n {
                    out[j * n + i] += vj * u(i, k);
                }
            }
        }
    }
}

/// `B`, `B⁺` (robust, per [`robust_pinv`]) and `h` from `θ` (column-major, as in
/// [`fill_input_and_drift`]) at the state `y`.
pub fn fill_local_model(theta: &[f64], y: &[f64], rcond: f64, out: &mut LocalModel<f64>) {
    fill_input_and_drift(theta, y, out);
    robust_pinv(&out.b, out.n, out.d, rcond, &mut out.b_pinv);
    if out.b[..out.n * out.d].iter().any(|v| !v.is_finite()) {
        out.b.fill(0.0);
    }
}

/// Whether every entry of a query state is finite; a learned model answers a non-finite
/// state with the all-zero local model (the state itself stays non-finite, so the divergence
/// remains visible in the trajectory).
#[inline]
pub fn state_is_finite<T: Real>(y: &[T]) -> bool {
    y.iter().all(|v| v.to_f64().is_finite())
}

/// Converts an f64 local model to the engine scalar; a block (`B` with `B⁺`, or `h`) that
/// does not fit into `T` (overflows to ±∞ in f32) is replaced by zeros, so `out` is finite.
/// Only the leading entries are written, the ones a [`LocalModel`] of `src`'s shape means
/// (nothing reads the rest of the fixed-capacity arrays; zeroing them was a 2 KB `memset`
/// per query).
pub fn convert_local_model<T: Real>(src: &LocalModel<f64>, out: &mut LocalModel<T>) {
    let (n, d) = (src.n, src.d);
    out.n = n;
    out.d = d;
    let nd = n * d;
    let mut b_ok = true;
    for k in 0..nd {
        out.b[k] = T::of(src.b[k]);
        out.b_pinv[k] = T::of(src.b_pinv[k]);
        b_ok &= out.b[k].to_f64().is_finite() && out.b_pinv[k].to_f64().is_finite();
    }
    if !b_ok {
        out.b[..nd].fill(T::zero());
        out.b_pinv[..nd].fill(T::zero());
    }
    let mut h_ok = true;
    for k in 0..n {
        out.h[k] = T::of(src.h[k]);
        h_ok &= out.h[k].to_f64().is_finite();
    }
    if !h_ok {
        out.h[..n].fill(T::zero());
    }
    for k in 0..d {
        out.uncertainty[k] = T::of(src.uncertainty[k]);
    }
}

/// A query state as f64 on the stack (`y.len() ≤ MAX_STATE`).
#[inline]
pub fn state_to_f64<T: Real>(y: &[T]) -> [f64; MAX_STATE] {
    let mut out = [0.0; MAX_STATE];
    for (o, v) in out.iter_mut().zip(y) {
        *o = v.to_f64();
    }
    out
}

/// Hyper-parameters of the unit tests: `K` as given, `σ² = 1e-5` for the `q̇` rows and `1e3`
/// for the others, `rcond = 1e-4`.
#[cfg(test)]
pub(crate) fn test_config(neighbours: usize) -> RegressionConfig {
    RegressionConfig { neighbours, qdot_prior_var: 1e-5, prior_var: 1e3, pinv_rcond: 1e-4, position_prior_step: 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::TestRng;

    fn pinv_of(b: &[f64], n: usize, d: usize, rcond: f64) -> Vec<f64> {
        let mut out = vec![7.0; n * d];
        robust_pinv(b, n, d, rcond, &mut out);
        out
    }

    #[test]
    fn pinv_of_full_rank_b_is_a_left_inverse() {
        let (n, d) = (6, 3);
        let mut rng = TestRng::new(11);
        let b: Vec<f64> = (0..n * d).map(|_| rng.range(-1.0, 1.0)).collect();
        let p = pinv_of(&b, n, d, 1e-4);
        for a in 0..d {
            for c in 0..d {
                let s: f64 = (0..n).map(|i| p[a * n + i] * b[i * d + c]).sum();
                assert!((s - if a == c { 1.0 } else { 0.0 }).abs() < 1e-12, "B⁺B[{a}][{c}] = {s}");
            }
        }
        // Against nalgebra's own pseudo-inverse (no truncation needed here).
        let reference = DMatrix::from_row_slice(n, d, &b).pseudo_inverse(1e-14).unwrap();
        for j in 0..d {
            for i in 0..n {
                assert!((p[j * n + i] - reference[(j, i)]).abs() < 1e-12);
            }
        }
    }

    /// The fixed-size SVD path gives exactly the numbers of the dynamic one (nalgebra runs
    /// the same operations), on well- and ill-conditioned, rank-deficient and scaled `B`.
    #[test]
    fn fixed_size_pinv_equals_the_dynamic_one() {
        let mut rng = TestRng::new(17);
        for d in 1..=MAX_LINKS {
            let n = 2 * d;
            for trial in 0..300 {
                let mut b: Vec<f64> =
                    (0..n * d).map(|_| rng.range(-1.0, 1.0) * 10f64.powf(rng.range(-3.0, 3.0))).collect();
                if trial % 3 == 0 {
                    (0..n).for_each(|i| b[i * d] = 2.0 * b[i * d + d - 1]);
                }
                if trial % 5 == 0 {
                    (0..d).for_each(|j| b[j] = 0.0);
                }
                let (mut fixed, mut dynamic) = (vec![0.0; n * d], vec![0.0; n * d]);
                robust_pinv(&b, n, d, 1e-4, &mut fixed);
                pinv_dynamic(&b, n, d, 1e-4, &mut dynamic);
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&fixed), bits(&dynamic), "d = {d}, trial {trial}");
            }
        }
    }

    #[test]
    fn pinv_of_rank_deficient_b_is_finite_and_truncated() {
        // Rank 1: the second column is twice the first; plus a 1e-9 perturbation (below rcond).
        let (n, d) = (4, 2);
        let col = [0.3, -1.0, 0.7, 2.0];
        let mut b = vec![0.0; n * d];
        for i in 0..n {
            b[i * d] = col[i];
            b[i * d + 1] = 2.0 * col[i] + if i == 1 { 1e-9 } else { 0.0 };
        }
        let p = pinv_of(&b, n, d, 1e-4);
        assert!(p.iter().all(|v| v.is_finite()));
        // The truncated pseudo-inverse of a rank-1 matrix vcᵀ·w is w vᵀ/(|v|²|w|²): bounded.
        let norm_v2: f64 = col.iter().map(|c| c * c).sum();
        for j in 0..d {
            for i in 0..n {
                let expected = [1.0, 2.0][j] * col[i] / (norm_v2 * 5.0);
                assert!((p[j * n + i] - expected).abs() < 1e-8, "B⁺[{j}][{i}] = {}", p[j * n + i]);
            }
        }
        // Without truncation the 1e-9 direction would blow B⁺ up to ~1e9.
        let untruncated = pinv_of(&b, n, d, 0.0);
        assert!(untruncated.iter().fold(0.0f64, |m, v| m.max(v.abs())) > 1e6);
    }

    #[test]
    fn pinv_of_non_finite_or_zero_b_is_zero() {
        let (n, d) = (4, 2);
        let mut b = vec![1.0, 0.0, 0.0, 1.0, 0.5, 0.5, 0.0, 2.0];
        b[3] = f64::NAN;
        assert!(pinv_of(&b, n, d, 1e-4).iter().all(|&v| v == 0.0));
        b[3] = f64::INFINITY;
        assert!(pinv_of(&b, n, d, 1e-4).iter().all(|&v| v == 0.0));
        assert!(pinv_of(&[0.0; 8], n, d, 1e-4).iter().all(|&v| v == 0.0));
        // rcond ≥ 1 drops every singular value.
        assert!(pinv_of(&[1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0], n, d, 1.0).iter().all(|&v| v == 0.0));
    }

    /// Forward-difference labels of a position row are `q̇ + dt/2 · q̈`: the step-average prior
    /// centres the row there and recovers it, the velocity prior pins it near `q̇`.
    #[test]
    fn step_average_prior_recovers_the_forward_difference_position_row() {
        let (dt, a, b) = (0.01, -2.0, 3.0); // q̈ = a q + b u, one joint
        let mut rng = TestRng::new(9);
        let mut ne = NormalEquations::new(1);
        let mut x = [0.0; 4];
        for _ in 0..200 {
            let (q, qd, u) = (rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0));
            let qdd = a * q + b * u;
            regression_input(&[q, qd], &[u], &mut x);
            ne.add(&x, &[qd + 0.5 * dt * qdd, qdd], 1.0);
        }
        let solve = |step: f64| ne.solve(&RegressionConfig { position_prior_step: step, ..test_config(100) }).unwrap();
        let want = [0.5 * dt * a, 1.0, 0.5 * dt * b, 0.0];
        let err = |theta: &DMatrix<f64>| (0..4).map(|c| (theta[(0, c)] - want[c]).abs()).fold(0.0, f64::max);
        let (consistent, velocity) = (solve(dt), solve(0.0));
        assert!(err(&consistent) < 1e-6, "{consistent}");
        assert!(err(&velocity) > 10.0 * err(&consistent), "{velocity}");
    }

    #[test]
    fn map_solution_matches_explicit_formula() {
        // Weighted normal equations built sample by sample equal the closed form
        // θ_r = (σ_r⁻² I + ΦᵀWΦ)⁻¹ (ΦᵀW y_r + σ_r⁻² μ_r), with a tight prior on the q̇ rows.
        let dof = 2;
        let (n, p) = (2 * dof, input_dim(dof));
        let cfg = RegressionConfig { qdot_prior_var: 1e-2, ..test_config(100) };
        let mut rng = TestRng::new(5);
        let m = 40;
        let phi = DMatrix::from_fn(m, p, |_, j| if j == p - 1 { 1.0 } else { rng.range(-2.0, 2.0) });
        let targets = DMatrix::from_fn(m, n, |_, _| rng.range(-3.0, 3.0));
        let w: Vec<f64> = (0..m).map(|_| rng.uniform()).collect();
        let mut ne = NormalEquations::new(dof);
        for (k, &wk) in w.iter().enumerate() {
            let x: Vec<f64> = phi.row(k).iter().copied().collect();
            let t: Vec<f64> = targets.row(k).iter().copied().collect();
            ne.add(&x, &t, wk);
        }
        let theta = ne.solve(&cfg).unwrap();
        let wm = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(w));
        for r in 0..n {
            let var = if r % 2 == 0 { cfg.qdot_prior_var } else { cfg.prior_var };
            let mut mu = nalgebra::DVector::zeros(p);
            if r % 2 == 0 {
                mu[r + 1] = 1.0;
            }
            let a = DMatrix::identity(p, p) / var + phi.transpose() * &wm * &phi;
            let rhs = phi.transpose() * &wm * targets.column(r) + mu / var;
            let sol = a.lu().solve(&rhs).unwrap();
            for k in 0..p {
                assert!((theta[(r, k)] - sol[k]).abs() < 1e-10 * sol[k].abs().max(1.0), "θ[{r}][{k}]");
            }
        }
    }

    #[test]
    fn invalid_prior_is_rejected() {
        let ne = NormalEquations::new(1);
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let cfg = RegressionConfig { prior_var: bad, ..test_config(100) };
            assert_eq!(ne.solve(&cfg), Err(ModelError::NotPositiveDefinite));
        }
        // No data: θ is the prior mean.
        let theta = ne.solve(&test_config(100)).unwrap();
        assert_eq!(
            theta.as_slice(),
            DMatrix::from_row_slice(2, 4, &[0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).as_slice()
        );
    }

    #[test]
    fn sample_checks_report_the_offending_index() {
        let buffer = |rows: &[[f64; 5]]| {
            let mut s = Samples::new(1);
            rows.iter().for_each(|r| s.push(&r[..2], &r[2..3], &r[3..]));
            s
        };
        let good = [0.0, 1.0, 0.5, 1.0, 0.0];
        let mut nan = good;
        nan[4] = f64::NAN;
        let mut huge = good;
        huge[0] = 1e200;
        assert_eq!(check_samples(1, &buffer(&[good, good])), Ok(()));
        assert_eq!(check_samples(2, &buffer(&[good])), Err(ModelError::DimensionMismatch { got: 1, expected: 2 }));
        assert_eq!(check_samples(2, &Samples::new(1)), Ok(()), "an empty buffer has nothing to mismatch");
        assert_eq!(check_samples(1, &buffer(&[nan, good])), Err(ModelError::NonFiniteSample { index: 0 }));
        assert_eq!(check_samples(1, &buffer(&[good, huge])), Err(ModelError::NonFiniteSample { index: 1 }));
        assert_eq!(check_dof(0), Err(ModelError::UnsupportedDof { dof: 0, max: MAX_LINKS }));
        assert!(check_dof(MAX_LINKS + 1).is_err() && check_dof(MAX_LINKS).is_ok());
    }

    #[test]
    fn conversion_to_f32_never_yields_non_finite_entries() {
        let mut m = LocalModel::<f64>::new(1);
        m.b[1] = 1e-39;
        m.b_pinv[1] = 1e39; // overflows f32
        m.h[0] = 2.0;
        let mut out = LocalModel::<f32>::new(1);
        convert_local_model(&m, &mut out);
        assert!(out.b.iter().chain(&out.b_pinv).all(|&v| v == 0.0));
        assert_eq!(out.h[0], 2.0);
    }
}
