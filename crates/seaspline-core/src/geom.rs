//! Small 3-D geometry shared by the spline, the filter and the guidance: the world-frame
//! vector type, vector arithmetic, beam hit points and the least-squares plane through them.
//!
//! It depends on nothing else in the crate, so every other module can use it without an
//! import cycle (the filter's relock coherence check and the DVL-local command both fit a
//! plane to one ping's beam hits).

/// A 3-D point or vector in the world frame (east, north, up), metres.
pub type Vec3 = [f64; 3];

/// Dot product.
#[inline]
pub fn dot(a: &Vec3, b: &Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Cross product a x b.
#[inline]
pub fn cross(a: &Vec3, b: &Vec3) -> Vec3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// Difference a - b.
#[inline]
pub fn sub(a: &Vec3, b: &Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Euclidean length.
#[inline]
pub fn norm(a: &Vec3) -> f64 {
    dot(a, a).sqrt()
}

/// World points hit by the beams: position + range * unit(direction) for each range that is
/// finite, positive and at most `max_range_m` (others are left out).
pub fn beam_hits(position: &Vec3, directions: &[Vec3], ranges_m: &[f64], max_range_m: f64) -> Vec<Vec3> {
    directions
        .iter()
        .zip(ranges_m)
        .filter(|(_, &r)| r.is_finite() && r > 0.0 && r <= max_range_m)
        .map(|(d, &r)| {
            let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            [position[0] + r * d[0] / l, position[1] + r * d[1] / l, position[2] + r * d[2] / l]
        })
        .collect()
}

/// Unit normal (oriented up) of the least-squares plane through `points` (at least 3, not
/// collinear); `None` otherwise. Uses the smallest eigenvector of the 3x3 scatter matrix.
pub fn plane_normal(points: &[Vec3]) -> Option<(Vec3, Vec3)> {
    if points.len() < 3 {
        return None;
    }
    let k = points.len() as f64;
    let mut c = [0.0; 3];
    for p in points {
        for d in 0..3 {
            c[d] += p[d] / k;
        }
    }
    let mut a = [[0.0; 3]; 3];
    for p in points {
        let q = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
        for i in 0..3 {
            for j in 0..3 {
                a[i][j] += q[i] * q[j];
            }
        }
    }
    let (vals, vecs) = symmetric_eigen3(a);
    // Degenerate (collinear or coincident) when the second-smallest eigenvalue vanishes.
    let scale = vals[2].max(1e-300);
    if vals[1] <= 1e-12 * scale {
        return None;
    }
    let mut n = [vecs[0][0], vecs[1][0], vecs[2][0]];
    let l = norm(&n);
    if !(l > 0.0) {
        return None;
    }
    if n[2] < 0.0 {
        n = [-n[0], -n[1], -n[2]];
    }
    Some(([n[0] / l, n[1] / l, n[2] / l], c))
}

/// Eigen-decomposition of a symmetric 3x3 matrix by cyclic Jacobi rotations: eigenvalues
/// ascending and eigenvectors as columns.
pub fn symmetric_eigen3(mut a: [[f64; 3]; 3]) -> ([f64; 3], [[f64; 3]; 3]) {
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _ in 0..50 {
        let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        if off <= 1e-300 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q].abs() <= 1e-300 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            for k in 0..3 {
                let (akp, akq) = (a[k][p], a[k][q]);
                a[k][p] = c * akp - s * akq;
                a[k][q] = s * akp + c * akq;
            }
            for k in 0..3 {
                let (apk, aqk) = (a[p][k], a[q][k]);
                a[p][k] = c * apk - s * aqk;
                a[q][k] = s * apk + c * aqk;
            }
            for k in 0..3 {
                let (vkp, vkq) = (v[k][p], v[k][q]);
                v[k][p] = c * vkp - s * vkq;
                v[k][q] = s * vkp + c * vkq;
            }
        }
    }
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| a[i][i].total_cmp(&a[j][j]));
    let vals = [a[order[0]][order[0]], a[order[1]][order[1]], a[order[2]][order[2]]];
    let mut vecs = [[0.0; 3]; 3];
    for (col, &o) in order.iter().enumerate() {
        for r in 0..3 {
            vecs[r][col] = v[r][o];
        }
    }
    (vals, vecs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plane_normal_of_four_hits() {
        let pts = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.2], [0.0, 1.0, -0.1], [1.0, 1.0, 0.1]];
        let (n, c) = plane_normal(&pts).unwrap();
        let l = (0.04f64 + 0.01 + 1.0).sqrt();
        for (a, b) in n.iter().zip([-0.2 / l, 0.1 / l, 1.0 / l]) {
            assert!((a - b).abs() < 1e-12, "{n:?}");
        }
        assert!((c[2] - 0.05).abs() < 1e-12);
        assert!(plane_normal(&[[0.0; 3], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0]]).is_none());
    }
}
