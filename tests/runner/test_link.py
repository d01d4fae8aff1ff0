"""The closed loop's host->robot link and pose latency: exact delays, single path = batch path, identity default."""

from __future__ import annotations

import numpy as np
import pytest

from lurebot_sim.controllers.firmware import Firmware, FirmwareConfig
from lurebot_sim.controllers.link import BatchLink, Link, LinkConfig, PoseDelay
from lurebot_sim.runner.config import ConfigError, validate
from lurebot_sim.tables import TableError


def _exp(link=None, duration=4.0, episodes=2, lockstep=2):
    raw = {"experiment": {"kind": "episodes", "name": "link_check", "seed": 5},
           "condition": {"name": "dli_bp", "episodes": episodes, "duration": duration, "lockstep": lockstep},
           "execution": {"workers": 1, "progress": False}}
    if link is not None:
        raw["link"] = link
    return validate(raw, source="<link test>")


def test_link_table_is_checked_and_absent_by_default():
    assert "link" not in _exp().tables  # files without [link] keep their settings and manifests
    assert LinkConfig.from_table({}).is_identity
    assert _exp({"command_delay": 0.02, "pose_latency": 2})["link"] == {"command_delay": 0.02, "pose_latency": 2}
    for bad, word in (({"command_delay": -0.01}, "command_delay"), ({"command_delay": 0.2}, "command_delay"),
                      ({"pose_latency": 1.5}, "pose_latency"), ({"pose_latency": 9}, "pose_latency"),
                      ({"delay": 0.01}, "delay")):
        with pytest.raises(ConfigError, match=f"\\[link\\] {word}"):
            _exp(bad)
    with pytest.raises(TableError):
        LinkConfig.from_table({"pose_latency": True})


def test_pose_delay_returns_the_observation_k_pushes_old():
    for k in (0, 1, 3):
        d = PoseDelay(k)
        out = [d.push(i) for i in range(10)]
        assert out == [max(i - k, 0) for i in range(10)]


def test_a_delayed_command_is_the_firmware_commanded_at_its_arrival():
    """Link(delay) commanded at t acts exactly as a plain firmware commanded at t + delay (at the next tick)."""
    cfg = FirmwareConfig()
    for delay in (0.004, 0.015, 0.03):
        linked, plain = Link(Firmware(cfg), delay), Firmware(cfg)
        linked.reset(0.0)
        plain.reset(0.0)
        commands = [(0.0, 0.3, -0.2), (1 / 30, 0.1, 0.4), (2 / 30, -0.5, 0.5)]
        to_link, to_plain = list(commands), [(t + delay, left, right) for t, left, right in commands]
        a, b = [], []
        for i in range(1, 15):
            t = i * 0.01
            while to_link and to_link[0][0] <= t:  # sent by the host before this tick
                tc, left, right = to_link.pop(0)
                linked.command(left, right, tc)
            while to_plain and to_plain[0][0] <= t + 1e-9:  # arrived at the robot before this tick
                ta, left, right = to_plain.pop(0)
                plain.command(left, right, ta)
            a.append(linked.tick(t))
            b.append(plain.tick(t))
        assert a == b, delay
        assert linked.counts == {k: v for k, v in plain.counts.items()}
        # The delay is visible: the first command moves the wheels only from the tick at or after its arrival.
        first = next(i for i, x in enumerate(a) if x != (0.0, 0.0))
        assert (first + 1) * 0.01 >= delay - 1e-12 and first * 0.01 < delay + 1e-12


def test_batch_link_rows_are_single_links():
    from lurebot_sim.controllers.batch import BatchFirmware

    delays = [0.0, 0.012, 0.025]
    singles = [Link(Firmware(), d) for d in delays]
    batch = BatchLink(BatchFirmware([FirmwareConfig()] * 3), delays)
    for s in singles:
        s.reset(0.0)
    batch.reset(np.zeros(3))
    rng = np.random.default_rng(0)
    t, tick = 0.0, 0.0
    for step in range(60):
        t = step / 300
        if step % 10 == 0:
            left, right = rng.uniform(-0.4, 0.4, 3), rng.uniform(-0.4, 0.4, 3)
            batch.command(left, right, np.full(3, t))
            for j, s in enumerate(singles):
                s.command(left[j], right[j], t)
        due = np.array([t >= s.next_tick - 1e-9 for s in singles])
        np.testing.assert_array_equal(due, t >= batch.next_tick - 1e-9)
        if due.any():
            bl, br = batch.tick(np.full(3, t), due)
            for j, s in enumerate(singles):
                if due[j]:
                    assert s.tick(t) == (bl[j], br[j])


def _record_inputs(monkeypatch):
    """Make the single path's policy log the observations it is given."""
    from lurebot_sim.runner import closed_loop

    seen = []
    make = closed_loop.make_policy

    def logging_policy(*args, **kwargs):
        policy = make(*args, **kwargs)
        call = policy.__call__

        class Logged:
            def __getattr__(self, name):
                return getattr(policy, name)

            def __call__(self, ts):
                seen.append(np.asarray(ts.observation["lure_pose"][:2]).copy())
                return call(ts)

        return Logged()

    monkeypatch.setattr(closed_loop, "make_policy", logging_policy)
    return seen


@pytest.mark.parametrize("k", [1, 3])
def test_a_pose_latency_of_k_cycles_shifts_the_controllers_input_by_k_cycles(monkeypatch, k):
    pytest.importorskip("torch")
    from lurebot_sim.runner.closed_loop import run_closed_loop

    seen = _record_inputs(monkeypatch)
    traj = run_closed_loop(_exp({"pose_latency": k}, duration=3.0, episodes=1, lockstep=1), 0, 11)
    lure = traj.positions[:, 0]  # the true lure, one sample per control step
    seen = np.array(seen)
    assert len(seen) == len(lure)
    np.testing.assert_array_equal(seen[k:], lure[:-k])
    np.testing.assert_array_equal(seen[:k], np.repeat(lure[:1], k, axis=0))
    assert traj.metadata["link"] == {"command_delay": 0.0, "pose_latency": k}
    # and it is not the identity: the lure moves within the episode
    assert np.abs(np.diff(lure, axis=0)).max() > 0


@pytest.mark.bitwise
def test_the_batch_path_is_the_single_path_with_a_link_and_a_latency(tmp_path):
    pytest.importorskip("torch")
    from lurebot_sim.batch.closed_loop import run_batch
    from lurebot_sim.runner.lockstep import run_lockstep
    from lurebot_sim.runner.seeds import episode_seeds

    exp = _exp({"command_delay": 0.017, "pose_latency": 2}, duration=4.0)
    seeds = episode_seeds(exp.seed, 2)
    single = run_lockstep(exp, [0, 1], seeds, [None, None])
    batch = run_batch(exp, [0, 1], seeds)
    plain = run_lockstep(_exp(None, duration=4.0), [0, 1], seeds, [None, None])
    skip = {"wall_seconds", "thread_cpu_seconds", "real_time_factor", "cpu_real_time_factor", "backend",
            "batch_size", "source"}
    for s, b, p in zip(single, batch, plain):
        assert not isinstance(s, BaseException), s
        assert not isinstance(b, BaseException), b
        np.testing.assert_array_equal(s.positions, b.positions)
        np.testing.assert_array_equal(s.yaw, b.yaw)
        for key in s.extra:
            np.testing.assert_array_equal(s.extra[key], b.extra[key], err_msg=key)
        assert s.metadata["counts"] == b.metadata["counts"]
        assert {k: v for k, v in s.metadata.items() if k not in skip} == \
            {k: v for k, v in b.metadata.items() if k not in skip}
        # the delays change the episode
        assert not np.array_equal(s.positions, p.positions)
        assert "link" not in p.metadata
