"""The robots' host-side brain: PID variants, the DLI behaviour, the path trackers, policies.

Plain numpy and numba, importable without MuJoCo or torch. The robots' own firmware and the link are the
plant's (:mod:`lurebot_sim.physics.firmware`, :mod:`lurebot_sim.physics.link`).
"""

from lurebot_sim.controllers.dli_behaviour import BehaviourConfig, DLIBehaviour
from lurebot_sim.controllers.pid import BOBI_PUBLISHED_GAINS, GoalPID, PIDConfig, PIDGains, PIDStep
from lurebot_sim.controllers.policy import RECORD_FIELDS, DLIPolicy, GoalPolicy, ObservationKeys, Policy, circle_path, line_path

__all__ = ["BOBI_PUBLISHED_GAINS", "BehaviourConfig", "DLIBehaviour", "DLIPolicy", "GoalPID",
           "GoalPolicy", "ObservationKeys", "PIDConfig", "PIDGains", "PIDStep", "Policy", "RECORD_FIELDS",
           "circle_path", "line_path"]
