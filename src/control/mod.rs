//! The ProMP controller (thesis §2.3.2, §3.1.4, §3.1.5; DESIGN §4).
//!
//! - [`terms`]: per-time terms, f64, computed once per step and shared by every rollout;
//! - [`law`]: the per-sample model-based law `u_MB = B⁺ (μ̇_k + G_k (y − μ_k) − h)` and its noise;
//! - [`pd`]: the PD backup on the conditioned mean reference;
//! - [`clip`]: rate clipping of the model-based signal.

pub mod clip;
pub mod law;
pub mod pd;
pub mod terms;

pub use terms::TimeTerms;

use crate::config::{JointGains, LawKind};

/// Which corrective actions run beside the model-based law.
#[derive(Clone, Debug, PartialEq)]
pub struct ControlSettings {
    /// Which model-based law runs (DESIGN §4's continuous-time law by default).
    pub law: LawKind,
    /// PD backup gains, when the backup is on.
    pub pd: Option<JointGains>,
    /// Rate limit per joint (units of u per second), when clipping is on.
    pub clip: Option<Vec<f64>>,
    /// Open-loop torques `u_k` ((T − 1) × D, row-major) applied *instead of* the controller:
    /// no model query, law, noise, PD or clipping (benchmarks of the integration alone).
    pub open_loop: Option<Vec<f64>>,
}
