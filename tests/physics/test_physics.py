"""The twin's physics against kinematic identities, force balances and invariants.

Kinematics: a differential drive's v and 2v/b. Following: the steady lag where
the magnet's restoring force balances friction and the model's own drag.
Breakaway: the step-acceleration prediction from the force law, lure mass and
friction. Magnet off: drag and friction only slow a lure down.
"""

import math

import mujoco
import numpy as np
import pytest

import lurebot_sim
from lurebot_sim.physics import Physics, magnet

DRY = dict(water_density=0.0, water_viscosity=0.0)


def drive(env, left, right, steps):
    for _ in range(steps):
        env.step([left, right])


@pytest.mark.parametrize("v", [0.05, 0.3])
def test_equal_wheel_speeds_drive_straight_at_v(v):
    env = lurebot_sim.load(seed=0, initial_robot_pose=(-0.2, 0.0, 0.3))
    env.reset()
    drive(env, v, v, 15)  # past the firmware ramp (v / 1.75 m/s² ≤ 0.17 s)
    p0, t0 = env.physics.robot_pose()[0], env.physics.time()
    drive(env, v, v, 6)
    p1, t1 = env.physics.robot_pose()[0], env.physics.time()
    step = p1[:2] - p0[:2]
    assert np.hypot(*step) / (t1 - t0) == pytest.approx(v, rel=0.01)
    assert math.atan2(step[1], step[0]) == pytest.approx(0.3, abs=1e-6)
    assert p1[2] == pytest.approx(0.3, abs=1e-6)


@pytest.mark.parametrize("v", [0.05, 0.3])
def test_opposite_wheel_speeds_rotate_at_2v_over_b(v):
    env = lurebot_sim.load(seed=0, initial_robot_pose=(0.0, 0.0, 0.0))
    env.reset()
    ph = env.physics
    drive(env, -v, v, 20)
    y0, t0 = ph.data.qpos[ph.model.name2id("robot_yaw0", "joint")], ph.time()
    drive(env, -v, v, 10)
    y1, t1 = ph.data.qpos[ph.model.name2id("robot_yaw0", "joint")], ph.time()
    assert (y1 - y0) / (t1 - t0) == pytest.approx(2 * v / ph.wheel_base(), rel=0.02)
    assert np.hypot(*ph.robot_pose()[0][:2]) < 1e-6  # turning in place


def _model_drag(ph, velocity):
    """The fluid model's drag on the lure at ``velocity`` (N, opposite to it), from MuJoCo itself."""
    d = mujoco.MjData(ph.model.ptr)
    d.qpos[:] = ph.data.qpos
    d.qvel[ph.lure_dof():ph.lure_dof() + 2] = velocity
    mujoco.mj_forward(ph.model.ptr, d)
    f = d.qfrc_fluid[ph.lure_dof():ph.lure_dof() + 2]
    return float(-np.dot(f, velocity) / np.linalg.norm(velocity))


# Tolerances: at 10 cm/s the twin's lag is the force balance's to 0.05 % (1.8444 vs 1.8435 mm) and
# swings by 0.9 % (SD) over the ten averaged steps, so 1.5 %; at 25 cm/s the twin lags 3.9 % more than the
# balance of friction and the model's drag (docs/physics.md), so 5 %.
@pytest.mark.parametrize("v,tolerance", [(0.1, 0.015), (0.25, 0.05)])
def test_steady_lag_matches_force_balance(v, tolerance):
    env = lurebot_sim.load(seed=0, initial_robot_pose=(-0.2, 0.0, 0.0))
    env.reset()
    ph = env.physics
    drive(env, v, v, int(0.3 / v * 30))
    lags = []
    for _ in range(10):
        env.step([v, v])
        lags.append(-ph.lure_robot_offset()[0][0])
    lag = float(np.mean(lags))
    assert np.std(lags) < 0.05 * lag  # settled
    assert ph.lure_velocity()[0][0] == pytest.approx(v, rel=0.02)
    gap = ph.lure_magnet_position()[0][2] - ph.robot_magnet_position()[0][2]
    drag = _model_drag(ph, ph.lure_velocity()[0])
    predicted = magnet.steady_lag(*ph.magnet_moments(), gap, ph.lure_friction(), ph.lure_net_weight(), drag)
    assert lag == pytest.approx(predicted, rel=tolerance)
    assert env.task.counts()["slips"] == 0


def _max_offset_under_step(a, **overrides):
    """Robot from rest toward 1 m/s at acceleration ``a``; the lure's largest offset on the way."""
    env = lurebot_sim.load(seed=0, initial_robot_pose=(-0.2, 0.0, 0.0), max_acceleration=a, **overrides)
    env.reset()
    ph = env.physics
    worst = 0.0
    while ph.robot_pose()[0][0] < 0.15:
        env.step([1.0, 1.0])
        worst = max(worst, float(np.hypot(*ph.lure_robot_offset()[0])))
    return worst, ph, env


def test_breakaway_acceleration_matches_prediction():
    # Dry, so the prediction needs only force law, lure mass and friction.
    steps = np.arange(2.5, 5.01, 0.25)
    slipped = None
    for a in steps:
        worst, ph, env = _max_offset_under_step(a, **DRY)
        if worst > 2 * ph.magnet_gap():  # past the sign change of the lateral force: lost
            slipped = a
            assert env.task.counts()["slips"] >= 1
            break
        assert env.task.counts()["slips"] == 0
    assert slipped is not None
    predicted = magnet.step_breakaway_acceleration(*ph.magnet_moments(), ph.magnet_gap(), ph.lure_friction(),
                                                   ph.lure_mass(), ph.lure_net_weight())
    # The slip happened between the last step that held and this one. The prediction is 7.1 % below the
    # breakaway measured with 0.05 m/s² steps (3.70 vs 3.45 m/s², docs/physics.md): the lure's overshoot
    # past the holding peak is not instantaneous. So the held step must be within 10 % above the
    # prediction and the slipping one at or above 98 % of it (the grid's 0.25 m/s² steps are 7 %).
    assert slipped - 0.25 <= predicted * 1.10 and slipped >= predicted * 0.98


def test_slipped_lure_stays_behind_and_is_recaptured():
    env = lurebot_sim.load(seed=0, initial_robot_pose=(-0.15, 0.0, 0.0), max_acceleration=8.0, **DRY)
    env.reset()
    ph = env.physics
    drive(env, 1.0, 1.0, 6)
    assert not ph.lure_coupled()[0]
    drive(env, 0.0, 0.0, 30)  # everything comes to rest
    lure_left_at = ph.lure_pose()[0][:2].copy()
    drive(env, 0.0, 0.0, 30)
    # the robot stands beyond the capture radius and the lure stays where it is
    assert np.hypot(*ph.lure_robot_offset()[0]) > ph.capture_radius()
    assert np.hypot(*(ph.lure_pose()[0][:2] - lure_left_at)) < 1e-3
    # drive back under it slowly: captured again
    for _ in range(300):
        if ph.lure_coupled()[0]:
            break
        off = ph.lure_robot_offset()[0]
        env.step([-0.1, -0.1] if off[0] < 0 else [0.1, 0.1])
    drive(env, 0.0, 0.0, 30)
    assert ph.lure_coupled()[0]
    c = env.task.counts()
    assert c["slips"] >= 1 and c["recaptures"] >= 1


@pytest.mark.parametrize("water", [False, True])
def test_magnet_off_lure_slows_down_monotonically(water):
    over = dict(magnet_moment_lure=0.0, **({} if water else DRY))
    ph = Physics.from_overrides(**over)
    with ph.reset_context():
        ph.set_robot_pose(0, -0.2, -0.2, 0.0)
        ph.set_lure_pose(0, -0.1, 0.0, 0.0, velocity=(0.3, 0.0))
    speeds = [0.3]
    while ph.time() < 2.0:
        ph.step(10)
        speeds.append(float(np.hypot(*ph.lure_velocity()[0])))
    speeds = np.array(speeds)
    assert np.all(np.diff(speeds) <= 1e-9)
    assert speeds[-1] < 1e-3
    if not water:
        # Coulomb friction only: v(t) = v0 - μ g (1 - buoyancy) t
        decel = ph.lure_friction() * ph.lure_net_weight() / ph.lure_mass()
        t_half = 0.15 / decel
        n = int(round(t_half * 30))
        assert speeds[n] == pytest.approx(0.3 - decel * n / 30, abs=0.01)


def test_magnet_positions_from_qpos_match_mujoco_sites():
    env = lurebot_sim.load(seed=4)
    env.reset()
    rng = np.random.default_rng(0)
    ph = env.physics
    for _ in range(40):
        env.step(rng.uniform(-0.4, 0.4, 2))
    np.testing.assert_allclose(ph.robot_magnet_position()[0], ph.named.data.site_xpos["robot_magnet0"], atol=1e-12)
    np.testing.assert_allclose(ph.lure_magnet_position()[0], ph.named.data.site_xpos["lure_magnet0"], atol=1e-12)
    # Newton's third law on the applied forces
    xf = ph.named.data.xfrc_applied
    np.testing.assert_allclose(xf["lure0"][:3], -xf["lurebot0"][:3])


def test_lure_is_towed_head_first():
    env = lurebot_sim.load(seed=0, initial_robot_pose=(-0.15, -0.1, 0.0), initial_lure_pose=(-0.155, -0.1, 1.2))
    env.reset()
    drive(env, 0.1, 0.1, 60)
    assert abs(env.physics.lure_pose()[0][2]) < 0.05  # turned into its direction of travel


def test_minutes_of_varying_commands_stay_finite_quiet_and_bounded():
    """A short version of `python -m lurebot_sim.physics.endurance` (one hour)."""
    env = lurebot_sim.load(seed=11, time_limit=float("inf"))
    env.reset()
    rng = np.random.default_rng(11)
    ph = env.physics
    max_ke = 0.0
    cmd = np.zeros(2)
    for k in range(2 * 60 * 30):
        if k % 15 == 0:
            cmd = rng.uniform(-0.5, 0.5, 2)
        ts = env.step(cmd)
        max_ke = max(max_ke, ph.lure_kinetic_energy()[0])
        if k % 300 == 0:
            assert all(np.all(np.isfinite(v)) for v in ts.observation.values())
    assert all(np.all(np.isfinite(v)) for v in ts.observation.values())
    assert not any(w.number for w in ph.data.ptr.warning)
    # bounded: never faster than the robot's cap (1 m/s) would give the 2 g lure
    assert max_ke < 0.5 * 0.002 * 1.0**2
    r = np.hypot(*ph.lure_pose()[0][:2])
    assert r < ph.tank_radius()


def test_lure_lags_more_while_the_robot_accelerates():
    env = lurebot_sim.load(seed=0, initial_robot_pose=(-0.2, 0.0, 0.0))
    env.reset()
    ph = env.physics
    accelerating = []
    for _ in range(6):  # 0.2 s of the 1.75 m/s² ramp toward 0.35 m/s
        env.step([0.35, 0.35])
        accelerating.append(-ph.lure_robot_offset()[0][0])
    drive(env, 0.35, 0.35, 20)
    steady = -ph.lure_robot_offset()[0][0]
    assert max(accelerating[2:]) > 1.3 * steady
    assert ph.lure_coupled()[0]


def test_watchdog_stops_the_wheels_inside_the_physics_loop():
    env = lurebot_sim.load(seed=0, initial_robot_pose=(0.0, 0.0, 0.0))
    env.reset()
    drive(env, 0.2, 0.2, 10)
    ph = env.physics
    # the last command came at t = 0.3 s; the physics runs on without one
    ph.step(20)  # t = 0.4 s: still within 100 ms of the command
    assert ph.wheel_setpoints()[0] == pytest.approx([0.2, 0.2])
    ph.step(5)  # the 0.41 s tick finds it silent for more than 100 ms
    assert np.all(ph.wheel_setpoints()[0] == 0.0)
    assert env.task.counts()["firmware_watchdog_stops"] == 1


def test_substep_loop_is_mujocos_own_step_when_the_magnet_is_off():
    ph = Physics.from_overrides(magnet_moment_lure=0.0)
    model = ph.model.ptr
    ref = mujoco.MjData(model)
    ref.qpos[:] = ph.data.qpos
    ph.set_wheel_setpoints(0.1, 0.3)
    ref.ctrl[:] = ph.data.ctrl
    for _ in range(5):
        ph.step(10)
        mujoco.mj_step(model, ref, 10)
    assert np.array_equal(ph.data.qpos, ref.qpos) and np.array_equal(ph.data.qvel, ref.qvel)


def test_the_substep_force_is_the_dipole_law():
    env = lurebot_sim.load(seed=6)
    env.reset()
    ph = env.physics
    rng = np.random.default_rng(1)
    for _ in range(20):
        env.step(rng.uniform(-0.3, 0.3, 2))
        expected = ph.magnet_force_at_state()[0]  # vectorised law at the state the next substep starts from
        ph.step(1)
        np.testing.assert_allclose(ph.magnet_force()[0], expected, rtol=1e-10, atol=1e-15)
        np.testing.assert_allclose(ph.named.data.xfrc_applied["lure0"][:3], expected, rtol=1e-10, atol=1e-15)
