"""Two trackers' outputs of one video side by side: identity agreement and where they disagree.

``lurebot-sim peer OURS THEIRS [--max-distance-px D] [--out DIR]``

``OURS`` and ``THEIRS`` are any tracker output the project reads
(:func:`lurebot_sim.read_trajectories`): a ``lurebot-sim track`` folder (its
``trajectories.npy``), idtracker.ai's session folder (its ``trajectories/without_gaps.npy``,
else ``trajectories/with_gaps.npy``, else ``trajectories.npy``), or a file of any supported
format. Both are read in pixels (``scale=1``, no centre shift, y as in the image) so that
nothing but the trackers differs.

Printed: MOTA and IDF1 of each against the other (py-motmetrics; IDF1 is symmetric, MOTA
is not), the identity switches, the one-to-one map between the two sets of identities
that agrees most often, and every stretch of frames in which an identity's partner is not
the mapped one (a disagreement: one of the two trackers has swapped), with the frames;
the figures and the disagreements are written to ``peer.json`` in ``--out``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from lurebot_sim import cliflags


def resolve(path) -> Path:
    """The trajectory file of a tracker's output folder (or ``path`` itself when it is a file)."""
    path = Path(path)
    if path.is_file():
        return path
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file or folder")
    looked = ("trajectories/without_gaps.npy", "trajectories/with_gaps.npy", "trajectories/trajectories.npy",
              "trajectories/trajectories.h5", "trajectories.npy", "trajectories.h5")
    for rel in looked:
        if (path / rel).is_file():
            return path / rel
    raise FileNotFoundError(f"{path}: no trajectory file found (looked for {', '.join(looked)})")


def read_px(path) -> np.ndarray:
    """(frames, animals, 2) pixel positions of a tracker output, through the project's reader."""
    from lurebot_sim.trajectories import read_trajectories

    f = resolve(path)
    tr = read_trajectories(f, scale=1.0, center=(0.0, 0.0), flip_y=False, verbose=False)
    return tr.positions


def disagreements(a: np.ndarray, b: np.ndarray, max_distance_px: float, min_frames: int = 1) -> dict:
    """The identity map from ``a`` to ``b`` that agrees most often, and the stretches where it does not."""
    from scipy.optimize import linear_sum_assignment

    from lurebot_sim.perception.scoring import match_frames

    n = min(len(a), len(b))
    mt = match_frames(b[:n], a[:n], max_distance_px)  # (frames, a ids) -> b id or -1
    na, nb = a.shape[1], b.shape[1]
    co = np.zeros((na, nb))
    for i in range(na):
        v = mt[:, i]
        v = v[v >= 0]
        co[i] += np.bincount(v, minlength=nb)[:nb]
    r, c = linear_sum_assignment(-co)
    mapping = {int(i): int(j) for i, j in zip(r, c)}
    stretches = []
    for i in range(na):
        bad = (mt[:, i] >= 0) & (mt[:, i] != mapping.get(i, -2))
        d = np.diff(np.concatenate([[0], bad.astype(int), [0]]))
        for s, e in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1):
            if e - s + 1 >= min_frames:
                partners = sorted({int(v) for v in mt[s:e + 1, i] if v >= 0})
                stretches.append({"identity": i, "first_frame": int(s), "last_frame": int(e), "frames": int(e - s + 1),
                                  "partners": partners, "mapped_partner": mapping.get(i)})
    stretches.sort(key=lambda x: (x["first_frame"], x["identity"]))
    agree = sum(co[i, j] for i, j in mapping.items())
    return {"mapping": mapping, "agreeing_samples": int(agree), "matched_samples": int((mt >= 0).sum()),
            "disagreements": stretches}


def body_length_px(f: Path) -> float | None:
    """The body length (px) a tracker wrote into its output: idtracker.ai's ``body_length`` (its ``.npy``
    dictionary or its ``.h5`` attributes; this project's exports write it too), None where there is none."""
    value = None
    if f.suffix == ".npy":
        from lurebot_sim.trajectories import load_npy

        d = load_npy(f)
        if isinstance(d, dict):
            value = d.get("body_length")
    elif f.suffix in (".h5", ".hdf5"):
        import h5py

        with h5py.File(f, "r") as h:
            value = h.attrs.get("body_length")
    try:
        value = float(np.asarray(value))
    except (TypeError, ValueError):
        return None
    return value if np.isfinite(value) and value > 0 else None


def compare(ours, theirs, max_distance_px: float | None = None) -> dict:
    """Scores of ``ours`` against ``theirs`` and back, and their disagreements (see the module docstring).

    ``max_distance_px``: a match gate (default: half the body length idtracker.ai or this project
    wrote into ``theirs``, else 10 px).
    """
    from lurebot_sim.perception.scoring import mot_scores_px

    a, b = read_px(ours), read_px(theirs)
    if max_distance_px is None:
        body = body_length_px(resolve(theirs))
        max_distance_px = 0.5 * body if body else 10.0
    n = min(len(a), len(b))
    frames = {"ours": int(len(a)), "theirs": int(len(b)), "compared": int(n)}
    s_ab = mot_scores_px(b[:n], a[:n], max_distance_px)
    s_ba = mot_scores_px(a[:n], b[:n], max_distance_px)
    keys = ("mota", "idf1", "id_switches", "misses", "false_positives", "motp_px")
    return {"ours": str(resolve(ours)), "theirs": str(resolve(theirs)), "frames": frames,
            "max_distance_px": float(max_distance_px),
            "ours_against_theirs": {k: s_ab[k] for k in keys}, "theirs_against_ours": {k: s_ba[k] for k in keys},
            **disagreements(a[:n], b[:n], max_distance_px)}


# ------------------------------------------------------------------------------ the verb
def configure(p) -> None:
    p.add_argument("ours", help="a tracker output folder or file (e.g. a lurebot-sim track --out folder)")
    p.add_argument("theirs", help="the other tracker's output folder or file (e.g. idtracker.ai's session_<name>)")
    p.add_argument("--max-distance-px", type=cliflags.positive, default=None, metavar="D",
                   help="match gate in pixels (default: half the body length recorded in THEIRS, else 10)")
    cliflags.add_out(p, what="folder for peer.json (the figures and the disagreements)")


def run(args) -> int:
    res = compare(args.ours, args.theirs, args.max_distance_px)
    folder = cliflags.writable_dir(args.out)
    a, b = res["ours_against_theirs"], res["theirs_against_ours"]
    print(f"{res['frames']['compared']} frames compared (ours {res['frames']['ours']}, theirs {res['frames']['theirs']}); "
          f"match gate {res['max_distance_px']:.1f} px")
    print(f"ours against theirs: MOTA {a['mota']:.3f}, IDF1 {a['idf1']:.3f}, {a['id_switches']} switches, "
          f"{a['misses']} misses, {a['false_positives']} false positives")
    print(f"theirs against ours: MOTA {b['mota']:.3f}, IDF1 {b['idf1']:.3f}, {b['id_switches']} switches")
    print(f"identity map ours -> theirs: {res['mapping']}; {res['agreeing_samples']} of {res['matched_samples']} "
          "matched samples agree")
    for d in res["disagreements"]:
        print(f"  identity {d['identity']}: frames {d['first_frame']}-{d['last_frame']} ({d['frames']}) matched to "
              f"{d['partners']} instead of {d['mapped_partner']}")
    (folder / "peer.json").write_text(json.dumps(res, indent=2, default=float))
    return 0
