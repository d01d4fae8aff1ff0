"""The 2019 ring rig through the runner: the preset's arena, the lure behaviour among the fish, the refusals."""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from lurebot_sim.runner import load_experiment
from lurebot_sim.runner.config import ConfigError, validate

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"
DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "groups"


def test_the_three_files_validate_with_the_ring_and_five_fish():
    for name, kind in (("despotic", "despotic"), ("follower", "follower"),
                       ("feedback_initiative", "feedback_initiative")):
        exp = load_experiment(EXPERIMENTS / f"plos2019_{name}.toml")
        assert exp.arena == "ring_2019" and exp.lure.kind == kind and exp.condition.fish == 5


def test_a_despotic_episode_goes_clockwise_in_the_ring_among_its_fish():
    from lurebot_sim.runner.closed_loop import run_episodes

    exp = load_experiment(EXPERIMENTS / "plos2019_despotic.toml")
    exp = replace(exp, condition=replace(exp.condition, fish=2, duration=20.0))
    (ep,) = run_episodes(exp, [0], [11])
    assert ep.agents == ("lure", "robot", "fish0", "fish1")
    assert ep.walls.inner == pytest.approx(0.19) and ep.walls.outer == pytest.approx(0.29)
    p = ep.positions[int(5 / ep.dt):, 0]  # after the robot has reached the corridor's centre line
    r = np.hypot(p[:, 0], p[:, 1])
    assert np.all((r > 0.20) & (r < 0.28))
    turned = np.unwrap(np.arctan2(p[:, 1], p[:, 0]))
    omega = (turned[-1] - turned[0]) / (len(p) * ep.dt)
    assert omega == pytest.approx(-exp.lure.angular_speed, rel=0.15)
    fish = ep.positions[:, 2:]
    rf = np.hypot(fish[..., 0], fish[..., 1])
    assert np.all((rf > 0.185) & (rf < 0.295))
    assert ep.metadata["counts"]["policy_ring_decisions"] > 0


def _raw(**over):
    d = {"experiment": {"kind": "episodes", "name": "x", "seed": 1},
         "condition": {"name": "plos2019", "episodes": 1, "duration": 1.0, "fish": 5}}
    d.update(over)
    return d


def test_lure_tables_are_refused_where_they_do_not_belong():
    with pytest.raises(ConfigError, match=r"\[lure\]"):
        validate({"experiment": {"kind": "episodes", "name": "x"},
                  "condition": {"name": "dli_bp"}, "lure": {"kind": "follower"}})
    with pytest.raises(ConfigError, match="kind"):
        validate(_raw(lure={"kind": "leader"}))
    with pytest.raises(ConfigError, match="arena"):
        validate(_raw(twin={"preset": "plos2019", "arena": "square"}))


def test_without_a_preset_the_condition_keeps_the_shipped_tank():
    exp = validate(_raw())
    assert exp.arena is None and exp.lure.kind == "despotic"
    assert math.isclose(load_experiment(EXPERIMENTS / "plos2019_despotic.toml").lure.radius, exp.lure.radius)


def test_a_sweep_of_the_ring_condition_is_refused():
    with pytest.raises(ConfigError, match="ring behaviour"):
        validate({"experiment": {"kind": "sweep", "name": "x"}, "condition": {"name": "plos2019"},
                  "sweep": {"method": "grid", "parameters": {"pid.kp_v": [0.5, 1.0]}}})


def test_the_run_summary_of_a_ring_lure_counts_no_dli_draws(tmp_path, capsys):
    """The 2019 ring lures are not driven by the DLI: `run` reports their tracking and slips, not DLI draws."""
    from lurebot_sim.cli import main

    p = tmp_path / "ring.toml"
    p.write_text((EXPERIMENTS / "plos2019_despotic.toml").read_text()
                 + '[execution]\nworkers = 1\nprogress = false\n')
    assert main(["run", str(p), "--out", str(tmp_path / "o"), "--episodes", "1", "--duration", "3"]) == 0
    text = capsys.readouterr().out
    assert "lure tracking error" in text and "PID saturations" in text
    assert "DLI" not in text


@pytest.mark.skipif(not (DATA / "Follower_model").is_dir(), reason="../shared/data/groups (the 2019 trials) is absent")
@pytest.mark.parametrize("name, folder", [("follower", "Follower_model"),
                                          ("feedback_initiative", "Feedback-Initiative_model")])
def test_the_shipped_lure_runs_on_the_circle_its_real_lure_ran_on_in_the_fit_trials(name, folder):
    """The Follower's and the Feedback-Initiative's shipped goal circle and its wander are the path
    (`path_wander`, the tracking noise measured on the same trials) of their real lure in fit trials 1-4,
    not the Despotic's: the files' provenance, checked on the data."""
    from lurebot_sim.calibration.ring_lure import path_wander, real_lure, tracking_sigma

    real = real_lure(DATA / folder, trials=(1, 2, 3, 4))
    w = path_wander(real, tracking_sigma([s["positions"] for s in real]))
    lure, despotic = (load_experiment(EXPERIMENTS / f"plos2019_{n}.toml").lure for n in (name, "despotic"))
    for key in ("centre_x", "centre_y", "radius"):
        assert getattr(lure, key) == pytest.approx(w[key], abs=5e-4), key
    assert lure.radius_sd == pytest.approx(w["radius_sd"], rel=0.05)
    assert lure.radius_tau == pytest.approx(w["radius_tau"], abs=0.2)
    assert lure.radius_order == 2 and lure.radius_sd > 3 * despotic.radius_sd
