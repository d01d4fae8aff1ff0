"""The top-camera tracker: BOBI's pipeline rebuilt with OpenCV, extended for N animals on any video.

grayscale → (light normalisation) → circular mask → inverse binary threshold →
MOG2 background learned over the first frames, then frozen → 3×3 elliptic
dilation → blobs filtered by area → centroid from moments → heading along the
blob's axis, head and tail told apart by the silhouette's third moment or (as
BOBI does) by Shi-Tomasi corners on a blob-sized region (fallback: the sign of
the motion) → identities by Hungarian assignment with cost
0.95·distance + 0.05·|heading difference|.

The tracker works in pixels and knows nothing of MuJoCo; a
:class:`~lurebot_sim.perception.calibration.TopCalibration` turns its pixels
into metres. Every fallback (a heading from motion, a split merged blob, a
coasted track, a normalised light change, a dropped frame) is counted in
:attr:`Tracker.counts`.

The defaults are BOBI's 512 px settings (the twin's preset). On other footage,
:func:`lurebot_sim.perception.autoconfig.autoconfigure` derives every pixel setting
from the video (arena, background, threshold, single-animal blob size, body length)
and switches on the N-animal machinery: merged blobs split by k-means on their
pixels (``split_method = "kmeans"``), predictions capped at ``max_predict_frames``,
re-linking of coasting tracks by a global assignment whose gate grows with the gap
(``relink_speed_px``), and an identity confidence per sample.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from lurebot_sim.angles import wrap_angle
from lurebot_sim.tables import Table, TableError, bounds, value

_BIG = 1e9


@dataclass
class TrackerConfig(Table):
    """Every value here is applied (BOBI declared MOG2 settings it never used).

    Pixel quantities refer to the 512×512 tracking stream.
    """

    #: number of individuals on the top camera (fish + lure)
    n_targets: int = value(2, 1)
    #: inverse binary threshold: pixels darker than this may be foreground (BOBI: 132;
    #: 256 = no absolute threshold, the background difference alone decides)
    threshold: int = value(132, 0, 256, "", "8-bit grey levels; 256 = no absolute threshold")
    #: frames over which MOG2 learns the background before it is frozen (BOBI: 100)
    learn_frames: int = value(100, 1)
    mog2_history: int = value(100)
    mog2_var_threshold: float = value(16.0)
    mog2_detect_shadows: bool = value(False)
    #: once frozen, a pixel is foreground only if it is this much darker than the background
    background_margin: int = value(30)
    #: "dark" animals on a light floor (BOBI, most set-ups) or "light" ones on a dark floor
    polarity: str = value("dark", choices=("dark", "light"))
    #: the arena mask: "circle" (``mask_radius_px`` about ``mask_centre_px``), "rectangle"
    #: (``mask_rect_px`` = x0, y0, x1, y1, inclusive pixel bounds) or "none" (the whole image)
    mask_shape: str = value("circle", choices=("circle", "rectangle", "none"))
    #: circular mask (pixels); ``None`` centre = image centre
    mask_radius_px: float = value(200.0, 0.0, unit="px", lo_open=True)
    mask_centre_px: tuple[float, float] | None = value(None, kind=tuple, size=2, optional=True)
    mask_rect_px: tuple[float, float, float, float] | None = value(None, kind=tuple, size=4, optional=True)
    dilate_px: int = value(3, 0)
    #: "pixels": centroid and shape moments of the undilated pixels of each blob;
    #: "contour": of the dilated contour (BOBI)
    centroid_from: str = value("pixels", choices=("pixels", "contour"))
    #: blob areas (px², after dilation) of one individual (BOBI: 15–350)
    min_area_px: float = value(15.0, 0.0, unit="px^2", lo_open=True)
    max_area_px: float = value(350.0, 0.0, unit="px^2", lo_open=True)
    #: blobs up to this many times ``max_area_px`` are kept as candidate merged blobs
    merged_area_factor: float = value(2.5, 1.0)
    #: how a blob holding several animals is split: "prediction" (each part at its track's
    #: prediction, shifted to the blob's centroid; BOBI preset, with the lure anchored) or
    #: "kmeans" (k-means on the blob's pixels, k from its area and the tracks claiming it)
    split_method: str = value("prediction", choices=("prediction", "kmeans"))
    #: area (px², undilated pixels) of one animal; "kmeans" needs it (k = round(area / this))
    single_area_px: float | None = value(None, 0.0, unit="px^2", kind=float, optional=True, lo_open=True)
    #: body length (px); sets the scale of the identity confidence (default: the match gate)
    body_length_px: float | None = value(None, 0.0, unit="px", kind=float, optional=True, lo_open=True)
    #: what tells head from tail: "skewness" (the silhouette's third moment along its axis: the
    #: narrow tail makes it negative towards the head) or "corners" (BOBI: Shi-Tomasi corners
    #: on the blob region, which crowd on the tail). Ambiguous cues fall back to the motion.
    heading_cue: str = value("skewness", choices=("skewness", "corners"))
    #: |third moment| / (second moment)^1.5 below this is ambiguous
    min_skewness: float = value(0.002)
    #: Shi-Tomasi corners on the blob region (BOBI: up to 5, quality 0.06)
    max_corners: int = value(5)
    corner_quality: float = value(0.06)
    corner_min_distance: float = value(2.0)
    #: the mean corner must lie at least this far (px) along the body axis to decide head vs tail
    corner_sign_min_px: float = value(1.0)
    #: below this speed (px/frame) the motion direction does not decide a heading
    min_motion_px: float = value(0.3)
    #: assignment cost = w_d·distance(px) + w_h·|heading difference|(rad)
    cost_distance_weight: float = value(0.95)
    cost_heading_weight: float = value(0.05)
    #: no assignment farther than this from a track's prediction (px)
    max_match_distance_px: float = value(30.0, 0.0, unit="px", lo_open=True)
    #: with a ``lure_hint`` (the robot's pose mapped into the image), the lure's (identity 0's) prediction is
    #: the hint plus the lure's offset from it, learnt on the frames where the lure was matched alone while
    #: anchored: offset <- (1 - g) offset + g (centroid - hint), g this gain (0: the hint itself, close to
    #: BOBI, which takes the blob nearest the robot). The lure trails its magnet by up to 3 cm before a slip;
    #: with the hint alone a fish passing nearer the robot then takes the lure's identity
    #: (docs/perception.md, "The lure's identity")
    lure_offset_gain: float = value(0.0, 0.0, 1.0)
    #: with ``lure_offset_gain``, a lure farther than this from the hint has slipped off its magnet (the
    #: magnet's capture radius, 3 cm in the default twin: docs/control.md): the hint does not place it (it
    #: is followed by its own motion) and its offset starts afresh (px)
    lure_offset_max_px: float = value(24.0, 0.0, unit="px", lo_open=True)
    #: a track keeps predicting through this many frames without a detection, then is lost
    max_coast_frames: int = value(30, 0)
    #: the constant-velocity prediction is extrapolated over at most this many frames
    #: (``None`` = no cap: BOBI preset); beyond, the track waits where the cap put it
    max_predict_frames: int | None = value(None, 0, kind=int, optional=True)
    #: re-linking: a coasting or lost track may take an unclaimed detection within
    #: ``max_match_distance_px + relink_speed_px × frames missed`` (global assignment;
    #: 0 = off, lost tracks then take the nearest free blob: BOBI preset)
    relink_speed_px: float = value(0.0, 0.0)
    #: a track that stops being measured within this distance (px) of a track measured in that frame is carried
    #: by it: until it is measured again the re-linking looks for it at the carrier's position, so that an animal
    #: hidden under another (a complete overlap) is looked for where it lies, not where its own capped prediction
    #: stopped, within ``max_match_distance_px`` of it while the carrier is measured (the gate is not widened with
    #: the frames missed); the matching and the splits keep its own prediction (``None`` = off)
    carry_hidden_px: float | None = value(None, 0.0, kind=float, unit="px", lo_open=True, optional=True)
    #: with re-linking on: a blob of an animal's size (at least 0.6 ``single_area_px``) that no track takes
    #: within its gate goes to the nearest waiting track within this distance (px) of where it is looked for,
    #: beyond the gate. With ``n_targets`` animals and every identity taken, such a blob is one of the waiting
    #: tracks' animals, which moved out of its gate while unseen or merged; left unclaimed, an animal in plain
    #: view goes untracked (``None``: off)
    relink_reach_px: float | None = value(None, 0.0, kind=float, unit="px", lo_open=True, optional=True)
    #: velocity smoothing factor (0..1, weight of the newest measurement)
    velocity_alpha: float = value(0.5, 0.0, 1.0, lo_open=True)
    #: "kmeans" split: while a track is merged its velocity is held and its next prediction
    #: starts from this weight × its dead-reckoned position + the rest × its k-means part
    merge_reckon_weight: float = value(0.75, 0.0, 1.0)
    #: rescale frames whose brightness differs from the background by more than this fraction
    normalise_light: bool = value(True)
    light_tolerance: float = value(0.03)
    #: frames whose brightness ratio leaves [1/x, x] are unusable (counted, not tracked)
    max_light_ratio: float = value(4.0, 1.0, lo_open=True)

    def __post_init__(self):
        super().__post_init__()
        if not self.min_area_px < self.max_area_px:
            raise TableError("min_area_px", f"must be below max_area_px = {self.max_area_px}; got {self.min_area_px}")
        r = self.mask_rect_px
        if self.mask_shape == "rectangle" and (r is None or not (r[0] < r[2] and r[1] < r[3])):
            raise TableError("mask_rect_px", f"mask_shape 'rectangle' needs [x0, y0, x1, y1] with x0 < x1, y0 < y1; "
                                             f"got {r!r}")
        if self.split_method == "kmeans" and self.single_area_px is None:
            raise TableError("single_area_px", "split_method 'kmeans' needs it > 0; got None")
        if self.relink_reach_px is not None and self.single_area_px is None:
            raise TableError("single_area_px", f"relink_reach_px = {self.relink_reach_px} needs it > 0 (a blob of an "
                                               "animal's size is re-linked beyond the gate); got None")

    @classmethod
    def from_dict(cls, d: dict, source: str | None = None) -> "TrackerConfig":
        """Settings from a plain dict (e.g. a JSON object, a ``[tracker]`` table): :meth:`from_table`, its errors
        naming ``source`` (a file name, say), the key and the value."""
        try:
            return cls.from_table(d)
        except TableError as exc:
            raise ValueError(f"{source + ': ' if source else ''}[tracker] {exc}") from None

    def to_dict(self) -> dict:
        return asdict(self)


def _check_type(key, value, annotation, where: str):
    """One setting checked by its field's bound, e.g. ``n_targets`` before the settings are complete."""
    try:
        return bounds(TrackerConfig)[key].check(key, value)
    except TableError as exc:
        raise ValueError(f"{where}[tracker] {exc}") from None


@dataclass
class Detection:
    """One blob (or one part of a split merged blob), in pixels."""

    centroid: np.ndarray
    area: float
    heading: float  # image-frame angle (u right, v down), radians; NaN if unknown
    axis: float  # body-axis angle mod π from the blob's moments, radians
    heading_from_shape: bool  # the silhouette (skewness or corners) decided head vs tail
    merged: bool = False
    #: (n, 2) pixel coordinates (u, v) of the undilated blob, kept for blobs that may hold several animals
    pixels: np.ndarray | None = None
    #: weight of each of ``pixels`` in the k-means split (its contrast to the background)
    weights: np.ndarray | None = None
    #: area of the undilated pixels (px²)
    pixel_area: float = float("nan")
    #: index of the blob this detection comes from (parts of one merged blob share it)
    group: int = -1
    #: the track whose predicted body this part of a split blob was cut along (-1: none)
    owner: int = -1


@dataclass
class Track:
    id: int
    position: np.ndarray
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))
    heading: float = np.nan
    last_frame: int = 0
    coasting: int = 0
    lost: bool = False
    max_predict: int | None = None
    #: body axis (mod π, image frame) of the last detection that was not part of a merged blob
    axis: float = np.nan

    #: through a merge, the dead-reckoned position the predictions start from (None: ``position``)
    reckoned: np.ndarray | None = None
    #: while unmeasured, the track it is hidden under (``TrackerConfig.carry_hidden_px``), else None
    carrier: int | None = None

    def predict(self, frame: int) -> np.ndarray:
        gap = frame - self.last_frame
        if self.max_predict is not None:
            gap = min(gap, self.max_predict)
        base = self.position if self.reckoned is None else self.reckoned
        return base + self.velocity * gap


@dataclass
class FrameResult:
    """The tracker's answer for one frame, per identity (pixels of the tracking stream).

    ``positions`` is NaN where an identity was not measured in this frame;
    ``predicted`` holds every identity's best estimate (measured or coasted).
    ``headings`` are world-frame angles (x right, y up) in radians.
    """

    frame: int
    positions: np.ndarray  # (N, 2)
    headings: np.ndarray  # (N,)
    predicted: np.ndarray  # (N, 2)
    measured: np.ndarray  # (N,) bool
    merged: np.ndarray  # (N,) bool
    n_blobs: int
    latency_s: float
    #: (N,) identity confidence in [0, 1] of each measured identity (NaN where not measured):
    #: 1 − exp(−margin / scale), margin = how much farther the next-best candidate is than the
    #: chosen one (either another detection for this track or another track for this detection),
    #: scale = half a body length; halved for a part of a split blob or a re-linked track
    identity_confidence: np.ndarray | None = None


_wrap = wrap_angle  # the project's one wrap, into [-pi, pi)


class Tracker:
    """Tracks ``config.n_targets`` individuals through a sequence of grayscale frames.

    Call :meth:`update` once per camera frame (``None`` = a dropped frame). Identity
    0 is the lure when a ``lure_hint`` (the robot's pose mapped into the top image)
    is given to :meth:`update`; the others are in order of first appearance.
    ``mask`` (uint8, nonzero = arena) overrides the config's mask shape.
    :attr:`merge_events` lists every merged-blob episode (identities, first and last
    frame, how it was split, the identities' confidence when they came apart).
    """

    def __init__(self, config: TrackerConfig | None = None, image_shape: tuple[int, int] = (512, 512),
                 mask: np.ndarray | None = None):
        self.config = config or TrackerConfig()
        self.image_shape = tuple(int(v) for v in image_shape[:2])
        c = self.config
        self._mog2 = cv2.createBackgroundSubtractorMOG2(
            history=c.mog2_history, varThreshold=c.mog2_var_threshold, detectShadows=c.mog2_detect_shadows)
        # The settings must be in effect (BOBI's bug: declared but never set).
        assert self._mog2.getHistory() == c.mog2_history
        h, w = self.image_shape
        if mask is not None:
            # e.g. the calibrated tank circle seen through the lens (TopCalibration.tank_mask)
            if mask.shape != (h, w):
                raise ValueError(f"mask of shape {mask.shape} does not match the image {(h, w)}")
            self.mask = np.where(mask > 0, 255, 0).astype(np.uint8)
        else:
            self.mask = arena_mask(c, (h, w))
        mask_idx = np.flatnonzero(self.mask.ravel())
        if mask_idx.size == 0:
            raise ValueError("the tracker's mask holds no pixel of the image (check mask_* settings)")
        # A sparse sample of tank pixels is enough to measure the brightness ratio.
        self._light_idx = mask_idx[:: max(1, mask_idx.size // 4000)]
        self._kernel = (cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (c.dilate_px, c.dilate_px))
                        if c.dilate_px > 1 else None)
        self.background: np.ndarray | None = None
        self._bg_level = np.nan
        self._learned = 0
        self.frame_index = -1
        self.last_gray: np.ndarray | None = None
        self.tracks: list[Track] = []
        self.counts: dict[str, int] = {
            "frames": 0, "dropped_frames": 0, "unusable_frames": 0, "light_normalised_frames": 0,
            "light_changes": 0, "heading_from_shape": 0, "heading_from_motion": 0,
            "heading_from_previous": 0, "heading_unknown": 0, "merged_blob_splits": 0,
            "merge_events": 0, "kmeans_parts": 0,
            "coasted_track_frames": 0, "lost_tracks": 0, "reacquired_tracks": 0, "relinked_tracks": 0,
            "rejected_blobs_area": 0, "unmatched_detections": 0, "lure_hint_ignored": 0,
        }
        if self.config.relink_reach_px is not None:  # counted only where it can happen (a twin's counts stay theirs)
            self.counts["relinked_beyond_gate"] = 0
        #: how often :meth:`update` was given ``regions``: tracked on them, or on the whole frame instead (a
        #: way of computing, not a fallback of the tracking: apart from :attr:`counts`, which it leaves as it was)
        self.region_counts = {"region_frames": 0, "region_fallback_frames": 0}
        self.merge_events: list[dict] = []
        self._open_merges: dict[frozenset, dict] = {}
        # the region path (:meth:`set_still`, ``update(regions=...)``): whether the still frame has no foreground,
        # the full-size foreground buffers (zero but in the regions written last) and those regions
        self._still_quiet = False
        self._roi_raw = self._roi_fg = None
        self._roi_written: list[tuple[int, int, int, int]] = []
        self._fg_regions = None
        self._last_gain = 1.0
        # running mean blob area of each identity (to weight the parts of a merged blob)
        self._track_area: dict[int, float] = {}
        self._conf: dict[int, float] = {}
        self._lure_offset = np.zeros(2)  # the lure's learnt offset from the hint (lure_offset_gain), px
        self._conf_scale = 0.5 * (c.body_length_px if c.body_length_px else c.max_match_distance_px / 2)

    # ------------------------------------------------------------------ public
    @property
    def frozen(self) -> bool:
        return self.background is not None

    def set_background(self, background: np.ndarray) -> None:
        """Freeze on a given background image (e.g. a recording of the empty tank, or the median of
        sampled frames) instead of learning one."""
        bg = self._gray(background)
        self.background = bg.copy()
        self._bg_level = float(np.median(bg.ravel()[self._light_idx]))
        self._learned = self.config.learn_frames

    def set_still(self, still: np.ndarray) -> bool:
        """The frame without the animals that every frame given ``regions`` in :meth:`update` equals outside
        them (e.g. a render of the scene without its moving bodies). Returns whether the region path is open:
        the still frame must hold no foreground pixel against the frozen background (each per-pixel step
        looks at one pixel, the dilation at its 3 × 3 neighbourhood, so a frame equal to the still frame
        outside the regions has its foreground inside them, grown by the dilation). Set the background first."""
        if not self.frozen:
            raise ValueError("set_still() needs a frozen background (set_background() first)")
        self._still_quiet = not np.any(self._pixel_foreground(self._gray(still)))
        return self._still_quiet

    def update(self, frame: np.ndarray | None, lure_hint: np.ndarray | None = None,
               regions: list[tuple[int, int, int, int]] | None = None) -> FrameResult:
        """Track one frame (uint8 grayscale, or BGR which is converted); ``None`` = dropped frame.

        ``regions``: boxes (x0, y0, x1, y1; x1, y1 exclusive) outside which ``frame`` equals the frame given to
        :meth:`set_still`: the per-pixel steps (background difference, thresholds, mask, dilation) and the
        contours then run on the boxes only, with the same blobs as on the whole image
        (tests/perception/test_cropped.py on rendered frames, test_tracker.py on drawn ones). Counted in :attr:`region_counts` (``region_frames``); the whole
        image is used (``region_fallback_frames``) while the background is not frozen, when the still frame held
        foreground, when the frame's light is normalised (a gain moves every pixel) or when two boxes,
        grown by the dilation, touch.
        """
        t0 = time.perf_counter()
        self.frame_index += 1
        self.counts["frames"] += 1
        n_blobs = 0
        matched: dict[int, Detection] = {}
        self._conf = {}
        if frame is None:
            self.counts["dropped_frames"] += 1
        else:
            gray = self._gray(frame)
            #: the frame as the tracker saw it (grey, polarity applied): for the appearance crops
            self.last_gray = gray
            fg = self._foreground(gray, regions)
            if fg is None:
                self.counts["unusable_frames"] += 1
            else:
                dets = self._detect(gray, fg, self._fg_regions)
                n_blobs = len(dets)
                matched = self._associate(dets, lure_hint)
        result = self._result(matched, n_blobs)
        result.latency_s = time.perf_counter() - t0
        return result

    def finish(self) -> list[dict]:
        """Close the merge episodes still open at the end of the video; returns :attr:`merge_events`."""
        for key in list(self._open_merges):
            self._close_merge(key, {})
        return self.merge_events

    # ---------------------------------------------------------------- stages
    def _gray(self, frame: np.ndarray) -> np.ndarray:
        frame = np.asarray(frame)
        if frame.shape[:2] != self.image_shape:
            raise ValueError(f"frame of shape {frame.shape} does not match the tracker's image {self.image_shape}")
        if frame.ndim == 3:
            frame = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY if frame.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
        if frame.dtype != np.uint8:
            raise ValueError(f"frames must be uint8; got {frame.dtype}")
        if self.config.polarity == "light":
            # light animals on a dark floor: the same pipeline on the negative image
            frame = cv2.bitwise_not(frame)
        return frame

    def _pixel_foreground(self, gray: np.ndarray) -> np.ndarray:
        """The frozen background's per-pixel test: darker than the threshold, darker than the background by
        more than the margin, inside the mask (``gray`` and the background of the same shape: a whole frame or
        the same box of both)."""
        return self._box_foreground(gray, self.background, self.mask)

    def _box_foreground(self, gray, background, mask) -> np.ndarray:
        c = self.config
        diff = cv2.subtract(background, gray)
        _, changed = cv2.threshold(diff, c.background_margin, 255, cv2.THRESH_BINARY)
        if c.threshold <= 255:
            _, dark = cv2.threshold(gray, c.threshold - 1, 255, cv2.THRESH_BINARY_INV)
            changed = cv2.bitwise_and(dark, changed)
        return cv2.bitwise_and(changed, mask)

    def _regions(self, regions) -> list[tuple[int, int, int, int]] | None:
        """The boxes grown by the dilation's reach and one pixel (a zero frame about every blob: its contour
        is the one the whole image gives), clipped to the image; None where they touch."""
        h, w = self.image_shape
        grow = (self._kernel.shape[0] // 2 if self._kernel is not None else 0) + 1
        out = []
        for x0, y0, x1, y1 in regions:
            x0, y0 = max(int(x0) - grow, 0), max(int(y0) - grow, 0)
            x1, y1 = min(int(x1) + grow, w), min(int(y1) + grow, h)
            if x1 > x0 and y1 > y0:
                out.append((x0, y0, x1, y1))
        for i, a in enumerate(out):
            for b in out[i + 1:]:
                if a[0] <= b[2] and b[0] <= a[2] and a[1] <= b[3] and b[1] <= a[3]:
                    return None
        return out

    def _foreground(self, gray: np.ndarray, regions=None) -> np.ndarray | None:
        c = self.config
        self._fg_regions = None
        normalised = False
        if self.frozen and c.normalise_light:
            # Fish cover < 1% of the tank, so the median ratio is the illumination ratio.
            level = float(np.median(gray.ravel()[self._light_idx]))
            gain = level / self._bg_level if self._bg_level > 0 else 1.0
            if not (1.0 / c.max_light_ratio <= gain <= c.max_light_ratio):
                return None
            if abs(gain / self._last_gain - 1.0) > c.light_tolerance:
                self.counts["light_changes"] += 1
            self._last_gain = gain
            if abs(gain - 1.0) > c.light_tolerance:
                self.counts["light_normalised_frames"] += 1
                gray = cv2.convertScaleAbs(gray, alpha=1.0 / gain)
                normalised = True
        if regions is not None:
            boxes = self._regions(regions) if (self.frozen and self._still_quiet and not normalised) else None
            if boxes is None:
                self.region_counts["region_fallback_frames"] += 1
            else:
                self.region_counts["region_frames"] += 1
                return self._region_foreground(gray, boxes)
        if not self.frozen:
            _, dark = cv2.threshold(gray, min(c.threshold, 256) - 1, 255, cv2.THRESH_BINARY_INV)
            self._mog2.apply(gray, learningRate=-1)
            self._learned += 1
            if self._learned >= c.learn_frames:
                self.background = self._mog2.getBackgroundImage()
                if self.background.ndim == 3:
                    self.background = cv2.cvtColor(self.background, cv2.COLOR_BGR2GRAY)
                self._bg_level = float(np.median(self.background.ravel()[self._light_idx]))
            # While MOG2 learns, its mask is unreliable (partial, fragmented fish in its first
            # frames): the dark pixels alone are used. A dim image (floor under the threshold)
            # therefore tracks nothing until the background is frozen (see docs/perception.md).
            fg = cv2.bitwise_and(dark, self.mask)
        else:
            # Frozen MOG2 ≡ a static background difference (and 100× cheaper than apply()).
            fg = self._pixel_foreground(gray)
        self._raw_fg = fg
        if self._kernel is not None:
            fg = cv2.dilate(fg, self._kernel)
        return fg

    def _region_foreground(self, gray: np.ndarray, boxes) -> np.ndarray:
        """:meth:`_foreground` of a frame whose foreground lies in ``boxes`` (:meth:`_regions`): the same
        steps on each box, in full-size buffers that are zero elsewhere. The dilation's border adds nothing
        (OpenCV's default border for a dilation is −∞), as the whole image's pixels beyond a box are zero."""
        if self._roi_raw is None:
            self._roi_raw = np.zeros(self.image_shape, np.uint8)
            self._roi_fg = np.zeros(self.image_shape, np.uint8) if self._kernel is not None else self._roi_raw
        raw, fg = self._roi_raw, self._roi_fg
        for x0, y0, x1, y1 in self._roi_written:
            raw[y0:y1, x0:x1] = 0
            fg[y0:y1, x0:x1] = 0
        for x0, y0, x1, y1 in boxes:
            box = self._box_foreground(gray[y0:y1, x0:x1], self.background[y0:y1, x0:x1], self.mask[y0:y1, x0:x1])
            raw[y0:y1, x0:x1] = box
            if self._kernel is not None:
                fg[y0:y1, x0:x1] = cv2.dilate(box, self._kernel)
        self._roi_written = boxes
        self._fg_regions = boxes
        self._raw_fg = raw
        return fg

    @staticmethod
    def _outer_contours(fg: np.ndarray, boxes=None) -> list[np.ndarray]:
        """The blobs' outer boundaries in ``fg``, in OpenCV's order for the whole image: by their first
        point in raster order, last first. With ``boxes`` (holding every blob with a zero frame about it),
        each box's contours, offset into the image, merged into that order."""
        # Two-level hierarchy: a blob inside the hole of another (a fish inside a dark ring the
        # mask let in) is still an outer boundary; holes themselves are skipped.
        if boxes is None:
            contours, hierarchy = cv2.findContours(fg, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
            return [cnt for i, cnt in enumerate(contours) if hierarchy[0][i][3] == -1]
        out = []
        for x0, y0, x1, y1 in boxes:
            contours, hierarchy = cv2.findContours(fg[y0:y1, x0:x1], cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE,
                                                   offset=(x0, y0))
            out.extend(cnt for i, cnt in enumerate(contours) if hierarchy[0][i][3] == -1)
        if len(boxes) > 1:
            out.sort(key=lambda cnt: (int(cnt[0, 0, 1]), int(cnt[0, 0, 0])), reverse=True)
        return out

    def _detect(self, gray: np.ndarray, fg: np.ndarray, boxes=None) -> list[Detection]:
        c = self.config
        dets = []
        # blobs this large may hold several animals: their pixels are kept for the k-means split
        keep_px = (c.single_area_px * 1.4) if c.split_method == "kmeans" else np.inf
        for cnt in self._outer_contours(fg, boxes):
            m = cv2.moments(cnt)
            area = m["m00"]
            if area < c.min_area_px or area > c.max_area_px * c.merged_area_factor:
                self.counts["rejected_blobs_area"] += 1
                continue
            pixels = weights = None
            if c.centroid_from == "pixels":
                # The dilation only joins fragments; the centroid and the shape come from the
                # undilated pixels, as dilating a tapering silhouette moves its centroid to the tail.
                x, y, w, h = cv2.boundingRect(cnt)
                blob = np.zeros((h, w), np.uint8)
                cv2.drawContours(blob, [cnt - (x, y)], -1, 255, -1)
                blob &= self._raw_fg[y:y + h, x:x + w]
                mp = cv2.moments(blob, binaryImage=True)
                if mp["m00"] > 0:
                    m = dict(mp)
                    m["m10"] += x * mp["m00"]
                    m["m01"] += y * mp["m00"]
                    if mp["m00"] >= keep_px:
                        vv, uu = np.nonzero(blob)
                        pixels = np.column_stack([uu + x, vv + y]).astype(float)
                        # contrast to the background: bodies weigh more than faint fins and tails
                        weights = (self.background[vv + y, uu + x].astype(float) - gray[vv + y, uu + x]
                                   if self.background is not None else np.ones(len(vv)))
            centroid = np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]])
            axis = 0.5 * np.arctan2(2 * m["mu11"], m["mu20"] - m["mu02"])
            if c.heading_cue == "corners":
                heading, from_corners = self._heading(gray, fg, cnt, centroid, axis)
            else:
                heading, from_corners = self._heading_skew(m, axis)
            dets.append(Detection(centroid, area, heading, axis, from_corners, pixels=pixels,
                                  pixel_area=float(m["m00"]),
                                  weights=None if weights is None else np.maximum(weights, 1.0)))
        return dets

    def _heading_skew(self, m: dict, axis: float) -> tuple[float, bool]:
        """Head direction from the third central moment along the body axis (NaN when ambiguous)."""
        c, s = np.cos(axis), np.sin(axis)
        m3 = c ** 3 * m["mu30"] + 3 * c * c * s * m["mu21"] + 3 * c * s * s * m["mu12"] + s ** 3 * m["mu03"]
        m2 = c * c * m["mu20"] + 2 * c * s * m["mu11"] + s * s * m["mu02"]
        if m2 <= 0:
            return np.nan, False
        skew = m3 / m2 ** 1.5
        if abs(skew) < self.config.min_skewness:
            return np.nan, False
        # The thin tail pulls the distribution's long side backwards: skew < 0 along the heading.
        return (axis if skew < 0 else axis + np.pi), True

    def _heading(self, gray, fg, cnt, centroid, axis) -> tuple[float, bool]:
        """Head direction (image frame) from the corners of the blob, or NaN when they do not decide."""
        c = self.config
        x, y, w, h = cv2.boundingRect(cnt)
        x0, y0 = max(x - 2, 0), max(y - 2, 0)
        x1, y1 = min(x + w + 2, gray.shape[1]), min(y + h + 2, gray.shape[0])
        roi = gray[y0:y1, x0:x1]
        corners = cv2.goodFeaturesToTrack(roi, c.max_corners, c.corner_quality, c.corner_min_distance,
                                          mask=fg[y0:y1, x0:x1])
        if corners is None or len(corners) == 0:
            return np.nan, False
        rel = corners.reshape(-1, 2) + (x0, y0) - centroid
        # Corners crowd on the tail fin's tips: the head is on the other side of the centroid.
        s = float(np.mean(rel @ np.array([np.cos(axis), np.sin(axis)])))
        if abs(s) < c.corner_sign_min_px:
            return np.nan, False
        return (axis + np.pi if s > 0 else axis), True

    def _split_merged(self, det: Detection, claims: list[int], preds: dict[int, np.ndarray],
                      anchored: set[int]) -> list[Detection]:
        """Split one merged blob among the tracks that claim it.

        Each part sits at its track's prediction, shifted so that the area-weighted
        mean of the parts is the blob's measured centroid (the one exact number a
        merged blob gives). Parts of ``anchored`` tracks (the lure, placed by the
        robot's bottom-camera pose) are not shifted.
        """
        areas = np.array([self._track_area.get(tid, det.area / len(claims)) for tid in claims])
        w = areas / areas.sum()
        p = np.array([preds[tid] for tid in claims])
        free = np.array([tid not in anchored for tid in claims])
        if not free.any():
            free[:] = True
        # Solve Σ w_i (p_i + δ·free_i) = centroid for the common shift δ of the free parts.
        delta = (det.centroid - w @ p) / w[free].sum()
        parts = []
        for k, tid in enumerate(claims):
            q = p[k] + (delta if free[k] else 0.0)
            parts.append(Detection(q, float(areas[k]), np.nan, det.axis, False, True))
        return parts

    def _split_kmeans(self, det: Detection, k: int, init: np.ndarray | None,
                      axes: np.ndarray | None = None, owners: list[int] | None = None) -> list[Detection]:
        """Split a blob holding ``k`` animals among ``k`` parts; each pixel weighs its contrast to
        the background (bodies more than faint fins and tails).

        With ``k`` claiming tracks (``init`` = their predictions, ``axes`` = their body axes
        before the merge), each pixel goes to the nearest predicted *body*: a segment one
        body length long through the prediction along the track's axis, re-centred on its
        pixels a few times (an elongated animal crossing another keeps its own pixels).
        Such a part belongs to the track it was cut for (``owner``). Without them: k-means
        (k-means++ seeds) on the pixel coordinates.
        """
        seeded = init is not None and len(init) == k
        pts = det.pixels
        wts = det.weights if det.weights is not None else np.ones(len(pts))
        c = self.config
        if init is not None and len(init) == k:
            centres = np.asarray(init, float).copy()
            half = 0.5 * (c.body_length_px if c.body_length_px else 2.0 * np.sqrt(c.single_area_px))
            ax = np.asarray(axes if axes is not None else np.full(k, np.nan), float)
            u = np.column_stack([np.cos(ax), np.sin(ax)])
            lengths = np.where(np.isfinite(ax), half, 0.0)
            u = np.nan_to_num(u)
            for _ in range(4):
                rel = pts[:, None, :] - centres[None]  # (n, k, 2)
                along = np.clip((rel * u[None]).sum(axis=2), -lengths, lengths)
                dist = np.linalg.norm(rel - along[..., None] * u[None], axis=2)
                lab = np.argmin(dist, axis=1)
                sw = np.bincount(lab, wts, minlength=k)
                new = np.column_stack([np.bincount(lab, wts * pts[:, 0], minlength=k),
                                       np.bincount(lab, wts * pts[:, 1], minlength=k)])
                new = np.where(sw[:, None] > 0, new / np.maximum(sw, 1e-12)[:, None], centres)
                if np.max(np.abs(new - centres)) < 1e-3:
                    break
                centres = new
        else:
            crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 0.05)
            cv2.setRNGSeed(max(self.frame_index, 0))
            _, lab, centres = cv2.kmeans(pts.astype(np.float32), k, None, crit, 3, cv2.KMEANS_PP_CENTERS)
            lab = lab.ravel()
        parts = []
        scale = det.area / max(len(pts), 1)  # dilated-contour area per undilated pixel
        for j in range(k):
            sel = lab == j
            q = pts[sel]
            if len(q) < 2:
                continue
            wq = wts[sel]
            cen = (q * wq[:, None]).sum(axis=0) / wq.sum()
            r = q - q.mean(axis=0)
            sxx, syy, sxy = (r[:, 0] ** 2).mean(), (r[:, 1] ** 2).mean(), (r[:, 0] * r[:, 1]).mean()
            axis = 0.5 * np.arctan2(2 * sxy, sxx - syy)
            parts.append(Detection(cen, float(len(q) * scale), np.nan, float(axis), False, True,
                                   pixel_area=float(len(q)),
                                   owner=owners[j] if (seeded and owners is not None) else -1))
        self.counts["kmeans_parts"] += len(parts)
        return parts

    def _claims(self, dets: list[Detection], preds: dict[int, np.ndarray]) -> list[list[int]]:
        """For each detection, the live tracks whose nearest detection (within the gate) it is."""
        gate = self.config.max_match_distance_px
        out = [[] for _ in dets]
        if not dets:
            return out
        cents = np.array([d.centroid for d in dets])
        for tid, p in preds.items():
            dist = np.linalg.norm(cents - p, axis=1)
            j = int(np.argmin(dist))
            if dist[j] < gate:
                out[j].append(tid)
        return out

    def _associate(self, dets: list[Detection], lure_hint) -> dict[int, Detection]:
        c = self.config
        f = self.frame_index
        live = [t for t in self.tracks if not t.lost]
        preds = {t.id: t.predict(f) for t in live}
        anchored: set[int] = set()
        if lure_hint is not None and any(t.id == 0 for t in live):
            hint = np.asarray(lure_hint, float)
            # The lure rides over the robot's magnet; after a slip it does not, and it is
            # followed by its own motion until the robot comes back under it.
            # With the offset learnt, the lure rides its magnet while the robot is within the capture radius of
            # the lure's own prediction; farther off it has slipped.
            learnt = c.lure_offset_gain > 0
            reach = min(c.max_match_distance_px, c.lure_offset_max_px) if learnt else c.max_match_distance_px
            if np.linalg.norm(hint - preds[0]) <= reach:
                preds[0] = hint + self._lure_offset if learnt else hint
                anchored.add(0)
            else:
                self.counts["lure_hint_ignored"] += 1
        if c.split_method == "kmeans":
            # A blob whose area holds several animals, or that several tracks claim, is split.
            claims = self._claims(dets, preds)
            by_id = {t.id: t for t in live}
            new_dets = []
            # Blobs of an animal's size that no track claims: an animal is there, so a blob that more tracks
            # claim than its area holds is not split for the extra tracks while such a blob is left (they
            # coast and re-link to it) — else two tracks sit on one animal and another is left untracked.
            spare = sum(1 for d, claim in zip(dets, claims) if not claim and d.pixel_area >= 0.6 * c.single_area_px)
            for g, (d, claim) in enumerate(zip(dets, claims)):
                k_area = int(round(d.pixel_area / c.single_area_px))
                k = max(k_area, len(claim)) if len(claim) >= 2 else k_area
                if spare and k > max(k_area, 1):
                    use = min(k - max(k_area, 1), spare)
                    k -= use
                    spare -= use
                k = min(k, c.n_targets)
                if k >= 2 and d.pixels is not None and len(d.pixels) >= 2 * k:
                    init = np.array([preds[t] for t in claim]) if len(claim) == k else None
                    axes = np.array([by_id[t].axis for t in claim]) if init is not None else None
                    parts = self._split_kmeans(d, k, init, axes, claim if init is not None else None)
                    if len(parts) >= 2:
                        self.counts["merged_blob_splits"] += 1
                        for p in parts:
                            p.group = g
                        new_dets.extend(parts)
                        continue
                d.group = g
                new_dets.append(d)
            dets = new_dets
        elif live and len(dets) < len(live):
            # A blob claimed by several tracks while fewer blobs than tracks are seen is a merged blob.
            new_dets = []
            for g, d in enumerate(dets):
                claim = [tid for tid, p in preds.items() if np.linalg.norm(p - d.centroid) < c.max_match_distance_px]
                nearest_elsewhere = [tid for tid in claim if
                                     min(np.linalg.norm(preds[tid] - e.centroid) for e in dets) <
                                     np.linalg.norm(preds[tid] - d.centroid) - 1e-9]
                claim = [tid for tid in claim if tid not in nearest_elsewhere]
                if len(claim) >= 2 and d.area > c.min_area_px * len(claim):
                    self.counts["merged_blob_splits"] += 1
                    parts = self._split_merged(d, claim, preds, anchored)
                    for p in parts:
                        p.group = g
                    new_dets.extend(parts)
                else:
                    d.group = g
                    new_dets.append(d)
            dets = new_dets
        matched: dict[int, Detection] = {}
        used = set()
        if live and dets:
            pm = np.array([preds[t.id] for t in live])
            cm = np.array([d.centroid for d in dets])
            dist_m = np.sqrt(((pm[:, None, :] - cm[None, :, :]) ** 2).sum(axis=2))
            th = np.array([t.heading for t in live])
            dhd = np.array([d.heading for d in dets])
            # track headings are stored in the image frame too; unknown headings cost nothing
            dh = np.abs(_wrap(dhd[None, :] - th[:, None]))
            dh = np.where(np.isfinite(dh), dh, 0.0)
            cost = np.where(dist_m <= c.max_match_distance_px,
                            c.cost_distance_weight * dist_m + c.cost_heading_weight * dh, _BIG)
            # a part cut along a track's predicted body is that track's
            row_of = {t.id: i for i, t in enumerate(live)}
            for j, d in enumerate(dets):
                if d.owner >= 0 and d.owner in row_of:
                    i = row_of[d.owner]
                    cost[:, j] = _BIG
                    cost[i, :] = _BIG
                    cost[i, j] = 0.0
            rows, cols = linear_sum_assignment(cost)
            for i, j in zip(rows, cols):
                if cost[i, j] < _BIG:
                    matched[live[i].id] = dets[j]
                    used.add(j)
                    # identity confidence: margin to the next-best candidate of either side
                    alt = min(np.min(np.delete(dist_m[i], j), initial=np.inf),
                              np.min(np.delete(dist_m[:, j], i), initial=np.inf))
                    margin = max(alt - dist_m[i, j], 0.0)
                    conf = 1.0 - np.exp(-margin / self._conf_scale) if np.isfinite(margin) else 1.0
                    self._conf[live[i].id] = conf * (0.5 if dets[j].merged else 1.0)
        free = [d for j, d in enumerate(dets) if j not in used]
        # New or re-acquired identities from detections nobody claimed. With a lure hint,
        # identity 0 goes to the free blob nearest the hint (if within the gate), never to another.
        hint = None if lure_hint is None else np.asarray(lure_hint, float)
        need_lure = hint is not None and not any(t.id == 0 and not t.lost for t in self.tracks)
        if need_lure and free:
            j = int(np.argmin([np.linalg.norm(d.centroid - hint) for d in free]))
            lost_lure = any(t.id == 0 for t in self.tracks)
            # A new lure identity must start under the robot; a lost one takes the blob that no
            # fish claimed (there is one lure), nearest the robot, wherever it is.
            if lost_lure or np.linalg.norm(free[j].centroid - hint) <= c.max_match_distance_px:
                d = free.pop(j)
                old = [t for t in self.tracks if t.id == 0]
                if old:
                    t = old[0]
                    t.lost, t.velocity = False, np.zeros(2)
                    self.counts["reacquired_tracks"] += 1
                else:
                    t = Track(0, d.centroid.copy(), last_frame=f, max_predict=c.max_predict_frames)
                    self.tracks.append(t)
                matched[0] = d
                self._conf[0] = 0.5
        if c.relink_speed_px > 0 and free:
            free = self._relink(free, matched, hint)
        for d in sorted(free, key=lambda d: -d.area):
            lost = [t for t in self.tracks if t.lost and not (hint is not None and t.id == 0)]
            taken = {t.id for t in self.tracks}
            # identity 0 stays free for the lure while a hint says where the lure is
            first = 1 if hint is not None else 0
            ids = [i for i in range(first, c.n_targets) if i not in taken]
            if ids:
                t = Track(ids[0], d.centroid.copy(), last_frame=f, max_predict=c.max_predict_frames)
                self.tracks.append(t)
                matched[t.id] = d
                self._conf[t.id] = 1.0
            elif lost and c.relink_speed_px == 0:
                t = min(lost, key=lambda t: np.linalg.norm(t.position - d.centroid))
                t.lost, t.velocity = False, np.zeros(2)
                self.counts["reacquired_tracks"] += 1
                matched[t.id] = d
                self._conf[t.id] = 0.0
            else:
                self.counts["unmatched_detections"] += 1
        if c.lure_offset_gain > 0 and hint is not None:
            # The offset is learnt while the lure rides its magnet and is seen alone; a slip, a merge or a new
            # lure identity starts it afresh.
            d = matched.get(0)
            if 0 not in anchored or d is None:
                self._lure_offset = np.zeros(2)
            elif not d.merged and d.owner < 0:
                off = d.centroid - hint
                g = c.lure_offset_gain
                self._lure_offset = (np.zeros(2) if np.linalg.norm(off) > c.lure_offset_max_px
                                     else (1 - g) * self._lure_offset + g * off)
        return matched

    def _carrier_of(self, t: Track, matched: dict[int, Detection]) -> int | None:
        """The track measured now nearest to where ``t`` was last measured, within ``carry_hidden_px``."""
        best, best_d = None, self.config.carry_hidden_px
        for tid, d in matched.items():
            if tid != t.id:
                dist = float(np.linalg.norm(d.centroid - t.position))
                if dist <= best_d:
                    best, best_d = tid, dist
        return best

    def _predict(self, t: Track, frame: int) -> np.ndarray:
        """Where the re-linking looks for ``t``: its carrier's prediction while it is carried (and the carrier is
        neither lost nor carried), else its own constant-velocity prediction."""
        if t.carrier is not None:
            c = next((u for u in self.tracks if u.id == t.carrier), None)
            if c is not None and not c.lost and c.carrier is None:
                return c.predict(frame)
        return t.predict(frame)

    def _relink(self, free: list[Detection], matched: dict[int, Detection], hint) -> list[Detection]:
        """Re-link unmatched tracks (coasting or lost) to free detections by one global assignment;
        the gate grows with the frames a track has missed. Returns the detections left free."""
        c = self.config
        f = self.frame_index
        waiting = [t for t in self.tracks if t.id not in matched and not (hint is not None and t.id == 0)]
        if not waiting:
            return free
        cost = np.full((len(waiting), len(free)), _BIG)
        for i, t in enumerate(waiting):
            gap = f - t.last_frame
            gate = c.max_match_distance_px + c.relink_speed_px * gap
            if t.carrier is not None and t.carrier in matched:
                # carried by a track measured now, it lies under it: it comes out beside it, the gate not widened
                gate = c.max_match_distance_px
            p = self._predict(t, f)
            for j, d in enumerate(free):
                dist = float(np.linalg.norm(p - d.centroid))
                if dist <= gate:
                    cost[i, j] = dist
        rows, cols = linear_sum_assignment(cost)
        used = set()
        for i, j in zip(rows, cols):
            if cost[i, j] >= _BIG:
                continue
            t = waiting[i]
            gate = c.max_match_distance_px + c.relink_speed_px * (f - t.last_frame)
            self._relinked(t, free[j], matched, 0.5 * (1.0 - cost[i, j] / gate), "relinked_tracks")
            used.add(j)
        free = [d for j, d in enumerate(free) if j not in used]
        return self._relink_beyond_gate(free, matched, hint) if c.relink_reach_px is not None else free

    def _relink_beyond_gate(self, free: list[Detection], matched: dict[int, Detection], hint) -> list[Detection]:
        """The blobs of an animal's size left free to the waiting tracks within ``TrackerConfig.relink_reach_px``
        (one global assignment); the identity confidence of such a link is 0."""
        c = self.config
        f = self.frame_index
        big = [j for j, d in enumerate(free) if d.pixel_area >= 0.6 * c.single_area_px]
        waiting = [t for t in self.tracks if t.id not in matched and not (hint is not None and t.id == 0)]
        if not big or not waiting:
            return free
        cost = np.array([[float(np.linalg.norm(self._predict(t, f) - free[j].centroid)) for j in big]
                         for t in waiting])
        cost = np.where(cost <= c.relink_reach_px, cost, _BIG)
        used = set()
        for i, j in zip(*linear_sum_assignment(cost)):
            if cost[i, j] >= _BIG:
                continue
            self._relinked(waiting[i], free[big[j]], matched, 0.0, "relinked_beyond_gate")
            used.add(big[j])
        return [d for j, d in enumerate(free) if j not in used]

    def _relinked(self, t: Track, d: Detection, matched: dict[int, Detection], confidence: float, count: str):
        """``t`` re-linked to ``d``: measured again from rest, with ``confidence``, counted under ``count``."""
        if t.lost:
            self.counts["reacquired_tracks"] += 1
        t.lost = False
        t.velocity = np.zeros(2)
        self.counts[count] += 1
        matched[t.id] = d
        self._conf[t.id] = confidence

    def _result(self, matched: dict[int, Detection], n_blobs: int) -> FrameResult:
        c = self.config
        f = self.frame_index
        n = c.n_targets
        pos = np.full((n, 2), np.nan)
        pred = np.full((n, 2), np.nan)
        head = np.full(n, np.nan)
        conf = np.full(n, np.nan)
        measured = np.zeros(n, bool)
        merged = np.zeros(n, bool)
        for t in self.tracks:
            d = matched.get(t.id)
            if d is not None:
                # k-means parts of a merged blob lag behind the animals (each part is pulled
                # towards the blob's centre): through a merge the velocity is held
                hold = d.merged and c.split_method == "kmeans"
                if not t.lost and f > t.last_frame and not hold:
                    v = (d.centroid - t.position) / (f - t.last_frame)
                    t.velocity = c.velocity_alpha * v + (1 - c.velocity_alpha) * t.velocity
                if hold and not t.lost:
                    # the next prediction starts between the dead-reckoned and the measured part
                    wr = c.merge_reckon_weight
                    t.reckoned = wr * t.predict(f) + (1 - wr) * d.centroid
                else:
                    t.reckoned = None
                t.position = d.centroid.copy()
                t.last_frame, t.coasting, t.carrier = f, 0, None
                t.heading = self._resolve_heading(t, d)
                pos[t.id] = t.position
                measured[t.id] = True
                conf[t.id] = self._conf.get(t.id, np.nan)
                if not d.merged:
                    t.axis = d.axis
                    a0 = self._track_area.get(t.id, d.area)
                    self._track_area[t.id] = 0.9 * a0 + 0.1 * d.area
                merged[t.id] = d.merged
            elif not t.lost:
                t.coasting += 1
                self.counts["coasted_track_frames"] += 1
                if t.coasting == 1 and c.carry_hidden_px is not None:
                    t.carrier = self._carrier_of(t, matched)
                if t.coasting > c.max_coast_frames:
                    t.lost = True
                    self.counts["lost_tracks"] += 1
            if not t.lost:
                pred[t.id] = t.predict(f)
            # image frame (v down) → world frame (y up): the angle flips sign
            head[t.id] = -t.heading if np.isfinite(t.heading) else np.nan
        self._log_merges(matched, conf)
        return FrameResult(f, pos, _wrap(head), pred, measured, merged, n_blobs, 0.0, conf)

    def _log_merges(self, matched: dict[int, Detection], conf: np.ndarray) -> None:
        groups: dict[int, list[int]] = {}
        for tid, d in matched.items():
            if d.merged:
                groups.setdefault(d.group, []).append(tid)
        now = {frozenset(ids) for ids in groups.values() if len(ids) >= 2}
        for key in list(self._open_merges):
            if key not in now:
                self._close_merge(key, conf)
        for key in now:
            ev = self._open_merges.get(key)
            if ev is None:
                self.counts["merge_events"] += 1
                self._open_merges[key] = {"ids": sorted(key), "first_frame": self.frame_index,
                                          "last_frame": self.frame_index, "split": self.config.split_method}
            else:
                ev["last_frame"] = self.frame_index

    def _close_merge(self, key, conf) -> None:
        ev = self._open_merges.pop(key)
        ev["frames"] = ev["last_frame"] - ev["first_frame"] + 1
        # the identities' confidence on the first frame after the merge (NaN: not measured then)
        ev["exit_confidence"] = {int(i): (float(conf[i]) if len(conf) else float("nan")) for i in ev["ids"]}
        self.merge_events.append(ev)

    def _resolve_heading(self, t: Track, d: Detection) -> float:
        c = self.config
        if d.heading_from_shape and np.isfinite(d.heading):
            self.counts["heading_from_shape"] += 1
            return float(d.heading)
        # Fallback: the blob's axis, pointed along the motion, else along the previous heading.
        speed = float(np.hypot(*t.velocity))
        if speed > c.min_motion_px:
            ref = float(np.arctan2(t.velocity[1], t.velocity[0]))
            self.counts["heading_from_motion"] += 1
        elif np.isfinite(t.heading):
            ref = t.heading
            self.counts["heading_from_previous"] += 1
        else:
            self.counts["heading_unknown"] += 1
            return np.nan
        h = d.axis if abs(_wrap(d.axis - ref)) <= np.pi / 2 else d.axis + np.pi
        return float(_wrap(h))


def arena_mask(config: TrackerConfig, image_shape: tuple[int, int]) -> np.ndarray:
    """The uint8 arena mask (255 inside) that ``config``'s ``mask_*`` settings describe."""
    c = config
    h, w = image_shape
    mask = np.zeros((h, w), np.uint8)
    if c.mask_shape == "none":
        mask[:] = 255
    elif c.mask_shape == "rectangle":
        x0, y0, x1, y1 = (int(round(v)) for v in c.mask_rect_px)
        mask[max(y0, 0):max(y1 + 1, 0), max(x0, 0):max(x1 + 1, 0)] = 255
    else:
        centre = c.mask_centre_px if c.mask_centre_px is not None else (w / 2 - 0.5, h / 2 - 0.5)
        cv2.circle(mask, (int(round(centre[0] * 16)), int(round(centre[1] * 16))),
                   int(round(c.mask_radius_px * 16)), 255, -1, cv2.LINE_8, 4)
    return mask
