//! Long-run reliability of the unbounded map: 10^7 filter updates on a lawnmower survey flown
//! back and forth over synthetic terrain, so the window moves all the time and the tiles are
//! stored and re-entered on every pass.
//!
//! Run the full length with
//! `cargo test --release -p seaspline-core -- --ignored --nocapture long_run`.
//! `cargo test` runs the same checks on a short survey.
//!
//! An update is one beam measurement the filter used (`FilterStats::used`); a ping has four
//! beams, so 10^7 updates are about 2.5 x 10^6 pings. Checked, and printed at the end:
//! - no NaN or infinity in the window state (every ping), the command (every ping), the
//!   window covariance and the stored tiles (every [`CHECK_EVERY_UPDATES`]);
//! - the window covariance symmetric (largest |P_ij - P_ji|) and positive semi-definite (its
//!   smallest eigenvalue from faer's self-adjoint eigen decomposition), every
//!   [`CHECK_EVERY_UPDATES`];
//! - memory flat: after the first pass has covered the survey no tile is created and the
//!   window keeps its size; (Linux) VmRSS grows by less than [`MAX_RSS_GROWTH`] over the
//!   second half of the run.
//!
//! Printed, never asserted:
//! - per-update cost: the median per update of the 10^4-update chunks in the first and the
//!   last tenth of the run, as wall time of the map's calls and (Linux) as this thread's CPU
//!   time for the whole loop, with the share of time it waited for a CPU (the machine may be
//!   shared);
//! - the map's height error under the vehicle after the first pass (metres and the map's own
//!   sigmas) and the bias at the end.

use std::time::{Duration, Instant};

use faer::{MatRef, Side};
use seaspline_core::filter::{FilterConfig, MeasurementModel};
use seaspline_core::map::{HeightPrior, PlanePrior, TILE_CP};
use seaspline_core::{Lattice, SplineCommand, SplineTerrainMap, Vec3};

/// Updates of the full run.
const LONG_RUN_UPDATES: u64 = 10_000_000;
/// Updates of the version `cargo test` runs.
const SHORT_RUN_UPDATES: u64 = 100_000;
/// Updates between the covariance checks (and the length of one timing chunk).
const CHECK_EVERY_UPDATES: u64 = 10_000;
/// Largest allowed VmRSS growth over the second half of the run.
const MAX_RSS_GROWTH: f64 = 0.05;
/// Smallest eigenvalue allowed, relative to the largest: round-off of a 435 x 435
/// decomposition is about n eps = 1e-13.
const PSD_TOL: f64 = 1e-11;
/// Largest |P_ij - P_ji| allowed, relative to the largest diagonal entry.
const SYMMETRY_TOL: f64 = 1e-12;

const SPACING_M: f64 = 5.0;
const WINDOW_CP: usize = 12;
const ALTITUDE_M: f64 = 4.0;
const SPEED_M_S: f64 = 1.5;
const PING_INTERVAL_S: f64 = 0.2;
const RANGE_SIGMA_M: f64 = 0.05;
const MIN_SLOPE_RAD: f64 = 0.05;
/// Mean slope (d up / d east, d up / d north) of the truth, for the first window's prior plane.
const MEAN_SLOPE: [f64; 2] = [0.08, -0.05];

/// Truth terrain, up metres at (east, north): a slope with smooth bumps.
fn truth(e: f64, n: f64) -> f64 {
    -30.0 + 0.08 * e - 0.05 * n + 1.5 * (e / 23.0).sin() * (n / 31.0).cos()
}

/// Slant range along unit `d` from `p` to the truth (bisection on the height difference).
fn range_to(p: &Vec3, d: &Vec3) -> f64 {
    let f = |t: f64| p[2] + t * d[2] - truth(p[0] + t * d[0], p[1] + t * d[1]);
    let (mut lo, mut hi) = (0.0, 1.0);
    while f(hi) > 0.0 {
        hi *= 2.0;
    }
    // 50 halvings of a bracket under 100 m leave under 1e-13 m.
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if f(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Four Janus beams 30 degrees off vertical, turned with the compass heading.
fn janus(heading_rad: f64) -> [Vec3; 4] {
    let (s, c) = (30f64.to_radians().sin(), 30f64.to_radians().cos());
    [45.0f64, 135.0, 225.0, 315.0].map(|a| {
        let az = a.to_radians() + heading_rad;
        [s * az.sin(), s * az.cos(), -c]
    })
}

/// Deterministic standard normal deviates (splitmix64, Box-Muller).
struct Gauss(u64);
impl Gauss {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        // In (0, 1]: the logarithm below stays finite.
        ((z >> 11) + 1) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// A lawnmower over [-half_east_m, half_east_m] x [-half_north_m, half_north_m]: east-west
/// lines `line_spacing_m` apart, flown to the end and back along the same path.
struct Survey {
    half_east_m: f64,
    half_north_m: f64,
    line_spacing_m: f64,
}

impl Survey {
    fn vertices(&self) -> Vec<[f64; 2]> {
        let n_lines = (2.0 * self.half_north_m / self.line_spacing_m).floor() as usize + 1;
        let mut v = Vec::with_capacity(2 * n_lines);
        for k in 0..n_lines {
            let n = -self.half_north_m + k as f64 * self.line_spacing_m;
            let (a, b) = if k % 2 == 0 { (-1.0, 1.0) } else { (1.0, -1.0) };
            v.push([a * self.half_east_m, n]);
            v.push([b * self.half_east_m, n]);
        }
        v
    }

    /// Tiles a window centred within a quarter window of any track point can touch.
    fn max_tiles(&self) -> usize {
        let reach_cp = WINDOW_CP as f64;
        let tiles = |half_m: f64| {
            let lo = (-half_m / SPACING_M - reach_cp).floor() as i64;
            let hi = (half_m / SPACING_M + reach_cp).ceil() as i64;
            (hi.div_euclid(TILE_CP as i64) - lo.div_euclid(TILE_CP as i64) + 1) as usize
        };
        tiles(self.half_east_m) * tiles(self.half_north_m)
    }
}

/// Position (east, north) and compass heading at arc length `s_m` along a polyline flown to
/// its end and back, repeatedly.
struct Track {
    vertices: Vec<[f64; 2]>,
    /// Arc length at each vertex, metres.
    at_m: Vec<f64>,
}

impl Track {
    fn new(vertices: Vec<[f64; 2]>) -> Self {
        let mut at_m = vec![0.0];
        for w in vertices.windows(2) {
            let last = *at_m.last().unwrap();
            at_m.push(last + (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]));
        }
        Self { vertices, at_m }
    }

    fn length_m(&self) -> f64 {
        *self.at_m.last().unwrap()
    }

    fn at(&self, s_m: f64) -> ([f64; 2], f64) {
        let len = self.length_m();
        let t = s_m.rem_euclid(2.0 * len);
        let (t, back) = if t > len { (2.0 * len - t, true) } else { (t, false) };
        let k = self.at_m.partition_point(|&a| a <= t).clamp(1, self.vertices.len() - 1) - 1;
        let (a, b) = (self.vertices[k], self.vertices[k + 1]);
        let f = (t - self.at_m[k]) / (self.at_m[k + 1] - self.at_m[k]);
        let p = [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])];
        let (de, dn) = if back { (a[0] - b[0], a[1] - b[1]) } else { (b[0] - a[0], b[1] - a[1]) };
        (p, de.atan2(dn))
    }
}

/// No a-priori DEM: every tile starts from the fallback plane.
struct NoPrior;
impl HeightPrior for NoPrior {
    fn heights(&mut self, _: &[f64], _: &[f64], _: &mut [f64]) {}
}

/// A size field of /proc/self/status ("VmRSS:", "VmHWM:"), bytes (None off Linux).
fn proc_status_bytes(field: &str) -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(field))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Resident set size of this process, bytes (None off Linux).
fn rss_bytes() -> Option<u64> {
    proc_status_bytes("VmRSS:")
}

/// This thread's time on a CPU and waiting for one, nanoseconds (None off Linux).
fn thread_sched_ns() -> Option<[u64; 2]> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let mut f = s.split_whitespace().map(|v| v.parse::<u64>().ok());
    Some([f.next()??, f.next()??])
}

fn command_is_finite(c: &SplineCommand) -> bool {
    let o = &c.orientation;
    c.valid
        && o.heading_rad.is_finite()
        && o.tilt_rad.is_finite()
        && o.slope_rad.is_finite()
        && c.normal.iter().all(|v| v.is_finite())
        && c.distance_m.is_finite()
        && c.tilt_sigma_rad.is_finite()
        // A held heading has no uncertainty to give.
        && (o.heading_held || c.heading_sigma_rad.is_finite())
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// What one covariance check found.
struct CovCheck {
    min_eig: f64,
    max_eig: f64,
    asymmetry: f64,
    max_diag: f64,
}

fn check_covariance(cov: &[f64], n: usize) -> CovCheck {
    assert!(cov.iter().all(|v| v.is_finite()), "non-finite covariance entry");
    let mut asymmetry = 0.0f64;
    let mut max_diag = 0.0f64;
    for i in 0..n {
        max_diag = max_diag.max(cov[i * n + i]);
        for j in 0..i {
            asymmetry = asymmetry.max((cov[i * n + j] - cov[j * n + i]).abs());
        }
    }
    let eig = MatRef::from_row_major_slice(cov, n, n).self_adjoint_eigenvalues(Side::Lower).expect("eigenvalues");
    CovCheck { min_eig: eig[0], max_eig: eig[n - 1], asymmetry, max_diag }
}

/// Fly `survey` until the filter has used `n_updates` beams, checking as the module says.
fn long_run(n_updates: u64, survey: &Survey) {
    let wall = Instant::now();
    let rss_start = rss_bytes();
    let lattice = Lattice::new(SPACING_M, [0.0, 0.0]).unwrap();
    let config = FilterConfig {
        sigma_xy_m: 0.3,
        sigma_z_m: 2.0,
        sigma_bias_m: 0.5,
        bias_walk_m_per_sqrt_s: 0.001,
        range_sigma_m: RANGE_SIGMA_M,
        position_sigma_m: 0.2,
        prior_correlation_spacings: 1.0,
        model: MeasurementModel::Normal,
        ..Default::default()
    };
    let track = Track::new(survey.vertices());
    let ([e0, n0], _) = track.at(0.0);
    // The first window's prior: the plane through the start with the mean slope, as an online
    // initialisation gives (a plane metres off would put the first pings outside the gate).
    let [ge, gn] = MEAN_SLOPE;
    let k = 1.0 / (1.0 + ge * ge + gn * gn).sqrt();
    let start_plane = PlanePrior { point: [e0, n0, truth(e0, n0)], normal: [-ge * k, -gn * k, k] };
    let mut map = SplineTerrainMap::new(lattice, config, WINDOW_CP, Box::new(NoPrior), start_plane, [e0, n0]).unwrap();
    let n_states = map.n_window_states();
    let mut gauss = Gauss(16);
    let mut reports = Vec::with_capacity(4);
    let step_m = SPEED_M_S * PING_INTERVAL_S;

    let mut pings: u64 = 0;
    let mut next_check = CHECK_EVERY_UPDATES;
    let mut chunk_time = Duration::ZERO;
    let mut chunk_start_used: u64 = 0;
    let mut chunk_ns_per_update: Vec<f64> = Vec::new();
    let sched_start = thread_sched_ns();
    let mut chunk_sched_start = sched_start;
    let mut chunk_cpu_ns_per_update: Vec<f64> = Vec::new();
    let (mut min_eig_rel, mut min_eig, mut max_asym_rel, mut max_asym) = (f64::INFINITY, f64::INFINITY, 0.0f64, 0.0);
    let (mut max_height_err_m, mut max_height_err_sigmas) = (0.0f64, 0.0f64);
    // Taken at the first check after the first pass and half the updates: (tiles, tiles
    // created, RSS bytes). The allocator's heap takes a few 10^4 updates to reach its working
    // size (the window's covariance and the eigen decomposition's copy are 1.5 MB each).
    let mut after_warmup: Option<(usize, u64, Option<u64>)> = None;

    while map.stats().used < n_updates {
        // Four beams a ping: this many pings without n_updates used beams means the filter
        // stopped using them.
        assert!(pings < n_updates, "{pings} pings gave only {:?}", map.stats());
        let s_m = pings as f64 * step_m;
        let ([e, n], heading_rad) = track.at(s_m);
        let pos = [e, n, truth(e, n) + ALTITUDE_M];
        let dirs = janus(heading_rad);
        let ranges = dirs.map(|d| range_to(&pos, &d) + RANGE_SIGMA_M * gauss.normal());
        pings += 1;

        let t = Instant::now();
        map.predict(PING_INTERVAL_S).unwrap();
        map.update_into(&pos, &dirs, &ranges, &mut reports).unwrap();
        let cmd = map.command(&pos, heading_rad, MIN_SLOPE_RAD).unwrap();
        chunk_time += t.elapsed();

        assert!(command_is_finite(&cmd), "ping {pings} at ({e:.1}, {n:.1}): {cmd:?}");
        assert!(map.window().state().iter().all(|v| v.is_finite()), "ping {pings}: non-finite state");

        let used = map.stats().used;
        if used < next_check {
            continue;
        }
        next_check += CHECK_EVERY_UPDATES;
        let chunk_updates = (used - chunk_start_used) as f64;
        chunk_ns_per_update.push(chunk_time.as_nanos() as f64 / chunk_updates);
        if let (Some(a), Some(b)) = (chunk_sched_start, thread_sched_ns()) {
            chunk_cpu_ns_per_update.push((b[0] - a[0]) as f64 / chunk_updates);
        }
        chunk_time = Duration::ZERO;
        chunk_start_used = used;

        assert_eq!(map.n_window_states(), n_states);
        let c = check_covariance(map.window().covariance(), n_states);
        assert!(
            c.min_eig >= -PSD_TOL * c.max_eig,
            "update {used}: smallest eigenvalue {:e} of {:e}",
            c.min_eig,
            c.max_eig
        );
        assert!(c.asymmetry <= SYMMETRY_TOL * c.max_diag, "update {used}: asymmetry {:e}", c.asymmetry);
        if c.min_eig / c.max_eig < min_eig_rel {
            (min_eig_rel, min_eig) = (c.min_eig / c.max_eig, c.min_eig);
        }
        if c.asymmetry / c.max_diag > max_asym_rel {
            (max_asym_rel, max_asym) = (c.asymmetry / c.max_diag, c.asymmetry);
        }
        for tile in map.tiles().tiles.values() {
            let mut entries = tile.mean.iter().chain(&tile.var).flatten().chain(tile.gain.iter().flatten().flatten());
            assert!(entries.all(|v| v.is_finite()), "update {used}: non-finite tile entry");
        }
        if s_m >= track.length_m() {
            let (z, sigma) = map.height(e, n);
            let err = (z - truth(e, n)).abs();
            max_height_err_m = max_height_err_m.max(err);
            max_height_err_sigmas = max_height_err_sigmas.max(err / sigma);
            if after_warmup.is_none() && used >= n_updates / 2 {
                after_warmup = Some((map.tiles().len(), map.map_stats().tiles_created, rss_bytes()));
            }
        }
        // The next chunk's CPU time starts after the checks.
        chunk_sched_start = thread_sched_ns();
    }

    let (tiles_warm, created_warm, rss_warm) = after_warmup.expect("the first half of the run covers the survey once");
    let ms = map.map_stats();
    assert_eq!(map.tiles().len(), tiles_warm, "tiles created after the survey was covered");
    assert_eq!(ms.tiles_created, created_warm);
    assert!(map.tiles().len() <= survey.max_tiles(), "{} tiles, at most {}", map.tiles().len(), survey.max_tiles());
    let rss_end = rss_bytes();
    let fs = map.stats();

    let block = (chunk_ns_per_update.len() / 10).max(1);
    let first_last = |v: &[f64]| (median(&v[..block]), median(&v[v.len() - block..]));
    let (first, last) = first_last(&chunk_ns_per_update);
    let wall_s = wall.elapsed().as_secs_f64();
    let sched_end = thread_sched_ns();
    let n_cov = map.n_window_states();
    let cov = map.window().covariance();
    let bias_sigma_m = [3, 2, 1].map(|d| cov[(n_cov - d) * n_cov + n_cov - d].sqrt());
    let mib = |b: Option<u64>| b.map_or("n/a".to_string(), |b| format!("{:.1} MiB", b as f64 / (1u64 << 20) as f64));
    println!(
        "long_run: {} updates in {:.1} s wall ({} pings, {} passes)",
        fs.used,
        wall_s,
        pings,
        (pings as f64 * step_m / track.length_m()).floor()
    );
    println!("  filter: {fs:?}");
    println!(
        "  map: {ms:?}, {} tiles ({} control points), window {} states",
        map.tiles().len(),
        map.n_control_points(),
        n_states
    );
    println!(
        "  wall time of the map's calls per update, median of the {block} chunk(s) of {CHECK_EVERY_UPDATES} updates: first {first:.0} ns, last {last:.0} ns, last / first {:.3}",
        last / first
    );
    if chunk_cpu_ns_per_update.len() == chunk_ns_per_update.len() {
        let (first, last) = first_last(&chunk_cpu_ns_per_update);
        println!(
            "  thread CPU time of the whole loop per update, same chunks: first {first:.0} ns, last {last:.0} ns, last / first {:.3}",
            last / first
        );
    }
    if let (Some(a), Some(b)) = (sched_start, sched_end) {
        println!("  waited for a CPU {:.1}% of the wall time", 100.0 * (b[1] - a[1]) as f64 * 1e-9 / wall_s);
    }
    println!("  covariance: smallest eigenvalue {min_eig:e} ({min_eig_rel:e} of the largest), largest |P_ij - P_ji| {max_asym:e} ({max_asym_rel:e} of the largest variance)");
    println!(
        "  height error under the vehicle after the first pass: max {max_height_err_m:.4} m, max {max_height_err_sigmas:.1} sigma"
    );
    println!("  bias at the end {:?} m, sigma {bias_sigma_m:?} m", map.bias());
    println!(
        "  VmRSS at the start {}, at half the updates {}, at the end {} (peak VmHWM {})",
        mib(rss_start),
        mib(rss_warm),
        mib(rss_end),
        mib(proc_status_bytes("VmHWM:"))
    );

    if let (Some(a), Some(b)) = (rss_warm, rss_end) {
        let growth = b as f64 / a as f64 - 1.0;
        assert!(growth < MAX_RSS_GROWTH, "VmRSS grew {:.1}% ({} -> {})", 100.0 * growth, mib(rss_warm), mib(rss_end));
    }
}

/// The full run (about 2.5 x 10^6 pings over a 400 m x 300 m survey).
/// `cargo test --release -p seaspline-core -- --ignored --nocapture long_run`
#[test]
#[ignore = "10^7 updates: minutes in a release build"]
fn long_run_ten_million_updates() {
    long_run(LONG_RUN_UPDATES, &Survey { half_east_m: 200.0, half_north_m: 150.0, line_spacing_m: 25.0 });
}

/// The same checks on a 100 m x 60 m survey flown about 16 times.
#[test]
fn long_run_short() {
    long_run(SHORT_RUN_UPDATES, &Survey { half_east_m: 50.0, half_north_m: 30.0, line_spacing_m: 20.0 });
}
