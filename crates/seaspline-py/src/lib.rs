//! Thin PyO3 bindings: the Python module `seaspline._core`.
//!
//! One file per group of core modules: `spline.rs` (surfaces, projection, intersection,
//! knots), `filter.rs`, `map.rs` (the unbounded map), `guidance.rs` (commands, planes, the
//! normal low-pass), `sim.rs`
//! (height grids, rendering), `io.rs` (PD0). `config.rs` is the single mapping between
//! Python settings and the core's `FilterConfig`; `convert.rs` coerces array arguments;
//! every Rust-error-to-Python-exception mapping is in `error.rs`.

// `!(x > 0.0)` is deliberate: it is true for NaN, which must fail validation.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use pyo3::prelude::*;
use seaspline_core::filter::BeamStatus;

mod config;
mod convert;
mod error;
mod filter;
mod guidance;
mod io;
mod map;
mod sim;
mod spline;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    error::register(m)?;
    m.add_class::<spline::PySplineSurface>()?;
    m.add_class::<spline::PyProjection>()?;
    m.add_class::<spline::PyIntersection>()?;
    m.add_class::<sim::PyHeightGrid>()?;
    m.add_class::<filter::PyFilter>()?;
    m.add_class::<filter::PyUpdateReport>()?;
    m.add_class::<map::PyMap>()?;
    m.add_function(wrap_pyfunction!(map::fit_lattice_heights, m)?)?;
    m.add_class::<guidance::PyCommand>()?;
    m.add_class::<guidance::PyNormalLowPass>()?;
    m.add_function(wrap_pyfunction!(guidance::dvl_local_command, m)?)?;
    m.add_function(wrap_pyfunction!(guidance::command_from_normal, m)?)?;
    m.add_function(wrap_pyfunction!(guidance::fit_plane, m)?)?;
    m.add_function(wrap_pyfunction!(guidance::plane_spline, m)?)?;
    m.add("BEAM_USED", BeamStatus::Used as i8)?;
    m.add("BEAM_SKIPPED", BeamStatus::Skipped as i8)?;
    m.add("BEAM_REJECTED", BeamStatus::Rejected as i8)?;
    m.add("BEAM_PROJECTION_FAILED", BeamStatus::ProjectionFailed as i8)?;
    m.add_function(wrap_pyfunction!(io::read_pd0, m)?)?;
    m.add_class::<io::PyPd0Stream>()?;
    m.add_function(wrap_pyfunction!(spline::clamped_uniform_knots, m)?)?;
    m.add_function(wrap_pyfunction!(spline::greville_abscissae, m)?)?;
    m.add_function(wrap_pyfunction!(spline::n_ctrl_for_extent, m)?)?;
    m.add("FILTER_SETTINGS", config::settings_table(m.py())?)?;
    m.add_function(wrap_pyfunction!(config::validate_filter_settings, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
