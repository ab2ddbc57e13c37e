//! A pinhole camera over a height grid: ray-cast rendering of the truth terrain with a
//! procedural seafloor texture (sediment, shells, rock tone), lit from the vehicle.

use super::grid::HeightGrid;
use crate::geom::Vec3;

/// Pinhole intrinsics (pixels) and image size.
#[derive(Debug, Clone, Copy)]
pub struct Pinhole {
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Pinhole {
    /// Square pixels from a horizontal field of view, principal point at the centre.
    pub fn from_fov(width: usize, height: usize, hfov_deg: f64) -> Self {
        let fx = (width as f64 / 2.0) / (hfov_deg.to_radians() / 2.0).tan();
        Self { width, height, fx, fy: fx, cx: (width as f64 - 1.0) / 2.0, cy: (height as f64 - 1.0) / 2.0 }
    }

    /// Unit ray in the camera frame (x right, y down, z forward) through pixel (col, row).
    pub fn ray(&self, col: f64, row: f64) -> Vec3 {
        let (x, y) = ((col - self.cx) / self.fx, (row - self.cy) / self.fy);
        let l = (x * x + y * y + 1.0).sqrt();
        [x / l, y / l, 1.0 / l]
    }
}

#[inline]
fn hash(ix: i64, iy: i64, seed: u64) -> f64 {
    let mut h =
        (ix as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (iy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F) ^ seed;
    h ^= h >> 33;
    h = h.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    h ^= h >> 33;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth value noise in [0, 1] at (x, y) / scale.
fn value_noise(x: f64, y: f64, scale: f64, seed: u64) -> f64 {
    let (fx, fy) = (x / scale, y / scale);
    let (ix, iy) = (fx.floor() as i64, fy.floor() as i64);
    let (tx, ty) = (fx - ix as f64, fy - iy as f64);
    let s = |t: f64| t * t * (3.0 - 2.0 * t);
    let (sx, sy) = (s(tx), s(ty));
    let a = hash(ix, iy, seed) + sx * (hash(ix + 1, iy, seed) - hash(ix, iy, seed));
    let b = hash(ix, iy + 1, seed) + sx * (hash(ix + 1, iy + 1, seed) - hash(ix, iy + 1, seed));
    a + sy * (b - a)
}

/// Seafloor albedo in [0, 1] at world (east, north): sediment at three scales plus sparse
/// bright shells (0.05 m discs in 0.25 m cells).
pub fn albedo(x: f64, y: f64, seed: u64) -> f64 {
    let sediment = 0.5 * value_noise(x, y, 0.6, seed)
        + 0.3 * value_noise(x, y, 0.15, seed ^ 1)
        + 0.2 * value_noise(x, y, 0.04, seed ^ 2);
    let (cx, cy) = ((x / 0.25).floor(), (y / 0.25).floor());
    let mut a = 0.25 + 0.5 * sediment;
    if hash(cx as i64, cy as i64, seed ^ 7) < 0.08 {
        let (px, py) = (
            (cx + 0.2 + 0.6 * hash(cx as i64, cy as i64, seed ^ 8)) * 0.25,
            (cy + 0.2 + 0.6 * hash(cx as i64, cy as i64, seed ^ 9)) * 0.25,
        );
        if (x - px).powi(2) + (y - py).powi(2) < 0.025f64.powi(2) {
            a = 0.95;
        }
    }
    a
}

/// Render an image (row-major height x width, values >= 0; NaN where a ray misses) from a
/// camera at `origin` with camera-to-world rotation `rot` (columns: right, down, forward in
/// ENU). The light is at the camera: intensity = albedo * cos(incidence) / (1 + (r / 4 m)^2).
/// Also returns the world hit points of the four image corners (NaN on a miss).
pub fn render(
    grid: &HeightGrid,
    cam: &Pinhole,
    origin: &Vec3,
    rot: &[[f64; 3]; 3],
    max_range_m: f64,
    seed: u64,
) -> (Vec<f32>, [Vec3; 4]) {
    let world = |d: &Vec3| {
        [
            rot[0][0] * d[0] + rot[0][1] * d[1] + rot[0][2] * d[2],
            rot[1][0] * d[0] + rot[1][1] * d[1] + rot[1][2] * d[2],
            rot[2][0] * d[0] + rot[2][1] * d[1] + rot[2][2] * d[2],
        ]
    };
    let hit = |col: f64, row: f64| -> Option<(Vec3, Vec3, f64)> {
        let d = world(&cam.ray(col, row));
        let t = grid.ray_cast(origin, &d, max_range_m);
        if !t.is_finite() {
            return None;
        }
        Some(([origin[0] + t * d[0], origin[1] + t * d[1], origin[2] + t * d[2]], d, t))
    };
    let mut img = vec![f32::NAN; cam.width * cam.height];
    for row in 0..cam.height {
        for col in 0..cam.width {
            if let Some((p, d, t)) = hit(col as f64, row as f64) {
                let n = grid.normal(p[0], p[1]);
                let cos = -(n[0] * d[0] + n[1] * d[1] + n[2] * d[2]);
                let light = cos.max(0.0) / (1.0 + (t / 4.0).powi(2));
                img[row * cam.width + col] = (albedo(p[0], p[1], seed) * light) as f32;
            }
        }
    }
    let (w, h) = (cam.width as f64 - 1.0, cam.height as f64 - 1.0);
    let corner = |c, r| hit(c, r).map(|x| x.0).unwrap_or([f64::NAN; 3]);
    (img, [corner(0.0, 0.0), corner(w, 0.0), corner(w, h), corner(0.0, h)])
}
