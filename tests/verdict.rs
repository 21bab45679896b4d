//! The verdict discriminates (docs/verdict.md): under the default controller the negative
//! controls — PD only, global LR on the double and the quad pendulum, the weighted model with
//! B̂ × 0.5 — get `reproduces = false` on every seed 1–10, while the exact-model reference of
//! every system gets `reproduces = true` on at least 9 of 10. Also the push measurement.

use promp_rollout::config::{Config, ModelKind, Push, SystemKind};
use promp_rollout::eval::{Engines, Evaluation, Silent};
use promp_rollout::reproduce::Arm;
use promp_rollout::tasks;
use std::path::Path;

const SEEDS: std::ops::RangeInclusive<u64> = 1..=10;

/// `configs/<name>.toml` under the default controller (the project's arm of `reproduce`).
fn control(name: &str) -> Config {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("configs/control-{name}.toml"));
    Arm::Best.config(&Config::from_file(&path).unwrap()).unwrap().config().clone()
}

fn run(c: &Config, seed: u64) -> Evaluation {
    let mut c = c.clone();
    c.seed = seed;
    tasks::run(&c, Engines::Configured, &Silent).unwrap()
}

/// Runs a control on every seed; returns the evaluations after checking that none reproduces.
fn must_fail(name: &str) -> Vec<Evaluation> {
    let c = control(name);
    SEEDS
        .map(|seed| {
            let ev = run(&c, seed);
            let v = ev.reproduces();
            eprintln!("{name} seed {seed}: reproduces {} ({:?})", v.reproduces, v.reason);
            assert!(!v.reproduces, "negative control {name} reproduces on seed {seed}");
            assert!(v.reason.is_some());
            ev
        })
        .collect()
}

fn reference_passes(evs: &[Evaluation], what: &str) {
    let passed = evs.iter().filter(|e| e.reference_reproduces().reproduces).count();
    eprintln!("{what}: the exact-model reference reproduces on {passed}/{}", evs.len());
    assert!(passed * 10 >= evs.len() * 9, "{what}: reference reproduces on {passed}/{}", evs.len());
}

#[test]
fn pd_only_fails_and_the_double_pendulum_reference_passes() {
    let evs = must_fail("pd-only");
    // The PD backup alone carries the whole signal.
    assert!(evs.iter().all(|e| e.main.metrics.pd_share.unwrap() > 0.9));
    reference_passes(&evs, "double pendulum");
}

#[test]
fn global_linear_regression_fails_on_the_double_pendulum() {
    must_fail("linear-double");
}

#[test]
fn global_linear_regression_fails_and_the_quad_pendulum_reference_passes() {
    let evs = must_fail("linear-quad");
    reference_passes(&evs, "quad pendulum");
}

#[test]
fn a_halved_input_matrix_fails() {
    must_fail("b-half");
}

#[test]
fn the_exact_model_passes_on_the_linear_system_and_the_pendulum() {
    for system in [SystemKind::Linear, SystemKind::Pendulum] {
        let mut c = Config::embedded();
        c.system.kind = system;
        c.model.kind = ModelKind::Analytic;
        (c.control.pd, c.control.clip) = (false, false);
        let evs: Vec<Evaluation> = SEEDS.map(|s| run(&c, s)).collect();
        // The run is the reference configuration itself.
        assert!(evs.iter().all(|e| e.reference.is_none()));
        reference_passes(&evs, system.name());
    }
}

/// A push deflects the rollouts, the stiffer controller less; no push, no deflection.
#[test]
fn push_deflection_is_measured_against_the_reference() {
    let mut c = Config::embedded();
    c.rollouts.n = 40;
    c.control.push = Some(Push { t: 1.0, torque: vec![5.0, 2.0] });
    let soft = tasks::run(&c, Engines::Configured, &Silent).unwrap();
    c.control.pd_gain_scale = 3.0;
    let stiff = tasks::run(&c, Engines::Configured, &Silent).unwrap();
    let (rs, rt) = (soft.push_ratio().unwrap(), stiff.push_ratio().unwrap());
    assert!(rs > 0.0 && rt > 0.0 && rt < rs, "ratios soft {rs} stiff {rt}");
    // The reference and the unpushed run are the same with and without a push.
    let mut plain = c.clone();
    plain.control.push = None;
    let p = tasks::run(&plain, Engines::Configured, &Silent).unwrap();
    assert_eq!(p.main.metrics.dist_error, stiff.main.metrics.dist_error);
    assert!(p.main.metrics.push_deflection.is_none());
    c.control.push = Some(Push { t: 1.0, torque: vec![0.0, 0.0] });
    assert_eq!(tasks::run(&c, Engines::Configured, &Silent).unwrap().main.metrics.push_deflection, Some(0.0));
}
