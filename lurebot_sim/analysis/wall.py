"""How a physically driven lure meets the wall: the goals it cannot reach, where it is held, its slips and stalls.

The lure's centre cannot come nearer the wall than its body's half-width (its
"reach"); a DLI trained on point-like fish asks for goals nearer than that, and
the robot, which runs on a plate under the whole tank, can follow them under
and beyond the wall while the wall holds the lure back. :func:`wall_contact`
measures that from episode records alone (DLI-BP episodes of the closed loop:
the agents ``lure`` and ``robot``, the extras ``goal``, ``dli_goal_sent``,
``slipped`` and ``coupled``), so it reads any record with those fields:

* goals: the share of the goals sent that lie within the reach of the wall
  (wall distance below ``body_radius``) and outside the arena;
* the lure *at the wall*: its wall distance at most ``body_radius + contact``;
  the share of time it is there, its speed there and away from it, the share
  of that time it is still (slower than ``still``: *stalled*) and coupled;
* the magnet (on the robot's axis, so at the robot's recorded position) while
  the lure is at the wall: its wall distance (quantiles; negative beyond the
  wall) and the share of that time it is farther out than the lure's centre
  can go (wall distance below ``body_radius``) or beyond the wall;
* the PID turning in place (the extra ``rotating``, where recorded) at and away from the wall;
* the lure *stranded*: at the wall and not coupled; how far the robot and the goal are from it then, and
  how often the robot comes within the magnet's capture radius of it; the spells without coupling;
* the lure *held* (at the wall and coupled): the magnet's wall distance then, and how often it is
  farther out than the lure can go (it pulls the lure into the wall);
* slips: how many, per minute, the share that start with the lure at the wall,
  and the lure's and the magnet's wall distances where they start (the sample
  before the step of the slip, as the record marks it).

Several episodes are pooled sample by sample (shares of the pooled time, quantiles
of the pooled samples). Walls are each episode's own (:attr:`Trajectories.walls`).
"""

from __future__ import annotations

import math
from typing import Iterable

import numpy as np

from lurebot_sim.analysis.observables import velocities
from lurebot_sim.trajectories import Trajectories

#: The extras :func:`wall_contact` reads (the closed loop's episode record).
NEEDED_EXTRAS = ("goal", "dli_goal_sent", "slipped", "coupled")


def _series(traj: Trajectories, lure: str, robot: str) -> dict[str, np.ndarray]:
    missing = [k for k in NEEDED_EXTRAS if k not in traj.extra]
    if missing:
        raise KeyError(f"the episode record has no extra {missing}; wall_contact needs {list(NEEDED_EXTRAS)} "
                       f"(it has {sorted(traj.extra)})")
    if np.ndim(traj.extra["goal"]) != 2:
        raise ValueError(f"wall_contact reads an episode of one lure-robot pair; extra['goal'] has shape "
                         f"{np.shape(traj.extra['goal'])} (an episode of several pairs has a pair axis)")
    walls = traj.walls
    p = traj.positions[:, traj.agent_index(lure)]
    m = traj.positions[:, traj.agent_index(robot)]
    v = velocities(p, traj.dt)
    sent = np.asarray(traj.extra["dli_goal_sent"], float) == 1.0
    goal = np.asarray(traj.extra["goal"], float)
    goals = goal[sent]
    coupled = np.asarray(traj.extra["coupled"], float) == 1.0
    edges = np.diff(np.r_[0, (~coupled).astype(int), 0])
    spells = (np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)) * traj.dt
    return {"robot_lure": np.hypot(p[:, 0] - m[:, 0], p[:, 1] - m[:, 1]),
            "goal_lure": np.hypot(p[:, 0] - goal[:, 0], p[:, 1] - goal[:, 1]), "spells": spells,"lure_rw": walls.distance(p), "magnet_rw": walls.distance(m), "speed": np.hypot(v[:, 0], v[:, 1]),
            "goal_rw": walls.distance(goals), "slipped": np.asarray(traj.extra["slipped"], float) == 1.0,
            "coupled": coupled, "dt": np.full(p.shape[0], traj.dt),
            "rotating": (np.asarray(traj.extra["rotating"], float) == 1.0) if "rotating" in traj.extra
            else np.full(p.shape[0], False)}


def _share(mask: np.ndarray, of: np.ndarray | None = None) -> float:
    of = np.ones_like(mask, bool) if of is None else of
    n = int(of.sum())
    return float((mask & of).sum() / n) if n else math.nan


def _mean(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else math.nan


def _quantiles(x: np.ndarray, q=(10, 50, 90)) -> list[float]:
    x = x[np.isfinite(x)]
    return [float(v) for v in np.percentile(x, q)] if x.size else [math.nan] * len(q)


def wall_contact(trajs: Trajectories | Iterable[Trajectories], body_radius: float, *, contact: float = 0.001,
                 still: float = 0.005, capture: float | None = None, lure: str = "lure",
                 robot: str = "robot") -> dict[str, float | int]:
    """The lure at the wall in one episode or several pooled (module docstring); a JSON-ready dict.

    body_radius : m, the lure's body half-width: the nearest its centre comes to a wall (the twin's hull,
        ``assets/mjcf/lure.xml``).
    contact : m, how much farther than ``body_radius`` from the wall still counts as at the wall.
    still : m/s, a lure slower than this is still (the analysis's stopped lure, docs/control.md: 0.5 cm/s).
    capture : m, the magnet's capture radius (default: the episodes' ``metadata["capture_radius_m"]``, which the
        closed loop records; NaN figures without either).

    Keys: ``duration_s``; ``goals``, ``goals_within_reach``, ``goals_outside``; ``at_wall``,
    ``stalled`` (shares of the time), ``stalled_at_wall`` (share of the time at the wall), ``speed_mean``,
    ``speed_at_wall``, ``speed_away`` (m/s), ``coupled_at_wall``, ``coupled_away``; ``magnet_rw_p10``,
    ``_p50``, ``_p90`` (m, while the lure is at the wall), ``magnet_beyond_reach``, ``magnet_beyond_wall``
    (shares of the time at the wall); ``held`` (share of the time the lure is at the wall and coupled: the
    magnet holds it against the wall), ``held_magnet_rw_p10``, ``_p50``, ``_p90`` (m) and
    ``held_magnet_beyond_reach`` (share of that time); ``slips``, ``slips_per_min``, ``slips_at_wall`` (share),
    ``slip_lure_rw_p50``, ``slip_magnet_rw_p50`` (m); ``rotating_at_wall``, ``rotating_away`` (the PID turning in
    place, shares of the time at and away from the wall; NaN unless every record has ``rotating``).
    """
    if not (isinstance(body_radius, (int, float)) and math.isfinite(body_radius) and body_radius > 0):
        raise ValueError(f"body_radius {body_radius!r} m: must be a positive number")
    for name, x in (("contact", contact), ("still", still)):
        if not (isinstance(x, (int, float)) and math.isfinite(x) and x >= 0):
            raise ValueError(f"{name} {x!r}: must be a number >= 0")
    trajs = [trajs] if isinstance(trajs, Trajectories) else list(trajs)
    if not trajs:
        raise ValueError("wall_contact needs at least one episode")
    if capture is None:
        caps = {t.metadata.get("capture_radius_m") for t in trajs}
        capture = float(caps.pop()) if len(caps) == 1 and None not in caps else math.nan
    elif not (isinstance(capture, (int, float)) and math.isfinite(capture) and capture > 0):
        raise ValueError(f"capture {capture!r} m: must be a positive number")
    parts = [_series(t, lure, robot) for t in trajs]
    s = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    at = s["lure_rw"] <= body_radius + contact
    speed, mrw, slip = s["speed"], s["magnet_rw"], s["slipped"]
    still_ = np.isfinite(speed) & (speed < still)
    duration = float(s["dt"].sum())
    q = _quantiles(mrw[at])
    held = at & s["coupled"]
    qh = _quantiles(mrw[held])
    grw = s["goal_rw"]
    rotating = all("rotating" in t.extra for t in trajs)
    stranded = at & ~s["coupled"]
    spells = s["spells"]
    return {
        "duration_s": duration,
        "goals": int(grw.size),
        "goals_within_reach": _share(grw < body_radius) if grw.size else math.nan,
        "goals_outside": _share(grw < 0.0) if grw.size else math.nan,
        "at_wall": _share(at),
        "stalled": _share(at & still_),
        "stalled_at_wall": _share(still_, at),
        "speed_mean": _mean(speed),
        "speed_at_wall": _mean(speed[at]),
        "speed_away": _mean(speed[~at]),
        "coupled_at_wall": _share(s["coupled"], at),
        "coupled_away": _share(s["coupled"], ~at),
        "magnet_rw_p10": q[0], "magnet_rw_p50": q[1], "magnet_rw_p90": q[2],
        "magnet_beyond_reach": _share(mrw < body_radius, at),
        "magnet_beyond_wall": _share(mrw < 0.0, at),
        "held": _share(held),
        "held_magnet_rw_p10": qh[0], "held_magnet_rw_p50": qh[1], "held_magnet_rw_p90": qh[2],
        "held_magnet_beyond_reach": _share(mrw < body_radius, held),
        "slips": int(slip.sum()),
        "slips_per_min": float(slip.sum() / (duration / 60.0)) if duration > 0 else math.nan,
        "slips_at_wall": _share(at, slip),
        "slip_lure_rw_p50": _quantiles(s["lure_rw"][slip], (50,))[0],
        "slip_magnet_rw_p50": _quantiles(mrw[slip], (50,))[0],
        "rotating_at_wall": _share(s["rotating"], at) if rotating else math.nan,
        "rotating_away": _share(s["rotating"], ~at) if rotating else math.nan,
        "stranded": _share(stranded),
        "stranded_robot_lure_p50": _quantiles(s["robot_lure"][stranded], (50,))[0],
        "stranded_goal_lure_p50": _quantiles(s["goal_lure"][stranded], (50,))[0],
        "stranded_robot_near": _share(s["robot_lure"] <= capture, stranded) if math.isfinite(capture) else math.nan,
        "decoupled_spell_p50_s": _quantiles(spells, (50,))[0],
        "decoupled_spell_mean_s": _mean(spells),
    }
