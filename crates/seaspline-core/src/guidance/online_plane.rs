//! Online initialisation's first map (paper sec. 4.2): before any DEM is known, a spline
//! over the site box that is the plane fitted through the first ping's beam hits. The
//! filter then learns the terrain from there.

use crate::geom::Vec3;
use crate::spline::knots;
use crate::spline::{SplineSurface, SurfaceError};

/// Online initialisation (paper sec. 4.2): a plane spline over `site_box` with upward unit
/// normal `normal` through `point`; control points at the Greville abscissae.
pub fn plane_surface(
    site_box: [f64; 4],
    cp_per_km: f64,
    degree: usize,
    normal: &Vec3,
    point: &Vec3,
) -> Result<SplineSurface, SurfaceError> {
    let [e0, n0, e1, n1] = site_box;
    let to_err = |direction, source| SurfaceError::Knots { direction, source };
    let nu = knots::n_ctrl_for_extent(e1 - e0, cp_per_km, degree).map_err(|e| to_err('u', e))?;
    let nv = knots::n_ctrl_for_extent(n1 - n0, cp_per_km, degree).map_err(|e| to_err('v', e))?;
    let ku = knots::clamped_uniform(nu, degree).map_err(|e| to_err('u', e))?;
    let kv = knots::clamped_uniform(nv, degree).map_err(|e| to_err('v', e))?;
    let (gu, gv) = (knots::greville(&ku, degree), knots::greville(&kv, degree));
    // A near-vertical normal would give an unbounded plane height: keep slopes <= 80 deg.
    let up = normal[2].max(0.17);
    let mut ctrl = Vec::with_capacity(nu * nv);
    for &v in &gv {
        for &u in &gu {
            let (x, y) = (e0 + (e1 - e0) * u, n0 + (n1 - n0) * v);
            let z = point[2] - (normal[0] * (x - point[0]) + normal[1] * (y - point[1])) / up;
            ctrl.push([x, y, z]);
        }
    }
    SplineSurface::new(degree, ku, kv, nu, nv, ctrl)
}
