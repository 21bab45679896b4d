//! One GP regression `f: R^d → R`: standardisation, conditioning on data at fixed
//! hyperparameters, and prediction (mean and latent variance).

use faer::Mat;
use faer::Par;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use rand::seq::index;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::hyper::{self, GpHyper, HyperFit, best_of, draw_starts, search_from};
use super::{GpConfig, GpError};
use crate::rng::PhiloxRng;

/// Affine maps of the raw inputs and target onto the GP's standardised units.
///
/// Input `j`: `(x_j − x_mean[j]) / x_scale[j]`; target: `(y − y_mean) / y_scale`. Means and
/// scales are the population mean and sd (divisor `n`, numpy's `ddof = 0`, as scikit-learn's
/// `normalize_y`) of the data a GP conditions on; an sd `≤ 1e-12 · max(1, |mean|)` (a constant
/// column, up to the rounding of its mean) becomes 1, so that column stays constant instead of
/// being blown up.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Standardisation {
    /// Input means (d).
    pub x_mean: Vec<f64>,
    /// Input sds (d), `> 0`.
    pub x_scale: Vec<f64>,
    pub y_mean: f64,
    /// `> 0`.
    pub y_scale: f64,
}

/// Population mean and sd of `values`, sd floored as in [`Standardisation`].
fn mean_sd(values: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let n = values.clone().count().max(1) as f64;
    let mean = values.clone().sum::<f64>() / n;
    let sd = (values.map(|v| (v - mean) * (v - mean)).sum::<f64>() / n).sqrt();
    (mean, if sd > 1e-12 * mean.abs().max(1.0) { sd } else { 1.0 })
}

impl Standardisation {
    /// Of inputs `x` (n × `dim` row-major) and targets `y` (n), assumed finite.
    pub fn of(x: &[f64], y: &[f64], dim: usize) -> Self {
        let (x_mean, x_scale) = (0..dim).map(|j| mean_sd(x.iter().skip(j).step_by(dim).copied())).unzip();
        let (y_mean, y_scale) = mean_sd(y.iter().copied());
        Self { x_mean, x_scale, y_mean, y_scale }
    }

    /// Standardised copies of `x` (n × d) and `y` (n).
    pub fn apply(&self, x: &[f64], y: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let d = self.x_mean.len();
        let mut xs = x.to_vec();
        for row in xs.chunks_exact_mut(d) {
            for ((v, m), s) in row.iter_mut().zip(&self.x_mean).zip(&self.x_scale) {
                *v = (*v - m) / s;
            }
        }
        (xs, y.iter().map(|v| (v - self.y_mean) / self.y_scale).collect())
    }
}

/// Checks `x` (n × `dim`) against `y` (n): lengths, `n ≥ dim + 2` (no fewer samples than
/// hyperparameters), every value finite (`NonFiniteSample` with the first bad row).
pub fn check_data(x: &[f64], y: &[f64], dim: usize) -> Result<(), GpError> {
    if dim == 0 || x.len() != y.len() * dim {
        return Err(GpError::InputLength { expected: y.len() * dim.max(1), got: x.len() });
    }
    if y.len() < dim + 2 {
        return Err(GpError::TooFewSamples { needed: dim + 2, have: y.len() });
    }
    for (index, (row, t)) in x.chunks_exact(dim).zip(y).enumerate() {
        if !t.is_finite() || !row.iter().all(|v| v.is_finite()) {
            return Err(GpError::NonFiniteSample { index });
        }
    }
    Ok(())
}

/// A GP conditioned on `n` samples: squared-exponential ARD kernel plus noise, in the
/// standardised units of its [`Standardisation`].
///
/// Memory `n² · 8` bytes (the Cholesky factor, kept for the variance) plus `n (d + 1)` floats.
#[derive(Clone, Debug)]
pub struct GpRegression {
    dim: usize,
    standardisation: Standardisation,
    hyper: GpHyper,
    /// `w_j = 1 / (x_scale_j ℓ_j)`: a raw input difference times `w_j` is the difference in
    /// length scales.
    w: Vec<f64>,
    /// `z_aj = (x_aj − x_mean_j) w_j`, n × d row-major.
    z: Vec<f64>,
    /// `y_scale σ_f² α_a`, `α = C⁻¹ y_std`: the mean is `y_mean + Σ_a coef_a exp(−½‖z* − z_a‖²)`.
    coef: Vec<f64>,
    /// `L` of `C = L Lᵀ` (lower triangle).
    chol: Mat<f64>,
    lml: f64,
}

impl GpRegression {
    /// Conditions on raw inputs `x` (n × `dim` row-major) and targets `y` (n) at fixed
    /// `hyper` and `standardisation`: one Cholesky factor, `O(n³/3)`.
    ///
    /// Errors: `InputLength` if `x` is not `n × dim` or `hyper` or `standardisation` is not of
    /// dimension `dim`, `TooFewSamples` below `dim + 2` samples, `NonFiniteSample` with the first
    /// row holding a non-finite value, `NotPositiveDefinite` if `C` does not factor (`σ_n` far
    /// too small).
    pub fn condition(
        x: &[f64],
        y: &[f64],
        dim: usize,
        standardisation: Standardisation,
        hyper: GpHyper,
    ) -> Result<Self, GpError> {
        check_data(x, y, dim)?;
        for got in [hyper.dim(), standardisation.x_mean.len(), standardisation.x_scale.len()] {
            if got != dim {
                return Err(GpError::InputLength { expected: dim, got });
            }
        }
        let (xs, ys) = standardisation.apply(x, y);
        let w: Vec<f64> =
            standardisation.x_scale.iter().zip(&hyper.length_scales).map(|(s, l)| 1.0 / (s * l)).collect();
        let mut z = xs;
        for row in z.chunks_exact_mut(dim) {
            for ((v, s), wj) in row.iter_mut().zip(&standardisation.x_scale).zip(&w) {
                // xs is (x − mean)/s; times s·w_j gives (x − mean)·w_j.
                *v *= s * wj;
            }
        }
        let sf2 = hyper.signal_sd * hyper.signal_sd;
        let chol = hyper::factor_covariance(&z, dim, sf2, hyper.noise_sd * hyper.noise_sd)?;
        let alpha = hyper::solve(&chol, &ys);
        let lml = hyper::lml_from_factor(&chol, &ys, &alpha);
        let coef = alpha.iter().map(|a| standardisation.y_scale * sf2 * a).collect();
        Ok(Self { dim, standardisation, hyper, w, z, coef, chol, lml })
    }

    /// Standardises, searches the hyperparameters on a random subset of
    /// `cfg.subset_per_dim · dim` samples (all if fewer) from `1 + cfg.restarts` starts (in
    /// parallel), then conditions on all samples. Draws from `rng`: the subset, then the starts.
    pub fn fit(
        x: &[f64],
        y: &[f64],
        dim: usize,
        cfg: &GpConfig,
        rng: &mut PhiloxRng,
    ) -> Result<(Self, HyperFit), GpError> {
        cfg.validate()?;
        check_data(x, y, dim)?;
        let standardisation = Standardisation::of(x, y, dim);
        let subset = hyper_subset(y.len(), cfg.subset_per_dim * dim, rng);
        let (xs, ys) = gather(x, y, dim, &subset);
        let (xs, ys) = standardisation.apply(&xs, &ys);
        let starts = draw_starts(dim, cfg.restarts, &cfg.bounds, rng);
        let fits = starts.par_iter().map(|s| search_from(&xs, &ys, &cfg.bounds, s, cfg.max_iters)).collect();
        let best = best_of(fits)?;
        Ok((Self::condition(x, y, dim, standardisation, best.hyper.clone())?, best))
    }

    /// Posterior mean at the raw input `x` (length d), in target units. `O(n d)`, no allocation;
    /// a non-finite `x` gives a non-finite mean.
    pub fn predict(&self, x: &[f64]) -> f64 {
        debug_assert_eq!(x.len(), self.dim);
        let mut acc = 0.0;
        for (za, c) in self.z.chunks_exact(self.dim).zip(&self.coef) {
            acc += c * (-0.5 * self.distance_sq(x, za)).exp();
        }
        self.standardisation.y_mean + acc
    }

    /// Posterior mean and variance of the latent `f(x)` (without the noise `σ_n²`; add
    /// `(y_scale σ_n)²` for a new observation), target units. `O(n²)`, allocates `n` floats.
    pub fn predict_with_variance(&self, x: &[f64]) -> (f64, f64) {
        let sf2 = self.hyper.signal_sd * self.hyper.signal_sd;
        let k = Mat::<f64>::from_fn(self.len(), 1, |a, _| {
            sf2 * (-0.5 * self.distance_sq(x, &self.z[a * self.dim..(a + 1) * self.dim])).exp()
        });
        let mut v = k;
        solve_lower_triangular_in_place(self.chol.as_ref(), v.as_mut(), Par::Seq);
        let explained: f64 = v.col_as_slice(0).iter().map(|t| t * t).sum();
        let scale = self.standardisation.y_scale;
        (self.predict(x), (sf2 - explained).max(0.0) * scale * scale)
    }

    /// `Σ_j ((x_j − x_mean_j) w_j − z_aj)²`.
    #[inline]
    fn distance_sq(&self, x: &[f64], za: &[f64]) -> f64 {
        let s = &self.standardisation;
        let mut r = 0.0;
        for j in 0..self.dim {
            let t = (x[j] - s.x_mean[j]) * self.w[j] - za[j];
            r += t * t;
        }
        r
    }

    /// LML (nats) of the standardised conditioning data at [`hyper`](Self::hyper).
    pub fn log_marginal_likelihood(&self) -> f64 {
        self.lml
    }

    pub fn hyper(&self) -> &GpHyper {
        &self.hyper
    }

    pub fn standardisation(&self) -> &Standardisation {
        &self.standardisation
    }

    /// Number of samples conditioned on.
    pub fn len(&self) -> usize {
        self.coef.len()
    }

    /// Never true: conditioning needs `dim + 2` samples.
    pub fn is_empty(&self) -> bool {
        self.coef.is_empty()
    }

    /// Input dimension `d`.
    pub fn dim(&self) -> usize {
        self.dim
    }
}

/// `min(n, size)` distinct indices of `0..n`, uniformly at random, in increasing order (so the
/// subset keeps the data's order and does not depend on how the draw is ordered).
pub fn hyper_subset(n: usize, size: usize, rng: &mut PhiloxRng) -> Vec<usize> {
    if size >= n {
        return (0..n).collect();
    }
    let mut idx = index::sample(rng, n, size).into_vec();
    idx.sort_unstable();
    idx
}

/// Rows `idx` of `x` (n × dim) and `y`.
pub fn gather(x: &[f64], y: &[f64], dim: usize, idx: &[usize]) -> (Vec<f64>, Vec<f64>) {
    let xs = idx.iter().flat_map(|&i| x[i * dim..(i + 1) * dim].iter().copied()).collect();
    (xs, idx.iter().map(|&i| y[i]).collect())
}
