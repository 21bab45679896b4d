//! Operations on a fitted ProMP: conditioning on a via-point (docs/math.md §2: Gaussian
//! conditioning of the weights `N(μ_w, Σ_w)` on observing the positions at one time, as DFKI's
//! `movement_primitives` `condition_position` does), sampling trajectories, and reading it
//! back from `fit`'s JSON.

use super::{Basis, Promp, PrompError, PrompJson};
use crate::rng::{Rng, Stream};
use nalgebra::{DMatrix, DVector};

impl Promp {
    /// The ProMP conditioned on positions `q` (D values, rad) at time `t` (s) observed with
    /// noise `N(0, std² I)`: with `Ψ_q` the position rows of `Ψ_t` (D × DM) and
    /// `S = Ψ_q Σ_w Ψ_qᵀ + std² I`, `K = Σ_w Ψ_qᵀ S⁻¹`,
    /// `μ_w' = μ_w + K (q − Ψ_q μ_w)` and `Σ_w' = Σ_w − K Ψ_q Σ_w` (symmetrised).
    /// `SingularConditioning` when `S` is not positive definite (std = 0 where the ProMP
    /// does not vary), `ViaPointJoints` when `q` does not hold one position per joint.
    pub fn condition(&self, t: f64, q: &[f64], std: f64) -> Result<Promp, PrompError> {
        if q.len() != self.dof {
            return Err(PrompError::ViaPointJoints { expected: self.dof, got: q.len() });
        }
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
        // A finite ProMP turned non-finite by this via-point: its values are the cause.
        out.check_finite().map_err(|_| PrompError::ViaPointTooLarge { t })?;
        Ok(out)
    }
}

impl Promp {
    /// `n` position trajectories (n × T × D, on `times`) of weights drawn from `N(μ_w, Σ_w)`:
    /// `w = μ_w + V √Λ₊ z` with `Σ_w = V Λ Vᵀ` (negative eigenvalues of the rank-deficient
    /// ML estimate clamped to 0), `z` from the `PrompSample` stream of `rng` (sample j is
    /// `rollout = j`), without the observation noise.
    pub fn sample(&self, times: &[f64], n: usize, rng: Rng) -> Vec<Vec<Vec<f64>>> {
        let eig = self.sigma_w.clone().symmetric_eigen();
        let scale = DMatrix::from_diagonal(&eig.eigenvalues.map(|v| v.max(0.0).sqrt()));
        let factor = &eig.eigenvectors * scale;
        let dm = self.mu_w.len();
        let rows: Vec<usize> = (0..self.dof).map(|i| 2 * i).collect();
        let psi: Vec<DMatrix<f64>> = times.iter().map(|&t| self.features(t).psi.select_rows(&rows)).collect();
        (0..n)
            .map(|j| {
                let mut z = vec![0.0; dm];
                rng.normals(Stream::PrompSample, j as u32, 0, &mut z);
                let w = &self.mu_w + &factor * DVector::from_vec(z);
                psi.iter().map(|p| (p * &w).iter().copied().collect()).collect()
            })
            .collect()
    }

    /// The ProMP of `fit`'s JSON (centres in the JSON's absolute times): checks its shapes.
    pub fn from_json(json: &PrompJson) -> Result<Promp, PrompError> {
        let bad = |reason: String| Err(PrompError::Json { reason });
        let (dof, m) = (json.dof, json.centres.len());
        if dof == 0 {
            return bad("dof must be at least 1".into());
        }
        if m < 2 || json.basis != m {
            return bad(format!("basis = {} does not match its {m} centres", json.basis));
        }
        let dm = dof * m;
        if json.mu_w.len() != dm || json.sigma_w.len() != dm || json.sigma_w.iter().any(|r| r.len() != dm) {
            return bad(format!("mu_w and sigma_w must have {dm} = dof × basis entries per row"));
        }
        if !(json.width.is_finite() && json.width > 0.0 && json.obs_noise.is_finite() && json.obs_noise >= 0.0) {
            return bad("width must be > 0 and obs_noise >= 0".into());
        }
        let promp = Promp {
            basis: Basis { centres: json.centres.clone(), width: json.width },
            dof,
            mu_w: DVector::from_vec(json.mu_w.clone()),
            sigma_w: DMatrix::from_fn(dm, dm, |i, j| json.sigma_w[i][j]),
            obs_noise: json.obs_noise,
        };
        promp.check_finite()?;
        promp.check_distribution()?;
        Ok(promp)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
    fn samples_have_the_promp_s_moments_and_json_round_trips() {
        let p = promp();
        let times: Vec<f64> = (0..11).map(|k| k as f64 * 0.1).collect();
        let s = p.sample(&times, 4000, Rng::new(7));
        assert_eq!((s.len(), s[0].len(), s[0][0].len()), (4000, 11, 2));
        let (mean, sd) = p.state_marginals(&times);
        for k in [0, 5, 10] {
            for i in 0..2 {
                let x: Vec<f64> = s.iter().map(|tr| tr[k][i]).collect();
                let m = x.iter().sum::<f64>() / x.len() as f64;
                let v = x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (x.len() - 1) as f64;
                // Within 4 standard errors; the sd without the observation noise σ_y.
                let want_sd = (sd[k][2 * i].powi(2) - p.obs_noise.powi(2)).sqrt();
                assert!((m - mean[k][2 * i]).abs() < 4.0 * want_sd / 63.0, "mean at {k},{i}");
                assert!((v.sqrt() / want_sd - 1.0).abs() < 0.06, "sd at {k},{i}: {} vs {want_sd}", v.sqrt());
            }
        }
        assert_eq!(p.sample(&times, 3, Rng::new(7)), s[..3].to_vec(), "deterministic per seed and index");
        let json = p.to_json(&times, 1e-7);
        assert_eq!(Promp::from_json(&json).unwrap(), p);
        let mut broken = json.clone();
        broken.mu_w.pop();
        assert!(matches!(Promp::from_json(&broken), Err(PrompError::Json { .. })));
    }

    #[test]
    fn an_exact_observation_of_a_constant_is_singular() {
        let mut p = promp();
        p.sigma_w.fill(0.0);
        assert_eq!(p.condition(0.5, &[0.0, 0.0], 0.0), Err(PrompError::SingularConditioning { t: 0.5 }));
        assert_eq!(p.condition(0.5, &[0.0], 0.1), Err(PrompError::ViaPointJoints { expected: 2, got: 1 }));
    }
}
