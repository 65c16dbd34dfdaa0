"""Training the tracker: rsl-rl PPO on the paired tracking environment, resumable, multi-process.

Under torchrun every rank builds its own Newton model on its own GPU (seed + rank) and rank 0 logs
and saves. Checkpoints carry the task and PPO configs, so evaluation rebuilds exactly the trained
setup and a resume refuses another one (the PPO step size excepted).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch

from envs.rsl_rl_env import read_scalars, steady_steps_per_s
from reaction.io.files import atomic_write_text
from reaction.motion.clip import InteractionClip
from reaction.motion.library import MotionLibrary
from tasks.tracking.clips import load_clips
from tasks.tracking.config import LEGACY_TASK_VALUES, PpoConfig, TrackingTaskConfig, make_tracking_env_config, rsl_rl_train_config
from tasks.tracking.policy import CHECKPOINT_FORMAT, export_tracker, read_checkpoint, torch_device
from tasks.tracking.runner import TrackerRunner

RUNTIME_ONLY_PPO_KEYS = ("save_interval",)
STEP_SIZE_PPO_KEYS = ("learning_rate", "schedule", "desired_kl")
"""How large the PPO updates are, not what is learned: a resumed run may change them (to fine-tune at
another rate); the checkpoint keeps the earlier values in ``infos["ppo_history"]``."""


@dataclass
class TrainingConfig:
    """Train the PHC-style tracker with rsl-rl PPO (both partners of each clip in one world)."""

    motions: tuple[Path, ...] = ()
    """canonical clip files or folders; the built-in interactions are added unless --no-builtin"""
    builtin: bool = True
    mirror: bool = False
    """also train on every clip's left-right mirror image (``InteractionClip.mirrored``): twice the
    motions, the same physics for the near-symmetric humanoid"""
    num_envs: int = 4
    """humanoids (rsl-rl envs); worlds = num_envs / 2"""
    device: str = "cpu"
    max_iterations: int = 2
    max_minutes: float | None = None
    """stop (with a checkpoint) once this much wall time has passed, even before max_iterations"""
    resume: Path | None = None
    """checkpoint to continue from: its task and PPO config must match, except the PPO step size
    (learning rate, schedule, KL target), which a resumed run may change"""
    out: Path = Path("runs/tracker")
    """log folder: scalars.jsonl, TensorBoard events, checkpoints (model_final.pt, tracker.pt), train_summary.json"""
    seed: int = 0
    task: TrackingTaskConfig = field(default_factory=TrackingTaskConfig)
    ppo: PpoConfig = field(default_factory=PpoConfig)


def _rank() -> tuple[int, int]:
    return int(os.getenv("RANK", "0")), int(os.getenv("LOCAL_RANK", "0"))


def _make_runner(args: TrainingConfig, clips: list[InteractionClip], log_dir: str | None, ppo_history: list[dict] | tuple = ()):
    from envs.paired_env import PairedMotionEnv
    from envs.rsl_rl_env import PairedTrackingVecEnv

    if args.num_envs < 2 or args.num_envs % 2:
        raise ValueError(f"--num-envs counts humanoids and must be even (two per world), got {args.num_envs}")
    rank, local_rank = _rank()
    device = args.device
    if int(os.getenv("WORLD_SIZE", "1")) > 1 and device != "cpu":
        device = f"cuda:{local_rank}"  # one rank per GPU; CPU ranks share the CPU
    task = dataclasses.replace(args.task, num_worlds=args.num_envs // 2, device=device, seed=args.seed + rank)
    library = MotionLibrary(clips, device=torch_device(device))
    env = PairedMotionEnv(make_tracking_env_config(task), library)
    vec_env = PairedTrackingVecEnv(env)
    runner = TrackerRunner(vec_env, rsl_rl_train_config(args.ppo), checkpoint_infos(args, ppo_history), log_dir=log_dir, device=str(torch_device(device)))
    return runner, env


def checkpoint_infos(args: TrainingConfig, ppo_history: list[dict] | tuple = ()) -> dict:
    """ppo_history: the step-size settings of earlier runs of this checkpoint, each with the
    iteration up to which it was used (oldest first)."""
    task = dataclasses.asdict(args.task)
    # How the physics is computed and where episodes may start, not what the policy sees or is
    # rewarded for: a run may resume under other values.
    for runtime_only in ("num_worlds", "device", "seed", "cpu_solver", "solver_iterations", "max_start_overlap_m"):
        task.pop(runtime_only)
    return {"format": CHECKPOINT_FORMAT, "task": task, "ppo": dataclasses.asdict(args.ppo), "ppo_history": list(ppo_history)}


def _resumed_ppo_history(resumed: dict, args: TrainingConfig) -> tuple[list[dict], bool]:
    """The resumed checkpoint's history, extended where this run changes the step size; and whether it does."""
    history = list(resumed["infos"].get("ppo_history", []))
    saved = resumed["infos"]["ppo"]
    wanted = dataclasses.asdict(args.ppo)
    changed = any(saved[key] != wanted[key] for key in STEP_SIZE_PPO_KEYS)
    if changed:
        history.append({"until_iteration": int(resumed["iter"]), **{key: saved[key] for key in STEP_SIZE_PPO_KEYS}})
    return history, changed


def _check_compatible(infos: dict, args: TrainingConfig, path: Path) -> None:
    expected = checkpoint_infos(args)
    for key in ("task", "ppo"):
        saved = json.loads(json.dumps({**LEGACY_TASK_VALUES, **infos[key]} if key == "task" else infos[key]))
        wanted = json.loads(json.dumps(expected[key]))
        for may_differ in RUNTIME_ONLY_PPO_KEYS + STEP_SIZE_PPO_KEYS:  # they do not change the experiment
            saved.pop(may_differ, None)
            wanted.pop(may_differ, None)
        if saved != wanted:
            differences = sorted(k for k in set(saved) | set(wanted) if saved.get(k) != wanted.get(k))
            raise ValueError(f"{path}: checkpoint was trained with another {key} config (differs in: {', '.join(differences)})")


def train_tracker(args: TrainingConfig) -> int:
    """Train (or resume) the tracker; rank 0 writes model_final.pt, tracker.pt and train_summary.json into args.out."""
    rank, _ = _rank()
    torch.manual_seed(args.seed + rank)  # ranks explore differently; rsl-rl syncs the weights
    clips = load_clips(args.motions, args.builtin)
    if args.mirror:
        clips += [clip.mirrored() for clip in clips]
    log_dir = str(args.out) if rank == 0 else None
    resumed = read_checkpoint(args.resume) if args.resume is not None else None
    ppo_history, step_size_changed = [], False
    if resumed is not None:
        # A resumed run must be the same experiment: refuse a checkpoint of another config.
        _check_compatible(resumed["infos"], args, args.resume)
        ppo_history, step_size_changed = _resumed_ppo_history(resumed, args)
    if args.device.startswith("cuda"):
        # TF32 matmuls in the PPO update (Ampere and newer): the policy gradient's noise dwarfs their rounding.
        torch.backends.cuda.matmul.allow_tf32 = True
    runner, env = _make_runner(args, clips, log_dir, ppo_history)
    start = time.perf_counter()
    done = warm_up = 0  # iterations of this run: learning, and before it at rate 0
    if resumed is not None:
        # A full training checkpoint restores the optimizer too; the committed export (actor and
        # critic, half precision) continues with fresh Adam moments.
        full = "optimizer_state_dict" in resumed
        parts = None if full else {"actor": True, "critic": True, "iteration": True}
        runner.load(str(args.resume), load_cfg=parts, map_location=str(env.device))
        if step_size_changed:  # rsl-rl takes the rate from the restored optimizer: start from the new one
            _set_learning_rate(runner, args.ppo.learning_rate)
        if not full:
            warm_up = _warm_up_fresh_optimizer(runner, args.ppo.learning_rate if step_size_changed else resumed.get("final_learning_rate"))
        kind = "training checkpoint" if full else f"export, fresh optimizer warmed up over {ADAM_WARMUP_ITERATIONS} iterations at rate 0"
        print(f"resumed from {args.resume} ({kind}) at iteration {runner.current_learning_iteration - warm_up}, learning rate {runner.alg.learning_rate:.3g}")
    first_iteration = runner.current_learning_iteration - warm_up
    # Learn in chunks so that a wall-time budget can end the run cleanly, with a checkpoint.
    chunk = args.max_iterations if args.max_minutes is None else max(1, min(args.max_iterations, 10))
    while done < args.max_iterations:
        step = min(chunk, args.max_iterations - done)
        runner.learn(step)
        runner.current_learning_iteration += 1  # rsl-rl leaves it at the last finished iteration
        done += step
        elapsed = time.perf_counter() - start
        if args.max_minutes is not None:
            per_iteration = elapsed / (done + warm_up)
            if _any_rank(elapsed + per_iteration * chunk > 60.0 * args.max_minutes, env.device):
                break
    elapsed = time.perf_counter() - start
    if rank == 0:
        runner.save(str(args.out / "model_final.pt"))
        export_tracker(args.out / "model_final.pt", args.out / "tracker.pt")
        steps = (done + warm_up) * args.ppo.num_steps_per_env * args.num_envs * int(os.getenv("WORLD_SIZE", "1"))
        summary = {
            "iterations_this_run": done + warm_up,
            "warm_up_iterations": warm_up,
            "iterations_total": runner.current_learning_iteration,
            "env_steps": steps,
            "env_steps_per_s": steps / elapsed,
            # without the first iterations' kernel compilation and graph capture: the benchmark number
            "env_steps_per_s_steady": steady_steps_per_s(read_scalars(args.out), since_iteration=first_iteration),
            "wall_s": elapsed,
            "num_envs_per_rank": args.num_envs,
            "world_size": int(os.getenv("WORLD_SIZE", "1")),
            "device": str(env.device),
            "device_name": torch.cuda.get_device_name(env.device) if env.device.type == "cuda" else "cpu",
            "solver_iterations": args.task.solver_iterations,
            "nan_resets": int(env.nan_resets),
            "exploded_resets": int(env.exploded_resets),
        }
        atomic_write_text(args.out / "train_summary.json", json.dumps(summary, indent=2) + "\n")
        print(json.dumps(summary, indent=2))
    if torch.distributed.is_initialized():
        torch.distributed.barrier()  # the others wait until rank 0 has written the checkpoint
        torch.distributed.destroy_process_group()
    return 0


ADAM_WARMUP_ITERATIONS = 2
"""PPO iterations at learning rate 0 that a resume from an export begins with (20 Adam steps each)."""


def _set_learning_rate(runner: TrackerRunner, rate: float) -> None:
    runner.alg.learning_rate = rate
    for group in runner.alg.optimizer.param_groups:
        group["lr"] = rate


def _warm_up_fresh_optimizer(runner: TrackerRunner, rate: float | None) -> int:
    """Fill fresh Adam moments before any step, then continue at ``rate`` (None: the config's).

    Adam's first steps move every weight by about the learning rate whatever its gradient (the
    update is m / sqrt(v), +-1 for one sample), so a resume that stepped at once, at the config's
    initial rate of 1e-3 besides, undid its checkpoint: early terminations went from 3.0% back to
    6.7% per step and took 150 iterations to recover (the 170-iteration resume of 2026-12-22).
    At rate 0 the iterations only fill the moments (the adaptive schedule keeps 0: it scales the
    rate), and the steps then start at the rate the export ended with. Returns the iterations run."""
    resume_rate = runner.alg.learning_rate if rate is None else rate
    _set_learning_rate(runner, 0.0)
    runner.learn(ADAM_WARMUP_ITERATIONS)
    runner.current_learning_iteration += 1  # rsl-rl leaves it at the last finished iteration
    _set_learning_rate(runner, resume_rate)
    return ADAM_WARMUP_ITERATIONS


def _any_rank(flag: bool, device: torch.device) -> bool:
    """True on every rank if it is true on any: ranks must agree on when to stop, or they deadlock."""
    if not torch.distributed.is_initialized():
        return flag
    value = torch.tensor([float(flag)], device=device)
    torch.distributed.all_reduce(value, op=torch.distributed.ReduceOp.MAX)
    return bool(value.item())
