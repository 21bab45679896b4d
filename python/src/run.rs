//! `batch_eval()` and `simulate()`.

use crate::arrays::array2;
use crate::demos::Demos;
use crate::interrupt::{Pool, interruptible};
use crate::promp::ProMP;
use crate::result::Result;
use crate::{err, load_config};
use numpy::PyArray2;
use promp_rollout::config::{Alias, AliasInput, Setting, aliases};
use promp_rollout::eval::{Engines, RunData};
use promp_rollout::tasks;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A Python value as JSON text ([`crate::json_text`]); `key` names it in errors.
fn to_json(key: &str, value: &Bound<'_, PyAny>) -> PyResult<String> {
    crate::json_text(key, value)
}

/// `settings` and the dotted keyword arguments (`**{"control.pd_gain_scale": 1.0}`) as
/// [`Setting`]s, in that order.
fn settings(settings: Option<&Bound<'_, PyDict>>, kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Vec<Setting>> {
    let mut out = Vec::new();
    // Every key of `settings`; of the keyword arguments only the dotted ones.
    for (dict, all) in [(settings, true), (kwargs, false)] {
        let Some(dict) = dict else { continue };
        for (key, value) in dict.iter() {
            let key: String = key.extract()?;
            if !all && !key.contains('.') {
                continue;
            }
            out.push(Setting::from_json(&key, &to_json(&key, &value)?).map_err(err)?);
        }
    }
    Ok(out)
}

/// The keyword arguments named after the flags ([`promp_rollout::config::ALIASES`]); the
/// dotted ones are [`settings`].
fn aliases(kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Vec<(&'static Alias, AliasInput)>> {
    let mut out = Vec::new();
    let Some(kwargs) = kwargs else { return Ok(out) };
    for (key, value) in kwargs.iter() {
        let key: String = key.extract()?;
        if key.contains('.') || (key == "system" && value.cast::<PyDict>().is_ok()) {
            continue;
        }
        let alias = aliases::by_python(&key).ok_or_else(|| {
            err(format!("unknown keyword {key:?}: expected one of {}, or a dotted key", aliases::python_keywords()))
        })?;
        let json = serde_json::from_str(&to_json(&key, &value)?).map_err(|e| err(format!("{key}: {e}")))?;
        out.push((alias, AliasInput::Json(json)));
    }
    Ok(out)
}

/// `promp-rollout batch-eval` from Python: `config` (a dict shaped like the TOML, a path, or
/// `None` for the embedded default), optionally `demos` (a `Demos`, whose grid sets the run's)
/// and `promp` (a `ProMP` to execute instead of fitting one), and keyword arguments named
/// after the flags (system, n_demos, rollouts, model, law, pd, clip, online, online_batch,
/// backend, seed, via=[(t, q[, std]), …], push=(t, [tau, …])). Dotted keys of the TOML set
/// any other key, as `settings={"control.pd_gain_scale": 1.0}` or
/// `**{"demos.torque_noise": 0.0}` (merged after `config`, before the flag-named keywords,
/// like `--set`). `threads` runs it in a pool of its own of that many threads (`None`: the
/// global pool); the numbers do not depend on it. `progress`: a line on stderr for a run that
/// takes a while (`False`: none). Writes no file (see `Result.write`).
#[pyfunction]
#[pyo3(signature = (config=None, demos=None, promp=None, settings=None, threads=None, progress=true, **overrides))]
#[allow(clippy::too_many_arguments)] // the Python signature
pub fn batch_eval(
    py: Python<'_>,
    config: Option<&Bound<'_, PyAny>>,
    demos: Option<&Demos>,
    promp: Option<&ProMP>,
    settings: Option<&Bound<'_, PyDict>>,
    threads: Option<usize>,
    progress: bool,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<Result> {
    let mut c = load_config(config)?;
    c.set(&self::settings(settings, overrides)?).map_err(err)?;
    if let Some(table) = system_table(overrides)? {
        c = crate::with_system(c, Some(&table))?;
    }
    c.apply_aliases(&self::aliases(overrides)?).map_err(err)?;
    let data = RunData { demos: demos.map(|d| d.inner.clone()), promp: promp.map(ProMP::json) };
    let (valid, data) = tasks::prepare_run(c, data).map_err(err)?;
    let pool = Pool::new(threads)?;
    // Rollouts done of the run's total (its baseline and reference runs included, as the CLI
    // counts them); drawn after 0.5 s on a terminal, every 10 s elsewhere.
    let kwargs = PyDict::new(py);
    kwargs.set_item("enabled", progress)?;
    kwargs.set_item("delay", 0.5)?;
    kwargs.set_item("final", false)?;
    let bar = py.import("promp_rollout._progress")?.getattr("Bar")?.call(("batch_eval", "rollouts"), Some(&kwargs))?;
    let ev = interruptible(py, Some(&bar), |watch| {
        pool.install(|| tasks::batch_eval(&valid, data, Engines::Configured, watch))
    });
    bar.call_method0("close")?;
    Ok(Result::new(ev?))
}

/// The `system` keyword of `batch_eval` when it is a `[system]` table (a preset's name is an alias).
fn system_table<'py>(kwargs: Option<&Bound<'py, PyDict>>) -> PyResult<Option<Bound<'py, PyAny>>> {
    let Some(kwargs) = kwargs else { return Ok(None) };
    Ok(kwargs.get_item("system")?.filter(|s| s.cast::<PyDict>().is_ok()))
}

/// The states [steps + 1, 2D] of `system` from `state` (`[q1, dq1, …]`) under the constant
/// `torque` (D), `steps` steps of `dt` (default: the config's 0.01 s) with `substeps` RK4
/// substeps (default 10); what `promp-rollout simulate` prints.
#[pyfunction]
#[pyo3(signature = (system, state, torque, steps, dt=None, substeps=None, config=None))]
#[allow(clippy::too_many_arguments)] // the Python signature
pub fn simulate<'py>(
    py: Python<'py>,
    system: Option<&Bound<'py, PyAny>>,
    state: Vec<f64>,
    torque: Vec<f64>,
    steps: usize,
    dt: Option<f64>,
    substeps: Option<usize>,
    config: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let c = crate::with_system(load_config(config)?, system)?;
    let n = state.len();
    let spec = tasks::SimulateSpec { state, torque, steps, dt, substeps };
    let (states, _) = py.detach(|| tasks::simulate(&c, &spec)).map_err(err)?;
    Ok(array2(py, &states, n))
}
