"""The evaluation's metrics against cases with known answers."""

from __future__ import annotations

import math

import numpy as np
import torch

from reaction.humanoid.geometry import collision_points_b, lowest_point_z
from reaction.humanoid.kinematics import HumanoidKinematics
from reaction.metrics.interaction import diversity, frechet_distance, ground_distance_mm, interpenetration
from reaction.metrics.motion import FOOT_BODIES, fall_frame, foot_skating_ratio


def test_a_still_body_floating_5_cm_has_a_ground_distance_of_50_mm():
    kinematics = HumanoidKinematics(dtype=torch.float64)
    points_b, radius_b = collision_points_b(dtype=torch.float64)
    rest_pos, rest_quat = kinematics.forward(
        torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64),
        torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64),
        torch.zeros(69, dtype=torch.float64),
    )
    lift = 0.05 - float(lowest_point_z(rest_pos, rest_quat, points_b, radius_b))
    body_pos = np.repeat((rest_pos + torch.tensor([0.0, 0.0, lift], dtype=torch.float64)).numpy()[None], 30, 0)
    body_quat = np.repeat(rest_quat.numpy()[None], 30, 0)
    gd, frames = ground_distance_mm(body_pos, body_quat, points_b, radius_b, fps=30.0)
    assert frames == 30 and abs(gd - 50.0) < 1e-6
    # Sinking by 2 cm counts the same as floating by 2 cm; a moving body is not measured.
    sunk = body_pos - np.array([0.0, 0.0, 0.07])
    assert abs(ground_distance_mm(sunk, body_quat, points_b, radius_b, fps=30.0)[0] - 20.0) < 1e-6
    moving = body_pos + np.linspace(0, 3, 30)[:, None, None] * np.array([1.0, 0.0, 0.0])
    assert ground_distance_mm(moving, body_quat, points_b, radius_b, fps=30.0) == (0.0, 0)


def _one_capsule_each(radius: float, length: float, gap: float):
    """Two humans whose only geometry is one capsule along x at the pelvis, centres ``gap`` apart in y."""
    ends_b = torch.zeros(2, 24, 2, 3, dtype=torch.float64)
    ends_b[:, 0, 0, 0], ends_b[:, 0, 1, 0] = -length / 2, length / 2
    radius_b = torch.zeros(2, 24, dtype=torch.float64)
    radius_b[:, 0] = radius
    body_pos = np.zeros((1, 2, 24, 3))
    body_pos[0, :, 1:, 2] = 10.0 + np.arange(23)  # the other bodies: points far apart
    body_pos[0, 1, :, 0] += 50.0
    body_pos[0, 1, 0] = [0.0, gap, 0.0]
    body_quat = np.zeros((1, 2, 24, 4))
    body_quat[..., 3] = 1.0
    return body_pos, body_quat, ends_b, radius_b


def test_two_overlapping_capsules_give_the_known_depth_and_the_analytic_volume():
    radius, length, gap = 0.05, 0.2, 0.07
    depth, volume = interpenetration(*_one_capsule_each(radius, length, gap))
    assert abs(depth[0] - (2 * radius - gap)) < 1e-9
    # Parallel equal capsules: a circle lens swept along the length, plus a sphere lens at the ends.
    lens_area = 2 * radius**2 * math.acos(gap / (2 * radius)) - gap / 2 * math.sqrt(4 * radius**2 - gap**2)
    sphere_lens = math.pi * (4 * radius + gap) * (2 * radius - gap) ** 2 / 12
    expected = lens_area * length + sphere_lens
    assert abs(volume[0] - expected) / expected < 0.05, (volume[0], expected)
    # Apart by more than the contact tolerance: nothing.
    depth, volume = interpenetration(*_one_capsule_each(radius, length, 2 * radius + 0.01))
    assert depth[0] == 0.0 and volume[0] == 0.0


def test_frechet_distance_of_a_set_with_itself_is_zero_and_grows_with_noise():
    features = np.random.default_rng(0).normal(size=(500, 8))
    assert abs(frechet_distance(features, features)) < 1e-6
    noise = np.random.default_rng(1).normal(size=features.shape)
    distances = [frechet_distance(features, features + scale * noise) for scale in (0.1, 0.5, 1.0)]
    assert distances[0] < distances[1] < distances[2]
    assert diversity(features) > diversity(0.1 * features)


def test_a_rollout_with_a_fall_counts_one_fall():
    standing = np.zeros((90, 24, 3))
    standing[:, 0, 2] = 0.93
    assert fall_frame(standing) is None
    falling = standing.copy()
    falling[40:, 0, 2] = np.linspace(0.93, 0.1, 50)
    falling[70:75, 0, 2] = 0.5  # bouncing back up for a moment is not a second fall
    assert fall_frame(falling) is not None
    assert sum(fall_frame(trajectory) is not None for trajectory in (standing, falling)) == 1


def test_a_foot_sliding_on_the_floor_skates_and_a_lifted_or_planted_one_does_not():
    fps = 30.0
    frames = np.zeros((31, 24, 3))
    frames[:, FOOT_BODIES, 2] = 0.016  # toes on the floor, as when standing
    assert foot_skating_ratio(frames, fps) == 0.0
    sliding = frames.copy()
    sliding[:, FOOT_BODIES[0], 0] = np.arange(31) * 1.0 / fps  # 1 m/s along the floor
    assert foot_skating_ratio(sliding, fps) == 1.0
    swinging = sliding.copy()
    swinging[:, FOOT_BODIES[0], 2] = 0.2  # the same motion 20 cm up is a step, not a skid
    assert foot_skating_ratio(swinging, fps) == 0.0
    slow = frames.copy()
    slow[:, FOOT_BODIES[1], 1] = np.arange(31) * 0.2 / fps  # 0.2 m/s: under GMD's 2.5 cm per frame at 20 fps
    assert foot_skating_ratio(slow, fps) == 0.0
