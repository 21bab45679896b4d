//! The library's front door: the one-call tasks behind `batch-eval`, `demos`, `fit` and
//! `simulate`, shared by the command line, the Python package, `reproduce` and `bench`. Each
//! checks its inputs and resources (memory, step counts) once, with the CLI's messages, then
//! runs.
//!
//! A run is [`prepare_run`] (the user's files read once, the config validated, the memory
//! checked) then [`batch_eval`]; [`run`] is both.

use crate::Error;
use crate::config::{Backend, Config, ConfigError, ValidConfig};
use crate::demo::Demonstrations;
use crate::eval::{Engines, Evaluation, OFFLINE_BATCH, Prepared, Progress, RunData};
use crate::limits::{self, MAX_STEPS, MAX_SUBSTEPS, check_memory};
use crate::promp::{Promp, PrompError};
use std::time::Instant;

/// A bad argument, named by its command-line flag.
pub fn usage(key: &'static str, reason: &str) -> Error {
    Error::Config(ConfigError::Invalid { key, reason: reason.to_string() })
}

/// The demonstrations of `config` (validated; its `demos.n`, system and seed).
pub fn demonstrations(config: &Config) -> Result<Demonstrations, Error> {
    let valid = config.validate()?;
    let n = config.demos.n;
    check_memory(
        format!("generating {n} demonstrations"),
        limits::demos_bytes(n, config.time.steps(), valid.system().dof(), true),
    )?;
    let demos = crate::eval::generate_demos(&valid);
    demos.check_finite()?;
    Ok(demos)
}

/// The ProMP fitted to `demos` with `promp`'s basis (`basis` functions of `width`, centres
/// uniform on the demonstrations' own span `[t₀, t_end]` in their absolute times), ridge and
/// observation noise ([`crate::eval::fit_promp`]), after its memory check.
pub fn fit(demos: &Demonstrations, promp: &crate::config::PrompConfig) -> Result<Promp, Error> {
    let mut c = Config::embedded();
    c.promp = crate::config::PrompConfig { file: None, via: Vec::new(), ..promp.clone() };
    c.validate()?;
    let (m, t, d) = (promp.basis, demos.times.len(), demos.dof);
    check_memory(format!("a fit with {m} basis functions"), limits::fit_bytes(m, t, d, demos.demos.len()))?;
    let fitted = crate::eval::fit_promp(demos, promp)?;
    fitted.check_finite()?;
    let (mean, std) = fitted.state_marginals(&demos.times);
    if !mean.iter().chain(&std).flatten().all(|v| v.is_finite()) {
        return Err(PrompError::NonFinite { what: "state mean or standard deviation" }.into());
    }
    Ok(fitted)
}

/// A run's inputs checked once: `data` completed from the files `config` names (read once),
/// their grid and basis set in the config, the config validated and the whole run's memory
/// estimate checked. What [`batch_eval`] takes.
pub fn prepare_run(mut config: Config, data: RunData) -> Result<(ValidConfig, RunData), Error> {
    let data = data.load(&mut config)?;
    let valid = config.validate()?;
    check_memory("this batch-eval", batch_eval_bytes(&valid))?;
    Ok((valid, data))
}

/// `batch-eval`: the run of `config` on `data` ([`prepare_run`]'s), then its analytic
/// baseline and reference, on `engine`; the one way into a run.
pub fn batch_eval(
    config: &ValidConfig,
    data: RunData,
    engine: Engines,
    progress: &dyn Progress,
) -> Result<Evaluation, Error> {
    let started = Instant::now();
    let prep = Prepared::new(config, data)?;
    let mut model = prep.model_reporting(config, progress)?;
    let fit_seconds = started.elapsed().as_secs_f64();
    // `auto` runs what only the CPU engines can on the CPU.
    let cpu_only = config.control.cpu_only().is_some();
    let backend = if cpu_only { Backend::Cpu } else { config.rollouts.backend };
    let configured = |t: &_| crate::eval::configured_engine(backend, t);
    let make = match engine {
        Engines::Configured => &configured,
        Engines::With(make) => make,
    };
    let mut ev = crate::eval::evaluate(config, &prep, &prep.control, &mut model, make, progress)?;
    // The whole run, the fit included (evaluate's own clock starts at the rollouts).
    (ev.fit_seconds, ev.wall_seconds) = (fit_seconds, started.elapsed().as_secs_f64());
    Ok(ev)
}

/// [`prepare_run`] then [`batch_eval`] on `config` alone (no data in memory).
pub fn run(config: &Config, engine: Engines, progress: &dyn Progress) -> Result<Evaluation, Error> {
    let (valid, data) = prepare_run(config.clone(), RunData::default())?;
    batch_eval(&valid, data, engine, progress)
}

/// How `simulate` steps: `None` keeps the config's `time.dt` and `time.substeps`.
#[derive(Clone, Debug, Default)]
pub struct SimulateSpec {
    /// State `[q1, q̇1, …]` (2D).
    pub state: Vec<f64>,
    /// Torque per joint, held constant (D).
    pub torque: Vec<f64>,
    pub steps: usize,
    pub dt: Option<f64>,
    pub substeps: Option<usize>,
}

/// The states `y_0..y_steps` of `config`'s system from `spec.state` under the constant torque,
/// exactly `steps` steps of `dt` (the config's `time.duration` does not apply); with the
/// resolved `dt`.
pub fn simulate(config: &Config, spec: &SimulateSpec) -> Result<(Vec<Vec<f64>>, f64), Error> {
    let mut c = config.clone();
    if let Some(dt) = spec.dt {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(usage("--dt", &format!("must be a positive number, got {dt}")));
        }
        c.time.dt = dt;
    }
    if let Some(s) = spec.substeps {
        if s == 0 || s > MAX_SUBSTEPS {
            return Err(usage("--substeps", &format!("must be 1 to {MAX_SUBSTEPS}, got {s}")));
        }
        c.time.substeps = s;
    }
    if spec.steps == 0 || spec.steps > MAX_STEPS {
        return Err(usage("--steps", &format!("must be 1 to {MAX_STEPS}, got {}", spec.steps)));
    }
    c.time.duration = c.time.dt * spec.steps as f64;
    if !c.time.duration.is_finite() {
        return Err(usage("--dt", "--dt × --steps must be finite"));
    }
    let valid = c.validate()?;
    let sys = valid.system();
    let (n, d) = (sys.state_dim(), sys.dof());
    let name = c.system_label();
    if spec.state.len() != n {
        return Err(usage("--state", &format!("{name} needs {n} values q1,dq1,…")));
    }
    if spec.torque.len() != d {
        return Err(usage("--torque", &format!("{name} needs {d} values")));
    }
    if spec.state.iter().chain(&spec.torque).any(|v| !v.is_finite()) {
        return Err(usage("--state/--torque", "values must be finite"));
    }
    check_memory("simulate's output", limits::simulate_bytes(spec.steps, n))?;
    let states = crate::system::simulate(sys, &spec.state, &spec.torque, c.time.dt, c.time.substeps, spec.steps)?;
    Ok((states, c.time.dt))
}

/// Memory estimate of a whole `batch-eval` run (demonstrations, fit, per-time terms,
/// rollout batches and, online, every sample kept in the model).
pub fn batch_eval_bytes(c: &ValidConfig) -> f64 {
    let (t, d, nd) = (c.time.steps(), c.system().dof(), c.demos.n);
    let n = c.rollouts.n;
    let batch = if c.rollouts.online { c.rollouts.online_batch.min(n) } else { n.min(OFFLINE_BATCH) };
    let record = c.output.csv_rollouts.max(c.output.figure_rollouts).min(n);
    let online = if c.rollouts.online { n } else { 0 };
    let terms = t as f64 * 8.0 * (8.0 * (2 * d * 2 * d) as f64 + 4.0 * (2 * d * d * c.promp.basis) as f64);
    limits::demos_bytes(nd, t, d, false)
        + 2.0 * limits::fit_bytes(c.promp.basis, t, d, nd)
        + terms
        + limits::rollout_bytes(batch, t, d, record, online + nd)
}
