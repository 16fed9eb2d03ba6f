"""Plant integration (Pinocchio forward dynamics, constrained dynamics) and logging."""

from wbcvfi.sim.log import Recorder
from wbcvfi.sim.plant import PlantState, TorquePlant, VelocityPlant, constrained_forward_dynamics

__all__ = ["PlantState", "Recorder", "TorquePlant", "VelocityPlant", "constrained_forward_dynamics"]
