"""Perception as an environment wrapper: the twin as an agent sees it through the cameras and the tracker.

:class:`TrackedEnvironment` wraps a ``dm_env`` environment of the twin (the shape
of ``dm_control.suite.wrappers.pixels``): ``reset`` and ``step`` return the
wrapped environment's time steps with the observation replaced by what the
tracker reported (:class:`~lurebot_sim.perception.pipeline.TrackedObserver`:
both cameras rendered, tracked, delayed by the pipeline's latency). An episode
with perception in the loop is therefore the same loop as one without:

    env = TrackedEnvironment(lurebot_sim.load(seed=0))
    ts = env.reset()
    while ...:
        ts = env.step(policy(ts))

A frame is rendered and tracked when its observation is first read, and in any
case before the twin moves on (so every control step gives the tracker one
frame, in order, whether or not the agent looked at it); a time step that is
never read and never followed by another step (the last one of an episode) is
not rendered. The true observation stays available as :attr:`TrackedObservation.truth`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import dm_env
import numpy as np

from lurebot_sim.perception.pipeline import TrackedObserver


class TrackedObservation(Mapping):
    """The tracker's observation of one time step, computed on first access (keys of the environment's)."""

    def __init__(self, observer: TrackedObserver, timestep: dm_env.TimeStep):
        self._observer = observer
        self._timestep = timestep
        self._value: Mapping[str, Any] | None = None

    @property
    def truth(self) -> Mapping[str, Any]:
        """What the twin's own observation was (ground truth)."""
        return self._timestep.observation

    def resolve(self) -> Mapping[str, Any]:
        if self._value is None:
            self._value = self._observer(self._timestep)
        return self._value

    def __getitem__(self, key):
        return self.resolve()[key]

    def __iter__(self):
        return iter(self.resolve())

    def __len__(self):
        return len(self.resolve())


class TrackedEnvironment(dm_env.Environment):
    """A twin environment whose observations come from the rendered cameras through the tracker.

    ``observer``: a ready :class:`TrackedObserver` of ``env``; otherwise one is
    built from ``observer_kwargs`` (``camera_noise``, ``blur``, ``distortion``,
    ``latency_frames``, ``calibration``, ``tracker``, ``background``, ``seed``, ``look``,
    ``estimator``, ``estimator_settings``).
    Attributes the wrapper does not define (``physics``, ``task``,
    ``control_timestep``...) are the wrapped environment's.
    """

    def __init__(self, env, observer: TrackedObserver | None = None, **observer_kwargs):
        self._env = env
        self.observer = observer if observer is not None else TrackedObserver(env, **observer_kwargs)
        self._pending: TrackedObservation | None = None

    def _wrap(self, timestep: dm_env.TimeStep) -> dm_env.TimeStep:
        self._pending = TrackedObservation(self.observer, timestep)
        return timestep._replace(observation=self._pending)

    def _settle(self) -> None:
        # The frame of the current state is tracked before the state changes.
        if self._pending is not None:
            self._pending.resolve()

    def reset(self) -> dm_env.TimeStep:
        self._pending = None
        return self._wrap(self._env.reset())

    def step(self, action) -> dm_env.TimeStep:
        self._settle()
        command = getattr(self.observer, "command", None)
        wheels = np.asarray(action, float)
        if command is not None and wheels.size == 2:  # one pair's wheels: its estimator is told them as sent
            command(*wheels.reshape(2).tolist())
        return self._wrap(self._env.step(action))

    def observation_spec(self):
        return self._env.observation_spec()

    def action_spec(self):
        return self._env.action_spec()

    @property
    def counts(self) -> dict[str, int]:
        """The tracker's and cameras' counters (frames, fallbacks, lost tracks...)."""
        return self.observer.counts

    def close(self) -> None:
        """Free the renderers' GL contexts (the wrapped environment stays usable, its counters readable)."""
        self.observer.close()

    def __getattr__(self, name: str):
        if name.startswith("__") or name == "_env":
            raise AttributeError(name)
        return getattr(self._env, name)
