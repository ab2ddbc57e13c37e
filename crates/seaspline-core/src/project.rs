//! Point projection onto a spline surface (paper eqs. 10-14; NURBS Book sec. 6.1).
//!
//! Newton's method on f = r . Su = 0, g = r . Sv = 0 with r = S(u, v) - P, made safe for
//! real use:
//! - the iterate stays in the parameter domain; a coordinate pinned at a bound whose
//!   gradient points outward is frozen, so a minimum on an edge or corner is found by
//!   solving the edge (1-D) problem;
//! - where the Jacobian (eq. 12) is not positive definite the Gauss-Newton matrix is used,
//!   and steps are halved until the distance does not grow (step control);
//! - convergence is declared by either NURBS-Book test (point coincidence |r| <= eps1, or
//!   zero cosine |r . Su| / (|r| |Su|) <= eps2 in every free direction) or by a full Newton
//!   step shorter than eps1 in space; an iteration cap bounds the work;
//! - warm start from a given (u, v); cold start from the closest points of a candidate grid.

use crate::surface::{dot, norm, normal_from, sub, SplineSurface, SurfaceDerivs, Vec3};

/// Tuning of the projection. Distances in metres.
#[derive(Debug, Clone, Copy)]
pub struct ProjectOptions {
    /// Point-coincidence and step tolerance eps1, metres.
    pub tol_point_m: f64,
    /// Zero-cosine tolerance eps2 (dimensionless).
    pub tol_cos: f64,
    /// Newton iteration cap.
    pub max_iter: usize,
    /// Cold start: candidate samples per knot span along each axis.
    pub candidates_per_span: usize,
    /// Cold start: at most this many candidates along each axis.
    pub max_candidates_per_axis: usize,
    /// Cold start: Newton runs from this many of the closest candidates; the closest
    /// converged result wins.
    pub cold_starts: usize,
}

impl Default for ProjectOptions {
    fn default() -> Self {
        Self {
            tol_point_m: 1e-9,
            tol_cos: 1e-9,
            max_iter: 40,
            candidates_per_span: 3,
            max_candidates_per_axis: 64,
            cold_starts: 3,
        }
    }
}

/// Result of projecting one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    /// Parameters of the closest point found.
    pub uv: [f64; 2],
    /// The closest surface point S(u, v), metres.
    pub point: Vec3,
    /// Upward unit normal at (u, v); NaN where the surface is degenerate.
    pub normal: Vec3,
    /// |P - S(u, v)|, metres.
    pub distance_m: f64,
    /// A convergence test passed (an interior or boundary stationary point was reached).
    pub converged: bool,
    /// Newton iterations used (summed over cold-start attempts).
    pub iterations: u32,
}

impl Projection {
    /// A projection that failed before any iteration (e.g. non-finite query point).
    pub fn failed() -> Self {
        Self {
            uv: [f64::NAN; 2],
            point: [f64::NAN; 3],
            normal: [f64::NAN; 3],
            distance_m: f64::NAN,
            converged: false,
            iterations: 0,
        }
    }
}

/// Candidate grid for cold starts: surface samples at a regular parameter grid.
#[derive(Debug, Clone)]
pub struct Candidates {
    uv: Vec<[f64; 2]>,
    points: Vec<Vec3>,
}

impl Candidates {
    /// Sample `surface` on a grid of `candidates_per_span` samples per knot span (capped).
    pub fn new(surface: &SplineSurface, opts: &ProjectOptions) -> Self {
        let axis = |n_ctrl: usize, (a, b): (f64, f64)| {
            let spans = n_ctrl - surface.degree();
            let m = (opts.candidates_per_span.max(1) * spans + 1).clamp(2, opts.max_candidates_per_axis.max(2));
            (0..m).map(move |i| a + (b - a) * i as f64 / (m - 1) as f64)
        };
        let us: Vec<f64> = axis(surface.nu(), surface.domain_u()).collect();
        let vs: Vec<f64> = axis(surface.nv(), surface.domain_v()).collect();
        let mut uv = Vec::with_capacity(us.len() * vs.len());
        let mut points = Vec::with_capacity(us.len() * vs.len());
        for &v in &vs {
            for &u in &us {
                uv.push([u, v]);
                points.push(surface.point(u, v));
            }
        }
        Self { uv, points }
    }

    /// The `k` candidates closest to `p`, closest first (k is small: insertion sort).
    fn closest(&self, p: &Vec3, out: &mut [(f64, usize)]) -> usize {
        let k = out.len();
        let mut n = 0usize;
        for (idx, c) in self.points.iter().enumerate() {
            let r = sub(c, p);
            let d2 = dot(&r, &r);
            if n < k {
                out[n] = (d2, idx);
                n += 1;
            } else if d2 < out[k - 1].0 {
                out[k - 1] = (d2, idx);
            } else {
                continue;
            }
            let mut j = n - 1;
            while j > 0 && out[j].0 < out[j - 1].0 {
                out.swap(j, j - 1);
                j -= 1;
            }
        }
        n
    }
}

/// Project `p` with Newton's method started at (u0, v0).
pub fn project_from(surface: &SplineSurface, p: &Vec3, u0: f64, v0: f64, opts: &ProjectOptions) -> Projection {
    if !p.iter().all(|x| x.is_finite()) || !u0.is_finite() || !v0.is_finite() {
        return Projection::failed();
    }
    let (umin, umax) = surface.domain_u();
    let (vmin, vmax) = surface.domain_v();
    let (mut u, mut v) = surface.clamp_uv(u0, v0);
    let mut d = surface.derivs(u, v);
    let mut r = sub(&d.s, p);
    let mut dist2 = dot(&r, &r);
    let mut converged = false;
    let mut iterations = 0u32;
    for _ in 0..opts.max_iter {
        let dist = dist2.sqrt();
        if dist <= opts.tol_point_m {
            converged = true;
            break;
        }
        let f = dot(&r, &d.su);
        let g = dot(&r, &d.sv);
        let (lu2, lv2) = (dot(&d.su, &d.su), dot(&d.sv, &d.sv));
        // A coordinate pinned at a bound with the descent direction pointing out stays.
        let free_u = !((u <= umin && f > 0.0) || (u >= umax && f < 0.0));
        let free_v = !((v <= vmin && g > 0.0) || (v >= vmax && g < 0.0));
        let cos_ok = |h: f64, l2: f64| h.abs() <= opts.tol_cos * l2.sqrt() * dist;
        if (!free_u || cos_ok(f, lu2)) && (!free_v || cos_ok(g, lv2)) {
            converged = true;
            break;
        }
        iterations += 1;
        let (du, dv) = newton_step(&d, &r, f, g, lu2, lv2, free_u, free_v);
        // Step control: halve until the distance does not grow.
        let mut t = 1.0;
        let mut accepted = None;
        for _ in 0..40 {
            let (un, vn) = surface.clamp_uv(u + t * du, v + t * dv);
            let dn = surface.derivs(un, vn);
            let rn = sub(&dn.s, p);
            let d2n = dot(&rn, &rn);
            if d2n <= dist2 {
                accepted = Some((un, vn, dn, rn, d2n));
                break;
            }
            t *= 0.5;
        }
        let Some((un, vn, dn, rn, d2n)) = accepted else {
            // No decrease possible at machine precision: a stationary point to rounding.
            converged = (!free_u || cos_ok(f, lu2 * 1e-6)) && (!free_v || cos_ok(g, lv2 * 1e-6));
            break;
        };
        let step = [
            (un - u) * d.su[0] + (vn - v) * d.sv[0],
            (un - u) * d.su[1] + (vn - v) * d.sv[1],
            (un - u) * d.su[2] + (vn - v) * d.sv[2],
        ];
        (u, v, d, r, dist2) = (un, vn, dn, rn, d2n);
        if t == 1.0 && norm(&step) <= opts.tol_point_m {
            converged = true;
            break;
        }
    }
    Projection {
        uv: [u, v],
        point: d.s,
        normal: normal_from(&d).unwrap_or([f64::NAN; 3]),
        distance_m: dist2.sqrt(),
        converged,
        iterations,
    }
}

/// Newton step (eq. 13) on the free coordinates, falling back to Gauss-Newton where the
/// Jacobian (eq. 12) is not positive definite (it always gives a descent direction).
#[allow(clippy::too_many_arguments)]
#[inline]
fn newton_step(
    d: &SurfaceDerivs,
    r: &Vec3,
    f: f64,
    g: f64,
    lu2: f64,
    lv2: f64,
    free_u: bool,
    free_v: bool,
) -> (f64, f64) {
    let j00 = lu2 + dot(r, &d.suu);
    let j01 = dot(&d.su, &d.sv) + dot(r, &d.suv);
    let j11 = lv2 + dot(r, &d.svv);
    let solve1 = |h: f64, j: f64, gn: f64| {
        if j > 0.0 {
            -h / j
        } else if gn > 0.0 {
            -h / gn
        } else {
            0.0
        }
    };
    match (free_u, free_v) {
        (true, true) => {
            let det = j00 * j11 - j01 * j01;
            if j00 > 0.0 && det > 1e-14 * j00 * j11.abs() {
                ((-j11 * f + j01 * g) / det, (j01 * f - j00 * g) / det)
            } else {
                let g01 = dot(&d.su, &d.sv);
                // Tiny Levenberg damping keeps the Gauss-Newton matrix invertible.
                let eps = 1e-12 * (lu2 + lv2);
                let (a, c) = (lu2 + eps, lv2 + eps);
                let det = a * c - g01 * g01;
                if det > 0.0 {
                    ((-c * f + g01 * g) / det, (g01 * f - a * g) / det)
                } else {
                    (solve1(f, 0.0, a), solve1(g, 0.0, c))
                }
            }
        }
        (true, false) => (solve1(f, j00, lu2), 0.0),
        (false, true) => (0.0, solve1(g, j11, lv2)),
        (false, false) => (0.0, 0.0),
    }
}

/// Cold-start projection: Newton from the closest candidates, keeping the best result.
pub fn project_cold(surface: &SplineSurface, p: &Vec3, candidates: &Candidates, opts: &ProjectOptions) -> Projection {
    if !p.iter().all(|x| x.is_finite()) {
        return Projection::failed();
    }
    let mut starts = [(0.0, 0usize); 8];
    let k = opts.cold_starts.clamp(1, starts.len());
    let n = candidates.closest(p, &mut starts[..k]);
    let mut best: Option<Projection> = None;
    let mut iterations = 0;
    for &(_, idx) in &starts[..n] {
        let [u0, v0] = candidates.uv[idx];
        let pr = project_from(surface, p, u0, v0, opts);
        iterations += pr.iterations;
        let better = match &best {
            None => true,
            Some(b) => (pr.converged && !b.converged) || (pr.converged == b.converged && pr.distance_m < b.distance_m),
        };
        if better {
            best = Some(pr);
        }
    }
    let mut best = best.unwrap_or_else(Projection::failed);
    best.iterations = iterations;
    best
}

/// Project many points. With `uv0`, each point is warm-started from its own (u, v) and
/// falls back to a cold start if that does not converge; without, every point is cold.
pub fn project_batch(
    surface: &SplineSurface,
    points: &[Vec3],
    uv0: Option<&[[f64; 2]]>,
    opts: &ProjectOptions,
    out: &mut [Projection],
) {
    let mut candidates: Option<Candidates> = None;
    for (k, p) in points.iter().enumerate() {
        let warm = uv0.map(|uv| project_from(surface, p, uv[k][0], uv[k][1], opts));
        out[k] = match warm {
            Some(pr) if pr.converged || !p.iter().all(|x| x.is_finite()) => pr,
            _ => {
                let c = candidates.get_or_insert_with(|| Candidates::new(surface, opts));
                project_cold(surface, p, c, opts)
            }
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::surface::tests::height_field;

    /// Brute force: dense parameter sampling, then the best sample's neighbourhood refined.
    fn brute(s: &SplineSurface, p: &Vec3) -> f64 {
        let m = 400;
        let mut best = (f64::INFINITY, 0.0, 0.0);
        for i in 0..=m {
            for j in 0..=m {
                let (u, v) = (i as f64 / m as f64, j as f64 / m as f64);
                let q = s.point(u, v);
                let d = norm(&sub(&q, p));
                if d < best.0 {
                    best = (d, u, v);
                }
            }
        }
        let (mut h, mut bu, mut bv, mut bd) = (1.0 / m as f64, best.1, best.2, best.0);
        for _ in 0..40 {
            let (cu, cv) = (bu, bv);
            for di in -2..=2 {
                for dj in -2..=2 {
                    let (u, v) = s.clamp_uv(cu + di as f64 * h, cv + dj as f64 * h);
                    let d = norm(&sub(&s.point(u, v), p));
                    if d < bd {
                        (bd, bu, bv) = (d, u, v);
                    }
                }
            }
            h *= 0.6;
        }
        bd
    }

    #[test]
    fn projection_matches_brute_force_inside_and_at_edges() {
        let s = height_field(7, 6, 60.0, 50.0, |x, y| 5.0 * (x / 15.0).sin() + 0.05 * x * y / 10.0);
        let opts = ProjectOptions::default();
        let cands = Candidates::new(&s, &opts);
        let pts = [[30.0, 25.0, 8.0], [-10.0, 20.0, 3.0], [70.0, 60.0, -4.0], [12.0, -5.0, 10.0], [40.0, 10.0, -6.0]];
        for p in &pts {
            let pr = project_cold(&s, p, &cands, &opts);
            assert!(pr.converged, "{p:?}");
            let b = brute(&s, p);
            assert!(pr.distance_m <= b + 1e-6, "{p:?}: newton {} brute {}", pr.distance_m, b);
        }
    }

    #[test]
    fn warm_start_converges_in_few_iterations() {
        let s = height_field(8, 8, 100.0, 100.0, |x, y| 0.3 * x + 0.1 * y);
        let opts = ProjectOptions::default();
        let p = [50.0, 50.0, 30.0];
        let cands = Candidates::new(&s, &opts);
        let cold = project_cold(&s, &p, &cands, &opts);
        let warm = project_from(&s, &[50.1, 50.0, 30.0], cold.uv[0], cold.uv[1], &opts);
        assert!(warm.converged && warm.iterations <= 4, "{warm:?}");
        // On a plane the projection is exact: the residual is along the normal.
        let r = sub(&p, &cold.point);
        let t = dot(&r, &cold.normal);
        assert!((t - cold.distance_m).abs() < 1e-9);
    }

    #[test]
    fn non_finite_point_reports_failure() {
        let s = height_field(4, 4, 1.0, 1.0, |_, _| 0.0);
        let pr = project_from(&s, &[f64::NAN, 0.0, 0.0], 0.5, 0.5, &ProjectOptions::default());
        assert!(!pr.converged && pr.distance_m.is_nan());
    }
}
