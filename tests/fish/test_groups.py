"""Groups of virtual fish: the neighbours a fish reacts to (nearest or most influential), a ring corridor's
two walls, and the one kick rule shared by the simulator and the stepping agent for N fish."""

import math

import numpy as np
import pytest

from lurebot_sim.agents import AgentState
from lurebot_sim.fish import BurstCoastParams, VirtualFish, simulate_fish_episodes, simulate_kicks
from lurebot_sim.fish.glide import glide
from lurebot_sim.fish.model import KickRule, Neighbour
from lurebot_sim.fish.simulate import glide_positions, neighbours_of
from lurebot_sim.tables import TableError

CALOVI = BurstCoastParams.calovi2018()
RING = dict(radius=29.0, inner_radius=19.0)


def _terms(x, y, phi, nb, p=CALOVI):
    """Attraction + alignment of one neighbour, written out from the formulas of docs/fish.md."""
    d = math.hypot(nb.x - x, nb.y - y)
    psi = math.atan2(nb.y - y, nb.x - x) - phi
    dph = nb.heading - phi
    att = 0.3 * ((d - 3.0) / 3.0) / (1 + (d / 20.0) ** 2) * math.sin(psi) * (1 - 0.33 * math.cos(psi))
    ali = (0.3 * math.exp(-(d / 20.0) ** 2) * math.sin(dph) * (1 + 0.3 * math.cos(2 * dph))
           * (1 + 0.6 * math.cos(psi) - 0.32 * math.cos(2 * psi)))
    return att + ali


def test_influential_selection_keeps_the_k_largest_contributions_nearest_the_k_closest():
    x, y, phi = 0.0, 0.0, 0.0
    # nearest first: a close neighbour straight ahead, aligned (contributes little), then two farther ones
    # off to the side and turned (contribute more)
    nbs = [Neighbour(3.5, 0.0, 0.0, 10.0), Neighbour(0.0, 8.0, 1.2, 10.0), Neighbour(-6.0, -9.0, -2.0, 10.0)]
    c = [_terms(x, y, phi, nb) for nb in nbs]
    order = sorted(range(3), key=lambda j: -abs(c[j]))
    assert order[0] != 0  # the nearest is not the most influential here
    wall = KickRule(CALOVI, np.random.default_rng(0)).wall_term(x, y, phi)[0]
    for k in (1, 2, 3):
        near = KickRule(CALOVI.calovi2018(n_perceived=k), np.random.default_rng(0))
        infl = KickRule(CALOVI.calovi2018(n_perceived=k, neighbour_selection="influential"),
                        np.random.default_rng(0))
        assert near.interaction(x, y, phi, nbs)[0] == pytest.approx(wall + sum(c[:k]), abs=1e-12)
        assert infl.interaction(x, y, phi, nbs)[0] == pytest.approx(wall + sum(c[j] for j in order[:k]), abs=1e-12)
        assert infl.perceived(x, y, phi, nbs) == [nbs[j] for j in order[:k]]
    # with every neighbour perceived the two rules sum the same terms
    assert infl.interaction(x, y, phi, nbs)[0] == pytest.approx(near.interaction(x, y, phi, nbs)[0], abs=1e-12)


def test_the_speed_memory_copies_the_most_influential_neighbour():
    nbs = [Neighbour(3.5, 0.0, 0.0, 5.0), Neighbour(0.0, 8.0, 1.2, 20.0)]
    p = CALOVI.calovi2018(p_neighbour_speed=1.0, p_own_speed=0.0, max_retries=1, max_resets=1)
    x, y, phi = 0.0, 0.0, 0.0  # the centre: every short kick ends inside
    assert abs(_terms(x, y, phi, nbs[1])) > abs(_terms(x, y, phi, nbs[0]))
    _, v_near, _ = KickRule(p, np.random.default_rng(1)).kick(x, y, phi, 12.0, nbs)
    _, v_infl, _ = KickRule(BurstCoastParams.calovi2018(p_neighbour_speed=1.0, p_own_speed=0.0, max_retries=1,
                                                        max_resets=1, neighbour_selection="influential"),
                            np.random.default_rng(1)).kick(x, y, phi, 12.0, nbs)
    assert (v_near, v_infl) == (5.0, 20.0)


def test_bad_selection_and_ring_are_named():
    with pytest.raises(TableError, match="neighbour_selection"):
        BurstCoastParams(neighbour_selection="closest")
    with pytest.raises(TableError, match="inner_radius"):
        BurstCoastParams.calovi2018(radius=29.0, inner_radius=28.0)


@pytest.mark.parametrize("arena", [{}, RING], ids=["disc", "ring"])
def test_simulator_and_stepping_agent_draw_the_same_kicks_for_five_fish(arena):
    """Each kick of a 5-fish simulation, given to a VirtualFish at the same place seeing the other four as
    AgentStates (in a shuffled order), is the same kick: heading, peak speed and duration, bit for bit."""
    p = BurstCoastParams.calovi2018(neighbour_selection="influential", **arena)
    log = simulate_kicks(5, duration=60.0, seed=3, params=p)
    rng = np.random.default_rng(0)
    checked = 0
    for k in range(5, log.n_kicks, 2):
        i, t = int(log.fish[k]), float(log.t0[k])
        pos, heading, speed = glide_positions(_before(log, k), np.array([t]))
        states = [AgentState(pos[0, j] / 100.0, np.zeros(2), float(heading[0, j]), peak_speed=float(speed[0, j]))
                  for j in range(5) if j != i]
        # the positions, headings and peak speeds both sides see, in cm
        me = pos[0, i] / 100.0
        x, y = (me * 100.0).tolist()
        if p.walls.nearest(x, y)[0] < p.kick_margin:
            continue  # a start the agent refuses (closer to a wall than kick_margin)
        xs = [float(s.position[0] * 100.0) for s in states]
        ys = [float(s.position[1] * 100.0) for s in states]
        rule = KickRule(p, np.random.default_rng(k))
        own = rule.fresh_speed()
        want = rule.kick(x, y, float(heading[0, i]), own,
                         neighbours_of(-1, x, y, xs, ys, [s.heading for s in states],
                                       [s.peak_speed * 100.0 for s in states]))
        shuffled = [states[j] for j in rng.permutation(4)]
        fish = VirtualFish(p, position=me, heading=float(heading[0, i]))
        got = fish.reset(np.random.default_rng(k), shuffled, time=t)
        assert (got.heading, got.peak_speed, fish.kick_time) == (want[0], want[1] / 100.0, t + want[2])
        checked += 1
    assert checked > 100


def _before(log, k):
    """The glides of ``log`` started before kick ``k`` (what every fish was doing when kick k was drawn)."""
    from dataclasses import replace

    keep = np.arange(k)
    return replace(log, fish=log.fish[keep], t0=log.t0[keep], x0=log.x0[keep], y0=log.y0[keep],
                   phi=log.phi[keep], v=log.v[keep], tau=log.tau[keep])


def test_in_a_ring_no_fish_leaves_the_corridor_nor_crosses_the_inner_wall():
    p = BurstCoastParams.calovi2018(neighbour_selection="influential", **RING)
    log = simulate_kicks(6, duration=600.0, seed=5, params=p)
    # every glide, sampled finely along its length (not only at its ends)
    s = np.linspace(0.0, 1.0, 41)
    length = log.length[:, None] * s
    x = log.x0[:, None] + length * np.cos(log.phi)[:, None]
    y = log.y0[:, None] + length * np.sin(log.phi)[:, None]
    r = np.hypot(x, y)
    assert r.min() >= 19.0 and r.max() <= 29.0
    assert log.counts["kick_retries"] > 0  # the walls were met
    # the same fish in a disc of the outer radius cross the middle (no inner wall there)
    disc = simulate_kicks(6, duration=120.0, seed=5, params=BurstCoastParams.calovi2018(radius=29.0))
    assert np.hypot(disc.x0, disc.y0).min() < 15.0


def test_a_ring_wall_term_turns_the_fish_away_from_the_nearest_wall():
    rule = KickRule(BurstCoastParams.calovi2018(**RING), np.random.default_rng(0))
    # at (20, 0), 1 cm from the inner wall, heading about +y (along it): whether tilted towards the inner wall
    # or away from it, the wall term turns it clockwise, towards +x, away from the inner wall
    assert rule.wall_term(20.0, 0.0, math.pi / 2 + 0.3)[0] < 0
    assert rule.wall_term(20.0, 0.0, math.pi / 2 - 0.3)[0] < 0
    # at (28, 0) the outer wall is nearest: counter-clockwise, towards -x, as in a disc
    assert rule.wall_term(28.0, 0.0, math.pi / 2 - 0.3)[0] > 0
    assert rule.wall_term(28.0, 0.0, math.pi / 2 + 0.3)[0] > 0
    assert rule.wall_term(20.0, 0.0, 1.0)[1] == pytest.approx(math.exp(-(1 / 6) ** 2))
    assert rule.wall_term(28.0, 0.0, 1.0)[1] == pytest.approx(math.exp(-(1 / 6) ** 2))


def test_last_resort_in_a_ring_goes_radially_away_from_the_nearest_wall():
    # 0.1 cm from the outer wall with a margin of 4.95 cm: no kick along or away from the wall fits (its
    # end plus margin leaves the corridor), only a shortened one straight in, towards the inner wall
    p = BurstCoastParams.calovi2018(gamma_noise=0.0, kick_margin=4.95, max_retries=5, max_resets=2, **RING)
    rule = KickRule(p, np.random.default_rng(4))
    x, y = 28.9, 0.0
    phi_new, v, tau = rule.kick(x, y, 0.0, 30.0, [])
    assert rule.counts["kicks_shortened"] == 1 and rule.counts["wall_resets"] == 3
    assert phi_new == pytest.approx(-math.pi)
    reach = glide(tau, 0.0, 0.0, 0.0, v, p.tau0)[0] + p.kick_margin
    assert 28.9 - reach >= 19.0 - 1e-9


def test_in_the_disc_the_most_influential_neighbour_keeps_five_fish_together_the_nearest_does_not():
    """Lei et al. 2020 (PLoS Comput Biol 16:e1007194): k = 1 most influential keeps a group of 5 cohesive,
    k = 1 nearest does not. Group dispersion (RMS distance to the barycentre) over 8 x 5 min, 25 cm disc."""
    disp = {}
    for sel in ("nearest", "influential"):
        eps = simulate_fish_episodes(8, 5, duration=300.0, dt=0.5, seed=11, burn_in=30.0,
                                     params=BurstCoastParams.calovi2018(neighbour_selection=sel))
        per = [np.sqrt(((e.positions - e.positions.mean(1, keepdims=True)) ** 2).sum(-1).mean(1)).mean()
               for e in eps]
        disp[sel] = (np.mean(per), np.std(per, ddof=1) / math.sqrt(len(per)))
    (m_near, se_near), (m_infl, se_infl) = disp["nearest"], disp["influential"]
    assert m_infl < 0.8 * m_near
    assert m_near - m_infl > 4 * math.hypot(se_near, se_infl)


@pytest.mark.parametrize("arena", [{}, RING], ids=["disc", "ring"])
def test_a_body_margin_keeps_every_centre_that_far_from_the_walls_and_the_episode_keeps_the_tanks(arena):
    """With ``body_margin`` m the fish's centre swims in the walls moved inwards by m (every glide, sampled along
    its length, and the stepping agent's samples), while the episode's arena stays the tank's; without the margin
    the same fish come nearer the walls than m."""
    m = 0.6
    p = BurstCoastParams.calovi2018(neighbour_selection="nearest", n_perceived=2, body_margin=m, **arena)
    outer, inner = p.radius, p.inner_radius
    assert p.swim_walls.outer == outer - m and p.swim_walls.inner == (inner + m if inner else 0.0)

    def reach(params):
        log = simulate_kicks(6, duration=300.0, seed=5, params=params)
        s = np.linspace(0.0, 1.0, 41)
        length = log.length[:, None] * s
        r = np.hypot(log.x0[:, None] + length * np.cos(log.phi)[:, None],
                     log.y0[:, None] + length * np.sin(log.phi)[:, None])
        return r.min(), r.max()

    lo, hi = reach(p)
    assert hi <= outer - m + 1e-9 and (not inner or lo >= inner + m - 1e-9)
    lo0, hi0 = reach(BurstCoastParams.calovi2018(neighbour_selection="nearest", n_perceived=2, **arena))
    assert hi0 > outer - m or (inner and lo0 < inner + m)
    ep = simulate_fish_episodes(1, 6, duration=120.0, dt=0.12, seed=2, params=p)[0]
    assert (ep.walls.outer, ep.walls.inner) == (outer / 100.0, inner / 100.0)
    r = np.hypot(*ep.positions.reshape(-1, 2).T)
    assert r.max() <= (outer - m) / 100.0 + 1e-9
    # the stepping agent: its start and its samples in the same narrowed walls
    fish = VirtualFish(p)
    rng = np.random.default_rng(4)
    still = AgentState(np.array([0.0, (inner + outer) / 200.0 if inner else 0.0]), np.zeros(2), 0.0, peak_speed=0.1)
    rs = [float(np.hypot(*fish.reset(rng, still).position))]
    rs += [float(np.hypot(*fish.advance(float(t), still).position)) for t in np.arange(0.1, 120.0, 0.1)]
    assert max(rs) <= (outer - m) / 100.0 + 1e-9 and (not inner or min(rs) >= (inner + m) / 100.0 - 1e-9)
    with pytest.raises(TableError, match="inner_radius"):
        BurstCoastParams.calovi2018(radius=29.0, inner_radius=26.0, body_margin=0.9)


def test_no_body_margin_is_the_model_itself():
    p = BurstCoastParams.calovi2018(**RING)
    assert p.swimming() is p and KickRule(p, np.random.default_rng(0)).params is p


def test_a_rest_is_decided_once_per_kick_and_keeps_the_heading():
    """With ``p_rest`` a kick is a rest with that probability, decided before any try at the wall (so rests
    cannot pile up where kicks are retried): the rests' share of the kicks is p_rest, less the few that would
    end outside; a rest keeps the fish's heading and glides at ``v_rest``. Without rests there is no counter."""
    p_rest, v_rest = 0.2, 0.5
    p = BurstCoastParams.calovi2018(neighbour_selection="nearest", n_perceived=2, p_rest=p_rest, v_rest=v_rest,
                                    **RING)
    log = simulate_kicks(6, duration=600.0, seed=3, params=p)
    kicks, rests = log.counts["kicks"], log.counts["rests"]
    se = math.sqrt(p_rest * (1 - p_rest) / kicks)
    assert p_rest - 4 * se - 0.01 <= rests / kicks <= p_rest + 4 * se, (rests, kicks)
    # a rest glides at v_rest with the heading of the fish's previous glide (a kick that copies v_rest from
    # memory turns: its heading is the model's draw); the first kick of each fish has no previous glide
    kept = 0
    for i in range(6):
        k = np.flatnonzero(log.fish == i)
        kept += int((np.isclose(np.cos(log.phi[k[1:]] - log.phi[k[:-1]]), 1.0, rtol=0, atol=1e-12)
                     & (log.v[k[1:]] == v_rest)).sum())
    assert rests - 6 <= kept <= rests, (kept, rests)
    assert (log.v == v_rest).sum() > kept  # the memory rule copies rests' speeds too
    plain = simulate_kicks(6, duration=60.0, seed=3, params=BurstCoastParams.calovi2018(**RING))
    assert "rests" not in plain.counts
