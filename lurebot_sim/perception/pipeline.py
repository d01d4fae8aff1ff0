"""From camera frames to tracked poses in metres, and perception in the closed loop (condition 5).

:class:`Perception` joins the top tracker, the bottom LED tracker and the
calibration: the robot's pose from the bottom camera, mapped into the top
image, tells which top blob is the lure (identity 0); the others are fish.
:class:`TrackedObserver` renders both cameras from the twin's physics every
control step, runs :class:`Perception`, and returns an observation with the
environment's keys, delayed by the pipeline's latency;
:class:`lurebot_sim.perception.wrapper.TrackedEnvironment` wraps an environment
with it, so that an agent sees only what the cameras saw.
"""

from __future__ import annotations

import collections
import time
from dataclasses import dataclass

import numpy as np

from lurebot_sim import constants
from lurebot_sim.perception.bottom import LedConfig, LedTracker
from lurebot_sim.perception.calibration import Calibration
from lurebot_sim.perception.tracker import FrameResult, Tracker, TrackerConfig

#: How :class:`TrackedObserver` renders its cameras: only the pixels the trackers read, or whole frames.
RENDER_PATHS = ("cropped", "full")

#: Frame rate of both cameras, Hz: they run at the control rate (docs/facts.md, "Clocks").
CAMERA_RATE_HZ = 1.0 / constants.CONTROL_TIMESTEP


@dataclass
class TrackedPoses:
    """One frame's answer, world frame (metres, radians). NaN where unknown.

    ``poses[i]`` = (x, y, heading) of identity i (0 = lure, then fish), taken from the
    measurement when ``measured[i]``, else from the tracker's prediction.
    """

    t: float
    robot_pose: np.ndarray  # (3,)
    poses: np.ndarray  # (N, 3)
    velocities: np.ndarray  # (N, 2)
    measured: np.ndarray  # (N,) bool
    merged: np.ndarray  # (N,) bool
    robot_measured: bool
    latency_s: float
    top: FrameResult


class Perception:
    """Top + bottom frames → :class:`TrackedPoses`.

    ``plane_z`` gives the height (m) at which each identity is seen: the lure's and the
    fish's centres sit a few millimetres above the floor, and the scale changes with
    height. ``velocity_window`` frames make the backward difference of the velocities.
    """

    def __init__(self, calibration: Calibration, tracker_config: TrackerConfig | None = None,
                 led_config: LedConfig | None = None, lure_z: float = 0.0, fish_z: float = 0.0,
                 lure_magnet_offset: float = 0.0, velocity_window: int = 3, frame_period: float = constants.CONTROL_TIMESTEP):
        if calibration.bottom is None:
            raise ValueError("Perception needs a calibration with a bottom → world mapping")
        if velocity_window < 1:
            raise ValueError(f"velocity_window must be >= 1 frame; got {velocity_window}")
        self.calibration = calibration
        tracker_config = tracker_config or TrackerConfig()
        # The mask is a circle in the undistorted image: through the lens it is not one.
        mask = calibration.top.tank_mask(tracker_config.mask_radius_px)
        self.tracker = Tracker(tracker_config, calibration.top.image_size[::-1], mask=mask)
        self.leds = LedTracker(led_config)
        n = self.tracker.config.n_targets
        self.plane_z = np.array([lure_z] + [fish_z] * (n - 1))
        self.lure_magnet_offset = lure_magnet_offset
        self.velocity_window = velocity_window
        self.frame_period = frame_period
        self._history: collections.deque = collections.deque(maxlen=velocity_window + 1)
        self._robot_last = np.full(3, np.nan)
        self.counts = {"robot_missing": 0, "robot_predicted": 0, "lure_hint_missing": 0}

    def robot_from_bottom(self, bottom_frame: np.ndarray) -> np.ndarray:
        """Robot (x, y, yaw) in the world from the bottom frame's LEDs; NaN if an LED is missing."""
        front, back = self.leds.measure(bottom_frame)
        if not (np.all(np.isfinite(front)) and np.all(np.isfinite(back))):
            return np.full(3, np.nan)
        f, b = self.calibration.bottom.bottom_to_world(np.stack([front, back]))
        mid = 0.5 * (f + b)
        return np.array([mid[0], mid[1], np.arctan2(f[1] - b[1], f[0] - b[0])])

    def process(self, top_frame: np.ndarray | None, bottom_frame: np.ndarray | None, t: float,
                top_regions=None) -> TrackedPoses:
        """One frame pair. ``top_regions``: boxes outside which the top frame equals the tracker's still
        frame (:meth:`Tracker.update`'s ``regions``)."""
        t0 = time.perf_counter()
        top = self.calibration.top
        robot = self.robot_from_bottom(bottom_frame) if bottom_frame is not None else np.full(3, np.nan)
        robot_measured = bool(np.all(np.isfinite(robot)))
        if robot_measured:
            self._robot_last = robot
        else:
            self.counts["robot_missing"] += 1
            if np.all(np.isfinite(self._robot_last)):
                # The PID does the same when a pose repeats: it extrapolates; here we hold it.
                robot = self._robot_last.copy()
                self.counts["robot_predicted"] += 1
        hint = None
        if np.all(np.isfinite(robot)):
            c, s = np.cos(robot[2]), np.sin(robot[2])
            lure_xy = robot[:2] - self.lure_magnet_offset * np.array([c, s])
            hint = top.world_to_pixel(lure_xy, self.plane_z[0])
        else:
            self.counts["lure_hint_missing"] += 1
        res = self.tracker.update(top_frame, lure_hint=hint, regions=top_regions)
        n = len(self.plane_z)
        poses = np.full((n, 3), np.nan)
        src = np.where(res.measured[:, None], res.positions, res.predicted)
        # every identity in one call, each at its own height (the mapping is per point)
        seen = np.all(np.isfinite(src), axis=1)
        if seen.any():
            poses[seen, :2] = top.pixel_to_world(src[seen], self.plane_z[seen])
            headed = seen & np.isfinite(res.headings)
            if headed.any():
                poses[headed, 2] = top.heading_to_world(src[headed], res.headings[headed], self.plane_z[headed])
        self._history.append((t, poses[:, :2].copy()))
        vel = np.full((n, 2), np.nan)
        if len(self._history) >= 2:
            (ta, pa), (tb, pb) = self._history[0], self._history[-1]
            if tb > ta:
                vel = (pb - pa) / (tb - ta)
        return TrackedPoses(t, robot, poses, vel, res.measured.copy(), res.merged.copy(), robot_measured,
                            time.perf_counter() - t0, res)

    def all_counts(self) -> dict[str, int]:
        out = {f"top_{k}": v for k, v in self.tracker.counts.items()}
        out.update({f"bottom_{k}": v for k, v in self.leds.counts.items()})
        out.update(self.counts)
        return out


class TrackedObserver:
    """Perception in the loop: ``observer(timestep) -> observation`` with the environment's keys.

    Each call renders ``top`` and ``bottom`` from ``env.physics`` (through the camera
    model), tracks, and returns ``robot_pose``, ``lure_pose``, ``lure_velocity``,
    ``fish_pose``, ``fish_velocity`` as the tracker saw them ``latency_frames``
    camera frames ago (1 by default: a frame is exposed, transferred and tracked
    while the previous command runs). Before the first tracked frame is old
    enough, the oldest one is returned. A quantity the tracker never measured
    yet falls back to the environment's value once, counted as ``startup_fallbacks``.

    Parameters mirror the runner's ``[perception]`` table: ``camera_noise``, ``blur``,
    ``distortion`` switch on the camera model's effects (values of
    :meth:`CameraModel.realistic`); ``look`` renders the top camera with a look and
    realism profile measured on real footage (a name of
    :func:`lurebot_sim.perception.realism.look_names` at the twin's 512 px, e.g.
    ``"fasttrack_14"``; ``""``: the plain twin); ``calibration`` (a path or
    :class:`Calibration`) skips the render-based calibration done at construction.
    ``estimator`` filters each frame as it reaches the controller
    (:mod:`lurebot_sim.perception.estimator`: ``"kalman"`` with ``estimator_settings``,
    or a ready object with ``step(TrackedPoses) -> TrackedPoses``); ``""`` hands over
    the tracker's poses as they are.

    ``render`` (one of :data:`RENDER_PATHS`): ``"cropped"`` rasterises of each camera only the
    boxes about the bodies that move, pasted onto the scene without them rendered once
    (:meth:`CameraRenderer.render_pinhole` with ``region="moving"``: the same images);
    ``"full"`` rasterises every pixel of both frames (docs/perception.md, "Benchmarks").
    """

    def __init__(self, env, camera_noise: bool = False, blur: bool = False, distortion: bool = False,
                 latency_frames: int = 1, calibration=None, tracker: dict | None = None,
                 background: str = "empty_tank", seed: int = 0, look: str = "", estimator="",
                 estimator_settings: dict | None = None, render: str = "cropped"):
        from lurebot_sim.perception.calibration import calibrate_twin
        from lurebot_sim.perception.estimator import make_estimator
        from lurebot_sim.perception.camera_model import CameraModel
        from lurebot_sim.perception.render import BOTTOM_TRACKING, TOP_TRACKING, CameraRenderer
        from lurebot_sim.perception.scene import TwinScene

        if render not in RENDER_PATHS:
            raise ValueError(f"render must be one of {RENDER_PATHS}; got {render!r}")
        if latency_frames < 0:
            raise ValueError(f"latency_frames must be >= 0; got {latency_frames}")
        if background not in ("empty_tank", "learn"):
            raise ValueError(f"background must be 'empty_tank' or 'learn'; got {background!r}")
        self.env = env
        physics = env.physics
        self._period = env.control_timestep()  # one frame per control step
        model = physics.model.ptr
        real = CameraModel.realistic()
        self.top_camera = CameraModel(
            distortion=real.distortion if distortion else (0.0,) * 5,
            exposure_s=real.exposure_s if blur else 0.0,
            electrons_per_dn=real.electrons_per_dn if camera_noise else 0.0,
            read_noise_dn=real.read_noise_dn if camera_noise else 0.0, seed=seed)
        self.bottom_camera = CameraModel(electrons_per_dn=real.electrons_per_dn if camera_noise else 0.0,
                                         read_noise_dn=real.read_noise_dn if camera_noise else 0.0, seed=seed + 1)
        if calibration is None:
            calibration = calibrate_twin(model, top_camera=self.top_camera.with_(exposure_s=0.0),
                                         bottom_camera=self.bottom_camera, seed=seed)
        elif not isinstance(calibration, Calibration):
            calibration = Calibration.load(calibration)
        self.calibration = calibration
        self.scene = TwinScene(model)
        self.perception = Perception(calibration, TrackerConfig.from_dict(tracker or {}),
                                     lure_z=self.scene.lure_z, fish_z=self.scene.fish_z,
                                     lure_magnet_offset=self.scene.lure_magnet_offset)
        if look:
            from lurebot_sim.perception.realism import look_names, look_settings

            if look not in look_names(512):
                raise ValueError(f"look must be one of {look_names(512)} (measured at the twin's 512 px) or ''; "
                                 f"got {look!r}")
            top_settings = look_settings(look, seed=seed)
        else:
            top_settings = TOP_TRACKING
        self.look = look
        self.top = CameraRenderer(model, "top", top_settings, camera_model=self.top_camera)
        self.render_path = render
        self._region = "moving" if render == "cropped" else "full"
        self.bottom = CameraRenderer(model, "bottom", BOTTOM_TRACKING, camera_model=self.bottom_camera, share=self.top)
        if background == "empty_tank":
            self.perception.tracker.set_background(self._empty_tank(physics))
        # The cropped render's frames equal the scene without its moving bodies outside the boxes it rendered
        # (no look, an ideal camera): the tracker then looks at those boxes only, with the same blobs
        # (Tracker.update's regions); otherwise, and with a learned background, at the whole frame.
        still = self.top.still_frame() if render == "cropped" and background == "empty_tank" else None
        self._top_regions = still is not None and self.perception.tracker.set_still(still)
        self.latency_frames = latency_frames
        # A ready estimator (anything with step(TrackedPoses) -> TrackedPoses), or the name of one.
        self.estimator = (make_estimator(estimator, estimator_settings, self.perception.tracker.config.n_targets,
                                         walls=physics.walls(), wheel_base=physics.wheel_base())
                          if isinstance(estimator, str) else estimator)
        self._fed = None
        self._estimated = None
        self._queue: collections.deque = collections.deque(maxlen=latency_frames + 1)
        self._previous = None
        self._last_obs: dict[str, np.ndarray] = {}
        self.frame_times: list[float] = []
        self._counts = {"frames": 0, "startup_fallbacks": 0, "predicted_fish": 0, "predicted_lure": 0}

    def _empty_tank(self, physics) -> np.ndarray:
        """The top view without fish and lure (a recording of the empty tank)."""
        import mujoco

        from lurebot_sim.perception.scene import Pose2D

        self.top.sync(physics)
        self.scene.hide_fish(self.top.data)
        self.scene.set(self.top.data, lure=Pose2D(50.0, 0.0, 0.0))
        mujoco.mj_kinematics(self.top.model, self.top.data)
        mujoco.mj_camlight(self.top.model, self.top.data)
        return self.top.render_pinhole()

    @property
    def counts(self) -> dict[str, int]:
        out = dict(self._counts)
        out.update(self.perception.all_counts())
        if self.estimator is not None and hasattr(self.estimator, "counts"):
            out.update({f"estimator_{k}": v for k, v in self.estimator.counts.items()})
        out.update({f"camera_{k}": v for k, v in self.top_camera.counts.items()})
        return out

    def __call__(self, timestep) -> collections.OrderedDict:
        t0 = time.perf_counter()
        physics = self.env.physics
        top = self.top.render(physics, self._previous, self._period, region=self._region)
        bottom = self.bottom.render(physics, region=self._region)
        self._previous = self.top.snapshot(physics)
        tracked = self.perception.process(top, bottom, float(physics.data.time), self.top_regions())
        self._counts["frames"] += 1
        self._queue.append(tracked)
        seen = self._queue[0]
        if self.estimator is not None:  # each frame is filtered once, when it reaches the controller
            if seen is not self._fed:
                self._fed, self._estimated = seen, self.estimator.step(seen)
            seen = self._estimated
        truth = timestep.observation
        obs = collections.OrderedDict()
        obs["robot_pose"] = self._value("robot_pose", seen.robot_pose, truth)
        obs["lure_pose"] = self._value("lure_pose", seen.poses[0], truth)
        obs["lure_velocity"] = self._value("lure_velocity", seen.velocities[0], truth)
        obs["fish_pose"] = self._value("fish_pose", seen.poses[1], truth)
        obs["fish_velocity"] = self._value("fish_velocity", seen.velocities[1], truth)
        self._counts["predicted_lure"] += int(not seen.measured[0])
        self._counts["predicted_fish"] += int(not seen.measured[1])
        for key in truth:
            if key not in obs:
                obs[key] = np.array(truth[key], copy=True)
        self.frame_times.append(time.perf_counter() - t0)
        return obs

    def command(self, left: float, right: float) -> None:
        """The wheel-speed commands sent now, for an estimator that predicts the robot from them."""
        if self.estimator is not None and hasattr(self.estimator, "command"):
            self.estimator.command(float(self.env.physics.data.time), float(left), float(right))

    def top_regions(self):
        """The boxes outside which the last top frame equals the tracker's still frame, or None (whole frame)."""
        return self.top.last_regions if self._top_regions else None

    def _value(self, key, value, truth) -> np.ndarray:
        value = np.asarray(value, float)
        ref = np.asarray(truth[key], float)
        if value.shape != ref.shape:
            value = value[: ref.size].reshape(ref.shape)
        bad = ~np.isfinite(value)
        if bad.any():
            last = self._last_obs.get(key)
            if last is not None:
                value = np.where(bad, last, value)
            else:
                self._counts["startup_fallbacks"] += 1
                value = np.where(bad, ref, value)
        self._last_obs[key] = value
        return value.copy()

    def close(self) -> None:
        self.top.close()
        self.bottom.close()
