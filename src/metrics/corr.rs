//! `corr_error` (docs/verdict.md): how well the rollouts reproduce the ProMP's correlation of
//! each joint's position across time, on a fixed grid of time pairs. `dist_error` sees the
//! per-time marginals only; a controller can match every marginal and none of the
//! correlations.

use super::ChunkAccum;
use crate::promp::Promp;

/// Where in `[0, duration]` the grid's times lie, as fractions of the last step.
pub const GRID_FRACTIONS: [f64; 5] = [0.1, 0.3, 0.5, 0.7, 0.9];

/// The time grid of `corr_error`: distinct steps and every pair of them (a < b).
#[derive(Clone, Debug, PartialEq)]
pub struct CorrGrid {
    /// Step indices, increasing.
    pub steps: Vec<usize>,
    /// Pairs of step indices `(a, b)`, a < b, in lexicographic order.
    pub pairs: Vec<(usize, usize)>,
    /// The same pairs as positions in `steps`.
    pub index_pairs: Vec<(usize, usize)>,
}

impl CorrGrid {
    /// The grid of a run of `steps` time steps (fewer than two distinct steps: no pairs).
    pub fn new(steps: usize) -> Self {
        let last = steps.saturating_sub(1) as f64;
        let mut at: Vec<usize> = GRID_FRACTIONS.iter().map(|f| (f * last).round() as usize).collect();
        at.dedup();
        let index_pairs: Vec<(usize, usize)> =
            (0..at.len()).flat_map(|i| (i + 1..at.len()).map(move |j| (i, j))).collect();
        Self { pairs: index_pairs.iter().map(|&(i, j)| (at[i], at[j])).collect(), index_pairs, steps: at }
    }
}

/// The ProMP's correlations `ρ(q_i(t_a), q_i(t_b))` of every pair and joint (pair-major,
/// pairs × D), from `Σ_w` and σ_y (the observation noise adds to the variances only).
pub fn promp_correlations(promp: &Promp, times: &[f64], grid: &CorrGrid) -> Vec<f64> {
    let (d, m) = (promp.dof, promp.basis.len());
    let phi: Vec<Vec<f64>> = grid.steps.iter().map(|&k| promp.basis.eval(times[k]).phi).collect();
    let noise = promp.obs_noise * promp.obs_noise;
    let cov = |i: usize, a: &[f64], b: &[f64]| -> f64 {
        let block = promp.sigma_w.view((i * m, i * m), (m, m));
        let (va, vb) = (nalgebra::DVectorView::from_slice(a, m), nalgebra::DVectorView::from_slice(b, m));
        va.dot(&(block * vb))
    };
    let mut out = Vec::with_capacity(grid.pairs.len() * d);
    for &(a, b) in &grid.index_pairs {
        for i in 0..d {
            let (pa, pb) = (&phi[a], &phi[b]);
            let (vaa, vbb) = (cov(i, pa, pa) + noise, cov(i, pb, pb) + noise);
            out.push(correlation(cov(i, pa, pb), vaa, vbb));
        }
    }
    out
}

/// `c / √(va·vb)`, 0 where a variance vanishes.
pub(super) fn correlation(c: f64, va: f64, vb: f64) -> f64 {
    let den = (va * vb).sqrt();
    if den > 0.0 { (c / den).clamp(-1.0, 1.0) } else { 0.0 }
}

/// The sample correlations of the kept rollouts (pair-major, pairs × D); `None` without
/// cross sums (GPU) or with fewer than 3 kept rollouts.
pub fn rollout_correlations(acc: &ChunkAccum, grid: &CorrGrid, dof: usize) -> Option<Vec<f64>> {
    let cross = acc.cross.as_ref()?;
    if acc.kept < 3 {
        return None;
    }
    let n = acc.kept as f64;
    let var = |k: usize, i: usize| {
        let s = acc.sum[k * dof + i];
        acc.sumsq[k * dof + i] - s * s / n
    };
    let mut out = Vec::with_capacity(grid.pairs.len() * dof);
    for (p, &(a, b)) in grid.pairs.iter().enumerate() {
        for i in 0..dof {
            let c = cross[p * dof + i] - acc.sum[a * dof + i] * acc.sum[b * dof + i] / n;
            out.push(correlation(c, var(a, i), var(b, i)));
        }
    }
    Some(out)
}

/// Mean absolute difference of two correlation lists; `None` when they are empty.
pub fn corr_error(rollouts: &[f64], promp: &[f64]) -> Option<f64> {
    (!promp.is_empty())
        .then(|| rollouts.iter().zip(promp).map(|(a, b)| (a - b).abs()).sum::<f64>() / promp.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_of_the_default_run() {
        let g = CorrGrid::new(301);
        assert_eq!(g.steps, vec![30, 90, 150, 210, 270]);
        assert_eq!(g.pairs.len(), 10);
        assert_eq!(g.pairs[0], (30, 90));
        assert!(CorrGrid::new(1).pairs.is_empty());
    }
}
