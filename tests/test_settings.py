"""Every layer exposes the same filter settings: the Rust table (``_core.FILTER_SETTINGS``),
the typed :class:`FilterSettings`, the filter's ``config``, the CLI's ``--set`` names, the
replay and the survey, and a saved filter file. Adding a setting in one place and not the
others fails here."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import seaspline
from seaspline import _core
from seaspline.closedloop.loop import SurveyConfig, survey_run_config
from seaspline.io.dive import Noise
from seaspline.io.filter_file import load_filter, save_filter
from seaspline.replay.config import (
    PIPELINE_TUNABLE,
    RunConfig,
    filter_settings_for,
    screen_types,
    survey_types,
    tunable_types,
    with_settings,
)
from seaspline.settings import U32_MAX, FilterSettings, apply_assignments, setting_types

TYPE_NAMES = {"float": float, "optional_float": float, "int": int, "str": str}


def _surface() -> seaspline.SplineSurface:
    east = np.linspace(0.0, 60.0, 13)
    up = -20.0 + 0.1 * east[None, :] + 0.0 * east[:, None]
    return seaspline.SplineSurface.fit_dem(east, east, up, cp_per_km=80.0)


def test_the_rust_table_and_the_dataclass_declare_the_same_settings() -> None:
    table = {row[0]: row for row in _core.FILTER_SETTINGS}
    fields = {f.name: f for f in dataclasses.fields(FilterSettings)}
    assert list(table) == list(fields)  # same names, same order
    defaults = FilterSettings()
    for name, kind, unit, default, doc in _core.FILTER_SETTINGS:
        assert getattr(defaults, name) == default, name
        assert setting_types()[name] is TYPE_NAMES[kind], name
        assert (kind == "optional_float") == ("None" in str(fields[name].type)), name
        assert doc and isinstance(unit, str), name
        if name.endswith("_m"):
            assert unit == "m", (name, unit)


def test_a_filter_reports_back_every_setting_it_was_given() -> None:
    settings = FilterSettings(sigma_z_m=1.5, vertical_sigma_m=0.1, relock_pings=0, model="point")
    f = seaspline.SplineTerrainFilter(_surface(), settings)
    assert set(f.config) == set(FilterSettings.names())
    for name, value in settings.as_dict().items():
        assert f.config[name] == value, name
    # Keyword overrides take the same names, on top of the settings.
    g = seaspline.SplineTerrainFilter(_surface(), settings, gate_chi2=9.0)
    assert g.config["gate_chi2"] == 9.0 and g.config["sigma_z_m"] == 1.5
    with pytest.raises(seaspline.InvalidInputError, match="no_such_setting"):
        seaspline.SplineTerrainFilter(_surface(), no_such_setting=1.0)


def test_the_cli_accepts_every_filter_setting_and_the_replay_ones() -> None:
    names = set(tunable_types())
    replay = set(PIPELINE_TUNABLE) | set(screen_types()) | set(survey_types())
    assert names == set(FilterSettings.names()) | replay
    cfg = with_settings(RunConfig(), ["survey.bin_m=4", "survey.dem_horizontal_sigma_m=2"])
    assert (cfg.survey.bin_m, cfg.survey.dem_horizontal_sigma_m) == (4.0, 2.0)
    for bad in ("survey.bin_m=-1", "survey.bin_m=0", "survey.radius_m=0", "survey.relief_rate=2"):
        with pytest.raises(seaspline.SettingsError, match=bad.split("=")[0].replace(".", r"\.")):
            with_settings(RunConfig(), [bad])
    assert not set(PIPELINE_TUNABLE) & set(FilterSettings.names())
    for f in dataclasses.fields(RunConfig):
        assert f.name not in FilterSettings.names(), f"RunConfig repeats the filter setting {f.name}"
    for f in dataclasses.fields(SurveyConfig):
        assert f.name not in FilterSettings.names(), f"SurveyConfig repeats the filter setting {f.name}"


def test_set_is_validated_by_the_core_with_the_offending_value() -> None:
    cfg = with_settings(RunConfig(), ["sigma_z_m=4", "relock_pings=0", "min_slope_deg=2"])
    assert cfg.filter_overrides == {"sigma_z_m": 4.0, "relock_pings": 0} and cfg.min_slope_deg == 2.0
    with pytest.raises(seaspline.InvalidInputError, match="sigma_z_m"):
        with_settings(RunConfig(), ["sigma_z_m=0"])
    with pytest.raises(seaspline.SettingsError, match="relock_pings"):
        with_settings(RunConfig(), ["relock_pings=2.5"])
    cfg = with_settings(RunConfig(), ["screen.nav_jump_m=5", "screen.spike_window=7"])
    assert (
        cfg.screen.nav_jump_m == 5.0 and cfg.screen.spike_window == 7 and RunConfig().screen.spike_window == 5
    )
    with pytest.raises(seaspline.SettingsError, match=r"screen\.spike_window"):
        with_settings(RunConfig(), ["screen.spike_window=2.5"])
    with pytest.raises(seaspline.SettingsError, match=r"screen\.gap_s"):
        with_settings(RunConfig(), ["screen.gap_s=-1"])
    with pytest.raises(seaspline.SettingsError, match=r"one of"):
        apply_assignments(FilterSettings(), ["sigma_q=1"])


def test_set_takes_infinity_where_the_core_does_and_says_each_rule_once() -> None:
    # docs/formats.md "Settings": these may be infinite (the last two default to it).
    for name in ("gate_chi2", "max_range_m", "max_heading_sigma_deg", "max_heading_learning_deg_s"):
        assert with_settings(RunConfig(), [f"{name}=inf"]).filter_overrides[name] == float("inf")
    with pytest.raises(seaspline.InvalidInputError) as e:
        with_settings(RunConfig(), ["sigma_z_m=inf"])
    assert str(e.value) == "sigma_z_m = inf is out of range (must be finite, > 0)"
    with pytest.raises(seaspline.InvalidInputError) as e:
        with_settings(RunConfig(), ["gate_chi2=-1"])
    assert str(e.value).count("gate_chi2") == 1 and "must be > 0" in str(e.value)
    for bad in ("screen.gap_s=inf", "min_slope_deg=inf", "sigma_z_m=nan"):
        with pytest.raises(seaspline.SettingsError, match=r"finite|a number"):
            with_settings(RunConfig(), [bad])


def test_set_names_an_unknown_setting_and_a_value_of_the_wrong_kind() -> None:
    with pytest.raises(seaspline.SettingsError, match=r"unknown setting 'sigma_z' \(did you mean sigma_z_m"):
        with_settings(RunConfig(), ["sigma_z=4"])
    with pytest.raises(seaspline.SettingsError, match="unknown setting 'bogus'; one of sigma_xy_m"):
        with_settings(RunConfig(), ["bogus=1"])
    with pytest.raises(seaspline.SettingsError, match=r"2\.5': must be an integer, got '2\.5'$"):
        with_settings(RunConfig(), ["relock_pings=2.5"])
    with pytest.raises(seaspline.SettingsError, match="must be a number, got 'abc'"):
        with_settings(RunConfig(), ["sigma_z_m=abc"])
    with pytest.raises(seaspline.SettingsError, match=r"expected NAME=VALUE$"):
        with_settings(RunConfig(), ["sigma_z_m"])


def test_an_integer_setting_states_the_cores_u32_bound() -> None:
    assert with_settings(RunConfig(), [f"relock_pings={U32_MAX}"]).filter_overrides["relock_pings"] == U32_MAX
    for bad in (U32_MAX + 1, 5_000_000_000, -1):
        with pytest.raises(seaspline.InvalidInputError, match=rf"relock_pings = {bad} .*0\.\.{U32_MAX}"):
            with_settings(RunConfig(), [f"relock_pings={bad}"])
    with pytest.raises(seaspline.InvalidInputError, match=str(U32_MAX)):
        FilterSettings(relock_pings=U32_MAX + 1).validated()


def test_the_survey_passes_its_overrides_through() -> None:
    run = survey_run_config(SurveyConfig(filter_overrides={"sigma_z_m": 5.0, "relock_pings": 2}))
    # The live step's settings from the first ping, with the overrides on top (as --set).
    s = filter_settings_for(run.init, Noise(), [3.5] * 4, run.cp_per_km).replace(**run.filter_overrides)
    assert s.sigma_z_m == 5.0 and s.relock_pings == 2 and s.sigma_xy_m == 2.0
    with pytest.raises(seaspline.SettingsError):
        survey_run_config(SurveyConfig(filter_overrides={"sigma_q": 1.0}))


def test_a_saved_filter_restores_every_setting(tmp_path: Path) -> None:
    settings = FilterSettings(sigma_xy_m=0.2, vertical_sigma_m=0.05, gate_chi2=9.0, relock_pings=3)
    f = seaspline.SplineTerrainFilter(_surface(), settings)
    save_filter(f, tmp_path / "f.npz")
    g = load_filter(tmp_path / "f.npz")
    assert g.config == f.config
    np.testing.assert_array_equal(g.state(), f.state())
    np.testing.assert_array_equal(g.covariance(), f.covariance())
