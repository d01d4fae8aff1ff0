"""The virtual fish's bending body: a chain of mocap bodies posed from the fish's kick phase.

The MJCF draws fish ``j`` as a head-and-trunk body (``fish{j}``, the fish's pose) and
tail segments ``fish_tail_a{j}``, ``fish_tail_b{j}``, ``fish_fin{j}``, each hinged at the
site ``fish_joint_a{j}``... of the segment before it (``assets/mjcf/fish.xml``). Every one is a
mocap body with decoration geoms only (no contact, no mass), so posing them changes
nothing in the dynamics: they exist for the cameras.

The midline behind the first joint is a travelling wave plus the trace of the
last turn, ξ being the distance behind the first joint (Ξ at the fin tip) and
τ the time since the last kick::

    y(ξ, τ) = a(τ) (ξ/Ξ)² sin(2π (f τ − ξ/λ)),      a(τ) = A L e^(−τ/τ_beat)
    δ_k     = atan2(−Δy_k, Δξ_k) − Δφ e^(−τ/τ_turn) ξ̄_k/Ξ

(δ_k: yaw of segment k relative to the head; Δφ: the heading change of the last
kick, so the tail still points along the old heading just after a turn; ξ̄_k the
segment's mid-point). The tail-beat frequency follows the kick's peak speed U
through Bainbridge's relation U = L/4 (3f − 4) (Bainbridge 1958, J. Exp. Biol.
35:109; U and L in one unit); the tail-tip amplitude A = 0.1 L (half of
Bainbridge's 0.2 L peak-to-peak), the body wave's length λ = 1 L (a carangiform
swimmer's; Videler 1993, Fish Swimming). τ_beat and τ_turn are estimates: the
burst of a kick is short next to the glide (the model's kicks are instantaneous).
A fish whose driver does not say when it kicked swims with a straight body.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from lurebot_sim.physics.scene import agent_name

#: The chain, head first: mocap bodies of the MJCF and the site on each that the next one hinges at (each name
#: suffixed by the fish's index in the model).
SEGMENTS = ("fish", "fish_tail_a", "fish_tail_b", "fish_fin")
JOINT_SITES = ("fish_joint_a", "fish_joint_b", "fish_joint_c")
TIP_SITE = "fish_tip"


@dataclass(frozen=True)
class TailBeat:
    """The body-wave parameters (lengths in body lengths L, times in s); sources in the module doc."""

    #: tail-tip lateral amplitude right after a kick, L (Bainbridge 1958: 0.2 L peak to peak)
    amplitude: float = 0.1
    #: body wavelength, L (carangiform swimmers: about one body length)
    wavelength: float = 1.0
    #: decay time of the beat after a kick, s (estimate: the thrust phase of a burst)
    beat_decay_s: float = 0.15
    #: decay time of the trace of a kick's turn, s (estimate: about half a body length swum)
    turn_decay_s: float = 0.1
    #: the trace of a turn is capped at this heading change, rad (a fish does not fold back)
    max_turn: float = math.pi / 2

    def frequency_hz(self, speed: float, length: float) -> float:
        """Bainbridge (1958): U = L/4 (3f − 4), i.e. f = (4 U / L + 4) / 3."""
        return (4.0 * max(speed, 0.0) / length + 4.0) / 3.0


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class FishBody:
    """Poses fish ``index``'s mocap chain of a compiled model (a model without tail segments: a rigid fish)."""

    def __init__(self, model: mujoco.MjModel, index: int = 0, beat: TailBeat | None = None):
        self.beat = beat or TailBeat()
        bid = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, agent_name(n, index))  # noqa: E731
        sid = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, agent_name(n, index))  # noqa: E731
        head = bid(SEGMENTS[0])
        if head < 0 or model.body_mocapid[head] < 0:
            raise ValueError(f"the model needs a mocap body {agent_name('fish', index)!r}")
        self.mocap = [int(model.body_mocapid[head])]
        #: the chain's body ids, head first (their geoms draw the fish)
        self.mocap_bodies = [int(head)]
        self.z = float(model.body_pos[head][2])
        self.offsets = []  # joint k in the frame of segment k-1 (x, y)
        for name, site in zip(SEGMENTS[1:], JOINT_SITES):
            b, s = bid(name), sid(site)
            if b < 0:
                break
            if model.body_mocapid[b] < 0 or s < 0 or model.site_bodyid[s] != bid(SEGMENTS[len(self.mocap) - 1]):
                raise ValueError(f"fish segment {name!r} must be a mocap body hinged at site {site!r} "
                                 f"of {SEGMENTS[len(self.mocap) - 1]!r}")
            self.mocap.append(int(model.body_mocapid[b]))
            self.mocap_bodies.append(int(b))
            self.offsets.append(model.site_pos[s][:2].astype(float).copy())
        self.n_tail = len(self.mocap) - 1
        # Arc positions behind the first joint: joints, then the tip of the last segment.
        seg_len = [abs(float(o[0])) for o in self.offsets[1:]]
        tip = sid(TIP_SITE)
        if self.n_tail:
            if tip < 0 or model.site_bodyid[tip] != bid(SEGMENTS[self.n_tail]):
                raise ValueError(f"the last fish segment needs the site {TIP_SITE!r} at its tip")
            seg_len.append(abs(float(model.site_pos[tip][0])))
        self.xi = np.concatenate([[0.0], np.cumsum(seg_len)])
        # Body length: snout (the head's visual geoms' front) to the tip.
        front = max(float(model.geom_pos[g][0] + model.geom_size[g][0]) for g in range(model.ngeom)
                    if model.geom_bodyid[g] == head and model.geom_group[g] == 2)
        j1 = float(self.offsets[0][0]) if self.n_tail else front
        self.length = front - j1 + float(self.xi[-1]) if self.n_tail else 2.0 * front
        # The constant factors of shape(), computed once (the same values it computed each call).
        if self.n_tail:
            xi, big_xi, wl = self.xi, self.xi[-1], self.beat.wavelength * self.length
            self._xi2, self._xi_wave = (xi / big_xi) ** 2, xi / wl
            self._mid, self._dxi = 0.5 * (xi[1:] + xi[:-1]) / big_xi, np.diff(xi)
        self._contiguous = self.mocap == list(range(self.mocap[0], self.mocap[0] + len(self.mocap)))
        self.restart()

    # -- the kick phase --------------------------------------------------------------------
    def restart(self) -> None:
        """Forget the last kick (a new episode)."""
        self._last_age = None
        self._heading = None
        self._turn = 0.0
        self._speed = 0.0

    def angles(self, kick_age: float | None, heading: float, kick_speed: float) -> np.ndarray:
        """Yaw of each tail segment relative to the head (rad), ``kick_age`` s after the last kick.

        Call once per pose, in time order: a kick is recognised by ``kick_age`` falling, and its
        turn is the heading change since the previous call.
        """
        if kick_age is None or not self.n_tail:
            self._last_age, self._heading = None, heading
            return np.zeros(self.n_tail)
        if self._last_age is None or kick_age < self._last_age:
            turn = 0.0 if self._heading is None else _wrap(heading - self._heading)
            self._turn = float(max(-self.beat.max_turn, min(turn, self.beat.max_turn)))
            self._speed = float(kick_speed)
        self._last_age, self._heading = kick_age, heading
        return self.shape(kick_age, self._speed, self._turn)

    def shape(self, kick_age: float, kick_speed: float, turn: float) -> np.ndarray:
        """The closed form of the module doc: segment yaws relative to the head."""
        b, L = self.beat, self.length
        tau = max(float(kick_age), 0.0)
        a = b.amplitude * L * math.exp(-tau / b.beat_decay_s)
        f = b.frequency_hz(kick_speed, L)
        y = a * self._xi2 * np.sin(2 * np.pi * (f * tau - self._xi_wave))
        return np.arctan2(-(y[1:] - y[:-1]), self._dxi) - turn * math.exp(-tau / b.turn_decay_s) * self._mid

    # -- posing ----------------------------------------------------------------------------
    def pose_head(self, mocap_pos: np.ndarray, mocap_quat: np.ndarray, x: float, y: float, heading: float) -> None:
        """Write the head only (the fish's pose, as :meth:`pose` writes it), leaving the tail where it was."""
        m0 = self.mocap[0]
        mocap_pos[m0] = (float(x), float(y), self.z)
        h = 0.5 * heading
        mocap_quat[m0] = (math.cos(h), 0.0, 0.0, math.sin(h))

    def pose(self, mocap_pos: np.ndarray, mocap_quat: np.ndarray, x: float, y: float, heading: float,
             angles: np.ndarray | None = None) -> None:
        """Write the head at (x, y, heading) and the tail segments at ``angles`` (default straight)."""
        yaws = [heading] + [heading + a for a in (np.asarray(angles, dtype=float).tolist() if angles is not None
                                                  else [0.0] * self.n_tail)]
        px, py = float(x), float(y)
        pos, quat = [], []
        for k in range(len(self.mocap)):
            if k:
                ox, oy = self.offsets[k - 1]
                c, s = math.cos(yaws[k - 1]), math.sin(yaws[k - 1])
                px, py = px + c * ox - s * oy, py + s * ox + c * oy
            pos.append((px, py, self.z))
            h = 0.5 * yaws[k]
            quat.append((math.cos(h), 0.0, 0.0, math.sin(h)))
        if self._contiguous:  # one write per array
            m0 = self.mocap[0]
            mocap_pos[m0:m0 + len(pos)] = pos
            mocap_quat[m0:m0 + len(quat)] = quat
        else:
            for m, p, q in zip(self.mocap, pos, quat):
                mocap_pos[m], mocap_quat[m] = p, q
