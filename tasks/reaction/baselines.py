"""The kinematic baseline: a small transformer that predicts the reactor's next pose from the
actor's recent motion and the reactor's own, with no physics (InterGen-style methods' role in the
paper's table). Online like the reactor: frame t + 1 is predicted from frames up to t of both and
the actor's frame t + 1, then fed back.

Per frame, both humans are expressed in the actor's ground frame at the predicted step's time t:
the actor as its 24 body positions, the reactor as its root position, root rotation (6D) and 69
hinge angles. The model predicts the reactor's change from frame t to t + 1.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
from torch import nn

from reaction.humanoid import skeleton as sk
from reaction.io.weights import load_weights, save_weights
from reaction.math import quat_apply_inverse, quat_from_matrix, quat_mul, quat_to_matrix
from reaction.math.rotations import heading_quat, matrix_to_rot6d, quat_apply, quat_conjugate, rot6d_to_matrix
from reaction.motion.clip import InteractionClip

HISTORY = 30
"""frames of both humans the predictor sees (1 s)"""
ACTOR_FEATURES = 3 * sk.NUM_BODIES
REACTOR_FEATURES = 3 + 6 + sk.NUM_DOFS


@dataclass(frozen=True)
class KinematicBaselineConfig:
    steps: int = 2000
    batch_size: int = 256
    learning_rate: float = 5e-4
    width: int = 128
    layers: int = 2
    heads: int = 4
    seed: int = 0
    pose_noise: float = 0.0
    """std of Gaussian noise added once to the training clips' poses (the paper's noisy-data
    analysis, 0.01 and 0.05): body and root positions in m, hinge angles in rad"""


def _frames(clip: InteractionClip, actor: int) -> dict[str, torch.Tensor]:
    reactor = 1 - actor
    return {"actor_body_pos_w": torch.as_tensor(clip.body_pos_w[actor], dtype=torch.float32),
            "actor_root_quat_w": torch.as_tensor(clip.root_quat_w[actor], dtype=torch.float32),
            "reactor_root_pos_w": torch.as_tensor(clip.root_pos_w[reactor], dtype=torch.float32),
            "reactor_root_quat_w": torch.as_tensor(clip.root_quat_w[reactor], dtype=torch.float32),
            "reactor_joint_angles": torch.as_tensor(clip.joint_angles[reactor], dtype=torch.float32)}  # fmt: skip


def _frame_of(actor_pos: torch.Tensor, actor_quat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The actor's ground frame (origin (..., 3) with z = 0, heading quaternion (..., 4))."""
    origin = actor_pos[..., 0, :].clone()
    origin[..., 2] = 0.0
    return origin, heading_quat(actor_quat)


def _reactor_features(root_pos, root_quat, joint_angles, origin, heading) -> torch.Tensor:
    """(..., 78) the reactor's pose in a ground frame."""
    local_pos = quat_apply_inverse(heading, root_pos - origin)
    local_rot = matrix_to_rot6d(quat_to_matrix(quat_mul(quat_conjugate(heading), root_quat)))
    return torch.cat([local_pos, local_rot, joint_angles], dim=-1)


def window_inputs(frames: dict[str, torch.Tensor], t: torch.Tensor) -> torch.Tensor:
    """Tokens (B, HISTORY + 1, 72 + 78) for predicting frame t + 1 at steps t (B,): frames
    t - HISTORY + 1 .. t of both (the first frame repeated before the clip's start), then the
    actor at t + 1 with an empty reactor part; all in the actor's ground frame at t."""
    offsets = torch.arange(-HISTORY + 1, 1)
    index = (t[:, None] + offsets[None]).clamp_min(0)  # (B, H)
    origin, heading = _frame_of(frames["actor_body_pos_w"][t], frames["actor_root_quat_w"][t])
    heading_h = heading[:, None].expand(-1, HISTORY, -1)
    actor = quat_apply_inverse(
        heading_h[:, :, None].expand(-1, -1, sk.NUM_BODIES, -1), frames["actor_body_pos_w"][index] - origin[:, None, None]
    )
    reactor = _reactor_features(frames["reactor_root_pos_w"][index], frames["reactor_root_quat_w"][index], frames["reactor_joint_angles"][index],
                                origin[:, None], heading_h)  # fmt: skip
    history = torch.cat([actor.flatten(-2), reactor], dim=-1)
    actor_next = quat_apply_inverse(
        heading[:, None].expand(-1, sk.NUM_BODIES, -1), frames["actor_body_pos_w"][t + 1] - origin[:, None]
    )
    last = torch.cat([actor_next.flatten(-2), torch.zeros(t.shape[0], REACTOR_FEATURES)], dim=-1)
    return torch.cat([history, last[:, None]], dim=1)


def targets(frames: dict[str, torch.Tensor], t: torch.Tensor) -> torch.Tensor:
    """(B, 78) the reactor's change from t to t + 1 in the actor's ground frame at t."""
    origin, heading = _frame_of(frames["actor_body_pos_w"][t], frames["actor_root_quat_w"][t])
    now = _reactor_features(
        frames["reactor_root_pos_w"][t], frames["reactor_root_quat_w"][t], frames["reactor_joint_angles"][t], origin, heading
    )
    after = _reactor_features(
        frames["reactor_root_pos_w"][t + 1],
        frames["reactor_root_quat_w"][t + 1],
        frames["reactor_joint_angles"][t + 1],
        origin,
        heading,
    )
    return after - now


class KinematicPredictor(nn.Module):
    """Transformer encoder over the tokens of ``window_inputs`` -> the reactor's change (B, 78)."""

    def __init__(self, config: KinematicBaselineConfig = KinematicBaselineConfig()):
        super().__init__()
        self.config = config
        features = ACTOR_FEATURES + REACTOR_FEATURES
        self.register_buffer("input_mean", torch.zeros(features))
        self.register_buffer("input_std", torch.ones(features))
        self.register_buffer("output_mean", torch.zeros(REACTOR_FEATURES))
        self.register_buffer("output_std", torch.ones(REACTOR_FEATURES))
        self.embed = nn.Linear(features, config.width)
        self.position = nn.Parameter(torch.zeros(HISTORY + 1, config.width))
        layer = nn.TransformerEncoderLayer(config.width, config.heads, 4 * config.width, dropout=0.0, batch_first=True)
        self.encoder = nn.TransformerEncoder(layer, config.layers)
        self.head = nn.Linear(config.width, REACTOR_FEATURES)

    def normalized(self, tokens: torch.Tensor) -> torch.Tensor:
        hidden = self.encoder(self.embed((tokens - self.input_mean) / self.input_std) + self.position)
        return self.head(hidden[:, -1])

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        return self.normalized(tokens) * self.output_std + self.output_mean


def train_kinematic_baseline(
    clips: list[InteractionClip], config: KinematicBaselineConfig = KinematicBaselineConfig()
) -> tuple[KinematicPredictor, float]:
    """Fit on both role assignments of the clips (teacher forcing); returns the model, last loss."""
    torch.manual_seed(config.seed)
    sequences = [_frames(clip, actor) for clip in clips for actor in (0, 1) if clip.num_frames > 2]
    if not sequences:
        raise ValueError("the kinematic baseline needs clips of at least 3 frames")
    if config.pose_noise < 0:
        raise ValueError(f"the pose noise must be non-negative, got {config.pose_noise}")
    if config.pose_noise > 0:  # a noisy copy of the dataset, drawn once (not fresh every batch)
        noise = torch.Generator().manual_seed(config.seed + 1)
        for sequence in sequences:
            for key in ("actor_body_pos_w", "reactor_root_pos_w", "reactor_joint_angles"):
                sequence[key] = sequence[key] + config.pose_noise * torch.randn(sequence[key].shape, generator=noise)
    lengths = torch.tensor([s["actor_body_pos_w"].shape[0] for s in sequences])
    model = KinematicPredictor(config)
    with torch.no_grad():  # normalisation from a sample of every sequence
        tokens = torch.cat([window_inputs(s, torch.arange(0, int(n) - 1, 5)) for s, n in zip(sequences, lengths)])
        changes = torch.cat([targets(s, torch.arange(0, int(n) - 1, 5)) for s, n in zip(sequences, lengths)])
        model.input_mean.copy_(tokens.flatten(0, 1).mean(0))
        model.input_std.copy_(tokens.flatten(0, 1).std(0).clamp_min(1e-3))
        model.output_mean.copy_(changes.mean(0))
        model.output_std.copy_(changes.std(0).clamp_min(1e-4))
    optimizer = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    generator = torch.Generator().manual_seed(config.seed)
    weights = (lengths - 1).float()
    loss = torch.zeros(())
    for _ in range(config.steps):
        picks = torch.multinomial(weights, config.batch_size, replacement=True, generator=generator)
        batch_tokens, batch_targets = [], []
        for sequence in picks.unique().tolist():  # over the few sequences in the batch
            count = int((picks == sequence).sum())
            t = (torch.rand(count, generator=generator) * (lengths[sequence] - 1)).long()
            batch_tokens.append(window_inputs(sequences[sequence], t))
            batch_targets.append(targets(sequences[sequence], t))
        prediction = model.normalized(torch.cat(batch_tokens))
        loss = (prediction - (torch.cat(batch_targets) - model.output_mean) / model.output_std).pow(2).mean()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    return model.eval(), float(loss.detach())


@torch.no_grad()
def predict_reaction(model: KinematicPredictor, clip: InteractionClip, actor_index: int = 0) -> InteractionClip:
    """The clip with its reactor replaced by the model's online prediction from the first frame."""
    frames = _frames(clip, actor_index)
    for t in range(clip.num_frames - 1):  # autoregressive over time
        step = torch.tensor([t])
        change = model(window_inputs(frames, step))[0]
        origin, heading = _frame_of(frames["actor_body_pos_w"][t], frames["actor_root_quat_w"][t])
        now = _reactor_features(
            frames["reactor_root_pos_w"][t], frames["reactor_root_quat_w"][t], frames["reactor_joint_angles"][t], origin, heading
        )
        after = now + change
        frames["reactor_root_pos_w"][t + 1] = quat_apply(heading, after[:3]) + origin
        frames["reactor_root_quat_w"][t + 1] = quat_mul(heading, quat_from_matrix(rot6d_to_matrix(after[3:9])))
        frames["reactor_joint_angles"][t + 1] = after[9:]
    reactor = 1 - actor_index
    root_pos, root_quat, angles = clip.root_pos_w.copy(), clip.root_quat_w.copy(), clip.joint_angles.copy()
    root_pos[reactor], root_quat[reactor] = frames["reactor_root_pos_w"].numpy(), frames["reactor_root_quat_w"].numpy()
    angles[reactor] = frames["reactor_joint_angles"].numpy()
    return InteractionClip.from_joint_angles(root_pos, root_quat, angles, fps=clip.fps, name=f"{clip.name}_reaction",
                                             metadata={"source_format": "kinematic-baseline", "reference": clip.name, "actor_index": actor_index})  # fmt: skip


BASELINE_FORMAT = "physreaction-kinematic-1"


def save_kinematic_baseline(model: KinematicPredictor, config: KinematicBaselineConfig, path, trained_on: list[str]) -> None:
    save_weights(
        path,
        {
            "format": BASELINE_FORMAT,
            "config": dataclasses.asdict(config),
            "trained_on": trained_on,
            "state_dict": model.state_dict(),
        },
    )


def load_kinematic_baseline(path) -> KinematicPredictor:
    payload = load_weights(path, BASELINE_FORMAT, "kinematic baseline")
    model = KinematicPredictor(KinematicBaselineConfig(**payload["config"]))
    model.load_state_dict(payload["state_dict"])
    return model.eval()
