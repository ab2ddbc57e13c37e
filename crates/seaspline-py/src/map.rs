//! The map group of the core: `SplineTerrainMap`, the filter on a window that follows the
//! vehicle over an unbounded tiled lattice. Settings come from `config.rs`; a Python callable
//! can supply prior heights for new tiles; `snapshot`/`from_snapshot` move the whole map
//! through plain arrays (the Python package stores them as Zarr).

use std::sync::{Arc, Mutex};

use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArrayDyn, ToPyArray};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use seaspline_core::filter::{FilterContinuation, FilterStats};
use seaspline_core::map::{
    bias_block, lattice_heights, seed_from, CpSource, HeightPrior, Lattice, MapError, MapSnapshot, MapStats,
    PlanePrior, SplineTerrainMap, Tile, TileStore, TILE_CP,
};

use crate::config::{config_dict, filter_config};
use crate::convert::{
    as_vec3, f64_array, finite_non_negative, grid_args, map_batch, ping_args, rows, vec3_arg, vector,
};
use crate::error::{self, invalid};
use crate::filter::{ray_set_args, reports, stats_dict, PyUpdateReport};
use crate::guidance::{to_py, PyCommand};
use crate::spline::PySplineSurface;

/// An error raised inside the Python prior callable, kept until the map call returns.
type ErrorSlot = Arc<Mutex<Option<PyErr>>>;

/// Two arrays of one length (heights and sigmas).
type ArrayPair<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>);

/// Prior heights from a Python callable `prior(east_m, north_m) -> up_m` (NaN: not covered).
struct PyPrior {
    func: Option<Py<PyAny>>,
    error: ErrorSlot,
}

impl HeightPrior for PyPrior {
    fn heights(&mut self, east_m: &[f64], north_m: &[f64], up_m: &mut [f64]) {
        let Some(func) = &self.func else { return };
        Python::attach(|py| {
            let result = func
                .call1(py, (east_m.to_pyarray(py), north_m.to_pyarray(py)))
                .and_then(|out| vector(out.bind(py), "prior(...)"));
            match result {
                Ok(z) if z.len() == up_m.len() => up_m.copy_from_slice(&z),
                Ok(z) => {
                    let msg = format!("returned {} heights for {} points", z.len(), up_m.len());
                    *self.error.lock().expect("error slot") = Some(invalid("prior", msg));
                }
                Err(e) => *self.error.lock().expect("error slot") = Some(e),
            }
        });
    }
}

/// The spline terrain map over an unbounded lattice (see the stub for the full description).
#[pyclass(name = "SplineTerrainMap", module = "seaspline._core")]
pub struct PyMap {
    inner: SplineTerrainMap,
    prior: Option<Py<PyAny>>,
    error: ErrorSlot,
}

fn map_err(e: MapError) -> PyErr {
    error::map(e)
}

impl PyMap {
    /// Raise an error the prior callable left, if any.
    fn take_error(&self) -> PyResult<()> {
        match self.error.lock().expect("error slot").take() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    fn boxed_prior(prior: &Option<Py<PyAny>>, py: Python<'_>, error: &ErrorSlot) -> Box<dyn HeightPrior> {
        Box::new(PyPrior { func: prior.as_ref().map(|p| p.clone_ref(py)), error: error.clone() })
    }
}

fn plane(
    point: Option<&Bound<'_, PyAny>>,
    normal: Option<&Bound<'_, PyAny>>,
    centre: [f64; 2],
) -> PyResult<PlanePrior> {
    let point = match point {
        Some(p) => vec3_arg(p, "plane_point")?,
        None => [centre[0], centre[1], 0.0],
    };
    let normal = match normal {
        Some(n) => vec3_arg(n, "plane_normal")?,
        None => [0.0, 0.0, 1.0],
    };
    let len = (normal[0] * normal[0] + normal[1] * normal[1] + normal[2] * normal[2]).sqrt();
    if !(len > 0.0 && normal[2] > 0.0) {
        return Err(invalid("plane_normal", format!("must point up (n_up > 0), got {normal:?}")));
    }
    Ok(PlanePrior { point, normal: [normal[0] / len, normal[1] / len, normal[2] / len] })
}

fn map_stats_dict<'py>(py: Python<'py>, s: &MapStats) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("window_moves", s.window_moves)?;
    d.set_item("tiles_created", s.tiles_created)?;
    d.set_item("hits_outside_window", s.hits_outside_window)?;
    Ok(d)
}

fn get<'py>(d: &Bound<'py, PyDict>, key: &str) -> PyResult<Bound<'py, PyAny>> {
    d.get_item(key)?.ok_or_else(|| invalid("snapshot", format!("missing {key:?}")))
}

/// The tiles of a `snapshot()` dict.
fn tiles_from(snapshot: &Bound<'_, PyDict>) -> PyResult<TileStore> {
    let keys: PyReadonlyArrayDyn<'_, i64> = get(snapshot, "tile_keys")?.extract()?;
    let keys = keys.as_array();
    let mean = f64_array(&get(snapshot, "tile_mean")?, "tile_mean")?;
    let var = f64_array(&get(snapshot, "tile_var")?, "tile_var")?;
    let gain = f64_array(&get(snapshot, "tile_gain")?, "tile_gain")?;
    let src: PyReadonlyArrayDyn<'_, u8> = get(snapshot, "tile_source")?.extract()?;
    let src = src.as_array();
    let nt = keys.shape().first().copied().unwrap_or(0);
    let t2 = TILE_CP * TILE_CP;
    if mean.data.len() != nt * t2 * 3
        || var.data.len() != nt * t2 * 3
        || gain.data.len() != nt * t2 * 9
        || src.len() != nt * t2
    {
        return Err(invalid("tile_mean", format!("expected {nt} tiles of {TILE_CP} x {TILE_CP} control points")));
    }
    let src: Vec<u8> = src.iter().copied().collect();
    let mut tiles = TileStore::default();
    for t in 0..nt {
        let mut tile = Tile::new();
        for k in 0..t2 {
            let o = (t * t2 + k) * 3;
            tile.mean[k] = [mean.data[o], mean.data[o + 1], mean.data[o + 2]];
            tile.var[k] = [var.data[o], var.data[o + 1], var.data[o + 2]];
            let g = &gain.data[(t * t2 + k) * 9..(t * t2 + k + 1) * 9];
            tile.gain[k] = [[g[0], g[1], g[2]], [g[3], g[4], g[5]], [g[6], g[7], g[8]]];
            tile.source[k] = CpSource::from_code(src[t * t2 + k])
                .ok_or_else(|| invalid("tile_source", format!("unknown code {}", src[t * t2 + k])))?;
        }
        tiles.tiles.insert((keys[[t, 0]], keys[[t, 1]]), tile);
    }
    Ok(tiles)
}

fn opt_uv(v: &[f64]) -> Option<[f64; 2]> {
    (v.len() == 2 && v[0].is_finite() && v[1].is_finite()).then(|| [v[0], v[1]])
}

#[pymethods]
impl PyMap {
    #[new]
    #[pyo3(signature = (spacing_m, origin_en, window_cp = 12, settings = None, *, prior = None,
        plane_point = None, plane_normal = None, centre_en = None, seed = None, **overrides))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        spacing_m: f64,
        origin_en: (f64, f64),
        window_cp: usize,
        settings: Option<&Bound<'_, PyAny>>,
        prior: Option<Py<PyAny>>,
        plane_point: Option<&Bound<'_, PyAny>>,
        plane_normal: Option<&Bound<'_, PyAny>>,
        centre_en: Option<(f64, f64)>,
        seed: Option<&Bound<'_, PyDict>>,
        overrides: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let cfg = filter_config(settings, overrides)?;
        let lattice = Lattice::new(spacing_m, [origin_en.0, origin_en.1]).map_err(|e| map_err(e.into()))?;
        let centre = centre_en.map(|c| [c.0, c.1]).unwrap_or([origin_en.0, origin_en.1]);
        let fallback = plane(plane_point, plane_normal, centre)?;
        if let Some(p) = &prior {
            if !p.bind(py).is_callable() {
                return Err(invalid("prior", "must be callable: prior(east_m, north_m) -> up_m"));
            }
        }
        let error: ErrorSlot = Arc::new(Mutex::new(None));
        let boxed = Self::boxed_prior(&prior, py, &error);
        let seed_tiles = match seed {
            None => TileStore::default(),
            Some(snap) => {
                let spacing: f64 = get(snap, "spacing_m")?.extract()?;
                let origin = vector(&get(snap, "origin_en")?, "origin_en")?;
                if spacing != spacing_m || origin.len() != 2 || origin[0] != origin_en.0 || origin[1] != origin_en.1 {
                    return Err(invalid(
                        "seed",
                        format!(
                            "the seed map's lattice ({spacing} m at {origin:?}) differs from this one ({spacing_m} m at {origin_en:?})"
                        ),
                    ));
                }
                let state = vector(&get(snap, "state")?, "state")?;
                let cov = f64_array(&get(snap, "covariance")?, "covariance")?;
                let n = state.len();
                if n < 3 || cov.data.len() != n * n {
                    return Err(invalid(
                        "seed",
                        format!("state of {n} entries with a covariance of {}", cov.data.len()),
                    ));
                }
                let bias = [state[n - 3], state[n - 2], state[n - 1]];
                seed_from(&tiles_from(snap)?, &bias, &bias_block(&cov.data, n))
            }
        };
        let inner = SplineTerrainMap::new_seeded(lattice, cfg, window_cp, boxed, fallback, centre, seed_tiles)
            .map_err(map_err)?;
        let map = Self { inner, prior, error };
        map.take_error()?;
        Ok(map)
    }

    /// Set the bias B (3,), metres (as ``SplineTerrainFilter.set_bias``): with a held bias
    /// the stored control points do not depend on it and the whole map moves with it.
    fn set_bias(&mut self, bias: &Bound<'_, PyAny>) -> PyResult<()> {
        let b = vec3_arg(bias, "bias")?;
        self.inner.set_bias(&b).map_err(map_err)
    }

    /// Time update over dt_s seconds: the bias random walk.
    fn predict(&mut self, dt_s: f64) -> PyResult<()> {
        self.inner.predict(dt_s).map_err(map_err)
    }

    /// Measurement update with one ping (as `SplineTerrainFilter.update`); the window first
    /// follows the vehicle and the ping's beam hits.
    fn update(
        &mut self,
        py: Python<'_>,
        position: &Bound<'_, PyAny>,
        directions: &Bound<'_, PyAny>,
        ranges_m: &Bound<'_, PyAny>,
    ) -> PyResult<PyUpdateReport> {
        let (p, dirs, r) = ping_args(position, directions, ranges_m)?;
        let reps = self.inner.update(&p, &dirs, &r).map_err(map_err)?;
        self.take_error()?;
        reports(py, &reps)
    }

    /// Measurement update with every ray of one ping in one update (as
    /// `SplineTerrainFilter.update_rays_batch`); the window first follows the sensor and the
    /// rays' hits, as in `update`.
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
        let mut reps = Vec::with_capacity(dirs.len());
        self.inner.update_rays_batch(&o, &dirs, &r, &s, &mut reps).map_err(map_err)?;
        self.take_error()?;
        reports(py, &reps)
    }

    /// Orientation command at the vehicle `position` (3,), metres (as
    /// `SplineTerrainFilter.command`, `footprint_radius_m` and `t_s` included).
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
        let c = self.inner.command_over(&p, h, s, footprint_radius_m, t_s).map_err(map_err)?;
        self.take_error()?;
        Ok(to_py(py, &c))
    }

    /// Heights (up, m) of the effective surface over `east_m`, `north_m` (n,) and their
    /// one-sigma (m); NaN where the map has no tile.
    fn height<'py>(
        &self,
        py: Python<'py>,
        east_m: &Bound<'py, PyAny>,
        north_m: &Bound<'py, PyAny>,
    ) -> PyResult<ArrayPair<'py>> {
        let e = vector(east_m, "east_m")?;
        let n = vector(north_m, "north_m")?;
        if e.len() != n.len() {
            return Err(invalid("north_m", format!("expected {} values like east_m, got {}", e.len(), n.len())));
        }
        // Each point is a small Newton solve (the control points move horizontally): a raster
        // export is millions of them, spread over the thread pool. The GIL stays held, as it
        // always was here: the live loop's Foxglove thread reads heights while the loop
        // thread updates the same map, and a released GIL would let the two borrows meet.
        let points: Vec<[f64; 2]> = e.iter().zip(&n).map(|(&a, &b)| [a, b]).collect();
        let (z, s): (Vec<f64>, Vec<f64>) = map_batch(&points, |&[a, b]| self.inner.height(a, b)).into_iter().unzip();
        Ok((z.into_pyarray(py), s.into_pyarray(py)))
    }

    /// The effective surface over `box` = (east0, north0, east1, north1), metres: the lattice
    /// control points whose domain covers the box (creating missing tiles from the prior).
    #[pyo3(name = "surface")]
    fn surface_over(&mut self, bbox: (f64, f64, f64, f64)) -> PyResult<PySplineSurface> {
        let lat = *self.inner.lattice();
        let (e0, n0, e1, n1) = bbox;
        if !(e1 > e0 && n1 > n0) {
            return Err(invalid("box", format!("expected east0 < east1 and north0 < north1, got {bbox:?}")));
        }
        let [fi0, fj0] = lat.to_lattice(e0, n0);
        let [fi1, fj1] = lat.to_lattice(e1, n1);
        // Domain [i0 + 1, i0 + nu - 2] must cover [fi0, fi1].
        let (i0, j0) = (fi0.floor() as i64 - 1, fj0.floor() as i64 - 1);
        let nu = (fi1.ceil() as i64 + 2 - i0).max(6) as usize;
        let nv = (fj1.ceil() as i64 + 2 - j0).max(6) as usize;
        if nu * nv > 50_000_000 {
            return Err(invalid("box", format!("{nu} x {nv} control points is too large for one surface")));
        }
        let s = self.inner.surface(i0, j0, nu, nv).map_err(map_err)?;
        self.take_error()?;
        Ok(PySplineSurface { inner: s })
    }

    /// The window's effective surface (control points P + B), a copy.
    #[getter]
    fn window_surface(&self) -> PySplineSurface {
        PySplineSurface { inner: self.inner.window().surface().clone() }
    }

    /// Write the window's control points to their tiles (before saving or exporting).
    fn flush(&mut self) {
        self.inner.flush();
    }

    /// Control-point spacing, metres.
    #[getter]
    fn spacing_m(&self) -> f64 {
        self.inner.lattice().spacing_m
    }
    /// East, north of control point (0, 0), metres.
    #[getter]
    fn origin_en(&self) -> (f64, f64) {
        let o = self.inner.lattice().origin_en;
        (o[0], o[1])
    }
    /// Control points along each side of the window.
    #[getter]
    fn window_cp(&self) -> usize {
        self.inner.window_cp()
    }
    /// Global (i, j) of the window's first control point.
    #[getter]
    fn window_origin(&self) -> (i64, i64) {
        let o = self.inner.window_origin();
        (o[0], o[1])
    }
    /// Control points stored in tiles.
    #[getter]
    fn n_control_points(&self) -> usize {
        self.inner.n_control_points()
    }
    /// States in the window, 3 W^2 + 3.
    #[getter]
    fn n_window_states(&self) -> usize {
        self.inner.n_window_states()
    }
    /// The relief sigma in use (the adaptive estimate, or ``relief_sigma_m``), metres.
    #[getter]
    fn relief_sigma_m(&self) -> f64 {
        self.inner.window().relief_sigma()
    }
    /// The adaptive estimate's factor on the position noise (1 = the stated sigmas).
    #[getter]
    fn noise_scale(&self) -> f64 {
        self.inner.window().noise_scale()
    }
    /// Bias B (3,), metres.
    #[getter]
    fn bias<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.bias().to_vec().into_pyarray(py)
    }
    /// The window's state (3 W^2 + 3,), a copy.
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.window().state().to_vec().into_pyarray(py)
    }
    /// The window's covariance (N, N), a copy.
    fn covariance<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let n = self.inner.n_window_states();
        self.inner.window().covariance().to_vec().into_pyarray(py).reshape([n, n])
    }
    /// Filter counters over the map's life.
    #[getter]
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        stats_dict(py, &self.inner.stats())
    }
    /// The map's own counters: window_moves, tiles_created, hits_outside_window.
    #[getter]
    fn map_stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        map_stats_dict(py, &self.inner.map_stats())
    }
    /// The settings, as keyword arguments of the constructor.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        config_dict(py, self.inner.config())
    }

    /// Everything needed to continue the map exactly, as a dict of numbers and arrays.
    fn snapshot<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.inner.snapshot();
        let d = PyDict::new(py);
        let n = s.state.len();
        let w = s.window_cp;
        d.set_item("spacing_m", s.lattice.spacing_m)?;
        d.set_item("origin_en", s.lattice.origin_en.to_vec().into_pyarray(py))?;
        d.set_item("config", config_dict(py, &s.config)?)?;
        d.set_item("window_cp", w)?;
        d.set_item("plane_point", s.fallback.point.to_vec().into_pyarray(py))?;
        d.set_item("plane_normal", s.fallback.normal.to_vec().into_pyarray(py))?;
        d.set_item("window_origin", s.window_origin.to_vec().into_pyarray(py))?;
        d.set_item("state", s.state.into_pyarray(py))?;
        d.set_item("covariance", s.covariance.into_pyarray(py).reshape([n, n])?)?;
        let bc: Vec<f64> = s.build_ctrl.iter().flatten().copied().collect();
        d.set_item("build_ctrl", bc.into_pyarray(py).reshape([w * w, 3])?)?;
        let c = &s.continuation;
        let buv: Vec<f64> = c.beam_uv.iter().flat_map(|uv| uv.unwrap_or([f64::NAN; 2])).collect();
        d.set_item("beam_uv", buv.into_pyarray(py).reshape([c.beam_uv.len(), 2])?)?;
        d.set_item("rejected_run", c.rejected_run)?;
        d.set_item("floor", c.floor.clone().into_pyarray(py))?;
        d.set_item("stats", stats_dict(py, &c.stats)?)?;
        d.set_item("relief_var_m2", c.relief_var_m2)?;
        d.set_item("noise_scale", c.noise_scale)?;
        d.set_item("last_position", c.last_position.unwrap_or([f64::NAN; 3]).to_vec().into_pyarray(py))?;
        d.set_item("command_uv", s.command_uv.unwrap_or([f64::NAN; 2]).to_vec().into_pyarray(py))?;
        d.set_item("command_heading_rad", s.command_heading_rad.unwrap_or(f64::NAN))?;
        d.set_item("map_stats", map_stats_dict(py, &s.stats)?)?;
        let mut keys: Vec<(i64, i64)> = s.tiles.tiles.keys().copied().collect();
        keys.sort();
        let t2 = TILE_CP * TILE_CP;
        let (mut mean, mut var, mut source) = (
            Vec::<f64>::with_capacity(keys.len() * t2 * 3),
            Vec::<f64>::with_capacity(keys.len() * t2 * 3),
            Vec::<u8>::new(),
        );
        let mut gain = Vec::<f64>::with_capacity(keys.len() * t2 * 9);
        for k in &keys {
            let t = &s.tiles.tiles[k];
            mean.extend(t.mean.iter().flatten());
            gain.extend(t.gain.iter().flatten().flatten());
            var.extend(t.var.iter().flatten());
            source.extend(t.source.iter().map(|x| *x as u8));
        }
        let nt = keys.len();
        let kf: Vec<i64> = keys.iter().flat_map(|k| [k.0, k.1]).collect();
        d.set_item("tile_keys", kf.into_pyarray(py).reshape([nt, 2])?)?;
        // (tile, b, a, coordinate): rows north, columns east within a tile.
        d.set_item("tile_mean", mean.into_pyarray(py).reshape([nt, TILE_CP, TILE_CP, 3])?)?;
        d.set_item("tile_var", var.into_pyarray(py).reshape([nt, TILE_CP, TILE_CP, 3])?)?;
        d.set_item("tile_gain", gain.into_pyarray(py).reshape([nt, TILE_CP, TILE_CP, 3, 3])?)?;
        d.set_item("tile_source", source.into_pyarray(py).reshape([nt, TILE_CP, TILE_CP])?)?;
        Ok(d)
    }

    /// A map from a `snapshot()` dict, continuing exactly; `prior` serves new tiles.
    #[staticmethod]
    #[pyo3(signature = (snapshot, prior = None))]
    fn from_snapshot(py: Python<'_>, snapshot: &Bound<'_, PyDict>, prior: Option<Py<PyAny>>) -> PyResult<Self> {
        let cfg_obj = get(snapshot, "config")?;
        let config = filter_config(Some(&cfg_obj), None)?;
        let origin = vector(&get(snapshot, "origin_en")?, "origin_en")?;
        if origin.len() != 2 {
            return Err(invalid("origin_en", format!("expected 2 values, got {}", origin.len())));
        }
        let lattice = Lattice::new(get(snapshot, "spacing_m")?.extract()?, [origin[0], origin[1]])
            .map_err(|e| map_err(e.into()))?;
        let window_cp: usize = get(snapshot, "window_cp")?.extract()?;
        let pp = get(snapshot, "plane_point")?;
        let pn = get(snapshot, "plane_normal")?;
        let fallback = plane(Some(&pp), Some(&pn), lattice.origin_en)?;
        let wo: Vec<i64> = get(snapshot, "window_origin")?.extract()?;
        if wo.len() != 2 {
            return Err(invalid("window_origin", format!("expected 2 values, got {}", wo.len())));
        }
        let state = vector(&get(snapshot, "state")?, "state")?;
        let cov = f64_array(&get(snapshot, "covariance")?, "covariance")?;
        let bc = rows(&get(snapshot, "build_ctrl")?, "build_ctrl", 3)?;
        let buv = rows(&get(snapshot, "beam_uv")?, "beam_uv", 2)?;
        let stats_d = get(snapshot, "stats")?;
        let st = |k: &str| -> PyResult<u64> { stats_d.get_item(k)?.extract() };
        let continuation = FilterContinuation {
            beam_uv: buv.data.chunks(2).map(opt_uv).collect(),
            // Not in a snapshot: the batch update's rays start cold after a restore.
            ray_uv: Vec::new(),
            rejected_run: get(snapshot, "rejected_run")?.extract()?,
            floor: vector(&get(snapshot, "floor")?, "floor")?,
            stats: FilterStats {
                used: st("used")?,
                skipped: st("skipped")?,
                rejected: st("rejected")?,
                projection_failed: st("projection_failed")?,
                diagonal_floored: st("diagonal_floored")?,
                relocks: st("relocks")?,
            },
            // Snapshots written before the adaptive relief noise lack these two.
            relief_var_m2: match snapshot.get_item("relief_var_m2")? {
                Some(v) => v.extract()?,
                None => config.relief_sigma_m.powi(2),
            },
            // Snapshots written before the adaptive position noise lack it.
            noise_scale: match snapshot.get_item("noise_scale")? {
                Some(v) => v.extract()?,
                None => 1.0,
            },
            last_position: match snapshot.get_item("last_position")? {
                Some(v) => {
                    let p = vector(&v, "last_position")?;
                    (p.len() == 3 && p.iter().all(|x| x.is_finite())).then(|| [p[0], p[1], p[2]])
                }
                None => None,
            },
        };
        let cuv = vector(&get(snapshot, "command_uv")?, "command_uv")?;
        let ch: f64 = get(snapshot, "command_heading_rad")?.extract()?;
        let ms = get(snapshot, "map_stats")?;
        let mst = |k: &str| -> PyResult<u64> { ms.get_item(k)?.extract() };
        let stats = MapStats {
            window_moves: mst("window_moves")?,
            tiles_created: mst("tiles_created")?,
            hits_outside_window: mst("hits_outside_window")?,
        };
        let tiles = tiles_from(snapshot)?;
        let snap = MapSnapshot {
            lattice,
            config,
            window_cp,
            fallback,
            window_origin: [wo[0], wo[1]],
            state,
            covariance: cov.data,
            build_ctrl: as_vec3(&bc.data),
            continuation,
            command_uv: opt_uv(&cuv),
            command_heading_rad: ch.is_finite().then_some(ch),
            stats,
            tiles,
        };
        let error: ErrorSlot = Arc::new(Mutex::new(None));
        let boxed = Self::boxed_prior(&prior, py, &error);
        let inner = SplineTerrainMap::restore(snap, boxed).map_err(map_err)?;
        Ok(Self { inner, prior, error })
    }

    /// Save the map to `path` (a `map.zarr` folder, written atomically; the window is flushed
    /// into its tiles first): `seaspline.io.map_store.save_map`.
    fn save(slf: &Bound<'_, Self>, path: &Bound<'_, PyAny>) -> PyResult<()> {
        let py = slf.py();
        py.import("seaspline.io.map_store")?.getattr("save_map")?.call1((slf, path))?;
        Ok(())
    }

    /// A map saved with `save`, continuing exactly; `prior` serves new tiles:
    /// `seaspline.io.map_store.load_map`.
    #[staticmethod]
    #[pyo3(signature = (path, prior = None))]
    fn load<'py>(py: Python<'py>, path: &Bound<'py, PyAny>, prior: Option<Py<PyAny>>) -> PyResult<Bound<'py, PyAny>> {
        py.import("seaspline.io.map_store")?.getattr("load_map")?.call1((path, prior))
    }

    /// The prior callable given at construction (None: the fallback plane only).
    #[getter]
    fn prior(&self, py: Python<'_>) -> Option<Py<PyAny>> {
        self.prior.as_ref().map(|p| p.clone_ref(py))
    }
}

/// Prior heights (up, m) of lattice control points `block` = (i0, j0, ni, nj) (global
/// indices; result (nj, ni)) fitted to a DEM grid `east_m` (nx,), `north_m` (ny,), `up_m`
/// (ny, nx) (NaN = no data) on the lattice of `spacing_m`, `origin_en`, with `margin_cp`
/// extra control points each side; NaN where the DEM does not cover a control point.
#[pyfunction]
#[pyo3(signature = (east_m, north_m, up_m, spacing_m, origin_en, block, margin_cp = 4, smoothing = 1e-4))]
#[allow(clippy::too_many_arguments)]
pub fn fit_lattice_heights<'py>(
    py: Python<'py>,
    east_m: &Bound<'py, PyAny>,
    north_m: &Bound<'py, PyAny>,
    up_m: &Bound<'py, PyAny>,
    spacing_m: f64,
    origin_en: (f64, f64),
    block: (i64, i64, usize, usize),
    margin_cp: usize,
    smoothing: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let lattice = Lattice::new(spacing_m, [origin_en.0, origin_en.1]).map_err(|e| map_err(e.into()))?;
    let (e, n, z) = grid_args(east_m, north_m, up_m)?;
    if e.len() < 2 || n.len() < 2 {
        return Err(invalid("east_m", "the grid needs at least 2 columns and 2 rows"));
    }
    let (ni, nj) = (block.2, block.3);
    if ni == 0 || nj == 0 {
        return Err(invalid("block", format!("needs ni, nj >= 1, got {block:?}")));
    }
    let out = py.detach(|| lattice_heights(&e, &n, &z, &lattice, block, margin_cp, smoothing)).map_err(error::fit)?;
    out.into_pyarray(py).reshape([nj, ni])
}
