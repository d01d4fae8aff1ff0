"""The batch's per-substep and per-cycle arithmetic compiled with numba: one call for all simulations.

A substep of :class:`~lurebot_sim.batch.physics.BatchPhysics` is the firmware's
tick where one is due, the wheel servo targets, and the dipole force, for every
simulation; in numpy that was about 35 calls whose cost does not fall with N,
here it is one compiled call. The arithmetic is the single path's
(:meth:`lurebot_sim.physics.Physics.step`, :meth:`Firmware.tick
<lurebot_sim.controllers.firmware.Firmware.tick>`) operation for operation: the
same sums and products in the same order on IEEE-754 doubles, compiled without
fast-math (LLVM then neither reorders nor fuses them), and ``cos``, ``sin`` and
``sqrt`` from the C library as Python's ``math`` calls them, so that every
simulation's trajectory stays the single path's bit for bit (``tests/batch``).

The compiled code is cached beside this file (numba's ``cache=True``): the first
process after an install or an edit compiles it (about 3 s of CPU here), later
ones load it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Rows of :class:`~lurebot_sim.controllers.batch.BatchFirmware`'s state matrix.
LEFT, RIGHT, RAMP_LEFT, RAMP_RIGHT, TARGET_LEFT, TARGET_RIGHT, LAST_COMMAND, NEXT_TICK = range(8)
FIRMWARE_STATE_ROWS = 8
#: Rows of its constants: tick period (s), ramp step per tick (m/s), deadband (m/s), watchdog timeout + 1e-9 (s).
TICK, STEP, DEADBAND, TIMEOUT = range(4)
FIRMWARE_CONST_ROWS = 4
#: Rows of its counters (the order of ``FIRMWARE_COUNT_KEYS``).
C_COMMANDS, C_CAPPED, C_TICKS, C_DEADBAND_COMMANDS, C_DEADBAND_TICKS, C_WATCHDOG = range(6)
FIRMWARE_COUNT_ROWS = 6
#: Rows of the magnet's constants per simulation (``BatchPhysics``'s attributes of these names): the robot's
#: and the lure's frame origins (ro, lo), magnet sites (rs, ls) and arms (ra, la), and the dipole factor k.
MAGNET_ROWS = ("rox", "roy", "roz", "rsx", "rsy", "rsz", "rax", "ray",
               "lox", "loy", "loz", "lsx", "lsy", "lsz", "lax", "lay", "k")
ROX, ROY, ROZ, RSX, RSY, RSZ, RAX, RAY, LOX, LOY, LOZ, LSX, LSY, LSZ, LAX, LAY, K = range(len(MAGNET_ROWS))
#: The firmware is due when the time reaches its next tick less this slack (as in Physics.step).
TICK_SLACK = 1e-9


@njit(cache=True, nogil=True)
def _ramp(speed, target, step):
    up = speed + step
    down = speed - step
    if target > up:
        return up
    if target < down:
        return down
    return target


@njit(cache=True, nogil=True)
def _tick_one(i, t, s, tripped, c, counts):
    """``Firmware.tick`` of robot ``i`` at time ``t`` (its state column of ``s`` changed in place)."""
    counts[C_TICKS, i] += 1
    s[NEXT_TICK, i] = s[NEXT_TICK, i] + c[TICK, i]
    if t - s[LAST_COMMAND, i] > c[TIMEOUT, i]:
        if not tripped[i]:
            counts[C_WATCHDOG, i] += 1
        tripped[i] = True
        for row in (LEFT, RIGHT, RAMP_LEFT, RAMP_RIGHT, TARGET_LEFT, TARGET_RIGHT):
            s[row, i] = 0.0
        return
    step = c[STEP, i]
    db = c[DEADBAND, i]
    rl = _ramp(s[RAMP_LEFT, i], s[TARGET_LEFT, i], step)
    rr = _ramp(s[RAMP_RIGHT, i], s[TARGET_RIGHT, i], step)
    s[RAMP_LEFT, i] = rl
    s[RAMP_RIGHT, i] = rr
    zl = rl != 0.0 and -db < rl and rl < db
    zr = rr != 0.0 and -db < rr and rr < db
    counts[C_DEADBAND_TICKS, i] += int(zl) + int(zr)
    s[LEFT, i] = 0.0 if zl else rl
    s[RIGHT, i] = 0.0 if zr else rr


@njit(cache=True, nogil=True)
def firmware_tick(time, due, s, tripped, c, counts):
    """``BatchFirmware.tick``: one ramp update for the robots where ``due`` holds."""
    for i in range(time.shape[0]):
        if due[i]:
            _tick_one(i, time[i], s, tripped, c, counts)


@njit(cache=True, nogil=True)
def _robot_magnet(i, q, m, rq):
    """x, y of simulation ``i``'s robot magnet (its site turned with the robot), and cos, sin of the robot's yaw."""
    c, s = math.cos(q[i, rq + 3]), math.sin(q[i, rq + 3])
    return (m[ROX, i] + q[i, rq] + c * m[RSX, i] - s * m[RSY, i],
            m[ROY, i] + q[i, rq + 1] + s * m[RSX, i] + c * m[RSY, i], c, s)


@njit(cache=True, nogil=True)
def _lure_magnet(i, q, m, lq):
    """x, y of simulation ``i``'s lure magnet, and cos, sin of the lure's yaw."""
    c, s = math.cos(q[i, lq + 3]), math.sin(q[i, lq + 3])
    return (m[LOX, i] + q[i, lq] + c * m[LSX, i] - s * m[LSY, i],
            m[LOY, i] + q[i, lq + 1] + s * m[LSX, i] + c * m[LSY, i], c, s)


@njit(cache=True, nogil=True)
def _dipole_one(i, q, xf, m, turns, rq, lq, a, b):
    """The dipole force and torques of simulation ``i`` into its ``xfrc_applied`` row (``Physics.step``)."""
    if turns:
        rx, ry, cr, sr = _robot_magnet(i, q, m, rq)
        bx = cr * m[RAX, i] - sr * m[RAY, i]
        by = sr * m[RAX, i] + cr * m[RAY, i]
    else:
        rx = m[ROX, i] + q[i, rq]
        ry = m[ROY, i] + q[i, rq + 1]
        bx = 0.0
        by = 0.0
    lx, ly, cl, sl = _lure_magnet(i, q, m, lq)
    dx = lx - rx
    dy = ly - ry
    dz = m[LOZ, i] + q[i, lq + 2] + m[LSZ, i] - (m[ROZ, i] + q[i, rq + 2] + m[RSZ, i])
    r2 = dx * dx + dy * dy + dz * dz
    if r2 > 1e-12:
        inv = 1.0 / r2
        cc = m[K, i] * inv * inv / math.sqrt(r2)
        qq = 5.0 * dz * dz * inv
        lat = cc * (1.0 - qq)
        fx = lat * dx
        fy = lat * dy
        fz = cc * dz * (3.0 - qq)
    else:
        fx = 0.0
        fy = 0.0
        fz = 0.0
    lax, lay = m[LAX, i], m[LAY, i]
    xf[i, a] = fx
    xf[i, a + 1] = fy
    xf[i, a + 2] = fz
    xf[i, a + 5] = (cl * lax - sl * lay) * fy - (sl * lax + cl * lay) * fx
    xf[i, b] = -fx
    xf[i, b + 1] = -fy
    xf[i, b + 2] = -fz
    if turns:
        xf[i, b + 5] = by * fx - bx * fy


@njit(cache=True, nogil=True)
def substep(time, active, with_firmware, s, tripped, c, counts, ctrl, inv_r, q, xf, m, on, turns, rq, lq, a, b):
    """One substep's inputs for every simulation: the firmware tick where due (active ones), the servo
    targets it sets, and the dipole force where the magnet is on (``Physics.step``'s loop body)."""
    for i in range(time.shape[0]):
        if with_firmware and active[i] and time[i] >= s[NEXT_TICK, i] - TICK_SLACK:
            _tick_one(i, time[i], s, tripped, c, counts)
            ctrl[i, 0] = s[LEFT, i] * inv_r[i]
            ctrl[i, 1] = s[RIGHT, i] * inv_r[i]
        if on[i]:
            _dipole_one(i, q, xf, m, turns[i], rq, lq, a, b)


def as_rows(columns, n: int) -> np.ndarray:
    """A (len(columns), n) C-ordered float matrix of per-simulation values (scalars broadcast)."""
    out = np.empty((len(columns), n))
    for k, v in enumerate(columns):
        out[k] = v
    return out


# -- the goal PID (``GoalPID.step`` of lurebot_sim.controllers.pid, one row per robot) ---------------

#: Columns of BatchPID's float state: goal (2), desired speed, integral (2), previous errors (2), last
#: raw pose (3), last fresh pose (3), velocity estimate (3).
GOAL, SPEED, INTEGRAL, PREV, RAW, FRESH, VELOCITY = 0, 2, 3, 5, 7, 10, 13
PID_FLOAT_COLS = 16
#: Columns of its flags.
HAS_GOAL, GOAL_IS_NEW, ROTATING, HAS_PREV, HAS_RAW, HAS_FRESH = range(6)
PID_FLAG_COLS = 6
#: Rows of its constants.
PID_CONSTS = ("kp_v", "ki_v", "kd_v", "kp_w", "ki_w", "kd_w", "feedforward", "v_min", "v_max", "w_max",
              "rotate_enter", "rotate_exit", "deadband", "wheel_base", "period", "max_extrapolation", "kick")
(KP_V, KI_V, KD_V, KP_W, KI_W, KD_W, FEEDFORWARD, V_MIN, V_MAX, W_MAX, ROTATE_ENTER, ROTATE_EXIT, PID_DEADBAND,
 WHEEL_BASE, PERIOD, MAX_EXTRAPOLATION, KICK) = range(len(PID_CONSTS))
#: Rows of its counters (``lurebot_sim.controllers.pid._COUNT_KEYS``, checked at import by BatchPID).
PID_COUNTS = ("pid_cycles", "pid_no_goal", "pid_new_goal", "pid_deadband_stop", "pid_rotate_in_place",
              "pid_v_saturated_high", "pid_v_saturated_low", "pid_w_saturated", "pid_integrator_held",
              "pid_pose_extrapolated", "pid_pose_missing", "pid_pose_stale_held")
(N_CYCLES, N_NO_GOAL, N_NEW_GOAL, N_DEADBAND_STOP, N_ROTATE, N_V_SAT_HIGH, N_V_SAT_LOW, N_W_SAT, N_INTEGRATOR_HELD,
 N_EXTRAPOLATED, N_MISSING, N_STALE_HELD) = range(len(PID_COUNTS))
#: Rows of a step's outputs: floats, then flags.
PID_OUT_FLOATS = ("left", "right", "v", "w", "distance_error", "angular_error")
O_LEFT, O_RIGHT, O_V, O_W, O_DIST, O_ANGLE = range(len(PID_OUT_FLOATS))
PID_OUT_FLAGS = ("rotating", "in_deadband", "extrapolated", "v_saturated", "w_saturated")
F_ROTATING, F_DEADBAND, F_EXTRAPOLATED, F_V_SAT, F_W_SAT = range(len(PID_OUT_FLAGS))
_TWO_PI = 2.0 * math.pi


@njit(cache=True, nogil=True)
def _wrap(a):
    """``lurebot_sim.angles.wrap_angle`` (Python's float ``%``, which numba's follows)."""
    return (a + math.pi) % _TWO_PI - math.pi


@njit(cache=True, nogil=True)
def pid_estimate(pose, fs, fl, age, par, counts, est, tmp):
    """``GoalPID._estimate_pose`` and the errors' components for every robot (the part before ``hypot``).

    Writes the estimate into ``est`` (n, 5: x, y, yaw, goal dx, goal dy) and the
    flags the law needs into ``tmp`` (n, 4: known, extrapolated, reset, live).
    """
    for i in range(pose.shape[0]):
        p0, p1, p2 = pose[i, 0], pose[i, 1], pose[i, 2]
        counts[N_CYCLES, i] += 1
        missing = not (math.isfinite(p0) and math.isfinite(p1) and math.isfinite(p2))
        stale = missing or (fl[i, HAS_RAW] and p0 == fs[i, RAW] and p1 == fs[i, RAW + 1] and p2 == fs[i, RAW + 2])
        if not missing:
            fs[i, RAW], fs[i, RAW + 1], fs[i, RAW + 2] = p0, p1, p2
            fl[i, HAS_RAW] = True
        fresh = not stale
        period = par[PERIOD, i]
        f0, f1, f2 = fs[i, FRESH], fs[i, FRESH + 1], fs[i, FRESH + 2]
        if fresh and fl[i, HAS_FRESH]:
            span = float(age[i] + 1) * period
            fs[i, VELOCITY] = (p0 - f0) / span
            fs[i, VELOCITY + 1] = (p1 - f1) / span
            fs[i, VELOCITY + 2] = _wrap(p2 - f2) / span
        if missing:
            counts[N_MISSING, i] += 1
        st = stale and fl[i, HAS_FRESH]
        if fresh:
            age[i] = 0
        elif st:
            age[i] += 1
        a = float(age[i]) * period
        v0, v1, v2 = fs[i, VELOCITY], fs[i, VELOCITY + 1], fs[i, VELOCITY + 2]
        still = v0 == 0.0 and v1 == 0.0 and v2 == 0.0
        held = st and not still and a > par[MAX_EXTRAPOLATION, i] + 1e-12
        extra = st and not still and not held
        if held:
            counts[N_STALE_HELD, i] += 1
        if extra:
            counts[N_EXTRAPOLATED, i] += 1
        if fresh:
            x, y, yaw = p0, p1, p2
            fs[i, FRESH], fs[i, FRESH + 1], fs[i, FRESH + 2] = p0, p1, p2
        elif extra:
            x, y, yaw = f0 + v0 * a, f1 + v1 * a, _wrap(f2 + v2 * a)
        else:
            x, y, yaw = f0, f1, f2
        known = fresh or fl[i, HAS_FRESH]
        fl[i, HAS_FRESH] = fl[i, HAS_FRESH] or fresh
        reset = not known
        nogoal = known and not fl[i, HAS_GOAL]
        if nogoal:
            counts[N_NO_GOAL, i] += 1
            fl[i, ROTATING] = False
            reset = True
        est[i, 0], est[i, 1], est[i, 2] = x, y, yaw
        est[i, 3] = fs[i, GOAL] - x
        est[i, 4] = fs[i, GOAL + 1] - y
        tmp[i, 0], tmp[i, 1], tmp[i, 2], tmp[i, 3] = known, extra, reset, known and fl[i, HAS_GOAL]


@njit(cache=True, nogil=True)
def pid_law(e_dist, fs, fl, par, counts, est, tmp, out, flags):
    """The rest of ``GoalPID.step`` for every robot, from the distance errors ``e_dist`` (``math.hypot``)."""
    nan = math.nan
    for i in range(e_dist.shape[0]):
        known, extra, reset, live = tmp[i, 0], tmp[i, 1], tmp[i, 2], tmp[i, 3]
        for k in range(4):
            out[k, i] = 0.0
        out[O_DIST, i] = nan
        out[O_ANGLE, i] = nan
        for k in range(5):
            flags[k, i] = False
        flags[F_EXTRAPOLATED, i] = known and extra
        if not live:
            if reset:
                fs[i, INTEGRAL] = 0.0
                fs[i, INTEGRAL + 1] = 0.0
                fl[i, HAS_PREV] = False
            continue
        e_d = e_dist[i]
        e_a = _wrap(math.atan2(est[i, 4], est[i, 3]) - est[i, 2])
        if fl[i, GOAL_IS_NEW]:
            counts[N_NEW_GOAL, i] += 1
            fl[i, GOAL_IS_NEW] = False
            fl[i, ROTATING] = False
            fs[i, INTEGRAL] = 0.0
            fs[i, INTEGRAL + 1] = 0.0
            fl[i, HAS_PREV] = False
        if e_d < par[PID_DEADBAND, i]:
            counts[N_DEADBAND_STOP, i] += 1
            fl[i, ROTATING] = False
            out[O_DIST, i] = e_d
            out[O_ANGLE, i] = e_a
            flags[F_DEADBAND, i] = True
            fs[i, INTEGRAL] = 0.0          # reset
            fs[i, INTEGRAL + 1] = 0.0
            fl[i, HAS_PREV] = False
            continue
        rotating = fl[i, ROTATING]
        enter = not rotating and abs(e_a) > par[ROTATE_ENTER, i]
        leave = rotating and not enter and abs(e_a) <= par[ROTATE_EXIT, i]
        rotating = (rotating or enter) and not leave
        fl[i, ROTATING] = rotating
        if enter or leave:
            fs[i, INTEGRAL] = 0.0
            fs[i, INTEGRAL + 1] = 0.0
        if not fl[i, HAS_PREV]:
            if par[KICK, i] != 0.0:
                fs[i, PREV], fs[i, PREV + 1] = 0.0, 0.0
            else:
                fs[i, PREV], fs[i, PREV + 1] = e_d, e_a
            fl[i, HAS_PREV] = True
        T = par[PERIOD, i]
        de_d = (e_d - fs[i, PREV]) / T
        de_a = _wrap(e_a - fs[i, PREV + 1]) / T
        i_d = fs[i, INTEGRAL] + e_d * T
        i_a = fs[i, INTEGRAL + 1] + e_a * T
        v_raw = par[KP_V, i] * e_d + par[KI_V, i] * i_d + par[KD_V, i] * de_d + par[FEEDFORWARD, i] * fs[i, SPEED]
        w_raw = par[KP_W, i] * e_a + par[KI_W, i] * i_a + par[KD_W, i] * de_a
        v_min, v_max, w_max = par[V_MIN, i], par[V_MAX, i], par[W_MAX, i]
        v = v_min if v_min > v_raw else v_raw        # Python's max(v_raw, v_min), then min(., v_max)
        v = v_max if v_max < v else v
        w = -w_max if -w_max > w_raw else w_raw
        w = w_max if w_max < w else w
        v_sat = v != v_raw
        w_sat = w != w_raw
        if v_raw > v_max:
            counts[N_V_SAT_HIGH, i] += 1
        elif v_raw < v_min:
            counts[N_V_SAT_LOW, i] += 1
        if w_sat:
            counts[N_W_SAT, i] += 1
        hold_d = par[KI_V, i] > 0 and v_sat and (v_raw - v) * e_d > 0
        hold_a = par[KI_W, i] > 0 and w_sat and (w_raw - w) * e_a > 0
        if hold_d:
            i_d = fs[i, INTEGRAL]
        if hold_a:
            i_a = fs[i, INTEGRAL + 1]
        if hold_d or hold_a:
            counts[N_INTEGRATOR_HELD, i] += 1
        fs[i, INTEGRAL], fs[i, INTEGRAL + 1] = i_d, i_a
        fs[i, PREV], fs[i, PREV + 1] = e_d, e_a
        if rotating:
            counts[N_ROTATE, i] += 1
            v = 0.0
        half = 0.5 * w * par[WHEEL_BASE, i]
        out[O_LEFT, i] = v - half
        out[O_RIGHT, i] = v + half
        out[O_V, i] = v
        out[O_W, i] = w
        out[O_DIST, i] = e_d
        out[O_ANGLE, i] = e_a
        flags[F_ROTATING, i] = rotating
        flags[F_V_SAT, i] = v_sat
        flags[F_W_SAT, i] = w_sat
        if reset:
            fs[i, INTEGRAL] = 0.0
            fs[i, INTEGRAL + 1] = 0.0
            fl[i, HAS_PREV] = False


# -- the DLI's draw (``lurebot_sim.dli.rollout.sample_step`` for the robots of one network call) --------
# numba's hypot is the C library's, which numpy's np.hypot calls too (math.hypot is Python's own).

#: ``lurebot_sim.dli.rollout``'s fallback codes (checked there against these by BatchBehaviour).
FALLBACK_NONE, FALLBACK_MEAN, FALLBACK_CLIP = 0, 1, 2

@njit(cache=True, nogil=True)
def _np_minimum(a, b):
    """``np.minimum`` of two floats (NaN propagates)."""
    if a != a or b != b:
        return a + b
    return b if b < a else a


@njit(cache=True, nogil=True)
def _np_maximum(a, b):
    """``np.maximum`` of two floats (NaN propagates)."""
    if a != a or b != b:
        return a + b
    return b if b > a else a


@njit(cache=True, nogil=True)
def draw_start(fed, rows, radius, dt, p, v):
    """Each robot's normalised position (pulled onto the disc) and velocity from its fed window."""
    w = fed.shape[1]
    for j in range(rows.shape[0]):
        i = rows[j]
        p0 = fed[i, w - 1, 0] / radius
        p1 = fed[i, w - 1, 1] / radius
        v[j, 0] = (fed[i, w - 1, 0] - fed[i, w - 2, 0]) / (radius * dt)
        v[j, 1] = (fed[i, w - 1, 1] - fed[i, w - 2, 1]) / (radius * dt)
        r = np.hypot(p0, p1)
        if r > 1.0:
            s = _np_maximum(r, 1e-300)
            p0, p1 = p0 / s, p1 / s
        p[j, 0], p[j, 1] = p0, p1


@njit(cache=True, nogil=True)
def _valid(j, s0, s1, p, max_step):
    """``rollout._valid``: robot ``j``'s step (s0, s1) is at most ``max_step`` and ends inside the unit disc."""
    return np.hypot(s0, s1) <= max_step[j] and np.hypot(p[j, 0] + s0, p[j, 1] + s1) <= 1.0


@njit(cache=True, nogil=True)
def _try(j, z0, z1, mu, sigma, axes, focal, var, v, p, dt, max_step, v_new, accepted, rejected):
    """One draw of robot ``j`` with the normals (z0, z1): v' = v + mu + var sigma z, kept if its step is at most
    ``max_step`` and ends inside the unit disc (``sample_step``'s test), else counted as rejected. With ``focal``
    the noise sigma z is along robot ``j``'s ``axes`` (cos, sin) and turned into the tank's, as
    ``sample_step`` does for a focal-frame network."""
    if focal:
        n0 = sigma[j, 0] * z0
        n1 = sigma[j, 1] * z1
        c0 = v[j, 0] + (mu[j, 0] + var[j] * (axes[j, 0] * n0 - axes[j, 1] * n1))
        c1 = v[j, 1] + (mu[j, 1] + var[j] * (axes[j, 1] * n0 + axes[j, 0] * n1))
    else:
        c0 = v[j, 0] + (mu[j, 0] + var[j] * sigma[j, 0] * z0)
        c1 = v[j, 1] + (mu[j, 1] + var[j] * sigma[j, 1] * z1)
    if _valid(j, c0 * dt, c1 * dt, p, max_step):
        v_new[j, 0], v_new[j, 1] = c0, c1
        accepted[j] = True
        return True
    rejected[j] += 1
    return False


@njit(cache=True, nogil=True)
def draw_round(todo, z, mu, sigma, axes, focal, var, v, p, dt, max_step, v_new, accepted, rejected):
    """One try of every robot in ``todo`` with its normals ``z`` (len(todo), 2); returns those rejected."""
    keep = np.empty(todo.shape[0], np.int64)
    m = 0
    for k in range(todo.shape[0]):
        j = todo[k]
        if not _try(j, z[k, 0], z[k, 1], mu, sigma, axes, focal, var, v, p, dt, max_step, v_new, accepted, rejected):
            keep[m] = j
            m += 1
    return keep[:m]


@njit(cache=True, nogil=True)
def draw_finish(accepted, var, mu, v, p, dt, max_step, v_new, rejected, fallback, focal_last, radius, goal, speed):
    """The mean, else the clipped mean, for robots with no accepted draw; then the goal and its speed."""
    for j in range(accepted.shape[0]):
        if not accepted[j]:
            c0 = v[j, 0] + mu[j, 0]
            c1 = v[j, 1] + mu[j, 1]
            s0, s1 = c0 * dt, c1 * dt
            if _valid(j, s0, s1, p, max_step):
                v_new[j, 0], v_new[j, 1] = c0, c1
                fallback[j] = FALLBACK_MEAN if var[j] > 0.0 else FALLBACK_NONE
            else:  # the mean's step shortened to max_step, then projected onto the disc
                f = _np_minimum(1.0, max_step[j] / _np_maximum(np.hypot(s0, s1), 1e-300))
                s0, s1 = s0 * f, s1 * f
                q0, q1 = p[j, 0] + s0, p[j, 1] + s1
                f = _np_minimum(1.0, 1.0 / _np_maximum(np.hypot(q0, q1), 1e-300))
                q0, q1 = q0 * f, q1 * f
                v_new[j, 0] = (q0 - p[j, 0]) / dt
                v_new[j, 1] = (q1 - p[j, 1]) / dt
                fallback[j] = FALLBACK_CLIP
                if var[j] == 0.0:
                    rejected[j] += 1
        # onto_unit_disc: p + v_new dt, a point a hair outside pulled onto the rim
        n0 = p[j, 0] + v_new[j, 0] * dt
        n1 = p[j, 1] + v_new[j, 1] * dt
        r = np.hypot(n0, n1)
        if r > 1.0:
            n0, n1 = n0 / r, n1 / r
            v_new[j, 0] = (n0 - p[j, 0]) / dt
            v_new[j, 1] = (n1 - p[j, 1]) / dt
        g0, g1 = n0 * radius, n1 * radius
        goal[j, 0], goal[j, 1] = g0, g1
        speed[j] = np.hypot((g0 - focal_last[j, 0]) / dt, (g1 - focal_last[j, 1]) / dt)


# -- the state as the single path's accessors read it ------------------------------------------------

@njit(cache=True, nogil=True)
def _wrap_trig(a):
    """``atan2(sin a, cos a)`` (``Physics``'s yaw wrap)."""
    return math.atan2(math.sin(a), math.cos(a))


@njit(cache=True, nogil=True)
def observe(q, qd, mocap_pos, mocap_quat, m, rq, lq, lv, fish, lure, robot, fishp, vel, offset, height):
    """Every simulation's lure, robot and fish poses (x, y, yaw), lure velocity, lure-robot magnet offset and lure
    height: ``Physics.lure_pose``, ``robot_pose``, ``fish_pose``, ``_offset`` and the rest, for all at once."""
    for i in range(q.shape[0]):
        lure[i, 0] = m[LOX, i] + q[i, lq]
        lure[i, 1] = m[LOY, i] + q[i, lq + 1]
        lure[i, 2] = _wrap_trig(q[i, lq + 3])
        robot[i, 0] = m[ROX, i] + q[i, rq]
        robot[i, 1] = m[ROY, i] + q[i, rq + 1]
        robot[i, 2] = _wrap_trig(q[i, rq + 3])
        fishp[i, 0] = mocap_pos[i, fish, 0]
        fishp[i, 1] = mocap_pos[i, fish, 1]
        fishp[i, 2] = _wrap_trig(2.0 * math.atan2(mocap_quat[i, fish, 3], mocap_quat[i, fish, 0]))
        vel[i, 0] = qd[i, lv]
        vel[i, 1] = qd[i, lv + 1]
        height[i] = q[i, lq + 2]
        rx, ry, _, _ = _robot_magnet(i, q, m, rq)
        lx, ly, _, _ = _lure_magnet(i, q, m, lq)
        offset[i, 0] = lx - rx
        offset[i, 1] = ly - ry


# -- host commands and goals -------------------------------------------------------------------------

@njit(cache=True, nogil=True)
def firmware_command(mask, left, right, time, s, tripped, cap, db, counts):
    """``Firmware.command`` for the robots in ``mask`` (capped, deadbanded, counted); False, changing
    nothing, if one of their values is not finite."""
    n = left.shape[0]
    for i in range(n):
        if mask[i] and not (math.isfinite(left[i]) and math.isfinite(right[i])):
            return False
    for i in range(n):
        if not mask[i]:
            continue
        lv, rv, c, d = left[i], right[i], cap[i], db[i]
        counts[C_COMMANDS, i] += 1
        cl = lv > c or lv < -c
        cr = rv > c or rv < -c
        if cl:
            lv = math.copysign(c, lv)
        if cr:
            rv = math.copysign(c, rv)
        if cl or cr:
            counts[C_CAPPED, i] += 1
        inl = -d < lv and lv < d
        inr = -d < rv and rv < d
        if (lv != 0.0 and inl) or (rv != 0.0 and inr):
            counts[C_DEADBAND_COMMANDS, i] += 1
            if inl:
                lv = 0.0
            if inr:
                rv = 0.0
        s[TARGET_LEFT, i] = lv
        s[TARGET_RIGHT, i] = rv
        s[LAST_COMMAND, i] = time[i]
        tripped[i] = False
    return True


@njit(cache=True, nogil=True)
def pid_set_goal(mask, goal, speed, fs, fl):
    """``GoalPID.set_goal`` for the robots in ``mask``; 1 (a bad speed) or 2 (a bad goal), changing nothing, else 0."""
    n = mask.shape[0]
    for i in range(n):
        if mask[i] and not (math.isfinite(speed[i]) and speed[i] >= 0):
            return 1
    for i in range(n):
        if mask[i] and not (math.isfinite(goal[i, 0]) and math.isfinite(goal[i, 1])):
            return 2
    for i in range(n):
        if mask[i]:
            fs[i, SPEED] = speed[i]
            if not fl[i, HAS_GOAL] or goal[i, 0] != fs[i, GOAL] or goal[i, 1] != fs[i, GOAL + 1]:
                fl[i, GOAL_IS_NEW] = True
            fs[i, GOAL], fs[i, GOAL + 1] = goal[i, 0], goal[i, 1]
            fl[i, HAS_GOAL] = True
    return 0


# -- the virtual fish's glide (``VirtualFish.state`` between two kicks) --------------------------------

@njit(cache=True, nogil=True)
def fish_glide(time, t0, x0, y0, v, tau0, cos, sin, x, y, vx, vy):
    """Position (m) and velocity (m/s) at ``time`` of each fish gliding from its last kick (cm, s)."""
    for i in range(time.shape[0]):
        decay = math.exp(-(time[i] - t0[i]) / tau0[i])
        s = v[i] * tau0[i] * (1.0 - decay)
        x[i] = (x0[i] + s * cos[i]) / 100.0
        y[i] = (y0[i] + s * sin[i]) / 100.0
        speed = v[i] * decay / 100.0
        vx[i] = speed * cos[i]
        vy[i] = speed * sin[i]


@njit(cache=True, nogil=True)
def pose_fishes(active, x, y, vx, vy, phi, qw, qz, fish_z, mocap_pos, mocap_quat, k, ok):
    """Pose each active fish whose state is finite at its mocap body ``k`` (heading as the half-angle
    quaternion's w, z); ``ok`` says which were posed. Returns whether all active ones were."""
    every = True
    for i in range(active.shape[0]):
        ok[i] = active[i] and math.isfinite(x[i]) and math.isfinite(y[i]) and math.isfinite(vx[i]) \
            and math.isfinite(vy[i]) and math.isfinite(phi[i])
        if ok[i]:
            mocap_pos[i, k, 0] = x[i]
            mocap_pos[i, k, 1] = y[i]
            mocap_pos[i, k, 2] = fish_z[i]
            mocap_quat[i, k, 0] = qw[i]
            mocap_quat[i, k, 1] = 0.0
            mocap_quat[i, k, 2] = 0.0
            mocap_quat[i, k, 3] = qz[i]
        elif active[i]:
            every = False
    return every


@njit(cache=True, nogil=True)
def draw_tries(j, z, mu, sigma, axes, focal, var, v, p, dt, max_step, v_new, accepted, rejected):
    """Robot ``j``'s next tries with its normals ``z`` (k, 2), one try per row, until one is accepted; returns
    the rows used (``draw_round`` for one robot, several rounds at once)."""
    for k in range(z.shape[0]):
        if _try(j, z[k, 0], z[k, 1], mu, sigma, axes, focal, var, v, p, dt, max_step, v_new, accepted, rejected):
            return k + 1
    return z.shape[0]
