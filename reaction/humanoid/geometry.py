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


def sole_corners_b(config: HumanoidConfig = HumanoidConfig(), dtype=torch.float32) -> torch.Tensor:
    """(4, 4, 3) the bottom-face corners (m, body frame) of each foot box, skeleton.FEET_BODY_NAMES
    order. The sole is the box's own bottom face, so that a foot on its side (a person lying down)
    has no sole on the ground."""
    points_b, _ = collision_points_b(config, dtype=torch.float64)
    feet = [sk.BODY_NAMES.index(name) for name in sk.FEET_BODY_NAMES]
    return torch.stack([box[box[:, 2] == box[:, 2].min()] for box in points_b[feet]]).to(dtype)


def sole_corners_z(body_pos_w: torch.Tensor, body_quat_w: torch.Tensor, corners_b: torch.Tensor) -> torch.Tensor:
    """(..., 4, 4) heights (m) of the sole corners of the four foot boxes: body_pos_w (..., 24, 3),
    body_quat_w (..., 24, 4), corners_b (..., 4, 4, 3) from sole_corners_b (broadcast over the
    leading dimensions, e.g. one per humanoid)."""
    feet = [sk.BODY_NAMES.index(name) for name in sk.FEET_BODY_NAMES]
    quat = body_quat_w[..., feet, None, :].expand(*body_quat_w.shape[:-2], len(feet), corners_b.shape[-2], 4)
    return body_pos_w[..., feet, None, 2] + quat_apply(quat, corners_b.to(body_pos_w.dtype).expand(*quat.shape[:-1], 3))[..., 2]


def collision_capsules_b(config: HumanoidConfig = HumanoidConfig(), dtype=torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
    """Each body's geometry as one capsule: (24, 2, 3) segment ends in the body frame (m), (24,) radii (m).

    Capsules are exact. A box becomes the capsule inscribed in it along its longest axis (radius:
    its smallest half extent), so overlaps measured with these capsules never exceed the real ones."""
    scale = config.body_scale
    ends = torch.zeros(sk.NUM_BODIES, 2, 3, dtype=torch.float64)
    radius = torch.zeros(sk.NUM_BODIES, dtype=torch.float64)
    for body, geom in enumerate(sk.GEOMETRY):
        if isinstance(geom, sk.BoxGeom):
            half_extents = torch.tensor(geom.half_extents)
            long_axis = int(half_extents.argmax())
            radius[body] = half_extents.min() * scale
            half_segment = torch.zeros(3, dtype=torch.float64)
            half_segment[long_axis] = (half_extents[long_axis] - half_extents.min()) * scale
            center = torch.tensor(geom.center) * scale
            ends[body] = torch.stack([center - half_segment, center + half_segment])
        else:
            segment = torch.as_tensor(sk.BODY_OFFSETS[geom.toward_child]) * scale
            ends[body] = torch.stack([segment * geom.start_fraction, segment * geom.end_fraction])
            radius[body] = geom.radius * scale
    return ends.to(dtype), radius.to(dtype)


def segment_distance(start_a: torch.Tensor, end_a: torch.Tensor, start_b: torch.Tensor, end_b: torch.Tensor) -> torch.Tensor:
    """(...) closest distance between segments a and b, each given by (..., 3) end points (broadcast).

    The closest points are a(s) = start_a + s (end_a - start_a) and b(t) likewise, s, t in [0, 1]:
    minimise over s for the unclamped optimum, clamp, then re-solve t and s on the clamped edge."""
    direction_a, direction_b, offset = end_a - start_a, end_b - start_b, start_a - start_b
    length2_a = (direction_a * direction_a).sum(-1)
    length2_b = (direction_b * direction_b).sum(-1)
    dot_ab = (direction_a * direction_b).sum(-1)
    dot_a_offset = (direction_a * offset).sum(-1)
    dot_b_offset = (direction_b * offset).sum(-1)
    tiny = 1e-12
    denominator = length2_a * length2_b - dot_ab * dot_ab
    # Parallel segments (denominator 0): any s works; take 0.
    s = torch.where(denominator > tiny, ((dot_ab * dot_b_offset - dot_a_offset * length2_b) / denominator.clamp_min(tiny)).clamp(0, 1), torch.zeros_like(denominator))
    t = torch.where(length2_b > tiny, (dot_ab * s + dot_b_offset) / length2_b.clamp_min(tiny), torch.zeros_like(s))
    t_clamped = t.clamp(0, 1)
    s_on_edge = torch.where(length2_a > tiny, ((dot_ab * t_clamped - dot_a_offset) / length2_a.clamp_min(tiny)).clamp(0, 1), torch.zeros_like(s))
    s = torch.where(t == t_clamped, s, s_on_edge)
    closest_a = start_a + s[..., None] * direction_a
    closest_b = start_b + t_clamped[..., None] * direction_b
    return (closest_a - closest_b).norm(dim=-1)


def partner_overlap(body_pos_w: torch.Tensor, body_quat_w: torch.Tensor, ends_b: torch.Tensor, radius_b: torch.Tensor) -> torch.Tensor:
    """(N,) deepest overlap (m) between the two partners' capsules; <= 0 where they do not touch.

    body_pos_w (N, 2, 24, 3), body_quat_w (N, 2, 24, 4) xyzw of both partners; ends_b (2, 24, 2, 3) and
    radius_b (2, 24) from collision_capsules_b of each partner. All 24 x 24 body pairs are compared."""
    quat = body_quat_w[..., None, :].expand(*body_quat_w.shape[:-1], 2, 4)
    ends_w = body_pos_w[..., None, :] + quat_apply(quat, ends_b.expand(*quat.shape[:-1], 3))  # (N, 2, 24, 2, 3)
    first, second = ends_w[:, 0, :, None], ends_w[:, 1, None, :]  # (N, 24, 1, 2, 3), (N, 1, 24, 2, 3)
    distance = segment_distance(first[..., 0, :], first[..., 1, :], second[..., 0, :], second[..., 1, :])  # (N, 24, 24)
    overlap = radius_b[0, :, None] + radius_b[1, None, :] - distance
    return overlap.flatten(1).amax(-1)


def body_mass_properties(config: HumanoidConfig = HumanoidConfig(), dtype=torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
    """(24,) body masses (kg) and (24, 3) centres of mass in each body's frame (m), from the
    geometry (skeleton.GEOMETRY) and skeleton.DENSITY_KG_M3 as the simulator computes them (a box:
    8 hx hy hz; a capsule: its cylinder and two half spheres), scaled as in the MJCF."""
    scale = config.body_scale
    masses = torch.zeros(sk.NUM_BODIES, dtype=torch.float64)
    com_b = torch.zeros(sk.NUM_BODIES, 3, dtype=torch.float64)
    for body, geom in enumerate(sk.GEOMETRY):
        if isinstance(geom, sk.BoxGeom):
            volume = 8.0 * float(torch.tensor(geom.half_extents).prod())
            com_b[body] = torch.tensor(geom.center)
        else:
            segment = torch.as_tensor(sk.BODY_OFFSETS[geom.toward_child])
            length = float(segment.norm()) * (geom.end_fraction - geom.start_fraction)
            volume = torch.pi * geom.radius**2 * length + 4.0 / 3.0 * torch.pi * geom.radius**3
            com_b[body] = segment * 0.5 * (geom.start_fraction + geom.end_fraction)
        masses[body] = volume * sk.DENSITY_KG_M3[body]
    return (masses * scale**3).to(dtype), (com_b * scale).to(dtype)


def center_of_mass_w(body_pos_w: torch.Tensor, body_quat_w: torch.Tensor, masses: torch.Tensor, com_b: torch.Tensor) -> torch.Tensor:
    """(..., 3) the whole humanoid's centre of mass (m): body_pos_w (..., 24, 3), body_quat_w
    (..., 24, 4) xyzw; masses (24,) and com_b (24, 3) from body_mass_properties, or stacked per
    humanoid ((H, 24), (H, 24, 3)) for poses (..., H, 24, ...) of humanoids of different sizes."""
    body_com_w = body_pos_w + quat_apply(body_quat_w, com_b.expand(*body_quat_w.shape[:-1], 3))
    return (body_com_w * masses[..., None]).sum(-2) / masses.sum(-1)[..., None]
