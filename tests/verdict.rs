//! The verdict discriminates (docs/verdict.md): under the default controller the nine negative
//! controls — PD only, global LR on the double and the quad pendulum, the weighted model with
//! B̂ × 0.5 and × 2, with K = 8 and K = 1400 neighbours, learned from noise-free
//! demonstrations, learned on another robot — get `reproduces = false` on every seed 1–15,
//! while the exact-model reference of every system gets `reproduces = true` on at least 9 of
//! 10. Under the plan law the exact model also passes the correlation test, which the
//! discrete law fails on the pendulum. Also the push measurement.

use promp_rollout::config::{Config, ModelKind, Push, SystemKind};
use promp_rollout::control::LawKind;
use promp_rollout::eval::{Engines, Evaluation, Silent};
use promp_rollout::reproduce::Arm;
use promp_rollout::tasks;
use std::path::Path;

/// The controls' seeds (the thresholds were chosen on 1–5, docs/verdict.md).
const SEEDS: std::ops::RangeInclusive<u64> = 1..=15;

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
fn a_halved_or_doubled_input_matrix_fails() {
    must_fail("b-half");
    let evs = must_fail("b-double");
    // Caught by the model's accuracy: its B̂ is twice the system's.
    assert!(evs.iter().all(|e| e.model_accurate().is_some_and(|v| !v.reproduces)));
}

#[test]
fn too_few_or_too_many_neighbours_fail() {
    must_fail("neighbours-8");
    // Close to global linear regression: the PD stabilises it, its B̂ gives it away.
    let evs = must_fail("neighbours-1400");
    assert!(evs.iter().all(|e| e.model_accurate().is_some_and(|v| !v.reproduces)));
}

#[test]
fn noise_free_demonstrations_fail() {
    let evs = must_fail("noise-free");
    assert!(evs.iter().all(|e| e.model_accurate().is_some_and(|v| !v.reproduces)));
}

#[test]
fn a_model_of_another_robot_fails() {
    let evs = must_fail("wrong-robot");
    // The ProMP is the true robot's: the model alone is wrong.
    assert!(evs.iter().all(|e| e.main.metrics.pred_err_b.unwrap() > 0.2));
}

#[test]
fn the_exact_model_passes_on_the_linear_system_and_the_pendulum() {
    for system in [SystemKind::Linear, SystemKind::Pendulum] {
        let mut c = Config::embedded();
        c.system.kind = system;
        c.model.kind = ModelKind::Analytic;
        c.control.law = LawKind::Discrete;
        (c.control.pd, c.control.clip) = (false, false);
        let evs: Vec<Evaluation> = (1..=10).map(|s| run(&c, s)).collect();
        // The run is the reference configuration itself.
        assert!(evs.iter().all(|e| e.reference.is_none()));
        reference_passes(&evs, system.name());
    }
}

/// The correlation test has power: the discrete law, Markov in the state, fails it on the
/// pendulum on every seed; the plan law, with each rollout's own ProMP sample, passes it and
/// with it `reproduces` on at least 9 of 10 (seeds 6–15, which the verdict was not tuned on).
#[test]
fn the_plan_law_reproduces_the_correlation_across_time_and_the_discrete_law_does_not() {
    let mut c = Config::embedded();
    c.system.kind = SystemKind::Pendulum;
    c.model.kind = ModelKind::Analytic;
    (c.control.pd, c.control.clip) = (false, false);
    let seeds = 6..=15;
    c.control.law = LawKind::Plan;
    let plan: Vec<Evaluation> = seeds.clone().map(|s| run(&c, s)).collect();
    let passed = plan.iter().filter(|e| e.reproduces().reproduces).count();
    eprintln!("pendulum, exact model, plan law: reproduces (corr included) on {passed}/10");
    assert!(passed >= 9, "plan law reproduces on {passed}/10");
    // Its reference is the discrete law on the same seed and initial states.
    for e in &plan {
        let reference = e.reference_metrics();
        assert!(reference.corr_p_value.unwrap() < 0.01, "discrete law passes corr: {:?}", reference.corr_p_value);
    }
    // Without the correlation test the discrete law passes; with it, it would not.
    c.control.law = LawKind::Discrete;
    for seed in seeds {
        let e = run(&c, seed);
        let m = &e.main.metrics;
        assert!(m.corr_p_value.unwrap() < 0.01);
        let v = promp_rollout::metrics::verdict(m, &c.verdict, true);
        assert!(!v.reproduces && v.reason.unwrap().starts_with("corr_error"));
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
