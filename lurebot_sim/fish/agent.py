"""A burst-and-coast fish that is stepped from outside, watching its neighbours of any kind.

:class:`VirtualFish` implements :class:`lurebot_sim.agents.FishDriver`: the twin
advances it every control step (1/30 s) showing it the physical lure, a DLI
rollout advances it every 0.12 s showing it the DLI agent. Its kicks still
happen in continuous time, with the same :class:`~lurebot_sim.fish.model.KickRule`
as :func:`~lurebot_sim.fish.simulate.simulate_fish`.

What the fish knows of its neighbours at a kick
-----------------------------------------------
``neighbour`` is one :class:`~lurebot_sim.agents.AgentState` or a sequence of
them, always in the same order (the twin passes its lures, then the other fish);
the kick rule sees them nearest first and picks among them by its rule
(``neighbour_selection``: the nearest or the most influential). A kick at time t_k inside
``advance(time, neighbour, neighbour_time)`` uses each neighbour state passed in
that call, observed at ``neighbour_time`` (default: ``time``), moved along its
velocity to t_k: position p + v (t_k - neighbour_time), heading and peak speed as
observed. Over one step of 0.12 s this differs from a
gliding neighbour's true position by about v dt^2 / (2 tau0), about 1 mm at 15 cm/s.
An extrapolated position outside the arena is pulled back onto the nearest wall (counted,
``neighbour_clipped``); a neighbour with a non-finite position is not seen at
all: the kick feels only the wall (counted, ``neighbour_missing``).

A neighbour's "last peak speed", copied by the speed memory, is
``AgentState.peak_speed`` when the neighbour has bursts. For a neighbour without
bursts (``peak_speed`` None: the lure, a DLI agent) it is the highest speed the
neighbour was observed at over the last ``peak_window`` seconds (default 1 s;
0 means its current speed), one observation registered every 0.12 s whatever
the stepping rate (kept per neighbour, by its place in the sequence). Copying the current speed instead makes a fish
next to a bursting neighbour far too slow: the neighbour's speed is mostly
observed decayed, and the copies compound (docs/fish.md).
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np

from lurebot_sim.agents import AgentState
from lurebot_sim.fish.glide import glide
from lurebot_sim.fish.model import COUNT_NAMES, UTURN_COUNT, KickRule, Neighbour
from lurebot_sim.fish.params import BurstCoastParams
from lurebot_sim.trajectories.core import Trajectories

_CM = 100.0  # cm per metre: the model's units inside, SI outside

#: Default ``peak_window`` (s): how far back a fish looks for the highest speed of a
#: neighbour without bursts, its stand-in for the neighbour's last peak speed. 1 s
#: reproduces fish-pair statistics when the fish cannot see each other's peak speeds,
#: stepped at 0.12 s or 1/30 s (docs/fish.md).
PEAK_WINDOW = 1.0
#: The fish registers such a neighbour's speed once per this interval (s), the DLI's dt.
SPEED_SAMPLING = 0.12

#: Counters kept by :class:`VirtualFish` on top of the kick rule's.
AGENT_COUNT_NAMES = COUNT_NAMES + ("neighbour_clipped", "neighbour_missing")


class VirtualFish:
    """A stepping burst-and-coast fish (SI at the interface, the model's cm and s inside).

    Parameters
    ----------
    params : model coefficients (default: ``BurstCoastParams()``, the default preset).
    position : optional start position (2,) in metres; default uniform in the tank.
    heading : optional start heading in radians; default uniform.
    peak_window : seconds over which the highest observed speed of a neighbour without
        bursts stands in for its last peak speed (0: its current speed).

    Examples
    --------
    >>> import numpy as np
    >>> from lurebot_sim.agents import AgentState
    >>> lure = AgentState(np.array([0.05, 0.0]), np.array([0.0, 0.1]), np.pi / 2)
    >>> fish = VirtualFish()
    >>> s = fish.reset(np.random.default_rng(0), lure)
    >>> s = fish.advance(1.0, lure)
    >>> bool(np.hypot(*s.position) < 0.25)
    True
    """

    def __init__(self, params: BurstCoastParams | None = None, position=None, heading: float | None = None,
                 peak_window: float = PEAK_WINDOW):
        self.params = params if params is not None else BurstCoastParams()
        if not isinstance(self.params, BurstCoastParams):
            raise TypeError(f"params must be a BurstCoastParams; got {type(self.params).__name__}")
        if isinstance(peak_window, bool) or not isinstance(peak_window, (int, float)) \
                or not (math.isfinite(peak_window) and peak_window >= 0):
            raise ValueError(f"peak_window must be a non-negative number of seconds; got {peak_window!r}")
        self.peak_window = float(peak_window)
        self._speeds: list[deque] = []       # per neighbour without bursts: (time, speed) inside the window
        self._next_sample: list[float] = []
        if position is not None:
            position = np.asarray(position, dtype=float)
            if position.shape != (2,) or not np.all(np.isfinite(position)):
                raise ValueError(f"position must be two finite numbers in metres; got {position!r}")
            p = self.params.swimming()   # the walls the fish's centre swims in
            if p.walls.nearest(*(position * _CM).tolist())[0] < p.kick_margin:
                raise ValueError(f"start position {position.tolist()} m is outside the usable tank (radius "
                                 f"{(p.radius - p.kick_margin) / _CM} m" + (f", inner radius "
                                 f"{(p.inner_radius + p.kick_margin) / _CM} m" if p.inner_radius > 0 else "") + ")")
        if heading is not None and not math.isfinite(heading):
            raise ValueError(f"heading must be a finite angle in radians; got {heading!r}")
        self._start_position = position
        self._start_heading = heading
        self._walls = self.params.swim_walls
        self._rule: KickRule | None = None
        self._time = 0.0
        self._extra_counts = {"neighbour_clipped": 0, "neighbour_missing": 0}

    # -- FishDriver ---------------------------------------------------------------------

    def reset(self, rng: np.random.Generator, neighbour: AgentState, time: float = 0.0) -> AgentState:
        """Place the fish (random unless given), then let it kick at ``time`` seeing ``neighbour``."""
        if not math.isfinite(time):
            raise ValueError(f"time must be finite; got {time!r}")
        self._rule = rule = KickRule(self.params, rng)
        p = rule.params   # in the walls the fish's centre swims in
        self._extra_counts = {"neighbour_clipped": 0, "neighbour_missing": 0}
        self._speeds, self._next_sample = [], []
        self._observe(neighbour, float(time))
        if self._start_position is not None:
            x, y = (self._start_position * _CM).tolist()
        else:
            if p.inner_radius > 0.0:  # uniform in the corridor, kick_margin off both walls
                lo, hi = p.inner_radius + p.kick_margin, p.radius - p.kick_margin
                r = math.sqrt(lo * lo + (hi * hi - lo * lo) * rng.random())
            else:
                r = (p.radius - p.kick_margin) * math.sqrt(rng.random())
            a = rng.uniform(-math.pi, math.pi)
            x, y = r * math.cos(a), r * math.sin(a)
        phi = self._start_heading if self._start_heading is not None else float(rng.uniform(-math.pi, math.pi))
        self._t0, self._x0, self._y0, self._phi = float(time), x, y, phi
        self._v, self._tau = rule.fresh_speed(), 0.0
        self._time = float(time)
        self._kick(float(time), neighbour, float(time))
        return self.state(self._time)

    def advance(self, time: float, neighbour: AgentState, neighbour_time: float | None = None) -> AgentState:
        """Glide to ``time``, kicking whenever a glide ends on the way; return the state at ``time``.

        ``neighbour_time`` is when ``neighbour`` was observed (default ``time``).
        """
        if self._rule is None:
            raise RuntimeError("VirtualFish.advance() called before reset()")
        if not time >= self._time:
            raise ValueError(f"time must not decrease: got {time!r} after {self._time!r}")
        obs_time = float(time) if neighbour_time is None else float(neighbour_time)
        self._observe(neighbour, obs_time)
        while self._t0 + self._tau <= time:
            self._kick(self._t0 + self._tau, neighbour, obs_time)
        self._time = float(time)
        return self.state(self._time)

    def coast(self, time: float, n_plain: int) -> tuple[float, float, float, float, float, float] | None:
        """``advance(time, ...)`` when nothing the fish decides falls before ``time``: no kick due and no speed
        of its first ``n_plain`` neighbours (those without bursts: a twin's lures) to register. Then the
        neighbours are not needed, and the state comes back as floats (x, y, vx, vy, heading in SI, peak
        speed in m/s), the numbers :meth:`advance` gives; otherwise None (call :meth:`advance`).

        A neighbour's old speeds are dropped from the window lazily, at the next :meth:`advance`: they are read
        only at a kick, after that call has dropped every one older than the window, as each step would have.
        """
        if self._rule is None or not time >= self._time or self._t0 + self._tau <= time:
            return None
        due = self._next_sample
        for k in range(min(n_plain, len(due))):
            if time >= due[k] - 1e-9:
                return None
        self._time = float(time)
        x, y, speed = glide(time - self._t0, self._x0, self._y0, self._phi, self._v, self.params.tau0)
        speed = speed / _CM
        return (x / _CM, y / _CM, speed * math.cos(self._phi), speed * math.sin(self._phi), self._phi,
                self._v / _CM)

    # -- state --------------------------------------------------------------------------

    def state(self, time: float) -> AgentState:
        """The fish at ``time`` within its current glide, in SI units."""
        if not self._t0 <= time <= self._t0 + self._tau:
            raise ValueError(f"time {time!r} is outside the current glide [{self._t0}, {self._t0 + self._tau}] s")
        x, y, speed = glide(time - self._t0, self._x0, self._y0, self._phi, self._v, self.params.tau0)
        speed = speed / _CM
        return AgentState(
            position=np.array([x / _CM, y / _CM]),
            velocity=np.array([speed * math.cos(self._phi), speed * math.sin(self._phi)]),
            heading=self._phi,
            peak_speed=self._v / _CM,
        )

    @property
    def counts(self) -> dict[str, int]:
        """Kicks, redraws and fallbacks since the last reset (names in :data:`AGENT_COUNT_NAMES`, and
        ``wall_uturns`` when the fish makes U-turns)."""
        if self._rule is not None:
            rule_counts = self._rule.counts
        else:
            rule_counts = dict.fromkeys(COUNT_NAMES + ((UTURN_COUNT,) if self.params.makes_uturns else ()), 0)
        return {**rule_counts, **self._extra_counts}

    @property
    def kick_time(self) -> float:
        """When the current glide ends (the fish's next kick), s."""
        return self._t0 + self._tau

    @property
    def last_kick_time(self) -> float:
        """When the current glide began (the fish's last kick), s; the twin bends the drawn body from it."""
        return self._t0

    # -- helpers ------------------------------------------------------------------------

    def _observe(self, neighbour, obs_time: float) -> None:
        """Keep the speeds of each neighbour without bursts observed over the last ``peak_window`` seconds."""
        neighbours = _as_list(neighbour)
        while len(self._speeds) < len(neighbours):
            self._speeds.append(deque())
            self._next_sample.append(-math.inf)
        for k, nb in enumerate(neighbours):
            speeds = self._speeds[k]
            if nb.peak_speed is not None:
                speeds.clear()
                continue
            speed = math.hypot(float(nb.velocity[0]), float(nb.velocity[1]))
            # One sample per SPEED_SAMPLING seconds whatever the stepping rate, so that the
            # stand-in has the same statistics when stepped at 1/30 s as at 0.12 s.
            if math.isfinite(speed) and obs_time >= self._next_sample[k] - 1e-9:
                speeds.append((obs_time, speed))
                # On a fixed 0.12 s grid: at 1/30 s the registered samples are 0.1 or 0.133 s apart, 0.12 s on average.
                self._next_sample[k] += SPEED_SAMPLING
                if self._next_sample[k] <= obs_time:  # the first sample, or a gap longer than the interval
                    self._next_sample[k] = obs_time + SPEED_SAMPLING
            while speeds and speeds[0][0] < obs_time - self.peak_window:
                speeds.popleft()

    def _seen(self, neighbour, t: float, obs_time: float, x: float, y: float) -> list[Neighbour]:
        """What the fish at (x, y) cm sees of its neighbours at its kick time ``t``, nearest first."""
        out = []
        for k, nb in enumerate(_as_list(neighbour)):
            px, py = float(nb.position[0]), float(nb.position[1])
            vx, vy = float(nb.velocity[0]), float(nb.velocity[1])
            if not all(math.isfinite(a) for a in (px, py, vx, vy, nb.heading)):
                self._extra_counts["neighbour_missing"] += 1
                continue
            lag = t - obs_time
            nx, ny = (px + vx * lag) * _CM, (py + vy * lag) * _CM
            cx, cy = self._walls.clamp_point(nx, ny)
            if cx != nx or cy != ny:
                self._extra_counts["neighbour_clipped"] += 1
                nx, ny = cx, cy
            weight = 1.0
            if nb.peak_speed is not None:
                peak = nb.peak_speed
            else:  # a neighbour without bursts: a lure
                weight = self.params.lure_weight
                peak = max(sp for _, sp in self._speeds[k]) if self._speeds[k] else math.hypot(vx, vy)
            out.append(Neighbour(nx, ny, float(nb.heading), float(peak) * _CM, weight))
        if len(out) > 1:
            out.sort(key=lambda n: math.hypot(n.x - x, n.y - y))
        return out

    def _kick(self, t: float, neighbour, obs_time: float) -> None:
        x, y, _ = glide(t - self._t0, self._x0, self._y0, self._phi, self._v, self.params.tau0)
        phi, v, tau = self._rule.kick(x, y, self._phi, self._v, self._seen(neighbour, t, obs_time, x, y))
        self._t0, self._x0, self._y0, self._phi, self._v, self._tau = t, x, y, phi, v, tau


def _as_list(neighbour) -> list[AgentState]:
    return [neighbour] if isinstance(neighbour, AgentState) else list(neighbour)


def simulate_stepped_pair(hours: float, dt: float, seed=None, sample_dt: float = 0.12,
                          params: BurstCoastParams | None = None, show_peak_speed: bool = True,
                          peak_window: float | None = None) -> Trajectories:
    """Two :class:`VirtualFish` stepped together every ``dt`` s, sampled every ``sample_dt`` s.

    At each step each fish sees the other as it was at the previous step
    (``neighbour_time``), the way two stepped agents see each other in a loop.
    Samples between steps are taken by advancing both fish to the sample time with
    the same observations, which leaves their kicks unchanged. Used to check the
    stepping agent against :func:`~lurebot_sim.fish.simulate.simulate_fish`.
    ``show_peak_speed=False`` hides each fish's peak speed from the other (as for a
    neighbour without bursts), to calibrate ``peak_window``.
    """
    peak_window = PEAK_WINDOW if peak_window is None else peak_window
    for name, value in (("hours", hours), ("dt", dt), ("sample_dt", sample_dt)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number; got {value!r}")
    rng = np.random.default_rng(seed)
    a, b = VirtualFish(params, peak_window=peak_window), VirtualFish(params, peak_window=peak_window)
    shown = (lambda s: s) if show_peak_speed else (lambda s: dataclasses.replace(s, peak_speed=None))
    sa = shown(a.reset(rng, AgentState(np.zeros(2), np.zeros(2), 0.0, peak_speed=0.1)))
    sb = shown(b.reset(rng, sa))
    n = int(round(hours * 3600 / sample_dt))
    pos = np.empty((n, 2, 2))
    pos[0] = sa.position, sb.position
    seen_a, seen_b, seen_t = sa, sb, 0.0  # what each shows the other, and when
    k, m = 1, 1
    while m < n:
        t_step, t_sample = k * dt, m * sample_dt
        t = min(t_step, t_sample)
        sa = shown(a.advance(t, seen_b, neighbour_time=seen_t))
        sb = shown(b.advance(t, seen_a, neighbour_time=seen_t))
        if t_sample <= t_step:
            pos[m] = sa.position, sb.position
            m += 1
        if t_step <= t_sample:
            seen_a, seen_b, seen_t = sa, sb, t_step
            k += 1
    counts = {key: a.counts[key] + b.counts[key] for key in a.counts}
    return Trajectories(pos, sample_dt, ("fish0", "fish1"), roles={"fish0": "fish", "fish1": "fish"},
                        metadata={"counts": counts, "stepped_dt": dt, "seed": seed, "peak_window": peak_window,
                                  "show_peak_speed": show_peak_speed,
                                  "params": (params or BurstCoastParams()).to_dict()})
