//! The unbounded knot lattice: uniform cubic B-splines at `spacing_m`, anchored at an origin.
//!
//! Control point (i, j), i and j any integers, sits at (origin_e + i h, origin_n + j h) (its
//! Greville abscissa) and its basis function is the uniform cubic B-spline centred there. The
//! surface parameter is in lattice units, u = (east - origin_e) / h: the knots of global index
//! k are t_k = k - 2, so a window over control points i0 .. i0 + W - 1 has the knots
//! i0 - 2 .. i0 + W + 1 and the domain [i0 + 1, i0 + W - 2]. Any two windows agree on the
//! parameter of a point, so warm starts survive a window move.

use crate::spline::SplineSurface;
use crate::spline::SurfaceError;

/// Degree of the lattice's B-splines (cubic, as the paper).
pub const DEGREE: usize = 3;

/// What is wrong with a lattice's definition.
#[derive(Debug, Clone, PartialEq)]
pub enum LatticeError {
    /// Spacing not finite and positive, metres.
    Spacing { spacing_m: f64 },
    /// Origin not finite, metres.
    Origin { east_m: f64, north_m: f64 },
}

impl std::fmt::Display for LatticeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Spacing { spacing_m } => write!(f, "spacing_m must be finite and > 0, got {spacing_m}"),
            Self::Origin { east_m, north_m } => write!(f, "origin must be finite, got ({east_m}, {north_m})"),
        }
    }
}

impl std::error::Error for LatticeError {}

/// A uniform, unbounded control-point lattice.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lattice {
    /// Control-point spacing h, metres.
    pub spacing_m: f64,
    /// East, north of control point (0, 0), metres.
    pub origin_en: [f64; 2],
}

impl Lattice {
    /// A lattice with spacing `spacing_m` (> 0) and control point (0, 0) at `origin_en`.
    pub fn new(spacing_m: f64, origin_en: [f64; 2]) -> Result<Self, LatticeError> {
        if !(spacing_m.is_finite() && spacing_m > 0.0) {
            return Err(LatticeError::Spacing { spacing_m });
        }
        if !(origin_en[0].is_finite() && origin_en[1].is_finite()) {
            return Err(LatticeError::Origin { east_m: origin_en[0], north_m: origin_en[1] });
        }
        Ok(Self { spacing_m, origin_en })
    }

    /// Lattice coordinates (fractional control-point indices) of a point east/north, metres.
    #[inline]
    pub fn to_lattice(&self, east_m: f64, north_m: f64) -> [f64; 2] {
        [(east_m - self.origin_en[0]) / self.spacing_m, (north_m - self.origin_en[1]) / self.spacing_m]
    }

    /// East/north, metres, of lattice coordinates.
    #[inline]
    pub fn to_world(&self, i: f64, j: f64) -> [f64; 2] {
        [self.origin_en[0] + i * self.spacing_m, self.origin_en[1] + j * self.spacing_m]
    }

    /// Knots of `n` consecutive control points starting at global index `i0` (n + 4 knots).
    pub fn knots(&self, i0: i64, n: usize) -> Vec<f64> {
        (0..n + DEGREE + 1).map(|k| (i0 + k as i64 - 2) as f64).collect()
    }

    /// A surface over control points i0 .. i0 + nu - 1, j0 .. j0 + nv - 1 with `ctrl`
    /// (u index fastest, nu * nv entries, world metres).
    pub fn surface(
        &self,
        i0: i64,
        j0: i64,
        nu: usize,
        nv: usize,
        ctrl: Vec<[f64; 3]>,
    ) -> Result<SplineSurface, SurfaceError> {
        SplineSurface::new(DEGREE, self.knots(i0, nu), self.knots(j0, nv), nu, nv, ctrl)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plane_on_the_lattice_is_reproduced_and_windows_agree_on_parameters() {
        let lat = Lattice::new(10.0, [500_000.0, 4_000_000.0]).unwrap();
        let plane = |e: f64, n: f64| 0.1 * (e - 500_000.0) - 0.05 * (n - 4_000_000.0) - 30.0;
        let window = |i0: i64, j0: i64| {
            let mut ctrl = Vec::new();
            for j in 0..8 {
                for i in 0..8 {
                    let [e, n] = lat.to_world((i0 + i) as f64, (j0 + j) as f64);
                    ctrl.push([e, n, plane(e, n)]);
                }
            }
            lat.surface(i0, j0, 8, 8, ctrl).unwrap()
        };
        let (a, b) = (window(-3, 2), window(0, 4));
        // A point inside both windows' domains: same parameter, same surface point.
        let [u, v] = lat.to_lattice(500_025.0, 4_000_055.0);
        let (pa, pb) = (a.point(u, v), b.point(u, v));
        for d in 0..3 {
            assert!((pa[d] - pb[d]).abs() < 1e-9, "{pa:?} {pb:?}");
        }
        assert!((pa[0] - 500_025.0).abs() < 1e-9 && (pa[1] - 4_000_055.0).abs() < 1e-9);
        assert!((pa[2] - plane(500_025.0, 4_000_055.0)).abs() < 1e-9);
        assert_eq!(a.domain_u(), (-2.0, 3.0));
        assert!(Lattice::new(0.0, [0.0, 0.0]).is_err() && Lattice::new(1.0, [f64::NAN, 0.0]).is_err());
    }
}
