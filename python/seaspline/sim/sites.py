"""Built-in survey sites: two modelled on the paper's Monterey Bay waypoints (sec. 4.1) and
three rough ones (a rocky reef, a canyon wall, a boulder-strewn sediment plain).

A site is a recipe (seeded, not stored data): the simulator builds its truth terrain and its
a-priori DEM from these settings.
"""

from typing import Literal, NamedTuple, get_args

from seaspline.errors import UnknownSiteError

#: The a-priori DEM a simulated dive gets (:func:`seaspline.sim.prior.wrong_dem`).
DemVariant = Literal["good", "shifted", "blurred", "feature-missing"]
#: ``seaspline simulate --dem-variant`` choices.
DEM_VARIANTS: tuple[str, ...] = get_args(DemVariant)


class Site(NamedTuple):
    """A built-in site recipe."""

    name: str
    summary: str
    cp_per_km: float
    dem_resolution_m: float
    seed: int
    #: Survey extent (east0, north0, east1, north1), metres.
    extent_m: tuple[float, float, float, float]
    #: The pilot's route (east, north), metres (empty: three legs across the middle half).
    waypoints: tuple[tuple[float, float], ...]
    #: A real survey's grid packaged in ``seaspline/sim/data`` (its source and licence:
    #: ``sources.json`` there): the truth's large scale, refined and given local relief as a
    #: ``--terrain`` file is; None = procedural terrain.
    terrain_file: str | None = None


SITES: dict[str, Site] = {
    s.name: s
    for s in (
        Site(
            "clam-field-south",
            "gentle non-planar slope; 5 m a-priori DEM; 30 control points per km",
            cp_per_km=30.0,
            dem_resolution_m=5.0,
            seed=1,
            extent_m=(0.0, 0.0, 300.0, 300.0),
            waypoints=((80, 80), (220, 90), (220, 130), (80, 140), (80, 180), (220, 190), (220, 230)),
        ),
        Site(
            "soquel-4",
            "slope with several corners the 1 m a-priori DEM smooths away; 100 cp per km",
            cp_per_km=100.0,
            dem_resolution_m=1.0,
            seed=4,
            extent_m=(0.0, 0.0, 250.0, 250.0),
            waypoints=((70, 80), (190, 90), (190, 120), (70, 130), (70, 160), (190, 170), (185, 200)),
        ),
        Site(
            "rocky-reef",
            "reef on a 3 deg slope, 1-5 m of relief at 2-10 m scale; 2 m a-priori DEM; 50 cp/km",
            cp_per_km=50.0,
            dem_resolution_m=2.0,
            seed=11,
            extent_m=(0.0, 0.0, 250.0, 250.0),
            waypoints=((70, 80), (190, 90), (190, 120), (70, 130), (70, 160), (190, 170), (185, 200)),
        ),
        Site(
            "canyon-wall",
            "canyon wall dipping 35 deg with gullies every 40 m; 5 m a-priori DEM; 50 cp/km",
            cp_per_km=50.0,
            dem_resolution_m=5.0,
            seed=12,
            extent_m=(0.0, 0.0, 250.0, 250.0),
            waypoints=((70, 80), (190, 90), (190, 120), (70, 130), (70, 160), (190, 170), (185, 200)),
        ),
        Site(
            "sediment-plain",
            "sediment plain sloping 3.5 deg with sparse 0.5-2 m boulders; 5 m a-priori DEM; 30 cp/km",
            cp_per_km=30.0,
            dem_resolution_m=5.0,
            seed=13,
            extent_m=(0.0, 0.0, 250.0, 250.0),
            waypoints=((70, 80), (190, 90), (190, 120), (70, 130), (70, 160), (190, 170), (185, 200)),
        ),
        Site(
            "navo-jd211",
            "real: a near-flat 2 m NAVO multibeam patch (survey JD211), 500 m; 4 m a-priori DEM; 30 cp/km",
            cp_per_km=30.0,
            dem_resolution_m=4.0,
            seed=21,
            extent_m=(0.0, 0.0, 498.0, 498.0),
            waypoints=(),
            terrain_file="navo-jd211.tif",
        ),
        Site(
            "noaa-f00788",
            "real: NOAA survey F00788's 8 m grid, 400 m with 28 m of relief; 8 m a-priori DEM; 50 cp/km",
            cp_per_km=50.0,
            dem_resolution_m=8.0,
            seed=22,
            extent_m=(0.0, 0.0, 392.0, 392.0),
            waypoints=(),
            terrain_file="noaa-f00788.tif",
        ),
    )
}

DEFAULT_SITE = "soquel-4"
#: A simulated survey's length, s (``simulate`` and ``demo``: 30 minutes).
DEFAULT_DURATION_S = 1800.0


def get_site(name: str) -> Site:
    """Look up a built-in site by name; the error lists the valid names."""
    try:
        return SITES[name]
    except KeyError:
        raise UnknownSiteError(f"unknown site {name!r}; built-in sites: {', '.join(SITES)}") from None
