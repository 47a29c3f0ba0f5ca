"""MuJoCo simulation of a robot (and props) on a floor."""

from locoman.sim.simulation import RobotState, Simulation

__all__ = ["RobotState", "Simulation"]
