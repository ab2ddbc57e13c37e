//! Relock: when the gate rejects half the beams or more for `relock_pings` pings in a row
//! (two of four; more than it uses, or as many and at least two), and the DVL sees one coherent bottom that is off the map on one side, the
//! map (not the DVL) is taken to be wrong there. The rejected beams' control points get their height variance raised
//! so that each innovation becomes a one-sigma one, and the beams are used.

use super::{BeamReport, BeamStatus, SplineTerrainFilter};
use crate::geom::{beam_hits, dot, plane_normal, Vec3};

/// True when every rejected beam of a ping is off the map on the same side: the map is too
/// high or too low there (a depth change it has not followed), not tilted against the beams
/// (an attitude error) or hit by a fish in one beam.
pub(super) fn rejected_agree(reports: &[BeamReport]) -> bool {
    let mut sign = 0.0f64;
    for r in reports.iter().filter(|r| r.status == BeamStatus::Rejected) {
        let s = r.innovation[2].signum();
        if sign == 0.0 {
            sign = s;
        } else if s != sign {
            return false;
        }
    }
    true
}

impl SplineTerrainFilter {
    /// True when the ping's hits lie on one plane to within the measurement noise (at least
    /// three beams with lock): the DVL sees a coherent bottom, so a disagreement with the map
    /// is the map's. Fish, grazing beams and bad attitude do not pass.
    pub(super) fn ping_is_coherent(&self, position: &Vec3, directions: &[Vec3], ranges_m: &[f64]) -> bool {
        let pts = beam_hits(position, directions, ranges_m, self.config.max_range_m);
        if pts.len() < 3 {
            return false;
        }
        let Some((normal, centroid)) = plane_normal(&pts) else { return false };
        if pts.len() == 3 {
            return true;
        }
        let ss: f64 = pts
            .iter()
            .map(|q| dot(&normal, &[q[0] - centroid[0], q[1] - centroid[1], q[2] - centroid[2]]).powi(2))
            .sum();
        let rms = (ss / (pts.len() - 3) as f64).sqrt();
        let c = &self.config;
        rms <= 3.0 * (c.range_sigma_m.powi(2) + c.vertical_sigma().powi(2)).sqrt()
    }

    /// Re-admit this ping's rejected beams: raise the height variance of the control points
    /// under each so that its innovation becomes a one-sigma one, then update with it. Adding
    /// a non-negative diagonal keeps P positive semi-definite.
    pub(super) fn relock(
        &mut self,
        position: &Vec3,
        directions: &[Vec3],
        ranges_m: &[f64],
        reports: &mut [BeamReport],
    ) {
        let n = self.n;
        let p = self.surface.degree();
        let nu = self.surface.nu();
        for rep in reports.iter().filter(|r| r.status == BeamStatus::Rejected) {
            let [u, v] = rep.uv;
            let Some(nrm) = self.surface.normal_up(u, v) else { continue };
            let yn = dot(&nrm, &rep.innovation);
            let var_n = yn * yn / rep.nis;
            let lb = self.surface.local_basis(u, v);
            let mut w2 = 0.0;
            for bj in 0..=p {
                for ai in 0..=p {
                    w2 += (lb.bu[ai] * lb.bv[bj]).powi(2);
                }
            }
            let gain = w2 * nrm[2] * nrm[2];
            if !(gain > 1e-6 && yn * yn > var_n) {
                continue;
            }
            // Not capped at the prior variance: a lock-out means that prior was overconfident.
            let delta = (yn * yn - var_n) / gain;
            for bj in 0..=p {
                for ai in 0..=p {
                    let k = 2 * self.n_cp + (lb.span_u - p + ai) + nu * (lb.span_v - p + bj);
                    self.cov[k * n + k] += delta;
                }
            }
        }
        self.n_pending = 0;
        for (b, rep) in reports.iter_mut().enumerate() {
            if rep.status != BeamStatus::Rejected {
                continue;
            }
            let again = self.update_beam(b, position, &directions[b], ranges_m[b]);
            if again.status == BeamStatus::Used {
                self.stats.rejected -= 1;
                self.stats.used += 1;
            }
            *rep = again;
        }
        self.apply_pending();
        self.stats.relocks += 1;
    }
}

#[cfg(test)]
mod tests {
    use crate::filter::{FilterConfig, SplineTerrainFilter};
    use crate::geom::Vec3;
    use crate::spline::surface::tests::height_field;

    /// Four 30-degree Janus beams at a vehicle 15 m above a flat bottom at `bottom_z`.
    fn janus_ping(x: f64, y: f64, bottom_z: f64, tilt_sign: [f64; 4]) -> (Vec3, Vec<Vec3>, Vec<f64>) {
        let (s, c) = (30f64.to_radians().sin(), 30f64.to_radians().cos());
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let dirs: Vec<Vec3> = [[h, h], [h, -h], [-h, -h], [-h, h]].iter().map(|a| [s * a[0], s * a[1], -c]).collect();
        let pos = [x, y, bottom_z + 15.0];
        // tilt_sign moves each beam's hit up (+) or down (-) by 1 m: a tilted bottom if mixed.
        let ranges = tilt_sign.iter().map(|t| (15.0 - t) / c).collect();
        (pos, dirs, ranges)
    }

    /// A flat prior at -30 m and a filter confident in it (0.2 m heights, 5 cm noise).
    fn flat_prior_confident() -> (crate::spline::surface::SplineSurface, FilterConfig) {
        let prior = height_field(6, 6, 60.0, 60.0, |_, _| -30.0);
        let cfg = FilterConfig {
            sigma_z_m: 0.2,
            sigma_xy_m: 0.05,
            sigma_bias_m: 0.01,
            position_sigma_m: 0.05,
            vertical_sigma_m: Some(0.05),
            ..Default::default()
        };
        (prior, cfg)
    }

    #[test]
    fn relock_ends_a_gate_lock_out_only_for_a_coherent_one_sided_miss() {
        let (prior, cfg) = flat_prior_confident();
        // The bottom is 3 m above the prior everywhere: every beam is gated out at first.
        let mut f = SplineTerrainFilter::new(prior.clone(), cfg).unwrap();
        for i in 0..30 {
            let (pos, dirs, r) = janus_ping(20.0 + 0.2 * i as f64, 30.0, -27.0, [0.0; 4]);
            f.update(&pos, &dirs, &r).unwrap();
        }
        assert!(f.stats().relocks >= 1, "{:?}", f.stats());
        // Under the last ping's four hits (8.66 m from the vehicle along the beam azimuths).
        let off = 8.66 * std::f64::consts::FRAC_1_SQRT_2;
        for (dx, dy) in [(off, off), (off, -off), (-off, -off), (-off, off)] {
            let z = f.surface().point((25.8 + dx) / 60.0, (30.0 + dy) / 60.0)[2];
            assert!((z + 27.0).abs() < 0.1, "{z} {:?}", f.stats());
        }
        // Without relock the map stays put.
        let mut g = SplineTerrainFilter::new(prior.clone(), FilterConfig { relock_pings: 0, ..cfg }).unwrap();
        for i in 0..30 {
            let (pos, dirs, r) = janus_ping(20.0 + 0.2 * i as f64, 30.0, -27.0, [0.0; 4]);
            g.update(&pos, &dirs, &r).unwrap();
        }
        assert_eq!(g.stats().used, 0);
        // Misses on both sides of the map (a tilt, as from bad attitude): no relock.
        let mut h = SplineTerrainFilter::new(prior, cfg).unwrap();
        for i in 0..30 {
            let (pos, dirs, r) = janus_ping(20.0 + 0.2 * i as f64, 30.0, -30.0, [2.0, 2.0, -2.0, -2.0]);
            h.update(&pos, &dirs, &r).unwrap();
        }
        assert_eq!(h.stats().relocks, 0, "{:?}", h.stats());
    }

    #[test]
    fn relock_ends_a_lock_out_of_half_the_beams() {
        // The bottom rises by 3 m under the two +x beams only (a slope the map has not got):
        // two beams are gated out, two agree with the map, ping after ping. Half the beams
        // locked out is a lock-out too; the map must re-learn under the two.
        let (prior, cfg) = flat_prior_confident();
        let off = 8.66 * std::f64::consts::FRAC_1_SQRT_2;
        let mut f = SplineTerrainFilter::new(prior.clone(), cfg).unwrap();
        let z_before = f.surface().point((25.8 + off) / 60.0, 30.0 / 60.0)[2];
        for i in 0..30 {
            let (pos, dirs, r) = janus_ping(20.0 + 0.2 * i as f64, 30.0, -30.0, [3.0, 3.0, 0.0, 0.0]);
            f.update(&pos, &dirs, &r).unwrap();
        }
        assert!(f.stats().relocks >= 1, "{:?}", f.stats());
        // Between the two +x hits the map has risen most of the way toward the bottom there.
        let z = f.surface().point((25.8 + off) / 60.0, 30.0 / 60.0)[2];
        assert!(z - z_before > 1.5, "{z_before} -> {z} {:?}", f.stats());
        // Without relock it stays put and keeps rejecting.
        let mut g = SplineTerrainFilter::new(prior, FilterConfig { relock_pings: 0, ..cfg }).unwrap();
        for i in 0..30 {
            let (pos, dirs, r) = janus_ping(20.0 + 0.2 * i as f64, 30.0, -30.0, [3.0, 3.0, 0.0, 0.0]);
            g.update(&pos, &dirs, &r).unwrap();
        }
        assert!(g.stats().rejected >= 50, "{:?}", g.stats());
    }
}
