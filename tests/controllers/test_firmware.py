"""The LureBot firmware: ramp, cap, deadband, watchdog (docs/facts.md, "Tank, cameras and LureBot"), each counted;
one robot's firmware, and several robots' rows each the firmware of its robot alone."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import numpy as np

from lurebot_sim.physics.firmware import Firmware, FirmwareConfig


def tick(fw, t):
    """One robot's wheel speeds after a tick at ``t``."""
    left, right = fw.tick(t)
    return float(left[0]), float(right[0])


def run(fw, left, right, seconds, t0=0.0):
    """The host re-sends the same command before every tick; returns the wheel speeds after each tick."""
    out = []
    fw.command(left, right, time=t0)
    t = float(fw.next_tick[0])
    while t <= t0 + seconds + 1e-9:
        out.append(tick(fw, t))
        fw.command(left, right, time=t)
        t = float(fw.next_tick[0])
    return out


def test_ramp_reaches_target_at_max_acceleration():
    fw = Firmware()
    out = run(fw, 0.35, -0.35, 0.5)
    # 1.75 m/s² at 100 Hz: +1.75 cm/s per tick, 0.35 m/s after 20 ticks
    assert out[0] == pytest.approx((0.0175, -0.0175))
    assert out[19] == pytest.approx((0.35, -0.35))
    assert out[10][0] == pytest.approx(0.0175 * 11)
    assert fw.counts["capped_commands"] == 0


def test_cap_is_applied_and_counted():
    fw = Firmware()
    out = run(fw, 3.0, -2.0, 1.0)
    assert out[-1] == pytest.approx((1.0, -1.0))
    assert fw.counts["capped_commands"] == fw.counts["commands"]


def test_deadband_command_stops_wheel_and_is_counted():
    fw = Firmware()
    out = run(fw, 0.004, 0.2, 0.2)
    assert all(l == 0.0 for l, _ in out)
    assert out[-1][1] == pytest.approx(0.2)
    assert fw.counts["deadband_commands"] == fw.counts["commands"]


def test_slow_ramp_passes_deadband_standing():
    # 0.1 m/s² = 1 mm/s per tick: the first four ramp steps are under 5 mm/s and the wheel stands.
    fw = Firmware(FirmwareConfig(max_acceleration=0.1))
    out = run(fw, 0.05, 0.05, 0.1)
    assert [l for l, _ in out[:4]] == [0.0] * 4
    assert out[4][0] == pytest.approx(0.005)
    assert fw.counts["deadband_ticks"] == 2 * 4


def test_watchdog_stops_motors_after_100_ms():
    fw = Firmware()
    run(fw, 0.5, 0.5, 0.3)  # last command at t = 0.3
    assert fw.left == pytest.approx(0.5)
    t = float(fw.next_tick[0])
    stopped_at = None
    while t < 0.3 + 0.2:
        l, r = tick(fw, t)
        if l == 0.0 and stopped_at is None:
            stopped_at = t
        t = float(fw.next_tick[0])
    assert stopped_at == pytest.approx(0.41, abs=1e-6)  # first tick more than 100 ms after the command at 0.3
    assert fw.counts["watchdog_stops"] == 1


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(-2, 2), st.floats(-2, 2)), min_size=1, max_size=20))
def test_speed_change_per_tick_never_exceeds_ramp(commands):
    fw = Firmware()
    prev = (0.0, 0.0)
    t = 0.0
    for left, right in commands:
        fw.command(left, right, time=t)
        for _ in range(3):
            cur = tick(fw, float(fw.next_tick[0]))
            for a, b in zip(cur, prev):
                # a wheel may also jump to/from 0 across the deadband
                assert abs(a - b) <= 0.0175 + 0.005 + 1e-12
                assert abs(a) <= 1.0
            prev = cur
        t = float(fw.next_tick[0]) - 0.005


@pytest.mark.parametrize("field,value", [("max_acceleration", 0.0), ("rate_hz", -1.0), ("speed_cap", float("nan")),
                                         ("deadband", 2.0), ("watchdog_timeout", "x")])
def test_bad_config_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        FirmwareConfig(**{field: value})


def test_non_finite_command_is_rejected():
    with pytest.raises(ValueError, match="finite"):
        Firmware().command(math.nan, 0.0, time=0.0)


def test_the_rows_of_several_robots_are_each_robots_firmware_alone():
    """Random commands and ticks for three robots of other constants: each row's state, output and counters are
    those of a firmware driving that robot alone (the robots of a batch do not see each other)."""
    rng = np.random.default_rng(7)
    configs = [FirmwareConfig(), FirmwareConfig(max_acceleration=0.3, deadband=0.03),
               FirmwareConfig(rate_hz=50.0, speed_cap=0.4, watchdog_timeout=0.05)]
    alone = [Firmware(c) for c in configs]
    together = Firmware(configs)
    for k in range(3000):
        t = (k + 1) / 300.0
        if rng.random() < 0.1:
            mask = rng.random(3) < 0.7
            cmd = rng.choice([0.0, 0.004, -0.02, 0.3, -1.2, 2.0], size=(3, 2)) * rng.choice([1, -1], (3, 2))
            for i, f in enumerate(alone):
                if mask[i]:
                    f.command(cmd[i, 0], cmd[i, 1], time=t)
            together.command(cmd[:, 0], cmd[:, 1], t, mask=mask)
        due = np.array([t >= f.next_tick[0] - 1e-9 for f in alone])
        np.testing.assert_array_equal(due, t >= together.next_tick - 1e-9)
        if due.any():
            left, right = together.tick(t, due)
            for i, f in enumerate(alone):
                if due[i]:
                    assert (left[i], right[i]) == tick(f, t)
    for i, f in enumerate(alone):
        assert together.counts_of(i) == f.counts_of(0)
        np.testing.assert_array_equal(together.targets[i], f.targets[0])
    assert all(together.counts[k].sum() > 0 for k in together.counts)  # every counter reached
