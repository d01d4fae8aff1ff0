"""The fish's response to the lure in the 2019 ring corridor, twin against the real trials.

The group observables of :func:`lurebot_sim.calibration.ring_lure.behaviour_matrix` leave the lure out. These
are each fish's relation to the lure, every :data:`~lurebot_sim.calibration.ring_lure.STEP` seconds from
positions averaged over :data:`~lurebot_sim.calibration.ring_lure.SMOOTH` seconds (as the lure's own series):

- ``d_lure``: the fish–lure distance, m;
- ``align``: the cosine of the angle between the fish's heading and the lure's (both moving faster than
  1 cm/s): 1, the fish swims with the lure; -1, against it;
- ``ahead``: the fish's angle round the ring from the lure, positive in the lure's direction of motion (the
  lure moving faster than :data:`~lurebot_sim.calibration.ring_lure.STILL` about the centre): which side of
  the lure, ahead or behind, the fish swim;
- ``radial``: the fish's radius less the lure's, m: positive on the outer side of the lure.

A recording or an episode gives one series of each, every fish pooled. Two sets of them are compared by the
Hellinger distance of their pooled histograms; the floor of a distance is a permutation floor over the units
(trials or episodes): the units' labels shuffled between the two sets, every split (or 2 000 drawn when there
are more), its 95th percentile and the p-value of the observed distance. Tracking noise (about a millimetre)
is not added to the twin: these observables are of centimetres.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Sequence

import numpy as np

from lurebot_sim.analysis.compare import hellinger
from lurebot_sim.calibration.ring_lure import (FOLDERS, STILL, angular_velocity, experiment, first_run, histograms,
                                              resampled)

#: The observables and their bins (SI).
RESPONSE_BINS = {
    "d_lure": np.linspace(0.0, 0.6, 31),
    "align": np.linspace(-1.0, 1.0, 21),
    "ahead": np.linspace(-math.pi, math.pi, 37),
    "radial": np.linspace(-0.1, 0.1, 21),
}
RESPONSE_KEYS = tuple(RESPONSE_BINS)
#: Speed below which a heading is not defined, m/s.
MOVING = 0.01
#: Splits drawn for a permutation floor when there are more than this many.
MAX_SPLITS = 2000


def _sampled(traj, what: str):
    """The lure's index, the fish's indices, every agent's positions as the lure's series sees them
    (:func:`~lurebot_sim.calibration.ring_lure.resampled`; (T', N, 2)), and their step (s). Refuses a
    recording without one lure or without fish, naming ``what`` needed them."""
    roles = [traj.roles.get(a, "fish") for a in traj.agents]
    if roles.count("lure") != 1:
        raise ValueError(f"{what} needs one lure and fish; the agents' roles are {dict(zip(traj.agents, roles))}")
    fish = [i for i, r in enumerate(roles) if r == "fish"]
    if not fish:
        raise ValueError(f"{what} needs fish besides its lure; the agents are {traj.agents}")
    each = [resampled(np.asarray(traj.positions[:, i], float), float(traj.dt)) for i in range(len(roles))]
    return roles.index("lure"), fish, np.stack([q for q, _, _ in each], axis=1), each[0][1]


def response_series(traj) -> dict[str, np.ndarray]:
    """The fish's response to the lure in one recording or episode (a
    :class:`~lurebot_sim.trajectories.Trajectories` with one agent of role ``lure`` and at least one of role
    ``fish``; others, a robot, are left out). NaN positions stay NaN; samples before the lure first goes round
    the ring (:func:`~lurebot_sim.calibration.ring_lure.first_run`) are left out, as in the lure's series."""
    li, fish, q, h = _sampled(traj, "the fish's response")

    def track(i):  # the sampled positions and their central differences
        return q[1:-1, i], (q[2:, i] - q[:-2, i]) / (2 * h)

    lure, v_lure = track(li)
    r_lure = np.hypot(lure[:, 0], lure[:, 1])
    phi_lure = np.arctan2(lure[:, 1], lure[:, 0])
    omega = angular_velocity(lure, v_lure)
    keep = np.arange(len(lure)) >= first_run(omega, h)
    direction = np.where(np.abs(omega) > STILL, np.sign(omega), np.nan)
    s_lure = np.hypot(v_lure[:, 0], v_lure[:, 1])
    out = {key: [] for key in RESPONSE_KEYS}
    for i in fish:
        p, v = track(i)
        s = np.hypot(v[:, 0], v[:, 1])
        moving = (s > MOVING) & (s_lure > MOVING)
        with np.errstate(invalid="ignore", divide="ignore"):
            align = np.where(moving, (v * v_lure).sum(1) / (s * s_lure), np.nan)
        ahead = np.angle(np.exp(1j * (np.arctan2(p[:, 1], p[:, 0]) - phi_lure))) * direction
        values = {"d_lure": np.hypot(*(p - lure).T), "align": align, "ahead": ahead,
                  "radial": np.hypot(p[:, 0], p[:, 1]) - r_lure}
        for key, x in values.items():
            out[key].append(np.where(keep, x, np.nan))
    return {key: np.concatenate(v) for key, v in out.items()}


def permutation(a: Sequence[dict], b: Sequence[dict], seed: int = 0) -> dict:
    """The distance per observable between the pooled units ``a`` and ``b`` (each a :func:`response_series`),
    its mean over the observables, and the permutation floor of that mean (95th percentile over the splits of
    the units into two sets of the same sizes) with its p-value."""
    if not a or not b:
        raise ValueError(f"a comparison needs units on both sides; got {len(a)} and {len(b)}")
    units = [histograms([u], RESPONSE_BINS) for u in list(a) + list(b)]
    n, m = len(units), len(a)
    # Counts are whole numbers: one side's histogram is the total less the other's, exactly.
    total = {key: np.sum([u[key] for u in units], axis=0) for key in RESPONSE_KEYS}

    def mean_h(idx):
        ha = {key: np.sum([units[j][key] for j in idx], axis=0) for key in RESPONSE_KEYS}
        h = {key: float(hellinger(ha[key], total[key] - ha[key])) for key in RESPONSE_KEYS}
        return h, float(np.mean(list(h.values())))

    h, observed = mean_h(range(m))
    exhaustive = math.comb(n, m) <= MAX_SPLITS
    if exhaustive:  # the observed split is among them
        splits = itertools.combinations(range(n), m)
    else:  # drawn: the observed split counts once more, in the null and in its tail
        rng = np.random.default_rng(seed)
        splits = (tuple(rng.choice(n, m, replace=False)) for _ in range(MAX_SPLITS))
    null = np.array([mean_h(idx)[1] for idx in splits])
    extra = 0 if exhaustive else 1
    return {"h": h, "H": observed, "floor_p95": float(np.percentile(null, 95)),
            "p": float((np.sum(null >= observed - 1e-12) + extra) / (len(null) + extra)), "units": (len(a), len(b))}


def real_response(root, behaviour: str) -> list[dict]:
    """One :func:`response_series` per real trial of ``behaviour`` (the robot's track found from its dynamics)."""
    from lurebot_sim.trajectories.groups import read_trials

    if behaviour not in FOLDERS:
        raise ValueError(f"unknown behaviour {behaviour!r}; choose one of {tuple(FOLDERS)}")
    return [response_series(tr) for tr in read_trials(Path(root) / FOLDERS[behaviour], robot=True)]


def twin_response(behaviour: str, *, episodes: int, duration: float, seed: int, values: dict | None = None):
    """One :func:`response_series` per twin episode of ``behaviour``'s shipped file with 5 fish."""
    from lurebot_sim.runner.closed_loop import run_episodes
    from lurebot_sim.runner.seeds import episode_seed

    exp = experiment(behaviour, episodes=episodes, duration=duration, seed=seed, fish=5, values=values)
    out = []
    for e in run_episodes(exp, list(range(episodes)), [episode_seed(exp.seed, i) for i in range(episodes)]):
        if isinstance(e, BaseException):
            raise e
        out.append(response_series(e))
    return out


def response_matrix(root, *, episodes: int, duration: float, seed: int, values: dict | None = None) -> list[dict]:
    """The fish's response to the lure: for each behaviour the twin's against the real trials (side ``twin vs
    real``), and for each pair of behaviours the real trials' and the twin's between them (sides ``real`` and
    ``twin``), each row a :func:`permutation` comparison with its behaviours ``a``, ``b``."""
    real = {b: real_response(root, b) for b in FOLDERS}
    twin = {b: twin_response(b, episodes=episodes, duration=duration, seed=seed, values=values) for b in FOLDERS}
    rows = [{"side": "twin vs real", "a": b, "b": b, **permutation(real[b], twin[b], seed)} for b in FOLDERS]
    for side, units in (("real", real), ("twin", twin)):
        rows += [{"side": side, "a": a, "b": b, **permutation(units[a], units[b], seed)}
                 for a, b in itertools.combinations(FOLDERS, 2)]
    return rows


#: A sign change of the lure's angular velocity (each side faster than this, rad/s) within :data:`REVERSAL_GAP`
#: seconds is a reversal for :func:`reversal_context`.
REVERSAL_OMEGA = 0.1
REVERSAL_GAP = 3.0


def reversal_context(trajs) -> dict:
    """Where the fish are when the lure reverses, over recordings or episodes ``trajs`` (as
    :func:`response_series` takes them): at the last sample before each reversal, the fish's mean angle from the
    lure round the ring, positive in the lure's direction before it turns. Returns the reversals' count, that
    angle's mean over them (rad) and the share of reversals with the fish behind (a negative mean): a lure that
    turns back to fish it left behind turns with them behind; one whose turns ignore the fish, half the time."""
    angles = []
    for traj in trajs:
        lure, fish, q, h = _sampled(traj, "a reversal's context")
        phi = np.arctan2(q[..., 1], q[..., 0])
        omega = np.angle(np.exp(1j * (phi[2:, lure] - phi[:-2, lure]))) / (2 * h)
        with np.errstate(invalid="ignore"):
            sign = np.where(np.abs(omega) > REVERSAL_OMEGA, np.sign(omega), 0.0)
        moving = np.flatnonzero(sign != 0)
        for a, b in zip(moving[:-1], moving[1:]):
            if sign[a] == -sign[b] and (b - a) * h < REVERSAL_GAP:
                rel = np.angle(np.exp(1j * (phi[a + 1, fish] - phi[a + 1, lure]))) * sign[a]
                rel = rel[np.isfinite(rel)]
                if rel.size:
                    angles.append(float(rel.mean()))
    x = np.asarray(angles)
    return {"reversals": int(x.size), "mean_angle": float(x.mean()) if x.size else math.nan,
            "behind": float(np.mean(x < 0)) if x.size else math.nan}
