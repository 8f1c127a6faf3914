//! The core's numbers and records as Python values: samples as numpy arrays, records (a summary,
//! an event, an exit) as the dicts Python's `json` module reads from their JSON.

use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use serde::Serialize;

/// `value` as Python's `json` reads its JSON: dicts, lists, numbers (a NaN or infinity, which
/// the core never gives, would be None).
pub(crate) fn json<'py>(py: Python<'py>, value: &impl Serialize) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value).map_err(|e| PyValueError::new_err(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

/// One row of `K` numbers for each of `items`: an N × K array.
pub(crate) fn rows<'py, T, const K: usize, F: Fn(&T) -> [f64; K]>(
    py: Python<'py>,
    items: &[T],
    row: F,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let flat: Vec<f64> = items.iter().flat_map(&row).collect();
    PyArray1::from_vec(py, flat).reshape([items.len(), K])
}

/// A fixed number of values from Python (`field` names them in the error).
pub(crate) fn exactly<const N: usize>(field: &str, values: Vec<f64>) -> PyResult<[f64; N]> {
    let got = values.len();
    values.try_into().map_err(|_| crate::config::invalid(field, format!("must have {N} values (got {got})")))
}
