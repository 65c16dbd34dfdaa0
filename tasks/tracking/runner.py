"""rsl-rl's on-policy runner for the tracker: atomic checkpoints that carry our configs, and the
same multi-process training on CPU ranks (gloo) as on GPU ranks (NCCL)."""

from __future__ import annotations

import os

import torch
from rsl_rl.runners import OnPolicyRunner

from reaction.io.files import atomic_path


class TrackerRunner(OnPolicyRunner):
    """``checkpoint_infos``: what every checkpoint records in ``infos`` (format, task and PPO
    configs), so that evaluation rebuilds the trained setup and a resume can refuse another one."""

    def __init__(self, env, train_cfg: dict, checkpoint_infos: dict, log_dir: str | None = None, device: str = "cpu"):
        self.checkpoint_infos = checkpoint_infos
        super().__init__(env, train_cfg, log_dir=log_dir, device=device)
        self._log_update_kl()

    def _log_update_kl(self) -> None:
        """Log ``Loss/kl``: the mean over an update's mini-batches of the KL divergence (summed over
        the actions) between the rollout's policy and the policy being updated, which rsl-rl's
        adaptive schedule compares with ``desired_kl`` but keeps to itself. Recorded where PPO
        computes it (only under the adaptive schedule), read once per update."""
        actor, update = self.alg.actor, self.alg.update
        kl_divergence = actor.get_kl_divergence
        kl_means: list[torch.Tensor] = []

        def recorded_kl_divergence(*args, **kwargs):
            kl = kl_divergence(*args, **kwargs)
            kl_means.append(kl.detach().mean())
            return kl

        def update_with_kl() -> dict[str, float]:
            kl_means.clear()
            losses = update()
            if kl_means:
                losses["kl"] = float(torch.stack(kl_means).mean())  # the losses are host numbers already
            return losses

        actor.get_kl_divergence = recorded_kl_divergence
        self.alg.update = update_with_kl

    def _configure_multi_gpu(self) -> None:
        # rsl-rl's only hook for the process group, and it supports NCCL on "cuda:<local rank>"
        # alone; CPU ranks (tests, debugging) run the same collectives on gloo.
        world_size = int(os.getenv("WORLD_SIZE", "1"))
        if world_size == 1 or str(self.device) != "cpu":
            super()._configure_multi_gpu()
            return
        self.gpu_world_size, self.is_distributed = world_size, True
        self.gpu_global_rank, self.gpu_local_rank = int(os.getenv("RANK", "0")), int(os.getenv("LOCAL_RANK", "0"))
        self.cfg["multi_gpu"] = {"global_rank": self.gpu_global_rank, "local_rank": self.gpu_local_rank, "world_size": world_size}
        torch.distributed.init_process_group(backend="gloo", rank=self.gpu_global_rank, world_size=world_size)

    def save(self, path: str, infos: dict | None = None) -> None:
        """A training checkpoint (models, optimizer, iteration, our infos), written atomically."""
        saved = self.alg.save()
        saved["iter"] = self.current_learning_iteration
        saved["infos"] = self.checkpoint_infos
        with atomic_path(path) as tmp:
            torch.save(saved, tmp)
