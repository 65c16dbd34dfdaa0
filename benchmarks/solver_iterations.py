"""Rollout throughput and solver effort of the tracking task under several solver iteration caps.

    python -m benchmarks.solver_iterations --checkpoint assets/tracker/in_progress/tracker.pt \
        --motions outputs/salsa_clips/60_0{1..7}.npz --num-envs 8192 --device cuda --json OUT.json

One environment (the trained tracker acting, resets on, as in a PPO rollout) is stepped under each
cap in turn; the CUDA graph is re-captured for each. Per cap: humanoid control steps per second
(policy inference included, PPO update excluded), the solver iterations used per world-substep
(mean, and the mean over steps of the batch maximum, which is what a GPU step waits for), the
share of world-substeps that hit the cap, and the per-humanoid failure rate per step (does
the cap change the physics the policy sees?). Every cap starts from the same reset states, with
hard-motion sampling off, so that the failure rates compare.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import warp as wp

from reaction.io.files import atomic_write_text


@dataclass
class SolverIterationsArgs:
    checkpoint: Path = Path("assets/tracker/in_progress/tracker.pt")
    motions: tuple[Path, ...] = ()
    builtin: bool = True
    num_envs: int = 8192
    device: str = "cuda"
    caps: tuple[int, ...] = (50, 20, 10)
    warmup_steps: int = 5
    timed_steps: int = 60
    json: Path | None = None


def run(args: SolverIterationsArgs) -> dict:
    from tasks.tracking.clips import load_clips
    from tasks.tracking.policy import load_tracker, torch_device

    device = torch_device(args.device)
    # Fixed start-time weights: hard-motion sampling would shift them towards where the caps timed
    # earlier failed, so that later caps would face harder starts.
    loaded = load_tracker(args.checkpoint, load_clips(args.motions, args.builtin), args.num_envs // 2, args.device, hard_motion_sampling=False)
    task, env, vec_env, actor = loaded.task, loaded.env, loaded.vec_env, loaded.actor
    solver_niter = wp.to_torch(env.sim.solver.mjw_data.solver_niter)  # (W,) iterations of the last substep

    def rollout(steps: int, record: bool):
        niter_sum = torch.zeros((), device=device)
        niter_batch_max_sum = torch.zeros((), device=device)
        capped = torch.zeros((), device=device)
        failures = torch.zeros((), device=device)
        obs = vec_env.get_observations()
        for _ in range(steps):
            with torch.inference_mode():
                actions = actor(obs)
            obs, _, dones, extras = vec_env.step(actions)
            if record:
                niter = solver_niter.float()
                niter_sum += niter.mean()
                niter_batch_max_sum += niter.max()
                capped += (niter >= env.sim.solver.mjw_model.opt.iterations).float().mean()
                failures += (dones & ~extras["time_outs"]).float().sum()
        return niter_sum, niter_batch_max_sum, capped, failures

    results = []
    for cap in args.caps:
        env.sim.set_solver_iterations(cap)
        env.generator.manual_seed(task.seed)  # every cap starts from the same reset states
        vec_env.reset()
        rollout(args.warmup_steps, record=False)
        wp.synchronize_device(env.sim.device)
        start = time.perf_counter()
        niter_sum, niter_max_sum, capped, failures = rollout(args.timed_steps, record=True)
        wp.synchronize_device(env.sim.device)
        elapsed = time.perf_counter() - start
        row = {
            "iterations_cap": cap,
            "humanoid_steps_per_s": args.num_envs * args.timed_steps / elapsed,
            "solver_iterations_mean": float(niter_sum) / args.timed_steps,
            "solver_iterations_batch_max_mean": float(niter_max_sum) / args.timed_steps,
            "share_of_world_substeps_at_cap": float(capped) / args.timed_steps,
            "failures_per_humanoid_step": float(failures) / (args.num_envs * args.timed_steps),
        }
        print(json.dumps(row))
        results.append(row)
    result = {
        "num_envs": args.num_envs,
        "device": str(device),
        "device_name": torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu",
        "checkpoint": str(args.checkpoint),
        "timed_steps": args.timed_steps,
        "note": "rollout only (policy inference + env step + resets), no PPO update; solver iterations of the last substep per control step",
        "caps": results,
    }
    if args.json is not None:
        atomic_write_text(args.json, json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    import tyro

    run(tyro.cli(SolverIterationsArgs))
