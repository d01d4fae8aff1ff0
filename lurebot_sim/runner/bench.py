"""Benchmark of the closed loop: DLI-BP episodes (DLI + PID + firmware + magnet + water + virtual fish, every sample
recorded) beside the physics-only episode (the same twin stepped with scripted wheel commands), per core and with
all cores, and what that means for re-simulating the 11-hour biohybrid campaign.

Each rate is given twice: against wall time (what a user waits) and against the
process's CPU time (what the loop costs; it does not move when other programs
share the cores).
"""

from __future__ import annotations

import statistics
import tempfile
import time


from lurebot_sim import constants
from lurebot_sim.timing import Row
from lurebot_sim.task.bench import Taping, scripted_wheel_commands

SECTION = "runner: DLI-BP closed loop vs physics-only episode"

#: The published biohybrid campaign's total length (s): the target is to re-simulate it in <= 5 minutes.
CAMPAIGN_SECONDS = 11 * 3600.0
TARGET_WALL_SECONDS = 300.0


def _weights():
    """The shipped weights, or a seeded untrained network of the same shape when they are not there."""
    from lurebot_sim.dli.model import default_weights_path

    if default_weights_path().is_file():
        return "default", "shipped weights"
    import torch

    from lurebot_sim.dli.model import save_weights
    from lurebot_sim.dli.network import Architecture, DLINet

    torch.manual_seed(0)
    tmp = tempfile.NamedTemporaryFile(suffix=".safetensors", delete=False).name
    save_weights(tmp, DLINet(Architecture()), dt=constants.ANALYSIS_DT, radius=constants.TANK_RADIUS, provenance={"source": "untrained, bench"})
    return tmp, "UNTRAINED network (no shipped weights found)"


def _exp(weights, duration, episodes=1, workers=1, lockstep=1):
    from lurebot_sim.runner.config import validate

    return validate({"experiment": {"kind": "episodes", "name": "bench", "seed": 99},
                     "condition": {"name": "dli_bp", "episodes": episodes, "duration": duration, "lockstep": lockstep},
                     "dli": {"weights": weights, "var_coef": 1.0},
                     "execution": {"workers": workers, "progress": False}})


def _timed(fn, repeats):
    """Medians of wall and process-CPU seconds over ``repeats`` calls after one warm-up."""
    fn()
    walls, cpus = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return statistics.median(walls), statistics.median(cpus)


def _warm(_):
    # Imports (MuJoCo, torch, the rooms) happen once per worker, before the clock starts.
    import torch  # noqa: F401

    import lurebot_sim.runner.closed_loop  # noqa: F401
    import lurebot_sim.task  # noqa: F401

    return True


def campaign_slice(weights: str, episodes: int, seconds: float, repeats: int) -> tuple[float, float, float]:
    """``episodes`` DLI-BP episodes of ``seconds`` in one lockstep batch (the campaign's worker runs 12 x
    1650 s this way, episode files written), beside MuJoCo alone stepping the same substeps with the same
    forces and contacts. Returns (loop CPU s, MuJoCo-alone CPU s, median of the paired ratios)."""
    from lurebot_sim.runner.closed_loop import run_episodes

    exp = _exp(weights, seconds, episodes=episodes, lockstep=episodes)
    seeds = [1234 + i for i in range(episodes)]

    def loop():
        with tempfile.TemporaryDirectory() as d:
            res = run_episodes(exp, list(range(episodes)), seeds, paths=[f"{d}/{i}.parquet" for i in range(episodes)])
        bad = [r for r in res if isinstance(r, BaseException)]
        if bad:
            raise bad[0]

    substeps = int(round(seconds / constants.CONTROL_TIMESTEP)) * 10 + 10
    with Taping(episodes, substeps) as taping:
        loop()
    taping.replay()  # compiles the replay before the clock starts
    a, b, r = [], [], []
    for _ in range(repeats):
        t = time.thread_time()
        loop()
        a.append(time.thread_time() - t)
        t = time.thread_time()
        taping.replay()
        b.append(time.thread_time() - t)
        r.append(a[-1] / b[-1])
    return statistics.median(a), statistics.median(b), statistics.median(r)


class Parts:
    """While active, the thread CPU seconds of the closed loop's parts are summed by name: ``plant`` (the
    twins' substeps: MuJoCo and the law), ``dli`` (the DLI network's calls: windows in, Gaussians out), ``fish`` (the
    virtual fish's kicks and glides). What the loop spends besides them is the rest (the behaviour's draw, the
    PID, the firmware's commands, the record, the files)."""

    def __init__(self):
        self.cpu = dict.fromkeys(("plant", "dli", "fish"), 0.0)
        self._inside = False  # a timed call within a timed call (predict_neighbours -> predict_groups) counts once

    def __enter__(self):
        from lurebot_sim.dli.model import DLIModel
        from lurebot_sim.task.twins import Twins

        timed = ((DLIModel, "predict_groups", "dli"), (DLIModel, "predict_neighbours", "dli"),
                 (Twins, "advance_fish", "fish"), (Twins, "step", "plant"))
        self._saved = [(cls, name, getattr(cls, name)) for cls, name, _ in timed]
        for (cls, name, part), (_, _, fn) in zip(timed, self._saved):
            setattr(cls, name, self._timed(fn, part))
        return self

    def _timed(self, fn, part):
        def timed(*args, **kwargs):
            if self._inside:
                return fn(*args, **kwargs)
            self._inside, t = True, time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                self.cpu[part] += time.thread_time() - t
                self._inside = False
        return timed

    def __exit__(self, *exc):
        for cls, name, fn in self._saved:
            setattr(cls, name, fn)


def _parts_of(weights: str, episodes: int, seconds: float) -> dict[str, float]:
    """:class:`Parts` of one lockstep batch of ``episodes`` x ``seconds`` (episode files written), with the rest."""
    from lurebot_sim.runner.closed_loop import run_episodes

    exp = _exp(weights, seconds, episodes=episodes, lockstep=episodes)
    with Parts() as parts, tempfile.TemporaryDirectory() as d:
        t = time.thread_time()
        run_episodes(exp, list(range(episodes)), [1234 + i for i in range(episodes)],
                     paths=[f"{d}/{i}.parquet" for i in range(episodes)])
        total = time.thread_time() - t
    return dict(parts.cpu, rest=total - sum(parts.cpu.values()))


def breakdown_rows(weights: str, episodes: int, short: float, long_: float, mj_short: float,
                   mj_long: float) -> list[Row]:
    """The loop's CPU per simulated second by part (:class:`Parts`; the difference of a ``long_`` and a ``short``
    slice, so the set-up drops out, as in the campaign's projection), each beside MuJoCo alone over the same
    substeps (``mj_short``, ``mj_long``: :func:`campaign_slice`'s, measured just before)."""
    a, b = _parts_of(weights, episodes, short), _parts_of(weights, episodes, long_)
    per = {k: b[k] - a[k] for k in a}
    mujoco, total = mj_long - mj_short, sum(per.values())
    what = {"plant": "the twins' substeps (MuJoCo and the law)", "dli": "the DLI network's calls",
            "fish": "the virtual fish", "rest": "the rest (behaviour draw, PID, firmware commands, record)"}
    rows = [Row(f"per simulated second, {what[k]} / MuJoCo alone", v / mujoco, "x",
                f"{v / total:.0%} of the loop's CPU; slices of {short:.0f} and {long_:.0f} s, one run each")
            for k, v in per.items()]
    return rows + [Row("per simulated second, the parts together / MuJoCo alone", total / mujoco, "x",
                       "one run of each slice (the batch row above: medians of paired runs)")]


def campaign_rows(weights: str, quick: bool) -> list[Row]:
    """The 11 h campaign's CPU beside MuJoCo alone, from two slices of its unit of work (a lockstep batch of
    episodes): their difference is the cost of simulated time, the short one's the set-up."""
    eps, short, long_, repeats = (4, 2.0, 10.0, 2) if quick else (12, 10.0, 60.0, 3)
    loop_s, mj_s, _ = campaign_slice(weights, eps, short, repeats)
    loop_l, mj_l, r_l = campaign_slice(weights, eps, long_, repeats)
    per_s_loop, per_s_mj = (loop_l - loop_s) / (long_ - short), (mj_l - mj_s) / (long_ - short)
    episode = 1650.0  # the campaign's episodes: 24 x 1650 s in two batches of 12
    batches = CAMPAIGN_SECONDS / (eps * episode)
    campaign = batches * (loop_s + per_s_loop * (episode - short))
    mujoco = batches * (mj_s + per_s_mj * (episode - short))
    return [
        Row(f"DLI-BP batch of {eps} / MuJoCo alone, per simulated second", per_s_loop / per_s_mj, "x",
            f"CPU; slices of {short:.0f} and {long_:.0f} s. MuJoCo alone: mj_step over the loop's taped substeps "
            "(the same forces, contacts and simulated time)"),
        Row(f"the {long_:.0f} s slice itself / MuJoCo alone", r_l, "x", "median of paired runs, set-up included"),
        Row("11 h campaign CPU / MuJoCo alone", campaign / mujoco, "x",
            f"projected: {campaign:.0f} vs {mujoco:.0f} CPU s (target <= 1.3)"),
        *breakdown_rows(weights, eps, short, long_, mj_s, mj_l),
    ]


def run(quick: bool = False) -> list[Row]:
    from lurebot_sim.task import load
    from lurebot_sim.runner.episodes import run_episode, run_task
    from lurebot_sim.runner.executors import LocalExecutor, default_workers, run_all, single_thread
    from lurebot_sim.runner.closed_loop import run_episodes

    single_thread()
    weights, note = _weights()
    seconds = 10.0 if quick else 60.0
    repeats = 2 if quick else 3
    group = 4
    n = int(round(seconds / constants.CONTROL_TIMESTEP))
    commands = scripted_wheel_commands(n)
    env = load(seed=0, time_limit=float("inf"), initial_robot_pose=(0.0, -0.1, 0.0))

    def physics_only():
        env.reset()
        for k in range(n):
            env.step(commands[k])

    one = _exp(weights, seconds)
    four = _exp(weights, seconds, lockstep=group)

    def dli_bp():
        run_episode(one, 0, 1234)

    def dli_bp_lockstep():
        res = run_episodes(four, list(range(group)), [1234 + i for i in range(group)])
        bad = [r for r in res if isinstance(r, BaseException)]
        if bad:
            raise bad[0]

    w_phys, c_phys = _timed(physics_only, repeats)
    w_bp, c_bp = _timed(dli_bp, repeats)
    w_ls, c_ls = _timed(dli_bp_lockstep, repeats)
    rows = [
        Row("physics-only episode, 1 core", seconds / w_phys, "x realtime",
            f"wall; {seconds / c_phys:.0f}x per CPU-second. Scripted commands through control.Environment.step, "
            f"{seconds:.0f} s"),
        Row("DLI-BP episode, 1 core", seconds / w_bp, "x realtime",
            f"wall; {seconds / c_bp:.0f}x per CPU-second. DLI at batch 1 + PID + twin + fish + recording; {note}"),
        Row(f"DLI-BP, {group} episodes in lockstep, 1 core", group * seconds / w_ls, "x realtime",
            f"wall; {group * seconds / c_ls:.0f}x per CPU-second. Batched DLI calls ([condition] lockstep = {group})"),
        Row("DLI-BP (lockstep) / physics-only cost", (c_ls / group) / c_phys, "x", "CPU seconds per simulated second"),
    ]
    rows += campaign_rows(weights, quick)

    # All cores: lockstep groups spread over one process per core, the pool warmed before timing.
    workers = default_workers()
    n_eps = group * workers
    exp_all = _exp(weights, seconds, episodes=n_eps, workers=workers, lockstep=group)
    with LocalExecutor(workers) as ex, tempfile.TemporaryDirectory() as d:
        run_all(ex, _warm, [(i,) for i in range(workers)])
        t0 = time.perf_counter()
        run_all(ex, run_task, [(exp_all, list(range(g * group, (g + 1) * group)), d) for g in range(workers)])
        wall = time.perf_counter() - t0
    rtf_all = n_eps * seconds / wall
    rows += [
        Row(f"DLI-BP, all {workers} cores", rtf_all, "x realtime",
            f"wall; {n_eps} episodes of {seconds:.0f} s in {workers} processes, episode files written"),
        Row("DLI-BP per core, all cores busy", rtf_all / workers, "x realtime", "target >= 66x with 2 cores"),
        Row("11 h campaign re-simulated", CAMPAIGN_SECONDS / rtf_all / 60.0, "min",
            f"at the all-cores wall rate; target <= {TARGET_WALL_SECONDS / 60:.0f} min"),
        Row("11 h campaign, from CPU cost", CAMPAIGN_SECONDS / (workers * group * seconds / c_ls) / 60.0, "min",
            f"lockstep CPU cost x {workers} cores: the wall time on a machine nobody else uses"),
    ]
    return rows
