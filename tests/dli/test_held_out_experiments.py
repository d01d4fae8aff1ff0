"""Training the DLI on recorded experiments: whole experiments held out for validation and test, named weights."""

from __future__ import annotations

import numpy as np
import pytest

from lurebot_sim.dli import SHIPPED_WEIGHTS, build_dataset, load_weights, weights_path
from lurebot_sim.dli.network import WINDOW
from lurebot_sim.fish import BurstCoastParams, simulate_fish_episodes
from lurebot_sim.trajectories import write_trajectories

NEED = WINDOW + 2  # samples per window: WINDOW + 1 inputs and the target's next position


def test_held_out_episodes_validate_whole_and_train_nothing():
    eps = simulate_fish_episodes(3, duration=30.0, seed=4)  # 250 samples each, no gap
    data = build_dataset(eps[:2], validation=eps[2:])
    per_focal = eps[0].n_samples - NEED + 1
    # Each agent of a pair is focal once: windows = 2 * (T - NEED + 1) per episode, all of them used.
    assert data.counts["windows_train"] == len(data.train) == 2 * 2 * per_focal
    assert data.counts["windows_val"] == len(data.val) == 2 * per_focal
    assert data.counts["windows_dropped_split"] == 0
    # The validation windows are the held-out episode's own: its first window's input is its first samples.
    x, _ = data.val.batch(np.array([0]))
    assert np.allclose(x[0, :, 0], eps[2].positions[1:WINDOW + 1, 0, 0] / 0.25, atol=1e-6)
    with pytest.raises(ValueError, match="no episode"):
        build_dataset(eps[:2], validation=[])


def test_shipped_weights_by_name():
    assert SHIPPED_WEIGHTS == ("dli_default", "dli_virtual")
    assert weights_path() == weights_path("default") == weights_path("dli_default")
    assert weights_path("dli_virtual").name == "dli_virtual.safetensors"
    assert str(weights_path("some/where.safetensors")) == "some/where.safetensors"
    virtual = load_weights("dli_virtual")
    assert virtual.provenance["source"] == "fish" and virtual.provenance["hours"] >= 10
    # Trained on the published burst-and-coast fish.
    assert BurstCoastParams.from_dict(virtual.provenance["fish_params"]) == BurstCoastParams.calovi2018()


def test_shipped_default_weights_come_from_recorded_pairs_with_experiments_held_out():
    prov = load_weights().provenance
    assert prov["source"] == "files"
    split = prov["experiments"]
    names = {k: {x["name"] for x in v} for k, v in split.items()}
    assert names["train"] and names["validation"] and names["test"]
    assert not (names["train"] & names["validation"] or names["train"] & names["test"]
                or names["validation"] & names["test"])
    assert all(x["preprocess"]["name"] for v in split.values() for x in v)
    if "test_score" in prov:  # written once train-dli's scoring on the test experiments has finished
        ts = prov["test_score"]
        assert 0 < ts["dli_sp"]["mean"] < 1 and 0 < ts["real_floor"]["mean"] < 1
    assert prov["command"].startswith("lurebot-sim train-dli --source")


@pytest.fixture(scope="module")
def experiments(tmp_path_factory):
    d = tmp_path_factory.mktemp("exps")
    for i, ep in enumerate(simulate_fish_episodes(4, duration=60.0, seed=8)):
        write_trajectories(d / f"x{i}.parquet", ep)
    return d


def test_train_dli_holds_out_named_experiments(experiments, tmp_path):
    from lurebot_sim import cli

    out = tmp_path / "w.safetensors"
    rc = cli.main(["train-dli", "--source", str(experiments), "--val-experiments", "x1", "--test-experiments", "x3",
                   "--epochs", "1", "--windows-per-epoch", "256", "--test-episodes", "1", "--test-minutes", "0.5",
                   "--out", str(out)])
    assert rc == 0
    prov = load_weights(out).provenance
    assert [x["name"] for x in prov["experiments"]["train"]] == ["x0", "x2"]
    assert [x["name"] for x in prov["experiments"]["validation"]] == ["x1"]
    assert [x["name"] for x in prov["experiments"]["test"]] == ["x3"]
    assert prov["validation"] == "whole held-out experiments"
    per_episode = 2 * (500 - NEED + 1)
    assert prov["dataset_counts"]["windows_train"] == 2 * per_episode
    assert prov["dataset_counts"]["windows_val"] == per_episode
    assert set(prov["test_score"]) >= {"dli_sp", "real_floor", "counts"}


def test_train_dli_refuses_unknown_or_overlapping_experiments(experiments, tmp_path, capsys):
    from lurebot_sim import cli

    out = str(tmp_path / "w.safetensors")
    assert cli.main(["train-dli", "--source", str(experiments), "--val-experiments", "x9", "--out", out]) == 2
    assert "x9" in capsys.readouterr().err
    assert cli.main(["train-dli", "--source", str(experiments), "--val-experiments", "x1",
                     "--test-experiments", "x1", "--out", out]) == 2
    assert "both validation and test" in capsys.readouterr().err
    assert cli.main(["train-dli", "--source", "fish", "--test-experiments", "x1", "--out", out]) == 2


def test_held_out_scores_print_every_model_beside_the_real_floor(experiments, tmp_path, capsys):
    import json

    from lurebot_sim.cli import main

    out = tmp_path / "h"
    assert main(["dli-heldout", str(experiments), "--test", "x3", "--weights", "dli_virtual", "--fish", "calovi2018",
                 "--episodes", "2", "--minutes", "0.5", "--n-boot", "20", "--out", str(out)]) == 0
    rows = json.loads((out / "heldout.json").read_text())
    assert set(rows) == {"real floor (other experiments)", "DLI-SP dli_virtual", "fish calovi2018",
                         "real split-half floor"}
    assert rows["real split-half floor"]["episodes"] == 4 and rows["real split-half floor"]["n_splits"] == 200
    assert all(0 <= r["mean"] <= 1 for r in rows.values())
    # The floor is H(x0+x1+x2, x3), computed here independently of the command.
    from lurebot_sim.analysis import compare
    from lurebot_sim.trajectories import read_trajectories

    eps = [read_trajectories(experiments / f"x{i}.parquet") for i in range(4)]
    assert rows["real floor (other experiments)"]["mean"] == pytest.approx(compare(eps[3:], eps[:3], n_boot=2).mean)
    assert main(["dli-heldout", str(experiments), "--test", "x7", "--out", str(tmp_path / "h7")]) == 2
    assert "x7" in capsys.readouterr().err
    # an unknown model is refused before the recordings are read or anything is simulated
    from lurebot_sim.dli import train_cli

    def not_read(*a, **k):
        raise AssertionError("the recordings were read before the models were checked")

    for flag, bad, words in (("--fish", "nosuch", ("--fish", "nosuch", "calovi2018")),
                             ("--weights", "nosuch", ("--weights", "nosuch"))):
        saved, train_cli.read_experiments = train_cli.read_experiments, not_read
        try:
            assert main(["dli-heldout", str(experiments), "--test", "x3", flag, bad, "--out", str(tmp_path / "h8")]) == 2
        finally:
            train_cli.read_experiments = saved
        err = capsys.readouterr().err
        assert all(w in err for w in words), err
