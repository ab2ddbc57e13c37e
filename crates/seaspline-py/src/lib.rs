//! Thin PyO3 bindings: the Python module `seaspline._core`. One file per concept; all
//! error mapping in `error.rs`.

use pyo3::prelude::*;

mod convert;
mod error;
mod knots;
mod surface;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    error::register(m)?;
    m.add_class::<surface::PySplineSurface>()?;
    m.add_class::<surface::PyProjection>()?;
    m.add_class::<surface::PyIntersection>()?;
    m.add_function(wrap_pyfunction!(knots::clamped_uniform_knots, m)?)?;
    m.add_function(wrap_pyfunction!(knots::greville_abscissae, m)?)?;
    m.add_function(wrap_pyfunction!(knots::n_ctrl_for_extent, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
