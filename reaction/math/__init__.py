"""Rotation and frame utilities in the project's convention (z-up, quaternions x, y, z, w), and
index tensors kept on the device."""

from reaction.math.indexing import device_indices  # noqa: F401
from reaction.math.rotations import *  # noqa: F401,F403
