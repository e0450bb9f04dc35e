"""Physics validation of grasps in MuJoCo: ``model`` builds the scene (table, object
from its parts, the actuated hand), ``check`` runs the protocol and says why a grasp
fails."""

from multigrasp.physics.check import PhysicsResult, check_grasp

__all__ = ["PhysicsResult", "check_grasp"]
