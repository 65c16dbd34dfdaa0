"""Batched forward kinematics of the humanoid in Torch (agrees with Newton's eval_fk)."""

from __future__ import annotations

import torch

from reaction.humanoid import skeleton as sk
from reaction.humanoid.mjcf import HumanoidConfig, scaled_offsets
from reaction.math import quat_apply, quat_from_euler_xyz, quat_mul


class HumanoidKinematics:
    """Forward kinematics for one body size; ``forward`` is batched over any leading shape."""

    def __init__(self, config: HumanoidConfig = HumanoidConfig(), device: torch.device | str = "cpu", dtype=torch.float32):
        self.config = config
        self.offsets = torch.as_tensor(scaled_offsets(config), dtype=dtype, device=device)  # (24, 3)
        self.parents = sk.PARENT_INDICES

    def to(self, device) -> HumanoidKinematics:
        self.offsets = self.offsets.to(device)
        return self

    def forward(
        self, root_pos_w: torch.Tensor, root_quat_w: torch.Tensor, joint_angles: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Body origins and rotations in the world frame.

        root_pos_w (..., 3) m, root_quat_w (..., 4) xyzw, joint_angles (..., 69) rad
        -> body_pos_w (..., 24, 3), body_quat_w (..., 24, 4).
        """
        local_quat = quat_from_euler_xyz(joint_angles.reshape(*joint_angles.shape[:-1], sk.NUM_BODIES - 1, 3))
        offsets = self.offsets.to(joint_angles.dtype)
        positions = [root_pos_w]
        rotations = [root_quat_w]
        # The body table is in topological order, so a parent is always computed first.
        for body in range(1, sk.NUM_BODIES):
            parent = self.parents[body]
            parent_quat = rotations[parent]
            positions.append(positions[parent] + quat_apply(parent_quat, offsets[body].expand_as(root_pos_w)))
            rotations.append(quat_mul(parent_quat, local_quat[..., body - 1, :]))
        return torch.stack(positions, dim=-2), torch.stack(rotations, dim=-2)

    def rest_positions(self) -> torch.Tensor:
        """(24, 3) body origins in the root frame at the rest pose."""
        zeros = torch.zeros(3, dtype=self.offsets.dtype, device=self.offsets.device)
        identity = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=self.offsets.dtype, device=self.offsets.device)
        return self.forward(zeros, identity, torch.zeros(sk.NUM_DOFS, dtype=self.offsets.dtype, device=self.offsets.device))[0]
