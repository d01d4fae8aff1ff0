"""Figures of the runner: the sweep's heatmap (or score-vs-parameter plots), the gap ladder, the physics diagnostics."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


_SCORE_LABELS = {
    "lure_error_cm": "lure tracking error (cm)",
    "slip_rate_per_min": "slips per minute",
    "physics_gap_h": "physics gap H vs DLI-ideal",
    "lure_jerk_rms": "lure RMS jerk (m/s³)",
}


def score_label(name: str, exp=None) -> str:
    """A score's axis label; the physics gap of episodes seen through the cameras (or their error model) is the
    physics + perception gap."""
    if name == "physics_gap_h" and exp is not None:
        from lurebot_sim.runner.conditions import CONDITIONS

        tags = CONDITIONS[exp.condition.name].tags if exp.condition.name in CONDITIONS else ()
        if "rendered" in tags or "modelled" in tags:
            return "physics + perception gap H vs DLI-ideal"
    return _SCORE_LABELS.get(name, name)


def plot_sweep(rows, exp, path: Path) -> Path | None:
    """Heatmap of the objective for a 2-parameter grid; else the objective against each parameter."""
    plt = _plt()
    objective = exp.sweep.objective
    names = list(exp.sweep_parameters)
    if not rows:
        return None
    col = lambda n: "param:" + n  # noqa: E731
    path = Path(path)
    is_grid2 = exp.sweep.method == "grid" and len(names) == 2
    if is_grid2:
        xs, ys = exp.sweep_parameters[names[0]], exp.sweep_parameters[names[1]]
        z = np.full((len(ys), len(xs)), np.nan)
        bad = []
        for r in rows:
            try:
                i, j = ys.index(r[col(names[1])]), xs.index(r[col(names[0])])
            except ValueError:
                continue
            if r["status"] == "ok":
                z[i, j] = r.get(objective) if r.get(objective) is not None else np.nan
            else:
                bad.append((j, i, r["status"]))
        fig, ax = plt.subplots(figsize=(6.2, 5))
        im = ax.imshow(z, origin="lower", cmap="viridis_r" if exp.sweep.direction == "minimize" else "viridis",
                       aspect="auto")
        lo, hi = np.nanmin(z) if np.isfinite(z).any() else 0.0, np.nanmax(z) if np.isfinite(z).any() else 1.0
        for i in range(len(ys)):
            for j in range(len(xs)):
                if np.isfinite(z[i, j]):
                    frac = (z[i, j] - lo) / (hi - lo) if hi > lo else 0.5
                    light = frac < 0.5 if exp.sweep.direction == "minimize" else frac > 0.5
                    ax.text(j, i, f"{z[i, j]:.2g}", ha="center", va="center", fontsize=8, color="k" if light else "w")
        for j, i, status in bad:
            ax.text(j, i, "unstable" if status == "unstable" else "failed", ha="center", va="center",
                    fontsize=7, color="red")
        ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs])
        ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys])
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
        fig.colorbar(im, ax=ax, label=score_label(objective, exp))
        ax.set_title(f"{exp.name}: {score_label(objective, exp)}")
    else:
        fig, axes = plt.subplots(1, len(names), figsize=(4 * len(names), 3.6), squeeze=False)
        for ax, n in zip(axes[0], names):
            ok = [r for r in rows if r["status"] == "ok" and r.get(objective) is not None]
            badr = [r for r in rows if r["status"] != "ok"]
            x = [r[col(n)] for r in ok]
            if x and all(isinstance(v, (int, float)) for v in x):
                ax.scatter(x, [r[objective] for r in ok], s=18, label="ok")
                if badr:
                    ymin = min((r[objective] for r in ok), default=0.0)
                    ax.scatter([r[col(n)] for r in badr], [ymin] * len(badr), marker="x", color="red",
                               label="unstable/failed")
                spec = exp.sweep_parameters[n]
                if isinstance(spec, dict) and spec["log"]:
                    ax.set_xscale("log")
            ax.set_xlabel(n)
            ax.set_ylabel(score_label(objective, exp))
        if axes[0][0].get_legend_handles_labels()[0]:
            axes[0][0].legend(fontsize=8)
        fig.suptitle(exp.name)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_gap_ladder(rows, path: Path, splits=None, title: str | None = None) -> Path:
    """Each gap's mean H with its bootstrap SE beside its size-matched floor (mean and 95th percentile) and,
    for the distances to the reference, the reference's split-half floor; per observable H with floor p95."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.4), gridspec_kw={"width_ratios": [1.2, 2.2]})
    names = [r["gap"] for r in rows]
    x = np.arange(len(rows))
    h = [r["H"] for r in rows]
    se = [r["H_se"] if math.isfinite(r["H_se"]) else 0.0 for r in rows]
    colours = {"fish": "tab:purple", "model": "tab:blue", "physics": "tab:orange", "perception": "tab:green",
               "total": "tab:gray"}
    a1.bar(x, h, 0.6, yerr=se, capsize=4, color=[colours.get(n, "tab:gray") for n in names], label="H ± SE")
    fm = np.array([r.get("floor_mean", np.nan) for r in rows], float)
    f95 = np.array([r.get("floor_p95", np.nan) for r in rows], float)
    # The floor as a grey band from its mean to its 95th percentile, across each bar.
    for i in range(len(rows)):
        if np.isfinite(f95[i]):
            a1.fill_between([i - 0.38, i + 0.38], fm[i], f95[i], color="k", alpha=0.25, lw=0,
                            label="floor: mean to p95" if i == 0 else None)
            a1.plot([i - 0.38, i + 0.38], [f95[i]] * 2, color="k", lw=1.2)
        p = rows[i].get("p_value", np.nan)
        word = "" if not np.isfinite(p) else ("resolved" if rows[i].get("resolved") else "within floor")
        if word:
            a1.text(i, max(h[i] + se[i], f95[i] if np.isfinite(f95[i]) else 0) + 0.01,
                    f"{word}\np={p:.2g}", ha="center", va="bottom", fontsize=7)
    shown = False
    for i, r in enumerate(rows):
        s = r.get("split_half")
        if s:
            a1.errorbar(i + 0.3, s["mean"], yerr=s["sd"], fmt="D", ms=4, color="tab:red", capsize=2,
                        label="split-half of the reference" if not shown else None)
            shown = True
    for b in (0.1, 0.2):
        a1.axhline(b, color="k", lw=0.6, ls=":")
    from lurebot_sim.runner.conditions import CONDITIONS

    if splits and not shown:
        for label, v in splits.items():
            v = v["mean"] if isinstance(v, dict) else v
            a1.axhline(v, color="tab:red", lw=0.8, ls="--",
                       label=f"split-half ({CONDITIONS[label].label if label in CONDITIONS else label})")
    a1.set_xticks(x, names)
    tops = [v for v in (*[hh + ee for hh, ee in zip(h, se)], *f95) if np.isfinite(v)]
    a1.set_ylim(0, 1.45 * max(tops + [0.2]))  # room for the words above the bars and for the legend
    a1.legend(fontsize=7, loc="upper left")
    a1.set_ylabel("mean Hellinger distance")
    a1.set_title("gap ladder" + (f"\n{title}" if title else ""), fontsize=10)
    if rows:
        obs = list(rows[0]["per_observable"])
        w = 0.8 / max(len(rows), 1)
        xo = np.arange(len(obs))
        for k, r in enumerate(rows):
            vals = [r["per_observable"].get(o, np.nan) for o in obs]
            err = [r["per_observable_se"].get(o, np.nan) for o in obs]
            err = [e if math.isfinite(e) else 0.0 for e in err]
            xs = xo + (k - (len(rows) - 1) / 2) * w
            a2.bar(xs, vals, w, yerr=err, capsize=2, label=r["gap"], color=colours.get(r["gap"], "tab:gray"))
            fp = r.get("per_observable_floor_p95")
            if fp:
                a2.scatter(xs, [fp.get(o, np.nan) for o in obs], marker="_", s=60, color="k",
                           label="floor p95" if k == 0 else None, zorder=3)
        a2.set_xticks(xo, obs, rotation=20)
        a2.legend(fontsize=8)
        a2.set_ylabel("Hellinger distance")
        a2.set_title("per observable")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_physics_diagnostics(episodes: dict, path: Path) -> Path:
    """Distributions of the lure tracking error and of the lure-magnet offset in the twin's conditions."""
    from lurebot_sim.runner.conditions import CONDITIONS

    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
    for name in CONDITIONS.twin():
        eps = episodes.get(name)
        if not eps:
            continue
        err = np.concatenate([np.asarray(ep.extra["lure_goal_error"], float) for ep in eps]) * 100
        off = np.concatenate([np.asarray(ep.extra["lure_robot_distance"], float) for ep in eps]) * 100
        err, off = err[np.isfinite(err)], off[np.isfinite(off)]
        if len(err):
            a1.hist(err, bins=np.linspace(0, max(np.percentile(err, 99.5), 1e-3), 60), density=True, histtype="step",
                    lw=1.5, label=f"{CONDITIONS[name].label} (median {np.median(err):.2f} cm)")
        off = off[off > 0]
        if len(off):
            # Log bins: the coupled lag (a fraction of a mm) and the slipped tail (cm) both show.
            edges = np.logspace(np.log10(max(off.min(), 1e-4)), np.log10(off.max() * 1.01), 60)
            a2.hist(off, bins=edges, density=False, weights=np.full(len(off), 1.0 / len(off)), histtype="step",
                    lw=1.5, label=CONDITIONS[name].label)
            a2.set_xscale("log")
    a1.set_xlabel("|lure − goal| (cm)")
    a1.set_ylabel("density")
    a1.set_title("lure tracking error")
    a1.legend(fontsize=8)
    a2.set_xlabel("|lure − magnet| (cm, log scale)")
    a2.set_ylabel("fraction of samples")
    a2.set_title("lure–robot offset")
    a2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
