"""Self-configuration and the N-animal machinery on synthetic frames with exact ground truth.

The frames are drawn by ``lurebot_sim.perception.synthetic`` (area-averaged silhouettes),
so the arena, the animal size and every position are known exactly.
"""

import cv2
import numpy as np
import pytest

from lurebot_sim.perception.autoconfig import autoconfigure, find_arena, load_settings
from lurebot_sim.perception.synthetic import TANK_RADIUS_M, TOP_M_PER_PX, draw_top_frame, world_to_pixel
from lurebot_sim.perception.tracker import Tracker, TrackerConfig


def circling(n_fish, n_frames, radius=0.12, speed=0.6, seed=0):
    """Fish on concentric circles at different phases (headings along the motion)."""
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0, 2 * np.pi, n_fish)
    rad = radius * (0.5 + np.arange(n_fish) / max(n_fish, 1))
    t = np.arange(n_frames)[:, None] / 30.0
    a = phase + speed * t * (1 + 0.3 * np.arange(n_fish)) / (rad / radius)
    p = np.stack([rad * np.cos(a), rad * np.sin(a)], axis=2)
    return p, a + np.pi / 2


def tracked(frames, n, **over):
    ac = autoconfigure(frames[::2], n, frames[:30], overrides=over)
    tr = Tracker(ac.config, frames[0].shape, mask=ac.mask)
    tr.set_background(ac.background)
    return ac, tr, [tr.update(f) for f in frames]


def test_the_circular_tank_and_the_animal_size_are_found():
    p, h = circling(3, 120)
    frames = [draw_top_frame(p[k], h[k]) for k in range(len(p))]
    ac = autoconfigure(frames[::2], 3, frames[:30])
    c = ac.config
    assert c.mask_shape == "circle"
    # the drawn tank: centred, radius R / (m per px)
    np.testing.assert_allclose(c.mask_centre_px, (255.5, 255.5), atol=1.0)
    assert c.mask_radius_px == pytest.approx(TANK_RADIUS_M / TOP_M_PER_PX, abs=1.5)
    assert c.polarity == "dark"
    # one fish alone, thresholded at the derived margin: its area is the single-animal size
    one = draw_top_frame(np.array([[0.0, 0.0]]), np.array([0.0]))
    empty = draw_top_frame(np.empty((0, 2)), np.empty(0))
    area = int(((empty.astype(int) - one) > c.background_margin).sum())
    assert c.single_area_px == pytest.approx(area, rel=0.1)
    assert ac.report["origin"]["single_area_px"] == "derived"
    assert ac.report["origin"]["mask_radius_px"] == "derived"


def test_rectangle_and_open_arenas():
    img = np.full((200, 300), 40, np.uint8)
    img[20:181, 30:271] = 190
    arena = find_arena(img)
    assert arena["shape"] == "rectangle"
    assert arena["rect_px"] == [30.0, 20.0, 270.0, 180.0]
    flat = np.full((200, 300), 180, np.uint8)
    flat[:, 250:] = 200  # a brighter strip is no surround
    assert find_arena(flat)["shape"] == "none"


def test_overrides_win_and_are_recorded():
    p, h = circling(2, 60)
    frames = [draw_top_frame(p[k], h[k]) for k in range(len(p))]
    ac = autoconfigure(frames, 2, frames[:30], overrides={"background_margin": 50, "mask_shape": "none"})
    assert ac.config.background_margin == 50 and ac.config.mask_shape == "none"
    assert ac.report["origin"]["background_margin"] == "override"
    assert ac.mask.min() == 255


def test_light_animals_on_a_dark_floor_are_tracked_as_well():
    p, h = circling(2, 90)
    frames = [255 - draw_top_frame(p[k], h[k]) for k in range(len(p))]
    ac, tr, out = tracked(frames, 2)
    assert ac.config.polarity == "light"
    truth = world_to_pixel(p.reshape(-1, 2)).reshape(p.shape)
    pos = np.array([r.positions for r in out])
    # identities in order of appearance: match each to its nearest true fish on frame 0
    order = [int(np.argmin(np.linalg.norm(truth[0] - q, axis=1))) for q in pos[0]]
    err = np.linalg.norm(pos - truth[:, order], axis=2)
    assert np.nanmax(err) < 1.0


def test_crossing_fish_keep_their_identities_through_a_merged_blob():
    # two fish crossing at right angles through the same point at the same time
    n = 90
    t = (np.arange(n) - n // 2) / 30.0
    v = 0.06
    p = np.stack([np.column_stack([v * t, np.zeros(n)]), np.column_stack([np.zeros(n), v * t])], axis=1)
    h = np.column_stack([np.zeros(n), np.full(n, np.pi / 2)])
    frames = [draw_top_frame(p[k], h[k]) for k in range(n)]
    ac, tr, out = tracked(frames, 2)
    truth = world_to_pixel(p.reshape(-1, 2)).reshape(p.shape)
    pos = np.array([r.positions for r in out])
    order = [int(np.argmin(np.linalg.norm(truth[0] - q, axis=1))) for q in pos[0]]
    err = np.linalg.norm(pos - truth[:, order], axis=2)
    # the same fish at the end as at the start (a swap would put each ~ the fish spacing off)
    assert np.all(err[-10:] < 1.5)
    assert tr.counts["merged_blob_splits"] > 0 and tr.counts["merge_events"] >= 1
    ev = tr.finish()
    assert ev and ev[0]["ids"] == [0, 1] and ev[0]["split"] == "kmeans"
    conf = np.array([r.identity_confidence for r in out])
    merged = np.array([r.merged.any() for r in out])
    assert np.all((conf[np.isfinite(conf)] >= 0) & (conf[np.isfinite(conf)] <= 1))
    # less sure while merged than when far apart
    assert np.nanmean(conf[merged]) < np.nanmean(conf[:10])


def test_a_track_lost_for_a_few_frames_is_relinked_by_the_global_assignment():
    n = 60
    p, h = circling(2, n, speed=0.4)
    p = p.copy()
    p[25:31, 0] = np.nan  # fish 0 hidden for 6 frames
    frames = [draw_top_frame(p[k], h[k]) for k in range(n)]
    ac = autoconfigure(frames[::2], 2, frames[:20])
    cfg = TrackerConfig.from_dict({**ac.config.to_dict(), "max_coast_frames": 2})
    tr = Tracker(cfg, frames[0].shape, mask=ac.mask)
    tr.set_background(ac.background)
    out = [tr.update(f) for f in frames]
    truth = world_to_pixel(p.reshape(-1, 2)).reshape(p.shape)
    pos = np.array([r.positions for r in out])
    order = [int(np.argmin(np.linalg.norm(truth[0] - q, axis=1))) for q in pos[0]]
    err = np.linalg.norm(pos - truth[:, order], axis=2)
    assert tr.counts["lost_tracks"] >= 1 and tr.counts["relinked_tracks"] >= 1
    assert np.nanmax(err[31:]) < 1.0  # the same identity, not a swap nor a new one
    assert not any(r.measured[order[0]] for r in out[25:31])


def test_bad_settings_files_name_the_file_and_the_key(tmp_path):
    bad = tmp_path / "t.json"
    bad.write_text("{ not json")
    with pytest.raises(ValueError, match=r"t\.json: not valid JSON"):
        load_settings(bad)
    bad.write_text('{"max_match_distance_px": "fast"}')
    with pytest.raises(ValueError, match=r"t\.json: \[tracker\] max_match_distance_px: must be a number; got str 'fast'"):
        load_settings(bad)
    bad.write_text('{"settings": {"treshold": 3}, "format": "lurebot-sim tracker settings v1"}')
    with pytest.raises(ValueError, match=r"t\.json: \[tracker\] treshold: unknown key \(did you mean 'threshold'\?\)"):
        load_settings(bad)
    bad.write_text('{"min_area_px": 500, "max_area_px": 100}')
    with pytest.raises(ValueError, match=r"t\.json: \[tracker\] min_area_px: must be below max_area_px = 100.0; got 500.0"):
        load_settings(bad)
    bad.write_text('[1, 2]')
    with pytest.raises(ValueError, match=r"t\.json: tracker settings must be a JSON object"):
        load_settings(bad)
    with pytest.raises(ValueError, match="cannot read"):
        load_settings(tmp_path / "missing.json")


def test_hidden_tracks_are_carried_one_body_length_unless_identities_are_by_motion_alone():
    n = 40
    p, h = circling(2, n, speed=0.4)
    frames = [draw_top_frame(p[k], h[k]) for k in range(n)]
    ac = autoconfigure(frames[::2], 2, frames[:20])
    assert ac.config.carry_hidden_px == pytest.approx(ac.config.body_length_px)
    off = autoconfigure(frames[::2], 2, frames[:20], carry_hidden=False)
    assert off.config.carry_hidden_px is None
    on = autoconfigure(frames[::2], 2, frames[:20], carry_hidden=False, overrides={"carry_hidden_px": 12.0})
    assert on.config.carry_hidden_px == 12.0  # a user's value is kept
