"""Observation, reward and termination terms of the PHC-style tracker: pure tensor functions.

Every function takes tensors with any leading batch shape (...) and the humanoid's 24 bodies,
and can be called without a simulator. Frames: the *heading frame* of a humanoid is its root
position with the yaw of its root x axis (roll and pitch removed); observations are expressed in
it so that the policy is invariant to where the pair stands and which way it faces.
"""

from __future__ import annotations

import torch

from reaction.humanoid import skeleton as sk
from reaction.math import device_indices, heading_quat_inverse, quat_apply, quat_conjugate, quat_mul, quat_to_tan_norm

SELF_OBS_DIM = 1 + (sk.NUM_BODIES - 1) * 3 + sk.NUM_BODIES * (6 + 3 + 3)  # 358
GOAL_OBS_DIM = sk.NUM_BODIES * (3 + 6 + 3 + 3 + 3 + 6)  # 576


def _to_heading(inverse_heading: torch.Tensor, vectors_w: torch.Tensor) -> torch.Tensor:
    """Rotate (..., B, 3) world vectors into the heading frame given (..., 4) inverse heading."""
    return quat_apply(inverse_heading[..., None, :].expand(*vectors_w.shape[:-1], 4), vectors_w)


def self_observation(
    body_pos_w: torch.Tensor, body_quat_w: torch.Tensor, body_lin_vel_w: torch.Tensor, body_ang_vel_w: torch.Tensor
) -> torch.Tensor:
    """(..., 358): root height; body positions relative to the root (root excluded); body
    rotations as tan-norm 6D; body linear and angular velocities; all in the heading frame."""
    root_pos, root_quat = body_pos_w[..., 0, :], body_quat_w[..., 0, :]
    inverse_heading = heading_quat_inverse(root_quat)
    local_pos = _to_heading(inverse_heading, body_pos_w[..., 1:, :] - root_pos[..., None, :])
    local_rot = quat_mul(inverse_heading[..., None, :].expand_as(body_quat_w), body_quat_w)
    parts = [
        root_pos[..., 2:3],
        local_pos.flatten(-2),
        quat_to_tan_norm(local_rot).flatten(-2),
        _to_heading(inverse_heading, body_lin_vel_w).flatten(-2),
        _to_heading(inverse_heading, body_ang_vel_w).flatten(-2),
    ]
    return torch.cat(parts, dim=-1)


def goal_observation(
    body_pos_w: torch.Tensor,
    body_quat_w: torch.Tensor,
    body_lin_vel_w: torch.Tensor,
    body_ang_vel_w: torch.Tensor,
    ref_body_pos_w: torch.Tensor,
    ref_body_quat_w: torch.Tensor,
    ref_body_lin_vel_w: torch.Tensor,
    ref_body_ang_vel_w: torch.Tensor,
) -> torch.Tensor:
    """(..., 576): per body, against the reference frame (t + 1): position difference, rotation
    difference (6D), linear and angular velocity differences, reference position relative to the
    simulated root, reference rotation; all in the simulated humanoid's heading frame."""
    root_pos, root_quat = body_pos_w[..., 0, :], body_quat_w[..., 0, :]
    inverse_heading = heading_quat_inverse(root_quat)
    heading_b = inverse_heading[..., None, :].expand_as(body_quat_w)
    rotation_difference = quat_mul(ref_body_quat_w, quat_conjugate(body_quat_w))
    parts = [
        _to_heading(inverse_heading, ref_body_pos_w - body_pos_w),
        quat_to_tan_norm(quat_mul(quat_mul(heading_b, rotation_difference), quat_conjugate(heading_b))),
        _to_heading(inverse_heading, ref_body_lin_vel_w - body_lin_vel_w),
        _to_heading(inverse_heading, ref_body_ang_vel_w - body_ang_vel_w),
        _to_heading(inverse_heading, ref_body_pos_w - root_pos[..., None, :]),
        quat_to_tan_norm(quat_mul(heading_b, ref_body_quat_w)),
    ]
    return torch.cat([p.reshape(*p.shape[:-2], sk.NUM_BODIES, -1) for p in parts], dim=-1).flatten(-2)


# ----------------------------------------------------------------------------------------------
# Rewards: each tracking term is exp(-k * mean over bodies of a squared error). Vector errors
# are averaged over their x, y, z components as in PHC, whose k values the config uses: summing
# the components instead would make every vector term three times sharper.
def body_position_reward(body_pos_w, ref_body_pos_w, k: float) -> torch.Tensor:
    return torch.exp(-k * ((ref_body_pos_w - body_pos_w) ** 2).mean(-1).mean(-1))


def root_relative_positions(body_pos_w: torch.Tensor, body_quat_w: torch.Tensor) -> torch.Tensor:
    """(..., 24, 3) body positions relative to the root, in the root's heading frame (m)."""
    inverse_heading = heading_quat_inverse(body_quat_w[..., 0, :])
    return _to_heading(inverse_heading, body_pos_w - body_pos_w[..., 0:1, :])


def body_local_position_reward(body_pos_w, body_quat_w, ref_body_pos_w, ref_body_quat_w, k: float) -> torch.Tensor:
    """Pose error with the root's position and heading taken out (mjlab and ProtoMotions track
    root-relative bodies too): once the root has drifted 0.3 m, the world-frame position term is
    about exp(-100 * 0.03) = 0.05 whatever the pose, and this one still rewards the right pose."""
    error = root_relative_positions(ref_body_pos_w, ref_body_quat_w) - root_relative_positions(body_pos_w, body_quat_w)
    return torch.exp(-k * (error**2).mean(-1).mean(-1))


def body_rotation_reward(body_quat_w, ref_body_quat_w, k: float) -> torch.Tensor:
    """Geodesic angle between simulated and reference rotations, squared, averaged over bodies."""
    dot = (body_quat_w * ref_body_quat_w).sum(-1).abs().clamp(max=1.0)
    angle = 2.0 * torch.acos(dot)
    return torch.exp(-k * (angle**2).mean(-1))


def velocity_reward(velocity_w, ref_velocity_w, k: float) -> torch.Tensor:
    return torch.exp(-k * ((ref_velocity_w - velocity_w) ** 2).mean(-1).mean(-1))


def power_penalty(joint_torque: torch.Tensor, joint_velocities: torch.Tensor, episode_steps: torch.Tensor | None = None, skip_steps: int = 0) -> torch.Tensor:
    """sum over DoFs of |tau * qdot| (...); the task multiplies it by a small negative weight.

    ``episode_steps`` (...) and ``skip_steps``: zero during an episode's first steps, where the PD
    loop settles from the reference state it was put in (PHC skips 3 steps likewise)."""
    power = (joint_torque * joint_velocities).abs().sum(-1)
    if episode_steps is not None and skip_steps > 0:
        power = torch.where(episode_steps > skip_steps, power, torch.zeros_like(power))
    return power


# ----------------------------------------------------------------------------------------------
TERMINATION_BODIES = tuple(b for b, n in enumerate(sk.BODY_NAMES) if n not in sk.FEET_BODY_NAMES)


def far_from_reference(body_pos_w, ref_body_pos_w, threshold_m: float) -> torch.Tensor:
    """True where any body (ankles and toes excepted) is more than ``threshold_m`` from its reference."""
    distance = (body_pos_w - ref_body_pos_w)[..., device_indices(TERMINATION_BODIES, body_pos_w.device), :].norm(dim=-1)
    return (distance > threshold_m).any(-1)
