"""The stepping virtual fish (FishDriver): continuous-time kicks under any stepping, neighbours of any kind."""

import math

import numpy as np
import pytest

from lurebot_sim.agents import AgentState, FishDriver
from lurebot_sim.fish import BurstCoastParams, VirtualFish, simulate_fish, simulate_stepped_pair

# The peak-speed stand-in and the stepped agent were validated on the published fish: test them there.
CALOVI = BurstCoastParams.calovi2018()


def _still(x=0.05, y=0.02):
    return AgentState(np.array([x, y]), np.zeros(2), 0.3, peak_speed=0.1)


def _circling(t, speed, radius=0.15, visible=True):
    a = speed / radius * t
    p = radius * np.array([math.cos(a), math.sin(a)]) if visible else np.full(2, np.nan)
    return AgentState(p, speed * np.array([-math.sin(a), math.cos(a)]), a + math.pi / 2)


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _pair_stats(p, dt):
    """Mean speed, wall distance, pair distance (cm) and |dphi| (deg) from positions in cm."""
    v = np.diff(p, axis=0) / dt
    h = np.arctan2(v[..., 1], v[..., 0])
    return {
        "speed": np.hypot(v[..., 0], v[..., 1]).mean(),
        "r_w": (25.0 - np.hypot(p[..., 0], p[..., 1])).mean(),
        "d": np.hypot(*(p[:, 0] - p[:, 1]).T).mean(),
        "dphi": np.degrees(np.abs(_wrap(h[:, 0] - h[:, 1]))).mean(),
    }


def test_is_a_fish_driver():
    assert isinstance(VirtualFish(), FishDriver)


def test_kicks_do_not_depend_on_the_stepping_rate():
    # With a still neighbour, what the fish sees at a kick is exact at any stepping,
    # so stepping at 1/30 s and at 0.12 s must give the same fish at common times (every 0.6 s).
    traces = {}
    for steps_per_0p6 in (18, 5):
        fish = VirtualFish(CALOVI)
        fish.reset(np.random.default_rng(42), _still())
        dt = 0.6 / steps_per_0p6
        out = []
        for k in range(1, 1000 * steps_per_0p6 + 1):
            s = fish.advance(k * dt, _still())
            if k % steps_per_0p6 == 0:
                out.append(s.position)
        traces[steps_per_0p6] = np.array(out)
        assert fish.counts["kicks"] > 600 / 0.525 * 0.9
    np.testing.assert_allclose(traces[18], traces[5], atol=1e-9)


def test_two_stepped_fish_match_the_batch_simulator():
    dt, hours = 0.12, 2.0
    rng = np.random.default_rng(2024)
    a, b = VirtualFish(CALOVI), VirtualFish(CALOVI)
    sa = a.reset(rng, _still())
    sb = b.reset(rng, sa)
    n = int(hours * 3600 / dt)
    p = np.empty((n, 2, 2))
    p[0] = sa.position, sb.position
    for k in range(1, n):
        # Each sees the other as it was at the previous step, extrapolated to its kicks.
        sa, sb = a.advance(k * dt, sb, neighbour_time=(k - 1) * dt), b.advance(k * dt, sa, neighbour_time=(k - 1) * dt)
        p[k] = sa.position, sb.position
    stepped = _pair_stats(p * 100, dt)
    batch = _pair_stats(simulate_fish(duration=hours * 3600, dt=dt, seed=2025, params=CALOVI).positions * 100, dt)
    for name in stepped:
        assert abs(stepped[name] / batch[name] - 1) < 0.15, (name, stepped[name], batch[name])
    assert np.hypot(p[..., 0], p[..., 1]).max() < 0.25


@pytest.mark.parametrize("step", [1 / 30, 0.12])
def test_the_peak_stand_in_is_the_oldest_speed_of_a_slowing_neighbour_within_the_window(step):
    # A neighbour slowing steadily, u(t) = 30 - t cm/s: the highest registered speed in the
    # last second is the earliest one, registered every 0.12 s (0.133 s at most at 30 Hz).
    u = lambda t: 0.30 - 0.01 * t
    state = lambda t: AgentState(np.array([0.0, 0.1]), np.array([u(t), 0.0]), 0.0)
    fish = VirtualFish(BurstCoastParams.calovi2018(p_neighbour_speed=1.0, p_own_speed=0.0))
    fish.reset(np.random.default_rng(6), state(0.0))
    checked, late = 0, 0
    for k in range(1, int(20 / step)):
        t = k * step
        before = fish.counts["kicks"]
        s = fish.advance(t, state(t))
        if t > 1.5 and fish.counts["kicks"] > before:
            assert u(t - 1.0 + 0.134) - 1e-9 <= s.peak_speed <= u(t - 1.0) + 1e-9
            late += s.peak_speed < u(t - 1.0 + 0.05)
            checked += 1
    assert checked > 25
    if step < 0.1:
        # Not every 1/30 s observation is registered: the earliest one is often > 0.05 s into the window.
        assert late > checked / 4


def test_a_fish_seeing_a_bursting_neighbour_without_its_peak_speed_keeps_its_speed():
    # Two fish that cannot see each other's peak speeds: with the 1 s window of highest
    # speeds they swim like a normal pair; with the current speed they slow to a crawl.
    ref = _pair_stats(simulate_fish(duration=5400.0, seed=31, params=CALOVI).positions * 100, 0.12)
    window = _pair_stats(simulate_stepped_pair(1.5, 0.12, seed=32, show_peak_speed=False, params=CALOVI).positions * 100,
                         0.12)
    current = _pair_stats(simulate_stepped_pair(0.5, 0.12, seed=33, show_peak_speed=False, params=CALOVI,
                                                peak_window=0.0).positions * 100, 0.12)
    for name in ref:
        assert abs(window[name] / ref[name] - 1) < 0.15, (name, window[name], ref[name])
    assert current["speed"] < 0.5 * ref["speed"]


def test_fish_reacts_to_a_lure_it_sees():
    dist = {}
    for visible in (True, False):
        fish = VirtualFish()
        s = fish.reset(np.random.default_rng(1), _circling(0.0, 0.04, visible=visible))
        d = []
        for k in range(1, 9000):  # 5 minutes at 30 Hz
            t = k / 30
            s = fish.advance(t, _circling(t, 0.04, visible=visible))
            d.append(np.linalg.norm(s.position - _circling(t, 0.04).position))
            assert np.hypot(*s.position) < 0.25
        dist[visible] = np.mean(d)
        assert (fish.counts["neighbour_missing"] > 0) == (not visible)
    assert dist[True] < 0.6 * dist[False]


def test_a_neighbour_without_bursts_lends_its_highest_recent_speed():
    params = BurstCoastParams.calovi2018(p_neighbour_speed=1.0, p_own_speed=0.0)
    fish = VirtualFish(params)
    lure = AgentState(np.array([0.0, 0.1]), np.array([0.2, 0.0]), 0.0)  # 20 cm/s, no peak speed
    s = fish.reset(np.random.default_rng(0), lure)
    assert s.peak_speed == pytest.approx(0.2)
    for k in range(1, 60):
        s = fish.advance(k * 0.12, lure)
        assert s.peak_speed == pytest.approx(0.2)
    # It slows down to 10 cm/s at t = 7.2 s: its 20 cm/s stays the stand-in for 1 s (peak_window), then 10 cm/s.
    slow = AgentState(np.array([0.0, 0.1]), np.array([0.1, 0.0]), 0.0)
    t = 60 * 0.12
    fish.advance(t, slow)
    while fish.kick_time < t + 0.9:
        assert fish.advance(fish.kick_time, slow).peak_speed == pytest.approx(0.2)
    fish.advance(t + 1.01, slow)
    s = fish.advance(fish.kick_time, slow)
    assert s.peak_speed == pytest.approx(0.1)
    # With peak_window 0 it is the current speed right away.
    now = VirtualFish(params, peak_window=0.0)
    now.reset(np.random.default_rng(0), lure)
    now.advance(1.0, lure)
    assert now.advance(now.kick_time + 1e-9, slow).peak_speed == pytest.approx(0.1)
    # A neighbour faster than v_max (50 cm/s) is never copied; the redraws are counted.
    fish = VirtualFish(BurstCoastParams.calovi2018(p_neighbour_speed=0.9, p_own_speed=0.0))
    fast = AgentState(np.array([0.0, 0.1]), np.array([0.5, 0.0]), 0.0)
    fish.reset(np.random.default_rng(0), fast)
    peaks = [fish.advance(k * 0.12, fast).peak_speed for k in range(1, 100)]
    assert max(peaks) <= 0.35 and fish.counts["speed_redraws"] > 50


def test_state_is_si_and_consistent_with_the_glide():
    fish = VirtualFish(CALOVI, position=[0.1, -0.05], heading=1.0)
    s0 = fish.reset(np.random.default_rng(3), _still())
    np.testing.assert_allclose(s0.position, [0.1, -0.05])
    assert s0.speed == pytest.approx(s0.peak_speed)
    t = 0.5 * fish.kick_time
    s = fish.advance(t, _still())
    # Speed decays as e^(-t/tau0) and the velocity points along the heading.
    assert s.speed == pytest.approx(s0.peak_speed * math.exp(-t / 0.8))
    np.testing.assert_allclose(s.velocity / s.speed, [math.cos(s.heading), math.sin(s.heading)])
    h = 1e-6
    ahead = fish.state(t + h)
    np.testing.assert_allclose((ahead.position - s.position) / h, s.velocity, rtol=1e-4)


def test_bad_use_is_named():
    with pytest.raises(RuntimeError, match="before reset"):
        VirtualFish().advance(1.0, _still())
    fish = VirtualFish()
    fish.reset(np.random.default_rng(0), _still(), time=2.0)
    fish.advance(3.0, _still())
    with pytest.raises(ValueError, match="2.5"):
        fish.advance(2.5, _still())
    with pytest.raises(ValueError, match="outside the usable tank"):
        VirtualFish(position=[0.3, 0.0])
    with pytest.raises(ValueError, match="heading"):
        VirtualFish(heading=float("inf"))
    with pytest.raises(ValueError, match="peak_window"):
        VirtualFish(peak_window=-1.0)
    with pytest.raises(TypeError, match="BurstCoastParams"):
        VirtualFish(params={"radius": 25.0})


def test_the_lure_weighs_lure_weight_and_a_bursting_fish_weighs_one():
    """A neighbour without bursts of its own (a lure) is seen with the fish's ``lure_weight``; a fish (its peak
    speed given) with weight 1, whatever ``lure_weight`` is."""
    fish = VirtualFish(BurstCoastParams.calovi2018(lure_weight=0.3))
    lure = AgentState(np.array([0.0, 0.1]), np.array([0.2, 0.0]), 0.0)
    other = AgentState(np.array([0.05, -0.1]), np.array([0.0, 0.1]), 1.5, peak_speed=0.1)
    fish.reset(np.random.default_rng(0), [lure, other])
    seen = fish._seen([lure, other], 0.0, 0.0, 0.0, 0.0)
    assert sorted(n.weight for n in seen) == [0.3, 1.0]
    assert [n.weight for n in seen if n.peak_speed == pytest.approx(10.0)] == [1.0]
    with pytest.raises(ValueError, match="lure_weight"):
        BurstCoastParams.calovi2018(lure_weight=-0.1)
