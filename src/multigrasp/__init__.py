"""multigrasp: recall several grasping methods from one depth image."""

__version__ = "0.1.0"
