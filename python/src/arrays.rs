//! NumPy ↔ nested vectors: `[a][b][c]` values as a C-ordered float64 array and back, and
//! array arguments of any numeric dtype (float32 times, integer grids) as float64.

use crate::err;
use numpy::ndarray::{Array2, Array3, ArrayViewD, Ix3};
use numpy::{PyArray2, PyArray3, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn};
use pyo3::prelude::*;

/// `[a][b][c]` as an `a × b × c` array. Callers pass rectangular data (demonstrations on one
/// grid, recorded trajectories of full length with NaN after divergence, samples on one grid),
/// which is what the `expect` states.
pub fn array3<'py>(py: Python<'py>, v: &[Vec<Vec<f64>>], c: usize) -> Bound<'py, PyArray3<f64>> {
    let b = v.first().map_or(0, Vec::len);
    let flat: Vec<f64> = v.iter().flatten().flatten().copied().collect();
    let arr = Array3::from_shape_vec((v.len(), b, c), flat).expect("rows of one length");
    PyArray3::from_owned_array(py, arr)
}

/// `[a][b]` (rows of length `b`: callers pass per-time vectors of one size) as an `a × b` array.
pub fn array2<'py>(py: Python<'py>, v: &[Vec<f64>], b: usize) -> Bound<'py, PyArray2<f64>> {
    let flat: Vec<f64> = v.iter().flatten().copied().collect();
    let arr = Array2::from_shape_vec((v.len(), b), flat).expect("rows of one length");
    PyArray2::from_owned_array(py, arr)
}

/// An array argument converted to float64, and what it was.
pub struct Floats<'py> {
    pub array: PyReadonlyArrayDyn<'py, f64>,
    /// `float32 of shape (101,)`, for errors.
    pub given: String,
    /// The machine epsilon of its dtype when that is a float narrower than float64 (float32:
    /// 1.2e-7), else `None`.
    pub narrow_eps: Option<f64>,
}

/// `value` (`name` in errors; `dims` its documented shape, e.g. `[N, T, D]`) as a float64
/// array of `ndim` dimensions: a NumPy array of any integer or float dtype, or nested lists of
/// numbers. Anything else is an error naming the dtype and shape it has.
pub fn floats<'py>(name: &str, value: &Bound<'py, PyAny>, ndim: usize, dims: &str) -> PyResult<Floats<'py>> {
    let py = value.py();
    let np = py.import("numpy")?;
    let a = np.call_method1("asarray", (value,)).map_err(|e| {
        let reason = e.value(py).to_string();
        err(format!("{name} must be a {ndim}-D array {dims} of numbers ({})", reason.lines().next().unwrap_or("")))
    })?;
    let dtype = a.getattr("dtype")?;
    let (kind, dname): (String, String) = (dtype.getattr("kind")?.extract()?, dtype.getattr("name")?.extract()?);
    let shape: Vec<usize> = a.getattr("shape")?.extract()?;
    let shown = match shape.as_slice() {
        [n] => format!("({n},)"),
        s => format!("({})", s.iter().map(usize::to_string).collect::<Vec<_>>().join(", ")),
    };
    let given = format!("{dname} of shape {shown}");
    if !matches!(kind.as_str(), "i" | "u" | "f") || shape.len() != ndim {
        return Err(err(format!("{name} must be a {ndim}-D array {dims} of numbers, got {given}")));
    }
    let narrow_eps = if kind == "f" && dname != "float64" {
        Some(np.call_method1("finfo", (&dtype,))?.getattr("eps")?.extract::<f64>()?)
    } else {
        None
    };
    let array = a.call_method1("astype", ("float64",))?.cast_into::<PyArrayDyn<f64>>()?.readonly();
    Ok(Floats { array, given, narrow_eps })
}

/// A 3-D float64 array (from [`floats`]) as `[a][b][c]`; `name` in errors.
pub fn nested3(name: &str, a: ArrayViewD<'_, f64>) -> PyResult<Vec<Vec<Vec<f64>>>> {
    let shape = a.shape().to_vec();
    if shape.contains(&0) {
        return Err(err(format!("{name} is empty (shape {shape:?})")));
    }
    let view = a.into_dimensionality::<Ix3>().map_err(|_| err(format!("{name} must be 3-D, got shape {shape:?}")))?;
    Ok((0..shape[0])
        .map(|i| (0..shape[1]).map(|j| (0..shape[2]).map(|k| view[[i, j, k]]).collect()).collect())
        .collect())
}

/// Times given in a float narrower than float64 (`eps` its machine epsilon) as the float64
/// uniform grid they round, from their first to their last time: float32's rounding (up to
/// 1e-7 relative) is far beyond the library's 1e-9 uniformity tolerance. Times that are off
/// that grid by more than a few of their own roundings are refused, naming the array.
pub fn regrid(times: &[f64], eps: f64, given: &str) -> PyResult<Vec<f64>> {
    let n = times.len();
    if n < 2 || !times.iter().all(|t| t.is_finite()) {
        return Ok(times.to_vec()); // the library's own error
    }
    let (t0, t1) = (times[0], times[n - 1]);
    let dt = (t1 - t0) / (n - 1) as f64;
    let grid: Vec<f64> = (0..n).map(|k| t0 + k as f64 * dt).collect();
    let off = times.iter().zip(&grid).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    let tol = 8.0 * eps * t0.abs().max(t1.abs());
    if dt <= 0.0 || off > tol {
        return Err(err(format!(
            "t must be increasing and uniformly spaced: the {given} times are up to {off:.3e} s off the uniform grid \
             from {t0} to {t1}, more than their dtype's rounding ({tol:.1e} s)"
        )));
    }
    Ok(grid)
}
