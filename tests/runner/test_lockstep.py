"""Lockstep groups: the DLI-BP episodes of a group share one network call per DLI sample, and a group's episodes
are reproducible for its size."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    from lurebot_sim.dli.model import load_weights, save_weights
    from lurebot_sim.dli.network import Architecture, DLINet

    torch.manual_seed(7)
    path = tmp_path_factory.mktemp("w") / "w.safetensors"
    save_weights(path, DLINet(Architecture()), dt=0.12, radius=0.25, provenance={"source": "seeded init, tests"})
    return load_weights(path)


def test_a_lockstep_group_is_reproducible_and_shares_each_call(model, monkeypatch):
    import lurebot_sim.task  # noqa: F401  (the project's own room: a broken import must fail, not skip)
    from lurebot_sim.dli.model import DLIModel
    from lurebot_sim.runner.closed_loop import run_episodes
    from lurebot_sim.runner.config import validate

    calls = []
    real = DLIModel.predict_groups
    monkeypatch.setattr(DLIModel, "predict_groups", lambda self, x, sizes: calls.append(list(sizes)) or
                        real(self, x, sizes))
    exp = validate({"experiment": {"kind": "episodes", "seed": 2}, "condition": {"name": "dli_bp", "duration": 1.5,
                                                                                 "lockstep": 3},
                    "dli": {"weights": str(model.path)}})
    a = run_episodes(exp, [0, 1, 2], [10, 11, 12], network=model)
    assert calls and all(c == [3] for c in calls)  # one call per DLI sample, the group's three rows in it
    b = run_episodes(exp, [0, 1, 2], [10, 11, 12], network=model)
    for x, y in zip(a, b):
        assert not isinstance(x, BaseException), x
        np.testing.assert_array_equal(x.positions, y.positions)
        assert x.metadata["lockstep"] == 3
    assert not np.allclose(a[0].positions, a[1].positions)
