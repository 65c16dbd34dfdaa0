"""rsl-rl VecEnv adapter: each humanoid of each world is one rsl-rl environment (num_envs = 2 W)."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import torch
from rsl_rl.env import VecEnv
from rsl_rl.utils.log_writer import LogWriter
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
        self._obs = self.flatten_observations(env.observations())

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return self.env.episode_steps.repeat_interleave(HUMANOIDS_PER_WORLD)

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.env.episode_steps = value.view(-1, HUMANOIDS_PER_WORLD)[:, 0].clone()

    def flatten_observations(self, groups: dict[str, torch.Tensor]) -> TensorDict:
        return TensorDict({k: v.reshape(self.num_envs, -1) for k, v in groups.items()}, batch_size=[self.num_envs], device=self.device)

    def get_observations(self) -> TensorDict:
        return self._obs

    def reset(self) -> TensorDict:
        """Reference-state initialisation of every world (a new episode everywhere)."""
        self._obs = self.flatten_observations(self.env.reset_all())
        return self._obs

    def step(self, actions: torch.Tensor):
        obs, reward, world_done, time_out, log = self.env.step(actions.view(self.env.num_worlds, HUMANOIDS_PER_WORLD, -1))
        self._obs = self.flatten_observations(obs)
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


class ScalarLogWriter(LogWriter):
    """rsl-rl log writer: every scalar to ``scalars.jsonl`` and, where installed, to TensorBoard.

    The JSON lines make training curves readable without TensorBoard (and on machines without it).
    """

    def __init__(self, log_dir: str, flush_secs: int = 10):
        self.log_dir = log_dir
        os.makedirs(log_dir, exist_ok=True)
        self._file = open(os.path.join(log_dir, "scalars.jsonl"), "a", buffering=1)
        try:
            from torch.utils.tensorboard import SummaryWriter

            self._tensorboard = SummaryWriter(log_dir=log_dir, flush_secs=flush_secs)
        except ImportError:
            self._tensorboard = None

    def add_scalar(self, tag: str, scalar_value: float, global_step: int) -> None:
        value = float(scalar_value)
        self._file.write(json.dumps({"tag": tag, "value": value, "step": int(global_step)}) + "\n")
        if self._tensorboard is not None:
            self._tensorboard.add_scalar(tag, value, global_step)

    def store_config(self, env_cfg, train_cfg) -> None:
        with open(os.path.join(self.log_dir, "train_config.json"), "w") as handle:
            json.dump({"env": env_cfg, "train": train_cfg}, handle, indent=2, default=str)

    def save_model(self, model_path: str, it: int) -> None:
        pass

    def save_file(self, path: str) -> None:
        pass

    def save_video(self, video, it: int) -> None:
        pass

    def stop(self) -> None:
        self._file.close()
        if self._tensorboard is not None:
            self._tensorboard.close()


# ----------------------------------------------------------------------------------------------
# Reading the scalars back (training summaries, `plot training`).
THROUGHPUT_TAG = "Perf/total_fps"
WARMUP_ITERATIONS = 3
"""iterations left out of the steady-state throughput: the first ones compile kernels and capture graphs"""


def read_scalars(path: Path) -> dict[str, list[tuple[int, float]]]:
    """tag -> [(iteration, value)] in file order; a resumed run's later lines win for a repeated step."""
    path = path / "scalars.jsonl" if path.is_dir() else path
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such scalars file (a training run writes scalars.jsonl in its log directory)")
    series: dict[str, dict[int, float]] = {}
    lines = path.read_text().splitlines()
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
            tag, step, value = record["tag"], int(record["step"]), float(record["value"])
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as error:
            if number == len(lines):
                continue  # a job killed mid-write leaves one partial last line
            raise ValueError(f"{path}:{number}: not a scalar record ({error})") from None
        series.setdefault(tag, {})[step] = value
    return {tag: sorted(points.items()) for tag, points in series.items()}


def steady_steps_per_s(series: dict[str, list[tuple[int, float]]], since_iteration: int = 0) -> float | None:
    """Median env steps/s (all ranks) over the iterations after the warm-up of the run that began
    at ``since_iteration`` (a resumed run may append to an earlier run's log); None if there are none."""
    points = [(step, value) for step, value in series.get(THROUGHPUT_TAG, []) if step >= since_iteration]
    fps = sorted(value for step, value in points if step >= points[0][0] + WARMUP_ITERATIONS) if points else []
    return fps[len(fps) // 2] if fps else None
