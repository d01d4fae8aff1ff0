"""Policies for the twin in dm_control's style: ``policy(time_step) -> action`` (wheel-speed commands, m/s).

:class:`DLIPolicy` joins the DLI behaviour and the a-priori PID, as on the real
LureBot; :class:`GoalPolicy` drives the PID to a fixed goal or along a path (for
tests and step-response measurements). Anything else with the same call — a
hand-written law, an RL agent — can take their place; the twin only sees the
action. A policy drives ``n`` robots (the twin's, or every robot of a batch of
twins: :meth:`DLIPolicy.act`); it keeps, for the episode record, what it saw and
did on the last step (:attr:`Policy.record`, one value per robot), cumulative
fallback/saturation counts (:attr:`Policy.counts`) and a description of its
settings (:meth:`Policy.describe`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from lurebot_sim.controllers.dli_behaviour import DLIBehaviour, StepPredictor
from lurebot_sim.controllers.pid import BOBI_RATE, GoalPID, PIDConfig, PIDStep

#: A path: time (s) -> (goal (2,) m, desired speed m/s).
Path = Callable[[float], tuple[np.ndarray, float]]

#: Names of the per-step record, in a fixed order (every policy fills all of them).
RECORD_FIELDS = (
    "goal_x", "goal_y", "desired_speed", "v_cmd", "w_cmd", "left_cmd", "right_cmd",
    "distance_error", "angular_error", "rotating", "in_deadband", "pose_extrapolated",
    "v_saturated", "w_saturated", "dli_sample", "dli_goal_sent", "dli_rejected", "dli_fallback", "dli_rescuing",
)


def observed_pose(obs: Mapping[str, np.ndarray], key: str, n: int) -> np.ndarray:
    """Observation ``key`` as one row per agent of its first ``n`` numbers; errors name a missing key or a short
    value."""
    try:
        value = np.asarray(obs[key], dtype=float)
    except KeyError:
        raise KeyError(f"observation has no {key!r}; it has {sorted(obs)}") from None
    value = value.reshape(1, -1) if value.ndim < 2 else value
    if value.shape[-1] < n:
        raise ValueError(f"observation {key!r} must hold at least {n} numbers per agent; got {value!r}")
    return value[:, :n]


@dataclass(frozen=True)
class ObservationKeys:
    """Where a policy finds each pose in the observation dict; each is one row (x, y[, yaw]) per agent, m, rad."""

    robot: str = "robot_pose"
    focal: str = "lure_pose"
    neighbour: str = "fish_pose"


class Policy:
    """Common machinery of the policies of ``n`` robots: step clock, episode reset on the first step, record.

    :attr:`record` holds what the last step saw and did, one (n,) array per name of :data:`RECORD_FIELDS`.
    """

    def __init__(self, pid: PIDConfig | Sequence[PIDConfig], keys: ObservationKeys, n: int = 1):
        self.pid = GoalPID(pid, n=None if not isinstance(pid, PIDConfig) else n)
        self.n = self.pid.n
        self.keys = keys
        self._step = 0
        self.record: dict[str, np.ndarray] = {k: np.full(self.n, math.nan) for k in RECORD_FIELDS}

    @property
    def period(self) -> float:
        return self.pid.config.period

    @property
    def time(self) -> float:
        """Time of the step being handled, s (step index x control period)."""
        return self._step * self.period

    def reset(self, seed: int | None = None) -> None:
        self.pid.reset()
        self._step = 0

    @property
    def counts(self) -> dict[str, int]:
        """Counters summed over the robots."""
        return {k: int(v.sum()) for k, v in self.pid.counts.items()}

    def counts_of(self, i: int) -> dict[str, int]:
        return self.pid.counts_of(i)

    def reset_counts(self) -> None:
        self.pid.reset_counts()

    def describe(self, i: int = 0) -> dict[str, Any]:
        cfg = self.pid.configs[i]
        d = asdict(cfg)
        d["gains_bobi_at_30Hz"] = cfg.gains.to_bobi(BOBI_RATE)
        return {"policy": type(self).__name__, "pid": d}

    def _begin(self, time_step) -> Mapping[str, np.ndarray]:
        if time_step.first():
            self.reset()
        return time_step.observation

    def _finish(self, out: PIDStep, goal: np.ndarray, speed: np.ndarray) -> np.ndarray:
        r = self.record
        r["goal_x"], r["goal_y"] = goal[:, 0], goal[:, 1]
        r["desired_speed"] = speed
        r["v_cmd"], r["w_cmd"], r["left_cmd"], r["right_cmd"] = out.v, out.w, out.left, out.right
        r["distance_error"], r["angular_error"] = out.distance_error, out.angular_error
        r["rotating"], r["in_deadband"] = out.rotating.astype(float), out.in_deadband.astype(float)
        r["pose_extrapolated"] = out.extrapolated.astype(float)
        r["v_saturated"], r["w_saturated"] = out.v_saturated.astype(float), out.w_saturated.astype(float)
        self._step += 1
        return out.action


class GoalPolicy(Policy):
    """PID to a fixed goal, or along a path ``t -> (goal, desired speed)`` (every robot the same).

    goal_period : seconds between goal updates along a path (None: every step).
        The real goals come at the DLI's rate, and each new goal resets the PID,
        so following a path at 0.12 s exercises the law as the DLI does.
    """

    def __init__(self, goal=None, path: Path | None = None, pid: PIDConfig | None = None,
                 goal_period: float | None = None, keys: ObservationKeys = ObservationKeys(), n: int = 1):
        if (goal is None) == (path is None):
            raise ValueError("give exactly one of goal (a fixed point) or path (t -> (goal, speed))")
        if goal_period is not None and not (math.isfinite(goal_period) and goal_period > 0):
            raise ValueError(f"goal_period must be a positive number of seconds; got {goal_period!r}")
        super().__init__(pid if pid is not None else PIDConfig.position(), keys, n)
        self._goal = None if goal is None else np.asarray(goal, dtype=float).reshape(2)
        self._path = path
        self.goal_period = goal_period
        self._next_goal_time = 0.0
        self._current: tuple[np.ndarray | None, float] = (self._goal, 0.0)

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._next_goal_time = 0.0
        self._current = (self._goal, 0.0)

    def __call__(self, time_step) -> np.ndarray:
        obs = self._begin(time_step)
        t = self.time
        if self._path is not None and (self.goal_period is None or t >= self._next_goal_time - 1e-9):
            g, u = self._path(t)
            self._current = (np.asarray(g, dtype=float).reshape(2), float(u))
            if self.goal_period is not None:
                self._next_goal_time += self.goal_period
        goal, speed = self._current
        self.pid.set_goal(goal, speed)
        out = self.pid.step(observed_pose(obs, self.keys.robot, 3))
        r = self.record
        for k in ("dli_sample", "dli_goal_sent", "dli_rejected", "dli_fallback", "dli_rescuing"):
            r[k] = np.zeros(self.n)
        return self._finish(out, np.broadcast_to(goal, (self.n, 2)), np.full(self.n, speed))

    def describe(self, i: int = 0) -> dict[str, Any]:
        d = super().describe(i)
        d["goal"] = None if self._goal is None else self._goal.tolist()
        d["goal_period_s"] = self.goal_period
        return d


class DLIPolicy(Policy):
    """The LureBots' brain: the DLI behaviour picks where each lure should go, the a-priori PID drives its robot there.

    The behaviour reads each lure (``keys.focal``) and its neighbour, the fish
    (``keys.neighbour``), as the top camera sees them; the PID reads each robot
    (``keys.robot``) as the bottom camera sees it. Before the DLI has six samples
    (0.6 s at 0.12 s) there is no goal and the robots stand still.

    predictor : one :class:`~lurebot_sim.dli.rollout.DLIPredictor`, or one per robot (one network).
    pid, behaviour : one configuration, or one per robot.
    seed : seeds the behaviour's draws (one robot), or ``rngs``: one generator per robot.
    groups : which robots share a network call (:class:`DLIBehaviour`).
    neighbours, selection : a lure among a group of ``neighbours`` fish sees them all (:class:`DLIBehaviour`;
        :attr:`sees_group`: the loop gives :meth:`act` every fish, (n, K, 2)); 1: the fish nearest each lure.
    """

    def __init__(self, predictor: StepPredictor | Sequence[StepPredictor], pid=None, behaviour=None,
                 seed: int | None = None, keys: ObservationKeys = ObservationKeys(), rngs=None, groups=None,
                 n: int | None = None, neighbours: int = 1, selection: str = "closest"):
        n = n or (len(predictor) if isinstance(predictor, (list, tuple)) else
                  len(pid) if isinstance(pid, (list, tuple)) else
                  len(behaviour) if isinstance(behaviour, (list, tuple)) else 1)
        pid = pid if pid is not None else PIDConfig.apriori()
        super().__init__(pid if isinstance(pid, PIDConfig) else list(pid), keys, n)
        self.behaviour = DLIBehaviour.on_frames(predictor, behaviour, n, self.period, "the PID period", seed=seed,
                                                rngs=rngs, groups=groups, neighbours=neighbours, selection=selection)
        self.sees_group = self.behaviour.k > 1

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.behaviour.reset(None if seed is None else [np.random.default_rng(seed)])

    @property
    def counts(self) -> dict[str, int]:
        return {**super().counts, **{k: int(v.sum()) for k, v in self.behaviour.counts.items()}}

    def counts_of(self, i: int) -> dict[str, int]:
        return {**self.pid.counts_of(i), **self.behaviour.counts_of(i)}

    def reset_counts(self) -> None:
        super().reset_counts()
        self.behaviour.reset_counts()

    def describe(self, i: int = 0) -> dict[str, Any]:
        d = super().describe(i)
        d["behaviour"] = self.behaviour.describe(i)
        model = self.behaviour.model
        if hasattr(model, "describe"):
            d["dli"] = model.describe()
        return d

    def act(self, focal, neighbour, robot, active=None) -> np.ndarray:
        """One camera frame: the lures' and the fish's positions (n, 2) and the robots' poses (n, 3) as tracked
        (NaN: not seen); returns the (n, 2) wheel commands. ``active``: the robots still running (the others
        neither sample nor take a goal)."""
        beh = self.behaviour
        b = beh.update(self.time, focal, neighbour, active)
        r = self.record
        r["dli_sample"], r["dli_goal_sent"] = b["sample"].astype(float), b["sent"].astype(float)
        r["dli_rejected"], r["dli_fallback"] = b["rejected"].astype(float), b["fallback"].astype(float)
        r["dli_rescuing"] = beh.rescuing.astype(float)
        if beh.has_goal.any():
            self.pid.set_goal(beh.goal, beh.speed, mask=beh.has_goal if active is None else beh.has_goal & active)
        out = self.pid.step(robot)
        goal = np.where(beh.has_goal[:, None], beh.goal, math.nan)
        return self._finish(out, goal, np.where(beh.has_goal, beh.speed, math.nan))

    def __call__(self, time_step) -> np.ndarray:
        obs = self._begin(time_step)
        k = self.keys
        seen = (np.broadcast_to(observed_pose(obs, k.neighbour, 2)[None], (self.n, self.behaviour.k, 2))
                if self.sees_group else _neighbours(obs, k, self.n))
        return self.act(observed_pose(obs, k.focal, 2), seen, observed_pose(obs, k.robot, 3))


def _neighbours(obs, keys: ObservationKeys, n: int) -> np.ndarray:
    """Each robot's neighbour for the DLI: the fish nearest its lure (the pair's one fish)."""
    fish = observed_pose(obs, keys.neighbour, 2)
    if fish.shape[0] == 1:
        return np.broadcast_to(fish, (n, 2))
    lure = observed_pose(obs, keys.focal, 2)
    d = np.hypot(lure[:, None, 0] - fish[None, :, 0], lure[:, None, 1] - fish[None, :, 1])
    return fish[np.argmin(np.where(np.isnan(d), np.inf, d), axis=1)]


# --------------------------------------------------------------------------- paths

def circle_path(radius: float, speed: float, centre=(0.0, 0.0), phase: float = 0.0, clockwise: bool = False) -> Path:
    """A goal going round a circle at constant ``speed`` (m/s), starting at angle ``phase``."""
    if not (math.isfinite(radius) and radius > 0) or not (math.isfinite(speed) and speed >= 0):
        raise ValueError(f"circle_path needs radius > 0 and speed >= 0; got radius={radius!r}, speed={speed!r}")
    cx, cy = float(centre[0]), float(centre[1])
    sign = -1.0 if clockwise else 1.0
    omega = sign * speed / radius

    def path(t: float) -> tuple[np.ndarray, float]:
        a = phase + omega * t
        return np.array([cx + radius * math.cos(a), cy + radius * math.sin(a)]), speed

    return path


def line_path(start, end, speed: float) -> Path:
    """A goal moving from ``start`` to ``end`` at ``speed`` (m/s), then resting at ``end``."""
    a, b = np.asarray(start, dtype=float).reshape(2), np.asarray(end, dtype=float).reshape(2)
    length = float(np.hypot(*(b - a)))
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"line_path needs speed > 0; got {speed!r}")

    def path(t: float) -> tuple[np.ndarray, float]:
        s = min(speed * t, length)
        return a + (b - a) * (s / length if length > 0 else 0.0), (speed if s < length else 0.0)

    return path
