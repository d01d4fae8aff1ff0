"""calibrate-fish on group trials: each trial one experiment, simulated groups of the recordings' size in their ring,
compared on the pair and the group observables."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from lurebot_sim.fish import BurstCoastParams
from lurebot_sim.fish import targets
from lurebot_sim.trajectories.groups import GROUP_PREPROCESS

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "groups" / "fish_only"
GROUP_OBS = targets.Observation(15.0, dataclasses.asdict(GROUP_PREPROCESS), group_size=6, ring=(0.29, 0.19))


def test_a_group_observation_simulates_groups_of_its_size_in_its_ring():
    eps = targets.simulate(BurstCoastParams.calovi2018(neighbour_selection="influential"), hours=0.02, seed=1,
                           episode_minutes=1.2, observation=GROUP_OBS)
    assert {e.n_agents for e in eps} == {6}
    pos = np.concatenate([e.positions.reshape(-1, 2) for e in eps])
    r = np.hypot(*pos[np.isfinite(pos).all(axis=1)].T)
    assert r.min() >= 0.19 - 1e-9 and r.max() <= 0.29 + 1e-9
    assert {(e.walls.outer, e.walls.inner) for e in eps} == {(0.29, 0.19)}
    h = targets.histograms(eps)
    assert {"cohesion", "polarisation", "milling", "d_nn", "V", "d"} <= set(h)
    # pairs keep the six pair observables
    pairs = targets.simulate(BurstCoastParams.calovi2018(), hours=0.02, seed=1, episode_minutes=1.2)
    assert list(targets.histograms(pairs)) == ["V", "r_w", "theta_w", "d", "phi", "psi"]
    with pytest.raises(ValueError, match="different observables"):
        targets.distances(h, targets.histograms(pairs))


def test_bad_group_observations_are_refused_by_name():
    with pytest.raises(ValueError, match="group_size"):
        targets.Observation(group_size=1)
    with pytest.raises(ValueError, match="ring"):
        targets.Observation(ring=(0.25, 0.0))


@pytest.mark.skipif(not DATA.is_dir(), reason=f"the 2019 group trials are not at {DATA}")
def test_the_fish_only_trials_are_eight_experiments_of_six_fish_in_the_ring():
    xs = targets.load_experiments([DATA])
    assert [x.name for x in xs] == [f"{i}_fish_only" for i in range(1, 9)]
    obs = targets.Observation.of_experiments(xs)
    assert (obs.group_size, obs.ring, obs.fps) == (6, (0.29, 0.19), 15.0)
    assert all(0.45 < x.hours < 0.6 for x in xs)   # about 31 min each at 15 frames/s


@pytest.mark.skipif(not DATA.is_dir(), reason=f"the 2019 group trials are not at {DATA}")
def test_the_shipped_group_fish_is_nearer_the_real_groups_than_the_published_fish():
    """The shipped ``zebrafish_groups`` preset against the 8 real trials (0.5 h of simulated groups, observed as the
    trials were): nearer than the published pair coefficients in the same ring with either neighbour rule, on the
    mean, the nearest-neighbour distance and the distance to the wall (the body margin's)."""
    xs = targets.load_experiments([DATA])
    obs = targets.Observation.of_experiments(xs)
    real = targets.histograms([e for x in xs for e in x.episodes])

    def scored(params):
        return targets.distances(real, targets.histograms(targets.simulate(params, hours=0.5, seed=3,
                                                                           observation=obs)))

    shipped = scored(BurstCoastParams.preset("zebrafish_groups"))
    for rule in ("nearest", "influential"):
        published = scored(BurstCoastParams.calovi2018(neighbour_selection=rule))
        assert shipped["mean"] < published["mean"] - 0.02, (rule, shipped["mean"], published["mean"])
        assert shipped["nnd"] < published["nnd"] and shipped["r_w"] < published["r_w"], (rule, shipped, published)


def test_the_margin_script_refuses_a_preset_that_is_not_toml_text_naming_it(tmp_path, capsys):
    """``experiments/group_fish_margin.py`` reads its preset with ``tables.read_toml``: a file of other bytes, or a
    missing one, is refused with exit 2 naming it (other bytes were a bare UnicodeDecodeError)."""
    import importlib.util

    script = Path(__file__).resolve().parents[2] / "experiments" / "group_fish_margin.py"
    spec = importlib.util.spec_from_file_location("group_fish_margin", script)
    margin = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(margin)
    bad = tmp_path / "preset.toml"
    bad.write_bytes(b"[fish]\n\xff")
    assert margin.main([str(bad), "--data", str(tmp_path)]) == 2
    assert "preset.toml: not a text (UTF-8) TOML file: byte 7" in capsys.readouterr().err
    assert margin.main([str(tmp_path / "none.toml"), "--data", str(tmp_path)]) == 2
    assert "none.toml: no such file" in capsys.readouterr().err
