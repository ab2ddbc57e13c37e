//! The measurement update with one ping (paper eqs. 6-9).
//!
//! Each valid beam gives R = position + range * direction, projected onto the current
//! effective surface (warm start from that beam's previous (u, v)) to find C (eq. 6; only
//! (p+1)^2 basis products are non-zero). Two measurement models are offered:
//! - [`MeasurementModel::Point`], the paper's 3-D model R = C x + eps (eqs. 6-9) literally;
//! - [`MeasurementModel::Normal`] (default), its component along the surface normal n:
//!   n.R = n.C x + n.eps. R - S(u, v) lies along n by construction of the projection, so
//!   the 3-D model's tangential rows observe a zero that carries no information about the
//!   terrain, and shrink the covariance for nothing; the 1-D model keeps the filter
//!   statistically consistent (see docs/decisions/05-measurement-model.md) and costs a third.
//!
//! Cost per beam: the gain is O(N (p+1)^2); the covariance downdate P -= M M^T touches N^2
//! entries. All beams of one ping are folded into a single rank-k downdate pass (identical
//! to sequential updates: later beams read their covariance rows corrected by the pending
//! low-rank terms), so a ping streams the covariance once. M M^T is evaluated in the same
//! order for (i, j) and (j, i), so the covariance stays exactly symmetric. Nothing is
//! allocated per update once the scratch has grown to the ping's beam count.
//!
//! The O(N^2) loops (gain columns, downdate) apply up to four rank-one terms per sweep over a
//! row and run in AVX-512 or AVX2 where the CPU has it (`sweep`); each entry still takes its
//! terms one after the other, so the results are bit-identical to one term per sweep on any
//! CPU.

use super::relock::rejected_agree;
use super::{BeamReport, BeamStatus, FilterError, MeasurementModel, SplineTerrainFilter};
use crate::geom::{dot, Vec3};
use crate::spline::project::{project_cold, project_from};

/// Smallest tempering of the relief variance (a vehicle holding station: each ping is then
/// worth a thousandth of an independent look).
const MIN_RELIEF_ALPHA: f64 = 1e-3;
/// Median of |N(0, 1)|.
const HALF_NORMAL_MEDIAN: f64 = 0.674_489_750_196_081_7;
/// Smallest relief sigma the adaptive estimate steps from (it moves by factors), metres.
const MIN_RELIEF_SIGMA_M: f64 = 1e-3;

/// A correlated noise's share of new ground this ping: the horizontal distance moved since
/// `last` over the correlation length `ell_m`, in [MIN_RELIEF_ALPHA, 1]; 1 without a last
/// position or with `ell_m` 0 (white noise).
pub(super) fn tempering(last: Option<Vec3>, position: &Vec3, ell_m: f64) -> f64 {
    match last {
        Some(last) if ell_m > 0.0 => {
            let moved = ((position[0] - last[0]).powi(2) + (position[1] - last[1]).powi(2)).sqrt();
            (moved / ell_m).clamp(MIN_RELIEF_ALPHA, 1.0)
        }
        _ => 1.0,
    }
}

impl SplineTerrainFilter {
    /// Measurement update with one ping: `position` (3,) is the DVL transducer's world
    /// position, `directions` the beams' world-frame unit vectors, `ranges_m` the slant
    /// ranges (NaN, <= 0 or > max_range_m: skipped). Beams are processed in index order,
    /// each on the surface as the previous one left it.
    pub fn update(
        &mut self,
        position: &Vec3,
        directions: &[Vec3],
        ranges_m: &[f64],
    ) -> Result<Vec<BeamReport>, FilterError> {
        let mut reports = Vec::with_capacity(directions.len());
        self.update_into(position, directions, ranges_m, &mut reports)?;
        Ok(reports)
    }

    /// As [`Self::update`], writing the reports into a caller-owned buffer (cleared first).
    pub fn update_into(
        &mut self,
        position: &Vec3,
        directions: &[Vec3],
        ranges_m: &[f64],
        reports: &mut Vec<BeamReport>,
    ) -> Result<(), FilterError> {
        if directions.len() != ranges_m.len() {
            return Err(FilterError::Beams { directions: directions.len(), ranges: ranges_m.len() });
        }
        if let Some(index) = position.iter().position(|v| !v.is_finite()) {
            return Err(FilterError::NonFinite { name: "position", index, value: position[index] });
        }
        for (b, d) in directions.iter().enumerate() {
            if let Some(&value) = d.iter().find(|v| !v.is_finite()) {
                return Err(FilterError::NonFinite { name: "directions", index: b, value });
            }
        }
        reports.clear();
        self.relief_alpha = tempering(self.last_position, position, self.config.relief_correlation_m);
        self.nav_alpha = tempering(self.last_position, position, self.config.navigation_correlation_m);
        self.last_position = Some(*position);
        if self.beam_uv.len() < directions.len() {
            self.beam_uv.resize(directions.len(), None);
        }
        let m_per_beam = match self.config.model {
            MeasurementModel::Point => 3,
            MeasurementModel::Normal => 1,
        };
        let need = self.n * m_per_beam * directions.len();
        if self.pending.len() < need {
            self.pending.resize(need, 0.0);
        }
        self.n_pending = 0;
        for (b, (dir, &range)) in directions.iter().zip(ranges_m).enumerate() {
            let rep = self.update_beam(b, position, dir, range);
            match rep.status {
                BeamStatus::Used => self.stats.used += 1,
                BeamStatus::Skipped => self.stats.skipped += 1,
                BeamStatus::Rejected => self.stats.rejected += 1,
                BeamStatus::ProjectionFailed => self.stats.projection_failed += 1,
            }
            reports.push(rep);
        }
        self.apply_pending();
        let rejected = reports.iter().filter(|r| r.status == BeamStatus::Rejected).count();
        let used = reports.iter().filter(|r| r.status == BeamStatus::Used).count();
        // A locked-out ping: more beams gated out than used, or as many and at least two (two
        // of four: half the footprint off the map; one gated beam beside one used one is more
        // likely a fish).
        let locked_out = rejected > used || (rejected == used && rejected >= 2);
        if !locked_out {
            self.rejected_run = 0;
        } else {
            self.rejected_run += 1;
            if self.config.relock_pings > 0
                && self.rejected_run >= self.config.relock_pings
                && self.ping_is_coherent(position, directions, ranges_m)
                && rejected_agree(reports)
            {
                self.relock(position, directions, ranges_m, reports);
                self.rejected_run = 0;
            }
        }
        Ok(())
    }

    pub(super) fn update_beam(&mut self, b: usize, position: &Vec3, dir: &Vec3, range: f64) -> BeamReport {
        if !(range.is_finite() && range > 0.0 && range <= self.config.max_range_m) {
            return BeamReport::skipped(BeamStatus::Skipped);
        }
        let len = dot(dir, dir).sqrt();
        if !(len > 0.0) {
            return BeamReport::skipped(BeamStatus::Skipped);
        }
        let d = [dir[0] / len, dir[1] / len, dir[2] / len];
        let r_pt = [position[0] + range * d[0], position[1] + range * d[1], position[2] + range * d[2]];
        let pr = match self.beam_uv[b] {
            Some([u, v]) => {
                let pr = project_from(&self.surface, &r_pt, u, v, &self.project);
                if pr.converged {
                    pr
                } else {
                    project_cold(&self.surface, &r_pt, &mut self.candidates, &self.project)
                }
            }
            None => project_cold(&self.surface, &r_pt, &mut self.candidates, &self.project),
        };
        if !pr.converged || !pr.normal[0].is_finite() {
            return BeamReport::skipped(BeamStatus::ProjectionFailed);
        }
        self.beam_uv[b] = Some(pr.uv);
        let innov = [r_pt[0] - pr.point[0], r_pt[1] - pr.point[1], r_pt[2] - pr.point[2]];
        let nrm = pr.normal;
        let lb = self.surface.local_basis(pr.uv[0], pr.uv[1]);
        let p = self.surface.degree();
        let nu = self.surface.nu();
        let (n, n_cp) = (self.n, self.n_cp);
        // Measurement noise Sigma_eps = s^2 (rs^2 d d^T + diag(ph^2, ph^2, pv^2) + relief n n^T),
        // the relief variance tempered by this ping's share of new ground (alpha) and s the
        // adaptive noise scale (1 unless the noise is below the stated sigmas).
        let scale2 = self.noise_scale * self.noise_scale;
        let rs2 = scale2 * self.config.range_sigma_m.powi(2);
        let ps2 = [
            scale2 * self.config.position_sigma_m.powi(2),
            scale2 * self.config.position_sigma_m.powi(2),
            scale2 * self.config.vertical_sigma().powi(2),
        ];
        let relief = scale2 * self.relief_var;
        let relief_t = relief / self.relief_alpha;
        // The navigation error is correlated along the track as well: tempered the same way
        // over its own length.
        let nav_alpha = self.nav_alpha;
        let pos_t = [ps2[0] / nav_alpha, ps2[1] / nav_alpha, ps2[2] / nav_alpha];
        let pos_extra: f64 = (0..3).map(|i| nrm[i] * nrm[i] * (pos_t[i] - ps2[i])).sum();
        let eps =
            |i: usize, j: usize| rs2 * d[i] * d[j] + if i == j { pos_t[i] } else { 0.0 } + relief_t * nrm[i] * nrm[j];

        // Rows of H as (state index, weight) pairs for each measurement component.
        let m = match self.config.model {
            MeasurementModel::Point => 3,
            MeasurementModel::Normal => 1,
        };
        let mut pht = std::mem::take(&mut self.pht);
        let mut pairs = std::mem::take(&mut self.pairs);
        let mut s_mat = [[0.0f64; 3]; 3];
        let mut y = [0.0f64; 3];
        for c in 0..m {
            // Component c: Point -> coordinate c; Normal -> n . (coordinates).
            let coef = |dd: usize| match self.config.model {
                MeasurementModel::Point => {
                    if dd == c {
                        1.0
                    } else {
                        0.0
                    }
                }
                MeasurementModel::Normal => nrm[dd],
            };
            pairs.clear();
            for dd in 0..3 {
                let a = coef(dd);
                if a == 0.0 {
                    continue;
                }
                for bj in 0..=p {
                    for ai in 0..=p {
                        let k = (lb.span_u - p + ai) + nu * (lb.span_v - p + bj);
                        pairs.push((dd * n_cp + k, a * lb.bu[ai] * lb.bv[bj]));
                    }
                }
                pairs.push((3 * n_cp + dd, a));
            }
            let col = &mut pht[c * n..(c + 1) * n];
            col.iter_mut().for_each(|v| *v = 0.0);
            // col = sum over pairs of w * (covariance row r), in pair order.
            let cov = &self.cov;
            let terms = pairs.iter().map(|&(r, w)| (w, &cov[r * n..(r + 1) * n]));
            axpy_terms(col, terms, false);
            // Pending low-rank downdates: col -= sum_q M_q (M_q . h), in q order.
            let pending = &self.pending;
            let terms = (0..self.n_pending).filter_map(|q| {
                let mq = &pending[q * n..(q + 1) * n];
                let hm: f64 = pairs.iter().map(|&(r, w)| w * mq[r]).sum();
                (hm != 0.0).then_some((hm, mq))
            });
            axpy_terms(col, terms, true);
            // S row c: H_c . PHt[:, c2] for c2 <= c, plus noise.
            y[c] = match self.config.model {
                MeasurementModel::Point => innov[c],
                MeasurementModel::Normal => dot(&nrm, &innov),
            };
            for c2 in 0..=c {
                let col2 = &pht[c2 * n..(c2 + 1) * n];
                let hp: f64 = pairs.iter().map(|&(r, w)| w * col2[r]).sum();
                let noise = match self.config.model {
                    MeasurementModel::Point => eps(c, c2),
                    MeasurementModel::Normal => {
                        let mut acc = 0.0;
                        for i in 0..3 {
                            for j in 0..3 {
                                acc += nrm[i] * eps(i, j) * nrm[j];
                            }
                        }
                        acc
                    }
                };
                s_mat[c][c2] = hp + noise;
                s_mat[c2][c] = hp + noise;
            }
        }
        // Gate on the normal component of the innovation (1 dof).
        let (yn, var_n) = match self.config.model {
            MeasurementModel::Normal => (y[0], s_mat[0][0]),
            MeasurementModel::Point => {
                let yn = dot(&nrm, &innov);
                let mut v = 0.0;
                for i in 0..3 {
                    for j in 0..3 {
                        v += nrm[i] * s_mat[i][j] * nrm[j];
                    }
                }
                (yn, v)
            }
        };
        // Gate, NIS and the relief estimate use the untempered variance (what y^2 averages).
        let var_n = if relief_t == relief && pos_extra == 0.0 { var_n } else { var_n - relief_t + relief - pos_extra };
        let nis = yn * yn / var_n;
        self.adapt_noise(yn, var_n);
        let report = BeamReport { status: BeamStatus::Used, uv: pr.uv, innovation: innov, nis };
        if !(nis <= self.config.gate_chi2) {
            self.pht = pht;
            self.pairs = pairs;
            return BeamReport { status: BeamStatus::Rejected, ..report };
        }
        // S = L L^T (m x m Cholesky); M = PHt L^-T; x += M L^-1 y; P -= M M^T (pending).
        let mut l = [[0.0f64; 3]; 3];
        for i in 0..m {
            for j in 0..=i {
                let mut s = s_mat[i][j];
                for k in 0..j {
                    s -= l[i][k] * l[j][k];
                }
                if i == j {
                    l[i][i] = s.max(1e-300).sqrt();
                } else {
                    l[i][j] = s / l[j][j];
                }
            }
        }
        let mut z = [0.0f64; 3];
        for i in 0..m {
            let mut s = y[i];
            for k in 0..i {
                s -= l[i][k] * z[k];
            }
            z[i] = s / l[i][i];
        }
        // Columns of M by forward substitution over the PHt columns.
        for i in 0..m {
            let q = self.n_pending + i;
            let (done, rest) = self.pending.split_at_mut(q * n);
            let mcol = &mut rest[..n];
            mcol.copy_from_slice(&pht[i * n..(i + 1) * n]);
            for k in 0..i {
                let lik = l[i][k];
                let prev = &done[(self.n_pending + k) * n..(self.n_pending + k + 1) * n];
                for (o, &v) in mcol.iter_mut().zip(prev) {
                    *o -= lik * v;
                }
            }
            let inv = 1.0 / l[i][i];
            mcol.iter_mut().for_each(|v| *v *= inv);
            let zi = z[i];
            for (xv, &mv) in self.x.iter_mut().zip(mcol.iter()) {
                *xv += mv * zi;
            }
        }
        self.n_pending += m;
        self.pht = pht;
        self.pairs = pairs;
        self.refresh_surface();
        report
    }

    /// One step of the adaptive noise estimate (`noise_adapt_rate` > 0) after a beam whose
    /// normal innovation is `yn` with untempered predicted variance `var_n`.
    pub(super) fn adapt_noise(&mut self, yn: f64, var_n: f64) {
        if self.config.noise_adapt_rate > 0.0 {
            // Robust covariance matching on the median: with the noise right, |y| / sqrt(S) is
            // half-normal with median 0.6745, so the relief sigma steps up by a factor
            // exp(rate) after a larger normalised innovation and down after a smaller one
            // (a stochastic-approximation median tracker). Unlike matching the mean of y^2, a
            // tail of large innovations (a map lagging a channel, fish) cannot inflate it.
            let rate = self.config.noise_adapt_rate;
            let hi = self.config.relief_sigma_max_m;
            // An upper bound below the smallest step-from sigma wins (clamp needs lo <= hi).
            let lo = self.config.relief_sigma_m.min(hi).max(MIN_RELIEF_SIGMA_M).min(hi);
            let step = if yn.abs() > HALF_NORMAL_MEDIAN * var_n.sqrt() { rate } else { -rate };
            // One noise level over two terms: below the relief floor the position noise is
            // scaled down (a navigation better than stated), and restored before the relief
            // rises again.
            let scale_lo = self.config.noise_scale_min.min(1.0);
            let at_floor = self.relief_var.sqrt() <= lo * (1.0 + 1e-12);
            if (step < 0.0 && at_floor) || (step > 0.0 && self.noise_scale < 1.0) {
                self.noise_scale = (self.noise_scale * step.exp()).clamp(scale_lo, 1.0);
            } else {
                let sigma = (self.relief_var.sqrt().max(lo) * step.exp()).clamp(lo, hi);
                self.relief_var = sigma * sigma;
            }
        }
    }

    /// Apply the pending rank-k downdate P -= sum_q M_q M_q^T in one pass over P.
    ///
    /// Row i subtracts M_q[i] M_q for every q with M_q[i] != 0, in q order; the terms of
    /// up to four q are applied in one sweep over the row (the same roundings as one sweep
    /// per q, since each entry still subtracts its products one after the other).
    pub(super) fn apply_pending(&mut self) {
        let n = self.n;
        let k = self.n_pending;
        if k == 0 {
            return;
        }
        let pending = &self.pending[..k * n];
        for i in 0..n {
            let row = &mut self.cov[i * n..(i + 1) * n];
            let terms = (0..k).filter_map(|q| {
                let mq = &pending[q * n..(q + 1) * n];
                let a = mq[i];
                (a != 0.0).then_some((a, mq))
            });
            axpy_terms(row, terms, true);
            if row[i] < self.floor[i] {
                row[i] = self.floor[i];
                self.stats.diagonal_floored += 1;
            }
        }
        self.n_pending = 0;
    }
}

/// `out[j] += w_t * x_t[j]` (or `-=` with `subtract`) for every term (w_t, x_t), in order.
/// Up to four terms share one sweep over `out`; each entry still adds its products one after
/// the other in term order, so the result is bit-identical to one sweep per term.
#[inline]
fn axpy_terms<'a>(out: &mut [f64], terms: impl Iterator<Item = (f64, &'a [f64])>, subtract: bool) {
    let mut w = [0.0f64; 4];
    let mut x: [&[f64]; 4] = [&[]; 4];
    let mut k = 0;
    for (wt, xt) in terms {
        w[k] = wt;
        x[k] = xt;
        k += 1;
        if k == 4 {
            sweep(out, &w, &x, 4, subtract);
            k = 0;
        }
    }
    if k > 0 {
        sweep(out, &w, &x, k, subtract);
    }
}

/// One sweep of [`axpy_terms`] with the first `k` (1..=4) terms, in the widest SIMD the
/// CPU has. Only element-wise multiplies and adds are vectorised (lane j is entry j) and Rust
/// never fuses them into FMAs, so every instruction set gives the same bits.
#[inline]
fn sweep(out: &mut [f64], w: &[f64; 4], x: &[&[f64]; 4], k: usize, subtract: bool) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F (checked just above).
            unsafe { sweep_avx512(out, w, x, k, subtract) };
            return;
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            unsafe { sweep_avx2(out, w, x, k, subtract) };
            return;
        }
    }
    sweep_generic(out, w, x, k, subtract);
}

/// [`sweep_generic`] compiled for AVX-512F (8 lanes).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn sweep_avx512(out: &mut [f64], w: &[f64; 4], x: &[&[f64]; 4], k: usize, subtract: bool) {
    sweep_generic(out, w, x, k, subtract);
}

/// [`sweep_generic`] compiled for AVX2 (4 lanes; the baseline x86-64 build has SSE2's 2).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn sweep_avx2(out: &mut [f64], w: &[f64; 4], x: &[&[f64]; 4], k: usize, subtract: bool) {
    sweep_generic(out, w, x, k, subtract);
}

#[inline(always)]
fn sweep_generic(out: &mut [f64], w: &[f64; 4], x: &[&[f64]; 4], k: usize, subtract: bool) {
    match (k, subtract) {
        (1, false) => sweep_k::<1, false>(out, w, x),
        (2, false) => sweep_k::<2, false>(out, w, x),
        (3, false) => sweep_k::<3, false>(out, w, x),
        (_, false) => sweep_k::<4, false>(out, w, x),
        (1, true) => sweep_k::<1, true>(out, w, x),
        (2, true) => sweep_k::<2, true>(out, w, x),
        (3, true) => sweep_k::<3, true>(out, w, x),
        (_, true) => sweep_k::<4, true>(out, w, x),
    }
}

#[inline(always)]
fn sweep_k<const K: usize, const SUB: bool>(out: &mut [f64], w: &[f64; 4], x: &[&[f64]; 4]) {
    let n = out.len();
    let x: [&[f64]; K] = std::array::from_fn(|t| &x[t][..n]);
    for j in 0..n {
        let mut o = out[j];
        for t in 0..K {
            if SUB {
                o -= w[t] * x[t][j];
            } else {
                o += w[t] * x[t][j];
            }
        }
        out[j] = o;
    }
}

#[cfg(test)]
mod tests {
    use crate::filter::{BeamStatus, FilterConfig, MeasurementModel, SplineTerrainFilter};
    use crate::spline::surface::tests::height_field;

    fn filter(model: MeasurementModel) -> SplineTerrainFilter {
        let s = height_field(6, 6, 60.0, 60.0, |x, y| 0.1 * x - 0.05 * y - 30.0);
        let cfg = FilterConfig { model, ..Default::default() };
        SplineTerrainFilter::new(s, cfg).unwrap()
    }

    #[test]
    fn update_pulls_surface_toward_measurement_and_stays_symmetric() {
        for model in [MeasurementModel::Point, MeasurementModel::Normal] {
            let mut f = filter(model);
            let p = [30.0, 30.0, -20.0];
            let z0 = f.surface().point(0.5, 0.5)[2];
            let down = [[0.0, 0.0, -1.0]];
            for _ in 0..20 {
                // The truth lies 1 m below the prior surface.
                let range = p[2] - (z0 - 1.0);
                let rep = f.update(&p, &down, &[range]).unwrap();
                assert_eq!(rep[0].status, BeamStatus::Used);
            }
            let z1 = f.surface().point(0.5, 0.5)[2];
            assert!((z1 - (z0 - 1.0)).abs() < 0.05, "{model:?}: {z0} -> {z1}");
            let n = f.n_states();
            let c = f.covariance();
            for i in 0..n {
                for j in 0..n {
                    assert_eq!(c[i * n + j], c[j * n + i]);
                }
            }
        }
    }

    /// Deterministic values in [-1, 1) with exact zeros of both signs mixed in.
    fn values(seed: &mut u64, n: usize) -> Vec<f64> {
        (0..n)
            .map(|_| {
                *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                let r = (*seed >> 11) as f64 / (1u64 << 53) as f64;
                match (*seed >> 3) % 11 {
                    0 => 0.0,
                    1 => -0.0,
                    _ => 2.0 * r - 1.0,
                }
            })
            .collect()
    }

    #[test]
    fn fused_sweeps_equal_one_sweep_per_term_bit_for_bit() {
        let mut seed = 3;
        for n in [0, 1, 5, 7, 8, 15, 16, 17, 31, 303] {
            for k in 1..=4 {
                for subtract in [false, true] {
                    let w = values(&mut seed, 4);
                    let xs: Vec<Vec<f64>> = (0..4).map(|_| values(&mut seed, n)).collect();
                    let x: [&[f64]; 4] = std::array::from_fn(|t| xs[t].as_slice());
                    let out0 = values(&mut seed, n);
                    let mut want = out0.clone();
                    for t in 0..k {
                        for (o, &v) in want.iter_mut().zip(&xs[t]) {
                            if subtract {
                                *o -= w[t] * v;
                            } else {
                                *o += w[t] * v;
                            }
                        }
                    }
                    let wa: [f64; 4] = std::array::from_fn(|t| w[t]);
                    let mut got: Vec<Vec<f64>> = vec![out0.clone(); 4];
                    super::sweep(&mut got[0], &wa, &x, k, subtract);
                    super::sweep_generic(&mut got[1], &wa, &x, k, subtract);
                    #[cfg(target_arch = "x86_64")]
                    {
                        if std::arch::is_x86_feature_detected!("avx2") {
                            unsafe { super::sweep_avx2(&mut got[2], &wa, &x, k, subtract) };
                        } else {
                            got[2] = want.clone();
                        }
                        if std::arch::is_x86_feature_detected!("avx512f") {
                            unsafe { super::sweep_avx512(&mut got[3], &wa, &x, k, subtract) };
                        } else {
                            got[3] = want.clone();
                        }
                    }
                    #[cfg(not(target_arch = "x86_64"))]
                    {
                        got[2] = want.clone();
                        got[3] = want.clone();
                    }
                    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    for g in &got {
                        assert_eq!(bits(g), bits(&want), "n={n} k={k} subtract={subtract}");
                    }
                }
            }
        }
    }

    #[test]
    fn downdate_equals_one_pass_per_column_bit_for_bit() {
        // Pending columns with exact zeros (rows they skip) and a covariance that is not
        // symmetric, against the one-column-at-a-time reference; 6 columns = one 4-term
        // sweep and one 2-term sweep per row.
        let mut f = filter(MeasurementModel::Point);
        let n = f.n;
        let mut seed = 11;
        for k in [1, 3, 4, 6] {
            f.cov = values(&mut seed, n * n);
            for i in 0..n {
                f.cov[i * n + i] = 1.0 + f.cov[i * n + i].abs();
            }
            f.pending = values(&mut seed, k * n);
            f.n_pending = k;
            let mut want = f.cov.clone();
            let mut floored = f.stats.diagonal_floored;
            for i in 0..n {
                for q in 0..k {
                    let mq = &f.pending[q * n..(q + 1) * n];
                    let a = mq[i];
                    if a != 0.0 {
                        for (o, &v) in want[i * n..(i + 1) * n].iter_mut().zip(mq) {
                            *o -= a * v;
                        }
                    }
                }
                if want[i * n + i] < f.floor[i] {
                    want[i * n + i] = f.floor[i];
                    floored += 1;
                }
            }
            f.apply_pending();
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&f.cov), bits(&want), "k={k}");
            assert_eq!(f.stats.diagonal_floored, floored);
            assert_eq!(f.n_pending, 0);
        }
    }

    #[test]
    fn invalid_ranges_are_skipped_and_counted() {
        let mut f = filter(MeasurementModel::Normal);
        let d = [[0.0, 0.0, -1.0]; 4];
        let rep = f.update(&[30.0, 30.0, -20.0], &d, &[f64::NAN, 0.0, -1.0, 1e6]).unwrap();
        assert!(rep.iter().all(|r| r.status == BeamStatus::Skipped));
        assert_eq!(f.stats().skipped, 4);
        assert!(f.update(&[f64::NAN, 0.0, 0.0], &d, &[1.0; 4]).is_err());
        assert!(f.predict(-1.0).is_err());
    }

    #[test]
    fn an_adaptive_relief_bound_below_a_millimetre_holds() {
        let s = height_field(6, 6, 60.0, 60.0, |x, y| 0.1 * x - 0.05 * y - 30.0);
        let cfg = FilterConfig { noise_adapt_rate: 0.1, relief_sigma_max_m: 1e-4, ..Default::default() };
        let mut f = SplineTerrainFilter::new(s, cfg).unwrap();
        let p = [30.0, 30.0, -20.0];
        for k in 0..10 {
            let range = p[2] - (f.surface().point(0.5, 0.5)[2] - 0.1 * k as f64);
            f.update(&p, &[[0.0, 0.0, -1.0]], &[range]).unwrap();
        }
        assert!(f.relief_sigma() <= 1e-4, "{}", f.relief_sigma());
    }
}
