//! The GPU engine: rollouts in wgpu compute shaders (f32), one invocation per rollout.
//!
//! - Buffers and pipelines are created once per run and reused for every step and batch;
//!   states stay on the device. Per-time terms (`TimeTerms::cast::<f32>()` layout) are
//!   uploaded once.
//! - Analytic model: the model is evaluated in-shader and all steps of a group of rollouts are
//!   encoded in one submission (a `steps` and a `reduce` dispatch per step, see
//!   `buffers::STEPS_PER_DISPATCH`), with no host round trip per step.
//! - Global linear model: evaluated in-shader too (`B⁺`, `B` constant, `h = c + A q`, from
//!   one block uploaded per batch, [`crate::model::GlobalModel::device_block`]). When its
//!   prediction errors are measured or samples collected, every slot records its trajectory
//!   and the host books the transitions from them after the group (`host::observe_recorded`),
//!   exactly as the per-step path would.
//! - Weighted model (and any other run that collects samples or measures prediction errors):
//!   each step reads the states back, queries the CPU model (`DynamicsModel<f32>::local_model`, in
//!   parallel with rayon, at the point `Controller::aim` gives),
//!   uploads B⁺ and h per rollout and dispatches that one step. The slots of a group are
//!   split in two halves (at a multiple of 64), each with its own buffers, run by two host
//!   threads: while the CPU answers one half's queries, the device steps the other
//!   (double buffering; bit-identical to one group, tested).
//! - GP inverse dynamics: its torque map follows the law, so on the same per-step path the
//!   host runs the whole `Controller::step` per slot (the f32 controller of the CPU engine,
//!   its per-rollout state kept on the host) and uploads `u`, `u_MB`, `uᶜ_MB`, `u_PD`; the
//!   device integrates, records and reduces (`MODEL_SRC = 3`).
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
//! context; `pipelines`: shader composition, the system code, the pipeline cache; `plan`:
//! capacity under the adapter's limits; `run`: the buffers and pipelines of a run; `group`:
//! one group of slots (params, dispatches, read-back); `host`: the per-step host-model work;
//! `error`: wgpu errors as [`EngineError`]s; `kernels` (unit tests only): single-kernel
//! dispatches of the equivalence tests.

mod buffers;
mod device;
mod error;
mod group;
mod host;
#[cfg(test)]
mod kernels;
mod layout;
mod pipelines;
mod plan;
mod run;

use super::transition;
use super::{BatchOutput, BatchRequest, Engine, EngineError, RolloutOutcome, RolloutSetup, Trajectory};
use crate::control::{Controller, TimeTerms};
use crate::metrics::{ChunkAccum, Moments};
use crate::model::Model;
use buffers::WG;
use group::{GroupJob, GroupOut};
use host::HostInputs;
use plan::Capacity;
use run::{RunState, Shape};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

pub use device::{GpuContext, context, quiet_display_probe};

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

    /// Where the last batch's model was evaluated: `"analytic in-shader"`, `"global linear
    /// in-shader"` or `"host"` (the per-step host path); `None` before the first batch.
    pub fn model_path(&self) -> Option<&'static str> {
        self.runs.first().map(|r| match r.shape.model_source() {
            0 => "analytic in-shader",
            2 => "global linear in-shader",
            3 => "host controller",
            _ => "host",
        })
    }

    /// Splits host-path groups in two halves stepped in parallel (the default); off runs each
    /// group whole, for tests of the split.
    pub fn with_double_buffer(mut self, on: bool) -> Self {
        self.double_buffer = on;
        self
    }
}

impl GpuEngine {
    /// The group and trajectory capacity of a run, with run states that hold them (the
    /// current ones if big enough and made for the same path): one, or two on the host path
    /// with double buffering (each holds a whole group, so either may run any half).
    fn prepare(&mut self, setup: &RolloutSetup, want: plan::Want, count: usize) -> Result<Capacity, EngineError> {
        let Capacity { cap, rec_cap } = plan::capacity(&self.ctx.limits, &self.terms, want)?;
        let (host_model, shadow) = (want.host_model, want.shadow);
        let group_cap = cap.min(count.next_multiple_of(WG));
        let sets = if host_model && self.double_buffer { 2 } else { 1 };
        let fits = |r: &RunState| {
            r.shape.host_model == host_model
                && r.shape.host_control == want.host_control
                && r.shape.shadow == shadow
                && r.shape.global_block == want.global_block
                && r.shape.cap >= group_cap
                && r.shape.rec_cap >= rec_cap
        };
        if self.runs.len() != sets || !self.runs.iter().all(fits) {
            let prev = self.runs.first().map(|r| r.shape);
            let shape = Shape {
                cap: group_cap.max(prev.map_or(0, |p| p.cap)),
                rec_cap: rec_cap.max(prev.map_or(0, |p| p.rec_cap)),
                host_model,
                host_control: want.host_control,
                shadow,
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

/// Adds the workgroup partials `parts` (`w` floats per workgroup) to `sums`, in f64 and in
/// workgroup order.
fn add_partials(sums: &mut [f64], parts: &[f32]) {
    for group in parts.chunks_exact(sums.len()) {
        for (acc, &p) in sums.iter_mut().zip(group) {
            *acc += p as f64;
        }
    }
}

/// Appends the outcomes, the trajectories of slots `0..nrec` and the samples of group `g`
/// (slots `ids`) to `out`; returns the rollouts that diverged after step 0.
fn book_group(t: &TimeTerms<f32>, g: GroupOut, ids: &[u32], nrec: usize, out: &mut BatchOutput) -> Vec<u32> {
    let (n, d, steps) = (t.n, t.n / 2, t.steps);
    let mut diverged_ids = Vec::new();
    for (s, &id) in ids.iter().enumerate() {
        let div = g.slots.divergence(s);
        let diverged = !g.slots.alive(s);
        if diverged && div > 0 {
            diverged_ids.push(id);
        }
        let mut stats = g.pred[s];
        let (pd_share, clipped) = g.slots.shares(s);
        stats.pd_share = pd_share as f64;
        stats.clipped = clipped as f64;
        stats.control_steps = if diverged { div as u64 } else { (steps - 1) as u64 };
        out.outcomes.push(RolloutOutcome { diverged, stats });
        if s < nrec {
            let ts = buffers::traj_stride(steps, n, d);
            let tr = &g.traj[s * ts..(s + 1) * ts];
            out.trajectories.push(Trajectory {
                rollout: id as usize,
                states: tr[..steps * n].iter().map(|&v| v as f64).collect(),
                controls: tr[steps * n..].iter().map(|&v| v as f64).collect(),
                diverged,
            });
        }
    }
    for s in &g.samples {
        out.samples.append(s);
    }
    diverged_ids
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
        if !setup.control.feedforward || setup.control.push.is_some() {
            return Err(EngineError::Unsupported {
                engine: "the GPU engine",
                what: "control.feedforward = false or control.push (use --backend cpu)",
            });
        }
        if u32::try_from(end).is_err() {
            return Err(EngineError::TooLarge { reason: format!("rollout index {end} exceeds u32") });
        }
        let (d, steps) = (self.terms.n / 2, self.terms.steps);
        let want_rec = req.record_below.saturating_sub(first).min(req.count);
        let shadow = setup.control.has_shadow();
        let observe = transition::wants_observation(setup, req.collect_samples);
        // The GP's torque map runs on the host, after the law: the host runs the whole
        // controller there and the device integrates what it uploads.
        let host_control = matches!(model, Model::Gp(_));
        let mut want = plan::Want {
            host_model: host_control,
            host_control,
            shadow,
            global_block: 0,
            rec: want_rec,
            max_group: self.max_group,
        };
        // The global linear model runs on the device; its transitions (prediction errors,
        // learning samples) are then booked from recorded trajectories, so every slot records,
        // and groups shrink to what the trajectory buffer holds (the host path otherwise).
        let block = match model {
            Model::Global(m) if !self.force_host_model => Some(m.device_block()),
            _ => None,
        };
        let mut record_all = false;
        match &block {
            Some(b) => {
                want.global_block = b.len();
                if observe {
                    let all = plan::Want { rec: req.count, ..want };
                    let rec_cap = plan::capacity(&self.ctx.limits, &self.terms, all)?.rec_cap;
                    if rec_cap >= req.count.min(WG) {
                        (want, record_all) = (all, true);
                    } else {
                        want = plan::Want { host_model: true, global_block: 0, ..want };
                    }
                }
            }
            None => {
                want.host_model = host_control || self.force_host_model || model.is_learned() || observe;
            }
        }
        let Capacity { cap, .. } = self.prepare(setup, want, req.count)?;
        if self.runs.is_empty() {
            return Err(EngineError::Gpu { reason: "no run state".into() });
        }
        if let (Some(b), true) = (&block, want.global_block > 0) {
            for run in &self.runs {
                self.ctx.queue.write_buffer(&run.model, 0, bytemuck::cast_slice(b));
            }
        }
        let rc = self.runs[0].shape.rec_cap;
        let controller = Controller::new(&self.terms, setup.control, setup.rng, setup.substeps);
        let run_group = |run: &RunState, ids: &[u32], nrec: usize, collect: bool| {
            group::run_group(&GroupJob {
                ctx: &self.ctx,
                run,
                terms: &self.terms,
                transfer_ns: &self.transfer_ns,
                ids,
                nrec,
                host: HostInputs { setup, model, controller: &controller, collect, host_control },
            })
        };

        let w = steps * 2 * d;
        let mut sums = vec![0.0f64; w];
        let mut out = BatchOutput::new(d);
        let mut diverged_ids = Vec::new();
        let mut start = first;
        while start < end {
            let rec_left = req.record_below.saturating_sub(start);
            let left = end - start;
            let size = if record_all {
                cap.min(if rc >= left { left } else { rc - rc % WG })
            } else if rec_left > 0 && rc > 0 {
                cap.min(rc.max(WG))
            } else {
                cap
            }
            .min(left);
            let ids: Vec<u32> = (start as u32..(start + size) as u32).collect();
            let nrec = rec_left.min(size).min(rc);
            let run_nrec = if record_all { size } else { nrec };
            // The halves: the first at a multiple of 64 slots, so that the workgroup
            // partials are those of the whole group.
            let half = if self.runs.len() == 2 { (size / 2).next_multiple_of(WG) } else { size };
            let groups = if half < size {
                let (a, b) = ids.split_at(half);
                let (ga, gb) = std::thread::scope(|scope| {
                    let second =
                        scope.spawn(|| run_group(&self.runs[1], b, run_nrec.saturating_sub(half), req.collect_samples));
                    let ga = run_group(&self.runs[0], a, run_nrec.min(half), req.collect_samples);
                    (ga, second.join())
                });
                let gb = gb.map_err(|_| EngineError::Gpu { reason: "a host-path thread panicked".into() })?;
                vec![(ga?, a), (gb?, b)]
            } else {
                vec![(run_group(&self.runs[0], &ids, run_nrec, req.collect_samples)?, &ids[..])]
            };
            for (mut g, ids) in groups {
                if record_all {
                    let inputs = HostInputs {
                        setup,
                        model,
                        controller: &controller,
                        collect: req.collect_samples,
                        host_control,
                    };
                    (g.samples, g.pred) = host::observe_recorded(&inputs, &g.slots, &g.traj, steps);
                }
                add_partials(&mut sums, &g.partials[..ids.len().div_ceil(WG) * w]);
                let nrec = nrec.saturating_sub((ids[0] as usize) - start).min(ids.len());
                diverged_ids.extend(book_group(&self.terms, g, ids, nrec, &mut out));
            }
            progress(size as u64);
            start += size;
        }
        // Remove the pre-divergence contributions of diverged rollouts (see the module docs).
        for chunk in diverged_ids.chunks(cap) {
            let g = run_group(&self.runs[0], chunk, 0, false)?;
            let mut total = vec![0.0f64; w];
            add_partials(&mut total, &g.partials[..chunk.len().div_ceil(WG) * w]);
            for (a, b) in sums.iter_mut().zip(&total) {
                *a -= b;
            }
        }
        let mut acc = ChunkAccum::new(steps, d);
        // The device reduces per-time sums only; corr_error needs cross-time sums.
        acc.cross = None;
        for o in &out.outcomes {
            if o.diverged {
                acc.diverged += 1;
            } else {
                acc.kept += 1;
                acc.stats.add(&o.stats);
            }
        }
        for k in 0..steps {
            for i in 0..d {
                acc.sum[k * d + i] = sums[k * 2 * d + i];
                acc.sumsq[k * d + i] = sums[k * 2 * d + d + i];
            }
        }
        moments.add_totals(&acc);
        self.done = end;
        Ok(out)
    }
}
