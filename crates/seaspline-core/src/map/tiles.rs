//! The tile store: every control point of the unbounded map that is not in the active window,
//! in square tiles of [`TILE_CP`] x [`TILE_CP`] created on demand.
//!
//! A stored control point keeps its mean P (east, north, up; without the bias B, which lives
//! in the window) as an affine function of B, P = offset + G B, with G = Cov(P, B) Cov(B)^-1
//! when it left the window: the dense filter would keep moving an observed point's P as B
//! moves, through their correlation, and G carries that regression along (for a point the
//! beams pinned down G is about -I: P + B stays where the beams saw it). Besides that, its
//! variances given B and its source: 121 bytes. Its other cross-covariances are dropped when
//! it leaves the window (docs/decisions/28-unbounded-map.md).

use std::collections::HashMap;

/// Control points along each side of a tile.
pub const TILE_CP: usize = 32;

/// Where a stored control point's mean comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum CpSource {
    /// No prior covers it: the map's fallback plane until it enters the window, where it is
    /// extrapolated from the window's estimate.
    Fallback = 0,
    /// The a-priori source (DEM).
    Prior = 1,
    /// It has been in the window: mean and variances are the filter's estimate.
    Estimated = 2,
}

impl CpSource {
    /// The source of a stored code (0, 1, 2); None for any other.
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Self::Fallback),
            1 => Some(Self::Prior),
            2 => Some(Self::Estimated),
            _ => None,
        }
    }
}

/// A tile's control points, u index fastest (`k = a + TILE_CP * b`).
#[derive(Debug, Clone, PartialEq)]
pub struct Tile {
    /// Mean P per control point at zero bias (east, north, up), metres: P = mean + gain B.
    pub mean: Vec<[f64; 3]>,
    /// Gain G of P on the bias (row d: coordinate d of P), dimensionless; zero for priors.
    pub gain: Vec<[[f64; 3]; 3]>,
    /// Variance per coordinate given B (the part of the marginal variance the bias does not
    /// explain), m^2; for a prior point, its prior variance.
    pub var: Vec<[f64; 3]>,
    /// Where each mean comes from.
    pub source: Vec<CpSource>,
}

impl Tile {
    /// An empty tile (all means zero, not estimated) to be filled by the prior.
    pub fn new() -> Self {
        let n = TILE_CP * TILE_CP;
        Self {
            mean: vec![[0.0; 3]; n],
            gain: vec![[[0.0; 3]; 3]; n],
            var: vec![[0.0; 3]; n],
            source: vec![CpSource::Fallback; n],
        }
    }
}

impl Default for Tile {
    fn default() -> Self {
        Self::new()
    }
}

/// Tile index and position inside the tile of global control point (i, j).
#[inline]
pub fn locate(i: i64, j: i64) -> ((i64, i64), usize) {
    let t = TILE_CP as i64;
    let (ti, tj) = (i.div_euclid(t), j.div_euclid(t));
    let (a, b) = (i.rem_euclid(t) as usize, j.rem_euclid(t) as usize);
    ((ti, tj), a + TILE_CP * b)
}

/// All tiles of a map, keyed by tile index (control point i lies in tile i div TILE_CP).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TileStore {
    pub tiles: HashMap<(i64, i64), Tile>,
}

impl TileStore {
    /// The tile with index `key`, if it exists.
    pub fn tile(&self, key: (i64, i64)) -> Option<&Tile> {
        self.tiles.get(&key)
    }

    /// Mean P at bias `bias`, variance and source of global control point (i, j), if its tile
    /// exists.
    pub fn get(&self, i: i64, j: i64, bias: &[f64; 3]) -> Option<([f64; 3], [f64; 3], CpSource)> {
        let (key, k) = locate(i, j);
        self.tiles.get(&key).map(|t| {
            let (m, g) = (t.mean[k], t.gain[k]);
            let p = [0, 1, 2].map(|d| m[d] + g[d][0] * bias[0] + g[d][1] * bias[1] + g[d][2] * bias[2]);
            (p, t.var[k], t.source[k])
        })
    }

    /// The gain on the bias of global control point (i, j), if its tile exists.
    pub fn gain(&self, i: i64, j: i64) -> Option<[[f64; 3]; 3]> {
        let (key, k) = locate(i, j);
        self.tiles.get(&key).map(|t| t.gain[k])
    }

    /// Store an estimate for global control point (i, j): P = `mean` at bias `bias`, with gain
    /// `gain` on the bias; its tile must exist.
    pub fn set_estimate(
        &mut self,
        i: i64,
        j: i64,
        mean: [f64; 3],
        gain: [[f64; 3]; 3],
        bias: &[f64; 3],
        var: [f64; 3],
    ) {
        let (key, k) = locate(i, j);
        if let Some(t) = self.tiles.get_mut(&key) {
            t.mean[k] =
                [0, 1, 2].map(|d| mean[d] - (gain[d][0] * bias[0] + gain[d][1] * bias[1] + gain[d][2] * bias[2]));
            t.gain[k] = gain;
            t.var[k] = var;
            t.source[k] = CpSource::Estimated;
        }
    }

    /// Number of tiles.
    pub fn len(&self) -> usize {
        self.tiles.len()
    }

    /// True when no tile exists.
    pub fn is_empty(&self) -> bool {
        self.tiles.is_empty()
    }

    /// Control points held (tiles x TILE_CP^2).
    pub fn n_control_points(&self) -> usize {
        self.tiles.len() * TILE_CP * TILE_CP
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn negative_indices_land_in_their_own_tiles() {
        assert_eq!(locate(0, 0), ((0, 0), 0));
        assert_eq!(locate(-1, 0), ((-1, 0), TILE_CP - 1));
        assert_eq!(locate(31, -33), ((0, -2), 31 + TILE_CP * 31));
        assert_eq!(locate(32, 32), ((1, 1), 0));
    }
}
