//! Ridge fit of one weight vector per demonstration and joint, and the Gaussian over
//! weights (thesis §2.3.1, docs/math.md §2).

use super::PrompError;
use nalgebra::{DMatrix, DVector};

/// The ridge solver `w = (ΦᵀΦ + λI)⁻¹ Φᵀ τ`, factorised once for a feature matrix `Φ` (T × M).
pub struct RidgeFit {
    phi: DMatrix<f64>,
    chol: nalgebra::Cholesky<f64, nalgebra::Dyn>,
}

impl RidgeFit {
    pub fn new(phi: DMatrix<f64>, ridge: f64) -> Result<Self, PrompError> {
        let m = phi.ncols();
        let gram = phi.transpose() * &phi + DMatrix::identity(m, m) * ridge;
        let chol = gram.cholesky().ok_or(PrompError::SingularFit { ridge })?;
        Ok(Self { phi, chol })
    }

    /// Weights for one trajectory `τ` (T values).
    pub fn weights(&self, tau: &[f64]) -> DVector<f64> {
        self.chol.solve(&(self.phi.transpose() * DVector::from_column_slice(tau)))
    }
}

/// Maximum-likelihood Gaussian over weight vectors: mean and covariance divided by N.
pub fn gaussian_ml(weights: &[DVector<f64>]) -> (DVector<f64>, DMatrix<f64>) {
    let n = weights.len() as f64;
    let dim = weights[0].len();
    let mut mean = DVector::zeros(dim);
    for w in weights {
        mean += w;
    }
    mean /= n;
    let mut cov = DMatrix::zeros(dim, dim);
    for w in weights {
        let d = w - &mean;
        cov.ger(1.0 / n, &d, &d, 1.0);
    }
    (mean, cov)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::promp::basis::Basis;

    #[test]
    fn ridge_fit_recovers_known_weights() {
        // A well-conditioned basis (narrow bumps) so that tiny λ barely biases the fit.
        let basis = Basis::uniform(10, 0.02, 3.0);
        let times: Vec<f64> = (0..301).map(|k| k as f64 * 0.01).collect();
        let phi = basis.phi_matrix(&times);
        let w_true = DVector::from_fn(10, |l, _| (l as f64 * 0.7).sin() + 0.3);
        let tau: Vec<f64> = (&phi * &w_true).iter().cloned().collect();
        let fit = RidgeFit::new(phi, 1e-10).unwrap();
        let w = fit.weights(&tau);
        assert!((&w - &w_true).amax() < 1e-6, "max error {}", (&w - &w_true).amax());
    }

    #[test]
    fn ml_covariance_divides_by_n() {
        let ws = [DVector::from_vec(vec![1.0, 0.0]), DVector::from_vec(vec![3.0, 2.0])];
        let (m, c) = gaussian_ml(&ws);
        assert_eq!(m, DVector::from_vec(vec![2.0, 1.0]));
        assert_eq!(c, DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0]));
    }
}
