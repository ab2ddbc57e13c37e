"""The command line's commands: one typed function per subcommand, called by
:mod:`seaspline.cli.parser` with the parsed arguments. Each validates its arguments, calls
the library and prints a short summary; the work lives in the library. Bad input raises a
:class:`~seaspline.errors.SeasplineError` (or ``OSError``), which the parser turns into one
line on stderr and exit status 2."""

from __future__ import annotations

import math
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from rich.console import Console

from seaspline.cli.progress import stage_progress
from seaspline.closedloop.camera import CameraConfig
from seaspline.errors import SettingsError
from seaspline.io.atomic import atomic_dir
from seaspline.io.output_folder import check_output_folder
from seaspline.replay.config import DEFAULT_WINDOW_CP
from seaspline.sim.sites import DEFAULT_SITE, SITES, get_site

if TYPE_CHECKING:
    from seaspline.choices import SimNavigation, SimRoute, VerticalMode
    from seaspline.live.map_altitude import MapAltitude


def _console() -> Console:
    """A console for the summary tables: the terminal's width, else (a log, a pipe) wide enough
    that no row wraps."""
    return Console() if sys.stdout.isatty() else Console(width=160)


def _fmt1(x: object) -> str:
    return f"{x:.1f}" if isinstance(x, float) else "-"


def sites() -> int:
    """List the built-in sites, one line each."""
    width = max(len(n) for n in SITES)
    for site in SITES.values():
        mark = " (default)" if site.name == DEFAULT_SITE else ""
        print(f"{site.name:<{width}}  {site.summary}{mark}")
    return 0


def simulate(
    site: str | None,
    terrain: str | None,
    out: str,
    seed: int,
    duration_s: float,
    overwrite: bool = False,
    dem_variant: str = "good",
    nav: str = "usbl",
    nav_drift: float = 1.0,
    route: str = "site",
    multibeam: str | None = None,
) -> int:
    """Simulate a pilot-driven survey into the dive folder ``out`` (an existing dive there only
    with ``overwrite``)."""
    from seaspline.sim.dive import LAWNMOWER_MIN_LENGTH_M, SimConfig, simulate_dive
    from seaspline.sim.multibeam import parse_multibeam
    from seaspline.sim.sites import DemVariant

    if site is None and terrain is None:
        raise SettingsError("give --site NAME or --terrain FILE")
    if site is not None:
        get_site(site)
    if not duration_s > 0:
        raise SettingsError(f"--duration-s must be positive, got {duration_s}")
    if not (math.isfinite(nav_drift) and nav_drift >= 0.0):
        raise SettingsError(f"--nav-drift must be a percentage >= 0, got {nav_drift}")
    speed = SimConfig.speed_m_s
    if route == "lawnmower" and speed * duration_s < LAWNMOWER_MIN_LENGTH_M:
        raise SettingsError(
            f"--route lawnmower needs --duration-s of at least {math.ceil(LAWNMOWER_MIN_LENGTH_M / speed)} "
            f"(a {LAWNMOWER_MIN_LENGTH_M:g} m route at {speed:g} m/s), got {duration_s:g}"
        )
    cfg = SimConfig(
        site=site or DEFAULT_SITE,
        seed=seed,
        duration_s=duration_s,
        dem_variant=cast(DemVariant, dem_variant),
        navigation=cast("SimNavigation", nav),
        nav_drift_percent=nav_drift,
        route=cast("SimRoute", route),
        multibeam=None if multibeam is None else parse_multibeam(multibeam),
    )
    with stage_progress("simulating") as report:
        path = simulate_dive(cfg, out, terrain_file=terrain, progress=report, overwrite=overwrite)
    print(f"dive written to {path}")
    return 0


def run(
    dive: str,
    out: str,
    dem: str | None,
    cp_per_km: float | str | None,
    init: str,
    set: list[str] | None,
    site_box: list[float] | None,
    dense: bool = False,
    window_cp: int = DEFAULT_WINDOW_CP,
    map: str | None = None,
    bias: str = "auto",
    nav_drift_percent: float | None = None,
    footprint_blend: bool | None = None,
    relief_memory: bool = True,
    as_recorded: bool = False,
    survey_plane: bool = True,
) -> int:
    """Replay a dive causally and write the result folder ``out``."""
    from seaspline.cli.run_warnings import DegradedRunWarning, degraded_run_warnings
    from seaspline.io.dive import read_dive
    from seaspline.replay.runner import DENSE_WARN_BYTES, RunOptions, dense_cost, replay_to_folder, run_config

    d = read_dive(dive)
    opts = RunOptions(
        dem=dem,
        cp_per_km=cp_per_km,
        init=init,
        settings=tuple(set or []),
        site_box_m=(site_box[0], site_box[1], site_box[2], site_box[3]) if site_box else None,
        dense=dense,
        window_cp=window_cp,
        prior_map=map,
        bias=bias,
        nav_drift_percent=nav_drift_percent,
        footprint_blend=footprint_blend,
        survey_plane=survey_plane,
        relief_memory=relief_memory,
        as_recorded=as_recorded,
    )
    run_config(d, opts)  # bad options fail before the progress bar
    check_output_folder(out, "result", (dive, dem, map))
    if dense and (cost := dense_cost(d, opts)).covariance_bytes > DENSE_WARN_BYTES:
        warnings.warn(cost.line(), DegradedRunWarning, stacklevel=1)
    # The result folder is replaced whole: a run killed or failing at any moment leaves the
    # previous result (or none), never a mix (docs/reliability.md "Nothing lost").
    with stage_progress(f"replaying {d.path.name}") as report, atomic_dir(out) as tmp:
        metrics = replay_to_folder(d, tmp, opts, progress=report)
    sm = metrics["smoothness"]
    auto_choice = metrics.get("cp_per_km_auto")
    auto = (" (auto, fell back)" if auto_choice.get("fallback") else " (auto)") if auto_choice else ""
    print(
        f"{out}: {metrics['filter']['commands_valid']}/{metrics['samples']} valid commands, "
        f"{metrics['init']} init, {metrics['cp_per_km']:g} cp/km{auto}; "
        f"p95 heading change in 5 s (smaller is smoother): "
        f"spline {_fmt1(sm['spline']['p95_change_5s_deg'])} deg, "
        f"DVL-local {_fmt1(sm['dvl']['p95_change_5s_deg'])} deg"
    )
    if (perp_line := _perpendicularity_line(metrics)) is not None:
        print(perp_line)
    recorded = d.path / "step_commands.csv"
    if as_recorded and recorded.exists():
        from seaspline.replay.audit import audit_replay

        audit = audit_replay(recorded, Path(out) / "commands.csv")
        if audit.equal:
            print(audit.line())
        else:
            warnings.warn(audit.line(), DegradedRunWarning, stacklevel=1)
    for line in degraded_run_warnings(metrics, Path(out), d.meta):
        warnings.warn(line, DegradedRunWarning, stacklevel=1)
    print(f"figures and report: seaspline report {out}")
    return 0


def _perpendicularity_line(metrics: dict[str, Any]) -> str | None:
    """With a truth: the 2 m and 10 m medians of the spline, its prior and the peers, one line."""
    perp = metrics.get("truth", {}).get("perpendicularity_deg")
    if not perp:
        return None
    names = (
        ("spline", "spline"),
        ("DVL-local", "dvl"),
        ("pilot", "pilot"),
        ("DEM plane", None),
        ("DEM spline", "prior_spline"),
    )
    parts = []
    for scale, plane in (("within_2m", "dem_plane_2m"), ("within_10m", "dem_plane_10m")):
        cells = []
        for label, key in names:
            v = perp.get(scale, {}).get(key or plane, {}).get("median")
            if v is not None:
                cells.append(f"{label} {_fmt1(v)}")
        parts.append(f"{scale[7:]} " + ", ".join(cells))
    prior = "DEM plane and DEM spline: the prior alone"
    return f"perp. median (deg, against the truth; {prior}): {'; '.join(parts)}"


def report(results: list[str], out: str | None) -> int:
    """Write figures and report.html for result folders of one dive."""
    from seaspline.report.html import write_report

    path = write_report([Path(p) for p in results], Path(out) if out else None)
    print(f"report written to {path}")
    return 0


def export_map(
    result: str, out: str, resolution_m: float | None, box: tuple[float, float, float, float] | None = None
) -> int:
    """Write a result's map as a two-band GeoTIFF (elevation, one-sigma)."""
    from seaspline.io.map_export import export_geotiff

    print(export_geotiff(Path(result), Path(out), resolution_m, box))
    return 0


def export(format: str, result: str, dive: str | None, out: str) -> int:
    """Write a result (and its dive) as an MCAP file (``format`` "mcap")."""
    from seaspline.io.mcap_export import export_mcap

    print(export_mcap(Path(result), Path(out), Path(dive) if dive else None).line())
    return 0


def _time_offsets(items: list[str] | None) -> dict[str, float]:
    """``--time-offset TOPIC=SECONDS`` values as {topic: seconds}."""
    out: dict[str, float] = {}
    for item in items or []:
        topic, sep, value = item.rpartition("=")
        try:
            seconds = float(value)
        except ValueError:
            seconds = float("nan")
        if not sep or not topic or not seconds == seconds or abs(seconds) == float("inf"):
            raise SettingsError(f"--time-offset must be TOPIC=SECONDS with finite seconds, got {item!r}")
        out[topic] = seconds
    return out


def import_log(
    format: str,
    file: str,
    out: str,
    dvl_topic: str | None = None,
    nav_topic: str | None = None,
    imu_topic: str | None = None,
    time_offset: list[str] | None = None,
    assume_heading_deg: float | None = None,
    overwrite: bool = False,
    max_pings: int | None = None,
    sound_speed: float | None = None,
) -> int:
    """Import a vendor log (``format`` "pd0", "waterlinked", "multibeam") or a ROS bag ("rosbag")
    as the dive folder ``out`` (an existing dive there only with ``overwrite``)."""
    ros_options = (dvl_topic, nav_topic, imu_topic, time_offset, assume_heading_deg)
    if assume_heading_deg is not None and not abs(assume_heading_deg) < float("inf"):
        raise SettingsError(f"--assume-heading-deg must be finite, got {assume_heading_deg}")
    if format != "multibeam" and (max_pings is not None or sound_speed is not None):
        raise SettingsError("--max-pings and --sound-speed are multibeam options")
    if format == "multibeam":
        from seaspline.io.multibeam import import_multibeam

        if any(o is not None for o in ros_options):
            raise SettingsError(
                "--dvl-topic, --nav-topic, --imu-topic, --time-offset and "
                "--assume-heading-deg are rosbag options"
            )
        if sound_speed is not None and not abs(sound_speed) < float("inf"):
            raise SettingsError(f"--sound-speed must be finite, got {sound_speed}")
        with stage_progress("import multibeam") as report:
            lines = import_multibeam(
                file,
                out,
                max_pings=max_pings,
                sound_speed_m_s=sound_speed,
                overwrite=overwrite,
                progress=report,
            ).lines()
    elif format == "waterlinked":
        from seaspline.io.waterlinked_import import import_waterlinked

        if any(o is not None for o in ros_options[:4]):
            raise SettingsError("--dvl-topic, --nav-topic, --imu-topic and --time-offset are rosbag options")
        lines = import_waterlinked(
            file, out, assume_heading_deg=assume_heading_deg, overwrite=overwrite
        ).summary_lines()
    elif format == "pd0":
        from seaspline.io.pd0 import import_pd0

        if any(o is not None for o in ros_options):
            raise SettingsError(
                "--dvl-topic, --nav-topic, --imu-topic, --time-offset and "
                "--assume-heading-deg are rosbag options"
            )
        lines = import_pd0(file, out, overwrite).lines()
    else:
        from seaspline.io.rosbag_import import import_rosbag

        lines = import_rosbag(
            file,
            out,
            dvl_topic=dvl_topic,
            nav_topic=nav_topic,
            imu_topic=imu_topic,
            time_offsets_s=_time_offsets(time_offset),
            assume_heading_deg=assume_heading_deg,
            overwrite=overwrite,
        ).lines()
    for line in lines:
        print(line)
    print(f"dive written to {out}")
    return 0


def batch_run(
    archive: str,
    out: str,
    sweep: list[str] | None,
    scheduler: str | None,
    workers: int | None,
    init: str = "auto",
    cp_per_km: float | str = "auto",
) -> int:
    """Run every (dive, settings) task of ``archive`` not yet complete in ``out``; print the report."""
    from seaspline.batch.run import run_batch

    if workers is not None and workers < 1:
        raise SettingsError(f"--workers must be at least 1, got {workers}")
    if workers is not None and scheduler is not None:
        raise SettingsError("--workers sizes the LocalCluster; a --scheduler has its own workers")
    report = run_batch(
        archive, out, sweep, scheduler=scheduler, workers=workers, init=init, cp_per_km=cp_per_km
    )
    for line in report.lines():
        print(line)
    print(f"report: {Path(out) / 'batch-report.json'}")
    return 1 if report.count("failed") else 0


def batch_summary(results: str, out: str) -> int:
    """Write the metrics table of a batch's results and its sweep-plot page."""
    from seaspline.batch.summary import write_summary

    for line in write_summary(Path(results), Path(out)):
        print(line)
    return 0


def batch_merge_maps(results: str, site: str, where: list[str] | None, out: str) -> int:
    """Fuse the maps of a batch's results at ``site`` into the map store ``out``."""
    from seaspline.batch.merge import merge_site_maps

    print(merge_site_maps(Path(results), site, Path(out), where or []).line())
    return 0


def _site_or_terrain(site: str | None, terrain: str | None) -> str:
    """The built-in site to use (the default one when neither is given); both given is an
    error, as for ``simulate``: the terrain would replace the site unsaid."""
    if site is not None and terrain is not None:
        raise SettingsError(
            f"give --site NAME or --terrain FILE, not both (got --site {site} --terrain {terrain})"
        )
    return get_site(site or DEFAULT_SITE).name


def survey(
    site: str | None,
    terrain: str | None,
    controller: str,
    out: str,
    seed: int,
    duration_s: float,
    kp: float | None,
    kd: float | None,
    dvl_tau_s: float,
    footprint_blend: bool = True,
    camera: tuple[int, int] = (CameraConfig.width, CameraConfig.height),
    hfov_deg: float = CameraConfig.hfov_deg,
    multibeam: str | None = None,
) -> int:
    """Fly the closed-loop survey on a built-in site and compare the controllers."""
    from rich.table import Table

    from seaspline.choices import Controller
    from seaspline.closedloop.control import PdGains
    from seaspline.closedloop.controllers import CONTROLLERS
    from seaspline.closedloop.loop import SurveyConfig, survey_site
    from seaspline.closedloop.outputs import METRIC_KEYS

    s = get_site(_site_or_terrain(site, terrain))
    if not duration_s > 0:
        raise SettingsError(f"--duration-s must be positive, got {duration_s}")
    default_gains = PdGains()
    gains = PdGains(
        kp if kp is not None else default_gains.kp_nm_per_deg,
        kd if kd is not None else default_gains.kd_nm_per_deg_s,
    )
    if not (gains.kp_nm_per_deg > 0 and gains.kd_nm_per_deg_s >= 0 and dvl_tau_s > 0):
        raise SettingsError(f"need --kp > 0, --kd >= 0 and --dvl-tau-s > 0, got {gains} and {dvl_tau_s}")
    if not 1.0 <= hfov_deg <= 150.0:
        raise SettingsError(f"--hfov-deg must be in [1, 150] deg, got {hfov_deg}")
    controllers = [cast(Controller, c) for c in (CONTROLLERS if controller == "all" else [controller])]
    from seaspline.sim.multibeam import parse_multibeam

    mb = None if multibeam is None else parse_multibeam(multibeam)
    check_output_folder(out, "survey", (terrain,))
    cfg = SurveyConfig(
        seed=seed,
        duration_s=duration_s,
        dvl_tau_s=dvl_tau_s,
        gains=gains,
        footprint_blend=footprint_blend,
        multibeam=mb,
    )
    with atomic_dir(out) as tmp:
        done = survey_site(
            s.name,
            controllers,
            tmp,
            cfg,
            CameraConfig(width=camera[0], height=camera[1], hfov_deg=hfov_deg),
            progress=stage_progress,
            terrain_file=terrain,
        )
    page = Path(out) / done.page.relative_to(tmp)
    table = Table(title=f"closed-loop survey: {terrain or s.name}, {duration_s:g} s")
    table.add_column("metric")
    for c in controllers:
        table.add_column(c, justify="right")
    for k in METRIC_KEYS:
        values: list[Any] = [done.metrics[c].get(k) for c in controllers]
        table.add_row(k, *[_fmt1(v) if isinstance(v, float) else str(v) for v in values])
    _console().print(table)
    print(f"report: {page}")
    return 0


def demo(site: str, out: str, duration_s: float) -> int:
    """Simulate the site, replay it with both initialisations, print the table, write the report."""
    from rich.table import Table

    from seaspline.demo import run_demo
    from seaspline.replay.metrics import PERPENDICULARITY_NOTE

    s = get_site(site)
    if not (math.isfinite(duration_s) and duration_s >= 60.0):
        raise SettingsError(
            f"--duration-s must be at least 60 s (the online map needs a minute), got {duration_s}"
        )
    done = run_demo(s.name, Path(out), progress=stage_progress, duration_s=duration_s)
    cps = ", ".join(f"{m['cp_per_km']:g} cp/km {init}" for init, m in done.metrics.items())
    table = Table(title=f"seaspline demo: {s.name} ({done.samples} samples; chosen from the dive: {cps})")
    for col in (
        "command",
        "p95 |dheading| in 5 s",
        "max |dheading| in 5 s",
        "perp. 2 m median",
        "perp. 10 m median",
    ):
        table.add_column(col, justify="right")
    rows = [
        ("spline, DEM init", done.metrics["dem"], "spline"),
        ("spline, online init", done.metrics["online"], "spline"),
        ("DVL-local", done.metrics["dem"], "dvl"),
        ("DVL-local low-passed", done.metrics["dem"], "dvl_lowpass"),
        ("pilot", done.metrics["dem"], "pilot"),
        # The prior alone (no filter, no DVL): a posterior should not lose to it.
        ("DEM plane 2 m (prior)", done.metrics["dem"], "dem_plane_2m"),
        ("DEM plane 10 m (prior)", done.metrics["dem"], "dem_plane_10m"),
        ("DEM spline (prior)", done.metrics["dem"], "prior_spline"),
    ]
    for label, m, key in rows:
        sm = m["smoothness"].get(key, {})
        perp = m.get("truth", {}).get("perpendicularity_deg", {})
        table.add_row(
            label,
            _fmt1(sm.get("p95_change_5s_deg")),
            _fmt1(sm.get("max_change_5s_deg")),
            _fmt1(perp.get("within_2m", {}).get(key, {}).get("median")),
            _fmt1(perp.get("within_10m", {}).get(key, {}).get("median")),
        )
    _console().print(table)
    print(f"(all angles in degrees; {PERPENDICULARITY_NOTE})")
    print(f"report: {done.page}")
    return 0


def live(
    dvl: str,
    nav: str,
    mavlink: str,
    command_mode: str,
    record: str | None,
    cp_per_km: float,
    duration_s: float | None,
    enable_button: int | None,
    dem: str | None,
    dem_origin: str,
    file_speed: float,
    no_status: bool,
    foxglove: int | None,
    tilt_message: str,
    tilt_range: str,
    system_id: int,
    dvl_offset: str = "0,0,0",
    dvl_rotation: float | None = None,
    dvl_latency_s: float = 0.0,
    time_align: bool = True,
    altitude_source: str = "off",
    altitude: float | None = None,
    min_altitude_m: float = 1.0,
    altitude_lookahead_s: float | None = None,
    altitude_beam_relief: bool = True,
) -> int:
    """Run the live loop until Ctrl-C or the duration; print what it did."""
    import signal
    import sys
    import threading

    import numpy as np

    from seaspline.choices import CommandMode, TiltMessage
    from seaspline.live.loop import LiveConfig, LiveLoop
    from seaspline.live.sources import parse_dvl_source, parse_nav_source
    from seaspline.replay.config import RunConfig

    if not cp_per_km > 0:
        raise SettingsError(f"--cp-per-km must be positive, got {cp_per_km}")
    if enable_button is not None and not 0 <= enable_button <= 15:
        raise SettingsError(f"--enable-button must be a joystick button 0-15, got {enable_button}")
    if not file_speed > 0:
        raise SettingsError(f"--file-speed must be positive, got {file_speed}")
    if foxglove is not None and not 0 < foxglove < 65536:
        raise SettingsError(f"--foxglove port must be 1-65535, got {foxglove}")
    try:
        lo, hi = (float(x) for x in tilt_range.split(","))
    except ValueError:
        raise SettingsError(
            f"--tilt-range {tilt_range!r}: expected MIN,MAX in degrees, e.g. -90,30"
        ) from None
    if not (-180.0 <= lo < hi <= 180.0):
        raise SettingsError(f"--tilt-range {tilt_range!r}: need -180 <= MIN < MAX <= 180")
    if not 1 <= system_id <= 255:
        raise SettingsError(f"--system-id must be 1-255, got {system_id}")
    if not (math.isfinite(dvl_latency_s) and 0.0 <= dvl_latency_s < 10.0):
        raise SettingsError(f"--dvl-latency-s must be 0 to 10 s, got {dvl_latency_s}")
    stop = threading.Event()
    nav_input = parse_nav_source(nav)
    cfg = LiveConfig(
        dvl=parse_dvl_source(dvl),
        usbl=nav_input if nav_input.kind == "usbl" else None,
        mavlink=mavlink,
        command=cast(CommandMode, command_mode),
        nav=nav_input.kind,
        record=Path(record) if record else None,
        run=RunConfig(
            init="dem" if dem else "online", cp_per_km=cp_per_km, relief_memory=False, footprint_blend=True
        ),
        duration_s=duration_s,
        enable_button=enable_button,
        file_speed=file_speed,
        dem=Path(dem) if dem else None,
        dem_origin=dem_origin,
        foxglove_port=foxglove,
        source_system=system_id,
        tilt_range_deg=(lo, hi),
        tilt_message=cast(TiltMessage, tilt_message),
        dvl_offset_body_m=_offset_m("--dvl-offset", dvl_offset),
        dvl_rotation_deg=dvl_rotation,
        dvl_latency_s=dvl_latency_s,
        time_align=time_align,
        altitude=_altitude_source(
            altitude_source, altitude, min_altitude_m, altitude_lookahead_s, altitude_beam_relief
        ),
    )
    loop = LiveLoop(cfg)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    signal.signal(signal.SIGUSR1, lambda *_: loop.enable())
    if no_status or not sys.stdout.isatty():
        summary = loop.run(stop)
    else:
        from seaspline.live.status_view import run_with_status_view

        summary = run_with_status_view(loop, stop)
    print(
        f"live: {summary.pings} pings, {summary.recorded} recorded, {summary.commands_sent} commands sent, "
        f"{summary.skipped_no_navigation} without navigation, {summary.skipped_time} with a bad time"
    )
    print(f"  {loop.dvl.input_line()}")
    for reason, n in sorted(summary.not_sent.items(), key=lambda kv: -kv[1]):
        print(f"  not sent {n:6d}: {reason}")
    if loop.mounting_rotation_deg or any(cfg.dvl_offset_body_m):
        off = ", ".join(f"{x:g}" for x in cfg.dvl_offset_body_m)
        print(
            f"  DVL mounting: beams turned {loop.mounting_rotation_deg:g} deg clockwise "
            f"({loop.mounting_source}), lever arm {off} m forward, starboard, down"
        )
    if summary.time_alignment:
        placed = ", ".join(f"{n} by {mode}" for mode, n in sorted(summary.time_alignment.items()))
        print(f"  pings placed at their time of validity: {placed}")
    if summary.latency_s:
        lat = np.asarray(summary.latency_s) * 1e3
        p50, p99 = np.median(lat), np.percentile(lat, 99)
        print(f"  latency DVL in -> command out: p50 {p50:.2f} ms, p99 {p99:.2f} ms")
    if cfg.altitude is not None:
        print(f"  {cfg.altitude.summary_line()}")
    if cfg.record is not None:
        print(f"recording: {cfg.record} (seaspline run {cfg.record} --out RESULT replays it)")
    return 0


def _offset_m(flag: str, text: str) -> tuple[float, float, float]:
    """``X,Y,Z`` metres (forward, starboard, down), each finite and within 10 m."""
    try:
        x, y, z = (float(v) for v in text.split(","))
    except ValueError:
        raise SettingsError(f"{flag} {text!r}: expected X,Y,Z in metres (forward,starboard,down)") from None
    if not all(math.isfinite(v) and abs(v) <= 10.0 for v in (x, y, z)):
        raise SettingsError(f"{flag} {text!r}: each of X,Y,Z must be finite and within 10 m")
    return (x, y, z)


def _altitude_source(
    source: str,
    altitude_m: float | None,
    min_altitude_m: float,
    lookahead_s: float | None,
    beam_relief: bool = True,
) -> MapAltitude | None:
    """``live``'s terrain-following altitude (None: nothing to send)."""
    from seaspline.choices import AltitudeSource
    from seaspline.live.map_altitude import DEFAULT_LOOKAHEAD_S, MapAltitude

    if source == "off" and altitude_m is None:
        return None
    return MapAltitude(
        source=cast(AltitudeSource, source),
        lookahead_s=DEFAULT_LOOKAHEAD_S if lookahead_s is None else lookahead_s,
        altitude_m=altitude_m,
        min_altitude_m=min_altitude_m,
        beam_relief=beam_relief,
    )


def sim_vehicle(
    site: str | None,
    terrain: str | None,
    seed: int,
    duration_s: float,
    speed: float,
    dvl_port: int,
    mavlink: str,
    out: str,
    serve_dive: str | None,
    serve_pd0: str | None,
    pd0_port: int,
    dvl_latency_s: float = 0.3,
    dvl_offset: str = "0,0,0",
    dvl_rotation: float = 0.0,
    lock_loss: Sequence[str] = (),
    bubbles_per_min: float = 0.0,
    vertical: str = "off",
    rangefinder: str = "dvl",
) -> int:
    """Fly the simulated vehicle (or serve a dive or a PD0 log); print what it received and did."""
    from seaspline.closedloop.loop import SurveyConfig
    from seaspline.live.sim_events import SimEvent
    from seaspline.live.sim_vehicle import SimVehicle

    if not (duration_s > 0 and speed > 0):
        raise SettingsError(f"--duration-s and --speed must be positive, got {duration_s}, {speed}")
    site = _site_or_terrain(site, terrain)
    if serve_pd0 is not None:
        from seaspline.live.sim_pd0_server import Pd0Server

        server = Pd0Server(serve_pd0, port=pd0_port, speed=speed)
        print(
            f"sim-vehicle: {serve_pd0} ({len(server.parts)} ensembles) on 127.0.0.1:{server.port} "
            f"at {speed:g}x; waiting for a client"
        )
        try:
            server.serve(clients=1)
        finally:
            server.close()
        print(f"sim-vehicle: {server.sent_ensembles} ensembles sent")
        return 0
    if not (math.isfinite(dvl_latency_s) and 0.0 <= dvl_latency_s < 10.0):
        raise SettingsError(f"--dvl-latency-s must be 0 to 10 s, got {dvl_latency_s}")
    if not math.isfinite(dvl_rotation):
        raise SettingsError(f"--dvl-rotation must be finite, got {dvl_rotation}")
    if not (math.isfinite(bubbles_per_min) and bubbles_per_min >= 0.0):
        raise SettingsError(f"--bubbles-per-min must be >= 0, got {bubbles_per_min}")
    events = []
    for text in lock_loss:
        try:
            t, dur = (float(x) for x in text.split(":"))
        except ValueError:
            raise SettingsError(f"--lock-loss {text!r}: expected T:S (simulated seconds)") from None
        if not (math.isfinite(t) and math.isfinite(dur) and t >= 0.0 and dur > 0.0):
            raise SettingsError(f"--lock-loss {text!r}: T must be >= 0 and S > 0")
        events.append(SimEvent(t, "lock_loss", dur))
    sim = SimVehicle(
        serve_dive,
        speed=speed,
        dvl_port=dvl_port,
        mavlink=mavlink,
        dvl_latency_s=dvl_latency_s,
        dvl_offset_body_m=_offset_m("--dvl-offset", dvl_offset),
        dvl_rotation_deg=dvl_rotation,
        bubbles_per_min=bubbles_per_min,
        events=tuple(events),
    )
    if vertical != "off":
        from seaspline.choices import RangefinderFeed
        from seaspline.live.sim_vertical import SimVertical

        sim.set_vertical(SimVertical(cast("VerticalMode", vertical), cast(RangefinderFeed, rangefinder)))
    where = f"DVL (Water Linked JSON) on 127.0.0.1:{sim.dvl_port}, MAVLink {mavlink}"
    if serve_dive is not None:
        print(f"sim-vehicle: serving {serve_dive}; {where}; waiting for a DVL client")
        got = sim.run(wait_for_client_s=60.0)
    else:
        print(
            f"sim-vehicle: {terrain or site}, {duration_s:g} s at {speed:g}x; {where}; the site's DEM for "
            f"`live --dem`: {Path(out) / 'dem.tif'}; waiting for a DVL client (60 s)"
        )
        result = sim.run_survey(
            site,
            SurveyConfig(seed=seed, duration_s=duration_s),
            CameraConfig(),
            out,
            wait_for_client_s=60.0,
            terrain_file=terrain,
        )
        got = sim.received
        m = result["metrics"]
        print(
            f"sim-vehicle: image incidence median {m['incidence_deg_median']:.2f} deg, p95 "
            f"{m['incidence_deg_p95']:.2f} deg over {m['captured_images']} images; outputs in {out}"
        )
    print(
        f"sim-vehicle: {len(got.attitude_targets)} heading targets, "
        f"{len(got.gimbal_pitch_deg)} camera pitches, {len(got.status)} status texts received"
    )
    return 0
