"""`physreaction train tracker` and `physreaction eval tracker` (tasks/tracking/training.py and
policy.py do the work)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from reaction.io.files import atomic_write_text
from reaction.motion.clip import InteractionClip
from tasks.tracking.clips import load_clips
from tasks.tracking.evaluation import TrackedRollout, score_rollouts, summarize
from tasks.tracking.policy import track_clips
from tasks.tracking.training import TrainingConfig, train_tracker
from tools import checks

_ASSETS = Path(__file__).resolve().parents[1] / "assets" / "tracker"
PACKAGED_TRACKER = next((p for p in (_ASSETS / "tracker.pt", _ASSETS / "in_progress" / "tracker.pt") if p.is_file()), _ASSETS / "tracker.pt")


@dataclass
class TrainTrackerArgs(TrainingConfig):
    """Train the PHC-style tracker with rsl-rl PPO (both partners of each clip in one world)."""

    def check(self) -> None:
        checks.at_least("--num-envs", self.num_envs, 2)
        if self.num_envs % 2:
            raise ValueError(f"--num-envs counts humanoids and must be even (two per world), got {self.num_envs}")
        checks.at_least("--max-iterations", self.max_iterations, 1)
        checks.positive("--max-minutes", self.max_minutes)
        checks.usable_device("--device", self.device)
        checks.existing_file("--resume", self.resume)


@dataclass
class EvalTrackerArgs:
    """Track every clip from its first frame to its end (both partners together) and score it;
    or, with --rollouts, score rollouts another tracker wrote (e.g. `physreaction track`)."""

    checkpoint: Path = PACKAGED_TRACKER
    """tracker checkpoint (default: the package's trained tracker, else its in-progress one)"""
    motions: tuple[Path, ...] = ()
    """the reference clips (files or folders)"""
    builtin: bool = False
    """also the built-in interactions"""
    rollouts: tuple[Path, ...] = ()
    """tracked rollout files or folders: scored against the references they name, no tracking run"""
    device: str = "cpu"
    out: Path | None = None
    """where to write the result JSON (printed either way)"""

    def check(self) -> None:
        checks.usable_device("--device", self.device)
        if not self.rollouts:
            checks.existing_file("--checkpoint", self.checkpoint)


def run_train_tracker(args: TrainTrackerArgs) -> int:
    return train_tracker(args)


# ----------------------------------------------------------------------------------------------
def run_eval_tracker(args: EvalTrackerArgs) -> dict:
    clips = load_clips(args.motions, args.builtin)
    if args.rollouts:
        rollout = _read_rollouts(args.rollouts, clips)
        result = {"rollouts": [str(p) for p in args.rollouts], "tracker": rollout.recorded[0].metadata.get("tracker"), **summarize(rollout)}
    else:
        rollout = track_clips(args.checkpoint, clips, args.device)
        result = {"checkpoint": str(args.checkpoint), "device": args.device, **summarize(rollout)}
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        atomic_write_text(args.out, text + "\n")
    return result


def _read_rollouts(paths: tuple[Path, ...], references: list[InteractionClip]) -> TrackedRollout:
    """The rollout files, each matched to the reference clip its metadata names."""
    from reaction.motion.errors import MotionDataError
    from reaction.motion.library import find_clip_files

    by_name = {clip.name: clip for clip in references}
    rollouts, matched = [], []
    for path in find_clip_files(list(paths)):
        rollout = InteractionClip.load(path)
        reference = rollout.metadata.get("reference")
        if reference is None:
            raise MotionDataError(path, "not a tracked rollout (its metadata names no reference clip)")
        if reference not in by_name:
            raise MotionDataError(path, f"tracks clip {reference!r}, which is not among the given --motions")
        rollouts.append(rollout)
        matched.append(by_name[reference])
    return score_rollouts(matched, rollouts)
