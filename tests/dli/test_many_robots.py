"""The DLI for many robots at once: a call shared by several groups gives each group its own call's bits, and the
robots' draw (each its own generator) is each robot's ``sample_step``, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

#: Two paths that must give the same bits: checked natively and under an older CPU dispatch (tests/test_cpu_dispatch.py).
pytestmark = pytest.mark.bitwise

torch = pytest.importorskip("torch")

from lurebot_sim.constants import ANALYSIS_DT, TANK_RADIUS  # noqa: E402
from lurebot_sim.controllers.dli_behaviour import BehaviourConfig, DLIBehaviour  # noqa: E402
from lurebot_sim.dli.dataset import window_features  # noqa: E402
from lurebot_sim.dli.model import DLIModel  # noqa: E402
from lurebot_sim.dli.network import Architecture, DLINet  # noqa: E402
from lurebot_sim.dli.draw import sample_step  # noqa: E402
from lurebot_sim.dli.rollout import DLIPredictor, _counts  # noqa: E402


def _model(arch=None, seed=0) -> DLIModel:
    torch.manual_seed(seed)
    return DLIModel(DLINet(arch or Architecture()), dt=ANALYSIS_DT, radius=TANK_RADIUS)


def _windows(rng, b, spread=1.0):
    focal = rng.uniform(-0.2, 0.2, (b, 6, 2)) * spread
    neighbour = rng.uniform(-0.2, 0.2, (b, 6, 2)) * spread
    return window_features(focal, neighbour, ANALYSIS_DT, TANK_RADIUS)


@pytest.mark.parametrize("arch", [
    None,                                                                # the published shape
    Architecture(layers=[{"kind": "lstm", "units": 64, "activation": "tanh", "return_sequences": True},
                         {"kind": "dense", "units": 30, "activation": "elu"},
                         {"kind": "lstm", "units": 32, "activation": "sigmoid", "return_sequences": False}]),
    Architecture(layers=[{"kind": "lstm", "units": 48, "activation": "relu", "return_sequences": False}]),
    Architecture(layers=[{"kind": "lstm", "units": 32, "activation": "elu", "return_sequences": False},
                         {"kind": "dense", "units": 7, "activation": "tanh"}]),
    Architecture(frame="focal"),                                         # the published shape in the focal frame
    Architecture(layers=[{"kind": "lstm", "units": 48, "activation": "relu", "return_sequences": False}],
                 frame="focal"),
])
def test_a_call_of_several_groups_gives_each_group_its_own_calls_bits(arch):
    """One call for several groups (a batch of lockstep groups) = one call per group."""
    model = _model(arch)
    rng = np.random.default_rng(4)
    for sizes in ([4, 4, 4], [3, 1, 2], [5]):
        for _ in range(6):
            x = _windows(rng, sum(sizes), spread=rng.choice([0.5, 1.0, 1.25]))
            mu, sigma = model.predict_groups(x, sizes)
            at = 0
            for s in sizes:
                m1, s1 = model.predict(np.concatenate([x[at:at + s]]))
                np.testing.assert_array_equal(mu[at:at + s], m1)
                np.testing.assert_array_equal(sigma[at:at + s], s1)
                at += s


@pytest.mark.parametrize("frame", ["world", "focal"])
def test_the_robots_draw_is_each_robots_sample_step(frame):
    """Rejections, the mean fallback and the clipped fallback, per robot settings: each row is sample_step's."""
    model = _model(Architecture(frame=frame))
    rng = np.random.default_rng(9)
    k = 9
    var = [1.0, 0.5, 0.0, 1.0, 1.0, 0.0, 1.0, 0.3, 1.0]
    tries = [100, 3, 100, 1, 2, 5, 100, 100, 4]
    steps = [0.2, 0.2, 0.2, 0.05, 0.2, 0.01, 0.2, 0.1, 0.3]
    configs = [BehaviourConfig(var_coef=v) for v in var]
    preds = [DLIPredictor(model, var_coef=v, max_tries=t, max_step=s) for v, t, s in zip(var, tries, steps)]
    seeds = rng.integers(2**32, size=k)
    behaviour = DLIBehaviour(preds, configs, [np.random.default_rng(s) for s in seeds], groups=[0] * k)
    singles = [DLIPredictor(model, var_coef=v, max_tries=t, max_step=s) for v, t, s in zip(var, tries, steps)]
    own = [np.random.default_rng(s) for s in seeds]
    fallbacks = set()
    for trial in range(150):
        # Windows near and beyond the wall, wide and shifted Gaussians: every branch of the draw.
        r = rng.uniform(0.0, 1.05, k) * TANK_RADIUS
        a = rng.uniform(-np.pi, np.pi, k)
        last = np.stack([r * np.cos(a), r * np.sin(a)], 1)
        fed = last[:, None, :] + rng.normal(0, 0.01, (k, 6, 2)) * np.arange(-5, 1)[None, :, None]
        behaviour.fed[:] = fed
        mu = rng.normal(0, rng.choice([0.01, 0.1, 0.5]), (k, 2))
        sigma = np.abs(rng.normal(0, rng.choice([0.01, 0.2, 1.0]), (k, 2)))
        rows = np.sort(rng.choice(k, size=rng.integers(1, k + 1), replace=False))
        goal, speed, rejected, fallback = behaviour._draw(rows, mu[rows], sigma[rows])
        for j, i in enumerate(rows.tolist()):
            p = singles[i]
            radius, dt = p.radius, p.dt
            f = fed[i][None]
            q = f[:, -1] / radius
            v = (f[:, -1] - f[:, -2]) / (radius * dt)
            rr = np.hypot(q[:, 0], q[:, 1])
            q = np.where((rr > 1.0)[:, None], q / np.maximum(rr, 1e-300)[:, None], q)
            st = sample_step(q, v, mu[i:i + 1], sigma[i:i + 1], dt, var[i], own[i], p.max_tries, p.max_step,
                             model.noise_axes(q))
            g = st.position * radius
            vel = (g - f[:, -1]) / dt
            np.testing.assert_array_equal(goal[j], g[0])
            assert speed[j] == np.hypot(vel[:, 0], vel[:, 1])[0]
            assert (rejected[j], fallback[j]) == (st.rejected[0], st.fallback[0])
            fallbacks.add(int(st.fallback[0]))
            for name, m in _counts(st.rejected, st.fallback).items():
                p.counts[name] += m
    for i in range(k):  # the same generators, drawn as far
        assert behaviour.rngs[i].bit_generator.state == own[i].bit_generator.state
        assert preds[i].counts == singles[i].counts
    assert fallbacks == {0, 1, 2}


def test_the_robots_share_one_network():
    configs = [BehaviourConfig(), BehaviourConfig()]
    preds = [DLIPredictor(_model(seed=0)), DLIPredictor(_model(seed=1))]
    with pytest.raises(ValueError, match="one DLI network"):
        DLIBehaviour(preds, configs, [np.random.default_rng(0), np.random.default_rng(1)])
