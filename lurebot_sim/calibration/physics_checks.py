"""Measured figures of the twin's physics, and the long endurance run: ``lurebot-sim check-physics``.

``figures`` prints the kinematic checks, the steady lag at 10 cm/s against its
force balance, the breakaway acceleration under acceleration steps (dry and in
water) against the prediction from the force law, and the fastest speed the
lure can follow. ``endurance --hours 1`` drives the robot with varying commands
for simulated hours and reports NaN, MuJoCo warnings, the lure's largest
kinetic energy and the slip counts.
"""

from __future__ import annotations

import math
import time

import mujoco
import numpy as np

from lurebot_sim import cliflags
from lurebot_sim.task import load
from lurebot_sim import constants
from lurebot_sim.physics import magnet
from lurebot_sim.physics.physics import Physics

DRY = dict(water_density=0.0, water_viscosity=0.0)


def straight_speed_ratio(v: float, **overrides) -> float:
    """Robot speed over commanded speed on a straight line at ``v`` m/s (the twin with ``overrides``)."""
    env = load(seed=0, initial_robot_pose=(-0.2, 0.0, 0.0), **overrides)
    env.reset()
    for _ in range(15):
        env.step([v, v])
    p0, t0 = env.physics.robot_pose()[0], env.physics.time()
    for _ in range(6):
        env.step([v, v])
    p1, t1 = env.physics.robot_pose()[0], env.physics.time()
    return float(np.hypot(*(p1[:2] - p0[:2])) / (t1 - t0) / v)


def rotation_rate_ratio(v: float) -> float:
    env = load(seed=0, initial_robot_pose=(0.0, 0.0, 0.0))
    env.reset()
    ph = env.physics
    j = ph.model.name2id("robot_yaw0", "joint")
    for _ in range(20):
        env.step([-v, v])
    y0, t0 = ph.data.qpos[j], ph.time()
    for _ in range(10):
        env.step([-v, v])
    y1, t1 = ph.data.qpos[j], ph.time()
    return float((y1 - y0) / (t1 - t0) / (2 * v / ph.wheel_base()))


def model_drag(ph, velocity) -> float:
    """Drag (N) of MuJoCo's fluid model on the lure moving at ``velocity`` in its current pose."""
    d = mujoco.MjData(ph.model.ptr)
    d.qpos[:] = ph.data.qpos
    d.qvel[ph.lure_dof():ph.lure_dof() + 2] = velocity
    mujoco.mj_forward(ph.model.ptr, d)
    return float(-np.dot(d.qfrc_fluid[ph.lure_dof():ph.lure_dof() + 2], velocity) / np.linalg.norm(velocity))


def steady_lag(v: float, **overrides) -> tuple[float, float]:
    """(simulated, predicted) steady lag in metres with the robot driving straight at ``v``."""
    env = load(seed=0, initial_robot_pose=(-0.2, 0.0, 0.0), **overrides)
    env.reset()
    ph = env.physics
    for _ in range(int(0.3 / v * 30)):
        env.step([v, v])
    lags = []
    for _ in range(10):
        env.step([v, v])
        lags.append(-ph.lure_robot_offset()[0][0])
    gap = ph.lure_magnet_position()[2] - ph.robot_magnet_position()[2]
    drag = model_drag(ph, ph.lure_velocity()[0]) if ph.model.opt.density > 0 else 0.0
    pred = magnet.steady_lag(*ph.magnet_moments(), gap, ph.lure_friction(), ph.lure_net_weight(), drag)
    return float(np.mean(lags)), pred


def breakaway(step: float = 0.05, lo: float = 1.0, hi: float = 8.0, target_speed: float = 1.0,
              **overrides) -> tuple[float, float, float]:
    """Acceleration steps from rest toward ``target_speed``; returns (first slipping a, last holding a, predicted).

    A trial slips when the lure's offset passes twice the gap (the lateral force has turned
    away). The prediction is :func:`magnet.step_breakaway_acceleration` (dry: force law,
    lure mass, friction).
    """
    held = lo - step
    ph = None
    for a in np.arange(lo, hi + 1e-9, step):
        env = load(seed=0, initial_robot_pose=(-0.2, 0.0, 0.0), max_acceleration=float(a), **overrides)
        env.reset()
        ph = env.physics
        lost = False
        while ph.robot_pose()[0][0] < 0.15:
            env.step([target_speed, target_speed])
            if math.hypot(*ph.lure_robot_offset()[0]) > 2 * ph.magnet_gap():
                lost = True
                break
        if lost:
            break
        held = float(a)
    else:
        a = float("nan")
    pred = magnet.step_breakaway_acceleration(*ph.magnet_moments(), ph.magnet_gap(), ph.lure_friction(),
                                              ph.lure_mass(), ph.lure_net_weight())
    return float(a), held, pred


def max_following_speed(step: float = 0.02, **overrides) -> float:
    """The fastest speed (m/s) the lure still follows across the tank's diagonal, at the firmware's ramp."""
    best = 0.0
    for v in np.arange(0.1, 1.0 + 1e-9, step):
        env = load(seed=0, initial_robot_pose=(-0.15, -0.15, math.pi / 4), **overrides)
        env.reset()
        ph = env.physics
        while ph.robot_pose()[0][0] < 0.15 and ph.lure_coupled()[0]:
            env.step([v, v])
        if not ph.lure_coupled()[0]:
            break
        best = float(v)
    return best


def turning_limit(v: float, step: float = 1.0) -> tuple[float, float]:
    """Turn rates (rad/s) at forward speed ``v``: (last that holds the lure, first that loses it), 1.5 s turns."""
    held = float("nan")
    for w in np.arange(step, 30.0 + 1e-9, step):
        if v / w > 0.12:  # keep the circle inside the tank
            continue
        env = load(seed=0, initial_robot_pose=(-0.1, -0.12, 0.0))
        env.reset()
        ph = env.physics
        half = w * ph.wheel_base() / 2
        for _ in range(8):
            env.step([v, v])
        for _ in range(45):
            env.step([v - half, v + half])
            if not ph.lure_coupled()[0]:
                return held, float(w)
        held = float(w)
    return held, float("nan")


def endurance(hours: float = 1.0, seed: int = 0, progress: bool = True) -> dict:
    """Simulated ``hours`` of varying wheel commands; returns what the run saw."""
    env = load(seed=seed, time_limit=float("inf"))
    env.reset()
    ph = env.physics
    rng = np.random.default_rng(seed)
    n = int(round(hours * 3600 * 30))
    max_ke, max_speed, max_r, nan_steps = 0.0, 0.0, 0.0, 0
    cmd = np.zeros(2)
    wall = time.perf_counter()
    bar = cliflags.bar(n // 1800, "endurance", progress, "sim-min")
    for k in range(n):
        if k % 15 == 0:
            x, y, yaw = ph.robot_pose()[0]
            if math.hypot(x, y) > 0.2:
                # head back toward the centre, turning on the way
                err = math.atan2(math.sin(math.atan2(-y, -x) - yaw), math.cos(math.atan2(-y, -x) - yaw))
                w = max(-6.0, min(6.0, 4.0 * err))
                v = 0.15 if abs(err) < 1.0 else 0.0
                cmd = np.array([v - w * constants.WHEEL_BASE / 2, v + w * constants.WHEEL_BASE / 2])
            else:
                cmd = rng.uniform(-0.5, 0.5, 2)
        ts = env.step(cmd)
        if k % 30 == 0:
            if not all(np.all(np.isfinite(v)) for v in ts.observation.values()):
                nan_steps += 1
            max_ke = max(max_ke, ph.lure_kinetic_energy()[0])
            max_speed = max(max_speed, float(np.hypot(*ph.lure_velocity()[0])))
            max_r = max(max_r, float(np.hypot(*ph.lure_pose()[0][:2])))
        if k % 1800 == 1799:
            bar.update(1)
    bar.close()
    wall = time.perf_counter() - wall
    return {
        "simulated_s": n / 30, "wall_s": wall, "real_time_factor": n / 30 / wall,
        "nan_samples": nan_steps, "mujoco_warnings": int(sum(w.number for w in ph.data.ptr.warning)),
        "max_lure_kinetic_energy_J": max_ke, "max_lure_speed_m_s": max_speed, "max_lure_radius_m": max_r,
        **env.task.counts(),
    }


def water_side_effects() -> list[str]:
    """What the water does beyond the lure's drag: the lure's added mass (the ellipsoid fluid model's
    virtual mass × density) and the inertia-box drag the global density/viscosity put on the robot."""
    ph = Physics.from_overrides()
    m = ph.model.ptr
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "lure_hull0")
    mass, inertia = ph.lure_mass(), m.body_inertia[int(ph.layout.lure_body[0])]
    vm, vi = m.opt.density * m.geom_fluid[g, 6:9], m.opt.density * m.geom_fluid[g, 9:12]
    out = [f"lure added mass (axial, lateral, vertical): {vm[0] * 1e3:.3f}, {vm[1] * 1e3:.3f}, {vm[2] * 1e3:.3f} g "
           f"({vm[0] / mass * 100:.0f} / {vm[1] / mass * 100:.0f} % of {mass * 1e3:.1f} g); added yaw inertia "
           f"{vi[2]:.3g} kg m^2 ({vi[2] / inertia[2] * 100:.0f} % of {inertia[2]:.3g}); MuJoCo applies only its "
           "velocity-product terms"]
    dof = m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "robot_x0")]
    d = mujoco.MjData(m)
    for v in (0.05, 0.1, 0.2, 0.5):
        d.qvel[:] = 0.0
        d.qvel[dof] = v
        mujoco.mj_forward(m, d)
        out.append(f"robot chassis + wheels, inertia-box water drag at {v} m/s: {-d.qfrc_fluid[dof] * 1e3:.2f} mN")

    for v in (0.05, 0.2, 0.5):
        wet = straight_speed_ratio(v, magnet_moment_lure=0.0)
        dry = straight_speed_ratio(v, magnet_moment_lure=0.0, **DRY)
        out.append(f"robot alone (lure magnet off) at {v} m/s: speed / v = {wet:.6f} in water, {dry:.6f} dry "
                   f"({(dry - wet) / dry * 100:.3f} % slower in water)")
    return out


def configure(parser) -> None:
    parser.add_argument("what", choices=("figures", "water", "endurance"),
                        help="figures: kinematics, steady lag, breakaway, following speed; water: the lure's added "
                             "mass and the water drag on the robot; endurance: hours of varying commands")
    parser.add_argument("--hours", type=cliflags.simulated("h"), default=1.0, help="endurance: simulated hours (default 1)")
    cliflags.add_seed(parser, 0, "endurance: seed of the commands")
    cliflags.add_progress(parser)


def run(args) -> int:
    if args.what == "water":
        print("\n".join(water_side_effects()))
        return 0
    if args.what == "endurance":
        for k, v in endurance(args.hours, args.seed, cliflags.progress(args)).items():
            print(f"{k:<32} {v:.6g}" if isinstance(v, float) else f"{k:<32} {v}")
        return 0
    for v in (0.05, 0.2, 0.5):
        print(f"straight line at {v} m/s: speed / v = {straight_speed_ratio(v):.4f}")
        print(f"turn in place at +-{v} m/s: yaw rate / (2v/b) = {rotation_rate_ratio(v):.4f}")
    for v in (0.1, 0.25):
        sim, pred = steady_lag(v)
        print(f"steady lag at {v * 100:.0f} cm/s (water): {sim * 1e3:.3f} mm, force balance {pred * 1e3:.3f} mm "
              f"({(sim / pred - 1) * 100:+.1f} %)")
    slip, held, pred = breakaway(**DRY)
    print(f"breakaway, dry, steps of 0.05 m/s^2 toward 1 m/s: holds {held:.2f}, slips {slip:.2f} m/s^2; "
          f"predicted (step, force law + mass + friction) {pred:.2f} m/s^2 ({(slip / pred - 1) * 100:+.1f} %)")
    slip_w, held_w, _ = breakaway(target_speed=0.5)
    print(f"breakaway, water, steps toward 0.5 m/s: holds {held_w:.2f}, slips {slip_w:.2f} m/s^2")
    env = load(seed=0)
    ph = env.physics
    a_qs, rho = magnet.breakaway_acceleration(*ph.magnet_moments(), ph.magnet_gap(), ph.lure_friction(),
                                              ph.lure_mass(), ph.lure_net_weight())
    print(f"quasi-static breakaway (force law, no drag): {a_qs:.2f} m/s^2 at {rho * 1e3:.1f} mm offset; "
          f"capture radius {ph.capture_radius() * 1e3:.1f} mm")
    for v in (0.2, 0.35):
        held, lost = turning_limit(v)
        print(f"turning at {v} m/s (water): holds {held:.0f} rad/s ({v * held:.2f} m/s^2), "
              f"slips at {lost:.0f} rad/s ({v * lost:.2f} m/s^2)")
    capacity = a_qs * ph.lure_mass()
    env.reset()
    unit = np.array([1.0, 0.0])
    v_pred = float(next(v for v in np.arange(0.05, 2.0, 0.005) if model_drag(ph, v * unit) > capacity))
    print(f"fastest speed the lure follows (water, 1.75 m/s^2 ramp): {max_following_speed():.2f} m/s; "
          f"force balance (drag = peak hold): {v_pred:.2f} m/s")
    return 0
