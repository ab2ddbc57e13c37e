//! The unbounded map: the spline Kalman filter on an active window of W x W control points
//! that follows the vehicle over an unbounded, tiled control-point lattice.
//!
//! - [`lattice`]: uniform cubic knots at `spacing_m` anchored at an origin; parameters in
//!   lattice units, shared by every window.
//! - [`fit`]: prior control-point heights from a DEM window, on the lattice's knots.
//! - [`tiles`]: the control points outside the window (mean and marginal variances), in
//!   32 x 32 tiles created on demand with prior heights from a [`prior::HeightPrior`].
//! - [`prior`]: where a new tile's prior heights come from ([`HeightPrior`], [`PlanePrior`])
//!   and the prior correlation [`kernel`] of control points.
//! - This module: [`SplineTerrainMap`]. The window holds the paper's full state
//!   [vec(Px); vec(Py); vec(Pz); B] with its dense covariance and is updated by the dense
//!   [`SplineTerrainFilter`] exactly (eqs. 5-9, both measurement models, gating, relock).
//!   When the vehicle, or a beam hit of the ping, nears the window's edge the window moves
//!   so the vehicle is at its centre: control points that stay keep their state and every
//!   covariance among themselves and with B; those leaving are written to their tile (mean
//!   and marginal variances); those entering come from their tile with their marginal
//!   variances, and entering points still at their prior get the prior's correlation among
//!   themselves (docs/decisions/28-unbounded-map.md). Cost per ping depends on W only.
//!
//! The map's implementation is split by concept into private sibling files (their public
//! items are re-exported here):
//!
//! - `mod.rs` (this file): the API: [`SplineTerrainMap`], [`MapError`], [`MapStats`] and the
//!   public methods (construction, update, command, height, surface, flush, seeding), with
//!   the window's following logic.
//! - `window.rs`: window assembly: the old window read during a move, creating tiles from
//!   the prior, assembling the new window's state, covariance and floor, building its
//!   filter, and centring a window on a lattice coordinate.
//! - `bias.rs`: the bias-coupling algebra: Cov(B) and its inverse, a point's gain on B and
//!   its variance given B, re-coupling entering points to B, and tiles freed from B as a
//!   seed ([`bias_block`], [`seed_from`]).
//! - `snapshot.rs`: [`MapSnapshot`] and [`SplineTerrainMap::snapshot`] /
//!   [`SplineTerrainMap::restore`].
//! - `extrapolation.rs`: the inverse-variance weighted plane through a window's heights,
//!   continued where no prior covers an entering point.
//! - `tests.rs`: the map's tests.

mod bias;
mod extrapolation;
pub mod fit;
pub mod lattice;
pub mod prior;
mod snapshot;
pub mod tiles;
mod window;

use std::fmt;

pub use bias::{bias_block, seed_from};
pub use fit::lattice_heights;
pub use lattice::{Lattice, LatticeError, DEGREE};
pub use prior::{kernel, HeightPrior, PlanePrior};
pub use snapshot::MapSnapshot;
pub use tiles::{locate, CpSource, Tile, TileStore, TILE_CP};

use crate::filter::{BeamReport, FilterConfig, FilterError, FilterStats, SplineTerrainFilter};
use crate::geom::{beam_hits, Vec3};
use crate::guidance::{SplineCommand, SplineCommander};
use crate::spline::{SplineSurface, SurfaceError};
use bias::{bias_gain, bias_precision, conditional_var};
use window::{assemble, build_filter, centred, ensure_tile, Window};

/// What is wrong with a map's construction or input.
#[derive(Debug, Clone, PartialEq)]
pub enum MapError {
    Lattice(LatticeError),
    Filter(FilterError),
    Surface(SurfaceError),
    /// The window must hold at least 6 x 6 control points (a 3 x 3-span domain).
    Window {
        window_cp: usize,
    },
    /// A saved window state or tile that does not fit the map.
    Restore {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    /// A window centre or origin more than [`MAX_INDEX`] control points from the lattice's
    /// origin (lattice units).
    OutOfLattice {
        name: &'static str,
        value: f64,
    },
}

impl fmt::Display for MapError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Lattice(e) => write!(f, "{e}"),
            Self::Filter(e) => write!(f, "{e}"),
            Self::Surface(e) => write!(f, "{e}"),
            Self::Window { window_cp } => write!(f, "window_cp must be at least 6, got {window_cp}"),
            Self::Restore { what, expected, got } => {
                write!(f, "{what} must have {expected} entries, got {got}")
            }
            Self::OutOfLattice { name, value } => {
                write!(f, "{name} is {value} control points from the lattice origin, more than {MAX_INDEX}")
            }
        }
    }
}

impl std::error::Error for MapError {}

impl From<FilterError> for MapError {
    fn from(e: FilterError) -> Self {
        Self::Filter(e)
    }
}
impl From<SurfaceError> for MapError {
    fn from(e: SurfaceError) -> Self {
        Self::Surface(e)
    }
}
impl From<LatticeError> for MapError {
    fn from(e: LatticeError) -> Self {
        Self::Lattice(e)
    }
}

/// Counters of the map's own work (the filter's are in [`SplineTerrainMap::stats`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MapStats {
    /// Times the window moved.
    pub window_moves: u64,
    /// Tiles created (prior heights requested).
    pub tiles_created: u64,
    /// Beams whose hit lay outside the window even after a move (the window is too small
    /// for the range); they are projected onto the window's edge and usually gated.
    pub hits_outside_window: u64,
}

/// The spline terrain map over an unbounded lattice (see the module documentation).
pub struct SplineTerrainMap {
    lattice: Lattice,
    config: FilterConfig,
    window_cp: usize,
    /// Window's first control point (global i, j).
    i0: i64,
    j0: i64,
    filter: SplineTerrainFilter,
    commander: SplineCommander,
    build_ctrl: Vec<Vec3>,
    tiles: TileStore,
    prior: Box<dyn HeightPrior>,
    /// Heights where `prior` has none, for the first window; later windows extrapolate their
    /// own estimate instead (see [`assemble`]).
    fallback: PlanePrior,
    stats: MapStats,
}

impl fmt::Debug for SplineTerrainMap {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("SplineTerrainMap")
            .field("lattice", &self.lattice)
            .field("window_cp", &self.window_cp)
            .field("window_origin", &[self.i0, self.j0])
            .field("tiles", &self.tiles.len())
            .field("stats", &self.stats)
            .finish()
    }
}

/// Largest |global control-point index| of a window (2^40): index arithmetic cannot overflow
/// and lattice coordinates keep a fraction in f64.
pub const MAX_INDEX: i64 = 1 << 40;

impl SplineTerrainMap {
    /// A map on `lattice` whose window (W = `window_cp`) starts centred on `centre_en`
    /// (east, north, metres); prior heights from `prior`, and from the plane `fallback` where
    /// it has none (until the window's own estimate can be extrapolated there).
    pub fn new(
        lattice: Lattice,
        config: FilterConfig,
        window_cp: usize,
        prior: Box<dyn HeightPrior>,
        fallback: PlanePrior,
        centre_en: [f64; 2],
    ) -> Result<Self, MapError> {
        Self::new_seeded(lattice, config, window_cp, prior, fallback, centre_en, TileStore::default())
    }

    /// As [`Self::new`], starting from `seed`: the tiles of a map saved by an earlier dive on
    /// the same lattice, as [`Self::seed_tiles`] returns them (the prior fills what they lack).
    pub fn new_seeded(
        lattice: Lattice,
        config: FilterConfig,
        window_cp: usize,
        prior: Box<dyn HeightPrior>,
        fallback: PlanePrior,
        centre_en: [f64; 2],
        seed: TileStore,
    ) -> Result<Self, MapError> {
        config.validate()?;
        if window_cp < 6 {
            return Err(MapError::Window { window_cp });
        }
        if !(centre_en[0].is_finite() && centre_en[1].is_finite()) {
            return Err(MapError::Filter(FilterError::NonFinite { name: "centre_en", index: 0, value: f64::NAN }));
        }
        let [fi, fj] = lattice.to_lattice(centre_en[0], centre_en[1]);
        let (Some(i0), Some(j0)) = (centred(fi, window_cp), centred(fj, window_cp)) else {
            let value = if fi.abs() > fj.abs() { fi } else { fj };
            return Err(MapError::OutOfLattice { name: "centre_en", value });
        };
        let mut tiles = seed;
        let mut prior = prior;
        let mut stats = MapStats::default();
        let (x, cov, floor) =
            assemble(&lattice, &config, window_cp, (i0, j0), None, &mut tiles, prior.as_mut(), &fallback, &mut stats);
        let (filter, build_ctrl) = build_filter(&lattice, config, window_cp, (i0, j0), x, cov)?;
        let commander = SplineCommander::new(&filter);
        let mut map =
            Self { lattice, config, window_cp, i0, j0, filter, commander, build_ctrl, tiles, prior, fallback, stats };
        let mut c = map.filter.continuation();
        c.floor = floor;
        map.filter.set_continuation(c);
        Ok(map)
    }

    /// The lattice.
    pub fn lattice(&self) -> &Lattice {
        &self.lattice
    }
    /// The filter settings.
    pub fn config(&self) -> &FilterConfig {
        &self.config
    }
    /// Control points along each side of the window.
    pub fn window_cp(&self) -> usize {
        self.window_cp
    }
    /// Global index of the window's first control point.
    pub fn window_origin(&self) -> [i64; 2] {
        [self.i0, self.j0]
    }
    /// The window's filter (state, covariance, effective surface).
    pub fn window(&self) -> &SplineTerrainFilter {
        &self.filter
    }
    /// The stored tiles.
    pub fn tiles(&self) -> &TileStore {
        &self.tiles
    }
    /// Counters of the filter over the map's life.
    pub fn stats(&self) -> FilterStats {
        self.filter.stats()
    }
    /// Counters of the map's own work.
    pub fn map_stats(&self) -> MapStats {
        self.stats
    }
    /// Bias B, metres.
    pub fn bias(&self) -> Vec3 {
        self.filter.bias()
    }
    /// States in the window, 3 W^2 + 3.
    pub fn n_window_states(&self) -> usize {
        self.filter.n_states()
    }
    /// Control points stored (in tiles; the window's are also in their tiles).
    pub fn n_control_points(&self) -> usize {
        self.tiles.n_control_points()
    }

    /// Set the bias B (m): see [`SplineTerrainFilter::set_bias`]. A held bias has zero
    /// covariance, so the stored control points do not depend on it (their gains are zero)
    /// and the whole map moves with it.
    pub fn set_bias(&mut self, bias: &Vec3) -> Result<(), MapError> {
        Ok(self.filter.set_bias(bias)?)
    }

    /// Time update: the bias random walk over `dt_s`.
    pub fn predict(&mut self, dt_s: f64) -> Result<(), MapError> {
        Ok(self.filter.predict(dt_s)?)
    }

    /// Lattice coordinates of the map point under a navigation-frame point: the effective
    /// surface is P + B, so the control points near navigated (east, north) are those of
    /// (east, north) - B in the map's own frame (B can grow to tens of metres on a long
    /// dead-reckoned track).
    fn map_lattice(&self, east_m: f64, north_m: f64) -> [f64; 2] {
        let b = self.filter.bias();
        self.lattice.to_lattice(east_m - b[0], north_m - b[1])
    }

    /// True when lattice coordinates (fi, fj) lie in the window's inner part: within W / 4 of
    /// its centre.
    fn near_centre(&self, fi: f64, fj: f64) -> bool {
        let w = self.window_cp as f64;
        let (ci, cj) = (self.i0 as f64 + (w - 1.0) / 2.0, self.j0 as f64 + (w - 1.0) / 2.0);
        (fi - ci).abs() <= w / 4.0 && (fj - cj).abs() <= w / 4.0
    }

    /// True when lattice coordinates lie inside the window's domain less one spacing.
    fn inside_domain(&self, fi: f64, fj: f64) -> bool {
        let w = self.window_cp as i64;
        let (lo_i, hi_i) = ((self.i0 + 2) as f64, (self.i0 + w - 3) as f64);
        let (lo_j, hi_j) = ((self.j0 + 2) as f64, (self.j0 + w - 3) as f64);
        fi >= lo_i && fi <= hi_i && fj >= lo_j && fj <= hi_j
    }

    /// Move the window so that `position` is at its centre when it, or any of the points
    /// `hits()` yields, is outside the window's safe region. Returns whether it moved.
    fn follow<I: Iterator<Item = Vec3>>(&mut self, position: &Vec3, hits: impl Fn() -> I) -> Result<bool, MapError> {
        let [fi, fj] = self.map_lattice(position[0], position[1]);
        let hits_in = |m: &Self| {
            hits().all(|h| {
                let [hi, hj] = m.map_lattice(h[0], h[1]);
                m.inside_domain(hi, hj)
            })
        };
        if self.near_centre(fi, fj) && hits_in(self) {
            return Ok(false);
        }
        // Beyond the lattice's range (a far position or bias) the window stays where it is.
        let target = centred(fi, self.window_cp).zip(centred(fj, self.window_cp));
        let moved = target.is_some_and(|t| t != (self.i0, self.j0));
        if let (true, Some((ni, nj))) = (moved, target) {
            self.move_window(ni, nj)?;
        }
        if !hits_in(self) {
            let out = hits()
                .filter(|h| {
                    let [hi, hj] = self.map_lattice(h[0], h[1]);
                    !self.inside_domain(hi, hj)
                })
                .count();
            self.stats.hits_outside_window += out as u64;
        }
        Ok(moved)
    }

    /// Rebuild the window with its first control point at global (ni, nj).
    fn move_window(&mut self, ni: i64, nj: i64) -> Result<(), MapError> {
        let old = Window { i0: self.i0, j0: self.j0, w: self.window_cp, filter: &self.filter };
        let (x, cov, floor) = assemble(
            &self.lattice,
            &self.config,
            self.window_cp,
            (ni, nj),
            Some(&old),
            &mut self.tiles,
            self.prior.as_mut(),
            &self.fallback,
            &mut self.stats,
        );
        let mut cont = self.filter.continuation();
        let (filter, build_ctrl) = build_filter(&self.lattice, self.config, self.window_cp, (ni, nj), x, cov)?;
        cont.floor = floor;
        self.filter = filter;
        self.filter.set_continuation(cont);
        self.commander.rebase(&self.filter);
        self.build_ctrl = build_ctrl;
        self.i0 = ni;
        self.j0 = nj;
        self.stats.window_moves += 1;
        Ok(())
    }

    /// Write the window's control points to their tiles (mean P and marginal variances), so
    /// the tiles describe the whole map (before saving or exporting).
    pub fn flush(&mut self) {
        let w = self.window_cp;
        let n_cp = w * w;
        let n = self.filter.n_states();
        let (x, cov) = (self.filter.state(), self.filter.covariance());
        let bias = self.filter.bias();
        let inv_bb = bias_precision(cov, n, 3 * n_cp);
        for k in 0..n_cp {
            let (a, b) = ((k % w) as i64, (k / w) as i64);
            let mean = [x[k], x[n_cp + k], x[2 * n_cp + k]];
            let gain = bias_gain(cov, n, n_cp, k, &inv_bb);
            let var = conditional_var(cov, n, n_cp, k, &gain);
            self.tiles.set_estimate(self.i0 + a, self.j0 + b, mean, gain, &bias, var);
        }
    }

    /// Measurement update with one ping, as [`SplineTerrainFilter::update`]; the window
    /// first follows the vehicle and the ping's beam hits.
    pub fn update(
        &mut self,
        position: &Vec3,
        directions: &[Vec3],
        ranges_m: &[f64],
    ) -> Result<Vec<BeamReport>, MapError> {
        let mut reports = Vec::with_capacity(directions.len());
        self.update_into(position, directions, ranges_m, &mut reports)?;
        Ok(reports)
    }

    /// As [`Self::update`], into a caller-owned buffer.
    pub fn update_into(
        &mut self,
        position: &Vec3,
        directions: &[Vec3],
        ranges_m: &[f64],
        reports: &mut Vec<BeamReport>,
    ) -> Result<(), MapError> {
        if position.iter().all(|v| v.is_finite()) && directions.len() == ranges_m.len() {
            let hits = beam_hits(position, directions, ranges_m, self.config.max_range_m);
            self.follow(position, || hits.iter().copied())?;
        }
        Ok(self.filter.update_into(position, directions, ranges_m, reports)?)
    }

    /// Measurement update with every ray of one ping in one update, as
    /// [`SplineTerrainFilter::update_rays_batch`] (`sigma_m` per ray, or empty); the window
    /// first follows the sensor and the rays' hits as [`Self::update`] does. Input the filter
    /// refuses (lengths, non-finite origin or directions) does not move the window.
    pub fn update_rays_batch(
        &mut self,
        origin: &Vec3,
        directions: &[Vec3],
        ranges_m: &[f64],
        sigma_m: &[f64],
        reports: &mut Vec<BeamReport>,
    ) -> Result<(), MapError> {
        let valid = origin.iter().all(|v| v.is_finite())
            && directions.len() == ranges_m.len()
            && (sigma_m.is_empty() || sigma_m.len() == directions.len())
            && directions.iter().all(|d| d.iter().all(|v| v.is_finite()));
        if valid {
            // The hits of `beam_hits` (rays with a usable range and a direction), unallocated.
            let max_range = self.config.max_range_m;
            let hits = || {
                directions.iter().zip(ranges_m).filter_map(move |(d, &r)| {
                    let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                    (r.is_finite() && r > 0.0 && r <= max_range && l > 0.0)
                        .then(|| [origin[0] + r * d[0] / l, origin[1] + r * d[1] / l, origin[2] + r * d[2] / l])
                })
            };
            self.follow(origin, hits)?;
        }
        Ok(self.filter.update_rays_batch(origin, directions, ranges_m, sigma_m, reports)?)
    }

    /// Orientation command at the vehicle `position`, as [`SplineCommander::command`]; the
    /// window first follows the vehicle.
    pub fn command(
        &mut self,
        position: &Vec3,
        vehicle_heading_rad: f64,
        min_slope_rad: f64,
    ) -> Result<SplineCommand, MapError> {
        self.command_over(position, vehicle_heading_rad, min_slope_rad, 0.0, f64::NAN)
    }

    /// As [`Self::command`], the normal taken over a footprint of `footprint_radius_m` and
    /// the heading's learning limit at time `t_s` ([`SplineCommander::command_over`]).
    pub fn command_over(
        &mut self,
        position: &Vec3,
        vehicle_heading_rad: f64,
        min_slope_rad: f64,
        footprint_radius_m: f64,
        t_s: f64,
    ) -> Result<SplineCommand, MapError> {
        if position.iter().all(|v| v.is_finite()) {
            self.follow(position, std::iter::empty)?;
        }
        Ok(self.commander.command_over(
            &self.filter,
            position,
            vehicle_heading_rad,
            min_slope_rad,
            footprint_radius_m,
            t_s,
        ))
    }

    /// Height (up, metres) of the map's effective surface (P + B) over `east_m`, `north_m`
    /// and its one-sigma, metres: from the window's state and covariance where the point is
    /// inside the window's domain, else from the tiles (their marginal variances, the bias
    /// variance added). NaN where no tile exists (and beyond [`MAX_INDEX`]).
    pub fn height(&self, east_m: f64, north_m: f64) -> (f64, f64) {
        let [fi, fj] = self.map_lattice(east_m, north_m);
        let bound = MAX_INDEX as f64;
        if !(fi.abs() <= bound && fj.abs() <= bound) {
            return (f64::NAN, f64::NAN);
        }
        let w = self.window_cp as i64;
        let in_window = fi >= (self.i0 + 1) as f64
            && fi <= (self.i0 + w - 2) as f64
            && fj >= (self.j0 + 1) as f64
            && fj <= (self.j0 + w - 2) as f64;
        if in_window {
            self.window_height(east_m, north_m, fi, fj)
        } else {
            self.tile_height(fi, fj)
        }
    }

    fn window_height(&self, east_m: f64, north_m: f64, fi: f64, fj: f64) -> (f64, f64) {
        let s = self.filter.surface();
        // Newton on (S_e, S_n)(u, v) = (east, north): control points move horizontally.
        let (mut u, mut v) = (fi, fj);
        for _ in 0..20 {
            let d = s.derivs(u, v);
            let (re, rn) = (d.s[0] - east_m, d.s[1] - north_m);
            let det = d.su[0] * d.sv[1] - d.sv[0] * d.su[1];
            if !(det.abs() > 1e-300) {
                break;
            }
            let du = (re * d.sv[1] - rn * d.sv[0]) / det;
            let dv = (rn * d.su[0] - re * d.su[1]) / det;
            let (nu, nv) = s.clamp_uv(u - du, v - dv);
            let done = (nu - u).abs() < 1e-13 && (nv - v).abs() < 1e-13;
            u = nu;
            v = nv;
            if done {
                break;
            }
        }
        let z = s.point(u, v)[2];
        // Var(z) = w^T Cov(Pz + Bz) w over the (p + 1)^2 local control points.
        let lb = s.local_basis(u, v);
        let nu_w = s.nu();
        let mut idx = Vec::with_capacity(17);
        let mut wts = Vec::with_capacity(17);
        for bj in 0..=DEGREE {
            for ai in 0..=DEGREE {
                let k = (lb.span_u - DEGREE + ai) + nu_w * (lb.span_v - DEGREE + bj);
                idx.push(self.filter.index(2, k));
                wts.push(lb.bu[ai] * lb.bv[bj]);
            }
        }
        idx.push(self.filter.n_states() - 1);
        wts.push(1.0);
        let mut block = Vec::new();
        self.filter.covariance_block(&idx, &mut block);
        let m = idx.len();
        let mut var = 0.0;
        for a in 0..m {
            for b in 0..m {
                var += wts[a] * block[a * m + b] * wts[b];
            }
        }
        (z, var.max(0.0).sqrt())
    }

    fn tile_height(&self, fi: f64, fj: f64) -> (f64, f64) {
        // Uniform cubic B-spline weights of the four control points around fi.
        let weights = |f: f64| {
            let base = f.floor();
            let t = f - base;
            let w = [
                (1.0 - t).powi(3) / 6.0,
                (3.0 * t.powi(3) - 6.0 * t * t + 4.0) / 6.0,
                (-3.0 * t.powi(3) + 3.0 * t * t + 3.0 * t + 1.0) / 6.0,
                t.powi(3) / 6.0,
            ];
            (base as i64 - 1, w)
        };
        let (si, wi) = weights(fi);
        let (sj, wj) = weights(fj);
        let b = self.filter.bias();
        let n = self.filter.n_states();
        let cov = self.filter.covariance();
        let b0 = n - 3;
        // z = B_z + sum w (mean_z + G_z B + e_z): Var = sum w^2 var_z + g Cov(B) g^T with
        // g = e_up + sum w G_z.
        let (mut z, mut var_e) = (b[2], 0.0);
        let mut g = [0.0, 0.0, 1.0];
        for (bj, wb) in wj.iter().enumerate() {
            for (ai, wa) in wi.iter().enumerate() {
                let (i, j) = (si + ai as i64, sj + bj as i64);
                let (Some((mean, v, _)), Some(gain)) = (self.tiles.get(i, j, &b), self.tiles.gain(i, j)) else {
                    return (f64::NAN, f64::NAN);
                };
                let w = wa * wb;
                z += w * mean[2];
                var_e += w * w * v[2];
                for e in 0..3 {
                    g[e] += w * gain[2][e];
                }
            }
        }
        let mut var = var_e;
        for e in 0..3 {
            for f in 0..3 {
                var += g[e] * cov[(b0 + e) * n + b0 + f] * g[f];
            }
        }
        (z, var.max(0.0).sqrt())
    }

    /// The effective surface (P + B) over control points i0 .. i0 + nu - 1, j0 .. j0 + nv - 1
    /// (global indices): window points from the window's state, others from their tiles
    /// (a missing tile gives the prior, created here).
    pub fn surface(&mut self, i0: i64, j0: i64, nu: usize, nv: usize) -> Result<SplineSurface, MapError> {
        let b = self.filter.bias();
        let w = self.window_cp as i64;
        let n_cp = self.window_cp * self.window_cp;
        let mut ctrl = Vec::with_capacity(nu * nv);
        for jj in 0..nv as i64 {
            for ii in 0..nu as i64 {
                let (i, j) = (i0 + ii, j0 + jj);
                let (a, bb) = (i - self.i0, j - self.j0);
                let p = if a >= 0 && a < w && bb >= 0 && bb < w {
                    let k = (a + w * bb) as usize;
                    let x = self.filter.state();
                    [x[k], x[n_cp + k], x[2 * n_cp + k]]
                } else {
                    ensure_tile(
                        &self.lattice,
                        &self.config,
                        i,
                        j,
                        &mut self.tiles,
                        self.prior.as_mut(),
                        &self.fallback,
                        &mut self.stats,
                    );
                    self.tiles.get(i, j, &b).map(|t| t.0).unwrap_or([f64::NAN; 3])
                };
                ctrl.push([p[0] + b[0], p[1] + b[1], p[2] + b[2]]);
            }
        }
        Ok(self.lattice.surface(i0, j0, nu, nv, ctrl)?)
    }

    /// This map's tiles as the seed of another dive's map: the window flushed, each stored
    /// point's P evaluated at this map's final bias, its variance the marginal one (given B
    /// plus the part B explains), and no gain: the next dive's bias is its own.
    pub fn seed_tiles(&mut self) -> TileStore {
        self.flush();
        seed_from(&self.tiles, &self.filter.bias(), &bias_block(self.filter.covariance(), self.filter.n_states()))
    }
}

#[cfg(test)]
mod tests;

#[cfg(test)]
mod batch_tests;
