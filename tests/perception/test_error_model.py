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


def _episodes(model, n_eps=3, n=3000):
    eps = []
    for s in range(n_eps):
        truth, rep, _ = _run(model, n, seed=10 + s)
        pos = np.stack([t[:, :2] for t in truth], axis=1)
        yaw = np.stack([t[:, 2] for t in truth], axis=1)
        extra = {f"tracked_{r}": rep[r] for r in ROLES}
        eps.append(Trajectories(pos, 1 / 30.0, ("lure", "robot", "fish"), yaw=yaw,
                                roles={"lure": "lure", "robot": "robot", "fish": "fish"}, extra=extra,
                                metadata={"record_every": 1}))
    return eps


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
