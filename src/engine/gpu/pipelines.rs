//! Shader composition and compute pipelines.
//!
//! The WGSL source is the concatenation of one file per concern (no copied code between
//! them): `rng`, `dynamics` (what every system shares), the system's own file
//! ([`crate::system::Dynamics::gpu_shader`]: `chain`, `linear` or `rigid_body`, each
//! defining `system_derivative` and `system_mass_terms`), `control`, `step` (bindings and
//! entry points); the unit tests add `test` (the kernel-test entry points). Pipelines are
//! specialised by overridable constants (degrees of freedom, [`ModelPath`]) and cached per
//! device in a [`PipelineCache`], which the device's context owns.

use super::super::EngineError;
use super::disk_cache::DiskCache;
use super::error::scoped;
use super::path::ModelPath;
use crate::system::GpuShader;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// The files before the system's own, then those after it.
const BEFORE_SYSTEM: [&str; 2] =
    [include_str!("../../../shaders/rng.wgsl"), include_str!("../../../shaders/dynamics.wgsl")];
const AFTER_SYSTEM: [&str; 2] =
    [include_str!("../../../shaders/control.wgsl"), include_str!("../../../shaders/step.wgsl")];
#[cfg(test)]
const TEST_SOURCE: &str = include_str!("../../../shaders/test.wgsl");

/// Which shader files a module is composed of.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Shader {
    /// The engine's files with the system's.
    Engine(GpuShader),
    /// The same and the kernel-test entry points (`shaders/test.wgsl`), which the shipped
    /// library does not contain.
    #[cfg(test)]
    KernelTests(GpuShader),
}

/// The composed WGSL of `shader`.
pub fn source(shader: Shader) -> String {
    // One variant outside the unit tests.
    #[allow(clippy::infallible_destructuring_match)]
    let system = match shader {
        Shader::Engine(s) => s,
        #[cfg(test)]
        Shader::KernelTests(s) => s,
    };
    let mut parts: Vec<&str> = BEFORE_SYSTEM.to_vec();
    parts.push(system.source);
    parts.extend(AFTER_SYSTEM);
    #[cfg(test)]
    if matches!(shader, Shader::KernelTests(_)) {
        parts.push(TEST_SOURCE);
    }
    parts.join("\n")
}

/// What identifies the engine's shaders in the on-disk pipeline cache's file name: the
/// files every system shares. (The driver keys each cached pipeline by its own code, so a
/// system file's change cannot reuse a stale pipeline.)
pub fn shared_source() -> String {
    BEFORE_SYSTEM.iter().chain(&AFTER_SYSTEM).copied().collect::<Vec<_>>().join("\n")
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
    /// The system's WGSL, composed into the module.
    pub system: GpuShader,
    /// Where the model is evaluated: the value of `MODEL_SRC`.
    pub model_path: ModelPath,
}

impl Variant {
    /// The shader of the entry point: the kernel tests' entry points are named `test_*`.
    fn shader(&self) -> Shader {
        #[cfg(test)]
        if self.entry.starts_with("test_") {
            return Shader::KernelTests(self.system);
        }
        Shader::Engine(self.system)
    }
}

/// The shared bind group layout and its pipeline layout.
pub type Layout = Arc<(wgpu::BindGroupLayout, wgpu::PipelineLayout)>;

/// The bind group layout, shader modules and pipelines of one device, created on first use;
/// the driver's compiled code also kept on disk when the device has a [`DiskCache`].
pub struct PipelineCache {
    layout: Mutex<Option<Layout>>,
    modules: Mutex<HashMap<Shader, Arc<wgpu::ShaderModule>>>,
    pipelines: Mutex<HashMap<Variant, Arc<wgpu::ComputePipeline>>>,
    disk: Option<DiskCache>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl PipelineCache {
    pub fn new(disk: Option<DiskCache>) -> Self {
        Self { layout: Mutex::default(), modules: Mutex::default(), pipelines: Mutex::default(), disk }
    }

    /// The shared bind group layout: 0 uniform params (dynamic offset), 1 setup, 2 terms,
    /// 3 ids (read-only storage), 4 roll, 5 status, 6 partials, 7 model/scratch, 8 traj
    /// (read-write).
    pub fn layout(&self, device: &wgpu::Device) -> Result<Layout, EngineError> {
        let mut slot = lock(&self.layout);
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
        let made = scoped(device, "bind group layout", || {
            let bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("rollout"),
                entries: &entries,
            });
            let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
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

    fn module(&self, device: &wgpu::Device, shader: Shader) -> Result<Arc<wgpu::ShaderModule>, EngineError> {
        let mut modules = lock(&self.modules);
        if let Some(m) = modules.get(&shader) {
            return Ok(m.clone());
        }
        let src = source(shader);
        let m = scoped(device, "shader", || {
            device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some("promp-rollout"),
                source: wgpu::ShaderSource::Wgsl(src.into()),
            })
        })?;
        let m = Arc::new(m);
        modules.insert(shader, m.clone());
        Ok(m)
    }

    /// The compute pipeline of `v`, compiled once per device.
    pub fn pipeline(&self, device: &wgpu::Device, v: Variant) -> Result<Arc<wgpu::ComputePipeline>, EngineError> {
        if let Some(p) = lock(&self.pipelines).get(&v) {
            return Ok(p.clone());
        }
        let module = self.module(device, v.shader())?;
        let layout = self.layout(device)?;
        let constants = [("D", v.dof as f64), ("MODEL_SRC", v.model_path as u32 as f64)];
        let p = scoped(device, v.entry, || {
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(v.entry),
                layout: Some(&layout.1),
                module: &module,
                entry_point: Some(v.entry),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: &constants,
                    zero_initialize_workgroup_memory: true,
                },
                // Only the engine's pipelines: the kernel tests' shader is another source.
                cache: self.disk.as_ref().filter(|_| matches!(v.shader(), Shader::Engine(_))).map(|d| &d.cache),
            })
        })?;
        if let Some(d) = &self.disk {
            d.save();
        }
        let p = Arc::new(p);
        lock(&self.pipelines).insert(v, p.clone());
        Ok(p)
    }
}
