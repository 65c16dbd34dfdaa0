"""Standing clips on the ground: one vertical offset per person, from the exact collision geometry.

Why per person: partners are retargeted with one common scale, but real partners differ in
height and marker placement, so one shared offset leaves one of them floating and the other in
the floor. CMU salsa with one offset: the reactor floated more than 3 cm in up to 61% of a clip's
frames, the actor sank more than 1 cm in 21-37%. With one offset per person: about 10% of frames
sink more than 1 cm and 3-11% float more than 3 cm (one outlier person at 37%). A vertical offset
per person keeps the horizontal placement, which is what the interaction depends on.
"""

from __future__ import annotations

import torch

from reaction.humanoid.geometry import collision_points_b, lowest_point_z
from reaction.humanoid.kinematics import HumanoidKinematics
from reaction.humanoid.mjcf import HumanoidConfig
from reaction.motion.clip import CANONICAL_FPS, InteractionClip
from reaction.motion.feet import (
    PLANT_PASSES,
    flat_feet_joint_angles,
    flat_feet_share,
    planted_feet_joint_angles,
    planted_feet_lift,
)

GROUND_PERCENTILE = 25.0
"""Percentile of a person's per-frame lowest geometry point that is put at z = 0: low enough that
few frames sink into the floor (about 10% by more than 1 cm on salsa), high enough that jumps and
short mocap glitches do not lift the whole clip."""


def ground_offsets(
    body_pos_w: torch.Tensor, body_quat_w: torch.Tensor, humanoid: HumanoidConfig = HumanoidConfig(), percentile: float = GROUND_PERCENTILE
) -> torch.Tensor:
    """(P,) height (m) to subtract from each person so that they stand on z = 0.

    body_pos_w (P, T, 24, 3), body_quat_w (P, T, 24, 4): per frame, the lowest point of the
    humanoid's collision geometry (all bodies, so a kneeling or lying person counts too)."""
    points_b, radius_b = collision_points_b(humanoid, dtype=body_pos_w.dtype)
    lowest = lowest_point_z(body_pos_w, body_quat_w, points_b, radius_b)  # (P, T)
    return torch.quantile(lowest.double(), percentile / 100.0, dim=-1).to(body_pos_w.dtype)


def grounded_clip(
    root_pos_w: torch.Tensor,
    root_quat_w: torch.Tensor,
    joint_angles: torch.Tensor,
    name: str,
    metadata: dict,
    source: str,
    fps: float = CANONICAL_FPS,
    humanoid: HumanoidConfig = HumanoidConfig(),
    flat_feet: bool = True,
    planted_feet: bool = True,
) -> InteractionClip:
    """A clip from root poses and angles (P, T, ...), each person lifted or lowered onto the ground;
    with ``flat_feet``, feet near the ground are turned flat onto it (``reaction.motion.feet``)
    and the person is put on the ground again; with ``planted_feet`` too, each stance foot is then
    lifted or lowered onto the ground by its leg, frame by frame."""
    root_pos_w = torch.as_tensor(root_pos_w).detach().cpu().double().clone()
    root_quat_w = torch.as_tensor(root_quat_w).detach().cpu().double()
    joint_angles = torch.as_tensor(joint_angles).detach().cpu().double()
    kinematics = HumanoidKinematics(humanoid, dtype=torch.float64)
    body_pos_w, body_quat_w = kinematics.forward(root_pos_w, root_quat_w, joint_angles)
    root_pos_w[..., 2] -= ground_offsets(body_pos_w, body_quat_w, humanoid)[:, None]
    if flat_feet:
        body_pos_w, body_quat_w = kinematics.forward(root_pos_w, root_quat_w, joint_angles)
        share = flat_feet_share(body_pos_w, body_quat_w, fps, humanoid)
        joint_angles = flat_feet_joint_angles(body_quat_w, joint_angles, share)
        body_pos_w, body_quat_w = kinematics.forward(root_pos_w, root_quat_w, joint_angles)
        root_pos_w[..., 2] -= ground_offsets(body_pos_w, body_quat_w, humanoid)[:, None]
    if planted_feet:
        for _ in range(PLANT_PASSES):
            body_pos_w, body_quat_w = kinematics.forward(root_pos_w, root_quat_w, joint_angles)
            lift = planted_feet_lift(body_pos_w, body_quat_w, fps, humanoid)
            joint_angles = planted_feet_joint_angles(body_pos_w, body_quat_w, joint_angles, lift)
        body_pos_w, body_quat_w = kinematics.forward(root_pos_w, root_quat_w, joint_angles)
        root_pos_w[..., 2] -= ground_offsets(body_pos_w, body_quat_w, humanoid)[:, None]
    return InteractionClip.from_joint_angles(
        root_pos_w, root_quat_w, joint_angles, fps=fps, name=name, metadata=metadata, humanoid=humanoid, source=source
    )
