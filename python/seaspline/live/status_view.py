"""The operator's terminal view of a live run (rich): each input's age and rate, beams
valid, the vehicle's state, the map, the command and its sigma, what is being sent and why
not, and the latency. It only reads :class:`~seaspline.live.loop.LiveLoop`'s status, from its
own thread at ``refresh_hz``: a slow terminal never delays a command."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
from rich.console import Console
from rich.live import Live
from rich.table import Table

from seaspline.live.loop import LiveLoop, LiveSummary
from seaspline.live.safety import COMMANDED_MODES
from seaspline.live.vehicle import camtilt_pitch_deg

#: ArduSub's custom modes by number (``ArduSub/mode.h``).
ARDUSUB_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 7: "CIRCLE",
                 9: "SURFACE", 16: "POSHOLD", 19: "MANUAL", 20: "MOTOR_DETECT", 21: "SURFTRAK"}  # fmt: skip


def _age(now_s: float, t_s: float) -> str:
    return "never" if not math.isfinite(t_s) else f"{max(0.0, now_s - t_s):.1f} s ago"


def _deg(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x:.1f} deg"


def status_table(loop: LiveLoop, now_s: float | None = None) -> Table:
    """The view's table for the loop's state at ``now_s`` (monotonic s; default now)."""
    now = time.monotonic() if now_s is None else now_s
    st, sm = loop.status, loop.summary
    elapsed = max(1e-9, now - st.started_s) if math.isfinite(st.started_s) else math.nan
    mode = ARDUSUB_MODES.get(st.custom_mode, str(st.custom_mode) if st.custom_mode >= 0 else "-")
    lat = np.asarray(sm.latency_s[-500:]) * 1e3
    t = Table(title="seaspline live", show_header=False, expand=False)
    t.add_column("what", style="bold")
    t.add_column("value")
    t.add_row(
        f"DVL ({loop.cfg.dvl.kind})",
        f"last ping {_age(now, st.last_ping_s)}, {sm.pings / elapsed:.1f} Hz mean, "
        f"{st.valid_beams} beams valid",
    )
    t.add_row(f"navigation ({loop.cfg.nav})", _age(now, st.nav_t_s))
    armed = "armed" if st.armed else "disarmed"
    ok_mode = "" if st.custom_mode in COMMANDED_MODES else " (not a commanded mode)"
    t.add_row("vehicle", f"heartbeat {_age(now, st.heartbeat_t_s)}, {armed}, {mode}{ok_mode}")
    step = sm.step
    t.add_row("map", f"{step.pings if step else 0} pings stepped, {sm.recorded} recorded")
    t.add_row(
        "command",
        f"heading {_deg(st.heading_deg)} (sigma {_deg(st.heading_sigma_deg)}), tilt {_deg(st.tilt_deg)}",
    )
    sending = f"[green]sending ({loop.cfg.command})[/]" if st.sending else f"[yellow]not sent: {st.reason}[/]"
    t.add_row("output", f"{sending}; {sm.commands_sent} sent")
    v = loop.vehicle
    if math.isfinite(v.camtilt):
        pitch = camtilt_pitch_deg(v.camtilt, loop.link.tilt_range_deg)
        lo, hi = loop.link.tilt_range_deg
        t.add_row(
            "camera",
            f"CamTilt {v.camtilt:.3f} ({_age(now, v.camtilt_t_s)}): pitch {pitch:.1f} deg for a "
            f"{lo:g}..{hi:g} deg mount",
        )
    if lat.size:
        t.add_row("latency", f"p50 {np.median(lat):.2f} ms, p99 {np.percentile(lat, 99):.2f} ms (last 500)")
    t.add_row("bad input", f"{sm.mavlink_bad} MAVLink, {sm.skipped_time} pings with a bad time")
    if loop.gate.released_by_pilot:
        button = loop.cfg.enable_button
        how = f"joystick button {button} or " if button is not None else ""
        t.add_row("[red]released[/]", f"pilot yaw input: re-enable with {how}kill -USR1 <pid>")
    return t


def run_with_status_view(
    loop: LiveLoop, stop: threading.Event, refresh_hz: float = 2.0, console: Console | None = None
) -> LiveSummary:
    """Run ``loop`` in a thread and show its status until it ends."""
    result: list[LiveSummary] = []
    failed: list[BaseException] = []

    def work() -> None:
        try:
            result.append(loop.run(stop))
        except BaseException as exc:  # handed to the caller's thread below
            failed.append(exc)

    worker = threading.Thread(target=work, daemon=True)
    worker.start()
    with Live(status_table(loop), console=console, refresh_per_second=refresh_hz) as view:
        while worker.is_alive():
            worker.join(timeout=1.0 / refresh_hz)
            view.update(status_table(loop))
    worker.join()
    if failed:
        raise failed[0]
    return result[0]
