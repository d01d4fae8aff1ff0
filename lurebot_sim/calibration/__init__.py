"""Jobs that fit or check the twin against its references: the virtual fish fitted to recorded pairs
(:mod:`~lurebot_sim.calibration.fish`, ``lurebot-sim calibrate-fish``), the twin's unknowns fitted to the
real rig's published shifts or pose logs (:mod:`~lurebot_sim.calibration.twin`, ``lurebot-sim calibrate-twin``),
and the physics measured against its force balances (:mod:`~lurebot_sim.calibration.physics_checks`).

This room sits above the runner (it runs episodes to score a trial); the study machinery both fits share is
:mod:`~lurebot_sim.calibration.study`.
"""
