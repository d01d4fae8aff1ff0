"""The state estimator between the tracker and the controller: one test per way a frame goes wrong, and the
filter's error on a noisy constant-velocity track against its analytic steady state."""

from __future__ import annotations

import lurebot_sim  # noqa: F401  (first: sets MUJOCO_GL before MuJoCo loads)

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from lurebot_sim.perception.calibration import calibrate_twin
from lurebot_sim.perception.estimator import Estimator, EstimatorConfig, make_estimator
from lurebot_sim.perception.pipeline import TrackedObserver
from lurebot_sim.perception.scene import load_scene_model
from lurebot_sim.tables import TableError

T = 1.0 / 30.0
V = [np.array([0.1, 0.05]), np.array([-0.05, 0.08])]  # m/s
X0 = [np.array([-0.1, 0.0]), np.array([0.05, -0.05])]  # m: 0.16 m apart, closing slowly


@pytest.fixture(scope="module")
def calibration():
    return calibrate_twin(load_scene_model(), n_views=12, grid=6)


def truth(k: int) -> np.ndarray:
    """(2, 3): the two identities on straight lines at constant speed, heading along the motion."""
    return np.array([[*(X0[i] + V[i] * k * T), np.arctan2(V[i][1], V[i][0])] for i in range(2)])


def feed(est: Estimator, k: int, poses=None, measured=(True, True), merged=(False, False), t=None):
    est.update(k * T if t is None else t, truth(k) if poses is None else poses, measured, merged,
               [0.0, 0.0, 0.0], True)


def converged(config: EstimatorConfig | None = None, frames: int = 60) -> Estimator:
    est = Estimator(config or EstimatorConfig(), n_targets=2)
    for k in range(frames):
        feed(est, k)
    return est


def test_a_dropped_frame_is_predicted_only_the_trackers_prediction_ignored():
    est = converged()
    k0 = 59
    x_before = [x.predicted(x.t)[0] for x in est.targets]
    garbage = truth(k0 + 1) + [[0.01, -0.01, 1.0], [0.02, 0.0, 0.0]]  # what the tracker coasted, not measured
    for j in range(1, 6):
        feed(est, k0 + j, poses=garbage if j == 1 else np.full((2, 3), np.nan), measured=(False, False))
    robot, poses, vel = est.estimate()
    dt = 5 * T
    for i in range(2):
        # The filter's own constant-velocity extrapolation of its state before the dropout ...
        expect = x_before[i][:2] + x_before[i][3:5] * dt
        np.testing.assert_allclose(poses[i, :2], expect, atol=1e-12)
        # ... which, after noiseless frames, is the truth's.
        np.testing.assert_allclose(poses[i, :2], truth(k0 + 5)[i, :2], atol=1e-6)
        np.testing.assert_allclose(vel[i], V[i], atol=1e-4)
    assert est.counts["predicted_only"] == 10


def test_a_merged_measurement_moves_the_estimate_by_the_merged_noise_gain():
    cfg = EstimatorConfig(sigma_pos=0.001, sigma_merged=0.004, q_lure=0.05, q_fish=0.05)
    offset = np.array([0.003, 0.0])  # the split put the part 3 mm off
    moved = {}
    for merged in (False, True):
        est = converged(cfg)
        x = est.targets[1]
        x.predict(60 * T)
        prior, p = x.x[:2].copy(), x.P[0, 0]
        z = truth(60)
        z[1, :2] = prior + offset
        feed(est, 60, poses=z, merged=(merged, merged))
        sigma = cfg.sigma_merged if merged else cfg.sigma_pos
        # Position-only update along x: the gain is P / (P + sigma²) (x and y are uncorrelated here).
        np.testing.assert_allclose(x.x[0] - prior[0], offset[0] * p / (p + sigma**2), rtol=1e-6)
        moved[merged] = x.x[0] - prior[0]
    assert moved[True] < 0.6 * moved[False]
    assert est.counts["merged_updates"] == 2


def test_swapped_fish_are_reassigned_a_swapped_lure_rejected_and_a_duplicate_rejected():
    # Three identities: the lure and two fish, on straight lines.
    v3 = [V[0], V[1], np.array([0.02, -0.1])]
    x3 = [X0[0], X0[1], np.array([0.1, 0.1])]

    def truth3(k):
        return np.array([[*(x3[i] + v3[i] * k * T), np.arctan2(v3[i][1], v3[i][0])] for i in range(3)])

    def run(last):
        est = Estimator(EstimatorConfig(q_lure=0.05, q_fish=0.05), n_targets=3)
        for k in range(60):
            est.update(k * T, truth3(k), [True] * 3, [False] * 3, [0.0, 0.0, 0.0], True)
        if last is not None:
            est.update(60 * T, last, [True] * 3, [False] * 3, [0.0, 0.0, 0.0], True)
        return est

    ref = run(truth3(60))
    est = run(truth3(60)[[0, 2, 1]])  # the two fish's labels crossed
    assert est.counts["reassigned"] == 1
    # The pair was put back: the same estimate as the frame with the right labels ...
    np.testing.assert_allclose(est.estimate()[1], ref.estimate()[1], atol=1e-12)
    # ... where taking the swapped measurements would have moved each fish most of the ~0.2 m between them.
    for i in range(3):
        assert np.hypot(*(est.estimate()[1][i, :2] - truth3(60)[i, :2])) < 1e-4

    # The lure's label crossed with a fish's: not reassigned (the tracker's lure is anchored on the robot);
    # both rejected, each held at its prediction.
    pred = [x.predicted(60 * T)[0][:2] for x in run(None).targets]
    est = run(truth3(60)[[1, 0, 2]])
    assert est.counts["reassigned"] == 0 and est.counts["rejected"] == 2
    for i in (0, 1):
        np.testing.assert_allclose(est.estimate()[1][i, :2], pred[i], atol=1e-12)

    # One identity's measurement sits on the other (a blob taken twice): rejected, that identity predicted.
    est = converged()
    pred = est.targets[1].predicted(60 * T)[0]
    dup = truth(60)
    dup[1] = dup[0]
    feed(est, 60, poses=dup)
    assert est.counts["rejected"] == 1 and est.counts["reassigned"] == 0
    np.testing.assert_allclose(est.estimate()[1][1, :2], pred[:2], atol=1e-12)


def test_a_rejected_identity_is_restarted_on_its_measurement_after_reacquire_frames():
    est = converged(EstimatorConfig(reacquire_frames=3, q_lure=0.05, q_fish=0.05))
    jump = np.array([0.1, 0.1, 0.0])  # the target really is elsewhere (the tracker re-acquired it)
    for k in range(60, 63):
        feed(est, k, poses=truth(k) + [np.zeros(3), jump])
    assert est.counts["rejected"] == 3 and est.counts["reacquired"] == 1
    np.testing.assert_allclose(est.estimate()[1][1, :2], (truth(62)[1] + jump)[:2], atol=1e-12)


def test_a_late_frame_gives_the_in_order_estimate():
    rng = np.random.default_rng(4)
    frames = [(k, truth(k) + np.c_[rng.normal(0, 0.001, (2, 2)), rng.normal(0, 0.05, 2)]) for k in range(40)]
    in_order = Estimator(EstimatorConfig(), 2)
    for k, z in frames:
        feed(in_order, k, poses=z)
    late = Estimator(EstimatorConfig(), 2)
    order = [f for f in frames if f[0] != 30] + [frames[30]]  # frame 30 arrives after frame 39
    order = order[:33] + [frames[30]] + order[33:-1]  # ... after frame 33, within the history
    for k, z in order:
        feed(late, k, poses=z)
    assert late.counts["late_frames"] == 1
    for a, b in zip(late.estimate(), in_order.estimate()):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)
    # Applied at the filter's own time instead, the estimate is not the in-order one.
    wrong = Estimator(EstimatorConfig(), 2)
    for k, z in order:
        feed(wrong, k, poses=z, t=max(k * T, wrong.t))
    assert np.max(np.abs(wrong.estimate()[1] - in_order.estimate()[1])) > 1e-7
    # A frame older than the kept history is dropped, counted.
    feed(late, 0, poses=frames[0][1])
    assert late.counts["late_too_old"] == 1


def test_the_filter_reaches_its_analytic_steady_state_error_on_a_noisy_constant_velocity_track():
    sigma, q = 0.002, 0.005
    cfg = EstimatorConfig(sigma_pos=sigma, q_lure=q, q_fish=q)
    F = np.array([[1.0, T], [0.0, 1.0]])
    Q = q * np.array([[T**3 / 3, T**2 / 2], [T**2 / 2, T]])
    H = np.array([[1.0, 0.0]])
    # The steady-state prior covariance solves the filtering Riccati equation; the posterior follows.
    P_prior = solve_discrete_are(F.T, H.T, Q, np.array([[sigma**2]]))
    p_post = P_prior[0, 0] - P_prior[0, 0] ** 2 / (P_prior[0, 0] + sigma**2)
    rng = np.random.default_rng(11)
    est = Estimator(cfg, 1, walls=None)  # the track leaves any tank: no walls
    n = 6000
    err, raw = [], []
    x, v = np.array([0.0, 0.0]), np.array([0.05, -0.03])
    for k in range(n):
        # The truth follows the filter's own model: white acceleration of density q.
        acc = rng.multivariate_normal(np.zeros(2), Q, size=2)  # per axis: (position, velocity) increments
        x, v = x + v * T + acc[:, 0], v + acc[:, 1]
        z = x + rng.normal(0.0, sigma, 2)
        est.update(k * T, [[*z, np.nan]], [True], [False], [0.0, 0.0, 0.0], False)
        if k >= 300:
            err.append(est.estimate()[1][0, :2] - x)
            raw.append(z - x)
    err, raw = np.array(err), np.array(raw)
    # The filter's own covariance is the analytic one ...
    np.testing.assert_allclose(est.targets[0].P[0, 0], p_post, rtol=1e-6)
    # ... and its error against the truth has that variance (5700 frames, correlated: 15 % tolerance).
    np.testing.assert_allclose(np.mean(err**2), p_post, rtol=0.15)
    assert np.mean(err**2) < 0.6 * np.mean(raw**2)


def test_the_estimator_is_named_by_the_perception_table_and_refuses_bad_settings():
    assert make_estimator("", None) is None
    est = make_estimator("kalman", {"q_fish": 2.0}, n_targets=2)
    assert est.config.q_fish == 2.0
    with pytest.raises(ValueError, match="estimator must be one of .*got 'kalmn'"):
        make_estimator("kalmn")
    with pytest.raises(TableError, match="q_fsh.*did you mean 'q_fish'"):
        make_estimator("kalman", {"q_fsh": 1.0})
    with pytest.raises(TableError, match="sigma_pos"):
        EstimatorConfig(sigma_pos=-1.0)
    from lurebot_sim.runner.config import PerceptionTable

    assert PerceptionTable(estimator="kalman").estimator == "kalman"
    with pytest.raises(TableError, match="estimator_settings.*q_fsh"):
        PerceptionTable(estimator="kalman", estimator_settings={"q_fsh": 1.0})
    with pytest.raises(TableError, match="estimator_settings.*without an estimator"):
        PerceptionTable(estimator_settings={"q_fish": 1.0})
    # the top tracker's settings are the tracker's own keys, checked the same way
    assert PerceptionTable(tracker={"lure_offset_gain": 0.3}).tracker == {"lure_offset_gain": 0.3}
    with pytest.raises(TableError, match="tracker.*lure_ofset_gain.*did you mean 'lure_offset_gain'"):
        PerceptionTable(tracker={"lure_ofset_gain": 0.3})
    with pytest.raises(TableError, match="tracker.*lure_offset_gain"):
        PerceptionTable(tracker={"lure_offset_gain": 2.0})


def test_an_unseen_target_stays_inside_the_walls_and_is_held_after_coast():
    from lurebot_sim.walls import DISC

    cfg = EstimatorConfig(q_fish=0.05, q_lure=0.05, coast=0.2)
    est = Estimator(cfg, 1)
    v = np.array([0.1, 0.0])  # straight at the wall
    for k in range(30):
        p = np.array([DISC.outer - 0.11, 0.0]) + v * k * T  # 1 cm from the wall at frame 29
        est.update(k * T, [[*p, 0.0]], [True], [False], [0.0, 0.0, 0.0], True)
    last = est.estimate()[1][0, :2]
    positions = []
    for k in range(30, 45):  # 0.5 s unseen: a constant-velocity prediction would leave the tank by 4 cm
        est.update(k * T, [[np.nan] * 3], [False], [False], [0.0, 0.0, 0.0], True)
        positions.append(est.estimate()[1][0, :2])
    positions = np.array(positions)
    assert np.all(np.hypot(*positions.T) <= DISC.outer + 1e-12)
    assert np.hypot(*positions[-1]) == pytest.approx(DISC.outer)
    assert est.estimate()[2][0, 0] <= 1e-12  # the velocity into the wall is gone
    assert positions[0][0] > last[0]
    # Beyond coast (0.2 s = 6 frames) the estimate no longer moves.
    np.testing.assert_allclose(positions[-1], positions[-5], atol=1e-12)


def test_the_tracked_observer_hands_the_controller_the_estimate(calibration):
    env = lurebot_sim.load(seed=3, time_limit=float("inf"))
    ts = env.reset()
    obs = TrackedObserver(env, calibration=calibration, latency_frames=1, estimator="kalman")
    assert isinstance(obs.estimator, Estimator)
    for _ in range(20):
        o = obs(ts)
        ts = env.step(np.zeros(2))
    _, poses, vel = obs.estimator.estimate()
    np.testing.assert_allclose(o["fish_velocity"].reshape(-1)[:2], vel[1])
    np.testing.assert_allclose(o["lure_pose"].reshape(-1)[:2], poses[0, :2])
    truth = ts.observation
    for key in ("robot_pose", "lure_pose", "fish_pose"):  # two frames old (latency + this step): a few mm
        assert np.hypot(*(o[key].reshape(-1)[:2] - truth[key].reshape(-1)[:2])) < 0.01, key
    assert obs.counts["estimator_frames"] == 19  # the first frame was handed over twice, filtered once
    obs.close()


def _towed(k: int, offset=(-0.015, 0.004)) -> tuple[np.ndarray, np.ndarray]:
    """A robot on a 10 cm circle at 0.1 m/s and a lure towed at a fixed ``offset`` in the robot's frame."""
    w = 1.0  # rad/s
    a = w * k * T
    robot = np.array([0.1 * np.cos(a), 0.1 * np.sin(a), a + np.pi / 2])
    c, s = np.cos(robot[2]), np.sin(robot[2])
    lure = robot[:2] + [c * offset[0] - s * offset[1], s * offset[0] + c * offset[1]]
    return robot, np.array([*lure, robot[2]])


def test_a_coupled_lure_follows_its_magnet_through_a_dropout_and_a_slipped_one_does_not():
    rng = np.random.default_rng(5)
    errs = {}
    for sigma_coupled in (0.0, 0.002):
        est = Estimator(EstimatorConfig(sigma_coupled=sigma_coupled, q_lure=0.5), n_targets=1, walls=None)
        for k in range(150):
            robot, lure = _towed(k)
            z = lure + [*rng.normal(0, 0.001, 2), 0.0]
            est.update(k * T, [z], [True], [False], robot + [*rng.normal(0, 0.0005, 2), 0.0], True)
        if sigma_coupled:  # the offset is learnt in the robot's frame
            np.testing.assert_allclose(est.lure_offset, [-0.015, 0.004], atol=0.001)
        worst = 0.0
        for k in range(150, 165):  # half a second unseen while the robot turns: the lure under a fish
            robot, lure = _towed(k)
            est.update(k * T, [[np.nan] * 3], [False], [False], robot, True)
            worst = max(worst, float(np.hypot(*(est.estimate()[1][0, :2] - lure[:2]))))
        errs[sigma_coupled] = worst
    assert errs[0.002] < 0.002  # carried by its magnet
    assert errs[0.0] > 0.005  # the free target runs straight off the curve
    assert est.counts["coupled_updates"] >= 160
    # A lure 5 cm from the robot (beyond the 3 cm capture radius) has slipped: the robot no longer moves it.
    n = est.counts["coupled_updates"]
    for k in range(165, 200):
        robot, _ = _towed(k)
        est.update(k * T, [[0.2, 0.0, 0.0]], [True], [False], robot, True)
    assert est.counts["coupled_updates"] < n + 10  # only until the estimate has left the magnet's reach
    np.testing.assert_allclose(est.estimate()[1][0, :2], [0.2, 0.0], atol=0.002)


def test_fit_estimator_starts_from_the_experiments_settings_and_fits_the_coupling_when_on(experiments_dir):
    from dataclasses import replace

    from lurebot_sim.calibration.estimator_fit import FITTED, FITTED_COUPLED, fitted_names, start_config
    from lurebot_sim.runner.config import load_experiment

    start = start_config(load_experiment(experiments_dir / "dli_bp_best.toml"))
    assert start.predict_ahead == pytest.approx(0.033)
    assert fitted_names(start) == FITTED
    assert fitted_names(replace(start, sigma_coupled=0.01)) == FITTED + FITTED_COUPLED
    # the recorded frames hold no commands: a filter told them is refused, by name, before any work
    told = load_experiment(experiments_dir / "dli_bp_best.toml").with_overrides(
        {"perception.estimator_settings": {"predict_ahead": 0.033, "command_accel": 1.75}})
    with pytest.raises(ValueError, match="command_accel = 1.75"):
        start_config(told)


def test_a_slipped_lure_crossed_by_a_fish_keeps_its_identity_when_it_is_known_to_be_passive():
    """A lure resting off its magnet (the robot 20 cm away); a fish swims through it at 0.25 m/s and the
    tracker's two identities cross there. The lure off its magnet cannot move by itself: with ``q_lure_free``
    the filter keeps it where it rests and the fish on the fish; without, the lure's estimate leaves with the
    fish (the tracker's labels)."""
    lure, robot = np.array([0.1, 0.0, 0.0]), np.array([-0.1, 0.0, 0.0])
    got = {}
    for q_free in (0.0, 0.01):
        est = Estimator(EstimatorConfig(q_lure_free=q_free), n_targets=2, walls=None)
        for k in range(90):
            fish = np.array([-0.1 + 0.25 * k * T, 0.003, 0.0])
            crossed = fish[0] > lure[0] + 0.005  # past the lure: the tracker swapped the two labels
            z = np.array([fish, lure]) if crossed else np.array([lure, fish])
            est.update(k * T, z, [True, True], [False, False], robot, True)
        _, poses, _ = est.estimate()
        got[q_free] = poses[:, :2].copy()
        fish_now = fish[:2]
    np.testing.assert_allclose(got[0.01][0], lure[:2], atol=0.002)  # the lure stays where it rests
    np.testing.assert_allclose(got[0.01][1], fish_now, atol=0.005)  # the fish is the fish
    assert np.hypot(*(got[0.0][0] - lure[:2])) > 0.05  # without: the lure's estimate went with the fish
    assert est.counts["free_lure_frames"] == 89 and est.counts["reassigned"] > 0


def _at_rest_then_commanded(config: EstimatorConfig, left: float, right: float, wheel_base=0.1):
    """A robot seen at rest at the origin, heading along x, for a second; then commanded at t = 1 s."""
    est = Estimator(config, n_targets=1, wheel_base=wheel_base)
    for k in range(31):
        est.update(k * T, [[0.2, 0.0, 0.0]], [True], [False], [0.0, 0.0, 0.0], True)
    est.command(30 * T, left, right)
    return est


def test_the_robot_is_predicted_from_its_commands_as_the_firmware_ramps_its_wheels():
    # from rest, both wheels ramped at 1.75 m/s^2 for 0.1 s: 0.5 a t^2 = 8.75 mm ahead, at 0.175 m/s
    est = _at_rest_then_commanded(EstimatorConfig(command_accel=1.75), 0.2, 0.2)
    robot, _, _ = est.estimate(30 * T + 0.1)
    assert robot[0] == pytest.approx(0.00875, abs=2e-4) and abs(robot[1]) < 1e-4
    state, _ = est.robot.predicted(30 * T + 0.1)
    assert np.hypot(*state[3:5]) == pytest.approx(0.175, abs=1e-3)
    # a turn on the spot: each wheel reaches 0.1 m/s at 0.1 / 1.75 s, then 2 rad/s (wheels 0.1 m apart)
    est = _at_rest_then_commanded(EstimatorConfig(command_accel=1.75), -0.1, 0.1)
    robot, _, _ = est.estimate(30 * T + 0.1)
    assert robot[2] == pytest.approx(2.0 * (0.1 - 0.5 * 0.1 / 1.75), rel=0.01)
    assert np.hypot(*robot[:2]) < 1e-4
    # a command delayed by the link takes effect that much later
    est = _at_rest_then_commanded(EstimatorConfig(command_accel=1.75, command_delay=0.05), 0.2, 0.2)
    assert est.estimate(30 * T + 0.1)[0][0] == pytest.approx(0.5 * 1.75 * 0.05**2, abs=2e-4)
    # without command_accel the commands are not used: the robot at rest stays at rest
    est = _at_rest_then_commanded(EstimatorConfig(), 0.2, 0.2)
    assert abs(est.estimate(30 * T + 0.1)[0][0]) < 1e-4
    with pytest.raises(ValueError, match="wheel_base"):
        Estimator(EstimatorConfig(command_accel=1.75), n_targets=1)


def test_the_twins_robot_is_handed_over_closer_to_the_truth_with_its_commands():
    """The twin's robot driven by changing wheel commands, seen by its camera (0.7 mm noise, one frame late):
    the estimate handed over one frame ahead is nearer the true pose when the filter knows the commands."""
    rng = np.random.default_rng(4)
    env = lurebot_sim.load(seed=5, time_limit=float("inf"))
    ts = env.reset()
    physics = env.physics
    n = 240
    wheels = np.repeat(rng.uniform(-0.15, 0.25, (n // 12 + 1, 2)), 12, axis=0)[:n]  # a new command every 0.4 s
    truth = []
    for k in range(n):
        truth.append(np.asarray(ts.observation["robot_pose"], float).reshape(-1)[:3].copy())
        ts = env.step(wheels[k])
    truth = np.array(truth)
    errors = {}
    for name, accel in (("without", 0.0), ("with", 1.75)):
        est = Estimator(EstimatorConfig(command_accel=accel, predict_ahead=T), n_targets=1,
                        wheel_base=physics.wheel_base())
        noise = np.random.default_rng(9)
        err = []
        for k in range(n - 1):
            seen = truth[k] + np.array([*noise.normal(0.0, 0.0007, 2), noise.normal(0.0, 0.01)])
            est.update(k * T, [[0.0, 0.0, 0.0]], [False], [False], seen, True)  # frame k, handed over at k + 1
            robot, _, _ = est.estimate()
            if k > 30:
                err.append(np.hypot(*(robot[:2] - truth[k + 1, :2])))
            est.command((k + 1) * T, *wheels[k + 1])
        errors[name] = float(np.sqrt(np.mean(np.square(err))))
    assert errors["with"] < 0.8 * errors["without"], errors
