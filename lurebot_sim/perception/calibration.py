"""Camera calibration from rendered images only, as it is done on the real setup.

- Top intrinsics and distortion: OpenCV ``calibrateCamera`` on rendered views of a
  checkerboard (a scene holding the twin's ``top`` camera and the board).
- Pixel → metre scale and tank centre: a circle fitted to the tank's inner edge
  (where the floor meets the wall) in an undistorted top render. With the focal
  length this gives the camera's distance to the floor, hence the scale at any
  height (the fish and lure swim a few millimetres above the floor).
- Bottom → top: the robot visits a grid (BOBI: 10 × 10); at each point its LED
  midpoint in the bottom image and the lure in the top image give one
  correspondence; a homography maps one image plane to the other.

Everything is stored in one JSON file (:meth:`Calibration.save` / :meth:`Calibration.load`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import mujoco
import numpy as np

from lurebot_sim import constants
from lurebot_sim.perception.camera_model import CameraModel
from lurebot_sim.perception.render import CameraRenderer, RenderSettings

FORMAT = "lurebot-sim calibration v1"


# --------------------------------------------------------------------------- top camera
@dataclass
class TopCalibration:
    """The top camera: intrinsics, distortion, and where the tank is.

    ``tank_centre_px`` and ``tank_radius_px`` are in undistorted pixels; the tank
    floor (radius ``tank_radius_m`` at height ``floor_z``) fixes the scale.
    """

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    image_size: tuple[int, int]
    tank_centre_px: np.ndarray
    tank_radius_px: float
    tank_radius_m: float = constants.TANK_RADIUS
    floor_z: float = 0.0
    reprojection_rms_px: float = float("nan")
    n_views: int = 0

    def __post_init__(self):
        self.camera_matrix = np.asarray(self.camera_matrix, float).reshape(3, 3)
        self.dist_coeffs = np.asarray(self.dist_coeffs, float).ravel()
        self.tank_centre_px = np.asarray(self.tank_centre_px, float).reshape(2)
        self.image_size = tuple(int(v) for v in self.image_size)
        if not self.tank_radius_px > 0:
            raise ValueError(f"tank_radius_px must be > 0; got {self.tank_radius_px}")

    @property
    def focal_px(self) -> float:
        return float(np.sqrt(self.camera_matrix[0, 0] * self.camera_matrix[1, 1]))

    @property
    def floor_distance(self) -> float:
        """Camera to floor plane (m): a radius R seen as r px at focal f lies at f·R/r."""
        return self.focal_px * self.tank_radius_m / self.tank_radius_px

    def m_per_px(self, z: float = None) -> float:
        """Metres per (undistorted) pixel on the horizontal plane at height ``z`` (default: the floor)."""
        z = self.floor_z if z is None else z
        return (self.floor_distance - (z - self.floor_z)) / self.focal_px

    def undistort(self, uv: np.ndarray) -> np.ndarray:
        uv = np.asarray(uv, float).reshape(-1, 2)
        if not np.any(self.dist_coeffs):
            return uv.copy()
        ok = np.all(np.isfinite(uv), axis=1)
        out = np.full_like(uv, np.nan)
        if ok.any():
            out[ok] = cv2.undistortPoints(uv[ok].reshape(-1, 1, 2), self.camera_matrix, self.dist_coeffs,
                                          P=self.camera_matrix,
                                          criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-8)
                                          ).reshape(-1, 2)
        return out

    def pixel_to_world(self, uv: np.ndarray, z: float | None = None) -> np.ndarray:
        """Raw (distorted) top-image pixels → world (x, y) metres on the plane at height ``z``.

        The camera looks straight down with image right = +x and image up = +y.
        """
        z = self.floor_z if z is None else z
        uv = np.asarray(uv, float)
        shape = uv.shape
        u = self.undistort(uv)
        k = self.camera_matrix
        f = self.focal_px
        d_floor = self.floor_distance
        # Where the camera's optical centre is, from where the tank centre appears.
        xc = (k[0, 2] - self.tank_centre_px[0]) * d_floor / f
        yc = (self.tank_centre_px[1] - k[1, 2]) * d_floor / f
        depth = d_floor - (z - self.floor_z)
        x = xc + (u[:, 0] - k[0, 2]) * depth / k[0, 0]
        y = yc - (u[:, 1] - k[1, 2]) * depth / k[1, 1]
        return np.stack([x, y], axis=1).reshape(shape)

    def world_to_pixel(self, xy: np.ndarray, z: float | None = None) -> np.ndarray:
        """World (x, y) metres at height ``z`` → raw (distorted) top-image pixels."""
        z = self.floor_z if z is None else z
        xy = np.asarray(xy, float)
        shape = xy.shape
        xy = xy.reshape(-1, 2)
        k = self.camera_matrix
        f = self.focal_px
        d_floor = self.floor_distance
        xc = (k[0, 2] - self.tank_centre_px[0]) * d_floor / f
        yc = (self.tank_centre_px[1] - k[1, 2]) * d_floor / f
        depth = d_floor - (z - self.floor_z)
        # Through the lens model: normalised coordinates, then projectPoints adds the distortion.
        obj = np.stack([(xy[:, 0] - xc) / depth, -(xy[:, 1] - yc) / depth, np.ones(len(xy))], axis=1)
        px, _ = cv2.projectPoints(obj.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k, self.dist_coeffs)
        return px.reshape(shape)

    def heading_to_world(self, uv: np.ndarray, heading_img_world: np.ndarray, z: float | None = None,
                         step_px: float = 3.0) -> np.ndarray:
        """Map headings measured in the image (world-oriented angles, y up) through the lens model."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        h = np.asarray(heading_img_world, float).ravel()
        if not np.any(self.dist_coeffs):
            return h.copy()
        ahead = uv + step_px * np.stack([np.cos(h), -np.sin(h)], axis=1)
        p0 = self.pixel_to_world(uv, z)
        p1 = self.pixel_to_world(ahead, z)
        d = p1 - p0
        return np.arctan2(d[:, 1], d[:, 0])

    def tank_mask(self, radius_px: float = 200.0, n: int = 720) -> np.ndarray:
        """The tracker's circular mask (``radius_px`` in undistorted pixels about the tank centre),
        as it appears in the raw image through the lens."""
        a = np.linspace(0, 2 * np.pi, n, endpoint=False)
        circle = self.tank_centre_px + radius_px * np.stack([np.cos(a), np.sin(a)], axis=1)
        if np.any(self.dist_coeffs):
            k = self.camera_matrix
            obj = np.stack([(circle[:, 0] - k[0, 2]) / k[0, 0], (circle[:, 1] - k[1, 2]) / k[1, 1],
                            np.ones(n)], axis=1)
            circle, _ = cv2.projectPoints(obj.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k, self.dist_coeffs)
            circle = circle.reshape(-1, 2)
        w, h = self.image_size
        mask = np.zeros((h, w), np.uint8)
        cv2.fillPoly(mask, [np.round(circle * 16).astype(np.int32)], 255, cv2.LINE_8, 4)
        return mask

    def to_dict(self) -> dict:
        return {"camera_matrix": self.camera_matrix.tolist(), "dist_coeffs": self.dist_coeffs.tolist(),
                "image_size": list(self.image_size), "tank_centre_px": self.tank_centre_px.tolist(),
                "tank_radius_px": self.tank_radius_px, "tank_radius_m": self.tank_radius_m,
                "floor_z": self.floor_z, "reprojection_rms_px": self.reprojection_rms_px,
                "n_views": self.n_views,
                "derived": {"focal_px": self.focal_px, "floor_distance_m": self.floor_distance,
                            "m_per_px_floor": self.m_per_px()}}

    @classmethod
    def from_dict(cls, d: dict) -> "TopCalibration":
        d = {k: v for k, v in d.items() if k != "derived"}
        return cls(**d)


# ------------------------------------------------------------------------ bottom camera
@dataclass
class BottomCalibration:
    """Bottom-image pixels → world (x, y) metres, a homography learnt on a robot grid.

    The grid's world positions come from the calibrated top camera (the lure seen
    over the robot), so the bottom camera inherits the top camera's frame.
    """

    homography: np.ndarray
    residual_rms_m: float = float("nan")
    n_points: int = 0

    def __post_init__(self):
        self.homography = np.asarray(self.homography, float).reshape(3, 3)

    def bottom_to_world(self, uv: np.ndarray) -> np.ndarray:
        uv = np.asarray(uv, float)
        shape = uv.shape
        p = uv.reshape(-1, 2)
        q = np.c_[p, np.ones(len(p))] @ self.homography.T
        return (q[:, :2] / q[:, 2:3]).reshape(shape)

    def to_dict(self) -> dict:
        return {"homography": self.homography.tolist(), "residual_rms_m": self.residual_rms_m,
                "n_points": self.n_points}

    @classmethod
    def from_dict(cls, d: dict) -> "BottomCalibration":
        return cls(**d)


@dataclass
class Calibration:
    top: TopCalibration
    bottom: BottomCalibration | None = None
    metadata: dict = field(default_factory=dict)

    def save(self, path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        doc = {"format": FORMAT, "top": self.top.to_dict(),
               "bottom": self.bottom.to_dict() if self.bottom else None, "metadata": self.metadata}
        path.write_text(json.dumps(doc, indent=2))
        return path

    @classmethod
    def load(cls, path) -> "Calibration":
        try:
            doc = json.loads(Path(path).read_bytes().decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(f"{path}: not a calibration file of format {FORMAT!r} (not JSON text: {exc})") from None
        if not isinstance(doc, dict):
            raise ValueError(f"{path}: not a calibration file of format {FORMAT!r} (a JSON {type(doc).__name__})")
        if doc.get("format") != FORMAT:
            raise ValueError(f"{path}: not a calibration file of format {FORMAT!r} (format={doc.get('format')!r})")
        bottom = BottomCalibration.from_dict(doc["bottom"]) if doc.get("bottom") else None
        return cls(TopCalibration.from_dict(doc["top"]), bottom, doc.get("metadata", {}))


# ----------------------------------------------------------------- intrinsics (checkerboard)
def checkerboard_scene_xml(cam_pos, cam_xyaxes, fovy_deg: float, image_size=(512, 512),
                           inner_corners=(9, 6), square_m: float = 0.02) -> str:
    """A scene with a camera posed like the twin's and a checkerboard on a mocap body.

    The board is built from black box geoms on a white plate, so its corners are
    exactly where the geometry says (no texture filtering involved).
    """
    nx, ny = inner_corners[0] + 1, inner_corners[1] + 1
    w, h = nx * square_m, ny * square_m
    squares = []
    for i in range(nx):
        for j in range(ny):
            if (i + j) % 2 == 0:
                cx = -w / 2 + (i + 0.5) * square_m
                cy = -h / 2 + (j + 0.5) * square_m
                squares.append(f'<geom type="box" pos="{cx:.6f} {cy:.6f} 0.0002" '
                               f'size="{square_m / 2:.6f} {square_m / 2:.6f} 0.0002" rgba="0.02 0.02 0.02 1"/>')
    margin = square_m
    pos = " ".join(f"{v:.9g}" for v in cam_pos)
    xy = " ".join(f"{v:.9g}" for v in cam_xyaxes)
    return f"""<mujoco model="checkerboard_calibration">
  <visual><global offwidth="{image_size[0]}" offheight="{image_size[1]}"/>
    <headlight ambient="0.5 0.5 0.5" diffuse="0.4 0.4 0.4" specular="0 0 0"/></visual>
  <worldbody>
    <light directional="true" pos="0 0 2" dir="0 0 -1" diffuse="0.3 0.3 0.3" specular="0 0 0"/>
    <camera name="cam" pos="{pos}" xyaxes="{xy}" fovy="{fovy_deg:.9g}"/>
    <body name="board" mocap="true">
      <geom type="box" pos="0 0 -0.001" size="{w / 2 + margin:.6f} {h / 2 + margin:.6f} 0.001" rgba="0.95 0.95 0.95 1"/>
      {' '.join(squares)}
    </body>
  </worldbody>
</mujoco>"""


def board_object_points(inner_corners=(9, 6), square_m: float = 0.02) -> np.ndarray:
    """The board's inner corners in its own frame, in findChessboardCorners' order (rows of x)."""
    nx, ny = inner_corners
    w, h = (nx + 1) * square_m, (ny + 1) * square_m
    xs = -w / 2 + square_m * (1 + np.arange(nx))
    ys = -h / 2 + square_m * (1 + np.arange(ny))
    return np.array([[x, y, 0.0] for y in ys for x in xs], np.float32)


def _camera_placement(model: mujoco.MjModel, camera: str):
    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    if cid < 0:
        raise ValueError(f"no camera {camera!r} in the model")
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    xmat = d.cam_xmat[cid].reshape(3, 3)
    return d.cam_xpos[cid].copy(), np.concatenate([xmat[:, 0], xmat[:, 1]]), float(model.cam_fovy[cid])


def render_checkerboard_views(model: mujoco.MjModel, camera: str = "top", n_views: int = 16, seed: int = 0,
                              camera_model: CameraModel | None = None, image_size=(512, 512),
                              inner_corners=(9, 6), square_m: float = 0.02, floor_z: float = 0.0):
    """Render ``n_views`` grayscale views of a checkerboard posed at random in front of ``camera``.

    Returns (images, the ideal pinhole intrinsics the renderer used).
    """
    pos, xyaxes, fovy = _camera_placement(model, camera)
    xml = checkerboard_scene_xml(pos, xyaxes, fovy, image_size, inner_corners, square_m)
    board_model = mujoco.MjModel.from_xml_string(xml)
    cam = CameraRenderer(board_model, "cam", RenderSettings(height=image_size[1], width=image_size[0],
                                                           offsamples=4, light_scale=1.0),
                         camera_model=camera_model)
    data = mujoco.MjData(board_model)
    rng = np.random.default_rng(seed)
    dist = float(pos[2] - floor_z)
    images = []
    for _ in range(n_views):
        # From the floor up to 60% of the way to the camera, tilted up to ±40°, within view.
        z = floor_z + rng.uniform(0.0, 0.6) * dist
        depth = pos[2] - z
        half_view = depth * np.tan(np.radians(fovy) / 2)
        xy = pos[:2] + rng.uniform(-0.45, 0.45, 2) * half_view
        quat = np.zeros(4)
        ax, ay, az = np.radians(rng.uniform(-40, 40)), np.radians(rng.uniform(-40, 40)), rng.uniform(-np.pi, np.pi)
        mujoco.mju_euler2Quat(quat, np.array([ax, ay, az]), "xyz")
        data.mocap_pos[0] = [xy[0], xy[1], z]
        data.mocap_quat[0] = quat
        data.time = 0.0
        images.append(cam.render(data))
    k = cam.intrinsics()
    cam.close()
    return images, k


def calibrate_intrinsics(images, inner_corners=(9, 6), square_m: float = 0.02):
    """OpenCV calibrateCamera on checkerboard views; returns (K, dist, rms px, views used)."""
    objp = board_object_points(inner_corners, square_m)
    obj_pts, img_pts = [], []
    size = None
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    for img in images:
        gray = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        size = gray.shape[::-1]
        found, corners = cv2.findChessboardCorners(gray, inner_corners,
                                                   cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not found:
            continue
        corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), crit)
        obj_pts.append(objp)
        img_pts.append(corners)
    if len(obj_pts) < 4:
        raise RuntimeError(f"checkerboard found in only {len(obj_pts)} of {len(images)} views; need >= 4")
    # k3 is not identifiable at a 35° field of view (it trades off against k2): fixed at 0.
    rms, k, dist, _, _ = cv2.calibrateCamera(obj_pts, img_pts, size, None, None, flags=cv2.CALIB_FIX_K3)
    return k, dist.ravel()[:5], float(rms), len(obj_pts)


# --------------------------------------------------------------------------- tank circle
def fit_circle(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares (Kåsa) circle through points; returns (centre, radius)."""
    p = np.asarray(points, float)
    a = np.c_[2 * p, np.ones(len(p))]
    b = (p ** 2).sum(1)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    c = sol[:2]
    return c, float(np.sqrt(sol[2] + c @ c))


def tank_edge_points(gray: np.ndarray, centre_guess=None, r_min: float = 120.0, r_max: float = 250.0,
                     n_rays: int = 360) -> np.ndarray:
    """Sub-pixel points of the tank's inner edge: along rays from the centre, where the light floor
    first falls to halfway between floor and wall brightness."""
    h, w = gray.shape
    c = np.array(centre_guess if centre_guess is not None else ((w - 1) / 2, (h - 1) / 2), float)
    g = gray.astype(np.float32)
    floor = float(np.median(g[int(c[1]) - 50:int(c[1]) + 50, int(c[0]) - 50:int(c[0]) + 50]))
    radii = np.arange(r_min, r_max, 0.25)
    pts = []
    for a in np.linspace(0, 2 * np.pi, n_rays, endpoint=False):
        xs = (c[0] + radii * np.cos(a)).astype(np.float32)
        ys = (c[1] + radii * np.sin(a)).astype(np.float32)
        prof = cv2.remap(g, xs[None, :], ys[None, :], cv2.INTER_LINEAR).ravel()
        low = float(prof.min())
        if floor - low < 30:
            continue
        level = 0.5 * (floor + low)
        below = np.nonzero(prof < level)[0]
        if len(below) == 0 or below[0] == 0:
            continue
        i = below[0]
        # linear interpolation between the last bright and first dark sample
        f = (prof[i - 1] - level) / (prof[i - 1] - prof[i])
        r = radii[i - 1] + f * (radii[i] - radii[i - 1])
        pts.append(c + r * np.array([np.cos(a), np.sin(a)]))
    return np.array(pts)


def calibrate_tank(gray: np.ndarray, camera_matrix, dist_coeffs, tank_radius_m: float = constants.TANK_RADIUS) -> tuple[np.ndarray, float, int]:
    """Tank centre (undistorted px) and inner radius (px) from one top image; robust to a few blobs on the edge."""
    pts = tank_edge_points(gray)
    if len(pts) < 20:
        raise RuntimeError(f"tank edge found on only {len(pts)} rays; is this a top view of the tank?")
    if np.any(dist_coeffs):
        pts = cv2.undistortPoints(pts.reshape(-1, 1, 2), camera_matrix, np.asarray(dist_coeffs),
                                  P=camera_matrix,
                                  criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-8)).reshape(-1, 2)
    keep = np.ones(len(pts), bool)
    for _ in range(3):
        c, r = fit_circle(pts[keep])
        res = np.abs(np.linalg.norm(pts - c, axis=1) - r)
        keep = res < max(3 * np.median(res[keep]), 0.3)
    c, r = fit_circle(pts[keep])
    return c, r, int(keep.sum())


def fit_homography(bottom_px: np.ndarray, top_px: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares homography from grid correspondences; returns (H, rms residual in target units)."""
    b = np.asarray(bottom_px, float).reshape(-1, 2)
    t = np.asarray(top_px, float).reshape(-1, 2)
    ok = np.all(np.isfinite(b), 1) & np.all(np.isfinite(t), 1)
    if ok.sum() < 4:
        raise RuntimeError(f"only {int(ok.sum())} valid grid correspondences; need >= 4")
    hmat, _ = cv2.findHomography(b[ok], t[ok], 0)
    q = np.c_[b[ok], np.ones(ok.sum())] @ hmat.T
    res = q[:, :2] / q[:, 2:3] - t[ok]
    return hmat, float(np.sqrt(np.mean(np.sum(res ** 2, 1))))


# ------------------------------------------------------------------ the whole procedure
def calibrate_twin(model: mujoco.MjModel | None = None, top_camera: CameraModel | None = None,
                   bottom_camera: CameraModel | None = None, n_views: int = 16, grid: int = 10,
                   grid_half_width: float = 0.2, seed: int = 0) -> Calibration:
    """Calibrate the twin's cameras from renders only, as on the real setup.

    1. top intrinsics + distortion from ``n_views`` checkerboard views;
    2. tank centre and scale from an empty-tank top render;
    3. bottom → world: the robot visits a ``grid`` × ``grid`` grid inside the tank
       (teleported, with the lure resting over it); the top camera locates the lure,
       the bottom camera the LED midpoint.
    """
    from lurebot_sim.perception.bottom import LedTracker
    from lurebot_sim.perception.scene import Pose2D, TwinScene, load_scene_model
    from lurebot_sim.perception.tracker import Tracker, TrackerConfig

    model = model or load_scene_model()
    top_camera = top_camera or CameraModel()
    views, k_true = render_checkerboard_views(model, "top", n_views=n_views, seed=seed,
                                              camera_model=top_camera)
    k, dist, rms, n_used = calibrate_intrinsics(views)

    scene = TwinScene(model)
    data = mujoco.MjData(model)
    scene.hide_fish(data)
    top = CameraRenderer(model, "top", camera_model=top_camera)
    bottom = CameraRenderer(model, "bottom", RenderSettings(height=480, width=640, grayscale=False, light_scale=1.0),
                            camera_model=bottom_camera, share=top)
    scene.set(data, lure=Pose2D(0.0, 0.0, 0.0), robot=Pose2D(0.0, 0.0, 0.0))
    mujoco.mj_forward(model, data)
    centre, radius, n_edge = calibrate_tank(top.render(data), k, dist)
    top_cal = TopCalibration(k, dist, (512, 512), centre, radius, reprojection_rms_px=rms, n_views=n_used)

    # The empty tank (lure moved away) as the grid tracker's background, so the lure is found
    # by its difference to it even where the threshold alone would not do (a dark image).
    scene.set(data, lure=Pose2D(50.0, 0.0, 0.0))
    mujoco.mj_forward(model, data)
    empty = top.render(data)
    mask = top_cal.tank_mask()
    leds = LedTracker()
    xs = np.linspace(-grid_half_width, grid_half_width, grid)
    b_pts, w_pts = [], []
    for gx in xs:
        for gy in xs:
            if np.hypot(gx, gy) > grid_half_width * 1.0001:
                continue
            robot = Pose2D(float(gx), float(gy), 0.0)
            scene.set(data, lure=scene.lure_under_robot(robot), robot=robot)
            mujoco.mj_forward(model, data)
            tr = Tracker(TrackerConfig(n_targets=1, learn_frames=1), mask=mask)
            tr.set_background(empty)
            res = tr.update(top.render(data))
            front, back = leds.measure(bottom.render(data))
            if not res.measured[0] or not (np.all(np.isfinite(front)) and np.all(np.isfinite(back))):
                continue
            lure_xy = top_cal.pixel_to_world(res.positions[0], scene.lure_z)
            # the robot is under the lure's magnet, which sits ahead of the lure's centre (yaw 0: +x)
            w_pts.append(lure_xy + np.array([scene.lure_magnet_offset, 0.0]))
            b_pts.append(0.5 * (front + back))
    hmat, res_m = fit_homography(np.array(b_pts), np.array(w_pts))
    top.close()
    bottom.close()
    meta = {"true_top_camera_matrix": k_true.tolist(), "tank_edge_points": n_edge,
            "top_camera_model": top_camera.to_dict(),
            "bottom_camera_model": (bottom_camera or CameraModel()).to_dict(),
            "grid": grid, "grid_half_width_m": grid_half_width, "seed": seed,
            "led_counts": leds.counts}
    return Calibration(top_cal, BottomCalibration(hmat, res_m, len(b_pts)), meta)
