//! The orientation command (paper eq. 14 turned into heading and tilt), the DVL-local
//! baseline (plane through one ping's beam hits, paper fig. 2), and the online
//! initialisation plane (paper sec. 4.2).
//!
//! Frames: world ENU metres; the camera axis is c = -n (toward the terrain). Heading is the
//! compass bearing (0 = north, clockwise) of c's horizontal part, i.e. facing uphill; tilt
//! is the depression of c below the horizontal (90 deg = straight down); slope is acos(n_up).

use crate::filter::SplineTerrainFilter;
use crate::knots;
use crate::project::{project_cold, project_from};
use crate::surface::{cross, dot, norm, SplineSurface, SurfaceError, Vec3};

/// Heading, tilt and slope from an upward unit normal, in radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Orientation {
    /// Compass bearing of the camera axis' horizontal part, radians in [0, 2 pi).
    pub heading_rad: f64,
    /// Depression of the camera axis below horizontal, radians (pi/2 = looking down).
    pub tilt_rad: f64,
    /// Terrain slope acos(n_up), radians.
    pub slope_rad: f64,
    /// The heading was held (slope below the threshold): no uphill direction exists.
    pub heading_held: bool,
}

/// Convert an upward unit normal to an orientation. Below `min_slope_rad` the heading is
/// `hold_heading_rad` and `heading_held` is set.
pub fn orientation_from_normal(n: &Vec3, min_slope_rad: f64, hold_heading_rad: f64) -> Orientation {
    let up = n[2].clamp(-1.0, 1.0);
    let slope_rad = up.acos();
    let tilt_rad = up.asin();
    let held = slope_rad < min_slope_rad || (n[0] == 0.0 && n[1] == 0.0);
    let heading_rad = if held { hold_heading_rad } else { wrap_2pi((-n[0]).atan2(-n[1])) };
    Orientation { heading_rad, tilt_rad, slope_rad, heading_held: held }
}

/// Wrap an angle to [0, 2 pi).
pub fn wrap_2pi(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w >= std::f64::consts::TAU {
        0.0
    } else {
        w
    }
}

/// Gradients of (heading, tilt) with respect to the upward unit normal n (3,), for
/// linearised uncertainty. Heading's gradient is zero where the normal is vertical.
pub fn orientation_gradients(n: &Vec3) -> ([f64; 3], [f64; 3]) {
    let h2 = n[0] * n[0] + n[1] * n[1];
    if h2 <= 0.0 {
        return ([0.0; 3], [0.0; 3]);
    }
    // heading = atan2(-n_e, -n_n); tilt = asin(n_up) with n_up = sqrt(1 - h2) on the sphere.
    let dh = [-n[1] / h2, n[0] / h2, 0.0];
    let dt = [0.0, 0.0, 1.0 / h2.sqrt()];
    (dh, dt)
}

/// World points hit by the beams: position + range * unit(direction) for each range that is
/// finite, positive and at most `max_range_m` (others are left out).
pub fn beam_hits(position: &Vec3, directions: &[Vec3], ranges_m: &[f64], max_range_m: f64) -> Vec<Vec3> {
    directions
        .iter()
        .zip(ranges_m)
        .filter(|(_, &r)| r.is_finite() && r > 0.0 && r <= max_range_m)
        .map(|(d, &r)| {
            let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            [position[0] + r * d[0] / l, position[1] + r * d[1] / l, position[2] + r * d[2] / l]
        })
        .collect()
}

/// Unit normal (oriented up) of the least-squares plane through `points` (at least 3, not
/// collinear); `None` otherwise. Uses the smallest eigenvector of the 3x3 scatter matrix.
pub fn plane_normal(points: &[Vec3]) -> Option<(Vec3, Vec3)> {
    if points.len() < 3 {
        return None;
    }
    let k = points.len() as f64;
    let mut c = [0.0; 3];
    for p in points {
        for d in 0..3 {
            c[d] += p[d] / k;
        }
    }
    let mut a = [[0.0; 3]; 3];
    for p in points {
        let q = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
        for i in 0..3 {
            for j in 0..3 {
                a[i][j] += q[i] * q[j];
            }
        }
    }
    let (vals, vecs) = symmetric_eigen3(a);
    // Degenerate (collinear or coincident) when the second-smallest eigenvalue vanishes.
    let scale = vals[2].max(1e-300);
    if vals[1] <= 1e-12 * scale {
        return None;
    }
    let mut n = [vecs[0][0], vecs[1][0], vecs[2][0]];
    let l = norm(&n);
    if !(l > 0.0) {
        return None;
    }
    if n[2] < 0.0 {
        n = [-n[0], -n[1], -n[2]];
    }
    Some(([n[0] / l, n[1] / l, n[2] / l], c))
}

/// Eigen-decomposition of a symmetric 3x3 matrix by cyclic Jacobi rotations: eigenvalues
/// ascending and eigenvectors as columns.
fn symmetric_eigen3(mut a: [[f64; 3]; 3]) -> ([f64; 3], [[f64; 3]; 3]) {
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _ in 0..50 {
        let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        if off <= 1e-300 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q].abs() <= 1e-300 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            for k in 0..3 {
                let (akp, akq) = (a[k][p], a[k][q]);
                a[k][p] = c * akp - s * akq;
                a[k][q] = s * akp + c * akq;
            }
            for k in 0..3 {
                let (apk, aqk) = (a[p][k], a[q][k]);
                a[p][k] = c * apk - s * aqk;
                a[q][k] = s * apk + c * aqk;
            }
            for k in 0..3 {
                let (vkp, vkq) = (v[k][p], v[k][q]);
                v[k][p] = c * vkp - s * vkq;
                v[k][q] = s * vkp + c * vkq;
            }
        }
    }
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| a[i][i].total_cmp(&a[j][j]));
    let vals = [a[order[0]][order[0]], a[order[1]][order[1]], a[order[2]][order[2]]];
    let mut vecs = [[0.0; 3]; 3];
    for (col, &o) in order.iter().enumerate() {
        for r in 0..3 {
            vecs[r][col] = v[r][o];
        }
    }
    (vals, vecs)
}

/// First-order low-pass of a unit normal in time (paper fig. 2's temporally filtered
/// DVL-local command), renormalised after each step.
#[derive(Debug, Clone, Copy)]
pub struct NormalLowPass {
    tau_s: f64,
    state: Option<(f64, Vec3)>,
}

impl NormalLowPass {
    /// Time constant `tau_s` (0 = pass-through).
    pub fn new(tau_s: f64) -> Self {
        Self { tau_s: tau_s.max(0.0), state: None }
    }

    /// Feed a normal observed at `t_s`; returns the filtered normal. Out-of-order time
    /// restarts the filter at the new sample.
    pub fn update(&mut self, t_s: f64, n: &Vec3) -> Vec3 {
        let out = match self.state {
            Some((t0, prev)) if t_s >= t0 && self.tau_s > 0.0 => {
                let alpha = 1.0 - (-(t_s - t0) / self.tau_s).exp();
                let m = [
                    prev[0] + alpha * (n[0] - prev[0]),
                    prev[1] + alpha * (n[1] - prev[1]),
                    prev[2] + alpha * (n[2] - prev[2]),
                ];
                let l = norm(&m);
                if l > 0.0 {
                    [m[0] / l, m[1] / l, m[2] / l]
                } else {
                    *n
                }
            }
            _ => *n,
        };
        self.state = Some((t_s, out));
        out
    }
}

/// The spline command at one vehicle position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SplineCommand {
    /// Heading, tilt, slope (NaN when not valid) and whether the heading was held.
    pub orientation: Orientation,
    /// Upward unit normal at the projected point (NaN when not valid).
    pub normal: Vec3,
    /// Parameters of the projected point.
    pub uv: [f64; 2],
    /// Vehicle-to-surface distance, metres.
    pub distance_m: f64,
    /// A command exists: the projection converged inside the map.
    pub valid: bool,
    /// The vehicle is beside the map: its closest surface point is on the boundary and the
    /// offset is not along the normal.
    pub off_map: bool,
    /// One-sigma heading and tilt uncertainty from the local control-point covariance,
    /// radians (heading sigma is NaN when the heading is held).
    pub heading_sigma_rad: f64,
    pub tilt_sigma_rad: f64,
}

impl SplineTerrainFilter {
    /// Orientation command at the vehicle `position` (3,), metres (paper sec. 3.3): project
    /// onto the effective surface (warm start from the previous command), take the normal
    /// there (eq. 14), convert. Below `min_slope_rad` the heading holds the previous
    /// command's heading, or `vehicle_heading_rad` if there is none.
    pub fn command(&mut self, position: &Vec3, vehicle_heading_rad: f64, min_slope_rad: f64) -> SplineCommand {
        let hold = self.last_heading_rad.unwrap_or(vehicle_heading_rad);
        let invalid = |uv, distance_m, off_map| SplineCommand {
            orientation: Orientation {
                heading_rad: f64::NAN,
                tilt_rad: f64::NAN,
                slope_rad: f64::NAN,
                heading_held: false,
            },
            normal: [f64::NAN; 3],
            uv,
            distance_m,
            valid: false,
            off_map,
            heading_sigma_rad: f64::NAN,
            tilt_sigma_rad: f64::NAN,
        };
        if !position.iter().all(|v| v.is_finite()) {
            return invalid([f64::NAN; 2], f64::NAN, false);
        }
        let pr = match self.command_uv {
            Some([u, v]) => {
                let pr = project_from(&self.surface, position, u, v, &self.project);
                if pr.converged {
                    pr
                } else {
                    project_cold(&self.surface, position, &mut self.candidates, &self.project)
                }
            }
            None => project_cold(&self.surface, position, &mut self.candidates, &self.project),
        };
        if !pr.converged || !pr.normal[0].is_finite() {
            return invalid(pr.uv, pr.distance_m, false);
        }
        self.command_uv = Some(pr.uv);
        let surface = self.surface();
        let (u0, u1) = surface.domain_u();
        let (v0, v1) = surface.domain_v();
        let on_edge = pr.uv[0] <= u0 || pr.uv[0] >= u1 || pr.uv[1] <= v0 || pr.uv[1] >= v1;
        if on_edge && pr.distance_m > 1e-6 {
            let r = [position[0] - pr.point[0], position[1] - pr.point[1], position[2] - pr.point[2]];
            if dot(&r, &pr.normal).abs() < 0.99 * pr.distance_m {
                return invalid(pr.uv, pr.distance_m, true);
            }
        }
        let n = pr.normal;
        let o = orientation_from_normal(&n, min_slope_rad, hold);
        self.last_heading_rad = Some(o.heading_rad);
        let (hs, ts) = self.orientation_sigmas(pr.uv, &n);
        SplineCommand {
            orientation: o,
            normal: n,
            uv: pr.uv,
            distance_m: pr.distance_m,
            valid: true,
            off_map: false,
            heading_sigma_rad: if o.heading_held { f64::NAN } else { hs },
            tilt_sigma_rad: ts,
        }
    }

    /// Linearised one-sigma (heading, tilt) from the covariance of the (p+1)^2 control
    /// points that define the normal at `uv`. The bias moves the surface rigidly and does
    /// not change its normal.
    fn orientation_sigmas(&self, uv: [f64; 2], n: &Vec3) -> (f64, f64) {
        let surface = self.surface();
        let d = surface.derivs(uv[0], uv[1]);
        let m = cross(&d.su, &d.sv);
        let lm = norm(&m);
        let s = if m[2] < 0.0 { -1.0 } else { 1.0 };
        let (gh, gt) = orientation_gradients(n);
        // a^T = g^T (I - n n^T) s / |m| for each angle.
        let proj = |g: &[f64; 3]| {
            let gn = dot(g, n);
            [(g[0] - gn * n[0]) * s / lm, (g[1] - gn * n[1]) * s / lm, (g[2] - gn * n[2]) * s / lm]
        };
        let (ah, at) = (proj(&gh), proj(&gt));
        let (lb, dbu, dbv) = surface.local_basis_d1(uv[0], uv[1]);
        let p = surface.degree();
        let nu = surface.nu();
        // dm = wu (dP x Sv) + wv (Su x dP): for a row vector a, a . dm = dP . (wu (Sv x a) + wv (a x Su)).
        let mut idx = Vec::with_capacity(3 * (p + 1) * (p + 1));
        let mut wh = Vec::with_capacity(idx.capacity());
        let mut wt = Vec::with_capacity(idx.capacity());
        let sv_a = |a: &[f64; 3]| cross(&d.sv, a);
        let a_su = |a: &[f64; 3]| cross(a, &d.su);
        let (svh, suh, svt, sut) = (sv_a(&ah), a_su(&ah), sv_a(&at), a_su(&at));
        for bj in 0..=p {
            for ai in 0..=p {
                let k = (lb.span_u - p + ai) + nu * (lb.span_v - p + bj);
                let wu = dbu[ai] * lb.bv[bj];
                let wv = lb.bu[ai] * dbv[bj];
                for dd in 0..3 {
                    idx.push(dd * self.n_cp + k);
                    wh.push(wu * svh[dd] + wv * suh[dd]);
                    wt.push(wu * svt[dd] + wv * sut[dd]);
                }
            }
        }
        let n_state = self.n;
        let (mut vh, mut vt) = (0.0, 0.0);
        for (a, &i) in idx.iter().enumerate() {
            let row = &self.cov[i * n_state..(i + 1) * n_state];
            for (b, &j) in idx.iter().enumerate() {
                let c = row[j];
                vh += wh[a] * c * wh[b];
                vt += wt[a] * c * wt[b];
            }
        }
        (vh.max(0.0).sqrt(), vt.max(0.0).sqrt())
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn slope_rising_north_faces_north() {
        let s: f64 = 0.3; // rise per metre to the north
        let l = (1.0 + s * s).sqrt();
        let n = [0.0, -s / l, 1.0 / l];
        let o = orientation_from_normal(&n, 3f64.to_radians(), 1.0);
        assert!(o.heading_rad.abs() < 1e-12 && !o.heading_held);
        assert!((o.tilt_rad - (PI / 2.0 - s.atan())).abs() < 1e-12);
        assert!((o.slope_rad - s.atan()).abs() < 1e-12);
        // Rising to the east: heading 90 deg.
        let o = orientation_from_normal(&[-s / l, 0.0, 1.0 / l], 0.0, 0.0);
        assert!((o.heading_rad - PI / 2.0).abs() < 1e-12);
    }

    #[test]
    fn flat_holds_and_wall_gives_zero_tilt() {
        let o = orientation_from_normal(&[0.0, 0.0, 1.0], 3f64.to_radians(), 2.5);
        assert!(o.heading_held && o.heading_rad == 2.5 && (o.tilt_rad - PI / 2.0).abs() < 1e-12);
        let o = orientation_from_normal(&[0.0, -1.0, 0.0], 3f64.to_radians(), 0.0);
        assert!(o.tilt_rad.abs() < 1e-12 && o.heading_rad.abs() < 1e-12);
    }

    #[test]
    fn plane_normal_of_four_hits() {
        let pts = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.2], [0.0, 1.0, -0.1], [1.0, 1.0, 0.1]];
        let (n, c) = plane_normal(&pts).unwrap();
        let l = (0.04f64 + 0.01 + 1.0).sqrt();
        for (a, b) in n.iter().zip([-0.2 / l, 0.1 / l, 1.0 / l]) {
            assert!((a - b).abs() < 1e-12, "{n:?}");
        }
        assert!((c[2] - 0.05).abs() < 1e-12);
        assert!(plane_normal(&[[0.0; 3], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0]]).is_none());
    }
}
