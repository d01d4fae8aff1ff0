"""What lies between the twin and the controller on the real rig: the host→robot link and the loop's latency.

Two delays of BOBI's closed loop that the twin's environment alone does not have
(docs/facts.md, "Host to robot link and loop latency"):

* **the command link** (``command_delay``, seconds): a wheel command the host
  sends at time t reaches the robot's firmware at t + delay. On the real rig the
  interface node forwards the controller's latest command when its 65 Hz loop
  next spins (0–15 ms), the radio carries it, and the firmware reads its radio
  every 10 ms (0–10 ms). Here a command is handed to the firmware at its first
  100 Hz tick at or after its arrival (the firmware cannot act between ticks
  anyway), stamped with its arrival time (the watchdog counts from it).
* **the loop latency** (``pose_latency``, control cycles k): the controller acts
  on the poses of k camera frames ago (exposure, transfer, tracking, and the
  controller's own 30 Hz loop, which is not synchronised with the camera).
  Every observation the policy sees is k cycles old (before k frames exist, the
  first one); the episode's record keeps the true poses.

The defaults (0, 0) are the twin as it always was: no wrapper is installed and
every episode is bit for bit what it was. :class:`Link` wraps one
:class:`~lurebot_sim.controllers.firmware.Firmware`, :class:`BatchLink` the
batch's ``BatchFirmware``; both hand over the same commands at the same ticks,
so the single and batch paths stay equal. Command drops are not modelled
(the firmware counts them on the real robot, but no rate is published).
"""

from __future__ import annotations

import collections
import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from lurebot_sim.controllers.batch import check_finite_command
from lurebot_sim.tables import Bound, TableError, read_table

#: A command is due at a tick when the tick's time is within this of its arrival (as the firmware's own tick slack).
_SLACK = 1e-9


@dataclass(frozen=True)
class LinkConfig:
    """The link and latency of the closed loop (``[link]`` table of an experiment file).

    command_delay : s from the host's command to its arrival at the firmware (0 = at once).
    pose_latency : control cycles between a camera frame and the command computed from it (0 = the same cycle).
    """

    command_delay: float = 0.0
    pose_latency: int = 0

    def __post_init__(self):
        d = self.command_delay
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not math.isfinite(d) or d < 0:
            raise ValueError(f"link command_delay must be a finite number of seconds >= 0; got {d!r}")
        k = self.pose_latency
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            raise ValueError(f"link pose_latency must be an integer number of control cycles >= 0; got {k!r}")

    @property
    def is_identity(self) -> bool:
        """True when the loop is the twin's own (nothing to install)."""
        return self.command_delay == 0.0 and self.pose_latency == 0

    @classmethod
    def from_table(cls, table) -> "LinkConfig":
        """A :class:`LinkConfig` from a ``[link]`` table; raises :class:`TableError` naming the key and value."""
        values = read_table(table if table is not None else {}, TABLE_BOUNDS)
        try:
            return cls(**values)
        except ValueError as exc:
            raise TableError(next(iter(values), ""), str(exc)) from None

    def to_table(self) -> dict:
        return dataclasses.asdict(self)


#: The keys of ``[link]``, with their plausibility bounds and the reasons.
TABLE_BOUNDS = {
    "command_delay": Bound(float, 0.0, 0.1, "s", "BOBI forwards commands at 65 Hz (<= 15 ms) and the firmware reads "
                           "its radio every 10 ms; 0.1 s is the firmware's watchdog, beyond which a robot stops"),
    "pose_latency": Bound(int, 0, 6, "control cycles", "frame, tracking and the controller's 30 Hz loop take a few "
                          "frames; 6 cycles (0.2 s) is more than the DLI's own 0.12 s step"),
}


class Link:
    """A :class:`~lurebot_sim.controllers.firmware.Firmware` whose commands arrive ``delay`` seconds late.

    It takes the firmware's place for the task and the physics (same calls:
    ``reset``, ``command``, ``tick``, ``next_tick``; every other attribute is the
    firmware's): ``command`` queues, ``tick`` first hands over every command that
    has arrived, then ticks the firmware.
    """

    def __init__(self, firmware, delay: float):
        if not (isinstance(delay, (int, float)) and math.isfinite(delay) and delay >= 0):
            raise ValueError(f"link delay must be a finite number of seconds >= 0; got {delay!r}")
        self.firmware = firmware
        self.delay = float(delay)
        self.queue: collections.deque = collections.deque()

    def __getattr__(self, name):
        return getattr(self.__dict__["firmware"], name)

    @property
    def next_tick(self) -> float:
        return self.firmware.next_tick

    def reset(self, time: float = 0.0) -> None:
        self.queue.clear()
        self.firmware.reset(time)

    def command(self, left: float, right: float, time: float) -> None:
        left, right = float(left), float(right)
        if not (math.isfinite(left) and math.isfinite(right)):
            raise ValueError(f"wheel-speed command must be finite; got left={left!r}, right={right!r}")
        self.queue.append((float(time) + self.delay, left, right))

    def tick(self, time: float) -> tuple[float, float]:
        q = self.queue
        while q and q[0][0] <= time + _SLACK:
            arrival, left, right = q.popleft()
            self.firmware.command(left, right, time=arrival)
        return self.firmware.tick(time)


class BatchLink:
    """:class:`Link` for the batch's firmware: per robot a delay, commands queued with their masks."""

    def __init__(self, firmware, delays):
        delays = np.asarray(delays, dtype=float).reshape(-1)
        if delays.shape != (firmware.n,) or not np.all(np.isfinite(delays)) or np.any(delays < 0):
            raise ValueError(f"link delays must be {firmware.n} finite numbers of seconds >= 0; got {delays!r}")
        self.firmware = firmware
        self.delays = delays
        self.queue: list[list] = []  # [arrival (n,), left (n,), right (n,), pending mask (n,)]

    def __getattr__(self, name):
        return getattr(self.__dict__["firmware"], name)

    @property
    def next_tick(self):
        return self.firmware.next_tick

    def reset(self, time) -> None:
        self.queue = []
        self.firmware.reset(time)

    def command(self, left, right, time, mask=None) -> None:
        n = self.firmware.n
        m = np.ones(n, bool) if mask is None else np.asarray(mask, bool).copy()
        left = np.asarray(left, float).copy()
        right = np.asarray(right, float).copy()
        check_finite_command(left, right, m)
        arrival = np.broadcast_to(np.asarray(time, float), (n,)) + self.delays
        self.queue.append([arrival, left, right, m])

    def tick(self, time, due):
        t = np.broadcast_to(np.asarray(time, float), due.shape)
        for entry in self.queue:
            arrival, left, right, pending = entry
            now = pending & due & (arrival <= t + _SLACK)
            if now.any():
                self.firmware.command(left, right, arrival, mask=now)
                pending &= ~now
        self.queue = [e for e in self.queue if e[3].any()]
        return self.firmware.tick(time, due)


class PoseDelay:
    """The observations ``k`` control cycles old: ``push(x)`` stores the newest and returns the one to act on."""

    def __init__(self, k: int):
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            raise ValueError(f"pose latency must be an integer number of cycles >= 0; got {k!r}")
        self.k = k
        self.buffer: collections.deque = collections.deque(maxlen=k + 1)

    def reset(self) -> None:
        self.buffer.clear()

    def push(self, x):
        self.buffer.append(x)
        return self.buffer[0]
