"""The long-running check: a simulated survey of many hours at the full ping rate, replayed
faster than real time through the pipeline step exactly as the live loop runs it (bounded
records, the unbounded map), with memory, latency and the filter's health checked as it goes.

The survey: an AUV at ``speed_m_s`` and ``altitude_m`` flies a lawnmower over a square of
synthetic bathymetry (:func:`seaspline.sim.terrain.synthetic_bathymetry`), back and forth
for as long as asked, so the map's window moves, tiles are stored and re-entered; the DVL is
the simulator's (:class:`seaspline.sim.dvl.DvlModel`: noise, dropouts, fish) and the map
starts from the DEM. Every ``check_every`` pings: RSS (``/proc/self/status`` VmRSS), the
smallest eigenvalue of the window covariance's control-point block (B is held on the navigation,
as live holds it, so its own block is zero) and the covariance's largest asymmetry, NaN in the state,
the covariance or the command. Per simulated hour: ping latency p50 and p99 (the step,
timed around the call).
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from seaspline.frames import beam_directions_world, beam_vectors_body
from seaspline.io.dem import Dem, height_grid, read_dem, write_dem
from seaspline.io.dive import DEFAULT_BEAMS, Noise
from seaspline.replay.config import RunConfig
from seaspline.replay.step import PingInput, ReplayStep
from seaspline.replay.step_factory import build_live_step
from seaspline.sim.dvl import DvlModel
from seaspline.sim.terrain import synthetic_bathymetry

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class SoakSettings:
    """The simulated survey (metres, seconds, hertz)."""

    hours: float = 24.0
    rate_hz: float = 5.0
    speed_m_s: float = 1.0
    altitude_m: float = 5.0
    #: The lawnmower's square side and line spacing, m.
    area_m: float = 600.0
    line_spacing_m: float = 25.0
    cp_per_km: float = 50.0
    check_every: int = 10_000
    #: The step keeps this many pings' records (the live loop's default).
    step_records: int = 1000
    seed: int = 0


@dataclass
class SoakCheck:
    """One check, after ``pings`` pings (``hours`` of simulated time)."""

    pings: int
    hours: float
    rss_mb: float
    min_eigenvalue: float
    #: max |P - P^T| / max |P|.
    max_asymmetry: float
    #: Count of NaN in the state, the covariance and the command since the last check.
    nan: int
    #: Tiles the unbounded map has created (it grows only with the area covered).
    map_tiles: int


@dataclass
class SoakHour:
    """Step latency over one simulated hour, ms: wall time, and this process's CPU time over
    all its threads (what the step costs, whatever else the machine runs)."""

    hour: int
    pings: int
    p50_ms: float
    p99_ms: float
    cpu_p50_ms: float
    cpu_p99_ms: float


@dataclass
class SoakReport:
    settings: SoakSettings
    checks: list[SoakCheck] = field(default_factory=list)
    hours: list[SoakHour] = field(default_factory=list)
    wall_s: float = 0.0
    pings: int = 0
    commands_valid: int = 0
    #: Pings the step still holds records of at the end (bounded by ``step_records``).
    records_kept: int = 0

    def verdict(self) -> dict[str, float | bool]:
        """The figures the goal is stated in: RSS growth after the first hour's warm-up, the
        last hour's p99 against the first's, the smallest eigenvalue, NaN."""
        warm = [c for c in self.checks if c.hours >= 1.0] or self.checks
        rss0, rss1 = warm[0].rss_mb, self.checks[-1].rss_mb
        p99_first, p99_last = self.hours[0].p99_ms, self.hours[-1].p99_ms
        cpu_first, cpu_last = self.hours[0].cpu_p99_ms, self.hours[-1].cpu_p99_ms
        min_eig = min(c.min_eigenvalue for c in self.checks)
        return {
            "rss_growth": rss1 / rss0 - 1.0,
            "p99_last_over_first": p99_last / p99_first,
            "cpu_p99_last_over_first": cpu_last / cpu_first,
            "min_eigenvalue": min_eig,
            "max_asymmetry": max(c.max_asymmetry for c in self.checks),
            "nan": sum(c.nan for c in self.checks),
            "valid_fraction": self.commands_valid / max(self.pings, 1),
        }


def rss_mb() -> float:
    """This process's resident set, MB (Linux; NaN elsewhere)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


def lawnmower(area_m: float, spacing_m: float) -> F64:
    """A closed route (m, 2): lines along east ``spacing_m`` apart over a square of side
    ``area_m`` centred on 0, then the same lines back, offset by half a spacing."""
    half = area_m / 2.0
    pts: list[tuple[float, float]] = []
    n_lines = int(area_m // spacing_m) + 1
    for j in range(n_lines):
        y = -half + j * spacing_m
        xs = (-half, half) if j % 2 == 0 else (half, -half)
        pts += [(xs[0], y), (xs[1], y)]
    for j in range(n_lines - 2, -1, -1):
        y = -half + (j + 0.5) * spacing_m
        xs = (half, -half) if (n_lines - 2 - j) % 2 == 0 else (-half, half)
        pts += [(xs[0], y), (xs[1], y)]
    pts.append(pts[0])
    return np.asarray(pts, dtype=float)


class Route:
    """Position and heading along a closed polyline at constant speed."""

    def __init__(self, waypoints: F64) -> None:
        seg = np.diff(waypoints, axis=0)
        self.length_m = np.linalg.norm(seg, axis=1)
        keep = self.length_m > 0
        self.start = waypoints[:-1][keep]
        self.seg = seg[keep]
        self.length_m = self.length_m[keep]
        self.cum_m = np.concatenate([[0.0], np.cumsum(self.length_m)])

    def at(self, distance_m: F64) -> tuple[F64, F64]:
        """(n, 2) positions and (n,) headings (deg, clockwise from north) at ``distance_m``."""
        d = np.mod(distance_m, self.cum_m[-1])
        i = np.clip(np.searchsorted(self.cum_m, d, side="right") - 1, 0, len(self.seg) - 1)
        frac = (d - self.cum_m[i]) / self.length_m[i]
        pos = self.start[i] + frac[:, None] * self.seg[i]
        heading = np.degrees(np.arctan2(self.seg[i, 0], self.seg[i, 1])) % 360.0
        return pos, heading


def soak(
    settings: SoakSettings,
    progress: Callable[[SoakCheck], None] | None = None,
    work_dir: Path | None = None,
) -> SoakReport:
    """Run the soak; ``progress`` is called at every check."""
    s = settings
    rng = np.random.default_rng(s.seed)
    margin = 60.0
    extent = (-s.area_m / 2 - margin, -s.area_m / 2 - margin, s.area_m / 2 + margin, s.area_m / 2 + margin)
    with tempfile.TemporaryDirectory(dir=work_dir) as tmp:
        dem_file = Path(tmp) / "soak_dem.tif"
        write_dem(synthetic_bathymetry(extent, rng, spacing_m=1.0), dem_file)
        dem = read_dem(dem_file)
        return _soak(s, rng, dem, dem_file, progress)


def _soak(
    s: SoakSettings,
    rng: np.random.Generator,
    dem: Dem,
    dem_file: Path,
    progress: Callable[[SoakCheck], None] | None,
) -> SoakReport:
    grid = height_grid(dem)
    route = Route(lawnmower(s.area_m, s.line_spacing_m))
    dvl = DvlModel()
    body = beam_vectors_body([a for a, _ in DEFAULT_BEAMS], [t for _, t in DEFAULT_BEAMS])
    # As `seaspline live --dem` flies: no relief memory (docs/decisions/13-survey-scale-choice.md
    # "Relief memory"), the footprint blend on.
    cfg = RunConfig(init="dem", cp_per_km=s.cp_per_km, relief_memory=False, footprint_blend=True)
    n_total = round(s.hours * 3600.0 * s.rate_hz)
    per_hour = round(3600.0 * s.rate_hz)
    block = 1000
    dt = 1.0 / s.rate_hz
    report = SoakReport(s)
    step: ReplayStep | None = None
    lat_hour: list[float] = []
    cpu_hour: list[float] = []
    nan_since = 0
    wall0 = time.perf_counter()
    prev_alt = math.nan
    for b0 in range(0, n_total, block):
        idx = np.arange(b0, min(b0 + block, n_total))
        t = idx * dt
        en, heading = route.at(np.asarray(s.speed_m_s * t, dtype=float))
        ground = grid.height(en)
        up = ground + s.altitude_m
        pos = np.column_stack([en, up])
        dirs = beam_directions_world(heading, np.zeros(len(idx)), np.zeros(len(idx)), body)
        ranges = dvl.measure(grid, pos, dirs, rng)
        nav = pos + rng.normal(0.0, 0.05, pos.shape)
        for j, i in enumerate(idx):
            if step is None:
                # Built as live builds it (the DEM map holds B on the navigation by default).
                step = build_live_step(
                    cfg,
                    Noise(),
                    ranges[j],
                    dem=dem,
                    dem_file=dem_file,
                    start_en=(float(en[j, 0]), float(en[j, 1])),
                    first_heading_deg=float(heading[j]),
                    t0_s=float(t[j]),
                    max_records=s.step_records,
                )
            c0, u0 = time.perf_counter(), time.process_time()
            cmd = step.step(
                PingInput(
                    t_s=float(t[j]),
                    position_m=nav[j],
                    dvl_position_m=nav[j],
                    directions=dirs[j],
                    ranges_m=ranges[j],
                    heading_deg=float(heading[j]),
                    previous_altitude_m=prev_alt,
                )
            )
            lat_hour.append(time.perf_counter() - c0)
            cpu_hour.append(time.process_time() - u0)
            prev_alt = s.altitude_m
            if cmd is not None and cmd.valid:
                report.commands_valid += 1
                nan_since += int(not (np.isfinite(cmd.normal).all() and math.isfinite(cmd.heading_deg)))
            report.pings += 1
            n = int(i) + 1
            if n % per_hour == 0 or n == n_total:
                lat, cpu = np.asarray(lat_hour) * 1e3, np.asarray(cpu_hour) * 1e3
                report.hours.append(
                    SoakHour(
                        len(report.hours),
                        len(lat),
                        float(np.median(lat)),
                        float(np.percentile(lat, 99)),
                        float(np.median(cpu)),
                        float(np.percentile(cpu, 99)),
                    )
                )
                lat_hour, cpu_hour = [], []
            if n % s.check_every == 0 or n == n_total:
                assert step.f is not None
                cov = np.asarray(step.f.covariance())
                state = np.asarray(step.f.state())
                nan_since += int(np.count_nonzero(~np.isfinite(cov)) + np.count_nonzero(~np.isfinite(state)))
                # The control points' block (the state's last three are B): with B held on the
                # navigation, as live holds it, B's prior and walk are zero and so is its block.
                sym = 0.5 * (cov + cov.T)[:-3, :-3]
                stored = getattr(step.f, "map", None)
                check = SoakCheck(
                    pings=n,
                    hours=n / (3600.0 * s.rate_hz),
                    rss_mb=rss_mb(),
                    min_eigenvalue=float(np.linalg.eigvalsh(sym)[0]) if np.isfinite(cov).all() else math.nan,
                    max_asymmetry=float(
                        np.max(np.abs(cov - cov.T)) / max(float(np.max(np.abs(cov))), 1e-300)
                    ),
                    nan=nan_since,
                    map_tiles=int(stored.map_stats["tiles_created"]) if stored is not None else 0,
                )
                nan_since = 0
                report.checks.append(check)
                if progress is not None:
                    progress(check)
    report.wall_s = time.perf_counter() - wall0
    report.records_kept = len(step.rec.t_s) if step is not None else 0
    return report


def markdown(report: SoakReport) -> str:
    """The report as markdown: per hour latency, the checks (every tenth), the verdict."""
    v = report.verdict()
    s = report.settings
    lines = [
        f"{s.hours:g} h at {s.rate_hz:g} Hz ({report.pings} pings) in {report.wall_s / 60:.1f} min wall "
        f"({report.pings / max(report.wall_s, 1e-9):.0f} pings/s); {s.speed_m_s:g} m/s lawnmower over "
        f"{s.area_m:g} m, {s.cp_per_km:g} cp/km, DEM init",
        "",
        f"- RSS growth after the first hour: {100 * v['rss_growth']:+.1f} %",
        f"- p99 last hour / first hour: {v['p99_last_over_first']:.2f} wall, "
        f"{v['cpu_p99_last_over_first']:.2f} process CPU",
        f"- smallest covariance eigenvalue: {v['min_eigenvalue']:.3e}; largest asymmetry "
        f"{v['max_asymmetry']:.1e}",
        f"- NaN: {v['nan']}; valid commands {100 * v['valid_fraction']:.1f} %",
        "",
        "| hour | pings | p50 ms | p99 ms | CPU p50 ms | CPU p99 ms |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    lines += [
        f"| {h.hour} | {h.pings} | {h.p50_ms:.3f} | {h.p99_ms:.3f} | {h.cpu_p50_ms:.3f} | "
        f"{h.cpu_p99_ms:.3f} |"
        for h in report.hours
    ]
    lines += ["", "| pings | hours | RSS MB | min eigenvalue | asymmetry | NaN | map tiles |"]
    lines += ["|---:|---:|---:|---:|---:|---:|---:|"]
    every = max(len(report.checks) // 12, 1)
    shown = report.checks[::every]
    if shown[-1] is not report.checks[-1]:
        shown.append(report.checks[-1])
    for c in shown:
        lines.append(
            f"| {c.pings} | {c.hours:.2f} | {c.rss_mb:.1f} | {c.min_eigenvalue:.3e} | "
            f"{c.max_asymmetry:.1e} | {c.nan} | {c.map_tiles} |"
        )
    return "\n".join(lines)
