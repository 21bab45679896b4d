//! Adapter and device set-up.
//!
//! The adapter comes from wgpu's primary backends (Vulkan, Metal, DX12) unless
//! `WGPU_BACKEND` names others (`WGPU_BACKEND=gl` for OpenGL): wgpu calls its GL backend
//! secondary, and on Mesa's llvmpipe it panicked under the test suite's parallel threads
//! ("Could not lock adapter context. This is most-likely a deadlock"), where it had been
//! picked only because no Vulkan driver was installed. `WGPU_ADAPTER_NAME` is matched here
//! as wgpu's `initialize_adapter_from_env_or_default` would, without its panic. The device requests the adapter's own limits (wgpu's defaults are lower than what large batches need); every size
//! is checked against them before a buffer is created. One device per process is shared by
//! all engines (cheap to reuse, and it keeps the compiled pipelines in one cache, also kept on
//! disk across processes: `disk_cache`).

use super::super::EngineError;
use super::error::one_line;
use super::pipelines::{Layout, PipelineCache, Variant};
use std::sync::{Arc, Mutex};

/// The device every GPU engine of the process shares.
pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
    /// Errors wgpu reported outside an error scope (instead of its default panic).
    pub(super) errors: Arc<Mutex<Vec<String>>>,
    pipelines: PipelineCache,
}

impl GpuContext {
    /// "name (backend, device type)", for `summary.json`.
    pub fn adapter_name(&self) -> String {
        format!("{} ({:?}, {:?})", self.info.name, self.info.backend, self.info.device_type)
    }

    /// Whether the adapter is a hardware GPU (what `backend = "auto"` wants).
    pub fn is_hardware(&self) -> bool {
        matches!(self.info.device_type, wgpu::DeviceType::DiscreteGpu | wgpu::DeviceType::IntegratedGpu)
    }

    /// Fails with the first error wgpu reported since the last call, if any.
    pub(super) fn take_error(&self) -> Result<(), EngineError> {
        let mut errs = self.errors.lock().unwrap_or_else(|p| p.into_inner());
        match errs.drain(..).next() {
            Some(reason) => Err(EngineError::Gpu { reason }),
            None => Ok(()),
        }
    }

    /// The shared bind group and pipeline layout (see [`PipelineCache::layout`]).
    pub(super) fn layout(&self) -> Result<Layout, EngineError> {
        self.pipelines.layout(&self.device)
    }

    /// The compute pipeline of `v`, compiled once per device.
    pub(super) fn pipeline(&self, v: Variant) -> Result<Arc<wgpu::ComputePipeline>, EngineError> {
        self.pipelines.pipeline(&self.device, v)
    }

    /// Waits for the submission `index` (all submitted work when `None`). Two groups that run
    /// in parallel on the host path each wait for their own submissions only.
    pub(super) fn wait(&self, index: Option<wgpu::SubmissionIndex>) -> Result<(), EngineError> {
        self.device
            .poll(wgpu::PollType::Wait { submission_index: index, timeout: None })
            .map_err(|e| EngineError::Gpu { reason: format!("poll: {e}") })?;
        self.take_error()
    }
}

/// Keeps Mesa's Vulkan device-selection layer from printing
/// `error: XDG_RUNTIME_DIR is invalid or not set in the environment.` (twice) on headless
/// machines.
///
/// The lines come from the implicit layer `VK_LAYER_MESA_device_select`: wgpu enables
/// `VK_KHR_wayland_surface` whenever the driver offers it, and the layer then calls
/// `wl_display_connect` to find the GPU that drives the Wayland display, which libwayland
/// refuses, loudly, without `XDG_RUNTIME_DIR`. Without `XDG_RUNTIME_DIR` there is no
/// Wayland session to find, so the probe can only fail; this sets the layer's own documented
/// switch `NODEVICE_SELECT=1` (its manifest's `disable_environment`) in exactly that case,
/// and only when the user has set neither `NODEVICE_SELECT` nor `MESA_VK_DEVICE_SELECT`
/// (a device choice is then theirs; `WGPU_ADAPTER_NAME` still picks the adapter). Setting
/// `XDG_RUNTIME_DIR` instead would invent a session directory for everything else that
/// reads it.
///
/// # Safety
///
/// Changes the process environment: call it before other threads start (`main` does, first).
pub unsafe fn quiet_display_probe() {
    let unset = |k: &str| std::env::var_os(k).is_none_or(|v| v.is_empty());
    if unset("XDG_RUNTIME_DIR") && unset("NODEVICE_SELECT") && unset("MESA_VK_DEVICE_SELECT") {
        // SAFETY: the caller guarantees no other thread reads or writes the environment.
        unsafe { std::env::set_var("NODEVICE_SELECT", "1") };
    }
}

static CONTEXT: Mutex<Option<Arc<GpuContext>>> = Mutex::new(None);

/// The process's GPU context, created on first use; a typed error when no adapter exists.
pub fn context() -> Result<Arc<GpuContext>, EngineError> {
    let mut slot = CONTEXT.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(ctx) = slot.as_ref() {
        return Ok(ctx.clone());
    }
    let ctx = Arc::new(open()?);
    *slot = Some(ctx.clone());
    Ok(ctx)
}

/// The adapter `WGPU_ADAPTER_NAME` names (a case-insensitive part of its name), else the
/// default one. wgpu's own `initialize_adapter_from_env` panics when the name matches
/// nothing; here that is a typed error listing the adapters there are.
async fn adapter(instance: &wgpu::Instance) -> Result<wgpu::Adapter, EngineError> {
    if let Ok(wanted) = std::env::var("WGPU_ADAPTER_NAME") {
        let adapters = instance.enumerate_adapters(wgpu::Backends::all()).await;
        let names: Vec<String> = adapters.iter().map(|a| a.get_info().name).collect();
        return adapters
            .into_iter()
            .find(|a| a.get_info().name.to_lowercase().contains(&wanted.to_lowercase()))
            .ok_or_else(|| EngineError::AdapterSetting {
                reason: format!(
                    "WGPU_ADAPTER_NAME={wanted:?} matches none of the adapters ({})",
                    if names.is_empty() { "none found".to_string() } else { names.join(", ") }
                ),
            });
    }
    let options = wgpu::RequestAdapterOptions {
        power_preference: wgpu::PowerPreference::from_env().unwrap_or_default(),
        ..Default::default()
    };
    instance.request_adapter(&options).await.map_err(|e| EngineError::NoAdapter { reason: e.to_string() })
}

fn open() -> Result<GpuContext, EngineError> {
    // wgpu drops the names it does not know without a word: an unknown WGPU_BACKEND would read
    // as a machine without a GPU driver.
    if let Ok(v) = std::env::var("WGPU_BACKEND")
        && wgpu::Backends::from_comma_list(&v).is_empty()
    {
        return Err(EngineError::AdapterSetting {
            reason: format!(
                "WGPU_BACKEND={v:?} names no backend wgpu knows: use vulkan, metal, dx12 or gl, or unset it"
            ),
        });
    }
    let primary = wgpu::InstanceDescriptor {
        backends: wgpu::Backends::PRIMARY,
        ..wgpu::InstanceDescriptor::new_without_display_handle()
    };
    let instance = wgpu::Instance::new(primary.with_env());
    let adapter = pollster::block_on(adapter(&instance))?;
    let info = adapter.get_info();
    let limits = adapter.limits();
    // The pipeline cache kept across processes (disk_cache.rs), where the adapter has one.
    let cache_dir = super::disk_cache::directory();
    let features = if cache_dir.is_some() && adapter.features().contains(wgpu::Features::PIPELINE_CACHE) {
        wgpu::Features::PIPELINE_CACHE
    } else {
        wgpu::Features::empty()
    };
    let desc = wgpu::DeviceDescriptor {
        label: Some("promp-rollout"),
        required_features: features,
        required_limits: limits.clone(),
        ..Default::default()
    };
    let (device, queue) = pollster::block_on(adapter.request_device(&desc))
        .map_err(|e| EngineError::NoAdapter { reason: format!("{}: cannot open a device: {e}", info.name) })?;
    let errors = Arc::new(Mutex::new(Vec::new()));
    let sink = errors.clone();
    device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
        sink.lock().unwrap_or_else(|p| p.into_inner()).push(one_line(&e.to_string()));
    }));
    let disk = cache_dir
        .filter(|_| !features.is_empty())
        .and_then(|dir| super::disk_cache::DiskCache::open(&device, &info, &super::pipelines::shared_source(), &dir));
    Ok(GpuContext { device, queue, info, limits, errors, pipelines: PipelineCache::new(disk) })
}
