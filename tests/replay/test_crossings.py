"""Map self-consistency at crossings (seaspline.replay.crossings): two passes over a sloping
plane whose second pass is navigated a known offset off; the disagreement as navigated is the
slope times the offset (brute force), and with each ping's offset taken out it is the noise."""

from __future__ import annotations

import numpy as np
import pytest

from seaspline.replay.crossings import crossing_disagreement

SLOPE = np.array([0.1, -0.05])  # dz/de, dz/dn


def _pass(
    start: np.ndarray, step: np.ndarray, n: int, t0_s: float, rng: np.random.Generator, noise_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """n pings along a line, 4 hits each 1.5 m around the vehicle, true heights on the plane."""
    spread = np.array([[1.5, 1.5], [1.5, -1.5], [-1.5, 1.5], [-1.5, -1.5]])
    en = start + np.arange(n)[:, None] * step
    hits_en = en[:, None, :] + spread[None]
    z = hits_en @ SLOPE + noise_m * rng.standard_normal(hits_en.shape[:2])
    return t0_s + np.arange(n) * 0.2, np.concatenate([hits_en, z[..., None]], axis=2)


def test_a_navigated_offset_shows_as_slope_times_offset_and_the_estimate_removes_it() -> None:
    rng = np.random.default_rng(1)
    t1, h1 = _pass(np.array([0.0, 50.0]), np.array([0.05, 0.0]), 2000, 0.0, rng, 0.01)
    t2, h2 = _pass(np.array([50.0, 0.0]), np.array([0.0, 0.05]), 2000, 600.0, rng, 0.01)
    offset = np.array([2.0, 1.0, 0.0])
    h2_nav = h2 + offset  # the second pass navigated 2 m east, 1 m north of the truth
    t = np.concatenate([t1, t2])
    hits = np.concatenate([h1, h2_nav])
    held = crossing_disagreement(t, hits)
    assert held.pairs > 100
    want = abs(offset[:2] @ SLOPE)  # the hits moved by the offset, their heights not
    assert abs(held.median_m - want) < 0.02, (held, want)
    bias = np.concatenate([np.zeros((len(t1), 3)), np.tile(offset, (len(t2), 1))])
    fixed = crossing_disagreement(t, hits, bias)
    assert fixed.median_m < 0.02, fixed  # two 0.01 m noises: median |dz| about 0.0095 m
    assert fixed.pairs > 100


def test_one_pass_alone_has_no_crossings_and_bad_shapes_are_refused() -> None:
    rng = np.random.default_rng(2)
    t, h = _pass(np.array([0.0, 0.0]), np.array([0.05, 0.0]), 1000, 0.0, rng, 0.01)
    one = crossing_disagreement(t, h)
    assert one.pairs == 0 and np.isnan(one.median_m)
    with pytest.raises(ValueError, match="hits_m"):
        crossing_disagreement(t, h[:, :, :2])
    with pytest.raises(ValueError, match="bias_m"):
        crossing_disagreement(t, h, np.zeros((3, 3)))
