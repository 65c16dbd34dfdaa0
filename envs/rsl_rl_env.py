"""rsl-rl VecEnv adapter: each humanoid of each world is one rsl-rl environment (num_envs = 2 W)."""

from __future__ import annotations

import dataclasses

import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from envs.paired_env import PairedMotionEnv
from reaction.humanoid import skeleton as sk
from reaction.sim import HUMANOIDS_PER_WORLD


class PairedTrackingVecEnv(VecEnv):
    """Flattens (W, H) to env index w * H + h; dicts appear only at this boundary."""

    def __init__(self, env: PairedMotionEnv):
        self.env = env
        self.num_envs = env.num_worlds * HUMANOIDS_PER_WORLD
        self.num_actions = sk.NUM_DOFS
        self.max_episode_length = env.max_episode_steps
        self.device = env.device
        self.cfg = _plain(dataclasses.asdict(env.config.sim))
        self._obs = self._flatten_obs(env.observations())

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return self.env.episode_steps.repeat_interleave(HUMANOIDS_PER_WORLD)

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.env.episode_steps = value.view(-1, HUMANOIDS_PER_WORLD)[:, 0].clone()

    def _flatten_obs(self, groups: dict[str, torch.Tensor]) -> TensorDict:
        return TensorDict({k: v.reshape(self.num_envs, -1) for k, v in groups.items()}, batch_size=[self.num_envs], device=self.device)

    def get_observations(self) -> TensorDict:
        return self._obs

    def step(self, actions: torch.Tensor):
        obs, reward, world_done, time_out, log = self.env.step(actions.view(self.env.num_worlds, HUMANOIDS_PER_WORLD, -1))
        self._obs = self._flatten_obs(obs)
        dones = world_done.repeat_interleave(HUMANOIDS_PER_WORLD)
        extras = {"time_outs": time_out.reshape(-1), "log": log}
        return self._obs, reward.reshape(-1), dones, extras


def _plain(value):
    """Config dicts for rsl-rl's logger: tuples to lists, everything else as is."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    return value
