"""Optuna studies kept in journal files: the one way both calibrations (fish, twin) open, resume and run a fit.

A study lives in a journal file. Opening it again with the same settings continues
it from its completed trials (a fit interrupted by Ctrl-C or a killed process loses
at most the trial it was running); opening it with other settings is refused, naming
the settings that differ, so a study is never continued against other data or ranges.
A trial the objective refuses (a parameter set the model cannot simulate: ``ValueError``,
``RuntimeError``, ``FloatingPointError``) is recorded as failed, with its error, and counted.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Callable

#: Errors of an objective that mean "this parameter set cannot be simulated", not a bug.
REFUSED = (ValueError, RuntimeError, FloatingPointError)


class StudySettingsError(ValueError):
    """A journal holds a study started with other settings."""


def _plain(value: Any) -> Any:
    """``value`` as JSON gives it back (tuples as lists, numpy numbers as floats): how a journal stores it."""
    return json.loads(json.dumps(value, default=float))


def open_study(journal: str | Path | None, name: str, settings: dict[str, Any], sampler, *,
               first: dict[str, float] | None = None):
    """The study ``name`` in ``journal`` (in memory when None), created or continued; minimising.

    A new study records ``settings`` and the code version, and enqueues ``first`` (the starting point,
    e.g. the current values) as its first trial. An existing one must hold the same ``settings``.
    """
    import optuna

    from lurebot_sim.provenance import code_version

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = None
    if journal is not None:
        journal = Path(journal)
        journal.parent.mkdir(parents=True, exist_ok=True)
        storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(journal)))
    study = optuna.create_study(study_name=name, storage=storage, sampler=sampler, direction="minimize",
                                load_if_exists=True)
    settings = _plain(settings)
    old = study.user_attrs.get("settings")
    if old is None:
        study.set_user_attr("settings", settings)
        study.set_user_attr("code_version", code_version())  # the code the trials ran with
        if first is not None and not study.trials:
            study.enqueue_trial(first)
    elif old != settings:
        differ = sorted(k for k in set(old) | set(settings) if old.get(k) != settings.get(k))
        raise StudySettingsError(f"{journal}: study {name!r} was started with other settings "
                                 f"({', '.join(differ)}); start it afresh (--fresh) or give another --out")
    return study


def completed(study) -> list:
    """The study's completed trials, in the order they ran."""
    import optuna

    return [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]


def run_trials(study, objective: Callable[[Any], float], n_trials: int, *,
               progress: Callable[[int, int, float], None] | None = None) -> int:
    """Ask and tell until the study holds ``n_trials`` completed trials; returns the failures of this call.

    ``objective(trial)`` returns the value to minimise. A refused trial (:data:`REFUSED`) is told as
    failed with its error in the trial's ``error`` attribute; more failures in one call than
    ``n_trials`` raise ``RuntimeError`` (the ranges do not give a simulable model). The study's
    ``seconds`` attribute accumulates the wall time spent over every call.
    """
    import optuna

    done = [t.value for t in completed(study)]
    t0 = time.perf_counter()
    seconds_before = float(study.user_attrs.get("seconds", 0.0))
    failed = 0
    while len(done) < n_trials:
        trial = study.ask()
        try:
            value = float(objective(trial))
        except REFUSED as exc:
            trial.set_user_attr("error", f"{type(exc).__name__}: {str(exc)[:300]}")
            study.tell(trial, state=optuna.trial.TrialState.FAIL)
            failed += 1
            if failed > n_trials:
                raise RuntimeError(f"study {study.study_name!r}: {failed} failed trials (last: {exc}); the ranges "
                                   "do not give a model that can be simulated") from None
        else:
            study.tell(trial, value)
            done.append(value)
            if progress:
                progress(len(done), n_trials, min(done))
        study.set_user_attr("seconds", seconds_before + time.perf_counter() - t0)
    return failed
