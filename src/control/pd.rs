//! PD backup controller on the conditioned mean reference (thesis §3.1.4, DESIGN §4).
//!
//! Reference `μᶜ_0 = y_0`, `μᶜ_{k+1} = μ_{k+1} + H_k (μᶜ_k − μ_k)`; error `e_k = μᶜ_k − y_k`;
//! `u_PD = G_pd e_k` with `G_pd` block-diagonal, gains `(g_q, g_q̇)` per joint.

use super::terms::StepTerms;
use crate::config::JointGains;
use crate::scalar::Real;
use crate::system::MAX_STATE;

/// Advances the conditioned reference in place: `μᶜ ← μ_{k+1} + H_k (μᶜ − μ_k)`.
#[inline]
pub fn advance_reference<T: Real>(step: &StepTerms<T>, mu_c: &mut [T]) {
    let n = step.n;
    let mut dev = [T::zero(); MAX_STATE];
    for i in 0..n {
        dev[i] = mu_c[i] - step.mu[i];
    }
    for i in 0..n {
        let row = &step.cond[i * n..(i + 1) * n];
        let mut acc = step.mu_next[i];
        for j in 0..n {
            acc += row[j] * dev[j];
        }
        mu_c[i] = acc;
    }
}

/// `u_PD = G_pd (μᶜ − y)` (D entries).
#[inline]
pub fn pd_signal<T: Real>(gains: &JointGains, mu_c: &[T], y: &[T], u_pd: &mut [T]) {
    for (i, u) in u_pd.iter_mut().enumerate() {
        let (gq, gqd) = (T::of(gains.q[i]), T::of(gains.qd[i]));
        *u = gq * (mu_c[2 * i] - y[2 * i]) + gqd * (mu_c[2 * i + 1] - y[2 * i + 1]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_follows_conditioning() {
        let mu = [1.0, 0.0];
        let mu_next = [1.1, 0.2];
        let cond = [0.5, 0.0, 0.0, 0.5];
        let z = [0.0; 4];
        let step = StepTerms { n: 2, mu: &mu, mu_next: &mu_next, mu_dot: &mu, gain: &z, cond: &cond, noise: &z };
        let mut mu_c = [3.0, 2.0];
        advance_reference(&step, &mut mu_c);
        assert_eq!(mu_c, [1.1 + 1.0, 0.2 + 1.0]);
        let mut u = [0.0f64];
        pd_signal(&JointGains::uniform(1, 10.0, 2.0), &mu_c, &[2.0, 1.0], &mut u);
        assert!((u[0] - (10.0 * 0.1 + 2.0 * 0.2)).abs() < 1e-12);
    }
}
