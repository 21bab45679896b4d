//! Criterion benchmarks of the hot pieces (issue: throughput benchmarks).
//!
//! `cargo bench --bench hot_paths` (add `-- NAME` to filter).

use criterion::{BatchSize, BenchmarkId, Criterion, criterion_group, criterion_main};
use promp_rollout::config::{Config, ModelKind, SystemKind};
use promp_rollout::control::{Controller, law};
use promp_rollout::eval::{Engines, Prepared, RunData, Silent};
use promp_rollout::model::gp::{GpConfig, GpInverseDynamics};
use promp_rollout::model::{DynamicsModel, LocalModel, Samples, WeightedModel};
use promp_rollout::rng::Rng;
use promp_rollout::system::{Chain, Link, System, rk4};
use promp_rollout::tasks::run;
use rayon::prelude::*;
use std::hint::black_box;

fn chain(n: usize) -> System {
    System::Chain(Chain::new(vec![Link { mass: 1.0, length: 1.0, damping: 0.0 }; n], 9.81))
}

fn state(n: usize, seed: usize) -> Vec<f64> {
    (0..2 * n).map(|i| ((i * 7 + seed * 13) % 17) as f64 * 0.1 - 0.8).collect()
}

/// `ẏ = f(y, u)`: mass matrix, bias forces and the Cholesky solve, 1 to 8 links.
fn chain_dynamics(c: &mut Criterion) {
    let mut g = c.benchmark_group("chain_dynamics");
    for n in [1usize, 2, 4, 8] {
        let sys = chain(n);
        let (y, u) = (state(n, 1), vec![0.5; n]);
        let mut ydot = vec![0.0; 2 * n];
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| sys.derivative(black_box(&y), black_box(&u), &mut ydot))
        });
    }
    g.finish();
}

/// One control step (10 RK4 substeps) for a batch of 2 000 quad-pendulum states.
fn rk4_batch(c: &mut Criterion) {
    let sys = chain(4);
    let states: Vec<Vec<f64>> = (0..2000).map(|r| state(4, r)).collect();
    c.bench_function("rk4_step_batch_2000_quad", |b| {
        b.iter_batched(
            || states.clone(),
            |mut ys| ys.par_iter_mut().for_each(|y| rk4(&sys, y, &[0.5; 4], 0.01, 10)),
            BatchSize::LargeInput,
        )
    });
}

/// One weighted-regression query (K = 100) on 60 000 and 300 000 stored double-pendulum samples,
/// at states that move along a path near the data the way a rollout's queries do (the model
/// bounds a search by its thread's previous queries, so one repeated state would flatter it).
fn weighted_query(c: &mut Criterion) {
    let mut g = c.benchmark_group("weighted_query_k100");
    let cfg = Config::embedded();
    let reg = cfg.model.regression(cfg.time.dt);
    assert_eq!(reg.neighbours, 100, "the benchmark's name says K = 100");
    for stored in [60_000usize, 300_000] {
        let mut samples = Samples::with_capacity(2, stored);
        for i in 0..stored {
            let t = i as f64 * 1e-3;
            let y = [t.sin(), t.cos(), (1.3 * t).sin() * 0.5, (0.7 * t).cos()];
            samples.push(&y, &[(3.1 * t).sin(), (2.3 * t).cos()], &[y[1], -y[0], y[3], -y[2]]);
        }
        let model = WeightedModel::fit(2, &samples, &reg).expect("enough samples");
        let mut lm = LocalModel::<f64>::new(2);
        let path: Vec<[f64; 4]> = (0..1000)
            .map(|k| {
                let t = 17.0 + k as f64 * 0.01;
                [t.sin() + 0.02, t.cos(), (1.3 * t).sin() * 0.5 - 0.01, (0.7 * t).cos()]
            })
            .collect();
        let mut k = 0;
        g.bench_with_input(BenchmarkId::from_parameter(stored), &stored, |b, _| {
            b.iter(|| {
                k = (k + 1) % path.len();
                DynamicsModel::<f64>::local_model(&model, black_box(&path[k]), &mut lm)
            })
        });
    }
    g.finish();
}

/// One GP inverse-dynamics query `u = g(y, q̈)` (all D joints) conditioned on the thesis' §4.4
/// data: double pendulum 5 demonstrations (1500 samples), quad pendulum 10 (3000). The query
/// cost does not depend on the hyperparameters' values, so the search is cut to one L-BFGS
/// iteration to keep the setup short (the fit's own time: `examples/gp_fit_time.rs`).
fn gp_inverse_query(c: &mut Criterion) {
    let mut g = c.benchmark_group("gp_inverse_query");
    let cfg = GpConfig { restarts: 0, max_iters: 1, ..GpConfig::default() };
    for (links, demos) in [(2usize, 5usize), (4, 10)] {
        let sys = chain(links);
        let (via, noise) = promp_rollout::demo::preset_via_points(&sys);
        let times: Vec<f64> = (0..=300).map(|k| k as f64 * 0.01).collect();
        let spec = promp_rollout::demo::DemoSpec {
            via_points: &via,
            via_noise: &noise,
            gains: promp_rollout::demo::tracking_gains(&sys, 0.01, &via),
            feedforward: false,
            times: &times,
            dt: 0.01,
            torque_noise: vec![0.0; links],
            substeps: 10,
        };
        let samples = promp_rollout::demo::Demonstrations::generate(&sys, &spec, demos, Rng::new(1)).samples();
        let model = GpInverseDynamics::fit(links, &samples, &cfg, 1).expect("demonstrations fit");
        let s = samples.get(100);
        let qdd: Vec<f64> = (0..links).map(|i| s.ydot[2 * i + 1]).collect();
        let mut u = vec![0.0; links];
        g.bench_with_input(BenchmarkId::from_parameter(samples.len()), &links, |b, _| {
            b.iter(|| model.inverse(black_box(s.y), black_box(&qdd), &mut u))
        });
    }
    g.finish();
}

/// The per-sample law `u_MB = B⁺(μ̇ + G(y − μ) − h)` for the quad pendulum.
fn controller_law(c: &mut Criterion) {
    let mut cfg = Config::embedded();
    cfg.system.kind = SystemKind::QuadPendulum;
    cfg.model.kind = ModelKind::Analytic;
    let cfg = cfg.validate().expect("the default quad config is valid");
    let prep = Prepared::new(&cfg, RunData::default()).expect("the default quad config runs");
    let model = prep.model(&cfg).expect("the analytic model");
    let y = prep.terms.mean(100).to_vec();
    let mut lm = LocalModel::<f64>::new(4);
    DynamicsModel::<f64>::local_model(&model, &y, &mut lm);
    let step = prep.terms.step(100);
    let mut u = [0.0; 4];
    c.bench_function("controller_law_quad", |b| b.iter(|| law::model_based_signal(&step, &lm, black_box(&y), &mut u)));
    // One whole controller evaluation (analytic model query, law, PD, clipping, noise with its
    // random numbers) with the default PD backup and clipping.
    let controller = Controller::new(&prep.terms, &prep.control, Rng::new(cfg.seed), cfg.time.substeps);
    let start = controller.start(7, &y);
    c.bench_function("controller_step_quad", |b| {
        b.iter(|| {
            let mut state = start;
            controller.step(100, 7, black_box(&y), &model, &mut lm, &mut state)
        })
    });
}

/// The whole default `batch-eval` (double pendulum, weighted LR + PD + clip, 200 rollouts,
/// plus the analytic baseline).
fn default_batch_eval(c: &mut Criterion) {
    let cfg = Config::embedded();
    let mut g = c.benchmark_group("batch_eval");
    g.sample_size(10);
    g.bench_function("default", |b| b.iter(|| run(&cfg, Engines::Configured, &Silent).expect("default runs")));
    g.finish();
}

criterion_group!(
    benches,
    chain_dynamics,
    rk4_batch,
    weighted_query,
    gp_inverse_query,
    controller_law,
    default_batch_eval
);
criterion_main!(benches);
