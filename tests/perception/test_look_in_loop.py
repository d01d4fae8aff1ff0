"""The in-loop observer (condition DLI-BP-tracked) renders with a measured look when the [perception] table names one."""

import lurebot_sim  # noqa: F401  (first: sets MUJOCO_GL before MuJoCo loads)

import numpy as np
import pytest

from lurebot_sim.perception.calibration import calibrate_twin
from lurebot_sim.perception.pipeline import TrackedObserver
from lurebot_sim.perception.render import TOP_TRACKING
from lurebot_sim.perception.scene import load_scene_model


@pytest.fixture(scope="module")
def calibration():
    return calibrate_twin(load_scene_model(), n_views=12, grid=6)


def test_a_look_changes_the_top_image_and_the_observer_still_tracks(calibration):
    env = lurebot_sim.load(seed=3, time_limit=float("inf"))
    ts = env.reset()
    plain = TrackedObserver(env, calibration=calibration, latency_frames=0)
    looked = TrackedObserver(env, calibration=calibration, latency_frames=0, look="fasttrack_14")
    assert looked.look == "fasttrack_14" and looked.top.settings != TOP_TRACKING
    for _ in range(15):
        a, b = plain(ts), looked(ts)
        ts = env.step(np.zeros(2))
    truth = ts.observation
    for key in ("robot_pose", "lure_pose", "fish_pose"):
        assert np.hypot(*(a[key][0, :2] - truth[key][0, :2])) < 1.5e-3, key
        assert np.hypot(*(b[key][0, :2] - truth[key][0, :2])) < 5e-3, key  # the look's noise and shape jitter
    # The looked frames differ from the plain ones (floor grey, noise): the observers saw different images.
    assert not np.array_equal(plain.top.finish(plain.top.render_pinhole()),
                              looked.top.finish(looked.top.render_pinhole()))
    plain.close()
    looked.close()


def test_an_unknown_look_is_refused_by_name_in_the_observer_and_the_experiment_table(tmp_path):
    env = lurebot_sim.load(seed=3, time_limit=float("inf"))
    with pytest.raises(ValueError, match="look must be one of .*got 'sunny'"):
        TrackedObserver(env, look="sunny")
    from lurebot_sim.runner.config import ConfigError, load_experiment

    p = tmp_path / "e.toml"
    p.write_text('[experiment]\nkind = "episodes"\nname = "e"\n[condition]\nname = "dli_bp_tracked"\n'
                 'episodes = 1\nduration = 1.0\n[perception]\nlook = "sunny"\n')
    with pytest.raises(ConfigError, match="look.*sunny|sunny.*look"):
        load_experiment(p)
