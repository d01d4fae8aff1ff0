"""``lurebot-sim bench``: every room's benchmarks, measured side by side in one run.

Each room contributes a module with ``SECTION`` (a title) and
``run(quick: bool) -> list[Row]``. Times are medians over repeats; ratios are
measured in the same process, back to back, so machine drift cancels
(:mod:`lurebot_sim.timing`).
"""

from __future__ import annotations

import argparse
import importlib
import json
from dataclasses import asdict

from lurebot_sim import cliflags

SECTIONS = [
    "lurebot_sim.task.bench",
    "lurebot_sim.fish.bench",
    "lurebot_sim.dli.bench",
    "lurebot_sim.analysis.bench",
    "lurebot_sim.trajectories.bench",
    "lurebot_sim.loop.bench",
    "lurebot_sim.runner.bench",
    "lurebot_sim.perception.bench",
]


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="small sizes (seconds, for smoke tests)")
    parser.add_argument("--only", nargs="*", default=None, metavar="SECTION",
                        help="run only sections whose module name contains one of these words (task, fish, dli, analysis, trajectories, loop, runner, perception)")
    cliflags.add_out(parser, what="folder for bench.json (the rows)")
    cliflags.add_progress(parser)


def chosen_sections(words) -> list[str]:
    """The sections whose module name contains one of ``words`` (every section for none); a word that names no
    section is refused (ValueError) with the sections' names, before any benchmark runs."""
    if not words:
        return list(SECTIONS)
    unknown = [w for w in words if not any(w in m for m in SECTIONS)]
    if unknown:
        names = ", ".join(m.split(".")[1] for m in SECTIONS)
        raise ValueError(f"--only {' '.join(unknown)}: no section by that name; the sections are {names}")
    return [m for m in SECTIONS if any(w in m for w in words)]


def run(args: argparse.Namespace) -> int:
    chosen = chosen_sections(args.only)
    out = cliflags.writable_dir(args.out)
    all_rows = {}
    bar = cliflags.bar(len(chosen), "bench", cliflags.progress(args), "sections")
    for mod_name in chosen:
        try:
            mod = importlib.import_module(mod_name)
        except ModuleNotFoundError as exc:
            if exc.name == mod_name:
                continue
            raise
        print(f"\n## {mod.SECTION}", flush=True)
        rows = mod.run(quick=args.quick)
        width = max(len(r.name) for r in rows) if rows else 10
        for r in rows:
            print(f"  {r.name:<{width}}  {r.value:>12.4g} {r.unit:<10} {r.note}", flush=True)
        all_rows[mod.SECTION] = [asdict(r) for r in rows]
        bar.update(1)
    bar.close()
    (out / "bench.json").write_text(json.dumps(all_rows, indent=2))
    return 0
