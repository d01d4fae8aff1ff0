"""Calibration of the virtual fish: it recovers parameters it generated the data with, and keeps its bookkeeping right."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from lurebot_sim.fish import BurstCoastParams
from lurebot_sim.calibration import fish as cal
from lurebot_sim.calibration.fish_cli import dumps_toml

TRUTH = {"v_scale": 28.0, "gamma_wall": 0.12}


@pytest.fixture(scope="module")
def target():
    # Two hours of pairs generated with known values, far from the published ones (v_scale 40, gamma_wall 0.23).
    return cal.histograms(cal.simulate(BurstCoastParams.calovi2018(**TRUTH), hours=2.0, seed=99))


def test_fit_recovers_the_parameters_of_virtual_data(target):
    res = cal.fit(target, list(TRUTH), n_trials=24, sim_hours=0.5, seed=1)
    start = BurstCoastParams.calovi2018()
    for name, true in TRUTH.items():
        got = res.fitted[name]
        # Within 25 % of the truth, and at most half as far (in log) as the starting point was.
        assert abs(got / true - 1) < 0.25, (name, got, true)
        assert abs(math.log(got / true)) < 0.5 * abs(math.log(getattr(start, name) / true)), (name, got)
    # The fit scores better than the start it was given (its first trial).
    start_score = cal.distances(cal.histograms(cal.simulate(start, 0.5, seed=1)), target)["mean"]
    assert res.score < start_score
    assert res.n_trials == 24 and len(res.history) == 24
    assert all(a >= b for a, b in zip(res.history, res.history[1:]))  # best-so-far never rises


def test_the_objective_is_lowest_near_the_truth(target):
    # Brute force along one axis: H of the mean against the data is smallest at the generating value.
    grid = [18.0, 28.0, 40.0]
    scores = [cal.distances(cal.histograms(cal.simulate(BurstCoastParams.calovi2018(gamma_wall=0.12, v_scale=v),
                                                        0.5, seed=3)), target)["V"] for v in grid]
    assert int(np.argmin(scores)) == 1, scores


def test_an_interrupted_study_continues_from_its_trials(tmp_path, target):
    store = tmp_path / "s.journal"
    first = cal.fit(target, ["v_scale"], n_trials=3, sim_hours=0.1, seed=0, storage=store, study_name="x")
    again = cal.fit(target, ["v_scale"], n_trials=5, sim_hours=0.1, seed=0, storage=store, study_name="x")
    assert again.n_trials == 5
    assert again.history[:3] == first.history  # the first three trials were kept, not rerun
    with pytest.raises(ValueError, match="other settings"):
        cal.fit(target, ["v_scale"], n_trials=5, sim_hours=0.2, seed=0, storage=store, study_name="x")
    # Other data (the same experiments preprocessed differently, say) is refused too.
    other = {k: v + 1.0 for k, v in target.items()}
    with pytest.raises(ValueError, match="other settings"):
        cal.fit(other, ["v_scale"], n_trials=5, sim_hours=0.1, seed=0, storage=store, study_name="x")


def test_names_and_folds_are_checked():
    with pytest.raises(ValueError, match="gamma_walls"):
        cal.check_names(["gamma_walls"])
    with pytest.raises(ValueError, match="twice"):
        cal.check_names(["tau0", "tau0"])
    assert cal.make_folds(list("abc")) == [["a"], ["b"], ["c"]]
    folds = cal.make_folds(list("abcdefg"), 3)
    assert sorted(sum(folds, [])) == list("abcdefg") and len(folds) == 3
    with pytest.raises(ValueError, match="folds"):
        cal.make_folds(list("ab"), 3)
    with pytest.raises(ValueError, match="at least 2"):
        cal.make_folds(["a"])


def test_every_range_holds_its_published_value_and_gives_valid_params():
    pub = BurstCoastParams.calovi2018()
    for name, (lo, hi, _) in cal.FIT_RANGES.items():
        assert lo <= getattr(pub, name) <= hi, name
        BurstCoastParams.calovi2018(**{name: lo})
        BurstCoastParams.calovi2018(**{name: hi})


def test_fold_scores_keep_test_experiments_out_of_training():
    truth = BurstCoastParams.calovi2018(**TRUTH)
    exps = [cal.Experiment(f"e{i}", cal.simulate(truth, 0.25, seed=10 + i)) for i in range(3)]
    res = cal.fit(cal.histograms(exps[1].episodes + exps[2].episodes), ["v_scale"], n_trials=2, sim_hours=0.1)
    fold = cal.score_fold(exps, ["e0"], res, eval_hours=0.25, eval_seed=5)
    assert fold.test == ["e0"] and fold.train == ["e1", "e2"]
    # The real-vs-real floor of this split is H(e1+e2, e0), computed independently here.
    direct = cal.distances(cal.histograms(exps[1].episodes + exps[2].episodes), cal.histograms(exps[0].episodes))
    assert fold.h_real == pytest.approx(direct)


def test_toml_writer_round_trips():
    doc = {"fish": {"a": 1.5, "b": 2, "name": 'x "y"'},
           "calibration": {"fitted": ["a", "b"], "nan": float("nan"), "ranges": {"a": [0.1, 2.0, True]},
                           "fold": [{"test": ["e0"], "h": {"mean": 0.1}}, {"test": ["e1"], "h": {"mean": 0.2}}]}}
    back = tomllib.loads(dumps_toml(doc, comment="two\nlines"))
    assert back["fish"] == doc["fish"]
    assert back["calibration"]["ranges"] == {"a": [0.1, 2.0, True]}
    assert [f["h"]["mean"] for f in back["calibration"]["fold"]] == [0.1, 0.2]
    assert math.isnan(back["calibration"]["nan"])


def test_calibrate_fish_command_on_virtual_experiments(tmp_path, capsys):
    from lurebot_sim.cli import main
    from lurebot_sim.trajectories import write_trajectories

    data = tmp_path / "data"
    data.mkdir()
    for i, ep in enumerate(cal.simulate(BurstCoastParams.calovi2018(**TRUTH), 0.5, seed=21, episode_minutes=10)):
        write_trajectories(data / f"exp{i}.parquet", ep)
    out = tmp_path / "p.toml"
    argv = ["calibrate-fish", str(data), "--out", str(out), "--fit", "v_scale", "--trials", "3",
            "--sim-hours", "0.1", "--eval-hours", "0.1", "--folds", "3"]
    assert main(argv) == 0
    doc = tomllib.loads(out.read_text())
    p = BurstCoastParams.from_toml(out)
    assert p.v_scale == doc["fish"]["v_scale"]
    assert cal.FIT_RANGES["v_scale"][0] <= p.v_scale <= cal.FIT_RANGES["v_scale"][1]
    assert p.gamma_wall == BurstCoastParams.calovi2018().gamma_wall  # not fitted: the base value
    folds = doc["cross_validation"]["fold"]
    assert len(folds) == 3
    for f in folds:
        assert not set(f["test"]) & set(f["train"]) and sorted(f["test"] + f["train"]) == ["exp0", "exp1", "exp2"]
    assert set(doc["cross_validation"]["spread"]) == {"v_scale"}
    # Run again: every study is complete, nothing is refitted, the same values come out.
    assert main(argv) == 0
    assert BurstCoastParams.from_toml(out) == p
    assert main(["calibrate-fish", str(data), "--out", str(tmp_path / "q.toml"), "--fit", "nonsense"]) == 2
    assert "nonsense" in capsys.readouterr().err


def test_scaling_rows_fit_the_first_k_fields(target):
    rows = cal.scaling(target, (1, 2), n_trials=3, sim_hours=0.1, names=["v_scale", "gamma_wall"])
    assert [r["k"] for r in rows] == [1, 2] and rows[1]["fields"] == ["v_scale", "gamma_wall"]
    for r in rows:
        assert r["seconds"] > 0 and 0 < r["objective_share"] <= 1
        assert r["best"] <= r["best_at_half"] <= r["best_at_quarter"]


def test_the_cmaes_sampler_improves_on_its_start_and_is_part_of_the_study_settings(tmp_path, target):
    pytest.importorskip("cmaes")
    store = tmp_path / "c.journal"
    res = cal.fit(target, list(TRUTH), n_trials=16, sim_hours=0.25, seed=2, storage=store, study_name="c",
                  sampler="cmaes")
    start_score = cal.distances(cal.histograms(cal.simulate(BurstCoastParams.calovi2018(), 0.25, seed=2)),
                                target)["mean"]
    assert res.history[0] == pytest.approx(start_score)  # the first trial is the published start
    assert res.score < start_score
    # Both fields moved towards the truth from the published values (v_scale 40 -> 28, gamma_wall 0.23 -> 0.12).
    assert res.fitted["v_scale"] < 40.0 and res.fitted["gamma_wall"] < 0.23, res.fitted
    with pytest.raises(ValueError, match="other settings"):
        cal.fit(target, list(TRUTH), n_trials=17, sim_hours=0.25, seed=2, storage=store, study_name="c")
    with pytest.raises(ValueError, match="sampler"):
        cal.fit(target, list(TRUTH), n_trials=2, sampler="grid")


def test_a_start_file_starts_each_fold_from_the_fit_of_its_own_test_group(tmp_path, target):
    from lurebot_sim.calibration.fish_cli import start_values

    fish = {**dict(BurstCoastParams.calovi2018().__dict__), "gamma_ali": 0.2}
    doc = {"fish": fish, "cross_validation": {"fold": [
        {"train": ["b", "c"], "test": ["a"], "fitted": {"gamma_att": 0.11}},
        {"train": ["a", "c"], "test": ["b"], "fitted": {"gamma_att": 0.22}}]}}
    path = tmp_path / "start.toml"
    path.write_text(dumps_toml(doc))
    # Folds listed in another order than the file's: each is matched by its test group, not its position.
    s = start_values(path, [["b"], ["a"]])
    assert s["fold0-test-b"].gamma_att == 0.22 and s["fold1-test-a"].gamma_att == 0.11
    assert s["fold0-test-b"].gamma_ali == 0.2  # the other fields from the file's [fish] table
    assert s["all"] == BurstCoastParams.from_toml(path)
    with pytest.raises(ValueError, match=r"\['c'\]"):
        start_values(path, [["c"], ["a", "b"]])
    # The first trial of a fit is its start, and a CMA-ES step outside (0, 1] or with TPE is refused.
    pytest.importorskip("cmaes")
    res = cal.fit(target, ["gamma_att"], n_trials=2, sim_hours=0.1, seed=1, base=s["fold0-test-b"],
                  sampler="cmaes", step=0.05)
    assert res.history[0] == pytest.approx(cal.distances(cal.histograms(cal.simulate(s["fold0-test-b"], 0.1, 1)),
                                                         target)["mean"])
    for bad in (0.0, 1.5):
        with pytest.raises(ValueError, match="step"):
            cal.fit(target, ["gamma_att"], n_trials=1, sampler="cmaes", step=bad)
    with pytest.raises(ValueError, match="step"):
        cal.fit(target, ["gamma_att"], n_trials=1, sampler="tpe", step=0.1)
