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
import sys
from dataclasses import asdict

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
    parser.add_argument("--json", default=None, metavar="FILE", help="also write the rows as JSON")


def run(args: argparse.Namespace) -> int:
    all_rows = {}
    for mod_name in SECTIONS:
        if args.only and not any(w in mod_name for w in args.only):
            continue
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
    if args.json:
        with open(args.json, "w") as f:
            json.dump(all_rows, f, indent=2)
    return 0


if __name__ == "__main__":
    ns = argparse.ArgumentParser()
    configure(ns)
    sys.exit(run(ns.parse_args()))
