"""``seaspline live --foxglove [PORT]``: the channels of ``seaspline export mcap`` served live
over the Foxglove WebSocket protocol (the ``foxglove-sdk`` server), loopback by default
(docs/live.md "Foxglove, live", docs/ros.md).

Nothing in the control loop waits on a client: ``log`` hands each message to the SDK's
per-client queue of ``message_backlog_size`` messages, which drops the oldest when a client
does not read (docs/decisions/33-foxglove-live.md); a channel nobody subscribes to is not even
built. The map mesh, the one costly message, is built on a worker thread from a queue of one
that drops.
"""

from __future__ import annotations

import logging
import math
import queue
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from seaspline.errors import FoxgloveLiveError
from seaspline.frames import camera_axis
from seaspline.frames import ros_quaternion_from_attitude as ros_q
from seaspline.io import foxglove_msgs as fx

log = logging.getLogger(__name__)
F64 = NDArray[np.float64]
HeightFn = Callable[[F64, F64], tuple[F64, F64]]

#: Default WebSocket port (Foxglove's).
DEFAULT_PORT = 8765
#: Vertices along a side of the live mesh (the export's is 150: building 150 x 150 took
#: 24 ms of Python here, 60 x 60 4 ms).
LIVE_MESH_MAX_SIDE = 60
#: Points per ``height`` call and vertices per build chunk on the mesh worker, which sleeps
#: between chunks so the loop thread gets the GIL within about one chunk (~0.2 ms).
MESH_CHUNK = 512


@dataclass
class FoxgloveLiveStats:
    """What the server did, counted on the loop's side."""

    pings: int = 0
    commands: int = 0
    #: Maps handed to the worker, published, and replaced in its queue of one before built.
    maps_queued: int = 0
    maps_published: int = 0
    maps_dropped: int = 0
    #: Maps not queued: the estimator has no ``height`` (the dense map) or no ping yet.
    maps_unsupported: int = 0
    #: Errors in the mesh worker (logged, survived).
    map_errors: int = 0


def _height_fn(estimator: Any) -> tuple[HeightFn, float] | None:
    """The ``height(east, north) -> (up, sigma)`` of a map and its lattice spacing, m: a
    :class:`~seaspline.replay.maps.WindowedMap` (``ReplayStep.f``) or a ``SplineTerrainMap``;
    None for the dense map (no height sigma without its covariance)."""
    core = getattr(estimator, "map", estimator)
    height = getattr(core, "height", None)
    spacing = getattr(core, "spacing_m", None)
    if height is None or spacing is None:
        return None
    return height, float(spacing)


def _port_free(host: str, port: int) -> bool:
    """Whether ``host:port`` can be bound (with SO_REUSEADDR, as the SDK's listener does)."""
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


class FoxgloveLive:
    """A Foxglove WebSocket server publishing the live loop's pings, commands and map.

    Parameters
    ----------
    port : int
        TCP port (0: any free one, see :attr:`port`).
    host : str
        Address to bind; loopback by default (``0.0.0.0`` exposes it to the vehicle's network).
    beams_body : array_like, optional
        The DVL's beam unit vectors (k, 3) in the body frame (x forward, y starboard, z down,
        as ``beam_vectors_body``), for ``/ros/dvl``; without them ``/ros/dvl`` is not published.
    map_interval_s : float
        At most one ``/map`` per this many seconds of ``map_surface``'s ``t_s``, s.
    message_backlog_size : int
        Messages buffered per client; the oldest data message is dropped when full.
    mesh_max_side : int
        Mesh vertices along a side.

    Notes
    -----
    The live loop (``seaspline.live.loop.LiveLoop.run``) calls, once per stepped ping, all
    from its own thread:

    1. after ``step.step(PingInput(...))``: ``ping(t_s, position, (heading, pitch, roll),
       directions, ranges, altitude_m=ping.altitude_m)`` with the ``PingInput``'s arrays;
    2. after the gate's decision and the send: ``command(t_s, cmd.heading_deg, tilt,
       cmd.heading_sigma_deg, cmd.normal, sent=not math.isnan(heading_out), reason=reason,
       tilt_sigma_deg=cmd.tilt_sigma_deg)`` (NaN heading and tilt when there is no valid
       command);
    3. ``map_surface(t_s, step.f)`` (rate-limited here: call it every ping);
    4. ``close()`` in the loop's ``finally``.

    Every call returns without waiting on a client; none raises for a client's doing.
    """

    def __init__(
        self,
        port: int = DEFAULT_PORT,
        host: str = "127.0.0.1",
        *,
        beams_body: ArrayLike | None = None,
        map_interval_s: float = 5.0,
        message_backlog_size: int = 1024,
        mesh_max_side: int = LIVE_MESH_MAX_SIDE,
    ) -> None:
        import foxglove

        self._ctx = foxglove.Context()
        try:
            self._server = foxglove.start_server(
                name="seaspline live",
                host=host,
                port=port,
                context=self._ctx,
                message_backlog_size=message_backlog_size,
            )
        except RuntimeError as exc:  # foxglove's FoxgloveError, e.g. "Address already in use"
            raise FoxgloveLiveError(f"Foxglove server on {host}:{port}: {exc}") from None
        self.host = host
        self.port: int = int(self._server.port)
        self.ch = fx.open_channels(self._ctx, fx.LIVE_COMMAND_SCHEMA)
        self.beams_body = None if beams_body is None else np.asarray(beams_body, dtype=float)
        self.map_interval_s = map_interval_s
        self.mesh_max_side = mesh_max_side
        self.stats = FoxgloveLiveStats()
        # The latest ping's pose, for the command's frames and arrows.
        self._position = np.full(3, np.nan)
        self._attitude_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._q: F64 | None = None
        self._track_min = np.full(2, np.inf)
        self._track_max = np.full(2, -np.inf)
        self._last_map_t_s = -math.inf
        self._maps: queue.Queue[tuple[int, HeightFn, float, F64, F64]] = queue.Queue(maxsize=1)
        self._stop = threading.Event()
        self._closed = False
        self._worker = threading.Thread(target=self._map_worker, name="foxglove-map", daemon=True)
        self._worker.start()

    @property
    def url(self) -> str:
        """``ws://host:port`` for Foxglove's "Open connection"."""
        return f"ws://{self.host}:{self.port}"

    def _q_vehicle(self) -> F64:
        """The last ping's orientation (x, y, z, w), computed once and only when published."""
        if self._q is None:
            h, pitch, roll = self._attitude_deg
            self._q = np.asarray(ros_q([h], [pitch], [roll])[0], dtype=float)
        return self._q

    def ping(
        self,
        t_s: float,
        position_enu_m: ArrayLike,
        attitude_deg: tuple[float, float, float],
        beam_directions_world: ArrayLike,
        ranges_m: ArrayLike,
        *,
        dvl_position_m: ArrayLike | None = None,
        altitude_m: float = math.nan,
    ) -> None:
        """Publish a ping: ``/vehicle/pose``, ``/tf`` (``world`` -> ``vehicle``), ``/dvl/beams``,
        ``/ros/vehicle/pose`` and ``/ros/dvl``.

        Parameters
        ----------
        t_s : float
            The ping's time (the loop's ``t_s``), s.
        position_enu_m : array_like
            Vehicle position (3,), ENU, m.
        attitude_deg : tuple of float
            (heading, pitch, roll), deg (compass heading, pitch nose up, roll starboard down).
        beam_directions_world : array_like
            Beam unit vectors (k, 3), world ENU.
        ranges_m : array_like
            Slant ranges (k,), m (NaN: no lock).
        dvl_position_m : array_like, optional
            The transducer's position (3,), m (default: the vehicle's).
        altitude_m : float
            The DVL's altitude, m, for ``/ros/dvl``.
        """
        p = np.asarray(position_enu_m, dtype=float)
        self._position, self._attitude_deg, self._q = p, attitude_deg, None
        if np.isfinite(p[:2]).all():
            np.minimum(self._track_min, p[:2], out=self._track_min)
            np.maximum(self._track_max, p[:2], out=self._track_max)
        self.stats.pings += 1
        t_ns = round(t_s * 1e9)
        ch = self.ch
        if ch.pose.has_sinks():
            ch.pose.log(fx.pose_in_frame(t_ns, p, self._q_vehicle()), log_time=t_ns)
        if ch.tf.has_sinks():
            ch.tf.log(fx.vehicle_transform(t_ns, p, self._q_vehicle()), log_time=t_ns)
        if ch.beams.has_sinks():
            dvl_p = p if dvl_position_m is None else dvl_position_m
            ch.beams.log(fx.beam_lines(t_ns, dvl_p, ranges_m, beam_directions_world), log_time=t_ns)
        ros_pose = ch.ros["/ros/vehicle/pose"]
        if ros_pose.has_sinks():
            ros_pose.log(fx.ros_pose_cdr(ch, t_ns, p, self._q_vehicle()), log_time=t_ns)
        ros_dvl = ch.ros["/ros/dvl"]
        # marine_acoustic_msgs/Dvl holds 4 beams (a DVL of more has its beams on /dvl/beams only).
        if self.beams_body is not None and len(self.beams_body) <= 4 and ros_dvl.has_sinks():
            ros_dvl.log(fx.ros_dvl_cdr(ch, t_ns, ranges_m, self.beams_body, altitude_m), log_time=t_ns)

    def command(
        self,
        t_s: float,
        heading_deg: float,
        tilt_deg: float,
        heading_sigma_deg: float,
        normal: ArrayLike | None,
        sent: bool,
        reason: str,
        *,
        tilt_sigma_deg: float = math.nan,
    ) -> None:
        """Publish the ping's command: ``/command`` (JSON, with ``sent`` and ``reason``) and,
        where heading and tilt are finite, ``/tf`` (``vehicle`` -> ``camera``),
        ``/command/arrows`` and ``/ros/command/camera_axis``, from the last :meth:`ping`'s pose.

        Parameters
        ----------
        t_s : float
            The ping's time, s.
        heading_deg, tilt_deg : float
            The command: compass heading and camera depression, deg (NaN: none).
        heading_sigma_deg : float
            One-sigma heading, deg.
        normal : array_like or None
            The terrain's upward unit normal (3,), ENU (None or NaN: no green arrow).
        sent : bool
            Whether it went to the vehicle.
        reason : str
            The gate's reason when not sent.
        tilt_sigma_deg : float
            One-sigma tilt, deg.
        """
        self.stats.commands += 1
        t_ns = round(t_s * 1e9)
        ch = self.ch
        valid = math.isfinite(heading_deg) and math.isfinite(tilt_deg)
        if ch.command.has_sinks():
            msg = fx.command_json(t_s, heading_deg, tilt_deg, heading_sigma_deg, tilt_sigma_deg, valid)
            msg["sent"], msg["reason"] = bool(sent), reason
            ch.command.log(msg, log_time=t_ns)
        if not valid:
            return
        if ch.tf.has_sinks():
            q_camera = fx.camera_quaternion(heading_deg, tilt_deg)
            ch.tf.log(fx.camera_transform(t_ns, self._q_vehicle(), q_camera), log_time=t_ns)
        axis_ch = ch.ros["/ros/command/camera_axis"]
        if ch.arrows.has_sinks() or axis_ch.has_sinks():
            axis = camera_axis(np.array([heading_deg]), np.array([tilt_deg]))[0]
            if ch.arrows.has_sinks() and np.isfinite(self._position).all():
                ch.arrows.log(fx.command_arrows(t_ns, self._position, axis, normal), log_time=t_ns)
            if axis_ch.has_sinks():
                axis_ch.log(fx.ros_axis_cdr(ch, t_ns, axis), log_time=t_ns)

    def map_surface(self, t_s: float, estimator: Any) -> bool:
        """Queue the map's mesh over the track so far plus 5 m, at most once per
        ``map_interval_s`` of ``t_s``; built and published on the worker thread (a map still
        queued is replaced, counted in ``stats.maps_dropped``).

        Parameters
        ----------
        t_s : float
            The ping's time, s.
        estimator : WindowedMap, SplineTerrainMap or None
            ``ReplayStep.f`` (None before the map starts; the dense map is not published).

        Returns
        -------
        bool
            Whether a mesh was queued.
        """
        if estimator is None or t_s - self._last_map_t_s < self.map_interval_s:
            return False
        if not self.ch.map.has_sinks():
            return False
        hf = _height_fn(estimator)
        if hf is None or not np.isfinite(self._track_min).all():
            self.stats.maps_unsupported += 1
            return False
        self._last_map_t_s = t_s
        job = (round(t_s * 1e9), hf[0], hf[1], self._track_min.copy(), self._track_max.copy())
        try:
            self._maps.put_nowait(job)
        except queue.Full:
            try:
                self._maps.get_nowait()
                self.stats.maps_dropped += 1
            except queue.Empty:
                pass
            try:
                self._maps.put_nowait(job)
            except queue.Full:  # the worker cannot have put one: the loop is the only producer
                self.stats.maps_dropped += 1
                return False
        self.stats.maps_queued += 1
        return True

    @property
    def maps_pending(self) -> int:
        """Meshes queued and not yet being built (0 or 1)."""
        return self._maps.qsize()

    def _map_worker(self) -> None:
        while not self._stop.is_set():
            try:
                job = self._maps.get(timeout=0.1)
            except queue.Empty:
                continue
            try:
                self._publish_map(*job)
                self.stats.maps_published += 1
            except Exception as exc:  # the worker must outlive a bad map; the loop never sees it
                self.stats.map_errors += 1
                log.warning("foxglove: map mesh not published: %s", exc)

    def _publish_map(self, t_ns: int, height: HeightFn, spacing_m: float, lo: F64, hi: F64) -> None:
        """Evaluate in chunks with a pause between them (the map's ``height`` holds the GIL)."""
        ee, nn = fx.mesh_grid(spacing_m, [lo[0], hi[0]], [lo[1], hi[1]], max_side=self.mesh_max_side)
        e, n = ee.ravel(), nn.ravel()
        z, s = np.empty(e.size), np.empty(e.size)
        for i in range(0, e.size, MESH_CHUNK):
            if self._stop.is_set():
                return
            zi, si = height(e[i : i + MESH_CHUNK], n[i : i + MESH_CHUNK])
            z[i : i + MESH_CHUNK], s[i : i + MESH_CHUNK] = zi, si
            time.sleep(0.0005)
        scene = fx.map_scene(t_ns, ee, nn, z.reshape(ee.shape), s.reshape(ee.shape))
        if not self._stop.is_set():
            self.ch.map.log(scene, log_time=t_ns)

    def close(self) -> None:
        """Stop the worker and the server (the port is free on return); idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._worker.join(timeout=5.0)
        self._server.stop()
        # The SDK's stop() returns before its runtime has dropped the listener (seen: a second
        # server on the port failed to bind right after, when other connections were closing).
        end = time.monotonic() + 5.0
        while not _port_free(self.host, self.port) and time.monotonic() < end:
            time.sleep(0.01)

    def __enter__(self) -> FoxgloveLive:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
