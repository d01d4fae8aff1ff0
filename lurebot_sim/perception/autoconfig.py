"""Tracker settings derived from the video itself: arena, background, threshold, animal size.

``autoconfigure(frames, n_targets)`` looks at frames sampled evenly through a
recording and returns an :class:`AutoConfig`: a :class:`TrackerConfig` whose every
pixel setting is either derived here or given by the user (``overrides``), the
background image, the arena mask, and a record of what was chosen and why
(``report``: value and origin of each setting, the measurements behind them).

1. **Background**: the per-pixel median of the sampled frames (animals that move
   are in no pixel more than half the time), frozen for the whole video.
2. **Polarity**: animals darker than the floor if the frames' largest departures
   from the background are darker (the 99.9th percentile of each sign).
3. **Noise and threshold**: the noise σ of the background difference (1.4826 × MAD);
   the threshold is Otsu's on the difference pixels above 4σ (animal pixels against
   the tail of the noise), never under 4σ.
4. **Arena**: Otsu on the background splits floor from surround. If the surround is
   not clearly darker (mean under 60 % of the floor's) or the floor covers ≥ 97 % of
   the image, the arena is the whole image ("none"); otherwise the largest floor
   region is a "circle" when it fills ≥ 90 % of its enclosing circle, else a
   "rectangle" (its bounding box) when it fills ≥ 85 % of it, else "none".
5. **Single-animal blob**: blob areas in the sampled frames; the frames that show
   exactly ``n_targets`` blobs give the median area of one animal (else, counted, the
   ``n_targets`` largest blobs of each frame). Body length = √12 × the major-axis SD
   of the blobs of about that size (a uniform rod of length L has SD L/√12).
6. **Motion scale**: the nearest-blob displacement between consecutive frames at the
   start of the video (99th percentile) sets the matching gate and the re-link speed.

Every derived value and the measurement it came from go into ``report``; the
settings JSON written next to the tracks (:func:`settings_json`) can be edited and
passed back (``--tracker FILE``): the values it holds are then overrides.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from pathlib import Path

import cv2
import numpy as np

from lurebot_sim.perception.tracker import TrackerConfig, arena_mask

SETTINGS_FORMAT = "lurebot-sim tracker settings v1"
#: a blob no track takes within its gate goes to a waiting track this many body lengths from it at most
#: (``TrackerConfig.relink_reach_px``; docs/perception.md, "Re-linking")
RELINK_REACH_BODY_LENGTHS = 6.0

#: settings that are derived from the video (the rest keep their defaults unless overridden)
DERIVED = ("polarity", "threshold", "background_margin", "mask_shape", "mask_centre_px", "mask_radius_px",
           "mask_rect_px", "dilate_px", "min_area_px", "max_area_px", "merged_area_factor", "single_area_px",
           "body_length_px", "max_match_distance_px", "relink_speed_px", "carry_hidden_px", "relink_reach_px",
           "max_coast_frames",
           "max_predict_frames", "min_motion_px", "corner_min_distance", "corner_sign_min_px", "split_method",
           "velocity_alpha", "learn_frames")


@dataclass
class AutoConfig:
    config: TrackerConfig
    background: np.ndarray  # uint8 grayscale, as the tracker sees it (before any polarity flip)
    mask: np.ndarray  # uint8, 255 = arena
    report: dict

    def settings_json(self) -> dict:
        return settings_json(self.config, self.report)


def settings_json(config: TrackerConfig, report: dict) -> dict:
    """The editable record: every tracker setting, and where each came from."""
    return {"format": SETTINGS_FORMAT, "settings": config.to_dict(),
            "origin": report.get("origin", {}), "measured": report.get("measured", {})}


def load_settings(path) -> dict:
    """Tracker settings from a JSON file: either the record :func:`settings_json` writes (its
    ``settings`` object) or a plain object of :class:`TrackerConfig` fields. Errors name the file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the tracker settings ({exc.strerror})") from None
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno}, column {exc.colno})") from None
    if not isinstance(obj, dict):
        raise ValueError(f"{path}: tracker settings must be a JSON object; got {type(obj).__name__}")
    if "settings" in obj or "format" in obj:
        if obj.get("format") not in (None, SETTINGS_FORMAT):
            raise ValueError(f"{path}: key 'format' is {obj.get('format')!r}; expected {SETTINGS_FORMAT!r}")
        obj = obj.get("settings", {})
        if not isinstance(obj, dict):
            raise ValueError(f"{path}: key 'settings' must be a JSON object; got {type(obj).__name__}")
    obj = dict(obj)
    preset = obj.pop("preset", None)
    if preset is not None and preset != "bobi":
        raise ValueError(f"{path}: key 'preset' must be 'bobi' (BOBI's 512 px settings); got {preset!r}")
    # type and range checks, naming the file and the key
    TrackerConfig.from_dict(_with_required(obj), source=str(path))
    return obj if preset is None else {**obj, "preset": preset}


def _with_required(d: dict) -> dict:
    # a partial file is checked as overrides: fill what a lone check needs to construct a config
    d = dict(d)
    if d.get("split_method") == "kmeans" and d.get("single_area_px") is None:
        d["single_area_px"] = 1.0
    if d.get("mask_shape") == "rectangle" and d.get("mask_rect_px") is None:
        d["mask_rect_px"] = (0, 0, 1, 1)
    return d


def sample_frames(frames, n_frames: int | None = None, n_sample: int = 60, n_consecutive: int = 30):
    """Evenly spaced grayscale frames of an iterable (``n_frames`` = its length when known) and
    the first ``n_consecutive`` frames; reads the iterable once."""
    step = max(1, (n_frames or n_sample) // n_sample)
    sampled, first = [], []
    for k, f in enumerate(frames):
        if f is None:
            continue
        g = cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) if f.ndim == 3 else f
        if k < n_consecutive:
            first.append(g)
        if k % step == 0:
            sampled.append(g)
    return sampled, first


def _otsu(values: np.ndarray) -> float:
    v = np.clip(np.asarray(values), 0, 255).astype(np.uint8).reshape(-1, 1)
    th, _ = cv2.threshold(v, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return float(th)


def find_arena(background: np.ndarray) -> dict:
    """The arena in a (polarity-normalised: floor light) background image: circle, rectangle or none."""
    h, w = background.shape
    th = _otsu(background)
    floor = background > th
    light = float(background[floor].mean()) if floor.any() else 0.0
    dark = float(background[~floor].mean()) if (~floor).any() else light
    out = {"otsu": th, "floor_level": light, "surround_level": dark}
    if floor.mean() >= 0.97 or dark > 0.6 * light:
        return {**out, "shape": "none", "reason": "no clearly darker surround" if dark > 0.6 * light
                else "floor fills the image"}
    n, lab, st, _ = cv2.connectedComponentsWithStats(floor.astype(np.uint8))
    k = 1 + int(np.argmax(st[1:, cv2.CC_STAT_AREA]))
    region = (lab == k).astype(np.uint8)
    area = float(st[k, cv2.CC_STAT_AREA])
    cnts, _ = cv2.findContours(region, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cnt = max(cnts, key=cv2.contourArea)
    (cx, cy), r = cv2.minEnclosingCircle(cnt)
    circle_fill = area / (np.pi * r * r)
    x, y, bw, bh = cv2.boundingRect(cnt)
    rect_fill = area / float(bw * bh)
    out.update({"circle_fill": circle_fill, "rectangle_fill": rect_fill, "region_fraction": area / (h * w)})
    if circle_fill >= 0.9:
        # least-squares circle through the boundary: the enclosing circle is pulled out by spurs
        pts = cnt.reshape(-1, 2).astype(float)
        a = np.column_stack([2 * pts, np.ones(len(pts))])
        sol, *_ = np.linalg.lstsq(a, (pts ** 2).sum(axis=1), rcond=None)
        cx, cy = sol[0], sol[1]
        r = float(np.sqrt(sol[2] + cx * cx + cy * cy))
        return {**out, "shape": "circle", "centre_px": [float(cx), float(cy)], "radius_px": r}
    if rect_fill >= 0.85:
        return {**out, "shape": "rectangle", "rect_px": [float(x), float(y), float(x + bw - 1), float(y + bh - 1)]}
    return {**out, "shape": "none", "reason": "floor region neither circle- nor rectangle-shaped"}


def _blobs(diff: np.ndarray, margin: float, mask: np.ndarray, dilate: int, min_area: float):
    fg = ((diff > margin) & (mask > 0)).astype(np.uint8)
    if dilate > 1:
        fgd = cv2.dilate(fg, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (dilate, dilate)))
    else:
        fgd = fg
    n, lab, st, cen = cv2.connectedComponentsWithStats(fgd)
    out = []
    for k in range(1, n):
        x, y, w, h = st[k, :4]
        if st[k, cv2.CC_STAT_AREA] < min_area:
            continue
        sel = (lab[y:y + h, x:x + w] == k) & (fg[y:y + h, x:x + w] > 0)
        a = float(sel.sum())
        if a < min_area:
            continue
        vv, uu = np.nonzero(sel)
        vv, uu = vv + y, uu + x
        cov = np.cov(np.vstack([uu, vv])) if a >= 3 else np.zeros((2, 2))
        major = float(np.sqrt(max(np.linalg.eigvalsh(cov)[-1], 0.0)))
        out.append((a, major, float(uu.mean()), float(vv.mean())))
    return out


class NoAnimalsError(ValueError):
    """The video shows no animal to track, or fewer than the count asked for (the message says what was found)."""


def autoconfigure(sampled: list[np.ndarray], n_targets: int, consecutive: list[np.ndarray] | None = None,
                  overrides: dict | None = None, fps: float = 30.0, source: str | None = None,
                  video: str | None = None, carry_hidden: bool = True) -> AutoConfig:
    """Derive the tracker's settings from ``sampled`` grayscale frames (see the module docstring).

    Parameters
    ----------
    sampled, consecutive : list of ndarray
        Grayscale frames spread through the video, and its first consecutive frames.
    n_targets : int
        The number of animals in view.
    overrides : dict, optional
        :class:`TrackerConfig` fields that win over derived values; ``source`` names
        where they came from in error messages.
    video : str, optional
        The video's name, for error messages.

    Raises
    ------
    NoAnimalsError
        When the sampled frames show no animal (a blank or uniform video: in most
        sampled frames nothing departs from the background), or at most fewer animals
        than ``n_targets`` in every sampled frame (counted by blob area, so touching
        animals count as several); both name ``video`` and say what was found.
    ValueError
        Fewer than 3 frames, or a bad override.
    """
    vname = video or source or "video"
    if n_targets < 1:
        raise ValueError(f"{vname}: n_targets must be >= 1; got {n_targets}")
    if len(sampled) < 3:
        raise ValueError(f"{vname}: need at least 3 frames to build a background; got {len(sampled)} "
                         "(a still image or a video this short cannot be tracked)")
    overrides = dict(overrides or {})
    overrides.pop("n_targets", None)  # the count is an input, not a setting to override
    known = {f.name for f in fields(TrackerConfig)}
    bad = sorted(set(overrides) - known)
    if bad:
        where = f"{source}: " if source else ""
        raise ValueError(f"{where}unknown tracker setting(s) {bad}; known: {sorted(known)}")
    counts: dict[str, int] = {}
    stack = np.stack(sampled)
    background = np.median(stack, axis=0).astype(np.uint8)
    signed = stack.astype(np.int16) - background[None].astype(np.int16)
    dark_tail = float(np.percentile(-signed[:, ::2, ::2], 99.9))
    light_tail = float(np.percentile(signed[:, ::2, ::2], 99.9))
    polarity = overrides.get("polarity", "dark" if dark_tail >= light_tail else "light")
    bg = background if polarity == "dark" else cv2.bitwise_not(background)
    diff = np.clip(-signed if polarity == "dark" else signed, 0, 255).astype(np.uint8)
    mad = float(np.median(np.abs(signed[:, ::2, ::2])))
    sigma = max(1.4826 * mad, 0.5)
    above = diff[diff > 4 * sigma]
    margin = max(_otsu(above), 4 * sigma) if above.size > 100 else 4 * sigma
    if above.size <= 100:
        counts["threshold_from_noise_only"] = 1
    margin = float(overrides.get("background_margin", margin))

    arena = find_arena(bg)
    shape = overrides.get("mask_shape", arena["shape"])
    h, w = background.shape
    arena_cfg = {"mask_shape": shape}
    if shape == "circle":
        arena_cfg["mask_centre_px"] = tuple(overrides.get("mask_centre_px") or arena.get("centre_px")
                                            or (w / 2 - 0.5, h / 2 - 0.5))
        arena_cfg["mask_radius_px"] = float(overrides.get("mask_radius_px") or arena.get("radius_px")
                                            or min(h, w) / 2)
    elif shape == "rectangle":
        arena_cfg["mask_rect_px"] = tuple(overrides.get("mask_rect_px") or arena.get("rect_px")
                                          or (0, 0, w - 1, h - 1))
    mask = arena_mask(TrackerConfig(**arena_cfg), (h, w))

    dilate = int(overrides.get("dilate_px", 3))
    blobs = [_blobs(d, margin, mask, dilate, 4.0) for d in diff]
    n_blobs = np.array([len(b) for b in blobs])
    exact = [b for b in blobs if len(b) == n_targets]
    if exact:
        single = [x for b in exact for x in b]
    else:
        counts["single_area_from_largest_blobs"] = 1
        single = [x for b in blobs for x in sorted(b, reverse=True)[:n_targets]]
    # Animals that are there are seen in most frames; a blank video's noise makes blobs in few.
    if not single or np.median(n_blobs) == 0:
        seen = int((n_blobs > 0).sum())
        raise NoAnimalsError(
            f"{vname}: no animals to track: {seen} of {len(blobs)} sampled frames show anything departing from "
            f"the background by more than {margin:.1f} grey levels (noise sigma {sigma:.2f}); is this the right "
            "video (animals that move, in view)?")
    areas = np.array([x[0] for x in single])
    a1 = float(overrides.get("single_area_px", np.median(areas)))
    # animals per sampled frame, a blob of k animals' area counting k (touching animals merge)
    per_frame = np.array([sum(max(1, int(round(x[0] / a1))) for x in b if x[0] >= 0.25 * a1) for b in blobs])
    most = int(per_frame.max()) if len(per_frame) else 0
    if most < n_targets:
        raise NoAnimalsError(
            f"{vname}: found at most {most} animals per frame in {len(blobs)} sampled frames (median "
            f"{float(np.median(per_frame)):g}; one animal = {a1:.0f} px), asked for {n_targets}; give the number of "
            f"animals in view (--n-targets {int(round(np.median(per_frame)))}?)")
    near = np.array([x[1] for x in single if 0.7 * a1 <= x[0] <= 1.3 * a1] or [x[1] for x in single])
    body = float(overrides.get("body_length_px", np.sqrt(12.0) * np.median(near)))

    # motion: nearest-blob displacement between consecutive frames at the start
    steps = []
    cons = consecutive or []
    prev = None
    for g in cons:
        d = np.clip(bg.astype(np.int16) - (g if polarity == "dark" else cv2.bitwise_not(g)).astype(np.int16),
                    0, 255).astype(np.uint8)
        b = np.array([(x[2], x[3]) for x in _blobs(d, margin, mask, dilate, 0.3 * a1) if x[0] <= 1.4 * a1])
        if prev is not None and len(b) and len(prev):
            dist = np.linalg.norm(b[:, None, :] - prev[None, :, :], axis=2).min(axis=1)
            steps.extend(dist[dist < body].tolist())
        prev = b
    if len(steps) >= 10:
        p99 = float(np.percentile(steps, 99))
    else:
        p99 = 0.5 * body
        counts["motion_scale_from_body_length"] = 1
    gate = max(0.5 * body, 2.0 * p99)

    derived = {
        "polarity": polarity,
        "threshold": 256,
        "background_margin": int(round(margin)),
        **arena_cfg,
        "dilate_px": dilate,
        "min_area_px": max(4.0, 0.25 * a1),
        "max_area_px": 1.6 * a1,
        "merged_area_factor": max(2.5, n_targets / 1.6),
        "single_area_px": a1,
        "body_length_px": body,
        "max_match_distance_px": gate,
        "relink_speed_px": p99,
        # carried tracks help when appearance decides identities afterwards; by motion alone they hurt
        # (docs/perception.md, "Re-linking")
        "carry_hidden_px": body if carry_hidden else None,
        # an animal in plain view is never left untracked while an identity waits (docs/perception.md, "Re-linking")
        "relink_reach_px": RELINK_REACH_BODY_LENGTHS * body,
        "max_coast_frames": int(round(2.0 * fps)),
        "max_predict_frames": 5,
        "min_motion_px": 0.02 * body,
        "corner_min_distance": max(1.0, body / 10),
        "corner_sign_min_px": max(0.5, body / 20),
        "split_method": "kmeans",
        "velocity_alpha": 0.7,
        "learn_frames": 1,
    }
    settings = {**derived, **overrides, "n_targets": n_targets}
    cfg = TrackerConfig.from_dict(settings, source=source)
    origin = {}
    for f in fields(TrackerConfig):
        origin[f.name] = ("count" if f.name == "n_targets" else "override" if f.name in overrides
                          else "derived" if f.name in derived else "default")
    blob_counts = np.bincount(n_blobs, minlength=n_targets + 1)
    report = {
        "origin": origin,
        "measured": {
            "sampled_frames": len(sampled), "consecutive_frames": len(cons),
            "noise_sigma": sigma, "dark_tail_p999": dark_tail, "light_tail_p999": light_tail,
            "threshold_otsu_above_4sigma": margin, "arena": arena,
            "single_area_px_median": float(np.median(areas)), "single_area_px_iqr": [
                float(np.percentile(areas, 25)), float(np.percentile(areas, 75))],
            "frames_with_n_blobs": int(len(exact)), "blob_count_histogram": blob_counts.tolist(),
            "animals_per_frame_max": most, "animals_per_frame_median": float(np.median(per_frame)),
            "body_length_px": body, "step_p99_px": p99, "step_samples": len(steps),
            "background_level": float(np.median(bg[mask > 0])),
        },
        "counts": counts,
    }
    return AutoConfig(cfg, background, mask, report)
