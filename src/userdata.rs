//! The user's own data for `batch-eval`: demonstrations from a CSV (`--demos-file`,
//! `demos.file`) and a ProMP written by `fit` (`--promp`, `promp.file`).
//!
//! A demonstration CSV defines the run's time grid: `time.dt` is its step, `time.duration`
//! its span and `demos.n` its number of demos ([`apply_demos_file`]). The run works on
//! times relative to the CSV's first time `t₀` (`t − t₀ = k·dt`), so a CSV that starts at
//! any time runs like one that starts at 0; the project's own `demos` output fed back gives
//! the same numbers bit for bit. A ProMP file's basis centres are shifted by its own first
//! time the same way.

use crate::Error;
use crate::config::{Config, ModelKind, ValidConfig};
use crate::demo::Demonstrations;
use crate::promp::{Basis, Promp, PrompJson};
use nalgebra::{DMatrix, DVector};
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

/// Sets `demos.file`, `demos.n`, `time.dt` and (when the step count differs)
/// `time.duration` from the CSV at `path`.
pub fn apply_demos_file(config: &mut Config, path: &str) -> Result<(), Error> {
    let demos = Demonstrations::read_csv(Path::new(path))?;
    let dt = demos.dt();
    config.demos.file = Some(path.to_string());
    config.demos.n = demos.demos.len();
    config.time.dt = dt;
    if config.time.steps() != demos.steps() {
        config.time.duration = (demos.steps() - 1) as f64 * dt;
    }
    Ok(())
}

/// The demonstrations of the CSV at `path` on the run's relative time grid; checks the
/// system's joints, the grid and that learned models and clipping get motor signals.
pub fn demos_for_run(config: &ValidConfig, path: &str) -> Result<Demonstrations, Error> {
    let mut demos = Demonstrations::read_csv(Path::new(path))?;
    let dof = config.system().dof();
    if demos.dof != dof {
        return Err(invalid(path, format!("has {} joints, the system {dof}", demos.dof)));
    }
    let times = config.time.times();
    if !same_grid(&demos.times, times.len(), config.time.dt) {
        return Err(invalid(
            path,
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
            return Err(invalid(path, "has no u columns: a learned model needs the demonstrations' motor signals"));
        }
        if config.control.clip {
            return Err(invalid(path, "has no u columns: clipping (control.clip) needs the motor signals"));
        }
    }
    demos.times = times;
    Ok(demos)
}

/// Sets `promp.file` and the basis settings (`basis`, `width`, `obs_noise`) from the ProMP
/// JSON at `path`, so the config echo tells what ran.
pub fn apply_promp_file(config: &mut Config, path: &str) -> Result<(), Error> {
    let json = read_promp_json(path)?;
    config.promp.file = Some(path.to_string());
    config.promp.basis = json.centres.len();
    config.promp.width = json.width;
    config.promp.obs_noise = json.obs_noise;
    Ok(())
}

fn read_promp_json(path: &str) -> Result<PrompJson, Error> {
    let text = std::fs::read_to_string(path).map_err(|e| invalid(path, format!("cannot read: {e}")))?;
    serde_json::from_str(&text).map_err(|e| invalid(path, format!("not a ProMP written by fit: {e}")))
}

/// The ProMP of the JSON at `path` for a run on `times` (relative, from 0): checks its
/// joints, shapes and time grid, and shifts its centres by its own first time.
pub fn promp_for_run(config: &ValidConfig, path: &str, times: &[f64]) -> Result<Promp, Error> {
    let json = read_promp_json(path)?;
    let (dof, m) = (config.system().dof(), json.centres.len());
    if json.dof != dof {
        return Err(invalid(path, format!("has {} joints, the system {dof}", json.dof)));
    }
    if m < 2 || json.basis != m {
        return Err(invalid(path, format!("basis = {} does not match its {m} centres", json.basis)));
    }
    let dm = dof * m;
    if json.mu_w.len() != dm || json.sigma_w.len() != dm || json.sigma_w.iter().any(|r| r.len() != dm) {
        return Err(invalid(path, format!("mu_w and sigma_w must have {dm} = dof × basis entries per row")));
    }
    if !(json.width.is_finite() && json.width > 0.0 && json.obs_noise.is_finite() && json.obs_noise >= 0.0) {
        return Err(invalid(path, "width must be > 0 and obs_noise >= 0"));
    }
    if json.times.is_empty() || !same_grid(&json.times, times.len(), config.time.dt) {
        return Err(invalid(
            path,
            format!(
                "its time grid ({} steps) is not the run's ({} steps of time.dt = {} s)",
                json.times.len(),
                times.len(),
                config.time.dt
            ),
        ));
    }
    let t0 = json.times[0];
    let basis = Basis { centres: json.centres.iter().map(|c| c - t0).collect(), width: json.width };
    let promp = Promp {
        basis,
        dof,
        mu_w: DVector::from_vec(json.mu_w),
        sigma_w: DMatrix::from_fn(dm, dm, |i, j| json.sigma_w[i][j]),
        obs_noise: json.obs_noise,
    };
    promp.check_finite()?;
    Ok(promp)
}
