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

use super::surface::{normal_from, SplineSurface, SurfaceDerivs};
use crate::geom::{dot, norm, sub, Vec3};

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
    /// Cold start: Newton runs from this many distinct local minima of the candidate
    /// distances (1..=8), plus the two nearest candidates and the nearest on each edge; the
    /// closest converged result wins.
    pub cold_starts: usize,
}

impl Default for ProjectOptions {
    fn default() -> Self {
        Self {
            tol_point_m: 1e-9,
            tol_cos: 1e-9,
            max_iter: 40,
            candidates_per_span: 4,
            max_candidates_per_axis: 64,
            cold_starts: 4,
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

/// Candidate grid for cold starts: surface samples at a regular parameter grid, plus a
/// distance buffer reused across queries (no allocation per point).
#[derive(Debug, Clone)]
pub struct Candidates {
    mu: usize,
    mv: usize,
    uv: Vec<[f64; 2]>,
    points: Vec<Vec3>,
    dist2: Vec<f64>,
}

impl Candidates {
    /// Sample `surface` on a grid of `candidates_per_span` samples per knot span (capped).
    pub fn new(surface: &SplineSurface, opts: &ProjectOptions) -> Self {
        // Samples inside every knot span (so spans squeezed by non-uniform knots are not
        // skipped); past the cap, uniform in the parameter.
        let per = opts.candidates_per_span.max(1);
        let cap = opts.max_candidates_per_axis.max(3);
        let axis = |knots: &[f64], (a, b): (f64, f64)| {
            let mut breaks: Vec<f64> = knots.iter().copied().filter(|&t| t >= a && t <= b).collect();
            breaks.dedup();
            let spans = breaks.len() - 1;
            if spans * per < cap {
                let mut xs: Vec<f64> = breaks
                    .windows(2)
                    .flat_map(|w| (0..per).map(move |i| w[0] + (w[1] - w[0]) * i as f64 / per as f64))
                    .collect();
                xs.push(b);
                xs
            } else {
                (0..cap).map(|i| a + (b - a) * i as f64 / (cap - 1) as f64).collect()
            }
        };
        let us = axis(surface.knots_u(), surface.domain_u());
        let vs = axis(surface.knots_v(), surface.domain_v());
        let mut uv = Vec::with_capacity(us.len() * vs.len());
        let mut points = Vec::with_capacity(us.len() * vs.len());
        for &v in &vs {
            for &u in &us {
                uv.push([u, v]);
                points.push(surface.point(u, v));
            }
        }
        let dist2 = vec![0.0; points.len()];
        Self { mu: us.len(), mv: vs.len(), uv, points, dist2 }
    }

    /// Newton start indices, best first: the discrete local minima of the distance to `p`
    /// over the grid (distinct basins; the nearest samples alone cluster in one), the
    /// nearest samples, and the nearest sample on each edge. Returns how many of `out` were
    /// filled.
    fn starts(&mut self, p: &Vec3, n_minima: usize, n_nearest: usize, out: &mut [usize]) -> usize {
        for (d2, c) in self.dist2.iter_mut().zip(&self.points) {
            let r = sub(c, p);
            *d2 = dot(&r, &r);
        }
        let (mu, mv) = (self.mu, self.mv);
        let dist2 = &self.dist2;
        let mut minima = [(f64::INFINITY, usize::MAX); 8];
        let mut nearest = [(f64::INFINITY, usize::MAX); 8];
        let (n_minima, n_nearest) = (n_minima.min(8), n_nearest.min(8));
        for j in 0..mv {
            for i in 0..mu {
                let idx = i + mu * j;
                let d2 = dist2[idx];
                insert_best(&mut nearest[..n_nearest], d2, idx);
                let is_min = (j.saturating_sub(1)..(j + 2).min(mv))
                    .all(|jj| (i.saturating_sub(1)..(i + 2).min(mu)).all(|ii| dist2[ii + mu * jj] >= d2));
                if is_min {
                    insert_best(&mut minima[..n_minima], d2, idx);
                }
            }
        }
        // The closest sample on each edge: a minimum on the boundary curve is often not a
        // discrete minimum of the grid (its inner neighbour is closer).
        let mut edges = [(f64::INFINITY, usize::MAX); 4];
        for i in 0..mu {
            insert_best(&mut edges[0..1], dist2[i], i);
            insert_best(&mut edges[1..2], dist2[i + mu * (mv - 1)], i + mu * (mv - 1));
        }
        for j in 0..mv {
            insert_best(&mut edges[2..3], dist2[mu * j], mu * j);
            insert_best(&mut edges[3..4], dist2[mu - 1 + mu * j], mu - 1 + mu * j);
        }
        let mut n = 0;
        for &(_, idx) in minima[..n_minima].iter().chain(&nearest[..n_nearest]).chain(&edges) {
            if idx != usize::MAX && n < out.len() && !out[..n].contains(&idx) {
                out[n] = idx;
                n += 1;
            }
        }
        n
    }
}

/// Keep `best` sorted ascending by distance with the smallest entries seen so far.
#[inline]
fn insert_best(best: &mut [(f64, usize)], d2: f64, idx: usize) {
    let k = best.len();
    if k == 0 || d2 >= best[k - 1].0 {
        return;
    }
    best[k - 1] = (d2, idx);
    let mut m = k - 1;
    while m > 0 && best[m].0 < best[m - 1].0 {
        best.swap(m, m - 1);
        m -= 1;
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
        // Step control: halve until the distance does not grow. The slack is the rounding
        // error of |r|^2 (r = S - P carries the error of coordinates of size |P|), so Newton
        // can finish where the true decrease is below what |r|^2 can resolve.
        let slack = 64.0 * f64::EPSILON * dist * (norm(p) + dist);
        let mut t = 1.0;
        let mut accepted = None;
        for _ in 0..40 {
            let (un, vn) = surface.clamp_uv(u + t * du, v + t * dv);
            let dn = surface.derivs(un, vn);
            let rn = sub(&dn.s, p);
            let d2n = dot(&rn, &rn);
            // A step cut off by a bound must not overshoot a minimum inside: if the new
            // gradient points back into the domain, the bound is not active there.
            let cut_u = un != u + t * du && du != 0.0;
            let cut_v = vn != v + t * dv && dv != 0.0;
            let back_u = cut_u && ((un >= umax && dot(&rn, &dn.su) > 0.0) || (un <= umin && dot(&rn, &dn.su) < 0.0));
            let back_v = cut_v && ((vn >= vmax && dot(&rn, &dn.sv) > 0.0) || (vn <= vmin && dot(&rn, &dn.sv) < 0.0));
            if d2n <= dist2 + slack && !back_u && !back_v {
                accepted = Some((un, vn, dn, rn, d2n));
                break;
            }
            t *= 0.5;
        }
        let Some((un, vn, dn, rn, d2n)) = accepted else {
            // No decrease possible at machine precision: a stationary point to rounding.
            converged = (!free_u || cos_ok(f, lu2 * 1e6)) && (!free_v || cos_ok(g, lv2 * 1e6));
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
pub fn project_cold(
    surface: &SplineSurface,
    p: &Vec3,
    candidates: &mut Candidates,
    opts: &ProjectOptions,
) -> Projection {
    if !p.iter().all(|x| x.is_finite()) {
        return Projection::failed();
    }
    let mut starts = [0usize; 16];
    let k = opts.cold_starts.clamp(1, 8);
    let n = candidates.starts(p, k, 2, &mut starts);
    let mut best: Option<Projection> = None;
    let mut iterations = 0;
    for &idx in &starts[..n] {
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
                let c = &mut *c;
                project_cold(surface, p, c, opts)
            }
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spline::surface::tests::height_field;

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
        let mut cands = Candidates::new(&s, &opts);
        let pts = [[30.0, 25.0, 8.0], [-10.0, 20.0, 3.0], [70.0, 60.0, -4.0], [12.0, -5.0, 10.0], [40.0, 10.0, -6.0]];
        for p in &pts {
            let pr = project_cold(&s, p, &mut cands, &opts);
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
        let mut cands = Candidates::new(&s, &opts);
        let cold = project_cold(&s, &p, &mut cands, &opts);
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
