//! The fidelity yardstick and the corrective actions against it (fixed seeds): the shadow
//! PD reference is exact for the exact model, learned models are queried where their
//! prediction holds, and the verdicts are booleans with a reason.

mod common;

use promp_rollout::config::{Config, ModelKind, SystemKind};
use promp_rollout::control::{ClipMode, LawKind, PdReference};
use promp_rollout::eval::{Engines, Silent};
use promp_rollout::tasks::run;

fn shadow(system: SystemKind, law: LawKind) -> Config {
    let mut c = common::plain(system, ModelKind::Analytic, 50);
    c.control.law = law;
    c.control.pd = true;
    c.control.pd_reference = PdReference::Shadow;
    c.output.csv_rollouts = 50;
    c
}

/// With the exact model the shadow rollout is the rollout itself (`r ≡ y` to the last bit),
/// so the PD backup never acts: every trajectory equals the run without the backup.
#[test]
fn shadow_reference_is_exact_for_the_exact_model() {
    for system in [SystemKind::Linear, SystemKind::Pendulum, SystemKind::DoublePendulum, SystemKind::QuadPendulum] {
        for law in [LawKind::Continuous, LawKind::Discrete] {
            let with = run(&shadow(system, law), Engines::Configured, &Silent).unwrap();
            let mut off = shadow(system, law);
            off.control.pd = false;
            let without = run(&off, Engines::Configured, &Silent).unwrap();
            assert_eq!(with.main.trajectories, without.main.trajectories, "{system:?} {law:?}");
            assert_eq!(with.main.metrics.pd_share, Some(0.0), "{system:?} {law:?}");
            // Clipping the difference to the shadow never cuts the exact model either.
            let mut clipped = shadow(system, law);
            clipped.control.clip = true;
            clipped.control.clip_mode = ClipMode::Shadow;
            let c = run(&clipped, Engines::Configured, &Silent).unwrap();
            assert_eq!(c.main.trajectories, without.main.trajectories, "{system:?} {law:?} clipped");
            assert_eq!(c.main.metrics.clipped, Some(0.0), "{system:?} {law:?}");
            // The thesis' reference does act on the same runs (this comparison can fail).
            let mut thesis = shadow(system, law);
            thesis.control.pd_reference = PdReference::Thesis;
            let t = run(&thesis, Engines::Configured, &Silent).unwrap();
            assert!(t.main.metrics.pd_share.unwrap() > 0.0, "{system:?} {law:?}");
        }
    }
}

/// A model learned from forward differences predicts the step-averaged derivative from
/// `y_k`: under the discrete law it is queried there, and the 50-demo pendulum then comes
/// within 0.05 of the exact-model reference (seed 1: 0.148 against 0.132; on noise-free
/// demonstrations 0.092 ± 0.034 over seeds 1–5 against 0.087 ± 0.030, and 0.409 ± 0.059
/// queried at the mid-step point).
#[test]
fn learned_models_are_queried_at_the_current_state_under_the_discrete_law() {
    let mut c = common::plain(SystemKind::Pendulum, ModelKind::Weighted, 200);
    c.demos.n = 50;
    c.control.law = LawKind::Discrete;
    let ev = run(&c, Engines::Configured, &Silent).unwrap();
    let (m, r) = (&ev.main.metrics, ev.reference_metrics());
    eprintln!("pendulum 50 demos, weighted, discrete: dist_error {:?}, reference {:?}", m.dist_error, r.dist_error);
    assert!(m.dist_error.unwrap() <= r.dist_error.unwrap() + 0.05, "{:?} vs {:?}", m.dist_error, r.dist_error);
    assert!(m.diverged_fraction <= 0.02);
}

/// Both verdicts are booleans, with a reason when false: also when too few rollouts are
/// kept to measure anything.
#[test]
fn verdicts_are_never_null() {
    let mut c = common::plain(SystemKind::DoublePendulum, ModelKind::Weighted, 1);
    c.control.pd = true;
    let ev = run(&c, Engines::Configured, &Silent).unwrap();
    let s = serde_json::to_value(ev.summary()).unwrap();
    for key in ["reproduces", "reproduces_thesis"] {
        assert_eq!(s[key], false, "{key}: {s}");
        let reason = s[format!("{key}_reason")].as_str().unwrap_or_default().to_string();
        assert!(reason.contains("no dist_error"), "{key}: {reason}");
    }
    assert!(s["reference"].is_object() && s["baseline"].is_object());
}

/// Online, the shadow PD backup corrects the model's error, not the noise: its share falls
/// as the model learns (the thesis' figure 4.6), and tracks the prediction error. With the
/// thesis' noise-free reference it stayed flat (correlation 0.00 over 200 batches; README,
/// Fidelity). Default controller, 60 rollouts one at a time, seed 1; without the exploration
/// torque its share falls to under half, with the default exploration it falls less: the PD
/// also takes out the exploration, whatever the model.
#[test]
fn online_pd_share_falls_with_the_prediction_error() {
    let mut c = Config::embedded();
    c.rollouts.n = 60;
    c.rollouts.online = true;
    c.output.csv_rollouts = 0;
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let mut falls = Vec::new();
    for excitation in [0.0, c.rollouts.online_excitation] {
        c.rollouts.online_excitation = excitation;
        let ev = run(&c, Engines::Configured, &Silent).unwrap();
        let curve = &ev.main.curve;
        assert_eq!(curve.len(), 60);
        let pd: Vec<f64> = curve.iter().map(|p| p.metrics.pd_share.unwrap()).collect();
        let err: Vec<f64> = curve.iter().map(|p| p.metrics.pred_err_ydot.unwrap()).collect();
        let (pd_first, pd_last) = (mean(&pd[..10]), mean(&pd[50..]));
        let (err_first, err_last) = (mean(&err[..10]), mean(&err[50..]));
        eprintln!(
            "excitation {excitation}: pd_share {pd_first:.4} -> {pd_last:.4}, pred_err_ydot {err_first:.4} -> {err_last:.4}"
        );
        assert!(err_last < 0.5 * err_first, "the model does not learn: {err_first} -> {err_last}");
        let (mp, me) = (mean(&pd), mean(&err));
        let cov: f64 = pd.iter().zip(&err).map(|(a, b)| (a - mp) * (b - me)).sum();
        let var = |v: &[f64], m: f64| v.iter().map(|a| (a - m) * (a - m)).sum::<f64>();
        let corr = cov / (var(&pd, mp) * var(&err, me)).sqrt();
        assert!(corr > 0.5, "pd_share does not track the prediction error: correlation {corr}");
        falls.push(pd_last / pd_first);
    }
    assert!(falls[0] < 0.5, "without exploration pd_share does not fall: ratio {}", falls[0]);
    assert!(falls[1] < 1.0 && falls[1] > falls[0], "with exploration: ratio {} (without {})", falls[1], falls[0]);
}
