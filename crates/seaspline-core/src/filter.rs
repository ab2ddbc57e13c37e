//! The spline Kalman filter (paper sec. 3.2, eqs. 5-9) with the vehicle-position bias.
//!
//! State `x = [vec(Px); vec(Py); vec(Pz); B]`, N = 3 nu nv + 3 (vec: u index fastest). The
//! terrain in the navigation frame is the effective surface with control points P + B.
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

use std::fmt;

use crate::project::{project_from, Candidates, ProjectOptions};
use crate::surface::{dot, SplineSurface, Vec3};

/// Which measurement equation the update uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeasurementModel {
    /// The paper's 3-D point model (eqs. 6-9).
    Point,
    /// Its component along the surface normal (1-D, consistent).
    Normal,
}

/// Filter settings. Distances in metres, time in seconds.
#[derive(Debug, Clone, Copy)]
pub struct FilterConfig {
    /// Prior sigma of control-point east/north, metres.
    pub sigma_xy_m: f64,
    /// Prior sigma of control-point height, metres.
    pub sigma_z_m: f64,
    /// Prior sigma of each bias component, metres.
    pub sigma_bias_m: f64,
    /// Bias random walk, metres per sqrt(second).
    pub bias_walk_m_per_sqrt_s: f64,
    /// Range noise sigma along the beam, metres.
    pub range_sigma_m: f64,
    /// Horizontal (east, north) position noise sigma: navigation error, metres.
    pub position_sigma_m: f64,
    /// Vertical position noise sigma: depth-sensor error plus terrain relief finer than the
    /// knots (rocks), metres.
    pub vertical_sigma_m: f64,
    /// Gate on the normal innovation's NIS (1 dof chi-square threshold).
    pub gate_chi2: f64,
    /// Prior correlation length in control-point spacings (0 = diagonal prior).
    pub prior_correlation_spacings: f64,
    /// Ranges above this are skipped, metres.
    pub max_range_m: f64,
    /// Measurement model.
    pub model: MeasurementModel,
    /// After this many consecutive pings in which the gate rejects most beams, the map (not
    /// the DVL) is taken to be wrong there: the rejected beams' control points get their height
    /// variance raised to explain the innovations, and the beams are used. 0 = never.
    pub relock_pings: u32,
}

impl Default for FilterConfig {
    fn default() -> Self {
        Self {
            sigma_xy_m: 0.5,
            sigma_z_m: 2.0,
            sigma_bias_m: 1.0,
            bias_walk_m_per_sqrt_s: 0.0,
            range_sigma_m: 0.05,
            position_sigma_m: 0.5,
            vertical_sigma_m: 0.5,
            gate_chi2: 16.0,
            prior_correlation_spacings: 1.0,
            max_range_m: 200.0,
            model: MeasurementModel::Normal,
            relock_pings: 5,
        }
    }
}

/// What is wrong with a filter's construction or an update's input.
#[derive(Debug, Clone, PartialEq)]
pub enum FilterError {
    /// A configuration value out of range.
    Config { name: &'static str, value: f64 },
    /// A state or covariance of the wrong size.
    Size { name: &'static str, expected: usize, got: usize },
    /// A non-finite number in an input.
    NonFinite { name: &'static str, index: usize, value: f64 },
    /// The prior covariance is not symmetric positive semi-definite on its diagonal.
    Covariance { index: usize, value: f64 },
    /// Directions and ranges of different lengths.
    Beams { directions: usize, ranges: usize },
    /// Time step negative or not finite.
    TimeStep { dt_s: f64 },
}

impl fmt::Display for FilterError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Config { name, value } => write!(f, "{name} = {value} is out of range"),
            Self::Size { name, expected, got } => write!(f, "{name} must have {expected} entries, got {got}"),
            Self::NonFinite { name, index, value } => write!(f, "{name}[{index}] is not finite ({value})"),
            Self::Covariance { index, value } => {
                write!(f, "covariance diagonal entry {index} is negative or not finite ({value})")
            }
            Self::Beams { directions, ranges } => {
                write!(f, "got {directions} beam directions but {ranges} ranges")
            }
            Self::TimeStep { dt_s } => write!(f, "dt_s must be finite and >= 0, got {dt_s}"),
        }
    }
}

impl std::error::Error for FilterError {}

/// What happened to one beam.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BeamStatus {
    /// Used in the update.
    Used = 0,
    /// Skipped: no bottom lock (NaN, <= 0) or beyond the maximum range.
    Skipped = 1,
    /// Rejected by the innovation gate.
    Rejected = 2,
    /// Skipped: the projection onto the surface did not converge.
    ProjectionFailed = 3,
}

/// Per-beam outcome of an update.
#[derive(Debug, Clone, Copy)]
pub struct BeamReport {
    pub status: BeamStatus,
    /// Parameters of the projected beam hit (NaN if skipped).
    pub uv: [f64; 2],
    /// R - S(u, v), metres (NaN if skipped).
    pub innovation: Vec3,
    /// Normal innovation squared over its predicted variance (1 dof; NaN if skipped).
    pub nis: f64,
}

impl BeamReport {
    fn skipped(status: BeamStatus) -> Self {
        Self { status, uv: [f64::NAN; 2], innovation: [f64::NAN; 3], nis: f64::NAN }
    }
}

/// Counters over the filter's life.
#[derive(Debug, Clone, Copy, Default)]
pub struct FilterStats {
    pub used: u64,
    pub skipped: u64,
    pub rejected: u64,
    pub projection_failed: u64,
    /// Covariance diagonal entries floored to stay positive.
    pub diagonal_floored: u64,
    /// Pings whose rejected beams were re-admitted after a run of rejections (`relock_pings`).
    pub relocks: u64,
}

/// The spline terrain Kalman filter.
#[derive(Debug, Clone)]
pub struct SplineTerrainFilter {
    config: FilterConfig,
    /// Effective surface (control points P + B), kept in step with the state.
    pub(crate) surface: SplineSurface,
    pub(crate) n_cp: usize,
    pub(crate) n: usize,
    x: Vec<f64>,
    /// Full symmetric storage, row-major n x n.
    pub(crate) cov: Vec<f64>,
    /// Diagonal floor per state (a tiny fraction of the prior variance).
    floor: Vec<f64>,
    beam_uv: Vec<Option<[f64; 2]>>,
    pub(crate) candidates: Candidates,
    pub(crate) project: ProjectOptions,
    stats: FilterStats,
    /// Warm start and held heading of the orientation command.
    pub(crate) command_uv: Option<[f64; 2]>,
    pub(crate) last_heading_rad: Option<f64>,
    // Scratch: pending downdate columns (n each), column-major, and per-beam work.
    pending: Vec<f64>,
    n_pending: usize,
    /// Consecutive pings in which the gate rejected most beams.
    rejected_run: u32,
    pht: Vec<f64>,
    pairs: Vec<(usize, f64)>,
}

fn check_config(c: &FilterConfig) -> Result<(), FilterError> {
    let checks = [
        ("sigma_xy_m", c.sigma_xy_m, true),
        ("sigma_z_m", c.sigma_z_m, false),
        ("sigma_bias_m", c.sigma_bias_m, true),
        ("bias_walk_m_per_sqrt_s", c.bias_walk_m_per_sqrt_s, true),
        ("range_sigma_m", c.range_sigma_m, true),
        ("position_sigma_m", c.position_sigma_m, true),
        ("vertical_sigma_m", c.vertical_sigma_m, true),
        ("prior_correlation_spacings", c.prior_correlation_spacings, true),
    ];
    for (name, value, zero_ok) in checks {
        if !value.is_finite() || value < 0.0 || (!zero_ok && value == 0.0) {
            return Err(FilterError::Config { name, value });
        }
    }
    if !(c.gate_chi2 > 0.0) {
        return Err(FilterError::Config { name: "gate_chi2", value: c.gate_chi2 });
    }
    if !(c.max_range_m > 0.0) {
        return Err(FilterError::Config { name: "max_range_m", value: c.max_range_m });
    }
    if c.range_sigma_m == 0.0 && c.position_sigma_m == 0.0 && c.vertical_sigma_m == 0.0 {
        return Err(FilterError::Config { name: "range_sigma_m", value: 0.0 });
    }
    Ok(())
}

/// True when every rejected beam of a ping is off the map on the same side: the map is too
/// high or too low there (a depth change it has not followed), not tilted against the beams
/// (an attitude error) or hit by a fish in one beam.
fn rejected_agree(reports: &[BeamReport]) -> bool {
    let mut sign = 0.0f64;
    for r in reports.iter().filter(|r| r.status == BeamStatus::Rejected) {
        let s = r.innovation[2].signum();
        if sign == 0.0 {
            sign = s;
        } else if s != sign {
            return false;
        }
    }
    true
}

/// Prior covariance of the paper's state: per coordinate a squared-exponential kernel over
/// control-point index distance (`corr` spacings; 0 = diagonal), and sigma_bias^2 I for B.
pub fn prior_covariance(nu: usize, nv: usize, config: &FilterConfig) -> Vec<f64> {
    let n_cp = nu * nv;
    let n = 3 * n_cp + 3;
    let mut cov = vec![0.0; n * n];
    let corr = config.prior_correlation_spacings;
    let sig = [config.sigma_xy_m, config.sigma_xy_m, config.sigma_z_m];
    for (d, s) in sig.iter().enumerate() {
        let var = s * s;
        if var == 0.0 {
            continue;
        }
        for k in 0..n_cp {
            let (i, j) = ((k % nu) as f64, (k / nu) as f64);
            for k2 in 0..n_cp {
                let rho = if corr > 0.0 {
                    let (i2, j2) = ((k2 % nu) as f64, (k2 / nu) as f64);
                    let r2 = ((i - i2).powi(2) + (j - j2).powi(2)) / (corr * corr);
                    if r2 > 60.0 {
                        0.0
                    } else {
                        (-0.5 * r2).exp()
                    }
                } else if k == k2 {
                    1.0
                } else {
                    0.0
                };
                cov[(d * n_cp + k) * n + d * n_cp + k2] = var * rho;
            }
        }
    }
    for d in 0..3 {
        let b = 3 * n_cp + d;
        cov[b * n + b] = config.sigma_bias_m * config.sigma_bias_m;
    }
    cov
}

/// Prior mean of the state: the surface's control points as P, bias zero.
pub fn prior_state(surface: &SplineSurface) -> Vec<f64> {
    let n_cp = surface.nu() * surface.nv();
    let mut x = vec![0.0; 3 * n_cp + 3];
    for (k, c) in surface.control_points().iter().enumerate() {
        for d in 0..3 {
            x[d * n_cp + k] = c[d];
        }
    }
    x
}

impl SplineTerrainFilter {
    /// A filter whose prior mean is `surface` (bias zero) and prior covariance
    /// [`prior_covariance`] of `config`.
    pub fn new(surface: SplineSurface, config: FilterConfig) -> Result<Self, FilterError> {
        check_config(&config)?;
        let cov = prior_covariance(surface.nu(), surface.nv(), &config);
        let x = prior_state(&surface);
        Self::from_state(surface, config, x, cov)
    }

    /// A filter from a full state `x` (N,) and covariance `cov` (N * N, row-major); the
    /// surface supplies knots and degree (its control points are replaced by P + B).
    pub fn from_state(
        surface: SplineSurface,
        config: FilterConfig,
        x: Vec<f64>,
        cov: Vec<f64>,
    ) -> Result<Self, FilterError> {
        check_config(&config)?;
        let n_cp = surface.nu() * surface.nv();
        let n = 3 * n_cp + 3;
        if x.len() != n {
            return Err(FilterError::Size { name: "state", expected: n, got: x.len() });
        }
        if cov.len() != n * n {
            return Err(FilterError::Size { name: "covariance", expected: n * n, got: cov.len() });
        }
        if let Some((index, &value)) = x.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(FilterError::NonFinite { name: "state", index, value });
        }
        if let Some((index, &value)) = cov.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(FilterError::NonFinite { name: "covariance", index, value });
        }
        for i in 0..n {
            let value = cov[i * n + i];
            if value < 0.0 {
                return Err(FilterError::Covariance { index: i, value });
            }
        }
        let floor: Vec<f64> = (0..n).map(|i| 1e-12 * cov[i * n + i].max(1e-12)).collect();
        let project = ProjectOptions::default();
        let candidates = Candidates::new(&surface, &project);
        let mut f = Self {
            config,
            surface,
            n_cp,
            n,
            x,
            cov,
            floor,
            beam_uv: Vec::new(),
            candidates,
            project,
            stats: FilterStats::default(),
            command_uv: None,
            last_heading_rad: None,
            pending: Vec::new(),
            n_pending: 0,
            rejected_run: 0,
            pht: vec![0.0; 3 * n],
            pairs: Vec::with_capacity(64),
        };
        f.refresh_surface();
        Ok(f)
    }

    pub fn config(&self) -> &FilterConfig {
        &self.config
    }
    /// The effective surface (control points P + B) in the navigation frame.
    pub fn surface(&self) -> &SplineSurface {
        &self.surface
    }
    /// State (N,).
    pub fn state(&self) -> &[f64] {
        &self.x
    }
    /// Covariance, row-major N x N.
    pub fn covariance(&self) -> &[f64] {
        &self.cov
    }
    pub fn n_states(&self) -> usize {
        self.n
    }
    /// Bias B, metres.
    pub fn bias(&self) -> Vec3 {
        let b = 3 * self.n_cp;
        [self.x[b], self.x[b + 1], self.x[b + 2]]
    }
    pub fn stats(&self) -> FilterStats {
        self.stats
    }

    /// Rebuild the effective surface's control points P + B from the state.
    fn refresh_surface(&mut self) {
        let b = self.bias();
        let n_cp = self.n_cp;
        let ctrl: Vec<Vec3> =
            (0..n_cp).map(|k| [self.x[k] + b[0], self.x[n_cp + k] + b[1], self.x[2 * n_cp + k] + b[2]]).collect();
        // The state stays finite (inputs are checked), so this cannot fail.
        let _ = self.surface.set_control_points(&ctrl);
    }

    /// Time update: bias random walk over `dt_s`; nothing else moves.
    pub fn predict(&mut self, dt_s: f64) -> Result<(), FilterError> {
        if !(dt_s.is_finite() && dt_s >= 0.0) {
            return Err(FilterError::TimeStep { dt_s });
        }
        let q = self.config.bias_walk_m_per_sqrt_s.powi(2) * dt_s;
        if q > 0.0 {
            let n = self.n;
            for d in 0..3 {
                let b = 3 * self.n_cp + d;
                self.cov[b * n + b] += q;
            }
        }
        Ok(())
    }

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

    /// True when the ping's hits lie on one plane to within the measurement noise (at least
    /// three beams with lock): the DVL sees a coherent bottom, so a disagreement with the map
    /// is the map's. Fish, grazing beams and bad attitude do not pass.
    fn ping_is_coherent(&self, position: &Vec3, directions: &[Vec3], ranges_m: &[f64]) -> bool {
        let pts = crate::command::beam_hits(position, directions, ranges_m, self.config.max_range_m);
        if pts.len() < 3 {
            return false;
        }
        let Some((normal, centroid)) = crate::command::plane_normal(&pts) else { return false };
        if pts.len() == 3 {
            return true;
        }
        let ss: f64 = pts
            .iter()
            .map(|q| dot(&normal, &[q[0] - centroid[0], q[1] - centroid[1], q[2] - centroid[2]]).powi(2))
            .sum();
        let rms = (ss / (pts.len() - 3) as f64).sqrt();
        let c = &self.config;
        rms <= 3.0 * (c.range_sigma_m.powi(2) + c.vertical_sigma_m.powi(2)).sqrt()
    }

    /// Re-admit this ping's rejected beams: raise the height variance of the control points
    /// under each so that its innovation becomes a one-sigma one, then update with it. Adding
    /// a non-negative diagonal keeps P positive semi-definite.
    fn relock(&mut self, position: &Vec3, directions: &[Vec3], ranges_m: &[f64], reports: &mut [BeamReport]) {
        let n = self.n;
        let p = self.surface.degree();
        let nu = self.surface.nu();
        for rep in reports.iter().filter(|r| r.status == BeamStatus::Rejected) {
            let [u, v] = rep.uv;
            let Some(nrm) = self.surface.normal_up(u, v) else { continue };
            let yn = dot(&nrm, &rep.innovation);
            let var_n = yn * yn / rep.nis;
            let lb = self.surface.local_basis(u, v);
            let mut w2 = 0.0;
            for bj in 0..=p {
                for ai in 0..=p {
                    w2 += (lb.bu[ai] * lb.bv[bj]).powi(2);
                }
            }
            let gain = w2 * nrm[2] * nrm[2];
            if !(gain > 1e-6 && yn * yn > var_n) {
                continue;
            }
            // Not capped at the prior variance: a lock-out means that prior was overconfident.
            let delta = (yn * yn - var_n) / gain;
            for bj in 0..=p {
                for ai in 0..=p {
                    let k = 2 * self.n_cp + (lb.span_u - p + ai) + nu * (lb.span_v - p + bj);
                    self.cov[k * n + k] += delta;
                }
            }
        }
        self.n_pending = 0;
        for (b, rep) in reports.iter_mut().enumerate() {
            if rep.status != BeamStatus::Rejected {
                continue;
            }
            let again = self.update_beam(b, position, &directions[b], ranges_m[b]);
            if again.status == BeamStatus::Used {
                self.stats.rejected -= 1;
                self.stats.used += 1;
            }
            *rep = again;
        }
        self.apply_pending();
        self.stats.relocks += 1;
    }

    fn update_beam(&mut self, b: usize, position: &Vec3, dir: &Vec3, range: f64) -> BeamReport {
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
                    crate::project::project_cold(&self.surface, &r_pt, &mut self.candidates, &self.project)
                }
            }
            None => crate::project::project_cold(&self.surface, &r_pt, &mut self.candidates, &self.project),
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
            self.config.vertical_sigma_m.powi(2),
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
    fn apply_pending(&mut self) {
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

    /// Covariance entries for the given state indices, row-major (len^2), into `out`.
    pub fn covariance_block(&self, idx: &[usize], out: &mut Vec<f64>) {
        out.clear();
        for &i in idx {
            for &j in idx {
                out.push(self.cov[i * self.n + j]);
            }
        }
    }

    /// State index of coordinate `d` of control point `k` (u index fastest).
    pub fn index(&self, d: usize, k: usize) -> usize {
        d * self.n_cp + k
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::surface::tests::height_field;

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

    /// Four 30-degree Janus beams at a vehicle 15 m above a flat bottom at `bottom_z`.
    fn janus_ping(x: f64, y: f64, bottom_z: f64, tilt_sign: [f64; 4]) -> (Vec3, Vec<Vec3>, Vec<f64>) {
        let (s, c) = (30f64.to_radians().sin(), 30f64.to_radians().cos());
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let dirs: Vec<Vec3> = [[h, h], [h, -h], [-h, -h], [-h, h]].iter().map(|a| [s * a[0], s * a[1], -c]).collect();
        let pos = [x, y, bottom_z + 15.0];
        // tilt_sign moves each beam's hit up (+) or down (-) by 1 m: a tilted bottom if mixed.
        let ranges = tilt_sign.iter().map(|t| (15.0 - t) / c).collect();
        (pos, dirs, ranges)
    }

    #[test]
    fn relock_ends_a_gate_lock_out_only_for_a_coherent_one_sided_miss() {
        let prior = height_field(6, 6, 60.0, 60.0, |_, _| -30.0);
        let cfg = FilterConfig {
            sigma_z_m: 0.2,
            sigma_xy_m: 0.05,
            sigma_bias_m: 0.01,
            position_sigma_m: 0.05,
            vertical_sigma_m: 0.05,
            ..Default::default()
        };
        // The bottom is 3 m above the prior everywhere: every beam is gated out at first.
        let mut f = SplineTerrainFilter::new(prior.clone(), cfg).unwrap();
        for i in 0..30 {
            let (pos, dirs, r) = janus_ping(20.0 + 0.2 * i as f64, 30.0, -27.0, [0.0; 4]);
            f.update(&pos, &dirs, &r).unwrap();
        }
        assert!(f.stats().relocks >= 1, "{:?}", f.stats());
        // Under the last ping's four hits (8.66 m from the vehicle along the beam azimuths).
        let off = 8.66 * std::f64::consts::FRAC_1_SQRT_2;
        for (dx, dy) in [(off, off), (off, -off), (-off, -off), (-off, off)] {
            let z = f.surface().point((25.8 + dx) / 60.0, (30.0 + dy) / 60.0)[2];
            assert!((z + 27.0).abs() < 0.1, "{z} {:?}", f.stats());
        }
        // Without relock the map stays put.
        let mut g = SplineTerrainFilter::new(prior.clone(), FilterConfig { relock_pings: 0, ..cfg }).unwrap();
        for i in 0..30 {
            let (pos, dirs, r) = janus_ping(20.0 + 0.2 * i as f64, 30.0, -27.0, [0.0; 4]);
            g.update(&pos, &dirs, &r).unwrap();
        }
        assert_eq!(g.stats().used, 0);
        // Misses on both sides of the map (a tilt, as from bad attitude): no relock.
        let mut h = SplineTerrainFilter::new(prior, cfg).unwrap();
        for i in 0..30 {
            let (pos, dirs, r) = janus_ping(20.0 + 0.2 * i as f64, 30.0, -30.0, [2.0, 2.0, -2.0, -2.0]);
            h.update(&pos, &dirs, &r).unwrap();
        }
        assert_eq!(h.stats().relocks, 0, "{:?}", h.stats());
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
