//! Conditioning a ProMP on a via-point (docs/math.md §2): Gaussian conditioning of the
//! weights `N(μ_w, Σ_w)` on observing the positions at one time, as DFKI's
//! `movement_primitives` `condition_position` does.

use super::{Promp, PrompError};
use nalgebra::DMatrix;

impl Promp {
    /// The ProMP conditioned on positions `q` (D values, rad) at time `t` (s) observed with
    /// noise `N(0, std² I)`: with `Ψ_q` the position rows of `Ψ_t` (D × DM) and
    /// `S = Ψ_q Σ_w Ψ_qᵀ + std² I`, `K = Σ_w Ψ_qᵀ S⁻¹`,
    /// `μ_w' = μ_w + K (q − Ψ_q μ_w)` and `Σ_w' = Σ_w − K Ψ_q Σ_w` (symmetrised).
    /// `SingularConditioning` when `S` is not positive definite (std = 0 where the ProMP
    /// does not vary).
    pub fn condition(&self, t: f64, q: &[f64], std: f64) -> Result<Promp, PrompError> {
        assert_eq!(q.len(), self.dof, "one position per joint");
        let psi = self.features(t).psi;
        let rows: Vec<usize> = (0..self.dof).map(|i| 2 * i).collect();
        let psi_q = psi.select_rows(&rows);
        let cross = &self.sigma_w * psi_q.transpose(); // Σ_w Ψ_qᵀ (DM × D)
        let s = &psi_q * &cross + DMatrix::identity(self.dof, self.dof) * (std * std);
        let chol = s.cholesky().ok_or(PrompError::SingularConditioning { t })?;
        // K = Σ_w Ψ_qᵀ S⁻¹, solved as S Kᵀ = Ψ_q Σ_w (S and Σ_w symmetric).
        let gain = chol.solve(&cross.transpose()).transpose();
        let residual = nalgebra::DVector::from_column_slice(q) - &psi_q * &self.mu_w;
        let mu_w = &self.mu_w + &gain * residual;
        let mut sigma_w = &self.sigma_w - &gain * cross.transpose();
        sigma_w = (&sigma_w + sigma_w.transpose()) * 0.5;
        let out = Promp { mu_w, sigma_w, ..self.clone() };
        out.check_finite()?;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::promp::Basis;

    /// A two-joint ProMP with a random positive definite Σ_w.
    fn promp() -> Promp {
        let basis = Basis::uniform(6, 0.2, 1.0);
        let dm = 12;
        let a = DMatrix::from_fn(dm, dm, |i, j| ((i * 7 + j * 3) % 11) as f64 / 11.0 - 0.5);
        let sigma_w = &a * a.transpose() * 0.1 + DMatrix::identity(dm, dm) * 1e-3;
        let mu_w = nalgebra::DVector::from_fn(dm, |i, _| (i as f64 * 0.37).sin());
        Promp { basis, dof: 2, mu_w, sigma_w, obs_noise: 1e-3 }
    }

    #[test]
    fn conditioning_pulls_the_marginal_to_the_via_point() {
        let p = promp();
        let (t, q) = (0.4, [0.3, -0.2]);
        let c = p.condition(t, &q, 1e-4).unwrap();
        let (m, s) = (c.state_mean(t), c.state_cov(t));
        for (i, qi) in q.iter().enumerate() {
            assert!((m[2 * i] - qi).abs() < 1e-6, "joint {i}: {} vs {qi}", m[2 * i]);
            // The position variance falls to about std² + σ_y².
            assert!(s[(2 * i, 2 * i)] < 3e-6, "{}", s[(2 * i, 2 * i)]);
        }
        // A loose observation barely moves it.
        let loose = p.condition(t, &q, 1e3).unwrap();
        assert!((loose.mu_w.clone() - &p.mu_w).amax() < 1e-6);
        // Σ_w' stays symmetric positive semi-definite.
        assert_eq!(c.sigma_w, c.sigma_w.transpose());
        assert!(c.sigma_w.symmetric_eigenvalues().min() > -1e-9);
    }

    #[test]
    fn an_exact_observation_of_a_constant_is_singular() {
        let mut p = promp();
        p.sigma_w.fill(0.0);
        assert_eq!(p.condition(0.5, &[0.0, 0.0], 0.0), Err(PrompError::SingularConditioning { t: 0.5 }));
    }
}
