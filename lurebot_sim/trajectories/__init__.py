"""Episode data: the in-memory :class:`Trajectories`, the episode file format, importers, preprocessing and resampling.

``read_trajectories`` reads this project's episode files and every supported import
(detected from the file, or named by ``format``); ``read_folder`` reads every episode of
a folder; ``preprocess`` turns raw tracker output into analysis-ready trajectories.
"""

from __future__ import annotations

import inspect
from pathlib import Path

from lurebot_sim.trajectories.core import ROLES, Trajectories
from lurebot_sim.trajectories.episode_file import (
    EpisodeWriter,
    is_episode_file,
    package_versions,
    read_episode,
    write_trajectories,
)
from lurebot_sim.trajectories.arena import Arena, fit_arena
from lurebot_sim.trajectories.importers import (
    COMPANION,
    FORMATS,
    IMPORTERS,
    detect_format,
    read_bobi_log,
    read_find_dat,
)
from lurebot_sim.trajectories.lab_formats import (
    read_idtracker_h5,
    read_idtracker_npy,
    read_idtracker_txt,
    read_idtrackerai_csv,
    read_toulouse,
    read_trex_csv,
    read_trex_npz,
    trex_group,
)
from lurebot_sim.trajectories.preprocess import (
    RAW_FORMATS,
    PreprocessParams,
    describe_report,
    preprocess,
    preprocess_episodes,
    split_segments,
)
from lurebot_sim.trajectories.resample import resample
from lurebot_sim.trajectories.groups import GROUP_PREPROCESS, is_trial_folder, preprocess_group, read_trial, read_trials
from lurebot_sim.trajectories.safe_npy import UnsafePickleError, load_npy
from lurebot_sim.trajectories.text_table import DamagedFileError

__all__ = [
    "ROLES",
    "Trajectories",
    "EpisodeWriter",
    "write_trajectories",
    "read_episode",
    "read_trajectories",
    "read_folder",
    "folder_files",
    "read_paths",
    "options_taken",
    "detect_format",
    "read_find_dat",
    "read_bobi_log",
    "read_idtracker_npy",
    "read_idtracker_h5",
    "read_idtracker_txt",
    "read_idtrackerai_csv",
    "read_trex_npz",
    "read_trex_csv",
    "read_toulouse",
    "FORMATS",
    "Arena",
    "fit_arena",
    "PreprocessParams",
    "preprocess",
    "split_segments",
    "preprocess_episodes",
    "describe_report",
    "RAW_FORMATS",
    "UnsafePickleError",
    "DamagedFileError",
    "load_npy",
    "is_episode_file",
    "package_versions",
    "resample",
    "GROUP_PREPROCESS",
    "preprocess_group",
    "read_trial",
    "read_trials",
]

#: File suffixes a folder scan considers (``.gz`` for gzipped text).
TRAJECTORY_SUFFIXES = (".parquet", ".dat", ".txt", ".log", ".npy", ".gz", ".h5", ".hdf5", ".npz", ".csv")


def _accepted(reader) -> set[str]:
    return {n for n, p in inspect.signature(reader).parameters.items() if p.kind == p.KEYWORD_ONLY}


def read_trajectories(path, format: str | None = None, **options) -> Trajectories:
    """Read one episode: this project's ``.parquet`` episode file or any supported import.

    ``format`` (one of :data:`FORMATS`) overrides detection; ``options`` go to the
    importer (e.g. ``fps=``, ``scale=``, ``arena=``; each importer's docstring lists its
    own). An option the importer does not take raises ``TypeError`` naming it.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no trajectory file at {path}")
    fmt = format or detect_format(path)
    if fmt == COMPANION:
        raise ValueError(f"{path}: a companion file of a tracker export (read with its trajectories), "
                         "not a trajectory file itself")
    if fmt == "episode":
        if options:
            raise TypeError(f"{path}: episode files take no import options; got {sorted(options)}")
        return read_episode(path)
    try:
        reader = IMPORTERS[fmt]
    except KeyError:
        raise ValueError(f"unknown format {fmt!r}; known: {', '.join(FORMATS)}") from None
    unknown = set(options) - _accepted(reader)
    if unknown:
        raise TypeError(f"{path}: the {fmt} reader takes no option {sorted(unknown)}; "
                        f"it takes {sorted(_accepted(reader))}")
    return reader(path, **options)


def folder_files(path, pattern: str | None = None) -> list[Path]:
    """The files of folder ``path`` a reader could take, sorted: those matching ``pattern`` (a glob), or else
    those with a trajectory suffix (:data:`TRAJECTORY_SUFFIXES`); hidden files are left out, and so is what
    else a run writes beside its episodes (``manifest.json``, notes)."""
    path = Path(path)
    files = sorted(path.glob(pattern)) if pattern else sorted(
        p for p in path.iterdir() if p.suffix.lower() in TRAJECTORY_SUFFIXES)
    return [f for f in files if f.is_file() and not f.name.startswith(".")]


def _leave_out(f: Path, exc: Exception, left_out: list | None) -> None:
    import sys

    print(f"warning: {exc}; left out", file=sys.stderr, flush=True)
    if left_out is not None:
        left_out.append({"path": str(f), "reason": str(exc)})


def read_folder(path, pattern: str | None = None, format: str | None = None, *, left_out: list | None = None,
                **options) -> list[Trajectories]:
    """Every episode in folder ``path`` (sorted by file name; not recursive unless ``pattern`` says ``**``).

    Hidden files (incl. unfinished ``.<name>.partial`` writes) and companion files
    (idtracker.ai's ``id_probabilities.csv``, TRex posture files) are skipped; the
    per-individual files of one TRex export make one episode. Without ``pattern`` the
    files with a known suffix are read. Each option goes to the importers that take it
    (``scale`` to the pixel formats, ``dt`` to find files, ...); an option that no file's
    importer takes raises ``TypeError``.

    A damaged file (a truncated or corrupt recording: :class:`DamagedFileError`) is left
    out with a warning naming it, and appended to ``left_out`` (``{"path", "reason"}``)
    when a list is given; when every file is damaged, the error is raised.
    """
    path = Path(path)
    if not path.is_dir():
        raise NotADirectoryError(f"{path} is not a folder")
    files = folder_files(path, pattern)
    if not files:
        raise FileNotFoundError(f"no trajectory files in {path}" + (f" matching {pattern!r}" if pattern else ""))
    plan: list[tuple[Path, str]] = []
    consumed: set[Path] = set()
    for f in files:
        if f in consumed:
            continue
        fmt = format or detect_format(f)
        if fmt == COMPANION:
            continue
        if fmt in ("trex-npz", "trex-csv"):
            consumed.update(trex_group(f))
        plan.append((f, fmt))
    if not plan:
        raise FileNotFoundError(f"no trajectory files in {path} (only companion files)")
    used: set[str] = set()
    out = []
    damaged = []
    for f, fmt in plan:
        accepted = set() if fmt == "episode" else _accepted(IMPORTERS[fmt])
        mine = {k: v for k, v in options.items() if k in accepted}
        used.update(mine)
        try:
            out.append(read_trajectories(f, format=fmt, **mine))
        except DamagedFileError as exc:
            damaged.append(exc)
            _leave_out(f, exc, left_out)
    if not out and damaged:
        raise DamagedFileError(f"{path}: every recording is damaged ({len(damaged)}): "
                               + "; ".join(map(str, damaged)))
    unused = set(options) - used
    if unused:
        raise TypeError(f"{path}: no file here takes the option(s) {sorted(unused)} "
                        f"(formats: {sorted({fmt for _, fmt in plan})})")
    return out


def options_taken(paths, options: dict) -> dict:
    """The subset of import ``options`` that some file under ``paths`` (files or folders) takes."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    fmts = set()
    accepted: set[str] = set()
    for p in map(Path, paths):
        if is_trial_folder(p):
            accepted |= {"fps", "scale"}  # read_trials: the frame rate and scale of every trial
            continue
        for f in (folder_files(p, None) if p.is_dir() else [p]):
            try:
                fmts.add(detect_format(f))
            except (ValueError, OSError):
                continue
    accepted |= set().union(*[_accepted(IMPORTERS[f]) for f in fmts if f in IMPORTERS]) if fmts else set()
    return {k: v for k, v in options.items() if k in accepted}


def read_paths(paths, *, left_out: list | None = None, **options) -> list[Trajectories]:
    """Episodes from a mix of files and folders (a folder contributes all its episodes; a folder of group trial
    folders, ``<n>_<condition>/trajectories.txt[.gz]``, one episode per trial: :func:`read_trials`, which takes
    ``fps`` and ``scale``).

    As in :func:`read_folder`, each option goes to the files whose importer takes it;
    an option that no file takes raises ``TypeError``. A damaged file inside a folder is
    left out with a warning (and listed in ``left_out``); a damaged file named directly
    raises :class:`DamagedFileError` (a ``ValueError`` naming it).
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]
    out: list[Trajectories] = []
    used: set[str] = set()
    for p in paths:
        p = Path(p)
        if is_trial_folder(p):  # a folder of group trials (the 2019 ring set): each trial one episode
            mine = {k: v for k, v in options.items() if k in ("fps", "scale")}
            out.extend(read_trials(p, **mine))
        elif p.is_dir():
            files = folder_files(p, None)
            fmts = set()
            for f in files:
                fmts.add(detect_format(f))
            accepted = set().union(*[_accepted(IMPORTERS[f]) for f in fmts if f in IMPORTERS]) if fmts else set()
            mine = {k: v for k, v in options.items() if k in accepted}
            out.extend(read_folder(p, left_out=left_out, **mine))
        else:
            fmt = detect_format(p) if p.is_file() else None
            accepted = _accepted(IMPORTERS[fmt]) if fmt in IMPORTERS else set()
            mine = {k: v for k, v in options.items() if k in accepted}
            out.append(read_trajectories(p, format=fmt, **mine))
        used.update(mine)
    unused = set(options) - used
    if unused:
        raise TypeError(f"no file in {[str(p) for p in paths]} takes the option(s) {sorted(unused)}")
    return out
