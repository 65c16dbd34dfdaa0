"""`physreaction bench motion`: batched MotionLibrary queries per second."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from reaction.io.files import atomic_write_text
from tools import checks


@dataclass
class BenchMotionArgs:
    """Time batched reference queries (clip ids, times) against the built-in interactions."""

    num_envs: int = 8192
    """queries per batch (one per environment)"""
    device: str = "cpu"
    repeats: int = 50
    out: Path | None = None
    """where to write the result JSON (printed either way)"""

    def check(self) -> None:
        checks.at_least("--num-envs", self.num_envs, 1)
        checks.at_least("--repeats", self.repeats, 1)
        checks.usable_device("--device", self.device)


def run_bench_motion(args: BenchMotionArgs) -> dict:
    from reaction.motion.library import MotionLibrary
    from reaction.motion.procedural import builtin_clips

    device = torch.device(args.device)
    library = MotionLibrary(builtin_clips() * 16, device=device)
    clip_ids = library.sample_clips(args.num_envs)
    times = library.sample_times(clip_ids)
    library.query(clip_ids, times)  # warm-up
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    sync()
    start = time.perf_counter()
    for _ in range(args.repeats):
        times = times + 1.0 / 30.0
        library.query(clip_ids, times)
    sync()
    elapsed = time.perf_counter() - start
    result = {
        "num_envs": args.num_envs,
        "device": str(device),
        "device_name": torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu",
        "clips": library.num_clips,
        "total_frames": library.total_frames,
        "queries_per_s": args.num_envs * args.repeats / elapsed,
        "batch_latency_ms": 1000.0 * elapsed / args.repeats,
    }
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        atomic_write_text(args.out, text + "\n")
    return result
