//! `promp-rollout bench`: throughput of the rollout engines (DESIGN §7: speed claims come
//! from benchmarks, never from timed unit tests).
//!
//! For each batch size the full controller run is timed, then the same rollouts with the
//! controller replaced by open-loop torques (the integration alone), and the model queries
//! alone on the states of recorded rollouts. The split is: integration = open-loop run;
//! model query = measured time per query × queries of the run; controller = the rest (law,
//! noise, PD, clipping, divergence checks, moments). One rollout-step is one control step of
//! `dt` with its RK4 substeps.

use crate::Error;
use crate::config::{Config, ModelKind, SystemKind};
use crate::control::ControlSettings;
use crate::engine::{BatchRequest, Engine};
use crate::eval::{MakeEngine, Prepared};
use crate::metrics::Moments;
use crate::model::{DynamicsModel, LocalModel};
use rayon::prelude::*;
use serde::Serialize;
use std::time::Instant;

/// What to measure.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    pub system: SystemKind,
    pub model: ModelKind,
    /// Batch sizes (rollouts per run).
    pub rollouts: Vec<usize>,
    /// `false`: only the open-loop integration is timed (the MuJoCo comparison).
    pub controller: bool,
    pub seed: u64,
}

/// One measured row.
#[derive(Clone, Debug, Serialize)]
pub struct BenchRow {
    pub backend: String,
    pub system: &'static str,
    pub model: &'static str,
    pub controller: bool,
    pub rollouts: usize,
    pub steps: usize,
    pub wall_seconds: f64,
    pub rollout_steps_per_second: f64,
    /// Open-loop run of the same rollouts, s.
    pub integration_seconds: f64,
    /// Model queries (`B`, `B⁺`, `h`), s; `None` with the controller off.
    pub model_query_seconds: Option<f64>,
    /// Law, noise, PD, clipping, bookkeeping: wall − integration − model query, s.
    pub controller_seconds: Option<f64>,
    /// Host↔device transfers, s (GPU engines only).
    pub transfer_seconds: Option<f64>,
    /// Peak resident memory of the process so far, MiB (Linux `VmHWM`).
    pub peak_memory_mib: Option<f64>,
    /// Samples stored in a learned model.
    pub model_samples: usize,
}

/// The whole report (`--json` prints it).
#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    pub threads: usize,
    pub rows: Vec<BenchRow>,
}

/// Peak resident set size of this process in MiB, where the OS tells it.
pub fn peak_memory_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

fn timed_run(
    engine: &mut dyn Engine,
    prep: &Prepared,
    config: &Config,
    control: &ControlSettings,
    n: usize,
    record: usize,
) -> Result<(f64, Vec<crate::engine::Trajectory>), Error> {
    let setup = prep.setup(config, control, false);
    let mut moments = Moments::new(prep.terms.steps, prep.system.dof());
    let req = BatchRequest { first: 0, count: n, record_below: record, collect_samples: false };
    let t0 = Instant::now();
    let out = engine.run_batch(&setup, &prep.model, &req, &mut moments, &|_| {})?;
    Ok((t0.elapsed().as_secs_f64(), out.trajectories))
}

/// Runs the benchmark on engines made by `make`, labelled `backend`.
pub fn run(opts: &BenchOptions, backend: &str, make: MakeEngine) -> Result<Vec<BenchRow>, Error> {
    let mut config = Config::embedded();
    config.system.kind = opts.system;
    config.model.kind = opts.model;
    config.seed = opts.seed;
    config.rollouts.online = false;
    let prep = Prepared::new(&config)?;
    let steps = prep.terms.steps - 1;
    let d = prep.system.dof();
    // Open-loop torques: the demonstrations' mean motor signal.
    let n_demos = prep.demos.demos.len() as f64;
    let torques: Vec<f64> = (0..steps)
        .flat_map(|k| (0..d).map(move |j| (k, j)))
        .map(|(k, j)| prep.demos.demos.iter().map(|demo| demo.controls[k][j]).sum::<f64>() / n_demos)
        .collect();
    let open_loop = ControlSettings { open_loop: Some(torques), ..prep.control.clone() };
    let mut rows = Vec::new();
    for &n in &opts.rollouts {
        let (integration, _) = timed_run(make(&prep.terms)?.as_mut(), &prep, &config, &open_loop, n, 0)?;
        let (wall, query, controller) = if opts.controller {
            let record = n.min(64);
            let (wall, trajs) = timed_run(make(&prep.terms)?.as_mut(), &prep, &config, &prep.control, n, record)?;
            let states: Vec<&[f64]> = trajs
                .iter()
                .flat_map(|t| t.states.chunks(2 * d).take(steps))
                .filter(|y| y.iter().all(|v| v.is_finite()))
                .collect();
            let t0 = Instant::now();
            states.par_iter().for_each_init(
                || LocalModel::<f64>::new(d),
                |lm, y| DynamicsModel::<f64>::local_model(&prep.model, y, lm),
            );
            let per_query = t0.elapsed().as_secs_f64() / states.len().max(1) as f64;
            let query = per_query * (n * steps) as f64;
            (wall, Some(query), Some((wall - integration - query).max(0.0)))
        } else {
            (integration, None, None)
        };
        rows.push(BenchRow {
            backend: backend.to_string(),
            system: opts.system.name(),
            model: opts.model.name(),
            controller: opts.controller,
            rollouts: n,
            steps,
            wall_seconds: wall,
            rollout_steps_per_second: (n * steps) as f64 / wall,
            integration_seconds: integration,
            model_query_seconds: query,
            controller_seconds: controller,
            transfer_seconds: None,
            peak_memory_mib: peak_memory_mib(),
            model_samples: prep.model.sample_count(),
        });
    }
    Ok(rows)
}

impl BenchReport {
    /// A readable table.
    pub fn table(&self) -> String {
        let o = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.3}"));
        let mut s = format!(
            "{:<10} {:>9} {:>7} {:>16} {:>9} {:>12} {:>11} {:>11} {:>9} {:>9}\n",
            "backend",
            "rollouts",
            "steps",
            "rollout-steps/s",
            "wall s",
            "integrate s",
            "model s",
            "control s",
            "xfer s",
            "peak MiB"
        );
        for r in &self.rows {
            s.push_str(&format!(
                "{:<10} {:>9} {:>7} {:>16.0} {:>9.3} {:>12.3} {:>11} {:>11} {:>9} {:>9}\n",
                r.backend,
                r.rollouts,
                r.steps,
                r.rollout_steps_per_second,
                r.wall_seconds,
                r.integration_seconds,
                o(r.model_query_seconds),
                o(r.controller_seconds),
                o(r.transfer_seconds),
                r.peak_memory_mib.map_or("-".into(), |m| format!("{m:.0}")),
            ));
        }
        s
    }
}
