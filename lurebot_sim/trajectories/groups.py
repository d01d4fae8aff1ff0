"""Group recordings in a ring corridor (Papaspyros et al. 2019): reading a folder of trials, and their preprocessing.

The 2019 zebrafish experiments (Papaspyros V, Bonnet F, Collignon B, Mondada F (2019),
PLoS ONE 14:e0220559, doi:10.1371/journal.pone.0220559; data in the public repository
``epfl-mobots/plos_one_experiments``) hold, per condition, trials of 6 idTracker tracks
(``<n>_<condition>/trajectories.txt``, pixels, NaN where a track was not found): 6 fish in
``fish_only``, 5 fish and one lure moved by a robot under the tank in the mixed
conditions, whose upstream ``robot_index.txt`` names the robot's track (wrong in some
trials: :mod:`lurebot_sim.trajectories.identify` finds it from its dynamics).

What the authors' own code knows about these files, and this reader takes by default:

- 15 frames/s (``epfl-mobots/aegean``, commit ``5fa9d5bebfc9be4db86dd77c3b46a2c4c24d8a13``,
  ``exp/zebra/preprocess_trajectories.cpp``: ``int fps = 15;``);
- 1.11 m per 1024 px, y inverted (``epfl-mobots/find``, commit
  ``aaaf791c35dd4435ae6cdff1a5e739ba63e3adf0``, ``find/utils/preprocess.py``, ``--plos`` branch:
  ``'invertY': True, 'resY': 1024, 'scale': 1.11 / 1024``);
- the ring corridor of inner radius 0.19 m and outer 0.29 m (the same file's ``cspace()``:
  ``radius = (0.29, 0.19)``; ``epfl-mobots/aegean``'s ``src/tools/polygons/circular_corridor.hpp``),
  :data:`lurebot_sim.walls.RING_2019`.

The centre is the fitted ring's (the scale given, nothing else is fitted from the data).
"""

from __future__ import annotations

import gzip
import re
from pathlib import Path

from lurebot_sim.trajectories.core import Trajectories
from lurebot_sim.trajectories.lab_formats import read_idtracker_txt
from lurebot_sim.trajectories.preprocess import GROUP_PREPROCESS, PreprocessParams, preprocess
from lurebot_sim.walls import RING_2019

#: Frames per second of the 2019 trials (the authors' analysis code: ``int fps = 15;``).
FPS_2019 = 15.0
#: Metres per pixel of the 2019 trials (find's ``--plos`` preprocessing: 1.11 m / 1024 px).
SCALE_2019 = 1.11 / 1024
#: The conditions of the 2019 set: fish alone and the robot's three published behaviours.
CONDITIONS_2019 = ("fish_only", "Follower_model", "Despotic_model", "Feedback-Initiative_model")
#: The mixed conditions (5 fish and the robot's lure).
MIXED_2019 = CONDITIONS_2019[1:]


_TRIAL_RE = re.compile(r"^(\d+)_(.+)$")


def _trial_key(p: Path):
    m = _TRIAL_RE.match(p.name)
    return (int(m.group(1)), p.name) if m else (10 ** 9, p.name)


def is_trial_folder(path) -> bool:
    """Whether ``path`` is a folder of group trials (``<n>_<condition>/trajectories.txt[.gz]``, the 2019 ring set)."""
    path = Path(path)
    return path.is_dir() and any(
        (q / n).is_file() for q in path.iterdir() if q.is_dir() for n in ("trajectories.txt.gz", "trajectories.txt"))


def read_robot_index(path) -> int:
    """The 0-based robot track of an upstream ``robot_index.txt`` (plain or gzip): one integer."""
    path = Path(path)
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt") as f:
        text = f.read().strip()
    try:
        return int(text.split()[0])
    except (ValueError, IndexError):
        raise ValueError(f"{path}: a robot index file holds one integer (the 0-based robot track); got {text[:40]!r}") from None


def read_trial(folder, *, fps: float = FPS_2019, scale: float = SCALE_2019, walls=RING_2019,
               robot: bool | None = None, verbose: bool = False) -> Trajectories:
    """One trial folder (``<n>_<condition>/`` with ``trajectories.txt[.gz]`` and, for a mixed trial,
    ``robot_index.txt[.gz]``), with ``metadata["trial"]`` (the folder's name), ``metadata["condition"]``
    (its parent's) and ``metadata["robot_index_upstream"]`` (the upstream index, None when there is none).

    ``robot``: find the robot's track from its dynamics
    (:func:`~lurebot_sim.trajectories.identify.identify_robot`) and name the agents ``lure0`` (role
    ``lure``, the robot's samples through every swap) and ``fish0`` … (``True``; ``None``: when the trial
    has an upstream robot index); else the tracks are ``fish0`` … ``fish5`` as the tracker numbered them
    (``None`` without an index), or ``track0`` … (``False``: raw, nothing decided).
    """
    folder = Path(folder)
    files = [folder / n for n in ("trajectories.txt.gz", "trajectories.txt") if (folder / n).is_file()]
    if not files:
        raise FileNotFoundError(f"{folder}: no trajectories.txt[.gz] in this trial folder")
    probe = read_idtracker_txt(files[0], fps=fps, scale=scale, walls=walls, verbose=verbose)
    n = probe.n_agents
    idx = [folder / n for n in ("robot_index.txt.gz", "robot_index.txt") if (folder / n).is_file()]
    upstream = read_robot_index(idx[0]) if idx else None
    if upstream is not None and not 0 <= upstream < n:
        raise ValueError(f"{idx[0]}: robot index {upstream} is not one of the {n} tracks (0..{n - 1})")
    prefix = "track" if robot is False else "fish"
    tr = Trajectories(positions=probe.positions, dt=probe.dt, agents=tuple(f"{prefix}{i}" for i in range(n)),
                      roles={f"{prefix}{i}": "fish" for i in range(n)}, t0=probe.t0, extra=dict(probe.extra),
                      metadata=dict(probe.metadata))
    tr.metadata.update({"trial": folder.name, "condition": folder.parent.name, "robot_index_upstream": upstream})
    if robot or (robot is None and upstream is not None):
        from lurebot_sim.trajectories.identify import assign_roles, identify_robot

        found = identify_robot(tr)
        if verbose:
            import sys

            print(found.describe(folder.name), file=sys.stderr, flush=True)
        tr = assign_roles(tr, found)
    return tr


def read_trials(folder, *, fps: float = FPS_2019, scale: float = SCALE_2019, walls=RING_2019,
                robot: bool | None = None, verbose: bool = False) -> list[Trajectories]:
    """Every trial of a condition folder (e.g. ``groups/fish_only``), in trial-number order (see :func:`read_trial`)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise NotADirectoryError(f"{folder} is not a folder of trials")
    trials = sorted((p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")), key=_trial_key)
    trials = [p for p in trials if any((p / n).is_file() for n in ("trajectories.txt.gz", "trajectories.txt"))]
    if not trials:
        raise FileNotFoundError(f"{folder}: no trial folder with a trajectories.txt[.gz]")
    return [read_trial(p, fps=fps, scale=scale, walls=walls, robot=robot, verbose=verbose) for p in trials]


def preprocess_group(traj: Trajectories, params: PreprocessParams | None = None, **overrides):
    """:func:`~lurebot_sim.trajectories.preprocess.preprocess` with :data:`GROUP_PREPROCESS` (or ``params``):
    returns (trajectories at 0.12 s, report)."""
    return preprocess(traj, params or GROUP_PREPROCESS, **overrides)
