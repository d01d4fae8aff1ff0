"""The 2019 ring behaviours: the carried goal's law, and each direction rule on fish placed by hand."""

import math

import numpy as np
import pytest

from lurebot_sim.controllers.ring_behaviours import RingBehaviour, RingBehaviourConfig
from lurebot_sim.tables import TableError

T = 1.0 / 30.0


def _behaviour(**kw):
    """A behaviour on a centred circle without wander or pauses unless ``kw`` says otherwise: the rules' analytic
    cases."""
    kw = {"centre_x": 0.0, "centre_y": 0.0, "radius_sd": 0.0, "speed_sd": 0.0, "stop_rate": 0.0, **kw}
    c = RingBehaviourConfig(period=T, **kw)
    return RingBehaviour([c], [np.random.default_rng(0)]), c


def _on_ring(angle, r=0.24):
    return np.array([[r * math.cos(angle), r * math.sin(angle)]])


def test_a_lure_on_its_goal_goes_round_at_the_angular_speed_in_its_direction():
    b, c = _behaviour(kind="despotic", angular_speed=0.3, direction=-1)
    phi = 0.5
    no_fish = np.full((1, 5, 2), np.nan)
    for k in range(300):
        goal, speed, has = b.update(k * T, _on_ring(phi), no_fish)
        assert has[0] and speed[0] == pytest.approx(0.3 * c.radius)
        assert math.hypot(*goal[0]) == pytest.approx(c.radius)
        phi = math.atan2(goal[0, 1], goal[0, 0])  # the lure reaches its goal every frame
    travelled = math.remainder(phi - 0.5, 2 * math.pi)
    assert travelled == pytest.approx(-0.3 * 300 * T, rel=1e-9)
    assert b.counts["ring_reversals"][0] == 0


def test_the_goal_waits_for_a_lure_held_back():
    b, c = _behaviour(kind="despotic", angular_speed=0.6, lead=0.2)
    for k in range(200):
        goal, _, _ = b.update(k * T, _on_ring(1.0), np.full((1, 5, 2), np.nan))
    ahead = math.remainder(math.atan2(goal[0, 1], goal[0, 0]) - 1.0, 2 * math.pi)
    assert ahead == pytest.approx(-0.2)


def _fish(angles, r=0.26):
    a = np.asarray(angles, float)
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)[None]


def test_the_follower_takes_the_direction_of_its_group_and_stops_with_it():
    b, c = _behaviour(kind="follower", direction=-1, step=0.25)
    lure = _on_ring(0.0)
    start = np.array([0.1, 0.2, -0.1, 0.3, 2.5])
    t = 0.0
    for k in range(8):  # the group moves counter-clockwise at 0.2 rad/s
        b.update(t, lure, _fish(start + 0.2 * t))
        t += 0.25
    assert b.heading[0] == 1.0
    for k in range(4):  # the group stands still
        b.update(t, lure, _fish(start + 0.2 * 1.75))
        t += 0.25
    assert b.heading[0] == 0.0
    assert b.counts["ring_stops"][0] == 1


def test_a_follower_without_a_group_goes_towards_the_fish():
    b, _ = _behaviour(kind="follower", direction=1)
    b.update(0.0, _on_ring(0.0), _fish([-2.0, -2.1, -1.9, -2.2, -2.05]))  # all behind it, clockwise
    assert b.heading[0] == -1.0


def test_feedback_initiative_leads_while_followed_and_turns_to_the_fish_when_not():
    b, c = _behaviour(kind="feedback_initiative", direction=1, step=0.25, patience=1.0)
    t = 0.0
    behind = np.array([-0.2, -0.3, -0.4, -0.5, 2.0])
    for k in range(12):  # three fish behind it follow at 0.3 rad/s: it keeps leading
        b.update(t, _on_ring(0.3 * t), _fish(behind + 0.3 * t))
        t += 0.25
    assert b.heading[0] == 1.0 and b.counts["ring_reversals"][0] == 0
    lure_phi = 0.3 * t
    fish = _fish(lure_phi - np.array([0.6, 0.7, 0.8, 0.9, 1.0]))  # the fish stop, behind it
    for k in range(8):
        b.update(t, _on_ring(lure_phi), fish)
        t += 0.25
    assert b.heading[0] == -1.0 and b.counts["ring_reversals"][0] == 1


def test_the_feedback_initiative_also_turns_at_its_spontaneous_rate_and_the_follower_does_not():
    """``reversal_rate`` r: a followed Feedback-Initiative lure (its fish go with it, here 0.2-0.6 rad behind it
    and then ahead of it after a turn: followers either way) still reverses, as a Bernoulli draw of r step at each
    decision (the count within 4 SD of its expectation); a Follower's direction stays its group's."""
    rate, step, n = 0.1, 0.25, 8000
    for kind in ("feedback_initiative", "follower"):
        b, c = _behaviour(kind=kind, direction=1, step=step, reversal_rate=rate, patience=60.0)
        t, phi, fish_phi = 0.0, 0.0, -np.array([0.2, 0.3, 0.4, 0.5, 0.6])
        for k in range(n):  # the lure goes its way at 0.3 rad/s; five fish follow it, whichever way it goes
            h = b.heading[0] if b.heading[0] != 0 else 1.0
            phi += 0.3 * h * step
            fish_phi = fish_phi + 0.3 * h * step
            b.update(t, _on_ring(phi), _fish(fish_phi))
            t += step
        rev = b.counts["ring_reversals"][0]
        if kind == "follower":
            assert rev <= 2
        else:
            p = rate * step
            assert abs(rev - n * p) < 4 * math.sqrt(n * p * (1 - p))


def test_bad_settings_are_refused_by_name():
    with pytest.raises(TableError, match="kind"):
        RingBehaviourConfig(kind="leader")
    with pytest.raises(TableError, match="step"):
        RingBehaviourConfig(step=0.01, period=T)
    with pytest.raises(TableError, match="radius"):
        RingBehaviourConfig(radius=0.35)


def test_the_goal_circle_lies_about_its_centre_and_wanders_with_its_set_statistics():
    """Off-centre circle and Ornstein-Uhlenbeck wander: over 1000 s with the lure on its goal, the goal's distance
    to the set centre has the set mean and SD and an autocorrelation of 1/e at the set time; the angular speed
    has its set mean and SD and is never negative."""
    centre = (0.010, -0.005)
    b, c = _behaviour(kind="despotic", angular_speed=0.3, centre_x=centre[0], centre_y=centre[1],
                      radius_sd=0.003, radius_tau=1.0, speed_sd=0.05, speed_tau=5.0)
    n = 30000
    r, w = np.empty(n), np.empty(n)
    lure = np.array([[centre[0] + c.radius, centre[1]]])
    for k in range(n):
        goal, speed, has = b.update(k * T, lure, np.full((1, 5, 2), np.nan))
        r[k] = math.hypot(goal[0, 0] - centre[0], goal[0, 1] - centre[1])
        w[k] = speed[0] / r[k]
        lure = goal
    assert r.mean() == pytest.approx(c.radius, abs=3e-4)
    assert r.std() == pytest.approx(0.003, rel=0.15)
    lag = int(round(1.0 / T))
    z = r - r.mean()
    assert float(np.mean(z[lag:] * z[:-lag]) / z.var()) == pytest.approx(math.exp(-1.0), abs=0.1)
    assert w.mean() == pytest.approx(0.3, abs=0.01) and w.std() == pytest.approx(0.05, rel=0.2)
    assert w.min() >= 0.0


def test_without_wander_the_goal_circle_keeps_its_radius_and_speed():
    b, c = _behaviour(kind="despotic", radius_sd=0.0, speed_sd=0.0, centre_x=0.0, centre_y=0.0)
    for k in range(100):
        goal, speed, _ = b.update(k * T, _on_ring(0.2), np.full((1, 5, 2), np.nan))
        assert math.hypot(*goal[0]) == pytest.approx(c.radius) and speed[0] == pytest.approx(c.angular_speed * c.radius)


def test_each_burst_draws_its_own_angular_speed_and_keeps_it():
    """A Despotic lure reversing at random (a new burst at every reversal) with ``burst_speed_sd``: within a burst
    the speed is one value; over the bursts the values have mean ``angular_speed`` and SD ``burst_speed_sd``.
    Without it every burst runs at ``angular_speed``."""
    b, c = _behaviour(kind="despotic", angular_speed=0.4, burst_speed_sd=0.08, reversal_rate=0.5, step=0.25)
    lure, no_fish = _on_ring(0.0), np.full((1, 5, 2), np.nan)
    per_burst, h_prev = [], None
    for k in range(60000):
        goal, speed, _ = b.update(k * T, lure, no_fish)
        w = speed[0] / c.radius
        h = b.heading[0]
        if h != h_prev:
            per_burst.append([w])
        else:
            per_burst[-1].append(w)
        h_prev, lure = h, goal
    assert len(per_burst) > 300
    assert all(max(x) - min(x) < 1e-12 for x in per_burst)
    speeds = np.array([x[0] for x in per_burst[1:]])
    assert speeds.mean() == pytest.approx(0.4, abs=0.015) and speeds.std() == pytest.approx(0.08, rel=0.15)
    b, c = _behaviour(kind="despotic", angular_speed=0.4, reversal_rate=0.5, step=0.25)
    for k in range(3000):
        _, speed, _ = b.update(k * T, _on_ring(0.0), no_fish)
        assert speed[0] == pytest.approx(0.4 * c.radius)
    with pytest.raises(TableError, match="burst_speed_sd"):
        RingBehaviourConfig(burst_speed_sd=0.9)


def test_a_radius_wander_of_order_two_is_smooth_with_its_set_sd_and_time():
    """``radius_order = 2``: the goal's radius has the set SD, the autocorrelation (1 + t/tau) exp(-t/tau) of an
    Ornstein-Uhlenbeck process through a lag of the same time, and steps per period far smaller than order 1's
    (whose steps are sd sqrt(2 period / tau) sqrt(2 / pi) on average)."""
    steps = {}
    for order in (1, 2):
        b, c = _behaviour(kind="despotic", radius_sd=0.01, radius_tau=1.0, radius_order=order)
        n = 60000
        r = np.empty(n)
        lure = _on_ring(0.0)
        for k in range(n):
            goal, _, _ = b.update(k * T, lure, np.full((1, 5, 2), np.nan))
            r[k] = math.hypot(*goal[0])
            lure = goal
        steps[order] = float(np.abs(np.diff(r)).mean())
        if order == 2:
            assert r.std() == pytest.approx(0.01, rel=0.15)
            z = r - r.mean()
            for lag_s in (0.5, 1.0, 2.0):
                lag = int(round(lag_s / T))
                rho = float(np.mean(z[lag:] * z[:-lag]) / z.var())
                assert rho == pytest.approx((1 + lag_s) * math.exp(-lag_s), abs=0.1)
    assert steps[1] == pytest.approx(0.01 * math.sqrt(2 * T) * math.sqrt(2 / math.pi), rel=0.1)
    assert steps[2] < steps[1] / 5
    with pytest.raises(TableError, match="radius_order"):
        RingBehaviourConfig(radius_order=3)


def test_the_despotic_lure_pauses_at_its_rate_for_its_duration_and_goes_on_its_way():
    b, c = _behaviour(kind="despotic", direction=-1, stop_rate=0.01, stop_duration=20.0, step=0.25)
    lure, no_fish = _on_ring(0.0), np.full((1, 5, 2), np.nan)
    n = int(round(20000 / T))
    h = np.empty(n)
    for k in range(n):
        goal, speed, _ = b.update(k * T, lure, no_fish)
        h[k] = b.heading[0]
        if h[k] == 0:
            assert speed[0] == 0.0
        lure = goal
    assert set(np.unique(h)) == {-1.0, 0.0}  # it never reverses
    starts = np.flatnonzero((h[1:] == 0) & (h[:-1] != 0)) + 1
    ends = np.flatnonzero((h[1:] != 0) & (h[:-1] == 0)) + 1
    lengths = (ends[: len(starts)] - starts[: len(ends)]) * T
    assert np.allclose(lengths, 20.0, atol=0.25 + 2 * T)
    moving_s = float(np.sum(h != 0) * T)
    assert len(starts) / moving_s == pytest.approx(0.01, rel=0.3)  # about 100 pauses a 10 000 s of motion
    assert b.counts["ring_stops"][0] == len(starts)
    with pytest.raises(TableError, match="stop_rate"):
        RingBehaviourConfig(stop_rate=0.5)
    with pytest.raises(TableError, match="stop_duration"):
        RingBehaviourConfig(stop_duration=0.0)


def test_a_lure_its_robot_left_behind_is_fetched_and_the_circle_goes_on_from_it():
    """``fetch``: a lure further than ``fetch`` from its robot is the goal, at rest, until the robot is within half
    of it; then the goal circle goes on from the lure's angle. Without a robot's position nothing is fetched."""
    b, c = _behaviour(kind="despotic", angular_speed=0.3, direction=1, fetch=0.03, lead=0.35)
    no_fish = np.full((1, 5, 2), np.nan)
    lure = np.array([[0.0, 0.27]])  # left near the outer wall, off the goal circle (0.24 m)
    goal, speed, _ = b.update(0.0, lure, no_fish, robot=np.array([[0.0, 0.245]]))  # 2.5 cm: not beyond
    assert math.hypot(*goal[0]) == pytest.approx(c.radius) and speed[0] > 0
    goal, speed, _ = b.update(T, lure, no_fish, robot=np.array([[0.0, 0.235]]))  # 3.5 cm: fetched
    np.testing.assert_allclose(goal[0], lure[0])
    assert speed[0] == 0.0 and b.counts["ring_fetches"][0] == 1
    goal, _, _ = b.update(2 * T, lure, no_fish, robot=np.array([[0.0, 0.252]]))  # 1.8 cm: still fetching
    np.testing.assert_allclose(goal[0], lure[0])
    goal, speed, _ = b.update(3 * T, lure, no_fish, robot=np.array([[0.0, 0.258]]))  # 1.2 cm: under it again
    assert math.hypot(*goal[0]) == pytest.approx(c.radius)
    assert math.atan2(goal[0, 1], goal[0, 0]) == pytest.approx(math.pi / 2 + 0.3 * T, abs=1e-9)
    assert speed[0] > 0 and b.counts["ring_fetches"][0] == 1
    far = b.update(4 * T, lure, no_fish)[0]  # no robot given: the circle, however far the robot may be
    assert math.hypot(*far[0]) == pytest.approx(c.radius)
