//! Knot-vector helpers: clamped uniform knots, Greville abscissae, control-point counts.

use numpy::{IntoPyArray, PyArray1};
use pyo3::prelude::*;
use seaspline_core::spline::knots;

use crate::convert::vector;
use crate::error;

/// Clamped uniform knot vector on [0, 1] for n_ctrl control points, (n_ctrl + degree + 1,).
#[pyfunction]
#[pyo3(signature = (n_ctrl, degree = 3))]
pub fn clamped_uniform_knots(py: Python<'_>, n_ctrl: usize, degree: usize) -> PyResult<Bound<'_, PyArray1<f64>>> {
    let k = knots::clamped_uniform(n_ctrl, degree).map_err(|e| error::knot("n_ctrl", e))?;
    Ok(k.into_pyarray(py))
}

/// Greville abscissae of a knot vector, (n_ctrl,).
#[pyfunction]
#[pyo3(signature = (t, degree = 3))]
pub fn greville_abscissae<'py>(
    py: Python<'py>,
    t: &Bound<'py, PyAny>,
    degree: usize,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let t = vector(t, "t")?;
    let n_ctrl = t.len().saturating_sub(degree + 1);
    knots::validate(&t, n_ctrl, degree).map_err(|e| error::knot("t", e))?;
    Ok(knots::greville(&t, degree).into_pyarray(py))
}

/// Control points along an axis of extent_m metres at cp_per_km (at least degree + 1).
#[pyfunction]
#[pyo3(signature = (extent_m, cp_per_km, degree = 3))]
pub fn n_ctrl_for_extent(extent_m: f64, cp_per_km: f64, degree: usize) -> PyResult<usize> {
    knots::n_ctrl_for_extent(extent_m, cp_per_km, degree).map_err(|e| error::knot("cp_per_km", e))
}
