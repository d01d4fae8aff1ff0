"""The biohybrid-pair task: one LureBot-driven lure and one virtual fish in the tank, as a dm_control environment.

An episode starts with the robot somewhere under the tank and the lure resting
over its magnet; each 30 Hz control step takes the two wheel-speed commands
(m/s), hands them to the robot's firmware (which ramps the wheels at 100 Hz
inside the physics substeps), advances the virtual fish while it watches the
lure, and reports the poses. Reward is 0: the twin measures, it does not train.
"""

from __future__ import annotations

import collections
import math

import numpy as np
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from lurebot_sim.controllers.firmware import OVERRIDE_NAMES as FIRMWARE_OVERRIDES
from lurebot_sim.controllers.firmware import Firmware, FirmwareConfig
from lurebot_sim.agents import AgentState, FishDriver
from lurebot_sim.physics import scene
from lurebot_sim.physics.physics import Physics

#: Control (camera) period, s (BOBI: 30 Hz top and bottom cameras).
CONTROL_TIMESTEP = scene.CONTROL_TIMESTEP
#: Default episode length, s.
DEFAULT_TIME_LIMIT = 60.0
#: Where the fish waits, (x, y, heading), when no fish model drives it: the mocap body's pose in fish.xml.
PARKED = "model"
#: Random initial robot positions are drawn uniformly in a disc of this radius (m), well inside the tank.
INITIAL_RADIUS = 0.18
#: A lure counts as lifted off the floor above this height (m) over its resting height.
LIFT_THRESHOLD = 0.001

#: What :meth:`BiohybridPair.record` gives for each sample of an episode record: name -> shape.
RECORD_SHAPES = {
    "lure_robot_offset": (2,),     # lure - magnet (horizontal), m
    "lure_robot_distance": (),     # |lure - magnet|, m
    "coupled": (),                 # 1 while the magnet holds the lure
    "slipped": (),                 # 1 on the sample before the step where the lure broke away
    "recaptured": (),              # 1 on the sample before the step where the magnet caught it again
}

TASK_OPTIONS = ("time_limit", "fish_driver", "initial_robot_pose", "initial_lure_pose", "parked_fish_pose")


def load(seed=None, **overrides) -> control.Environment:
    """The twin of a biohybrid pair as a ``dm_control.rl.control.Environment``.

    Parameters
    ----------
    seed : int or None
        Seeds every random choice of the task (initial poses, the fish model's
        generator). The same seed gives the same trajectory, bit for bit. A
        non-negative int; ``-1``, floats and bools raise ValueError naming ``seed``.
        Seeding through dm_control's ``task.random`` (a new ``RandomState``
        installed before ``reset``, as Gymnasium's ``reset(seed=s)`` through shimmy
        does) reseeds the episode generator from it, so that path reproduces
        episodes too.
    **overrides
        Physical parameters by name (``lurebot_sim.physics.PARAMETERS``, e.g.
        ``magnet_gap=0.018``, ``lure_friction=0.2``), firmware constants
        (``max_acceleration``, ``firmware_rate``, ``speed_cap``, ``wheel_deadband``,
        ``watchdog_timeout``) and task options: ``time_limit`` (s, default 60;
        ``float('inf')`` for none), ``fish_driver`` (a
        :class:`lurebot_sim.agents.FishDriver`), ``initial_robot_pose`` /
        ``initial_lure_pose`` ((x, y, yaw); default: robot random, lure over its
        magnet) and ``parked_fish_pose`` ((x, y, heading) used without a driver).
        Unknown names or out-of-range values raise ValueError naming them.

    Examples
    --------
    >>> import lurebot_sim
    >>> env = lurebot_sim.load(seed=0, magnet_gap=0.018)
    >>> ts = env.reset()
    >>> ts = env.step([0.1, 0.1])
    >>> sorted(ts.observation)
    ['fish_pose', 'fish_velocity', 'lure_pose', 'lure_velocity', 'robot_pose']
    """
    options = {k: overrides.pop(k) for k in list(overrides) if k in TASK_OPTIONS}
    firmware_values = {FIRMWARE_OVERRIDES[k]: overrides.pop(k) for k in list(overrides) if k in FIRMWARE_OVERRIDES}
    unknown = sorted(set(overrides) - set(scene.PARAMETERS))
    if unknown:
        raise ValueError(f"unknown override(s) {unknown}; known: physical {sorted(scene.PARAMETERS)}, "
                         f"firmware {sorted(FIRMWARE_OVERRIDES)}, task {list(TASK_OPTIONS)}")
    firmware = FirmwareConfig(**firmware_values)
    time_limit = options.pop("time_limit", DEFAULT_TIME_LIMIT)
    if isinstance(time_limit, bool) or not isinstance(time_limit, (int, float)) or not time_limit > 0:
        raise ValueError(f"time_limit must be a positive number of seconds (or inf); got {time_limit!r}")
    # Build everything that can fail before anything is handed out.
    task = BiohybridPair(firmware=firmware, random=seed, **options)
    physics = Physics.from_overrides(**overrides)
    if firmware.rate_hz > 1.0 / physics.timestep() + 1e-9:
        raise ValueError(f"firmware_rate {firmware.rate_hz} Hz is faster than the physics "
                         f"({1.0 / physics.timestep():.0f} Hz)")
    n_sub_steps = int(round(CONTROL_TIMESTEP / physics.timestep()))
    return control.Environment(physics, task, time_limit=float(time_limit), n_sub_steps=n_sub_steps)


def _pose(name, value, length=3):
    if value is None:
        return None
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (x, y, yaw) in metres and radians; got {value!r}") from None
    if arr.shape != (length,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be {length} finite numbers (x, y, yaw); got {value!r}")
    return tuple(float(v) for v in arr)


class BiohybridPair(base.Task):
    """A lure dragged by the LureBot, and one virtual fish, in the circular tank."""

    def __init__(self, firmware: FirmwareConfig | None = None, fish_driver: FishDriver | None = None,
                 initial_robot_pose=None, initial_lure_pose=None, parked_fish_pose=None, random=None):
        if fish_driver is not None and not isinstance(fish_driver, FishDriver):
            raise ValueError(f"fish_driver must implement lurebot_sim.agents.FishDriver "
                             f"(reset, advance); got {fish_driver!r}")
        self._initial_robot = _pose("initial_robot_pose", initial_robot_pose)
        self._initial_lure = _pose("initial_lure_pose", initial_lure_pose)
        self._parked = _pose("parked_fish_pose", parked_fish_pose)
        for name, pose in (("initial_robot_pose", self._initial_robot), ("initial_lure_pose", self._initial_lure),
                           ("parked_fish_pose", self._parked)):
            if pose is not None and math.hypot(pose[0], pose[1]) > scene.TANK_RADIUS:
                raise ValueError(f"{name} {pose} lies outside the tank (radius {scene.TANK_RADIUS} m)")
        if isinstance(random, np.random.RandomState):
            # dm_control's convention: the task's randomness handed in as a RandomState.
            super().__init__(random=random)
            self._adopt_random()
        else:
            if isinstance(random, bool) or (random is not None and not isinstance(random, (int, np.integer))):
                raise ValueError(f"seed must be an int or None; got {random!r}")
            if random is not None and random < 0:
                raise ValueError(f"seed must be a non-negative int or None; got {random!r}")
            # One generator for everything random in the episode. seed=s gives default_rng(s), as it
            # always has, and a RandomState drawn from it becomes dm_control's task.random.
            self.rng = np.random.default_rng(random)
            super().__init__(random=np.random.RandomState(self.rng.integers(2**31)))
            self._random_seen = self._random
        self.firmware = Firmware(firmware)
        self.fish_driver = fish_driver
        self._counts = collections.Counter()
        self._coupled = True
        self.slipped = self.recaptured = False

    # -- dm_control Task -----------------------------------------------------------------------

    def _adopt_random(self) -> None:
        """Reseed the episode generator from dm_control's ``task.random`` (a new RandomState was installed)."""
        self.rng = np.random.default_rng(self._random.randint(0, 2**32, size=4, dtype=np.uint64))
        self._random_seen = self._random

    def initialize_episode(self, physics: Physics) -> None:
        if self._random is not self._random_seen:
            # Someone seeded the task through dm_control's task.random (Gymnasium's reset(seed=...) through
            # shimmy does): the episode follows that state. Without it the generator runs on, episode after episode.
            self._adopt_random()
        if self._initial_robot is not None:
            rx, ry, ryaw = self._initial_robot
        else:
            r = INITIAL_RADIUS * math.sqrt(self.rng.uniform())
            a = self.rng.uniform(-math.pi, math.pi)
            rx, ry, ryaw = r * math.cos(a), r * math.sin(a), float(self.rng.uniform(-math.pi, math.pi))
        physics.set_robot_pose(rx, ry, ryaw)
        if self._initial_lure is not None:
            lx, ly, lyaw = self._initial_lure
        else:
            # Lure heading the robot's way with its magnet straight over the robot's.
            lyaw = ryaw
            lx, ly = physics.lure_centre_over_robot(lyaw)
        physics.set_lure_pose(lx, ly, lyaw)
        physics.set_wheel_setpoints(0.0, 0.0)
        physics.data.xfrc_applied[:] = 0.0
        self.firmware.reset(time=physics.time())
        physics.attach_firmware(self.firmware)
        self._counts = collections.Counter()
        physics.forward()
        self._coupled = physics.lure_coupled()
        self.slipped = self.recaptured = False
        if self.fish_driver is not None:
            state = self.fish_driver.reset(self.rng, self.lure_state(physics), time=physics.time())
            physics.set_fish_state(state, kick_age=self._kick_age(physics.time()), restart=True)
        elif self._parked is not None:
            x, y, h = self._parked
            physics.set_fish_state(AgentState(np.array([x, y]), np.zeros(2), h), restart=True)

    def before_step(self, action, physics: Physics) -> None:
        a = action if isinstance(action, np.ndarray) and action.dtype == np.float64 else np.asarray(action, dtype=float)
        if a.shape != (2,):
            raise ValueError(f"action must be [left, right] wheel speeds in m/s, shape (2,); got shape {a.shape}")
        left, right = a.tolist()
        if not (math.isfinite(left) and math.isfinite(right)):
            raise ValueError(f"action must be finite; got {[left, right]}")
        t = physics.data.ptr.time
        self.firmware.command(left, right, time=t)
        if self.fish_driver is not None:
            # The fish moves over the coming control period seeing the lure as it is now.
            state = self.fish_driver.advance(t + CONTROL_TIMESTEP, self.lure_state(physics))
            physics.set_fish_state(state, kick_age=self._kick_age(t + CONTROL_TIMESTEP))

    def _kick_age(self, time: float) -> float | None:
        """Seconds since the fish's last kick (it bends the drawn body), if its driver says when it kicked."""
        last = getattr(self.fish_driver, "last_kick_time", None)
        return None if last is None else time - float(last)

    def after_step(self, physics: Physics) -> None:
        coupled = physics.lure_coupled()
        # This step's events, for the record (the counts below are the episode's one tally of them).
        self.slipped = self._coupled and not coupled
        self.recaptured = coupled and not self._coupled
        if coupled != self._coupled:
            self._counts["slips" if self._coupled else "recaptures"] += 1
        self._coupled = coupled
        if physics.lure_height() > LIFT_THRESHOLD:
            self._counts["lure_lifted_steps"] += 1

    def action_spec(self, physics: Physics) -> specs.BoundedArray:
        cap = self.firmware.config.speed_cap
        return specs.BoundedArray((2,), np.float64, minimum=[-cap, -cap], maximum=[cap, cap],
                                  name="wheel_speeds")

    def get_observation(self, physics: Physics) -> collections.OrderedDict:
        return physics.observation()

    def get_reward(self, physics: Physics) -> float:
        return 0.0

    # -- what the runner records ---------------------------------------------------------------

    @staticmethod
    def lure_state(physics: Physics) -> AgentState:
        """The lure as a fish sees it: position, velocity, heading of motion (body yaw when still)."""
        x, y, yaw, vx, vy = physics.lure_planar_state()
        heading = math.atan2(vy, vx) if math.hypot(vx, vy) > 1e-3 else yaw
        return AgentState(np.array([x, y]), np.array([vx, vy]), heading)

    def record(self, physics: Physics) -> dict:
        """The physics side of one sample of the episode record (:data:`RECORD_SHAPES`; SI units).

        ``slipped`` / ``recaptured`` are 0 here: a slip belongs to the sample
        recorded before the step in which it happened (see :attr:`slipped`).
        """
        off = physics.lure_robot_offset()
        return {"lure_robot_offset": off[:2], "lure_robot_distance": math.hypot(off[0], off[1]),
                "coupled": float(self._coupled), "slipped": 0.0, "recaptured": 0.0}

    def diagnostics(self, physics: Physics) -> dict:
        """Physics-side quantities of the current step (SI units): the episode record's and more."""
        off = physics.lure_robot_offset()
        return {
            **self.record(physics),
            "lure_offset": off,
            "lure_offset_norm": float(np.hypot(*off)),
            "coupled": bool(self._coupled),
            "magnet_force": physics.magnet_force(),
            "wheel_speeds": physics.wheel_speeds(),
            "wheel_setpoints": physics.wheel_setpoints(),
            "wheel_commands": np.array(self.firmware.targets),
            "lure_height": physics.lure_height(),
            "lure_kinetic_energy": physics.lure_kinetic_energy(),
            "slips": int(self._counts["slips"]),  # running totals of the episode
            "recaptures": int(self._counts["recaptures"]),
        }

    def counts(self) -> dict:
        """Counts of every event the episode's numbers should be read with (clips, stops, slips)."""
        out = {"slips": 0, "recaptures": 0, "lure_lifted_steps": 0}
        out.update(self._counts)
        out.update({f"firmware_{k}": v for k, v in self.firmware.counts.items()})
        return out
