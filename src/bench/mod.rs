//! `promp-rollout bench`: throughput of the rollout engines (README, Performance: speed claims come
//! from benchmarks, never from timed unit tests).
//!
//! For each batch size the full controller run is timed, then the same rollouts with the
//! controller replaced by the open-loop torques it applied to rollout 0 (the integration
//! alone). The model query and the controller (law, noise, PD, clipping) are timed alone on
//! the states of recorded rollouts and scaled to the run. The three parts need not add up
//! to the wall time: open-loop rollouts drift to larger angles, where `sin`/`cos` cost more.
//! One rollout-step is one executed control step of `dt` with its RK4 substeps (a diverged
//! rollout stops, and its remaining steps are not counted).

use crate::Error;
use crate::config::{Config, ModelKind, ValidConfig};
use crate::control::{ControlSettings, Controller};
use crate::engine::{BatchRequest, Engine, EngineError};
use crate::eval::{MakeEngine, Prepared, RunData};
use crate::metrics::Moments;
use crate::model::{DynamicsModel, LocalModel, Model, Prediction};
use rayon::prelude::*;
use serde::Serialize;
use std::time::Instant;

/// `bench`'s own default system (without `--system`, `--config` or a `--set system.…`): the
/// largest pendulum preset, where the time per step matters most.
pub const BENCH_SYSTEM: crate::config::SystemKind = crate::config::SystemKind::QuadPendulum;

pub mod scaling;

/// What to measure.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// The run's base configuration (system, time grid, demonstrations, seed); `model` and
    /// offline execution are set from the options.
    pub config: Config,
    pub model: ModelKind,
    /// Batch sizes (rollouts per run).
    pub rollouts: Vec<usize>,
    /// `false`: only the open-loop integration is timed (the MuJoCo comparison).
    pub controller: bool,
    /// With the controller: also time the open-loop integration, the model query and the
    /// controller alone (the table's split columns); `false` times the run only.
    pub split: bool,
}

/// One measured row.
#[derive(Clone, Debug, Serialize)]
pub struct BenchRow {
    pub backend: String,
    pub system: String,
    pub model: &'static str,
    pub controller: bool,
    pub rollouts: usize,
    pub steps: usize,
    pub wall_seconds: f64,
    /// Executed control steps per second: a diverged rollout stops, and its remaining steps
    /// are not counted.
    pub rollout_steps_per_second: f64,
    /// Rollouts of the timed run that diverged (their remaining steps were not executed).
    pub diverged_fraction: f64,
    /// Open-loop run of the same rollouts, s (`None` for engines without an open-loop mode).
    pub integration_seconds: Option<f64>,
    /// Model queries (`B`, `B⁺`, `h`; two per step with the shadow PD reference), s; `None`
    /// with the controller off.
    pub model_query_seconds: Option<f64>,
    /// Law, motor noise (with its random numbers), PD and clipping, s: measured per step on
    /// recorded states and scaled to the run, like the model query.
    pub controller_seconds: Option<f64>,
    /// Mean time of one model query, µs: the timing loop's wall time over its query count.
    /// The loop runs on all worker threads, so with `T` threads this is about a `T`-th of
    /// one query's latency (`--threads 1` gives the latency). `None` where
    /// `model_query_seconds` is.
    pub model_query_us: Option<f64>,
    /// Mean time of one controller call ([`Controller::step`] without the model query), µs,
    /// measured like `model_query_us`. `None` where `controller_seconds` is.
    pub controller_us: Option<f64>,
    /// Host↔device transfers of the full run, s (GPU engines only): host time in uploads and
    /// in copies out of mapped staging buffers; device-side copies run inside the GPU's time.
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

/// One timed batch.
struct Timed {
    wall: f64,
    trajectories: Vec<crate::engine::Trajectory>,
    transfer: Option<f64>,
    /// Control steps executed (all of them open loop; up to the divergence otherwise).
    executed: u64,
    diverged: usize,
}

fn timed_run(
    engine: &mut dyn Engine,
    prep: &Prepared,
    model: &Model,
    config: &ValidConfig,
    control: &ControlSettings,
    n: usize,
    record: usize,
) -> Result<Timed, Error> {
    let setup = prep.setup(config, control, false);
    let mut moments = Moments::new(prep.terms.steps, prep.system.dof());
    let req = BatchRequest { first: 0, count: n, record_below: record, collect_samples: false };
    let t0 = Instant::now();
    let out = engine.run_batch(&setup, model, &req, &mut moments, &|_| {})?;
    let wall = t0.elapsed().as_secs_f64();
    let executed = match control.open_loop {
        Some(_) => (n * (prep.terms.steps - 1)) as u64,
        None => out.outcomes.iter().map(|o| o.stats.control_steps).sum(),
    };
    let diverged = out.outcomes.iter().filter(|o| o.diverged).count();
    Ok(Timed { wall, trajectories: out.trajectories, transfer: engine.transfer_seconds(), executed, diverged })
}

/// A model that answers every query with one fixed local model: times the controller without
/// the model query (which is timed separately).
struct FixedModel<'a> {
    local: &'a LocalModel<f64>,
    prediction: Prediction,
}

impl DynamicsModel<f64> for FixedModel<'_> {
    fn local_model(&self, _y: &[f64], out: &mut LocalModel<f64>) {
        out.clone_from(self.local);
    }

    fn prediction(&self) -> Prediction {
        self.prediction
    }
}

/// Seconds per rollout-step of the controller alone (aim, law, clipping, PD with its
/// reference, noise with its random numbers: [`Controller::step`]), on recorded states with
/// a fixed local model.
fn time_controller(prep: &Prepared, model: &Model, config: &ValidConfig, trajs: &[crate::engine::Trajectory]) -> f64 {
    let (n, d) = (prep.terms.n, prep.terms.n / 2);
    let steps = prep.terms.steps - 1;
    let rng = crate::rng::Rng::new(config.seed);
    let controller = Controller::new(&prep.terms, &prep.control, rng, config.time.substeps);
    let prediction = DynamicsModel::<f64>::prediction(model);
    let count = std::sync::atomic::AtomicUsize::new(0);
    let t0 = Instant::now();
    trajs.par_iter().for_each(|t| {
        let mut fixed = LocalModel::<f64>::new(d);
        let mut local = LocalModel::<f64>::new(d);
        let mut state = controller.start(t.rollout as u32, &t.states[..n]);
        for k in 0..steps {
            let y = &t.states[k * n..(k + 1) * n];
            if !y.iter().all(|v| v.is_finite()) {
                break;
            }
            if k == 0 {
                DynamicsModel::<f64>::local_model(model, y, &mut fixed);
            }
            let fixed_model = FixedModel { local: &fixed, prediction };
            std::hint::black_box(controller.step(k, t.rollout as u32, y, &fixed_model, &mut local, &mut state));
            count.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
    });
    t0.elapsed().as_secs_f64() / count.into_inner().max(1) as f64
}

/// The GP's hyperparameter search told to a line logger: a line per finished L-BFGS start.
struct SearchLines<'a> {
    log: &'a (dyn Fn(&str) + Sync),
    said: std::sync::Mutex<Option<u64>>,
}

impl crate::eval::Progress for SearchLines<'_> {
    fn phase(&self, name: &str, done: u64, total: u64, detail: &str) {
        let mut said = self.said.lock().unwrap_or_else(|e| e.into_inner());
        if *said != Some(done) {
            *said = Some(done);
            (self.log)(&format!("bench: {name}: {done}/{total} {detail}"));
        }
    }
}

/// Runs the benchmark on engines made by `make`, labelled `backend`; `progress` is told
/// each batch size before it runs, and the GP's search as it goes.
pub fn run(
    opts: &BenchOptions,
    backend: &str,
    make: MakeEngine,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<Vec<BenchRow>, Error> {
    let mut config = opts.config.clone();
    config.model.kind = opts.model;
    config.rollouts.online = false;
    if opts.model == crate::config::ModelKind::Gp {
        // The rate limit is a torque and the GP's signal an acceleration: bench times the
        // GP's controller without it (the configuration batch-eval accepts).
        config.control.clip = false;
    }
    let config = config.validate()?;
    let prep = Prepared::new(&config, RunData::default())?;
    let model = &prep.model_reporting(&config, &SearchLines { log: progress, said: Default::default() })?;
    let steps = prep.terms.steps - 1;
    let d = prep.system.dof();
    // Open-loop torques: the signal the controller applied to rollout 0 (CPU reference), so
    // the open-loop rollouts visit the same kind of states as the controlled ones.
    let reference = crate::engine::CpuEngine::<f64>::new(&prep.terms);
    let recorded = timed_run(&mut { reference }, &prep, model, &config, &prep.control, 1, 1)?.trajectories;
    let torques: Vec<f64> = recorded[0].controls.iter().map(|u| if u.is_finite() { *u } else { 0.0 }).collect();
    let open_loop = ControlSettings { open_loop: Some(torques), ..prep.control.clone() };
    let mut rows = Vec::new();
    for &n in &opts.rollouts {
        progress(&format!("bench: {backend}, {n} rollouts x {steps} steps …"));
        let (run, query, integration, controller, query_us, controller_us) = if opts.controller && !opts.split {
            let run = timed_run(make(&prep.terms)?.as_mut(), &prep, model, &config, &prep.control, n, 0)?;
            (run, None, None, None, None, None)
        } else if opts.controller {
            let record = n.min(64);
            let run = timed_run(make(&prep.terms)?.as_mut(), &prep, model, &config, &prep.control, n, record)?;
            let trajs = &run.trajectories;
            // Engines without an open-loop mode (the GPU) report the full run only.
            let integration = match timed_run(make(&prep.terms)?.as_mut(), &prep, model, &config, &open_loop, n, 0) {
                Ok(t) => Some(t.wall),
                Err(Error::Engine(EngineError::Unsupported { .. })) => None,
                Err(e) => return Err(e),
            };
            let states: Vec<&[f64]> = trajs
                .iter()
                .flat_map(|t| t.states.chunks(2 * d).take(steps))
                .filter(|y| y.iter().all(|v| v.is_finite()))
                .collect();
            let t0 = Instant::now();
            states
                .par_iter()
                .for_each_init(|| LocalModel::<f64>::new(d), |lm, y| DynamicsModel::<f64>::local_model(model, y, lm));
            let per_query = t0.elapsed().as_secs_f64() / states.len().max(1) as f64;
            let per_law = time_controller(&prep, model, &config, trajs);
            // On a device engine the controller (and the analytic model) run in-shader: the
            // CPU-timed estimates would not describe them. Learned models are queried on the host.
            let device = run.transfer.is_some();
            // The shadow PD reference queries the model a second time per step, at the shadow.
            let per_step = if prep.control.has_shadow() { 2.0 } else { 1.0 };
            let executed = run.executed as f64;
            let queried = !device || model.is_learned();
            let query = queried.then_some(per_step * per_query * executed);
            let controller = (!device).then_some(per_law * executed);
            (
                run,
                query,
                integration,
                controller,
                queried.then_some(per_query * 1e6),
                (!device).then_some(per_law * 1e6),
            )
        } else {
            let run = timed_run(make(&prep.terms)?.as_mut(), &prep, model, &config, &open_loop, n, 0)?;
            let integration = Some(run.wall);
            (run, None, integration, None, None, None)
        };
        rows.push(BenchRow {
            backend: backend.to_string(),
            system: config.system_label(),
            model: opts.model.name(),
            controller: opts.controller,
            rollouts: n,
            steps,
            wall_seconds: run.wall,
            rollout_steps_per_second: run.executed as f64 / run.wall,
            diverged_fraction: run.diverged as f64 / n as f64,
            integration_seconds: integration,
            model_query_seconds: query,
            controller_seconds: controller,
            model_query_us: query_us,
            controller_us,
            transfer_seconds: run.transfer,
            peak_memory_mib: peak_memory_mib(),
            model_samples: model.sample_count(),
        });
    }
    Ok(rows)
}

impl BenchReport {
    /// A readable table.
    pub fn table(&self) -> String {
        let o = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.3}"));
        let us = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.2}"));
        let mut s = format!(
            "{:<10} {:>9} {:>7} {:>16} {:>9} {:>9} {:>12} {:>11} {:>11} {:>9} {:>11} {:>9} {:>9}\n",
            "backend",
            "rollouts",
            "steps",
            "rollout-steps/s",
            "diverged",
            "wall s",
            "integrate s",
            "model s",
            "control s",
            "query µs",
            "control µs",
            "xfer s",
            "peak MiB"
        );
        for r in &self.rows {
            s.push_str(&format!(
                "{:<10} {:>9} {:>7} {:>16.0} {:>9.3} {:>9.3} {:>12} {:>11} {:>11} {:>9} {:>11} {:>9} {:>9}\n",
                r.backend,
                r.rollouts,
                r.steps,
                r.rollout_steps_per_second,
                r.diverged_fraction,
                r.wall_seconds,
                o(r.integration_seconds),
                o(r.model_query_seconds),
                o(r.controller_seconds),
                us(r.model_query_us),
                us(r.controller_us),
                o(r.transfer_seconds),
                r.peak_memory_mib.map_or("-".into(), |m| format!("{m:.0}")),
            ));
        }
        s
    }
}
