"""Built-in survey sites modelled on the paper's two Monterey Bay waypoints (sec. 4.1).

A site is a recipe (seeded, not stored data): the simulator builds its truth terrain and its
a-priori DEM from these settings.
"""

from typing import NamedTuple

from seaspline._core import SeasplineError


class Site(NamedTuple):
    """A built-in site recipe."""

    name: str
    summary: str
    cp_per_km: float
    dem_resolution_m: float
    seed: int


SITES: dict[str, Site] = {
    s.name: s
    for s in (
        Site(
            "clam-field-south",
            "gentle non-planar slope; 5 m a-priori DEM; 30 control points per km",
            cp_per_km=30.0,
            dem_resolution_m=5.0,
            seed=1,
        ),
        Site(
            "soquel-4",
            "slope with several corners the 1 m a-priori DEM smooths away; 100 cp per km",
            cp_per_km=100.0,
            dem_resolution_m=1.0,
            seed=4,
        ),
    )
}

DEFAULT_SITE = "soquel-4"


class UnknownSiteError(SeasplineError):
    """A site name that is not built in."""


def get_site(name: str) -> Site:
    """Look up a built-in site by name; the error lists the valid names."""
    try:
        return SITES[name]
    except KeyError:
        raise UnknownSiteError(f"unknown site {name!r}; built-in sites: {', '.join(SITES)}") from None
