"""The lure behaviours of the 2019 ring-corridor experiment: Despotic, Follower, Feedback-Initiative.

Papaspyros V, Bonnet F, Collignon B, Mondada F (2019), PLoS ONE 14:e0220559
(doi:10.1371/journal.pone.0220559) moved a lure among 5 zebrafish in a ring corridor
(inner radius 0.19 m, outer 0.29 m) with one of three behaviours (docs/facts.md,
"The 2019 ring-corridor rig"):

- **Despotic**: ignores the fish; goes round the corridor at its own pace in its own direction;
- **Follower**: takes the direction of the fish around it and stops when they stop;
- **Feedback-Initiative**: leads in its direction; when the fish do not follow it for a while,
  it turns back towards them (it adapts its initiative to the fish's response); like the Despotic, it may
  also turn of its own accord (``reversal_rate``).

Each is a rule for the lure's *direction* on the corridor's centre line, decided every
``step`` seconds from the fish positions the top camera gives (the controllers see
observations only). The goal the PID drives the robot to is carried along a circle of
``radius`` at ``angular_speed`` in that direction and kept at most ``lead`` radians ahead of
the lure, so that a lure held back (a slip, the robot's lag) is waited for. The circle's centre
may lie off the corridor's (``centre_x``, ``centre_y``: the real robot's path did), and its
radius and angular speed may wander about their means (``radius_sd``, ``speed_sd``: two
Ornstein-Uhlenbeck processes, as the real lure's did); a lure that moves in bursts (the Follower's and
the Feedback-Initiative's) may draw each burst's angular speed (``burst_speed_sd``). A direction of 0
stops the goal where it is. The structure (a window of the corridor ahead of and behind the
lure, a group threshold, a time before the lure gives up leading) is that of the Social Fish
Model of the authors' robot software (``epfl-mobots/epfl_models``, ``socialFishModel.cpp``,
commit 08ec3aebb86997eb442a00faba33771ef3c4749f; its settings in ``epfl-mobots/cats_samsar``,
``config/cats2-epfl-discrete-circular.xml``, commit 00c3f2a53b2f2d4abc180b5f51925b6aab1e34b4);
the rules here are written for this twin, not translated from that code, and the values the
public record leaves open are fitted to the shared trials' lure tracks or marked unfitted
(docs/twin_calibration.md, "The 2019 rig").
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any, Sequence

import numpy as np

from lurebot_sim.angles import wrap_angle
from lurebot_sim.controllers.pid import PIDConfig
from lurebot_sim.controllers.policy import ObservationKeys, Policy
from lurebot_sim.tables import Table, TableError, value

#: The three behaviours, as the experiment files name them.
KINDS = ("despotic", "follower", "feedback_initiative")

_CORRIDOR = "the corridor's centre line lies between its walls (0.19 and 0.29 m)"
_OFFSET = "an offset of 2 cm takes the goal circle within 3 cm of a wall"
_SPEED = "a lure at 1.5 rad/s on 0.24 m runs at 36 cm/s, beyond the robot's reach in the corridor"


@dataclass(frozen=True)
class RingBehaviourConfig(Table):
    """``[lure]``: which behaviour drives the lure in the ring corridor, and its parameters."""

    kind: str = value("despotic", choices=KINDS, doc="the behaviour (docs/twin_calibration.md, \"The 2019 rig\")")
    radius: float = value(0.240, 0.19, 0.29, "m", _CORRIDOR,
                          doc="radius of the circle the goal runs on (fitted on the Despotic lure's tracks: "
                              "docs/twin_calibration.md)")
    angular_speed: float = value(0.30, 0.0, 1.5, "rad/s", _SPEED,
                                 doc="the goal's angular speed when the lure moves (fitted per behaviour)")
    direction: int = value(-1, choices=(-1, 1),
                           doc="the Despotic lure's direction and every lure's first: -1 clockwise, +1 counter-clockwise")
    reversal_rate: float = value(0.0, 0.0, 1.0, "1/s", "one reversal a second is the fish's own order",
                                 doc="spontaneous reversals per second of the Despotic lure and of the "
                                     "Feedback-Initiative's (a draw at each decision; the Follower's direction is "
                                     "its group's)")
    stop_rate: float = value(1.4e-4, 0.0, 0.1, "1/s", "a pause every 10 s would be most of the lure's time",
                             doc="the Despotic lure's pauses per second of motion (a draw at each decision while it "
                                 "moves; 0: none; fitted: one pause in the 118 min of the fit trials 1-4)")
    stop_duration: float = value(20.0, 0.0, 120.0, "s", "two minutes is longer than any pause the trials show",
                                 lo_open=True,
                                 doc="how long each pause of the Despotic lure lasts, then it goes on in its direction "
                                     "(fitted: the real pauses last 20.0-20.4 s)")
    centre_x: float = value(0.0064, -0.02, 0.02, "m", _OFFSET,
                            doc="the goal circle's centre, x, in the corridor's frame: where the robot's path "
                                "lies off the corridor's centre (fitted on the Despotic lure's tracks)")
    centre_y: float = value(-0.0030, -0.02, 0.02, "m", _OFFSET, doc="the goal circle's centre, y (as centre_x)")
    radius_sd: float = value(0.0024, 0.0, 0.02, "m", "2 cm of wander is a fifth of the corridor's width",
                             doc="SD of the goal radius's wander about `radius` (an Ornstein-Uhlenbeck process; "
                                 "0: none; fitted on the Despotic lure's tracks)")
    radius_tau: float = value(1.1, 0.0, 600.0, "s", "beyond 10 min the wander outlasts a trial", lo_open=True,
                              doc="correlation time of the radius's wander (fitted on the Despotic lure's tracks)")
    radius_order: int = value(1, choices=(1, 2),
                              doc="the radius's wander: 1, an Ornstein-Uhlenbeck process (its path jumps every "
                                  "period); 2, that process passed through a second stage of the same time (a "
                                  "smooth path of the same SD, which a robot can follow without losing its lure: "
                                  "the Follower's and the Feedback-Initiative's centimetre of wander)")
    speed_sd: float = value(0.0143, 0.0, 0.8, "rad/s", "beyond 0.8 rad/s the wander exceeds the fastest real "
                            "bursts (the Follower's p90, 0.71-0.80 rad/s)",
                            doc="SD of the angular speed's wander about `angular_speed` (Ornstein-Uhlenbeck; "
                                "the speed is kept >= 0; 0: none; fitted on the Despotic lure's tracks)")
    speed_tau: float = value(1.0, 0.0, 600.0, "s", "beyond 10 min the wander outlasts a trial", lo_open=True,
                             doc="correlation time of the angular speed's wander (chosen by a scan on the "
                                 "Despotic lure's tracks)")
    burst_speed_sd: float = value(0.0, 0.0, 0.5, "rad/s", "beyond 0.5 rad/s most bursts would stop or outrun the "
                                  "robot", doc="SD of the angular speed drawn for each burst (each start in a new "
                                               "direction or from a stop) about `angular_speed`, kept within 0-1.5 "
                                               "rad/s; 0: every burst at `angular_speed` (fitted per behaviour)")
    lead: float = value(0.35, 0.02, 1.5, "rad", "beyond 1.5 rad the goal is across the corridor's curve",
                        doc="the goal's largest angle ahead of the lure")
    step: float = value(0.25, 0.0, 5.0, "s", "a decision slower than 5 s misses the fish's reversals", lo_open=True,
                        doc="seconds between two decisions of the direction")
    window_ahead: float = value(math.radians(45.0), 0.0, math.pi, "rad", "half the ring at most",
                                doc="the corridor ahead of the lure where fish count as its group")
    window_behind: float = value(math.radians(72.0), 0.0, math.pi, "rad", "half the ring at most",
                                 doc="the corridor behind the lure where fish count as its group (and as followers)")
    group_threshold: int = value(3, 1, 5, "", "five fish in the 2019 trials", doc="fish that make a group")
    patience: float = value(2.5, 0.0, 60.0, "s", "a minute without followers is longer than any trial shows",
                            doc="Feedback-Initiative: seconds without followers before the lure turns to the fish")
    still: float = value(0.05, 0.0, 1.0, "rad/s", "zebrafish in the corridor swim at about 0.3-0.5 rad/s",
                         doc="a fish or a group slower than this about the centre is still")
    fetch: float = value(0.0, 0.0, 0.1, "m", "10 cm is beyond any magnet's reach in the twin's ranges",
                         doc="a lure further than this from its robot is fetched: the goal is the lure's own "
                             "position, at rest, until the robot is within half of it, then the behaviour goes on "
                             "from where the lure is (0: never; a lure left behind otherwise waits for a goal "
                             "circle it may lie off)")
    goal_period: float = value(0.12, 0.0, 1.0, "s", "a goal older than 1 s lags the lure by its own length",
                               lo_open=True, doc="seconds between two goals sent to the PID (each resets it)")
    period: float = value(1.0 / 30.0, 0.0, 1.0, "s", "one camera frame", lo_open=True,
                          doc="the control period (set by the runner from the twin)")

    def __post_init__(self):
        super().__post_init__()
        if self.step + 1e-12 < self.period:
            raise TableError("step", f"a decision step of {self.step} s is shorter than the control period "
                                     f"({self.period} s)")


class RingBehaviour:
    """The direction rule and the carried goal of ``n`` lures (one :class:`RingBehaviourConfig` each).

    :meth:`update` takes every lure's position (n, 2) and every fish position its lure's camera sees
    (n, F, 2), NaN where not seen, in the corridor's frame (its centre at the origin), and returns the
    goals (n, 2), desired speeds (n,) and whether each has a goal (n,).
    """

    def __init__(self, configs: Sequence[RingBehaviourConfig], rngs: Sequence[np.random.Generator]):
        if len(configs) != len(rngs):
            raise ValueError(f"one generator per lure: {len(configs)} configurations, {len(rngs)} generators")
        self.configs = list(configs)
        self.rngs = list(rngs)
        self.n = len(self.configs)
        self.reset()

    def reset(self) -> None:
        self.heading = np.array([float(c.direction) for c in self.configs])
        self.goal_angle = np.full(self.n, math.nan)
        self.next_decision = np.zeros(self.n)
        self.next_goal = np.zeros(self.n)
        self.sent = np.zeros(self.n, bool)
        self.unfollowed = np.zeros(self.n)
        self.paused_until = np.full(self.n, -math.inf)  # the Despotic lure's pause (stop_rate) ends then
        self.resume = self.heading.copy()  # and it goes on this way
        # The goal circle's wander about its radius and angular speed (m, rad/s), from their means at the start.
        self.radius_dev = np.zeros(self.n)
        self.radius_stage = np.zeros(self.n)  # the first stage of a radius wander of order 2
        self.speed_dev = np.zeros(self.n)
        # Each burst's own angular speed (rad/s): `angular_speed` until a burst draws one (burst_speed_sd > 0).
        self.burst_speed = np.array([c.angular_speed for c in self.configs])
        self._fish_angle: list[np.ndarray | None] = [None] * self.n
        self.counts = {k: np.zeros(self.n, np.int64) for k in ("ring_decisions", "ring_reversals", "ring_stops",
                                                              "ring_no_lure", "ring_fetches")}
        self.fetching = np.zeros(self.n, bool)

    def counts_of(self, i: int) -> dict[str, int]:
        return {k: int(v[i]) for k, v in self.counts.items()}

    # -- the direction rules -----------------------------------------------------------------

    def _group(self, c: RingBehaviourConfig, h: float, phi: float, fish_phi: np.ndarray) -> np.ndarray:
        """Which fish lie in the lure's window (ahead and behind along its heading; both ways when still)."""
        rel = wrap_angle(fish_phi - phi) * (h if h != 0 else 1.0)
        ahead, behind = (c.window_ahead, c.window_behind) if h != 0 else (max(c.window_ahead, c.window_behind),) * 2
        return np.isfinite(rel) & (rel <= ahead) & (rel >= -behind)

    def _towards_fish(self, phi: float, fish_phi: np.ndarray, h: float) -> float:
        """The direction from the lure to the fish's circular mean (the present heading when none is seen)."""
        seen = np.isfinite(fish_phi)
        if not seen.any():
            return h
        mean = math.atan2(float(np.sin(fish_phi[seen]).sum()), float(np.cos(fish_phi[seen]).sum()))
        d = float(wrap_angle(mean - phi))
        return h if d == 0 else math.copysign(1.0, d)

    def _turns_of_itself(self, i: int, c: RingBehaviourConfig) -> bool:
        """A spontaneous reversal at this decision: a draw of probability ``reversal_rate`` x ``step`` (none, and
        no draw, at a rate of 0)."""
        return c.reversal_rate > 0 and self.rngs[i].random() < c.reversal_rate * c.step

    def _decide(self, i: int, phi: float, fish: np.ndarray) -> float:
        c, h = self.configs[i], float(self.heading[i])
        fish_phi = np.arctan2(fish[:, 1], fish[:, 0])
        prev = self._fish_angle[i]
        self._fish_angle[i] = fish_phi
        if c.kind == "despotic":
            h = h if h != 0 else float(self.resume[i])  # after a pause
            return -h if self._turns_of_itself(i, c) else h
        omega = (wrap_angle(fish_phi - prev) / c.step) if prev is not None else np.full_like(fish_phi, np.nan)
        if c.kind == "follower":
            group = self._group(c, h, phi, fish_phi)
            moving = group & np.isfinite(omega)
            if group.sum() >= c.group_threshold and moving.any():
                w = float(omega[moving].mean())
                return 0.0 if abs(w) < c.still else math.copysign(1.0, w)
            return self._towards_fish(phi, fish_phi, h if h != 0 else float(c.direction))
        # feedback_initiative: lead, and turn spontaneously at `reversal_rate`; turn to the fish after `patience`
        # seconds without followers
        if h == 0:
            h = float(c.direction)
        if self._turns_of_itself(i, c):
            self.unfollowed[i] = 0.0
            return -h
        rel = wrap_angle(fish_phi - phi) * h
        behind = np.isfinite(rel) & (rel < 0) & (rel >= -c.window_behind)
        following = behind & np.isfinite(omega) & (omega * h > c.still)
        if following.sum() >= c.group_threshold:
            self.unfollowed[i] = 0.0
            return h
        self.unfollowed[i] += c.step
        if self.unfollowed[i] > c.patience:
            self.unfollowed[i] = 0.0
            return self._towards_fish(phi, fish_phi, h)
        return h

    # -- the goal circle ----------------------------------------------------------------------

    @staticmethod
    def _on_circle(c: RingBehaviourConfig, radius: float, angle: float) -> tuple[float, float]:
        return c.centre_x + radius * math.cos(angle), c.centre_y + radius * math.sin(angle)

    def _wander(self, i: int, c: RingBehaviourConfig) -> None:
        """One control period of the radius's and the angular speed's Ornstein-Uhlenbeck wander (exact update:
        x <- a x + sd sqrt(1 - a^2) N(0, 1), a = exp(-period / tau); stationary SD ``sd``). A radius of
        ``radius_order`` 2 follows such a process (of SD ``sd`` sqrt(2)) through a first-order lag of the same
        time, y <- a y + (1 - a) x: a stationary SD of ``sd`` (the lag of time tau halves the variance of a
        process of correlation time tau), an autocorrelation (1 + t / tau) exp(-t / tau)."""
        for dev, sd, tau in ((self.radius_dev, c.radius_sd, c.radius_tau), (self.speed_dev, c.speed_sd, c.speed_tau)):
            if sd > 0:
                a = math.exp(-c.period / tau)
                if dev is self.radius_dev and c.radius_order == 2:
                    x = self.radius_stage
                    x[i] = a * x[i] + math.sqrt(2.0) * sd * math.sqrt(1.0 - a * a) * float(self.rngs[i].standard_normal())
                    dev[i] = a * dev[i] + (1.0 - a) * x[i]
                else:
                    dev[i] = a * dev[i] + sd * math.sqrt(1.0 - a * a) * float(self.rngs[i].standard_normal())

    # -- one camera frame ---------------------------------------------------------------------

    def update(self, time: float, lure: np.ndarray, fish: np.ndarray, active=None, robot=None):
        """``robot``: the robots' positions (n, 2), the same frame, for ``fetch`` (None: no lure is fetched)."""
        lure = np.asarray(lure, float).reshape(self.n, 2)
        robot = None if robot is None else np.asarray(robot, float).reshape(self.n, -1)[:, :2]
        fish = np.asarray(fish, float).reshape(self.n, -1, 2)
        goal = np.full((self.n, 2), math.nan)
        speed = np.zeros(self.n)
        has = np.zeros(self.n, bool)
        self.sent[:] = False
        for i, c in enumerate(self.configs):
            if active is not None and not active[i]:
                continue
            x, y = float(lure[i, 0]), float(lure[i, 1])
            if not (math.isfinite(x) and math.isfinite(y)):
                self.counts["ring_no_lure"][i] += 1
                has[i] = math.isfinite(self.goal_angle[i])
                if has[i]:
                    goal[i] = self._on_circle(c, c.radius + float(self.radius_dev[i]), float(self.goal_angle[i]))
                continue
            phi = math.atan2(y, x)  # about the corridor's centre, as the fish's angles (the direction rules)
            if time + 1e-9 >= self.next_decision[i]:
                h_old = float(self.heading[i])
                if time + 1e-9 < self.paused_until[i]:
                    h = 0.0
                else:
                    h = self._decide(i, phi, fish[i])
                    # A pause is drawn only while the lure moves: one ending goes on for at least a step.
                    if (c.kind == "despotic" and c.stop_rate > 0 and h_old != 0
                            and self.rngs[i].random() < c.stop_rate * c.step):
                        self.paused_until[i], self.resume[i], h = time + c.stop_duration, h, 0.0
                self.heading[i] = h
                self.next_decision[i] = time + c.step
                self.counts["ring_decisions"][i] += 1
                if h != 0 and h_old != 0 and h != h_old:
                    self.counts["ring_reversals"][i] += 1
                if h == 0 and h_old != 0:
                    self.counts["ring_stops"][i] += 1
                if h != 0 and h != h_old and c.burst_speed_sd > 0:
                    draw = c.angular_speed + c.burst_speed_sd * float(self.rngs[i].standard_normal())
                    self.burst_speed[i] = min(max(draw, 0.0), 1.5)
            h = float(self.heading[i])
            self._wander(i, c)
            radius = c.radius + float(self.radius_dev[i])
            omega = max(0.0, float(self.burst_speed[i]) + float(self.speed_dev[i]))
            # The goal is carried on the circle about (centre_x, centre_y): the lure's angle about that centre.
            phi_c = math.atan2(y - c.centre_y, x - c.centre_x)
            if not math.isfinite(self.goal_angle[i]):
                self.goal_angle[i] = phi_c
            g = float(self.goal_angle[i]) + h * omega * c.period
            ahead = float(wrap_angle(g - phi_c))
            g = phi_c + min(max(ahead, -c.lead), c.lead)
            self.goal_angle[i] = float(wrap_angle(g))
            goal[i] = self._on_circle(c, radius, g)
            speed[i] = abs(h) * omega * radius
            has[i] = True
            if c.fetch > 0 and robot is not None and np.isfinite(robot[i]).all():
                # A lure left behind by its robot is fetched: the goal is the lure, and when the robot is back
                # under it the goal circle goes on from the lure's angle.
                d = math.hypot(float(robot[i, 0]) - x, float(robot[i, 1]) - y)
                if not self.fetching[i] and d > c.fetch:
                    self.fetching[i] = True
                    self.counts["ring_fetches"][i] += 1
                elif self.fetching[i] and d < 0.5 * c.fetch:
                    self.fetching[i] = False
                if self.fetching[i]:
                    self.goal_angle[i] = phi_c
                    goal[i] = (x, y)
                    speed[i] = 0.0
            if time + 1e-9 >= self.next_goal[i]:
                self.sent[i] = True
                self.next_goal[i] = time + c.goal_period
        return goal, speed, has


class RingPolicy(Policy):
    """A ring behaviour (:class:`RingBehaviour`) choosing each lure's goal, the a-priori PID driving its robot there.

    :meth:`act` takes the lures' positions (n, 2), the fish each lure's camera sees (n, F, 2) and the robots'
    poses (n, 3), as the closed loop gives them (:attr:`sees_group`: the loop passes every fish, not one).
    """

    #: The closed loop passes every fish of the episode to :meth:`act` (not the nearest one).
    sees_group = True

    def __init__(self, behaviour: RingBehaviourConfig | Sequence[RingBehaviourConfig], pid=None, rngs=None,
                 keys: ObservationKeys = ObservationKeys(), n: int = 1, seed: int | None = None):
        configs = list(behaviour) if isinstance(behaviour, (list, tuple)) else [behaviour] * n
        n = len(configs)
        pid = pid if pid is not None else PIDConfig.apriori()
        super().__init__(pid if isinstance(pid, PIDConfig) else list(pid), keys, n)
        for c in configs:
            if not math.isclose(c.period, self.period, rel_tol=1e-9):
                raise ValueError(f"the behaviour's period ({c.period} s) must equal the PID period ({self.period} s)")
        rngs = rngs if rngs is not None else [np.random.default_rng(seed) for _ in range(n)]
        self.behaviour = RingBehaviour(configs, rngs)

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.behaviour.reset()

    @property
    def counts(self) -> dict[str, int]:
        return {**super().counts, **{k: int(v.sum()) for k, v in self.behaviour.counts.items()}}

    def counts_of(self, i: int) -> dict[str, int]:
        return {**self.pid.counts_of(i), **self.behaviour.counts_of(i)}

    def describe(self, i: int = 0) -> dict[str, Any]:
        d = super().describe(i)
        d["ring_behaviour"] = asdict(self.behaviour.configs[i])
        return d

    def act(self, focal, fish, robot, active=None) -> np.ndarray:
        goal, speed, has = self.behaviour.update(self.time, focal, fish, active, robot)
        sent = self.behaviour.sent & has
        mask = sent if active is None else sent & np.asarray(active, bool)
        if mask.any():
            self.pid.set_goal(np.where(mask[:, None], goal, 0.0), speed, mask=mask)
        out = self.pid.step(robot)
        r = self.record
        for k in ("dli_sample", "dli_goal_sent", "dli_rejected", "dli_fallback", "dli_rescuing"):
            r[k] = np.zeros(self.n)
        r["dli_goal_sent"] = sent.astype(float)
        return self._finish(out, np.where(has[:, None], goal, math.nan), np.where(has, speed, math.nan))

    def __call__(self, time_step) -> np.ndarray:
        from lurebot_sim.controllers.policy import observed_pose

        obs = self._begin(time_step)
        k = self.keys
        fish = observed_pose(obs, k.neighbour, 2)
        return self.act(observed_pose(obs, k.focal, 2), np.broadcast_to(fish, (self.n, *fish.shape)),
                        observed_pose(obs, k.robot, 3))


def with_period(config: RingBehaviourConfig, period: float) -> RingBehaviourConfig:
    """``config`` at the twin's control period (its decision step no shorter than one period)."""
    return replace(config, period=period, step=max(config.step, period),
                   goal_period=max(config.goal_period, period))
