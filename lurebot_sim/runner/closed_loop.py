"""DLI-BP episodes: the DLI and a lure controller drive the MuJoCo twin while virtual fish swim with the lures.

The closed loop exists once, for any number of episodes stepped together (one,
a lockstep group, a batch of a sweep's points): :func:`run_episodes`. Each
episode is set up as the dm_control environment sets it up
(:func:`lurebot_sim.task.load`, reset: the robots' and fish's start from the
episode's seed), then all episodes' robots, fish and physics run in one
vectorised loop. One control step (the camera period), for all at once:

1. what the controllers see: the true poses (DLI-BP), ``[link] pose_latency``
   control steps old, or the rendered cameras through the tracker
   (DLI-BP-tracked, :class:`~lurebot_sim.perception.pipeline.TrackedObserver`);
2. the DLI behaviour (one network call per DLI sample for all episodes, each
   lockstep group the bits of a call of its own) and the lure controller (BOBI's
   PID, compiled for all robots, or a path tracker) give the wheel commands;
3. the record: every agent's true pose, the controller's goal and commands, the
   plant's per-pair record; samples stream to the episode files in chunks, so a
   campaign-length episode never sits whole in memory;
4. the plant's step (:class:`~lurebot_sim.task.twins.Twins`): commands through
   the link to the firmware, the fish advance watching the lures, the physics
   substeps, the slips and re-captures.

An episode that goes unstable (NaN, a MuJoCo warning, a lure or robot beyond
``diverge_radius``) stops with :class:`Unstable`; the others go on.
"""

from __future__ import annotations

import gc
import json
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from lurebot_sim.controllers.policy import DLIPolicy
from lurebot_sim.fish import VirtualFish
from lurebot_sim.physics.firmware import Firmware
from lurebot_sim.physics.link import Link, PoseDelay
from lurebot_sim.task import RECORD_SHAPES, Twins, load
from lurebot_sim.trajectories import EpisodeWriter, Trajectories, read_trajectories

#: Per-sample diagnostics written as ``extra/<name>``, per pair (scalars unless a shape is given; an episode of
#: several pairs adds a pair axis after time): the controller's side, the lure-goal error joining the two, and
#: the plant's side (:data:`lurebot_sim.task.RECORD_SHAPES`).
EXTRA_SHAPES: dict[str, tuple[int, ...]] = {
    "goal": (2,),                  # the goal the controller is driving to, m (NaN before the first DLI goal)
    "desired_speed": (),           # the DLI's desired speed, m/s
    "lure_goal_error": (),         # |lure - goal|, m
    **RECORD_SHAPES,               # lure_robot_offset, lure_robot_distance, coupled, slipped, recaptured
    "wheel_cmd": (2,),             # [left, right] commands, m/s
    "v_saturated": (),
    "w_saturated": (),
    "rotating": (),
    "dli_sample": (),
    "dli_goal_sent": (),
}

#: Added in DLI-BP-tracked: what the tracker reported (x, y, heading), as the controller saw it.
TRACKED_SHAPES: dict[str, tuple[int, ...]] = {"tracked_lure": (3,), "tracked_robot": (3,), "tracked_fish": (3,)}

#: Control steps between two progress notes (10 s of simulated time).
NOTE_EVERY = 300


class Unstable(RuntimeError):
    """The twin left the physically meaningful regime (NaN, MuJoCo warning, divergence); the message says how."""


def agent_names(pairs: int, fish: int) -> tuple[tuple[str, ...], dict[str, str]]:
    """The episode file's agents and roles: each pair's lure and robot, then the fish. An agent alone of its kind
    is named by its role (the pair: ``lure``, ``robot``, ``fish``); several are numbered (``lure0``, ``lure1``...)."""
    def names(role, n):
        return [role] if n == 1 else [f"{role}{i}" for i in range(n)]

    lures, robots, fishes = names("lure", pairs), names("robot", pairs), names("fish", fish)
    agents = tuple(x for pair in zip(lures, robots) for x in pair) + tuple(fishes)
    roles = {a: r for r, group in (("lure", lures), ("robot", robots), ("fish", fishes)) for a in group}
    return agents, roles


def load_network(weights: str):
    """The DLI network of ``[dli] weights`` ("default": the shipped weights), on one compute thread."""
    from lurebot_sim.dli.model import load_weights  # torch: loaded only when a DLI runs
    from lurebot_sim.runner.executors import single_thread

    model = load_weights(None if weights == "default" else weights)
    single_thread()  # torch is loaded now; one thread per episode process
    return model


#: The DLI-BP conditions whose lure swims among ``[condition] fish`` virtual fish (the group rung of the gap
#: ladder); their DLI sees every fish (:class:`~lurebot_sim.controllers.policy.DLIPolicy` ``neighbours``).
GROUP_DLI = ("dli_bp_groups",)


def fish_count(exp) -> int:
    """The fish of an episode of ``exp``: ``[condition] fish`` among a ring behaviour's lure (``[lure]``) or a
    group condition's DLI lure (:data:`GROUP_DLI`), else one."""
    if getattr(exp, "lure", None) is not None or exp.condition.name in GROUP_DLI:
        return exp.condition.fish
    return 1


def fish_drivers(exp):
    """The virtual fish of an episode of ``exp`` (``[fish]``): one driver, or one per fish when there are several."""
    n = fish_count(exp)
    return VirtualFish(params=exp.fish) if n == 1 else [VirtualFish(params=exp.fish) for _ in range(n)]


def make_env(exp, seed: int, fish=None, tracked: bool = False):
    """The twin of ``exp`` (``[physics]`` overrides, ``[twin] arena``, the virtual fish of ``[fish]``), wrapped in
    perception if ``tracked``."""
    fish = fish if fish is not None else fish_drivers(exp)
    scene = {}
    if getattr(exp, "arena", None) is not None:
        scene["arena"] = exp.arena
    if fish_count(exp) != 1:
        scene["fish"] = fish_count(exp)
    env = load(seed=seed, **exp.physics, **scene, fish_driver=fish, time_limit=float("inf"))
    if tracked:
        from lurebot_sim.perception.wrapper import TrackedEnvironment  # OpenCV and the renderers: only when tracked

        env = TrackedEnvironment(env, seed=int(seed) % (2**31), **exp.perception.to_table())
    return env


def controller_parts(exp, seed: int, period: float, wheel_base: float, network, pair: int = 0) -> dict[str, Any]:
    """One robot's controller for ``exp`` (``[dli]``, ``[pid]``, ``[controller]``): its kind, its DLI predictor,
    its configurations and its behaviour's generator, seeded from the episode's ``seed`` (pair ``i`` > 0 of an
    episode from ``[seed, 1, i]``, pair 0 from ``[seed, 1]``)."""
    rng = np.random.default_rng([seed, 1] if pair == 0 else [seed, 1, pair])
    if getattr(exp, "lure", None) is not None:
        from lurebot_sim.controllers.ring_behaviours import with_period

        return {"kind": "ring", "law": replace(exp.pid, period=period, wheel_base=wheel_base),
                "behaviour": with_period(exp.lure, period), "rng": np.random.default_rng(int(rng.integers(2**31)))}
    from lurebot_sim.dli.rollout import DLIPredictor

    predictor = DLIPredictor(network, var_coef=exp.behaviour.var_coef, seed=int(rng.integers(2**31)))
    # Goals are sent inside the network's arena (a disc's wall, or a ring corridor's outer wall).
    behaviour = replace(exp.behaviour, dt=network.dt, frame_period=period, tank_radius=network.walls.outer)
    n_fish = fish_count(exp)
    if n_fish > 1 and exp.controller is not None:
        raise ValueError(f"[controller] {exp.controller.kind}: a DLI lure among {n_fish} fish runs BOBI's PID of "
                         "[pid]; leave [controller] out")
    if exp.controller is not None:
        law = replace(exp.controller, period=period, wheel_base=wheel_base, dt=network.dt)
    else:
        law = replace(exp.pid, period=period, wheel_base=wheel_base)
    return {"kind": "pid" if exp.controller is None else exp.controller.kind, "predictor": predictor, "law": law,
            "behaviour": behaviour, "rng": np.random.default_rng(int(rng.integers(2**31))),
            "neighbours": n_fish, "selection": exp.dli.selection}


def make_policy(parts: Sequence[dict[str, Any]], groups: Sequence | None = None):
    """The policy of every robot of ``parts`` (:func:`controller_parts`; one controller kind for all)."""
    kinds = {p["kind"] for p in parts}
    if len(kinds) != 1:
        raise ValueError(f"the robots stepped together share one controller kind; got {sorted(kinds)}")
    if kinds == {"ring"}:
        from lurebot_sim.controllers.ring_behaviours import RingPolicy

        return RingPolicy([p["behaviour"] for p in parts], pid=[p["law"] for p in parts],
                          rngs=[p["rng"] for p in parts])
    args = dict(rngs=[p["rng"] for p in parts], groups=groups, n=len(parts),
                behaviour=[p["behaviour"] for p in parts])
    if kinds == {"pid"}:
        seen = {(p.get("neighbours", 1), p.get("selection", "closest")) for p in parts}
        if len(seen) != 1:
            raise ValueError(f"the robots stepped together see the same number of fish; got {sorted(seen)}")
        k, selection = seen.pop()
        return DLIPolicy([p["predictor"] for p in parts], pid=[p["law"] for p in parts], neighbours=k,
                         selection=selection, **args)
    from lurebot_sim.controllers.tracking import TrackingPolicy

    return TrackingPolicy([p["predictor"] for p in parts], config=[p["law"] for p in parts], **args)


class _Recorder:
    """Chunks of samples of all episodes, (chunk, episode, ...) buffers, handed to each episode's sink on flush."""

    def __init__(self, n: int, chunk: int, n_agents: int, shapes: dict):
        self.n, self.chunk, self.n_agents, self.shapes = n, chunk, n_agents, shapes
        self._alloc()

    def _alloc(self):
        c, n = self.chunk, self.n
        self.pos = np.full((c, n, self.n_agents, 2), np.nan)
        self.yaw = np.full((c, n, self.n_agents), np.nan)
        self.extra = {k: np.full((c, n, *s), np.nan) for k, s in self.shapes.items()}
        self.k = 0

    def next_row(self, sink, active) -> int:
        if self.k == self.chunk:
            self.flush(sink, active)
        self.k += 1
        return self.k - 1

    def mark(self, rows: np.ndarray, key: str) -> None:
        """A slip or re-capture belongs to the last recorded sample before it (rows: (episodes,) or (episodes,
        pairs) bool)."""
        if rows.any() and self.k:
            self.extra[key][self.k - 1][rows] = 1.0

    def flush(self, sink, active) -> None:
        if self.k:
            k = self.k
            for j in np.flatnonzero(active).tolist():
                sink(j, self.pos[:k, j], self.yaw[:k, j], {name: v[:k, j] for name, v in self.extra.items()})
            self._alloc()


def run_closed_loop(exp, index: int, seed: int, path: str | Path | None = None, diverge_radius: float | None = None,
                    tracked: bool = False, metadata: dict[str, Any] | None = None, network=None,
                    progress_file: Path | None = None) -> Trajectories:
    """One DLI-BP (or DLI-BP-tracked) episode: :func:`run_episodes` of one; raises the episode's exception."""
    (out,) = run_episodes(exp, [index], [seed], paths=[path], diverge_radius=diverge_radius, tracked=tracked,
                          metadata=[metadata or {}], network=network, progress_files=[progress_file])
    if isinstance(out, BaseException):
        raise out
    return out


def run_episodes(exp, indices: Sequence[int], seeds: Sequence[int], paths: Sequence | None = None,
                 diverge_radius: float | None = None, tracked: bool = False, metadata: Sequence[dict] | None = None,
                 network=None, groups: Sequence | None = None, progress_files: Sequence | None = None,
                 modelled: bool = False) -> list:
    """DLI-BP episodes ``indices`` (seeds ``seeds``) stepped together; one result per episode.

    Parameters
    ----------
    exp : the validated experiment, or one per episode (a sweep's points: ``[physics]``, ``[pid]``,
        ``[controller]``, ``[dli]``, ``[fish]`` and ``[link]`` may differ; duration, ``record_every``,
        ``chunk``, the weights, the DLI timing and the controller kind may not).
    paths : episode files to stream to (None: kept in memory), per episode.
    diverge_radius : metres; a lure or robot beyond it stops its episode as :class:`Unstable` (sweeps: every
        step checked; otherwise the recorded samples and the last state).
    tracked : the controllers see the rendered cameras through the tracker (DLI-BP-tracked).
    modelled : the controllers see the true poses through the perception error model
        (:mod:`lurebot_sim.perception.error_model`, DLI-BP-modelled), which refuses settings it was not
        validated on; nothing is rendered.
    metadata : each episode's record (condition, index, seed, config), written with it.
    network : the DLI network (default: the ``[dli] weights``, loaded once).
    groups : which episodes share a network call (the same value), in episode order; default
        ``index // [condition] lockstep``, the runner's lockstep groups: an episode's numbers depend on its
        group (a forward pass over K rows can differ in the last bits from one over another number of rows),
        never on what else runs beside it.

    Returns
    -------
    Per episode its :class:`~lurebot_sim.trajectories.Trajectories` (read back from its file when a path was
    given) or the exception that stopped it (an :class:`Unstable` twin, a bad command).
    """
    n = len(indices)
    if n == 0:
        return []
    exps = list(exp) if isinstance(exp, (list, tuple)) else [exp] * n
    for name, value in (("experiments", exps), ("seeds", seeds)):
        if len(value) != n:
            raise ValueError(f"run_episodes: {len(value)} {name} for {n} episodes")
    paths = list(paths) if paths is not None else [None] * n
    metadata = list(metadata) if metadata is not None else [{} for _ in range(n)]
    progress_files = list(progress_files) if progress_files is not None else [None] * n
    cond = exps[0].condition
    for e in exps[1:]:
        for key in ("duration", "record_every", "chunk"):
            if getattr(e.condition, key) != getattr(cond, key):
                raise ValueError(f"the episodes stepped together share [condition] {key}; got "
                                 f"{getattr(cond, key)!r} and {getattr(e.condition, key)!r}")
        if e.dli.weights != exps[0].dli.weights:
            raise ValueError("the episodes stepped together share [dli] weights")
    if groups is None:
        groups = [int(i) // e.condition.lockstep for i, e in zip(indices, exps)]
    if tracked and modelled:
        raise ValueError("run_episodes: an episode is tracked (rendered) or modelled, not both")
    group_sizes = {g: list(groups).count(g) for g in set(groups)}
    ring = getattr(exps[0], "lure", None) is not None
    if any((getattr(e, "lure", None) is not None) != ring for e in exps):
        raise ValueError("the episodes stepped together are all ring behaviours ([lure]) or all DLI")
    if network is None and not ring:
        network = load_network(exps[0].dli.weights)

    # -- every episode set up as the dm_control environment sets it up ----------------------------------------
    t_wall, t_cpu = time.perf_counter(), time.thread_time()
    envs, observers, parts, physics = [], [], [], []
    for j in range(n):
        env = make_env(exps[j], seeds[j], tracked=tracked)
        ts = env.reset()
        if tracked:
            observers.append(env.observer)
            env = env._env  # the loop renders through the observer; the environment's own step is not used
        p = env.physics
        period = env.control_timestep()
        parts += [controller_parts(exps[j], seeds[j], period, p.wheel_base(), network, pair=i)
                  for i in range(p.n_pairs)]
        envs.append((env, ts))
        physics.append(p)
    p0 = physics[0]
    period, n_sub = envs[0][0].control_timestep(), int(round(envs[0][0].control_timestep() / p0.timestep()))
    for env, _ in envs:
        if env.control_timestep() != period or int(round(env.control_timestep() / env.physics.timestep())) != n_sub:
            raise ValueError("the episodes stepped together share the control period and the physics rate")
    pairs, n_fish = p0.n_pairs, p0.n_fish
    if modelled:
        from lurebot_sim.perception.error_model import ErrorModel, settings_of  # the perception room's model

        settings = [settings_of(e.perception.to_table(), "" if getattr(e, "arena", None) is None else str(e.arena),
                                e.physics, pairs, n_fish, 1.0 / period) for e in exps]
        error_model = ErrorModel.for_settings(settings[0])  # the shipped model fitted on these settings
        for s in settings[1:]:
            error_model.check(s)
        observers = [error_model.observer(pairs, n_fish, seed=[int(seeds[j]) % (2**31), 0x5EE]) for j in range(n)]
    links = [e.link for e in exps]
    firmware = Firmware([c for env, _ in envs for c in env.task.firmware.configs])
    firmware.reset(np.repeat([p.time() for p in physics], pairs))
    plant = firmware
    delays = np.repeat([lk.command_delay for lk in links], pairs)
    if delays.any():
        plant = Link(firmware, delays)
    twins = Twins(physics, plant, [env.task.fish_drivers for env, _ in envs], draw_bodies=tracked)
    twins.join([env.task.twins for env, _ in envs])
    latency = PoseDelay(np.repeat([lk.pose_latency for lk in links], pairs))
    policy = make_policy(parts, groups=np.repeat(groups, pairs).tolist())
    group_view = getattr(policy, "sees_group", False)
    del parts
    gc.collect()  # the set-up's reference cycles, freed now rather than in the loop

    n_steps = int(round(cond.duration / period))
    every = cond.record_every
    dt = every * period
    # Chunks hand samples to the writers (whose row groups do not depend on them); no chunk needs more rows
    # than the episode has.
    chunk = min(max(1, int(round(cond.chunk / dt))), n_steps // every + 1)
    pair_shape = (lambda s: s) if pairs == 1 else (lambda s: (pairs, *s))
    shapes = {k: pair_shape(s) for k, s in EXTRA_SHAPES.items()}
    if tracked or modelled:
        shapes.update({"tracked_lure": pair_shape((3,)), "tracked_robot": pair_shape((3,)),
                       "tracked_fish": (3,) if n_fish == 1 else (n_fish, 3)})
    agents, roles = agent_names(pairs, n_fish)
    results: list[Any] = [None] * n
    writers: list[Any] = [None] * n
    pieces: list[list] = [[] for _ in range(n)]
    metas = []
    for j in range(n):
        meta = dict(metadata[j])
        meta.update({"dt": dt, "control_rate_hz": 1.0 / period, "record_every": every,
                     "policy": policy.describe(j * pairs), "always_current_pos": exps[j].behaviour.always_current_pos,
                     "var_coef": exps[j].behaviour.var_coef, "physics_overrides": dict(exps[j].physics),
                     "tracked": tracked, "capture_radius_m": float(physics[j].capture_radius())})
        if modelled:
            v = error_model.validation
            meta["perception_model"] = {"modelled": True, **error_model.provenance,
                                        "validation": {k: v.get(k) for k in ("H_mean", "H_mean_se", "floor_p95_mean",
                                                                              "within_floor", "episodes", "seconds")}}
        if pairs > 1 or n_fish > 1:
            meta["agents"] = {"pairs": pairs, "fish": n_fish}
        if getattr(exps[j], "arena", None) is not None:  # the episode is measured in its own walls (Trajectories.walls)
            meta["arena"] = {**physics[j].walls().as_dict(), "method": "the twin's model"}
        if not links[j].is_identity:
            meta["link"] = links[j].to_table()
        metas.append(meta)
        if paths[j] is not None:
            writers[j] = EpisodeWriter(paths[j], agents, dt, roles, meta, yaw=True, extra=shapes)
    rec = _Recorder(n, chunk, len(agents), shapes)

    def sink(j, p, y, e):
        if writers[j] is not None:
            writers[j].append(p, y, e)
        else:
            pieces[j].append((p.copy(), y.copy(), {k: v.copy() for k, v in e.items()}))

    sims = twins.sims
    active = sims.active

    def fail(j, exc):
        if results[j] is None:
            results[j] = exc
            active[j] = False
            if writers[j] is not None:
                writers[j].abort()
                writers[j] = None

    limit = diverge_radius if diverge_radius is not None else math.inf
    check_every_step = diverge_radius is not None or every > 1
    counters = [p.data.ptr.warning.number for p in physics]
    warn0 = _warnings(counters)
    try:
        for step in range(n_steps):
            t_step = step * period
            state = twins.state
            lure, robot, fishp = state["lure"], state["robot"], state["fish"]
            # -- what the controllers see ------------------------------------------------------------------
            seen = (lure, robot, fishp)
            if tracked:
                seen = _tracked(observers, envs, state, pairs, n_fish, active)
            elif modelled:
                seen = _modelled(observers, state, pairs, n_fish, active)
            s_lure, s_robot, s_fish = latency.push(*seen) if latency.k.any() else seen
            robot_active = np.repeat(active, pairs)
            seen_fish = _group(s_fish, n, pairs, n_fish) if group_view else _neighbours(s_lure, s_fish, pairs, n_fish)
            action = policy.act(s_lure[:, :2], seen_fish, s_robot, robot_active)
            left, right = action[:, 0], action[:, 1]
            if step % NOTE_EVERY == 0:
                for j in np.flatnonzero(active).tolist():
                    if progress_files[j] is not None:
                        _note(progress_files[j], t_step)
            # -- the record ---------------------------------------------------------------------------------
            if step % every == 0:
                k = rec.next_row(sink, active)
                _record(rec, k, state, policy.record, twins.record(), action, pairs, n_fish)
                if tracked or modelled:
                    for key, value in zip(("tracked_lure", "tracked_robot", "tracked_fish"), seen):
                        rec.extra[key][k] = value[:, :3].reshape(n, *shapes[key])
                if not check_every_step:
                    for j, msg in _check_xy(lure, robot, limit, t_step, active, pairs):
                        fail(j, Unstable(msg))
            # -- the plant's step ---------------------------------------------------------------------------
            bad = robot_active & ~(np.isfinite(left) & np.isfinite(right))
            for j in np.unique(np.flatnonzero(bad) // pairs).tolist() if bad.any() else ():
                r = j * pairs
                fail(j, ValueError(f"action must be finite; got {[float(left[r]), float(right[r])]}"))
            twins.command(left, right, active.copy())
            if tracked:  # an estimator that predicts the robot from its commands is told them as they are sent
                for j in np.flatnonzero(active).tolist():
                    observers[j].command(left[j * pairs], right[j * pairs])
            twins.advance_fish(active, fail)
            twins.step(n_sub, active)
            warn = _warnings(counters)
            new = active & (warn > warn0).any(1)
            for j in np.flatnonzero(new).tolist() if new.any() else ():
                names = _warning_names(warn[j] > warn0[j])
                fail(j, Unstable(f"MuJoCo: Physics state is invalid. Warning(s) raised: {', '.join(names)} "
                                 f"at t = {t_step:.2f} s"))
            warn0 = warn
            state = twins.settle()
            # The plant counts the slips; the record marks them on the last sample before the event.
            pairwise = (lambda x: x) if pairs == 1 else (lambda x: x.reshape(n, pairs))
            rec.mark(pairwise(twins.slipped) & _rows(active, pairs), "slipped")
            rec.mark(pairwise(twins.recaptured & ~twins.slipped) & _rows(active, pairs), "recaptured")
            if check_every_step or step == n_steps - 1:
                for j, msg in _check_xy(state["lure"], state["robot"], limit, (step + 1) * period, active, pairs):
                    fail(j, Unstable(msg))
            if not active.any():
                break
        warn = _warnings(counters)
        for j in np.flatnonzero(active & (warn > 0).any(1)).tolist():
            fail(j, Unstable(f"MuJoCo warning(s) {_warning_names(warn[j] > 0)} during the episode"))
        rec.flush(sink, active)
    except BaseException:
        for w in writers:
            if w is not None:
                w.abort()
        raise
    finally:
        for obs in observers:
            obs.close()  # the renderers hold GL contexts
    wall = time.perf_counter() - t_wall
    cpu = time.thread_time() - t_cpu
    duration = cond.duration
    for j in range(n):
        if results[j] is not None:
            continue
        c = {"steps": n_steps}
        c.update({f"policy_{k}": v for k, v in _summed([policy.counts_of(j * pairs + i) for i in range(pairs)]).items()})
        c.update({f"fish_{k}": v for k, v in _summed([d.counts for d in twins.drivers[j] if d is not None]).items()})
        c.update(twins.counts_of(j))
        if tracked:
            c.update({f"tracker_{k}": int(v) for k, v in observers[j].counts.items()})
        if modelled:
            c.update({f"modelled_{k}": int(v) for k, v in observers[j].counts.items()})
        share = cpu / n
        final = {"counts": c, "wall_seconds": wall, "thread_cpu_seconds": share, "lockstep": group_sizes[groups[j]],
                 "real_time_factor": n * duration / wall if wall > 0 else None,
                 "cpu_real_time_factor": duration / share if share > 0 else None}
        if writers[j] is not None:
            results[j] = read_trajectories(writers[j].close(final))
            continue
        meta = metas[j]
        meta.update(final)
        ps = pieces[j]
        pos = np.concatenate([p for p, _, _ in ps]) if ps else np.zeros((0, len(agents), 2))
        yaw = np.concatenate([y for _, y, _ in ps]) if ps else np.zeros((0, len(agents)))
        extra = {k: np.concatenate([e[k] for _, _, e in ps]) for k in shapes} if ps else {}
        results[j] = Trajectories(positions=pos, dt=dt, agents=agents, yaw=yaw, roles=dict(roles), extra=extra,
                                  metadata=meta)
    return results


def _summed(counts: list[dict]) -> dict[str, int]:
    out: dict[str, int] = {}
    for c in counts:
        for k, v in c.items():
            out[k] = out.get(k, 0) + int(v)
    return out


def _rows(active: np.ndarray, pairs: int) -> np.ndarray:
    return active if pairs == 1 else np.repeat(active, pairs).reshape(-1, pairs)


def _neighbours(lure: np.ndarray, fish: np.ndarray, pairs: int, n_fish: int) -> np.ndarray:
    """Each robot's DLI neighbour: the fish of its episode nearest its lure (the pair's one fish)."""
    if n_fish == 1:
        return np.repeat(fish[:, :2], pairs, axis=0)
    n = fish.shape[0] // n_fish
    f = fish[:, :2].reshape(n, n_fish, 2)
    lu = lure[:, :2].reshape(n, pairs, 2)
    d = np.hypot(lu[:, :, None, 0] - f[:, None, :, 0], lu[:, :, None, 1] - f[:, None, :, 1])
    near = np.argmin(np.where(np.isnan(d), np.inf, d), axis=2)
    return f[np.arange(n)[:, None], near].reshape(-1, 2)


def _group(fish: np.ndarray, n: int, pairs: int, n_fish: int) -> np.ndarray:
    """Every fish of each robot's episode, (robots, fish, 2): what a ring behaviour sees."""
    f = fish[:, :2].reshape(n, 1, n_fish, 2)
    return np.broadcast_to(f, (n, pairs, n_fish, 2)).reshape(n * pairs, n_fish, 2)


def _record(rec: _Recorder, k: int, state, r: dict, plant: dict, action: np.ndarray, pairs: int, n_fish: int):
    """Sample ``k`` of every episode: the agents' true poses, the controller's goal and commands, the plant's record."""
    n = rec.n
    lure, robot, fish = state["lure"], state["robot"], state["fish"]
    pos, yaw = rec.pos[k], rec.yaw[k]
    m = 2 * pairs
    pos[:, 0:m:2], pos[:, 1:m:2] = lure[:, :2].reshape(n, pairs, 2), robot[:, :2].reshape(n, pairs, 2)
    yaw[:, 0:m:2], yaw[:, 1:m:2] = lure[:, 2].reshape(n, pairs), robot[:, 2].reshape(n, pairs)
    pos[:, m:] = fish[:, :2].reshape(n, n_fish, 2)
    yaw[:, m:] = fish[:, 2].reshape(n, n_fish)
    shape = (lambda a: a.reshape(n, *a.shape[1:])) if pairs == 1 else (lambda a: a.reshape(n, pairs, *a.shape[1:]))
    e = rec.extra
    goal = np.stack([r["goal_x"], r["goal_y"]], axis=1)
    e["goal"][k] = shape(goal)
    e["desired_speed"][k] = shape(r["desired_speed"])
    e["lure_goal_error"][k] = shape(np.fromiter(map(math.hypot, (lure[:, 0] - goal[:, 0]).tolist(),
                                                    (lure[:, 1] - goal[:, 1]).tolist()), float, goal.shape[0]))
    for key, value in plant.items():
        e[key][k] = shape(value)
    e["wheel_cmd"][k] = shape(action)
    for key in ("v_saturated", "w_saturated", "rotating", "dli_sample", "dli_goal_sent"):
        e[key][k] = shape(r[key])


class _Truth:
    """The part of a time step the tracked observer reads: the true observation (its fallback before a first fix)."""

    def __init__(self, observation):
        self.observation = observation


def _tracked(observers, envs, state, pairs, n_fish, active):
    """What the controllers see through each episode's cameras and tracker (the true state where not active)."""
    lure, robot, fish = (state[k].copy() for k in ("lure", "robot", "fish"))
    for j, (obs, (env, _)) in enumerate(zip(observers, envs)):
        if not active[j]:
            continue
        r, f = slice(j * pairs, (j + 1) * pairs), slice(j * n_fish, (j + 1) * n_fish)
        truth = {"robot_pose": state["robot"][r], "lure_pose": state["lure"][r],
                 "lure_velocity": state["lure_velocity"][r], "fish_pose": state["fish"][f],
                 "fish_velocity": env.physics.fish_velocity()}
        seen = obs(_Truth(truth))
        lure[r], robot[r], fish[f] = seen["lure_pose"], seen["robot_pose"], seen["fish_pose"]
    return lure, robot, fish


def _modelled(observers, state, pairs, n_fish, active):
    """What the controllers see through each episode's perception error model (the true state where not active)."""
    lure, robot, fish = (state[k].copy() for k in ("lure", "robot", "fish"))
    for j, obs in enumerate(observers):
        if not active[j]:
            continue
        r, f = slice(j * pairs, (j + 1) * pairs), slice(j * n_fish, (j + 1) * n_fish)
        lure[r], robot[r], fish[f] = obs(state["lure"][r][:, :3], state["robot"][r][:, :3], state["fish"][f][:, :3])
    return lure, robot, fish


def _warnings(counters: list[np.ndarray]) -> np.ndarray:
    """(episodes, mjNWARN) MuJoCo's warning counters, from each episode's view of them (``data.warning.number``)."""
    return np.array(counters, np.int64)


def _warning_names(raised: np.ndarray) -> list[str]:
    import mujoco

    names = list(mujoco.mjtWarning.__members__)
    return [names[i] for i in range(min(len(names), raised.size)) if raised[i]]


def _check_xy(lure, robot, limit, t, active, pairs):
    """The position check of every active episode: (episode, message) of those with a non-finite lure or robot,
    or one farther than ``limit`` from the centre."""
    if np.isfinite(lure[:, :2]).all() and np.isfinite(robot[:, :2]).all() and (
            limit == math.inf or max(np.abs(lure[:, :2]).max(), np.abs(robot[:, :2]).max()) * 1.5 < limit):
        return []  # all finite, and inside the limit by far: |x|, |y| < limit / 1.5 (hypot <= sqrt 2 max |.|)
    out = []
    for j in np.flatnonzero(active).tolist():
        for r in range(j * pairs, (j + 1) * pairs):
            lx, ly, rx, ry = float(lure[r, 0]), float(lure[r, 1]), float(robot[r, 0]), float(robot[r, 1])
            if not (math.isfinite(lx) and math.isfinite(ly) and math.isfinite(rx) and math.isfinite(ry)):
                out.append((j, f"non-finite lure or robot position at t = {t:.2f} s"))
                break
            if math.hypot(lx, ly) > limit or math.hypot(rx, ry) > limit:
                out.append((j, f"diverged: lure at {math.hypot(lx, ly):.3f} m, robot at {math.hypot(rx, ry):.3f} m "
                               f"from the centre (limit {limit} m) at t = {t:.2f} s"))
                break
    return out


def note_files(path) -> tuple[Path, Path]:
    """A progress note and the file it is written through (:func:`_note`): what a stopped run removes, since a worker
    stopped mid-write leaves the second."""
    path = Path(path)
    return path, path.with_name(path.name + ".tmp")


def _note(path: Path, seconds: float) -> None:
    path, tmp = note_files(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(f"{seconds:.1f}")
        tmp.replace(path)
    except OSError:  # progress is a courtesy; the episode must not fail for it
        pass


def run_points(exps: Sequence, diverge_radius: float | None = None, record=None) -> list[list]:
    """Every episode of several DLI-BP experiments (a sweep's points) stepped together; per experiment its results.

    Each experiment's episodes are those of running it alone: its own seeds (``[experiment] seed``, episode
    index) and metadata, each of its lockstep groups sharing the network calls of that group only.
    ``record(exp, index, seed)`` gives an episode's metadata (default none).
    """
    from lurebot_sim.runner.seeds import episode_seed

    flat, indices, seeds, metadata, groups, sizes = [], [], [], [], [], []
    for k, e in enumerate(exps):
        if e.condition.name != "dli_bp":
            raise ValueError(f"run_points runs DLI-BP points; point {k} has [condition] name {e.condition.name!r}")
        lockstep, n = e.condition.lockstep, e.condition.episodes
        sizes.append(n)
        for i in range(n):
            s = episode_seed(e.seed, i)
            flat.append(e)
            indices.append(i)
            seeds.append(s)
            metadata.append(record(e, i, s) if record is not None else {})
            groups.append(json.dumps([k, i // lockstep]))
    results = run_episodes(flat, indices, seeds, diverge_radius=diverge_radius, metadata=metadata, groups=groups)
    out, at = [], 0
    for n in sizes:
        out.append(results[at:at + n])
        at += n
    return out
