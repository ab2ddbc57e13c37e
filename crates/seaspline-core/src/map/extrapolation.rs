//! The extrapolation plane: where no prior covers a control point entering the window, the
//! old window's estimate is continued by the weighted plane through its heights.

use super::window::Window;

/// Coefficients (a, b, c) of z = a + b i + c j (global lattice indices) fitted to the
/// window's control-point heights P_z, weighted by the inverse of their variances; None when
/// the fit is degenerate.
pub(super) fn window_plane(o: &Window<'_>) -> Option<[f64; 3]> {
    let (x, cov) = (o.filter.state(), o.filter.covariance());
    let (n_cp, n) = (o.w * o.w, o.filter.n_states());
    let mut ata = [[0.0f64; 3]; 3];
    let mut atb = [0.0f64; 3];
    // Centred indices keep the normal equations well conditioned.
    let c = (o.w as f64 - 1.0) / 2.0;
    for k in 0..n_cp {
        let s = 2 * n_cp + k;
        let wt = 1.0 / cov[s * n + s].max(1e-12);
        let row = [1.0, (k % o.w) as f64 - c, (k / o.w) as f64 - c];
        for r in 0..3 {
            atb[r] += wt * row[r] * x[s];
            for q in 0..3 {
                ata[r][q] += wt * row[r] * row[q];
            }
        }
    }
    let det3 = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let det = det3(&ata);
    if !(det.abs() > 1e-300) {
        return None;
    }
    // Cramer's rule.
    let coef = |col: usize| {
        let mut m = ata;
        for r in 0..3 {
            m[r][col] = atb[r];
        }
        det3(&m) / det
    };
    let (a, b, cc) = (coef(0), coef(1), coef(2));
    // Back to global indices: z = a + b (i - i0 - c) + cc (j - j0 - c).
    Some([a - b * (o.i0 as f64 + c) - cc * (o.j0 as f64 + c), b, cc])
}
