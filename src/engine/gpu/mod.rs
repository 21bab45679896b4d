//! The GPU engine: rollouts in wgpu compute shaders (f32), one invocation per rollout.
//!
//! Buffers and pipelines are created once per run and reused for every step and batch;
//! states stay on the device. Per-time terms (`TimeTerms::cast::<f32>()` layout) are
//! uploaded once. A batch runs as plan (`GpuEngine::plan`, `prepare`), groups
//! (`Batch::run_groups`) and fold (`Batch::remove_diverged`, `batch::fold`). Its
//! [`ModelPath`] is chosen in one place, `ModelPath::choose`, from the model's capabilities
//! ([`Model::signal`], [`Model::closed_form`]):
//!
//! - [`ModelPath::AnalyticInShader`]: the model is evaluated in-shader and all steps of a
//!   group of rollouts are encoded in one submission (a `steps` and a `reduce` dispatch per
//!   step, see `buffers::STEPS_PER_DISPATCH`), with no host round trip per step.
//! - [`ModelPath::GlobalLinearInShader`]: the global linear model, in-shader too (`B⁺`, `B`
//!   constant, `h = c + A q`, from one block uploaded per batch,
//!   [`crate::model::GlobalModel::device_block`]). When its prediction errors are measured
//!   or samples collected, every slot records its trajectory and the host books the
//!   transitions from them after the group (`host::observe_recorded`), exactly as the
//!   per-step path would.
//! - [`ModelPath::HostModel`]: the weighted model (and any other run that collects samples
//!   or measures prediction errors): each step reads the states back, queries the CPU model
//!   (`DynamicsModel<f32>::local_model`, in parallel with rayon, at the point
//!   `Controller::aim` gives), uploads B⁺ and h per rollout and dispatches that one step.
//!   The slots of a group are split in two halves (at a multiple of 64), each with its own
//!   buffers, run by two host threads: while the CPU answers one half's queries, the device
//!   steps the other (double buffering; bit-identical to one group, tested).
//! - [`ModelPath::HostController`]: the GP inverse dynamics, whose torque map follows the
//!   law, so on the same per-step path the host runs the whole `Controller::step` per slot
//!   (the f32 controller of the CPU engine, its per-rollout state kept on the host) and
//!   uploads `u`, `u_MB`, `uᶜ_MB`, `u_PD`; the device integrates, records and reduces.
//!
//! **Moments and divergence.** Per step, every rollout writes `q − μ` (zero once diverged) to
//! device scratch, and a `reduce` kernel sums, per group of 64 consecutive slots, step and
//! joint, those values and their squares in slot order (f32): sums over the rollouts that
//! have *not diverged yet*. Each rollout records the step at which it diverged. The host
//! sums the 64-slot partials in f64 in slot order (over all groups and halves). A rollout that diverges at step `k`
//! contributed to steps `0..k`; docs/math.md §9 excludes it from all steps, so the diverged
//! rollouts are re-run (bit-identical: counter-based RNG, same kernel, same inputs) in a
//! second pass whose partial sums are exactly their pre-divergence contributions, and these
//! are subtracted. The only difference to a kept-only sum is the f32 grouping of the
//! workgroup partials (relative ~1e-7 of the summed magnitude). Per-rollout outcomes
//! (divergence step, Σ pd_share, Σ clipped: a few floats per rollout) are read back; full
//! trajectories only for rollouts `< req.record_below`.
//!
//! Rollouts are split into groups that fit the adapter's limits (checked up front; a run that
//! cannot fit gets [`EngineError::TooLarge`], never a validation panic).
//!
//! **Files.** `layout`: the Rust mirrors of the shader's structs; `buffers`: strides,
//! packing, buffer creation and read-back; `device`: adapter, device and the shared
//! context; `pipelines`: shader composition, the system code, the pipeline cache; `path`:
//! the model path and its choice; `plan`: capacity under the adapter's limits; `run`: the
//! buffers and pipelines of a run; `batch`: the groups of a batch and the fold of their
//! sums; `group`: one group of slots (params, dispatches, read-back); `host`: the per-step
//! host-model work; `error`: wgpu errors as [`EngineError`]s; `kernels` (unit tests only):
//! single-kernel dispatches of the equivalence tests.

mod batch;
mod buffers;
mod device;
mod disk_cache;
mod error;
mod group;
mod host;
#[cfg(test)]
mod kernels;
mod layout;
mod path;
mod pipelines;
mod plan;
mod run;

use super::transition;
use super::{BatchOutput, BatchRequest, Engine, EngineError, RolloutSetup};
use crate::control::{Controller, TimeTerms};
use crate::metrics::Moments;
use crate::model::{ClosedForm, Model};
use batch::Batch;
use buffers::WG;
use host::HostInputs;
use plan::Capacity;
use run::{RunState, Shape};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

pub use device::{GpuContext, context, quiet_display_probe};
pub use path::ModelPath;

/// Largest number of rollout slots of one dispatch group (bounds host staging memory).
const MAX_GROUP: usize = 1 << 18;

/// Batched rollouts on a GPU adapter in f32.
pub struct GpuEngine {
    ctx: Arc<GpuContext>,
    terms: TimeTerms<f32>,
    done: usize,
    /// The run's buffers: one set, or on the host path two (one per half of a group).
    runs: Vec<RunState>,
    force_host_model: bool,
    /// Split host-path groups in two halves stepped in parallel (off: one group, for tests).
    double_buffer: bool,
    max_group: usize,
    /// Host time in uploads and in copies out of mapped staging buffers, ns (device-side
    /// copies run inside the submissions and are not separated).
    transfer_ns: AtomicU64,
}

impl GpuEngine {
    /// An engine on the process's adapter ([`EngineError::NoAdapter`] without one).
    pub fn new(terms: &TimeTerms<f64>) -> Result<Self, EngineError> {
        Ok(Self::with_context(context()?, terms))
    }

    pub fn with_context(ctx: Arc<GpuContext>, terms: &TimeTerms<f64>) -> Self {
        Self {
            ctx,
            terms: terms.cast(),
            done: 0,
            runs: Vec::new(),
            force_host_model: false,
            double_buffer: true,
            max_group: MAX_GROUP,
            transfer_ns: AtomicU64::new(0),
        }
    }

    /// Caps the rollouts per dispatch group (rounded down to a multiple of 64, at least 64)
    /// below what the adapter's limits allow: exercises the chunking in tests.
    pub fn with_max_group(mut self, rollouts: usize) -> Self {
        self.max_group = rollouts.clamp(WG, MAX_GROUP);
        self
    }

    /// Runs the per-step host-model path (states read back, the CPU model queried, B⁺ and h
    /// uploaded) even for the analytic model: the path learned models take, for tests.
    pub fn with_host_model(mut self, on: bool) -> Self {
        self.force_host_model = on;
        self
    }

    /// Where the last batch's model was evaluated; `None` before the first batch.
    pub fn model_path(&self) -> Option<ModelPath> {
        self.runs.first().map(|r| r.shape.path)
    }

    /// Splits host-path groups in two halves stepped in parallel (the default); off runs each
    /// group whole, for tests of the split.
    pub fn with_double_buffer(mut self, on: bool) -> Self {
        self.double_buffer = on;
        self
    }
}

/// What a batch runs (see [`GpuEngine::plan`]).
struct BatchPlan {
    /// Its path and what its run states must hold.
    want: plan::Want,
    /// Every slot records its trajectory, and the transitions are booked from them.
    record_all: bool,
    /// The global linear model's block, uploaded once per batch (its path only).
    block: Option<Vec<f32>>,
}

impl GpuEngine {
    /// Refuses what the engine does not run: batches out of order or empty, open-loop
    /// torques, the CPU-only settings ([`crate::control::cpu_only_setting`]), rollout indices
    /// beyond `u32`.
    fn check(&self, setup: &RolloutSetup, req: &BatchRequest) -> Result<(), EngineError> {
        let (first, end) = (req.first, req.first + req.count);
        if first != self.done || req.count == 0 {
            return Err(EngineError::OutOfOrder { first, end, done: self.done });
        }
        if setup.control.open_loop.is_some() {
            return Err(EngineError::Unsupported {
                engine: "the GPU engine",
                what: "open-loop torques (bench --controller off)",
            });
        }
        if let Some(what) = setup.control.cpu_only() {
            return Err(EngineError::Unsupported { engine: "the GPU engine", what });
        }
        if u32::try_from(end).is_err() {
            return Err(EngineError::TooLarge { reason: format!("rollout index {end} exceeds u32") });
        }
        Ok(())
    }

    /// The plan of a batch: the path [`ModelPath::choose`] gives, and for the global linear
    /// model its block. When its transitions are observed (prediction errors, samples), every
    /// slot records and the host books them from the trajectories, so groups shrink to what
    /// the trajectory buffer holds; where not even one workgroup's trajectories fit, the
    /// batch takes the per-step host path instead.
    fn plan(&self, setup: &RolloutSetup, model: &Model, req: &BatchRequest) -> Result<BatchPlan, EngineError> {
        let observe = transition::wants_observation(setup, req.collect_samples);
        let path = ModelPath::choose(model, self.force_host_model, observe);
        let want = plan::Want {
            path,
            shadow: setup.control.has_shadow(),
            global_block: 0,
            rec: req.record_below.saturating_sub(req.first).min(req.count),
            max_group: self.max_group,
        };
        let plain = BatchPlan { want, record_all: false, block: None };
        let block = match (path, model.closed_form()) {
            (ModelPath::GlobalLinearInShader, Some(ClosedForm::Linear(m))) => m.device_block(),
            _ => return Ok(plain),
        };
        let want = plan::Want { global_block: block.len(), ..want };
        if !observe {
            return Ok(BatchPlan { want, record_all: false, block: Some(block) });
        }
        let all = plan::Want { rec: req.count, ..want };
        let rec_cap = plan::capacity(&self.ctx.limits, &self.terms, all)?.rec_cap;
        Ok(if rec_cap >= req.count.min(WG) {
            BatchPlan { want: all, record_all: true, block: Some(block) }
        } else {
            BatchPlan { want: plan::Want { path: ModelPath::HostModel, ..plain.want }, ..plain }
        })
    }

    /// The group and trajectory capacity of a run, with run states that hold them (the
    /// current ones if big enough and made for the same path): one, or two on the host path
    /// with double buffering (each holds a whole group, so either may run any half).
    fn prepare(&mut self, setup: &RolloutSetup, want: plan::Want, count: usize) -> Result<Capacity, EngineError> {
        let Capacity { cap, rec_cap } = plan::capacity(&self.ctx.limits, &self.terms, want)?;
        let group_cap = cap.min(count.next_multiple_of(WG));
        let sets = if want.path.is_host() && self.double_buffer { 2 } else { 1 };
        let fits = |r: &RunState| {
            r.shape.path == want.path
                && r.shape.shadow == want.shadow
                && r.shape.global_block == want.global_block
                && r.shape.cap >= group_cap
                && r.shape.rec_cap >= rec_cap
        };
        if self.runs.len() != sets || !self.runs.iter().all(fits) {
            let prev = self.runs.first().map(|r| r.shape);
            let shape = Shape {
                cap: group_cap.max(prev.map_or(0, |p| p.cap)),
                rec_cap: rec_cap.max(prev.map_or(0, |p| p.rec_cap)),
                path: want.path,
                shadow: want.shadow,
                global_block: want.global_block,
            };
            self.runs.clear();
            for _ in 0..sets {
                self.runs.push(RunState::new(&self.ctx, &self.terms, setup, shape)?);
            }
        }
        Ok(Capacity { cap, rec_cap })
    }
}

impl Engine for GpuEngine {
    fn backend(&self) -> String {
        "gpu-f32".to_string()
    }

    fn transfer_seconds(&self) -> Option<f64> {
        Some(self.transfer_ns.load(Ordering::Relaxed) as f64 * 1e-9)
    }

    fn adapter(&self) -> Option<String> {
        Some(self.ctx.adapter_name())
    }

    fn run_batch(
        &mut self,
        setup: &RolloutSetup,
        model: &Model,
        req: &BatchRequest,
        moments: &mut Moments,
        progress: &(dyn Fn(u64) + Sync),
    ) -> Result<BatchOutput, EngineError> {
        self.check(setup, req)?;
        let BatchPlan { want, record_all, block } = self.plan(setup, model, req)?;
        let Capacity { cap, .. } = self.prepare(setup, want, req.count)?;
        if self.runs.is_empty() {
            return Err(EngineError::Gpu { reason: "no run state".into() });
        }
        if let Some(b) = &block {
            for run in &self.runs {
                self.ctx.queue.write_buffer(&run.model, 0, bytemuck::cast_slice(b));
            }
        }
        let controller = Controller::new(&self.terms, setup.control, setup.rng, setup.substeps);
        let batch = Batch {
            ctx: &self.ctx,
            runs: &self.runs,
            terms: &self.terms,
            transfer_ns: &self.transfer_ns,
            host: HostInputs { setup, model, controller: &controller, collect: req.collect_samples, path: want.path },
            req,
            record_all,
            cap,
        };
        let mut booked = batch.run_groups(progress)?;
        batch.remove_diverged(&mut booked.sums, &booked.diverged)?;
        batch::fold(&self.terms, &booked, moments);
        self.done = req.first + req.count;
        Ok(booked.out)
    }
}
