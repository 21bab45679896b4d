//! Device buffers of one run and their host-side packing.
//!
//! Created once per run (grown only if a later batch needs more slots) and reused by every
//! group, step and batch. Layouts are those of `shaders/step.wgsl`.

use super::super::EngineError;
use super::device::GpuContext;
use super::layout::{Params, TermOffsets};
use crate::control::TimeTerms;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;

/// Rollout slots per workgroup (`WG` in step.wgsl).
pub const WG: usize = 64;
/// Steps per dispatch of the analytic path; all dispatches of a group go in one submission.
///
/// One step: on lavapipe (Mesa 22.3) a dispatch whose invocations loop over more than about
/// 200 RK4 substeps of the chain silently stops doing work (the per-iteration private arrays
/// apparently grow llvmpipe's stack), and longer dispatches are also slower there. The
/// completion counter per slot (`check_complete`) and the trajectory tests guard this.
pub const STEPS_PER_DISPATCH: usize = 1;
/// `status` of a slot that has not diverged.
pub const ALIVE: u32 = u32::MAX;

/// Per-slot floats of `roll`: y, μᶜ, uᶜ_{k−1}, u_k, Σ pd_share, Σ clipped, shadow r, then
/// the plan of the plan law's `rank` weight directions: z (rank), p_k (n), p_{k+1} (n), then
/// the position deviations at the `corr_error` grid's steps (d each, [`CORR_SLOTS`]).
pub fn roll_stride(n: usize, d: usize, rank: usize) -> usize {
    corr_offset(n, d, rank) + CORR_SLOTS * d
}

/// Grid steps a slot keeps deviations for (`CORR_SLOTS` in step.wgsl).
pub const CORR_SLOTS: usize = crate::metrics::corr::GRID_FRACTIONS.len();

/// Offset of the `corr_error` grid's deviations in a slot's `roll`.
fn corr_offset(n: usize, d: usize, rank: usize) -> usize {
    3 * n + 2 * d + 2 + rank + 2 * n
}

/// Per-slot floats of `traj`: states T × n, controls (T − 1) × d.
pub fn traj_stride(steps: usize, n: usize, d: usize) -> usize {
    steps * n + (steps - 1) * d
}

/// Bytes of one entry of the per-dispatch [`Params`] uniform.
pub const PARAMS_BYTES: u64 = std::mem::size_of::<Params>() as u64;

/// Per-slot floats of the uploaded local models: B⁺ (d × n) and h (n) at y; with the
/// `shadow` PD reference also B⁺ (d × n), h (n) and B (n × d) at the shadow state.
pub fn model_stride(n: usize, d: usize, shadow: bool) -> usize {
    if shadow { 3 * n * d + 2 * n } else { n * d + n }
}

/// Per-slot floats of the scratch (`model`) buffer: the uploaded local models or signals
/// (`host`: a per-step host path, [`ModelPath::is_host`](super::path::ModelPath::is_host)),
/// then the deviations of one dispatch's steps.
pub fn scratch_stride(n: usize, d: usize, host: bool, shadow: bool) -> usize {
    if host { model_stride(n, d, shadow) + d } else { STEPS_PER_DISPATCH * d }
}

/// Packs the per-time terms into one buffer: μ, μ̇, gains, conditionals, noise, initial
/// Cholesky factor, the plan's `A_k`, `K₀`, `L₀`, with the offsets (in floats) of all but μ.
pub fn pack_terms(t: &TimeTerms<f32>) -> (Vec<f32>, TermOffsets) {
    let mut v = Vec::with_capacity(terms_len(t));
    v.extend_from_slice(&t.mu);
    let mu_dot = v.len() as u32;
    v.extend_from_slice(&t.mu_dot);
    let gain = v.len() as u32;
    v.extend_from_slice(&t.gain);
    let cond = v.len() as u32;
    v.extend_from_slice(&t.cond);
    let noise = v.len() as u32;
    v.extend_from_slice(&t.noise);
    let init = v.len() as u32;
    v.extend_from_slice(&t.init_chol);
    let plan_a = v.len() as u32;
    v.extend_from_slice(&t.plan.a);
    let plan_gain = v.len() as u32;
    v.extend_from_slice(&t.plan.gain);
    let plan_factor = v.len() as u32;
    v.extend_from_slice(&t.plan.factor);
    (v, TermOffsets { mu_dot, gain, cond, noise, init, plan_a, plan_gain, plan_factor })
}

/// Floats of [`pack_terms`]' buffer.
pub fn terms_len(t: &TimeTerms<f32>) -> usize {
    t.mu.len()
        + t.mu_dot.len()
        + 3 * t.gain.len()
        + t.init_chol.len()
        + t.plan.a.len()
        + t.plan.gain.len()
        + t.plan.factor.len()
}

/// The rollout bind group: binding 0 the per-dispatch params (dynamic offset), then the
/// storage buffers in the order of `shaders/step.wgsl` (setup, terms, ids, roll, status,
/// partials, model, traj). Shared by the engine and the kernel tests.
pub fn bind_group(
    ctx: &GpuContext,
    layout: &wgpu::BindGroupLayout,
    label: Option<&str>,
    params: &wgpu::Buffer,
    bufs: &[&wgpu::Buffer; 8],
) -> wgpu::BindGroup {
    let mut entries = vec![wgpu::BindGroupEntry {
        binding: 0,
        resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
            buffer: params,
            offset: 0,
            size: wgpu::BufferSize::new(PARAMS_BYTES),
        }),
    }];
    for (i, b) in bufs.iter().enumerate() {
        entries.push(wgpu::BindGroupEntry { binding: i as u32 + 1, resource: b.as_entire_binding() });
    }
    ctx.device.create_bind_group(&wgpu::BindGroupDescriptor { label, layout, entries: &entries })
}

/// A storage buffer of at least 4 bytes (zero-sized bindings are invalid).
pub fn storage(ctx: &GpuContext, label: &str, bytes: u64, extra: wgpu::BufferUsages) -> wgpu::Buffer {
    ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16).next_multiple_of(4),
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC | extra,
        mapped_at_creation: false,
    })
}

/// A host-readable staging buffer.
pub fn staging(ctx: &GpuContext, label: &str, bytes: u64) -> wgpu::Buffer {
    ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16).next_multiple_of(4),
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

/// Maps the first `bytes` of each staging buffer (after the submission that filled them),
/// copies them out and unmaps.
#[cfg(test)]
pub fn read_staged(ctx: &GpuContext, bufs: &[(&wgpu::Buffer, u64)]) -> Result<Vec<Vec<u8>>, EngineError> {
    read_staged_timed(ctx, bufs, None, &AtomicU64::new(0))
}

/// [`read_staged`] once the submission `index` that filled the buffers completed (all work
/// when `None`), adding the host time spent copying out of the mapped buffers (after the
/// GPU finished) to `copy_ns`.
pub fn read_staged_timed(
    ctx: &GpuContext,
    bufs: &[(&wgpu::Buffer, u64)],
    index: Option<wgpu::SubmissionIndex>,
    copy_ns: &AtomicU64,
) -> Result<Vec<Vec<u8>>, EngineError> {
    let (tx, rx) = mpsc::channel();
    for (i, (b, bytes)) in bufs.iter().enumerate() {
        let tx = tx.clone();
        b.map_async(wgpu::MapMode::Read, 0..(*bytes).max(4), move |r| {
            let _ = tx.send((i, r));
        });
    }
    drop(tx);
    ctx.wait(index)?;
    for (_, r) in rx.iter() {
        r.map_err(|e| EngineError::Gpu { reason: format!("map: {e}") })?;
    }
    let started = std::time::Instant::now();
    let mut out = Vec::with_capacity(bufs.len());
    for (b, bytes) in bufs {
        let view = b.get_mapped_range(0..(*bytes).max(4)).map_err(|e| EngineError::Gpu { reason: format!("{e}") })?;
        out.push(view[..*bytes as usize].to_vec());
        drop(view);
        b.unmap();
    }
    copy_ns.fetch_add(started.elapsed().as_nanos() as u64, Ordering::Relaxed);
    Ok(out)
}

/// Reinterprets little-endian bytes as f32 / u32.
pub fn as_f32(bytes: &[u8]) -> Vec<f32> {
    bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
}

pub fn as_u32(bytes: &[u8]) -> Vec<u32> {
    bytes.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
}

/// The `roll` and `status` buffers of a group's slots, read back.
pub struct SlotState {
    pub roll: Vec<f32>,
    pub status: Vec<u32>,
    n: usize,
    d: usize,
    rank: usize,
}

impl SlotState {
    /// `roll` and `status` of slots with state dimension `n` (`d` joints) and plans of `rank`
    /// directions.
    pub fn new(roll: Vec<f32>, status: Vec<u32>, n: usize, d: usize, rank: usize) -> Self {
        Self { roll, status, n, d, rank }
    }

    fn base(&self, slot: usize) -> usize {
        slot * roll_stride(self.n, self.d, self.rank)
    }

    /// The position deviations `q − μ` of `slot` at the `corr_error` grid's steps (grid
    /// step-major, d each; meaningful for a slot that never diverged).
    pub fn grid_deviations(&self, slot: usize) -> &[f32] {
        let b = self.base(slot) + corr_offset(self.n, self.d, self.rank);
        &self.roll[b..b + CORR_SLOTS * self.d]
    }

    /// The state y of `slot`.
    pub fn y(&self, slot: usize) -> &[f32] {
        let b = self.base(slot);
        &self.roll[b..b + self.n]
    }

    /// The shadow state r of `slot` (the shadow PD reference).
    pub fn shadow(&self, slot: usize) -> &[f32] {
        let b = self.base(slot) + 2 * self.n + 2 * self.d + 2;
        &self.roll[b..b + self.n]
    }

    /// The torque u_k the slot applied in its last step.
    pub fn u(&self, slot: usize) -> &[f32] {
        let b = self.base(slot) + 2 * self.n + self.d;
        &self.roll[b..b + self.d]
    }

    /// Σ pd_share and Σ clipped of `slot`.
    pub fn shares(&self, slot: usize) -> (f32, f32) {
        let b = self.base(slot) + 2 * self.n + 2 * self.d;
        (self.roll[b], self.roll[b + 1])
    }

    /// The step at which `slot` diverged, [`ALIVE`] if it has not.
    pub fn divergence(&self, slot: usize) -> u32 {
        self.status[2 * slot]
    }

    pub fn alive(&self, slot: usize) -> bool {
        self.divergence(slot) == ALIVE
    }

    /// Steps `slot` has processed (the completion counter).
    pub fn processed(&self, slot: usize) -> u32 {
        self.status[2 * slot + 1]
    }

    /// Slots read back.
    #[allow(clippy::len_without_is_empty)] // a group always has slots
    pub fn len(&self) -> usize {
        self.status.len() / 2
    }
}
