"""The virtual fish fitted to recorded pairs: simulation-based optimisation of named :class:`BurstCoastParams` fields.

The data and the observation are :mod:`lurebot_sim.fish.targets`; the study machinery is
:mod:`lurebot_sim.calibration.study`.

The objective is the mean Hellinger distance over the six distribution
observables of :mod:`lurebot_sim.analysis` (V, r_w, |θ_w|, d, |φ|, ψ; for groups also the
group observables: :func:`lurebot_sim.fish.targets.observable_keys`) between
simulated pairs (or groups) and the recorded ones, the simulated pairs observed as the
recorded ones were (:func:`lurebot_sim.fish.targets.observe`: sampled at the camera's frame rate, then
the recordings' centroid window, resampling, still-fish test and segment rules).
Optuna's TPE or CMA-ES sampler proposes parameters; every trial simulates the same amount of pairs from the same seed
(common random numbers, so two trials differ by their parameters, not by their
noise). :func:`cross_validate` fits on some experiments and scores on the
others, against the real-vs-real distance of the same split.

Studies live in Optuna journal files, one per fit: a fit that is interrupted
(Ctrl-C, a killed process) continues from its completed trials when it is run
again with the same settings.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from lurebot_sim.calibration.study import completed, open_study, run_trials
from lurebot_sim.fish.params import BurstCoastParams
from lurebot_sim.fish.targets import (  # noqa: F401  (the data side, named here for the verb)
    SIM_HOURS,
    Experiment,
    Observation,
    distances,
    histograms,
    load_experiments,
    observe,
    simulate,
)
from lurebot_sim.trajectories import Trajectories

#: Search range of every field that can be fitted: (low, high, log scale). Units of BurstCoastParams (cm, s, rad).
FIT_RANGES: dict[str, tuple[float, float, bool]] = {
    "tau0": (0.3, 2.0, True),
    "tau_mean": (0.3, 1.2, True),
    "tau_shape": (0.5, 5.0, True),
    "v_scale": (10.0, 60.0, True),
    "v_shape": (1.0, 8.0, True),
    "v_max": (25.0, 60.0, True),
    "p_neighbour_speed": (0.0, 0.6, False),
    # At most 0.4 with p_neighbour_speed at most 0.6: every pair of values in the ranges is a valid model.
    "p_own_speed": (0.0, 0.4, False),
    "kick_margin": (0.1, 2.0, True),
    "body_margin": (0.0, 1.5, False),
    "p_rest": (0.0, 0.05, False),
    "v_rest": (0.2, 5.0, True),
    "gamma_wall": (0.02, 1.0, True),
    "wall_range": (1.0, 12.0, True),
    "wall_cos2": (0.0, 1.0, False),
    "wall_uturn": (0.0, 0.3, False),
    "wall_uturn_follow": (0.0, 1.0, False),
    "wall_uturn_front": (0.0, 1.0, False),
    "gamma_att": (0.02, 1.0, True),
    "att_d0": (0.5, 8.0, True),
    "att_range": (5.0, 40.0, True),
    "gamma_ali": (0.02, 1.0, True),
    "ali_range": (5.0, 40.0, True),
    "gamma_noise": (0.05, 1.0, True),
    "noise_wall_reduction": (0.0, 1.0, False),
}
#: The fields fitted by default (those of the shipped calibration): speed (tau0, v_scale, v_shape and the
#: speed memory p_neighbour_speed, p_own_speed), the wall (kick_margin, gamma_wall, wall_range), the
#: neighbour (gamma_att, att_d0, gamma_ali), the noise, the speed cap and the glide durations (v_max,
#: tau_shape, tau_mean) and the U-turns along the wall (wall_uturn, wall_uturn_follow, wall_uturn_front).
DEFAULT_FIT: tuple[str, ...] = ("tau0", "v_scale", "v_shape", "p_neighbour_speed", "p_own_speed", "kick_margin",
                                "gamma_wall", "wall_range", "gamma_att", "att_d0", "gamma_ali", "gamma_noise",
                                "v_max", "tau_shape", "tau_mean", "wall_uturn", "wall_uturn_follow",
                                "wall_uturn_front")
#: Samplers of :func:`fit`.
SAMPLERS = ("tpe", "cmaes")


# --------------------------------------------------------------------------- one fit

@dataclass
class FitResult:
    """The best parameters of one study, with the score they reached and the study's record."""

    params: BurstCoastParams
    fitted: dict[str, float]
    score: float
    h: dict[str, float]
    n_trials: int
    n_failed: int
    seconds: float
    history: list[float]  # best-so-far score after each completed trial
    #: of ``seconds``, the time spent simulating and scoring (the rest is the sampler and the storage)
    objective_seconds: float = 0.0

    def to_record(self) -> dict[str, Any]:
        return {"fitted": self.fitted, "score": self.score, "h": self.h, "n_trials": self.n_trials,
                "n_failed": self.n_failed, "seconds": self.seconds, "objective_seconds": self.objective_seconds}


def check_names(names: Sequence[str]) -> tuple[str, ...]:
    names = tuple(names)
    unknown = [n for n in names if n not in FIT_RANGES]
    if unknown:
        raise ValueError(f"cannot fit {unknown}: the fittable BurstCoastParams fields are {sorted(FIT_RANGES)}")
    if len(set(names)) != len(names):
        raise ValueError(f"a field is named twice in {list(names)}")
    if not names:
        raise ValueError("no field to fit")
    return names


def fit(target: dict[str, np.ndarray] | Sequence[Trajectories], names: Sequence[str] = DEFAULT_FIT, *,
        n_trials: int = 300, sim_hours: float = SIM_HOURS, seed: int = 0, base: BurstCoastParams | None = None,
        storage: str | Path | None = None, study_name: str = "fit",
        progress: Callable[[int, int, float], None] | None = None, sampler_seed: int | None = None,
        observation: Observation | None = None, sampler: str = "tpe", step: float | None = None) -> FitResult:
    """Fit ``names`` so that simulated pairs match ``target`` (episodes or pooled histograms) in mean H.

    Every trial simulates ``sim_hours`` of pairs from ``seed`` with ``base``
    (default: the published parameters) updated with the trial's values. The
    first trial is ``base`` itself, so the fit never ends worse than its start
    on the fitting data. With ``storage`` (a file) the study is kept there and a
    later call with the same ``study_name`` and settings continues it up to
    ``n_trials`` completed trials. ``sampler_seed`` (default ``seed``) seeds the sampler alone.
    ``observation`` is how the target was observed (:class:`Observation`; default: sampled
    at the analysis step); the simulated pairs are observed the same way. ``sampler``:
    ``"tpe"`` (Optuna's multivariate TPE) or ``"cmaes"`` (Optuna's CMA-ES, started at
    ``base`` with a step of a sixth of each range; needs the ``cmaes`` package). ``step`` (CMA-ES only)
    sets that initial step, as a fraction of each range (mapped onto [0, 1]), e.g. smaller for a
    start that is already a fit.
    """
    import optuna

    names = check_names(names)
    if n_trials < 1:
        raise ValueError(f"n_trials must be >= 1; got {n_trials}")
    if not sim_hours > 0:
        raise ValueError(f"sim_hours must be positive; got {sim_hours}")
    if sampler not in SAMPLERS:
        raise ValueError(f"sampler must be one of {list(SAMPLERS)}; got {sampler!r}")
    if step is not None:
        if sampler != "cmaes":
            raise ValueError(f"step is the CMA-ES sampler's initial step; got step={step!r} with sampler {sampler!r}")
        if not (math.isfinite(step) and 0.0 < step <= 1.0):
            raise ValueError(f"step must be in (0, 1] (a fraction of each range); got {step!r}")
    base = base if base is not None else BurstCoastParams.calovi2018()
    target_h = target if isinstance(target, dict) else histograms(target)
    sampler_seed = seed if sampler_seed is None else sampler_seed
    # The data's fingerprint is part of the settings: a study is never continued against other data
    # (e.g. the same files preprocessed differently).
    fingerprint = hashlib.sha256(b"".join(np.ascontiguousarray(target_h[k], dtype=float).tobytes()
                                          for k in sorted(target_h))).hexdigest()[:16]
    settings = {"names": list(names), "sim_hours": sim_hours, "seed": seed, "sampler_seed": sampler_seed,
                "target": fingerprint,
                "base": dataclasses.asdict(base), "ranges": {n: list(FIT_RANGES[n]) for n in names},
                "observation": observation.to_record() if observation is not None else None}
    if sampler != "tpe":
        settings["sampler"] = sampler
    if step is not None:
        settings["step"] = step
    start = {n: min(max(getattr(base, n), FIT_RANGES[n][0]), FIT_RANGES[n][1]) for n in names}
    if sampler == "tpe":
        opt_sampler = optuna.samplers.TPESampler(seed=sampler_seed, multivariate=True,
                                                 n_startup_trials=max(10, 2 * len(names)))
    else:
        import warnings

        # CMA-ES searches every range mapped onto [0, 1] (through the log where the range is log), with a
        # step of 1/6 (Optuna's default) or ``step``, from the base values (``x0`` and ``sigma0``, deprecated by
        # Optuna 4.9 but kept until 6.0: without ``x0`` the search would start at the middle of every range).
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            opt_sampler = optuna.samplers.CmaEsSampler(x0=start, sigma0=step, seed=sampler_seed, n_startup_trials=0,
                                                       warn_independent_sampling=False)
    study = open_study(storage, study_name, settings, opt_sampler, first=start)

    def trial_params(values: dict[str, float]) -> BurstCoastParams:
        return dataclasses.replace(base, **values)

    def objective(trial) -> float:
        values = {n: trial.suggest_float(n, FIT_RANGES[n][0], FIT_RANGES[n][1], log=FIT_RANGES[n][2]) for n in names}
        t = time.perf_counter()
        h = distances(histograms(simulate(trial_params(values), sim_hours, seed, observation=observation)), target_h)
        trial.set_user_attr("objective_seconds", time.perf_counter() - t)
        for k, v in h.items():
            trial.set_user_attr(k, v)
        return h["mean"]

    run_trials(study, objective, n_trials, progress=progress)
    complete = completed(study)[:n_trials]
    top = min(complete, key=lambda t: t.value)
    history = list(np.minimum.accumulate([t.value for t in complete]))
    n_failed = sum(t.state == optuna.trial.TrialState.FAIL for t in study.trials)
    fitted = {n: float(top.params[n]) for n in names}
    h = {k: float(v) for k, v in top.user_attrs.items() if k != "objective_seconds"}
    return FitResult(params=trial_params(fitted), fitted=fitted, score=float(top.value), h=h,
                     n_trials=len(complete), n_failed=n_failed, seconds=float(study.user_attrs.get("seconds", 0.0)),
                     history=[float(x) for x in history],
                     objective_seconds=float(sum(t.user_attrs.get("objective_seconds", 0.0) for t in complete)))


def scaling(target: dict[str, np.ndarray] | Sequence[Trajectories], counts: Sequence[int] = (2, 4, 8, 11), *,
            n_trials: int = 60, sim_hours: float = 1.0, seed: int = 0,
            names: Sequence[str] = DEFAULT_FIT, observation: Observation | None = None,
            sampler: str = "tpe") -> list[dict[str, Any]]:
    """How a fit's cost and result grow with the number of fields: the first ``k`` of ``names``, same budget.

    One row per ``k``: wall seconds, seconds per trial, the share spent simulating and
    scoring (the rest is TPE and its bookkeeping), the best mean H, and the best after a
    quarter and half of the trials.
    """
    target_h = target if isinstance(target, dict) else histograms(target)
    rows = []
    for k in counts:
        r = fit(target_h, list(names)[:k], n_trials=n_trials, sim_hours=sim_hours, seed=seed,
                observation=observation, sampler=sampler)
        rows.append({"k": k, "fields": list(names)[:k], "seconds": r.seconds, "seconds_per_trial": r.seconds / r.n_trials,
                     "objective_share": r.objective_seconds / r.seconds if r.seconds else float("nan"),
                     "best": r.score, "best_at_quarter": r.history[max(0, n_trials // 4 - 1)],
                     "best_at_half": r.history[max(0, n_trials // 2 - 1)]})
    return rows


# --------------------------------------------------------------------------- cross-validation

@dataclass
class Fold:
    """One split: fitted on ``train``, scored on ``test`` (experiment names)."""

    train: list[str]
    test: list[str]
    fit: FitResult
    #: H against the test experiments: the calibrated fish, the published fish, and the training
    #: experiments themselves (the real-vs-real floor of this split).
    h_calibrated: dict[str, float]
    h_calovi: dict[str, float]
    h_real: dict[str, float]

    def to_record(self) -> dict[str, Any]:
        return {"train": self.train, "test": self.test, **self.fit.to_record(),
                "h_calibrated": self.h_calibrated, "h_calovi": self.h_calovi, "h_real_floor": self.h_real}


def make_folds(names: Sequence[str], folds: int | None = None) -> list[list[str]]:
    """Test groups of experiment names: one per experiment (``folds=None``), else ``folds`` groups dealt in turn."""
    names = list(names)
    if len(names) < 2:
        raise ValueError(f"cross-validation over experiments needs at least 2 experiments; got {len(names)}")
    k = len(names) if folds is None else int(folds)
    if not 2 <= k <= len(names):
        raise ValueError(f"folds must be between 2 and the number of experiments ({len(names)}); got {folds}")
    return [names[i::k] for i in range(k)]


def score_fold(experiments: Sequence[Experiment], test: Sequence[str], result: FitResult, *,
               eval_hours: float, eval_seed: int, observation: Observation | None = None) -> Fold:
    """H of the fitted fish, the published fish and the training experiments against the test experiments."""
    train_eps = [e for x in experiments if x.name not in test for e in x.episodes]
    test_h = histograms([e for x in experiments if x.name in test for e in x.episodes])
    cal = histograms(simulate(result.params, eval_hours, eval_seed, observation=observation))
    calovi = histograms(simulate(BurstCoastParams.calovi2018(), eval_hours, eval_seed, observation=observation))
    return Fold(train=[x.name for x in experiments if x.name not in test], test=list(test), fit=result,
                h_calibrated=distances(cal, test_h), h_calovi=distances(calovi, test_h),
                h_real=distances(histograms(train_eps), test_h))


def summarise_folds(folds: Sequence[Fold]) -> dict[str, Any]:
    """Means over folds (and their SD) of every H, and the spread of every fitted value across folds."""
    keys = list(folds[0].h_calibrated)
    out: dict[str, Any] = {}
    for label, attr in (("calibrated", "h_calibrated"), ("calovi2018", "h_calovi"), ("real_floor", "h_real")):
        vals = {k: [getattr(f, attr)[k] for f in folds] for k in keys}
        out[label] = {k: float(np.mean(v)) for k, v in vals.items()}
        out[f"{label}_sd"] = {k: float(np.std(v, ddof=1)) if len(v) > 1 else float("nan") for k, v in vals.items()}
    names = list(folds[0].fit.fitted)
    out["spread"] = {n: {"mean": float(np.mean([f.fit.fitted[n] for f in folds])),
                         "sd": float(np.std([f.fit.fitted[n] for f in folds], ddof=1)) if len(folds) > 1 else float("nan"),
                         "min": float(min(f.fit.fitted[n] for f in folds)),
                         "max": float(max(f.fit.fitted[n] for f in folds))} for n in names}
    return out


def split_floor(experiments: Sequence[Experiment], n_splits: int = 100, seed: int = 0) -> dict[str, float]:
    """Real-vs-real floor: mean H between random halves of the experiments (each experiment one unit)."""
    hs = [histograms(x.episodes) for x in experiments]
    rng = np.random.default_rng(seed)
    n = len(hs)
    if n < 2:
        raise ValueError("the split-half floor needs at least 2 experiments")
    keys = list(hs[0])
    acc: dict[str, list[float]] = {k: [] for k in (*keys, "mean")}
    for _ in range(n_splits):
        perm = rng.permutation(n)
        a = {k: sum(hs[i][k] for i in perm[: n // 2]) for k in keys}
        b = {k: sum(hs[i][k] for i in perm[n // 2:]) for k in keys}
        for k, v in distances(a, b).items():
            acc[k].append(v)
    return {k: float(np.mean(v)) for k, v in acc.items()}
