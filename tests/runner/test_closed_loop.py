"""The control stack driving the MuJoCo twin: goal reaching, circle following, and the linear model's validity."""

import math

import numpy as np
import pytest

import lurebot_sim
from lurebot_sim.controllers.pid import PIDConfig
from lurebot_sim.controllers.policy import GoalPolicy, circle_path
from lurebot_sim.loop.linear import LoopModel, circle_steady_state, step_response
from lurebot_sim.loop.twin import compare, identified_model, identify_actuation, step_figures, twin_step

T = 1.0 / 30.0
#: The firmware's wheel deadband (docs/facts.md, "Tank, cameras and LureBot"): commands under 5 mm/s stop the wheel.
WHEEL_DEADBAND = 0.005


@pytest.fixture(scope="module")
def linear_pid():
    # A goal deadband of 0.1 mm keeps the stop-and-reset out of the way of the step response.
    return PIDConfig.position(deadband=1e-4)


@pytest.fixture(scope="module")
def model(linear_pid):
    return identified_model(linear_pid, wheel_deadband=0.0)


def run_policy(policy, start, seconds, **overrides):
    env = lurebot_sim.load(seed=0, initial_robot_pose=start, time_limit=seconds + 1, **overrides)
    ts = env.reset()
    ph = env.physics
    rows = []
    for k in range(int(round(seconds / T))):
        action = policy(ts)
        rows.append((k * T, *ph.robot_pose()[0], *ph.lure_pose()[0][:2], *ph.robot_velocity()[0]))
        ts = env.step(action)
    return np.array(rows), env


def test_reaches_a_goal_behind_it():
    """BOBI's a-priori law (no desired speed), full firmware: it turns in place, drives, and stops short
    by no more than the wheel deadband allows (v = Kp_v e < 5 mm/s stops the wheels: e < 5.2 mm)."""
    goal = np.array([0.1, 0.08])
    pid = PIDConfig.apriori()
    rows, env = run_policy(GoalPolicy(goal=goal, pid=pid), (-0.1, -0.05, 2.5), 12.0)
    dist = np.hypot(rows[:, 1] - goal[0], rows[:, 2] - goal[1])
    allowed = WHEEL_DEADBAND / pid.gains.kp_v + 0.001
    assert dist[-1] < allowed, f"ended {dist[-1] * 1e3:.1f} mm from the goal"
    assert np.hypot(rows[-1, 6], rows[-1, 7]) < 1e-3        # and stays there
    assert np.max(dist[rows[:, 0] > 10.0]) < allowed
    # It rotated in place first: the goal was 2.5 + atan2(0.13, 0.2) rad off its heading.
    assert np.hypot(rows[15, 1] + 0.1, rows[15, 2] + 0.05) < 0.002
    assert env.task.counts()["slips"] == 0


def test_follows_a_circle_of_the_tank_size(model):
    """Goal going round r = 0.2 m at 10 cm/s, a-priori law: the steady lag and radial offset are the
    ones :func:`circle_steady_state` derives from the gains (lag 12 mm: the 10 % of the speed not fed
    forward over Kp_v, grown by the turn; robot 2.8 mm outside: its heading lags by W / Kp_w)."""
    radius, speed = 0.2, 0.1
    path = circle_path(radius, speed)
    pid = PIDConfig.apriori()
    rows, env = run_policy(GoalPolicy(path=path, pid=pid), (radius, 0.0, math.pi / 2), 20.0)
    steady = rows[:, 0] > 5.0
    goals = np.array([path(t)[0] for t in rows[steady, 0]])
    lag = np.hypot(rows[steady, 1] - goals[:, 0], rows[steady, 2] - goals[:, 1])
    offset = np.hypot(rows[steady, 1], rows[steady, 2]) - radius
    expect = circle_steady_state(model, radius, speed, pid.feedforward)
    assert lag.mean() == pytest.approx(expect.lag, abs=1e-3)
    assert offset.mean() == pytest.approx(expect.radial_offset, abs=5e-4)
    assert lag.std() < 5e-4 and offset.std() < 5e-4          # a steady state, not an oscillation
    # The lure rides on the robot's circle (its centre trails the magnet by the lure's own offset).
    lure_offset = np.hypot(rows[steady, 4], rows[steady, 5]) - radius
    assert np.max(np.abs(lure_offset - offset)) < 2e-3
    assert env.task.counts()["slips"] == 0


def test_step_response_agrees_with_the_linear_model_in_its_range(linear_pid, model):
    """A 5 cm step (inside the linear range) and a 0.6 rad turn, wheel deadband off: the twin's
    response stays within 2 % of the step of python-control's, and the rise times agree to a period."""
    assert 0.05 < model.accel_max * T / model.gains.kp_v          # 5 cm is in the acceleration-linear range
    for channel, size in (("distance", 0.05), ("angular", 0.6)):
        run = twin_step(linear_pid, channel, size, duration=8.0, wheel_deadband=0.0)
        c = compare(run, model)
        assert c.regime == "linear", c.regime
        assert c.max_deviation < 0.02, (channel, c.max_deviation)
        assert abs(c.twin_rise - c.linear_rise) <= T + 1e-9
        assert abs(c.twin_settling - c.linear_settling) <= 3 * T + 1e-9


def test_where_the_linear_picture_stops(linear_pid, model):
    # The firmware's wheel deadband: the robot stops as soon as Kp_v e < 5 mm/s.
    run = twin_step(linear_pid, "distance", 0.05, duration=8.0)
    short = 0.05 - run.robot[-1]
    assert short == pytest.approx(WHEEL_DEADBAND / linear_pid.gains.kp_v, rel=0.1)
    assert "wheel deadband" in compare(run, model).regime
    # A 40 cm step asks for Kp_v 0.4 = 0.384 m/s > 0.35: the speed cap, and a larger deviation.
    big = compare(twin_step(linear_pid, "distance", 0.4, duration=8.0, wheel_deadband=0.0), model)
    assert "speed cap" in big.regime and big.max_deviation > 0.03
    # Starting 2.5 rad off the goal's bearing, the robot first turns in place: the response is late.
    turned = compare(twin_step(linear_pid, "distance", 0.05, duration=8.0, bearing=2.5, wheel_deadband=0.0), model)
    assert "rotate in place" in turned.regime and turned.max_deviation > 0.2


def test_actuation_identification_is_consistent():
    act = identify_actuation("distance")
    # Rolling without slip to within 2 %, a delay within one firmware tick plus a substep or two,
    # and the fit explains the motion to a few percent of a period's travel (~1 mm).
    assert act.gain == pytest.approx(1.0, abs=0.02)
    assert 0.0 < act.delay < 0.015
    assert act.residual < 1e-4


def test_step_figures_match_python_control(model):
    import control

    t, y = step_response(model, "distance", duration=12.0)
    info = control.step_info(y, t, final_output=1.0)
    rise, settle, over = step_figures(t, y)
    assert (rise, settle, over) == pytest.approx((info["RiseTime"], info["SettlingTime"], info["Overshoot"]))
    assert math.isnan(step_figures(t, 0.5 * y)[0])            # never reaches 90 %: no rise time


def test_dli_policy_drives_the_twin():
    """The DLI policy end to end in the twin (a DLI network with seeded random weights: the shipped
    weights are the DLI room's): goals at the DLI's rate, inside the tank, and the robot follows them."""
    torch = pytest.importorskip("torch")
    from lurebot_sim.controllers.dli_behaviour import BehaviourConfig
    from lurebot_sim.controllers.policy import DLIPolicy
    from lurebot_sim.dli.model import DLIModel
    from lurebot_sim.dli.network import Architecture, DLINet
    from lurebot_sim.dli.rollout import DLIPredictor

    torch.manual_seed(0)
    predictor = DLIPredictor(DLIModel(net=DLINet(Architecture()), dt=0.12, radius=0.25))
    for always_current_pos in (False, True):
        policy = DLIPolicy(predictor, behaviour=BehaviourConfig(always_current_pos=always_current_pos, var_coef=1.0),
                           seed=1)
        env = lurebot_sim.load(seed=2, time_limit=100.0)
        ts = env.reset()
        n = 180
        goals, robot = [], []
        for _ in range(n):
            ts = env.step(policy(ts))
            goals.append((policy.record["goal_x"][0], policy.record["goal_y"][0]))
            robot.append(env.physics.robot_pose()[0][:2])
        goals = np.array(goals)
        c = policy.counts
        samples = c["dli_samples"]
        assert samples == pytest.approx(n * T / 0.12, abs=1)                    # the 0.12 s grid
        assert c["dli_calls"] == samples - 5 - c["dli_skipped_missing"]
        assert c["dli_goals_sent"] + c["dli_goal_outside_tank"] == c["dli_calls"]
        assert c["pid_cycles"] == n and c["pid_no_goal"] == 18                 # no goal for 0.6 s
        sent = np.isfinite(goals[:, 0])
        assert np.all(np.hypot(goals[sent, 0], goals[sent, 1]) < 0.25)
        assert policy.describe()["behaviour"]["always_current_pos"] is always_current_pos
        moved = np.hypot(*(np.array(robot[-1]) - np.array(robot[17])))
        assert moved > 0.005                                                    # it drove after the goals
