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
//!   statistically consistent (see docs/decisions.md) and costs a third.
//!
//! Cost per beam: the gain is O(N (p+1)^2); the covariance downdate P -= M M^T touches N^2
//! entries. All beams of one ping are folded into a single rank-k downdate pass (identical
//! to sequential updates: later beams read their covariance rows corrected by the pending
//! low-rank terms), so a ping streams the covariance once. M M^T is evaluated in the same
//! order for (i, j) and (j, i), so the covariance stays exactly symmetric. Nothing is
//! allocated per update once the scratch has grown to the ping's beam count.

use super::relock::rejected_agree;
use super::{BeamReport, BeamStatus, FilterError, MeasurementModel, SplineTerrainFilter};
use crate::geom::{dot, Vec3};
use crate::spline::project::{project_cold, project_from};

impl SplineTerrainFilter {
    /// Covariance row `r` with the pending (not yet applied) downdates subtracted, into `out`.
    #[inline]
    fn add_row(&self, r: usize, weight: f64, out: &mut [f64]) {
        let n = self.n;
        let row = &self.cov[r * n..(r + 1) * n];
        for (o, &c) in out.iter_mut().zip(row) {
            *o += weight * c;
        }
    }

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
        if rejected == 0 || rejected <= used {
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
        let rs2 = self.config.range_sigma_m.powi(2);
        let ps2 = [
            self.config.position_sigma_m.powi(2),
            self.config.position_sigma_m.powi(2),
            self.config.vertical_sigma().powi(2),
        ];
        // Measurement noise Sigma_eps = rs^2 d d^T + diag(ph^2, ph^2, pv^2).
        let eps = |i: usize, j: usize| rs2 * d[i] * d[j] + if i == j { ps2[i] } else { 0.0 };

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
            for &(r, w) in pairs.iter() {
                self.add_row(r, w, col);
            }
            // Pending low-rank downdates: col -= sum_q M_q (M_q . h).
            for q in 0..self.n_pending {
                let mq = &self.pending[q * n..(q + 1) * n];
                let hm: f64 = pairs.iter().map(|&(r, w)| w * mq[r]).sum();
                if hm != 0.0 {
                    for (o, &v) in col.iter_mut().zip(mq) {
                        *o -= hm * v;
                    }
                }
            }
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
        let nis = yn * yn / var_n;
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

    /// Apply the pending rank-k downdate P -= sum_q M_q M_q^T in one pass over P.
    pub(super) fn apply_pending(&mut self) {
        let n = self.n;
        let k = self.n_pending;
        if k == 0 {
            return;
        }
        let pending = &self.pending[..k * n];
        for i in 0..n {
            let row = &mut self.cov[i * n..(i + 1) * n];
            for q in 0..k {
                let mq = &pending[q * n..(q + 1) * n];
                let a = mq[i];
                if a != 0.0 {
                    for (o, &v) in row.iter_mut().zip(mq) {
                        *o -= a * v;
                    }
                }
            }
            if row[i] < self.floor[i] {
                row[i] = self.floor[i];
                self.stats.diagonal_floored += 1;
            }
        }
        self.n_pending = 0;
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
}
