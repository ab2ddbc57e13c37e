"""A simulated multibeam echosounder: an across-track fan of rays ray-cast exactly against the
truth terrain, with the sensor's own noise, stored as a dive's range sensor
(:mod:`seaspline.io.sensors`).

The rays are those a real importer builds: origin and directions from the *recorded*
navigation and attitude (``samples.csv``'s pose plus the lever arm), ranges from the *true*
pose, so the navigation's and the attitude's errors reach the rays as they do on a vehicle.
The noise: each ray's pointing is off by a random angle of sigma ``noise.angle_deg`` (the
ray is cast along the perturbed direction, stored along the nominal one), and its range by
sigma sqrt(range_m^2 + (range_frac r)^2). ``sigma_m`` is the noise model's
(:meth:`~seaspline.io.sensors.SensorNoise.sigma_m`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from seaspline._core import HeightGrid
from seaspline.errors import SettingsError
from seaspline.frames import beam_directions_world, lever_arm_world
from seaspline.io.sensors import SensorData, SensorMeta, SensorNoise

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class MultibeamConfig:
    """A multibeam's fan and mounting.

    ``n_beams`` rays spread evenly over ``swath_deg`` across track (body frame: forward,
    starboard, down; 0 deg is straight down, positive to starboard), pinging with the samples
    (one ping per pose). Ranges beyond ``max_range_m`` and a share ``dropout_prob`` of the rays
    give no sounding (NaN).
    """

    n_beams: int = 256
    swath_deg: float = 130.0
    lever_arm_body_m: tuple[float, float, float] = (0.2, 0.0, 0.35)
    #: A 400 kHz survey multibeam's order: 2 cm plus 0.1% of the range, 0.1 deg pointing.
    noise: SensorNoise = field(default_factory=lambda: SensorNoise(0.02, 0.001, 0.1))
    max_range_m: float = 100.0
    dropout_prob: float = 0.01
    sensor_id: str = "mb0"

    def __post_init__(self) -> None:
        if self.n_beams < 1:
            raise SettingsError(f"a multibeam needs at least one beam, got n_beams={self.n_beams}")
        if not 0.0 <= self.swath_deg < 180.0:
            raise SettingsError(f"swath_deg must be in [0, 180), got {self.swath_deg}")

    def beams_body(self) -> F64:
        """Unit ray vectors (n_beams, 3) in the body frame (forward, starboard, down)."""
        half = math.radians(self.swath_deg) / 2.0
        angle = np.linspace(-half, half, self.n_beams) if self.n_beams > 1 else np.zeros(1)
        return np.column_stack([np.zeros_like(angle), np.sin(angle), np.cos(angle)])

    def meta(self, source: dict[str, object] | None = None) -> SensorMeta:
        """The sensor's ``dive.json`` entry."""
        return SensorMeta(
            id=self.sensor_id,
            kind="multibeam",
            file=f"sensors/{self.sensor_id}.npz",
            lever_arm_body_m=self.lever_arm_body_m,
            noise=self.noise,
            source=source or {"simulated": True, "n_beams": self.n_beams, "swath_deg": self.swath_deg},
        )


def parse_multibeam(spec: str) -> MultibeamConfig:
    """``simulate --multibeam``'s ``N_BEAMS[,SWATH_DEG]`` as a :class:`MultibeamConfig`.

    Raises
    ------
    SettingsError
        When it is not one or two numbers, or they are out of range (the message quotes it).
    """
    parts = [p.strip() for p in spec.split(",")]
    try:
        if len(parts) not in (1, 2):
            raise ValueError
        n_beams = int(parts[0])
        swath = float(parts[1]) if len(parts) == 2 else MultibeamConfig.swath_deg
    except ValueError:
        raise SettingsError(
            f"--multibeam {spec!r}: give N_BEAMS or N_BEAMS,SWATH_DEG, e.g. 256 or 256,130"
        ) from None
    try:
        return MultibeamConfig(n_beams=n_beams, swath_deg=swath)
    except SettingsError as exc:
        raise SettingsError(f"--multibeam {spec!r}: {exc}") from None


def _perturbed(directions: F64, sigma_rad: float, rng: np.random.Generator) -> F64:
    """``directions`` (..., 3) each turned by a small random angle (sigma per axis across the
    ray), renormalised."""
    if sigma_rad <= 0.0:
        return directions
    # Two unit vectors across each ray.
    helper = np.where(np.abs(directions[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    a = np.cross(directions, helper)
    a /= np.linalg.norm(a, axis=-1, keepdims=True)
    b = np.cross(directions, a)
    shape = (*directions.shape[:-1], 1)
    d = directions + sigma_rad * (rng.standard_normal(shape) * a + rng.standard_normal(shape) * b)
    return np.asarray(d / np.linalg.norm(d, axis=-1, keepdims=True))


def simulate_multibeam(
    cfg: MultibeamConfig,
    grid: HeightGrid,
    t_s: F64,
    true_pose: tuple[F64, F64, F64, F64],
    recorded_pose: tuple[F64, F64, F64, F64],
    rng: np.random.Generator,
) -> SensorData:
    """The multibeam's pings at the sample times ``t_s`` (n,).

    Parameters
    ----------
    cfg : MultibeamConfig
    grid : HeightGrid
        The truth terrain.
    t_s : (n,) array
        Ping times, s.
    true_pose, recorded_pose : (position (n, 3) ENU m, heading, pitch, roll (n,) deg)
        The vehicle's true pose (the rays are cast from it) and its recorded one (the rays are
        stored in it).
    rng : numpy Generator
        Its own stream: drawing here changes nothing else of the dive.
    """
    body = cfg.beams_body()
    k = len(body)
    pos_t, h_t, p_t, r_t = true_pose
    pos_r, h_r, p_r, r_r = recorded_pose
    origin_true = pos_t + lever_arm_world(h_t, p_t, r_t, cfg.lever_arm_body_m)
    dirs_true = _perturbed(beam_directions_world(h_t, p_t, r_t, body), math.radians(cfg.noise.angle_deg), rng)
    n = len(t_s)
    true_m = np.asarray(
        grid.ray_cast(np.repeat(origin_true, k, axis=0), dirs_true.reshape(-1, 3), cfg.max_range_m)
    ).reshape(n, k)
    range_sigma = np.sqrt(cfg.noise.range_m**2 + (cfg.noise.range_frac * np.nan_to_num(true_m)) ** 2)
    ranges = true_m + range_sigma * rng.standard_normal((n, k))
    ranges[rng.uniform(size=(n, k)) < cfg.dropout_prob] = np.nan
    ranges[~(ranges > 0.0)] = np.nan
    origin = pos_r + lever_arm_world(h_r, p_r, r_r, cfg.lever_arm_body_m)
    dirs = beam_directions_world(h_r, p_r, r_r, body)
    return SensorData(
        cfg.sensor_id,
        np.asarray(t_s, dtype=float),
        np.asarray(origin, dtype=float),
        np.asarray(dirs, dtype=float),
        np.asarray(ranges, dtype=float),
        np.asarray(cfg.noise.sigma_m(ranges), dtype=float),
    )
