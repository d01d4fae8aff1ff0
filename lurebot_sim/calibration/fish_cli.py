"""``lurebot-sim calibrate-fish``: fit the burst-and-coast parameters to recorded pairs, cross-validated over experiments.

Writes a TOML file whose ``[fish]`` table is usable as is (``BurstCoastParams.from_toml``)
and whose other tables record the data, the command, the scores and the spread
of the fitted values across folds. Studies are kept in a work folder (default
``OUT`` with the suffix ``.study``): an interrupted run continues when it is
started again with the same command.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from lurebot_sim import cliflags
from lurebot_sim.calibration import fish as cal
from lurebot_sim.provenance import code_version


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("data", nargs="+", metavar="DATA",
                        help="recorded pairs: files or folders, one experiment per file (raw tracker files are preprocessed)")
    parser.add_argument("--fps", type=cliflags.positive, default=None,
                        help="frame rate of raw tracker files that do not record it (e.g. 30 for the rummy-nose pairs)")
    cliflags.add_out(parser, suffix=".toml", name="fish_params.toml", resumable=True,
                     what="output TOML ([fish] table + provenance); the studies are kept in --work")
    parser.add_argument("--fit", nargs="+", default=list(cal.DEFAULT_FIT), metavar="FIELD",
                        help=f"BurstCoastParams fields to fit (default: {' '.join(cal.DEFAULT_FIT)}; "
                             f"fittable: {' '.join(sorted(cal.FIT_RANGES))})")
    parser.add_argument("--trials", type=cliflags.count, default=300, help="completed trials per fit")
    parser.add_argument("--sim-hours", type=cliflags.simulated("h"), default=cal.SIM_HOURS, help="hours of simulated pairs per trial")
    parser.add_argument("--eval-hours", type=cliflags.simulated("h"), default=4.0,
                        help="hours of simulated pairs (fresh seed) that score each fit on its held-out experiments")
    parser.add_argument("--folds", type=cliflags.at_least(2), default=None,
                        help="cross-validation folds over experiments (default: one per experiment, leave-one-out)")
    parser.add_argument("--no-cv", action="store_true", help="fit on all experiments only")
    cliflags.add_seed(parser, 0, "seeds the sampler and the simulations")
    parser.add_argument("--sampler", choices=cal.SAMPLERS, default="tpe",
                        help="Optuna sampler: tpe (multivariate TPE) or cmaes (CMA-ES from the published values; "
                             "needs the cmaes package)")
    parser.add_argument("--start", default=None, metavar="TOML",
                        help="start every fit from an earlier calibration file instead of the published values: each "
                             "fold from that file's fit of the same test group (fitted without it), the fit on all "
                             "experiments from its [fish] table; the other fields keep that table's values")
    parser.add_argument("--neighbours", choices=("nearest", "influential"), default=None,
                        help="the neighbour rule of every fit (BurstCoastParams.neighbour_selection; default: the "
                             "start's, the published nearest)")
    parser.add_argument("--perceived", type=cliflags.count, default=None, metavar="K",
                        help="neighbours each fish reacts to (BurstCoastParams.n_perceived; default: the start's, 1)")
    parser.add_argument("--step", type=cliflags.positive, default=None,
                        help="CMA-ES's initial step as a fraction of each range (default 1/6)")
    cliflags.add_workers(parser, 1, "fits run in parallel processes")
    cliflags.add_progress(parser)
    parser.add_argument("--work", default=None, help="folder of the studies (default: OUT with suffix .study)")
    parser.add_argument("--scaling", nargs="+", type=cliflags.count, default=None, metavar="K",
                        help="instead of calibrating: fit the first K fields of --fit on all experiments, for each K, "
                             "with the same --trials, and print wall time, time per trial and the best mean H")
    parser.add_argument("--figure", default=None, metavar="PNG",
                        help="also draw the PDFs of the recorded pairs, the calibrated and the published fish")


# --------------------------------------------------------------------------- TOML


def _toml_value(v: Any) -> str:
    if v is None:
        return '"none"'  # TOML has no null (e.g. a preprocessing setting that is off)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} to TOML")


def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)


def dumps_toml(doc: dict[str, Any], comment: str = "") -> str:
    """A TOML document from nested dicts: dicts of dicts become tables, lists of dicts arrays of tables."""
    lines = [f"# {line}" for line in comment.splitlines()]

    def table(prefix: str, d: dict[str, Any], array: bool = False):
        scalars = {k: v for k, v in d.items() if not _is_table(v) and not _is_table_array(v)}
        if prefix and (scalars or array):  # a table of tables alone needs no header
            lines.append("")
            lines.append(f"[[{prefix}]]" if array else f"[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{_key(k)} = {_toml_value(v)}")
        for k, v in d.items():
            name = f"{prefix}.{_key(k)}" if prefix else _key(k)
            if _is_table(v):
                table(name, v)
            elif _is_table_array(v):
                for item in v:
                    table(name, item, array=True)

    table("", doc)
    return "\n".join(lines).lstrip("\n") + "\n"


def _is_table(v) -> bool:
    return isinstance(v, dict)


def _is_table_array(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


# --------------------------------------------------------------------------- running




def _fit_all(tasks: dict[str, tuple], workers: int, notes: Path, bar) -> dict[str, cal.FitResult]:
    """Every fit, ``workers`` at a time; ``bar`` counts the trials done, as the fits note them in ``notes``."""
    notes.mkdir(parents=True, exist_ok=True)

    def tick():
        bar.n = sum(int(f.read_text() or 0) for f in notes.iterdir())
        bar.refresh()

    if workers == 1:
        return {label: _fit_job(*task, note=notes / label, tick=tick) for label, task in tasks.items()}
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {label: pool.submit(_fit_job, *task, note=notes / label) for label, task in tasks.items()}
        while wait(list(futures.values()), timeout=1.0).not_done:
            tick()
        return {label: f.result() for label, f in futures.items()}


def _fit_job(label: str, target: dict, names: list[str], trials: int, sim_hours: float, seed: int,
             storage: str, sampler_seed: int, observation: cal.Observation | None = None,
             sampler: str = "tpe", base=None, step: float | None = None, note: Path | None = None,
             tick=None) -> cal.FitResult:
    every = max(1, trials // 10)
    t0 = time.perf_counter()

    def progress(i, n, best):
        if i % every == 0 or i == n:
            print(f"  [{label}] trial {i}/{n}, best mean H {best:.4f} ({time.perf_counter() - t0:.0f} s)", flush=True)
        if note is not None:
            Path(note).write_text(str(i))
        if tick is not None:
            tick()

    return cal.fit(target, names, n_trials=trials, sim_hours=sim_hours, seed=seed, storage=storage,
                   study_name=label, progress=progress, sampler_seed=sampler_seed, observation=observation,
                   sampler=sampler, base=base, step=step)


def start_values(path: Path, test_groups: list[list[str]]):
    """Start parameters per fit label from an earlier calibration file (``--start``).

    A fold starts from the earlier file's fold with the same test group (a fit that never saw those
    experiments, so held-out scores stay held out); the fit on all experiments from the file's
    ``[fish]`` table. Fields the earlier fit did not fit keep the values of that table.
    """
    from lurebot_sim.fish.params import BurstCoastParams
    from lurebot_sim.tables import read_toml

    doc = read_toml(path)
    fish = BurstCoastParams.from_toml(path)
    out = {"all": fish}
    earlier = {tuple(f["test"]): f for f in doc.get("cross_validation", {}).get("fold", [])}
    for i, test in enumerate(test_groups):
        f = earlier.get(tuple(test))
        if f is None:
            raise ValueError(f"{path}: no cross-validation fold with test group {test} "
                             f"(its folds: {[list(k) for k in earlier]}); start from a file with the same folds")
        out[f"fold{i}-test-{'+'.join(test)}"] = dataclasses.replace(fish, **f["fitted"])
    return out


def figure(experiments, params, hours: float, seed: int, path: Path, observation: cal.Observation | None = None) -> Path:
    """PDFs of the six observables: recorded pairs, the calibrated fish, the published fish."""
    import matplotlib

    matplotlib.use("Agg")
    from lurebot_sim.analysis import ObservableSet, plot_pdfs
    from lurebot_sim.fish.params import BurstCoastParams

    sets = {"recorded pairs": ObservableSet.from_trajectories([e for x in experiments for e in x.episodes],
                                                              "recorded pairs", keep_values=True),
            "calibrated fish": ObservableSet.from_trajectories(cal.simulate(params, hours, seed, observation=observation),
                                                               "calibrated fish"),
            "Calovi et al. 2018": ObservableSet.from_trajectories(
                cal.simulate(BurstCoastParams.calovi2018(), hours, seed, observation=observation), "Calovi et al. 2018")}
    fig = plot_pdfs(sets)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def run(args: argparse.Namespace) -> int:
    from lurebot_sim.fish.params import BurstCoastParams, preset_source  # noqa: F401 (imported for the record)
    from lurebot_sim.trajectories import package_versions

    out = Path(args.out)
    with cliflags.naming("--fit"):
        names = list(cal.check_names(args.fit))
    if args.step is not None and (args.sampler != "cmaes" or not 0.0 < args.step <= 1.0):
        raise ValueError(f"--step is CMA-ES's initial step, in (0, 1], with --sampler cmaes; got {args.step} with "
                         f"--sampler {args.sampler}")
    if args.start and not Path(args.start).is_file():
        raise FileNotFoundError(f"--start {args.start}: no such calibration file")
    work = Path(args.work) if args.work else out.with_suffix(".study")
    args._kept = work  # what an interrupted run keeps (cliflags.interrupted)
    if args.fresh and work.is_dir():
        for f in [*work.glob("*.journal"), *work.glob(".progress/*")]:
            f.unlink()
    work.mkdir(parents=True, exist_ok=True)
    started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    t0 = time.perf_counter()

    print(f"reading {len(args.data)} path(s)", flush=True)
    experiments = cal.load_experiments(args.data, log=lambda s: print(s, flush=True), fps=args.fps)
    if len(experiments) < 2 and not args.no_cv:
        raise ValueError(f"cross-validation needs at least 2 experiments; got {len(experiments)} (use --no-cv)")
    by_name = {x.name: x for x in experiments}
    observation = cal.Observation.of_experiments(experiments)
    print(f"simulated pairs observed as the recordings: {observation.describe()}", flush=True)
    all_target = cal.histograms([e for x in experiments for e in x.episodes])
    if args.scaling:
        bad = [k for k in args.scaling if not 1 <= k <= len(names)]
        if bad:
            raise ValueError(f"--scaling: K must be between 1 and the {len(names)} fields of --fit; got {bad}")
        print(f"scaling: {args.trials} trials per fit, {args.sim_hours:g} h simulated per trial")
        print(f"  {'K':>3} {'wall s':>8} {'s/trial':>8} {'sim share':>9} {'best H':>7} {'at 1/4':>7} {'at 1/2':>7}")
        for row in cal.scaling(all_target, args.scaling, n_trials=args.trials, sim_hours=args.sim_hours,
                               seed=args.seed, names=names, observation=observation, sampler=args.sampler):
            print(f"  {row['k']:>3} {row['seconds']:8.1f} {row['seconds_per_trial']:8.2f} {row['objective_share']:9.2f} "
                  f"{row['best']:7.4f} {row['best_at_quarter']:7.4f} {row['best_at_half']:7.4f}", flush=True)
        return 0

    jobs: dict[str, tuple[dict, list[str]]] = {}
    test_groups: list[list[str]] = []
    if not args.no_cv:
        with cliflags.naming("--folds"):
            test_groups = cal.make_folds(list(by_name), args.folds)
        for i, test in enumerate(test_groups):
            target = cal.histograms([e for x in experiments if x.name not in test for e in x.episodes])
            jobs[f"fold{i}-test-{'+'.join(test)}"] = (target, test)
    jobs["all"] = (all_target, [])
    starts: dict[str, Any] = {}
    if args.start:
        with cliflags.naming("--start"):
            starts = start_values(Path(args.start), test_groups)
    rule = {k: v for k, v in (("neighbour_selection", args.neighbours), ("n_perceived", args.perceived))
            if v is not None}
    if rule:
        starts = {label: dataclasses.replace(starts.get(label) or BurstCoastParams.calovi2018(), **rule)
                  for label in jobs}
    print(f"{len(jobs)} fit(s) of {len(names)} fields ({', '.join(names)}), {args.trials} trials each, "
          f"{args.sim_hours:g} h simulated per trial; studies in {work}", flush=True)

    # Every fit simulates from the same seed (common random numbers); each has its own sampler seed, so
    # the spread across folds also shows how far the optimiser itself lands from one run to another.
    tasks = {label: (label, target, names, args.trials, args.sim_hours, args.seed, str(work / f"{label}.journal"),
                     args.seed + i, observation, args.sampler, starts.get(label), args.step)
             for i, (label, (target, _)) in enumerate(jobs.items())}
    with cliflags.bar(args.trials * len(tasks), "calibrate-fish", cliflags.progress(args), "trials") as bar:
        results = _fit_all(tasks, args.workers or os.cpu_count() or 1, work / ".progress", bar)

    eval_seed = args.seed + 1_000_003  # never a trial's seed
    folds = [cal.score_fold(experiments, test, results[label], eval_hours=args.eval_hours, eval_seed=eval_seed,
                            observation=observation)
             for label, (_, test) in jobs.items() if label != "all"]
    final = results["all"]
    obs_counts: dict[str, int] = {}
    sim_final = cal.histograms(cal.simulate(final.params, args.eval_hours, eval_seed, observation=observation,
                                            counts=obs_counts))
    sim_calovi = cal.histograms(cal.simulate(BurstCoastParams.calovi2018(), args.eval_hours, eval_seed,
                                             observation=observation))
    size_floor = cal.distances(sim_final, cal.histograms(cal.simulate(final.params, args.eval_hours, eval_seed + 1,
                                                                      observation=observation)))
    wall = time.perf_counter() - t0

    command = cliflags.command("calibrate-fish")
    hours = sum(x.hours for x in experiments)
    summary = (f"burst-and-coast parameters fitted by lurebot-sim calibrate-fish to {len(experiments)} recorded "
               f"experiments ({hours:.2f} h of pairs: {', '.join(by_name)}); fitted {', '.join(names)}, the other "
               + ("fields at Calovi et al. 2018" if not args.start else
                  f"fields at the values of the start file {args.start}"))
    # The fish as simulated: in the recordings' arena (their ring, when they were recorded in one).
    doc: dict[str, Any] = {"fish": dataclasses.asdict(observation.in_arena(final.params))}
    doc["calibration"] = {
        "summary": summary,
        "command": command,
        "git_commit": code_version()["commit"] or "unknown",
        "started_utc": started,
        "wall_seconds": wall,
        "fit_seconds": {label: r.seconds for label, r in results.items()},
        "fitted": names,
        "base": ("calovi2018" if not args.start else f"start file {args.start} (each fold from its fold's fit)")
                + (f", with {rule}" if rule else ""),
        "start": {label: dataclasses.asdict(b) for label, b in starts.items()} if starts else "calovi2018",
        "step": args.step if args.step is not None else "default (1/6 of each range)",
        "ranges": {n: list(cal.FIT_RANGES[n]) for n in names},
        "sampler": ("optuna TPE (multivariate)" if args.sampler == "tpe" else "optuna CMA-ES")
                   + (", first trial at the published values" if not args.start else
                      ", first trial at the start values"),
        "observation": {**observation.to_record(), "counts_eval": obs_counts},
        "trials": args.trials,
        "sim_hours_per_trial": args.sim_hours,
        "eval_hours": args.eval_hours,
        "seed": args.seed,
        "eval_seed": eval_seed,
        "versions": package_versions(),
        "data": {"experiments": [{"name": x.name, "hours": x.hours, "segments": len(x.episodes), **x.source}
                                 for x in experiments]},
        "all": {"fit_score": final.score, "fit_h": final.h,
                "h_calibrated": cal.distances(sim_final, all_target),
                "h_calovi2018": cal.distances(sim_calovi, all_target),
                "h_size_floor": size_floor},
    }
    if folds:
        cv = cal.summarise_folds(folds)
        doc["cross_validation"] = {
            "scheme": "leave one experiment out" if args.folds is None else f"{len(folds)} folds over experiments",
            "h_calibrated": cv["calibrated"], "h_calibrated_sd": cv["calibrated_sd"],
            "h_calovi2018": cv["calovi2018"], "h_calovi2018_sd": cv["calovi2018_sd"],
            "h_real_floor": cv["real_floor"], "h_real_floor_sd": cv["real_floor_sd"],
            "h_split_half_floor": cal.split_floor(experiments, seed=args.seed),
            "spread": cv["spread"],
            "fold": [f.to_record() for f in folds],
        }
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".toml.tmp")
    tmp.write_text(dumps_toml(doc, comment="Virtual fish calibrated to recorded pairs (lurebot-sim calibrate-fish).\n"
                                           "Use: BurstCoastParams.from_toml(path), or copy [fish] into an experiment."))
    tmp.replace(out)
    BurstCoastParams.from_toml(out)  # what was written reads back

    print(f"\nfitted on all {len(experiments)} experiments (mean H at the fit {final.score:.4f}):")
    for n in names:
        spread = doc.get("cross_validation", {}).get("spread", {}).get(n)
        extra = f"   across folds {spread['mean']:.4g} ± {spread['sd']:.2g}" if spread else ""
        print(f"  {n:<22} {final.fitted[n]:.4g}{extra}")
    if folds:
        cv = doc["cross_validation"]
        print(f"\nheld-out experiments, mean over {len(folds)} folds (mean H; per observable below):")
        print(f"  {'':<12} {'mean':>6} " + " ".join(f"{k:>7}" for k in cv['h_calibrated'] if k != 'mean'))
        for label, key in (("calibrated", "h_calibrated"), ("calovi2018", "h_calovi2018"),
                           ("real floor", "h_real_floor"), ("split-half", "h_split_half_floor")):
            h = cv[key]
            print(f"  {label:<12} {h['mean']:6.3f} " + " ".join(f"{h[k]:7.3f}" for k in h if k != "mean"))
    if args.figure:
        figure(experiments, final.params, args.eval_hours, eval_seed, Path(args.figure), observation)
        print(f"figure: {args.figure}")
    print(f"\nwrote {out} ({wall:.0f} s)")
    return 0
