"""Truth terrain on a fine grid: large-scale shape (procedural per site, or a user DEM
refined bicubically) plus local relief (a dense field of small rocks, scattered boulders and
sediment roughness), so DVL-local normals are noisy as in paper fig. 1.

:func:`synthetic_bathymetry` makes survey-scale DEMs (kilometres at 0.5-1 m) that are
statistically like real seafloor (a von Karman spectrum over a regional slope and ridges),
to simulate over with ``seaspline simulate --terrain FILE``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import RectBivariateSpline
from scipy.ndimage import gaussian_filter, map_coordinates

from seaspline.errors import UnknownSiteError
from seaspline.io.dem import Dem, read_dem
from seaspline.sim.sites import Site

F64 = NDArray[np.float64]


@dataclass
class Terrain:
    """Heights ``up_m[j, i]`` at (``east_m[i]``, ``north_m[j]``), both increasing; ``smooth_m``
    is the large-scale shape without rocks (what the survey should follow)."""

    east_m: F64
    north_m: F64
    up_m: F64
    smooth_m: F64

    @property
    def spacing_m(self) -> float:
        return float(self.east_m[1] - self.east_m[0])

    def sample(self, z: F64, en: F64) -> F64:
        """Bilinear samples (n,) of a grid ``z`` shaped like ``up_m`` at points ``en`` (n, 2)."""
        fx = (en[:, 0] - self.east_m[0]) / self.spacing_m
        fy = (en[:, 1] - self.north_m[0]) / self.spacing_m
        return np.asarray(map_coordinates(z, [fy, fx], order=1, mode="nearest"))


def _relu(x: F64) -> F64:
    return np.maximum(x, 0.0)


def large_scale(site: str, e: F64, n: F64, rng: np.random.Generator | None = None) -> F64:
    """The site's large-scale elevation (ny, nx), metres (negative below sea level). The
    rough sites (``rocky-reef``, ``canyon-wall``, ``sediment-plain``) draw their random
    relief from ``rng`` (required for them; the two paper sites are deterministic)."""
    ee, nn = np.meshgrid(e, n)
    if site in ROUGH_SITES:
        if rng is None:
            raise ValueError(f"site {site!r} needs a random generator for its relief")
        return _rough_site(site, ee, nn, float(e[1] - e[0]), rng)
    if site == "clam-field-south":
        # Gentle non-planar slope: ~6 deg rising to the north-east with broad undulations.
        return np.asarray(-95.0 + 0.07 * ee + 0.08 * nn + 3.0 * np.sin(ee / 45.0) * np.cos(nn / 60.0))
    if site == "soquel-4":
        # A slope with several sharp corners (fold lines where the slope direction changes).
        z = -80.0 + 0.12 * nn
        z += 0.35 * _relu(ee - 110.0) - 0.25 * _relu(ee - 170.0)
        z -= 0.3 * _relu(nn - 150.0 - 0.3 * (ee - 100.0))
        z += 0.25 * _relu(90.0 - ee)
        return np.asarray(z)
    raise UnknownSiteError(f"no procedural terrain for site {site!r}")


@dataclass(frozen=True)
class RockField:
    """A population of rocks: Gaussian bumps with uniform heights and radii (metres)."""

    per_m2: float
    height_m: tuple[float, float]
    radius_m: tuple[float, float]


#: Paper fig. 1: small rocks strewn over smooth sediment (about one per 2 m^2, 5-30 cm), plus
#: scattered boulders (one per 33 m^2, 0.1-0.6 m).
DEFAULT_ROCKS = (
    RockField(0.5, (0.05, 0.3), (0.1, 0.4)),
    RockField(0.03, (0.1, 0.6), (0.2, 0.8)),
)

#: The sediment plain's sparse boulders on top of the small rocks: one per 150 m^2,
#: 0.5-2 m high, 1-3 m across (a glacial-erratic or rockfall field on mud).
PLAIN_BOULDERS = RockField(1.0 / 150.0, (0.5, 2.0), (0.5, 1.5))

#: Sites whose large-scale shape has random relief (generated from the dive's seed).
ROUGH_SITES = ("rocky-reef", "canyon-wall", "sediment-plain")


def site_rocks(site: str) -> tuple[RockField, ...]:
    """The rock fields strewn over a site's large-scale shape."""
    return (*DEFAULT_ROCKS, PLAIN_BOULDERS) if site == "sediment-plain" else DEFAULT_ROCKS


def _rough_site(site: str, ee: F64, nn: F64, spacing_m: float, rng: np.random.Generator) -> F64:
    """Large-scale heights of the rough sites (heights in metres; each site's recipe is in
    its branch and in docs/results.md)."""
    shape = ee.shape
    if site == "rocky-reef":
        # A reef on a 3 deg slope rising north: relief 1-5 m (peak to trough) at 2-10 m
        # scale, patchy (a slowly varying envelope between 0.3 and 1.2 m RMS).
        relief = spectral_field(shape, spacing_m, rng, beta=2.5, corner_wavelength_m=10.0)
        envelope = 0.3 + 0.9 * (0.5 + 0.5 * np.tanh(spectral_field(shape, spacing_m, rng, 3.0, 80.0)))
        return np.asarray(-40.0 + 0.052 * nn + envelope * relief)
    if site == "canyon-wall":
        # A canyon wall dipping 35 deg to the south (tan 35 = 0.70), cut by gullies running
        # down it every ~40 m (3-6 m deep, meandering), with 0.4 m RMS relief at 5-50 m.
        wander = 6.0 * spectral_field(shape, spacing_m, rng, beta=3.0, corner_wavelength_m=120.0)
        depth = 4.5 + 1.5 * spectral_field(shape, spacing_m, rng, beta=3.0, corner_wavelength_m=150.0)
        gully = -depth * np.cos(np.pi * (ee + wander) / 40.0) ** 8
        relief = 0.4 * spectral_field(shape, spacing_m, rng, beta=2.5, corner_wavelength_m=50.0)
        return np.asarray(-300.0 + 0.70 * nn + gully + relief)
    # sediment-plain: a 3.5 deg slope rising east with broad 0.3 m undulations; the
    # boulders are in its rock fields (:data:`PLAIN_BOULDERS`).
    swell = 0.3 * spectral_field(shape, spacing_m, rng, beta=3.0, corner_wavelength_m=100.0)
    return np.asarray(-600.0 + 0.061 * ee + swell)


def _add_rocks(out: F64, base: F64, spacing_m: float, field: RockField, rng: np.random.Generator) -> None:
    """Raise ``out`` to ``base`` + each rock's bump where that is higher (rocks sit on the
    sediment; overlapping rocks do not stack). All rocks of a field at once: one window of the
    largest radius per rock, scattered with ``np.maximum.at``."""
    ny, nx = base.shape
    n = rng.poisson(field.per_m2 * nx * ny * spacing_m**2)
    j0, i0 = rng.uniform(0, ny, n), rng.uniform(0, nx, n)
    h = rng.uniform(*field.height_m, n)
    sigma_px = 0.6 * rng.uniform(*field.radius_m, n) / spacing_m
    w = int(np.ceil(2.5 * field.radius_m[1] / spacing_m))
    d = np.arange(-w, w + 1)
    jj = (j0.astype(int)[:, None, None] + d[None, :, None]) + np.zeros((1, 1, d.size), dtype=int)
    ii = (i0.astype(int)[:, None, None] + d[None, None, :]) + np.zeros((1, d.size, 1), dtype=int)
    r2 = (jj - j0[:, None, None]) ** 2 + (ii - i0[:, None, None]) ** 2
    bump = h[:, None, None] * np.exp(-r2 / (2 * sigma_px[:, None, None] ** 2))
    inside = (jj >= 0) & (jj < ny) & (ii >= 0) & (ii < nx) & (bump > 1e-3)
    jj, ii = jj[inside], ii[inside]
    np.maximum.at(out, (jj, ii), base[jj, ii] + bump[inside])


def add_relief(
    z: F64,
    spacing_m: float,
    rng: np.random.Generator,
    rocks: tuple[RockField, ...] = DEFAULT_ROCKS,
    roughness_m: float = 0.03,
) -> F64:
    """Add rock fields (Gaussian bumps) and sediment roughness (2-cell correlated noise of
    ``roughness_m`` RMS) to the large-scale heights ``z``."""
    out = z.copy()
    for field in rocks:
        _add_rocks(out, z, spacing_m, field, rng)
    noise = gaussian_filter(rng.standard_normal(z.shape), 2.0)
    noise *= roughness_m / max(float(noise.std()), 1e-12)
    return np.asarray(out + noise)


def corner_rounding_m(site: str) -> float:
    """Width (Gaussian sigma, m) over which a site's slope breaks are rounded. Soquel #4's
    corners are ones that 50 control points per km (20 m knots) "better represent" (paper sec.
    4.1), so they bend over metres, not centimetres: sediment drapes them over 8 m. Sharper
    corners favour the DVL-local plane (docs/results.md, "regimes")."""
    return 8.0 if site == "soquel-4" else 0.5


def procedural_terrain(
    site: str, extent_m: tuple[float, float, float, float], spacing_m: float, rng: np.random.Generator
) -> Terrain:
    """Truth terrain of a built-in site over ``extent_m`` (e0, n0, e1, n1)."""
    e0, n0, e1, n1 = extent_m
    e = np.arange(e0, e1 + spacing_m / 2, spacing_m)
    n = np.arange(n0, n1 + spacing_m / 2, spacing_m)
    smooth = large_scale(site, e, n, rng)
    smooth = gaussian_filter(smooth, corner_rounding_m(site) / spacing_m, mode="nearest")
    return Terrain(e, n, add_relief(smooth, spacing_m, rng, site_rocks(site)), smooth)


def site_terrain(site: Site, spacing_m: float, rng: np.random.Generator) -> Terrain:
    """A built-in site's truth terrain: its packaged survey grid (:func:`terrain_from_dem`) or
    its procedural terrain over its extent."""
    if site.terrain_file is not None:
        from importlib.resources import as_file, files

        with as_file(files("seaspline.sim") / "data" / site.terrain_file) as path:
            return terrain_from_dem(read_dem(path), spacing_m, rng)
    return procedural_terrain(site.name, site.extent_m, spacing_m, rng)


def terrain_from_dem(dem: Dem, spacing_m: float, rng: np.random.Generator) -> Terrain:
    """Refine a user DEM bicubically to ``spacing_m`` and add local relief. NaN cells are
    filled from their neighbourhood first (a truth must be complete)."""
    e, n, z = dem.east_m, dem.north_m, dem.up_m
    if e[1] < e[0]:
        e, z = e[::-1], z[:, ::-1]
    if n[1] < n[0]:
        n, z = n[::-1], z[::-1, :]
    if not np.isfinite(z).all():
        from scipy.interpolate import griddata

        ee, nn = np.meshgrid(e, n)
        ok = np.isfinite(z)
        z = griddata((ee[ok], nn[ok]), z[ok], (ee, nn), method="nearest")
    spline = RectBivariateSpline(n, e, z, kx=3, ky=3)
    ef = np.arange(e[0], e[-1] + spacing_m / 2, spacing_m)
    nf = np.arange(n[0], n[-1] + spacing_m / 2, spacing_m)
    smooth = spline(nf, ef)
    return Terrain(ef, nf, add_relief(smooth, spacing_m, rng), smooth)


# --- Synthetic bathymetry: statistically like a real multibeam DEM --------------------------

#: 1-D profile spectral exponent of seafloor relief (docstring of :func:`synthetic_bathymetry`).
SEAFLOOR_BETA = 2.5


@dataclass(frozen=True)
class Ridge:
    """A straight ridge (negative ``height_m``: a trough) with a Gaussian cross-section:
    crest through ``at_en`` (east, north), m, striking ``strike_deg`` (compass, deg),
    ``width_m`` the cross-section's sigma."""

    at_en: tuple[float, float]
    strike_deg: float
    height_m: float
    width_m: float

    def height(self, ee: F64, nn: F64) -> F64:
        s = np.radians(self.strike_deg)
        # Distance across the strike (the strike's unit vector is (sin s, cos s) in (e, n)).
        d = (ee - self.at_en[0]) * np.cos(s) - (nn - self.at_en[1]) * np.sin(s)
        return np.asarray(self.height_m * np.exp(-0.5 * (d / self.width_m) ** 2))


def spectral_field(
    shape: tuple[int, int],
    spacing_m: float,
    rng: np.random.Generator,
    beta: float = SEAFLOOR_BETA,
    corner_wavelength_m: float = 400.0,
) -> F64:
    """A zero-mean, unit-RMS Gaussian random field (ny, nx) on a grid of ``spacing_m`` whose
    isotropic 2-D power spectrum is the von Karman form
    ``P(k) ~ (k0^2 + k^2)^-((beta + 1) / 2)``, ``k0 = 2 pi / corner_wavelength_m``: a
    power law ``k^-(beta + 1)`` (1-D profiles ``k^-beta``) at wavelengths shorter than the
    corner, flat (white) at longer ones. White noise shaped in the Fourier domain, on a grid
    padded by half a corner wavelength a side (capped at 512 cells) so the FFT's periodicity
    does not tie opposite edges together."""
    from scipy import fft

    ny, nx = shape
    pad = min(512, int(np.ceil(0.5 * corner_wavelength_m / spacing_m)))
    py, px = fft.next_fast_len(ny + 2 * pad), fft.next_fast_len(nx + 2 * pad)
    ky = 2 * np.pi * fft.fftfreq(py, spacing_m)
    kx = 2 * np.pi * fft.rfftfreq(px, spacing_m)
    k0 = 2 * np.pi / corner_wavelength_m
    amp = (k0**2 + ky[:, None] ** 2 + kx[None, :] ** 2) ** (-(beta + 1.0) / 4.0)
    amp[0, 0] = 0.0
    spec = fft.rfft2(rng.standard_normal((py, px)), workers=-1)
    spec *= amp
    z = fft.irfft2(spec, s=(py, px), workers=-1)[pad : pad + ny, pad : pad + nx]
    z = z - z.mean()
    return np.asarray(z / max(float(z.std()), 1e-300))


def synthetic_bathymetry(
    extent_m: tuple[float, float, float, float],
    rng: np.random.Generator,
    spacing_m: float = 1.0,
    *,
    depth_m: float = 120.0,
    regional_slope: tuple[float, float] = (-0.012, 0.004),
    ridges: tuple[Ridge, ...] | None = None,
    relief_rms_m: float = 2.5,
    beta: float = SEAFLOOR_BETA,
    corner_wavelength_m: float = 400.0,
    crs: str | None = None,
) -> Dem:
    """A bathymetric DEM over ``extent_m`` (e0, n0, e1, n1), m, at ``spacing_m`` (0.5-1 m, as
    an AUV multibeam survey grids it) that looks like real seafloor statistically. It is
    what the simulator's long-transect runs use in place of a real DEM: write it with
    :func:`seaspline.io.dem.write_dem` and simulate over it (``seaspline simulate --terrain
    FILE``, :func:`terrain_from_dem`).

    Heights (up, m) = ``-depth_m`` at the extent's centre + a regional plane
    (``regional_slope`` = (dz/de, dz/dn); defaults: 0.7 deg falling to the east) + ridges
    (default: one 25 m high, sigma 150 m, across the extent's middle, striking 30 deg) + a
    random relief of ``relief_rms_m`` RMS from :func:`spectral_field`. With the defaults the
    relief's heights differ by 0.16 / 0.9 / 4 m RMS over 1 / 10 / 100 m (slopes: median 9 deg
    cell to cell, 3 deg smoothed over 10 m): a moderately rough shelf or upper slope, a choice
    rather than a measurement.

    The relief's spectrum. Measured seafloor topography is a band-limited fractal: profile
    (1-D) power spectra fall as a power law ``k^-beta`` with beta about 2-3 over wavelengths
    from metres to kilometres, flattening beyond a corner wavelength of hundreds of metres
    to kilometres. Sources: Fox & Hayes (1985), "Quantitative methods for analyzing the
    roughness of the seafloor", Rev. Geophys. 23(1), 1-48 (profile spectra of ridge-flank
    and abyssal topography, power laws with exponents about 2-3); Goff & Jordan (1988),
    "Stochastic modeling of seafloor morphology: inversion of Sea Beam data for second-order
    statistics", J. Geophys. Res. 93(B11), 13589-13608 (the von Karman model used here, 2-D
    spectrum ``(1 + k^2 / k0^2)^-(nu + 1)``, Hurst number nu about 0.7-1, i.e. profile
    exponent 2 nu + 1 about 2.4-3); at centimetre-to-metre scales Jackson & Richardson
    (2007), "High-Frequency Seafloor Acoustics" (Springer), and the APL-UW high-frequency
    handbook (APL-UW TR 9407, 1994), whose sediment roughness spectrum ``w2 / k^gamma2``
    takes gamma2 = 3.25 in 2-D (profile exponent 2.25). The default beta = 2.5 (nu = 0.75)
    sits in the middle of those ranges; ``tests/sim/test_long_transect.py`` checks that a
    generated DEM's profile spectrum has that slope. The field is isotropic (real abyssal
    hills are elongated along the spreading fabric; a transect test does not need that).
    """
    e0, n0, e1, n1 = extent_m
    e = np.arange(e0, e1 + spacing_m / 2, spacing_m)
    n = np.arange(n0, n1 + spacing_m / 2, spacing_m)
    ee, nn = np.meshgrid(e, n)
    ce, cn = 0.5 * (e0 + e1), 0.5 * (n0 + n1)
    if ridges is None:
        ridges = (Ridge((ce, cn), 30.0, 25.0, 150.0),)
    z = -depth_m + regional_slope[0] * (ee - ce) + regional_slope[1] * (nn - cn)
    for ridge in ridges:
        z += ridge.height(ee, nn)
    z += relief_rms_m * spectral_field(z.shape, spacing_m, rng, beta, corner_wavelength_m)
    return Dem(e, n, np.asarray(z), crs)
