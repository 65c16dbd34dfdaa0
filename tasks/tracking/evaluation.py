"""Scoring tracked rollouts against their reference clips (either tracker, same numbers)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from reaction.metrics.tracking import tracking_metrics
from reaction.motion.clip import InteractionClip


@dataclass
class TrackedRollout:
    """Both partners of every clip tracked from frame 0 to the clip's end (padded to the longest)."""

    clips: list[InteractionClip]
    recorded: list[InteractionClip]  # the simulated motion, canonical format, one per clip
    metrics: dict[str, torch.Tensor]  # per humanoid (2 * clips,), see reaction.metrics.tracking
    steps_per_s: float  # humanoid control steps per second


def score_rollouts(references: list[InteractionClip], rollouts: list[InteractionClip], steps_per_s: float = float("nan")) -> TrackedRollout:
    """Metrics of rollouts (one per reference, same fps, at most as long) against their references."""
    if len(references) != len(rollouts):
        raise ValueError(f"{len(rollouts)} rollouts for {len(references)} references")
    frames = max(r.num_frames for r in rollouts)
    sim_pos = torch.zeros(frames, 2 * len(rollouts), 24, 3)
    ref_pos = torch.zeros_like(sim_pos)
    valid = torch.zeros(frames, 2 * len(rollouts), dtype=torch.bool)
    for i, (reference, rollout) in enumerate(zip(references, rollouts)):
        n = min(rollout.num_frames, reference.num_frames)
        sim_pos[:n, 2 * i : 2 * i + 2] = torch.from_numpy(np.swapaxes(rollout.body_pos_w[:, :n], 0, 1))
        ref_pos[:n, 2 * i : 2 * i + 2] = torch.from_numpy(np.swapaxes(reference.body_pos_w[:, :n], 0, 1))
        valid[:n, 2 * i : 2 * i + 2] = True
    metrics = tracking_metrics(sim_pos, ref_pos, valid, fps=references[0].fps)
    return TrackedRollout(references, rollouts, metrics, steps_per_s)


def trim_clip(clip: InteractionClip, frames: int) -> InteractionClip:
    """The first ``frames`` frames of a clip."""
    keys = ("root_pos_w", "root_quat_w", "joint_angles", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w", "joint_velocities", "foot_contact")
    return InteractionClip(**{k: getattr(clip, k)[:, :frames] for k in keys}, fps=clip.fps, name=clip.name, metadata=clip.metadata)


METRIC_KEYS = ("tracked_s", "g_mpjpe_mm", "mpjpe_mm", "accel_error_mm", "velocity_error_mm")


def summarize(rollout: TrackedRollout) -> dict:
    metrics = rollout.metrics
    per_clip = []
    for i, clip in enumerate(rollout.clips):
        rows = slice(2 * i, 2 * i + 2)
        per_clip.append({
            "clip": clip.name,
            "frames": clip.num_frames,
            "success": bool(metrics["success"][rows].all()),
            "success_per_person": [bool(v) for v in metrics["success"][rows]],
            **{k: float(metrics[k][rows].mean()) for k in METRIC_KEYS},
            "tracked_fraction": float(metrics["tracked_s"][rows].mean()) * clip.fps / clip.num_frames,
        })  # fmt: skip
    succeeded = metrics["success"]
    return {
        "clips": len(per_clip),
        "success_rate": sum(c["success"] for c in per_clip) / len(per_clip),
        "success_rate_per_person": float(succeeded.float().mean()),
        "tracked_fraction": sum(c["tracked_fraction"] for c in per_clip) / len(per_clip),
        **{k: float(metrics[k].mean()) for k in METRIC_KEYS},
        # Errors over all humanoids include those that fell (metres off for the rest of the clip),
        # so they are also given over the successfully tracked humanoids alone.
        "successful_only": {
            "humanoids": int(succeeded.sum()),
            **{k: float(metrics[k][succeeded].mean()) if succeeded.any() else None for k in METRIC_KEYS},
        },
        "eval_steps_per_s": rollout.steps_per_s,
        "per_clip": per_clip,
    }
