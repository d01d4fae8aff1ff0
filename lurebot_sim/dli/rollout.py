"""Moving agents with a trained DLI: the per-step predictor, DLI simulated pairs (DLI-SP) and DLI + virtual fish (DLI-ideal).

Every step samples the next velocity increment from the network's Gaussian and
rejects steps longer than 0.2 R or ending outside the tank. Retries are bounded;
after the last one the mean prediction is used, and if even that is invalid the
step is clipped. Each rejection and each fallback is counted per agent-step and
totalled in ``metadata["counts"]``. Inference is batched over every agent of
every episode at once.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Callable

import numpy as np

from lurebot_sim.agents import AgentState, FishDriver
from lurebot_sim.dli.dataset import group_window_features, window_features
from lurebot_sim.dli.model import DLIModel, load_weights
from lurebot_sim.dli.draw import (FALLBACK_CLIP, FALLBACK_MEAN, FALLBACK_NONE, MAX_STEP, MAX_TRIES,  # noqa: F401
                                  StepResult, sample_step)
from lurebot_sim.dli.network import WINDOW
from lurebot_sim.trajectories import Trajectories

#: Number of positions an agent's history must hold to form one input window.
HISTORY = WINDOW + 1



def _counts(rejected: np.ndarray, fallback: np.ndarray) -> dict[str, int]:
    return {
        "dli_agent_steps": int(fallback.size),
        "dli_rejected_draws": int(rejected.sum()),
        "dli_steps_with_rejection": int((rejected > 0).sum()),
        "dli_fallback_mean": int((fallback == FALLBACK_MEAN).sum()),
        "dli_fallback_clip": int((fallback == FALLBACK_CLIP).sum()),
    }


def _check_history(name: str, h: np.ndarray) -> np.ndarray:
    h = np.asarray(h, dtype=float)
    shape = h.shape
    if h.ndim == 2:
        h = h[None]
    if h.ndim != 3 or h.shape[1:] != (HISTORY, 2):
        raise ValueError(f"{name} must have shape (B, {HISTORY}, 2) or ({HISTORY}, 2): the last {HISTORY} positions "
                         f"in metres, oldest first; got {shape}")
    if not np.isfinite(h).all():
        raise ValueError(f"{name} holds non-finite positions; the DLI needs {HISTORY} complete samples")
    return h


@dataclass
class Prediction:
    """The DLI's next goal for each agent (SI units) and how it was obtained."""

    goal: np.ndarray  # (B, 2) metres: where the agent should be dt from now
    speed: np.ndarray  # (B,) m/s: |goal - current| / dt
    velocity: np.ndarray  # (B, 2) m/s: (goal - current) / dt
    mu: np.ndarray  # (B, 2) predicted mean velocity increment, normalised units
    sigma: np.ndarray  # (B, 2) predicted standard deviation, normalised units, in the network's frame
    rejected: np.ndarray  # (B,) rejected draws
    fallback: np.ndarray  # (B,) FALLBACK_* codes


class DLIPredictor:
    """The DLI as a behaviour: last positions of focal and neighbour in, next goal and desired speed out.

    ``predict(focal, neighbour)`` takes (B, 6, 2) or (6, 2) arrays: the last six
    positions in metres, ``dt`` apart, oldest first (the network sees the five
    velocities between them). Cumulative counts of rejected draws and fallbacks
    are kept in ``counts``.

    Examples
    --------
    >>> import numpy as np
    >>> pred = DLIPredictor(var_coef=0.0)          # the shipped weights, mean prediction
    >>> k = np.arange(6)[:, None] * pred.dt
    >>> focal = np.array([0.05, 0.0]) + k * [0.0, 0.1]      # 10 cm/s along y
    >>> neighbour = np.array([0.0, 0.05]) + k * [0.1, 0.0]  # 10 cm/s along x
    >>> out = pred.predict(focal, neighbour)
    >>> out.goal.shape, out.speed.shape, bool(np.hypot(*out.goal[0]) <= 0.25)
    ((1, 2), (1,), True)
    >>> bool(np.isclose(out.speed[0], np.hypot(*(out.goal[0] - focal[-1])) / pred.dt))
    True
    """

    def __init__(self, model: DLIModel | str | None = None, var_coef: float = 0.0, seed: int | None = None,
                 max_tries: int = MAX_TRIES, max_step: float = MAX_STEP):
        self.model = model if isinstance(model, DLIModel) else load_weights(model)
        if not 0.0 <= var_coef <= 1.0:
            raise ValueError(f"var_coef must be in [0, 1]; got {var_coef}")
        self.var_coef = float(var_coef)
        self.rng = np.random.default_rng(seed)
        self.max_tries = max_tries
        self.max_step = max_step
        self.counts = _counts(np.zeros(0, np.int64), np.zeros(0, np.int8))

    @property
    def dt(self) -> float:
        return self.model.dt

    @property
    def radius(self) -> float:
        return self.model.radius

    def predict(self, focal: np.ndarray, neighbour: np.ndarray, var_coef: float | None = None,
                rng: np.random.Generator | None = None) -> Prediction:
        focal = _check_history("focal", focal)
        neighbour = _check_history("neighbour", neighbour)
        if focal.shape != neighbour.shape:
            raise ValueError(f"focal and neighbour batches differ: {focal.shape} vs {neighbour.shape}")
        var_coef = self.var_coef if var_coef is None else var_coef
        walls = self.model.walls
        x = window_features(focal, neighbour, self.dt, self.radius, walls)
        mu, sigma = self.model.predict(x)
        p = focal[:, -1] / self.radius
        v = (focal[:, -1] - focal[:, -2]) / (self.radius * self.dt)
        # A history starting outside the tank (a tracking error) would make every draw invalid.
        r = np.hypot(p[:, 0], p[:, 1])
        p = np.where((r > 1.0)[:, None], p / np.maximum(r, 1e-300)[:, None], p)
        st = sample_step(p, v, mu, sigma, self.dt, var_coef, rng or self.rng, self.max_tries, self.max_step,
                         self.model.noise_axes(p), walls.inner / self.radius)
        for k, n in _counts(st.rejected, st.fallback).items():
            self.counts[k] += n
        goal = st.position * self.radius
        vel = (goal - focal[:, -1]) / self.dt
        return Prediction(goal, np.hypot(vel[:, 0], vel[:, 1]), vel, mu, sigma, st.rejected, st.fallback)


# --------------------------------------------------------------------------- initial conditions

def random_histories(rng: np.random.Generator, n: int, dt: float, radius: float, r_max: float = 0.8,
                     speed: tuple[float, float] = (0.05, 0.15)) -> np.ndarray:
    """(n, HISTORY, 2) straight-line starts in metres: uniform in the disc of r_max R, random heading and speed."""
    r = radius * r_max * np.sqrt(rng.uniform(size=n))
    a = rng.uniform(0, 2 * np.pi, size=n)
    h = rng.uniform(0, 2 * np.pi, size=n)
    s = rng.uniform(*speed, size=n)
    end = np.stack([r * np.cos(a), r * np.sin(a)], 1)
    vel = s[:, None] * np.stack([np.cos(h), np.sin(h)], 1)
    k = np.arange(HISTORY) - (HISTORY - 1)
    return end[:, None, :] + k[None, :, None] * dt * vel[:, None, :]


def ring_histories(rng: np.random.Generator, n: int, dt: float, walls, margin: float = 0.1,
                   speed: tuple[float, float] = (0.05, 0.15)) -> np.ndarray:
    """(n, HISTORY, 2) starts in a ring corridor, metres: along a circle of the corridor (radius uniform by area
    between the walls, ``margin`` of the width off each), a random direction round it and speed."""
    lo = walls.inner + margin * walls.width
    hi = walls.outer - margin * walls.width
    r = np.sqrt(rng.uniform(lo ** 2, hi ** 2, size=n))
    a = rng.uniform(0, 2 * np.pi, size=n)
    w = rng.uniform(*speed, size=n) * np.where(rng.uniform(size=n) < 0.5, -1.0, 1.0) / r  # angular speed
    k = np.arange(HISTORY) - (HISTORY - 1)
    ang = a[:, None] + k[None, :] * dt * w[:, None]
    return np.stack([r[:, None] * np.cos(ang), r[:, None] * np.sin(ang)], -1)


def histories_from(episodes: list[Trajectories], n: int, rng: np.random.Generator, dt: float,
                   n_agents: int = 2) -> np.ndarray:
    """(n, n_agents, HISTORY, 2) starting histories drawn from complete stretches of existing episodes of
    ``n_agents`` agents."""
    out = np.empty((n, n_agents, HISTORY, 2))
    for i in range(n):
        for _ in range(1000):
            ep = episodes[rng.integers(len(episodes))]
            if abs(ep.dt - dt) > 1e-6 or ep.n_agents != n_agents:
                raise ValueError(f"starting episodes must hold {n_agents} agents at dt = {dt} s; got {ep.n_agents} "
                                 f"agents at {ep.dt} s")
            t = rng.integers(0, ep.n_samples - HISTORY + 1)
            h = ep.positions[t:t + HISTORY].transpose(1, 0, 2)
            if np.isfinite(h).all():
                out[i] = h
                break
        else:
            raise ValueError("no complete stretch of 6 samples found in the starting episodes")
    return out


# --------------------------------------------------------------------------- DLI simulated pairs and groups

def simulate_dli_pairs(model: DLIModel | str | None = None, n_episodes: int = 1, duration: float = 600.0,
                       seed: int = 0, var_coef: float = 1.0, init: list[Trajectories] | None = None,
                       max_tries: int = MAX_TRIES, max_step: float = MAX_STEP,
                       progress: Callable[[int, int], None] | None = None) -> list[Trajectories]:
    """``n_episodes`` DLI simulated pairs ("DLI-SP") of ``duration`` seconds, all episodes stepped in one batch.

    Each agent is the other's neighbour. Episodes start from a random
    straight-line history (or from stretches of ``init`` pair episodes), which
    forms their first 6 samples. Returns one :class:`Trajectories` per episode
    with ``extra["dli_rejections"]`` and ``extra["dli_fallback"]`` (T, 2) per
    agent-step and their totals in ``metadata["counts"]``. The pairs of
    :func:`simulate_dli_groups`.

    Examples
    --------
    >>> import numpy as np
    >>> eps = simulate_dli_pairs(n_episodes=3, duration=12.0, seed=0)   # the shipped weights
    >>> len(eps), eps[0].positions.shape, eps[0].metadata["condition"]
    (3, (100, 2, 2), 'DLI-SP')
    >>> bool((np.hypot(eps[0].positions[..., 0], eps[0].positions[..., 1]) <= 0.25 + 1e-12).all())
    True
    """
    return simulate_dli_groups(model, n_agents=2, n_episodes=n_episodes, duration=duration, seed=seed,
                               var_coef=var_coef, init=init, max_tries=max_tries, max_step=max_step,
                               progress=progress)


def simulate_dli_groups(model: DLIModel | str | None = None, n_agents: int = 2, n_episodes: int = 1,
                        duration: float = 600.0, seed: int = 0, var_coef: float = 1.0,
                        init: list[Trajectories] | None = None, selection: str = "closest",
                        max_tries: int = MAX_TRIES, max_step: float = MAX_STEP,
                        progress: Callable[[int, int], None] | None = None) -> list[Trajectories]:
    """``n_episodes`` groups of ``n_agents`` DLI agents of ``duration`` seconds, all stepped in one batch.

    Every agent is focal in turn with all the others as its neighbours
    (:func:`lurebot_sim.dli.dataset.group_window_features`): a set network sees
    them at once, a pair network is run once per neighbour and keeps one
    prediction by ``selection`` (:meth:`DLIModel.predict_neighbours`). Every draw
    is :func:`sample_step` in the model's arena (a disc, or a ring corridor whose
    inner wall rejects draws too). Episodes start from random histories
    (straight lines in a disc, arcs in a ring) or from stretches of ``init``
    episodes of ``n_agents`` agents. Agents ``dli_0 ...``; ``extra["dli_rejections"]``
    and ``extra["dli_fallback"]`` (T, n_agents), totals in ``metadata["counts"]``.
    Two agents are DLI simulated pairs (``"DLI-SP"``), more a group (``"DLI-groups"``).
    """
    model = model if isinstance(model, DLIModel) else load_weights(model)
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1; got {n_episodes}")
    if not isinstance(n_agents, (int, np.integer)) or n_agents < 2:
        raise ValueError(f"n_agents must be an integer >= 2 (a focal agent needs a neighbour); got {n_agents!r}")
    dt, radius, walls = model.dt, model.radius, model.walls
    inner = walls.inner / radius
    n_steps = int(round(duration / dt))
    if n_steps < HISTORY:
        raise ValueError(f"duration {duration} s is shorter than the {HISTORY} samples of the starting history")
    rng = np.random.default_rng(seed)
    e, n = n_episodes, int(n_agents)
    if init is not None:
        hist = histories_from(init, e, rng, dt, n)
    elif walls.shape == "ring":
        hist = ring_histories(rng, n * e, dt, walls).reshape(e, n, HISTORY, 2)
    else:
        hist = random_histories(rng, n * e, dt, radius).reshape(e, n, HISTORY, 2)
    pos = np.full((n_steps, e, n, 2), np.nan)
    pos[:HISTORY] = hist.transpose(2, 0, 1, 3)
    rej = np.zeros((n_steps, e, n), np.int32)
    fb = np.zeros((n_steps, e, n), np.int8)
    others = np.array([[j for j in range(n) if j != i] for i in range(n)])  # (n, n - 1)
    for t in range(HISTORY, n_steps):
        h = pos[t - HISTORY:t]  # (6, E, n agents, 2)
        focal = h.transpose(1, 2, 0, 3).reshape(n * e, HISTORY, 2)
        neigh = h[:, :, others].transpose(1, 2, 3, 0, 4).reshape(n * e, n - 1, HISTORY, 2)
        x = group_window_features(focal, neigh, dt, radius, walls)
        mu, sigma, _ = model.predict_neighbours(x, selection=selection)
        p = focal[:, -1] / radius
        v = (focal[:, -1] - focal[:, -2]) / (radius * dt)
        st = sample_step(p, v, mu, sigma, dt, var_coef, rng, max_tries, max_step, model.noise_axes(p), inner)
        pos[t] = (st.position * radius).reshape(e, n, 2)
        rej[t] = st.rejected.reshape(e, n)
        fb[t] = st.fallback.reshape(e, n)
        if progress is not None:
            progress(t + 1, n_steps)
    names = tuple(f"dli_{i}" for i in range(n))
    group = {} if n == 2 else {"n_agents": n, "selection": selection if model.arch.neighbours == "pair" else "set"}
    out = []
    for i in range(e):
        out.append(Trajectories(
            positions=pos[:, i], dt=dt, agents=names, roles={a: "dli" for a in names},
            extra={"dli_rejections": rej[:, i], "dli_fallback": fb[:, i]},
            metadata={"condition": "DLI-SP" if n == 2 else "DLI-groups", "seed": seed, "episode": i,
                      "var_coef": var_coef, "max_tries": max_tries, "max_step_R": max_step,
                      "initial_history_samples": HISTORY,
                      "init": ("stretches of given episodes" if init is not None else "random arcs"
                               if walls.shape == "ring" else "random straight lines"),
                      **group, "dli": model.describe(), "units": {"positions": "m", "dt": "s"},
                      "counts": _counts(rej[HISTORY:, i], fb[HISTORY:, i])}).set_walls(walls, "the DLI's arena"))
    return out


# --------------------------------------------------------------------------- DLI + virtual fish

def _state(p: np.ndarray, v: np.ndarray) -> AgentState:
    return AgentState(position=p.copy(), velocity=v.copy(), heading=float(np.arctan2(v[1], v[0])))


def simulate_dli_with_fish(make_fish: Callable[[], FishDriver], model: DLIModel | str | None = None,
                           n_episodes: int = 1, duration: float = 600.0, seed: int = 0, var_coef: float = 1.0,
                           substeps: int | None = None, max_tries: int = MAX_TRIES, max_step: float = MAX_STEP,
                           progress: Callable[[int, int], None] | None = None, n_fish: int = 1,
                           selection: str = "closest") -> list[Trajectories]:
    """One DLI agent and ``n_fish`` virtual fish per episode ("DLI-ideal"): the lure is exactly where the DLI says.

    Every ``dt`` the DLI (batched over episodes) picks its next position from
    its own and the fish's last 6 samples. The fish then advances to the same
    time seeing the lure move in a straight line between its two positions, as
    a kinematic lure would: a driver whose ``advance`` takes ``neighbour_time``
    (as :class:`lurebot_sim.fish.VirtualFish` does) is given the lure's start
    position and velocity and extrapolates it exactly to each kick; otherwise,
    or when ``substeps`` is given, the fish advances in ``substeps`` steps
    (default 4, the 30 Hz camera rate) with the lure interpolated.
    ``make_fish()`` returns a fresh :class:`~lurebot_sim.agents.FishDriver` per fish.

    With ``n_fish`` > 1 the lure is one agent of a group: the DLI sees every fish as a neighbour
    (:func:`~lurebot_sim.dli.dataset.group_window_features` in the model's arena; a pair network keeps the
    prediction of one neighbour by ``selection``, :meth:`DLIModel.predict_neighbours`), every draw is
    :func:`sample_step` in the model's arena (a ring's inner wall rejects draws too), the lure starts on an
    arc of the corridor in a ring, and the fish advance together in ``substeps`` steps of the control
    period (default 4), each seeing the lure (interpolated) and the other fish as they were at the step's
    start, as the twin's fish see each other. Agents ``dli``, ``fish0`` ... ``fish{n_fish - 1}``.
    """
    model = model if isinstance(model, DLIModel) else load_weights(model)
    if substeps is not None and substeps < 1:
        raise ValueError(f"substeps must be >= 1; got {substeps}")
    if not isinstance(n_fish, (int, np.integer)) or n_fish < 1:
        raise ValueError(f"n_fish must be an integer >= 1 (the fish beside the DLI agent); got {n_fish!r}")
    group = n_fish > 1
    dt, radius, walls = model.dt, model.radius, model.walls
    n_steps = int(round(duration / dt))
    if n_steps < HISTORY:
        raise ValueError(f"duration {duration} s is shorter than the {HISTORY} samples of the starting history")
    rng = np.random.default_rng(seed)
    e, nf = n_episodes, int(n_fish)
    lure = np.full((n_steps, e, 2), np.nan)
    fish = np.full((n_steps, e, nf, 2), np.nan)
    start = (ring_histories(rng, e, dt, walls) if walls.shape == "ring"
             else random_histories(rng, e, dt, radius))
    lure[:HISTORY] = start.transpose(1, 0, 2)
    lure_v0 = (lure[HISTORY - 1] - lure[HISTORY - 2]) / dt
    fishes = [[make_fish() for _ in range(nf)] for _ in range(e)]
    exact = (not group and substeps is None
             and "neighbour_time" in inspect.signature(fishes[0][0].advance).parameters)
    substeps = substeps or 4
    child = rng.spawn(e)
    states: list[list[AgentState | None]] = [[None] * nf for _ in range(e)]

    def seen(i: int, f: int, lure_state: AgentState) -> AgentState | list[AgentState]:
        if not group:
            return lure_state
        return [lure_state] + [s for g, s in enumerate(states[i]) if g != f and s is not None]

    # The fish swim from t = 0 beside the lure's starting history.
    for i in range(e):
        for f, fd in enumerate(fishes[i]):
            states[i][f] = fd.reset(child[i] if not group else child[i].spawn(1)[0],
                                    seen(i, f, _state(lure[0, i], lure_v0[i])), time=0.0)
            fish[0, i, f] = states[i][f].position
        for k in range(1, HISTORY):
            now = [fd.advance(k * dt, seen(i, f, _state(lure[k, i], lure_v0[i]))) for f, fd in enumerate(fishes[i])]
            states[i] = now
            fish[k, i] = [s.position for s in now]
    rej = np.zeros((n_steps, e), np.int32)
    fb = np.zeros((n_steps, e), np.int8)
    inner = walls.inner / radius
    for t in range(HISTORY, n_steps):
        focal = lure[t - HISTORY:t].transpose(1, 0, 2)
        if group:
            neigh = fish[t - HISTORY:t].transpose(1, 2, 0, 3)  # (E, n fish, 6, 2)
            x = group_window_features(focal, neigh, dt, radius, walls)
            mu, sigma, _ = model.predict_neighbours(x, selection=selection)
        else:
            x = window_features(focal, fish[t - HISTORY:t, :, 0].transpose(1, 0, 2), dt, radius)
            mu, sigma = model.predict(x)
        p = focal[:, -1] / radius
        v = (focal[:, -1] - focal[:, -2]) / (radius * dt)
        st = sample_step(p, v, mu, sigma, dt, var_coef, rng, max_tries, max_step, model.noise_axes(p),
                         inner if group else 0.0)
        lure[t] = st.position * radius
        vel = st.velocity * radius
        rej[t], fb[t] = st.rejected, st.fallback
        for i in range(e):
            if exact:
                fd = fishes[i][0]
                s = fd.advance(t * dt, _state(lure[t - 1, i], vel[i]), neighbour_time=(t - 1) * dt)
                states[i][0] = s
            else:
                for k in range(1, substeps + 1):
                    a = k / substeps
                    q = _state((1 - a) * lure[t - 1, i] + a * lure[t, i], vel[i])
                    states[i] = [fd.advance((t - 1 + a) * dt, seen(i, f, q)) for f, fd in enumerate(fishes[i])]
            fish[t, i] = [s.position for s in states[i]]
        if progress is not None:
            progress(t + 1, n_steps)
    fish_names = ("fish",) if not group else tuple(f"fish{f}" for f in range(nf))
    agents = ("dli",) + fish_names
    out = []
    for i in range(e):
        extra_counts: dict[str, int] = {}
        for fd in fishes[i]:
            fcounts = getattr(fd, "counts", None)
            if isinstance(fcounts, dict):
                for k, v in fcounts.items():
                    extra_counts[f"fish_{k}"] = extra_counts.get(f"fish_{k}", 0) + int(v)
        meta = {"condition": "DLI-ideal", "seed": seed, "episode": i, "var_coef": var_coef,
                "max_tries": max_tries, "max_step_R": max_step,
                "lure_seen_by_fish": "extrapolated to each kick" if exact else f"{substeps} substeps per dt",
                "initial_history_samples": HISTORY, "dli": model.describe(),
                "units": {"positions": "m", "dt": "s"},
                "counts": {**_counts(rej[HISTORY:, i], fb[HISTORY:, i]), **extra_counts}}
        if group:
            meta.update({"n_fish": nf, "selection": selection if model.arch.neighbours == "pair" else "set"})
        ep = Trajectories(
            positions=np.concatenate([lure[:, i, None], fish[:, i]], axis=1), dt=dt, agents=agents,
            roles={"dli": "dli", **{a: "fish" for a in fish_names}},
            extra={"dli_rejections": rej[:, i], "dli_fallback": fb[:, i]}, metadata=meta)
        out.append(ep.set_walls(walls, "the DLI's arena") if group or walls.shape == "ring" else ep)
    return out
