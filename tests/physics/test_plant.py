"""The plant's one law for any number of twins and pairs: several twins stepped together are each twin alone,
several pairs in one tank each follow their own commands, and the law is the one every path runs."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import lurebot_sim
from lurebot_sim.physics.firmware import Firmware, FirmwareConfig
from lurebot_sim.physics.plant import Sims

STEPS = 150  # 5 s of control steps

# Twins stepped together: other seeds, another magnet gap (its own compiled model), other firmware constants.
TWINS = [
    dict(seed=0),
    dict(seed=1, magnet_gap=0.018),
    dict(seed=2, max_acceleration=0.6, wheel_deadband=0.02),
    dict(seed=3, watchdog_timeout=0.05, speed_cap=0.2),
]


def _commands(i: int, n: int, pairs: int = 1) -> list:
    """Wheel commands of twin i: driving and turning, capped and deadband commands, and silences (watchdog)."""
    rng = np.random.default_rng(100 + i)
    out = []
    for k in range(n):
        if k % 37 in (20, 21, 22, 23, 24):
            out.append(None)                       # no command: the watchdog stops the motors
        elif k % 29 == 3:
            out.append(np.tile([0.003, -0.002], (pairs, 1)))            # under the deadband
        elif k % 31 == 5:
            out.append(np.tile([1.5, -1.5], (pairs, 1)))                # over the speed cap
        else:
            v = 0.1 + 0.1 * np.sin(k / 9.0 + i + np.arange(pairs))
            w = 2.0 * np.sin(k / 13.0 + 2 * i + np.arange(pairs))
            out.append(np.stack([v - w * 0.0225 + 0.01 * rng.standard_normal(pairs), v + w * 0.0225], 1))
    return out


def _env(spec, **kw):
    spec = dict(spec)
    env = lurebot_sim.load(seed=spec.pop("seed"), time_limit=float("inf"), **spec, **kw)
    env.reset()
    return env


def _alone(spec, commands):
    env = _env(spec)
    physics, fw = env.physics, env.task.firmware
    nsub = int(round(env.control_timestep() / physics.timestep()))
    qpos, offset = [], []
    for cmd in commands:
        if cmd is not None:
            fw.command(cmd[:, 0], cmd[:, 1], time=physics.time())
        physics.step(nsub)
        qpos.append(physics.data.qpos.copy())
        offset.append(physics.lure_robot_offset())
    return np.array(qpos), np.array(offset), fw.counts_of(0), physics


@pytest.mark.bitwise
def test_twins_stepped_together_are_each_twin_alone():
    commands = [_commands(i, STEPS) for i in range(len(TWINS))]
    alone = [_alone(s, c) for s, c in zip(TWINS, commands)]
    envs = [_env(s) for s in TWINS]
    sims = Sims([e.physics for e in envs])
    fw = Firmware([c for e in envs for c in e.task.firmware.configs])
    fw.reset(sims.time())
    nsub = int(round(envs[0].control_timestep() / envs[0].physics.timestep()))
    n = len(TWINS)
    qpos, offset = [], []
    for k in range(STEPS):
        mask = np.array([commands[i][k] is not None for i in range(n)])
        cmd = np.array([commands[i][k][0] if mask[i] else (0.0, 0.0) for i in range(n)])
        fw.command(cmd[:, 0], cmd[:, 1], sims.time(), mask=mask)
        sims.step(nsub, fw)
        qpos.append(np.array([e.physics.data.qpos.copy() for e in envs]))
        offset.append(sims.observe()["offset"])
    qpos, offset = np.array(qpos), np.array(offset)
    for i, (q, off, counts, physics) in enumerate(alone):
        np.testing.assert_array_equal(qpos[:, i], q, err_msg=f"twin {i} qpos")
        np.testing.assert_array_equal(offset[:, i], off[:, 0], err_msg=f"twin {i} offset")
        assert fw.counts_of(i) == counts, f"twin {i} firmware counts"
        np.testing.assert_array_equal(envs[i].physics.magnet_force(), physics.magnet_force())
    # The scenario exercises what it claims: caps, deadband, watchdog stops, the robot moving the lure.
    total = {k: sum(a[2][k] for a in alone) for k in alone[0][2]}
    assert total["capped_commands"] > 0 and total["deadband_commands"] > 0 and total["watchdog_stops"] > 0
    assert total["deadband_ticks"] > 0
    assert np.ptp(qpos[:, 0, envs[0].physics.layout.index[0, 2]]) > 0.05


def test_pairs_in_one_tank_each_follow_their_own_commands():
    """Three robots: one drives straight at 0.1 m/s, one turns in place, one stands; each lure follows its own
    robot, and the speeds are the differential drive's v and 2v/b."""
    env = lurebot_sim.load(seed=0, pairs=3, fish=2, time_limit=float("inf"),
                           initial_robot_pose=[(-0.15, -0.1, 0.0), (0.1, 0.1, 0.0), (0.0, -0.15, 0.0)])
    env.reset()
    ph = env.physics
    v = 0.1
    cmd = np.array([[v, v], [-v, v], [0.0, 0.0]])
    for _ in range(20):
        env.step(cmd)
    p0, t0 = ph.robot_pose(), ph.time()
    for _ in range(10):
        ts = env.step(cmd)
    p1, t1 = ph.robot_pose(), ph.time()
    assert np.hypot(*(p1[0, :2] - p0[0, :2])) / (t1 - t0) == pytest.approx(v, rel=0.02)
    yaw_rate = math.remainder(p1[1, 2] - p0[1, 2], 2 * math.pi) / (t1 - t0)
    assert yaw_rate == pytest.approx(2 * v / ph.wheel_base(), rel=0.03)
    assert np.hypot(*(p1[1, :2] - p0[1, :2])) < 1e-4 and np.hypot(*(p1[2, :2] - p0[2, :2])) < 1e-4
    # every lure over its own magnet, held
    assert (np.hypot(*ph.lure_robot_offset().T) < ph.capture_radius()).all() and ph.lure_coupled().all()
    assert ts.observation["lure_pose"].shape == (3, 3) and ts.observation["fish_pose"].shape == (2, 3)
    assert env.task.counts()["firmware_commands"] == 3 * 30


def test_a_batch_refuses_twins_of_other_layouts():
    with pytest.raises(ValueError, match="at least one simulation"):
        Sims([])
    a, b = _env(dict(seed=0)), _env(dict(seed=0), pairs=2)
    with pytest.raises(ValueError, match="one model layout"):
        Sims([a.physics, b.physics])


_CHANGED_LAWS = """
import json, sys
import numpy as np
from numba import njit
import lurebot_sim
from lurebot_sim.physics import magnet
from lurebot_sim.controllers import pid

if sys.argv[1] == "changed":
    law = magnet.dipole_law
    magnet.dipole_law = njit(lambda k, dx, dy, dz: law(2.0 * k, dx, dy, dz))   # a magnet twice as strong
    pid.DEADBAND = pid.V_MAX                                                     # the PID reads another row
from lurebot_sim.runner.closed_loop import run_episodes
from lurebot_sim.runner.config import validate
from lurebot_sim.controllers.policy import GoalPolicy

env = lurebot_sim.load(seed=3, time_limit=float("inf"))
policy = GoalPolicy(goal=(0.1, 0.05), pid=pid.PIDConfig.position(deadband=0.001))
ts = env.reset()
for _ in range(60):
    ts = env.step(policy(ts))
exp = validate({"experiment": {"kind": "episodes", "seed": 5}, "condition": {"name": "dli_bp", "episodes": 2,
                "duration": 2.0, "lockstep": 1}})
eps = run_episodes(exp, [0, 1], [5, 6])
print(json.dumps({"env": env.physics.lure_pose().tolist(), "env_force": env.physics.magnet_force().tolist(),
                  "batch": [ep.positions[-1].tolist() for ep in eps]}))
"""


def test_a_law_changed_in_its_one_place_changes_the_environment_and_the_batched_loop(tmp_path):
    """The magnet's force law and the PID are each defined once: a change there (in a fresh process, compiled
    anew) moves both the dm_control environment's twin and the runner's batched closed loop."""
    def run(which):
        env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / which)}  # compiled anew from the changed laws
        r = subprocess.run([sys.executable, "-c", textwrap.dedent(_CHANGED_LAWS), which], env=env,
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr[-3000:]
        import json

        return json.loads(r.stdout.strip().splitlines()[-1])

    import contextlib
    import io
    import json

    out = io.StringIO()
    with contextlib.redirect_stdout(out):  # the laws as they are, in this process (compiled already)
        saved, sys.argv = sys.argv, ["-", "same"]
        try:
            exec(compile(textwrap.dedent(_CHANGED_LAWS), "<laws>", "exec"), {"__name__": "laws"})
        finally:
            sys.argv = saved
    same, changed = json.loads(out.getvalue().strip().splitlines()[-1]), run("changed")
    ratio = np.array(changed["env_force"]) / np.array(same["env_force"])
    assert np.isfinite(ratio).all() and abs(ratio[0, 2] - 2.0) < 0.5        # the env's twin felt the new law
    assert changed["env"] != same["env"]
    assert all(a != b for a, b in zip(changed["batch"], same["batch"]))       # and so did every batched episode
