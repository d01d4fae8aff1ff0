"""Benchmarks of reading and preprocessing a recording: one 1-hour experiment of a real pair.

The experiment is ``rummy_pairs/one.txt.gz`` of the project's real-data folder
(``../shared/data`` beside the repository, or ``$LUREBOT_SIM_DATA``) when present;
otherwise a synthetic hour of a pair written in the same idTracker text format (gzip),
so the row always has a value; its note says which was measured.
"""

from __future__ import annotations

import gzip
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from lurebot_sim.timing import Row, median_time

SECTION = "trajectories (reading and preprocessing recordings)"


def real_data_dir() -> Path:
    """``$LUREBOT_SIM_DATA`` or ``../shared/data`` beside the repository."""
    env = os.environ.get("LUREBOT_SIM_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[2].parent / "shared" / "data"


def _synthetic_hour(path: Path) -> None:
    from lurebot_sim.trajectories.synthetic import random_walk_pair

    ep = random_walk_pair(3600.0, dt=1 / 30, substeps=1, seed=0)[0]
    px = np.empty_like(ep.positions)
    px[..., 0] = 780 + ep.positions[..., 0] / 0.00074
    px[..., 1] = 540 - ep.positions[..., 1] / 0.00074
    lines = ["X1\tY1\tProbId1\tX2\tY2\tProbId2"]
    lines += [f"{r[0, 0]:.2f}\t{r[0, 1]:.2f}\tNaN\t{r[1, 0]:.2f}\t{r[1, 1]:.2f}\tNaN" for r in px]
    path.write_bytes(gzip.compress(("\n".join(lines) + "\n").encode()))


def run(quick: bool = False) -> list[Row]:
    from lurebot_sim.trajectories import preprocess, read_trajectories

    real = real_data_dir() / "rummy_pairs" / "one.txt.gz"
    with tempfile.TemporaryDirectory() as d:
        if real.is_file():
            path, what = real, "real: rummy_pairs/one.txt.gz, 106 198 frames"
        else:
            path = Path(d) / "synthetic_hour.txt.gz"
            _synthetic_hour(path)
            what = "synthetic hour in idTracker format (the real data folder is absent)"
        reps = 1 if quick else 3
        holder = {}

        def read():
            holder["tr"] = read_trajectories(path, fps=30, verbose=False)

        t_read = median_time(read, repeats=reps, warmup=0)
        t_prep = median_time(lambda: preprocess(holder["tr"]), repeats=reps, warmup=0)
        c0 = time.process_time()
        preprocess(read_trajectories(path, fps=30, verbose=False))
        cpu = time.process_time() - c0
    return [Row("read one 1-hour idTracker experiment (gzip text, arena fit)", t_read, "s", what),
            Row("preprocess it (swaps, jumps, gaps, still fish, centroids, 0.12 s)", t_prep, "s", what),
            Row("read + preprocess, CPU time of this process", cpu, "s", "a shared machine inflates wall time more")]
