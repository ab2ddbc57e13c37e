//! The batch update: every ray of one ping (a multibeam swath: hundreds of rays) in one
//! measurement update (docs/decisions/45-batch-ray-update.md).
//!
//! **Linearisation.** Each ray's hit R = origin + range * direction is projected onto the
//! surface as the ping found it (warm start: the ray's own (u, v) from the previous batch, else
//! the previous ray's of this ping, else the cold-start grid), which fixes its measurement row
//! C (eq. 6) and its innovation. Each ray is gated against that prior innovation with the
//! sequential update's gate (the normal innovation's NIS against `gate_chi2`, with the
//! untempered noise; all rays' n^T C P C^T n at once, as rowdot(H_n P_TT, H_n)), and the
//! accepted rays are then used together (the normal model reuses the gate's rows).
//!
//! **Update** (super-observations over the touched states). Only the t states under the
//! accepted rays (their (p+1)^2 control points in each coordinate the row uses, and B) appear
//! in the rows. Whitened by each ray's own noise block (H_w, m x t; y_w), the rows are
//! compressed by a Householder QR, H_w = Q [U; 0], z = (Q^T y_w)[..r]: the r <= min(m, t)
//! super-observations z = U x_T + w, w ~ N(0, I), carry exactly the ping's information
//! (U^T U = H_w^T H_w, U^T z = H_w^T y_w) without squaring the rows' conditioning (the normal
//! equations J = H_w^T H_w did, and lost 1e-7 m of the mean on the proptest's cases; the QR
//! is rank-revealing, and B's columns are the sum of the control points' so H_w is
//! rank-deficient). Their Kalman update, with A = P_TT and P_T = P[:, T]:
//! S = I + U A U^T = L L^T (r x r, eigenvalues >= 1), F = U^T L^-T, M = P_T F (N x r),
//! x += M L^-1 z, P -= M M^T. In exact arithmetic this is the posterior of the sequential
//! per-ray updates with the same rows (Bayes with independent measurements); `tests` checks
//! it to 1e-9 for random geometry, noise and gating (measured: ~1e-13 in the mean, ~1e-14 in
//! the covariance), and against the textbook P H^T (H P H^T + R)^-1.
//!
//! **Cost.** The rays: one projection each. The algebra, through faer's BLAS-3 kernels: the
//! gate in m t^2, the QR in 2 m t^2, S in r t^2, M in N t r and the downdate in N^2 r / 2 (one
//! triangle) — against the sequential update's N^2 per ray (N^2 m for the folded downdate plus
//! N m^2 / 2 for the pending corrections). A 512-ray, 35 m swath at N = 435 touches t = 80
//! states and gives r = 39 super-observations; it costs 1.5-1.7 ms from Python, 0.2 ms of it
//! the projections (docs/benchmarks.md "Batch ray update").
//!
//! **Symmetry and PSD.** The downdate writes the lower triangle once (faer's triangular
//! matmul) and mirrors it, so P stays exactly symmetric. M M^T = P_T U^T S^-1 U P_T^T is an
//! exact PSD factor form and S >= I keeps every solve well conditioned, so P - M M^T is the
//! PSD posterior up to the rounding of the covariance form (the same as the sequential
//! update's; `tests` checks the smallest eigenvalue); the diagonal floor of the sequential
//! update applies afterwards, counted in `stats.diagonal_floored`.
//!
//! **Against the sequential update** ([`SplineTerrainFilter::update`]): equal where the models
//! agree, i.e. for the same linearisation; what differs by design, all per ping:
//! - rays are projected onto the surface the ping found, not the one the previous ray left;
//! - the gate reads the prior covariance, not the one the previous rays left;
//! - the noise of every ray uses the adaptive relief sigma and noise scale as the ping found
//!   them; the adaptive estimate then steps once per gated ray, in ray order, as the
//!   sequential update does per beam (so the next ping sees the same count of steps);
//! - no relock, and the relock's run of locked-out pings is left as it is: its lock-out rule
//!   and plane fit are the DVL's (two of four beams);
//! - warm starts are kept per ray index apart from the beams' (`FilterContinuation::ray_uv`).
//!
//! Nothing is allocated per ping once the scratch has grown to the ping's size.

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt;
use faer::linalg::householder;
use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::{self, BlockStructure};
use faer::linalg::qr::no_pivoting as qr;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Accum, Conj, MatMut, MatRef, Par};

use super::update::tempering;
use super::{BeamReport, BeamStatus, FilterError, MeasurementModel, SplineTerrainFilter};
use crate::geom::{dot, Vec3};
use crate::spline::basis::MAX_ORDER;
use crate::spline::project::{project_cold, project_from, Projection};

/// One ray of a batch, linearised at the surface the ping found.
#[derive(Debug, Clone, Copy)]
pub(super) struct RayLin {
    pub(super) status: BeamStatus,
    pub(super) uv: [f64; 2],
    /// R - S(u, v), metres.
    pub(super) innovation: Vec3,
    /// Unit surface normal at (u, v) (up).
    pub(super) normal: Vec3,
    /// First control point (u index, v index) of the (p+1) x (p+1) block under the hit.
    pub(super) first: [usize; 2],
    pub(super) bu: [f64; MAX_ORDER],
    pub(super) bv: [f64; MAX_ORDER],
    /// The measurement noise Sigma_eps the update uses (tempered), m^2.
    pub(super) noise: [[f64; 3]; 3],
    /// Normal innovation n . (R - S), metres.
    pub(super) yn: f64,
    /// Its predicted variance with the untempered noise (the gate's), m^2; the noise part
    /// n^T Sigma_eps n alone until the ray is gated.
    pub(super) var_n: f64,
    pub(super) nis: f64,
}

impl RayLin {
    fn skipped(status: BeamStatus) -> Self {
        Self {
            status,
            uv: [f64::NAN; 2],
            innovation: [f64::NAN; 3],
            normal: [f64::NAN; 3],
            first: [0; 2],
            bu: [0.0; MAX_ORDER],
            bv: [0.0; MAX_ORDER],
            noise: [[0.0; 3]; 3],
            yn: f64::NAN,
            var_n: f64::NAN,
            nis: f64::NAN,
        }
    }

    fn report(&self) -> BeamReport {
        BeamReport { status: self.status, uv: self.uv, innovation: self.innovation, nis: self.nis }
    }
}

/// The batch update's scratch, grown to the largest ping seen and reused.
#[derive(Default)]
pub(super) struct BatchScratch {
    pub(super) rays: Vec<RayLin>,
    pairs: Vec<(usize, f64)>,
    /// Per state, its column among the touched states (u32::MAX: untouched).
    mark: Vec<u32>,
    touched: Vec<usize>,
    /// Whitened rows H_w (m x t) and innovations y_w (m), column-major; then the QR factors
    /// and Q^T y_w.
    hw: Vec<f64>,
    yw: Vec<f64>,
    qcoeff: Vec<f64>,
    /// U (r x t), then F^T = L_S^-1 U.
    u: Vec<f64>,
    /// P[:, T] (N x t), P_TT (t x t), U A (r x t), S (r x r), M (N x r).
    pt: Vec<f64>,
    a: Vec<f64>,
    ua: Vec<f64>,
    c: Vec<f64>,
    m: Vec<f64>,
    stack: Option<MemBuffer>,
    /// Set by the gate: `hw` holds H_n (m x t) of the m gated rays over `touched`, with P_T
    /// and P_TT gathered, for the normal model's update to reuse.
    gate_rows: Option<usize>,
}

impl Clone for BatchScratch {
    /// A fresh scratch: nothing in it is state.
    fn clone(&self) -> Self {
        Self::default()
    }
}

impl std::fmt::Debug for BatchScratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "BatchScratch {{ rays: {}, touched: {} }}", self.rays.len(), self.touched.len())
    }
}

/// `v` at least `len` long (never shrinks; nothing is allocated once it has grown).
fn grow<T: Clone + Default>(v: &mut Vec<T>, len: usize) {
    if v.len() < len {
        v.resize(len, T::default());
    }
}

/// The measurement coefficients of a ray's rows on the three coordinates: Normal, one row
/// n^T; Point, the rows of I.
fn model_rows(model: MeasurementModel, ray: &RayLin) -> ([Vec3; 3], usize) {
    match model {
        MeasurementModel::Normal => ([ray.normal, [0.0; 3], [0.0; 3]], 1),
        MeasurementModel::Point => ([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], 3),
    }
}

/// Lower Cholesky factor of a 3 x 3 SPD matrix (pivots floored at 1e-300, as the sequential
/// update does) and the inverse of that factor.
fn chol3_inv(s: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut l = [[0.0f64; 3]; 3];
    for i in 0..3 {
        for j in 0..=i {
            let mut v = s[i][j];
            for k in 0..j {
                v -= l[i][k] * l[j][k];
            }
            if i == j {
                l[i][i] = v.max(1e-300).sqrt();
            } else {
                l[i][j] = v / l[j][j];
            }
        }
    }
    // Inverse of the lower triangle by forward substitution on the identity.
    let mut inv = [[0.0f64; 3]; 3];
    for c in 0..3 {
        for i in c..3 {
            let mut v = if i == c { 1.0 } else { 0.0 };
            for k in c..i {
                v -= l[i][k] * inv[k][c];
            }
            inv[i][c] = v / l[i][i];
        }
    }
    inv
}

impl SplineTerrainFilter {
    /// Measurement update with every ray of one ping in one update: `origin` (3,) is the
    /// sensor's world position, `directions` the rays' world-frame directions (need not be
    /// unit), `ranges_m` their slant ranges (NaN, <= 0 or > `max_range_m`: skipped) and
    /// `sigma_m` each ray's 1-sigma range noise (NaN or <= 0: the configuration's
    /// `range_sigma_m`; an empty slice: the configuration's for every ray). The rays are
    /// linearised and gated on the surface and covariance the ping found, then used together
    /// (see the module documentation for the algebra and what differs from [`Self::update`]).
    /// `reports` (cleared first) gets one [`BeamReport`] per ray.
    pub fn update_rays_batch(
        &mut self,
        origin: &Vec3,
        directions: &[Vec3],
        ranges_m: &[f64],
        sigma_m: &[f64],
        reports: &mut Vec<BeamReport>,
    ) -> Result<(), FilterError> {
        let k = directions.len();
        if ranges_m.len() != k {
            return Err(FilterError::Rays { name: "ranges_m", rays: k, got: ranges_m.len() });
        }
        if !(sigma_m.is_empty() || sigma_m.len() == k) {
            return Err(FilterError::Rays { name: "sigma_m", rays: k, got: sigma_m.len() });
        }
        if let Some(index) = origin.iter().position(|v| !v.is_finite()) {
            return Err(FilterError::NonFinite { name: "origin", index, value: origin[index] });
        }
        for (b, d) in directions.iter().enumerate() {
            if let Some(&value) = d.iter().find(|v| !v.is_finite()) {
                return Err(FilterError::NonFinite { name: "directions", index: b, value });
            }
        }
        if let Some(index) = sigma_m.iter().position(|&s| s == f64::INFINITY) {
            return Err(FilterError::NonFinite { name: "sigma_m", index, value: sigma_m[index] });
        }
        reports.clear();
        self.linearise_rays(origin, directions, ranges_m, sigma_m);
        let mut scratch = std::mem::take(&mut self.batch);
        let rays = std::mem::take(&mut scratch.rays);
        self.apply_batch(&rays, &mut scratch);
        for ray in &rays {
            match ray.status {
                BeamStatus::Used => self.stats.used += 1,
                BeamStatus::Skipped => self.stats.skipped += 1,
                BeamStatus::Rejected => self.stats.rejected += 1,
                BeamStatus::ProjectionFailed => self.stats.projection_failed += 1,
            }
            if matches!(ray.status, BeamStatus::Used | BeamStatus::Rejected) {
                self.adapt_noise(ray.yn, ray.var_n);
            }
            reports.push(ray.report());
        }
        scratch.rays = rays;
        self.batch = scratch;
        Ok(())
    }

    /// Project, linearise and gate every ray on the surface and covariance as they are, into
    /// `self.batch.rays` (the inputs are checked by the caller). Sets this ping's tempering
    /// and the rays' warm starts.
    fn linearise_rays(&mut self, origin: &Vec3, directions: &[Vec3], ranges_m: &[f64], sigma_m: &[f64]) {
        self.relief_alpha = tempering(self.last_position, origin, self.config.relief_correlation_m);
        self.nav_alpha = tempering(self.last_position, origin, self.config.navigation_correlation_m);
        self.last_position = Some(*origin);
        if self.ray_uv.len() < directions.len() {
            self.ray_uv.resize(directions.len(), None);
        }
        let mut s = std::mem::take(&mut self.batch);
        s.rays.clear();
        let mut last_uv: Option<[f64; 2]> = None;
        for (i, (dir, &range)) in directions.iter().zip(ranges_m).enumerate() {
            let sigma = sigma_m.get(i).copied().unwrap_or(f64::NAN);
            let ray = self.linearise_ray(i, origin, dir, range, sigma, &mut last_uv);
            s.rays.push(ray);
        }
        let mut rays = std::mem::take(&mut s.rays);
        self.gate_rays(&mut rays, &mut s);
        s.rays = rays;
        self.batch = s;
    }

    /// Gate every projected ray on the normal component of its prior innovation:
    /// var_n = h_n P h_n^T + n^T Sigma_eps n (untempered) with h_n = n^T C, the same for both
    /// models, all rays at once: Y = H_n P_TT (m x t, one BLAS-3 product), var_n = rowdot(Y, H_n).
    fn gate_rays(&self, rays: &mut [RayLin], s: &mut BatchScratch) {
        let candidate = |r: &RayLin| r.status == BeamStatus::Used;
        let m = rays.iter().filter(|r| candidate(r)).count();
        if m == 0 {
            return;
        }
        let t = self.touch(rays, candidate, |r| r.normal, s);
        self.gather(s, t);
        grow(&mut s.hw, m * t);
        let hw = &mut s.hw[..m * t];
        hw.iter_mut().for_each(|v| *v = 0.0);
        for (row, ray) in rays.iter().filter(|r| candidate(r)).enumerate() {
            self.ray_pairs(ray, &ray.normal, &mut s.pairs);
            for &(idx, w) in &s.pairs {
                hw[row + s.mark[idx] as usize * m] += w;
            }
        }
        grow(&mut s.ua, m * t);
        {
            let hm = MatRef::from_column_major_slice(&s.hw[..m * t], m, t);
            let am = MatRef::from_column_major_slice(&s.a[..t * t], t, t);
            let ym = MatMut::from_column_major_slice_mut(&mut s.ua[..m * t], m, t);
            matmul(ym, Accum::Replace, hm, am, 1.0, Par::Seq);
        }
        // rowdot(Y, H_n), a column at a time.
        grow(&mut s.yw, m);
        let hph = &mut s.yw[..m];
        hph.iter_mut().for_each(|v| *v = 0.0);
        for (hc, yc) in s.hw[..m * t].chunks_exact(m).zip(s.ua[..m * t].chunks_exact(m)) {
            for ((o, &h), &y) in hph.iter_mut().zip(hc).zip(yc) {
                *o += h * y;
            }
        }
        for (row, ray) in rays.iter_mut().filter(|r| candidate(r)).enumerate() {
            ray.var_n += hph[row];
            ray.nis = ray.yn * ray.yn / ray.var_n;
            if !(ray.nis <= self.config.gate_chi2) {
                ray.status = BeamStatus::Rejected;
            }
        }
        s.gate_rows = Some(m);
    }

    /// Mark the states that the rows of the rays `keep` selects touch (coefficients `coef`
    /// on the three coordinates; exact zeros touch nothing), numbered in increasing order
    /// into `s.touched` and `s.mark`; returns their count t.
    fn touch(
        &self,
        rays: &[RayLin],
        keep: impl Fn(&RayLin) -> bool,
        coef: impl Fn(&RayLin) -> Vec3,
        s: &mut BatchScratch,
    ) -> usize {
        let n = self.n;
        grow(&mut s.mark, n);
        s.mark[..n].iter_mut().for_each(|m| *m = u32::MAX);
        s.touched.clear();
        for ray in rays.iter().filter(|r| keep(r)) {
            self.ray_pairs(ray, &coef(ray), &mut s.pairs);
            for &(idx, _) in &s.pairs {
                if s.mark[idx] == u32::MAX {
                    s.mark[idx] = 0;
                    s.touched.push(idx);
                }
            }
        }
        s.touched.sort_unstable();
        for (col, &idx) in s.touched.iter().enumerate() {
            s.mark[idx] = col as u32;
        }
        s.touched.len()
    }

    /// P_T = P[:, T] (N x t: row T[j] of the symmetric P is its column) and A = P_TT.
    fn gather(&self, s: &mut BatchScratch, t: usize) {
        let n = self.n;
        grow(&mut s.pt, n * t);
        grow(&mut s.a, t * t);
        for (j, &idx) in s.touched.iter().enumerate() {
            let row = &self.cov[idx * n..(idx + 1) * n];
            s.pt[j * n..(j + 1) * n].copy_from_slice(row);
            for (i, &ii) in s.touched.iter().enumerate() {
                s.a[i + j * t] = row[ii];
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn linearise_ray(
        &mut self,
        i: usize,
        origin: &Vec3,
        dir: &Vec3,
        range: f64,
        sigma: f64,
        last_uv: &mut Option<[f64; 2]>,
    ) -> RayLin {
        if !(range.is_finite() && range > 0.0 && range <= self.config.max_range_m) {
            return RayLin::skipped(BeamStatus::Skipped);
        }
        let len = dot(dir, dir).sqrt();
        if !(len > 0.0) {
            return RayLin::skipped(BeamStatus::Skipped);
        }
        let d = [dir[0] / len, dir[1] / len, dir[2] / len];
        let r_pt = [origin[0] + range * d[0], origin[1] + range * d[1], origin[2] + range * d[2]];
        let mut pr = Projection::failed();
        for start in [self.ray_uv[i], *last_uv].into_iter().flatten() {
            pr = project_from(&self.surface, &r_pt, start[0], start[1], &self.project);
            if pr.converged {
                break;
            }
        }
        if !pr.converged {
            pr = project_cold(&self.surface, &r_pt, &mut self.candidates, &self.project);
        }
        if !pr.converged || !pr.normal[0].is_finite() {
            return RayLin::skipped(BeamStatus::ProjectionFailed);
        }
        self.ray_uv[i] = Some(pr.uv);
        *last_uv = Some(pr.uv);
        let innov = [r_pt[0] - pr.point[0], r_pt[1] - pr.point[1], r_pt[2] - pr.point[2]];
        let nrm = pr.normal;
        let lb = self.surface.local_basis(pr.uv[0], pr.uv[1]);
        let p = self.surface.degree();
        // Sigma_eps = s^2 (rs^2 d d^T + diag(ph^2, ph^2, pv^2) + relief n n^T) as in the
        // sequential update, rs this ray's sigma (or the setting), the relief and position
        // terms tempered for the update and untempered for the gate.
        let scale2 = self.noise_scale * self.noise_scale;
        let rs = if sigma > 0.0 { sigma } else { self.config.range_sigma_m };
        let rs2 = scale2 * rs * rs;
        let ps2 = [
            scale2 * self.config.position_sigma_m.powi(2),
            scale2 * self.config.position_sigma_m.powi(2),
            scale2 * self.config.vertical_sigma().powi(2),
        ];
        let relief = scale2 * self.relief_var;
        let relief_t = relief / self.relief_alpha;
        let pos_t = ps2.map(|v| v / self.nav_alpha);
        let mut noise = [[0.0f64; 3]; 3];
        let mut noise_gate = 0.0;
        for a in 0..3 {
            for b in 0..3 {
                let common = rs2 * d[a] * d[b];
                noise[a][b] = common + if a == b { pos_t[a] } else { 0.0 } + relief_t * nrm[a] * nrm[b];
                let untempered = common + if a == b { ps2[a] } else { 0.0 } + relief * nrm[a] * nrm[b];
                noise_gate += nrm[a] * untempered * nrm[b];
            }
        }
        let mut ray = RayLin {
            status: BeamStatus::Used,
            uv: pr.uv,
            innovation: innov,
            normal: nrm,
            first: [lb.span_u - p, lb.span_v - p],
            bu: lb.bu,
            bv: lb.bv,
            noise,
            yn: dot(&nrm, &innov),
            var_n: f64::NAN,
            nis: f64::NAN,
        };
        ray.var_n = noise_gate;
        ray
    }

    /// The (state, weight) pairs of the row a . (C x) of `ray` (a: coefficients on east,
    /// north, up), in the sequential update's order; coefficients exactly 0 are left out.
    fn ray_pairs(&self, ray: &RayLin, a: &Vec3, out: &mut Vec<(usize, f64)>) {
        out.clear();
        let p = self.surface.degree();
        let nu = self.surface.nu();
        let n_cp = self.n_cp;
        for (dd, &ad) in a.iter().enumerate() {
            if ad == 0.0 {
                continue;
            }
            for bj in 0..=p {
                for ai in 0..=p {
                    let k = (ray.first[0] + ai) + nu * (ray.first[1] + bj);
                    out.push((dd * n_cp + k, ad * ray.bu[ai] * ray.bv[bj]));
                }
            }
            out.push((3 * n_cp + dd, ad));
        }
    }

    /// One update with every `Used` ray of `rays` (their rows, innovations and noise as
    /// linearised), in the information form over the touched states (module documentation).
    fn apply_batch(&mut self, rays: &[RayLin], s: &mut BatchScratch) {
        let model = self.config.model;
        // The touched states T (Point: the whitened rows mix the coordinates, so all three).
        let used = |r: &RayLin| r.status == BeamStatus::Used;
        let m_rows: usize = rays.iter().filter(|r| used(r)).map(|r| model_rows(model, r).1).sum();
        let gated = rays.iter().filter(|r| matches!(r.status, BeamStatus::Used | BeamStatus::Rejected)).count();
        let reuse = model == MeasurementModel::Normal && s.gate_rows == Some(gated);
        s.gate_rows = None;
        if m_rows == 0 {
            return;
        }
        if reuse {
            // The gate's rows H_n over its T (a state only a gated-out ray touched is a zero
            // column, which the QR skips): keep the used rays' rows, whitened, in place.
            let t = s.touched.len();
            grow(&mut s.yw, m_rows);
            let mut r_new = 0;
            let mut keep = std::mem::take(&mut s.pairs);
            keep.clear();
            for ray in rays.iter().filter(|r| matches!(r.status, BeamStatus::Used | BeamStatus::Rejected)) {
                if ray.status == BeamStatus::Used {
                    let wi = normal_whitening(ray);
                    keep.push((1, wi));
                    s.yw[r_new] = ray.yn * wi;
                    r_new += 1;
                } else {
                    keep.push((0, 0.0));
                }
            }
            // Compact column by column: a row's new place is never after its old one.
            for j in 0..t {
                let mut r2 = 0;
                for (r1, &(k, wi)) in keep.iter().enumerate() {
                    if k == 1 {
                        s.hw[r2 + j * m_rows] = s.hw[r1 + j * gated] * wi;
                        r2 += 1;
                    }
                }
            }
            s.pairs = keep;
            self.batch_update(m_rows, t, s);
            return;
        }
        let t = match model {
            MeasurementModel::Normal => self.touch(rays, used, |r| r.normal, s),
            MeasurementModel::Point => self.touch(rays, used, |_| [1.0; 3], s),
        };
        self.gather(s, t);
        // Whitened rows: Normal, h / sigma_n; Point, L_eps^-1 (rows of I), per ray.
        grow(&mut s.hw, m_rows * t);
        grow(&mut s.yw, m_rows);
        let hw = &mut s.hw[..m_rows * t];
        hw.iter_mut().for_each(|v| *v = 0.0);
        let mut row = 0;
        for ray in rays.iter().filter(|r| r.status == BeamStatus::Used) {
            let (coefs, m, y): ([Vec3; 3], usize, Vec3) = match model {
                MeasurementModel::Normal => {
                    let w = normal_whitening(ray);
                    ([ray.normal.map(|v| v * w), [0.0; 3], [0.0; 3]], 1, [ray.yn * w, 0.0, 0.0])
                }
                MeasurementModel::Point => {
                    let li = chol3_inv(&ray.noise);
                    let e = ray.innovation;
                    let y = [0, 1, 2].map(|c| li[c][0] * e[0] + li[c][1] * e[1] + li[c][2] * e[2]);
                    (li, 3, y)
                }
            };
            for c in 0..m {
                self.ray_pairs(ray, &coefs[c], &mut s.pairs);
                for &(idx, w) in &s.pairs {
                    hw[row + s.mark[idx] as usize * m_rows] += w;
                }
                s.yw[row] = y[c];
                row += 1;
            }
        }
        self.batch_update(m_rows, t, s);
    }

    /// The update with the whitened rows `s.hw` (m x t over `s.touched`) and innovations
    /// `s.yw`, P_T and P_TT gathered in `s` (module documentation).
    fn batch_update(&mut self, m_rows: usize, t: usize, s: &mut BatchScratch) {
        let n = self.n;
        // H_w = Q [U; 0] (Householder QR, rank-revealing: faer skips a column whose residual
        // is below rounding) and z = (Q^T y_w)[..r]: r super-observations z = U x_T + w with
        // w ~ N(0, I) carry exactly the ping's information (U^T U = J, U^T z = g), and
        // neither U nor z squares the rows' conditioning.
        let size = m_rows.min(t);
        let bs = qr::factor::recommended_block_size::<f64>(m_rows, t);
        grow(&mut s.qcoeff, bs * size);
        let req = StackReq::any_of(&[
            qr::factor::qr_in_place_scratch::<f64>(m_rows, t, bs, Par::Seq, Default::default()),
            householder::apply_block_householder_sequence_transpose_on_the_left_in_place_scratch::<f64>(m_rows, bs, 1),
            llt::factor::cholesky_in_place_scratch::<f64>(t, Par::Seq, Default::default()),
        ]);
        if s.stack.as_ref().is_none_or(|b| b.len() < req.unaligned_bytes_required()) {
            s.stack = Some(MemBuffer::new(req.and(StackReq::new::<u8>(req.unaligned_bytes_required()))));
        }
        let buf = s.stack.as_mut().expect("allocated above");
        let r = {
            let hwm = MatMut::from_column_major_slice_mut(&mut s.hw[..m_rows * t], m_rows, t);
            let qc = MatMut::from_column_major_slice_mut(&mut s.qcoeff[..bs * size], bs, size);
            qr::factor::qr_in_place(hwm, qc, Par::Seq, MemStack::new(buf), Default::default()).rank
        };
        if r == 0 {
            return;
        }
        {
            let basis = MatRef::from_column_major_slice(&s.hw[..m_rows * t], m_rows, t).subcols(0, size);
            let qc = MatRef::from_column_major_slice(&s.qcoeff[..bs * size], bs, size);
            let ywm = MatMut::from_column_major_slice_mut(&mut s.yw[..m_rows], m_rows, 1);
            householder::apply_block_householder_sequence_transpose_on_the_left_in_place_with_conj(
                basis,
                qc,
                Conj::Yes,
                ywm,
                Par::Seq,
                MemStack::new(buf),
            );
        }
        // U (r x t): the upper triangle of the factored rows 0..r.
        grow(&mut s.u, r * t);
        for c in 0..t {
            for k in 0..r {
                s.u[k + c * r] = if c >= k { s.hw[k + c * m_rows] } else { 0.0 };
            }
        }
        // S = I + U A U^T = L_S L_S^T (r x r; eigenvalues >= 1).
        grow(&mut s.ua, r * t);
        grow(&mut s.c, r * r);
        {
            let um = MatRef::from_column_major_slice(&s.u[..r * t], r, t);
            let am = MatRef::from_column_major_slice(&s.a[..t * t], t, t);
            let uam = MatMut::from_column_major_slice_mut(&mut s.ua[..r * t], r, t);
            matmul(uam, Accum::Replace, um, am, 1.0, Par::Seq);
            let uam = MatRef::from_column_major_slice(&s.ua[..r * t], r, t);
            let cm = MatMut::from_column_major_slice_mut(&mut s.c[..r * r], r, r);
            triangular::matmul(
                cm,
                BlockStructure::TriangularLower,
                Accum::Replace,
                uam,
                BlockStructure::Rectangular,
                um.transpose(),
                BlockStructure::Rectangular,
                1.0,
                Par::Seq,
            );
        }
        for k in 0..r {
            s.c[k + k * r] += 1.0;
        }
        {
            let cm = MatMut::from_column_major_slice_mut(&mut s.c[..r * r], r, r);
            if llt::factor::cholesky_in_place(cm, Default::default(), Par::Seq, MemStack::new(buf), Default::default())
                .is_err()
            {
                // S >= I for any PSD P: only a covariance that has lost its PSD beyond
                // rounding gets here; the ping is then not used.
                return;
            }
        }
        // F^T = L_S^-1 U in place (F = U^T L_S^-T, t x r) and z <- L_S^-1 z.
        {
            let ls = MatRef::from_column_major_slice(&s.c[..r * r], r, r);
            let um = MatMut::from_column_major_slice_mut(&mut s.u[..r * t], r, t);
            solve_lower_triangular_in_place(ls, um, Par::Seq);
            let zm = MatMut::from_column_major_slice_mut(&mut s.yw[..r], r, 1);
            solve_lower_triangular_in_place(ls, zm, Par::Seq);
        }
        // M = P_T F (N x r); x += M z; P -= M M^T (lower triangle, then mirrored).
        grow(&mut s.m, n * r);
        {
            let ptm = MatRef::from_column_major_slice(&s.pt[..n * t], n, t);
            let ftm = MatRef::from_column_major_slice(&s.u[..r * t], r, t);
            let mm = MatMut::from_column_major_slice_mut(&mut s.m[..n * r], n, r);
            matmul(mm, Accum::Replace, ptm, ftm.transpose(), 1.0, Par::Seq);
        }
        let mm = MatRef::from_column_major_slice(&s.m[..n * r], n, r);
        {
            let xm = MatMut::from_column_major_slice_mut(&mut self.x[..], n, 1);
            let zm = MatRef::from_column_major_slice(&s.yw[..r], r, 1);
            matmul(xm, Accum::Add, mm, zm, 1.0, Par::Seq);
        }
        {
            let pm = MatMut::from_column_major_slice_mut(&mut self.cov[..], n, n);
            triangular::matmul(
                pm,
                BlockStructure::TriangularLower,
                Accum::Add,
                mm,
                BlockStructure::Rectangular,
                mm.transpose(),
                BlockStructure::Rectangular,
                -1.0,
                Par::Seq,
            );
        }
        mirror_lower(&mut self.cov, n);
        for i in 0..n {
            let d = &mut self.cov[i * n + i];
            if *d < self.floor[i] {
                *d = self.floor[i];
                self.stats.diagonal_floored += 1;
            }
        }
        self.refresh_surface();
    }

    /// The sequential per-ray update with the rows of `rays` as given (a fixed linearisation):
    /// each `Used` ray in order, P H^T S^-1 with its own (1 or 3)-row block, the covariance
    /// downdated before the next ray reads it. The reference the batch update is tested
    /// against.
    #[cfg(test)]
    fn update_linear_sequential(&mut self, rays: &[RayLin]) {
        let n = self.n;
        let model = self.config.model;
        let mut pairs = Vec::new();
        // The rows are linear in the state (C x = S(u, v) at fixed (u, v)), so each ray's
        // innovation at the current state is its linearised one less C (x - x0).
        let x0 = self.x.clone();
        for ray in rays.iter().filter(|r| r.status == BeamStatus::Used) {
            let (coefs, m) = model_rows(model, ray);
            let (y, s_noise): (Vec<f64>, Vec<Vec<f64>>) = match model {
                MeasurementModel::Normal => {
                    let nrm = ray.normal;
                    let mut v = 0.0;
                    for a in 0..3 {
                        for b in 0..3 {
                            v += nrm[a] * ray.noise[a][b] * nrm[b];
                        }
                    }
                    (vec![ray.yn], vec![vec![v]])
                }
                MeasurementModel::Point => (ray.innovation.to_vec(), ray.noise.iter().map(|r| r.to_vec()).collect()),
            };
            // PHt columns and S = H P H^T + Sigma.
            let mut rows: Vec<Vec<(usize, f64)>> = Vec::new();
            let mut pht = vec![vec![0.0; n]; m];
            for c in 0..m {
                self.ray_pairs(ray, &coefs[c], &mut pairs);
                for &(idx, w) in &pairs {
                    for (o, &v) in pht[c].iter_mut().zip(&self.cov[idx * n..(idx + 1) * n]) {
                        *o += w * v;
                    }
                }
                rows.push(pairs.clone());
            }
            let y: Vec<f64> = (0..m)
                .map(|a| y[a] - rows[a].iter().map(|&(idx, w)| w * (self.x[idx] - x0[idx])).sum::<f64>())
                .collect();
            let mut s = vec![vec![0.0; m]; m];
            for a in 0..m {
                for b in 0..m {
                    s[a][b] = rows[a].iter().map(|&(idx, w)| w * pht[b][idx]).sum::<f64>() + s_noise[a][b];
                }
            }
            // S^-1 by Gauss-Jordan (m <= 3).
            let mut inv = vec![vec![0.0; m]; m];
            let mut aug = s.clone();
            for (a, row) in inv.iter_mut().enumerate() {
                row[a] = 1.0;
            }
            for col in 0..m {
                let piv = aug[col][col];
                for j in 0..m {
                    aug[col][j] /= piv;
                    inv[col][j] /= piv;
                }
                for r2 in 0..m {
                    if r2 != col {
                        let f = aug[r2][col];
                        for j in 0..m {
                            aug[r2][j] -= f * aug[col][j];
                            inv[r2][j] -= f * inv[col][j];
                        }
                    }
                }
            }
            // K = PHt S^-1 (N x m); x += K y; P -= K (PHt)^T.
            let k: Vec<Vec<f64>> =
                (0..m).map(|b| (0..n).map(|i| (0..m).map(|a| pht[a][i] * inv[a][b]).sum()).collect()).collect();
            for i in 0..n {
                self.x[i] += (0..m).map(|b| k[b][i] * y[b]).sum::<f64>();
            }
            for i in 0..n {
                for j in 0..n {
                    let d: f64 = (0..m).map(|b| k[b][i] * pht[b][j]).sum();
                    self.cov[i * n + j] -= d;
                }
            }
        }
        self.refresh_surface();
    }
}

/// The normal model's whitening of a ray's row: 1 / sqrt(n^T Sigma_eps n), its noise as
/// linearised (tempered) along its normal.
fn normal_whitening(ray: &RayLin) -> f64 {
    let nrm = ray.normal;
    let mut var = 0.0;
    for a in 0..3 {
        for b in 0..3 {
            var += nrm[a] * ray.noise[a][b] * nrm[b];
        }
    }
    1.0 / var.max(1e-300).sqrt()
}

/// Copy the lower triangle of the column-major n x n `a` onto its upper triangle (for the
/// row-major symmetric storage either reading is the same matrix). Columns i of the upper
/// triangle are written eight at a time from the cache line of column j that holds them.
fn mirror_lower(a: &mut [f64], n: usize) {
    const B: usize = 8;
    for ib in (0..n).step_by(B) {
        let ie = (ib + B).min(n);
        let (head, tail) = a.split_at_mut(ib * n);
        for j in 0..ib {
            let src = &head[j * n + ib..j * n + ie];
            for (q, &v) in src.iter().enumerate() {
                tail[q * n + j] = v;
            }
        }
        for j in ib..ie {
            for i in j + 1..ie {
                tail[(i - ib) * n + j] = tail[(j - ib) * n + i];
            }
        }
    }
}

#[cfg(test)]
mod tests;
