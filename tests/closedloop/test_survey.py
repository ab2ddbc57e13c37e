"""Closed-loop survey: convergence on a planar slope, and the DVL-local feedback."""

from __future__ import annotations

import numpy as np
import pytest

from seaspline.closedloop.control import PdGains, body_frame_lowpass_critical_tau_s
from seaspline.closedloop.loop import SurveyConfig, run_survey
from seaspline.io.dem import Dem
from seaspline.sim.dvl import DvlModel
from seaspline.sim.terrain import Terrain, procedural_terrain


def planar(azimuth_deg: float, slope_deg: float) -> Terrain:
    e = np.arange(0.0, 120.0 + 0.125, 0.25)
    ee, nn = np.meshgrid(e, e)
    a, s = np.radians(azimuth_deg), np.tan(np.radians(slope_deg))
    z = -50 + s * (np.sin(a) * ee + np.cos(a) * nn)
    return Terrain(e, e, z, z)


def prior_for(t: Terrain) -> Dem:
    """A 2 m a-priori DEM of ``t``'s large-scale shape."""
    return Dem(t.east_m[::8], t.north_m[::8], t.smooth_m[::8, ::8])


@pytest.mark.parametrize(
    "controller",
    [
        pytest.param(
            "spline",
            marks=pytest.mark.xfail(
                strict=True,
                reason="measured 2026-12-25: the live step keeps the wrong DEM's aspect (heading error "
                "-14.9 deg): its survey-scale plane takes a planar DEM's slope as known to 0.1 deg "
                "(no roughness, no change under a shift; docs/decisions/43-survey-flies-the-live-step.md)",
            ),
        ),
        "paper",
        "dvl",
    ],
)
def test_planar_slope_loop_converges_to_the_analytic_heading_and_tilt(controller: str) -> None:
    t = planar(60.0, 15.0)
    # The a-priori map is wrong (a 10 deg slope facing 45 deg, 1 m high): the loop must learn.
    wrong = planar(45.0, 10.0)
    flat_prior = prior_for(Terrain(wrong.east_m, wrong.north_m, wrong.smooth_m + 1.0, wrong.smooth_m + 1.0))
    # That prior is metres off over the route, so the map's prior sigma says so (the default,
    # 1 m, describes a good multibeam DEM).
    cfg = SurveyConfig(
        controller=controller,  # type: ignore[arg-type]
        duration_s=240.0,
        filter_overrides={"sigma_z_m": 5.0},
    )
    out = run_survey(cfg, t, [(30.0, 30.0), (90.0, 40.0), (90.0, 90.0)], flat_prior)
    s = out["series"]
    late = s["t_s"] > 150.0
    heading_err = (s["heading_deg"][late] - 60.0 + 180) % 360 - 180
    # Noisy sensors (0.3 m navigation error, DVL noise, dropouts, fish, AHRS noise):
    # unbiased, and never far off.
    assert abs(heading_err.mean()) < 1.0 and np.abs(heading_err).max() < 3.0
    tilt_err = s["tilt_deg"][late] - 75.0
    assert abs(tilt_err.mean()) < 1.0 and np.abs(tilt_err).max() < 3.0
    assert out["metrics"]["incidence_steps_deg_median"] < 1.0


def test_the_dvl_loop_flies_a_dvl_with_three_or_five_beams() -> None:
    """``survey --controller dvl`` with a DVL of other than four beams: its low-pass has one state
    per beam (the controller once had four built in and failed on any other count), and on a
    plane it still finds the plane's heading."""
    t = planar(60.0, 15.0)
    for azimuths in ((0.0, 120.0, 240.0), (0.0, 72.0, 144.0, 216.0, 288.0)):
        cfg = SurveyConfig(controller="dvl", duration_s=120.0, beams=tuple((a, 30.0) for a in azimuths))
        s = run_survey(cfg, t, [(30.0, 30.0), (90.0, 40.0)], prior_for(t))["series"]
        late = s["t_s"] > 80.0
        heading_err = (s["heading_deg"][late] - 60.0 + 180) % 360 - 180
        assert abs(heading_err.mean()) < 2.0, azimuths


@pytest.mark.parametrize(
    "seed", [pytest.param(1, marks=pytest.mark.slow), 2, pytest.param(3, marks=pytest.mark.slow)]
)
def test_dvl_local_loop_turns_more_than_the_spline_loop_on_rocky_corners(seed: int) -> None:
    # Measured 2026-12-24 (seed 2): heading rate RMS 0.57 vs 0.96 deg/s, thruster effort 3.2 vs
    # 8.2 N m; asserted with a margin on each of three seeds (seed 2 in the fast tier, the
    # other two in the slow one: 8 s each on the CI machine).
    rng = np.random.default_rng(seed + 2)
    t = procedural_terrain("soquel-4", (0.0, 0.0, 250.0, 250.0), 0.25, rng)
    prior = prior_for(t)
    route = [(70, 80), (190, 90), (190, 120), (70, 130)]
    m = {
        c: run_survey(SurveyConfig(controller=c, duration_s=400.0, seed=seed), t, route, prior)["metrics"]  # type: ignore[arg-type]
        for c in ("spline", "dvl")
    }
    rate = {c: m[c]["heading_rate_rms_deg_s"] for c in m}
    effort = {c: m[c]["thruster_effort_rms_nm"] for c in m}
    print(rate, effort)
    assert rate["spline"] < 0.8 * rate["dvl"], rate
    assert effort["spline"] < 0.7 * effort["dvl"], effort


@pytest.mark.parametrize("tau_factor", [0.6, 1.6])
def test_beam_frame_lowpass_loop_oscillates_beyond_the_routh_hurwitz_tau(tau_factor: float) -> None:
    # Paper fig. 2 on a noiseless planar slope: a lightly damped heading PD (no derivative
    # gain, zeta 0.33 from drag alone) settles on the DVL-local command filtered in the beam
    # frame only when its time constant is below the analytic critical one; filtered in the
    # world frame it settles for any.
    gains = PdGains(kp_nm_per_deg=2.4, kd_nm_per_deg_s=0.0)
    tau_c = body_frame_lowpass_critical_tau_s(gains)
    assert 3.0 < tau_c < 5.0
    t = planar(60.0, 15.0)
    p2p = {}
    for c in ("dvl", "dvl-world"):
        cfg = SurveyConfig(
            controller=c,
            duration_s=400.0,
            gains=gains,
            dvl_tau_s=tau_factor * tau_c,
            dvl=DvlModel(0.0, 0.0, 0.0, 0.0),
            attitude_motion_deg=0.0,
            attitude_noise_deg=0.0,
            nav_noise_m=0.0,
            initial_heading_offset_deg=20.0,
        )
        s = run_survey(cfg, t, [(30.0, 30.0), (90.0, 40.0), (90.0, 90.0)], prior_for(t))["series"]
        err = (s["heading_deg"] - 60.0 + 180.0) % 360.0 - 180.0
        p2p[c] = float(np.ptp(err[s["t_s"] > 300.0]))
    assert p2p["dvl-world"] < 0.01
    if tau_factor < 1.0:
        assert p2p["dvl"] < 0.2, p2p
    else:
        assert p2p["dvl"] > 5.0, p2p  # a sustained oscillation, bounded by drag and torque limit


def test_the_survey_without_the_blend_tilts_for_the_map_alone() -> None:
    # The switch reaches the controller: on rocky terrain the two tilt series differ, and the
    # heading (the map's, unchanged by the blend) is the same.
    rng = np.random.default_rng(4)
    t = procedural_terrain("soquel-4", (0.0, 0.0, 250.0, 250.0), 0.25, rng)
    route = [(70.0, 80.0), (190.0, 90.0), (190.0, 120.0), (70.0, 130.0)]
    prior = prior_for(t)
    out = {
        blend: run_survey(SurveyConfig(duration_s=30.0, seed=2, footprint_blend=blend), t, route, prior)
        for blend in (True, False)
    }
    on, off = out[True]["series"], out[False]["series"]
    np.testing.assert_array_equal(on["command_deg"], off["command_deg"])
    assert np.abs(on["tilt_deg"] - off["tilt_deg"]).max() > 0.1
