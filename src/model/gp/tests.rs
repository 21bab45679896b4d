//! Inverse dynamics of the pendulum, errors, determinism and the online policy.

use super::inverse::offer;
use super::*;
use crate::demo::{DemoSpec, Demonstrations, preset_via_points, tracking_gains};
use crate::model::{DynamicsModel, LocalModel, Model, ModelError, Samples, Signal};
use crate::rng::{PhiloxRng, Rng, TestRng};
use crate::system::{Chain, System};

/// `n` demonstrations of the `pendulum` preset (3 s at dt = 10 ms, 300 samples each), seed `seed`.
fn pendulum_demos(n: usize, seed: u64) -> (Chain, Samples) {
    let chain = Chain::pendulum(9.81);
    let system = System::Chain(chain.clone());
    let (via, noise) = preset_via_points(&system);
    let times: Vec<f64> = (0..=300).map(|k| k as f64 * 0.01).collect();
    let spec = DemoSpec {
        via_points: &via,
        via_noise: &noise,
        gains: tracking_gains(&system, 0.01, &via),
        feedforward: false,
        times: &times,
        dt: 0.01,
        torque_noise: vec![0.0; 1],
        substeps: 10,
    };
    (chain, Demonstrations::generate(&system, &spec, n, Rng::new(seed)).samples())
}

/// Random states of the pendulum with their exact inverse dynamics: `ẏ = [q̇, q̈]` with `q̈`
/// the instantaneous acceleration that `u = M(q) q̈ + b(q, q̇)` produces.
fn exact_samples(n: usize, rng: &mut TestRng) -> (Chain, Samples) {
    let chain = Chain::pendulum(9.81);
    let mut s = Samples::new(1);
    for _ in 0..n {
        let y = [rng.range(-1.5, 1.5), rng.range(-4.0, 4.0)];
        let qdd = rng.range(-30.0, 30.0);
        let t = chain.terms(&y);
        s.push(&y, &[t.mass[0][0] * qdd + t.bias[0]], &[y[1], qdd]);
    }
    (chain, s)
}

/// Relative RMS error `‖u_gp − u‖ / ‖u‖` over held-out samples, against `u(y, q̈)`.
fn relative_rms(model: &GpInverseDynamics, held_out: &Samples, truth: impl Fn(&[f64], f64, f64) -> f64) -> f64 {
    let (mut err, mut norm, mut u) = (0.0, 0.0, [0.0]);
    for s in held_out.iter() {
        model.inverse(s.y, &[s.ydot[1]], &mut u);
        let t = truth(s.y, s.ydot[1], s.u[0]);
        err += (u[0] - t) * (u[0] - t);
        norm += t * t;
    }
    (err / norm).sqrt()
}

/// Learned from five demonstrations (1500 samples), the GP predicts held-out demonstrations
/// (another seed) within 1% of `u`, both of the applied signal (the map the samples define:
/// which held `u` gives this step-average `q̈`) and of the analytic `M(q) q̈ + b(q, q̇)` at the
/// same `q̈`, which differs from it by the O(dt) change of `q̈` over the step.
#[test]
fn pendulum_demos_give_the_inverse_dynamics() {
    let (chain, train) = pendulum_demos(5, 1);
    let (_, held_out) = pendulum_demos(3, 77);
    let model = GpInverseDynamics::fit(1, &train, &GpConfig::default(), 5).unwrap();
    assert_eq!((model.sample_count(), model.samples_seen()), (1500, 1500));
    let applied = relative_rms(&model, &held_out, |_, _, u| u);
    let analytic = relative_rms(&model, &held_out, |y, qdd, _| {
        let t = chain.terms(y);
        t.mass[0][0] * qdd + t.bias[0]
    });
    let fit = &model.hyper_fits()[0];
    eprintln!("demos: rel. rms vs applied u {applied:.2e}, vs analytic {analytic:.2e}; {fit:?}");
    assert!(applied < 0.01 && analytic < 0.01, "applied {applied}, analytic {analytic}");
}

/// With exact inverse dynamics on random states (instantaneous `q̈`), held-out random states
/// are predicted within 1%: the GP learns `M(q) q̈ + b(q, q̇)` itself, not only near the demos.
#[test]
fn random_states_give_the_exact_inverse_dynamics() {
    let mut rng = TestRng::new(4);
    let (chain, train) = exact_samples(750, &mut rng);
    let (_, held_out) = exact_samples(300, &mut rng);
    let model = GpInverseDynamics::fit(1, &train, &GpConfig::default(), 1).unwrap();
    let err = relative_rms(&model, &held_out, |y, qdd, _| {
        let t = chain.terms(y);
        t.mass[0][0] * qdd + t.bias[0]
    });
    eprintln!("random states: rel. rms {err:.2e}; {:?}", model.hyper_fits()[0]);
    assert!(err < 0.01, "relative rms {err}");
    // The latent sd is small where the data is dense.
    let (mut u, mut var) = ([0.0], [0.0]);
    model.inverse_with_variance(&[0.1, 0.2], &[1.0], &mut u, &mut var);
    assert!(var[0] >= 0.0 && var[0].sqrt() < 0.01 * u[0].abs().max(0.1));
}

#[test]
fn bad_data_gives_typed_errors() {
    let mut rng = TestRng::new(1);
    let (_, mut s) = exact_samples(20, &mut rng);
    let cfg = GpConfig::default();
    s.get_mut(7).2[1] = f64::NAN;
    assert_eq!(GpInverseDynamics::fit(1, &s, &cfg, 0).unwrap_err(), ModelError::NonFiniteSample { index: 7 });
    let (_, few) = exact_samples(4, &mut rng);
    let err = GpInverseDynamics::fit(1, &few, &cfg, 0).unwrap_err();
    assert_eq!(err, ModelError::Gp(GpError::TooFewSamples { needed: 5, have: 4 }));
    assert!(err.to_string().contains("at least 5 samples"));
    assert_eq!(
        GpInverseDynamics::fit(2, &few, &cfg, 0).unwrap_err(),
        ModelError::DimensionMismatch { got: 1, expected: 2 }
    );
    assert!(matches!(GpInverseDynamics::fit(9, &few, &cfg, 0), Err(ModelError::UnsupportedDof { dof: 9, .. })));
    let bad = GpConfig { max_samples: 0, ..GpConfig::default() };
    let expected = GpError::InvalidConfig { field: "max_samples", reason: "must be at least 1" };
    assert_eq!(GpInverseDynamics::fit(1, &few, &bad, 0).unwrap_err(), ModelError::Gp(expected));
    let mut bad = GpConfig::default();
    bad.bounds.noise_sd = [1.0, 0.1];
    assert!(matches!(bad.validate(), Err(GpError::InvalidConfig { field: "bounds.noise_sd", .. })));
    // The generic regression: lengths and non-finite targets.
    let (x, y) = (vec![0.0; 12], vec![1.0, 2.0, f64::INFINITY, 0.0, 0.0, 0.0]);
    assert_eq!(super::regression::check_data(&x, &y, 2), Err(GpError::NonFiniteSample { index: 2 }));
    assert_eq!(super::regression::check_data(&x[..11], &y, 2), Err(GpError::InputLength { expected: 12, got: 11 }));
    // Identical inputs with (almost) no noise: C = σ_f² 11ᵀ is singular.
    let std = Standardisation::of(&x, &[0.0; 6], 2);
    let hyper = GpHyper { length_scales: vec![1.0; 2], signal_sd: 1.0, noise_sd: 1e-200 };
    let err = GpRegression::condition(&x, &[0.0; 6], 2, std, hyper).unwrap_err();
    assert!(matches!(err, GpError::NotPositiveDefinite { .. }), "{err:?}");
}

#[test]
fn the_config_is_a_strict_toml_table() {
    let cfg: GpConfig = toml::from_str("max_samples = 500\n[bounds]\nnoise_sd = [1e-4, 1.0]\n").unwrap();
    assert_eq!(cfg.max_samples, 500);
    assert_eq!(cfg.bounds.noise_sd, [1e-4, 1.0]);
    assert_eq!((cfg.subset_per_dim, cfg.bounds.length_scale), (250, HyperBounds::default().length_scale));
    assert!(toml::from_str::<GpConfig>("max_sample = 500\n").is_err());
    assert!(toml::from_str::<GpConfig>("[bounds]\nnoise = [1e-4, 1.0]\n").is_err());
    assert_eq!(toml::from_str::<GpConfig>("").unwrap(), GpConfig::default());
}

/// Same seed, same model bit for bit; the subset, reservoir and starts depend on the seed.
#[test]
fn fits_are_deterministic() {
    let mut rng = TestRng::new(8);
    let (_, s) = exact_samples(120, &mut rng);
    let cfg = GpConfig { subset_per_dim: 20, max_samples: 100, restarts: 1, ..GpConfig::default() };
    let fit = |seed| GpInverseDynamics::fit(1, &s, &cfg, seed).unwrap();
    let (a, b, c) = (fit(3), fit(3), fit(4));
    let query = |m: &GpInverseDynamics| {
        let mut u = [0.0];
        m.inverse(&[0.3, -1.0], &[2.0], &mut u);
        u[0]
    };
    assert_eq!(query(&a).to_bits(), query(&b).to_bits());
    assert_eq!(a.hyper_fits(), b.hyper_fits());
    assert_ne!(query(&a).to_bits(), query(&c).to_bits());
    assert_eq!(a.sample_count(), 100);
}

/// Extensions keep at most `max_samples`, count what they were offered, re-search every
/// `reoptimise_every`-th time, and leave the model unchanged on error.
#[test]
fn extensions_follow_the_online_policy() {
    let mut rng = TestRng::new(5);
    let (_, first) = exact_samples(40, &mut rng);
    let cfg = GpConfig { max_samples: 60, reoptimise_every: 2, restarts: 0, ..GpConfig::default() };
    let mut m = GpInverseDynamics::fit(1, &first, &cfg, 2).unwrap();
    let hyper0 = m.joint(0).hyper().clone();
    let (_, more) = exact_samples(40, &mut rng);
    m.extend(&more).unwrap();
    assert_eq!((m.sample_count(), m.samples_seen()), (60, 80));
    assert_eq!(m.joint(0).hyper(), &hyper0, "the first extension only re-conditions");
    assert_eq!(m.joint(0).len(), 60);
    let mut bad = more.clone();
    bad.get_mut(3).0[0] = f64::NAN;
    let before = m.clone();
    assert_eq!(m.extend(&bad).unwrap_err(), ModelError::NonFiniteSample { index: 3 });
    assert_eq!((m.samples_seen(), m.joint(0).hyper()), (80, &hyper0));
    assert_eq!(m.joint(0).log_marginal_likelihood(), before.joint(0).log_marginal_likelihood());
    m.extend(&Samples::new(1)).unwrap();
    assert_eq!(m.samples_seen(), 80);
    m.extend(&more).unwrap();
    assert_ne!(m.joint(0).hyper(), &hyper0, "the second extension re-searches");
    assert_eq!((m.sample_count(), m.samples_seen()), (60, 120));
    m.reoptimise().unwrap();
    assert_eq!(m.hyper_fits().len(), 1);
}

/// The reservoir is a uniform sample of everything offered: of 2000 samples offered in 20
/// batches to a reservoir of 200, each half of the stream keeps ~100 (sd ~6.3).
#[test]
fn the_reservoir_is_uniform() {
    let (mut xs, mut us, mut seen, mut rng) = (Vec::new(), Vec::new(), 0, PhiloxRng::new(1));
    for batch in 0..20 {
        let mut s = Samples::new(1);
        for k in 0..100 {
            let t = (batch * 100 + k) as f64;
            s.push(&[t, 0.0], &[t], &[0.0, 0.0]);
        }
        offer(1, 200, &s, &mut xs, &mut us, &mut seen, &mut rng);
    }
    assert_eq!((us.len(), seen), (200, 2000));
    let early = us.iter().filter(|&&u| u < 1000.0).count();
    assert!((early as f64 - 100.0).abs() < 25.0, "{early} of the first half kept");
    // The inputs follow their targets: x = [y; q̈] with y[0] = u here.
    assert!(xs.chunks_exact(3).zip(&us).all(|(x, u)| x[0] == *u));
}

/// Through the model dispatch, the GP's signal is an acceleration (a forward model's the
/// torque), and a non-finite state or one of the wrong length gives the all-zero local model.
#[test]
fn the_dispatch_guards_the_state_and_names_the_signal() {
    let (_, samples) = exact_samples(40, &mut TestRng::new(8));
    let cfg = GpConfig { restarts: 0, ..GpConfig::default() };
    let model = Model::Gp(GpInverseDynamics::fit(1, &samples, &cfg, 2).unwrap());
    assert_eq!((model.signal(), DynamicsModel::<f32>::signal(&model)), (Signal::Acceleration, Signal::Acceleration));
    assert!(!model.is_forward() && model.closed_form().is_none());
    let mut lm = LocalModel::<f64>::new(1);
    DynamicsModel::<f64>::local_model(&model, &[0.3, -0.2], &mut lm);
    assert_eq!((lm.b[1], lm.b_pinv[1], lm.h[0]), (1.0, 1.0, -0.2), "the kinematic model of A.6");
    for y in [&[f64::NAN, 0.0][..], &[0.0; 3]] {
        DynamicsModel::<f64>::local_model(&model, y, &mut lm);
        assert!(lm.b.iter().chain(&lm.b_pinv).chain(&lm.h).all(|&v| v == 0.0), "{y:?}");
    }
    let forward = Model::ScaledB(
        Box::new(Model::Analytic(crate::model::AnalyticModel::new(System::Chain(Chain::pendulum(9.81))))),
        2.0,
    );
    assert!(forward.is_forward() && forward.closed_form().is_none());
}

/// A watched search reports every start and evaluation without changing the result, and a
/// watch that asks to stop ends it with `Cancelled` within about one evaluation per start.
#[test]
fn a_watched_search_reports_and_stops() {
    struct Watch {
        reports: std::sync::Mutex<Vec<SearchProgress>>,
        stop_after: u64,
    }
    impl SearchWatch for Watch {
        fn report(&self, p: &SearchProgress) {
            self.reports.lock().unwrap().push(p.clone());
        }
        fn cancelled(&self) -> bool {
            self.reports.lock().unwrap().last().is_some_and(|p| p.evaluations >= self.stop_after)
        }
    }
    let watch = |stop_after| Watch { reports: Default::default(), stop_after };
    let mut rng = TestRng::new(8);
    let (_, s) = exact_samples(120, &mut rng);
    let cfg = GpConfig { subset_per_dim: 20, max_samples: 100, restarts: 1, ..GpConfig::default() };
    let all = watch(u64::MAX);
    let watched = GpInverseDynamics::fit_watched(1, &s, &cfg, 3, &all).unwrap();
    assert_eq!(watched.hyper_fits(), GpInverseDynamics::fit(1, &s, &cfg, 3).unwrap().hyper_fits());
    let reports = all.reports.into_inner().unwrap();
    let (last, fit) = (reports.last().unwrap(), &watched.hyper_fits()[0]);
    assert_eq!((last.starts_done, last.starts), (2, 2));
    assert_eq!(last.evaluations, fit.evaluations as u64);
    let best = last.best_lml[0].unwrap();
    assert!(best >= fit.lml - 1e-9 * fit.lml.abs(), "best evaluated {best} below the result's {}", fit.lml);
    assert!(reports.windows(2).all(|w| w[1].evaluations >= w[0].evaluations), "progress never goes back");

    let stopped = watch(3);
    let err = GpInverseDynamics::fit_watched(1, &s, &cfg, 3, &stopped).unwrap_err();
    assert_eq!(err, ModelError::Gp(GpError::Cancelled));
    let evaluations = stopped.reports.into_inner().unwrap().last().unwrap().evaluations;
    assert!((3..=3 + 2).contains(&evaluations), "{evaluations} evaluations after asking to stop at 3");
}
