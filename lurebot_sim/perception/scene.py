"""Posing the twin's fish, lure and robot kinematically, and reading their true poses.

Used to render scripted episodes with exact ground truth (tracking validation,
calibration grids) without running the dynamics. Everything is read from the
MJCF by name: the lure's and robot's planar joints, the fish's mocap body, the
height of each body (the plane the top camera sees it on) and the lure
magnet's offset from the lure's centre. The fish is a chain that bends
(:class:`lurebot_sim.physics.fish_body.FishBody`): ``set(..., fish_bend=...)``
poses its tail segments.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from lurebot_sim.physics.fish_body import FishBody
from lurebot_sim.physics.scene import agent_name, build_model


def load_scene_model(pairs: int = 1, fish: int = 1) -> mujoco.MjModel:
    """The twin's MJCF scene with ``pairs`` pairs and ``fish`` fish (:func:`lurebot_sim.physics.scene.compose`)."""
    return build_model(pairs=pairs, fish=fish)


@dataclass(frozen=True)
class Pose2D:
    x: float
    y: float
    yaw: float


class TwinScene:
    """Named access to the poses of fish ``fish`` (mocap), and of pair ``pair``'s lure and robot (planar joints)."""

    def __init__(self, model: mujoco.MjModel, pair: int = 0, fish: int = 0):
        self.model = model
        name2id = lambda kind, n: mujoco.mj_name2id(model, kind, n)  # noqa: E731
        self._adr = {}
        for j in ("lure_x", "lure_y", "lure_yaw", "robot_x", "robot_y", "robot_yaw"):
            jid = name2id(mujoco.mjtObj.mjOBJ_JOINT, agent_name(j, pair))
            if jid < 0:
                raise ValueError(f"the scene has no joint {agent_name(j, pair)!r}; the perception room poses the "
                                 f"lure and robot by it")
            self._adr[j] = model.jnt_qposadr[jid]
        names = {"fish": agent_name("fish", fish), "lure": agent_name("lure", pair),
                 "lurebot": agent_name("lurebot", pair)}
        self.fish_body = name2id(mujoco.mjtObj.mjOBJ_BODY, names["fish"])
        self.lure_body = name2id(mujoco.mjtObj.mjOBJ_BODY, names["lure"])
        self.robot_body = name2id(mujoco.mjtObj.mjOBJ_BODY, names["lurebot"])
        if min(self.fish_body, self.lure_body, self.robot_body) < 0:
            raise ValueError(f"the scene needs bodies {sorted(names.values())}")
        self.fish_mocap = model.body_mocapid[self.fish_body]
        if self.fish_mocap < 0:
            raise ValueError(f"the {names['fish']!r} body must be a mocap body")
        # The lure's and robot's slide joints are offsets from their body's rest position.
        self._lure_rest = model.body_pos[self.lure_body].copy()
        self._robot_rest = model.body_pos[self.robot_body].copy()
        self.fish_z = float(model.body_pos[self.fish_body][2])
        #: the fish's mocap chain (head + tail segments)
        self.fish_chain = FishBody(model, fish)
        self.lure_z = float(self._lure_rest[2])
        sid = name2id(mujoco.mjtObj.mjOBJ_SITE, agent_name("lure_magnet", pair))
        #: lure magnet ahead of the lure's centre (m): at rest it sits over the robot's magnet
        self.lure_magnet_offset = float(model.site_pos[sid][0]) if sid >= 0 else 0.0

    def set(self, data: mujoco.MjData, fish: Pose2D | None = None, lure: Pose2D | None = None,
            robot: Pose2D | None = None, fish_bend: np.ndarray | None = None) -> None:
        """Place the agents (world x, y in metres, yaw in radians); ``None`` leaves one as it is.

        ``fish_bend``: yaw of each tail segment relative to the fish's head (rad; default straight),
        e.g. ``self.fish_chain.shape(kick_age, kick_speed, turn)``.
        """
        q = data.qpos
        if lure is not None:
            q[self._adr["lure_x"]] = lure.x - self._lure_rest[0]
            q[self._adr["lure_y"]] = lure.y - self._lure_rest[1]
            q[self._adr["lure_yaw"]] = lure.yaw
        if robot is not None:
            q[self._adr["robot_x"]] = robot.x - self._robot_rest[0]
            q[self._adr["robot_y"]] = robot.y - self._robot_rest[1]
            q[self._adr["robot_yaw"]] = robot.yaw
        if fish is not None:
            self.fish_chain.pose(data.mocap_pos, data.mocap_quat, fish.x, fish.y, fish.yaw, fish_bend)

    def hide_fish(self, data: mujoco.MjData) -> None:
        """Move the fish (every segment) out of every camera's view (calibration is done without fish)."""
        for m in self.fish_chain.mocap:
            data.mocap_pos[m] = [0.0, 0.0, -50.0]

    def get(self, data: mujoco.MjData) -> dict[str, Pose2D]:
        """True planar poses of fish, lure and robot from the (forwarded) data."""
        out = {}
        for name, body in (("fish", self.fish_body), ("lure", self.lure_body), ("robot", self.robot_body)):
            xm = data.xmat[body].reshape(3, 3)
            out[name] = Pose2D(float(data.xpos[body][0]), float(data.xpos[body][1]),
                               float(np.arctan2(xm[1, 0], xm[0, 0])))
        return out

    def lure_under_robot(self, robot: Pose2D) -> Pose2D:
        """Where the lure rests when its magnet sits over the robot's (same heading)."""
        return Pose2D(robot.x - self.lure_magnet_offset * np.cos(robot.yaw),
                      robot.y - self.lure_magnet_offset * np.sin(robot.yaw), robot.yaw)
