//! NumPy arrays in and out: image states are `(n_keypoints, 2)` arrays of
//! pixels, lists of them `(n, n_keypoints, 2)`, joint vectors 1-D.

use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;

use kspace_types::ImageState;

use crate::errors::value_error;

/// `obj` as a C-contiguous float64 NumPy array (any array-like: lists,
/// tuples, arrays of other dtypes).
fn as_f64_array<'py>(obj: &Bound<'py, PyAny>, what: &str) -> PyResult<Bound<'py, PyAny>> {
    let np = obj.py().import("numpy")?;
    np.call_method1("ascontiguousarray", (obj, "float64"))
        .map_err(|e| value_error(format!("{what}: not an array of numbers ({e})")))
}

/// An image state from a `(n_keypoints, 2)` array-like of pixels; with
/// `n_keypoints`, the count must match.
///
/// # Errors
/// `ValueError` for a wrong shape, a wrong count or a non-finite value.
pub fn state_from_py(
    obj: &Bound<'_, PyAny>,
    n_keypoints: Option<usize>,
    what: &str,
) -> PyResult<ImageState> {
    let arr = as_f64_array(obj, what)?;
    let arr = arr.cast::<PyArray2<f64>>().map_err(|_| {
        value_error(format!(
            "{what}: expected an array of shape (n_keypoints, 2)"
        ))
    })?;
    let shape = arr.shape().to_vec();
    if shape[1] != 2 {
        return Err(value_error(format!(
            "{what}: expected shape (n_keypoints, 2), got {shape:?}"
        )));
    }
    if let Some(n) = n_keypoints
        && shape[0] != n
    {
        return Err(value_error(format!(
            "{what}: {} keypoints, expected {n}",
            shape[0]
        )));
    }
    let flat = arr.readonly().as_slice()?.to_vec();
    if let Some(i) = flat.iter().position(|v| !v.is_finite()) {
        return Err(value_error(format!(
            "{what}: keypoint {} has a non-finite coordinate ({})",
            i / 2,
            flat[i]
        )));
    }
    ImageState::from_flat(flat).map_err(|e| value_error(format!("{what}: {e}")))
}

/// A 1-D float vector of length `n` (when given), every value finite.
///
/// # Errors
/// `ValueError` for a wrong shape or length, or a non-finite value.
pub fn vector_from_py(obj: &Bound<'_, PyAny>, n: Option<usize>, what: &str) -> PyResult<Vec<f64>> {
    let arr = as_f64_array(obj, what)?;
    let arr = arr
        .cast::<PyArray1<f64>>()
        .map_err(|_| value_error(format!("{what}: expected a 1-D array")))?;
    let v = arr.readonly().as_slice()?.to_vec();
    if let Some(n) = n
        && v.len() != n
    {
        return Err(value_error(format!(
            "{what}: {} values, expected {n}",
            v.len()
        )));
    }
    if let Some(x) = v.iter().find(|x| !x.is_finite()) {
        return Err(value_error(format!("{what}: non-finite value {x}")));
    }
    Ok(v)
}

/// One image state as a `(n_keypoints, 2)` array.
pub fn state_to_py<'py>(py: Python<'py>, s: &ImageState) -> Bound<'py, PyArray2<f64>> {
    let n = s.n_keypoints();
    PyArray1::from_slice(py, s.as_flat())
        .reshape([n, 2])
        .expect("an image state holds 2 coordinates a keypoint")
}

/// Image states of one keypoint count as an `(n, n_keypoints, 2)` array.
pub fn states_to_py<'py>(
    py: Python<'py>,
    states: &[&ImageState],
    n_keypoints: usize,
) -> Bound<'py, PyArray3<f64>> {
    let flat: Vec<f64> = states
        .iter()
        .flat_map(|s| s.as_flat().iter().copied())
        .collect();
    PyArray1::from_vec(py, flat)
        .reshape([states.len(), n_keypoints, 2])
        .expect("every state has the roadmap's or dataset's keypoint count")
}

/// Rows of equal length as a 2-D array.
pub fn rows_to_py<'py>(
    py: Python<'py>,
    rows: &[Vec<f64>],
    width: usize,
) -> Bound<'py, PyArray2<f64>> {
    let flat: Vec<f64> = rows.iter().flat_map(|r| r.iter().copied()).collect();
    PyArray1::from_vec(py, flat)
        .reshape([rows.len(), width])
        .expect("every row has the same width")
}
