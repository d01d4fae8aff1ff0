"""The flags every ``lurebot-sim`` verb spells and means alike, defined once, and what the command does
around every verb: ``--out`` checked before any work (:func:`claim_out`) and recorded after
(:func:`record_out`), Ctrl-C and SIGTERM turned into a clean stop (:func:`stop_on_signals`).

A verb's ``configure(parser)`` adds those that apply: ``--out``/``--fresh`` (:func:`add_out`),
``--seed``, ``--workers``, ``--n-boot``, ``--no-progress``, ``--set TABLE.KEY=VALUE``
(:func:`settings`). docs/cli.md, generated from the parsers, says what each means.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import signal
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NamedTuple

from lurebot_sim.tables import TableError, parse_setting, suggest

#: Bootstrap resamples of every verb that draws them.
N_BOOT = 1000
#: The defaults of a verb that runs an experiment file: the file's.
FILE_SEED, FILE_WORKERS = "the file's [experiment] seed", "the file's [execution] workers"
#: Where outputs go without ``--out``: ``runs/<verb>``.
OUT_ROOT = "runs"
#: The record of the verb that wrote an output folder (beside its results).
RECORD = ".lurebot-sim-run.json"
#: Old spellings, still read so that the commands recorded in shipped files run: old -> new (None: the default now).
RENAMED = {"--threads": "--workers", "--jobs": "--workers", "--boot": "--n-boot", "--bootstrap": "--n-boot",
           "--perm": "--n-perm", "--resume": None}


class FlagError(ValueError):
    """A flag's value that does not fit; the message names the flag."""


# --------------------------------------------------------------------------- value types


def _number(kind, ok, what: str):
    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if kind is int else 'a number'}") from None
        if not (math.isfinite(v) and ok(v)):
            raise argparse.ArgumentTypeError(f"must be {what}; got {text}")
        return v

    return parse


#: ``type=`` of an argument: an integer >= n, >= 1, >= 0, a number > 0, a number in [0, 1].
at_least = lambda n: _number(int, lambda v: v >= n, f">= {n}")  # noqa: E731
count = at_least(1)
nonneg = at_least(0)
positive = _number(float, lambda v: v > 0, "positive")
fraction = _number(float, lambda v: 0 <= v <= 1, "a fraction in [0, 1]")
#: A number >= 0 (a duration where 0 means none); a fraction strictly inside (0, 1).
nonneg_number = _number(float, lambda v: v >= 0, ">= 0")
open_fraction = _number(float, lambda v: 0 < v < 1, "a fraction in (0, 1)")

#: The most simulated time one flag (or one verb's episodes together) asks for: far beyond any study here (the
#: 11 h campaign, 2 h per calibration trial), so that a typo (``--hours 1e9``) is refused before any work instead
#: of a run that allocates terabytes or goes on for centuries. The runner's own verbs estimate their needs
#: instead (:mod:`lurebot_sim.runner.budget`).
MAX_SIMULATED_HOURS = 1000.0
#: The most footage one render asks for (the renders keep every frame's tracks in memory).
MAX_RENDERED_HOURS = 1.0
_UNIT_SECONDS = {"s": 1.0, "min": 60.0, "h": 3600.0}


def _upto(hours: float, unit: str, what: str):
    limit = hours * 3600.0 / _UNIT_SECONDS[unit]
    return _number(float, lambda v: 0 < v <= limit, f"positive and at most {limit:g} {unit} ({what})")


def simulated(unit: str):
    """A positive duration in ``unit`` (``s``, ``min``, ``h``) of at most :data:`MAX_SIMULATED_HOURS`."""
    return _upto(MAX_SIMULATED_HOURS, unit, "of simulated time")


def rendered(unit: str):
    """A positive duration in ``unit`` of at most :data:`MAX_RENDERED_HOURS` of rendered footage."""
    return _upto(MAX_RENDERED_HOURS, unit, "of rendered footage")


def check_simulated(what: str, seconds: float) -> None:
    """Refuse (FlagError naming ``what``, e.g. ``--episodes 20 x --minutes 30``) a run of more simulated
    time in all than :data:`MAX_SIMULATED_HOURS`."""
    if not seconds <= MAX_SIMULATED_HOURS * 3600.0:
        raise FlagError(f"{what}: {seconds / 3600.0:.4g} h of simulated time in all; at most "
                        f"{MAX_SIMULATED_HOURS:g} h per run (a typo?)")


# --------------------------------------------------------------------------- the shared flags


class OutSpec(NamedTuple):
    verb: str
    suffix: str | None  # the output is one file with this suffix (None: a folder)
    resumable: bool


def add_out(parser, *, suffix: str | None = None, name: str | None = None, resumable: bool = False,
            default: str | None = "", what: str = "") -> None:
    """``--out`` (a folder, or one file ending in ``suffix`` named ``name`` by default) and ``--fresh``.

    ``default=None``: the verb chooses the folder itself (from its input) and claims it.
    """
    verb = parser.prog.split()[1]  # "lurebot-sim VERB [SUB-COMMAND]"
    if default == "":
        default = f"{OUT_ROOT}/{verb}" + (f"/{name}" if suffix else "")
    shown = f" (default: {default})" if default else ""
    parser.add_argument("--out", default=default, metavar="FILE" if suffix else "DIR",
                        help=(what or ("output file" if suffix else "output folder")) + shown)
    parser.add_argument("--fresh", action="store_true",
                        help="discard the results already in --out and start over (by default a run continues "
                             "them)" if resumable else "replace the results of an earlier run in --out")
    parser.set_defaults(_out=OutSpec(verb, suffix, resumable))


def add_seed(parser, default: int | None = 0, what: str = "seed of the random numbers") -> None:
    """``--seed``; ``default=None``: the experiment file's ``[experiment] seed``."""
    parser.add_argument("--seed", type=nonneg, default=default, metavar="N",
                        help=f"{what} (default: {FILE_SEED if default is None else default})")


def add_workers(parser, default: int | None = 1, what: str = "parallel processes") -> None:
    """``--workers``; ``default=None``: the experiment file's ``[execution] workers``."""
    parser.add_argument("--workers", type=nonneg, default=default, metavar="N",
                        help=f"{what}, 0 = all cores (default: {FILE_WORKERS if default is None else default})")


def add_n_boot(parser) -> None:
    parser.add_argument("--n-boot", type=count, default=N_BOOT, metavar="N",
                        help=f"bootstrap resamples (default {N_BOOT})")


def add_progress(parser) -> None:
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress bar (there is none either when stderr is not a terminal)")


def add_set(parser, tables: str) -> None:
    parser.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE", dest="settings",
                        help=f"a setting of {tables}; VALUE in TOML (0.5, true, \"name\"; a bare word is a "
                             "string); repeatable")


def progress(args) -> bool:
    """Whether a long verb shows its progress bar: not ``--no-progress``, and stderr is a terminal."""
    return not getattr(args, "no_progress", False) and sys.stderr.isatty()


def bar(total: float, desc: str, enabled: bool, unit: str = "", initial: float = 0, **kw):
    """The progress bar every verb draws on stderr: ``desc: n/total unit [elapsed<remaining]``."""
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=desc, disable=not enabled, file=sys.stderr, unit=unit or "it",
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} " + (unit or "")
                           + " [{elapsed}<{remaining}]", **kw)


@contextmanager
def naming(flag: str):
    """Raise a ``ValueError`` (or ``OSError``) of the block as a :class:`FlagError` naming ``flag``."""
    try:
        yield
    except (ValueError, OSError) as exc:
        raise FlagError(str(exc) if str(exc).startswith(flag) else f"{flag}: {exc}") from None


# --------------------------------------------------------------------------- --set


def setting(item: str) -> tuple[str, Any]:
    """``TABLE.KEY=VALUE`` -> ``("TABLE.KEY", value)``: :func:`lurebot_sim.tables.parse_setting`, its error a
    :class:`FlagError`."""
    try:
        return parse_setting(item)
    except TableError:
        raise FlagError(f"{item!r}: give TABLE.KEY=VALUE (VALUE in TOML: 0.5, true, \"name\")") from None


def split_outside(text: str, sep: str = ",") -> list[str]:
    """``text`` split at each ``sep`` outside TOML's brackets, braces and quotes: ``a=1,b={c=2,d=3}`` gives
    ``["a=1", "b={c=2,d=3}"]``."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote and text[i - 1] != "\\" else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == sep and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return parts


def settings(items, tables=None) -> dict[str, Any]:
    """The ``--set`` items as dotted overrides (``{"pid.kp_v": 1.2}``), their tables among ``tables`` if given."""
    out = {}
    for item in items or []:
        try:
            key, value = setting(item)
        except FlagError as exc:
            raise FlagError(f"--set {exc}") from None
        table = key.partition(".")[0]
        if tables is not None and table not in tables:
            raise FlagError(f"--set {item!r}: no table [{table}] here{suggest(table, tables)}; "
                            f"the tables: {', '.join(tables)}")
        out[key] = value
    return out


# --------------------------------------------------------------------------- output folders and files


class OutputError(ValueError):
    """An output path that cannot be written; the message names the option, the path and the reason."""


def writable_dir(path, option: str = "--out") -> Path:
    """Create ``path`` if needed and prove a file can be written in it (a probe written and removed: the only test
    that answers for read-only mounts, permissions, ACLs and full disks alike); :class:`OutputError` names it."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(f"{option} {p}: exists and is not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{option} {p}: cannot create this folder ({exc.strerror or exc})") from exc
    try:
        fd, probe = tempfile.mkstemp(dir=p, prefix=".lurebot-sim-write-check-")
    except OSError as exc:
        raise OutputError(f"{option} {p}: folder not writable ({exc.strerror or exc})") from exc
    os.close(fd)
    os.unlink(probe)
    return p


def writable_file(path, option: str = "--out", create: bool = True) -> Path:
    """Prove the file ``path`` can be written: its folder is writable (made, unless not ``create``) and the path
    is not a folder or a read-only file. Nothing is written at ``path`` itself."""
    p = Path(path)
    if p.is_dir():
        raise OutputError(f"{option} {p}: is a folder, not a file")
    (writable_dir if create else check_writable)(p.parent if str(p.parent) else Path("."), f"{option} {p}: its folder")
    if p.exists() and not os.access(p, os.W_OK):
        raise OutputError(f"{option} {p}: the file exists and is read-only")
    return p


def check_writable(path, option: str = "--out") -> Path:
    """:func:`writable_dir`, leaving nothing behind: the folders it had to create are removed again."""
    p = Path(path)
    made = [q for q in [p, *p.parents] if not q.exists()]
    try:
        return writable_dir(p, option)
    finally:
        for d in made:  # deepest first, each made here
            if d.is_dir() and not any(d.iterdir()):
                d.rmdir()


# --------------------------------------------------------------------------- --out


def _record(folder: Path) -> dict:
    try:
        rec = json.loads((folder / RECORD).read_text())
    except (OSError, ValueError):
        return {}
    return rec if isinstance(rec, dict) else {}


def _files(folder: Path) -> dict[str, int]:
    """Every file under ``folder`` but the record, with its modification time."""
    return {str(f.relative_to(folder)): f.stat().st_mtime_ns for f in folder.rglob("*")
            if f.is_file() and f.name != RECORD} if folder.is_dir() else {}


def claim_out(args, out=None) -> Path | None:
    """Check ``--out`` (or ``out``) before any work, creating nothing; raises :class:`OutputError` saying why."""
    spec: OutSpec | None = getattr(args, "_out", None)
    out = out if out is not None else getattr(args, "out", None)
    if spec is None or out is None:
        return None
    p = Path(out)
    if spec.suffix:
        if p.suffix != spec.suffix and not p.is_dir():
            raise OutputError(f"--out {p}: must end in {spec.suffix}")
        writable_file(p, create=False)
    else:
        if p.exists() and not p.is_dir():
            raise OutputError(f"--out {p}: exists and is not a folder")
        check_writable(p)
        rec = _record(p)
        if rec and rec.get("verb") != spec.verb:
            raise OutputError(f"--out {p}: holds the results of `lurebot-sim {rec.get('verb')}`; give another --out")
        if _files(p) and not spec.resumable and rec.get("finished", True) and not args.fresh:
            if rec:
                raise OutputError(f"--out {p}: holds an earlier `lurebot-sim {spec.verb}` run; --fresh replaces it, "
                                  "or give another --out")
            raise OutputError(f"--out {p}: holds files of no lurebot-sim run; --fresh writes beside them (they are "
                              "left as they are), or give another --out")
    args.out, args._before = str(p), _files(p)
    return p


def record_out(args, finished: bool) -> None:
    """Note in the output folder which verb wrote it, whether it finished and the files it wrote; a finished
    ``--fresh`` run of a verb that does not resume removes the earlier run's files it did not write again."""
    spec = getattr(args, "_out", None)
    if getattr(args, "_before", None) is None or spec.suffix or not Path(args.out).is_dir():
        return
    folder, earlier = Path(args.out), _record(Path(args.out))
    written = sorted(k for k, t in _files(folder).items() if args._before.get(k) != t)
    if not finished:  # what an unfinished run wrote adds to what is there; one that wrote nothing changes nothing
        if earlier and not written:
            return
        written = sorted(set(written) | set(earlier.get("files", [])))
    elif args.fresh and not spec.resumable:
        stale = [folder / f for f in set(earlier.get("files", [])) - set(written)]
        for f in [f for f in stale if folder.resolve() in f.resolve().parents and f.is_file()]:
            f.unlink()
            for d in f.parents[:len(f.relative_to(folder).parts) - 1]:
                if not any(d.iterdir()):
                    d.rmdir()
    (folder / RECORD).write_text(json.dumps(
        {"verb": spec.verb, "finished": finished, "files": written, "time_utc": time.strftime(
            "%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "argv": sys.argv[1:]}) + "\n")


class Interrupted(KeyboardInterrupt):
    """The command was asked to stop (SIGINT or SIGTERM); ``signum`` says which."""

    def __init__(self, signum: int = signal.SIGINT):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@contextmanager
def stop_on_signals():
    """SIGTERM (and SIGINT) raise :class:`Interrupted` in the main thread while the block runs, so that a verb
    unwinds through its ``finally`` blocks (workers stopped, partial files removed). Elsewhere it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise Interrupted(signum)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def interrupted(args) -> str:
    """What an interrupted verb says: what is kept and how to continue."""
    spec, out = getattr(args, "_out", None), getattr(args, "out", None)
    if spec is None or out is None:
        return "interrupted: nothing was written; run the command again"
    if spec.resumable:
        kept = Path(getattr(args, "_kept", None) or out)  # where a verb keeps its finished work (a study, a checkpoint)
        if not kept.exists():
            return "interrupted before any result was kept; the same command starts again"
        return (f"interrupted: the finished results are kept in {kept}; the same command continues from them "
                "(--fresh starts over)")
    return f"interrupted: {out} holds a partial run; the same command starts it again"


def command(verb: str, drop: tuple[str, ...] = ()) -> str:
    """The command line that ran ``verb``, as the files it writes record it: without the flags that do not change
    results (``--fresh``, ``--no-progress``, ``--resume``) and without those of ``drop`` with their values."""
    if len(sys.argv) < 2 or sys.argv[1] != verb:
        return f"lurebot-sim {verb} (called from Python)"
    out, skip = [], False
    for a in sys.argv[2:]:
        if not skip and a not in ("--fresh", "--no-progress", "--resume") and a.partition("=")[0] not in drop:
            out.append(a)
        skip = a in drop
    return f"lurebot-sim {verb} " + " ".join(map(shlex.quote, out))


def modernise(argv: list[str]) -> list[str]:
    """``argv`` with the old spellings of :data:`RENAMED` replaced, each replacement noted on stderr."""
    out = []
    for a in argv:
        flag, eq, value = a.partition("=")
        if flag in RENAMED:
            new = RENAMED[flag]
            print(f"note: {flag} is " + (f"now {new}" if new else "the default now"), file=sys.stderr)
            if new is None:
                continue
            a = new + eq + value
        out.append(a)
    return out
