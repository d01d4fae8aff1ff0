"""Identities by appearance (``lurebot_sim.perception.identities``) and the lure told from the fish by the robot's pose.

Checked against the exact truth of synthetic frames (``perception.synthetic``): a crossing the
frame-by-frame tracker gets wrong (two fish of different sizes meet, overlap completely and
turn back the way they came), repaired by appearance; the exports carry the identity
probabilities and read back through the project's readers; the lure, placed by the robot's
pose, is never taken for the fish through complete overlaps with relative U-turns.
"""

from __future__ import annotations

import cv2
import h5py
import numpy as np
import pytest

from lurebot_sim.perception.identities import CropCollector, IdentityConfig, assign
from lurebot_sim.perception.scoring import mot_scores_px
from lurebot_sim.perception.synthetic import FishShape, draw_top_frame, world_to_pixel
from lurebot_sim.perception.tracker import Tracker, TrackerConfig

T = 160


def _u_turn_crossing():
    """Two fish swim towards each other (frames 0-59), overlap completely while drifting together
    (60-75) and swim back the way they came (76-159): constant-velocity prediction swaps them."""
    t = np.arange(T)
    pos = np.zeros((T, 2, 2))
    for i, s in enumerate((-1, 1)):
        x = np.where(t < 60, s * (0.15 - 0.15 * t / 60),
                     np.where(t < 76, 0.0005 * (t - 60), s * 0.15 * (t - 76) / 84 + 0.008))
        pos[:, i, 0] = x
        pos[:, i, 1] = 0.03 * np.sin(2 * np.pi * t / 80 + i) * (np.abs(x) / 0.15)
    v = np.gradient(pos, axis=0)
    return pos, np.arctan2(v[..., 1], v[..., 0])


@pytest.fixture(scope="module")
def crossing(tmp_path_factory):
    from lurebot_sim.perception.track_cli import track_video

    d = tmp_path_factory.mktemp("crossing")
    pos, head = _u_turn_crossing()
    # two individuals that look different: a small slim fish and a large one with a wide tail
    shapes = [FishShape(length=0.030, width=0.0055), FishShape(length=0.042, width=0.0085, tail_span=0.22)]
    vw = cv2.VideoWriter(str(d / "cross.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30, (512, 512), False)
    for k in range(T):
        vw.write(draw_top_frame(pos[k], head[k], shapes=shapes))
    vw.release()
    runs = {}
    for mode in ("motion", "appearance"):
        traj = track_video(d / "cross.avi", d / mode, tracker={"n_targets": 2}, video_seconds=0, identities=mode,
                           progress=lambda s: None)
        with h5py.File(d / mode / "trajectories.h5", "r") as f:
            runs[mode] = (traj, f["trajectories"][()], f["id_probabilities"][()][..., 0])
    return world_to_pixel(pos), runs, d


def test_appearance_repairs_the_swap_motion_makes(crossing):
    truth, runs, _ = crossing
    motion = mot_scores_px(truth, runs["motion"][1], 10.0)
    appearance = mot_scores_px(truth, runs["appearance"][1], 10.0)
    # the frame-by-frame tracker follows the motion through the overlap and swaps the two fish
    assert motion["id_switches"] >= 1 and motion["idf1"] < 0.8, motion
    # appearance gives each its identity back, without losing detections
    assert appearance["id_switches"] == 0 and appearance["idf1"] >= 0.97, appearance
    assert appearance["mota"] >= motion["mota"]
    rep = runs["appearance"][0].metadata["identities"]
    assert rep["method"] == "appearance" and rep["identities_changed_at_crossings"] >= 2


def test_identity_probabilities_are_written_and_read_back(crossing):
    from lurebot_sim.trajectories import read_trajectories

    _, runs, d = crossing
    traj, px, prob = runs["appearance"]
    measured = np.isfinite(px[..., 0])
    assert np.isfinite(prob[measured]).all() and np.isnan(prob[~measured]).all()
    assert ((prob[measured] >= 0) & (prob[measured] <= 1)).all()
    out = d / "appearance"
    parquet = read_trajectories(out / "tracked.parquet")
    np.testing.assert_allclose(parquet.extra["identity_confidence"], prob, equal_nan=True)
    # the idtracker.ai exports read back with their own scale and centre, probabilities included
    for name in ("trajectories.npy", "trajectories.h5"):
        tr = read_trajectories(out / name, verbose=False)
        np.testing.assert_allclose(tr.positions, parquet.positions, atol=1e-9, equal_nan=True)
        np.testing.assert_allclose(tr.extra["id_probability"], prob, equal_nan=True)
        assert tr.metadata["import"]["center_source"] == "the file's centre_px"
    # the TRex export (cm, image frame) with TRex's cm kept and the centre the tracker used
    cal = parquet.metadata["calibration"]["derived"]
    centre_cm = np.array(cal["centre_px"]) * cal["m_per_px_floor"] * 100
    tr = read_trajectories(out / "trex" / "cross_fish0.csv", scale=0.01, center=centre_cm, verbose=False)
    np.testing.assert_allclose(tr.positions, parquet.positions, atol=2e-6, equal_nan=True)


def test_identity_settings_are_checked():
    with pytest.raises(ValueError, match="bogus"):
        IdentityConfig.from_dict({"bogus": 1}, source="settings.json")
    with pytest.raises(ValueError, match="swap_cost"):
        IdentityConfig.from_dict({"swap_cost": -1})


def _lure_and_fish(n=300, fps=30.0):
    """The lure on a circle; the fish passes over it and back every 2 s, resting on it 0.3 s each time:
    complete overlaps after which the fish turns back relative to the lure."""
    t = np.arange(n) / fps
    lure = 0.1 * np.column_stack([np.cos(0.5 * t), np.sin(0.5 * t)])
    d = 0.04 * np.maximum(np.abs(np.cos(np.pi * t / 2)) - 0.15, 0) / 0.85
    side = np.column_stack([np.cos(0.5 * t + 2.0), np.sin(0.5 * t + 2.0)])
    fish = lure + d[:, None] * side
    pos = np.stack([lure, fish], axis=1)
    v = np.gradient(pos, axis=0)
    return pos, np.arctan2(v[..., 1], v[..., 0])


def test_the_lure_is_never_taken_for_the_fish():
    pos, head = _lure_and_fish()
    shapes = [FishShape(length=0.030, width=0.011, tail_fraction=0.05, tail_span=0.05), FishShape()]
    frames = [draw_top_frame(pos[k], head[k], shapes=shapes) for k in range(len(pos))]
    tr = Tracker(TrackerConfig(n_targets=2), (512, 512))
    tr.set_background(draw_top_frame(np.full((1, 2), np.nan), np.zeros(1)))
    rng = np.random.default_rng(1)
    px = world_to_pixel(pos)
    collector = CropCollector(2, 0.035 / 0.001232759)
    conf, meas, got = [], [], []
    for k, f in enumerate(frames):
        # the robot's pose from the bottom camera: the lure's position within half a millimetre
        hint = px[k, 0] + rng.normal(0, 0.4, 2)
        res = tr.update(f, lure_hint=hint)
        collector.add(k, tr.last_gray, tr.background, res)
        conf.append(res.identity_confidence)
        meas.append(res.measured)
        got.append(np.where(res.measured[:, None], res.positions, np.nan))
    got = np.array(got)
    apart = np.linalg.norm(px[:, 0] - px[:, 1], axis=1) > 12
    assert apart.sum() > 100 and (~apart).sum() > 40  # the fish is on the lure for many frames
    lure_err = np.linalg.norm(got[:, 0] - px[:, 0], axis=1)
    fish_err = np.linalg.norm(got[:, 1] - px[:, 1], axis=1)
    # identity 0 is on the lure in every frame it is measured, overlapping or not
    assert np.nanmax(lure_err) < 6.0
    # apart, identity 1 is always the fish
    assert np.nanmax(fish_err[apart]) < 4.0
    # the appearance pass keeps the lure's row as the robot's pose made it
    ids = assign(collector, np.array(conf), np.array(meas), fixed=(0,))
    assert (ids.permutation[:, 0] == 0).all()
    out = ids.apply(got)
    assert np.nanmax(np.linalg.norm(out[:, 0] - px[:, 0], axis=1)) < 6.0


def test_peer_comparison_finds_a_swapped_stretch(crossing, tmp_path):
    from lurebot_sim.perception.peer import compare
    from lurebot_sim.trajectories import load_npy

    _, runs, d = crossing
    obj = load_npy(d / "appearance" / "trajectories.npy")
    other = dict(obj)
    t = obj["trajectories"].copy()
    t[100:130] = t[100:130, ::-1]  # the other tracker swaps the two fish for 30 frames
    other["trajectories"] = t
    np.save(tmp_path / "trajectories.npy", other, allow_pickle=True)
    res = compare(d / "appearance", tmp_path)
    assert res["ours_against_theirs"]["id_switches"] == 4  # two identities, swapped and back
    assert res["ours_against_theirs"]["idf1"] == pytest.approx(1 - 30 / len(t), abs=0.02)
    spans = {(x["identity"], x["first_frame"], x["last_frame"]) for x in res["disagreements"]}
    assert spans == {(0, 100, 129), (1, 100, 129)}
    # against itself: full agreement
    same = compare(d / "appearance", d / "appearance")
    assert same["ours_against_theirs"]["idf1"] == pytest.approx(1.0) and not same["disagreements"]


def test_peer_names_a_missing_output_and_takes_the_gate_from_an_h5(crossing, tmp_path):
    from lurebot_sim.perception.peer import body_length_px, compare, resolve

    _, runs, d = crossing
    with pytest.raises(FileNotFoundError, match="no such file or folder"):
        resolve(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="trajectories/trajectories.h5"):
        resolve(tmp_path / "empty")
    h5 = d / "appearance" / "trajectories.h5"
    body = body_length_px(h5)
    assert body is not None and body > 0
    assert compare(d / "appearance", h5)["max_distance_px"] == pytest.approx(0.5 * body)


def _collector_with_exchange(exchange_at=52, inner=45, n_frames=100, seed=0):
    """Two animals of different looks (fixed random patterns plus noise) tracked by rows 0 and 1: apart
    until frame 39, merged 40-59 except one frame (``inner``) where both are measured alone, the
    tracker's rows exchanged at ``exchange_at`` (where the two come closest), apart again from 60."""
    rng = np.random.default_rng(seed)
    col = CropCollector(2, 30.0)
    h, w = col.config.crop_height, col.config.crop_width
    looks = [rng.uniform(40, 200, (h, w)), rng.uniform(40, 200, (h, w))]
    animal_of_row = lambda t: (0, 1) if t < exchange_at else (1, 0)  # noqa: E731
    gap = lambda t: 4.0 + abs(t - exchange_at) if 40 <= t < 60 else 60.0  # noqa: E731
    for t in range(n_frames):
        clean = np.ones(2, bool) if (t < 40 or t >= 60 or t == inner) else np.zeros(2, bool)
        a = animal_of_row(t)
        pos = np.array([[100.0 + t, 100.0], [100.0 + t, 100.0 + gap(t)]])
        # each row's position follows its animal: the rows' positions are exchanged with the animals
        pos = pos[list(a)]
        col.clean_rows.append(clean)
        col.position_rows.append(pos)
        for r in np.flatnonzero(clean):
            crop = np.clip(looks[a[r]] + rng.normal(0, 10, (h, w)), 0, 255).astype(np.uint8)
            col.crops.append(crop)
            col.frame.append(t)
            col.row.append(int(r))
            col.nearest.append(float(gap(t)) if t != inner else 60.0)
    return col


def test_an_exchange_inside_a_merge_is_placed_at_the_closest_approach():
    """The tracker's rows change animals at frame 52, inside a merge holding a one-frame fragment of
    each row (frame 45, before the exchange): appearance gives each animal its identity on both sides,
    and the change of rows is placed at 52, with the one-frame fragment on its own side."""
    col = _collector_with_exchange()
    ids = assign(col, np.ones((100, 2)), np.ones((100, 2), bool))
    assert ids.report["identities_changed_at_crossings"] == 2
    perm = ids.permutation
    # row 0 holds animal 0 until frame 51 and animal 1 from 52 on: output identity = animal
    assert (perm[:52, 0] == 0).all() and (perm[52:, 0] == 1).all(), perm[:, 0]
    assert (perm[:52, 1] == 1).all() and (perm[52:, 1] == 0).all(), perm[:, 1]


def test_the_fragment_oracle_names_each_fragment_by_the_truth_and_fills_between_as_assign_does():
    """The ceiling of the identity pass: every fragment given its true animal. On the exchange inside a
    merge, the oracle's rows follow the animals on both sides, the change placed at the closest approach
    (as assign places it), whatever the looks; with the truth's animals in the other order it relabels
    every frame the other way."""
    from lurebot_sim.perception.identities import fragment_oracle

    col = _collector_with_exchange()
    rows = np.array(col.position_rows, float)
    truth = rows.copy()
    truth[52:] = rows[52:, ::-1]  # animal j is where row j was before the exchange
    oracle = fragment_oracle(col, rows, truth, 5.0)
    perm = oracle.permutation
    assert (perm[:52, 0] == 0).all() and (perm[52:, 0] == 1).all(), perm[:, 0]
    assert (perm[:52, 1] == 1).all() and (perm[52:, 1] == 0).all(), perm[:, 1]
    scores = mot_scores_px(truth, oracle.apply(rows), 5.0)
    assert scores["idf1"] == pytest.approx(1.0) and scores["id_switches"] == 0
    # the tracker's rows as they are score two switches against the same truth
    assert mot_scores_px(truth, rows, 5.0)["id_switches"] == 2
    flipped = fragment_oracle(col, rows, truth[:, ::-1], 5.0).permutation
    np.testing.assert_array_equal(flipped, 1 - perm)
    with pytest.raises(ValueError, match=r"\(frames, 2, 2\)"):
        fragment_oracle(col, rows, truth[:, :1], 5.0)
    with pytest.raises(ValueError, match="99 frames, the rows 100"):
        fragment_oracle(col, rows, truth[:99], 5.0)
    with pytest.raises(ValueError, match=r"positions must be \(frames, 2, 2\).*\(100, 1, 2\)"):
        fragment_oracle(col, rows[:, :1], truth, 5.0)


def test_an_exchange_is_placed_where_no_other_fragment_holds_the_identities_it_moves():
    """Row 0 holds identity 0 until frame 9 and identity 1 from 30; row 1 holds 1 until 9 and, in a
    fragment from frame 12, identity 0. Row 0's change cannot come after 12 (identity 0 is then row 1's,
    seen) nor, with positions, at its closest approach to row 1 late in its stretch: the fragment of row 1
    keeps its identity in every frame, and each frame is a permutation."""
    from lurebot_sim.perception.identities import Fragment, _fill

    frags = [Fragment(0, 0, 9), Fragment(0, 30, 39), Fragment(1, 0, 9), Fragment(1, 12, 39)]
    given = {0: 0, 1: 1, 2: 1, 3: 0}
    for positions in (None, np.zeros((40, 2, 2))):
        if positions is not None:
            positions[:, 1, 0] = 100.0
            positions[25, 1, 0] = 1.0  # the rows closest at frame 25, after row 1's fragment began
        perm = _fill(frags, given, [0, 1], (), 2, 40, positions, np.zeros((40, 2), bool))
        assert (perm[12:, 1] == 0).all() and (perm[:10, 1] == 1).all(), perm[:, 1]
        assert (perm[30:, 0] == 1).all() and (perm[:10, 0] == 0).all(), perm[:, 0]
        assert (np.sort(perm, axis=1) == [0, 1]).all()
        assert (perm[10:, 0] == 1).sum() >= 28, perm[:, 0]  # changed by frame 12, not at the middle (20)


def test_where_two_filled_stretches_want_one_identity_a_labelled_fragment_keeps_its_own():
    """Rows A and B both want identity a from frame 12 (B's stretch has changed to it, A's not yet left
    it) while row C, whose stretch changed from c at frame 12, holds b in a labelled fragment from frame 15.
    The conflict is the two filled stretches': whichever keeps a, C keeps its fragment's b in every frame
    of it (the previous frames' choice, b for B and c for C, must not take it away), for every order of
    the rows and identities, and each frame is a permutation."""
    import itertools

    from lurebot_sim.perception.identities import Fragment, _fill

    for (a, b, c), (ra, rb, rc) in itertools.product(itertools.permutations(range(3)), repeat=2):
        frags = [Fragment(ra, 0, 9), Fragment(ra, 50, 59), Fragment(rb, 0, 9), Fragment(rb, 50, 59),
                 Fragment(rc, 0, 9), Fragment(rc, 15, 59)]
        given = {0: a, 1: c, 2: b, 3: a, 4: c, 5: b}
        perm = _fill(frags, given, [0, 1, 2], (), 3, 60)
        assert (np.sort(perm, axis=1) == [0, 1, 2]).all()
        for k, j in given.items():
            f = frags[k]
            assert (perm[f.first:f.last + 1, f.row] == j).all(), ((a, b, c), (ra, rb, rc), k)


def test_assign_takes_the_reported_positions_and_checks_their_shape():
    col = _collector_with_exchange()
    rows = np.array(col.position_rows, float)
    same = assign(col, np.ones((100, 2)), np.ones((100, 2), bool), positions=rows)
    np.testing.assert_array_equal(same.permutation,
                                  assign(col, np.ones((100, 2)), np.ones((100, 2), bool)).permutation)
    with pytest.raises(ValueError, match=r"positions must be \(frames, 2, 2\).*\(100, 3, 2\)"):
        assign(col, np.ones((100, 2)), np.ones((100, 2), bool), positions=np.zeros((100, 3, 2)))


def test_an_animal_hidden_under_another_is_found_under_it_and_only_there():
    from lurebot_sim.perception.identities import hidden_under

    t_n = 40
    pos = np.zeros((t_n, 4, 2))
    pos[:, 0] = np.stack([np.arange(t_n) * 2.0, np.zeros(t_n)], axis=1)  # the carrier swims along x
    pos[:, 1] = pos[:, 0] + [1.0, 0.5]  # lies on it ...
    pos[10:20, 1] = np.nan  # ... unseen for 10 frames, seen again on it
    pos[:, 2] = pos[:, 0] + [1.0, -0.5]
    pos[25:30, 2] = np.nan
    pos[30:, 2] += [50.0, 0.0]  # reappears far from the carrier: missed, not hidden
    pos[:, 3] = [200.0, 200.0]
    pos[:5, 3] = np.nan  # unseen at the start: no carrier known
    carrier = hidden_under(pos, reach_px=10.0)
    assert (carrier[10:20, 1] == 0).all() and (carrier[:10, 1] == -1).all() and (carrier[20:, 1] == -1).all()
    assert (carrier[:, 2] == -1).all() and (carrier[:, 3] == -1).all() and (carrier[:, 0] == -1).all()
    # followed: row 2 left from beside row 0 and came back elsewhere; frame by frame row 0 lay within reach of
    # where it was, so it lay in 0's blob; row 3, unseen alone far from every row, is not followed
    pos[34:37, 3] = np.nan
    followed = hidden_under(pos, reach_px=10.0, follow_px=5.0)
    np.testing.assert_array_equal(followed[:, 1], carrier[:, 1])  # the strict rule first, as it was
    assert (followed[25:30, 2] == 0).all() and (followed[:25, 2] == -1).all() and (followed[30:, 2] == -1).all()
    assert (followed[:, 3] == -1).all()
    # the chain breaks where no measured row lies within the step: the whole stretch keeps no carrier
    assert (hidden_under(pos, reach_px=10.0, follow_px=0.5)[:, 2] == -1).all()
    # the carrier (and the other fish beside it) unseen for a frame of it: nobody to lie under
    pos[15, 0] = pos[15, 2] = np.nan
    assert (hidden_under(pos, reach_px=10.0)[:, 1] == -1).all()


def test_an_unseen_stretch_is_followed_from_both_ends_and_meets_where_the_chains_lie_closest():
    """Row 2 goes unseen beside row 0 at frame 10 and is seen again at frame 30 beside row 1, which passed
    over row 0 at frame 14 (2 px from it). Followed forward alone, the chain stays with row 0 to the end;
    from the end it goes back with row 1 to frame 14 and on with row 0: the animal left with row 1."""
    from lurebot_sim.perception.identities import hidden_under

    t_n = 40
    k = np.arange(t_n)
    pos = np.zeros((t_n, 3, 2))
    pos[:, 0] = np.stack([k * 2.0, np.zeros(t_n)], axis=1)
    pos[:, 1] = np.stack([k * 2.0, 2.0 + 4.5 * np.abs(k - 14)], axis=1)  # 20 px from row 0 at frame 10
    pos[:, 2] = pos[:, 0] + [1.0, 1.0]
    pos[10:30, 2] = np.nan
    pos[30:, 2] = pos[30:, 1] + [3.0, 1.0]
    carrier = hidden_under(pos, reach_px=10.0, follow_px=8.0)
    assert (carrier[:10, 2] == -1).all() and (carrier[30:, 2] == -1).all()
    assert (carrier[10:14, 2] == 0).all() and (carrier[14:30, 2] == 1).all(), carrier[10:30, 2]
    # a step too short for the way back (row 1 moves 4.9 px a frame): the forward chain alone, as far as it goes
    assert (hidden_under(pos, reach_px=10.0, follow_px=4.5)[10:30, 2] == 0).all()
    # and where it breaks before the end (row 0 unseen at frame 20), nothing joins the two: no carrier at all
    pos[20, 0] = np.nan
    assert (hidden_under(pos, reach_px=10.0, follow_px=4.5)[:, 2] == -1).all()


def test_a_fragment_carrying_a_hidden_animal_does_not_hold_its_rows_exchange_after_it():
    """Rows 0 and 1 swim apart, come together (merged, frames 30-39), lie one on the other (40-69: one blob,
    measured by row 0 alone, row 1 hidden under it; the crops show the animal on top, 0) and part (merged
    70-79, apart from 80), the tracker's rows exchanged: row 0 leaves on animal 1. By its look row 0's
    fragment of 40-69 is animal 0, and the exchange must come after it, at the closest approach of the two
    rows as they part (frame 70, 2 px); told that row 0 carries row 1 there, the fragment says which two
    animals lie in the blob, not which is row 0's: the exchange may come before it, at the closest approach
    as they come together (frame 39, 2 px; the first of the two)."""
    from lurebot_sim.perception.identities import _carrying_fragments, fragments

    rng = np.random.default_rng(3)
    col = CropCollector(2, 30.0)
    h, w = col.config.crop_height, col.config.crop_width
    looks = [rng.uniform(40, 200, (h, w)), rng.uniform(40, 200, (h, w))]
    n_frames = 120
    px = np.zeros((n_frames, 2, 2))
    for t in range(n_frames):
        overlap, merged = 40 <= t < 70, 30 <= t < 40 or 70 <= t < 80
        gap = 0.0 if overlap else (2.0 + 2.0 * min(abs(t - 39), abs(t - 70)) if merged else 60.0)
        px[t] = [[100.0 + t, 100.0], [100.0 + t, 100.0 + gap]]
        clean = np.array([not merged, not (merged or overlap)])
        col.clean_rows.append(clean)
        col.position_rows.append(np.where([[True], [not overlap]], px[t], np.nan))
        animal = (0, 1) if t < 70 else (1, 0)
        for r in np.flatnonzero(clean):
            col.crops.append(np.clip(looks[animal[r]] + rng.normal(0, 10, (h, w)), 0, 255).astype(np.uint8))
            col.frame.append(t)
            col.row.append(int(r))
            col.nearest.append(np.inf if overlap else gap)
    px[40:70, 1] = px[40:70, 0]  # reported at its carrier's position
    carriers = np.full((n_frames, 2), -1)
    carriers[40:70, 1] = 0
    ones, measured = np.ones((n_frames, 2)), np.ones((n_frames, 2), bool)
    by_look = assign(col, ones, measured, positions=px).permutation
    told = assign(col, ones, measured, positions=px, carriers=carriers)
    # told: at frame 39, or 40 where the two lie on one point and the merge's points are given along their
    # smoothest paths (untangle_merges): the same place, before the fragment
    for perm, ats in ((by_look, (70,)), (told.permutation, (39, 40))):
        at = int(np.flatnonzero((perm != [0, 1]).any(axis=1))[0])
        assert at in ats, at
        np.testing.assert_array_equal(perm[:at], np.tile([0, 1], (at, 1)))
        np.testing.assert_array_equal(perm[at:], np.tile([1, 0], (n_frames - at, 1)))
    assert told.report["fragments_carrying"] == 1
    _, frame, row, clean, _ = col.arrays(n_frames)
    frags = fragments(clean, frame, row)
    assert [(frags[k].row, frags[k].first) for k in _carrying_fragments(frags, carriers, n_frames, 2)] == [(0, 40)]
    with pytest.raises(ValueError, match=r"carriers must be \(frames, 2\).*\(120, 3\)"):
        assign(col, ones, measured, carriers=np.full((n_frames, 3), -1))


def _collector_with_lost_evidence(n_frames=300, seed=1):
    """Three animals of different looks tracked by rows 0-2. Rows 0 and 1 merge at frames 80-99 and the
    tracker exchanges them there (at 90); at 100-119 they swim side by side, measured apart but
    within a body length of each other, merge again at 120-124 and part for good at 125. Row 2 swims
    apart all the while. The crossings alone cannot tell the exchange: their fragments at 100-119
    hold no crop of an animal alone, the only kind that describes an animal at a crossing. The
    stretches in which every animal is in a fragment (global fragments: 0-79, 100-119, 125-299) can."""
    rng = np.random.default_rng(seed)
    col = CropCollector(3, 30.0)
    h, w = col.config.crop_height, col.config.crop_width
    looks = [rng.uniform(40, 200, (h, w)) for _ in range(3)]

    def animal_of_row(t):
        return (0, 1, 2) if t < 90 else (1, 0, 2)

    for t in range(n_frames):
        merged = 80 <= t < 100 or 120 <= t < 125
        side_by_side = 100 <= t < 120
        clean = np.array([not merged, not merged, True])
        a = animal_of_row(t)
        gap = 4.0 if (merged or side_by_side) else 90.0
        pos = np.array([[100.0 + t, 100.0], [100.0 + t, 100.0 + gap], [100.0 + t, 400.0]])
        col.clean_rows.append(clean)
        col.position_rows.append(pos)
        for r in np.flatnonzero(clean):
            col.crops.append(np.clip(looks[a[r]] + rng.normal(0, 10, (h, w)), 0, 255).astype(np.uint8))
            col.frame.append(t)
            col.row.append(int(r))
            col.nearest.append(gap if r < 2 else 300.0)
    return col, animal_of_row


def test_global_fragments_identify_the_animals_the_crossings_lose():
    """The animals of every global fragment are identified against those of the longest one, all of
    them at once (``accumulate``): the exchange that no crossing could see is undone from frame 125 on;
    with the accumulation off (``global_threshold`` = 1) the identities stay exchanged."""
    col, animal_of_row = _collector_with_lost_evidence()
    conf, meas = np.ones((300, 3)), np.ones((300, 3), bool)

    def animal_of_identity(ids, frames):
        out = {}
        for t in frames:
            for r in range(3):
                out.setdefault(int(ids.permutation[t, r]), set()).add(animal_of_row(t)[r])
        return out

    ids = assign(col, conf, meas)
    assert ids.report["global_fragments_identified"] == 2 and ids.report["fragments_identified_globally"] == 7
    early = animal_of_identity(ids, range(0, 80))
    assert all(len(v) == 1 for v in early.values())
    assert animal_of_identity(ids, range(100, 120)) == early == animal_of_identity(ids, range(125, 300))
    # the global fragment's fragments carry the probability of the assignment that identified them
    assert np.all(ids.probability[125:] > 0.99) and np.all(ids.probability[:80] > 0.99)
    assert ids.report["identities_changed_at_crossings"] == 2  # the exchange, undone inside the first merge

    col.config = IdentityConfig(global_threshold=1.0)
    off = assign(col, conf, meas)
    assert off.report["global_fragments_identified"] == 0
    assert animal_of_identity(off, range(0, 80)) != animal_of_identity(off, range(125, 300))


def test_two_fragments_that_look_like_one_animal_do_not_name_the_less_certain_by_elimination():
    """Fragments 0 and 1 overlap in time and both lie nearest identity 0 (fragment 0 the closer);
    fragment 2 is elsewhere in time. Fragment 0 is named 0; fragment 1, whose nearest identity a
    fragment of this pass already holds, is left unnamed (excluding 0 would make it 1 with certainty);
    fragment 2, alone in its time, is named its nearest (1)."""
    from lurebot_sim.perception.identities import Fragment, _identify_alone

    means = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    z = np.array([[0.5, 0.0]] * 5 + [[2.0, 0.0]] * 5 + [[9.0, 0.0]] * 5)
    frags = [Fragment(0, 0, 4, np.arange(0, 5)), Fragment(1, 2, 6, np.arange(5, 10)),
             Fragment(2, 20, 24, np.arange(10, 15))]
    label, prob = {}, {}
    cfg = IdentityConfig()
    done = _identify_alone(range(3), frags, label, prob, z, lambda k: frags[k].crops, means, [0, 1, 2],
                           [0, 1, 2], cfg)
    assert label == {0: 0, 2: 1} and done == 2, label
    assert prob[0] >= cfg.global_threshold
    # without the conflict (fragment 0 held by an earlier pass), the exclusion names fragment 1 as before
    label, prob = {0: 0}, {0: 1.0}
    _identify_alone([1], frags, label, prob, z, lambda k: frags[k].crops, means, [0, 1, 2], [0, 1, 2], cfg)
    assert label.get(1) == 1, label


def test_a_blob_of_two_animals_takes_no_identity_from_a_third():
    """Animals 0 and 2 come together (frames 30-39), lie in one blob measured by row 0 (40-69, row 2 hidden
    under it) and part (70-79); animal 1 swims alone beside them (70 px, in their crossing), its row unclean
    at 30-39 and 70-79. The blob's crops
    resemble animal 1 more closely than animal 1's own noisier crops do. Told that row 0 carries row 2, the
    blob is no evidence of any animal: row 1's fragment of 40-69 is named 1 by its look, not by being what
    the blob is not."""
    rng = np.random.default_rng(5)
    col = CropCollector(3, 30.0)
    h, w = col.config.crop_height, col.config.crop_width
    looks = [rng.uniform(40, 200, (h, w)) for _ in range(3)]
    n_frames = 120
    px = np.zeros((n_frames, 3, 2))
    for t in range(n_frames):
        overlap, merged = 40 <= t < 70, 30 <= t < 40 or 70 <= t < 80
        gap = 0.0 if overlap else (2.0 + 2.0 * min(abs(t - 39), abs(t - 70)) if merged else 60.0)
        px[t] = [[100.0 + t, 100.0], [100.0 + t, 170.0], [100.0 + t, 100.0 - gap]]
        clean = np.array([not merged, not merged, not (merged or overlap)])
        col.clean_rows.append(clean)
        col.position_rows.append(np.where([[True], [True], [not overlap]], px[t], np.nan))
        for r in np.flatnonzero(clean):
            look, noise = (looks[1], 2.0) if (r == 0 and overlap) else (looks[r], 25.0 if r == 1 else 10.0)
            col.crops.append(np.clip(look + rng.normal(0, noise, (h, w)), 0, 255).astype(np.uint8))
            col.frame.append(t)
            col.row.append(int(r))
            col.nearest.append(70.0 if r == 1 else (70.0 if overlap else gap))
    px[40:70, 2] = px[40:70, 0]
    carriers = np.full((n_frames, 3), -1)
    carriers[40:70, 2] = 0
    ids = assign(col, np.ones((n_frames, 3)), np.ones((n_frames, 3), bool), positions=px, carriers=carriers)
    np.testing.assert_array_equal(ids.permutation[:, 1], np.ones(n_frames, int))
    assert ids.report["fragments_carrying"] == 1
    # no fragment named another row's animal: row 1's of 40-69 not named 0 or 2 by elimination (the filling
    # would mend it here, not in a crowd, where a stretch's neighbours are themselves unsure)
    assert ids.report["fragments_relabelled"] == 0 and ids.report["inner_fragments_identified"] == 0, ids.report


def test_the_points_of_a_merge_are_given_to_the_identities_along_their_smoothest_paths():
    """Two animals swim side by side 10 px apart (a merge from frame 10 to 19: their rows not measured
    alone); inside it the tracker's two points change rows at frame 14. Each identity keeps its animal
    through the merge, with the one exchange of rows where the points changed; turned off, or with a row
    fixed (the lure), the rows are left as they were. Alone (clean) frames are never touched."""
    from lurebot_sim.perception.identities import untangle_merges

    t_n = 30
    animal = np.stack([np.stack([np.arange(t_n) * 3.0, np.full(t_n, 100.0)], axis=1),
                       np.stack([np.arange(t_n) * 3.0, np.full(t_n, 110.0)], axis=1)], axis=1)
    rows = animal.copy()
    rows[14:20] = animal[14:20, ::-1]  # the points change rows inside the merge
    clean = np.ones((t_n, 2), bool)
    clean[10:20] = False
    perm = np.tile([0, 1], (t_n, 1))
    cfg = IdentityConfig()
    out, changed = untangle_merges(perm, rows, clean, 30.0, cfg)
    assert changed == 12
    np.testing.assert_array_equal(out[14:20], np.tile([1, 0], (6, 1)))
    np.testing.assert_array_equal(np.delete(out, np.s_[14:20], axis=0), np.tile([0, 1], (t_n - 6, 1)))
    placed = np.empty_like(rows)
    placed[np.arange(t_n)[:, None], out] = rows
    np.testing.assert_allclose(placed, animal)
    for off in ({"cfg": IdentityConfig(merge_body_lengths=0)}, {"fixed": (0,)}):
        same, n_changed = untangle_merges(perm, rows, clean, 30.0, off.get("cfg", cfg), off.get("fixed", ()))
        np.testing.assert_array_equal(same, perm)
        assert n_changed == 0
    # rows farther apart than the merge's reach are two merges of one row each: left alone
    far = rows.copy()
    far[:, 1, 1] += 100.0
    assert untangle_merges(perm, far, clean, 30.0, cfg)[1] == 0
    with pytest.raises(ValueError, match="merge_body_lengths must be >= 0; got -1"):
        IdentityConfig(merge_body_lengths=-1)
