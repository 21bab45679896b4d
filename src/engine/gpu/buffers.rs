//! Device buffers of one run and their host-side packing.
//!
//! Created once per run (grown only if a later batch needs more slots) and reused by every
//! group, step and batch. Layouts are those of `shaders/step.wgsl`.

use super::super::EngineError;
use super::device::GpuContext;
use crate::control::{ControlSettings, TimeTerms};
use crate::system::{MAX_LINKS, System};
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

/// Per-slot floats of `roll`: y, μᶜ, uᶜ_{k−1}, u_k, Σ pd_share, Σ clipped.
pub fn roll_stride(n: usize, d: usize) -> usize {
    2 * n + 2 * d + 2
}

/// Per-slot floats of `traj`: states T × n, controls (T − 1) × d.
pub fn traj_stride(steps: usize, n: usize, d: usize) -> usize {
    steps * n + (steps - 1) * d
}

/// Bytes of one entry of the per-dispatch `Params` uniform (step.wgsl).
pub const PARAMS_BYTES: u64 = 32;

/// Per-slot floats of an uploaded local model: B⁺ (d × n) and h (n).
pub fn model_stride(n: usize, d: usize) -> usize {
    n * d + n
}

/// The `Setup` struct of step.wgsl as 32-bit words.
pub struct SetupWords {
    pub words: Vec<u32>,
}

/// Offsets (in floats) of the per-time terms in the packed `terms` buffer.
pub fn pack_terms(t: &TimeTerms<f32>) -> (Vec<f32>, [u32; 5]) {
    let mut v = Vec::with_capacity(t.mu.len() + t.mu_dot.len() + 3 * t.gain.len() + t.init_chol.len());
    v.extend_from_slice(&t.mu);
    let off_mu_dot = v.len() as u32;
    v.extend_from_slice(&t.mu_dot);
    let off_gain = v.len() as u32;
    v.extend_from_slice(&t.gain);
    let off_cond = v.len() as u32;
    v.extend_from_slice(&t.cond);
    let off_noise = v.len() as u32;
    v.extend_from_slice(&t.noise);
    let off_init = v.len() as u32;
    v.extend_from_slice(&t.init_chol);
    (v, [off_mu_dot, off_gain, off_cond, off_noise, off_init])
}

/// Everything `Setup` needs besides the terms.
pub struct SetupInput<'a> {
    pub system: &'a System,
    /// `Bu⁻¹` of a linear system (row-major D × D), from the analytic model.
    pub bu_inv: &'a [f64],
    pub terms: &'a TimeTerms<f32>,
    pub control: &'a ControlSettings,
    pub key: [u32; 2],
    pub substeps: usize,
    pub bounds: &'a [f64],
}

impl SetupWords {
    pub fn new(s: &SetupInput, offsets: [u32; 5]) -> Self {
        let t = s.terms;
        let d = t.n / 2;
        // System constants have the system's dimension (equal to the terms' in the engine;
        // the kernel tests pair one set of terms with several systems).
        let ds = s.system.dof();
        let f = |x: f64| (x as f32).to_bits();
        // RK4 constants exactly as src/system/integrate.rs forms them in f32.
        let h = (t.dt / s.substeps as f64) as f32;
        let (half, sixth) = (0.5f32 * h, h / 6.0f32);
        let gravity = match s.system {
            System::Chain(c) => c.gravity(),
            System::Linear(_) => 0.0,
        };
        // Dimensions of the system (equal to the terms' in the engine).
        let mut w = vec![
            2 * s.system.dof() as u32,
            s.system.dof() as u32,
            t.steps as u32,
            s.substeps as u32,
            f(t.dt),
            h.to_bits(),
            half.to_bits(),
            sixth.to_bits(),
            match s.control.law {
                crate::control::LawKind::Continuous => 0,
                crate::control::LawKind::Discrete => 1,
            },
            s.control.pd.is_some() as u32,
            s.control.clip.is_some() as u32,
            s.key[0],
            s.key[1],
            0,
            0,
            f(gravity),
        ];
        w.extend_from_slice(&offsets);
        w.extend_from_slice(&[0, 0, 0]);
        let vec_n = |len: usize, vals: &dyn Fn(usize) -> f64| -> Vec<u32> {
            (0..MAX_LINKS).map(|i| if i < len { f(vals(i)) } else { 0 }).collect()
        };
        let vec8 = |vals: &dyn Fn(usize) -> f64| vec_n(ds, vals);
        let mat8 = |vals: &dyn Fn(usize, usize) -> f64| -> Vec<u32> {
            (0..MAX_LINKS * MAX_LINKS)
                .map(|e| {
                    let (i, j) = (e / MAX_LINKS, e % MAX_LINKS);
                    if i < ds && j < ds { f(vals(i, j)) } else { 0 }
                })
                .collect()
        };
        w.extend(vec_n(d.min(s.bounds.len()), &|i| s.bounds[i]));
        let clip = s.control.clip.as_deref();
        // max_step = limit·dt rounded once to f32, as the CPU engine does.
        w.extend(vec_n(d.min(clip.map_or(0, |l| l.len())), &|i| clip.map_or(0.0, |l| l[i] * t.dt)));
        match s.system {
            System::Chain(c) => {
                let (s_ij, a) = (c.inertia_coupling(), c.gravity_lever());
                w.extend(vec8(&|i| c.links()[i].damping));
                w.extend(vec8(&|i| a[i]));
                w.extend(vec8(&|_| 0.0));
                w.extend(mat8(&|i, j| s_ij[i][j]));
                for _ in 0..4 {
                    w.extend(mat8(&|_, _| 0.0));
                }
            }
            System::Linear(lin) => {
                w.extend(vec8(&|_| 0.0));
                w.extend(vec8(&|_| 0.0));
                w.extend(vec8(&|i| lin.c[i]));
                w.extend(mat8(&|_, _| 0.0));
                w.extend(mat8(&|i, j| lin.aq[i * ds + j]));
                w.extend(mat8(&|i, j| lin.ad[i * ds + j]));
                w.extend(mat8(&|i, j| lin.bu[i * ds + j]));
                w.extend(mat8(&|i, j| s.bu_inv.get(i * ds + j).copied().unwrap_or(0.0)));
            }
        }
        let pd = s.control.pd.as_ref();
        w.extend(vec_n(d.min(pd.map_or(0, |g| g.q.len())), &|i| pd.map_or(0.0, |g| g.q[i])));
        w.extend(vec_n(d.min(pd.map_or(0, |g| g.qd.len())), &|i| pd.map_or(0.0, |g| g.qd[i])));
        debug_assert_eq!(w.len(), 24 + 7 * 8 + 5 * 64);
        Self { words: w }
    }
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
pub fn read_staged(ctx: &GpuContext, bufs: &[(&wgpu::Buffer, u64)]) -> Result<Vec<Vec<u8>>, EngineError> {
    read_staged_timed(ctx, bufs, &AtomicU64::new(0))
}

/// [`read_staged`], adding the host time spent copying out of the mapped buffers (after the
/// GPU finished) to `copy_ns`.
pub fn read_staged_timed(
    ctx: &GpuContext,
    bufs: &[(&wgpu::Buffer, u64)],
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
    ctx.wait()?;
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
