//! PD backup controller on the conditioned mean reference (thesis §3.1.4, docs/math.md §7).
//!
//! `u_PD = G_pd (ref_k − y_k)` with `G_pd` block-diagonal, gains `(g_q, g_q̇)` per joint, and
//! the reference of [`PdReference`]: the thesis' conditioned mean path
//! `μᶜ_0 = y_0`, `μᶜ_{k+1} = μ_{k+1} + H_k (μᶜ_k − μ_k)`, or a shadow rollout on the model
//! (advanced by [`crate::control::Controller`]).

use super::terms::StepTerms;
use crate::scalar::Real;
use crate::system::MAX_STATE;
use serde::{Deserialize, Serialize};

/// What the PD backup pulls the rollout towards (`control.pd_reference`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PdReference {
    /// The thesis' noise-free conditioned path `μᶜ_{k+1} = μ_{k+1} + H_k (μᶜ_k − μ_k)`,
    /// `μᶜ_0 = y_0` (§3.1.4). It pulls against the controller's own motor noise too.
    Thesis,
    /// A shadow rollout `r` (`r_0 = y_0`) simulated with the model, the same controller
    /// evaluated at `r` and the same motor noise, without PD and clipping:
    /// `r_{k+1} = Φ̂(r_k, u_MB(r_k) + ε_k)`. Exact for an exact model (`r ≡ y`, so the PD
    /// leaves the distribution alone); for a learned model `r − y` is the model's error.
    Shadow,
    /// The rollout's own plan `p_k = μ_k + A_k z` ([`super::plan`]; drawn once per rollout
    /// under any law): no model query of its own.
    Plan,
}

crate::names::names!(PdReference { Thesis => "thesis", Shadow => "shadow", Plan => "plan" });

/// How the PD backup's gains are set (`control.pd_gain_mode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PdGainMode {
    /// The gains of `control.pd_gain_scale` (or `control.pd_gains`) at every step.
    Fixed,
    /// Compliance by uncertainty (thesis §5): the fixed gains times, per joint and step,
    /// the model's uncertainty of the joint's acceleration where it is queried (the weighted
    /// regression's local residual over its median on the demonstrations) times the
    /// ProMP's conditional spread factor, clamped to [0, 2]: low where the model is accurate
    /// and the ProMP lets the state vary, high where not.
    Uncertainty,
}

crate::names::names!(PdGainMode { Fixed => "fixed", Uncertainty => "uncertainty" });

/// PD gains per joint (D entries each): `u_i = q_i·e_qi + qd_i·e_q̇i`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct JointGains {
    /// Proportional gains, N·m/rad.
    pub q: Vec<f64>,
    /// Derivative gains, N·m·s/rad.
    pub qd: Vec<f64>,
}

impl JointGains {
    /// The same gains `(q, qd)` for each of `dof` joints.
    pub fn uniform(dof: usize, q: f64, qd: f64) -> Self {
        Self { q: vec![q; dof], qd: vec![qd; dof] }
    }

    /// Every gain multiplied by `f`.
    pub fn scaled(&self, f: f64) -> Self {
        Self { q: self.q.iter().map(|g| g * f).collect(), qd: self.qd.iter().map(|g| g * f).collect() }
    }
}

/// Advances the conditioned reference in place: `μᶜ ← μ_{k+1} + H_k (μᶜ − μ_k)`.
#[inline]
pub fn advance_reference<T: Real>(step: &StepTerms<T>, mu_c: &mut [T]) {
    let mut next = [T::zero(); MAX_STATE];
    step.conditional_mean(mu_c, &mut next[..step.n]);
    mu_c[..step.n].copy_from_slice(&next[..step.n]);
}

/// `u_PD = G_pd (reference − y)` (D entries); `gain_q`, `gain_qd` per joint, already in `T`.
#[inline]
pub fn pd_signal<T: Real>(gain_q: &[T], gain_qd: &[T], mu_c: &[T], y: &[T], u_pd: &mut [T]) {
    for (i, u) in u_pd.iter_mut().enumerate() {
        *u = gain_q[i] * (mu_c[2 * i] - y[2 * i]) + gain_qd[i] * (mu_c[2 * i + 1] - y[2 * i + 1]);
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
        pd_signal(&[10.0], &[2.0], &mu_c, &[2.0, 1.0], &mut u);
        assert!((u[0] - (10.0 * 0.1 + 2.0 * 0.2)).abs() < 1e-12);
    }
}
