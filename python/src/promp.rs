//! `ProMP` and `fit()`: the learned distribution, its marginals, samples, conditioning and
//! JSON in `promp-rollout fit`'s format.

use crate::arrays::{array2, array3};
use crate::demos::Demos;
use crate::err;
use numpy::ndarray::Array3;
use numpy::{PyArray1, PyArray2, PyArray3};
use promp_rollout::config::{Config, ViaPoint};
use promp_rollout::promp::{Promp, PrompJson};
use promp_rollout::rng::Rng;
use promp_rollout::tasks;
use pyo3::prelude::*;
use pyo3::types::PyTuple;

/// A ProMP over the positions of D joints: `N(μ_w, Σ_w)` over basis weights, on the time
/// grid `t` of the demonstrations it was fitted to.
#[pyclass(module = "promp_rollout", name = "ProMP")]
#[derive(Clone)]
pub struct ProMP {
    pub promp: Promp,
    pub times: Vec<f64>,
    pub ridge: f64,
}

/// A time argument: one time, or an array of them.
enum Times {
    One(f64),
    Many(Vec<f64>),
}

fn times(t: &Bound<'_, PyAny>) -> PyResult<Times> {
    if let Ok(x) = t.extract::<f64>() {
        if !x.is_finite() {
            return Err(err(format!("t must be finite, got {x}")));
        }
        return Ok(Times::One(x));
    }
    let v = crate::arrays::floats("t", t, 1, "[len(t)]")
        .map_err(|e| {
            err(format!("t must be a number or {}", e.value(t.py()).to_string().trim_start_matches("t must be ")))
        })?
        .array
        .as_array()
        .iter()
        .copied()
        .collect::<Vec<f64>>();
    if !v.iter().all(|x| x.is_finite()) {
        return Err(err("t must be finite"));
    }
    Ok(Times::Many(v))
}

impl ProMP {
    /// The position mean (D) and covariance (D × D, with σ_y² I) at `t`.
    fn positions(&self, t: f64) -> (Vec<f64>, Vec<Vec<f64>>) {
        let d = self.promp.dof;
        let (mean, cov) = (self.promp.state_mean(t), self.promp.state_cov(t));
        ((0..d).map(|i| mean[2 * i]).collect(), (0..d).map(|i| (0..d).map(|j| cov[(2 * i, 2 * j)]).collect()).collect())
    }

    /// `f(t)` (D values) as [D] for one time, [len(t), D] for an array.
    fn per_time<'py>(
        &self,
        py: Python<'py>,
        t: &Bound<'py, PyAny>,
        f: impl Fn(f64) -> Vec<f64>,
    ) -> PyResult<Py<PyAny>> {
        let d = self.promp.dof;
        Ok(match times(t)? {
            Times::One(x) => PyArray1::from_vec(py, f(x)).into_any().unbind(),
            Times::Many(v) => array2(py, &v.iter().map(|&x| f(x)).collect::<Vec<_>>(), d).into_any().unbind(),
        })
    }
}

#[pymethods]
impl ProMP {
    /// Mean of the positions: [D] at one time, [len(t), D] for an array of times.
    fn mean<'py>(&self, py: Python<'py>, t: &Bound<'py, PyAny>) -> PyResult<Py<PyAny>> {
        self.per_time(py, t, |x| self.positions(x).0)
    }

    /// Standard deviation of the positions (with the observation noise σ_y): [D] or [len(t), D].
    fn std<'py>(&self, py: Python<'py>, t: &Bound<'py, PyAny>) -> PyResult<Py<PyAny>> {
        self.per_time(py, t, |x| {
            let c = self.positions(x).1;
            (0..c.len()).map(|i| c[i][i].max(0.0).sqrt()).collect()
        })
    }

    /// Covariance of the positions (with σ_y² I): [D, D] at one time, [len(t), D, D] for an array.
    fn cov<'py>(&self, py: Python<'py>, t: &Bound<'py, PyAny>) -> PyResult<Py<PyAny>> {
        let d = self.promp.dof;
        Ok(match times(t)? {
            Times::One(x) => array2(py, &self.positions(x).1, d).into_any().unbind(),
            Times::Many(v) => {
                let flat: Vec<f64> = v.iter().flat_map(|&x| self.positions(x).1.into_iter().flatten()).collect();
                // Invariant: `positions` gives d × d per time.
                let arr = Array3::from_shape_vec((v.len(), d, d), flat).expect("d × d per time");
                PyArray3::from_owned_array(py, arr).into_any().unbind()
            }
        })
    }

    /// `n` position trajectories [n, T, D] on `t`, of weights drawn from `N(μ_w, Σ_w)` (without
    /// the observation noise); the same `seed` gives the same samples.
    #[pyo3(signature = (n, seed=1))]
    fn sample(&self, py: Python<'_>, n: usize, seed: u64) -> PyResult<Py<PyArray3<f64>>> {
        if n == 0 {
            return Err(err("sample: n must be at least 1"));
        }
        // The nested rows and the array they are copied into.
        let bytes = 2.0 * 8.0 * n as f64 * self.times.len() as f64 * self.promp.dof as f64;
        promp_rollout::limits::check_memory(format!("sample({n})"), bytes).map_err(err)?;
        let s = py.detach(|| self.promp.sample(&self.times, n, Rng::new(seed)));
        Ok(array3(py, &s, self.promp.dof).unbind())
    }

    /// The ProMP conditioned on observing the positions `q` (D values) at time `t` with noise
    /// `N(0, std² I)` (the Gaussian conditional of the weights).
    // The text signature shows the default's value (the constant's expression shows as `...`).
    #[pyo3(signature = (t, q, std=ViaPoint::DEFAULT_STD), text_signature = "($self, t, q, std=0.001)")]
    fn condition(&self, t: f64, q: Vec<f64>, std: f64) -> PyResult<ProMP> {
        if !(t.is_finite() && q.iter().all(|v| v.is_finite()) && std.is_finite() && std >= 0.0) {
            return Err(err("t and q must be finite and std >= 0"));
        }
        let (t0, t1) = (self.times[0], self.times[self.times.len() - 1]);
        if !(t0..=t1).contains(&t) {
            return Err(err(format!("condition: t = {t} is outside the ProMP's time grid [{t0}, {t1}]")));
        }
        let promp = self.promp.condition(t, &q, std).map_err(err)?;
        Ok(ProMP { promp, ..self.clone() })
    }

    /// The JSON `promp-rollout fit` writes (basis, μ_w, Σ_w, per-step state mean and std).
    fn to_json(&self) -> PyResult<String> {
        serde_json::to_string_pretty(&self.json()).map_err(err)
    }

    /// A ProMP from `fit`'s JSON text.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<ProMP> {
        let json: PrompJson =
            serde_json::from_str(text).map_err(|e| err(format!("not a ProMP written by fit: {e}")))?;
        let promp = Promp::from_json(&json).map_err(err)?;
        if json.times.is_empty() {
            return Err(err("not a ProMP written by fit: times is empty"));
        }
        Ok(ProMP { promp, times: json.times, ridge: json.ridge })
    }

    /// Pickling: `ProMP.from_json(to_json())` (fit's JSON keeps every number exactly).
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let from_json = py.get_type::<Self>().getattr("from_json")?;
        let args = (slf.borrow().to_json()?,).into_pyobject(py)?;
        PyTuple::new(py, [from_json.into_any(), args.into_any()])
    }

    /// Times [T] of the grid it was fitted on, s.
    #[getter]
    fn t<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.times.clone())
    }

    /// Joints D.
    #[getter]
    fn dof(&self) -> usize {
        self.promp.dof
    }

    /// Mean weights μ_w [D·M] (joint-major).
    #[getter]
    fn mu_w<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.promp.mu_w.iter().copied().collect())
    }

    /// Weight covariance Σ_w [D·M, D·M].
    #[getter]
    fn sigma_w<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let s = &self.promp.sigma_w;
        array2(py, &(0..s.nrows()).map(|i| s.row(i).iter().copied().collect()).collect::<Vec<_>>(), s.ncols())
    }

    fn __repr__(&self) -> String {
        format!(
            "ProMP(dof={}, basis={}, width={}, steps={})",
            self.promp.dof,
            self.promp.basis.len(),
            self.promp.basis.width,
            self.times.len()
        )
    }
}

impl ProMP {
    pub fn json(&self) -> PrompJson {
        self.promp.to_json(&self.times, self.ridge)
    }
}

/// Fits a ProMP to the positions of `demos`: `basis` Gaussian basis functions of `width` (s²)
/// with centres uniform on the demonstrations' span, ridge `ridge`, observation noise
/// `obs_noise` (rad); each `None` takes `[promp]` of configs/default.toml. What
/// `promp-rollout fit` does.
#[pyfunction]
#[pyo3(signature = (demos, basis=None, width=None, ridge=None, obs_noise=None))]
pub fn fit(
    py: Python<'_>,
    demos: &Demos,
    basis: Option<usize>,
    width: Option<f64>,
    ridge: Option<f64>,
    obs_noise: Option<f64>,
) -> PyResult<ProMP> {
    let mut p = Config::embedded().promp;
    p.basis = basis.unwrap_or(p.basis);
    p.width = width.unwrap_or(p.width);
    p.ridge = ridge.unwrap_or(p.ridge);
    p.obs_noise = obs_noise.unwrap_or(p.obs_noise);
    let ridge = p.ridge;
    let d = &demos.inner;
    let promp = py.detach(|| tasks::fit(d, &p)).map_err(err)?;
    Ok(ProMP { promp, times: d.times.clone(), ridge })
}
