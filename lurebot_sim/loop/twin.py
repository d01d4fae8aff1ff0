"""Step responses measured in the MuJoCo twin, and the two numbers the linear model takes from it.

:func:`twin_step` drives the twin's robot with :class:`lurebot_sim.controllers.policy.GoalPolicy`
to a goal straight ahead (distance channel) or, turning in place, to a bearing
(angular channel), and records the response on the control grid.
:func:`identify_actuation` and :func:`identify_magnet_tau` measure, with
open-loop speed commands, the actuation gain and delay (firmware tick phase,
wheel servo) and the lure's lag behind the robot, which
:class:`lurebot_sim.loop.linear.LoopModel` needs. :func:`compare` sets the twin's responses beside the linear model's, step
size by step size, and says which nonlinearity each step met.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from lurebot_sim import constants
from lurebot_sim.controllers.pid import PIDConfig
from lurebot_sim.controllers.policy import GoalPolicy
from lurebot_sim.loop.linear import CHANNELS, LoopModel, step_response

#: Distance from the robot of the goal used to set a bearing in the angular channel, m.
BEARING_GOAL_DISTANCE = 0.1


@dataclass
class StepRun:
    """One step response measured in the twin (SI units, on the control grid).

    ``robot`` is the progress towards the goal (m along the line, or rad of yaw),
    ``lure`` the decrease of the lure's distance to the goal (distance channel), ``command``
    the commanded forward speed (m/s) or turn rate (rad/s), ``wheels`` the
    (left, right) commands.
    """

    channel: str
    size: float
    t: np.ndarray
    robot: np.ndarray
    lure: np.ndarray | None
    command: np.ndarray
    wheels: np.ndarray
    counts: dict[str, int] = field(default_factory=dict)
    bearing: float = 0.0

    def normalised(self) -> np.ndarray:
        return self.robot / self.size


def _load(seed: int, duration: float, pose, overrides: dict[str, Any]):
    from lurebot_sim.task import load

    return load(seed=seed, initial_robot_pose=pose, time_limit=duration + 1.0, **overrides)


def twin_step(pid: PIDConfig, channel: str = "distance", size: float = 0.05, duration: float = 8.0,
              seed: int = 0, bearing: float = 0.0, **overrides) -> StepRun:
    """Measure one goal step of ``size`` (m, or rad for the angular channel) in the twin.

    Distance: the robot starts at rest at (-size/2, 0) and the goal is at
    (size/2, 0); the robot faces the goal, or is turned ``bearing`` rad away from
    it, which couples the two channels (and beyond 1.3 rad makes it turn in place
    first); progress is the decrease of the distance to the goal. Angular: the
    robot starts at the origin facing +x, the goal is ``BEARING_GOAL_DISTANCE``
    away at bearing ``size`` and the forward speed is held at 0 (``v_max = 0``),
    so it turns in place; progress is the yaw turned. ``overrides`` go to
    ``lurebot_sim.load`` (physical and firmware parameters).
    """
    if channel not in CHANNELS:
        raise ValueError(f"channel must be one of {CHANNELS}; got {channel!r}")
    if not (math.isfinite(size) and size > 0):
        raise ValueError(f"step size must be > 0; got {size!r}")
    if channel == "distance":
        if size > 0.4:
            raise ValueError(f"a distance step of {size} m does not fit in the tank (at most 0.4 m)")
        start = (-size / 2, 0.0, -float(bearing))
        goal = (size / 2, 0.0)
    else:
        if size >= math.pi:
            raise ValueError(f"an angular step must be under pi rad; got {size!r}")
        pid = replace(pid, v_min=0.0, v_max=0.0)
        start = (0.0, 0.0, 0.0)
        goal = (BEARING_GOAL_DISTANCE * math.cos(size), BEARING_GOAL_DISTANCE * math.sin(size))
    env = _load(seed, duration, start, overrides)
    policy = GoalPolicy(goal=goal, pid=pid)
    n = int(round(duration / pid.period)) + 1
    robot = np.empty(n)
    lure = np.empty(n)
    cmd = np.empty(n)
    wheels = np.empty((n, 2))
    ts = env.reset()
    physics = env.physics
    yaw0 = physics.robot_pose()[0][2]
    l0 = physics.lure_pose()[0][:2]
    lure_start = math.hypot(goal[0] - l0[0], goal[1] - l0[1])
    yaw_prev, turned = yaw0, 0.0
    for k in range(n):
        x, y, yaw = physics.robot_pose()[0]
        turned += math.remainder(yaw - yaw_prev, 2 * math.pi)
        yaw_prev = yaw
        robot[k] = (size - math.hypot(goal[0] - x, goal[1] - y)) if channel == "distance" else turned
        lp = physics.lure_pose()[0]
        lure[k] = lure_start - math.hypot(goal[0] - lp[0], goal[1] - lp[1])
        action = policy(ts)
        cmd[k] = policy.record["v_cmd" if channel == "distance" else "w_cmd"][0]
        wheels[k] = action[0]
        ts = env.step(action)
    counts = {k: int(v) for k, v in policy.counts.items()}
    counts.update({k: int(v) for k, v in env.task.counts().items()})
    # The firmware ramp cannot follow a command change larger than one period's acceleration.
    accel = float(overrides.get("max_acceleration", 1.75))
    jumps = np.abs(np.diff(np.vstack([np.zeros((1, 2)), wheels]), axis=0))
    counts["accel_limited_frames"] = int(np.sum(np.any(jumps > accel * pid.period + 1e-12, axis=1)))
    t = np.arange(n) * pid.period
    return StepRun(channel, float(size), t, robot, lure if channel == "distance" else None, cmd, wheels, counts,
                   bearing=float(bearing) if channel == "distance" else 0.0)


def _open_loop(seed: int, speed: float, duration: float, overrides: dict[str, Any]):
    env = _load(seed, duration, (-0.1, 0.0, 0.0), overrides)
    env.reset()
    physics = env.physics
    n = int(round(duration * 30))
    rx, lx = np.empty(n + 1), np.empty(n + 1)
    rx[0], lx[0] = physics.robot_pose()[0][0], physics.lure_pose()[0][0]
    for k in range(n):
        env.step([speed, speed])
        rx[k + 1], lx[k + 1] = physics.robot_pose()[0][0], physics.lure_pose()[0][0]
    return np.arange(n + 1) / 30.0, rx, lx


@dataclass(frozen=True)
class Actuation:
    """What the robot does with a speed command, as the linear model sees it.

    gain : robot speed / commanded speed in steady state (1 = exact rolling).
    delay : mean actuation delay, s (the centroid of the command's effect within the periods).
    coefficients : c_j of the fit dx[k] = sum_j c_j u[k - j], m per (m/s).
    residual : RMS of the fit, m per period.
    """

    gain: float
    delay: float
    coefficients: tuple[float, ...]
    residual: float


def identify_actuation(channel: str = "distance", seed: int = 0, duration: float = 3.0, taps: int = 3,
                       **overrides) -> Actuation:
    """Fit the robot's response to a random sequence of small speed commands (straight, or turning in place).

    The commands (0.01-0.05 m/s, or 0.5-2.5 rad/s, a new one each period,
    changes within what the firmware ramp reaches in one period, all above the
    wheel deadband) keep the firmware in its linear range, and a new command
    each period meets the firmware's 100 Hz tick at every phase. The least-squares fit of
    ``dx[k] = sum_j c_j u[k-j]`` then gives the gain ``sum c / T`` and the delay
    ``T sum j c_j / sum c`` (for the zero-order-hold model with delay tau < T,
    ``c_0 = g (T - tau)`` and ``c_1 = g tau``).
    """
    if channel not in CHANNELS:
        raise ValueError(f"channel must be one of {CHANNELS}; got {channel!r}")
    rng = np.random.default_rng(seed)
    T = constants.CONTROL_TIMESTEP
    n = int(round(duration / T))
    accel = float(overrides.get("max_acceleration", 1.75))
    env = _load(seed, duration, (-0.15, 0.0, 0.0) if channel == "distance" else (0.0, 0.0, 0.0), overrides)
    env.reset()
    physics = env.physics
    half_base = physics.wheel_base() / 2
    lo, hi = (0.01, 0.05) if channel == "distance" else (0.5, 2.5)
    step_max = 0.9 * accel * T * (1.0 if channel == "distance" else 1.0 / half_base)
    u = np.empty(n)
    u[0] = 0.5 * (lo + hi)
    for k in range(1, n):
        u[k] = float(np.clip(u[k - 1] + rng.uniform(-step_max, step_max), lo, hi))
    x = np.empty(n + 1)
    x[0] = physics.robot_pose()[0][0] if channel == "distance" else 0.0
    yaw_prev = physics.robot_pose()[0][2]
    for k in range(n):
        env.step([u[k], u[k]] if channel == "distance" else [-u[k] * half_base, u[k] * half_base])
        pose = physics.robot_pose()[0]
        if channel == "distance":
            x[k + 1] = pose[0]
        else:
            x[k + 1] = x[k] + math.remainder(pose[2] - yaw_prev, 2 * math.pi)
            yaw_prev = pose[2]
    dx = np.diff(x)
    # Skip the first periods: the very first command waits for the first tick from rest.
    k0 = max(taps, 3)
    A = np.stack([u[k0 - j:n - j] for j in range(taps)], axis=1)
    c, *_ = np.linalg.lstsq(A, dx[k0:], rcond=None)
    resid = float(np.sqrt(np.mean((A @ c - dx[k0:]) ** 2)))
    total = float(np.sum(c))
    return Actuation(gain=total / T, delay=float(T * np.sum(np.arange(taps) * c) / total),
                     coefficients=tuple(float(v) for v in c), residual=resid)


def identify_magnet_tau(seed: int = 0, speed: float = 0.05, duration: float = 3.0, **overrides) -> float:
    """Time constant (s) of the lure's first-order lag: extra steady lag at ``speed`` divided by the speed."""
    t, rx, lx = _open_loop(seed, speed, duration, overrides)
    rest = rx[0] - lx[0]
    k = t >= duration - 1.0
    lag = float(np.mean(rx[k] - lx[k])) - rest
    return max(lag / speed, 1e-4)


def identified_model(pid: PIDConfig, seed: int = 0, **overrides) -> LoopModel:
    """The linear model of ``pid`` with the actuation and magnet lag identified in the twin (same overrides)."""
    dist = identify_actuation("distance", seed=seed, **overrides)
    turn = identify_actuation("angular", seed=seed, **overrides)
    return LoopModel.from_pid(pid, delay=dist.delay, plant_gain=dist.gain, turn_delay=turn.delay,
                              turn_gain=turn.gain, magnet_tau=identify_magnet_tau(seed=seed, **overrides),
                              accel_max=float(overrides.get("max_acceleration", 1.75)))


@dataclass(frozen=True)
class Comparison:
    """Twin vs linear model for one step."""

    channel: str
    size: float
    bearing: float
    twin_rise: float
    twin_settling: float
    twin_overshoot: float
    twin_final: float        # final value reached, fraction of the step
    linear_rise: float
    linear_settling: float
    linear_overshoot: float
    max_deviation: float     # max |twin - linear| over the run, fraction of the step
    rms_deviation: float
    lure_max_deviation: float
    regime: str              # "linear" or what was hit
    counts: dict[str, int] = field(default_factory=dict)


def step_figures(t: np.ndarray, y: np.ndarray, final: float = 1.0) -> tuple[float, float, float]:
    """(10-90 % rise time, 2 % settling time, overshoot %) of a measured response, relative to ``final``.

    The definitions of ``control.step_info``, except that a response that never
    reaches 90 % has no rise time and one that ends outside the 2 % band has no
    settling time (NaN) instead of an error or the last sample time.
    """
    y = np.asarray(y, dtype=float)
    lo = np.nonzero(y >= 0.1 * final)[0]
    hi = np.nonzero(y >= 0.9 * final)[0]
    rise = float(t[hi[0]] - t[lo[0]]) if hi.size else math.nan
    outside = np.nonzero(np.abs(y / final - 1.0) >= 0.02)[0]
    settled = 0 if outside.size == 0 else outside[-1] + 1
    settling = float(t[settled]) if settled < len(t) else math.nan
    overshoot = max(0.0, 100.0 * (float(np.max(y)) - final) / final)
    return rise, settling, overshoot


def _regime(run: StepRun) -> str:
    c = run.counts
    hit = []
    # The angular runs hold v at 0 on purpose: only the turn-rate cap counts there.
    if c.get("pid_w_saturated", 0) or (run.channel == "distance" and c.get("pid_v_saturated_high", 0)):
        hit.append("speed cap")
    if run.channel == "distance" and c.get("pid_v_saturated_low", 0):
        # The distance error has no sign: braking below v = 0 is clipped, which bounds
        # an alternating (Nyquist-frequency) oscillation into a chatter.
        hit.append("v >= 0 clip")
    if c.get("accel_limited_frames", 0):
        hit.append("acceleration limit")
    if run.channel == "distance" and c.get("pid_rotate_in_place", 0):
        hit.append("rotate in place")
    if c.get("firmware_deadband_commands", 0) or c.get("firmware_deadband_ticks", 0):
        hit.append("wheel deadband")
    if c.get("pid_deadband_stop", 0):
        hit.append("goal deadband")
    if c.get("slips", 0):
        hit.append("magnet slip")
    return "linear" if not hit else ", ".join(hit)


def compare(run: StepRun, model: LoopModel) -> Comparison:
    """The twin's step ``run`` against the linear ``model`` of the same channel."""
    t = run.t
    _, y_lin = step_response(model, run.channel, duration=float(t[-1]))
    y_lin = y_lin[: t.size]
    y = run.normalised()
    dev = y - y_lin
    lr, ls, lo = step_figures(t, y_lin)
    tr, tset, tov = step_figures(t, y)
    lure_dev = math.nan
    if run.lure is not None and model.magnet_tau is not None:
        _, l_lin = step_response(model, run.channel, duration=float(t[-1]), output="lure")
        lure_dev = float(np.max(np.abs(run.lure / run.size - l_lin[: t.size])))
    return Comparison(channel=run.channel, size=run.size, bearing=run.bearing, twin_rise=tr, twin_settling=tset, twin_overshoot=tov,
                      twin_final=float(y[-1]), linear_rise=lr, linear_settling=ls, linear_overshoot=lo,
                      max_deviation=float(np.max(np.abs(dev))), rms_deviation=float(np.sqrt(np.mean(dev ** 2))),
                      lure_max_deviation=lure_dev, regime=_regime(run), counts=dict(run.counts))


@dataclass(frozen=True)
class CircleRun:
    """Steady circle following measured in the twin (after the first ``settle`` seconds; SI units)."""

    radius: float
    speed: float
    goal_period: float | None
    lag_mean: float          # robot-goal distance, m
    lag_std: float
    radial_offset: float     # mean robot radius - circle radius, m
    lure_goal_mean: float    # mean lure-goal distance, m
    lure_radial_offset: float
    counts: dict[str, int] = field(default_factory=dict)


def twin_circle(pid: PIDConfig, radius: float = 0.2, speed: float = 0.1, duration: float = 20.0,
                settle: float = 5.0, goal_period: float | None = None, seed: int = 0, **overrides) -> CircleRun:
    """The robot following a goal round a circle (anticlockwise from (radius, 0)) with ``pid``.

    ``goal_period=None`` moves the goal every control period; 0.12 moves it at
    the DLI's rate, which is how the real goals arrive.
    """
    from lurebot_sim.controllers.policy import circle_path

    if not (0 < radius < constants.TANK_RADIUS and speed > 0 and duration > settle >= 0):
        raise ValueError(f"twin_circle needs 0 < radius < {constants.TANK_RADIUS} m, speed > 0 and duration > settle; "
                         f"got {radius}, {speed}, {duration}, {settle}")
    path = circle_path(radius, speed)
    env = _load(seed, duration, (radius, 0.0, math.pi / 2), overrides)
    policy = GoalPolicy(path=path, pid=pid, goal_period=goal_period)
    ts = env.reset()
    physics = env.physics
    n = int(round(duration / pid.period))
    rows = np.empty((n, 6))
    for k in range(n):
        action = policy(ts)
        g = path(k * pid.period)[0]
        rows[k] = (*physics.robot_pose()[0][:2], *physics.lure_pose()[0][:2], *g)
        ts = env.step(action)
    s = np.arange(n) * pid.period >= settle
    r = rows[s]
    lag = np.hypot(r[:, 0] - r[:, 4], r[:, 1] - r[:, 5])
    counts = {k: int(v) for k, v in policy.counts.items()}
    counts.update({k: int(v) for k, v in env.task.counts().items()})
    return CircleRun(radius=radius, speed=speed, goal_period=goal_period, lag_mean=float(lag.mean()),
                     lag_std=float(lag.std()), radial_offset=float(np.mean(np.hypot(r[:, 0], r[:, 1]) - radius)),
                     lure_goal_mean=float(np.mean(np.hypot(r[:, 2] - r[:, 4], r[:, 3] - r[:, 5]))),
                     lure_radial_offset=float(np.mean(np.hypot(r[:, 2], r[:, 3]) - radius)), counts=counts)
