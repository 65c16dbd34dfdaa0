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


def tracking_metrics(body_pos_w: torch.Tensor, ref_body_pos_w: torch.Tensor, valid: torch.Tensor, fps: float = 30.0) -> dict[str, torch.Tensor]:
    """success (bool), tracked_s, g_mpjpe_mm, mpjpe_mm, accel_error_mm, velocity_error_mm per sequence.

    tracked_s: seconds from the first frame until the success criterion first fails (the whole
    valid length where it never does). Not a PHC number, but one that grows while a tracker is
    still too weak for any clip to succeed, which success rate and G-MPJPE of fallen humanoids
    do not show."""
    error = (body_pos_w - ref_body_pos_w).norm(dim=-1)  # (T, N, 24)
    mean_distance = error[..., SUCCESS_BODIES].mean(-1)
    failing = (mean_distance > FAILURE_DISTANCE_M) & valid
    failed = failing.any(0)
    first_failing_frame = torch.where(failed, failing.float().argmax(0), valid.sum(0))  # argmax: the first True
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
        "tracked_s": first_failing_frame.float() / fps,
        "g_mpjpe_mm": 1000.0 * _masked_mean(error.mean(-1), valid),
        "mpjpe_mm": 1000.0 * _masked_mean(mpjpe, valid),
        "accel_error_mm": 1000.0 * _masked_mean((acceleration - ref_acceleration).norm(dim=-1).mean(-1), accel_valid),
        "velocity_error_mm": 1000.0 * _masked_mean((velocity - ref_velocity).norm(dim=-1).mean(-1), velocity_valid),
    }
