//! Helpers shared by the integration tests (`mod common;` in each test crate).

// Each test crate uses a subset of these helpers.
#![allow(dead_code)]

use promp_rollout::config::{Config, ModelKind, SystemKind};
use promp_rollout::control::{ClipMode, LawKind, PdReference, TimeTerms};
use promp_rollout::engine::{CpuEngine, Engine, EngineError, GpuEngine, LaneEngine, gpu};
use promp_rollout::eval::Evaluation;
use std::path::PathBuf;
use std::process::{Command, Output};

/// The `promp-rollout` binary of this build (with a valid `XDG_RUNTIME_DIR`, which the
/// Vulkan loader wants).
pub fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_promp-rollout"));
    c.env("XDG_RUNTIME_DIR", std::env::temp_dir());
    c
}

/// The binary run on `args`.
pub fn run(args: &[&str]) -> Output {
    bin().args(args).output().unwrap()
}

/// Exit code 2, nothing on stdout, exactly one line on stderr that mentions `needle`.
pub fn assert_bad_input(out: &Output, needle: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stderr.to_lowercase().contains(&needle.to_lowercase()), "expected {needle:?} in {stderr}");
    assert!(lines.len() == 1 || stderr.contains("Usage"), "more than one line: {stderr}");
    assert!(out.stdout.is_empty(), "stdout: {}", String::from_utf8_lossy(&out.stdout));
}

/// A fresh, empty scratch directory for one test.
pub fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("promp-rollout-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The embedded default with the thesis' own controller (as in `configs/fig*.toml`):
/// continuous-time law, PD towards the conditioned mean path at a third of the tracking
/// gains, rate limit at the 0.95-quantile.
pub fn thesis() -> Config {
    let mut c = Config::embedded();
    c.control.law = LawKind::Continuous;
    c.control.pd_reference = PdReference::Thesis;
    c.control.pd_gain_scale = 1.0 / 3.0;
    c.control.clip_scale = 1.0;
    c.control.clip_mode = ClipMode::Signal;
    c
}

/// [`thesis`] on `system` with `model`: offline, no PD, no clipping, `rollouts` rollouts.
pub fn plain(system: SystemKind, model: ModelKind, rollouts: usize) -> Config {
    let mut c = thesis();
    c.system.kind = system;
    c.model.kind = model;
    c.control.pd = false;
    c.control.clip = false;
    c.rollouts.online = false;
    c.rollouts.n = rollouts;
    c
}

/// [`plain`] over 300 steps with every rollout recorded, for engine comparisons.
pub fn recorded(system: SystemKind, model: ModelKind, rollouts: usize) -> Config {
    let mut c = plain(system, model, rollouts);
    c.time.duration = 2.99; // 300 steps
    c.output.csv_rollouts = rollouts;
    c
}

/// The CPU f64 reference engine.
pub fn cpu_f64(t: &TimeTerms<f64>) -> Result<Box<dyn Engine>, EngineError> {
    Ok(Box::new(CpuEngine::<f64>::new(t)))
}

/// The CPU f64 lane engine (four rollouts per integration; the `cpu` backend).
pub fn cpu_lanes(t: &TimeTerms<f64>) -> Result<Box<dyn Engine>, EngineError> {
    Ok(Box::new(LaneEngine::new(t)))
}

/// The CPU f32 mirror of the shaders.
pub fn cpu_f32(t: &TimeTerms<f64>) -> Result<Box<dyn Engine>, EngineError> {
    Ok(Box::new(CpuEngine::<f32>::new(t)))
}

/// The GPU engine on the process's adapter.
pub fn gpu_engine(t: &TimeTerms<f64>) -> Result<Box<dyn Engine>, EngineError> {
    Ok(Box::new(GpuEngine::new(t)?))
}

/// Whether CI demands a GPU adapter (`PROMP_REQUIRE_GPU=1`): then a missing one fails.
pub fn gpu_required() -> bool {
    std::env::var("PROMP_REQUIRE_GPU").as_deref() == Ok("1")
}

/// Whether a GPU adapter exists. Without one the test is skipped with a printed reason,
/// unless [`gpu_required`], which makes a missing adapter a failure.
pub fn gpu_available(test: &str) -> bool {
    match gpu::context() {
        Ok(_) => true,
        Err(e) => {
            if gpu_required() {
                panic!("{test}: PROMP_REQUIRE_GPU=1 but {e}");
            }
            eprintln!("skipping {test}: {e}");
            false
        }
    }
}

/// The summary without the wall-clock fields.
pub fn numbers(ev: &Evaluation) -> serde_json::Value {
    let mut v = serde_json::to_value(ev.summary()).unwrap();
    let o = v.as_object_mut().unwrap();
    o.remove("wall_seconds");
    o.remove("fit_seconds");
    o.remove("rollout_steps_per_second");
    v
}
