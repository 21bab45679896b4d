//! The plan law (`control.law = "plan"`, docs/math.md §11): each rollout draws its own weight
//! sample once, from the ProMP conditioned on its initial state, and the discrete law aims at
//! that sample's path instead of the mean.
//!
//! Once per ProMP (after via-point conditioning), f64:
//! - `F = V_r Λ_r^{1/2}` of `Σ_w` ([`Promp::weight_factor`], at most [`MAX_PLAN_RANK`] columns),
//! - `A_k = Ψ_k F` (n × r per step): `p_k = μ_k + A_k z` is the state of the weights
//!   `w = μ_w + F z`,
//! - `p(z | y₀) = N(K₀ (y₀ − μ₀), S₀)` with `S₀ = (I_r + A₀ᵀA₀/σ_y²)⁻¹`, `K₀ = S₀A₀ᵀ/σ_y²`
//!   (for σ_y = 0 the equivalent `K₀ = A₀ᵀΣ₀⁻¹`, `S₀ = I − K₀A₀`), and `L₀ L₀ᵀ = S₀`.
//!
//! Per rollout, once: `z = K₀ (y₀ − μ₀) + L₀ ξ`, `ξ ~ N(0, I_r)` from the `PlanSample` stream.
//! Marginally over y₀, z ~ N(0, I): every rollout plans an iid sample of the ProMP. Per step
//! ([`super::Controller`]): `y* = p_{k+1} + H_k (y_k − p_k)`, `u = B⁺((y* − y_k)/dt − h)`, no
//! motor noise. A Markov law in y carries at most 2D of the r weight directions; the plan
//! carries all r, so the rollouts keep the ProMP's correlation across time.

use crate::promp::Promp;
use crate::scalar::Real;
use crate::system::MAX_STATE;
use nalgebra::DMatrix;

/// Most weight directions a rollout plans with (the entries of its `z`). Beyond them the
/// leading directions are kept and the rest's share of `tr Σ_w` is reported
/// ([`PlanTerms::dropped`], `plan_dropped_variance` in `summary.json`). Measured on the
/// presets: 4 directions for 5 demonstrations, 19 for the 50-demonstration pendulum, 36 for
/// the 200-demonstration double pendulum (nothing dropped); the 200-demonstration quad
/// pendulum reaches the cap and drops 3.7e-10 of the trace.
pub const MAX_PLAN_RANK: usize = 64;

/// The plan law's per-ProMP terms, flattened row-major (the layout the shader reads).
#[derive(Clone, Debug, PartialEq)]
pub struct PlanTerms<T> {
    /// r, the planned weight directions (0 ≤ r ≤ [`MAX_PLAN_RANK`]).
    pub rank: usize,
    /// `A_k = Ψ_k F`, T × n × r.
    pub a: Vec<T>,
    /// `K₀`, r × n.
    pub gain: Vec<T>,
    /// `L₀` with `L₀ L₀ᵀ = S₀`, r × r.
    pub factor: Vec<T>,
    /// Share of `tr Σ_w` in the directions beyond [`MAX_PLAN_RANK`] (0 when none are dropped).
    pub dropped: f64,
}

impl PlanTerms<f64> {
    /// The terms of `promp` on the grid `t_k = k·dt`, k = 0..steps.
    pub fn new(promp: &Promp, steps: usize, dt: f64) -> Self {
        let full = promp.weight_factor();
        let total: f64 = full.iter().map(|v| v * v).sum();
        let r = full.ncols().min(MAX_PLAN_RANK);
        let f = full.columns(0, r).into_owned();
        let kept: f64 = f.iter().map(|v| v * v).sum();
        let dropped = if total > 0.0 { ((total - kept) / total).max(0.0) } else { 0.0 };
        let n = 2 * promp.dof;
        let mut a = Vec::with_capacity(steps * n * r);
        let mut a0 = DMatrix::zeros(n, r);
        for k in 0..steps {
            let ak = promp.features(k as f64 * dt).psi * &f;
            for i in 0..n {
                for j in 0..r {
                    a.push(ak[(i, j)]);
                }
            }
            if k == 0 {
                a0 = ak;
            }
        }
        let var = promp.obs_noise * promp.obs_noise;
        let eye = DMatrix::<f64>::identity(r, r);
        let (gain, s0) = if var > 0.0 {
            let s0 = (&eye + a0.transpose() * &a0 / var).try_inverse().unwrap_or_else(|| eye.clone());
            (&s0 * a0.transpose() / var, s0)
        } else {
            // Σ₀ = A₀A₀ᵀ is invertible here (TimeTerms::new refuses a singular Σ₀ first).
            let sigma0 = &a0 * a0.transpose();
            let inv = sigma0.pseudo_inverse(1e-14).unwrap_or_else(|_| DMatrix::zeros(n, n));
            let k0 = a0.transpose() * inv;
            let s0 = &eye - &k0 * &a0;
            (k0, s0)
        };
        // L₀ = V √Λ₊ of the symmetrised S₀ (PSD up to rounding); nothing to factor at r = 0.
        let l0 = if r == 0 {
            DMatrix::zeros(0, 0)
        } else {
            let eig = ((&s0 + s0.transpose()) * 0.5).symmetric_eigen();
            &eig.eigenvectors * DMatrix::from_diagonal(&eig.eigenvalues.map(|v| v.max(0.0).sqrt()))
        };
        let row_major =
            |m: &DMatrix<f64>| (0..m.nrows()).flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)])).collect();
        Self { rank: r, a, gain: row_major(&gain), factor: row_major(&l0), dropped }
    }
}

impl<T: Real> PlanTerms<T> {
    /// The same terms in another scalar, rounded once.
    pub fn cast<S: Real>(&self) -> PlanTerms<S> {
        let c = |v: &Vec<T>| v.iter().map(|x| S::of(x.to_f64())).collect();
        PlanTerms {
            rank: self.rank,
            a: c(&self.a),
            gain: c(&self.gain),
            factor: c(&self.factor),
            dropped: self.dropped,
        }
    }

    /// A rollout's weight coordinates `z = K₀ (y₀ − μ₀) + L₀ ξ` (r entries of `z`), from its
    /// initial state `y0`, the mean `mu0` (n entries each) and r standard normals `xi`.
    #[inline]
    #[allow(clippy::needless_range_loop)] // index loops mirror shaders/control.wgsl one to one
    pub fn draw(&self, mu0: &[T], y0: &[T], xi: &[T], z: &mut [T]) {
        let (n, r) = (mu0.len(), self.rank);
        let mut dev = [T::zero(); MAX_STATE];
        for i in 0..n {
            dev[i] = y0[i] - mu0[i];
        }
        for j in 0..r {
            let mut acc = T::zero();
            for i in 0..n {
                acc += self.gain[j * n + i] * dev[i];
            }
            for m in 0..r {
                acc += self.factor[j * r + m] * xi[m];
            }
            z[j] = acc;
        }
    }

    /// The planned state `p_k = μ_k + A_k z` (n entries of `out`) at step k.
    #[inline]
    #[allow(clippy::needless_range_loop)] // index loops mirror shaders/control.wgsl one to one
    pub fn point(&self, k: usize, mu_k: &[T], z: &[T], out: &mut [T]) {
        let (n, r) = (mu_k.len(), self.rank);
        let a = &self.a[k * n * r..(k + 1) * n * r];
        for i in 0..n {
            let mut acc = mu_k[i];
            for j in 0..r {
                acc += a[i * r + j] * z[j];
            }
            out[i] = acc;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::terms::tests::toy_promp;
    use nalgebra::DVector;

    /// `p(z | y₀)` is the Gaussian conditional: its mean and covariance equal the joint
    /// Gaussian's `Cov(z, y₀) Σ₀⁻¹ (y₀ − μ₀)` and `I − Cov(z, y₀) Σ₀⁻¹ Cov(y₀, z)` with
    /// observation noise, and the least-squares `A₀⁺ (y₀ − μ₀)`, `S₀ = 0` without.
    #[test]
    fn plan_sample_is_the_conditional_of_the_weights() {
        for noise in [1e-3, 0.05, 0.0f64] {
            let (p, times) = toy_promp(2, noise.max(1e-9));
            let p = Promp { obs_noise: noise, ..p };
            let plan = PlanTerms::new(&p, times.len(), 0.01);
            let (n, r) = (4, plan.rank);
            assert!(r >= 2 && plan.dropped == 0.0, "rank {r}");
            let a0 = DMatrix::from_row_slice(n, r, &plan.a[..n * r]);
            let sigma0 = &a0 * a0.transpose() + DMatrix::identity(n, n) * noise * noise;
            // Without noise Σ₀ = A₀A₀ᵀ is singular here (r < n): the conditional is then the
            // least-squares one, K₀ = A₀⁺, and z is determined by y₀ (S₀ = 0).
            let k_ref = if noise > 0.0 {
                a0.transpose() * sigma0.clone().try_inverse().unwrap()
            } else {
                a0.clone().pseudo_inverse(1e-12).unwrap()
            };
            let s_ref = DMatrix::identity(r, r) - &k_ref * &a0;
            let k0 = DMatrix::from_row_slice(r, n, &plan.gain);
            let l0 = DMatrix::from_row_slice(r, r, &plan.factor);
            let scale = k_ref.amax();
            assert!((&k0 - &k_ref).amax() < 1e-6 * scale, "σ_y {noise}: K₀ {k0} vs {k_ref}");
            assert!((&l0 * l0.transpose() - &s_ref).amax() < 1e-6, "σ_y {noise}: S₀");
            // A_k = Ψ_k F: F Fᵀ = Σ_w, so A_k A_kᵀ is the ProMP's state covariance without σ_y².
            let k = 37;
            let ak = DMatrix::from_row_slice(n, r, &plan.a[k * n * r..(k + 1) * n * r]);
            let psi = p.features(times[k]).psi;
            let direct = &psi * &p.sigma_w * psi.transpose();
            assert!((&ak * ak.transpose() - &direct).amax() < 1e-9 * direct.amax());
            // draw and point against the matrices.
            let y0 = DVector::from_fn(n, |i, _| 0.1 * i as f64 - 0.05);
            let mu0 = vec![0.0; n];
            let xi: Vec<f64> = (0..r).map(|j| 0.3 * j as f64 - 0.4).collect();
            let mut z = vec![0.0; r];
            plan.draw(&mu0, y0.as_slice(), &xi, &mut z);
            let z_ref = &k0 * &y0 + &l0 * DVector::from_column_slice(&xi);
            for j in 0..r {
                assert!((z[j] - z_ref[j]).abs() < 1e-12 * z_ref.amax().max(1.0));
            }
            let mut pk = vec![0.0; n];
            plan.point(k, &mu0, &z, &mut pk);
            let pk_ref = &ak * DVector::from_column_slice(&z);
            for i in 0..n {
                assert!((pk[i] - pk_ref[i]).abs() < 1e-12 * pk_ref.amax().max(1.0));
            }
        }
    }

    /// Beyond [`MAX_PLAN_RANK`] directions the leading ones are kept and the rest's share of
    /// the trace is reported.
    #[test]
    fn rank_is_capped_with_the_dropped_share_reported() {
        let m = 100;
        // Σ_w = diag(1, 1/2, …, 1/m): full rank m > MAX_PLAN_RANK.
        let lam: Vec<f64> = (0..m).map(|j| 1.0 / (j + 1) as f64).collect();
        let p = Promp {
            basis: crate::promp::Basis::uniform(m, 0.02, 1.0),
            dof: 1,
            mu_w: DVector::zeros(m),
            sigma_w: DMatrix::from_diagonal(&DVector::from_column_slice(&lam)),
            obs_noise: 1e-3,
        };
        let plan = PlanTerms::new(&p, 101, 0.01);
        assert_eq!(plan.rank, MAX_PLAN_RANK);
        let total: f64 = lam.iter().sum();
        let tail: f64 = lam[MAX_PLAN_RANK..].iter().sum();
        assert!((plan.dropped - tail / total).abs() < 1e-12, "{} vs {}", plan.dropped, tail / total);
        assert_eq!(plan.a.len(), 101 * 2 * MAX_PLAN_RANK);
    }
}
