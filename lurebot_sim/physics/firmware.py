"""The LureBots' on-board firmware: what a robot does with a wheel-speed command, for any number of robots.

The real robot has stepper motors and no encoders, so the wheel speed *is* the
firmware's ramped set-point. Each tick (100 Hz) every wheel's speed moves toward
its latest command by at most ``max_acceleration / rate_hz``; commands are capped
at ``speed_cap``; a ramped speed under ``deadband`` stops the wheel; when no
command has arrived for ``watchdog_timeout`` the motors stop. Numbers from the
BOBI LureBot firmware (lurebot_low_control), see docs/facts.md, "Tank, cameras and LureBot".

It is the robot's own code, so it belongs to the plant: it runs inside the
physics substeps (:mod:`lurebot_sim.physics.plant`), between the host's 30 Hz
commands. :class:`Firmware` holds the state of ``n`` robots in matrices that the
compiled law (:func:`tick_one`, :func:`command_one` and their loops) changes in
place; the single twin's robots and a batch's robots run the same law.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numba import njit

from lurebot_sim.tables import Table, TableError, value

#: Rows of :class:`Firmware`'s state matrix.
LEFT, RIGHT, RAMP_LEFT, RAMP_RIGHT, TARGET_LEFT, TARGET_RIGHT, LAST_COMMAND, NEXT_TICK = range(8)
STATE_ROWS = 8
#: Rows of its constants: tick period (s), ramp step per tick (m/s), deadband (m/s), watchdog timeout + 1e-9 (s),
#: speed cap (m/s).
TICK, STEP, DEADBAND, TIMEOUT, CAP = range(5)
CONST_ROWS = 5
#: Its counters, one row each, in this order.
COUNT_KEYS = ("commands", "capped_commands", "ticks", "deadband_commands", "deadband_ticks", "watchdog_stops")
C_COMMANDS, C_CAPPED, C_TICKS, C_DEADBAND_COMMANDS, C_DEADBAND_TICKS, C_WATCHDOG = range(len(COUNT_KEYS))
#: A tick is due when the time reaches it less this slack.
TICK_SLACK = 1e-9


@dataclass(frozen=True)
class FirmwareConfig(Table):
    """The firmware's constants (SI units), with their plausibility bounds; ``[physics]`` and
    ``lurebot_sim.load`` set them by the names ``firmware_rate``, ``max_acceleration``, ``speed_cap``,
    ``wheel_deadband``, ``watchdog_timeout``.

    rate_hz : ramp update rate (100 Hz).
    max_acceleration : per-wheel ramp limit, m/s² (1.75; the host side asks 1.0).
    speed_cap : per-wheel speed limit, m/s (1.0).
    deadband : a ramped speed below this stops the wheel, m/s (0.005).
    watchdog_timeout : no command for this long stops the motors, s (0.1).
    """

    rate_hz: float = value(100.0, 0.0, 6000.0, "Hz", "no faster than the finest physics rate", lo_open=True,
                           key="firmware_rate")
    max_acceleration: float = value(1.75, 0.0, 9.81, "m/s^2", "a wheel cannot push the robot harder than friction "
                                    "allows, mu g with mu <= 1", lo_open=True)
    speed_cap: float = value(1.0, 0.0, 2.0, "m/s", "eight tank diameters a second; BOBI's firmware caps at 1 m/s",
                             lo_open=True)
    deadband: float = value(0.005, 0.0, 0.1, "m/s", "a stop below 10 cm/s would stop the lure most of the time",
                            key="wheel_deadband")
    watchdog_timeout: float = value(0.1, 0.0, 10.0, "s", "the robot would run blind for longer than 300 commands",
                                    lo_open=True)

    def __post_init__(self):
        super().__post_init__()
        if self.deadband >= self.speed_cap:
            raise TableError("deadband", f"must be below speed_cap = {self.speed_cap}; got {self.deadband!r}")

    @property
    def tick(self) -> float:
        """Seconds between ramp updates."""
        return 1.0 / self.rate_hz


# -- the law ---------------------------------------------------------------------------------------------

@njit(cache=True, nogil=True)
def ramp(speed, target, step):
    """One wheel's ramp: its speed moved towards ``target`` by at most ``step`` (the firmware's tick, and the
    estimator's prediction of the robot from its commands, :mod:`lurebot_sim.perception.estimator`)."""
    up = speed + step
    down = speed - step
    if target > up:
        return up
    if target < down:
        return down
    return target


@njit(cache=True, nogil=True)
def tick_one(i, t, s, tripped, c, counts):
    """One ramp update of robot ``i`` at time ``t`` (its column of the state ``s`` changed in place)."""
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
    rl = ramp(s[RAMP_LEFT, i], s[TARGET_LEFT, i], step)
    rr = ramp(s[RAMP_RIGHT, i], s[TARGET_RIGHT, i], step)
    s[RAMP_LEFT, i] = rl
    s[RAMP_RIGHT, i] = rr
    # The ramp passes through zero in steps smaller than the deadband (low max_acceleration): the stepper
    # cannot run this slowly and stands while the ramp goes on.
    zl = rl != 0.0 and -db < rl and rl < db
    zr = rr != 0.0 and -db < rr and rr < db
    counts[C_DEADBAND_TICKS, i] += int(zl) + int(zr)
    s[LEFT, i] = 0.0 if zl else rl
    s[RIGHT, i] = 0.0 if zr else rr


@njit(cache=True, nogil=True)
def command_one(i, lv, rv, time, s, tripped, c, counts):
    """A host command (m/s) reaches robot ``i`` at ``time``: capped, deadbanded, counted (values finite)."""
    cap, d = c[CAP, i], c[DEADBAND, i]
    counts[C_COMMANDS, i] += 1
    cl = lv > cap or lv < -cap
    cr = rv > cap or rv < -cap
    if cl:
        lv = math.copysign(cap, lv)
    if cr:
        rv = math.copysign(cap, rv)
    if cl or cr:
        counts[C_CAPPED, i] += 1
    inl = -d < lv and lv < d
    inr = -d < rv and rv < d
    if (lv != 0.0 and inl) or (rv != 0.0 and inr):
        # The stepper cannot run this slowly: a command under the deadband means stop.
        counts[C_DEADBAND_COMMANDS, i] += 1
        if inl:
            lv = 0.0
        if inr:
            rv = 0.0
    s[TARGET_LEFT, i] = lv
    s[TARGET_RIGHT, i] = rv
    s[LAST_COMMAND, i] = time
    tripped[i] = False


@njit(cache=True, nogil=True)
def _command(mask, left, right, time, s, tripped, c, counts):
    """:func:`command_one` for the robots in ``mask``; False, changing nothing, if one of their values is not finite."""
    n = left.shape[0]
    for i in range(n):
        if mask[i] and not (math.isfinite(left[i]) and math.isfinite(right[i])):
            return False
    for i in range(n):
        if mask[i]:
            command_one(i, left[i], right[i], time[i], s, tripped, c, counts)
    return True


@njit(cache=True, nogil=True)
def _tick(time, due, s, tripped, c, counts):
    for i in range(time.shape[0]):
        if due[i]:
            tick_one(i, time[i], s, tripped, c, counts)


def _column(values, n) -> np.ndarray:
    """``values`` as a contiguous (n,) float array (a scalar repeated); an array that already is one is used as it
    is (the compiled functions only read their inputs)."""
    if type(values) is np.ndarray and values.shape == (n,) and values.dtype == np.float64 and values.flags.c_contiguous:
        return values
    if isinstance(values, (float, int)):
        return np.full(n, float(values))
    return np.broadcast_to(np.asarray(values, float), (n,)).copy()


class Firmware:
    """The speed ramp, cap, deadband and watchdog of ``n`` robots, one :class:`FirmwareConfig` each.

    Call :meth:`command` when host commands arrive and :meth:`tick` at every
    firmware tick (each robot's is due at :attr:`next_tick`); :attr:`left` and
    :attr:`right` are the wheel rim speeds (m/s) the motors turn at. Inside the
    twin the physics substeps tick it (:mod:`lurebot_sim.physics.plant`).
    :attr:`counts` records every clip and stop, per robot.

    Examples
    --------
    >>> fw = Firmware(FirmwareConfig())
    >>> fw.command([1.0], [-1.0], time=0.0)
    >>> [float(v) for v in fw.tick(0.01)]
    [0.0175, -0.0175]
    """

    def __init__(self, configs: FirmwareConfig | Sequence[FirmwareConfig] | None = None, n: int | None = None):
        if configs is None or isinstance(configs, FirmwareConfig):
            configs = [configs or FirmwareConfig()] * (1 if n is None else n)
        configs = list(configs)
        if not configs or not all(isinstance(c, FirmwareConfig) for c in configs):
            raise TypeError("Firmware needs one FirmwareConfig per robot")
        self.configs = configs
        self.n = len(configs)
        self.consts = np.empty((CONST_ROWS, self.n))
        self.consts[TICK] = [c.tick for c in configs]
        self.consts[STEP] = [c.max_acceleration * c.tick for c in configs]
        self.consts[DEADBAND] = [c.deadband for c in configs]
        self.consts[TIMEOUT] = [c.watchdog_timeout + 1e-9 for c in configs]
        self.consts[CAP] = [c.speed_cap for c in configs]
        # The state of all robots in one (8, n) matrix and the counters in one (6, n) matrix, changed in place by
        # the compiled law; the attributes below are views of their rows.
        self.state = np.zeros((STATE_ROWS, self.n))
        self.count_rows = np.zeros((len(COUNT_KEYS), self.n), np.int64)
        self.tripped = np.zeros(self.n, bool)
        self._all = np.ones(self.n, bool)
        self._none = np.zeros(self.n, bool)  # no robot behind a link's queue
        self.reset(0.0)

    @property
    def config(self) -> FirmwareConfig:
        """Robot 0's constants (all robots of a twin share them)."""
        return self.configs[0]

    left = property(lambda self: self.state[LEFT])
    right = property(lambda self: self.state[RIGHT])
    next_tick = property(lambda self: self.state[NEXT_TICK])
    last_command = property(lambda self: self.state[LAST_COMMAND])

    @property
    def targets(self) -> np.ndarray:
        """(n, 2) the latest (capped) command of each robot, m/s."""
        return self.state[[TARGET_LEFT, TARGET_RIGHT]].T.copy()

    @property
    def counts(self) -> dict[str, np.ndarray]:
        """Per counter, its (n,) values."""
        return dict(zip(COUNT_KEYS, self.count_rows))

    def counts_of(self, i: int) -> dict[str, int]:
        return {k: int(v[i]) for k, v in zip(COUNT_KEYS, self.count_rows)}

    def reset(self, time) -> None:
        """Motors stopped, no command yet (the watchdog counts from ``time``); counters zeroed."""
        time = _column(time, self.n)
        self.state[:] = 0.0
        self.state[LAST_COMMAND] = time
        self.state[NEXT_TICK] = time + self.consts[TICK]
        self.tripped[:] = False
        self.count_rows[:] = 0

    def command(self, left, right, time, mask=None) -> None:
        """Host commands arrive at ``time`` (m/s, one per robot) for the robots in ``mask`` (default all).

        A non-finite value for a robot in ``mask`` raises ValueError naming the robots, and changes nothing.
        """
        n = self.n
        left, right = _column(left, n), _column(right, n)
        mask = self._all if mask is None else np.asarray(mask, bool)
        if not _command(mask, left, right, _column(time, n), self.state, self.tripped, self.consts,
                        self.count_rows):
            bad = np.flatnonzero(mask & ~(np.isfinite(left) & np.isfinite(right)))
            raise ValueError(f"wheel-speed command must be finite; robot(s) {bad.tolist()} got "
                             f"left={left[bad].tolist()}, right={right[bad].tolist()}")

    def tick(self, time, due=None) -> tuple[np.ndarray, np.ndarray]:
        """One ramp update at ``time`` of the robots in ``due`` (default all); returns (left, right) wheel speeds."""
        due = np.ones(self.n, bool) if due is None else np.asarray(due, bool)
        _tick(_column(time, self.n), due, self.state, self.tripped, self.consts, self.count_rows)
        return self.left.copy(), self.right.copy()
