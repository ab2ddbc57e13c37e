//! Window assembly: the window that follows the vehicle is rebuilt from the old one (the
//! points that stay, with every covariance among themselves and with B) and from the tiles
//! (created from the prior on demand) for the points entering it.

use super::bias::{bias_gain, bias_precision, conditional_var, couple_to_bias};
use super::extrapolation::window_plane;
use super::{
    kernel, locate, CpSource, HeightPrior, Lattice, MapError, MapStats, PlanePrior, Tile, TileStore, MAX_INDEX, TILE_CP,
};
use crate::filter::{FilterConfig, SplineTerrainFilter};
use crate::geom::Vec3;

/// The window's first index so that lattice coordinate `f` is at its centre; None beyond
/// [`MAX_INDEX`] (or NaN).
#[inline]
pub(super) fn centred(f: f64, w: usize) -> Option<i64> {
    (f.abs() <= MAX_INDEX as f64).then(|| f.round() as i64 - ((w - 1) / 2) as i64)
}

/// The old window, read while the new one is assembled.
pub(super) struct Window<'a> {
    pub(super) i0: i64,
    pub(super) j0: i64,
    pub(super) w: usize,
    pub(super) filter: &'a SplineTerrainFilter,
}

impl Window<'_> {
    /// Window index of global (i, j), if inside.
    fn index(&self, i: i64, j: i64) -> Option<usize> {
        let (a, b) = (i - self.i0, j - self.j0);
        let w = self.w as i64;
        (a >= 0 && a < w && b >= 0 && b < w).then(|| (a + w * b) as usize)
    }
}

/// Create the tile of global control point (i, j) from the prior if it does not exist.
#[allow(clippy::too_many_arguments)]
pub(super) fn ensure_tile(
    lattice: &Lattice,
    config: &FilterConfig,
    i: i64,
    j: i64,
    tiles: &mut TileStore,
    prior: &mut dyn HeightPrior,
    fallback: &PlanePrior,
    stats: &mut MapStats,
) {
    let (key, _) = locate(i, j);
    if tiles.tiles.contains_key(&key) {
        return;
    }
    let t = TILE_CP as i64;
    let n = TILE_CP * TILE_CP;
    let (mut east, mut north) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for b in 0..t {
        for a in 0..t {
            let [e, nn] = lattice.to_world((key.0 * t + a) as f64, (key.1 * t + b) as f64);
            east.push(e);
            north.push(nn);
        }
    }
    let mut up = vec![f64::NAN; n];
    prior.heights(&east, &north, &mut up);
    let mut plane = vec![0.0; n];
    let mut fallback_plane = *fallback;
    fallback_plane.heights(&east, &north, &mut plane);
    let mut tile = Tile::new();
    let (vxy, vz) = (config.sigma_xy_m.powi(2), config.sigma_z_m.powi(2));
    for k in 0..n {
        let (z, source) = if up[k].is_finite() { (up[k], CpSource::Prior) } else { (plane[k], CpSource::Fallback) };
        tile.mean[k] = [east[k], north[k], z];
        tile.var[k] = [vxy, vxy, vz];
        tile.source[k] = source;
    }
    tiles.tiles.insert(key, tile);
    stats.tiles_created += 1;
}

/// State, covariance and diagonal floor of the window starting at `origin`: carried over from
/// `old` where it overlaps (the leaving points are written to their tiles first), else from
/// the tiles (created from the prior as needed).
#[allow(clippy::too_many_arguments)]
pub(super) fn assemble(
    lattice: &Lattice,
    config: &FilterConfig,
    w: usize,
    origin: (i64, i64),
    old: Option<&Window<'_>>,
    tiles: &mut TileStore,
    prior: &mut dyn HeightPrior,
    fallback: &PlanePrior,
    stats: &mut MapStats,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let n_cp = w * w;
    let n = 3 * n_cp + 3;
    let (i0, j0) = origin;
    let new_index = |i: i64, j: i64| {
        let (a, b) = (i - i0, j - j0);
        let wi = w as i64;
        (a >= 0 && a < wi && b >= 0 && b < wi).then(|| (a + wi * b) as usize)
    };
    // Leaving points go back to their tiles.
    if let Some(o) = old {
        let (ox, ocov) = (o.filter.state(), o.filter.covariance());
        let (on_cp, on) = (o.w * o.w, o.filter.n_states());
        let bias = o.filter.bias();
        let inv_bb = bias_precision(ocov, on, 3 * on_cp);
        for ok in 0..on_cp {
            let (i, j) = (o.i0 + (ok % o.w) as i64, o.j0 + (ok / o.w) as i64);
            if new_index(i, j).is_none() {
                ensure_tile(lattice, config, i, j, tiles, prior, fallback, stats);
                let mean = [ox[ok], ox[on_cp + ok], ox[2 * on_cp + ok]];
                let gain = bias_gain(ocov, on, on_cp, ok, &inv_bb);
                let var = conditional_var(ocov, on, on_cp, ok, &gain);
                tiles.set_estimate(i, j, mean, gain, &bias, var);
            }
        }
    }
    let bias_now = old.map(|o| o.filter.bias()).unwrap_or([0.0; 3]);
    let mut x = vec![0.0; n];
    let mut cov = vec![0.0; n * n];
    let mut floor = vec![0.0; n];
    let mut retained: Vec<(usize, usize)> = Vec::new();
    let mut fresh: Vec<usize> = Vec::new();
    // Entering points estimated earlier, with their gain on the bias.
    let mut coupled: Vec<(usize, [[f64; 3]; 3])> = Vec::new();
    // Where no prior covers an entering point, the old window's estimate is continued: the
    // inverse-variance weighted plane through its control-point heights.
    let extrapolate = old.and_then(window_plane);
    for k in 0..n_cp {
        let (i, j) = (i0 + (k % w) as i64, j0 + (k / w) as i64);
        if let Some(ok) = old.and_then(|o| o.index(i, j)) {
            retained.push((k, ok));
            continue;
        }
        ensure_tile(lattice, config, i, j, tiles, prior, fallback, stats);
        let (mut mean, var, source) = tiles.get(i, j, &bias_now).expect("tile just ensured");
        if source == CpSource::Estimated && old.is_some() {
            coupled.push((k, tiles.gain(i, j).unwrap_or([[0.0; 3]; 3])));
        }
        if let (CpSource::Fallback, Some([a, b, c])) = (source, extrapolate) {
            mean[2] = a + b * i as f64 + c * j as f64;
        }
        for d in 0..3 {
            let s = d * n_cp + k;
            x[s] = mean[d];
            cov[s * n + s] = var[d];
            floor[s] = 1e-12 * var[d].max(1e-12);
        }
        if source != CpSource::Estimated {
            fresh.push(k);
        }
    }
    // Points still at their prior correlate as the prior says.
    let corr = config.prior_correlation_spacings;
    for (d, sig) in [config.sigma_xy_m, config.sigma_xy_m, config.sigma_z_m].iter().enumerate() {
        let var = sig * sig;
        if var == 0.0 {
            continue;
        }
        for &k in &fresh {
            let (a, b) = ((k % w) as f64, (k / w) as f64);
            for &k2 in &fresh {
                if k2 == k {
                    continue;
                }
                let (a2, b2) = ((k2 % w) as f64, (k2 / w) as f64);
                cov[(d * n_cp + k) * n + d * n_cp + k2] = var * kernel(a - a2, b - b2, corr);
            }
        }
    }
    let b0 = 3 * n_cp;
    match old {
        Some(o) => {
            let (ox, ocov, ofloor) = (o.filter.state(), o.filter.covariance(), o.filter.continuation().floor);
            let (on_cp, on) = (o.w * o.w, o.filter.n_states());
            let ob0 = 3 * on_cp;
            // New state index -> old state index, for the retained points and B.
            let mut map_idx: Vec<(usize, usize)> = Vec::with_capacity(3 * retained.len() + 3);
            for d in 0..3 {
                for &(k, ok) in &retained {
                    map_idx.push((d * n_cp + k, d * on_cp + ok));
                }
            }
            for d in 0..3 {
                map_idx.push((b0 + d, ob0 + d));
            }
            for &(s, os) in &map_idx {
                x[s] = ox[os];
                floor[s] = ofloor.get(os).copied().unwrap_or(1e-12 * ocov[os * on + os].max(1e-12));
                let orow = &ocov[os * on..(os + 1) * on];
                let row = &mut cov[s * n..(s + 1) * n];
                for &(s2, os2) in &map_idx {
                    row[s2] = orow[os2];
                }
            }
        }
        None => {
            let vb = config.sigma_bias_m * config.sigma_bias_m;
            for d in 0..3 {
                let s = b0 + d;
                cov[s * n + s] = vb;
                floor[s] = 1e-12 * vb.max(1e-12);
            }
        }
    }
    couple_to_bias(&mut cov, n, n_cp, &coupled);
    (x, cov, floor)
}

/// The window's filter from its state and covariance, and the control points it was built
/// on (P + B; its cold-start grid samples them).
pub(super) fn build_filter(
    lattice: &Lattice,
    config: FilterConfig,
    w: usize,
    origin: (i64, i64),
    x: Vec<f64>,
    cov: Vec<f64>,
) -> Result<(SplineTerrainFilter, Vec<Vec3>), MapError> {
    let n_cp = w * w;
    let b = [x[3 * n_cp], x[3 * n_cp + 1], x[3 * n_cp + 2]];
    let ctrl: Vec<Vec3> = (0..n_cp).map(|k| [x[k] + b[0], x[n_cp + k] + b[1], x[2 * n_cp + k] + b[2]]).collect();
    let surface = lattice.surface(origin.0, origin.1, w, w, ctrl.clone())?;
    let filter = SplineTerrainFilter::from_state(surface, config, x, cov)?;
    Ok((filter, ctrl))
}
