use super::*;
use crate::filter::{BeamStatus, MeasurementModel};

/// Truth terrain: a slope with smooth bumps, up metres at (east, north).
fn truth(e: f64, n: f64) -> f64 {
    -30.0 + 0.08 * e - 0.05 * n + 1.5 * (e / 23.0).sin() * (n / 31.0).cos()
}

/// Slant range along `d` from `p` to the truth (bisection on the height difference).
fn range_to(p: &Vec3, d: &Vec3) -> f64 {
    let f = |t: f64| p[2] + t * d[2] - truth(p[0] + t * d[0], p[1] + t * d[1]);
    let (mut lo, mut hi) = (0.0, 1.0);
    while f(hi) > 0.0 {
        hi *= 2.0;
    }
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

fn janus(heading: f64) -> Vec<Vec3> {
    let (s, c) = (30f64.to_radians().sin(), 30f64.to_radians().cos());
    [45.0f64, 135.0, 225.0, 315.0]
        .iter()
        .map(|a| {
            let az = a.to_radians() + heading;
            [s * az.sin(), s * az.cos(), -c]
        })
        .collect()
}

fn ping(e: f64, n: f64, altitude: f64, heading: f64, k: usize) -> (Vec3, Vec<Vec3>, Vec<f64>) {
    let pos = [e, n, truth(e, n) + altitude];
    let dirs = janus(heading);
    // A little deterministic noise so the updates are not all alike.
    let ranges =
        dirs.iter().enumerate().map(|(b, d)| range_to(&pos, d) + 0.01 * ((k * 4 + b) as f64 * 0.7).sin()).collect();
    (pos, dirs, ranges)
}

fn config(model: MeasurementModel) -> FilterConfig {
    FilterConfig {
        sigma_xy_m: 0.3,
        sigma_z_m: 2.0,
        sigma_bias_m: 0.5,
        bias_walk_m_per_sqrt_s: 0.001,
        range_sigma_m: 0.05,
        position_sigma_m: 0.2,
        prior_correlation_spacings: 1.0,
        model,
        ..Default::default()
    }
}

/// No a-priori DEM: every tile starts from the fallback plane.
struct NoPrior;
impl HeightPrior for NoPrior {
    fn heights(&mut self, _: &[f64], _: &[f64], _: &mut [f64]) {}
}
const FLAT: PlanePrior = PlanePrior { point: [0.0, 0.0, -30.0], normal: [0.0, 0.0, 1.0] };

#[test]
fn a_window_covering_the_track_equals_the_dense_filter() {
    for model in [MeasurementModel::Normal, MeasurementModel::Point] {
        let lat = Lattice::new(10.0, [1000.0, 2000.0]).unwrap();
        let cfg = config(model);
        let w = 12;
        let centre = [1055.0, 2048.0];
        let mut map = SplineTerrainMap::new(lat, cfg, w, Box::new(NoPrior), FLAT, centre).unwrap();
        // The dense filter on the same knots and prior.
        let [i0, j0] = map.window_origin();
        let ctrl: Vec<Vec3> = (0..w * w)
            .map(|k| {
                let [e, n] = lat.to_world((i0 + (k % w) as i64) as f64, (j0 + (k / w) as i64) as f64);
                [e, n, -30.0]
            })
            .collect();
        let mut dense = SplineTerrainFilter::new(lat.surface(i0, j0, w, w, ctrl).unwrap(), cfg).unwrap();
        let mut commander = SplineCommander::new(&dense);
        for k in 0..500 {
            let t = k as f64 * 0.05;
            let (e, n) = (centre[0] + 15.0 * t.cos(), centre[1] + 12.0 * (1.3 * t).sin());
            let (pos, dirs, r) = ping(e, n, 4.0, t, k);
            map.predict(0.2).unwrap();
            dense.predict(0.2).unwrap();
            let a = map.update(&pos, &dirs, &r).unwrap();
            let b = dense.update(&pos, &dirs, &r).unwrap();
            assert_eq!(a.iter().map(|x| x.status).collect::<Vec<_>>(), b.iter().map(|x| x.status).collect::<Vec<_>>());
            let ca = map.command(&pos, 0.0, 3f64.to_radians()).unwrap();
            let cb = commander.command(&dense, &pos, 0.0, 3f64.to_radians());
            assert!(ca.valid && cb.valid);
            assert!((ca.orientation.heading_rad - cb.orientation.heading_rad).abs() < 1e-9);
        }
        assert_eq!(map.map_stats().window_moves, 0);
        let (xa, xb) = (map.window().state(), dense.state());
        let dx = xa.iter().zip(xb).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        let (pa, pb) = (map.window().covariance(), dense.covariance());
        let dp = pa.iter().zip(pb).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(dx < 1e-9 && dp < 1e-9, "{model:?}: state {dx:e}, covariance {dp:e}");
        assert!(map.stats().used > 1900, "{:?}", map.stats());
    }
}

/// A straight 3 km line then back along a parallel line 5 m over: the window follows, the
/// map stays accurate, and on the way back the stored control points are used.
#[test]
fn the_window_follows_a_long_track_and_a_revisit_reads_the_stored_map() {
    let lat = Lattice::new(10.0, [0.0, 0.0]).unwrap();
    let cfg = config(MeasurementModel::Normal);
    let mut map = SplineTerrainMap::new(lat, cfg, 10, Box::new(NoPrior), FLAT, [0.0, 0.0]).unwrap();
    let step = 0.5;
    let n_out = (3000.0 / step) as usize;
    let mut k = 0;
    let mut err_out = Vec::new();
    for leg in 0..2 {
        for s in 0..n_out {
            let along = if leg == 0 { s as f64 * step } else { 3000.0 - s as f64 * step };
            let (e, n) = (along, if leg == 0 { 0.0 } else { 5.0 });
            let (pos, dirs, r) = ping(e, n, 4.0, if leg == 0 { 1.57 } else { -1.57 }, k);
            k += 1;
            map.predict(0.2).unwrap();
            let rep = map.update(&pos, &dirs, &r).unwrap();
            let cmd = map.command(&pos, 0.0, 0.05).unwrap();
            assert!(cmd.valid, "leg {leg} at {along}: {cmd:?}");
            assert!(rep.iter().all(|b| b.status != BeamStatus::ProjectionFailed));
            if leg == 1 && (1000.0..2000.0).contains(&along) {
                // Before this ping's update the window was just refreshed from the tiles.
                let (z, sigma) = map.height(e + 2.0, n);
                err_out.push(((z - truth(e + 2.0, n)).abs(), sigma));
            }
        }
    }
    let ms = map.map_stats();
    assert!(ms.window_moves > 100, "{ms:?}");
    assert_eq!(ms.hits_outside_window, 0);
    let median = {
        let mut e: Vec<f64> = err_out.iter().map(|x| x.0).collect();
        e.sort_by(f64::total_cmp);
        e[e.len() / 2]
    };
    assert!(median < 0.1, "median height error on the return leg {median}");
    // The return leg reads points the first leg estimated: sigma well below the prior's 2 m.
    assert!(err_out.iter().all(|x| x.1 < 0.5), "{:?}", err_out.iter().map(|x| x.1).fold(0.0, f64::max));
    // Memory grows with the area seen: a 3 km x 10 m strip is a handful of 320 m tiles.
    assert!(map.tiles().len() <= 24, "{}", map.tiles().len());
}

#[test]
fn a_restored_snapshot_continues_exactly() {
    let lat = Lattice::new(8.0, [0.0, 0.0]).unwrap();
    let cfg = config(MeasurementModel::Normal);
    let run = |map: &mut SplineTerrainMap, range: std::ops::Range<usize>| {
        let mut out = Vec::new();
        for k in range {
            let (e, n) = (k as f64 * 0.6, 20.0 * (k as f64 * 0.004).sin());
            let (pos, dirs, r) = ping(e, n, 5.0, 1.2, k);
            map.predict(0.2).unwrap();
            map.update(&pos, &dirs, &r).unwrap();
            out.push(map.command(&pos, 0.0, 0.05).unwrap());
        }
        out
    };
    let mut a = SplineTerrainMap::new(lat, cfg, 9, Box::new(NoPrior), FLAT, [0.0, 0.0]).unwrap();
    let mut b = SplineTerrainMap::new(lat, cfg, 9, Box::new(NoPrior), FLAT, [0.0, 0.0]).unwrap();
    run(&mut a, 0..700);
    run(&mut b, 0..700);
    let mut c = SplineTerrainMap::restore(b.snapshot(), Box::new(NoPrior)).unwrap();
    let ra = run(&mut a, 700..1500);
    let rc = run(&mut c, 700..1500);
    assert!(a.map_stats().window_moves > 5);
    for (i, (x, y)) in ra.iter().zip(&rc).enumerate() {
        // Debug text compares NaN sigmas (held headings) as equal.
        assert_eq!(format!("{x:?}"), format!("{y:?}"), "command {i} after the restore");
    }
    assert_eq!(a.window().state(), c.window().state());
    assert_eq!(a.window().covariance(), c.window().covariance());
}

#[test]
fn bad_construction_is_refused_with_the_value() {
    let lat = Lattice::new(10.0, [0.0, 0.0]).unwrap();
    let cfg = FilterConfig::default();
    assert_eq!(
        SplineTerrainMap::new(lat, cfg, 5, Box::new(NoPrior), FLAT, [0.0, 0.0]).unwrap_err(),
        MapError::Window { window_cp: 5 }
    );
    let bad = FilterConfig { sigma_z_m: 0.0, ..cfg };
    assert!(matches!(
        SplineTerrainMap::new(lat, bad, 8, Box::new(NoPrior), FLAT, [0.0, 0.0]),
        Err(MapError::Filter(FilterError::Config { name: "sigma_z_m", .. }))
    ));
}

#[test]
fn a_seeded_map_starts_from_the_earlier_dive_where_it_saw_the_terrain() {
    let lat = Lattice::new(10.0, [0.0, 0.0]).unwrap();
    let cfg = config(MeasurementModel::Normal);
    let drive = |map: &mut SplineTerrainMap, n: usize| {
        for k in 0..n {
            let (e, n_) = (k as f64 * 0.5, 0.0);
            let (pos, dirs, r) = ping(e, n_, 4.0, 1.57, k);
            map.predict(0.2).unwrap();
            map.update(&pos, &dirs, &r).unwrap();
        }
    };
    let mut first = SplineTerrainMap::new(lat, cfg, 10, Box::new(NoPrior), FLAT, [0.0, 0.0]).unwrap();
    drive(&mut first, 1200);
    let b = first.bias();
    let seed = first.seed_tiles();
    let seeded = SplineTerrainMap::new_seeded(lat, cfg, 10, Box::new(NoPrior), FLAT, [0.0, 0.0], seed).unwrap();
    // Before any ping of the second dive its bias is zero, so it shows the first dive's map
    // P (world frame): the navigation-frame terrain the first dive saw, moved back by its
    // bias, P(x) = truth(x + B_h) - B_z. Far from the track no tile exists (NaN).
    let xs: Vec<f64> = (0..40).map(|i| 20.0 + i as f64 * 12.0).collect();
    let err =
        xs.iter().map(|&e| (seeded.height(e, 1.0).0 - (truth(e + b[0], 1.0 + b[1]) - b[2])).abs()).fold(0.0, f64::max);
    assert!(err < 0.15, "seeded map vs the first dive's P: {err} (bias {b:?})");
    assert!(seeded.height(2000.0, 0.0).0.is_nan());
    // The flat fallback alone would be metres off there.
    let fresh = SplineTerrainMap::new(lat, cfg, 10, Box::new(NoPrior), FLAT, [0.0, 0.0]).unwrap();
    assert!((fresh.height(20.0, 1.0).0 - truth(20.0, 1.0)).abs() > 2.0);
}

#[test]
fn far_positions_and_out_of_range_snapshots_are_refused_or_left_alone() {
    let lat = Lattice::new(10.0, [0.0, 0.0]).unwrap();
    let cfg = config(MeasurementModel::Normal);
    let far = 1e300;
    assert!(matches!(
        SplineTerrainMap::new(lat, cfg, 8, Box::new(NoPrior), FLAT, [far, 0.0]),
        Err(MapError::OutOfLattice { name: "centre_en", .. })
    ));
    let mut map = SplineTerrainMap::new(lat, cfg, 8, Box::new(NoPrior), FLAT, [0.0, 0.0]).unwrap();
    let origin = map.window_origin();
    // A position beyond the lattice's range leaves the window where it is.
    let (_, dirs, r) = ping(0.0, 0.0, 4.0, 0.0, 0);
    map.update(&[far, 0.0, -26.0], &dirs, &r).unwrap();
    map.command(&[far, 0.0, -26.0], 0.0, 0.05).unwrap();
    assert_eq!(map.window_origin(), origin);
    assert!(map.height(far, 0.0).0.is_nan() && map.height(-far, far).0.is_nan());
    let mut s = map.snapshot();
    s.window_origin = [0, i64::MIN];
    assert!(matches!(
        SplineTerrainMap::restore(s.clone(), Box::new(NoPrior)),
        Err(MapError::OutOfLattice { name: "window_origin", .. })
    ));
    s.window_origin = origin;
    s.window_cp = 1 << 32;
    assert!(matches!(
        SplineTerrainMap::restore(s, Box::new(NoPrior)),
        Err(MapError::Restore { what: "build_ctrl", expected: usize::MAX, .. })
    ));
}

/// A saved map (map.zarr) read back with one field damaged.
mod snapshot_fuzz {
    use super::*;
    use proptest::prelude::*;
    use std::sync::OnceLock;

    /// A map 400 pings into a line: the window has moved and tiles hold estimates.
    fn saved() -> &'static MapSnapshot {
        static SAVED: OnceLock<MapSnapshot> = OnceLock::new();
        SAVED.get_or_init(|| {
            let lat = Lattice::new(8.0, [0.0, 0.0]).unwrap();
            let mut map =
                SplineTerrainMap::new(lat, config(MeasurementModel::Normal), 9, Box::new(NoPrior), FLAT, [0.0, 0.0])
                    .unwrap();
            for k in 0..400 {
                let (pos, dirs, r) = ping(k as f64 * 0.6, 3.0, 5.0, 1.5, k);
                map.predict(0.2).unwrap();
                map.update(&pos, &dirs, &r).unwrap();
                map.command(&pos, 0.0, 0.05).unwrap();
            }
            map.flush();
            assert!(map.map_stats().window_moves > 3);
            map.snapshot()
        })
    }

    /// One damaged field; indices are taken modulo the field's length.
    #[derive(Debug, Clone)]
    enum Damage {
        WindowCp(usize),
        WindowOrigin([i64; 2]),
        StateLen(usize),
        State(usize, f64),
        CovarianceLen(usize),
        Covariance(usize, f64),
        BuildCtrlLen(usize),
        BuildCtrl(usize, usize, f64),
        FloorLen(usize),
        Floor(usize, f64),
        BeamUv(usize, [f64; 2]),
        CommandUv([f64; 2]),
        ReliefVar(f64),
        LastPosition([f64; 3]),
        /// A tile moved to another key.
        TileKey(usize, [i64; 2]),
        TileMean(usize, usize, f64),
        TileVar(usize, usize, f64),
        TileGain(usize, usize, f64),
    }

    fn number() -> impl Strategy<Value = f64> {
        prop_oneof![
            prop::sample::select(vec![f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -1.0, 0.0, 1e300, -1e300]),
            any::<f64>(),
        ]
    }

    fn index() -> impl Strategy<Value = i64> {
        prop_oneof![-1000i64..1000, any::<i64>(), prop::sample::select(vec![i64::MIN, i64::MAX, i64::MAX - 8])]
    }

    fn damage() -> impl Strategy<Value = Damage> {
        let len = || prop_oneof![0usize..400, any::<usize>()];
        prop_oneof![
            prop_oneof![0usize..20, any::<usize>()].prop_map(Damage::WindowCp),
            [index(), index()].prop_map(Damage::WindowOrigin),
            len().prop_map(Damage::StateLen),
            (any::<usize>(), number()).prop_map(|(i, v)| Damage::State(i, v)),
            len().prop_map(Damage::CovarianceLen),
            (any::<usize>(), number()).prop_map(|(i, v)| Damage::Covariance(i, v)),
            len().prop_map(Damage::BuildCtrlLen),
            (any::<usize>(), 0usize..3, number()).prop_map(|(i, d, v)| Damage::BuildCtrl(i, d, v)),
            len().prop_map(Damage::FloorLen),
            (any::<usize>(), number()).prop_map(|(i, v)| Damage::Floor(i, v)),
            (any::<usize>(), [number(), number()]).prop_map(|(i, uv)| Damage::BeamUv(i, uv)),
            [number(), number()].prop_map(Damage::CommandUv),
            number().prop_map(Damage::ReliefVar),
            [number(), number(), number()].prop_map(Damage::LastPosition),
            (any::<usize>(), [index(), index()]).prop_map(|(t, k)| Damage::TileKey(t, k)),
            (any::<usize>(), any::<usize>(), number()).prop_map(|(t, i, v)| Damage::TileMean(t, i, v)),
            (any::<usize>(), any::<usize>(), number()).prop_map(|(t, i, v)| Damage::TileVar(t, i, v)),
            (any::<usize>(), any::<usize>(), number()).prop_map(|(t, i, v)| Damage::TileGain(t, i, v)),
        ]
    }

    /// The new length of a field of `len` entries: within a few of it, or any.
    fn resize<T: Clone>(v: &mut Vec<T>, new_len: usize, fill: T) {
        v.resize(new_len % (v.len() * 2 + 8), fill);
    }

    fn apply(s: &mut MapSnapshot, d: &Damage) {
        let mut keys: Vec<(i64, i64)> = s.tiles.tiles.keys().copied().collect();
        keys.sort_unstable();
        let key = |t: usize| keys[t % keys.len()];
        // Entry i of tile t.
        let k = |i: usize| i % (TILE_CP * TILE_CP);
        match *d {
            Damage::WindowCp(w) => s.window_cp = w,
            Damage::WindowOrigin(o) => s.window_origin = o,
            Damage::StateLen(n) => resize(&mut s.state, n, 0.0),
            Damage::State(i, v) => {
                let n = s.state.len();
                if n > 0 {
                    s.state[i % n] = v;
                }
            }
            Damage::CovarianceLen(n) => resize(&mut s.covariance, n, 0.0),
            Damage::Covariance(i, v) => {
                let n = s.covariance.len();
                if n > 0 {
                    s.covariance[i % n] = v;
                }
            }
            Damage::BuildCtrlLen(n) => resize(&mut s.build_ctrl, n, [0.0; 3]),
            Damage::BuildCtrl(i, d, v) => {
                let n = s.build_ctrl.len();
                if n > 0 {
                    s.build_ctrl[i % n][d] = v;
                }
            }
            Damage::FloorLen(n) => resize(&mut s.continuation.floor, n, 0.0),
            Damage::Floor(i, v) => {
                let n = s.continuation.floor.len();
                if n > 0 {
                    s.continuation.floor[i % n] = v;
                }
            }
            Damage::BeamUv(i, uv) => {
                let n = s.continuation.beam_uv.len().max(1);
                s.continuation.beam_uv.resize(n, None);
                s.continuation.beam_uv[i % n] = Some(uv);
            }
            Damage::CommandUv(uv) => s.command_uv = Some(uv),
            Damage::ReliefVar(v) => s.continuation.relief_var_m2 = v,
            Damage::LastPosition(p) => s.continuation.last_position = Some(p),
            Damage::TileKey(t, [i, j]) => {
                let moved = s.tiles.tiles.remove(&key(t)).unwrap();
                s.tiles.tiles.insert((i, j), moved);
            }
            Damage::TileMean(t, i, v) => s.tiles.tiles.get_mut(&key(t)).unwrap().mean[k(i)][i % 3] = v,
            Damage::TileVar(t, i, v) => s.tiles.tiles.get_mut(&key(t)).unwrap().var[k(i)][i % 3] = v,
            Damage::TileGain(t, i, v) => s.tiles.tiles.get_mut(&key(t)).unwrap().gain[k(i)][i % 3][i / 3 % 3] = v,
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(1000))]
        /// Restoring is refused with an error or gives a map that takes pings, commands,
        /// height queries, a flush and a snapshot without a panic.
        #[test]
        fn a_damaged_snapshot_is_refused_or_runs(damages in proptest::collection::vec(damage(), 1..3)) {
            let mut s = saved().clone();
            for d in &damages {
                apply(&mut s, d);
            }
            let Ok(mut map) = SplineTerrainMap::restore(s, Box::new(NoPrior)) else {
                return Ok(());
            };
            for k in 400..430 {
                let (pos, dirs, r) = ping(k as f64 * 0.6, 3.0, 5.0, 1.5, k);
                let _ = map.predict(0.2);
                let _ = map.update(&pos, &dirs, &r);
                let _ = map.command(&pos, 0.0, 0.05);
                let _ = map.height(pos[0], pos[1]);
            }
            map.flush();
            let _ = map.snapshot();
        }
    }
}
