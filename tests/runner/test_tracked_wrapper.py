"""Perception as an environment wrapper: one tracked frame per control step, in order, and the true observation kept."""

from __future__ import annotations

import dm_env
import numpy as np

from lurebot_sim.perception.wrapper import TrackedEnvironment


class Counter:
    """A stand-in environment: the observation is the step count, so a frame shows which state it saw."""

    def __init__(self):
        self.n = 0
        self.physics = "physics"

    def reset(self):
        self.n = 0
        return dm_env.restart({"state": np.array([0.0])})

    def step(self, action):
        self.n += 1
        return dm_env.transition(0.0, {"state": np.array([float(self.n)])})

    def control_timestep(self):
        return 0.5


class Observer:
    def __init__(self, env):
        self.env, self.seen, self.closed = env, [], False

    def __call__(self, ts):
        assert ts.observation["state"][0] == self.env.n  # rendered at the state the time step reports
        self.seen.append(self.env.n)
        return {"state": ts.observation["state"] + 100.0}

    @property
    def counts(self):
        return {"frames": len(self.seen)}

    def close(self):
        self.closed = True


def test_every_step_is_tracked_once_in_order_and_the_last_only_if_read():
    inner = Counter()
    obs = Observer(inner)
    env = TrackedEnvironment(inner, observer=obs)
    ts = env.reset()
    assert obs.seen == []                          # nothing rendered until read or stepped past
    ts = env.step([0.0])                           # the reset frame was tracked before the state moved on
    assert obs.seen == [0]
    assert ts.observation["state"][0] == 101.0     # what the tracker reported
    assert ts.observation.truth["state"][0] == 1.0  # what the twin knew
    ts = env.step([0.0])
    ts = env.step([0.0])                           # frame 2 was never read: still tracked, in its turn
    assert obs.seen == [0, 1, 2]
    assert env.counts == {"frames": 3}             # the last time step, never read, costs no frame
    # the wrapped environment's own attributes stay reachable
    assert env.physics == "physics" and env.control_timestep() == 0.5
    env.close()
    assert obs.closed


class Commanded(Observer):
    """An observer whose estimator predicts the robot from its commands."""

    def __init__(self, env):
        super().__init__(env)
        self.commands = []

    def command(self, left, right):
        self.commands.append((self.env.n, left, right))


def test_a_pairs_wheel_commands_reach_the_observer_after_its_frame_and_before_the_twin_moves():
    inner = Counter()
    obs = Commanded(inner)
    env = TrackedEnvironment(inner, observer=obs)
    env.reset()
    env.step(np.array([[0.1, 0.2]]))
    env.step([0.3, -0.1])
    # each command is told at the state its frame saw (the frame first), before the step it drives
    assert obs.commands == [(0, 0.1, 0.2), (1, 0.3, -0.1)] and obs.seen == [0, 1]
