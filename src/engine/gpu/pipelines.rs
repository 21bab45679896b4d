//! Shader composition and compute pipelines.
//!
//! The WGSL source is the concatenation of one file per concern (no copied code between
//! them): `rng`, `chain`, `linear`, `control`, `step` (bindings and entry points); the unit
//! tests add `test` (the kernel-test entry points). Pipelines are specialised by overridable
//! constants (degrees of freedom, system, [`ModelPath`]) and cached per device in a
//! [`PipelineCache`], which the device's context owns.

use super::super::EngineError;
use super::disk_cache::DiskCache;
use super::error::scoped;
use super::path::ModelPath;
use crate::system::System;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

const ENGINE_SOURCES: [&str; 5] = [
    include_str!("../../../shaders/rng.wgsl"),
    include_str!("../../../shaders/chain.wgsl"),
    include_str!("../../../shaders/linear.wgsl"),
    include_str!("../../../shaders/control.wgsl"),
    include_str!("../../../shaders/step.wgsl"),
];
#[cfg(test)]
const TEST_SOURCE: &str = include_str!("../../../shaders/test.wgsl");

/// Which shader files a module is composed of.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Shader {
    /// The engine's files.
    Engine,
    /// The engine's files and the kernel-test entry points (`shaders/test.wgsl`), which the
    /// shipped library does not contain.
    #[cfg(test)]
    KernelTests,
}

/// The composed WGSL of `shader`.
pub fn source(shader: Shader) -> String {
    let engine = ENGINE_SOURCES.join("\n");
    match shader {
        Shader::Engine => engine,
        #[cfg(test)]
        Shader::KernelTests => engine + "\n" + TEST_SOURCE,
    }
}

/// Number of bindings of the one bind group every entry point shares (see step.wgsl).
pub const BINDINGS: u32 = 9;

/// The system a pipeline is specialised for: the value of the shaders' `SYS` override.
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SystemCode {
    Linear = 0,
    Chain = 1,
}

impl SystemCode {
    /// `None`: a system the shaders have no dynamics for (the URDF robots).
    pub fn of(system: &System) -> Option<Self> {
        match system.gpu_code()? {
            0 => Some(Self::Linear),
            _ => Some(Self::Chain),
        }
    }
}

/// What a pipeline is specialised for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Variant {
    pub entry: &'static str,
    /// Degrees of freedom (1..=8): `setup.d`, runtime in the shader; kept in the key so
    /// that test and engine pipelines stay distinct per system.
    pub dof: u32,
    pub system: SystemCode,
    /// Where the model is evaluated: the value of `MODEL_SRC`.
    pub model_path: ModelPath,
}

impl Variant {
    /// The shader of the entry point: the kernel tests' entry points are named `test_*`.
    fn shader(&self) -> Shader {
        #[cfg(test)]
        if self.entry.starts_with("test_") {
            return Shader::KernelTests;
        }
        Shader::Engine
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
        let constants =
            [("D", v.dof as f64), ("SYS", v.system as u32 as f64), ("MODEL_SRC", v.model_path as u32 as f64)];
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
                cache: self.disk.as_ref().filter(|_| v.shader() == Shader::Engine).map(|d| &d.cache),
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
