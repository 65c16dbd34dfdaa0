"""Stability of the paired simulation under per-step noise on the PD targets.

    python -m benchmarks.target_noise --backends warp mujoco --json benchmarks/results/cpu_target_noise.json
    python -m benchmarks.target_noise --backends cuda --worlds 1024 --json OUT.json

PPO's exploration and the sampling-based tracker both add noise to the PD targets. For each
backend (MuJoCo-Warp on the Warp CPU device or CUDA, MuJoCo's C library for one world on the CPU),
each noise level sigma (rad, fresh Gaussian noise on all 138 targets at every 30 Hz control step)
and each condition:
- rest: both humanoids from the rest pose, targets = rest angles + noise, reset every ``--seconds``;
- reference: the tracking environment on the built-in interactions (and ``--motions``), targets =
  the reference's next angles + noise (clipped to +-1 rad), episodes ending and restarting as in
  training;
it counts humanoid control steps, worlds whose state turned non-finite, and worlds with a joint
faster than ``--speed-bound`` (rad/s), per million humanoid control steps, and the fastest joint
seen.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from reaction.io.files import atomic_write_text


@dataclass
class TargetNoiseArgs:
    backends: tuple[str, ...] = ("warp", "mujoco")
    """warp (Warp CPU device), mujoco (MuJoCo C, one world), cuda"""
    worlds: int = 4
    """worlds for warp and cuda (mujoco: always 1)"""
    sigmas: tuple[float, ...] = (0.1, 0.2, 0.3, 0.5)
    seconds: float = 10.0
    """simulated seconds per (backend, condition, sigma) and world"""
    speed_bound: float = 50.0
    motions: tuple[Path, ...] = ()
    seed: int = 0
    json: Path | None = None


def _counts(joint_velocities: torch.Tensor, bound: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per world: non-finite, over the speed bound; and the fastest finite joint speed."""
    speed = joint_velocities.abs().flatten(1)
    finite = torch.isfinite(speed).all(-1)
    fastest = torch.where(torch.isfinite(speed), speed, torch.zeros_like(speed)).amax(-1)
    return ~finite, finite & (fastest > bound), fastest


def measure_rest(backend: str, worlds: int, sigma: float, steps: int, episode_steps: int, bound: float, seed: int) -> dict:
    from reaction.sim import PairedSimulation, SimConfig, SolverConfig

    device = "cuda" if backend == "cuda" else "cpu"
    config = SimConfig(num_worlds=worlds, device=device, cpu_solver="mujoco" if backend == "mujoco" else "warp", solver=SolverConfig(iterations=10), check_inputs=False)
    sim = PairedSimulation(config)
    generator = torch.Generator(device=sim.torch_device).manual_seed(seed)
    rest = sim.joint_angles.clone()
    nonfinite = exploding = torch.zeros((), device=sim.torch_device)
    fastest = torch.zeros((), device=sim.torch_device)
    all_worlds = torch.arange(worlds, device=sim.torch_device)
    for step in range(steps):
        if step % episode_steps == 0:
            sim.reset_worlds(all_worlds, **sim.default_reset_state())
        sim.step(rest + sigma * torch.randn(rest.shape, device=sim.torch_device, generator=generator))
        bad, fast, speed = _counts(sim.joint_velocities, bound)
        nonfinite = nonfinite + bad.sum()
        exploding = exploding + fast.sum()
        fastest = torch.maximum(fastest, speed.max())
        if bool(bad.any()):  # only a broken world costs a sync: reset it from rest
            sim.reset_worlds(all_worlds[bad], **{k: v[bad] for k, v in sim.default_reset_state().items()})
    return {"nonfinite_worlds": int(nonfinite), "exploding_worlds": int(exploding), "max_joint_speed_rad_s": float(fastest)}


def measure_reference(backend: str, worlds: int, sigma: float, steps: int, bound: float, seed: int, motions: tuple[Path, ...]) -> dict:
    from envs.paired_env import PairedMotionEnv
    from reaction.motion.library import MotionLibrary
    from tasks.tracking.clips import load_clips
    from tasks.tracking.config import TrackingTaskConfig, make_tracking_env_config

    device = "cuda" if backend == "cuda" else "cpu"
    # Action scale 1: the actions are the target offsets in radians (the environment clips them to +-1).
    task = TrackingTaskConfig(num_worlds=worlds, device=device, cpu_solver="mujoco" if backend == "mujoco" else "warp", action_scale=1.0, hard_motion_sampling=False, seed=seed)
    env = PairedMotionEnv(make_tracking_env_config(task), MotionLibrary(load_clips(motions, True), device=torch.device(device)))
    env.config.max_joint_speed_rad_s = float("inf")  # count explosions here instead of resetting them
    generator = torch.Generator(device=env.device).manual_seed(seed)
    nonfinite_before = int(env.nan_resets)
    exploding = torch.zeros((), device=env.device)
    fastest = torch.zeros((), device=env.device)
    for _ in range(steps):
        noise = sigma * torch.randn(worlds, 2, env.actions.shape[-1], device=env.device, generator=generator)
        env.step(noise)
        _, fast, speed = _counts(env.sim.joint_velocities, bound)
        exploding = exploding + fast.sum()
        fastest = torch.maximum(fastest, speed.max())
    return {"nonfinite_worlds": int(env.nan_resets) - nonfinite_before, "exploding_worlds": int(exploding), "max_joint_speed_rad_s": float(fastest)}


def run(args: TargetNoiseArgs) -> dict:
    rows = []
    for backend in args.backends:
        if backend not in ("warp", "mujoco", "cuda"):
            raise ValueError(f"unknown backend {backend!r}: warp, mujoco or cuda")
        worlds = 1 if backend == "mujoco" else args.worlds
        steps = int(round(args.seconds * 30))
        for condition in ("rest", "reference"):
            for sigma in args.sigmas:
                start = time.perf_counter()
                if condition == "rest":
                    counts = measure_rest(backend, worlds, sigma, steps, 60, args.speed_bound, args.seed)
                else:
                    counts = measure_reference(backend, worlds, sigma, steps, args.speed_bound, args.seed, args.motions)
                humanoid_steps = worlds * 2 * steps
                row = {
                    "backend": backend,
                    "condition": condition,
                    "sigma_rad": sigma,
                    "worlds": worlds,
                    "humanoid_control_steps": humanoid_steps,
                    **counts,
                    "nonfinite_per_million_humanoid_steps": counts["nonfinite_worlds"] * 2e6 / humanoid_steps,
                    "exploding_per_million_humanoid_steps": counts["exploding_worlds"] * 2e6 / humanoid_steps,
                    "wall_s": round(time.perf_counter() - start, 1),
                }
                print(json.dumps(row), flush=True)
                rows.append(row)
    result = {
        "speed_bound_rad_s": args.speed_bound,
        "seconds_per_cell": args.seconds,
        "physics": "120 Hz, 4 substeps per 30 Hz control step, solver iterations 10, anatomical joint limits",
        "device_name": torch.cuda.get_device_name() if "cuda" in args.backends else "cpu",
        "note": "a world counts once per control step it is non-finite or over the speed bound; per million = per world event x 2 humanoids",
        "rows": rows,
    }
    if args.json is not None:
        atomic_write_text(args.json, json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    import tyro

    run(tyro.cli(TargetNoiseArgs))
