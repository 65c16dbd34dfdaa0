"""`physreaction track`: track clips without a trained policy (sampling-based) and write the rollouts."""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from reaction.io.files import atomic_write_text
from tasks.tracking.clips import load_clips
from tasks.tracking.sampling import SamplingTrackerConfig, default_clips_at_once
from tools import checks


@dataclass
class TrackArgs:
    """Track both partners of every clip with the sampling-based tracker (no training needed).

    Writes one rollout per clip, OUT/<clip>_tracked.npz: the simulated motion in the canonical
    clip format, plus the per-step PD targets (extra array pd_targets, (2, T-1, 69) rad), the PD
    torques, the contact forces (partner_force_w, ground_force_w, (2, T-1, 24, 3) N) and the
    tracking cost; and OUT/track_report.json with success, G-MPJPE and time per
    clip (merged into an earlier report in OUT). `physreaction eval tracker --rollouts OUT` scores
    them like the RL tracker's. Rerunning the same command after a kill resumes it: a clip whose
    rollout in OUT was made with the same seed and search settings is not tracked again."""

    motions: tuple[Path, ...] = ()
    """canonical two-person clip files or folders"""
    builtin: bool = False
    """also the built-in interactions"""
    method: Literal["sampling"] = "sampling"
    """sampling: the search of tasks/tracking/sampling.py (the RL tracker runs through `eval tracker`)"""
    out: Path = Path("outputs/tracked")
    """output folder: one rollout per clip and track_report.json"""
    samples: int = 256
    """rollouts per 0.1 s window"""
    seed: int = 0
    """different seeds give different attempts"""
    threads: int | None = None
    """CPU threads for the rollouts; None: all cores"""
    device: str = "cpu"
    """cpu: rollouts on MuJoCo's C library; cuda: one world per rollout of the batched simulation
    on the GPU"""
    clips_at_once: int | None = None
    """clips searched together, one batch of rollouts per window for all; None: 1 on the CPU,
    enough for 4096 worlds (samples x clips) elsewhere. A clip's result does not depend on it"""
    sampling: SamplingTrackerConfig = field(default_factory=SamplingTrackerConfig)

    def check(self) -> None:
        checks.at_least("--samples", self.samples, 1)
        checks.at_least("--threads", self.threads, 1)
        checks.at_least("--clips-at-once", self.clips_at_once, 1)
        checks.usable_device("--device", self.device)
        if not self.motions and not self.builtin:
            raise ValueError("nothing to track: give --motions or --builtin")


def run_track(args: TrackArgs) -> int:
    from tqdm import tqdm

    from tasks.tracking.sampling import SamplingTracker

    config = dataclasses.replace(args.sampling, samples=args.samples, seed=args.seed, elites=min(args.sampling.elites, args.samples))
    config.validate()
    clips = load_clips(args.motions, args.builtin)
    report_path = args.out / "track_report.json"
    report = json.loads(report_path.read_text()) if report_path.is_file() else {"clips": {}}
    settings = json.loads(json.dumps(dataclasses.asdict(config)))  # as the rollout's JSON metadata holds them
    pending = []
    for clip in clips:
        if _already_tracked(report.get("clips", {}).get(f"{clip.name}@seed{args.seed}"), args.seed, settings):
            tqdm.write(f"{clip.name}: already tracked with these settings, kept")
        else:
            pending.append(clip)
    if not pending:
        return 0
    clips_at_once = args.clips_at_once or default_clips_at_once(args.device, args.samples)
    tracker = SamplingTracker(config, threads=args.threads, device=args.device, clips_at_once=min(clips_at_once, len(pending)))
    start_time = time.perf_counter()
    try:
        with tqdm(total=sum(clip.num_frames - 1 for clip in pending), desc=f"tracking {len(pending)} clips", unit="frame") as bar:
            for done, (index, result) in enumerate(tracker.track_many([(clip, None) for clip in pending], progress=bar.update), start=1):
                clip = pending[index]
                entry = _write_rollout(args, config, clip, result)
                report["clips"][f"{clip.name}@seed{args.seed}"] = entry
                # Throughput of this run so far: with several clips at once, a clip's own wall
                # time also counts the rollouts of the clips beside it.
                wall_s = time.perf_counter() - start_time
                report["last_run"] = {"clips": done, "clips_at_once": tracker.clips_at_once, "wall_s": round(wall_s, 1), "clips_per_minute": done / (wall_s / 60),
                                      **{name: round(seconds, 1) for name, seconds in tracker.time_split.items()}}  # fmt: skip
                tqdm.write(f"{clip.name}: success {entry['success']}, tracked {entry['tracked_s']:.1f} s, G-MPJPE {entry['g_mpjpe_mm']:.0f} mm, {result.wall_s:.0f} s")
                atomic_write_text(report_path, json.dumps(report, indent=2) + "\n")
    finally:
        tracker.close()
    return 0


def _write_rollout(args: TrackArgs, config: SamplingTrackerConfig, clip, result) -> dict:
    """Write a clip's rollout to OUT and return its report entry."""
    from tasks.tracking.evaluation import score_rollouts, summarize

    rollout = result.rollout_clip
    rollout.metadata.update({"seed": args.seed, "sampling": dataclasses.asdict(config)})
    args.out.mkdir(parents=True, exist_ok=True)
    path = rollout.save(
        args.out / f"{rollout.name}.npz",
        extra_arrays={"pd_targets": result.pd_targets.swapaxes(0, 1), "joint_torque": result.joint_torque.swapaxes(0, 1), "cost": result.cost,
                      "partner_force_w": result.contact_forces.partner_force_w.swapaxes(0, 1),
                      "ground_force_w": result.contact_forces.ground_force_w.swapaxes(0, 1)},  # fmt: skip
    )
    entry = summarize(score_rollouts([clip], [rollout]))["per_clip"][0]
    entry.update({"file": str(path), "seed": args.seed, "wall_s": round(result.wall_s, 1), "minutes_per_10_s": result.wall_s / 60 / (clip.duration_s / 10)})
    return entry


def _already_tracked(entry: dict | None, seed: int, settings: dict) -> bool:
    """Whether a report entry's rollout exists and was tracked with this seed and these search settings."""
    from reaction.motion.clip import InteractionClip

    if entry is None or not Path(entry.get("file", "")).is_file():
        return False
    metadata = InteractionClip.load(entry["file"]).metadata
    return metadata.get("seed") == seed and metadata.get("sampling") == settings
