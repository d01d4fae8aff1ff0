"""Twin footage of many fish (lurebot_sim.perception.crowd): individual looks that are decoration
only, scripted overlaps that are complete overlaps, and scores that can fail."""

import mujoco
import numpy as np
import pytest

from lurebot_sim.perception import crowd
from lurebot_sim.perception.scene import load_scene_model
from lurebot_sim.physics.fish_body import SEGMENTS
from lurebot_sim.physics.scene import agent_name


def test_individuals_are_reproducible_spread_as_declared_and_refuse_unknown_spreads():
    a, b = crowd.individuals(200, seed=3), crowd.individuals(200, seed=3)
    assert a == b and a != crowd.individuals(200, seed=4)
    for key, sd in crowd.SPREAD.items():
        v = np.array([getattr(i, key) for i in a]).ravel()
        assert np.all(np.abs(v - 1) <= 2 * sd + 1e-12), key  # clipped at 2 SD
        assert 0.7 * sd < v.std() < 1.2 * sd, (key, v.std())
    with pytest.raises(ValueError, match="unknown spread.*'size'"):
        crowd.individuals(2, spread={"size": 0.1})


def test_dress_changes_only_visual_geoms_and_sites():
    model = load_scene_model(fish=3)
    before = {name: getattr(model, name).copy() for name in
              ("geom_size", "geom_pos", "geom_rgba", "site_pos", "body_mass", "body_inertia", "body_pos",
               "geom_contype", "geom_conaffinity", "jnt_pos", "dof_damping")}
    looks = [crowd.Individual(1.1, 0.9, 0.8, 1.2, (1.0, 0.9, 1.1, 1.0)), crowd.Individual(),
             crowd.Individual(0.95, 1.05, 1.1, 0.9, (1.0,) * len(SEGMENTS))]
    crowd.dress(model, looks)
    for name in ("body_mass", "body_inertia", "body_pos", "geom_contype", "geom_conaffinity", "jnt_pos",
                 "dof_damping"):
        assert np.array_equal(getattr(model, name), before[name]), name
    changed = np.flatnonzero(np.any(model.geom_size != before["geom_size"], axis=1)
                             | np.any(model.geom_rgba != before["geom_rgba"], axis=1))
    assert len(changed)
    fish_bodies = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, agent_name(s, j)) for s in SEGMENTS
                   for j in (0, 2)}
    assert set(model.geom_bodyid[changed]) <= fish_bodies  # fish 1 (all factors 1) and nothing else untouched
    assert not np.any(model.geom_contype[changed] | model.geom_conaffinity[changed])
    head = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, agent_name(SEGMENTS[0], 0))
    g = np.flatnonzero(model.geom_bodyid == head)
    np.testing.assert_allclose(model.geom_size[g, 0], before["geom_size"][g, 0] * 1.1)
    np.testing.assert_allclose(model.geom_size[g, 1], before["geom_size"][g, 1] * 1.1 * 0.9)
    with pytest.raises(ValueError, match="no fish"):
        crowd.dress(load_scene_model(fish=1), [crowd.Individual(), crowd.Individual()])


def test_the_scripted_overlaps_are_complete_overlaps():
    m = crowd.CrowdMotion(n_fish=4, seconds=12.0, seed=2)
    s = m.arrays()
    pos, head = s["positions"], s["heading"]
    assert pos.shape == (360, 4, 2) and np.all(np.linalg.norm(pos, axis=2) <= m.arena_radius + 1e-12)
    assert len(s["overlaps"]) >= 2
    for e in s["overlaps"]:
        top, under = e["fish"]
        k = np.arange(e["first_frame"] + 1, e["last_frame"])  # the frames it lies on the other
        assert len(k) >= int(m.overlap_s[0] * m.fps) - 2
        gap = np.linalg.norm(pos[k, top] - pos[k, under], axis=1)
        assert gap.max() <= m.overlap_offset + 0.004  # within a few mm: one fish hides the other
        np.testing.assert_allclose(np.cos(head[k, top] - head[k, under]), 1.0, atol=1e-9)
    # the same script for the same seed
    np.testing.assert_array_equal(crowd.CrowdMotion(n_fish=4, seconds=12.0, seed=2).arrays()["positions"], pos)


def test_scores_are_perfect_for_the_truth_and_fall_for_a_swapped_track():
    s = crowd.CrowdMotion(n_fish=3, seconds=4.0, seed=0).arrays()
    truth = s["positions"] * 1000.0  # any pixel scale: 1 px per mm, a 35-px body
    perfect = crowd.score_tracks(truth, truth, 35.0)
    assert perfect["idf1"] == pytest.approx(1.0) and perfect["id_switches"] == 0 and perfect["mota"] == 1.0
    swapped = truth.copy()
    half = len(truth) // 2
    swapped[half:, [0, 1]] = truth[half:, [1, 0]]
    far = np.linalg.norm(truth[half, 0] - truth[half, 1]) > 35.0 / 2
    worse = crowd.score_tracks(truth, swapped, 35.0)
    assert worse["idf1"] < 0.9 and (worse["id_switches"] >= 2 or not far)


def test_a_short_crowd_renders_with_its_truth_inside_the_image():
    frames, truth, body_px, script = crowd.render_crowd("zebrafish_8", crowd.CrowdMotion(n_fish=2, seconds=0.3))
    assert frames.shape[0] == 9 and frames.dtype == np.uint8 and truth.shape == (9, 2, 2)
    h, w = frames.shape[1:]
    assert np.all((truth > 0) & (truth < [w, h]))
    # a fish is darker than the floor where the truth puts it
    k = 4
    for j in range(2):
        u, v = np.rint(truth[k, j]).astype(int)
        assert frames[k, v - 2:v + 3, u - 2:u + 3].mean() < np.median(frames[k]) - 20
    assert 30 < body_px < 80


def test_bad_identity_settings_are_refused_before_anything_is_rendered(tmp_path, capsys):
    from lurebot_sim.cli import main

    out = tmp_path / "crowd"
    for bad, said in (('{"merge_max_rows": 0}', "merge_max_rows must be an integer >= 1; got 0"),
                      ('{"no_such": 1}', "unknown identity setting(s) ['no_such']"),
                      ('[1]', "a JSON object of IdentityConfig fields")):
        assert main(["crowd", "--out", str(out), "--seconds", "1", "--identities", bad]) == 2
        err = capsys.readouterr().err
        assert "--identities" in err and said in err, err
        assert not out.exists()
