"""The tracker on real recordings, configured from the video alone (count and frames only).

Data: ``../shared/data/fasttrack_14`` (14 fish, FastTrack's reference tracks) and
``../shared/data/zebrafish_8`` (8 zebrafish, no reference), read in place; the tests
skip, saying so, where the folder is absent.
"""

from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
FASTTRACK = DATA / "fasttrack_14"
ZEBRAFISH = DATA / "zebrafish_8"


def need(folder: Path, *files):
    for f in files:
        if not (folder / f).exists():
            pytest.skip(f"real data absent: {folder / f} (the third-party recordings are read from ../shared/data)")


def read_px(out: Path) -> tuple[np.ndarray, np.ndarray]:
    import h5py

    with h5py.File(out / "trajectories.h5", "r") as f:
        return f["trajectories"][()], f["id_probabilities"][()][..., 0]


@pytest.fixture(scope="module")
def fasttrack_run(tmp_path_factory):
    need(FASTTRACK, "frames.mkv", "reference_tracking.txt")
    from lurebot_sim.perception.track_cli import track_video

    out = tmp_path_factory.mktemp("fasttrack")
    traj = track_video(FASTTRACK / "frames.mkv", out, tracker={"n_targets": 14}, video_seconds=0)
    return traj, out


def test_fasttrack_scores_against_its_reference_meet_the_targets(fasttrack_run):
    from lurebot_sim.perception.scoring import mot_scores_px, read_fasttrack_reference

    traj, out = fasttrack_run
    px, _ = read_px(out)
    ref, body = read_fasttrack_reference(FASTTRACK / "reference_tracking.txt")
    assert px.shape == (200, 14, 2) and ref.shape[0] == 200
    # match within half a body length (the reference's median body length)
    raw = mot_scores_px(ref, px, body / 2)
    s = mot_scores_px(ref, px, body / 2, ignore_unannotated=True, n_present=14)
    # the reference leaves out fish it could not resolve (325 fish-frames); tracked fish there
    # are unannotated, never more than the reference lacks
    assert 0 < s["ignored_unannotated"] <= int(np.isnan(ref[..., 0]).sum())
    assert s["mota"] >= 0.95, s
    assert s["idf1"] >= 0.90, s
    assert raw["misses"] == s["misses"] and raw["false_positives"] >= s["false_positives"]
    # every pixel setting came from the video, none by hand
    origin = traj.metadata["tracker_settings"]["origin"]
    assert origin["single_area_px"] == origin["background_margin"] == origin["max_match_distance_px"] == "derived"
    assert "override" not in origin.values()


def test_fasttrack_outputs_are_consistent(fasttrack_run):
    from lurebot_sim.trajectories import read_trajectories

    traj, out = fasttrack_run
    px, conf = read_px(out)
    tr = read_trajectories(out / "tracked.parquet")
    cal = tr.metadata["calibration"]
    s = cal["derived"]["m_per_px_floor"]
    c = np.array(cal["derived"]["centre_px"])
    # metres = (px - centre) * scale, y up
    m = (px - c) * s * np.array([1.0, -1.0])
    np.testing.assert_allclose(tr.positions, m, atol=1e-9, equal_nan=True)
    ok = np.isfinite(conf)
    assert np.all((conf[ok] >= 0) & (conf[ok] <= 1))
    csv = sorted((out / "trex").glob("*_fish*.csv"))
    assert len(csv) == 14
    a = np.genfromtxt(out / "trex" / "frames_fish3.csv", delimiter=",", names=True, comments=None)
    np.testing.assert_allclose(a["Xpx"], px[:, 3, 0], equal_nan=True, rtol=1e-5)
    assert np.array_equal(a["missing"] == 1, np.isnan(px[:, 3, 0]))
    counts = tr.metadata["counts"]
    for key in ("merged_blob_splits", "merge_events", "coasted_track_frames", "relinked_tracks"):
        assert key in counts
    assert counts["merge_events"] == len(tr.metadata["merge_events"])


@pytest.fixture(scope="module")
def zebrafish_run(tmp_path_factory):
    need(ZEBRAFISH, "video.avi")
    from lurebot_sim.perception.track_cli import track_video

    out = tmp_path_factory.mktemp("zebrafish")
    return track_video(ZEBRAFISH / "video.avi", out, tracker={"n_targets": 8}, video_seconds=0), out


def test_zebrafish_all_eight_tracked_in_95_percent_of_frames(zebrafish_run):
    traj, tmp_path = zebrafish_run
    found = np.isfinite(traj.positions[..., 0])
    assert traj.n_samples == 501
    assert found.mean(axis=0).min() >= 0.95, found.mean(axis=0)
    # no identity jumps farther than the derived matching gate between consecutive frames
    px, _ = read_px(tmp_path)
    step = np.linalg.norm(np.diff(px, axis=0), axis=2)
    gate = traj.metadata["tracker_config"]["max_match_distance_px"]
    assert np.nanmax(step) <= gate + 1e-6


#: idtracker.ai 6.0.14's own tracks of zebrafish_8, run on this project's reference machine (CPU, 16 min 35 s)
#: with the session file beside them (docs/perception.md, "idtracker.ai side by side").
IDTRACKERAI_ZEBRAFISH = Path(__file__).resolve().parent / "data" / "idtrackerai_zebrafish_8"
#: idtracker.ai 6.0.14's tracks of fasttrack_14 (its segmentation chosen for the video; session file beside them).
IDTRACKERAI_FASTTRACK = Path(__file__).resolve().parent / "data" / "idtrackerai_fasttrack_14"


def test_zebrafish_identities_agree_with_idtrackerai(zebrafish_run):
    """Our identities on zebrafish_8 against idtracker.ai's own tracks of it (IDF1 of one against the other; the
    issue's target 0.95), read by the project's reader from idtracker.ai's own file."""
    from lurebot_sim.perception.peer import compare
    from lurebot_sim.trajectories import read_trajectories

    _, out = zebrafish_run
    theirs = IDTRACKERAI_ZEBRAFISH / "trajectories.h5"
    tr = read_trajectories(theirs, scale=1.0, center=(0.0, 0.0), flip_y=False, verbose=False)
    assert tr.positions.shape == (501, 8, 2) and "id_probability" in tr.extra
    res = compare(out, theirs)
    assert res["max_distance_px"] == pytest.approx(0.5 * 57.43, abs=0.01)  # half the body length idtracker.ai wrote
    s = res["ours_against_theirs"]
    assert s["idf1"] >= 0.95, s  # measured 0.9985 (0.991 with crops isolated by one body length)
    assert s["mota"] >= 0.98, s  # measured 0.997
    assert s["id_switches"] <= 2, s  # measured 0 (2 with crops isolated by one body length: frames 477-500)
    # measured 3988 of 3997 (3951 with crops isolated by one body length), see docs/perception.md
    assert res["agreeing_samples"] >= 0.995 * res["matched_samples"], res


def _reference_areas(fish: int, first: int, last: int) -> float:
    """Median ``areaBody`` (px) of the reference's ``fish`` over frames ``first..last``."""
    lines = (FASTTRACK / "reference_tracking.txt").read_text().splitlines()
    head = lines[0].split("\t")
    col = {k: head.index(k) for k in ("areaBody", "imageNumber", "id")}
    rows = [line.split("\t") for line in lines[1:] if line.strip()]
    return float(np.median([float(r[col["areaBody"]]) for r in rows
                            if int(float(r[col["id"]])) == fish and first <= float(r[col["imageNumber"]]) <= last]))


def test_the_reference_exchanges_fish_1_and_8_where_they_touch():
    """FastTrack's reference gives fish 1 and 8 each other's identity at their touch (frames 44-60):
    by its own record of their areas, fish 1 is the small one before and the large one after."""
    need(FASTTRACK, "reference_tracking.txt")
    a1, b1 = _reference_areas(1, 0, 39), _reference_areas(1, 61, 199)
    a8, b8 = _reference_areas(8, 0, 39), _reference_areas(8, 61, 199)
    assert b1 > 1.2 * a1 and a8 > 1.2 * b8, (a1, b1, a8, b8)  # measured 70 -> 95 px and 99 -> 70 px
    assert abs(a1 - b8) < 0.1 * a1 and abs(a8 - b1) < 0.1 * a8  # each keeps the other's size


def test_idtrackerai_keeps_fish_1_and_8_where_the_reference_exchanges_them():
    """A second tracker, by its own appearance network, sides with our reading of the reference's touch at
    frames 44-60: idtracker.ai's identity of the reference's fish 1 before it is that of fish 8 after it, and
    the other way round."""
    need(FASTTRACK, "reference_tracking.txt")
    from lurebot_sim.perception.peer import read_px
    from lurebot_sim.perception.scoring import match_frames, mot_scores_px, read_fasttrack_reference

    theirs = read_px(IDTRACKERAI_FASTTRACK / "trajectories.h5")
    ref, body = read_fasttrack_reference(FASTTRACK / "reference_tracking.txt")
    mt = match_frames(theirs, ref, body / 2)  # (frames, reference fish) -> idtracker.ai's identity, -1 none

    def partners(fish, first, last):  # how often each of idtracker.ai's identities is the reference's fish
        v = mt[first:last + 1, fish]
        ids, n = np.unique(v[v >= 0], return_counts=True)
        return dict(zip(ids.tolist(), n.tolist()))

    p1a, p1b, p8a, p8b = partners(1, 0, 39), partners(1, 61, 199), partners(8, 0, 39), partners(8, 61, 199)
    one_before, eight_before = max(p1a, key=p1a.get), max(p8a, key=p8a.get)
    assert one_before != eight_before
    # measured: fish 1 is its 3 then its 7 (114 of 125 samples), fish 8 its 7 then its 3 (112 of 123)
    assert p1b.get(eight_before, 0) >= 0.8 * sum(p1b.values()), (p1a, p1b)
    assert p8b.get(one_before, 0) >= 0.8 * sum(p8b.values()), (p8a, p8b)
    fixed = ref.copy()
    fixed[:44, [1, 8]] = ref[:44, [8, 1]]
    raw = mot_scores_px(ref, theirs, body / 2, ignore_unannotated=True, n_present=14)["idf1"]
    undone = mot_scores_px(fixed, theirs, body / 2, ignore_unannotated=True, n_present=14)["idf1"]
    assert undone > raw + 0.02, (raw, undone)  # measured 0.877 -> 0.909


def test_fasttrack_identities_by_appearance(fasttrack_run):
    """Appearance identities (the default) on real footage, scored against the reference with its one
    exchange of identities (fish 1 and 8 before frame 44, see the test above) undone: better
    identities than motion alone gives, no detection lost."""
    from lurebot_sim.perception.scoring import mot_scores_px, read_fasttrack_reference

    traj, out = fasttrack_run
    px, prob = read_px(out)
    ref, body = read_fasttrack_reference(FASTTRACK / "reference_tracking.txt")
    ref[:44, [1, 8]] = ref[:44, [8, 1]].copy()
    raw = mot_scores_px(ref, px, body / 2)
    s = mot_scores_px(ref, px, body / 2, ignore_unannotated=True, n_present=14)
    assert traj.metadata["identities"]["method"] == "appearance"
    assert traj.metadata["identities"]["global_fragments_identified"] >= 1
    assert raw["mota"] >= 0.8577, raw  # motion alone: 0.8578 (9 misses, 331 false positives, 12 switches)
    assert s["idf1"] >= 0.97, s  # measured 0.993 (motion alone 0.925; 0.962 against the reference as published)
    # measured 6 switches: 4 where the reference keeps one point for two touching fish and gives it one
    # identity, then the other, and 2 at frames 24-30, where it follows one of two fish lying along each
    # other (its fish 4 unannotated) on the wrong one (docs/perception.md, "The points of a merge"): with
    # the touching fish's points ambiguous, none is left
    assert s["id_switches"] <= 6, s
    amb = mot_scores_px(ref, px, body / 2, ignore_unannotated=True, n_present=14, ambiguous_px=body)
    assert amb["id_switches"] == 0, amb
    # hand-checked on the frames: the fish ahead, its head at the wall in frames 26-28, is the one that parts
    # along the wall, the reference's fish 8 at frame 31 (the lower); the other parts upwards (its fish 4)
    ours8 = int(np.nanargmin(np.linalg.norm(px[31] - ref[31, 8], axis=1)))
    ours4 = int(np.nanargmin(np.linalg.norm(px[31] - ref[31, 4], axis=1)))
    assert ours8 != ours4 and (px[26:29, ours8, 0] > px[26:29, ours4, 0]).all(), (px[26:29, [ours8, ours4]], ref[26:29])
    measured = np.isfinite(px[..., 0])
    assert np.isfinite(prob[measured]).all()
