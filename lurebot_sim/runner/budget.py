"""Will it fit? The time, memory and disk a run needs, estimated before any work, and a refusal when it cannot.

Every condition says what a simulated second of one episode costs
(:attr:`~lurebot_sim.runner.conditions.Condition.cpu_cost`, ``held_bytes``,
``file_bytes``). Before the runner starts a run it adds these up over the run's
blocks and refuses, naming the estimate, a run that would need more memory than
the machine has, more disk than the output folder's file system has free, or
longer than :data:`MAX_WALL_SECONDS` on the cores it was given: a typo of
``duration = 1e12`` is an error at once, not a run that dies allocating 60 TiB
or goes on for centuries.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

#: The longest run the runner starts without being asked twice: 30 days of wall time on its cores.
MAX_WALL_SECONDS = 30 * 86400.0


class TooLarge(ValueError):
    """A run this machine cannot hold or finish; the message gives the estimate and the limit."""


@dataclass(frozen=True)
class Work:
    """One block of episodes: its condition and its simulated seconds (episodes × duration)."""

    condition: str
    seconds: float


def physical_memory() -> float | None:
    """Bytes of RAM on this machine (None where the OS does not say)."""
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, OSError, ValueError):
        return None


def human_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{n:.0f} B"
        n /= 1024
    raise AssertionError


def human_seconds(s: float) -> str:
    for unit, size in (("years", 365.25 * 86400), ("days", 86400), ("h", 3600), ("min", 60)):
        if s >= size:
            return f"{s / size:.3g} {unit}"
    return f"{s:.3g} s"


def estimate(blocks: Iterable[Work], workers: int) -> dict[str, float]:
    """CPU and wall seconds, peak memory (the ``workers`` largest blocks at once) and file bytes of ``blocks``."""
    from lurebot_sim.runner.conditions import CONDITIONS

    blocks = list(blocks)
    workers = max(1, int(workers))
    cpu = sum(CONDITIONS[b.condition].cpu_cost * b.seconds for b in blocks)
    held = sorted((CONDITIONS[b.condition].held_bytes * b.seconds for b in blocks), reverse=True)
    files = sum(CONDITIONS[b.condition].file_bytes * b.seconds for b in blocks)
    return {"cpu_seconds": cpu, "wall_seconds": cpu / min(workers, max(len(blocks), 1)),
            "memory_bytes": sum(held[:workers]), "file_bytes": files, "workers": workers}


def check(blocks: Iterable[Work], workers: int, out_dir: str | Path | None, what: str) -> dict[str, float]:
    """:func:`estimate`, or :class:`TooLarge` naming ``what`` when the machine cannot hold or finish it."""
    est = estimate(blocks, workers)
    problems = []
    ram = physical_memory()
    if ram is not None and est["memory_bytes"] > 0.8 * ram:
        problems.append(f"{human_bytes(est['memory_bytes'])} of episodes held in memory at once "
                        f"(this machine has {human_bytes(ram)})")
    if out_dir is not None:
        folder = Path(out_dir)
        while not folder.exists() and folder != folder.parent:
            folder = folder.parent
        free = shutil.disk_usage(folder).free
        if est["file_bytes"] > free:
            problems.append(f"up to {human_bytes(est['file_bytes'])} of episode files "
                            f"({human_bytes(free)} free under {folder})")
    if est["wall_seconds"] > MAX_WALL_SECONDS:
        problems.append(f"{human_seconds(est['wall_seconds'])} of wall time on {est['workers']} core(s) "
                        f"({human_seconds(est['cpu_seconds'])} of CPU; the runner starts runs of at most "
                        f"{human_seconds(MAX_WALL_SECONDS)})")
    if problems:
        raise TooLarge(f"{what} is too large for this machine: it would need " + "; ".join(problems)
                       + ". Run fewer or shorter episodes (the estimates use the costs measured per condition, "
                         "docs/runner.md)")
    return est
