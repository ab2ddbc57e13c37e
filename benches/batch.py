"""``seaspline batch`` throughput: dives per minute on a LocalCluster of 1 and 2 worker
processes, and the overhead per task against ``seaspline run`` run directly (a fresh process
per dive, as a shell loop would), on short simulated dives."""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benches._timing import machine
from seaspline.batch.run import run_batch
from seaspline.sim.dive import SimConfig, simulate_dive

N_DIVES = 6
DURATION_S = 60.0
REPEAT = 3


def main() -> None:
    print(f"batch: {N_DIVES} soquel-4 dives of {DURATION_S:g} s simulated; {machine()}")
    with tempfile.TemporaryDirectory(prefix="seaspline-bench-batch-") as tmp:
        root = Path(tmp)
        archive = root / "archive"
        for seed in range(1, N_DIVES + 1):
            simulate_dive(
                SimConfig(site="soquel-4", seed=seed, duration_s=DURATION_S), archive / f"dive-{seed}"
            )
        direct = []
        for dive in sorted(archive.iterdir()):
            t0 = time.perf_counter()
            subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "seaspline.cli",
                    "run",
                    str(dive),
                    "--out",
                    str(root / "direct" / dive.name),
                ],
                check=True,
                capture_output=True,
            )
            direct.append(time.perf_counter() - t0)
        direct_s = statistics.median(direct)
        print(
            f"seaspline run, one process per dive: median {direct_s:.2f} s per dive "
            f"({60 / direct_s:.1f} dives/min)"
        )
        for workers in (1, 2):
            walls, task_s = [], []
            for k in range(REPEAT):
                report = run_batch(archive, root / f"batch-{workers}-{k}", workers=workers)
                assert report.count("done") == N_DIVES, report.lines()
                walls.append(report.wall_s)
                task_s += [o.seconds for o in report.outcomes]
            wall = statistics.median(walls)
            per_task = wall / N_DIVES
            print(
                f"batch run --workers {workers}: median wall {wall:.2f} s for {N_DIVES} dives "
                f"({N_DIVES / wall * 60:.1f} dives/min, x{direct_s / per_task:.2f} of seaspline run); "
                f"task on the worker median {statistics.median(task_s):.2f} s; "
                f"wall per dive {per_task:.2f} s, "
                f"{per_task - direct_s:+.2f} s vs seaspline run"
            )
