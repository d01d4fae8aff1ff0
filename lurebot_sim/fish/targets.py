"""What the virtual fish is fitted to and scored on: recorded experiments, observed as they were recorded.

:func:`load_experiments` reads recorded pairs (any format
:func:`lurebot_sim.read_trajectories` reads) into :class:`Experiment` s at the
analysis step; :class:`Observation` says how the recordings were observed
(camera frame rate, centroid window, resampling, still-fish test, segment rules)
so that :func:`simulate` observes simulated pairs the same way; :func:`histograms`
pools the six distribution observables of :mod:`lurebot_sim.analysis`
(V, r_w, |θ_w|, d, |φ|, ψ) and :func:`distances` gives their Hellinger distances.
The fit itself is :mod:`lurebot_sim.calibration.fish`.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from lurebot_sim.constants import ANALYSIS_DT
from lurebot_sim.fish.params import BurstCoastParams
from lurebot_sim.fish.simulate import simulate_fish_episodes
from lurebot_sim.trajectories import Trajectories
from lurebot_sim.trajectories.groups import is_trial_folder  # noqa: F401  (re-exported: its place is the group reader)

#: Simulated pairs per trial (hours), in episodes of this many minutes, each after this burn-in (s).
SIM_HOURS = 2.0
EPISODE_MINUTES = 30.0
BURN_IN = 30.0

# --------------------------------------------------------------------------- observables

def observable_keys(episodes: Sequence[Trajectories]) -> tuple[str, ...]:
    """The observables a fit compares: the six pair observables for pairs; for groups (more than two fish)
    also the group observables (cohesion, polarisation, milling, nearest-neighbour distance and angles,
    the barycentre's wall distance and angle: :data:`lurebot_sim.analysis.observables.GROUP_KEYS`)."""
    from lurebot_sim.analysis.observables import GROUP_KEYS, PAIR_KEYS, analysed_agents

    groups = any(len(analysed_agents(e)) > 2 for e in episodes)
    return PAIR_KEYS + GROUP_KEYS if groups else PAIR_KEYS


def histograms(episodes: Sequence[Trajectories]) -> dict[str, np.ndarray]:
    """Pooled histograms of the observables of :func:`observable_keys` over ``episodes`` (the analysis' bins)."""
    from lurebot_sim.analysis import ObservableSet

    episodes = list(episodes)
    # The correlations are not part of the objective: the shortest lag keeps their cost negligible.
    s = ObservableSet.from_trajectories(episodes, max_lag=ANALYSIS_DT, keep_values=False)
    return {k: s.hist[k].sum(axis=0) for k in observable_keys(episodes)}


def distances(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> dict[str, float]:
    """Hellinger distance per observable between two pooled histograms (the same observables), plus their ``mean``."""
    from lurebot_sim.analysis import hellinger

    if list(a) != list(b):
        raise ValueError(f"histograms of different observables cannot be compared: {list(a)} and {list(b)}")
    h = {k: float(hellinger(a[k], b[k])) for k in a}
    h["mean"] = float(np.mean([h[k] for k in a]))
    return h


@dataclass(frozen=True)
class Observation:
    """How recorded pairs were observed, so that simulated pairs are observed the same way.

    ``fps`` is the camera's frame rate and ``preprocess`` the settings of
    :func:`lurebot_sim.trajectories.preprocess` the recordings went through
    (centroid window, resampling to the analysis step, the still-fish test, the
    segment rules). ``fps=None`` means the recordings are episodes sampled directly
    at the analysis step (no preprocessing): simulated fish are then sampled the same.
    """

    fps: float | None = None
    preprocess: dict[str, Any] | None = None
    #: fish per simulated episode: the recordings' group size (2 for pairs)
    group_size: int = 2
    #: the recordings' ring corridor (outer, inner) in metres, simulated in it; None: the fish's own disc
    ring: tuple[float, float] | None = None

    def __post_init__(self):
        if isinstance(self.group_size, bool) or not isinstance(self.group_size, int) or self.group_size < 2:
            raise ValueError(f"observation group_size must be an integer of at least 2 fish; got {self.group_size!r}")
        if self.ring is not None:
            from lurebot_sim.walls import Walls

            w = Walls.of(self.ring)
            if w.inner <= 0:
                raise ValueError(f"observation ring must have an inner wall; got {self.ring!r}")
        if (self.fps is None) != (self.preprocess is None):
            raise ValueError(f"an observation needs both a frame rate and preprocessing settings, or neither; "
                             f"got fps={self.fps!r}, preprocess={self.preprocess!r}")
        if self.fps is not None and not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"observation fps must be a positive number; got {self.fps!r}")
        if self.preprocess is not None:
            from lurebot_sim.trajectories.preprocess import PreprocessParams

            PreprocessParams.from_dict(self.preprocess)  # names and values checked here

    @classmethod
    def default(cls, fps: float = 30.0) -> "Observation":
        """A camera at ``fps`` and the default preprocessing."""
        from lurebot_sim.trajectories.preprocess import PreprocessParams

        return cls(float(fps), dataclasses.asdict(PreprocessParams()))

    @classmethod
    def of_experiments(cls, experiments: Sequence["Experiment"]) -> "Observation":
        """The observation the experiments went through; an error if they did not all go through the same."""
        seen = {}
        for x in experiments:
            rec = x.source.get("preprocess")
            sizes = {e.n_agents for e in x.episodes}
            rings = {(e.walls.outer, e.walls.inner) for e in x.episodes if e.walls.inner > 0}
            if len(sizes) > 1 or len(rings) > 1:
                raise ValueError(f"experiment {x.name!r}: its segments differ in group size {sorted(sizes)} or "
                                 f"arena {sorted(rings)}")
            extra = {"group_size": max(2, sizes.pop()) if sizes else 2, "ring": rings.pop() if rings else None}
            if isinstance(rec, dict) and "params" in rec:
                fps = rec.get("frame_rate", rec.get("input", {}).get("frame_rate"))
                if fps is None:
                    raise ValueError(f"experiment {x.name!r}: its preprocessing record has no frame rate")
                seen[x.name] = cls(float(fps), dict(rec["params"]), **extra)
            else:
                seen[x.name] = cls(**extra)
        kinds = set(seen.values())
        if len(kinds) > 1:
            detail = "; ".join(f"{n}: {o.describe()}" for n, o in seen.items())
            raise ValueError(f"the experiments were not all observed the same way ({detail}); "
                             f"simulated fish can be observed only one way per fit")
        return kinds.pop()

    def __hash__(self):
        return hash((self.fps, tuple(sorted((self.preprocess or {}).items())), self.group_size, self.ring))

    def describe(self) -> str:
        group = "" if self.group_size == 2 and self.ring is None else (
            f"; groups of {self.group_size}" + (f" in the ring {self.ring[1]:g}-{self.ring[0]:g} m" if self.ring else ""))
        if self.fps is None:
            return f"sampled at {ANALYSIS_DT} s, no preprocessing" + group
        p = self.preprocess
        still = ("still fish kept" if p["still_distance"] is None else
                 f"still fish (< {p['still_distance']:g} BL in {p['still_window']:g} s) removed")
        return (f"{self.fps:g} frames/s, centroid window {p['window']:g} s, resampled to {p['dt']:g} s, {still}, "
                f"segments >= {p['min_segment']:g} s" + group)

    def in_arena(self, params: BurstCoastParams) -> BurstCoastParams:
        """``params`` in the recordings' arena: their ring's radii (cm) when they were recorded in one."""
        if self.ring is None:
            return params
        return dataclasses.replace(params, radius=round(self.ring[0] * 100.0, 9),
                                   inner_radius=round(self.ring[1] * 100.0, 9))

    def to_record(self) -> dict[str, Any]:
        rec = {"fps": self.fps if self.fps is not None else "none (sampled at the analysis step)",
               "preprocess": self.preprocess if self.preprocess is not None else "none",
               "description": self.describe()}
        if self.group_size != 2 or self.ring is not None:  # a pair in a disc keeps the record it always had
            rec["group_size"] = self.group_size
            rec["ring"] = list(self.ring) if self.ring is not None else "none"
        return rec


def observe(raw: Trajectories, settings: dict[str, Any] | None = None,
            counts: dict[str, int] | None = None) -> Trajectories:
    """A simulated episode sampled at the camera's rate, observed as the recordings were
    (:func:`lurebot_sim.trajectories.observe.observe_simulation`, whose counts it adds into ``counts``)."""
    from lurebot_sim.trajectories.observe import observe_simulation

    return observe_simulation(raw, settings, counts)


def simulate(params: BurstCoastParams, hours: float = SIM_HOURS, seed: int = 0,
             episode_minutes: float = EPISODE_MINUTES, observation: Observation | None = None,
             counts: dict[str, int] | None = None) -> list[Trajectories]:
    """``hours`` of virtual fish pairs in episodes of ``episode_minutes`` after a burn-in, observed as ``observation`` says
    (groups of its ``group_size`` fish, in its ring when the recordings were made in one).

    Without an observation (or with ``Observation()``) the fish are sampled at the
    analysis step; with a camera's frame rate they are sampled at it and go through
    :func:`observe` (the recordings' preprocessing), so that both sides are seen alike.
    """
    n = max(1, round(hours * 60.0 / episode_minutes))
    size = observation.group_size if observation is not None else 2
    if observation is not None:
        params = observation.in_arena(params)
    if observation is None or observation.fps is None:
        return simulate_fish_episodes(n, size, duration=episode_minutes * 60.0, dt=ANALYSIS_DT, seed=seed,
                                      params=params, burn_in=BURN_IN)
    raw = simulate_fish_episodes(n, size, duration=episode_minutes * 60.0, dt=1.0 / observation.fps, seed=seed,
                                 params=params, burn_in=BURN_IN)
    return [observe(e, observation.preprocess, counts) for e in raw]


# --------------------------------------------------------------------------- data

@dataclass
class Experiment:
    """One recorded experiment: its name and its segments (pair trajectories at the analysis step)."""

    name: str
    episodes: list[Trajectories]
    source: dict[str, Any] = field(default_factory=dict)

    @property
    def hours(self) -> float:
        return sum(e.duration for e in self.episodes) / 3600.0


def experiment_name(path: Path) -> str:
    """A file's name without its suffixes (``one.txt.gz`` -> ``one``)."""
    name = path.name
    while Path(name).suffix:
        name = Path(name).stem
    return name


def named(experiments: Sequence[Experiment], names, option: str) -> list[Experiment]:
    """The experiments called ``names``; a name that is none of them is refused (ValueError) naming ``option``."""
    known = [x.name for x in experiments]
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f"{option}: no experiment named {unknown}; the experiments are {known}")
    return [x for x in experiments if x.name in names]


def load_experiments(paths: Sequence[str | Path], log: Callable[[str], None] | None = None,
                     fps: float | None = None) -> list[Experiment]:
    """One :class:`Experiment` per file (a folder gives every file in it; a folder of group trials, every trial:
    :func:`load_group_trials`), preprocessed for the observables.

    Files are read with :func:`lurebot_sim.read_trajectories` (``fps`` goes to the
    importers of formats that do not record their frame rate); an import goes
    through the project's preprocessing (:func:`lurebot_sim.trajectories.preprocess`:
    jumps and swaps, short gaps, centroid windows, the analysis step), whose
    segments stay apart (NaN between them). This project's episode files are used as they are.
    A damaged or truncated file found in a folder is left out with a warning naming it (one named on its own
    raises :class:`~lurebot_sim.trajectories.text_table.DamagedFileError`).
    """
    from lurebot_sim.trajectories import TRAJECTORY_SUFFIXES, detect_format, folder_files, read_trajectories

    from lurebot_sim.trajectories.text_table import DamagedFileError

    files: list[tuple[Path, bool]] = []  # (file, found in a folder)
    groups: list[Experiment] = []
    for p in map(Path, paths):
        if is_trial_folder(p):
            groups += load_group_trials(p, log)
        elif p.is_dir():
            found = folder_files(p)
            if not found:
                raise FileNotFoundError(f"no trajectory files in {p} (none ending in {', '.join(TRAJECTORY_SUFFIXES)})")
            files += [(f, True) for f in found]
        elif p.is_file():
            files.append((p, False))
        else:
            raise FileNotFoundError(f"no experiment file or folder at {p}")
    out = list(groups)
    for f, in_folder in files:
        fmt = detect_format(f)
        try:
            traj = read_trajectories(f) if fmt == "episode" or fps is None else read_trajectories(f, fps=fps)
        except DamagedFileError as exc:
            if not in_folder:
                raise  # a file named on its own is not left out
            warnings.warn(f"left out: {exc}", stacklevel=2)
            if log:
                log(f"  left out (damaged): {f}")
            continue
        segments, record = prepared(traj, fmt)
        name = experiment_name(f)
        if any(e.name == name for e in out):
            raise ValueError(f"two experiments are named {name!r} ({f}); experiment names must be unique")
        out.append(Experiment(name, segments, {"path": str(f), **record}))
        if log:
            log(f"  {name}: {sum(s.duration for s in segments) / 3600:.2f} h in {len(segments)} segment(s)")
    return out


def load_group_trials(folder, log: Callable[[str], None] | None = None) -> list[Experiment]:
    """One :class:`Experiment` per trial of a folder of group trials
    (:func:`lurebot_sim.trajectories.groups.read_trials`, every track a fish), preprocessed for the analysis
    with the group preprocessing (:func:`~lurebot_sim.trajectories.groups.preprocess_group`)."""
    from lurebot_sim.trajectories.groups import preprocess_group, read_trials

    out = []
    for traj in read_trials(folder, robot=False):
        if any(role != "fish" for role in traj.roles.values()):
            raise ValueError(f"{folder}/{traj.metadata.get('trial')}: calibrating the fish needs trials of fish only; "
                             f"roles {sorted(set(traj.roles.values()))}")
        ep, report = preprocess_group(traj)
        name = str(traj.metadata["trial"])
        summary = {"name": report["name"], "version": report["version"], "params": report["params"],
                   "frame_rate": report["input"]["frame_rate"], "counts": report["counts"],
                   "usable_fraction": report["output"]["usable_fraction"]}
        out.append(Experiment(name, [ep], {"path": str(Path(folder) / name), "format": "group trial",
                                           "preprocess": summary}))
        if log:
            log(f"  {name}: {ep.duration / 3600:.2f} h of {ep.n_agents} fish, usable "
                f"{summary['usable_fraction']:.2f}")
    return out


def prepared(traj: Trajectories, fmt: str, params=None) -> tuple[list[Trajectories], dict[str, Any]]:
    """The episode at the analysis step, and a record of what was done to get it (an import goes through
    :func:`lurebot_sim.trajectories.preprocess` with ``params``, default its defaults)."""
    from lurebot_sim.trajectories import preprocess

    if fmt == "episode":
        if abs(traj.dt - ANALYSIS_DT) > 1e-9:
            raise ValueError(f"{traj.metadata.get('source', {}).get('path', 'episode')}: dt = {traj.dt} s; "
                             f"episode files must be at the analysis step {ANALYSIS_DT} s (preprocess them first)")
        return [traj], {"format": fmt, "preprocess": traj.metadata.get("preprocess", "none (an episode file)")}
    out, report = preprocess(traj, params)
    summary = {"name": report["name"], "version": report["version"], "params": report["params"],
               "frame_rate": report["input"]["frame_rate"],
               "counts": report["counts"], "usable_fraction": report["output"]["usable_fraction"]}
    return [out], {"format": fmt, "assumptions": traj.metadata.get("assumptions"), "preprocess": summary}
