//! Single-kernel dispatches for the equivalence tests (unit tests only, in [`tests`]): the
//! RNG, one RK4 control step and one controller evaluation (on each model path the device
//! runs a controller on), on the engine's composed shader
//! followed by the kernel-test entry points of `shaders/test.wgsl`. Outputs are poisoned (f32
//! NaN, u32 `0xDEADBEEF`) before each dispatch so an unwritten element fails the comparison.
//!
//! Needs no optional feature; limits: 8 storage buffers per stage (wgpu's default).

mod tests;

use super::super::EngineError;
use super::buffers;
use super::device::GpuContext;
use super::layout::{Params, Setup, SetupInput};
use super::path::ModelPath;
use super::pipelines::Variant;
use crate::control::{ControlSettings, ControlSignals, ControlState, TimeTerms};
use crate::rng::Rng;
use crate::system::Dynamics as _;
use crate::system::{MAX_LINKS, System};
use bytemuck::Zeroable;

/// Poison of u32 outputs.
pub const POISON_U32: u32 = 0xDEAD_BEEF;

struct TestIo<'a> {
    variant: Variant,
    setup: &'a Setup,
    terms: &'a [f32],
    ids: &'a [u32],
    model: &'a [f32],
    /// Inputs read through `traj` (`test_control`'s: `model` holds the model's data there).
    traj: &'a [f32],
    items: usize,
    out_f32: usize,
    out_u32: usize,
}

fn dispatch(ctx: &GpuContext, io: &TestIo) -> Result<(Vec<f32>, Vec<u32>), EngineError> {
    let pipe = ctx.pipeline(io.variant)?;
    let layout = ctx.layout()?;
    let none = wgpu::BufferUsages::empty();
    let mk = |label: &str, bytes: &[u8]| {
        let b = buffers::storage(ctx, label, bytes.len() as u64, none);
        if !bytes.is_empty() {
            ctx.queue.write_buffer(&b, 0, bytes);
        }
        b
    };
    let params = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("params"),
        size: buffers::PARAMS_BYTES,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let p = Params { count: io.items as u32, ..Params::zeroed() };
    ctx.queue.write_buffer(&params, 0, bytemuck::bytes_of(&p));
    let setup = mk("setup", bytemuck::bytes_of(io.setup));
    let terms = mk("terms", bytemuck::cast_slice(io.terms));
    let ids = mk("ids", bytemuck::cast_slice(io.ids));
    let poison_f = vec![f32::NAN; io.out_f32];
    let poison_u = vec![POISON_U32; io.out_u32];
    let roll = mk("out_f32", bytemuck::cast_slice(&poison_f));
    let status = mk("out_u32", bytemuck::cast_slice(&poison_u));
    let partials = mk("partials", &[]);
    let model = mk("model", bytemuck::cast_slice(io.model));
    let traj = mk("traj", bytemuck::cast_slice(io.traj));
    let bind = buffers::bind_group(
        ctx,
        &layout.0,
        None,
        &params,
        &[&setup, &terms, &ids, &roll, &status, &partials, &model, &traj],
    );
    let (fb, ub) = (4 * io.out_f32 as u64, 4 * io.out_u32 as u64);
    let st_f = buffers::staging(ctx, "st_f", fb);
    let st_u = buffers::staging(ctx, "st_u", ub);
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    {
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: None, timestamp_writes: None });
        pass.set_pipeline(&pipe);
        pass.set_bind_group(0, &bind, &[0]);
        pass.dispatch_workgroups(io.items.div_ceil(buffers::WG) as u32, 1, 1);
    }
    if fb > 0 {
        enc.copy_buffer_to_buffer(&roll, 0, &st_f, 0, fb);
    }
    if ub > 0 {
        enc.copy_buffer_to_buffer(&status, 0, &st_u, 0, ub);
    }
    ctx.queue.submit([enc.finish()]);
    let mut want = Vec::new();
    if fb > 0 {
        want.push((&st_f, fb));
    }
    if ub > 0 {
        want.push((&st_u, ub));
    }
    let got = buffers::read_staged(ctx, &want)?;
    let mut it = got.iter();
    let f = if fb > 0 { it.next().map(|b| buffers::as_f32(b)).unwrap_or_default() } else { Vec::new() };
    let u = if ub > 0 { it.next().map(|b| buffers::as_u32(b)).unwrap_or_default() } else { Vec::new() };
    Ok((f, u))
}

/// A kernel test that reads no system: composed with the linear system's file, which it
/// needs to compile.
fn systemless(entry: &'static str) -> Variant {
    Variant {
        entry,
        dof: 2,
        system: crate::system::LinearSystem::preset().gpu_shader(),
        model_path: ModelPath::AnalyticInShader,
    }
}

/// Raw Philox blocks and their Box–Muller normals, one of each per item.
pub type RngBlocks = (Vec<[u32; 4]>, Vec<[f32; 4]>);

/// Raw Philox blocks and their Box–Muller normals for items
/// `(seed_lo, seed_hi, stream, rollout, step, block)`.
pub fn rng_blocks(ctx: &GpuContext, items: &[[u32; 6]]) -> Result<RngBlocks, EngineError> {
    let ids: Vec<u32> = items.iter().flatten().copied().collect();
    let setup = Setup::zeroed();
    let io = TestIo {
        variant: systemless("test_rng"),
        setup: &setup,
        terms: &[],
        ids: &ids,
        model: &[],
        traj: &[],
        items: items.len(),
        out_f32: 4 * items.len(),
        out_u32: 4 * items.len(),
    };
    let (f, u) = dispatch(ctx, &io)?;
    let blocks = u.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]).collect();
    let normals = f.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]).collect();
    Ok((blocks, normals))
}

/// The shaders' `sin_cos` (`shaders/dynamics.wgsl`) at each argument: `(sin, cos)` pairs.
pub fn sin_cos(ctx: &GpuContext, x: &[f32]) -> Result<Vec<(f32, f32)>, EngineError> {
    let setup = Setup::zeroed();
    let io = TestIo {
        variant: systemless("test_sin_cos"),
        setup: &setup,
        terms: &[],
        ids: &[],
        model: x,
        traj: &[],
        items: x.len(),
        out_f32: 2 * x.len(),
        out_u32: 0,
    };
    let (f, _) = dispatch(ctx, &io)?;
    Ok(f.chunks_exact(2).map(|c| (c[0], c[1])).collect())
}

/// Everything the RK4 and controller kernels read from `setup` and `terms`.
pub struct KernelSetup<'a> {
    pub system: &'a System,
    pub terms: &'a TimeTerms<f64>,
    pub control: &'a ControlSettings,
    pub rng: Rng,
    pub substeps: usize,
}

fn setup_and_terms(s: &KernelSetup) -> (Setup, Vec<f32>) {
    let t32: TimeTerms<f32> = s.terms.cast();
    let (terms, offsets) = buffers::pack_terms(&t32);
    let bounds = vec![f64::INFINITY; s.system.dof()];
    let setup = Setup::new(
        &SetupInput {
            system: s.system,
            terms: &t32,
            control: s.control,
            key: s.rng.key(),
            substeps: s.substeps,
            bounds: &bounds,
        },
        offsets,
    );
    (setup, terms)
}

fn variant(entry: &'static str, system: &System, model_path: ModelPath) -> Variant {
    Variant { entry, dof: system.dof() as u32, system: system.gpu_shader(), model_path }
}

/// One control step of RK4 (`s.substeps` substeps of `s.terms.dt / substeps`) from each
/// `(y, u)`; returns the new states.
pub fn rk4_steps(
    ctx: &GpuContext,
    s: &KernelSetup,
    items: &[(Vec<f32>, Vec<f32>)],
) -> Result<Vec<Vec<f32>>, EngineError> {
    let (setup, terms) = setup_and_terms(s);
    let n = s.system.state_dim();
    let model: Vec<f32> = items.iter().flat_map(|(y, u)| y.iter().chain(u).copied()).collect();
    let io = TestIo {
        variant: variant("test_rk4", s.system, ModelPath::AnalyticInShader),
        setup: &setup,
        terms: &terms,
        ids: &[],
        model: &model,
        traj: &[],
        items: items.len(),
        out_f32: n * items.len(),
        out_u32: 0,
    };
    let (f, _) = dispatch(ctx, &io)?;
    Ok(f.chunks_exact(n).map(|c| c.to_vec()).collect())
}

/// One controller input: step, rollout, state and the controller's per-rollout state.
pub struct ControlItem {
    pub k: u32,
    pub rollout: u32,
    pub y: Vec<f32>,
    pub state: ControlState<f32>,
}

/// Controller outputs of one item: the signals and the advanced per-rollout state.
#[derive(Clone, Debug, PartialEq)]
pub struct ControlResult {
    pub signals: ControlSignals<f32>,
    pub state: ControlState<f32>,
}

/// The model a controller kernel test evaluates: its path (the shaders' `MODEL_SRC`) and the
/// `model` buffer's contents there, as the engine fills it: nothing for the analytic model,
/// the global linear model's block, or per item (slot) the host's uploads
/// ([`buffers::model_stride`]).
pub struct ControlModel<'a> {
    pub path: ModelPath,
    pub data: &'a [f32],
}

/// The controller (`control()` of control.wgsl) on `model`'s path at each item (its slot is
/// its index). The host-controller path runs no controller on the device and is refused.
pub fn control(
    ctx: &GpuContext,
    s: &KernelSetup,
    model: &ControlModel,
    items: &[ControlItem],
) -> Result<Vec<ControlResult>, EngineError> {
    assert_ne!(model.path, ModelPath::HostController, "the host-controller path has no device controller");
    let (setup, terms) = setup_and_terms(s);
    let d = s.system.dof();
    let n = 2 * d;
    let ids: Vec<u32> = items.iter().flat_map(|c| [c.k, c.rollout]).collect();
    let inputs: Vec<f32> = items
        .iter()
        .flat_map(|c| {
            let st = &c.state;
            c.y.iter()
                .chain(&st.pd_reference[..n])
                .chain(&st.prev_clipped[..d])
                .chain(&st.plan.now[..n])
                .chain(&st.plan.next[..n])
                .chain(&st.shadow[..n])
                .copied()
        })
        .collect();
    let per_item = 4 * d + n + d + n;
    let io = TestIo {
        variant: variant("test_control", s.system, model.path),
        setup: &setup,
        terms: &terms,
        ids: &ids,
        model: model.data,
        traj: &inputs,
        items: items.len(),
        out_f32: per_item * items.len(),
        out_u32: 0,
    };
    let (f, _) = dispatch(ctx, &io)?;
    let fill = |dst: &mut [f32], src: &[f32]| dst[..src.len()].copy_from_slice(src);
    Ok(f.chunks_exact(per_item)
        .map(|c| {
            let zero = [0f32; MAX_LINKS];
            let mut signals = ControlSignals { u: zero, u_mb: zero, u_clipped: zero, u_pd: zero };
            fill(&mut signals.u, &c[..d]);
            fill(&mut signals.u_mb, &c[d..2 * d]);
            fill(&mut signals.u_clipped, &c[2 * d..3 * d]);
            fill(&mut signals.u_pd, &c[3 * d..4 * d]);
            let mut state = ControlState::zero();
            fill(&mut state.pd_reference, &c[4 * d..4 * d + n]);
            fill(&mut state.prev_clipped, &c[4 * d + n..5 * d + n]);
            fill(&mut state.shadow, &c[5 * d + n..]);
            ControlResult { signals, state }
        })
        .collect())
}
