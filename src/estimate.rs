//! How long a run should take, said before it starts: `sweep` and `reproduce` print it with
//! their run counts, so that a grid of days is seen before it is started.
//!
//! A cost model in core-seconds, divided by the worker threads. Its constants are per core
//! on the project's 2-core development machine (docs/performance.md): the lane engine's RK4
//! step of each system (`system::Dynamics::step_core_us`), the weighted, global and GP
//! queries, the GP's hyperparameter search as Cholesky factorisations of its subset. It is an order of magnitude (measured against real
//! runs: docs/sweep.md), not a promise: divergence ends rollouts early, the GP's search
//! takes as many likelihood evaluations as it needs, and other machines differ.

use crate::config::{ModelKind, ValidConfig};
use crate::control::{LawKind, PdReference};
use crate::system::Dynamics as _;

/// Core-µs of the controller's own work per step (law, noise, clipping, shares).
const CONTROLLER_US: f64 = 0.8;
/// Core-µs of a weighted-regression query per neighbour and joint (K = 100, double
/// pendulum: 3.6–5.3 µs).
const WEIGHTED_US_PER_NEIGHBOUR_JOINT: f64 = 0.022;
/// Core-µs of a global linear model's query.
const GLOBAL_US: f64 = 0.3;
/// Core-ns of the GP per stored sample and joint in one inverse-dynamics call (24 µs at
/// 1 500 samples on the double pendulum); the controller makes three per step.
const GP_NS_PER_SAMPLE_JOINT: f64 = 8.0;
/// Likelihood evaluations of one L-BFGS start of the GP's search (432 for 2 joints × 3 starts
/// on the double pendulum; the quad pendulum's take about twice as many, the figure here).
const GP_EVALUATIONS_PER_START: f64 = 150.0;
/// What whole runs take beyond the sum of their hot loops (per-run set-up, the null
/// distribution, recording, divergence checks, a machine not quite idle): measured as the
/// ratio of `batch-eval`'s wall to this model's rollouts on four presets (1.7–3.5 beside a
/// running `reproduce`, about 1.5 on a quiet machine).
const OVERHEAD: f64 = 1.6;
/// Flop/s of one core in the GP's Cholesky factorisations (faer).
const FLOPS: f64 = 1.0e10;
/// Core-µs per stored sample of refitting the weighted model after an online batch.
const WEIGHTED_REFIT_US_PER_SAMPLE: f64 = 0.1;

/// The estimated core-seconds of one run, in two parts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cost {
    /// Learning the model before the rollouts (the GP's search; the weighted model's online
    /// refits are counted here too).
    pub fit: f64,
    /// The rollouts of the model's run and of the analytic baseline and reference.
    pub rollouts: f64,
}

/// Core-seconds of one `batch-eval` of `config` (fit and rollouts).
pub fn core_seconds(config: &ValidConfig) -> f64 {
    let c = cost(config);
    c.fit + c.rollouts
}

/// [`core_seconds`] by part: its model's fit, the rollouts of the model's run and of the
/// analytic baseline and reference it is compared with.
pub fn cost(config: &ValidConfig) -> Cost {
    let c = config.config();
    let dof = config.system().dof() as f64;
    let steps = c.time.steps().saturating_sub(1) as f64;
    let n = c.rollouts.n as f64;
    // The system's own 10-substep step cost (`Dynamics::step_core_us`), per substep.
    let rk4 = config.system().step_core_us() * c.time.substeps as f64 / 10.0;
    let samples = c.demos.n as f64 * steps;
    let gp_stored = samples.min(c.model.gp.max_samples as f64);
    let query = match c.model.kind {
        ModelKind::Analytic => 0.15 * rk4,
        ModelKind::Linear => GLOBAL_US,
        ModelKind::Weighted => WEIGHTED_US_PER_NEIGHBOUR_JOINT * c.model.neighbours as f64 * dof,
        ModelKind::Gp => 3.0 * GP_NS_PER_SAMPLE_JOINT * 1e-3 * gp_stored * dof,
    };
    let analytic = c.model.kind == ModelKind::Analytic;
    let shadow = c.control.pd && c.control.pd_reference == PdReference::Shadow;
    let step = rk4 + query + CONTROLLER_US + if shadow { query + if analytic { rk4 } else { 0.0 } } else { 0.0 };
    let corrected = c.control.pd || c.control.clip;
    // The baseline (learned or corrected runs) and the reference (under the discrete law the
    // baseline itself): count one analytic run beside the model's, two where they differ.
    let analytic_runs = match (analytic && !corrected, c.control.law) {
        (true, LawKind::Discrete) => 0.0,
        (true, _) | (false, LawKind::Discrete) => 1.0,
        (false, _) => 2.0,
    };
    let rollouts = OVERHEAD * n * steps * (step + analytic_runs * (rk4 + 0.15 * rk4 + CONTROLLER_US)) * 1e-6;
    let fit = match c.model.kind {
        ModelKind::Gp => {
            let d = 3.0 * dof;
            let subset = (c.model.gp.subset_per_dim as f64 * d).min(samples);
            let starts = (c.model.gp.restarts + 1) as f64;
            let search = dof * starts * GP_EVALUATIONS_PER_START * subset.powi(3) / 3.0 / FLOPS;
            let condition = dof * gp_stored.powi(3) / 3.0 / FLOPS;
            let online = if c.rollouts.online && c.model.gp.reoptimise_every > 0 {
                // Each re-search starts warm: one start instead of `starts`.
                let updates = n / c.rollouts.online_batch.max(1) as f64;
                let gp = &c.model.gp;
                let stored = (samples + n * steps).min(gp.max_samples as f64);
                updates * dof * stored.powi(3) / 3.0 / FLOPS
                    + updates / gp.reoptimise_every as f64 * dof * GP_EVALUATIONS_PER_START * subset.powi(3)
                        / 3.0
                        / FLOPS
            } else {
                0.0
            };
            search + condition + online
        }
        ModelKind::Weighted if c.rollouts.online => {
            let updates = n / c.rollouts.online_batch.max(1) as f64;
            // The stored samples grow from the demonstrations' to all rollouts' on average halfway.
            updates * (samples + 0.5 * n * steps) * WEIGHTED_REFIT_US_PER_SAMPLE * 1e-6
        }
        _ => 0.0,
    };
    Cost { fit, rollouts }
}

/// `seconds` as people say it: "40 s", "12 min", "3.5 h", "2.1 days".
pub fn human(seconds: f64) -> String {
    match seconds {
        s if s < 90.0 => format!("{s:.0} s"),
        s if s < 5400.0 => format!("{:.0} min", s / 60.0),
        s if s < 172_800.0 => format!("{:.1} h", s / 3600.0),
        s => format!("{:.1} days", s / 86_400.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn cost(f: impl FnOnce(&mut Config)) -> f64 {
        let mut c = Config::embedded();
        f(&mut c);
        core_seconds(&c.validate().unwrap())
    }

    #[test]
    fn grows_with_what_costs() {
        let default = cost(|_| {});
        assert!(default > 0.1 && default < 10.0, "{default}");
        assert!(cost(|c| c.rollouts.n = 2000) > 5.0 * default);
        assert!(cost(|c| c.system.kind = crate::config::SystemKind::QuadPendulum) > default);
        assert!(cost(|c| c.time.duration = 6.0) > 1.5 * default);
        let gp = cost(|c| {
            c.model.kind = ModelKind::Gp;
            c.control.clip = false;
        });
        assert!(gp > 5.0 * default, "the GP's search: {gp}");
        assert!(cost(|c| c.rollouts.online = true) > default);
    }

    #[test]
    fn human_units() {
        assert_eq!(human(42.0), "42 s");
        assert_eq!(human(720.0), "12 min");
        assert_eq!(human(3.5 * 3600.0), "3.5 h");
        assert_eq!(human(3.0 * 86_400.0), "3.0 days");
    }
}
