"""The kick's tries in numpy blocks take the same numbers and give the same kicks as the tries one by one."""

import math

import numpy as np
import pytest

#: Two paths that must give the same bits: checked natively and under an older CPU dispatch (tests/test_cpu_dispatch.py).
pytestmark = pytest.mark.bitwise

from lurebot_sim.fish import BurstCoastParams, model
from lurebot_sim.fish.model import KickRule, Neighbour


def _kicks(params, monkeypatch, blocks: bool, n=4000, seed=7):
    if not blocks:  # every try one by one: the loop's own scalar arithmetic
        monkeypatch.setattr(model, "_SCALAR_RETRIES", 10 ** 9)
    rule = KickRule(params, np.random.default_rng(seed))
    g = np.random.default_rng(1)
    out = []
    for _ in range(n):
        # Fish near the wall, many of them heading into it: kicks of thousands of tries and resets.
        r = params.radius * (1.0 - 0.2 * g.random() ** 2)
        th = g.uniform(-math.pi, math.pi)
        x, y = r * math.cos(th), r * math.sin(th)
        phi = th + g.normal(0.0, 0.8)
        nb = [Neighbour(x - 2.0, y + 1.0, float(g.uniform(-math.pi, math.pi)), float(g.uniform(1.0, 40.0)))]
        out.append(rule.kick(x, y, phi, float(g.uniform(1.0, 30.0)), nb if g.random() < 0.8 else []))
    pools = [(p.i, len(p.values)) for p in (rule._uniform, rule._fresh, rule._tau, rule._gauss, rule._jitter)]
    return out, dict(rule.counts), pools, rule.rng.random()


@pytest.mark.parametrize("preset", [None, "calovi2018"])
def test_blocks_give_the_one_by_one_kicks(preset, monkeypatch):
    params = BurstCoastParams.preset(preset) if preset else BurstCoastParams()
    fast = _kicks(params, monkeypatch, blocks=True)
    with monkeypatch.context() as m:
        slow = _kicks(params, m, blocks=False)
    assert fast[0] == slow[0]          # every kick's heading, peak speed and duration, bit for bit
    assert fast[1] == slow[1]          # the counts
    assert fast[2] == slow[2]          # each pool at the same place
    assert fast[3] == slow[3]          # and the random stream drawn as far
    assert slow[1]["kick_retries"] > 50 * slow[1]["kicks"] or preset  # the blocks were exercised
    assert slow[1]["wall_resets"] > 0 or preset
