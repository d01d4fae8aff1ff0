"""Floors by simulation, and the sizes that resolve a given distance.

:func:`~lurebot_sim.analysis.compare.compare` measures each distance's floor from the
data it is given (a permutation of episode units). Before a run there are no data yet:
choosing its sizes needs the floor as a function of the sizes, measured on a process
that can be simulated cheaply. :func:`simulated_floor` draws, again and again, two
independent sets of given sizes from a generator of episodes and returns the
distribution of H between them (the brute-force null); :func:`floor_table` does it for
a list of sizes; :class:`FloorModel` fits the measured p95 floors with the sampling law
of a Hellinger distance and inverts it (:meth:`FloorModel.duration_to_resolve`).

The analysis room simulates nothing itself: the generator is the caller's (the
command that measured the table of ``docs/analysis.md`` passes the virtual fish,
``experiments/floors.py``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from lurebot_sim.analysis.compare import OBS_KEYS, _reweighted_h
from lurebot_sim.analysis.observables import ObservableSet
from lurebot_sim.tables import Table, value

#: A generator of episodes: ``simulate(n_episodes, duration_s, seed) -> list[Trajectories]``, independent
#: episodes for distinct seeds.
Simulator = Callable[[int, float, int], list]


@dataclass(frozen=True)
class Size(Table):
    """The size of one side: ``episodes`` episodes of ``duration`` seconds each."""

    episodes: int = value(kind=int, lo=1)
    duration: float = value(kind=float, lo=0.0, unit="s", lo_open=True)

    @property
    def seconds(self) -> float:
        return self.episodes * self.duration

    def __str__(self) -> str:
        return f"{self.episodes} × {self.duration:g} s"


@dataclass
class SimulatedFloor:
    """The brute-force null of H between two independent sets of sizes ``a`` and ``b``.

    ``draws``: observable (and ``"mean"``) -> H of each draw. ``mean``/``p95``: their
    mean and 95th percentile; ``p95_se``: the sampling error of that percentile (a
    bootstrap over the draws); ``seconds``: the wall time of the measurement.
    """

    a: Size
    b: Size
    draws: dict[str, np.ndarray]
    seconds: float

    @property
    def n_draws(self) -> int:
        return len(self.draws["mean"])

    def mean(self, key: str = "mean") -> float:
        return float(np.mean(self.draws[key]))

    def p95(self, key: str = "mean") -> float:
        return float(np.quantile(self.draws[key], 0.95))

    def p95_se(self, key: str = "mean", n_boot: int = 500, seed: int = 0) -> float:
        x = self.draws[key]
        rng = np.random.default_rng(seed)
        return float(np.std(np.quantile(rng.choice(x, (n_boot, len(x))), 0.95, axis=1), ddof=1))

    def row(self) -> dict:
        return {"a": str(self.a), "b": str(self.b), "seconds_a": self.a.seconds, "seconds_b": self.b.seconds,
                "floor_mean": self.mean(), "floor_p95": self.p95(), "floor_p95_se": self.p95_se(),
                "method": f"brute force × {self.n_draws}", "wall_s": self.seconds}


def simulated_floor(simulate: Simulator, a: Size, b: Size, *, n_draws: int = 200, seed: int = 0,
                    **obs_kwargs) -> SimulatedFloor:
    """H between two fresh, independent sets of sizes ``a`` and ``b`` from ``simulate``, ``n_draws`` times.

    Every draw simulates its own ``a.episodes + b.episodes`` episodes (seeds from
    ``numpy.random.SeedSequence(seed)``), so the draws are independent and the result is
    the null distribution itself, with no assumption about the process: the reference
    the permutation floor of :func:`~lurebot_sim.analysis.compare.compare` is tested against.
    """
    if n_draws < 2:
        raise ValueError(f"n_draws must be >= 2; got {n_draws!r}")
    t0 = time.perf_counter()
    seeds = np.random.SeedSequence(seed).generate_state(2 * n_draws)
    draws = {k: np.full(n_draws, np.nan) for k in (*OBS_KEYS, "mean")}
    for r in range(n_draws):
        sa = ObservableSet.from_trajectories(simulate(a.episodes, a.duration, int(seeds[2 * r])), "a",
                                             keep_values=False, **obs_kwargs)
        sb = ObservableSet.from_trajectories(simulate(b.episodes, b.duration, int(seeds[2 * r + 1])), "b",
                                             keep_values=False, **obs_kwargs)
        keys = [k for k in OBS_KEYS if sa.hist[k].sum() > 0 and sb.hist[k].sum() > 0]
        for k in keys:
            draws[k][r] = _reweighted_h(np.ones((1, sa.n_episodes)), sa.hist[k], np.ones((1, sb.n_episodes)), sb.hist[k])[0]
        draws["mean"][r] = np.mean([draws[k][r] for k in keys])
    return SimulatedFloor(a, b, draws, time.perf_counter() - t0)


@dataclass
class PermutationEstimate:
    """The floor at sizes ``a``, ``b`` from :func:`~lurebot_sim.analysis.compare.compare`'s permutation on a few
    independent realisations (``means``/``p95s``: one per realisation), for sizes where the brute force is
    too slow; :func:`~lurebot_sim.analysis.compare.permutation_floor` is tested against the brute force."""

    a: Size
    b: Size
    means: np.ndarray
    p95s: np.ndarray
    seconds: float
    method: str = "permutation"

    def mean(self, key: str = "mean") -> float:
        return float(np.mean(self.means))

    def p95(self, key: str = "mean") -> float:
        return float(np.mean(self.p95s))

    def p95_se(self, key: str = "mean") -> float:
        n = len(self.p95s)
        return float(np.std(self.p95s, ddof=1) / math.sqrt(n)) if n > 1 else float("nan")

    def row(self) -> dict:
        return {"a": str(self.a), "b": str(self.b), "seconds_a": self.a.seconds, "seconds_b": self.b.seconds,
                "floor_mean": self.mean(), "floor_p95": self.p95(), "floor_p95_se": self.p95_se(),
                "method": f"permutation × {len(self.p95s)}", "wall_s": self.seconds}


def permutation_estimate(simulate: Simulator, a: Size, b: Size, *, n_realisations: int = 3, n_perm: int = 1000,
                         seed: int = 0) -> PermutationEstimate:
    """The permutation floor of ``compare`` on ``n_realisations`` independent pairs of sets of sizes ``a``, ``b``."""
    from lurebot_sim.analysis.compare import compare

    t0 = time.perf_counter()
    seeds = np.random.SeedSequence(seed).generate_state(2 * n_realisations)
    means, p95s = [], []
    for r in range(n_realisations):
        c = compare(simulate(a.episodes, a.duration, int(seeds[2 * r])), simulate(b.episodes, b.duration, int(seeds[2 * r + 1])),
                    n_boot=2, n_perm=n_perm, seed=r, keep_values=False)
        means.append(c.floor_mean())
        p95s.append(c.floor_p95())
    return PermutationEstimate(a, b, np.array(means), np.array(p95s), time.perf_counter() - t0)


def floor_table(simulate: Simulator, sizes: Sequence[tuple[Size, Size]], *, n_draws: int = 200, seed: int = 0,
                brute_limit_s: float = 1.0e6, log=None) -> list:
    """The floor for each pair of sizes (seed ``seed + i`` for the i-th): by brute force
    (:func:`simulated_floor`, ``n_draws`` draws) when the draws need at most ``brute_limit_s``
    simulated seconds, else by :func:`permutation_estimate` on three realisations."""
    out = []
    for i, (a, b) in enumerate(sizes):
        if n_draws * (a.seconds + b.seconds) <= brute_limit_s:
            f = simulated_floor(simulate, a, b, n_draws=n_draws, seed=seed + i)
            how = f"brute force, {f.n_draws} draws"
        else:
            f = permutation_estimate(simulate, a, b, seed=seed + i)
            how = f"permutation, {len(f.p95s)} realisations"
        out.append(f)
        if log:
            log(f"{str(a):>14} vs {str(b):<14} floor mean {f.mean():.4f}  p95 {f.p95():.4f} ± {f.p95_se():.4f}"
                f"  ({how}, {f.seconds:.1f} s)")
    return out


@dataclass(frozen=True)
class FloorModel:
    """The p95 floor of the mean H as ``coef · sqrt(1/T_a + 1/T_b)``, T the seconds of each side.

    For two independent samples of N_a and N_b draws from one distribution over K bins,
    8·H²·N_a·N_b/(N_a + N_b) tends to a χ² with K − 1 degrees of freedom, so every
    quantile of H scales as sqrt(1/N_a + 1/N_b). Samples of a trajectory are correlated,
    but over times much shorter than an episode the effective N is proportional to the
    seconds T. ``coef`` (s^½) is fitted to measured floors (:meth:`fit`); the fit's
    worst relative miss on them is ``max_rel_error``.
    """

    coef: float
    max_rel_error: float = float("nan")

    @classmethod
    def fit(cls, floors: Sequence) -> "FloorModel":
        """Least-squares ``coef`` on the relative scale (every size weighs the same)."""
        x = np.array([math.sqrt(1 / f.a.seconds + 1 / f.b.seconds) for f in floors])
        y = np.array([f.p95() for f in floors])
        if not len(x):
            raise ValueError("FloorModel.fit needs at least one measured floor")
        # Minimising Σ((coef·x − y)/y)² gives coef = Σ(x/y) / Σ(x/y)².
        r = x / y
        coef = float(r.sum() / (r * r).sum())
        return cls(coef, float(np.max(np.abs(coef * x / y - 1))))

    def p95(self, seconds_a: float, seconds_b: float) -> float:
        """Predicted p95 floor of the mean H between sides of ``seconds_a`` and ``seconds_b``."""
        return self.coef * math.sqrt(1 / seconds_a + 1 / seconds_b)

    def duration_to_resolve(self, h: float, seconds_other: float = math.inf, *, margin: float = 0.5) -> float:
        """Seconds one side needs so that the p95 floor is at most ``margin · h`` against a side of
        ``seconds_other`` seconds (inf: a side so long its own noise is negligible).

        Returns inf when ``seconds_other`` alone already puts the floor above ``margin · h``.
        """
        if not (h > 0 and 0 < margin):
            raise ValueError(f"h and margin must be positive; got h={h!r}, margin={margin!r}")
        target = (margin * h / self.coef) ** 2 - 1 / seconds_other
        return math.inf if target <= 0 else 1 / target

    def equal_sides_to_resolve(self, h: float, *, margin: float = 0.5) -> float:
        """Seconds on each of two equal sides for a p95 floor of ``margin · h``."""
        return 2 * (self.coef / (margin * h)) ** 2


#: Measured p95-floor coefficients (s^½) of the mean H, per condition, for :func:`floor_p95` and
#: :func:`ladder_sizes`: virtual fish pairs by brute force over the sizes of ``experiments/floors.py``
#: (the fit of docs/analysis.md, "Floors and sizes"); DLI-SP, DLI-ideal and DLI-BP by the permutation floor
#: of 6 × 300 s against 6 × 300 s of the same condition (``experiments/floors.py --condition DIR`` on 12
#: episodes of each, docs/analysis.md). The tracked condition is DLI-BP's motion seen through the tracker:
#: it is given DLI-BP's coefficient until measured, and so is the modelled one (DLI-BP's motion seen through
#: the perception error model).
FLOOR_COEF = {"fish_pairs": 2.15, "dli_sp": 1.85, "dli_ideal": 1.75, "dli_bp": 2.32, "dli_bp_tracked": 2.32,
              "dli_bp_modelled": 2.32}


def floor_p95(seconds_a: float, seconds_b: float, coef_a: float, coef_b: float | None = None) -> float:
    """Predicted p95 floor of the mean H between sides of ``seconds_a`` and ``seconds_b`` seconds:
    ``sqrt(coef_a²/T_a + coef_b²/T_b)`` (each side's sampling noise adds in quadrature; equal
    coefficients give :meth:`FloorModel.p95`)."""
    coef_b = coef_a if coef_b is None else coef_b
    if not (seconds_a > 0 and seconds_b > 0):
        raise ValueError(f"sides must last > 0 s; got {seconds_a!r} and {seconds_b!r}")
    return math.sqrt(coef_a ** 2 / seconds_a + coef_b ** 2 / seconds_b)


#: (rung, lower condition, upper condition) of the gap ladder, as the gap job computes them.
RUNGS = (("model", "fish_pairs", "dli_ideal"), ("physics", "dli_ideal", "dli_bp"),
         ("perception", "dli_bp", "dli_bp_tracked"), ("total", "fish_pairs", "dli_bp_tracked"))


def ladder_sizes(h: float, *, perception_h: float | None = None, duration: float = 600.0,
                 tracked_duration: float = 300.0, margin: float = 0.5, coef: dict | None = None) -> dict:
    """Episode counts that put every rung's predicted p95 floor at most ``margin · h``.

    The untracked conditions get ``episodes`` × ``duration`` s each, enough for the model and
    physics rungs to resolve ``h``; the tracked condition gets ``tracked_episodes`` ×
    ``tracked_duration`` s, enough for the perception rung to resolve ``perception_h``
    (default ``h``) against the DLI-BP side. Returns the sizes in the keys of the gap job's
    ``[gap]`` table, plus ``"p95"``: rung -> predicted p95 floor, ``"resolves"``: rung -> the
    smallest H it resolves (p95 / margin). ``coef``: condition -> coefficient (:data:`FLOOR_COEF`).
    """
    c = dict(FLOOR_COEF, **(coef or {}))
    ph = h if perception_h is None else perception_h
    if not (h > 0 and ph > 0 and duration > 0 and tracked_duration > 0 and 0 < margin <= 1):
        raise ValueError(f"h, perception_h, durations and margin must be positive (margin <= 1); got "
                         f"h={h!r}, perception_h={perception_h!r}, duration={duration!r}, "
                         f"tracked_duration={tracked_duration!r}, margin={margin!r}")
    need = 0.0
    for _, a, b in RUNGS[:2]:  # equal sides: T = (c_a² + c_b²) / (margin h)²
        need = max(need, (c[a] ** 2 + c[b] ** 2) / (margin * h) ** 2)
    episodes = max(1, math.ceil(need / duration - 1e-9))
    t = episodes * duration
    room = (margin * ph) ** 2 - c["dli_bp"] ** 2 / t
    if room <= 0:
        raise ValueError(f"the DLI-BP side ({episodes} × {duration:g} s) alone has a p95 floor above "
                         f"{margin:g} × {ph:g}: make h smaller or perception_h larger")
    tracked_episodes = max(1, math.ceil(c["dli_bp_tracked"] ** 2 / room / tracked_duration - 1e-9))
    tt = tracked_episodes * tracked_duration
    side = {"fish_pairs": t, "dli_sp": t, "dli_ideal": t, "dli_bp": t, "dli_bp_tracked": tt}
    p95 = {r: floor_p95(side[a], side[b], c[a], c[b]) for r, a, b in RUNGS}
    return {"episodes": episodes, "duration": float(duration), "tracked_episodes": tracked_episodes,
            "tracked_duration": float(tracked_duration), "p95": p95,
            "resolves": {r: v / margin for r, v in p95.items()}}


def ladder_cpu_seconds(sizes: dict, cost: dict, conditions=tuple(FLOOR_COEF)) -> dict:
    """CPU seconds per condition of a ladder sized by :func:`ladder_sizes`, from ``cost``:
    condition -> CPU seconds per simulated second (e.g. the gap job's ``task_seconds_per_condition``
    divided by the simulated seconds of its run). The wall time is about their sum over the cores."""
    out = {}
    for name in conditions:
        n, d = ((sizes["tracked_episodes"], sizes["tracked_duration"]) if name == "dli_bp_tracked"
                else (sizes["episodes"], sizes["duration"]))
        out[name] = cost[name] * n * d
    return out
