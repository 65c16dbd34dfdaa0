"""Rotation and frame utilities in the project's convention (z-up, quaternions x, y, z, w)."""

from reaction.math.rotations import *  # noqa: F401,F403
