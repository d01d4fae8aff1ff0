"""Rasterising only the boxes about the moving bodies gives the full render's images and the same tracked poses."""

from __future__ import annotations

import lurebot_sim  # noqa: F401  (first: sets MUJOCO_GL before MuJoCo loads)

import mujoco
import numpy as np
import pytest

from lurebot_sim.perception.render import BOTTOM_TRACKING, TOP_TRACKING, CameraRenderer, _enclosed_sites, _merge_boxes
from lurebot_sim.perception.scene import Pose2D, TwinScene, load_scene_model
from lurebot_sim.perception.validation import ScriptedMotion


@pytest.fixture(scope="module")
def model():
    return load_scene_model()


def test_moving_boxes_render_the_full_frame_of_a_scripted_episode(model):
    scene = TwinScene(model)
    data = mujoco.MjData(model)
    motion = ScriptedMotion(seed=0, lure_magnet_offset=scene.lure_magnet_offset)
    top = CameraRenderer(model, "top", TOP_TRACKING)
    bottom = CameraRenderer(model, "bottom", BOTTOM_TRACKING, share=top)
    n_px = {"top": 0, "bottom": 0}
    n_big = 0
    frames = 40
    for k in range(frames):
        t = 2.0 * k  # poses 2 s apart: the fish and lure all over the tank, close passes included
        p = motion.poses(t)
        scene.set(data, fish=p["fish"], lure=p["lure"], robot=p["robot"], fish_bend=motion.fish_bend(t, scene.fish_chain))
        for cam in (top, bottom):
            a, b = cam.render(data, region="full"), cam.render(data, region="moving")
            assert a.shape == b.shape and a.dtype == b.dtype
            d = np.abs(a.astype(int) - b)
            d = d.reshape(d.shape[0], d.shape[1], -1).max(axis=2)
            n_px[cam.camera] += int(np.count_nonzero(d))
            n_big += int(np.count_nonzero(d > 1))
            # the boxes hold every pixel that a moving body changes: outside them, the empty scene
            boxes = cam.moving_boxes()
            assert boxes, "the lure, the fish and the robot move"
            assert sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in boxes) < 0.2 * a.shape[0] * a.shape[1]
    # a box is rasterised through a cut frustum, whose vertices land a rounding error away: a pixel's shade may
    # round the other way (one level), a pixel on an edge fall on the other side (rarely: 1 in 40 frames here)
    for cam, n in n_px.items():
        assert n <= 5 * frames, (cam, n)
    assert n_big <= frames // 10, n_big
    top.close()
    bottom.close()


def test_sites_inside_a_geom_of_their_body_are_not_drawn_and_the_images_stay_the_same(model):
    """The sites that a geom of their own body encloses are hidden (each costs its vertices in every render): over
    40 scripted poses, close passes included, both cameras' full and cropped frames equal, bit for bit, those of
    the same renderers with the sites drawn; sites that poke out of their body stay drawn."""
    scene = TwinScene(model)
    data = mujoco.MjData(model)
    motion = ScriptedMotion(seed=0, lure_magnet_offset=scene.lure_magnet_offset)
    top = CameraRenderer(model, "top", TOP_TRACKING)
    bottom = CameraRenderer(model, "bottom", BOTTOM_TRACKING, share=top)
    name = lambda i: mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, int(i))  # noqa: E731
    assert {name(i) for i in top.enclosed_sites} == {"lure_magnet0", "fish_joint_a0"}
    assert {name(i) for i in bottom.enclosed_sites} == {"robot_magnet0", "led_front0", "led_back0"}
    # the same renderers with those sites drawn (before their first render: what a render draws is found then)
    drawn = {}
    for cam in (top, bottom):
        other = drawn[cam.camera] = CameraRenderer(model, cam.camera, cam.settings, share=top)
        other.model.site_group[other.enclosed_sites] = model.site_group[other.enclosed_sites]
    for k in range(40):
        t = 2.0 * k
        p = motion.poses(t)
        scene.set(data, fish=p["fish"], lure=p["lure"], robot=p["robot"], fish_bend=motion.fish_bend(t, scene.fish_chain))
        for cam in (top, bottom):
            for region in ("full", "moving"):
                np.testing.assert_array_equal(cam.render(data, region=region),
                                              drawn[cam.camera].render(data, region=region),
                                              err_msg=f"{cam.camera} camera, {region}, pose {k}")
    for r in (*drawn.values(), top, bottom):
        r.close()


def test_a_site_counts_as_enclosed_only_inside_its_own_body_s_shrunk_geom():
    xml = """<mujoco><worldbody>
      <body name="a" pos="0 0 0.1"><freejoint/>
        <geom type="ellipsoid" size="0.01 0.004 0.002" rgba="1 1 1 1"/>
        <geom type="cylinder" size="0.005 0.002" pos="0.03 0 0" rgba="1 1 1 1"/>
        <site name="deep" type="sphere" size="0.001" pos="0.002 0 0"/>
        <site name="skin" type="sphere" size="0.001" pos="0 0 0.001"/>
        <site name="in_cylinder" type="sphere" size="0.0015" pos="0.03 0 0"/>
        <site name="cylinder_rim" type="sphere" size="0.0015" pos="0.033 0 0"/>
        <site name="boxy" type="box" size="0.0005 0.0005 0.0005" pos="0.002 0 0"/>
      </body>
      <body name="b" pos="0 0 0.1"><freejoint/><geom type="sphere" size="0.001" pos="0.05 0 0"/>
        <site name="other_body" type="sphere" size="0.0005"/></body>
    </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, int(i))
             for i in _enclosed_sites(m, range(m.nsite), range(m.ngeom))]
    assert names == ["deep", "in_cylinder"]
    # shrunk to 0.9 of its size the cylinder no longer holds the rim's cube; at full size it does
    assert [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, int(i))
            for i in _enclosed_sites(m, range(m.nsite), range(m.ngeom), scale=1.0)] == ["deep", "in_cylinder",
                                                                                         "cylinder_rim"]


def test_region_names_are_checked(model):
    r = CameraRenderer(model, "top", TOP_TRACKING)
    with pytest.raises(ValueError, match="'moved'"):
        r.render_pinhole("moved")
    r.close()


def test_boxes_merge_when_they_nearly_touch():
    assert _merge_boxes([(0, 0, 10, 10), (60, 60, 70, 70)], slack_px=32) == [(0, 0, 10, 10), (60, 60, 70, 70)]
    assert _merge_boxes([(0, 0, 10, 10), (30, 5, 40, 12)], slack_px=32) == [(0, 0, 40, 12)]


def test_merged_boxes_are_the_same_whatever_the_order_of_the_boxes():
    """On random boxes: no two merged boxes overlap once grown by the slack, each merged box is the bounding box of
    the boxes inside it, every box lies in one, and a shuffled input gives the same set of merged boxes."""
    rng = np.random.default_rng(5)
    slack = 32
    for _ in range(300):
        n = int(rng.integers(1, 9))
        x0, y0 = rng.integers(0, 480, n), rng.integers(0, 480, n)
        boxes = [(int(a), int(b), int(a + w), int(b + h))
                 for a, b, w, h in zip(x0, y0, rng.integers(1, 60, n), rng.integers(1, 60, n))]
        out = _merge_boxes(boxes, slack_px=slack)
        for i, a in enumerate(out):
            for b in out[i + 1:]:
                assert not (a[0] - slack < b[2] and b[0] - slack < a[2] and a[1] - slack < b[3] and b[1] - slack < a[3])
            held = [b for b in boxes if a[0] <= b[0] and a[1] <= b[1] and b[2] <= a[2] and b[3] <= a[3]]
            assert held and (min(b[0] for b in held), min(b[1] for b in held),
                             max(b[2] for b in held), max(b[3] for b in held)) == a
        assert all(any(a[0] <= b[0] and a[1] <= b[1] and b[2] <= a[2] and b[3] <= a[3] for a in out) for b in boxes)
        shuffled = [boxes[i] for i in rng.permutation(n)]
        assert sorted(_merge_boxes(shuffled, slack_px=slack)) == sorted(out)


def test_cropped_and_full_observers_report_the_same_poses_within_the_tracking_noise():
    from lurebot_sim.perception.pipeline import TrackedObserver
    from lurebot_sim.task import load

    runs = {}
    for path in ("full", "cropped"):
        env = load(seed=3, time_limit=float("inf"))
        env.reset()
        obs = TrackedObserver(env, render=path)
        seen, truth = [], []
        for k in range(90):
            ts = env.step(np.array([[0.06 + 0.05 * np.sin(k / 17), 0.06 + 0.05 * np.cos(k / 29)]]))
            o = obs(ts)
            seen.append(np.concatenate([o["robot_pose"].ravel()[:2], o["lure_pose"].ravel()[:2], o["fish_pose"].ravel()[:2]]))
            t = ts.observation
            truth.append(np.concatenate([np.ravel(t["robot_pose"])[:2], np.ravel(t["lure_pose"])[:2],
                                         np.ravel(t["fish_pose"])[:2]]))
        obs.close()
        runs[path] = (np.array(seen), np.array(truth))
    (sf, tf), (sc, tc) = runs["full"], runs["cropped"]
    np.testing.assert_array_equal(tf, tc)  # the same episode: the controllers' commands are scripted
    err = np.hypot(*(sf[1:] - tf[:-1]).reshape(-1, 3, 2).transpose(2, 0, 1))  # one frame of latency
    noise = np.median(err, axis=0)  # each agent's tracking error, m
    diff = np.hypot(*(sf - sc).reshape(-1, 3, 2).transpose(2, 0, 1)).max(axis=0)
    assert np.all(noise > 1e-4), noise
    assert np.all(diff < 0.25 * noise), (diff, noise)


def _result_arrays(res):
    return [res.positions, res.headings, res.predicted, res.measured, res.merged, res.identity_confidence]


def test_the_tracker_on_the_rendered_boxes_finds_the_blobs_of_the_whole_frame(model):
    """The region path (the per-pixel steps and the contours on the cropped render's boxes) against the whole
    frame, on the same rendered frames: the same foreground masks and the same tracked results. The same
    integer pixels pass through the same operations, so the two agree exactly."""
    from lurebot_sim.perception.tracker import Tracker

    scene = TwinScene(model)
    motion = ScriptedMotion(seed=1, lure_magnet_offset=scene.lure_magnet_offset)
    top = CameraRenderer(model, "top", TOP_TRACKING)
    empty = mujoco.MjData(model)  # the empty tank, as TrackedObserver records it: no fish, the lure far away
    scene.hide_fish(empty)
    scene.set(empty, lure=Pose2D(50.0, 0.0, 0.0))
    background = top.render(empty)
    whole, boxed = Tracker(), Tracker()
    for tr in (whole, boxed):
        tr.set_background(background)
    data = mujoco.MjData(model)
    assert boxed.set_still(top.still_frame())
    n_two = n_merged_box = 0
    for k in range(150):
        t = 0.25 * k  # 4 frames a second of the scripted motion: close passes of fish and lure included
        p = motion.poses(t)
        scene.set(data, fish=p["fish"], lure=p["lure"], robot=p["robot"], fish_bend=motion.fish_bend(t, scene.fish_chain))
        frame = top.render(data, region="moving")
        regions = top.last_regions
        assert regions, "a cropped render of an ideal camera promises its boxes"
        a = whole.update(frame)
        b = boxed.update(frame, regions=regions)
        assert np.array_equal(whole._raw_fg, boxed._raw_fg)
        for x, y in zip(_result_arrays(a), _result_arrays(b)):
            np.testing.assert_array_equal(x, y)
        assert a.n_blobs == b.n_blobs
        n_two += a.n_blobs >= 2
        n_merged_box += len(regions) == 1
    assert boxed.region_counts["region_frames"] == 150 and boxed.region_counts["region_fallback_frames"] == 0
    assert whole.region_counts["region_frames"] == 0 and whole.counts == boxed.counts
    assert n_two > 100 and n_merged_box > 0, (n_two, n_merged_box)  # two blobs seen; fish and lure in one box
    top.close()


def test_the_region_path_falls_back_to_the_whole_frame_where_its_premise_fails(model):
    from lurebot_sim.perception.camera_model import CameraModel
    from lurebot_sim.perception.realism import look_settings

    noisy = CameraRenderer(model, "top", TOP_TRACKING, camera_model=CameraModel(read_noise_dn=2.0))
    looked = CameraRenderer(model, "top", look_settings("fasttrack_14"), share=noisy)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    for r in (noisy, looked):
        r.render(data, region="moving")
        assert r.last_regions is None and r.still_frame() is None
    looked.close()
    noisy.close()
