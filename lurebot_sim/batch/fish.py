"""The virtual fish of N episodes stepped together: glides in numpy, kicks by each episode's own fish.

Between two kicks a :class:`~lurebot_sim.fish.agent.VirtualFish` only glides:
its pose at time t is a closed form of its last kick (start point, heading,
peak speed, glide duration), and each control step it registers the lure's
speed once per 0.12 s. :class:`BatchFish` keeps those per-episode numbers as
(N,) arrays and does, for all N at once, what ``VirtualFish.advance`` does
every control step: the speed registration (a ring of the samples inside the
peak window per episode), the test for a glide that ends before the step's
time, and the pose. An episode whose glide ends runs its kicks through its own
``VirtualFish`` object (its own generator, kick rule and counters), with the
speeds the fish would hold; then its new glide is read back. So the kicks, the
draws and the counters are the single path's, and the poses are its arithmetic
in its order: the glide is compiled (:mod:`lurebot_sim.batch.kernels`, with the
C library's ``exp``, which Python's ``math`` calls too; numpy's differs in the
last bit for some arguments), the cosine and sine of a glide's heading are
computed once, with ``math``, at its kick.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Sequence

import numpy as np

from lurebot_sim.batch import kernels
from lurebot_sim.fish.agent import SPEED_SAMPLING, VirtualFish



class BatchFish:
    """N reset :class:`VirtualFish`, advanced together every control step.

    Parameters
    ----------
    fishes : one reset ``VirtualFish`` per episode (each keeps its generator,
        kick rule and counters; the batch reads and writes its glide).
    period : the control period (s): at most one speed sample per step, which
        sizes the ring of samples inside the peak window.
    """

    def __init__(self, fishes: Sequence[VirtualFish], period: float):
        self.fishes = list(fishes)
        n = self.n = len(self.fishes)
        if not (math.isfinite(period) and period > 0):
            raise ValueError(f"period must be a positive number of seconds; got {period!r}")
        for j, f in enumerate(self.fishes):
            if not isinstance(f, VirtualFish) or f._rule is None:
                raise ValueError(f"fish {j} must be a reset VirtualFish; got {f!r}")
        self.tau0 = np.array([f.params.tau0 for f in self.fishes], float)
        self.window = np.array([f.peak_window for f in self.fishes], float)
        slots = int(math.ceil(float(self.window.max(initial=0.0)) / period)) + 3
        self.ring_t = np.full((n, slots), -math.inf)
        self.ring_v = np.zeros((n, slots))
        self.head = np.zeros(n, np.int64)
        self.next_sample = np.array([f._next_sample for f in self.fishes], float)
        for j, f in enumerate(self.fishes):
            for t, v in f._speeds:
                self._push(np.array([j]), np.array([t]), np.array([v]))
        self.t0, self.x0, self.y0 = np.zeros(n), np.zeros(n), np.zeros(n)
        self.v, self.end = np.zeros(n), np.zeros(n)
        self.cos, self.sin = np.zeros(n), np.zeros(n)
        self.qw, self.qz, self.phi = np.zeros(n), np.zeros(n), np.zeros(n)
        for j in range(n):
            self._read(j)

    def _push(self, rows: np.ndarray, t: np.ndarray, v: np.ndarray) -> None:
        k = self.head[rows] % self.ring_t.shape[1]
        self.ring_t[rows, k], self.ring_v[rows, k] = t, v
        self.head[rows] += 1

    def _read(self, j: int) -> None:
        """Episode j's current glide from its fish object."""
        f = self.fishes[j]
        self.t0[j], self.x0[j], self.y0[j], self.v[j] = f._t0, f._x0, f._y0, f._v
        self.end[j] = f._t0 + f._tau
        self.phi[j] = phi = f._phi
        self.cos[j], self.sin[j] = math.cos(phi), math.sin(phi)
        h = 0.5 * phi
        self.qw[j], self.qz[j] = math.cos(h), math.sin(h)

    def advance(self, time: np.ndarray, lure: np.ndarray, vel: np.ndarray, rows: np.ndarray, lure_state, fail):
        """``VirtualFish.advance(time[j], lure j)`` for every episode in ``rows``.

        ``lure``: (N, 3) poses, ``vel``: (N, 2) velocities; ``lure_state(j)`` builds
        episode j's neighbour (only for a kick); ``fail(j, exc)`` takes an episode
        whose kick raised. Returns the fish's x, y, vx, vy (N,) in SI units at
        ``time``; its heading is :attr:`phi`, the mocap quaternion's w and z
        :attr:`qw`, :attr:`qz` (rows not advanced hold their last glide).
        """
        # -- _observe: one lure speed per SPEED_SAMPLING seconds ---------------------------------------
        due = rows[time[rows] >= self.next_sample[rows] - 1e-9]
        if due.size:
            speed = np.fromiter(map(math.hypot, vel[due, 0].tolist(), vel[due, 1].tolist()), float, due.size)
            ok = np.isfinite(speed)
            due, speed = due[ok], speed[ok]
            if due.size:
                self._push(due, time[due], speed)
                ns = self.next_sample[due] + SPEED_SAMPLING
                self.next_sample[due] = np.where(ns <= time[due], time[due] + SPEED_SAMPLING, ns)
        # -- kicks: the episodes whose glide ends by their time, each by its own fish ------------------
        kicking = rows[self.end[rows] <= time[rows]]
        for j in kicking.tolist():
            f = self.fishes[j]
            t = float(time[j])
            keep = self.ring_t[j] >= t - self.window[j]
            f._speeds = deque(sorted(zip(self.ring_t[j, keep].tolist(), self.ring_v[j, keep].tolist())))
            f._next_sample = float(self.next_sample[j])
            try:
                neighbour = lure_state(j)
                while f._t0 + f._tau <= t:
                    f._kick(f._t0 + f._tau, neighbour, t)
            except Exception as exc:  # noqa: BLE001 - this episode's failure, the others go on
                fail(j, exc)
                continue
            f._time = t
            self._read(j)
        # -- state(time): the glide's closed form -----------------------------------------------------
        x, y, vx, vy = (np.empty(self.n) for _ in range(4))
        kernels.fish_glide(np.ascontiguousarray(time, float), self.t0, self.x0, self.y0, self.v, self.tau0, self.cos,
                           self.sin, x, y, vx, vy)
        return x, y, vx, vy
