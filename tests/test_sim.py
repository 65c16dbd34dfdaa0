"""The batched paired-humanoid simulation on the Warp CPU device."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import warp as wp

from reaction.humanoid import NUM_DOFS
from reaction.humanoid import skeleton as sk
from reaction.sim import PairedSimulation, SimConfig, SimulationInputError, SolverConfig

GRAVITY = 9.81


@pytest.fixture(scope="module")
def sim() -> PairedSimulation:
    return PairedSimulation(SimConfig(num_worlds=3))


def _reset_all(sim: PairedSimulation) -> None:
    sim.reset_worlds(torch.arange(sim.num_worlds), **sim.default_reset_state())


def test_rest_pose_under_pd_stays_standing_for_two_seconds(sim):
    _reset_all(sim)
    mass = sum(sim.summary()["humanoid_mass_kg"]) / 2
    support = []
    for step in range(int(2.0 * sim.config.control_hz)):
        sim.step()
        if step >= 30:
            support.append(sim.ground_force_w[..., 2].sum(-1))
    pelvis_height = sim.body_pos_w[..., 0, 2]
    assert torch.isfinite(sim.body_pose_w).all()
    assert (pelvis_height > 0.8).all(), pelvis_height
    # The ground carries the body weight (averaged over the last second).
    mean_support = torch.stack(support).mean(0)
    assert torch.allclose(mean_support, torch.full_like(mean_support, mass * GRAVITY), rtol=0.2), mean_support
    # Standing still: no drift of the feet.
    assert sim.body_lin_vel_w.norm(dim=-1).max() < 0.2


def test_changed_pd_target_moves_its_joint(sim):
    _reset_all(sim)
    elbow_bend = sk.dof_slice("L_Elbow").start + 2  # z hinge: negative bends the left T-pose forearm forward
    target = sim.pd_target.clone()
    target[0, 0, elbow_bend] = -1.2
    for _ in range(15):
        sim.step(target)
    moved = sim.joint_angles[0, 0, elbow_bend]
    assert moved < -0.9, moved
    # Everything else keeps its target: the same joint of the other humanoids did not move.
    assert sim.joint_angles[1:, :, elbow_bend].abs().max() < 0.05
    assert sim.joint_angles[0, 1, elbow_bend].abs() < 0.05


def test_masked_reset_restores_given_state_and_leaves_other_worlds(sim):
    _reset_all(sim)
    generator = torch.Generator().manual_seed(1)
    target = sim.pd_target + 0.2 * torch.randn(sim.pd_target.shape, generator=generator)
    for _ in range(5):
        sim.step(target)
    untouched_q = sim.joint_q[[0, 2]].clone()
    untouched_pose = sim.body_pose_w[[0, 2]].clone()

    given = sim.default_reset_state(1)
    given["root_pos_w"] += torch.tensor([0.5, -0.3, 0.01])
    given["joint_angles"] = 0.3 * torch.rand(1, 2, NUM_DOFS, generator=generator)
    root_lin_vel = torch.tensor([[[0.4, 0.0, 0.0], [0.0, -0.2, 0.0]]])
    sim.reset_worlds(torch.tensor([1]), root_lin_vel_w=root_lin_vel, **given)

    assert torch.equal(sim.joint_q[1, :, :3], given["root_pos_w"][0])
    assert torch.equal(sim.joint_angles[1], given["joint_angles"][0])
    assert torch.equal(sim.pd_target[1], given["joint_angles"][0])
    assert torch.allclose(sim.body_lin_vel_w[1, :, 0], root_lin_vel[0], atol=1e-5)
    assert torch.equal(sim.joint_q[[0, 2]], untouched_q)
    assert torch.equal(sim.body_pose_w[[0, 2]], untouched_pose)
    # Body poses of the reset world follow from the new joint state (FK ran for it).
    assert torch.allclose(sim.body_pos_w[1, :, 0], given["root_pos_w"][0], atol=1e-6)


def test_reset_then_same_targets_replays_exactly(sim):
    """Determinism: the same reset and targets reproduce a trajectory bit for bit."""
    generator = torch.Generator().manual_seed(2)
    targets = [0.3 * torch.randn(sim.pd_target.shape, generator=generator) for _ in range(6)]
    trajectories = []
    for _ in range(2):
        _reset_all(sim)
        for target in targets:
            sim.step(target)
        trajectories.append(sim.body_pose_w.clone())
    assert torch.equal(trajectories[0], trajectories[1])


def test_a_world_does_not_feel_its_neighbours_resets_or_falls(sim):
    """The refilling demo job resets some worlds while the others step on: what a world does must
    not depend on that. (It does depend on the world's index, at float rounding: the same state and
    targets in world 0 and world 2 differ by about 1e-7 after one step.)"""
    generator = torch.Generator().manual_seed(3)
    targets = [0.3 * torch.randn(sim.pd_target.shape, generator=generator) for _ in range(12)]
    watched = []
    for disturbed in (False, True):
        _reset_all(sim)
        for step, target in enumerate(targets):
            target = target.clone()
            if disturbed:
                target[0] += 1.5 * torch.randn(target[0].shape, generator=generator)  # world 0 thrown about
                if step == 6:
                    sim.reset_worlds(torch.tensor([1]), **{k: v[:1] for k, v in sim.default_reset_state().items()})
            sim.step(target)
        watched.append(torch.cat([sim.joint_q[2].flatten(), sim.joint_qd[2].flatten()]))
    assert torch.equal(watched[0], watched[1])


def test_solver_iteration_cap_bounds_the_iterations_each_world_uses(sim):
    _reset_all(sim)
    solver_niter = wp.to_torch(sim.solver.mjw_data.solver_niter)
    generator = torch.Generator().manual_seed(4)
    kick = 0.5 * torch.randn(sim.pd_target.shape, generator=generator)
    sim.step(kick)
    uncapped = solver_niter.clone()
    assert uncapped.max() > 2  # a kicked pair needs more than two iterations to converge
    sim.set_solver_iterations(2)
    try:
        _reset_all(sim)
        sim.step(kick)
        assert solver_niter.max() == 2
    finally:
        sim.set_solver_iterations(sim.config.solver.iterations)
    with pytest.raises(ValueError, match="at least 1"):
        sim.set_solver_iterations(0)


def test_torch_view_write_changes_warp_state(sim):
    _reset_all(sim)
    sim.joint_q[2, 1, 0] = 7.5
    assert sim.state_0.joint_q.numpy()[2 * 2 * 76 + 76] == pytest.approx(7.5)
    sim.pd_target[0, 0, 4] = 0.25
    assert sim.control.joint_target_q.numpy()[7 + 4] == pytest.approx(0.25)
    assert wp.to_torch(sim.state_0.body_q).data_ptr() == sim.body_pose_w.data_ptr()


def test_bad_inputs_are_reported_clearly(sim):
    with pytest.raises(SimulationInputError, match=r"shape \(3, 2, 69\)"):
        sim.step(torch.zeros(3, 69))
    bad = sim.pd_target.clone()
    bad[1, 0, 3] = float("nan")
    with pytest.raises(SimulationInputError, match="NaN"):
        sim.step(bad)
    with pytest.raises(SimulationInputError, match="out of range"):
        sim.reset_worlds(torch.tensor([3]), **sim.default_reset_state(1))
    with pytest.raises(SimulationInputError, match="root_quat_w"):
        state = sim.default_reset_state(1)
        state["root_quat_w"] = torch.zeros(1, 2, 3)
        sim.reset_worlds(torch.tensor([0]), **state)
    with pytest.raises(ValueError, match="unknown or unavailable device"):
        PairedSimulation(SimConfig(num_worlds=1, device="tpu:7"))
    with pytest.raises(ValueError, match="multiple of control_hz"):
        SimConfig(physics_hz=100.0, control_hz=30.0).validate()


def test_partners_arm_in_arm_touch_but_worlds_never_collide():
    # Side by side in T-pose, the actor's left hand overlaps the reactor's right hand by ~1 cm.
    # All worlds share the same place in space, so a cross-world contact would show at once.
    sim = PairedSimulation(SimConfig(num_worlds=2, partner_offset_m=(0.0, 1.70, 0.0)))
    sim.cross_world_contacts.zero_()
    touched = torch.zeros(2, dtype=torch.bool)
    hand_force = torch.zeros(2, 3)
    for _ in range(4):
        sim.step()
        touched |= sim.partner_contacts_per_world > 0
        hand_force += sim.partner_force_w[:, 0, sk.body_index("L_Hand")]
    assert touched.all()
    assert int(sim.cross_world_contacts[0]) == 0
    # Partner contact pushes the actor's hand away from the reactor (towards -y).
    assert (hand_force[:, 1] < 0).all(), hand_force
    # Newton's third law across partners: the forces of one world sum to zero.
    total = sim.partner_force_w.sum(dim=(1, 2))
    assert total.abs().max() < 1e-3 * max(1.0, float(sim.partner_force_w.abs().max()))


def test_recorded_rollout_is_a_clip_with_the_simulated_body_poses(sim):
    from reaction.sim.recorder import RolloutRecorder

    _reset_all(sim)
    recorder = RolloutRecorder(sim, max_steps=6)
    poses = []
    target = sim.pd_target.clone()
    target[..., sk.dof_slice("R_Elbow").start + 2] = -0.8
    for _ in range(6):
        sim.step(target)
        recorder.record()
        poses.append(sim.body_pose_w.clone())
    clips = recorder.clips("test")
    assert len(clips) == sim.num_worlds and clips[0].num_frames == 6 and clips[0].fps == 30.0
    simulated = torch.stack(poses, dim=2)  # (W, H, T, 24, 7)
    for world, clip in enumerate(clips):
        assert np.allclose(clip.body_pos_w, simulated[world, ..., :3].numpy(), atol=1e-5)


def test_recorded_rollout_keeps_each_partners_own_body_size():
    from reaction.humanoid import HumanoidConfig
    from reaction.sim.recorder import RolloutRecorder

    sim = PairedSimulation(SimConfig(num_worlds=1, cpu_solver="mujoco", reactor=HumanoidConfig(body_scale=1.15)))
    recorder = RolloutRecorder(sim, max_steps=3)
    for _ in range(3):
        sim.step()
        recorder.record()
    clip = recorder.clips("scaled")[0]
    assert np.allclose(clip.body_pos_w[:, -1], sim.body_pose_w[0, :, :, :3].numpy(), atol=1e-5)
    assert clip.body_pos_w[1, -1, :, 2].max() > 1.1 * clip.body_pos_w[0, -1, :, 2].max()  # the taller reactor


def test_mujoco_c_backend_runs_one_pair_standing_touching_and_replayable():
    sim = PairedSimulation(SimConfig(num_worlds=1, cpu_solver="mujoco", partner_offset_m=(0.0, 1.70, 0.0)))
    touched = 0
    for _ in range(30):
        sim.step()
        touched = max(touched, int(sim.partner_contacts_per_world.max()))
    assert touched > 0 and (sim.body_pos_w[..., 0, 2] > 0.8).all()
    assert sim.joint_torque.abs().max() > 1.0  # actuator torques are mirrored from MuJoCo's data
    trajectories = []
    for _ in range(2):
        sim.reset_worlds(torch.tensor([0]), **sim.default_reset_state())
        for _ in range(5):
            sim.step(sim.pd_target + 0.1)
        trajectories.append(sim.body_pose_w.clone())
    assert torch.equal(trajectories[0], trajectories[1])
    with pytest.raises(ValueError, match="one world"):
        SimConfig(num_worlds=2, cpu_solver="mujoco").validate()


def test_noisy_pd_targets_keep_the_simulation_finite_and_slow():
    """PPO's exploration and the sampling tracker perturb every target at every control step:
    sigma 0.3 rad for 2 s leaves every world finite and every hinge under 50 rad/s (the bound of
    benchmarks/target_noise.py; human joints stay under about 30 rad/s)."""
    sim = PairedSimulation(SimConfig(num_worlds=2, solver=SolverConfig(iterations=10)))
    rest = sim.joint_angles.clone()
    generator = torch.Generator().manual_seed(0)
    fastest = 0.0
    for _ in range(60):
        sim.step(rest + 0.3 * torch.randn(rest.shape, generator=generator))
        assert torch.isfinite(sim.joint_q).all() and torch.isfinite(sim.joint_qd).all()
        fastest = max(fastest, float(sim.joint_velocities.abs().max()))
    assert fastest < 50.0, fastest


def test_reset_of_some_worlds_sets_exactly_the_given_rotations():
    """A turned humanoid is reset to its rotation, not to half of it (a unit quaternion must not
    be added to the rotations of the worlds being reset)."""
    sim = PairedSimulation(SimConfig(num_worlds=2))
    state = sim.default_reset_state(1)
    turned = torch.tensor([0.0, 0.0, 1.0, 0.0])  # half a turn about z
    state["root_quat_w"][0, 1] = turned
    sim.reset_worlds(torch.tensor([1]), **state)
    assert torch.allclose(sim.root_quat_w[1, 1], turned) and torch.allclose(sim.root_quat_w[1, 0], torch.tensor([0.0, 0.0, 0.0, 1.0]))
    assert torch.allclose(sim.root_quat_w[0], torch.tensor([0.0, 0.0, 0.0, 1.0]).expand(2, 4))  # not reset: unchanged


def test_kinematics_of_given_coordinates_match_torch_kinematics_and_leave_the_simulation_alone():
    from reaction.humanoid import HumanoidConfig
    from reaction.humanoid.kinematics import HumanoidKinematics
    from reaction.learning.states import body_states

    reactor = HumanoidConfig(body_scale=1.15)  # each humanoid's own size is used
    sim = PairedSimulation(SimConfig(num_worlds=2, reactor=reactor))
    simulated_pose = sim.body_pose_w.clone()
    generator = torch.Generator().manual_seed(0)
    draw = lambda *shape: torch.randn(*shape, generator=generator)  # noqa: E731
    for humanoid, config in enumerate((HumanoidConfig(), reactor)):
        pos, quat, angles = draw(2, 3), torch.nn.functional.normalize(draw(2, 4), dim=-1), 0.3 * draw(2, NUM_DOFS)
        lin_vel, ang_vel, rates = draw(2, 3), draw(2, 3), draw(2, NUM_DOFS)
        body_pos, body_vel = sim.kinematic_body_states(humanoid, pos, quat, angles, lin_vel, ang_vel, rates)
        expected_pos, expected_vel = body_states(HumanoidKinematics(config), pos, quat, lin_vel, ang_vel, angles, rates)
        assert torch.allclose(body_pos, expected_pos, atol=1e-5)
        assert torch.allclose(body_vel, expected_vel, atol=1e-4)
    assert torch.equal(sim.body_pose_w, simulated_pose)
    with pytest.raises(SimulationInputError, match="humanoid must be 0"):
        sim.kinematic_body_states(2, pos, quat, angles, lin_vel, ang_vel, rates)
