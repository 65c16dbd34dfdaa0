"""Feet that stand flat: turn the feet of a motion flat onto the ground wherever they are near it.

Retargeted mocap puts stance feet on the ground rolled or pitched by several degrees (CMU salsa:
a median tilt of 7-12 deg over the frames with a foot down; the retargeting fits joint positions,
and the roll of a foot about its own ankle-to-toe line is barely seen by them). A simulated
humanoid cannot stand on a rolled foot: the box rests on one edge, the ankle's PD target keeps
twisting it, and the support polygon shrinks to a line. Each foot body (ankle and toe boxes) whose
sole lies near the ground is turned by the smallest rotation that takes its up axis to the world's:
entirely where every corner of the sole is within 5 cm of the ground, in part up to 8 cm, so that a
foot lifts off and lands without a jump in its angles, and a heel lifting off the ground, pivoting
on its front edge, keeps its pitch once it is well up (an early heel lift of up to about 17 deg is
flattened); the ankle and toe hinges take the change, everything above them is kept.
``reaction.motion.grounding`` does this between putting a person on the ground and doing it again
(flat feet stand 1.5-3 cm higher than rolled ones on salsa).
"""

from __future__ import annotations

import numpy as np
import torch

from reaction.humanoid import skeleton as sk
from reaction.humanoid.geometry import collision_points_b
from reaction.humanoid.mjcf import HumanoidConfig
from reaction.math import quat_apply, quat_conjugate, quat_from_axis_angle, quat_mul, quat_to_euler_xyz
from reaction.metrics.balance import smooth_in_time

FLAT_BELOW_M = 0.05
"""a foot body whose sole (the bottom face of its box) lies within this of the ground everywhere
is turned flat entirely: a sole rolled by 10 deg rises 1.7 cm across its width, and mocap feet
float 1-2 cm (salsa: at (3, 6) cm instead of (5, 8) the stance feet kept a median tilt of 3.8 deg,
0.3 deg at these)"""
FREE_ABOVE_M = 0.08
"""a sole with a corner higher than this keeps its rotation: a heel lifting off (the ankle box
pitched by more than about 28 deg about its front edge), a foot on its side (a person lying down);
in between, the share falls off linearly"""
BLEND_SMOOTH_S = 0.05
"""Gaussian sigma (s) on the share in time, so that the hinges change smoothly"""


def flat_feet_share(
    body_pos_w: torch.Tensor, body_quat_w: torch.Tensor, fps: float, humanoid: HumanoidConfig = HumanoidConfig()
) -> torch.Tensor:
    """(..., T, 4) how far each foot body (skeleton.FEET_BODY_NAMES) is turned flat, in [0, 1], of
    bodies (..., T, 24, 3|4) standing on z = 0: by the height of the highest corner of its sole."""
    points_b, _ = collision_points_b(humanoid, dtype=torch.float64)  # the foot boxes' 8 corners
    feet = [sk.BODY_NAMES.index(name) for name in sk.FEET_BODY_NAMES]
    # The sole is the box's own bottom face, so that a foot on its side (a person lying down) is no sole on the ground.
    corners_b = points_b[feet]  # (4, 8, 3)
    soles_b = torch.stack([box[box[:, 2] == box[:, 2].min()] for box in corners_b])  # (4, 4, 3)
    quat = body_quat_w[..., feet, None, :].double().expand(*body_quat_w.shape[:-2], len(feet), soles_b.shape[1], 4)
    corner_z = body_pos_w[..., feet, None, 2].double() + quat_apply(quat, soles_b.expand(*quat.shape[:-1], 3))[..., 2]
    sole_top = corner_z.amax(-1)  # (..., T, 4)
    share = ((FREE_ABOVE_M - sole_top) / (FREE_ABOVE_M - FLAT_BELOW_M)).clamp(0.0, 1.0).numpy()
    smooth = smooth_in_time(np.moveaxis(share, -2, 0), BLEND_SMOOTH_S * fps)  # time first
    return torch.from_numpy(np.moveaxis(smooth, 0, -2)).clamp(0.0, 1.0)


def flat_feet_joint_angles(body_quat_w: torch.Tensor, joint_angles: torch.Tensor, share: torch.Tensor) -> torch.Tensor:
    """(..., 69) ``joint_angles`` with the ankle and toe hinges changed so that each foot body of
    ``body_quat_w`` (..., 24, 4) is turned by ``share`` (..., 4) of its tilt onto the vertical (the
    smallest rotation), within the hinges' ranges; every other hinge unchanged."""
    body_quat_w, angles = body_quat_w.double(), joint_angles.double().clone()
    up = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).expand(*body_quat_w.shape[:-2], 3)
    for side in ("L", "R"):
        # The ankle turns first; the toe hinge then sees its parent already turned.
        parent_quat = old_parent_quat = body_quat_w[..., sk.BODY_NAMES.index(f"{side}_Knee"), :]
        for body in (f"{side}_Ankle", f"{side}_Toe"):
            index = sk.BODY_NAMES.index(body)
            local = quat_mul(quat_conjugate(old_parent_quat), body_quat_w[..., index, :])
            quat = quat_mul(parent_quat, local)
            body_up = quat_apply(quat, up)
            axis = torch.linalg.cross(body_up, up, dim=-1)
            tilt = torch.atan2(axis.norm(dim=-1), (body_up * up).sum(-1))
            axis = axis / axis.norm(dim=-1, keepdim=True).clamp(min=1e-12)
            turned = quat_mul(quat_from_axis_angle(axis * (tilt * share[..., sk.FEET_BODY_NAMES.index(body)])[..., None]), quat)
            low, high = (torch.from_numpy(limit[sk.dof_slice(body)]).double() for limit in (sk.DOF_LOWER_RAD, sk.DOF_UPPER_RAD))
            angles[..., sk.dof_slice(body)] = quat_to_euler_xyz(quat_mul(quat_conjugate(parent_quat), turned)).clamp(low, high)
            old_parent_quat, parent_quat = body_quat_w[..., index, :], turned
    return angles
