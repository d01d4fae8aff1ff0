"""The magnetic coupling between the robot and the lure: two point dipoles, both pointing up.

The robot carries a magnet of moment ``m_r`` and the lure one of moment ``m_l``;
both are vertical (+z) point dipoles. The force on the lure's dipole at offset
``r = (x, y, z)`` from the robot's (``z > 0``: the lure is above) is the exact
dipole-dipole force

    F = C [ x (1 - 5 z²/r²),  y (1 - 5 z²/r²),  z (3 - 5 z²/r²) ],   C = 3 μ0 m_r m_l / (4 π r⁵)

so straight above the robot it is a pull ``-3 μ0 m_r m_l / (2 π h⁴)`` down onto
the floor; sideways it is restoring, rises linearly (stiffness ``2 F0 / h``),
peaks at an offset of ``0.389 h`` and changes sign at ``2 h``.

The law is written once, :func:`dipole_law` (compiled, on floats): the physics
substeps call it for every pair (:mod:`lurebot_sim.physics.plant`), and
:func:`dipole_force` applies it to arrays of offsets for analysis and
predictions. The remaining functions are the force-balance predictions the
validation compares the simulation against.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy import optimize

#: μ0 / 4π in T·m/A (SI, 2019 redefinition: 1.00000000055e-7).
MU0_OVER_4PI = 1.00000000055e-7

#: Horizontal offset, in units of the gap, where the lateral restoring force peaks:
#: the positive root of 4 u² - 27 u + 4 = 0 with u = (ρ/h)², from d/dρ F_x = 0.
PEAK_OFFSET_RATIO = math.sqrt((27.0 - math.sqrt(27.0**2 - 64.0)) / 8.0)


@njit(cache=True, nogil=True)
def dipole_law(k: float, dx: float, dy: float, dz: float) -> tuple[float, float, float]:
    """Force (N) on the upper dipole from the lower one; ``k = 3 μ0/(4π) m_r m_l``, offsets in metres."""
    r2 = dx * dx + dy * dy + dz * dz
    if r2 > 1e-12:
        inv = 1.0 / r2
        c = k * inv * inv / math.sqrt(r2)
        q = 5.0 * dz * dz * inv
        lateral = c * (1.0 - q)
        return lateral * dx, lateral * dy, c * dz * (3.0 - q)
    # Coincident dipoles only happen in a corrupted state; no force is the safe answer.
    return 0.0, 0.0, 0.0


@njit(cache=True, nogil=True)
def _dipole_rows(k, r, out):
    for i in range(r.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = dipole_law(k, r[i, 0], r[i, 1], r[i, 2])


def coupling_constant(moment_robot: float, moment_lure: float) -> float:
    """``k = 3 μ0/(4π) m_r m_l`` in N·m⁴ (the force is ``k`` times a pure geometry term)."""
    return 3.0 * MU0_OVER_4PI * float(moment_robot) * float(moment_lure)


def dipole_force(moment_robot: float, moment_lure: float, offset) -> np.ndarray:
    """Force (N) on the lure's dipole for offsets ``(..., 3)`` (lure minus robot magnet, metres).

    Examples
    --------
    >>> f = dipole_force(0.08, 0.08, [0.0, 0.0, 0.010])
    >>> round(float(f[2]), 3)   # straight above: pulled down with 3 μ0 m² / (2 π h⁴)
    -0.384
    """
    r = np.asarray(offset, dtype=float)
    if r.shape[-1] != 3:
        raise ValueError(f"offset must have a last axis of length 3; got shape {r.shape}")
    flat = np.ascontiguousarray(r.reshape(-1, 3))
    out = np.empty_like(flat)
    _dipole_rows(coupling_constant(moment_robot, moment_lure), flat, out)
    return out.reshape(r.shape)


def hold_down_force(moment_robot: float, moment_lure: float, gap: float) -> float:
    """Downward pull (N, positive) with the lure straight above the robot at vertical distance ``gap``."""
    _check_gap(gap)
    return 2.0 * coupling_constant(moment_robot, moment_lure) / gap**4


def lateral_force(moment_robot: float, moment_lure: float, gap: float, rho) -> np.ndarray:
    """Restoring force (N, positive = back toward the robot) at horizontal offset ``rho`` (m)."""
    rho = np.asarray(rho, dtype=float)
    f = dipole_force(moment_robot, moment_lure, np.stack([rho, np.zeros_like(rho), np.full_like(rho, gap)], -1))
    return -f[..., 0]


def normal_force(moment_robot: float, moment_lure: float, gap: float, rho, net_weight: float = 0.0) -> np.ndarray:
    """Force (N) pressing the lure on the floor at offset ``rho``: magnetic pull plus its net weight (≥ 0)."""
    rho = np.asarray(rho, dtype=float)
    f = dipole_force(moment_robot, moment_lure, np.stack([rho, np.zeros_like(rho), np.full_like(rho, gap)], -1))
    return np.maximum(net_weight - f[..., 2], 0.0)


def hold_peak_offset(gap: float) -> float:
    """Offset (m) of the restoring force's peak, the holding peak: inside it the lure sits on the stable branch.

    Not the capture radius (:func:`capture_radius`, where pull stops beating friction,
    the twin's criterion for a coupled lure), which lies further out.
    """
    _check_gap(gap)
    return PEAK_OFFSET_RATIO * gap


def capture_radius(moment_robot: float, moment_lure: float, gap: float, friction: float,
                   net_weight: float = 0.0) -> float:
    """Largest offset (m) at which the magnet's pull still beats floor friction (the lure can be moved).

    Beyond it a lure at rest stays where it is (it has slipped off); a robot that
    comes back within it drags the lure in again (re-capture). It is the far root
    of ``F_lat(ρ) = μ N(ρ)``, between the holding peak and ``2 gap`` where the
    lateral force changes sign.
    """
    _check_gap(gap)
    if moment_robot * moment_lure == 0.0:
        return 0.0
    rho = np.linspace(0.0, 2.0 * gap, 8001)[1:]
    net = lateral_force(moment_robot, moment_lure, gap, rho) - friction * normal_force(
        moment_robot, moment_lure, gap, rho, net_weight)
    if not np.any(net > 0):
        return 0.0
    last = int(np.nonzero(net > 0)[0][-1])
    if last == rho.size - 1:
        return float(rho[-1])

    def f(r):
        return float(lateral_force(moment_robot, moment_lure, gap, r)
                     - friction * normal_force(moment_robot, moment_lure, gap, r, net_weight))

    return float(optimize.brentq(f, rho[last], rho[last + 1], xtol=1e-12))


def steady_lag(moment_robot: float, moment_lure: float, gap: float, friction: float,
               net_weight: float = 0.0, drag: float = 0.0) -> float:
    """Offset (m) at which the magnet balances sliding friction and drag for a lure moving at constant velocity.

    Solves ``F_lat(ρ) = μ N(ρ) + drag`` on the stable branch ``0 < ρ < hold_peak_offset(gap)``.
    Raises ValueError if the magnet cannot hold the lure at that load.
    """
    rho_c = hold_peak_offset(gap)

    def excess(rho):
        return float(lateral_force(moment_robot, moment_lure, gap, rho)
                     - friction * normal_force(moment_robot, moment_lure, gap, rho, net_weight) - drag)

    if excess(rho_c) <= 0.0:
        raise ValueError(
            f"the magnet cannot hold the lure: peak restoring force minus friction is {excess(rho_c):.3g} N "
            f"at drag {drag:.3g} N (gap {gap}, friction {friction})")
    if excess(0.0) >= 0.0:
        return 0.0
    return float(optimize.brentq(excess, 0.0, rho_c, xtol=1e-12))


def breakaway_acceleration(moment_robot: float, moment_lure: float, gap: float, friction: float,
                           lure_mass: float, net_weight: float = 0.0, drag: float = 0.0) -> tuple[float, float]:
    """Quasi-static breakaway: the largest acceleration (m/s²) the magnet can impose on the lure.

    ``max_ρ [F_lat(ρ) - μ N(ρ) - drag] / m``; returns ``(acceleration, offset at which it is reached)``.
    """
    if not lure_mass > 0:
        raise ValueError(f"lure_mass must be > 0 kg; got {lure_mass!r}")
    rho = np.linspace(0.0, 2.0 * gap, 4001)
    net = lateral_force(moment_robot, moment_lure, gap, rho) - friction * normal_force(
        moment_robot, moment_lure, gap, rho, net_weight)
    i = int(np.argmax(net))
    res = optimize.minimize_scalar(
        lambda r: -float(lateral_force(moment_robot, moment_lure, gap, r)
                         - friction * normal_force(moment_robot, moment_lure, gap, r, net_weight)),
        bounds=(rho[max(i - 1, 0)], rho[min(i + 1, rho.size - 1)]), method="bounded",
        options={"xatol": 1e-12})
    return (-float(res.fun) - drag) / lure_mass, float(res.x)


def step_breakaway_acceleration(moment_robot: float, moment_lure: float, gap: float, friction: float,
                                lure_mass: float, net_weight: float = 0.0) -> float:
    """Breakaway under a sudden step of robot acceleration from rest (m/s²), dry (no drag).

    The firmware's ramp switches acceleration on at once, so the lure does not
    settle at its quasi-static lag: it sticks (static friction) until the magnet
    overcomes friction at the lag ``ρ0``, then overshoots. In the robot's frame
    its kinetic energy is ``G(ρ) = m a ρ + ∫_ρ0^ρ [μ N - F_lat] dρ'``: the lure
    turns back if ``G`` returns to zero while the restoring force still wins, and
    slips off if ``G`` stays positive past the holding peak. Returns the smallest
    such ``a`` (bisection), always below :func:`breakaway_acceleration`.
    """
    a_qs, rho_peak = breakaway_acceleration(moment_robot, moment_lure, gap, friction, lure_mass, net_weight)
    rho0 = steady_lag(moment_robot, moment_lure, gap, friction, net_weight)
    rho = np.linspace(rho0, 2.0 * gap, 20001)
    resist = friction * normal_force(moment_robot, moment_lure, gap, rho, net_weight) - lateral_force(
        moment_robot, moment_lure, gap, rho)
    # cumulative trapezoid of the magnet-minus-friction work from rho0
    work = np.concatenate([[0.0], np.cumsum(0.5 * (resist[1:] + resist[:-1]) * np.diff(rho))])

    def slips(a):
        g = lure_mass * a * rho + work
        f = lure_mass * a + resist  # net force pushing the lag up
        # where the force turns outward again past the holding peak (or the end of the grid)
        back = np.nonzero((rho > rho_peak) & (f >= 0.0))[0]
        end = back[0] if back.size else rho.size
        return not np.any(g[1:end] <= 0.0)

    lo, hi = 0.0, a_qs
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if slips(mid):
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def _check_gap(gap: float) -> None:
    if not (np.isfinite(gap) and gap > 0):
        raise ValueError(f"magnet gap must be a positive number of metres; got {gap!r}")
