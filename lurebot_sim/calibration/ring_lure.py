"""The 2019 ring-corridor rig fitted to the real lure: ``lurebot-sim calibrate-twin --rig plos2019 --target PATH``.

The target is the lure's own motion in the shared 2019 trials (``../shared/data/groups``:
the robot's track found from its dynamics, :func:`lurebot_sim.trajectories.identify.identify_robot`).
Four observables of the lure alone, each as a distribution (docs/twin_calibration.md, "The 2019 rig"):

- ``V``: speed, m/s;
- ``r_w``: distance to the nearest wall of the corridor, m;
- ``turn``: turning rate of the heading, rad/s;
- ``omega``: angular velocity about the corridor's centre, rad/s (its sign is the direction round the ring,
  so its distribution holds the direction reversals); the reversals per minute are reported beside it.

Both the recordings and the twin's episodes are seen the same way: positions averaged over
:data:`SMOOTH` seconds and sampled every :data:`STEP` seconds. Distances are Hellinger
distances of pooled histograms; the floor of each is the distance between two halves of the
real trials (split by trials, every split of the fitting and held-out halves).
"""

from __future__ import annotations

import itertools
import json
import math
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from lurebot_sim.analysis.compare import hellinger

#: Seconds over which positions are averaged, and the step of the series (3 frames at 15 frames/s).
SMOOTH = 0.2
STEP = 0.2
#: The observables, their bins (SI) and display scale.
BINS = {
    "V": np.linspace(0.0, 0.20, 41),
    "r_w": np.linspace(0.0, 0.05, 26),
    "turn": np.linspace(-3.0, 3.0, 41),
    "omega": np.linspace(-1.2, 1.2, 49),
}
KEYS = tuple(BINS)
#: |omega| below which the lure counts as stopped (reversals are counted between moving samples), rad/s.
STILL = 0.05
#: Seconds the lure must go round the ring (|omega| above STILL) for its series to start (lure_series).
START_RUN = 2.0
#: How far above its floor a held-out distance may be and still meet the criterion.
TOLERANCE = 0.05
#: The trials' folder of each behaviour in ``../shared/data/groups``.
FOLDERS = {"despotic": "Despotic_model", "follower": "Follower_model", "feedback_initiative": "Feedback-Initiative_model"}
#: The recordings' frame rate (the authors' code: 15 frames/s; lurebot_sim.trajectories.groups.FPS_2019).
FRAME_RATE = 15.0


def tracking_sigma(series_positions: Sequence[np.ndarray]) -> float:
    """The tracker's position noise per axis, m, measured on recorded lure tracks (T, 2) at the frame rate: the
    robust SD (1.4826 MAD) of the second difference over sqrt(6), what white noise on a smooth path gives. It
    holds the lure's own jerk as well, so it bounds the noise from above."""
    d2 = np.concatenate([p[2:] - 2 * p[1:-1] + p[:-2] for p in series_positions])
    d2 = d2[np.all(np.isfinite(d2), axis=1)]
    if len(d2) < 10:
        raise ValueError("measuring the tracking noise needs at least 10 complete second differences")
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0) * 1.4826
    return float(mad.mean() / math.sqrt(6.0))


#: Frames of the Savitzky-Golay path (order 2) that :class:`RecordedNoise` takes a recorded track's residuals
#: about (about 2 s at 15 frames/s), and the frames of each block it hands on (10 s).
NOISE_WINDOW = 31
NOISE_BLOCK = 150
#: Speed (m/s) of the smooth path below which a recorded residual is not used, and a simulated path's heading is
#: carried on from its last moving sample.
NOISE_MOVING = 0.02


def _path_frame(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A track's smooth path (T, 2), its heading (T,) and whether it moves (T,), from a Savitzky-Golay fit of
    :data:`NOISE_WINDOW` frames (the track's step taken as 1/:data:`FRAME_RATE`)."""
    from scipy.signal import savgol_filter

    w = min(NOISE_WINDOW, len(p) - (1 - len(p) % 2))
    smooth = savgol_filter(p, w, 2, axis=0)
    v = savgol_filter(p, w, 2, deriv=1, axis=0) * FRAME_RATE
    return smooth, np.arctan2(v[:, 1], v[:, 0]), np.hypot(v[:, 0], v[:, 1]) > NOISE_MOVING


class RecordedNoise:
    """The position noise of recorded lure tracks, handed on to simulated ones: what the camera, the tracker and the
    lure's own jitter add to a smooth path, as the recordings hold it.

    Built from recorded tracks at :data:`FRAME_RATE` (:meth:`from_tracks`): the residuals of each complete run of
    frames about its smooth path (:data:`NOISE_WINDOW` frames), in the path's frame (along it and across it, where
    the path moves), cut into blocks of :data:`NOISE_BLOCK` consecutive frames. A simulated track gets consecutive
    blocks drawn at random (each with a random sign), turned into its own path's frame: the recorded noise's size,
    its heavy tails, its correlation over frames and its difference along and across the path are all kept. In the
    shared Despotic trials (real data, trials 1-4) it is 1.77 mm along the path and 0.75 mm across it (SD), with tails
    a Gaussian of the second difference's robust SD (:func:`tracking_sigma`, 0.97 mm) does not have: the 95th
    percentile of the second difference's size is 7.3 mm, the Gaussian's 4.6 mm (docs/twin_calibration.md).
    """

    def __init__(self, blocks: Sequence[np.ndarray]):
        blocks = [np.asarray(b, float) for b in blocks]
        if not blocks or any(b.ndim != 2 or b.shape[1] != 2 or not np.all(np.isfinite(b)) for b in blocks):
            raise ValueError("recorded noise needs at least one finite block of (along, across) residuals (n, 2)")
        self.blocks = blocks
        allr = np.concatenate(blocks)
        #: SD of the residuals along and across the path, m.
        self.sd = (float(allr[:, 0].std()), float(allr[:, 1].std()))

    @classmethod
    def from_tracks(cls, tracks: Sequence[np.ndarray]) -> "RecordedNoise":
        """From recorded tracks (T, 2) m at :data:`FRAME_RATE`, NaN where not found (those frames are skipped)."""
        from lurebot_sim.trajectories.preprocess import _runs

        blocks = []
        for p in tracks:
            p = np.asarray(p, float)
            for a, b in _runs(np.all(np.isfinite(p), axis=1)):
                if b - a < NOISE_WINDOW + NOISE_BLOCK:
                    continue
                q = p[a:b]
                smooth, heading, moving = _path_frame(q)
                r = q - smooth
                c, s = np.cos(heading), np.sin(heading)
                frame = np.stack([r[:, 0] * c + r[:, 1] * s, -r[:, 0] * s + r[:, 1] * c], axis=1)
                half = NOISE_WINDOW // 2
                for i in range(half, len(q) - half - NOISE_BLOCK + 1, NOISE_BLOCK):
                    if moving[i:i + NOISE_BLOCK].all():
                        blocks.append(frame[i:i + NOISE_BLOCK])
        if not blocks:
            raise ValueError(f"no run of {NOISE_WINDOW + NOISE_BLOCK} complete moving frames in the tracks to "
                             "measure the noise on")
        return cls(blocks)

    def __call__(self, p: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The track ``p`` (T, 2) m at :data:`FRAME_RATE` with recorded noise added (turned into its path's frame)."""
        n = len(p)
        if n == 0:
            return p.copy()
        parts, m = [], 0
        while m < n:
            b = self.blocks[int(rng.integers(len(self.blocks)))]
            parts.append(b if rng.random() < 0.5 else -b)
            m += len(b)
        noise = np.concatenate(parts)[:n]
        if n >= 5:
            _, heading, moving = _path_frame(p)
            last = np.maximum.accumulate(np.where(moving, np.arange(n), -1))
            heading = np.where(last >= 0, heading[np.maximum(last, 0)], heading)
        else:
            heading = np.zeros(n)
        c, s = np.cos(heading), np.sin(heading)
        return p + np.stack([noise[:, 0] * c - noise[:, 1] * s, noise[:, 0] * s + noise[:, 1] * c], axis=1)

    def describe(self) -> str:
        return (f"recorded ({len(self.blocks)} blocks of {NOISE_BLOCK} frames; SD {self.sd[0] * 1000:.2f} mm along "
                f"the path, {self.sd[1] * 1000:.2f} mm across)")


def tracking_noise(root, fit_trials: Sequence[int], despotic: Sequence[dict] | None = None) -> RecordedNoise:
    """The twin's observation noise: :class:`RecordedNoise` of the real Despotic lure in ``fit_trials`` (its steady
    path is where the noise and the path are told apart best; the same noise serves every behaviour). ``despotic``:
    those trials' series when already read (:func:`real_lure`)."""
    if despotic is None:
        despotic = real_lure(Path(root) / FOLDERS["despotic"], tuple(fit_trials))
    return RecordedNoise.from_tracks([s["positions"] for s in despotic])


def describe_noise(noise) -> str:
    """What :func:`observed` adds: a :class:`RecordedNoise`'s description, or the Gaussian's SD."""
    if isinstance(noise, RecordedNoise):
        return noise.describe()
    return f"Gaussian {noise * 1000:.3f} mm per axis" if noise > 0 else "none"


def observed(positions: np.ndarray, dt: float, noise, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """A simulated track (T, 2) as the camera saw the real one: sampled at :data:`FRAME_RATE` (the nearest step)
    with ``noise``: a :class:`RecordedNoise`, or a number, Gaussian noise of that SD (m per axis; 0: none);
    returns (positions, their step)."""
    every = max(1, int(round(1.0 / (FRAME_RATE * dt))))
    p = np.asarray(positions, float)[::every]
    if isinstance(noise, RecordedNoise):
        p = noise(p, rng)
    elif noise > 0:
        p = p + rng.normal(0.0, noise, p.shape)
    return p, every * dt


def resampled(p: np.ndarray, dt: float) -> tuple[np.ndarray, float, int]:
    """Positions ``p`` (T, 2) sampled every ``dt`` s, averaged over :data:`SMOOTH` seconds and taken every
    :data:`STEP` seconds, as every series of the lure sees them: ``(q, its step in s, the samples averaged)``."""
    k = max(1, int(round(SMOOTH / dt)))
    every = max(1, int(round(STEP / dt)))
    return _smooth(p, k)[::every], every * dt, k


def angular_velocity(p: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Angular velocity about the ring's centre (rad/s) at positions ``p`` (T, 2) moving at ``v`` (T, 2); NaN at the
    centre."""
    r = np.hypot(p[:, 0], p[:, 1])
    return (p[:, 0] * v[:, 1] - p[:, 1] * v[:, 0]) / np.where(r > 0, r * r, np.nan)


def _smooth(p: np.ndarray, k: int) -> np.ndarray:
    if k <= 1:
        return p
    kernel = np.ones(k) / k
    out = np.full_like(p, np.nan)
    for d in range(p.shape[1]):
        out[:, d] = np.convolve(p[:, d], kernel, mode="same")
    out[: k // 2], out[len(p) - k // 2:] = np.nan, np.nan
    return out


def lure_series(positions: np.ndarray, dt: float, walls) -> dict[str, np.ndarray]:
    """The lure's observables from its positions (T, 2) m sampled every ``dt`` s, in ``walls``.

    NaN positions stay NaN (and every sample next to them), and so does every sample before the lure first
    goes round the ring for :data:`START_RUN` seconds. Returns ``V``, ``r_w``, ``turn``, ``omega`` and
    ``reversals`` (the count of sign changes of omega between moving samples) and ``minutes`` (time covered).
    """
    p = np.asarray(positions, float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"positions must be (T, 2) metres; got shape {p.shape}")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds; got {dt!r}")
    q, h, _ = resampled(p, dt)
    v = (q[2:] - q[:-2]) / (2 * h)
    speed = np.hypot(v[:, 0], v[:, 1])
    mid = q[1:-1]
    heading = np.arctan2(v[:, 1], v[:, 0])
    turn = np.full(len(speed), np.nan)
    dh = np.angle(np.exp(1j * (heading[2:] - heading[:-2])))
    moving = (speed[2:] > 0.01) & (speed[:-2] > 0.01)
    turn[1:-1] = np.where(moving, dh / (2 * h), np.nan)
    omega = angular_velocity(mid, v)
    r_w = walls.distance(mid)
    # The series starts when the lure first goes round the ring for START_RUN seconds: the real robot waits
    # still at the start of every trial (26-60 s in the shared Despotic trials) before its behaviour begins.
    first = first_run(omega, h)
    for x in (speed, turn, omega, r_w):
        x[:first] = np.nan
    s = np.sign(omega[np.isfinite(omega) & (np.abs(omega) > STILL)])
    reversals = int(np.sum(s[1:] != s[:-1])) if s.size > 1 else 0
    return {"V": speed, "r_w": r_w, "turn": turn, "omega": omega, "reversals": reversals,
            "minutes": float(np.isfinite(omega).sum() * h / 60.0)}


def first_run(omega: np.ndarray, h: float) -> int:
    """The first sample of the lure's first :data:`START_RUN` seconds going round the ring (``omega`` its angular
    velocity every ``h`` s; ``len(omega)`` when it never does)."""
    run = max(1, int(round(START_RUN / h)))
    going = np.convolve((np.abs(omega) > STILL).astype(float), np.ones(run), mode="valid") >= run
    return int(np.argmax(going)) if going.any() else len(omega)


def histograms(series: Sequence[dict], bins: dict | None = None) -> dict[str, np.ndarray]:
    """Pooled histograms of several episodes' series (counts; values outside the bins in the end bins), over
    ``bins`` (default :data:`BINS`)."""
    out = {}
    for key, edges in (BINS if bins is None else bins).items():
        vals = np.concatenate([s[key][np.isfinite(s[key])] for s in series]) if series else np.zeros(0)
        vals = np.clip(vals, edges[0], edges[-1] - 1e-12)
        out[key] = np.histogram(vals, bins=edges)[0].astype(float)
    return out


def distances(a: Sequence[dict], b: Sequence[dict]) -> dict[str, float]:
    """Hellinger distance per observable between the pooled series ``a`` and ``b``."""
    ha, hb = histograms(a), histograms(b)
    return {k: float(hellinger(ha[k], hb[k])) for k in KEYS}


def summary(series: Sequence[dict]) -> dict[str, float]:
    """Means (V, r_w, |turn|, |omega|) and reversals per minute of pooled series."""
    def pooled(k):
        return np.concatenate([s[k][np.isfinite(s[k])] for s in series])

    minutes = sum(s["minutes"] for s in series)
    return {"V": float(pooled("V").mean()), "r_w": float(pooled("r_w").mean()),
            "turn_abs": float(np.abs(pooled("turn")).mean()), "omega_abs": float(np.abs(pooled("omega")).mean()),
            "omega_abs_median": float(np.median(np.abs(pooled("omega")))),
            "stopped_fraction": float(np.mean(np.abs(pooled("omega")) < STILL)),
            "reversals_per_min": float(sum(s["reversals"] for s in series) / minutes) if minutes else math.nan}


def split_floor(series: Sequence[dict], size: int | None = None) -> dict[str, float]:
    """Real vs real: the mean distance per observable between two disjoint sets of ``size`` trials (default half
    the trials), over every such split (split by trials, never within one)."""
    n = len(series)
    size = size or n // 2
    if n < 2 or not 1 <= size <= n // 2:
        raise ValueError(f"a split floor needs two disjoint sets of {size} of {n} trials")
    acc = {k: [] for k in KEYS}
    idx = range(n)
    for a in itertools.combinations(idx, size):
        rest = [i for i in idx if i not in a]
        for b in itertools.combinations(rest, size):
            if a > b:
                continue
            d = distances([series[i] for i in a], [series[i] for i in b])
            for k in KEYS:
                acc[k].append(d[k])
    return {k: float(np.mean(v)) for k, v in acc.items()}


def position_line(position: dict) -> str:
    """One line of :func:`split_position`'s result, as the fit and the scans print it."""
    return ("real fit trials vs held-out trials: H " + " ".join(f"{k} {position['H'][k]:.3f}" for k in KEYS) +
            f" (mean {position['mean']:.3f}: {position['rank']:.0%} of the {position['splits']} splits of these trials "
            f"are no further apart)")


def split_position(fit: Sequence[dict], hold: Sequence[dict]) -> dict[str, Any]:
    """Real vs real for one split: the distance per observable between the ``fit`` and the ``hold`` trials
    themselves (``H``, with their mean over the observables, ``mean``), and where that split lies among every split
    of the same trials into two sets of those sizes: ``rank``, the share of them whose mean is at most this one's
    (1.0: the most distant split), over ``splits`` splits. A model fitted on ``fit`` is scored on ``hold``; where
    the two differ by more than trials usually do (a rank near 1), the held-out score is to be read beside ``H``:
    the fit trials themselves are that far from the held-out ones."""
    pooled, a = list(fit) + list(hold), len(fit)
    if a < 1 or len(hold) < 1:
        raise ValueError(f"a split needs trials on both sides; got {a} and {len(hold)}")
    h = distances(fit, hold)
    mine = float(np.mean([h[k] for k in KEYS]))
    means = []
    for idx in itertools.combinations(range(len(pooled)), a):
        rest = [i for i in range(len(pooled)) if i not in idx]
        d = distances([pooled[i] for i in idx], [pooled[i] for i in rest])
        means.append(float(np.mean([d[k] for k in KEYS])))
    means = np.array(means)
    return {"H": h, "mean": mine, "rank": float(np.mean(means <= mine + 1e-12)), "splits": int(means.size)}


# --------------------------------------------------------------------------- the real lure


def real_lure(folder, trials: Sequence[int] | None = None) -> list[dict]:
    """The lure series of the trials of a condition folder (``groups/Despotic_model``), in trial order; ``trials``:
    their 1-based numbers (default all)."""
    from lurebot_sim.trajectories.groups import read_trials

    out = []
    for tr in read_trials(folder, robot=True):
        p = tr.positions[:, tr.agents.index("lure0")]
        number = int(str(tr.metadata["trial"]).split("_")[0])
        if trials is not None and number not in trials:
            continue
        s = lure_series(p, tr.dt, tr.walls)
        s["trial"] = tr.metadata["trial"]
        s["positions"] = p
        s["dt"] = tr.dt
        out.append(s)
    if not out:
        raise ValueError(f"{folder}: no trial among {list(trials) if trials else 'all'}")
    return out


def _correlation_time(x: np.ndarray, step: float) -> float:
    """Lag (s) where the autocorrelation of the series ``x`` (NaN = missing, left out of every lag's
    products) first falls below 1/e; NaN when it never does within the series."""
    m = np.isfinite(x)
    if m.sum() < 10:
        return math.nan
    z = np.where(m, x - np.nanmean(x), 0.0)
    n = len(z)
    f, g = np.fft.rfft(z, 2 * n), np.fft.rfft(m.astype(float), 2 * n)
    acov = np.fft.irfft(f * np.conj(f))[:n] / np.maximum(np.fft.irfft(g * np.conj(g))[:n], 1.0)
    below = np.flatnonzero(acov / acov[0] < math.exp(-1.0))
    return float(below[0] * step) if below.size else math.nan


def path_wander(series: Sequence[dict], sigma: float = 0.0) -> dict[str, Any]:
    """The real lure's path as the ring behaviours' goal circle describes it, measured on lure series
    (:func:`real_lure`) and seen as :func:`lure_series` sees positions (averaged over :data:`SMOOTH`,
    every :data:`STEP`):

    - ``centre_x``, ``centre_y`` (m): the centre of the least-squares circle through the lure's positions,
      in the corridor's frame (the mean over trials);
    - ``radius`` (m): that circle's radius (median over trials);
    - ``radius_sd`` (m), ``radius_tau`` (s): the robust SD (:func:`~lurebot_sim.perception.realism.robust_sd`: 1.4826 × MAD)
      of the distance to that
      centre, less the tracking noise ``sigma`` (m per axis, averaged as the positions are), and its
      correlation time;
    - ``speed_sd`` (rad/s), ``speed_tau`` (s): the robust SD of the angular velocity about that centre
      within a trial, and its correlation time (medians over trials). The robust SD holds the steady
      pace's spread; the stops and slow stretches are not in it.

    ``trials`` holds each trial's values."""
    from lurebot_sim.perception.realism import robust_sd
    from lurebot_sim.trajectories.arena import fit_circle

    rows = []
    for s in series:
        p = np.asarray(s["positions"], float)
        (cx, cy), radius, _ = fit_circle(p)
        dt = float(s.get("dt", 1.0 / FRAME_RATE))
        q, h, k = resampled(p, dt)
        q = q - (cx, cy)
        r = np.hypot(q[:, 0], q[:, 1])
        v = (q[2:] - q[:-2]) / (2 * h)
        mid = q[1:-1]
        omega = angular_velocity(mid, v)
        noise = sigma ** 2 / k
        rows.append({"trial": s.get("trial"), "centre_x": cx, "centre_y": cy, "radius": radius,
                     "radius_sd": math.sqrt(max(0.0, robust_sd(r) ** 2 - noise)),
                     "radius_tau": _correlation_time(r, h), "speed_sd": robust_sd(omega),
                     "speed_tau": _correlation_time(omega, h)})
    if not rows:
        raise ValueError("path_wander needs at least one lure series")
    out: dict[str, Any] = {k: float(np.nanmedian([row[k] for row in rows]))
                           for k in ("radius", "radius_sd", "radius_tau", "speed_sd", "speed_tau")}
    out["centre_x"] = float(np.mean([row["centre_x"] for row in rows]))
    out["centre_y"] = float(np.mean([row["centre_y"] for row in rows]))
    out["trials"] = rows
    return out


#: Seconds a moving run must last to count as a burst (lure_motion), and a stop to count (1 s: 5 samples).
BURST = 2.0
STOP = 1.0


def _runs(omega: np.ndarray) -> list[tuple[int, int, int]]:
    """The runs of an angular-velocity series: (state, first, end) with state 0 (|omega| < STILL), +1 or -1
    (moving that way round); a NaN sample ends a run. Grouped by state, each group in time order."""
    from lurebot_sim.trajectories.preprocess import _runs as true_runs

    ok = np.isfinite(omega)
    state = np.where(np.abs(omega) < STILL, 0, np.sign(np.where(ok, omega, 0.0)))
    return [(s, i, j) for s in (0, 1, -1) for i, j in true_runs(ok & (state == s))]


def lure_motion(series: Sequence[dict]) -> dict[str, float]:
    """How a lure moves round the ring, from lure series (:func:`lure_series`, real or twin), pooled:

    - ``stopped_fraction``: the share of samples with |omega| < :data:`STILL`; ``stops_per_min``: the stops of
      :data:`STOP` s or more a minute, ``stop_median_s`` their median length;
    - ``reversals_per_min``: as :func:`summary`;
    - ``omega_p10``, ``omega_p50``, ``omega_p90``: percentiles of |omega| over the moving samples, rad/s;
    - ``bursts_per_min``: moving runs in one direction of :data:`BURST` s or more a minute, ``burst_median_s``
      their median length, and ``burst_speed_p10``, ``_p50``, ``_p90``: the percentiles over bursts of each
      burst's median |omega| (a steady pace gives one value; a speed drawn per burst, a spread);
    - ``turn_abs``: the mean |turn|, rad/s."""
    if not series:
        raise ValueError("lure_motion needs at least one lure series")
    minutes = sum(s["minutes"] for s in series)
    if minutes <= 0:
        raise ValueError("lure_motion: the series cover no time (the lure never went round the ring)")
    h = STEP
    stops, bursts, speeds = [], [], []
    for s in series:
        w = np.asarray(s["omega"], float)
        for state, i, j in _runs(w):
            d = (j - i) * h
            if state == 0 and d >= STOP - 1e-9:
                stops.append(d)
            elif state != 0 and d >= BURST - 1e-9:
                bursts.append(d)
                speeds.append(float(np.median(np.abs(w[i:j]))))
    w = np.abs(np.concatenate([s["omega"][np.isfinite(s["omega"])] for s in series]))
    moving = w[w >= STILL]
    turn = np.concatenate([s["turn"][np.isfinite(s["turn"])] for s in series])

    def pct(x, q):
        return float(np.percentile(x, q)) if len(x) else math.nan

    return {"stopped_fraction": float(np.mean(w < STILL)) if w.size else math.nan,
            "stops_per_min": len(stops) / minutes, "stop_median_s": pct(stops, 50),
            "reversals_per_min": float(sum(s["reversals"] for s in series) / minutes),
            "omega_p10": pct(moving, 10), "omega_p50": pct(moving, 50), "omega_p90": pct(moving, 90),
            "bursts_per_min": len(bursts) / minutes, "burst_median_s": pct(bursts, 50),
            "burst_speed_p10": pct(speeds, 10), "burst_speed_p50": pct(speeds, 50), "burst_speed_p90": pct(speeds, 90),
            "turn_abs": float(np.abs(turn).mean()) if turn.size else math.nan}


def twin_lure(episodes, sigma=0.0, seed: int = 0) -> list[dict]:
    """The lure series of twin episodes (role ``lure``), each seen through :func:`observed` (noise ``sigma``: a
    :class:`RecordedNoise` or a Gaussian SD, m)."""
    out = []
    for i, ep in enumerate(episodes):
        if isinstance(ep, BaseException):
            raise ep
        p, dt = observed(ep.positions[:, ep.agents.index("lure")], ep.dt, sigma, np.random.default_rng([seed, i]))
        out.append(lure_series(p, dt, ep.walls))
    return out


# --------------------------------------------------------------------------- the command


def configure(parser) -> None:
    """``calibrate-twin``'s flags (:func:`lurebot_sim.calibration.twin.configure`, ``--rig`` among them)."""
    from lurebot_sim.calibration.twin import configure as configure_twin

    configure_twin(parser)


def run(args) -> int:
    """``calibrate-twin``: the 2019 ring rig's fit with ``--rig plos2019``, else the LureBot's
    (:func:`lurebot_sim.calibration.twin.run`)."""
    from lurebot_sim import cliflags
    from lurebot_sim.calibration import twin

    # what both rigs take, checked before either starts
    if args.write_preset is not None:
        twin.preset_path(args.write_preset)
    cliflags.check_simulated(f"--episodes {args.episodes} x --duration {args.duration:g}", args.episodes * args.duration)
    if getattr(args, "rig", "lurebot") != "plos2019":
        return twin.run(args)
    if args.target == ["paper"]:
        raise ValueError("--rig plos2019 needs --target the folder of the 2019 group trials (../shared/data/groups)")
    if set(args.fit_trials) & set(args.holdout_trials):
        raise ValueError(f"--fit-trials {args.fit_trials} and --holdout-trials {args.holdout_trials} overlap: "
                         "held-out means other trials")
    if args.holdout_seed is None or args.holdout_seed < 0 or args.holdout_seed == args.fit_seed:
        raise ValueError(f"--holdout-seed must be a seed other than --fit-seed ({args.fit_seed})")
    return fit(args)


# --------------------------------------------------------------------------- the twin


#: The physics unknowns of the 2019 rig (the names and ranges of :data:`lurebot_sim.calibration.twin.UNKNOWNS`):
#: the closed loop's link is not part of this fit (CATS2's is not the LureBot's, and nothing public says its delays).
PHYSICS = ("magnet_moment_robot", "magnet_gap", "lure_friction", "lure_blunt_drag", "lure_slender_drag",
           "robot_mass", "wheel_kv", "max_acceleration")


def unknowns():
    from lurebot_sim.calibration.twin import UNKNOWNS

    return tuple(u for u in UNKNOWNS if u.name in PHYSICS)


def experiment(behaviour: str, *, episodes: int, duration: float, seed: int, fish: int, values: dict | None = None,
               preset: str | None = None, folder=None):
    """The shipped experiment file of ``behaviour`` (``experiments/plos2019_<behaviour>.toml``, or in ``folder``)
    at these sizes, the fitted physics ``values`` over its twin preset's (``preset``: another preset than the
    file's). Its ``[lure]`` settings, fish and PID are the file's: the one place each behaviour's settings live."""
    from lurebot_sim._paths import experiments_dir
    from lurebot_sim.runner.config import validate
    from lurebot_sim.tables import read_toml

    if behaviour not in FOLDERS:
        raise ValueError(f"unknown behaviour {behaviour!r}; choose one of {tuple(FOLDERS)}")
    path = Path(folder if folder is not None else experiments_dir()) / f"plos2019_{behaviour}.toml"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: the shipped experiment file of the {behaviour} lure is missing")
    d = read_toml(path)
    kind = d.get("lure", {}).get("kind")
    if kind != behaviour:
        raise ValueError(f"{path}: [lure] kind = {kind!r}, not the file's behaviour {behaviour!r}")
    d["experiment"] = {**d.get("experiment", {}), "seed": int(seed)}
    d["condition"] = {**d.get("condition", {}), "episodes": int(episodes), "duration": float(duration),
                      "fish": int(fish)}
    if preset is not None:
        d["twin"] = {**d.get("twin", {}), "preset": preset}
    if values:
        d["physics"] = {**d.get("physics", {}), **{k: float(v) for k, v in values.items()}}
    return validate(d, source=f"{path} (calibrate-twin --rig plos2019)", default_name=path.stem)


def run_twin(exp, sigma=0.0) -> list[dict]:
    from lurebot_sim.runner.closed_loop import run_episodes
    from lurebot_sim.runner.seeds import episode_seed

    n = exp.condition.episodes
    eps = run_episodes(exp, list(range(n)), [episode_seed(exp.seed, i) for i in range(n)])
    return twin_lure(eps, sigma, exp.seed)


def score(twin: Sequence[dict], real: Sequence[dict], floor: dict[str, float]) -> dict[str, Any]:
    """The distances twin vs real per observable, their excess over the floor, and the objective
    ``Σ max(0, H − floor)² / TOLERANCE²`` (0 = every observable at or under its floor)."""
    h = distances(twin, real)
    excess = {k: h[k] - floor[k] for k in KEYS}
    obj = float(sum(max(0.0, e) ** 2 for e in excess.values()) / TOLERANCE ** 2)
    return {"H": h, "floor": dict(floor), "excess": excess, "objective": obj,
            "met": {k: bool(excess[k] <= TOLERANCE) for k in KEYS}, "twin": summary(twin)}


def fit(args) -> int:
    """The Despotic fit (physics alone), its held-out score, then the other behaviours under the fitted physics."""
    import optuna

    from lurebot_sim.calibration.study import open_study, run_trials
    from lurebot_sim.calibration.twin import identifiability

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    root = Path(args.target[0])
    t0 = time.perf_counter()
    fit_trials, hold_trials = tuple(args.fit_trials), tuple(args.holdout_trials)
    real_fit = real_lure(root / FOLDERS["despotic"], fit_trials)
    real_hold = real_lure(root / FOLDERS["despotic"], hold_trials)
    real_all = real_fit + real_hold
    floor = split_floor(real_all, size=min(len(real_fit), len(real_hold)))
    position = split_position(real_fit, real_hold)
    sigma = tracking_noise(root, fit_trials, real_fit) if args.tracking_noise is None else args.tracking_noise
    source = "the fit trials' lure" if args.tracking_noise is None else "--tracking-noise"
    print(f"noise of the twin's observation: {describe_noise(sigma)} ({source})", flush=True)
    print(f"real Despotic: fit trials {fit_trials}, held-out {hold_trials}; floor (real vs real, "
          f"{min(len(real_fit), len(real_hold))} vs as many trials): "
          + ", ".join(f"{k} {v:.3f}" for k, v in floor.items()), flush=True)
    print(position_line(position), flush=True)
    us = unknowns()
    settings = {"rig": "plos2019", "target": str(root), "fit_trials": list(fit_trials), "episodes": args.episodes,
                "duration": args.duration, "fit_seed": args.fit_seed, "fish": args.fish,
                "unknowns": [u.name for u in us],
                "tracking_noise": sigma.describe() if isinstance(sigma, RecordedNoise) else sigma}
    journal = out / "study_plos2019.journal"
    if getattr(args, "fresh", False) and journal.exists():
        journal.unlink()
    sampler = optuna.samplers.TPESampler(seed=args.sampler_seed, n_startup_trials=args.startup, multivariate=True)
    from lurebot_sim.calibration.twin import unknown_defaults

    defaults = {k: v for k, v in unknown_defaults().items() if k in PHYSICS}
    study = open_study(journal, "plos2019_despotic", settings, sampler,
                       first={k: float(min(max(v, u.lo), u.hi)) for u in us for k, v in defaults.items()
                              if k == u.name})

    def objective(trial):
        values = {u.name: u.suggest(trial) for u in us}
        exp = experiment("despotic", episodes=args.episodes, duration=args.duration, seed=args.fit_seed,
                         fish=args.fish, values=values)
        t = time.perf_counter()
        s = score(run_twin(exp, sigma), real_fit, floor)
        trial.set_user_attr("score", json.loads(json.dumps(s, default=float)))
        print(f"trial {trial.number}: objective {s['objective']:.2f}  H " +
              " ".join(f"{k} {s['H'][k]:.3f}" for k in KEYS) + f"  ({time.perf_counter() - t:.0f} s)", flush=True)
        return s["objective"]

    run_trials(study, objective, args.trials)
    from lurebot_sim.calibration.study import completed

    done = sorted(completed(study), key=lambda t: t.value)
    best = dict(done[0].params)
    before_vals = {u.name: study.trials[0].params[u.name] for u in us}
    report: dict[str, Any] = {"settings": settings, "floor": floor, "split": position, "trials": len(done),
                              "best_values": best,
                              "fit_score": done[0].user_attrs["score"], "real_fit": summary(real_fit),
                              "real_holdout": summary(real_hold), "identifiability": identifiability(study, args.top, us)}
    hold = {}
    for label, vals in (("before", before_vals), ("after", best)):
        exp = experiment("despotic", episodes=args.episodes, duration=args.duration, seed=args.holdout_seed,
                         fish=args.fish, values=vals)
        hold[label] = score(run_twin(exp, sigma), real_hold, floor)
        print(f"held-out Despotic {label}: objective {hold[label]['objective']:.2f}  H " +
              " ".join(f"{k} {hold[label]['H'][k]:.3f} (floor {floor[k]:.3f})" for k in KEYS), flush=True)
    report["holdout"] = hold
    others = {}
    for behaviour in ("follower", "feedback_initiative"):
        real = real_lure(root / FOLDERS[behaviour])
        fl = split_floor(real, size=len(real) // 2)
        exp = experiment(behaviour, episodes=args.episodes, duration=args.duration, seed=args.holdout_seed,
                         fish=5, values=best)
        others[behaviour] = {**score(run_twin(exp, sigma), real, fl), "real": summary(real)}
        o = others[behaviour]
        print(f"{behaviour} (physics of the Despotic fit, 5 virtual fish): H " +
              " ".join(f"{k} {o['H'][k]:.3f} (floor {fl[k]:.3f})" for k in KEYS), flush=True)
    report["other_behaviours"] = others
    report["wall_seconds"] = time.perf_counter() - t0
    (out / "calibration_plos2019.json").write_text(json.dumps(json.loads(json.dumps(report, default=float)),
                                                              indent=1, sort_keys=True))
    print(f"written: {out / 'calibration_plos2019.json'}")
    if args.write_preset:
        print(f"written: {write_preset(args.write_preset, report, args)}")
    return 0


def write_preset(name: str, report: dict, args) -> Path:
    """The fitted physics as the rig's preset (its ring arena, its provenance)."""
    from lurebot_sim import cliflags
    from lurebot_sim.calibration.fish_cli import dumps_toml
    from lurebot_sim.provenance import code_version

    ident = report["identifiability"]["parameters"]
    hold = report["holdout"]["after"]
    prov = {"command": cliflags.command("calibrate-twin"), "commit": code_version().get("commit") or "",
            "target": "the Despotic lure of the 2019 trials (Papaspyros et al. 2019, PLoS ONE 14:e0220559; data: "
                      "epfl-mobots/plos_one_experiments, commit bfbfa9816117c35ab968b27a824f806c35ed0c3b)",
            "fit_trials": list(args.fit_trials), "holdout_trials": list(args.holdout_trials),
            "fit_seed": args.fit_seed, "holdout_seed": args.holdout_seed, "episodes": args.episodes,
            "duration_s": args.duration, "trials": report["trials"],
            "fit_objective": report["fit_score"]["objective"], "holdout_objective": hold["objective"],
            "holdout_objective_before": report["holdout"]["before"]["objective"],
            "holdout_H": hold["H"], "floor_H": report["floor"],
            "tracking_noise": report["settings"]["tracking_noise"],
            "uncertainty": "SD and range of the fitted value over the best trials; spread as a fraction of the range; "
                           "importance: PED-ANOVA over the study"}
    prov["fitted"] = {n: {"value": float(report["best_values"][n]), **{k: ident[n][p] for k, p in (
        ("top_sd", "top_sd"), ("top_min", "top_min"), ("top_max", "top_max"),
        ("spread_of_range", "top_spread_of_range"), ("importance", "importance"), ("pinned", "pinned"))}}
        for n in report["best_values"]}
    doc = {"scene": {"arena": "ring_2019"}, "physics": {k: float(v) for k, v in report["best_values"].items()},
           "link": {}, "provenance": prov}
    text = dumps_toml(doc, comment=(
        f"Twin preset {name!r}: the 2019 ring-corridor rig (docs/facts.md, \"The 2019 ring-corridor rig\"), its\n"
        "physics fitted by `lurebot-sim calibrate-twin --rig plos2019` to the real Despotic lure's tracks\n"
        f"(docs/twin_calibration.md, \"The 2019 rig\"). Use it with [twin] preset = \"{name}\"."))
    from lurebot_sim.calibration.twin import preset_path

    path = preset_path(name)
    path.write_text(text)
    return path


# --------------------------------------------------------------------------- the fish's response


def fish_only(traj):
    """The fish of an episode (role ``fish``), its walls kept: the group the lure acts on, without the lure."""
    from lurebot_sim.trajectories import Trajectories

    idx = [i for i, a in enumerate(traj.agents) if traj.roles.get(a, "fish") == "fish"]
    if len(idx) < 2:
        raise ValueError(f"a group needs at least 2 fish; the episode has {len(idx)} ({traj.agents})")
    out = Trajectories(positions=traj.positions[:, idx], dt=traj.dt, agents=tuple(traj.agents[i] for i in idx),
                       roles={traj.agents[i]: "fish" for i in idx}, t0=traj.t0, metadata=dict(traj.metadata))
    return out.set_walls(traj.walls, "the episode's")


def real_groups(root, behaviour: str) -> list:
    """The 5 fish of every trial of ``behaviour`` (the lure left out; the robot's track found from its
    dynamics), preprocessed as groups are."""
    from lurebot_sim.trajectories.groups import preprocess_group, read_trials

    if behaviour not in FOLDERS:
        raise ValueError(f"unknown behaviour {behaviour!r}; choose one of {tuple(FOLDERS)}")
    return [preprocess_group(fish_only(tr))[0] for tr in read_trials(Path(root) / FOLDERS[behaviour], robot=True)]


def twin_groups(behaviour: str, like: Sequence, *, episodes: int, duration: float, seed: int,
                values: dict | None = None) -> list:
    """The 5 virtual fish of twin episodes with a ``behaviour`` lure, observed as the recordings ``like`` were."""
    from lurebot_sim.runner.closed_loop import run_episodes
    from lurebot_sim.runner.seeds import episode_seed
    from lurebot_sim.trajectories.observe import observe_like

    exp = experiment(behaviour, episodes=episodes, duration=duration, seed=seed, fish=5, values=values)
    eps = run_episodes(exp, list(range(episodes)), [episode_seed(exp.seed, i) for i in range(episodes)])
    for e in eps:
        if isinstance(e, BaseException):
            raise e
    return observe_like([fish_only(e) for e in eps], like)[0]


def group_response(root, behaviour: str, *, episodes: int, duration: float, seed: int, n_boot: int = 200,
                   n_perm: int = 200, values: dict | None = None):
    """The 5 fish's group observables with a ``behaviour`` lure, twin vs real (:func:`real_groups`,
    :func:`twin_groups`): a :class:`~lurebot_sim.analysis.compare.Comparison` with permutation floors."""
    from lurebot_sim.analysis.compare import compare

    real = real_groups(root, behaviour)
    twin = twin_groups(behaviour, real, episodes=episodes, duration=duration, seed=seed, values=values)
    return compare(real, twin, observables="group", n_boot=n_boot, n_perm=n_perm, seed=seed,
                   label_a=f"real {behaviour}", label_b=f"twin {behaviour}")


#: The sides of :func:`behaviour_matrix`'s rows.
MATRIX_SIDES = ("real", "twin", "twin vs real")


def behaviour_matrix(root, *, episodes: int, duration: float, seed: int, n_boot: int = 100, n_perm: int = 200,
                     values: dict | None = None, sides: Sequence[str] = MATRIX_SIDES) -> list[dict]:
    """Which behaviours the fish tell apart: for each pair of behaviours, the mean H of the fish's group
    observables between them, with its permutation floor and p-value, among the real trials (side ``real``)
    and among the twin's episodes (``twin``; its fish observed as the real ones were); and for each behaviour
    the twin's fish against the real ones (``twin vs real``, ``a`` = ``b``). One row each, with the
    per-observable H in ``h``. ``sides``: the rows' sides computed (default all; each row is the same whichever
    others are computed)."""
    from lurebot_sim.analysis.compare import compare

    bad = [s for s in sides if s not in MATRIX_SIDES]
    if bad or not sides:
        raise ValueError(f"behaviour_matrix: sides {list(sides)!r}; choose among {MATRIX_SIDES}")

    real = {b: real_groups(root, b) for b in FOLDERS}
    twin = {b: twin_groups(b, real[b], episodes=episodes, duration=duration, seed=seed, values=values)
            for b in FOLDERS} if set(sides) - {"real"} else {}
    pairs = [("real", real, real, a, b) for a, b in itertools.combinations(FOLDERS, 2)]
    pairs += [("twin", twin, twin, a, b) for a, b in itertools.combinations(FOLDERS, 2)]
    pairs += [("twin vs real", real, twin, b, b) for b in FOLDERS]
    rows = []
    for side, one, other, a, b in pairs:
        if side not in sides:
            continue
        c = compare(one[a], other[b], observables="group", n_boot=n_boot, n_perm=n_perm, seed=seed,
                    label_a=a, label_b=b)
        rows.append({"side": side, "a": a, "b": b, "H": c.mean, "se": c.mean_se, "floor_p95": c.floor_p95(),
                     "p": c.p_value(), "episodes": c.n_episodes, "h": dict(c.h)})
    return rows


def scan_lure(root, candidates: Sequence[dict], *, episodes: int, duration: float, fit_seed: int,
              holdout_seed: int, fit_trials=(1, 2, 3, 4), holdout_trials=(5, 6, 7, 8), values: dict | None = None,
              sigma=None, behaviour: str = "despotic", base: dict | None = None,
              fish: int | None = None, holdout: bool = True) -> dict[str, Any]:
    """A behaviour's open ``[lure]`` settings scanned under the physics ``values``: each candidate
    (``{"radius": 0.241, "speed_sd": 0.05, ...}``, keys of :class:`~lurebot_sim.controllers.ring_behaviours.
    RingBehaviourConfig`, over the settings ``base``, over the behaviour's shipped file's ``[lure]``, :func:`experiment`)
    scored against the real lure of ``behaviour`` on the fit trials; the best one then on the held-out trials (another seed). The lure
    runs among ``fish`` virtual fish (default: none for the Despotic, which ignores them; 5 for the others, as
    in the trials). Each row holds the twin's :func:`lure_motion` beside its distances. ``holdout=False``: the fit
    trials' rows only (a stage of a scan). ``sigma``: the observation's noise, :func:`observed` (default: the
    :class:`RecordedNoise` of the real Despotic lure in ``fit_trials``). With the held-out trials, ``split`` is
    :func:`split_position` of the real fit and held-out trials, to read the held-out row beside."""
    if behaviour not in FOLDERS:
        raise ValueError(f"unknown behaviour {behaviour!r}; choose one of {tuple(FOLDERS)}")
    fish = (0 if behaviour == "despotic" else 5) if fish is None else int(fish)
    real_fit = real_lure(Path(root) / FOLDERS[behaviour], tuple(fit_trials))
    real_hold = real_lure(Path(root) / FOLDERS[behaviour], tuple(holdout_trials))
    floor = split_floor(real_fit + real_hold, size=min(len(real_fit), len(real_hold)))
    if sigma is None:
        sigma = tracking_noise(root, fit_trials, real_fit if behaviour == "despotic" else None)
    base = {k: v for k, v in (base or {}).items() if k != "kind"}

    def lure_experiment(seed, lure):
        exp = experiment(behaviour, episodes=episodes, duration=duration, seed=seed, fish=fish, values=values)
        return exp.with_overrides({f"lure.{k}": v for k, v in {**base, **lure}.items()})

    def line(s):
        m = s["motion"]
        return (f"objective {s['objective']:.2f}  H " + " ".join(f"{k} {s['H'][k]:.3f}" for k in KEYS) +
                f"  | still {m['stopped_fraction']:.3f} rev/min {m['reversals_per_min']:.1f} |omega| p50 "
                f"{m['omega_p50']:.3f} p90 {m['omega_p90']:.3f} |turn| {m['turn_abs']:.2f}")

    rows = []
    for lure in candidates:
        twin = run_twin(lure_experiment(fit_seed, lure), sigma)
        s = {**score(twin, real_fit, floor), "motion": lure_motion(twin)}
        rows.append({"lure": dict(lure), **{f"H_{k}": s["H"][k] for k in KEYS}, "objective": s["objective"],
                     "motion": s["motion"]})
        print(f"{lure}: {line(s)}", flush=True)
    best = min(rows, key=lambda row: row["objective"])
    if not holdout:
        return {"rows": rows, "best": best, "floor": floor, "sigma": sigma, "real_fit": lure_motion(real_fit)}
    twin = run_twin(lure_experiment(holdout_seed, best["lure"]), sigma)
    hold = {**score(twin, real_hold, floor), "motion": lure_motion(twin)}
    position = split_position(real_fit, real_hold)
    print(f"held-out at {best['lure']}: {line(hold)}\n  floor " + " ".join(f"{k} {floor[k]:.3f}" for k in KEYS) +
          f"\n  {position_line(position)}", flush=True)
    return {"rows": rows, "best": best, "holdout": hold, "floor": floor, "split": position, "sigma": sigma,
            "real_fit": lure_motion(real_fit), "real_holdout": lure_motion(real_hold)}
