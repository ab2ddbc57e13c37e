"""The operator's status view shows what the loop did: inputs and their age, the vehicle's
state, the command and why it is not sent, the latency, and how to re-enable after a pilot
override."""

from __future__ import annotations

import io
import re
import threading
from pathlib import Path

import pytest
from rich.console import Console
from tests.shared_data import DATA

from seaspline.live.loop import LiveConfig, LiveLoop
from seaspline.live.safety import Decision, LinkState
from seaspline.live.sim_vehicle import free_udp_port
from seaspline.live.sources import DvlSource
from seaspline.live.status_view import run_with_status_view, status_table

WORKHORSE = DATA / "pd0" / "RDI_withBT.000"


def _text(loop: LiveLoop) -> str:
    console = Console(file=io.StringIO(), width=140, record=True)
    console.print(status_table(loop))
    return console.export_text()


@pytest.mark.skipif(not WORKHORSE.exists(), reason=f"real PD0 log not found at {WORKHORSE}")
def test_status_view_of_a_run_says_what_was_received_and_why_nothing_was_sent() -> None:
    loop = LiveLoop(
        LiveConfig(
            dvl=DvlSource("pd0-file", path=str(WORKHORSE)),
            mavlink=f"udpin:127.0.0.1:{free_udp_port()}",
            nav="dvl",
            command="heading",
            file_speed=1e6,
            enable_button=3,
        )
    )
    out = io.StringIO()
    summary = run_with_status_view(loop, threading.Event(), console=Console(file=out, width=140))
    assert summary.pings > 1000 and "seaspline live" in out.getvalue()
    text = _text(loop)
    assert "DVL (pd0-file)" in text and "beams valid" in text
    assert "heartbeat never, disarmed" in text  # nothing on the MAVLink side
    assert "not sent: vehicle heartbeat stale" in text
    assert f"{summary.recorded} recorded" in text
    assert "p50" in text and "p99" in text
    assert "released" not in text
    loop.gate.released_by_pilot = True
    assert "joystick button 3 or kill -USR1" in _text(loop)


@pytest.mark.skipif(not WORKHORSE.exists(), reason=f"real PD0 log not found at {WORKHORSE}")
def test_status_view_while_running_counts_the_pings_stepped_so_far(tmp_path: Path) -> None:
    # The view is drawn while the loop runs, not only at its end: take it from inside the loop
    # at its 200th gate decision (one per stepped ping), when 200 pings have been stepped.
    loop = LiveLoop(
        LiveConfig(
            dvl=DvlSource("pd0-file", path=str(WORKHORSE)),
            mavlink=f"udpin:127.0.0.1:{free_udp_port()}",
            nav="dvl",
            file_speed=1e6,
            record=tmp_path / "rec",
        )
    )
    decide = loop.gate.decide
    decisions: list[LinkState] = []
    views: list[str] = []

    def decide_and_look(s: LinkState) -> Decision:
        decisions.append(s)
        if len(decisions) == 200:
            views.append(_text(loop))
        return decide(s)

    loop.gate.decide = decide_and_look  # type: ignore[method-assign]
    summary = loop.run(threading.Event())
    assert summary.step is not None and summary.step.pings > 200 and len(views) == 1
    stepped = re.search(r"(\d+) pings stepped, (\d+) recorded", views[0])
    assert stepped is not None, views[0]
    assert int(stepped.group(1)) == 200
    assert 0 < int(stepped.group(2)) <= summary.recorded


def test_an_error_in_the_loop_reaches_the_caller(tmp_path: Path) -> None:
    (tmp_path / "empty.pd0").write_bytes(b"")
    loop = LiveLoop(
        LiveConfig(
            dvl=DvlSource("pd0-file", path=str(tmp_path / "empty.pd0")),
            mavlink=f"udpin:127.0.0.1:{free_udp_port()}",
        )
    )

    def broken(stop: object) -> object:
        raise RuntimeError("the DVL exploded")

    loop.run = broken  # type: ignore[method-assign,assignment]
    with pytest.raises(RuntimeError, match="exploded"):
        run_with_status_view(loop, threading.Event(), console=Console(file=io.StringIO()))
