"""The RL-tracker demonstration job at InterHuman scale on one GPU, end to end including writing.

    python -m benchmarks.demo_scale --device cuda --clips 7800 --attempts 10 --num-worlds 4096 \\
        --tracker assets/tracker/in_progress/tracker.pt --out /tmp/demo_scale --json result.json

The workload stands in for InterHuman (7,800 two-person clips of 3-10 s): each clip is one of the
built-in interactions replayed over a duration drawn uniformly from 3-10 s (slowed down or sped up),
30 fps. By default every attempt is kept whole (``--keep-all``: the failure threshold is lifted), so
that the bytes written are those of a tracker that never fails, the most the job can write; its
humanoids, though, fall as the tracker makes them and lie on the floor to their clip's end.
``--no-keep-all`` runs the job as it is: an attempt ends once a partner leaves the reference, and
its world takes the next one. The JSON holds the job's time, its rate in pair control steps per
second beside the bare paired simulation stepping the same worlds with the tracking task's settings
on the same card, the GB written, the peak GPU memory and where the time went (setup, simulation,
copies to the host, waiting for the writer). Inside the simulation, the solver's own time is timed
on the device, which gives the solver's rate on the job's own workload beside the bare rate on
standing humanoids; ``solver_load`` gives what the solver faced in each (iterations of each control
step's last substep, per world and the batch's most, since in a batch the slowest world sets every
world's iteration count; constraint rows and detected contacts per world) and ``world_occupancy``
the share of the simulated world steps that held an attempt. The JSON is rewritten after every
``num_worlds`` attempts, so a killed run leaves its rate so far.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import time
from dataclasses import dataclass
from datetime import date
from pathlib import Path

import numpy as np
import torch

from reaction.io.files import atomic_write_text


@dataclass
class DemoScaleArgs:
    tracker: Path = Path("assets/tracker/in_progress/tracker.pt")
    out: Path = Path("/tmp/demo_scale")
    """the dataset folder (emptied first)"""
    device: str = "cuda"
    clips: int = 7800
    attempts: int = 10
    num_worlds: int = 4096
    min_s: float = 3.0
    max_s: float = 10.0
    keep_all: bool = True
    """keep every attempt whole (threshold lifted): the write volume of a tracker that never fails"""
    shard_steps: int = 32768
    bare_steps: int = 200
    """steps of the bare-simulation measurement"""
    seed: int = 0
    json: Path | None = None
    profile: Path | None = None
    """also write the Torch profiler's table (CUDA and CPU time per kernel and operation) over 20
    control steps of the job, after ``profile_after_steps``: how the step's time splits between the
    solver's kernels and the tracker's Torch work"""
    profile_after_steps: int = 1500
    """control steps before the profiled ones: mid-job, worlds in motion"""
    check_lead: int | None = None
    """steps before each check at which its view of the failures is copied to the host without
    waiting (``generate_demos_rl``'s ``check_lead``; None: the job's default, 0 reads at the check)"""


def synthetic_clips(count: int, min_s: float, max_s: float, seed: int = 0) -> list:
    """``count`` clips, the built-in interactions time-warped to durations drawn in [min_s, max_s]
    (rounded to 0.1 s, so that only a few hundred distinct clips are built)."""
    from reaction.motion.clip import InteractionClip
    from reaction.motion.procedural import FPS, builtin_clips

    rng = np.random.default_rng(seed)
    bases = builtin_clips()
    durations = np.round(rng.uniform(min_s, max_s, count), 1)
    built: dict[tuple[int, float], InteractionClip] = {}
    clips = []
    for index, duration in enumerate(durations):
        key = (index % len(bases), float(duration))
        if key not in built:
            base = bases[key[0]]
            frames = int(round(duration * FPS)) + 1
            source = np.linspace(0.0, base.num_frames - 1, frames)
            lower = np.floor(source).astype(int).clip(max=base.num_frames - 2)
            blend = (source - lower)[None, :, None]

            def warp(values: np.ndarray) -> np.ndarray:
                return (1 - blend) * values[:, lower] + blend * values[:, lower + 1]

            # Neighbouring frames' quaternions lie in one hemisphere, so normalised lerp suffices.
            built[key] = InteractionClip.from_joint_angles(
                warp(base.root_pos_w), warp(base.root_quat_w), warp(base.joint_angles), fps=FPS,
                name=f"{base.name}_{duration:.1f}s", metadata={"source_format": "procedural", "benchmark": "demo_scale"},
            )  # fmt: skip
        clips.append(dataclasses.replace(built[key], name=f"synthetic_{index:05d}"))
    return clips


def _gpu_memory(device: torch.device) -> dict:
    import warp as wp

    if device.type != "cuda":
        return {}
    free, total = torch.cuda.mem_get_info(device)
    return {"torch_peak_gb": torch.cuda.max_memory_allocated(device) / 1e9, "warp_mempool_peak_gb": wp.get_mempool_used_mem_high(str(device)) / 1e9,
            "device_used_now_gb": (total - free) / 1e9, "device_total_gb": total / 1e9}  # fmt: skip


def _folder_gb(folder: Path) -> float:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file()) / 1e9


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


class SolverLoad:
    """Sums, on the device, of what the solver faced at each control step's last substep, read
    once at the end: no host waits in the step loop. Called with the simulation after a step."""

    def __init__(self):
        self.sums: torch.Tensor | None = None
        self.steps = 0

    def __call__(self, sim) -> None:
        import warp as wp

        data = getattr(sim.solver, "mjw_data", None)
        if data is None:  # MuJoCo's C backend keeps no batched solver data
            return
        iterations = wp.to_torch(data.solver_niter).float()
        row = torch.stack([iterations.mean(), iterations.max(), wp.to_torch(data.nefc).float().mean(),
                           wp.to_torch(data.nacon)[0].float() / sim.num_worlds])  # fmt: skip
        self.sums = row if self.sums is None else self.sums + row
        self.steps += 1

    def summary(self) -> dict:
        if self.sums is None:
            return {}
        means = (self.sums / self.steps).tolist()
        keys = ("solver_iterations_mean", "solver_iterations_batch_max_mean", "constraints_per_world_mean", "contacts_detected_per_world_mean")
        return {"control_steps": self.steps, **dict(zip(keys, means))}


def _bare_rate(args: DemoScaleArgs, clips: list) -> tuple[float, dict]:
    """Pair control steps/s of the tracking task's simulation alone (fixed PD targets), same
    worlds, and its solver load (measured in a second pass, so that the rate has no extra work)."""
    from tasks.tracking.policy import load_tracker

    loaded = load_tracker(args.tracker, clips[:4], args.num_worlds, args.device, random_start=False, hard_motion_sampling=False)
    sim = loaded.env.sim
    targets = sim.pd_target.clone()
    for _ in range(20):  # graph captured, solver warm
        sim.step(targets)
    _sync(sim.torch_device)
    start = time.perf_counter()
    for _ in range(args.bare_steps):
        sim.step(targets)
    _sync(sim.torch_device)
    rate = args.num_worlds * args.bare_steps / (time.perf_counter() - start)
    load = SolverLoad()
    for _ in range(20):
        sim.step(targets)
        load(sim)
    return rate, load.summary()


def _profiler(args: DemoScaleArgs, device: torch.device):
    """A started Torch profiler that records 20 steps after ``args.profile_after_steps`` and writes
    its tables to ``args.profile`` as soon as they are done (a run cut off later keeps them)."""
    from torch.profiler import ProfilerActivity, profile, schedule

    on_gpu = device.type == "cuda"
    sort_keys = ["self_cuda_time_total", "self_cpu_time_total"] if on_gpu else ["self_cpu_time_total"]

    def write(prof) -> None:
        averages = prof.key_averages()
        atomic_write_text(args.profile, "\n\n".join(averages.table(sort_by=key, row_limit=50) for key in sort_keys) + "\n")

    profiler = profile(activities=[ProfilerActivity.CPU, ProfilerActivity.CUDA] if on_gpu else [ProfilerActivity.CPU],
                       schedule=schedule(wait=args.profile_after_steps, warmup=2, active=20, repeat=1), on_trace_ready=write)  # fmt: skip
    profiler.start()
    return profiler


def run(args: DemoScaleArgs) -> dict:
    import shutil

    from tasks.tracking.demos import DemoJobConfig
    from tasks.tracking.rl_demos import generate_demos_rl

    device = torch.device(args.device)
    start = time.perf_counter()
    clips = synthetic_clips(args.clips, args.min_s, args.max_s, args.seed)
    clip_s = time.perf_counter() - start
    pair_steps = args.attempts * sum(c.num_frames - 1 for c in clips)
    config = DemoJobConfig(attempts=args.attempts, seed=args.seed, shard_steps=args.shard_steps, **({"threshold_m": 1e9} if args.keep_all else {}))
    shutil.rmtree(args.out, ignore_errors=True)
    result = {"date": date.today().isoformat(), "card": torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu",
              "command": "python -m benchmarks.demo_scale " + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in dataclasses.asdict(args).items() if k not in ("json", "profile", "profile_after_steps")),
              "clips": args.clips, "attempts": args.attempts, "num_worlds": args.num_worlds, "clip_seconds": [args.min_s, args.max_s],
              "hours_of_clips": sum(c.duration_s for c in clips) / 3600, "pair_steps": pair_steps, "keep_all": args.keep_all,
              "synthetic_clip_build_s": clip_s, "target_s": 600, "finished": False}  # fmt: skip
    # The bare rate first, so that a run cut off by a time limit still has its reference.
    bare_start = time.perf_counter()
    bare_rate, bare_load = _bare_rate(args, clips)
    # Before the job's own clock starts: what a time limit around the whole run must leave room for.
    result.update({"bare_sim_pair_steps_per_s": bare_rate, "bare_measurement_s": time.perf_counter() - bare_start,
                   "target_share_of_bare": 0.75, "solver_load": {"bare": bare_load}})  # fmt: skip
    gc.collect()
    if device.type == "cuda":
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats(device)  # the job's own peak, not the bare measurement's
    attempts_total = args.clips * args.attempts
    done = {"attempts": 0, "items": 0}
    timings: dict[str, float] = {}  # where the job's time went (generate_demos_rl)
    job_start = time.perf_counter()

    def report(final: bool = False) -> None:
        elapsed = time.perf_counter() - job_start
        # The steps the attempts ran: with the threshold on, an attempt that leaves its reference
        # ends there and its world takes the next one.
        steps = timings.get("attempt_pair_steps", 0)
        rate = steps / max(elapsed, 1e-9)
        result.update({"job_s": elapsed, "share_of_bare": rate / result["bare_sim_pair_steps_per_s"], "attempts_done": done["attempts"], "items_kept": done["items"], "pair_steps_done": int(steps),
                       "job_pair_steps_per_s": rate, "gb_written": _folder_gb(args.out) if args.out.exists() else 0.0,
                       "gpu_memory": _gpu_memory(device), "solver_load": {**result["solver_load"], "job": solver_load.summary()}, "time_split_s": {k: v for k, v in timings.items() if k.endswith("_s")}, "finished": final})  # fmt: skip
        simulated, physics_s = timings.get("simulated_pair_steps", 0), timings.get("physics_s", 0.0)
        if physics_s > 0:
            # The bare rate above holds humanoids standing still; the job's own physics time gives
            # the solver's rate on the job's workload (moving, touching, fallen humanoids), and the
            # share of the simulate loop it takes is what the tracker and recording cost on top.
            # Occupancy: the share of the simulated world steps that belonged to an attempt, not to a
            # world idle until the next check or waiting for the job's last attempts to end.
            result.update({"simulated_pair_steps": int(simulated), "physics_pair_steps_per_s_on_job": simulated / physics_s,
                           "physics_share_of_simulate": physics_s / max(timings["simulate_s"], 1e-9),
                           "world_occupancy": steps / max(simulated, 1)})  # fmt: skip
        if args.json is not None:
            atomic_write_text(args.json, json.dumps(result, indent=2) + "\n")

    def progress(key: str, kept_items: int, steps: int) -> None:
        done["attempts"] += 1
        done["items"] += kept_items
        if done["attempts"] % args.num_worlds == 0:
            report()
            print(f"{done['attempts']}/{attempts_total} attempts, {result['job_s']:.0f} s, {result['job_pair_steps_per_s']:.0f} pair steps/s", flush=True)

    profiler = _profiler(args, device) if args.profile is not None else None
    solver_load = SolverLoad()

    def on_step(sim) -> None:
        solver_load(sim)
        if profiler is not None:
            profiler.step()

    generate_demos_rl(clips, args.out, config, args.tracker, device=args.device, num_worlds=args.num_worlds, action_noise=1.0, progress=progress,
                      timings=timings, on_step=on_step, check_lead=args.check_lead)  # fmt: skip
    if profiler is not None:
        profiler.stop()
    report(final=True)
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    import tyro

    run(tyro.cli(DemoScaleArgs))
