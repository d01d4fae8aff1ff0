"""Perception on the twin's own renders: poses in metres, the scripted validation, the
observer in the loop, the overlay video and the ``track`` verb on a video and on an episode."""

import lurebot_sim  # noqa: F401  (first: sets MUJOCO_GL before MuJoCo loads)

import mujoco
import numpy as np
import pytest

from lurebot_sim.perception.calibration import calibrate_twin
from lurebot_sim.perception.pipeline import Perception, TrackedObserver
from lurebot_sim.perception.render import CameraRenderer, RenderSettings
from lurebot_sim.perception.scene import Pose2D, TwinScene, load_scene_model
from lurebot_sim.perception.tracker import TrackerConfig
from lurebot_sim.perception.validation import (ScriptedMotion, ValidationConfig, render_and_track, score,
                                               to_trajectories)


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


@pytest.fixture(scope="module")
def model():
    return load_scene_model()


@pytest.fixture(scope="module")
def calibration(model):
    return calibrate_twin(model, n_views=12, grid=6)


@pytest.mark.parametrize("fish,lure_robot", [
    (Pose2D(-0.12, 0.03, 1.0), Pose2D(0.10, -0.05, -2.5)),
    (Pose2D(0.2, 0.1, -0.3), Pose2D(-0.05, 0.15, 0.7)),
    (Pose2D(0.0, -0.23, 0.0), Pose2D(0.0, 0.0, np.pi / 2)),  # fish against the wall
])
def test_rendered_poses_are_recovered_in_metres(model, calibration, fish, lure_robot):
    scene = TwinScene(model)
    data = mujoco.MjData(model)
    lure = scene.lure_under_robot(lure_robot)
    scene.set(data, fish=fish, lure=lure, robot=lure_robot)
    top = CameraRenderer(model, "top")
    bottom = CameraRenderer(model, "bottom", RenderSettings(480, 640, grayscale=False, light_scale=1.0))
    per = Perception(calibration, TrackerConfig(learn_frames=1), lure_z=scene.lure_z, fish_z=scene.fish_z,
                     lure_magnet_offset=scene.lure_magnet_offset)
    res = per.process(top.render(data), bottom.render(data), 0.0)
    assert res.measured.all() and res.robot_measured
    for got, want in ((res.poses[0], lure), (res.poses[1], fish)):
        assert np.hypot(got[0] - want.x, got[1] - want.y) < 1.5e-3, (got, want)
        assert abs(np.degrees(wrap(got[2] - want.yaw))) < 3.0
    assert np.hypot(res.robot_pose[0] - lure_robot.x, res.robot_pose[1] - lure_robot.y) < 1.5e-3
    assert abs(np.degrees(wrap(res.robot_pose[2] - lure_robot.yaw))) < 5.0
    top.close()
    bottom.close()


def test_culled_tracking_renders_equal_full_renders_where_the_tracker_looks(model):
    from lurebot_sim.perception.render import BOTTOM_TRACKING, TOP_TRACKING

    scene = TwinScene(model)
    data = mujoco.MjData(model)
    robot = Pose2D(0.07, -0.12, 2.0)
    scene.set(data, fish=Pose2D(-0.2, 0.1, 0.5), lure=scene.lure_under_robot(robot), robot=robot)
    full = CameraRenderer(model, "top")
    fast = CameraRenderer(model, "top", TOP_TRACKING, share=full)
    a, b = full.render(data), fast.render(data)
    yy, xx = np.mgrid[0:512, 0:512]
    inside = (xx - 255.5) ** 2 + (yy - 255.5) ** 2 <= 200.0 ** 2
    assert np.array_equal(a[inside], b[inside])
    assert np.any(a[~inside] != b[~inside]), "the walls must be gone outside the mask"
    bottom_full = CameraRenderer(model, "bottom", RenderSettings(480, 640, grayscale=False, light_scale=1.0),
                                 share=full)
    bottom_fast = CameraRenderer(model, "bottom", BOTTOM_TRACKING, share=full)
    assert np.array_equal(bottom_full.render(data), bottom_fast.render(data))
    for r in (bottom_fast, bottom_full, fast, full):
        r.close()


def test_blur_subframes_interpolate_between_two_states(model):
    scene = TwinScene(model)
    data = mujoco.MjData(model)
    scene.set(data, fish=Pose2D(0.0, 0.0, 0.0), lure=Pose2D(0.1, 0.0, 0.0), robot=Pose2D(0.1, 0.0, 0.0))
    r = CameraRenderer(model, "top")
    before = r.snapshot(data)
    scene.set(data, fish=Pose2D(0.02, 0.04, 1.0), lure=Pose2D(0.1, 0.06, 0.8), robot=Pose2D(0.1, 0.06, 0.8))
    r.sync(data, before, alpha=0.25)
    poses = scene.get(r.data)
    assert np.allclose([poses["fish"].x, poses["fish"].y], [0.005, 0.01], atol=1e-9)
    assert np.allclose([poses["lure"].x, poses["lure"].y, poses["lure"].yaw], [0.1, 0.015, 0.2], atol=1e-9)
    assert poses["fish"].yaw == pytest.approx(0.25, abs=0.01)  # nlerp of a 1 rad turn: close to a quarter
    r.close()


def test_scripted_motion_is_inside_the_tank_and_has_close_passes():
    m = ScriptedMotion(seed=0)
    t = np.arange(0, 300, 1 / 30)
    p, yaw = m.arrays(t)
    r = np.linalg.norm(p[:, :2], axis=2)
    assert r.max() < 0.2325
    d = np.linalg.norm(p[:, 0] - p[:, 1], axis=1)
    assert (d < 0.01).sum() > 30, "the fish must overlap the lure at times"
    assert r[:, 1].max() > 0.22, "the fish must visit the wall"
    # the robot is under the lure's magnet
    off = p[:, 2] - p[:, 0]
    assert np.allclose(np.linalg.norm(off, axis=1), 0.005)


def test_short_validation_tracks_without_errors(model, calibration):
    cfg = ValidationConfig(duration_s=4.0, dropped_frames=(50,))
    res = render_and_track(cfg, model, calibration)
    s = score(res)
    assert s["mot"]["id_switches"] == 0
    assert s["mot"]["misses"] == 2  # the dropped frame, both identities
    assert s["mot"]["false_positives"] == 0
    assert s["errors"]["lure+fish"]["position_rmse_mm"] < 1.5
    assert s["errors"]["lure+fish"]["heading_median_deg"] < 5.0
    assert s["counts"]["top_dropped_frames"] == 1
    tr = to_trajectories(res, "tracked")
    assert tr.roles == {"lure": "lure", "fish": "fish", "robot": "robot"}
    assert tr.metadata["counts"]["top_dropped_frames"] == 1


def test_observer_returns_the_environment_keys_close_to_the_truth(calibration):
    env = lurebot_sim.load(seed=3, time_limit=float("inf"))
    ts = env.reset()
    obs_keys = list(ts.observation)
    observer = TrackedObserver(env, calibration=calibration, latency_frames=1)
    for _ in range(12):
        obs = observer(ts)
        ts = env.step(np.zeros(2))
    assert list(obs) == obs_keys
    truth = ts.observation
    for key in obs_keys:
        assert obs[key].shape == np.asarray(truth[key]).shape
        assert np.all(np.isfinite(obs[key]))
    # the robot and the lure are at rest: the delayed tracked poses equal the current truth within a mm
    for key in ("robot_pose", "lure_pose", "fish_pose"):
        assert np.hypot(*(obs[key][0, :2] - truth[key][0, :2])) < 1.5e-3, key
    assert observer.counts["frames"] == 12
    assert observer.counts["top_frames"] == 12
    observer.close()


def test_observer_follows_a_moving_robot_and_lure(calibration):
    env = lurebot_sim.load(seed=5, time_limit=float("inf"))
    ts = env.reset()
    start = np.array(ts.observation["robot_pose"][0, :2])
    observer = TrackedObserver(env, calibration=calibration, latency_frames=0)
    errs = []
    for k in range(40):
        obs = observer(ts)
        if k >= 5:
            for key in ("robot_pose", "lure_pose"):
                errs.append(np.hypot(*(obs[key][0, :2] - ts.observation[key][0, :2])))
        ts = env.step(np.array([0.03, 0.04]))  # a gentle arc (wheel speeds, m/s)
    assert np.hypot(*(ts.observation["robot_pose"][0, :2] - start)) > 0.02, "the robot must have moved"
    assert max(errs) < 2e-3, max(errs)
    observer.close()


def test_overlay_video_has_every_frame(model, calibration, tmp_path):
    from lurebot_sim.perception.overlay import OverlayWriter
    import imageio.v2 as imageio

    w = OverlayWriter(tmp_path / "o.mp4", calibration)
    cfg = ValidationConfig(duration_s=1.0)
    render_and_track(cfg, model, calibration, frame_sink=lambda k, f, r: w.add(f, r))
    w.close()
    reader = imageio.get_reader(str(tmp_path / "o.mp4"))
    assert reader.count_frames() == 30
    frame = reader.get_data(10)
    assert frame.shape == (512, 512, 3)


def test_track_video_writes_an_episode_file(tmp_path, write_two_fish_clip):
    from lurebot_sim.perception.track_cli import track_video
    from lurebot_sim.trajectories import read_trajectories

    n = 40
    path, truth = write_two_fish_clip(tmp_path / "clip.avi", n)
    track_video(path, tmp_path / "out", video_seconds=0.5)
    tr = read_trajectories(tmp_path / "out" / "tracked.parquet")
    assert tr.n_samples == n and tr.n_agents == 2
    assert tr.dt == pytest.approx(1 / 30)
    p = tr.positions[-1]
    d = np.linalg.norm(p[:, None] - truth[-1][None], axis=2).min(axis=1)
    assert np.all(d < 2e-3)  # JPEG-compressed frames, uniform BOBI scale
    assert (tmp_path / "out" / "overlay.mp4").exists()


def test_track_verb_renders_and_scores_an_episode(tmp_path):
    from lurebot_sim import cli
    from lurebot_sim.trajectories import Trajectories, write_trajectories

    m = ScriptedMotion(seed=4)
    t = np.arange(45) / 30
    p, yaw = m.arrays(t)
    ep = Trajectories(positions=p, dt=1 / 30, agents=("lure", "fish", "robot"), yaw=yaw,
                      roles={"lure": "lure", "fish": "fish", "robot": "robot"},
                      extra={"goal": p[:, 0] + 0.01})
    write_trajectories(tmp_path / "ep.parquet", ep)
    rc = cli.main(["track", str(tmp_path / "ep.parquet"), "--out", str(tmp_path / "tr"), "--video-seconds", "0.5"])
    assert rc == 0
    import json

    s = json.loads((tmp_path / "tr" / "scores.json").read_text())
    assert s["mot"]["id_switches"] == 0 and s["mot"]["mota"] > 0.99
    assert s["errors"]["lure+fish"]["position_rmse_mm"] < 1.5
