"""A short end-to-end run of each condition through the runner, checked against invariants that do not come from
the runner itself: positions in the tank, the roles of docs/facts.md, "Conditions", the lure-goal error recomputed from the
recorded positions and goals, slip flags that add up to the twin's own slip counter, same seed -> same episode."""

from __future__ import annotations

import numpy as np
import pytest

from lurebot_sim.runner.config import validate
from lurebot_sim.runner.episodes import episode_seeds, run_condition, run_episode
from lurebot_sim.trajectories import read_trajectories

R = 0.25


def _exp(condition, episodes=2, duration=6.0, **tables):
    raw = {"experiment": {"kind": "episodes", "name": f"t_{condition}", "seed": 11},
           "condition": {"name": condition, "episodes": episodes, "duration": duration},
           "execution": {"workers": 1, "progress": False}}
    raw.update(tables)
    return validate(raw)


def _dli_tables():
    from lurebot_sim.dli.model import default_weights_path

    # The weights ship with the package: missing weights are a broken install, not a reason to skip.
    assert default_weights_path().is_file(), f"the shipped DLI weights are missing: {default_weights_path()}"
    return {"dli": {"var_coef": 1.0}}


def _check_common(ep, n_samples, dt):
    assert ep.n_samples == n_samples
    assert ep.dt == pytest.approx(dt)
    # everything in the water stays in the tank; the robot runs on the plate beneath it
    inside = [i for i, a in enumerate(ep.agents) if ep.roles.get(a) != "robot"]
    r = np.hypot(ep.positions[:, inside, 0], ep.positions[:, inside, 1])
    assert np.all(r[np.isfinite(r)] <= R + 1e-9)
    assert "counts" in ep.metadata and ep.metadata["condition"]


def test_seeds_are_distinct_and_stable():
    s = episode_seeds(3, 100)
    assert len(set(s)) == 100
    assert episode_seeds(3, 5, offset=95) == s[95:]
    assert episode_seeds(4, 5) != s[:5]


def test_fish_pairs(tmp_path):
    exp = _exp("fish_pairs", episodes=3, duration=12.0)
    paths = run_condition(exp, tmp_path, log=lambda *a: None)
    eps = [read_trajectories(p) for p in paths]
    for i, ep in enumerate(eps):
        _check_common(ep, 100, 0.12)
        assert set(ep.roles.values()) == {"fish"} and ep.n_agents == 2
        assert ep.metadata["episode"] == i and ep.metadata["config"]["tables"]["condition"]["name"] == "fish_pairs"
    assert not np.allclose(eps[0].positions, eps[1].positions)
    # a rerun finds the files and runs nothing; a fresh run of one episode reproduces it bit for bit
    mtime = paths[0].stat().st_mtime_ns
    run_condition(exp, tmp_path, log=lambda *a: None)
    assert paths[0].stat().st_mtime_ns == mtime
    again = run_episode(exp, 1, episode_seeds(exp.seed, 1, offset=1)[0])
    np.testing.assert_array_equal(again.positions, eps[1].positions)


@pytest.mark.parametrize("condition, roles", [("dli_sp", {"dli"}), ("dli_ideal", {"dli", "fish"})])
def test_dli_conditions(tmp_path, condition, roles):
    exp = _exp(condition, episodes=3, duration=6.0, **_dli_tables())
    exp = exp.with_overrides({"dli.batch": 2})
    paths = run_condition(exp, tmp_path, log=lambda *a: None)
    eps = [read_trajectories(p) for p in paths]
    for ep in eps:
        _check_common(ep, 50, 0.12)
        assert set(ep.roles.values()) == roles
        assert np.all(np.isfinite(ep.positions))
        assert "dli_rejected_draws" in ep.metadata["counts"]
    # the batch split is fixed by the episode index: episode 2 (block 1) alone gives the same numbers
    solo = tmp_path / "solo"
    run_condition(exp, solo, log=lambda *a: None)
    np.testing.assert_array_equal(read_trajectories(solo / paths[2].name).positions, eps[2].positions)


def _closed_loop_checks(ep, n_steps):
    _check_common(ep, n_steps, 1 / 30)
    assert ep.roles == {"lure": "lure", "robot": "robot", "fish": "fish"}
    lure = ep.positions[:, ep.agent_index("lure")]
    goal = ep.extra["goal"]
    have = np.isfinite(goal[:, 0])
    assert have.mean() > 0.5, "the DLI sends goals after its 0.6 s of history"
    recomputed = np.hypot(*(lure[have] - goal[have]).T)
    np.testing.assert_allclose(ep.extra["lure_goal_error"][have], recomputed, rtol=1e-9, atol=1e-12)
    assert np.all(np.isnan(ep.extra["lure_goal_error"][~have]))
    # the coupled flag is the twin's criterion applied to the recorded offset: inside the capture radius
    rc = ep.metadata["capture_radius_m"]
    coupled = ep.extra["coupled"] == 1.0
    dist = ep.extra["lure_robot_distance"]
    np.testing.assert_allclose(dist, np.hypot(*ep.extra["lure_robot_offset"].T))
    assert np.all(dist[coupled] < rc) and np.all(dist[~coupled] >= rc)
    counts = ep.metadata["counts"]
    assert int(ep.extra["slipped"].sum()) == counts["slips"]
    assert int(ep.extra["recaptured"].sum()) == counts["recaptures"]
    assert set(np.unique(ep.extra["coupled"])) <= {0.0, 1.0}
    for key in ("policy_pid_v_saturated_high", "policy_dli_rejected_draws", "firmware_ticks", "fish_kicks"):
        assert key in counts, key
    assert counts["steps"] == n_steps
    assert ep.metadata["always_current_pos"] is False


def test_dli_bp(tmp_path):
    exp = _exp("dli_bp", episodes=1, duration=6.0, **_dli_tables())
    seed = episode_seeds(exp.seed, 1)[0]
    ep = run_episode(exp, 0, seed, path=tmp_path / "a.parquet")
    _closed_loop_checks(ep, 180)
    # streamed to disk in chunks of 2 s, read back: the same episode as one kept in memory
    small = exp.with_overrides({"condition.chunk": 2.0})
    mem = run_episode(small, 0, seed)
    np.testing.assert_array_equal(mem.positions, ep.positions)
    np.testing.assert_array_equal(mem.extra["lure_goal_error"], ep.extra["lure_goal_error"])


def test_dli_bp_tracked(tmp_path):
    import lurebot_sim.perception.pipeline  # noqa: F401  (the project's own room: fail, never skip)
    exp = _exp("dli_bp_tracked", episodes=1, duration=2.0, **_dli_tables())
    ep = run_episode(exp, 0, 5, path=tmp_path / "t.parquet")
    _closed_loop_checks(ep, 60)
    assert ep.metadata["tracked"] is True
    tracked = ep.extra["tracked_lure"][:, :2]
    err = np.hypot(*(tracked - ep.positions[:, 0]).T)
    # the policy saw the tracker's lure, close to the true one (one frame of latency at < 0.35 m/s)
    assert np.nanmedian(err) < 0.02
    assert ep.metadata["counts"]["tracker_frames"] == 60


def test_a_tracked_loop_hands_its_commands_to_an_estimator_that_predicts_from_them(tmp_path):
    settings = {"predict_ahead": 0.033, "command_accel": 1.75}
    exp = _exp("dli_bp_tracked", episodes=1, duration=1.0, perception={"estimator": "kalman",
               "estimator_settings": settings}, **_dli_tables())
    ep = run_episode(exp, 0, 5)
    c = ep.metadata["counts"]
    assert c["tracker_estimator_commands"] == c["steps"] == 30  # every command, as it was sent
    err = np.hypot(*(ep.extra["tracked_robot"][1:, :2] - ep.positions[1:, 1]).T)
    assert np.median(err) < 0.003  # the robot's estimate, handed over a frame ahead, within a few mm of the truth


def test_dli_bp_modelled_sees_the_error_model_and_refuses_unvalidated_settings(tmp_path):
    from lurebot_sim.perception.error_model import UnvalidatedSetting

    exp = _exp("dli_bp_modelled", episodes=1, duration=4.0, **_dli_tables())
    ep = run_episode(exp, 0, 5, path=tmp_path / "m.parquet")
    _closed_loop_checks(ep, 120)
    c = ep.metadata["counts"]
    assert c["modelled_frames"] == 120 and "tracker_frames" not in c  # modelled, not rendered
    assert ep.metadata["perception_model"]["modelled"] is True
    seen = ep.extra["tracked_lure"][1:, :2]
    err = np.hypot(*(seen - ep.positions[:-1, 0]).T)  # one frame of latency
    assert 0 < np.median(err) < 0.02  # noisy, close to the true lure
    blurred = _exp("dli_bp_modelled", episodes=1, duration=1.0, perception={"blur": True}, **_dli_tables())
    with pytest.raises(UnvalidatedSetting, match="perception.blur"):
        run_episode(blurred, 0, 5)
