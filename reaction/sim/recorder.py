"""Record a running PairedSimulation into canonical clips (one per world)."""

from __future__ import annotations

import torch

from reaction.humanoid import skeleton as sk
from reaction.motion.clip import InteractionClip
from reaction.sim.paired import HUMANOIDS_PER_WORLD, PairedSimulation


class RolloutRecorder:
    """Keeps root poses and hinge angles of every control step in preallocated device buffers.

    ``record()`` is a device-side copy (no host sync); ``clips()`` moves everything to the host
    once and rebuilds body states with the humanoid's FK, which equals the simulator's own.
    """

    def __init__(self, sim: PairedSimulation, max_steps: int):
        W, H = sim.num_worlds, HUMANOIDS_PER_WORLD
        self.sim = sim
        self.max_steps = max_steps
        self.root_pos_w = torch.zeros(max_steps, W, H, 3, device=sim.torch_device)
        self.root_quat_w = torch.zeros(max_steps, W, H, 4, device=sim.torch_device)
        self.joint_angles = torch.zeros(max_steps, W, H, sk.NUM_DOFS, device=sim.torch_device)
        self.steps = 0

    def record(self) -> None:
        if self.steps >= self.max_steps:
            raise RuntimeError(f"recorder is full ({self.max_steps} steps)")
        self.root_pos_w[self.steps] = self.sim.root_pos_w
        self.root_quat_w[self.steps] = self.sim.root_quat_w
        self.joint_angles[self.steps] = self.sim.joint_angles
        self.steps += 1

    def clips(self, name: str = "rollout", metadata: dict | None = None) -> list[InteractionClip]:
        if self.steps < 2:
            raise RuntimeError("record at least 2 steps before making clips")
        n = self.steps
        # (T, W, H, ...) -> per world (H, T, ...)
        root_pos = self.root_pos_w[:n].permute(1, 2, 0, 3).cpu()
        root_quat = self.root_quat_w[:n].permute(1, 2, 0, 3).cpu()
        angles = self.joint_angles[:n].permute(1, 2, 0, 3).cpu()
        # A world whose physics diverged keeps a valid clip: NaN frames become the origin, rest pose.
        broken = ~(torch.isfinite(root_pos).all(-1) & torch.isfinite(root_quat).all(-1) & torch.isfinite(angles).all(-1))
        root_pos = torch.where(broken[..., None], torch.zeros_like(root_pos), root_pos)
        root_quat = torch.where(broken[..., None], torch.tensor([0.0, 0.0, 0.0, 1.0]), root_quat)
        angles = torch.where(broken[..., None], torch.zeros_like(angles), angles)
        config = self.sim.config
        out = []
        for world in range(self.sim.num_worlds):
            meta = {"source_format": "rollout", "roles": ["actor", "reactor"], "world": world, "diverged_frames": int(broken[world].any(0).sum()), **(metadata or {})}
            out.append(
                InteractionClip.from_joint_angles(
                    root_pos[world], root_quat[world], angles[world], fps=config.control_hz, name=f"{name}_w{world}", metadata=meta,
                    humanoid=(config.actor, config.reactor),
                )
            )
        return out
