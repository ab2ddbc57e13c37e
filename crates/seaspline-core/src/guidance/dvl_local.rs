//! The DVL-local baseline (paper fig. 2): the plane through one ping's beam hits, its
//! normal turned into a heading and tilt exactly as the spline command's, and the
//! first-order low-pass in time that the paper applies to it.
//!
//! No map and no state beyond the low-pass: this is what the spline command is compared
//! against.

use super::command::{orientation_from_normal, SplineCommand};
use crate::geom::{beam_hits, norm, plane_normal, Vec3};

/// The DVL-local command of one ping: the plane through the valid beam hits (finite,
/// positive ranges; at least 3, not collinear) -> its upward normal -> heading and tilt.
/// `position` (3,) is the transducer's world position, `directions` the world-frame beam
/// vectors, `ranges_m` the slant ranges; below `min_slope_rad` the heading is
/// `hold_heading_rad`. Not valid with fewer than 3 hits or collinear hits; no uv, distance
/// or sigmas (NaN).
pub fn dvl_local_command(
    position: &Vec3,
    directions: &[Vec3],
    ranges_m: &[f64],
    min_slope_rad: f64,
    hold_heading_rad: f64,
) -> SplineCommand {
    let hits = beam_hits(position, directions, ranges_m, f64::INFINITY);
    let mut cmd = SplineCommand::invalid([f64::NAN; 2], f64::NAN, false);
    if let Some((n, _)) = plane_normal(&hits) {
        cmd.orientation = orientation_from_normal(&n, min_slope_rad, hold_heading_rad);
        cmd.normal = n;
        cmd.valid = true;
    }
    cmd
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
