"""Simulated fish are observed as the recordings are: camera frame rate, centroid window, still-fish test, segments."""

from __future__ import annotations

import numpy as np
import pytest

from lurebot_sim.constants import ANALYSIS_DT
from lurebot_sim.fish import BurstCoastParams, simulate_fish
from lurebot_sim.fish import targets as cal
from lurebot_sim.trajectories import Trajectories, preprocess

FPS = 30.0
BL = 0.035  # the preprocessing's default body length (m)


def _pair(xa, xb, ya=0.05, yb=-0.05):
    """Two fish on horizontal lines at 30 frames/s, x given per frame (m)."""
    pos = np.stack([np.stack([xa, np.full_like(xa, ya)], axis=1),
                    np.stack([xb, np.full_like(xb, yb)], axis=1)], axis=1)
    return Trajectories(positions=pos, dt=1.0 / FPS, agents=("fish0", "fish1"),
                        roles={"fish0": "fish", "fish1": "fish"})


def _slowing_pair():
    """Fish 0 swims at 6 cm/s for 6 s; fish 1 at 6 cm/s but at 2 cm/s for t in [2, 4) s."""
    t = np.arange(int(6 * FPS)) / FPS
    xa = -0.18 + 0.06 * t
    vb = np.where((t >= 2.0) & (t < 4.0), 0.02, 0.06)
    xb = -0.18 + np.concatenate([[0.0], np.cumsum(vb[:-1] / FPS)])
    return t, _pair(xa, xb)


def test_a_straight_constant_speed_pair_is_seen_at_its_speed_and_shifted_by_half_the_window():
    # Linear motion: the centroid window of w frames is the position at the window's middle, so the
    # observed track is the true one at times t0 + (w - 1)/2 frames + k * 0.12 s, exactly.
    t = np.arange(int(8 * FPS)) / FPS
    v = 0.05
    raw = _pair(-0.2 + v * t, -0.21 + v * t)
    out = cal.observe(raw)
    w = round(0.12 * FPS)
    assert out.dt == pytest.approx(ANALYSIS_DT)
    assert out.t0 == pytest.approx((w - 1) / 2 / FPS)
    times = out.t0 + ANALYSIS_DT * np.arange(out.n_samples)
    assert np.isfinite(out.positions).all()  # 5 cm/s: never still (5 cm > 1.2 BL = 4.2 cm per second)
    np.testing.assert_allclose(out.positions[:, 0, 0], -0.2 + v * times, atol=1e-12)
    np.testing.assert_allclose(out.positions[:, 1, 1], -0.05, atol=1e-12)
    step = np.diff(out.positions[:, 0, 0])
    np.testing.assert_allclose(step / ANALYSIS_DT, v, rtol=1e-9)


def test_a_fish_slower_than_the_still_threshold_is_removed_with_its_partner():
    # Path over the centred 1 s window: 6 cm/s outside [2, 4) s, 2 cm/s inside; still when it is under
    # 4.2 cm, i.e. for windows that overlap the fast part by less than 0.55 s: t in (1.95, 4.05) s.
    t, raw = _slowing_pair()
    counts = {}
    out = cal.observe(raw, counts=counts)
    times = out.t0 + ANALYSIS_DT * np.arange(out.n_samples)
    present = np.isfinite(out.positions).all(axis=(1, 2))
    # Away from the edges of the removed stretch (by the window's half-width and one analysis step), the
    # answer is known: present well outside, missing well inside, for both fish.
    margin = 0.5 * 0.12 + ANALYSIS_DT + 1 / FPS
    outside = (times < 1.95 - margin) | (times > 4.05 + margin)
    inside = (times > 1.95 + margin) & (times < 4.05 - margin)
    assert present[outside & (times > 0.2) & (times < 5.8)].all()
    assert not np.isfinite(out.positions[inside]).any()
    # Frame-level count: fish 1's still frames span ~2.1 s, 63 frames (plus or minus the discretisation).
    assert 60 <= counts["observed_still_removed"] <= 66, counts
    assert counts["observed_agent_samples"] == raw.positions.shape[0] * 2
    # Without the still test nothing is removed: the test above is the still-fish filter's doing.
    kept = cal.observe(raw, {**_defaults(), "still_distance": None})
    assert np.isfinite(kept.positions).all()


def _defaults():
    import dataclasses

    from lurebot_sim.trajectories.preprocess import PreprocessParams

    return dataclasses.asdict(PreprocessParams())


def test_observe_equals_the_recordings_preprocessing_on_simulated_and_constructed_tracks():
    _, slowing = _slowing_pair()
    sim = simulate_fish(2, 300.0, dt=1.0 / FPS, seed=5, params=BurstCoastParams.calovi2018(gamma_wall=0.05),
                        burn_in=30.0)
    for raw in (slowing, sim):
        counts = {}
        got = cal.observe(raw, counts=counts)
        want, rep = preprocess(raw)
        assert got.positions.shape == want.positions.shape
        assert got.t0 == pytest.approx(want.t0) and got.dt == pytest.approx(want.dt)
        np.testing.assert_array_equal(np.isfinite(got.positions), np.isfinite(want.positions))
        np.testing.assert_allclose(got.positions, want.positions, atol=1e-12, equal_nan=True)
        assert counts["observed_still_removed"] == rep["counts"]["still_removed"]
        assert "observed_full_preprocess" not in counts


def test_a_track_that_is_not_clean_goes_through_the_full_preprocessing_and_is_counted():
    _, raw = _slowing_pair()
    pos = raw.positions.copy()
    pos[50, 0] = [0.3, 0.0]  # a jump outside the tank
    pos[90:93, 1] = np.nan  # a short gap
    dirty = Trajectories(positions=pos, dt=raw.dt, agents=raw.agents, roles=raw.roles)
    counts = {}
    got = cal.observe(dirty, counts=counts)
    want, _ = preprocess(dirty, swaps=False)  # a simulation knows who is who
    assert counts["observed_full_preprocess"] == 1
    np.testing.assert_allclose(got.positions, want.positions, atol=1e-12, equal_nan=True)


def test_simulate_observes_at_the_frame_rate_only_when_told():
    p = BurstCoastParams.calovi2018()
    direct = cal.simulate(p, hours=0.05, seed=3, episode_minutes=3.0)
    counts = {}
    seen = cal.simulate(p, hours=0.05, seed=3, episode_minutes=3.0, observation=cal.Observation.default(FPS),
                        counts=counts)
    assert direct[0].dt == pytest.approx(ANALYSIS_DT) and seen[0].dt == pytest.approx(ANALYSIS_DT)
    assert "observation" not in direct[0].metadata
    assert seen[0].metadata["observation"]["fps"] == pytest.approx(FPS)
    assert counts["observed_agent_samples"] == round(3 * 60 * FPS) * 2


def test_the_observation_of_experiments_is_one_and_is_checked():
    settings = _defaults()
    rec = {"preprocess": {"params": settings, "frame_rate": 30.0}}
    a = cal.Experiment("a", [], dict(rec))
    b = cal.Experiment("b", [], dict(rec))
    assert cal.Observation.of_experiments([a, b]) == cal.Observation(30.0, settings)
    ep = cal.Experiment("c", [], {"preprocess": "none (an episode file)"})
    assert cal.Observation.of_experiments([ep]) == cal.Observation()
    with pytest.raises(ValueError, match="not all observed the same way"):
        cal.Observation.of_experiments([a, ep])
    other = cal.Experiment("d", [], {"preprocess": {"params": {**settings, "window": 0.2}, "frame_rate": 30.0}})
    with pytest.raises(ValueError, match="not all observed the same way"):
        cal.Observation.of_experiments([a, other])
    with pytest.raises(ValueError, match="fps"):
        cal.Observation(-1.0, settings)
    with pytest.raises(ValueError, match="unknown preprocess setting"):
        cal.Observation(30.0, {**settings, "windw": 0.1})
