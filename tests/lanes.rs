//! The lane engine (`cpu`, four rollouts per integration) equals the scalar engine
//! (`cpu-scalar`) bit for bit: every metric, every recorded state and control, every
//! learning-curve point, on rollout counts that leave a partial block, with rollouts that
//! diverge inside a block, online learning (whose samples must arrive in rollout order), the
//! shadow rollout, a push and the prediction errors; and open loop through the engine API.

mod common;

use promp_rollout::config::{Config, ModelKind, SystemKind};
use promp_rollout::engine::{BatchRequest, CpuEngine, Engine, LaneEngine};
use promp_rollout::eval::{Engines, Evaluation, Prepared, RunData, Silent};
use promp_rollout::metrics::Moments;
use promp_rollout::model::Model;
use promp_rollout::tasks::run;

fn assert_same(c: &Config, what: &str) -> Evaluation {
    let scalar = run(c, Engines::With(&common::cpu_f64), &Silent).unwrap();
    let lanes = run(c, Engines::With(&common::cpu_lanes), &Silent).unwrap();
    let runs = |e: &Evaluation| {
        let mut v = vec![("main", e.main.clone())];
        v.extend(e.baseline.clone().map(|r| ("baseline", r)));
        v.extend(e.plain.clone().map(|r| ("plain", r)));
        v.extend(e.reference.clone().map(|r| ("reference", r)));
        v
    };
    let (a, b) = (runs(&scalar), runs(&lanes));
    assert_eq!(a.len(), b.len(), "{what}");
    // Compared through `Debug`, which prints every f64 exactly and a NaN (a diverged
    // rollout's states) equal to itself.
    let same = |x: &dyn std::fmt::Debug, y: &dyn std::fmt::Debug| format!("{x:?}") == format!("{y:?}");
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert_eq!(x.backend, "cpu-f64");
        assert_eq!(y.backend, "cpu-f64x4");
        assert!(same(&x.metrics, &y.metrics), "{what} {name}: metrics {:?} vs {:?}", x.metrics, y.metrics);
        assert!(same(&x.trajectories, &y.trajectories), "{what} {name}: trajectories");
        assert!(same(&x.curve, &y.curve), "{what} {name}: learning curve");
    }
    assert!(!scalar.main.trajectories.is_empty(), "{what}: nothing recorded");
    scalar
}

fn with(system: SystemKind, model: ModelKind, rollouts: usize) -> Config {
    let mut c = Config::embedded();
    c.system.kind = system;
    c.model.kind = model;
    c.rollouts.n = rollouts;
    c.output.csv_rollouts = rollouts;
    c
}

/// The embedded default (weighted model, shadow PD, clipping), 203 rollouts (a partial last
/// block); and online, in batches of 6 whose samples (collected per lane, appended in
/// rollout order) feed the next fits.
#[test]
fn default_and_online_weighted() {
    assert_same(&with(SystemKind::DoublePendulum, ModelKind::Weighted, 203), "default");
    let mut c = with(SystemKind::DoublePendulum, ModelKind::Weighted, 30);
    c.rollouts.online = true;
    c.rollouts.online_batch = 6;
    let e = assert_same(&c, "online");
    assert!(!e.main.curve.is_empty());
}

/// The analytic model: the shadow rollout is stepped in lanes too.
#[test]
fn analytic_shadow_quad() {
    assert_same(&with(SystemKind::QuadPendulum, ModelKind::Analytic, 37), "analytic quad");
    assert_same(&with(SystemKind::Linear, ModelKind::Analytic, 9), "analytic linear");
}

/// The weighted model without PD or clipping on the quad pendulum: some rollouts diverge,
/// at different steps within one block.
#[test]
fn diverging_rollouts_inside_a_block() {
    let mut c = with(SystemKind::QuadPendulum, ModelKind::Weighted, 30);
    // Seed 2: 25 of the 30 diverge (seed 1: all of them).
    c.seed = 2;
    c.rollouts.online = false;
    c.control.pd = false;
    c.control.clip = false;
    let e = assert_same(&c, "weighted, no PD");
    let m = &e.main.metrics;
    assert!(m.diverged > 0 && m.diverged < m.rollouts, "{} of {} diverged", m.diverged, m.rollouts);
}

/// A push the controller does not see, and the prediction errors of a learned model.
#[test]
fn push_and_prediction_errors() {
    let mut c = with(SystemKind::DoublePendulum, ModelKind::Weighted, 11);
    c.rollouts.online = false;
    c.control.push = Some(promp_rollout::config::Push { t: 1.0, torque: vec![3.0, -2.0] });
    assert_same(&c, "push");
}

/// Open-loop torques (the benchmark's integration alone), through the engine API, with
/// batches that split blocks.
#[test]
fn open_loop_through_the_engine() {
    let c = with(SystemKind::QuadPendulum, ModelKind::Analytic, 10);
    let valid = c.validate().unwrap();
    let prep = Prepared::new(&valid, RunData { demos: None, promp: None }).unwrap();
    let model = Model::Analytic(promp_rollout::model::AnalyticModel::new(prep.system.clone()));
    let mut control = prep.control.clone();
    let steps = prep.terms.steps;
    control.open_loop = Some((0..(steps - 1) * 4).map(|i| ((i % 7) as f64 - 3.0) * 4.0).collect());
    let setup = prep.setup(&valid, &control, false);
    let mut results = Vec::new();
    for (engine, splits) in [
        (Box::new(CpuEngine::<f64>::new(&prep.terms)) as Box<dyn Engine>, [10, 0]),
        (Box::new(LaneEngine::new(&prep.terms)), [3, 7]),
    ] {
        let mut engine = engine;
        let mut moments = Moments::new(steps, 4);
        let mut trajectories = Vec::new();
        let mut first = 0;
        for count in splits.into_iter().filter(|&n| n > 0) {
            let req = BatchRequest { first, count, record_below: 10, collect_samples: false };
            trajectories.extend(engine.run_batch(&setup, &model, &req, &mut moments, &|_| {}).unwrap().trajectories);
            first += count;
        }
        results.push((trajectories, moments.finish()));
    }
    assert_eq!(results[0].0.len(), 10);
    assert!(results[0].0.iter().any(|t| t.diverged), "the torques should throw some rollouts off");
    assert_eq!(format!("{:?}", results[0]), format!("{:?}", results[1]));
}
