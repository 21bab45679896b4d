//! The ProMP controller (thesis §2.3.2, §3.1.4, §3.1.5; docs/math.md §3–§5, §7, §8).
//!
//! - [`terms`]: per-time terms, f64, computed once per step and shared by every rollout;
//! - [`controller`]: [`Controller`], one evaluation per rollout and step (the mirror of the
//!   shader's `control()`), built from the pieces below;
//! - [`law`]: the per-sample model-based law `u_MB = B⁺ (μ̇_k + G_k (y − μ_k) − h)`, the
//!   discrete-time variant, and the motor noise;
//! - [`plan`]: the plan law's per-ProMP terms and per-rollout sample;
//! - [`pd`]: the PD backup on the conditioned mean reference;
//! - [`clip`]: rate clipping of the model-based signal.

pub mod clip;
pub mod controller;
pub mod law;
pub mod pd;
pub mod plan;
pub mod terms;

pub use clip::ClipMode;
pub use controller::{Aim, ControlSignals, ControlState, Controller};
pub use law::LawKind;
pub use pd::{JointGains, PdGainMode, PdReference};
pub use plan::{MAX_PLAN_RANK, PlanTerms};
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
    /// How the PD gains are set per step.
    pub pd_gain_mode: PdGainMode,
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
    /// Exploration: white torque noise of this sd per joint (N·m) added to the applied signal
    /// (`rollouts.online_excitation`), not to the shadow's, so that the law and the PD backup
    /// take it out again: online learning needs variation of u beyond what the state explains,
    /// which the plan law, without motor noise, does not give.
    pub excitation: Option<Vec<f64>>,
}

impl Default for ControlSettings {
    /// The discrete law alone: no PD backup, no clipping, no push, no excitation.
    fn default() -> Self {
        Self {
            law: LawKind::Discrete,
            pd: None,
            pd_reference: PdReference::Shadow,
            pd_gain_mode: PdGainMode::Fixed,
            clip: None,
            clip_mode: ClipMode::Shadow,
            open_loop: None,
            feedforward: true,
            push: None,
            excitation: None,
        }
    }
}

/// An external torque over one control step.
#[derive(Clone, Debug, PartialEq)]
pub struct PushStep {
    /// The control step k it is applied over, `[t_k, t_{k+1})`.
    pub step: usize,
    /// Torque per joint, N·m (D values).
    pub torque: Vec<f64>,
}

/// The first of the settings only the CPU engines run, as the config spells it (`None`:
/// the GPU engine runs them all): a push, no feed-forward, clipping of the difference to the
/// plan's signal, the uncertainty-scheduled PD gains. The one list both the config's check and
/// the GPU engine's refusal read.
pub fn cpu_only_setting(
    push: bool,
    feedforward: bool,
    clip_mode: ClipMode,
    gain_mode: PdGainMode,
) -> Option<&'static str> {
    if push {
        Some("control.push")
    } else if !feedforward {
        Some("control.feedforward = false")
    } else if clip_mode == ClipMode::Plan {
        Some("control.clip_mode = \"plan\"")
    } else if gain_mode == PdGainMode::Uncertainty {
        Some("control.pd_gain_mode = \"uncertainty\"")
    } else {
        None
    }
}

impl ControlSettings {
    /// [`cpu_only_setting`] of these settings (clipping and the PD off make their modes moot).
    pub fn cpu_only(&self) -> Option<&'static str> {
        let clip_mode = if self.clip.is_some() { self.clip_mode } else { ClipMode::Signal };
        let gain_mode = if self.pd.is_some() { self.pd_gain_mode } else { PdGainMode::Fixed };
        cpu_only_setting(self.push.is_some(), self.feedforward, clip_mode, gain_mode)
    }

    /// Whether each rollout carries a shadow rollout (PD on, shadow reference): one more model
    /// query per step.
    pub fn has_shadow(&self) -> bool {
        self.pd.is_some() && self.pd_reference == PdReference::Shadow
    }

    /// Whether each rollout draws a plan (the plan law, or the PD backup towards the plan).
    pub fn uses_plan(&self) -> bool {
        self.law == LawKind::Plan || (self.pd.is_some() && self.pd_reference == PdReference::Plan)
    }

    /// Whether the rate limit applies to the difference to the shadow's signal
    /// ([`ClipMode::Shadow`] with clipping on and a shadow to compare with).
    pub fn clips_shadow_difference(&self) -> bool {
        self.clip.is_some() && self.clip_mode == ClipMode::Shadow && self.has_shadow()
    }

    /// Whether the rate limit applies to the difference to the signal at the rollout's plan
    /// ([`ClipMode::Plan`] with clipping on and a plan).
    pub fn clips_plan_difference(&self) -> bool {
        self.clip.is_some() && self.clip_mode == ClipMode::Plan && self.uses_plan()
    }
}
