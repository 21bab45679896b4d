//! One group of rollout slots through all steps: the per-dispatch params, the command
//! encoding, the read-back of states/status, partial sums and trajectories, and on the host
//! path the per-step loop around [`HostModel`].

use super::super::EngineError;
use super::buffers::{self, STEPS_PER_DISPATCH, SlotState, WG};
use super::device::GpuContext;
use super::host::{HostInputs, HostModel};
use super::layout::Params;
use super::run::RunState;
use crate::control::TimeTerms;
use crate::metrics::StatSums;
use crate::model::Samples;
use std::sync::atomic::{AtomicU64, Ordering};

/// One group's work: the run it uses, its slots and what they record.
pub(super) struct GroupJob<'a> {
    pub ctx: &'a GpuContext,
    pub run: &'a RunState,
    pub terms: &'a TimeTerms<f32>,
    /// Host time in uploads and staging copies, ns (the engine's counter).
    pub transfer_ns: &'a AtomicU64,
    /// The rollout of each slot.
    pub ids: &'a [u32],
    /// Slots `0..nrec` record their trajectories.
    pub nrec: usize,
    /// What the host-model path reads (used when the run was made for that path).
    pub host: HostInputs<'a>,
}

/// What one group of slots produced.
pub(super) struct GroupOut {
    pub slots: SlotState,
    /// Per workgroup of 64 slots, in order, and per step: Σ (q − μ) (D), then Σ (q − μ)²
    /// (D), f32 (`steps · 2D` floats per workgroup). Summed by the engine in f64 in slot
    /// order over all groups, so the moments do not depend on how slots are grouped.
    pub partials: Vec<f32>,
    /// Trajectories of slots `0..nrec` (`buffers::traj_stride` floats each).
    pub traj: Vec<f32>,
    /// Learning samples per slot (host path, when collecting).
    pub samples: Vec<Samples>,
    /// Prediction errors per slot (zero unless measured).
    pub pred: Vec<StatSums>,
}

/// Runs the slots of `job` through all steps.
pub(super) fn run_group(job: &GroupJob) -> Result<GroupOut, EngineError> {
    let g = Dispatcher::new(job);
    job.ctx.queue.write_buffer(&job.run.ids, 0, bytemuck::cast_slice(job.ids));
    job.ctx.queue.write_buffer(&job.run.params, 0, &pack_params(&g.params(), job.run.params_stride as usize));
    let Stepped { slots, samples, pred } = if job.run.shape.path.is_host() {
        host_steps(&g)?
    } else {
        let entries: Vec<usize> = (0..=g.ranges.len()).collect();
        let slots = g.dispatch_and_read(&entries)?;
        check_complete(&slots, job.terms.steps)?;
        Stepped { slots, samples: Vec::new(), pred: vec![StatSums::default(); g.count] }
    };
    let (partials, traj) = g.read_results()?;
    Ok(GroupOut { slots, partials, traj, samples, pred })
}

/// The slots after their last step, and what the host booked on the way (see [`GroupOut`]).
struct Stepped {
    slots: SlotState,
    samples: Vec<Samples>,
    pred: Vec<StatSums>,
}

/// The host path: one dispatch per step, the CPU model queried before each controlled step
/// and its transitions booked after it.
fn host_steps(g: &Dispatcher) -> Result<Stepped, EngineError> {
    let steps = g.job.terms.steps;
    let mut host = HostModel::new(g.job.host, g.job.ids);
    let mut cur = g.dispatch_and_read(&[0])?;
    for k in 0..steps {
        let controlled = k + 1 < steps;
        if controlled {
            g.upload_models(host.query(k, &cur));
        }
        let next = g.dispatch_and_read(&[k + 1])?;
        check_complete(&next, k + 1)?;
        if controlled {
            host.record(k, &cur, &next);
        }
        cur = next;
    }
    Ok(Stepped { slots: cur, samples: host.samples, pred: host.pred })
}

/// Every slot must have processed `steps` steps (guards against a dispatch the driver cut
/// short, which would otherwise go unnoticed).
fn check_complete(slots: &SlotState, steps: usize) -> Result<(), EngineError> {
    match (0..slots.len()).find(|&s| slots.processed(s) as usize != steps) {
        Some(slot) => Err(EngineError::Gpu {
            reason: format!("slot {slot} processed {} of {steps} steps", slots.processed(slot)),
        }),
        None => Ok(()),
    }
}

/// The params entries, each at a multiple of `stride` bytes.
fn pack_params(entries: &[Params], stride: usize) -> Vec<u8> {
    let mut bytes = vec![0u8; stride * entries.len()];
    for (chunk, p) in bytes.chunks_exact_mut(stride).zip(entries) {
        chunk[..size_of::<Params>()].copy_from_slice(bytemuck::bytes_of(p));
    }
    bytes
}

/// The dispatches of one group: entry 0 initialises the slots, entry `e ≥ 1` runs the steps
/// `ranges[e − 1]` (and their reduction).
struct Dispatcher<'a> {
    job: &'a GroupJob<'a>,
    count: usize,
    /// Workgroups of one per-slot dispatch.
    wgs: u32,
    ranges: Vec<(usize, usize)>,
}

impl<'a> Dispatcher<'a> {
    fn new(job: &'a GroupJob<'a>) -> Self {
        let steps = job.terms.steps;
        let count = job.ids.len();
        let ranges = if job.run.shape.path.is_host() {
            (0..steps).map(|k| (k, k + 1)).collect()
        } else {
            (0..steps).step_by(STEPS_PER_DISPATCH).map(|k| (k, (k + STEPS_PER_DISPATCH).min(steps))).collect()
        };
        Self { job, count, wgs: count.div_ceil(WG) as u32, ranges }
    }

    fn dims(&self) -> (usize, usize, usize) {
        let t = self.job.terms;
        (t.n, t.n / 2, t.steps)
    }

    /// The params of every entry.
    fn params(&self) -> Vec<Params> {
        let (n, d, _) = self.dims();
        let cap = self.job.run.shape.cap;
        let shape = &self.job.run.shape;
        let dev_off =
            if shape.path.is_host() { cap * buffers::model_stride(n, d, shape.shadow) } else { shape.global_block };
        std::iter::once(&(0, 0))
            .chain(&self.ranges)
            .map(|&(k0, k1)| Params {
                k0: k0 as u32,
                k1: k1 as u32,
                count: self.count as u32,
                nrec: self.job.nrec as u32,
                dev_off: dev_off as u32,
                cap: cap as u32,
                pad0: 0,
                pad1: 0,
            })
            .collect()
    }

    /// Encodes the dispatches of `entries` in one compute pass.
    fn encode(&self, enc: &mut wgpu::CommandEncoder, entries: &[usize]) {
        let run = self.job.run;
        let (_, d, _) = self.dims();
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: None, timestamp_writes: None });
        for &e in entries {
            pass.set_bind_group(0, &run.bind, &[(e as u64 * run.params_stride) as u32]);
            if e == 0 {
                pass.set_pipeline(&run.init);
                pass.dispatch_workgroups(self.wgs, 1, 1);
            } else {
                let (k0, k1) = self.ranges[e - 1];
                pass.set_pipeline(&run.steps);
                pass.dispatch_workgroups(self.wgs, 1, 1);
                pass.set_pipeline(&run.reduce);
                pass.dispatch_workgroups((self.wgs as usize * (k1 - k0) * 2 * d).div_ceil(WG) as u32, 1, 1);
            }
        }
    }

    /// Dispatches `entries` and reads the slots' states and status back.
    fn dispatch_and_read(&self, entries: &[usize]) -> Result<SlotState, EngineError> {
        let (ctx, run) = (self.job.ctx, self.job.run);
        let (n, d, _) = self.dims();
        let rank = self.job.terms.plan.rank;
        let roll_bytes = (4 * self.count * buffers::roll_stride(n, d, rank)) as u64;
        let status_bytes = 8 * self.count as u64;
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        self.encode(&mut enc, entries);
        enc.copy_buffer_to_buffer(&run.roll, 0, &run.st_roll, 0, roll_bytes);
        enc.copy_buffer_to_buffer(&run.status, 0, &run.st_status, 0, status_bytes);
        let index = ctx.queue.submit([enc.finish()]);
        let got = buffers::read_staged_timed(
            ctx,
            &[(&run.st_roll, roll_bytes), (&run.st_status, status_bytes)],
            Some(index),
            self.job.transfer_ns,
        )?;
        Ok(SlotState::new(buffers::as_f32(&got[0]), buffers::as_u32(&got[1]), n, d, rank))
    }

    /// Uploads the host's local models (B⁺ and h per slot) for the next dispatch.
    fn upload_models(&self, models: &[f32]) {
        let t0 = std::time::Instant::now();
        self.job.ctx.queue.write_buffer(&self.job.run.model, 0, bytemuck::cast_slice(models));
        self.job.transfer_ns.fetch_add(t0.elapsed().as_nanos() as u64, Ordering::Relaxed);
    }

    /// Reads the workgroup partial sums and the recorded trajectories back.
    fn read_results(&self) -> Result<(Vec<f32>, Vec<f32>), EngineError> {
        let (ctx, run) = (self.job.ctx, self.job.run);
        let (n, d, steps) = self.dims();
        let part_bytes = 4 * self.wgs as u64 * (steps * 2 * d) as u64;
        let traj_bytes = 4 * (self.job.nrec * buffers::traj_stride(steps, n, d)) as u64;
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(&run.partials, 0, &run.st_partials, 0, part_bytes);
        if traj_bytes > 0 {
            enc.copy_buffer_to_buffer(&run.traj, 0, &run.st_traj, 0, traj_bytes);
        }
        let index = ctx.queue.submit([enc.finish()]);
        let mut want = vec![(&run.st_partials, part_bytes)];
        if traj_bytes > 0 {
            want.push((&run.st_traj, traj_bytes));
        }
        let got = buffers::read_staged_timed(ctx, &want, Some(index), self.job.transfer_ns)?;
        let traj = got.get(1).map(|b| buffers::as_f32(b)).unwrap_or_default();
        Ok((buffers::as_f32(&got[0]), traj))
    }
}
