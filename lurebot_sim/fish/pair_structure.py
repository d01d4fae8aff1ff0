"""What a pair does beyond the six histograms: slow and fast samples, anti-aligned spells, heading reversals.

:func:`pair_structure` summarises pair episodes at the analysis step (recorded, or
simulated and observed like the recordings) with the kinematics of
:mod:`lurebot_sim.analysis` (heading from the velocity):

- ``V<4``, ``V>28``: shares of the agent-samples slower than 4 cm/s, faster than 28 cm/s;
- ``anti_aligned``: share of the pair samples with |φ| ≥ 120° (the two fish heading
  opposite ways), and of those, the share with both fish within 3 cm of the wall
  (``anti_aligned_at_wall``) and their median pair distance (``anti_aligned_d_median``, cm);
- ``reversals``: share of a fish's consecutive sample pairs whose heading turns by more
  than 120° in one step (0.12 s), and ``reversals_kept``: the share of those after which the
  fish still heads more than 90° away from its old heading 4 steps (0.48 s) later — a U-turn,
  not a one-sample flicker; ``reversal_speed`` the median speed of the fish at the last sample
  before a reversal (cm/s), ``reversal_theta_w`` its median |θ_w| there (deg; 90° = along the
  wall), ``partner_follows`` the share of reversals after which the partner heads more than 90°
  away from the turner's old heading 8 steps (0.96 s) later; ``reversals_slow``,
  ``reversals_fast``: the share of reversals among the steps whose slower sample is under
  4 cm/s, and among those whose slower sample is over 8 cm/s;
- ``anti_aligned_spell``: median duration of the spells of |φ| ≥ 120° (s);
- ``d_p10``, ``d_p50``, ``d_p90``: pair distance percentiles, cm.

``lurebot-sim pair-structure DATA... --fps 30 --calibration TOML --fold K``
prints them for the recordings (the fold's training and test experiments apart) and for the
fold's fitted fish and the same fit without U-turns, simulated and observed like the recordings.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from lurebot_sim import cliflags
from lurebot_sim.angles import wrap_angle
from lurebot_sim.constants import ANALYSIS_DT
from lurebot_sim.trajectories import Trajectories

#: A heading change larger than this in one analysis step is a reversal (rad).
REVERSAL = np.radians(120.0)
#: |φ| at least this is "anti-aligned" (rad).
ANTI_ALIGNED = np.radians(120.0)
#: Steps after a reversal at which it is checked to be kept, and at which the partner is checked to follow.
KEPT_STEPS = 4
FOLLOW_STEPS = 8


def pair_structure(episodes: Sequence[Trajectories]) -> dict[str, float]:
    """The summary described in the module docstring, pooled over pair ``episodes``."""
    from lurebot_sim.analysis.observables import kinematics, pair_angles
    from lurebot_sim.trajectories.preprocess import _runs
    from lurebot_sim.trajectories.resample import resample

    speeds, rw, d, phi = [], [], [], []
    n_steps = n_rev = n_kept = n_checked = n_follow_checked = n_follow = 0
    rev_speed, rev_theta, spells = [], [], []
    slow = [0, 0]
    fast = [0, 0]
    for ep in episodes:
        if len(ep.agents) != 2:
            raise ValueError(f"pair_structure needs pairs; an episode has agents {list(ep.agents)}")
        k = kinematics(resample(ep, ANALYSIS_DT))
        h = k["heading"]
        pa = pair_angles(k["positions"][:, 0], h[:, 0], k["positions"][:, 1], h[:, 1])
        speeds.append(k["speed"].ravel() * 100.0)
        rw.append(k["r_w"] * 100.0)
        d.append(pa["d"] * 100.0)
        phi.append(np.abs(pa["phi"]))
        turn = np.abs(wrap_angle(h[1:] - h[:-1]))
        ok = np.isfinite(turn)
        n_steps += int(ok.sum())
        rev = ok & (turn > REVERSAL)
        n_rev += int(rev.sum())
        t, j = np.nonzero(rev)  # the reversal is between samples t and t + 1
        later = t + KEPT_STEPS
        inside = later < len(h)
        after = np.abs(wrap_angle(h[later[inside], j[inside]] - h[t[inside], j[inside]]))
        seen = np.isfinite(after)
        n_checked += int(seen.sum())
        n_kept += int((after[seen] > 0.5 * np.pi).sum())
        later = t + FOLLOW_STEPS
        inside = later < len(h)
        partner = np.abs(wrap_angle(h[later[inside], 1 - j[inside]] - h[t[inside], j[inside]]))
        seen = np.isfinite(partner)
        n_follow_checked += int(seen.sum())
        n_follow += int((partner[seen] > 0.5 * np.pi).sum())
        v = k["speed"] * 100.0
        rev_speed.append(v[t, j])
        rev_theta.append(np.degrees(np.abs(k["theta_w"][t, j])))
        v_min = np.minimum(v[1:], v[:-1])
        for acc, sel in ((slow, ok & (v_min < 4.0)), (fast, ok & (v_min > 8.0))):
            acc[0] += int((rev & sel).sum())
            acc[1] += int(sel.sum())
        runs = _runs(np.isfinite(pa["phi"]) & (np.abs(pa["phi"]) >= ANTI_ALIGNED))
        spells.append(np.array([b - a for a, b in runs], dtype=int))
    v = np.concatenate(speeds)
    v = v[np.isfinite(v)]
    rw2, d, phi = np.concatenate(rw), np.concatenate(d), np.concatenate(phi)
    pair_ok = np.isfinite(d) & np.isfinite(phi) & np.isfinite(rw2).all(axis=1)
    rw2, d, phi = rw2[pair_ok], d[pair_ok], phi[pair_ok]
    anti = phi >= ANTI_ALIGNED
    at_wall = (rw2 < 3.0).all(axis=1)
    nan = float("nan")
    rev_speed, rev_theta, spells = np.concatenate(rev_speed), np.concatenate(rev_theta), np.concatenate(spells)
    return {
        "V<4": float(np.mean(v < 4.0)) if v.size else nan,
        "V>28": float(np.mean(v > 28.0)) if v.size else nan,
        "anti_aligned": float(anti.mean()) if anti.size else nan,
        "anti_aligned_at_wall": float(at_wall[anti].mean()) if anti.any() else nan,
        "anti_aligned_d_median": float(np.median(d[anti])) if anti.any() else nan,
        "reversals": n_rev / n_steps if n_steps else nan,
        "reversals_kept": n_kept / n_checked if n_checked else nan,
        "reversal_speed": float(np.nanmedian(rev_speed)) if rev_speed.size else nan,
        "reversal_theta_w": float(np.nanmedian(rev_theta)) if rev_theta.size else nan,
        "partner_follows": n_follow / n_follow_checked if n_follow_checked else nan,
        "reversals_slow": slow[0] / slow[1] if slow[1] else nan,
        "reversals_fast": fast[0] / fast[1] if fast[1] else nan,
        "anti_aligned_spell": float(np.median(spells)) * ANALYSIS_DT if spells.size else nan,
        "d_p10": float(np.percentile(d, 10)) if d.size else nan,
        "d_p50": float(np.percentile(d, 50)) if d.size else nan,
        "d_p90": float(np.percentile(d, 90)) if d.size else nan,
    }


def configure(ap) -> None:
    ap.add_argument("data", nargs="+", help="recorded pairs (files or folders, one experiment per file)")
    ap.add_argument("--fps", type=cliflags.positive, default=None,
                    help="frame rate of raw tracker files that do not record it")
    ap.add_argument("--calibration", required=True, help="a calibrate-fish TOML file with cross-validation folds")
    ap.add_argument("--fold", type=cliflags.nonneg, default=0, help="which of its folds (default 0)")
    ap.add_argument("--hours", type=cliflags.simulated("h"), default=2.0, help="simulated hours (default 2)")
    cliflags.add_seed(ap, 0)


def run(args) -> int:
    from pathlib import Path

    from lurebot_sim.fish import targets as cal
    from lurebot_sim.fish.params import BurstCoastParams

    from lurebot_sim.tables import read_toml

    with cliflags.naming("--calibration"):
        doc = read_toml(args.calibration)
    folds = doc.get("cross_validation", {}).get("fold", [])
    if not 0 <= args.fold < len(folds):
        raise ValueError(f"--fold {args.fold}: {args.calibration} has {len(folds)} fold(s)")
    fold = folds[args.fold]
    fitted = dataclasses.replace(BurstCoastParams.from_toml(args.calibration), **fold["fitted"])
    experiments = cal.load_experiments(args.data, fps=args.fps)
    observation = cal.Observation.of_experiments(experiments)
    test = set(fold["test"])
    rows = {
        f"recorded, training ({'+'.join(fold['train'])})": [e for x in experiments if x.name not in test for e in x.episodes],
        f"recorded, test ({'+'.join(fold['test'])})": [e for x in experiments if x.name in test for e in x.episodes],
        "fold's fitted fish": cal.simulate(fitted, args.hours, args.seed, observation=observation),
        "the same without U-turns": cal.simulate(dataclasses.replace(fitted, wall_uturn=0.0, wall_uturn_follow=0.0),
                                                 args.hours, args.seed, observation=observation),
    }
    stats = {label: pair_structure(eps) for label, eps in rows.items()}
    for i, label in enumerate(stats):
        print(f"  [{i}] {label}")
    print(f"{'':<24}" + "".join(f"{f'[{i}]':>9}" for i in range(len(stats))))
    for key in next(iter(stats.values())):
        print(f"{key:<24}" + "".join(f"{s[key]:9.3f}" for s in stats.values()))
    return 0
