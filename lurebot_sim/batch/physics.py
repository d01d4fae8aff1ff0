"""N twins stepped together: one ``mujoco.batch.Batch``, the magnet force and the firmware vectorised over them.

Each simulation is one twin (:class:`lurebot_sim.physics.Physics`) whose state
was set up by the single-environment path (``lurebot_sim.load(...).reset()``)
and copied in as a row (``mj_getState``, ``mjSTATE_INTEGRATION``). A control
step is ``n_sub_steps`` calls of ``Batch.step``, each preceded, as in
:meth:`Physics.step`, by the firmware tick where one is due and by the dipole
force recomputed from ``qpos``, here for all simulations at once in numpy.

The arithmetic is the single path's, operation for operation: sums and products
are evaluated in the same order (IEEE-754 gives the same bits element-wise as
for Python floats), and the transcendental functions (``cos``, ``sin``,
``atan2``, ``hypot``) go through Python's ``math`` per element, because
numpy's SIMD versions differ from the C library in the last bit. MuJoCo's batch
is bit-identical to a loop over one ``MjData`` per simulation, so each twin's
trajectory is the single path's, bit for bit (``tests/batch``).
"""

from __future__ import annotations

import functools
import math

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from lurebot_sim.controllers.batch import _columns

#: The firmware is due when the time reaches its next tick less this slack (as in Physics.step).
_TICK_SLACK = 1e-9

_cos, _sin, _atan2, _hypot = math.cos, math.sin, math.atan2, math.hypot


def _map(fn, x: np.ndarray) -> np.ndarray:
    return np.fromiter(map(fn, x.tolist()), float, x.size)


def _map2(fn, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.fromiter(map(fn, x.tolist(), y.tolist()), float, x.size)


@functools.lru_cache(maxsize=None)
def _trig():
    """Element-wise cos and sin equal to the C library's: numpy's where they agree on a check, else ``math`` per element.

    numpy's float64 ``cos``/``sin`` call the C library on most builds and a SIMD
    version on some; 20000 arguments over the yaw range decide which this one has.
    """
    x = np.random.default_rng(0).uniform(-4.0 * math.pi, 4.0 * math.pi, 20000)
    xs = x.tolist()
    same = np.array_equal(np.cos(x), np.array([_cos(v) for v in xs])) and \
        np.array_equal(np.sin(x), np.array([_sin(v) for v in xs]))
    if same:
        return np.cos, np.sin
    return (lambda a: _map(_cos, a)), (lambda a: _map(_sin, a))


def wrap(a: np.ndarray) -> np.ndarray:
    """``atan2(sin a, cos a)`` per element with the C library (the single path's ``_wrap``)."""
    cos, sin = _trig()
    return np.fromiter(map(_atan2, sin(a).tolist(), cos(a).tolist()), float, a.size)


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
        self._any_on, self._all_on = bool(self.magnet_on.any()), bool(self.magnet_on.all())
        self._any_turns = bool(self.robot_turns.any())
        self._cos, self._sin = _trig()
        self._ufunc_trig = isinstance(self._cos, np.ufunc)
        self.wheel_radius = col("wheel_radius")
        self.inv_r = 1.0 / self.wheel_radius
        self.capture_radius = col("capture_radius")
        self.fish_z = col("fish_z")

        self.qpos, self.qvel = b.bind("qpos"), b.bind("qvel")
        self.ctrl, self.time = b.bind("ctrl"), b.bind("time")
        self._ctrl_l, self._ctrl_r = self.ctrl[:, 0], self.ctrl[:, 1]
        self.xfrc = b.bind("xfrc_applied").reshape(n, -1)
        self.mocap_pos, self.mocap_quat = b.bind("mocap_pos"), b.bind("mocap_quat")
        self._views = None
        self.active = np.ones(n, bool)
        #: Per simulation: the error that stopped it (MuJoCo raised), or None.
        self.errors: list[str | None] = [None] * n

    # -- stepping ------------------------------------------------------------------------------

    def warnings(self) -> np.ndarray:
        """(n, mjNWARN) warning counters (``mjWarningStat.number``)."""
        return self.batch.warning[:, :, 1].astype(np.int64)

    def step(self, nstep: int, firmware=None) -> None:
        """Advance the active simulations ``nstep`` substeps: firmware tick when due, magnet force, ``mj_step``.

        A simulation in which MuJoCo raises is stopped where it was (``errors``
        says why) and drops out of :attr:`active`.
        """
        act = self.active
        ids = None if act.all() else np.flatnonzero(act).astype(np.int32)
        if ids is not None and ids.size == 0:
            return
        magnet = self._magnet_fixed if self._all_on and not self._any_turns else self._magnet
        ctrl_l, ctrl_r, inv_r = self._ctrl_l, self._ctrl_r, self.inv_r
        t, step = self.time, self.batch.step
        for _ in range(nstep):
            if firmware is not None:
                due = t >= firmware.next_tick - _TICK_SLACK
                if ids is not None:
                    due &= act
                if due.all():
                    left, right = firmware.tick(t, due)
                    np.multiply(left, inv_r, out=ctrl_l)
                    np.multiply(right, inv_r, out=ctrl_r)
                elif due.any():
                    left, right = firmware.tick(t, due)
                    self.ctrl[due, 0] = left[due] * inv_r[due]
                    self.ctrl[due, 1] = right[due] * inv_r[due]
            if self._any_on:
                magnet()
            try:
                step(ids)
            except mjbatch.SimulationError as exc:
                for i in exc.ids.tolist():
                    self.errors[i] = self.batch.error(int(i)) or str(exc)
                    act[i] = False
                ids = np.flatnonzero(act).astype(np.int32)
                if ids.size == 0:
                    return

    def _magnet(self) -> None:
        """The dipole force of Physics.step for every simulation, same operations in the same order."""
        if not self._any_on:
            return
        if self._all_on and not self._any_turns:
            self._magnet_fixed()
            return
        q = self.qpos
        rq, lq = self.rq, self.lq
        cos, sin = self._cos, self._sin
        rx = self.rox + q[:, rq]
        ry = self.roy + q[:, rq + 1]
        if self._any_turns:
            turns = self.robot_turns
            c, s = cos(q[:, rq + 3]), sin(q[:, rq + 3])
            rx = np.where(turns, self.rox + q[:, rq] + c * self.rsx - s * self.rsy, rx)
            ry = np.where(turns, self.roy + q[:, rq + 1] + s * self.rsx + c * self.rsy, ry)
            bx, by = c * self.rax - s * self.ray, s * self.rax + c * self.ray
        c, s = cos(q[:, lq + 3]), sin(q[:, lq + 3])
        dx = self.lox + q[:, lq] + c * self.lsx - s * self.lsy - rx
        dy = self.loy + q[:, lq + 1] + s * self.lsx + c * self.lsy - ry
        dz = self.loz + q[:, lq + 2] + self.lsz - (self.roz + q[:, rq + 2] + self.rsz)
        r2 = dx * dx + dy * dy + dz * dz
        near = r2 > 1e-12
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            inv = 1.0 / r2
            cc = self.k * inv * inv / np.sqrt(r2)
            qq = 5.0 * dz * dz * inv
            lat = cc * (1.0 - qq)
            fx = np.where(near, lat * dx, 0.0)
            fy = np.where(near, lat * dy, 0.0)
            fz = np.where(near, cc * dz * (3.0 - qq), 0.0)
        tz = (c * self.lax - s * self.lay) * fy - (s * self.lax + c * self.lay) * fx
        xf, a, b = self.xfrc, self._a, self._b
        on = self.magnet_on
        xf[on, a], xf[on, a + 1], xf[on, a + 2], xf[on, a + 5] = fx[on], fy[on], fz[on], tz[on]
        xf[on, b], xf[on, b + 1], xf[on, b + 2] = -fx[on], -fy[on], -fz[on]
        if self._any_turns:
            t = turns & on
            xf[t, b + 5] = (by * fx - bx * fy)[t]

    def _magnet_fixed(self) -> None:
        """:meth:`_magnet` when every magnet is on and no robot's magnet sits off its turning axis.

        The same operations in the same order (``a - b`` as ``a + (-b)``, which
        IEEE-754 makes the same number), with x, y and z as the rows of (3, n)
        views of the state and force rows bound once and preallocated buffers:
        a substep's fixed cost is about 35 numpy calls, whatever N.
        """
        v = self._views
        if v is None:
            v = self._views = self._bind_views()
        (ql3, qr3, qlt, fa3, fa_t, fb3, cs, sc, lsx2, lsy2, lax2, lay2, lo3, ro3,
         d3, t3, u2, r3, w2, x2, r2, inv, cc, qq, e1, e2) = v
        add, sub, mul = np.add, np.subtract, np.multiply
        if self._ufunc_trig:
            self._cos(qlt, out=cs[0])
            self._sin(qlt, out=cs[1])
        else:
            cs[0], cs[1] = self._cos(qlt), self._sin(qlt)
        np.negative(cs[1], out=sc[0])
        np.copyto(sc[1], cs[0])
        # dx = lox + q[lq] + c lsx - s lsy - (rox + q[rq]); dy = loy + q[lq+1] + s lsx + c lsy - (roy + q[rq+1]);
        # dz = loz + q[lq+2] + lsz - (roz + q[rq+2] + rsz)
        add(lo3, ql3, out=d3)
        mul(cs, lsx2, out=t3[:2])        # t3[2] holds lsz
        add(d3, t3, out=d3)
        mul(sc, lsy2, out=u2)
        add(d3[:2], u2, out=d3[:2])
        add(ro3, qr3, out=r3)
        add(r3[2], self.rsz, out=r3[2])
        sub(d3, r3, out=d3)
        dx, dy, dz = d3
        # r2 = dx dx + dy dy + dz dz
        mul(d3, d3, out=r3)
        add(r3[0], r3[1], out=r2)
        add(r2, r3[2], out=r2)
        if not r2.min() > 1e-12:  # coincident dipoles (a corrupted state): the general path's zero force
            self._all_on = False
            try:
                self._magnet()
            finally:
                self._all_on = True
            return
        np.divide(1.0, r2, out=inv)
        # cc = k inv inv / sqrt(r2); qq = 5 dz dz inv; lat = cc (1 - qq)
        mul(self.k, inv, out=cc)
        mul(cc, inv, out=cc)
        np.divide(cc, np.sqrt(r2, out=e1), out=cc)
        mul(5.0, dz, out=qq)
        mul(qq, dz, out=qq)
        mul(qq, inv, out=qq)
        lat = mul(cc, sub(1.0, qq, out=e1), out=e1)
        mul(lat, d3[:2], out=fa3[:2])      # fx, fy
        mul(cc, dz, out=e2)
        mul(e2, sub(3.0, qq, out=e1), out=fa3[2])   # fz = cc dz (3 - qq)
        # tz = (c lax - s lay) fy - (s lax + c lay) fx
        mul(cs, lax2, out=w2)             # c lax, s lax
        mul(cs, lay2, out=x2)             # c lay, s lay
        sub(w2[0], x2[1], out=e1)
        add(w2[1], x2[0], out=e2)
        mul(e1, fa3[1], out=e1)
        mul(e2, fa3[0], out=e2)
        sub(e1, e2, out=fa_t)
        np.negative(fa3, out=fb3)

    def _bind_views(self):
        q, xf, a, b, rq, lq, n = self.qpos, self.xfrc, self._a, self._b, self.rq, self.lq, self.n

        def rows(*cols):
            return np.array(cols, dtype=float).reshape(len(cols), n)

        t3 = np.empty((3, n))
        t3[2] = self.lsz
        return (q[:, lq:lq + 3].T, q[:, rq:rq + 3].T, q[:, lq + 3], xf[:, a:a + 3].T, xf[:, a + 5], xf[:, b:b + 3].T,
                np.empty((2, n)), np.empty((2, n)), rows(self.lsx, self.lsx), rows(self.lsy, self.lsy),
                rows(self.lax, self.lax), rows(self.lay, self.lay), rows(self.lox, self.loy, self.loz),
                rows(self.rox, self.roy, self.roz), np.empty((3, n)), t3, np.empty((2, n)), np.empty((3, n)),
                np.empty((2, n)), np.empty((2, n)), *(np.empty(n) for _ in range(6)))

    @property
    def force(self) -> np.ndarray:
        """(n, 3) the last magnetic force on each lure (N, world frame; as ``Physics.magnet_force``)."""
        a = self._a
        return np.where(self.magnet_on[:, None], self.xfrc[:, a:a + 3], 0.0)

    # -- the state, as the single path's accessors give it --------------------------------------

    def robot_pose(self) -> np.ndarray:
        """(n, 3): x, y of the axle midpoint, yaw wrapped (as ``Physics.robot_pose``)."""
        q, i = self.qpos, self.rq
        return _columns([self.rox + q[:, i], self.roy + q[:, i + 1], wrap(q[:, i + 3])], 1)

    def lure_pose(self) -> np.ndarray:
        q, i = self.qpos, self.lq
        return _columns([self.lox + q[:, i], self.loy + q[:, i + 1], wrap(q[:, i + 3])], 1)

    def lure_velocity(self) -> np.ndarray:
        return self.qvel[:, self.lv:self.lv + 2].copy()

    def lure_height(self) -> np.ndarray:
        return self.qpos[:, self.lq + 2].copy()

    def wheel_speeds(self) -> np.ndarray:
        return self.qvel[:, self.wheel_dofs] * self.wheel_radius[:, None]

    def fish_pose(self) -> np.ndarray:
        """(n, 3) from the fish's mocap body (as ``Physics.fish_pose``)."""
        k = self.fish_mocap
        p, qt = self.mocap_pos[:, k], self.mocap_quat[:, k]
        yaw = np.fromiter((_atan2(_sin(v), _cos(v)) for v in
                           (2.0 * _atan2(z, w) for z, w in zip(qt[:, 3].tolist(), qt[:, 0].tolist()))),
                          float, self.n)
        return _columns([p[:, 0].copy(), p[:, 1].copy(), yaw], 1)

    def lure_robot_offset(self) -> np.ndarray:
        """(n, 2) horizontal offset of the lure's magnet from the robot's (as ``Physics._offset``)."""
        q, rq, lq = self.qpos, self.rq, self.lq
        cos, sin = self._cos, self._sin
        c, s = cos(q[:, rq + 3]), sin(q[:, rq + 3])
        rx = self.rox + q[:, rq] + c * self.rsx - s * self.rsy
        ry = self.roy + q[:, rq + 1] + s * self.rsx + c * self.rsy
        c, s = cos(q[:, lq + 3]), sin(q[:, lq + 3])
        return _columns([self.lox + q[:, lq] + c * self.lsx - s * self.lsy - rx,
                         self.loy + q[:, lq + 1] + s * self.lsx + c * self.lsy - ry], 1)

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

    def set_fishes(self, rows: np.ndarray, x: np.ndarray, y: np.ndarray, qw: np.ndarray, qz: np.ndarray) -> None:
        """:meth:`set_fish` for the simulations where ``rows`` (bool (n,)) holds, the heading as its
        half-angle quaternion's w = cos(heading / 2), z = sin(heading / 2)."""
        k = self.fish_mocap
        self.mocap_pos[rows, k, 0] = x[rows]
        self.mocap_pos[rows, k, 1] = y[rows]
        self.mocap_pos[rows, k, 2] = self.fish_z[rows]
        self.mocap_quat[rows, k] = 0.0
        self.mocap_quat[rows, k, 0] = qw[rows]
        self.mocap_quat[rows, k, 3] = qz[rows]

    def get_data(self, i: int):
        """Simulation ``i`` as an ``MjData`` (for rendering or any ``mj_`` function)."""
        return self.batch.get_data(i)
