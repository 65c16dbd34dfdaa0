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

Feet that stand on the ground: one vertical offset per person leaves stance feet in the floor or
above it frame by frame (CMU salsa 60_05's lead, 0.7 s in: the left sole 12 mm in the floor while
the right one floats 15 mm above it). The simulated humanoid stands on a flat floor, so the
difference goes into its pelvis roll and knees: the left foot rode 25 mm above the ground, bore no
weight, and the humanoid toppled over its right toes 0.6 s later. Each leg whose sole is near the
ground, faces it and is slow (a stance foot, not a swing that skims the floor or a person lying
down) is lifted or lowered onto it by the hip and knee (two-bone IK with the pelvis kept), the
foot keeping its world rotation.
"""

from __future__ import annotations

import numpy as np
import torch

from reaction.humanoid import skeleton as sk
from reaction.humanoid.geometry import sole_corners_b, sole_corners_z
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
PLANT_BELOW_M = 0.04
"""a leg whose lowest sole corner (ankle or toe box) lies within this of the ground, either way, is
put on it entirely: mocap stance feet sink or float 1-2 cm (salsa); a swing that glides as low is
told apart by its speed"""
PLANT_TOLERANCE_M = 0.003
"""a sole this close to the ground is left where it is (and one farther is moved to this distance):
contacts give a few mm anyway, and it keeps standing poses, such as the rest pose with SMPL's left
leg 2 mm shorter, from having a straight knee bent or stretched for it"""
PLANT_FREE_ABOVE_M = 0.08
"""a leg whose lowest sole corner is higher than this keeps its pose; in between, the share falls off linearly"""
PLANT_SLOWER_THAN_M_S = 0.35
"""a foot (ankle origin) slower than this horizontally may be planted entirely (the contact speed
of ``reaction.motion.clip``); one faster than twice this is a swing and keeps its height"""
PLANT_PASSES = 3
"""IK passes: a hinge range or an ankle out of reach can stop one short, and the next starts from there"""


def flat_feet_share(
    body_pos_w: torch.Tensor, body_quat_w: torch.Tensor, fps: float, humanoid: HumanoidConfig = HumanoidConfig()
) -> torch.Tensor:
    """(..., T, 4) how far each foot body (skeleton.FEET_BODY_NAMES) is turned flat, in [0, 1], of
    bodies (..., T, 24, 3|4) standing on z = 0: by the height of the highest corner of its sole."""
    sole_top = sole_corners_z(body_pos_w.double(), body_quat_w.double(), sole_corners_b(humanoid, dtype=torch.float64)).amax(-1)  # (..., T, 4)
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


def planted_feet_lift(
    body_pos_w: torch.Tensor, body_quat_w: torch.Tensor, fps: float, humanoid: HumanoidConfig = HumanoidConfig()
) -> torch.Tensor:
    """(..., T, 2) how far (m) to raise the left and right ankle so that a stance foot's lowest sole
    corner lies on z = 0 (within ``PLANT_TOLERANCE_M``), of bodies (..., T, 24, 3|4) standing on
    the ground (negative: lower it). The share of the full lift falls off with the sole's height,
    its tilt and the ankle's speed, smoothed in time."""
    corner_z = sole_corners_z(body_pos_w.double(), body_quat_w.double(), sole_corners_b(humanoid, dtype=torch.float64))  # (..., T, 4 bodies, 4 corners)
    lowest = corner_z.amin(-1).reshape(*corner_z.shape[:-2], 2, 2).amin(-1)  # (..., T, 2 legs)
    near = ((PLANT_FREE_ABOVE_M - lowest.abs()) / (PLANT_FREE_ABOVE_M - PLANT_BELOW_M)).clamp(0.0, 1.0)
    # A sole that faces the ground: the ankle's or the toe's box within 30 deg of upright, falling
    # off to none at 60 (a heel lifted off pivots on the toe's box; a person lying down has neither).
    feet_quat = body_quat_w[..., [sk.BODY_NAMES.index(name) for name in sk.FEET_BODY_NAMES], :].double()
    up_z = 1.0 - 2.0 * (feet_quat[..., 0] ** 2 + feet_quat[..., 1] ** 2)  # (..., T, 4) cos of each box's tilt
    upright = ((up_z - np.cos(np.radians(60.0))) / (np.cos(np.radians(30.0)) - np.cos(np.radians(60.0)))).clamp(0.0, 1.0)
    near = near * upright.reshape(*upright.shape[:-1], 2, 2).amax(-1)
    ankles = [sk.BODY_NAMES.index(f"{side}_Ankle") for side in "LR"]
    ankle_xy = body_pos_w[..., ankles, :2].double().numpy()
    speed = np.linalg.norm(np.gradient(ankle_xy, 1.0 / fps, axis=-3), axis=-1) if ankle_xy.shape[-3] > 1 else np.zeros(ankle_xy.shape[:-1])
    slow = torch.from_numpy((2.0 - speed / PLANT_SLOWER_THAN_M_S).clip(0.0, 1.0))
    share = smooth_in_time(np.moveaxis((near * slow).numpy(), -2, 0), BLEND_SMOOTH_S * fps)  # time first
    off_ground = lowest - lowest.clamp(-PLANT_TOLERANCE_M, PLANT_TOLERANCE_M)
    return -torch.from_numpy(np.moveaxis(share, 0, -2)).clamp(0.0, 1.0) * off_ground


def _rotation_between(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(..., 4) the smallest rotation that turns direction a (..., 3) into direction b."""
    axis = torch.linalg.cross(a, b, dim=-1)
    angle = torch.atan2(axis.norm(dim=-1), (a * b).sum(-1))
    return quat_from_axis_angle(axis / axis.norm(dim=-1, keepdim=True).clamp(min=1e-12) * angle[..., None])


def planted_feet_joint_angles(
    body_pos_w: torch.Tensor, body_quat_w: torch.Tensor, joint_angles: torch.Tensor, lift_m: torch.Tensor
) -> torch.Tensor:
    """(..., 69) ``joint_angles`` with the hip, knee and ankle hinges changed so that each ankle of
    the bodies (..., 24, 3|4) moves up by ``lift_m`` (..., 2: left, right) with the pelvis in place
    and the foot's world rotation kept, within the hinges' ranges; every other hinge unchanged.

    Two-bone IK: the knee turns about its flexion axis until the hip-to-ankle distance is the new
    one, then the hip turns the leg by the smallest rotation onto the new ankle. An ankle out of
    reach gets the leg as straight as the knee allows, aimed at it."""
    pos, quat, angles = body_pos_w.double(), body_quat_w.double(), joint_angles.double().clone()
    pelvis_quat = quat[..., 0, :]
    y_axis = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64).expand(*pos.shape[:-2], 3)
    for side_index, side in enumerate("LR"):
        hip, knee, ankle = (sk.BODY_NAMES.index(f"{side}_{name}") for name in ("Hip", "Knee", "Ankle"))
        to_hip = pos[..., hip, :] - pos[..., knee, :]
        shin = pos[..., ankle, :] - pos[..., knee, :]
        target = pos[..., ankle, :].clone()
        target[..., 2] += lift_m[..., side_index].double()
        # The shin turned by phi about the knee's flexion axis n (its y; flexion is +y) has, by
        # Rodrigues, to_hip . R(phi) shin = a cos(phi) + b sin(phi) + c; the law of cosines asks
        # for d = (|shin|^2 + |to_hip|^2 - reach^2) / 2. Of the two solutions, the smaller turn
        # (the straight leg's tie goes to flexion).
        axis = quat_apply(quat[..., knee, :], y_axis)
        shin_along, hip_along = (axis * shin).sum(-1), (axis * to_hip).sum(-1)
        a = (to_hip * shin).sum(-1) - shin_along * hip_along
        b = (to_hip * torch.linalg.cross(axis, shin, dim=-1)).sum(-1)
        c = shin_along * hip_along
        d = 0.5 * ((shin**2).sum(-1) + (to_hip**2).sum(-1) - ((target - pos[..., hip, :]) ** 2).sum(-1))
        amplitude = torch.sqrt(a**2 + b**2).clamp(min=1e-12)
        spread = torch.arccos(((d - c) / amplitude).clamp(-1.0, 1.0))
        turns = torch.atan2(b, a)[..., None] + torch.stack([-spread, spread], -1)
        turns = torch.remainder(turns + torch.pi, 2 * torch.pi) - torch.pi
        flexion = turns.gather(-1, (turns - 1e-9).abs().argmin(-1, keepdim=True)).squeeze(-1)
        knee_turn = quat_from_axis_angle(axis * flexion[..., None])
        bent_ankle = pos[..., knee, :] + quat_apply(knee_turn, shin)
        hip_turn = _rotation_between(bent_ankle - pos[..., hip, :], target - pos[..., hip, :])
        thigh_quat = quat_mul(hip_turn, quat[..., hip, :])
        shin_quat = quat_mul(hip_turn, quat_mul(knee_turn, quat[..., knee, :]))
        for body, parent_quat, body_quat in (
            (f"{side}_Hip", pelvis_quat, thigh_quat),
            (f"{side}_Knee", thigh_quat, shin_quat),
            (f"{side}_Ankle", shin_quat, quat[..., ankle, :]),
        ):
            low, high = (torch.from_numpy(limit[sk.dof_slice(body)]).double() for limit in (sk.DOF_LOWER_RAD, sk.DOF_UPPER_RAD))
            angles[..., sk.dof_slice(body)] = quat_to_euler_xyz(quat_mul(quat_conjugate(parent_quat), body_quat)).clamp(low, high)
    return angles
