"""The conditions, each one object registered in one place: what its episodes are and how they run.

A :class:`Condition` names a kind of episode and says everything the runner
needs to know about it: how a block of its episodes runs (:attr:`Condition.run`),
how many episodes run together (:attr:`Condition.block_size`: a batched DLI
rollout, a lockstep group, else one), what an episode costs (:attr:`Condition.cpu_cost`,
CPU seconds per simulated second; the gap job starts the longest tasks first and
predicts its wall time; :mod:`lurebot_sim.runner.budget` refuses a run this machine
cannot finish or hold), what it records about itself (:meth:`Condition.record`), its rung
on the gap ladder and its tags. :data:`CONDITIONS` is the registry (in the
manner of dm_control's ``suite`` task registry); experiment files, ``run``, the
sweeps and the gap job all look conditions up there, so adding one is one
:meth:`Registry.add` call::

    CONDITIONS.add(Condition("my_pairs", "6 my pairs", run=my_run, dli=False))

A condition's ``run(exp, block)`` gets a :class:`Block` (its episodes' indices,
seeds, file paths and records) and returns one Trajectories per episode, in
order (or the exception an episode raised, when the others could go on); it
writes the file of every episode whose path is not None.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

from lurebot_sim.constants import ANALYSIS_DT
from lurebot_sim.fish import VirtualFish, simulate_fish
from lurebot_sim.runner.closed_loop import load_network, run_episodes
from lurebot_sim.runner.seeds import block_seed
from lurebot_sim.trajectories import write_trajectories


@dataclass
class Block:
    """Episodes a condition runs together: their indices, seeds, files (None: not written) and records."""

    number: int
    indices: list[int]
    seeds: list[int]
    paths: list[Path | None]
    metadata: list[dict[str, Any]]
    progress_files: list[Path | None] = field(default_factory=list)
    diverge_radius: float | None = None


def _one(exp) -> int:
    return 1


@dataclass(frozen=True)
class Condition:
    """One condition: its name, label, how a block of its episodes runs, its batching, cost and record.

    name : the ``[condition] name`` of experiment files.
    label : how reports name it ("4 DLI-BP": the number is its rung on the ladder).
    run : ``run(exp, block) -> list[Trajectories | BaseException]`` (see the module's docs).
    block_size : ``block_size(exp) -> int``, episodes simulated together; blocks are fixed
        by the episode index (episode ``i`` is in block ``i // size``), so that an
        episode's numbers never depend on how many workers run them.
    cpu_cost : CPU seconds per simulated second of one episode, measured (the predicted wall times, the
        gap job's order, the size check before a run).
    held_bytes : bytes of memory per simulated second of each episode of a block that the condition holds
        whole until the block ends (kinematic rollouts); 0 for conditions that stream to their files.
    file_bytes : bytes of episode file per simulated second (uncompressed columns: an upper bound).
    rung : its place on the gap ladder (None: not a rung).
    twin : it steps the MuJoCo twin (a robot, a lure and the physics diagnostics; a sweep may run it).
    dli : it needs the DLI weights (checked before any work).
    tags : free labels, for :meth:`Registry.tagged`.
    """

    name: str
    label: str
    run: Callable[..., list]
    block_size: Callable[[Any], int] = _one
    cpu_cost: float = 0.065
    held_bytes: float = 0.0
    file_bytes: float = 9.0e3
    rung: int | None = None
    twin: bool = False
    dli: bool = True
    tags: tuple[str, ...] = ()
    description: str = ""

    def record(self, exp, index: int, seed) -> dict[str, Any]:
        """What an episode file of this condition says about where it comes from."""
        return {"condition": self.name, "condition_label": self.label, "episode": index, "seed": seed,
                "experiment": exp.name, "config": exp.to_dict()}


class Registry:
    """Conditions by name, in registration order (the ladder's rungs in rung order)."""

    def __init__(self):
        self._conditions: dict[str, Condition] = {}

    def add(self, condition: Condition) -> Condition:
        if not isinstance(condition, Condition):
            raise TypeError(f"a condition must be a Condition; got {condition!r}")
        if condition.name in self._conditions:
            raise ValueError(f"condition {condition.name!r} is registered already")
        self._conditions[condition.name] = condition
        return condition

    def remove(self, name: str) -> Condition:
        return self._conditions.pop(name)

    def __getitem__(self, name: str) -> Condition:
        try:
            return self._conditions[name]
        except KeyError:
            raise KeyError(f"unknown condition {name!r}; known: {list(self._conditions)}") from None

    def __contains__(self, name) -> bool:
        return name in self._conditions

    def __iter__(self) -> Iterator[str]:
        return iter(self._conditions)

    def __len__(self) -> int:
        return len(self._conditions)

    def names(self) -> tuple[str, ...]:
        return tuple(self._conditions)

    def ladder(self, groups: bool = False) -> tuple[str, ...]:
        """The rungs of the gap ladder, in rung order: of pairs, or with ``groups`` of the group ladder (the
        conditions tagged ``"group"``: a lure among N − 1 fish)."""
        rungs = [c for c in self._conditions.values() if c.rung is not None and ("group" in c.tags) == groups]
        return tuple(c.name for c in sorted(rungs, key=lambda c: c.rung))

    def rungs(self) -> tuple[str, ...]:
        """Every rung of both ladders (pairs first)."""
        return self.ladder() + self.ladder(groups=True)

    def twin(self) -> tuple[str, ...]:
        """Conditions that step the twin (a sweep may run them)."""
        return tuple(n for n, c in self._conditions.items() if c.twin)

    def tagged(self, tag: str) -> tuple[str, ...]:
        return tuple(n for n, c in self._conditions.items() if tag in c.tags)


# --------------------------------------------------------------------------- the built-in conditions


def _write(exp, block: Block, episodes, seed_from_episode: bool = False) -> list:
    """Attach each episode's record and write the ones that have a path."""
    for j, ep in enumerate(episodes):
        meta = dict(block.metadata[j])
        if seed_from_episode:
            meta["seed"] = ep.metadata.get("seed")  # the rollout's own per-episode seed
        ep.metadata.update(meta)
        if block.paths[j] is not None:
            write_trajectories(block.paths[j], ep)
    return list(episodes)


def run_fish_pairs(exp, block: Block) -> list:
    """Pairs of burst-and-coast virtual fish, each episode from its own seed."""
    eps = [simulate_fish(n_fish=2, duration=exp.condition.duration, dt=ANALYSIS_DT, seed=s, params=exp.fish)
           for s in block.seeds]
    return _write(exp, block, eps)


def run_fish_groups(exp, block: Block) -> list:
    """Groups of ``[condition] fish`` burst-and-coast virtual fish, each episode from its own seed."""
    if exp.condition.fish < 2:
        raise ValueError(f"[condition] fish: a group of fish_groups needs at least 2 fish; got {exp.condition.fish}")
    eps = [simulate_fish(n_fish=exp.condition.fish, duration=exp.condition.duration, dt=ANALYSIS_DT, seed=s,
                         params=exp.fish)
           for s in block.seeds]
    return _write(exp, block, eps)


def _dli_block(exp, block: Block):
    if exp.behaviour.frames_per_call:
        raise ValueError(f"[dli] frames_per_call: the kinematic DLI conditions step at the network's dt; "
                         f"camera-frame timing applies to the robot only; got {exp.behaviour.frames_per_call}")
    return block_seed(exp.seed, block.number), load_network(exp.dli.weights), exp.condition.duration


def run_dli_sp(exp, block: Block) -> list:
    """DLI simulated pairs (``[dli] agents = 2``) or groups of ``[dli] agents``: one batched rollout per block."""
    from lurebot_sim.dli.rollout import simulate_dli_groups

    seed, model, duration = _dli_block(exp, block)
    eps = simulate_dli_groups(model, n_agents=exp.dli.agents, n_episodes=len(block.indices), duration=duration,
                              seed=seed, var_coef=exp.behaviour.var_coef, selection=exp.dli.selection)
    return _write(exp, block, eps, seed_from_episode=True)


def run_dli_ideal(exp, block: Block) -> list:
    """DLI-ideal: a DLI agent placed exactly where it says and a virtual fish, one batched rollout per block."""
    from lurebot_sim.dli.rollout import simulate_dli_with_fish

    seed, model, duration = _dli_block(exp, block)
    eps = simulate_dli_with_fish(lambda: VirtualFish(params=exp.fish), model, n_episodes=len(block.indices),
                                 duration=duration, seed=seed, var_coef=exp.behaviour.var_coef)
    return _write(exp, block, eps, seed_from_episode=True)


def same_walls(a, b) -> bool:
    """Whether two :class:`~lurebot_sim.walls.Walls` are one arena (radii within 0.1 mm)."""
    return math.isclose(a.outer, b.outer, abs_tol=1e-4) and math.isclose(a.inner, b.inner, abs_tol=1e-4)


def group_walls(exp, model=None, twin: bool = True):
    """The one arena of a lure among a group: the DLI's (``[dli] weights``, or ``model``) must be the fish's
    (``[fish]``) and, with ``twin``, the twin's (``[twin]``); a ValueError names the table that differs.
    Returns the walls (m)."""
    from lurebot_sim.physics.scene import arena_walls
    from lurebot_sim.walls import DISC

    if model is None:
        from lurebot_sim.dli.model import load_weights

        model = load_weights(None if exp.dli.weights == "default" else exp.dli.weights)
    fish = exp.fish.walls_m
    hint = ("a lure among a group runs in one arena (e.g. [dli] weights = \"dli_groups_pair\", [fish] preset = "
            "\"zebrafish_groups\", [twin] preset = \"plos2019\")")
    if not same_walls(fish, model.walls):
        raise ValueError(f"[dli] weights: the DLI's arena {model.walls} is not the fish's ([fish]: {fish}); {hint}")
    tank = arena_walls(exp.arena) or DISC
    if twin and not same_walls(tank, model.walls):
        raise ValueError(f"[twin] arena: the twin's arena {tank} is not the DLI's ({model.walls}); {hint}")
    return fish


def _group_fish(exp) -> None:
    if exp.condition.fish < 1:
        raise ValueError(f"[condition] fish: a DLI lure among a group needs at least 1 fish; got {exp.condition.fish}")


def run_dli_ideal_groups(exp, block: Block) -> list:
    """DLI-ideal in a group: one DLI agent placed exactly where it says among ``[condition] fish`` virtual fish,
    in the weights' arena, one batched rollout per block."""
    from lurebot_sim.dli.rollout import simulate_dli_with_fish

    seed, model, duration = _dli_block(exp, block)
    _group_fish(exp)
    group_walls(exp, model, twin=False)
    eps = simulate_dli_with_fish(lambda: VirtualFish(params=exp.fish), model, n_episodes=len(block.indices),
                                 duration=duration, seed=seed, var_coef=exp.behaviour.var_coef,
                                 n_fish=exp.condition.fish, selection=exp.dli.selection)
    return _write(exp, block, eps, seed_from_episode=True)


def run_dli_bp(exp, block: Block) -> list:
    """DLI-BP: the block's episodes stepped together (:func:`lurebot_sim.runner.closed_loop.run_episodes`), each
    lockstep group sharing its DLI calls. A block is one lockstep group, or with ``[execution] backend =
    "batch"`` ``batch_episodes`` of them: the same episodes either way, bit for bit."""
    return run_episodes(exp, block.indices, block.seeds, block.paths, diverge_radius=block.diverge_radius,
                        metadata=block.metadata, progress_files=block.progress_files or None)


def run_plos2019(exp, block: Block) -> list:
    """The 2019 ring corridor: a lure driven by a ring behaviour (``[lure]``: Despotic, Follower,
    Feedback-Initiative) through BOBI's PID and the twin's plant, among ``[condition] fish`` virtual fish; the
    block's episodes stepped together in the one closed loop."""
    return run_episodes(exp, block.indices, block.seeds, block.paths, diverge_radius=block.diverge_radius,
                        metadata=block.metadata, progress_files=block.progress_files or None)


def run_dli_bp_groups(exp, block: Block) -> list:
    """DLI-BP in a group: the closed loop of DLI-BP, one lure among ``[condition] fish`` virtual fish, the DLI
    seeing every fish, in one arena (the weights', the fish's and the twin's: checked first)."""
    model = load_network(exp.dli.weights)
    _group_fish(exp)
    group_walls(exp, model)
    return run_episodes(exp, block.indices, block.seeds, block.paths, diverge_radius=block.diverge_radius,
                        metadata=block.metadata, progress_files=block.progress_files or None, network=model)


def _dli_bp_block_size(exp) -> int:
    k = exp.condition.lockstep
    if exp.execution.backend == "batch":
        return k * -(-exp.execution.batch_episodes // k)
    return k


def run_dli_bp_tracked(exp, block: Block) -> list:
    """DLI-BP-tracked: as DLI-BP, the controllers seeing the rendered cameras through the tracker; one at a time."""
    return run_episodes(exp, block.indices, block.seeds, block.paths, diverge_radius=block.diverge_radius,
                        tracked=True, metadata=block.metadata, progress_files=block.progress_files or None,
                        groups=list(range(len(block.indices))))


def run_dli_bp_modelled(exp, block: Block) -> list:
    """DLI-BP-modelled: as DLI-BP, the controllers seeing the true poses through the perception error model fitted
    on DLI-BP-tracked episodes (:mod:`lurebot_sim.perception.error_model`; nothing rendered), in lockstep groups."""
    return run_episodes(exp, block.indices, block.seeds, block.paths, diverge_radius=block.diverge_radius,
                        modelled=True, metadata=block.metadata, progress_files=block.progress_files or None)


#: The registry of conditions.
CONDITIONS = Registry()

# CPU seconds per simulated second of one episode: process CPU of 4 episodes of 60 s per condition (the tracked
# one 2 x 60 s; the group ones in groups of 6 agents, the 2019 ring lure among 5 fish), stepped by the runner's
# block driver in one process with one torch thread, on the quiet 2-core development machine (load below 0.6),
# after a warm-up episode (docs/runner.md, "What a run costs"). A busy machine takes longer; blocks larger than 4
# episodes (the DLI's batches) cost less per episode.
# Memory and file sizes per simulated second: peak RSS of a 10-hour virtual fish pair over its samples (about
# 370 bytes a sample at 0.12 s), and the episode files' columns (30 Hz twin records, about 40 floats a sample).
_KINEMATIC = dict(held_bytes=370 / 0.12, file_bytes=1.0e3)

CONDITIONS.add(Condition(
    "fish_pairs", "1 fish pairs", run_fish_pairs, cpu_cost=2.2e-4, rung=1, dli=False, tags=("kinematic",), **_KINEMATIC,
    description="pairs of burst-and-coast virtual fish, the stand-in for real fish pairs"))
CONDITIONS.add(Condition(
    "fish_groups", "1 fish groups", run_fish_groups, cpu_cost=5.6e-4, rung=1, dli=False, tags=("kinematic", "group"),
    **_KINEMATIC, description="groups of burst-and-coast virtual fish ([condition] fish), e.g. the zebrafish of the "
    "ring corridor; rung 1 of the group ladder"))
CONDITIONS.add(Condition(
    "dli_sp", "2 DLI-SP", run_dli_sp, block_size=lambda exp: exp.dli.batch, cpu_cost=0.0014, rung=2,
    tags=("kinematic",), **_KINEMATIC, description="DLI simulated pairs: two DLI agents (or groups: [dli] agents)"))
CONDITIONS.add(Condition(
    "dli_ideal", "3 DLI-ideal", run_dli_ideal, block_size=lambda exp: exp.dli.batch, cpu_cost=0.0016, rung=3,
    tags=("kinematic",), **_KINEMATIC, description="a DLI agent placed exactly where it says, and a virtual fish"))
CONDITIONS.add(Condition(
    "dli_bp", "4 DLI-BP", run_dli_bp, block_size=_dli_bp_block_size, cpu_cost=0.0062, rung=4,
    twin=True, description="the DLI drives PID, firmware, wheels and magnet in the twin; the fish sees the lure"))
CONDITIONS.add(Condition(
    "plos2019", "2019 ring lure", run_plos2019, block_size=lambda exp: exp.condition.lockstep, cpu_cost=0.0062,
    twin=True, dli=False, tags=("ring",),
    description="the 2019 ring corridor: a lure behaviour of [lure] among [condition] fish virtual fish"))
CONDITIONS.add(Condition(
    "dli_ideal_groups", "3 DLI-ideal in a group", run_dli_ideal_groups, block_size=lambda exp: exp.dli.batch,
    cpu_cost=0.0025, rung=3, tags=("kinematic", "group"), **_KINEMATIC,
    description="a DLI agent placed exactly where it says among [condition] fish virtual fish (the group ladder)"))
CONDITIONS.add(Condition(
    "dli_bp_groups", "4 DLI-BP in a group", run_dli_bp_groups, block_size=_dli_bp_block_size, cpu_cost=0.0080,
    rung=4, twin=True, tags=("group",),
    description="the DLI drives one lure among [condition] fish virtual fish in the twin's arena (the group ladder)"))
CONDITIONS.add(Condition(
    "dli_bp_tracked", "5 DLI-BP-tracked", run_dli_bp_tracked, cpu_cost=0.11, rung=5, twin=True, tags=("rendered",),
    description="as DLI-BP, seen through the rendered cameras and the tracker"))
CONDITIONS.add(Condition(
    "dli_bp_modelled", "5m DLI-BP-modelled", run_dli_bp_modelled, block_size=_dli_bp_block_size, cpu_cost=0.011,
    rung=6, twin=True, tags=("modelled",),
    description="as DLI-BP-tracked, the cameras and the tracker replaced by the perception error model fitted on "
                "its episodes (validated settings only)"))
