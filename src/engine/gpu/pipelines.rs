//! Shader composition and compute pipelines.
//!
//! The WGSL source is the concatenation of one file per concern (no copied code between
//! them): `rng`, `chain`, `linear`, `control`, `step` (bindings and entry points), plus
//! `test` for the kernel-test entry points. Pipelines are specialised by overridable
//! constants (degrees of freedom, system, model source) and cached per device.

use super::super::EngineError;
use super::device::{GpuContext, one_line};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

const ENGINE_SOURCES: [&str; 5] = [
    include_str!("../../../shaders/rng.wgsl"),
    include_str!("../../../shaders/chain.wgsl"),
    include_str!("../../../shaders/linear.wgsl"),
    include_str!("../../../shaders/control.wgsl"),
    include_str!("../../../shaders/step.wgsl"),
];
const TEST_SOURCE: &str = include_str!("../../../shaders/test.wgsl");

/// The composed WGSL of the engine (and, with `tests`, of the kernel-test entry points).
pub fn source(tests: bool) -> String {
    let mut s = ENGINE_SOURCES.join("\n");
    if tests {
        s.push('\n');
        s.push_str(TEST_SOURCE);
    }
    s
}

/// Number of bindings of the one bind group every entry point shares (see step.wgsl).
pub const BINDINGS: u32 = 9;

/// What a pipeline is specialised for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Variant {
    pub entry: &'static str,
    /// Degrees of freedom (1..=8): `setup.d`, runtime in the shader; kept in the key so
    /// that test and engine pipelines stay distinct per system.
    pub dof: u32,
    /// 0 linear, 1 chain.
    pub system: u32,
    /// 0 analytic in-shader, 1 uploaded by the host.
    pub model_source: u32,
}

#[derive(Default)]
pub struct PipelineCache {
    layout: Mutex<Option<Arc<(wgpu::BindGroupLayout, wgpu::PipelineLayout)>>>,
    modules: Mutex<HashMap<bool, Arc<wgpu::ShaderModule>>>,
    pipelines: Mutex<HashMap<Variant, Arc<wgpu::ComputePipeline>>>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Runs `f` in a validation error scope; a panic inside wgpu/naga (a shader-translation bug)
/// becomes an error too, so a bad shader never takes the process down.
fn scoped<T>(ctx: &GpuContext, what: &str, f: impl FnOnce() -> T) -> Result<T, EngineError> {
    let scope = ctx.device.push_error_scope(wgpu::ErrorFilter::Validation);
    let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    let out = match out {
        Ok(v) => v,
        Err(_) => {
            drop(pollster::block_on(scope.pop()));
            return Err(EngineError::Gpu { reason: format!("{what}: the shader translator panicked") });
        }
    };
    match pollster::block_on(scope.pop()) {
        Some(e) => Err(EngineError::Gpu { reason: format!("{what}: {}", one_line(&e.to_string())) }),
        None => Ok(out),
    }
}

/// The shared bind group layout: 0 uniform params (dynamic offset), 1 setup, 2 terms,
/// 3 ids (read-only storage), 4 roll, 5 status, 6 partials, 7 model/scratch, 8 traj
/// (read-write).
pub fn layout(ctx: &GpuContext) -> Result<Arc<(wgpu::BindGroupLayout, wgpu::PipelineLayout)>, EngineError> {
    let mut slot = lock(&ctx.pipelines.layout);
    if let Some(l) = slot.as_ref() {
        return Ok(l.clone());
    }
    let entry = |binding: u32| {
        let ty = match binding {
            0 => wgpu::BufferBindingType::Uniform,
            1..=3 => wgpu::BufferBindingType::Storage { read_only: true },
            _ => wgpu::BufferBindingType::Storage { read_only: false },
        };
        wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer { ty, has_dynamic_offset: binding == 0, min_binding_size: None },
            count: None,
        }
    };
    let entries: Vec<_> = (0..BINDINGS).map(entry).collect();
    let made = scoped(ctx, "bind group layout", || {
        let bgl = ctx
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some("rollout"), entries: &entries });
        let pl = ctx.device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("rollout"),
            bind_group_layouts: &[Some(&bgl)],
            immediate_size: 0,
        });
        (bgl, pl)
    })?;
    let l = Arc::new(made);
    *slot = Some(l.clone());
    Ok(l)
}

fn module(ctx: &GpuContext, tests: bool) -> Result<Arc<wgpu::ShaderModule>, EngineError> {
    let mut modules = lock(&ctx.pipelines.modules);
    if let Some(m) = modules.get(&tests) {
        return Ok(m.clone());
    }
    let src = source(tests);
    let m = scoped(ctx, "shader", || {
        ctx.device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("promp-rollout"),
            source: wgpu::ShaderSource::Wgsl(src.into()),
        })
    })?;
    let m = Arc::new(m);
    modules.insert(tests, m.clone());
    Ok(m)
}

/// The compute pipeline of `v`, compiled once per device.
pub fn pipeline(ctx: &GpuContext, v: Variant) -> Result<Arc<wgpu::ComputePipeline>, EngineError> {
    if let Some(p) = lock(&ctx.pipelines.pipelines).get(&v) {
        return Ok(p.clone());
    }
    let tests = v.entry.starts_with("test_");
    let module = module(ctx, tests)?;
    let layout = layout(ctx)?;
    let constants = [("D", v.dof as f64), ("SYS", v.system as f64), ("MODEL_SRC", v.model_source as f64)];
    let p = scoped(ctx, v.entry, || {
        ctx.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(v.entry),
            layout: Some(&layout.1),
            module: &module,
            entry_point: Some(v.entry),
            compilation_options: wgpu::PipelineCompilationOptions {
                constants: &constants,
                zero_initialize_workgroup_memory: true,
            },
            cache: None,
        })
    })?;
    let p = Arc::new(p);
    lock(&ctx.pipelines.pipelines).insert(v, p.clone());
    Ok(p)
}
