"""Identities by appearance: each animal's look learnt from the video itself, identities kept through crossings.

The frame-by-frame tracker (:mod:`lurebot_sim.perception.tracker`) keeps identities by
motion; through a long crossing that is a coin toss. This module re-decides every
crossing after the pass, from how the animals look on either side of it:

1. **Crops** (:class:`CropCollector`, fed every frame during tracking): each animal
   measured alone in its blob (not part of a merged blob) is cut out of the
   background-difference image, rotated so that its heading points right, scaled so
   that ``crop_body_lengths`` body lengths fill the crop's width, and made symmetric
   about the body axis (a fish bends to either side).
2. **Fragments** (:func:`fragments`): the stretches of one track in which it is measured
   alone frame after frame; a merge, a lost or coasted frame ends a fragment. Within a
   fragment the animal is the same (the motion is unambiguous); between fragments it may
   not be.
3. **Crossings** (:func:`crossings`): the ends and starts of fragments that overlap in
   time and lie within ``crossing_body_lengths`` of each other, grouped: the animals that
   may have been exchanged.
4. **The look** (:class:`AppearanceEmbedding`): an embedding learnt on the video at
   hand: principal components of the crops, whitened by the spread of crops *within*
   fragments (the same animal from frame to frame), then the directions along which the
   fragments of a global fragment (a stretch in which every animal is alone: certainly
   different animals) differ most. In it, crops of one animal scatter with unit variance.
5. **Decisions**: in time order, each crossing's fragments after it are matched to the
   fragments before it (a Hungarian assignment) by the distance of their mean embeddings
   (the crops nearest the crossing), in nats of a Gaussian likelihood tempered for the
   crops' correlation, plus ``swap_cost`` for every identity the motion would not have
   kept: the tracker is right at most crossings, and is overruled only on evidence.
6. **Global identities** (:func:`accumulate`): a chain of crossings loses an identity for
   good at its first wrong decision. So the fragments of every global fragment are also
   identified against the animals of the longest one, all of a global fragment's at once
   (its animals are certainly distinct), nearest in time first, each accepted when its
   assignment is certain (``global_threshold``), its crops then joining their animals'
   descriptions; then each fragment left is identified alone, as are, after the second
   pass, the fragments inside a crossing (:func:`_identify_inner`). These identities are
   fixed, and the crossings decided again around them (step 5): a crossing's motion and
   local look decide only what the animals' whole record leaves open.

An animal hidden under another (a complete overlap: it vanishes beside an animal measured all
the while and reappears beside it) lay where that animal is: :func:`hidden_under` finds those
samples, and ``lurebot-sim track`` reports the hidden animal at its carrier's position (with
half the carrier's confidence) instead of leaving it unmeasured.

The result is a relabelling of the tracker's rows, per frame a permutation, with an
identity probability per sample (idtracker.ai's ``id_probabilities``): for a fragment,
the probability of the assignment that identified it (of its global fragment, or its
own posterior), else of the assignment chosen at the crossing that started it among all
the assignments of that crossing (1 for a fragment that starts the video or follows no
crossing); inside a crossing, the tracker's own confidence times the lower of the
neighbouring fragments' probabilities.

An identity that the system knows independently (the lure, placed by the robot's pose)
is not re-decided: :func:`assign` takes ``fixed`` rows whose identity stays as the
tracker kept it (the tracker's identity 0 is the lure whenever it is given the robot's
pose), and no other animal can take it.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field

import cv2
import numpy as np


@dataclass
class IdentityConfig:
    """Settings of the appearance identities.

    Attributes
    ----------
    crop_height, crop_width : int
        Size of a crop (px); the body axis runs along the width.
    crop_body_lengths : float
        How many body lengths the crop's width spans.
    components : int
        Principal components of the crops (after 2 x 2 averaging) the embedding starts from.
    shrinkage : float
        Weight of the identity in the within-fragment covariance (0..1).
    side_crops : int
        Crops of each fragment nearest a crossing that describe it there.
    isolation_body_lengths : float
        Only crops of an animal at least this far from every other (centre to centre, in body
        lengths) describe a fragment at a crossing: a neighbour's body inside the crop would
        make two animals look alike.
    temperature : float
        Consecutive crops of one animal are correlated: the likelihood of ``k`` crops counts
        as that of ``k / temperature`` independent ones.
    swap_cost : float
        The appearance evidence (nats) needed to give a track another identity than the
        motion kept at a crossing.
    crossing_body_lengths : float
        Fragments ending and starting within this many body lengths of each other, at
        overlapping times, belong to one crossing.
    min_fragment_frames : int
        Fragments with fewer crops carry no appearance evidence.
    global_threshold : float
        A global fragment's animals are identified against those of the longest one
        (:func:`accumulate`) when the assignment's probability among all assignments is at
        least this; 1 turns the accumulation off (every identity then follows the crossings).
    merge_body_lengths : float
        Rows measured in merged blobs (not alone) within this many body lengths of each other form
        one merge; through each stretch of frames in which the same rows form one, their identities
        are given to their points frame by frame along the smoothest paths (:func:`untangle_merges`).
        0 turns this off.
    merge_switch_body_lengths : float
        What an exchange of identities inside a merge costs, as a displacement (body lengths): two
        points that lie on each other do not exchange their animals for nothing.
    merge_max_rows : int
        Merges of more rows are left as the stretches' filling has them (their orderings grow as the
        factorial).
    """

    crop_height: int = 16
    crop_width: int = 32
    crop_body_lengths: float = 1.3
    components: int = 100
    shrinkage: float = 0.1
    side_crops: int = 15
    isolation_body_lengths: float = 0.5
    temperature: float = 4.0
    swap_cost: float = 3.0
    crossing_body_lengths: float = 3.0
    min_fragment_frames: int = 3
    global_threshold: float = 0.99
    merge_body_lengths: float = 1.5
    merge_switch_body_lengths: float = 0.05
    merge_max_rows: int = 4

    def __post_init__(self):
        for name in ("crop_height", "crop_width", "components", "side_crops", "min_fragment_frames",
                     "merge_max_rows"):
            if isinstance(getattr(self, name), bool) or int(getattr(self, name)) < 1:
                raise ValueError(f"identities: {name} must be an integer >= 1; got {getattr(self, name)!r}")
        for name in ("crop_body_lengths", "crossing_body_lengths", "isolation_body_lengths"):
            if not getattr(self, name) > 0:
                raise ValueError(f"identities: {name} must be > 0; got {getattr(self, name)!r}")
        if not 0 <= self.shrinkage <= 1:
            raise ValueError(f"identities: shrinkage must be in [0, 1]; got {self.shrinkage!r}")
        if not self.swap_cost >= 0:
            raise ValueError(f"identities: swap_cost must be >= 0; got {self.swap_cost!r}")
        if not 0 < self.global_threshold <= 1:
            raise ValueError(f"identities: global_threshold must be in (0, 1]; got {self.global_threshold!r}")
        if not self.temperature >= 1:
            raise ValueError(f"identities: temperature must be >= 1; got {self.temperature!r}")
        for name in ("merge_body_lengths", "merge_switch_body_lengths"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"identities: {name} must be >= 0; got {getattr(self, name)!r}")

    @classmethod
    def from_dict(cls, d: dict | None, source: str | None = None) -> "IdentityConfig":
        """Settings from a dict; unknown keys and bad values raise ``ValueError`` naming ``source`` and the key."""
        where = f"{source}: " if source else ""
        if d is not None and not isinstance(d, Mapping):
            raise ValueError(f"{where}identity settings must be a JSON object of IdentityConfig fields; got {d!r}")
        d = dict(d or {})
        known = set(cls.__dataclass_fields__)
        bad = sorted(set(d) - known)
        if bad:
            raise ValueError(f"{where}unknown identity setting(s) {bad}; known: {sorted(known)}")
        try:
            return cls(**d)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}{exc}") from None

    def to_dict(self) -> dict:
        return asdict(self)


class CropCollector:
    """Cuts out every animal measured alone, frame by frame, while the tracker runs.

    Parameters
    ----------
    n_targets : int
        Rows of the tracker's results.
    body_length_px : float
        The animals' body length (the tracker's ``body_length_px``).
    config : IdentityConfig, optional
    """

    def __init__(self, n_targets: int, body_length_px: float, config: IdentityConfig | None = None):
        self.config = config or IdentityConfig()
        if not (body_length_px and body_length_px > 0):
            raise ValueError(f"identities need the animals' body length in pixels; got {body_length_px!r}")
        self.n = int(n_targets)
        self.body_length_px = float(body_length_px)
        c = self.config
        self._scale = c.crop_width / (c.crop_body_lengths * body_length_px)
        self.crops: list[np.ndarray] = []
        self.frame: list[int] = []
        self.row: list[int] = []
        #: distance (px) from each crop's animal to the nearest other animal measured in its frame
        self.nearest: list[float] = []
        #: (frames, n) bool: the row was measured alone (not merged) in that frame
        self.clean_rows: list[np.ndarray] = []
        #: (frames, n, 2) the rows' measured positions (px; NaN where not measured)
        self.position_rows: list[np.ndarray] = []
        self.seconds = 0.0

    def add(self, frame_index: int, gray: np.ndarray | None, background: np.ndarray | None, result,
            polarity: str = "dark") -> None:
        """Record frame ``frame_index`` (``gray`` as the tracker saw it, ``None`` = dropped) and its
        :class:`~lurebot_sim.perception.tracker.FrameResult`."""
        t0 = time.perf_counter()
        while len(self.clean_rows) < frame_index:
            self.clean_rows.append(np.zeros(self.n, bool))
            self.position_rows.append(np.full((self.n, 2), np.nan))
        clean = np.zeros(self.n, bool)
        pos = np.full((self.n, 2), np.nan)
        if gray is not None and background is not None and result is not None:
            clean = np.asarray(result.measured, bool) & ~np.asarray(result.merged, bool)
            pos = np.where(np.asarray(result.measured, bool)[:, None], result.positions, np.nan)
            if gray.ndim == 3:
                gray = cv2.cvtColor(gray, cv2.COLOR_BGR2GRAY)
            c = self.config
            w, h = c.crop_width, c.crop_height
            meas = np.flatnonzero(np.asarray(result.measured, bool))
            for i in np.flatnonzero(clean):
                u, v = result.positions[i]
                others = [j for j in meas if j != i]
                near = (float(np.min(np.linalg.norm(result.positions[others] - result.positions[i], axis=1)))
                        if others else np.inf)
                heading = -float(result.headings[i]) if np.isfinite(result.headings[i]) else 0.0  # image frame
                ca, sa = np.cos(heading) / self._scale, np.sin(heading) / self._scale
                # crop pixel (x, y) -> image point: centre + R(heading) (x - w/2, y - h/2) / scale
                m = np.array([[ca, -sa, u - ca * (w / 2 - 0.5) + sa * (h / 2 - 0.5)],
                              [sa, ca, v - sa * (w / 2 - 0.5) - ca * (h / 2 - 0.5)]])
                # the frame and the background cut out alike, then their difference: the contrast, computed
                # on the crop's pixels only (the tracker sees light animals on the negative image)
                g = cv2.warpAffine(gray, m, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                   borderMode=cv2.BORDER_REPLICATE)
                b = cv2.warpAffine(background, m, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                   borderMode=cv2.BORDER_REPLICATE)
                crop = cv2.subtract(b, g) if polarity == "dark" else cv2.subtract(g, b)
                # symmetric about the body axis: a fish bent to the left looks like one bent to the right
                crop = cv2.addWeighted(crop, 0.5, crop[::-1], 0.5, 0.0)
                self.crops.append(crop)
                self.nearest.append(near)
                self.frame.append(frame_index)
                self.row.append(int(i))
        self.clean_rows.append(clean)
        self.position_rows.append(pos)
        self.seconds += time.perf_counter() - t0

    def arrays(self, n_frames: int = 0):
        """``(crops (K, h, w) uint8, frame (K,), row (K,), clean (frames, n), positions (frames, n, 2))``; ``clean``
        and ``positions`` padded to at least ``n_frames`` frames with frames in which nothing was measured."""
        c = self.config
        crops = np.stack(self.crops) if self.crops else np.zeros((0, c.crop_height, c.crop_width), np.uint8)
        clean = np.array(self.clean_rows, bool).reshape(-1, self.n)
        pos = np.array(self.position_rows, float).reshape(-1, self.n, 2)
        if len(clean) < n_frames:
            clean = np.vstack([clean, np.zeros((n_frames - len(clean), self.n), bool)])
            pos = np.concatenate([pos, np.full((n_frames - len(pos), self.n, 2), np.nan)])
        return crops, np.array(self.frame, int), np.array(self.row, int), clean, pos


@dataclass
class Fragment:
    """A stretch of frames ``first..last`` (inclusive) in which tracker row ``row`` is measured alone."""

    row: int
    first: int
    last: int
    crops: np.ndarray = field(default_factory=lambda: np.zeros(0, int))  # indices into the crop arrays

    @property
    def frames(self) -> int:
        return self.last - self.first + 1


def fragments(clean: np.ndarray, frame: np.ndarray, row: np.ndarray) -> list[Fragment]:
    """The fragments of every row of ``clean`` (frames, n): runs of consecutive clean frames.

    ``frame`` and ``row`` locate each crop; each fragment lists its crops.
    """
    out = []
    order = {}
    for k, (f, r) in enumerate(zip(frame, row)):
        order[(int(f), int(r))] = k
    t_n, n = clean.shape
    for r in range(n):
        c = np.concatenate([[False], clean[:, r], [False]])
        d = np.diff(c.astype(int))
        starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
        for a, b in zip(starts, ends):
            idx = np.array([order[(f, r)] for f in range(a, b + 1) if (f, r) in order], int)
            out.append(Fragment(r, int(a), int(b), idx))
    return out


def global_fragments(frags: list[Fragment], n: int, n_frames: int, rows=None) -> list[list[int]]:
    """Index lists of fragments that cover a stretch of frames together, one per row of ``rows``
    (default all ``n``): the maximal stretches where every row is in some fragment, each as
    the fragments present there (distinct animals for certain)."""
    rows = list(range(n)) if rows is None else list(rows)
    cover = np.full((n_frames, n), -1, int)
    for k, f in enumerate(frags):
        cover[f.first:f.last + 1, f.row] = k
    full = (cover[:, rows] >= 0).all(axis=1)
    out, seen = [], set()
    t = 0
    while t < n_frames:
        if not full[t]:
            t += 1
            continue
        key = tuple(cover[t, rows])
        if key not in seen:
            seen.add(key)
            out.append(list(key))
        # move to where the set of fragments changes
        t2 = t + 1
        while t2 < n_frames and full[t2] and tuple(cover[t2, rows]) == key:
            t2 += 1
        t = t2
    return out


class AppearanceEmbedding:
    """An embedding of crops in which one animal's crops scatter with unit variance and different
    animals lie apart, learnt on the video at hand (closed form: no iteration, no seed).

    Parameters
    ----------
    config : IdentityConfig
    """

    def __init__(self, config: IdentityConfig):
        self.config = config

    @staticmethod
    def features(crops: np.ndarray) -> np.ndarray:
        """Each crop averaged over 2 x 2 pixels (a 16 x 32 crop: 128 numbers; the eigen-decompositions
        stay small) and divided by its mean contrast: a fish's look, not how dark its surroundings are."""
        k, h, w = crops.shape
        x = crops.astype(np.float64)
        if h >= 4 and w >= 4:
            x = x[:, :h // 2 * 2, :w // 2 * 2].reshape(k, h // 2, 2, w // 2, 2).mean(axis=(2, 4))
        x = x.reshape(k, -1)
        return x / (x.mean(axis=1, keepdims=True) + 1.0)

    def fit(self, crops: np.ndarray, groups: list[np.ndarray], distinct: list[np.ndarray]) -> dict:
        """Learn from ``crops``: ``groups`` = index arrays of crops of one animal each (fragments),
        ``distinct`` = index arrays of crops of animals known to differ (a global fragment's)."""
        c = self.config
        x = self.features(crops)
        self.mu = x.mean(axis=0)
        a = x - self.mu
        # principal axes from the (features x features) scatter: cheaper than an SVD of the crops
        _, evecs = np.linalg.eigh(a.T @ a)
        dims = int(min(c.components, a.shape[1], max(len(x) - 1, 1)))
        p = evecs[:, ::-1][:, :dims]
        z = a @ p
        within = np.zeros((dims, dims))
        n_w = 0
        for g in groups:
            if len(g) >= 2:
                d = z[g] - z[g].mean(axis=0)
                within += d.T @ d
                n_w += len(g) - 1
        within /= max(n_w, 1)
        within = (1 - c.shrinkage) * within + c.shrinkage * np.trace(within) / dims * np.eye(dims)
        ev, evec = np.linalg.eigh(within)
        whiten = evec / np.sqrt(np.maximum(ev, 1e-12))
        means = np.array([(z[g] @ whiten).mean(axis=0) for g in distinct if len(g)])
        q = max(1, min(len(means) - 1, dims))
        centred = means - means.mean(axis=0)
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        self.transform = p @ whiten @ vt[:q].T
        return {"components": dims, "embedding_dims": int(q), "within_samples": int(n_w),
                "animals": int(len(means))}

    def embed(self, crops: np.ndarray) -> np.ndarray:
        """(K, q) embedding of ``crops``."""
        return (self.features(crops) - self.mu) @ self.transform


@dataclass
class IdentityResult:
    """What :func:`assign` decided.

    Attributes
    ----------
    permutation : ndarray
        (frames, n) int: output identity of each tracker row in each frame (a permutation per frame).
    probability : ndarray
        (frames, n) identity probability of each *output* identity's sample (NaN where not measured).
    report : dict
        Counts and figures: fragments, crossings decided, identities the appearance
        changed from the motion's, frames relabelled, seconds.
    """

    permutation: np.ndarray
    probability: np.ndarray
    report: dict

    def apply(self, rows: np.ndarray) -> np.ndarray:
        """``rows`` (frames, n, ...) of the tracker reordered to the output identities."""
        rows = np.asarray(rows)
        out = np.full_like(rows, np.nan, dtype=float) if rows.dtype.kind == "f" else np.zeros_like(rows)
        t_idx = np.arange(rows.shape[0])[:, None]
        out[t_idx, self.permutation] = rows
        return out


def crossings(frags: list[Fragment], positions: np.ndarray, reach_px: float) -> list[dict]:
    """The crossings: each fragment's end joined to the next fragment of its row, the pairs of
    them whose stretches (last frame before .. first frame after) overlap and whose positions come
    within ``reach_px`` grouped (transitively). Returns dicts with ``start``, ``end``, and per row
    ``rows``, ``before``, ``after`` (fragment indices) and ``inner`` (fragments wholly inside it)."""
    by_row: dict[int, list[int]] = {}
    for k, f in enumerate(frags):
        by_row.setdefault(f.row, []).append(k)
    bounds = []
    for r, ks in by_row.items():
        ks.sort(key=lambda k: frags[k].first)
        for k0, k1 in zip(ks, ks[1:]):
            bounds.append((frags[k0].last, frags[k1].first, r, k0, k1))
    nb = len(bounds)
    parent = list(range(nb))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    def near(b1, b2) -> bool:
        lo, hi = max(b1[0], b2[0]), min(b1[1], b2[1])
        if lo > hi:
            return False
        seg = slice(lo, hi + 1)
        d = np.linalg.norm(positions[seg, b1[2]] - positions[seg, b2[2]], axis=1)
        return bool(np.nanmin(d, initial=np.inf) <= reach_px) if np.isfinite(d).any() else True

    # a row's own boundaries inside one stretch of other rows' crossing join through them
    for i in range(nb):
        for j in range(i + 1, nb):
            if bounds[j][0] > bounds[i][1]:
                continue
            if near(bounds[i], bounds[j]):
                parent[root(i)] = root(j)
    groups: dict[int, list[tuple]] = {}
    for i, b in enumerate(bounds):
        groups.setdefault(root(i), []).append(b)
    out = []
    for bs in groups.values():
        rows: dict[int, list] = {}
        for b in bs:
            rows.setdefault(b[2], []).append(b)
        e = {"start": min(b[0] for b in bs), "end": max(b[1] for b in bs), "rows": [], "before": [], "after": [],
             "inner": []}
        for r, rb in sorted(rows.items()):
            rb.sort()
            e["rows"].append(r)
            e["before"].append(rb[0][3])
            e["after"].append(rb[-1][4])
            e["inner"].append([b[4] for b in rb[:-1]])
        out.append(e)
    out.sort(key=lambda e: (e["start"], e["end"]))
    return out


def _decide(cost: np.ndarray) -> tuple[np.ndarray, float]:
    """The assignment of minimum total ``cost`` (rows → columns) and its probability among all
    assignments (every permutation for up to 6 rows, else the best against its single swaps)."""
    from scipy.optimize import linear_sum_assignment

    k = cost.shape[0]
    rr, cc = linear_sum_assignment(cost)
    best = cost[rr, cc].sum()
    if k <= 6:
        totals = np.array([cost[np.arange(k), list(p)].sum() for p in itertools.permutations(range(k))])
    else:
        totals = [best]
        for i, j in itertools.combinations(range(k), 2):
            c2 = cc.copy()
            c2[i], c2[j] = c2[j], c2[i]
            totals.append(cost[rr, c2].sum())
        totals = np.array(totals)
    prob = 1.0 / np.exp(-(totals - best)).sum()
    out = np.empty(k, int)
    out[rr] = cc
    return out, float(prob)


def accumulate(frags: list[Fragment], gfs: list[list[int]], z: np.ndarray, evidence, config: IdentityConfig
               ) -> tuple[dict[int, int], dict[int, float], int, np.ndarray]:
    """The fragments of global fragments identified against the animals of the first, ``gfs[0]``.

    Each animal of ``gfs[0]`` is one class, described by the mean embedding of every crop given
    it so far. The other global fragments, nearest in time to ``gfs[0]`` first (and again, those
    refused, while a pass accepts any), are accepted when their assignment of fragments to
    classes (Hungarian, by the squared distance of each fragment's mean embedding from each
    class mean over ``2 * temperature / crops`` nats; fragments already identified keep their
    class) has a probability of at least
    ``config.global_threshold`` among all assignments; an accepted one's crops join their
    classes. The animals of a global fragment are certainly distinct, so each is identified
    with the others: one animal that looks like another's class cannot take it. Then each
    fragment left with at least ``config.min_fragment_frames`` describing crops is identified
    alone, most certain first, among the classes not held by an identified fragment overlapping
    it in time, when its posterior is at least ``config.global_threshold`` (the classes do not
    learn from these).

    ``evidence(k)`` gives the indices of fragment ``k``'s crops that describe it (those of an
    animal alone in its surroundings); in a global fragment, one without any is described by all
    its crops (the animal beside another: weaker, and two animals side by side through a whole
    fragment would describe each other). Returns ``(class of each identified fragment, the
    probability of the assignment that identified it, global fragments accepted, the classes' mean
    embeddings)``.
    """
    def describing(k):  # no crop of the animal alone: those beside another
        c = evidence(k)
        return c if len(c) else frags[k].crops

    anchor = gfs[0]
    label = {k: j for j, k in enumerate(anchor)}
    prob = {k: 1.0 for k in anchor}
    sums = [z[frags[k].crops].sum(axis=0) for k in anchor]
    counts = [len(frags[k].crops) for k in anchor]
    centre = np.mean([(frags[k].first + frags[k].last) / 2 for k in anchor])
    # nearest in time first; one refused now may be accepted once the classes have learnt more: passes
    # over the refused until one accepts none (each pass is linear in the global fragments)
    todo = sorted(gfs[1:], key=lambda g: abs(np.mean([(frags[k].first + frags[k].last) / 2 for k in g]) - centre))
    accepted = 0
    while todo and config.global_threshold < 1:
        refused = []
        for g in todo:
            known = {i: label[k] for i, k in enumerate(g) if k in label}
            if len(known) == len(g):
                continue
            means = np.array([s / c for s, c in zip(sums, counts)])
            cost = np.zeros((len(g), len(means)))
            for i, k in enumerate(g):
                if i in known:
                    cost[i] = np.inf
                    cost[i, known[i]] = 0.0
                    continue
                c = describing(k)
                cost[i] = ((z[c].mean(axis=0) - means) ** 2).sum(axis=1) * len(c) / (2.0 * config.temperature)
            cost = np.where(np.isfinite(cost), cost - cost.min(axis=1, keepdims=True), 1e9)
            choice, p = _decide(cost)
            if p < config.global_threshold:
                refused.append(g)
                continue
            for i, k in enumerate(g):
                if k not in label:
                    j = int(choice[i])
                    label[k], prob[k] = j, p
                    c = describing(k)
                    sums[j] = sums[j] + z[c].sum(axis=0)
                    counts[j] += len(c)
            accepted += 1
        if len(refused) == len(todo):
            break
        todo = refused
    means = np.array([s / c for s, c in zip(sums, counts)])
    if config.global_threshold < 1:  # then every fragment left, alone
        _identify_alone(range(len(frags)), frags, label, prob, z, evidence, means, list(range(len(means))),
                        list(range(len(means))), config)
    return label, prob, accepted, means


def _identify_alone(ks, frags, label, prob, z, evidence, means, ids, classes, config) -> int:
    """The fragments of ``ks`` not yet in ``label``, each identified alone: among the identities
    ``ids`` (described by the class means ``means[classes]``) not held by a fragment of ``label``
    overlapping it in time, most certain first, when its posterior is at least
    ``config.global_threshold``. A fragment whose nearest identity is held by an overlapping fragment
    this pass named is left unnamed: the two look like one animal, one of them is wrong, and the less
    certain would otherwise be named by what it is not. ``label`` and ``prob`` are updated in place;
    returns how many."""
    cand = []
    for k in ks:
        c = evidence(k)
        if k in label or len(c) < config.min_fragment_frames:
            continue
        ll = -((z[c].mean(axis=0) - means[classes]) ** 2).sum(axis=1) * len(c) / (2.0 * config.temperature)
        cand.append((1.0 / float(np.exp(ll - ll.max()).sum()), k, ll))
    named = set()
    for _, k, ll in sorted(cand, key=lambda x: -x[0]):
        f = frags[k]
        over = [m for m in label if frags[m].first <= f.last and frags[m].last >= f.first]
        nearest = ids[int(np.argmax(ll))]
        if any(label[m] == nearest and m in named for m in over):
            continue
        taken = {label[m] for m in over}
        ll = np.where([j in taken for j in ids], -np.inf, ll)
        if not np.isfinite(ll).any():
            continue
        p = np.exp(ll - ll.max())
        p /= p.sum()
        if p.max() >= config.global_threshold:
            label[k], prob[k] = ids[int(p.argmax())], float(p.max())
            named.add(k)
    return len(named)


def _identify_inner(evs, frags, label, prob, z, evidence, means, class_of, config) -> int:
    """The fragments inside each crossing (between its first and last) identified alone
    (:func:`_identify_alone`) among the crossing's identities; ``class_of``: identity -> class of
    ``means``. Returns how many."""
    done = 0
    for ev in evs:
        ids = sorted({label[k] for k in ev["before"] + ev["after"] if k in label and label[k] in class_of})
        if len(ids) >= 2:
            done += _identify_alone([k for inner in ev["inner"] for k in inner], frags, label, prob, z, evidence,
                                    means, ids, [class_of[j] for j in ids], config)
    return done


def assign(collector: CropCollector, confidence: np.ndarray, measured: np.ndarray,
           fixed: tuple[int, ...] = (), progress=None, positions: np.ndarray | None = None,
           carriers: np.ndarray | None = None) -> IdentityResult:
    """Identities by appearance for a tracked video (see the module docstring).

    Parameters
    ----------
    collector : CropCollector
        Fed every frame of the video.
    confidence : ndarray
        (frames, n) the tracker's identity confidence per row (NaN where not measured).
    measured : ndarray
        (frames, n) bool, the rows measured in each frame.
    fixed : tuple of int
        Rows whose identity is known otherwise (the lure): kept as the tracker had them.
    progress : callable, optional
        Called with a line of text at each stage.
    positions : ndarray, optional
        (frames, n, 2) the rows' positions as they will be reported (an animal hidden under another at
        its carrier's, :func:`hidden_under`), where the stretches between fragments place their
        exchanges; default: the positions the collector saw measured.
    carriers : ndarray, optional
        (frames, n) int, :func:`hidden_under`'s carriers: a fragment whose row carries a hidden animal in
        at least half of its frames is left without a label (:func:`_carrying_fragments`), and its crops (a
        blob of two animals) are no evidence of either: it is identified neither alone nor at crossings.

    Returns
    -------
    IdentityResult
    """
    t0 = time.perf_counter()
    say = progress or (lambda s: None)
    cfg = collector.config
    crops, frame, row, clean, pos = collector.arrays(len(confidence))
    fill_pos = pos if positions is None else _rows_positions(positions, len(clean), collector.n)
    n = collector.n
    t_n = len(clean)
    free_rows = [r for r in range(n) if r not in set(fixed)]
    frags = [f for f in fragments(clean, frame, row) if f.row in free_rows]
    unsure = _carrying_fragments(frags, carriers, t_n, n)
    identity = np.tile(np.arange(n), (t_n, 1))  # the tracker's rows as they are
    report = {"fragments": len(frags), "crops": int(len(crops)), "identities_learnt": len(free_rows),
              "crop_seconds": collector.seconds}
    usable = [f.crops for f in frags if len(f.crops) >= max(cfg.min_fragment_frames, 2)]
    if len(free_rows) < 2 or len(usable) < 2:
        report["skipped"] = "fewer than two identities to tell apart"
        return _finish(identity, confidence, measured, {}, frags, {}, report, t0)
    gfs = global_fragments(frags, n, t_n, rows=free_rows)
    report["global_fragments"] = len(gfs)
    if gfs:
        gfs.sort(key=lambda g: -min(frags[k].frames for k in g))
        distinct = [frags[k].crops for k in gfs[0]]
        report["anchor_min_frames"] = int(min(frags[k].frames for k in gfs[0]))
    else:
        # no stretch with every animal alone: the fragments seen at one time are still distinct animals
        distinct = usable
    emb = AppearanceEmbedding(cfg)
    report["embedding"] = emb.fit(crops, usable, distinct)
    z = emb.embed(crops)
    say(f"identities: {len(frags)} fragments, {len(gfs)} global fragments; look learnt from {len(crops)} crops "
        f"({report['embedding']['embedding_dims']} dimensions)")
    evs = crossings(frags, pos, cfg.crossing_body_lengths * collector.body_length_px)
    col = {r: j for j, r in enumerate(free_rows)}
    first_of = {}
    for k, f in enumerate(frags):
        if f.row not in first_of or f.first < frags[first_of[f.row]].first:
            first_of[f.row] = k

    nearest = np.asarray(collector.nearest, float)
    far = nearest >= cfg.isolation_body_lengths * collector.body_length_px

    def alone(k):  # the crops of fragment k's animal alone in its surroundings: those that describe it
        if k in unsure:  # a blob of two animals describes neither
            return frags[k].crops[:0]
        return frags[k].crops[far[frags[k].crops]]

    def side(k, end: bool):
        c = alone(k)
        if len(c) < cfg.min_fragment_frames:
            return None, 0
        c = c[-cfg.side_crops:] if end else c[:cfg.side_crops]
        return z[c].mean(axis=0), len(c)

    # The scale of the evidence: how far apart the two sides of a break are when it is certainly the same
    # animal (a row's break with no other animal near it). Crops within a fragment scatter less than
    # those of one animal minutes apart; without such breaks the crops' correlation (temperature) sets it.
    lone = []
    for ev in evs:
        if len(ev["rows"]) == 1:
            (aj, naj), (bi, nbi) = side(ev["before"][0], True), side(ev["after"][0], False)
            if aj is not None and bi is not None:
                lone.append(float(((bi - aj) ** 2).sum()) / len(bi))
    q = report["embedding"]["embedding_dims"]
    same_var = float(np.median(lone)) / 2.0 if len(lone) >= 3 else None
    report["same_animal_variance"] = same_var
    report["same_animal_breaks"] = len(lone)

    def decide(forced: dict[int, int], forced_prob: dict[int, float]):
        """Every crossing in time order; ``forced``: fragments whose identity is known (global)."""
        label = dict(start)
        prob = {k: 1.0 for k in label}
        for k, j in forced.items():
            label[k], prob[k] = j, forced_prob[k]
        changed = 0
        for ev in evs:
            before = [label.get(k) for k in ev["before"]]
            if any(v is None for v in before):
                continue  # a row whose history was not reached (a fragment inside another crossing)
            k_n = len(before)
            cost = np.where(np.eye(k_n, dtype=bool), 0.0, cfg.swap_cost)
            a = [side(k, end=True) for k in ev["before"]]
            b = [side(k, end=False) for k in ev["after"]]
            for i, (bi, nbi) in enumerate(b):
                for j, (aj, naj) in enumerate(a):
                    if bi is not None and aj is not None:
                        var = cfg.temperature * (1.0 / nbi + 1.0 / naj)
                        if same_var is not None:
                            var = max(var, 2.0 * same_var)
                        cost[i, j] += float(((bi - aj) ** 2).sum()) / (2.0 * var)
            # constant offsets per after-fragment cancel in the assignment; keep the costs comparable
            cost -= cost.min(axis=1, keepdims=True)
            for i, k in enumerate(ev["after"]):
                if k in forced and forced[k] in before:  # an identity known globally is not re-decided
                    cost[i] = np.where(np.array(before) == forced[k], 0.0, 1e9)
            choice, p = _decide(cost)
            for i, k in enumerate(ev["after"]):
                if k not in forced:
                    label[k] = before[choice[i]]
                    prob[k] = p
            changed += int((choice != np.arange(k_n)).sum())
        return label, prob, changed

    start = {k: col[r] for r, k in first_of.items()}
    label, prob, changed = decide({}, {})
    report.update(global_fragments_identified=0, fragments_identified_globally=0, frames_identified_globally=0,
                  inner_fragments_identified=0)
    if gfs and cfg.global_threshold < 1:
        # the global fragments' identities, in the first one's animals, then in the crossings' identities
        # (those the crossings gave the first one's fragments), fixed in a second pass over the crossings
        glabel, gprob, report["global_fragments_identified"], means = accumulate(frags, gfs, z, alone, cfg)
        if len(glabel) > len(gfs[0]):
            anchor = gfs[0]
            to_ids = [label.get(k) for k in anchor]
            if None in to_ids or len(set(to_ids)) < len(to_ids):
                perm0 = _fill(frags, label, free_rows, fixed, n, t_n, fill_pos, clean)
                t_a = max(frags[k].first for k in anchor)
                to_ids = [col[int(perm0[t_a, frags[k].row])] for k in anchor]
            label, prob, changed = decide({k: to_ids[j] for k, j in glabel.items()}, gprob)
            report["inner_fragments_identified"] = _identify_inner(
                evs, frags, label, prob, z, alone, means, {v: j for j, v in enumerate(to_ids)}, cfg)
        report["fragments_identified_globally"] = len(glabel)
        report["frames_identified_globally"] = int(sum(frags[k].frames for k in glabel))
    report.update({"crossings": len(evs), "identities_changed_at_crossings": changed,
                   "fragments_identified": len(label),
                   "fragments_relabelled": int(sum(1 for k, j in label.items() if free_rows[j] != frags[k].row))})
    report["fragments_carrying"] = len(unsure)
    named = {k: j for k, j in label.items() if k not in unsure}
    ident = _fill(frags, named, free_rows, fixed, n, t_n, fill_pos, clean)
    ident, report["merge_samples_reassigned"] = untangle_merges(ident, fill_pos, clean, collector.body_length_px,
                                                                cfg, fixed)
    report["frames_relabelled"] = int((ident != identity).any(axis=1).sum())
    say(f"identities: {len(evs)} crossings decided by appearance and motion; {changed} identities changed from the "
        f"motion's")
    return _finish(ident, confidence, measured, prob, frags, named, report, t0)


def fragment_oracle(collector: CropCollector, rows_px: np.ndarray, truth_px: np.ndarray,
                    gate_px: float, carriers: np.ndarray | None = None) -> IdentityResult:
    """The relabelling :func:`assign` would make if it named every fragment's animal right: each fragment
    given the true animal its row lies within ``gate_px`` of in most of its frames (``truth_px`` (frames,
    n, 2), NaN where absent, its animal j the output identity j), the frames between fragments filled as
    :func:`assign` fills them. Scored against the same truth, it is the ceiling the appearance pass has on
    this tracker's rows (``rows_px`` (frames, n, 2), as relabelled): what it loses comes from the frames
    outside fragments (merges, crossings), not from the identities. ``carriers``: as :func:`assign` takes
    them (the fragments that carry a hidden animal are left to the stretches' filling, as there)."""
    n = collector.n
    rows_px, truth_px = _rows_positions(rows_px, len(rows_px), n), np.asarray(truth_px, float)
    if truth_px.ndim != 3 or truth_px.shape[1:] != (n, 2):
        raise ValueError(f"the truth must hold (frames, {n}, 2) pixels, one animal per tracker row; "
                         f"got {truth_px.shape}")
    t_n = len(rows_px)
    if len(truth_px) != t_n:
        raise ValueError(f"the truth has {len(truth_px)} frames, the rows {t_n}")
    _, frame, row, clean, _ = collector.arrays(t_n)
    frags = fragments(clean[:t_n], frame, row)
    label = {}
    for k, f in enumerate(frags):
        d = np.linalg.norm(truth_px[f.first:f.last + 1] - rows_px[f.first:f.last + 1, f.row][:, None], axis=-1)
        near = (np.nan_to_num(d, nan=np.inf) < gate_px).sum(axis=0)
        if near.max() > 0:
            label[k] = int(np.argmax(near))
    unsure = _carrying_fragments(frags, carriers, t_n, n)
    label = {k: j for k, j in label.items() if k not in unsure}
    perm = _fill(frags, label, list(range(n)), (), n, t_n, rows_px, clean[:t_n])
    perm, _ = untangle_merges(perm, rows_px, clean[:t_n], collector.body_length_px, collector.config)
    ones = np.ones((t_n, n))
    return _finish(perm, ones, np.ones((t_n, n), bool), {}, frags, label,
                   {"fragments": len(frags), "fragments_identified": len(label)}, time.perf_counter())


def untangle_merges(perm: np.ndarray, positions: np.ndarray, clean: np.ndarray, body_length_px: float,
                    config: IdentityConfig, fixed: tuple[int, ...] = ()) -> tuple[np.ndarray, int]:
    """The identities inside merges given to their points frame by frame along the smoothest paths.

    In a merged blob the tracker's points are parts of one blob, and which row's point lies on which
    animal may change from frame to frame; the stretches' filling gives each row one identity through
    it (one exchange at most). Here, every maximal stretch of frames in which the same rows (2 to
    ``config.merge_max_rows``, not ``fixed``) are measured not alone and lie within
    ``config.merge_body_lengths`` of each other (transitively) has the identities those rows carry (the
    same set throughout, else it is left) ordered anew in each frame: the ordering over the stretch
    that minimises the sum of the identities' squared displacements from frame to frame, from where
    each was the frame before the stretch to where it is the frame after, each change of ordering
    costing ``config.merge_switch_body_lengths`` squared (Viterbi over the orderings).

    ``perm`` (frames, n): output identity of each row; ``positions`` (frames, n, 2) px, NaN where not
    measured; ``clean`` (frames, n): rows measured alone. Returns the new permutation and the number
    of samples whose identity changed.
    """
    perm = np.array(perm, copy=True)
    t_n, n = perm.shape
    reach = config.merge_body_lengths * body_length_px
    if reach <= 0 or t_n == 0:
        return perm, 0
    pos = np.asarray(positions, float)[:t_n]
    merged = np.isfinite(pos[..., 0]) & ~np.asarray(clean, bool)[:t_n]
    merged[:, list(fixed)] = False
    runs: dict[frozenset, int] = {}
    stretches = []
    for t in range(t_n + 1):
        groups = set()
        if t < t_n:
            rows = np.flatnonzero(merged[t])
            if len(rows) >= 2:
                d = np.linalg.norm(pos[t, rows][:, None] - pos[t, rows][None], axis=-1) <= reach
                label = np.arange(len(rows))
                for _ in range(len(rows)):  # connected components: the smallest index reachable
                    label = np.array([label[d[i]].min() for i in range(len(rows))])
                for g in np.unique(label):
                    members = rows[label == g]
                    if 2 <= len(members) <= config.merge_max_rows:
                        groups.add(frozenset(int(r) for r in members))
        for rows_set in [r for r in runs if r not in groups]:
            stretches.append((sorted(rows_set), runs.pop(rows_set), t))
        for rows_set in groups:
            runs.setdefault(rows_set, t)
    switch = (config.merge_switch_body_lengths * body_length_px) ** 2
    changed = 0
    for rows, a, b in stretches:
        ids = perm[a:b][:, rows]
        if not (np.sort(ids, axis=1) == np.sort(ids[0])).all():
            continue
        ids = np.sort(ids[0])
        orders = np.array(list(itertools.permutations(range(len(rows)))))  # order o: rows[k] carries ids[o[k]]
        # x[t, o, i]: where identity ids[i] lies in frame t under order o
        x = np.empty((b - a, len(orders), len(rows), 2))
        for oi, o in enumerate(orders):
            x[:, oi, o] = pos[a:b][:, rows]

        def outside(t):
            if not 0 <= t < t_n:
                return None
            row_of = np.argsort(perm[t])
            return pos[t, row_of[ids]]

        def dist(p, q):
            return np.nansum(((p - q) ** 2).sum(axis=-1), axis=-1)

        before, after = outside(a - 1), outside(b)
        cost = dist(x[0], before[None]) if before is not None else np.zeros(len(orders))
        change = switch * (orders[:, None] != orders[None]).any(axis=-1)
        back = []
        for t in range(1, b - a):
            total = cost[None, :] + dist(x[t][:, None], x[t - 1][None]) + change  # [new, old]
            back.append(np.argmin(total, axis=1))
            cost = total[np.arange(len(orders)), back[-1]]
        if after is not None:
            cost = cost + dist(x[-1], after[None])
        o = int(np.argmin(cost))
        path = [o]
        for bp in reversed(back):
            o = int(bp[o])
            path.append(o)
        new = ids[orders[path[::-1]]]  # (frames, rows)
        changed += int((new != perm[a:b][:, rows]).sum())
        perm[a:b, rows] = new
    return perm, changed


#: An animal that vanishes and reappears within this many body lengths of one animal measured all the
#: while lay under it (:func:`hidden_under`): a complete overlap, centre on centre.
HIDDEN_BODY_LENGTHS = 1.0
#: An animal unseen from beside a measured one, where some measured animal lies within this many body lengths
#: of where it was the frame before, frame after frame, lay in that animal's blob (:func:`hidden_under`,
#: ``follow_px``).
FOLLOW_BODY_LENGTHS = 0.5


def hidden_under(positions: np.ndarray, reach_px: float, follow_px: float | None = None) -> np.ndarray:
    """Where each unseen row lay under another animal: (frames, n) int, the row it was hidden under
    (its *carrier*), -1 where none.

    A row that vanishes within ``reach_px`` of another row measured there, stays unseen while that
    row is measured in every frame, and reappears within ``reach_px`` of it, lay under it all that
    time (a complete overlap: two animals, one blob of one animal's size). ``positions``
    (frames, n, 2) px, NaN where a row is not measured. Rows unseen at the video's start or end,
    or that reappear elsewhere, have no carrier (they may have left the view or been missed).

    With ``follow_px``, an unseen stretch left without a carrier is followed from both of its ends:
    each frame's carrier is the measured row nearest where the animal lay the frame before (from where
    the row was last measured) or after (from where it is measured again), if within ``follow_px`` (the
    carrier may change, as when the blob's animals exchange the point the tracker measures); the two
    chains meet where they lie closest. Where they leave a frame between them, the whole stretch keeps
    no carrier."""
    pos = np.asarray(positions, float)
    t_n, n = pos.shape[:2]
    seen = np.isfinite(pos[..., 0])
    out = np.full((t_n, n), -1, int)
    for r in range(n):
        edges = np.diff(np.concatenate([[1], seen[:, r].astype(int), [1]]))
        for a, b in zip(np.flatnonzero(edges == -1), np.flatnonzero(edges == 1)):  # unseen in a..b-1
            if a == 0 or b >= t_n:
                continue
            best, best_d = -1, np.inf
            for i in range(n):
                if i == r or not seen[a - 1:b + 1, i].all():
                    continue
                d0 = float(np.linalg.norm(pos[a, i] - pos[a - 1, r]))
                d1 = float(np.linalg.norm(pos[b - 1, i] - pos[b, r]))
                if d0 <= reach_px and d1 <= reach_px and d0 < best_d:
                    best, best_d = i, d0
            if best >= 0:
                out[a:b, r] = best
            elif follow_px is not None:
                out[a:b, r] = _followed(pos, seen, r, a, b, follow_px)
    return out


def hidden_carriers(positions: np.ndarray, body_length_px: float, follow: bool = True) -> np.ndarray:
    """:func:`hidden_under` at the reaches ``lurebot-sim track`` uses: :data:`HIDDEN_BODY_LENGTHS` and, with
    ``follow`` (identities by appearance decide the animals after), :data:`FOLLOW_BODY_LENGTHS` body lengths."""
    return hidden_under(positions, HIDDEN_BODY_LENGTHS * body_length_px,
                        FOLLOW_BODY_LENGTHS * body_length_px if follow else None)


def place_hidden(carriers: np.ndarray, *arrays: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each of ``arrays`` ((frames, n, ...): positions, headings) given, in place, its carrier's values where a
    row lies hidden under another (``carriers``: :func:`hidden_under`'s). Returns the hidden samples' frames,
    rows and carriers."""
    carriers = np.asarray(carriers)
    t_h, r_h = np.nonzero(carriers >= 0)
    c_h = carriers[t_h, r_h]
    for arr in arrays:
        arr[t_h, r_h] = arr[t_h, c_h]
    return t_h, r_h, c_h


def _followed(pos, seen, r, a, b, step_px) -> np.ndarray:
    """Row ``r``'s carriers over its unseen frames ``a..b-1`` (-1 for all where they cannot be followed).

    Followed from both ends: forward from where the row was last measured and backward from where it is
    measured again, each frame's carrier the measured row nearest where the animal lay the frame before
    (after), as long as one lies within ``step_px``. Where the two chains overlap, the animal passes from
    the one to the other at the frame where they lie closest (in a pile of animals the forward chain may
    go on with a neighbour the animal has left; the backward one starts beside it); where they leave a
    frame between them, none."""
    fwd = _chain(pos, seen, r, range(a, b), pos[a - 1, r], step_px)
    bwd = _chain(pos, seen, r, range(b - 1, a - 1, -1), pos[b, r], step_px)[::-1]
    f_end, b_start = a + len(fwd), b - len(bwd)  # forward covers a..f_end-1, backward b_start..b-1
    if f_end < b_start:
        return np.full(b - a, -1)
    if f_end > b_start:
        ks = np.arange(b_start, f_end)
        apart = np.linalg.norm(pos[ks, [fwd[k - a] for k in ks]] - pos[ks, [bwd[k - b_start] for k in ks]], axis=1)
        switch = int(ks[int(np.argmin(apart))])
    else:
        switch = f_end
    return np.array(fwd[:switch - a] + bwd[switch - b_start:], int)


def _chain(pos, seen, r, frames, start, step_px) -> list[int]:
    """The measured rows (not ``r``) followed from ``start`` over ``frames`` in their order, each the nearest
    to the one before if within ``step_px``; it stops where none is."""
    at, out = start, []
    for k in frames:
        others = [i for i in np.flatnonzero(seen[k]) if i != r]
        if not others:
            break
        d = np.linalg.norm(pos[k, others] - at, axis=1)
        j = int(np.argmin(d))
        if d[j] > step_px:
            break
        out.append(others[j])
        at = pos[k, others[j]]
    return out


def _carrying(carriers, t_n: int, n: int) -> np.ndarray:
    """(t_n, n) bool: the rows carrying an animal hidden under them (``carriers``: :func:`hidden_under`'s,
    None for none): each measures one blob of two animals."""
    carrying = np.zeros((t_n, n), bool)
    if carriers is None:
        return carrying
    c = np.asarray(carriers)
    if c.ndim != 2 or c.shape[1] != n:
        raise ValueError(f"identities: carriers must be (frames, {n}) rows (-1 for none); got shape {c.shape}")
    t, r = np.nonzero(c[:t_n] >= 0)
    carrying[t, c[t, r]] = True
    return carrying


def _carrying_fragments(frags: list[Fragment], carriers, t_n: int, n: int) -> set[int]:
    """The fragments whose row carries a hidden animal (``carriers``: :func:`hidden_under`'s, None for none;
    :func:`_carrying`) in at least half of their frames. Their crops show two animals in one blob, either of
    which the row may be measuring: their label says which two, not which is this row's, so the stretches'
    filling names them from the row's own neighbours, as a merge."""
    carrying = _carrying(carriers, t_n, n)
    return {k for k, f in enumerate(frags) if carrying[f.first:f.last + 1, f.row].mean() >= 0.5}


def _rows_positions(positions, t_n: int, n: int) -> np.ndarray:
    """``positions`` checked as the rows' (frames, n, 2) pixels and cut or padded (NaN) to ``t_n`` frames."""
    p = np.asarray(positions, float)
    if p.ndim != 3 or p.shape[1:] != (n, 2):
        raise ValueError(f"identities: positions must be (frames, {n}, 2) pixels, one row per tracker row; "
                         f"got shape {p.shape}")
    if len(p) < t_n:
        p = np.concatenate([p, np.full((t_n - len(p), n, 2), np.nan)])
    return p[:t_n]


def _fill(frags: list[Fragment], given: dict[int, int], free_rows: list[int], fixed, n: int, t_n: int,
          positions: np.ndarray | None = None, clean: np.ndarray | None = None) -> np.ndarray:
    """Per frame, the output identity of each row: fragments as given, the stretches between a row's
    labelled fragments from their neighbours, then made a permutation.

    Where a row's identity differs on the two sides of a stretch, the tracker exchanged its rows
    somewhere inside: the change is placed where the row came closest to another row whose identity
    changes in an overlapping stretch (its partner in the exchange; any row if none), counting only
    frames in which neither is measured alone (``clean``: two animals measured apart were not being
    exchanged); at the middle without positions. It is looked for only after the last frame in which
    another row's fragment holds the identity the row takes and up to the first in which another's
    holds the one it leaves (an identity is in one place at a time), where that leaves any frame.
    Fragments left without a label (the short ones inside a crossing, those carrying a hidden animal)
    are part of the stretch: they take the side of the change they lie on. Where two rows' stretches
    want one identity in a frame, a labelled fragment's row keeps its label, and the others keep their
    previous frame's identities where they can."""
    from scipy.optimize import linear_sum_assignment

    want = np.full((t_n, n), -1, int)
    holder = np.full((t_n, n), -1, int)  # per frame and identity: the row whose labelled fragment holds it
    for r in fixed:
        want[:, r] = r
    by_row: dict[int, list[tuple[int, int, int]]] = {r: [] for r in free_rows}
    for k, j in given.items():
        f = frags[k]
        by_row[f.row].append((f.first, f.last, free_rows[j]))
        holder[f.first:f.last + 1, free_rows[j]] = f.row
    gaps = []  # (row, first, end (exclusive), identity before, identity after)
    for r, segs in by_row.items():
        segs.sort()
        if not segs:
            want[:, r] = r
            continue
        want[:segs[0][0], r] = segs[0][2]
        for (a0, a1, ja), (b0, b1, jb) in zip(segs, segs[1:] + [(t_n, t_n, None)]):
            want[a0:a1 + 1, r] = ja
            if jb is None:
                want[a1 + 1:, r] = ja
            elif b0 > a1 + 1:
                gaps.append((r, a1 + 1, b0, ja, jb))
    changing = [g for g in gaps if g[3] != g[4]]
    for r, g0, g1, ja, jb in gaps:
        mid = (g0 + g1) // 2
        if ja != jb:
            # the exchange lies after the last frame in which another row's fragment holds the identity
            # taken, and no later than the first in which another's holds the one left (where both hold)
            lo, hi = 0, g1 - g0
            for j, first in ((jb, False), (ja, True)):
                held = np.flatnonzero((holder[g0:g1, j] >= 0) & (holder[g0:g1, j] != r))
                if len(held):
                    lo, hi = (lo, int(held.min())) if first else (int(held.max()) + 1, hi)
            if lo > hi:
                lo, hi = 0, g1 - g0
            mid = g0 + (lo + hi) // 2
        if ja != jb and positions is not None:
            partners = [s for s, h0, h1, _, _ in changing if s != r and h0 < g1 and h1 > g0]
            partners = partners or [s for s in range(n) if s != r]
            seg = positions[g0:g1]
            d = np.linalg.norm(seg[:, partners] - seg[:, r:r + 1], axis=2)
            if clean is not None:
                apart = clean[g0:g1, partners] | clean[g0:g1, r:r + 1]
                d = np.where(apart, np.inf, d)
            d = np.where(np.isfinite(d), d, np.inf).min(axis=1)
            inside = (np.arange(g1 - g0) >= lo) & (np.arange(g1 - g0) <= hi)
            d = np.where(inside, d, np.inf)
            if np.isfinite(d).any():
                mid = g0 + int(np.argmin(d))
        want[g0:mid, r] = ja
        want[mid:g1, r] = jb
    perm = np.zeros((t_n, n), int)
    prev = None
    for t in range(t_n):
        w = want[t]
        if len(set(w.tolist())) == n and (w >= 0).all():
            perm[t] = w
        else:
            # a conflict (two rows wanting one identity in a crossing): keep the previous frame's choice
            # where possible, else the tracker's row
            cost = np.ones((n, n))
            for r in range(n):
                if w[r] >= 0:
                    cost[r, w[r]] = 0.0
                if prev is not None:
                    cost[r, prev[r]] -= 0.5
                if w[r] >= 0 and holder[t, w[r]] == r:
                    cost[r, w[r]] = -float(n)  # a labelled fragment's row keeps its label in every frame of it
            rr, cc = linear_sum_assignment(cost)
            perm[t, rr] = cc
        prev = perm[t]
    return perm


def _finish(perm, confidence, measured, post, frags, given, report, t0) -> IdentityResult:
    t_n, n = perm.shape
    conf = np.asarray(confidence, float)
    conf = np.vstack([conf, np.full((t_n - len(conf), n), np.nan)]) if len(conf) < t_n else conf[:t_n]
    meas = np.asarray(measured, bool)
    meas = np.vstack([meas, np.zeros((t_n - len(meas), n), bool)]) if len(meas) < t_n else meas[:t_n]
    p_row = np.where(meas, np.nan_to_num(conf, nan=0.0), np.nan)  # default: the tracker's own confidence
    if post:
        rows_p = np.full((t_n, n), np.nan)
        for k in given:
            f = frags[k]
            if k in post:
                rows_p[f.first:f.last + 1, f.row] = post[k]
        # between fragments: the tracker's confidence times the lower neighbouring fragment probability
        for r in range(n):
            col = rows_p[:, r]
            known = np.flatnonzero(np.isfinite(col))
            if not len(known):
                continue
            gaps = np.flatnonzero(~np.isfinite(col) & meas[:, r])
            if len(gaps):
                left = np.searchsorted(known, gaps) - 1
                lp = np.where(left >= 0, col[known[np.clip(left, 0, None)]], np.nan)
                rp = np.where(left + 1 < len(known), col[known[np.clip(left + 1, None, len(known) - 1)]], np.nan)
                nb = np.fmin(lp, rp)
                col[gaps] = np.nan_to_num(conf[gaps, r], nan=0.0) * nb
            rows_p[:, r] = np.where(meas[:, r], col, np.nan)
        p_row = np.where(np.isfinite(rows_p), rows_p, p_row)
    prob = np.full((t_n, n), np.nan)
    prob[np.arange(t_n)[:, None], perm] = p_row
    report["seconds"] = time.perf_counter() - t0
    return IdentityResult(perm, prob, report)
