//! Ray casting against a regular height grid (bilinear between samples): exact simulated
//! DVL beams and camera rays over truth terrain.
//!
//! The ray is walked cell by cell (2-D DDA over the grid's east/north cells); inside each
//! cell the bilinear height along the ray is a quadratic in t, solved in closed form, so the
//! first hit is exact for the bilinear surface. Blocks of 8 x 8 cells the ray passes above
//! (their highest sample) are stepped over whole, to the t the cell walk would reach.

use std::fmt;

use crate::geom::Vec3;

/// What is wrong with a grid.
#[derive(Debug, Clone, PartialEq)]
pub enum GridError {
    /// Fewer than 2 samples along an axis, or a non-positive spacing.
    Shape { nx: usize, ny: usize, dx: f64, dy: f64 },
    /// Height array length differs from nx * ny.
    Length { expected: usize, got: usize },
    /// A height is NaN or infinite.
    NonFinite { index: usize, value: f64 },
}

impl fmt::Display for GridError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Shape { nx, ny, dx, dy } => write!(
                f,
                "grid needs >= 2 samples per axis and positive spacing, got nx = {nx}, ny = {ny}, dx = {dx}, dy = {dy}"
            ),
            Self::Length { expected, got } => write!(f, "up_m must have ny * nx = {expected} values, got {got}"),
            Self::NonFinite { index, value } => write!(f, "height {index} is not finite ({value})"),
        }
    }
}

impl std::error::Error for GridError {}

/// Cells per side of the blocks whose highest sample lets a ray skip them whole.
const BLOCK: usize = 8;

/// Heights `z[j * nx + i]` at (x0 + i dx, y0 + j dy), metres, bilinear in between.
#[derive(Debug, Clone)]
pub struct HeightGrid {
    x0: f64,
    y0: f64,
    dx: f64,
    dy: f64,
    nx: usize,
    ny: usize,
    z: Vec<f64>,
    /// Highest sample of each BLOCK x BLOCK block of cells (its edge samples included), row
    /// major over `nbx` blocks per row: a ray above it over the block cannot hit inside.
    block_max: Vec<f64>,
    nbx: usize,
}

impl HeightGrid {
    pub fn new(x0: f64, y0: f64, dx: f64, dy: f64, nx: usize, ny: usize, z: Vec<f64>) -> Result<Self, GridError> {
        if nx < 2 || ny < 2 || !(dx > 0.0 && dy > 0.0) || !x0.is_finite() || !y0.is_finite() {
            return Err(GridError::Shape { nx, ny, dx, dy });
        }
        if z.len() != nx * ny {
            return Err(GridError::Length { expected: nx * ny, got: z.len() });
        }
        if let Some((index, &value)) = z.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(GridError::NonFinite { index, value });
        }
        let (nbx, nby) = ((nx - 1).div_ceil(BLOCK), (ny - 1).div_ceil(BLOCK));
        let mut block_max = vec![f64::NEG_INFINITY; nbx * nby];
        for j in 0..ny {
            // A sample on a block edge belongs to the blocks on both sides.
            let (bj0, bj1) = (j.saturating_sub(1) / BLOCK, (j / BLOCK).min(nby - 1));
            for i in 0..nx {
                let (bi0, bi1) = (i.saturating_sub(1) / BLOCK, (i / BLOCK).min(nbx - 1));
                let v = z[j * nx + i];
                for bj in bj0..=bj1 {
                    for bi in bi0..=bi1 {
                        let m = &mut block_max[bj * nbx + bi];
                        *m = m.max(v);
                    }
                }
            }
        }
        Ok(Self { x0, y0, dx, dy, nx, ny, z, block_max, nbx })
    }

    /// Bilinear height at (x, y); NaN outside the grid.
    pub fn height(&self, x: f64, y: f64) -> f64 {
        let fx = (x - self.x0) / self.dx;
        let fy = (y - self.y0) / self.dy;
        if !(fx >= 0.0 && fy >= 0.0 && fx <= (self.nx - 1) as f64 && fy <= (self.ny - 1) as f64) {
            return f64::NAN;
        }
        let i = (fx as usize).min(self.nx - 2);
        let j = (fy as usize).min(self.ny - 2);
        let (a, b) = (fx - i as f64, fy - j as f64);
        let z = |ii: usize, jj: usize| self.z[jj * self.nx + ii];
        (1.0 - a) * (1.0 - b) * z(i, j)
            + a * (1.0 - b) * z(i + 1, j)
            + (1.0 - a) * b * z(i, j + 1)
            + a * b * z(i + 1, j + 1)
    }

    /// Upward unit normal of the bilinear surface at (x, y) (clamped to the grid).
    pub fn normal(&self, x: f64, y: f64) -> Vec3 {
        let fx = ((x - self.x0) / self.dx).clamp(0.0, (self.nx - 1) as f64);
        let fy = ((y - self.y0) / self.dy).clamp(0.0, (self.ny - 1) as f64);
        let i = (fx as usize).min(self.nx - 2);
        let j = (fy as usize).min(self.ny - 2);
        let (a, b) = (fx - i as f64, fy - j as f64);
        let z = |ii: usize, jj: usize| self.z[jj * self.nx + ii];
        let gx = ((1.0 - b) * (z(i + 1, j) - z(i, j)) + b * (z(i + 1, j + 1) - z(i, j + 1))) / self.dx;
        let gy = ((1.0 - a) * (z(i, j + 1) - z(i, j)) + a * (z(i + 1, j + 1) - z(i + 1, j))) / self.dy;
        let l = (gx * gx + gy * gy + 1.0).sqrt();
        [-gx / l, -gy / l, 1.0 / l]
    }

    /// First t in [0, max_range_m] with origin + t * unit(direction) on the surface, or NaN.
    pub fn ray_cast(&self, origin: &Vec3, direction: &Vec3, max_range_m: f64) -> f64 {
        self.walk(origin, direction, max_range_m, true)
    }

    /// The cell walk of [`Self::ray_cast`], with or without stepping over blocks.
    fn walk(&self, origin: &Vec3, direction: &Vec3, max_range_m: f64, skip_blocks: bool) -> f64 {
        let len = (direction[0].powi(2) + direction[1].powi(2) + direction[2].powi(2)).sqrt();
        if !(len > 0.0) || !origin.iter().all(|v| v.is_finite()) {
            return f64::NAN;
        }
        let d = [direction[0] / len, direction[1] / len, direction[2] / len];
        // Ray in grid index units.
        let (ox, oy) = ((origin[0] - self.x0) / self.dx, (origin[1] - self.y0) / self.dy);
        let (vx, vy) = (d[0] / self.dx, d[1] / self.dy);
        let (mx, my) = ((self.nx - 1) as f64, (self.ny - 1) as f64);
        // Clip to the grid's box [0, mx] x [0, my].
        let (mut t0, mut t1) = (0.0f64, max_range_m);
        for (o, v, m) in [(ox, vx, mx), (oy, vy, my)] {
            if v == 0.0 {
                if o < 0.0 || o > m {
                    return f64::NAN;
                }
            } else {
                let (a, b) = ((0.0 - o) / v, (m - o) / v);
                t0 = t0.max(a.min(b));
                t1 = t1.min(a.max(b));
            }
        }
        if t0 > t1 {
            return f64::NAN;
        }
        // Walk cells from t0.
        let mut t = t0;
        let eps = 1e-12;
        let mut walked_block = (usize::MAX, usize::MAX);
        for _ in 0..(self.nx + self.ny + 4) {
            if t > t1 {
                break;
            }
            let (px, py) = (ox + (t + eps) * vx, oy + (t + eps) * vy);
            // Truncation of a non-negative value is floor (and avoids libm's software floor).
            let i = (px.max(0.0) as usize).min(self.nx - 2);
            let j = (py.max(0.0) as usize).min(self.ny - 2);
            // Exit of this cell along the ray.
            let exit_block = |o: f64, v: f64, b: usize| {
                if v > 0.0 {
                    (((b + 1) * BLOCK) as f64 - o) / v
                } else if v < 0.0 {
                    ((b * BLOCK) as f64 - o) / v
                } else {
                    f64::INFINITY
                }
            };
            let exit = |o: f64, v: f64, lo: f64| {
                if v > 0.0 {
                    (lo + 1.0 - o) / v
                } else if v < 0.0 {
                    (lo - o) / v
                } else {
                    f64::INFINITY
                }
            };
            // Skip a whole block when the ray stays above its highest sample across it (the
            // bilinear patches lie below their corners); the exit is computed as the cell
            // walk's own, so the walk resumes in the same cell at the same t.
            // A block found unskippable is walked cell by cell to its end.
            let block = (i / BLOCK, j / BLOCK);
            if skip_blocks && block != walked_block {
                let (bi, bj) = block;
                let t_block = exit_block(ox, vx, bi).min(exit_block(oy, vy, bj)).min(t1);
                let z_low = (origin[2] + t * d[2]).min(origin[2] + t_block * d[2]);
                if z_low > self.block_max[bj * self.nbx + bi] + 1e-9 {
                    t = t_block.max(t + 1e-9);
                    continue;
                }
                walked_block = block;
            }
            let t_exit = exit(ox, vx, i as f64).min(exit(oy, vy, j as f64)).min(t1);
            if let Some(hit) = self.cell_hit(i, j, [ox, oy, vx, vy], origin[2], d[2], t, t_exit) {
                return hit;
            }
            t = t_exit.max(t + 1e-9);
        }
        f64::NAN
    }

    /// Smallest root in [ta, tb] of ray_z(t) - bilinear_z(t) inside cell (i, j).
    /// `ray` is the ray in grid index units (origin x, y, direction x, y), as ray_cast has it:
    /// dividing here again would cost four divisions a cell.
    #[allow(clippy::too_many_arguments)]
    fn cell_hit(&self, i: usize, j: usize, ray: [f64; 4], oz: f64, dz: f64, ta: f64, tb: f64) -> Option<f64> {
        let z = |ii: usize, jj: usize| self.z[jj * self.nx + ii];
        let (z00, z10, z01, z11) = (z(i, j), z(i + 1, j), z(i, j + 1), z(i + 1, j + 1));
        // Local coordinates a(t) = a0 + a1 t, b(t) = b0 + b1 t in [0, 1].
        let [ox, oy, a1, b1] = ray;
        let (a0, b0) = (ox - i as f64, oy - j as f64);
        // h(a, b) = z00 + (z10 - z00) a + (z01 - z00) b + k a b, k = z00 - z10 - z01 + z11.
        let (ca, cb, k) = (z10 - z00, z01 - z00, z00 - z10 - z01 + z11);
        // f(t) = o_z + d_z t - h(a(t), b(t)) = q2 t^2 + q1 t + q0.
        let q2 = -k * a1 * b1;
        let q1 = dz - ca * a1 - cb * b1 - k * (a0 * b1 + a1 * b0);
        let q0 = oz - z00 - ca * a0 - cb * b0 - k * a0 * b0;
        let f = |t: f64| (q2 * t + q1) * t + q0;
        let (fa, fb) = (f(ta), f(tb));
        if fa <= 0.0 {
            // Already at or below the surface where the ray enters this cell.
            return Some(ta);
        }
        let mut roots = [f64::NAN; 2];
        if q2.abs() < 1e-14 * (q1.abs() + q0.abs()).max(1e-300) {
            if q1 != 0.0 {
                roots[0] = -q0 / q1;
            }
        } else {
            let disc = q1 * q1 - 4.0 * q2 * q0;
            if disc >= 0.0 {
                // Numerically stable quadratic roots.
                let s = -0.5 * (q1 + q1.signum() * disc.sqrt());
                roots = [s / q2, if s != 0.0 { q0 / s } else { f64::NAN }];
            }
        }
        let mut best = f64::INFINITY;
        for r in roots {
            if r.is_finite() && r >= ta - 1e-12 && r <= tb + 1e-12 && r < best {
                best = r.max(ta);
            }
        }
        if best.is_finite() {
            return Some(best);
        }
        if fb <= 0.0 {
            return Some(tb);
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plane_grid(a: f64, b: f64, c: f64) -> HeightGrid {
        let (nx, ny) = (101, 81);
        let mut z = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                z.push(a * (i as f64 * 0.5) + b * (j as f64 * 0.5) + c);
            }
        }
        HeightGrid::new(0.0, 0.0, 0.5, 0.5, nx, ny, z).unwrap()
    }

    #[test]
    fn rays_hit_planes_exactly() {
        let g = plane_grid(0.3, -0.2, -10.0);
        let o = [20.0, 20.0, 0.0];
        for d in [[0.0, 0.0, -1.0], [0.4, 0.1, -1.0], [-0.3, 0.5, -0.8]] {
            let t = g.ray_cast(&o, &d, 100.0);
            let l = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            let u = [d[0] / l.sqrt(), d[1] / l.sqrt(), d[2] / l.sqrt()];
            let p = [o[0] + t * u[0], o[1] + t * u[1], o[2] + t * u[2]];
            assert!((p[2] - (0.3 * p[0] - 0.2 * p[1] - 10.0)).abs() < 1e-9, "{d:?} {t}");
        }
        assert!(g.ray_cast(&o, &[0.0, 0.0, 1.0], 100.0).is_nan());
        assert!(g.ray_cast(&o, &[0.0, 0.0, -1.0], 5.0).is_nan());
        assert!(g.ray_cast(&[-5.0, 20.0, 0.0], &[-1.0, 0.0, -0.1], 100.0).is_nan());
    }

    /// Rough terrain on 0.25 m cells: a 1 m sine relief plus 0.3 m hash noise at every sample
    /// (sizes not multiples of the block, so the last blocks are partial).
    fn rough_grid(nx: usize, ny: usize) -> HeightGrid {
        let dx = 0.25;
        let mut z = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                let (x, y) = (i as f64 * dx, j as f64 * dx);
                let noise = (((i * 7919 + j * 104_729) % 1000) as f64 / 1000.0 - 0.5) * 0.6;
                z.push((x * 0.9).sin() * (y * 0.7).cos() + 0.05 * x + noise);
            }
        }
        HeightGrid::new(0.0, 0.0, dx, dx, nx, ny, z).unwrap()
    }

    /// Rough terrain (a 1 m sine relief plus 0.3 m hash noise at every sample), rays from 0.5
    /// to 6 m above it at every angle: the first hit agrees with a brute-force march of
    /// ray_z - height in 1 mm steps, so skipping blocks never steps over the surface.
    #[test]
    fn block_skipping_finds_the_first_hit_of_a_brute_force_march() {
        let g = rough_grid(83, 61);
        let mut checked = 0;
        for k in 0..400 {
            let f = k as f64;
            let (x, y) = (2.0 + (f * 0.37).fract() * 16.0, 2.0 + (f * 0.61).fract() * 11.0);
            let o = [x, y, g.height(x, y) + 0.5 + (f * 0.13).fract() * 5.5];
            let a = f * 2.399;
            let down = 0.1 + (f * 0.29).fract() * 0.9;
            let d = [a.cos(), a.sin(), -down];
            let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let u = [d[0] / l, d[1] / l, d[2] / l];
            let t = g.ray_cast(&o, &d, 30.0);
            let above = |t: f64| o[2] + t * u[2] - g.height(o[0] + t * u[0], o[1] + t * u[1]);
            let mut brute = f64::NAN;
            let mut s = 0.0;
            while s <= 30.0 {
                let h = above(s);
                if h.is_nan() {
                    break;
                }
                if h <= 0.0 {
                    brute = s;
                    break;
                }
                s += 1e-3;
            }
            if brute.is_nan() {
                assert!(t.is_nan() || above(t).abs() < 1e-9, "ray {k}: hit at {t} where the march found none");
            } else {
                assert!((t - brute).abs() <= 1.01e-3, "ray {k}: {t} against brute force {brute}");
                checked += 1;
            }
        }
        assert!(checked > 200, "only {checked} rays hit");
    }

    /// Skipping blocks gives the cell walk's own hit to the bit, for rays from inside the grid
    /// and from outside it (entering through an edge), grazing ones included.
    #[test]
    fn block_skipping_returns_the_cell_walks_hit_to_the_bit() {
        let g = rough_grid(77, 53);
        let (mut hits, mut outside) = (0, 0);
        for k in 0..4000 {
            let f = k as f64;
            // Half the origins lie beyond the grid's edges.
            let (x, y) = (-4.0 + (f * 0.37).fract() * 27.0, -4.0 + (f * 0.61).fract() * 21.0);
            let o = [x, y, 1.5 + (f * 0.13).fract() * 6.0];
            let a = f * 2.399;
            let d = [a.cos(), a.sin(), -(0.02 + (f * 0.29).fract() * 0.9)];
            let (t, t_cells) = (g.ray_cast(&o, &d, 40.0), g.walk(&o, &d, 40.0, false));
            assert_eq!(t.to_bits(), t_cells.to_bits(), "ray {k}: {t} against the cell walk's {t_cells}");
            hits += t.is_finite() as usize;
            outside += (t.is_finite() && g.height(x, y).is_nan()) as usize;
        }
        assert!(hits > 1000 && outside > 200, "{hits} hits, {outside} from outside the grid");
    }
}
