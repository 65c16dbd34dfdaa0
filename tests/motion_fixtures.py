"""Synthetic motion files in the exact layouts of the sources, made by the tests."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import torch

from reaction.humanoid import NUM_DOFS, HumanoidKinematics

SMPL_BODY_NAMES = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle", "right_ankle",
    "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
)  # fmt: skip


def smooth_motion(persons: int = 2, frames: int = 30, seed: int = 0, amplitude: float = 0.5):
    """Humanoid root poses and angles (P, T, ...) of a smooth, moderate random motion."""
    generator = torch.Generator().manual_seed(seed)
    base = (torch.rand(persons, 1, NUM_DOFS, generator=generator) - 0.5) * amplitude
    wiggle = torch.sin(torch.linspace(0, 2.5, frames))[None, :, None] * 0.2 * torch.randn(persons, 1, NUM_DOFS, generator=generator)
    angles = base + wiggle
    root_pos = torch.zeros(persons, frames, 3)
    root_pos[..., 2] = 0.93
    root_pos[..., 0] = torch.linspace(0, 0.6, frames) + 1.2 * torch.arange(persons)[:, None]
    yaw = torch.linspace(0, 0.4, frames)[None].expand(persons, -1) + torch.pi * torch.arange(persons)[:, None]
    root_quat = torch.stack([torch.zeros_like(yaw), torch.zeros_like(yaw), torch.sin(yaw / 2), torch.cos(yaw / 2)], -1)
    return root_pos, root_quat, angles


def write_bvh(path: Path, joint_names, parents, offsets, frames: np.ndarray, frame_time: float = 1 / 120, channels_per_joint=None) -> Path:
    """A BVH with a 6-channel root and 3 rotation channels elsewhere; End Sites after leaves."""
    children = {i: [j for j, p in enumerate(parents) if p == i] for i in range(len(joint_names))}
    lines = ["HIERARCHY"]

    def emit(joint, depth):
        pad = "\t" * depth
        keyword = "ROOT" if parents[joint] < 0 else "JOINT"
        lines.append(f"{pad}{keyword} {joint_names[joint]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}\tOFFSET {' '.join(f'{v:.6f}' for v in offsets[joint])}")
        if parents[joint] < 0:
            lines.append(f"{pad}\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
        else:
            lines.append(f"{pad}\tCHANNELS 3 Zrotation Xrotation Yrotation")
        if children[joint]:
            for child in children[joint]:
                emit(child, depth + 1)
        else:
            lines.append(f"{pad}\tEnd Site")
            lines.append(f"{pad}\t{{")
            lines.append(f"{pad}\t\tOFFSET 0.000000 0.050000 0.000000")
            lines.append(f"{pad}\t}}")
        lines.append(f"{pad}}}")

    emit(0, 0)
    lines += ["MOTION", f"Frames: {frames.shape[0]}", f"Frame Time: {frame_time:.6f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in frames]
    path.write_text("\n".join(lines) + "\n")
    return path


def humanoid_bvh(path: Path, frames: int = 12, seed: int = 0) -> Path:
    """A y-up BVH on the humanoid's own skeleton (family 'humanoid' is z-up, so use SMPL names)."""
    from reaction.humanoid import skeleton as sk

    names = [SMPL_BODY_NAMES[i] if i < 22 else f"hand{i}" for i in range(24)]
    smpl_parent = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21)
    # SMPL rest offsets from the humanoid table, converted to y-up (x left, y up, z forward).
    from reaction.motion.loaders.smpl import SMPL_JOINT_OF_BODY

    body_of_smpl = {s: b for b, s in enumerate(SMPL_JOINT_OF_BODY)}
    offsets = np.zeros((24, 3))
    for smpl_joint in range(1, 24):
        o = sk.BODY_OFFSETS[body_of_smpl[smpl_joint]]
        offsets[smpl_joint] = [o[1], o[2], o[0]]
    rng = np.random.default_rng(seed)
    values = np.zeros((frames, 6 + 3 * 23))
    values[:, 1] = 0.93
    values[:, 6:] = rng.normal(0, 8.0, size=(1, 69)) + np.linspace(0, 5, frames)[:, None]
    return write_bvh(path, names, list(smpl_parent), offsets, values)


def interhuman_root(root: Path, clip_ids=("1", "2"), frames: int = 24) -> Path:
    """InterHuman layout: processed npy pairs from humanoid FK, raw pkl, splits and ignore list."""
    from reaction.motion.loaders.smpl import SMPL_JOINT_OF_BODY

    fk = HumanoidKinematics()
    for index, clip_id in enumerate(clip_ids):
        root_pos, root_quat, angles = smooth_motion(2, frames, seed=index)
        positions, _ = fk.forward(root_pos, root_quat, angles)
        for person in range(2):
            joints62 = np.zeros((frames, 62, 3), dtype=np.float32)
            for body, smpl_joint in enumerate(SMPL_JOINT_OF_BODY):
                if smpl_joint < 22:
                    joints62[:, smpl_joint] = positions[person, :, body].numpy()
            array = np.concatenate([joints62.reshape(frames, -1), np.zeros((frames, 51 * 6), dtype=np.float32)], axis=1)
            folder = root / "motions_processed" / f"person{person + 1}"
            folder.mkdir(parents=True, exist_ok=True)
            np.save(folder / f"{clip_id}.npy", array)
        (root / "annots").mkdir(exist_ok=True)
        (root / "annots" / f"{clip_id}.txt").write_text("one greets the other\n")
        raw = {f"person{p + 1}": {"trans": np.zeros((frames, 3)), "root_orient": np.zeros((frames, 3)), "pose_body": np.zeros((frames, 63)), "betas": np.zeros(10)} for p in range(2)}
        (root / "motions").mkdir(exist_ok=True)
        with open(root / "motions" / f"{clip_id}.pkl", "wb") as handle:
            pickle.dump(raw, handle)
    (root / "train.txt").write_text("\n".join(clip_ids) + "\n")
    (root / "ignore_list.txt").write_text(clip_ids[-1] + "\n")
    return root


def amass_npz(path: Path, frames: int = 60, fps: float = 60.0, width: int = 156) -> Path:
    poses = np.zeros((frames, width))
    poses[:, 0] = np.pi / 2  # SMPL y-up body stood up in AMASS's z-up world
    poses[:, 3 * 4 + 0] = 0.5  # left knee (SMPL joint 4) bends about SMPL x
    trans = np.zeros((frames, 3))
    trans[:, 0] = np.linspace(0, 1, frames)
    np.savez(path, poses=poses, trans=trans, betas=np.zeros(16), mocap_framerate=np.array(fps), gender=np.array("neutral"))
    return path


def chi3d_smplx_json(path: Path, frames: int = 50) -> Path:
    eye = np.tile(np.eye(3), (2, frames, 1, 1))
    data = {
        "transl": np.zeros((2, frames, 3)).tolist(),
        "global_orient": eye[:, :, None].tolist(),
        "body_pose": np.tile(np.eye(3), (2, frames, 21, 1, 1)).tolist(),
        "betas": np.zeros((2, frames, 10)).tolist(),
    }
    data["transl"][1] = (np.zeros((frames, 3)) + [1.0, 0.0, 0.0]).tolist()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data))
    return path


# CMU's 31-joint BVH skeleton: (joint, parent, humanoid body it stands for or None). The joints
# CMU has and the humanoid has not (hip joints, lower neck, thumbs, finger tips) sit at their
# parent with zero offset and no rotation, so the humanoid's motion is the file's motion.
CMU_JOINTS = (
    ("Hips", None, "Pelvis"),
    ("LHipJoint", "Hips", None), ("LeftUpLeg", "LHipJoint", "L_Hip"), ("LeftLeg", "LeftUpLeg", "L_Knee"),
    ("LeftFoot", "LeftLeg", "L_Ankle"), ("LeftToeBase", "LeftFoot", "L_Toe"),
    ("RHipJoint", "Hips", None), ("RightUpLeg", "RHipJoint", "R_Hip"), ("RightLeg", "RightUpLeg", "R_Knee"),
    ("RightFoot", "RightLeg", "R_Ankle"), ("RightToeBase", "RightFoot", "R_Toe"),
    ("LowerBack", "Hips", "Torso"), ("Spine", "LowerBack", "Spine"), ("Spine1", "Spine", "Chest"),
    ("Neck", "Spine1", None), ("Neck1", "Neck", "Neck"), ("Head", "Neck1", "Head"),
    ("LeftShoulder", "Spine1", "L_Thorax"), ("LeftArm", "LeftShoulder", "L_Shoulder"), ("LeftForeArm", "LeftArm", "L_Elbow"),
    ("LeftHand", "LeftForeArm", "L_Wrist"), ("LeftFingerBase", "LeftHand", "L_Hand"), ("LeftHandIndex1", "LeftFingerBase", None),
    ("LThumb", "LeftHand", None),
    ("RightShoulder", "Spine1", "R_Thorax"), ("RightArm", "RightShoulder", "R_Shoulder"), ("RightForeArm", "RightArm", "R_Elbow"),
    ("RightHand", "RightForeArm", "R_Wrist"), ("RightFingerBase", "RightHand", "R_Hand"), ("RightHandIndex1", "RightFingerBase", None),
    ("RThumb", "RightHand", None),
)  # fmt: skip


def anatomical_motion(frames: int = 90, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One humanoid's (1, T, ...) root pose and hinge angles: large, smooth swings that stay in
    the anatomical ranges (knees, hips and elbows bend far, the trunk turns)."""
    from reaction.humanoid import skeleton as sk

    generator = torch.Generator().manual_seed(seed)
    lower = torch.as_tensor(sk.DOF_LOWER_RAD, dtype=torch.float64)
    upper = torch.as_tensor(sk.DOF_UPPER_RAD, dtype=torch.float64)
    centre, half = (lower + upper) / 2, (upper - lower).clamp(max=2.0) / 2
    phase = torch.rand(NUM_DOFS, generator=generator, dtype=torch.float64) * 6.28
    speed = 0.5 + torch.rand(NUM_DOFS, generator=generator, dtype=torch.float64)
    t = torch.arange(frames, dtype=torch.float64)[:, None] / 30.0
    angles = (centre + 0.8 * half * torch.sin(speed * 2 * torch.pi * t / 3 + phase))[None]
    root_pos = torch.tensor([0.0, 0.0, 0.93], dtype=torch.float64).expand(1, frames, 3).clone()
    root_pos[..., 0] = torch.linspace(0, 0.5, frames)
    yaw = torch.linspace(0, 1.5, frames, dtype=torch.float64)[None]
    root_quat = torch.stack([torch.zeros_like(yaw), torch.zeros_like(yaw), torch.sin(yaw / 2), torch.cos(yaw / 2)], -1)
    return root_pos, root_quat, angles


def cmu_bvh(path: Path, frames: int = 90, seed: int = 0) -> tuple[Path, torch.Tensor]:
    """A y-up BVH on CMU's skeleton whose motion is a known humanoid motion (anatomical_motion);
    returns the file and the humanoid's (T, 24, 3) body positions (m) it shows."""
    from reaction.humanoid import skeleton as sk
    from reaction.math import quat_to_euler_xyz

    root_pos, root_quat, angles = anatomical_motion(frames, seed)
    names = [j for j, _, _ in CMU_JOINTS]
    parents = [-1 if p is None else names.index(p) for _, p, _ in CMU_JOINTS]
    offsets = np.zeros((len(names), 3))
    columns = [root_pos[0][:, [1, 2, 0]].numpy()]
    root_euler = quat_to_euler_xyz(root_quat[0]).numpy()
    columns.append(np.degrees(root_euler))
    joint_angles = angles[0].reshape(frames, sk.NUM_BODIES - 1, 3).numpy()
    for index, (_, parent, body) in enumerate(CMU_JOINTS[1:], start=1):
        if body is None:
            columns.append(np.zeros((frames, 3)))
            continue
        b = sk.body_index(body)
        o = sk.BODY_OFFSETS[b]
        offsets[index] = [o[1], o[2], o[0]]  # z-up (x fwd, y left, z up) -> y-up (x left, y up, z fwd)
        # Our intrinsic x, y, z hinges are rotations about the y-up file's Z, X, Y axes, in that order.
        columns.append(np.degrees(joint_angles[:, b - 1]))
    write_bvh(path, names, parents, offsets, np.concatenate(columns, axis=1))
    positions, _ = HumanoidKinematics(dtype=torch.float64).forward(root_pos[0], root_quat[0], angles[0])
    return path, positions
