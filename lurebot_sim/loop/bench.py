"""Benchmark section: what the control stack costs per 30 Hz step, beside the twin's own step."""

from __future__ import annotations

import numpy as np

from lurebot_sim import constants
from lurebot_sim.timing import Row, median_time, paired_ratio

SECTION = "control stack (PID, DLI policy) per control step"


def _dli_predictor():
    # The shipped weights when present; otherwise a network of the same shape with seeded weights
    # (the cost does not depend on the weights' values).
    from lurebot_sim.dli.rollout import DLIPredictor

    try:
        return DLIPredictor(None, seed=0), "shipped weights"
    except FileNotFoundError:
        import torch

        from lurebot_sim.dli.model import DLIModel
        from lurebot_sim.dli.network import Architecture, DLINet

        torch.manual_seed(0)
        return DLIPredictor(DLIModel(net=DLINet(Architecture()), dt=constants.ANALYSIS_DT, radius=constants.TANK_RADIUS), seed=0), "seeded weights"


def run(quick: bool) -> list[Row]:
    import dm_env

    from lurebot_sim.task import load
    from lurebot_sim.controllers.dli_behaviour import BehaviourConfig
    from lurebot_sim.controllers.pid import GoalPID, PIDConfig
    from lurebot_sim.controllers.policy import DLIPolicy, GoalPolicy

    n = 300 if quick else 3000
    repeats = 3 if quick else 5
    rows = []

    pid = GoalPID(PIDConfig.apriori())
    poses = [(0.001 * k, 0.0005 * k, 0.01 * k) for k in range(n)]

    def cycles():
        pid.reset()
        pid.set_goal((0.1, 0.05), 0.1)
        for p in poses:
            pid.step(p)

    rows.append(Row("GoalPID.step", median_time(cycles, repeats) / n * 1e6, "us", "one 30 Hz cycle of the law"))

    obs = {"robot_pose": np.zeros(3), "lure_pose": np.zeros(3), "fish_pose": np.array([0.05, 0.0, 0.0])}
    arrays = [np.array(p) for p in poses]

    def drive(policy):
        def go():
            for k, a in enumerate(arrays):
                obs["robot_pose"] = a
                obs["lure_pose"] = a
                policy(dm_env.restart(obs) if k == 0 else dm_env.transition(0.0, obs))
        return go

    rows.append(Row("GoalPolicy call", median_time(drive(GoalPolicy(goal=(0.1, 0.05))), repeats) / n * 1e6, "us",
                    "observation -> wheel commands"))
    predictor, source = _dli_predictor()
    dli_policy = DLIPolicy(predictor, behaviour=BehaviourConfig(always_current_pos=True, var_coef=0.0), seed=0)
    rows.append(Row("DLIPolicy call", median_time(drive(dli_policy), repeats) / n * 1e6, "us",
                    f"per control step, DLI every 0.12 s at batch 1 ({source})"))

    env = load(seed=0, time_limit=float("inf"))
    steps = n // 3

    def env_only():
        ts = env.reset()
        for _ in range(steps):
            ts = env.step(np.array([0.05, 0.06]))

    goal_policy = GoalPolicy(goal=(0.1, 0.05))

    def env_with_policy():
        ts = env.reset()
        for _ in range(steps):
            ts = env.step(goal_policy(ts))

    a, b, ratio = paired_ratio(env_with_policy, env_only, repeats)
    rows.append(Row("twin step + GoalPolicy", a / steps * 1e6, "us", "physics, firmware and the PID policy"))
    rows.append(Row("twin step alone", b / steps * 1e6, "us", "physics and firmware, fixed command"))
    rows.append(Row("with policy / alone", ratio, "x", "paired, same process"))
    return rows
