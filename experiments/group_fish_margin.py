"""The body margin of the calibrated group fish, chosen with its fitted values held and checked on held-out trials.

    python experiments/group_fish_margin.py [PRESET_TOML] [--data ../shared/data/groups/fish_only]

PRESET_TOML is a ``lurebot-sim calibrate-fish`` output on group trials with cross-validation (default: the shipped
``zebrafish_groups`` preset). For each fold it rebuilds the fold's fitted fish from the file's
``cross_validation.fold`` records, chooses ``body_margin`` from a grid on the fold's training trials (1 h simulated
each) and scores the fish with and without it on the fold's held-out trials (the calibration's evaluation: 2 h
and its seed, so the scores without the margin reproduce the file's). Then it chooses the margin on all trials for
the file's own ``[fish]``. docs/fish.md, "The fish's body at the wall", gives the shipped run's figures. It reads
the real trials, which are not part of the repository: their README in ``../shared/data/groups`` says where the
originals are published.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

from lurebot_sim.fish import targets
from lurebot_sim.fish.params import PRESET_FILES, BurstCoastParams
from lurebot_sim.tables import read_toml

GRID = (0.0, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8)
CHOICE_HOURS, CHOICE_SEED = 1.0, 11


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    shipped = Path(targets.__file__).with_name("presets") / PRESET_FILES["zebrafish_groups"]
    ap.add_argument("preset", nargs="?", default=str(shipped), help="calibrate-fish output TOML (default: %(default)s)")
    ap.add_argument("--data", default="../shared/data/groups/fish_only", help="the group trials it was fitted on")
    args = ap.parse_args(argv)
    path, data = Path(args.preset), Path(args.data)
    if not data.is_dir():
        print(f"error: --data {data}: no folder of group trials there", file=sys.stderr)
        return 2
    try:
        doc = read_toml(path)
        folds, fish = doc["cross_validation"]["fold"], doc["fish"]
        eval_hours, eval_seed = doc["calibration"]["eval_hours"], doc["calibration"]["eval_seed"]
    except (OSError, ValueError, KeyError) as exc:  # missing, not text, not TOML (read_toml), or not its tables
        print(f"error: {path}: not a cross-validated calibrate-fish output ({exc})", file=sys.stderr)
        return 2
    trials = {x.name: x for x in targets.load_experiments([data])}
    observation = targets.Observation.of_experiments(list(trials.values()))
    base = {k: fish[k] for k in ("neighbour_selection", "n_perceived")}

    def target(names):
        return targets.histograms([e for n in names for e in trials[n].episodes])

    def score(params, hist, hours, seed):
        return targets.distances(hist, targets.histograms(targets.simulate(params, hours, seed, observation=observation)))

    def choose(params, hist):
        by_margin = {m: score(dataclasses.replace(params, body_margin=m), hist, CHOICE_HOURS, CHOICE_SEED)["mean"]
                     for m in GRID}
        return min(by_margin, key=by_margin.get), by_margin

    rows = []
    for f in folds:
        params = BurstCoastParams.calovi2018(**base, **f["fitted"])
        m, by_margin = choose(params, target(f["train"]))
        test = target(f["test"])
        h0 = score(params, test, eval_hours, eval_seed)
        hm = score(dataclasses.replace(params, body_margin=m), test, eval_hours, eval_seed)
        rows.append((h0, hm))
        print(f"held out {'+'.join(f['test'])}: margin {m} cm (training H {by_margin[0.0]:.4f} at 0, {by_margin[m]:.4f}); "
              f"held-out H {h0['mean']:.3f} (the file's {f['h_calibrated']['mean']:.3f}) -> {hm['mean']:.3f}, "
              f"r_w {h0['r_w']:.3f} -> {hm['r_w']:.3f}", flush=True)
    for label, i in (("no margin", 0), ("margin chosen in each fold", 1)):
        means = [r[i]["mean"] for r in rows]
        per = " ".join(f"{k} {np.mean([r[i][k] for r in rows]):.3f}" for k in rows[0][i] if k != "mean")
        print(f"{label}: held-out mean H {np.mean(means):.4f} ± {np.std(means, ddof=1):.4f} (SD over folds); {per}")
    m, by_margin = choose(BurstCoastParams.from_toml(path), target(list(trials)))
    print("all trials, the file's [fish]: " + ", ".join(f"{k} {v:.4f}" for k, v in by_margin.items()) + f" -> {m} cm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
