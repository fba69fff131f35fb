"""The simulator role: the ground truth (`world`), the robots' plants, sensors, pick-up and
delivery (`simulator`). The only role that knows where the subjects really are."""

from sar_viz.simulator.simulator import SimRobot, SimSubject, Simulator

__all__ = ["SimRobot", "SimSubject", "Simulator"]
