"""The ``lurebot-sim`` command: one verb per job, each implemented in the room that owns it.

A verb's module provides ``configure(parser)`` (its arguments, the shared ones from
:mod:`lurebot_sim.cliflags`) and ``run(args) -> int``; a ``ValueError`` or
``FileNotFoundError`` it raises is what the user gave, printed as one line, status 2.
Modules are imported only when their verb is used, so ``lurebot-sim report`` never
loads MuJoCo or torch.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys

from lurebot_sim import cliflags

# verb -> (module, one-line help)
VERBS: dict[str, tuple[str, str]] = {
    "gap": ("lurebot_sim.runner.gap_cli", "run the gap ladder (fish pairs -> DLI-BP[-tracked]) and write the gap report"),
    "run": ("lurebot_sim.runner.run_cli", "run an experiment TOML (a condition or a sweep) and write episode files"),
    "report": ("lurebot_sim.analysis.report_cli", "compare conditions from episode files and write the analysis report"),
    "train-dli": ("lurebot_sim.dli.train_cli", "train the DLI on trajectories (reproduces the shipped weights)"),
    "calibrate-fish": ("lurebot_sim.calibration.fish_cli",
                       "fit the virtual fish's parameters to recorded pairs, cross-validated over experiments"),
    "fidelity": ("lurebot_sim.dli.fidelity_cli", "DLI simulated pairs vs virtual fish pairs: Hellinger distances and plots"),
    "track": ("lurebot_sim.perception.track_cli", "track a video file, or render and track an episode and score it"),
    "loop": ("lurebot_sim.loop.loop_cli", "linearised PID+robot loop: step response and margins vs the twin"),
    "compare-controllers": ("lurebot_sim.runner.pareto", "lure controllers side by side on DLI-BP: physics gap with "
                            "its floor, lure error, slips, CPU per cycle"),
    "bench": ("lurebot_sim.bench", "benchmarks measured side by side on this machine"),
    "calibrate-twin": ("lurebot_sim.calibration.ring_lure",
                       "fit the twin's unknowns (magnets, lure, robot, link delay, loop latency) so that its DLI-BP "
                       "reproduces the real rig's published shifts (or recorded pose logs), or (--rig plos2019) the "
                       "2019 ring rig's physics to its real lure's tracks; writes a twin preset"),
    "check-physics": ("lurebot_sim.calibration.physics_checks",
                      "the twin's physics measured against its force balances (figures, water) or driven for hours "
                      "(endurance)"),
    "check-fish": ("lurebot_sim.fish.crosscheck",
                   "simulate a long virtual fish pair and compare its statistics with the published model's"),
    "pair-structure": ("lurebot_sim.fish.pair_structure",
                       "slow and fast samples, anti-aligned spells and heading reversals of recorded pairs beside a "
                       "calibration fold's fitted fish"),
    "dli-heldout": ("lurebot_sim.dli.heldout",
                    "DLI simulated pairs and virtual fish against held-out recorded experiments"),
    "dli-axes": ("lurebot_sim.dli.axes",
                 "how recorded velocity increments spread across and along the wall, beside the DLI's own sigma"),
    "realism": ("lurebot_sim.perception.realism",
                "how real top-view footage looks (measure), and the tracker on real footage beside the twin "
                "rendered with its look (compare)"),
    "crowd": ("lurebot_sim.perception.crowd",
              "render many twin fish, each its own look, with long complete overlaps; track them with identities by "
              "motion and by appearance and score both against the truth"),
    "fit-estimator": ("lurebot_sim.calibration.estimator_fit",
                      "fit the tracked loop's state estimator's noises on tracked twin episodes (truth known)"),
    "peer": ("lurebot_sim.perception.peer",
             "two trackers' outputs of one video side by side: IDF1 both ways, the identity map, where they disagree"),
}


def build_parser(verbs: dict[str, tuple[str, str]] = VERBS) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lurebot-sim", description=__doc__.splitlines()[0])
    from lurebot_sim._version import __version__

    parser.add_argument("--version", action="version", version=f"lurebot-sim {__version__}")
    sub = parser.add_subparsers(dest="verb", metavar="VERB")
    sub.required = True
    for verb, (_, help_) in verbs.items():
        sub.add_parser(verb, help=help_, description=help_)
    return parser


def main(argv: list[str] | None = None) -> int:
    console = argv is None  # the command itself, not a caller from Python
    argv = cliflags.modernise(sys.argv[1:] if console else list(argv))
    parser = build_parser()
    # First pass finds the verb; its module then adds its own arguments.
    known, _ = parser.parse_known_args(argv[:1] if argv and not argv[0].startswith("-") else argv)
    try:
        args = verb_parser(known.verb).parse_args(argv[1:])
    except SystemExit as exc:  # --help, or an argument refused with its message: the status argparse chose
        return int(exc.code or 0)
    rc = 1
    try:
        with cliflags.stop_on_signals():
            cliflags.claim_out(args)  # before any work; the verb claims a folder it names itself
            rc = int(importlib.import_module(VERBS[known.verb][0]).run(args) or 0)
    except (ValueError, FileNotFoundError) as exc:  # what the user gave, named (OutputError, ConfigError, ...)
        print(f"error: {exc}", file=sys.stderr)
        rc = 2
    except (IsADirectoryError, NotADirectoryError) as exc:  # a folder where a file is read, or the other way
        what = "a folder, where a file was expected" if isinstance(exc, IsADirectoryError) else \
            "not a folder, where a folder was expected"
        print(f"error: {exc.filename}: {what}" if exc.filename else f"error: {exc}", file=sys.stderr)
        rc = 2
    except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM: the verb has stopped its workers and removed partial files
        print(cliflags.interrupted(args), file=sys.stderr)
        rc = 128 + getattr(exc, "signum", signal.SIGINT)
    finally:
        cliflags.record_out(args, finished=rc == 0)
    if rc > 128 and console:  # tearing down torch and MuJoCo would take seconds more
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)
    return rc


def verb_parser(verb: str) -> argparse.ArgumentParser:
    """The parser of one verb, its arguments added by its module's ``configure``."""
    sub = argparse.ArgumentParser(prog=f"lurebot-sim {verb}", description=VERBS[verb][1])
    importlib.import_module(VERBS[verb][0]).configure(sub)
    return sub


if __name__ == "__main__":
    raise SystemExit(main())
