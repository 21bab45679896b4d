//! The per-sample model-based law (docs/math.md §4, §5, thesis §2.3.2 with §3.1.5), generic
//! over the scalar so the f32 instantiation mirrors the GPU shader.
//!
//! `u_MB = B⁺ (μ̇_k + G_k (y − μ_k) − h)` is algebraically `K y + k` of eqs. 2.2/2.3 and
//! `K* y + k*` of §3.1.5 (tested below); it never needs `A`.

use super::terms::StepTerms;
use crate::model::LocalModel;
use crate::scalar::Real;
use crate::system::MAX_STATE;
use serde::{Deserialize, Serialize};

/// The model-based control law (`control.law`, `--law`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LawKind {
    /// `u_MB = B⁺ (μ̇_k + G_k (y − μ_k) − h)`, the thesis' continuous-time law.
    Continuous,
    /// `u_MB = B⁺ ((μ_{k+1} + H_k (y − μ_k) − y)/dt − h)`, queried at the mid-step point: aims
    /// the held signal at the conditional next-state mean (an extension; see
    /// [`discrete_signal`]).
    Discrete,
    /// The discrete law aimed at the rollout's own ProMP sample `p_k = μ_k + A_k z`, drawn
    /// once from `p(z | y₀)`: `y* = p_{k+1} + H_k (y − p_k)`, no motor noise
    /// ([`super::plan`]). It reproduces the correlation across time too.
    Plan,
}

crate::names::names!(LawKind { Continuous => "continuous", Discrete => "discrete", Plan => "plan" });

/// Writes `u_MB` (D entries) for the state `y` (n = 2D entries).
#[inline]
#[allow(clippy::needless_range_loop)] // index loops mirror shaders/control.wgsl one to one
pub fn model_based_signal<T: Real>(step: &StepTerms<T>, local: &LocalModel<T>, y: &[T], u_mb: &mut [T]) {
    let n = step.n;
    let mut dev = [T::zero(); MAX_STATE];
    for i in 0..n {
        dev[i] = y[i] - step.mu[i];
    }
    // v = μ̇ + G (y − μ) − h
    let mut v = [T::zero(); MAX_STATE];
    for i in 0..n {
        let mut acc = step.mu_dot[i] - local.h[i];
        let row = &step.gain[i * n..(i + 1) * n];
        for j in 0..n {
            acc += row[j] * dev[j];
        }
        v[i] = acc;
    }
    apply_pinv(local, &v[..n], u_mb);
}

/// The discrete-time variant (an extension, not in the thesis; `control.law = "discrete"`),
/// step 1: the ProMP's conditional mean of the next state, `y* = μ_{k+1} + H_k (y − μ_k)`
/// ([`StepTerms::conditional_mean`]; under the plan law about the rollout's plan), and for a
/// model of the instantaneous derivative the mid-step point `(y + y*)/2`, written to `out`.
#[inline]
pub fn midpoint<T: Real>(y: &[T], target: &[T], out: &mut [T]) {
    let half = T::of(0.5);
    for ((o, a), b) in out.iter_mut().zip(y).zip(target) {
        *o = half * (*a + *b);
    }
}

/// Step 2: `u = B⁺ ((y* − y)/dt − h)` with `B⁺`, `h` of the model at the mid-step query.
///
/// The held signal then makes the step's *average* derivative hit `(y* − y)/dt`: with an
/// exact linear model it propagates mean and covariance of the actuated coordinates exactly
/// at any dt, and querying the model at the midpoint cancels the first-order error of a
/// state-dependent drift (gravity) that the continuous law, evaluated at `y_k` and held,
/// accumulates into a mean bias of order dt. As `dt → 0` it tends to the continuous law,
/// since `(μ_{k+1} − μ_k)/dt → μ̇_k` and `(H_k − I)/dt → G_k`.
#[inline]
#[allow(clippy::needless_range_loop)] // index loops mirror shaders/control.wgsl one to one
pub fn discrete_signal<T: Real>(local: &LocalModel<T>, y: &[T], target: &[T], dt: T, u: &mut [T]) {
    let n = local.n;
    let mut v = [T::zero(); MAX_STATE];
    for i in 0..n {
        v[i] = (target[i] - y[i]) / dt - local.h[i];
    }
    apply_pinv(local, &v[..n], u);
}

/// Motor noise `ε = B⁺ L_k ξ` (D entries) from `n` standard normals `ξ`:
/// covariance `B⁺ Σ_s B⁺ᵀ / dt = Σ_u / dt`.
#[inline]
#[allow(clippy::needless_range_loop)] // index loops mirror shaders/control.wgsl one to one
pub fn motor_noise<T: Real>(step: &StepTerms<T>, local: &LocalModel<T>, xi: &[T], eps: &mut [T]) {
    let n = step.n;
    let mut v = [T::zero(); MAX_STATE];
    for i in 0..n {
        let row = &step.noise[i * n..(i + 1) * n];
        let mut acc = T::zero();
        for j in 0..n {
            acc += row[j] * xi[j];
        }
        v[i] = acc;
    }
    apply_pinv(local, &v[..n], eps);
}

/// `out = B⁺ v`.
#[inline]
#[allow(clippy::needless_range_loop)] // index loops mirror shaders/control.wgsl one to one
fn apply_pinv<T: Real>(local: &LocalModel<T>, v: &[T], out: &mut [T]) {
    let (n, d) = (local.n, local.d);
    for (j, o) in out.iter_mut().enumerate().take(d) {
        let row = &local.b_pinv[j * n..(j + 1) * n];
        let mut acc = T::zero();
        for i in 0..n {
            acc += row[i] * v[i];
        }
        *o = acc;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::TestRng;
    use nalgebra::{DMatrix, DVector};

    fn matrix(rng: &mut TestRng, r: usize, c: usize) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |_, _| rng.range(-1.0, 1.0))
    }

    /// `u_MB` of docs/math.md §4 equals `K y + k` (eqs. 2.2, 2.3) and `K* y + k*` (§3.1.5).
    #[test]
    fn law_equals_thesis_feedback_forms() {
        let mut rng = TestRng::new(42);
        for d in [1usize, 2, 4] {
            let n = 2 * d;
            for _ in 0..50 {
                let a = matrix(&mut rng, n, n) * 3.0;
                let b = matrix(&mut rng, n, d) + DMatrix::from_fn(n, d, |i, j| if i == 2 * j + 1 { 2.0 } else { 0.0 });
                let c = DVector::from_fn(n, |_, _| rng.range(-1.0, 1.0));
                let r = matrix(&mut rng, n, n);
                let sigma = &r * r.transpose() + DMatrix::identity(n, n) * 0.5;
                let q = matrix(&mut rng, n, n);
                let sigma_s = &q * q.transpose();
                let p = matrix(&mut rng, n, n);
                let mu = DVector::from_fn(n, |_, _| rng.range(-1.0, 1.0));
                let mu_dot = DVector::from_fn(n, |_, _| rng.range(-1.0, 1.0));
                let y = DVector::from_fn(n, |_, _| rng.range(-1.0, 1.0) * 2.0);
                let b_pinv = b.clone().pseudo_inverse(1e-14).unwrap();
                let sinv = sigma.clone().try_inverse().unwrap();
                let h = &a * &y + &c;

                // Eqs. 2.2 and 2.3.
                let k_fb = &b_pinv * (&p - &a * &sigma - &sigma_s * 0.5) * &sinv;
                let k_ff = &b_pinv * (&mu_dot - (&a + &b * &k_fb) * &mu - &c);
                let thesis = &k_fb * &y + &k_ff;
                // §3.1.5.
                let k_star = &b_pinv * (&p - &sigma_s * 0.5) * &sinv;
                let k_star_ff = &b_pinv * (&mu_dot - &b * &k_star * &mu - &h);
                let altered = &k_star * &y + &k_star_ff;

                // docs/math.md §4 through the engine's code path.
                let g = (&p - &sigma_s * 0.5) * &sinv;
                let flat = |m: &DMatrix<f64>| m.transpose().iter().cloned().collect::<Vec<f64>>();
                let (gf, zeros) = (flat(&g), vec![0.0; n * n]);
                let mu_v: Vec<f64> = mu.iter().cloned().collect();
                let mu_dot_v: Vec<f64> = mu_dot.iter().cloned().collect();
                let step = StepTerms {
                    n,
                    mu: &mu_v,
                    mu_next: &mu_v,
                    mu_dot: &mu_dot_v,
                    gain: &gf,
                    cond: &zeros,
                    noise: &zeros,
                };
                let mut local = LocalModel::<f64>::new(d);
                local.b[..n * d].copy_from_slice(&flat(&b));
                local.b_pinv[..n * d].copy_from_slice(&flat(&b_pinv));
                local.h[..n].copy_from_slice(h.as_slice());
                let mut u = vec![0.0; d];
                model_based_signal(&step, &local, y.as_slice(), &mut u);

                let scale = thesis.amax().max(1e-3);
                for j in 0..d {
                    assert!((u[j] - thesis[j]).abs() < 1e-9 * scale, "d={d}: {} vs K y + k = {}", u[j], thesis[j]);
                    assert!((u[j] - altered[j]).abs() < 1e-9 * scale, "d={d}: {} vs K* y + k* = {}", u[j], altered[j]);
                }
            }
        }
    }

    #[test]
    fn motor_noise_is_pinv_times_noise_factor() {
        let n = 2;
        let l = [2.0, 0.0, 1.0, 3.0];
        let zeros = [0.0; 4];
        let z2 = [0.0; 2];
        let step = StepTerms { n, mu: &z2, mu_next: &z2, mu_dot: &z2, gain: &zeros, cond: &zeros, noise: &l };
        let mut local = LocalModel::<f64>::new(1);
        local.b_pinv[..2].copy_from_slice(&[0.5, 2.0]);
        let mut eps = [0.0];
        motor_noise(&step, &local, &[1.0, -1.0], &mut eps);
        // L ξ = [2, -2]; B⁺ (L ξ) = 1 − 4.
        assert_eq!(eps[0], -3.0);
    }
}
