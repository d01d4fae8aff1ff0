"""The perception error model: its rates on synthetic input, a fit that recovers them, its refusals."""

from __future__ import annotations

import numpy as np
import pytest

from lurebot_sim.perception.error_model import (DEFAULT_PATH, DISTANCE_BINS_M, ROLES, ErrorModel, RoleErrors,
                                                UnvalidatedSetting, fit_error_model, settings_of)
from lurebot_sim.trajectories import Trajectories

NB = len(DISTANCE_BINS_M) - 1
SETTINGS = settings_of({"camera_noise": False, "blur": False, "distortion": False, "look": ""}, "", {}, 1, 1, 30.0)


def _model(p_hold=0.08, p_outlier=0.03, sd=0.0006, lag=1, rho=0.5) -> ErrorModel:
    outliers = [np.array([[0.02, 0.0, 0.0], [-0.015, 0.01, 3.0]]) for _ in range(NB)]
    roles = {r: RoleErrors(np.full(NB, 100), np.full(NB, p_hold), np.full(NB, p_outlier), np.full((NB, 2), sd),
                           np.full(NB, 0.05), rho, rho, outliers) for r in ROLES}
    return ErrorModel(lag, roles, SETTINGS)


def _truth(n: int, seed: int = 0):
    """A lure circling, its robot under it and a fish wandering near it (30 frames/s)."""
    t = np.arange(n) / 30.0
    rng = np.random.default_rng(seed)
    lure = np.stack([0.15 * np.cos(0.3 * t), 0.15 * np.sin(0.3 * t), 0.3 * t + np.pi / 2], axis=1)
    wobble = 0.04 + 0.1 * (1 + np.sin(0.05 * t)) / 2
    fish = lure + np.stack([wobble * np.cos(0.7 * t), wobble * np.sin(0.7 * t), 0 * t], axis=1)
    fish[:, 2] = rng.uniform(-np.pi, np.pi)
    return lure, lure.copy(), fish


def _run(model, n, seed=1):
    lure, robot, fish = _truth(n)
    obs = model.observer(1, 1, seed=seed)
    out = {r: [] for r in ROLES}
    for k in range(n):
        rep = obs(lure[k:k + 1], robot[k:k + 1], fish[k:k + 1])
        for r, v in zip(ROLES, rep):
            out[r].append(v[0])
    return (lure, robot, fish), {r: np.array(v) for r, v in out.items()}, obs


def test_the_modelled_reports_hold_and_jump_at_the_fitted_rates():
    n = 8000
    model = _model(p_hold=0.08, p_outlier=0.03)
    truth, rep, obs = _run(model, n)
    for role, tr in zip(ROLES, truth):
        r = rep[role]
        held = np.all(r[1:] == r[:-1], axis=1).mean()
        # binomial tolerance: 4 SDs of a rate over n frames
        tol = 4 * np.sqrt(0.08 * 0.92 / n)
        assert abs(held - 0.08) < tol, (role, held)
        live = ~np.concatenate([[False], np.all(r[1:] == r[:-1], axis=1)])
        err = np.hypot(*(r[1:, :2] - tr[:-1, :2]).T)[live[1:]]  # one frame of latency
        jumps = (err > 0.01).mean()
        assert abs(jumps - 0.03) < 4 * np.sqrt(0.03 * 0.97 / live.sum()), (role, jumps)
        core = (r[1:, 0] - tr[:-1, 0])[live[1:] & (np.hypot(*(r[1:, :2] - tr[:-1, :2]).T) < 0.01)]
        assert np.std(core) == pytest.approx(0.0006, rel=0.05)
    assert obs.counts["frames"] == n


def test_the_latency_is_whole_frames_of_the_truth():
    model = _model(p_hold=0.0, p_outlier=0.0, sd=1e-9, lag=2)
    truth, rep, _ = _run(model, 200)
    np.testing.assert_allclose(rep["lure"][2:, :2], truth[0][:-2, :2], atol=1e-7)


def _tracked_episode(truth, reports: dict) -> Trajectories:
    """A one-pair, one-fish DLI-BP-tracked episode at 30 frames/s: the true poses (lure, robot, fish: (T, 3)
    each) and what the controllers saw (``reports``, per role)."""
    return Trajectories(np.stack([t[:, :2] for t in truth], axis=1), 1 / 30.0, ROLES,
                        yaw=np.stack([t[:, 2] for t in truth], axis=1), roles={r: r for r in ROLES},
                        extra={f"tracked_{r}": reports[r] for r in ROLES}, metadata={"record_every": 1})


def _episodes(model, n_eps=3, n=3000):
    return [_tracked_episode(*_run(model, n, seed=10 + s)[:2]) for s in range(n_eps)]


def test_a_fit_recovers_the_rates_it_was_given():
    truth_model = _model(p_hold=0.05, p_outlier=0.02, sd=0.0008, lag=1, rho=0.6)
    fitted = fit_error_model(_episodes(truth_model), SETTINGS, skip_s=0.0)
    assert fitted.latency_frames == 1
    for role in ROLES:
        e = fitted.roles[role]
        seen = e.frames > 500
        assert seen.any()
        n = e.frames[seen]
        assert np.all(np.abs(e.p_hold[seen] - 0.05) < 4 * np.sqrt(0.05 * 0.95 / n) + 1e-3), e.p_hold
        assert np.all(np.abs(e.p_outlier[seen] - 0.02) < 4 * np.sqrt(0.02 * 0.98 / n) + 2e-3), e.p_outlier
        np.testing.assert_allclose(e.sd_xy[seen], 0.0008, rtol=0.1)
        assert e.rho_xy == pytest.approx(0.6, abs=0.08)


def test_the_model_refuses_settings_it_was_not_validated_on_by_name():
    model = _model()
    model.check(SETTINGS)
    with pytest.raises(UnvalidatedSetting, match="perception.blur"):
        model.check({**SETTINGS, "perception.blur": True})
    with pytest.raises(UnvalidatedSetting, match="twin.arena"):
        model.check({**SETTINGS, "twin.arena": "ring_2019"})
    with pytest.raises(UnvalidatedSetting, match="fish"):
        model.check({**SETTINGS, "fish": 3})
    with pytest.raises(UnvalidatedSetting, match="unknown_key"):
        model.check({"unknown_key": 1})


def test_a_model_file_round_trips(tmp_path):
    model = _model()
    back = ErrorModel.load(model.save(tmp_path / "m.json"))
    assert back.latency_frames == model.latency_frames and back.validated == model.validated
    for r in ROLES:
        np.testing.assert_allclose(back.roles[r].sd_xy, model.roles[r].sd_xy)
        np.testing.assert_allclose(back.roles[r].outliers[0], model.roles[r].outliers[0])


def test_the_shipped_model_holds_for_the_default_tracked_twin():
    if not DEFAULT_PATH.exists():
        pytest.fail(f"the shipped error model {DEFAULT_PATH} is missing")
    model = ErrorModel.load()
    model.check(SETTINGS)
    assert model.provenance.get("fit_command"), "the shipped model records how it was fitted"
    assert model.validation.get("per_observable"), "the shipped model records its validation"


def test_a_run_takes_the_shipped_model_fitted_on_its_settings(experiments_dir):
    from lurebot_sim.perception.error_model import shipped_paths
    from lurebot_sim.runner.config import load_experiment

    names = [p.name for p in shipped_paths()]
    assert names[0] == "error_model.json" and "error_model_best.json" in names
    assert ErrorModel.for_settings(SETTINGS).provenance["model_file"] == "error_model.json"
    best = load_experiment(experiments_dir / "dli_bp_best.toml")
    settings = settings_of(best.perception.to_table(), "", best.physics, 1, 1, 30.0)
    model = ErrorModel.for_settings(settings)
    assert model.provenance["model_file"] == "error_model_best.json"
    assert model.validated["perception.estimator"] == "kalman"
    assert model.provenance.get("fit_command") and model.validation.get("per_observable")
    # Settings no shipped model was fitted on are refused, naming what each model holds instead.
    with pytest.raises(UnvalidatedSetting, match=r"error_model\.json: .*error_model_best\.json: .*mask_radius_px"):
        ErrorModel.for_settings({**settings, "perception.tracker": {"lure_offset_gain": 0.3, "mask_radius_px": 190}})


def _offset_episodes(n_eps=3, n=4000, off_sd=0.02, on_sd=0.0005, seed=0):
    """A lure that rides its robot, then lies 5 cm off it for every fourth 250-frame stretch; its reports are
    off by ``off_sd`` there and by ``on_sd`` elsewhere (the robot's and the fish's by ``on_sd``)."""
    rng = np.random.default_rng(seed)
    eps = []
    for s in range(n_eps):
        lure, robot, fish = _truth(n, seed=s)
        off = (np.arange(n) // 250) % 4 == 3
        robot = robot.copy()
        robot[off, 0] += 0.05
        rep = {}
        for role, tr in zip(ROLES, (lure, robot, fish)):
            sd = np.where(off[:, None] & (role == "lure"), off_sd, on_sd)
            r = tr.copy()
            r[:, :2] += sd * rng.standard_normal((n, 2))
            rep[role] = r
        eps.append(_tracked_episode((lure, robot, fish), rep))
    return eps


def test_a_lure_off_its_magnet_is_a_state_of_its_own(tmp_path):
    eps = _offset_episodes()
    split = fit_error_model(eps, SETTINGS, skip_s=0.0, off_magnet_m=0.03)
    assert split.off_magnet_m == 0.03 and len(split.roles["lure"].p_outlier) == NB + 1
    lure = split.roles["lure"]
    # off its magnet the lure's errors are its own: 20 mm, not the coupled lure's 0.5 mm
    assert lure.sd_xy[NB].mean() == pytest.approx(0.02, rel=0.15)
    assert np.all(lure.sd_xy[:NB][lure.frames[:NB] > 500] < 0.001)
    assert np.all(split.roles["robot"].sd_xy[NB] < 0.001)
    # without the state the off-magnet errors are drawn while the lure rides its magnet
    pooled = fit_error_model(eps, SETTINGS, skip_s=0.0)
    assert pooled.off_magnet_m is None and len(pooled.roles["lure"].p_outlier) == NB
    assert pooled.roles["lure"].p_outlier.max() > 0.1
    # the observer draws each state's errors: big ones only where the true lure is off its robot
    back = ErrorModel.load(split.save(tmp_path / "split.json"))
    assert back.off_magnet_m == 0.03
    n = 3000
    lure_t, robot_t, fish_t = _truth(n)
    robot_t = robot_t.copy()
    off = (np.arange(n) // 300) % 2 == 1
    robot_t[off, 0] += 0.05
    obs = back.observer(1, 1, seed=3)
    err = np.array([np.hypot(*(obs(lure_t[k:k + 1], robot_t[k:k + 1], fish_t[k:k + 1])[0][0, :2]
                               - lure_t[k, :2])) for k in range(n)])
    assert np.percentile(err[~off], 99) < 0.004
    assert np.median(err[off]) > 0.01


def test_a_model_without_the_off_magnet_state_refuses_arrays_of_its_size():
    model = _model()
    with pytest.raises(ValueError, match="states"):
        ErrorModel(model.latency_frames, model.roles, SETTINGS, off_magnet_m=0.03)
    with pytest.raises(ValueError, match="off_magnet_m"):
        ErrorModel(model.latency_frames, model.roles, SETTINGS, off_magnet_m=-1.0)


def _run_episodes(n_eps=3, n=6000, seed=0):
    """Reports with outlier runs of 2 and of 60 frames (a blip, a long merge) in a clean core."""
    rng = np.random.default_rng(seed)
    eps = []
    for s in range(n_eps):
        lure, robot, fish = _truth(n, seed=s)
        rep = {}
        for role, tr in zip(ROLES, (lure, robot, fish)):
            r = tr.copy()
            r[:, :2] += 0.0005 * rng.standard_normal((n, 2))
            if role == "lure":
                k = 100
                while k < n - 100:
                    length = 60 if rng.random() < 0.25 else 2
                    r[k:k + length, 0] += 0.03
                    k += length + 200
            rep[role] = r
        eps.append(_tracked_episode((lure, robot, fish), rep))
    return eps


def _run_lengths(mask: np.ndarray) -> np.ndarray:
    m = np.concatenate([[0], mask.astype(int), [0]])
    d = np.diff(m)
    return np.flatnonzero(d == -1) - np.flatnonzero(d == 1)


def test_outlier_runs_are_fitted_and_replayed_whole():
    model = fit_error_model(_run_episodes(), SETTINGS, skip_s=0.0)
    lure = model.roles["lure"]
    lengths = np.concatenate([np.diff(np.append(s, len(p))) for s, p in zip(lure.run_starts, lure.outliers)
                              if len(s)])
    assert set(lengths.tolist()) <= {2, 60} and {2, 60} <= set(lengths.tolist())
    # one run begins every 200 quiet frames
    seen = lure.frames > 1000
    np.testing.assert_allclose(lure.p_run[seen], 1 / 200, rtol=0.3)
    n = 30000
    lure_t, robot_t, fish_t = _truth(n)
    obs = model.observer(1, 1, seed=5)
    err = np.array([obs(lure_t[k:k + 1], robot_t[k:k + 1], fish_t[k:k + 1])[0][0, 0] - lure_t[k, 0] for k in range(n)])
    runs = _run_lengths(np.abs(err) > 0.01)
    # whole runs: only the fit's lengths (two runs back to back read as one), a quarter of them long ones
    assert np.isin(runs, [2, 60, 4, 62, 120]).mean() > 0.97
    assert 0.1 < (runs >= 60).mean() < 0.45
    assert len(runs) == pytest.approx(n / (200 + 0.25 * 60 + 0.75 * 2), rel=0.25)


def test_the_cores_part_in_proportion_to_the_acceleration_is_fitted_and_drawn():
    """A report that lags the truth's acceleration (error = g a along the heading) plus noise: the fit finds g
    and takes it out of the core's spread; the observer's reports carry it again."""
    g, sd, n = -1.2e-3, 0.0002, 6000
    t = np.arange(n) / 30.0
    rng = np.random.default_rng(2)
    eps = []
    for s in range(3):
        lure = np.stack([0.1 * np.sin(2.0 * t + s), 0.02 * np.cos(0.3 * t), 0 * t], axis=1)
        acc = np.zeros(n)
        acc[2:] = (lure[2:, 0] - 2 * lure[1:-1, 0] + lure[:-2, 0]) * 900.0  # along the heading (x): m/s^2
        fish = lure + np.array([0.2, 0.0, 0.0])
        rep = {}
        for role, tr in zip(ROLES, (lure, lure.copy(), fish)):
            r = tr.copy()
            r[:, :2] += sd * rng.standard_normal((n, 2))
            if role != "fish":
                r[:, 0] += g * acc
            rep[role] = r
        eps.append(_tracked_episode((lure, lure, fish), rep))
    model = fit_error_model(eps, SETTINGS, skip_s=0.0)
    assert model.frame_dt == pytest.approx(1 / 30.0)
    lure = model.roles["lure"]
    assert lure.accel_gain[0] == pytest.approx(g, rel=0.05)
    assert abs(model.roles["fish"].accel_gain[0]) < 0.1 * abs(g)
    seen = lure.frames > 500
    np.testing.assert_allclose(lure.sd_xy[seen, 0], sd, rtol=0.15)  # the lag is not counted as noise
    without = fit_error_model(eps, SETTINGS, skip_s=0.0, accel=False)
    assert without.roles["lure"].accel_gain is None and without.roles["lure"].sd_xy[seen, 0].min() > 1.5 * sd
    # the modelled reports lag the acceleration as the fit's did
    obs = model.observer(1, 1, seed=4)
    truth = eps[0].positions
    lure_t = np.concatenate([truth[:, 0], np.zeros((n, 1))], axis=1)
    fish_t = np.concatenate([truth[:, 2], np.zeros((n, 1))], axis=1)
    err = np.array([obs(lure_t[k:k + 1], lure_t[k:k + 1], fish_t[k:k + 1])[0][0, 0] - lure_t[k, 0] for k in range(n)])
    acc = np.zeros(n)
    acc[2:] = (lure_t[2:, 0] - 2 * lure_t[1:-1, 0] + lure_t[:-2, 0]) * 900.0
    ok = np.abs(err) < 0.003
    assert np.polyfit(acc[2:][ok[2:]], err[2:][ok[2:]], 1)[0] == pytest.approx(g, rel=0.1)
