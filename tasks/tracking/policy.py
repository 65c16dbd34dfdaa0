"""Tracker checkpoints and running a trained tracker: the checkpoint format, the half-precision
export, rebuilding the actor, and tracking clips to their end (used by eval, the demo and the
benchmarks alike)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import torch

from envs.paired_env import PairedMotionEnv
from envs.rsl_rl_env import PairedTrackingVecEnv
from reaction.io.files import atomic_path
from reaction.motion.clip import InteractionClip
from reaction.motion.library import MotionLibrary
from tasks.tracking.config import PpoConfig, TrackingTaskConfig, make_tracking_env_config, rsl_rl_train_config
from tasks.tracking.evaluation import TrackedRollout, trim_clip

CHECKPOINT_FORMAT = "physreaction-tracker-1"


def torch_device(name: str) -> torch.device:
    """The torch device of a Warp device name ("cpu", "cuda", "cuda:N"), for tensors made before the simulation."""
    return torch.device("cuda", int(name.split(":")[1]) if ":" in name else 0) if name.startswith("cuda") else torch.device("cpu")

def export_tracker(checkpoint: Path, out: Path) -> Path:
    """Half-precision copy of a training checkpoint without the optimizer: what eval, demo and
    users load, and small enough to commit; ``--resume`` continues training from it."""
    saved = torch.load(checkpoint, map_location="cpu", weights_only=True)

    def half(state: dict) -> dict:
        # float16 weights move the actions by less than 2e-2 (tested); the observation statistics
        # stay float32 (near-constant inputs have variances below float16's smallest normal number).
        return {k: (v.half() if v.is_floating_point() and "normalizer" not in k else v) for k, v in state.items()}

    export = {"actor_state_dict": half(saved["actor_state_dict"]), "critic_state_dict": half(saved["critic_state_dict"])}
    if "optimizer_state_dict" in saved:  # the adaptive schedule's rate at the end: where a resume starts
        export["final_learning_rate"] = float(saved["optimizer_state_dict"]["param_groups"][0]["lr"])
    with atomic_path(out) as tmp:
        torch.save({**export, "infos": saved["infos"], "iter": saved["iter"]}, tmp)
    return out

def _ppo_from(values: dict) -> PpoConfig:
    values = dict(values)
    values["hidden_dims"] = tuple(values["hidden_dims"])
    return PpoConfig(**values)

def read_checkpoint(path: Path) -> dict:
    """A tracker checkpoint (training checkpoint or half-precision export), checked to be one of ours."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such checkpoint")
    try:
        saved = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises several kinds for a truncated, foreign or random file
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise ValueError(f"{path}: not a readable tracker checkpoint ({reason[:120]})") from None
    infos = saved.get("infos") if isinstance(saved, dict) else None
    if not infos or infos.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not a PhysReaction tracker checkpoint (format {None if not infos else infos.get('format')!r})")
    return saved


def build_actor(saved: dict, example_obs, device: torch.device, source: Path):
    """The trained actor (deterministic outputs) of a checkpoint read by read_checkpoint."""
    from rsl_rl.models import MLPModel

    train_cfg = rsl_rl_train_config(_ppo_from(saved["infos"]["ppo"]))
    actor_cfg = {k: v for k, v in train_cfg["actor"].items() if k != "class_name"}
    actor = MLPModel(example_obs, train_cfg["obs_groups"], "actor", 69, **actor_cfg).to(device)
    try:
        actor.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in saved["actor_state_dict"].items()})
    except RuntimeError as error:
        raise ValueError(f"{source}: the actor does not fit this observation layout ({str(error).splitlines()[0]})") from None
    return actor.eval()


def learned_action_std(saved: dict, device: torch.device) -> torch.Tensor:
    """(69,) the policy's exploration std in action units, from a checkpoint's actor (rsl-rl keeps
    either the std itself or its log, by ``noise_std_type``)."""
    std_key = next(k for k in saved["actor_state_dict"] if k.startswith("distribution.") and "std" in k)
    std = saved["actor_state_dict"][std_key].float().to(device)
    return std.exp() if "log_std" in std_key else std


def load_policy(checkpoint: Path, example_obs, device: torch.device):
    """The trained actor and the checkpoint's infos (task and PPO configs)."""
    saved = read_checkpoint(checkpoint)
    return build_actor(saved, example_obs, device, checkpoint), saved["infos"]


@dataclass
class LoadedTracker:
    """A checkpoint's policy in the environment it was trained for (see load_tracker)."""

    saved: dict  # the checkpoint as read_checkpoint returns it
    task: TrackingTaskConfig
    env: PairedMotionEnv
    vec_env: PairedTrackingVecEnv
    actor: torch.nn.Module  # deterministic actions from the flattened observations


def load_tracker(checkpoint: Path, clips: list[InteractionClip], num_worlds: int, device_name: str = "cpu", **task_overrides) -> LoadedTracker:
    """The one recipe checkpoint -> task -> environment -> actor: the task as trained, with
    ``num_worlds``, the device and any ``task_overrides`` (e.g. random_start=False)."""
    device = torch_device(device_name)
    saved = read_checkpoint(checkpoint)
    task = TrackingTaskConfig.from_dict(saved["infos"]["task"], num_worlds=num_worlds, device=device_name, **task_overrides)
    env = PairedMotionEnv(make_tracking_env_config(task), MotionLibrary(clips, device=device))
    vec_env = PairedTrackingVecEnv(env)
    actor = build_actor(saved, vec_env.get_observations(), device, checkpoint)
    return LoadedTracker(saved, task, env, vec_env, actor)


def track_clips(checkpoint: Path, clips: list[InteractionClip], device_name: str = "cpu") -> TrackedRollout:
    """Run the tracker on every clip at once, one world per clip; no early termination."""
    from reaction.metrics.tracking import tracking_metrics
    from reaction.sim.recorder import RolloutRecorder

    device = torch_device(device_name)
    # One pair on the CPU runs on MuJoCo's C library, an order of magnitude faster than Warp's CPU kernels.
    cpu_solver = "mujoco" if device.type == "cpu" and len(clips) == 1 else "warp"
    loaded = load_tracker(checkpoint, clips, len(clips), device_name, random_start=False, hard_motion_sampling=False, cpu_solver=cpu_solver)
    env, vec_env, actor = loaded.env, loaded.vec_env, loaded.actor

    frames = torch.as_tensor([c.num_frames for c in clips], device=device)
    steps = int(frames.max()) - 1
    obs = env.start_clips(torch.arange(len(clips), device=device))
    recorder = RolloutRecorder(env.sim, steps + 1)
    ref_pos = torch.zeros(steps + 1, len(clips), 2, 24, 3, device=device)
    recorder.record()
    ref_pos[0] = env.reference(0).body_pos_w
    start = time.perf_counter()
    with torch.inference_mode():
        for t in range(1, steps + 1):
            actions = actor(vec_env.flatten_observations(obs)).view(len(clips), 2, -1)
            obs, *_ = env.step(actions, auto_reset=False)
            recorder.record()
            ref_pos[t] = env.reference(0).body_pos_w
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    elapsed = time.perf_counter() - start
    recorded = recorder.clips("tracked")
    sim_pos = torch.stack([torch.from_numpy(c.body_pos_w) for c in recorded], dim=2).permute(1, 2, 0, 3, 4).to(device)  # (T, W, 2, 24, 3)
    valid = torch.arange(steps + 1, device=device)[:, None] < frames[None, :]
    metrics = tracking_metrics(sim_pos.flatten(1, 2), ref_pos.flatten(1, 2), valid.repeat_interleave(2, dim=1), fps=1.0 / env.dt)
    for clip, rollout in zip(clips, recorded):
        rollout.name = f"{clip.name}_tracked"
        rollout.metadata.update({"reference": clip.name, "checkpoint": str(checkpoint)})
    trimmed = [trim_clip(r, c.num_frames) for r, c in zip(recorded, clips)]
    return TrackedRollout(clips, trimmed, metrics, steps * 2 * len(clips) / elapsed)


def tracker_export_module(checkpoint: Path) -> tuple[torch.nn.Module, int]:
    """The tracker's actor as a plain module obs (batch, features) -> actions (batch, 69), with
    its observation normaliser, for ONNX export; and its observation size. No environment is
    built: the observation size is read from the checkpoint."""
    from tensordict import TensorDict

    saved = read_checkpoint(checkpoint)
    features = int(saved["actor_state_dict"]["mlp.0.weight"].shape[1])
    groups = rsl_rl_train_config(_ppo_from(saved["infos"]["ppo"]))["obs_groups"]["actor"]
    # The MLP reads its groups concatenated: one group of the full size stands for all of them.
    example = TensorDict({name: torch.zeros(1, features if i == 0 else 0) for i, name in enumerate(groups)}, batch_size=[1])
    actor = build_actor(saved, example, torch.device("cpu"), checkpoint)
    return actor.as_onnx(verbose=False), features
