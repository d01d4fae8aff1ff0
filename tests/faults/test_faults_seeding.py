"""Seeding through dm_control's ``task.random`` and through Gymnasium reproduces episodes; bad seeds are named."""

from __future__ import annotations

import lurebot_sim  # noqa: F401  (first: sets MUJOCO_GL before MuJoCo loads)

import numpy as np
import pytest


def _poses(env, steps=3):
    ts = env.reset()
    out = [np.concatenate([ts.observation["robot_pose"], ts.observation["lure_pose"]])]
    for _ in range(steps):
        ts = env.step([0.05, 0.08])
        out.append(np.concatenate([ts.observation["robot_pose"], ts.observation["lure_pose"]]))
    return np.array(out)


def test_gymnasium_reset_seed_reproduces_the_episode():
    shimmy = pytest.importorskip("shimmy")
    env = shimmy.DmControlCompatibilityV0(lurebot_sim.load())
    o1, _ = env.reset(seed=11)
    a, _, _, _, _ = env.step(np.array([0.05, 0.08]))
    o2, _ = env.reset(seed=11)
    b, _, _, _, _ = env.step(np.array([0.05, 0.08]))
    for k in o1:
        np.testing.assert_array_equal(o1[k], o2[k])
        np.testing.assert_array_equal(a[k], b[k])
    o3, _ = env.reset(seed=12)
    assert not np.array_equal(o1["robot_pose"], o3["robot_pose"])


def test_gymnasium_check_env_passes():
    shimmy = pytest.importorskip("shimmy")
    from gymnasium.utils.env_checker import check_env

    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the unbounded observation boxes are warned about, rightly
        check_env(shimmy.DmControlCompatibilityV0(lurebot_sim.load()), skip_render_check=True)


def test_dm_control_task_random_seeds_the_episode():
    env = lurebot_sim.load()
    env.task._random = np.random.RandomState(5)
    a = _poses(env)
    env.task._random = np.random.RandomState(5)
    b = _poses(env)
    np.testing.assert_array_equal(a, b)
    # A RandomState handed to the task (dm_control's own convention) is its randomness too.
    from lurebot_sim.task.biohybrid import BiohybridTask

    t1, t2 = BiohybridTask(random=np.random.RandomState(9)), BiohybridTask(random=np.random.RandomState(9))
    assert t1.rng.uniform() == t2.rng.uniform()


def test_load_seed_still_gives_the_same_episode_and_successive_resets_differ():
    a = _poses(lurebot_sim.load(seed=4))
    env = lurebot_sim.load(seed=4)
    b = _poses(env)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(_poses(env)[0], b[0])  # the next episode draws on, as before


@pytest.mark.parametrize("seed", [-1, 1.5, "3", True])
def test_a_bad_seed_is_named(seed):
    with pytest.raises(ValueError, match="seed"):
        lurebot_sim.load(seed=seed)
