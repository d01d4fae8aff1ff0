"""The plant's law, compiled: a control step's substeps and the state reads, for any number of twins and agents.

A control step of the twin is ``n_sub_steps`` physics substeps; before each one,
for every LureBot-lure pair, the firmware ticks where a tick is due (handing over
the commands its link has delivered, :mod:`lurebot_sim.physics.link`) and sets
the wheel servos, and the dipole force (:func:`lurebot_sim.physics.magnet.dipole_law`)
is recomputed from the state and applied to the lure and, opposite, to the robot
(dm_control holds ``xfrc_applied`` constant over a step, but the magnet's pull
changes with the lure's offset every substep). :func:`_step` does all of it, and
calls MuJoCo's own ``mj_step`` on each simulation's ``mjData``, in one compiled
loop: the single twin (:class:`lurebot_sim.physics.Physics`) and a batch of twins
(:class:`Sims` of many) run this one function.

A :class:`Layout` holds what the law reads from a compiled model (addresses of
every pair's joints and bodies, magnet geometry and moments, wheel radius), read
by name once; a :class:`Sims` holds the addresses of the simulations' data and
the layout of every pair of every simulation, in one row per pair.

MuJoCo is called through its C functions (``mj_step``, ``mj_step1``,
``mj_step2``); the first substep of a control step is ``mj_step2`` and the state
is left after ``mj_step1``, so that position-dependent fields are current between
control steps (renders, sensors), as dm_control's ``Physics.step`` leaves them.
The simulation time advances by MuJoCo's own ``time += timestep`` and the law
repeats that addition, so each simulation's clock is its ``mjData.time`` bit for
bit. An engine error inside ``mj_step`` (MuJoCo raises them for an exhausted
stack, which this model never approaches) would end the process; warnings are
counted in ``mjData.warning`` as always.
"""

from __future__ import annotations

import ctypes
import glob
import math
import os
from dataclasses import dataclass
from typing import Sequence

import mujoco
import numpy as np
from numba import carray, njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from lurebot_sim.physics import firmware as fw
from lurebot_sim.physics import magnet
from lurebot_sim.physics.link import QUEUE
from lurebot_sim.physics.scene import agent_name, model_counts

# -- MuJoCo's C functions and raw memory, from compiled code ------------------------------------------------


def _library() -> ctypes.CDLL:
    here = os.path.dirname(mujoco.__file__)
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll"):
        found = sorted(glob.glob(os.path.join(here, pattern)))
        if found:
            return ctypes.CDLL(found[0])
    raise ImportError(f"cannot find MuJoCo's shared library beside {mujoco.__file__}")


_LIB = _library()


#: The addresses of ``mj_step``, ``mj_step1`` and ``mj_step2`` (``void f(const mjModel*, mjData*)``). They are
#: passed to the compiled law as arguments, so that its machine code holds no address of this process and can be
#: cached on disk.
MJ_STEP = np.array([ctypes.cast(getattr(_LIB, name), ctypes.c_void_p).value
                    for name in ("mj_step", "mj_step1", "mj_step2")], np.uint64)
_STEP, _STEP1, _STEP2 = 0, 1, 2


@intrinsic
def _pointer(typingctx, address):
    """The ``void*`` at an integer address."""
    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)
    return types.voidptr(address), codegen


@intrinsic
def _call(typingctx, function, model, data):
    """Call the C function at address ``function`` with the ``mjModel*`` and ``mjData*`` at ``model``, ``data``."""
    from llvmlite import ir

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [cgutils.voidptr_t, cgutils.voidptr_t])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(fn, [builder.inttoptr(args[1], cgutils.voidptr_t), builder.inttoptr(args[2], cgutils.voidptr_t)])
        return context.get_dummy_value()
    return types.void(function, model, data), codegen


@njit(inline="always")
def _doubles(address, n):
    return carray(_pointer(address), (n,), np.float64)


# -- what the law reads from a model ------------------------------------------------------------------------

#: Rows of the magnet's per-pair constants: the robot's and the lure's frame origins (ro, lo), magnet sites in
#: their bodies (rs, ls), lever arms from each body's centre of mass to its magnet (ra, la), the dipole factor k.
MAGNET_ROWS = ("rox", "roy", "roz", "rsx", "rsy", "rsz", "rax", "ray",
               "lox", "loy", "loz", "lsx", "lsy", "lsz", "lax", "lay", "k")
ROX, ROY, ROZ, RSX, RSY, RSZ, RAX, RAY, LOX, LOY, LOZ, LSX, LSY, LSZ, LAX, LAY, K = range(len(MAGNET_ROWS))
#: Columns of the per-pair address table: qpos and qvel of the robot's x joint and of the lure's (x, y, z, yaw
#: follow in order), xfrc_applied rows (6 x body id) of the lure and the robot, the two wheel actuators,
#: the two wheel dofs.
RQ, RV, LQ, LV, XA, XB, CL, CR, WL, WR = range(10)
PAIR_COLUMNS = 10


@dataclass
class Layout:
    """The indices and constants of one compiled model that the law needs, per pair (M) and per fish (N)."""

    pairs: int
    fish: int
    nq: int
    nv: int
    nbody: int
    nu: int
    nmocap: int
    timestep: float
    index: np.ndarray          # (M, PAIR_COLUMNS) int64
    magnet: np.ndarray         # (len(MAGNET_ROWS), M)
    robot_turns: np.ndarray    # (M,) bool: the robot's magnet or lever arm is off its axis (its yaw matters)
    wheel_radius: float
    wheel_base: float
    moments: tuple[float, float]
    k: float
    rest_gap: float
    fish_mocap: np.ndarray     # (N,) int64
    fish_z: np.ndarray         # (N,)
    lure_body: np.ndarray      # (M,) int64
    robot_body: np.ndarray     # (M,) int64

    @classmethod
    def of(cls, m: mujoco.MjModel) -> "Layout":
        pairs, fish = model_counts(m)
        body, joint, site = mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_SITE

        def nid(kind, name):
            return mujoco.mj_name2id(m, kind, name)

        numeric = mujoco.mjtObj.mjOBJ_NUMERIC
        moments = tuple(float(m.numeric_data[m.numeric_adr[nid(numeric, n)]])
                        for n in ("magnet_moment_robot", "magnet_moment_lure"))
        k = magnet.coupling_constant(*moments)
        index = np.zeros((pairs, PAIR_COLUMNS), np.int64)
        rows = np.zeros((len(MAGNET_ROWS), pairs))
        turns = np.zeros(pairs, bool)
        lure_body, robot_body = np.zeros(pairs, np.int64), np.zeros(pairs, np.int64)
        gaps = []
        for i in range(pairs):
            rb_id, lb_id = nid(body, agent_name("lurebot", i)), nid(body, agent_name("lure", i))
            rx_id, lx_id = nid(joint, agent_name("robot_x", i)), nid(joint, agent_name("lure_x", i))
            wheels = [int(m.jnt_dofadr[nid(joint, agent_name(n, i))]) for n in ("left_wheel", "right_wheel")]
            index[i] = (m.jnt_qposadr[rx_id], m.jnt_dofadr[rx_id], m.jnt_qposadr[lx_id], m.jnt_dofadr[lx_id],
                        6 * lb_id, 6 * rb_id, 2 * i, 2 * i + 1, wheels[0], wheels[1])
            lure_body[i], robot_body[i] = lb_id, rb_id
            # Rest geometry of the two magnets, as floats: body origin + site offset in the body frame.
            rb, lb = m.body_pos[rb_id].tolist(), m.body_pos[lb_id].tolist()
            rs = m.site_pos[nid(site, agent_name("robot_magnet", i))].tolist()
            ls = m.site_pos[nid(site, agent_name("lure_magnet", i))].tolist()
            lc, rc = m.body_ipos[lb_id].tolist(), m.body_ipos[rb_id].tolist()
            # Lever arms from each body's centre of mass to its magnet (xfrc_applied acts at the COM).
            la, ra = (ls[0] - lc[0], ls[1] - lc[1]), (rs[0] - rc[0], rs[1] - rc[1])
            rows[:, i] = (*rb, *rs, *ra, *lb, *ls, *la, k)
            turns[i] = rs[0] != 0.0 or rs[1] != 0.0 or ra[0] != 0.0 or ra[1] != 0.0
            gaps.append((lb[2] + ls[2]) - (rb[2] + rs[2]))
        if not all(g > 0 for g in gaps):
            raise ValueError(f"the lure's magnet must sit above the robot's; the model's gaps are {gaps} m")
        wheel_radius = float(m.geom_size[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "left_wheel0"), 0])
        wheel_base = float(m.body_pos[nid(body, "left_wheel0"), 1] - m.body_pos[nid(body, "right_wheel0"), 1])
        if not (wheel_radius > 0 and wheel_base > 0):
            raise ValueError(f"wheel radius and wheel base must be > 0; the model has "
                             f"{wheel_radius} m and {wheel_base} m")
        fish_ids = [nid(body, agent_name("fish", j)) for j in range(fish)]
        return cls(pairs=pairs, fish=fish, nq=m.nq, nv=m.nv, nbody=m.nbody, nu=m.nu, nmocap=m.nmocap,
                   timestep=float(m.opt.timestep), index=index, magnet=rows, robot_turns=turns,
                   wheel_radius=wheel_radius, wheel_base=wheel_base, moments=moments, k=k, rest_gap=gaps[0],
                   fish_mocap=np.array([int(m.body_mocapid[b]) for b in fish_ids], np.int64),
                   fish_z=np.array([float(m.body_pos[b, 2]) for b in fish_ids]),
                   lure_body=lure_body, robot_body=robot_body)


# -- the law ------------------------------------------------------------------------------------------------

@njit(cache=True, nogil=True, inline="always")
def _robot_magnet(i, q, m, rq):
    """x, y of pair ``i``'s robot magnet (its site turned with the robot), and cos, sin of the robot's yaw."""
    c, s = math.cos(q[rq + 3]), math.sin(q[rq + 3])
    return (m[ROX, i] + q[rq] + c * m[RSX, i] - s * m[RSY, i],
            m[ROY, i] + q[rq + 1] + s * m[RSX, i] + c * m[RSY, i], c, s)


@njit(cache=True, nogil=True, inline="always")
def _lure_magnet(i, q, m, lq):
    """x, y of pair ``i``'s lure magnet, and cos, sin of the lure's yaw."""
    c, s = math.cos(q[lq + 3]), math.sin(q[lq + 3])
    return (m[LOX, i] + q[lq] + c * m[LSX, i] - s * m[LSY, i],
            m[LOY, i] + q[lq + 1] + s * m[LSX, i] + c * m[LSY, i], c, s)


@njit(cache=True, nogil=True)
def _magnet(i, q, xf, m, turns, rq, lq, a, b):
    """The dipole force on pair ``i``'s lure and, opposite, on its robot, with their torques, into ``xf``."""
    if turns:
        rx, ry, cr, sr = _robot_magnet(i, q, m, rq)
        bx = cr * m[RAX, i] - sr * m[RAY, i]
        by = sr * m[RAX, i] + cr * m[RAY, i]
    else:
        rx = m[ROX, i] + q[rq]
        ry = m[ROY, i] + q[rq + 1]
        bx = 0.0
        by = 0.0
    lx, ly, cl, sl = _lure_magnet(i, q, m, lq)
    dz = m[LOZ, i] + q[lq + 2] + m[LSZ, i] - (m[ROZ, i] + q[rq + 2] + m[RSZ, i])
    fx, fy, fz = magnet.dipole_law(m[K, i], lx - rx, ly - ry, dz)
    lax, lay = m[LAX, i], m[LAY, i]
    xf[a] = fx
    xf[a + 1] = fy
    xf[a + 2] = fz
    xf[a + 5] = (cl * lax - sl * lay) * fy - (sl * lax + cl * lay) * fx
    # Newton's third law: the robot feels the opposite force at its magnet.
    xf[b] = -fx
    xf[b + 1] = -fy
    xf[b + 2] = -fz
    if turns:
        xf[b + 5] = by * fx - bx * fy


@njit(cache=True, nogil=True)
def _step(nsub, mj, model, data, qpos, xfrc, ctrl, nq, nx, nu, time, dt, active, sim, pair, mag, turns, inv_r,
          with_firmware, s, tripped, c, counts, delayed, arrival, values, ends):
    """``nsub`` substeps of every active simulation: per pair the firmware tick where due (after its link's
    arrived commands) and the magnet; then ``mj_step`` (the first substep: ``mj_step2``); ``mj_step1`` at the end."""
    n_sim = model.shape[0]
    for k in range(nsub):
        for r in range(sim.shape[0]):
            j = sim[r]
            if not active[j]:
                continue
            q = _doubles(qpos[j], nq)
            if with_firmware:
                t = time[j]
                if t >= s[fw.NEXT_TICK, r] - fw.TICK_SLACK:
                    if delayed[r]:
                        while ends[r, 0] < ends[r, 1] and arrival[r, ends[r, 0] % QUEUE] <= t + fw.TICK_SLACK:
                            slot = ends[r, 0] % QUEUE
                            fw.command_one(r, values[r, slot, 0], values[r, slot, 1], arrival[r, slot], s, tripped,
                                           c, counts)
                            ends[r, 0] += 1
                    fw.tick_one(r, t, s, tripped, c, counts)
                    u = _doubles(ctrl[j], nu)
                    u[pair[r, CL]] = s[fw.LEFT, r] * inv_r[r]
                    u[pair[r, CR]] = s[fw.RIGHT, r] * inv_r[r]
            if mag[K, r] != 0.0:
                _magnet(r, q, _doubles(xfrc[j], nx), mag, turns[r], pair[r, RQ], pair[r, LQ], pair[r, XA],
                        pair[r, XB])
        for j in range(n_sim):
            if active[j]:
                _call(mj[_STEP2] if k == 0 else mj[_STEP], model[j], data[j])
                time[j] = time[j] + dt[j]
    for j in range(n_sim):
        if active[j]:
            _call(mj[_STEP1], model[j], data[j])


# -- MuJoCo alone on the same substeps (the benchmarks' floor) ----------------------------------------------

#: Numbers a tape holds per simulation and substep: the lure's and the robot's xfrc_applied rows, the servo targets.
def tape_width(layout: "Layout") -> int:
    return layout.pairs * 12 + layout.nu


@njit(cache=True, nogil=True)
def _tape(k, active, xfrc, ctrl, nx, nu, sim, pair, tape):
    """Substep ``k`` of the simulations: what the law wrote before MuJoCo's step (NaN for an inactive one)."""
    for j in range(tape.shape[1]):
        if not active[j]:
            tape[k, j, 0] = np.nan
            continue
        u = _doubles(ctrl[j], nu)
        w = tape.shape[2] - nu
        for c in range(nu):
            tape[k, j, w + c] = u[c]
    for r in range(sim.shape[0]):
        j = sim[r]
        if not active[j]:
            continue
        xf = _doubles(xfrc[j], nx)
        i = r - j * (sim.shape[0] // tape.shape[1])
        for c in range(6):
            tape[k, j, 12 * i + c] = xf[pair[r, XA] + c]
            tape[k, j, 12 * i + 6 + c] = xf[pair[r, XB] + c]


@njit(cache=True, nogil=True)
def replay(mj, model, data, xfrc, ctrl, nx, nu, pair, pairs, tape):
    """MuJoCo's ``mj_step`` alone over a tape (:class:`Taping`): each substep writes the taped forces and
    servo targets, then steps. The same simulated time and contacts as the taped run, without the law."""
    for k in range(tape.shape[0]):
        for j in range(tape.shape[1]):
            if np.isnan(tape[k, j, 0]):
                continue
            xf = _doubles(xfrc[j], nx)
            u = _doubles(ctrl[j], nu)
            for i in range(pairs):
                for c in range(6):
                    xf[pair[i, XA] + c] = tape[k, j, 12 * i + c]
                    xf[pair[i, XB] + c] = tape[k, j, 12 * i + 6 + c]
            w = tape.shape[2] - nu
            for c in range(nu):
                u[c] = tape[k, j, w + c]
            _call(mj[_STEP], model[j], data[j])


@njit(cache=True, nogil=True, inline="always")
def _wrap_trig(a):
    """``atan2(sin a, cos a)``: a hinge's observed yaw, in (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))


@njit(cache=True, nogil=True)
def _observe(qpos, qvel, mocap_pos, mocap_quat, nq, nv, nmocap, sim, pair, mag, fsim, fmocap,
             lure, robot, velocity, offset, height, fish):
    """Every pair's lure and robot pose (x, y, yaw), lure velocity, lure-robot magnet offset and lure height, and
    every fish's pose from its mocap body, in one pass over the simulations' state."""
    for r in range(sim.shape[0]):
        j = sim[r]
        q = _doubles(qpos[j], nq)
        v = _doubles(qvel[j], nv)
        rq, lq, lv = pair[r, RQ], pair[r, LQ], pair[r, LV]
        lure[r, 0] = mag[LOX, r] + q[lq]
        lure[r, 1] = mag[LOY, r] + q[lq + 1]
        lure[r, 2] = _wrap_trig(q[lq + 3])
        robot[r, 0] = mag[ROX, r] + q[rq]
        robot[r, 1] = mag[ROY, r] + q[rq + 1]
        robot[r, 2] = _wrap_trig(q[rq + 3])
        velocity[r, 0] = v[lv]
        velocity[r, 1] = v[lv + 1]
        height[r] = q[lq + 2]
        rx, ry, _, _ = _robot_magnet(r, q, mag, rq)
        lx, ly, _, _ = _lure_magnet(r, q, mag, lq)
        offset[r, 0] = lx - rx
        offset[r, 1] = ly - ry
    for f in range(fsim.shape[0]):
        mp = _doubles(mocap_pos[fsim[f]], 3 * nmocap)
        mq = _doubles(mocap_quat[fsim[f]], 4 * nmocap)
        b = fmocap[f]
        fish[f, 0] = mp[3 * b]
        fish[f, 1] = mp[3 * b + 1]
        fish[f, 2] = _wrap_trig(2.0 * math.atan2(mq[4 * b + 3], mq[4 * b]))


def _address(a: np.ndarray) -> int:
    return a.__array_interface__["data"][0]


_NO_QUEUE = (np.zeros(0, bool), np.zeros((0, QUEUE)), np.zeros((0, QUEUE, 2)), np.zeros((0, 2), np.int64))
_NO_FIRMWARE = (np.zeros((fw.STATE_ROWS, 0)), np.zeros(0, bool), np.zeros((fw.CONST_ROWS, 0)),
                np.zeros((len(fw.COUNT_KEYS), 0), np.int64))


class Sims:
    """S simulations of one model layout (the same scene with any numbers), as the compiled law sees them.

    ``physics``: the simulations, each a :class:`lurebot_sim.physics.Physics` (or any object with ``model.ptr``,
    ``data.ptr`` and ``layout``); their ``MjData`` stay where they are (the law works on them in place). Pair
    ``i`` of simulation ``j`` is row ``j * M + i`` of every per-pair array, fish ``f`` of simulation ``j``
    row ``j * N + f`` of every per-fish array.
    """

    def __init__(self, physics: Sequence):
        physics = list(physics)
        if not physics:
            raise ValueError("Sims needs at least one simulation")
        layouts = [p.layout for p in physics]
        first = layouts[0]
        for key in ("pairs", "fish", "nq", "nv", "nbody", "nu", "nmocap"):
            if len({getattr(lay, key) for lay in layouts}) != 1:
                raise ValueError(f"the simulations of a batch need one model layout; {key} differs: "
                                 f"{sorted({getattr(lay, key) for lay in layouts})}")
        if any(not np.array_equal(lay.index, first.index) for lay in layouts):
            raise ValueError("the simulations of a batch need one model layout; their joint addresses differ")
        self.physics = physics
        self.layout = first
        self.n = len(physics)
        self.pairs, self.fish = first.pairs, first.fish
        models = [p.model.ptr for p in physics]
        datas = [p.data.ptr for p in physics]
        self.model = np.array([m._address for m in models], np.uint64)
        self.data = np.array([d._address for d in datas], np.uint64)
        self.qpos = np.array([_address(d.qpos) for d in datas], np.uint64)
        self.qvel = np.array([_address(d.qvel) for d in datas], np.uint64)
        self.xfrc = np.array([_address(d.xfrc_applied) for d in datas], np.uint64)
        self.ctrl = np.array([_address(d.ctrl) for d in datas], np.uint64)
        self.mocap_pos = np.array([_address(d.mocap_pos) for d in datas], np.uint64)
        self.mocap_quat = np.array([_address(d.mocap_quat) for d in datas], np.uint64)
        self._data = datas  # the MjData outlive this object's addresses
        self.dt = np.array([lay.timestep for lay in layouts])
        m = first.pairs
        self.sim = np.repeat(np.arange(self.n), m)
        self.pair = np.tile(first.index, (self.n, 1))
        self.magnet = np.concatenate([lay.magnet for lay in layouts], axis=1)
        self.robot_turns = np.concatenate([lay.robot_turns for lay in layouts])
        self.inv_r = np.repeat([1.0 / lay.wheel_radius for lay in layouts], m)
        self.fish_sim = np.repeat(np.arange(self.n), first.fish)
        self.fish_mocap = np.tile(first.fish_mocap, self.n)
        self.fish_z = np.concatenate([lay.fish_z for lay in layouts])
        self.active = np.ones(self.n, bool)

    @property
    def rows(self) -> int:
        """Pairs over all simulations."""
        return self.n * self.pairs

    def time(self) -> np.ndarray:
        """(S,) the simulations' clocks."""
        if self.n == 1:
            t = np.empty(1)
            t[0] = self._data[0].time
            return t
        return np.array([d.time for d in self._data])

    def step(self, nsub: int, firmware=None, active: np.ndarray | None = None) -> None:
        """``nsub`` substeps of the ``active`` simulations (default: :attr:`active`), driven by ``firmware``
        (a :class:`~lurebot_sim.physics.firmware.Firmware` of :attr:`rows` robots, or a
        :class:`~lurebot_sim.physics.link.Link` in front of one; None: the servos hold their set-points)."""
        active = self.active if active is None else active
        link = None
        if firmware is not None and hasattr(firmware, "firmware"):
            link, firmware = firmware, firmware.firmware
        fw_arrays = _NO_FIRMWARE if firmware is None else (firmware.state, firmware.tripped, firmware.consts,
                                                          firmware.count_rows)
        queue = _NO_QUEUE if link is None else (link.delayed, link.arrival, link.values, link.ends)
        if link is None and firmware is not None:
            queue = (firmware._none,) + _NO_QUEUE[1:]
        lay = self.layout
        _step(nsub, MJ_STEP, self.model, self.data, self.qpos, self.xfrc, self.ctrl, lay.nq, 6 * lay.nbody, lay.nu,
              self.time(), self.dt, active, self.sim, self.pair, self.magnet, self.robot_turns, self.inv_r,
              firmware is not None, *fw_arrays, *queue)

    def observe(self) -> dict[str, np.ndarray]:
        """The state as fresh arrays: ``lure``, ``robot`` (rows, 3) x, y, yaw wrapped (the robot's x, y its axle
        midpoint); ``lure_velocity`` (rows, 2); ``offset`` (rows, 2) the horizontal offset of the lure's magnet from
        the robot's; ``lure_height`` (rows,); ``fish`` (S * N, 3) from the fish's mocap bodies."""
        r, f = self.rows, self.n * self.fish
        out = {"lure": np.empty((r, 3)), "robot": np.empty((r, 3)), "lure_velocity": np.empty((r, 2)),
               "offset": np.empty((r, 2)), "lure_height": np.empty(r), "fish": np.empty((f, 3))}
        lay = self.layout
        _observe(self.qpos, self.qvel, self.mocap_pos, self.mocap_quat, lay.nq, lay.nv, lay.nmocap, self.sim,
                 self.pair, self.magnet, self.fish_sim, self.fish_mocap, out["lure"], out["robot"],
                 out["lure_velocity"], out["offset"], out["lure_height"], out["fish"])
        return out
