//! Learned dynamics end to end (issue: global and weighted LR, PD backup, clipping, online).

mod common;

use promp_rollout::config::{Config, ModelKind, SystemKind};
use promp_rollout::control::{ClipMode, ControlSettings, JointGains, PdReference, TimeTerms};
use promp_rollout::engine::{BatchRequest, CpuEngine, Engine, RolloutSetup, Trajectory};
use promp_rollout::eval::{Engines, Silent, build_model, fit_promp, generate_demos};
use promp_rollout::metrics::Moments;
use promp_rollout::model::{AnalyticModel, GlobalModel, Model};
use promp_rollout::rng::Rng;
use promp_rollout::system::System;
use promp_rollout::tasks::run;

fn base(system: SystemKind, model: ModelKind) -> Config {
    common::plain(system, model, 200)
}

/// Relative Frobenius error of a block of θ = [A B c] against the truth.
fn rel(est: &[f64], truth: &[f64]) -> f64 {
    let num: f64 = est.iter().zip(truth).map(|(a, b)| (a - b).powi(2)).sum();
    let den: f64 = truth.iter().map(|b| b * b).sum();
    (num / den).sqrt()
}

#[test]
fn global_lr_recovers_the_linear_system_from_five_demonstrations() {
    // ẏ = (y_{k+1} − y_k)/dt is a forward difference: its bias is about 0.43·dt relative
    // here, so the 1e-3 claim needs demonstrations recorded at dt = 1 ms.
    let mut c = base(SystemKind::Linear, ModelKind::Linear);
    c.demos.n = 5;
    c.time.dt = 0.001;
    c.time.substeps = 2;
    let c = c.validate().unwrap();
    let system = c.system();
    let demos = generate_demos(&c);
    let model = GlobalModel::fit(2, &demos.samples(), &c.model.regression(c.time.dt)).unwrap();
    let theta = model.theta(); // 4 × 7: columns [q1 dq1 q2 dq2 | u1 u2 | 1]
    let System::Linear(lin) = system else { unreachable!() };
    let (mut a_est, mut a_true, mut b_est, mut b_true, mut c_est, mut c_true) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    for i in 0..2 {
        let row = 2 * i + 1; // q̈_i
        for j in 0..2 {
            a_est.extend([theta[(row, 2 * j)], theta[(row, 2 * j + 1)]]);
            a_true.extend([lin.aq[2 * i + j], lin.ad[2 * i + j]]);
            b_est.push(theta[(row, 4 + j)]);
            b_true.push(lin.bu[2 * i + j]);
        }
        c_est.push(theta[(row, 6)]);
        c_true.push(lin.c[i]);
    }
    let (ea, eb, ec) = (rel(&a_est, &a_true), rel(&b_est, &b_true), rel(&c_est, &c_true));
    eprintln!("global LR on linear, 5 demos at dt 1 ms: rel. error A {ea:.2e}, B {eb:.2e}, c {ec:.2e}");
    assert!(ea < 1e-3 && eb < 1e-3 && ec < 1e-3);
}

#[test]
fn global_lr_on_the_linear_system_reproduces() {
    let mut c = base(SystemKind::Linear, ModelKind::Linear);
    c.demos.n = 5;
    let ev = run(&c, Engines::Configured, &Silent).unwrap();
    let (m, b) = (&ev.main.metrics, &ev.baseline.as_ref().unwrap().metrics);
    eprintln!(
        "linear, global LR: dist_error {:?} (baseline {:?}), diverged {}",
        m.dist_error, b.dist_error, m.diverged_fraction
    );
    // Under the thesis' law the thesis' criterion (the law itself misses the calibrated test
    // even with the exact model: its baseline is 0.160 here); under the discrete law the
    // calibrated verdict.
    assert!(ev.reproduces_thesis().reproduces, "{:?}", ev.reproduces_thesis().reason);
    assert!(m.pred_err_ydot.unwrap() < 0.05, "{:?}", m.pred_err_ydot);
    let mut discrete = c.clone();
    discrete.control.law = promp_rollout::control::LawKind::Discrete;
    let ev = run(&discrete, Engines::Configured, &Silent).unwrap();
    assert_eq!(ev.reproduces().reason, None);
}

/// Runs `n` rollouts with the given controller switches and returns their trajectories.
fn trajectories(c: &Config, control: &ControlSettings, n: usize) -> Vec<Trajectory> {
    let c = c.validate().unwrap();
    let system = c.system();
    let demos = generate_demos(&c);
    let promp = fit_promp(&demos, &c.promp).unwrap();
    let terms = TimeTerms::new(&promp, demos.steps(), c.time.dt).unwrap();
    let model = Model::Analytic(AnalyticModel::new(system.clone()));
    let setup = RolloutSetup {
        system,
        terms: &terms,
        control,
        rng: Rng::new(c.seed),
        substeps: c.time.substeps,
        bounds: &vec![1e9; system.dof()],
        measure_prediction: false,
    };
    let mut engine = CpuEngine::<f64>::new(&terms);
    let mut moments = Moments::new(terms.steps, system.dof());
    let req = BatchRequest { first: 0, count: n, record_below: n, collect_samples: false };
    engine.run_batch(&setup, &model, &req, &mut moments, &|_| {}).unwrap().trajectories
}

#[test]
fn neutral_pd_and_clip_leave_the_controller_exactly_unchanged() {
    let c = base(SystemKind::DoublePendulum, ModelKind::Analytic);
    let plain = ControlSettings {
        law: c.control.law,
        pd: None,
        pd_reference: PdReference::Thesis,
        clip_mode: ClipMode::Signal,
        clip: None,
        ..ControlSettings::default()
    };
    let neutral = ControlSettings {
        law: c.control.law,
        pd: Some(JointGains::uniform(2, 0.0, 0.0)),
        pd_reference: PdReference::Thesis,
        clip_mode: ClipMode::Signal,
        clip: Some(vec![1e30; 2]),
        ..ControlSettings::default()
    };
    let active = ControlSettings {
        law: c.control.law,
        pd: Some(JointGains::uniform(2, 50.0, 5.0)),
        pd_reference: PdReference::Thesis,
        clip_mode: ClipMode::Signal,
        clip: Some(vec![1.0; 2]),
        ..ControlSettings::default()
    };
    let a = trajectories(&c, &plain, 8);
    assert_eq!(a, trajectories(&c, &neutral, 8));
    // And the switches do act when they are not neutral (this comparison can fail).
    assert_ne!(a, trajectories(&c, &active, 8));
}

#[test]
fn corrective_actions_make_five_demonstrations_enough_on_the_double_pendulum() {
    // Thesis §4.3: weighted LR alone is unreliable with 5 demonstrations; with the PD backup
    // and clipping the learned distribution is reproduced. Three seeds (= demonstration sets).
    for seed in 1..=3 {
        let mut plain = base(SystemKind::DoublePendulum, ModelKind::Weighted);
        plain.seed = seed;
        let bare = run(&plain, Engines::Configured, &Silent).unwrap();
        // Unreliable alone: more than the verdict's 2 % diverge (measured 12.5–58 %).
        assert!(bare.main.metrics.diverged_fraction > 0.02, "seed {seed}: {}", bare.main.metrics.diverged_fraction);
        let mut corrected = plain.clone();
        corrected.control.pd = true;
        corrected.control.clip = true;
        let ev = run(&corrected, Engines::Configured, &Silent).unwrap();
        let m = &ev.main.metrics;
        eprintln!(
            "double-pendulum 5 demos seed {seed}: weighted alone diverged {:.3}; +pd +clip diverged {:.3}, dist_error {:?} (baseline {:?}), pd_share {:?}, clipped {:?}",
            bare.main.metrics.diverged_fraction,
            m.diverged_fraction,
            m.dist_error,
            ev.baseline.as_ref().unwrap().metrics.dist_error,
            m.pd_share,
            m.clipped
        );
        // The thesis' claim, under the thesis' law and criterion.
        assert_eq!(ev.reproduces_thesis().reason, None, "seed {seed}");
        assert!(ev.clip_limits.as_ref().unwrap().iter().all(|l| *l > 0.0));
        assert!(m.clipped.unwrap() > 0.0 && m.pd_share.unwrap() > 0.0);
    }
}

#[test]
fn online_learning_adds_every_batch_to_the_model() {
    let mut c = base(SystemKind::DoublePendulum, ModelKind::Weighted);
    c.control.pd = true;
    c.control.clip = true;
    c.rollouts.online = true;
    c.rollouts.online_batch = 10;
    c.rollouts.n = 40;
    let ev = run(&c, Engines::Configured, &Silent).unwrap();
    let curve = &ev.main.curve;
    assert_eq!(curve.len(), 4);
    let offline_samples = c.demos.n * 300;
    assert_eq!(curve[0].model_samples, offline_samples);
    for w in curve.windows(2) {
        // Each batch adds at most 10 rollouts × 300 transitions (fewer if one diverged).
        let added = w[1].model_samples - w[0].model_samples;
        assert!(added > 0 && added <= 3000, "{added}");
    }
    // Learning from executed rollouts lowers the prediction error (thesis figure 4.6).
    let (first, last) = (curve[0].metrics.pred_err_ydot.unwrap(), curve[3].metrics.pred_err_ydot.unwrap());
    eprintln!("online pred_err_ydot: batch 0 {first:.3} → batch 3 {last:.3}");
    assert!(last < first);
}

#[test]
fn learned_models_need_enough_samples() {
    let mut c = base(SystemKind::Pendulum, ModelKind::Weighted);
    c.demos.n = 1;
    c.model.neighbours = 400;
    let c = c.validate().unwrap();
    let demos = generate_demos(&c);
    let err = build_model(&c, c.system(), &demos).err().unwrap();
    assert!(err.to_string().contains("K + 1 = 401"), "{err}");
}
