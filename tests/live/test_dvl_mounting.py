"""The DVL's lever arm and mounting rotation, live: ``sim-vehicle`` flies with the DVL 0.5 m
from the vehicle's reference point and turned 45 deg (reported as its
``mounting_rotation_offset``); the live loop with ``dvl_offset_body_m`` and the DVL's own
rotation maps as a run with the truth's geometry does, and one that ignores them does not."""

from __future__ import annotations

import math
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator
from tests.live.loopback import loopback_pair

from seaspline.io.dive import read_dive
from seaspline.live.sim_vehicle import simulate_for_vehicle

OFFSET_M = (0.35, 0.25, 0.25)  # 0.50 m
ROTATION_DEG = 45.0


def _fly(
    dive: Path, rec: Path, sim_geometry: bool, **live: Any
) -> tuple[np.ndarray, list[np.ndarray | None]]:
    sim, loop = loopback_pair(
        dive, speed=10.0, obey=True, command="off", record=rec, step_records=None, **live
    )
    if sim_geometry:
        sim.dvl_offset_body_m, sim.dvl_rotation_deg = OFFSET_M, ROTATION_DEG
    stop = threading.Event()
    th = sim.start(stop)
    summary = loop.run(stop)
    th.join(timeout=30.0)
    assert summary.step is not None
    # Every recorded ping's hits: the recording's own geometry (beams, lever arm, poses).
    d = read_dive(rec)
    g = d.beam_geometry()
    hits = g.dvl_position_m[:, None, :] + d.samples.ranges_m[:, :, None] * g.directions
    normals = [c.normal if c.valid else None for c in summary.step.rec.spline]
    return hits.reshape(-1, 3), normals


def _misfit_rms_m(dive: Path, hits: np.ndarray) -> float:
    """RMS of the hits' heights above the truth terrain (scipy's bilinear interpolation)."""
    z = np.load(dive / "truth" / "truth_terrain.npz")
    truth = RegularGridInterpolator((z["north_m"], z["east_m"]), z["up_m"])  # up_m[north, east]
    ok = np.isfinite(hits).all(axis=1)
    dz = hits[ok, 2] - truth(np.column_stack([hits[ok, 1], hits[ok, 0]]))
    return float(np.sqrt(np.mean(dz**2)))


def _angles_deg(a: list[np.ndarray | None], b: list[np.ndarray | None]) -> np.ndarray:
    out = []
    for x, y in zip(a, b, strict=False):
        if x is not None and y is not None:
            c = float(np.dot(x, y) / (np.linalg.norm(x) * np.linalg.norm(y)))
            out.append(math.degrees(math.acos(min(1.0, max(-1.0, c)))))
    return np.asarray(out)


@pytest.mark.slow
def test_a_lever_arm_and_a_45_deg_mount_map_as_the_truths_geometry(tmp_path: Path) -> None:
    dive = simulate_for_vehicle(tmp_path / "sim", "soquel-4", seed=5, duration_s=60.0)
    truth_hits, truth_normals = _fly(dive, tmp_path / "plain", False)
    hits, normals = _fly(dive, tmp_path / "mounted", True, dvl_offset_body_m=OFFSET_M)
    ignored_hits, ignored_normals = _fly(dive, tmp_path / "ignored", True, dvl_rotation_deg=0.0)
    plain, mounted, ignored = (_misfit_rms_m(dive, h) for h in (truth_hits, hits, ignored_hits))
    print(f"hits' RMS above the truth: plain {plain:.3f} m, mounted {mounted:.3f}, ignored {ignored:.3f}")
    # The mounted DVL's hits lie on the terrain as the plain DVL's do (to the simulated noise),
    # and the recording carries the geometry (dive.json beams and offset).
    assert mounted < 1.2 * plain + 0.01
    assert ignored > 2.0 * mounted
    rec = read_dive(tmp_path / "mounted")
    assert rec.meta.offset_body_m == OFFSET_M
    assert (
        abs(
            math.remainder(
                rec.meta.beams[0].azimuth_deg - (read_dive(dive).meta.beams[0].azimuth_deg + ROTATION_DEG),
                360.0,
            )
        )
        < 1e-9
    )
    # The map's command: the mounted run's normals as close to the plain run's as two noise
    # draws are; ignoring the geometry moves them further.
    same, off = _angles_deg(normals, truth_normals), _angles_deg(ignored_normals, truth_normals)
    print(
        f"command normals vs the plain run: mounted median {np.median(same):.3f} deg, "
        f"ignored {np.median(off):.3f}"
    )
    assert len(same) > 100 and np.median(same) < np.median(off)
