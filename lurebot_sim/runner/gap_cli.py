"""``lurebot-sim gap``: the main job — run the gap ladder and write the gap report."""

from __future__ import annotations

import argparse

from lurebot_sim import cliflags
from lurebot_sim.runner.config import ConfigError, load_experiment
from lurebot_sim.runner.run_cli import guarded, with_settings


def configure(parser: argparse.ArgumentParser) -> None:
    cliflags.add_out(parser, resumable=True, what="report folder (episodes in DIR/episodes; a folder of other sizes "
                     "or settings is refused unless --fresh)")
    parser.add_argument("--quick", action="store_true", help="the small [gap.quick] sizes (about a minute or two)")
    parser.add_argument("--config", default=None,
                        help="a gap experiment TOML (default: the built-in ladder, the same as experiments/gap.toml; "
                             "with a --reference folder of group trials the group ladder, experiments/gap_groups.toml)")
    cliflags.add_seed(parser, None, "root seed")
    cliflags.add_workers(parser, None)
    cliflags.add_set(parser, "the experiment (e.g. gap.episodes=8, execution.executor=\"dask\")")
    cliflags.add_progress(parser)
    parser.add_argument("--resolve", type=cliflags.positive, default=None, metavar="H",
                        help="size the run so that every rung's predicted p95 floor is at most H/2 "
                             "(floors.ladder_sizes); prints the sizes and the predicted wall time first")
    parser.add_argument("--resolve-perception", type=cliflags.positive, default=None, metavar="H",
                        help="with --resolve: the H the perception and total rungs must resolve (default: --resolve's)")
    ref = parser.add_argument_group("real fish as the reference (condition 0; default: the virtual fish pairs)")
    ref.add_argument("--reference", nargs="+", default=None, metavar="PATH",
                     help="real recordings (files or folders in any format `lurebot-sim report` reads): pairs, or "
                          "groups (a folder of trial folders, e.g. groups/fish_only: the group ladder, its N and "
                          "arena the reference's)")
    ref.add_argument("--fps", type=cliflags.positive, default=None, metavar="HZ",
                     help="frame rate of reference files that do not record it (idTracker text)")
    ref.add_argument("--scale", type=cliflags.positive, default=None, metavar="M_PER_UNIT",
                     help="metres per file unit of the reference files (default: fitted arena)")
    ref.add_argument("--preprocess", choices=("auto", "on", "off"), default="auto",
                     help="preprocessing of the reference (auto: the raw tracker formats only)")


def run(args: argparse.Namespace) -> int:
    from lurebot_sim.runner.gap import default_gap_experiment, is_group_ladder, run_gap
    from lurebot_sim.trajectories.groups import is_trial_folder

    groups = bool(args.reference) and any(is_trial_folder(p) for p in args.reference)
    exp = load_experiment(args.config) if args.config else default_gap_experiment(groups=groups)
    if exp.kind != "gap":
        raise ConfigError(f"{exp.source}: [experiment] kind: `lurebot-sim gap` needs a 'gap' file; got {exp.kind!r}")
    o = {}
    if args.resolve is not None:
        if is_group_ladder(exp.gap.conditions):
            raise ConfigError("--resolve sizes the pair ladder from its measured floor coefficients; the group "
                              "ladder has none: give its sizes (--set gap.episodes=N gap.duration=S)")
        if args.quick:
            raise ConfigError("--resolve and --quick exclude each other (--quick is a smoke test of fixed sizes)")
        from lurebot_sim.runner.gap import sizes_to_resolve

        with cliflags.naming(f"--resolve {args.resolve:g}"):
            sizes = sizes_to_resolve(args.resolve, args.resolve_perception)
        o.update({f"gap.{k}": sizes[k] for k in ("episodes", "duration", "tracked_episodes", "tracked_duration")})
    elif args.resolve_perception is not None:
        raise ConfigError("--resolve-perception needs --resolve")
    if args.quick:  # under --quick the [gap.quick] sizes are in force: a size set in [gap] would be ignored
        for item in args.settings:
            (dotted,) = cliflags.settings([item])  # parsed as with_settings parses it
            table, _, key = dotted.partition(".")
            if table == "gap" and key in exp.gap_quick:
                raise ConfigError(f"--set {item}: under --quick the [gap.quick] sizes are in force; set "
                                  f"gap.quick.{key} instead")
    exp = with_settings(exp, args, o)

    def work():
        if args.resolve is not None:
            from lurebot_sim.runner.gap import describe_sizes, gap_sizes

            print(f"--resolve {args.resolve:g}" + (f" (perception {args.resolve_perception:g})"
                                                   if args.resolve_perception else ""), flush=True)
            print(describe_sizes(gap_sizes(exp), exp.execution.workers or None), flush=True)
        ref_opts = {k: v for k, v in (("fps", args.fps), ("scale", args.scale)) if v is not None}
        if ref_opts and not args.reference:
            raise ValueError(f"{', '.join('--' + k for k in ref_opts)} applies to --reference files only")
        run_gap(exp, args.out, quick=args.quick, fresh=args.fresh, reference=args.reference,
                reference_options={**ref_opts, "preprocess": args.preprocess} if args.reference else None)
        return 0

    return guarded(work, args)
