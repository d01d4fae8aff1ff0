"""The fish's response to the lure in the ring (ring_response): each observable on constructed tracks whose
answer is known, the permutation floor's two ends, and the real trials' Follower against the
Feedback-Initiative."""

import math
from pathlib import Path

import numpy as np
import pytest

from lurebot_sim.calibration.ring_response import permutation, response_series
from lurebot_sim.trajectories import Trajectories

DT = 1.0 / 15.0
DATA = Path(__file__).resolve().parents[3] / "shared" / "data" / "groups"


def _ring(omega, r, phase, n):
    a = phase + omega * DT * np.arange(n)
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)


def _episode(omega_lure, fish, n=900):
    """A lure at ``omega_lure`` on 0.24 m and fish ``(omega, radius, phase)``, as a recording."""
    pos = np.stack([_ring(omega_lure, 0.24, 0.0, n)] + [_ring(*f, n) for f in fish], axis=1)
    agents = ("lure0",) + tuple(f"fish{i}" for i in range(len(fish)))
    return Trajectories(positions=pos, dt=DT, agents=agents,
                        roles={a: ("lure" if a == "lure0" else "fish") for a in agents})


@pytest.mark.parametrize("omega", [0.3, -0.3])
def test_a_fish_ahead_on_the_outer_side_swimming_with_the_lure(omega):
    """A fish 0.5 rad ahead of the lure in its direction, 2 cm further out, at its angular speed: ``ahead`` 0.5,
    ``radial`` 0.02 m, ``align`` cos 0.5 (the tangents differ by the angle between them), ``d_lure`` the chord."""
    s = response_series(_episode(omega, [(omega, 0.26, math.copysign(0.5, omega))]))
    ok = np.isfinite(s["ahead"])
    assert ok.mean() > 0.9
    assert np.nanmedian(s["ahead"]) == pytest.approx(0.5, abs=1e-3)
    assert np.nanmedian(s["radial"]) == pytest.approx(0.02, abs=1e-4)
    assert np.nanmedian(s["align"]) == pytest.approx(math.cos(0.5), abs=2e-3)
    chord = math.sqrt(0.24 ** 2 + 0.26 ** 2 - 2 * 0.24 * 0.26 * math.cos(0.5))
    assert np.nanmedian(s["d_lure"]) == pytest.approx(chord, abs=1e-4)


def test_a_fish_swimming_against_the_lure_and_the_lures_wait_left_out():
    """A fish starting 1 rad behind the lure and swimming the other way: ``ahead`` is its angle from the lure,
    -1 - 0.6 t wrapped, ``align`` minus its cosine; the samples before the lure first goes round the ring are left out
    (it waits still for the first 10 s, then goes on from there)."""
    n, wait, every = 900, 150, 3  # frames; the series' step is 3 frames (0.2 s)
    ep = _episode(0.3, [(-0.3, 0.24, -1.0)], n=n)
    ep.positions[:wait, 0] = ep.positions[wait, 0]
    s = response_series(ep)
    assert np.isnan(s["d_lure"][: wait // every - 2]).all()
    valid = np.flatnonzero(np.isfinite(s["ahead"]))
    assert valid[0] * every >= wait - every and len(valid) > 0.8 * (n - wait) / every
    t = (valid + 1) * every * DT  # each sample's time (the middle of its central difference)
    expected = np.angle(np.exp(1j * (-1.0 - 0.6 * t)))
    err = np.abs(np.angle(np.exp(1j * (s["ahead"][valid] - expected))))
    assert np.median(err) < 1e-3
    # opposite ways round: the tangents differ by pi plus the angle between the two
    a = s["align"][valid]
    assert np.nanmedian(np.abs(a + np.cos(s["ahead"][valid]))) < 2e-3


def test_a_recording_without_one_lure_or_without_fish_is_refused_by_its_roles():
    ep = _episode(0.3, [(0.3, 0.26, 0.2)])
    no_lure = Trajectories(positions=ep.positions, dt=DT, agents=ep.agents, roles={a: "fish" for a in ep.agents})
    with pytest.raises(ValueError, match="one lure"):
        response_series(no_lure)
    alone = Trajectories(positions=ep.positions[:, :1], dt=DT, agents=("lure0",), roles={"lure0": "lure"})
    with pytest.raises(ValueError, match="needs fish"):
        response_series(alone)


def test_the_permutation_floor_tells_a_shifted_group_from_the_same_one():
    """Units of one law (fish on a circle of one radius, each at its own pace round the ring): their distance
    lies within its floor; units whose fish swim on the lure's inner side instead of its outer side: beyond it,
    with the smallest p-value the splits allow, most by ``radial``."""
    rng = np.random.default_rng(0)

    def unit(r):
        return response_series(_episode(0.3, [(0.3 + 0.15 * rng.standard_normal(), r + 0.005 * rng.standard_normal(),
                                               rng.uniform(-math.pi, math.pi)) for _ in range(5)]))

    same = permutation([unit(0.26) for _ in range(4)], [unit(0.26) for _ in range(4)])
    assert same["H"] < same["floor_p95"] and same["p"] > 0.05
    apart = permutation([unit(0.26) for _ in range(4)], [unit(0.22) for _ in range(4)])
    assert apart["H"] > apart["floor_p95"] and apart["p"] <= 2 / math.comb(8, 4) + 1e-12
    assert max(apart["h"], key=apart["h"].get) == "radial" and apart["units"] == (4, 4)
    with pytest.raises(ValueError, match="units on both sides"):
        permutation([], [unit(0.26)])


@pytest.mark.skipif(not DATA.is_dir(), reason=f"the shared 2019 trials are not at {DATA}")
def test_the_real_fish_swim_ahead_of_the_follower_and_not_of_the_feedback_initiative():
    """The real trials (all 8 of each): the Follower lure takes the fish's direction, so its fish are ahead of
    it; the Feedback-Initiative leads, so its fish are not; the two are told apart, most by ``ahead``."""
    from lurebot_sim.calibration.ring_response import real_response

    fol, fi = real_response(DATA, "follower"), real_response(DATA, "feedback_initiative")
    ahead = {k: float(np.nanmean(np.concatenate([s["ahead"] for s in u]))) for k, u in (("f", fol), ("fi", fi))}
    assert ahead["f"] > 0.1 > 0.0 > ahead["fi"]
    c = permutation(fol, fi)
    assert c["p"] < 0.01 and max(c["h"], key=c["h"].get) == "ahead"


def test_where_the_fish_are_when_the_lure_reverses():
    """A lure going back and forth (10 s each way) with its fish 0.4 rad behind it whichever way it goes: each
    reversal finds them 0.4 rad behind; the same fish 0.4 rad ahead: ahead at every reversal."""
    from lurebot_sim.calibration.ring_response import reversal_context

    n, half = 1500, 150  # frames at 15 /s: 100 s, a reversal every 10 s
    t = np.arange(n) * DT
    tri = np.abs(((t / 10.0) % 2.0) - 1.0)  # 1 -> 0 -> 1: a triangle wave of 20 s
    lure_angle = 3.0 * (1.0 - tri)  # 0.3 rad/s one way, then the other
    going = np.sign(np.gradient(lure_angle))
    for offset, behind in ((-0.4, 1.0), (0.4, 0.0)):
        fish_angle = lure_angle + offset * going
        pos = np.stack([np.stack([0.24 * np.cos(a), 0.24 * np.sin(a)], -1)
                        for a in (lure_angle, fish_angle, fish_angle + 0.01)], axis=1)
        ep = Trajectories(positions=pos, dt=DT, agents=("lure0", "fish0", "fish1"),
                          roles={"lure0": "lure", "fish0": "fish", "fish1": "fish"})
        c = reversal_context([ep])
        assert c["reversals"] == round(n / half) - 1
        assert c["behind"] == behind
        assert c["mean_angle"] == pytest.approx(offset + 0.005, abs=0.06)
    with pytest.raises(ValueError, match="one lure and fish"):
        reversal_context([Trajectories(positions=pos[:, 1:], dt=DT, agents=("fish0", "fish1"),
                                       roles={"fish0": "fish", "fish1": "fish"})])
