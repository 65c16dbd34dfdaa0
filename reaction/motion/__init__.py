"""Motion data on the humanoid: the canonical clip, loaders, retargeting, motion library."""

from reaction.motion.clip import CANONICAL_FPS, InteractionClip
from reaction.motion.errors import MotionDataError

__all__ = ["CANONICAL_FPS", "InteractionClip", "MotionDataError"]
