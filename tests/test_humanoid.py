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
