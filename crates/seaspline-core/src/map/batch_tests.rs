//! The map's batch update: the window follows a multibeam swath as it follows a DVL ping.

use super::*;
use crate::filter::BeamStatus;

/// Bumps of up to 1.2 m on the prior plane (within the prior's 2 m sigma).
fn truth(e: f64, n: f64) -> f64 {
    -30.0 + 1.2 * (e / 23.0).sin() * (n / 31.0).cos()
}

/// Slant range along `d` from `p` to the truth (bisection).
fn range_to(p: &Vec3, d: &Vec3) -> f64 {
    let f = |t: f64| p[2] + t * d[2] - truth(p[0] + t * d[0], p[1] + t * d[1]);
    let (mut lo, mut hi) = (0.0, 200.0);
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if f(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// A `k`-ray swath 120 deg wide across a vehicle heading east, `altitude` above the truth.
fn swath(e: f64, n: f64, altitude: f64, k: usize) -> (Vec3, Vec<Vec3>, Vec<f64>) {
    let pos = [e, n, truth(e, n) + altitude];
    let dirs: Vec<Vec3> = (0..k)
        .map(|i| {
            let a = (-0.5 + (i as f64 + 0.5) / k as f64) * 120f64.to_radians();
            [0.0, a.sin(), -a.cos()]
        })
        .collect();
    let ranges = dirs.iter().map(|d| range_to(&pos, d)).collect();
    (pos, dirs, ranges)
}

struct NoPrior;
impl HeightPrior for NoPrior {
    fn heights(&mut self, _: &[f64], _: &[f64], _: &mut [f64]) {}
}
const PLANE: PlanePrior = PlanePrior { point: [0.0, 0.0, -30.0], normal: [0.0, 0.0, 1.0] };

fn config() -> FilterConfig {
    FilterConfig { sigma_xy_m: 0.3, sigma_z_m: 2.0, sigma_bias_m: 0.5, position_sigma_m: 0.2, ..Default::default() }
}

#[test]
fn a_swath_track_moves_the_window_and_maps_as_the_sequential_update_does() {
    // 200 m east at 0.5 m per ping, 64 rays from 6 m up (a 21 m swath): the window moves
    // several times; the batch map and the sequential map end within a few centimetres of
    // each other and of the truth under the track, and the batch rays never fail to project
    // (their warm starts are carried through the window moves).
    let lat = Lattice::new(10.0, [0.0, 0.0]).unwrap();
    let mut batch = SplineTerrainMap::new(lat, config(), 12, Box::new(NoPrior), PLANE, [0.0, 0.0]).unwrap();
    let mut seq = SplineTerrainMap::new(lat, config(), 12, Box::new(NoPrior), PLANE, [0.0, 0.0]).unwrap();
    let mut reports = Vec::new();
    for k in 0..400 {
        let (pos, dirs, r) = swath(0.5 * k as f64, 0.0, 6.0, 64);
        batch.predict(0.2).unwrap();
        seq.predict(0.2).unwrap();
        batch.update_rays_batch(&pos, &dirs, &r, &[], &mut reports).unwrap();
        seq.update(&pos, &dirs, &r).unwrap();
        assert_eq!(reports.len(), 64);
    }

    assert!(batch.map_stats().window_moves >= 3, "{:?}", batch.map_stats());
    assert_eq!(batch.map_stats().window_moves, seq.map_stats().window_moves);
    let s = batch.stats();
    assert_eq!(s.projection_failed, 0, "{s:?}");
    assert!(s.used as f64 >= 0.99 * (400.0 * 64.0), "{s:?}");
    // Inside the last window (the tiles behind it keep what they were given either way).
    for e in [170.0, 185.0, 195.0] {
        for n in [-4.0, 0.0, 4.0] {
            let (zb, _) = batch.height(e, n);
            let (zs, _) = seq.height(e, n);

            assert!((zb - truth(e, n)).abs() < 0.05, "({e}, {n}): {zb} vs truth {}", truth(e, n));
            assert!((zb - zs).abs() < 0.03, "({e}, {n}): batch {zb} vs sequential {zs}");
        }
    }
}

#[test]
fn bad_rays_do_not_move_the_window() {
    let lat = Lattice::new(10.0, [0.0, 0.0]).unwrap();
    let mut map = SplineTerrainMap::new(lat, config(), 12, Box::new(NoPrior), PLANE, [0.0, 0.0]).unwrap();
    let (pos, dirs, r) = swath(500.0, 0.0, 6.0, 8);
    let mut reports = Vec::new();
    let err = map.update_rays_batch(&pos, &dirs, &r[..7], &[], &mut reports).unwrap_err();
    assert_eq!(err, MapError::Filter(FilterError::Rays { name: "ranges_m", rays: 8, got: 7 }));
    let err = map.update_rays_batch(&pos, &dirs, &r, &[0.1; 3], &mut reports).unwrap_err();
    assert_eq!(err, MapError::Filter(FilterError::Rays { name: "sigma_m", rays: 8, got: 3 }));
    assert_eq!(map.map_stats().window_moves, 0);
    map.update_rays_batch(&pos, &dirs, &r, &[], &mut reports).unwrap();
    assert_eq!(map.map_stats().window_moves, 1);
    assert!(reports.iter().all(|r| r.status == BeamStatus::Used));
}
