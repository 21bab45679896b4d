//! Statistical properties of whole `batch-eval` runs (fixed seeds).

mod common;

use common::{numbers, plain as config};
use promp_rollout::config::{Config, ModelKind, SystemKind};
use promp_rollout::eval::{Engines, Silent};
use promp_rollout::tasks::run;

fn in_pool<R: Send>(threads: usize, f: impl FnOnce() -> R + Send) -> R {
    rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(f)
}

#[test]
fn same_seed_gives_identical_numbers_for_any_thread_count() {
    let c = Config::embedded();
    let one = in_pool(1, || run(&c, Engines::Configured, &Silent).unwrap());
    let two = in_pool(2, || run(&c, Engines::Configured, &Silent).unwrap());
    let three = in_pool(3, || run(&c, Engines::Configured, &Silent).unwrap());
    assert_eq!(numbers(&one), numbers(&two));
    assert_eq!(numbers(&one), numbers(&three));
    assert_eq!(one.main.trajectories, two.main.trajectories);
    // A different seed changes the numbers (the comparison above can fail).
    let mut other = c.clone();
    other.seed += 1;
    assert_ne!(numbers(&one)["dist_error"], numbers(&run(&other, Engines::Configured, &Silent).unwrap())["dist_error"]);
}

#[test]
fn linear_system_with_analytic_model_reproduces() {
    let ev = run(&config(SystemKind::Linear, ModelKind::Analytic, 1000), Engines::Configured, &Silent).unwrap();
    let m = &ev.main.metrics;
    eprintln!(
        "linear analytic 1000 rollouts: dist_error {:?} max {:?} diverged {}",
        m.dist_error, m.dist_error_max, m.diverged_fraction
    );
    // docs/math.md §9 against a perfect baseline (dist_error 0): ≤ 0.15, and ≤ 2 % diverged.
    assert!(m.diverged_fraction <= 0.02);
    assert!(m.dist_error.unwrap() <= 0.15, "dist_error {:?}", m.dist_error);
}

#[test]
fn pendulum_with_analytic_model_is_measured() {
    let ev = run(&config(SystemKind::Pendulum, ModelKind::Analytic, 1000), Engines::Configured, &Silent).unwrap();
    let m = &ev.main.metrics;
    eprintln!(
        "pendulum analytic 1000 rollouts: dist_error {:?} max {:?} diverged {}",
        m.dist_error, m.dist_error_max, m.diverged_fraction
    );
    assert!(m.diverged_fraction <= 0.02);
    assert!(m.dist_error.unwrap().is_finite());
}

#[test]
fn smaller_control_step_reproduces_better() {
    // The baseline's error comes from applying a continuous-time law over a finite dt.
    let mut coarse = config(SystemKind::Pendulum, ModelKind::Analytic, 300);
    coarse.time.dt = 0.01;
    let mut fine = coarse.clone();
    fine.time.dt = 0.0025;
    fine.time.substeps = 3;
    let e_coarse = run(&coarse, Engines::Configured, &Silent).unwrap().main.metrics.dist_error.unwrap();
    let e_fine = run(&fine, Engines::Configured, &Silent).unwrap().main.metrics.dist_error.unwrap();
    eprintln!("pendulum dist_error: dt 0.01 → {e_coarse:.3}, dt 0.0025 → {e_fine:.3}");
    assert!(e_fine < 0.7 * e_coarse);
}

#[test]
fn discrete_law_removes_most_of_the_baseline_error() {
    use promp_rollout::control::LawKind;
    for system in [SystemKind::Pendulum, SystemKind::DoublePendulum] {
        let continuous = config(system, ModelKind::Analytic, 300);
        let mut discrete = continuous.clone();
        discrete.control.law = LawKind::Discrete;
        let e_c = run(&continuous, Engines::Configured, &Silent).unwrap().main.metrics.dist_error.unwrap();
        let e_d = run(&discrete, Engines::Configured, &Silent).unwrap().main.metrics.dist_error.unwrap();
        eprintln!("{system:?}: dist_error continuous {e_c:.3}, discrete {e_d:.3}");
        assert!(e_d < 0.5 * e_c, "{system:?}: {e_d} vs {e_c}");
    }
}
