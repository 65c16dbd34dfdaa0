"""The clips a tracker trains and is evaluated on: canonical two-person clips at 30 fps."""

from __future__ import annotations

from pathlib import Path

from reaction.motion.clip import CANONICAL_FPS, InteractionClip
from reaction.motion.errors import MotionDataError
from reaction.motion.library import find_clip_files

OBSERVATION_HORIZON_STEPS = 2  # the goal observation reads the reference one step ahead


def load_clips(motions: tuple[Path, ...], builtin: bool) -> list[InteractionClip]:
    from reaction.motion.procedural import builtin_clips

    clips = [InteractionClip.load(p) for p in find_clip_files(list(motions))] if motions else []
    if builtin:
        clips += builtin_clips()
    if not clips:
        raise MotionDataError(", ".join(map(str, motions)) or "<none>", "no motion clips: give --motions or keep the built-in interactions")
    for clip in clips:
        if clip.num_persons != 2:
            raise MotionDataError(clip.name, f"the tracker trains on two-person clips, this one has {clip.num_persons}")
        if clip.fps != CANONICAL_FPS:
            # The tracker steps once per frame (30 Hz control); evaluation counts steps in frames.
            raise MotionDataError(clip.name, f"clip is at {clip.fps:g} fps; the tracker needs the canonical {CANONICAL_FPS:g} fps")
        if clip.num_frames < OBSERVATION_HORIZON_STEPS + 1:
            raise MotionDataError(clip.name, f"clip has {clip.num_frames} frames, shorter than the observation horizon ({OBSERVATION_HORIZON_STEPS + 1})")
    return clips
