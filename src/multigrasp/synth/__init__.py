"""Synthetic grasp observations: objects, camera and sensor, kinematic hand, labels."""
