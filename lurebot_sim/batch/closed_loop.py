"""DLI-BP episodes N at a time: the closed loop of ``lurebot_sim.runner.closed_loop`` with every stage batched.

Each episode is set up exactly as the single path sets it up (its twin from
``make_env``, reset; its policy from ``make_policy``, for its seeds, configs and
generators), then its state moves into one :class:`~lurebot_sim.batch.physics.BatchPhysics`
and its controllers into the vectorised ones of ``lurebot_sim.controllers.batch``.
Per control step, for all episodes at once: observations from the batch state,
the DLI behaviour (the network called once per group per 0.12 s), the PID,
the record, the firmware command, the virtual fish (glides for all episodes
in numpy, each kick by its episode's own fish: ``lurebot_sim.batch.fish``), ten substeps of firmware + magnet +
``mj_step`` in MuJoCo's batch, then the slip bookkeeping and the checks.

The records are those of ``run_closed_loop`` for the same seeds, bit for bit,
when each group of episodes sharing the network here shares it there too (the
runner's lockstep group): a forward pass over K rows can differ in the last
bits from one over another number of rows, so the group is part of the
experiment (``[condition] lockstep``), as it is for the single path.
"""

from __future__ import annotations

import collections
import gc
import json
import math
import time
from typing import Any, Sequence

import numpy as np

from lurebot_sim.agents import AgentState
from lurebot_sim.batch.fish import BatchFish
from lurebot_sim.batch.physics import BatchPhysics
from lurebot_sim.controllers.batch import BatchBehaviour, BatchFirmware, BatchPID
from lurebot_sim.controllers.link import BatchLink

#: Per-sample extras this loop records (``run_closed_loop``'s EXTRA_SHAPES must hold exactly these).
RECORDED = ("goal", "desired_speed", "lure_goal_error", "lure_robot_offset", "lure_robot_distance", "coupled",
            "slipped", "recaptured", "wheel_cmd", "v_saturated", "w_saturated", "rotating", "dli_sample",
            "dli_goal_sent")


def run_batch(exp, indices: Sequence[int], seeds: Sequence[int], paths: Sequence | None = None,
              diverge_radius: float | None = None, metadata: Sequence[dict] | None = None, network=None,
              groups: Sequence | None = None, nthread: int = 1, progress_files: Sequence | None = None) -> list:
    """Run DLI-BP episodes ``indices`` (seeds ``seeds``) stepped together; returns one result per episode.

    Parameters
    ----------
    exp : the validated experiment, or one per episode (a sweep's points: physics,
        ``[pid]``, ``[dli]`` and ``[fish]`` may differ; duration, ``record_every``,
        ``chunk``, the weights and the DLI timing may not).
    paths : episode files to stream to (None: kept in memory), per episode.
    diverge_radius : as ``run_closed_loop`` (sweeps: every step checked).
    metadata : each episode's record (condition, index, seed, config), written with it.
    network : the DLI network (default: the ``[dli] weights``, loaded once).
    groups : which episodes share a network call (the same value), in episode
        order; default ``index // [condition] lockstep``, the runner's lockstep
        groups, which makes every episode the single path's bit for bit.
    nthread : threads of MuJoCo's batch pool (1 = this core; results do not depend on it).

    Returns
    -------
    Per episode its :class:`~lurebot_sim.trajectories.Trajectories` (read back
    from its file if written) or the exception that stopped it (an ``Unstable``
    twin, a bad command), as ``run_lockstep`` does; the other episodes go on.
    """
    from lurebot_sim.runner import closed_loop as single
    from lurebot_sim.trajectories import EpisodeWriter, Trajectories, read_trajectories

    n = len(indices)
    if n == 0:
        return []
    exps = list(exp) if isinstance(exp, (list, tuple)) else [exp] * n
    for name, value in (("experiments", exps), ("seeds", seeds)):
        if len(value) != n:
            raise ValueError(f"run_batch: {len(value)} {name} for {n} episodes")
    paths = list(paths) if paths is not None else [None] * n
    metadata = list(metadata) if metadata is not None else [{} for _ in range(n)]
    progress_files = list(progress_files) if progress_files is not None else [None] * n
    unknown = sorted(set(single.EXTRA_SHAPES) - set(RECORDED))
    if unknown:
        raise ValueError(f"run_batch does not record {unknown}, which the single path records; "
                         f"add them to lurebot_sim.batch.closed_loop")
    cond = exps[0]["condition"]
    for e in exps[1:]:
        for key in ("duration", "record_every", "chunk"):
            if e["condition"][key] != cond[key]:
                raise ValueError(f"the episodes of a batch share [condition] {key}; got {cond[key]!r} and "
                                 f"{e['condition'][key]!r}")
        if e["dli"]["weights"] != exps[0]["dli"]["weights"]:
            raise ValueError("the episodes of a batch share [dli] weights")
    if groups is None:
        groups = [int(i) // int(e["condition"].get("lockstep", 1)) for i, e in zip(indices, exps)]
    group_sizes = {g: list(groups).count(g) for g in set(groups)}
    network = network if network is not None else single.load_network(exps[0]["dli"]["weights"])

    # -- every episode set up by the single path, then moved into the batch -------------------------
    results: list[Any] = [None] * n
    policies, fishes, firmware, capture, periods, substeps = [], [], [], [], [], []
    t_wall, t_cpu = time.perf_counter(), time.thread_time()

    def twins():
        # One episode at a time, as the single path sets it up; only its state row and constants stay.
        from lurebot_sim.fish import BurstCoastParams, VirtualFish

        for j in range(n):
            fish = VirtualFish(params=BurstCoastParams.from_table(exps[j]["fish"]))
            env = single.make_env(exps[j], seeds[j], fish=fish)
            env.reset()
            period = env.control_timestep()
            policies.append(single.make_policy(exps[j], seeds[j], period, env.physics.wheel_base(),
                                               network=network))
            fishes.append(fish)
            firmware.append(env.task.firmware.config)
            capture.append(float(env.physics.capture_radius()))
            periods.append(period)
            substeps.append(int(round(period / env.physics.timestep())))
            yield env.physics
            del env
            if j % 16 == 15:
                gc.collect()  # a dropped twin holds reference cycles: free them as we go, not at the end

    keys = [json.dumps(e["physics"], sort_keys=True, default=str) for e in exps]
    physics = BatchPhysics(twins(), nthread=nthread, model_keys=keys, n=n)
    period, n_sub = periods[0], substeps[0]
    if any(p != period for p in periods) or any(k != n_sub for k in substeps):
        raise ValueError(f"the episodes of a batch share the control period and physics rate; got periods "
                         f"{sorted(set(periods))} s and {sorted(set(substeps))} substeps")
    fw = BatchFirmware(firmware)
    links = [single.link_of(e) for e in exps]  # [link]: command delay and pose latency, as the single path
    delays = np.array([lk.command_delay for lk in links])
    if delays.any():
        fw = BatchLink(fw, delays)
    latency = np.array([lk.pose_latency for lk in links])
    seen = collections.deque(maxlen=int(latency.max()) + 1)
    fw.reset(physics.time.copy())
    pid = BatchPID([p.pid.config for p in policies])
    if any(c.period != period for c in pid.configs):
        raise ValueError(f"the PID period must be the control period {period} s")
    behaviour = BatchBehaviour([p.behaviour.config for p in policies], [p.behaviour.predictor for p in policies],
                               [p.behaviour.rng for p in policies], groups=groups)
    descriptions = [p.describe() for p in policies]
    school = BatchFish(fishes, period)

    n_steps = int(round(cond["duration"] / period))
    every = cond["record_every"]
    dt = every * period
    # Chunks hand samples to the writers (whose row groups do not depend on them); no chunk needs more
    # rows than the episode has.
    chunk = min(max(1, int(round(cond["chunk"] / dt))), n_steps // every + 1)
    shapes = dict(single.EXTRA_SHAPES)
    writers: list[Any] = [None] * n
    pieces: list[list] = [[] for _ in range(n)]
    metas = []
    for j in range(n):
        meta = dict(metadata[j])
        meta.update({"dt": dt, "control_rate_hz": 1.0 / period, "record_every": every, "policy": descriptions[j],
                     "always_current_pos": exps[j]["dli"]["always_current_pos"],
                     "var_coef": exps[j]["dli"]["var_coef"], "physics_overrides": dict(exps[j]["physics"]),
                     "tracked": False, "capture_radius_m": capture[j]})
        if not links[j].is_identity:
            meta["link"] = links[j].to_table()
        metas.append(meta)
        if paths[j] is not None:
            writers[j] = EpisodeWriter(paths[j], single.AGENTS, dt, single.ROLES, meta, yaw=True, extra=shapes)
    rec = _BatchRecorder(n, chunk, shapes)

    def sink(j, p, y, e):
        if writers[j] is not None:
            writers[j].append(p, y, e)
        else:
            pieces[j].append((p.copy(), y.copy(), {k: v.copy() for k, v in e.items()}))

    def fail(j, exc):
        if results[j] is None:
            results[j] = exc
            physics.active[j] = False
            if writers[j] is not None:
                writers[j].abort()
                writers[j] = None

    limit = diverge_radius if diverge_radius is not None else math.inf
    check_every_step = diverge_radius is not None or every > 1
    active = physics.active
    obs = physics.observe()  # the state as the accessors read it: once per step, after the physics
    task_coupled = physics.coupled(obs["offset"])
    counts = {k: np.zeros(n, np.int64) for k in ("slips", "recaptures", "lure_lifted_steps")}
    from lurebot_sim.task.biohybrid import CONTROL_TIMESTEP, LIFT_THRESHOLD

    warn0 = physics.warnings()
    try:
        for step in range(n_steps):
            t_step = step * period
            lure, robot, fishp = obs["lure"], obs["robot"], obs["fish"]
            # -- the policy (DLIPolicy.__call__): behaviour, then the PID --------------------------
            s_lure, s_robot, s_fish = (lure, robot, fishp) if not latency.any() else \
                _latent(seen, latency, lure, robot, fishp)  # [link] pose_latency: what the controller sees
            b = behaviour.update(step * period, s_lure[:, :2], s_fish[:, :2], active)
            if behaviour.has_goal.any():
                pid.set_goal(behaviour.has_goal & active, behaviour.goal, behaviour.speed)
            out = pid.step(s_robot)
            left, right = out["left"], out["right"]
            if step % NOTE_EVERY == 0:
                for j in np.flatnonzero(active).tolist():
                    if progress_files[j] is not None:
                        single._note(progress_files[j], t_step)
            if step % every == 0:
                k = rec.next_row(sink, active)
                offset = obs["offset"]
                goal = np.where(behaviour.has_goal[:, None], behaviour.goal, math.nan)
                rec.pos[k, :, 0], rec.pos[k, :, 1], rec.pos[k, :, 2] = lure[:, :2], robot[:, :2], fishp[:, :2]
                rec.yaw[k, :, 0], rec.yaw[k, :, 1], rec.yaw[k, :, 2] = lure[:, 2], robot[:, 2], fishp[:, 2]
                e = rec.extra
                e["goal"][k] = goal
                e["desired_speed"][k] = np.where(behaviour.has_goal, behaviour.speed, math.nan)
                e["lure_goal_error"][k] = np.fromiter(map(math.hypot, (lure[:, 0] - goal[:, 0]).tolist(),
                                                          (lure[:, 1] - goal[:, 1]).tolist()), float, n)
                e["lure_robot_offset"][k] = offset
                e["lure_robot_distance"][k] = np.fromiter(map(math.hypot, offset[:, 0].tolist(),
                                                              offset[:, 1].tolist()), float, n)
                e["coupled"][k] = task_coupled.astype(float)
                e["slipped"][k] = 0.0
                e["recaptured"][k] = 0.0
                e["wheel_cmd"][k, :, 0], e["wheel_cmd"][k, :, 1] = left, right
                e["v_saturated"][k] = out["v_saturated"]
                e["w_saturated"][k] = out["w_saturated"]
                e["rotating"][k] = out["rotating"]
                e["dli_sample"][k] = b["sample"]
                e["dli_goal_sent"][k] = b["sent"]
                if not check_every_step:
                    for j, msg in _check_xy(lure, robot, limit, t_step, active):
                        fail(j, single.Unstable(msg))
            # -- the environment's step: task.before_step, Physics.step, task.after_step ----------
            bad = active & ~(np.isfinite(left) & np.isfinite(right))
            for j in np.flatnonzero(bad).tolist() if bad.any() else ():
                fail(j, ValueError(f"action must be finite; got {[float(left[j]), float(right[j])]}"))
            t_now = physics.time.copy()
            fw.command(left, right, t_now, mask=active.copy())
            vel = obs["lure_velocity"]
            t_fish = t_now + CONTROL_TIMESTEP
            fx, fy, fvx, fvy = school.advance(t_fish, lure, vel, np.flatnonzero(active),
                                              lambda j: _lure_state(lure[j], vel[j]), fail)
            ok, every = physics.pose_fishes(fx, fy, fvx, fvy, school.phi, school.qw, school.qz)
            for j in np.flatnonzero(active & ~ok).tolist() if not every else ():
                state = fishes[j].state(float(t_fish[j]))
                fail(j, ValueError(f"fish state must have finite (2,) position and velocity and a finite heading; "
                                   f"got position={state.position!r}, velocity={state.velocity!r}, "
                                   f"heading={state.heading!r}"))
            physics.step(n_sub, fw)
            for j in np.flatnonzero(~active & np.array([r is None for r in results])).tolist() \
                    if not active.all() else ():
                fail(j, single.Unstable(f"MuJoCo: {physics.errors[j]} at t = {t_step:.2f} s"))
            warn = physics.warnings()
            new = active & (warn > warn0).any(1)
            for j in np.flatnonzero(new).tolist() if new.any() else ():
                names = _warning_names(warn[j] > warn0[j])
                fail(j, single.Unstable(f"MuJoCo: Physics state is invalid. Warning(s) raised: {', '.join(names)} "
                                        f"at t = {t_step:.2f} s"))
            warn0 = warn
            obs = physics.observe()
            coupled = physics.coupled(obs["offset"])
            slipped = task_coupled & ~coupled
            recaptured = coupled & ~task_coupled
            counts["slips"] += slipped
            counts["recaptures"] += recaptured
            task_coupled = coupled
            counts["lure_lifted_steps"] += obs["lure_height"] > LIFT_THRESHOLD
            rec.mark(slipped & active, "slipped")
            rec.mark(recaptured & active & ~slipped, "recaptured")
            if check_every_step or step == n_steps - 1:
                for j, msg in _check_xy(obs["lure"], obs["robot"], limit, (step + 1) * period, active):
                    fail(j, single.Unstable(msg))
            if not active.any():
                break
        warn = physics.warnings()
        for j in np.flatnonzero(active & (warn > 0).any(1)).tolist():
            fail(j, single.Unstable(f"MuJoCo warning(s) {_warning_names(warn[j] > 0)} during the episode"))
        rec.flush(sink, active)
    except BaseException:
        for w in writers:
            if w is not None:
                w.abort()
        raise
    wall = time.perf_counter() - t_wall
    cpu = time.thread_time() - t_cpu
    duration = cond["duration"]
    for j in range(n):
        if results[j] is not None:
            continue
        c = {"steps": n_steps}
        c.update({f"policy_{k}": v for k, v in {**pid.counts_of(j), **behaviour.counts_of(j)}.items()})
        c.update({f"fish_{k}": int(v) for k, v in fishes[j].counts.items()})
        c.update({k: int(v[j]) for k, v in counts.items()})
        c.update({f"firmware_{k}": v for k, v in fw.counts_of(j).items()})
        share = cpu / n
        final = {"counts": c, "wall_seconds": wall, "thread_cpu_seconds": share, "lockstep": group_sizes[groups[j]],
                 "backend": "batch", "batch_size": n,
                 "real_time_factor": n * duration / wall if wall > 0 else None,
                 "cpu_real_time_factor": duration / share if share > 0 else None}
        if writers[j] is not None:
            results[j] = read_trajectories(writers[j].close(final))
            continue
        meta = metas[j]
        meta.update(final)
        ps = pieces[j]
        pos = np.concatenate([p for p, _, _ in ps]) if ps else np.zeros((0, 3, 2))
        yaw = np.concatenate([y for _, y, _ in ps]) if ps else np.zeros((0, 3))
        extra = {k: np.concatenate([e[k] for _, _, e in ps]) for k in shapes} if ps else {}
        results[j] = Trajectories(positions=pos, dt=dt, agents=single.AGENTS, yaw=yaw, roles=dict(single.ROLES),
                                  extra=extra, metadata=meta)
    return results


#: Control steps between two progress notes (as the single path).
NOTE_EVERY = 300


class _BatchRecorder:
    """The single path's chunked recorder with an episode axis: (chunk, n, ...) buffers, split on flush."""

    def __init__(self, n: int, chunk: int, shapes: dict):
        self.n, self.chunk, self.shapes = n, chunk, shapes
        self._alloc()

    def _alloc(self):
        c, n = self.chunk, self.n
        self.pos = np.full((c, n, 3, 2), np.nan)
        self.yaw = np.full((c, n, 3), np.nan)
        self.extra = {k: np.full((c, n, *s), np.nan) for k, s in self.shapes.items()}
        self.k = 0

    def next_row(self, sink, active) -> int:
        if self.k == self.chunk:
            self.flush(sink, active)
        self.k += 1
        return self.k - 1

    def mark(self, rows: np.ndarray, key: str) -> None:
        """A slip or re-capture belongs to the last recorded sample before it."""
        if rows.any() and self.k:
            self.extra[key][self.k - 1, rows] = 1.0

    def flush(self, sink, active) -> None:
        if self.k:
            k = self.k
            for j in np.flatnonzero(active).tolist():
                sink(j, self.pos[:k, j], self.yaw[:k, j], {name: v[:k, j] for name, v in self.extra.items()})
            self._alloc()


def _latent(seen, latency: np.ndarray, *poses):
    """The poses each episode's controller acts on: ``latency[j]`` control steps old (the first before there are)."""
    seen.append(tuple(p.copy() for p in poses))
    rows = np.arange(latency.size)
    at = np.maximum(len(seen) - 1 - latency, 0)
    return tuple(np.stack([s[i] for s in seen])[at, rows] for i in range(len(poses)))


def _lure_state(lure: np.ndarray, v: np.ndarray) -> AgentState:
    """``BiohybridPair.lure_state`` from the batch's lure pose and velocity."""
    x, y, yaw = lure.tolist()
    vx, vy = v.tolist()
    heading = math.atan2(vy, vx) if math.hypot(vx, vy) > 1e-3 else yaw
    return AgentState(np.array([x, y]), np.array([vx, vy]), heading)


def _check_xy(lure, robot, limit, t, active):
    """``run_closed_loop``'s position check for every active episode: (episode, message) of those that fail."""
    if np.isfinite(lure[:, :2]).all() and np.isfinite(robot[:, :2]).all() and (
            limit == math.inf or max(np.abs(lure[:, :2]).max(), np.abs(robot[:, :2]).max()) * 1.5 < limit):
        return []  # all finite, and inside the limit by far: |x|, |y| < limit / 1.5 (hypot <= sqrt 2 max |.|)
    out = []
    for j in np.flatnonzero(active).tolist():
        lx, ly, rx, ry = float(lure[j, 0]), float(lure[j, 1]), float(robot[j, 0]), float(robot[j, 1])
        if not (math.isfinite(lx) and math.isfinite(ly) and math.isfinite(rx) and math.isfinite(ry)):
            out.append((j, f"non-finite lure or robot position at t = {t:.2f} s"))
        elif math.hypot(lx, ly) > limit or math.hypot(rx, ry) > limit:
            out.append((j, f"diverged: lure at {math.hypot(lx, ly):.3f} m, robot at {math.hypot(rx, ry):.3f} m "
                           f"from the centre (limit {limit} m) at t = {t:.2f} s"))
    return out


def _warning_names(raised: np.ndarray) -> list[str]:
    import mujoco

    names = list(mujoco.mjtWarning.__members__)
    return [names[i] for i in range(min(len(names), raised.size)) if raised[i]]



def run_points(exps: Sequence, diverge_radius: float | None = None, nthread: int = 1, record=None) -> list[list]:
    """Every episode of several DLI-BP experiments (a sweep's points) in one batch; per experiment its results.

    Each experiment's episodes are those of running it alone on either backend
    (``run_episodes``): its own seeds (``[experiment] seed``, episode index) and
    metadata, each of its lockstep groups sharing the network calls of that
    group only. ``record(exp, index, seed)`` gives an episode's metadata (the
    runner passes its condition's record; default none). The lists hold, per
    episode, a Trajectories (in memory) or the exception that stopped it.
    """
    from lurebot_sim.runner.seeds import episode_seed

    flat, indices, seeds, metadata, groups, sizes = [], [], [], [], [], []
    for k, e in enumerate(exps):
        if e["condition"]["name"] != "dli_bp":
            raise ValueError(f"run_points runs DLI-BP points; point {k} has [condition] name "
                             f"{e['condition']['name']!r}")
        lockstep = int(e["condition"]["lockstep"])
        n = int(e["condition"]["episodes"])
        sizes.append(n)
        for i in range(n):
            s = episode_seed(e.seed, i)
            flat.append(e)
            indices.append(i)
            seeds.append(s)
            metadata.append(record(e, i, s) if record is not None else {})
            groups.append((k, i // lockstep))
    results = run_batch(flat, indices, seeds, diverge_radius=diverge_radius, metadata=metadata, groups=groups,
                        nthread=nthread)
    out, at = [], 0
    for n in sizes:
        out.append(results[at:at + n])
        at += n
    return out
