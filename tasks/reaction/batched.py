"""Many clips reacted to at once: one clip per world of a PairedSimulation (GPU, or the Warp CPU
device), through envs.reaction_env.ReactionEnv. A clip shorter than the longest holds its last
actor frame; its rollout is cut at its own length."""

from __future__ import annotations

import time

import numpy as np
import torch

from envs.reaction_env import ReactionEnv
from reaction.learning.models import ReactorPolicy
from reaction.motion.clip import InteractionClip
from reaction.sim.paired import PairedSimulation, SimConfig


def clip_states(clips: list[InteractionClip], person: int, frames: np.ndarray, device) -> dict[str, torch.Tensor]:
    """Kinematic states (W, ...) of ``person`` of every clip at per-clip frames (W,)."""

    def gather(name, body=None):
        rows = [getattr(c, name)[person, min(f, c.num_frames - 1)] for c, f in zip(clips, frames)]
        rows = [r[body] if body is not None else r for r in rows]
        return torch.as_tensor(np.stack(rows), dtype=torch.float32, device=device)

    return {"root_pos_w": gather("root_pos_w"), "root_quat_w": gather("root_quat_w"), "joint_angles": gather("joint_angles"),
            "root_lin_vel_w": gather("body_lin_vel_w", 0), "root_ang_vel_w": gather("body_ang_vel_w", 0),
            "joint_velocities": gather("joint_velocities")}  # fmt: skip


def react_clips_batched(policy: ReactorPolicy, clips: list[InteractionClip], device: str = "cuda", actor_index: int = 0,
                        steps: int | None = None, sim: PairedSimulation | None = None) -> tuple[list[InteractionClip], dict]:  # fmt: skip
    """Rollouts (both humans, canonical clips) of the reactor reacting to every clip's actor, and
    timing numbers. ``sim`` (with len(clips) worlds) is built when not given."""
    sim = sim or PairedSimulation(SimConfig(num_worlds=len(clips), device=device, check_inputs=False))
    if sim.num_worlds != len(clips):
        raise ValueError(f"{len(clips)} clips for {sim.num_worlds} worlds")
    env = ReactionEnv(sim, policy, actor_index)
    reactor_index = 1 - actor_index
    lengths = np.array([c.num_frames for c in clips])
    steps = int(lengths.max()) - 1 if steps is None else steps
    all_worlds = torch.ones(len(clips), dtype=torch.bool, device=sim.torch_device)
    zero = np.zeros(len(clips), dtype=np.int64)
    env.reset(
        all_worlds,
        clip_states(clips, actor_index, zero, sim.torch_device),
        clip_states(clips, reactor_index, zero, sim.torch_device),
    )
    # The actor's states of all frames on the device first: the step loop reads no host data.
    frames = [clip_states(clips, actor_index, np.full(len(clips), t), sim.torch_device) for t in range(1, steps + 1)]
    root_q = [sim.joint_q.clone()]
    if sim.torch_device.type == "cuda":
        torch.cuda.synchronize(sim.torch_device)
    start = time.perf_counter()
    for t in range(steps):
        env.step(frames[t])
        root_q.append(sim.joint_q.clone())
    if sim.torch_device.type == "cuda":
        torch.cuda.synchronize(sim.torch_device)
    wall = time.perf_counter() - start
    q = torch.stack(root_q).cpu().numpy()  # (T, W, 2, 76)
    rollouts = []
    for w, clip in enumerate(clips):
        length = min(clip.num_frames, steps + 1)
        per = np.moveaxis(q[:length, w], 0, 1)  # (2, T, 76)
        rollouts.append(InteractionClip.from_joint_angles(per[..., 0:3], per[..., 3:7], per[..., 7:], fps=clip.fps, name=f"{clip.name}_reaction",
                                                         metadata={"source_format": "rollout", "reference": clip.name, "actor_index": actor_index}))  # fmt: skip
    timing = {"worlds": len(clips), "steps": steps, "pair_steps_per_s": len(clips) * steps / wall, "wall_s": wall,
              "nonfinite_resets": int(env.nonfinite_resets)}  # fmt: skip
    return rollouts, timing
