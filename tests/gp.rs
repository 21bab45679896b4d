//! The GP inverse-dynamics baseline (thesis §4.4, A.6) end to end: with ample data it
//! controls the 1-link pendulum as well as the exact model; clipping, which does not apply to
//! it, is refused in one line.

mod common;

use common::bin;
use promp_rollout::Error;
use promp_rollout::config::{ModelKind, SystemKind};
use promp_rollout::control::{LawKind, PdReference};
use promp_rollout::eval::{Engines, GP_SEARCH, Progress, Silent};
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

/// Records what a run reports, and (optionally) stops it once the GP's search has reported.
struct Recorder {
    events: std::sync::Mutex<Vec<String>>,
    stop_in_search: bool,
}

impl Progress for Recorder {
    fn start(&self, total: u64) {
        self.events.lock().unwrap().push(format!("start {total}"));
    }
    fn phase(&self, name: &str, done: u64, total: u64, _detail: &str) {
        self.events.lock().unwrap().push(format!("{name} {done}/{total}"));
    }
    fn cancelled(&self) -> bool {
        self.stop_in_search && self.events.lock().unwrap().iter().any(|e| e.starts_with(GP_SEARCH))
    }
}

/// The GP's hyperparameter search is a phase of its own before the rollouts start, counted in
/// `fit_seconds` and in the whole run's `wall_seconds`; a cancel during it stops the run
/// there (Python's Ctrl-C) with `Error::Cancelled`, before any rollout.
#[test]
fn the_gp_search_reports_its_phase_and_can_be_stopped() {
    let mut c = common::plain(SystemKind::Pendulum, ModelKind::Gp, 10);
    c.model.gp.restarts = 1;
    let recorder = |stop_in_search| Recorder { events: Default::default(), stop_in_search };
    let seen = recorder(false);
    let ev = run(&c, Engines::Configured, &seen).unwrap();
    let events = seen.events.into_inner().unwrap();
    let start = events.iter().position(|e| e.starts_with("start")).expect("the rollouts started");
    assert!(events[..start].iter().all(|e| e.starts_with(GP_SEARCH)) && start > 0, "{events:?}");
    assert_eq!(events[start - 1], format!("{GP_SEARCH} 2/2"), "one joint, two starts");
    assert!(events[start..].iter().all(|e| !e.starts_with(GP_SEARCH)), "{events:?}");
    assert!(ev.fit_seconds > 0.0 && ev.wall_seconds > ev.fit_seconds);
    assert!(ev.wall_seconds >= ev.fit_seconds + ev.main.wall_seconds, "the whole run holds the fit and the rollouts");

    let stop = recorder(true);
    let t = std::time::Instant::now();
    assert!(matches!(run(&c, Engines::Configured, &stop), Err(Error::Cancelled)));
    let events = stop.events.into_inner().unwrap();
    assert!(events.iter().all(|e| !e.starts_with("start")), "no rollout ran: {events:?}");
    eprintln!("stopped in the search after {:.2} s, {} reports", t.elapsed().as_secs_f64(), events.len());
}
