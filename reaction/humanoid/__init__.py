"""The SMPL-topology humanoid: body table, MJCF generation, Torch forward kinematics."""

from reaction.humanoid.mjcf import HumanoidConfig, humanoid_mjcf, rest_root_height
from reaction.humanoid.skeleton import BODY_NAMES, DOF_NAMES, NUM_BODIES, NUM_DOFS, PARENT_INDICES

__all__ = ["BODY_NAMES", "DOF_NAMES", "NUM_BODIES", "NUM_DOFS", "PARENT_INDICES", "HumanoidConfig", "humanoid_mjcf", "rest_root_height"]

from reaction.humanoid.kinematics import HumanoidKinematics  # noqa: E402

__all__ += ["HumanoidKinematics"]
