"""Dynamic balance: masses, the zero-moment point, the support polygon, and built-ins that respect them."""

from __future__ import annotations

import numpy as np
import torch

from reaction.humanoid import HumanoidKinematics
from reaction.humanoid import skeleton as sk
from reaction.humanoid.geometry import body_mass_properties, center_of_mass_w
from reaction.metrics.balance import GRAVITY_M_S2, sole_corners_xy, support_polygon_distance, zero_moment_point_xy
from reaction.motion.procedural import builtin_clips


def test_body_masses_follow_the_geometry_and_scale_with_the_cube_of_the_size():
    from reaction.humanoid.mjcf import HumanoidConfig

    masses, com_b = body_mass_properties(dtype=torch.float64)
    # The pelvis box (0.166 x 0.214 x 0.144 m at 2040 kg/m^3) by hand; the whole body as simulated (65.2 kg).
    assert abs(float(masses[0]) - 0.166 * 0.214 * 0.144 * 1000.0) < 1e-3
    assert abs(float(masses.sum()) - 65.2456) < 1e-3
    assert torch.allclose(com_b[sk.body_index("L_Ankle")], torch.tensor([0.024, 0.023, -0.024], dtype=torch.float64))
    big_masses, big_com_b = body_mass_properties(HumanoidConfig(body_scale=1.2), dtype=torch.float64)
    assert torch.allclose(big_masses, masses * 1.2**3) and torch.allclose(big_com_b, com_b * 1.2)


def test_the_zero_moment_point_lies_behind_a_centre_of_mass_that_speeds_up():
    fps, height, accel = 30.0, 0.9, 2.0
    t = np.arange(31) / fps
    com = np.stack([0.5 * accel * t**2, np.zeros_like(t), np.full_like(t, height)], -1)
    zmp = zero_moment_point_xy(com, fps)
    # p = c - h a / g: 0.18 m behind the centre of mass along x, on it along y (exact for a parabola inside).
    assert np.allclose(zmp[2:-2, 0], com[2:-2, 0] - height * accel / GRAVITY_M_S2, atol=1e-9)
    assert np.allclose(zmp[:, 1], 0.0)


def test_distance_outside_the_support_polygon_of_the_feet_on_the_ground():
    kinematics = HumanoidKinematics(dtype=torch.float64)
    pos, quat = kinematics.forward(torch.zeros(3, dtype=torch.float64), torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64), torch.zeros(sk.NUM_DOFS, dtype=torch.float64))
    corners = sole_corners_xy(pos, quat)[None].repeat(4, 0)  # (4 frames, 4 feet, 4 corners, 2)
    both, left_only, none = np.ones(4, bool), np.array([True, True, False, False]), np.zeros(4, bool)
    heel_x = corners[0, 0, :, 0].min()
    points = np.array([[0.0, 0.0], [0.0, 0.0], [heel_x - 0.1, 0.09], [0.0, 0.0]])
    distance = support_polygon_distance(points, corners, np.stack([both, left_only, left_only, none]))
    assert distance[0] == 0.0  # between the feet: inside the hull of both
    left_inner_edge = corners[0, :2, :, 1].min()  # the left foot's sole is on the +y side
    assert abs(distance[1] - left_inner_edge) < 1e-9  # off the left foot towards the right one
    assert abs(distance[2] - 0.1) < 1e-9 and distance[3] == np.inf


def test_builtin_motions_keep_the_zero_moment_point_on_the_feet():
    """A humanoid on its feet can make the built-in motions: every frame of each partner has a foot
    on the ground and its zero-moment point within 1.5 cm of the support polygon (the earlier gait,
    each foot swinging half the cycle and no sway over the stance foot, put it up to 3 m off)."""
    masses, com_b = body_mass_properties(dtype=torch.float64)
    for clip in builtin_clips():
        for person in range(clip.num_persons):
            pos, quat = torch.from_numpy(clip.body_pos_w[person]).double(), torch.from_numpy(clip.body_quat_w[person]).double()
            zmp = zero_moment_point_xy(center_of_mass_w(pos, quat, masses, com_b).numpy(), clip.fps)
            outside = support_polygon_distance(zmp, sole_corners_xy(pos, quat), clip.foot_contact[person])
            assert outside.max() < 0.015, (clip.name, person, float(outside.max()), int(outside.argmax()))


def test_the_clip_balance_report_tells_standing_from_floating_and_from_lurching():
    import dataclasses

    clip = builtin_clips(["wave_and_wave_back"])[0]
    assert clip.balance()[0] == {"zmp_outside_2cm": 0.0, "zmp_outside_10cm": 0.0, "zmp_median_outside_m": 0.0, "no_foot_on_ground": 0.0}
    assert "balance" in clip.describe()
    floating = dataclasses.replace(clip, foot_contact=np.zeros_like(clip.foot_contact))
    assert floating.balance()[0]["no_foot_on_ground"] == 1.0
    # The whole body, feet included, sliding forward at 2 m/s^2: the ground would have to push
    # 0.9 m * 2 / 9.81 = 0.18 m behind the centre of mass, behind the heels.
    t = np.arange(clip.num_frames) / clip.fps
    body_pos_w = clip.body_pos_w.copy()
    body_pos_w[0, :, :, 0] += (0.5 * 2.0 * t**2)[:, None]
    lurching = dataclasses.replace(clip, body_pos_w=body_pos_w)
    report = lurching.balance()[0]
    assert report["zmp_outside_2cm"] > 0.8 and 0.03 < report["zmp_median_outside_m"] < 0.15, report
