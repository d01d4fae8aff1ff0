"""Episodes of the five conditions, run in parallel and written to episode files.

:func:`run_condition` splits a condition into tasks (one episode each for the
conditions that step the twin or a fish; a fixed-size batch of episodes for
the DLI conditions, whose inference is batched across episodes), runs them on
an executor, and writes one file per episode as ``<condition>_<index>.parquet``.
Seeds derive from the experiment seed and the episode index only, so an
episode is the same whichever worker, engine or batch split runs it, and a
rerun skips the episodes whose files are already complete.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lurebot_sim import cliflags
from lurebot_sim.runner import budget
from lurebot_sim.runner.closed_loop import Unstable, note_files
from lurebot_sim.runner.conditions import CONDITIONS, Block
from lurebot_sim.runner.config import Experiment
from lurebot_sim.runner.executors import Executor, WorkerLost, make_executor, run_all, single_thread
from lurebot_sim.runner.manifest import prepare_episode_folder, remove_partials
from lurebot_sim.runner.seeds import episode_seed, episode_seeds

__all__ = ["Progress", "Task", "Unstable", "block_indices", "check_size", "check_weights", "episode_path", "episode_seeds",
           "plan_tasks", "progress_path", "run_block", "run_condition", "run_episode", "run_episodes", "run_task",
           "run_tasks"]


def episode_path(out_dir: Path, condition: str, index: int) -> Path:
    return Path(out_dir) / f"{condition}_{index:04d}.parquet"


def progress_path(out_dir: Path, condition: str, index: int) -> Path:
    """Where a running twin episode notes how many simulated seconds it has done (for the progress bar)."""
    return Path(out_dir) / ".progress" / f"{condition}_{index:04d}"


class Progress:
    """A tqdm bar in simulated seconds, advanced by finished tasks and by running episodes' progress files."""

    def __init__(self, total: float, desc: str, enabled: bool):
        self.bar = cliflags.bar(total, desc, enabled, "sim-s")
        self.done: dict[tuple, float] = {}
        self.watch: list[tuple[Path, str, int]] = []

    def expect(self, out_dir, condition, index):
        self.watch.append((Path(out_dir), condition, index))

    def finished(self, out_dir, condition, index, seconds):
        self.done[(str(out_dir), condition, index)] = seconds
        progress_path(out_dir, condition, index).unlink(missing_ok=True)
        self.refresh()

    def refresh(self):
        running = 0.0
        for d, c, i in self.watch:
            if (str(d), c, i) in self.done:
                continue
            try:
                running += float(progress_path(d, c, i).read_text() or 0.0)
            except (OSError, ValueError):
                pass
        self.bar.n = sum(self.done.values()) + running
        self.bar.refresh()

    def close(self):
        self.bar.close()

    def clean(self):
        """Remove the (then empty) progress folders."""
        for d in {d for d, _, _ in self.watch}:
            try:
                (d / ".progress").rmdir()
            except OSError:
                pass


# --------------------------------------------------------------------------- blocks, in this process


def check_weights(weights: str) -> None:
    """Fail early, in the calling process, when the DLI weights a run needs are missing (without importing torch)."""
    from lurebot_sim._paths import weights_path

    path = weights_path(weights)  # "default", a shipped name (dli_virtual) or a path
    if not Path(path).is_file():
        raise FileNotFoundError(f"[dli] weights: no DLI weights at {path} (train them with `lurebot-sim train-dli`, "
                                "or give a .safetensors path)")


def block_indices(exp: Experiment, indices: list[int]) -> list[list[int]]:
    """``indices`` grouped by the block they belong to (episode ``i`` is in block ``i // block_size``)."""
    b = CONDITIONS[exp.condition.name].block_size(exp)
    if b <= 1:
        return [[i] for i in indices]
    blocks: dict[int, list[int]] = {}
    for i in indices:
        blocks.setdefault(i // b, []).append(i)
    return list(blocks.values())


def run_block(exp: Experiment, wanted: list[int], out_dir: str | Path | None = None,
              diverge_radius: float | None = None) -> list:
    """Run the block holding episodes ``wanted`` (all of one block) in this process; returns their Trajectories.

    The whole block is simulated (its episodes share batched DLI calls) and the
    asked-for ones kept; with ``out_dir`` their files are written there. An
    episode's exception is raised (an :class:`Unstable` one first).
    """
    cond = CONDITIONS[exp.condition.name]
    size = max(1, cond.block_size(exp))
    number = wanted[0] // size
    n = exp.condition.episodes
    members = list(range(number * size, min((number + 1) * size, n))) if size > 1 else list(wanted)
    if not set(wanted) <= set(members):
        raise ValueError(f"episodes {wanted} are not all in block {number} of {cond.name} (blocks of {size})")
    results = cond.run(exp, _block(exp, cond, number, members, set(wanted), out_dir, diverge_radius))
    return _kept(members, results, wanted)


def _block(exp, cond, number, members, wanted, out_dir, diverge_radius) -> Block:
    seeds = [episode_seed(exp.seed, i) for i in members]
    out = Path(out_dir) if out_dir is not None else None
    keep = lambda i: out is not None and i in wanted  # noqa: E731
    return Block(number=number, indices=members, seeds=seeds,
                 paths=[episode_path(out, cond.name, i) if keep(i) else None for i in members],
                 metadata=[cond.record(exp, i, s) for i, s in zip(members, seeds)],
                 progress_files=[progress_path(out, cond.name, i) if keep(i) else None for i in members],
                 diverge_radius=diverge_radius)


def _kept(members, results, wanted):
    by_index = dict(zip(members, results))
    bad = [by_index[i] for i in wanted if isinstance(by_index[i], BaseException)]
    if bad:
        raise next((r for r in bad if isinstance(r, Unstable)), bad[0])
    return [by_index[i] for i in wanted]


def run_episodes(exp: Experiment, indices: list[int] | None = None, diverge_radius: float | None = None) -> list:
    """Episodes ``indices`` (default: all of ``[condition] episodes``) in this process, block by block; no files."""
    n = exp.condition.episodes
    indices = list(range(n)) if indices is None else list(indices)
    out = []
    for chunk in block_indices(exp, indices):
        out.extend(run_block(exp, chunk, diverge_radius=diverge_radius))
    return out


def run_episode(exp: Experiment, index: int, seed: int | None = None, path: str | Path | None = None,
                diverge_radius: float | None = None, progress_file: Path | None = None):
    """One episode on its own (a block of one, numbered by the episode), written to ``path`` if given.

    ``seed`` defaults to the episode's seed from the experiment seed. A batched
    DLI condition runs it as a batch of one, seeded as block ``index``; a
    DLI-BP episode as a lockstep group of one.
    """
    cond = CONDITIONS[exp.condition.name]
    seed = episode_seed(exp.seed, index) if seed is None else int(seed)
    block = Block(number=index, indices=[index], seeds=[seed], paths=[Path(path) if path is not None else None],
                  metadata=[cond.record(exp, index, seed)], progress_files=[progress_file],
                  diverge_radius=diverge_radius)
    return _kept([index], cond.run(exp, block), [index])[0]


# --------------------------------------------------------------------------- the parallel driver


@dataclass
class Task:
    """One unit of work for an executor: some episodes of one block of a condition, and where they go."""

    condition: str
    indices: list[int]
    out_dir: str
    exp: Experiment
    seconds: float  # simulated seconds

    @property
    def args(self) -> tuple:
        return (self.exp, self.indices, self.out_dir)


def plan_tasks(exp: Experiment, out_dir: str | Path, fresh: bool = False, log=print) -> list[Task]:
    """The tasks that write the episodes of ``exp`` missing from ``out_dir``, one per block.

    The folder is checked first (:func:`lurebot_sim.runner.manifest.prepare_episode_folder`):
    a folder of other settings is refused (``ManifestMismatch``), ``fresh``
    deletes its episodes, and only verified files count as done.
    """
    name, n = exp.condition.name, exp.condition.episodes
    out_dir = cliflags.writable_dir(out_dir)
    paths = [episode_path(out_dir, name, i) for i in range(n)]
    done = set(prepare_episode_folder(exp, out_dir, paths, fresh=fresh, log=log))
    todo = [i for i in range(n) if i not in done]
    return [Task(name, chunk, str(out_dir), exp, len(chunk) * exp.condition.duration)
            for chunk in block_indices(exp, todo)]


def run_tasks(tasks: list[Task], execution, executor: Executor | None = None,
              desc: str = "episodes", progress: bool | None = None, longest_first: bool = False,
              on_done=None) -> None:
    """Run ``tasks`` on ``executor`` (default: one made from ``execution``, an ``[execution]`` table), with a
    progress bar in simulated seconds.

    ``longest_first`` orders them by the condition's cost estimate, so the cores
    stay busy to the end; ``on_done(task, summaries)`` is called as each finishes.
    """
    if not tasks:
        return
    if longest_first:
        tasks = sorted(tasks, key=lambda t: -CONDITIONS[t.condition].cpu_cost * t.seconds)
    progress = execution.progress if progress is None else progress
    own = executor is None
    if own:
        executor = make_executor(execution.executor, execution.address, execution.workers)
    bar = Progress(sum(t.seconds for t in tasks), desc, progress)
    for t in tasks:
        for i in t.indices:
            bar.expect(t.out_dir, t.condition, i)

    def done(k, res):
        for r in res:
            bar.finished(tasks[k].out_dir, tasks[k].condition, r["index"], r["sim_seconds"])
        if on_done is not None:
            on_done(tasks[k], res)

    lost = []

    def gone(k, err):
        lost.append(f"{tasks[k].condition} episode(s) {tasks[k].indices}: {err}")

    try:
        run_all(executor, run_task, [t.args for t in tasks], on_result=done,
                on_tick=bar.refresh if progress else None, on_lost=gone)
    except KeyboardInterrupt:
        if own:
            executor.abort()  # workers stopped before their half-written files are removed
        own = False
        raise
    finally:
        bar.close()
        if own:
            executor.close()
        # Whatever stopped the run, only whole episode files stay: partial ones and progress notes go (with the
        # temporary file of a note a stopped worker was writing).
        for t in tasks:
            remove_partials(episode_path(Path(t.out_dir), t.condition, i) for i in t.indices)
            for i in t.indices:
                for f in note_files(progress_path(Path(t.out_dir), t.condition, i)):
                    f.unlink(missing_ok=True)
        bar.clean()
    if lost:
        raise WorkerLost("; ".join(lost) + "; the other episodes are written, rerun the same command to retry these")


def check_size(exps: list[Experiment], out_dir: str | Path | None, what: str) -> dict[str, float]:
    """The time, memory and disk of every episode of ``exps`` (:mod:`lurebot_sim.runner.budget`); raises
    :class:`~lurebot_sim.runner.budget.TooLarge` before any work when this machine cannot hold or finish them."""
    workers = exps[0].execution.workers or os.cpu_count() or 1
    # A typo's size (1e8 episodes) is refused on its CPU time alone, before its blocks are listed.
    cpu = budget.estimate([budget.Work(e.condition.name, e.condition.episodes * e.condition.duration)
                           for e in exps], 1)["cpu_seconds"]
    if cpu / workers > budget.MAX_WALL_SECONDS:
        raise budget.TooLarge(f"{what} is too large for this machine: it would need at least "
                              f"{budget.human_seconds(cpu / workers)} of wall time on {workers} core(s)")
    work = [budget.Work(e.condition.name, len(b) * e.condition.duration)
            for e in exps for b in block_indices(e, list(range(e.condition.episodes)))]
    return budget.check(work, workers, out_dir, what)


def run_condition(exp: Experiment, out_dir: str | Path, executor: Executor | None = None,
                  progress: bool | None = None, log=print, fresh: bool = False, on_done=None) -> list[Path]:
    """Run ``exp``'s condition: every episode written under ``out_dir``; returns the file paths in index order.

    A folder of other settings is refused (``ManifestMismatch``) unless ``fresh``, and a run this machine
    cannot hold or finish (:func:`check_size`) before anything is written.
    ``on_done(task, summaries)`` sees each block's episode summaries as it finishes (not those of episodes
    already written).
    """
    check_size([exp], out_dir, f"{exp.source}: {exp.condition.episodes} {exp.condition.name} "
                               f"episode(s) of {exp.condition.duration:g} s")
    out_dir = cliflags.writable_dir(out_dir)
    cond = CONDITIONS[exp.condition.name]
    n = exp.condition.episodes
    paths = [episode_path(out_dir, cond.name, i) for i in range(n)]
    tasks = plan_tasks(exp, out_dir, fresh=fresh, log=log)
    n_todo = sum(len(t.indices) for t in tasks)
    if n_todo < n:
        log(f"{cond.name}: {n - n_todo} of {n} episodes already written in {out_dir}, {n_todo} to run")
    if tasks and cond.dli:
        check_weights(exp.dli.weights)
    run_tasks(tasks, exp.execution, executor, desc=cond.label, progress=progress, on_done=on_done)
    return paths


def run_task(exp: Experiment, indices: list[int], out_dir: str) -> list[dict[str, Any]]:
    """Worker entry point: run the episodes ``indices`` (one block) of the validated experiment, write their files."""
    single_thread()
    t0 = time.perf_counter()
    out = [_summary(ep, i) for i, ep in zip(indices, run_block(exp, list(indices), out_dir=out_dir))]
    for s in out:
        s["wall_s"] = (time.perf_counter() - t0) / max(len(out), 1)
    return out


def _summary(ep, index):
    from lurebot_sim.runner.scores import episode_totals

    return {"index": index, "sim_seconds": float(ep.n_samples * ep.dt), "counts": dict(ep.metadata.get("counts", {})),
            "totals": episode_totals(ep) if "lure_goal_error" in ep.extra else None,
            "real_time_factor": ep.metadata.get("real_time_factor")}
