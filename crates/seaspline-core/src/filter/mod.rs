//! The spline Kalman filter (paper sec. 3.2, eqs. 5-9) with the vehicle-position bias.
//!
//! State `x = [vec(Px); vec(Py); vec(Pz); B]`, N = 3 nu nv + 3 (vec: u index fastest). The
//! terrain in the navigation frame is the effective surface with control points P + B.
//!
//! - [`config`]: the settings, each declared once, and [`FilterError`];
//! - [`prior`]: the prior mean and covariance built from the settings;
//! - `update.rs`: the measurement update with one ping (eqs. 6-9), beam after beam;
//! - `batch.rs`: every ray of one ping (a multibeam swath) in one update, in the information
//!   form over the touched states;
//! - `relock.rs`: re-learning the map where the gate has locked the beams out;
//! - this file: the filter's state, its accessors and the time update.
//!
//! The orientation command lives in `guidance` and reads the filter through
//! [`SplineTerrainFilter::surface`], [`SplineTerrainFilter::covariance_block`] and
//! [`SplineTerrainFilter::index`]; nothing here depends on it.

mod batch;
pub mod config;
pub mod prior;
mod relock;
mod update;

pub use config::{FilterConfig, FilterError, MeasurementModel, Rule, SettingKind, SettingSpec, SettingValue, SETTINGS};
pub use prior::{prior_covariance, prior_state};

use crate::geom::Vec3;
use crate::spline::project::{Candidates, ProjectOptions};
use crate::spline::SplineSurface;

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
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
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

/// A filter's between-ping bookkeeping (see [`SplineTerrainFilter::continuation`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FilterContinuation {
    /// Per beam, the (u, v) of its last projected hit (Newton warm start).
    pub beam_uv: Vec<Option<[f64; 2]>>,
    /// Per ray of the batch update, the (u, v) of its last projected hit (its warm start).
    pub ray_uv: Vec<Option<[f64; 2]>>,
    /// Consecutive pings in which the gate locked out half the beams or more (`update.rs`).
    pub rejected_run: u32,
    /// Per state, the covariance diagonal floor.
    pub floor: Vec<f64>,
    pub stats: FilterStats,
    /// The relief variance in use (adaptive or fixed), m^2.
    pub relief_var_m2: f64,
    /// The adaptive estimate's factor on the position noise, in [noise_scale_min, 1].
    pub noise_scale: f64,
    /// The transducer position of the last update (for the relief noise's tempering), m.
    pub last_position: Option<Vec3>,
}

/// The spline terrain Kalman filter.
#[derive(Debug, Clone)]
pub struct SplineTerrainFilter {
    config: FilterConfig,
    /// Effective surface (control points P + B), kept in step with the state.
    surface: SplineSurface,
    n_cp: usize,
    n: usize,
    x: Vec<f64>,
    /// Full symmetric storage, row-major n x n.
    cov: Vec<f64>,
    /// Diagonal floor per state (a tiny fraction of the prior variance).
    floor: Vec<f64>,
    beam_uv: Vec<Option<[f64; 2]>>,
    /// Per ray of the batch update (`batch.rs`), its last (u, v).
    ray_uv: Vec<Option<[f64; 2]>>,
    /// Cold-start candidate grid, sampled from the surface the filter was built with.
    candidates: Candidates,
    project: ProjectOptions,
    stats: FilterStats,
    // Scratch: pending downdate columns (n each), column-major, and per-beam work.
    pending: Vec<f64>,
    n_pending: usize,
    /// Consecutive pings in which the gate locked out half the beams or more (`update.rs`).
    rejected_run: u32,
    pht: Vec<f64>,
    pairs: Vec<(usize, f64)>,
    /// Relief variance (adaptive estimate or the fixed setting), m^2.
    relief_var: f64,
    /// This ping's tempering of the relief variance, in (0, 1].
    relief_alpha: f64,
    /// The adaptive estimate's factor on the position noise, in [noise_scale_min, 1].
    noise_scale: f64,
    /// This ping's tempering of the position noise, in (0, 1].
    nav_alpha: f64,
    last_position: Option<Vec3>,
    /// The batch update's scratch (`batch.rs`).
    batch: batch::BatchScratch,
}

impl SplineTerrainFilter {
    /// A filter whose prior mean is `surface` (bias zero) and prior covariance
    /// [`prior_covariance`] of `config`.
    pub fn new(surface: SplineSurface, config: FilterConfig) -> Result<Self, FilterError> {
        config.validate()?;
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
        config.validate()?;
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
            ray_uv: Vec::new(),
            candidates,
            project,
            stats: FilterStats::default(),
            pending: Vec::new(),
            n_pending: 0,
            rejected_run: 0,
            pht: vec![0.0; 3 * n],
            pairs: Vec::with_capacity(64),
            relief_var: config.relief_sigma_m.min(config.relief_sigma_max_m).powi(2),
            relief_alpha: 1.0,
            noise_scale: 1.0,
            nav_alpha: 1.0,
            last_position: None,
            batch: batch::BatchScratch::default(),
        };
        f.refresh_surface();
        Ok(f)
    }

    /// The settings.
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
    /// Number of states N = 3 nu nv + 3.
    pub fn n_states(&self) -> usize {
        self.n
    }
    /// Bias B, metres.
    pub fn bias(&self) -> Vec3 {
        let b = 3 * self.n_cp;
        [self.x[b], self.x[b + 1], self.x[b + 2]]
    }
    /// Counters over the filter's life.
    pub fn stats(&self) -> FilterStats {
        self.stats
    }
    /// The adaptive estimate's factor on the position noise (1 = the stated sigmas).
    pub fn noise_scale(&self) -> f64 {
        self.noise_scale
    }
    /// The relief sigma in use (the adaptive estimate, or `relief_sigma_m`), metres.
    pub fn relief_sigma(&self) -> f64 {
        self.relief_var.sqrt()
    }

    /// The cold-start candidate grid the beams are projected from when they have no warm
    /// start: sampled once from the surface the filter was built with (before P + B is
    /// written into it) and not refreshed as the map changes.
    pub fn cold_start_candidates(&self) -> &Candidates {
        &self.candidates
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

    /// Set the bias B (m) and rebuild the effective surface P + B. For a bias held out of
    /// the estimate (its covariance rows zero: `sigma_bias_m` = 0 and no random walk) and
    /// estimated elsewhere, such as the DEM registration of the replay; the covariance is
    /// left as it is, so an estimated bias keeps its correlations with P.
    pub fn set_bias(&mut self, bias: &Vec3) -> Result<(), FilterError> {
        if let Some(index) = bias.iter().position(|v| !v.is_finite()) {
            return Err(FilterError::NonFinite { name: "bias", index, value: bias[index] });
        }
        let b = 3 * self.n_cp;
        self.x[b..b + 3].copy_from_slice(bias);
        self.refresh_surface();
        Ok(())
    }

    /// Time update over `dt_s`: the bias random walk, or its Gauss-Markov decay with
    /// `bias_time_constant_s`; nothing else moves.
    pub fn predict(&mut self, dt_s: f64) -> Result<(), FilterError> {
        if !(dt_s.is_finite() && dt_s >= 0.0) {
            return Err(FilterError::TimeStep { dt_s });
        }
        let tau = self.config.bias_time_constant_s;
        if tau > 0.0 && dt_s > 0.0 {
            // First-order Gauss-Markov bias: B decays toward zero with time constant tau and
            // keeps a stationary sigma of sigma_bias_m (a navigation error bounded by its fixes).
            let phi = (-dt_s / tau).exp();
            let n = self.n;
            let q = (1.0 - phi * phi) * self.config.sigma_bias_m.powi(2);
            for d in 0..3 {
                let b = 3 * self.n_cp + d;
                self.x[b] *= phi;
                for j in 0..n {
                    self.cov[b * n + j] *= phi;
                    self.cov[j * n + b] *= phi;
                }
                self.cov[b * n + b] += q;
            }
            self.refresh_surface();
            return Ok(());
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

    /// Covariance entries for the given state indices, row-major (len^2), into `out`.
    pub fn covariance_block(&self, idx: &[usize], out: &mut Vec<f64>) {
        out.clear();
        for &i in idx {
            for &j in idx {
                out.push(self.cov[i * self.n + j]);
            }
        }
    }

    /// What the filter carries between pings besides its state and covariance: per-beam
    /// and per-ray warm starts, the relock counter, the diagonal floor, the counters, the relief variance
    /// and the last position. A filter rebuilt
    /// with [`Self::from_state`] and given this back continues exactly as the original.
    pub fn continuation(&self) -> FilterContinuation {
        FilterContinuation {
            beam_uv: self.beam_uv.clone(),
            ray_uv: self.ray_uv.clone(),
            rejected_run: self.rejected_run,
            floor: self.floor.clone(),
            stats: self.stats,
            relief_var_m2: self.relief_var,
            noise_scale: self.noise_scale,
            last_position: self.last_position,
        }
    }

    /// Restore what [`Self::continuation`] returned; `floor` must have one entry per state
    /// (else it is left as built).
    pub fn set_continuation(&mut self, c: FilterContinuation) {
        self.beam_uv = c.beam_uv;
        self.ray_uv = c.ray_uv;
        self.rejected_run = c.rejected_run;
        if c.floor.len() == self.n {
            self.floor = c.floor;
        }
        self.stats = c.stats;
        if c.relief_var_m2.is_finite() && c.relief_var_m2 >= 0.0 {
            self.relief_var = c.relief_var_m2;
        }
        if c.noise_scale.is_finite() && c.noise_scale > 0.0 {
            self.noise_scale = c.noise_scale.min(1.0);
        }
        self.last_position = c.last_position;
    }

    /// State index of coordinate `d` of control point `k` (u index fastest).
    pub fn index(&self, d: usize, k: usize) -> usize {
        d * self.n_cp + k
    }
}
