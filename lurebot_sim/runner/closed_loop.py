"""DLI-BP episodes: the DLI + PID policy drives the MuJoCo twin while a virtual fish swims with the physical lure.

One control step (``env.control_timestep()``, the camera period): the policy
reads the observation (ground truth for DLI-BP; for DLI-BP-tracked the
environment is wrapped in :class:`~lurebot_sim.perception.wrapper.TrackedEnvironment`,
so the same loop sees the tracker's output) and returns wheel commands;
the environment runs firmware, wheels, magnet and water; the task advances the
fish, which sees the lure. Every step records the lure (role ``lure``), the
robot (role ``robot``) and the fish, the policy's goal and commands, and the
task's own per-sample record (:meth:`lurebot_sim.task.BiohybridPair.record`:
lure-robot offset, coupled, slipped; the task alone counts slips). Samples stream to the episode file in chunks so
that a campaign-length episode never sits whole in memory.
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from lurebot_sim.controllers.dli_behaviour import BehaviourConfig
from lurebot_sim.controllers.link import Link, LinkConfig, PoseDelay
from lurebot_sim.controllers.pid import PIDConfig
from lurebot_sim.controllers.policy import DLIPolicy
from lurebot_sim.fish import BurstCoastParams, VirtualFish
from lurebot_sim.task import RECORD_SHAPES, load
from lurebot_sim.trajectories import EpisodeWriter, Trajectories, read_trajectories

AGENTS = ("lure", "robot", "fish")
ROLES = {"lure": "lure", "robot": "robot", "fish": "fish"}

#: Per-sample diagnostics written as ``extra/<name>`` (scalars unless a shape is given): the policy's side,
#: the lure-goal error joining the two, and the twin's side (:data:`lurebot_sim.task.RECORD_SHAPES`).
EXTRA_SHAPES: dict[str, tuple[int, ...]] = {
    "goal": (2,),                  # the goal the PID is driving to, m (NaN before the first DLI goal)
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

#: Added in DLI-BP-tracked: what the tracker reported (x, y, heading), as the policy saw it.
TRACKED_SHAPES: dict[str, tuple[int, ...]] = {"tracked_lure": (3,), "tracked_robot": (3,), "tracked_fish": (3,)}


#: Set to stop the episodes running in this process's threads (a lockstep group interrupted by Ctrl-C):
#: each raises ``KeyboardInterrupt`` at its next control step, its partial file removed.
STOP = threading.Event()


class Unstable(RuntimeError):
    """The twin left the physically meaningful regime (NaN, MuJoCo warning, divergence); the message says how."""


def load_network(weights: str):
    """The DLI network of ``[dli] weights`` ("default": the shipped weights), on one compute thread."""
    from lurebot_sim.dli.model import load_weights  # torch: loaded only when a DLI runs
    from lurebot_sim.runner.executors import single_thread

    model = load_weights(None if weights == "default" else weights)
    single_thread()  # torch is loaded now; one thread per episode process
    return model


def make_policy(exp, seed: int, period: float, wheel_base: float, network=None, shared=None) -> DLIPolicy:
    """The DLI + PID policy for ``exp`` (``[dli]``, ``[pid]``), seeded for its DLI draws; with a ``[controller]``
    kind other than "pid", the DLI + that controller (:class:`~lurebot_sim.controllers.tracking.TrackingPolicy`,
    the same DLI draws for the same seed).

    ``period`` and ``wheel_base`` are the robot's (the twin's control timestep
    and wheel base). ``network``: the DLI (default: the ``[dli] weights``);
    ``shared``: what the predictor calls instead of the network itself (a
    :class:`~lurebot_sim.runner.lockstep.BatchedModel` view, which shares its
    calls with other episodes).
    """
    from lurebot_sim.dli.rollout import DLIPredictor

    dli = exp["dli"]
    network = network if network is not None else load_network(dli["weights"])
    rng = np.random.default_rng([seed, 1])
    predictor = DLIPredictor(network, var_coef=dli["var_coef"], seed=int(rng.integers(2**31)))
    if shared is not None:
        predictor.model = shared  # the predictor's network calls go through the shared batch
    behaviour = BehaviourConfig.from_table(behaviour_table(dli), dt=network.dt, frame_period=period)
    controller = exp.tables.get("controller") or {}
    if controller.get("kind", "pid") != "pid":
        from lurebot_sim.controllers.tracking import TrackerConfig, TrackingPolicy

        config = TrackerConfig.from_table(controller, period=period, wheel_base=wheel_base, dt=network.dt)
        return TrackingPolicy(predictor, config, behaviour=behaviour, seed=int(rng.integers(2**31)))
    pid = PIDConfig.from_table(exp["pid"], period=period, wheel_base=wheel_base)
    return DLIPolicy(predictor, pid=pid, behaviour=behaviour, seed=int(rng.integers(2**31)))


def behaviour_table(dli: dict) -> dict:
    """The behaviour's keys of a validated ``[dli]`` table (the rest, ``weights`` and ``batch``, are the runner's)."""
    from lurebot_sim.controllers.dli_behaviour import TABLE_BOUNDS

    return {k: v for k, v in dli.items() if k in TABLE_BOUNDS}


class _Recorder:
    """Collects samples in fixed-size chunks; hands full chunks to a sink (a file writer or a list)."""

    def __init__(self, chunk: int, sink, shapes):
        self.chunk = chunk
        self.sink = sink
        self.shapes = shapes
        self.n = 0
        self._alloc()

    def _alloc(self):
        c = self.chunk
        self.pos = np.full((c, len(AGENTS), 2), np.nan)
        self.yaw = np.full((c, len(AGENTS)), np.nan)
        self.extra = {k: np.full((c, *s), np.nan) for k, s in self.shapes.items()}
        self.k = 0

    def flush(self):
        if self.k:
            self.sink(self.pos[:self.k], self.yaw[:self.k], {k: v[:self.k] for k, v in self.extra.items()})
            self._alloc()

    def next_row(self) -> int:
        if self.k == self.chunk:
            self.flush()
        k = self.k
        self.k += 1
        self.n += 1
        return k


def _warning_names(physics) -> list[str]:
    import mujoco

    names = list(mujoco.mjtWarning.__members__)
    return [names[i] for i in range(min(len(names), len(physics.data.warning)))
            if physics.data.warning[i].number > 0]


def link_of(exp) -> LinkConfig:
    """The ``[link]`` table of ``exp`` (command delay, pose latency); the identity when the file has none."""
    tables = getattr(exp, "tables", exp)
    return LinkConfig.from_table(tables.get("link") or {})


def make_env(exp, seed: int, fish=None, tracked: bool = False):
    """The twin of ``exp`` (``[physics]`` overrides, a virtual fish of ``[fish]``), wrapped in perception if ``tracked``."""
    fish = fish if fish is not None else VirtualFish(params=BurstCoastParams.from_table(exp["fish"]))
    env = load(seed=seed, **exp["physics"], fish_driver=fish, time_limit=float("inf"))
    if tracked:
        from lurebot_sim.perception.wrapper import TrackedEnvironment  # OpenCV and the renderers: only when tracked

        env = TrackedEnvironment(env, seed=int(seed) % (2**31), **exp["perception"])
    return env


def run_closed_loop(exp, index: int, seed: int, path: str | Path | None = None, diverge_radius: float | None = None,
                    tracked: bool = False, metadata: dict[str, Any] | None = None, network=None, shared=None,
                    lockstep: int = 1, progress_file: Path | None = None) -> Trajectories:
    """Run one DLI-BP (or DLI-BP-tracked) episode; returns its Trajectories (read back from ``path`` if written).

    ``metadata``: the episode's record (condition, index, seed, config), written
    with it. ``network`` / ``shared``: see :func:`make_policy`. Raises
    :class:`Unstable` when the twin produces NaN, raises a MuJoCo warning, or
    sends the lure or robot farther than ``diverge_radius`` from the tank centre.
    """
    cond = exp["condition"]
    fish = VirtualFish(params=BurstCoastParams.from_table(exp["fish"]))
    env = make_env(exp, seed, fish=fish, tracked=tracked)
    physics = env.physics
    task = env.task
    period = env.control_timestep()
    n_steps = int(round(cond["duration"] / period))
    every = cond["record_every"]
    dt = every * period
    policy = make_policy(exp, seed, period, physics.wheel_base(), network=network, shared=shared)
    link = link_of(exp)
    if link.command_delay > 0:
        task.firmware = Link(task.firmware, link.command_delay)  # the task and the physics talk to it
    latency = PoseDelay(link.pose_latency) if link.pose_latency else None
    meta = dict(metadata or {})
    meta.update({"dt": dt, "control_rate_hz": 1.0 / period, "record_every": every,
                 "policy": policy.describe(),
                 "always_current_pos": exp["dli"]["always_current_pos"], "var_coef": exp["dli"]["var_coef"],
                 "physics_overrides": dict(exp["physics"]), "tracked": tracked,
                 "capture_radius_m": float(physics.capture_radius())})
    if not link.is_identity:
        meta["link"] = link.to_table()
    chunk = max(1, int(round(cond["chunk"] / dt)))
    shapes = {**EXTRA_SHAPES, **(TRACKED_SHAPES if tracked else {})}

    writer = None
    pieces: list[tuple] = []
    if path is not None:
        writer = EpisodeWriter(path, AGENTS, dt, ROLES, meta, yaw=True, extra=shapes)
        sink = lambda p, y, e: writer.append(p, y, e)  # noqa: E731
    else:
        sink = lambda p, y, e: pieces.append((p.copy(), y.copy(), {k: v.copy() for k, v in e.items()}))  # noqa: E731
    rec = _Recorder(chunk, sink, shapes)
    limit = diverge_radius if diverge_radius is not None else math.inf
    # A sweep checks every step (an unstable point should stop at once); a plain
    # run checks the recorded samples and the final state, which costs nothing extra.
    check_every_step = diverge_radius is not None or every > 1
    t_wall = time.perf_counter()
    t_cpu = time.thread_time()
    try:
        ts = env.reset()
        for step in range(n_steps):
            if STOP.is_set():
                raise KeyboardInterrupt("episode stopped (the command was interrupted)")
            action = policy(ts if latency is None else _delayed(latency, ts))
            if progress_file is not None and step % NOTE_EVERY == 0:
                _note(progress_file, step * period)
            if step % every == 0:
                _record(rec, physics, task, policy, action)
                if not check_every_step:
                    _check_row(rec, limit, step * period)
                if tracked:
                    k, obs = rec.k - 1, ts.observation
                    rec.extra["tracked_lure"][k] = obs["lure_pose"][:3]
                    rec.extra["tracked_robot"][k] = obs["robot_pose"][:3]
                    rec.extra["tracked_fish"][k] = obs["fish_pose"][:3]
            try:
                ts = env.step(action)
            except Exception as exc:
                if type(exc).__name__ == "PhysicsError":
                    raise Unstable(f"MuJoCo: {exc} at t = {step * period:.2f} s") from None
                raise
            # The task counts the slips; the record marks them on the last sample before the event.
            if task.slipped:
                rec.extra["slipped"][rec.k - 1] = 1.0
            elif task.recaptured:
                rec.extra["recaptured"][rec.k - 1] = 1.0
            if check_every_step or step == n_steps - 1:
                _check_state(physics, limit, (step + 1) * period)
        warnings = _warning_names(physics)
        if warnings:
            raise Unstable(f"MuJoCo warning(s) {warnings} during the episode")
        rec.flush()
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    finally:
        if tracked:
            env.close()  # its renderers hold GL contexts
    wall = time.perf_counter() - t_wall
    cpu = time.thread_time() - t_cpu
    counts = {"steps": n_steps}
    counts.update({f"policy_{k}": int(v) for k, v in policy.counts.items()})
    counts.update({f"fish_{k}": int(v) for k, v in fish.counts.items()})
    counts.update({k: int(v) for k, v in task.counts().items()})
    if tracked:
        counts.update({f"tracker_{k}": int(v) for k, v in env.counts.items()})
    # With K episodes side by side on one core, each episode's wall time is the group's.
    # The CPU time of this episode's own thread does not depend on what else runs on the machine.
    final = {"counts": counts, "wall_seconds": wall, "thread_cpu_seconds": cpu, "lockstep": lockstep,
             "real_time_factor": lockstep * cond["duration"] / wall if wall > 0 else None,
             "cpu_real_time_factor": cond["duration"] / cpu if cpu > 0 else None}
    if writer is not None:
        return read_trajectories(writer.close(final))
    meta.update(final)
    pos = np.concatenate([p for p, _, _ in pieces]) if pieces else np.zeros((0, 3, 2))
    yaw = np.concatenate([y for _, y, _ in pieces]) if pieces else np.zeros((0, 3))
    extra = {k: np.concatenate([e[k] for _, _, e in pieces]) for k in shapes} if pieces else {}
    return Trajectories(positions=pos, dt=dt, agents=AGENTS, yaw=yaw, roles=dict(ROLES), extra=extra, metadata=meta)


def _delayed(latency: PoseDelay, ts):
    """The time step with the observation of ``latency.k`` control steps ago (the first one before there are k)."""
    if ts.first():
        latency.reset()
    return ts._replace(observation=latency.push(ts.observation))


def _check_state(physics, limit, t):
    lx, ly = physics.lure_pose()[:2]
    rx, ry = physics.robot_pose()[:2]
    _check_xy(lx, ly, rx, ry, limit, t)


def _check_row(rec, limit, t):
    k = rec.k - 1
    (lx, ly), (rx, ry) = rec.pos[k, 0], rec.pos[k, 1]
    _check_xy(float(lx), float(ly), float(rx), float(ry), limit, t)


def _check_xy(lx, ly, rx, ry, limit, t):
    if not (math.isfinite(lx) and math.isfinite(ly) and math.isfinite(rx) and math.isfinite(ry)):
        raise Unstable(f"non-finite lure or robot position at t = {t:.2f} s")
    if math.hypot(lx, ly) > limit or math.hypot(rx, ry) > limit:
        raise Unstable(f"diverged: lure at {math.hypot(lx, ly):.3f} m, robot at {math.hypot(rx, ry):.3f} m "
                       f"from the centre (limit {limit} m) at t = {t:.2f} s")


#: Control steps between two progress notes (10 s of simulated time).
NOTE_EVERY = 300


def _note(path: Path, seconds: float) -> None:
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(f"{seconds:.1f}")
        tmp.replace(path)
    except OSError:  # progress is a courtesy; the episode must not fail for it
        pass


def _record(rec: _Recorder, physics, task, policy, action):
    k = rec.next_row()
    lure, robot, fish = physics.lure_pose(), physics.robot_pose(), physics.fish_pose()
    rec.pos[k, 0] = lure[:2]
    rec.pos[k, 1] = robot[:2]
    rec.pos[k, 2] = fish[:2]
    rec.yaw[k] = (lure[2], robot[2], fish[2])
    r = policy.record
    e = rec.extra
    gx, gy = r.get("goal_x", math.nan), r.get("goal_y", math.nan)
    e["goal"][k] = (gx, gy)
    e["desired_speed"][k] = r.get("desired_speed", math.nan)
    e["lure_goal_error"][k] = math.hypot(lure[0] - gx, lure[1] - gy)
    for key, value in task.record(physics).items():
        e[key][k] = value
    e["wheel_cmd"][k] = (action[0], action[1])
    for key in ("v_saturated", "w_saturated", "rotating", "dli_sample", "dli_goal_sent"):
        e[key][k] = r.get(key, math.nan)
