//! The ProMP controller (thesis §2.3.2, §3.1.4, §3.1.5; docs/math.md §3–§5, §7, §8).
//!
//! - [`terms`]: per-time terms, f64, computed once per step and shared by every rollout;
//! - [`controller`]: [`Controller`], one evaluation per rollout and step (the mirror of the
//!   shader's `control()`), built from the pieces below;
//! - [`law`]: the per-sample model-based law `u_MB = B⁺ (μ̇_k + G_k (y − μ_k) − h)`, the
//!   discrete-time variant, and the motor noise;
//! - [`pd`]: the PD backup on the conditioned mean reference;
//! - [`clip`]: rate clipping of the model-based signal.

pub mod clip;
pub mod controller;
pub mod law;
pub mod pd;
pub mod terms;

pub use clip::ClipMode;
pub use controller::{Aim, ControlSignals, ControlState, Controller};
pub use law::LawKind;
pub use pd::{JointGains, PdReference};
pub use terms::{StepTerms, TimeTerms};

/// Which law runs and which corrective actions run beside it.
#[derive(Clone, Debug, PartialEq)]
pub struct ControlSettings {
    /// Which model-based law runs.
    pub law: LawKind,
    /// PD backup gains, when the backup is on.
    pub pd: Option<JointGains>,
    /// What the PD backup pulls towards.
    pub pd_reference: PdReference,
    /// Rate limit per joint (units of u per second), when clipping is on.
    pub clip: Option<Vec<f64>>,
    /// What the rate limit applies to.
    pub clip_mode: ClipMode,
    /// Open-loop torques `u_k` ((T − 1) × D, row-major) applied *instead of* the controller:
    /// no model query, law, noise, PD or clipping (benchmarks of the integration alone).
    pub open_loop: Option<Vec<f64>>,
    /// Apply the model-based signal `uᶜ_MB`; `false` leaves `u_PD + ε` (the verdict's "PD
    /// only" negative control: `u_MB` is then reported as zero).
    pub feedforward: bool,
    /// An external torque added to the applied signal over one step, unseen by the
    /// controller (compliance, `control.push`).
    pub push: Option<PushStep>,
}

/// An external torque over one control step.
#[derive(Clone, Debug, PartialEq)]
pub struct PushStep {
    /// The control step k it is applied over, `[t_k, t_{k+1})`.
    pub step: usize,
    /// Torque per joint, N·m (D values).
    pub torque: Vec<f64>,
}

impl ControlSettings {
    /// Whether each rollout carries a shadow rollout (PD on, shadow reference): one more model
    /// query per step.
    pub fn has_shadow(&self) -> bool {
        self.pd.is_some() && self.pd_reference == PdReference::Shadow
    }

    /// Whether the rate limit applies to the difference to the shadow's signal
    /// ([`ClipMode::Shadow`] with clipping on and a shadow to compare with).
    pub fn clips_shadow_difference(&self) -> bool {
        self.clip.is_some() && self.clip_mode == ClipMode::Shadow && self.has_shadow()
    }
}
