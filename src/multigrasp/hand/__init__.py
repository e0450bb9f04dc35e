"""The hand: its kinematics, its closure onto an object, its description for robots
(URDF, MJCF), an executable configuration and the geometric pose rule."""
