//! Rollout engines: execute the ProMP controller on a batch of rollouts.
//!
//! An engine takes the run's fixed inputs ([`RolloutSetup`]), a dynamics [`Model`] and a
//! contiguous range of rollout indices ([`BatchRequest`]), and adds the batch to the
//! run's [`Moments`]. Rollout `r` draws its randomness from `(seed, stream, r, step, lane)`,
//! so results do not depend on how rollouts are split into batches or threads.

pub mod cpu;
pub mod gpu;
pub(crate) mod transition;

pub use cpu::{CpuEngine, LaneEngine, Pack};
pub use gpu::GpuEngine;

use crate::control::{ControlSettings, TimeTerms};
use crate::metrics::{Moments, StatSums};
use crate::model::{Model, Samples};
use crate::rng::Rng;
use crate::system::System;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EngineError {
    #[error("batch of rollouts {first}..{end} is not contiguous with the {done} already run")]
    OutOfOrder { first: usize, end: usize, done: usize },
    #[error("no GPU adapter: {reason} (use --backend cpu, or install a Vulkan driver such as mesa-vulkan-drivers)")]
    NoAdapter { reason: String },
    /// An adapter setting of the environment (`WGPU_BACKEND`, `WGPU_ADAPTER_NAME`) that
    /// selects none: the setting is what to change, not the driver.
    #[error("no GPU adapter: {reason}")]
    AdapterSetting { reason: String },
    #[error("GPU error: {reason}")]
    Gpu { reason: String },
    #[error("the run does not fit the GPU adapter's limits: {reason}")]
    TooLarge { reason: String },
    #[error("{engine} does not support {what}")]
    Unsupported { engine: &'static str, what: &'static str },
}

/// What every batch of a run shares.
pub struct RolloutSetup<'a> {
    pub system: &'a System,
    pub terms: &'a TimeTerms<f64>,
    pub control: &'a ControlSettings,
    pub rng: Rng,
    /// RK4 substeps per control step.
    pub substeps: usize,
    /// Divergence bound per joint: a rollout diverges when `|q_ki − μ_ki|` exceeds it
    /// (docs/math.md §9: `5·max_k σ_ki`) or its state is not finite.
    pub bounds: &'a [f64],
    /// Compare the model with the true central-difference linearisation at every step
    /// (costly; only meaningful for learned models).
    pub measure_prediction: bool,
}

/// A contiguous range of rollouts to run.
#[derive(Clone, Debug, PartialEq)]
pub struct BatchRequest {
    pub first: usize,
    pub count: usize,
    /// Record full trajectories of rollouts with index below this.
    pub record_below: usize,
    /// Return every finite transition as a regression sample (online learning).
    pub collect_samples: bool,
}

/// One rollout's recorded trajectory. Entries after a divergence are NaN.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    pub rollout: usize,
    /// `y_k`, T × 2D row-major.
    pub states: Vec<f64>,
    /// Applied `u_k`, (T − 1) × D row-major.
    pub controls: Vec<f64>,
    pub diverged: bool,
}

/// Per-rollout outcome, for learning curves.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RolloutOutcome {
    pub diverged: bool,
    pub stats: StatSums,
}

/// What a batch returns besides its contribution to the moments (all in rollout order).
#[derive(Clone, Debug, PartialEq)]
pub struct BatchOutput {
    pub trajectories: Vec<Trajectory>,
    /// Every finite transition, when the request collects samples (online learning).
    pub samples: Samples,
    pub outcomes: Vec<RolloutOutcome>,
}

impl BatchOutput {
    /// An empty output for a system of `dof` degrees of freedom.
    pub fn new(dof: usize) -> Self {
        Self { trajectories: Vec::new(), samples: Samples::new(dof), outcomes: Vec::new() }
    }
}

/// A rollout engine.
pub trait Engine {
    /// Human-readable backend, e.g. "cpu-f64".
    fn backend(&self) -> String;

    /// The GPU adapter the engine runs on ("name (backend, device type)"); `None` on the CPU.
    fn adapter(&self) -> Option<String> {
        None
    }

    /// Host↔device transfer time so far, s (`None` for engines without a device).
    fn transfer_seconds(&self) -> Option<f64> {
        None
    }

    /// Runs rollouts `req.first .. req.first + req.count`, adding them to `moments`.
    /// `progress` is called with the number of rollouts just finished.
    fn run_batch(
        &mut self,
        setup: &RolloutSetup,
        model: &Model,
        req: &BatchRequest,
        moments: &mut Moments,
        progress: &(dyn Fn(u64) + Sync),
    ) -> Result<BatchOutput, EngineError>;
}
