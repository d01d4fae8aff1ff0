"""The runner bench's breakdown of the closed loop's CPU by part: every part measured, the methods given back."""

import pytest

pytest.importorskip("torch")

from lurebot_sim.dli.model import DLIModel  # noqa: E402
from lurebot_sim.runner import bench  # noqa: E402
from lurebot_sim.task.twins import Twins  # noqa: E402


def test_the_loops_parts_are_timed_while_active_and_the_methods_given_back():
    before = {n: getattr(c, n) for c, n in ((DLIModel, "predict_groups"), (DLIModel, "predict_neighbours"),
                                            (Twins, "advance_fish"), (Twins, "step"))}
    cpu = bench._parts_of(bench._weights()[0], episodes=2, seconds=1.0)
    assert set(cpu) == {"plant", "dli", "fish", "rest"}
    # each part ran (a DLI-BP episode with its virtual fish: network calls, fish steps, substeps)
    assert all(cpu[k] > 0 for k in ("plant", "dli", "fish")), cpu
    assert cpu["rest"] >= 0, cpu
    for c, n in ((DLIModel, "predict_groups"), (DLIModel, "predict_neighbours"), (Twins, "advance_fish"),
                 (Twins, "step")):
        assert getattr(c, n) is before[n], n


def test_a_timed_call_inside_another_counts_once():
    """A pair network among a group: predict_neighbours calls predict_groups; the time is the outer call's."""
    import time

    parts = bench.Parts()

    def inner():
        t = time.thread_time()
        while time.thread_time() - t < 0.02:
            pass

    timed_inner = parts._timed(inner, "dli")
    outer = parts._timed(lambda: timed_inner(), "dli")
    outer()
    assert 0.02 <= parts.cpu["dli"] < 0.035, parts.cpu
