//! The GP inverse-dynamics baseline (thesis §4.4, A.6) end to end: with ample data it
//! controls the 1-link pendulum as well as the exact model; clipping, which does not apply to
//! it, is refused in one line.

mod common;

use common::bin;
use promp_rollout::config::{ModelKind, SystemKind};
use promp_rollout::control::{LawKind, PdReference};
use promp_rollout::eval::{Engines, Silent};
use promp_rollout::tasks::run;

/// Pendulum, 20 demonstrations (the GP conditions on 3000 of their 5980 transitions), 50
/// rollouts, discrete law, no corrections: the desired accelerations of A.6 mapped through the
/// GP reproduce the exact-model reference (measured 0.175 against 0.173).
#[test]
fn gp_with_ample_data_controls_the_pendulum() {
    let mut c = common::plain(SystemKind::Pendulum, ModelKind::Gp, 50);
    c.demos.n = 20;
    c.control.law = LawKind::Discrete;
    let ev = run(&c, Engines::Configured, &Silent).unwrap();
    let (m, r) = (&ev.main.metrics, ev.reference_metrics());
    eprintln!("gp pendulum: dist_error {:?}, reference {:?}", m.dist_error, r.dist_error);
    assert_eq!(m.diverged, 0);
    assert!(m.dist_error.unwrap() <= r.dist_error.unwrap() + 0.03, "{:?} vs {:?}", m.dist_error, r.dist_error);
    assert_eq!(ev.reproduces().reason, None);
    // The prediction errors of ẏ ≈ B u + h do not apply to an inverse model.
    assert_eq!(m.pred_err_ydot, None);

    // With the shadow PD backup the shadow follows the commanded accelerations; the PD then
    // corrects only what the GP gets wrong, a small share of the torque.
    c.control.pd = true;
    c.control.pd_reference = PdReference::Shadow;
    let ev = run(&c, Engines::Configured, &Silent).unwrap();
    let m = &ev.main.metrics;
    eprintln!("gp pendulum + PD: dist_error {:?}, pd_share {:?}", m.dist_error, m.pd_share);
    assert!(m.pd_share.unwrap() > 0.0 && m.pd_share.unwrap() < 0.05, "{:?}", m.pd_share);
    assert_eq!(ev.reproduces().reason, None);
}

#[test]
fn gp_rejects_clipping_in_one_line() {
    let out = bin()
        .args(["batch-eval", "--model", "gp", "--out", common::tmp("gp-errors").to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("control.clip"), "{err}");
}
