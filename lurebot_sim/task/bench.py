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


class Taping:
    """While active, every batched control step of ``n`` simulations is run one substep at a time and taped:
    the forces and servo targets the law wrote before each of MuJoCo's steps (:func:`plant.replay` steps
    MuJoCo alone over the tape). The first taped call snapshots the simulations' starting states."""

    def __init__(self, n: int, substeps: int, sims=()):
        self.n, self.substeps, self.known = n, substeps, list(sims)
        self.k, self.tape, self.start, self.sims = 0, None, None, None

    def __enter__(self):
        from lurebot_sim.physics import plant

        self.plant, self.law, init = plant, plant._step, plant.Sims.__init__
        made = []

        def remember(sims, *args, **kwargs):
            init(sims, *args, **kwargs)
            made.append(sims)

        self._init, self._made = init, made
        plant.Sims.__init__ = remember
        plant._step = self._step
        return self

    def __exit__(self, *exc):
        self.plant._step, self.plant.Sims.__init__ = self.law, self._init

    def _step(self, nsub, mj, model, data, qpos, xfrc, ctrl, nq, nx, nu, time, dt, active, sim, pair, *rest):
        import copy

        import numpy as np

        if model.shape[0] != self.n:  # a twin's own step outside the batch (none in an episode's loop)
            return self.law(nsub, mj, model, data, qpos, xfrc, ctrl, nq, nx, nu, time, dt, active, sim, pair, *rest)
        if self.tape is None:
            self.sims = next(s for s in self.known + self._made if s.data is data)
            self.start = [copy.copy(d) for d in self.sims._data]
            self.tape = np.full((self.substeps, self.n, self.plant.tape_width(self.sims.layout)), np.nan)
        for _ in range(nsub):
            self.law(1, mj, model, data, qpos, xfrc, ctrl, nq, nx, nu, time, dt, active, sim, pair, *rest)
            self.plant._tape(self.k, active, xfrc, ctrl, nx, nu, sim, pair, self.tape)
            self.k += 1

    def replay(self) -> None:
        """MuJoCo alone over the tape, from fresh copies of the starting states."""
        import copy

        import numpy as np

        plant, lay = self.plant, self.sims.layout
        datas = [copy.copy(d) for d in self.start]
        addr = lambda a: a.__array_interface__["data"][0]  # noqa: E731
        plant.replay(plant.MJ_STEP, self.sims.model, np.array([d._address for d in datas], np.uint64),
                     np.array([addr(d.xfrc_applied) for d in datas], np.uint64),
                     np.array([addr(d.ctrl) for d in datas], np.uint64), 6 * lay.nbody, lay.nu, lay.index,
                     lay.pairs, self.tape[: self.k])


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

    with Taping(1, n * nsub, sims=[physics._sims]) as taping:
        twin_env()
    taping.replay()  # compiled before the clock starts
    t_env, t_bare, r_env = paired_ratio(twin_env, bare, repeats=repeats)
    _, t_replay, r_replay = paired_ratio(twin_env, taping.replay, repeats=repeats)
    t_phys, t_bare2, r_phys = paired_ratio(twin_physics, bare, repeats=repeats)
    env.reset()
    for k in range(n):
        env.step(commands[k])
    warnings = int(sum(w.number for w in physics.data.ptr.warning))
    return [
        Row("bare mj_step real-time factor", seconds / t_bare, "x", f"{nsub} substeps of {model.opt.timestep * 1e3:.2f} ms, {n} control steps"),
        Row("twin episode real-time factor", seconds / t_env, "x", "Environment.step, scripted commands (target >= 100x)"),
        Row("twin episode / bare mj_step time", r_env, "ratio", "median of paired runs (target <= 1.4)"),
        Row("twin episode / MuJoCo alone on the same episode", r_replay, "ratio",
            f"mj_step over the episode's taped substeps: the lure dragged, its contacts (replay "
            f"{seconds / t_replay:.0f}x real time)"),
        Row("Physics.step / bare mj_step time", r_phys, "ratio", "magnet every substep + firmware, no task"),
        Row("twin step cost", t_env / n * 1e6, "us", "per 1/30 s control step"),
        Row("MuJoCo warnings in the episode", warnings, "count", ""),
    ]

