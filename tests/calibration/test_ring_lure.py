"""The 2019 rig's lure observables: analytic paths, the noise estimate, the floors, and the real Despotic lure."""

import math
from pathlib import Path

import numpy as np
import pytest

from lurebot_sim.calibration.ring_lure import (distances, lure_series, split_floor, split_position, summary,
                                               tracking_sigma)
from lurebot_sim.walls import RING_2019

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "groups"
DT = 1 / 15


def _circle(omega, r=0.24, seconds=120.0, phase=0.0):
    t = np.arange(0, seconds, DT)
    a = phase + omega * t
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)


def test_a_circle_at_constant_angular_speed():
    s = lure_series(_circle(-0.3), DT, RING_2019)
    ok = np.isfinite(s["omega"])
    assert np.allclose(s["omega"][ok], -0.3, rtol=1e-3)
    assert np.allclose(s["V"][ok], 0.3 * 0.24, rtol=1e-3)
    turn = s["turn"][np.isfinite(s["turn"])]
    assert np.allclose(turn, -0.3, rtol=1e-3)
    assert np.allclose(s["r_w"][ok], 0.05, atol=1e-4)  # 0.24 m lies 5 cm from both walls
    assert s["reversals"] == 0


def test_a_reversal_is_counted_once():
    a = _circle(0.3, seconds=60.0)
    b = _circle(-0.3, seconds=60.0, phase=0.3 * 60.0)
    s = lure_series(np.concatenate([a, b]), DT, RING_2019)
    assert s["reversals"] == 1
    assert summary([s])["reversals_per_min"] == pytest.approx(1 / s["minutes"])


def test_the_tracking_noise_of_white_noise_on_a_smooth_path():
    rng = np.random.default_rng(3)
    p = _circle(0.3, seconds=600.0) + rng.normal(0, 0.001, (9000, 2))
    assert tracking_sigma([p]) == pytest.approx(0.001, rel=0.05)


def _path_noise(rng, n, along=0.0018, across=0.0008, df=4.0, rho=0.3):
    """Heavy-tailed (Student t), correlated (AR(1)) noise, different along and across the path (n, 2) m."""
    z = rng.standard_t(df, (n, 2)) * math.sqrt((df - 2) / df)
    e = np.empty_like(z)
    e[0] = z[0]
    for i in range(1, n):
        e[i] = rho * e[i - 1] + math.sqrt(1 - rho * rho) * z[i]
    return e * np.array([along, across])


def _in_path_frame(p, e):
    v = np.gradient(p, axis=0)
    h = np.arctan2(v[:, 1], v[:, 0])
    c, s = np.cos(h), np.sin(h)
    return p + np.stack([e[:, 0] * c - e[:, 1] * s, e[:, 0] * s + e[:, 1] * c], axis=1)


def test_recorded_noise_gives_back_the_size_the_shape_and_the_frame_of_the_noise_it_was_measured_on():
    """Noise measured on one noisy circle, handed on to a clean path elsewhere in the ring (other radius, the other
    direction): the same SD along and across the path, the same tails and correlation over frames."""
    from lurebot_sim.calibration.ring_lure import RecordedNoise

    rng = np.random.default_rng(7)
    clean = _circle(-0.3, r=0.24, seconds=1800.0)
    e = _path_noise(rng, len(clean))
    noise = RecordedNoise.from_tracks([_in_path_frame(clean, e)])
    # Savitzky-Golay residuals over 31 frames keep most of the noise (the smooth path takes a share of it, the more
    # the noise is correlated over frames: here about 6 %)
    assert noise.sd[0] == pytest.approx(0.0018, rel=0.1) and noise.sd[1] == pytest.approx(0.0008, rel=0.1)
    other = _circle(0.25, r=0.22, seconds=1800.0, phase=1.0)
    seen = noise(other, np.random.default_rng(8))
    again = RecordedNoise.from_tracks([seen])
    assert again.sd == pytest.approx(noise.sd, rel=0.05)
    r = np.concatenate(again.blocks)
    ref = np.concatenate(noise.blocks)
    for k in (0, 1):   # the tails (99th percentile over the robust SD) and the lag-1 correlation, along and across
        tail = [np.percentile(np.abs(x[:, k]), 99) / (1.4826 * np.median(np.abs(x[:, k]))) for x in (r, ref)]
        lag1 = [np.corrcoef(x[1:, k], x[:-1, k])[0, 1] for x in (r, ref)]
        assert tail[0] == pytest.approx(tail[1], rel=0.1) and tail[1] > 1.15 * 2.576   # a Gaussian's is 2.576
        assert lag1[0] == pytest.approx(lag1[1], abs=0.05)
    # a Gaussian of the same robust second-difference SD misses the tails: its 99th percentile is smaller
    d2 = np.abs(np.diff(seen, 2, axis=0)).ravel()
    gauss = other + rng.normal(0.0, tracking_sigma([seen]), other.shape)
    assert np.percentile(d2, 99) > 1.15 * np.percentile(np.abs(np.diff(gauss, 2, axis=0)).ravel(), 99)


def test_recorded_noise_refuses_tracks_it_cannot_measure_on():
    from lurebot_sim.calibration.ring_lure import RecordedNoise

    short = _circle(0.3, seconds=5.0)
    with pytest.raises(ValueError, match="no run of 181 complete moving frames"):
        RecordedNoise.from_tracks([short])
    gappy = _circle(0.3, seconds=120.0)
    gappy[::100] = np.nan   # no complete run long enough
    with pytest.raises(ValueError, match="complete moving frames"):
        RecordedNoise.from_tracks([gappy])
    with pytest.raises(ValueError, match="finite block"):
        RecordedNoise([np.full((10, 2), np.nan)])


def test_distances_and_floor_of_identical_and_different_lures():
    # off every bin edge (an edge value falls either side by rounding): 0.31 rad/s on 0.245 m
    same = [lure_series(_circle(-0.31, r=0.245, phase=k), DT, RING_2019) for k in range(4)]
    assert all(v == pytest.approx(0.0, abs=1e-12) for v in split_floor(same).values())
    other = [lure_series(_circle(0.31, r=0.245), DT, RING_2019)]
    d = distances(same, other)
    assert d["omega"] == pytest.approx(1.0)  # opposite directions: disjoint supports
    with pytest.raises(ValueError, match="disjoint"):
        split_floor(same[:1])


def test_a_split_between_two_kinds_of_trial_is_the_most_distant_and_an_even_one_is_not():
    """Four trials at 0.31 rad/s and four at 0.41 (off every bin edge): split by speed, the two sides are as far apart
    as any split of the eight can be (rank 1); split two of each kind against two of each, they are identical."""
    slow = [lure_series(_circle(-0.31, r=0.245, phase=k), DT, RING_2019) for k in range(4)]
    fast = [lure_series(_circle(-0.41, r=0.245, phase=k), DT, RING_2019) for k in range(4)]
    by_kind = split_position(slow, fast)
    assert by_kind["rank"] == 1.0 and by_kind["splits"] == 70
    assert by_kind["H"]["omega"] == pytest.approx(1.0) and by_kind["mean"] == pytest.approx(
        np.mean(list(distances(slow, fast).values())))
    even = split_position(slow[:2] + fast[:2], slow[2:] + fast[2:])
    # at most as far apart: the 36 of the 70 splits that put two of each kind on each side (C(4, 2)^2)
    assert even["mean"] == pytest.approx(0.0, abs=1e-12) and even["rank"] == pytest.approx(36 / 70)
    with pytest.raises(ValueError, match="both sides"):
        split_position(slow, [])


@pytest.mark.skipif(not (DATA / "Follower_model").is_dir(), reason="../shared/data/groups (the 2019 trials) is absent")
def test_the_real_follower_trials_5_to_8_are_faster_than_trials_1_to_4():
    """Real data: the Follower lure's top speed is 18.8-19.3 cm/s (p99) in trials 1-4 and 21.5-21.8 in trials 5-8, so
    the held-out split of the fit is the most distant of all (docs/twin_calibration.md, "The held-out split")."""
    from lurebot_sim.calibration.ring_lure import real_lure

    fit, hold = real_lure(DATA / "Follower_model", (1, 2, 3, 4)), real_lure(DATA / "Follower_model", (5, 6, 7, 8))
    top = [np.nanpercentile(s["V"], 99) for s in fit + hold]
    assert max(top[:4]) < 0.195 < 0.21 < min(top[4:])
    position = split_position(fit, hold)
    assert position["rank"] == 1.0 and position["H"]["V"] > 0.15


@pytest.mark.skipif(not (DATA / "Despotic_model").is_dir(), reason="../shared/data/groups (the 2019 trials) is absent")
def test_the_real_despotic_lure_goes_clockwise_at_its_own_pace():
    from lurebot_sim.calibration.ring_lure import real_lure

    real = real_lure(DATA / "Despotic_model", trials=(1, 5))
    for s in real:
        m = summary([s])
        assert m["omega_abs_median"] == pytest.approx(0.30, abs=0.01)
        assert np.nanmedian(s["omega"]) < 0  # clockwise
        assert m["reversals_per_min"] < 0.5  # a few tracking artefacts, against 8-9 a minute for the others
        # The robot waits still at the start of every trial (trial 1: 38 s, trial 5: 48 s): the series start after.
        assert np.flatnonzero(np.isfinite(s["omega"]))[0] * 0.2 > 20.0
    floor = split_floor(real, size=1)
    follower = real_lure(DATA / "Follower_model", trials=(1,))
    other = distances(real[:1], follower)
    assert floor["V"] < other["V"] and floor["omega"] < other["omega"]


@pytest.mark.skipif(not (DATA / "Despotic_model").is_dir(), reason="../shared/data/groups (the 2019 trials) is absent")
def test_the_real_lures_noise_makes_the_twins_turning_rate_meet_the_held_out_trials():
    """Real data: the Despotic lure's recorded noise is larger along its path than across it and heavy-tailed;
    seen through it, the twin's turning rate on held-out trials 5-8 is within 0.05 of the real floor, and
    through Gaussian noise of the same robust size it is not (docs/twin_calibration.md, "The recorded tracking
    noise")."""
    from lurebot_sim.calibration.ring_lure import (experiment, real_lure, run_twin, score, tracking_noise,
                                                   tracking_sigma)

    fit = real_lure(DATA / "Despotic_model", (1, 2, 3, 4))
    noise = tracking_noise(DATA, (1, 2, 3, 4), fit)
    assert noise.sd[0] > 2.0 * noise.sd[1] and 0.0012 < noise.sd[0] < 0.0025
    hold = real_lure(DATA / "Despotic_model", (5, 6, 7, 8))
    floor = split_floor(fit + hold, size=4)
    exp = experiment("despotic", episodes=4, duration=240, seed=202, fish=0)
    recorded = score(run_twin(exp, noise), hold, floor)
    gauss = score(run_twin(exp, tracking_sigma([s["positions"] for s in fit])), hold, floor)
    assert recorded["met"]["turn"] and recorded["met"]["r_w"]
    assert not gauss["met"]["turn"] and gauss["H"]["turn"] > recorded["H"]["turn"] + 0.04


def test_path_wander_recovers_an_off_centre_wandering_circle():
    """A lure on a circle about (8, -3) mm whose radius and angular speed wander (Ornstein-Uhlenbeck, known SD
    and time), seen at 15 frames/s with 1 mm of tracking noise: path_wander gives back the centre, the radius,
    the radial SD less the noise and the speed's SD and correlation time."""
    from lurebot_sim.calibration.ring_lure import path_wander

    rng = np.random.default_rng(3)
    dt, n = 1 / 15, 15 * 1800
    cx, cy, radius, omega = 0.008, -0.003, 0.242, -0.29

    def ou(sd, tau):
        a = math.exp(-dt / tau)
        x = np.zeros(n)
        for k in range(1, n):
            x[k] = a * x[k - 1] + sd * math.sqrt(1 - a * a) * rng.standard_normal()
        return x

    r = radius + ou(0.0025, 1.0)
    phi = np.cumsum((omega + ou(0.05, 20.0)) * dt)
    p = np.stack([cx + r * np.cos(phi), cy + r * np.sin(phi)], axis=1) + rng.normal(0, 0.001, (n, 2))
    w = path_wander([{"positions": p, "dt": dt}], sigma=0.001)
    assert w["centre_x"] == pytest.approx(cx, abs=5e-4) and w["centre_y"] == pytest.approx(cy, abs=5e-4)
    assert w["radius"] == pytest.approx(radius, abs=5e-4)
    assert w["radius_sd"] == pytest.approx(0.0025, rel=0.15)
    assert w["speed_sd"] == pytest.approx(0.05, rel=0.25)
    assert w["speed_tau"] == pytest.approx(20.0, rel=0.4)
    assert w["radius_tau"] == pytest.approx(1.0, rel=0.4)


def _bursts(pattern, seconds_per_stop=3.0):
    """A lure on 0.245 m going ``pattern`` = [(omega rad/s, seconds), ...] in turn, stopping ``seconds_per_stop``
    between two moves."""
    phi, out = 0.0, []
    for w, secs in pattern:
        t = np.arange(0, secs, DT)
        out.append(phi + w * t)
        phi += w * secs
        out.append(np.full(int(round(seconds_per_stop / DT)), phi))
    a = np.concatenate(out)
    return np.stack([0.245 * np.cos(a), 0.245 * np.sin(a)], axis=1)


def test_lure_motion_counts_the_stops_and_bursts_and_their_speeds():
    from lurebot_sim.calibration.ring_lure import lure_motion

    pattern = [(0.31, 10.0), (-0.51, 10.0), (0.71, 10.0), (-0.21, 10.0)] * 5
    s = lure_series(_bursts(pattern), DT, RING_2019)
    m = lure_motion([s])
    minutes = s["minutes"]
    assert minutes == pytest.approx(20 * 13 / 60, abs=0.05)
    # 20 stops of 3 s (the last one cut by the series' end), 19 reversals, 20 bursts of about 10 s
    assert m["stops_per_min"] * minutes == pytest.approx(20, abs=1)
    assert m["stop_median_s"] == pytest.approx(3.0, abs=0.5)
    assert m["reversals_per_min"] * minutes == 19
    assert m["bursts_per_min"] * minutes == 20
    assert m["burst_median_s"] == pytest.approx(10.0, abs=0.6)
    assert m["burst_speed_p50"] == pytest.approx(0.41, abs=0.11)  # between 0.31 and 0.51
    assert m["burst_speed_p10"] == pytest.approx(0.21, abs=0.1) and m["burst_speed_p90"] == pytest.approx(0.71, abs=0.1)
    assert m["stopped_fraction"] == pytest.approx(3 / 13, abs=0.03)
    steady = lure_motion([lure_series(_circle(-0.31, r=0.245), DT, RING_2019)])
    assert steady["burst_speed_p10"] == pytest.approx(0.31, rel=1e-3) == steady["burst_speed_p90"]
    assert steady["stops_per_min"] == 0 and steady["stopped_fraction"] == 0
    with pytest.raises(ValueError, match="at least one"):
        lure_motion([])


@pytest.mark.skipif(not (DATA / "Follower_model").is_dir(), reason="../shared/data/groups (the 2019 trials) is absent")
def test_the_real_follower_lure_moves_in_bursts_of_their_own_speed_and_wanders_off_its_circle():
    """The real lures (fit trials 1-4): the Despotic's bursts all go at 0.30 rad/s; the Follower's each at its own
    speed (their 10-90 % range over 0.3 rad/s), with stops and reversals every minute, and its path wanders about
    its circle several times farther."""
    from lurebot_sim.calibration.ring_lure import lure_motion, path_wander, real_lure

    d = real_lure(DATA / "Despotic_model", trials=(1, 2, 3, 4))
    f = real_lure(DATA / "Follower_model", trials=(1, 2, 3, 4))
    md, mf = lure_motion(d), lure_motion(f)
    assert md["burst_speed_p90"] - md["burst_speed_p10"] < 0.03
    assert mf["burst_speed_p90"] - mf["burst_speed_p10"] > 0.3
    assert mf["stops_per_min"] > 1.0 and mf["reversals_per_min"] > 5.0 > md["reversals_per_min"]
    assert mf["turn_abs"] > 2 * md["turn_abs"]
    assert path_wander(f)["radius_sd"] > 4 * path_wander(d)["radius_sd"]


EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"


@pytest.mark.parametrize("behaviour", ["despotic", "follower", "feedback_initiative"])
def test_the_fit_and_the_matrix_run_each_behaviour_with_its_shipped_file_settings(behaviour):
    """``experiment`` (what calibrate-twin --rig plos2019, scan_lure, twin_groups and behaviour_matrix run)
    takes the behaviour's [lure] settings from its shipped file, the sizes and physics from its arguments."""
    from lurebot_sim.calibration.ring_lure import experiment
    from lurebot_sim.controllers.ring_behaviours import RingBehaviourConfig
    from lurebot_sim.runner import load_experiment

    shipped = load_experiment(EXPERIMENTS / f"plos2019_{behaviour}.toml")
    exp = experiment(behaviour, episodes=2, duration=30.0, seed=7, fish=3, values={"magnet_moment_robot": 0.5})
    assert exp.lure.to_table() == shipped.lure.to_table()
    assert exp.fish.to_table() == shipped.fish.to_table() and exp.pid.to_table() == shipped.pid.to_table()
    assert (exp.seed, exp.condition.episodes, exp.condition.duration, exp.condition.fish) == (7, 2, 30.0, 3)
    assert exp.tables["physics"]["magnet_moment_robot"] == 0.5
    if behaviour != "despotic":  # their own settings, not the Despotic's (the defaults)
        despotic = RingBehaviourConfig(kind=behaviour).to_table()
        differ = {k for k, v in shipped.lure.to_table().items() if v != despotic[k]}
        assert {"angular_speed", "lead", "radius", "radius_sd"} <= differ


def test_a_changed_file_is_what_the_twin_groups_run(tmp_path, monkeypatch):
    import re
    import shutil

    from lurebot_sim.calibration.ring_lure import experiment, twin_groups
    from lurebot_sim.tables import TableError

    for f in EXPERIMENTS.glob("plos2019_*.toml"):
        shutil.copy(f, tmp_path / f.name)
    path = tmp_path / "plos2019_follower.toml"
    text = re.sub(r"^angular_speed = [0-9.]+ ", "angular_speed = 0.55 ", path.read_text(), count=1, flags=re.M)
    assert "angular_speed = 0.55 " in text  # the file sets its burst speed on a line of its own
    path.write_text(text)
    monkeypatch.setenv("LUREBOT_SIM_EXPERIMENTS", str(tmp_path))
    assert experiment("follower", episodes=1, duration=10.0, seed=1, fish=5).lure.angular_speed == 0.55
    path.write_text(path.read_text().replace("angular_speed = 0.55 ", "angular_speed = 9.0 "))
    with pytest.raises((TableError, ValueError), match="angular_speed"):
        twin_groups("follower", [], episodes=1, duration=10.0, seed=1)
    path.write_text(path.read_text().replace('kind = "follower"', 'kind = "despotic"'))
    with pytest.raises(ValueError, match="'despotic', not the file's behaviour 'follower'"):
        experiment("follower", episodes=1, duration=10.0, seed=1, fish=5)
    with pytest.raises(ValueError, match="'leader'"):
        experiment("leader", episodes=1, duration=10.0, seed=1, fish=5)
    path.unlink()
    with pytest.raises(FileNotFoundError, match="plos2019_follower.toml"):
        experiment("follower", episodes=1, duration=10.0, seed=1, fish=5)


def test_the_matrix_refuses_a_side_it_does_not_have():
    from lurebot_sim.calibration.ring_lure import behaviour_matrix

    with pytest.raises(ValueError, match="'twins'"):
        behaviour_matrix(DATA, episodes=1, duration=10.0, seed=1, sides=("twin", "twins"))
    with pytest.raises(ValueError, match=r"sides \[\]"):
        behaviour_matrix(DATA, episodes=1, duration=10.0, seed=1, sides=())


def test_a_bad_experiments_folder_is_named(tmp_path, monkeypatch):
    from lurebot_sim._paths import experiments_dir

    monkeypatch.setenv("LUREBOT_SIM_EXPERIMENTS", str(tmp_path / "nowhere"))
    with pytest.raises(FileNotFoundError, match="nowhere"):
        experiments_dir()
    monkeypatch.delenv("LUREBOT_SIM_EXPERIMENTS")
    assert experiments_dir() == EXPERIMENTS


@pytest.mark.skipif(not (DATA / "Despotic_model").is_dir(), reason="../shared/data/groups (the 2019 trials) is absent")
def test_the_rig_fit_runs_end_to_end_and_keeps_the_held_out_split(tmp_path, capsys):
    """Real data: ``calibrate-twin --rig plos2019`` at its smallest (2 trials of 2 x 30 s) writes its report with the
    Despotic's held-out scores before and after, both other behaviours under the fitted physics, and the held-out
    split's own distance (the fit trials 1-4 against 5-8, the second most distant of the 35 splits); a rerun into
    the same folder resumes its study."""
    import json

    from lurebot_sim import cli

    argv = ["calibrate-twin", "--rig", "plos2019", "--target", str(DATA), "--trials", "2", "--startup", "1",
            "--episodes", "2", "--duration", "30", "--out", str(tmp_path / "fit")]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert "real fit trials vs held-out trials" in out and "97% of the 70 splits" in out
    report = json.loads((tmp_path / "fit" / "calibration_plos2019.json").read_text())
    assert report["split"]["rank"] == pytest.approx(68 / 70) and report["split"]["splits"] == 70
    assert report["split"]["H"]["V"] > report["floor"]["V"]  # further apart than the mean split
    assert set(report["holdout"]) == {"before", "after"} and report["trials"] == 2
    assert set(report["other_behaviours"]) == {"follower", "feedback_initiative"}
    assert cli.main(argv + ["--trials", "3"]) == 0
    assert json.loads((tmp_path / "fit" / "calibration_plos2019.json").read_text())["trials"] == 3
