"""Benchmark of the batched twin: N twins in one MuJoCo batch against bare ``mj_step`` and the single twin, one run.

Rates are per core: the batch runs on one thread (``nthread=1``) and every
figure is simulated seconds per second of this thread's CPU time, which does
not move when other programs share the cores (wall-clock rates beside them
would). Each comparison is a paired run, back to back in one process, repeated;
rows are medians.

Baselines, on the same compiled model and the same wheel-command script:

* **bare mj_step**: the project's floor (``lurebot_sim.physics.bench``): the
  commands written straight into the wheel servos, ``mj_step(model, data, 10)``
  per control step, no magnet, no firmware;
* **replayed mj_step**: the twin's own inputs (wheel servo set-points and magnet
  forces, recorded per substep from a twin run) replayed through bare
  ``mj_step``. Same trajectory as the twin bit for bit, so the same contact work:
  the floor for any implementation of this twin; the gap between the two
  baselines is MuJoCo's work for a lure dragged by the magnet, not Python;
* **single twin**: ``control.Environment.step`` of ``lurebot_sim.load``.
"""

from __future__ import annotations

import gc
import json
import statistics
import subprocess
import sys
import time

import numpy as np

from lurebot_sim import constants
from lurebot_sim.bench import Row
from lurebot_sim.physics.bench import scripted_wheel_commands

SECTION = "batch: N twins in one MuJoCo batch vs bare mj_step and the single twin"

SIZES = (1, 8, 64, 256)

#: Every twin of the benchmark starts here (x, y, yaw), lure over the magnet: each run does the same work.
START = (0.0, -0.1, 0.0)


def _cpu(fn) -> float:
    t = time.thread_time()
    fn()
    return time.thread_time() - t


class _Baselines:
    """One twin, its initial state, the command script and the twin's recorded per-substep inputs."""

    def __init__(self, steps: int):
        import mujoco

        import lurebot_sim

        self.mujoco = mujoco
        self.steps = steps
        self.commands = scripted_wheel_commands(steps)
        self.env = env = lurebot_sim.load(seed=0, time_limit=float("inf"), initial_robot_pose=START)
        env.reset()
        ph = env.physics
        self.model = m = ph.model.ptr
        self.data = mujoco.MjData(m)
        self.spec = mujoco.mjtState.mjSTATE_INTEGRATION
        self.start = np.empty(mujoco.mj_stateSize(m, self.spec))
        mujoco.mj_getState(m, ph.data.ptr, self.start, self.spec)
        self.nsub = int(round(env.control_timestep() / ph.timestep()))
        self.ctrl = self.commands / ph.wheel_radius()
        # The twin's own inputs per substep, for the replay: read back around each mj_step call.
        inputs = []
        step, step2 = mujoco.mj_step, mujoco.mj_step2

        def rec_step(m_, d_, *a):
            inputs.append((d_.ctrl.copy(), d_.xfrc_applied.copy()))
            return step(m_, d_, *a)

        def rec_step2(m_, d_):
            inputs.append((d_.ctrl.copy(), d_.xfrc_applied.copy()))
            return step2(m_, d_)

        mujoco.mj_step, mujoco.mj_step2 = rec_step, rec_step2
        try:
            for k in range(steps):
                env.step(self.commands[k])
        finally:
            mujoco.mj_step, mujoco.mj_step2 = step, step2
        self.final = ph.data.qpos.copy()
        from lurebot_sim.fish import VirtualFish

        self.fish_env = lurebot_sim.load(seed=0, time_limit=float("inf"), initial_robot_pose=START,
                                         fish_driver=VirtualFish())
        self.rec_ctrl = np.array([c for c, _ in inputs])
        self.rec_xfrc = np.array([x for _, x in inputs])

    def bare(self):
        mj, m, d = self.mujoco, self.model, self.data
        mj.mj_setState(m, d, self.start, self.spec)
        for k in range(self.steps):
            d.ctrl[:] = self.ctrl[k]
            mj.mj_step(m, d, self.nsub)

    def replay(self):
        mj, m, d = self.mujoco, self.model, self.data
        mj.mj_setState(m, d, self.start, self.spec)
        c, x = self.rec_ctrl, self.rec_xfrc
        for i in range(len(c)):
            d.ctrl[:] = c[i]
            d.xfrc_applied[:] = x[i]
            mj.mj_step(m, d)

    def single(self):
        env, cmd = self.env, self.commands
        env.reset()
        for k in range(self.steps):
            env.step(cmd[k])

    def with_fish(self):
        """The same loop with a virtual fish swimming beside the lure (the task advances and poses it each step)."""
        env, cmd = self.fish_env, self.commands
        env.reset()
        for k in range(self.steps):
            env.step(cmd[k])


def _batch(n: int, steps: int):
    """n physics-only twins (the same start and command script) in one batch; returns (batch, step-them function)."""
    import lurebot_sim
    from lurebot_sim.batch.physics import BatchPhysics
    from lurebot_sim.controllers.batch import BatchFirmware

    cmd = scripted_wheel_commands(steps)
    configs, nsub = [], []

    def twins():
        for i in range(n):
            env = lurebot_sim.load(seed=i, time_limit=float("inf"), initial_robot_pose=START)
            env.reset()
            configs.append(env.task.firmware.config)
            nsub.append(int(round(env.control_timestep() / env.physics.timestep())))
            yield env.physics
            del env
            if i % 16 == 15:
                gc.collect()

    bp = BatchPhysics(twins(), nthread=1, model_keys=[0] * n, n=n)
    fw = BatchFirmware(configs)
    fw.reset(bp.time.copy())
    left, right = np.repeat(cmd[:, :1], n, 1), np.repeat(cmd[:, 1:], n, 1)

    def run():
        for k in range(steps):
            fw.command(left[k], right[k], bp.time.copy())
            bp.step(nsub[0], fw)

    return bp, run


def _memory(n: int) -> dict:
    """Peak resident memory of a fresh process that builds and steps n batched twins, against one that does not."""
    code = f"""
import json, numpy as np
import lurebot_sim
from lurebot_sim.batch.physics import BatchPhysics
from lurebot_sim.controllers.batch import BatchFirmware
from lurebot_sim.controllers.firmware import FirmwareConfig
def rss(key='VmRSS:'):
    for line in open('/proc/self/status'):
        if line.startswith(key):
            return int(line.split()[1]) * 1024
e = lurebot_sim.load(seed=0, time_limit=float('inf')); e.reset()
bp = BatchPhysics([e.physics], nthread=1)
fw = BatchFirmware([FirmwareConfig()]); fw.reset(bp.time.copy()); fw.command(np.zeros(1), np.zeros(1), bp.time.copy())
bp.step(10, fw)  # every compiled kernel the probe calls is loaded before the baseline
base = rss()
import gc
def twins():
    for i in range({n}):
        env = lurebot_sim.load(seed=i, time_limit=float('inf')); env.reset(); yield env.physics
        del env
        if i % 16 == 15:
            gc.collect()
bp = BatchPhysics(twins(), nthread=1, model_keys=[0] * {n}, n={n})
fw = BatchFirmware([FirmwareConfig()] * {n}); fw.reset(bp.time.copy())
import gc; gc.collect()
bp.step(30, fw)
steady = rss()
peak = rss('VmHWM:')  # this process's own high-water mark (ru_maxrss would carry the parent's over exec)
print(json.dumps({{"base": base, "steady": steady, "peak": peak, "state_bytes": int(bp.batch.state[0].nbytes)}}))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    if out.returncode != 0:
        raise RuntimeError(f"memory probe failed: {out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _campaign(durations: tuple[float, float]) -> dict:
    """A slice of ``experiments/campaign_11h.toml``: its first batch (one worker's episodes) at two durations.

    The slope of the batch's CPU time against simulated time is the campaign's
    marginal cost, the intercept the batch's set-up; with one fresh process's
    start-up (imports, weights) per worker and for the driver, they project the
    whole campaign's CPU time. The first lockstep group also runs on the single
    path at the first duration, its episodes compared bit for bit.
    """
    from pathlib import Path

    from lurebot_sim.runner.conditions import _dli_bp_block_size
    from lurebot_sim.runner.config import load_experiment
    from lurebot_sim.runner.seeds import episode_seeds

    path = Path(__file__).resolve().parents[2] / "experiments" / "campaign_11h.toml"
    if not path.is_file():
        raise FileNotFoundError(f"the campaign's configuration is not here: {path}")
    exp = load_experiment(path)
    cond = exp["condition"]
    n_all, lockstep = int(cond["episodes"]), int(cond["lockstep"])
    per = min(_dli_bp_block_size(exp), n_all)  # the runner's block: one worker's batch
    seeds = episode_seeds(exp.seed, n_all)[:per]
    idx = list(range(per))
    out = {"episodes": n_all, "duration": float(cond["duration"]), "per_batch": per, "lockstep": lockstep,
           "batches": -(-n_all // per), "same": True}
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as a campaign worker (runner.executors.single_thread): the clock sees every cycle
    try:
        return _campaign_slices(exp, out, idx, seeds, per, lockstep, durations)
    finally:
        torch.set_num_threads(threads)


def _campaign_slices(exp, out, idx, seeds, per, lockstep, durations) -> dict:
    from lurebot_sim.batch.closed_loop import run_batch
    from lurebot_sim.runner.lockstep import run_lockstep

    run_batch(exp.with_overrides({"condition.duration": 1.0}), idx, seeds)  # first calls outside the clock
    cpu_b = []
    for d in durations:
        e = exp.with_overrides({"condition.duration": d})
        t = time.thread_time()
        batch = run_batch(e, idx, seeds)
        cpu_b.append(time.thread_time() - t)
        if d == durations[0]:
            single = run_lockstep(e, idx[:lockstep], seeds[:lockstep], [None] * lockstep)
            out["same"] = all(not isinstance(a, BaseException) and np.array_equal(a.positions, b.positions)
                              and np.array_equal(a.yaw, b.yaw)
                              and np.array_equal(a.extra["goal"], b.extra["goal"], equal_nan=True)
                              for a, b in zip(single, batch[:lockstep]))
    d1, span = durations[0], durations[1] - durations[0]
    out["marginal_batch"] = (cpu_b[1] - cpu_b[0]) / (per * span)        # CPU s per simulated s per episode
    out["setup_batch"] = cpu_b[0] - per * d1 * out["marginal_batch"]
    out["start"] = _process_start()
    out["cpu"] = out["batches"] * (out["setup_batch"] + per * out["duration"] * out["marginal_batch"]) \
        + (out["batches"] + 1) * out["start"]
    return out


def _process_start() -> float:
    """CPU seconds of a fresh process that imports what a campaign worker imports and loads the weights."""
    import resource

    code = ("import torch; torch.set_num_threads(1)\n"
            "import lurebot_sim.batch.closed_loop, lurebot_sim.runner.episodes\n"
            "from lurebot_sim.runner.closed_loop import load_network; load_network('default')\n")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, timeout=300)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def run(quick: bool = False) -> list[Row]:
    """Every row of the batched twin's figures in one run (about a minute and a half of CPU on an idle core)."""
    seconds = 1.0 if quick else 6.0
    repeats = 3 if quick else 7
    steps = int(round(seconds / constants.CONTROL_TIMESTEP))
    base = _Baselines(steps)
    rows: list[Row] = []

    # -- the single environment: env.step vs the baselines -----------------------------------------
    t_single, t_bare, t_replay, t_fish = [], [], [], []
    for _ in range(repeats):
        t_single.append(_cpu(base.single))
        t_bare.append(_cpu(base.bare))
        t_replay.append(_cpu(base.replay))
        t_fish.append(_cpu(base.with_fish))
    r_bare = statistics.median(a / b for a, b in zip(t_single, t_bare))
    r_fish = statistics.median(a / b for a, b in zip(t_fish, t_bare))
    r_replay = statistics.median(a / b for a, b in zip(t_single, t_replay))
    rtf_bare = seconds / statistics.median(t_bare)
    rtf_replay = seconds / statistics.median(t_replay)
    rtf_single = seconds / statistics.median(t_single)
    rows += [
        Row("bare mj_step real-time factor", rtf_bare, "x/core", "no magnet, no firmware (the project's floor)"),
        Row("replayed mj_step real-time factor", rtf_replay, "x/core", "the twin's own per-substep inputs: same "
            "trajectory, same contact work"),
        Row("single twin (env.step) real-time factor", rtf_single, "x/core", "control.Environment.step, scripted"),
        Row("env.step / bare mj_step", r_bare, "ratio", "paired, median (target <= 1.5)"),
        Row("env.step / replayed mj_step", r_replay, "ratio", "what Python adds to MuJoCo's own work"),
        Row("env.step with a virtual fish / bare mj_step", r_fish, "ratio", "the fish model and its drawn "
            "body posed every step (DLI-BP's task hooks)"),
    ]

    # -- the batch: aggregate rate vs N, against bare mj_step and the single twin, paired ---------
    sizes = SIZES if not quick else (1, 8, 64)
    _cpu(_batch(1, 10)[1])  # the compiled kernels loaded (or compiled, after an edit) outside the clock
    for n in sizes:
        tb, rb, rr, rs, same = [], [], [], [], True
        for _ in range(2 if quick or n >= 256 else (4 if n >= 64 else 3)):
            bp, run_n = _batch(n, steps)
            b = _cpu(run_n)
            same &= all(np.array_equal(bp.qpos[i], base.final) for i in range(n))
            a, r, s1 = _cpu(base.bare), _cpu(base.replay), _cpu(base.single)
            tb.append(b)
            rb.append(n * a / b)
            rr.append(n * r / b)
            rs.append(n * s1 / b)
            del bp, run_n
            gc.collect()
        rtf = n * seconds / statistics.median(tb)
        rows.append(Row(f"batch N={n}: aggregate real-time factor", rtf, "x/core",
                        f"{n} physics-only twins, one thread; every twin = the single twin bit for bit: {same}"))
        rows.append(Row(f"batch N={n}: throughput / bare mj_step", statistics.median(rb), "ratio",
                        "paired, median (target >= 0.8 at N >= 64)"))
        rows.append(Row(f"batch N={n}: throughput / replayed mj_step", statistics.median(rr), "ratio",
                        "against the same contact work"))
        rows.append(Row(f"batch N={n}: throughput / single twin", statistics.median(rs), "ratio",
                        "aggregate rate per core over env.step's"))

    # -- memory --------------------------------------------------------------------------------------
    n_mem = 64 if quick else 256
    mem = _memory(n_mem)
    peak = max(mem["peak"], mem["steady"])  # the kernel's high-water mark can lag the last reading
    rows.append(Row(f"peak memory per simulation at N={n_mem}", (peak - mem["base"]) / n_mem / 1024, "KiB",
                    "fresh process: peak RSS over one twin's, divided by N (includes the N twins set up and "
                    "dropped)"))
    rows.append(Row(f"resident memory per simulation at N={n_mem}", (mem["steady"] - mem["base"]) / n_mem / 1024,
                    "KiB", f"after set-up, stepping; the batch's state row is {mem['state_bytes']} B"))

    # -- the 11-hour campaign, projected from a slice of its own configuration ----------------------
    c = _campaign((2.0, 4.0) if quick else (8.0, 24.0))
    hours = c["episodes"] * c["duration"] / 3600
    rows += [
        Row("campaign: batch real-time factor (marginal)", 1.0 / c["marginal_batch"], "x/core",
            f"experiments/campaign_11h.toml, one batch of {c['per_batch']} episodes (lockstep {c['lockstep']}), "
            f"thread CPU slope between two durations; its first group = the single path bit for bit: {c['same']}"),
        Row("campaign: batch set-up per batch", c["setup_batch"], "CPU s", "twins compiled and reset, controllers"),
        Row("campaign: process start-up", c["start"], "CPU s", "a fresh worker: imports and weights"),
        Row("campaign: projected CPU", c["cpu"], "CPU s", f"{c['episodes']} x {c['duration']:g} s ({hours:g} h): "
            f"{c['batches']} batches + {c['batches'] + 1} process start-ups"),
        Row("campaign: projected wall on 2 idle cores", c["cpu"] / 2 / 60, "min",
            f"{c['batches']} batches on 2 workers, one a core (target <= 2.5)"),
    ]
    return rows
