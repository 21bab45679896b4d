//! GPU engine beyond the shared equivalence suite (tests/engines.rs): the per-step host
//! path (used by learned models, online sample collection and prediction errors), PD + clip,
//! the discrete and the plan law, and backend selection on the command line.
//!
//! Needs an adapter with wgpu's default limits and no optional feature (skips with a printed
//! reason without one, fails instead with `PROMP_REQUIRE_GPU=1`); the no-adapter test needs
//! none.
//!
//! Tolerances: states and controls against the CPU f64 reference within 4× the CPU f32
//! mirror's own difference to it plus 1e-4 (f32 rounding amplified by the controlled
//! dynamics; rate clipping amplifies it most), metrics within 0.02.

mod common;

use common::{bin, cpu_f32, cpu_f64 as cpu, gpu_available};
use promp_rollout::config::{Config, ModelKind, SystemKind};
use promp_rollout::control::{LawKind, PdReference, TimeTerms};
use promp_rollout::engine::{Engine, EngineError, GpuEngine, gpu};
use promp_rollout::eval::{Engines, Evaluation, RunData, Silent};
use promp_rollout::tasks::run;

/// The GPU engine; with `rollouts.online` set the test means the per-step host path, which
/// the analytic model would not otherwise take (online learning needs a learned model).
fn make(c: &Config) -> impl Fn(&TimeTerms<f64>) -> Result<Box<dyn Engine>, EngineError> {
    let host = c.rollouts.online;
    move |t| Ok(Box::new(GpuEngine::new(t)?.with_host_model(host)))
}

/// The analytic model on `system` with the default PD backup and clipping, 100 rollouts of
/// 300 steps, all recorded.
fn config(system: SystemKind) -> Config {
    let mut c = common::recorded(system, ModelKind::Analytic, 100);
    c.control.pd = true;
    c.control.clip = true;
    c
}

/// Largest difference of states and controls (relative to max(1, |x|)) over the recorded
/// rollouts that stayed finite in both.
fn worst_difference(a: &Evaluation, b: &Evaluation) -> f64 {
    assert_eq!(a.main.trajectories.len(), b.main.trajectories.len());
    let mut worst = 0.0f64;
    for (ta, tb) in a.main.trajectories.iter().zip(&b.main.trajectories) {
        assert_eq!(ta.rollout, tb.rollout);
        if ta.diverged || tb.diverged {
            continue;
        }
        for (x, y) in ta.states.iter().zip(&tb.states).chain(ta.controls.iter().zip(&tb.controls)) {
            worst = worst.max((x - y).abs() / x.abs().max(1.0));
        }
    }
    worst
}

/// GPU against the CPU f64 reference: states and controls no further from it than 4× the
/// CPU f32 mirror's own distance plus `floor` (the mirror measures how much the controlled
/// dynamics amplify f32 rounding: clipping does so strongly), and metrics within 0.02.
fn compare(c: &Config, floor: f64) -> (Evaluation, Evaluation) {
    let a = run(c, Engines::With(&cpu), &Silent).unwrap();
    let b = run(c, Engines::With(&make(c)), &Silent).unwrap();
    let m = run(c, Engines::With(&cpu_f32), &Silent).unwrap();
    let (gpu_diff, f32_diff) = (worst_difference(&a, &b), worst_difference(&a, &m));
    eprintln!("{:?}: max state/control difference to f64: GPU {gpu_diff:e}, CPU f32 {f32_diff:e}", c.system.kind);
    assert!(gpu_diff <= 4.0 * f32_diff + floor, "GPU {gpu_diff:e} vs CPU f32 {f32_diff:e}");
    let (ma, mb) = (&a.main.metrics, &b.main.metrics);
    for (what, x, y) in [
        ("dist_error", ma.dist_error, mb.dist_error),
        ("pd_share", ma.pd_share, mb.pd_share),
        ("clipped", ma.clipped, mb.clipped),
        ("diverged_fraction", Some(ma.diverged_fraction), Some(mb.diverged_fraction)),
    ] {
        let (x, y) = (x.unwrap(), y.unwrap());
        assert!((x - y).abs() <= 0.02, "{what}: {x} vs {y}");
    }
    assert_eq!(b.main.backend, "gpu-f32");
    assert!(b.main.adapter.is_some());
    (a, b)
}

#[test]
fn pd_and_clip_match_reference() {
    if !gpu_available("pd_and_clip_match_reference") {
        return;
    }
    let mut c = config(SystemKind::DoublePendulum);
    c.control.pd = true;
    c.control.clip = true;
    compare(&c, 1e-4);
}

#[test]
fn discrete_law_matches_reference() {
    if !gpu_available("discrete_law_matches_reference") {
        return;
    }
    let mut c = config(SystemKind::Linear);
    c.control.law = LawKind::Discrete;
    compare(&c, 1e-4);
}

/// The plan law with the PD backup towards the plan and towards the shadow, on the device
/// (analytic model in-shader): states, controls and metrics as the CPU's, `corr_error`
/// included (the device keeps each rollout's deviations at the grid's steps).
#[test]
fn plan_law_matches_reference() {
    if !gpu_available("plan_law_matches_reference") {
        return;
    }
    for (system, reference) in
        [(SystemKind::DoublePendulum, PdReference::Plan), (SystemKind::Linear, PdReference::Shadow)]
    {
        let mut c = config(system);
        c.control.law = LawKind::Plan;
        c.control.pd_reference = reference;
        c.control.pd_gain_scale = 1.0;
        let (a, b) = compare(&c, 1e-4);
        let (x, y) = (a.main.metrics.corr_error.unwrap(), b.main.metrics.corr_error.unwrap());
        assert!((x - y).abs() <= 0.02, "{system:?}: corr_error {x} vs {y}");
    }
}

/// A URDF arm (RNEA + CRBA in `shaders/rigid_body.wgsl`, the project's f32 sin/cos) under the
/// default controller: states and controls as the CPU's within 4× the CPU f32 mirror's
/// own distance to f64 (plus 1e-4), metrics within 0.02.
#[test]
fn robot_arms_match_reference() {
    if !gpu_available("robot_arms_match_reference") {
        return;
    }
    // The Panda only: the UR5's pipeline alone took another 3 minutes to compile on lavapipe
    // (its kernel tests run in `kernels::tests`). Measured: GPU 4.7e-4, CPU f32 5.2e-4 from f64.
    let mut c = Config::embedded();
    (c.system.kind, c.model.kind, c.demos.n, c.rollouts.n) = (SystemKind::Panda, ModelKind::Analytic, 20, 100);
    (c.time.duration, c.output.csv_rollouts) = (2.99, 100);
    compare(&c, 1e-4);
}

/// The plan law with a learned model on the per-step host path (the host draws its own copy
/// of each slot's plan to aim the queries), online with the exploration torque.
#[test]
fn plan_law_on_the_host_path_matches_the_cpu_engine() {
    if !gpu_available("plan_law_on_the_host_path_matches_the_cpu_engine") {
        return;
    }
    let mut c = common::recorded(SystemKind::DoublePendulum, ModelKind::Weighted, 40);
    c.control = Config::embedded().control;
    c.rollouts.online = true;
    c.rollouts.online_batch = 20;
    assert_eq!(c.control.law, LawKind::Plan);
    assert!(c.rollouts.online_excitation > 0.0);
    let a = run(&c, Engines::With(&cpu), &Silent).unwrap();
    let b = run(&c, Engines::With(&make(&c)), &Silent).unwrap();
    let (ma, mb) = (&a.main.metrics, &b.main.metrics);
    eprintln!(
        "plan law online: dist_error {:?} vs {:?}, corr {:?} vs {:?}",
        ma.dist_error, mb.dist_error, ma.corr_error, mb.corr_error
    );
    for (what, x, y) in [
        ("dist_error", ma.dist_error, mb.dist_error),
        ("corr_error", ma.corr_error, mb.corr_error),
        ("pd_share", ma.pd_share, mb.pd_share),
        ("pred_err_B", ma.pred_err_b, mb.pred_err_b),
    ] {
        let (x, y) = (x.unwrap(), y.unwrap());
        assert!((x - y).abs() <= 0.02, "{what}: {x} vs {y}");
    }
    assert_eq!(ma.diverged, mb.diverged);
}

/// The per-step host path that learned models use (states read back, the CPU model queried
/// in parallel, B⁺ and h uploaded per rollout), here with the analytic model on the host.
#[test]
fn host_model_path_matches_reference() {
    if !gpu_available("host_model_path_matches_reference") {
        return;
    }
    let mut c = config(SystemKind::QuadPendulum);
    c.rollouts.online = true;
    let mut plain = c.clone();
    plain.rollouts.online = false;
    let b = run(&plain, Engines::With(&make(&c)), &Silent).unwrap();
    let a = run(&plain, Engines::With(&cpu), &Silent).unwrap();
    let m = run(&plain, Engines::With(&cpu_f32), &Silent).unwrap();
    let (gpu_diff, f32_diff) = (worst_difference(&a, &b), worst_difference(&a, &m));
    eprintln!("host path: max difference to f64: GPU {gpu_diff:e}, CPU f32 {f32_diff:e}");
    assert!(gpu_diff <= 4.0 * f32_diff + 1e-4, "GPU {gpu_diff:e} vs CPU f32 {f32_diff:e}");
    let (ma, mb) = (&a.main.metrics, &b.main.metrics);
    assert!((ma.dist_error.unwrap() - mb.dist_error.unwrap()).abs() <= 0.02);
    assert_eq!(ma.diverged, mb.diverged);
}

#[test]
fn gpu_backend_without_adapter_is_a_typed_error() {
    let out_dir = std::env::temp_dir().join(format!("promp-gpu-none-{}", std::process::id()));
    // No Metal adapter exists on Linux: the adapter request fails.
    let out = bin()
        .env("WGPU_BACKEND", "metal")
        .args(["batch-eval", "--system", "linear", "--rollouts", "10", "--backend", "gpu", "--out"])
        .arg(&out_dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    if cfg!(target_os = "macos") {
        return;
    }
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    assert!(stderr.contains("no GPU adapter"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(out.stdout.is_empty());
    assert!(!out_dir.join("summary.json").exists());
}

#[test]
fn summary_names_backend_and_adapter() {
    if !gpu_available("summary_names_backend_and_adapter") {
        return;
    }
    let out_dir = std::env::temp_dir().join(format!("promp-gpu-summary-{}", std::process::id()));
    let run = |backend: &str| {
        let out = bin()
            .args(["batch-eval", "--system", "linear", "--rollouts", "64", "--json", "--backend", backend, "--out"])
            .arg(&out_dir)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    };
    let g = run("gpu");
    assert_eq!(g["backend"], "gpu-f32");
    assert!(g["adapter"].as_str().is_some_and(|a| !a.is_empty()), "{g}");
    let c = run("cpu");
    assert_eq!(c["backend"], "cpu-f64x4");
    assert!(c["adapter"].is_null());
    // `auto` takes the GPU only when it is hardware (lavapipe is a CPU adapter).
    let a = run("auto");
    let hardware = gpu::context().map(|ctx| ctx.is_hardware()).unwrap_or(false);
    assert_eq!(a["backend"], if hardware { "gpu-f32" } else { "cpu-f64x4" });
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(json["backend"], a["backend"]);
}

/// Each recorded trajectory of the main run as (rollout, diverged, the bits of its states and
/// controls): NaN entries after a divergence compare equal bit for bit.
fn trajectory_bits(ev: &Evaluation) -> Vec<(usize, bool, Vec<u64>)> {
    ev.main
        .trajectories
        .iter()
        .map(|t| (t.rollout, t.diverged, t.states.iter().chain(&t.controls).map(|v| v.to_bits()).collect()))
        .collect()
}

/// Rollouts split into several dispatch groups (and diverged ones re-run in several chunks)
/// give the same metrics as one group: groups are aligned to the 64-rollout workgroups, so
/// only the re-run's grouping of the subtracted sums differs.
#[test]
fn dispatch_groups_do_not_change_results() {
    if !gpu_available("dispatch_groups_do_not_change_results") {
        return;
    }
    let mut c = config(SystemKind::QuadPendulum);
    c.rollouts.n = 320;
    c.time.duration = 3.0; // with PD + clip on the analytic model, a quarter of the rollouts diverge
    c.output.csv_rollouts = 10;
    let whole = run(&c, Engines::With(&make(&c)), &Silent).unwrap();
    let split = run(
        &c,
        Engines::With(&|t: &TimeTerms<f64>| Ok(Box::new(GpuEngine::new(t)?.with_max_group(64)) as Box<dyn Engine>)),
        &Silent,
    )
    .unwrap();
    let (a, b) = (&whole.main.metrics, &split.main.metrics);
    assert!(a.diverged > 0, "the test wants diverged rollouts to re-run");
    assert_eq!(a.diverged, b.diverged);
    assert!((a.dist_error.unwrap() - b.dist_error.unwrap()).abs() < 1e-9, "{:?} vs {:?}", a.dist_error, b.dist_error);
    assert_eq!(a.pd_share, b.pd_share);
    // Bitwise: recorded trajectories of diverged rollouts hold NaN after the divergence.
    assert_eq!(trajectory_bits(&whole), trajectory_bits(&split));
}

/// The host path steps two halves of every group in parallel (double buffering): the halves
/// split at a multiple of the 64-rollout workgroups, so metrics, prediction errors, learning
/// samples and recorded trajectories are those of one whole group, bit for bit.
#[test]
fn double_buffered_host_path_is_bit_identical() {
    if !gpu_available("double_buffered_host_path_is_bit_identical") {
        return;
    }
    let engine = |double: bool| {
        move |t: &TimeTerms<f64>| {
            Ok(Box::new(GpuEngine::new(t)?.with_host_model(true).with_double_buffer(double)) as Box<dyn Engine>)
        }
    };
    let mut offline = common::recorded(SystemKind::DoublePendulum, ModelKind::Weighted, 200);
    offline.control.pd = true;
    offline.control.clip = true;
    offline.output.csv_rollouts = 150; // recorded rollouts in both halves
    let mut online = offline.clone();
    online.rollouts.n = 260;
    online.rollouts.online = true;
    online.rollouts.online_batch = 130; // the second batch learns from the first's samples
    for c in [offline, online] {
        let split = run(&c, Engines::With(&engine(true)), &Silent).unwrap();
        let whole = run(&c, Engines::With(&engine(false)), &Silent).unwrap();
        assert_eq!(common::numbers(&split), common::numbers(&whole), "online {}", c.rollouts.online);
        assert_eq!(split.main.trajectories.len(), 150);
        assert_eq!(trajectory_bits(&split), trajectory_bits(&whole), "online {}", c.rollouts.online);
    }
}

/// The global linear model is evaluated in-shader (`h = c + A q` from one uploaded block) and
/// its transitions are booked from recorded trajectories: the same numbers, bit for bit, as
/// the per-step host path that queries the f32 model on the CPU, offline and online (the
/// learning samples included), with the default controller (discrete law, shadow PD whose
/// learned step uses the model's `B`, shadow clipping).
#[test]
fn global_model_on_the_device_matches_the_host_path() {
    if !gpu_available("global_model_on_the_device_matches_the_host_path") {
        return;
    }
    let engine = |host: bool| {
        move |t: &TimeTerms<f64>| Ok(Box::new(GpuEngine::new(t)?.with_host_model(host)) as Box<dyn Engine>)
    };
    let mut offline = Config::embedded();
    offline.model.kind = ModelKind::Linear;
    offline.rollouts.n = 150;
    offline.time.duration = 2.99;
    offline.output.csv_rollouts = 40;
    let mut online = offline.clone();
    online.rollouts.online = true;
    online.rollouts.online_batch = 75;
    for c in [offline, online] {
        let device = run(&c, Engines::With(&engine(false)), &Silent).unwrap();
        let host = run(&c, Engines::With(&engine(true)), &Silent).unwrap();
        let m = &device.main.metrics;
        assert!(m.pred_err_ydot.unwrap() > 0.0 && m.pd_share.unwrap() > 0.0, "{m:?}");
        // (The analytic baseline and reference differ: the host path queries the f32 analytic
        // model on the CPU, not in-shader.)
        let main = |ev: &Evaluation| {
            let mut v = common::numbers(ev);
            for key in [
                "baseline",
                "reference",
                "reproduces",
                "reproduces_reason",
                "reproduces_thesis",
                "reproduces_thesis_reason",
            ] {
                v.as_object_mut().unwrap().remove(key);
            }
            (v, serde_json::to_value(&ev.main.curve).unwrap())
        };
        assert_eq!(main(&device), main(&host), "online {}", c.rollouts.online);
        assert_eq!(device.main.trajectories.len(), 40);
        assert_eq!(trajectory_bits(&device), trajectory_bits(&host), "online {}", c.rollouts.online);
    }
}

/// The GP inverse dynamics on the GPU: the host runs the controller (the law, the shadow PD
/// backup stepped by the commanded accelerations, the torque map through the GPs) and the
/// device integrates, 130 rollouts so that both halves of the double-buffered group run.
/// States and controls within the tolerance of the other engine comparisons, metrics within
/// 0.02 of the CPU f64 engine's.
#[test]
fn gp_on_the_gpu_matches_the_cpu_engines() {
    if !gpu_available("gp_on_the_gpu_matches_the_cpu_engines") {
        return;
    }
    let mut c = common::recorded(SystemKind::Pendulum, ModelKind::Gp, 130);
    c.model.gp.restarts = 0;
    c.control.law = LawKind::Discrete;
    c.control.pd = true;
    c.control.pd_reference = promp_rollout::control::PdReference::Shadow;
    let a = run(&c, Engines::With(&cpu), &Silent).unwrap();
    let b = run(&c, Engines::With(&make(&c)), &Silent).unwrap();
    let m = run(&c, Engines::With(&cpu_f32), &Silent).unwrap();
    let (gpu_diff, f32_diff) = (worst_difference(&a, &b), worst_difference(&a, &m));
    eprintln!("gp: max state/control difference to f64: GPU {gpu_diff:e}, CPU f32 {f32_diff:e}");
    assert!(gpu_diff <= 4.0 * f32_diff + 1e-4, "GPU {gpu_diff:e} vs CPU f32 {f32_diff:e}");
    let (ma, mb) = (&a.main.metrics, &b.main.metrics);
    eprintln!(
        "gp: dist_error {:?} / {:?}, pd_share {:?} / {:?}",
        ma.dist_error, mb.dist_error, ma.pd_share, mb.pd_share
    );
    assert!((ma.dist_error.unwrap() - mb.dist_error.unwrap()).abs() <= 0.02);
    assert!((ma.pd_share.unwrap() - mb.pd_share.unwrap()).abs() <= 0.02);
    assert!(mb.pd_share.unwrap() > 0.0, "the PD backup acted");
    assert_eq!(ma.diverged, mb.diverged);
    assert_eq!(b.main.backend, "gpu-f32");
}

/// Which path each model takes: the analytic and the global linear model in-shader (the
/// global one also when prediction errors are measured and samples collected), the weighted
/// model on the host, the GP's whole controller on the host.
#[test]
fn models_take_their_paths() {
    if !gpu_available("models_take_their_paths") {
        return;
    }
    use gpu::ModelPath;
    use promp_rollout::engine::BatchRequest;
    use promp_rollout::eval::Prepared;
    use promp_rollout::metrics::Moments;
    for (kind, path) in [
        (ModelKind::Analytic, ModelPath::AnalyticInShader),
        (ModelKind::Linear, ModelPath::GlobalLinearInShader),
        (ModelKind::Weighted, ModelPath::HostModel),
        (ModelKind::Gp, ModelPath::HostController),
    ] {
        let mut c = Config::embedded();
        c.model.kind = kind;
        if kind == ModelKind::Gp {
            (c.control.clip, c.model.gp.restarts, c.model.gp.max_samples) = (false, 0, 300);
        }
        let c = c.validate().unwrap();
        let prep = Prepared::new(&c, RunData::default()).unwrap();
        let model = prep.model(&c).unwrap();
        let learned = kind != ModelKind::Analytic;
        let setup = prep.setup(&c, &prep.control, learned);
        let mut engine = GpuEngine::new(&prep.terms).unwrap();
        let req = BatchRequest { first: 0, count: 70, record_below: 3, collect_samples: learned };
        let mut moments = Moments::new(prep.terms.steps, prep.system.dof());
        let out = engine.run_batch(&setup, &model, &req, &mut moments, &|_| {}).unwrap();
        assert_eq!(engine.model_path(), Some(path), "{kind:?}");
        assert_eq!(out.trajectories.len(), 3);
        assert_eq!(out.samples.is_empty(), !learned, "{kind:?}");
    }
}

/// The pipeline cache kept on disk (src/engine/gpu/disk_cache.rs): the first process writes
/// it; a second reads it and gets the same numbers; a corrupt file is ignored (the run still
/// gives the same numbers) and rewritten whole. Needs an adapter whose backend wgpu keeps a
/// cache for (Vulkan) with `PIPELINE_CACHE`; otherwise no file is written.
#[test]
fn pipeline_cache_persists_and_never_trusts_a_corrupt_file() {
    if !gpu_available("pipeline_cache_persists_and_never_trusts_a_corrupt_file") {
        return;
    }
    let root = std::env::temp_dir().join(format!("promp-pipeline-cache-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let (cache, out_dir) = (root.join("cache"), root.join("out"));
    let run = || {
        let out = bin()
            .args(["batch-eval", "--system", "linear", "--rollouts", "64", "--json", "--backend", "gpu", "--out"])
            .arg(&out_dir)
            .env("PROMP_ROLLOUT_PIPELINE_CACHE", &cache)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let mut v = serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap();
        let o = v.as_object_mut().unwrap();
        o.retain(|k, _| !k.contains("second") && k != "config");
        v
    };
    let files = || -> Vec<std::path::PathBuf> {
        std::fs::read_dir(&cache).map(|d| d.map(|e| e.unwrap().path()).collect()).unwrap_or_default()
    };
    let first = run();
    let written = files();
    let ctx = gpu::context().unwrap();
    if wgpu::util::pipeline_cache_key(&ctx.info).is_none() {
        assert!(written.is_empty(), "no cache for {:?}", ctx.info.backend);
        return;
    }
    assert_eq!(written.len(), 1, "{written:?}");
    let bytes = std::fs::read(&written[0]).unwrap();
    assert!(bytes.starts_with(b"PRPLC001"));
    assert_eq!(run(), first, "read from the cache");
    // Corrupt the payload (or, for a header-only file, cut it): ignored, then rewritten.
    let mut bad = bytes.clone();
    if bad.len() > 72 {
        let last = bad.len() - 1;
        bad[last] ^= 0xff;
    } else {
        bad.truncate(40);
    }
    std::fs::write(&written[0], &bad).unwrap();
    assert_eq!(run(), first, "a corrupt cache changes nothing");
    let rewritten = std::fs::read(&written[0]).unwrap();
    assert!(rewritten.starts_with(b"PRPLC001") && rewritten.len() >= 72 && rewritten != bad, "rewritten whole");
    let _ = std::fs::remove_dir_all(&root);
}
