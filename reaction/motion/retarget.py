"""Joint-position sources onto the humanoid: scale, then batched least-squares IK over a clip.

All persons and frames of a clip are solved at once (one batch) on CPU or GPU. The objective is

    sum_k w_k |FK_k(q_t) - x_{k,t}|^2  +  lambda_s |q_{t+1} - 2 q_t + q_{t-1}|^2  +  lambda_p |q_t|^2
        +  lambda_r |max(q_t - q_max, 0) + max(q_min - q_t, 0)|^2

over root position, root rotation (6D) and the 69 hinge angles, minimised with Adam then L-BFGS; the root
rotation starts from a Kabsch fit of the trunk joints, which makes the problem well conditioned. The
last term keeps every hinge inside its anatomical range (``skeleton.DOF_LOWER_RAD`` / ``UPPER``):
without it the IK drifts into the XYZ decomposition's second solution, e.g. an ankle at +-3 rad.
The angles stay continuous in time (never wrapped into +-pi), so their finite differences are the
joint speeds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from reaction.humanoid import skeleton as sk
from reaction.humanoid.kinematics import HumanoidKinematics
from reaction.humanoid.mjcf import HumanoidConfig
from reaction.math import matrix_to_rot6d, quat_from_matrix, rot6d_to_matrix

# Bodies rigidly attached to the pelvis frame at rest: they orient the initial root guess.
_TRUNK = ("Pelvis", "L_Hip", "R_Hip", "Torso", "Spine", "Chest", "Neck", "L_Thorax", "R_Thorax", "L_Shoulder", "R_Shoulder")
# Segments whose summed lengths set the source-to-humanoid scale.
SCALE_SEGMENTS = (
    ("L_Hip", "L_Knee"), ("L_Knee", "L_Ankle"), ("R_Hip", "R_Knee"), ("R_Knee", "R_Ankle"),
    ("Pelvis", "Neck"), ("Neck", "Head"),
    ("L_Shoulder", "L_Elbow"), ("L_Elbow", "L_Wrist"), ("R_Shoulder", "R_Elbow"), ("R_Elbow", "R_Wrist"),
)  # fmt: skip


@dataclass(frozen=True)
class RetargetConfig:
    adam_iterations: int = 150
    lbfgs_iterations: int = 300
    learning_rate: float = 0.05
    # Joint positions leave some rotations unseen (a neck's or collar's twist about its own bone),
    # and Adam, blind to gradient scale, lets such angles wander: with 1e-3 / 1e-5, 38% of the
    # frames of CMU salsa 60_01 had a joint turn more than 0.5 rad in 1/30 s (the neck's in 22%).
    # These weights pin the unseen angles to smooth paths: 0.4% of the frames, at 29.6 mm instead
    # of 28.9 mm mean position error.
    smoothness_weight: float = 1e-1
    pose_prior_weight: float = 1e-4
    # A hinge 0.1 rad past its range costs as much as a 3 cm position error on a matched joint.
    joint_range_weight: float = 10.0
    device: str = "cpu"


@dataclass
class RetargetResult:
    root_pos_w: torch.Tensor  # (P, T, 3)
    root_quat_w: torch.Tensor  # (P, T, 4)
    joint_angles: torch.Tensor  # (P, T, 69)
    joint_error_m: torch.Tensor  # (P, T, K) distance to each matched target
    range_violation_rad: float = 0.0  # largest excess of a hinge over its range before clamping


def scale_factor(source_rest: dict[str, np.ndarray], humanoid: HumanoidConfig = HumanoidConfig()) -> float:
    """Humanoid-to-source size ratio from the rest lengths of the segments both skeletons have."""
    rest = HumanoidKinematics(humanoid, dtype=torch.float64).rest_positions().numpy()
    human_length = source_length = 0.0
    for a, b in SCALE_SEGMENTS:
        if a in source_rest and b in source_rest:
            human_length += np.linalg.norm(rest[sk.body_index(a)] - rest[sk.body_index(b)])
            source_length += np.linalg.norm(source_rest[a] - source_rest[b])
    if source_length <= 1e-9:
        raise ValueError("cannot scale: the source shares no measurable segment with the humanoid")
    return float(human_length / source_length)


def _kabsch_rotation(rest_points: torch.Tensor, target_points: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (N, 3, 3) best mapping centred rest points (K, 3) onto targets (N, K, 3)."""
    w = weights[None, :, None]
    rest_c = rest_points - (w[0] * rest_points).sum(0) / weights.sum()
    target_c = target_points - (w * target_points).sum(1, keepdim=True) / weights.sum()
    covariance = torch.einsum("nki,kj->nij", w * target_c, rest_c)
    u, _, vh = torch.linalg.svd(covariance)
    det = torch.det(u @ vh)
    correction = torch.diag_embed(torch.stack([torch.ones_like(det), torch.ones_like(det), det], -1))
    return u @ correction @ vh


def retarget_positions(
    target_pos_w: torch.Tensor,
    body_indices: list[int],
    weights: list[float],
    config: RetargetConfig = RetargetConfig(),
    humanoid: HumanoidConfig = HumanoidConfig(),
) -> RetargetResult:
    """Solve humanoid motion whose bodies ``body_indices`` follow ``target_pos_w`` (P, T, K, 3), metres, z-up."""
    device = torch.device(config.device)
    targets = target_pos_w.to(device, torch.float32)
    persons, frames, num_targets, _ = targets.shape
    if num_targets != len(body_indices) or len(weights) != len(body_indices):
        raise ValueError(f"{num_targets} target joints for {len(body_indices)} bodies and {len(weights)} weights")
    kinematics = HumanoidKinematics(humanoid, device=device)
    weight = torch.tensor(weights, dtype=torch.float32, device=device)
    weight = weight / weight.mean()
    bodies = torch.tensor(body_indices, device=device)
    lower = torch.as_tensor(sk.DOF_LOWER_RAD, device=device)
    upper = torch.as_tensor(sk.DOF_UPPER_RAD, device=device)

    # Initial root: the pelvis target (or the centroid) and a Kabsch fit of the trunk bodies.
    rest = kinematics.rest_positions()
    trunk = [k for k, b in enumerate(body_indices) if sk.BODY_NAMES[b] in _TRUNK]
    flat_targets = targets.reshape(-1, num_targets, 3)
    if len(trunk) >= 3:
        rotation = _kabsch_rotation(rest[bodies[trunk]], flat_targets[:, trunk], weight[trunk])
    else:
        rotation = torch.eye(3, device=device).expand(flat_targets.shape[0], 3, 3)
    if 0 in body_indices:
        root_pos_init = flat_targets[:, body_indices.index(0)]
    else:
        offset = (weight[:, None] * rest[bodies]).sum(0) / weight.sum()
        centroid = (weight[None, :, None] * flat_targets).sum(1) / weight.sum()
        root_pos_init = centroid - torch.einsum("nij,j->ni", rotation, offset)

    root_pos = root_pos_init.reshape(persons, frames, 3).clone().requires_grad_(True)
    root_rot6d = matrix_to_rot6d(rotation).reshape(persons, frames, 6).clone().requires_grad_(True)
    angles = torch.zeros(persons, frames, sk.NUM_DOFS, device=device, requires_grad=True)
    def positions() -> torch.Tensor:
        root_quat = quat_from_matrix(rot6d_to_matrix(root_rot6d))
        return kinematics.forward(root_pos, root_quat, angles)[0][..., bodies, :]

    def objective() -> torch.Tensor:
        error = ((positions() - targets) ** 2).sum(-1)
        loss = (error * weight).mean() * num_targets
        if frames > 2 and config.smoothness_weight > 0:
            acceleration = angles[:, 2:] - 2 * angles[:, 1:-1] + angles[:, :-2]
            loss = loss + config.smoothness_weight * (acceleration**2).sum(-1).mean()
        if config.pose_prior_weight > 0:
            loss = loss + config.pose_prior_weight * (angles**2).sum(-1).mean()
        if config.joint_range_weight > 0:
            excess = (angles - upper).clamp(min=0) + (lower - angles).clamp(min=0)
            loss = loss + config.joint_range_weight * (excess**2).sum(-1).mean()
        return loss

    # Adam gets every frame into the right basin; L-BFGS then converges the least squares tightly.
    adam = torch.optim.Adam([root_pos, root_rot6d, angles], lr=config.learning_rate)
    for _ in range(config.adam_iterations):
        adam.zero_grad(set_to_none=True)
        objective().backward()
        adam.step()
    lbfgs = torch.optim.LBFGS(
        [root_pos, root_rot6d, angles], lr=1.0, max_iter=config.lbfgs_iterations, history_size=20,
        line_search_fn="strong_wolfe", tolerance_grad=1e-12, tolerance_change=1e-14,
    )

    def closure() -> torch.Tensor:
        lbfgs.zero_grad(set_to_none=True)
        loss = objective()
        loss.backward()
        return loss

    lbfgs.step(closure)

    with torch.no_grad():
        # The soft range leaves hinges a few mrad outside (salsa 60_01: 7 mrad); the clamp makes the limit exact.
        violation = float(((angles - upper).clamp(min=0) + (lower - angles).clamp(min=0)).max())
        angles.copy_(torch.maximum(torch.minimum(angles, upper), lower))
        root_quat = quat_from_matrix(rot6d_to_matrix(root_rot6d))
        joint_error = (positions() - targets).norm(dim=-1)
    return RetargetResult(root_pos.detach(), root_quat, angles.detach().clone(), joint_error, violation)


def resample_linear(values: np.ndarray, source_fps: float, target_fps: float, axis: int = 0) -> np.ndarray:
    """Linear resampling along ``axis`` from source_fps to target_fps, same start and end time."""
    frames = values.shape[axis]
    duration = (frames - 1) / source_fps
    target_frames = int(np.floor(duration * target_fps + 1e-6)) + 1
    times = np.arange(target_frames) / target_fps * source_fps
    lower = np.clip(np.floor(times).astype(int), 0, frames - 1)
    upper = np.clip(lower + 1, 0, frames - 1)
    blend = (times - lower).reshape([-1 if i == axis else 1 for i in range(values.ndim)])
    return np.take(values, lower, axis=axis) * (1 - blend) + np.take(values, upper, axis=axis) * blend
