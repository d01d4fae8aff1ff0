"""Simulations observed as recordings are: the camera-rate fast path and the analysis-step path both equal preprocess()."""

import numpy as np
import pytest

from lurebot_sim.trajectories import Trajectories, preprocess
from lurebot_sim.trajectories.observe import observe_simulation


def _pair(dt, n, seed=0, pause=None):
    """Two fish circling at 8 cm/s; fish 0 stops for ``pause`` = (start, stop) samples."""
    rng = np.random.default_rng(seed)
    speed = np.full(n, 0.08)
    if pause:
        speed[pause[0]:pause[1]] = 0.0
    arc = np.concatenate([[0.0], np.cumsum(speed[:-1] * dt)])
    out = np.empty((n, 2, 2))
    for j, (radius, phase) in enumerate(((0.20, 0.0), (0.15, 1.0))):
        a = phase + (arc if j == 0 else np.arange(n) * 0.08 * dt) / radius
        out[:, j] = radius * np.stack([np.cos(a), np.sin(a)], axis=1)
    out += rng.normal(0, 1e-5, out.shape)
    return Trajectories(positions=out, dt=dt, agents=("a", "b"), roles={"a": "fish", "b": "fish"})


@pytest.mark.parametrize("dt", [1 / 30, 0.12])
def test_both_rates_equal_the_preprocessing_and_count_what_it_removed(dt):
    n = int(round(60 / dt))
    pause = (int(round(20 / dt)), int(round(23 / dt)))  # 3 s still: removed with the partner's samples
    raw = _pair(dt, n, pause=pause)
    counts = {}
    got = observe_simulation(raw, counts=counts)
    want, rep = preprocess(raw, swaps=False, **({"window": dt} if dt == 0.12 else {}))
    np.testing.assert_allclose(got.positions, want.positions, atol=1e-12, equal_nan=True)
    c = rep["counts"]
    assert c["still_removed"] > 0 and c["partner_missing_removed"] > 0
    assert counts["observed_still_removed"] == c["still_removed"]
    assert counts["observed_partner_removed"] == c["partner_missing_removed"]
    assert counts["observed_short_segment_removed"] == c["short_segment_removed"]
    assert counts["observed_agent_samples"] == 2 * n and "observed_full_preprocess" not in counts


def test_a_coarser_or_already_observed_episode_is_refused():
    with pytest.raises(ValueError, match="dt = 0.24 s cannot be observed"):
        observe_simulation(_pair(0.24, 100))
    done, _ = preprocess(_pair(0.12, 500))
    with pytest.raises(ValueError, match="observed once"):
        observe_simulation(done)
