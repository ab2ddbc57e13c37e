//! Snapshots: everything needed to rebuild a map exactly, and the map rebuilt from one.

use super::{HeightPrior, Lattice, MapError, MapStats, PlanePrior, SplineTerrainMap, TileStore, MAX_INDEX};
use crate::filter::{FilterConfig, FilterContinuation, SplineTerrainFilter};
use crate::geom::Vec3;
use crate::guidance::SplineCommander;

/// Everything needed to rebuild a map exactly (see [`SplineTerrainMap::snapshot`]).
#[derive(Debug, Clone)]
pub struct MapSnapshot {
    pub lattice: Lattice,
    pub config: FilterConfig,
    pub window_cp: usize,
    pub fallback: PlanePrior,
    /// Window's first control point (global indices).
    pub window_origin: [i64; 2],
    /// Window state (3 W^2 + 3) and covariance ((3 W^2 + 3)^2, row-major).
    pub state: Vec<f64>,
    pub covariance: Vec<f64>,
    /// Control points the window's filter was built on (its cold-start grid), W^2.
    pub build_ctrl: Vec<Vec3>,
    pub continuation: FilterContinuation,
    pub command_uv: Option<[f64; 2]>,
    pub command_heading_rad: Option<f64>,
    pub stats: MapStats,
    pub tiles: TileStore,
}

impl SplineTerrainMap {
    /// Everything needed to continue this map exactly elsewhere (tiles include the window's
    /// points as of the last window move or [`Self::flush`]).
    pub fn snapshot(&self) -> MapSnapshot {
        let (command_uv, command_heading_rad) = self.commander.warm_state();
        MapSnapshot {
            lattice: self.lattice,
            config: self.config,
            window_cp: self.window_cp,
            fallback: self.fallback,
            window_origin: [self.i0, self.j0],
            state: self.filter.state().to_vec(),
            covariance: self.filter.covariance().to_vec(),
            build_ctrl: self.build_ctrl.clone(),
            continuation: self.filter.continuation(),
            command_uv,
            command_heading_rad,
            stats: self.stats,
            tiles: self.tiles.clone(),
        }
    }

    /// A map from a [`MapSnapshot`], continuing exactly where it was taken; `prior` serves
    /// tiles created from now on.
    pub fn restore(snapshot: MapSnapshot, prior: Box<dyn HeightPrior>) -> Result<Self, MapError> {
        let s = snapshot;
        s.config.validate()?;
        if s.window_cp < 6 {
            return Err(MapError::Window { window_cp: s.window_cp });
        }
        // Saturating: a damaged window_cp must not overflow.
        let n_cp = s.window_cp.saturating_mul(s.window_cp);
        if s.build_ctrl.len() != n_cp {
            return Err(MapError::Restore { what: "build_ctrl", expected: n_cp, got: s.build_ctrl.len() });
        }
        let [i0, j0] = s.window_origin;
        if let Some(&o) = s.window_origin.iter().find(|o| o.unsigned_abs() > MAX_INDEX as u64) {
            return Err(MapError::OutOfLattice { name: "window_origin", value: o as f64 });
        }
        let surface = s.lattice.surface(i0, j0, s.window_cp, s.window_cp, s.build_ctrl.clone())?;
        let mut filter = SplineTerrainFilter::from_state(surface, s.config, s.state, s.covariance)?;
        let n = filter.n_states();
        if s.continuation.floor.len() != n {
            return Err(MapError::Restore { what: "floor", expected: n, got: s.continuation.floor.len() });
        }
        filter.set_continuation(s.continuation);
        let mut commander = SplineCommander::new(&filter);
        commander.set_warm_state(s.command_uv, s.command_heading_rad);
        Ok(Self {
            lattice: s.lattice,
            config: s.config,
            window_cp: s.window_cp,
            i0,
            j0,
            filter,
            commander,
            build_ctrl: s.build_ctrl,
            tiles: s.tiles,
            prior,
            fallback: s.fallback,
            stats: s.stats,
        })
    }
}
