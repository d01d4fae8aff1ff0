"""The twin's ``Physics``: named accessors for robot, lure and fish, and a substep loop with the magnet.

dm_control holds ``xfrc_applied`` constant over the substeps of a control step,
but the magnet's force changes with the lure's offset every substep. So
:meth:`Physics.step` runs its own loop: before each ``mj_step`` it advances the
robot's firmware when a tick is due and recomputes the dipole force from
``qpos`` in plain float arithmetic (docs/facts.md, "Costs": small numpy arrays would halve the
speed). Everything it needs from the model (wheel radius, magnet moments and
offsets, joint addresses) is read once, by name, when the model is loaded.
"""

from __future__ import annotations

import collections
import math

import mujoco
import numpy as np
from dm_control.mujoco import engine
from dm_control.mujoco import wrapper

from lurebot_sim.agents import AgentState
from lurebot_sim.physics import magnet
from lurebot_sim.physics.fish_body import FishBody
from lurebot_sim.physics import scene


def _wrap(angle: float) -> float:
    """The observed yaw of a hinge, in (-pi, pi].

    Not :func:`lurebot_sim.angles.wrap_angle`: the two round differently in the
    last bits (0.1 gives 0.09999999999999999 here, 0.10000000000000009 there),
    and every episode's numbers follow from this observation (the stored
    digest of tests/runner checks them bit for bit).
    """
    return math.atan2(math.sin(angle), math.cos(angle))


class Physics(engine.Physics):
    """MuJoCo physics of the biohybrid tank (SI units: metres, radians, m/s, N)."""

    @classmethod
    def from_overrides(cls, path=None, **overrides) -> "Physics":
        """Compile the scene (default: the shipped one) with named parameter overrides."""
        return cls.from_model(wrapper.MjModel(scene.build_model(path, **overrides)))

    # -- set-up --------------------------------------------------------------------------------

    def _reload_from_data(self, data):
        super()._reload_from_data(data)
        m = self.model.ptr
        scene.validate_model(m)

        def nid(kind, name):
            return mujoco.mj_name2id(m, kind, name)

        body, joint, site = mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_SITE
        self._robot_id = nid(body, "lurebot")
        self._lure_id = nid(body, "lure")
        self._fish_mocap = int(m.body_mocapid[nid(body, "fish")])
        self._rq = int(m.jnt_qposadr[nid(joint, "robot_x")])  # x, y, z, yaw follow in order
        self._rv = int(m.jnt_dofadr[nid(joint, "robot_x")])
        self._lq = int(m.jnt_qposadr[nid(joint, "lure_x")])
        self._lv = int(m.jnt_dofadr[nid(joint, "lure_x")])
        self._wheel_dofs = [int(m.jnt_dofadr[nid(joint, n)]) for n in ("left_wheel", "right_wheel")]
        self._wheel_act = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in ("left_wheel", "right_wheel")]
        if self._wheel_act != [0, 1] or m.nu != 2:
            raise ValueError(f"the model must have exactly the two wheel actuators, left then right; got nu={m.nu}")

        # Rest geometry of the two magnets, as floats: body origin + site offset in the body frame.
        rb = m.body_pos[self._robot_id].tolist()
        lb = m.body_pos[self._lure_id].tolist()
        rs = m.site_pos[nid(site, "robot_magnet")].tolist()
        ls = m.site_pos[nid(site, "lure_magnet")].tolist()
        lc = m.body_ipos[self._lure_id].tolist()
        rc = m.body_ipos[self._robot_id].tolist()
        self._robot_origin = rb
        self._lure_origin = lb
        self._robot_magnet_local = rs
        self._lure_magnet_local = ls
        # Lever arms from each body's centre of mass to its magnet (xfrc_applied acts at the COM).
        self._lure_arm = (ls[0] - lc[0], ls[1] - lc[1])
        self._robot_arm = (rs[0] - rc[0], rs[1] - rc[1])
        self._rest_gap = (lb[2] + ls[2]) - (rb[2] + rs[2])
        if not self._rest_gap > 0:
            raise ValueError(f"the lure's magnet must sit above the robot's; the model's gap is {self._rest_gap} m")
        numeric = mujoco.mjtObj.mjOBJ_NUMERIC
        self._moments = tuple(float(m.numeric_data[m.numeric_adr[mujoco.mj_name2id(m, numeric, n)]])
                              for n in ("magnet_moment_robot", "magnet_moment_lure"))
        self._k = magnet.coupling_constant(*self._moments)
        self._wheel_radius = float(m.geom_size[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "left_wheel"), 0])
        self._wheel_base = float(m.body_pos[nid(body, "left_wheel"), 1] - m.body_pos[nid(body, "right_wheel"), 1])
        if not (self._wheel_radius > 0 and self._wheel_base > 0):
            raise ValueError(f"wheel radius and wheel base must be > 0; the model has "
                             f"{self._wheel_radius} m and {self._wheel_base} m")
        self._check_magnet_stiffness(m)
        mu = float(m.geom_friction[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "lure_hull"), 0])
        weight = float(m.body_mass[self._lure_id] * -m.opt.gravity[2] * (1.0 - m.body_gravcomp[self._lure_id]))
        self._capture_radius = magnet.capture_radius(*self._moments, self._rest_gap, mu, weight)
        self._fish_z = float(m.body_pos[nid(body, "fish"), 2])
        self._fish_body = FishBody(m)
        self._fish_velocity = (0.0, 0.0)
        self._force = (0.0, 0.0, 0.0)
        self._firmware = None
        # Views into mjData, refreshed with it (these arrays never move while data lives).
        self._qpos = self.data.ptr.qpos
        self._qvel = self.data.ptr.qvel
        self._xfrc = self.data.ptr.xfrc_applied.reshape(-1)
        self._ctrl = self.data.ptr.ctrl
        self._mocap_pos = self.data.ptr.mocap_pos
        self._mocap_quat = self.data.ptr.mocap_quat
        # step() starts with mj_step2, which needs mj_step1's results for the current state.
        mujoco.mj_forward(self.model.ptr, self.data.ptr)

    #: Largest ω·dt allowed for the explicit per-substep magnet force: random driving
    #: held at 0.41 and diverged at 0.50. The same bound keeps the magnet's pull from
    #: pressing the lure into the soft floor contact faster than the floor pushes back
    #: (the sink under load is about 0.013 τ² times the lure's acceleration, τ the contact
    #: time constant, which scales with the timestep).
    MAX_MAGNET_OMEGA_DT = 0.4

    def _check_magnet_stiffness(self, m) -> None:
        """Refuse magnet/lure/timestep combinations the explicit magnet force cannot integrate stably.

        The force is applied from the state at the start of each substep, so it is
        integrated explicitly: the lure on the magnet's stiffest spring (vertical,
        ``4 F0 / h``) must oscillate slowly against the timestep.
        """
        if self._k == 0.0:
            return
        mass = float(m.body_mass[self._lure_id])
        stiffness = 4.0 * magnet.hold_down_force(*self._moments, self._rest_gap) / self._rest_gap
        omega_dt = math.sqrt(stiffness / mass) * float(m.opt.timestep)
        if omega_dt > self.MAX_MAGNET_OMEGA_DT:
            raise ValueError(
                f"the magnet is too stiff for the timestep: magnet_moment_robot={self._moments[0]}, "
                f"magnet_moment_lure={self._moments[1]}, magnet_gap={self._rest_gap:.4g} m and lure_mass={mass} kg "
                f"give a {stiffness:.3g} N/m spring, omega*dt = {omega_dt:.2f} > {self.MAX_MAGNET_OMEGA_DT} at "
                f"physics_rate={1.0 / m.opt.timestep:.0f} Hz; raise physics_rate (a multiple of 300), "
                f"widen the gap, weaken the magnets or make the lure heavier")

    def attach_firmware(self, firmware) -> None:
        """Let ``firmware`` (an object with ``next_tick``, ``tick(t) -> (left, right)`` m/s) drive the wheels.

        Without one, the wheel servos hold whatever :meth:`set_wheel_setpoints` last set.
        """
        self._firmware = firmware

    # -- stepping ------------------------------------------------------------------------------

    def step(self, nstep: int = 1) -> None:
        """Advance ``nstep`` substeps: firmware tick when due, magnet force, then MuJoCo's step.

        Keeps dm_control's convention that position- and velocity-dependent fields
        (``xpos``, contacts, ...) are up to date when it returns, so renders and
        sensors see the current state. The loop body is plain float arithmetic on
        locals: at ~10 µs per ``mj_step`` every attribute lookup shows.
        """
        m, d = self.model.ptr, self.data.ptr
        qpos, xf, ctrl, fw = self._qpos, self._xfrc, self._ctrl, self._firmware
        k = self._k
        rq, lq = self._rq, self._lq
        rox, roy, roz = self._robot_origin
        lox, loy, loz = self._lure_origin
        rsx, rsy, rsz = self._robot_magnet_local
        lsx, lsy, lsz = self._lure_magnet_local
        lax, lay = self._lure_arm
        rax, ray = self._robot_arm
        robot_turns = rsx != 0.0 or rsy != 0.0 or rax != 0.0 or ray != 0.0
        a = 6 * self._lure_id
        b = 6 * self._robot_id
        inv_r = 1.0 / self._wheel_radius
        cos, sin, sqrt = math.cos, math.sin, math.sqrt
        mj_step, force = mujoco.mj_step, self._force
        # dm_control's check_invalid_state, without a context manager per call (its cost shows at
        # this rate); only when a warning was raised does its own context manager decide and report.
        warnings = self._warnings
        before = warnings.copy()
        next_tick = fw.next_tick if fw is not None else math.inf
        for i in range(nstep):
            t = d.time
            if t >= next_tick - 1e-9:  # 100 Hz inside the 300 Hz loop
                left, right = fw.tick(t)
                next_tick = fw.next_tick
                ctrl[0] = left * inv_r
                ctrl[1] = right * inv_r
            if k != 0.0:
                q = qpos.tolist()
                if robot_turns:
                    c, s = cos(q[rq + 3]), sin(q[rq + 3])
                    rx = rox + q[rq] + c * rsx - s * rsy
                    ry = roy + q[rq + 1] + s * rsx + c * rsy
                    bx, by = c * rax - s * ray, s * rax + c * ray
                else:
                    rx = rox + q[rq]
                    ry = roy + q[rq + 1]
                    bx = by = 0.0
                c, s = cos(q[lq + 3]), sin(q[lq + 3])
                dx = lox + q[lq] + c * lsx - s * lsy - rx
                dy = loy + q[lq + 1] + s * lsx + c * lsy - ry
                dz = loz + q[lq + 2] + lsz - (roz + q[rq + 2] + rsz)
                # dipole_force_scalar, inlined (see magnet.py for the law)
                r2 = dx * dx + dy * dy + dz * dz
                if r2 > 1e-12:
                    inv = 1.0 / r2
                    cc = k * inv * inv / sqrt(r2)
                    qq = 5.0 * dz * dz * inv
                    lat = cc * (1.0 - qq)
                    fx, fy, fz = lat * dx, lat * dy, cc * dz * (3.0 - qq)
                else:
                    fx = fy = fz = 0.0
                force = (fx, fy, fz)
                xf[a] = fx
                xf[a + 1] = fy
                xf[a + 2] = fz
                xf[a + 5] = (c * lax - s * lay) * fy - (s * lax + c * lay) * fx
                # Newton's third law: the robot feels the opposite force at its magnet.
                xf[b] = -fx
                xf[b + 1] = -fy
                xf[b + 2] = -fz
                if robot_turns:
                    xf[b + 5] = by * fx - bx * fy
            if i == 0:
                mujoco.mj_step2(m, d)
            else:
                mj_step(m, d)
        mujoco.mj_step1(m, d)
        if (warnings > before).any():
            raised = warnings.copy()
            warnings[:] = before  # a view of MjData's counters: replay the step's change through dm_control
            with self.check_invalid_state():
                warnings[:] = raised
        self._force = force

    def magnet_force_at_state(self) -> np.ndarray:
        """The magnetic force on the lure (N) for the current state, from the vectorised law."""
        off = self.lure_magnet_position() - self.robot_magnet_position()
        return magnet.dipole_force(*self._moments, off)

    def observation(self) -> collections.OrderedDict:
        """robot_pose, lure_pose, lure_velocity, fish_pose, fish_velocity in one pass over the state."""
        q, v = self._qpos.tolist(), self._qvel.tolist()
        rq, lq, rv, lv = self._rq, self._lq, self._rv, self._lv
        ro, lo = self._robot_origin, self._lure_origin
        obs = collections.OrderedDict()
        obs["robot_pose"] = np.array([ro[0] + q[rq], ro[1] + q[rq + 1], _wrap(q[rq + 3])])
        obs["lure_pose"] = np.array([lo[0] + q[lq], lo[1] + q[lq + 1], _wrap(q[lq + 3])])
        obs["lure_velocity"] = np.array([v[lv], v[lv + 1]])
        obs["fish_pose"] = self.fish_pose()
        obs["fish_velocity"] = np.array(self._fish_velocity)
        return obs

    # -- robot ---------------------------------------------------------------------------------

    def robot_pose(self) -> np.ndarray:
        """(x, y, yaw) of the robot's axle midpoint (= LED midpoint), yaw in (-π, π]."""
        q, i, o = self._qpos.tolist(), self._rq, self._robot_origin
        return np.array([o[0] + q[i], o[1] + q[i + 1], _wrap(q[i + 3])])

    def robot_velocity(self) -> np.ndarray:
        """(vx, vy) of the robot, m/s."""
        return self._qvel[self._rv:self._rv + 2].copy()

    def robot_yaw_rate(self) -> float:
        return float(self.data.qvel[self._rv + 3])

    def wheel_speeds(self) -> np.ndarray:
        """Actual rim speeds (left, right) of the wheels, m/s: joint velocity times radius."""
        return self.data.qvel[self._wheel_dofs] * self._wheel_radius

    def wheel_setpoints(self) -> np.ndarray:
        """Rim speeds (left, right) the wheel servos are told to hold (the firmware's output), m/s."""
        return self.data.ctrl[:2] * self._wheel_radius

    def set_wheel_setpoints(self, left: float, right: float) -> None:
        """Drive the wheel servos directly (m/s), bypassing any firmware."""
        for v in (left, right):
            if not math.isfinite(v):
                raise ValueError(f"wheel set-points must be finite; got ({left!r}, {right!r})")
        self._ctrl[0] = left / self._wheel_radius
        self._ctrl[1] = right / self._wheel_radius

    def set_robot_pose(self, x: float, y: float, yaw: float) -> None:
        """Place the robot (at rest, wheels on the plate); call inside ``reset_context``."""
        o, i = self._robot_origin, self._rq
        self.data.qpos[i:i + 4] = [x - o[0], y - o[1], 0.0, yaw]
        self.data.qvel[self._rv:self._rv + 4] = 0.0

    # -- lure ----------------------------------------------------------------------------------

    def lure_pose(self) -> np.ndarray:
        """(x, y, yaw) of the lure's centre, yaw in (-π, π]."""
        q, i, o = self._qpos.tolist(), self._lq, self._lure_origin
        return np.array([o[0] + q[i], o[1] + q[i + 1], _wrap(q[i + 3])])

    def lure_velocity(self) -> np.ndarray:
        """(vx, vy) of the lure, m/s."""
        return self._qvel[self._lv:self._lv + 2].copy()

    def lure_planar_state(self) -> tuple[float, float, float, float, float]:
        """x, y, yaw (as :meth:`lure_pose`) and vx, vy (as :meth:`lure_velocity`) of the lure, as floats."""
        q, i, o, lv = self._qpos.tolist(), self._lq, self._lure_origin, self._lv
        v = self._qvel
        return o[0] + q[i], o[1] + q[i + 1], _wrap(q[i + 3]), float(v[lv]), float(v[lv + 1])

    def lure_height(self) -> float:
        """Height of the lure's centre above its resting height in the model (m; > 0 = lifted)."""
        return float(self._qpos[self._lq + 2])

    def lure_kinetic_energy(self) -> float:
        """Translational + yaw kinetic energy of the lure, J."""
        m = self.model.body_mass[self._lure_id]
        izz = self.model.body_inertia[self._lure_id, 2]
        v = self.data.qvel[self._lv:self._lv + 4]
        return float(0.5 * m * (v[0] ** 2 + v[1] ** 2 + v[2] ** 2) + 0.5 * izz * v[3] ** 2)

    def set_lure_pose(self, x: float, y: float, yaw: float, velocity=(0.0, 0.0)) -> None:
        """Place the lure on the floor (optionally moving); call inside ``reset_context``."""
        o, i = self._lure_origin, self._lq
        self.data.qpos[i:i + 4] = [x - o[0], y - o[1], 0.0, yaw]
        self.data.qvel[self._lv:self._lv + 4] = [velocity[0], velocity[1], 0.0, 0.0]

    def lure_centre_over_robot(self, yaw: float) -> tuple[float, float]:
        """Where the lure's centre must be, heading ``yaw``, for its magnet to sit straight over the robot's."""
        ls = self._lure_magnet_local
        c, s = math.cos(yaw), math.sin(yaw)
        mx, my, _ = self.robot_magnet_position()
        return float(mx - (c * ls[0] - s * ls[1])), float(my - (s * ls[0] + c * ls[1]))

    def lure_magnet_position(self) -> np.ndarray:
        x, y, yaw = self.lure_pose()
        ls = self._lure_magnet_local
        c, s = math.cos(yaw), math.sin(yaw)
        return np.array([x + c * ls[0] - s * ls[1], y + s * ls[0] + c * ls[1],
                         self._lure_origin[2] + self.data.qpos[self._lq + 2] + ls[2]])

    def robot_magnet_position(self) -> np.ndarray:
        x, y, yaw = self.robot_pose()
        rs = self._robot_magnet_local
        c, s = math.cos(yaw), math.sin(yaw)
        return np.array([x + c * rs[0] - s * rs[1], y + s * rs[0] + c * rs[1],
                         self._robot_origin[2] + self.data.qpos[self._rq + 2] + rs[2]])

    def _offset(self) -> tuple[float, float]:
        q, rq, lq = self._qpos.tolist(), self._rq, self._lq
        rs, ls = self._robot_magnet_local, self._lure_magnet_local
        c, s = math.cos(q[rq + 3]), math.sin(q[rq + 3])
        rx = self._robot_origin[0] + q[rq] + c * rs[0] - s * rs[1]
        ry = self._robot_origin[1] + q[rq + 1] + s * rs[0] + c * rs[1]
        c, s = math.cos(q[lq + 3]), math.sin(q[lq + 3])
        return (self._lure_origin[0] + q[lq] + c * ls[0] - s * ls[1] - rx,
                self._lure_origin[1] + q[lq + 1] + s * ls[0] + c * ls[1] - ry)

    def lure_robot_offset(self) -> np.ndarray:
        """Horizontal offset (m) of the lure's magnet from the robot's magnet (0 when centred over it)."""
        return np.array(self._offset())

    def lure_coupled(self) -> bool:
        """Whether the lure is held: its offset is inside :meth:`capture_radius`."""
        return math.hypot(*self._offset()) < self._capture_radius

    def capture_radius(self) -> float:
        """Offset (m) within which the magnet's pull beats the lure's floor friction.

        Inside it the magnet drags the lure back toward the robot; beyond it a
        lure at rest stays put (slipped off) until the robot comes back within it
        (re-capture). See :func:`lurebot_sim.physics.magnet.capture_radius`; 0
        with the magnet off (never coupled). Not the holding peak
        (:func:`lurebot_sim.physics.magnet.hold_peak_offset`), which lies closer in.
        """
        return self._capture_radius

    def magnet_force(self) -> np.ndarray:
        """The last magnetic force on the lure (N, world frame); the robot feels its opposite."""
        return np.array(self._force)

    # -- fish ----------------------------------------------------------------------------------

    def fish_pose(self) -> np.ndarray:
        """(x, y, yaw) of the virtual fish."""
        x, y, _ = self._mocap_pos[self._fish_mocap].tolist()
        w, _, _, z = self._mocap_quat[self._fish_mocap].tolist()
        return np.array([x, y, _wrap(2.0 * math.atan2(z, w))])

    def fish_velocity(self) -> np.ndarray:
        """(vx, vy) of the virtual fish as its model last reported, m/s (a mocap body has no own velocity)."""
        return np.array(self._fish_velocity)

    def set_fish_state(self, state: AgentState, kick_age: float | None = None, restart: bool = False) -> None:
        """Pose the mocap fish at ``state`` (position, heading); remember its velocity.

        ``kick_age``: seconds since the fish's last kick, which bends its drawn body
        (``lurebot_sim.physics.fish_body``; None: straight); ``restart`` at an episode's start.
        The body's tail segments are decoration: no dynamics sees them.
        """
        p = np.asarray(state.position, dtype=float)
        v = np.asarray(state.velocity, dtype=float)
        pl, vl = p.tolist(), v.tolist()
        if p.shape != (2,) or v.shape != (2,) or not (all(map(math.isfinite, pl + vl))
                                                    and math.isfinite(state.heading)):
            raise ValueError(f"fish state must have finite (2,) position and velocity and a finite heading; "
                             f"got position={state.position!r}, velocity={state.velocity!r}, heading={state.heading!r}")
        body = self._fish_body
        if restart:
            body.restart()
        kick_speed = state.peak_speed if state.peak_speed is not None else float(np.hypot(v[0], v[1]))
        heading = float(state.heading)
        bend = body.angles(kick_age, heading, kick_speed)
        body.pose(self._mocap_pos, self._mocap_quat, pl[0], pl[1], heading, bend)
        self._fish_velocity = (vl[0], vl[1])

    # -- model facts ---------------------------------------------------------------------------

    def tank_radius(self) -> float:
        return scene.tank_radius(self.model.ptr)

    def wheel_radius(self) -> float:
        return self._wheel_radius

    def wheel_base(self) -> float:
        return self._wheel_base

    def magnet_gap(self) -> float:
        """Vertical distance between the dipoles with the lure resting on the floor (m)."""
        return self._rest_gap

    def magnet_moments(self) -> tuple[float, float]:
        """(robot, lure) magnetic moments, A m²."""
        return self._moments

    def lure_net_weight(self) -> float:
        """Weight minus buoyancy (gravity compensation) of the lure, N (≥ 0 pushes it on the floor)."""
        m = self.model
        return float(m.body_mass[self._lure_id] * -m.opt.gravity[2] * (1.0 - m.body_gravcomp[self._lure_id]))

    def lure_friction(self) -> float:
        return float(self.model.geom_friction[self.model.name2id("lure_hull", "geom"), 0])
