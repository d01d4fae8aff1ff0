"""The DLI behaviour on the robot: tracked poses in, at the DLI's own rate, a goal and a desired speed out.

The control loop runs at the camera rate (30 Hz); the DLI runs slower. Every
camera frame goes to :meth:`DLIBehaviour.update`, which keeps the DLI's own
sample grid and, when a sample is due, asks the predictor for the next goal
from the last six positions of the lure (the focal agent) and of the fish (its
neighbour). Two timings are offered:

* ``frames_per_call=None`` (default): samples every ``dt`` seconds (0.12 s, the
  DLI's training step), each interpolated between the two camera frames around
  its time, so the network sees the regular grid it was trained on;
* ``frames_per_call=4``: BOBI's timing, one camera frame in four (7.5 Hz), the
  frames used as they are.

With ``always_current_pos=False`` (BOBI's setting in its experiments) the DLI is
given its own previous goal as the lure's latest position instead of the
measured one, so the behaviour follows its own trajectory and the lure's lag
does not feed back; if the measured lure stays more than ``rescue_distance``
from that goal for more than ``rescue_after`` samples, the measured positions
are used until it is back (the "lure rescue"). A rescue restarts the DLI from
the lure's *measured* history (``rescue_history="measured"``, the default):
splicing one measured position after five previous goals, as BOBI does
(``"spliced"``), puts a jump of more than ``rescue_distance`` into the last
velocity of the window — beyond the sampler's 0.2 R step limit by itself, and
far outside the speeds the network was trained on (docs/control.md, "Rejected
draws in DLI-BP").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numba import njit

from lurebot_sim import constants
from lurebot_sim.dli.draw import FALLBACK_CLIP, FALLBACK_MEAN, FALLBACK_NONE, Draw
from lurebot_sim.tables import Table, value

#: Positions the predictor needs per agent (five velocities between six samples).
HISTORY = 6

_COUNT_KEYS = (
    "dli_samples",
    "dli_calls",
    "dli_goals_sent",
    "dli_goal_outside_tank",
    "dli_skipped_missing",
    "dli_rescue_samples",
    "dli_rejected_draws",
    "dli_fallback_mean",
    "dli_fallback_clip",
)

#: What a lure rescue feeds the DLI: the measured lure history, or one measured sample after the previous goals (BOBI).
RESCUE_HISTORIES = ("measured", "spliced")

#: How a goal is drawn: the DLI's rollout draw (``"retry"``: redrawn while the step is longer than 0.2 R or ends
#: outside the tank, then the mean, then the clipped mean: :mod:`lurebot_sim.dli.draw`), or BOBI's node
#: (``"once"``: one draw, no step limit, a draw that ends outside the tank is not sent; docs/control.md,
#: "At the wall").
DRAWS = ("retry", "once")


class StepPredictor(Protocol):
    """What the behaviour needs from a predictor (:class:`lurebot_sim.dli.rollout.DLIPredictor` is one).

    ``predict(focal, neighbour, var_coef=..., rng=...)`` takes (6, 2) position
    histories in metres, oldest first, and returns an object with ``goal``
    (1, 2) m, ``speed`` (1,) m/s, ``rejected`` (1,) and ``fallback`` (1,) arrays.
    """

    dt: float

    def predict(self, focal: np.ndarray, neighbour: np.ndarray, var_coef: float | None = None,
                rng: np.random.Generator | None = None) -> Any: ...


@dataclass(frozen=True)
class BehaviourConfig(Table):
    """How the DLI is run on the robot.

    dt : seconds between DLI samples on the regular grid (used when
        ``frames_per_call`` is None).
    frames_per_call : if set, sample every n-th camera frame instead (BOBI: 4); a table writes None as 0.
    frame_period : camera/control period, s.
    always_current_pos : feed the measured lure position (True) or the previous
        goal (False, BOBI's experiments) as the focal agent's latest position.
    var_coef : fraction of the predicted variance sampled: 1 (default) samples
        the network's Gaussian as the paper's simulations do, 0 gives the mean
        prediction (BOBI's final robot experiments).
    tank_radius : m; a goal at or beyond ``tank_radius - goal_margin`` from the
        centre is not sent.
    goal_margin : m, see ``tank_radius``.
    rescue_distance, rescue_after : the lure rescue of ``always_current_pos=False``
        (BOBI: 6 cm, more than 5 samples).
    rescue_history : ``"measured"`` (default): a rescue sample feeds the last
        six measured lure positions, so every velocity in the window is one the
        lure had; ``"spliced"``: BOBI's scheme, the measured position appended
        after the previous goals (a velocity jump of at least
        ``rescue_distance / dt`` in the window).
    draw : ``"retry"`` (default): the DLI's rollout draw, as DLI-SP and DLI-ideal
        draw; ``"once"``: BOBI's node, one draw per call without a step limit, a
        draw ending outside the tank not sent (the previous goal stays and is fed
        back); with ``var_coef = 0`` the mean, not sent when it ends outside.
        Needs a DLI predictor (:class:`~lurebot_sim.dli.rollout.DLIPredictor`).
    """

    dt: float = value(constants.ANALYSIS_DT, 0.0, unit="s", lo_open=True, table=False)
    frames_per_call: int | None = value(None, 1, 30, "frames", "more than 30 frames is under one DLI call a second",
                                        kind=int, optional=True, null=0)
    frame_period: float = value(constants.CONTROL_TIMESTEP, 0.0, unit="s", lo_open=True, table=False)
    always_current_pos: bool = value(False)
    var_coef: float = value(1.0, 0.0, 1.0, "", "a fraction of the predicted variance")
    tank_radius: float = value(constants.TANK_RADIUS, 0.0, unit="m", lo_open=True, table=False)
    goal_margin: float = value(0.0, 0.0, 0.1, "m", "a wider margin keeps every goal in the tank's inner 60 %")
    rescue_distance: float = value(0.06, 0.0, constants.TANK_RADIUS, "m", "at most the tank radius", lo_open=True)
    rescue_after: int = value(5, 0, 100, "samples", "12 s of a lure away from its goal")
    rescue_history: str = value("measured", choices=RESCUE_HISTORIES)
    draw: str = value("retry", choices=DRAWS)

    @classmethod
    def bobi(cls, **kw) -> "BehaviourConfig":
        """BOBI's timing: one camera frame in four, previous goal fed back."""
        return cls(**{"frames_per_call": 4, "always_current_pos": False, **kw})

    @property
    def interval(self) -> float:
        """Seconds between two DLI samples."""
        return self.dt if self.frames_per_call is None else self.frames_per_call * self.frame_period


class DLIBehaviour:
    """The DLI behaviour of ``n`` robots: tracked lure and fish positions, one camera frame at a time, into goals.

    All robots see camera frames at the same times and share the sample timing
    (``dt``, ``frames_per_call``, ``frame_period``); the rest of each
    :class:`BehaviourConfig` is per robot. When a DLI sample falls due, the
    windows of all robots are built at once and the network is called once for
    all: robots with the same ``groups[i]`` form one group, their rows in robot
    order, each group's outputs the bits of a call of its own
    (:meth:`~lurebot_sim.dli.model.DLIModel.predict_groups`); so a robot's goals
    depend on its group, never on what else shares the call. The draw that
    follows is :mod:`lurebot_sim.dli.rollout`'s, each robot with its own generator.

    predictors : one :class:`~lurebot_sim.dli.rollout.DLIPredictor` (or one per robot, all of one network): its
        ``dt``, ``radius``, draw limits and counters; or any :class:`StepPredictor`, asked robot by robot.
    configs : one :class:`BehaviourConfig`, or one per robot (default: one robot's default).
    rngs : one generator, or one per robot (default: fresh ones).
    groups : which robots share a network call (the same value); default all robots, one group.
    neighbours : fish each robot's DLI sees: 1 (a pair: ``update`` takes one neighbour per robot), or K > 1 (a
        lure among a group: ``update`` takes (n, K, 2), every fish; the DLI's windows are the group's,
        :func:`~lurebot_sim.dli.dataset.group_window_features` in the network's arena, and a pair network keeps
        the prediction of one fish by ``selection``, :meth:`~lurebot_sim.dli.model.DLIModel.predict_neighbours`;
        a fish whose last six samples are not all seen is left out of that sample's windows).
    selection : ``"closest"`` or ``"highest_acc"`` (groups only).
    """

    @classmethod
    def on_frames(cls, predictor, behaviour, n: int, period: float, what: str, *, seed: int | None = None,
                  rngs=None, groups=None, neighbours: int = 1, selection: str = "closest") -> "DLIBehaviour":
        """The behaviour of ``n`` robots whose controller runs every ``period`` s (``what``, named in the error):
        ``behaviour`` one :class:`BehaviourConfig` (or None: the default) for all, or one per robot; ``rngs`` one
        generator per robot, else ``n`` generators from ``seed``. Both run on camera frames, so every robot's
        ``frame_period`` must equal ``period``."""
        configs = behaviour if isinstance(behaviour, (list, tuple)) else [behaviour or BehaviourConfig()] * n
        rngs = rngs if rngs is not None else [np.random.default_rng(seed) for _ in range(n)]
        out = cls(predictor, configs, rngs, groups=groups, neighbours=neighbours, selection=selection)
        for c in out.configs:
            if not math.isclose(c.frame_period, period, rel_tol=1e-9):
                raise ValueError(f"the behaviour's frame_period ({c.frame_period} s) must equal {what} ({period} s): "
                                 "both run on camera frames")
        return out

    def __init__(self, predictors, configs=None, rngs=None, groups=None, neighbours: int = 1,
                 selection: str = "closest"):
        configs = [configs] if isinstance(configs, BehaviourConfig) or configs is None else list(configs)
        configs = [c if c is not None else BehaviourConfig() for c in configs]
        if not all(isinstance(c, BehaviourConfig) for c in configs):
            raise TypeError("DLIBehaviour needs a BehaviourConfig per robot")
        predictors = list(predictors) if isinstance(predictors, (list, tuple)) else [predictors] * len(configs)
        if len(configs) == 1 and len(predictors) > 1:
            configs = configs * len(predictors)
        n = self.n = len(configs)
        rngs = list(rngs) if isinstance(rngs, (list, tuple)) else (
            [rngs] if rngs is not None else [np.random.default_rng() for _ in range(n)])
        if len(predictors) != n or len(rngs) != n:
            raise ValueError(f"DLIBehaviour needs one predictor and one generator per robot; got {n} configs, "
                             f"{len(predictors)} predictors, {len(rngs)} generators")
        for name in ("dt", "frames_per_call", "frame_period"):
            values = {getattr(c, name) for c in configs}
            if len(values) != 1:
                raise ValueError(f"the robots share the DLI timing; BehaviourConfig.{name} differs: "
                                 f"{sorted(values, key=str)}")
        c0 = configs[0]
        self.dt, self.frames_per_call = c0.dt, c0.frames_per_call
        self.configs, self.predictors, self.rngs = configs, predictors, rngs
        self.groups = [0] * n if groups is None else list(groups)
        if len(self.groups) != n:
            raise ValueError(f"groups: {len(self.groups)} values for {n} robots")
        self.acp = np.array([c.always_current_pos for c in configs])
        self.goal_limit = np.array([c.tank_radius - c.goal_margin for c in configs])
        self.rescue_distance = np.array([float(c.rescue_distance) for c in configs])
        self.rescue_after = np.array([c.rescue_after for c in configs])
        self.measured = np.array([c.rescue_history == "measured" for c in configs])
        # A DLI predictor (its network, draw limits and counters) is run for all robots at once: one call of the
        # network, the draw of lurebot_sim.dli.draw. Any other predictor (StepPredictor) is asked robot by robot.
        self.vectorised = all(hasattr(p, "model") and hasattr(p, "max_tries") for p in predictors)
        self.once = np.array([c.draw == "once" for c in configs])
        if self.once.any() and not self.vectorised:
            raise ValueError("BehaviourConfig.draw = 'once' (BOBI's single draw) needs a DLI predictor "
                             "(lurebot_sim.dli.rollout.DLIPredictor); another StepPredictor draws its own goals")
        self.var = np.array([float(c.var_coef) for c in configs])
        self.dt_pred = float(predictors[0].dt)
        self.model = None
        if self.vectorised:
            models = {id(p.model): p.model for p in predictors}
            units = {(float(p.dt), float(p.radius)) for p in predictors}
            if len(models) != 1 or len(units) != 1:
                raise ValueError(f"the robots share one DLI network (and its dt and radius); got "
                                 f"{len(models)} networks, (dt, radius) {sorted(units)}")
            self.model = next(iter(models.values()))
            self.dt_pred, self.radius = units.pop()
            self.max_tries = np.array([int(p.max_tries) for p in predictors])
            self.max_step = np.array([float(p.max_step) for p in predictors])
            if (self.max_tries < 1).any() or not (self.max_step > 0).all():
                raise ValueError(f"max_tries must be >= 1 and max_step > 0; got {self.max_tries.tolist()}, "
                                 f"{self.max_step.tolist()}")
        if not isinstance(neighbours, (int, np.integer)) or neighbours < 1:
            raise ValueError(f"neighbours must be an integer >= 1 (the fish each DLI sees); got {neighbours!r}")
        self.k = int(neighbours)
        self.selection = selection
        if self.k > 1 and not self.vectorised:
            raise ValueError(f"a DLI among {self.k} fish needs a DLIPredictor (its network sees the group's windows); "
                             f"got {type(predictors[0]).__name__}")
        self.counts = {k: np.zeros(n, np.int64) for k in _COUNT_KEYS}
        #: Network calls made and their group sizes (one list per call).
        self.calls: list[list[int]] = []
        self.reset()

    @property
    def config(self) -> BehaviourConfig:
        """Robot 0's configuration."""
        return self.configs[0]

    @property
    def predictor(self):
        return self.predictors[0]

    def reset(self, rngs=None) -> None:
        """Start a new episode (counters are kept; see :meth:`reset_counts`)."""
        if rngs is not None:
            self.rngs = list(rngs) if isinstance(rngs, (list, tuple)) else [rngs]
        n = self.n
        self.frames = 0
        self.prev: tuple[float, np.ndarray, np.ndarray] | None = None
        self.next_due: float | None = None
        self.samples = 0  # entries in the windows (at most HISTORY), the same for every robot
        self.seen = np.zeros((n, HISTORY, 2))
        self.fed = np.zeros((n, HISTORY, 2))
        # A group's fish: (robot, history, fish, 2), so that the history axis is the second, as in a pair's.
        self.neighbour = np.zeros((n, HISTORY, 2)) if self.k == 1 else np.zeros((n, HISTORY, self.k, 2))
        self.has_goal = np.zeros(n, bool)
        self.goal = np.zeros((n, 2))
        self.speed = np.full(n, math.nan)
        self.lost = np.zeros(n, np.int64)
        self.rescuing = np.zeros(n, bool)
        #: Time of the last DLI sample.
        self.sample_time = math.nan

    def reset_counts(self) -> None:
        for c in self.counts.values():
            c[:] = 0

    def counts_of(self, i: int) -> dict[str, int]:
        return {k: int(v[i]) for k, v in self.counts.items()}

    def describe(self, i: int = 0) -> dict[str, Any]:
        """A JSON-ready record of how robot ``i``'s DLI was run, for episode metadata."""
        c = self.configs[i]
        return {"dli_interval_s": c.interval, "dli_timing": "grid" if c.frames_per_call is None else
                f"1 in {c.frames_per_call} frames", "model_dt_s": float(self.dt_pred),
                "always_current_pos": c.always_current_pos, "var_coef": c.var_coef, "goal_margin_m": c.goal_margin,
                "rescue_distance_m": c.rescue_distance, "rescue_after_samples": c.rescue_after,
                "rescue_history": c.rescue_history, "draw": c.draw}

    # -- per camera frame ------------------------------------------------------
    def update(self, time: float, focal, neighbour, active=None) -> dict[str, np.ndarray]:
        """One camera frame of every robot: the lure's (focal) and the fish's (neighbour) tracked positions
        (n, 2) m, NaN when not seen. Returns (n,) arrays ``sample`` (a DLI sample fell due), ``sent`` (a goal was
        sent), ``rejected``, ``fallback`` (the draw's); the goals are :attr:`goal`, :attr:`speed`, :attr:`has_goal`.

        ``time`` must increase from frame to frame. In grid timing several DLI samples may fall between two
        frames only if ``dt`` is shorter than the frame period; then the last one is returned.
        """
        n = self.n
        f = np.array(focal, dtype=float).reshape(n, -1)[:, :2]
        nb = (np.array(neighbour, dtype=float).reshape(n, -1)[:, :2] if self.k == 1 else
              np.array(neighbour, dtype=float).reshape(n, self.k, -1)[:, :, :2])
        active = np.ones(n, bool) if active is None else np.asarray(active, bool)
        prev = self.prev
        if prev is not None and not time > prev[0]:
            raise ValueError(f"frame times must increase; got {time!r} after {prev[0]!r}")
        out = {"sample": np.zeros(n, bool), "sent": np.zeros(n, bool), "rejected": np.zeros(n, np.int64),
               "fallback": np.zeros(n, np.int64)}
        if self.frames_per_call is not None:
            if self.frames % self.frames_per_call == 0:
                self._sample(float(time), f, nb, active, out)
        else:
            if self.next_due is None:
                self.next_due = time
            # Half a microsecond of slack absorbs the rounding of frame times.
            while self.next_due <= time + 5e-7:
                td = self.next_due
                if prev is None or td >= time:
                    fs, ns = f, nb
                else:  # interpolated onto the DLI's grid; a missing end makes the sample missing (NaN)
                    a = (td - prev[0]) / (time - prev[0])
                    fs = prev[1] + a * (f - prev[1])
                    ns = prev[2] + a * (nb - prev[2])
                self._sample(td, fs, ns, active, out)
                self.next_due = td + self.dt
        self.prev = (float(time), f, nb)
        self.frames += 1
        return out

    def _sample(self, time, focal, neighbour, active, out) -> None:
        from lurebot_sim.dli.dataset import window_features

        c = self.counts
        n = self.n
        for k in out:
            out[k][:] = 0
        out["sample"][:] = True
        self.sample_time = time
        c["dli_samples"] += 1
        _push(self.seen, focal)
        fed = focal.copy()
        whole = np.zeros(n, bool)  # rows whose fed window becomes the measured one (a "measured" rescue)
        judge = ~self.acp & self.has_goal
        if judge.any():
            # An unseen lure neither confirms nor refutes the goal.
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
            # A rescue feeds the whole window from the measurements: the previous goals ran away from the lure,
            # and one measured sample after them is a jump no fish makes ("measured"; BOBI splices one in).
            whole = resc & self.measured
            fed = np.where((judge & ~self.rescuing)[:, None], self.goal, fed)
        _push(self.fed, fed)
        if whole.any():
            self.fed[whole] = self.seen[whole]
        _push(self.neighbour, neighbour)
        self.samples = min(self.samples + 1, HISTORY)
        if self.samples < HISTORY:
            return
        # A lost track leaves a gap the network cannot read: keep the last goal.
        if self.k == 1:
            ready = active & np.isfinite(self.fed).all((1, 2)) & np.isfinite(self.neighbour).all((1, 2))
        else:
            complete = np.isfinite(self.neighbour).all((1, 3))  # (robots, fish): all six samples seen
            ready = active & np.isfinite(self.fed).all((1, 2)) & complete.any(1)
        c["dli_skipped_missing"] += active & ~ready
        rows: dict[int, list[int]] = {}
        for i in np.flatnonzero(ready).tolist():
            rows.setdefault(self.groups[i], []).append(i)
        if not rows:
            return
        members = [np.array(m) for m in rows.values()]
        order = np.concatenate(members)
        if self.k > 1:
            from lurebot_sim.dli.dataset import group_window_features

            neigh = self.neighbour[order].transpose(0, 2, 1, 3)  # (rows, fish, history, 2)
            mask = complete[order]
            x = group_window_features(self.fed[order], np.where(mask[:, :, None, None], neigh, 0.0), self.dt_pred,
                                      self.radius, self.model.walls)
            sizes = [m.size for m in members]
            bounds = np.cumsum([0, *sizes]).tolist()
            parts = [self.model.predict_neighbours(x[a:b], mask[a:b], selection=self.selection)
                     for a, b in zip(bounds[:-1], bounds[1:])]  # each group a call of its own
            mu = np.concatenate([q[0] for q in parts])
            sigma = np.concatenate([q[1] for q in parts])
            self.calls.append(sizes)
            goal, speed, rejected, fallback = self._draw(order, mu, sigma)
        elif self.vectorised:
            x = window_features(self.fed[order], self.neighbour[order], self.dt_pred, self.radius, self.model.walls)
            sizes = [m.size for m in members]
            mu, sigma = self.model.predict_groups(x, sizes)
            self.calls.append(sizes)
            goal, speed, rejected, fallback = self._draw(order, mu, sigma)
        else:
            goal, speed, rejected, fallback = self._ask(order)
        c["dli_calls"][order] += 1
        c["dli_rejected_draws"][order] += rejected
        c["dli_fallback_mean"][order] += fallback == FALLBACK_MEAN
        c["dli_fallback_clip"][order] += fallback == FALLBACK_CLIP
        out["rejected"][order], out["fallback"][order] = rejected, fallback
        inside = np.isfinite(goal).all(1)
        inside[inside] = _hypot(goal[inside, 0], goal[inside, 1]) < self.goal_limit[order[inside]]
        c["dli_goal_outside_tank"][order[~inside]] += 1  # a goal outside the tank is not sent
        sent = order[inside]
        c["dli_goals_sent"][sent] += 1
        self.goal[sent], self.speed[sent], self.has_goal[sent] = goal[inside], speed[inside], True
        out["sent"][sent] = True

    def _ask(self, rows: np.ndarray):
        """Each robot's own predictor (a :class:`StepPredictor`) for its next goal, robot by robot."""
        goal, speed = np.empty((rows.size, 2)), np.empty(rows.size)
        rejected, fallback = np.zeros(rows.size, np.int64), np.zeros(rows.size, np.int64)
        for j, i in enumerate(rows.tolist()):
            pred = self.predictors[i].predict(self.fed[i].copy(), self.neighbour[i].copy(), var_coef=self.var[i],
                                              rng=self.rngs[i])
            goal[j] = np.asarray(pred.goal, dtype=float).reshape(-1, 2)[0]
            speed[j] = float(np.asarray(pred.speed, dtype=float).reshape(-1)[0])
            rejected[j] = int(np.asarray(pred.rejected).reshape(-1)[0])
            fallback[j] = int(np.asarray(pred.fallback).reshape(-1)[0])
        return goal, speed, rejected, fallback

    def _draw(self, rows: np.ndarray, mu: np.ndarray, sigma: np.ndarray):
        """The DLI's draw for the robots ``rows``, each with its own generator (:mod:`lurebot_sim.dli.rollout`).

        Every try round draws, for each robot still trying, its two normals from its own generator; after
        :data:`_ROUNDS` rounds a robot still trying takes its remaining tries from one block of its generator
        (a generator's normals do not depend on how the calls are cut, so the first k of a block are its next k
        draws of size 2; the generator is put back and advanced by exactly the draws it used). Returns goal
        (k, 2) m, speed (k,) m/s, rejected, fallback (k,), and adds each robot's counts to its predictor's.
        """
        radius, dt = self.radius, self.dt_pred
        k = rows.size
        p, v = np.empty((k, 2)), np.empty((k, 2))
        _draw_start(self.fed, rows, radius, dt, p, v)
        once = self.once[rows]
        # BOBI's single draw has no step limit: only the tank bounds it.
        max_step = np.where(once, math.inf, self.max_step[rows])
        d = Draw(p, v, mu, sigma, dt, self.var[rows], max_step, self.model.noise_axes(p),
                 self.model.walls.inner / radius)
        tries = np.where(d.var > 0.0, np.where(once, 1, self.max_tries[rows]), 0)
        todo = np.flatnonzero(tries > 0)
        rngs = self.rngs
        rounds = min(int(tries.max(initial=0)), _ROUNDS)
        for t in range(rounds):
            todo = todo[tries[todo] > t]
            if todo.size == 0:
                break
            todo = d.round(todo, np.concatenate([rngs[i].standard_normal((1, 2)) for i in rows[todo].tolist()]))
        for j in todo[tries[todo] > rounds].tolist():
            rng = rngs[int(rows[j])]
            state = rng.bit_generator.state
            z = rng.standard_normal((int(tries[j]) - rounds, 2))
            used = d.tries(j, z)
            if used < z.shape[0]:
                rng.bit_generator.state = state
                rng.standard_normal((used, 2))
        st = d.finish()
        goal = st.position * radius
        # BOBI's node does not fall back: a draw (or, with var_coef 0, a mean) ending outside the tank is not sent.
        dropped = once & (st.fallback != FALLBACK_NONE)
        if dropped.any():
            goal[dropped] = math.nan
            st.fallback[dropped] = FALLBACK_NONE
        last = self.fed[rows, -1]
        speed = np.hypot((goal[:, 0] - last[:, 0]) / dt, (goal[:, 1] - last[:, 1]) / dt)
        for j, i in enumerate(rows.tolist()):
            pc = self.predictors[i].counts
            rj = int(st.rejected[j])
            pc["dli_agent_steps"] += 1
            pc["dli_rejected_draws"] += rj
            pc["dli_steps_with_rejection"] += rj > 0
            pc["dli_fallback_mean"] += int(st.fallback[j] == FALLBACK_MEAN)
            pc["dli_fallback_clip"] += int(st.fallback[j] == FALLBACK_CLIP)
        return goal, speed, st.rejected, st.fallback


#: Try rounds of the DLI's draw made for all robots still trying before each goes on alone.
_ROUNDS = 2


@njit(cache=True, nogil=True)
def _draw_start(fed, rows, radius, dt, p, v):
    """Each robot's normalised position (pulled onto the disc: a tracking error outside the tank would make every
    draw invalid) and velocity from its fed window."""
    w = fed.shape[1]
    for j in range(rows.shape[0]):
        i = rows[j]
        p0 = fed[i, w - 1, 0] / radius
        p1 = fed[i, w - 1, 1] / radius
        v[j, 0] = (fed[i, w - 1, 0] - fed[i, w - 2, 0]) / (radius * dt)
        v[j, 1] = (fed[i, w - 1, 1] - fed[i, w - 2, 1]) / (radius * dt)
        r = np.hypot(p0, p1)
        if r > 1.0:
            s = r if r > 1e-300 else 1e-300
            p0, p1 = p0 / s, p1 / s
        p[j, 0], p[j, 1] = p0, p1


def _push(window: np.ndarray, value: np.ndarray) -> None:
    window[:, :-1] = window[:, 1:]
    window[:, -1] = value


def _hypot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``math.hypot`` per element (numpy's and the C library's round otherwise in the last bit for some arguments)."""
    return np.fromiter(map(math.hypot, x.tolist(), y.tolist()), float, x.size)
