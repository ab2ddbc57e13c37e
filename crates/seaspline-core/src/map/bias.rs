//! The bias-coupling algebra: a control point's state is P = mean + G B + e, G its gain on the
//! bias B; these helpers compute Cov(B), its inverse, G and the variance given B, restore the
//! coupling of entering points, and free stored tiles from B to seed another dive.

use super::TileStore;

/// Restore the bias coupling of entering points estimated earlier: their model is
/// P = mean + G B + e with e independent of everything else (variance: the stored conditional
/// variance, already on the diagonal), so Cov(P, s) = G Cov(B, s) for every other state s
/// (B itself and the retained points) and Cov(P_k, P_l) = G_k Cov(B) G_l^T between them. The
/// result is the covariance of that linear model, so it stays positive semi-definite.
pub(super) fn couple_to_bias(cov: &mut [f64], n: usize, n_cp: usize, coupled: &[(usize, [[f64; 3]; 3])]) {
    if coupled.is_empty() {
        return;
    }
    let b0 = 3 * n_cp;
    let mut is_coupled = vec![false; n];
    for &(k, _) in coupled {
        for d in 0..3 {
            is_coupled[d * n_cp + k] = true;
        }
    }
    // Cov(s, B) of every state before the coupled rows are written (theirs are zero).
    let cb: Vec<[f64; 3]> = (0..n).map(|r| [0, 1, 2].map(|e| cov[r * n + b0 + e])).collect();
    let cbb = [cb[b0], cb[b0 + 1], cb[b0 + 2]];
    for &(k, g) in coupled {
        for d in 0..3 {
            let s = d * n_cp + k;
            for r in 0..n {
                if is_coupled[r] {
                    continue;
                }
                let v = g[d][0] * cb[r][0] + g[d][1] * cb[r][1] + g[d][2] * cb[r][2];
                cov[s * n + r] = v;
                cov[r * n + s] = v;
            }
        }
    }
    for &(k, gk) in coupled {
        // G_k Cov(B), 3 x 3.
        let gc: [[f64; 3]; 3] = [0, 1, 2].map(|d| [0, 1, 2].map(|e| (0..3).map(|f| gk[d][f] * cbb[f][e]).sum()));
        for &(l, gl) in coupled {
            for d in 0..3 {
                for d2 in 0..3 {
                    let v: f64 = (0..3).map(|e| gc[d][e] * gl[d2][e]).sum();
                    let (s, s2) = (d * n_cp + k, d2 * n_cp + l);
                    let extra = if s == s2 { cov[s * n + s] } else { 0.0 };
                    cov[s * n + s2] = v + extra;
                }
            }
        }
    }
}

/// Variance of each coordinate of window point k given B: Var(P) - G Cov(B, P), floored at 0.
pub(super) fn conditional_var(cov: &[f64], n: usize, n_cp: usize, k: usize, g: &[[f64; 3]; 3]) -> [f64; 3] {
    let b0 = 3 * n_cp;
    [0, 1, 2].map(|d| {
        let s = d * n_cp + k;
        let explained: f64 = (0..3).map(|e| g[d][e] * cov[s * n + b0 + e]).sum();
        (cov[s * n + s] - explained).max(0.0)
    })
}

/// Cov(B) (3 x 3) of an n x n covariance whose last three states are B.
pub fn bias_block(cov: &[f64], n: usize) -> [[f64; 3]; 3] {
    let b0 = n - 3;
    [0, 1, 2].map(|r| [0, 1, 2].map(|c| cov[(b0 + r) * n + b0 + c]))
}

/// Tiles whose estimated points are evaluated at `bias` (with bias covariance `cov_bb`) and
/// freed from it: P = mean + G B, variance += (G Cov(B) G^T) per coordinate, gain zero.
pub fn seed_from(tiles: &TileStore, bias: &[f64; 3], cov_bb: &[[f64; 3]; 3]) -> TileStore {
    let mut out = tiles.clone();
    for t in out.tiles.values_mut() {
        for k in 0..t.mean.len() {
            let g = t.gain[k];
            for d in 0..3 {
                t.mean[k][d] += g[d][0] * bias[0] + g[d][1] * bias[1] + g[d][2] * bias[2];
                let mut v = 0.0;
                for e in 0..3 {
                    for f in 0..3 {
                        v += g[d][e] * cov_bb[e][f] * g[d][f];
                    }
                }
                t.var[k][d] += v;
            }
            t.gain[k] = [[0.0; 3]; 3];
        }
    }
    out
}

/// Cov(B)^-1 (3 x 3) from the covariance (n x n, row-major) with B at states b0 .. b0 + 2;
/// zero when Cov(B) is singular (a bias held fixed).
pub(super) fn bias_precision(cov: &[f64], n: usize, b0: usize) -> [[f64; 3]; 3] {
    let m: [[f64; 3]; 3] = [0, 1, 2].map(|r| [0, 1, 2].map(|c| cov[(b0 + r) * n + b0 + c]));
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    let scale = m[0][0].abs().max(m[1][1].abs()).max(m[2][2].abs());
    if !(det.abs() > 1e-12 * scale.powi(3)) {
        return [[0.0; 3]; 3];
    }
    let cof = |r: usize, c: usize| {
        let (r1, r2) = ((r + 1) % 3, (r + 2) % 3);
        let (c1, c2) = ((c + 1) % 3, (c + 2) % 3);
        m[r1][c1] * m[r2][c2] - m[r1][c2] * m[r2][c1]
    };
    // Inverse = adjugate / det; adj[r][c] = cofactor[c][r].
    [0, 1, 2].map(|r| [0, 1, 2].map(|c| cof(c, r) / det))
}

/// G = Cov(P_k, B) Cov(B)^-1 for window control point k (rows: east, north, up of P_k).
pub(super) fn bias_gain(cov: &[f64], n: usize, n_cp: usize, k: usize, inv_bb: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let b0 = 3 * n_cp;
    [0, 1, 2].map(|d| {
        let row = &cov[(d * n_cp + k) * n + b0..(d * n_cp + k) * n + b0 + 3];
        [0, 1, 2].map(|c| row[0] * inv_bb[0][c] + row[1] * inv_bb[1][c] + row[2] * inv_bb[2][c])
    })
}
