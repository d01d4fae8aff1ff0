"""The robot's controllers for N twins at once: the firmware, the goal PID and the DLI behaviour.

:class:`BatchFirmware` is :class:`~lurebot_sim.controllers.firmware.Firmware`,
:class:`BatchPID` is :class:`~lurebot_sim.controllers.pid.GoalPID` and
:class:`BatchBehaviour` is :class:`~lurebot_sim.controllers.dli_behaviour.DLIBehaviour`,
one row per robot, each with its own constants (a sweep may vary them). The
firmware's tick and commands, the PID and the DLI's draw are compiled
(:mod:`lurebot_sim.batch.kernels`): per robot, every branch of the single version
in its order and its arithmetic operation for operation, so each row is bit for
bit what the single object computes (``tests/batch``). Python's ``max(a, b)``
keeps ``a`` unless ``b > a``, and the kernels write it so. ``math.hypot`` is
Python's own algorithm, which no compiled hypot matches in every last bit: the
PID's distance error is computed with it per element between two kernels. The
rest (the network call, each robot's generator, the counters) stays in Python.
"""

from __future__ import annotations

import functools
import math
from typing import Sequence

import numpy as np

from lurebot_sim.batch import kernels
from lurebot_sim.controllers.firmware import FirmwareConfig
from lurebot_sim.controllers.pid import _COUNT_KEYS as PID_COUNT_KEYS
from lurebot_sim.controllers.pid import PIDConfig

if tuple(PID_COUNT_KEYS) != kernels.PID_COUNTS:
    raise ImportError("lurebot_sim.batch.kernels.PID_COUNTS must list GoalPID's counters in their order")

FIRMWARE_COUNT_KEYS = ("commands", "capped_commands", "ticks", "deadband_commands", "deadband_ticks",
                       "watchdog_stops")
if len(FIRMWARE_COUNT_KEYS) != kernels.FIRMWARE_COUNT_ROWS:
    raise ImportError("lurebot_sim.batch.kernels.FIRMWARE_COUNT_ROWS must count the firmware's counters")

class _View:
    """An attribute that is a view of one of the object's state matrices: read as a view, assigned by copy."""

    def __init__(self, matrix: str, key):
        self.matrix, self.key = matrix, key

    def __get__(self, obj, owner=None):
        return self if obj is None else getattr(obj, self.matrix)[self.key]

    def __set__(self, obj, value) -> None:
        getattr(obj, self.matrix)[self.key] = value


def _col(configs, name):
    return np.array([float(getattr(c, name)) for c in configs])


def check_finite_command(left: np.ndarray, right: np.ndarray, mask: np.ndarray) -> None:
    """Refuse a wheel-speed command with a non-finite value for a robot in ``mask``, naming the robots."""
    if not (np.isfinite(left[mask]).all() and np.isfinite(right[mask]).all()):
        bad = np.flatnonzero(mask & ~(np.isfinite(left) & np.isfinite(right)))
        raise ValueError(f"wheel-speed command must be finite; robot(s) {bad.tolist()} got "
                         f"left={left[bad].tolist()}, right={right[bad].tolist()}")


class BatchFirmware:
    """The speed ramp, cap, deadband and watchdog of N robots (one :class:`FirmwareConfig` each)."""

    def __init__(self, configs: Sequence[FirmwareConfig]):
        configs = list(configs)
        if not configs or not all(isinstance(c, FirmwareConfig) for c in configs):
            raise TypeError("BatchFirmware needs one FirmwareConfig per robot")
        self.configs = configs
        self.n = len(configs)
        self.rate = _col(configs, "rate_hz")
        self.tick_s = np.array([c.tick for c in configs])
        self.step_size = np.array([c.max_acceleration * c.tick for c in configs])
        self.cap = _col(configs, "speed_cap")
        self.db = _col(configs, "deadband")
        self.timeout = _col(configs, "watchdog_timeout") + 1e-9
        # The state lives in one (8, n) matrix and the counters in one (6, n) matrix, which the compiled
        # substep (lurebot_sim.batch.kernels) changes in place; the attributes are views of their rows,
        # and assigning to one copies into its row.
        self.state = np.zeros((kernels.FIRMWARE_STATE_ROWS, self.n))
        self.consts = kernels.as_rows([self.tick_s, self.step_size, self.db, self.timeout], self.n)
        self.count_rows = np.zeros((kernels.FIRMWARE_COUNT_ROWS, self.n), np.int64)
        self.counts = {k: self.count_rows[i] for i, k in enumerate(FIRMWARE_COUNT_KEYS)}
        self._tripped = np.zeros(self.n, bool)
        self._all = np.ones(self.n, bool)
        self.reset(np.zeros(self.n))

    left = _View("state", kernels.LEFT)
    right = _View("state", kernels.RIGHT)
    ramp_left = _View("state", kernels.RAMP_LEFT)
    ramp_right = _View("state", kernels.RAMP_RIGHT)
    target_left = _View("state", kernels.TARGET_LEFT)
    target_right = _View("state", kernels.TARGET_RIGHT)
    last_command = _View("state", kernels.LAST_COMMAND)
    next_tick = _View("state", kernels.NEXT_TICK)

    tripped = _View("_tripped", ...)

    def reset(self, time) -> None:
        time = np.broadcast_to(np.asarray(time, float), (self.n,))
        self.state[:] = 0.0
        self.last_command = time
        self.next_tick = time + self.tick_s
        self.tripped = False
        self.count_rows[:] = 0

    def counts_of(self, i: int) -> dict[str, int]:
        return {k: int(v[i]) for k, v in self.counts.items()}

    def command(self, left: np.ndarray, right: np.ndarray, time, mask: np.ndarray | None = None) -> None:
        """Host commands arrive (m/s) for the robots in ``mask`` (default all): capped, deadbanded, counted.

        A non-finite value for a robot in ``mask`` raises ValueError naming the robots, and changes nothing.
        """
        n = self.n
        left = np.asarray(left, float)
        right = np.asarray(right, float)
        mask = self._all if mask is None else np.asarray(mask, bool)
        time = np.asarray(time, float)
        if time.shape != (n,):
            time = np.full(n, float(time))
        if not kernels.firmware_command(mask, left, right, time, self.state, self._tripped, self.cap, self.db,
                                        self.count_rows):
            check_finite_command(left, right, mask)

    def tick(self, time, due: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One ramp update for the robots in ``due``; returns (left, right) wheel speeds (rows in ``due``).

        The arrays returned are views of the state: read them before the next tick.
        """
        time = np.broadcast_to(np.asarray(time, float), (self.n,))
        kernels.firmware_tick(time, np.asarray(due, bool), self.state, self._tripped, self.consts, self.count_rows)
        return self.left, self.right


class BatchPID:
    """N goal PIDs (BOBI's position / a-priori law), one :class:`PIDConfig` each; see :class:`GoalPID`.

    :meth:`step` returns a dict of (n,) arrays with the fields of ``PIDStep``.
    The law runs compiled (:mod:`lurebot_sim.batch.kernels`), on a state held in
    two matrices whose columns are the attributes below (assigning to one copies
    into its column).
    """

    goal = _View("fstate", np.s_[:, kernels.GOAL:kernels.GOAL + 2])
    desired_speed = _View("fstate", np.s_[:, kernels.SPEED])
    integral = _View("fstate", np.s_[:, kernels.INTEGRAL:kernels.INTEGRAL + 2])
    prev = _View("fstate", np.s_[:, kernels.PREV:kernels.PREV + 2])
    raw = _View("fstate", np.s_[:, kernels.RAW:kernels.RAW + 3])
    fresh = _View("fstate", np.s_[:, kernels.FRESH:kernels.FRESH + 3])
    velocity = _View("fstate", np.s_[:, kernels.VELOCITY:kernels.VELOCITY + 3])
    has_goal = _View("flags", np.s_[:, kernels.HAS_GOAL])
    goal_is_new = _View("flags", np.s_[:, kernels.GOAL_IS_NEW])
    rotating = _View("flags", np.s_[:, kernels.ROTATING])
    has_prev = _View("flags", np.s_[:, kernels.HAS_PREV])
    has_raw = _View("flags", np.s_[:, kernels.HAS_RAW])
    has_fresh = _View("flags", np.s_[:, kernels.HAS_FRESH])

    def __init__(self, configs: Sequence[PIDConfig]):
        configs = list(configs)
        if not configs or not all(isinstance(c, PIDConfig) for c in configs):
            raise TypeError("BatchPID needs one PIDConfig per robot")
        self.configs = configs
        self.n = n = len(configs)
        g = [c.gains for c in configs]
        for name in ("kp_v", "ki_v", "kd_v", "kp_w", "ki_w", "kd_w"):
            setattr(self, name, np.array([float(getattr(x, name)) for x in g]))
        for name in ("feedforward", "v_min", "v_max", "w_max", "rotate_enter", "rotate_exit", "deadband",
                     "wheel_base", "period", "max_extrapolation"):
            setattr(self, name, _col(configs, name))
        self.kick = np.array([bool(c.derivative_kick) for c in configs])
        self.consts = kernels.as_rows([getattr(self, name) for name in kernels.PID_CONSTS], n)
        self.count_rows = np.zeros((len(kernels.PID_COUNTS), n), np.int64)
        self.counts = {k: self.count_rows[i] for i, k in enumerate(kernels.PID_COUNTS)}
        self.fstate = np.zeros((n, kernels.PID_FLOAT_COLS))
        self.flags = np.zeros((n, kernels.PID_FLAG_COLS), bool)
        self.fresh_age = np.zeros(n, np.int64)
        self._est = np.zeros((n, 5))
        self._tmp = np.zeros((n, 4), bool)
        self.reset()

    def counts_of(self, i: int) -> dict[str, int]:
        return {k: int(v[i]) for k, v in self.counts.items()}

    def reset(self) -> None:
        self.fstate[:] = 0.0
        self.flags[:] = False
        self.fresh_age[:] = 0

    def set_goal(self, mask: np.ndarray, goal: np.ndarray, desired_speed: np.ndarray) -> None:
        """``GoalPID.set_goal`` for the robots in ``mask`` (goal (n, 2) m, desired speed (n,) m/s)."""
        mask = np.asarray(mask, bool)
        goal = np.asarray(goal, float)
        desired_speed = np.asarray(desired_speed, float)
        bad = kernels.pid_set_goal(mask, goal, desired_speed, self.fstate, self.flags)
        if bad == 1:
            raise ValueError(f"desired_speed must be a finite speed >= 0 m/s; got {desired_speed[mask].tolist()}")
        if bad == 2:
            raise ValueError(f"goal must be a finite (x, y) point in metres; got {goal[mask].tolist()}")

    def step(self, pose: np.ndarray) -> dict[str, np.ndarray]:
        """One control cycle of every robot from its measured pose (n, 3) (x, y, yaw; NaN: not seen)."""
        pose = np.ascontiguousarray(pose, dtype=float)
        if pose.shape != (self.n, 3):
            raise ValueError(f"poses must have shape ({self.n}, 3); got {pose.shape}")
        est, tmp = self._est, self._tmp
        kernels.pid_estimate(pose, self.fstate, self.flags, self.fresh_age, self.consts, self.count_rows, est, tmp)
        # The distance error by Python's math.hypot (its own algorithm, which no compiled hypot matches bit for bit).
        e_d = np.fromiter(map(math.hypot, est[:, 3].tolist(), est[:, 4].tolist()), float, self.n)
        out = np.empty((len(kernels.PID_OUT_FLOATS), self.n))
        flags = np.empty((len(kernels.PID_OUT_FLAGS), self.n), bool)
        kernels.pid_law(e_d, self.fstate, self.flags, self.consts, self.count_rows, est, tmp, out, flags)
        res = dict(zip(kernels.PID_OUT_FLOATS, out))
        res.update(zip(kernels.PID_OUT_FLAGS, flags))
        return res


class BatchBehaviour:
    """N DLI behaviours (:class:`~lurebot_sim.controllers.dli_behaviour.DLIBehaviour`) whose network calls are shared.

    All N see camera frames at the same times and share the sample timing
    (``dt``, ``frames_per_call``, ``frame_period``); the rest of each
    :class:`BehaviourConfig` is per robot. When a DLI sample falls due, the
    windows of all robots are built at once and the network is called once per
    *group*: robots with the same ``groups[i]`` share one forward pass, their
    rows in robot order, as the runner's lockstep groups share theirs
    (``lurebot_sim.runner.lockstep``), so each robot's goals are those of the
    single path run in that group. Everything after the network (the draw with
    each robot's own generator, the tank check) is the single path's, per robot.

    predictors : one :class:`~lurebot_sim.dli.rollout.DLIPredictor` per robot
        (its ``dt``, ``radius``, draw limits and counters; its network is the one called).
    rngs : each robot's behaviour generator (``DLIBehaviour.rng``).
    """

    def __init__(self, configs, predictors, rngs, groups=None):
        from lurebot_sim.controllers.dli_behaviour import _COUNT_KEYS, BehaviourConfig

        configs = list(configs)
        if not configs or not all(isinstance(c, BehaviourConfig) for c in configs):
            raise TypeError("BatchBehaviour needs one BehaviourConfig per robot")
        n = self.n = len(configs)
        if len(predictors) != n or len(rngs) != n:
            raise ValueError(f"BatchBehaviour needs one predictor and one generator per robot; got {n} configs, "
                             f"{len(predictors)} predictors, {len(rngs)} generators")
        for name in ("dt", "frames_per_call", "frame_period"):
            values = {getattr(c, name) for c in configs}
            if len(values) != 1:
                raise ValueError(f"the robots of a batch share the DLI timing; BehaviourConfig.{name} differs: "
                                 f"{sorted(values, key=str)}")
        c0 = configs[0]
        self.dt, self.frames_per_call = c0.dt, c0.frames_per_call
        self.configs, self.predictors, self.rngs = configs, list(predictors), list(rngs)
        self.groups = list(range(n)) if groups is None else list(groups)
        self.acp = np.array([c.always_current_pos for c in configs])
        self.var_coef = [c.var_coef for c in configs]
        self.goal_limit = np.array([c.tank_radius - c.goal_margin for c in configs])
        self.rescue_distance = _col(configs, "rescue_distance")
        self.rescue_after = np.array([c.rescue_after for c in configs])
        self.measured = np.array([c.rescue_history == "measured" for c in configs])
        models = {id(p.model): p.model for p in self.predictors}
        units = {(float(p.dt), float(p.radius)) for p in self.predictors}
        if len(models) != 1 or len(units) != 1:
            raise ValueError(f"the robots of a batch share one DLI network (and its dt and radius); got "
                             f"{len(models)} networks, (dt, radius) {sorted(units)}")
        from lurebot_sim.dli import rollout

        if (rollout.FALLBACK_NONE, rollout.FALLBACK_MEAN, rollout.FALLBACK_CLIP) != \
                (kernels.FALLBACK_NONE, kernels.FALLBACK_MEAN, kernels.FALLBACK_CLIP):
            raise RuntimeError("lurebot_sim.batch.kernels' fallback codes must be lurebot_sim.dli.rollout's")
        self._net = GroupedNet(next(iter(models.values())))
        self.dt_pred, self.radius = units.pop()
        self.var = np.array([float(v) for v in self.var_coef])
        if not ((self.var >= 0.0) & (self.var <= 1.0)).all():
            raise ValueError(f"var_coef must be in [0, 1]; got {self.var_coef}")
        self.max_tries = np.array([int(p.max_tries) for p in self.predictors])
        self.max_step = np.array([float(p.max_step) for p in self.predictors])
        if (self.max_tries < 1).any() or not (self.max_step > 0).all():
            raise ValueError(f"max_tries must be >= 1 and max_step > 0; got {self.max_tries.tolist()}, "
                             f"{self.max_step.tolist()}")
        self.count_keys = _COUNT_KEYS
        self.counts = {k: np.zeros(n, np.int64) for k in _COUNT_KEYS}
        #: Network calls made and their batch sizes (one entry per call).
        self.calls: list[int] = []
        self.reset()

    def reset(self) -> None:
        n = self.n
        self.frames = 0
        self.prev: tuple[float, np.ndarray, np.ndarray] | None = None
        self.next_due: float | None = None
        self.samples = 0  # entries in the windows (at most 6), the same for every robot
        self.seen = np.zeros((n, 6, 2))
        self.fed = np.zeros((n, 6, 2))
        self.neighbour = np.zeros((n, 6, 2))
        self.has_goal = np.zeros(n, bool)
        self.goal = np.zeros((n, 2))
        self.speed = np.full(n, math.nan)
        self.lost = np.zeros(n, np.int64)
        self.rescuing = np.zeros(n, bool)

    def counts_of(self, i: int) -> dict[str, int]:
        return {k: int(v[i]) for k, v in self.counts.items()}

    def update(self, time: float, focal: np.ndarray, neighbour: np.ndarray, active: np.ndarray) -> dict:
        """One camera frame of every robot (positions (n, 2), NaN: not seen); ``DLIBehaviour.update`` per row.

        Returns (n,) arrays ``sample`` (a DLI sample fell due), ``sent``, ``rejected``, ``fallback``.
        """
        n = self.n
        f = np.array(focal, dtype=float)[:, :2]
        nb = np.array(neighbour, dtype=float)[:, :2]
        prev = self.prev
        if prev is not None and not time > prev[0]:
            raise ValueError(f"frame times must increase; got {time!r} after {prev[0]!r}")
        out = {"sample": np.zeros(n, bool), "sent": np.zeros(n, bool), "rejected": np.zeros(n, np.int64),
               "fallback": np.zeros(n, np.int64)}
        if self.frames_per_call is not None:
            if self.frames % self.frames_per_call == 0:
                self._sample(f, nb, active, out)
        else:
            if self.next_due is None:
                self.next_due = time
            while self.next_due <= time + 5e-7:
                td = self.next_due
                if prev is None or td >= time:
                    fs, ns = f, nb
                else:
                    a = (td - prev[0]) / (time - prev[0])
                    fs = prev[1] + a * (f - prev[1])
                    ns = prev[2] + a * (nb - prev[2])
                self._sample(fs, ns, active, out)
                self.next_due = td + self.dt
        self.prev = (float(time), f, nb)
        self.frames += 1
        return out

    def _sample(self, focal, neighbour, active, out) -> None:
        from lurebot_sim.dli.dataset import window_features

        c = self.counts
        n = self.n
        for k in out:
            out[k][:] = 0
        out["sample"][:] = True
        c["dli_samples"] += 1
        _push(self.seen, focal)
        fed = focal.copy()
        whole = np.zeros(n, bool)  # rows whose fed window becomes the measured one (a "measured" rescue)
        judge = ~self.acp & self.has_goal
        if judge.any():
            seen_ok = judge & np.isfinite(focal).all(1)
            idx = np.flatnonzero(seen_ok)
            far = np.zeros(n, bool)
            far[idx] = [math.dist(focal[i], self.goal[i]) > self.rescue_distance[i] for i in idx.tolist()]
            near = seen_ok & ~far
            self.lost = np.where(far, self.lost + 1, np.where(near, 0, self.lost))
            self.rescuing &= ~near
            self.rescuing |= judge & (self.lost > self.rescue_after)
            resc = judge & self.rescuing
            c["dli_rescue_samples"] += resc
            whole = resc & self.measured
            fed = np.where((judge & ~self.rescuing)[:, None], self.goal, fed)
        _push(self.fed, fed)
        if whole.any():
            self.fed[whole] = self.seen[whole]
        _push(self.neighbour, neighbour)
        self.samples = min(self.samples + 1, 6)
        if self.samples < 6:
            return
        ready = active & np.isfinite(self.fed).all((1, 2)) & np.isfinite(self.neighbour).all((1, 2))
        c["dli_skipped_missing"] += active & ~ready
        rows: dict[int, list[int]] = {}
        for i in np.flatnonzero(ready).tolist():
            rows.setdefault(self.groups[i], []).append(i)
        if not rows:
            return
        members = [np.array(m) for m in rows.values()]
        order = np.concatenate(members)
        p0 = self.predictors[int(order[0])]
        x = window_features(self.fed[order], self.neighbour[order], p0.dt, p0.radius)
        sizes = [m.size for m in members]
        mu, sigma = self._net.predict_groups(x, sizes)
        self.calls.extend(sizes)
        goal, speed, rejected, fallback = self._draw(order, mu, sigma)
        c["dli_calls"][order] += 1
        c["dli_rejected_draws"][order] += rejected
        c["dli_fallback_mean"][order] += fallback == kernels.FALLBACK_MEAN
        c["dli_fallback_clip"][order] += fallback == kernels.FALLBACK_CLIP
        out["rejected"][order], out["fallback"][order] = rejected, fallback
        inside = np.isfinite(goal).all(1)
        inside[inside] = _hypot(goal[inside, 0], goal[inside, 1]) < self.goal_limit[order[inside]]
        c["dli_goal_outside_tank"][order[~inside]] += 1
        sent = order[inside]
        c["dli_goals_sent"][sent] += 1
        self.goal[sent], self.speed[sent], self.has_goal[sent] = goal[inside], speed[inside], True
        out["sent"][sent] = True

    def _draw(self, rows: np.ndarray, mu: np.ndarray, sigma: np.ndarray):
        """``DLIPredictor.predict`` after its network call for the robots ``rows`` (each its own generator).

        ``sample_step`` of :mod:`lurebot_sim.dli.rollout` for one robot at a time,
        done for all at once: every try round draws, for each robot still
        trying, its two normals from its own generator (the single path's draws in
        its order), and the rest is element-wise. Returns goal (k, 2), speed,
        rejected, fallback (k,), and adds each robot's counts to its predictor's.
        """
        radius, dt = self.radius, self.dt_pred
        k = rows.size
        p, v = np.empty((k, 2)), np.empty((k, 2))
        kernels.draw_start(self.fed, rows, radius, dt, p, v)
        frame = self._net.model.noise_axes(p)
        focal = frame is not None
        axes = np.column_stack(frame) if focal else _NO_AXES
        var = self.var[rows]
        max_step = self.max_step[rows]
        tries = np.where(var > 0.0, self.max_tries[rows], 0)
        v_new = np.empty_like(v)
        rejected = np.zeros(k, dtype=np.int64)
        fallback = np.zeros(k, dtype=np.int8)
        accepted = np.zeros(k, bool)
        todo = np.flatnonzero(tries > 0)
        rngs = self.rngs
        rounds = min(int(tries.max(initial=0)), _ROUNDS)
        for t in range(rounds):
            todo = todo[tries[todo] > t]
            if todo.size == 0:
                break
            z = np.concatenate([rngs[i].standard_normal((1, 2)) for i in rows[todo].tolist()])
            todo = kernels.draw_round(todo, z, mu, sigma, axes, focal, var, v, p, dt, max_step, v_new, accepted, rejected)
        # The few robots still trying: each its remaining tries at once. A generator's normals do not
        # depend on how the calls are cut, so the first n of a block are the next n draws of size 2;
        # the generator is put back and advanced by exactly the n it used.
        for j in todo[tries[todo] > rounds].tolist():
            rng = rngs[int(rows[j])]
            state = rng.bit_generator.state
            z = rng.standard_normal((int(tries[j]) - rounds, 2))
            used = kernels.draw_tries(j, z, mu, sigma, axes, focal, var, v, p, dt, max_step, v_new, accepted, rejected)
            if used < z.shape[0]:
                rng.bit_generator.state = state
                rng.standard_normal((used, 2))
        goal, speed = np.empty((k, 2)), np.empty(k)
        kernels.draw_finish(accepted, var, mu, v, p, dt, max_step, v_new, rejected, fallback,
                            self.fed[rows, -1], radius, goal, speed)
        for j, i in enumerate(rows.tolist()):
            pc = self.predictors[i].counts
            rj = int(rejected[j])
            pc["dli_agent_steps"] += 1
            pc["dli_rejected_draws"] += rj
            pc["dli_steps_with_rejection"] += rj > 0
            pc["dli_fallback_mean"] += int(fallback[j] == kernels.FALLBACK_MEAN)
            pc["dli_fallback_clip"] += int(fallback[j] == kernels.FALLBACK_CLIP)
        return goal, speed, rejected, fallback


#: Try rounds of the DLI's draw made for all robots still trying before each goes on alone.
_ROUNDS = 2
#: The draw kernels' axes argument for a world-frame network (unread).
_NO_AXES = np.zeros((0, 2))


def _push(window: np.ndarray, value: np.ndarray) -> None:
    window[:, :-1] = window[:, 1:]
    window[:, -1] = value



def _hypot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``math.hypot`` per element (numpy's differs from the C library's in the last bit)."""
    return np.fromiter(map(math.hypot, x.tolist(), y.tolist()), float, x.size)


class GroupedNet:
    """One DLI network called for several groups of rows at once, each group's outputs the bits of its own call.

    A forward pass over K rows can differ in the last bits from one over another
    number of rows (the matrix products pick their kernels by size), so each
    group's rows go through every matrix product on their own, as in
    ``DLIModel.predict`` of that group alone, in memory of the same alignment.
    The LSTMs' element-wise gate arithmetic, where nearly all the calls are, is
    done once for all groups: it is element-wise, and with ``units`` a multiple
    of 32 every element of it takes the same vectorised path in either layout.
    Networks of another shape are called group by group (:attr:`fused` False).
    """

    def __init__(self, model):
        from lurebot_sim.dli.network import ActLSTM, Dense, DLINet

        self.model = model
        net = getattr(model, "net", None)
        self.fused = (type(net) is DLINet and type(net.head) is Dense
                      and all(type(layer) in (ActLSTM, Dense) for layer in net.layers)
                      and all(layer.units % 32 == 0 for layer in net.layers if type(layer) is ActLSTM))
        self._lstm_type = ActLSTM

    def predict_groups(self, x: np.ndarray, sizes: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """mu and sigma (B, 2) for windows x (B, 5, 11) whose consecutive groups have ``sizes`` rows."""
        bounds = np.cumsum([0, *sizes]).tolist()
        spans = list(zip(bounds[:-1], bounds[1:]))
        if not self.fused:
            outs = [self.model.predict(x[a:b]) for a, b in spans]
            return np.concatenate([m for m, _ in outs]), np.concatenate([s for _, s in outs])
        import torch
        from torch.nn import functional as F

        from lurebot_sim.dli.network import focal_inputs, from_focal, soft_clamp

        net = self.model.net
        if x.ndim != 3 or x.shape[1:] != (net.arch.window, net.arch.n_features):
            raise ValueError(f"DLI input must have shape (B, {net.arch.window}, {net.arch.n_features}); "
                             f"got {tuple(x.shape)}")
        with torch.inference_mode():
            # Each group's input a fresh array, as the single path concatenates it.
            parts = [torch.from_numpy(np.array(x[a:b], dtype=np.float32)) for a, b in spans]
            axes = None
            if net.arch.frame == "focal":
                parts, axes = zip(*(focal_inputs(p) for p in parts))
            for layer in net.layers:
                if type(layer) is self._lstm_type:
                    parts = self._lstm(layer, parts, spans)
                else:
                    parts = [layer._act(F.linear(p, layer.linear.weight, layer.linear.bias)) for p in parts]
            mus, sigmas = [], []
            for g, p in enumerate(parts):
                out = F.linear(p, net.head.linear.weight, net.head.linear.bias)
                mu = out[:, :2] if axes is None else from_focal(out[:, :2], *axes[g])
                mus.append(mu.numpy().astype(float))
                sigmas.append(np.exp(soft_clamp(out[:, 2:]).numpy().astype(float)))
        return np.concatenate(mus), np.concatenate(sigmas)

    @staticmethod
    def _lstm(layer, parts, spans):
        """``ActLSTM.forward`` of every group: products per group, gates for all, into buffers bound once per call."""
        import torch

        u = layer.units
        xi = torch.cat([torch.matmul(p, layer.w_ih) for p in parts]) + layer.bias
        b, t, _ = xi.shape
        act = _out_activations().get(layer.activation)
        w_hh = layer.w_hh
        if act is None:  # an activation without an out= form: the same arithmetic, fresh tensors
            act = layer._act
            h = xi.new_zeros(b, u)
            c = xi.new_zeros(b, u)
            outs = []
            for k in range(t):
                hw = torch.cat([_aligned(h[a:e]) @ w_hh for a, e in spans])
                z = xi[:, k] + hw
                sg = torch.sigmoid(z)
                c = sg[:, u:2 * u] * c + sg[:, :u] * act(z[:, 2 * u:3 * u])
                h = sg[:, 3 * u:] * act(c)
                outs.append(h)
            whole = torch.stack(outs, dim=1) if layer.return_sequences else h
            return [_aligned(whole[a:e]) for a, e in spans]
        h, c, g, fc = (xi.new_zeros(b, u) for _ in range(4))
        hw, z, sg = (xi.new_empty(b, 4 * u) for _ in range(3))
        hs = [(h[a:e], hw[a:e]) for a, e in spans]
        si, sf, so, zg = sg[:, :u], sg[:, u:2 * u], sg[:, 3 * u:], z[:, 2 * u:3 * u]
        seq = xi.new_empty(b, t, u) if layer.return_sequences else None
        mul = torch.mul
        for k in range(t):
            for hg, hwg in hs:
                torch.matmul(hg, w_hh, out=hwg)
            torch.add(xi[:, k], hw, out=z)
            torch.sigmoid(z, out=sg)
            act(zg, out=g)
            mul(sf, c, out=fc)   # c = f * c + i * g
            mul(si, g, out=g)
            torch.add(fc, g, out=c)
            act(c, out=g)        # h = o * act(c)
            mul(so, g, out=h)
            if seq is not None:
                seq[:, k] = h
        whole = seq if seq is not None else h
        return [_aligned(whole[a:e]) for a, e in spans]


@functools.lru_cache(maxsize=None)
def _out_activations() -> dict:
    """The LSTM activations with an ``out=`` form (torch.relu is clamp_min(x, 0) in ATen)."""
    import torch

    return {"relu": lambda x, out: torch.clamp_min(x, 0, out=out), "tanh": torch.tanh, "sigmoid": torch.sigmoid}


def _aligned(t):
    """``t`` (a row block of a contiguous tensor) where a fresh tensor would be: 64-byte aligned, else a copy."""
    return t if t.data_ptr() % 64 == 0 else t.clone()
