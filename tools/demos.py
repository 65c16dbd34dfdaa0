"""`physreaction demos generate | info`: make a demonstration dataset; what it holds, whether it is whole."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

from reaction.demos import DemoDataError, DemoDataset
from tasks.tracking.demos import DemoJobConfig
from tasks.tracking.sampling import SamplingTrackerConfig, default_clips_at_once
from tools import checks


@dataclass
class DemosGenerateArgs:
    """Track every clip --attempts times and keep what stays on the reference (both partners),
    into a sharded dataset; rerunning the same command after a kill resumes it."""

    motions: tuple[Path, ...] = ()
    """canonical two-person clip files or folders"""
    builtin: bool = False
    """also the built-in interactions"""
    tracker: str = "sampling"
    """sampling: the sampling-based tracker (CPU); or an RL tracker checkpoint (tracker.pt), batched over --num-worlds"""
    device: str = "cpu"
    """the tracker's device (cuda: the sampling tracker's rollouts are worlds of the batched simulation)"""
    num_worlds: int = 64
    """the RL tracker's (clip, attempt) pairs simulated at once"""
    action_noise: float = 1.0
    """the RL tracker's exploration: actions are mean + action_noise * its std * N(0, 1)"""
    staggered_starts: bool = False
    """the RL tracker's attempts start spread over each clip (attempt a of A at a/A of the way in)
    instead of all at its first frame: demonstrations from the whole clip from a tracker that holds a pair only briefly"""
    out: Path = Path("outputs/demos")
    """dataset folder (manifest.json and shards)"""
    samples: int = 128
    """the sampling tracker's rollouts per 0.1 s window"""
    threads: int | None = None
    """CPU threads for the rollouts; None: all cores"""
    clips_at_once: int | None = None
    """the sampling tracker's attempts searched together, one batch of rollouts per window; None:
    1 on the CPU, enough for 4096 worlds (samples x attempts) elsewhere"""
    rank: int | None = None
    """this process's part of a job split over --world-size processes (default: torchrun's RANK, else 0)"""
    world_size: int | None = None
    """processes the clips are split over (default: torchrun's WORLD_SIZE, else 1); each writes
    OUT/rank_NNN, and `physreaction demos merge OUT` joins them once all have finished"""
    job: DemoJobConfig = field(default_factory=DemoJobConfig)
    sampling: SamplingTrackerConfig = field(default_factory=SamplingTrackerConfig)

    def check(self) -> None:
        checks.at_least("--samples", self.samples, 1)
        checks.at_least("--num-worlds", self.num_worlds, 1)
        if self.action_noise < 0:
            raise ValueError(f"--action-noise must be non-negative, got {self.action_noise:g}")
        if self.tracker != "sampling":
            checks.existing_file("--tracker", Path(self.tracker))
        elif self.staggered_starts:
            raise ValueError("--staggered-starts is for an RL tracker checkpoint (--tracker tracker.pt); the sampling tracker starts every attempt at frame 0")
        checks.usable_device("--device", self.device)
        checks.at_least("--threads", self.threads, 1)
        checks.at_least("--clips-at-once", self.clips_at_once, 1)
        self.job.check()
        rank, world_size = self.partition()
        if world_size < 1 or not 0 <= rank < world_size:
            raise ValueError(f"--rank {rank} must be in [0, --world-size {world_size})")
        if not self.motions and not self.builtin:
            raise ValueError("nothing to track: give --motions or --builtin")

    def partition(self) -> tuple[int, int]:
        import os

        rank = self.rank if self.rank is not None else int(os.environ.get("RANK", "0"))
        world_size = self.world_size if self.world_size is not None else int(os.environ.get("WORLD_SIZE", "1"))
        return rank, world_size


def run_demos_generate(args: DemosGenerateArgs) -> int:
    import dataclasses

    from tqdm import tqdm

    from tasks.tracking.clips import load_clips
    from tasks.tracking.demos import generate_demos

    clips = load_clips(args.motions, args.builtin)
    sampling = dataclasses.replace(args.sampling, samples=args.samples, elites=min(args.sampling.elites, args.samples))
    sampling.validate()
    kept = {"attempts": 0, "items": 0, "steps": 0}
    attempts_per_clip: dict[str, int] = {}
    with tqdm(total=len(clips) * args.job.attempts, desc="attempts", unit="attempt") as bar:

        def progress(key: str, items: int, steps: int) -> None:
            kept["attempts"] += 1
            kept["items"] += items
            kept["steps"] += steps
            clip = key.rpartition("#")[0]
            attempts_per_clip[clip] = attempts_per_clip.get(clip, 0) + 1
            clips_done = sum(count == args.job.attempts for count in attempts_per_clip.values())
            elapsed = bar.format_dict["elapsed"]
            bar.set_postfix(clips=f"{clips_done}/{len(clips)}", kept=f"{kept['items']}/{kept['attempts']}",
                            pair_steps_per_s=f"{kept['steps'] / max(elapsed, 1e-9):.0f}", last=key, refresh=False)  # fmt: skip
            bar.update(1)  # draws the bar with the new counts

        rank, world_size = args.partition()
        if args.tracker == "sampling":
            writer = generate_demos(clips, args.out, args.job, sampling, threads=args.threads, progress=progress, rank=rank, world_size=world_size,
                                    device=args.device, clips_at_once=args.clips_at_once or default_clips_at_once(args.device, args.samples))  # fmt: skip
        else:
            from tasks.tracking.rl_demos import generate_demos_rl

            writer = generate_demos_rl(clips, args.out, args.job, Path(args.tracker), args.device, args.num_worlds, args.action_noise,
                                       progress=progress, rank=rank, world_size=world_size, staggered_starts=args.staggered_starts)  # fmt: skip
    if writer.dropped:
        print(f"rewrote damaged shards: {', '.join(writer.dropped)}")
    if world_size > 1:
        print(f"rank {rank} of {world_size} done: {writer.out}; once every rank is, `physreaction demos merge {args.out}`")
    return run_demos_info(DemosInfoArgs(writer.out))


@dataclass
class DemosMergeArgs:
    """Join the rank datasets OUT/rank_*/ of a job split over several processes into one dataset
    in OUT (its manifest points into the rank folders; nothing is copied)."""

    folder: Annotated[Path, tyro.conf.Positional]


def run_demos_merge(args: DemosMergeArgs) -> int:
    from reaction.demos.dataset import merge_ranks

    manifest = merge_ranks(args.folder)
    print(f"merged {manifest['config']['merged_ranks']} ranks: {len(manifest['shards'])} shards, {len(manifest['clips'])} clips")
    return run_demos_info(DemosInfoArgs(args.folder))


@dataclass
class DemosInfoArgs:
    """Items, steps, hours and partner-contact share per clip of a demonstration dataset; verifies every shard's checksum."""

    folder: Annotated[Path, tyro.conf.Positional]
    """the dataset folder (holding manifest.json)"""


PARTNER_TOUCH_N = 1.0
"""a step counts as a touch between the partners when some body feels more than this from the other"""


def run_demos_info(args: DemosInfoArgs) -> int:
    dataset = DemoDataset(args.folder)
    fps = float(dataset.manifest["config"].get("fps", 30.0))
    per_clip: dict[str, dict] = {}
    problems = dataset.verify()
    with_forces = dataset.has_contact_forces and not problems  # damaged shards are reported, not read
    for shard in dataset.shards:
        for item in shard["items"]:
            entry = per_clip.setdefault(item["clip"], {"items": 0, "steps": 0, "attempts": set(), "error_sum": 0.0, "touch_steps": 0})
            entry["items"] += 1
            entry["steps"] += item["steps"]
            entry["attempts"].add(item["attempt"])
            entry["error_sum"] += item["quality"].get("mean_distance_m", 0.0) * item["steps"]
        if with_forces:
            partner = dataset.shard_arrays(shard)["partner_force_w"]
            for item in shard["items"]:
                forces = partner[item["offset"] : item["offset"] + item["steps"]].astype(np.float32)
                per_clip[item["clip"]]["touch_steps"] += int((np.linalg.norm(forces, axis=-1).max(axis=(1, 2)) > PARTNER_TOUCH_N).sum())
    attempts = dataset.manifest["config"].get("job", {}).get("attempts")
    summary = {
        "folder": str(args.folder),
        "tracker": dataset.manifest["tracker"],
        "shards": len(dataset.shards),
        "steps": dataset.steps,
        "hours": dataset.steps / fps / 3600.0,
        "clips": {clip: {"items": e["items"], "attempts_kept": len(e["attempts"]), "seconds": e["steps"] / fps,
                         "mean_body_distance_mm": 1000.0 * e["error_sum"] / max(e["steps"], 1),
                         "partner_contact_share": e["touch_steps"] / max(e["steps"], 1) if with_forces else None}
                  for clip, e in sorted(per_clip.items())},  # fmt: skip
        "contact_forces": dataset.has_contact_forces,
        "attempts_per_clip": attempts,
        "kept_fraction": None if not attempts else sum(len(e["attempts"]) for e in per_clip.values()) / (attempts * len(dataset.manifest["clips"])),
        "clips_without_demos": sorted(set(dataset.manifest["clips"]) - set(per_clip)),
    }
    print(json.dumps(summary, indent=2))
    if problems:
        raise DemoDataError(f"{args.folder}: {len(problems)} damaged shards ({'; '.join(problems)}); rerun the generating command to rewrite them")
    return 0
