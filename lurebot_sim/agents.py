"""The contract between the twin and whatever moves the virtual fish.

The twin's ``fish`` body is kinematic: each control step the task asks a
:class:`FishDriver` where the fish is, telling it what the fish can see of its
neighbour (the physical lure, a DLI agent or another fish). Any behaviour model
that implements this protocol can swim in the twin.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class AgentState:
    """What one agent looks like from outside, in SI units (tank centre = origin).

    position : (2,) metres; velocity : (2,) m/s; heading : radians (direction of
    motion, or body yaw when at rest); peak_speed : the speed of the agent's last
    burst in m/s if it has bursts (a fish), else ``None`` (the observer may use
    the current speed instead).
    """

    position: np.ndarray
    velocity: np.ndarray
    heading: float
    peak_speed: float | None = None

    @property
    def speed(self) -> float:
        return float(np.hypot(self.velocity[0], self.velocity[1]))


@runtime_checkable
class FishDriver(Protocol):
    """Moves one fish in continuous time while watching one neighbour."""

    def reset(self, rng: np.random.Generator, neighbour: AgentState, time: float = 0.0) -> AgentState:
        """Start a new episode at ``time``; all randomness comes from ``rng``. Returns the fish's initial state."""

    def advance(self, time: float, neighbour: AgentState) -> AgentState:
        """Advance the fish to ``time`` (non-decreasing) given the neighbour's latest state; return the fish's state then."""

    # Optional: ``coast(time, n_plain) -> (x, y, vx, vy, heading, peak_speed) | None``, the state ``advance``
    # would give at ``time`` when the fish decides nothing before it (the twin then skips building its view of
    # the neighbours); None when it must be advanced (:meth:`lurebot_sim.fish.agent.VirtualFish.coast`).
