"""Recordings as analysis-ready episodes: read, leave out all-NaN episodes (named), preprocess, describe.

One pipeline for every command that takes a folder of recordings (``lurebot-sim report``, the gap
job's ``--reference``): the same reading, the same counted exclusions, the same messages.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Callable

import numpy as np

from lurebot_sim.trajectories import describe_report, options_taken, preprocess_episodes, read_paths


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _episode_name(ep, i: int) -> str:
    src = ep.metadata.get("source") if isinstance(ep.metadata, dict) else None
    if isinstance(src, dict) and src.get("path"):
        return str(src["path"])
    if isinstance(src, str) and src:
        return src
    return f"episode {i}"


def load_recordings(paths, *, options: dict | None = None, preprocess: str = "auto",
                    settings: dict | None = None, what: str = "recordings", strict: bool = False,
                    log: Callable[[str], None] = print, warn: Callable[[str], None] = _stderr,
                    ) -> tuple[list, dict[str, Any]]:
    """Episodes from files and folders, preprocessed, and a record of what was done.

    ``options``: import options (``fps``, ``scale``, ``dt``); each goes only to the files whose
    format takes it, and the record's ``options`` lists those taken (a caller that gives the same
    options to several calls checks that every one was taken somewhere; ``strict`` refuses, before
    reading anything, an option that none of these files takes). ``preprocess``: ``auto``
    (the raw tracker formats), ``on`` or ``off``; ``settings``: fields of ``PreprocessParams``.
    ``what`` starts every message (e.g. ``"reference"``, ``"condition 'real'"``).

    Raises ``ValueError`` naming a missing path, an unreadable file, or a set with no finite
    position; an episode without any finite position is left out, named in a warning and counted;
    a damaged recording inside a folder (truncated gzip, cut-off ``.npy``) is left out, named in a
    warning and listed in the record's ``left_out_damaged`` (a damaged file given by name raises).
    """
    paths = [Path(p) for p in ([paths] if isinstance(paths, (str, Path)) else paths)]
    if not paths:
        raise ValueError(f"{what}: no path given")
    for p in paths:
        if not p.exists():
            raise ValueError(f"{what}: {p} does not exist")
    where = ", ".join(map(str, paths))
    taken = options_taken(paths, dict(options or {}))
    unused = sorted(set(options or {}) - set(taken))
    if strict and unused:
        raise ValueError(f"{what}: {', '.join('--' + k for k in unused)} applies to none of the files in {where}")
    damaged: list[dict] = []
    try:
        episodes = read_paths(paths, left_out=damaged, **taken)
    except (ValueError, OSError, TypeError) as exc:
        raise ValueError(f"{what}: {exc}") from exc
    kept, empty = [], []
    for i, ep in enumerate(episodes):
        if np.isfinite(ep.positions).any():
            kept.append(ep)
        else:
            empty.append(_episode_name(ep, i))
    for name in empty:
        warn(f"warning: {what}: {name} has no finite position (every sample NaN); left out")
    if not kept:
        raise ValueError(f"{what}: no episode with a finite position in {where}"
                         + (f" ({len(empty)} all-NaN: {', '.join(empty)})" if empty else ""))
    try:
        clean, reports = preprocess_episodes(kept, mode=preprocess, **dict(settings or {}))
    except ValueError as exc:
        raise ValueError(f"{what}: {exc}") from exc
    prep = []
    for i, (ep, rep) in enumerate(zip(clean, reports)):
        if rep is not None:
            name = Path(_episode_name(ep, i)).name
            log(describe_report(rep, name))
            prep.append({"episode": name, "counts": rep["counts"], "usable_fraction": rep["output"]["usable_fraction"]})
    seconds = float(sum(np.isfinite(ep.positions).all(axis=(1, 2)).sum() * ep.dt for ep in clean))
    info = {"paths": [str(p) for p in paths], "episodes": len(clean), "left_out_empty": len(empty),
            "left_out_names": empty, "left_out_damaged": [d["path"] for d in damaged],
            "left_out_damaged_reasons": damaged, "usable_seconds": seconds, "options": taken, "preprocess": preprocess,
            "preprocessing": prep}
    return clean, info
