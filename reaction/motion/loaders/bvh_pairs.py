"""BVH files (one person each) -> canonical clips, through scaling and IK retargeting."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from reaction.humanoid import skeleton as sk
from reaction.humanoid.mjcf import HumanoidConfig
from reaction.motion.bvh import BvhMotion, load_bvh
from reaction.motion.clip import CANONICAL_FPS, InteractionClip
from reaction.motion.errors import MotionDataError
from reaction.motion.grounding import grounded_clip
from reaction.motion.loaders.registry import ConversionJob, LoadOptions, MotionFormat, register
from reaction.motion.retarget import RetargetConfig, resample_linear, retarget_positions, scale_factor
from reaction.motion.skeleton_maps import SkeletonMap, detect_skeleton

# y-up files (x left, y up, z forward) into the project's frame (x forward, y left, z up).
_Y_UP_TO_Z_UP = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass
class RetargetReport:
    """Per-clip retargeting quality on the matched joints."""

    name: str
    mean_error_mm: float
    max_error_mm: float
    per_joint_mean_error_mm: dict[str, float]
    scale: float
    range_violation_rad: float = 0.0  # largest excess of a hinge over its range before the IK's final clamp
    source_partner_distance_m: np.ndarray | None = None  # (T,) pelvis distance, scaled source
    clip_partner_distance_m: np.ndarray | None = None  # (T,) pelvis distance, retargeted clip

    def summary(self) -> dict:
        out = {
            "name": self.name,
            "mean_error_mm": round(self.mean_error_mm, 2),
            "max_error_mm": round(self.max_error_mm, 2),
            "scale": round(self.scale, 4),
            "range_violation_rad": round(self.range_violation_rad, 4),
            "per_joint_mean_error_mm": {k: round(v, 2) for k, v in self.per_joint_mean_error_mm.items()},
        }
        if self.source_partner_distance_m is not None:
            gap = np.abs(self.source_partner_distance_m - self.clip_partner_distance_m)
            out["partner_distance_error_mm"] = {"mean": round(float(gap.mean()) * 1000, 2), "max": round(float(gap.max()) * 1000, 2)}
        return out


def pair_bvh_files(paths: list[Path]) -> list[list[Path]]:
    """Group files '<subject>_<take>.bvh*' by take; subjects sort so the lowest is the actor."""
    groups: dict[str, list[Path]] = {}
    for path in sorted(paths):
        stem = path.name.split(".")[0]
        _, _, take = stem.partition("_")
        groups.setdefault(take or stem, []).append(path)
    return [groups[k] for k in sorted(groups)]


def mapped_positions(motion: BvhMotion, mapping: SkeletonMap) -> tuple[np.ndarray, list[int], list[float]]:
    """(T, K, 3) z-up positions (file units) of the mapped joints, their body indices and weights."""
    positions = motion.joint_positions()
    bodies, columns, weights = [], [], []
    for body in sk.BODY_NAMES:
        if body in mapping.joints:
            joint, weight = mapping.joints[body]
            bodies.append(sk.body_index(body))
            columns.append(motion.joint_names.index(joint))
            weights.append(weight)
    selected = positions[:, columns]
    if mapping.up_axis == "y_up":
        selected = selected @ _Y_UP_TO_Z_UP.T
    return selected, bodies, weights


def convert_bvh_group(
    paths: list[str | os.PathLike],
    name: str | None = None,
    family: str | None = None,
    roles: tuple[str, ...] = ("actor", "reactor"),
    retarget: RetargetConfig = RetargetConfig(),
    humanoid: HumanoidConfig = HumanoidConfig(),
    fps: float = CANONICAL_FPS,
) -> tuple[InteractionClip, RetargetReport]:
    """Retarget one BVH per person (captured together, one frame of reference) into one clip.

    All persons get one common scale, so their horizontal placement is the source's, scaled; each
    person is then stood on the ground on its own (reaction.motion.grounding says why).
    """
    if not 1 <= len(paths) <= 2:
        raise MotionDataError(", ".join(map(str, paths)), f"a clip holds 1 or 2 persons, got {len(paths)} files")
    motions = [load_bvh(p) for p in paths]
    first = motions[0]
    for other in motions[1:]:
        if other.num_frames != first.num_frames:
            raise MotionDataError(other.source, f"partners have different lengths: {other.num_frames} frames here, {first.num_frames} in {first.source}")
        if abs(other.frame_time_s - first.frame_time_s) > 1e-6:
            raise MotionDataError(other.source, f"partners have different frame rates ({other.fps:.3f} vs {first.fps:.3f} fps)")
    mappings = [detect_skeleton(m.joint_names, m.source, family) for m in motions]
    scales = []
    per_person = []
    for motion, mapping in zip(motions, mappings):
        rest = motion.rest_positions()
        if mapping.up_axis == "y_up":
            rest = rest @ _Y_UP_TO_Z_UP.T
        rest_by_body = {body: rest[motion.joint_names.index(joint)] for body, (joint, _) in mapping.joints.items()}
        try:
            scales.append(scale_factor(rest_by_body, humanoid))
        except ValueError as error:
            raise MotionDataError(motion.source, str(error)) from None
        per_person.append(mapped_positions(motion, mapping))
    body_sets = {tuple(p[1]) for p in per_person}
    if len(body_sets) != 1:
        raise MotionDataError(", ".join(m.source for m in motions), "partners use skeletons that map to different humanoid bodies")
    scale = float(np.mean(scales))
    _, bodies, weights = per_person[0]
    source_positions = np.stack([p[0] * scale for p in per_person])  # (P, T_source, K, 3)
    start = _first_steady_frame(source_positions, first.fps)
    if source_positions.shape[1] - start < 2:
        raise MotionDataError(first.source, "no steady motion: every frame jumps faster than a human moves")
    targets = resample_linear(source_positions[:, start:], first.fps, fps, axis=1)  # (P, T, K, 3)
    result = retarget_positions(torch.from_numpy(targets), bodies, weights, retarget, humanoid)

    clip_name = name or Path(first.source).name.split(".")[0]
    metadata = {
        "source_format": "bvh",
        "source_files": [str(p) for p in paths],
        "skeleton_family": mappings[0].family,
        "source_fps": first.fps,
        "roles": list(roles[: len(paths)]),
        "subjects": [Path(p).name.split(".")[0] for p in paths],
        "scale": scale,
        "trimmed_leading_source_frames": start,
    }
    clip = grounded_clip(result.root_pos_w, result.root_quat_w, result.joint_angles, clip_name, metadata, first.source, fps, humanoid)
    error_mm = result.joint_error_m.cpu().numpy() * 1000.0
    report = RetargetReport(
        name=clip_name,
        mean_error_mm=float(error_mm.mean()),
        max_error_mm=float(error_mm.max()),
        per_joint_mean_error_mm={sk.BODY_NAMES[b]: float(error_mm[..., k].mean()) for k, b in enumerate(bodies)},
        scale=scale,
        range_violation_rad=result.range_violation_rad,
    )
    if len(paths) == 2:
        # Partner distance as the distance between the centroids of each person's matched joints.
        source_centroid = targets.mean(axis=2)
        clip_centroid = clip.body_pos_w[:, :, bodies].mean(axis=2)
        report.source_partner_distance_m = np.linalg.norm(source_centroid[0] - source_centroid[1], axis=-1)
        report.clip_partner_distance_m = np.linalg.norm(clip_centroid[0] - clip_centroid[1], axis=-1)
    return clip, report


MAX_HUMAN_JOINT_SPEED_M_S = 12.0


def _first_steady_frame(positions: np.ndarray, fps: float, window: int = 4) -> int:
    """First source frame from which ``window`` consecutive steps stay under a human joint speed.

    Many BVH exports start with a few frames blending in from a calibration pose; they would
    teleport the humanoid, so they are dropped (and counted in the clip's metadata).
    """
    speed = np.linalg.norm(np.diff(positions, axis=1), axis=-1).max(axis=(0, 2)) * fps  # (T-1,)
    steady = speed < MAX_HUMAN_JOINT_SPEED_M_S
    for start in range(len(steady) - window + 1):
        if steady[start : start + window].all():
            return start
    return len(speed)


def _bvh_jobs(paths: list[Path], options: LoadOptions) -> list[ConversionJob]:
    groups = [[p] for p in paths] if options.single else pair_bvh_files(paths)

    def load(group: list[Path]):
        if len(group) == 1 and not options.single:
            raise MotionDataError(group[0], "no partner file found (e.g. 60_01 pairs with 61_01); give --single to convert one-person clips")
        clip, report = convert_bvh_group(group, family=options.skeleton, retarget=options.retarget)
        return clip, report.summary()

    return [ConversionJob(group[0].name.split(".")[0], lambda group=group: load(group)) for group in groups]


register(MotionFormat("bvh", "BVH files (.bvh, .bvh.xz, .bvh.gz); files differing only in the subject prefix (60_01 / 61_01) form a pair", (".bvh", ".bvh.xz", ".bvh.gz"), _bvh_jobs))
