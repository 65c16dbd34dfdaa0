"""Demonstration generation: track every clip several times and keep what stays on the reference.

Each (clip, attempt) is tracked by the sampling-based tracker with its own seed (the seed draws
the search's perturbations, so attempts differ). An attempt whose partners both stay within
``threshold_m`` (mean body distance, the success criterion of ``reaction.metrics.tracking``) to
the clip's end is kept whole; from one that fails, the stretch before the first failure is kept,
ending ``margin_s`` before it, if it lasts at least ``min_window_s``. A kept item records, per
control step and for both partners, the simulated state, the PD targets applied and the contact
forces (see ``reaction.demos.dataset``); the sampling tracker's states are the exact replay of its
targets.

Attempts run in a fixed order and a dataset folder resumes (``DemoWriter``), so a killed job rerun
with the same command finishes with the same shards as an uninterrupted one.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reaction.demos import DemoItem, DemoWriter
from reaction.demos.dataset import RANK_FOLDER, REFERENCE_FRAME
from reaction.metrics.tracking import FAILURE_DISTANCE_M, SUCCESS_BODIES
from reaction.motion.clip import InteractionClip
from tasks.tracking.sampling import SamplingResult, SamplingTracker, SamplingTrackerConfig


@dataclass(frozen=True)
class DemoJobConfig:
    attempts: int = 10
    """attempts per clip (seeds seed, seed + 1, ...)"""
    seed: int = 0
    threshold_m: float = FAILURE_DISTANCE_M
    """a frame is on the reference while both partners' mean body distance is under this (m)"""
    min_window_s: float = 2.0
    """shortest stretch kept from a failed attempt (s)"""
    margin_s: float = 0.5
    """a kept stretch of a failed attempt ends this long before the failure (s)"""
    shard_steps: int = 4096

    def check(self) -> None:
        if self.attempts < 1 or self.shard_steps < 1:
            raise ValueError(f"attempts and shard steps must be at least 1, got {self.attempts}, {self.shard_steps}")
        if not self.threshold_m > 0 or self.min_window_s < 0 or self.margin_s < 0:
            raise ValueError("the threshold must be positive and the window lengths non-negative")


def kept_window(distance_m: np.ndarray, fps: float, config: DemoJobConfig) -> tuple[int, int] | None:
    """(start, end) frames of the stretch kept from an attempt whose per-frame distance (T, H) is
    given; end is exclusive and at most T - 1 (the last state has no action); None: nothing kept."""
    frames = distance_m.shape[0]
    off = (distance_m >= config.threshold_m).any(-1)
    if not off.any():
        return 0, frames - 1
    end = int(np.argmax(off)) - int(round(config.margin_s * fps))
    return (0, end) if end >= max(1, int(round(config.min_window_s * fps))) else None


def attempt_items(clip: InteractionClip, attempt: int, result: SamplingResult, tracker: SamplingTracker, config: DemoJobConfig) -> list[DemoItem]:
    """The item an attempt keeps (none or one)."""
    body_pos, _, _ = tracker.body_states(result.physics)  # (T, H, 24, 3)
    reference = np.moveaxis(clip.body_pos_w, 0, 1)
    distance = np.linalg.norm(body_pos.numpy()[..., SUCCESS_BODIES, :] - reference[..., SUCCESS_BODIES, :], axis=-1).mean(-1)
    window = kept_window(distance, clip.fps, config)
    if window is None:
        return []
    start, end = window
    c = tracker.engine.coordinates(result.physics[start:end])
    arrays = {
        "root_pos_w": c.root_pos_w, "root_quat_w": c.root_quat_w, "root_lin_vel_w": c.root_lin_vel_w,
        "root_ang_vel_w": c.root_ang_vel_w, "joint_angles": c.joint_angles, "joint_velocities": c.joint_velocities,
        "pd_targets": result.pd_targets[start:end], "partner_force_w": result.contact_forces.partner_force_w[start:end],
        "ground_force_w": result.contact_forces.ground_force_w[start:end], REFERENCE_FRAME: np.arange(start, end, dtype=np.int32),
    }  # fmt: skip
    quality = {"mean_distance_m": float(distance[start:end].mean()), "max_distance_m": float(distance[start:end].max()), "full_clip": end == clip.num_frames - 1}
    return [DemoItem(clip.name, attempt, start, {k: np.asarray(v, dtype=np.float32) if k != REFERENCE_FRAME else v for k, v in arrays.items()}, quality)]


def tracker_identity(sampling: SamplingTrackerConfig) -> str:
    """What the dataset records as its tracker: the method and a hash of its settings."""
    settings = json.dumps(dataclasses.asdict(sampling), sort_keys=True)
    return f"sampling:{hashlib.sha256(settings.encode()).hexdigest()[:16]}"


def generate_demos(
    clips: list[InteractionClip],
    out: Path,
    config: DemoJobConfig,
    sampling: SamplingTrackerConfig,
    threads: int | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    stop_after_attempts: int | None = None,
    rank: int = 0,
    world_size: int = 1,
    device: str = "cpu",
    clips_at_once: int = 1,
) -> DemoWriter:
    """Run every (clip, attempt) not yet in ``out`` and write what it keeps (the search on
    ``device``, ``clips_at_once`` attempts searched together: see ``SamplingTracker``).
    ``progress(key, kept items, control steps)`` is called after each attempt (the search tracks a
    clip to its end: its frames less one); ``stop_after_attempts`` ends the
    job early, as a kill would (for tests: the buffered items are not written).

    Split over ``world_size`` processes, rank r tracks clips r, r + W, ... into
    out/rank_00r/ (a dataset of its own, resumable like any); ``merge_ranks(out)`` joins them."""
    config.check()
    if not 0 <= rank < world_size:
        raise ValueError(f"rank {rank} is not one of the {world_size} ranks")
    job = {"job": dataclasses.asdict(config), "sampling": dataclasses.asdict(sampling), "fps": clips[0].fps if clips else 30.0}
    if device != "cpu":  # another engine (float32 MuJoCo-Warp): its demos never mix with the CPU's
        job["device"] = device
    if world_size > 1:
        job["partition"] = {"rank": rank, "world_size": world_size}
        clips, out = clips[rank::world_size], Path(out) / RANK_FOLDER.format(rank)
    writer = DemoWriter(out, job, tracker_identity(sampling), [clip.name for clip in clips], config.shard_steps)
    done = writer.attempts_done()
    pending = [(clip, attempt) for clip in clips for attempt in range(config.attempts) if f"{clip.name}#{attempt}" not in done]
    stopping_early = stop_after_attempts is not None and stop_after_attempts < len(pending)
    if stopping_early:
        pending = pending[:stop_after_attempts]
    tracker = SamplingTracker(sampling, threads=threads, device=device, clips_at_once=clips_at_once)
    # Attempts finish out of order when searched together; they are written in the fixed order
    # (a finished one waits for those before it), so shards never depend on the batching.
    finished: dict[int, SamplingResult] = {}
    ran = 0
    try:
        results = tracker.track_many([(clip, config.seed + attempt) for clip, attempt in pending])
        for index, result in results:
            finished[index] = result
            while ran in finished:
                (clip, attempt), result = pending[ran], finished.pop(ran)
                key = f"{clip.name}#{attempt}"
                items = attempt_items(clip, attempt, result, tracker, config)
                writer.add_attempt(key, items)
                ran += 1
                if progress is not None:
                    progress(key, len(items), clip.num_frames - 1)
        if not stopping_early:
            writer.close()
    finally:
        tracker.close()
    return writer
