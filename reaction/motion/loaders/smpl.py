"""SMPL joint rotations -> the humanoid's root pose and 69 hinge angles (no IK needed).

The humanoid has SMPL's topology, so each SMPL joint rotation maps onto one body. Only the axes
differ: SMPL's canonical frame is (x left, y up, z forward), ours is (x forward, y left, z up).
With C the change of basis (v_ours = C v_smpl), a local rotation becomes C R C^T and the root
becomes R_root C^T. Shape parameters (betas) are not used: the humanoid has the mean shape.
"""

from __future__ import annotations

import numpy as np
import torch

from reaction.humanoid import skeleton as sk
from reaction.humanoid.mjcf import HumanoidConfig
from reaction.math import (
    matrix_to_euler_xyz,
    quat_from_axis_angle,
    quat_from_euler_xyz,
    quat_from_matrix,
    quat_slerp,
    quat_to_euler_xyz,
    quat_to_matrix,
    unwrap_angles,
)
from reaction.motion.clip import CANONICAL_FPS, InteractionClip
from reaction.motion.errors import MotionDataError
from reaction.motion.grounding import grounded_clip
from reaction.motion.retarget import resample_linear

SMPL_TO_OURS = torch.tensor([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], dtype=torch.float64)
# For each humanoid body (table order), its SMPL joint index (0 pelvis ... 23 right hand).
SMPL_JOINT_OF_BODY = (0, 1, 4, 7, 10, 2, 5, 8, 11, 3, 6, 9, 12, 15, 13, 16, 18, 20, 22, 14, 17, 19, 21, 23)
# The SMPL neutral mean shape's pelvis joint in model coordinates (m): pelvis = trans + this.
SMPL_PELVIS_REST = torch.tensor([0.0019, -0.2230, 0.0282], dtype=torch.float64)
Y_UP_TO_Z_UP = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]], dtype=torch.float64)


def smpl_rotations_to_clip(
    global_orient: np.ndarray,
    body_pose: np.ndarray,
    transl: np.ndarray,
    fps: float,
    source: str,
    name: str,
    metadata: dict,
    y_up: bool = False,
    humanoid: HumanoidConfig = HumanoidConfig(),
) -> InteractionClip:
    """Convert SMPL parameters of P persons into a clip at 30 fps.

    global_orient (P, T, 3) axis-angle or (P, T, 3, 3) matrices; body_pose (P, T, J, 3) or
    (P, T, J, 3, 3) with J >= 21 body joints (hands, if present, are joints 22-23); transl (P, T, 3).
    """
    orient = torch.as_tensor(np.asarray(global_orient, dtype=np.float64))
    pose = torch.as_tensor(np.asarray(body_pose, dtype=np.float64))
    trans = torch.as_tensor(np.asarray(transl, dtype=np.float64))
    if trans.dim() != 3 or trans.shape[-1] != 3:
        raise MotionDataError(source, f"translations must have shape (persons, frames, 3), got {tuple(trans.shape)}")
    persons, frames = trans.shape[:2]
    if frames < 2:
        raise MotionDataError(source, f"a clip needs at least 2 frames, got {frames}")
    root_matrix = _as_matrices(orient, (persons, frames), 1, source, "global orientation")[:, :, 0]
    joint_matrix = _as_matrices(pose, (persons, frames), None, source, "body pose")
    if joint_matrix.shape[2] < 21:
        raise MotionDataError(source, f"body pose holds {joint_matrix.shape[2]} joints, SMPL bodies need at least 21")
    for label, value in (("translations", trans), ("global orientation", root_matrix), ("body pose", joint_matrix)):
        if not torch.isfinite(value).all():
            frame = int((~torch.isfinite(value.reshape(persons, frames, -1))).any(-1).nonzero()[0, 1])
            raise MotionDataError(source, f"{label} contain NaN or infinite values (first at frame {frame})")

    # SMPL joints 1..23 in SMPL order; missing hand joints stay at identity.
    smpl_local = torch.eye(3, dtype=torch.float64).expand(persons, frames, 24, 3, 3).clone()
    available = min(23, joint_matrix.shape[2])
    smpl_local[:, :, 1 : 1 + available] = joint_matrix[:, :, :available]
    C = SMPL_TO_OURS
    local = C @ smpl_local[:, :, list(SMPL_JOINT_OF_BODY[1:])] @ C.T
    angles = matrix_to_euler_xyz(local).reshape(persons, frames, sk.NUM_DOFS)
    pelvis = trans + SMPL_PELVIS_REST
    root = root_matrix @ C.T
    if y_up:
        root = Y_UP_TO_Z_UP @ root
        pelvis = pelvis @ Y_UP_TO_Z_UP.T
    root_quat = quat_from_matrix(root)

    if abs(fps - CANONICAL_FPS) > 1e-3:
        pelvis, root_quat, angles = _resample(pelvis, root_quat, angles, fps)
    # Per-frame Euler decomposition returns angles in [-pi, pi]: a hinge crossing +-pi would
    # jump by 2 pi between frames; unwrapped, it turns on continuously.
    angles = unwrap_angles(angles, dim=1)
    return grounded_clip(pelvis, root_quat, angles, name, {**metadata, "source_fps": fps}, source, humanoid=humanoid)


def _as_matrices(value: torch.Tensor, lead: tuple[int, int], joints: int | None, source: str, label: str) -> torch.Tensor:
    """(P, T, J, 3, 3) rotation matrices from axis-angle (.., 3) or matrices (.., 3, 3)."""
    if tuple(value.shape[:2]) != lead:
        raise MotionDataError(source, f"{label} has leading shape {tuple(value.shape[:2])}, expected (persons, frames) = {lead}")
    rest = value.shape[2:]
    if len(rest) >= 2 and tuple(rest[-2:]) == (3, 3):
        matrices = value.reshape(*lead, -1, 3, 3)
    elif rest and rest[-1] % 3 == 0 and (len(rest) == 1 or rest[-1] == 3):
        matrices = quat_to_matrix(quat_from_axis_angle(value.reshape(*lead, -1, 3)))
    else:
        raise MotionDataError(source, f"{label} has shape {tuple(value.shape)}: expected axis-angle (.., 3) or matrices (.., 3, 3)")
    if joints is not None and matrices.shape[2] != joints:
        raise MotionDataError(source, f"{label} holds {matrices.shape[2]} joints, expected {joints}")
    return matrices


def _resample(pelvis: torch.Tensor, root_quat: torch.Tensor, angles: torch.Tensor, fps: float):
    """Resample to 30 fps: linear for positions, slerp for rotations (root and every joint)."""
    pelvis_new = torch.from_numpy(resample_linear(pelvis.numpy(), fps, CANONICAL_FPS, axis=1))
    frames = pelvis.shape[1]
    target_frames = pelvis_new.shape[1]
    times = torch.arange(target_frames, dtype=torch.float64) / CANONICAL_FPS * fps
    lower = times.floor().long().clamp(0, frames - 1)
    upper = (lower + 1).clamp(max=frames - 1)
    blend = (times - lower)[None, :, None]
    root_new = quat_slerp(root_quat[:, lower], root_quat[:, upper], blend.expand(pelvis.shape[0], -1, 1))
    joint_quat = quat_from_euler_xyz(angles.reshape(*angles.shape[:2], -1, 3))
    joint_new = quat_slerp(joint_quat[:, lower], joint_quat[:, upper], blend[..., None].expand(pelvis.shape[0], -1, joint_quat.shape[2], 1))
    return pelvis_new, root_new, quat_to_euler_xyz(joint_new).reshape(*pelvis_new.shape[:2], sk.NUM_DOFS)
