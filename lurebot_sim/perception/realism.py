"""How real top-view footage looks, measured; and renders made to look the same.

``lurebot-sim realism measure VIDEO [--out DIR]`` measures,
without any tracking or reference, the image statistics a tracker's errors
depend on:

- **background**: the median over sampled frames; its grey level (median over
  the arena), its *vignetting* (least-squares fit of ``g0 (1 − v ρ²)``, ρ the
  distance to the image centre over the half-diagonal — the definition of
  :attr:`CameraModel.vignetting`), and its *texture*: the spatial SD (robust,
  1.4826 × MAD) of the background once the smooth fall-off is divided out, with
  the texture's correlation length (the lag where its autocorrelation falls to 1/e);
- **noise**: the temporal SD of every arena pixel not covered by an animal
  (frame − background, after the frame's global level is taken out), its median
  over pixels; and the SD of that global level over frames (flicker);
- **animals**: the blobs darker than the background by an Otsu threshold, the
  single-animal area (the area-weighted median blob area: fragments do not set it), and per single animal its contrast
  (background − frame: median over the blob's pixels, and its 90th percentile, the
  dark core), its length (largest Feret diameter, px) and its area.

:class:`FootageLook` turns such a measurement into the twin's render settings: a
procedural floor texture with the measured relative SD and correlation length,
the floor's grey level, vignetting and per-frame noise (through
:class:`~lurebot_sim.perception.camera_model.CameraModel`), and the animals'
relative contrast. :data:`MEASURED` holds the looks measured on the two public
recordings (numbers in docs/perception.md, with the command).

``lurebot-sim realism compare`` tracks each recording and the
twin rendered with its look the same way (self-configured tracker) and sets their
error statistics side by side (:mod:`lurebot_sim.perception.errorstats`: the same
definitions on both, none needing ground truth), with the renders' errors against
their truth beside.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from lurebot_sim import cliflags


# ------------------------------------------------------------------------------ reading
def read_gray_frames(path, max_frames: int | None = None) -> np.ndarray:
    """Every frame of a video (or the first ``max_frames``) as a (T, H, W) uint8 array."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise ValueError(f"OpenCV cannot open the video {str(path)!r}")
    frames = []
    while max_frames is None or len(frames) < max_frames:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f if f.ndim == 2 else cv2.cvtColor(f, cv2.COLOR_BGR2GRAY))
    cap.release()
    if not frames:
        raise ValueError(f"the video {str(path)!r} has no readable frame")
    return np.stack(frames)


# ------------------------------------------------------------------------------ statistics
#: frames (evenly spaced) whose per-pixel median is the background
BACKGROUND_FRAMES = 120
#: the median of n normal samples has the SD 1.2533 σ / √n (its asymptotic efficiency)
MEDIAN_SD_FACTOR = 1.2533

def robust_sd(x: np.ndarray) -> float:
    """1.4826 × the median absolute deviation of the finite values: the SD of a normal sample, robust to
    outliers (NaN when none is finite)."""
    x = np.asarray(x, float).ravel()
    x = x[np.isfinite(x)]
    return float(1.4826 * np.median(np.abs(x - np.median(x)))) if x.size else math.nan


def vignetting_fit(image: np.ndarray, mask: np.ndarray) -> tuple[float, float]:
    """(g0, v) of the least-squares fit ``g = g0 (1 − v ρ²)`` over ``mask`` (ρ: distance to the
    image centre / half-diagonal), the definition of :attr:`CameraModel.vignetting`."""
    h, w = image.shape
    v, u = np.mgrid[0:h, 0:w].astype(float)
    r2 = ((u - (w - 1) / 2) ** 2 + (v - (h - 1) / 2) ** 2) / (((w - 1) / 2) ** 2 + ((h - 1) / 2) ** 2)
    A = np.stack([np.ones(mask.sum()), r2[mask]], axis=1)
    (a, b), *_ = np.linalg.lstsq(A, image[mask].astype(float), rcond=None)
    return float(a), float(-b / a)


def smooth_in_mask(image: np.ndarray, mask: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing of ``image`` using only the pixels in ``mask`` (normalised convolution)."""
    m = mask.astype(np.float32)
    num = cv2.GaussianBlur(image.astype(np.float32) * m, (0, 0), sigma)
    den = cv2.GaussianBlur(m, (0, 0), sigma)
    return num / np.maximum(den, 1e-6)


def correlation_length(residual: np.ndarray, mask: np.ndarray, max_lag: int = 40) -> float:
    """Lag (px) where the residual's autocorrelation, averaged over x and y, first falls below 1/e."""
    r = np.where(mask, residual - residual[mask].mean(), 0.0).astype(float)
    m = mask.astype(float)
    var = np.sum(r * r) / m.sum()
    prev = 1.0
    for lag in range(1, max_lag + 1):
        c, n = 0.0, 0.0
        for a, b, ma, mb in ((r[:, lag:], r[:, :-lag], m[:, lag:], m[:, :-lag]),
                             (r[lag:], r[:-lag], m[lag:], m[:-lag])):
            c += np.sum(a * b)
            n += np.sum(ma * mb)
        rho = c / n / var
        if rho < math.exp(-1):
            # linear interpolation between the two lags bracketing 1/e
            return float(lag - 1 + (prev - math.exp(-1)) / max(prev - rho, 1e-12))
        prev = rho
    return float(max_lag)


def feret_length(points: np.ndarray) -> float:
    """Largest distance between two points of a contour (px): a bent animal's straight extent."""
    hull = cv2.convexHull(points.reshape(-1, 1, 2)).reshape(-1, 2).astype(float)
    if len(hull) < 2:
        return 0.0
    d = hull[:, None, :] - hull[None, :, :]
    return float(np.sqrt((d ** 2).sum(-1)).max()) + 1.0  # + 1: pixel centres to pixel edges


def spatial_autocorrelation(residual: np.ndarray, lag: int) -> float:
    """Autocorrelation of a zero-mean residual image at ``lag`` px, the mean of x and y; NaN pixels
    (animals, outside the arena) are left out of every product."""
    r = np.asarray(residual, np.float64)
    ok = np.isfinite(r)
    z = np.where(ok, r, 0.0)
    var = np.sum(z * z) / max(ok.sum(), 1)
    if var <= 0:
        return 0.0
    out = []
    for a, b, ma, mb in ((z[:, lag:], z[:, :-lag], ok[:, lag:], ok[:, :-lag]), (z[lag:], z[:-lag], ok[lag:], ok[:-lag])):
        n = np.sum(ma & mb)
        out.append(np.sum(a * b) / max(n, 1) / var)
    return float(np.mean(out))


def fit_noise_correlation(r1: float, r4: float) -> tuple[float, float]:
    """(fraction, σ px) of the noise model ``ρ(ℓ) = fraction · exp(−ℓ² / 4σ²)`` (ℓ ≥ 1; white noise
    elsewhere) through the autocorrelations at 1 and 4 px; (0, 0) when they show no correlation
    (ρ(1) under 0.02, or not decreasing)."""
    if not (np.isfinite(r1) and np.isfinite(r4)) or r1 < 0.02 or r4 <= 0 or r4 >= r1:
        return 0.0, 0.0
    sigma = math.sqrt(15.0 / (4.0 * math.log(r1 / r4)))
    fraction = r1 * math.exp(1.0 / (4.0 * sigma * sigma))
    return float(min(fraction, 0.99)), float(sigma)


@dataclass
class FootageStats:
    """What :func:`measure_frames` finds in a recording (grey levels in 8-bit DN, lengths in px)."""

    source: str
    n_frames: int
    frame_size: tuple[int, int]  # (width, height)
    arena_fraction: float  # of the image, where the background is measured
    background_grey: float
    vignetting: float
    texture_sd: float  # DN, after the fall-off is divided out
    texture_rel_sd: float  # texture_sd / background_grey
    texture_length_px: float
    noise_sd: float  # DN, temporal, per pixel
    flicker_rel_sd: float  # SD of the frame's global level / background grey
    threshold: float  # DN below the background: the Otsu foreground threshold used
    single_area_px: float
    n_single_blobs: int
    fish_contrast: float  # DN, median over each animal's pixels, median over animals
    fish_contrast_core: float  # DN, 90th percentile over each animal's pixels
    fish_rel_contrast: float  # fish_contrast / background_grey
    fish_length_px: float  # largest Feret diameter, median over single animals
    fish_length_p90_px: float
    #: the temporal noise's spatial autocorrelation at lags of 1 and 4 px (mean of x and y), and the
    #: two-part model fitted to them (:class:`~lurebot_sim.perception.render.Look`): the fraction of
    #: the variance that is correlated and its Gaussian SD (px); 0 and 0 for white noise
    noise_corr_lag1: float = 0.0
    noise_corr_lag4: float = 0.0
    noise_corr_fraction: float = 0.0
    noise_corr_px: float = 0.0
    #: the flicker's line (:func:`flicker_line`): its frequency (cycles per frame, as the frame rate
    #: aliases it) and its share of the flicker's variance; 0 and 0 for white flicker
    flicker_cycles_per_frame: float = 0.0
    flicker_line_fraction: float = 0.0
    notes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)


#: a line of the flicker's spectrum: the peak's neighbourhood (cycles per frame either side) and the
#: share of the variance it must hold to count as one
FLICKER_LINE_WIDTH = 0.01
FLICKER_LINE_MIN = 0.5


def flicker_line(levels: np.ndarray) -> tuple[float, float]:
    """The lights' flicker in a series of frame levels (consecutive frames): the frequency of the
    spectrum's highest peak in cycles per frame (mains lighting at 100 or 120 Hz filmed at a frame
    rate that does not divide it, aliased; per frame, so that a render at another frame rate samples
    it alike) and the share of the variance within :data:`FLICKER_LINE_WIDTH` of it; ``(0, 0)`` when
    that share is under :data:`FLICKER_LINE_MIN` (white flicker) or the series is too short."""
    x = np.asarray(levels, float)
    x = x[np.isfinite(x)]
    if len(x) < 32:
        return 0.0, 0.0
    x = x - x.mean()
    power = np.abs(np.fft.rfft(x)) ** 2
    freq = np.fft.rfftfreq(len(x))
    power[0] = 0.0
    if power.sum() <= 0:
        return 0.0, 0.0
    peak = float(freq[int(np.argmax(power))])
    near = np.abs(freq - peak) <= FLICKER_LINE_WIDTH
    share = float(power[near].sum() / power.sum())
    if share < FLICKER_LINE_MIN:
        return 0.0, 0.0
    # the peak's frequency refined as the power-weighted mean of its neighbourhood
    return float((freq[near] * power[near]).sum() / power[near].sum()), share


def background_and_arena(frames: np.ndarray, n_sample: int = BACKGROUND_FRAMES, arena_tolerance: float = 0.15) -> tuple[np.ndarray, np.ndarray]:
    """The median background over ``n_sample`` evenly spaced frames, and the arena mask: the pixels
    whose background lies within ``arena_tolerance`` (relative) of the background's median level
    (walls, edges and dark surrounds fall outside), the largest connected piece, eroded by 1 % of
    the image."""
    idx = np.unique(np.linspace(0, len(frames) - 1, min(n_sample, len(frames))).round().astype(int))
    bg = np.empty(frames.shape[1:], np.float32)
    for r in range(0, frames.shape[1], 64):  # in row blocks: a median over a whole stack needs GBs
        bg[r:r + 64] = np.median(frames[idx, r:r + 64], axis=0)
    level = float(np.median(bg))
    light = (np.abs(bg - level) < arena_tolerance * level).astype(np.uint8)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(light, connectivity=4)
    if n < 2:
        raise ValueError("no light arena found in the background (the footage must show dark animals on a "
                         "light floor)")
    big = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    arena = (lab == big).astype(np.uint8)
    k = max(3, int(round(0.01 * max(bg.shape))) | 1)
    arena = cv2.erode(arena, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1))).astype(bool)
    return bg, arena


def measure_frames(frames: np.ndarray, source: str = "frames") -> FootageStats:
    """Every statistic of :class:`FootageStats` from a (T, H, W) uint8 stack of consecutive frames
    (see the module doc)."""
    frames = np.asarray(frames)
    if frames.ndim != 3 or frames.shape[0] < 10:
        raise ValueError(f"measure_frames needs a (T >= 10, H, W) grey stack; got shape {frames.shape}")
    T, H, W = frames.shape
    notes = []
    bg, arena = background_and_arena(frames)
    g0, vig = vignetting_fit(bg, arena)
    grey = float(np.median(bg[arena]))
    # Texture: the background divided by its smooth fall-off (a 2 % of the image Gaussian).
    smooth = smooth_in_mask(bg, arena, sigma=0.02 * max(H, W))
    resid = bg / np.maximum(smooth, 1.0) - 1.0
    tex_rel = robust_sd(resid[arena])
    tex_len = correlation_length(np.clip(resid, -4 * tex_rel, 4 * tex_rel), arena)
    # Foreground: darker than the background by an Otsu threshold over the differences that stand
    # out of the noise (over 5 robust SDs of frame − background; animals cover < 5 % of the arena).
    def diff_at(t):  # one frame at a time: a whole stack in float32 would need GBs
        return np.clip(bg - frames[t].astype(np.float32), 0, 255)

    every = max(1, T // 40)
    raw_sd = robust_sd((frames[::every].astype(np.float32) - bg[None])[:, arena])
    sample = np.concatenate([diff_at(t)[arena] for t in range(0, T, every)])
    sample = sample[sample > 5 * raw_sd]
    if sample.size < 100:
        raise ValueError(f"{source}: nothing stands out of the noise ({raw_sd:.2f} DN) below the background")
    otsu, _ = cv2.threshold(np.clip(sample, 0, 255).astype(np.uint8).reshape(1, -1), 0, 255,
                            cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    thr = max(float(otsu), 5 * raw_sd)
    # Noise: frame − background on arena pixels away from any animal, the frame's global level removed.
    step = max(1, T // 100)
    sub = np.arange(0, T, step)
    resid_t = []
    levels = []
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (9, 9))
    for t in sub:
        fg = cv2.dilate((diff_at(t) > thr).astype(np.uint8), kernel).astype(bool)
        ok = arena & ~fg
        d = frames[t].astype(np.float32) - bg
        lvl = float(np.median(d[ok]))
        levels.append(lvl)
        resid_t.append(np.where(ok, d - lvl, np.nan))
    resid_t = np.stack(resid_t)
    with warnings.catch_warnings():  # pixels covered by animals in every sampled frame: NaN, left out below
        warnings.simplefilter("ignore", RuntimeWarning)
        per_pixel = np.nanstd(resid_t, axis=0)
    enough = np.sum(np.isfinite(resid_t), axis=0) >= max(5, len(sub) // 2)
    noise_sd = float(np.median(per_pixel[enough & arena]))
    r1, r4 = (float(np.mean([spatial_autocorrelation(r, lag) for r in resid_t])) for lag in (1, 4))
    corr_fraction, corr_px = fit_noise_correlation(r1, r4)
    flicker = float(np.std(levels) / grey)
    # the flicker's line, from every frame's level (the arena's median grey: animals cover a few % of it)
    line_cpf, line_share = flicker_line(np.array([np.median(frames[t][arena]) for t in range(T)]))
    # The median background still holds noise of SD 1.2533 σ / √n: taken out of the texture in quadrature.
    n_bg = min(BACKGROUND_FRAMES, T)
    residual_rel = MEDIAN_SD_FACTOR * noise_sd / math.sqrt(n_bg) / grey
    tex_raw = tex_rel
    tex_rel = math.sqrt(max(tex_rel ** 2 - residual_rel ** 2, 0.0))
    notes.append(f"texture SD {tex_raw * grey:.2f} DN before removing the background's residual noise "
                 f"({residual_rel * grey:.2f} DN)")
    # Animals: blobs over the threshold inside the arena.
    areas, contrasts, cores, lengths = [], [], [], []
    blobs, diffs = [], {}
    for t in np.arange(0, T, max(1, T // 60)):
        diffs[t] = diff_at(t)
        fg = ((diffs[t] > thr) & arena).astype(np.uint8)
        n, lab, stats, _ = cv2.connectedComponentsWithStats(fg, connectivity=8)
        for i in range(1, n):
            a = int(stats[i, cv2.CC_STAT_AREA])
            if a >= 6:  # smaller specks are noise or debris
                blobs.append((t, i, a, lab))
                areas.append(a)
    if not areas:
        raise ValueError(f"{source}: no dark blob over the threshold {thr:.1f} DN found")
    # One animal's area: the area-weighted median blob (half of the foreground pixels lie in smaller
    # blobs), so that specks and fragments (a faint tail cut off the body) do not set it.
    a_sorted = np.sort(np.asarray(areas, float))
    cum = np.cumsum(a_sorted)
    single = float(a_sorted[np.searchsorted(cum, 0.5 * cum[-1])])
    for t, i, a, lab in blobs:
        if not 0.6 * single <= a <= 1.5 * single:
            continue
        m = lab == i
        vals = diffs[t][m]
        contrasts.append(float(np.median(vals)))
        cores.append(float(np.percentile(vals, 90)))
        ys, xs = np.nonzero(m)
        lengths.append(feret_length(np.stack([xs, ys], axis=1).astype(np.int32)))
    if not contrasts:
        raise ValueError(f"{source}: no single-animal blob found")
    fish_c = float(np.median(contrasts))
    if tex_len >= 40:
        notes.append("texture correlation length reached the 40 px search limit")
    return FootageStats(source=source, n_frames=int(T), frame_size=(int(W), int(H)),
                        arena_fraction=float(arena.mean()), background_grey=grey, vignetting=vig,
                        texture_sd=tex_rel * grey, texture_rel_sd=tex_rel, texture_length_px=tex_len,
                        noise_sd=noise_sd, flicker_rel_sd=flicker, threshold=float(thr),
                        single_area_px=single, n_single_blobs=len(contrasts), fish_contrast=fish_c,
                        fish_contrast_core=float(np.median(cores)), fish_rel_contrast=fish_c / grey,
                        fish_length_px=float(np.median(lengths)),
                        fish_length_p90_px=float(np.percentile(lengths, 90)), noise_corr_lag1=r1,
                        noise_corr_lag4=r4, noise_corr_fraction=corr_fraction, noise_corr_px=corr_px,
                        flicker_cycles_per_frame=line_cpf, flicker_line_fraction=line_share,
                        notes=notes)


def measure(path, max_frames: int | None = None) -> FootageStats:
    """:func:`measure_frames` of a video file."""
    return measure_frames(read_gray_frames(path, max_frames), source=str(path))


# ------------------------------------------------------------------------------ animals frame to frame
#: speed classes (body lengths per second) of the per-frame centroid noise: the second differences
#: of a swimming animal hold its accelerations and its body's flexion, so clips are compared class
#: by class, not over their different mixes of speeds
SPEED_CLASSES = ((0.0, 0.3), (0.3, 1.0), (1.0, 3.0), (3.0, math.inf))
#: signed distances (px) from the blob boundary at which the edge profile is read
EDGE_DISTANCES = (-3, -2, -1, 1, 2)


def _sigma_mad(v: np.ndarray) -> float:
    """Per-axis noise σ from second differences: MAD / (0.6745 √6) (see errorstats)."""
    return float(np.median(np.abs(v - np.median(v))) / (0.6745 * math.sqrt(6.0)))


def white_noise_sd(pairs: np.ndarray) -> float:
    """Per-axis white measurement noise σ from pairs (d2[k], d2[k+1]) of consecutive second differences.

    White noise of σ per frame gives second differences of variance 6σ² whose lag-1 covariance is
    −4σ²; an acceleration that is uncorrelated from frame to frame adds variance but no lag-1
    covariance (a smooth one adds a positive covariance: the estimate is then a lower bound). So
    σ² = −cov / 4, the covariance estimated robustly as (s(a + b)² − s(a − b)²) / 4 with s the
    MAD-based SD (Gnanadesikan & Kettenring 1972). 0 where the covariance is not negative."""
    pairs = np.asarray(pairs, float).reshape(-1, 2)
    cov = (robust_sd(pairs[:, 0] + pairs[:, 1]) ** 2 - robust_sd(pairs[:, 0] - pairs[:, 1]) ** 2) / 4.0
    return float(math.sqrt(max(-cov / 4.0, 0.0)))


def block_bootstrap_se(blocks: list[np.ndarray], statistic, n_boot: int = 300, seed: int = 0) -> float:
    """Standard error of ``statistic(concatenated samples)`` by resampling whole blocks (samples of one
    animal in one second: neighbouring samples are correlated, blocks nearly are not). NaN for < 3 blocks."""
    blocks = [np.asarray(b, float).ravel() for b in blocks if np.size(b)]
    if len(blocks) < 3:
        return float("nan")
    rng = np.random.default_rng(seed)
    vals = []
    for _ in range(n_boot):
        pick = rng.integers(0, len(blocks), len(blocks))
        vals.append(statistic(np.concatenate([blocks[i] for i in pick])))
    return float(np.std(vals, ddof=1))


def shape_statistics(frames: np.ndarray, px: np.ndarray, background: np.ndarray, margin: float,
                     mask: np.ndarray | None, single_area_px: float, body_length_px: float, fps: float,
                     heading: np.ndarray | None = None, edge_every: int = 5) -> dict:
    """How the tracked animals' silhouettes change from frame to frame (the same on footage and renders).

    ``px`` (T, N, 2) tracked centroids (NaN unmeasured), ``background`` the tracker's, ``margin``
    its background-difference threshold (DN). Per identity and frame, the blob of the thresholded
    difference that holds the centroid is taken when it is the only one there and of one animal's
    area (0.6–1.5 × ``single_area_px``). Returns:

    - ``sigma_by_speed``: per speed class (:data:`SPEED_CLASSES`, the mean speed of the two steps
      around the sample; the last row: every speed) the per-axis centroid noise σ from second
      differences (px and body lengths; motion adds its accelerations), the white measurement
      noise within it (:func:`white_noise_sd`: accelerations left out), their sample count and
      block-bootstrap SEs (blocks: one animal, one second);
    - ``along_across_motion``: for moving samples (≥ 0.3 body lengths per second) the noise σ
      (robust SD / √6) of the second differences along and across the direction of motion;
    - ``area_change``: the relative change of a blob's area between consecutive frames (robust SD,
      blocks SE): boundary flicker and shape change;
    - ``edge_profile``: the mean background difference at signed distances from the blob boundary
      (:data:`EDGE_DISTANCES`, px, negative outside), relative to the blob's core (90th percentile):
      a sharp edge is 0 outside and 1 inside, a soft one (optics, motion, translucent fins) between;
    - ``noise_corr_lag1``: the spatial autocorrelation at 1 px of frame − background away from
      the animals (:func:`spatial_autocorrelation`, mean over up to 20 frames);
    - ``axial_profile``: with ``heading``, the median contrast in five slices along the body
      axis from tail to head, relative to the core.
    """
    frames = np.asarray(frames)
    px = np.asarray(px, float)
    T, N = px.shape[:2]
    bg = np.asarray(background, np.float32)
    fps = float(fps)
    # per-axis second differences, with the speed of the two steps around each sample
    d2 = px[2:] - 2 * px[1:-1] + px[:-2]
    step = np.linalg.norm(np.diff(px, axis=0), axis=2)
    speed = 0.5 * (step[1:] + step[:-1]) * fps / body_length_px
    block_len = max(1, int(round(fps)))
    by_speed = []
    for lo, hi in SPEED_CLASSES + ((0.0, math.inf),):
        blocks, pair_blocks = [], []
        for i in range(N):
            sel = (speed[:, i] >= lo) & (speed[:, i] < hi) & np.all(np.isfinite(d2[:, i]), axis=1)
            k = np.nonzero(sel)[0]
            both = k[:-1][np.diff(k) == 1]  # samples whose successor is in the class too
            for b in np.unique(k // block_len):
                blocks.append(d2[k[k // block_len == b], i].ravel())
                kb = both[both // block_len == b]
                if kb.size:
                    # per axis: (d2[k], d2[k+1]) pairs
                    pair_blocks.append(np.stack([d2[kb, i], d2[kb + 1, i]], axis=-1).reshape(-1, 2).ravel())
        v = np.concatenate(blocks) if blocks else np.empty(0)
        row = {"speed_bl_per_s": [lo, hi if np.isfinite(hi) else None], "samples": int(v.size // 2)}
        if v.size >= 20:
            sig = _sigma_mad(v)
            se = block_bootstrap_se(blocks, _sigma_mad)
            row.update(sigma_px=sig, sigma_bl=sig / body_length_px, se_px=se, se_bl=se / body_length_px)
        pv = np.concatenate(pair_blocks) if pair_blocks else np.empty(0)
        if pv.size >= 40:
            wn = white_noise_sd(pv)
            wse = block_bootstrap_se(pair_blocks, white_noise_sd)
            row.update(white_px=wn, white_bl=wn / body_length_px, white_se_px=wse, white_se_bl=wse / body_length_px)
        by_speed.append(row)
    # the moving samples' second differences along and across the direction of motion (a centroid
    # that slides along the body — an end of the fish flickering, a surge — is noise along it)
    chord = px[2:] - px[:-2]
    norm = np.linalg.norm(chord, axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = chord / norm[..., None]
    moving = (speed >= 0.3) & np.isfinite(norm) & (norm > 0) & np.all(np.isfinite(d2), axis=2)
    along = np.sum(d2 * u, axis=2)[moving]
    across = (d2[..., 0] * u[..., 1] - d2[..., 1] * u[..., 0])[moving]
    direction = {"samples": int(along.size)}
    if along.size >= 20:
        direction.update(along_px=robust_sd(along) / math.sqrt(6.0), across_px=robust_sd(across) / math.sqrt(6.0))
        direction.update(along_bl=direction["along_px"] / body_length_px, across_bl=direction["across_px"] / body_length_px)
    # blobs
    areas = np.full((T, N), np.nan)
    prof_d, prof_c, axial = [], [], []
    for t in range(T):
        diff = bg - frames[t].astype(np.float32)
        raw = diff > margin
        if mask is not None:
            raw &= np.asarray(mask) > 0
        n_lab, lab, st, _ = cv2.connectedComponentsWithStats(raw.astype(np.uint8), connectivity=8)
        for i in range(N):
            if not np.isfinite(px[t, i, 0]):
                continue
            u, v = int(round(px[t, i, 0])), int(round(px[t, i, 1]))
            win = lab[max(v - 3, 0):v + 4, max(u - 3, 0):u + 4]
            ids = [j for j in np.unique(win) if j > 0]
            if len(ids) != 1:
                continue
            j = ids[0]
            a = float(st[j, cv2.CC_STAT_AREA])
            if not 0.6 * single_area_px <= a <= 1.5 * single_area_px:
                continue
            # another tracked identity on the same blob: a merge, not one animal
            others = [k for k in range(N) if k != i and np.isfinite(px[t, k, 0])
                      and 0 <= int(round(px[t, k, 1])) < lab.shape[0] and 0 <= int(round(px[t, k, 0])) < lab.shape[1]
                      and lab[int(round(px[t, k, 1])), int(round(px[t, k, 0]))] == j]
            if others:
                continue
            areas[t, i] = a
            if t % edge_every:
                continue
            x, y, w, h = st[j, 0], st[j, 1], st[j, 2], st[j, 3]
            pad = 5
            x0, y0 = max(x - pad, 0), max(y - pad, 0)
            x1, y1 = min(x + w + pad, lab.shape[1]), min(y + h + pad, lab.shape[0])
            m = (lab[y0:y1, x0:x1] == j).astype(np.uint8)
            # pixels of other blobs are neither this blob's inside nor its outside
            other = (lab[y0:y1, x0:x1] > 0) & (m == 0)
            din = cv2.distanceTransform(m, cv2.DIST_L2, 3)
            dout = cv2.distanceTransform(1 - m, cv2.DIST_L2, 3)
            sd = np.where(m > 0, np.rint(din), -np.rint(dout))
            dd = diff[y0:y1, x0:x1]
            core = float(np.percentile(dd[m > 0], 90))
            if core <= 0:
                continue
            keep = ~other
            prof_d.append(sd[keep].ravel())
            prof_c.append((dd[keep] / core).ravel())
            if heading is not None and np.isfinite(heading[t, i]):
                ys, xs = np.nonzero(m)
                h_dir = np.array([math.cos(heading[t, i]), -math.sin(heading[t, i])])  # world y up → image v down
                s_ax = (np.stack([xs + x0, ys + y0], 1) - px[t, i]) @ h_dir
                lo_s, hi_s = s_ax.min(), s_ax.max()
                if hi_s - lo_s >= 3:
                    k5 = np.clip(((s_ax - lo_s) / (hi_s - lo_s) * 5).astype(int), 0, 4)
                    vals = dd[ys, xs] / core
                    axial.append([float(np.median(vals[k5 == q])) if np.any(k5 == q) else np.nan for q in range(5)])
    rel = (areas[1:] - areas[:-1]) / (0.5 * (areas[1:] + areas[:-1]))
    blocks = []
    for i in range(N):
        k = np.nonzero(np.isfinite(rel[:, i]))[0]
        for b in np.unique(k // block_len):
            blocks.append(rel[k[k // block_len == b], i])
    r = np.concatenate(blocks) if blocks else np.empty(0)
    area_change = {"samples": int(r.size)}
    if r.size >= 20:
        area_change.update(rel_sd=robust_sd(r), se=block_bootstrap_se(blocks, robust_sd))
    edge = {}
    if prof_d:
        dist, c = np.concatenate(prof_d), np.concatenate(prof_c)
        for dpx in EDGE_DISTANCES:
            sel = dist == dpx
            if sel.any():
                edge[str(dpx)] = float(np.mean(c[sel]))
    # the temporal noise's spatial autocorrelation at 1 px, away from the animals (up to 20 frames)
    lag1 = []
    for t in np.unique(np.linspace(0, T - 1, min(20, T)).round().astype(int)):
        d = frames[t].astype(np.float32) - bg
        away = cv2.dilate((-d > margin).astype(np.uint8), np.ones((9, 9), np.uint8)) == 0
        if mask is not None:
            away &= np.asarray(mask) > 0
        if away.sum() > 100:
            r = np.where(away, d - np.median(d[away]), np.nan)
            lag1.append(spatial_autocorrelation(r, 1))
    out = {"sigma_by_speed": by_speed, "along_across_motion": direction, "area_change": area_change, "edge_profile": edge,
           "noise_corr_lag1": float(np.mean(lag1)) if lag1 else float("nan"),
           "blobs": int(np.isfinite(areas).sum()), "edge_blobs": len(prof_d)}
    if axial:
        out["axial_profile"] = [float(v) for v in np.nanmedian(np.asarray(axial), axis=0)]
    return out


# ------------------------------------------------------------------------------ the twin's look
#: The looks measured on the two public recordings by
#: ``lurebot-sim realism measure ../shared/data/zebrafish_8/video.avi
#: ../shared/data/fasttrack_14/frames.mkv`` (docs/perception.md holds the whole table).
#: ``size`` is the square render at which the twin's 3.5 cm fish is as many pixels long as
#: the recording's animals (the twin's camera: 28 px at 512 px).
#: the twin's fish colour (assets/mjcf/fish.xml) matches fasttrack_14's contrast; zebrafish_8's
#: paler animals need it this much lighter (found by rendering and measuring both the same way)
FISH_SCALE = 1.8
MEASURED = {
    "fasttrack_14": dict(background_grey=181.0, vignetting=0.1012, texture_rel_sd=0.0082, texture_length_px=0.82,
                         noise_sd=4.21, flicker_rel_sd=0.0111, fish_rel_contrast=0.664, fish_length_px=26.7,
                         size=512, fish_rgb_scale=1.0, noise_corr_fraction=0.167, noise_corr_px=1.80,
                         flicker_cycles_per_frame=0.1839, flicker_line_fraction=0.792,
                         source="fasttrack_14/frames.mkv (FastTrackOrg/FastTrack test data set)"),
    "zebrafish_8": dict(background_grey=182.0, vignetting=-0.0287, texture_rel_sd=0.0075, texture_length_px=17.1,
                        noise_sd=1.17, flicker_rel_sd=0.0176, fish_rel_contrast=0.401, fish_length_px=52.2,
                        size=1024, fish_rgb_scale=FISH_SCALE, noise_corr_fraction=0.927, noise_corr_px=3.35,
                        flicker_cycles_per_frame=0.4396, flicker_line_fraction=0.868,
                        source="zebrafish_8/video.avi (idtracker.ai example video)"),
}


#: What makes the tracker's errors on a recording's look like those on the recording itself
#: (:class:`~lurebot_sim.perception.render.Look`'s last fields), besides the noise's spatial
#: correlation that ``measure`` finds (``noise_corr_*`` of :data:`MEASURED`): the optics' blur and the
#: fish's shape jitter found by rendering the twin with candidate values and measuring it with
#: :func:`shape_statistics` as the recording was (edge profile, per-frame area change, white
#: centroid noise by speed class; docs/perception.md, "The tracker's error statistics"); the
#: fish's colour again, as the blur lowers its measured contrast (``measure`` on the render).
SHAPE = {
    "fasttrack_14": dict(fish_rgb_scale=0.5, blur_px=1.2, bend_jitter_rad=0.01,
                         bend_jitter_per_speed=0.06, bend_jitter_corr=0.0, fin_scale_jitter=0.1,
                         tail_rgb_scale=1.0),
    "zebrafish_8": dict(fish_rgb_scale=1.8, blur_px=2.1, bend_jitter_rad=0.0,
                        bend_jitter_per_speed=0.02, bend_jitter_corr=0.0, fin_scale_jitter=0.05,
                        tail_rgb_scale=0.8),
}
#: A look name is a recording of :data:`MEASURED`, alone (the whole realism profile: its look and
#: :data:`SHAPE`) or with ``STATIC_SUFFIX`` (its look only: floor, vignetting, flicker, white noise,
#: contrast, a fish as the physics poses it — the renders before :data:`SHAPE` existed).
STATIC_SUFFIX = "_static"


def look_names(size: int | None = None) -> list[str]:
    """Every look name (see :data:`STATIC_SUFFIX`), those rendered at ``size`` px when given."""
    base = sorted(k for k, v in MEASURED.items() if size is None or v["size"] == size)
    return base + [k + STATIC_SUFFIX for k in base]


def look_of(name: str, seed: int = 0):
    """The :class:`~lurebot_sim.perception.render.Look` of a look name (:func:`look_names`)."""
    from lurebot_sim.perception.render import Look

    static = name.endswith(STATIC_SUFFIX)
    base = name[: -len(STATIC_SUFFIX)] if static else name
    if base not in MEASURED:
        raise ValueError(f"no measured look {name!r}; known: {look_names()}")
    m = MEASURED[base]
    extra = {} if static else dict(SHAPE[base], noise_corr_fraction=m["noise_corr_fraction"],
                                   noise_corr_px=m["noise_corr_px"])
    extra.setdefault("fish_rgb_scale", m["fish_rgb_scale"])
    return Look(texture_rel_sd=m["texture_rel_sd"], texture_length_px=m["texture_length_px"],
                vignetting=m["vignetting"], flicker_rel_sd=m["flicker_rel_sd"], noise_sd=m["noise_sd"],
                flicker_cycles_per_frame=m.get("flicker_cycles_per_frame", 0.0),
                flicker_line_fraction=m.get("flicker_line_fraction", 0.0), seed=seed, source=m["source"], **extra)


def look_settings(name: str, base=None, seed: int = 0, changes: dict | None = None):
    """Render settings for the top camera with a measured look: its floor grey level (through the
    lights' exposure scale, MuJoCo's shading being linear below saturation), its size, its look
    (``changes``: :class:`~lurebot_sim.perception.render.Look` fields to set otherwise)."""
    from dataclasses import replace

    from lurebot_sim.perception.render import TOP_TRACKING

    base = base or TOP_TRACKING
    look = look_of(name, seed)  # checks the name
    m = MEASURED[name[: -len(STATIC_SUFFIX)] if name.endswith(STATIC_SUFFIX) else name]
    scale = base.light_scale * m["background_grey"] / _twin_floor_grey(base)
    if changes:
        look = replace(look, **changes)
    return replace(base, height=m["size"], width=m["size"], light_scale=scale, look=look)


_FLOOR: dict = {}


def _twin_floor_grey(settings) -> float:
    """The twin's empty floor at the tank centre under ``settings`` (rendered once)."""
    key = settings.light_scale
    if key not in _FLOOR:
        import mujoco

        from lurebot_sim.perception.render import CameraRenderer
        from lurebot_sim.perception.scene import Pose2D, TwinScene, load_scene_model

        model = load_scene_model()
        scene, data = TwinScene(model), mujoco.MjData(model)
        scene.hide_fish(data)
        scene.set(data, lure=Pose2D(50.0, 0.0, 0.0))
        from dataclasses import replace

        with CameraRenderer(model, "top", replace(settings, look=None)) as r:
            r.sync(data)
            img = r.render_pinhole()
        h, w = img.shape
        _FLOOR[key] = float(np.median(img[h // 2 - 40:h // 2 + 40, w // 2 - 40:w // 2 + 40]))
    return _FLOOR[key]


class RestingMotion:
    """The validation's scripted motion, with the fish resting still for ``rest_s`` of every
    ``period_s`` seconds (its own clock creeps at ``creep`` of real time; the lure swims on).
    At rest the fish has not kicked for long: its body is straight."""

    def __init__(self, seed: int = 0, period_s: float = 10.0, rest_s: float = 4.0, creep: float = 0.002, **motion):
        from lurebot_sim.perception.motion import ScriptedMotion

        self.base = ScriptedMotion(seed=seed, **motion)
        self.period_s, self.rest_s, self.creep = float(period_s), float(rest_s), float(creep)
        self.burst_period = self.base.burst_period

    def fish_clock(self, t):
        t = np.asarray(t, float)
        n, r = np.divmod(t, self.period_s)
        move = self.period_s - self.rest_s
        per = move + self.creep * self.rest_s
        return n * per + np.where(r < move, r, move + self.creep * (r - move))

    def resting(self, t) -> np.ndarray:
        return np.mod(np.asarray(t, float), self.period_s) >= self.period_s - self.rest_s

    def _fish_xy(self, t):
        return self.base._fish_xy(self.fish_clock(t))

    def arrays(self, times):
        p, y = self.base.arrays(times)
        fp = self._fish_xy(times)
        fh, _ = self.base._heading(self._fish_xy, times)
        p[:, 1], y[:, 1] = fp, fh
        return p, y

    def poses(self, t: float):
        from lurebot_sim.perception.scene import Pose2D

        out = self.base.poses(t)
        fp = self._fish_xy(t)
        fh, _ = self.base._heading(self._fish_xy, t)
        out["fish"] = Pose2D(float(fp[0]), float(fp[1]), float(fh))
        return out

    def fish_bend(self, t: float, chain):
        if self.resting(t):
            return np.zeros(chain.n_tail)
        return chain.shape(*self.base.fish_kick(float(self.fish_clock(t))))


def render_twin(look: str | None, seconds: float = 60.0, seed: int = 0, fps: float = 30.0, with_lure: bool = True,
                look_changes: dict | None = None):
    """Frames of the twin's top camera (fish + lure, :class:`RestingMotion`) with a measured look
    (``None``: the twin's own 512 px render), and the truth in pixels. ``with_lure=False`` moves the
    lure out of view (the fish's own contrast and length are then what a measurement sees).

    Returns ``(frames (T, H, W) uint8, truth_px (T, 2, 2) lure then fish, truth_heading (T, 2) image
    frame (x right, y up), resting (T,) bool of the fish, m_per_px)``.
    """
    import mujoco

    from lurebot_sim.perception.render import TOP_TRACKING, CameraRenderer
    from lurebot_sim.perception.scene import Pose2D, TwinScene, load_scene_model

    model = load_scene_model()
    scene, data = TwinScene(model), mujoco.MjData(model)
    settings = look_settings(look, seed=seed, changes=look_changes) if look else TOP_TRACKING
    motion = RestingMotion(seed=seed, lure_magnet_offset=scene.lure_magnet_offset)
    times = np.arange(int(round(seconds * fps))) / fps
    pos, yaw = motion.arrays(times)
    frames = np.empty((len(times), settings.height, settings.width), np.uint8)
    with CameraRenderer(model, "top", settings) as r:
        for k, t in enumerate(times):
            p = motion.poses(t)
            lure = p["lure"] if with_lure else Pose2D(50.0, 0.0, 0.0)
            scene.set(data, fish=p["fish"], lure=lure, robot=p["robot"], fish_bend=motion.fish_bend(t, scene.fish_chain))
            r.sync(data)
            frames[k] = r.finish(r.render_pinhole())
        k_mat = r.intrinsics()
        cam_z = float(r.camera_pose(data)[0][2])
    f = k_mat[0, 0]
    m_per_px = (cam_z - scene.fish_z) / f  # both animals' centres sit at the same height
    c = np.array([k_mat[0, 2], k_mat[1, 2]])
    truth = np.stack([c[0] + pos[:, :2, 0] / m_per_px, c[1] - pos[:, :2, 1] / m_per_px], axis=-1)
    return frames, truth, yaw[:, :2], motion.resting(times), m_per_px


# ------------------------------------------------------------------------------ tracker errors
def truth_stats(px: np.ndarray, heading: np.ndarray, merge_events: list[dict], truth: np.ndarray,
                truth_heading: np.ndarray, resting: np.ndarray, body_length_px: float) -> dict:
    """The error statistics of :mod:`lurebot_sim.perception.errorstats`, against the render's truth.

    ``px`` (T, N, 2) measured positions (NaN unmeasured), ``heading`` (T, N) world frame;
    ``truth`` / ``truth_heading`` likewise (identity i = animal i), ``resting`` (T, N) where the
    animal truly rests. Jitter at rest: RMS |tracked − true| over resting samples; heading:
    |tracked − true| over every measured sample; close passes found on the true distances
    (within one body length), merged as in ``errorstats.close_passes``.
    """
    from lurebot_sim.perception.errorstats import close_passes, heading_errors

    e = np.linalg.norm(px - truth, axis=2)
    ok = resting & np.isfinite(e)
    out = {"rest_samples": int(ok.sum())}
    if ok.any():
        j = float(np.sqrt(np.mean(e[ok] ** 2)))
        out.update(jitter_rms_px=j, jitter_rms_bl=j / body_length_px)
    out["heading"] = heading_errors(heading, truth_heading)
    out["close_passes"] = close_passes(truth, merge_events, body_length_px)
    return out


def track_frames(frames: np.ndarray, n_targets: int, fps: float, with_autoconfig: bool = False):
    """Track a (T, H, W) stack with the self-configured tracker, as ``lurebot-sim track`` does:
    returns measured positions (T, N, 2) px (NaN unmeasured), headings (T, N) world frame (NaN
    unmeasured), the merge log and the tracker's settings (and, ``with_autoconfig``, the
    :class:`~lurebot_sim.perception.autoconfig.AutoConfig` with its background and mask)."""
    from lurebot_sim.perception.autoconfig import autoconfigure, sample_frames
    from lurebot_sim.perception.tracker import Tracker

    sampled, first = sample_frames(iter(frames), len(frames))
    ac = autoconfigure(sampled, n_targets, first, fps=fps)
    tr = Tracker(ac.config, frames.shape[1:], mask=ac.mask)
    tr.set_background(ac.background)
    T = len(frames)
    pos = np.full((T, n_targets, 2), np.nan)
    head = np.full((T, n_targets), np.nan)
    for k in range(T):
        res = tr.update(frames[k])
        pos[k] = np.where(res.measured[:, None], res.positions, np.nan)
        head[k] = np.where(res.measured, res.headings, np.nan)
    if with_autoconfig:
        return pos, head, tr.finish(), ac.config, ac
    return pos, head, tr.finish(), ac.config


def tracked_shape_statistics(frames, pos, head, cfg, ac, fps) -> dict:
    """:func:`shape_statistics` of a stack tracked by :func:`track_frames` (its own background,
    threshold, mask and one animal's area)."""
    return shape_statistics(frames, pos, ac.background, float(cfg.background_margin), ac.mask,
                            float(cfg.single_area_px), float(cfg.body_length_px), fps, heading=head)


#: animals in the two recordings (their README)
ANIMALS = {"fasttrack_14": 14, "zebrafish_8": 8}


def compare(real: dict[str, str], seconds: float = 40.0, seed: int = 0,
            profiles: tuple[str, ...] = ("static", "full")) -> dict:
    """The error statistics (``errorstats.footage_statistics``) and the silhouettes' frame-to-frame
    statistics (:func:`shape_statistics`) of each real recording (``name -> video path``, names of
    :data:`MEASURED`) and of the twin rendered with that recording's look — ``"static"``: the look
    alone, ``"full"``: with :data:`SHAPE` — tracked the same way (self-configured); on the renders
    also against the truth. The silhouettes' statistics of the twin are those of its fish alone (a
    render with the lure out of view), as the recordings hold fish only."""
    from dataclasses import asdict

    from lurebot_sim.perception.errorstats import footage_statistics

    bad = sorted(set(profiles) - {"static", "full"})
    if bad:
        raise ValueError(f"unknown realism profile(s) {bad}; known: ['full', 'static']")
    out = {}
    for name, path in real.items():
        if name not in ANIMALS:
            raise ValueError(f"no animal count known for {name!r}; known: {sorted(ANIMALS)}")
        frames = read_gray_frames(path)
        fps = cv2.VideoCapture(str(path)).get(cv2.CAP_PROP_FPS) or 30.0
        pos, head, merges, cfg, ac = track_frames(frames, ANIMALS[name], fps, with_autoconfig=True)
        out[name] = {"real": footage_statistics(pos, head, merges, fps, float(cfg.body_length_px)),
                     "real_shape": tracked_shape_statistics(frames, pos, head, cfg, ac, fps),
                     "twin": {}, "twin_shape": {}, "twin_truth": {}, "look": {}}
        del frames
        for prof in profiles:
            look = name + (STATIC_SUFFIX if prof == "static" else "")
            # the silhouettes of the fish alone (the recordings hold fish only; the lure's rigid body
            # would be half the samples and set the tracker's threshold and one animal's area)
            rf, *_ = render_twin(look, seconds, seed, with_lure=False)
            pos, head, _, cfg, ac = track_frames(rf, 1, 30.0, with_autoconfig=True)
            out[name]["twin_shape"][prof] = tracked_shape_statistics(rf, pos, head, cfg, ac, 30.0)
            del rf
            # the fish with the lure: close passes, headings, the errors against the truth
            rf, truth, th, resting, _ = render_twin(look, seconds, seed)
            pos, head, merges, cfg, ac = track_frames(rf, 2, 30.0, with_autoconfig=True)
            body = float(cfg.body_length_px)
            out[name]["twin"][prof] = footage_statistics(pos, head, merges, 30.0, body, reference_heading=th)
            del rf
            rest = np.stack([np.zeros_like(resting), resting], axis=1)  # the lure never rests
            out[name]["twin_truth"][prof] = truth_stats(pos, head, merges, truth, th, rest, body)
            out[name]["look"][prof] = {k: v for k, v in asdict(look_of(look, seed)).items()}
    return out


def _ratio(a, sa, b, sb):
    """a / b with its SE from the two SEs (first-order: the relative errors add in quadrature)."""
    if a is None or b is None or not (np.isfinite(a) and np.isfinite(b)) or b == 0:
        return None, None
    r = a / b
    if sa is None or sb is None or not (np.isfinite(sa) and np.isfinite(sb)):
        return r, None
    return r, abs(r) * math.sqrt((sa / a) ** 2 + (sb / b) ** 2) if a else None


def comparison_rows(res: dict) -> list[tuple[str, str, dict]]:
    """(statistic, recording, {"real", "static", "full": (value, SE or None, samples or None)}) of
    :func:`compare`'s result (values in the table's units)."""
    def g(d, *keys):
        for k in keys:
            if isinstance(d, list) and isinstance(k, int) and k < len(d):
                d = d[k]
            elif isinstance(d, dict) and k in d:
                d = d[k]
            else:
                return None
        return d

    def speed(i, key, se_key):
        return lambda st, sh: (None if g(sh, "sigma_by_speed", i, key) is None else 100 * g(sh, "sigma_by_speed", i, key),
                               None if g(sh, "sigma_by_speed", i, se_key) is None else 100 * g(sh, "sigma_by_speed", i, se_key),
                               g(sh, "sigma_by_speed", i, "samples"))

    def binom(st, sh):
        p, n = g(st, "close_passes", "merged_rate"), g(st, "close_passes", "close_passes")
        if p is None or not n or not np.isfinite(p):
            return None, None, n
        return p, math.sqrt(max(p * (1 - p), 0.25 / n) / n), n  # floor: p(1−p) ≥ 1/(4n)

    def pct(fn):
        return lambda st, sh: (None if fn(st, sh) is None else 100 * fn(st, sh), None, None)

    n_cls = len(SPEED_CLASSES)
    # the silhouettes' rows (``sh``) are those of single-animal blobs: on the twin, its fish alone
    rows = [("centroid noise σ per frame, second differences, all samples (% BL)", speed(n_cls, "sigma_bl", "se_bl")),
            ("white measurement noise within it, all samples (% BL)", speed(n_cls, "white_bl", "white_se_bl"))]
    for i, (lo, hi) in enumerate(SPEED_CLASSES):
        label = f"{lo:g}–{hi:g}" if np.isfinite(hi) else f"≥ {lo:g}"
        rows.append((f"centroid noise σ, speed {label} BL/s (% BL)", speed(i, "sigma_bl", "se_bl")))
        rows.append((f"  white part, speed {label} BL/s (% BL)", speed(i, "white_bl", "white_se_bl")))
    rows += [("second differences along the motion (% BL)", pct(lambda st, sh: g(sh, "along_across_motion", "along_bl"))),
             ("second differences across the motion (% BL)", pct(lambda st, sh: g(sh, "along_across_motion", "across_bl"))),
             ("blob area change per frame, robust SD (%)",
              lambda st, sh: (None if g(sh, "area_change", "rel_sd") is None else 100 * g(sh, "area_change", "rel_sd"),
                              None if g(sh, "area_change", "se") is None else 100 * g(sh, "area_change", "se"),
                              g(sh, "area_change", "samples"))),
             ("edge profile 1 px outside the blob (of its core)", lambda st, sh: (g(sh, "edge_profile", "-1"), None, None)),
             ("edge profile 1 px inside the blob (of its core)", lambda st, sh: (g(sh, "edge_profile", "1"), None, None)),
             ("tail fifth of the body's contrast (of its core)", lambda st, sh: (g(sh, "axial_profile", 0), None, None)),
             ("noise spatial autocorrelation at 1 px", lambda st, sh: (g(sh, "noise_corr_lag1"), None, None)),
             ("heading vs motion (≥ 1 BL/s): median (°)", lambda st, sh: (g(st, "heading_vs_motion", "median_deg"), None,
                                                                          g(st, "heading_vs_motion", "samples"))),
             ("heading vs motion: p90 (°)", lambda st, sh: (g(st, "heading_vs_motion", "p90_deg"), None, None)),
             ("heading vs motion: flipped > 90° (%)",
              pct(lambda st, sh: g(st, "heading_vs_motion", "flipped_fraction"))),
             ("merged-blob rate per close pass", binom),
             ("body length (px, the tracker's own)", lambda st, sh: (g(st, "body_length_px"), None, None))]
    out = []
    for label, fn in rows:
        for name, r in res.items():
            cells = {"real": fn(r["real"], r["real_shape"])}
            for prof in r["twin"]:
                cells[prof] = fn(r["twin"][prof], r["twin_shape"][prof])
            out.append((label, name, cells))
    return out


def comparison_markdown(res: dict) -> str:
    """The render-vs-real table of :func:`compare`'s result: per recording, real | twin with its look
    alone | twin with the whole realism profile | full / real with its SE (and how many SEs from 1)."""
    def f(v, nd=2):
        return "n/a" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.{nd}f}"

    def cell(c):
        v, se, n = c
        txt = f(v)
        if se is not None and v is not None:
            txt += f" ± {f(se)}"
        if n is not None:
            txt += f" [{n}]"
        return txt

    lines = []
    for name in res:
        profs = list(res[name]["twin"])
        lines += [f"**{name}**", "", "| statistic | real | " + " | ".join(f"twin, {p}" for p in profs)
                  + " | ratio full / real (SEs from 1) |", "|---|---|" + "---|" * len(profs) + "---|"]
        for label, rec, cells in comparison_rows(res):
            if rec != name:
                continue
            row = f"| {label} | {cell(cells['real'])} | " + " | ".join(cell(cells[p]) for p in profs)
            if "full" in cells:
                r, se = _ratio(cells["full"][0], cells["full"][1], cells["real"][0], cells["real"][1])
                row += f" | {f(r)}" + (f" ± {f(se)} ({abs(r - 1) / se:.1f})" if se else "") + " |"
            else:
                row += " | |"
            lines.append(row)
        lines.append("")
    truth = ["Against the render's truth (twin only):", "",
             "| statistic | " + " | ".join(f"{n}, {p}" for n in res for p in res[n]["twin_truth"]) + " |",
             "|---|" + "---|" * sum(len(res[n]["twin_truth"]) for n in res)]
    trows = [("position error at rest, RMS (% BL) [samples]", lambda t: (t.get("jitter_rms_bl"), t.get("rest_samples")), 100),
             ("heading vs true heading: median (°)", lambda t: (t["heading"].get("median_deg"), None), 1),
             ("heading vs true heading: p90 (°)", lambda t: (t["heading"].get("p90_deg"), None), 1),
             ("heading vs true heading: flipped (%)", lambda t: (t["heading"].get("flipped_fraction"), None), 100),
             ("merged-blob rate per true close pass [passes]",
              lambda t: (t["close_passes"].get("merged_rate"), t["close_passes"].get("close_passes")), 1)]
    for label, fn, scale in trows:
        cells = []
        for n in res:
            for p, t in res[n]["twin_truth"].items():
                v, cnt = fn(t)
                cells.append(f(None if v is None else v * scale) + ("" if cnt is None else f" [{cnt}]"))
        truth.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n" + "\n".join(truth) + "\n"


# ------------------------------------------------------------------------------ the verb
#: Where the two real recordings lie in the shared data (its README says where they are published).
REAL_VIDEOS = {"zebrafish_8": "../shared/data/zebrafish_8/video.avi",
               "fasttrack_14": "../shared/data/fasttrack_14/frames.mkv"}


def configure(p) -> None:
    sub = p.add_subparsers(dest="what", required=True, metavar="WHAT")
    m = sub.add_parser("measure", prog=f"{p.prog} measure", help="background, texture, vignetting, noise, animal "
                       "contrast and length", description="background, texture, vignetting, noise, animal contrast "
                       "and length (measure.json in --out)")
    m.add_argument("video", nargs="+")
    m.add_argument("--max-frames", type=cliflags.count, default=None)
    cliflags.add_out(m, default="runs/realism/measure", what="folder for measure.json (one object per video)")
    c = sub.add_parser("compare", prog=f"{p.prog} compare", help="tracker error statistics on real footage and on "
                       "the twin with its look", description="tracker error statistics on real footage and on the "
                       "twin with its look (compare.json in --out)")
    c.add_argument("--zebrafish-8", default=None, metavar="VIDEO",
                   help=f"the zebrafish_8 recording (default: {REAL_VIDEOS['zebrafish_8']}, left out if absent)")
    c.add_argument("--fasttrack-14", default=None, metavar="VIDEO",
                   help=f"the fasttrack_14 recording (default: {REAL_VIDEOS['fasttrack_14']}, left out if absent)")
    c.add_argument("--seconds", type=cliflags.rendered("s"), default=40.0, help="length of each twin render")
    c.add_argument("--profiles", default="static,full",
                   help="realism profiles of the twin, comma-separated: static (the look alone), full")
    cliflags.add_out(c, default="runs/realism/compare", what="folder for compare.json")


def real_videos(given: dict[str, str | None]) -> dict[str, str]:
    """The recordings ``compare`` measures: each one given (its path must be a file: FileNotFoundError naming the
    flag) or else its default in the shared data, left out with a note when it is not there."""
    real = {}
    for name, path in given.items():
        flag = "--" + name.replace("_", "-")
        if path is not None:
            if not Path(path).is_file():
                raise FileNotFoundError(f"{flag} {path}: no such video file")
            real[name] = path
        elif Path(REAL_VIDEOS[name]).is_file():
            real[name] = REAL_VIDEOS[name]
        else:
            print(f"note: {name} left out: {REAL_VIDEOS[name]} is not there (give it with {flag})", flush=True)
    if not real:
        raise FileNotFoundError("neither recording was found (see ../shared/data/README.md)")
    return real


def run(a) -> int:
    out = {}
    if a.what == "compare":
        real = real_videos({"fasttrack_14": a.fasttrack_14, "zebrafish_8": a.zebrafish_8})
        profiles = tuple(p for p in a.profiles.split(",") if p)
        if not profiles:
            raise ValueError(f"--profiles {a.profiles!r}: name at least one of static, full")
        folder = cliflags.writable_dir(a.out)
        out = compare(real, a.seconds, profiles=profiles)
        print(comparison_markdown(out))
    else:
        folder = cliflags.writable_dir(a.out)
        for v in a.video:
            out[v] = measure(v, a.max_frames).to_dict()
            print(json.dumps(out[v], indent=1, default=float))
    (folder / f"{a.what}.json").write_text(json.dumps(out, indent=1, default=float))
    return 0
