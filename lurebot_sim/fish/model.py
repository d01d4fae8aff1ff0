"""The kick rule of the burst-and-coast model: what a fish does when its glide ends.

:class:`KickRule` draws the next kick of one fish (peak speed, duration, new
heading) from the fish's state and what it sees of its neighbours, with bounded
resampling and counted fallbacks. It is shared by the batch simulator
(:mod:`lurebot_sim.fish.simulate`) and the stepping agent
(:mod:`lurebot_sim.fish.agent`), so both follow exactly one rule.

Everything here is in the model's units (cm, s, rad) and uses scalar ``math``:
the kick loop is sequential, and per-kick numpy calls would dominate its cost.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lurebot_sim.angles import wrap_angle
from lurebot_sim.fish.glide import glide, glide_length
from lurebot_sim.fish.params import BurstCoastParams

_HALF_PI = 0.5 * math.pi
# A bound on peak-speed draws; with the default coefficients 53 % of fresh draws exceed
# v_max, so reaching it means the coefficients are unusable, and it is an error.
_MAX_SPEED_DRAWS = 100_000
# A kick's first tries are made one by one (most kicks end in them); the rest in blocks of
# numpy arithmetic (KickRule._block_retries), which take the same numbers.
_SCALAR_RETRIES = 4
_BLOCK_RETRIES = (16, 1024)  # the first block's size and the largest

#: Names of the counters a :class:`KickRule` keeps (all reach ``Trajectories.metadata["counts"]``).
COUNT_NAMES = (
    "kicks",            # kicks drawn
    "speed_redraws",    # peak speeds above v_max drawn again (fresh draws, or a copied speed too high)
    "kick_retries",     # (v, tau, g) drawn again because the kick would end outside the arena
    "wall_resets",      # heading reset to the wall tangent after max_retries failed draws
    "kicks_shortened",  # last resort after max_resets resets: kick towards the centre, shortened
)
#: Counted only by a rule whose rests are on (``p_rest`` > 0), so that the published model's counts keep
#: their names.
REST_COUNT = "rests"  # kicks that were rests: the heading kept, the peak speed v_rest
#: Counted only by a rule whose U-turns at the wall are on (``wall_uturn`` or ``wall_uturn_follow`` > 0), so
#: that the published model's counts keep their names.
UTURN_COUNT = "wall_uturns"  # kicks that reversed the fish along the wall before the heading change


@dataclass
class Neighbour:
    """What a kicking fish sees of one neighbour at the kick time (cm, cm/s, rad)."""

    x: float
    y: float
    heading: float
    peak_speed: float
    #: The neighbour's attraction and alignment are scaled by this (1: a conspecific; the lure's is the fish's
    #: ``lure_weight``).
    weight: float = 1.0


class _Pool:
    """Random draws made in blocks (numpy, fast) and handed out one by one (python floats, fast)."""

    def __init__(self, draw, block: int = 4096):
        self._draw = draw
        self._block = block
        self.values: list[float] = []
        self.i = 0

    def refill(self):
        #: the block as an array too, for the kick's vectorised retries (the same numbers)
        self.array = self._draw(self._block)
        self.values = self.array.tolist()
        self.i = 0


class KickRule:
    """Draws kicks for one fish (or several, sharing one random stream).

    Parameters
    ----------
    params : the model's coefficients.
    rng : the only source of randomness.

    Attributes
    ----------
    counts : dict of the counters named in :data:`COUNT_NAMES`.
    """

    def __init__(self, params: BurstCoastParams, rng: np.random.Generator):
        # The rule moves the fish's centre: in the tank's walls less the body margin (BurstCoastParams.swimming).
        self.params = params.swimming()
        self.rng = rng
        self.counts = {name: 0 for name in COUNT_NAMES}
        p = self.params
        self._walls = p.walls
        self._ring = p.inner_radius > 0.0
        self._influential = p.neighbour_selection == "influential"
        self._uturns = p.makes_uturns
        if self._uturns:
            self.counts[UTURN_COUNT] = 0
        if p.p_rest > 0.0:
            self.counts[REST_COUNT] = 0
        tau_scale = (p.tau_mean - p.tau_min) / p.tau_shape
        self._uniform = _Pool(lambda n: rng.random(n))
        self._gauss = _Pool(lambda n: rng.standard_normal(n))
        self._tau = _Pool(lambda n: p.tau_min + rng.gamma(p.tau_shape, tau_scale, n))
        self._jitter = _Pool(lambda n: rng.exponential(p.reset_jitter, n), block=64)
        self._fresh = _Pool(lambda n: p.v_min + p.v_scale * rng.gamma(p.v_shape, 1.0 / p.v_shape, n))
        for pool in (self._uniform, self._gauss, self._tau, self._fresh):
            pool.refill()

    # -- draws -------------------------------------------------------------------------

    def _next(self, pool: _Pool) -> float:
        if pool.i >= len(pool.values):
            pool.refill()
        v = pool.values[pool.i]
        pool.i += 1
        return v

    def fresh_speed(self) -> float:
        """A fresh peak speed (cm/s), redrawn (and counted) while above v_max."""
        v_max = self.params.v_max
        for _ in range(_MAX_SPEED_DRAWS):
            v = self._next(self._fresh)
            if v <= v_max:
                return v
            self.counts["speed_redraws"] += 1
        raise RuntimeError(self._speed_error())

    def peak_speed(self, own_previous: float, neighbour_peak: float | None) -> float:
        """Peak speed of a new kick (cm/s) with the memory rule.

        With probability p_neighbour_speed the neighbour's last peak speed, else with
        probability p_own_speed the fish's own previous one, else a fresh draw; the whole
        choice is made again while the result exceeds v_max. (Redrawing only the fresh
        value would raise the share of fresh speeds from 4.9 % to 10 % of kicks, and
        loosen the pair: mean pair distance +9 %, mean |dphi| +8 %, see docs/fish.md.)
        A neighbour without a peak speed (``None``) counts as too fast.
        """
        p = self.params
        p_n = p.p_neighbour_speed
        p_no = p_n + p.p_own_speed
        v_max = p.v_max
        for _ in range(_MAX_SPEED_DRAWS):
            u = self._next(self._uniform)
            if u < p_n:
                v = neighbour_peak if neighbour_peak is not None else math.inf
            elif u < p_no:
                v = own_previous
            else:
                v = self._next(self._fresh)
            if v <= v_max:
                return v
            self.counts["speed_redraws"] += 1
        raise RuntimeError(self._speed_error())

    def _speed_error(self) -> str:
        p = self.params
        return (f"no peak speed <= v_max={p.v_max} cm/s in {_MAX_SPEED_DRAWS} draws: v_min={p.v_min}, "
                f"v_scale={p.v_scale}, v_shape={p.v_shape} make faster speeds almost certain")

    # -- the deterministic part of the heading change ------------------------------------

    def interaction(self, x: float, y: float, phi: float, neighbours: list[Neighbour]) -> tuple[float, float]:
        """Heading change from the wall and the neighbours (rad), and the wall factor f_w.

        ``neighbours`` must be sorted by distance. With ``neighbour_selection = "nearest"`` the
        ``n_perceived`` nearest are used; with ``"influential"`` the ``n_perceived`` whose
        contribution (attraction + alignment, :meth:`pair_term`) is largest in absolute value at
        heading ``phi``. The wall term is that of the nearest wall (:class:`lurebot_sim.walls.Walls`).
        """
        dphi, f_w = self.wall_term(x, y, phi)
        k = self.params.n_perceived
        if self._influential:
            for c in self.influence(x, y, phi, neighbours)[1][:k]:
                dphi += c
            return dphi, f_w
        for nb in neighbours[:k]:
            att, ali = self.pair_term(x, y, phi, nb)
            dphi += att
            dphi += ali
        return dphi, f_w

    def wall_term(self, x: float, y: float, phi: float) -> tuple[float, float]:
        """The nearest wall's heading change at heading ``phi`` (rad) and the wall factor f_w."""
        p = self.params
        r_w, towards = self._walls.nearest(x, y)
        theta_w = wrap_angle(phi - towards)
        f_w = math.exp(-(r_w / p.wall_range) ** 2)
        return p.gamma_wall * f_w * math.sin(theta_w) * (1.0 + p.wall_cos2 * math.cos(2.0 * theta_w)), f_w

    def pair_term(self, x: float, y: float, phi: float, nb: Neighbour) -> tuple[float, float]:
        """(attraction, alignment): the heading changes one neighbour causes to the fish at (x, y) heading ``phi``."""
        p = self.params
        dx, dy = nb.x - x, nb.y - y
        d = math.hypot(dx, dy)
        psi = math.atan2(dy, dx) - phi
        dph = nb.heading - phi
        cos_psi = math.cos(psi)
        att = (p.gamma_att * ((d - p.att_d0) / p.att_scale) / (1.0 + (d / p.att_range) ** 2)
               * math.sin(psi) * (1.0 - p.att_cos * cos_psi))
        ali = (p.gamma_ali * math.exp(-(d / p.ali_range) ** 2)
               * math.sin(dph) * (1.0 + p.ali_cos2 * math.cos(2.0 * dph))
               * (1.0 + p.ali_psi_cos * cos_psi - p.ali_psi_cos2 * math.cos(2.0 * psi)))
        if nb.weight != 1.0:
            att, ali = att * nb.weight, ali * nb.weight
        return att, ali

    def influence(self, x: float, y: float, phi: float,
                  neighbours: list[Neighbour]) -> tuple[list[Neighbour], list[float]]:
        """The neighbours ranked by the absolute value of their contribution (attraction + alignment) to
        the heading change of the fish at (x, y) heading ``phi``, most influential first, with those
        contributions (Lei et al. 2020). Equal contributions keep the order given (nearest first)."""
        contrib = []
        for nb in neighbours:
            att, ali = self.pair_term(x, y, phi, nb)
            contrib.append(att + ali)
        order = sorted(range(len(neighbours)), key=lambda j: -abs(contrib[j]))
        return [neighbours[j] for j in order], [contrib[j] for j in order]

    def perceived(self, x: float, y: float, phi: float, neighbours: list[Neighbour]) -> list[Neighbour]:
        """The neighbours a kick at heading ``phi`` reacts to, first the one whose speed the memory copies:
        the ``n_perceived`` nearest, or most influential (``neighbour_selection``)."""
        k = self.params.n_perceived
        if self._influential:
            return self.influence(x, y, phi, neighbours)[0][:k]
        return neighbours[:k]

    # -- tries in a block --------------------------------------------------------------

    def _block_retries(self, x: float, y: float, heading: float, noise: float, own_previous: float,
                       neighbour_peak: float | None, k: int, limit2: float):
        """Up to ``k`` tries of :meth:`kick`'s loop at once, with the numbers the one-by-one loop would take.

        Each try takes the next accepted peak speed of :meth:`peak_speed` (a
        uniform, a fresh speed when the choice is fresh, again while above
        v_max), the next duration and the next normal. Only numbers already in
        the pools are used (no pool is refilled here, so the one random stream
        is drawn in the same order as the loop draws it); when they do not
        reach one try, nothing is taken and ``(0, None)`` says so. The test
        "ends inside the tank" is the loop's: numpy's exp and cos may differ
        from the C library's in the last bit, so a try within 1e-9 of the wall
        is decided again with ``math``. Returns the tries taken and the kick (heading,
        peak speed, duration), or, when no try ended inside, (None, the last try's
        peak speed and duration).
        """
        p = self.params
        uni, fresh, taus, gauss = self._uniform, self._fresh, self._tau, self._gauss
        k = min(k, len(taus.values) - taus.i, len(gauss.values) - gauss.i)
        nu, nf = len(uni.values) - uni.i, len(fresh.values) - fresh.i
        if k < 1 or nu < 1:
            return 0, None
        u = uni.array[uni.i:uni.i + min(nu, 4 * k + 16)]
        is_fresh = u >= p.p_neighbour_speed + p.p_own_speed
        fresh_k = np.cumsum(is_fresh)  # fresh speeds taken up to and with each uniform
        usable = int(np.searchsorted(fresh_k, nf, side="right"))  # uniforms whose fresh speed is in the pool
        u, is_fresh, fresh_k = u[:usable], is_fresh[:usable], fresh_k[:usable]
        v = np.where(u < p.p_neighbour_speed, math.inf if neighbour_peak is None else neighbour_peak, own_previous)
        v[is_fresh] = fresh.array[fresh.i:fresh.i + int(fresh_k[-1]) if usable else fresh.i]
        taken = np.flatnonzero(v <= p.v_max)  # the uniforms whose speed a try takes
        k = min(k, taken.size)
        if k < 1:
            return 0, None
        taken = taken[:k]
        v = v[taken]
        tau = taus.array[taus.i:taus.i + k]
        phi_new = heading + noise * gauss.array[gauss.i:gauss.i + k]
        tau0 = p.tau0
        reach = glide_length(v, tau, tau0) + p.kick_margin   # the kick's glide, and the margin
        ex = x + reach * np.cos(phi_new)
        ey = y + reach * np.sin(phi_new)
        if self._ring:
            inside, near = self._walls.segments_inside(x, y, ex, ey, tolerance=1e-9)
        else:
            r2 = ex * ex + ey * ey
            inside = r2 <= limit2
            near = np.abs(r2 - limit2) <= 1e-9 * limit2
        for j in np.flatnonzero(near).tolist():
            rj = glide(float(tau[j]), 0.0, 0.0, 0.0, float(v[j]), tau0)[0] + p.kick_margin
            pj = float(phi_new[j])
            exj, eyj = x + rj * math.cos(pj), y + rj * math.sin(pj)
            inside[j] = self._ends_inside(x, y, exj, eyj, limit2)
        first = int(np.argmax(inside)) if inside.any() else -1
        n = first + 1 if first >= 0 else k
        last = int(taken[n - 1])
        uni.i += last + 1
        fresh.i += int(fresh_k[last])
        taus.i += n
        gauss.i += n
        self.counts["speed_redraws"] += last + 1 - n
        self.counts["kick_retries"] += n - 1 if first >= 0 else n
        if first < 0:
            return n, (None, float(v[-1]), float(tau[-1]))
        return n, (wrap_angle(float(phi_new[first])), float(v[first]), float(tau[first]))

    def uturn(self, x: float, y: float, phi: float, neighbours: list[Neighbour]) -> float:
        """The heading a kick starts from: ``phi``, or ``phi`` reversed along the wall (a U-turn).

        With probability f_w min(1, wall_uturn w_front + wall_uturn_follow (1 - cos dphi)/2) (f_w
        the wall factor of :meth:`interaction`, dphi the nearest neighbour's heading relative to
        the fish, w_front = 1 - wall_uturn_front + wall_uturn_front (1 - cos psi)/2 with psi the
        neighbour's bearing: 1 for a fish whose neighbour is behind it) the heading is mirrored
        in the line from the arena's centre to the fish: theta_w -> -theta_w, so a fish swimming
        along the wall turns back along it, more readily when it leads, and one whose neighbour
        already swims the other way follows it. Draws nothing unless the U-turns are on (the
        published model has none). The neighbour is the first of :meth:`perceived` (the nearest,
        or the most influential at heading ``phi``).
        """
        if not self._uturns:
            return phi
        if self._influential and neighbours:
            neighbours = self.influence(x, y, phi, neighbours)[0]
        return self._uturn(x, y, phi, neighbours[0] if neighbours else None)

    def _uturn(self, x: float, y: float, phi: float, nb: Neighbour | None) -> float:
        p = self.params
        q = p.wall_uturn
        if nb is not None:
            if p.wall_uturn_front > 0.0:
                cos_psi = math.cos(math.atan2(nb.y - y, nb.x - x) - phi)
                q *= 1.0 - p.wall_uturn_front + p.wall_uturn_front * 0.5 * (1.0 - cos_psi)
            q += p.wall_uturn_follow * 0.5 * (1.0 - math.cos(nb.heading - phi))
        r_w, towards = self._walls.nearest(x, y)
        if self._next(self._uniform) < min(q, 1.0) * math.exp(-(r_w / p.wall_range) ** 2):
            self.counts[UTURN_COUNT] += 1
            return wrap_angle(2.0 * towards - phi)
        return phi

    def _ends_inside(self, x: float, y: float, ex: float, ey: float, limit2: float) -> bool:
        """Whether a kick from (x, y) whose reach ends at (ex, ey) stays in the arena (:meth:`Walls.segment_inside`)."""
        if self._ring:
            return self._walls.segment_inside(x, y, ex, ey)
        return ex * ex + ey * ey <= limit2

    # -- a whole kick ------------------------------------------------------------------

    def _ends_inside(self, x: float, y: float, ex: float, ey: float, limit2: float) -> bool:
        """Whether a straight glide from (x, y) to (ex, ey) stays in the arena (``limit2``: the disc's radius²)."""
        return self._walls.segment_inside(x, y, ex, ey) if self._ring else ex * ex + ey * ey <= limit2

    def kick(self, x: float, y: float, phi: float, own_previous: float,
             neighbours: list[Neighbour]) -> tuple[float, float, float]:
        """Draw the kick of a fish at (x, y) heading phi: returns (new heading, peak speed, duration).

        Every draw of (v, tau, g) starts from the same heading phi (heading changes do
        not accumulate across retries). After ``max_retries`` failures the heading is
        set to the wall tangent on the side the fish was already turning to, plus an
        exponential jitter away from the wall, and the interactions are recomputed
        for that heading. After ``max_resets`` such resets the kick goes towards the
        tank centre, shortened if needed to end inside. All of it is counted. With U-turns at
        the wall on, the heading they start from is that of :meth:`uturn`.

        ``neighbours`` nearest first. With ``neighbour_selection = "influential"`` they are ranked
        by influence at heading ``phi``; the first of them lends its peak speed to the memory and
        is the one a U-turn follows; the interactions are those of :meth:`interaction` (ranked
        again at the heading a U-turn or a wall reset gives). In a ring "the tank centre" of
        the last resort is the corridor: the kick goes radially away from the nearest wall.
        """
        p = self.params
        counts = self.counts
        counts["kicks"] += 1
        limit2 = p.radius * p.radius
        tau0 = p.tau0
        if p.p_rest > 0.0 and self._next(self._uniform) < p.p_rest:
            # A rest, decided once per kick (before any try at the wall): the fish keeps its heading and
            # glides at v_rest for a duration of the usual law; one that would end outside kicks instead.
            tau = self._next(self._tau)
            reach = glide(tau, 0.0, 0.0, 0.0, p.v_rest, tau0)[0] + p.kick_margin
            ex, ey = x + reach * math.cos(phi), y + reach * math.sin(phi)
            if self._ends_inside(x, y, ex, ey, limit2):
                counts[REST_COUNT] += 1
                return wrap_angle(phi), p.v_rest, tau
        if self._influential and neighbours:
            neighbours, contrib = self.influence(x, y, phi, neighbours)
        else:
            contrib = None
        neighbour_peak = neighbours[0].peak_speed if neighbours else None
        if self._uturns:
            start = base = self._uturn(x, y, phi, neighbours[0] if neighbours else None)
        else:
            start = base = phi
        if contrib is not None and base == phi:  # ranked at this heading already
            dphi, f_w = self.wall_term(x, y, base)
            for c in contrib[:p.n_perceived]:
                dphi += c
        else:
            dphi, f_w = self.interaction(x, y, base, neighbours)
        noise = p.gamma_noise * (1.0 - p.noise_wall_reduction * f_w)
        gauss, taus = self._gauss, self._tau
        for _ in range(p.max_resets + 1):
            left, block = p.max_retries, _BLOCK_RETRIES[0]
            while left > 0:
                if left <= p.max_retries - _SCALAR_RETRIES:
                    # Past the first few tries (most kicks end there): the next tries in one block,
                    # growing blocks (a kick at the wall can take thousands of tries).
                    tried, found = self._block_retries(x, y, base + dphi, noise, own_previous, neighbour_peak,
                                                       min(left, block), limit2)
                    block = min(4 * block, _BLOCK_RETRIES[1])
                    if tried:
                        left -= tried
                        if found[0] is not None:
                            return found
                        v, tau = found[1], found[2]  # the last try's, for the last resort below
                        continue
                left -= 1
                v = self.peak_speed(own_previous, neighbour_peak)
                if taus.i >= len(taus.values):
                    taus.refill()
                tau = taus.values[taus.i]
                taus.i += 1
                if gauss.i >= len(gauss.values):
                    gauss.refill()
                g = gauss.values[gauss.i]
                gauss.i += 1
                phi_new = base + dphi + noise * g
                reach = glide(tau, 0.0, 0.0, 0.0, v, tau0)[0] + p.kick_margin
                ex = x + reach * math.cos(phi_new)
                ey = y + reach * math.sin(phi_new)
                if self._ends_inside(x, y, ex, ey, limit2):
                    return wrap_angle(phi_new), v, tau
                counts["kick_retries"] += 1
            counts["wall_resets"] += 1
            theta = self._walls.nearest(x, y)[1]   # towards the nearest wall: the fish's polar angle in a disc
            side = 1.0 if wrap_angle(start - theta) >= 0.0 else -1.0
            base = theta + side * (_HALF_PI + self._next(self._jitter))
            dphi, f_w = self.interaction(x, y, base, neighbours)
            noise = p.gamma_noise * (1.0 - p.noise_wall_reduction * f_w)
        # Last resort: towards the centre; from radius r a straight kick of reach <= R + r stays inside.
        # In a ring: radially away from the nearest wall, a reach up to the other wall.
        counts["kicks_shortened"] += 1
        r = math.hypot(x, y)
        if self._ring:
            phi_new = self._walls.nearest(x, y)[1] + math.pi
            outer_nearest = p.radius - r <= r - p.inner_radius
            max_reach = max((r - p.inner_radius if outer_nearest else p.radius - r) - p.kick_margin, 0.0)
        else:
            phi_new = math.atan2(-y, -x) if r > 0.0 else phi
            max_reach = p.radius + r - p.kick_margin
        v_cap = max_reach / glide(tau, 0.0, 0.0, 0.0, 1.0, tau0)[0]   # the glide of unit peak speed
        return wrap_angle(phi_new), min(v, v_cap), tau
