"""Multi-objective sweeps (Optuna's NSGA-II) and the comparison of lure controllers.

**The sweep.** ``[sweep] method = "nsga2"`` searches the swept parameters for the
trade-off between several scores of :mod:`lurebot_sim.runner.scores` at once
(``[pareto] objectives``, all minimised; default: the physics gap, slips per
minute, the lure–goal error) with Optuna's NSGA-II sampler, ``[pareto]
population`` trials a generation. It runs inside :func:`lurebot_sim.runner.sweep.run_sweep`,
so it has everything the other sweeps have: the same per-point work
(common random numbers, the DLI-ideal reference kept in ``out/reference``),
rows streamed to ``sweep.csv`` as points finish, unstable points recorded, a
killed sweep resumed by the same command. The CSV is the study's memory: on a
resume every finished row is told to a fresh study with its generation (the
``generation`` column), so NSGA-II picks up at the generation it had reached
(the sampler's random stream restarts from the seed, so a resumed search is not
the bit-for-bit continuation of an uninterrupted one). When the sweep ends the
non-dominated rows are written to ``pareto.csv`` and drawn in ``pareto.png``.

**The comparison** (``lurebot-sim compare-controllers``): each design is a
DLI-BP experiment file with overrides; all run the same seeds, against one
DLI-ideal reference set, and each gets the physics gap (mean and per
observable, each with its size-matched permutation floor), the lure–goal
error, slips per minute and the controller's CPU time per 30 Hz cycle
(:func:`cycle_cost`). Episode folders are manifest-checked and resumed as ``run``
does (``out/<design>``, ``out/dli_ideal``).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from lurebot_sim import cliflags
from lurebot_sim.runner.executors import WorkerLost, run_all
from lurebot_sim.runner.table import param_column

#: Generation of a trial in NSGA-II's bookkeeping (Optuna's GA samplers keep it in a trial system attribute).
GENERATION_KEY = "NSGAIISampler:generation"


# --------------------------------------------------------------------------- the front


def dominates(a: Sequence[float], b: Sequence[float]) -> bool:
    """``a`` dominates ``b`` (minimisation): no worse in every objective and better in one."""
    return all(x <= y for x, y in zip(a, b)) and any(x < y for x, y in zip(a, b))


def pareto_front(rows: Sequence[dict[str, Any]], objectives: Sequence[str]) -> list[dict[str, Any]]:
    """The rows (status ok, every objective finite) that no other such row dominates, in their order."""
    ok = [r for r in rows if r.get("status") == "ok"
          and all(isinstance(r.get(o), (int, float)) and math.isfinite(r[o]) for o in objectives)]
    vals = [[float(r[o]) for o in objectives] for r in ok]
    return [r for i, r in enumerate(ok) if not any(dominates(vals[j], vals[i]) for j in range(len(ok)) if j != i)]


def pareto_settings(exp) -> tuple[tuple[str, ...], int]:
    """``[pareto] objectives`` and ``population`` of a sweep (defaults when the table is absent)."""
    from lurebot_sim.runner.config import ParetoTable

    p = exp.pareto or ParetoTable()
    return tuple(p.objectives), p.population


def write_front(rows: Sequence[dict[str, Any]], exp, out_dir: Path, log=print) -> tuple[Path, Path | None]:
    """``pareto.csv`` (the non-dominated rows) and ``pareto.png`` (every point, the front marked)."""
    objectives, _ = pareto_settings(exp)
    front = pareto_front(rows, objectives)
    out_dir = Path(out_dir)
    path = out_dir / "pareto.csv"
    cols = ["point_id"] + [c for c in (rows[0].keys() if rows else []) if c.startswith("param:")] + list(objectives)
    extra = [c for c in ("generation", "slips", "episodes", "sim_seconds") if rows and c in rows[0]]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols + extra, extrasaction="ignore")
        w.writeheader()
        for r in sorted(front, key=lambda r: r[objectives[0]]):
            w.writerow(r)
    fig = None
    try:
        fig = plot_front(rows, front, objectives, out_dir / "pareto.png", title=exp.name, exp=exp)
    except Exception as exc:  # a figure must never lose the table
        log(f"Pareto figure not written: {exc!r}")
    return path, fig


def plot_front(rows, front, objectives: Sequence[str], path: Path, title: str = "", exp=None) -> Path:
    """Each pair of objectives: every ok point (grey), the non-dominated ones (colour = the next objective);
    ``exp``, the sweep, names its scores (:func:`~lurebot_sim.runner.plots.score_label`)."""
    from lurebot_sim.runner.plots import _plt, score_label

    plt = _plt()
    pairs = [(objectives[i], objectives[j]) for i in range(len(objectives)) for j in range(i + 1, len(objectives))]
    fig, axes = plt.subplots(1, len(pairs), figsize=(4.6 * len(pairs), 4.0), squeeze=False)
    ok = [r for r in rows if r.get("status") == "ok"]
    ids = {r["point_id"] for r in front}
    for ax, (a, b) in zip(axes[0], pairs):
        third = next((o for o in objectives if o not in (a, b)), None)
        ax.scatter([r[a] for r in ok if r["point_id"] not in ids], [r[b] for r in ok if r["point_id"] not in ids],
                   s=14, color="0.7", label="dominated")
        c = [r[third] for r in front] if third else None
        sc = ax.scatter([r[a] for r in front], [r[b] for r in front], s=34, c=c, cmap="viridis", edgecolor="k",
                        label="Pareto front")
        if third:
            fig.colorbar(sc, ax=ax, label=score_label(third, exp))
        ax.set_xlabel(score_label(a, exp))
        ax.set_ylabel(score_label(b, exp))
        ax.legend(fontsize=7)
    fig.suptitle(f"{title}: {len(front)} non-dominated of {len(ok)} points")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


# --------------------------------------------------------------------------- the NSGA-II search


def optuna_distributions(exp) -> dict[str, Any]:
    """Optuna's distribution of each swept parameter: a list is categorical, a range ``{low, high, log}`` a float."""
    from optuna.distributions import CategoricalDistribution, FloatDistribution

    return {name: CategoricalDistribution(spec) if isinstance(spec, list)
            else FloatDistribution(spec["low"], spec["high"], log=spec["log"])
            for name, spec in exp.sweep_parameters.items()}


def run_nsga2(exp, table, executor, evaluate: Callable, context, progress: bool, log, retry=(), *,
              point_type, lost_row: Callable) -> int:
    """Ask NSGA-II for ``[sweep] n_points`` trials, ``executor.workers`` at a time; returns how many ran now.

    Called by :func:`lurebot_sim.runner.sweep.run_sweep`, which owns the table, the executor and the
    reference, and hands over its point type and its row for a lost point (so that this module does not
    import the sweep driver back); every row gets its trial's ``generation``.
    """
    import optuna
    from optuna.trial import TrialState, create_trial

    n_points = exp.sweep.n_points
    objectives, population = pareto_settings(exp)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    dists = optuna_distributions(exp)
    sampler = optuna.samplers.NSGAIISampler(population_size=population, seed=exp.seed)
    study = optuna.create_study(directions=["minimize"] * len(objectives), sampler=sampler)

    def tell_row(row):
        params = {n: row[param_column(n)] for n in dists}
        values = [row.get(o) for o in objectives]
        attrs = {GENERATION_KEY: int(row["generation"])} if _finite(row.get("generation")) else {}
        if row["status"] == "ok" and all(_finite(v) for v in values):
            study.add_trial(create_trial(params=params, distributions=dists, values=[float(v) for v in values],
                                         system_attrs=attrs))
        else:
            study.add_trial(create_trial(params=params, distributions=dists, state=TrialState.FAIL,
                                         system_attrs=attrs))

    for row in table.rows:
        tell_row(row)
    if retry:
        again = [(point_type(r["point_id"], {n: r[param_column(n)] for n in dists}), r.get("generation"))
                 for r in retry]
        rows: list[dict[str, Any]] = []
        run_all(executor, evaluate, [(exp, p, context) for p, _ in again],
                on_result=lambda i, r: rows.append({**r, "generation": again[i][1]}),
                on_lost=lambda i, err: rows.append({**lost_row(again[i][0], err), "generation": again[i][1]}))
        for row in rows:
            table.append(row)
            tell_row(row)
    n_done = len(table.rows)
    if n_done:
        log(f"resuming {table.path}: {n_done} of {n_points} trials already done")
    remaining = n_points - n_done
    bar = cliflags.bar(n_points, "nsga2", progress, "points", n_done)
    pending: dict[Any, tuple] = {}
    next_index = n_done

    def record(trial, row):
        table.append(row)
        values = [row.get(o) for o in objectives]
        if row["status"] == "ok" and all(_finite(v) for v in values):
            study.tell(trial, [float(v) for v in values])
        else:
            study.tell(trial, state=TrialState.FAIL)
        bar.update(1)

    try:
        while remaining > 0 or pending:
            while remaining > 0 and len(pending) < executor.workers:
                trial = study.ask(dists)
                frozen = study.get_trials(deepcopy=False)[trial.number]
                generation = frozen.system_attrs.get(GENERATION_KEY)
                if generation is None:
                    generation = sampler.get_trial_generation(study, frozen)
                point = point_type(f"n{next_index:05d}", dict(trial.params))
                next_index += 1
                remaining -= 1
                twin = _evaluated(table.rows, point.params)
                if twin is not None:
                    # NSGA-II's crossover and mutation can hand back a point already run; every point runs the
                    # same episode seeds, so its episodes would be those of the earlier one: not run again.
                    record(trial, {**twin, "point_id": point.point_id, "generation": generation, "wall_s": 0.0,
                                   "reason": f"the same parameters as {twin['point_id']}: its scores, not run "
                                             "again", "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S")})
                    continue
                pending[executor.submit(evaluate, exp, point, context)] = (trial, point, generation, 0)
            if not pending:
                continue
            fut = next(iter(executor.as_completed(list(pending))))
            trial, point, generation, lost = pending.pop(fut)
            try:
                row = fut.result()
            except BrokenProcessPool:
                # A worker died: the pool restarts and the trials in flight run again (twice at most each).
                inflight = [(trial, point, generation, lost)] + list(pending.values())
                pending.clear()
                executor.restart()
                for t, pt, g, k in inflight:
                    if k + 1 > 2:
                        record(t, {**lost_row(pt, WorkerLost(
                            f"the worker process running {pt.point_id} died {k + 1} times (killed or out of "
                            "memory)")), "generation": g})
                    else:
                        pending[executor.submit(evaluate, exp, pt, context)] = (t, pt, g, k + 1)
                continue
            record(trial, {**row, "generation": generation})
    finally:
        bar.close()
    return n_points - n_done


def _evaluated(rows: Sequence[dict[str, Any]], params: dict[str, Any]) -> dict[str, Any] | None:
    """The first finished row (status ok) whose swept parameters are exactly ``params``, else None."""
    def same(a, b):
        try:
            return float(a) == float(b)
        except (TypeError, ValueError):
            return str(a) == str(b)

    for row in rows:
        if row.get("status") == "ok" and all(same(row.get(param_column(n)), v) for n, v in params.items()):
            return row
    return None


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


# --------------------------------------------------------------------------- the controllers' cost


def cycle_cost(exp, seed: int = 0, seconds: float = 20.0) -> dict[str, float]:
    """CPU time of the policy's call (DLI behaviour + controller) per 30 Hz cycle, on this thread.

    A DLI-BP episode of ``seconds`` is stepped with ``exp``'s policy; only the policy's
    calls are timed (``time.thread_time_ns``, so other processes on the machine do not
    count). Returns the median over all cycles (a cycle without a DLI call), the mean
    (the DLI's call every 0.12 s included) and the median of the cycles with a DLI call, in µs.
    """
    from lurebot_sim.runner.closed_loop import controller_parts, load_network, make_env, make_policy

    env = make_env(exp, seed)
    network = load_network(exp.dli.weights)
    policy = make_policy([controller_parts(exp, seed, env.control_timestep(), env.physics.wheel_base(), network)])
    ts = env.reset()
    n = int(round(seconds / env.control_timestep()))
    times, with_dli = [], []
    for _ in range(n):
        t0 = time.thread_time_ns()
        action = policy(ts)
        times.append((time.thread_time_ns() - t0) / 1e3)
        with_dli.append(bool(policy.record["dli_sample"][0]))
        ts = env.step(action)
    t = np.array(times)
    w = np.array(with_dli)
    return {"median_us": float(np.median(t)), "mean_us": float(np.mean(t)),
            "median_dli_cycle_us": float(np.median(t[w])) if w.any() else math.nan,
            "median_plain_cycle_us": float(np.median(t[~w])) if (~w).any() else math.nan, "cycles": n}


# --------------------------------------------------------------------------- the comparison


def parse_design(spec: str) -> tuple[str, str, dict[str, Any]]:
    """``NAME=FILE[,table.key=VALUE...]`` -> (name, file, overrides); each override a setting
    (:func:`lurebot_sim.cliflags.setting`: VALUE in TOML, ``0.05``, ``"hold"``, a bare word a string)."""
    name, sep, rest = spec.partition("=")
    if not sep or not name or not rest:
        raise ValueError(f"a design is NAME=FILE[,table.key=value...]; got {spec!r}")
    parts = cliflags.split_outside(rest)
    try:
        return name, parts[0], dict(cliflags.setting(p) for p in parts[1:])
    except cliflags.FlagError as exc:
        raise ValueError(f"design {name!r}: an override {exc}") from None


def compare_designs(designs: Sequence[tuple[str, str, dict[str, Any]]], out: str | Path, *, episodes: int,
                    duration: float, seed: int | None = None, tracked: dict[str, tuple[int, float]] | None = None,
                    n_boot: int = 200, n_perm: int = 1000, workers: int = 1, fresh: bool = False,
                    cost_seconds: float = 20.0, log=print, settings: dict[str, Any] | None = None,
                    progress: bool = False) -> list[dict[str, Any]]:
    """Run every design's DLI-BP episodes (and, for the names in ``tracked``, DLI-BP-tracked episodes of
    the given sizes) beside one DLI-ideal reference of the same size; returns one row per design and
    condition, written to ``out/comparison.csv`` and ``out/comparison.md``.

    ``seed`` replaces every file's ``[experiment] seed`` (a held-out seed set); ``settings`` (dotted
    overrides) apply to every design, under its own; the reference uses the first design's settings.
    """
    from lurebot_sim.analysis import compare
    from lurebot_sim.runner.config import load_dli_bp
    from lurebot_sim.runner.episodes import check_size, run_condition
    from lurebot_sim.runner.scores import point_scores
    from lurebot_sim.trajectories import read_trajectories

    common = {**(settings or {}), "condition.episodes": episodes, "condition.duration": float(duration),
              "execution.workers": workers, "execution.progress": progress}
    if seed is not None:
        common["experiment.seed"] = int(seed)
    exps = []
    for name, path, overrides in designs:
        e = load_dli_bp(path, f"compare-controllers (design {name!r})")
        exps.append((name, e.with_overrides({**common, **overrides})))
    first = exps[0][1]
    ref_exp = first.with_overrides({"condition.name": "dli_ideal"})
    # Every file read and every size checked before the folder is made: a bad design leaves nothing behind.
    sized = [ref_exp] + [e for _, e in exps]
    for name, e in exps:
        if tracked and name in tracked:
            sized.append(e.with_overrides({"condition.name": "dli_bp_tracked", "condition.episodes": tracked[name][0],
                                           "condition.duration": float(tracked[name][1])}))
    check_size(sized, out, f"comparing {len(exps)} design(s)")
    out = cliflags.writable_dir(out)
    log(f"reference: DLI-ideal, {episodes} × {duration:g} s")
    ref = [read_trajectories(f) for f in run_condition(ref_exp, out / "dli_ideal", fresh=fresh, log=log)]
    rows = []
    for name, e in exps:
        runs = [("dli_bp", e, episodes, duration)]
        if tracked and name in tracked:
            te, td = tracked[name]
            runs.append(("dli_bp_tracked", e.with_overrides({"condition.name": "dli_bp_tracked",
                                                             "condition.episodes": te, "condition.duration": float(td)}),
                         te, td))
        for cond, ce, n, d in runs:
            folder = out / (name if cond == "dli_bp" else f"{name}_tracked")
            t0 = time.perf_counter()
            eps = [read_trajectories(f) for f in run_condition(ce, folder, fresh=fresh, log=log)]
            wall = time.perf_counter() - t0
            sc = point_scores(eps, None)
            c = compare(ref, eps, n_boot=n_boot, n_perm=n_perm, seed=0, label_a="3 DLI-ideal",
                        label_b=f"{name} {cond}")
            cpu = sum(float(ep.metadata.get("thread_cpu_seconds", math.nan)) for ep in eps)
            row = {"design": name, "condition": cond, "episodes": n, "duration_s": d,
                   "H": c.mean, "H_se": c.mean_se, "floor_mean": c.floor_mean(), "floor_p95": c.floor_p95(),
                   "p": c.p_value(), "resolved": c.resolved(),
                   **{f"H_{k}": c.h[k] for k in c.keys}, **{f"floor_p95_{k}": c.floor_p95(k) for k in c.keys},
                   "lure_error_cm": sc["lure_error_cm"], "slip_rate_per_min": sc["slip_rate_per_min"],
                   "slips": sc["slips"], "episode_cpu_s": cpu, "wall_s": wall,
                   "overrides": json.dumps(dict(next(o for nm, _, o in designs if nm == name)))}
            if cond == "dli_bp":
                row.update({f"cycle_{k}": v for k, v in cycle_cost(e, seed=0, seconds=cost_seconds).items()})
            rows.append(row)
            _write_rows(rows, out)   # as each design finishes: an interrupted comparison keeps its rows
            log(f"{name:>16} {cond:<15} H {c.mean:.3f} ± {c.mean_se:.3f} (floor p95 {c.floor_p95():.3f}, "
                f"p {c.p_value():.3f})  error {sc['lure_error_cm']:.2f} cm  slips {sc['slip_rate_per_min']:.2f}/min")
    _write_rows(rows, out)
    return rows


def _write_rows(rows, out: Path) -> None:
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(out / "comparison.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    obs = [k[2:] for k in keys if k.startswith("H_") and k != "H_se"]
    head = ("| design | condition | size | physics gap H ± SE [floor p95; p] | "
            + " | ".join(f"H_{o} [p95]" for o in obs)
            + " | lure–goal error | slips / min | CPU per cycle: median, mean |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        cost = (f"{r['cycle_median_us']:.0f} µs, {r['cycle_mean_us']:.0f} µs" if "cycle_median_us" in r
                and _finite(r.get("cycle_median_us")) else "–")
        per = " | ".join(f"{r.get('H_' + o, math.nan):.3f} [{r.get('floor_p95_' + o, math.nan):.3f}]" for o in obs)
        lines.append(f"| {r['design']} | {r['condition']} | {r['episodes']} × {r['duration_s']:g} s | "
                     f"{r['H']:.3f} ± {r['H_se']:.3f} [{r['floor_p95']:.3f}; {r['p']:.3f}] | {per} | "
                     f"{r['lure_error_cm']:.2f} cm | {r['slip_rate_per_min']:.2f} | {cost} |")
    (out / "comparison.md").write_text("\n".join(lines) + "\n")


# --------------------------------------------------------------------------- the command


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("designs", nargs="+", metavar="NAME=FILE[,table.key=value...]",
                        help="a design: a DLI-BP experiment file and overrides, e.g. "
                             "'tracker=experiments/dli_bp_best.toml,controller.lead=0.08'")
    cliflags.add_out(parser, resumable=True, what="output folder (episodes and the tables)")
    parser.add_argument("--episodes", type=cliflags.count, default=24, help="DLI-BP and DLI-ideal episodes per design")
    parser.add_argument("--duration", type=cliflags.positive, default=600.0, help="seconds per episode")
    cliflags.add_seed(parser, None, "replaces every file's [experiment] seed (held-out seeds)")
    parser.add_argument("--tracked", action="append", default=[], metavar="NAME:EPISODES:SECONDS",
                        help="also run this design with perception in the loop (DLI-BP-tracked) at this size")
    cliflags.add_set(parser, "every design's experiment (under the design's own overrides)")
    cliflags.add_workers(parser, 1)
    cliflags.add_n_boot(parser)
    cliflags.add_progress(parser)


def run(args: argparse.Namespace) -> int:
    designs = [parse_design(s) for s in args.designs]
    names = [d[0] for d in designs]
    if len(set(names)) != len(names):
        raise ValueError(f"design names must differ; got {names}")
    tracked = {}
    for t in args.tracked:
        name, _, size = t.partition(":")
        n, _, secs = size.partition(":")
        try:
            size = (int(n), float(secs))
        except ValueError:
            size = None
        if name not in names or size is None or size[0] < 1 or not (math.isfinite(size[1]) and size[1] > 0):
            raise ValueError(f"--tracked is NAME:EPISODES:SECONDS with NAME one of {names}, EPISODES >= 1 and "
                             f"SECONDS > 0; got {t!r}")
        tracked[name] = size
    compare_designs(designs, args.out, episodes=args.episodes, duration=args.duration, seed=args.seed,
                    tracked=tracked, n_boot=args.n_boot, workers=args.workers, fresh=args.fresh,
                    settings=cliflags.settings(args.settings), progress=cliflags.progress(args))
    print(Path(args.out, "comparison.md").read_text())
    return 0
