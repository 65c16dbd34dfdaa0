"""Motion data loaders; importing this package registers every format (see ``registry``)."""

from reaction.motion.loaders import amass, bvh_pairs, chi3d, interhuman  # noqa: F401  (they register their formats)
from reaction.motion.loaders.registry import FORMATS, ConversionJob, LoadOptions, MotionFormat, register

__all__ = ["FORMATS", "ConversionJob", "LoadOptions", "MotionFormat", "register"]
