//! Probabilistic Movement Primitives (thesis §2.3): a Gaussian over basis weights and the
//! state distribution it implies.
//!
//! Weight layout: `w = [w_joint1 (M); …; w_jointD (M)]`, DM entries. `Ψ_t` (2D × DM) has, in
//! block row i, the rows `φ(t)ᵀ` (position of joint i) and `φ̇(t)ᵀ` (its velocity), matching
//! the interleaved state `y = [q1, q̇1, …]`; `Ψ̇_t` has `φ̇(t)ᵀ` and `φ̈(t)ᵀ`.

pub mod basis;
pub mod fit;
mod ops;

pub use basis::Basis;

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PrompError {
    #[error("the ridge system ΦᵀΦ + λI is not positive definite (λ = {ridge}); use promp.ridge > 0")]
    SingularFit { ridge: f64 },
    #[error(
        "state covariance Σ_t is singular at step {step}: the demonstrations vary too little \
         there; raise promp.obs_noise or add demonstrations"
    )]
    SingularCovariance { step: usize },
    #[error(
        "cannot condition the ProMP on the via-point at t = {t}: the positions there do not vary; give it a std > 0"
    )]
    SingularConditioning { t: f64 },
    #[error("conditioning on the via-point at t = {t} s gives a ProMP that is not finite: its positions are too large")]
    ViaPointTooLarge { t: f64 },
    #[error("a via-point needs {expected} positions (one per joint), got {got}")]
    ViaPointJoints { expected: usize, got: usize },
    #[error("not a ProMP in fit's format: {reason}")]
    Json { reason: String },
    #[error(
        "a ProMP needs at least 2 demonstrations to learn its covariance Σ_w, got {n}: add demonstrations (demos.n)"
    )]
    TooFewDemonstrations { n: usize },
    #[error("promp.basis = {basis} basis functions on {steps} time steps cannot be fitted: use at most {steps}")]
    TooManyBasisFunctions { basis: usize, steps: usize },
    /// A width so small against the centres' spacing that the features are steps and their
    /// time derivative (the velocity rows of Ψ) is spikes of size ~1/h.
    #[error(
        "promp.width = {width:e} s² is too narrow for basis centres {spacing:.3e} s apart: use at least {min:.1e} (spacing² / 1000; the default is 0.2)"
    )]
    BasisTooNarrow { width: f64, spacing: f64, min: f64 },
    #[error("the ProMP's {what}: it cannot describe a distribution ({fix})")]
    Degenerate { what: &'static str, fix: &'static str },
    #[error("the fitted ProMP's {what} is not finite: the demonstrations' values are too large")]
    NonFinite { what: &'static str },
}

/// Eigen-directions of `Σ_w` whose variance sums to less than this share of its trace are
/// dropped by [`Promp::weight_factor`] (their effect on any statistic is below 1e-6 of σ).
pub const TAIL: f64 = 1e-12;

/// A ProMP over `dof` joints.
#[derive(Clone, Debug, PartialEq)]
pub struct Promp {
    pub basis: Basis,
    pub dof: usize,
    /// Mean weight vector `μ_w` (DM).
    pub mu_w: DVector<f64>,
    /// Maximum-likelihood weight covariance `Σ_w` (DM × DM).
    pub sigma_w: DMatrix<f64>,
    /// Observation noise σ_y: `Σ_t = Ψ_t Σ_w Ψ_tᵀ + σ_y² I`.
    pub obs_noise: f64,
}

/// `Ψ_t` and `Ψ̇_t` at one time.
pub struct Features {
    pub psi: DMatrix<f64>,
    pub psi_dot: DMatrix<f64>,
}

impl Promp {
    /// Fits the ProMP to `trajectories[demo][joint]` (T samples on `times`).
    pub fn fit(
        trajectories: &[Vec<Vec<f64>>],
        times: &[f64],
        basis: Basis,
        ridge: f64,
        obs_noise: f64,
    ) -> Result<Self, PrompError> {
        if trajectories.len() < 2 {
            return Err(PrompError::TooFewDemonstrations { n: trajectories.len() });
        }
        let dof = trajectories[0].len();
        let m = basis.len();
        if m > times.len() {
            return Err(PrompError::TooManyBasisFunctions { basis: m, steps: times.len() });
        }
        if let [c0, c1, ..] = basis.centres[..] {
            let spacing = c1 - c0;
            let min = spacing * spacing / 1000.0;
            if basis.width < min {
                return Err(PrompError::BasisTooNarrow { width: basis.width, spacing, min });
            }
        }
        let phi = basis.phi_matrix(times);
        let solver = fit::RidgeFit::new(phi, ridge)?;
        let weights: Vec<DVector<f64>> = trajectories
            .iter()
            .map(|demo| {
                let mut w = DVector::zeros(dof * m);
                for (i, tau) in demo.iter().enumerate() {
                    w.rows_mut(i * m, m).copy_from(&solver.weights(tau));
                }
                w
            })
            .collect();
        let (mu_w, sigma_w) = fit::gaussian_ml(&weights);
        Ok(Self { basis, dof, mu_w, sigma_w, obs_noise })
    }

    /// An error naming the first non-finite part of the fit (`μ_w`, `Σ_w`).
    /// Refuses a ProMP that describes no distribution (one given as JSON): all basis centres
    /// equal (every basis function the same), or `Σ_w` not symmetric, not positive
    /// semi-definite, or zero (relative tolerance 1e-9 of its largest entry).
    pub fn check_distribution(&self) -> Result<(), PrompError> {
        let c = &self.basis.centres;
        if c.iter().all(|&x| x == c[0]) {
            return Err(PrompError::Degenerate {
                what: "basis centres are all equal",
                fix: "fit it again, or give distinct centres",
            });
        }
        let s = &self.sigma_w;
        let scale = s.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        if scale == 0.0 {
            return Err(PrompError::Degenerate {
                what: "weight covariance Σ_w is zero",
                fix: "fit it on at least 2 demonstrations that differ",
            });
        }
        let tol = 1e-9 * scale;
        if (0..s.nrows()).any(|i| (0..i).any(|j| (s[(i, j)] - s[(j, i)]).abs() > tol)) {
            return Err(PrompError::Degenerate {
                what: "weight covariance Σ_w is not symmetric", fix: "Σ_w = Σ_wᵀ"
            });
        }
        if s.clone().symmetric_eigenvalues().iter().any(|&e| e < -tol * s.nrows() as f64) {
            return Err(PrompError::Degenerate {
                what: "weight covariance Σ_w has a negative eigenvalue",
                fix: "it must be positive semi-definite",
            });
        }
        Ok(())
    }

    pub fn check_finite(&self) -> Result<(), PrompError> {
        if !self.mu_w.iter().all(|v| v.is_finite()) {
            return Err(PrompError::NonFinite { what: "mean weight vector μ_w" });
        }
        if !self.sigma_w.iter().all(|v| v.is_finite()) {
            return Err(PrompError::NonFinite { what: "weight covariance Σ_w" });
        }
        Ok(())
    }

    /// `Ψ_t` and `Ψ̇_t` (2D × DM each).
    pub fn features(&self, t: f64) -> Features {
        let (d, m) = (self.dof, self.basis.len());
        let v = self.basis.eval(t);
        let mut psi = DMatrix::zeros(2 * d, d * m);
        let mut psi_dot = DMatrix::zeros(2 * d, d * m);
        for i in 0..d {
            for l in 0..m {
                psi[(2 * i, i * m + l)] = v.phi[l];
                psi[(2 * i + 1, i * m + l)] = v.dphi[l];
                psi_dot[(2 * i, i * m + l)] = v.dphi[l];
                psi_dot[(2 * i + 1, i * m + l)] = v.ddphi[l];
            }
        }
        Features { psi, psi_dot }
    }

    /// `F = V √Λ` of `Σ_w = V Λ Vᵀ` (DM × r), the eigen-directions in decreasing order of
    /// variance, the tail whose variance sums to less than [`TAIL`] of the trace dropped
    /// (r = 0 for Σ_w = 0): `w = μ_w + F z`, `z ~ N(0, I_r)` samples the ProMP. The null
    /// distribution of the verdict and the plan law both draw their weights through it.
    pub fn weight_factor(&self) -> DMatrix<f64> {
        let eig = self.sigma_w.clone().symmetric_eigen();
        let mut order: Vec<usize> = (0..eig.eigenvalues.len()).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let lam: Vec<f64> = order.iter().map(|&j| eig.eigenvalues[j].max(0.0)).collect();
        let total: f64 = lam.iter().sum();
        let mut tail = total;
        let mut r = 0;
        while r < lam.len() && lam[r] > 0.0 && tail > TAIL * total {
            tail -= lam[r];
            r += 1;
        }
        DMatrix::from_fn(self.sigma_w.nrows(), r, |i, j| eig.eigenvectors[(i, order[j])] * lam[j].sqrt())
    }

    /// `μ_t = Ψ_t μ_w` (2D).
    pub fn state_mean(&self, t: f64) -> DVector<f64> {
        self.features(t).psi * &self.mu_w
    }

    /// `Σ_t = Ψ_t Σ_w Ψ_tᵀ + σ_y² I` (2D × 2D).
    pub fn state_cov(&self, t: f64) -> DMatrix<f64> {
        let psi = self.features(t).psi;
        let n = psi.nrows();
        &psi * &self.sigma_w * psi.transpose() + DMatrix::identity(n, n) * (self.obs_noise * self.obs_noise)
    }

    /// Mean and standard deviation of every state coordinate (T rows of 2D) on `times`.
    pub fn state_marginals(&self, times: &[f64]) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
        use rayon::prelude::*;
        // In parallel over the times (each `Ψ Σ_w Ψᵀ` is its own); the order is kept.
        times
            .par_iter()
            .map(|&t| {
                let mean = self.state_mean(t);
                let cov = self.state_cov(t);
                (mean.iter().cloned().collect(), cov.diagonal().iter().map(|v| v.max(0.0).sqrt()).collect())
            })
            .unzip()
    }

    /// The serialisable summary written by `promp-rollout fit`.
    pub fn to_json(&self, times: &[f64], ridge: f64) -> PrompJson {
        let (mean, std) = self.state_marginals(times);
        PrompJson {
            dof: self.dof,
            basis: self.basis.len(),
            width: self.basis.width,
            centres: self.basis.centres.clone(),
            ridge,
            obs_noise: self.obs_noise,
            mu_w: self.mu_w.iter().cloned().collect(),
            sigma_w: self.sigma_w.row_iter().map(|r| r.iter().cloned().collect()).collect(),
            times: times.to_vec(),
            state_mean: mean,
            state_std: std,
        }
    }
}

/// JSON form of a fitted ProMP (`promp-rollout fit`): the basis configuration, `μ_w`, `Σ_w`
/// and the per-step mean and standard deviation of every state coordinate
/// (`[q1, dq1, …]` order).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PrompJson {
    pub dof: usize,
    pub basis: usize,
    pub width: f64,
    pub centres: Vec<f64>,
    pub ridge: f64,
    pub obs_noise: f64,
    pub mu_w: Vec<f64>,
    pub sigma_w: Vec<Vec<f64>>,
    pub times: Vec<f64>,
    pub state_mean: Vec<Vec<f64>>,
    pub state_std: Vec<Vec<f64>>,
}
