//! Thin PyO3 bindings: the Python module `seaspline._core`. One file per concept; all
//! error mapping in `error.rs`.

// `!(x > 0.0)` is deliberate: it is true for NaN, which must fail validation.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use pyo3::prelude::*;

mod command;
mod convert;
mod error;
mod filter;
mod grid;
mod knots;
mod pd0;
mod surface;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    error::register(m)?;
    m.add_class::<surface::PySplineSurface>()?;
    m.add_class::<surface::PyProjection>()?;
    m.add_class::<surface::PyIntersection>()?;
    m.add_class::<grid::PyHeightGrid>()?;
    m.add_class::<filter::PyFilter>()?;
    m.add_class::<filter::PyUpdateReport>()?;
    m.add_class::<command::PyCommand>()?;
    m.add_class::<command::PyNormalLowPass>()?;
    m.add_function(wrap_pyfunction!(command::dvl_local_command, m)?)?;
    m.add_function(wrap_pyfunction!(command::fit_plane, m)?)?;
    m.add_function(wrap_pyfunction!(command::plane_spline, m)?)?;
    m.add("BEAM_USED", 0)?;
    m.add("BEAM_SKIPPED", 1)?;
    m.add("BEAM_REJECTED", 2)?;
    m.add("BEAM_PROJECTION_FAILED", 3)?;
    m.add_function(wrap_pyfunction!(pd0::read_pd0, m)?)?;
    m.add_function(wrap_pyfunction!(knots::clamped_uniform_knots, m)?)?;
    m.add_function(wrap_pyfunction!(knots::greville_abscissae, m)?)?;
    m.add_function(wrap_pyfunction!(knots::n_ctrl_for_extent, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
