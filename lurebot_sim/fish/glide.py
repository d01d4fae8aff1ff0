"""The glide of a burst-and-coast fish between two kicks, compiled once for every path that evaluates it.

After a kick at t0 from (x0, y0) with heading phi and peak speed v, the fish
glides in a straight line while its speed decays with time constant tau0
(Calovi et al. 2018; docs/fish.md): at time t, dt = t - t0,

    speed(t) = v e^(-dt / tau0),   position(t) = (x0, y0) + v tau0 (1 - e^(-dt / tau0)) (cos phi, sin phi).

The kick loop of the fish simulator, the stepping fish of the twin and the
glides sampled on a time grid all call :func:`glide` (the model's units: cm, s,
rad), with the C library's ``exp``, ``cos`` and ``sin``, as Python's ``math``
and numpy's float64 loops on this CPU do.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def glide(dt, x0, y0, phi, v, tau0):
    """(x, y, speed) ``dt`` seconds into a glide from (x0, y0) at heading ``phi`` and peak speed ``v``."""
    decay = math.exp(-dt / tau0)
    s = v * tau0 * (1.0 - decay)
    return x0 + s * math.cos(phi), y0 + s * math.sin(phi), v * decay


@njit(cache=True, nogil=True)
def _glides(dt, x0, y0, phi, v, tau0, x, y, speed):
    for k in range(dt.shape[0]):
        x[k], y[k], speed[k] = glide(dt[k], x0[k], y0[k], phi[k], v[k], tau0)


def glides(dt, x0, y0, phi, v, tau0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`glide` for arrays of glides (each its own dt, start, heading and peak speed)."""
    args = [np.ascontiguousarray(a, dtype=float) for a in (dt, x0, y0, phi, v)]
    x, y, speed = (np.empty(args[0].shape) for _ in range(3))
    _glides(*args, float(tau0), x, y, speed)
    return x, y, speed


def glide_length(v, tau, tau0: float) -> np.ndarray:
    """Distance covered by glides of peak speed ``v`` lasting ``tau`` (cm): :func:`glide` at their end."""
    v = np.asarray(v, dtype=float)
    zero = np.zeros_like(v)
    x, _, _ = glides(tau, zero, zero, zero, v, tau0)
    return x
