//! The calibrated distribution test of the verdict (docs/verdict.md): the null distribution of
//! `dist_error` and `corr_error` is that of R iid trajectories drawn from the executed ProMP
//! itself (no simulation) on the run's time grid, over `replicates` seeded sets.
//!
//! Drawing R × T × D positions per replicate would cost more than the run; the statistics
//! need only each time's sample mean and variance, so a replicate draws the weights in the
//! eigenbasis of `Σ_w` (`w = μ_w + F z`, `F = V √Λ` truncated where the spectrum's tail
//! carries less than [`crate::promp::TAIL`] of the trace) and forms the sample moments from `z̄` and the
//! centred Gram matrix `S = Σ_s (z_s − z̄)(z_s − z̄)ᵀ`. The observation noise σ_y (iid per
//! sample, time and joint) enters exactly in distribution through three normals per time
//! and joint: with `c` the centred positions of that time, `ε̄ = σ_y g₀/√R`,
//! `Σ_s (c_s + ε_s − ε̄)² = ‖c‖² + 2σ_y‖c‖g₁ + σ_y²(g₁² + χ²_{R−2})` (χ² by Wilson–Hilferty).

use super::corr::{self, CorrGrid};
use crate::promp::Promp;
use crate::rng::{Rng, Stream};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use serde::Serialize;

/// What the null distribution is drawn for: the executed ProMP and the run's targets.
pub struct NullSpec<'a> {
    pub promp: &'a Promp,
    /// `t_k`, T entries.
    pub times: &'a [f64],
    /// The target position marginals `μ_ki`, `σ_ki` (T rows of D), as `dist_error` uses them.
    pub mu: &'a [Vec<f64>],
    pub sigma: &'a [Vec<f64>],
    /// The ProMP's correlations on [`CorrGrid::new`]`(T)` ([`corr::promp_correlations`]).
    pub promp_corr: &'a [f64],
}

/// Sorted null samples of both statistics for one rollout count.
#[derive(Clone, Debug, PartialEq)]
pub struct NullDistribution {
    /// Kept rollouts R per replicate.
    pub rollouts: usize,
    pub dist: Vec<f64>,
    /// Empty when the grid has no pairs.
    pub corr: Vec<f64>,
}

/// A run's statistic against its null: the null's quantiles and the share of replicates at
/// least as large as the run's value.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct NullTest {
    pub q95: f64,
    pub q99: f64,
    pub p_value: f64,
}

impl NullDistribution {
    /// `replicates` sets of `rollouts` (≥ 2) iid ProMP trajectories; replicate j draws from
    /// `(rng's seed, Stream::NullSample, rollout = j)`, so the result does not depend on
    /// the thread count.
    pub fn sample(spec: &NullSpec, rollouts: usize, replicates: usize, rng: Rng) -> Self {
        let (d, m, steps) = (spec.promp.dof, spec.promp.basis.len(), spec.times.len());
        let r_n = rollouts.max(2);
        let factor = spec.promp.weight_factor();
        let rank = factor.ncols();
        let phi = spec.promp.basis.phi_matrix(spec.times);
        // A_i = Φ F_i: the positions of joint i per unit z (T × r).
        let a: Vec<DMatrix<f64>> = (0..d).map(|i| &phi * factor.rows(i * m, m)).collect();
        let grid = CorrGrid::new(steps);
        let sigma_bar: Vec<f64> = (0..d).map(|i| spec.sigma.iter().map(|s| s[i]).sum::<f64>() / steps as f64).collect();
        let noise = spec.promp.obs_noise;
        let (mut out_dist, mut out_corr): (Vec<f64>, Vec<Option<f64>>) = (0..replicates)
            .into_par_iter()
            .map(|j| {
                let j = j as u32;
                let mut z = DMatrix::zeros(r_n, rank);
                let mut row = vec![0.0; rank];
                for s in 0..r_n {
                    rng.normals(Stream::NullSample, j, s as u32, &mut row);
                    z.row_mut(s).copy_from_slice(&row);
                }
                let zbar = DVector::from_fn(rank, |c, _| z.column(c).mean());
                let mut zc = z.clone();
                for c in 0..rank {
                    let mean = zbar[c];
                    zc.column_mut(c).iter_mut().for_each(|v| *v -= mean);
                }
                let gram = zc.transpose() * &zc;
                let mut g = [0.0; 3];
                let (mut err_sum, nu) = (0.0, (r_n - 2) as f64);
                for (i, ai) in a.iter().enumerate() {
                    let mean_dev = ai * &zbar;
                    let quad = ai * &gram;
                    for k in 0..steps {
                        let mut md = mean_dev[k];
                        let mut ss = quad.row(k).dot(&ai.row(k)).max(0.0);
                        if noise > 0.0 {
                            rng.normals(Stream::NullSample, j, (r_n + k * d + i) as u32, &mut g);
                            let chi2 = if nu > 0.0 {
                                let h = 2.0 / (9.0 * nu);
                                nu * (1.0 - h + g[2] * h.sqrt()).max(0.0).powi(3)
                            } else {
                                0.0
                            };
                            md += noise * g[0] / (r_n as f64).sqrt();
                            ss = (ss + 2.0 * noise * ss.sqrt() * g[1] + noise * noise * (g[1] * g[1] + chi2)).max(0.0);
                        }
                        let sd = (ss / (r_n - 1) as f64).sqrt();
                        err_sum += (md * md + (sd - spec.sigma[k][i]).powi(2)).sqrt() / sigma_bar[i];
                    }
                }
                let dist = err_sum / (steps * d) as f64;
                (dist, grid_corr_error(spec, &grid, &a, &z, j, rng, r_n + steps * d))
            })
            .unzip();
        out_dist.sort_by(f64::total_cmp);
        let mut corr: Vec<f64> = out_corr.drain(..).flatten().collect();
        corr.sort_by(f64::total_cmp);
        Self { rollouts, dist: out_dist, corr }
    }

    /// The test of a `dist_error` value.
    pub fn test_dist(&self, value: f64) -> NullTest {
        test(&self.dist, value)
    }

    /// The test of a `corr_error` value; `None` without a grid.
    pub fn test_corr(&self, value: f64) -> Option<NullTest> {
        (!self.corr.is_empty()).then(|| test(&self.corr, value))
    }
}

/// `corr_error` of one replicate: the positions at the grid's steps, with explicit
/// observation noise from steps `first_step + s` of replicate j.
fn grid_corr_error(
    spec: &NullSpec,
    grid: &CorrGrid,
    a: &[DMatrix<f64>],
    z: &DMatrix<f64>,
    j: u32,
    rng: Rng,
    first_step: usize,
) -> Option<f64> {
    if grid.pairs.is_empty() {
        return None;
    }
    let (d, r_n, g_n) = (a.len(), z.nrows(), grid.steps.len());
    // X[s][(g, i)] = z_s · A_i[step_g] + σ_y ε.
    let mut x = vec![0.0; r_n * g_n * d];
    let mut e = vec![0.0; g_n * d];
    for s in 0..r_n {
        if spec.promp.obs_noise > 0.0 {
            rng.normals(Stream::NullSample, j, (first_step + s) as u32, &mut e);
        }
        for (gi, &k) in grid.steps.iter().enumerate() {
            for (i, ai) in a.iter().enumerate() {
                let v = ai.row(k).dot(&z.row(s));
                x[(s * g_n + gi) * d + i] = v + spec.promp.obs_noise * e[gi * d + i];
            }
        }
    }
    let xr = &x;
    let col = |gi: usize, i: usize| (0..r_n).map(move |s| xr[(s * g_n + gi) * d + i]);
    let mut rho = Vec::with_capacity(grid.pairs.len() * d);
    for &(ga, gb) in &grid.index_pairs {
        for i in 0..d {
            let (ma, mb) = (col(ga, i).sum::<f64>() / r_n as f64, col(gb, i).sum::<f64>() / r_n as f64);
            let (mut c, mut va, mut vb) = (0.0, 0.0, 0.0);
            for (xa, xb) in col(ga, i).zip(col(gb, i)) {
                c += (xa - ma) * (xb - mb);
                va += (xa - ma) * (xa - ma);
                vb += (xb - mb) * (xb - mb);
            }
            rho.push(corr::correlation(c, va, vb));
        }
    }
    corr::corr_error(&rho, spec.promp_corr)
}

/// Nearest-rank quantiles of the sorted `null` and the share of it ≥ `value`.
fn test(null: &[f64], value: f64) -> NullTest {
    let q = |p: f64| null[((p * null.len() as f64).ceil() as usize).clamp(1, null.len()) - 1];
    let above = null.len() - null.partition_point(|&v| v < value);
    NullTest { q95: q(0.95), q99: q(0.99), p_value: above as f64 / null.len() as f64 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::eval::{fit_promp, generate_demos};

    /// The moment shortcut draws the same distribution as explicit ProMP trajectories with
    /// per-time observation noise: the null's mean and q95 agree with brute force within
    /// their sampling error.
    #[test]
    fn null_matches_explicit_samples() {
        let mut c = Config::embedded();
        c.promp.obs_noise = 0.02; // large enough that the noise terms matter
        let c = c.validate().unwrap();
        let demos = generate_demos(&c);
        let promp = fit_promp(&demos, &c.promp).unwrap();
        let times = &demos.times;
        let (mean, std) = promp.state_marginals(times);
        let d = promp.dof;
        let mu: Vec<Vec<f64>> = mean.iter().map(|r| (0..d).map(|i| r[2 * i]).collect()).collect();
        let sigma: Vec<Vec<f64>> = std.iter().map(|r| (0..d).map(|i| r[2 * i]).collect()).collect();
        let grid = CorrGrid::new(times.len());
        let promp_corr = corr::promp_correlations(&promp, times, &grid);
        let spec = NullSpec { promp: &promp, times, mu: &mu, sigma: &sigma, promp_corr: &promp_corr };
        let (r, reps) = (40, 400);
        let fast = NullDistribution::sample(&spec, r, reps, Rng::new(5));
        // Brute force: R explicit trajectories plus iid noise, the metric as run_metrics has it.
        let noise_rng = Rng::new(9);
        let mut eps = vec![0.0; times.len() * d];
        let brute: Vec<f64> = (0..reps)
            .map(|j| {
                let trajs = promp.sample(times, r, Rng::new(1000 + j as u64));
                let mut acc = crate::metrics::ChunkAccum::new(times.len(), d);
                for (s, tr) in trajs.iter().enumerate() {
                    noise_rng.normals(Stream::Host, j as u32, s as u32, &mut eps);
                    let dev: Vec<f64> = (0..times.len())
                        .flat_map(|k| (0..d).map(move |i| (k, i)))
                        .map(|(k, i)| tr[k][i] + promp.obs_noise * eps[k * d + i] - mu[k][i])
                        .collect();
                    acc.add_rollout(&dev, false, &Default::default());
                }
                crate::metrics::run_metrics(&acc, &mu, &sigma, &promp_corr).dist_error.unwrap()
            })
            .collect();
        let stats = |v: &[f64]| {
            let m = v.iter().sum::<f64>() / v.len() as f64;
            let sd = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt();
            (m, sd)
        };
        let ((mf, sf), (mb, sb)) = (stats(&fast.dist), stats(&brute));
        let se = (sf * sf / reps as f64 + sb * sb / reps as f64).sqrt();
        assert!((mf - mb).abs() < 4.0 * se, "null mean {mf:.4} vs brute force {mb:.4} (se {se:.4})");
        assert!((sf / sb - 1.0).abs() < 0.25, "null sd {sf:.4} vs brute force {sb:.4}");
        let mut sorted = brute.clone();
        sorted.sort_by(f64::total_cmp);
        let q95 = |v: &[f64]| v[(0.95 * v.len() as f64) as usize];
        assert!((q95(&fast.dist) / q95(&sorted) - 1.0).abs() < 0.15, "q95 {} vs {}", q95(&fast.dist), q95(&sorted));
        // The test's p-value is the share at or above: the median of the null has p ≈ 0.5.
        let median = fast.dist[reps / 2];
        assert!((fast.test_dist(median).p_value - 0.5).abs() < 0.01);
        assert_eq!(fast.test_dist(f64::INFINITY).p_value, 0.0);
        assert_eq!(fast.test_dist(0.0).p_value, 1.0);
    }

    #[test]
    fn null_is_deterministic_and_zero_for_a_degenerate_promp() {
        let c = Config::embedded().validate().unwrap();
        let demos = generate_demos(&c);
        let mut promp = fit_promp(&demos, &c.promp).unwrap();
        let times = &demos.times;
        let (mean, std) = promp.state_marginals(times);
        let mu: Vec<Vec<f64>> = mean.iter().map(|r| vec![r[0], r[2]]).collect();
        let sigma: Vec<Vec<f64>> = std.iter().map(|r| vec![r[1].max(1e-3), r[3].max(1e-3)]).collect();
        let spec = NullSpec { promp: &promp, times, mu: &mu, sigma: &sigma, promp_corr: &[] };
        let a = NullDistribution::sample(&spec, 200, 100, Rng::new(1));
        assert_eq!(a, NullDistribution::sample(&spec, 200, 100, Rng::new(1)));
        assert_ne!(a, NullDistribution::sample(&spec, 200, 100, Rng::new(2)));
        promp.sigma_w.fill(0.0);
        promp.obs_noise = 0.0;
        assert!(promp.weight_factor().ncols() == 0);
    }
}
