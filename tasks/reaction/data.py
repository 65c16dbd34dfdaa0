"""The reactor's learning data: demonstrations turned into the features of reaction.learning.states.

Every demo step of every kept item becomes, for both persons h: its canonical state (own frame),
its PD targets, and, taking h as the reactor and the other person as the actor, the policy's input
s_sim (actor now, reactor now, actor next, in the reactor's frame). Both role assignments are used,
as the demos track both partners; with ``ReactorDataConfig.mirror`` every training item also
enters as its left-right mirror image. The split into training and validation is by clip, never by
step, so validation numbers come from motions the models never saw.

The features are computed once and held as tensors on the training device: at the scale of the
CMU salsa pairs and the built-in interactions this is a few MB; an InterHuman-scale dataset (about
10^7 steps) takes 144 + 69 + 432 float32 per person-step, about 50 GB: stream its shards instead.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass

import numpy as np
import torch

from reaction.demos import DemoDataError, DemoDataset
from reaction.humanoid import skeleton as sk
from reaction.humanoid.kinematics import HumanoidKinematics
from reaction.learning.states import STATE_FEATURES, body_states, human_state, mirror_action, mirror_state, policy_input

PERSONS = 2
NUM_ACTIONS = sk.NUM_DOFS


@dataclass(frozen=True)
class ReactorDataConfig:
    validation_clips: tuple[str, ...] = ()
    """clips held out for validation; empty: the last ``validation_fraction`` of the sorted clip names"""
    validation_fraction: float = 0.2
    training_fraction: float = 1.0
    """share of the training clips' items used (the 20%-of-data ablation: 0.2), drawn with the seed"""
    pose_noise_m: float = 0.0
    """std of Gaussian noise on the training states' body positions (m; the noise ablation: 0.01, 0.05)"""
    mirror: bool = False
    """training items also enter as their left-right mirror image (states and PD targets, both
    persons; ``reaction.learning.states.mirror_state`` / ``mirror_action``), validation items
    never. Twice the poses: on the salsa demos the FDM's held-out top-1 rises from 90.0% to 91.8%
    and the reactor's jerk falls by a third, but its FVD rises from 25,200 to 28,100 (README),
    plausibly because a couple dance has a handedness that mirroring breaks. Off by default."""
    seed: int = 0

    def check(self) -> None:
        if not 0.0 < self.validation_fraction < 1.0:
            raise ValueError(f"the validation fraction must be in (0, 1), got {self.validation_fraction}")
        if not 0.0 < self.training_fraction <= 1.0:
            raise ValueError(f"the training fraction must be in (0, 1], got {self.training_fraction}")
        if self.pose_noise_m < 0:
            raise ValueError(f"the pose noise must be non-negative, got {self.pose_noise_m}")


@dataclass
class ReactorSplit:
    """Features of one split, one row per demo step; shapes with N steps and H = 2 persons."""

    clips: list[str]
    state: torch.Tensor  # (N, H, 144) each person in its own frame
    action: torch.Tensor  # (N, H, 69) PD targets applied at the step, rad
    sim_input: torch.Tensor  # (N, H, 432) person h as the reactor; zeros where no next step exists
    steps_left: torch.Tensor  # (N,) steps after this one within its item
    clip_index: torch.Tensor  # (N,) into clips
    item_index: torch.Tensor  # (N,) the item of the dataset the step belongs to
    mirrored: torch.Tensor  # (N,) bool: the step is of the item's left-right mirror image

    @property
    def steps(self) -> int:
        return int(self.state.shape[0])

    def sample(
        self, batch: int, horizon: int, generator: torch.Generator, allowed: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(steps, persons) of up to ``batch`` distinct random (start, reactor) pairs that have
        ``horizon`` steps ahead in their item, starting only where ``allowed`` (N,) holds if given.
        Distinct, because the contrastive losses take the other samples as negatives: a duplicate
        would be its own negative. A set smaller than ``batch`` gives a smaller batch."""
        valid = self.steps_left >= horizon
        starts = torch.nonzero(valid if allowed is None else valid & allowed).squeeze(-1)
        if starts.numel() == 0:
            raise DemoDataError(f"no demo item has {horizon + 1} steps here: shorten the horizon or make longer demos")
        pairs = PERSONS * starts.numel()
        if pairs <= 4 * batch:
            picks = torch.randperm(pairs, generator=generator, device=generator.device)[:batch]
        else:  # distinct draws without permuting a large set: draw extra, drop repeats, shuffle
            picks = torch.unique(torch.randint(pairs, (batch + batch // 2,), generator=generator, device=generator.device))
            picks = picks[torch.randperm(picks.numel(), generator=generator, device=generator.device)[:batch]]
        return starts[picks // PERSONS], picks % PERSONS

    @property
    def step_in_item(self) -> torch.Tensor:
        """(N,) index of each step within its item."""
        first = torch.ones_like(self.item_index, dtype=torch.bool)
        first[1:] = (self.item_index[1:] != self.item_index[:-1]) | (self.mirrored[1:] != self.mirrored[:-1])
        item_start = torch.cummax(torch.where(first, torch.arange(self.steps, device=first.device), 0), dim=0).values
        return torch.arange(self.steps, device=first.device) - item_start


@dataclass
class ReactorData:
    train: ReactorSplit
    validation: ReactorSplit
    data_hash: str
    """the demos (their shard checksums) and the data config: a checkpoint records it"""


def _item_features(kinematics: HumanoidKinematics, arrays: dict[str, np.ndarray], device: torch.device):
    def tensor(name):
        return torch.as_tensor(np.array(arrays[name]), dtype=torch.float32, device=device)

    root_pos_w, root_quat_w = tensor("root_pos_w"), tensor("root_quat_w")
    body_pos_w, body_vel_w = body_states(kinematics, root_pos_w, root_quat_w, tensor("root_lin_vel_w"), tensor("root_ang_vel_w"),
                                         tensor("joint_angles"), tensor("joint_velocities"))  # fmt: skip
    return root_pos_w, root_quat_w, body_pos_w, body_vel_w, tensor("pd_targets")


def item_split_features(
    kinematics: HumanoidKinematics, arrays: dict[str, np.ndarray], noise: float, generator: torch.Generator | None, device
):
    """(state (T, H, 144), action (T, H, 69), sim_input (T, H, 432)) of one demo item's arrays."""
    root_pos_w, root_quat_w, body_pos_w, body_vel_w, action = _item_features(kinematics, arrays, device)
    if noise > 0:
        body_pos_w = body_pos_w + noise * torch.randn(body_pos_w.shape, generator=generator, device=device)
    state = human_state(body_pos_w, body_vel_w, root_pos_w, root_quat_w)
    steps = state.shape[0]
    sim_input = torch.zeros(steps, PERSONS, 3 * STATE_FEATURES, device=device)
    for reactor in range(PERSONS):  # two roles, not a loop over environments
        actor = 1 - reactor
        sim_input[:-1, reactor] = policy_input(
            body_pos_w[:-1, actor], body_vel_w[:-1, actor], body_pos_w[:-1, reactor], body_vel_w[:-1, reactor],
            body_pos_w[1:, actor], body_vel_w[1:, actor], root_pos_w[:-1, reactor], root_quat_w[:-1, reactor],
        )  # fmt: skip
    return state, action, sim_input


def _split_clips(clips: list[str], config: ReactorDataConfig) -> set[str]:
    if config.validation_clips:
        unknown = sorted(set(config.validation_clips) - set(clips))
        if unknown:
            raise DemoDataError(
                f"validation clips not in the demos: {', '.join(unknown)} (the demos hold {', '.join(sorted(clips))})"
            )
        validation = set(config.validation_clips)
    else:
        count = max(1, round(config.validation_fraction * len(clips)))
        validation = set(sorted(clips)[-count:])
    if len(validation) == len(clips):
        raise DemoDataError(f"every clip with demos ({', '.join(sorted(clips))}) is a validation clip: nothing left to train on")
    return validation


def load_reactor_data(folder, config: ReactorDataConfig = ReactorDataConfig(), device: str | torch.device = "cpu") -> ReactorData:
    """Features of every kept demo item of the dataset in ``folder``, split by clip.

    Raises DemoDataError for a folder that is not a dataset of this version, has damaged shards,
    holds NaN, or has too few clips for a split."""
    config.check()
    device = torch.device(device)
    dataset = DemoDataset(folder)
    problems = dataset.verify()
    if problems:
        raise DemoDataError(
            f"{folder}: damaged demonstration dataset ({'; '.join(problems)}); `physreaction demos generate` rewrites it on resume"
        )
    clips = sorted({item["clip"] for shard in dataset.shards for item in shard["items"]})
    if len(clips) < 2:
        raise DemoDataError(f"{folder}: demos of {len(clips)} clip(s); the split by clip needs at least 2")
    validation = _split_clips(clips, config)
    kinematics = HumanoidKinematics(device=device)
    generator = torch.Generator(device=device).manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    parts: dict[bool, list[tuple]] = {True: [], False: []}
    for index, (item, arrays) in enumerate(dataset.items()):
        for name, array in arrays.items():
            if not np.isfinite(array).all():
                raise DemoDataError(f"{folder}: item {item['clip']}#{item['attempt']} has NaN or infinite values in {name!r}")
        is_validation = item["clip"] in validation
        if not is_validation and config.training_fraction < 1.0 and rng.random() >= config.training_fraction:
            continue
        noise = 0.0 if is_validation else config.pose_noise_m
        with torch.no_grad():
            features = item_split_features(kinematics, arrays, noise, generator, device)
        steps = features[0].shape[0]
        steps_left = torch.arange(steps - 1, -1, -1, device=device)
        parts[is_validation].append((*features, steps_left, clips.index(item["clip"]), index, False))
        if config.mirror and not is_validation:
            state, action, sim_input = features
            mirrored = (mirror_state(state), mirror_action(action), mirror_state(sim_input))
            parts[False].append((*mirrored, steps_left, clips.index(item["clip"]), index, True))
    if not parts[False]:
        raise DemoDataError(f"{folder}: no training items left (training fraction {config.training_fraction})")
    if not parts[True]:
        raise DemoDataError(f"{folder}: the validation clips have no items")

    def split(rows) -> ReactorSplit:
        counts = torch.tensor([row[0].shape[0] for row in rows], device=device)

        def per_step(k):  # a per-item value (clip, item, mirrored) repeated over the item's steps
            return torch.repeat_interleave(torch.tensor([row[k] for row in rows], device=device), counts)

        cat = lambda k: torch.cat([row[k] for row in rows])  # noqa: E731
        return ReactorSplit(clips, cat(0), cat(1), cat(2), cat(3), per_step(4), per_step(5), per_step(6))

    checksums = [shard["sha256"] for shard in dataset.shards]
    data_hash = hashlib.sha256(json.dumps({"shards": checksums, "config": asdict(config)}, sort_keys=True).encode()).hexdigest()[
        :16
    ]
    return ReactorData(split(parts[False]), split(parts[True]), data_hash)
