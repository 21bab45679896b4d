//! The buffers, pipelines and bind group of one run, created once and reused by every group,
//! step and batch (grown only when a later batch needs more slots).

use super::super::{EngineError, RolloutSetup};
use super::buffers::{self, WG};
use super::device::GpuContext;
use super::layout::{Setup, SetupInput};
use super::path::ModelPath;
use super::pipelines::Variant;
use crate::control::TimeTerms;
use crate::system::Dynamics as _;
use std::sync::Arc;

/// The dimensions a run's buffers were made for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Shape {
    /// Rollout slots (a multiple of [`WG`]).
    pub cap: usize,
    /// Recorded trajectories.
    pub rec_cap: usize,
    /// Where the model is evaluated (the pipelines' `MODEL_SRC`).
    pub path: ModelPath,
    /// The shadow PD reference.
    pub shadow: bool,
    /// Floats of the global linear model's block at the start of `model`: non-zero exactly on
    /// [`ModelPath::GlobalLinearInShader`].
    pub global_block: usize,
}

/// Buffers, pipelines and bind group of one run.
pub(super) struct RunState {
    pub shape: Shape,
    pub init: Arc<wgpu::ComputePipeline>,
    pub steps: Arc<wgpu::ComputePipeline>,
    pub reduce: Arc<wgpu::ComputePipeline>,
    pub bind: wgpu::BindGroup,
    pub params: wgpu::Buffer,
    /// Bytes between the per-dispatch entries of `params`.
    pub params_stride: u64,
    pub ids: wgpu::Buffer,
    pub roll: wgpu::Buffer,
    pub status: wgpu::Buffer,
    pub partials: wgpu::Buffer,
    pub model: wgpu::Buffer,
    pub traj: wgpu::Buffer,
    pub st_roll: wgpu::Buffer,
    pub st_status: wgpu::Buffer,
    pub st_partials: wgpu::Buffer,
    pub st_traj: wgpu::Buffer,
}

impl RunState {
    /// Compiles (or takes from the cache) the pipelines of `setup`, creates the buffers of
    /// `shape` and uploads the setup constants and the terms `t`.
    pub fn new(ctx: &GpuContext, t: &TimeTerms<f32>, setup: &RolloutSetup, shape: Shape) -> Result<Self, EngineError> {
        let (n, d, steps) = (t.n, t.n / 2, t.steps);
        let system = setup.system.gpu_shader();
        let variant = |entry| Variant { entry, dof: d as u32, system, model_path: shape.path };
        let init = ctx.pipeline(variant("init"))?;
        let steps_pipe = ctx.pipeline(variant("steps"))?;
        let reduce = ctx.pipeline(variant("reduce"))?;
        let layout = ctx.layout()?;

        let (terms_f, offsets) = buffers::pack_terms(t);
        let constants = Setup::new(
            &SetupInput {
                system: setup.system,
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
        let roll_bytes = 4 * cap * buffers::roll_stride(n, d, t.plan.rank) as u64;
        let part_bytes = 4 * (cap / WG as u64) * (steps * 2 * d) as u64;
        let model_bytes = 4
            * (cap * buffers::scratch_stride(n, d, shape.path.is_host(), shape.shadow) as u64
                + shape.global_block as u64);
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
}
