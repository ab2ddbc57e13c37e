//! Least-squares fits of a height-field spline to a DEM grid or to scattered points
//! (paper sec. 4.2, a-priori initialisation).
//!
//! The surface's control points sit at the Greville abscissae of the site box, so east and
//! north are affine in (u, v) and only the heights are fitted. The problem solved is
//!
//!   minimise  sum over data (z - S_z)^2  +  c^T P c,
//!   P = (A_v + l_v R_v) (x) (A_u + l_u R_u) - A_v (x) A_u,
//!
//! where A_u, A_v are the Gram matrices of the 1-D design matrices of the *full* grid axes,
//! R = D^T D penalises second differences of the control heights, and l = smoothing *
//! trace(A) / trace(R) makes the smoothing weight dimensionless. This penalty is positive
//! semi-definite with only bilinear functions in its null space, so control points without
//! data stay defined. Its product form is what makes the complete-grid case separable:
//! (A_u + l_u R_u) X (A_v + l_v R_v) = B_u^T Z B_v, two small Cholesky solves. A grid with
//! holes subtracts the missing samples from the same normal matrix and solves the sparse
//! system with faer's sparse Cholesky, so both paths solve exactly the same problem.

use std::fmt;

use faer::linalg::solvers::Solve;
use faer::sparse::{SparseColMat, Triplet};
use faer::{Mat, Side};

use super::basis::{basis_ders, find_span, MAX_ORDER};
use super::knots::{self, KnotError};
use super::surface::{SplineSurface, SurfaceError};
use crate::geom::Vec3;

/// Default dimensionless smoothing weight.
pub const DEFAULT_SMOOTHING: f64 = 1e-4;

/// What went wrong in a fit.
#[derive(Debug, Clone, PartialEq)]
pub enum FitError {
    /// A grid axis is not strictly monotonic or not finite.
    Axis { axis: &'static str, index: usize, value: f64 },
    /// The height array does not have ny * nx entries.
    Shape { expected: usize, got: usize },
    /// Scattered inputs of different lengths.
    Lengths { x: usize, y: usize, z: usize },
    /// The site box is empty or not finite.
    SiteBox { site_box: [f64; 4] },
    /// Fewer finite samples inside the site box than needed.
    NoData { n_finite: usize },
    /// Smoothing weight negative or not finite.
    Smoothing { value: f64 },
    /// Knot construction failed.
    Knots(KnotError),
    /// The normal equations are not positive definite (e.g. no smoothing and gaps).
    Singular,
    /// Building the surface failed.
    Surface(SurfaceError),
}

impl fmt::Display for FitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Axis { axis, index, value } => {
                write!(f, "{axis} must be finite and strictly monotonic; problem at index {index} (value {value})")
            }
            Self::Shape { expected, got } => write!(f, "up_m must have ny * nx = {expected} values, got {got}"),
            Self::Lengths { x, y, z } => write!(f, "scattered points need equal lengths, got {x}, {y}, {z}"),
            Self::SiteBox { site_box } => write!(f, "site box [e0, n0, e1, n1] = {site_box:?} is empty or not finite"),
            Self::NoData { n_finite } => {
                write!(f, "only {n_finite} finite heights inside the site box; need at least 4")
            }
            Self::Smoothing { value } => write!(f, "smoothing must be finite and >= 0, got {value}"),
            Self::Knots(e) => write!(f, "{e}"),
            Self::Singular => write!(f, "the fit's normal equations are singular; increase smoothing"),
            Self::Surface(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for FitError {}

impl From<KnotError> for FitError {
    fn from(e: KnotError) -> Self {
        Self::Knots(e)
    }
}

/// Non-zero basis values of one coordinate: span and (degree + 1) values.
#[derive(Clone, Copy)]
struct Row {
    span: usize,
    vals: [f64; MAX_ORDER],
}

fn basis_row(knots: &[f64], degree: usize, n_ctrl: usize, u: f64) -> Row {
    let span = find_span(knots, degree, n_ctrl, u);
    let mut d = [[0.0; MAX_ORDER]; 3];
    basis_ders(knots, degree, span, u, 0, &mut d);
    Row { span, vals: d[0] }
}

/// R = D^T D with D the second divided difference of control heights over their Greville
/// abscissae `g` (scaled by the mean spacing squared), so heights linear in the parameter,
/// i.e. planes, carry no penalty even where the clamped ends bunch the abscissae.
fn second_difference(g: &[f64]) -> Mat<f64> {
    let n = g.len();
    let mut r = Mat::<f64>::zeros(n, n);
    if n < 3 {
        return r;
    }
    let h2 = ((g[n - 1] - g[0]) / (n - 1) as f64).powi(2);
    for k in 0..n - 2 {
        let (g0, g1, g2) = (g[k], g[k + 1], g[k + 2]);
        let d = [h2 / ((g1 - g0) * (g2 - g0)), -h2 / ((g1 - g0) * (g2 - g1)), h2 / ((g2 - g1) * (g2 - g0))];
        for a in 0..3 {
            for b in 0..3 {
                r[(k + a, k + b)] += d[a] * d[b];
            }
        }
    }
    r
}

/// Gram matrix B^T B of the 1-D design matrix plus the scaled second-difference penalty.
fn axis_normal_matrix(rows: &[Row], knots: &[f64], degree: usize, smoothing: f64) -> Mat<f64> {
    let n_ctrl = knots.len() - degree - 1;
    let mut gram = Mat::<f64>::zeros(n_ctrl, n_ctrl);
    for r in rows {
        let base = r.span - degree;
        for a in 0..=degree {
            for b in 0..=degree {
                gram[(base + a, base + b)] += r.vals[a] * r.vals[b];
            }
        }
    }
    let pen = second_difference(&knots::greville(knots, degree));
    let tr_g: f64 = (0..n_ctrl).map(|i| gram[(i, i)]).sum();
    let tr_r: f64 = (0..n_ctrl).map(|i| pen[(i, i)]).sum();
    let lambda = if tr_r > 0.0 { smoothing * tr_g / tr_r } else { 0.0 };
    gram + pen * faer::Scale(lambda)
}

/// Sparse symmetric normal matrix on the (2p+1)^2 stencil of each control point.
struct Band {
    nu: usize,
    nv: usize,
    p: usize,
    w: usize,
    vals: Vec<f64>,
}

impl Band {
    fn new(nu: usize, nv: usize, p: usize) -> Self {
        let w = 2 * p + 1;
        Self { nu, nv, p, w, vals: vec![0.0; nu * nv * w * w] }
    }

    #[inline]
    fn idx(&self, a: usize, b: usize, a2: usize, b2: usize) -> usize {
        let k = a + self.nu * b;
        (k * self.w + (a2 + self.p - a)) * self.w + (b2 + self.p - b)
    }

    /// Add `scale * Mv (x) Mu` (both banded with half-width p).
    fn add_kron(&mut self, mu: &Mat<f64>, mv: &Mat<f64>, scale: f64) {
        let p = self.p;
        for b in 0..self.nv {
            for a in 0..self.nu {
                for b2 in b.saturating_sub(p)..(b + p + 1).min(self.nv) {
                    for a2 in a.saturating_sub(p)..(a + p + 1).min(self.nu) {
                        let i = self.idx(a, b, a2, b2);
                        self.vals[i] += scale * mv[(b, b2)] * mu[(a, a2)];
                    }
                }
            }
        }
    }

    /// Add `scale * c c^T` for the tensor basis of one sample.
    #[inline]
    fn add_outer(&mut self, ru: &Row, rv: &Row, scale: f64) {
        let p = self.p;
        let (a0, b0) = (ru.span - p, rv.span - p);
        for beta in 0..=p {
            for alpha in 0..=p {
                let w = scale * ru.vals[alpha] * rv.vals[beta];
                for beta2 in 0..=p {
                    let wb = w * rv.vals[beta2];
                    let base = self.idx(a0 + alpha, b0 + beta, a0, b0 + beta2);
                    for alpha2 in 0..=p {
                        self.vals[base + alpha2 * self.w] += wb * ru.vals[alpha2];
                    }
                }
            }
        }
    }

    /// Solve the system with faer's sparse Cholesky (lower triangle).
    fn solve(&self, rhs: &[f64]) -> Result<Vec<f64>, FitError> {
        let n = self.nu * self.nv;
        let p = self.p;
        let mut trip = Vec::with_capacity(n * self.w * self.w / 2 + n);
        for b in 0..self.nv {
            for a in 0..self.nu {
                let k = a + self.nu * b;
                for b2 in b.saturating_sub(p)..(b + p + 1).min(self.nv) {
                    for a2 in a.saturating_sub(p)..(a + p + 1).min(self.nu) {
                        let k2 = a2 + self.nu * b2;
                        let val = self.vals[self.idx(a, b, a2, b2)];
                        if k2 >= k && val != 0.0 {
                            trip.push(Triplet::new(k2, k, val));
                        }
                    }
                }
            }
        }
        let mat = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &trip).map_err(|_| FitError::Singular)?;
        let llt = mat.sp_cholesky(Side::Lower).map_err(|_| FitError::Singular)?;
        let mut x = Mat::<f64>::from_fn(n, 1, |i, _| rhs[i]);
        llt.solve_in_place(x.as_mut());
        let out: Vec<f64> = (0..n).map(|i| x[(i, 0)]).collect();
        if out.iter().all(|v| v.is_finite()) {
            Ok(out)
        } else {
            Err(FitError::Singular)
        }
    }
}

fn check_axis(axis: &'static str, xs: &[f64]) -> Result<(), FitError> {
    if xs.len() < 2 {
        return Err(FitError::Axis { axis, index: xs.len(), value: f64::NAN });
    }
    let increasing = xs[1] > xs[0];
    for (index, &value) in xs.iter().enumerate() {
        if !value.is_finite() {
            return Err(FitError::Axis { axis, index, value });
        }
        if index > 0 && ((xs[index] > xs[index - 1]) != increasing || xs[index] == xs[index - 1]) {
            return Err(FitError::Axis { axis, index, value });
        }
    }
    Ok(())
}

fn check_box(b: [f64; 4]) -> Result<(), FitError> {
    if !(b.iter().all(|x| x.is_finite()) && b[2] > b[0] && b[3] > b[1]) {
        return Err(FitError::SiteBox { site_box: b });
    }
    Ok(())
}

fn check_smoothing(value: f64) -> Result<(), FitError> {
    if !(value.is_finite() && value >= 0.0) {
        return Err(FitError::Smoothing { value });
    }
    Ok(())
}

/// Height-field surface over `site_box` with heights `z[a + nu * b]`.
fn height_surface(
    site_box: [f64; 4],
    ku: Vec<f64>,
    kv: Vec<f64>,
    degree: usize,
    z: &[f64],
) -> Result<SplineSurface, FitError> {
    let (nu, nv) = (ku.len() - degree - 1, kv.len() - degree - 1);
    let (gu, gv) = (knots::greville(&ku, degree), knots::greville(&kv, degree));
    let [e0, n0, e1, n1] = site_box;
    let mut ctrl: Vec<Vec3> = Vec::with_capacity(nu * nv);
    for (b, &v) in gv.iter().enumerate() {
        for (a, &u) in gu.iter().enumerate() {
            ctrl.push([e0 + (e1 - e0) * u, n0 + (n1 - n0) * v, z[a + nu * b]]);
        }
    }
    SplineSurface::new(degree, ku, kv, nu, nv, ctrl).map_err(FitError::Surface)
}

/// Fit a height-field spline to a DEM grid.
///
/// - `east_m` (nx,), `north_m` (ny,): strictly monotonic grid coordinates, metres.
/// - `up_m` (ny * nx,), row-major `up_m[j * nx + i]` at `(east_m[i], north_m[j])`; NaN = no data.
/// - `site_box` [e0, n0, e1, n1], metres; `None` = the grid's extent. Samples outside it
///   are ignored; control points beyond the data are extrapolated by the penalty.
/// - `nu`, `nv`: control points along east and north; `smoothing` >= 0 dimensionless.
#[allow(clippy::too_many_arguments)]
pub fn fit_grid(
    east_m: &[f64],
    north_m: &[f64],
    up_m: &[f64],
    site_box: Option<[f64; 4]>,
    nu: usize,
    nv: usize,
    degree: usize,
    smoothing: f64,
) -> Result<SplineSurface, FitError> {
    check_axis("east_m", east_m)?;
    check_axis("north_m", north_m)?;
    check_smoothing(smoothing)?;
    let (nx, ny) = (east_m.len(), north_m.len());
    if up_m.len() != nx * ny {
        return Err(FitError::Shape { expected: nx * ny, got: up_m.len() });
    }
    let extent = |xs: &[f64]| (xs[0].min(xs[xs.len() - 1]), xs[0].max(xs[xs.len() - 1]));
    let ((ea, eb), (na, nb)) = (extent(east_m), extent(north_m));
    let site_box = site_box.unwrap_or([ea, na, eb, nb]);
    check_box(site_box)?;
    let [e0, n0, e1, n1] = site_box;
    let ku = knots::clamped_uniform(nu, degree)?;
    let kv = knots::clamped_uniform(nv, degree)?;
    // Grid columns/rows inside the box, with their basis rows.
    let cols: Vec<(usize, Row)> = east_m
        .iter()
        .enumerate()
        .filter(|(_, &x)| x >= e0 && x <= e1)
        .map(|(i, &x)| (i, basis_row(&ku, degree, nu, (x - e0) / (e1 - e0))))
        .collect();
    let rows: Vec<(usize, Row)> = north_m
        .iter()
        .enumerate()
        .filter(|(_, &y)| y >= n0 && y <= n1)
        .map(|(j, &y)| (j, basis_row(&kv, degree, nv, (y - n0) / (n1 - n0))))
        .collect();
    let mut n_finite = 0usize;
    let mut n_holes = 0usize;
    for (j, _) in &rows {
        for (i, _) in &cols {
            if up_m[j * nx + i].is_finite() {
                n_finite += 1;
            } else {
                n_holes += 1;
            }
        }
    }
    if n_finite < 4 {
        return Err(FitError::NoData { n_finite });
    }
    let col_rows: Vec<Row> = cols.iter().map(|c| c.1).collect();
    let row_rows: Vec<Row> = rows.iter().map(|r| r.1).collect();
    let mu = axis_normal_matrix(&col_rows, &ku, degree, smoothing);
    let mv = axis_normal_matrix(&row_rows, &kv, degree, smoothing);

    // Right-hand side F = B_u^T Z B_v with missing samples as zeros; first T = Z B_v.
    let mut t = vec![0.0f64; nv * cols.len()];
    for (j, rv) in &rows {
        let line = &up_m[j * nx..(j + 1) * nx];
        for beta in 0..=degree {
            let b = rv.span - degree + beta;
            let w = rv.vals[beta];
            let dst = &mut t[b * cols.len()..(b + 1) * cols.len()];
            for (slot, (i, _)) in dst.iter_mut().zip(&cols) {
                let z = line[*i];
                if z.is_finite() {
                    *slot += w * z;
                }
            }
        }
    }
    let mut rhs = vec![0.0f64; nu * nv];
    for b in 0..nv {
        let trow = &t[b * cols.len()..(b + 1) * cols.len()];
        for ((_, ru), &tv) in cols.iter().zip(trow) {
            for alpha in 0..=degree {
                rhs[ru.span - degree + alpha + nu * b] += ru.vals[alpha] * tv;
            }
        }
    }

    let heights = if n_holes == 0 {
        // Separable: X = Mu^{-1} F Mv^{-1}.
        let llt_u = mu.llt(Side::Lower).map_err(|_| FitError::Singular)?;
        let llt_v = mv.llt(Side::Lower).map_err(|_| FitError::Singular)?;
        let mut x = Mat::<f64>::from_fn(nu, nv, |a, b| rhs[a + nu * b]);
        llt_u.solve_in_place(x.as_mut());
        let mut xt = x.transpose().to_owned();
        llt_v.solve_in_place(xt.as_mut());
        (0..nu * nv).map(|k| xt[(k / nu, k % nu)]).collect::<Vec<f64>>()
    } else {
        let mut band = Band::new(nu, nv, degree);
        band.add_kron(&mu, &mv, 1.0);
        for (j, rv) in &rows {
            for (i, ru) in &cols {
                if !up_m[j * nx + i].is_finite() {
                    band.add_outer(ru, rv, -1.0);
                }
            }
        }
        band.solve(&rhs)?
    };
    height_surface(site_box, ku, kv, degree, &heights)
}

/// Fit a height-field spline to scattered points (x, y, z) in metres over `site_box`.
///
/// Non-finite points and points outside the box are ignored. The penalty has the same
/// second-difference form as the grid fit, with identity in place of the axis Gram
/// matrices, scaled by the mean number of points per control point.
#[allow(clippy::too_many_arguments)]
pub fn fit_points(
    x_m: &[f64],
    y_m: &[f64],
    z_m: &[f64],
    site_box: [f64; 4],
    nu: usize,
    nv: usize,
    degree: usize,
    smoothing: f64,
) -> Result<SplineSurface, FitError> {
    if x_m.len() != y_m.len() || x_m.len() != z_m.len() {
        return Err(FitError::Lengths { x: x_m.len(), y: y_m.len(), z: z_m.len() });
    }
    check_box(site_box)?;
    check_smoothing(smoothing)?;
    let [e0, n0, e1, n1] = site_box;
    let ku = knots::clamped_uniform(nu, degree)?;
    let kv = knots::clamped_uniform(nv, degree)?;
    let mut band = Band::new(nu, nv, degree);
    let mut rhs = vec![0.0; nu * nv];
    let mut n_used = 0usize;
    for k in 0..x_m.len() {
        let (x, y, z) = (x_m[k], y_m[k], z_m[k]);
        if !(x.is_finite() && y.is_finite() && z.is_finite()) || x < e0 || x > e1 || y < n0 || y > n1 {
            continue;
        }
        let ru = basis_row(&ku, degree, nu, (x - e0) / (e1 - e0));
        let rv = basis_row(&kv, degree, nv, (y - n0) / (n1 - n0));
        band.add_outer(&ru, &rv, 1.0);
        for beta in 0..=degree {
            for alpha in 0..=degree {
                rhs[ru.span - degree + alpha + nu * (rv.span - degree + beta)] += ru.vals[alpha] * rv.vals[beta] * z;
            }
        }
        n_used += 1;
    }
    if n_used < 4 {
        return Err(FitError::NoData { n_finite: n_used });
    }
    let density = n_used as f64 / (nu * nv) as f64;
    let ident = |n: usize| Mat::<f64>::from_fn(n, n, |i, j| if i == j { 1.0 } else { 0.0 });
    // Second differences normalised to a unit mean diagonal.
    let pen = |knots: &[f64]| {
        let r = second_difference(&knots::greville(knots, degree));
        let n = r.nrows();
        let mean_diag: f64 = (0..n).map(|i| r[(i, i)]).sum::<f64>() / n as f64;
        if mean_diag > 0.0 {
            r * faer::Scale(1.0 / mean_diag)
        } else {
            r
        }
    };
    let w = smoothing.max(1e-12) * density;
    let (pu, pv) = (pen(&ku), pen(&kv));
    band.add_kron(&pu, &ident(nv), w);
    band.add_kron(&ident(nu), &pv, w);
    band.add_kron(&pu, &pv, w * smoothing.max(1e-12));
    let heights = band.solve(&rhs)?;
    height_surface(site_box, ku, kv, degree, &heights)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(nx: usize, ny: usize, f: impl Fn(f64, f64) -> f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let e: Vec<f64> = (0..nx).map(|i| 1000.0 + 2.0 * i as f64).collect();
        let n: Vec<f64> = (0..ny).map(|j| 5000.0 - 2.0 * j as f64).collect();
        let mut z = Vec::with_capacity(nx * ny);
        for &y in &n {
            for &x in &e {
                z.push(f(x, y));
            }
        }
        (e, n, z)
    }

    #[test]
    fn plane_is_reproduced_with_and_without_holes() {
        let f = |x: f64, y: f64| 0.1 * (x - 1000.0) - 0.05 * (y - 5000.0) - 30.0;
        let (e, n, mut z) = grid(41, 31, f);
        let full = fit_grid(&e, &n, &z, None, 8, 7, 3, DEFAULT_SMOOTHING).unwrap();
        for k in (0..z.len()).step_by(7) {
            z[k] = f64::NAN;
        }
        let holed = fit_grid(&e, &n, &z, None, 8, 7, 3, DEFAULT_SMOOTHING).unwrap();
        for s in [&full, &holed] {
            for &(u, v) in &[(0.0, 0.0), (0.4, 0.6), (1.0, 0.3)] {
                let p = s.point(u, v);
                assert!((p[2] - f(p[0], p[1])).abs() < 1e-8, "{p:?}");
            }
        }
    }

    #[test]
    fn holed_and_complete_paths_solve_the_same_problem() {
        // With one hole whose value equals the complete path's fitted surface... simpler:
        // a complete grid solved through the sparse path equals the separable path.
        let f = |x: f64, y: f64| ((x - 1000.0) / 9.0).sin() * 3.0 + ((y - 5000.0) / 13.0).cos();
        let (e, n, z) = grid(30, 25, f);
        let sep = fit_grid(&e, &n, &z, None, 9, 8, 3, 1e-3).unwrap();
        let ku = knots::clamped_uniform(9, 3).unwrap();
        let kv = knots::clamped_uniform(8, 3).unwrap();
        let cols: Vec<Row> = e.iter().map(|&x| basis_row(&ku, 3, 9, (x - 1000.0) / 58.0)).collect();
        let rows: Vec<Row> = n.iter().map(|&y| basis_row(&kv, 3, 8, (y - 4952.0) / 48.0)).collect();
        let mu = axis_normal_matrix(&cols, &ku, 3, 1e-3);
        let mv = axis_normal_matrix(&rows, &kv, 3, 1e-3);
        let mut band = Band::new(9, 8, 3);
        band.add_kron(&mu, &mv, 1.0);
        let mut rhs = vec![0.0; 72];
        for (j, rv) in rows.iter().enumerate() {
            for (i, ru) in cols.iter().enumerate() {
                for b in 0..4 {
                    for a in 0..4 {
                        rhs[ru.span - 3 + a + 9 * (rv.span - 3 + b)] += ru.vals[a] * rv.vals[b] * z[j * 30 + i];
                    }
                }
            }
        }
        let x = band.solve(&rhs).unwrap();
        for (k, c) in sep.control_points().iter().enumerate() {
            assert!((c[2] - x[k]).abs() < 1e-9, "{k}: {} vs {}", c[2], x[k]);
        }
    }

    #[test]
    fn errors_name_the_input() {
        let (e, n, z) = grid(10, 10, |_, _| 0.0);
        assert!(matches!(fit_grid(&e, &n, &z[1..], None, 4, 4, 3, 0.0), Err(FitError::Shape { .. })));
        let mut bad = e.clone();
        bad[3] = bad[2];
        assert!(matches!(fit_grid(&bad, &n, &z, None, 4, 4, 3, 0.0), Err(FitError::Axis { index: 3, .. })));
        let nan = vec![f64::NAN; 100];
        assert!(matches!(fit_grid(&e, &n, &nan, None, 4, 4, 3, 0.0), Err(FitError::NoData { n_finite: 0 })));
    }

    #[test]
    fn scattered_fit_reproduces_a_plane() {
        let mut x = vec![];
        let mut y = vec![];
        let mut z = vec![];
        for k in 0..500 {
            let (a, b) = ((k * 37 % 101) as f64, (k * 59 % 97) as f64);
            x.push(a);
            y.push(b);
            z.push(0.3 * a - 0.2 * b + 4.0);
        }
        let s = fit_points(&x, &y, &z, [0.0, 0.0, 100.0, 96.0], 6, 6, 3, 1e-3).unwrap();
        let p = s.point(0.5, 0.5);
        assert!((p[2] - (0.3 * p[0] - 0.2 * p[1] + 4.0)).abs() < 1e-8);
    }
}
