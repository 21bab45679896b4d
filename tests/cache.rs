//! The process's cache of analytic runs (src/eval/cache.rs): a second run of the same
//! configuration takes its baseline and reference from it, with the same numbers and no time
//! of their own; a run that differs in any input (seed, system, engine) computes its own.
//! One test: the cache is shared by the tests of a binary.

mod common;

use promp_rollout::config::Config;
use promp_rollout::eval::{Engines, Evaluation, Silent};
use promp_rollout::tasks::run;

fn text(e: &Evaluation) -> (String, String) {
    let strip = |r: &promp_rollout::eval::Run| format!("{:?} {:?}", r.metrics, r.trajectories);
    (strip(e.baseline.as_ref().unwrap()), strip(e.reference.as_ref().unwrap()))
}

#[test]
fn analytic_runs_are_computed_once_per_input() {
    let mut c = Config::embedded();
    c.rollouts.n = 40;
    let lanes = Engines::With(&common::cpu_lanes);
    let first = run(&c, lanes, &Silent).unwrap();
    let base = first.baseline.as_ref().unwrap();
    assert!(base.wall_seconds > 0.0);
    let again = run(&c, lanes, &Silent).unwrap();
    assert_eq!(again.baseline.as_ref().unwrap().wall_seconds, 0.0, "served from the cache");
    assert_eq!(again.reference.as_ref().unwrap().wall_seconds, 0.0);
    assert!(again.main.wall_seconds > 0.0, "the model's own run is never cached");
    assert_eq!(text(&first), text(&again));
    assert_eq!(format!("{:?}", first.main.metrics), format!("{:?}", again.main.metrics));

    // A controller that differs only in what its PD and clipping would do (the thesis' PD
    // reference and clip mode, as in `reproduce`'s other arm): the same analytic runs.
    let mut other_arm = c.clone();
    other_arm.control.pd_reference = promp_rollout::control::PdReference::Thesis;
    other_arm.control.clip_mode = promp_rollout::control::ClipMode::Signal;
    let arm = run(&other_arm, lanes, &Silent).unwrap();
    assert_eq!(arm.baseline.as_ref().unwrap().wall_seconds, 0.0, "the other arm's baseline");
    assert_eq!(text(&arm), text(&first));

    // Negative controls: any other input runs anew.
    let mut seed = c.clone();
    seed.seed = 2;
    let mut gravity = c.clone();
    gravity.system.gravity = 9.8;
    for (what, other, engines) in
        [("seed", &seed, lanes), ("gravity", &gravity, lanes), ("engine", &c, Engines::With(&common::cpu_f64))]
    {
        let e = run(other, engines, &Silent).unwrap();
        assert!(e.baseline.as_ref().unwrap().wall_seconds > 0.0, "{what}: served from the cache");
        if what == "engine" {
            // The scalar engine's own run: the same numbers as the lanes' (tests/lanes.rs).
            assert_eq!(text(&e), text(&first));
        } else {
            assert_ne!(text(&e), text(&first), "{what}");
        }
    }
}
