//! Every Rust-error-to-Python-exception mapping of the bindings lives here.
//!
//! All exceptions derive from `seaspline.SeasplineError`; each says what was wrong and
//! with which value.

use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use seaspline_core::filter::FilterError;
use seaspline_core::map::{LatticeError, MapError};
use seaspline_core::sim::grid::GridError;
use seaspline_core::spline::fit::FitError;
use seaspline_core::spline::knots::KnotError;
use seaspline_core::spline::SurfaceError;

create_exception!(seaspline, SeasplineError, PyException, "Base class of every seaspline error.");
create_exception!(
    seaspline,
    InvalidInputError,
    SeasplineError,
    "An argument has the wrong shape or dtype, or holds NaN/inf where numbers are needed."
);
create_exception!(seaspline, KnotVectorError, SeasplineError, "A knot vector or degree is invalid.");
create_exception!(seaspline, DomainError, SeasplineError, "A (u, v) parameter lies outside the surface domain.");
create_exception!(seaspline, FitError_, SeasplineError, "A least-squares fit could not be computed.");
create_exception!(
    seaspline,
    FilterError_,
    SeasplineError,
    "The Kalman filter was given an inconsistent state or input."
);

/// Register the exception classes on the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("SeasplineError", py.get_type::<SeasplineError>())?;
    m.add("InvalidInputError", py.get_type::<InvalidInputError>())?;
    m.add("KnotVectorError", py.get_type::<KnotVectorError>())?;
    m.add("DomainError", py.get_type::<DomainError>())?;
    m.add("FitError", py.get_type::<FitError_>())?;
    m.add("FilterError", py.get_type::<FilterError_>())?;
    Ok(())
}

/// An invalid argument, with the argument's name leading the message.
pub fn invalid(arg: &str, msg: impl std::fmt::Display) -> PyErr {
    InvalidInputError::new_err(format!("{arg}: {msg}"))
}

pub fn knot(arg: &str, e: KnotError) -> PyErr {
    KnotVectorError::new_err(format!("{arg}: {e}"))
}

pub fn surface(e: SurfaceError) -> PyErr {
    match e {
        SurfaceError::Knots { direction, source } => knot(&format!("knots_{direction}"), source),
        SurfaceError::OutsideDomain { .. } => DomainError::new_err(format!("uv: {e}")),
        SurfaceError::ControlPointCount { .. } | SurfaceError::NonFiniteControlPoint { .. } => {
            invalid("control_points", e)
        }
        SurfaceError::NonFiniteQuery { .. } => invalid("uv", e),
    }
}

pub fn fit(e: FitError) -> PyErr {
    match e {
        FitError::Knots(k) => knot("cp_per_km", k),
        FitError::Axis { axis, .. } => invalid(axis, e),
        FitError::Shape { .. } => invalid("up_m", e),
        FitError::SiteBox { .. } => invalid("site_box", e),
        FitError::Smoothing { .. } => invalid("smoothing", e),
        _ => FitError_::new_err(e.to_string()),
    }
}

pub fn filter(e: FilterError) -> PyErr {
    match e {
        FilterError::Config { name, .. }
        | FilterError::SettingType { name, .. }
        | FilterError::SettingChoice { name, .. } => invalid(name, e),
        FilterError::UnknownSetting { .. } => InvalidInputError::new_err(e.to_string()),
        FilterError::NonFinite { name, .. } | FilterError::Size { name, .. } => invalid(name, e),
        FilterError::Beams { .. } => invalid("ranges_m", e),
        FilterError::Rays { name, .. } => invalid(name, e),
        FilterError::TimeStep { .. } => invalid("dt_s", e),
        FilterError::Covariance { .. } => FilterError_::new_err(e.to_string()),
    }
}

pub fn map(e: MapError) -> PyErr {
    match e {
        MapError::Filter(f) => filter(f),
        MapError::Surface(s) => surface(s),
        MapError::Lattice(LatticeError::Spacing { .. }) => invalid("spacing_m", e),
        MapError::Lattice(LatticeError::Origin { .. }) => invalid("origin_en", e),
        MapError::Window { .. } => invalid("window_cp", e),
        MapError::Restore { what, .. } => invalid(what, e),
        MapError::OutOfLattice { name, .. } => invalid(name, e),
    }
}

pub fn grid(e: GridError) -> PyErr {
    invalid("up_m", e)
}
