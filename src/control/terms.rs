//! Per-time terms of the controller (docs/math.md §3), f64, computed once per step `k` and shared
//! by all rollouts:
//!
//! - `C_k = Ψ_k Σ_w Ψ_{k+1}ᵀ`,
//! - `Σ_s = (Σ_{k+1} − C_kᵀ Σ_k⁻¹ C_k) / dt`, symmetrised, negative eigenvalues clamped to 0,
//! - `P_k = Ψ̇_k Σ_w Ψ_kᵀ`, `G_k = (P_k − Σ_s / 2) Σ_k⁻¹`, `μ̇_k = Ψ̇_k μ_w`,
//! - `H_k = C_kᵀ Σ_k⁻¹` (the conditioning gain of the PD reference, §3.1.4),
//! - `L_k` with `L_k L_kᵀ = Σ_s / dt`, so that motor noise is drawn as `ε = B⁺ L_k ξ`,
//!   `ξ ~ N(0, I)`: this has exactly the covariance `B⁺ Σ_s B⁺ᵀ / dt = Σ_u / dt` of the
//!   thesis without factorising `Σ_u` per sample (and `Σ_s` is PSD by construction here,
//!   so no jitter is needed).
//!
//! The controller runs for `k = 0..T−1` (it needs `Ψ_{k+1}`).

use super::plan::PlanTerms;
use crate::promp::{Promp, PrompError};
use crate::scalar::Real;
use crate::system::MAX_STATE;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// Terms for all steps, flattened row-major so the engine (and later the GPU) reads them
/// without indirection. `n = 2D`; `K = T − 1` controlled steps.
#[derive(Clone, Debug, PartialEq)]
pub struct TimeTerms<T> {
    pub n: usize,
    /// Number of time steps T (states y_0..y_{T−1}).
    pub steps: usize,
    pub dt: f64,
    /// `μ_k`, T × n.
    pub mu: Vec<T>,
    /// `μ̇_k`, K × n.
    pub mu_dot: Vec<T>,
    /// `G_k`, K × n × n.
    pub gain: Vec<T>,
    /// `H_k`, K × n × n.
    pub cond: Vec<T>,
    /// `L_k`, K × n × n.
    pub noise: Vec<T>,
    /// Cholesky factor of `Σ_0` (n × n, lower), for the initial states.
    pub init_chol: Vec<T>,
    /// The plan law's terms (`A_k`, `K₀`, `L₀`; [`super::plan`]).
    pub plan: PlanTerms<T>,
    /// Diagnostics: steps whose `Σ_s` had negative eigenvalues clamped, and the most
    /// negative one seen (0 if none).
    pub clamped_steps: usize,
    pub most_negative_eig: f64,
}

/// Per-step views into [`TimeTerms`].
pub struct StepTerms<'a, T> {
    pub n: usize,
    pub mu: &'a [T],
    pub mu_next: &'a [T],
    pub mu_dot: &'a [T],
    pub gain: &'a [T],
    pub cond: &'a [T],
    pub noise: &'a [T],
}

impl<T: Real> StepTerms<'_, T> {
    /// The ProMP's conditional mean of the next state given the state `x` at step k,
    /// `μ_{k+1} + H_k (x − μ_k)`, written to `out` (n entries): the discrete law's target and
    /// the thesis' PD reference.
    #[inline]
    pub fn conditional_mean(&self, x: &[T], out: &mut [T]) {
        self.conditional_about(self.mu, self.mu_next, x, out);
    }

    /// `next + H_k (x − now)`, written to `out` (n entries): the conditional mean about
    /// another path than the ProMP's mean (the plan law's `p_{k+1} + H_k (y − p_k)`).
    #[inline]
    #[allow(clippy::needless_range_loop)] // index loops mirror shaders/control.wgsl one to one
    pub fn conditional_about(&self, now: &[T], next: &[T], x: &[T], out: &mut [T]) {
        let n = self.n;
        let mut dev = [T::zero(); MAX_STATE];
        for i in 0..n {
            dev[i] = x[i] - now[i];
        }
        for i in 0..n {
            let row = &self.cond[i * n..(i + 1) * n];
            let mut acc = next[i];
            for j in 0..n {
                acc += row[j] * dev[j];
            }
            out[i] = acc;
        }
    }
}

impl<T: Real> TimeTerms<T> {
    #[inline]
    pub fn step(&self, k: usize) -> StepTerms<'_, T> {
        let n = self.n;
        let nn = n * n;
        StepTerms {
            n,
            mu: &self.mu[k * n..(k + 1) * n],
            mu_next: &self.mu[(k + 1) * n..(k + 2) * n],
            mu_dot: &self.mu_dot[k * n..(k + 1) * n],
            gain: &self.gain[k * nn..(k + 1) * nn],
            cond: &self.cond[k * nn..(k + 1) * nn],
            noise: &self.noise[k * nn..(k + 1) * nn],
        }
    }

    /// `μ_k`.
    pub fn mean(&self, k: usize) -> &[T] {
        &self.mu[k * self.n..(k + 1) * self.n]
    }

    /// The same terms in another scalar (f64 → f32 for the mirror path), rounded once.
    pub fn cast<S: Real>(&self) -> TimeTerms<S> {
        let c = |v: &Vec<T>| v.iter().map(|x| S::of(x.to_f64())).collect();
        TimeTerms {
            n: self.n,
            steps: self.steps,
            dt: self.dt,
            mu: c(&self.mu),
            mu_dot: c(&self.mu_dot),
            gain: c(&self.gain),
            cond: c(&self.cond),
            noise: c(&self.noise),
            init_chol: c(&self.init_chol),
            plan: self.plan.cast(),
            clamped_steps: self.clamped_steps,
            most_negative_eig: self.most_negative_eig,
        }
    }
}

fn push_matrix(dst: &mut Vec<f64>, m: &DMatrix<f64>) {
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            dst.push(m[(i, j)]);
        }
    }
}

impl TimeTerms<f64> {
    /// Computes every term for the time grid `t_k = k·dt`, k = 0..steps.
    pub fn new(promp: &Promp, steps: usize, dt: f64) -> Result<Self, PrompError> {
        let n = 2 * promp.dof;
        let noise_var = promp.obs_noise * promp.obs_noise;
        let times: Vec<f64> = (0..steps).map(|k| k as f64 * dt).collect();
        let feats: Vec<_> = times.par_iter().map(|&t| promp.features(t)).collect();
        // Σ_w Ψ_kᵀ once per step (in parallel, order kept): every other product is small
        // (n × n).
        let sw_psi_t: Vec<DMatrix<f64>> = feats.par_iter().map(|f| &promp.sigma_w * f.psi.transpose()).collect();
        let sigma = |k: usize| &feats[k].psi * &sw_psi_t[k] + DMatrix::identity(n, n) * noise_var;
        let chol_of = |k: usize| sigma(k).cholesky().ok_or(PrompError::SingularCovariance { step: k });

        let mut out = Self {
            n,
            steps,
            dt,
            mu: Vec::with_capacity(steps * n),
            mu_dot: Vec::with_capacity((steps - 1) * n),
            gain: Vec::with_capacity((steps - 1) * n * n),
            cond: Vec::with_capacity((steps - 1) * n * n),
            noise: Vec::with_capacity((steps - 1) * n * n),
            init_chol: Vec::with_capacity(n * n),
            plan: PlanTerms::new(promp, steps, dt),
            clamped_steps: 0,
            most_negative_eig: 0.0,
        };
        for f in &feats {
            out.mu.extend((&f.psi * &promp.mu_w).iter());
        }
        push_matrix(&mut out.init_chol, &chol_of(0)?.l());

        let mut chol_k = chol_of(0)?;
        for k in 0..steps - 1 {
            let chol_next = chol_of(k + 1)?;
            let sigma_next = sigma(k + 1);
            let c = &feats[k].psi * &sw_psi_t[k + 1];
            let sinv_c = chol_k.solve(&c); // Σ_k⁻¹ C_k
            let mut sigma_s = (&sigma_next - c.transpose() * &sinv_c) / dt;
            sigma_s = (&sigma_s + sigma_s.transpose()) * 0.5;
            let eig = sigma_s.clone().symmetric_eigen();
            let min_eig = eig.eigenvalues.min();
            if min_eig < 0.0 {
                out.clamped_steps += 1;
                out.most_negative_eig = out.most_negative_eig.min(min_eig);
            }
            let clamped = eig.eigenvalues.map(|v| v.max(0.0));
            let v = &eig.eigenvectors;
            sigma_s = v * DMatrix::from_diagonal(&clamped) * v.transpose();
            // L_k = V √(Λ₊ / dt): Σ_s / dt = L Lᵀ.
            let l = v * DMatrix::from_diagonal(&clamped.map(|x| (x / dt).sqrt()));

            let p = &feats[k].psi_dot * &sw_psi_t[k];
            // G Σ = P − Σ_s/2  ⇔  Σ Gᵀ = (P − Σ_s/2)ᵀ (Σ symmetric).
            let g = chol_k.solve(&(p - &sigma_s * 0.5).transpose()).transpose();
            let h = sinv_c.transpose(); // H = Cᵀ Σ⁻¹ = (Σ⁻¹ C)ᵀ
            let mu_dot: DVector<f64> = &feats[k].psi_dot * &promp.mu_w;
            out.mu_dot.extend(mu_dot.iter());
            push_matrix(&mut out.gain, &g);
            push_matrix(&mut out.cond, &h);
            push_matrix(&mut out.noise, &l);
            chol_k = chol_next;
        }
        Ok(out)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::promp::Basis;

    /// A ProMP from a few smooth synthetic trajectories.
    pub(crate) fn toy_promp(dof: usize, obs_noise: f64) -> (Promp, Vec<f64>) {
        let times: Vec<f64> = (0..101).map(|k| k as f64 * 0.01).collect();
        let trajs: Vec<Vec<Vec<f64>>> = (0..6)
            .map(|j| {
                (0..dof)
                    .map(|i| {
                        times
                            .iter()
                            .map(|t| (1.0 + 0.1 * j as f64) * (t * (1.0 + i as f64) + 0.2 * j as f64).sin())
                            .collect()
                    })
                    .collect()
            })
            .collect();
        let p = Promp::fit(&trajs, &times, Basis::uniform(12, 0.02, 1.0), 1e-7, obs_noise).unwrap();
        (p, times)
    }

    #[test]
    fn noise_factor_reproduces_sigma_s_and_is_psd() {
        // σ_y large enough that the explicit-inverse reference below is itself accurate.
        let (p, times) = toy_promp(2, 0.05);
        let dt = 0.01;
        let terms = TimeTerms::new(&p, times.len(), dt).unwrap();
        let n = 4;
        for k in [0, 30, 98] {
            let l = DMatrix::from_row_slice(n, n, &terms.noise[k * n * n..(k + 1) * n * n]);
            let s = &l * l.transpose() * dt;
            // Σ_s recomputed directly; where it was not clamped, L Lᵀ dt equals it.
            let f0 = p.features(times[k]);
            let f1 = p.features(times[k + 1]);
            let c = &f0.psi * &p.sigma_w * f1.psi.transpose();
            let direct =
                (p.state_cov(times[k + 1]) - c.transpose() * p.state_cov(times[k]).try_inverse().unwrap() * &c) / dt;
            let eig = direct.clone().symmetric_eigen().eigenvalues;
            if eig.min() >= 0.0 {
                assert!((&s - &direct).amax() < 1e-8 * direct.amax(), "step {k}: {s} vs {direct}");
            }
            assert!(s.symmetric_eigen().eigenvalues.min() > -1e-12);
        }
    }

    #[test]
    fn conditioned_gain_matches_definition() {
        let (p, times) = toy_promp(1, 1e-3);
        let terms = TimeTerms::new(&p, times.len(), 0.01).unwrap();
        let k = 40;
        let c = &p.features(times[k]).psi * &p.sigma_w * p.features(times[k + 1]).psi.transpose();
        let h = c.transpose() * p.state_cov(times[k]).try_inverse().unwrap();
        for (a, b) in h.transpose().iter().zip(&terms.cond[k * 4..(k + 1) * 4]) {
            // nalgebra iterates column-major; the transpose makes it row-major.
            assert!((a - b).abs() < 1e-8 * h.amax());
        }
    }

    #[test]
    fn zero_observation_noise_with_few_demos_is_a_typed_error() {
        let times: Vec<f64> = (0..51).map(|k| k as f64 * 0.02).collect();
        // Two identical demonstrations: Σ_w = 0.
        let one = vec![vec![times.iter().map(|t| t.sin()).collect::<Vec<_>>()]; 2];
        let p = Promp::fit(&one, &times, Basis::uniform(10, 0.02, 1.0), 1e-7, 0.0).unwrap();
        assert_eq!(TimeTerms::new(&p, times.len(), 0.02).unwrap_err(), PrompError::SingularCovariance { step: 0 });
    }
}
