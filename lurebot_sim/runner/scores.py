"""Scores of physics-in-the-loop episodes: lure tracking error, slip rate, smoothness, physics-gap Hellinger.

These are what a sweep point is judged by and what the gap report's physics
section shows. They read only the episode record (positions and the
``extra`` diagnostics written by :mod:`lurebot_sim.runner.closed_loop`).
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np


def lure_errors(ep) -> np.ndarray:
    """Per-sample |lure - goal| in metres, where a goal exists."""
    e = np.asarray(ep.extra["lure_goal_error"], dtype=float)
    return e[np.isfinite(e)]


def lure_jerk_rms(ep) -> float:
    """RMS jerk of the lure, m/s^3, from third differences of its positions: a smoothness score (lower = smoother)."""
    i = ep.agent_index("lure") if "lure" in ep.agents else 0
    p = ep.positions[:, i]
    if len(p) < 4:
        return math.nan
    j = np.diff(p, n=3, axis=0) / ep.dt**3
    j = j[np.all(np.isfinite(j), axis=1)]
    return float(np.sqrt(np.mean(np.sum(j**2, axis=1)))) if len(j) else math.nan


def _counted(ep) -> dict[str, float]:
    """The episode's minutes and the counts its record carries."""
    counts = ep.metadata.get("counts", {})
    return {
        "minutes": ep.n_samples * ep.dt / 60.0,
        "slips": int(counts.get("slips", 0)),
        "recaptures": int(counts.get("recaptures", 0)),
        "rejected_dli_samples": int(counts.get("policy_dli_rejected_draws", 0)),
        "pid_saturations": int(sum(v for k, v in counts.items() if k.startswith("policy_") and "satur" in k)),
    }


def episode_diagnostics(ep) -> dict[str, float]:
    """One episode's physics diagnostics in display units (cm, per minute)."""
    err = lure_errors(ep)
    c = _counted(ep)
    minutes = c["minutes"]
    coupled = np.asarray(ep.extra.get("coupled", np.array([np.nan])), dtype=float)
    dist = np.asarray(ep.extra.get("lure_robot_distance", np.array([np.nan])), dtype=float)
    return {
        "lure_error_cm": float(np.mean(err) * 100) if len(err) else math.nan,
        "lure_error_median_cm": float(np.median(err) * 100) if len(err) else math.nan,
        "lure_error_p95_cm": float(np.percentile(err, 95) * 100) if len(err) else math.nan,
        "lure_robot_offset_cm": float(np.nanmean(dist) * 100),
        "coupled_fraction": float(np.nanmean(coupled)),
        "slips": c["slips"],
        "recaptures": c["recaptures"],
        "slip_rate_per_min": c["slips"] / minutes if minutes > 0 else math.nan,
        "lure_jerk_rms": lure_jerk_rms(ep),
        "rejected_dli_samples": c["rejected_dli_samples"],
        "pid_saturations": c["pid_saturations"],
        "minutes": minutes,
    }


def episode_totals(ep) -> dict[str, float]:
    """What pools over episodes, as sums: the lure error's sum (m) and sample count, minutes, slips,
    re-captures, rejected DLI draws and PID saturations. Small enough for a worker to send back."""
    return _totals(ep, lure_errors(ep))


def _totals(ep, err: np.ndarray) -> dict[str, float]:
    return {"lure_error_sum_m": float(err.sum()), "lure_error_samples": int(err.size), **_counted(ep)}


def pooled_totals(totals: Sequence[dict]) -> dict[str, Any]:
    """The pooled scores of :func:`episode_totals` of several episodes: the lure error the mean over all samples
    with a goal (cm), the slip rate total slips over total minutes, the counts summed."""
    n = sum(t["lure_error_samples"] for t in totals)
    minutes = sum(t["minutes"] for t in totals)
    slips = sum(t["slips"] for t in totals)
    return {
        "lure_error_cm": sum(t["lure_error_sum_m"] for t in totals) / n * 100 if n else math.nan,
        "slip_rate_per_min": slips / minutes if minutes > 0 else math.nan,
        "slips": slips,
        "recaptures": sum(t["recaptures"] for t in totals),
        "rejected_dli_samples": sum(t["rejected_dli_samples"] for t in totals),
        "pid_saturations": sum(t["pid_saturations"] for t in totals),
        "episodes": len(totals),
        "sim_seconds": minutes * 60.0,
    }


def point_scores(episodes: Sequence, reference: Sequence | None = None) -> dict[str, Any]:
    """Scores of a set of DLI-BP episodes (a sweep point), pooled over episodes.

    ``lure_error_cm`` is the mean over all samples with a goal;
    ``slip_rate_per_min`` total slips over total minutes; ``physics_gap_h`` the
    mean Hellinger distance (six observables) between these episodes and the
    ``reference`` (DLI-ideal) set, NaN without a reference.
    """
    errs = [lure_errors(ep) for ep in episodes]
    err = np.concatenate(errs) if errs else np.zeros(0)
    pooled = pooled_totals([_totals(ep, e) for ep, e in zip(episodes, errs)])
    out = {
        # the mean of all samples at once, as numpy sums them (not the per-episode sums' quotient)
        "lure_error_cm": float(np.mean(err) * 100) if len(err) else math.nan,
        "slip_rate_per_min": pooled["slip_rate_per_min"],
        "lure_jerk_rms": float(np.nanmean([lure_jerk_rms(ep) for ep in episodes])) if episodes else math.nan,
        **{k: pooled[k] for k in ("slips", "recaptures", "rejected_dli_samples", "pid_saturations", "episodes",
                                  "sim_seconds")},
        "physics_gap_h": math.nan,
    }
    if reference:
        from lurebot_sim.analysis import compare

        c = compare(list(reference), list(episodes), n_boot=1, seed=0)
        out["physics_gap_h"] = float(c.mean)
    return out
