//! The guidance group of the core: the `Command` record (of the spline command and of the
//! DVL-local baseline), `dvl_local_command`, `fit_plane`, `NormalLowPass` and the
//! online-initialisation `plane_spline`.

use numpy::{IntoPyArray, PyArray1};
use pyo3::prelude::*;
use seaspline_core::geom::plane_normal;
use seaspline_core::guidance::{
    dvl_local_command as dvl_local, orientation_from_normal, plane_surface, NormalLowPass, SplineCommand,
};

use crate::convert::{as_vec3, require_finite, rows, vec3_arg, vector};
use crate::error::{self, invalid};
use crate::spline::PySplineSurface;

/// A camera orientation command at one sample (angles in degrees, world ENU frame).
#[pyclass(name = "Command", module = "seaspline._core", frozen, get_all)]
pub struct PyCommand {
    /// Compass bearing of the camera axis' horizontal part (faces uphill), degrees [0, 360).
    heading_deg: f64,
    /// Depression of the camera axis below horizontal, degrees (90 = straight down).
    tilt_deg: f64,
    /// Terrain slope, degrees.
    slope_deg: f64,
    /// Upward unit normal (3,) (NaN when not valid).
    normal: Py<PyArray1<f64>>,
    /// Surface parameters (2,) of the projected point (NaN for the DVL-local command).
    uv: Py<PyArray1<f64>>,
    /// A command exists at this sample.
    valid: bool,
    /// Slope below min_slope_deg: the heading is the held one.
    heading_held: bool,
    /// The vehicle is beside the map (its closest point is on the boundary).
    off_map: bool,
    /// The map is folded under the vehicle (no command: it would be the underside's normal).
    folded: bool,
    /// One-sigma heading and tilt uncertainty, degrees (NaN when unknown or held).
    heading_sigma_deg: f64,
    tilt_sigma_deg: f64,
    /// Vehicle-to-surface distance, metres (NaN for the DVL-local command).
    distance_m: f64,
    /// The heading is not the map's: the filter's `max_heading_learning_deg_s` held back a
    /// change of the map under the vehicle; always False for the DVL-local command.
    heading_limited: bool,
}

#[pymethods]
impl PyCommand {
    fn __repr__(&self) -> String {
        format!(
            "Command(heading_deg={:.3}, tilt_deg={:.3}, slope_deg={:.3}, valid={}, heading_held={})",
            self.heading_deg, self.tilt_deg, self.slope_deg, self.valid, self.heading_held
        )
    }
}

pub fn to_py(py: Python<'_>, c: &SplineCommand) -> PyCommand {
    let o = &c.orientation;
    PyCommand {
        heading_deg: o.heading_rad.to_degrees(),
        tilt_deg: o.tilt_rad.to_degrees(),
        slope_deg: o.slope_rad.to_degrees(),
        normal: c.normal.to_vec().into_pyarray(py).unbind(),
        uv: c.uv.to_vec().into_pyarray(py).unbind(),
        valid: c.valid,
        heading_held: o.heading_held,
        off_map: c.off_map,
        folded: c.folded,
        heading_sigma_deg: c.heading_sigma_rad.to_degrees(),
        tilt_sigma_deg: c.tilt_sigma_rad.to_degrees(),
        distance_m: c.distance_m,
        heading_limited: c.heading_limited,
    }
}

/// The DVL-local baseline: plane through the valid beam hits of one ping (>= 3; NaN, <= 0
/// ranges are no bottom lock) -> its upward normal -> the same conversion as the spline
/// command. `position` (3,) is the transducer's world position, `directions` (k, 3)
/// world-frame beam vectors, `ranges_m` (k,) slant ranges. `valid` is False with fewer
/// than 3 hits or collinear hits.
#[pyfunction]
#[pyo3(signature = (position, directions, ranges_m, min_slope_deg = 3.0, hold_heading_deg = 0.0))]
pub fn dvl_local_command(
    py: Python<'_>,
    position: &Bound<'_, PyAny>,
    directions: &Bound<'_, PyAny>,
    ranges_m: &Bound<'_, PyAny>,
    min_slope_deg: f64,
    hold_heading_deg: f64,
) -> PyResult<PyCommand> {
    let p = vec3_arg(position, "position")?;
    let d = rows(directions, "directions", 3)?;
    require_finite(&d.data, "directions", 3)?;
    let r = vector(ranges_m, "ranges_m")?;
    if r.len() != d.shape[0] {
        return Err(invalid("ranges_m", format!("expected {} ranges like directions, got {}", d.shape[0], r.len())));
    }
    let cmd = dvl_local(&p, &as_vec3(&d.data), &r, min_slope_deg.to_radians(), hold_heading_deg.to_radians());
    Ok(to_py(py, &cmd))
}

/// The command for an upward unit `normal` (3,) (it is normalised; its up component must be
/// positive): the same conversion as the spline command and the DVL-local baseline (heading
/// uphill, tilt = asin(n_up); below `min_slope_deg` the heading is `hold_heading_deg` and
/// `heading_held` is set). `heading_sigma_deg` and `tilt_sigma_deg` are carried as given.
#[pyfunction]
#[pyo3(signature = (normal, min_slope_deg = 3.0, hold_heading_deg = 0.0, heading_sigma_deg = f64::NAN, tilt_sigma_deg = f64::NAN))]
pub fn command_from_normal(
    py: Python<'_>,
    normal: &Bound<'_, PyAny>,
    min_slope_deg: f64,
    hold_heading_deg: f64,
    heading_sigma_deg: f64,
    tilt_sigma_deg: f64,
) -> PyResult<PyCommand> {
    let n = vec3_arg(normal, "normal")?;
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    if !(len.is_finite() && n[2] > 0.0) {
        return Err(invalid("normal", format!("expected a finite upward normal, got {n:?}")));
    }
    let n = [n[0] / len, n[1] / len, n[2] / len];
    let mut cmd = SplineCommand::invalid([f64::NAN; 2], f64::NAN, false);
    cmd.orientation = orientation_from_normal(&n, min_slope_deg.to_radians(), hold_heading_deg.to_radians());
    cmd.normal = n;
    cmd.valid = true;
    cmd.heading_sigma_rad = heading_sigma_deg.to_radians();
    cmd.tilt_sigma_rad = tilt_sigma_deg.to_radians();
    Ok(to_py(py, &cmd))
}

type Vec3Pair<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>);

/// Least-squares plane through points (k, 3), k >= 3: (upward unit normal (3,), centroid (3,)).
#[pyfunction]
pub fn fit_plane<'py>(py: Python<'py>, points: &Bound<'py, PyAny>) -> PyResult<Vec3Pair<'py>> {
    let a = rows(points, "points", 3)?;
    require_finite(&a.data, "points", 3)?;
    let (n, c) = plane_normal(&as_vec3(&a.data))
        .ok_or_else(|| invalid("points", format!("need >= 3 non-collinear points, got {}", a.shape[0])))?;
    Ok((n.to_vec().into_pyarray(py), c.to_vec().into_pyarray(py)))
}

/// Online initialisation plane (paper sec. 4.2): a spline over site_box [e0, n0, e1, n1] at
/// cp_per_km whose surface is the plane with upward unit `normal` (3,) through `point` (3,).
#[pyfunction]
#[pyo3(signature = (site_box, cp_per_km, normal, point, degree = 3))]
pub fn plane_spline(
    site_box: &Bound<'_, PyAny>,
    cp_per_km: f64,
    normal: &Bound<'_, PyAny>,
    point: &Bound<'_, PyAny>,
    degree: usize,
) -> PyResult<PySplineSurface> {
    let b = vector(site_box, "site_box")?;
    if b.len() != 4 || !b.iter().all(|v| v.is_finite()) || b[2] <= b[0] || b[3] <= b[1] {
        return Err(invalid("site_box", format!("expected finite [e0, n0, e1, n1] with e1 > e0, n1 > n0, got {b:?}")));
    }
    let n = vector(normal, "normal")?;
    let p = vector(point, "point")?;
    if n.len() != 3 || p.len() != 3 {
        return Err(invalid("normal", "normal and point must have 3 values each"));
    }
    require_finite(&n, "normal", 3)?;
    require_finite(&p, "point", 3)?;
    let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    if !(l > 0.0) || n[2] <= 0.0 {
        return Err(invalid("normal", format!("must point up (n_up > 0), got {n:?}")));
    }
    let nn = [n[0] / l, n[1] / l, n[2] / l];
    let s =
        plane_surface([b[0], b[1], b[2], b[3]], cp_per_km, degree, &nn, &[p[0], p[1], p[2]]).map_err(error::surface)?;
    Ok(PySplineSurface { inner: s })
}

/// First-order low-pass of a unit normal in time (paper fig. 2's temporally filtered
/// DVL-local command), renormalised each step; `tau_s` = 0 passes through.
#[pyclass(name = "NormalLowPass", module = "seaspline._core")]
pub struct PyNormalLowPass {
    inner: NormalLowPass,
}

#[pymethods]
impl PyNormalLowPass {
    #[new]
    fn new(tau_s: f64) -> PyResult<Self> {
        if !(tau_s >= 0.0 && tau_s.is_finite()) {
            return Err(invalid("tau_s", format!("must be finite and >= 0, got {tau_s}")));
        }
        Ok(Self { inner: NormalLowPass::new(tau_s) })
    }

    /// Feed the unit normal (3,) observed at t_s; returns the filtered normal (3,).
    /// Time going backwards restarts the filter at the new sample.
    fn update<'py>(
        &mut self,
        py: Python<'py>,
        t_s: f64,
        normal: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let n = vector(normal, "normal")?;
        if n.len() != 3 {
            return Err(invalid("normal", format!("expected 3 values, got {}", n.len())));
        }
        require_finite(&n, "normal", 3)?;
        Ok(self.inner.update(t_s, &[n[0], n[1], n[2]]).to_vec().into_pyarray(py))
    }
}
