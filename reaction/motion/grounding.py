"""Standing clips on the ground: one vertical offset per clip, shared by its persons."""

from __future__ import annotations

import torch

from reaction.humanoid import skeleton as sk
from reaction.humanoid.kinematics import HumanoidKinematics
from reaction.humanoid.mjcf import HumanoidConfig
from reaction.motion.clip import CANONICAL_FPS, InteractionClip


def ground_offset(body_pos_w: torch.Tensor, humanoid: HumanoidConfig = HumanoidConfig(), percentile: float = 5.0) -> float:
    """Height (m) to subtract so that the feet stand on z = 0.

    Per frame the lowest sole point is estimated from the ankle and toe origins and their rest
    heights above the sole; a low percentile over all frames ignores short glitches and jumps.
    """
    rest = HumanoidKinematics(humanoid, dtype=torch.float64).rest_positions()
    toe = sk.body_index("L_Toe")
    toe_geom = sk.GEOMETRY[toe]
    sole_z = rest[toe, 2] + (toe_geom.center[2] - toe_geom.half_extents[2]) * humanoid.body_scale
    feet = [sk.body_index(n) for n in sk.FEET_BODY_NAMES]
    height_above_sole = (rest[feet, 2] - sole_z).to(body_pos_w.dtype)
    lowest = (body_pos_w[..., feet, 2] - height_above_sole).amin(-1)
    return float(torch.quantile(lowest.reshape(-1).double(), percentile / 100.0))


def grounded_clip(
    root_pos_w: torch.Tensor,
    root_quat_w: torch.Tensor,
    joint_angles: torch.Tensor,
    name: str,
    metadata: dict,
    source: str,
    fps: float = CANONICAL_FPS,
    humanoid: HumanoidConfig = HumanoidConfig(),
) -> InteractionClip:
    """A clip from root poses and angles (P, T, ...), lifted or lowered onto the ground as a whole."""
    root_pos_w = torch.as_tensor(root_pos_w).detach().cpu().double().clone()
    root_quat_w = torch.as_tensor(root_quat_w).detach().cpu().double()
    joint_angles = torch.as_tensor(joint_angles).detach().cpu().double()
    body_pos_w, _ = HumanoidKinematics(humanoid, dtype=torch.float64).forward(root_pos_w, root_quat_w, joint_angles)
    root_pos_w[..., 2] -= ground_offset(body_pos_w, humanoid)
    return InteractionClip.from_joint_angles(
        root_pos_w, root_quat_w, joint_angles, fps=fps, name=name, metadata=metadata, humanoid=humanoid, source=source
    )
