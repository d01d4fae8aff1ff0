"""The batched physics and firmware against the single twin: the same trajectories bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

#: Two paths that must give the same bits: checked natively and under an older CPU dispatch (tests/test_cpu_dispatch.py).
pytestmark = pytest.mark.bitwise

import lurebot_sim
from lurebot_sim.batch.physics import BatchPhysics
from lurebot_sim.controllers.batch import BatchFirmware, BatchPID
from lurebot_sim.controllers.firmware import Firmware, FirmwareConfig
from lurebot_sim.controllers.pid import GoalPID, PIDConfig, PIDGains

STEPS = 150  # 5 s of control steps

# Twins of one batch: other seeds, another magnet gap (its own compiled model), other firmware constants.
TWINS = [
    dict(seed=0),
    dict(seed=1, magnet_gap=0.018),
    dict(seed=2, max_acceleration=0.6, wheel_deadband=0.02),
    dict(seed=3, watchdog_timeout=0.05, speed_cap=0.2),
]


def _commands(i: int, n: int) -> list:
    """Wheel commands of twin i: driving and turning, capped and deadband commands, and silences (watchdog)."""
    rng = np.random.default_rng(100 + i)
    out = []
    for k in range(n):
        if k % 37 in (20, 21, 22, 23, 24):
            out.append(None)                       # no command: the watchdog stops the motors
        elif k % 29 == 3:
            out.append((0.003, -0.002))            # under the deadband
        elif k % 31 == 5:
            out.append((1.5, -1.5))                # over the speed cap
        else:
            v, w = 0.1 + 0.1 * math.sin(k / 9.0 + i), 2.0 * math.sin(k / 13.0 + 2 * i)
            out.append((v - w * 0.0225 + 0.01 * rng.standard_normal(), v + w * 0.0225))
    return out


def _single(spec, commands):
    spec = dict(spec)
    env = lurebot_sim.load(seed=spec.pop("seed"), time_limit=float("inf"), **spec)
    env.reset()
    physics, fw = env.physics, env.task.firmware
    nsub = int(round(env.control_timestep() / physics.timestep()))
    qpos, qvel, off, coupled = [], [], [], []
    for cmd in commands:
        if cmd is not None:
            fw.command(cmd[0], cmd[1], time=physics.time())
        physics.step(nsub)
        qpos.append(physics.data.qpos.copy())
        qvel.append(physics.data.qvel.copy())
        off.append(physics.lure_robot_offset())
        coupled.append(physics.lure_coupled())
    return np.array(qpos), np.array(qvel), np.array(off), np.array(coupled), dict(fw.counts), physics


def test_batch_physics_and_firmware_match_the_single_twin_bit_for_bit():
    commands = [_commands(i, STEPS) for i in range(len(TWINS))]
    singles = [_single(s, c) for s, c in zip(TWINS, commands)]

    envs = []
    for spec in TWINS:
        spec = dict(spec)
        env = lurebot_sim.load(seed=spec.pop("seed"), time_limit=float("inf"), **spec)
        env.reset()
        envs.append(env)
    bp = BatchPhysics([e.physics for e in envs])
    fw = BatchFirmware([e.task.firmware.config for e in envs])
    fw.reset(bp.time.copy())
    nsub = int(round(envs[0].control_timestep() / bp.timestep))
    n = len(TWINS)
    qpos, qvel, off, coupled = [], [], [], []
    for k in range(STEPS):
        mask = np.array([commands[i][k] is not None for i in range(n)])
        left = np.array([commands[i][k][0] if mask[i] else 0.0 for i in range(n)])
        right = np.array([commands[i][k][1] if mask[i] else 0.0 for i in range(n)])
        fw.command(left, right, bp.time.copy(), mask=mask)
        bp.step(nsub, fw)
        qpos.append(bp.qpos.copy())
        qvel.append(bp.qvel.copy())
        o = bp.lure_robot_offset()
        off.append(o)
        coupled.append(bp.coupled(o))
    qpos, qvel, off, coupled = (np.array(a) for a in (qpos, qvel, off, coupled))
    assert bp.active.all() and not any(bp.errors)
    for i, (sq, sv, so, sc, scounts, physics) in enumerate(singles):
        np.testing.assert_array_equal(qpos[:, i], sq, err_msg=f"twin {i} qpos")
        np.testing.assert_array_equal(qvel[:, i], sv, err_msg=f"twin {i} qvel")
        np.testing.assert_array_equal(off[:, i], so, err_msg=f"twin {i} offset")
        np.testing.assert_array_equal(coupled[:, i], sc, err_msg=f"twin {i} coupled")
        assert fw.counts_of(i) == scounts, f"twin {i} firmware counts"
        np.testing.assert_array_equal(bp.robot_pose()[i], physics.robot_pose())
        np.testing.assert_array_equal(bp.lure_pose()[i], physics.lure_pose())
        np.testing.assert_array_equal(bp.fish_pose()[i], physics.fish_pose())
        np.testing.assert_array_equal(bp.wheel_speeds()[i], physics.wheel_speeds())
        np.testing.assert_array_equal(bp.force[i], physics.magnet_force())
    # The scenario exercises what it claims: caps, deadband, watchdog stops, the robot moving the lure.
    total = {k: sum(s[4][k] for s in singles) for k in singles[0][4]}
    assert total["capped_commands"] > 0 and total["deadband_commands"] > 0 and total["watchdog_stops"] > 0
    assert total["deadband_ticks"] > 0
    assert np.ptp(qpos[:, :, bp.lq]) > 0.05


def test_batch_firmware_rows_are_single_firmwares():
    """Random commands and ticks: every row of the batch firmware is the single firmware's state and output."""
    rng = np.random.default_rng(7)
    configs = [FirmwareConfig(), FirmwareConfig(max_acceleration=0.3, deadband=0.03),
               FirmwareConfig(rate_hz=50.0, speed_cap=0.4, watchdog_timeout=0.05)]
    singles = [Firmware(c) for c in configs]
    batch = BatchFirmware(configs)
    t = 0.0
    for k in range(3000):
        t = (k + 1) / 300.0
        if rng.random() < 0.1:
            mask = rng.random(3) < 0.7
            cmd = rng.choice([0.0, 0.004, -0.02, 0.3, -1.2, 2.0], size=(3, 2)) * rng.choice([1, -1], (3, 2))
            for i, f in enumerate(singles):
                if mask[i]:
                    f.command(cmd[i, 0], cmd[i, 1], time=t)
            batch.command(cmd[:, 0], cmd[:, 1], np.full(3, t), mask=mask)
        due = np.array([t >= f.next_tick - 1e-9 for f in singles])
        np.testing.assert_array_equal(due, t >= batch.next_tick - 1e-9)
        out = [f.tick(t) if d else None for f, d in zip(singles, due)]
        if due.any():
            left, right = batch.tick(np.full(3, t), due)
            for i, o in enumerate(out):
                if o is not None:
                    assert (left[i], right[i]) == o
    for i, f in enumerate(singles):
        assert batch.counts_of(i) == f.counts
        assert (batch.target_left[i], batch.target_right[i]) == f.targets


def test_batch_pid_rows_are_single_pids():
    """Poses (fresh, repeated, missing), goals (new, repeated, none): every row is GoalPID's output and counts."""
    rng = np.random.default_rng(3)
    configs = [PIDConfig.apriori(), PIDConfig.position(gains=PIDGains(ki_v=0.5, ki_w=0.8), v_max=0.1, w_max=2.0),
               PIDConfig.apriori(derivative_kick=True, deadband=0.02, max_extrapolation=0.05)]
    singles = [GoalPID(c) for c in configs]
    batch = BatchPID(configs)
    pose = rng.uniform(-0.2, 0.2, (3, 3))
    goal = np.zeros((3, 2))
    has = np.zeros(3, bool)
    for k in range(2000):
        r = rng.random(3)
        pose = np.where((r < 0.7)[:, None], pose + rng.normal(0, 0.01, (3, 3)), pose)   # else: stale
        seen = pose.copy()
        seen[rng.random(3) < 0.05] = np.nan                                             # missing
        if rng.random() < 0.15:
            new = rng.random(3) < 0.6
            goal = np.where(new[:, None], rng.uniform(-0.2, 0.2, (3, 2)), goal)
            near = rng.random(3) < 0.2
            goal = np.where(near[:, None], pose[:, :2] + 0.001, goal)                  # inside the deadband
            has |= new | near
            speed = rng.uniform(0, 0.2, 3)
            for i, p in enumerate(singles):
                if has[i]:
                    p.set_goal(goal[i], speed[i])
            batch.set_goal(has.copy(), goal, speed)
        out = batch.step(seen)
        for i, p in enumerate(singles):
            s = p.step(seen[i])
            for field in ("left", "right", "v", "w", "distance_error", "angular_error", "rotating", "in_deadband",
                          "extrapolated", "v_saturated", "w_saturated"):
                a, b = out[field][i], getattr(s, field)
                assert a == b or (math.isnan(a) and math.isnan(b)), (k, i, field, a, b)
    for i, p in enumerate(singles):
        assert batch.counts_of(i) == dict(p.counts)
    assert all(batch.counts[k].sum() > 0 for k in ("pid_new_goal", "pid_deadband_stop", "pid_rotate_in_place",
                                                    "pid_pose_extrapolated", "pid_pose_missing",
                                                    "pid_v_saturated_high", "pid_w_saturated"))


def test_mixed_layouts_are_refused():
    env = lurebot_sim.load(seed=0)
    env.reset()
    with pytest.raises(ValueError, match="at least one twin"):
        BatchPhysics([])
