"""``lurebot-sim run FILE.toml``: run an experiment file — a condition's episodes, a sweep, a gap ladder, or a tracking validation."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from lurebot_sim import cliflags
from lurebot_sim.runner.config import ConfigError, load_experiment


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("experiment", help="an experiments/*.toml file")
    cliflags.add_out(parser, resumable=True, default=None,
                     what="output folder (default: the file's [experiment] out, else runs/<name>)")
    cliflags.add_seed(parser, None, "root seed")
    cliflags.add_workers(parser, None)
    parser.add_argument("--episodes", type=cliflags.count, default=None, metavar="N",
                        help="a condition's episodes: short for --set condition.episodes=N")
    parser.add_argument("--duration", type=cliflags.positive, default=None, metavar="S",
                        help="a condition's episode length, s: short for --set condition.duration=S")
    cliflags.add_set(parser, "the experiment (e.g. condition.episodes=2, execution.backend=\"batch\")")
    cliflags.add_progress(parser)
    parser.add_argument("--retry-errors", action="store_true",
                        help="sweeps: run again the points recorded with status 'error'")
    parser.add_argument("--quick", action="store_true", help="gap files and tracking validations: the quick sizes")


def with_settings(exp, args, extra: dict | None = None):
    """``exp`` with the shared flags' overrides (``--set``, ``--seed``, ``--workers``, the progress bar) and
    ``extra``, validated again (every room's table included); a refused one names the ``--set`` given."""
    o = cliflags.settings(args.settings)
    if args.seed is not None:
        o["experiment.seed"] = args.seed
    if args.workers is not None:
        o["execution.workers"] = args.workers
    if not cliflags.progress(args):
        o["execution.progress"] = False
    try:
        return exp.with_overrides({**o, **(extra or {})}) if o or extra else exp
    except ConfigError as exc:
        given = " ".join(f"--set {s}" for s in args.settings)
        raise ConfigError(f"{exc}" + (f" (with {given})" if given else "")) from None


def run(args: argparse.Namespace) -> int:
    exp = load_experiment(args.experiment)
    if exp.kind == "tracking_validation":  # the perception room's validation owns the file's other tables
        from lurebot_sim.perception.validation import run_validation

        if args.settings or args.seed is not None or args.workers is not None or args.episodes or args.duration:
            raise ConfigError(f"{exp.source}: --set, --seed, --workers, --episodes and --duration do not apply "
                              "to a tracking validation")
        out = cliflags.claim_out(args, args.out or exp.experiment.out or Path("runs") / exp.name)
        return int(run_validation(args.experiment, out, quick=args.quick) or 0)
    if exp.kind != "episodes" and (args.episodes or args.duration):
        raise ConfigError(f"{exp.source}: --episodes and --duration are a condition's ([condition] episodes, "
                          f"duration); this is a {exp.kind} file")
    sizes = {k: v for k, v in (("condition.episodes", args.episodes), ("condition.duration", args.duration)) if v}
    exp = with_settings(exp, args, sizes)
    out = cliflags.claim_out(args, args.out or exp.experiment.out or Path("runs") / exp.name)

    def work():
        if exp.kind == "episodes":
            return _episodes(exp, out, args.fresh)
        if exp.kind == "sweep":
            return _sweep(exp, out, args.fresh, args.retry_errors)
        if exp.kind == "gap":
            from lurebot_sim.runner.gap import run_gap

            run_gap(exp, out, quick=args.quick, fresh=args.fresh)
            return 0
        raise AssertionError(exp.kind)

    return guarded(work, args)


def guarded(work, args) -> int:
    """Run ``work()`` the way every runner command does: exit 2 for a sweep table of other settings, no traceback
    for a lost worker (refused folders and missing input, Ctrl-C and SIGTERM: the command handles them)."""
    from lurebot_sim.runner.executors import WorkerLost
    from lurebot_sim.runner.table import ResumeMismatch

    try:
        return int(work() or 0)
    except (ResumeMismatch, WorkerLost) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, ResumeMismatch) else 1


def _episodes(exp, out: Path, fresh: bool = False) -> int:
    from lurebot_sim.runner.conditions import CONDITIONS
    from lurebot_sim.runner.episodes import run_condition
    from lurebot_sim.trajectories import read_trajectories

    summaries: dict[int, dict] = {}
    paths = run_condition(exp, out, fresh=fresh, on_done=lambda task, res: summaries.update(
        (r["index"], r) for r in res))
    print(f"{len(paths)} episode file(s) in {out}")
    if CONDITIONS[exp.condition.name].twin:
        from lurebot_sim.runner.scores import episode_totals, pooled_totals

        # The episodes just run sent their totals back; those written by an earlier run are read.
        totals, rtf = [], []
        for i, p in enumerate(paths):
            got = summaries.get(i)
            if got is not None and got.get("totals") is not None:
                totals.append(got["totals"])
                rtf.append(got.get("real_time_factor"))
            else:
                ep = read_trajectories(p)
                totals.append(episode_totals(ep))
                rtf.append(ep.metadata.get("real_time_factor"))
        s = pooled_totals(totals)
        # Rejected draws are the DLI's: a lure driven by another behaviour (the 2019 ring lures) has none to count.
        dli = f"rejected DLI draws {s['rejected_dli_samples']}, " if CONDITIONS[exp.condition.name].dli else ""
        print(f"lure tracking error {s['lure_error_cm']:.3f} cm (mean over samples), "
              f"slip rate {s['slip_rate_per_min']:.3f} /min ({s['slips']} slips, {s['recaptures']} re-captures), "
              f"{dli}PID saturations {s['pid_saturations']}")
        rtf = [r for r in rtf if r]
        if rtf:
            print(f"real-time factor per core: median {sorted(rtf)[len(rtf) // 2]:.1f}x over episodes "
                  f"(lockstep groups of {exp.condition.lockstep})")
    return 0


def _sweep(exp, out: Path, fresh: bool, retry_errors: bool = False) -> int:
    from lurebot_sim.runner.sweep import run_sweep

    res = run_sweep(exp, out, fresh=fresh, retry_errors=retry_errors)
    rows = res.table.rows
    n_ok = sum(r["status"] == "ok" for r in rows)
    n_unstable = sum(r["status"] == "unstable" for r in rows)
    n_error = sum(r["status"] == "error" for r in rows)
    print(f"sweep table {res.table.path} ({res.parquet.name}): {len(rows)} points, {n_ok} ok, "
          f"{n_unstable} unstable, {n_error} failed; {res.n_run} run now, {res.n_resumed} from before")
    if res.figure:
        print(f"figure {res.figure}")
    best = res.best
    if best is not None:
        params = {k[6:]: v for k, v in best.items() if k.startswith("param:")}
        print(f"best {res.objective} = {best[res.objective]:.4g} at {json.dumps(params)} "
              f"(slip rate {best['slip_rate_per_min']:.3g} /min, physics gap H {best['physics_gap_h']:.3g})")
    for r in rows:
        if r["status"] != "ok":
            print(f"  {r['point_id']} {r['status']}: {r['reason']}")
    return 0 if n_ok else 1
