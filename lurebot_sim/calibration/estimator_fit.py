"""The state estimator's noises fitted on tracked twin episodes, where the truth is known.

:func:`record` runs short DLI-BP-tracked episodes of an experiment file (the
cameras rendered, tracked, the controller on the tracker's poses, as in the runner's
tracked condition) and keeps every frame the tracker handed over with the twin's
true state at that frame's time. :func:`fit` then chooses the
:class:`~lurebot_sim.perception.estimator.EstimatorConfig` noises that minimise the
estimate's position error against the truth (root mean square over frames,
identities and episodes, the robot, lure and fish each weighted by its own
frames), by coordinate descent over a logarithmic grid of each noise in turn, the
recorded frames replayed through the filter at each point, starting from the
experiment's own ``[perception] estimator_settings`` (with the lure's coupling,
``sigma_coupled`` > 0, its two noises are fitted too).

    lurebot-sim fit-estimator experiments/dli_bp_best.toml --episodes 2 --duration 60
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import replace

import numpy as np

from lurebot_sim.perception.estimator import EstimatorConfig, replay

#: The noises fitted, each searched over its value × these factors (coordinate descent, a few rounds).
FITTED = ("q_robot", "q_lure", "q_fish", "sigma_pos", "sigma_merged", "sigma_robot")
#: Fitted too where the start has the lure's dynamics on (``sigma_coupled`` > 0).
FITTED_COUPLED = ("sigma_coupled", "sigma_coupled_v")
FACTORS = (0.1, 0.25, 0.5, 1.0, 2.0, 4.0, 10.0)


class _Recorder:
    """An estimator that estimates nothing: it keeps each frame and hands it on unchanged."""

    def __init__(self):
        self.frames = []

    def step(self, tracked):
        self.frames.append(tracked)
        return tracked


def record(experiment, episodes: int = 2, duration: float = 60.0, seed: int | None = None) -> list[dict]:
    """Tracked episodes of ``experiment`` (a path or a validated experiment): per episode ``frames`` (the
    tracker's :class:`TrackedPoses`, in order) and ``truth`` (robot (T, 3), poses (T, 2, 3), velocities
    (T, 2, 2): the twin's state at each frame's time)."""
    from lurebot_sim.perception.wrapper import TrackedEnvironment
    from lurebot_sim.runner.closed_loop import controller_parts, load_network, make_env, make_policy
    from lurebot_sim.runner.config import load_experiment
    from lurebot_sim.runner.seeds import episode_seed

    exp = load_experiment(experiment) if not hasattr(experiment, "condition") else experiment
    if episodes < 1 or not duration > 0:
        raise ValueError(f"need at least one episode of positive duration; got {episodes} x {duration!r} s")
    network = load_network(exp.dli.weights)
    root = exp.experiment.seed if seed is None else seed
    out = []
    for k in range(episodes):
        s = episode_seed(root, k)
        rec = _Recorder()
        env = TrackedEnvironment(make_env(exp, s), seed=int(s) % (2**31), **exp.perception.to_table())
        env.observer.estimator = rec
        period = env.control_timestep()
        policy = make_policy([controller_parts(exp, s, period, env.physics.wheel_base(), network)])
        truth = {}
        ts = env.reset()
        for _ in range(int(round(duration / period))):
            o = ts.observation.truth
            truth[round(float(env.physics.data.time) / period)] = (
                np.asarray(o["robot_pose"], float).reshape(3),
                np.stack([np.asarray(o["lure_pose"], float).reshape(3), np.asarray(o["fish_pose"], float).reshape(3)]),
                np.stack([np.asarray(o["lure_velocity"], float).reshape(-1)[:2],
                          np.asarray(o["fish_velocity"], float).reshape(-1)[:2]]))
            ts = env.step(policy(ts))
        env.close()
        frames = [f for f in rec.frames if round(f.t / period) in truth]
        rows = [truth[round(f.t / period)] for f in frames]
        out.append({"frames": frames, "truth": {"robot": np.array([r[0] for r in rows]),
                                                "poses": np.array([r[1] for r in rows]),
                                                "velocities": np.array([r[2] for r in rows])},
                    "seed": int(s)})
    return out


def errors(episodes: list[dict], config: EstimatorConfig | None, measured: bool = False) -> dict[str, float]:
    """Root-mean-square position (m) and velocity (m/s) errors of the robot, lure and fish against the truth,
    for the filter of ``config`` (None: the tracker's poses and backward-difference velocities as they are).
    The first second of each episode (the filter's start) is left out; ``measured``: only the frames where
    the tracker measured the identity (for the robot: its LEDs were seen)."""
    sq = {k: [] for k in ("robot", "lure", "fish", "lure_v", "fish_v")}
    for ep in episodes:
        frames, truth = ep["frames"], ep["truth"]
        if config is None:
            est = {"robot": np.array([f.robot_pose for f in frames]), "poses": np.array([f.poses for f in frames]),
                   "velocities": np.array([f.velocities for f in frames])}
        else:
            est = replay(frames, config, n_targets=truth["poses"].shape[1])
        t = np.array([f.t for f in frames])
        keep = t >= t[0] + 1.0
        seen = {"robot": np.array([f.robot_measured for f in frames]),
                "lure": np.array([f.measured[0] for f in frames]),
                "fish": np.array([f.measured[1] for f in frames])}
        seen["lure_v"], seen["fish_v"] = seen["lure"], seen["fish"]
        d = {"robot": est["robot"][:, :2] - truth["robot"][:, :2],
             "lure": est["poses"][:, 0, :2] - truth["poses"][:, 0, :2],
             "fish": est["poses"][:, 1, :2] - truth["poses"][:, 1, :2],
             "lure_v": est["velocities"][:, 0] - truth["velocities"][:, 0],
             "fish_v": est["velocities"][:, 1] - truth["velocities"][:, 1]}
        for k, v in d.items():
            rows = keep & seen[k] if measured else keep
            sq[k].append(np.sum(v[rows] ** 2, axis=1))
    out = {}
    for k, v in sq.items():
        v = np.concatenate(v)
        out[k] = float(np.sqrt(np.nanmean(v)))
    return out


def _objective(e: dict[str, float]) -> float:
    return math.sqrt((e["robot"] ** 2 + e["lure"] ** 2 + e["fish"] ** 2) / 3.0)


def fitted_names(config: EstimatorConfig) -> tuple[str, ...]:
    """The noises :func:`fit` searches from ``config``: the lure's coupling too when it is on."""
    return FITTED + (FITTED_COUPLED if config.sigma_coupled > 0 else ())


def start_config(exp) -> EstimatorConfig:
    """The fit's start: the experiment's own ``[perception] estimator_settings`` (the defaults where it has none).
    A filter told the robot's commands (``command_accel`` > 0) is refused: the recorded frames hold no commands."""
    config = EstimatorConfig.from_table(dict(exp.perception.estimator_settings or {}))
    if config.command_accel > 0.0:
        raise ValueError(f"fit-estimator replays recorded frames, which hold no wheel commands: it cannot fit a "
                         f"filter told them (estimator_settings command_accel = {config.command_accel}); fit with "
                         f"command_accel = 0 and set it afterwards")
    return config


def fit(episodes: list[dict], start: EstimatorConfig | None = None, rounds: int = 2,
        names=None, factors=FACTORS) -> tuple[EstimatorConfig, dict]:
    """The noises of ``names`` that minimise the position RMSE (mean square of robot, lure and fish) over the
    frames where the tracker measured each (a frame where it lost the fish scores its coasting, not the
    noises: the tracker's mask ends 4 mm inside the wall, docs/perception.md, "State estimation"), by
    coordinate descent from ``start`` over ``value × factors``; returns the config and a report."""
    cfg = start or EstimatorConfig()
    names = fitted_names(cfg) if names is None else names
    best = _objective(errors(episodes, cfg, measured=True))
    trail = [{"config": {k: getattr(cfg, k) for k in names}, "rmse_m": best}]
    for _ in range(rounds):
        moved = False
        for name in names:
            v0 = getattr(cfg, name)
            for f in factors:
                if f == 1.0:
                    continue
                try:
                    c = replace(cfg, **{name: v0 * f})
                except ValueError:
                    continue  # outside the key's bound
                e = _objective(errors(episodes, c, measured=True))
                if e < best - 1e-9:
                    best, cfg, moved = e, c, True
            trail.append({"config": {k: getattr(cfg, k) for k in names}, "rmse_m": best})
        if not moved:
            break
    return cfg, {"rmse_m": best, "trail": trail}


def configure(parser) -> None:
    """``fit-estimator``'s flags."""
    from lurebot_sim import cliflags

    parser.add_argument("experiment", help="a DLI-BP experiment file (its [perception] and controller drive the "
                                           "episodes)")
    parser.add_argument("--episodes", type=cliflags.count, default=2, metavar="N",
                        help="tracked episodes to record (default 2)")
    parser.add_argument("--duration", type=cliflags.rendered("s"), default=60.0, metavar="S",
                        help="seconds per episode (default 60)")
    cliflags.add_seed(parser, None, "root seed of the episodes")
    cliflags.add_out(parser, suffix=".json", name="estimator_fit.json", what="the fit, as JSON")


def run(args) -> int:
    """``lurebot-sim fit-estimator``: record tracked episodes, fit the noises, print and write the report."""
    from pathlib import Path

    from lurebot_sim.cliflags import OutputError

    out = Path(args.out)
    if out.exists() and not args.fresh:
        raise OutputError(f"--out {out}: holds an earlier fit; --fresh replaces it, or give another --out")
    from lurebot_sim.runner.config import load_dli_bp

    t0 = time.perf_counter()
    exp = load_dli_bp(args.experiment, "fit-estimator")  # read once: the fit's start and the recorded episodes
    start = start_config(exp)
    eps = record(exp, args.episodes, args.duration, args.seed)
    t1 = time.perf_counter()
    cfg, rep = fit(eps, start)
    report = {"experiment": args.experiment, "episodes": args.episodes, "duration_s": args.duration,
              "seeds": [e["seed"] for e in eps], "frames": sum(len(e["frames"]) for e in eps),
              "start": {k: getattr(start, k) for k in fitted_names(start)},
              "fitted": {k: getattr(cfg, k) for k in fitted_names(cfg)},
              "errors_tracker": errors(eps, None), "errors_start": errors(eps, start),
              "errors_fitted": errors(eps, cfg),
              "errors_measured_frames": {"tracker": errors(eps, None, True),
                                         "start": errors(eps, start, True),
                                         "fitted": errors(eps, cfg, True)},
              "record_s": t1 - t0, "fit_s": time.perf_counter() - t1,
              "trail": rep["trail"]}
    text = json.dumps(report, indent=1)
    print(text)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text + "\n")
    print(f"written: {out}")
    return 0
