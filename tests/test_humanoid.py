"""The generated SMPL humanoid asset and its Torch forward kinematics."""

from __future__ import annotations

import newton
import numpy as np
import pytest
import torch

from reaction.humanoid import (
    BODY_NAMES,
    NUM_BODIES,
    NUM_DOFS,
    HumanoidConfig,
    HumanoidKinematics,
    humanoid_mjcf,
    rest_root_height,
)
from reaction.humanoid import skeleton as sk


def _single_builder(config: HumanoidConfig = HumanoidConfig()) -> newton.ModelBuilder:
    builder = newton.ModelBuilder()
    builder.add_mjcf(humanoid_mjcf((config,), ("",)))
    return builder


def test_asset_has_24_bodies_69_dofs_and_human_mass():
    builder = _single_builder()
    assert builder.body_count == NUM_BODIES
    assert builder.joint_dof_count == 6 + NUM_DOFS  # free root + 23 x 3 hinges
    mass = sum(builder.body_mass)
    assert 58.0 < mass < 70.0, mass
    assert [label.rsplit("/", 1)[-1] for label in builder.body_label] == list(BODY_NAMES)


def test_rest_pose_stands_human_height():
    fk = HumanoidKinematics()
    positions = fk.rest_positions().numpy() + np.array([0.0, 0.0, rest_root_height()])
    head = sk.body_index("Head")
    head_top = positions[head, 2] + sk.GEOMETRY[head].center[2] + sk.GEOMETRY[head].half_extents[2]
    assert 0.90 < rest_root_height() < 0.97
    assert 1.55 < head_top < 1.85, head_top
    # Feet on the ground, arms out to the sides (T-pose), character faces +x.
    assert positions[sk.body_index("L_Hand"), 1] > 0.6 and positions[sk.body_index("R_Hand"), 1] < -0.6
    assert positions[sk.body_index("L_Toe"), 0] > positions[sk.body_index("L_Ankle"), 0]


def test_body_scale_scales_size_and_mass():
    small, large = _single_builder(HumanoidConfig(body_scale=0.9)), _single_builder(HumanoidConfig(body_scale=1.1))
    ratio = sum(large.body_mass) / sum(small.body_mass)
    assert ratio == pytest.approx((1.1 / 0.9) ** 3, rel=1e-3)
    assert rest_root_height(HumanoidConfig(body_scale=1.1)) == pytest.approx(1.1 * rest_root_height(), rel=1e-6)
    with pytest.raises(ValueError, match="body_scale"):
        HumanoidConfig(body_scale=0.0)


def test_pd_gains_follow_the_spec():
    assert sk.DOF_STIFFNESS[sk.dof_slice("L_Knee")].tolist() == [800.0] * 3
    assert sk.DOF_STIFFNESS[sk.dof_slice("Spine")].tolist() == [1000.0] * 3
    assert sk.DOF_DAMPING[sk.dof_slice("R_Wrist")].tolist() == [30.0] * 3
    assert sk.DOF_STIFFNESS[sk.dof_slice("L_Toe")].tolist() == [500.0] * 3
    # Gains must not also appear as passive MJCF springs (that would apply the PD twice).
    assert "stiffness" not in humanoid_mjcf() and "damping" not in humanoid_mjcf()


def test_torch_fk_matches_newton_eval_fk():
    import warp as wp

    builder = _single_builder()
    model = builder.finalize(device="cpu")
    state = model.state()
    generator = torch.Generator().manual_seed(3)
    joint_angles = (torch.rand(NUM_DOFS, generator=generator) - 0.5) * 2.0
    root_quat = torch.nn.functional.normalize(torch.randn(4, generator=generator), dim=0)
    root_pos = torch.tensor([0.3, -0.2, 1.1])
    joint_q = torch.cat([root_pos, root_quat, joint_angles]).numpy()
    newton.eval_fk(model, wp.array(joint_q, dtype=float), model.joint_qd, state)
    body_q = torch.from_numpy(state.body_q.numpy())
    positions, rotations = HumanoidKinematics().forward(root_pos, root_quat, joint_angles)
    assert (positions - body_q[:, :3]).abs().max() < 1e-5
    sign = torch.sign((rotations * body_q[:, 3:]).sum(-1, keepdim=True))
    assert (rotations * sign - body_q[:, 3:]).abs().max() < 1e-5


def test_lowest_geometry_point_matches_hand_computed_boxes_and_capsules():
    from reaction.humanoid.geometry import collision_points_b, lowest_body_points_z, lowest_point_z
    from reaction.math import quat_from_axis_angle

    points, radius = collision_points_b()
    fk = HumanoidKinematics()
    identity = torch.tensor([[0.0, 0.0, 0.0, 1.0]])
    for lift in (0.0, 0.1):  # the rest pose at rest_root_height touches the ground with its feet
        body_pos, body_quat = fk.forward(torch.tensor([[0.0, 0.0, rest_root_height() + lift]]), identity, torch.zeros(1, NUM_DOFS))
        assert lowest_point_z(body_pos, body_quat, points, radius).item() == pytest.approx(lift, abs=1e-6)
    at_origin = torch.zeros(1, NUM_BODIES, 3)
    upright = identity.expand(1, NUM_BODIES, 4)
    lowest = lowest_body_points_z(at_origin, upright, points, radius)[0]
    pelvis, hip = sk.GEOMETRY[0], sk.GEOMETRY[1]
    assert lowest[0].item() == pytest.approx(pelvis.center[2] - pelvis.half_extents[2], abs=1e-6)  # box: centre minus half height
    knee_z = sk.BODY_OFFSETS[hip.toward_child][2]
    assert lowest[1].item() == pytest.approx(hip.end_fraction * knee_z - hip.radius, abs=1e-6)  # capsule: lower end minus radius
    # Turned 90 degrees about x, the pelvis box's y half extent points down.
    on_side = quat_from_axis_angle(torch.tensor([torch.pi / 2, 0.0, 0.0])).expand(1, NUM_BODIES, 4)
    lowest_on_side = lowest_body_points_z(at_origin, on_side, points, radius)[0, 0]
    assert lowest_on_side.item() == pytest.approx(pelvis.center[1] - pelvis.half_extents[1], abs=1e-6)


def test_segment_distance_and_partner_overlap_match_hand_computed_cases():
    from reaction.humanoid.geometry import collision_capsules_b, partner_overlap, segment_distance

    def distance(*ends):
        return segment_distance(*(torch.tensor(end, dtype=torch.float64) for end in ends)).item()

    assert distance([0, 0, 0], [1, 0, 0], [0.5, -1, 0.3], [0.5, 1, 0.3]) == pytest.approx(0.3)  # crossing, 0.3 apart
    assert distance([0, 0, 0], [1, 0, 0], [2, 0.4, 0], [3, 0.4, 0]) == pytest.approx(np.hypot(1.0, 0.4))  # end to end
    assert distance([0, 0, 0], [1, 0, 0], [0.2, 0.5, 0], [0.8, 0.5, 0]) == pytest.approx(0.5)  # parallel
    assert distance([0, 0, 0], [0, 0, 0], [1, -1, 2], [1, 1, 2]) == pytest.approx(np.sqrt(5.0))  # a point and a segment
    ends, radius = collision_capsules_b(dtype=torch.float64)
    # A box's inscribed capsule: the pelvis box's smallest half extent, along its longest (y) axis.
    pelvis = sk.GEOMETRY[0]
    assert radius[0].item() == pytest.approx(min(pelvis.half_extents))
    assert (ends[0, 1] - ends[0, 0]).tolist() == pytest.approx([0.0, 2 * (pelvis.half_extents[1] - min(pelvis.half_extents)), 0.0])
    fk = HumanoidKinematics()
    identity = torch.tensor([[0.0, 0.0, 0.0, 1.0]], dtype=torch.float64)
    standing = [fk.forward(torch.tensor([[x, 0.0, 1.0]], dtype=torch.float64), identity, torch.zeros(1, NUM_DOFS, dtype=torch.float64)) for x in (0.0, 0.05, 3.0)]
    pairs = lambda a, b: (torch.stack([standing[a][0], standing[b][0]], 1), torch.stack([standing[a][1], standing[b][1]], 1))  # noqa: E731
    both_ends, both_radius = torch.stack([ends, ends]), torch.stack([radius, radius])
    # Two humanoids in one place overlap by their thickest pair of bodies, the chest capsules.
    assert partner_overlap(*pairs(0, 0), both_ends, both_radius).item() == pytest.approx(2 * radius.max().item())
    # 5 cm apart along x, the (parallel) chest capsules are as far apart as the shift across their axis.
    chest = int(radius.argmax())
    axis = (ends[chest, 1] - ends[chest, 0]) / (ends[chest, 1] - ends[chest, 0]).norm()
    shift = torch.tensor([0.05, 0.0, 0.0], dtype=torch.float64)
    across = (shift - (shift @ axis) * axis).norm().item()
    assert partner_overlap(*pairs(0, 1), both_ends, both_radius).item() == pytest.approx(2 * radius[chest].item() - across, abs=1e-9)
    assert partner_overlap(*pairs(0, 2), both_ends, both_radius).item() < -2.0
