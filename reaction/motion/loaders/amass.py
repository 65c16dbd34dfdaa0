"""AMASS .npz (SMPL-H / SMPL-X parameters, one person, z-up) -> a one-person clip."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from reaction.motion.clip import InteractionClip
from reaction.motion.errors import MotionDataError
from reaction.motion.loaders.registry import MotionFormat, per_file, register
from reaction.motion.loaders.smpl import smpl_rotations_to_clip


def load_amass(path: str | os.PathLike) -> InteractionClip:
    path = Path(path)
    try:
        data = dict(np.load(path, allow_pickle=False))
    except FileNotFoundError:
        raise MotionDataError(path, "file does not exist") from None
    except Exception as error:
        raise MotionDataError(path, f"not a readable .npz file ({error})") from None
    for key in ("poses", "trans"):
        if key not in data:
            raise MotionDataError(path, f"missing key {key!r} (keys present: {', '.join(sorted(data))})")
    fps_key = next((k for k in ("mocap_framerate", "mocap_frame_rate") if k in data), None)
    if fps_key is None:
        raise MotionDataError(path, "missing key 'mocap_framerate' (or 'mocap_frame_rate')")
    poses, trans = data["poses"], data["trans"]
    if poses.ndim != 2 or poses.shape[1] < 66:
        raise MotionDataError(path, f"'poses' must have shape (frames, 156 or 165), got {poses.shape}")
    if trans.shape != (poses.shape[0], 3):
        raise MotionDataError(path, f"'trans' must have shape ({poses.shape[0]}, 3), got {trans.shape}")
    fps = float(data[fps_key])
    if not fps > 0:
        raise MotionDataError(path, f"frame rate {fps} is not positive")
    gender = str(data["gender"]) if "gender" in data else "unknown"
    return smpl_rotations_to_clip(
        poses[None, :, 0:3],
        poses[None, :, 3:66].reshape(1, -1, 21, 3),
        trans[None],
        fps=fps,
        source=str(path),
        name=path.stem,
        metadata={"source_format": "amass", "source_files": [str(path)], "roles": ["actor"], "subjects": [path.parent.name], "gender": gender},
    )


register(MotionFormat("amass", "AMASS SMPL(-H/-X) parameter .npz files, one person each", (".npz",), per_file(lambda path, options: load_amass(path))))
