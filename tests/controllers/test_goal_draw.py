"""Goals near the wall: BOBI's single draw (``draw = "once"``) against the DLI's rollout draw (``"retry"``).

BOBI's DLI node (docs/control.md, "At the wall") draws one step per call,
with no step limit, and does not send a step that ends outside the tank: the previous goal stays. A network
with a fixed output makes every case hand-computable.
"""

import math
from collections import Counter

import numpy as np
import pytest

from lurebot_sim.controllers.dli_behaviour import HISTORY, BehaviourConfig, DLIBehaviour
from lurebot_sim.walls import DISC

R, DT = 0.25, 0.12


class FixedNet:
    """A world-frame network whose every output is ``mu``, ``sigma`` (normalised units: R per s), in the disc."""

    walls = DISC

    def __init__(self, mu, sigma=(1e-12, 1e-12)):
        self.mu, self.sigma = np.asarray(mu, float), np.asarray(sigma, float)

    def predict_groups(self, x, sizes):
        k = x.shape[0]
        return np.tile(self.mu, (k, 1)), np.tile(self.sigma, (k, 1))

    def noise_axes(self, p):
        return None


class Predictor:
    """What the behaviour reads of a DLI predictor: its network, units, draw limits and counters."""

    dt, radius, max_tries, max_step = DT, R, 100, 0.2

    def __init__(self, net):
        self.model = net
        self.counts = Counter()


def run(draw, net, lure, n=HISTORY, var_coef=1.0, seed=0, beh=None):
    """``n`` DLI samples of a still lure at ``lure`` (m), the measured lure fed back; the last sample's outcome."""
    if beh is None:
        beh = DLIBehaviour(Predictor(net), BehaviourConfig(always_current_pos=True, var_coef=var_coef, draw=draw),
                           np.random.default_rng(seed))
    beh.predictors[0].model = beh.model = net
    for _ in range(n):
        out = {"sample": np.zeros(1, bool), "sent": np.zeros(1, bool), "rejected": np.zeros(1, np.int64),
               "fallback": np.zeros(1, np.int64)}
        t = beh.sample_time + DT if math.isfinite(beh.sample_time) else 0.0
        beh._sample(t, np.array([lure], float), np.array([[0.0, 0.05]]), np.ones(1, bool), out)
    return beh, out


@pytest.mark.parametrize("var_coef", [1.0, 0.0])
def test_a_long_step_inside_the_tank_is_sent_whole_by_bobi_and_clipped_to_0_2_R_by_the_rollout_draw(var_coef):
    # From rest at the centre the DLI asks for 2 R/s: a 6 cm step, longer than the rollout's 0.2 R = 5 cm.
    net = FixedNet([2.0, 0.0])
    once, out = run("once", net, (0.0, 0.0), var_coef=var_coef)
    assert out["sent"][0] and once.goal[0] == pytest.approx([0.06, 0.0], abs=1e-9)
    assert once.speed[0] == pytest.approx(0.06 / DT)
    assert once.counts["dli_rejected_draws"][0] == 0 and once.counts["dli_fallback_clip"][0] == 0
    retry, out = run("retry", net, (0.0, 0.0), var_coef=var_coef)
    assert out["sent"][0] and retry.goal[0] == pytest.approx([0.05, 0.0], abs=1e-9)
    assert retry.counts["dli_fallback_clip"][0] == 1
    assert retry.counts["dli_rejected_draws"][0] == (100 if var_coef > 0 else 1)


@pytest.mark.parametrize("var_coef", [1.0, 0.0])
def test_a_step_through_the_wall_is_not_sent_and_the_previous_goal_stays(var_coef):
    # The lure still at 0.24 m: first a goal where it is (mu = 0), then a step of 0.12 R = 3 cm outwards.
    beh, out = run("once", FixedNet([0.0, 0.0]), (0.24, 0.0), var_coef=var_coef)
    assert out["sent"][0] and beh.goal[0] == pytest.approx([0.24, 0.0], abs=1e-9)
    beh, out = run("once", FixedNet([1.0, 0.0]), (0.24, 0.0), n=1, var_coef=var_coef, beh=beh)
    assert not out["sent"][0] and out["fallback"][0] == 0
    assert beh.goal[0] == pytest.approx([0.24, 0.0], abs=1e-9)        # BOBI's controller keeps the last goal
    assert beh.counts["dli_goal_outside_tank"][0] == 1
    assert beh.counts["dli_rejected_draws"][0] == 1                   # one draw, no retry
    assert beh.counts["dli_fallback_mean"][0] == beh.counts["dli_fallback_clip"][0] == 0
    # The rollout draw ends on the rim (clipped after 100 rejections): not strictly inside, not sent either.
    retry, out = run("retry", FixedNet([1.0, 0.0]), (0.24, 0.0), var_coef=var_coef)
    assert not out["sent"][0] and retry.counts["dli_fallback_clip"][0] == 1


def test_bobi_draws_the_first_normal_of_its_generator():
    # A wide Gaussian: BOBI's goal is p + (v + mu + sigma z) dt with z the generator's first pair of normals,
    # sent when it lies inside the tank, whatever its length.
    net = FixedNet([0.3, -0.2], sigma=(0.8, 0.5))
    for seed in range(20):
        z = np.random.default_rng(seed).standard_normal((HISTORY, 2))
        beh, out = run("once", net, (0.1, 0.05), var_coef=1.0, seed=seed)
        expected = np.array([0.1, 0.05]) + R * (net.mu + net.sigma * z[0]) * DT
        inside = math.hypot(*expected) < R
        assert bool(out["sent"][0]) == inside
        if inside:
            assert beh.goal[0] == pytest.approx(expected, abs=1e-12)


def test_the_draw_is_recorded_and_checked():
    beh = DLIBehaviour(Predictor(FixedNet([0, 0])), BehaviourConfig(draw="once"))
    assert beh.describe()["draw"] == "once"
    assert DLIBehaviour(Predictor(FixedNet([0, 0]))).describe()["draw"] == "retry"
    with pytest.raises(ValueError, match="draw"):
        BehaviourConfig(draw="twice")
    assert BehaviourConfig.from_table({"draw": "once"}).draw == "once"


def test_bobi_draw_needs_a_dli_predictor():
    class Other:
        dt = DT

        def predict(self, focal, neighbour, var_coef=None, rng=None):
            raise AssertionError

    with pytest.raises(ValueError, match="once"):
        DLIBehaviour(Other(), BehaviourConfig(draw="once"))


@pytest.mark.parametrize("draw", ["once", "retry"])
def test_every_sent_goal_is_inside_the_tank_and_an_unsent_one_leaves_the_last_goal(draw):
    # Random still lures anywhere in the tank (many at the wall), random network outputs: the invariant of
    # both draws is BOBI's test, 0 < r < R for every goal sent; a call that sends nothing changes no goal.
    rng = np.random.default_rng(5)
    sent_any = unsent_any = 0
    for trial in range(60):
        r = R * math.sqrt(rng.uniform(0.5, 1.0)) * 0.999
        a = rng.uniform(-math.pi, math.pi)
        lure = (r * math.cos(a), r * math.sin(a))
        beh, out = run(draw, FixedNet([0.0, 0.0]), lure, seed=trial)         # a first goal where the lure is
        before = beh.goal[0].copy()
        net = FixedNet(rng.normal(0.0, 1.5, 2), sigma=rng.uniform(0.01, 1.0, 2))
        beh, out = run(draw, net, lure, n=1, beh=beh)
        if out["sent"][0]:
            sent_any += 1
            assert 0.0 < math.hypot(*beh.goal[0]) < R
        else:
            unsent_any += 1
            assert beh.goal[0] == pytest.approx(before, abs=0)
    assert sent_any > 10 and (draw == "retry" or unsent_any > 5)


def test_the_pid_keeps_driving_to_the_last_goal_when_bobis_draw_leaves_the_tank():
    import dm_env

    from lurebot_sim.controllers.policy import DLIPolicy

    pred = Predictor(FixedNet([0.0, 0.0]))
    policy = DLIPolicy(pred, behaviour=BehaviourConfig(always_current_pos=True, draw="once"), seed=0)
    obs = {"robot_pose": np.array([0.0, 0.0, 0.0]), "lure_pose": np.array([0.24, 0.0]),
           "fish_pose": np.array([0.0, 0.05])}

    def steps(k, first=False):
        for j in range(k):
            ts = dm_env.restart(obs) if first and j == 0 else dm_env.transition(0.0, obs)
            policy(ts)

    steps(30, first=True)                                   # six DLI samples and more: a goal where the lure is
    assert policy.record["goal_x"][0] == pytest.approx(0.24) and policy.record["goal_y"][0] == pytest.approx(0.0)
    sent = policy.counts["dli_goals_sent"]
    policy.behaviour.model = pred.model = FixedNet([1.0, 0.0])   # every draw now ends 3 cm beyond the wall
    steps(30)
    assert policy.counts["dli_goals_sent"] == sent and policy.counts["dli_goal_outside_tank"] >= 8
    assert policy.record["goal_x"][0] == pytest.approx(0.24) and policy.record["goal_y"][0] == pytest.approx(0.0)
    assert policy.record["v_cmd"][0] > 0                    # the robot still drives to it
