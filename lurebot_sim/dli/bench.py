"""DLI benchmarks: per-agent-step cost at batch 1 vs batched (side by side), DLI-SP hours per second, training time."""

from __future__ import annotations

import time

import numpy as np

from lurebot_sim.timing import Row, paired_ratio

SECTION = "DLI (behaviour model)"

#: The published DLI-SP campaign: 16.6 hours of simulated pairs.
CAMPAIGN_HOURS = 16.6


def run(quick: bool = False) -> list[Row]:
    import torch

    # One thread: on a shared 2-core machine a second torch thread contends and can be many times slower.
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _run(quick)
    finally:
        torch.set_num_threads(before)


def _run(quick: bool) -> list[Row]:
    import torch

    from lurebot_sim.dli.model import load_weights
    from lurebot_sim.dli.rollout import DLIPredictor, simulate_dli_pairs

    threads = torch.get_num_threads()
    model = load_weights()
    pred = DLIPredictor(model, var_coef=1.0, seed=0)
    rng = np.random.default_rng(0)
    n = 64 if quick else 256
    k = np.arange(6)[:, None, None]
    start = rng.uniform(-0.1, 0.1, (1, n, 2))
    vel = rng.uniform(-0.1, 0.1, (1, n, 2))
    focal = (start + k * 0.12 * vel).transpose(1, 0, 2)
    neigh = focal[::-1].copy()

    def one_by_one():
        for i in range(n):
            pred.predict(focal[i], neigh[i])

    def batched():
        pred.predict(focal, neigh)

    ta, tb, ratio = paired_ratio(one_by_one, batched, repeats=3 if quick else 5)
    rows = [
        Row("predict, batch 1", ta / n * 1e6, "us/agent-step", f"{n} agents one call each; torch threads {threads}"),
        Row(f"predict, batch {n}", tb / n * 1e6, "us/agent-step", "the same agents in one call"),
        Row("batch-1 / batched", ratio, "x", "median of paired ratios"),
    ]
    # DLI-SP: many episodes stepped in one batch. The full size is the published campaign's length.
    episodes, minutes = (10, 1.0) if quick else (100, CAMPAIGN_HOURS * 60.0 / 100)
    t = time.perf_counter()
    simulate_dli_pairs(model, n_episodes=episodes, duration=minutes * 60.0, seed=0, var_coef=1.0)
    secs = time.perf_counter() - t
    hours = episodes * minutes / 60.0
    rows.append(Row("DLI-SP simulated", hours / secs, "h/s", f"{episodes} episodes x {minutes:.1f} min in one batch, "
                    f"{secs:.1f} s (one run)"))
    rows.append(Row(f"DLI-SP {CAMPAIGN_HOURS} h", CAMPAIGN_HOURS * secs / hours, "s",
                    "measured" if not quick else "extrapolated from the quick run; target <= 120 s"))
    tr = model.training
    if tr.get("train_seconds"):
        n_ep = tr.get("epochs_run", 0)
        rows.append(Row("training of the shipped weights", tr["train_seconds"] / 60.0, "min",
                        f"{n_ep} epochs, best {tr.get('best_epoch')}, {model.provenance.get('hours', '?')} h of "
                        f"{model.provenance.get('source', '?')} data, {model.provenance.get('torch_threads', '?')} thread(s); "
                        "recorded at training time"))
    return rows
