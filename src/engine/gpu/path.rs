//! Where a batch evaluates its model: [`ModelPath`], the shaders' `MODEL_SRC`, chosen in one
//! place ([`ModelPath::choose`]) from the model's capabilities.

use crate::model::{ClosedForm, Model, Signal};

/// Where the model of a batch is evaluated: the value of the shaders' `MODEL_SRC` override.
///
/// The discriminants are those of the `MODEL_*` constants of `shaders/step.wgsl` (the layout
/// test compares them with naga's parse of the composed shader).
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ModelPath {
    /// The analytic model in-shader: all steps of a group in one submission.
    AnalyticInShader = 0,
    /// The per-step host path: the states read back, the CPU model queried per slot and its
    /// `B⁺` and `h` uploaded before each step.
    HostModel = 1,
    /// The global linear model in-shader (`B⁺`, `B` constant, `h = c + A q`), from one block
    /// uploaded per batch.
    GlobalLinearInShader = 2,
    /// The per-step host path with the whole controller on the host: it uploads the signals
    /// `u`, `u_MB`, `uᶜ_MB`, `u_PD` per slot and the device integrates them.
    HostController = 3,
}

impl ModelPath {
    /// The path of `model`: an inverse model ([`Signal::Acceleration`]) needs its torque map
    /// after the law, which only the host has, so the host runs the controller; a forward
    /// model with a closed form runs in-shader, unless `force_host` (tests) or, for the
    /// analytic model, `observe` (its transitions are booked per step on the host; the global
    /// linear model books them from recorded trajectories instead); any other model is
    /// queried on the host.
    pub(super) fn choose(model: &Model, force_host: bool, observe: bool) -> Self {
        match (model.signal(), model.closed_form()) {
            (Signal::Acceleration, _) => Self::HostController,
            (Signal::Torque, _) if force_host => Self::HostModel,
            (Signal::Torque, Some(ClosedForm::Linear(_))) => Self::GlobalLinearInShader,
            (Signal::Torque, Some(ClosedForm::System)) if !observe => Self::AnalyticInShader,
            (Signal::Torque, _) => Self::HostModel,
        }
    }

    /// Whether the host steps the slots: one dispatch per step, the states read back after
    /// each (a larger scratch buffer per slot for the uploads).
    pub fn is_host(self) -> bool {
        matches!(self, Self::HostModel | Self::HostController)
    }
}
