"""Physics.step reports a MuJoCo warning raised during a control step exactly as dm_control's check does."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from dm_control.rl import control

import lurebot_sim


def _blow_up(env):
    # A velocity MuJoCo refuses (mjWARN_BADQVEL): it resets the state and counts the warning.
    env.physics.data.qvel[env.physics.lure_dof()] = 1e12


def test_a_warning_in_a_step_raises_physics_error_naming_it():
    env = lurebot_sim.load(seed=0, time_limit=float("inf"))
    env.reset()
    env.step([0.1, 0.1])
    _blow_up(env)
    with pytest.raises(control.PhysicsError, match="mjWARN_BADQVEL"):
        env.step([0.1, 0.1])


def test_no_warning_no_error_and_suppression_is_honoured():
    env = lurebot_sim.load(seed=0, time_limit=float("inf"))
    env.reset()
    for _ in range(10):
        env.step([0.1, 0.12])
    w = env.physics.data.ptr.warning
    assert all(w[i].number == 0 for i in range(len(w)))
    _blow_up(env)
    with env.physics.suppress_physics_errors():
        env.physics.step(10)                       # logged by dm_control, not raised
    assert env.physics.data.ptr.warning[int(mujoco.mjtWarning.mjWARN_BADQVEL)].number >= 1
    before = np.array([w[i].number for i in range(len(w))])
    env.physics.step(10)                           # no new warning: nothing raised
    after = np.array([w[i].number for i in range(len(w))])
    assert (after == before).all()
