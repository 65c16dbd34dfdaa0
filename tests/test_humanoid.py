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
