"""The twin's dm_control task: what an episode is, its observation, action and clock, for any number of agents."""

from lurebot_sim.task.biohybrid import BiohybridTask, load
from lurebot_sim.task.twins import CONTROL_TIMESTEP, RECORD_SHAPES, Twins

__all__ = ["CONTROL_TIMESTEP", "RECORD_SHAPES", "BiohybridTask", "Twins", "load"]
