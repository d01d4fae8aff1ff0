"""Scores of a tracked episode against its ground truth: CLEAR-MOT and identity metrics
(py-motmetrics), position and heading error distributions, per-frame latency.
"""

from __future__ import annotations

import numpy as np

from lurebot_sim.angles import wrap_angle


_wrap = wrap_angle  # the project's one wrap, into [-pi, pi)


def mot_scores(truth: np.ndarray, tracked: np.ndarray, max_distance: float = 0.01) -> dict[str, float]:
    """MOTA, IDF1, ID switches, misses, false positives and MOTP of tracked positions.

    ``truth`` (T, N, 2) and ``tracked`` (T, M, 2) in metres; NaN = absent. A match
    is allowed within ``max_distance`` metres. MOTP is reported in millimetres
    (mean distance of the matched pairs).
    """
    import motmetrics as mm

    truth = np.asarray(truth, float)
    tracked = np.asarray(tracked, float)
    if truth.ndim != 3 or tracked.ndim != 3 or truth.shape[0] != tracked.shape[0]:
        raise ValueError(f"truth and tracked must be (T, N, 2) and (T, M, 2) with the same T; "
                         f"got {truth.shape} and {tracked.shape}")
    acc = mm.MOTAccumulator(auto_id=True)
    gt_ids = np.arange(truth.shape[1])
    hyp_ids = np.arange(tracked.shape[1])
    for t in range(truth.shape[0]):
        g_ok = np.all(np.isfinite(truth[t]), axis=1)
        h_ok = np.all(np.isfinite(tracked[t]), axis=1)
        g, h = truth[t][g_ok], tracked[t][h_ok]
        d = np.linalg.norm(g[:, None, :] - h[None, :, :], axis=2) if len(g) and len(h) else np.empty((len(g), len(h)))
        d = np.where(d <= max_distance, d * 1000.0, np.nan)  # motmetrics: NaN = not allowed
        acc.update(gt_ids[g_ok].tolist(), hyp_ids[h_ok].tolist(), d)
    mh = mm.metrics.create()
    summary = mh.compute(acc, metrics=["mota", "idf1", "num_switches", "num_misses", "num_false_positives",
                                       "motp", "num_frames", "num_objects", "num_matches"], name="episode")
    row = summary.iloc[0]
    return {"mota": float(row["mota"]), "idf1": float(row["idf1"]), "id_switches": int(row["num_switches"]),
            "misses": int(row["num_misses"]), "false_positives": int(row["num_false_positives"]),
            "motp_mm": float(row["motp"]), "frames": int(row["num_frames"]), "objects": int(row["num_objects"]),
            "matches": int(row["num_matches"]), "match_threshold_mm": max_distance * 1000.0}


def error_scores(truth: np.ndarray, tracked: np.ndarray, truth_heading: np.ndarray | None = None,
                 tracked_heading: np.ndarray | None = None) -> dict[str, float]:
    """Position error (mm: RMSE, median, p95, max) and heading error (deg: median, p90) per identity pairing.

    Identity i of ``tracked`` is compared with agent i of ``truth`` (the tracker's
    identities are assigned to agents by design: 0 = lure); a swap shows as large errors.
    """
    e = np.linalg.norm(np.asarray(tracked) - np.asarray(truth), axis=2) * 1000.0
    ok = np.isfinite(e)
    out = {}
    if ok.any():
        v = e[ok]
        out.update({"position_rmse_mm": float(np.sqrt(np.mean(v ** 2))), "position_median_mm": float(np.median(v)),
                    "position_p95_mm": float(np.percentile(v, 95)), "position_max_mm": float(v.max()),
                    "position_samples": int(ok.sum())})
    if truth_heading is not None and tracked_heading is not None:
        he = np.degrees(np.abs(_wrap(np.asarray(tracked_heading) - np.asarray(truth_heading))))
        hok = np.isfinite(he)
        if hok.any():
            out.update({"heading_median_deg": float(np.median(he[hok])),
                        "heading_p90_deg": float(np.percentile(he[hok], 90)),
                        "heading_flipped_fraction": float(np.mean(he[hok] > 90.0)),
                        "heading_samples": int(hok.sum())})
    return out


def latency_scores(latencies_s) -> dict[str, float]:
    lat = np.asarray(latencies_s, float) * 1000.0
    if lat.size == 0:
        return {}
    return {"latency_median_ms": float(np.median(lat)), "latency_p99_ms": float(np.percentile(lat, 99)),
            "latency_max_ms": float(lat.max())}


def error_histogram(values: np.ndarray, edges: np.ndarray) -> dict[str, list]:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    counts, edges = np.histogram(v, bins=edges)
    return {"edges": edges.tolist(), "counts": counts.tolist()}


def mot_scores_px(truth: np.ndarray, tracked: np.ndarray, max_distance_px: float,
                  ignore_unannotated: bool = False, n_present: int | None = None,
                  ambiguous_px: float | None = None) -> dict[str, float]:
    """:func:`mot_scores` in pixels (MOTP in px), for footage scored against a reference in pixels.

    ``ignore_unannotated``: a reference that leaves out animals it could not resolve
    (frames where it holds fewer than ``n_present`` of them, e.g. while two fish
    touch) cannot judge a hypothesis there. In such a frame, tracked positions that
    match no reference animal within the gate are dropped before scoring, at most
    ``n_present`` − (reference animals in that frame) of them, as MOT benchmarks treat
    detections of unannotated objects; the count is returned as ``ignored_unannotated``.

    ``ambiguous_px`` (with ``n_present``): in a frame where the reference lacks animals, a
    reference point with two or more tracked animals within this distance (one body
    length, say) marks a merged pair of which the reference kept one point, alternating
    between the two identities or lying between the animals: that point and those tracked
    animals are removed before scoring, as an ambiguous region (counted as
    ``ignored_ambiguous_points``).
    """
    truth = np.array(truth, float)
    tracked = np.array(tracked, float)
    ignored = 0
    ambiguous = 0
    if ambiguous_px is not None:
        if n_present is None:
            raise ValueError("ambiguous_px needs n_present (the number of animals in the video)")
        for t in range(truth.shape[0]):
            ok = np.flatnonzero(np.all(np.isfinite(truth[t]), axis=1))
            if len(ok) >= n_present:
                continue
            for g in ok:
                near = np.flatnonzero(np.linalg.norm(tracked[t] - truth[t, g], axis=1) < ambiguous_px)
                if len(near) >= 2:
                    truth[t, g] = np.nan
                    tracked[t, near] = np.nan
                    ambiguous += 1
    if ignore_unannotated:
        if n_present is None:
            raise ValueError("ignore_unannotated needs n_present (the number of animals in the video)")
        for t in range(truth.shape[0]):
            g = truth[t][np.all(np.isfinite(truth[t]), axis=1)]
            room = n_present - len(g)
            if room <= 0:
                continue
            h_ok = np.flatnonzero(np.all(np.isfinite(tracked[t]), axis=1))
            if len(g):
                d = np.linalg.norm(tracked[t][h_ok][:, None, :] - g[None], axis=2).min(axis=1)
            else:
                d = np.full(len(h_ok), np.inf)
            # the farthest unmatched hypotheses first
            cand = h_ok[d > max_distance_px][np.argsort(-d[d > max_distance_px])][:room]
            tracked[t, cand] = np.nan
            ignored += len(cand)
    out = mot_scores(truth / 1000.0, tracked / 1000.0, max_distance=max_distance_px / 1000.0)
    out["motp_px"] = out.pop("motp_mm")
    out["match_threshold_px"] = out.pop("match_threshold_mm")
    out["ignored_unannotated"] = ignored
    if ambiguous_px is not None:
        out["ignored_ambiguous_points"] = ambiguous
    return out


def read_fasttrack_reference(path, with_heading: bool = False):
    """FastTrack's ``tracking.txt``-style reference (tab-separated, one row per animal and frame:
    ``xBody``, ``yBody``, ``imageNumber``, ``id``, ``bodyMajorAxisLength``, ...).

    Returns the (frames, animals, 2) centroids in pixels (NaN where the reference has
    no row) and the median body length in pixels (``bodyMajorAxisLength``); with
    ``with_heading``, also the (frames, animals) heading from the body centroid to the
    head point (``xHead``, ``yHead``), radians in the world frame (x right, y up).
    """
    from pathlib import Path

    path = Path(path)
    lines = path.read_text().splitlines()
    if not lines:
        raise ValueError(f"{path}: empty reference file")
    head = lines[0].split("\t")
    need = ("xBody", "yBody", "imageNumber", "id", "bodyMajorAxisLength", "xHead", "yHead")
    missing = [k for k in need if k not in head]
    if missing:
        raise ValueError(f"{path}: reference lacks column(s) {missing}; has {head}")
    col = {k: head.index(k) for k in need}
    rows = []
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        v = line.split("\t")
        try:
            rows.append([float(v[col[k]]) for k in need])
        except (ValueError, IndexError):
            raise ValueError(f"{path}: line {n} is not a row of numbers: {line[:80]!r}") from None
    a = np.array(rows)
    ids = np.unique(a[:, 3]).astype(int)
    frames = int(a[:, 2].max()) + 1
    out = np.full((frames, len(ids), 2), np.nan)
    head = np.full((frames, len(ids)), np.nan)
    col_of = {i: k for k, i in enumerate(ids)}
    for x, y, f, i, _, xh, yh in a:
        out[int(f), col_of[int(i)]] = (x, y)
        head[int(f), col_of[int(i)]] = np.arctan2(-(yh - y), xh - x)  # image v down → world y up
    if with_heading:
        return out, float(np.median(a[:, 4])), head
    return out, float(np.median(a[:, 4]))


def match_frames(truth: np.ndarray, tracked: np.ndarray, max_distance: float) -> np.ndarray:
    """Per frame, the reference animal each tracked identity is matched to (Hungarian within
    ``max_distance``; -1 = none): (frames, tracked identities) int."""
    from scipy.optimize import linear_sum_assignment

    t_n, m = tracked.shape[:2]
    out = np.full((t_n, m), -1, int)
    for t in range(t_n):
        g = np.flatnonzero(np.all(np.isfinite(truth[t]), axis=1))
        h = np.flatnonzero(np.all(np.isfinite(tracked[t]), axis=1))
        if not len(g) or not len(h):
            continue
        d = np.linalg.norm(truth[t][g][:, None] - tracked[t][h][None], axis=2)
        r, c = linear_sum_assignment(np.where(d <= max_distance, d, 1e9))
        for i, j in zip(r, c):
            if d[i, j] <= max_distance:
                out[t, h[j]] = g[i]
    return out
