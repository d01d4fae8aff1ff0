"""Twin calibration: the objective's zero is the Paper, the unknowns' ranges are admissible, presets load by name."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lurebot_sim.calibration import twin as ct
from lurebot_sim.physics.twin_presets import PresetError, load_preset, preset_names
from lurebot_sim.runner.config import ConfigError, load_experiment, validate

REPO = Path(__file__).resolve().parents[2]


def test_the_papers_own_numbers_score_zero_and_each_tolerance_scores_one():
    target = ct.paper_target()
    assert target.ratios["d"] == pytest.approx(9.96 / 7.43) and target.ratios["V"] == pytest.approx(0.7776, abs=1e-4)
    assert ct.objective(target.ratios, target.h, target) == 0.0
    # A ratio exactly 10 % off, or an H exactly 0.05 off, is one unit: the edge of "within tolerance".
    for key in ct.RATIO_KEYS:
        r = dict(target.ratios, **{key: target.ratios[key] * 1.10})
        assert ct.objective(r, target.h, target) == pytest.approx(1.0)
    for key in ct.H_KEYS:
        h = dict(target.h, **{key: target.h[key] - 0.05})
        assert ct.objective(target.ratios, h, target) == pytest.approx(1.0)
    assert ct.objective(dict(target.ratios, d=2.10), target.h, target) > 10  # the d ratio measured before


def test_scoring_histograms_against_themselves():
    """The twin's statistics scored against themselves: ratios 1 and H 0 (the logs target's zero)."""
    rng = np.random.default_rng(0)
    hist = {k: rng.integers(1, 50, 30).astype(float) for k in ct.H_KEYS}
    means = {k: float(rng.uniform(0.1, 2)) for k in ct.H_KEYS}
    st = ct.Stats(hist, means, 4, 1200.0)
    target = ct.Target("logs", {k: 1.0 for k in ct.RATIO_KEYS}, {k: 0.0 for k in ct.H_KEYS}, hist=hist, means=means)
    s = ct.score(st, st, target)
    assert s["objective"] == pytest.approx(0.0, abs=1e-10) and all(s["within"].values())


def test_the_calibrations_dli_tables_are_the_shipped_experiments():
    bp = load_experiment(REPO / "experiments" / "dli_bp.toml")
    sp = load_experiment(REPO / "experiments" / "dli_sp.toml")
    mine = ct.base_experiment(60.0, 2, 1)
    for key, value in ct.DLI_BP["dli"].items():
        assert bp.tables["dli"][key] == value == mine.tables["dli"][key], key
    assert bp.tables["pid"] == mine.tables["pid"] == ct.DLI_BP["pid"] and bp.pid == mine.pid
    assert bp.physics == mine.physics == {}
    for key, value in ct.DLI_SP.items():
        assert sp.tables["dli"][key] == value, key


def test_every_unknown_range_is_admissible_and_holds_the_current_twin():
    from lurebot_sim.physics import PARAMETERS
    from lurebot_sim.physics.firmware import FirmwareConfig
    from lurebot_sim.physics.link import LinkConfig
    from lurebot_sim.tables import bounds

    FIRMWARE, LINK = bounds(FirmwareConfig), bounds(LinkConfig)

    defaults = ct.unknown_defaults()
    for u in ct.UNKNOWNS:
        assert u.lo < u.hi and u.reason
        assert u.lo <= defaults[u.name] <= u.hi, u.name
        bounds = {"physics": {**PARAMETERS, **FIRMWARE}, "link": LINK}[u.table]
        assert u.name in bounds, u.name
    # Every corner value passes the experiment file's own checks.
    for pick in (lambda u: u.lo, lambda u: u.hi):
        vals = {u.name: (int(pick(u)) if u.integer else pick(u)) for u in ct.UNKNOWNS}
        ct.base_experiment(10.0, 2, 1).with_overrides(ct.overrides(vals))


def test_the_stiffest_magnet_of_the_ranges_is_accepted_by_the_physics():
    import lurebot_sim

    by = {u.name: u for u in ct.UNKNOWNS}
    env = lurebot_sim.load(seed=0, magnet_moment_robot=by["magnet_moment_robot"].hi, magnet_gap=by["magnet_gap"].lo,
                           time_limit=1.0)
    env.reset()
    for _ in range(5):
        env.step([0.1, 0.1])
    assert np.isfinite(env.physics.lure_pose()).all()


def test_presets_load_by_name_and_bad_ones_are_named(tmp_path):
    names = preset_names()
    for name in names:
        p = load_preset(name)
        assert set(p["physics"]) | set(p["link"]), name
        exp = validate({"experiment": {"kind": "episodes"}, "condition": {"name": "dli_bp"},
                        "twin": {"preset": name}, "physics": {"robot_mass": 0.07}})
        assert exp.physics["robot_mass"] == 0.07  # the file's own value wins
        for k, v in p["physics"].items():
            if k != "robot_mass":
                assert exp.physics[k] == v
        assert exp.tables.get("link", {}) == p["link"]
    with pytest.raises(ConfigError, match=r"\[twin\] preset: unknown twin preset 'nope'"):
        validate({"experiment": {"kind": "episodes"}, "condition": {"name": "dli_bp"}, "twin": {"preset": "nope"}})
    bad = tmp_path / "bad.toml"
    bad.write_text("[physics]\nmagnet_gap = -1.0\n")
    with pytest.raises(PresetError, match=r"bad.toml: \[physics\] magnet_gap"):
        load_preset(str(bad))
    bad.write_text("[link]\npose_latency = 0.5\n")
    with pytest.raises(PresetError, match=r"\[link\] pose_latency"):
        load_preset(str(bad))
    bad.write_text("[extra]\nx = 1\n")
    with pytest.raises(PresetError, match="unknown table"):
        load_preset(str(bad))


def test_the_command_refuses_bad_arguments(capsys, tmp_path):
    from lurebot_sim.cli import main

    assert main(["calibrate-twin", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "--episodes" in err and "must be >= 2" in err
    assert main(["calibrate-twin", "--holdout-seed", "101", "--fit-seed", "101"]) == 2
    assert "--holdout-seed must differ" in capsys.readouterr().err
    assert main(["calibrate-twin", "--duration", "-3"]) == 2
    err = capsys.readouterr().err
    assert "--duration" in err and "must be positive" in err
    for rig in (["--rig", "plos2019", "--target", "groups"], []):  # a preset's name is checked before any work
        for name in ("../../etc/x", "a b", ""):
            assert main(["calibrate-twin", *rig, "--write-preset", name, "--out", str(tmp_path / "t")]) == 2
            err = capsys.readouterr().err
            assert "--write-preset" in err and "letters, digits" in err, err
            assert not (tmp_path / "t").exists()


def test_recorded_logs_become_a_target_of_their_own_statistics(tmp_path):
    """``--target PATH``: the recordings' pooled histograms and means are the target; scored against themselves, 0."""
    from lurebot_sim.fish import simulate_fish
    from lurebot_sim.trajectories.episode_file import write_trajectories

    eps = [simulate_fish(n_fish=2, duration=60.0, dt=0.12, seed=s) for s in (1, 2)]
    for i, ep in enumerate(eps):
        write_trajectories(tmp_path / f"rec_{i}.parquet", ep)
    target, st = ct.logs_target([str(tmp_path)])
    assert target.kind == "logs" and st.episodes == 2 and "2 recorded" in target.source
    direct, _ = ct.stats_of(eps)
    for k in ct.H_KEYS:
        np.testing.assert_array_equal(st.hist[k], direct.hist[k])
        assert st.means[k] == pytest.approx(direct.means[k])
    s = ct.score(st, st, target)
    assert s["objective"] == pytest.approx(0.0, abs=1e-10)
    with pytest.raises(FileNotFoundError, match="no such file"):
        ct.logs_target([str(tmp_path / "missing")])


def test_controller_settings_of_the_fitted_dli_bp_are_parsed_checked_and_reach_the_episodes(capsys):
    from lurebot_sim.cli import main
    from lurebot_sim.calibration.twin import base_experiment, parse_settings

    fixed = parse_settings(["pid.derivative_kick=true", "dli.frames_per_call=4"])
    assert fixed == {"pid.derivative_kick": True, "dli.frames_per_call": 4}
    exp = base_experiment(1.0, 2, 0).with_overrides(fixed)
    assert exp.pid.derivative_kick is True and exp.behaviour.frames_per_call == 4
    for bad, word in (("physics.magnet_gap=0.02", "physics.magnet_gap"), ("pid.kp_v", "pid.kp_v"),
                      ("pid.derivative_kick=yes", "'yes'"), ("pid.nonsense=1", "nonsense"),
                      ("dli.var_coef=7", "var_coef")):
        assert main(["calibrate-twin", "--set", bad, "--trials", "1"]) == 2
        assert word in capsys.readouterr().err


def test_diagnose_applies_the_set_settings_to_every_row(tmp_path, monkeypatch):
    import json

    from lurebot_sim.cli import main
    from lurebot_sim.calibration import twin as ct

    seen = []

    def stats(episodes):
        return ct.Stats({k: np.ones(4) for k in ct.H_KEYS}, {k: 1.0 for k in ct.H_KEYS}, episodes, 10.0)

    def fake_run(exp, episodes, network):  # records what each row would run; no simulation
        seen.append((exp.pid.gains.kp_v, exp.pid.derivative_kick))
        return stats(episodes), None, [], []

    monkeypatch.setattr(ct, "_run_dli_bp", fake_run)
    monkeypatch.setattr(ct, "dli_sp_reference", lambda out, **kw: (stats(2), None))
    assert main(["calibrate-twin", "--diagnose", "paper2024", "--set", "pid.kp_v=0.5", "--episodes", "2",
                 "--duration", "5", "--out", str(tmp_path)]) == 0
    assert len(seen) == 1 + len(ct.DIAGNOSTICS)
    assert all(kp == 0.5 for kp, _ in seen)                       # --set reaches every row
    assert [kick for _, kick in seen].count(True) == 1            # the diagnostic's own setting still applies
    report = json.loads((tmp_path / "diagnostics_paper2024.json").read_text())
    assert report["_fixed"] == {"pid.kp_v": 0.5}


def test_a_preset_file_that_is_not_toml_text_is_refused_naming_it(tmp_path):
    """A twin preset given by path, and the 2019 rig's experiment file in a folder of the user's, are read by
    ``tables.read_toml``: a file of other bytes is refused naming it (it was a bare UnicodeDecodeError)."""
    from lurebot_sim.calibration.ring_lure import experiment

    bad = tmp_path / "plos2019_follower.toml"
    bad.write_bytes(b"[physics]\n\xff\xfe")
    with pytest.raises(PresetError, match=r"plos2019_follower\.toml: not a text \(UTF-8\) TOML file: byte 10"):
        load_preset(str(bad))
    with pytest.raises(ValueError, match=r"plos2019_follower\.toml: not a text \(UTF-8\) TOML file"):
        experiment("follower", episodes=2, duration=10.0, seed=1, fish=5, folder=tmp_path)
