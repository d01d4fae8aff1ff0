"""lurebot-sim: a MuJoCo digital twin of a biohybrid fish-robot experiment.

Public entry points are imported lazily so that analysis-only users never load
MuJoCo or torch, and so that ``MUJOCO_GL`` is set before MuJoCo's GL loads.
"""

from __future__ import annotations

import os

# Offscreen rendering on a headless CPU machine: EGL with Mesa's software
# renderer. Must be set before mujoco (or dm_control) is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

from lurebot_sim._lazy import lazy_exports  # noqa: E402  (after MUJOCO_GL is set)
from lurebot_sim._version import __version__  # noqa: E402

_EXPORTS = {
    "load": "lurebot_sim.task",
    "Trajectories": "lurebot_sim.trajectories",
    "read_trajectories": "lurebot_sim.trajectories",
    "write_trajectories": "lurebot_sim.trajectories",
    "hellinger": "lurebot_sim.analysis",
    "compare": "lurebot_sim.analysis",
}

__getattr__, __dir__, _names = lazy_exports("lurebot_sim", _EXPORTS, globals())
__all__ = _names + ["__version__"]
