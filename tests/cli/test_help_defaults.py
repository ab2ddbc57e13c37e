"""The command line's defaults are the library's: what a subcommand parses from no options equals
the default of the dataclass field (or function parameter) it becomes, and a ``(default X)``
in a help text is the value parsed. The parser reads the defaults it can load without the
numerical stack (``test_the_command_line_starts_without_the_numerical_stack``); the others,
written in the parser, are held to their source here."""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import re
from collections.abc import Iterator
from typing import Any

from seaspline.batch.run import run_batch
from seaspline.cli.parser import build_parser
from seaspline.closedloop.camera import CameraConfig
from seaspline.closedloop.control import PdGains
from seaspline.closedloop.loop import SurveyConfig
from seaspline.io.waterlinked import DEFAULT_PORT as WATERLINKED_PORT
from seaspline.live.foxglove_live import DEFAULT_PORT as FOXGLOVE_PORT
from seaspline.live.loop import LiveConfig
from seaspline.live.map_altitude import DEFAULT_LOOKAHEAD_S, MapAltitude
from seaspline.live.sim_vehicle import SimVehicle
from seaspline.replay.config import RunConfig
from seaspline.replay.runner import RunOptions
from seaspline.sim.dive import SimConfig
from seaspline.sim.multibeam import MultibeamConfig
from seaspline.sim.sites import DEFAULT_SITE


def _defaults(cls: type) -> dict[str, Any]:
    """A dataclass's field defaults (fields with a factory or none are left out)."""
    return {f.name: f.default for f in dataclasses.fields(cls) if f.default is not dataclasses.MISSING}


def _parameters(func: Any) -> dict[str, Any]:
    sig = inspect.signature(func)
    return {n: p.default for n, p in sig.parameters.items() if p.default is not inspect.Parameter.empty}


def _parsed(*argv: str) -> dict[str, Any]:
    return vars(build_parser().parse_args(list(argv)))


def _triple(text: str) -> tuple[float, ...]:
    return tuple(float(x) for x in text.split(","))


def _check(parsed: dict[str, Any], source: dict[str, Any], names: dict[str, str]) -> None:
    """``parsed[cli] == source[field]`` for each ``cli: field`` of ``names``."""
    wrong = {cli: (parsed[cli], source[f]) for cli, f in names.items() if parsed[cli] != source[f]}
    assert not wrong, f"CLI default != library default: {wrong}"


def test_simulate_parses_simconfigs_defaults() -> None:
    names = {
        "seed": "seed",
        "duration_s": "duration_s",
        "dem_variant": "dem_variant",
        "nav": "navigation",
        "nav_drift": "nav_drift_percent",
        "route": "route",
    }
    _check(_parsed("simulate", "--out", "d"), _defaults(SimConfig), names)


def test_run_and_batch_run_parse_the_run_options_defaults() -> None:
    parsed = _parsed("run", "dive", "--out", "r")
    parsed["set"] = tuple(parsed["set"] or ())  # the command's tuple(set or [])
    renamed = {"settings": "set", "site_box_m": "site_box", "prior_map": "map"}
    fields = _defaults(RunOptions)
    _check(parsed, fields, {renamed.get(f, f): f for f in fields})
    batch = _parameters(run_batch)
    _check(_parsed("batch", "run", "archive", "--out", "o"), batch, {n: n for n in batch})


def test_survey_and_sim_vehicle_parse_the_closed_loops_defaults() -> None:
    survey = _parsed("survey", "--out", "s")
    names = {
        "seed": "seed",
        "duration_s": "duration_s",
        "dvl_tau_s": "dvl_tau_s",
        "footprint_blend": "footprint_blend",
    }
    _check(survey, _defaults(SurveyConfig), names)
    assert survey["camera"] == (CameraConfig.width, CameraConfig.height)
    assert survey["hfov_deg"] == CameraConfig.hfov_deg

    simv = _parsed("sim-vehicle")
    _check(simv, _defaults(SurveyConfig), {"seed": "seed", "duration_s": "duration_s"})
    simv["dvl_offset"] = _triple(simv["dvl_offset"])
    names = {
        "speed": "speed",
        "dvl_port": "dvl_port",
        "mavlink": "mavlink",
        "dvl_latency_s": "dvl_latency_s",
        "dvl_offset": "dvl_offset_body_m",
        "dvl_rotation": "dvl_rotation_deg",
        "bubbles_per_min": "bubbles_per_min",
    }
    _check(simv, _parameters(SimVehicle.__init__), names)


def test_live_parses_the_live_configs_defaults() -> None:
    live = _parsed("live", "--dvl", "waterlinked:127.0.0.1")
    live["tilt_range"] = _triple(live["tilt_range"])
    live["dvl_offset"] = _triple(live["dvl_offset"])
    names = {
        "mavlink": "mavlink",
        "command_mode": "command",
        "nav": "nav",
        "record": "record",
        "duration_s": "duration_s",
        "enable_button": "enable_button",
        "dem": "dem",
        "dem_origin": "dem_origin",
        "file_speed": "file_speed",
        "foxglove": "foxglove_port",
        "tilt_message": "tilt_message",
        "tilt_range": "tilt_range_deg",
        "system_id": "source_system",
        "dvl_offset": "dvl_offset_body_m",
        "dvl_rotation": "dvl_rotation_deg",
        "dvl_latency_s": "dvl_latency_s",
        "time_align": "time_align",
    }
    _check(live, _defaults(LiveConfig), names)
    assert live["cp_per_km"] == RunConfig.cp_per_km  # the RunConfig live builds
    names = {
        "altitude_source": "source",
        "altitude": "altitude_m",
        "min_altitude_m": "min_altitude_m",
        "altitude_beam_relief": "beam_relief",
    }
    _check(live, _defaults(MapAltitude), names)


def _actions() -> Iterator[tuple[str, argparse.Action]]:
    """Every option of every (sub)command, as ("live --foxglove", action)."""
    todo: list[tuple[str, argparse.ArgumentParser]] = [("seaspline", build_parser())]
    while todo:
        path, parser = todo.pop()
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                todo += [(f"{path} {name}", p) for name, p in action.choices.items()]
            elif action.option_strings:
                yield f"{path} {action.option_strings[0]}", action


#: The options whose parsed default is None (the command fills it in, or it is required) but
#: whose help names the value used.
_HELP_ONLY = {
    "seaspline survey --site": DEFAULT_SITE,
    "seaspline survey --kp": f"{PdGains.kp_nm_per_deg:g}",
    "seaspline survey --kd": f"{PdGains.kd_nm_per_deg_s:g}",
    "seaspline live --dvl": f"{WATERLINKED_PORT}",
    "seaspline live --foxglove": f"{FOXGLOVE_PORT}",
    "seaspline live --altitude-lookahead-s": f"{DEFAULT_LOOKAHEAD_S:.2f}",
    "seaspline sim-vehicle --site": DEFAULT_SITE,
    "seaspline simulate --multibeam": f"{MultibeamConfig.swath_deg:g}",
    "seaspline survey --multibeam": f"{MultibeamConfig.swath_deg:g}",
}

#: "(default X)", "; default X" or ", default X", X up to ")", ";", ": " or ", ".
_STATED = re.compile(r"(?:\(|; |, )default (?:port )?([^\s;)]+?)(?=[;)]|:? |, |$)")


def _shown(value: object) -> set[str]:
    if isinstance(value, tuple):
        return {"x".join(map(str, value))}
    if isinstance(value, float):
        return {f"{value:g}", str(value)}
    return {str(value)}


def test_a_default_the_help_states_is_the_one_used() -> None:
    checked, wrong = [], {}
    for name, action in _actions():
        m = _STATED.search(action.help or "")
        stated = m.group(1) if m else None
        if name in _HELP_ONLY:
            used = {_HELP_ONLY[name]}
        elif stated is None or isinstance(action.default, bool):  # store_false: prose
            continue
        elif action.default is None:
            used = {"(None: add the value the command uses to _HELP_ONLY)"}
        else:
            used = _shown(action.default)
        checked.append(name)
        if stated not in used:
            wrong[name] = (stated, used)
    assert not wrong, f"help's (default X) != the default: {wrong}"
    assert len(checked) >= 30, checked
    assert build_parser().parse_args(["live", "--dvl", "x", "--foxglove"]).foxglove == FOXGLOVE_PORT
