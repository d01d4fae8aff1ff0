"""Benchmarks of the analysis: the full analysis of 11 hours of a pair at 0.12 s, its memory peak,
and streaming an 11-hour 30 Hz episode to disk and back."""

from __future__ import annotations

import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from lurebot_sim.timing import Row, median_time

SECTION = "analysis (observables, bootstrap, episode files)"


def _pairs(hours: float, n_episodes: int, seed: int):
    from lurebot_sim.trajectories.synthetic import random_walk_pair

    return random_walk_pair(hours * 3600 / n_episodes, n_episodes=n_episodes, seed=seed, substeps=1)


def full_analysis(trajs, reference, n_boot: int = 1000):
    """Observables, correlations, PDFs, means/SD/quartiles with bootstrap SEs, the split-half
    baseline and H against a reference set with its floor, each bootstrap with ``n_boot`` resamples."""
    from lurebot_sim.analysis import ObservableSet, compare, split_half, summary_rows

    s = ObservableSet.from_trajectories(trajs, "bench")
    summary_rows({"bench": s}, n_boot=n_boot, seed=0)
    split_half(s, n_splits=100, seed=0)
    return compare(s, reference, n_boot=n_boot, seed=0)


def run(quick: bool = False) -> list[Row]:
    from lurebot_sim.analysis import ObservableSet
    from lurebot_sim.trajectories import EpisodeWriter, read_trajectories

    hours = 1.0 if quick else 11.0
    n_ep = 11
    trajs = _pairs(hours, n_ep, seed=1)
    reference = ObservableSet.from_trajectories(_pairs(hours, n_ep, seed=2), "reference")
    rows = []
    t = median_time(lambda: full_analysis(trajs, reference), repeats=1 if quick else 3, warmup=0 if quick else 1)
    rows.append(Row(f"full analysis, {hours:g} h of a pair at 0.12 s ({n_ep} episodes), 1000 resamples", t, "s",
                    "target <= 15 s for 11 h"))
    # CPU time of the same, which a machine shared with other jobs inflates far less than the wall time.
    cpu = []
    for _ in range(1 if quick else 3):
        c0 = time.process_time()
        full_analysis(trajs, reference)
        cpu.append(time.process_time() - c0)
    rows.append(Row(f"the same, CPU time of this process (median of {len(cpu)})", float(np.median(cpu)), "s",
                    "the floor (1000 partitions) included"))
    one = [type(trajs[0])(np.concatenate([tr.positions for tr in trajs]), trajs[0].dt, trajs[0].agents,
                          roles=trajs[0].roles)]
    t1 = median_time(lambda: full_analysis(one + one, reference), repeats=1, warmup=0)
    rows.append(Row(f"full analysis, 2 episodes of {hours:g} h each", t1, "s", "one long file per episode"))
    tracemalloc.start()
    full_analysis(trajs, reference)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rows.append(Row(f"memory peak of the full analysis ({hours:g} h)", peak / 2**20, "MiB",
                    "tracemalloc, beyond the input trajectories"))

    # The runner's scale: 4 agents at 30 Hz streamed in 1-minute chunks.
    n = int(hours * 3600 * 30)
    chunk = 1800
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "long.parquet"

        def write():
            w = EpisodeWriter(path, ["fish", "lure", "robot", "dli"], 1 / 30,
                              {"fish": "fish", "lure": "lure", "robot": "robot", "dli": "dli"}, yaw=True)
            for _ in range(n // chunk):
                # Fresh numbers per chunk, so compression sees data as varied as a real episode's.
                block = rng.uniform(-0.2, 0.2, (chunk, 4, 2))
                w.append(block, block[..., 0])
            w.close()

        t0 = time.perf_counter()
        write()
        tw = time.perf_counter() - t0
        size = path.stat().st_size
        t0 = time.perf_counter()
        read_trajectories(path)
        tr = time.perf_counter() - t0
    rows.append(Row(f"stream-write {hours:g} h, 4 agents at 30 Hz (+yaw)", tw, "s", f"file {size / 2**20:.0f} MiB"))
    rows.append(Row("read it back", tr, "s"))
    return rows
