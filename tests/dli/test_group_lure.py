"""A DLI lure among a group: the behaviour sees every fish and keeps its closest one's prediction; its draws and
the DLI-ideal rollout stay in the network's ring corridor (the inner wall rejects draws too)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

from lurebot_sim.constants import CONTROL_TIMESTEP  # noqa: E402
from lurebot_sim.controllers.dli_behaviour import BehaviourConfig, DLIBehaviour  # noqa: E402
from lurebot_sim.dli.model import load_weights  # noqa: E402
from lurebot_sim.dli.rollout import DLIPredictor, simulate_dli_with_fish  # noqa: E402
from lurebot_sim.fish import BurstCoastParams, VirtualFish  # noqa: E402
from lurebot_sim.walls import RING_2019  # noqa: E402


@pytest.fixture(scope="module")
def ring_model():
    m = load_weights("dli_groups_pair")
    assert m.walls == RING_2019
    return m


def _arc(t, r, w, phase):
    return np.stack([r * np.cos(phase + w * t), r * np.sin(phase + w * t)], -1)


def _behaviour(model, k, var_coef, seed, measured=False):
    cfg = BehaviourConfig(var_coef=var_coef, tank_radius=model.walls.outer, always_current_pos=measured)
    return DLIBehaviour(DLIPredictor(model, var_coef=var_coef), cfg, np.random.default_rng(seed), neighbours=k,
                        selection="closest")


def test_the_closest_fish_is_the_pair_behaviours_neighbour(ring_model):
    """Two fish, one always far across the ring: the group behaviour's mean goals are the pair behaviour's fed the
    near fish (a batch of two windows against one through a float32 network: equal within a micrometre, not bit
    for bit; the measured lure is fed back, so that no rounding is carried from goal to goal)."""
    group, pair = _behaviour(ring_model, 2, 0.0, 1, True), _behaviour(ring_model, 1, 0.0, 1, True)
    sent = 0
    for i in range(300):
        t = i * CONTROL_TIMESTEP
        lure = _arc(t, 0.24, 0.5, 0.0)[None]
        near = _arc(t, 0.23, 0.5, -0.3)
        far = _arc(t, 0.25, 0.5, np.pi)  # across the ring, going round with them
        g = group.update(t, lure, np.stack([far, near])[None])
        p = pair.update(t, lure, near[None])
        np.testing.assert_array_equal(g["sample"], p["sample"])
        np.testing.assert_array_equal(g["sent"], p["sent"])
        if g["sent"].any():
            sent += 1
            np.testing.assert_allclose(group.goal, pair.goal, atol=1e-6, rtol=0)
    assert sent > 50
    assert group.counts_of(0)["dli_goals_sent"] == pair.counts_of(0)["dli_goals_sent"] == sent


def test_a_group_lures_goals_stay_in_the_corridor(ring_model):
    """Sampled goals (var_coef 1) of a lure among 3 fish never fall inside the inner wall or beyond the outer."""
    b = _behaviour(ring_model, 3, 1.0, 4)
    rng = np.random.default_rng(2)
    r = []
    for i in range(900):
        t = i * CONTROL_TIMESTEP
        lure = _arc(t, 0.20, 0.6, 0.0)[None]  # close to the inner wall: many draws would end inside it
        fish = np.stack([_arc(t, 0.21 + 0.02 * j, 0.6, -0.2 * (j + 1)) for j in range(3)])
        fish = fish + rng.normal(0, 0.002, fish.shape)
        out = b.update(t, lure, fish[None])
        if out["sent"].any():
            r.append(np.hypot(*b.goal[0]))
    r = np.array(r)
    assert r.size > 100
    assert r.min() >= RING_2019.inner - 1e-9 and r.max() < RING_2019.outer


def test_a_fish_not_seen_for_six_samples_is_left_out(ring_model):
    """A fish missing from the frames is not a neighbour; with none complete the DLI keeps its last goal."""
    b = _behaviour(ring_model, 2, 0.0, 0)
    for i in range(120):
        t = i * CONTROL_TIMESTEP
        fish = np.stack([_arc(t, 0.23, 0.5, -0.3), np.full(2, np.nan)])
        if i >= 60:
            fish[0] = np.nan
        b.update(t, _arc(t, 0.24, 0.5, 0.0)[None], fish[None])
    c = b.counts_of(0)
    assert c["dli_goals_sent"] > 10 and c["dli_skipped_missing"] > 10


def test_the_neighbours_are_checked():
    model = load_weights("dli_groups_pair")
    with pytest.raises(ValueError, match="neighbours must be an integer >= 1"):
        DLIBehaviour(DLIPredictor(model), BehaviourConfig(), np.random.default_rng(0), neighbours=0)


def test_dli_ideal_among_a_group_stays_in_the_ring(ring_model):
    fish = BurstCoastParams.preset("zebrafish_groups")
    eps = simulate_dli_with_fish(lambda: VirtualFish(params=fish), ring_model, n_episodes=2, duration=30.0, seed=3,
                                 n_fish=3)
    for ep in eps:
        assert ep.agents == ("dli", "fish0", "fish1", "fish2")
        assert ep.walls == RING_2019 and ep.metadata["n_fish"] == 3
        r = np.hypot(ep.positions[..., 0], ep.positions[..., 1])
        assert np.isfinite(r).all()
        assert r.min() >= RING_2019.inner - 1e-9 and r.max() <= RING_2019.outer + 1e-9
        # the fish move: each swims at least a body length's worth
        steps = np.hypot(*np.diff(ep.positions[:, 1:], axis=0).transpose(2, 0, 1))
        assert (steps.sum(0) > 0.3).all()
    assert not np.array_equal(eps[0].positions, eps[1].positions)
    with pytest.raises(ValueError, match="n_fish must be an integer >= 1"):
        simulate_dli_with_fish(lambda: VirtualFish(params=fish), ring_model, duration=30.0, n_fish=0)
