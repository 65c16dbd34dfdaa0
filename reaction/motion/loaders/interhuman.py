"""InterHuman: processed (T, 492) joint arrays of two persons, or raw SMPL .pkl files.

Layout: motions/<id>.pkl, motions_processed/person1/<id>.npy and person2/<id>.npy,
annots/<id>.txt, split files train.txt / val.txt / test.txt and ignore_list.txt. Person 1 is
the actor, person 2 the reactor. Processed arrays are z-up, 30 fps: 62 joint positions x 3, then
51 rotations x 6; the first 22 positions are SMPL's body joints, retargeted by IK here.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from reaction.humanoid import skeleton as sk
from reaction.io.safe_pickle import load_data_pickle
from reaction.motion.clip import CANONICAL_FPS, InteractionClip
from reaction.motion.errors import MotionDataError
from reaction.motion.grounding import grounded_clip
from reaction.motion.loaders.registry import ConversionJob, LoadOptions, MotionFormat, per_file, register
from reaction.motion.loaders.smpl import SMPL_JOINT_OF_BODY, smpl_rotations_to_clip
from reaction.motion.retarget import RetargetConfig, retarget_positions

PROCESSED_WIDTH = 492
SMPL_BODY_JOINTS = 22


def read_id_list(path: str | os.PathLike) -> list[str]:
    path = Path(path)
    if not path.is_file():
        raise MotionDataError(path, "split or ignore list does not exist")
    return [line.strip() for line in path.read_text().splitlines() if line.strip()]


def interhuman_ids(root: str | os.PathLike, split: str = "train") -> list[str]:
    """Clip ids of a split (train / val / test / all), minus those in ignore_list.txt."""
    root = Path(root)
    ignored = set(read_id_list(root / "ignore_list.txt")) if (root / "ignore_list.txt").exists() else set()
    if split == "all":
        ids = sorted(p.stem for p in (root / "motions_processed" / "person1").glob("*.npy"))
    else:
        ids = read_id_list(root / f"{split}.txt")
    return [i for i in ids if i not in ignored]


def _load_processed(path: Path) -> np.ndarray:
    try:
        array = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise MotionDataError(path, "file does not exist") from None
    except Exception as error:
        raise MotionDataError(path, f"not a readable .npy file ({error})") from None
    if array.ndim != 2 or array.shape[1] != PROCESSED_WIDTH:
        raise MotionDataError(path, f"expected shape (frames, {PROCESSED_WIDTH}), got {array.shape}")
    if not np.isfinite(array).all():
        frame = int(np.nonzero(~np.isfinite(array).all(axis=1))[0][0])
        raise MotionDataError(path, f"frame {frame} contains NaN or infinite values")
    return array


def load_interhuman_processed(root: str | os.PathLike, clip_id: str, retarget: RetargetConfig = RetargetConfig()) -> tuple[InteractionClip, np.ndarray]:
    """One processed pair -> (clip, per-joint retarget error (P, T, 22) in m)."""
    root = Path(root)
    paths = [root / "motions_processed" / person / f"{clip_id}.npy" for person in ("person1", "person2")]
    arrays = [_load_processed(p) for p in paths]
    if arrays[0].shape[0] != arrays[1].shape[0]:
        raise MotionDataError(paths[1], f"partners have different lengths: {arrays[1].shape[0]} frames vs {arrays[0].shape[0]} in {paths[0]}")
    positions = np.stack([a[:, : SMPL_BODY_JOINTS * 3].reshape(-1, SMPL_BODY_JOINTS, 3) for a in arrays])
    # Our bodies whose SMPL joint is among the 22 body joints (the hands are not).
    bodies = [b for b in range(sk.NUM_BODIES) if SMPL_JOINT_OF_BODY[b] < SMPL_BODY_JOINTS]
    targets = torch.from_numpy(positions[:, :, [SMPL_JOINT_OF_BODY[b] for b in bodies]])
    result = retarget_positions(targets, bodies, [1.0] * len(bodies), retarget)
    annotation = root / "annots" / f"{clip_id}.txt"
    metadata = {
        "source_format": "interhuman_processed",
        "source_files": [str(p) for p in paths],
        "roles": ["actor", "reactor"],
        "subjects": ["person1", "person2"],
        "text": annotation.read_text().strip().splitlines() if annotation.exists() else [],
    }
    clip = grounded_clip(result.root_pos_w, result.root_quat_w, result.joint_angles, clip_id, metadata, str(paths[0]))
    return clip, result.joint_error_m.cpu().numpy()


def load_interhuman_raw(path: str | os.PathLike, fps: float = CANONICAL_FPS) -> InteractionClip:
    """A raw SMPL pickle with 'person1' and 'person2' dicts ('trans', 'root_orient', 'pose_body')."""
    path = Path(path)
    try:
        with open(path, "rb") as handle:
            data = load_data_pickle(handle)
    except FileNotFoundError:
        raise MotionDataError(path, "file does not exist") from None
    except Exception as error:
        raise MotionDataError(path, f"not a readable pickle ({error})") from None
    if not isinstance(data, dict):
        raise MotionDataError(path, f"expected a dict of persons, got {type(data).__name__}")
    persons = []
    for person in ("person1", "person2"):
        if person not in data:
            raise MotionDataError(path, f"missing key {person!r}")
        entry = data[person]
        for key in ("trans", "root_orient", "pose_body"):
            if key not in entry:
                raise MotionDataError(path, f"{person} lacks key {key!r}")
        persons.append({k: np.asarray(entry[k], dtype=np.float64) for k in ("trans", "root_orient", "pose_body")})
    lengths = [p["trans"].shape[0] for p in persons]
    if lengths[0] != lengths[1]:
        raise MotionDataError(path, f"partners have different lengths: {lengths[0]} and {lengths[1]} frames")
    for person, entry in zip(("person1", "person2"), persons):
        frames = entry["trans"].shape[0]
        expected = {"trans": (frames, 3), "root_orient": (frames, 3), "pose_body": (frames, 63)}
        for key, shape in expected.items():
            if entry[key].shape != shape:
                raise MotionDataError(path, f"{person}.{key} has shape {entry[key].shape}, expected {shape}")
    return smpl_rotations_to_clip(
        np.stack([p["root_orient"] for p in persons]),
        np.stack([p["pose_body"].reshape(-1, 21, 3) for p in persons]),
        np.stack([p["trans"] for p in persons]),
        fps=fps,
        source=str(path),
        name=path.stem,
        metadata={"source_format": "interhuman_raw", "source_files": [str(path)], "roles": ["actor", "reactor"], "subjects": ["person1", "person2"]},
    )


def _processed_jobs(roots: list[Path], options: LoadOptions) -> list[ConversionJob]:
    def load(root: Path, clip_id: str):
        clip, joint_error_m = load_interhuman_processed(root, clip_id, options.retarget)
        error_mm = joint_error_m * 1000.0
        return clip, {"mean_error_mm": float(error_mm.mean()), "max_error_mm": float(error_mm.max())}

    return [ConversionJob(clip_id, lambda root=root, clip_id=clip_id: load(root, clip_id)) for root in roots for clip_id in interhuman_ids(root, options.split)]


register(MotionFormat("interhuman", "InterHuman data set roots (processed joint arrays, retargeted by IK; --split)", (), _processed_jobs))
register(MotionFormat("interhuman-raw", "InterHuman raw SMPL .pkl files (read without running code)", (".pkl",), per_file(lambda path, options: load_interhuman_raw(path))))
