"""NaoReach: the Nao humanoid's right arm reaching past box obstacles, as a Gymnasium environment."""

from . import kinematics, robot_spec

__all__ = ["kinematics", "robot_spec"]
