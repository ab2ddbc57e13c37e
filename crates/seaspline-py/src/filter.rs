//! The filter group of the core: `SplineTerrainFilter` (the spline Kalman filter, paper
//! eqs. 5-9) and its per-beam `UpdateReport`. The filter's orientation command is served by
//! the guidance commander it holds beside the core filter; settings come from `config.rs`.

use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use seaspline_core::filter::{prior_state, BeamReport, FilterStats, SplineTerrainFilter};
use seaspline_core::guidance::SplineCommander;

use crate::config::{config_dict, filter_config};
use crate::convert::{as_vec3, f64_array, finite_non_negative, ping_args, require_finite, rows, vec3_arg, vector};
use crate::error::{self, invalid};
use crate::guidance::{to_py, PyCommand};
use crate::spline::PySplineSurface;

/// Per-beam outcome of `SplineTerrainFilter.update`.
#[pyclass(name = "UpdateReport", module = "seaspline._core", frozen, get_all)]
pub struct PyUpdateReport {
    /// (k,) int8: 0 used, 1 skipped (no lock / out of range), 2 rejected by the gate,
    /// 3 projection failed.
    status: Py<PyArray1<i8>>,
    /// (k, 2) parameters of each beam's projected hit (NaN if skipped).
    uv: Py<PyArray2<f64>>,
    /// (k, 3) innovation R - S(u, v), metres (NaN if skipped).
    innovation: Py<PyArray2<f64>>,
    /// (k,) normal-innovation NIS, 1 dof (NaN if skipped).
    nis: Py<PyArray1<f64>>,
}

/// The spline terrain Kalman filter: state [vec(Px); vec(Py); vec(Pz); B], N = 3 nu nv + 3.
#[pyclass(name = "SplineTerrainFilter", module = "seaspline._core")]
pub struct PyFilter {
    inner: SplineTerrainFilter,
    /// The orientation command's state (warm start, held heading).
    commander: SplineCommander,
}

impl PyFilter {
    /// The filter and a commander for it, with no previous command.
    fn wrap(inner: SplineTerrainFilter) -> Self {
        let commander = SplineCommander::new(&inner);
        Self { inner, commander }
    }
}

/// The filter's counters as a dict (also the map's `stats`).
pub fn stats_dict<'py>(py: Python<'py>, s: &FilterStats) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("used", s.used)?;
    d.set_item("skipped", s.skipped)?;
    d.set_item("rejected", s.rejected)?;
    d.set_item("projection_failed", s.projection_failed)?;
    d.set_item("diagonal_floored", s.diagonal_floored)?;
    d.set_item("relocks", s.relocks)?;
    Ok(d)
}

/// A ray set as the batch update takes it: origin, directions, ranges, per-ray sigmas.
pub type RaySet = ([f64; 3], Vec<[f64; 3]>, Vec<f64>, Vec<f64>);

/// The batch update's arguments: `origin` (3,) finite, `directions` (k, 3) finite, `ranges_m`
/// (k,) (NaN allowed: no lock) and `sigma_m` (k,) or None (the settings' range noise); the
/// lengths are checked by the core.
pub fn ray_set_args(
    origin: &Bound<'_, PyAny>,
    directions: &Bound<'_, PyAny>,
    ranges_m: &Bound<'_, PyAny>,
    sigma_m: Option<&Bound<'_, PyAny>>,
) -> PyResult<RaySet> {
    let o = vec3_arg(origin, "origin")?;
    let d = rows(directions, "directions", 3)?;
    require_finite(&d.data, "directions", 3)?;
    let r = vector(ranges_m, "ranges_m")?;
    let s = match sigma_m {
        Some(s) if !s.is_none() => vector(s, "sigma_m")?,
        _ => Vec::new(),
    };
    Ok((o, as_vec3(&d.data), r, s))
}

pub fn reports<'py>(py: Python<'py>, reps: &[BeamReport]) -> PyResult<PyUpdateReport> {
    let k = reps.len();
    let status: Vec<i8> = reps.iter().map(|r| r.status as i8).collect();
    let uv: Vec<f64> = reps.iter().flat_map(|r| r.uv).collect();
    let inn: Vec<f64> = reps.iter().flat_map(|r| r.innovation).collect();
    Ok(PyUpdateReport {
        status: status.into_pyarray(py).unbind(),
        uv: uv.into_pyarray(py).reshape([k, 2])?.unbind(),
        innovation: inn.into_pyarray(py).reshape([k, 3])?.unbind(),
        nis: reps.iter().map(|r| r.nis).collect::<Vec<_>>().into_pyarray(py).unbind(),
    })
}

#[pymethods]
impl PyFilter {
    /// A filter whose prior mean is `surface` (bias zero).
    ///
    /// `settings` is a `seaspline.settings.FilterSettings` (or a mapping of setting names);
    /// keyword `overrides` take the same names (`FILTER_SETTINGS` lists them with units,
    /// defaults and rules) and apply on top. Sigmas in metres; `position_sigma_m` is the
    /// horizontal navigation error and `vertical_sigma_m` the vertical one plus relief finer
    /// than the knots (None: equal to `position_sigma_m`, isotropic); after `relock_pings`
    /// consecutive pings with half the beams or more gated out the map is taken to be wrong there and
    /// re-learns (0 = never); `prior_correlation_spacings` is the squared-exponential prior
    /// correlation length in control-point spacings (0 = diagonal); `model` is 'normal' (the
    /// component of eq. 6 along the surface normal) or 'point' (the paper's 3-D eq. 6
    /// literally). `covariance` (N, N) replaces the built prior.
    #[new]
    #[pyo3(signature = (surface, settings = None, *, covariance = None, **overrides))]
    fn new(
        surface: &PySplineSurface,
        settings: Option<&Bound<'_, PyAny>>,
        covariance: Option<&Bound<'_, PyAny>>,
        overrides: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let cfg = filter_config(settings, overrides)?;
        // A given covariance replaces the built prior (which is then never built).
        let inner = match covariance {
            None => SplineTerrainFilter::new(surface.inner.clone(), cfg),
            Some(cov) => {
                let n = 3 * surface.inner.nu() * surface.inner.nv() + 3;
                let c = f64_array(cov, "covariance")?;
                if c.shape != [n, n] {
                    return Err(invalid("covariance", format!("expected shape ({n}, {n}), got {:?}", c.shape)));
                }
                SplineTerrainFilter::from_state(surface.inner.clone(), cfg, prior_state(&surface.inner), c.data)
            }
        }
        .map_err(error::filter)?;
        Ok(Self::wrap(inner))
    }

    /// Restore a filter from `state` (N,) and `covariance` (N, N); `surface` gives knots and
    /// degree. Settings as in the constructor.
    #[staticmethod]
    #[pyo3(signature = (surface, state, covariance, settings = None, **overrides))]
    fn from_state(
        surface: &PySplineSurface,
        state: &Bound<'_, PyAny>,
        covariance: &Bound<'_, PyAny>,
        settings: Option<&Bound<'_, PyAny>>,
        overrides: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let cfg = filter_config(settings, overrides)?;
        let x = vector(state, "state")?;
        let c = f64_array(covariance, "covariance")?;
        let n = x.len();
        if c.shape != [n, n] {
            return Err(invalid("covariance", format!("expected shape ({n}, {n}), got {:?}", c.shape)));
        }
        let inner = SplineTerrainFilter::from_state(surface.inner.clone(), cfg, x, c.data).map_err(error::filter)?;
        Ok(Self::wrap(inner))
    }

    /// Set the bias B (3,), metres, and rebuild the effective surface. For a bias held out of
    /// the estimate (``sigma_bias_m=0``, no random walk) and estimated elsewhere (the DEM
    /// registration); the covariance is left as it is.
    fn set_bias(&mut self, bias: &Bound<'_, PyAny>) -> PyResult<()> {
        let b = vec3_arg(bias, "bias")?;
        self.inner.set_bias(&b).map_err(error::filter)
    }

    /// Time update over dt_s seconds: the bias random walk.
    fn predict(&mut self, dt_s: f64) -> PyResult<()> {
        self.inner.predict(dt_s).map_err(error::filter)
    }

    /// Measurement update with one ping: transducer `position` (3,) in world metres, beam
    /// `directions` (k, 3) world-frame unit vectors, `ranges_m` (k,) slant ranges (NaN/<=0
    /// = no bottom lock). Beams are used in index order.
    fn update(
        &mut self,
        py: Python<'_>,
        position: &Bound<'_, PyAny>,
        directions: &Bound<'_, PyAny>,
        ranges_m: &Bound<'_, PyAny>,
    ) -> PyResult<PyUpdateReport> {
        let (p, dirs, r) = ping_args(position, directions, ranges_m)?;
        let pos = p;
        let inner = &mut self.inner;
        let reps = py.detach(|| inner.update(&pos, &dirs, &r)).map_err(error::filter)?;
        reports(py, &reps)
    }

    /// Measurement update with every ray of one ping (a multibeam swath) in one update:
    /// sensor `origin` (3,), ray `directions` (k, 3) in the world frame, `ranges_m` (k,)
    /// (NaN/<=0/beyond `max_range_m`: skipped), `sigma_m` (k,) each ray's 1-sigma range noise
    /// (NaN/<=0, or None for all: the settings' `range_sigma_m`). All rays are projected onto
    /// the surface as the ping found it and gated against that prior innovation (the gate of
    /// `update`), then the accepted ones are used together (information form over the touched
    /// states). Equal to `update` for the same linearisation; no relock.
    #[pyo3(signature = (origin, directions, ranges_m, sigma_m = None))]
    fn update_rays_batch(
        &mut self,
        py: Python<'_>,
        origin: &Bound<'_, PyAny>,
        directions: &Bound<'_, PyAny>,
        ranges_m: &Bound<'_, PyAny>,
        sigma_m: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyUpdateReport> {
        let (o, dirs, r, s) = ray_set_args(origin, directions, ranges_m, sigma_m)?;
        let inner = &mut self.inner;
        let mut reps = Vec::with_capacity(dirs.len());
        py.detach(|| inner.update_rays_batch(&o, &dirs, &r, &s, &mut reps)).map_err(error::filter)?;
        reports(py, &reps)
    }

    /// Orientation command at the vehicle `position` (3,), metres; below `min_slope_deg`
    /// the heading holds the previous command's (or `vehicle_heading_deg` at first). With
    /// `footprint_radius_m` > 0 the normal is the terrain's over that disk around the
    /// projected point (the camera footprint), else the normal at the point. `t_s` (s; NaN:
    /// unknown) lets `max_heading_learning_deg_s` bound how fast the heading follows a change
    /// of the map under the vehicle.
    #[pyo3(signature = (position, vehicle_heading_deg = 0.0, min_slope_deg = 3.0, footprint_radius_m = 0.0, t_s = f64::NAN))]
    fn command(
        &mut self,
        py: Python<'_>,
        position: &Bound<'_, PyAny>,
        vehicle_heading_deg: f64,
        min_slope_deg: f64,
        footprint_radius_m: f64,
        t_s: f64,
    ) -> PyResult<PyCommand> {
        let p = vec3_arg(position, "position")?;
        finite_non_negative(footprint_radius_m, "footprint_radius_m")?;
        let (h, s) = (vehicle_heading_deg.to_radians(), min_slope_deg.to_radians());
        let c = self.commander.command_over(&self.inner, &p, h, s, footprint_radius_m, t_s);
        Ok(to_py(py, &c))
    }

    /// The effective surface (control points P + B), a copy.
    #[getter]
    fn surface(&self) -> PySplineSurface {
        PySplineSurface { inner: self.inner.surface().clone() }
    }

    /// The relief sigma in use (the adaptive estimate, or ``relief_sigma_m``), metres.
    #[getter]
    fn relief_sigma_m(&self) -> f64 {
        self.inner.relief_sigma()
    }
    /// The adaptive estimate's factor on the position noise (1 = the stated sigmas).
    #[getter]
    fn noise_scale(&self) -> f64 {
        self.inner.noise_scale()
    }

    /// Bias B (3,), metres.
    #[getter]
    fn bias<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.bias().to_vec().into_pyarray(py)
    }

    /// Number of states N.
    #[getter]
    fn n_states(&self) -> usize {
        self.inner.n_states()
    }

    /// State (N,), a copy.
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.state().to_vec().into_pyarray(py)
    }

    /// Covariance (N, N), a copy.
    fn covariance<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let n = self.inner.n_states();
        self.inner.covariance().to_vec().into_pyarray(py).reshape([n, n])
    }

    /// Counters: used, skipped, rejected, projection_failed, diagonal_floored, relocks.
    #[getter]
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        stats_dict(py, &self.inner.stats())
    }

    /// The settings, as keyword arguments of the constructor (`vertical_sigma_m` resolved
    /// to the value in use).
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        config_dict(py, self.inner.config())
    }
}
