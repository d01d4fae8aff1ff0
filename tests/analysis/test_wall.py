"""The lure at the wall (lurebot_sim.analysis.wall) on a hand-built record whose every figure is known."""

import math

import numpy as np
import pytest

from lurebot_sim.analysis.wall import wall_contact
from lurebot_sim.trajectories import Trajectories
from lurebot_sim.walls import RING_2019

B = 0.0045   # the lure's half-width in this record
DT = 0.5


def record(shift: float = 0.0, walls=None) -> Trajectories:
    """Ten samples, 0.5 s apart. The lure sits 4.5 mm from the wall of the 0.25 m disc for samples 0-5, then
    moves inwards at 2 cm/s; the robot is 1 cm beyond the wall (0-2), 3 mm inside it (3-5), then under the
    lure. Slips on samples 2 (at the wall) and 7; four goals sent; the PID turns in place on 0, 1, 2 and 8.
    ``shift`` moves every point radially outwards (for a ring whose outer wall is farther out)."""
    x = np.array([0.2455] * 6 + [0.2355, 0.2255, 0.2155, 0.2055]) + shift
    lure = np.column_stack([x, np.zeros(10)])
    robot = lure.copy()
    robot[0:3, 0] = 0.26 + shift
    robot[3:6, 0] = 0.247 + shift
    fish = np.full((10, 2), 0.05) + shift
    goal = np.tile([0.2499 + shift, 0.0], (10, 1))   # never sent: must not count
    sent = np.zeros(10)
    r = 0.25 + shift
    for k, g in zip((0, 3, 6, 9), ([r - 0.001, 0.0], [0.0, r - 0.05], [0.0, -(r + 0.0001)], [r - 0.03, 0.0])):
        goal[k], sent[k] = g, 1.0
    slipped = np.zeros(10)
    slipped[[2, 7]] = 1.0
    coupled = np.r_[np.zeros(6), np.ones(4)]
    rotating = np.zeros(10)
    rotating[[0, 1, 2, 8]] = 1.0
    t = Trajectories(np.stack([lure, robot, fish], axis=1), DT, ("lure", "robot", "fish"),
                     roles={"lure": "lure", "robot": "robot", "fish": "fish"},
                     extra={"goal": goal, "dli_goal_sent": sent, "slipped": slipped, "coupled": coupled,
                            "rotating": rotating})
    return t if walls is None else t.set_walls(walls, "test")


EXPECTED = {
    "duration_s": 5.0, "goals": 4, "goals_within_reach": 0.5, "goals_outside": 0.25,
    "at_wall": 0.6, "stalled": 0.4, "stalled_at_wall": 4 / 6,
    # central differences: NaN at both ends; 0 on 1-4, 1 cm/s on 5 (half a step of motion), 2 cm/s on 6-8
    "speed_mean": 0.07 / 8, "speed_at_wall": 0.002, "speed_away": 0.02,
    "coupled_at_wall": 0.0, "coupled_away": 1.0,
    "magnet_rw_p10": -0.01, "magnet_rw_p50": -0.0035, "magnet_rw_p90": 0.003,
    "magnet_beyond_reach": 1.0, "magnet_beyond_wall": 0.5,
    "slips": 2, "slips_per_min": 24.0, "slips_at_wall": 0.5,
    "slip_lure_rw_p50": (0.0045 + 0.0245) / 2, "slip_magnet_rw_p50": (-0.01 + 0.0245) / 2,
    "rotating_at_wall": 0.5, "rotating_away": 0.25,
    # stranded (at the wall, not coupled) on 0-5: the robot 14.5 mm (0-2) and 1.5 mm (3-5) from the lure; the
    # goal 3.5 mm (0), 4.4 mm (1, 2, 4, 5) and 317 mm (3) from it; one spell of six samples without coupling
    "stranded": 0.6, "stranded_robot_lure_p50": 0.008, "stranded_goal_lure_p50": 0.0044,
    "stranded_robot_near": 0.5, "decoupled_spell_p50_s": 3.0, "decoupled_spell_mean_s": 3.0,
    # never coupled at the wall: nothing held
    "held": 0.0, "held_magnet_rw_p10": math.nan, "held_magnet_rw_p50": math.nan, "held_magnet_rw_p90": math.nan,
    "held_magnet_beyond_reach": math.nan,
}


def test_every_figure_of_a_hand_built_record():
    got = wall_contact(record(), B, capture=0.01)
    assert set(got) == set(EXPECTED)
    for k, v in EXPECTED.items():
        assert got[k] == pytest.approx(v, abs=1e-9, nan_ok=True), k


def test_the_lure_held_at_the_wall():
    # Coupled on samples 4 and 5 as well: the magnet 3 mm inside the wall there, farther out than the lure's
    # centre (4.5 mm) can go; one spell without coupling, samples 0-3.
    t = record()
    t.extra["coupled"][4:6] = 1.0
    got = wall_contact(t, B)
    assert got["held"] == pytest.approx(0.2)
    for k in ("held_magnet_rw_p10", "held_magnet_rw_p50", "held_magnet_rw_p90"):
        assert got[k] == pytest.approx(0.003, abs=1e-12), k
    assert got["held_magnet_beyond_reach"] == 1.0 and got["coupled_at_wall"] == pytest.approx(2 / 6)
    assert got["stranded"] == pytest.approx(0.4) and got["decoupled_spell_mean_s"] == pytest.approx(2.0)


def test_the_episode_walls_are_used_a_ring_record_gives_the_same_figures():
    # The same record 4 cm farther out in the 2019 ring (outer wall 0.29 m): every point keeps its distance to
    # the outer wall, which stays the nearest one (the inner wall is at 0.19 m).
    got = wall_contact(record(shift=0.04, walls=RING_2019), B, capture=0.01)
    for k, v in EXPECTED.items():
        assert got[k] == pytest.approx(v, abs=1e-9, nan_ok=True), k
    # Read in BOBI's disc instead, every lure sample is at (or beyond) its wall, the robot beyond it on all but
    # the last (0.2455 m), three goals of four outside.
    disc = wall_contact(record(shift=0.04), B)
    assert disc["at_wall"] == 1.0 and disc["magnet_beyond_wall"] == pytest.approx(0.9)
    assert disc["goals_outside"] == 0.75


def test_episodes_pool_sample_by_sample():
    one = wall_contact(record(), B)
    two = wall_contact([record(), record()], B)
    # spells are cut at each episode's end: two spells of 3 s, not one of 6 s
    assert two["decoupled_spell_mean_s"] == pytest.approx(3.0)
    for k in ("goals_within_reach", "at_wall", "stalled", "speed_at_wall", "magnet_rw_p50", "slips_per_min",
              "slips_at_wall"):
        assert two[k] == pytest.approx(one[k], abs=1e-12), k
    assert two["slips"] == 4 and two["goals"] == 8 and two["duration_s"] == 10.0


def test_the_capture_radius_comes_from_the_record():
    t = record()
    assert math.isnan(wall_contact(t, B)["stranded_robot_near"])
    t.metadata["capture_radius_m"] = 0.01
    assert wall_contact(t, B)["stranded_robot_near"] == pytest.approx(0.5)
    t.metadata["capture_radius_m"] = 0.02     # 14.5 mm is within 2 cm
    assert wall_contact(t, B)["stranded_robot_near"] == pytest.approx(1.0)


def test_a_lure_that_never_reaches_the_wall():
    t = record()
    t.positions[:, 0, 0] = 0.1
    t.positions[:, 1, 0] = 0.1
    got = wall_contact(t, B)
    assert got["at_wall"] == 0.0 and got["slips_at_wall"] == 0.0
    assert math.isnan(got["magnet_rw_p50"]) and math.isnan(got["speed_at_wall"])
    assert math.isnan(got["coupled_at_wall"])


def test_bad_input_names_the_value():
    with pytest.raises(ValueError, match="body_radius -0.001"):
        wall_contact(record(), -0.001)
    with pytest.raises(ValueError, match="contact nan"):
        wall_contact(record(), B, contact=float("nan"))
    t = record()
    del t.extra["goal"]
    with pytest.raises(KeyError, match="goal"):
        wall_contact(t, B)
    with pytest.raises(KeyError, match="magnet"):
        wall_contact(record(), B, robot="magnet")
    with pytest.raises(ValueError, match="capture 0"):
        wall_contact(record(), B, capture=0)
    t = record()
    t.extra["goal"] = np.stack([t.extra["goal"]] * 2, axis=1)        # two pairs' goals
    with pytest.raises(ValueError, match="one lure-robot pair"):
        wall_contact(t, B)
    with pytest.raises(ValueError, match="at least one episode"):
        wall_contact([], B)
