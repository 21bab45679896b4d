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
//!
//! The tree itself lives in the private submodule `tree`.

use std::collections::HashMap;
use std::collections::hash_map::DefaultHasher;
use std::hash::{Hash, Hasher};
use std::num::NonZeroUsize;

use nalgebra::DMatrix;

use super::regression::{
    NormalEquations, RegressionConfig, check_dof, check_samples, convert_local_model, fill_local_model, input_dim,
    regression_input, state_is_finite, state_to_f64,
};
use super::{DynamicsModel, LocalModel, ModelError, SampleRef, Samples};
use crate::scalar::Real;
use crate::system::{MAX_LINKS, MAX_STATE};
use tree::{StateTree, tree_rotation};

mod tree;

/// No next sample in a group's list.
const END: usize = usize::MAX;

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
            tree: StateTree::empty(n).ok_or(ModelError::UnsupportedDof { dof, max: MAX_LINKS })?,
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
    fn fit_unrotated(dof: usize, samples: &Samples, cfg: &RegressionConfig) -> Result<Self, ModelError> {
        let first = cfg.neighbours.max(1) + 1;
        let mut m = Self::fit(dof, &samples.slice(0..first), cfg)?;
        let n = 2 * dof;
        m.rotation = [0.0; MAX_STATE * MAX_STATE];
        (0..n).for_each(|i| m.rotation[i * n + i] = 1.0);
        m.tree = StateTree::empty(n).expect("supported dimension");
        m.overflow.clear();
        (0..m.group_head.len()).for_each(|g| m.insert_group(g));
        m.absorb(&samples.slice(first..samples.len()))?;
        Ok(m)
    }

    /// Inserts samples into the existing tree (no rebuild). All-or-nothing: on error nothing
    /// is added (error indices refer to positions in `samples`).
    pub fn absorb(&mut self, samples: &Samples) -> Result<(), ModelError> {
        check_samples(self.dof, samples)?;
        for s in samples.iter() {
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
    fn push_sample(&mut self, s: SampleRef<'_>) -> Option<usize> {
        let index = self.next_in_group.len();
        let p = input_dim(self.dof);
        let start = self.xs.len();
        self.xs.resize(start + p, 0.0);
        regression_input(s.y, s.u, &mut self.xs[start..]);
        self.ydots.extend_from_slice(s.ydot);
        let key = state_key(s.y);
        if let Some(&g) = self.group_of_state.get(&key)
            && same_state(self.state(self.group_head[g]), s.y)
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

    /// Learned from forward differences: the step-averaged derivative from the queried state.
    fn prediction(&self) -> super::Prediction {
        super::Prediction::StepAverage
    }
}

#[cfg(test)]
mod tests;
