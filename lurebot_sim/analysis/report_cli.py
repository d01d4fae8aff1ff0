"""``lurebot-sim report``: read episode files or folders, one condition per path, and write the report.

The report folder carries ``report-manifest.json``, the list of the files the report
wrote; a new report into the same folder removes the files of the earlier one that it
does not write again (only files listed in that manifest, never others).
"""

from __future__ import annotations

import argparse
import sys
import json
from pathlib import Path

#: The list of the files a report wrote, beside them.
MANIFEST = "report-manifest.json"
MANIFEST_FORMAT = "lurebot-sim-report-manifest"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("paths", nargs="+", metavar="PATH",
                        help="one condition per PATH: an episode/import file or a folder of them")
    parser.add_argument("--label", action="append", default=None, metavar="NAME",
                        help="name of the condition of each PATH, in order (default: the file or folder name)")
    parser.add_argument("--out", required=True, metavar="DIR", help="folder for report.md, figures/ and the CSV tables")
    parser.add_argument("--reference", default=None, metavar="NAME",
                        help="condition of the split-half baseline and of the per-observable table (default: the first)")
    parser.add_argument("--boot", type=int, default=1000, metavar="N", help="bootstrap resamples (default 1000)")
    parser.add_argument("--perm", type=int, default=1000, metavar="N",
                        help="random partitions for each distance's floor and p-value (default 1000; 0: none)")
    parser.add_argument("--seed", type=int, default=0, help="bootstrap and permutation seed (default 0)")
    parser.add_argument("--splits", type=int, default=100, metavar="N", help="random split-halves for the baseline")
    parser.add_argument("--block", type=float, default=None, metavar="SECONDS",
                        help="cut episodes into blocks of this length before bootstrapping (few long episodes)")
    parser.add_argument("--title", default="Gap analysis", help="report title")
    real = parser.add_argument_group("recordings (tracker files: idTracker, idtracker.ai, TRex, Toulouse; see docs/data.md)")
    real.add_argument("--fps", type=float, default=None, metavar="HZ",
                      help="frame rate of tracker files that do not record it (idTracker text; required for them)")
    real.add_argument("--scale", type=float, default=None, metavar="M_PER_UNIT",
                      help="metres per file unit (px; cm for TRex) for tracker files "
                           "(default: tank radius / arena radius, the arena fitted or from the file)")
    real.add_argument("--dt", type=float, default=None, metavar="SECONDS",
                      help="time step of find .dat files (default 0.12 s)")
    real.add_argument("--preprocess", choices=("auto", "on", "off"), default="auto",
                      help="preprocessing (swaps, jumps, gaps, still fish, segments, centroids, 0.12 s): auto = the raw tracker "
                           "formats only (default), on = every episode, off = none")
    real.add_argument("--body-length", type=float, default=None, metavar="M",
                      help="body length of the preprocessing's jump and swap thresholds (default 0.035 m)")
    real.add_argument("--max-gap", type=float, default=None, metavar="SECONDS",
                      help="longest gap the preprocessing interpolates (default 0.5 s)")
    real.add_argument("--window", type=float, default=None, metavar="SECONDS",
                      help="window of the preprocessing's positional average (default 0.12 s)")
    real.add_argument("--keep-still", action="store_true",
                      help="keep still fish (by default the preprocessing removes samples where a fish travels under "
                           "1.2 body lengths in 1 s, as find does)")


def run(args: argparse.Namespace) -> int:
    from lurebot_sim.analysis.report import write_report

    labels = args.label or [Path(p).stem if Path(p).is_file() else Path(p).name for p in args.paths]
    if len(labels) != len(args.paths):
        print(f"error: {len(args.paths)} paths but {len(labels)} --label values; give one label per path",
              file=sys.stderr)
        return 2
    if len(set(labels)) != len(labels):
        print(f"error: condition labels must be unique; got {labels}", file=sys.stderr)
        return 2
    if args.boot < 1:
        print(f"error: --boot must be >= 1; got {args.boot}", file=sys.stderr)
        return 2
    if args.perm < 0:
        print(f"error: --perm must be >= 0; got {args.perm}", file=sys.stderr)
        return 2
    from lurebot_sim.outdirs import OutputError, writable_dir

    try:
        out = writable_dir(args.out)
    except OutputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from lurebot_sim.trajectories.recordings import load_recordings

    given = {k: v for k, v in (("fps", args.fps), ("scale", args.scale), ("dt", args.dt)) if v is not None}
    settings = {k: v for k, v in (("body_length", args.body_length), ("max_gap", args.max_gap),
                                  ("window", args.window)) if v is not None}
    if args.keep_still:
        settings["still_distance"] = None
    conditions = {}
    used_options: dict = {}
    for label, p in zip(labels, args.paths):
        try:
            conditions[label], info = load_recordings(
                [p], options=given, preprocess=args.preprocess, settings=settings, what=f"condition {label!r}",
                log=lambda msg: print(msg, flush=True))
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        used_options.update(info["options"])  # each option goes to the formats that take it
        empty = info["left_out_empty"]
        print(f"{label}: {info['episodes']} episodes from {p}" + (f" ({empty} all-NaN left out)" if empty else ""),
              flush=True)
    unused = sorted(set(given) - set(used_options))
    if unused:
        print(f"error: {', '.join('--' + k for k in unused)} applies to none of the files given", file=sys.stderr)
        return 2
    previous = _manifest_files(out)
    try:
        report = write_report(conditions, out, title=args.title, reference=args.reference, n_boot=args.boot,
                              n_perm=args.perm, seed=args.seed, n_splits=args.splits, block_duration=args.block)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    removed = _replace_manifest(out, report.files, previous)
    print(f"wrote {report.path} ({len(report.files)} files"
          + (f"; removed {len(removed)} files of the earlier report" if removed else "") + ")")
    return 0


def _manifest_files(out: Path) -> list[Path]:
    """Files listed by an earlier report's manifest in ``out`` (only paths inside ``out``)."""
    try:
        rec = json.loads((out / MANIFEST).read_text())
    except (OSError, ValueError):
        return []
    if not isinstance(rec, dict) or rec.get("format") != MANIFEST_FORMAT or not isinstance(rec.get("files"), list):
        return []
    root = out.resolve()
    files = []
    for name in rec["files"]:
        if not isinstance(name, str):
            continue
        f = (out / name).resolve()
        if f != root and root in f.parents:  # never outside the report folder, whatever the manifest says
            files.append(f)
    return files


def _replace_manifest(out: Path, written, previous: list[Path]) -> list[Path]:
    """Remove the earlier report's files not written again; record the new list. Returns the files removed."""
    root = out.resolve()
    now = {Path(f).resolve() for f in written}
    removed = []
    for f in previous:
        if f not in now and f.is_file():
            f.unlink()
            removed.append(f)
    for d in sorted({f.parent for f in removed}, key=lambda d: len(d.parts), reverse=True):
        if d != root and root in d.parents and d.is_dir() and not any(d.iterdir()):
            d.rmdir()  # a figures/ folder the earlier report made and nothing else uses
    names = sorted(str(f.relative_to(root)) for f in now if root in f.parents)
    (out / MANIFEST).write_text(json.dumps({"format": MANIFEST_FORMAT, "files": names}, indent=1) + "\n")
    return removed
