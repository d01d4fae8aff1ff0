"""The top tracker on synthetic frames with exact ground truth (no MuJoCo).

Each hard case of a real video is scripted: a fish alone, two fish crossing
(one merged blob), a dropped frame, a fish at the wall, a sudden light change,
a background learnt then frozen, and the configuration actually applied.
"""

import numpy as np
import pytest

from lurebot_sim.perception.synthetic import FishShape, draw_top_frame, world_to_pixel
from lurebot_sim.perception.tracker import Tracker, TrackerConfig

PX = 0.001232759  # m per pixel of the synthetic camera


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def run(frames, config=None, hints=None):
    tr = Tracker(config or TrackerConfig())
    out = [tr.update(f, lure_hint=None if hints is None else hints[k]) for k, f in enumerate(frames)]
    return tr, out


def straight_line(n=120, speed=0.05, start=(-0.1, -0.05), heading=0.4, dt=1 / 30):
    t = np.arange(n) * dt
    p = np.array(start) + speed * t[:, None] * np.array([np.cos(heading), np.sin(heading)])
    return p, np.full(n, heading)


def test_single_fish_position_and_heading_match_the_drawn_truth():
    p, h = straight_line()
    frames = [draw_top_frame(p[k:k + 1], h[k:k + 1]) for k in range(len(p))]
    tr, out = run(frames, TrackerConfig(n_targets=1))
    pos = np.array([r.positions[0] for r in out])
    err = np.linalg.norm(pos - world_to_pixel(p), axis=1)
    assert np.all(np.isfinite(err))
    # threshold + 3x3 dilation of an anti-aliased silhouette: sub-pixel centroids
    assert np.median(err) < 0.5 and err.max() < 1.0, err.max()
    herr = np.degrees(np.abs(wrap(np.array([r.headings[0] for r in out]) - h)))
    assert np.median(herr) < 2.0 and herr.max() < 10.0
    assert tr.counts["heading_from_shape"] > 0.9 * len(p)


@pytest.mark.parametrize("heading", np.linspace(-np.pi, np.pi, 13)[:-1])
def test_head_is_told_from_tail_at_rest(heading):
    # No motion, so the silhouette alone must give the direction (no flip by 180°).
    img = draw_top_frame([[0.03, -0.02]], [heading])
    tr, out = run([img], TrackerConfig(n_targets=1))
    assert abs(np.degrees(wrap(out[0].headings[0] - heading))) < 5.0


def test_corner_heading_option_runs_and_counts_its_fallbacks():
    p, h = straight_line(n=60)
    frames = [draw_top_frame(p[k:k + 1], h[k:k + 1]) for k in range(len(p))]
    tr, out = run(frames, TrackerConfig(n_targets=1, heading_cue="corners"))
    decided = tr.counts["heading_from_shape"] + tr.counts["heading_from_motion"] + tr.counts["heading_from_previous"]
    assert decided + tr.counts["heading_unknown"] == len(p)
    herr = np.degrees(np.abs(wrap(np.array([r.headings[0] for r in out[5:]]) - h[5:])))
    assert np.median(herr) < 10.0


def crossing(n=150, dt=1 / 30):
    """Two fish on straight lines that cross at the origin at the same moment (one merged blob)."""
    t = (np.arange(n) - n / 2) * dt
    v = 0.08
    a = np.stack([v * t, 0.0 * t], 1) + [0.0, 0.004]
    b = np.stack([v * t * np.cos(2.0), v * t * np.sin(2.0)], 1)
    pos = np.stack([a, b], 1)
    head = np.stack([np.zeros(n), np.full(n, 2.0)], 1)
    return pos, head


def identity_map(out, truth_px):
    """Which tracker identity follows which agent, judged on the first measured frame."""
    r = out[0]
    d = np.linalg.norm(r.positions[:, None] - truth_px[0][None], axis=2)
    return np.argmin(d, axis=1)


def test_crossing_fish_keep_their_identities_through_a_merged_blob():
    pos, head = crossing()
    frames = [draw_top_frame(pos[k], head[k]) for k in range(len(pos))]
    tr, out = run(frames)
    truth_px = world_to_pixel(pos)
    m = identity_map(out, truth_px)
    assert sorted(m) == [0, 1]
    assert tr.counts["merged_blob_splits"] > 0, "the crossing must produce merged blobs"
    err = np.array([np.linalg.norm(out[k].positions - truth_px[k][m], axis=1) for k in range(len(pos))])
    # after the crossing the identities are where they were: no (permanent) swap
    assert np.all(err[-30:] < 1.0), err[-30:].max()
    # while merged, the parts stay within a body length of the truth
    assert np.nanmax(err) < 35e-3 / PX


def test_a_dropped_frame_coasts_and_keeps_identities():
    pos, head = crossing(n=90)
    pos = pos + [0.06, 0.0]  # far apart at the start, so they are never merged around the drop
    frames = [draw_top_frame(pos[k], head[k]) for k in range(len(pos))]
    frames[20] = None
    frames[21] = None
    tr, out = run(frames)
    assert tr.counts["dropped_frames"] == 2
    assert np.all(np.isnan(out[20].positions)) and np.all(out[20].measured == 0)
    assert np.all(np.isfinite(out[21].predicted))
    truth_px = world_to_pixel(pos)
    m = identity_map(out, truth_px)
    # the prediction over the gap is the constant-velocity extrapolation: within a pixel
    assert np.all(np.linalg.norm(out[21].predicted - truth_px[21][m], axis=1) < 1.0)
    assert np.all(np.linalg.norm(out[22].positions - truth_px[22][m], axis=1) < 1.0)


@pytest.mark.parametrize("along_wall", [True, False])
def test_a_fish_at_the_wall_is_still_detected(along_wall):
    # The mask (200 px = 0.2466 m) cuts a fish whose snout reaches past it.
    r = 0.236
    p = np.array([[r, 0.0]])
    h = np.array([np.pi / 2 if along_wall else 0.0])
    tr, out = run([draw_top_frame(p, h)], TrackerConfig(n_targets=1))
    assert out[0].measured[0]
    err = np.linalg.norm(out[0].positions[0] - world_to_pixel(p[0]))
    if along_wall:
        assert err < 1.0
    else:
        # the cut snout pulls the centroid inwards, but the fish is still found within a few mm
        assert 0.5 < err < 4e-3 / PX


def test_a_fish_inside_a_dark_ring_is_still_found():
    # Barrel distortion can pull the dark wall ring inside the mask: the fish sits in its hole.
    import cv2

    img = draw_top_frame([[0.05, 0.02]], [0.3])
    cv2.circle(img, (256, 256), 196, 30, 6)
    tr, out = run([img], TrackerConfig(n_targets=1))
    assert out[0].measured[0]
    assert np.linalg.norm(out[0].positions[0] - world_to_pixel(np.array([0.05, 0.02]))) < 1.0
    assert tr.counts["rejected_blobs_area"] >= 1  # the ring itself


def light_episode(n=120, step_at=60, factor=0.6):
    p, h = straight_line(n=n, speed=0.05)
    q, g = straight_line(n=n, speed=0.05, start=(0.05, 0.1), heading=-2.0)
    pos, head = np.stack([p, q], 1), np.stack([h, g], 1)
    frames = [draw_top_frame(pos[k], head[k], brightness=(factor if k >= step_at else 1.0)) for k in range(n)]
    return pos, frames


def test_a_sudden_light_change_is_normalised_and_counted():
    pos, frames = light_episode()
    tr, out = run(frames, TrackerConfig(learn_frames=30))
    assert tr.counts["light_changes"] >= 1
    assert tr.counts["light_normalised_frames"] >= 55
    truth_px = world_to_pixel(pos)
    m = identity_map(out, truth_px)
    err = np.array([np.linalg.norm(out[k].positions - truth_px[k][m], axis=1) for k in range(len(frames))])
    # rescaling a 0.6× frame re-quantises it: silhouette pixels at the threshold may flip
    assert np.all(err < 1.5) and np.median(err[60:]) < 0.5, err.max()


def test_without_light_normalisation_the_same_change_breaks_tracking():
    # The check above can fail: a 40 % darker tank falls under the threshold everywhere.
    pos, frames = light_episode()
    tr, out = run(frames, TrackerConfig(learn_frames=30, normalise_light=False))
    assert not all(r.measured.all() for r in out[60:])


def test_frozen_background_removes_what_was_there_while_learning():
    # A dark dish lies in the tank during learning; once frozen, only the moving fish is foreground.
    still = draw_top_frame([[0.1, 0.1]], [0.0], shapes=[FishShape(length=0.03, width=0.012)])
    p, h = straight_line(n=40, speed=0.05, start=(-0.1, -0.1))
    frames = []
    for k in range(40):
        f = draw_top_frame(p[k:k + 1], h[k:k + 1])
        frames.append(np.minimum(f, still))
    tr, out = run(frames, TrackerConfig(n_targets=2, learn_frames=20, mog2_history=20))
    assert tr.frozen
    assert out[5].n_blobs == 2, "while learning, the dish is dark enough to be seen"
    later = out[25:]
    assert all(r.n_blobs == 1 for r in later), [r.n_blobs for r in later]
    for k, r in enumerate(later):
        assert r.measured.sum() == 1
        assert np.linalg.norm(r.positions[r.measured][0] - world_to_pixel(p[25 + k])) < 1.0


def test_lure_hint_fixes_identity_zero_on_the_lure():
    pos, head = crossing()
    frames = [draw_top_frame(pos[k], head[k]) for k in range(len(pos))]
    truth_px = world_to_pixel(pos)
    # agent 1 is the lure: its pose comes from the bottom camera as a hint
    tr, out = run(frames, hints=truth_px[:, 1])
    err = np.array([np.linalg.norm(out[k].positions[0] - truth_px[k][1]) for k in range(len(pos))])
    assert np.nanmax(err) < 35e-3 / PX
    assert np.all(err[-30:] < 1.0)


@pytest.mark.parametrize("gain", [0.0, 0.3, 1.0])
def test_a_slipped_lure_is_followed_by_its_own_motion(gain):
    # The robot (hint) drives away from the lure after 30 frames: the lure stays identity 0, whether or not
    # the tracker learns the lure's offset from the hint.
    p, h = straight_line(n=80, speed=0.03)
    q, g = straight_line(n=80, speed=0.03, start=(0.05, 0.1), heading=-2.0)
    pos, head = np.stack([p, q], 1), np.stack([h, g], 1)
    frames = [draw_top_frame(pos[k], head[k]) for k in range(len(pos))]
    truth_px = world_to_pixel(pos)
    hints = truth_px[:, 1].copy()
    hints[30:] += np.linspace(0, 120, 50)[:, None] * [1.0, 0.5]
    tr, out = run(frames, TrackerConfig(lure_offset_gain=gain), hints=hints)
    err = np.array([np.linalg.norm(out[k].positions[0] - truth_px[k][1]) for k in range(len(pos))])
    assert np.all(err < 1.0), err.max()
    assert tr.counts["lure_hint_ignored"] > 0 and tr.counts["lost_tracks"] == 0


@pytest.mark.parametrize("lead_m", [0.02, 0.025])  # inside the 3 cm capture radius
def test_a_fish_passing_under_the_robot_takes_the_trailing_lure_unless_its_offset_is_learnt(lead_m):
    # The robot (the hint) runs lead_m ahead of the lure, as before a slip; a fish overtakes the lure, merges
    # with it and passes under the robot. With the hint alone (BOBI) identity 0 goes to the fish; with the
    # lure's offset from the hint learnt while the two were apart, it stays on the lure.
    n, dt = 90, 1 / 30
    t = np.arange(n) * dt
    lure = np.stack([-0.10 + 0.06 * t, np.zeros(n)], 1)
    fish = np.stack([-0.14 + 0.12 * t, np.full(n, 0.006)], 1)
    pos = np.stack([lure, fish], 1)
    frames = [draw_top_frame(pos[k], np.zeros(2)) for k in range(n)]
    truth_px = world_to_pixel(pos)
    hints = truth_px[:, 0] + [lead_m / PX, 0.0]
    errors = {}
    for gain in (0.0, 1.0):
        _, out = run(frames, TrackerConfig(lure_offset_gain=gain), hints=hints)
        errors[gain] = np.array([np.linalg.norm(out[k].positions[0] - truth_px[k][0]) for k in range(n)])
    assert np.all(errors[1.0] < 1.0), errors[1.0].max()
    apart = 0.5 * np.linalg.norm(truth_px[-30:, 1] - truth_px[-30:, 0], axis=1)
    assert np.all(~(errors[0.0][-30:] < apart)), errors[0.0][-30:]  # on the fish (or lost: NaN)


@pytest.mark.parametrize("capture_px, stays", [(24.0, True), (30.0, False)])
def test_a_robot_beyond_the_capture_radius_no_longer_places_the_lure(capture_px, stays):
    # A still lure; from frame 20 the robot (the hint) stands 27 px (3.3 cm) away, under a fish that has just
    # come into view. Within the capture radius the lure would ride the robot and the fish would take its
    # identity; beyond it the lure has slipped and keeps its own place.
    n, gap_px = 40, 27.0
    lure = np.zeros((n, 2))
    fish = np.full((n, 2), np.nan)
    fish[20:] = [0.0, gap_px * PX]  # beside it, not end to end
    pos = np.stack([lure, fish], 1)
    frames = [draw_top_frame(pos[k], np.zeros(2)) for k in range(n)]
    truth_px = world_to_pixel(np.nan_to_num(pos, nan=0.0))
    hints = truth_px[:, 0].copy()
    hints[20:] = truth_px[20:, 1]
    _, out = run(frames, TrackerConfig(lure_offset_gain=0.3, lure_offset_max_px=capture_px), hints=hints)
    err = np.array([np.linalg.norm(out[k].positions[0] - truth_px[k][0]) for k in range(20, n)])
    if stays:
        assert np.all(err < 1.0), err
    else:
        assert np.all(~(err < 0.5 * gap_px)), err  # on the fish


def test_the_lures_offset_gain_is_checked():
    with pytest.raises(ValueError, match="lure_offset_gain"):
        TrackerConfig(lure_offset_gain=1.5)


def test_mog2_settings_are_applied():
    cfg = TrackerConfig(mog2_history=77, mog2_var_threshold=9.5, mog2_detect_shadows=True)
    tr = Tracker(cfg)
    assert tr._mog2.getHistory() == 77
    assert tr._mog2.getVarThreshold() == pytest.approx(9.5)
    assert tr._mog2.getDetectShadows() is True


@pytest.mark.parametrize("field,value", [("threshold", 300), ("n_targets", 0), ("min_area_px", -1.0),
                                         ("heading_cue", "tail"), ("velocity_alpha", 0.0)])
def test_bad_settings_are_refused_by_name(field, value):
    with pytest.raises(ValueError, match=field):
        TrackerConfig(**{field: value})


def test_unknown_setting_is_refused():
    with pytest.raises(ValueError, match="threshhold"):
        TrackerConfig.from_dict({"threshhold": 120})


def test_frame_of_wrong_shape_is_refused():
    with pytest.raises(ValueError, match="shape"):
        Tracker().update(np.zeros((100, 100), np.uint8))


def test_contours_of_boxes_come_in_the_whole_images_order():
    """Blobs (with holes, rings and blobs in holes) drawn inside boxes that do not touch: the boxes' outer
    contours, offset and merged, are the whole image's, point for point and in its order."""
    import cv2

    rng = np.random.default_rng(4)
    n_blobs = 0
    for _ in range(300):
        img = np.zeros((200, 200), np.uint8)
        boxes = []
        for x0, y0 in ((5, 5), (110, 8), (8, 120), (120, 115)):
            w, h = (int(v) for v in rng.integers(10, 70, 2))
            box = (x0, y0, x0 + w, y0 + h)
            boxes.append(box)
            for _ in range(int(rng.integers(1, 5))):
                c = (int(rng.integers(x0 + 1, x0 + w - 1)), int(rng.integers(y0 + 1, y0 + h - 1)))
                axes = (int(rng.integers(1, 15)), int(rng.integers(1, 10)))
                cv2.ellipse(img, c, axes, float(rng.uniform(0, 180)), 0, 360, int(rng.choice([0, 255])),
                            int(rng.choice([-1, 1, 2])))
            img[[y0, y0 + h - 1], x0:x0 + w] = 0  # a zero frame about each box's blobs
            img[y0:y0 + h, [x0, x0 + w - 1]] = 0
        keep = np.zeros_like(img)
        for x0, y0, x1, y1 in boxes:
            keep[y0:y1, x0:x1] = img[y0:y1, x0:x1]
        whole = Tracker._outer_contours(keep)
        parts = Tracker._outer_contours(keep, boxes)
        assert len(whole) == len(parts)
        for a, b in zip(whole, parts):
            np.testing.assert_array_equal(a, b)
        n_blobs += len(whole)
    assert n_blobs > 1000


def test_the_region_path_needs_a_quiet_still_frame_and_an_unscaled_light():
    pos, frames = light_episode(n=90, step_at=60)
    empty = draw_top_frame(np.zeros((0, 2)), [])
    with pytest.raises(ValueError, match="frozen background"):
        Tracker().set_still(empty)
    whole, boxed = Tracker(), Tracker()
    for tr in (whole, boxed):
        tr.set_background(empty)
    assert not boxed.set_still(frames[0])  # a still frame with fish in it
    assert boxed.set_still(empty)
    truth = world_to_pixel(pos)
    for k, f in enumerate(frames):
        lo, hi = truth[k].min(axis=0).astype(int) - 30, truth[k].max(axis=0).astype(int) + 30
        regions = [(lo[0], lo[1], hi[0], hi[1])]  # one box about both fish
        a, b = whole.update(f), boxed.update(f, regions=regions)
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.headings, b.headings)
    # the darker frames are rescaled (every pixel moves): the whole frame is tracked then
    assert boxed.counts["light_normalised_frames"] == 30
    assert boxed.region_counts["region_fallback_frames"] == 30 and boxed.region_counts["region_frames"] == 60
    # boxes that touch once grown by the dilation: the whole frame
    boxed.update(frames[0], regions=[(100, 100, 150, 150), (152, 100, 200, 150)])
    assert boxed.region_counts["region_fallback_frames"] == 31


def test_a_blob_is_not_cut_for_a_track_whose_fish_swims_free():
    """Fish A is larger than B and C (its blob 1.45 animals' area: kept for a split, but one animal).
    After a wrong association B's track sits on A too. While B's blob is left unclaimed, A's blob is not
    cut for the second track (it would keep both tracks on A and leave B untracked): that track coasts,
    re-links to B, and every fish is tracked again by its own track."""
    from lurebot_sim.perception.autoconfig import autoconfigure, sample_frames
    from lurebot_sim.perception.synthetic import FishShape

    n = 90
    shapes = [FishShape(length=0.042, width=0.0078), FishShape(), FishShape()]
    pa, ha = straight_line(n, speed=0.08, start=(-0.15, -0.03), heading=0.3)
    pb, hb = straight_line(n, speed=0.08, start=(-0.12, 0.01), heading=0.25)
    pc, hc = straight_line(n, speed=0.06, start=(-0.05, -0.12), heading=1.2)
    pos, head = np.stack([pa, pb, pc], axis=1), np.stack([ha, hb, hc], axis=1)
    frames = [draw_top_frame(pos[k], head[k], shapes=shapes) for k in range(n)]
    truth = world_to_pixel(pos)
    sampled, first = sample_frames(iter(frames), n)
    ac = autoconfigure(sampled, 3, first, fps=30.0)
    assert ac.config.split_method == "kmeans" and ac.config.relink_speed_px > 0
    tr = Tracker(ac.config, frames[0].shape, mask=ac.mask)
    tr.set_background(ac.background)
    for k in range(20):
        tr.update(frames[k])
    on_b = min(tr.tracks, key=lambda t: np.linalg.norm(t.position - truth[19, 1]))
    on_a = min(tr.tracks, key=lambda t: np.linalg.norm(t.position - truth[19, 0]))
    on_b.position, on_b.velocity = on_a.position.copy(), on_a.velocity.copy()
    splits = tr.counts["merged_blob_splits"]
    out = [tr.update(frames[k]) for k in range(20, 40)]
    assert tr.counts["merged_blob_splits"] == splits  # A's blob is not cut for the extra track
    out += [tr.update(frames[k]) for k in range(40, n)]
    d = np.linalg.norm(out[-1].positions[:, None] - truth[-1][None], axis=2)
    assert np.all(np.nanmin(d, axis=0) < 2.0) and sorted(np.nanargmin(d, axis=1)) == [0, 1, 2], d


def _det(x, y):
    from lurebot_sim.perception.tracker import Detection

    return Detection(np.array([x, y], float), 300.0, 0.0, 0.0, False)


def test_a_track_hidden_under_another_is_looked_for_beside_it():
    """Track 1 stopped being measured beside track 0 (its fish lies under 0's) 40 frames ago and 0 has swum on
    100 px; track 2 was lost alone 40 px from there. Two blobs appear: one beside 0 (1's fish coming out from
    under it) and one where 1 vanished (2's fish back). Looked for at its own last position, 1 would take 2's
    fish and 2 would take 1's; carried by 0, each takes its own."""
    from lurebot_sim.perception.tracker import Track

    def tracker(carry):
        cfg = TrackerConfig(n_targets=3, max_match_distance_px=15.0, relink_speed_px=3.0, max_predict_frames=5,
                            carry_hidden_px=carry)
        tr = Tracker(cfg)
        tr.frame_index = 60
        a = Track(0, np.array([200.0, 100.0]), np.array([2.5, 0.0]), last_frame=60)
        # predictions capped at 5 frames, as the footage's settings are (autoconfig)
        b = Track(1, np.array([100.0, 100.0]), np.array([2.5, 0.0]), last_frame=20, coasting=40, max_predict=5)
        c = Track(2, np.array([140.0, 100.0]), np.zeros(2), last_frame=20, coasting=40, max_predict=5)
        b.carrier = 0 if carry else None
        tr.tracks = [a, b, c]
        return tr

    beside, back = _det(200.0, 112.0), _det(101.0, 100.0)
    for carry, want in ((None, {1: back, 2: beside}), (20.0, {1: beside, 2: back})):
        tr = tracker(carry)
        matched = {0: _det(200.0, 100.0)}
        left = tr._relink([beside, back], matched, None)
        assert not left and all(matched[k] is d for k, d in want.items()), carry


def test_a_track_that_vanishes_beside_a_measured_one_is_carried_only_within_reach():
    from lurebot_sim.perception.tracker import Track

    for far, carrier in ((10.0, 0), (30.0, None)):
        tr = Tracker(TrackerConfig(n_targets=2, carry_hidden_px=20.0))
        tr.frame_index = 5
        tr.tracks = [Track(0, np.array([50.0, 50.0]), last_frame=4), Track(1, np.array([50.0 + far, 50.0]), last_frame=4)]
        tr._result({0: _det(52.0, 50.0)}, 1)
        assert tr.tracks[1].coasting == 1 and tr.tracks[1].carrier == carrier
        tr.frame_index = 6
        tr._result({0: _det(54.0, 50.0), 1: _det(54.0 + far, 51.0)}, 2)
        assert tr.tracks[1].carrier is None  # measured again: carried no more


def test_a_blob_no_track_takes_within_its_gate_goes_to_a_waiting_track_within_reach():
    """Track 1 went unmeasured one frame ago at (100, 100) while its fish swam on, hidden beside another; it
    comes out 50 px off, beyond the gate (15 + 3 px). With every identity taken the blob is one of the
    waiting tracks' animals: within ``relink_reach_px`` it goes to the waiting track (confidence 0,
    counted), beyond it or off it stays free, as does a blob smaller than an animal."""
    from lurebot_sim.perception.tracker import Detection, Track

    def blob(x, area):
        return Detection(np.array([x, 100.0]), area, 0.0, 0.0, False, pixel_area=area)

    for reach, area, linked in ((None, 300.0, False), (60.0, 300.0, True), (40.0, 300.0, False),
                                (60.0, 150.0, False)):
        cfg = TrackerConfig(n_targets=2, max_match_distance_px=15.0, relink_speed_px=3.0, single_area_px=300.0,
                            relink_reach_px=reach)
        tr = Tracker(cfg)
        tr.frame_index = 11
        tr.tracks = [Track(0, np.array([300.0, 300.0]), last_frame=11), Track(1, np.array([100.0, 100.0]), last_frame=10)]
        matched = {0: blob(300.0, 300.0)}
        free = [blob(150.0, area)]
        left = tr._relink(free, matched, None)
        assert (1 in matched) == linked and len(left) == (0 if linked else 1), (reach, area)
        # counted only where it can happen: a tracker without it keeps the counts it always had
        assert tr.counts.get("relinked_beyond_gate") == (None if reach is None else int(linked))
        if linked:
            assert matched[1] is free[0] and tr._conf[1] == 0.0 and not tr.tracks[1].lost
    # what an animal's size is must be known
    with pytest.raises(ValueError, match="relink_reach_px = 60.0 needs it"):
        TrackerConfig(n_targets=2, relink_speed_px=3.0, relink_reach_px=60.0)


def test_a_carried_track_is_looked_for_beside_its_carrier_only_while_the_carrier_is_measured():
    """Track 1 lies under track 0 (carried, 40 frames unseen: a gate widened to 15 + 3 x 40 px); track 2 was lost
    alone 60 px off. A blob appears 40 px from the carrier: another animal, not the hidden one, which comes out
    beside its carrier. Carried, track 1 does not take it (its gate stays 15 px while 0 is measured); track 2 does.
    With the carrier unmeasured, track 1's gate widens again and it takes the nearer blob."""
    from lurebot_sim.perception.tracker import Track

    def tracker():
        cfg = TrackerConfig(n_targets=3, max_match_distance_px=15.0, relink_speed_px=3.0, max_predict_frames=5,
                            carry_hidden_px=20.0)
        tr = Tracker(cfg)
        tr.frame_index = 60
        a = Track(0, np.array([200.0, 100.0]), np.zeros(2), last_frame=60)
        b = Track(1, np.array([200.0, 100.0]), np.zeros(2), last_frame=20, coasting=40, max_predict=5)
        c = Track(2, np.array([300.0, 100.0]), np.zeros(2), last_frame=20, coasting=40, max_predict=5)
        b.carrier = 0
        tr.tracks = [a, b, c]
        return tr

    other = _det(240.0, 100.0)
    tr = tracker()
    matched = {0: _det(200.0, 100.0)}
    assert not tr._relink([other], matched, None) and matched[2] is other and 1 not in matched
    tr = tracker()
    matched = {}  # the carrier unmeasured this frame: nobody to lie under
    assert not tr._relink([other], matched, None) and matched[1] is other and 2 not in matched
