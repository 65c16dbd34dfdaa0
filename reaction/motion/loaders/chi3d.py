"""Chi3D: smplx/<action>.json (SMPL-X parameters, rotation matrices) or joints3d_25/<action>.json.

Every array has a leading person axis of 2. Person 0 was marker-captured and person 1 estimated
from images; following the paper, the image-estimated person 1 is the actor and person 0 the
reactor, so the clip's person order is (1, 0). Chi3D records at about 50 fps. The 25 joints are
taken to be SMPL-X's first 25 (22 SMPL body joints, jaw, eyes); only the body joints are used.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import torch

from reaction.humanoid import skeleton as sk
from reaction.motion.clip import CANONICAL_FPS, InteractionClip
from reaction.motion.errors import MotionDataError
from reaction.motion.grounding import grounded_clip
from reaction.motion.loaders.registry import MotionFormat, per_file, register
from reaction.motion.loaders.smpl import SMPL_JOINT_OF_BODY, smpl_rotations_to_clip
from reaction.motion.retarget import RetargetConfig, resample_linear, retarget_positions

CHI3D_FPS = 50.0
ACTOR_FIRST = [1, 0]


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise MotionDataError(path, "file does not exist") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise MotionDataError(path, f"not valid JSON ({error})") from None


def _array(data: dict, key: str, path: Path, persons_first: bool = True) -> np.ndarray:
    if key not in data:
        raise MotionDataError(path, f"missing key {key!r} (keys present: {', '.join(sorted(data))})")
    try:
        array = np.asarray(data[key], dtype=np.float64)
    except (ValueError, TypeError):
        raise MotionDataError(path, f"{key!r} is not a rectangular numeric array") from None
    if persons_first and (array.ndim < 2 or array.shape[0] != 2):
        raise MotionDataError(path, f"{key!r} must have a leading person axis of 2, got shape {array.shape}")
    return array


def load_chi3d_smplx(path: str | os.PathLike, fps: float = CHI3D_FPS) -> InteractionClip:
    path = Path(path)
    data = _read_json(path)
    transl = _array(data, "transl", path)
    orient = _array(data, "global_orient", path)
    pose = _array(data, "body_pose", path)
    frames = transl.shape[1]
    if transl.shape != (2, frames, 3):
        raise MotionDataError(path, f"'transl' must have shape (2, frames, 3), got {transl.shape}")
    orient = orient.reshape(2, frames, -1, 3, 3) if orient.size == 2 * frames * 9 else orient
    return smpl_rotations_to_clip(
        orient[ACTOR_FIRST],
        pose[ACTOR_FIRST],
        transl[ACTOR_FIRST],
        fps=fps,
        source=str(path),
        name=f"{path.parent.parent.name}_{path.stem}",
        metadata={"source_format": "chi3d_smplx", "source_files": [str(path)], "roles": ["actor", "reactor"], "subjects": [path.parent.parent.name] * 2, "chi3d_person_order": ACTOR_FIRST},
    )


def load_chi3d_joints(path: str | os.PathLike, fps: float = CHI3D_FPS, retarget: RetargetConfig = RetargetConfig()) -> InteractionClip:
    path = Path(path)
    data = _read_json(path)
    joints = _array({"joints3d_25": data} if isinstance(data, list) else data, "joints3d_25", path)
    if joints.ndim != 4 or joints.shape[2:] != (25, 3):
        raise MotionDataError(path, f"joints must have shape (2, frames, 25, 3), got {joints.shape}")
    if not np.isfinite(joints).all():
        frame = int(np.nonzero(~np.isfinite(joints).reshape(2, joints.shape[1], -1).all(-1).all(0))[0][0])
        raise MotionDataError(path, f"frame {frame} contains NaN or infinite values")
    joints = joints[ACTOR_FIRST]
    if np.abs(joints).max() > 50.0:
        joints = joints / 1000.0  # millimetres
    joints = resample_linear(joints, fps, CANONICAL_FPS, axis=1)
    bodies = [b for b in range(sk.NUM_BODIES) if SMPL_JOINT_OF_BODY[b] < 22]
    targets = torch.from_numpy(joints[:, :, [SMPL_JOINT_OF_BODY[b] for b in bodies]])
    result = retarget_positions(targets, bodies, [1.0] * len(bodies), retarget)
    return grounded_clip(
        result.root_pos_w, result.root_quat_w, result.joint_angles, f"{path.parent.parent.name}_{path.stem}", source=str(path),
        metadata={"source_format": "chi3d_joints", "source_files": [str(path)], "roles": ["actor", "reactor"], "source_fps": fps, "chi3d_person_order": ACTOR_FIRST},
    )


register(MotionFormat("chi3d", "Chi3D SMPL-X parameter .json files, two persons", (".json",), per_file(lambda path, options: load_chi3d_smplx(path))))
register(
    MotionFormat("chi3d-joints", "Chi3D 3D joint .json files, two persons (retargeted by IK)", (".json",),
                 per_file(lambda path, options: load_chi3d_joints(path, retarget=options.retarget)))
)  # fmt: skip
