"""Tracking metrics as PHC reports them, over sequences at 30 fps.

All functions take simulated and reference body positions (T, N, 24, 3) in metres and a
validity mask (T, N) (frames past a clip's end are False), and return per-sequence (N,) values.
"""

from __future__ import annotations

import torch

from reaction.humanoid import skeleton as sk

SUCCESS_BODIES = [b for b, n in enumerate(sk.BODY_NAMES) if n not in ("L_Toe", "R_Toe", *sk.HAND_BODY_NAMES)]
FAILURE_DISTANCE_M = 0.5


def _masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean over time of (T, N) values where mask is true."""
    mask = mask.float()
    return (values * mask).sum(0) / mask.sum(0).clamp_min(1.0)


def tracking_metrics(body_pos_w: torch.Tensor, ref_body_pos_w: torch.Tensor, valid: torch.Tensor) -> dict[str, torch.Tensor]:
    """success (bool), g_mpjpe_mm, mpjpe_mm, accel_error_mm, velocity_error_mm per sequence."""
    error = (body_pos_w - ref_body_pos_w).norm(dim=-1)  # (T, N, 24)
    mean_distance = error[..., SUCCESS_BODIES].mean(-1)
    failed = ((mean_distance > FAILURE_DISTANCE_M) & valid).any(0)
    local = body_pos_w - body_pos_w[..., :1, :]
    ref_local = ref_body_pos_w - ref_body_pos_w[..., :1, :]
    mpjpe = (local - ref_local).norm(dim=-1).mean(-1)
    velocity = body_pos_w[1:] - body_pos_w[:-1]  # per frame
    ref_velocity = ref_body_pos_w[1:] - ref_body_pos_w[:-1]
    acceleration = velocity[1:] - velocity[:-1]
    ref_acceleration = ref_velocity[1:] - ref_velocity[:-1]
    velocity_valid = valid[1:] & valid[:-1]
    accel_valid = velocity_valid[1:] & velocity_valid[:-1]
    return {
        "success": ~failed,
        "g_mpjpe_mm": 1000.0 * _masked_mean(error.mean(-1), valid),
        "mpjpe_mm": 1000.0 * _masked_mean(mpjpe, valid),
        "accel_error_mm": 1000.0 * _masked_mean((acceleration - ref_acceleration).norm(dim=-1).mean(-1), accel_valid),
        "velocity_error_mm": 1000.0 * _masked_mean((velocity - ref_velocity).norm(dim=-1).mean(-1), velocity_valid),
    }
