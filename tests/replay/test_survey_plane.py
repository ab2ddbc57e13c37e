"""The survey-scale plane (seaspline.replay.survey_plane): the DEM prior against numpy lstsq
over scipy's bilinear interpolation of the DEM, its misregistration covariance against the
exact central difference of a paraboloid, and the update's properties on planted ground: hits
on the DEM leave it, hits on a plane the DEM misses correct it, and a knot-scale rock field
under a true plane does not tilt it (which independent beams would)."""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.interpolate import RegularGridInterpolator

from seaspline.io.dem import Dem, height_grid
from seaspline.io.dive import read_dive
from seaspline.replay import survey_plane
from seaspline.replay.runner import RunOptions, replay_to_folder
from seaspline.replay.survey_plane import (
    DemPlanePrior,
    MapPlanePrior,
    PlaneEstimate,
    SurveyPlane,
    SurveyPlaneSettings,
    dem_roughness_m,
    settings_for_dem,
)
from seaspline.sim.dive import SimConfig, simulate_dive
from seaspline.sim.navigation import NavConfig
from seaspline.sim.sites import DemVariant

F64 = NDArray[np.float64]


#: Ground heights (m) at east, north arrays (m).
Ground = Callable[[F64, F64], F64]


def _dem(cell_m: float, up: Ground, half_m: float = 100.0) -> Dem:
    east = np.arange(-half_m, half_m + cell_m / 2, cell_m)
    north = np.arange(-half_m, half_m + cell_m / 2, cell_m)[::-1]  # a GeoTIFF's row order
    ee, nn = np.meshgrid(east, north)
    return Dem(east, north, np.asarray(up(ee, nn), dtype=np.float64))


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(
        math.acos(min(1.0, abs(float(np.dot(a, b))) / float(np.linalg.norm(a) * np.linalg.norm(b))))
    )


def _normal(gx: float, gy: float) -> F64:
    n: F64 = np.array([-gx, -gy, 1.0])
    return n / float(np.linalg.norm(n))


def test_the_prior_is_the_plane_of_the_dems_bilinear_surface(rng: np.random.Generator) -> None:
    dem = _dem(5.0, lambda e, n: 3.0 + 0.02 * e - 0.1 * n + 0.002 * e * n + rng.normal(0, 0.2, e.shape))
    s = settings_for_dem(SurveyPlaneSettings(), dem)
    prior = DemPlanePrior(height_grid(dem), dem.resolution_m, s)
    north_up = dem.north_m[::-1]
    bilinear = RegularGridInterpolator((north_up, dem.east_m), dem.up_m[::-1], method="linear")
    for e0, n0 in rng.uniform(-60, 60, size=(20, 2)):
        got = prior(e0, n0)
        assert got is not None
        xy = prior.xy
        z = bilinear(np.column_stack([xy[:, 1] + n0, xy[:, 0] + e0]))
        a = np.column_stack([np.ones(len(xy)), xy])
        want = np.linalg.lstsq(a, z, rcond=None)[0]
        np.testing.assert_allclose(got.coef, want, rtol=1e-9, atol=1e-9)
    assert prior(500.0, 0.0) is None  # off the DEM


def test_the_prior_covariance_is_the_dems_error_model() -> None:
    # On a paraboloid z = c (x^2 + y^2) the slope (b, c') of the disc's plane at p is 2 c p
    # exactly, so a misregistration of sigma moves each slope by 2 c sigma: the central
    # difference is exact, and the term is (2 c sigma)^2 on each slope.
    c, sigma = 0.004, 3.0
    dem = _dem(1.0, lambda e, n: c * (e * e + n * n))
    s = SurveyPlaneSettings(dem_vertical_sigma_m=1e-9, dem_horizontal_sigma_m=sigma, dem_slope_floor_deg=0.0)
    prior = DemPlanePrior(height_grid(dem), 1.0, s)(10.0, -20.0)
    assert prior is not None
    np.testing.assert_allclose(prior.coef[1:], [2 * c * 10.0, 2 * c * -20.0], atol=1e-3)
    np.testing.assert_allclose(prior.cov[1:, 1:], (2 * c * sigma) ** 2 * np.eye(2), rtol=0.02, atol=1e-8)
    # White noise of 0.1 m on the cells: the roughness finds it (an upper bound: no curvature here).
    noisy = _dem(5.0, lambda e, n: 0.1 * e + np.random.default_rng(3).normal(0, 0.1, e.shape))
    assert dem_roughness_m(noisy) == pytest.approx(0.1, rel=0.15)


def _track(length_m: float, step_m: float, line_spacing_m: float, lines: int) -> np.ndarray:
    """A lawnmower (n, 2), m, centred on the origin."""
    out = []
    for k in range(lines):
        y = (k - (lines - 1) / 2) * line_spacing_m
        x = np.arange(-length_m / 2, length_m / 2, step_m)
        out.append(np.column_stack([x if k % 2 == 0 else x[::-1], np.full(len(x), y)]))
    return np.vstack(out)


def _beams(centre: np.ndarray, altitude_m: float) -> np.ndarray:
    """The four 30 deg Janus beams' footprints (4, 2) around a vehicle at ``centre`` (2,)."""
    r = altitude_m * math.tan(math.radians(30.0))
    az = np.radians([45.0, 135.0, 225.0, 315.0])
    foot: F64 = centre + r * np.column_stack([np.sin(az), np.cos(az)])
    return foot


def _fly(
    plane_settings: SurveyPlaneSettings,
    dem: Dem,
    ground: object,
    rng: np.random.Generator,
    noise_m: float = 0.02,
) -> tuple[list[PlaneEstimate], list[PlaneEstimate], np.ndarray]:
    """Posterior and prior planes along a lawnmower over ``ground(e, n)``, measured by four
    beams a ping."""
    s = settings_for_dem(plane_settings, dem)
    grid = height_grid(dem)
    plane, prior_at = SurveyPlane(grid.height, s), DemPlanePrior(grid, dem.resolution_m, s)
    track = _track(60.0, 0.1, 6.0, 5)
    posts, priors = [], []
    for i, p in enumerate(track):
        foot = _beams(p, 3.0)
        z = ground(foot[:, 0], foot[:, 1]) + rng.normal(0, noise_m, 4)  # type: ignore[operator]
        plane.add(0.2 * i, np.column_stack([foot, z]))
        prior = prior_at(float(p[0]), float(p[1]))
        assert prior is not None
        priors.append(prior)
        posts.append(plane.estimate(0.2 * i, float(p[0]), float(p[1]), prior))
    return posts, priors, track


def test_hits_on_the_dems_own_plane_leave_the_prior(rng: np.random.Generator) -> None:
    gx, gy = 0.15, -0.05
    dem = _dem(2.0, lambda e, n: gx * e + gy * n + rng.normal(0, 0.05, e.shape))
    posts, priors, _ = _fly(SurveyPlaneSettings(), dem, lambda e, n: gx * e + gy * n, rng)
    err_post = [_angle_deg(p.normal, _normal(gx, gy)) for p in posts[200:]]
    err_prior = [_angle_deg(p.normal, _normal(gx, gy)) for p in priors[200:]]
    assert np.median(err_post) <= np.median(err_prior) + 0.02
    assert max(err_post) < 0.3


def test_hits_correct_a_misregistered_dem_where_its_error_model_says_it_may_be_wrong(
    rng: np.random.Generator,
) -> None:
    # A bowl (its slope changes by 2 c per metre) and a DEM of it misregistered by 4 m: the
    # DEM's plane is 2 c 4 = 0.032 (1.8 deg) off at every point, and the error model, which
    # moves the DEM by its misregistration sigma (3 m), says so. The hits correct it.
    c = 0.004
    dem = _dem(2.0, lambda e, n: c * ((e - 4.0) ** 2 + n * n) + rng.normal(0, 0.05, e.shape))
    posts, priors, track = _fly(SurveyPlaneSettings(), dem, lambda e, n: c * (e * e + n * n), rng)
    # The plane of a bowl over a disc centred at (x, y) has the bowl's slope there, (2 c x, 2 c y).
    truth = [_normal(2 * c * x, 2 * c * y) for x, y in track]
    err_post = np.median([_angle_deg(p.normal, t) for p, t in zip(posts[2000:], truth[2000:], strict=True)])
    err_prior = np.median([_angle_deg(p.normal, t) for p, t in zip(priors[2000:], truth[2000:], strict=True)])
    assert err_prior > 1.5
    assert err_post < 0.5 * err_prior


def _rock_field(rng: np.random.Generator, gx: float, gy: float) -> Ground:
    """A true plane with 300 knot-scale rocks (0.5-1.5 m high, 1-3 m wide) on it."""
    centres = rng.uniform(-45, 45, size=(300, 2))
    heights = rng.uniform(0.5, 1.5, 300)
    widths = rng.uniform(1.0, 3.0, 300)

    def ground(e: np.ndarray, n: np.ndarray) -> np.ndarray:
        d2 = (e[:, None] - centres[None, :, 0]) ** 2 + (n[:, None] - centres[None, :, 1]) ** 2
        return np.asarray(gx * e + gy * n + (heights * np.exp(-0.5 * d2 / widths**2)).sum(axis=1))

    return ground


def test_a_rock_field_under_a_true_plane_does_not_become_shape(
    rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The DEM is the plane (a survey that missed the rocks); the hits see the rocks. The
    command's normal stays within 0.5 deg of the plane's at every ping after the first line,
    and the same hits taken as independent (a correlation length of a centimetre) tilt it
    further: the test can fail."""
    gx, gy = 0.12, 0.04
    dem = _dem(2.0, lambda e, n: gx * e + gy * n + rng.normal(0, 0.05, e.shape))
    ground = _rock_field(np.random.default_rng(7), gx, gy)
    posts, _, _ = _fly(SurveyPlaneSettings(), dem, ground, np.random.default_rng(8))
    truth = _normal(gx, gy)
    err = np.array([_angle_deg(p.normal, truth) for p in posts[600:]])
    assert err.max() < 0.5, (np.median(err), err.max())
    monkeypatch.setattr(survey_plane, "CORRELATION_LENGTHS_M", (0.01,))
    white, _, _ = _fly(SurveyPlaneSettings(), dem, ground, np.random.default_rng(8))
    err_white = np.array([_angle_deg(p.normal, truth) for p in white[600:]])
    assert err_white.max() > err.max() and np.percentile(err_white, 95) > np.percentile(err, 95)


def _fly_online(
    ground: Ground, rng: np.random.Generator, map_normal: F64
) -> list[tuple[int, PlaneEstimate, PlaneEstimate]]:
    """(ping, posterior, prior) along a lawnmower over ``ground`` without a DEM: the bins hold
    the hits' heights, the prior is a map whose plane is ``map_normal`` everywhere."""
    s = SurveyPlaneSettings()
    plane, prior_at = SurveyPlane(None, s), MapPlanePrior(s)
    out = []
    for i, p in enumerate(_track(60.0, 0.1, 6.0, 5)):
        foot = _beams(p, 3.0)
        z = ground(foot[:, 0], foot[:, 1]) + rng.normal(0, 0.02, 4)
        plane.add(0.2 * i, np.column_stack([foot, z]))
        prior = prior_at(float(p[0]), float(p[1]), map_normal)
        assert prior is not None
        out.append((i, plane.estimate(0.2 * i, float(p[0]), float(p[1]), prior), prior))
    return out


def test_without_a_dem_the_hits_own_heights_correct_a_wrong_map_plane(rng: np.random.Generator) -> None:
    """Online the prior is the map's plane (2.9 deg off here) and the bins hold heights, not
    residuals above it. The posterior is the ground's plane, not the prior's slope plus the
    data's (9 deg off: what an update of heights as if they were residuals gives). On a rock
    field it is closer than the prior to the disc's own plane of the rocky ground (numpy
    lstsq over a 0.5 m lattice)."""
    gx, gy = 0.12, 0.04
    wrong_map = _normal(gx + 0.05, gy)
    truth = _normal(gx, gy)
    # From the third line on, where the disc spans lines.
    flown = _fly_online(lambda e, n: gx * e + gy * n, rng, wrong_map)[1200:]
    err = [_angle_deg(post.normal, truth) for _, post, _ in flown]
    assert min(_angle_deg(prior.normal, truth) for _, _, prior in flown) > 2.5
    assert np.median(err) < 0.1 and max(err) < 0.5, (np.median(err), max(err))

    ground = _rock_field(np.random.default_rng(7), gx, gy)
    k = np.arange(-10.0, 10.01, 0.5)
    xx, yy = (v.ravel() for v in np.meshgrid(k, k))
    inside = xx * xx + yy * yy <= 100.0
    xx, yy = xx[inside], yy[inside]
    a = np.column_stack([np.ones(len(xx)), xx, yy])
    track = _track(60.0, 0.1, 6.0, 5)
    post_err, prior_err = [], []
    for i, post, prior in _fly_online(ground, rng, wrong_map)[1200::10]:
        x, y = track[i]
        c = np.linalg.lstsq(a, ground(xx + x, yy + y), rcond=None)[0]
        disc = _normal(float(c[1]), float(c[2]))
        post_err.append(_angle_deg(post.normal, disc))
        prior_err.append(_angle_deg(prior.normal, disc))
    assert np.median(post_err) < 0.85 * np.median(prior_err), (np.median(post_err), np.median(prior_err))
    assert MapPlanePrior(SurveyPlaneSettings())(0.0, 0.0, np.array([np.nan, 0.0, 1.0])) is None


def _r10(dive_dir: Path, out: Path) -> tuple[float, float]:
    """(spline, DEM plane) median perpendicularity within 10 m, deg, of a default replay."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        replay_to_folder(read_dive(dive_dir), out, RunOptions())
    r10 = json.loads((out / "metrics.json").read_text())["truth"]["perpendicularity_deg"]["within_10m"]
    return float(r10["spline"]["median"]), float(r10["dem_plane_10m"]["median"])


@pytest.mark.slow
def test_over_seeds_the_posterior_keeps_an_exact_prior_and_improves_a_shifted_one(tmp_path: Path) -> None:
    """Noise-free navigation and an exact DEM (registered, noise-free: the truth's large scale)
    on clam-field-south: the command's 10 m perpendicularity is not worse than the DEM plane's
    over three seeds (the median of the per-seed differences at most 0.02 deg, none worse by
    0.1). The same dives with the DEM shifted 3 m: better than that DEM's plane on every seed (the
    20 % of the target is a row of docs/results.md). On the canyon wall the exact-prior half
    does not hold (docs/results.md)."""
    quiet = NavConfig(usbl_sigma_m=0.0, usbl_outlier_prob=0.0, velocity_sigma_m_s=0.0)
    gaps_exact, ratios_shifted = [], []
    variants: tuple[DemVariant, ...] = ("good", "shifted")
    for seed in (1, 2, 3):
        for variant in variants:
            cfg = SimConfig(
                site="clam-field-south",
                seed=seed,
                duration_s=300.0,
                nav=quiet,
                dem_offset_m=(0.0, 0.0),
                dem_noise_m=0.0,
                dem_variant=variant,
            )
            dive = simulate_dive(cfg, tmp_path / f"{variant}-{seed}")
            spline, dem_plane = _r10(dive, tmp_path / f"run-{variant}-{seed}")
            if variant == "good":
                gaps_exact.append(spline - dem_plane)
            else:
                ratios_shifted.append(spline / dem_plane)
    assert np.median(gaps_exact) <= 0.02 and max(gaps_exact) < 0.1, gaps_exact
    assert max(ratios_shifted) < 1.0, ratios_shifted
