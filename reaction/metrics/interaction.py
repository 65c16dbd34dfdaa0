"""The paper's physical plausibility metrics and the distribution metrics of its tables.

- GD, ground distance (mm): mean floating height plus mean penetration depth of a human's lowest
  geometry point, over the frames where its bodies are nearly still for ``still_frames`` frames.
- ID, interpenetration depth (mm), and IV, interpenetration volume (cm^3), between the two
  humans, on the simulation's own body geometry as capsules (reaction.humanoid.geometry), counted
  only where the humans are closer than 2 mm.
- FVD, the Frechet distance between Gaussians fitted to motion features, and Div, the mean
  feature distance between random pairs of samples.
"""

from __future__ import annotations

import numpy as np
import torch

from reaction.humanoid.geometry import lowest_point_z, segment_distance
from reaction.math import quat_apply

CONTACT_TOLERANCE_M = 0.002
"""humans closer than this are in contact: ID and IV are measured there (the paper's 2 mm)"""


def still_frames_mask(body_pos_w: np.ndarray, fps: float, speed_m_s: float = 0.1, frames: int = 10) -> np.ndarray:
    """(T,) True at frames inside a run of at least ``frames`` frames in which the mean body speed
    of (T, 24, 3) positions stays under ``speed_m_s``."""
    speed = np.zeros(body_pos_w.shape[0])
    if body_pos_w.shape[0] > 1:
        step = np.linalg.norm(np.diff(body_pos_w, axis=0), axis=-1).mean(-1) * fps
        speed[1:], speed[0] = step, step[0]
    slow = speed < speed_m_s
    mask = np.zeros_like(slow)
    run = 0
    for t, is_slow in enumerate(slow):  # over time
        run = run + 1 if is_slow else 0
        if run >= frames:
            mask[t - frames + 1 : t + 1] = True
    return mask


def ground_distance_mm(body_pos_w: np.ndarray, body_quat_w: np.ndarray, points_b: torch.Tensor, radius_b: torch.Tensor, fps: float,
                       speed_m_s: float = 0.1, frames: int = 10) -> tuple[float, int]:  # fmt: skip
    """GD (mm) of one human over (T, 24, 3) / (T, 24, 4) poses, and the number of still frames it
    averages over (GD is 0 with 0 frames). ``points_b``, ``radius_b``: collision_points_b."""
    mask = still_frames_mask(body_pos_w, fps, speed_m_s, frames)
    if not mask.any():
        return 0.0, 0
    lowest = lowest_point_z(
        torch.as_tensor(body_pos_w[mask], dtype=points_b.dtype),
        torch.as_tensor(body_quat_w[mask], dtype=points_b.dtype),
        points_b,
        radius_b,
    )
    return float(1000.0 * lowest.abs().mean()), int(mask.sum())


def capsules_w(body_pos_w: torch.Tensor, body_quat_w: torch.Tensor, ends_b: torch.Tensor) -> torch.Tensor:
    """Capsule segment ends in the world (..., 24, 2, 3) from body poses (..., 24, 3), (..., 24, 4)
    and the ends in the body frames (24, 2, 3)."""
    quat = body_quat_w[..., None, :].expand(*body_quat_w.shape[:-1], 2, 4)
    return body_pos_w[..., None, :] + quat_apply(quat, ends_b.expand(*quat.shape[:-1], 3))


def _inside(points: torch.Tensor, ends: torch.Tensor, radius: torch.Tensor) -> torch.Tensor:
    """(P,) whether each point (P, 3) is inside any capsule (C, 2, 3) of radii (C,)."""
    start, direction = ends[:, 0], ends[:, 1] - ends[:, 0]
    offset = points[:, None, :] - start[None]  # (P, C, 3)
    length2 = (direction * direction).sum(-1).clamp_min(1e-12)
    s = ((offset * direction[None]).sum(-1) / length2).clamp(0, 1)
    distance = (offset - s[..., None] * direction[None]).norm(dim=-1)
    return (distance < radius[None]).any(-1)


def interpenetration(body_pos_w: np.ndarray, body_quat_w: np.ndarray, ends_b: torch.Tensor, radius_b: torch.Tensor,
                     samples_per_pair: int = 4096, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Per frame, the deepest capsule overlap (m) and the volume (m^3) inside both humans.

    body_pos_w (T, 2, 24, 3), body_quat_w (T, 2, 24, 4); ends_b (2, 24, 2, 3) and radius_b (2, 24)
    from collision_capsules_b of each human. The volume is a quasi-Monte Carlo estimate: Sobol
    points in the bounding box of each overlapping capsule pair's intersection, a point counted by
    the first pair whose box holds it (so overlapping boxes are not counted twice)."""
    dtype = ends_b.dtype
    capsules = capsules_w(
        torch.as_tensor(body_pos_w, dtype=dtype), torch.as_tensor(body_quat_w, dtype=dtype), ends_b
    )  # (T, 2, 24, 2, 3)
    first, second = capsules[:, 0, :, None], capsules[:, 1, None, :]
    distance = segment_distance(first[..., 0, :], first[..., 1, :], second[..., 0, :], second[..., 1, :])  # (T, 24, 24)
    overlap = radius_b[0, :, None] + radius_b[1, None, :] - distance
    in_contact = overlap.flatten(1).amax(-1) > -CONTACT_TOLERANCE_M
    depth = torch.where(in_contact, overlap.flatten(1).amax(-1).clamp_min(0.0), torch.zeros(()))
    volume = torch.zeros(capsules.shape[0], dtype=dtype)
    unit = torch.quasirandom.SobolEngine(3, scramble=True, seed=seed).draw(samples_per_pair).to(dtype)
    for t in torch.nonzero(in_contact & (depth > 0)).flatten().tolist():  # over frames in contact
        pairs = torch.nonzero(overlap[t] > 0)
        low_a = capsules[t, 0, pairs[:, 0]].amin(1) - radius_b[0, pairs[:, 0], None]
        high_a = capsules[t, 0, pairs[:, 0]].amax(1) + radius_b[0, pairs[:, 0], None]
        low_b = capsules[t, 1, pairs[:, 1]].amin(1) - radius_b[1, pairs[:, 1], None]
        high_b = capsules[t, 1, pairs[:, 1]].amax(1) + radius_b[1, pairs[:, 1], None]
        low, high = torch.maximum(low_a, low_b), torch.minimum(high_a, high_b)  # (K, 3) the pairs' box intersections
        for k in range(pairs.shape[0]):  # over overlapping capsule pairs
            points = low[k] + unit * (high[k] - low[k])
            earlier = ((points[:, None] >= low[None, :k]) & (points[:, None] <= high[None, :k])).all(-1).any(-1)
            inside = _inside(points, capsules[t, 0], radius_b[0]) & _inside(points, capsules[t, 1], radius_b[1]) & ~earlier
            volume[t] += inside.to(dtype).mean() * (high[k] - low[k]).prod()
    return depth.numpy(), volume.numpy()


def frechet_distance(features_a: np.ndarray, features_b: np.ndarray) -> float:
    """Frechet distance between Gaussians fitted to (N, F) and (M, F) features (the FVD formula)."""
    from scipy import linalg

    mean_a, mean_b = features_a.mean(0), features_b.mean(0)
    cov_a, cov_b = np.cov(features_a, rowvar=False), np.cov(features_b, rowvar=False)
    root = linalg.sqrtm(cov_a @ cov_b)
    root = root.real if np.iscomplexobj(root) else root
    # A set against itself gives 0 up to the square root's rounding, which may dip below it.
    return max(0.0, float(((mean_a - mean_b) ** 2).sum() + np.trace(cov_a + cov_b - 2.0 * root)))


def diversity(features: np.ndarray, pairs: int = 300, seed: int = 0) -> float:
    """Mean Euclidean distance between ``pairs`` random pairs of distinct samples of (N, F) features."""
    rng = np.random.default_rng(seed)
    first = rng.integers(0, features.shape[0], pairs)
    second = (first + rng.integers(1, features.shape[0], pairs)) % features.shape[0]
    return float(np.linalg.norm(features[first] - features[second], axis=-1).mean())
