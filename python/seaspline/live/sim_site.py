"""What ``sim-vehicle`` flies over and serves, written to disk.

The a-priori DEMs a team would have of the simulated terrain (:func:`write_site_dem` for a
built-in survey site, :func:`write_survey_dem` for any terrain; ``live --dem`` reads them) and
the simulated dive with the A50's beams that ``sim-vehicle --serve-dive`` serves
(:func:`simulate_for_vehicle`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from seaspline.io.dem import Dem
    from seaspline.sim.terrain import Terrain


def write_site_dem(site: str, terrain: Terrain, path: Path) -> Path:
    """The a-priori DEM of a built-in survey site for ``live --dem``, in the vehicle's local
    frame (no CRS): :func:`write_survey_dem` at the site's blur and DEM resolution."""
    from seaspline.sim.prior import apriori_blur_m
    from seaspline.sim.sites import get_site

    s = get_site(site)
    return write_survey_dem(
        terrain, apriori_blur_m(s.name, s.dem_resolution_m), s.dem_resolution_m, None, path
    )


def write_survey_dem(
    terrain: Terrain, blur_m: float, resolution_m: float, crs: str | None, path: Path
) -> Path:
    """The a-priori DEM a team would have of ``terrain``: the survey prior's low-pass of the
    truth over ``blur_m`` at ``resolution_m``, in ``crs`` (None: the local frame), written
    atomically as a GeoTIFF."""
    from seaspline.sim.prior import survey_dem

    return write_a_priori_dem(survey_dem(terrain, blur_m, resolution_m, crs), path)


def write_a_priori_dem(dem: Dem, path: Path) -> Path:
    """Write an a-priori DEM already made (:func:`seaspline.sim.prior.survey_dem`, as the
    survey setups return it) atomically as a GeoTIFF at ``path``, its folder made."""
    from seaspline.io.dem import write_dem

    path.parent.mkdir(parents=True, exist_ok=True)
    write_dem(dem, path)
    return path


def simulate_for_vehicle(out: Path, site: str, seed: int, duration_s: float) -> Path:
    """A simulated dive with the A50's beams (what ``sim-vehicle`` serves)."""
    from seaspline.io.waterlinked import A50_BEAMS
    from seaspline.sim.dive import SimConfig, simulate_dive

    return simulate_dive(
        SimConfig(
            site=site, seed=seed, duration_s=duration_s, beams=A50_BEAMS, offset_body_m=(0.0, 0.0, 0.0)
        ),
        out,
    )
