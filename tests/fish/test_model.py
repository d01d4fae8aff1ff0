"""Burst-and-coast fish: the coefficients and the kick rule (heading terms, bounded resampling, fallbacks)."""

import dataclasses
import math

import numpy as np
import pytest

from lurebot_sim.fish.model import KickRule, Neighbour, wrap_angle
from lurebot_sim.fish.params import BurstCoastParams


def test_the_calovi2018_preset_has_the_published_coefficients():
    # Typed from docs/facts.md, "Virtual fish" (cm, s), not from the code.
    p = BurstCoastParams.calovi2018()
    expected = dict(radius=25.0, tau0=0.8, tau_min=0.2, tau_mean=0.525, tau_shape=2.0, v_min=1.0, v_scale=40.0,
                    v_shape=3.0, v_max=35.0, p_neighbour_speed=0.5, p_own_speed=0.4, kick_margin=0.7,
                    gamma_wall=0.23, wall_range=6.0, wall_cos2=0.7, gamma_att=0.3, att_d0=3.0, att_scale=3.0,
                    att_range=20.0, att_cos=0.33, gamma_ali=0.3, ali_range=20.0, ali_cos2=0.3, ali_psi_cos=0.6,
                    ali_psi_cos2=0.32, gamma_noise=0.3, noise_wall_reduction=0.0, max_retries=1000)
    for name, value in expected.items():
        assert getattr(p, name) == value, name
    assert p.p_fresh_speed == pytest.approx(0.1)
    assert p.radius_m == 0.25


@pytest.mark.parametrize("field, value, words", [
    ("tau0", -0.8, "tau0"), ("radius", 0.0, "radius"), ("tau_mean", 0.1, "tau_mean"),
    ("v_max", 0.5, "v_max"), ("p_own_speed", 0.6, "p_own_speed"), ("p_neighbour_speed", 1.5, "p_neighbour_speed"),
    ("max_retries", 0, "max_retries"), ("n_perceived", 1.5, "n_perceived"), ("kick_margin", 30.0, "kick_margin"),
    ("gamma_wall", float("nan"), "gamma_wall"),
])
def test_bad_coefficient_is_named(field, value, words):
    # p_neighbour_speed at the published 0.5, so that p_own_speed 0.6 makes the shares sum past 1
    # whatever the default preset's value.
    with pytest.raises(ValueError, match=words):
        BurstCoastParams(**{"p_neighbour_speed": 0.5, field: value})


def test_non_number_and_unknown_fields_are_rejected():
    with pytest.raises(TypeError, match="gamma_att"):
        BurstCoastParams(gamma_att="0.3")
    with pytest.raises(ValueError, match="gamma_atract"):
        BurstCoastParams.from_dict({"gamma_atract": 0.3})
    p = BurstCoastParams(gamma_ali=0.1)
    assert BurstCoastParams.from_dict(p.to_dict()) == p
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.gamma_ali = 0.2


def _rule(seed=0, **kw):
    return KickRule(BurstCoastParams.calovi2018(**kw), np.random.default_rng(seed))


def test_interaction_matches_hand_computed_terms():
    rule = _rule()
    x, y, phi = 12.0, -5.0, 0.4
    nb = Neighbour(x=15.0, y=-1.0, heading=1.3, peak_speed=10.0)
    # Hand computation from the formulas of docs/facts.md, "Virtual fish".
    r_w = 25.0 - math.hypot(12.0, -5.0)
    th = wrap_angle(0.4 - math.atan2(-5.0, 12.0))
    d = 5.0  # a 3-4-5 triangle
    psi = math.atan2(4.0, 3.0) - 0.4
    dph = 1.3 - 0.4
    wall = 0.23 * math.exp(-(r_w / 6) ** 2) * math.sin(th) * (1 + 0.7 * math.cos(2 * th))
    att = 0.3 * ((d - 3) / 3) / (1 + (d / 20) ** 2) * math.sin(psi) * (1 - 0.33 * math.cos(psi))
    ali = (0.3 * math.exp(-(d / 20) ** 2) * math.sin(dph) * (1 + 0.3 * math.cos(2 * dph))
           * (1 + 0.6 * math.cos(psi) - 0.32 * math.cos(2 * psi)))
    dphi, f_w = rule.interaction(x, y, phi, [nb])
    assert dphi == pytest.approx(wall + att + ali, rel=1e-12)
    assert f_w == pytest.approx(math.exp(-(r_w / 6) ** 2))


def test_interaction_is_mirror_antisymmetric_and_has_the_right_signs():
    rule = _rule()
    rng = np.random.default_rng(3)
    for _ in range(200):
        x, y, xn, yn = rng.uniform(-17, 17, 4)
        phi, phin = rng.uniform(-np.pi, np.pi, 2)
        a, _ = rule.interaction(x, y, phi, [Neighbour(xn, yn, phin, 5.0)])
        b, _ = rule.interaction(x, -y, -phi, [Neighbour(xn, -yn, -phin, 5.0)])
        assert b == pytest.approx(-a, abs=1e-12)
    # Attraction alone (centre of the tank, neighbour parallel so that alignment vanishes):
    # towards a neighbour beyond att_d0 on the left, away from one closer than att_d0.
    far, _ = rule.interaction(0.0, 0.0, 0.0, [Neighbour(5.0, 5.0, 0.0, 5.0)])
    near, _ = rule.interaction(0.0, 0.0, 0.0, [Neighbour(1.0, 1.0, 0.0, 5.0)])
    at_d0, _ = rule.interaction(0.0, 0.0, 0.0, [Neighbour(0.0, 3.0, 0.0, 5.0)])
    assert far > 0 > near
    assert at_d0 == pytest.approx(0.0, abs=1e-12)
    # The wall turns a fish near it away: |theta_w| grows.
    for th in np.linspace(0.1, np.pi - 0.1, 12):
        dphi, _ = rule.interaction(24.0, 0.0, th, [])
        assert abs(wrap_angle(th + dphi)) > abs(th) - 1e-12


def test_retries_restart_from_the_same_heading():
    # Heading towards the nearby wall with no noise: long kicks fail, short ones succeed;
    # whatever the number of retries, the accepted heading is phi + delta_phi exactly.
    rule = _rule(seed=1, gamma_noise=0.0, p_neighbour_speed=0.0, p_own_speed=0.0)
    x, y, phi = 18.0, 0.0, 0.3
    dphi, _ = rule.interaction(x, y, phi, [])
    retried = 0
    for _ in range(300):
        before = rule.counts["kick_retries"]
        phi_new, v, tau = rule.kick(x, y, phi, 10.0, [])
        retried += rule.counts["kick_retries"] > before
        assert phi_new == pytest.approx(wrap_angle(phi + dphi), abs=1e-12)
        reach = v * 0.8 * (1 - math.exp(-tau / 0.8)) + 0.7
        assert math.hypot(x + reach * math.cos(phi_new), y + reach * math.sin(phi_new)) <= 25.0
    assert retried > 30
    assert rule.counts["wall_resets"] == 0


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_wall_tangent_reset_sets_the_heading_used_for_the_kick(side):
    # At 0.5 cm from the wall, heading almost straight out and no noise: every draw fails
    # (the margin alone, 0.7 cm, reaches the wall), so the heading must be reset to the
    # tangent on the side the fish was turning to, and the kick must then succeed.
    rule = _rule(seed=2, gamma_noise=0.0, max_retries=50)
    x, y = 24.5, 0.0
    phi = side * 0.01
    phi_new, v, tau = rule.kick(x, y, phi, 20.0, [])
    assert rule.counts["kick_retries"] >= 50  # all of the first 50, maybe a few after the reset
    assert rule.counts["wall_resets"] == 1
    assert rule.counts["kicks_shortened"] == 0
    theta_w = wrap_angle(phi_new - 0.0)
    assert np.sign(theta_w) == side
    assert abs(theta_w) > np.pi / 2  # pointing into the tank, past the tangent
    reach = v * 0.8 * (1 - math.exp(-tau / 0.8)) + 0.7
    assert math.hypot(x + reach * math.cos(phi_new), y + reach * math.sin(phi_new)) <= 25.0


def test_last_resort_kicks_towards_the_centre_and_ends_inside():
    # A margin of 24 cm from r = 20 cm: no tangent kick can end inside, only one towards the centre.
    rule = _rule(seed=4, gamma_noise=0.0, kick_margin=24.0, max_retries=5, max_resets=3)
    x, y = 0.0, 20.0
    phi_new, v, tau = rule.kick(x, y, 0.2, 30.0, [])
    assert rule.counts["wall_resets"] == 4
    assert rule.counts["kick_retries"] == 5 * 4
    assert rule.counts["kicks_shortened"] == 1
    assert phi_new == pytest.approx(-np.pi / 2)
    reach = v * 0.8 * (1 - math.exp(-tau / 0.8)) + 24.0
    assert abs(20.0 - reach) <= 25.0 + 1e-9


def test_speed_redraws_are_counted_and_bounded():
    rule = _rule(seed=5, p_neighbour_speed=0.9, p_own_speed=0.0)
    speeds = [rule.peak_speed(own_previous=10.0, neighbour_peak=50.0) for _ in range(500)]
    # A neighbour faster than v_max is never copied; only fresh speeds <= v_max come out.
    assert max(speeds) <= 35.0 and 50.0 not in speeds and 10.0 not in speeds
    assert rule.counts["speed_redraws"] > 500 * 5
    impossible = _rule(v_min=0.0, v_scale=40.0, v_shape=200.0, v_max=1.0, p_neighbour_speed=0.0, p_own_speed=0.0)
    with pytest.raises(RuntimeError, match="v_max=1.0"):
        impossible.peak_speed(own_previous=10.0, neighbour_peak=None)


# -- U-turns along the wall (wall_uturn, wall_uturn_follow; off in the published model) -------------

def test_the_published_model_has_no_uturns_and_draws_nothing_for_them():
    p = BurstCoastParams.calovi2018()
    assert p.wall_uturn == 0.0 and p.wall_uturn_follow == 0.0 and p.wall_uturn_front == 0.0
    rule = _rule()
    i = rule._uniform.i
    assert rule.uturn(24.9, 0.0, 0.5 * math.pi, []) == 0.5 * math.pi
    assert rule._uniform.i == i  # no random number taken: the published kicks are unchanged
    assert "wall_uturns" not in rule.counts


@pytest.mark.parametrize("theta_w", [0.5 * math.pi, -0.5 * math.pi, 2.0, -0.3])
def test_a_uturn_mirrors_the_heading_in_the_radius_through_the_fish(theta_w):
    # At the wall (r_w = 0, f_w = 1) with wall_uturn 1 every kick turns back: theta_w -> -theta_w.
    rule = _rule(wall_uturn=1.0)
    polar = 2.2
    x, y = 25.0 * math.cos(polar), 25.0 * math.sin(polar)
    phi = wrap_angle(polar + theta_w)
    new = rule.uturn(x, y, phi, [])
    assert wrap_angle(new - polar) == pytest.approx(-theta_w, abs=1e-12)
    assert rule.counts["wall_uturns"] == 1


@pytest.mark.parametrize("u, f, front, dphi, behind", [
    (0.3, 0.0, 0.0, 0.0, False), (0.1, 0.6, 0.0, math.pi, False), (0.1, 0.6, 0.0, 0.5 * math.pi, False),
    (0.0, 1.0, 0.0, 2.5, False), (0.5, 1.0, 0.0, math.pi, False),
    # wall_uturn_front: the spontaneous rate is scaled by 1 - front for a neighbour ahead, by 1 for one behind
    (0.3, 0.0, 1.0, 0.0, False), (0.3, 0.0, 1.0, 0.0, True), (0.3, 0.2, 0.6, 1.0, False), (0.3, 0.2, 0.6, 1.0, True),
])
def test_uturn_probability_is_the_wall_factor_times_the_capped_rate(u, f, front, dphi, behind):
    r_w, wall_range = 4.0, 6.0
    rule = _rule(seed=3, wall_uturn=u, wall_uturn_follow=f, wall_uturn_front=front, wall_range=wall_range)
    x, phi = 25.0 - r_w, 0.5 * math.pi  # heading +y; the neighbour 3 cm ahead (psi = 0) or behind (psi = pi)
    nb = [Neighbour(x=x, y=-3.0 if behind else 3.0, heading=phi + dphi, peak_speed=10.0)]
    n = 20_000
    turned = sum(rule.uturn(x, 0.0, phi, nb) != phi for _ in range(n))
    w_front = 1.0 if behind else 1.0 - front
    expected = min(1.0, u * w_front + f * 0.5 * (1.0 - math.cos(dphi))) * math.exp(-(r_w / wall_range) ** 2)
    assert turned == rule.counts["wall_uturns"]
    assert turned / n == pytest.approx(expected, abs=4.0 * math.sqrt(expected * (1 - expected) / n) + 1e-9)


def test_uturn_fields_are_probabilities():
    for name in ("wall_uturn", "wall_uturn_follow", "wall_uturn_front"):
        with pytest.raises(ValueError, match=name):
            BurstCoastParams(**{name: 1.5})
        with pytest.raises(ValueError, match=name):
            BurstCoastParams(**{name: -0.1})


def test_a_neighbours_weight_scales_its_attraction_and_alignment_and_nothing_else():
    """``Neighbour.weight`` w: the pair term is w times a conspecific's (0: the neighbour is not felt), the wall
    term unchanged; 1 gives the very same floats."""
    rule = _rule()
    x, y, phi = 12.0, -5.0, 0.4
    att, ali = rule.pair_term(x, y, phi, Neighbour(15.0, -1.0, 1.3, 10.0))
    for w in (0.0, 0.25, 1.7):
        a, b = rule.pair_term(x, y, phi, Neighbour(15.0, -1.0, 1.3, 10.0, w))
        assert a == pytest.approx(w * att, rel=1e-12, abs=1e-15) and b == pytest.approx(w * ali, rel=1e-12, abs=1e-15)
    wall, _ = rule.wall_term(x, y, phi)
    assert rule.interaction(x, y, phi, [Neighbour(15.0, -1.0, 1.3, 10.0, 0.0)])[0] == wall
    assert rule.pair_term(x, y, phi, Neighbour(15.0, -1.0, 1.3, 10.0, 1.0)) == (att, ali)
