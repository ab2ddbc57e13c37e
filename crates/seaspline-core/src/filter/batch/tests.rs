//! The batch update against the sequential per-ray update.

use super::RayLin;
use crate::filter::{BeamStatus, FilterConfig, FilterError, MeasurementModel, SplineTerrainFilter};
use crate::geom::Vec3;
use crate::spline::surface::tests::height_field;
use crate::spline::SplineSurface;
use proptest::prelude::*;

/// Largest |a - b| over two equal-length slices.
fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

/// Rays from `origin` fanned across track (a swath in the x-z plane, `swath_deg` wide)
/// with a small along-track tilt, hitting `truth` (found by bisection along each ray).
fn swath(origin: Vec3, k: usize, swath_deg: f64, truth: impl Fn(f64, f64) -> f64) -> (Vec<Vec3>, Vec<f64>) {
    let mut dirs = Vec::with_capacity(k);
    let mut ranges = Vec::with_capacity(k);
    for i in 0..k {
        let a = (-0.5 + (i as f64 + 0.5) / k as f64) * swath_deg.to_radians();
        let d = [a.sin(), 0.05 * a.cos(), -a.cos()];
        let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let d = [d[0] / l, d[1] / l, d[2] / l];
        let above = |r: f64| origin[2] + r * d[2] - truth(origin[0] + r * d[0], origin[1] + r * d[1]);
        let (mut lo, mut hi) = (0.0, 200.0);
        for _ in 0..80 {
            let mid = 0.5 * (lo + hi);
            if above(mid) > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        dirs.push(d);
        ranges.push(0.5 * (lo + hi));
    }
    (dirs, ranges)
}

/// The prior's terrain: a tilted plane with a gentle wave (so normals are not vertical).
fn prior_height(x: f64, y: f64) -> f64 {
    -30.0 + 0.08 * x - 0.05 * y + 0.8 * (x / 17.0).sin() * (y / 23.0).cos()
}

fn prior_surface(nu: usize, nv: usize, side_m: f64) -> SplineSurface {
    height_field(nu, nv, side_m, side_m, prior_height)
}

/// One ray set of the proptest: geometry, truth offsets, outliers and sigmas.
#[derive(Debug, Clone)]
struct Case {
    model: MeasurementModel,
    gate_chi2: f64,
    sigma_xy_m: f64,
    sigma_z_m: f64,
    relief_sigma_m: f64,
    /// DVL pings run before the batch (to give the covariance correlations).
    warmup: usize,
    origin_xy: [f64; 2],
    altitude_m: f64,
    /// Per ray: direction (azimuth, off-nadir angle), range offset from the prior surface (m),
    /// sigma (NaN: the setting's).
    rays: Vec<(f64, f64, f64, f64)>,
}

fn case() -> impl Strategy<Value = Case> {
    let ray = (
        0.0f64..std::f64::consts::TAU,
        0.0f64..1.1,
        prop_oneof![4 => -0.4f64..0.4, 1 => -6.0f64..6.0],
        prop_oneof![1 => Just(f64::NAN), 1 => Just(0.0), 3 => 0.01f64..0.5],
    );
    (
        prop_oneof![3 => Just(MeasurementModel::Normal), 1 => Just(MeasurementModel::Point)],
        prop_oneof![Just(16.0), Just(4.0), Just(1.0), 0.2f64..30.0],
        0.0f64..0.8,
        0.3f64..3.0,
        prop_oneof![Just(0.0), 0.0f64..0.3],
        0usize..3,
        (12.0f64..48.0, 12.0f64..48.0),
        4.0f64..25.0,
        proptest::collection::vec(ray, 1..48),
    )
        .prop_map(|(model, gate_chi2, sigma_xy_m, sigma_z_m, relief_sigma_m, warmup, xy, altitude_m, rays)| Case {
            model,
            gate_chi2,
            sigma_xy_m,
            sigma_z_m,
            relief_sigma_m,
            warmup,
            origin_xy: [xy.0, xy.1],
            altitude_m,
            rays,
        })
}

/// The filter of a case after its warm-up pings, and its ray set.
fn setup(c: &Case) -> (SplineTerrainFilter, Vec3, Vec<Vec3>, Vec<f64>, Vec<f64>) {
    let cfg = FilterConfig {
        model: c.model,
        gate_chi2: c.gate_chi2,
        sigma_xy_m: c.sigma_xy_m,
        sigma_z_m: c.sigma_z_m,
        relief_sigma_m: c.relief_sigma_m,
        relock_pings: 0,
        ..Default::default()
    };
    let mut f = SplineTerrainFilter::new(prior_surface(7, 6, 60.0), cfg).unwrap();
    let [x, y] = c.origin_xy;
    let origin = [x, y, prior_height(x, y) + c.altitude_m];
    for w in 0..c.warmup {
        let p = [x - 3.0 + 2.0 * w as f64, y + 1.0, origin[2]];
        let (d, r) = swath(p, 4, 60.0, |x, y| prior_height(x, y) - 0.3);
        f.update(&p, &d, &r).unwrap();
    }
    let mut dirs = Vec::new();
    let mut ranges = Vec::new();
    let mut sigmas = Vec::new();
    for &(az, off, offset, sigma) in &c.rays {
        let d = [off.sin() * az.cos(), off.sin() * az.sin(), -off.cos()];
        // Range to the prior surface along the ray (bisection), then the truth offset.
        let above = |r: f64| origin[2] + r * d[2] - prior_height(origin[0] + r * d[0], origin[1] + r * d[1]);
        let (mut lo, mut hi) = (0.0, 150.0);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if above(mid) > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        dirs.push(d);
        ranges.push(0.5 * (lo + hi) + offset);
        sigmas.push(sigma);
    }
    (f, origin, dirs, ranges, sigmas)
}

/// The dense row h (N,) of a ray's normal component, for the gate recomputed from scratch.
fn dense_normal_row(f: &SplineTerrainFilter, ray: &RayLin) -> Vec<f64> {
    let mut pairs = Vec::new();
    f.ray_pairs(ray, &ray.normal, &mut pairs);
    let mut h = vec![0.0; f.n];
    for (idx, w) in pairs {
        h[idx] += w;
    }
    h
}

/// The batch posterior in the textbook form, dense: S = H P H^T + R over all rows of the
/// used rays (Gaussian elimination with partial pivoting), K = P H^T S^-1.
fn dense_kalman(f: &SplineTerrainFilter, rays: &[RayLin]) -> (Vec<f64>, Vec<f64>) {
    let n = f.n;
    let mut hs: Vec<Vec<f64>> = Vec::new();
    let mut ys = Vec::new();
    let mut blocks: Vec<(usize, Vec<Vec<f64>>)> = Vec::new();
    let mut pairs = Vec::new();
    for ray in rays.iter().filter(|r| r.status == BeamStatus::Used) {
        let (coefs, m) = super::model_rows(f.config.model, ray);
        let start = hs.len();
        for c in 0..m {
            f.ray_pairs(ray, &coefs[c], &mut pairs);
            let mut h = vec![0.0; n];
            for &(idx, w) in &pairs {
                h[idx] += w;
            }
            hs.push(h);
        }
        match f.config.model {
            MeasurementModel::Normal => {
                let nr = ray.normal;
                let v: f64 = (0..3).map(|a| (0..3).map(|b| nr[a] * ray.noise[a][b] * nr[b]).sum::<f64>()).sum();
                ys.push(ray.yn);
                blocks.push((start, vec![vec![v]]));
            }
            MeasurementModel::Point => {
                ys.extend_from_slice(&ray.innovation);
                blocks.push((start, ray.noise.iter().map(|r| r.to_vec()).collect()));
            }
        }
    }
    let m = hs.len();
    let p = &f.cov;
    let pht: Vec<Vec<f64>> =
        hs.iter().map(|h| (0..n).map(|i| (0..n).map(|j| p[i * n + j] * h[j]).sum()).collect()).collect();
    let mut s = vec![vec![0.0; m]; m];
    for a in 0..m {
        for b in 0..m {
            s[a][b] = (0..n).map(|i| hs[a][i] * pht[b][i]).sum();
        }
    }
    for (start, blk) in &blocks {
        for (a, row) in blk.iter().enumerate() {
            for (b, v) in row.iter().enumerate() {
                s[start + a][start + b] += v;
            }
        }
    }
    // Solve S X = [y, PHt^T] for X (m x (1 + n)).
    let mut rhs: Vec<Vec<f64>> = (0..m)
        .map(|a| {
            let mut r = vec![ys[a]];
            r.extend_from_slice(&pht[a]);
            r
        })
        .collect();
    for col in 0..m {
        let piv = (col..m).max_by(|&a, &b| s[a][col].abs().total_cmp(&s[b][col].abs())).unwrap();
        s.swap(col, piv);
        rhs.swap(col, piv);
        for r in col + 1..m {
            let fct = s[r][col] / s[col][col];
            for j in col..m {
                s[r][j] -= fct * s[col][j];
            }
            for j in 0..=n {
                rhs[r][j] -= fct * rhs[col][j];
            }
        }
    }
    for col in (0..m).rev() {
        for j in 0..=n {
            let mut v = rhs[col][j];
            for k in col + 1..m {
                v -= s[col][k] * rhs[k][j];
            }
            rhs[col][j] = v / s[col][col];
        }
    }
    let mut x = f.x.clone();
    let mut cov = f.cov.clone();
    for i in 0..n {
        for a in 0..m {
            x[i] += pht[a][i] * rhs[a][0];
        }
        for j in 0..n {
            let d: f64 = (0..m).map(|a| pht[a][i] * rhs[a][1 + j]).sum();
            cov[i * n + j] -= d;
        }
    }
    (x, cov)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]
    /// With one linearisation (the same rows C, innovations and noise for both), the batch
    /// update equals the sequential per-ray update to 1e-9 in mean and covariance, for random
    /// geometry, per-ray sigma, prior correlation (warm-up pings), both models and random
    /// gating; the gate, decided on the prior innovation, is recomputed here from the prior
    /// covariance and must agree ray by ray.
    #[test]
    fn batch_equals_sequential_per_ray_for_a_fixed_linearisation(c in case()) {
        let (f, origin, dirs, ranges, sigmas) = setup(&c);
        let mut fb = f.clone();
        fb.linearise_rays(&origin, &dirs, &ranges, &sigmas);
        let rays: Vec<RayLin> = fb.batch.rays.clone();
        // The gate from the prior: n^T (C P C^T + Sigma_eps) n, no tempering on a first batch.
        let n = f.n;
        for ray in rays.iter().filter(|r| matches!(r.status, BeamStatus::Used | BeamStatus::Rejected)) {
            let h = dense_normal_row(&f, ray);
            let mut var = 0.0;
            for i in 0..n {
                for j in 0..n {
                    var += h[i] * f.cov[i * n + j] * h[j];
                }
            }
            for a in 0..3 {
                for b in 0..3 {
                    var += ray.normal[a] * ray.noise[a][b] * ray.normal[b];
                }
            }
            let used = ray.yn * ray.yn / var <= c.gate_chi2;
            prop_assert!((var - ray.var_n).abs() <= 1e-9 * var, "gate variance {var} vs {}", ray.var_n);
            prop_assert_eq!(used, ray.status == BeamStatus::Used);
        }
        let mut fs = fb.clone();
        let fs_prior = fb.clone();
        fs.update_linear_sequential(&rays);
        let mut scratch = std::mem::take(&mut fb.batch);
        fb.apply_batch(&rays, &mut scratch);
        let dx = max_diff(&fb.x, &fs.x);
        let dp = max_diff(&fb.cov, &fs.cov);
        let used = rays.iter().filter(|r| r.status == BeamStatus::Used).count();
        prop_assert!(dx <= 1e-9, "mean differs by {dx:e} ({used} of {} rays used)", rays.len());
        prop_assert!(dp <= 1e-9, "covariance differs by {dp:e} ({used} of {} rays used)", rays.len());
        // And both equal the textbook batch form K = P H^T (H P H^T + R)^-1.
        let (xd, pd) = dense_kalman(&fs_prior, &rays);
        prop_assert!(max_diff(&fb.x, &xd) <= 1e-9 && max_diff(&fb.cov, &pd) <= 1e-9);
        prop_assert!(max_diff(&fs.x, &xd) <= 1e-9 && max_diff(&fs.cov, &pd) <= 1e-9);
        for i in 0..n {
            for j in 0..i {
                prop_assert_eq!(fb.cov[i * n + j].to_bits(), fb.cov[j * n + i].to_bits());
            }
        }
    }
}

/// A 12 x 12 window at 10 m (N = 435, the map's default) and a 10 m altitude swath.
fn window_filter(model: MeasurementModel) -> SplineTerrainFilter {
    window_filter_z(model, 2.0)
}

fn window_filter_z(model: MeasurementModel, sigma_z_m: f64) -> SplineTerrainFilter {
    let cfg = FilterConfig { model, sigma_xy_m: 0.3, sigma_z_m, sigma_bias_m: 0.5, ..Default::default() };
    SplineTerrainFilter::new(prior_surface(12, 12, 110.0), cfg).unwrap()
}

fn truth(x: f64, y: f64) -> f64 {
    prior_height(x, y) - 0.25 + 0.15 * (x / 9.0).cos()
}

#[test]
fn a_real_ping_agrees_closely_with_the_sequential_update() {
    // Not exactly: the sequential update projects each ray onto the surface the previous one
    // left. With innovations of a few decimetres the two posteriors agree to a small fraction
    // of what the ping changes.
    for (model, k) in [(MeasurementModel::Normal, 256), (MeasurementModel::Normal, 64), (MeasurementModel::Point, 64)] {
        let f0 = window_filter(model);
        let origin = [55.0, 50.0, prior_height(55.0, 50.0) + 10.0];
        let (dirs, ranges) = swath(origin, k, 120.0, truth);
        let mut fs = f0.clone();
        let rs = fs.update(&origin, &dirs, &ranges).unwrap();
        let mut fb = f0.clone();
        let mut rb = Vec::new();
        fb.update_rays_batch(&origin, &dirs, &ranges, &[], &mut rb).unwrap();
        assert_eq!(rs.len(), rb.len());
        let used = rb.iter().filter(|r| r.status == BeamStatus::Used).count();
        assert_eq!(used, k, "{model:?}: {:?}", rb.iter().map(|r| r.status).collect::<Vec<_>>());
        assert!(rs.iter().zip(&rb).all(|(a, b)| a.status == b.status));
        assert_eq!(fs.stats(), fb.stats());
        // What the ping changed, and how far the two posteriors are apart.
        let moved = max_diff(&fs.x, &f0.x);
        let dx = max_diff(&fs.x, &fb.x);
        let shrunk = max_diff(&fs.cov, &f0.cov);
        let dp = max_diff(&fs.cov, &fb.cov);
        // The point model's tangential rows depend more on where each ray is projected.
        let tol = if model == MeasurementModel::Point { 0.05 } else { 0.02 };
        assert!(dx <= tol * moved, "{model:?} k={k}: mean differs by {dx:e}, the ping moved it {moved:e}");
        assert!(dp <= tol * shrunk, "{model:?} k={k}: covariance differs by {dp:e}, the ping changed it {shrunk:e}");
        // The heights under the swath agree to a millimetre (the point model: 2.5 mm).
        for i in 0..k {
            let hit = [origin[0] + ranges[i] * dirs[i][0], origin[1] + ranges[i] * dirs[i][1]];
            let (u, v) = (hit[0] / 110.0, hit[1] / 110.0);
            let (zs, zb) = (fs.surface().point(u, v)[2], fb.surface().point(u, v)[2]);
            assert!((zs - zb).abs() < 5.0 * tol * 1e-2, "{model:?} ray {i}: {zs} vs {zb}");
        }
        // Exactly symmetric, positive semi-definite to rounding.
        let n = fb.n;
        for i in 0..n {
            for j in 0..i {
                assert_eq!(fb.cov[i * n + j].to_bits(), fb.cov[j * n + i].to_bits());
            }
        }
        let p = faer::MatRef::from_row_major_slice(&fb.cov, n, n);
        let eig = p.self_adjoint_eigenvalues(faer::Side::Lower).unwrap();
        let (lo, hi) = eig.iter().fold((f64::MAX, f64::MIN), |(a, b), &e| (a.min(e), b.max(e)));
        assert!(lo >= -1e-12 * hi, "{model:?}: smallest eigenvalue {lo:e} of {hi:e}");
    }
}

#[test]
fn gated_rays_are_reported_and_counted_and_the_warm_starts_are_kept() {
    let mut f = window_filter_z(MeasurementModel::Normal, 0.5);
    let origin = [55.0, 50.0, prior_height(55.0, 50.0) + 10.0];
    let (dirs, mut ranges) = swath(origin, 32, 100.0, truth);
    // A fish in ray 5 (7 m above the ground), no lock in ray 9, an out-of-range ray 11, a noisy ray 20.
    ranges[5] *= 0.3;
    ranges[9] = f64::NAN;
    ranges[11] = 1e4;
    let mut sigma = vec![f64::NAN; 32];
    sigma[20] = 2.0;
    let mut reports = Vec::new();
    f.update_rays_batch(&origin, &dirs, &ranges, &sigma, &mut reports).unwrap();
    let status: Vec<BeamStatus> = reports.iter().map(|r| r.status).collect();
    assert_eq!(status[5], BeamStatus::Rejected);
    assert_eq!(status[9], BeamStatus::Skipped);
    assert_eq!(status[11], BeamStatus::Skipped);
    assert_eq!(status.iter().filter(|&&s| s == BeamStatus::Used).count(), 29);
    assert!(reports[5].nis > 16.0 && reports[9].nis.is_nan());
    let s = f.stats();
    assert_eq!((s.used, s.rejected, s.skipped, s.projection_failed), (29, 1, 2, 0));
    assert_eq!(f.continuation().ray_uv.iter().filter(|u| u.is_some()).count(), 30);
    assert!(f.continuation().beam_uv.is_empty());
    // A second ping of the same size reuses every buffer (nothing allocated per ping).
    let ptrs = |f: &SplineTerrainFilter| {
        let b = &f.batch;
        [b.rays.as_ptr() as usize, b.hw.as_ptr() as usize, b.pt.as_ptr() as usize, b.m.as_ptr() as usize]
    };
    let origin2 = [56.0, 50.0, origin[2]];
    let (dirs2, ranges2) = swath(origin2, 32, 100.0, truth);
    f.update_rays_batch(&origin2, &dirs2, &ranges2, &[], &mut reports).unwrap();
    let before = ptrs(&f);
    let origin3 = [56.5, 50.0, origin[2]];
    let (dirs3, ranges3) = swath(origin3, 32, 100.0, truth);
    f.update_rays_batch(&origin3, &dirs3, &ranges3, &[], &mut reports).unwrap();
    assert_eq!(ptrs(&f), before);
    assert_eq!(reports.len(), 32);
}

#[test]
fn bad_input_is_refused_with_the_offending_value_and_changes_nothing() {
    let mut f = window_filter(MeasurementModel::Normal);
    let x0 = f.state().to_vec();
    let origin = [55.0, 50.0, -20.0];
    let d = [[0.0, 0.0, -1.0]; 4];
    let mut rep = Vec::new();
    let e = f.update_rays_batch(&origin, &d, &[10.0; 3], &[], &mut rep).unwrap_err();
    assert_eq!(e, FilterError::Rays { name: "ranges_m", rays: 4, got: 3 });
    assert_eq!(e.to_string(), "ranges_m must have one entry per ray (4 rays), got 3");
    let e = f.update_rays_batch(&origin, &d, &[10.0; 4], &[0.1; 2], &mut rep).unwrap_err();
    assert_eq!(e, FilterError::Rays { name: "sigma_m", rays: 4, got: 2 });
    let e = f.update_rays_batch(&[55.0, f64::NAN, -20.0], &d, &[10.0; 4], &[], &mut rep).unwrap_err();
    assert!(matches!(e, FilterError::NonFinite { name: "origin", index: 1, value } if value.is_nan()), "{e:?}");
    let mut bad = d;
    bad[2][0] = f64::INFINITY;
    let e = f.update_rays_batch(&origin, &bad, &[10.0; 4], &[], &mut rep).unwrap_err();
    assert_eq!(e, FilterError::NonFinite { name: "directions", index: 2, value: f64::INFINITY });
    let e = f.update_rays_batch(&origin, &d, &[10.0; 4], &[0.1, 0.1, f64::INFINITY, 0.1], &mut rep).unwrap_err();
    assert_eq!(e, FilterError::NonFinite { name: "sigma_m", index: 2, value: f64::INFINITY });
    assert_eq!(f.state(), &x0[..]);
    assert_eq!(f.stats(), Default::default());
    // NaN ranges and zero directions are skipped, not errors; NaN and <= 0 sigmas are the setting's.
    let mut zero = d;
    zero[1] = [0.0; 3];
    f.update_rays_batch(&origin, &zero, &[f64::NAN, 10.0, 10.0, 10.0], &[f64::NAN, -1.0, 0.0, f64::NAN], &mut rep)
        .unwrap();
    let status: Vec<BeamStatus> = rep.iter().map(|r| r.status).collect();
    assert_eq!(status[..2], [BeamStatus::Skipped, BeamStatus::Skipped]);
    // An empty ray set is a no-op that still counts as a ping (tempering), like `update`.
    f.update_rays_batch(&origin, &[], &[], &[], &mut rep).unwrap();
    assert!(rep.is_empty());
}

#[test]
fn a_per_ray_sigma_equal_to_the_setting_is_the_setting() {
    let f0 = window_filter(MeasurementModel::Normal);
    let origin = [55.0, 50.0, prior_height(55.0, 50.0) + 10.0];
    let (dirs, ranges) = swath(origin, 16, 90.0, truth);
    let (mut a, mut b) = (f0.clone(), f0.clone());
    let mut rep = Vec::new();
    a.update_rays_batch(&origin, &dirs, &ranges, &[], &mut rep).unwrap();
    b.update_rays_batch(&origin, &dirs, &ranges, &[f0.config().range_sigma_m; 16], &mut rep).unwrap();
    assert_eq!(a.state(), b.state());
    // A larger sigma on every ray moves the map less.
    let mut c = f0.clone();
    c.update_rays_batch(&origin, &dirs, &ranges, &[0.5; 16], &mut rep).unwrap();
    assert!(max_diff(c.state(), f0.state()) < max_diff(a.state(), f0.state()));
}

#[test]
fn the_mirror_copies_the_lower_triangle_exactly() {
    for n in [0, 1, 5, 8, 9, 17, 64, 435] {
        let a: Vec<f64> = (0..n * n).map(|k| (k as f64 * 0.37).sin()).collect();
        let mut b = a.clone();
        super::mirror_lower(&mut b, n);
        for j in 0..n {
            for i in 0..n {
                // Column-major: (i, j) at i + j n; the lower triangle is i >= j.
                let want = if i >= j { a[i + j * n] } else { a[j + i * n] };
                assert_eq!(b[i + j * n].to_bits(), want.to_bits(), "n={n} ({i}, {j})");
            }
        }
    }
}
