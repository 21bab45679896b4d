//! Single-kernel equivalence of the WGSL shaders with the CPU f32 path (README, Tests and
//! tolerances), as unit tests of the library (the kernel-test entry points are not part of the
//! shipped shader).
//!
//! Each test dispatches one test entry point of `shaders/test.wgsl` (composed with the
//! engine's shader files) on random inputs, with outputs poisoned (NaN / 0xDEADBEEF) before
//! the dispatch so an unwritten element fails.
//!
//! Requirements (wgpu style): any adapter (lavapipe is enough); no optional features; limits:
//! 8 storage buffers per shader stage, 64 invocations per workgroup, 4 KiB workgroup
//! storage (all within wgpu's defaults). Without an adapter the tests print why and skip,
//! unless `PROMP_REQUIRE_GPU=1`, which makes a missing adapter fail.
//!
//! Tolerances: the RNG's u32 stream is compared bit for bit; its normals within 32 f32 ULP
//! of max(1, |z|) (`log`, `sin`, `cos` are the GPU's; lavapipe's `log` gives up to 15 ULP
//! where −2 ln u is small, WGSL itself only promises 2⁻¹¹ absolute for sin/cos). The
//! dynamics' sin/cos are the project's kernel, within 2.4e-7 of the CPU mirror's (a fused
//! multiply-add moves its last bits). RK4 steps and
//! controller outputs within 1e-5 relative to max(1, |value|) of the vector plus 4× the CPU
//! f32 controller's own difference to the f64 controller at the same inputs (the chain's
//! `B⁺ (… − h)` cancels `M(q) M(q)⁻¹ b(q)`, which random quad-pendulum states condition
//! badly), the PD signal and reference within 1e-5 relative; RK4 steps within
//! 1e-5 of max(1, |y|) plus 4× the CPU f32 mirror's own worst error against f64 over the
//! items, and the GPU's worst error against f64 within 4× the mirror's (a fused multiply-add
//! moves an ULP, amplified by the mass-matrix solve over 10 substeps: random states of
//! the 8-link chain are ill-conditioned enough that the f32 mirror itself is off by ~1e-4;
//! on 1, 2, 4 links and the linear system GPU and mirror agree to < 4e-7 relative).

use crate::config::{Config, SystemKind};
use crate::control::{ClipMode, ControlSettings, Controller, JointGains, LawKind, PdReference, TimeTerms};
use crate::engine::gpu::buffers;
use crate::engine::gpu::host::{SlotQuery, upload_local_models};
use crate::engine::gpu::path::ModelPath;
use crate::engine::gpu::{context, device::GpuContext, kernels};
use crate::eval::{fit_promp, generate_demos};
use crate::model::{AnalyticModel, GlobalModel, LocalModel, Model, WeightedModel};
use crate::rng::{Rng, Stream, TestRng, box_muller4};
use crate::system::{Chain, LinearSystem, Link, System, rk4};
use std::sync::Arc;

/// The shared GPU context, or `None` (skip) without an adapter unless `PROMP_REQUIRE_GPU=1`.
fn gpu_or_skip(test: &str) -> Option<Arc<GpuContext>> {
    match context() {
        Ok(c) => Some(c),
        Err(e) => {
            if std::env::var("PROMP_REQUIRE_GPU").as_deref() == Ok("1") {
                panic!("{test}: PROMP_REQUIRE_GPU=1 but {e}");
            }
            eprintln!("skipping {test}: {e}");
            None
        }
    }
}

fn assert_close(what: &str, gpu: &[f32], cpu: &[f32], rel: f32) {
    assert_close_plus(what, gpu, cpu, rel, 0.0);
}

/// [`assert_close`] with an absolute `floor` added to the tolerance.
fn assert_close_plus(what: &str, gpu: &[f32], cpu: &[f32], rel: f32, floor: f32) {
    assert_eq!(gpu.len(), cpu.len(), "{what}: length");
    let scale = cpu.iter().fold(1.0f32, |m, v| m.max(v.abs()));
    for (i, (g, c)) in gpu.iter().zip(cpu).enumerate() {
        assert!(g.is_finite(), "{what}[{i}]: unwritten or non-finite GPU value {g} (CPU {c})");
        assert!((g - c).abs() <= rel * scale + floor, "{what}[{i}]: GPU {g} vs CPU {c} (scale {scale}, floor {floor})");
    }
}

#[test]
fn rng_stream_is_bit_identical_to_cpu() {
    let Some(ctx) = gpu_or_skip("rng_stream_is_bit_identical_to_cpu") else { return };
    let mut lcg = TestRng::new(99);
    let mut items = Vec::new();
    for i in 0..4096u32 {
        let seed = if i % 3 == 0 { lcg.next_u32() as u64 | ((lcg.next_u32() as u64) << 32) } else { (i % 7) as u64 };
        let stream = i % 3;
        let (rollout, step, block) = match i % 4 {
            0 => (lcg.next_u32(), lcg.next_u32(), lcg.next_u32()),
            1 => (i, i % 300, i % 4),
            2 => (u32::MAX - i, 299, 3),
            _ => (0, 0, 0),
        };
        items.push([seed as u32, (seed >> 32) as u32, stream, rollout, step, block]);
    }
    let (blocks, normals) = kernels::rng_blocks(&ctx, &items).unwrap();
    let streams = [Stream::InitialState, Stream::ControlNoise, Stream::Demo];
    let mut worst_ulp = 0i64;
    for (i, it) in items.iter().enumerate() {
        let seed = it[0] as u64 | ((it[1] as u64) << 32);
        let cpu = Rng::new(seed).block(streams[it[2] as usize], it[3], it[4], it[5]);
        assert_eq!(blocks[i], cpu, "item {i} {it:?}");
        let z = box_muller4::<f32>(cpu);
        for j in 0..4 {
            let (g, c) = (normals[i][j], z[j]);
            assert!(g.is_finite(), "normal {i}/{j} unwritten");
            // ULPs measured against the larger of |c| and 1 (sin/cos near 0 are absolute).
            let ulp = (c.abs().max(1.0) * f32::EPSILON) as f64;
            let e = ((g - c).abs() as f64 / ulp).ceil() as i64;
            worst_ulp = worst_ulp.max(e);
        }
    }
    eprintln!("rng normals: worst difference {worst_ulp} ULP");
    assert!(worst_ulp <= 32, "normals differ by {worst_ulp} ULP");
}

/// The shaders' sine and cosine are the CPU mirror's kernel (`trig::sin_cos_f32`): equal but
/// for a fused multiply-add the GPU may form, and within the kernel's stated error of the
/// exact values, where WGSL's own `sin`/`cos` promise only 2⁻¹¹ on [−π, π].
#[test]
fn sin_cos_is_the_cpu_kernel() {
    let Some(ctx) = gpu_or_skip("sin_cos_is_the_cpu_kernel") else { return };
    let mut lcg = TestRng::new(5);
    let mut x: Vec<f32> = (0..65_536).map(|i| (lcg.range(-1.0, 1.0) * [4.0, 30.0, 4000.0][i % 3]) as f32).collect();
    x.extend([0.0, -0.0, std::f32::consts::FRAC_PI_2, -std::f32::consts::PI, 5e3, -1e6, 3e38]);
    let gpu = kernels::sin_cos(&ctx, &x).unwrap();
    let (mut same, mut inside, mut to_cpu, mut to_exact) = (0usize, 0usize, 0.0f64, 0.0f64);
    for (&xi, &(s, c)) in x.iter().zip(&gpu) {
        let (s1, c1) = crate::trig::sin_cos_f32(xi);
        assert!(s.abs() <= 1.0 && c.abs() <= 1.0, "x = {xi}: GPU ({s}, {c}) unwritten or unbounded");
        // Beyond the limit both are only bounded (the remainders differ).
        if xi.abs() <= crate::trig::REDUCE_LIMIT_F32 {
            inside += 1;
            same += usize::from(s == s1 && c == c1);
            to_cpu = to_cpu.max((s - s1).abs().max((c - c1).abs()) as f64);
            let x64 = xi as f64;
            to_exact = to_exact.max((s as f64 - x64.sin()).abs().max((c as f64 - x64.cos()).abs()));
        }
    }
    eprintln!("sin_cos: {same}/{inside} bit-identical to the CPU kernel, worst {to_cpu:e}; vs exact {to_exact:e}");
    // Two f32 ULPs of 1: a fused multiply-add in the polynomial moves the last bit or two.
    assert!(to_cpu <= 2.4e-7, "GPU vs CPU kernel {to_cpu:e}");
    assert!(to_exact <= 2.4e-7, "GPU vs exact {to_exact:e}");
}

fn systems() -> Vec<(&'static str, System)> {
    let rods = |n: usize, m: f64, l: f64, damping: f64| vec![Link { mass: m, length: l, damping }; n];
    vec![
        ("linear", System::Linear(LinearSystem::preset())),
        ("chain1", System::Chain(Chain::new(rods(1, 0.2, 0.5, 0.0), 9.81))),
        ("chain2", System::Chain(Chain::new(rods(2, 1.0, 1.0, 0.1), 9.81))),
        ("chain4", System::Chain(Chain::new(rods(4, 1.0, 1.0, 0.0), 9.81))),
        (
            "chain8",
            System::Chain(Chain::new(
                (0..8)
                    .map(|i| Link { mass: 0.5 + 0.1 * i as f64, length: 0.3 + 0.05 * i as f64, damping: 0.05 })
                    .collect(),
                9.81,
            )),
        ),
        ("panda", robot(include_str!("../../../../robots/panda/panda.urdf"))),
        ("ur5", robot(include_str!("../../../../robots/ur5/ur5.urdf"))),
    ]
}

/// A vendored URDF robot.
fn robot(urdf: &str) -> System {
    System::RigidBody(crate::system::urdf::parse(urdf, 9.81).expect("a vendored robot"))
}

/// Per-time terms of a small ProMP of `system` (from the embedded default's demos), and a
/// model of each path the device runs a controller on: the analytic model in-shader, the
/// global linear model in-shader (learned from the demos) and the weighted model on the host
/// path (learned from the demos; the path of every learned forward model).
fn terms_of(kind: SystemKind) -> (System, TimeTerms<f64>, Vec<(ModelPath, Model)>) {
    let mut c = Config::embedded();
    c.system.kind = kind;
    c.time.duration = 0.5;
    c.model.neighbours = 200;
    let c = c.validate().unwrap();
    let demos = generate_demos(&c);
    let promp = fit_promp(&demos, &c.promp).unwrap();
    let t = TimeTerms::new(&promp, demos.times.len(), c.time.dt).unwrap();
    let system = c.system().clone();
    let (dof, samples, reg) = (system.dof(), demos.samples(), c.model.regression(c.time.dt));
    let models = vec![
        (ModelPath::AnalyticInShader, Model::Analytic(AnalyticModel::new(system.clone()))),
        (ModelPath::GlobalLinearInShader, Model::Global(GlobalModel::fit(dof, &samples, &reg).unwrap())),
        (ModelPath::HostModel, Model::Weighted(WeightedModel::fit(dof, &samples, &reg).unwrap())),
    ];
    (system, t, models)
}

#[test]
fn rk4_step_matches_cpu_f32() {
    let Some(ctx) = gpu_or_skip("rk4_step_matches_cpu_f32") else { return };
    let (_, terms, _) = terms_of(SystemKind::Linear);
    let control = ControlSettings { law: LawKind::Continuous, ..ControlSettings::default() };
    let mut lcg = TestRng::new(7);
    for (name, system) in systems() {
        let (n, d) = (system.state_dim(), system.dof());
        // dt of the terms (0.01 s) in 10 substeps, the defaults.
        let s =
            kernels::KernelSetup { system: &system, terms: &terms, control: &control, rng: Rng::new(1), substeps: 10 };
        let items: Vec<(Vec<f32>, Vec<f32>)> = (0..200)
            .map(|_| {
                let y = (0..n).map(|i| (if i % 2 == 0 { 1.5 } else { 3.0 } * lcg.range(-1.0, 1.0)) as f32).collect();
                let u = (0..d).map(|_| (5.0 * lcg.range(-1.0, 1.0)) as f32).collect();
                (y, u)
            })
            .collect();
        let gpu = kernels::rk4_steps(&ctx, &s, &items).unwrap();
        let cpu: Vec<(Vec<f32>, Vec<f64>)> = items
            .iter()
            .map(|(y0, u)| {
                let mut y = y0.clone();
                rk4(&system, &mut y, u, terms.dt, 10);
                let mut y64: Vec<f64> = y0.iter().map(|&v| v as f64).collect();
                let u64: Vec<f64> = u.iter().map(|&v| v as f64).collect();
                rk4(&system, &mut y64, &u64, terms.dt, 10);
                (y, y64)
            })
            .collect();
        // The CPU f32 mirror's own worst error against f64 measures the conditioning.
        let (mut f32_err, mut gpu_err) = (0.0f64, 0.0f64);
        for (i, (y, y64)) in cpu.iter().enumerate() {
            for j in 0..n {
                f32_err = f32_err.max((y[j] as f64 - y64[j]).abs());
                gpu_err = gpu_err.max((gpu[i][j] as f64 - y64[j]).abs());
            }
        }
        let mut worst = 0.0f64;
        for (i, (y, y64)) in cpu.iter().enumerate() {
            let scale = y.iter().fold(1.0f32, |m, v| m.max(v.abs())) as f64;
            for j in 0..n {
                let (g, c) = (gpu[i][j] as f64, y[j] as f64);
                assert!(g.is_finite(), "{name} item {i}[{j}]: unwritten or non-finite GPU value");
                let tol = 1e-5 * scale + 4.0 * f32_err;
                assert!((g - c).abs() <= tol, "{name} item {i}[{j}]: GPU {g} vs CPU f32 {c} (f64 {})", y64[j]);
                worst = worst.max((g - c).abs() / scale);
            }
        }
        eprintln!("rk4 {name}: GPU vs CPU f32 {worst:e} relative; vs f64: GPU {gpu_err:e}, CPU f32 {f32_err:e}");
        assert!(gpu_err <= 4.0 * f32_err + 1e-6, "{name}: GPU error {gpu_err:e} vs CPU f32 error {f32_err:e}");
    }
}

/// The device's controller against the CPU f32 controller on every model path it runs one
/// on (the host-controller path of inverse models runs [`Controller::step`] itself on the
/// host), every law × PD reference × clip mode, four systems.
#[test]
fn controller_matches_cpu_f32() {
    let Some(ctx) = gpu_or_skip("controller_matches_cpu_f32") else { return };
    let mut lcg = TestRng::new(3);
    for kind in [SystemKind::Linear, SystemKind::DoublePendulum, SystemKind::QuadPendulum, SystemKind::Panda] {
        let (system, terms, models) = terms_of(kind);
        for (path, model) in &models {
            for &case in &control_cases() {
                let s = CaseSetup { kind, system: &system, terms: &terms, path: *path, model, case };
                check_controller(&ctx, &s, &mut lcg);
            }
        }
    }
}

/// Every law × PD reference the GPU runs, and with the shadow reference both clip modes (the
/// other references clip the signal whatever the mode).
fn control_cases() -> Vec<(LawKind, PdReference, ClipMode)> {
    let mut cases = Vec::new();
    for &law in LawKind::ALL {
        for &pd_reference in PdReference::ALL {
            cases.push((law, pd_reference, ClipMode::Signal));
            if pd_reference == PdReference::Shadow {
                cases.push((law, pd_reference, ClipMode::Shadow));
            }
        }
    }
    cases
}

/// One case of [`controller_matches_cpu_f32`].
struct CaseSetup<'a> {
    kind: SystemKind,
    system: &'a System,
    terms: &'a TimeTerms<f64>,
    path: ModelPath,
    model: &'a Model,
    case: (LawKind, PdReference, ClipMode),
}

/// The `model` buffer of a case, as the engine fills it for its path.
fn model_data(s: &CaseSetup, controller: &Controller<f32>, items: &[kernels::ControlItem]) -> Vec<f32> {
    match s.path {
        ModelPath::AnalyticInShader => Vec::new(),
        ModelPath::GlobalLinearInShader => match s.model {
            Model::Global(m) => m.device_block(),
            _ => unreachable!("the global linear path runs the global model"),
        },
        ModelPath::HostModel => {
            let d = s.system.dof();
            let shadow = controller.has_shadow();
            let ms = buffers::model_stride(2 * d, d, shadow);
            let mut data = vec![0f32; ms * items.len()];
            let mut local = LocalModel::<f32>::new(d);
            for (it, up) in items.iter().zip(data.chunks_exact_mut(ms)) {
                let at = SlotQuery {
                    k: it.k as usize,
                    y: &it.y,
                    shadow: shadow.then_some(&it.state.shadow[..2 * d]),
                    state: &it.state,
                };
                upload_local_models(controller, s.model, &at, up, &mut local);
            }
            data
        }
        ModelPath::HostController => unreachable!("no device controller"),
    }
}

fn check_controller(ctx: &GpuContext, s: &CaseSetup, lcg: &mut TestRng) {
    let (system, terms, model) = (s.system, s.terms, s.model);
    let (law_kind, pd_reference, clip_mode) = s.case;
    let (n, d) = (system.state_dim(), system.dof());
    let t32: TimeTerms<f32> = terms.cast();
    let control = ControlSettings {
        law: law_kind,
        pd: Some(JointGains {
            q: (0..d).map(|i| 20.0 + 5.0 * i as f64).collect(),
            qd: (0..d).map(|i| 3.0 - 0.5 * i as f64).collect(),
        }),
        pd_reference,
        clip_mode,
        clip: Some(vec![40.0; d]),
        excitation: Some((0..d).map(|i| 0.5 + 0.1 * i as f64).collect()),
        ..ControlSettings::default()
    };
    let rng = Rng::new(11);
    let ks = kernels::KernelSetup { system, terms, control: &control, rng, substeps: 10 };
    let controller = Controller::new(&t32, &control, rng, 10);
    let controller64 = Controller::new(terms, &control, rng, 10);
    let items: Vec<kernels::ControlItem> = (0..256)
        .map(|i| {
            let k = (i * 7 % (terms.steps - 1)) as u32;
            let mu = t32.mean(k as usize);
            let y: Vec<f32> = (0..n).map(|j| mu[j] + (0.2 * lcg.range(-1.0, 1.0)) as f32).collect();
            let mut state = controller.start(i as u32 * 13, &y);
            for (r, m) in state.pd_reference.iter_mut().zip(mu) {
                *r = m + (0.1 * lcg.range(-1.0, 1.0)) as f32;
            }
            // A shadow off the rollout (one on it would follow it, not step).
            for (r, m) in state.shadow.iter_mut().zip(mu) {
                *r = m + (0.1 * lcg.range(-1.0, 1.0)) as f32;
            }
            for p in &mut state.prev_clipped[..d] {
                *p = (10.0 * lcg.range(-1.0, 1.0)) as f32;
            }
            // A plan near the mean (the law aims about it, the PD may pull towards it).
            let next = t32.mean((k as usize + 1).min(terms.steps - 1));
            for j in 0..n {
                state.plan.now[j] = mu[j] + (0.1 * lcg.range(-1.0, 1.0)) as f32;
                state.plan.next[j] = next[j] + (0.1 * lcg.range(-1.0, 1.0)) as f32;
            }
            kernels::ControlItem { k, rollout: i as u32 * 13, y, state }
        })
        .collect();
    let data = model_data(s, &controller, &items);
    let gpu = kernels::control(ctx, &ks, &kernels::ControlModel { path: s.path, data: &data }, &items).unwrap();
    for (i, it) in items.iter().enumerate() {
        // The CPU f32 controller, the Rust mirror of the shader's `control()`.
        let mut local = LocalModel::<f32>::new(d);
        let mut state = it.state;
        let (cpu, _) = controller.step(it.k as usize, it.rollout, &it.y, model, &mut local, &mut state);
        // The same inputs through the f64 controller: how far f32 rounding alone moves the
        // signals here (the chain's B⁺ (… − h) cancels M(q) M(q)⁻¹ b(q), badly conditioned on
        // the quad pendulum).
        let y64: Vec<f64> = it.y.iter().map(|&v| v as f64).collect();
        let mut state64 = controller64.start(it.rollout, &y64);
        let widen = |dst: &mut [f64], src: &[f32]| dst.iter_mut().zip(src).for_each(|(a, &b)| *a = b as f64);
        widen(&mut state64.pd_reference, &it.state.pd_reference);
        widen(&mut state64.prev_clipped, &it.state.prev_clipped);
        widen(&mut state64.plan.now, &it.state.plan.now);
        widen(&mut state64.plan.next, &it.state.plan.next);
        widen(&mut state64.shadow, &it.state.shadow);
        let mut local64 = LocalModel::<f64>::new(d);
        let (cpu64, _) = controller64.step(it.k as usize, it.rollout, &y64, model, &mut local64, &mut state64);
        let f32_error = (0..d)
            .flat_map(|j| {
                [(cpu.u[j], cpu64.u[j]), (cpu.u_mb[j], cpu64.u_mb[j]), (cpu.u_clipped[j], cpu64.u_clipped[j])]
            })
            .fold(0.0f64, |m, (a, b)| m.max((a as f64 - b).abs()));
        let floor = 4.0 * f32_error as f32;
        let what = format!("{:?} {:?} {law_kind:?} {pd_reference:?} {clip_mode:?} item {i}", s.kind, s.path);
        // The discrete and plan laws form (y* − y)/dt: one f32 rounding of |y| ≈ 1 is amplified
        // by 1/dt = 100 and by |B⁺| (up to ~20 on the quad pendulum), so their stated bound is
        // 20 × the continuous law's 1e-5.
        let rel = if law_kind == LawKind::Continuous { 1e-5 } else { 2e-4 };
        let (g, sg) = (&gpu[i].signals, &gpu[i].state);
        assert_close_plus(&format!("{what} u_mb"), &g.u_mb[..d], &cpu.u_mb[..d], rel, floor);
        assert_close_plus(&format!("{what} u_clipped"), &g.u_clipped[..d], &cpu.u_clipped[..d], rel, floor);
        assert_close(&format!("{what} u_pd"), &g.u_pd[..d], &cpu.u_pd[..d], 1e-5);
        assert_close_plus(&format!("{what} u"), &g.u[..d], &cpu.u[..d], rel, floor);
        assert_close(&format!("{what} pd_reference"), &sg.pd_reference[..n], &state.pd_reference[..n], 1e-5);
        // The shadow's step under its own signal (1e-5 as the rk4 kernel test).
        let shadow_floor =
            4.0 * (0..n).fold(0.0f64, |m, j| m.max((state.shadow[j] as f64 - state64.shadow[j]).abs())) as f32;
        assert_close_plus(&format!("{what} shadow"), &sg.shadow[..n], &state.shadow[..n], 1e-5, shadow_floor);
        assert_close_plus(&format!("{what} prev_clipped"), &sg.prev_clipped[..d], &state.prev_clipped[..d], rel, floor);
    }
}
