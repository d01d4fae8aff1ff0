"""What the cameras and the tracker make of the true poses, without rendering: a perception error model.

An :class:`ErrorModel` is fitted (:func:`fit_error_model`) on DLI-BP-tracked episodes of the twin,
whose records hold both the true poses (``positions``, ``yaw``) and what the controllers saw
(``extra["tracked_lure"]``, ``["tracked_robot"]``, ``["tracked_fish"]``: x, y, heading). For each
role (lure, robot, fish) and each state of the pair it measures on the frames of the fit: the bins of the
true fish–lure distance (where the two blobs touch, merge and swap: :data:`DISTANCE_BINS_M`) and, for a
model fitted with ``off_magnet_m``, one more state, the lure off its magnet (its true distance from its
robot beyond ``off_magnet_m``, the magnet's capture radius: there the tracker and the filter lose and
re-find the lure, and their errors are many times the coupled lure's; drawn while the lure rides its
magnet, such errors send the controller to fetch a lure that is not lost):

- ``latency_frames``: the whole number of camera frames by which the report lags the truth (the lag
  that minimises the lure's median position error);
- ``p_hold``: how often the report repeats the previous one exactly although the truth moved (a frame
  without a fix, held); where the truth did not move (by :data:`STILL_M`), the renders, and so the
  reports, are the same as the frame before: the model repeats its report too;
- ``p_outlier``: how often the error leaves the core (position error beyond :data:`OUTLIER_SDS` robust
  SDs of its bin or :data:`OUTLIER_MIN_M`, or heading error beyond :data:`OUTLIER_HEADING_RAD`: a
  merge, a swap, a blob cut by the mask), ``p_stay``: how often an outlying frame follows an outlying
  one (merges last), and the outlying errors themselves, kept as whole runs (consecutive outlying frames
  of one episode, each belonging to the state it began in: ``run_starts``), with ``p_run``, how often a run
  begins on a frame outside one;
- ``bias_xy``, ``sd_xy``: the mean and SD of the core's position errors in the body frame of the true
  pose (along, across the heading: a blob's centroid is not the body's reference point), per bin;
  ``sd_heading``: the SD of the core's heading errors;
- ``rho_xy``, ``rho_heading``: the core errors' lag-one autocorrelation (all states together);
- ``accel_gain`` (a model fitted with ``frame_dt``): the core error's part in proportion to the truth's
  acceleration (along, across its heading, and its angular acceleration; backward second differences over
  ``frame_dt``), least squares over the core frames. A filter that hands over its estimate ahead of the
  frame misses the acceleration since (−½ a Δt² for one frame at constant velocity): that error is not
  noise, it moves with the motion, and drawn as noise it disturbs the loop where the filter's would not.

:class:`ModelledObserver` turns the true poses of each control step into modelled reports: the
truth ``latency_frames`` frames back, plus an AR(1) core error with the state's SD and the fit's
correlation and the acceleration term, the previous report held with its ``p_hold``; a run of the fit's
outlying errors begins with the state's ``p_run`` and is replayed whole, from its first frame to its last,
in place of the core. (A model fitted before runs were kept whole, the shipped default among them, enters a
run at the rate that gives ``p_outlier`` with ``p_stay``, goes on with ``p_stay`` and replays consecutive
outlying errors of the fit from a random start.)
The model knows the settings it was fitted and validated on
(``validated``: the ``[perception]`` table, the arena, the agents, the control rate) and refuses
others (:meth:`ErrorModel.check`), naming the setting. The shipped models are
``lurebot_sim/perception/error_model.json`` (BOBI's tracked stack) and ``error_model_best.json`` (the
best stack's perception: the tracker keeping the lure's identity, the Kalman filter), each with its fit
command and validation (docs/perception.md, "The perception error model"); a run takes the one fitted on
its settings (:meth:`ErrorModel.for_settings`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from lurebot_sim.angles import wrap_angle

#: Edges (m) of the bins of the true fish–lure distance the rates and SDs are measured in.
DISTANCE_BINS_M = (0.0, 0.03, 0.06, 0.12, np.inf)
#: A position error beyond this many robust SDs of its bin is an outlier (or beyond OUTLIER_MIN_M).
OUTLIER_SDS = 5.0
#: The smallest position error (m) counted as an outlier, whatever the bin's SD.
OUTLIER_MIN_M = 0.004
#: A heading error beyond this (rad) is an outlier (a head-tail flip, a merged blob's orientation).
OUTLIER_HEADING_RAD = 0.6
#: Outlying errors kept per role and state: whole runs of them, chosen at random when the fit holds more.
MAX_OUTLIERS = 1500
#: A state seen on fewer fit frames than this takes its role's errors pooled over all states.
MIN_STATE_FRAMES = 200
#: A truth that moved less than this (m, or rad for the heading) since the frame before did not move.
STILL_M = 1e-7
#: The roles in the order of a report.
ROLES = ("lure", "robot", "fish")
#: The file of the shipped model of BOBI's tracked stack (the tracker's defaults, no estimator).
DEFAULT_PATH = Path(__file__).with_name("error_model.json")
#: The shipped models: the default first, then every ``error_model_<name>.json`` beside it (one per set of
#: settings it was fitted and validated on; :meth:`ErrorModel.for_settings` picks the one that holds).
SHIPPED_GLOB = "error_model_*.json"


def shipped_paths() -> list[Path]:
    """The shipped models' files, the default first."""
    return [DEFAULT_PATH, *sorted(DEFAULT_PATH.parent.glob(SHIPPED_GLOB))]


class UnvalidatedSetting(ValueError):
    """A run asked the error model for a setting it was not fitted and validated on."""


def n_states(off_magnet: bool) -> int:
    """The states a model's errors are measured in: the distance bins, and the lure off its magnet if split."""
    return len(DISTANCE_BINS_M) - 1 + int(bool(off_magnet))


@dataclass
class RoleErrors:
    """One role's errors per state (arrays of length :func:`n_states`): the distance bins, then, in a model
    fitted with ``off_magnet_m``, the lure off its magnet."""

    frames: np.ndarray
    p_hold: np.ndarray
    p_outlier: np.ndarray
    sd_xy: np.ndarray  # (bins, 2): along, across the true heading
    sd_heading: np.ndarray
    rho_xy: float
    rho_heading: float
    outliers: list  # per bin: (k, 3) errors (along, across, dheading)
    bias_xy: np.ndarray | None = None  # (bins, 2): along, across the true heading
    p_stay: np.ndarray | None = None  # P(outlier | outlier the frame before); None: = p_outlier (independent)
    #: per state: where each whole run of the fit's outlying errors starts in ``outliers`` (None: a model fitted
    #: before runs were kept whole, its runs drawn with ``p_stay``)
    run_starts: list | None = None
    #: per state: P(a run starts | no run the frame before); with ``run_starts``
    p_run: np.ndarray | None = None
    #: (3,): the core error (along, across, heading) per unit of the truth's acceleration (along, across: m/s²;
    #: angular: rad/s²); None: none (with the model's ``frame_dt``)
    accel_gain: np.ndarray | None = None

    def __post_init__(self):
        if self.bias_xy is None:
            self.bias_xy = np.zeros_like(np.asarray(self.sd_xy, float))
        if self.p_stay is None:
            self.p_stay = np.asarray(self.p_outlier, float).copy()
        if (self.run_starts is None) != (self.p_run is None):
            raise ValueError("error model: run_starts and p_run come together")

    @property
    def p_enter(self) -> np.ndarray:
        """P(outlier | not the frame before), so that the stationary rate is ``p_outlier``."""
        p, q = self.p_outlier, self.p_stay
        return np.clip(np.where(p < 1, p * (1 - q) / np.maximum(1 - p, 1e-12), 1.0), 0.0, 1.0)

    def to_dict(self) -> dict:
        return {"frames": self.frames.tolist(), "p_hold": self.p_hold.tolist(), "p_outlier": self.p_outlier.tolist(),
                "sd_xy": self.sd_xy.tolist(), "bias_xy": np.asarray(self.bias_xy).tolist(),
                "p_stay": np.asarray(self.p_stay).tolist(),
                "sd_heading": self.sd_heading.tolist(), "rho_xy": self.rho_xy,
                "rho_heading": self.rho_heading, "outliers": [np.round(o, 6).tolist() for o in self.outliers],
                **({} if self.run_starts is None else {"run_starts": [list(map(int, r)) for r in self.run_starts],
                                                       "p_run": np.asarray(self.p_run).tolist()}),
                **({} if self.accel_gain is None else {"accel_gain": np.asarray(self.accel_gain).tolist()})}

    @classmethod
    def from_dict(cls, d: dict, nb: int = len(DISTANCE_BINS_M) - 1) -> "RoleErrors":
        out = cls(np.asarray(d["frames"], int), np.asarray(d["p_hold"], float), np.asarray(d["p_outlier"], float),
                  np.asarray(d["sd_xy"], float).reshape(nb, 2), np.asarray(d["sd_heading"], float),
                  float(d["rho_xy"]), float(d["rho_heading"]),
                  [np.asarray(o, float).reshape(-1, 3) for o in d["outliers"]],
                  np.asarray(d.get("bias_xy", np.zeros((nb, 2))), float).reshape(nb, 2),
                  np.asarray(d["p_stay"], float) if "p_stay" in d else None,
                  [np.asarray(r, int) for r in d["run_starts"]] if "run_starts" in d else None,
                  np.asarray(d["p_run"], float) if "p_run" in d else None,
                  np.asarray(d["accel_gain"], float).reshape(3) if "accel_gain" in d else None)
        for name in ("frames", "p_hold", "p_outlier", "sd_heading"):
            if getattr(out, name).shape != (nb,):
                raise ValueError(f"error model: {name} needs {nb} states; got {getattr(out, name).shape}")
        if len(out.outliers) != nb:
            raise ValueError(f"error model: outliers needs {nb} states; got {len(out.outliers)}")
        if out.run_starts is not None:
            if len(out.run_starts) != nb or out.p_run.shape != (nb,):
                raise ValueError(f"error model: run_starts and p_run need {nb} states")
            for k, (r, pool) in enumerate(zip(out.run_starts, out.outliers)):
                if len(r) and (r[0] != 0 or np.any(np.diff(r) <= 0) or r[-1] >= len(pool)):
                    raise ValueError(f"error model: run_starts of state {k} must rise from 0 within its "
                                     f"{len(pool)} outlying errors; got {r.tolist()[:8]}")
        return out


@dataclass
class ErrorModel:
    """A fitted perception error model: its latency, each role's errors, the settings it holds for."""

    latency_frames: int
    roles: dict[str, RoleErrors]
    validated: dict[str, Any]
    provenance: dict[str, Any] = field(default_factory=dict)
    validation: dict[str, Any] = field(default_factory=dict)
    #: m: a lure this far or farther from its robot (true poses) is off its magnet, a state of its own; None: the
    #: model knows the distance bins only
    off_magnet_m: float | None = None
    #: s: the frames' period the truth's accelerations are measured over (a model with ``accel_gain``); None: no
    #: error in proportion to the acceleration
    frame_dt: float | None = None

    def __post_init__(self):
        if self.latency_frames < 0:
            raise ValueError(f"latency_frames must be >= 0; got {self.latency_frames}")
        if self.off_magnet_m is not None and not (np.isfinite(self.off_magnet_m) and self.off_magnet_m > 0):
            raise ValueError(f"off_magnet_m must be a positive distance (m) or None; got {self.off_magnet_m}")
        missing = [r for r in ROLES if r not in self.roles]
        if missing:
            raise ValueError(f"error model: no errors for role(s) {missing}")
        if self.frame_dt is not None and not (np.isfinite(self.frame_dt) and self.frame_dt > 0):
            raise ValueError(f"frame_dt must be a positive period (s) or None; got {self.frame_dt}")
        ns = n_states(self.off_magnet_m is not None)
        for r, e in self.roles.items():
            if e.accel_gain is not None and self.frame_dt is None:
                raise ValueError(f"error model: role {r!r} has an accel_gain but the model no frame_dt")
            if len(e.p_outlier) != ns:
                raise ValueError(f"error model: role {r!r} has {len(e.p_outlier)} states; this model needs {ns} "
                                 f"({'with' if ns > len(DISTANCE_BINS_M) - 1 else 'without'} the lure off its magnet)")

    # ------------------------------------------------------------------ the settings it holds for
    def check(self, settings: dict[str, Any]) -> None:
        """Refuse (:class:`UnvalidatedSetting`, naming it) any setting that differs from the validated ones."""
        for key, value in settings.items():
            if key not in self.validated:
                raise UnvalidatedSetting(f"the perception error model was not validated for {key} = {value!r} "
                                         f"(it knows {sorted(self.validated)})")
            want = self.validated[key]
            same = (np.isclose(float(value), float(want)) if isinstance(want, float) and not isinstance(want, bool)
                    else value == want)
            if not same:
                raise UnvalidatedSetting(f"the perception error model was fitted and validated with {key} = {want!r}; "
                                         f"this run has {key} = {value!r} (fit it for these settings: "
                                         f"docs/perception.md, 'The perception error model')")

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict:
        return {"latency_frames": self.latency_frames, "distance_bins_m": [float(b) for b in DISTANCE_BINS_M],
                "off_magnet_m": self.off_magnet_m, "frame_dt": self.frame_dt,
                "roles": {r: e.to_dict() for r, e in self.roles.items()}, "validated": self.validated,
                "provenance": self.provenance, "validation": self.validation}

    @classmethod
    def from_dict(cls, d: dict) -> "ErrorModel":
        bins = [float(b) for b in d.get("distance_bins_m", DISTANCE_BINS_M)]
        if bins != [float(b) for b in DISTANCE_BINS_M]:
            raise ValueError(f"error model: distance bins {bins} differ from this version's {list(DISTANCE_BINS_M)}")
        off = d.get("off_magnet_m")
        ns = n_states(off is not None)
        return cls(int(d["latency_frames"]), {r: RoleErrors.from_dict(e, ns) for r, e in d["roles"].items()},
                   dict(d["validated"]), dict(d.get("provenance", {})), dict(d.get("validation", {})),
                   None if off is None else float(off),
                   None if d.get("frame_dt") is None else float(d["frame_dt"]))

    def save(self, path) -> Path:
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=1, default=float) + "\n")
        return path

    @classmethod
    def load(cls, path=None) -> "ErrorModel":
        path = Path(path) if path is not None else DEFAULT_PATH
        if not path.exists():
            raise FileNotFoundError(f"no perception error model at {path} (fit one: docs/perception.md)")
        return cls.from_dict(json.loads(path.read_text()))

    @classmethod
    def for_settings(cls, settings: dict[str, Any], paths: Sequence | None = None) -> "ErrorModel":
        """The first of the shipped models (or of ``paths``) fitted and validated on ``settings``; none holding,
        :class:`UnvalidatedSetting` naming what each model was fitted with instead."""
        why = []
        for path in (shipped_paths() if paths is None else [Path(p) for p in paths]):
            if not path.exists():
                continue
            model = cls.load(path)
            try:
                model.check(settings)
            except UnvalidatedSetting as exc:
                why.append(f"{path.name}: {exc}")
                continue
            model.provenance = {**model.provenance, "model_file": path.name}
            return model
        if not why:
            raise FileNotFoundError("no perception error model is shipped (fit one: docs/perception.md)")
        raise UnvalidatedSetting("no perception error model holds for this run's settings; " + "; ".join(why))

    def observer(self, pairs: int, n_fish: int, seed) -> "ModelledObserver":
        return ModelledObserver(self, pairs, n_fish, seed)


def _bin(distance: np.ndarray) -> np.ndarray:
    d = np.where(np.isfinite(distance), distance, np.inf)
    return np.clip(np.searchsorted(DISTANCE_BINS_M, d, side="right") - 1, 0, len(DISTANCE_BINS_M) - 2)


def _states(fish_lure: np.ndarray, lure_robot: np.ndarray, off_magnet_m: float | None) -> np.ndarray:
    """Each sample's state: the bin of its fish–lure distance, or, with ``off_magnet_m``, the last state where the
    lure lies that far or farther from its robot (the same rule in the fit and in the observer)."""
    state = _bin(fish_lure)
    if off_magnet_m is not None:
        state = np.where(lure_robot >= off_magnet_m, len(DISTANCE_BINS_M) - 1, state)
    return state


class ModelledObserver:
    """The modelled reports of one episode, step by step: ``observer(lure, robot, fish) -> (lure, robot, fish)``
    (arrays (pairs, 3), (pairs, 3), (n_fish, 3): x, y, heading), the pair's own fish–lure distance choosing the
    bin (the nearest fish of each lure; each fish's nearest lure), a lure off its magnet (a model with
    ``off_magnet_m``) the last state for its lure and robot and for the fish nearest it."""

    def __init__(self, model: ErrorModel, pairs: int, n_fish: int, seed):
        self.model = model
        self.rng = np.random.default_rng(seed)
        self.sizes = {"lure": pairs, "robot": pairs, "fish": n_fish}
        lag = model.latency_frames
        self._truth: list = []  # the last lag + 1 true states
        self._lag = lag
        self._core = {r: np.zeros((n, 3)) for r, n in self.sizes.items()}
        self._run = {r: np.full(n, -1) for r, n in self.sizes.items()}  # index into the bin's pool; -1: no outlier
        self._run_state = {r: np.zeros(n, int) for r, n in self.sizes.items()}  # the state whose pool a run replays
        self._run_end = {r: np.zeros(n, int) for r, n in self.sizes.items()}  # where that run ends in its pool
        self._last: dict[str, np.ndarray | None] = {r: None for r in ROLES}
        self._history: dict[str, list] = {r: [] for r in ROLES}  # the last three (lagged) truths: the one before, and
        # the accelerations
        self.counts = {"frames": 0, "held": 0, "outliers": 0}

    def __call__(self, lure: np.ndarray, robot: np.ndarray, fish: np.ndarray):
        self._truth.append((np.array(lure, float), np.array(robot, float), np.array(fish, float)))
        if len(self._truth) > self._lag + 1:
            self._truth.pop(0)
        lure_t, robot_t, fish_t = self._truth[0]  # the oldest kept: lag frames back (fewer at the start)
        gap = np.hypot(*(lure_t[:, None, :2] - fish_t[None, :, :2]).transpose(2, 0, 1))  # (pairs, fish)
        off = self.model.off_magnet_m
        lure_robot = np.hypot(*(lure_t[:, :2] - robot_t[:, :2]).T)
        if gap.size:  # each fish takes the state of its nearest lure's magnet
            pair = _states(gap.min(axis=1), lure_robot, off)
            fish_s = _states(gap.min(axis=0), lure_robot[gap.argmin(axis=0)], off)
        else:
            pair = _states(np.full(len(lure_t), np.inf), lure_robot, off)
            fish_s = _bin(np.full(len(fish_t), np.inf))
        out = []
        for role, truth, states in zip(ROLES, (lure_t, robot_t, fish_t), (pair, pair, fish_s)):
            out.append(self._report(role, truth, states))
        self.counts["frames"] += 1
        return tuple(out)

    def close(self) -> None:
        """Nothing to free (the tracked observer's renderers hold GL contexts; this one renders nothing)."""

    def _replay_runs(self, role: str, e: RoleErrors, states: np.ndarray, u: np.ndarray, err: np.ndarray) -> None:
        """Whole runs of the fit's outlying errors: one starts with its state's ``p_run`` and replays to its end,
        whatever the state does meanwhile (a merge, once begun, plays out)."""
        run, owner, end = self._run[role], self._run_state[role], self._run_end[role]
        for i in range(len(states)):
            k = int(states[i])
            if run[i] < 0 and len(e.run_starts[k]) and u[i] < e.p_run[k]:
                starts = e.run_starts[k]
                j = int(self.rng.integers(len(starts)))
                run[i], owner[i] = starts[j], k
                end[i] = starts[j + 1] if j + 1 < len(starts) else len(e.outliers[k])
            if run[i] >= 0:
                err[i] = e.outliers[owner[i]][run[i]]
                self.counts["outliers"] += 1
                run[i] += 1
                if run[i] >= end[i]:
                    run[i] = -1

    def _report(self, role: str, truth: np.ndarray, bins: np.ndarray) -> np.ndarray:
        e = self.model.roles[role]
        n = len(truth)
        rng = self.rng
        core = self._core[role]
        rx, rh = e.rho_xy, e.rho_heading
        z = rng.standard_normal((n, 3))
        core[:, :2] = rx * core[:, :2] + np.sqrt(1 - rx * rx) * e.sd_xy[bins] * z[:, :2]
        core[:, 2] = rh * core[:, 2] + np.sqrt(1 - rh * rh) * e.sd_heading[bins] * z[:, 2]
        err = core.copy()
        err[:, :2] += e.bias_xy[bins]
        hist = self._history[role]
        hist.append(truth.copy())
        if len(hist) > 3:
            hist.pop(0)
        if e.accel_gain is not None and len(hist) == 3 and all(len(h) == n for h in hist):
            acc = _accelerations(np.stack(hist), self.model.frame_dt)[-1]
            err += np.where(np.isfinite(acc), acc, 0.0) * e.accel_gain
        u = rng.random((n, 2))
        run = self._run[role]
        if e.run_starts is not None:
            self._replay_runs(role, e, bins, u[:, 0], err)
        for i in range(n if e.run_starts is None else 0):
            k = bins[i]
            pool = e.outliers[k]
            if not len(pool):
                run[i] = -1
                continue
            if run[i] >= 0 and u[i, 0] < e.p_stay[k]:
                run[i] = (run[i] + 1) % len(pool)  # the run goes on: the next outlying error of the fit
            elif run[i] < 0 and u[i, 0] < e.p_enter[k]:
                run[i] = int(rng.integers(len(pool)))
            else:
                run[i] = -1
            if run[i] >= len(pool):
                run[i] = int(rng.integers(len(pool)))
            if run[i] >= 0:
                err[i] = pool[run[i]]
                self.counts["outliers"] += 1
        rep = truth.copy()
        c, s = np.cos(truth[:, 2]), np.sin(truth[:, 2])
        ok = np.isfinite(c)
        c, s = np.where(ok, c, 1.0), np.where(ok, s, 0.0)
        rep[:, 0] += c * err[:, 0] - s * err[:, 1]
        rep[:, 1] += s * err[:, 0] + c * err[:, 1]
        rep[:, 2] = wrap_angle(truth[:, 2] + err[:, 2])
        last = self._last[role]
        if last is not None:
            still = np.all(np.abs(truth - hist[-2]) <= STILL_M, axis=1)
            hold = (u[:, 1] < e.p_hold[bins]) | still
            rep[hold] = last[hold]
            self.counts["held"] += int((hold & ~still).sum())
        self._last[role] = rep.copy()
        return rep


# --------------------------------------------------------------------------- the fit


def _require_tracked(ep) -> None:
    """Refuse an episode that does not record what the controllers saw (not a DLI-BP-tracked one), naming it."""
    missing = [f"tracked_{r}" for r in ROLES if f"tracked_{r}" not in ep.extra]
    if missing:
        raise ValueError(f"fit_error_model: an episode without {missing} (condition "
                         f"{ep.metadata.get('condition')!r}): fit on DLI-BP-tracked episodes")


def _role_series(ep) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(truth (T, 3), report (T, 3)) per role of a one-pair, one-fish tracked episode."""
    _require_tracked(ep)
    roles = {}
    for role in ROLES:
        key = f"tracked_{role}"
        i = ep.agent_index(role)
        truth = np.concatenate([ep.positions[:, i], ep.yaw[:, i:i + 1]], axis=1)
        rep = np.asarray(ep.extra[key], float).reshape(len(truth), 3)
        roles[role] = (truth, rep)
    return roles


def _errors(truth: np.ndarray, rep: np.ndarray, lag: int) -> np.ndarray:
    """(T − lag, 3) errors of the reports against the truth ``lag`` frames back: position in the true pose's
    body frame (along, across its heading), heading."""
    t, r = truth[: len(truth) - lag], rep[lag:]
    d = r[:, :2] - t[:, :2]
    c, s = np.cos(t[:, 2]), np.sin(t[:, 2])
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], wrap_angle(r[:, 2] - t[:, 2])], axis=1)


def _accelerations(truth: np.ndarray, dt: float) -> np.ndarray:
    """(T, ..., 3) the truth's accelerations (T, ..., 3 poses: x, y, heading): along and across its heading
    (m/s²) and angular (rad/s²), backward second differences over ``dt`` (NaN for the first two frames)."""
    out = np.full(truth.shape, np.nan)
    if len(truth) < 3:
        return out
    p = truth[..., :2]
    a = (p[2:] - 2.0 * p[1:-1] + p[:-2]) / (dt * dt)
    th = truth[2:, ..., 2]
    c, s = np.cos(th), np.sin(th)
    out[2:, ..., 0] = c * a[..., 0] + s * a[..., 1]
    out[2:, ..., 1] = -s * a[..., 0] + c * a[..., 1]
    out[2:, ..., 2] = (wrap_angle(truth[2:, ..., 2] - truth[1:-1, ..., 2])
                       - wrap_angle(truth[1:-1, ..., 2] - truth[:-2, ..., 2])) / (dt * dt)
    return out


def _lag1(x: np.ndarray, ok: np.ndarray) -> float:
    """The lag-one autocorrelation of the series x (T, k) over consecutive frames both ``ok``."""
    both = ok[1:] & ok[:-1]
    if both.sum() < 10:
        return 0.0
    a, b = x[1:][both], x[:-1][both]
    a, b = a - a.mean(axis=0), b - b.mean(axis=0)
    den = np.sqrt((a * a).sum() * (b * b).sum())
    return float(np.clip((a * b).sum() / den, -0.99, 0.99)) if den > 0 else 0.0


def _fit_state(e: np.ndarray, held: np.ndarray, sel: np.ndarray, first: np.ndarray, seed: int = 0):
    """One state's errors from the frames ``sel`` of the errors ``e`` (n, 3), ``held`` marking the held reports and
    ``first`` each episode's first frame: (p_hold, p_outlier, p_stay, sd_xy, bias_xy, sd_heading, outlier pool,
    the runs' starts in it, p_run, core mask). A run is consecutive outlying frames of one episode, begun in this
    state; the pool keeps them whole, a random choice of them where they hold more than :data:`MAX_OUTLIERS`."""
    from lurebot_sim.perception.realism import robust_sd

    p_hold = held[sel].mean()
    live = sel & ~held
    # fewer than two finite errors give no spread
    sx, sy = (robust_sd(c) if np.isfinite(c).sum() >= 2 else 0.0 for c in (e[live, 0], e[live, 1]))
    mx, my = (np.median(e[live, 0]), np.median(e[live, 1])) if live.any() else (0.0, 0.0)
    lim = max(OUTLIER_SDS * np.hypot(sx, sy), OUTLIER_MIN_M)
    # every outlying frame of the fit, in any state (the runs go on whatever the state does), and this state's
    any_out = (~held & np.all(np.isfinite(e), axis=1)
               & ((np.hypot(e[:, 0] - mx, e[:, 1] - my) > lim) | (np.abs(e[:, 2]) > OUTLIER_HEADING_RAD)))
    out = any_out & sel
    inside = live & ~out
    p_out = out.sum() / max(live.sum(), 1)
    after = np.zeros(len(e), bool)
    after[1:] = out[:-1] & live[1:]
    after &= sel
    p_stay = (out & after).sum() / after.sum() if after.sum() else p_out
    sd_xy = (np.std(e[inside, 0]), np.std(e[inside, 1])) if inside.sum() > 1 else (sx, sy)
    bias = (np.mean(e[inside, 0]), np.mean(e[inside, 1])) if inside.any() else (mx, my)
    sd_h = float(np.std(e[inside, 2])) if inside.sum() > 1 else 0.0
    # runs: consecutive outlying frames of one episode; a run belongs to the state it began in
    begins = any_out & (first | ~np.concatenate([[False], any_out[:-1]]))
    ends = any_out & np.concatenate([~any_out[1:] | first[1:], [True]])  # a run's last frame
    b0, b1 = np.flatnonzero(begins), np.flatnonzero(ends) + 1
    mine = out[b0]
    runs = list(zip(b0[mine].tolist(), b1[mine].tolist()))
    quiet = sel & ~held & ~out
    p_run = len(runs) / max(int(quiet.sum()), 1)
    if sum(b - a for a, b in runs) > MAX_OUTLIERS:
        # whole runs in a random order until the budget is spent (the last one whole, so that long runs are kept
        # as often as short ones and the kept runs' lengths are the fit's), then in the fit's order
        order = np.random.default_rng(seed).permutation(len(runs))
        keep, total = [], 0
        for j in order.tolist():
            keep.append(j)
            total += runs[j][1] - runs[j][0]
            if total >= MAX_OUTLIERS:
                break
        runs = [runs[j] for j in sorted(keep)]
    pool = np.concatenate([e[a:b] for a, b in runs]) if runs else np.zeros((0, 3))
    starts = np.cumsum([0] + [b - a for a, b in runs])[:-1].astype(int) if runs else np.zeros(0, int)
    return p_hold, p_out, p_stay, sd_xy, bias, sd_h, pool, starts, p_run, inside


def fit_error_model(episodes: Sequence, validated: dict[str, Any], provenance: dict[str, Any] | None = None,
                    max_lag: int = 4, skip_s: float = 1.0, off_magnet_m: float | None = None,
                    accel: bool = True) -> ErrorModel:
    """Fit an :class:`ErrorModel` on DLI-BP-tracked episodes (one pair, one fish, every control step recorded).

    ``validated``: the settings the episodes ran with (:func:`settings_of`); ``skip_s``: seconds dropped at
    each episode's start (the tracker's first fixes); ``off_magnet_m``: the lure–robot distance (m, true poses)
    beyond which the lure is off its magnet, a state of its own (None: the distance bins only). A state seen on
    fewer than :data:`MIN_STATE_FRAMES` frames takes the role's errors pooled over all states. ``accel``: fit each
    role's ``accel_gain`` over the episodes' period (False: the core is noise alone)."""
    if not episodes:
        raise ValueError("fit_error_model: no episodes")
    series = []
    for ep in episodes:
        every = ep.metadata.get("record_every", 1)
        if every != 1:
            raise ValueError(f"fit_error_model: episodes must record every control step (record_every = 1); "
                             f"got record_every = {every}")
        skip = int(round(skip_s / ep.dt))
        series.append({r: (t[skip:], p[skip:]) for r, (t, p) in _role_series(ep).items()})
    # latency: the lag that minimises the lure's median position error over all episodes
    med = []
    for lag in range(max_lag + 1):
        e = np.concatenate([_errors(*s["lure"], lag) for s in series])
        med.append(np.nanmedian(np.hypot(e[:, 0], e[:, 1])))
    lag = int(np.argmin(med))
    ns = n_states(off_magnet_m is not None)
    dts = {round(float(ep.dt), 9) for ep in episodes}
    if accel and len(dts) != 1:
        raise ValueError(f"fit_error_model: the episodes' periods differ ({sorted(dts)}); fit them apart")
    frame_dt = float(episodes[0].dt) if accel else None
    roles = {}
    for role in ROLES:
        errs, states, holds, accs = [], [], [], []
        for s in series:
            truth_l, truth_r, truth_f = s["lure"][0], s["robot"][0], s["fish"][0]
            m = len(truth_l) - lag
            state = _states(np.hypot(*(truth_l[:m, :2] - truth_f[:m, :2]).T),
                            np.hypot(*(truth_l[:m, :2] - truth_r[:m, :2]).T), off_magnet_m)
            truth, rep = s[role]
            e = _errors(truth, rep, lag)
            same = np.zeros(len(e), bool)
            same[1:] = np.all(rep[lag + 1:] == rep[lag:-1], axis=1)
            t = truth[: len(truth) - lag]
            moved = np.ones(len(e), bool)
            moved[1:] = np.any(np.abs(np.diff(t, axis=0)) > STILL_M, axis=1)
            errs.append(e)
            accs.append(_accelerations(t, frame_dt) if accel else np.zeros_like(e))
            states.append(state)
            holds.append(np.where(moved, same, -1))
        e, b, hold_code = np.concatenate(errs), np.concatenate(states), np.concatenate(holds)
        # frames whose truth did not move repeat the report (the same render): neither a hold nor a sample
        ok = np.all(np.isfinite(e), axis=1) & (hold_code >= 0)
        held = hold_code == 1
        frames = np.array([int(((b == k) & ok).sum()) for k in range(ns)])
        first = np.concatenate([np.arange(len(x)) == 0 for x in errs])
        pooled = _fit_state(e, held, ok, first) if ok.any() else None
        fits = []
        core = np.zeros(len(e), bool)
        for k in range(ns):
            sel = (b == k) & ok
            if frames[k] >= MIN_STATE_FRAMES:
                fits.append(_fit_state(e, held, sel, first, seed=k))
                core |= fits[-1][-1]
            elif pooled is not None:
                fits.append(pooled)  # too few frames for a state of its own
            else:
                fits.append((0.0, 0.0, 0.0, (0.0, 0.0), (0.0, 0.0), 0.0, np.zeros((0, 3)), np.zeros(0, int), 0.0,
                             np.zeros(len(e), bool)))  # no frame at all
        if not core.any() and pooled is not None:
            core = pooled[-1]
        p_hold, p_out, p_stay, sd_xy, bias, sd_h, pools, starts, p_run, insides = (list(x) for x in zip(*fits))
        bias = np.array(bias, float)
        centred = e.copy()
        centred[:, :2] -= bias[b]
        gain = None
        if accel:  # the core's part in proportion to the truth's acceleration, then the core's spread without it
            acc = np.concatenate(accs)
            use = core & np.all(np.isfinite(acc), axis=1)
            den = (acc[use] ** 2).sum(axis=0)
            gain = np.where(den > 0, (acc[use] * centred[use]).sum(axis=0) / np.where(den > 0, den, 1.0), 0.0)
            centred = centred - np.where(np.isfinite(acc), acc, 0.0) * gain
            for k in range(ns):
                inside = insides[k]  # its own fit's core (within the state), not the pooled one
                if frames[k] >= MIN_STATE_FRAMES and inside.sum() > 1:
                    sd_xy[k] = (np.std(centred[inside, 0]), np.std(centred[inside, 1]))
                    sd_h[k] = float(np.std(centred[inside, 2]))
        roles[role] = RoleErrors(frames, np.array(p_hold, float), np.array(p_out, float), np.array(sd_xy, float),
                                 np.array(sd_h, float), _lag1(centred[:, :2], core), _lag1(centred[:, 2:], core),
                                 pools, bias, np.array(p_stay, float), starts, np.array(p_run, float), gain)
    prov = dict(provenance or {})
    prov.update({"episodes": len(episodes), "frames": int(sum(len(s["lure"][0]) for s in series)),
                 "latency_median_error_m_by_lag": [float(m) for m in med]})
    return ErrorModel(lag, roles, dict(validated), prov, off_magnet_m=off_magnet_m, frame_dt=frame_dt)


def settings_of(perception: dict, arena: str, physics: dict, pairs: int, fish: int,
                control_rate_hz: float) -> dict[str, Any]:
    """The settings an error model must have been fitted and validated on, as :meth:`ErrorModel.check` compares
    them: the ``[perception]`` table, the arena, the ``[physics]`` overrides, the agents and the camera rate."""
    # how the cameras are rasterised does not change their images (tests/perception/test_cropped.py)
    out = {f"perception.{k}": v for k, v in sorted(perception.items()) if k != "render"}
    out.update({"twin.arena": str(arena or ""), "physics": json.dumps(dict(physics), sort_keys=True, default=str),
                "pairs": int(pairs), "fish": int(fish), "control_rate_hz": float(control_rate_hz)})
    return out


# --------------------------------------------------------------------------- fit and validation from episode folders


def _episodes(folder) -> list:
    from lurebot_sim.trajectories import read_folder

    folder = Path(folder)
    eps = read_folder(folder / "episodes") if (folder / "episodes").is_dir() else read_folder(folder)
    if not eps:
        raise ValueError(f"no episode files in {folder}")
    return eps


def _settings_of_episode(ep) -> dict[str, Any]:
    """The settings an episode ran with, from its record (``config``: the experiment's tables)."""
    cfg = ep.metadata.get("config", {}).get("tables", {})
    agents = ep.metadata.get("agents", {"pairs": 1, "fish": 1})
    arena = ep.metadata.get("arena") or ((cfg.get("twin") or {}).get("arena", "") if isinstance(cfg.get("twin"), dict)
                                         else "")
    return settings_of(cfg.get("perception", {}), arena, ep.metadata.get("physics_overrides", {}),
                       agents.get("pairs", 1), agents.get("fish", 1), ep.metadata.get("control_rate_hz", 30.0))


def fit_folder(folder, out=None, command: str = "", off_magnet: bool = True) -> ErrorModel:
    """Fit on the DLI-BP-tracked episodes of ``folder`` (a ``lurebot-sim run`` output), all of one setting;
    ``off_magnet``: the lure off its magnet a state of its own, beyond the episodes' capture radius
    (``metadata["capture_radius_m"]``)."""
    eps = _episodes(folder)
    settings = [_settings_of_episode(ep) for ep in eps]
    if any(s != settings[0] for s in settings[1:]):
        raise ValueError(f"fit_error_model: the episodes of {folder} ran with different settings")
    for ep in eps:  # before the capture radius, whose absence a folder of untracked episodes would explain less well
        _require_tracked(ep)
    off_magnet_m = None
    if off_magnet:
        radii = {ep.metadata.get("capture_radius_m") for ep in eps}
        if None in radii or len(radii) != 1:
            raise ValueError(f"fit_error_model: the episodes of {folder} do not record one capture radius "
                             f"(capture_radius_m: {sorted(radii, key=str)}); fit with --distance-bins-only")
        off_magnet_m = float(radii.pop())
    prov = {"fit_command": command, "fit_episodes": sorted(str(ep.metadata.get("seed")) for ep in eps),
            "fit_condition": sorted({str(ep.metadata.get("condition")) for ep in eps})}
    model = fit_error_model(eps, settings[0], prov, off_magnet_m=off_magnet_m)
    if out is not None:
        model.save(out)
    return model


def validate_folders(model_path, tracked_folder, modelled_folder, n_boot: int = 100, n_perm: int = 200,
                     command: str = "") -> dict[str, Any]:
    """The Hellinger distance, per observable, between DLI-BP-tracked and DLI-BP-modelled episodes, with its
    p95 floor (:func:`lurebot_sim.analysis.compare`); written into the model's file as its ``validation``."""
    from lurebot_sim import analysis

    model = ErrorModel.load(model_path)
    a, b = _episodes(tracked_folder), _episodes(modelled_folder)
    for ep in b:
        model.check(_settings_of_episode(ep))
    c = analysis.compare(a, b, n_boot=n_boot, n_perm=n_perm, seed=0, label_a="tracked", label_b="modelled")
    per = {k: {"H": float(c.h[k]), "se": float(c.se[k]), "floor_p95": float(c.floor_p95(k)),
               "within_floor": bool(c.h[k] <= c.floor_p95(k))} for k in c.keys}
    out = {"command": command, "H_mean": float(c.mean), "H_mean_se": float(c.mean_se),
           "floor_p95_mean": float(c.floor_p95()), "within_floor": bool(c.mean <= c.floor_p95()),
           "per_observable": per, "episodes": [len(a), len(b)], "seconds": [float(x) for x in c.durations]}
    model.validation = out
    model.save(model_path)
    return out


def main(argv=None) -> int:
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m lurebot_sim.perception.error_model",
                                 description="fit or validate the perception error model")
    sub = ap.add_subparsers(dest="verb", required=True)
    f = sub.add_parser("fit", help="fit on a folder of DLI-BP-tracked episodes (a `lurebot-sim run` output)")
    f.add_argument("episodes")
    f.add_argument("--out", default=str(DEFAULT_PATH))
    f.add_argument("--distance-bins-only", action="store_true",
                   help="no state of its own for the lure off its magnet (the models fitted before it)")
    v = sub.add_parser("validate", help="H(tracked, modelled) per observable with its floor, into the model file")
    v.add_argument("tracked")
    v.add_argument("modelled")
    v.add_argument("--model", default=str(DEFAULT_PATH))
    v.add_argument("--n-boot", type=int, default=100)
    args = ap.parse_args(argv)
    try:
        return _main(args, argv)
    except (ValueError, OSError) as exc:  # a wrong folder or file: said in one line, nothing written
        print(f"error: {exc}", file=sys.stderr)
        return 2


def _main(args, argv) -> int:
    import shlex
    import sys

    command = "python -m lurebot_sim.perception.error_model " + " ".join(shlex.quote(a) for a in (argv or sys.argv[1:]))
    if args.verb == "fit":
        model = fit_folder(args.episodes, args.out, command, off_magnet=not args.distance_bins_only)
        print(json.dumps({"latency_frames": model.latency_frames, "off_magnet_m": model.off_magnet_m, **{
            f"{r}_accel_gain": None if e.accel_gain is None else np.round(e.accel_gain, 7).tolist()
            for r, e in model.roles.items()}, **{
            r: {"p_hold": e.p_hold.round(4).tolist(), "p_outlier": e.p_outlier.round(4).tolist(),
                "sd_xy_mm": (1e3 * e.sd_xy).round(3).tolist(), "bias_xy_mm": (1e3 * e.bias_xy).round(3).tolist(),
                "p_stay": e.p_stay.round(4).tolist(), "sd_heading": e.sd_heading.round(4).tolist(), "rho": [round(e.rho_xy, 3), round(e.rho_heading, 3)],
                "frames": e.frames.tolist()}
            for r, e in model.roles.items()}}, indent=1))
    else:
        out = validate_folders(args.model, args.tracked, args.modelled, n_boot=args.n_boot, command=command)
        print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
