"""A condition is one registration: a toy condition runs through validate, the driver and the files like the built-ins."""

from __future__ import annotations

import numpy as np
import pytest

from lurebot_sim.runner import CONDITIONS, Condition, ConfigError, run_condition, run_episodes, validate
from lurebot_sim.runner.executors import SerialExecutor
from lurebot_sim.runner.seeds import episode_seed
from lurebot_sim.trajectories import Trajectories, read_trajectories, write_trajectories


def run_still_pairs(exp, block):
    """Two agents standing where their seed puts them, for the episode's duration at 1 s steps."""
    out = []
    for j, seed in enumerate(block.seeds):
        rng = np.random.default_rng(seed)
        n = int(exp.condition.duration)
        pos = np.repeat(rng.uniform(-0.1, 0.1, size=(1, 2, 2)), n, axis=0)
        ep = Trajectories(positions=pos, dt=1.0, agents=("a", "b"), metadata=dict(block.metadata[j]))
        if block.paths[j] is not None:
            write_trajectories(block.paths[j], ep)
        out.append(ep)
    return out


@pytest.fixture
def toy():
    cond = CONDITIONS.add(Condition("still_pairs", "9 still pairs", run_still_pairs,
                                    block_size=lambda exp: 2, cpu_cost=0.001, dli=False))
    yield cond
    CONDITIONS.remove("still_pairs")


def _exp(episodes=3):
    return validate({"experiment": {"kind": "episodes", "seed": 4},
                     "condition": {"name": "still_pairs", "episodes": episodes, "duration": 5.0},
                     "execution": {"workers": 1, "progress": False}})


def test_an_unregistered_condition_is_refused_by_name():
    with pytest.raises(ConfigError, match=r"\[condition\] name: must be a registered condition.*'dli_bp'"):
        validate({"experiment": {"kind": "episodes"}, "condition": {"name": "still_pairs"}})


def test_a_toy_condition_runs_with_one_registration(toy, tmp_path):
    exp = _exp()
    paths = run_condition(exp, tmp_path, executor=SerialExecutor(), log=lambda *a: None)
    eps = [read_trajectories(p) for p in paths]
    assert [p.name for p in paths] == [f"still_pairs_{i:04d}.parquet" for i in range(3)]
    for i, ep in enumerate(eps):
        # its seed is the episode's, whatever block it ran in; its record says which condition it is
        expect = np.random.default_rng(episode_seed(exp.seed, i)).uniform(-0.1, 0.1, size=(2, 2))
        np.testing.assert_array_equal(ep.positions[0], expect)
        assert ep.n_samples == 5
        assert ep.metadata["condition"] == "still_pairs" and ep.metadata["condition_label"] == "9 still pairs"
        assert ep.metadata["episode"] == i
    # the in-process driver (the sweeps') gives the same episodes, in blocks of two
    again = run_episodes(exp)
    for a, b in zip(eps, again):
        np.testing.assert_array_equal(a.positions, b.positions)


def test_the_registry_refuses_a_second_condition_of_the_same_name(toy):
    with pytest.raises(ValueError, match="registered already"):
        CONDITIONS.add(Condition("still_pairs", "again", run_still_pairs))
    assert CONDITIONS.ladder() == ("fish_pairs", "dli_sp", "dli_ideal", "dli_bp", "dli_bp_tracked", "dli_bp_modelled")
    assert CONDITIONS.ladder(groups=True) == ("fish_groups", "dli_ideal_groups", "dli_bp_groups")
    assert CONDITIONS.twin() == ("dli_bp", "plos2019", "dli_bp_groups", "dli_bp_tracked", "dli_bp_modelled")


def test_a_condition_without_a_rung_is_not_a_rung_of_the_gap_ladder(toy):
    with pytest.raises(ConfigError, match=r"\[gap\] conditions: not rung\(s\) of the ladder: \['still_pairs'\]"):
        validate({"experiment": {"kind": "gap"}, "gap": {"conditions": ["fish_pairs", "still_pairs"]}})
