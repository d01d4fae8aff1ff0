"""Policies for the twin in dm_control's style: ``policy(time_step) -> action`` (wheel-speed commands, m/s).

:class:`DLIPolicy` joins the DLI behaviour and the a-priori PID, as on the real
LureBot; :class:`GoalPolicy` drives the PID to a fixed goal or along a path (for
tests and step-response measurements). Anything else with the same call — a
hand-written law, an RL agent — can take their place; the twin only sees the
action. Each policy keeps, for the episode record, what it saw and did on the
last step (:attr:`Policy.record`), cumulative fallback/saturation counts
(:attr:`Policy.counts`) and a description of its settings (:meth:`Policy.describe`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Callable, Mapping

import numpy as np

from lurebot_sim.controllers.dli_behaviour import BehaviourConfig, DLIBehaviour, StepPredictor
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
    """The first ``n`` numbers of observation ``key``; errors name a missing key or a short value."""
    try:
        value = np.asarray(obs[key], dtype=float).reshape(-1)
    except KeyError:
        raise KeyError(f"observation has no {key!r}; it has {sorted(obs)}") from None
    if value.size < n:
        raise ValueError(f"observation {key!r} must hold at least {n} numbers; got {value!r}")
    return value[:n]


@dataclass(frozen=True)
class ObservationKeys:
    """Where a policy finds each pose in the observation dict; each is (x, y[, yaw]) in m, rad."""

    robot: str = "robot_pose"
    focal: str = "lure_pose"
    neighbour: str = "fish_pose"


class Policy:
    """Common machinery: step clock, episode reset on the first step, per-step record."""

    def __init__(self, pid: PIDConfig, keys: ObservationKeys):
        self.pid = GoalPID(pid)
        self.keys = keys
        self._step = 0
        self.record: dict[str, float] = {k: math.nan for k in RECORD_FIELDS}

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
        return dict(self.pid.counts)

    def reset_counts(self) -> None:
        self.pid.reset_counts()

    def describe(self) -> dict[str, Any]:
        cfg = self.pid.config
        d = asdict(cfg)
        d["gains_bobi_at_30Hz"] = cfg.gains.to_bobi(BOBI_RATE)
        return {"policy": type(self).__name__, "pid": d}

    def _pose(self, obs: Mapping[str, np.ndarray], key: str, n: int) -> np.ndarray:
        return observed_pose(obs, key, n)

    def _begin(self, time_step) -> Mapping[str, np.ndarray]:
        if time_step.first():
            self.reset()
        return time_step.observation

    def _finish(self, out: PIDStep, goal, speed: float) -> np.ndarray:
        r = self.record
        r["goal_x"], r["goal_y"] = (math.nan, math.nan) if goal is None else (float(goal[0]), float(goal[1]))
        r["desired_speed"] = speed
        r["v_cmd"], r["w_cmd"], r["left_cmd"], r["right_cmd"] = out.v, out.w, out.left, out.right
        r["distance_error"], r["angular_error"] = out.distance_error, out.angular_error
        r["rotating"], r["in_deadband"] = float(out.rotating), float(out.in_deadband)
        r["pose_extrapolated"] = float(out.extrapolated)
        r["v_saturated"], r["w_saturated"] = float(out.v_saturated), float(out.w_saturated)
        self._step += 1
        return out.action


class GoalPolicy(Policy):
    """PID to a fixed goal, or along a path ``t -> (goal, desired speed)``.

    goal_period : seconds between goal updates along a path (None: every step).
        The real goals come at the DLI's rate, and each new goal resets the PID,
        so following a path at 0.12 s exercises the law as the DLI does.
    """

    def __init__(self, goal=None, path: Path | None = None, pid: PIDConfig | None = None,
                 goal_period: float | None = None, keys: ObservationKeys = ObservationKeys()):
        if (goal is None) == (path is None):
            raise ValueError("give exactly one of goal (a fixed point) or path (t -> (goal, speed))")
        if goal_period is not None and not (math.isfinite(goal_period) and goal_period > 0):
            raise ValueError(f"goal_period must be a positive number of seconds; got {goal_period!r}")
        super().__init__(pid if pid is not None else PIDConfig.position(), keys)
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
        out = self.pid.step(self._pose(obs, self.keys.robot, 3))
        r = self.record
        r["dli_sample"] = r["dli_goal_sent"] = r["dli_rejected"] = r["dli_fallback"] = r["dli_rescuing"] = 0.0
        return self._finish(out, goal, speed)

    def describe(self) -> dict[str, Any]:
        d = super().describe()
        d["goal"] = None if self._goal is None else self._goal.tolist()
        d["goal_period_s"] = self.goal_period
        return d


class DLIPolicy(Policy):
    """The LureBot's brain: the DLI behaviour picks where the lure should go, the a-priori PID drives the robot there.

    The behaviour reads the lure (``keys.focal``) and the fish (``keys.neighbour``)
    as the top camera sees them; the PID reads the robot (``keys.robot``) as the
    bottom camera sees it. Before the DLI has six samples (0.6 s at 0.12 s) there
    is no goal and the robot stands still.
    """

    def __init__(self, predictor: StepPredictor, pid: PIDConfig | None = None,
                 behaviour: BehaviourConfig | None = None, seed: int | None = None,
                 keys: ObservationKeys = ObservationKeys()):
        super().__init__(pid if pid is not None else PIDConfig.apriori(), keys)
        self.behaviour = DLIBehaviour(predictor, behaviour, np.random.default_rng(seed))
        if not math.isclose(self.behaviour.config.frame_period, self.period, rel_tol=1e-9):
            raise ValueError(f"the behaviour's frame_period ({self.behaviour.config.frame_period} s) must equal "
                             f"the PID period ({self.period} s): both run on camera frames")

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.behaviour.reset(None if seed is None else np.random.default_rng(seed))

    @property
    def counts(self) -> dict[str, int]:
        return {**self.pid.counts, **self.behaviour.counts}

    def reset_counts(self) -> None:
        super().reset_counts()
        self.behaviour.reset_counts()

    def describe(self) -> dict[str, Any]:
        d = super().describe()
        d["behaviour"] = self.behaviour.describe()
        model = getattr(self.behaviour.predictor, "model", None)
        if model is not None and hasattr(model, "describe"):
            d["dli"] = model.describe()
        return d

    def __call__(self, time_step) -> np.ndarray:
        obs = self._begin(time_step)
        step = self.behaviour.update(self.time, self._pose(obs, self.keys.focal, 2),
                                     self._pose(obs, self.keys.neighbour, 2))
        r = self.record
        r["dli_sample"] = float(step is not None)
        r["dli_goal_sent"] = float(step is not None and step.sent)
        r["dli_rejected"] = float(step.rejected) if step is not None else 0.0
        r["dli_fallback"] = float(step.fallback) if step is not None else 0.0
        r["dli_rescuing"] = float(self.behaviour.rescuing)
        goal, speed = self.behaviour.goal, self.behaviour.desired_speed
        if goal is not None:
            self.pid.set_goal(goal, speed)
        out = self.pid.step(self._pose(obs, self.keys.robot, 3))
        return self._finish(out, goal, speed if goal is not None else math.nan)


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
