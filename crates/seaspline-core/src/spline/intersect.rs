//! First intersection of a ray with a spline surface: predicted DVL ranges and simulated
//! beams.
//!
//! Sphere tracing with the point-projection distance: the distance from the current ray
//! point to the surface patch is a step that cannot cross the patch, so the march never
//! skips the first hit (as long as the warm-started projection finds the closest point).
//! Near the surface a 3x3 Newton solve of S(u, v) = o + t d makes the hit exact.

use super::project::{project_cold, project_from, Candidates, ProjectOptions};
use super::surface::SplineSurface;
use crate::geom::{norm, Vec3};

/// Tuning of the ray march.
#[derive(Debug, Clone, Copy)]
pub struct IntersectOptions {
    /// Projection settings used at every march step.
    pub project: ProjectOptions,
    /// Rays longer than this have no hit, metres.
    pub max_range_m: f64,
    /// March step cap.
    pub max_steps: usize,
    /// Start the exact Newton solve once this close to the surface, metres.
    pub refine_distance_m: f64,
    /// Accept a hit when |S(u, v) - (o + t d)| is below this, metres.
    pub tol_m: f64,
}

impl Default for IntersectOptions {
    fn default() -> Self {
        Self {
            project: ProjectOptions::default(),
            max_range_m: 1.0e4,
            max_steps: 400,
            refine_distance_m: 0.5,
            tol_m: 1e-9,
        }
    }
}

/// First hit of a ray; `range_m` is NaN (and uv, point NaN) when there is none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    /// Distance along the unit direction from the origin, metres.
    pub range_m: f64,
    pub uv: [f64; 2],
    pub point: Vec3,
}

impl RayHit {
    pub fn miss() -> Self {
        Self { range_m: f64::NAN, uv: [f64::NAN; 2], point: [f64::NAN; 3] }
    }
}

/// First intersection of the ray `origin + t * direction` (t >= 0) with the surface.
///
/// `direction` need not be unit length; `range_m` is measured along its unit vector.
/// `uv0` warm-starts the march (e.g. the previous ping's hit); `candidates` serves cold starts.
pub fn intersect_ray(
    surface: &SplineSurface,
    origin: &Vec3,
    direction: &Vec3,
    uv0: Option<[f64; 2]>,
    candidates: &mut Candidates,
    opts: &IntersectOptions,
) -> RayHit {
    let len = norm(direction);
    if !(len > 0.0 && len.is_finite() && origin.iter().all(|x| x.is_finite())) {
        return RayHit::miss();
    }
    let d = [direction[0] / len, direction[1] / len, direction[2] / len];
    let at = |t: f64| [origin[0] + t * d[0], origin[1] + t * d[1], origin[2] + t * d[2]];
    let popts = &opts.project;
    let mut pr = match uv0 {
        Some([u, v]) => {
            let pr = project_from(surface, origin, u, v, popts);
            if pr.converged {
                pr
            } else {
                project_cold(surface, origin, candidates, popts)
            }
        }
        None => project_cold(surface, origin, candidates, popts),
    };
    let mut t = 0.0;
    for _ in 0..opts.max_steps {
        if !pr.distance_m.is_finite() {
            return RayHit::miss();
        }
        if pr.distance_m <= opts.refine_distance_m {
            if let Some(hit) = newton_hit(surface, origin, &d, t, pr.uv, opts) {
                return hit;
            }
            if pr.distance_m <= opts.tol_m {
                return RayHit { range_m: t, uv: pr.uv, point: pr.point };
            }
        }
        t += pr.distance_m;
        if t > opts.max_range_m {
            return RayHit::miss();
        }
        pr = project_from(surface, &at(t), pr.uv[0], pr.uv[1], popts);
    }
    RayHit::miss()
}

/// Newton on F(u, v, t) = S(u, v) - o - t d = 0 from (uv, t0); the root must lie in the
/// domain, not behind the part of the ray already cleared, and within range.
fn newton_hit(
    surface: &SplineSurface,
    o: &Vec3,
    d: &Vec3,
    t0: f64,
    uv: [f64; 2],
    opts: &IntersectOptions,
) -> Option<RayHit> {
    let (umin, umax) = surface.domain_u();
    let (vmin, vmax) = surface.domain_v();
    let (mut u, mut v, mut t) = (uv[0], uv[1], t0);
    for _ in 0..30 {
        let der = surface.derivs(u, v);
        let f = [der.s[0] - o[0] - t * d[0], der.s[1] - o[1] - t * d[1], der.s[2] - o[2] - t * d[2]];
        if norm(&f) <= opts.tol_m.max(1e-12 * (1.0 + norm(&der.s))) {
            let inside = (umin..=umax).contains(&u) && (vmin..=vmax).contains(&v);
            if inside && t >= t0 - opts.refine_distance_m && t >= 0.0 && t <= opts.max_range_m {
                return Some(RayHit { range_m: t, uv: [u, v], point: der.s });
            }
            return None;
        }
        // Solve [Su Sv -d] [du dv dt]^T = -f by Cramer's rule.
        let (a, b, c) = (der.su, der.sv, [-d[0], -d[1], -d[2]]);
        let det3 = |x: &Vec3, y: &Vec3, z: &Vec3| {
            x[0] * (y[1] * z[2] - y[2] * z[1]) - y[0] * (x[1] * z[2] - x[2] * z[1]) + z[0] * (x[1] * y[2] - x[2] * y[1])
        };
        let det = det3(&a, &b, &c);
        if det.abs() < 1e-300 {
            return None;
        }
        let rhs = [-f[0], -f[1], -f[2]];
        let du = det3(&rhs, &b, &c) / det;
        let dv = det3(&a, &rhs, &c) / det;
        let dt = det3(&a, &b, &rhs) / det;
        // Evaluation clamps (u, v) to the domain; a root outside it never converges.
        (u, v) = surface.clamp_uv(u + du, v + dv);
        t += dt;
        if !t.is_finite() {
            return None;
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spline::surface::tests::height_field;

    #[test]
    fn ray_hits_inclined_plane_exactly() {
        let s = height_field(6, 6, 100.0, 100.0, |x, y| 0.4 * x - 0.2 * y - 20.0);
        let opts = IntersectOptions::default();
        let mut c = Candidates::new(&s, &opts.project);
        let o = [50.0, 50.0, 10.0];
        for d in [[0.0, 0.0, -1.0], [0.3, -0.2, -1.0], [-0.5, 0.5, -0.8]] {
            let hit = intersect_ray(&s, &o, &d, None, &mut c, &opts);
            // Analytic: z(o + t dh) = o_z + t dz with unit d.
            let l = norm(&d);
            let du = [d[0] / l, d[1] / l, d[2] / l];
            let t = (0.4 * o[0] - 0.2 * o[1] - 20.0 - o[2]) / (du[2] - 0.4 * du[0] + 0.2 * du[1]);
            assert!((hit.range_m - t).abs() < 1e-6, "{d:?}: {} vs {t}", hit.range_m);
        }
    }

    #[test]
    fn ray_away_from_surface_misses() {
        let s = height_field(5, 5, 10.0, 10.0, |_, _| 0.0);
        let opts = IntersectOptions { max_range_m: 100.0, ..Default::default() };
        let mut c = Candidates::new(&s, &opts.project);
        assert!(intersect_ray(&s, &[5.0, 5.0, 3.0], &[0.0, 0.0, 1.0], None, &mut c, &opts).range_m.is_nan());
        assert!(intersect_ray(&s, &[5.0, 5.0, 3.0], &[1.0, 0.0, -0.01], None, &mut c, &opts).range_m.is_nan());
        let short = IntersectOptions { max_range_m: 2.0, ..Default::default() };
        assert!(intersect_ray(&s, &[5.0, 5.0, 3.0], &[0.0, 0.0, -1.0], None, &mut c, &short).range_m.is_nan());
    }
}
