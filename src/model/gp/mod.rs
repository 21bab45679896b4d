//! Gaussian-process inverse dynamics (thesis §4.4, A.6; docs/math.md §10).
//!
//! One GP per joint, `u_i = g_i(y, q̈)`, input `x = [y; q̈]` of `d = 3D` values: the state in
//! the system's interleaved order `[q_1, q̇_1, …, q_D, q̇_D]`, then the accelerations. Samples
//! come from [`Samples`](super::Samples): `q̈_i` is the velocity row `ẏ[2i + 1]` of the
//! forward difference `(y_{k+1} − y_k)/dt`, the step-average acceleration that the held `u_k`
//! produced from `y_k` (the thesis pairs `y_i` with `q̈_{i+1}`; here the GP uses the same
//! forward difference as the linear models, docs/math.md §10).
//!
//! **GP** ([`GpRegression`]). Kernel `k(x, x') = σ_f² exp(−½ Σ_j (x_j − x'_j)²/ℓ_j²)` plus
//! `σ_n²` on the diagonal, zero prior mean, in standardised units ([`Standardisation`]: each
//! input and the target to zero mean and unit population sd over the conditioning set). Fit:
//! `C = K + σ_n² I = L Lᵀ`, `α = C⁻¹ y`; mean `k*ᵀ α`, latent variance `σ_f² − ‖L⁻¹ k*‖²`.
//!
//! **Hyperparameters** ([`hyper`]). Maximise the log marginal likelihood on a random subset of
//! `subset_per_dim · d = 250 d` samples (thesis §4.4; all if fewer), by L-BFGS (`argmin` 0.11,
//! Moré–Thuente line search, `Vec<f64>` backend) on the analytic gradient in log-parameters,
//! bounded to a box by a logistic map, from `1 + restarts` deterministic starts (the neutral
//! start, then draws from [`PhiloxRng`](crate::rng::PhiloxRng)). The thesis ran NLopt's derivative-free PRAXIS; with
//! the analytic gradient L-BFGS needs 30–130 evaluations per start on the pendulum data (as
//! scikit-learn's L-BFGS-B does on the same data and reaches the same optimum). Independent
//! searches (joints × starts) run in parallel on rayon; each is sequential inside, so the result
//! does not depend on the thread count.
//!
//! **Linear algebra.** The Cholesky factor and the inverse `C⁻¹` (the LML gradient needs it)
//! use `faer` 0.24, sequential. Measured here (one core of this machine, SPD `n × n`): nalgebra
//! 0.34's Cholesky + inverse take 0.24 s + 2.1 s at n = 1500 and 2.5 s + 11.3 s at n = 3000,
//! faer's 0.05 s + 0.09 s and 0.20 s + 0.38 s. At 250·d samples of the quad-pendulum (n = 3000)
//! that is the difference between ~0.6 s and ~14 s per LML evaluation.
//!
//! **Cost** (`cargo run --release --example gp_fit_time -- double|quad`, 2 cores shared with
//! other builds): double pendulum, 1500 samples (d = 6), 2 joints × 3 starts: 41–51 s, 432
//! LML evaluations (scikit-learn on the same data and box: 376 s, same optimum); quad pendulum,
//! 3000 samples (d = 12), 4 × 3 starts: 676 s, 1287 evaluations of ~1.1 s; one start per joint
//! (`restarts = 0`, the same optimum on this data) 161 s. A query costs `D · n` exponentials:
//! 24 µs (double, 1500) and 144 µs (quad, 3000) (`cargo bench --bench hot_paths -- gp_inverse`).
//!
//! **Conditioning set.** A GP's fit is `O(n³)` and its query `O(n d)`, so the model conditions
//! on at most `max_samples` (default 3000) samples: a uniform reservoir sample (Algorithm R,
//! seeded) of every sample offered so far, so no region of the data is favoured and memory is
//! bounded. 3000 ≥ 250·d up to the quad-pendulum (d = 12), so the hyperparameter subset is
//! always drawn from the samples the GP conditions on; its factor costs ~0.2 s and 72 MB.
//!
//! **Online** ([`GpInverseDynamics::extend`]): new samples enter the reservoir; the joints are
//! re-conditioned (one Cholesky each) at the current hyperparameters and standardisation; every
//! `reoptimise_every`-th extension re-standardises and re-searches the hyperparameters,
//! warm-started from the current ones with no random restart. So an extension costs
//! `D · n³/3` flops, the re-search one L-BFGS run per joint.

mod controller;
pub mod hyper;
mod inverse;
mod regression;

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_reference;

pub use hyper::{GpHyper, HyperBounds, HyperFit, SearchProgress, SearchWatch, Unwatched};
pub use inverse::GpInverseDynamics;
pub use regression::{GpRegression, Standardisation};

use serde::{Deserialize, Serialize};

/// Errors of GP learning; wrapped by [`ModelError::Gp`](super::ModelError::Gp).
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GpError {
    #[error("the GP needs at least {needed} samples (its number of hyperparameters) but has {have}")]
    TooFewSamples { needed: usize, have: usize },
    #[error("GP sample {index} is not finite")]
    NonFiniteSample { index: usize },
    #[error("GP input of length {got} where {expected} was expected")]
    InputLength { expected: usize, got: usize },
    #[error(
        "the GP covariance is not positive definite at signal sd {signal_sd:e}, noise sd {noise_sd:e} (raise model.gp.bounds.noise_sd)"
    )]
    NotPositiveDefinite { signal_sd: f64, noise_sd: f64 },
    #[error("model.gp.{field}: {reason}")]
    InvalidConfig { field: &'static str, reason: &'static str },
    #[error("GP hyperparameter search failed: {0}")]
    Optimiser(String),
    /// The watch of the search asked it to stop ([`hyper::SearchWatch::cancelled`]).
    #[error("the GP hyperparameter search was interrupted")]
    Cancelled,
}

/// Settings of the GP inverse dynamics (a `[model.gp]` TOML table; keys left out keep the
/// defaults below).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GpConfig {
    /// Size of the hyperparameter subset per input dimension (thesis: 250), ≥ 1.
    pub subset_per_dim: usize,
    /// Most samples a GP conditions on (the reservoir's size), ≥ 1.
    pub max_samples: usize,
    /// Random starts of the hyperparameter search besides the neutral one.
    pub restarts: usize,
    /// L-BFGS iterations per start, ≥ 1.
    pub max_iters: u64,
    /// Online: re-search the hyperparameters on every k-th [`GpInverseDynamics::extend`]
    /// (0: never; the others only re-condition).
    pub reoptimise_every: usize,
    /// Which acceleration each demonstrated torque is paired with.
    pub label: GpLabel,
    /// Box of the hyperparameter search.
    pub bounds: HyperBounds,
}

/// The acceleration label of a GP sample (`model.gp.label`, docs/math.md §10).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GpLabel {
    /// `u_k` with `(q̇_{k+1} − q̇_k)/dt`, the step-average acceleration of its own step.
    #[default]
    Step,
    /// `u_k` with `(q̇_{k+2} − q̇_{k+1})/dt`, the acceleration one step later (a literal
    /// reading of the thesis' `D = {(u_i, [y_i, q̈_{i+1}])}`).
    Next,
}

impl GpLabel {
    /// Steps between a torque and the acceleration it is paired with.
    pub fn lag(self) -> usize {
        match self {
            GpLabel::Step => 0,
            GpLabel::Next => 1,
        }
    }
}

impl Default for GpConfig {
    fn default() -> Self {
        Self {
            subset_per_dim: 250,
            max_samples: 3000,
            restarts: 2,
            max_iters: 200,
            reoptimise_every: 4,
            label: GpLabel::Step,
            bounds: HyperBounds::default(),
        }
    }
}

impl GpConfig {
    /// `subset_per_dim`, `max_samples`, `max_iters` ≥ 1 and a valid box.
    pub fn validate(&self) -> Result<(), GpError> {
        let positive = [
            ("subset_per_dim", self.subset_per_dim as u64),
            ("max_samples", self.max_samples as u64),
            ("max_iters", self.max_iters),
        ];
        if let Some(&(field, _)) = positive.iter().find(|(_, v)| *v == 0) {
            return Err(GpError::InvalidConfig { field, reason: "must be at least 1" });
        }
        self.bounds.validate()
    }
}
