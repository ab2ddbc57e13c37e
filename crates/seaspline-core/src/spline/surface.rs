//! Tensor-product B-spline surface (paper eq. 1): evaluation, derivatives to second order,
//! unit normals, and the local basis used by the Kalman filter's measurement row (eq. 4).
//!
//! Control points are stored with the u index fastest, `ctrl[i + nu * j]`, which is the
//! paper's column-stacking `vec` of the control-point matrix `(P_{i,j})_d`.

use std::fmt;

use super::basis::{AxisBasis, BasisDers, MAX_ORDER};
use super::knots::{self, KnotError};
use crate::geom::{cross, norm, Vec3};

/// `match degree { 1 => body with P = 1, ..., _ => body with P = 5 }`: the degree as a const
/// generic for the monomorphised evaluation paths (`$body` names it `P`).
macro_rules! by_degree {
    ($degree:expr, $($body:tt)+) => {
        match $degree {
            1 => { const P: usize = 1; $($body)+ }
            2 => { const P: usize = 2; $($body)+ }
            3 => { const P: usize = 3; $($body)+ }
            4 => { const P: usize = 4; $($body)+ }
            _ => { const P: usize = 5; $($body)+ }
        }
    };
}

/// What is wrong with a surface or with a query on it.
#[derive(Debug, Clone, PartialEq)]
pub enum SurfaceError {
    /// The u or v knot vector is invalid.
    Knots { direction: char, source: KnotError },
    /// `nu * nv` does not match the number of control points given.
    ControlPointCount { nu: usize, nv: usize, len: usize },
    /// A control point coordinate is NaN or infinite.
    NonFiniteControlPoint { i: usize, j: usize, value: f64 },
    /// A parameter lies outside the surface's domain.
    OutsideDomain { direction: char, value: f64, start: f64, end: f64 },
    /// A query coordinate is NaN or infinite.
    NonFiniteQuery { index: usize, value: f64 },
}

impl fmt::Display for SurfaceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Knots { direction, source } => write!(f, "knots_{direction}: {source}"),
            Self::ControlPointCount { nu, nv, len } => {
                write!(f, "control points: expected nu * nv = {nu} * {nv} = {} points, got {len}", nu * nv)
            }
            Self::NonFiniteControlPoint { i, j, value } => {
                write!(f, "control point ({i}, {j}) has a non-finite coordinate ({value})")
            }
            Self::OutsideDomain { direction, value, start, end } => {
                write!(f, "{direction} = {value} is outside the surface domain [{start}, {end}]")
            }
            Self::NonFiniteQuery { index, value } => {
                write!(f, "query {index} has a non-finite coordinate ({value})")
            }
        }
    }
}

impl std::error::Error for SurfaceError {}

/// Surface point and partial derivatives at one (u, v).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SurfaceDerivs {
    pub s: Vec3,
    pub su: Vec3,
    pub sv: Vec3,
    pub suu: Vec3,
    pub suv: Vec3,
    pub svv: Vec3,
}

/// The (degree + 1)^2 non-zero basis products at one (u, v): the row `C_i` of paper eq. 6.
///
/// Control point `(span_u - degree + a, span_v - degree + b)` has weight `bu[a] * bv[b]`.
#[derive(Debug, Clone, Copy)]
pub struct LocalBasis {
    pub span_u: usize,
    pub span_v: usize,
    pub bu: [f64; MAX_ORDER],
    pub bv: [f64; MAX_ORDER],
}

/// A tensor-product B-spline surface S(u, v) = sum_i sum_j N_i(u) N_j(v) P_ij (paper eq. 1).
#[derive(Debug, Clone, PartialEq)]
pub struct SplineSurface {
    degree: usize,
    knots_u: Vec<f64>,
    knots_v: Vec<f64>,
    nu: usize,
    nv: usize,
    ctrl: Vec<Vec3>,
    /// `ctrl` padded to four lanes (x, y, z, 0), so the evaluation's sums over control
    /// points run the three coordinates side by side in SIMD lanes.
    ctrl4: Vec<[f64; 4]>,
    basis_u: AxisBasis,
    basis_v: AxisBasis,
}

impl SplineSurface {
    /// Build a surface from knot vectors and `nu * nv` control points (u index fastest).
    pub fn new(
        degree: usize,
        knots_u: Vec<f64>,
        knots_v: Vec<f64>,
        nu: usize,
        nv: usize,
        ctrl: Vec<Vec3>,
    ) -> Result<Self, SurfaceError> {
        knots::validate(&knots_u, nu, degree).map_err(|source| SurfaceError::Knots { direction: 'u', source })?;
        knots::validate(&knots_v, nv, degree).map_err(|source| SurfaceError::Knots { direction: 'v', source })?;
        if ctrl.len() != nu * nv {
            return Err(SurfaceError::ControlPointCount { nu, nv, len: ctrl.len() });
        }
        check_finite_ctrl(&ctrl, nu)?;
        let basis_u = AxisBasis::new(&knots_u, degree, nu);
        let basis_v = AxisBasis::new(&knots_v, degree, nv);
        let ctrl4 = ctrl.iter().map(pad4).collect();
        Ok(Self { degree, knots_u, knots_v, nu, nv, ctrl, ctrl4, basis_u, basis_v })
    }

    /// Clamped uniform knots on [0, 1] in both directions.
    pub fn clamped_uniform(degree: usize, nu: usize, nv: usize, ctrl: Vec<Vec3>) -> Result<Self, SurfaceError> {
        let ku = knots::clamped_uniform(nu, degree).map_err(|source| SurfaceError::Knots { direction: 'u', source })?;
        let kv = knots::clamped_uniform(nv, degree).map_err(|source| SurfaceError::Knots { direction: 'v', source })?;
        Self::new(degree, ku, kv, nu, nv, ctrl)
    }

    pub fn degree(&self) -> usize {
        self.degree
    }
    pub fn knots_u(&self) -> &[f64] {
        &self.knots_u
    }
    pub fn knots_v(&self) -> &[f64] {
        &self.knots_v
    }
    pub fn nu(&self) -> usize {
        self.nu
    }
    pub fn nv(&self) -> usize {
        self.nv
    }
    /// Control points, `ctrl[i + nu * j]`, metres.
    pub fn control_points(&self) -> &[Vec3] {
        &self.ctrl
    }

    /// Replace all control points (same count), e.g. after a filter update.
    pub fn set_control_points(&mut self, ctrl: &[Vec3]) -> Result<(), SurfaceError> {
        if ctrl.len() != self.ctrl.len() {
            return Err(SurfaceError::ControlPointCount { nu: self.nu, nv: self.nv, len: ctrl.len() });
        }
        check_finite_ctrl(ctrl, self.nu)?;
        self.ctrl.copy_from_slice(ctrl);
        for (c4, c) in self.ctrl4.iter_mut().zip(ctrl) {
            *c4 = pad4(c);
        }
        Ok(())
    }

    /// Parameter domain in u: [t_p, t_{nu}].
    pub fn domain_u(&self) -> (f64, f64) {
        (self.knots_u[self.degree], self.knots_u[self.nu])
    }
    /// Parameter domain in v.
    pub fn domain_v(&self) -> (f64, f64) {
        (self.knots_v[self.degree], self.knots_v[self.nv])
    }

    /// Error unless (u, v) is finite and inside the domain.
    pub fn check_uv(&self, index: usize, u: f64, v: f64) -> Result<(), SurfaceError> {
        for (direction, value, (start, end)) in [('u', u, self.domain_u()), ('v', v, self.domain_v())] {
            if !value.is_finite() {
                return Err(SurfaceError::NonFiniteQuery { index, value });
            }
            if value < start || value > end {
                return Err(SurfaceError::OutsideDomain { direction, value, start, end });
            }
        }
        Ok(())
    }

    /// Clamp (u, v) into the domain.
    #[inline(always)]
    pub fn clamp_uv(&self, u: f64, v: f64) -> (f64, f64) {
        let (u0, u1) = self.domain_u();
        let (v0, v1) = self.domain_v();
        (u.clamp(u0, u1), v.clamp(v0, v1))
    }

    /// Basis values and derivatives in both directions at (u, v) (clamped to the domain).
    #[inline]
    fn bases(&self, u: f64, v: f64, n_der: usize) -> (usize, usize, BasisDers, BasisDers) {
        let (u, v) = self.clamp_uv(u, v);
        let mut du = [[0.0; MAX_ORDER]; 3];
        let mut dv = [[0.0; MAX_ORDER]; 3];
        let su = self.basis_u.eval(u, n_der, &mut du);
        let sv = self.basis_v.eval(v, n_der, &mut dv);
        (su, sv, du, dv)
    }

    /// The non-zero basis products at (u, v): the filter's measurement row (paper eq. 4).
    #[inline]
    pub fn local_basis(&self, u: f64, v: f64) -> LocalBasis {
        let (span_u, span_v, du, dv) = self.bases(u, v, 0);
        LocalBasis { span_u, span_v, bu: du[0], bv: dv[0] }
    }

    /// Basis products and their first derivatives at (u, v): (basis, d/du basis, d/dv
    /// basis), for linearising the normal with respect to the local control points.
    #[inline]
    pub fn local_basis_d1(&self, u: f64, v: f64) -> (LocalBasis, [f64; MAX_ORDER], [f64; MAX_ORDER]) {
        let (span_u, span_v, du, dv) = self.bases(u, v, 1);
        (LocalBasis { span_u, span_v, bu: du[0], bv: dv[0] }, du[1], dv[1])
    }

    /// Surface point S(u, v), metres. (u, v) is clamped to the domain.
    #[inline]
    pub fn point(&self, u: f64, v: f64) -> Vec3 {
        #[cfg(target_arch = "x86_64")]
        if simd::avx2() {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { self.point_avx2(u, v) };
        }
        self.point_any(u, v)
    }

    /// [`Self::point`] compiled for AVX2: the same operations in the same order (Rust
    /// never fuses a multiply and an add), in wider lanes.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn point_avx2(&self, u: f64, v: f64) -> Vec3 {
        by_degree!(self.degree, simd::point::<P>(self, u, v))
    }

    #[inline(always)]
    fn point_any(&self, u: f64, v: f64) -> Vec3 {
        by_degree!(self.degree, self.point_p::<P>(u, v))
    }

    /// For each v-row b: acc = sum_a N_a(u) P_ab (a in order), then S += N_b(v) acc (b in
    /// order); the three coordinates are lanes of one 4-lane sum.
    #[inline(always)]
    fn point_p<const P: usize>(&self, u: f64, v: f64) -> Vec3 {
        let (u, v) = self.clamp_uv(u, v);
        let mut du = [[0.0; MAX_ORDER]; 3];
        let mut dv = [[0.0; MAX_ORDER]; 3];
        let su = self.basis_u.eval_p::<P>(u, 0, &mut du);
        let sv = self.basis_v.eval_p::<P>(v, 0, &mut dv);
        let mut out = [0.0; 4];
        for b in 0..=P {
            let row = (sv - P + b) * self.nu + su - P;
            let cps = &self.ctrl4[row..row + P + 1];
            let mut acc = [0.0; 4];
            for a in 0..=P {
                madd(&mut acc, du[0][a], &cps[a]);
            }
            madd(&mut out, dv[0][b], &acc);
        }
        [out[0], out[1], out[2]]
    }

    /// S and its partial derivatives up to second order at (u, v) (clamped to the domain).
    #[inline]
    pub fn derivs(&self, u: f64, v: f64) -> SurfaceDerivs {
        #[cfg(target_arch = "x86_64")]
        if simd::avx2() {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { self.derivs_avx2(u, v) };
        }
        self.derivs_any(u, v)
    }

    /// [`Self::derivs`] compiled for AVX2 (same operations, same order, wider lanes).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn derivs_avx2(&self, u: f64, v: f64) -> SurfaceDerivs {
        by_degree!(self.degree, simd::derivs::<P>(self, u, v))
    }

    #[inline(always)]
    fn derivs_any(&self, u: f64, v: f64) -> SurfaceDerivs {
        by_degree!(self.degree, self.derivs_p::<P>(u, v))
    }

    /// The (p+1) x (p+1) block of control points is read once: for each v-row b,
    /// t[k] = sum_a N_a^(k)(u) P_ab (k = 0..2, a in order), then each derivative
    /// += N_b^(l)(v) t[k] (b in order). Coordinates are lanes of 4-lane sums.
    #[inline(always)]
    fn derivs_p<const P: usize>(&self, u: f64, v: f64) -> SurfaceDerivs {
        let (u, v) = self.clamp_uv(u, v);
        let mut du = [[0.0; MAX_ORDER]; 3];
        let mut dv = [[0.0; MAX_ORDER]; 3];
        let su = self.basis_u.eval_p::<P>(u, 2, &mut du);
        let sv = self.basis_v.eval_p::<P>(v, 2, &mut dv);
        // s, su, suu, sv, suv, svv
        let mut out = [[0.0f64; 4]; 6];
        for b in 0..=P {
            let row = (sv - P + b) * self.nu + su - P;
            let cps = &self.ctrl4[row..row + P + 1];
            let mut t = [[0.0f64; 4]; 3];
            for a in 0..=P {
                let c = &cps[a];
                for (k, tk) in t.iter_mut().enumerate() {
                    madd(tk, du[k][a], c);
                }
            }
            let (n0, n1, n2) = (dv[0][b], dv[1][b], dv[2][b]);
            madd(&mut out[0], n0, &t[0]);
            madd(&mut out[1], n0, &t[1]);
            madd(&mut out[2], n0, &t[2]);
            madd(&mut out[3], n1, &t[0]);
            madd(&mut out[4], n1, &t[1]);
            madd(&mut out[5], n2, &t[0]);
        }
        let v3 = |x: &[f64; 4]| [x[0], x[1], x[2]];
        SurfaceDerivs {
            s: v3(&out[0]),
            su: v3(&out[1]),
            suu: v3(&out[2]),
            sv: v3(&out[3]),
            suv: v3(&out[4]),
            svv: v3(&out[5]),
        }
    }

    /// [`Self::derivs`] (and [`normal_from`]) at every (u, v) of a batch, written straight
    /// into caller-owned buffers: `out` receives S, Su, Sv, Suu, Suv, Svv, each as 3 values
    /// per point (the C-order layout of an (n, 3) array), `normals` (if given) the upward
    /// unit normals, NaN where degenerate. Every buffer needs at least `3 * uv.len()`
    /// values. The values are bit-identical to the per-point calls; the batch only saves the
    /// per-point call and copies (the evaluation loop is compiled with AVX2 where the CPU
    /// has it).
    pub fn derivs_batch(&self, uv: &[[f64; 2]], out: [&mut [f64]; 6], normals: Option<&mut [f64]>) {
        #[cfg(target_arch = "x86_64")]
        if simd::avx2() {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { self.derivs_batch_avx2(uv, out, normals) };
        }
        derivs_loop(uv, out, normals, |u, v| self.derivs_any(u, v));
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn derivs_batch_avx2(&self, uv: &[[f64; 2]], out: [&mut [f64]; 6], normals: Option<&mut [f64]>) {
        by_degree!(self.degree, derivs_loop(uv, out, normals, |u, v| simd::derivs::<P>(self, u, v)))
    }

    /// Unit normal Su x Sv / |Su x Sv| (paper eq. 14), flipped so its up component is >= 0.
    /// `None` where the surface is degenerate (Su parallel to Sv).
    #[inline]
    pub fn normal_up(&self, u: f64, v: f64) -> Option<Vec3> {
        let d = self.derivs(u, v);
        normal_from(&d)
    }
}

/// Unit upward normal from precomputed derivatives; `None` if Su x Sv vanishes.
#[inline]
pub fn normal_from(d: &SurfaceDerivs) -> Option<Vec3> {
    let n = cross(&d.su, &d.sv);
    let len = norm(&n);
    if !(len > 1e-300 && len.is_finite()) {
        return None;
    }
    let sign = if n[2] < 0.0 { -1.0 } else { 1.0 };
    Some([sign * n[0] / len, sign * n[1] / len, sign * n[2] / len])
}

/// The loop of [`SplineSurface::derivs_batch`] around one evaluation function.
#[inline(always)]
fn derivs_loop(
    uv: &[[f64; 2]],
    out: [&mut [f64]; 6],
    normals: Option<&mut [f64]>,
    eval: impl Fn(f64, f64) -> SurfaceDerivs,
) {
    let m3 = 3 * uv.len();
    let [o0, o1, o2, o3, o4, o5] = out.map(|o| &mut o[..m3]);
    let mut normals = normals.map(|n| &mut n[..m3]);
    for (i, &[u, v]) in uv.iter().enumerate() {
        let d = eval(u, v);
        let r = 3 * i..3 * i + 3;
        o0[r.clone()].copy_from_slice(&d.s);
        o1[r.clone()].copy_from_slice(&d.su);
        o2[r.clone()].copy_from_slice(&d.sv);
        o3[r.clone()].copy_from_slice(&d.suu);
        o4[r.clone()].copy_from_slice(&d.suv);
        o5[r.clone()].copy_from_slice(&d.svv);
        if let Some(n) = normals.as_deref_mut() {
            n[r].copy_from_slice(&normal_from(&d).unwrap_or([f64::NAN; 3]));
        }
    }
}

/// `acc += w * x`, lane by lane.
#[inline(always)]
fn madd(acc: &mut [f64; 4], w: f64, x: &[f64; 4]) {
    for d in 0..4 {
        acc[d] += w * x[d];
    }
}

#[inline]
fn pad4(c: &Vec3) -> [f64; 4] {
    [c[0], c[1], c[2], 0.0]
}

/// The evaluation's AVX2 kernels: the three coordinates of a control point are the lanes
/// of one 4-lane vector (the fourth lane is zero padding), and for p <= 3 the basis's
/// Horner recurrences run one function per lane. Each lane performs the multiplies and
/// adds of [`SplineSurface::point_p`] / [`SplineSurface::derivs_p`] in the same order (no
/// fused multiply-add), so the results are bit-identical to the portable code.
#[cfg(target_arch = "x86_64")]
mod simd {
    use std::arch::x86_64::*;

    use super::{SplineSurface, SurfaceDerivs, MAX_ORDER};
    use crate::geom::Vec3;
    use crate::spline::basis::{AxisBasis, BasisDers};

    /// Whether the CPU supports AVX2 (cached by the standard library after the first call).
    #[inline]
    pub fn avx2() -> bool {
        std::arch::is_x86_feature_detected!("avx2")
    }

    #[target_feature(enable = "avx2")]
    #[inline]
    fn basis<const P: usize>(axis: &AxisBasis, t: f64, n_der: usize, out: &mut BasisDers) -> usize {
        match P {
            // SAFETY: this function is only compiled for, and called on, AVX2 CPUs.
            1 => unsafe { axis.eval_p_avx2::<1>(t, n_der, out) },
            2 => unsafe { axis.eval_p_avx2::<2>(t, n_der, out) },
            3 => unsafe { axis.eval_p_avx2::<3>(t, n_der, out) },
            _ => axis.eval_p::<P>(t, n_der, out),
        }
    }

    /// acc + w * x (multiply, then add).
    #[target_feature(enable = "avx2")]
    #[inline]
    fn madd(acc: __m256d, w: f64, x: __m256d) -> __m256d {
        _mm256_add_pd(acc, _mm256_mul_pd(_mm256_set1_pd(w), x))
    }

    #[target_feature(enable = "avx2")]
    #[inline]
    fn load(c: &[f64; 4]) -> __m256d {
        // SAFETY: `c` holds four f64.
        unsafe { _mm256_loadu_pd(c.as_ptr()) }
    }

    #[target_feature(enable = "avx2")]
    #[inline]
    fn xyz(v: __m256d) -> Vec3 {
        let mut a = [0.0f64; 4];
        // SAFETY: `a` holds four f64.
        unsafe { _mm256_storeu_pd(a.as_mut_ptr(), v) };
        [a[0], a[1], a[2]]
    }

    #[target_feature(enable = "avx2")]
    pub fn point<const P: usize>(s: &SplineSurface, u: f64, v: f64) -> Vec3 {
        let (u, v) = s.clamp_uv(u, v);
        let mut du = [[0.0; MAX_ORDER]; 3];
        let mut dv = [[0.0; MAX_ORDER]; 3];
        let su = basis::<P>(&s.basis_u, u, 0, &mut du);
        let sv = basis::<P>(&s.basis_v, v, 0, &mut dv);
        let mut out = _mm256_setzero_pd();
        for b in 0..=P {
            let row = (sv - P + b) * s.nu + su - P;
            let cps = &s.ctrl4[row..row + P + 1];
            let mut acc = _mm256_setzero_pd();
            for a in 0..=P {
                acc = madd(acc, du[0][a], load(&cps[a]));
            }
            out = madd(out, dv[0][b], acc);
        }
        xyz(out)
    }

    #[target_feature(enable = "avx2")]
    #[inline]
    pub fn derivs<const P: usize>(s: &SplineSurface, u: f64, v: f64) -> SurfaceDerivs {
        let (u, v) = s.clamp_uv(u, v);
        let mut du = [[0.0; MAX_ORDER]; 3];
        let mut dv = [[0.0; MAX_ORDER]; 3];
        let su = basis::<P>(&s.basis_u, u, 2, &mut du);
        let sv = basis::<P>(&s.basis_v, v, 2, &mut dv);
        let z = _mm256_setzero_pd();
        let (mut s0, mut s_u, mut s_uu, mut s_v, mut s_uv, mut s_vv) = (z, z, z, z, z, z);
        for b in 0..=P {
            let row = (sv - P + b) * s.nu + su - P;
            let cps = &s.ctrl4[row..row + P + 1];
            let (mut t0, mut t1, mut t2) = (z, z, z);
            for a in 0..=P {
                let c = load(&cps[a]);
                t0 = madd(t0, du[0][a], c);
                t1 = madd(t1, du[1][a], c);
                t2 = madd(t2, du[2][a], c);
            }
            let (n0, n1, n2) = (dv[0][b], dv[1][b], dv[2][b]);
            s0 = madd(s0, n0, t0);
            s_u = madd(s_u, n0, t1);
            s_uu = madd(s_uu, n0, t2);
            s_v = madd(s_v, n1, t0);
            s_uv = madd(s_uv, n1, t1);
            s_vv = madd(s_vv, n2, t0);
        }
        SurfaceDerivs { s: xyz(s0), su: xyz(s_u), sv: xyz(s_v), suu: xyz(s_uu), suv: xyz(s_uv), svv: xyz(s_vv) }
    }
}

fn check_finite_ctrl(ctrl: &[Vec3], nu: usize) -> Result<(), SurfaceError> {
    for (k, c) in ctrl.iter().enumerate() {
        if let Some(&value) = c.iter().find(|x| !x.is_finite()) {
            return Err(SurfaceError::NonFiniteControlPoint { i: k % nu, j: k / nu, value });
        }
    }
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A height field z = f(x, y) on [0, w] x [0, h] with control points at the Greville
    /// abscissae (so x, y are affine in u, v).
    pub(crate) fn height_field(nu: usize, nv: usize, w: f64, h: f64, z: impl Fn(f64, f64) -> f64) -> SplineSurface {
        let ku = knots::clamped_uniform(nu, 3).unwrap();
        let kv = knots::clamped_uniform(nv, 3).unwrap();
        let (gu, gv) = (knots::greville(&ku, 3), knots::greville(&kv, 3));
        let mut ctrl = Vec::new();
        for &v in &gv {
            for &u in &gu {
                ctrl.push([u * w, v * h, z(u * w, v * h)]);
            }
        }
        SplineSurface::new(3, ku, kv, nu, nv, ctrl).unwrap()
    }

    #[test]
    fn greville_control_points_reproduce_a_plane_exactly() {
        let s = height_field(7, 5, 100.0, 50.0, |x, y| 0.2 * x - 0.1 * y + 3.0);
        for &(u, v) in &[(0.0, 0.0), (0.3, 0.7), (1.0, 1.0), (0.55, 0.01)] {
            let p = s.point(u, v);
            assert!((p[0] - 100.0 * u).abs() < 1e-12);
            assert!((p[1] - 50.0 * v).abs() < 1e-12);
            assert!((p[2] - (0.2 * p[0] - 0.1 * p[1] + 3.0)).abs() < 1e-12);
            let n = s.normal_up(u, v).unwrap();
            let want = [-0.2, 0.1, 1.0];
            let l = norm(&want);
            for d in 0..3 {
                assert!((n[d] - want[d] / l).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let s = height_field(8, 6, 80.0, 60.0, |x, y| (x / 9.0).sin() * 4.0 + (y / 7.0).cos() * 3.0);
        let h = 1e-5;
        for &(u, v) in &[(0.21, 0.37), (0.5, 0.5), (0.83, 0.12)] {
            let d = s.derivs(u, v);
            let du = s.derivs(u + h, v);
            let dm = s.derivs(u - h, v);
            let dvp = s.derivs(u, v + h);
            let dvm = s.derivs(u, v - h);
            for k in 0..3 {
                assert!(((du.s[k] - dm.s[k]) / (2.0 * h) - d.su[k]).abs() < 1e-4);
                assert!(((dvp.s[k] - dvm.s[k]) / (2.0 * h) - d.sv[k]).abs() < 1e-4);
                assert!(((du.su[k] - dm.su[k]) / (2.0 * h) - d.suu[k]).abs() < 1e-3);
                assert!(((dvp.su[k] - dvm.su[k]) / (2.0 * h) - d.suv[k]).abs() < 1e-3);
                assert!(((dvp.sv[k] - dvm.sv[k]) / (2.0 * h) - d.svv[k]).abs() < 1e-3);
            }
        }
    }

    /// Surface point and derivatives as scalar sums over the stored 3-vectors, coordinate by
    /// coordinate (the evaluation before the 4-lane layout): the SIMD and portable paths
    /// must give these bits.
    fn scalar_derivs(s: &SplineSurface, u: f64, v: f64) -> (Vec3, SurfaceDerivs) {
        let p = s.degree;
        let (u, v) = s.clamp_uv(u, v);
        let mut du = [[0.0; MAX_ORDER]; 3];
        let mut dv = [[0.0; MAX_ORDER]; 3];
        let su = s.basis_u.eval(u, 2, &mut du);
        let sv = s.basis_v.eval(v, 2, &mut dv);
        let mut pt = [0.0; 3];
        let mut out = SurfaceDerivs::default();
        for b in 0..=p {
            let row = (sv - p + b) * s.nu + su - p;
            let cps = &s.ctrl[row..row + p + 1];
            let mut acc = [0.0; 3];
            let mut t = [[0.0f64; 3]; 3];
            for a in 0..=p {
                let c = &cps[a];
                for d in 0..3 {
                    acc[d] += du[0][a] * c[d];
                }
                for (k, tk) in t.iter_mut().enumerate() {
                    let w = du[k][a];
                    tk[0] += w * c[0];
                    tk[1] += w * c[1];
                    tk[2] += w * c[2];
                }
            }
            for d in 0..3 {
                pt[d] += dv[0][b] * acc[d];
            }
            let (n0, n1, n2) = (dv[0][b], dv[1][b], dv[2][b]);
            for d in 0..3 {
                out.s[d] += n0 * t[0][d];
                out.su[d] += n0 * t[1][d];
                out.suu[d] += n0 * t[2][d];
                out.sv[d] += n1 * t[0][d];
                out.suv[d] += n1 * t[1][d];
                out.svv[d] += n2 * t[0][d];
            }
        }
        (pt, out)
    }

    #[test]
    fn simd_evaluation_equals_scalar_sums_bit_for_bit() {
        let mut seed = 5u64;
        let mut rnd = move || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for degree in 1..=5 {
            for uniform in [true, false] {
                let (nu, nv) = (degree + 7, degree + 5);
                let mut ku = knots::clamped_uniform(nu, degree).unwrap();
                let kv = knots::clamped_uniform(nv, degree).unwrap();
                if !uniform {
                    if degree > 1 {
                        ku[degree + 2] = ku[degree + 1];
                    }
                    ku[degree + 3] += 0.2 * (ku[degree + 4] - ku[degree + 3]);
                }
                let ctrl: Vec<Vec3> =
                    (0..nu * nv).map(|k| [k as f64 + rnd(), 3.0 * rnd() - 1.0, 4e5 * rnd() - 1e3 * k as f64]).collect();
                let mut s = SplineSurface::new(degree, ku, kv, nu, nv, ctrl.clone()).unwrap();
                // Control points replaced later (the filter's path) keep the padded copy in step.
                let moved: Vec<Vec3> = ctrl.iter().map(|c| [c[0] - 0.5, -c[1], 1.5 * c[2]]).collect();
                for round in 0..2 {
                    if round == 1 {
                        s.set_control_points(&moved).unwrap();
                    }
                    let mut uvs: Vec<(f64, f64)> = (0..400).map(|_| (rnd(), rnd())).collect();
                    uvs.extend([(0.0, 0.0), (1.0, 1.0), (0.0, 1.0), (1.0, 0.37), (-0.5, 2.0)]);
                    for (u, v) in uvs {
                        let (pt, want) = scalar_derivs(&s, u, v);
                        let b3 = |x: &Vec3| x.map(f64::to_bits);
                        let b = |d: &SurfaceDerivs| [d.s, d.su, d.sv, d.suu, d.suv, d.svv].map(|x| b3(&x));
                        assert_eq!(b(&s.derivs(u, v)), b(&want), "p={degree} ({u}, {v})");
                        assert_eq!(b(&s.derivs_any(u, v)), b(&want), "portable p={degree} ({u}, {v})");
                        assert_eq!(b3(&s.point(u, v)), b3(&pt), "point p={degree} ({u}, {v})");
                        assert_eq!(b3(&s.point_any(u, v)), b3(&pt), "portable point p={degree}");
                    }
                }
            }
        }
    }

    #[test]
    fn batch_derivatives_equal_the_per_point_calls_bit_for_bit() {
        for degree in [1, 3, 5] {
            let n = degree + 6;
            let ku = knots::clamped_uniform(n, degree).unwrap();
            let ctrl: Vec<Vec3> =
                (0..n * n).map(|k| [(k % n) as f64, (k / n) as f64, ((k * 7919) % 13) as f64 - 6.0]).collect();
            // A flat patch (zero control points) has a degenerate normal: NaN in the batch.
            let mut flat = ctrl.clone();
            flat.iter_mut().for_each(|c| *c = [0.0; 3]);
            for cps in [ctrl, flat] {
                let s = SplineSurface::new(degree, ku.clone(), ku.clone(), n, n, cps).unwrap();
                let uv: Vec<[f64; 2]> =
                    (0..257).map(|i| [(i as f64 * 0.618034) % 1.0, (i as f64 * 0.414214) % 1.0]).collect();
                let m3 = 3 * uv.len();
                let mut bufs: Vec<Vec<f64>> = vec![vec![0.0; m3]; 7];
                {
                    let (outs, nrm) = bufs.split_at_mut(6);
                    let mut it = outs.iter_mut();
                    let out: [&mut [f64]; 6] = std::array::from_fn(|_| it.next().unwrap().as_mut_slice());
                    s.derivs_batch(&uv, out, Some(nrm[0].as_mut_slice()));
                }
                let mut portable: Vec<Vec<f64>> = vec![vec![0.0; m3]; 6];
                {
                    let mut it = portable.iter_mut();
                    let out: [&mut [f64]; 6] = std::array::from_fn(|_| it.next().unwrap().as_mut_slice());
                    derivs_loop(&uv, out, None, |u, v| s.derivs_any(u, v));
                }
                for (i, &[u, v]) in uv.iter().enumerate() {
                    let d = s.derivs(u, v);
                    let nrm = normal_from(&d).unwrap_or([f64::NAN; 3]);
                    for (k, x) in [d.s, d.su, d.sv, d.suu, d.suv, d.svv, nrm].iter().enumerate() {
                        for c in 0..3 {
                            assert_eq!(bufs[k][3 * i + c].to_bits(), x[c].to_bits(), "p={degree} i={i} k={k}");
                            if k < 6 {
                                assert_eq!(portable[k][3 * i + c].to_bits(), x[c].to_bits());
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn bad_input_is_named() {
        let ctrl = vec![[0.0; 3]; 15];
        assert!(matches!(
            SplineSurface::clamped_uniform(3, 4, 4, ctrl.clone()),
            Err(SurfaceError::ControlPointCount { nu: 4, nv: 4, len: 15 })
        ));
        let mut ctrl = vec![[0.0; 3]; 16];
        ctrl[5][2] = f64::NAN;
        assert!(matches!(
            SplineSurface::clamped_uniform(3, 4, 4, ctrl),
            Err(SurfaceError::NonFiniteControlPoint { i: 1, j: 1, .. })
        ));
        let s = height_field(4, 4, 1.0, 1.0, |_, _| 0.0);
        assert!(matches!(s.check_uv(0, 1.5, 0.0), Err(SurfaceError::OutsideDomain { direction: 'u', .. })));
    }
}
