"""PhysReaction core library: humanoid, motion, math, simulation, learning, metrics, io.

Conventions (stated once for the whole project): z-up world, SI units (metres, seconds,
kilograms, radians), quaternions stored (x, y, z, w). Suffix ``_w`` marks world-frame
quantities, ``_b`` body-frame ones, and the prefix ``ref_`` marks reference (mocap) quantities.
Simulation tensors have leading shape (worlds W, humanoids per world H = 2: actor, reactor).
"""

__version__ = "0.1.0"
