"""What happens to the twin in one control step, for any number of twins at once.

A control step of the biohybrid task is: the robots' commands reach their
firmware (through the command link, :mod:`lurebot_sim.physics.link`); every fish
advances to the end of the step, watching its neighbours as they are now; the
physics substeps run (:mod:`lurebot_sim.physics.plant`); then each lure is found
held or slipped off its magnet, and the events are counted. :class:`Twins` does
this for ``S`` twins of ``M`` pairs and ``N`` fish each, one row per pair (and
per fish) over all of them: the dm_control task runs it for its one twin
(:class:`~lurebot_sim.task.biohybrid.BiohybridTask`), the runner's closed loop
for a whole batch of episodes.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from lurebot_sim import constants
from lurebot_sim.agents import AgentState
from lurebot_sim.physics.physics import coupled

#: Control (camera) period, s: each fish advances this far per step (BOBI: 30 Hz top and bottom cameras).
CONTROL_TIMESTEP = constants.CONTROL_TIMESTEP
#: A lure counts as lifted off the floor above this height (m) over its resting height.
LIFT_THRESHOLD = 0.001
#: A lure slower than this (m/s) is seen heading along its body; faster, along its motion.
STILL_SPEED = 1e-3

#: What :meth:`Twins.record` gives for each sample of an episode record, per pair: name -> shape.
RECORD_SHAPES = {
    "lure_robot_offset": (2,),     # lure - magnet (horizontal), m
    "lure_robot_distance": (),     # |lure - magnet|, m
    "coupled": (),                 # 1 while the magnet holds the lure
    "slipped": (),                 # 1 on the sample before the step where the lure broke away
    "recaptured": (),              # 1 on the sample before the step where the magnet caught it again
}
#: The events :class:`Twins` counts per pair.
COUNT_KEYS = ("slips", "recaptures", "lure_lifted_steps")


def lure_states(state: dict[str, np.ndarray]) -> list[AgentState]:
    """Each lure as a fish sees it: position, velocity, heading of motion (body yaw when still)."""
    out = []
    for (x, y, yaw), (vx, vy) in zip(state["lure"].tolist(), state["lure_velocity"].tolist()):
        heading = math.atan2(vy, vx) if math.hypot(vx, vy) > STILL_SPEED else yaw
        out.append(AgentState(np.array([x, y]), np.array([vx, vy]), heading))
    return out


class Twins:
    """The per-step plant of S twins: commands, fish, substeps, coupling.

    Parameters
    ----------
    physics : the S twins (:class:`lurebot_sim.physics.Physics`), reset; each holds M pairs and N fish.
    firmware : the firmware of their S * M robots, in their order (or a link in front of it).
    fish : per twin, its N fish drivers (:class:`~lurebot_sim.agents.FishDriver`; None: a parked fish).
    draw_bodies : pose each fish's whole drawn body (its tail bends after a kick) instead of its head only:
        what a rendered twin needs (no dynamics sees the tail).
    """

    def __init__(self, physics: Sequence, firmware, fish: Sequence[Sequence] | None = None,
                 draw_bodies: bool = True):
        from lurebot_sim.physics.plant import Sims

        self.physics = list(physics)
        self.sims = Sims(self.physics)
        self.n, self.pairs, self.fish = self.sims.n, self.sims.pairs, self.sims.fish
        if firmware.n != self.sims.rows:
            raise ValueError(f"{self.n} twin(s) of {self.pairs} pair(s) need firmware for {self.sims.rows} robots; "
                             f"got {firmware.n}")
        self.firmware = firmware
        fish = fish if fish is not None else [[None] * self.fish for _ in range(self.n)]
        if len(fish) != self.n or any(len(f) != self.fish for f in fish):
            raise ValueError(f"give {self.fish} fish driver(s) (or None) for each of the {self.n} twin(s)")
        self.drivers = [list(f) for f in fish]
        #: Each driver's shortcut for a step in which it decides nothing (``coast``, optional in the protocol).
        self._coast = [[getattr(d, "coast", None) for d in f] for f in self.drivers]
        #: Each fish's state as its driver last gave it (the state now, between steps).
        self.fish_states: list[list[AgentState | None]] = [[None] * self.fish for _ in range(self.n)]
        self.draw_bodies = draw_bodies
        self.capture = np.repeat([p.capture_radius() for p in self.physics], self.pairs)
        rows = self.sims.rows
        self.coupled = np.ones(rows, bool)
        self._no_event = np.zeros(rows, bool)  # a step without slips or re-captures (read-only, shared)
        self._no_event.flags.writeable = False
        self.slipped = self.recaptured = self._no_event
        self.counts = {k: np.zeros(rows, np.int64) for k in COUNT_KEYS}
        self.state: dict[str, np.ndarray] = {}

    # -- an episode's start ---------------------------------------------------------------------

    def start(self, rng: Sequence[np.random.Generator]) -> dict[str, np.ndarray]:
        """After the twins were placed: the coupling of every lure, and each fish started by its driver
        (from its twin's generator ``rng[j]``) beside what it sees; returns the state."""
        self.state = self.sims.observe()
        self.coupled = coupled(self.state["offset"], self.capture)
        self.slipped = self.recaptured = self._no_event
        for c in self.counts.values():
            c[:] = 0
        time = self.sims.time()
        for j, drivers in enumerate(self.drivers):
            for f, driver in enumerate(drivers):
                if driver is not None:
                    state = driver.reset(rng[j], self._neighbours(j, f), time=float(time[j]))
                    self._pose(j, f, state, float(time[j]), restart=True)
        if any(d is not None for ds in self.drivers for d in ds):
            self.state = self.sims.observe()
        return self.state

    def join(self, parts: Sequence["Twins"]) -> dict[str, np.ndarray]:
        """Take over the started episodes of ``parts`` (each twin's own :class:`Twins`, in this one's order):
        their lures' coupling and their fish's states; returns the state."""
        if sum(p.n for p in parts) != self.n:
            raise ValueError(f"join: {sum(p.n for p in parts)} twins for {self.n}")
        self.coupled = np.concatenate([p.coupled for p in parts])
        self.fish_states = [fs for p in parts for fs in p.fish_states]
        self.state = self.sims.observe()
        return self.state

    # -- one control step -----------------------------------------------------------------------

    def command(self, left, right, active: np.ndarray | None = None) -> None:
        """The robots' wheel-speed commands (m/s, one per robot) sent now, at their twins' clocks."""
        time = self.sims.time()
        if self.pairs > 1:
            time = np.repeat(time, self.pairs)
        mask = None if active is None else np.repeat(active, self.pairs)
        self.firmware.command(left, right, time, mask=mask)

    def advance_fish(self, active: np.ndarray | None = None, fail=None) -> None:
        """Every fish of the ``active`` twins to the end of the control step, seeing its neighbours as they are now.

        ``fail(j, exc)`` takes twin ``j``'s failure (a driver that raised, a state that is not finite) and the
        others go on; without it the exception propagates.
        """
        if not self.fish:
            return
        time = self.sims.time()
        for j, drivers in enumerate(self.drivers):
            if active is not None and not active[j]:
                continue
            try:
                for f, driver in enumerate(drivers):
                    if driver is not None:
                        t = float(time[j]) + CONTROL_TIMESTEP
                        # A fish that neither kicks nor registers a lure's speed in this step needs no view of
                        # its neighbours: its glide alone (an unrendered twin: the head's pose alone).
                        quiet = None if self.draw_bodies or self._coast[j][f] is None else \
                            self._coast[j][f](t, self.pairs)
                        if quiet is None:
                            self._pose(j, f, driver.advance(t, self._neighbours(j, f)), t)
                        else:
                            x, y, vx, vy, heading, peak = quiet
                            self.fish_states[j][f] = AgentState(np.array([x, y]), np.array([vx, vy]), heading,
                                                                peak_speed=peak)
                            self.physics[j].set_fish_pose(f, x, y, heading, vx, vy)
            except (ValueError, RuntimeError, ArithmeticError) as exc:
                if fail is None:
                    raise
                fail(j, exc)

    def step(self, nsub: int, active: np.ndarray | None = None) -> None:
        """The substeps of the ``active`` twins (default: the plant's :attr:`~lurebot_sim.physics.plant.Sims.active`)."""
        self.sims.step(nsub, self.firmware, active)

    def settle(self) -> dict[str, np.ndarray]:
        """After the substeps: the new state, each lure held or slipped (:attr:`slipped`, :attr:`recaptured`:
        this step's events), the counts; returns the state."""
        self.state = state = self.sims.observe()
        now = coupled(state["offset"], self.capture)
        was, counts = self.coupled, self.counts
        if (now == was).all():
            self.slipped, self.recaptured = self._no_event, self._no_event
        else:
            self.slipped = was & ~now
            self.recaptured = now & ~was
            counts["slips"] += self.slipped
            counts["recaptures"] += self.recaptured
        self.coupled = now
        counts["lure_lifted_steps"] += state["lure_height"] > LIFT_THRESHOLD
        return state

    def record(self) -> dict[str, np.ndarray]:
        """The physics side of one sample of the episode record, per pair (:data:`RECORD_SHAPES`; SI units).

        ``slipped`` / ``recaptured`` are 0 here: a slip belongs to the sample recorded before the step in
        which it happened (:attr:`slipped` after the step says which).
        """
        off = self.state["offset"]
        dist = np.fromiter(map(math.hypot, off[:, 0].tolist(), off[:, 1].tolist()), float, off.shape[0])
        zero = np.zeros(off.shape[0])
        return {"lure_robot_offset": off, "lure_robot_distance": dist, "coupled": self.coupled.astype(float),
                "slipped": zero, "recaptured": zero}

    def counts_of(self, j: int) -> dict[str, int]:
        """Twin ``j``'s event counts, over its pairs, with its firmware's."""
        rows = slice(j * self.pairs, (j + 1) * self.pairs)
        fw = getattr(self.firmware, "firmware", self.firmware)
        out = {k: int(v[rows].sum()) for k, v in self.counts.items()}
        out.update({f"firmware_{k}": int(v[rows].sum()) for k, v in fw.counts.items()})
        return out

    # -- what a fish sees -----------------------------------------------------------------------

    def _neighbours(self, j: int, f: int) -> list[AgentState]:
        """Fish ``f`` of twin ``j`` sees its twin's lures, then its other fish, as they are now."""
        rows = slice(j * self.pairs, (j + 1) * self.pairs)
        seen = lure_states({k: self.state[k][rows] for k in ("lure", "lure_velocity")})
        seen += [s for g, s in enumerate(self.fish_states[j]) if g != f and s is not None]
        return seen

    def _pose(self, j: int, f: int, state: AgentState, time: float, restart: bool = False) -> None:
        self.fish_states[j][f] = state
        driver = self.drivers[j][f]
        last = getattr(driver, "last_kick_time", None)
        kick_age = None if last is None else time - float(last)
        self.physics[j].set_fish_state(f, state, kick_age=kick_age, restart=restart, body=self.draw_bodies)
