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
//! kiddo's mutable tree has fixed-size buckets (32) split on an axis chosen by depth and
//! cannot split a bucket whose points all share the value on that axis: repeated states
//! (e.g. every rollout starting at the same `y_0`) or an exactly constant coordinate would
//! make insertion fail. Hence
//! * samples with bit-identical `y` form one *group*, and the tree stores one point per group;
//! * the tree holds `R y` with a fixed rotation `R` (an isometry, so distances are unchanged)
//!   so that no coordinate axis of the tree is aligned with a state coordinate;
//! * a group the tree still refuses goes to an overflow list searched by brute force, so every
//!   sample stays reachable whatever the data.

use std::collections::HashMap;
use std::collections::hash_map::DefaultHasher;
use std::hash::{Hash, Hasher};
use std::num::NonZeroUsize;

use kiddo::{MutableKdTree, SquaredEuclidean};
use nalgebra::DMatrix;

use super::regression::{
    NormalEquations, RegressionConfig, check_dof, check_samples, convert_local_model, fill_local_model, input_dim,
    regression_input, state_is_finite, state_to_f64,
};
use super::{DynamicsModel, LocalModel, ModelError, Sample};
use crate::scalar::Real;
use crate::system::{MAX_LINKS, MAX_STATE};

/// No next sample in a group's list.
const END: usize = usize::MAX;

macro_rules! state_trees {
    ($($variant:ident => $k:literal),* $(,)?) => {
        /// A kiddo tree of the (rotated) states; one variant per supported state dimension
        /// `2D`, because kiddo's dimension is a const generic. Items are group ids.
        #[derive(Debug)]
        enum StateTree {
            $($variant(MutableKdTree<f64, $k>),)*
        }

        impl StateTree {
            /// Balanced bulk build of `points` (`n` per point), items `0..len`. `None` if
            /// `n` is unsupported or kiddo refuses the data.
            fn build(n: usize, points: &[f64]) -> Option<Self> {
                match n {
                    $($k => {
                        let pts: Vec<[f64; $k]> = points.chunks_exact($k).map(to_array::<$k>).collect();
                        MutableKdTree::<f64, $k>::new_from_slice(&pts).ok().map(StateTree::$variant)
                    })*
                    _ => None,
                }
            }

            fn empty(n: usize) -> Option<Self> {
                match n {
                    $($k => Some(StateTree::$variant(MutableKdTree::<f64, $k>::default())),)*
                    _ => None,
                }
            }

            /// Inserts one point; `false` when kiddo cannot place it (see the module doc).
            fn add(&mut self, point: &[f64], item: u32) -> bool {
                match self {
                    $(StateTree::$variant(t) => t.add(&to_array::<$k>(point), item).is_ok(),)*
                }
            }

            fn size(&self) -> usize {
                match self {
                    $(StateTree::$variant(t) => t.size(),)*
                }
            }

            /// Items of the `m ≥ 1` nearest points, unordered.
            fn nearest(&self, query: &[f64], m: NonZeroUsize, out: &mut Vec<usize>) {
                match self {
                    $(StateTree::$variant(t) => {
                        let q = to_array::<$k>(query);
                        let found = t.query(&q).nearest_n::<SquaredEuclidean<f64>>(m).unsorted().execute();
                        out.extend(found.iter().map(|r| r.item as usize));
                    })*
                }
            }

            /// Items of every point within Euclidean distance `radius`.
            #[cfg(test)]
            fn within(&self, query: &[f64], radius: f64, out: &mut Vec<usize>) {
                match self {
                    $(StateTree::$variant(t) => {
                        let q = to_array::<$k>(query);
                        let found = t.query(&q).within::<SquaredEuclidean<f64>>(radius * radius).execute();
                        out.extend(found.iter().map(|r| r.item as usize));
                    })*
                }
            }
        }
    };
}

state_trees!(D1 => 2, D2 => 4, D3 => 6, D4 => 8, D5 => 10, D6 => 12, D7 => 14, D8 => 16);

#[inline]
fn to_array<const K: usize>(v: &[f64]) -> [f64; K] {
    let mut a = [0.0; K];
    a.copy_from_slice(&v[..K]);
    a
}

/// A fixed orthogonal `R = (I − S)(I + S)⁻¹` (Cayley transform) of a small skew-symmetric
/// `S` with generic entries (golden-ratio sequence, |S_ij| ≤ 0.05): every tree axis mixes
/// every state coordinate, so exact ties on a tree axis need exact equality of a generic
/// linear combination. Small, because a tree rotated far from the data's own axes answers
/// queries measurably slower (≈ 40 % for a Householder reflection on uniform data).
fn tree_rotation(n: usize) -> [f64; MAX_STATE * MAX_STATE] {
    let mut s = DMatrix::<f64>::zeros(n, n);
    let mut k = 0.0;
    for i in 0..n {
        for j in i + 1..n {
            k += 1.0;
            let v = 0.1 * ((k * 0.618_033_988_749_895f64).fract() - 0.5);
            s[(i, j)] = v;
            s[(j, i)] = -v;
        }
    }
    let eye = DMatrix::<f64>::identity(n, n);
    // I + S is always invertible (eigenvalues 1 + iλ); identity would only lose the tie
    // protection, never correctness.
    let r = (&eye + &s).lu().solve(&(&eye - &s)).unwrap_or(eye);
    let mut out = [0.0; MAX_STATE * MAX_STATE];
    for i in 0..n {
        for j in 0..n {
            out[i * n + j] = r[(i, j)];
        }
    }
    out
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
    /// Next sample of the same group, or `END`.
    next_in_group: Vec<usize>,
    /// Most recently added sample of each group.
    group_head: Vec<usize>,
    /// Hash of a state's bits → a group with that hash (bit equality is re-checked, so a
    /// collision only costs a duplicate group).
    group_of_state: HashMap<u64, usize>,
    /// Orthogonal `R` (row-major `2D × 2D`); the tree holds `R y`.
    rotation: [f64; MAX_STATE * MAX_STATE],
    tree: StateTree,
    /// Groups the tree could not take; searched exhaustively.
    overflow: Vec<usize>,
}

/// One candidate neighbour: Euclidean distance in `y` and sample index.
type Neighbour = (f64, usize);

impl WeightedModel {
    /// Stores `samples` in the tree. `cfg.neighbours = 0` is treated as 1.
    ///
    /// Errors: `dof` outside `1..=MAX_LINKS` (see [`check_dof`]); `NotPositiveDefinite` for
    /// an invalid prior; `TooFewSamples { needed: K + 1, have }`; `DimensionMismatch` /
    /// `NonFiniteSample` with the index in `samples`.
    pub fn fit(dof: usize, samples: &[Sample], cfg: &RegressionConfig) -> Result<Self, ModelError> {
        check_dof(dof)?;
        cfg.validate()?;
        let needed = cfg.neighbours.max(1) + 1;
        if samples.len() < needed {
            return Err(ModelError::TooFewSamples { needed, have: samples.len() });
        }
        check_samples(dof, samples)?;
        let n = 2 * dof;
        let mut model = Self {
            dof,
            cfg: cfg.clone(),
            xs: Vec::with_capacity(samples.len() * input_dim(dof)),
            ydots: Vec::with_capacity(samples.len() * n),
            next_in_group: Vec::with_capacity(samples.len()),
            group_head: Vec::new(),
            group_of_state: HashMap::new(),
            rotation: tree_rotation(n),
            // check_dof guarantees n ∈ {2, 4, …, 16}, all of which have a variant.
            tree: StateTree::empty(n).ok_or(ModelError::DimensionMismatch {
                index: 0,
                got: dof,
                expected: MAX_LINKS,
            })?,
            overflow: Vec::new(),
        };
        // Every group is new here; all are inserted by the bulk build below.
        samples.iter().for_each(|s| {
            let _ = model.push_sample(s);
        });
        // A bulk build is balanced (incremental insertion in trajectory order is not); kiddo
        // numbers the points 0.., which are exactly the group ids here.
        let groups = model.group_head.len();
        let mut points = Vec::with_capacity(groups * n);
        for g in 0..groups {
            points.extend_from_slice(&model.rotate(model.state(model.group_head[g]))[..n]);
        }
        match StateTree::build(n, &points) {
            Some(tree) => model.tree = tree,
            None => (0..groups).for_each(|g| model.insert_group(g)),
        }
        Ok(model)
    }

    /// Test hook: the same model with the tree in the state's own axes (no rotation).
    #[cfg(test)]
    fn fit_unrotated(dof: usize, samples: &[Sample], cfg: &RegressionConfig) -> Result<Self, ModelError> {
        let mut m = Self::fit(dof, &samples[..cfg.neighbours.max(1) + 1], cfg)?;
        let n = 2 * dof;
        m.rotation = [0.0; MAX_STATE * MAX_STATE];
        (0..n).for_each(|i| m.rotation[i * n + i] = 1.0);
        m.tree = StateTree::empty(n).expect("supported dimension");
        m.overflow.clear();
        (0..m.group_head.len()).for_each(|g| m.insert_group(g));
        m.absorb(&samples[cfg.neighbours.max(1) + 1..])?;
        Ok(m)
    }

    /// Inserts samples into the existing tree (no rebuild). All-or-nothing: on error nothing
    /// is added (error indices refer to positions in `samples`).
    pub fn absorb(&mut self, samples: &[Sample]) -> Result<(), ModelError> {
        check_samples(self.dof, samples)?;
        for s in samples {
            if let Some(g) = self.push_sample(s) {
                self.insert_group(g);
            }
        }
        Ok(())
    }

    /// Number of stored samples.
    pub fn sample_count(&self) -> usize {
        self.next_in_group.len()
    }

    /// Degrees of freedom `D`.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// `(sample index, weight)` of the neighbourhood of `y` (length `2D`), nearest first (ties
    /// by index): the `K` nearest and everything tied with the `K`-th, then the first sample
    /// at the bandwidth (weight 0). With distinct distances: the `K + 1` nearest. Empty for a
    /// non-finite `y` or one of the wrong length.
    pub fn neighbour_weights(&self, y: &[f64]) -> Vec<(usize, f64)> {
        if y.len() != 2 * self.dof || !state_is_finite(y) {
            return Vec::new();
        }
        let (neighbours, bandwidth) = self.neighbourhood(y);
        neighbours.into_iter().map(|(dist, i)| (i, tricube(dist, bandwidth))).collect()
    }

    /// The local `θ(y) = [A B c]` (`2D × (3D + 1)`); `None` for a non-finite `y`, one of the
    /// wrong length, or a regression without a finite solution.
    pub fn theta_at(&self, y: &[f64]) -> Option<DMatrix<f64>> {
        if y.len() != 2 * self.dof || !state_is_finite(y) {
            return None;
        }
        let (neighbours, bandwidth) = self.neighbourhood(y);
        let mut ne = NormalEquations::new(self.dof);
        let (n, p) = (2 * self.dof, input_dim(self.dof));
        for &(dist, i) in &neighbours {
            let w = tricube(dist, bandwidth);
            if w > 0.0 {
                ne.add(&self.xs[i * p..(i + 1) * p], &self.ydots[i * n..(i + 1) * n], w);
            }
        }
        ne.solve(&self.cfg).ok()
    }

    #[inline]
    fn state(&self, sample: usize) -> &[f64] {
        let p = input_dim(self.dof);
        &self.xs[sample * p..sample * p + 2 * self.dof]
    }

    fn rotate(&self, y: &[f64]) -> [f64; MAX_STATE] {
        let n = y.len();
        let mut r = [0.0; MAX_STATE];
        for (i, ri) in r.iter_mut().enumerate().take(n) {
            *ri = self.rotation[i * n..(i + 1) * n].iter().zip(y).map(|(a, b)| a * b).sum();
        }
        r
    }

    /// Appends a (checked) sample; returns its group id if it opened a new group.
    fn push_sample(&mut self, s: &Sample) -> Option<usize> {
        let index = self.next_in_group.len();
        let p = input_dim(self.dof);
        let start = self.xs.len();
        self.xs.resize(start + p, 0.0);
        regression_input(&s.y, &s.u, &mut self.xs[start..]);
        self.ydots.extend_from_slice(&s.ydot);
        let key = state_key(&s.y);
        if let Some(&g) = self.group_of_state.get(&key)
            && same_state(self.state(self.group_head[g]), &s.y)
        {
            self.next_in_group.push(self.group_head[g]);
            self.group_head[g] = index;
            return None;
        }
        let g = self.group_head.len();
        self.group_head.push(index);
        self.next_in_group.push(END);
        self.group_of_state.entry(key).or_insert(g);
        Some(g)
    }

    fn insert_group(&mut self, g: usize) {
        let point = self.rotate(self.state(self.group_head[g]));
        let placed = match u32::try_from(g) {
            Ok(item) => self.tree.add(&point[..2 * self.dof], item),
            Err(_) => false,
        };
        if !placed {
            self.overflow.push(g);
        }
    }

    /// Appends every sample of group `g` with its distance to `y`.
    fn expand_group(&self, g: usize, y: &[f64], out: &mut Vec<Neighbour>) {
        let mut s = self.group_head[g];
        let dist = distance(self.state(s), y);
        while s != END {
            out.push((dist, s));
            s = self.next_in_group[s];
        }
    }

    /// Sorted neighbourhood (see [`Self::neighbour_weights`]) and the bandwidth (`+∞` when no
    /// sample is farther than the `K`-th).
    ///
    /// The `m` nearest groups hold at least `m ≥ K + 1` samples, and every sample outside them
    /// is at least as far as all of them (up to the ~1e-16 relative rounding of the rotation),
    /// so the sample-level answer is found among them unless all are tied; then `m` doubles.
    fn neighbourhood(&self, y: &[f64]) -> (Vec<Neighbour>, f64) {
        let k = self.cfg.neighbours.max(1);
        let rotated = self.rotate(y);
        let tree_size = self.tree.size();
        let mut m = (k + 1).min(tree_size);
        let mut groups = Vec::with_capacity(k + 1 + self.overflow.len());
        let mut cand = Vec::with_capacity(k + 1);
        loop {
            groups.clear();
            cand.clear();
            if let Some(m) = NonZeroUsize::new(m) {
                self.tree.nearest(&rotated[..2 * self.dof], m, &mut groups);
            }
            groups.extend_from_slice(&self.overflow);
            for &g in &groups {
                self.expand_group(g, y, &mut cand);
            }
            cand.sort_unstable_by(|a: &Neighbour, b: &Neighbour| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            // Invariant: fit guarantees N ≥ K + 1 samples; either m = K + 1 groups (≥ K + 1
            // samples) were fetched or m = tree size and every group was, so cand.len() ≥ K.
            let d_k = cand[k - 1].0;
            if let Some(pos) = cand.iter().position(|c| c.0 > d_k) {
                let bandwidth = cand[pos].0;
                cand.truncate(pos + 1);
                return (cand, bandwidth);
            }
            if m >= tree_size {
                return (cand, f64::INFINITY);
            }
            m = (2 * m).min(tree_size);
        }
    }

    /// Every sample within `radius` of `y` (unordered), through the tree and the overflow.
    #[cfg(test)]
    fn within(&self, y: &[f64], radius: f64) -> Vec<(usize, f64)> {
        let mut groups = Vec::new();
        // The rotation is an isometry up to rounding; widen so no boundary point is lost.
        self.tree.within(&self.rotate(y)[..2 * self.dof], radius * (1.0 + 1e-12) + 1e-300, &mut groups);
        groups.extend_from_slice(&self.overflow);
        let mut cand = Vec::new();
        for g in groups {
            self.expand_group(g, y, &mut cand);
        }
        cand.into_iter().filter(|c| c.0 <= radius).map(|(d, i)| (i, d)).collect()
    }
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

#[inline]
fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

/// Hash of the state's bits with `−0` folded into `+0` (they are the same point).
fn state_key(y: &[f64]) -> u64 {
    let mut h = DefaultHasher::new();
    for &v in y {
        (if v == 0.0 { 0.0f64 } else { v }).to_bits().hash(&mut h);
    }
    h.finish()
}

/// Equal as points (`−0 == +0`; NaN never occurs, samples are checked).
fn same_state(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x == y)
}

impl<T: Real> DynamicsModel<T> for WeightedModel {
    /// `B`, robust `B⁺` and `h = A y + c` of the local regression at `y`. A non-finite `y`,
    /// one of the wrong length or a regression without a finite solution give the all-zero
    /// local model (so only the PD backup acts).
    fn local_model(&self, y: &[T], out: &mut LocalModel<T>) {
        let n = 2 * self.dof;
        debug_assert_eq!(y.len(), n, "state dimension");
        if y.len() != n || !state_is_finite(y) {
            *out = LocalModel::new(self.dof);
            return;
        }
        let y64 = state_to_f64(y);
        let Some(theta) = self.theta_at(&y64[..n]) else {
            *out = LocalModel::new(self.dof);
            return;
        };
        let mut lm = LocalModel::<f64>::new(self.dof);
        fill_local_model(&theta, &y64[..n], self.cfg.pinv_rcond, &mut lm);
        convert_local_model(&lm, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::regression::Lcg;

    /// Random samples: `y` uniform in `[-1, 1]^{2D}`, `u` uniform in `[-2, 2]^D`, `ẏ` from a
    /// fixed random affine map plus a smooth nonlinearity (so local models differ) and noise.
    fn random_samples(dof: usize, count: usize, seed: u64) -> Vec<Sample> {
        let n = 2 * dof;
        let mut rng = Lcg(seed);
        let theta: Vec<f64> = (0..n * input_dim(dof)).map(|_| rng.range(-1.0, 1.0)).collect();
        (0..count)
            .map(|_| {
                let y: Vec<f64> = (0..n).map(|_| rng.range(-1.0, 1.0)).collect();
                let u: Vec<f64> = (0..dof).map(|_| rng.range(-2.0, 2.0)).collect();
                let mut x = vec![0.0; input_dim(dof)];
                regression_input(&y, &u, &mut x);
                let ydot = (0..n)
                    .map(|r| {
                        let lin: f64 = (0..x.len()).map(|k| theta[r * x.len() + k] * x[k]).sum();
                        lin + (3.0 * y[0]).sin() * u[0] + 0.05 * rng.normal()
                    })
                    .collect();
                Sample { y, u, ydot }
            })
            .collect()
    }

    /// Brute force: all distances, sorted (ties by index), bandwidth the `(K+1)`-th distance,
    /// a tricube weight for every sample.
    fn brute_weights(samples: &[Sample], y: &[f64], k: usize) -> (Vec<(usize, f64)>, Vec<f64>) {
        let mut d: Vec<(f64, usize)> = samples.iter().enumerate().map(|(i, s)| (distance(&s.y, y), i)).collect();
        d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let bandwidth = d[k].0;
        let w_of = |dist: f64| {
            let u = dist / bandwidth;
            if u < 1.0 { (1.0 - u.powi(3)).powi(3) } else { 0.0 }
        };
        let all = samples.iter().map(|s| w_of(distance(&s.y, y))).collect();
        (d[..=k].iter().map(|&(dist, i)| (i, w_of(dist))).collect(), all)
    }

    /// Brute force: the full weighted normal equations, solved row by row by LU.
    fn brute_theta(dof: usize, samples: &[Sample], w: &[f64], cfg: &RegressionConfig) -> DMatrix<f64> {
        let (n, p) = (2 * dof, input_dim(dof));
        let phi = DMatrix::from_fn(samples.len(), p, |i, j| {
            let s = &samples[i];
            if j < n {
                s.y[j]
            } else if j < n + dof {
                s.u[j - n]
            } else {
                1.0
            }
        });
        let wm = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(w));
        let gram = phi.transpose() * &wm * &phi;
        let mut theta = DMatrix::zeros(n, p);
        for r in 0..n {
            let var = if r % 2 == 0 { cfg.qdot_prior_var } else { cfg.prior_var };
            let mut mu = nalgebra::DVector::zeros(p);
            if r % 2 == 0 {
                mu[r + 1] = 1.0;
            }
            let target = nalgebra::DVector::from_fn(samples.len(), |i, _| samples[i].ydot[r]);
            let a = &gram + DMatrix::identity(p, p) / var;
            let rhs = phi.transpose() * &wm * target + mu / var;
            theta.row_mut(r).tr_copy_from(&a.lu().solve(&rhs).unwrap());
        }
        theta
    }

    fn rel_diff(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
        (a - b).norm() / b.norm().max(1e-300)
    }

    #[test]
    fn weighted_regression_matches_brute_force() {
        for (dof, count, k, seed) in [(2, 600, 25, 1u64), (3, 500, 40, 2), (1, 300, 10, 3)] {
            let samples = random_samples(dof, count, seed);
            let cfg = RegressionConfig { neighbours: k, ..Default::default() };
            let model = WeightedModel::fit(dof, &samples, &cfg).unwrap();
            let mut rng = Lcg(seed + 100);
            for _ in 0..5 {
                let y: Vec<f64> = (0..2 * dof).map(|_| rng.range(-0.9, 0.9)).collect();
                let (_, w) = brute_weights(&samples, &y, k);
                let reference = brute_theta(dof, &samples, &w, &cfg);
                let theta = model.theta_at(&y).unwrap();
                let err = rel_diff(&theta, &reference);
                assert!(err < 1e-9, "dof {dof}: relative difference {err}");
                // And through the engine interface: B = θ's u columns, h = A y + c.
                let mut lm = LocalModel::<f64>::new(dof);
                model.local_model(&y, &mut lm);
                let n = 2 * dof;
                for i in 0..n {
                    for j in 0..dof {
                        assert!((lm.b_at(i, j) - reference[(i, n + j)]).abs() < 1e-8 * reference.norm());
                    }
                    let h: f64 = (0..n).map(|c| reference[(i, c)] * y[c]).sum::<f64>() + reference[(i, n + dof)];
                    assert!((lm.h[i] - h).abs() < 1e-8 * reference.norm(), "h[{i}]");
                }
            }
        }
    }

    #[test]
    fn neighbours_beyond_the_kth_get_zero_weight() {
        let (dof, k) = (2, 30);
        let samples = random_samples(dof, 800, 7);
        let model =
            WeightedModel::fit(dof, &samples, &RegressionConfig { neighbours: k, ..Default::default() }).unwrap();
        let mut rng = Lcg(8);
        for _ in 0..20 {
            let y: Vec<f64> = (0..4).map(|_| rng.range(-1.2, 1.2)).collect();
            let got = model.neighbour_weights(&y);
            let (expected, all) = brute_weights(&samples, &y, k);
            assert_eq!(got.len(), k + 1);
            for (g, e) in got.iter().zip(&expected) {
                assert_eq!(g.0, e.0);
                assert!((g.1 - e.1).abs() < 1e-12);
            }
            assert!(got[..k].iter().all(|g| g.1 > 0.0));
            assert_eq!(got[k].1, 0.0);
            // Exactly K samples carry weight in the brute-force reference as well.
            assert_eq!(all.iter().filter(|&&w| w > 0.0).count(), k);
        }
    }

    #[test]
    fn qdot_rows_stay_at_the_prior() {
        // ẏ's q rows are the velocity plus strong noise and a 10 % scale error.
        let dof = 2;
        let mut samples = random_samples(dof, 1000, 11);
        let mut rng = Lcg(12);
        for s in &mut samples {
            for i in 0..dof {
                s.ydot[2 * i] = 1.1 * s.y[2 * i + 1] + 0.3 * rng.normal();
            }
        }
        let max_dev = |cfg: &RegressionConfig| {
            let model = WeightedModel::fit(dof, &samples, cfg).unwrap();
            let mut dev = 0.0f64;
            let mut rng = Lcg(13);
            for _ in 0..10 {
                let y: Vec<f64> = (0..4).map(|_| rng.range(-0.8, 0.8)).collect();
                let theta = model.theta_at(&y).unwrap();
                for i in 0..dof {
                    for c in 0..theta.ncols() {
                        let prior = if c == 2 * i + 1 { 1.0 } else { 0.0 };
                        dev = dev.max((theta[(2 * i, c)] - prior).abs());
                    }
                }
            }
            dev
        };
        let tight = max_dev(&RegressionConfig::default());
        let loose = max_dev(&RegressionConfig { qdot_prior_var: 1e3, ..Default::default() });
        assert!(tight < 1e-3, "prior rows moved by {tight}");
        assert!(loose > 1e-2, "without the prior the data would move them ({loose})");
    }

    #[test]
    fn absorb_changes_only_neighbourhoods_that_see_new_samples() {
        let (dof, k) = (2, 20);
        let old = random_samples(dof, 500, 21);
        let cfg = RegressionConfig { neighbours: k, ..Default::default() };
        let mut model = WeightedModel::fit(dof, &old, &cfg).unwrap();
        let near = [0.9, 0.9, 0.9, 0.9];
        let far = [-0.9, -0.9, -0.9, -0.9];
        let (theta_near, theta_far) = (model.theta_at(&near).unwrap(), model.theta_at(&far).unwrap());
        // New samples clustered at `near` with different dynamics.
        let mut rng = Lcg(22);
        let new: Vec<Sample> = (0..60)
            .map(|_| {
                let y: Vec<f64> = near.iter().map(|c| c + rng.range(-0.05, 0.05)).collect();
                let u = vec![rng.range(-2.0, 2.0), rng.range(-2.0, 2.0)];
                let ydot = vec![y[1], 5.0 * u[0] - 3.0, y[3], -4.0 * u[1] + 2.0];
                Sample { y, u, ydot }
            })
            .collect();
        model.absorb(&new).unwrap();
        assert_eq!(model.sample_count(), old.len() + new.len());
        assert!(model.neighbour_weights(&far).iter().all(|&(i, _)| i < old.len()));
        assert_eq!(model.theta_at(&far).unwrap(), theta_far, "far neighbourhood unchanged");
        let after = model.theta_at(&near).unwrap();
        assert!(model.neighbour_weights(&near).iter().all(|&(i, _)| i >= old.len()));
        assert!(rel_diff(&after, &theta_near) > 0.1, "near model must follow the new samples");
        // It is the brute-force answer over all samples.
        let all: Vec<Sample> = old.iter().chain(&new).cloned().collect();
        let (_, w) = brute_weights(&all, &near, k);
        assert!(rel_diff(&after, &brute_theta(dof, &all, &w, &cfg)) < 1e-9);
        assert_every_sample_stored_once(&model, &all);
    }

    fn assert_every_sample_stored_once(model: &WeightedModel, all: &[Sample]) {
        assert_eq!(model.sample_count(), all.len());
        for (i, s) in all.iter().enumerate() {
            let first = model.neighbour_weights(&s.y)[0];
            assert!(model.theta_at(&s.y).is_some());
            // Distinct states: the sample itself, at distance 0, weight 1.
            assert_eq!(first, (i, 1.0), "sample {i}");
        }
        let mut seen = vec![0usize; all.len()];
        for (i, d) in model.within(&all[0].y, 1e3) {
            seen[i] += 1;
            assert!(d <= 1e3);
        }
        assert!(seen.iter().all(|&c| c == 1), "each index exactly once");
    }

    /// Brute force with the module's tie rule: bandwidth = first distance above the K-th.
    fn brute_tie_rule(samples: &[Sample], y: &[f64], k: usize) -> Vec<(usize, f64)> {
        let mut d: Vec<(f64, usize)> = samples.iter().enumerate().map(|(i, s)| (distance(&s.y, y), i)).collect();
        d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let pos = d.iter().position(|c| c.0 > d[k - 1].0).unwrap();
        d[..=pos].iter().map(|&(dist, i)| (i, tricube(dist, d[pos].0))).collect()
    }

    #[test]
    fn repeated_states_and_constant_coordinates_are_handled() {
        let (dof, k) = (2, 20);
        let cfg = RegressionConfig { neighbours: k, ..Default::default() };
        let mut samples = random_samples(dof, 400, 31);
        // 150 rollouts from the same y0, and 300 states with an exactly constant coordinate
        // (q̇2 = 0): both defeat kiddo's fixed buckets without the grouping and rotation.
        let y0 = vec![0.25, 0.0, -0.5, 0.0];
        let mut rng = Lcg(32);
        for s in samples.iter_mut().take(150) {
            s.y = y0.clone();
        }
        for s in samples.iter_mut().skip(150) {
            s.y[3] = 0.0;
        }
        for s in samples.iter_mut() {
            s.u = vec![rng.range(-2.0, 2.0), rng.range(-2.0, 2.0)];
        }
        let plain = WeightedModel::fit_unrotated(dof, &samples, &cfg).unwrap();
        let model = WeightedModel::fit(dof, &samples, &cfg).unwrap();
        assert!(!plain.overflow.is_empty(), "in the state axes kiddo refuses some states");
        assert!(model.overflow.is_empty(), "rotated, every group is in the tree");
        assert_eq!(model.group_head.len(), 251);
        for m in [&plain, &model] {
            assert_eq!(m.sample_count(), samples.len());
            // At y0 every coincident sample (not just K+1 of them) has weight 1.
            let at = m.neighbour_weights(&y0);
            assert_eq!(at.iter().filter(|w| w.1 == 1.0).count(), 150);
            assert_eq!(at, brute_tie_rule(&samples, &y0, k));
            let mut rng = Lcg(33);
            for _ in 0..10 {
                let y: Vec<f64> = (0..4).map(|c| if c == 3 { 0.0 } else { rng.range(-1.0, 1.0) }).collect();
                assert_eq!(m.neighbour_weights(&y), brute_tie_rule(&samples, &y, k));
            }
            let near = [0.26, 0.0, -0.5, 0.0];
            assert_eq!(m.neighbour_weights(&near), brute_tie_rule(&samples, &near, k));
            let mut seen = vec![0usize; samples.len()];
            m.within(&y0, 1e3).into_iter().for_each(|(i, _)| seen[i] += 1);
            assert!(seen.iter().all(|&c| c == 1));
            let mut lm = LocalModel::<f32>::new(dof);
            m.local_model(&[0.25f32, 0.0, -0.5, 0.0], &mut lm);
            assert!(lm.b_pinv.iter().all(|v| v.is_finite()) && lm.b_pinv.iter().any(|&v| v != 0.0));
        }
    }

    #[test]
    fn fit_errors_and_degenerate_queries() {
        let samples = random_samples(2, 30, 41);
        let cfg = RegressionConfig { neighbours: 30, ..Default::default() };
        assert_eq!(
            WeightedModel::fit(2, &samples, &cfg).err(),
            Some(ModelError::TooFewSamples { needed: 31, have: 30 })
        );
        let cfg = RegressionConfig { neighbours: 5, ..Default::default() };
        let mut bad = samples.clone();
        bad[4].ydot[0] = f64::NAN;
        assert_eq!(WeightedModel::fit(2, &bad, &cfg).err(), Some(ModelError::NonFiniteSample { index: 4 }));
        bad[4] = Sample { y: vec![0.0; 3], ..samples[4].clone() };
        assert_eq!(
            WeightedModel::fit(2, &bad, &cfg).err(),
            Some(ModelError::DimensionMismatch { index: 4, got: 3, expected: 4 })
        );
        let mut model = WeightedModel::fit(2, &samples, &cfg).unwrap();
        assert_eq!(model.absorb(&bad), Err(ModelError::DimensionMismatch { index: 4, got: 3, expected: 4 }));
        assert_eq!(model.sample_count(), 30, "failed absorb adds nothing");
        let mut lm = LocalModel::<f64>::new(2);
        model.local_model(&[f64::INFINITY, 0.0, 0.0, 0.0], &mut lm);
        assert!(lm.b.iter().chain(&lm.b_pinv).chain(&lm.h).all(|&v| v == 0.0));
        assert!(model.neighbour_weights(&[f64::NAN, 0.0, 0.0, 0.0]).is_empty());
        // All samples at one state: every weight 1 (infinite bandwidth), still a finite model.
        let same: Vec<Sample> = samples.iter().map(|s| Sample { y: vec![0.1, 0.2, 0.3, 0.4], ..s.clone() }).collect();
        let model = WeightedModel::fit(2, &same, &cfg).unwrap();
        assert!(model.neighbour_weights(&[0.0; 4]).iter().all(|w| w.1 == 1.0));
        model.local_model(&[0.0, 0.0, 0.0, 0.0], &mut lm);
        assert!(lm.b_pinv.iter().chain(&lm.h).all(|v| v.is_finite()));
    }

    #[test]
    fn weighted_model_is_sync() {
        fn assert_sync<S: Sync + Send>() {}
        assert_sync::<WeightedModel>();
        // Concurrent queries agree with sequential ones.
        let samples = random_samples(2, 400, 51);
        let model =
            WeightedModel::fit(2, &samples, &RegressionConfig { neighbours: 20, ..Default::default() }).unwrap();
        let ys: Vec<[f64; 4]> = samples.iter().take(64).map(|s| [s.y[0] + 0.01, s.y[1], s.y[2], s.y[3]]).collect();
        use rayon::prelude::*;
        let par: Vec<[f64; 4]> = ys
            .par_iter()
            .map(|y| {
                let mut lm = LocalModel::<f64>::new(2);
                model.local_model(y, &mut lm);
                [lm.h[0], lm.h[1], lm.b[2], lm.b_pinv[1]]
            })
            .collect();
        for (y, p) in ys.iter().zip(&par) {
            let mut lm = LocalModel::<f64>::new(2);
            model.local_model(y, &mut lm);
            assert_eq!([lm.h[0], lm.h[1], lm.b[2], lm.b_pinv[1]], *p);
        }
    }

    /// Information only: `cargo test --release -- --ignored --nocapture timing`.
    #[test]
    #[ignore]
    fn timing_of_one_weighted_query() {
        let samples = random_samples(2, 60_000, 61);
        let t0 = std::time::Instant::now();
        let model = WeightedModel::fit(2, &samples, &RegressionConfig::default()).unwrap();
        println!("fit of 60 000 samples: {:?}", t0.elapsed());
        let mut rng = Lcg(62);
        let ys: Vec<[f64; 4]> = (0..5000).map(|_| [0; 4].map(|_| rng.range(-1.0, 1.0))).collect();
        let mut lm = LocalModel::<f64>::new(2);
        let mut acc = 0.0;
        let t0 = std::time::Instant::now();
        for y in &ys {
            model.local_model(y, &mut lm);
            acc += lm.h[1];
        }
        let per = t0.elapsed() / ys.len() as u32;
        let t1 = std::time::Instant::now();
        for y in &ys {
            acc += model.neighbour_weights(y).len() as f64;
        }
        let search = t1.elapsed() / ys.len() as u32;
        println!("one weighted query (K=100, N=60000, D=2): {per:?} (neighbour search alone {search:?}) [{acc}]");
    }
}
