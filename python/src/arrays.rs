//! NumPy ↔ nested vectors: `[a][b][c]` values as a C-ordered float64 array and back.

use crate::err;
use numpy::ndarray::{Array2, Array3};
use numpy::{AllowTypeChange, PyArray2, PyArray3, PyArrayLike3, PyUntypedArrayMethods};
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

/// A 3-D array-like (`name` in errors) as `[a][b][c]`.
pub fn nested3(name: &str, a: &PyArrayLike3<'_, f64, AllowTypeChange>) -> PyResult<Vec<Vec<Vec<f64>>>> {
    let shape = a.shape().to_vec();
    let view = a.as_array();
    if shape.contains(&0) {
        return Err(err(format!("{name} is empty (shape {shape:?})")));
    }
    Ok((0..shape[0])
        .map(|i| (0..shape[1]).map(|j| (0..shape[2]).map(|k| view[[i, j, k]]).collect()).collect())
        .collect())
}
