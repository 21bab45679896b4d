//! `batch_eval()`, its `Result`, and `simulate()`.

use crate::arrays::{array2, array3};
use crate::demos::Demos;
use crate::promp::ProMP;
use crate::{err, load_config, parse_name};
use numpy::{PyArray2, PyArray3};
use promp_rollout::config::{Overrides, Setting, ViaPoint};
use promp_rollout::eval::{self, Evaluation, RunData, Silent};
use promp_rollout::limits::check_memory;
use promp_rollout::{tasks, userdata};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// The keyword overrides of `batch_eval`, by `batch-eval`'s flag names.
const OVERRIDES: &str = "system, n_demos, rollouts, model, law, pd, clip, online, online_batch, backend, seed, via";

/// `settings` and the dotted keyword arguments (`**{"control.pd_gain_scale": 1.0}`) as
/// [`Setting`]s, in that order.
fn settings(settings: Option<&Bound<'_, PyDict>>, kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Vec<Setting>> {
    let mut out = Vec::new();
    // Every key of `settings`; of the keyword arguments only the dotted ones.
    for (dict, all) in [(settings, true), (kwargs, false)] {
        let Some(dict) = dict else { continue };
        let dumps = dict.py().import("json")?.getattr("dumps")?;
        for (key, value) in dict.iter() {
            let key: String = key.extract()?;
            if !all && !key.contains('.') {
                continue;
            }
            let json: String = dumps
                .call1((value,))
                .and_then(|j| j.extract())
                .map_err(|e| err(format!("{key}: not a JSON-like value ({e})")))?;
            out.push(Setting::from_json(&key, &json).map_err(err)?);
        }
    }
    Ok(out)
}

fn overrides(kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Overrides> {
    let mut o = Overrides::default();
    let Some(kwargs) = kwargs else { return Ok(o) };
    for (key, value) in kwargs.iter() {
        let key: String = key.extract()?;
        if key.contains('.') {
            continue; // a dotted setting (see `settings`)
        }
        let name = |v: &Bound<'_, PyAny>| v.extract::<String>().map_err(|_| err(format!("{key} must be a string")));
        let bad = |_| err(format!("{key} has the wrong type"));
        match key.as_str() {
            "system" => o.system = Some(parse_name("system", &name(&value)?)?),
            "n_demos" => o.demos = Some(value.extract().map_err(bad)?),
            "rollouts" => o.rollouts = Some(value.extract().map_err(bad)?),
            "model" => o.model = Some(parse_name("model", &name(&value)?)?),
            "law" => o.law = Some(parse_name("law", &name(&value)?)?),
            "pd" => o.pd = Some(value.extract().map_err(bad)?),
            "clip" => o.clip = Some(value.extract().map_err(bad)?),
            "online" => o.online = Some(value.extract().map_err(bad)?),
            "online_batch" => o.online_batch = Some(value.extract().map_err(bad)?),
            "backend" => o.backend = Some(parse_name("backend", &name(&value)?)?),
            "seed" => o.seed = Some(value.extract().map_err(bad)?),
            "via" => {
                // A list of (t, q) or (t, q, std).
                let points: Vec<Bound<'_, PyAny>> = value.extract().map_err(bad)?;
                for p in points {
                    let v = if let Ok((t, q, std)) = p.extract::<(f64, Vec<f64>, f64)>() {
                        ViaPoint { t, q, std }
                    } else {
                        let (t, q) = p
                            .extract::<(f64, Vec<f64>)>()
                            .map_err(|_| err("via: each via-point is (t, q) or (t, q, std)"))?;
                        ViaPoint { t, q, std: ViaPoint::DEFAULT_STD }
                    };
                    o.via.push(v);
                }
            }
            other => return Err(err(format!("unknown override {other:?}: expected one of {OVERRIDES}"))),
        }
    }
    Ok(o)
}

/// What `batch_eval` produced: `summary` (the dict `summary.json` holds), `rollouts`
/// [R, T, 2D] (states `[q1, dq1, …]`) and `controls` [R, T − 1, D] of the first R =
/// `output.csv_rollouts` rollouts (NaN after a rollout diverged).
#[pyclass(module = "promp_rollout", name = "Result")]
pub struct Result {
    ev: Evaluation,
}

#[pymethods]
impl Result {
    /// The run's `summary.json` as a dict.
    #[getter]
    fn summary(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        let text = self.ev.summary_json().map_err(err)?;
        Ok(py.import("json")?.call_method1("loads", (text,))?.unbind())
    }

    /// States [R, T, 2D] of the recorded rollouts.
    #[getter]
    fn rollouts(&self, py: Python<'_>) -> Py<PyArray3<f64>> {
        let n = 2 * self.ev.dof;
        let v: Vec<Vec<Vec<f64>>> =
            self.ev.main.trajectories.iter().map(|t| t.states.chunks(n).map(<[f64]>::to_vec).collect()).collect();
        array3(py, &v, n).unbind()
    }

    /// Applied signals [R, T − 1, D] of the recorded rollouts.
    #[getter]
    fn controls(&self, py: Python<'_>) -> Py<PyArray3<f64>> {
        let d = self.ev.dof;
        let v: Vec<Vec<Vec<f64>>> =
            self.ev.main.trajectories.iter().map(|t| t.controls.chunks(d).map(<[f64]>::to_vec).collect()).collect();
        array3(py, &v, d).unbind()
    }

    /// Writes what `batch-eval` writes (summary.json, rollouts.csv, distribution.svg, …) into
    /// `out` (created if needed); returns the paths.
    fn write(&self, out: PathBuf) -> PyResult<Vec<PathBuf>> {
        self.ev.write_outputs(&out).map_err(err)
    }

    fn __repr__(&self) -> String {
        let m = &self.ev.main.metrics;
        let dist = m.dist_error.map_or("None".to_string(), |v| format!("{v:.4}"));
        format!(
            "Result(model={:?}, rollouts={}, dist_error={dist}, diverged_fraction={})",
            self.ev.main.model, m.rollouts, m.diverged_fraction
        )
    }
}

/// `promp-rollout batch-eval` from Python: `config` (a dict shaped like the TOML, a path, or
/// `None` for the embedded default), optionally `demos` (a `Demos`, whose grid sets the run's)
/// and `promp` (a `ProMP` to execute instead of fitting one), and keyword overrides named
/// after the flags (system, n_demos, rollouts, model, law, pd, clip, online, online_batch,
/// backend, seed, via=[(t, q[, std]), …]). Dotted keys of the TOML set any other key, as
/// `settings={"control.pd_gain_scale": 1.0}` or `**{"demos.torque_noise": 0.0}` (merged after
/// `config`, before the flag-named overrides, like `--set`). Writes no file (see `Result.write`).
#[pyfunction]
#[pyo3(signature = (config=None, demos=None, promp=None, settings=None, **overrides))]
pub fn batch_eval(
    py: Python<'_>,
    config: Option<&Bound<'_, PyAny>>,
    demos: Option<&Demos>,
    promp: Option<&ProMP>,
    settings: Option<&Bound<'_, PyDict>>,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<Result> {
    let mut c = load_config(config)?;
    c.set(&self::settings(settings, overrides)?).map_err(err)?;
    c.apply(&self::overrides(overrides)?).map_err(err)?;
    let mut data = RunData::default();
    if let Some(d) = demos {
        userdata::apply_demos(&mut c, &d.inner);
        data.demos = Some(d.inner.clone());
    }
    if let Some(p) = promp {
        let json = p.json();
        userdata::apply_promp(&mut c, &json);
        data.promp = Some(json);
    }
    let valid = c.validate().map_err(err)?;
    check_memory("this batch-eval", tasks::batch_eval_bytes(&valid)).map_err(err)?;
    let ev = py.detach(|| eval::batch_eval_data(&c, data, &Silent)).map_err(err)?;
    Ok(Result { ev })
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
    let mut c = load_config(config)?;
    c.apply(&Overrides { system: Some(parse_name("system", system)?), ..Default::default() }).map_err(err)?;
    let n = state.len();
    let spec = tasks::SimulateSpec { state, torque, steps, dt, substeps };
    let (states, _) = py.detach(|| tasks::simulate(&c, &spec)).map_err(err)?;
    Ok(array2(py, &states, n))
}
