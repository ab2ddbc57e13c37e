//! The simulation group of the core: `HeightGrid`, exact ray casting against a regular
//! (bilinear) height grid, and pinhole rendering of it.

use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use seaspline_core::sim::grid::HeightGrid;
use seaspline_core::sim::render::{render, Pinhole};

use crate::convert::{f64_array, grid_args, ray_args, rows, vec3_arg};
use crate::error::{self, invalid};

/// A rendered image and its four corner hit points.
type Rendered<'py> = (Bound<'py, PyArray2<f32>>, Bound<'py, PyArray2<f64>>);

/// A regular height grid `up_m[j, i]` at (`east_m[i]`, `north_m[j]`), metres, bilinear in
/// between; both axes increasing and evenly spaced.
#[pyclass(name = "HeightGrid", module = "seaspline._core", frozen)]
pub struct PyHeightGrid {
    inner: HeightGrid,
}

fn spacing(xs: &[f64], arg: &str) -> PyResult<f64> {
    if xs.len() < 2 {
        return Err(invalid(arg, format!("need at least 2 values, got {}", xs.len())));
    }
    let d = (xs[xs.len() - 1] - xs[0]) / (xs.len() - 1) as f64;
    if !(d > 0.0) {
        return Err(invalid(arg, "must increase"));
    }
    for (i, w) in xs.windows(2).enumerate() {
        if ((w[1] - w[0]) - d).abs() > 1e-6 * d {
            return Err(invalid(arg, format!("must be evenly spaced; step {} is {} (expected {d})", i, w[1] - w[0])));
        }
    }
    Ok(d)
}

#[pymethods]
impl PyHeightGrid {
    #[new]
    fn new(east_m: &Bound<'_, PyAny>, north_m: &Bound<'_, PyAny>, up_m: &Bound<'_, PyAny>) -> PyResult<Self> {
        let (e, n, z) = grid_args(east_m, north_m, up_m)?;
        let (dx, dy) = (spacing(&e, "east_m")?, spacing(&n, "north_m")?);
        let inner = HeightGrid::new(e[0], n[0], dx, dy, e.len(), n.len(), z).map_err(error::grid)?;
        Ok(Self { inner })
    }

    /// First-hit ranges (n,) along unit `directions` (n, 3) from `origins` (n, 3), metres;
    /// NaN where the ray leaves the grid or exceeds `max_range_m`.
    #[pyo3(signature = (origins, directions, max_range_m = 1.0e4))]
    fn ray_cast<'py>(
        &self,
        py: Python<'py>,
        origins: &Bound<'py, PyAny>,
        directions: &Bound<'py, PyAny>,
        max_range_m: f64,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (os, ds) = ray_args(origins, directions)?;
        let out: Vec<f64> =
            py.detach(|| os.iter().zip(&ds).map(|(o, d)| self.inner.ray_cast(o, d, max_range_m)).collect());
        Ok(out.into_pyarray(py))
    }

    /// Render a pinhole camera image: `origin` (3,) world metres, `rotation` (3, 3) camera to
    /// world (columns: image right, image down, optical axis, in ENU), `width` x `height`
    /// pixels, horizontal field of view `hfov_deg`. Lit from the camera; procedural seafloor
    /// texture from `seed`. Returns (image (height, width) float32, NaN where a ray misses;
    /// corners (4, 3): world hits of the top-left, top-right, bottom-right, bottom-left pixels).
    #[pyo3(signature = (origin, rotation, width, height, hfov_deg, max_range_m = 50.0, seed = 0))]
    #[allow(clippy::too_many_arguments)]
    fn render<'py>(
        &self,
        py: Python<'py>,
        origin: &Bound<'py, PyAny>,
        rotation: &Bound<'py, PyAny>,
        width: usize,
        height: usize,
        hfov_deg: f64,
        max_range_m: f64,
        seed: u64,
    ) -> PyResult<Rendered<'py>> {
        let o = vec3_arg(origin, "origin")?;
        let r = f64_array(rotation, "rotation")?;
        if r.shape != [3, 3] || !r.data.iter().all(|v| v.is_finite()) {
            return Err(invalid("rotation", format!("expected a finite (3, 3) matrix, got shape {:?}", r.shape)));
        }
        if width < 2 || height < 2 || width * height > 16_000_000 {
            return Err(invalid("width", format!("image must be between 2 x 2 and 16 Mpixel, got {width} x {height}")));
        }
        if !(hfov_deg > 0.0 && hfov_deg < 170.0) {
            return Err(invalid("hfov_deg", format!("must be in (0, 170), got {hfov_deg}")));
        }
        let rot =
            [[r.data[0], r.data[1], r.data[2]], [r.data[3], r.data[4], r.data[5]], [r.data[6], r.data[7], r.data[8]]];
        let cam = Pinhole::from_fov(width, height, hfov_deg);
        let (img, corners) = py.detach(|| render(&self.inner, &cam, &o, &rot, max_range_m, seed));
        let c: Vec<f64> = corners.iter().flatten().copied().collect();
        Ok((img.into_pyarray(py).reshape([height, width])?, c.into_pyarray(py).reshape([4, 3])?))
    }

    /// Bilinear heights (n,) at points (n, 2) east/north; NaN outside.
    fn height<'py>(&self, py: Python<'py>, points: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let p = rows(points, "points", 2)?;
        let out: Vec<f64> = p.data.chunks_exact(2).map(|c| self.inner.height(c[0], c[1])).collect();
        Ok(out.into_pyarray(py))
    }
}
