"""The twin as a dm_env environment: the contract, determinism, inputs, the fish hook, Gymnasium via shimmy."""

import math
import unittest

import dm_env
import numpy as np
import pytest
from dm_env import test_utils

import lurebot_sim
from lurebot_sim.agents import AgentState


class TestDmEnvContract(test_utils.EnvironmentTestMixin, unittest.TestCase):
    def make_object_under_test(self):
        return lurebot_sim.load(seed=3, time_limit=0.5)


def test_specs_and_timestep_types():
    env = lurebot_sim.load(seed=0, time_limit=0.2)
    spec = env.action_spec()
    assert spec.shape == (1, 2) and np.all(spec.minimum == -1.0) and np.all(spec.maximum == 1.0)
    obs_spec = env.observation_spec()
    assert list(obs_spec) == ["robot_pose", "lure_pose", "lure_velocity", "fish_pose", "fish_velocity"]
    assert [obs_spec[k].shape for k in obs_spec] == [(1, 3), (1, 3), (1, 2), (1, 3), (1, 2)]
    ts = env.reset()
    assert ts.step_type == dm_env.StepType.FIRST and ts.reward is None
    steps = 0
    while not ts.last():
        ts = env.step([0.1, 0.1])
        steps += 1
        assert ts.reward == 0.0 and ts.discount == 1.0
        for k, v in ts.observation.items():
            assert v.shape == obs_spec[k].shape and np.all(np.isfinite(v))
    assert steps == 6  # 0.2 s at 30 Hz
    assert env.control_timestep() == pytest.approx(1 / 30)


def _rollout(seed, n=120):
    env = lurebot_sim.load(seed=seed)
    ts = env.reset()
    rng = np.random.default_rng(99)
    out = [np.concatenate([v.ravel() for v in ts.observation.values()])]
    for _ in range(n):
        ts = env.step(rng.uniform(-0.6, 0.6, 2))
        out.append(np.concatenate([v.ravel() for v in ts.observation.values()]))
    return np.array(out), env


def test_same_seed_same_trajectory_bit_for_bit():
    a, _ = _rollout(7)
    b, _ = _rollout(7)
    c, _ = _rollout(8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_observations_do_not_share_memory():
    env = lurebot_sim.load(seed=0)
    ts = env.reset()
    obs1 = ts.observation
    obs2 = env.step([0.2, 0.2]).observation
    for k in obs1:
        assert not np.shares_memory(obs1[k], obs2[k])
        assert not np.shares_memory(obs2[k], env.physics.data.qpos)


def test_episode_starts_with_lure_coupled_over_the_robot():
    env = lurebot_sim.load(seed=5)
    for _ in range(3):
        env.reset()
        assert env.physics.lure_coupled()[0]
        assert np.hypot(*env.physics.lure_robot_offset()[0]) < 1e-9
        assert np.hypot(*env.physics.robot_pose()[0, :2]) <= 0.18


@pytest.mark.parametrize("action,match", [([0.1], "shape"), ([[0.1, 0.1], [0.1, 0.1]], "shape"),
                                          ([np.nan, 0.0], "finite"), ([0.1, np.inf], "finite")])
def test_bad_action_is_rejected(action, match):
    env = lurebot_sim.load(seed=0)
    env.reset()
    with pytest.raises(ValueError, match=match):
        env.step(action)


def test_out_of_bound_action_is_capped_and_counted():
    env = lurebot_sim.load(seed=0)
    env.reset()
    for _ in range(30):
        env.step([2.0, 2.0])
    assert env.physics.wheel_setpoints()[0] == pytest.approx([1.0, 1.0])
    assert env.task.counts()["firmware_capped_commands"] == 30


@pytest.mark.parametrize("overrides,match", [({"magnet_strenght": 1.0}, "magnet_strenght"),
                                             ({"lure_mass": 0.0}, "lure_mass"),
                                             ({"max_acceleration": -1.0}, "max_acceleration"),
                                             ({"time_limit": 0}, "time_limit"),
                                             ({"initial_robot_pose": (0.3, 0.0, 0.0)}, "initial_robot_pose"),
                                             ({"initial_lure_pose": (0.0, 0.0)}, "initial_lure_pose"),
                                             ({"fish_driver": object()}, "fish_driver"),
                                             ({"firmware_rate": 1000.0}, "firmware_rate")])
def test_bad_override_is_named(overrides, match):
    with pytest.raises(ValueError, match=match):
        lurebot_sim.load(seed=0, **overrides)


def test_overrides_reach_the_physics():
    env = lurebot_sim.load(seed=0, magnet_gap=0.017, lure_friction=0.3, max_acceleration=1.0)
    assert env.physics.magnet_gap() == pytest.approx(0.017)
    assert env.physics.lure_friction() == pytest.approx(0.3)
    assert env.task.firmware.config.max_acceleration == 1.0


class CircleFish:
    """A test fish on a circle of radius 0.1 m at 0.1 m/s; records what it was shown."""

    def __init__(self):
        self.calls = []

    def reset(self, rng, neighbour, time=0.0):
        self.calls.append(("reset", time, neighbour))
        self.phase = float(rng.uniform(0, 2 * math.pi))
        return self.advance(time, neighbour, record=False)

    def advance(self, time, neighbour, record=True):
        if record:
            self.calls.append(("advance", time, neighbour))
        a = self.phase + time
        p = 0.1 * np.array([math.cos(a), math.sin(a)])
        v = 0.1 * np.array([-math.sin(a), math.cos(a)])
        return AgentState(p, v, a + math.pi / 2)


def test_fish_driver_is_reset_advanced_and_sees_the_lure():
    fish = CircleFish()
    env = lurebot_sim.load(seed=2, fish_driver=fish)
    ts = env.reset()
    assert fish.calls[0][0] == "reset"
    for _ in range(10):
        lure_before = env.physics.lure_pose()[0]
        ts = env.step([0.2, 0.25])
        kind, t, seen = fish.calls[-1]
        assert kind == "advance" and len(seen) == 1  # the pair's fish sees the one lure
        np.testing.assert_allclose(seen[0].position, lure_before[:2])
    # the fish is posed where the driver said, at the environment's time
    t = env.physics.time()
    a = fish.phase + t
    np.testing.assert_allclose(ts.observation["fish_pose"][0, :2], 0.1 * np.array([math.cos(a), math.sin(a)]),
                               atol=1e-12)
    np.testing.assert_allclose(ts.observation["fish_velocity"][0], 0.1 * np.array([-math.sin(a), math.cos(a)]),
                               atol=1e-12)
    assert math.cos(ts.observation["fish_pose"][0, 2] - (a + math.pi / 2)) == pytest.approx(1.0)


def test_parked_fish_stays_put():
    env = lurebot_sim.load(seed=0, parked_fish_pose=(0.1, -0.05, 0.5))
    ts = env.reset()
    np.testing.assert_allclose(ts.observation["fish_pose"], [[0.1, -0.05, 0.5]], atol=1e-12)
    for _ in range(5):
        ts = env.step([0.1, 0.1])
    np.testing.assert_allclose(ts.observation["fish_pose"], [[0.1, -0.05, 0.5]], atol=1e-12)
    np.testing.assert_allclose(ts.observation["fish_velocity"], [[0.0, 0.0]])


def test_diagnostics_and_counts():
    env = lurebot_sim.load(seed=1)
    env.reset()
    env.step([0.1, 0.1])
    d = env.task.diagnostics(env.physics)
    assert set(d) >= {"lure_robot_offset", "coupled", "magnet_force", "wheel_speeds", "wheel_setpoints"}
    assert d["coupled"][0] == 1.0 and d["magnet_force"][0, 2] < 0  # held, and pulled down
    c = env.task.counts()
    assert c["firmware_commands"] == 1 and c["firmware_ticks"] == 3


def test_gymnasium_through_shimmy():
    gymnasium = pytest.importorskip("gymnasium")
    from shimmy import DmControlCompatibilityV0

    env = DmControlCompatibilityV0(lurebot_sim.load(seed=0, time_limit=0.5))
    obs, info = env.reset(seed=0)
    assert set(obs) == {"robot_pose", "lure_pose", "lure_velocity", "fish_pose", "fish_velocity"}
    assert isinstance(env.action_space, gymnasium.spaces.Box) and env.action_space.shape == (1, 2)
    steps, truncated = 0, False
    while not truncated:
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains({k: v.astype(env.observation_space[k].dtype) for k, v in obs.items()})
        steps += 1
    assert steps == 15 and not terminated


def test_a_tank_of_several_pairs_and_fish_swims_every_fish_watching_everyone():
    """Two robots and three fish (each its own driver): every fish is shown both lures and the two other fish,
    the observations have one row per agent, and the same seed gives the same episode."""
    def run(seed):
        fish = [CircleFish() for _ in range(3)]
        env = lurebot_sim.load(seed=seed, pairs=2, fish=3, fish_driver=fish)
        ts = env.reset()
        for _ in range(20):
            before = env.physics.fish_pose(), env.physics.lure_pose()
            ts = env.step(np.array([[0.1, 0.12], [-0.05, 0.05]]))
        return env, ts, fish, before

    env, ts, fish, (fish_before, lure_before) = run(4)
    assert {k: v.shape for k, v in ts.observation.items()} == {
        "robot_pose": (2, 3), "lure_pose": (2, 3), "lure_velocity": (2, 2), "fish_pose": (3, 3),
        "fish_velocity": (3, 2)}
    for f in fish:
        kind, _, seen = f.calls[-1]
        assert kind == "advance" and len(seen) == 2 + 2
    # fish 0 saw the two lures, then fish 1 and 2, where they were when the step began
    seen = fish[0].calls[-1][2]
    np.testing.assert_allclose([s.position for s in seen], np.concatenate([lure_before[:, :2], fish_before[1:, :2]]),
                               atol=1e-12)
    again = run(4)[1]
    for k in ts.observation:
        np.testing.assert_array_equal(ts.observation[k], again.observation[k])
    with pytest.raises(ValueError, match="one fish_driver per fish"):
        lurebot_sim.load(seed=0, fish=3, fish_driver=[CircleFish()])
