//! The user's own data for `batch-eval`: demonstrations from a CSV (`--demos-file`,
//! `demos.file`) and a ProMP written by `fit` (`--promp`, `promp.file`).
//!
//! A demonstration CSV defines the run's time grid: `time.dt` is its step, `time.duration`
//! its span and `demos.n` its number of demos ([`RunData::load`]). The run works on
//! times relative to the CSV's first time `t₀` (`t − t₀ = k·dt`), so a CSV that starts at
//! any time runs like one that starts at 0; the project's own `demos` output fed back gives
//! the same numbers bit for bit. A ProMP file's basis centres are shifted by its own first
//! time the same way.

use crate::Error;
use crate::config::{Config, ModelKind, ValidConfig};
use crate::demo::Demonstrations;
use crate::promp::{Promp, PrompJson};
use std::path::Path;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum UserDataError {
    #[error("{path}: {reason}")]
    Invalid { path: String, reason: String },
}

fn invalid(path: &str, reason: impl Into<String>) -> Error {
    UserDataError::Invalid { path: path.to_string(), reason: reason.into() }.into()
}

/// Whether `times` is `t₀ + k·dt` for k = 0..steps (to 1e-9·dt).
fn same_grid(times: &[f64], steps: usize, dt: f64) -> bool {
    times.len() == steps && times.iter().enumerate().all(|(k, t)| ((t - times[0]) - k as f64 * dt).abs() <= 1e-9 * dt)
}

/// Demonstrations and a ProMP (in `fit`'s format) a run takes instead of generating and
/// fitting them: given in memory (Python), or read from `demos.file` and `promp.file` by
/// [`RunData::load`], once.
#[derive(Clone, Debug, Default)]
pub struct RunData {
    pub demos: Option<Demonstrations>,
    pub promp: Option<PrompJson>,
}

impl RunData {
    /// Reads the files `config` names that this data does not already hold (data in memory
    /// takes the place of a file), and sets the config's grid, `demos.n` and basis from them
    /// ([`apply_demos`], [`apply_promp`]) so that the config echo tells what ran.
    pub fn load(mut self, config: &mut Config) -> Result<Self, Error> {
        match (&self.demos, config.demos.file.clone()) {
            (Some(_), _) => config.demos.file = None,
            (None, Some(path)) => self.demos = Some(Demonstrations::read_csv(Path::new(&path))?),
            (None, None) => {}
        }
        if let Some(d) = &self.demos {
            apply_demos(config, d);
        }
        match (&self.promp, config.promp.file.clone()) {
            (Some(_), _) => config.promp.file = None,
            (None, Some(path)) => self.promp = Some(read_promp_json(&path)?),
            (None, None) => {}
        }
        if let Some(p) = &self.promp {
            apply_promp(config, p);
        }
        Ok(self)
    }
}

/// Sets `demos.n`, `time.dt` and (when the step count differs) `time.duration` from the
/// grid of `demos` (given in memory, or read from a file).
pub fn apply_demos(config: &mut Config, demos: &Demonstrations) {
    let dt = demos.dt();
    config.demos.n = demos.demos.len();
    config.time.dt = dt;
    if config.time.steps() != demos.steps() {
        config.time.duration = (demos.steps() - 1) as f64 * dt;
    }
}

/// `demos` (named `name` in errors) on the run's relative time grid: checks the system's
/// joints, the grid and that learned models and clipping get motor signals.
pub fn check_demos(config: &ValidConfig, mut demos: Demonstrations, name: &str) -> Result<Demonstrations, Error> {
    let dof = config.system().dof();
    if demos.dof != dof {
        return Err(invalid(name, format!("has {} joints, the system {dof}", demos.dof)));
    }
    let times = config.time.times();
    if !same_grid(&demos.times, times.len(), config.time.dt) {
        return Err(invalid(
            name,
            format!(
                "its time grid ({} steps of {} s) is not the run's ({} steps of time.dt = {} s)",
                demos.steps(),
                demos.dt(),
                times.len(),
                config.time.dt
            ),
        ));
    }
    if !demos.has_controls() {
        if config.model.kind != ModelKind::Analytic {
            return Err(invalid(name, "has no u columns: a learned model needs the demonstrations' motor signals"));
        }
        if config.control.clip {
            return Err(invalid(name, "has no u columns: clipping (control.clip) needs the motor signals"));
        }
    }
    demos.times = times;
    Ok(demos)
}

/// Sets the basis settings (`basis`, `width`, `obs_noise`) from a ProMP in `fit`'s format.
pub fn apply_promp(config: &mut Config, json: &PrompJson) {
    config.promp.basis = json.centres.len();
    config.promp.width = json.width;
    config.promp.obs_noise = json.obs_noise;
}

fn read_promp_json(path: &str) -> Result<PrompJson, Error> {
    let text = crate::files::read_text(Path::new(path)).map_err(|e| invalid(path, format!("cannot read: {e}")))?;
    serde_json::from_str(&text).map_err(|e| invalid(path, format!("not a ProMP written by fit: {e}")))
}

/// The ProMP `json` (in `fit`'s format, named `name` in errors) for a run on `times`
/// (relative, from 0): checks its joints, shapes and time grid, and shifts its centres by its
/// own first time.
pub fn check_promp(config: &ValidConfig, json: PrompJson, name: &str, times: &[f64]) -> Result<Promp, Error> {
    let dof = config.system().dof();
    if json.dof != dof {
        return Err(invalid(name, format!("has {} joints, the system {dof}", json.dof)));
    }
    if json.times.is_empty() || !same_grid(&json.times, times.len(), config.time.dt) {
        return Err(invalid(
            name,
            format!(
                "its time grid ({} steps) is not the run's ({} steps of time.dt = {} s)",
                json.times.len(),
                times.len(),
                config.time.dt
            ),
        ));
    }
    let t0 = json.times[0];
    let mut promp = Promp::from_json(&json).map_err(|e| invalid(name, e.to_string()))?;
    for c in &mut promp.basis.centres {
        *c -= t0;
    }
    // A mean no movement has would run to a batch of diverged rollouts.
    let (mean, std) = promp.state_marginals(times);
    let max = crate::limits::MAX_MAGNITUDE;
    for (k, (m, s)) in mean.iter().zip(&std).enumerate() {
        if let Some(v) = m.iter().chain(s).find(|v| v.is_nan() || v.abs() > max) {
            return Err(invalid(
                name,
                format!(
                    "its state mean or standard deviation is {v:e} at t = {} s, beyond ±{max:e}: no movement (check the file's units)",
                    json.times[k]
                ),
            ));
        }
    }
    Ok(promp)
}

/// The error of a ProMP file `name` whose state covariance is singular at run time `t`: the
/// fitted ProMP's advice (raise `promp.obs_noise`) cannot work, the file's value overrides it.
pub fn singular_promp_file(name: &str, t: f64, obs_noise: f64) -> Error {
    invalid(
        name,
        format!(
            "its state covariance Σ_t is singular at t = {t} s (obs_noise {obs_noise:e} with a rank-deficient Σ_w there): set obs_noise > 0 in the file (it overrides promp.obs_noise)"
        ),
    )
}
