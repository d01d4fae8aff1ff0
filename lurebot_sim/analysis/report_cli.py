"""``lurebot-sim report``: read episode files or folders, one condition per path, and write the report.

A new report into the same folder (``--fresh``) removes the files of the earlier one that it
does not write again (those the folder's record lists, never others: :mod:`lurebot_sim.cliflags`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from lurebot_sim import cliflags

def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("paths", nargs="+", metavar="PATH",
                        help="one condition per PATH: an episode/import file or a folder of them")
    parser.add_argument("--label", action="append", default=None, metavar="NAME",
                        help="name of the condition of each PATH, in order (default: the file or folder name)")
    cliflags.add_out(parser, what="folder for report.md, figures/ and the CSV tables (--fresh: the earlier report's "
                     "files that are not written again are removed)")
    parser.add_argument("--reference", default=None, metavar="NAME",
                        help="condition of the split-half baseline and of the per-observable table (default: the first)")
    cliflags.add_n_boot(parser)
    parser.add_argument("--n-perm", type=cliflags.nonneg, default=1000, metavar="N",
                        help="random partitions for each distance's floor and p-value (default 1000; 0: none)")
    cliflags.add_seed(parser, 0, "bootstrap and permutation seed")
    parser.add_argument("--splits", type=cliflags.count, default=100, metavar="N",
                        help="random split-halves for the baseline")
    parser.add_argument("--block", type=cliflags.positive, default=None, metavar="SECONDS",
                        help="cut episodes into blocks of this length before bootstrapping (few long episodes)")
    parser.add_argument("--title", default="Gap analysis", help="report title")
    real = parser.add_argument_group("recordings (tracker files: idTracker, idtracker.ai, TRex, Toulouse; see docs/data.md)")
    real.add_argument("--fps", type=cliflags.positive, default=None, metavar="HZ",
                      help="frame rate of tracker files that do not record it (idTracker text; required for them)")
    real.add_argument("--scale", type=cliflags.positive, default=None, metavar="M_PER_UNIT",
                      help="metres per file unit (px; cm for TRex) for tracker files "
                           "(default: tank radius / arena radius, the arena fitted or from the file)")
    real.add_argument("--dt", type=cliflags.positive, default=None, metavar="SECONDS",
                      help="time step of find .dat files (default 0.12 s)")
    real.add_argument("--preprocess", choices=("auto", "on", "off"), default="auto",
                      help="preprocessing (swaps, jumps, gaps, still fish, segments, centroids, 0.12 s): auto = the raw tracker "
                           "formats only (default), on = every episode, off = none")
    real.add_argument("--body-length", type=cliflags.positive, default=None, metavar="M",
                      help="body length of the preprocessing's jump and swap thresholds (default 0.035 m)")
    real.add_argument("--max-gap", type=cliflags.nonneg_number, default=None, metavar="SECONDS",
                      help="longest gap the preprocessing interpolates (default 0.5 s)")
    real.add_argument("--window", type=cliflags.positive, default=None, metavar="SECONDS",
                      help="window of the preprocessing's positional average (default 0.12 s)")
    real.add_argument("--keep-still", action="store_true",
                      help="keep still fish (by default the preprocessing removes samples where a fish travels under "
                           "1.2 body lengths in 1 s, as find does)")


def run(args: argparse.Namespace) -> int:
    from lurebot_sim.analysis.report import write_report
    from lurebot_sim.trajectories.recordings import load_recordings

    labels = args.label or [Path(p).stem if Path(p).is_file() else Path(p).name for p in args.paths]
    if len(labels) != len(args.paths):
        raise ValueError(f"{len(args.paths)} paths but {len(labels)} --label values; give one label per path")
    if len(set(labels)) != len(labels):
        raise ValueError(f"condition labels must be unique; got {labels}")
    if args.reference is not None and args.reference not in labels:  # before any recording is read
        raise ValueError(f"--reference {args.reference!r} is not a condition; conditions are {labels}")
    given = {k: v for k, v in (("fps", args.fps), ("scale", args.scale), ("dt", args.dt)) if v is not None}
    settings = {k: v for k, v in (("body_length", args.body_length), ("max_gap", args.max_gap),
                                  ("window", args.window)) if v is not None}
    if args.keep_still:
        settings["still_distance"] = None
    conditions = {}
    used_options: dict = {}
    for label, p in zip(labels, args.paths):
        conditions[label], info = load_recordings(
            [p], options=given, preprocess=args.preprocess, settings=settings, what=f"condition {label!r}",
            log=lambda msg: print(msg, flush=True))
        used_options.update(info["options"])  # each option goes to the formats that take it
        empty = info["left_out_empty"]
        print(f"{label}: {info['episodes']} episodes from {p}" + (f" ({empty} all-NaN left out)" if empty else ""),
              flush=True)
    unused = sorted(set(given) - set(used_options))
    if unused:
        raise ValueError(f"{', '.join('--' + k for k in unused)} applies to none of the files given")
    report = write_report(conditions, cliflags.writable_dir(args.out), title=args.title, reference=args.reference,
                          n_boot=args.n_boot, n_perm=args.n_perm, seed=args.seed, n_splits=args.splits,
                          block_duration=args.block)
    print(f"wrote {report.path} ({len(report.files)} files)")
    return 0
