//! Locally weighted linear regression over a kd-tree of states (thesis §3.1.3).
//!
//! At a query state `y` the `K = neighbours` nearest stored states (Euclidean distance in `y`
//! only, not `u`) get tricube weights `w = (1 − |d|³)³`, `|d| = dist / bandwidth`, and the
//! weighted MAP regression of [`super::regression`] gives a local `θ(y) = [A B c]`.
//!
//! Bandwidth: the distance of the first stored sample farther than the `K`-th nearest. With
//! distinct distances this is the `(K+1)`-th nearest, which gets weight 0, so exactly `K`
//! samples carry weight. With ties the rule keeps the neighbourhood independent of the order
//! in which ties are listed: every sample tied with the `K`-th has positive weight, and in
//! particular `K+1` or more samples coincident with `y` (distance 0, where "the `(K+1)`-th
//! distance" would be a zero bandwidth) all get weight 1. If no stored sample is farther than
//! the `K`-th (all equidistant) every sample gets weight 1.
//!
//! # Search
//!
//! The states live in static kd-trees (private submodule `tree`, tight bounding boxes, no
//! bucket limits: repeated states and constant coordinates need no special care) that give
//! exactly the `m` smallest `(distance², index)` pairs, `m = K + 2` unless ties ask for
//! more (see [`WeightedModel::neighbour_weights`]). They are sorted by `(distance, index)`
//! and the regression's sums run in that order, so the answer is a function of the stored
//! samples alone: not of how they are distributed over trees, nor of the search's
//! shortcuts (below), nor of the thread.
//!
//! # Online learning
//!
//! [`WeightedModel::absorb`] keeps two trees: *main* over the samples of the last full
//! build and *recent* over the ones added since, rebuilt at every absorb. When the recent
//! samples exceed `max(256, main / 8)` the main tree is rebuilt over all samples and recent
//! starts empty. Cost: a tree over `b` points builds in `O(b log b)`; a main rebuild over
//! `n` samples comes after more than `n / 9` new ones (a ninth of what it is built over),
//! so it costs `O(9 log n)` amortised per absorbed sample, and the recent rebuild
//! `O(b log b)` per absorb with `b ≤ max(256, n / 8)`. (The default online runs, 300
//! samples an absorb, spend about 1 % of their time building trees.) A query searches both trees into one candidate set (the main
//! tree first, so the recent one is pruned by an already tight bound).
//!
//! # Per query: no allocation, little branching
//!
//! The candidates live in a per-thread scratch (`thread_local`, reused by every rayon
//! worker across queries); the normal equations, their Cholesky solve and the SVD of `B`
//! are fixed-size and on the stack (`regression::FixedNormalEquations`,
//! [`super::regression::robust_pinv`]). The state dimension is a const parameter of both, so
//! the model holds one variant per supported `D`. The scratch also remembers the last
//! queries of its thread (two per rollout of a lane block): a rollout queries at `y_k`, at
//! its shadow, then at `y_{k+1}`, so their neighbourhood radii bound the next search by the
//! triangle inequality, which then visits little beyond the answer. A bound that turns out too tight (fewer than `m`
//! samples within it) only makes the search run again without one.

use std::cell::RefCell;

use nalgebra::{DMatrix, SMatrix};

use super::regression::{
    FixedNormalEquations, RegressionConfig, check_dof, check_samples, convert_local_model, fill_local_model, input_dim,
    regression_input, state_is_finite, state_to_f64,
};
use super::{DynamicsModel, LocalModel, ModelError, Samples};
use crate::scalar::Real;
use crate::system::{MAX_LINKS, MAX_STATE};
use tree::{Best, KdTree, to_array};

mod tree;

/// Fewest recent samples that trigger a rebuild of the main tree.
const REBUILD_MIN: usize = 256;

thread_local! {
    /// This thread's query scratch, kept between queries so that its storage is allocated
    /// once per thread.
    static SCRATCH: RefCell<(Scratch, LocalModel<f64>)> = RefCell::new((Scratch::default(), LocalModel::new(1)));
}

/// Queries a thread remembers: two per rollout (its state and its shadow's) of the
/// [`LANES`](crate::scalar::LANES) rollouts the lane engine steps in turn.
const RECENT: usize = 2 * crate::scalar::LANES;

/// Per-thread state of the queries: the search's candidates and the last [`RECENT`]
/// queries, whose neighbourhood radii bound the next search (see the module doc). The bound
/// only saves work: answers never depend on this state.
#[derive(Debug, Default)]
struct Scratch {
    best: Best,
    recent: [Recent; RECENT],
    next: usize,
}

/// A past query: the model (address and size), `m`, the state and the distance of its
/// `m`-th nearest sample.
#[derive(Clone, Copy, Debug, Default)]
struct Recent {
    /// The model's address: a key for guesses only (an address reused after a drop gives
    /// a useless but harmless bound).
    model: usize,
    samples: usize,
    m: usize,
    y: [f64; MAX_STATE],
    radius: f64,
}

impl Scratch {
    /// A bound on the squared distance of the `m`-th nearest sample to `y` by the triangle
    /// inequality from a recent query of the same model within half its radius (`+∞`
    /// without one: a looser bound would cost more than the search's own first bound). The
    /// 1e-9 margin covers rounding; should it not, the search is repeated (see above).
    fn bound(&self, model: &WeightedModel, m: usize, y: &[f64]) -> f64 {
        let key = model as *const WeightedModel as usize;
        self.recent
            .iter()
            .filter(|r| r.model == key && r.samples == model.sample_count() && r.m == m)
            .map(|r| (r.radius, distance(&r.y[..y.len()], y)))
            .filter(|&(radius, gap)| gap <= 0.5 * radius)
            .map(|(radius, gap)| {
                let reach = (radius + gap) * (1.0 + 1e-9);
                reach * reach
            })
            .fold(f64::INFINITY, f64::min)
    }

    fn remember(&mut self, model: &WeightedModel, m: usize, y: &[f64], radius: f64) {
        let mut r = Recent {
            model: model as *const WeightedModel as usize,
            samples: model.sample_count(),
            m,
            radius,
            ..Recent::default()
        };
        r.y[..y.len()].copy_from_slice(y);
        self.recent[self.next] = r;
        self.next = (self.next + 1) % self.recent.len();
    }
}

/// The kd-tree weighted learned model.
#[derive(Debug)]
pub struct WeightedModel {
    dof: usize,
    cfg: RegressionConfig,
    /// Regression inputs `x = [y; u; 1]`, `p` per sample; `y` is the first `2D`.
    xs: Vec<f64>,
    /// Targets `ẏ`, `2D` per sample.
    ydots: Vec<f64>,
    index: Index,
    /// The median local residual sd of each joint's `q̈` over the demonstrations' own states
    /// (at most [`REFERENCE_QUERIES`] of them): the scale of [`LocalModel::uncertainty`].
    reference_sd: [f64; MAX_LINKS],
}

/// Most training states queried for [`WeightedModel`]'s reference residual (evenly spaced).
const REFERENCE_QUERIES: usize = 512;

/// The trees of one state dimension `N`.
#[derive(Debug, Default)]
struct Trees<const N: usize> {
    /// Samples `0..main.len()`.
    main: KdTree<N>,
    /// Samples `main.len()..`: added since the last build of `main`.
    recent: KdTree<N>,
}

/// The trees, one variant per supported `D` (`N = 2D` is a const parameter of the tree).
#[derive(Debug)]
enum Index {
    D1(Trees<2>),
    D2(Trees<4>),
    D3(Trees<6>),
    D4(Trees<8>),
    D5(Trees<10>),
    D6(Trees<12>),
    D7(Trees<14>),
    D8(Trees<16>),
}

/// `match` on an [`Index`] with the variant's trees bound to `$t` and `D`, `N = 2D`,
/// `P = 3D + 1` as consts named by the caller.
macro_rules! dispatch {
    ($index:expr, |$t:ident, $d:ident, $n:ident, $p:ident| $body:expr) => {
        match $index {
            Index::D1($t) => dispatch!(@arm 1, 2, 4, $d, $n, $p, $body),
            Index::D2($t) => dispatch!(@arm 2, 4, 7, $d, $n, $p, $body),
            Index::D3($t) => dispatch!(@arm 3, 6, 10, $d, $n, $p, $body),
            Index::D4($t) => dispatch!(@arm 4, 8, 13, $d, $n, $p, $body),
            Index::D5($t) => dispatch!(@arm 5, 10, 16, $d, $n, $p, $body),
            Index::D6($t) => dispatch!(@arm 6, 12, 19, $d, $n, $p, $body),
            Index::D7($t) => dispatch!(@arm 7, 14, 22, $d, $n, $p, $body),
            Index::D8($t) => dispatch!(@arm 8, 16, 25, $d, $n, $p, $body),
        }
    };
    (@arm $dv:literal, $nv:literal, $pv:literal, $d:ident, $n:ident, $p:ident, $body:expr) => {{
        #[allow(dead_code)]
        const $d: usize = $dv;
        #[allow(dead_code)]
        const $n: usize = $nv;
        #[allow(dead_code)]
        const $p: usize = $pv;
        $body
    }};
}

impl Index {
    /// Empty trees for `dof` (`None` outside `1..=MAX_LINKS`).
    fn new(dof: usize) -> Option<Self> {
        Some(match dof {
            1 => Index::D1(Trees::default()),
            2 => Index::D2(Trees::default()),
            3 => Index::D3(Trees::default()),
            4 => Index::D4(Trees::default()),
            5 => Index::D5(Trees::default()),
            6 => Index::D6(Trees::default()),
            7 => Index::D7(Trees::default()),
            8 => Index::D8(Trees::default()),
            _ => return None,
        })
    }
}

impl WeightedModel {
    /// Stores `samples` in the tree. `cfg.neighbours = 0` is treated as 1.
    ///
    /// Errors: `dof` outside `1..=MAX_LINKS` (see [`check_dof`]); `NotPositiveDefinite` for
    /// an invalid prior; `TooFewSamples { needed: K + 1, have }`; `DimensionMismatch` when
    /// `samples.dof() != dof`; `NonFiniteSample` with the index in `samples`.
    pub fn fit(dof: usize, samples: &Samples, cfg: &RegressionConfig) -> Result<Self, ModelError> {
        check_dof(dof)?;
        cfg.validate()?;
        let needed = cfg.neighbours.max(1) + 1;
        if samples.len() < needed {
            return Err(ModelError::TooFewSamples { needed, have: samples.len() });
        }
        check_samples(dof, samples)?;
        let mut model = Self {
            dof,
            cfg: cfg.clone(),
            xs: Vec::with_capacity(samples.len() * input_dim(dof)),
            ydots: Vec::with_capacity(samples.len() * 2 * dof),
            index: Index::new(dof).ok_or(ModelError::UnsupportedDof { dof, max: MAX_LINKS })?,
            reference_sd: [1.0; MAX_LINKS],
        };
        model.push(samples);
        let (xs, total) = (&model.xs, model.sample_count());
        dispatch!(&mut model.index, |t, D, N, P| t.main = KdTree::build(tree_items::<N>(xs, P, 0..total)));
        model.reference_sd = model.median_residual_sd();
        Ok(model)
    }

    /// The median, per joint, of the local residual sd of `q̈` at evenly spaced stored
    /// states (1 where it is not positive, so that the ratio stays finite).
    fn median_residual_sd(&self) -> [f64; MAX_LINKS] {
        let (total, p, n) = (self.sample_count(), input_dim(self.dof), 2 * self.dof);
        let queries = total.min(REFERENCE_QUERIES);
        let mut per_joint: Vec<Vec<f64>> = vec![Vec::with_capacity(queries); self.dof];
        let mut scratch = Scratch::default();
        for q in 0..queries {
            let i = q * total / queries;
            let y = &self.xs[i * p..i * p + n];
            let sd = dispatch!(&self.index, |t, D, N, P| self
                .theta::<D, N, P>(t, &to_array::<N>(y), &mut scratch)
                .map(|(_, sd)| sd));
            if let Some(sd) = sd {
                for (j, v) in per_joint.iter_mut().enumerate() {
                    v.push(sd[j]);
                }
            }
        }
        let mut out = [1.0; MAX_LINKS];
        for (o, v) in out.iter_mut().zip(per_joint.iter_mut()) {
            v.sort_by(f64::total_cmp);
            if let Some(&m) = v.get(v.len() / 2).filter(|&&m| m > 0.0 && m.is_finite()) {
                *o = m;
            }
        }
        out
    }

    /// Adds samples (online learning; see the module doc for when the trees are rebuilt).
    /// All-or-nothing: on error nothing is added (error indices refer to positions in
    /// `samples`).
    pub fn absorb(&mut self, samples: &Samples) -> Result<(), ModelError> {
        check_samples(self.dof, samples)?;
        if samples.is_empty() {
            return Ok(());
        }
        self.push(samples);
        let (xs, total) = (&self.xs, self.sample_count());
        dispatch!(&mut self.index, |t, D, N, P| {
            let main = t.main.len();
            if total - main > REBUILD_MIN.max(main / 8) {
                t.main = KdTree::build(tree_items::<N>(xs, P, 0..total));
                t.recent = KdTree::default();
            } else {
                t.recent = KdTree::build(tree_items::<N>(xs, P, main..total));
            }
        });
        Ok(())
    }

    /// Number of stored samples.
    pub fn sample_count(&self) -> usize {
        self.ydots.len() / (2 * self.dof)
    }

    /// Degrees of freedom `D`.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// `(sample index, weight)` of the neighbourhood of `y` (length `2D`), nearest first (ties
    /// by index): the `K` nearest and everything tied with the `K`-th, then the first sample
    /// at the bandwidth (weight 0). With distinct distances: the `K + 1` nearest. Empty for a
    /// non-finite `y` or one of the wrong length. (A diagnostic: it allocates.)
    pub fn neighbour_weights(&self, y: &[f64]) -> Vec<(usize, f64)> {
        if y.len() != 2 * self.dof || !state_is_finite(y) {
            return Vec::new();
        }
        let (y64, mut scratch) = (state_to_f64(y), Scratch::default());
        dispatch!(&self.index, |t, D, N, P| {
            let (len, bandwidth) = self.neighbourhood(t, &to_array::<N>(&y64), &mut scratch);
            scratch.best.items()[..len].iter().map(|c| (c.id, tricube(c.d, bandwidth))).collect()
        })
    }

    /// The local `θ(y) = [A B c]` (`2D × (3D + 1)`); `None` for a non-finite `y`, one of the
    /// wrong length, or a regression without a finite solution. (A diagnostic: it allocates.)
    pub fn theta_at(&self, y: &[f64]) -> Option<DMatrix<f64>> {
        if y.len() != 2 * self.dof || !state_is_finite(y) {
            return None;
        }
        let (y64, mut scratch) = (state_to_f64(y), Scratch::default());
        dispatch!(&self.index, |t, D, N, P| {
            let (theta, _) = self.theta::<D, N, P>(t, &to_array::<N>(&y64), &mut scratch)?;
            Some(DMatrix::from_column_slice(N, P, theta.as_slice()))
        })
    }

    /// Appends (checked) samples to `xs` and `ydots`.
    fn push(&mut self, samples: &Samples) {
        let p = input_dim(self.dof);
        for s in samples.iter() {
            let start = self.xs.len();
            self.xs.resize(start + p, 0.0);
            regression_input(s.y, s.u, &mut self.xs[start..]);
            self.ydots.extend_from_slice(s.ydot);
        }
    }

    /// The sorted neighbourhood of `y` (see [`Self::neighbour_weights`]) in the first `len`
    /// entries of `scratch.best` (`d` the distance), and the bandwidth (`+∞` when no sample
    /// is farther than the `K`-th).
    ///
    /// The trees give the `m` smallest `(distance², index)`; every other sample is at least
    /// as far as all of them (the square root is monotone). So the answer is complete once a
    /// fetched sample is farther than the `K`-th and the last fetched is farther still (no
    /// unfetched sample ties with the bandwidth), or once all samples are fetched; until
    /// then `m` doubles (only where distances tie).
    #[inline(always)]
    fn neighbourhood<const N: usize>(&self, t: &Trees<N>, y: &[f64; N], scratch: &mut Scratch) -> (usize, f64) {
        let k = self.cfg.neighbours.max(1);
        let total = self.sample_count();
        // Invariant: fit guarantees N ≥ K + 1 samples, so m ≥ K + 1.
        let first = (k + 2).min(total);
        let mut m = first;
        let mut bound = scratch.bound(self, m, y);
        loop {
            let best = &mut scratch.best;
            best.reset(m, bound);
            t.main.search(y, best);
            t.recent.search(y, best);
            if best.count() < m && bound.is_finite() {
                // The recent queries' bound was too tight (rounding, or far queries).
                bound = f64::INFINITY;
                continue;
            }
            let cand = best.sort_by_distance();
            let d_k = cand[k - 1].d;
            let complete = m >= total;
            let last = cand[cand.len() - 1].d;
            // Sorted: the first candidate farther than the K-th.
            let pos = cand.partition_point(|c| c.d <= d_k);
            let done = if pos < cand.len() && (complete || last > cand[pos].d) {
                Some((pos + 1, cand[pos].d))
            } else if pos == cand.len() && complete {
                Some((cand.len(), f64::INFINITY))
            } else {
                None
            };
            if m == first {
                scratch.remember(self, m, y, last);
            }
            if let Some(answer) = done {
                return answer;
            }
            (m, bound) = ((2 * m).min(total), f64::INFINITY);
        }
    }

    /// The weighted MAP `θ` at `y`, accumulated in neighbourhood order (nearest first), and
    /// the local residual sd of each joint's `q̈` row under it
    /// ([`FixedNormalEquations::residual_sd`]).
    ///
    /// With AVX2 (checked at run time, cached by std) the whole query (search, sort, sums
    /// and solve, inlined) is compiled for 256-bit registers; the operations, and so the
    /// bits, are the same either way (no FMA: Rust never fuses a multiply and an add).
    fn theta<const D: usize, const N: usize, const P: usize>(
        &self,
        t: &Trees<N>,
        y: &[f64; N],
        scratch: &mut Scratch,
    ) -> Option<(SMatrix<f64, N, P>, [f64; MAX_LINKS])> {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked on the line above).
            return unsafe { self.theta_avx2::<D, N, P>(t, y, scratch) };
        }
        self.theta_inline::<D, N, P>(t, y, scratch)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn theta_avx2<const D: usize, const N: usize, const P: usize>(
        &self,
        t: &Trees<N>,
        y: &[f64; N],
        scratch: &mut Scratch,
    ) -> Option<(SMatrix<f64, N, P>, [f64; MAX_LINKS])> {
        self.theta_inline::<D, N, P>(t, y, scratch)
    }

    #[inline(always)]
    fn theta_inline<const D: usize, const N: usize, const P: usize>(
        &self,
        t: &Trees<N>,
        y: &[f64; N],
        scratch: &mut Scratch,
    ) -> Option<(SMatrix<f64, N, P>, [f64; MAX_LINKS])> {
        let (len, bandwidth) = self.neighbourhood(t, y, scratch);
        let near = &mut scratch.best.items_mut()[..len];
        near.iter_mut().for_each(|c| c.d = tricube(c.d, bandwidth));
        // The weight does not increase along the sorted neighbourhood: the positive ones are
        // a prefix, and the zero ones are not added (as `NormalEquations` callers do).
        let near = &near[..near.partition_point(|c| c.d > 0.0)];
        let mut ne = FixedNormalEquations::<N, P>::default();
        ne.add_all(near.len(), |k| {
            let i = near[k].id;
            let (x, ydot) = (&self.xs[i * P..(i + 1) * P], &self.ydots[i * N..(i + 1) * N]);
            // Cannot fail: the slices are exactly P and N long (the ranges above).
            (x.try_into().expect("P entries"), ydot.try_into().expect("N entries"), near[k].d)
        });
        let theta = ne.solve::<D>(&self.cfg)?;
        let mut sd = [0.0; MAX_LINKS];
        for (i, s) in sd.iter_mut().enumerate().take(D) {
            *s = ne.residual_sd(&theta, 2 * i + 1);
        }
        Some((theta, sd))
    }

    /// Fills `out` from the regression at `y`; `false` when it has no finite solution.
    fn fill<const D: usize, const N: usize, const P: usize>(
        &self,
        t: &Trees<N>,
        y: &[f64; N],
        scratch: &mut Scratch,
        out: &mut LocalModel<f64>,
    ) -> bool {
        let Some((theta, sd)) = self.theta::<D, N, P>(t, y, scratch) else {
            return false;
        };
        fill_local_model(theta.as_slice(), y, self.cfg.pinv_rcond, out);
        for ((u, s), r) in out.uncertainty.iter_mut().zip(&sd).zip(&self.reference_sd).take(D) {
            *u = s / r;
        }
        true
    }

    /// Every stored sample index, once per tree that holds it (a test of the bookkeeping).
    #[cfg(test)]
    fn stored_ids(&self) -> Vec<usize> {
        dispatch!(&self.index, |t, D, N, P| t.main.ids().iter().chain(t.recent.ids()).copied().collect())
    }
}

/// The tree items `(y, index)` of samples `range` (`xs` holds `p` entries per sample).
fn tree_items<const N: usize>(xs: &[f64], p: usize, range: std::ops::Range<usize>) -> Vec<([f64; N], usize)> {
    range.map(|i| (to_array::<N>(&xs[i * p..]), i)).collect()
}

/// Tricube weight `(1 − |d|³)³` of `|d| = dist / bandwidth < 1`, else 0; 1 for every sample
/// when the bandwidth is infinite (all samples equidistant).
#[inline]
fn tricube(dist: f64, bandwidth: f64) -> f64 {
    if bandwidth == f64::INFINITY {
        return 1.0;
    }
    let u = dist / bandwidth;
    if u < 1.0 {
        let t = 1.0 - u * u * u;
        t * t * t
    } else {
        0.0
    }
}

/// Euclidean distance, summed in coordinate order (the order of the tree's search).
fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

impl<T: Real> DynamicsModel<T> for WeightedModel {
    /// `B`, robust `B⁺` and `h = A y + c` of the local regression at a finite `y` of length
    /// 2D (any other state is answered by [`Model`](super::Model)'s dispatch with the
    /// all-zero local model). A regression without a finite solution gives the all-zero local
    /// model too (so only the PD backup acts).
    fn local_model(&self, y: &[T], out: &mut LocalModel<T>) {
        let y64 = state_to_f64(y);
        SCRATCH.with(|cell| {
            // The f64 model is scratch too: every entry `convert_local_model` reads is
            // written first.
            let (scratch, lm) = &mut *cell.borrow_mut();
            let solved =
                dispatch!(&self.index, |t, D, N, P| self.fill::<D, N, P>(t, &to_array::<N>(&y64), scratch, lm));
            if solved {
                convert_local_model(lm, out);
            } else {
                *out = LocalModel::new(self.dof);
            }
        });
    }

    /// Learned from forward differences: the step-averaged derivative from the queried state.
    fn prediction(&self) -> super::Prediction {
        super::Prediction::StepAverage
    }
}

#[cfg(test)]
mod tests;
