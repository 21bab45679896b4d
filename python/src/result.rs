//! `Result`: what `batch_eval` produced, and what a pickle of it keeps.

use crate::arrays::array3;
use crate::err;
use numpy::ndarray::Array3;
use numpy::{PyArray3, PyReadonlyArray3};
use promp_rollout::eval::Evaluation;
use pyo3::prelude::*;
use pyo3::types::PyTuple;
use std::path::PathBuf;

enum Inner {
    /// The run itself.
    Run(Box<Evaluation>),
    /// Restored from a pickle: the summary's JSON text and the recorded arrays.
    Restored { summary: String, rollouts: Array3<f64>, controls: Array3<f64> },
}

/// What `batch_eval` produced: `summary` (the dict `summary.json` holds), `rollouts`
/// [R, T, 2D] (states `[q1, dq1, …]`) and `controls` [R, T − 1, D] of the first R =
/// `output.csv_rollouts` rollouts (NaN after a rollout diverged). Pickles as its summary and
/// these arrays.
#[pyclass(module = "promp_rollout", name = "Result")]
pub struct Result {
    inner: Inner,
}

impl Result {
    pub fn new(ev: Evaluation) -> Self {
        Self { inner: Inner::Run(Box::new(ev)) }
    }

    fn summary_text(&self) -> PyResult<String> {
        match &self.inner {
            Inner::Run(ev) => ev.summary_json().map_err(err),
            Inner::Restored { summary, .. } => Ok(summary.clone()),
        }
    }
}

#[pymethods]
impl Result {
    /// The run's `summary.json` as a dict.
    #[getter]
    fn summary(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        Ok(py.import("json")?.call_method1("loads", (self.summary_text()?,))?.unbind())
    }

    /// States [R, T, 2D] of the recorded rollouts.
    #[getter]
    fn rollouts(&self, py: Python<'_>) -> Py<PyArray3<f64>> {
        match &self.inner {
            Inner::Run(ev) => {
                let n = 2 * ev.dof;
                let v: Vec<Vec<Vec<f64>>> =
                    ev.main.trajectories.iter().map(|t| t.states.chunks(n).map(<[f64]>::to_vec).collect()).collect();
                array3(py, &v, n).unbind()
            }
            Inner::Restored { rollouts, .. } => PyArray3::from_array(py, rollouts).unbind(),
        }
    }

    /// Applied signals [R, T − 1, D] of the recorded rollouts.
    #[getter]
    fn controls(&self, py: Python<'_>) -> Py<PyArray3<f64>> {
        match &self.inner {
            Inner::Run(ev) => {
                let d = ev.dof;
                let v: Vec<Vec<Vec<f64>>> =
                    ev.main.trajectories.iter().map(|t| t.controls.chunks(d).map(<[f64]>::to_vec).collect()).collect();
                array3(py, &v, d).unbind()
            }
            Inner::Restored { controls, .. } => PyArray3::from_array(py, controls).unbind(),
        }
    }

    /// Writes what `batch-eval` writes (summary.json, rollouts.csv, distribution.svg, …) into
    /// `out` (created if needed); returns the paths.
    fn write(&self, out: PathBuf) -> PyResult<Vec<PathBuf>> {
        match &self.inner {
            Inner::Run(ev) => ev.write_outputs(&out).map_err(err),
            Inner::Restored { .. } => Err(err(
                "write: this Result was unpickled, which keeps its summary and recorded rollouts only; write it \
                 in the process that ran batch_eval (or run it again: the same config gives the same numbers)",
            )),
        }
    }

    /// A `Result` from what [`Result::__reduce__`] saved.
    #[staticmethod]
    fn _restore(summary: String, rollouts: PyReadonlyArray3<'_, f64>, controls: PyReadonlyArray3<'_, f64>) -> Self {
        let (rollouts, controls) = (rollouts.as_array().to_owned(), controls.as_array().to_owned());
        Self { inner: Inner::Restored { summary, rollouts, controls } }
    }

    /// Pickling: `Result._restore(summary JSON text, rollouts, controls)`.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let this = slf.borrow();
        let restore = py.get_type::<Self>().getattr("_restore")?;
        let args = (this.summary_text()?, this.rollouts(py), this.controls(py));
        PyTuple::new(py, [restore.into_any(), args.into_pyobject(py)?.into_any()])
    }

    fn __repr__(&self) -> String {
        match &self.inner {
            Inner::Run(ev) => {
                let m = &ev.main.metrics;
                let dist = m.dist_error.map_or("None".to_string(), |v| format!("{v:.4}"));
                format!(
                    "Result(model={:?}, rollouts={}, dist_error={dist}, diverged_fraction={})",
                    ev.main.model, m.rollouts, m.diverged_fraction
                )
            }
            Inner::Restored { summary, rollouts, .. } => {
                let s: serde_json::Value = serde_json::from_str(summary).unwrap_or_default();
                let dist = s["dist_error"].as_f64().map_or("None".to_string(), |v| format!("{v:.4}"));
                format!(
                    "Result(model={:?}, rollouts={}, dist_error={dist}, diverged_fraction={}, unpickled, {} recorded)",
                    s["model"].as_str().unwrap_or("?"),
                    s["rollouts"],
                    s["diverged_fraction"].as_f64().unwrap_or(f64::NAN),
                    rollouts.shape()[0]
                )
            }
        }
    }
}
