//! Where a control point's prior height comes from when its tile is created: the a-priori
//! DEM (supplied by the caller, e.g. a windowed raster read in Python), the online plane, or
//! any other source.

use crate::geom::Vec3;

/// A source of prior control-point heights.
pub trait HeightPrior: Send + Sync {
    /// Prior heights `up_m` (up, metres) of control points at `east_m`, `north_m` (metres,
    /// equal lengths). A point the source does not cover gets NaN; the map then continues
    /// the nearest covered height of the same tile, or `fallback_up_m` of the map.
    fn heights(&mut self, east_m: &[f64], north_m: &[f64], up_m: &mut [f64]);
}

impl<F> HeightPrior for F
where
    F: FnMut(&[f64], &[f64], &mut [f64]) + Send + Sync,
{
    fn heights(&mut self, east_m: &[f64], north_m: &[f64], up_m: &mut [f64]) {
        self(east_m, north_m, up_m)
    }
}

/// A plane through `point` with upward unit normal `normal` (the online initialisation's
/// prior, paper sec. 4.2). Slopes are capped at 80 degrees, as for the online plane spline.
#[derive(Debug, Clone, Copy)]
pub struct PlanePrior {
    pub point: Vec3,
    pub normal: Vec3,
}

impl HeightPrior for PlanePrior {
    fn heights(&mut self, east_m: &[f64], north_m: &[f64], up_m: &mut [f64]) {
        let (p, n) = (self.point, self.normal);
        let up = n[2].max(0.17);
        for ((&e, &nn), z) in east_m.iter().zip(north_m).zip(up_m.iter_mut()) {
            *z = p[2] - (n[0] * (e - p[0]) + n[1] * (nn - p[1])) / up;
        }
    }
}

/// Squared-exponential prior correlation of two control points `di`, `dj` lattice steps apart
/// over `corr` spacings (0: none), truncated where the exponent passes 30 (as the dense
/// filter's prior, so both build the same matrix).
#[inline]
pub fn kernel(di: f64, dj: f64, corr: f64) -> f64 {
    // A correlation length whose square underflows is a diagonal prior (0 / 0 is NaN).
    let corr2 = corr * corr;
    if corr2 > 0.0 {
        let r2 = (di * di + dj * dj) / corr2;
        if r2 > 60.0 {
            0.0
        } else {
            (-0.5 * r2).exp()
        }
    } else if di == 0.0 && dj == 0.0 {
        1.0
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::kernel;

    #[test]
    fn a_correlation_length_whose_square_underflows_is_a_diagonal_kernel() {
        assert_eq!(kernel(0.0, 0.0, 1e-200), 1.0);
        assert_eq!(kernel(1.0, 0.0, 1e-200), 0.0);
    }
}
