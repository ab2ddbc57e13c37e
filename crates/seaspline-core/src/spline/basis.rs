//! B-spline basis functions and their derivatives (NURBS Book A2.1 and A2.3).
//!
//! Everything works on fixed-size stack arrays sized by [`MAX_DEGREE`], so evaluating a
//! basis allocates nothing.

use super::knots::MAX_DEGREE;

/// Order (degree + 1) bound for the fixed-size arrays.
pub const MAX_ORDER: usize = MAX_DEGREE + 1;

/// `ders[k][j]`: k-th derivative (k = 0, 1, 2) of basis function `span - degree + j`.
pub type BasisDers = [[f64; MAX_ORDER]; 3];

/// Index of the knot span containing `u` (NURBS Book A2.1): `knots[s] <= u < knots[s+1]`,
/// with the right end of the domain mapped to the last non-empty span. `u` outside the
/// domain is clamped.
#[inline]
pub fn find_span(knots: &[f64], degree: usize, n_ctrl: usize, u: f64) -> usize {
    let n = n_ctrl - 1;
    if u >= knots[n + 1] {
        // Last span with knots[s] < knots[s+1].
        let mut s = n;
        while s > degree && knots[s] >= knots[n + 1] {
            s -= 1;
        }
        return s;
    }
    if u <= knots[degree] {
        let mut s = degree;
        while s < n && knots[s + 1] <= knots[degree] {
            s += 1;
        }
        return s;
    }
    // Binary search over [degree, n + 1).
    let (mut low, mut high) = (degree, n + 1);
    while high - low > 1 {
        let mid = (low + high) / 2;
        if u < knots[mid] {
            high = mid;
        } else {
            low = mid;
        }
    }
    low
}

/// Non-zero basis functions and derivatives up to `n_der` at `u` in `span` (NURBS Book
/// A2.3); `n_der` is capped at `degree` and at `ders.len() - 1` (higher rows are zeroed).
#[inline]
pub fn basis_ders(knots: &[f64], degree: usize, span: usize, u: f64, n_der: usize, ders: &mut [[f64; MAX_ORDER]]) {
    let p = degree;
    let mut ndu = [[0.0f64; MAX_ORDER]; MAX_ORDER];
    let mut left = [0.0f64; MAX_ORDER];
    let mut right = [0.0f64; MAX_ORDER];
    ndu[0][0] = 1.0;
    for j in 1..=p {
        left[j] = u - knots[span + 1 - j];
        right[j] = knots[span + j] - u;
        let mut saved = 0.0;
        for r in 0..j {
            // Lower triangle holds knot differences, upper triangle the basis values.
            ndu[j][r] = right[r + 1] + left[j - r];
            let temp = ndu[r][j - 1] / ndu[j][r];
            ndu[r][j] = saved + right[r + 1] * temp;
            saved = left[j - r] * temp;
        }
        ndu[j][j] = saved;
    }
    for j in 0..=p {
        ders[0][j] = ndu[j][p];
    }
    let n_der = n_der.min(p).min(ders.len() - 1);
    if n_der == 0 {
        return;
    }
    let mut a = [[0.0f64; MAX_ORDER]; 2];
    for r in 0..=p {
        let (mut s1, mut s2) = (0usize, 1usize);
        a[0][0] = 1.0;
        for k in 1..=n_der {
            let mut d = 0.0;
            let rk = r as isize - k as isize;
            let pk = p - k;
            if r >= k {
                a[s2][0] = a[s1][0] / ndu[pk + 1][rk as usize];
                d = a[s2][0] * ndu[rk as usize][pk];
            }
            let j1 = if rk >= -1 { 1 } else { (-rk) as usize };
            let j2 = if (r as isize - 1) <= pk as isize { k - 1 } else { p - r };
            for j in j1..=j2 {
                let idx = (rk + j as isize) as usize;
                a[s2][j] = (a[s1][j] - a[s1][j - 1]) / ndu[pk + 1][idx];
                d += a[s2][j] * ndu[idx][pk];
            }
            if r <= pk {
                a[s2][k] = -a[s1][k - 1] / ndu[pk + 1][r];
                d += a[s2][k] * ndu[r][pk];
            }
            ders[k][r] = d;
            std::mem::swap(&mut s1, &mut s2);
        }
    }
    let mut factor = p as f64;
    for k in 1..=n_der {
        for value in ders[k].iter_mut().take(p + 1) {
            *value *= factor;
        }
        factor *= (p - k) as f64;
    }
    // Derivatives beyond the degree are zero.
    for row in ders.iter_mut().skip(n_der + 1) {
        row.iter_mut().take(p + 1).for_each(|x| *x = 0.0);
    }
}

/// The basis of one parameter direction, precomputed for fast evaluation.
///
/// On each knot span every non-zero basis function is a polynomial of degree p; its
/// coefficients in the local variable x = (u - t_s) / h_s in [0, 1] are the scaled Taylor
/// coefficients N^(k)(t_s) h_s^k / k! from A2.3. Evaluation is then (p + 1) Horner
/// recurrences with no division, and uniform knots find their span without a search.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisBasis {
    degree: usize,
    n_ctrl: usize,
    knots: Vec<f64>,
    /// Per span index s - degree: left knot, 1 / width, coefficients [power][function]
    /// (the p + 1 functions of one power side by side, so the Horner recurrences of all
    /// functions run in SIMD lanes).
    t0: Vec<f64>,
    inv_h: Vec<f64>,
    coef: Vec<[[f64; MAX_ORDER]; MAX_ORDER]>,
    /// For uniform interior knots: (domain start, spans per unit parameter).
    uniform: Option<(f64, f64)>,
}

impl AxisBasis {
    /// Precompute from a validated knot vector.
    pub fn new(knots: &[f64], degree: usize, n_ctrl: usize) -> Self {
        let p = degree;
        let n_spans = n_ctrl - p;
        let mut t0 = vec![0.0; n_spans];
        let mut inv_h = vec![0.0; n_spans];
        let mut coef = vec![[[0.0; MAX_ORDER]; MAX_ORDER]; n_spans];
        for k in 0..n_spans {
            let s = k + p;
            let (a, b) = (knots[s], knots[s + 1]);
            if b <= a {
                continue; // empty span: never returned by find_span
            }
            let h = b - a;
            let mut d = [[0.0; MAX_ORDER]; MAX_ORDER];
            basis_ders(knots, p, s, a, p, &mut d);
            let mut scale = 1.0; // h^k / k!
            for (order, row) in d.iter().enumerate().take(p + 1) {
                for j in 0..=p {
                    coef[k][order][j] = row[j] * scale;
                }
                scale *= h / (order + 1) as f64;
            }
            t0[k] = a;
            inv_h[k] = 1.0 / h;
        }
        let (start, end) = (knots[p], knots[n_ctrl]);
        let width = (end - start) / n_spans as f64;
        let is_uniform =
            (0..=n_spans).all(|k| (knots[p + k] - (start + k as f64 * width)).abs() <= 1e-14 * (end - start));
        let uniform = is_uniform.then(|| (start, n_spans as f64 / (end - start)));
        Self { degree, n_ctrl, knots: knots.to_vec(), t0, inv_h, coef, uniform }
    }

    /// Span index s with t_s <= u < t_{s+1} (u clamped to the domain).
    #[inline(always)]
    pub fn span(&self, u: f64) -> usize {
        if let Some((start, per)) = self.uniform {
            // A float-to-int cast truncates toward zero and saturates (NaN -> 0), so for the
            // clamped-at-zero value it is floor without the libm call baseline x86-64 makes.
            // Through i64 (one instruction on x86-64; usize has no direct conversion there):
            // the value is >= 0, and above i64::MAX both casts clamp to the last span below.
            let k = ((u - start) * per).max(0.0) as i64 as usize;
            return self.degree + k.min(self.n_ctrl - self.degree - 1);
        }
        self.search_span(u)
    }

    /// [`find_span`] for non-uniform knots (kept out of line so the uniform case inlines).
    #[inline(never)]
    fn search_span(&self, u: f64) -> usize {
        find_span(&self.knots, self.degree, self.n_ctrl, u)
    }

    /// Span of `u` and the non-zero basis values and derivatives up to `n_der` (<= 2):
    /// `out[k][j]` is the k-th derivative of N_{span - p + j} at u.
    #[inline]
    pub fn eval(&self, u: f64, n_der: usize, out: &mut BasisDers) -> usize {
        match self.degree {
            1 => self.eval_p::<1>(u, n_der, out),
            2 => self.eval_p::<2>(u, n_der, out),
            3 => self.eval_p::<3>(u, n_der, out),
            4 => self.eval_p::<4>(u, n_der, out),
            _ => self.eval_p::<5>(u, n_der, out),
        }
    }

    /// [`Self::eval`] for a compile-time degree (the loops unroll). Rows of `out` above
    /// `n_der` are zeroed.
    ///
    /// The Horner recurrences run over all p + 1 functions at once (lane j is function j),
    /// each lane with the same operations in the same order as a scalar recurrence.
    #[inline(always)]
    pub fn eval_p<const P: usize>(&self, u: f64, n_der: usize, out: &mut BasisDers) -> usize {
        let s = self.span(u);
        let k = s - P;
        let ih = self.inv_h[k];
        let x = (u - self.t0[k]) * ih;
        let c = &self.coef[k];
        let mut f0 = [0.0f64; MAX_ORDER];
        f0[..=P].copy_from_slice(&c[P][..=P]);
        if n_der == 0 {
            for m in (0..P).rev() {
                for j in 0..=P {
                    f0[j] = f0[j] * x + c[m][j];
                }
            }
            out[0][..=P].copy_from_slice(&f0[..=P]);
            out[1][..=P].fill(0.0);
            out[2][..=P].fill(0.0);
            return s;
        }
        // Value and its first two derivatives in x.
        let mut f1 = [0.0f64; MAX_ORDER];
        let mut f2 = [0.0f64; MAX_ORDER];
        for m in (0..P).rev() {
            for j in 0..=P {
                f2[j] = f2[j] * x + 2.0 * f1[j];
                f1[j] = f1[j] * x + f0[j];
                f0[j] = f0[j] * x + c[m][j];
            }
        }
        for j in 0..=P {
            out[0][j] = f0[j];
            out[1][j] = f1[j] * ih;
            out[2][j] = if n_der >= 2 { f2[j] * ih * ih } else { 0.0 };
        }
        s
    }

    /// [`Self::eval_p`] for P <= 3 with AVX2: the p + 1 functions are the lanes of one
    /// 4-lane vector (lanes above p carry zero coefficients). Every lane does exactly the
    /// scalar recurrence's multiplies and adds in the same order, so the result is
    /// bit-identical; rows of `out` above `n_der` are zeroed.
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[inline]
    pub unsafe fn eval_p_avx2<const P: usize>(&self, u: f64, n_der: usize, out: &mut BasisDers) -> usize {
        use std::arch::x86_64::*;
        const { assert!(P <= 3) };
        let s = self.span(u);
        let k = s - P;
        let ih = self.inv_h[k];
        let x = (u - self.t0[k]) * ih;
        let c = &self.coef[k];
        // SAFETY (all loads/stores): each row of `c` and `out` holds MAX_ORDER >= 4 values.
        let load = |m: usize| unsafe { _mm256_loadu_pd(c[m].as_ptr()) };
        let xv = _mm256_set1_pd(x);
        let mut f0 = load(P);
        if n_der == 0 {
            for m in (0..P).rev() {
                f0 = _mm256_add_pd(_mm256_mul_pd(f0, xv), load(m));
            }
            unsafe {
                _mm256_storeu_pd(out[0].as_mut_ptr(), f0);
                _mm256_storeu_pd(out[1].as_mut_ptr(), _mm256_setzero_pd());
                _mm256_storeu_pd(out[2].as_mut_ptr(), _mm256_setzero_pd());
            }
            return s;
        }
        let two = _mm256_set1_pd(2.0);
        let mut f1 = _mm256_setzero_pd();
        let mut f2 = _mm256_setzero_pd();
        for m in (0..P).rev() {
            f2 = _mm256_add_pd(_mm256_mul_pd(f2, xv), _mm256_mul_pd(two, f1));
            f1 = _mm256_add_pd(_mm256_mul_pd(f1, xv), f0);
            f0 = _mm256_add_pd(_mm256_mul_pd(f0, xv), load(m));
        }
        let ihv = _mm256_set1_pd(ih);
        let d2 = if n_der >= 2 { _mm256_mul_pd(_mm256_mul_pd(f2, ihv), ihv) } else { _mm256_setzero_pd() };
        unsafe {
            _mm256_storeu_pd(out[0].as_mut_ptr(), f0);
            _mm256_storeu_pd(out[1].as_mut_ptr(), _mm256_mul_pd(f1, ihv));
            _mm256_storeu_pd(out[2].as_mut_ptr(), d2);
        }
        s
    }

    pub fn degree(&self) -> usize {
        self.degree
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spline::knots::clamped_uniform;

    #[test]
    fn partition_of_unity_and_derivatives_sum_to_zero() {
        for p in 1..=MAX_DEGREE {
            let k = clamped_uniform(p + 5, p).unwrap();
            for i in 0..=100 {
                let u = i as f64 / 100.0;
                let span = find_span(&k, p, p + 5, u);
                let mut d = [[0.0; MAX_ORDER]; 3];
                basis_ders(&k, p, span, u, 2, &mut d);
                let s0: f64 = d[0][..=p].iter().sum();
                let s1: f64 = d[1][..=p].iter().sum();
                let s2: f64 = d[2][..=p].iter().sum();
                assert!((s0 - 1.0).abs() < 1e-13, "p={p} u={u} sum={s0}");
                assert!(s1.abs() < 1e-9 && s2.abs() < 1e-7, "p={p} u={u} {s1} {s2}");
            }
        }
    }

    #[test]
    fn first_derivative_matches_finite_difference() {
        let p = 3;
        let k = clamped_uniform(8, p).unwrap();
        let h = 1e-6;
        for &u in &[0.1, 0.33, 0.52, 0.9] {
            let s = find_span(&k, p, 8, u);
            let (mut d, mut dp, mut dm) = ([[0.0; MAX_ORDER]; 3], [[0.0; MAX_ORDER]; 3], [[0.0; MAX_ORDER]; 3]);
            basis_ders(&k, p, s, u, 2, &mut d);
            basis_ders(&k, p, s, u + h, 0, &mut dp);
            basis_ders(&k, p, s, u - h, 0, &mut dm);
            for j in 0..=p {
                let fd = (dp[0][j] - dm[0][j]) / (2.0 * h);
                assert!((fd - d[1][j]).abs() < 1e-6, "u={u} j={j}");
            }
        }
    }

    #[test]
    fn polynomial_form_matches_cox_de_boor() {
        for p in 1..=MAX_DEGREE {
            let n = p + 6;
            let mut k = clamped_uniform(n, p).unwrap();
            // Also a non-uniform vector with a double knot.
            let mut k2 = k.clone();
            k2[p + 2] = k2[p + 1];
            for knots in [&mut k, &mut k2] {
                let axis = AxisBasis::new(knots, p, n);
                for i in 0..=200 {
                    let u = i as f64 / 200.0;
                    let span = find_span(knots, p, n, u);
                    let mut want = [[0.0; MAX_ORDER]; 3];
                    basis_ders(knots, p, span, u, 2, &mut want);
                    let mut got = [[0.0; MAX_ORDER]; 3];
                    assert_eq!(axis.eval(u, 2, &mut got), span, "p={p} u={u}");
                    for d in 0..3 {
                        for j in 0..=p {
                            let tol = 1e-11 * (1.0 + want[d][j].abs()) * (n as f64).powi(d as i32);
                            assert!((got[d][j] - want[d][j]).abs() < tol, "p={p} u={u} d={d} j={j}");
                        }
                    }
                }
            }
        }
    }

    /// The per-function scalar Horner recurrences (the evaluation before the SIMD layout):
    /// what every faster path must reproduce bit for bit.
    fn scalar_horner(axis: &AxisBasis, u: f64) -> (usize, BasisDers) {
        let p = axis.degree;
        let s = axis.span(u);
        let k = s - p;
        let ih = axis.inv_h[k];
        let x = (u - axis.t0[k]) * ih;
        let c = &axis.coef[k];
        let mut out = [[0.0; MAX_ORDER]; 3];
        for j in 0..=p {
            let (mut f0, mut f1, mut f2) = (c[p][j], 0.0, 0.0);
            for m in (0..p).rev() {
                f2 = f2 * x + 2.0 * f1;
                f1 = f1 * x + f0;
                f0 = f0 * x + c[m][j];
            }
            out[0][j] = f0;
            out[1][j] = f1 * ih;
            out[2][j] = f2 * ih * ih;
        }
        (s, out)
    }

    fn check_lanes<const P: usize>(axis: &AxisBasis, u: f64) {
        let (span, want) = scalar_horner(axis, u);
        let bits = |d: &BasisDers, rows: usize| -> Vec<u64> {
            d[..rows].iter().flat_map(|r| r[..=P].iter().map(|x| x.to_bits())).collect()
        };
        for n_der in 0..=2 {
            let mut got = [[0.0; MAX_ORDER]; 3];
            assert_eq!(axis.eval_p::<P>(u, n_der, &mut got), span);
            assert_eq!(bits(&got, n_der + 1), bits(&want, n_der + 1), "p={P} u={u} n_der={n_der}");
            #[cfg(target_arch = "x86_64")]
            if P <= 3 && std::arch::is_x86_feature_detected!("avx2") {
                let mut lanes = [[0.0; MAX_ORDER]; 3];
                // SAFETY: AVX2 is available (checked just above).
                let s = unsafe {
                    match P {
                        1 => axis.eval_p_avx2::<1>(u, n_der, &mut lanes),
                        2 => axis.eval_p_avx2::<2>(u, n_der, &mut lanes),
                        _ => axis.eval_p_avx2::<3>(u, n_der, &mut lanes),
                    }
                };
                assert_eq!(s, span);
                assert_eq!(bits(&lanes, 3), bits(&got, 3), "avx2 p={P} u={u} n_der={n_der}");
            }
        }
    }

    #[test]
    fn simd_layouts_reproduce_the_scalar_recurrences_bit_for_bit() {
        for p in 1..=MAX_DEGREE {
            let n = p + 9;
            let k = clamped_uniform(n, p).unwrap();
            let mut k2 = k.clone();
            k2[p + 2] = k2[p + 1];
            k2[p + 4] += 0.3 * (k2[p + 5] - k2[p + 4]);
            for knots in [&k, &k2] {
                let axis = AxisBasis::new(knots, p, n);
                for i in 0..=997 {
                    let u = i as f64 / 997.0;
                    match p {
                        1 => check_lanes::<1>(&axis, u),
                        2 => check_lanes::<2>(&axis, u),
                        3 => check_lanes::<3>(&axis, u),
                        4 => check_lanes::<4>(&axis, u),
                        _ => check_lanes::<5>(&axis, u),
                    }
                }
            }
        }
    }

    #[test]
    fn span_at_domain_ends() {
        let k = clamped_uniform(6, 3).unwrap();
        assert_eq!(find_span(&k, 3, 6, 0.0), 3);
        assert_eq!(find_span(&k, 3, 6, 1.0), 5);
        assert_eq!(find_span(&k, 3, 6, 0.5), 4);
        assert_eq!(find_span(&k, 3, 6, -3.0), 3);
    }
}
