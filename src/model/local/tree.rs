//! A static kd-tree of stored states for the exact `m`-nearest search of
//! [`super::WeightedModel`], allocation-free per query.
//!
//! Built once over a fixed set of points (median split on the axis of largest spread, leaves
//! of at most [`LEAF`] points) and never modified: the online path rebuilds instead (see the
//! parent module). A split is by position, not by value, so repeated points and constant
//! coordinates need no special care (kiddo's mutable tree could not split such buckets).
//!
//! Distances are the squared Euclidean `Σ_i (x_i − q_i)²` summed in coordinate order, exactly
//! as [`super::distance`] computes them before its square root, so the search ranks points by
//! the very numbers the regression's weights are computed from.

use crate::system::MAX_STATE;

/// Points per leaf at most: small leaves prune better, large ones amortise the descent.
const LEAF: usize = 16;

/// One search candidate: sample index and its squared distance (its distance after
/// [`Best::sort_by_distance`]). Ordered lexicographically by `(d, id)`, so the `m` best are
/// unique whatever the ties; `d ≥ +0` is never NaN, so its bits order like its values.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct Candidate {
    pub d: f64,
    pub id: usize,
}

#[inline(always)]
fn key(c: &Candidate) -> (u64, usize) {
    (c.d.to_bits(), c.id)
}

/// The `m` smallest candidates offered so far (caller-owned storage, reused across
/// queries).
///
/// Not a heap, whose sift-downs branch unpredictably (they cost more than the whole rest
/// of the search): a leaf's points are written without branching and kept if `d ≤ tau`;
/// when `4m` are kept, a selection cuts them back to the `m` best and lowers `tau` to the
/// `m`-th. Every candidate dropped or refused is at least as far as `tau`, and (unless
/// `tau` is a caller's bound not yet met, see [`Self::reset`]) at least `m` kept ones are
/// within it.
#[derive(Debug)]
pub(super) struct Best {
    m: usize,
    /// Kept candidates `buf[..count]`; the rest is room to write a leaf into.
    buf: Vec<Candidate>,
    count: usize,
    tau: f64,
    sort: SortScratch,
}

impl Default for Best {
    fn default() -> Self {
        Self { m: 1, buf: Vec::new(), count: 0, tau: f64::INFINITY, sort: SortScratch::default() }
    }
}

impl Best {
    /// Empties the set and sets how many candidates it keeps (`≥ 1`) and a bound: only
    /// candidates with `d ≤ bound` are kept (`+∞`: all). With a finite bound, fewer than `m`
    /// may be found; then the `count() ≥ m` check fails and the search must be repeated
    /// with a larger bound.
    pub fn reset(&mut self, m: usize, bound: f64) {
        self.m = m.max(1);
        self.count = 0;
        self.tau = bound;
    }

    /// Number of kept candidates.
    pub fn count(&self) -> usize {
        self.count
    }

    /// Offers `points` (with their `ids`) at query `q`.
    #[inline(always)]
    fn scan<const N: usize>(&mut self, points: &[[f64; N]], ids: &[usize], q: &[f64; N]) {
        let need = self.count + points.len();
        if self.buf.len() < need {
            self.buf.resize(need.max(2 * self.buf.len()), Candidate::default());
        }
        let (tau, mut count) = (self.tau, self.count);
        for (p, &id) in points.iter().zip(ids) {
            let d = squared_distance(p, q);
            self.buf[count] = Candidate { d, id };
            count += usize::from(d <= tau);
        }
        self.count = count;
        let limit = if tau == f64::INFINITY { self.m } else { 4 * self.m };
        if count >= limit {
            self.compact();
        }
    }

    /// Cuts the kept candidates to the `m` best (if more) and sets `tau` to the worst kept.
    #[inline(always)]
    fn compact(&mut self) {
        let kept = &mut self.buf[..self.count];
        if kept.len() > self.m {
            kept.select_nth_unstable_by_key(self.m - 1, key);
            self.count = self.m;
        }
        self.tau = self.buf[..self.count].iter().fold(0.0, |a, c| a.max(c.d));
    }

    /// Turns squared distances into distances, sorts by `(distance, id)` (the order of the
    /// regression's sums) and keeps the first `m`. Offering more candidates afterwards
    /// needs a `reset`.
    ///
    /// The first `m` by `(distance, id)` may differ from the `m` best by `(distance², id)`
    /// only among equal distances (two squares can round to one square root); either way
    /// every sample left out is at least as far as all kept ones.
    #[inline(always)]
    pub fn sort_by_distance(&mut self) -> &[Candidate] {
        if self.count > 4 * self.m {
            self.compact();
        }
        self.tau = f64::INFINITY;
        let kept = &mut self.buf[..self.count];
        // Four distances at a time, gathered first: a vectorised square root of the
        // `(d, id)` pairs themselves would also take roots of the ids' bits (subnormal
        // numbers, slow to root on some cores).
        let mut quads = kept.chunks_exact_mut(4);
        for c in &mut quads {
            let roots = [c[0].d, c[1].d, c[2].d, c[3].d].map(f64::sqrt);
            c.iter_mut().zip(roots).for_each(|(c, r)| c.d = r);
        }
        quads.into_remainder().iter_mut().for_each(|c| c.d = c.d.sqrt());
        sort_exact(kept, &mut self.sort);
        self.count = self.count.min(self.m);
        &self.buf[..self.count]
    }

    /// The kept candidates (in the order of the last [`Self::sort_by_distance`]).
    pub fn items(&self) -> &[Candidate] {
        &self.buf[..self.count]
    }

    /// The kept candidates, mutable (the caller may overwrite `d`, e.g. with a weight).
    pub fn items_mut(&mut self) -> &mut [Candidate] {
        &mut self.buf[..self.count]
    }
}

/// Storage of [`sort_exact`], reused across queries.
#[derive(Debug, Default)]
struct SortScratch {
    keys: Vec<u32>,
    spare: Vec<u32>,
    out: Vec<Candidate>,
}

/// Sorts `v` by `(d, id)` (`d ≥ 0`).
///
/// Without data-dependent branches for spread-out `d`: a comparison sort of ~100 entries
/// mispredicts about every other comparison and costs more than the rest of the search.
/// The coarse key `⌊4095 · d / max⌋` is monotone in `d`, so a stable radix sort on it (two
/// 6-bit passes; the entry's position rides in the low half of the key) orders entries of
/// distinct coarse keys exactly; the few runs of equal coarse keys are then sorted by
/// `(d, id)`.
#[inline(always)]
fn sort_exact(v: &mut [Candidate], s: &mut SortScratch) {
    const BITS: u32 = 6;
    let n = v.len();
    let max = v.iter().fold(0.0f64, |a, c| a.max(c.d));
    if !((2..=1 << 16).contains(&n) && max > 0.0 && max.is_finite()) {
        v.sort_unstable_by_key(key);
        return;
    }
    let top = (1u32 << (2 * BITS)) - 1;
    let scale = f64::from(top) / max;
    s.keys.clear();
    s.keys.extend(v.iter().enumerate().map(|(i, c)| (((c.d * scale) as u32).min(top) << 16) | i as u32));
    s.spare.clear();
    s.spare.resize(n, 0);
    for shift in [16, 16 + BITS] {
        let mut count = [0u32; 1 << BITS];
        let digit = |k: u32| ((k >> shift) & ((1 << BITS) - 1)) as usize;
        s.keys.iter().for_each(|&k| count[digit(k)] += 1);
        let mut sum = 0;
        for c in count.iter_mut() {
            (*c, sum) = (sum, sum + *c);
        }
        for &k in &s.keys {
            let b = &mut count[digit(k)];
            s.spare[*b as usize] = k;
            *b += 1;
        }
        std::mem::swap(&mut s.keys, &mut s.spare);
    }
    s.out.clear();
    s.out.extend(s.keys.iter().map(|&k| v[(k & 0xffff) as usize]));
    let mut i = 1;
    while i < n {
        if s.keys[i] >> 16 == s.keys[i - 1] >> 16 {
            let start = i - 1;
            while i < n && s.keys[i] >> 16 == s.keys[start] >> 16 {
                i += 1;
            }
            let run = &mut s.out[start..i];
            // Insertion sort: runs are short.
            for a in 1..run.len() {
                let c = run[a];
                let mut b = a;
                while b > 0 && key(&c) < key(&run[b - 1]) {
                    run[b] = run[b - 1];
                    b -= 1;
                }
                run[b] = c;
            }
        }
        i += 1;
    }
    v.copy_from_slice(&s.out);
}

/// A static kd-tree over points of dimension `N`.
#[derive(Debug)]
pub(super) struct KdTree<const N: usize> {
    /// Points in leaf order.
    points: Vec<[f64; N]>,
    /// Sample index of each point.
    ids: Vec<usize>,
    /// Nodes in heap order (children of `i`: `2i + 1`, `2i + 2`). A node over
    /// `len > LEAF` points splits them at `len / 2`.
    nodes: Vec<Node<N>>,
}

/// One node: the tight bounding box of its points, and (internal nodes) the split.
#[derive(Clone, Copy, Debug)]
struct Node<const N: usize> {
    lo: [f64; N],
    hi: [f64; N],
    /// The left child holds coordinates `≤ value` on `axis`, the right child `≥ value`.
    axis: usize,
    value: f64,
}

impl<const N: usize> Default for KdTree<N> {
    fn default() -> Self {
        Self { points: Vec::new(), ids: Vec::new(), nodes: Vec::new() }
    }
}

impl<const N: usize> KdTree<N> {
    /// Builds the tree over `items` (point, sample index). `O(len · log len)`.
    pub fn build(mut items: Vec<([f64; N], usize)>) -> Self {
        let mut nodes = Vec::new();
        split(&mut items, 0, &mut nodes);
        let (points, ids) = items.into_iter().unzip();
        Self { points, ids, nodes }
    }

    /// Number of stored points.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// The stored sample indices (in leaf order).
    #[cfg(test)]
    pub fn ids(&self) -> &[usize] {
        &self.ids
    }

    /// Offers to `best` every point within its `tau` (which only falls as the search goes
    /// on): a point not offered is farther than `tau` at the time, hence not among the `m`
    /// best. Without a bound yet, the `m` points stored around `q`'s leaf set one.
    #[inline(always)]
    pub fn search(&self, q: &[f64; N], best: &mut Best) {
        let len = self.ids.len();
        if len == 0 {
            return;
        }
        let mut seen = 0..0;
        if best.tau == f64::INFINITY {
            // A first bound without a selection: the `m` points stored around q's leaf
            // (the layout keeps them close) are all kept and `tau` becomes the farthest of
            // them. The traversal then skips them.
            let (mut node, mut lo, mut hi) = (0, 0, len);
            while hi - lo > LEAF {
                let Node { axis, value, .. } = self.nodes[node];
                let mid = lo + (hi - lo) / 2;
                (node, lo, hi) = if q[axis] - value < 0.0 { (2 * node + 1, lo, mid) } else { (2 * node + 2, mid, hi) };
            }
            let want = best.m.saturating_sub(best.count).max(1).min(len);
            let start = ((lo + hi) / 2).saturating_sub(want / 2).min(len - want);
            seen = start..start + want;
            best.scan(&self.points[seen.clone()], &self.ids[seen.clone()], q);
            if want == len {
                return;
            }
        }
        self.visit(q, best, &seen);
    }

    /// Depth first, the nearer child first, on an explicit stack (a recursion could not be
    /// inlined into the caller's AVX2 build): a node's box is tested when it is taken.
    #[inline(always)]
    fn visit(&self, q: &[f64; N], best: &mut Best, seen: &std::ops::Range<usize>) {
        // Depth ≤ ⌈log₂(len / LEAF)⌉ < 64, and the stack holds at most depth + 1 nodes.
        let mut stack = [(0usize, 0usize, 0usize); 64];
        stack[0] = (0, 0, self.ids.len());
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let (node, lo, hi) = stack[top];
            let nd = &self.nodes[node];
            if box_distance(&nd.lo, &nd.hi, q) > best.tau {
                continue;
            }
            if hi - lo <= LEAF {
                // The parts of the leaf outside the points already offered.
                let (a, b) = (lo.max(seen.start).min(hi), hi.min(seen.end).max(lo));
                if a < b {
                    best.scan(&self.points[lo..a], &self.ids[lo..a], q);
                    best.scan(&self.points[b..hi], &self.ids[b..hi], q);
                } else {
                    best.scan(&self.points[lo..hi], &self.ids[lo..hi], q);
                }
                continue;
            }
            let mid = lo + (hi - lo) / 2;
            let (left, right) = ((2 * node + 1, lo, mid), (2 * node + 2, mid, hi));
            let (near, far) = if q[nd.axis] < nd.value { (left, right) } else { (right, left) };
            stack[top] = far;
            stack[top + 1] = near;
            top += 2;
        }
    }
}

/// Recursive median split of `items` for node `node`, recording its box and split.
fn split<const N: usize>(items: &mut [([f64; N], usize)], node: usize, nodes: &mut Vec<Node<N>>) {
    let mut lo = [f64::INFINITY; N];
    let mut hi = [f64::NEG_INFINITY; N];
    for (p, _) in items.iter() {
        for i in 0..N {
            lo[i] = lo[i].min(p[i]);
            hi[i] = hi[i].max(p[i]);
        }
    }
    if nodes.len() <= node {
        nodes.resize(node + 1, Node { lo, hi, axis: 0, value: 0.0 });
    }
    nodes[node] = Node { lo, hi, axis: 0, value: 0.0 };
    if items.len() <= LEAF {
        return;
    }
    let axis = (0..N).fold(0, |a, i| if hi[i] - lo[i] > hi[a] - lo[a] { i } else { a });
    let mid = items.len() / 2;
    items.select_nth_unstable_by(mid, |a, b| a.0[axis].total_cmp(&b.0[axis]));
    (nodes[node].axis, nodes[node].value) = (axis, items[mid].0[axis]);
    let (left, right) = items.split_at_mut(mid);
    split(left, 2 * node + 1, nodes);
    split(right, 2 * node + 2, nodes);
}

/// A lower bound on [`squared_distance`] from `q` to any point in the box `[lo, hi]`.
///
/// Per axis the gap `fl(lo − q)` or `fl(q − hi)`: `fl(x − q)` is monotone in `x`, so no
/// point of the box is nearer on that axis in floating point either; summed in coordinate
/// order like the distance, and rounding is monotone in each term, so the bound never
/// exceeds a point's computed distance. Pruning only on `bound > tau` is therefore exact,
/// ties included.
#[inline(always)]
fn box_distance<const N: usize>(lo: &[f64; N], hi: &[f64; N], q: &[f64; N]) -> f64 {
    let gap = |i: usize| (lo[i] - q[i]).max(q[i] - hi[i]).max(0.0);
    let mut s = gap(0) * gap(0);
    for i in 1..N {
        s += gap(i) * gap(i);
    }
    s
}

/// `Σ_i (p_i − q_i)²`, summed in coordinate order (the order of [`super::distance`]).
#[inline(always)]
pub(super) fn squared_distance<const N: usize>(p: &[f64; N], q: &[f64; N]) -> f64 {
    let mut s = (p[0] - q[0]) * (p[0] - q[0]);
    for i in 1..N {
        s += (p[i] - q[i]) * (p[i] - q[i]);
    }
    s
}

/// The first `N` entries of `v` as an array (`N ≤ MAX_STATE ≤ v.len()`).
#[inline(always)]
pub(super) fn to_array<const N: usize>(v: &[f64]) -> [f64; N] {
    debug_assert!(N <= MAX_STATE);
    let mut a = [0.0; N];
    a.copy_from_slice(&v[..N]);
    a
}
