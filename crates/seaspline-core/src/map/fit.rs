//! Prior heights of lattice control points from a DEM window: a least-squares fit of a
//! clamped cubic spline whose interior knots are the lattice's, over the requested block of
//! control points plus a margin, so the block's control points are exactly lattice control
//! points (the clamped ends, whose basis differs, fall in the margin).

use super::lattice::{Lattice, DEGREE};
use crate::spline::fit::{fit_grid, FitError};

/// Heights (up, metres) of lattice control points i0 .. i0 + ni - 1, j0 .. j0 + nj - 1
/// (u index fastest) fitted to the DEM grid `east_m` (nx,), `north_m` (ny,), `up_m`
/// (ny * nx, row-major; NaN = no data) with `margin` extra control points on each side and
/// the fit's `smoothing`. Control points outside the bounding box of the DEM's valid cells
/// get NaN (the DEM does not cover them).
#[allow(clippy::too_many_arguments)]
pub fn lattice_heights(
    east_m: &[f64],
    north_m: &[f64],
    up_m: &[f64],
    lattice: &Lattice,
    block: (i64, i64, usize, usize),
    margin: usize,
    smoothing: f64,
) -> Result<Vec<f64>, FitError> {
    let (i0, j0, ni, nj) = block;
    let m = margin as i64;
    // A clamped uniform spline over [a, a + (n - 3) h] has its control point k (3 <= k <= n - 4)
    // at a + (k - 1) h with the uniform basis; put lattice point i0 - margin at k = 3.
    let (nu, nv) = (ni + 2 * margin + 6, nj + 2 * margin + 6);
    let h = lattice.spacing_m;
    let [a_e, a_n] = lattice.to_world((i0 - m - 2) as f64, (j0 - m - 2) as f64);
    let site_box = [a_e, a_n, a_e + (nu - DEGREE) as f64 * h, a_n + (nv - DEGREE) as f64 * h];
    let s = fit_grid(east_m, north_m, up_m, Some(site_box), nu, nv, DEGREE, smoothing)?;
    // The valid cells' bounding box.
    let nx = east_m.len();
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for (idx, z) in up_m.iter().enumerate() {
        if z.is_finite() {
            let (e, n) = (east_m[idx % nx], north_m[idx / nx]);
            lo = [lo[0].min(e), lo[1].min(n)];
            hi = [hi[0].max(e), hi[1].max(n)];
        }
    }
    let ctrl = s.control_points();
    let mut out = Vec::with_capacity(ni * nj);
    for b in 0..nj {
        for a in 0..ni {
            let [e, n] = lattice.to_world((i0 + a as i64) as f64, (j0 + b as i64) as f64);
            let covered = e >= lo[0] && e <= hi[0] && n >= lo[1] && n <= hi[1];
            let k = (a + margin + 3) + nu * (b + margin + 3);
            out.push(if covered { ctrl[k][2] } else { f64::NAN });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dem_sampled_from_a_lattice_spline_gives_back_its_control_points() {
        let lat = Lattice::new(10.0, [1000.0, 500.0]).unwrap();
        // Truth: a lattice spline over control points -20..40 with smooth random-ish heights.
        let (ti0, tn) = (-20i64, 60usize);
        let zc = |i: i64, j: i64| -30.0 + 0.3 * ((i as f64) * 0.7).sin() * ((j as f64) * 0.4).cos() + 0.02 * i as f64;
        let ctrl: Vec<[f64; 3]> = (0..tn * tn)
            .map(|k| {
                let (i, j) = (ti0 + (k % tn) as i64, ti0 + (k / tn) as i64);
                let [e, n] = lat.to_world(i as f64, j as f64);
                [e, n, zc(i, j)]
            })
            .collect();
        let truth = lat.surface(ti0, ti0, tn, tn, ctrl).unwrap();
        // A 1 m DEM of it over control points -5..25 (east) and -5..25 (north).
        let [e0, n0] = lat.to_world(-5.0, -5.0);
        let east: Vec<f64> = (0..=300).map(|i| e0 + i as f64).collect();
        let north: Vec<f64> = (0..=300).map(|j| n0 + j as f64).collect();
        let mut up = Vec::new();
        for &n in &north {
            for &e in &east {
                let [u, v] = lat.to_lattice(e, n);
                up.push(truth.point(u, v)[2]);
            }
        }
        let z = lattice_heights(&east, &north, &up, &lat, (2, 3, 16, 14), 4, 1e-9).unwrap();
        for b in 0..14 {
            for a in 0..16 {
                let want = zc(2 + a as i64, 3 + b as i64);
                assert!((z[a + 16 * b] - want).abs() < 2e-4, "({a}, {b}): {} vs {want}", z[a + 16 * b]);
            }
        }
        // Points beyond the DEM are not covered.
        let z = lattice_heights(&east, &north, &up, &lat, (20, 0, 10, 2), 4, 1e-9).unwrap();
        assert!(z[0].is_finite() && z[9].is_nan());
    }
}
