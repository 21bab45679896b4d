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

/// A Python value as JSON text (what `json.dumps` makes of it); `key` names it in errors.
fn to_json(key: &str, value: &Bound<'_, PyAny>) -> PyResult<String> {
    value
        .py()
        .import("json")?
        .getattr("dumps")?
        .call1((value,))
        .and_then(|j| j.extract())
        .map_err(|e| err(format!("{key}: not a JSON-like value ({e})")))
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
        if key.contains('.') {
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
/// global pool); the numbers do not depend on it. Writes no file (see `Result.write`).
#[pyfunction]
#[pyo3(signature = (config=None, demos=None, promp=None, settings=None, threads=None, **overrides))]
#[allow(clippy::too_many_arguments)] // the Python signature
pub fn batch_eval(
    py: Python<'_>,
    config: Option<&Bound<'_, PyAny>>,
    demos: Option<&Demos>,
    promp: Option<&ProMP>,
    settings: Option<&Bound<'_, PyDict>>,
    threads: Option<usize>,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<Result> {
    let mut c = load_config(config)?;
    c.set(&self::settings(settings, overrides)?).map_err(err)?;
    c.apply_aliases(&self::aliases(overrides)?).map_err(err)?;
    let data = RunData { demos: demos.map(|d| d.inner.clone()), promp: promp.map(ProMP::json) };
    let (valid, data) = tasks::prepare_run(c, data).map_err(err)?;
    let pool = Pool::new(threads)?;
    let ev =
        interruptible(py, None, |watch| pool.install(|| tasks::batch_eval(&valid, data, Engines::Configured, watch)))?;
    Ok(Result::new(ev))
}

/// `config` with the preset `system` (by its Python keyword).
pub(crate) fn with_system(
    mut c: promp_rollout::config::Config,
    system: &str,
) -> PyResult<promp_rollout::config::Config> {
    let alias = aliases::by_python("system").ok_or_else(|| err("no system alias"))?;
    c.apply_aliases(&[(alias, AliasInput::Json(system.into()))]).map_err(err)?;
    Ok(c)
}

/// The states [steps + 1, 2D] of `system` from `state` (`[q1, dq1, …]`) under the constant
/// `torque` (D), `steps` steps of `dt` (default: the config's 0.01 s) with `substeps` RK4
/// substeps (default 10); what `promp-rollout simulate` prints.
#[pyfunction]
#[pyo3(signature = (system, state, torque, steps, dt=None, substeps=None, config=None))]
#[allow(clippy::too_many_arguments)] // the Python signature
pub fn simulate<'py>(
    py: Python<'py>,
    system: &str,
    state: Vec<f64>,
    torque: Vec<f64>,
    steps: usize,
    dt: Option<f64>,
    substeps: Option<usize>,
    config: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let c = with_system(load_config(config)?, system)?;
    let n = state.len();
    let spec = tasks::SimulateSpec { state, torque, steps, dt, substeps };
    let (states, _) = py.detach(|| tasks::simulate(&c, &spec)).map_err(err)?;
    Ok(array2(py, &states, n))
}
