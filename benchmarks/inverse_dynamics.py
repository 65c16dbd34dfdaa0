"""The reference PD feed-forward's inverse dynamics over a whole clip library, the set-up every
feed-forward tracker's environment pays once (``reaction.sim.inverse_dynamics.library_joint_torques``).

    python -m benchmarks.inverse_dynamics --device cuda --clips 7800 --json result.json
    python -m benchmarks.inverse_dynamics --device cpu --motions outputs/salsa --json result.json

Clips: the files or folders given (``--motions``, two-person canonical clips), else the demo
benchmark's procedural InterHuman stand-in (``--clips`` clips of 3-10 s, 30 fps). Times the
library's torques (after a warm-up on the first clip, so that kernels are compiled) and writes
frames per second and, on the CPU, the same with one thread beside the default (every core).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, replace
from datetime import date
from pathlib import Path

import torch

from reaction.io.files import atomic_write_text


@dataclass
class InverseDynamicsArgs:
    device: str = "cpu"
    motions: tuple[Path, ...] = ()
    """canonical two-person clips (files or folders); none: the procedural stand-in below"""
    clips: int = 7800
    """procedural clips of 3-10 s where no --motions are given"""
    json: Path | None = None


def run(args: InverseDynamicsArgs) -> dict:
    from benchmarks.demo_scale import synthetic_clips
    from reaction.sim.inverse_dynamics import library_joint_torques
    from reaction.sim.mujoco_rollout import MujocoRollout
    from tasks.tracking.clips import load_clips
    from tasks.tracking.config import TrackingTaskConfig, make_tracking_env_config

    device = torch.device(args.device)
    clips = load_clips(args.motions, builtin=False) if args.motions else synthetic_clips(args.clips, 3.0, 10.0)
    frames = sum(clip.num_frames for clip in clips)
    sim = make_tracking_env_config(TrackingTaskConfig(num_worlds=1, device="cpu")).sim
    engine = MujocoRollout(replace(sim, num_worlds=1, device="cpu", cpu_solver="mujoco"), threads=1)

    def timed(**kwargs) -> float:
        library_joint_torques(engine, clips[:1], device, **kwargs)  # compiles and allocates
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        start = time.perf_counter()
        library_joint_torques(engine, clips, device, **kwargs)
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        return time.perf_counter() - start

    try:
        seconds = timed()
        result = {
            "date": date.today().isoformat(),
            "card": torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu",
            "command": "python -m benchmarks.inverse_dynamics --device " + args.device + (f" --motions {' '.join(map(str, args.motions))}" if args.motions else f" --clips {args.clips}"),
            "clips": len(clips),
            "frames": frames,
            "seconds": seconds,
            "frames_per_s": frames / seconds,
        }
        if device.type == "cpu":
            cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
            one_thread = timed(threads=1)
            result.update({"cores": cores, "one_thread_seconds": one_thread, "one_thread_frames_per_s": frames / one_thread})
    finally:
        engine.close()
    print(json.dumps(result, indent=2))
    if args.json is not None:
        atomic_write_text(args.json, json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    import tyro

    run(tyro.cli(InverseDynamicsArgs))
