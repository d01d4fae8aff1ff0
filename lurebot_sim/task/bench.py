"""Benchmark of the twin's core: real-time factor of a scripted episode beside bare ``mj_step`` on the same model.

Three ways to advance the same compiled model by the same simulated time, run
back to back in one process so machine drift cancels:

* bare ``mujoco.mj_step(model, data, 10)`` per control step from the same initial
  state, the same commands written straight into the wheel servos (no magnet, no
  firmware: the floor);
* ``Physics.step`` (magnet force every substep, firmware at 100 Hz);
* the full ``control.Environment.step`` with scripted wheel commands (adds the
  task: action checks, observation, coupling bookkeeping).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from lurebot_sim import constants
from lurebot_sim.timing import Row, paired_ratio

SECTION = "twin: env.step and Physics.step vs bare mj_step"


def scripted_wheel_commands(n):
    """``n`` control steps of wheel commands (left, right; m/s): a slow S-curve with speed changes,
    inside the tank for tens of seconds. Every benchmark of the twin drives it with these."""
    t = np.arange(n) * constants.CONTROL_TIMESTEP
    v = 0.12 + 0.06 * np.sin(2 * math.pi * t / 7.0)
    w = 1.2 * np.sin(2 * math.pi * t / 5.0)
    b = constants.WHEEL_BASE
    return np.stack([v - w * b / 2, v + w * b / 2], axis=1)


def run(quick: bool = False) -> list[Row]:
    from lurebot_sim.task import load

    seconds = 5.0 if quick else 30.0
    repeats = 3 if quick else 7
    n = int(round(seconds * 30))
    commands = scripted_wheel_commands(n)

    env = load(seed=0, time_limit=float("inf"), initial_robot_pose=(0.0, -0.1, 0.0))
    physics = env.physics
    model, data = physics.model.ptr, mujoco.MjData(physics.model.ptr)
    nsub = int(round(env.control_timestep() / model.opt.timestep))
    env.reset()
    start = (physics.data.qpos.copy(), physics.data.qvel.copy())
    ctrl = commands / physics.wheel_radius()

    def bare():
        mujoco.mj_resetData(model, data)
        data.qpos[:], data.qvel[:] = start
        for k in range(n):
            data.ctrl[:] = ctrl[k]
            mujoco.mj_step(model, data, nsub)

    def twin_env():
        env.reset()
        for k in range(n):
            env.step(commands[k])

    def twin_physics():
        env.reset()
        fw = env.task.firmware
        for k in range(n):
            fw.command(commands[k, 0], commands[k, 1], physics.time())
            physics.step(nsub)

    t_env, t_bare, r_env = paired_ratio(twin_env, bare, repeats=repeats)
    t_phys, t_bare2, r_phys = paired_ratio(twin_physics, bare, repeats=repeats)
    env.reset()
    for k in range(n):
        env.step(commands[k])
    warnings = int(sum(w.number for w in physics.data.ptr.warning))
    return [
        Row("bare mj_step real-time factor", seconds / t_bare, "x", f"{nsub} substeps of {model.opt.timestep * 1e3:.2f} ms, {n} control steps"),
        Row("twin episode real-time factor", seconds / t_env, "x", "Environment.step, scripted commands (target >= 100x)"),
        Row("twin episode / bare mj_step time", r_env, "ratio", "median of paired runs (target <= 1.5)"),
        Row("Physics.step / bare mj_step time", r_phys, "ratio", "magnet every substep + firmware, no task"),
        Row("twin step cost", t_env / n * 1e6, "us", "per 1/30 s control step"),
        Row("MuJoCo warnings in the episode", warnings, "count", ""),
    ]
