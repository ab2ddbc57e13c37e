"""The spline Kalman filter's settings, typed.

Each setting is declared once in Rust (``crates/seaspline-core/src/filter/config.rs``: name,
unit, default, validation, doc) and once here as a typed field; ``tests/test_settings.py``
fails if the two differ in names, types or defaults. Every layer that builds a filter (the
binding's constructors, ``load_filter``, the replay, the closed-loop survey, the CLI's
``--set``) takes a :class:`FilterSettings`.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

from seaspline.errors import SettingsError

MeasurementModelName = Literal["normal", "point"]


@dataclass(frozen=True)
class FilterSettings:
    """Settings of :class:`seaspline.SplineTerrainFilter`; distances in metres, time in seconds.

    Values are validated by the Rust core when a filter is built (or by :meth:`validated`).
    """

    #: Prior sigma of control-point east/north, m.
    sigma_xy_m: float = 0.5
    #: Prior sigma of control-point height, m (must be > 0).
    sigma_z_m: float = 2.0
    #: Prior sigma of each bias component, m.
    sigma_bias_m: float = 1.0
    #: Bias random walk, m / sqrt(s).
    bias_walk_m_per_sqrt_s: float = 0.0
    #: Range noise sigma along the beam, m.
    range_sigma_m: float = 0.05
    #: Horizontal (east, north) position noise sigma: navigation error, m.
    position_sigma_m: float = 0.5
    #: Vertical position noise sigma (depth sensor plus relief finer than the knots), m;
    #: None = ``position_sigma_m`` (isotropic).
    vertical_sigma_m: float | None = None
    #: Gate on the normal innovation's NIS (1-dof chi-square threshold).
    gate_chi2: float = 16.0
    #: Prior correlation length in control-point spacings (0 = diagonal prior).
    prior_correlation_spacings: float = 1.0
    #: Ranges above this are skipped, m.
    max_range_m: float = 200.0
    #: Measurement model: "normal" (eq. 6 along the surface normal) or "point" (eq. 6, 3-D).
    model: MeasurementModelName = "normal"
    #: Pings with half the beams or more gated out (at least two, or more than used) after
    #: which the map re-learns there (0 = never).
    relock_pings: int = 5
    #: Sigma of the relief finer than the knots (noise to the spline), m: fixed, or the
    #: adaptive estimate's start and floor when ``noise_adapt_rate`` > 0.
    relief_sigma_m: float = 0.0
    #: Step per beam of the adaptive relief estimate (its sigma times exp(+-rate); 0 = fixed).
    noise_adapt_rate: float = 0.0
    #: Upper bound of the adaptive relief sigma, m.
    relief_sigma_max_m: float = 5.0
    #: Correlation length of the relief noise, m (0 = white; each ping's relief variance is
    #: divided by min(1, distance moved / this length)).
    relief_correlation_m: float = 0.0
    #: Smallest factor the adaptive estimate may scale the position noise by once the relief
    #: sigma is at its floor (a navigation better than stated; 1 = never below the stated).
    noise_scale_min: float = 1.0
    #: Time constant of a Gauss-Markov bias, s (0 = the random walk).
    bias_time_constant_s: float = 0.0
    #: Correlation length of the navigation error along the track, m (0 = white; each ping's
    #: position variance is divided by min(1, distance moved / this length) in the update).
    navigation_correlation_m: float = 0.0
    #: The spline command holds its heading where the heading's one-sigma uncertainty exceeds
    #: this, deg (inf = never).
    max_heading_sigma_deg: float = math.inf
    #: How fast the spline command's heading may follow a change of the map under the vehicle
    #: (what it learns there, the return after a hold), deg/s; the map's own turn along the
    #: track passes (inf = no limit).
    max_heading_learning_deg_s: float = math.inf

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The setting names, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    def as_dict(self) -> dict[str, float | int | str | None]:
        """The settings as a plain mapping (JSON-ready)."""
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> FilterSettings:
        """A copy with ``changes`` applied; an unknown name raises :class:`SettingsError`."""
        unknown = sorted(set(changes) - set(self.names()))
        if unknown:
            raise SettingsError(
                f"unknown filter setting(s) {', '.join(unknown)}; valid: {', '.join(self.names())}"
            )
        return dataclasses.replace(self, **changes)

    def validated(self) -> FilterSettings:
        """``self`` after the Rust core's validation (raises InvalidInputError naming the
        setting once, its value and the rule)."""
        from seaspline._core import InvalidInputError, validate_filter_settings

        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            # The core's integers are u32: say its bound, not only ">= 0" (2026-12-24).
            if str(f.type) == "int" and not (isinstance(value, int) and 0 <= value <= U32_MAX):
                raise InvalidInputError(
                    f"{f.name} = {value} is out of range (must be an integer in 0..{U32_MAX})"
                )
        try:
            validate_filter_settings(self)
        except InvalidInputError as exc:
            # The binding leads with the setting's name, which the core's message already
            # starts with ("gate_chi2: gate_chi2 = -1 ..."): say it once.
            text = str(exc)
            name, sep, rest = text.partition(": ")
            if sep and rest.startswith(f"{name} = "):
                raise InvalidInputError(rest) from None
            raise
        return self

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> FilterSettings:
        """Settings from a mapping such as a saved ``config`` (unknown names are an error)."""
        return cls().replace(**dict(values))


#: The largest value of the core's integer settings (``u32`` in ``filter/config.rs``).
U32_MAX = 2**32 - 1

_KIND_WORDS = {int: "an integer", float: "a number", str: "a name"}


def parse_assignment(item: str, types: Mapping[str, type]) -> tuple[str, float | int | str]:
    """Parse one ``NAME=VALUE`` against ``types`` (name -> float, int or str).

    A number may be ``inf`` (the core says which settings allow it; the replay's and the
    screen's must be finite), never NaN. Raises :class:`SettingsError` naming the item: an
    unknown name (with the closest names and every valid one), a value of the wrong kind.
    """
    name, sep, text = item.partition("=")
    name = name.strip()
    if not sep or not name:
        raise SettingsError(f"--set {item!r}: expected NAME=VALUE")
    if name not in types:
        close = difflib.get_close_matches(name, list(types), n=3)
        hint = f" (did you mean {' or '.join(close)}?)" if close else ""
        raise SettingsError(f"--set {item!r}: unknown setting {name!r}{hint}; one of {', '.join(types)}")
    kind = types[name]
    try:
        value = kind(text.strip())
    except ValueError:
        raise SettingsError(
            f"--set {item!r}: must be {_KIND_WORDS.get(kind, kind.__name__)}, got {text.strip()!r}"
        ) from None
    if isinstance(value, float) and math.isnan(value):
        raise SettingsError(f"--set {item!r}: must be a number, got {text.strip()!r}")
    return name, value


def setting_types() -> dict[str, type]:
    """Each filter setting's value type for text parsing (float, int or str)."""
    out: dict[str, type] = {}
    for f in dataclasses.fields(FilterSettings):
        text = str(f.type)
        out[f.name] = int if text == "int" else str if "Literal" in text or "Name" in text else float
    return out


def apply_assignments(settings: FilterSettings, items: Iterable[str]) -> FilterSettings:
    """``settings`` with ``NAME=VALUE`` items applied and validated by the core."""
    types = setting_types()
    changes = dict(parse_assignment(item, types) for item in items)
    return settings.replace(**changes).validated()
