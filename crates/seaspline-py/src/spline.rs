//! The spline group of the core: `SplineSurface` and its batch queries (evaluate,
//! derivatives, normals, project, intersect), its constructors from DEM grids and scattered
//! points, and the knot-vector helpers (clamped uniform knots, Greville abscissae,
//! control points per extent).

use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayMethods};
use pyo3::prelude::*;
use rayon::prelude::*;
use seaspline_core::spline::fit;
use seaspline_core::spline::intersect::{intersect_ray, IntersectOptions, RayHit};
use seaspline_core::spline::knots;
use seaspline_core::spline::project::{project_batch, project_from, Candidates, ProjectOptions, Projection};
use seaspline_core::spline::surface::{normal_from, SplineSurface};

use crate::convert::{
    as_uv, as_vec3, f64_array, grid_args, map_batch, parallel, ray_args, require_finite, rows, vector,
};
use crate::error::{self, invalid};

/// A tensor-product B-spline surface S(u, v) (paper eq. 1) in the world frame (east, north,
/// up; metres).
#[pyclass(name = "SplineSurface", module = "seaspline._core", frozen)]
#[derive(Clone)]
pub struct PySplineSurface {
    pub inner: SplineSurface,
}

/// Result of `SplineSurface.project`.
#[pyclass(name = "ProjectionResult", module = "seaspline._core", frozen, get_all)]
pub struct PyProjection {
    /// (n, 2) parameters of the closest points.
    uv: Py<PyArray2<f64>>,
    /// (n, 3) closest surface points, metres.
    point: Py<PyArray2<f64>>,
    /// (n, 3) upward unit normals there.
    normal: Py<PyArray2<f64>>,
    /// (n,) distances, metres.
    distance_m: Py<PyArray1<f64>>,
    /// (n,) whether Newton converged.
    converged: Py<PyArray1<bool>>,
    /// (n,) Newton iterations used.
    iterations: Py<PyArray1<u32>>,
}

/// Result of `SplineSurface.intersect`.
#[pyclass(name = "IntersectionResult", module = "seaspline._core", frozen, get_all)]
pub struct PyIntersection {
    /// (n,) range along the unit direction, metres; NaN where the ray misses.
    range_m: Py<PyArray1<f64>>,
    /// (n, 2) parameters of the hits (NaN on a miss).
    uv: Py<PyArray2<f64>>,
    /// (n, 3) hit points, metres (NaN on a miss).
    point: Py<PyArray2<f64>>,
}

fn mat2<'py>(py: Python<'py>, data: Vec<f64>, k: usize) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let n = data.len() / k;
    data.into_pyarray(py).reshape([n, k])
}

impl PySplineSurface {
    fn uv_arg(&self, uv: &Bound<'_, PyAny>, arg: &str) -> PyResult<Vec<[f64; 2]>> {
        let a = rows(uv, arg, 2)?;
        let uv = as_uv(&a.data);
        for (i, &[u, v]) in uv.iter().enumerate() {
            self.inner.check_uv(i, u, v).map_err(error::surface)?;
        }
        Ok(uv)
    }
}

fn n_ctrl(extent: f64, cp_per_km: f64, degree: usize) -> PyResult<usize> {
    knots::n_ctrl_for_extent(extent, cp_per_km, degree).map_err(|e| error::knot("cp_per_km", e))
}

fn site_box_arg(site_box: Option<&Bound<'_, PyAny>>) -> PyResult<Option<[f64; 4]>> {
    let Some(obj) = site_box else { return Ok(None) };
    let b = vector(obj, "site_box")?;
    if b.len() != 4 {
        return Err(invalid("site_box", format!("expected [e0, n0, e1, n1], got {} values", b.len())));
    }
    Ok(Some([b[0], b[1], b[2], b[3]]))
}

#[pymethods]
impl PySplineSurface {
    /// Build a surface from knot vectors (non-decreasing, len = n + degree + 1) and control
    /// points of shape (nu, nv, 3), metres.
    #[new]
    #[pyo3(signature = (knots_u, knots_v, control_points, degree = 3))]
    fn new(
        knots_u: &Bound<'_, PyAny>,
        knots_v: &Bound<'_, PyAny>,
        control_points: &Bound<'_, PyAny>,
        degree: usize,
    ) -> PyResult<Self> {
        knots::check_degree(degree).map_err(|e| error::knot("degree", e))?;
        let ku = vector(knots_u, "knots_u")?;
        let kv = vector(knots_v, "knots_v")?;
        let cp = f64_array(control_points, "control_points")?;
        let nu = ku.len().saturating_sub(degree + 1);
        let nv = kv.len().saturating_sub(degree + 1);
        if cp.shape != [nu, nv, 3] {
            return Err(invalid(
                "control_points",
                format!(
                    "expected shape (nu, nv, 3) = ({nu}, {nv}, 3) from the knot vectors and degree {degree}, got {:?}",
                    cp.shape
                ),
            ));
        }
        // Input is (nu, nv, 3) C-order; the core stores u fastest.
        let mut ctrl = vec![[0.0; 3]; nu * nv];
        for i in 0..nu {
            for j in 0..nv {
                let s = (i * nv + j) * 3;
                ctrl[i + nu * j] = [cp.data[s], cp.data[s + 1], cp.data[s + 2]];
            }
        }
        let inner = SplineSurface::new(degree, ku, kv, nu, nv, ctrl).map_err(error::surface)?;
        Ok(Self { inner })
    }

    /// Polynomial degree p.
    #[getter]
    fn degree(&self) -> usize {
        self.inner.degree()
    }

    /// Knot vector in u, (nu + p + 1,), a copy.
    #[getter]
    fn knots_u<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.knots_u().to_vec().into_pyarray(py)
    }

    /// Knot vector in v, (nv + p + 1,), a copy.
    #[getter]
    fn knots_v<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.knots_v().to_vec().into_pyarray(py)
    }

    /// Number of control points along u and v.
    #[getter]
    fn shape(&self) -> (usize, usize) {
        (self.inner.nu(), self.inner.nv())
    }

    /// Control points, (nu, nv, 3), metres, a copy.
    #[getter]
    fn control_points<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let (nu, nv) = (self.inner.nu(), self.inner.nv());
        let c = self.inner.control_points();
        let mut out = Vec::with_capacity(nu * nv * 3);
        for i in 0..nu {
            for j in 0..nv {
                out.extend_from_slice(&c[i + nu * j]);
            }
        }
        out.into_pyarray(py).reshape([nu, nv, 3])
    }

    /// Parameter domain ((u0, u1), (v0, v1)).
    #[getter]
    fn domain(&self) -> ((f64, f64), (f64, f64)) {
        (self.inner.domain_u(), self.inner.domain_v())
    }

    /// S(u, v) for uv (n, 2) -> (n, 3), metres.
    fn evaluate<'py>(&self, py: Python<'py>, uv: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let uv = self.uv_arg(uv, "uv")?;
        let out = py.detach(|| {
            let mut out = Vec::with_capacity(uv.len() * 3);
            for &[u, v] in &uv {
                out.extend_from_slice(&self.inner.point(u, v));
            }
            out
        });
        mat2(py, out, 3)
    }

    /// S, Su, Sv, Suu, Suv, Svv at uv (n, 2), each (n, 3) (metres per unit parameter^k);
    /// with `normals=True` also the upward unit normals (n, 3) from the same evaluation.
    #[pyo3(signature = (uv, normals = false))]
    fn derivatives<'py>(
        &self,
        py: Python<'py>,
        uv: &Bound<'py, PyAny>,
        normals: bool,
    ) -> PyResult<Vec<Bound<'py, PyArray2<f64>>>> {
        let uv = self.uv_arg(uv, "uv")?;
        // One batch call writes every output in place (no per-point packing); one thread
        // (evaluation is cheap next to filling the outputs).
        let outs = py.detach(|| {
            let m = uv.len();
            let mut outs: [Vec<f64>; 7] = std::array::from_fn(|k| vec![0.0; if k < 6 || normals { m * 3 } else { 0 }]);
            let [s, su, sv, suu, suv, svv, nrm] = &mut outs;
            let nrm = normals.then_some(nrm.as_mut_slice());
            self.inner.derivs_batch(&uv, [s, su, sv, suu, suv, svv], nrm);
            outs
        });
        let take = if normals { 7 } else { 6 };
        outs.into_iter().take(take).map(|o| mat2(py, o, 3)).collect()
    }

    /// Upward unit normals (paper eq. 14) at uv (n, 2) -> (n, 3); NaN where degenerate.
    fn normals<'py>(&self, py: Python<'py>, uv: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let uv = self.uv_arg(uv, "uv")?;
        let out = py.detach(|| {
            let mut out = Vec::with_capacity(uv.len() * 3);
            for &[u, v] in &uv {
                out.extend_from_slice(&normal_from(&self.inner.derivs(u, v)).unwrap_or([f64::NAN; 3]));
            }
            out
        });
        mat2(py, out, 3)
    }

    /// Closest points to `points` (n, 3), metres (paper eqs. 10-14).
    ///
    /// `uv0` (n, 2) warm-starts each point (a point that does not converge from it is
    /// retried cold); without it every point starts from a candidate grid.
    /// `cold_fallback=False` reports a warm start's own result even if it did not converge.
    #[pyo3(signature = (points, uv0 = None, max_iter = 40, cold_fallback = true))]
    fn project(
        &self,
        py: Python<'_>,
        points: &Bound<'_, PyAny>,
        uv0: Option<&Bound<'_, PyAny>>,
        max_iter: usize,
        cold_fallback: bool,
    ) -> PyResult<PyProjection> {
        let a = rows(points, "points", 3)?;
        require_finite(&a.data, "points", 3)?;
        let pts = as_vec3(&a.data);
        let uv0 = match uv0 {
            Some(obj) => {
                let uv = self.uv_arg(obj, "uv0")?;
                if uv.len() != pts.len() {
                    return Err(invalid("uv0", format!("expected {} rows like points, got {}", pts.len(), uv.len())));
                }
                Some(uv)
            }
            None => None,
        };
        let opts = ProjectOptions { max_iter, ..Default::default() };
        let res = py.detach(|| match (&uv0, cold_fallback) {
            (Some(uv), false) => {
                let pairs: Vec<(&[f64; 3], &[f64; 2])> = pts.iter().zip(uv).collect();
                map_batch(&pairs, |(p, [u, v])| project_from(&self.inner, p, *u, *v, &opts))
            }
            _ => {
                // Chunks keep one cold-start candidate grid per worker.
                let chunk = if parallel(pts.len()) { 2048 } else { pts.len().max(1) };
                let idx: Vec<usize> = (0..pts.len()).step_by(chunk).collect();
                let run = |&start: &usize| {
                    let end = (start + chunk).min(pts.len());
                    let mut out = vec![Projection::failed(); end - start];
                    let uv = uv0.as_ref().map(|u| &u[start..end]);
                    project_batch(&self.inner, &pts[start..end], uv, &opts, &mut out);
                    out
                };
                let parts: Vec<Vec<Projection>> =
                    if idx.len() > 1 { idx.par_iter().map(run).collect() } else { idx.iter().map(run).collect() };
                parts.concat()
            }
        });
        Ok(PyProjection {
            uv: mat2(py, res.iter().flat_map(|r| r.uv).collect(), 2)?.unbind(),
            point: mat2(py, res.iter().flat_map(|r| r.point).collect(), 3)?.unbind(),
            normal: mat2(py, res.iter().flat_map(|r| r.normal).collect(), 3)?.unbind(),
            distance_m: res.iter().map(|r| r.distance_m).collect::<Vec<_>>().into_pyarray(py).unbind(),
            converged: res.iter().map(|r| r.converged).collect::<Vec<_>>().into_pyarray(py).unbind(),
            iterations: res.iter().map(|r| r.iterations).collect::<Vec<_>>().into_pyarray(py).unbind(),
        })
    }

    /// First hits of rays `origins` (n, 3) + t `directions` (n, 3), 0 <= t <= max_range_m.
    ///
    /// Directions are normalised; `range_m` is along the unit direction (NaN = no hit).
    #[pyo3(signature = (origins, directions, max_range_m = 1.0e4, uv0 = None))]
    fn intersect(
        &self,
        py: Python<'_>,
        origins: &Bound<'_, PyAny>,
        directions: &Bound<'_, PyAny>,
        max_range_m: f64,
        uv0: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyIntersection> {
        let (os, ds) = ray_args(origins, directions)?;
        if max_range_m.is_nan() || max_range_m <= 0.0 {
            return Err(invalid("max_range_m", format!("must be positive, got {max_range_m}")));
        }
        let uv0 = match uv0 {
            Some(obj) => Some(self.uv_arg(obj, "uv0")?),
            None => None,
        };
        let opts = IntersectOptions { max_range_m, ..Default::default() };
        let hits: Vec<RayHit> = py.detach(|| {
            let mut cands = Candidates::new(&self.inner, &opts.project);
            let mut prev: Option<[f64; 2]> = None;
            os.iter()
                .zip(&ds)
                .enumerate()
                .map(|(k, (o, d))| {
                    // Consecutive rays are usually close: warm-start from the last hit.
                    let start = uv0.as_ref().map(|uv| uv[k]).or(prev);
                    let h = intersect_ray(&self.inner, o, d, start, &mut cands, &opts);
                    if h.range_m.is_finite() {
                        prev = Some(h.uv);
                    }
                    h
                })
                .collect()
        });
        Ok(PyIntersection {
            range_m: hits.iter().map(|h| h.range_m).collect::<Vec<_>>().into_pyarray(py).unbind(),
            uv: mat2(py, hits.iter().flat_map(|h| h.uv).collect(), 2)?.unbind(),
            point: mat2(py, hits.iter().flat_map(|h| h.point).collect(), 3)?.unbind(),
        })
    }

    /// Least-squares height-field fit of a DEM grid (paper sec. 4.2).
    ///
    /// east_m (nx,), north_m (ny,) strictly monotonic; up_m (ny, nx) elevation, NaN = no
    /// data; cp_per_km control points per kilometre; site_box [e0, n0, e1, n1] (default:
    /// the grid's extent); smoothing >= 0 (dimensionless) keeps unobserved control points
    /// defined.
    #[staticmethod]
    #[pyo3(signature = (east_m, north_m, up_m, cp_per_km, degree = 3, site_box = None, smoothing = fit::DEFAULT_SMOOTHING))]
    #[allow(clippy::too_many_arguments)]
    fn fit_dem(
        py: Python<'_>,
        east_m: &Bound<'_, PyAny>,
        north_m: &Bound<'_, PyAny>,
        up_m: &Bound<'_, PyAny>,
        cp_per_km: f64,
        degree: usize,
        site_box: Option<&Bound<'_, PyAny>>,
        smoothing: f64,
    ) -> PyResult<Self> {
        knots::check_degree(degree).map_err(|e| error::knot("degree", e))?;
        let (e, n, z) = grid_args(east_m, north_m, up_m)?;
        if e.len() < 2 || n.len() < 2 {
            return Err(invalid("east_m", "the grid needs at least 2 columns and 2 rows"));
        }
        let sb = site_box_arg(site_box)?;
        let span = |xs: &[f64]| (xs[xs.len() - 1] - xs[0]).abs();
        let (wx, wy) = match sb {
            Some(b) => (b[2] - b[0], b[3] - b[1]),
            None => (span(&e), span(&n)),
        };
        let nu = n_ctrl(wx, cp_per_km, degree)?;
        let nv = n_ctrl(wy, cp_per_km, degree)?;
        let inner = py.detach(|| fit::fit_grid(&e, &n, &z, sb, nu, nv, degree, smoothing)).map_err(error::fit)?;
        Ok(Self { inner })
    }

    /// Least-squares height-field fit of scattered points x_m, y_m, z_m (n,) over
    /// site_box [e0, n0, e1, n1] at cp_per_km; non-finite points and points outside are
    /// ignored.
    #[staticmethod]
    #[pyo3(signature = (x_m, y_m, z_m, site_box, cp_per_km, degree = 3, smoothing = fit::DEFAULT_SMOOTHING))]
    #[allow(clippy::too_many_arguments)]
    fn fit_points(
        py: Python<'_>,
        x_m: &Bound<'_, PyAny>,
        y_m: &Bound<'_, PyAny>,
        z_m: &Bound<'_, PyAny>,
        site_box: &Bound<'_, PyAny>,
        cp_per_km: f64,
        degree: usize,
        smoothing: f64,
    ) -> PyResult<Self> {
        knots::check_degree(degree).map_err(|e| error::knot("degree", e))?;
        let (x, y, z) = (vector(x_m, "x_m")?, vector(y_m, "y_m")?, vector(z_m, "z_m")?);
        let b = site_box_arg(Some(site_box))?.expect("site_box given");
        let nu = n_ctrl(b[2] - b[0], cp_per_km, degree)?;
        let nv = n_ctrl(b[3] - b[1], cp_per_km, degree)?;
        let inner = py.detach(|| fit::fit_points(&x, &y, &z, b, nu, nv, degree, smoothing)).map_err(error::fit)?;
        Ok(Self { inner })
    }

    /// A copy with new control points (nu, nv, 3), same knots.
    fn with_control_points(&self, control_points: &Bound<'_, PyAny>) -> PyResult<Self> {
        let ku = self.inner.knots_u().to_vec().into_pyarray(control_points.py());
        let kv = self.inner.knots_v().to_vec().into_pyarray(control_points.py());
        Self::new(ku.as_any(), kv.as_any(), control_points, self.inner.degree())
    }

    fn __repr__(&self) -> String {
        format!("SplineSurface(degree={}, shape=({}, {}))", self.inner.degree(), self.inner.nu(), self.inner.nv())
    }
}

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
