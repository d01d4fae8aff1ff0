"""N twins stepped together: one ``mujoco.batch.Batch``, the magnet force and the firmware compiled over them.

Each simulation is one twin (:class:`lurebot_sim.physics.Physics`) whose state
was set up by the single-environment path (``lurebot_sim.load(...).reset()``)
and copied in as a row (``mj_getState``, ``mjSTATE_INTEGRATION``). A control
step is ``n_sub_steps`` calls of ``Batch.step``, each preceded, as in
:meth:`Physics.step`, by the firmware tick where one is due and by the dipole
force recomputed from ``qpos``, here for all simulations in one compiled call
(:mod:`lurebot_sim.batch.kernels`).

The arithmetic is the single path's, operation for operation (the kernels'
docstring says how that is kept), and MuJoCo's batch is bit-identical to a loop
over one ``MjData`` per simulation, so each twin's trajectory is the single
path's, bit for bit (``tests/batch``). ``hypot`` is Python's ``math.hypot`` per
element where the single path calls it: no compiled hypot matches its own
algorithm in every last bit.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from lurebot_sim.batch import kernels
from lurebot_sim.controllers.batch import BatchFirmware

_cos, _sin, _atan2, _hypot = math.cos, math.sin, math.atan2, math.hypot


def _map2(fn, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.fromiter(map(fn, x.tolist(), y.tolist()), float, x.size)


def substep_constants(physics) -> dict:
    """What :meth:`Physics.step` and the pose accessors read from the model, as :class:`Physics` computed it at load.

    Read from the twin itself (never recomputed) so that the two paths cannot disagree.
    """
    p = physics
    return {
        "k": p._k, "rq": p._rq, "rv": p._rv, "lq": p._lq, "lv": p._lv,
        "robot_origin": tuple(p._robot_origin), "lure_origin": tuple(p._lure_origin),
        "robot_magnet": tuple(p._robot_magnet_local), "lure_magnet": tuple(p._lure_magnet_local),
        "lure_arm": tuple(p._lure_arm), "robot_arm": tuple(p._robot_arm),
        "lure_body": p._lure_id, "robot_body": p._robot_id, "fish_mocap": p._fish_mocap, "fish_z": p._fish_z,
        "wheel_radius": p._wheel_radius, "wheel_dofs": tuple(p._wheel_dofs),
        "capture_radius": float(p.capture_radius() if hasattr(p, "capture_radius") else p.coupling_radius()),
    }


class BatchPhysics:
    """N twins of one model layout in a ``mujoco.batch.Batch``, with per-simulation magnet and geometry constants.

    Parameters
    ----------
    twins : one reset :class:`~lurebot_sim.physics.Physics` per simulation, a
        sequence or any iterable (then give ``n``): each twin is read (its state
        row, its constants) and may be dropped at once, so a large batch never
        holds N full twins. Twins that share a compiled model share it in the
        batch; twins compiled with different parameters run on their own models
        (``Batch.set_models``), which must have the same layout (the same scene
        with other numbers).
    nthread : threads of MuJoCo's batch pool (1: this core only; the results do
        not depend on it).
    model_keys : optional, one hashable per twin: twins with equal keys were
        compiled from the same parameters, and run on one model (the first's),
        so that a batch of one configuration holds one model, not N copies.
    n : the number of twins, when ``twins`` is an iterator.
    """

    def __init__(self, twins, nthread: int = 1, model_keys=None, n: int | None = None):
        if n is None:
            n = len(twins)
        if n < 1:
            raise ValueError("BatchPhysics needs at least one twin")
        if model_keys is not None and len(model_keys) != n:
            raise ValueError(f"model_keys: {len(model_keys)} keys for {n} twins")
        self.n = n
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        first_of: dict = {}
        models, consts, rows = [], [], None
        for i, t in enumerate(twins):
            if i >= n:
                raise ValueError(f"more than n={n} twins given")
            m = t.model.ptr
            if model_keys is not None:
                m = first_of.setdefault(model_keys[i], m)
            models.append(m)
            consts.append(substep_constants(t))
            if rows is None:
                rows = np.empty((n, mujoco.mj_stateSize(m, spec)))
            mujoco.mj_getState(t.model.ptr, t.data.ptr, rows[i], spec)
        if len(models) != n:
            raise ValueError(f"BatchPhysics: {len(models)} twins given for n={n}")
        first = models[0]
        self.batch = b = mjbatch.Batch(first, n, nthread=nthread)
        if any(m is not first for m in models):
            b.set_models(models)
        b.state[:] = rows
        self.timestep = float(first.opt.timestep)
        if any(float(m.opt.timestep) != self.timestep for m in models):
            raise ValueError(f"all twins of a batch need one physics rate; got timesteps "
                             f"{sorted({float(m.opt.timestep) for m in models})}")
        for key in ("rq", "rv", "lq", "lv", "lure_body", "robot_body", "fish_mocap", "wheel_dofs"):
            if len({c[key] for c in consts}) != 1:
                raise ValueError(f"all twins of a batch need one model layout; {key} differs")
        c0 = consts[0]
        self.rq, self.rv, self.lq, self.lv = c0["rq"], c0["rv"], c0["lq"], c0["lv"]
        self._a, self._b = 6 * c0["lure_body"], 6 * c0["robot_body"]
        self.fish_mocap = c0["fish_mocap"]
        self.wheel_dofs = list(c0["wheel_dofs"])

        def col(key, i=None):
            return np.array([c[key] if i is None else c[key][i] for c in consts], dtype=float)

        self.k = col("k")
        self.rox, self.roy, self.roz = (col("robot_origin", i) for i in range(3))
        self.lox, self.loy, self.loz = (col("lure_origin", i) for i in range(3))
        self.rsx, self.rsy, self.rsz = (col("robot_magnet", i) for i in range(3))
        self.lsx, self.lsy, self.lsz = (col("lure_magnet", i) for i in range(3))
        self.lax, self.lay = col("lure_arm", 0), col("lure_arm", 1)
        self.rax, self.ray = col("robot_arm", 0), col("robot_arm", 1)
        self.robot_turns = (self.rsx != 0.0) | (self.rsy != 0.0) | (self.rax != 0.0) | (self.ray != 0.0)
        self.magnet_on = self.k != 0.0
        self._m = kernels.as_rows([getattr(self, name) for name in kernels.MAGNET_ROWS], n)
        self._no_firmware = (np.zeros((kernels.FIRMWARE_STATE_ROWS, 0)), np.zeros(0, bool),
                             np.zeros((kernels.FIRMWARE_CONST_ROWS, 0)),
                             np.zeros((kernels.FIRMWARE_COUNT_ROWS, 0), np.int64))
        self.wheel_radius = col("wheel_radius")
        self.inv_r = 1.0 / self.wheel_radius
        self.capture_radius = col("capture_radius")
        self.fish_z = col("fish_z")

        self.qpos, self.qvel = b.bind("qpos"), b.bind("qvel")
        self.ctrl, self.time = b.bind("ctrl"), b.bind("time")
        self._ctrl_l, self._ctrl_r = self.ctrl[:, 0], self.ctrl[:, 1]
        self.xfrc = b.bind("xfrc_applied").reshape(n, -1)
        self.mocap_pos, self.mocap_quat = b.bind("mocap_pos"), b.bind("mocap_quat")
        self.active = np.ones(n, bool)
        #: Per simulation: the error that stopped it (MuJoCo raised), or None.
        self.errors: list[str | None] = [None] * n

    # -- stepping ------------------------------------------------------------------------------

    def warnings(self) -> np.ndarray:
        """(n, mjNWARN) warning counters (``mjWarningStat.number``)."""
        return self.batch.warning[:, :, 1].astype(np.int64)

    def step(self, nstep: int, firmware=None) -> None:
        """Advance the active simulations ``nstep`` substeps: firmware tick when due, magnet force, ``mj_step``.

        ``firmware`` is a :class:`~lurebot_sim.controllers.batch.BatchFirmware`
        (its tick compiled into the substep) or anything with its ``next_tick``
        and ``tick(time, due)`` (a link in front of it). A simulation in which
        MuJoCo raises is stopped where it was (``errors`` says why) and drops out
        of :attr:`active`.
        """
        act = self.active
        ids = None if act.all() else np.flatnonzero(act).astype(np.int32)
        if ids is not None and ids.size == 0:
            return
        t, step, inv_r, ctrl = self.time, self.batch.step, self.inv_r, self.ctrl
        q, xf, m, on, turns = self.qpos, self.xfrc, self._m, self.magnet_on, self.robot_turns
        rq, lq, a, b = self.rq, self.lq, self._a, self._b
        fw = firmware if type(firmware) is BatchFirmware else None
        fs, tripped, fc, counts = (fw.state, fw.tripped, fw.consts, fw.count_rows) if fw is not None \
            else self._no_firmware
        for _ in range(nstep):
            if firmware is not None and fw is None:
                due = t >= firmware.next_tick - kernels.TICK_SLACK
                if ids is not None:
                    due &= act
                if due.any():
                    left, right = firmware.tick(t, due)
                    ctrl[due, 0] = left[due] * inv_r[due]
                    ctrl[due, 1] = right[due] * inv_r[due]
            kernels.substep(t, act, fw is not None, fs, tripped, fc, counts, ctrl, inv_r, q, xf, m, on, turns,
                            rq, lq, a, b)
            try:
                step(ids)
            except mjbatch.SimulationError as exc:
                for i in exc.ids.tolist():
                    self.errors[i] = self.batch.error(int(i)) or str(exc)
                    act[i] = False
                ids = np.flatnonzero(act).astype(np.int32)
                if ids.size == 0:
                    return

    @property
    def force(self) -> np.ndarray:
        """(n, 3) the last magnetic force on each lure (N, world frame; as ``Physics.magnet_force``)."""
        a = self._a
        return np.where(self.magnet_on[:, None], self.xfrc[:, a:a + 3], 0.0)

    # -- the state, as the single path's accessors give it --------------------------------------

    def observe(self) -> dict[str, np.ndarray]:
        """The state as the single path's accessors give it, for every simulation, in one compiled pass (fresh arrays):

        ``lure``, ``robot``, ``fish`` (n, 3) x, y, yaw wrapped (``Physics.lure_pose``,
        ``robot_pose``, ``fish_pose``; the robot's x, y its axle midpoint, the fish's
        from its mocap body), ``lure_velocity`` (n, 2), ``offset`` (n, 2) the
        horizontal offset of the lure's magnet from the robot's (``Physics._offset``)
        and ``lure_height`` (n,).
        """
        n = self.n
        out = {"lure": np.empty((n, 3)), "robot": np.empty((n, 3)), "fish": np.empty((n, 3)),
               "lure_velocity": np.empty((n, 2)), "offset": np.empty((n, 2)), "lure_height": np.empty(n)}
        kernels.observe(self.qpos, self.qvel, self.mocap_pos, self.mocap_quat, self._m, self.rq, self.lq, self.lv,
                        self.fish_mocap, out["lure"], out["robot"], out["fish"], out["lure_velocity"],
                        out["offset"], out["lure_height"])
        return out

    def robot_pose(self) -> np.ndarray:
        """(n, 3): x, y of the axle midpoint, yaw wrapped (as ``Physics.robot_pose``)."""
        return self.observe()["robot"]

    def lure_pose(self) -> np.ndarray:
        return self.observe()["lure"]

    def lure_velocity(self) -> np.ndarray:
        return self.qvel[:, self.lv:self.lv + 2].copy()

    def lure_height(self) -> np.ndarray:
        return self.qpos[:, self.lq + 2].copy()

    def wheel_speeds(self) -> np.ndarray:
        return self.qvel[:, self.wheel_dofs] * self.wheel_radius[:, None]

    def fish_pose(self) -> np.ndarray:
        """(n, 3) from the fish's mocap body (as ``Physics.fish_pose``)."""
        return self.observe()["fish"]

    def lure_robot_offset(self) -> np.ndarray:
        """(n, 2) horizontal offset of the lure's magnet from the robot's (as ``Physics._offset``)."""
        return self.observe()["offset"]

    def coupled(self, offset: np.ndarray | None = None) -> np.ndarray:
        """(n,) bool: the lure's offset is inside the capture radius (as ``Physics.lure_coupled``)."""
        off = self.lure_robot_offset() if offset is None else offset
        return _map2(_hypot, off[:, 0], off[:, 1]) < self.capture_radius

    def set_fish(self, i: int, x: float, y: float, heading: float) -> None:
        """Pose simulation ``i``'s fish head (the tail segments, decoration only, are left as they are)."""
        k = self.fish_mocap
        self.mocap_pos[i, k] = (x, y, self.fish_z[i])
        h = 0.5 * heading
        self.mocap_quat[i, k] = (_cos(h), 0.0, 0.0, _sin(h))

    def pose_fishes(self, x, y, vx, vy, phi, qw, qz) -> tuple[np.ndarray, bool]:
        """:meth:`set_fish` for every active simulation whose fish state (position, velocity, heading) is finite,
        the heading given as its half-angle quaternion's w = cos(heading / 2), z = sin(heading / 2); returns
        which were posed and whether every active one was."""
        ok = np.empty(self.n, bool)
        every = kernels.pose_fishes(self.active, x, y, vx, vy, phi, qw, qz, self.fish_z, self.mocap_pos,
                                    self.mocap_quat, self.fish_mocap, ok)
        return ok, every

    def get_data(self, i: int):
        """Simulation ``i`` as an ``MjData`` (for rendering or any ``mj_`` function)."""
        return self.batch.get_data(i)
