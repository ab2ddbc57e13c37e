//! The spline orientation command (paper sec. 3.3): project the vehicle onto the filter's
//! effective surface (eqs. 10-14), take the normal there and turn it into a heading and a
//! camera tilt, with one-sigma uncertainties from the covariance of the control points that
//! define that normal.
//!
//! Frames: world ENU metres; the camera axis is c = -n (toward the terrain). Heading is the
//! compass bearing (0 = north, clockwise) of c's horizontal part, i.e. facing uphill; tilt
//! is the depression of c below the horizontal (90 deg = straight down); slope is acos(n_up).
//!
//! [`SplineCommander`] owns the command's own state (warm start, held heading, cold-start
//! candidates) and reads the filter only through its public methods, so the filter knows
//! nothing about guidance.

use std::f64::consts::PI;

use crate::filter::SplineTerrainFilter;
use crate::geom::{cross, dot, norm, Vec3};
use crate::spline::project::{project_cold, project_from, Candidates, ProjectOptions};
use crate::spline::SplineSurface;

/// Offsets (east, north) of the footprint samples as fractions of its radius, with their
/// weights: the centre and rings at half and full radius (6 and 12 points), each weighted by
/// the share of the disk's area nearest to it (radii 0-1/4, 1/4-3/4, 3/4-1).
fn footprint_pattern() -> impl Iterator<Item = ([f64; 2], f64)> {
    let ring = |n: usize, r: f64, area: f64| {
        (0..n).map(move |k| {
            let a = std::f64::consts::TAU * k as f64 / n as f64;
            ([r * a.cos(), r * a.sin()], area / n as f64)
        })
    };
    std::iter::once(([0.0, 0.0], 1.0 / 16.0)).chain(ring(6, 0.5, 0.5)).chain(ring(12, 1.0, 7.0 / 16.0))
}

/// The normal of the terrain over the camera footprint: the upward normal of the weighted
/// least-squares plane z = a + b dx + c dy through `surface` at 19 points on a disk of
/// `radius_m` (horizontal metres) around the point at `uv` (the plane the perpendicularity
/// metric fits to the truth over the same disk). Metres become parameters through the
/// horizontal part of the Jacobian [Su Sv] at `uv`; samples are clamped to the domain and the
/// fit uses where they land. `None` when the Jacobian or the fit is singular.
pub fn footprint_normal(surface: &SplineSurface, uv: [f64; 2], radius_m: f64) -> Option<Vec3> {
    let d = surface.derivs(uv[0], uv[1]);
    // (dx, dy) = J (du, dv) with J = [[Su_x, Sv_x], [Su_y, Sv_y]]; invert the 2 x 2.
    let det = d.su[0] * d.sv[1] - d.sv[0] * d.su[1];
    if !(det.abs() > 1e-12) {
        return None;
    }
    let (u0, u1) = surface.domain_u();
    let (v0, v1) = surface.domain_v();
    let c = d.s;
    // Normal equations of the weighted fit in (1, dx, dy).
    let mut ata = [[0.0f64; 3]; 3];
    let mut atz = [0.0f64; 3];
    for ([fx, fy], w) in footprint_pattern() {
        let (dx, dy) = (fx * radius_m, fy * radius_m);
        let du = (d.sv[1] * dx - d.sv[0] * dy) / det;
        let dv = (-d.su[1] * dx + d.su[0] * dy) / det;
        let p = surface.point((uv[0] + du).clamp(u0, u1), (uv[1] + dv).clamp(v0, v1));
        let row = [1.0, p[0] - c[0], p[1] - c[1]];
        for i in 0..3 {
            for j in 0..3 {
                ata[i][j] += w * row[i] * row[j];
            }
            atz[i] += w * row[i] * (p[2] - c[2]);
        }
    }
    let coef = solve3(&ata, &atz)?;
    let n = [-coef[1], -coef[2], 1.0];
    let len = norm(&n);
    Some([n[0] / len, n[1] / len, n[2] / len])
}

/// Solve the 3 x 3 system `a x = b` by Cramer's rule; `None` when `a` is (nearly) singular.
fn solve3(a: &[[f64; 3]; 3], b: &[f64; 3]) -> Option<[f64; 3]> {
    let det3 = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let det = det3(a);
    let scale = a[0][0].abs().max(a[1][1].abs()).max(a[2][2].abs());
    if !(det.abs() > 1e-12 * scale.powi(3)) {
        return None;
    }
    let mut x = [0.0; 3];
    for (k, xk) in x.iter_mut().enumerate() {
        let mut m = *a;
        for r in 0..3 {
            m[r][k] = b[r];
        }
        *xk = det3(&m) / det;
    }
    Some(x)
}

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

/// The heading after a command that turns from `last_rad` to `now_rad`, where the map, as it
/// is now, turns from `then_rad` at the previous command's point to `carried_rad` at that
/// point carried along by the vehicle's motion since. The turn along the track
/// (`carried - then`) passes; the rest (`now - last` less that turn: what the map learned
/// under the vehicle, a return after a hold, a projection that jumped across a gully) moves
/// at most `max_step_rad` (NaN or infinite: no limit; < 0, time going back: none of it), and
/// while it is held back the whole turn is at most the larger of the two.
/// Radians, the result in [0, 2 pi). A map that changes under the vehicle, or a closest point
/// that jumps, is not a reason to step the vehicle: the terrain did not turn
/// (docs/decisions/14-heading-at-terrain-pace.md).
pub fn limit_learned_turn(last_rad: f64, then_rad: f64, carried_rad: f64, now_rad: f64, max_step_rad: f64) -> f64 {
    if max_step_rad.is_nan() || max_step_rad == f64::INFINITY {
        return now_rad;
    }
    let step = max_step_rad.max(0.0);
    let along = wrap_pi(carried_rad - then_rad);
    let rest = wrap_pi(now_rad - last_rad - along);
    if rest.abs() <= step {
        return now_rad;
    }
    // While it catches up, the heading turns no faster than the terrain along the track or
    // the learning limit, whichever is the faster: the two do not add.
    let cap = along.abs().max(step);
    wrap_2pi(last_rad + (along + rest.signum() * step).clamp(-cap, cap))
}

/// Wrap an angle to [-pi, pi).
pub fn wrap_pi(a: f64) -> f64 {
    wrap_2pi(a + PI) - PI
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
    /// The map is folded under the vehicle: its horizontal projection turns over there
    /// ((Su x Sv) points down, so the "upward" normal is the underside's), and the command
    /// would be a confident wrong answer.
    pub folded: bool,
    /// One-sigma heading and tilt uncertainty from the local control-point covariance,
    /// radians (heading sigma is NaN when the heading is held).
    pub heading_sigma_rad: f64,
    pub tilt_sigma_rad: f64,
    /// The heading is not the map's: the filter's `max_heading_learning_deg_s` held back the
    /// part of the change that the terrain's own turn along the track does not explain (it
    /// is catching up).
    pub heading_limited: bool,
}

impl SplineCommand {
    /// A command that does not exist (no projection, beside the map, or no plane): every
    /// angle, the normal and the sigmas NaN.
    pub fn invalid(uv: [f64; 2], distance_m: f64, off_map: bool) -> Self {
        Self {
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
            folded: false,
            heading_sigma_rad: f64::NAN,
            tilt_sigma_rad: f64::NAN,
            heading_limited: false,
        }
    }

    /// No command because the map is folded at `uv` (see [`Self::folded`]).
    pub fn folded(uv: [f64; 2], distance_m: f64) -> Self {
        Self { folded: true, ..Self::invalid(uv, distance_m, false) }
    }
}

/// The spline command's state across samples: the previous command's surface parameters
/// (Newton warm start), the last heading (held on flat terrain) and its own cold-start
/// candidate grid.
#[derive(Debug, Clone)]
pub struct SplineCommander {
    /// The filter's cold-start grid, copied: sampled once from the surface the filter was
    /// built with and never refreshed, so the command's cold starts are the beams' cold
    /// starts whenever the commander is created.
    candidates: Candidates,
    project: ProjectOptions,
    uv: Option<[f64; 2]>,
    last_heading_rad: Option<f64>,
    /// The time, vehicle position and surface parameters of the last valid command with a
    /// time (the heading's learning limit; not part of the saved warm state).
    last_t_s: Option<f64>,
    last_position: Option<Vec3>,
    last_uv: Option<[f64; 2]>,
    // Scratch for the orientation sigmas: state indices, weights, covariance block.
    idx: Vec<usize>,
    wh: Vec<f64>,
    wt: Vec<f64>,
    block: Vec<f64>,
}

impl SplineCommander {
    /// A commander for `filter`, with no previous command.
    pub fn new(filter: &SplineTerrainFilter) -> Self {
        Self {
            candidates: filter.cold_start_candidates().clone(),
            project: ProjectOptions::default(),
            uv: None,
            last_heading_rad: None,
            last_t_s: None,
            last_position: None,
            last_uv: None,
            idx: Vec::new(),
            wh: Vec::new(),
            wt: Vec::new(),
            block: Vec::new(),
        }
    }

    /// Take `filter`'s cold-start grid (a rebuilt filter, e.g. a moved map window over the
    /// same parameterisation), keeping the warm start and the held heading.
    pub fn rebase(&mut self, filter: &SplineTerrainFilter) {
        self.candidates = filter.cold_start_candidates().clone();
    }

    /// The warm start (u, v) and the held heading (radians), for saving.
    pub fn warm_state(&self) -> (Option<[f64; 2]>, Option<f64>) {
        (self.uv, self.last_heading_rad)
    }

    /// Restore what [`Self::warm_state`] returned.
    pub fn set_warm_state(&mut self, uv: Option<[f64; 2]>, last_heading_rad: Option<f64>) {
        self.uv = uv;
        self.last_heading_rad = last_heading_rad;
    }

    /// Orientation command at the vehicle `position` (3,), metres (paper sec. 3.3): project
    /// onto the filter's effective surface (warm start from the previous command), take the
    /// normal there (eq. 14), convert. Below `min_slope_rad`, or where the heading's own sigma
    /// exceeds the filter's `max_heading_sigma_deg`, the heading holds the previous command's
    /// heading, or `vehicle_heading_rad` if there is none.
    pub fn command(
        &mut self,
        filter: &SplineTerrainFilter,
        position: &Vec3,
        vehicle_heading_rad: f64,
        min_slope_rad: f64,
    ) -> SplineCommand {
        self.command_over(filter, position, vehicle_heading_rad, min_slope_rad, 0.0, f64::NAN)
    }

    /// As [`Self::command`], with the normal taken over the camera footprint: a disk of
    /// `footprint_radius_m` (altitude x tan(half the field of view)) around the projected
    /// point, by [`footprint_normal`]; 0 = the normal at the point. The sigmas stay those of
    /// the normal at the point (the footprint's mean normal is at most as uncertain).
    ///
    /// `t_s` (seconds; NaN = unknown) bounds how fast the heading follows a change of the map
    /// under the vehicle ([`limit_learned_turn`]).
    pub fn command_over(
        &mut self,
        filter: &SplineTerrainFilter,
        position: &Vec3,
        vehicle_heading_rad: f64,
        min_slope_rad: f64,
        footprint_radius_m: f64,
        t_s: f64,
    ) -> SplineCommand {
        let hold = self.last_heading_rad.unwrap_or(vehicle_heading_rad);
        if !position.iter().all(|v| v.is_finite()) {
            return SplineCommand::invalid([f64::NAN; 2], f64::NAN, false);
        }
        let surface = filter.surface();
        let pr = match self.uv {
            Some([u, v]) => {
                let pr = project_from(surface, position, u, v, &self.project);
                if pr.converged {
                    pr
                } else {
                    project_cold(surface, position, &mut self.candidates, &self.project)
                }
            }
            None => project_cold(surface, position, &mut self.candidates, &self.project),
        };
        if !pr.converged || !pr.normal[0].is_finite() {
            return SplineCommand::invalid(pr.uv, pr.distance_m, false);
        }
        self.uv = Some(pr.uv);
        let (u0, u1) = surface.domain_u();
        let (v0, v1) = surface.domain_v();
        let on_edge = pr.uv[0] <= u0 || pr.uv[0] >= u1 || pr.uv[1] <= v0 || pr.uv[1] >= v1;
        if on_edge && pr.distance_m > 1e-6 {
            let r = [position[0] - pr.point[0], position[1] - pr.point[1], position[2] - pr.point[2]];
            if dot(&r, &pr.normal).abs() < 0.99 * pr.distance_m {
                return SplineCommand::invalid(pr.uv, pr.distance_m, true);
            }
        }
        // A control net that folded over (horizontal freedom run away) still has an upward
        // normal after the sign flip; its horizontal Jacobian's sign says which side is up.
        let d = surface.derivs(pr.uv[0], pr.uv[1]);
        if !(d.su[0] * d.sv[1] - d.su[1] * d.sv[0] > 0.0) {
            return SplineCommand::folded(pr.uv, pr.distance_m);
        }
        let normal_at = |uv: [f64; 2], at_point: Vec3| {
            if footprint_radius_m > 0.0 && footprint_radius_m.is_finite() {
                footprint_normal(surface, uv, footprint_radius_m).unwrap_or(at_point)
            } else {
                at_point
            }
        };
        let n = normal_at(pr.uv, pr.normal);
        let mut o = orientation_from_normal(&n, min_slope_rad, hold);
        let (hs, ts) = self.orientation_sigmas(filter, pr.uv, &n);
        let slope_held = o.heading_held;
        // A heading the map does not know (on a near-flat or unsurveyed patch its sigma runs
        // to 100s of degrees) holds like one on flat ground, so the vehicle does not turn on it.
        if !slope_held && hs > filter.config().max_heading_sigma_deg.to_radians() {
            o.heading_rad = hold;
            o.heading_held = true;
        }
        let mut heading_limited = false;
        let rate_rad_s = filter.config().max_heading_learning_deg_s.to_radians();
        if let (false, Some(last), Some(t_last), Some(uv), Some(p_last)) = (
            o.heading_held,
            self.last_heading_rad.filter(|h| h.is_finite()),
            self.last_t_s,
            self.last_uv,
            self.last_position,
        ) {
            // The map's heading, now, at a point (None where it is flat there).
            let heading_at = |[u, v]: [f64; 2]| {
                let (u, v) = surface.clamp_uv(u, v);
                surface
                    .normal_up(u, v)
                    .map(|at| orientation_from_normal(&normal_at([u, v], at), min_slope_rad, last))
                    .filter(|ob| !ob.heading_held)
                    .map(|ob| ob.heading_rad)
            };
            // The previous command's point, and that point carried along by the vehicle's
            // horizontal motion since (through the Jacobian there).
            let dv = surface.derivs(uv[0], uv[1]);
            let det = dv.su[0] * dv.sv[1] - dv.sv[0] * dv.su[1];
            let (dx, dy) = (position[0] - p_last[0], position[1] - p_last[1]);
            let carried = (det.abs() > 1e-12).then(|| {
                let du = (dv.sv[1] * dx - dv.sv[0] * dy) / det;
                let dvv = (-dv.su[1] * dx + dv.su[0] * dy) / det;
                [uv[0] + du, uv[1] + dvv]
            });
            // No turn along the track where the map is flat at either point (a heading
            // released there must not step with it).
            let (then, carried) = match (heading_at(uv), carried.and_then(heading_at)) {
                (Some(a), Some(b)) => (a, b),
                _ => (last, last),
            };
            let step = rate_rad_s * (t_s - t_last);
            let limited = limit_learned_turn(last, then, carried, o.heading_rad, step);
            heading_limited = limited != o.heading_rad;
            o.heading_rad = limited;
        }
        self.last_heading_rad = Some(o.heading_rad);
        if t_s.is_finite() {
            self.last_t_s = Some(t_s);
            self.last_position = Some(*position);
            self.last_uv = Some(pr.uv);
        }
        SplineCommand {
            orientation: o,
            normal: n,
            uv: pr.uv,
            distance_m: pr.distance_m,
            valid: true,
            off_map: false,
            folded: false,
            heading_sigma_rad: if slope_held { f64::NAN } else { hs },
            tilt_sigma_rad: ts,
            heading_limited,
        }
    }

    /// Linearised one-sigma (heading, tilt) from the covariance of the (p+1)^2 control
    /// points that define the normal at `uv`. The bias moves the surface rigidly and does
    /// not change its normal.
    fn orientation_sigmas(&mut self, filter: &SplineTerrainFilter, uv: [f64; 2], n: &Vec3) -> (f64, f64) {
        let surface = filter.surface();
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
        let (idx, wh, wt) = (&mut self.idx, &mut self.wh, &mut self.wt);
        idx.clear();
        wh.clear();
        wt.clear();
        let sv_a = |a: &[f64; 3]| cross(&d.sv, a);
        let a_su = |a: &[f64; 3]| cross(a, &d.su);
        let (svh, suh, svt, sut) = (sv_a(&ah), a_su(&ah), sv_a(&at), a_su(&at));
        for bj in 0..=p {
            for ai in 0..=p {
                let k = (lb.span_u - p + ai) + nu * (lb.span_v - p + bj);
                let wu = dbu[ai] * lb.bv[bj];
                let wv = lb.bu[ai] * dbv[bj];
                for dd in 0..3 {
                    idx.push(filter.index(dd, k));
                    wh.push(wu * svh[dd] + wv * suh[dd]);
                    wt.push(wu * svt[dd] + wv * sut[dd]);
                }
            }
        }
        filter.covariance_block(idx, &mut self.block);
        let m = idx.len();
        let (mut vh, mut vt) = (0.0, 0.0);
        for a in 0..m {
            let row = &self.block[a * m..(a + 1) * m];
            for (b, &c) in row.iter().enumerate() {
                vh += wh[a] * c * wh[b];
                vt += wt[a] * c * wt[b];
            }
        }
        (vh.max(0.0).sqrt(), vt.max(0.0).sqrt())
    }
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
    fn a_folded_control_net_gives_no_command_where_it_folds() {
        use crate::filter::{FilterConfig, SplineTerrainFilter};
        use crate::spline::surface::tests::height_field;
        let flat = height_field(8, 8, 70.0, 70.0, |x, _| 0.1 * x - 30.0);
        // Mirror the east coordinate of control-point columns 2-5: the net folds over there.
        let mut ctrl = flat.control_points().to_vec();
        for j in 0..8 {
            let xs: Vec<f64> = (2..6).map(|i| ctrl[i + 8 * j][0]).collect();
            for (k, i) in (2..6).enumerate() {
                ctrl[i + 8 * j][0] = xs[3 - k];
            }
        }
        let mut folded = flat.clone();
        folded.set_control_points(&ctrl).unwrap();
        let (u0, v0) = (0.5, 0.5);
        let d = folded.derivs(u0, v0);
        assert!(d.su[0] * d.sv[1] - d.su[1] * d.sv[0] < 0.0, "the test surface must fold at (u0, v0)");
        for (surface, want_folded) in [(flat, false), (folded, true)] {
            let f = SplineTerrainFilter::new(surface.clone(), FilterConfig::default()).unwrap();
            let foot = surface.point(u0, v0);
            let n = surface.normal_up(u0, v0).unwrap();
            let above = [foot[0] + 3.0 * n[0], foot[1] + 3.0 * n[1], foot[2] + 3.0 * n[2]];
            let mut c = SplineCommander::new(&f);
            c.set_warm_state(Some([u0, v0]), None);
            let cmd = c.command(&f, &above, 0.0, 0.0);
            assert_eq!(cmd.folded, want_folded, "{cmd:?}");
            assert_eq!(cmd.valid, !want_folded, "{cmd:?}");
            if want_folded {
                assert!(cmd.orientation.heading_rad.is_nan() && cmd.normal[2].is_nan());
            } else {
                assert!((cmd.orientation.slope_rad - 0.1f64.atan()).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn an_uncertain_heading_holds_and_a_known_one_turns() {
        use crate::filter::{FilterConfig, SplineTerrainFilter};
        use crate::spline::surface::tests::height_field;
        // Rising 0.1 per metre to the east (heading 90 deg), the control points' prior sigma
        // 2 m: the heading's sigma at the centre is what the commander reports.
        let s = height_field(6, 6, 60.0, 60.0, |x, _| 0.1 * x - 30.0);
        let above = [30.0, 30.0, -10.0];
        let free = SplineTerrainFilter::new(s.clone(), FilterConfig::default()).unwrap();
        let sigma_deg = SplineCommander::new(&free).command(&free, &above, 0.0, 0.0).heading_sigma_rad.to_degrees();
        assert!(sigma_deg.is_finite() && sigma_deg > 1.0, "{sigma_deg}");
        for (limit_deg, want_held) in [(0.5 * sigma_deg, true), (2.0 * sigma_deg, false)] {
            let cfg = FilterConfig { max_heading_sigma_deg: limit_deg, ..FilterConfig::default() };
            let f = SplineTerrainFilter::new(s.clone(), cfg).unwrap();
            let mut c = SplineCommander::new(&f);
            let cmd = c.command(&f, &above, 1.25, 0.0);
            assert!(cmd.valid, "{cmd:?}");
            assert_eq!(cmd.orientation.heading_held, want_held, "limit {limit_deg} sigma {sigma_deg}");
            let want = if want_held { 1.25 } else { PI / 2.0 };
            assert!((cmd.orientation.heading_rad - want).abs() < 1e-9, "{cmd:?}");
            // The sigma that held it is reported; the tilt still follows the slope.
            assert!((cmd.heading_sigma_rad.to_degrees() - sigma_deg).abs() < 1e-9);
            assert!((cmd.orientation.slope_rad - 0.1f64.atan()).abs() < 1e-9);
        }
    }

    #[test]
    fn a_learned_turn_moves_at_the_limit_and_a_turn_along_the_track_passes() {
        // The unit function: along-track part passes, learned part limited, across 0 / 2 pi.
        let d = |deg: f64| deg.to_radians();
        // (last, then, carried, now, step)
        assert!((limit_learned_turn(d(10.0), d(10.0), d(40.0), d(40.0), d(1.0)) - d(40.0)).abs() < 1e-12);
        assert!((limit_learned_turn(d(10.0), d(350.0), d(350.0), d(350.0), d(5.0)) - d(5.0)).abs() < 1e-12);
        assert!((limit_learned_turn(d(10.0), d(350.0), d(0.0), d(0.0), d(5.0)) - d(15.0)).abs() < 1e-12);
        // A closest point that jumps: the map did not change and the vehicle hardly moved.
        // The terrain turns 1 deg, the catch-up 2: together no more than the larger, 2.
        assert!((limit_learned_turn(d(10.0), d(10.0), d(11.0), d(40.0), d(2.0)) - d(12.0)).abs() < 1e-12);
        // The terrain turns 6 deg the other way: that turn, less the 2 deg catch-up.
        assert!((limit_learned_turn(d(10.0), d(10.0), d(4.0), d(40.0), d(2.0)) - d(6.0)).abs() < 1e-12);
        assert_eq!(limit_learned_turn(1.0, 2.0, 3.0, 3.0, f64::NAN), 3.0);
        assert!((limit_learned_turn(1.0, 2.0, 2.5, 2.5, -1.0) - 1.5).abs() < 1e-12);

        use crate::filter::{FilterConfig, SplineTerrainFilter};
        use crate::spline::surface::tests::height_field;
        let cfg = FilterConfig { max_heading_learning_deg_s: 12.0, ..FilterConfig::default() };
        let filter = |f: fn(f64, f64) -> f64| SplineTerrainFilter::new(height_field(8, 8, 70.0, 70.0, f), cfg).unwrap();
        // The map learns that the slope rising east (90 deg) rises north (0 deg): the heading
        // returns 12 deg per second, flagged, and stops at the map's once within a step.
        let east = filter(|x, _| 0.1 * x - 30.0);
        let north = filter(|_, y| 0.1 * y - 30.0);
        let above = [35.0, 35.0, -10.0];
        let mut c = SplineCommander::new(&east);
        let first = c.command_over(&east, &above, 0.0, 0.0, 0.0, 0.0);
        assert!((first.orientation.heading_rad - PI / 2.0).abs() < 1e-9 && !first.heading_limited);
        for k in 1..=12 {
            let cmd = c.command_over(&north, &above, 0.0, 0.0, 0.0, k as f64);
            let want_deg = (90.0 - 12.0 * k as f64).max(0.0);
            assert!((cmd.orientation.heading_rad.to_degrees() - want_deg).abs() < 1e-6, "{k}: {cmd:?}");
            assert_eq!(cmd.heading_limited, k < 8, "{k}");
            // The normal stays the map's: only the heading waits.
            assert!((cmd.normal[1] + 0.1 / 1.01f64.sqrt()).abs() < 1e-9, "{cmd:?}");
        }
        // On a map that does not change, a vehicle circling a bowl turns with it, unlimited:
        // the heading is the unlimited commander's, even at 30 deg per one-second step.
        let bowl = filter(|x, y| 0.004 * ((x - 35.0).powi(2) + (y - 35.0).powi(2)));
        let (mut limited, mut free) = (SplineCommander::new(&bowl), SplineCommander::new(&bowl));
        for k in 0..12 {
            let a = (30.0 * k as f64).to_radians();
            let p = [35.0 + 15.0 * a.cos(), 35.0 + 15.0 * a.sin(), 5.0];
            let cmd = limited.command_over(&bowl, &p, 0.0, 0.0, 0.0, k as f64);
            let want = free.command(&bowl, &p, 0.0, 0.0);
            assert!(cmd.valid && !cmd.heading_limited, "{k}: {cmd:?}");
            assert!((cmd.orientation.heading_rad - want.orientation.heading_rad).abs() < 1e-9, "{k}");
        }
    }

    #[test]
    fn commander_faces_uphill_and_its_cold_starts_do_not_depend_on_when_it_was_made() {
        use crate::filter::{FilterConfig, SplineTerrainFilter};
        use crate::spline::surface::tests::height_field;
        // Rising 0.2 per metre to the east: heading 90 deg, slope atan(0.2).
        let s = height_field(6, 6, 60.0, 60.0, |x, _| 0.2 * x - 30.0);
        let mut f = SplineTerrainFilter::new(s, FilterConfig::default()).unwrap();
        let mut early = SplineCommander::new(&f);
        let c = early.command(&f, &[30.0, 30.0, -10.0], 0.0, 3f64.to_radians());
        assert!(c.valid && !c.orientation.heading_held);
        assert!((c.orientation.heading_rad - PI / 2.0).abs() < 1e-9);
        assert!((c.orientation.slope_rad - 0.2f64.atan()).abs() < 1e-9);
        assert!(c.heading_sigma_rad > 0.0 && c.tilt_sigma_rad > 0.0);
        // Beside the map: no command.
        let c = early.command(&f, &[-40.0, 30.0, -10.0], 0.0, 0.0);
        assert!(!c.valid && c.off_map);
        // The map moves; a commander made now and one made at the start, both cold, agree.
        let down = [[0.0, 0.0, -1.0]];
        for i in 0..10 {
            f.update(&[20.0 + i as f64, 25.0, 0.0], &down, &[28.0 - 0.2 * i as f64]).unwrap();
        }
        let mut first = SplineCommander::new(&f);
        let mut late = early.clone();
        late.uv = None;
        let p = [41.0, 17.0, -3.0];
        assert_eq!(first.command(&f, &p, 0.0, 0.0), late.command(&f, &p, 0.0, 0.0));
    }
}
