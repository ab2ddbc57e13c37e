//! Array arguments: coercion to float64 and shape checks with the argument's name.

use numpy::{AllowTypeChange, PyArrayLike, PyUntypedArrayMethods};
use pyo3::prelude::*;
use rayon::prelude::*;

use crate::error::invalid;

/// An argument as a contiguous float64 buffer and its shape.
pub struct F64Array {
    pub data: Vec<f64>,
    pub shape: Vec<usize>,
}

/// Coerce `obj` to float64 (lists and integer arrays are accepted).
pub fn f64_array(obj: &Bound<'_, PyAny>, arg: &str) -> PyResult<F64Array> {
    let arr: PyArrayLike<'_, f64, numpy::IxDyn, AllowTypeChange> =
        obj.extract().map_err(|_| invalid(arg, format!("expected an array of numbers, got {}", type_name(obj))))?;
    let shape = arr.shape().to_vec();
    let data = arr.as_array().iter().copied().collect();
    Ok(F64Array { data, shape })
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into())
}

/// An (n, k) array; a single row (k,) is promoted to (1, k).
pub fn rows(obj: &Bound<'_, PyAny>, arg: &str, k: usize) -> PyResult<F64Array> {
    let mut a = f64_array(obj, arg)?;
    if a.shape.len() == 1 && a.shape[0] == k {
        a.shape = vec![1, k];
    }
    if a.shape.len() != 2 || a.shape[1] != k {
        return Err(invalid(arg, format!("expected shape (n, {k}), got {:?}", a.shape)));
    }
    Ok(a)
}

/// A 1-D array.
pub fn vector(obj: &Bound<'_, PyAny>, arg: &str) -> PyResult<Vec<f64>> {
    let a = f64_array(obj, arg)?;
    if a.shape.len() != 1 {
        return Err(invalid(arg, format!("expected a 1-D array, got shape {:?}", a.shape)));
    }
    Ok(a.data)
}

/// Error naming the first non-finite entry.
pub fn require_finite(data: &[f64], arg: &str, k: usize) -> PyResult<()> {
    if let Some(i) = data.iter().position(|x| !x.is_finite()) {
        return Err(invalid(arg, format!("row {} has a non-finite value ({})", i / k, data[i])));
    }
    Ok(())
}

/// Rows of 3 as points.
pub fn as_vec3(data: &[f64]) -> Vec<[f64; 3]> {
    data.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// Rows of 2 as (u, v) pairs.
pub fn as_uv(data: &[f64]) -> Vec<[f64; 2]> {
    data.chunks_exact(2).map(|c| [c[0], c[1]]).collect()
}

/// A number argument that must be finite and >= 0 (a radius, a time constant).
pub fn finite_non_negative(value: f64, arg: &str) -> PyResult<f64> {
    if value >= 0.0 && value.is_finite() {
        Ok(value)
    } else {
        Err(invalid(arg, format!("must be finite and >= 0, got {value}")))
    }
}

/// A finite 3-vector argument (e.g. a position), metres.
pub fn vec3_arg(obj: &Bound<'_, PyAny>, arg: &str) -> PyResult<[f64; 3]> {
    let p = vector(obj, arg)?;
    if p.len() != 3 {
        return Err(invalid(arg, format!("expected 3 values, got {}", p.len())));
    }
    require_finite(&p, arg, 3)?;
    Ok([p[0], p[1], p[2]])
}

/// Ray origins and directions as point lists.
pub type Rays = (Vec<[f64; 3]>, Vec<[f64; 3]>);

/// Ray origins and directions, both (n, 3), finite, same shape, no zero direction.
pub fn ray_args(origins: &Bound<'_, PyAny>, directions: &Bound<'_, PyAny>) -> PyResult<Rays> {
    let o = rows(origins, "origins", 3)?;
    let d = rows(directions, "directions", 3)?;
    require_finite(&o.data, "origins", 3)?;
    require_finite(&d.data, "directions", 3)?;
    if o.shape != d.shape {
        return Err(invalid("directions", format!("shape {:?} differs from origins {:?}", d.shape, o.shape)));
    }
    if let Some(i) = d.data.chunks_exact(3).position(|c| c.iter().all(|&x| x == 0.0)) {
        return Err(invalid("directions", format!("row {i} is the zero vector")));
    }
    Ok((as_vec3(&o.data), as_vec3(&d.data)))
}

/// A regular grid's axes east_m (nx,), north_m (ny,) and heights up_m (ny, nx) (row-major).
pub fn grid_args(
    east_m: &Bound<'_, PyAny>,
    north_m: &Bound<'_, PyAny>,
    up_m: &Bound<'_, PyAny>,
) -> PyResult<(Vec<f64>, Vec<f64>, Vec<f64>)> {
    let e = vector(east_m, "east_m")?;
    let n = vector(north_m, "north_m")?;
    let z = f64_array(up_m, "up_m")?;
    if z.shape != [n.len(), e.len()] {
        return Err(invalid(
            "up_m",
            format!("expected shape (ny, nx) = ({}, {}), got {:?}", n.len(), e.len(), z.shape),
        ));
    }
    Ok((e, n, z.data))
}

/// A ping as the filter and the map take it: position, beam directions, ranges.
pub type Ping = ([f64; 3], Vec<[f64; 3]>, Vec<f64>);

/// One ping's arguments: transducer `position` (3,), beam `directions` (k, 3), finite, and
/// `ranges_m` (k,) (NaN allowed: no lock), as the filter and the map take them.
pub fn ping_args(
    position: &Bound<'_, PyAny>,
    directions: &Bound<'_, PyAny>,
    ranges_m: &Bound<'_, PyAny>,
) -> PyResult<Ping> {
    let p = vec3_arg(position, "position")?;
    let d = rows(directions, "directions", 3)?;
    require_finite(&d.data, "directions", 3)?;
    let r = vector(ranges_m, "ranges_m")?;
    Ok((p, as_vec3(&d.data), r))
}

/// Batches at least this long (projections, map heights) are spread over rayon's thread pool
/// (RAYON_NUM_THREADS); shorter ones, and the cheap evaluations (whose cost is packing the
/// outputs), run on the calling thread.
pub const PARALLEL_MIN: usize = 4096;

/// Whether a batch of `n` items is worth spreading over the thread pool.
pub fn parallel(n: usize) -> bool {
    n >= PARALLEL_MIN && rayon::current_num_threads() > 1
}

/// `f` over every item, in order; in parallel chunks for long batches.
pub fn map_batch<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    if parallel(items.len()) {
        items.par_iter().with_min_len(1024).map(&f).collect()
    } else {
        items.iter().map(f).collect()
    }
}
