//! The GPU engine: rollouts in wgpu compute shaders (f32), one invocation per rollout.
//!
//! - Buffers and pipelines are created once per run and reused for every step and batch;
//!   states stay on the device. Per-time terms (`TimeTerms::cast::<f32>()` layout) are
//!   uploaded once.
//! - Analytic model: the model is evaluated in-shader and all steps of a group of rollouts are
//!   encoded in one submission (a `steps` and a `reduce` dispatch per step, see
//!   [`buffers::STEPS_PER_DISPATCH`]), with no host round trip per step.
//! - Learned models (and any run that collects samples or measures prediction errors): each
//!   step reads the states back, queries the CPU model (`DynamicsModel<f32>::local_model`, in
//!   parallel with rayon; for the discrete law at the host's `law::discrete_target` point),
//!   uploads B⁺ and h per rollout and dispatches that one step.
//!
//! **Moments and divergence.** Per step, every rollout writes `q − μ` (zero once diverged) to
//! device scratch, and a `reduce` kernel sums, per group of 64 consecutive slots, step and
//! joint, those values and their squares in slot order (f32): sums over the rollouts that
//! have *not diverged yet*. Each rollout records the step at which it diverged. The host
//! sums the 64-slot partials in f64 in group order. A rollout that diverges at step `k`
//! contributed to steps `0..k`; DESIGN §5 excludes it from all steps, so the diverged
//! rollouts are re-run (bit-identical: counter-based RNG, same kernel, same inputs) in a
//! second pass whose partial sums are exactly their pre-divergence contributions, and these
//! are subtracted. The only difference to a kept-only sum is the f32 grouping of the
//! workgroup partials (relative ~1e-7 of the summed magnitude). Per-rollout outcomes
//! (divergence step, Σ pd_share, Σ clipped: a few floats per rollout) are read back; full
//! trajectories only for rollouts `< req.record_below`.
//!
//! Rollouts are split into groups that fit the adapter's limits (checked up front; a run that
//! cannot fit gets [`EngineError::TooLarge`], never a validation panic).

pub mod buffers;
pub mod device;
mod error;
pub mod kernels;
pub mod layout;
pub mod pipelines;

use super::cpu::prediction_errors;
use super::{BatchOutput, BatchRequest, Engine, EngineError, RolloutOutcome, RolloutSetup, Trajectory};
use crate::config::LawKind;
use crate::control::{TimeTerms, law};
use crate::metrics::{ChunkAccum, Moments, StatSums};
use crate::model::{AnalyticModel, DynamicsModel, LocalModel, Model, Sample};
use crate::system::MAX_STATE;
use buffers::{ALIVE, STEPS_PER_DISPATCH, WG};
use device::GpuContext;
use layout::{Params, Setup, SetupInput};
use pipelines::{SystemCode, Variant};
use rayon::prelude::*;
use std::sync::Arc;

pub use device::context;

/// Largest number of rollout slots of one dispatch group (bounds host staging memory).
const MAX_GROUP: usize = 1 << 18;

/// Batched rollouts on a GPU adapter in f32.
pub struct GpuEngine {
    ctx: Arc<GpuContext>,
    terms: TimeTerms<f32>,
    done: usize,
    run: Option<RunState>,
    force_host_model: bool,
    max_group: usize,
    /// Host time in uploads and in copies out of mapped staging buffers, ns (device-side
    /// copies run inside the submissions and are not separated).
    transfer_ns: std::sync::atomic::AtomicU64,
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
            run: None,
            force_host_model: false,
            max_group: MAX_GROUP,
            transfer_ns: std::sync::atomic::AtomicU64::new(0),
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
}

/// The dimensions a run's buffers were made for.
#[derive(Clone, Copy, PartialEq, Eq)]
struct Shape {
    cap: usize,
    rec_cap: usize,
    host_model: bool,
}

/// Buffers, pipelines and bind group of one run.
struct RunState {
    shape: Shape,
    init: Arc<wgpu::ComputePipeline>,
    steps: Arc<wgpu::ComputePipeline>,
    reduce: Arc<wgpu::ComputePipeline>,
    bind: wgpu::BindGroup,
    params: wgpu::Buffer,
    params_stride: u64,
    ids: wgpu::Buffer,
    roll: wgpu::Buffer,
    status: wgpu::Buffer,
    partials: wgpu::Buffer,
    model: wgpu::Buffer,
    traj: wgpu::Buffer,
    st_roll: wgpu::Buffer,
    st_status: wgpu::Buffer,
    st_partials: wgpu::Buffer,
    st_traj: wgpu::Buffer,
}

/// What one group of slots produced.
struct GroupOut {
    status: Vec<u32>,
    roll: Vec<f32>,
    /// Per step: Σ (q − μ) (D), then Σ (q − μ)² (D), f64 over workgroups in order.
    sums: Vec<f64>,
    traj: Vec<f32>,
    samples: Vec<Vec<Sample>>,
    pred: Vec<StatSums>,
}

/// Per-slot floats of the scratch (`model`) buffer: the uploaded local model (host path),
/// then the deviations of one dispatch's steps.
fn scratch_stride(n: usize, d: usize, host_model: bool) -> usize {
    if host_model { buffers::model_stride(n, d) + d } else { STEPS_PER_DISPATCH * d }
}

/// Every slot must have processed `steps` steps (guards against a dispatch the driver cut
/// short, which would otherwise go unnoticed).
fn check_complete(status: &[u32], steps: usize) -> Result<(), EngineError> {
    match status.chunks_exact(2).position(|s| s[1] as usize != steps) {
        Some(slot) => {
            Err(EngineError::Gpu { reason: format!("slot {slot} processed {} of {steps} steps", status[2 * slot + 1]) })
        }
        None => Ok(()),
    }
}

impl GpuEngine {
    /// Group capacity and trajectory capacity from the adapter's limits.
    fn plan(&self, host_model: bool, want_rec: usize) -> Result<(usize, usize), EngineError> {
        let lim = &self.ctx.limits;
        let t = &self.terms;
        let (n, d, steps) = (t.n, t.n / 2, t.steps);
        let too = |reason: String| EngineError::TooLarge { reason };
        if lim.max_storage_buffers_per_shader_stage < pipelines::BINDINGS - 1 {
            return Err(too(format!(
                "the adapter allows {} storage buffers per stage, the engine needs {}",
                lim.max_storage_buffers_per_shader_stage,
                pipelines::BINDINGS - 1
            )));
        }
        if lim.max_compute_invocations_per_workgroup < WG as u32 || lim.max_compute_workgroup_storage_size < 4096 {
            return Err(too("the adapter's workgroups are smaller than 64 invocations / 4 KiB".into()));
        }
        let bind = lim.max_storage_buffer_binding_size.min(lim.max_buffer_size);
        let terms_bytes = 4 * (t.mu.len() + t.mu_dot.len() + 3 * t.gain.len() + t.init_chol.len()) as u64;
        let per_wg = 4 * (steps * 2 * d) as u64;
        if terms_bytes > bind || per_wg > bind {
            return Err(too(format!(
                "{steps} steps of dimension {n} need {} bytes per binding, the adapter allows {bind}",
                terms_bytes.max(per_wg)
            )));
        }
        let mut cap = (bind / (4 * buffers::roll_stride(n, d) as u64)) as usize;
        cap = cap.min((bind / (4 * scratch_stride(n, d, host_model) as u64)) as usize);
        cap = cap.min((bind / per_wg) as usize * WG);
        cap = cap.min(lim.max_compute_workgroups_per_dimension as usize * WG).min(self.max_group);
        cap -= cap % WG;
        if cap == 0 {
            return Err(too(format!("not even {WG} rollouts fit the adapter's {bind}-byte bindings")));
        }
        let traj_bytes = 4 * buffers::traj_stride(steps, n, d) as u64;
        let rec_cap = (bind / traj_bytes) as usize;
        if want_rec > 0 && rec_cap == 0 {
            return Err(too(format!("one recorded trajectory needs {traj_bytes} bytes, the adapter allows {bind}")));
        }
        Ok((cap, rec_cap.min(want_rec)))
    }

    fn make_run(&self, setup: &RolloutSetup, shape: Shape) -> Result<RunState, EngineError> {
        let ctx = &*self.ctx;
        let t = &self.terms;
        let (n, d, steps) = (t.n, t.n / 2, t.steps);
        let variant = |entry| Variant {
            entry,
            dof: d as u32,
            system: SystemCode::of(setup.system),
            model_source: shape.host_model as u32,
        };
        let init = ctx.pipeline(variant("init"))?;
        let steps_pipe = ctx.pipeline(variant("steps"))?;
        let reduce = ctx.pipeline(variant("reduce"))?;
        let layout = ctx.layout()?;

        let analytic = AnalyticModel::new(setup.system.clone());
        let (terms_f, offsets) = buffers::pack_terms(t);
        let constants = Setup::new(
            &SetupInput {
                system: setup.system,
                bu_inv: analytic.bu_inverse(),
                terms: t,
                control: setup.control,
                key: setup.rng.key(),
                substeps: setup.substeps,
                bounds: setup.bounds,
            },
            offsets,
        );
        let none = wgpu::BufferUsages::empty();
        let cap = shape.cap as u64;
        let setup_buf = buffers::storage(ctx, "setup", size_of::<Setup>() as u64, none);
        ctx.queue.write_buffer(&setup_buf, 0, bytemuck::bytes_of(&constants));
        let terms_buf = buffers::storage(ctx, "terms", 4 * terms_f.len() as u64, none);
        ctx.queue.write_buffer(&terms_buf, 0, bytemuck::cast_slice(&terms_f));
        let params_stride = (ctx.limits.min_uniform_buffer_offset_alignment as u64).max(buffers::PARAMS_BYTES);
        let params = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("params"),
            size: params_stride * (steps as u64 + 1),
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let roll_bytes = 4 * cap * buffers::roll_stride(n, d) as u64;
        let part_bytes = 4 * (cap / WG as u64) * (steps * 2 * d) as u64;
        let model_bytes = 4 * cap * scratch_stride(n, d, shape.host_model) as u64;
        let traj_bytes = 4 * shape.rec_cap as u64 * buffers::traj_stride(steps, n, d) as u64;
        let ids = buffers::storage(ctx, "ids", 4 * cap, none);
        let roll = buffers::storage(ctx, "roll", roll_bytes, none);
        let status = buffers::storage(ctx, "status", 8 * cap, none);
        let partials = buffers::storage(ctx, "partials", part_bytes, none);
        let model = buffers::storage(ctx, "model", model_bytes, none);
        let traj = buffers::storage(ctx, "traj", traj_bytes, none);
        let bind = buffers::bind_group(
            ctx,
            &layout.0,
            Some("rollout"),
            &params,
            &[&setup_buf, &terms_buf, &ids, &roll, &status, &partials, &model, &traj],
        );
        let run = RunState {
            shape,
            init,
            steps: steps_pipe,
            reduce,
            bind,
            params,
            params_stride,
            st_roll: buffers::staging(ctx, "st_roll", roll_bytes),
            st_status: buffers::staging(ctx, "st_status", 8 * cap),
            st_partials: buffers::staging(ctx, "st_partials", part_bytes),
            st_traj: buffers::staging(ctx, "st_traj", traj_bytes),
            ids,
            roll,
            status,
            partials,
            model,
            traj,
        };
        ctx.take_error()?;
        Ok(run)
    }

    /// Runs the rollouts `ids` (one slot each), recording trajectories of the first `nrec`.
    /// `host` carries the CPU model for the per-step path and whether to collect samples and
    /// prediction errors.
    fn run_group(
        &self,
        run: &RunState,
        setup: &RolloutSetup,
        model: &Model,
        ids: &[u32],
        nrec: usize,
        collect: bool,
    ) -> Result<GroupOut, EngineError> {
        let ctx = &*self.ctx;
        let t = &self.terms;
        let (n, d, steps) = (t.n, t.n / 2, t.steps);
        let count = ids.len();
        let wgs = count.div_ceil(WG) as u32;
        let rs = buffers::roll_stride(n, d);
        ctx.queue.write_buffer(&run.ids, 0, bytemuck::cast_slice(ids));
        // Params: entry 0 for init, then one per dispatch.
        let host = run.shape.host_model;
        let ranges: Vec<(usize, usize)> = if host {
            (0..steps).map(|k| (k, k + 1)).collect()
        } else {
            (0..steps).step_by(STEPS_PER_DISPATCH).map(|k| (k, (k + STEPS_PER_DISPATCH).min(steps))).collect()
        };
        let cap = run.shape.cap;
        let dev_off = if host { cap * buffers::model_stride(n, d) } else { 0 };
        let mut pbytes = vec![0u8; run.params_stride as usize * (ranges.len() + 1)];
        for (e, &(k0, k1)) in std::iter::once(&(0, 0)).chain(&ranges).enumerate() {
            let p = Params {
                k0: k0 as u32,
                k1: k1 as u32,
                count: count as u32,
                nrec: nrec as u32,
                dev_off: dev_off as u32,
                cap: cap as u32,
                pad0: 0,
                pad1: 0,
            };
            let o = e * run.params_stride as usize;
            pbytes[o..o + size_of::<Params>()].copy_from_slice(bytemuck::bytes_of(&p));
        }
        ctx.queue.write_buffer(&run.params, 0, &pbytes);
        let roll_bytes = (4 * count * rs) as u64;
        let status_bytes = 8 * count as u64;
        let part_bytes = 4 * wgs as u64 * (steps * 2 * d) as u64;
        let traj_bytes = 4 * (nrec * buffers::traj_stride(steps, n, d)) as u64;

        let dispatch = |enc: &mut wgpu::CommandEncoder, entries: &[usize]| {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: None, timestamp_writes: None });
            for &e in entries {
                pass.set_bind_group(0, &run.bind, &[(e as u64 * run.params_stride) as u32]);
                if e == 0 {
                    pass.set_pipeline(&run.init);
                    pass.dispatch_workgroups(wgs, 1, 1);
                } else {
                    let (k0, k1) = ranges[e - 1];
                    pass.set_pipeline(&run.steps);
                    pass.dispatch_workgroups(wgs, 1, 1);
                    pass.set_pipeline(&run.reduce);
                    pass.dispatch_workgroups((wgs as usize * (k1 - k0) * 2 * d).div_ceil(WG) as u32, 1, 1);
                }
            }
        };
        // Dispatches `entries`, copies the rollout state and status to staging and reads them back.
        let run_and_read = |entries: &[usize]| -> Result<(Vec<f32>, Vec<u32>), EngineError> {
            let mut enc = ctx.device.create_command_encoder(&Default::default());
            dispatch(&mut enc, entries);
            enc.copy_buffer_to_buffer(&run.roll, 0, &run.st_roll, 0, roll_bytes);
            enc.copy_buffer_to_buffer(&run.status, 0, &run.st_status, 0, status_bytes);
            ctx.queue.submit([enc.finish()]);
            let got = buffers::read_staged_timed(
                ctx,
                &[(&run.st_roll, roll_bytes), (&run.st_status, status_bytes)],
                &self.transfer_ns,
            )?;
            Ok((buffers::as_f32(&got[0]), buffers::as_u32(&got[1])))
        };
        let mut samples = vec![Vec::new(); if collect { count } else { 0 }];
        let mut pred = vec![StatSums::default(); count];
        let (roll, status);
        if !host {
            let entries: Vec<usize> = (0..=ranges.len()).collect();
            (roll, status) = run_and_read(&entries)?;
            check_complete(&status, steps)?;
        } else {
            let (mut cur_roll, mut cur_status) = run_and_read(&[0])?;
            let ms = buffers::model_stride(n, d);
            let mut upload = vec![0f32; count * ms];
            let mut locals: Vec<(LocalModel<f32>, [f32; MAX_STATE])> =
                vec![(LocalModel::new(d), [0.0; MAX_STATE]); count];
            for k in 0..steps {
                let controlled = k + 1 < steps;
                if controlled {
                    let step = t.step(k);
                    upload.par_chunks_mut(ms).zip(locals.par_iter_mut()).enumerate().for_each(|(s, (up, lq))| {
                        let y = &cur_roll[s * rs..s * rs + n];
                        if cur_status[2 * s] != ALIVE || !y.iter().all(|v| v.is_finite()) {
                            up.fill(0.0);
                            return;
                        }
                        let (local, query) = lq;
                        match setup.control.law {
                            LawKind::Continuous => query[..n].copy_from_slice(y),
                            LawKind::Discrete => {
                                let mut target = [0f32; MAX_STATE];
                                law::discrete_target(&step, y, &mut target[..n], &mut query[..n]);
                            }
                        }
                        DynamicsModel::<f32>::local_model(model, &query[..n], local);
                        up[..n * d].copy_from_slice(&local.b_pinv[..n * d]);
                        up[n * d..].copy_from_slice(&local.h[..n]);
                    });
                    let t0 = std::time::Instant::now();
                    ctx.queue.write_buffer(&run.model, 0, bytemuck::cast_slice(&upload));
                    self.transfer_ns.fetch_add(t0.elapsed().as_nanos() as u64, std::sync::atomic::Ordering::Relaxed);
                }
                let (next_roll, next_status) = run_and_read(&[k + 1])?;
                check_complete(&next_status, k + 1)?;
                if controlled && (collect || setup.measure_prediction) {
                    let dt = t.dt;
                    let work: Vec<(usize, Option<Sample>, StatSums)> =
                        (0..count)
                            .into_par_iter()
                            .filter(|&s| cur_status[2 * s] == ALIVE && next_status[2 * s] > k as u32)
                            .map(|s| {
                                let yp: Vec<f64> = cur_roll[s * rs..s * rs + n].iter().map(|&v| v as f64).collect();
                                let yn = &next_roll[s * rs..s * rs + n];
                                let uf: Vec<f64> = next_roll[s * rs + 2 * n + d..s * rs + 2 * n + 2 * d]
                                    .iter()
                                    .map(|&v| v as f64)
                                    .collect();
                                let ydot: Vec<f64> = (0..n).map(|i| (yn[i] as f64 - yp[i]) / dt).collect();
                                let mut st = StatSums::default();
                                if setup.measure_prediction {
                                    let yq: Vec<f64> = locals[s].1[..n].iter().map(|&v| v as f64).collect();
                                    prediction_errors(setup, &locals[s].0, &yq, &uf, &ydot, &mut st);
                                }
                                let sample = (collect && ydot.iter().chain(&uf).all(|v| v.is_finite()))
                                    .then(|| Sample { y: yp, u: uf, ydot });
                                (s, sample, st)
                            })
                            .collect();
                    for (s, sample, st) in work {
                        pred[s].add(&st);
                        if let Some(x) = sample {
                            samples[s].push(x);
                        }
                    }
                }
                cur_roll = next_roll;
                cur_status = next_status;
            }
            roll = cur_roll;
            status = cur_status;
        }
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(&run.partials, 0, &run.st_partials, 0, part_bytes);
        if traj_bytes > 0 {
            enc.copy_buffer_to_buffer(&run.traj, 0, &run.st_traj, 0, traj_bytes);
        }
        ctx.queue.submit([enc.finish()]);
        let mut want = vec![(&run.st_partials, part_bytes)];
        if traj_bytes > 0 {
            want.push((&run.st_traj, traj_bytes));
        }
        let got = buffers::read_staged_timed(ctx, &want, &self.transfer_ns)?;
        let parts = buffers::as_f32(&got[0]);
        let traj = got.get(1).map(|b| buffers::as_f32(b)).unwrap_or_default();
        let w = steps * 2 * d;
        let mut sums = vec![0.0f64; w];
        for g in 0..wgs as usize {
            for (acc, &p) in sums.iter_mut().zip(&parts[g * w..(g + 1) * w]) {
                *acc += p as f64;
            }
        }
        Ok(GroupOut { status, roll, sums, traj, samples, pred })
    }
}

impl Engine for GpuEngine {
    fn backend(&self) -> String {
        "gpu-f32".to_string()
    }

    fn transfer_seconds(&self) -> Option<f64> {
        Some(self.transfer_ns.load(std::sync::atomic::Ordering::Relaxed) as f64 * 1e-9)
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
        if u32::try_from(end).is_err() {
            return Err(EngineError::TooLarge { reason: format!("rollout index {end} exceeds u32") });
        }
        let (n, d, steps) = (self.terms.n, self.terms.n / 2, self.terms.steps);
        let host_model = self.force_host_model || model.is_learned() || req.collect_samples || setup.measure_prediction;
        let want_rec = req.record_below.saturating_sub(first).min(req.count);
        let (cap, rec_cap) = self.plan(host_model, want_rec)?;
        let group_cap = cap.min(req.count.next_multiple_of(WG));
        let needs_new = match &self.run {
            Some(r) => r.shape.host_model != host_model || r.shape.cap < group_cap || r.shape.rec_cap < rec_cap,
            None => true,
        };
        if needs_new {
            let prev = self.run.as_ref().map(|r| r.shape);
            let shape = Shape {
                cap: group_cap.max(prev.map_or(0, |p| p.cap)),
                rec_cap: rec_cap.max(prev.map_or(0, |p| p.rec_cap)),
                host_model,
            };
            self.run = Some(self.make_run(setup, shape)?);
        }
        let Some(run) = self.run.as_ref() else {
            return Err(EngineError::Gpu { reason: "no run state".into() });
        };
        let rc = run.shape.rec_cap;

        let mut sums = vec![0.0f64; steps * 2 * d];
        let mut out = BatchOutput::default();
        let mut diverged_ids = Vec::new();
        let mut start = first;
        while start < end {
            let rec_left = req.record_below.saturating_sub(start);
            let size = if rec_left > 0 && rc > 0 { cap.min(rc.max(WG)) } else { cap }.min(end - start);
            let ids: Vec<u32> = (start as u32..(start + size) as u32).collect();
            let nrec = rec_left.min(size).min(rc);
            let g = self.run_group(run, setup, model, &ids, nrec, req.collect_samples)?;
            for (a, b) in sums.iter_mut().zip(&g.sums) {
                *a += b;
            }
            let rs = buffers::roll_stride(n, d);
            for s in 0..size {
                let div = g.status[2 * s];
                let diverged = div != ALIVE;
                if diverged && div > 0 {
                    diverged_ids.push(ids[s]);
                }
                let mut stats = g.pred[s];
                stats.pd_share = g.roll[s * rs + 2 * n + 2 * d] as f64;
                stats.clipped = g.roll[s * rs + 2 * n + 2 * d + 1] as f64;
                stats.control_steps = if diverged { div as u64 } else { (steps - 1) as u64 };
                out.outcomes.push(RolloutOutcome { diverged, stats });
                if s < nrec {
                    let ts = buffers::traj_stride(steps, n, d);
                    let tr = &g.traj[s * ts..(s + 1) * ts];
                    out.trajectories.push(Trajectory {
                        rollout: ids[s] as usize,
                        states: tr[..steps * n].iter().map(|&v| v as f64).collect(),
                        controls: tr[steps * n..].iter().map(|&v| v as f64).collect(),
                        diverged,
                    });
                }
            }
            for s in g.samples {
                out.samples.extend(s);
            }
            progress(size as u64);
            start += size;
        }
        // Remove the pre-divergence contributions of diverged rollouts (see the module docs).
        for chunk in diverged_ids.chunks(cap) {
            let g = self.run_group(run, setup, model, chunk, 0, false)?;
            for (a, b) in sums.iter_mut().zip(&g.sums) {
                *a -= b;
            }
        }
        let mut acc = ChunkAccum::new(steps, d);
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
