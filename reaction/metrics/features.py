"""Motion features for FVD and diversity: a frozen encoder of 2-second windows of a reaction.

MotionGPT's evaluator is not available offline, so the project trains its own: an autoencoder
over windows of WINDOW_FRAMES frames, each frame the reactor's 24 body positions and the actor's
pelvis, all in the actor's ground frame at the window's first frame (so the reaction is seen
relative to its actor). The encoder's latent mean is the feature. A shipped encoder carries its
version (ENCODER_VERSION plus the hash of its weights), and every number computed with it names
that version.
"""

from __future__ import annotations

import hashlib
import io
from pathlib import Path

import numpy as np
import torch
from torch import nn

from reaction.humanoid import skeleton as sk
from reaction.io.weights import load_weights, save_weights
from reaction.math import quat_apply_inverse
from reaction.math.rotations import heading_quat

WINDOW_FRAMES = 60
"""2 s at 30 fps"""
FRAME_STRIDE = 3
"""the encoder reads every third frame of a window (10 Hz): the motion's shape, at a tenth of the weights"""
FRAME_FEATURES = 3 * sk.NUM_BODIES + 3
WINDOW_FEATURES = (WINDOW_FRAMES // FRAME_STRIDE) * FRAME_FEATURES
ENCODER_VERSION = "motion-ae-1"


def reaction_windows(body_pos_w: np.ndarray, body_quat_w: np.ndarray, actor_index: int = 0, stride: int = 30) -> np.ndarray:
    """(N, WINDOW_FEATURES) windows of a two-person motion (2, T, 24, 3) / (2, T, 24, 4): the
    reactor's bodies and the actor's pelvis at every FRAME_STRIDE-th frame, in the actor's ground
    frame at each window's start."""
    actor, reactor = actor_index, 1 - actor_index
    frames = body_pos_w.shape[1]
    windows = []
    for start in range(0, frames - WINDOW_FRAMES + 1, stride):  # over time
        span = slice(start, start + WINDOW_FRAMES, FRAME_STRIDE)
        origin = torch.as_tensor(body_pos_w[actor, start, 0], dtype=torch.float64)
        origin[2] = 0.0
        heading = heading_quat(torch.as_tensor(body_quat_w[actor, start, 0], dtype=torch.float64))
        points = torch.as_tensor(
            np.concatenate([body_pos_w[reactor, span], body_pos_w[actor, span, :1]], axis=1), dtype=torch.float64
        )
        local = quat_apply_inverse(heading.expand(*points.shape[:-1], 4), points - origin)
        windows.append(local.reshape(-1).numpy())
    return np.stack(windows).astype(np.float32) if windows else np.zeros((0, WINDOW_FEATURES), np.float32)


class MotionEncoder(nn.Module):
    """Autoencoder of reaction windows: (N, WINDOW_FEATURES) -> features (N, latent)."""

    def __init__(self, latent: int = 64, hidden: int = 256):
        super().__init__()
        size = WINDOW_FEATURES
        self.register_buffer("mean", torch.zeros(size))
        self.register_buffer("std", torch.ones(size))
        self.encoder = nn.Sequential(
            nn.Linear(size, hidden), nn.SiLU(), nn.Linear(hidden, hidden), nn.SiLU(), nn.Linear(hidden, latent)
        )
        self.decoder = nn.Sequential(
            nn.Linear(latent, hidden), nn.SiLU(), nn.Linear(hidden, hidden), nn.SiLU(), nn.Linear(hidden, size)
        )

    def forward(self, windows: torch.Tensor) -> torch.Tensor:
        return self.encoder((windows - self.mean) / self.std)

    def reconstruction_loss(self, windows: torch.Tensor) -> torch.Tensor:
        normalised = (windows - self.mean) / self.std
        return (self.decoder(self.encoder(normalised)) - normalised).pow(2).mean()


def train_motion_encoder(windows: np.ndarray, steps: int = 2000, seed: int = 0, latent: int = 64) -> tuple[MotionEncoder, float]:
    """Fit the encoder on training windows (N, ...); returns it (eval mode) and its last loss."""
    torch.manual_seed(seed)
    data = torch.as_tensor(windows)
    encoder = MotionEncoder(latent)
    encoder.mean.copy_(data.mean(0))
    encoder.std.copy_(data.std(0).clamp_min(1e-3))
    optimizer = torch.optim.Adam(encoder.parameters(), lr=1e-3)
    generator = torch.Generator().manual_seed(seed)
    loss = torch.zeros(())
    for _ in range(steps):
        batch = data[torch.randint(data.shape[0], (min(256, data.shape[0]),), generator=generator)]
        loss = encoder.reconstruction_loss(batch)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    return encoder.eval(), float(loss)


def encoder_version(encoder: MotionEncoder) -> str:
    """ENCODER_VERSION and a hash of the weights: which encoder produced a number."""
    buffer = io.BytesIO()
    torch.save({k: v.cpu() for k, v in sorted(encoder.state_dict().items())}, buffer)
    return f"{ENCODER_VERSION}:{hashlib.sha256(buffer.getvalue()).hexdigest()[:12]}"


def save_motion_encoder(encoder: MotionEncoder, path: str | Path, trained_on: list[str]) -> None:
    latent = encoder.encoder[-1].out_features
    save_weights(path, {"format": ENCODER_VERSION, "latent": latent, "trained_on": trained_on, "state_dict": encoder.state_dict()})


def load_motion_encoder(path: str | Path) -> tuple[MotionEncoder, str]:
    payload = load_weights(path, ENCODER_VERSION, "motion encoder")
    encoder = MotionEncoder(payload["latent"])
    encoder.load_state_dict(payload["state_dict"])
    encoder.eval()
    return encoder, encoder_version(encoder)


@torch.no_grad()
def motion_features(encoder: MotionEncoder, windows: np.ndarray) -> np.ndarray:
    return encoder(torch.as_tensor(windows)).numpy()
