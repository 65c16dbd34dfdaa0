"""Where the humanoid's collision geometry reaches: its lowest point above the ground.

Each body's geometry (skeleton.GEOMETRY, scaled as in the MJCF) is summarised by up to 8 points
in the body frame and a radius: a box by its 8 corners (radius 0), a capsule by the two ends of
its segment (repeated) and its radius. The lowest point of a posed body is then
min over points of (R p + x).z - radius, exactly the lowest point of the simulated geom.
"""

from __future__ import annotations

import itertools

import torch

from reaction.humanoid import skeleton as sk
from reaction.humanoid.mjcf import HumanoidConfig
from reaction.math import quat_apply

POINTS_PER_BODY = 8


def collision_points_b(config: HumanoidConfig = HumanoidConfig(), dtype=torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
    """(24, 8, 3) support points in each body's frame (m) and (24,) radii (m)."""
    scale = config.body_scale
    points = torch.zeros(sk.NUM_BODIES, POINTS_PER_BODY, 3, dtype=torch.float64)
    radius = torch.zeros(sk.NUM_BODIES, dtype=torch.float64)
    corner_signs = torch.tensor(list(itertools.product((-1.0, 1.0), repeat=3)), dtype=torch.float64)
    for body, geom in enumerate(sk.GEOMETRY):
        if isinstance(geom, sk.BoxGeom):
            points[body] = (torch.tensor(geom.center) + corner_signs * torch.tensor(geom.half_extents)) * scale
        else:
            segment = torch.as_tensor(sk.BODY_OFFSETS[geom.toward_child]) * scale
            ends = torch.stack([segment * geom.start_fraction, segment * geom.end_fraction])
            points[body] = ends.repeat(POINTS_PER_BODY // 2, 1)
            radius[body] = geom.radius * scale
    return points.to(dtype), radius.to(dtype)


def lowest_body_points_z(body_pos_w: torch.Tensor, body_quat_w: torch.Tensor, points_b: torch.Tensor, radius_b: torch.Tensor) -> torch.Tensor:
    """(..., 24) height (m) of each body's lowest geometry point; negative: below the ground.

    body_pos_w (..., 24, 3), body_quat_w (..., 24, 4) xyzw; points_b (..., 24, 8, 3) and
    radius_b (..., 24) from collision_points_b (broadcast over the leading dimensions)."""
    quat = body_quat_w[..., None, :].expand(*body_quat_w.shape[:-1], POINTS_PER_BODY, 4)
    points_b = points_b.expand(*quat.shape[:-1], 3)
    height = body_pos_w[..., None, 2] + quat_apply(quat, points_b)[..., 2]
    return height.amin(-1) - radius_b


def lowest_point_z(body_pos_w: torch.Tensor, body_quat_w: torch.Tensor, points_b: torch.Tensor, radius_b: torch.Tensor) -> torch.Tensor:
    """(...,) height (m) of the humanoid's lowest geometry point (arguments as lowest_body_points_z)."""
    return lowest_body_points_z(body_pos_w, body_quat_w, points_b, radius_b).amin(-1)
