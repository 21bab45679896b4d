//! Engine equivalence, written once and instantiated per engine (cubecl style): every
//! engine must reproduce the CPU f64 reference on the same seed.
//!
//! Tolerances: whole 300-step rollouts of controlled systems are compared by state
//! (`STATE_TOL`, absolute, in rad and rad/s; f32 rounding is amplified where the ProMP's
//! feedback expands the distribution) and by the distribution metrics (within 0.02).

mod common;

use promp_rollout::Error;
use promp_rollout::config::{Config, ModelKind, SystemKind};
use promp_rollout::control::{ClipMode, LawKind, PdReference, TimeTerms};
use promp_rollout::engine::{Engine, EngineError};
use promp_rollout::eval::{Engines, Evaluation, Silent};
use promp_rollout::tasks::run;

type Make = fn(&TimeTerms<f64>) -> Result<Box<dyn Engine>, EngineError>;

fn config(system: SystemKind, model: ModelKind, pd_clip: bool) -> Config {
    let mut c = common::recorded(system, model, 100);
    c.control.pd = pd_clip;
    c.control.clip = pd_clip;
    c
}

/// Largest per-step state difference over the recorded rollouts that stayed finite in both.
/// Only the first `horizon` steps are compared.
fn max_state_difference(a: &Evaluation, b: &Evaluation, horizon: usize) -> f64 {
    let mut worst = 0.0f64;
    let n = 2 * a.dof;
    for (ta, tb) in a.main.trajectories.iter().zip(&b.main.trajectories) {
        assert_eq!(ta.rollout, tb.rollout);
        if ta.diverged || tb.diverged {
            continue;
        }
        for (x, y) in ta.states.iter().zip(&tb.states).take(horizon * n) {
            worst = worst.max((x - y).abs());
        }
    }
    worst
}

fn assert_metrics_close(a: &Evaluation, b: &Evaluation) {
    let (ma, mb) = (&a.main.metrics, &b.main.metrics);
    let close = |x: Option<f64>, y: Option<f64>, what: &str| match (x, y) {
        (Some(x), Some(y)) => assert!((x - y).abs() <= 0.02, "{what}: {x} vs {y}"),
        (None, None) => {}
        _ => panic!("{what}: {x:?} vs {y:?}"),
    };
    close(ma.dist_error, mb.dist_error, "dist_error");
    close(Some(ma.diverged_fraction), Some(mb.diverged_fraction), "diverged_fraction");
    close(ma.pd_share, mb.pd_share, "pd_share");
    close(ma.clipped, mb.clipped, "clipped");
}

pub fn rollouts_match_reference(make: Make, system: SystemKind, model: ModelKind, pd_clip: bool, state_tol: f64) {
    rollouts_match_reference_until(make, system, model, pd_clip, state_tol, usize::MAX)
}

/// As [`rollouts_match_reference`], with the state comparison over the first `horizon` steps.
pub fn rollouts_match_reference_until(
    make: Make,
    system: SystemKind,
    model: ModelKind,
    pd_clip: bool,
    state_tol: f64,
    horizon: usize,
) {
    let c = config(system, model, pd_clip);
    let reference = run(&c, Engines::With(&common::cpu_f64), &Silent).unwrap();
    let candidate = match run(&c, Engines::With(&make), &Silent) {
        // GPU engines without an adapter skip, unless CI demands one (PROMP_REQUIRE_GPU=1).
        Err(Error::Engine(EngineError::NoAdapter { reason })) if !common::gpu_required() => {
            eprintln!("skipping {system:?}: no GPU adapter: {reason}");
            return;
        }
        r => r.unwrap(),
    };
    assert_eq!(candidate.times.len(), 300);
    let diff = max_state_difference(&reference, &candidate, horizon);
    eprintln!("{system:?} {model:?} pd/clip {pd_clip}: max state difference {diff:e}");
    assert!(diff <= state_tol, "{system:?}: state difference {diff} > {state_tol}");
    assert_metrics_close(&reference, &candidate);
}

fn shadow_config(system: SystemKind, model: ModelKind, clip: bool) -> Config {
    let mut c = config(system, model, true);
    c.control.law = LawKind::Discrete;
    c.control.pd_reference = PdReference::Shadow;
    c.control.pd_gain_scale = 1.0;
    c.control.clip = clip;
    c.control.clip_mode = ClipMode::Shadow;
    c
}

/// Runs `c` on the engine of `make`, or `None` (skip) for a GPU engine without an adapter.
fn run_on(make: Make, c: &Config) -> Option<Evaluation> {
    match run(c, Engines::With(&make), &Silent) {
        Err(Error::Engine(EngineError::NoAdapter { reason })) if !common::gpu_required() => {
            eprintln!("skipping: no GPU adapter: {reason}");
            None
        }
        r => Some(r.unwrap()),
    }
}

fn shadow_rollouts_match_reference(make: Make, model: ModelKind, state_tol: f64, horizon: usize) {
    let c = shadow_config(SystemKind::DoublePendulum, model, true);
    let reference = run(&c, Engines::With(&common::cpu_f64), &Silent).unwrap();
    let Some(candidate) = run_on(make, &c) else { return };
    let diff = max_state_difference(&reference, &candidate, horizon);
    eprintln!("shadow {model:?}: max state difference {diff:e}");
    assert!(diff <= state_tol, "state difference {diff} > {state_tol}");
    assert_metrics_close(&reference, &candidate);
}

/// With clipping of the difference to the shadow on: it never cuts an exact model either.
fn shadow_is_exact(make: Make, system: SystemKind) {
    let with = shadow_config(system, ModelKind::Analytic, true);
    let mut without = with.clone();
    without.control.pd = false;
    without.control.clip = false;
    let (Some(a), Some(b)) = (run_on(make, &with), run_on(make, &without)) else { return };
    assert_eq!(a.main.trajectories, b.main.trajectories, "{system:?}");
    assert_eq!(a.main.metrics.pd_share, Some(0.0), "{system:?}");
}

macro_rules! engine_tests {
    ($name:ident, $make:expr) => {
        mod $name {
            use super::*;
            const MAKE: Make = $make;

            #[test]
            fn linear_analytic() {
                rollouts_match_reference(MAKE, SystemKind::Linear, ModelKind::Analytic, false, 1e-4);
            }
            #[test]
            fn double_pendulum_analytic() {
                rollouts_match_reference(MAKE, SystemKind::DoublePendulum, ModelKind::Analytic, false, 2e-3);
            }
            #[test]
            fn quad_pendulum_analytic() {
                rollouts_match_reference(MAKE, SystemKind::QuadPendulum, ModelKind::Analytic, false, 2e-3);
            }
            /// Learned model with the corrective actions: the kd-tree neighbourhood and the
            /// rate clip are discontinuous in the state, so once f32 rounding switches a
            /// neighbour or a clip branch (measured: after 50–100 steps) single rollouts part
            /// ways. States are compared over the first 50 steps (measured ~3e-6 for both the
            /// CPU f32 and the GPU engine); the distribution metrics over all 300 steps must
            /// still agree within 0.02.
            #[test]
            fn double_pendulum_weighted_pd_clip() {
                rollouts_match_reference_until(MAKE, SystemKind::DoublePendulum, ModelKind::Weighted, true, 1e-5, 50);
            }
            /// The same with the shadow PD reference (one more model query per step, and on
            /// the GPU a second uploaded local model and the learned shadow step in-shader).
            #[test]
            fn double_pendulum_weighted_shadow_clip() {
                shadow_rollouts_match_reference(MAKE, ModelKind::Weighted, 1e-5, 50);
            }
            /// The shadow reference with the exact model: `r ≡ y` to the last bit on this
            /// engine, so the PD backup never acts.
            #[test]
            fn shadow_reference_is_exact_for_the_analytic_model() {
                shadow_is_exact(MAKE, SystemKind::Linear);
                shadow_is_exact(MAKE, SystemKind::QuadPendulum);
            }
        }
    };
}

engine_tests!(cpu_f64, common::cpu_f64);
engine_tests!(cpu_lanes, common::cpu_lanes);
engine_tests!(cpu_f32, common::cpu_f32);
// The wgpu engine (f32); needs an adapter with wgpu's default limits and no optional feature.
engine_tests!(gpu, common::gpu_engine);
