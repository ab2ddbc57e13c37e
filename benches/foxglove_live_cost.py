"""The loop-side cost of ``FoxgloveLive``'s calls (not a test; ``python -m benches.foxglove_live_cost``).

Per call of ``ping``, ``command`` and ``map_surface`` (median and p99, microseconds) with no
client, with a client subscribed to every channel and reading, and with one subscribed that
never reads (a 4 kB receive buffer). Pings are 8 Hz of ``t_s`` (a mesh of the unbounded map
every 5 s of it, i.e. every 40 pings), called every 5 ms of wall time so the mesh worker runs
between and during calls as it would.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import socket
import threading
import time
from typing import Any

import numpy as np

from seaspline._core import SplineTerrainMap
from seaspline.live.foxglove_live import FoxgloveLive

N = 1000
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def _client(url: str, port: int, read: bool, ready: threading.Event, stop: threading.Event) -> None:
    async def run() -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        if not read:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        sock.connect(("127.0.0.1", port))
        import websockets
        from websockets.typing import Subprotocol

        async with websockets.connect(
            url, subprotocols=[Subprotocol(p) for p in SUBPROTOCOLS], sock=sock, max_queue=1
        ) as ws:
            channels: list[dict[str, Any]] = []
            await ws.recv()  # serverInfo
            while len(channels) < 9:
                msg = json.loads(await ws.recv())
                channels += msg.get("channels", [])
            subs = [{"id": i, "channelId": c["id"]} for i, c in enumerate(channels)]
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            await asyncio.sleep(0.5)
            ready.set()
            while not stop.is_set():
                if read:
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(ws.recv(), 0.1)
                else:
                    await asyncio.sleep(0.1)

    try:
        asyncio.run(run())
    except Exception as exc:  # websockets' ConnectionClosed when the server stops first
        if not stop.is_set():
            raise
        del exc


def measure(mode: str, with_map: bool = True) -> dict[str, list[float]]:
    fg = FoxgloveLive(port=0)
    ready, stop = threading.Event(), threading.Event()
    th = None
    if mode != "no client":
        th = threading.Thread(target=_client, args=(fg.url, fg.port, mode == "reading", ready, stop))
        th.start()
        ready.wait(10.0)
    m = SplineTerrainMap(10.0, (0.0, 0.0), 12, plane_point=[0, 0, -20], plane_normal=[0.1, 0, 1])
    dirs = np.array([[0.38, 0.0, -0.92], [0.0, 0.38, -0.92], [-0.38, 0.0, -0.92], [0.0, -0.38, -0.92]])
    times: dict[str, list[float]] = {"ping": [], "command": [], "map_surface": [], "all three": []}
    try:
        for i in range(N):
            t_s = 1000.0 + i / 8.0
            p = np.array([0.5 * i, 0.1 * i, -15.0])
            t0 = time.perf_counter()
            fg.ping(t_s, p, (80.0, 2.0, -1.0), dirs, np.array([5.2, 5.1, np.nan, 5.0]), altitude_m=4.8)
            t1 = time.perf_counter()
            fg.command(t_s, 81.0, 30.0, 1.2, np.array([0.1, 0.0, 0.99]), True, "", tilt_sigma_deg=0.4)
            t2 = time.perf_counter()
            if with_map:
                fg.map_surface(t_s, m)
            t3 = time.perf_counter()
            times["ping"].append(t1 - t0)
            times["command"].append(t2 - t1)
            times["map_surface"].append(t3 - t2)
            times["all three"].append(t3 - t0)
            time.sleep(0.005)
        print(f"  {mode}: {fg.stats}")
    finally:
        stop.set()
        fg.close()
        if th is not None:
            th.join(5.0)
    return times


def main() -> None:
    for mode, with_map in (("no client", True), ("reading", True), ("never reads", True), ("reading", False)):
        times = measure(mode, with_map)
        line = ", ".join(
            f"{k} {np.median(v) * 1e6:.0f}/{np.percentile(v, 99) * 1e6:.0f}" for k, v in times.items()
        )
        print(f"{mode}{'' if with_map else ', no map'}: median/p99 us: {line}")


if __name__ == "__main__":
    main()
