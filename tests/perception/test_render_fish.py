"""The twin's fish is a chain that bends with its kicks; the chain is decoration only."""

from __future__ import annotations

import dataclasses
import math

import lurebot_sim  # noqa: F401  (sets the GL backend before MuJoCo loads)
import mujoco
import numpy as np
import pytest

from lurebot_sim.physics.fish_body import SEGMENTS, FishBody, TailBeat
from lurebot_sim.perception.scene import Pose2D, TwinScene, load_scene_model


@pytest.fixture(scope="module")
def model():
    return load_scene_model()


def test_chain_is_decoration_mocap_massless_and_collides_with_nothing(model):
    for name in SEGMENTS:
        b = model.body(f"{name}0").id
        assert model.body_mocapid[b] >= 0, name
        assert model.body_mass[b] == 0.0
        geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == b]
        assert geoms, name
        for g in geoms:
            assert model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0
            assert model.geom_group[g] == 2  # drawn


def test_straight_chain_reproduces_the_rest_pose_of_the_mjcf(model):
    body = FishBody(model)
    assert body.n_tail == 3
    assert body.length == pytest.approx(0.035, abs=1e-9)
    d = mujoco.MjData(model)
    head = model.body("fish0").id
    yaw = 2 * math.atan2(model.body_quat[head][3], model.body_quat[head][0])
    body.pose(d.mocap_pos, d.mocap_quat, *model.body_pos[head][:2], yaw)
    for name, m in zip(SEGMENTS, body.mocap):
        assert np.allclose(d.mocap_pos[m], model.body_pos[model.body(f"{name}0").id], atol=1e-12), name
        assert np.allclose(d.mocap_quat[m], model.body_quat[model.body(f"{name}0").id], atol=1e-8), name


def test_tip_follows_the_closed_form_travelling_wave(model):
    """Small amplitude: the chain's tip is displaced sideways by y(Ξ) of the wave (sign and scale)."""
    body = FishBody(model, beat=TailBeat(amplitude=0.01))
    d = mujoco.MjData(model)
    b, L, xi = body.beat, body.length, body.xi
    for tau in (0.0, 0.02, 0.05, 0.08):
        ang = body.shape(tau, 0.2, 0.0)
        body.pose(d.mocap_pos, d.mocap_quat, 0.0, 0.0, 0.0, ang)
        fin = body.mocap[-1]
        fin_yaw = 2 * math.atan2(d.mocap_quat[fin][3], d.mocap_quat[fin][0])
        tip_y = d.mocap_pos[fin][1] + math.sin(fin_yaw) * -(xi[-1] - xi[-2])
        f = b.frequency_hz(0.2, L)
        want = b.amplitude * L * math.exp(-tau / b.beat_decay_s) * math.sin(2 * math.pi * (f * tau - xi[-1] / L))
        assert tip_y == pytest.approx(want, abs=0.03 * b.amplitude * L), tau


def test_bainbridge_frequency():
    # U = L/4 (3f - 4): 10 Hz at 3.5 cm gives 22.75 cm/s
    assert TailBeat().frequency_hz(0.035 / 4 * (3 * 10 - 4), 0.035) == pytest.approx(10.0)


def test_turn_leaves_the_tail_on_the_old_heading_then_straightens(model):
    body = FishBody(model, beat=TailBeat(amplitude=0.0))
    assert body.angles(0.5, 0.0, 0.2) == pytest.approx(np.zeros(3), abs=1e-3)  # first kick: no turn known
    a = body.angles(0.0, 0.6, 0.2)  # a new kick, turning 0.6 rad left
    assert np.all(a < 0) and a[-1] == pytest.approx(-0.6 * (0.5 * (body.xi[-1] + body.xi[-2]) / body.xi[-1]))
    later = body.angles(1.0, 0.6, 0.2)
    assert np.max(np.abs(later)) < 1e-3
    assert np.all(np.abs(body.angles(None, 0.6, 0.2)) == 0)


def _run(driver, steps=90):
    env = lurebot_sim.load(seed=3, fish_driver=driver, initial_robot_pose=(0.05, 0.0, 0.3))
    env.reset()
    qs, tails = [], []
    fin = env.physics.model.ptr.body_mocapid[env.physics.model.ptr.body("fish_fin0").id]
    for k in range(steps):
        env.step([0.05 + 0.02 * math.sin(k / 7), 0.06])
        qs.append(env.physics.data.qpos.copy())
        qs.append(env.physics.data.qvel.copy())
        tails.append(env.physics.data.mocap_quat[fin].copy())
    return np.concatenate(qs), np.array(tails)


def test_bending_changes_no_dynamics_bit_for_bit():
    from lurebot_sim.fish.agent import VirtualFish

    class StraightFish(VirtualFish):
        last_kick_time = None  # a driver that does not say when it kicked: straight body

    q_bent, tails_bent = _run(VirtualFish())
    q_straight, tails_straight = _run(StraightFish())
    assert np.array_equal(q_bent, q_straight)
    assert not np.allclose(tails_bent, tails_straight)  # the tail did move


def test_rendered_fish_bends_and_lure_stays_rigid(model):
    from lurebot_sim.perception.render import TOP_TRACKING, CameraRenderer

    scene = TwinScene(model)
    d = mujoco.MjData(model)
    r = CameraRenderer(model, "top", TOP_TRACKING)
    lure = Pose2D(0.1, 0.1, 0.0)

    def silhouette(bend):
        scene.set(d, fish=Pose2D(0.0, 0.0, 0.0), lure=lure, robot=lure, fish_bend=bend)
        r.sync(d)
        img = r.render_pinhole()
        return img[236:276, 226:286] < 150, img

    straight, img0 = silhouette(None)
    bent, img1 = silhouette(scene.fish_chain.shape(0.0, 0.2, 0.8))
    r.close()
    ys, xs = np.nonzero(straight)
    assert np.ptp(ys) <= 8  # a straight fish is a thin horizontal blob
    # the tail (left of the head: x < -5 mm) swings to one side of the body axis
    yb, xb = np.nonzero(bent)
    tail = xb < 22
    assert abs(np.mean(yb[tail]) - np.mean(ys[xs < 22])) > 2.0
    # the lure (x = y = 0.1 m: row 174, column 337) is drawn, and its pixels do not change
    patch0, patch1 = img0[154:194, 310:365], img1[154:194, 310:365]
    assert (patch0 < 150).sum() > 60
    assert np.array_equal(patch0, patch1)


def test_scripted_fish_kicks_at_each_speed_peak():
    from lurebot_sim.perception.validation import ScriptedMotion

    m = ScriptedMotion(seed=0)
    ages = [m.fish_kick(t)[0] for t in np.arange(0, 5, 1 / 30)]
    assert min(ages) >= 0 and max(ages) < m.burst_period
    # the speed peaks where the age resets (closed form: ds/dt = 1 + depth cos(2 pi t / P))
    assert m.fish_kick(2 * m.burst_period + 1e-6)[0] == pytest.approx(0.0, abs=1e-5)


def test_validation_with_the_bending_fish_meets_its_targets(model):
    """A CI-sized run of the tracking validation (20 s, two dropped frames, with close passes)."""
    from lurebot_sim.perception.calibration import calibrate_twin
    from lurebot_sim.perception.validation import TARGETS, ScriptedMotion, ValidationConfig, render_and_track, score

    cfg = ValidationConfig(duration_s=20.0, dropped_frames=(100, 101))
    motion = ScriptedMotion(seed=cfg.seed)
    chain = TwinScene(model).fish_chain
    bends = np.array([motion.fish_bend(t, chain) for t in np.arange(600) / 30])
    assert np.mean(np.abs(bends[:, -1]) > np.radians(10)) > 0.1  # the tail is visibly bent in >10 % of frames
    res = render_and_track(cfg, model, calibrate_twin(model, n_views=12, grid=6))
    s = score(res)
    assert s["close_passes"]["frames_within_20mm"] > 0
    assert s["mot"]["mota"] >= TARGETS["mota"][1]
    assert s["mot"]["idf1"] >= TARGETS["idf1"][1]
    assert s["errors"]["lure+fish"]["position_rmse_mm"] <= TARGETS["position_rmse_mm"][1]
    assert s["mot"]["id_switches"] == 0
