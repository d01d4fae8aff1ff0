"""Calibration from renders recovers what the MJCF says (focal length, floor scale), and survives a round trip."""

import lurebot_sim  # noqa: F401  (first: sets MUJOCO_GL before MuJoCo loads)

import cv2
import mujoco
import numpy as np
import pytest

from lurebot_sim.perception.calibration import (Calibration, TopCalibration, calibrate_twin, fit_circle,
                                                tank_edge_points)
from lurebot_sim.perception.camera_model import CameraModel
from lurebot_sim.perception.scene import load_scene_model


@pytest.fixture(scope="module")
def model():
    return load_scene_model()


def true_top(model):
    """Focal length (px) and floor scale (m/px) of the 512×512 top camera, from its fovy and height."""
    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "top")
    f = 256.0 / np.tan(np.radians(model.cam_fovy[cid]) / 2)
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    return f, d.cam_xpos[cid][2] / f


@pytest.fixture(scope="module")
def calibration(model):
    return calibrate_twin(model, n_views=12, grid=6)


def test_focal_length_within_one_percent(model, calibration):
    f, _ = true_top(model)
    assert calibration.top.focal_px == pytest.approx(f, rel=0.01)
    assert calibration.top.reprojection_rms_px < 0.5


def test_floor_scale_within_half_a_percent(model, calibration):
    _, scale = true_top(model)
    assert calibration.top.m_per_px() == pytest.approx(scale, rel=0.005)
    # the tank is centred under the camera in the MJCF
    assert np.allclose(calibration.top.tank_centre_px, [255.5, 255.5], atol=0.5)


def test_scale_shrinks_towards_the_camera(calibration):
    top = calibration.top
    d = top.floor_distance
    assert top.m_per_px(0.01) == pytest.approx(top.m_per_px(0.0) * (d - 0.01) / d, rel=1e-9)


def test_bottom_grid_maps_the_robot_within_a_millimetre(calibration):
    b = calibration.bottom
    assert b.n_points >= 12
    assert b.residual_rms_m < 1e-3


def test_calibration_survives_a_json_round_trip(calibration, tmp_path):
    path = calibration.save(tmp_path / "cal.json")
    back = Calibration.load(path)
    assert np.allclose(back.top.camera_matrix, calibration.top.camera_matrix)
    assert np.allclose(back.bottom.homography, calibration.bottom.homography)
    xy = np.array([[0.1, -0.05], [-0.2, 0.12]])
    assert np.allclose(back.top.world_to_pixel(xy, 0.0045), calibration.top.world_to_pixel(xy, 0.0045))


def test_not_a_calibration_file_is_refused(tmp_path):
    p = tmp_path / "x.json"
    p.write_text('{"format": "something else"}')
    with pytest.raises(ValueError, match="format"):
        Calibration.load(p)
    for text in ("", "[1, 2]", "\udcf0 not json"):
        p.write_bytes(text.encode("utf-8", "surrogateescape"))
        with pytest.raises(ValueError, match=r"x\.json: not a calibration file"):
            Calibration.load(p)


def test_distortion_is_recovered_well_enough_to_undistort(model):
    cam = CameraModel(distortion=(-0.12, 0.03, 0.0, 0.0, 0.0))
    cal = calibrate_twin(model, top_camera=cam, n_views=12, grid=4)
    f, scale = true_top(model)
    assert cal.top.focal_px == pytest.approx(f, rel=0.01)
    assert cal.top.m_per_px() == pytest.approx(scale, rel=0.005)
    # world → distorted pixel → world is the identity, and agrees with the true lens model
    k = np.array([[f, 0, 255.5], [0, f, 255.5], [0, 0, 1.0]])
    xy = np.array([[0.2, 0.0], [0.0, -0.2], [0.15, 0.15], [-0.1, 0.05]])
    px = cal.top.world_to_pixel(xy, 0.0)
    obj = np.c_[xy[:, 0], -xy[:, 1], np.full(len(xy), 1.0)]  # camera 1 m above the floor
    want, _ = cv2.projectPoints(obj.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k, np.array(cam.distortion))
    assert np.max(np.linalg.norm(px - want.reshape(-1, 2), axis=1)) < 1.0
    assert np.allclose(cal.top.pixel_to_world(px, 0.0), xy, atol=1e-6)
    # the tracker's mask (200 undistorted px = 0.2466 m on the floor) follows the lens
    mask = cal.top.tank_mask(200.0)
    a = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    for r, inside in ((0.24, True), (0.2525, False)):
        pts = cal.top.world_to_pixel(r * np.stack([np.cos(a), np.sin(a)], 1), 0.0)
        vals = mask[np.round(pts[:, 1]).astype(int), np.round(pts[:, 0]).astype(int)]
        assert np.all((vals > 0) == inside), (r, vals)


def test_circle_fit_is_exact_on_a_circle():
    a = np.linspace(0, 2 * np.pi, 50)
    c, r = fit_circle(np.c_[3 + 7 * np.cos(a), -2 + 7 * np.sin(a)])
    assert np.allclose(c, [3, -2]) and r == pytest.approx(7)


def test_tank_edge_of_a_drawn_disc():
    # pixel coverage of a disc of radius 180.25 px (4x4 samples per pixel)
    ss = 4
    vv, uu = (np.mgrid[0:512 * ss, 0:512 * ss] + 0.5) / ss - 0.5
    big = np.where((uu - 255.5) ** 2 + (vv - 255.5) ** 2 <= 180.25 ** 2, 210, 30).astype(np.float32)
    img = cv2.resize(big, (512, 512), interpolation=cv2.INTER_AREA).astype(np.uint8)
    c, r = fit_circle(tank_edge_points(img))
    assert np.allclose(c, [255.5, 255.5], atol=0.1)
    assert r == pytest.approx(180.25, abs=0.1)


def test_top_calibration_rejects_a_bad_radius():
    with pytest.raises(ValueError, match="tank_radius_px"):
        TopCalibration(np.eye(3), np.zeros(5), (512, 512), (0, 0), 0.0)
