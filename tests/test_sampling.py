"""Sampling-based tracking: exact world state save/restore/copy, exact MuJoCo rollouts, and a
search that beats plain reference PD, replays exactly and is reproducible by its seed."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from reaction.humanoid import NUM_DOFS
from reaction.motion.procedural import builtin_clips
from reaction.sim import PairedSimulation, SimConfig, SolverConfig

CLIP_KEYS = ("root_pos_w", "root_quat_w", "joint_angles", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w", "joint_velocities", "foot_contact")


def _first_frames(clip, frames):
    return dataclasses.replace(clip, **{k: getattr(clip, k)[:, :frames] for k in CLIP_KEYS})


def test_saved_world_state_restores_and_copies_exactly_on_the_cpu_device():
    sim = PairedSimulation(SimConfig(num_worlds=2, solver=SolverConfig(iterations=10)))
    generator = torch.Generator().manual_seed(0)
    targets = [sim.joint_angles + 0.2 * torch.randn(sim.joint_angles.shape, generator=generator) for _ in range(6)]
    for target in targets[:3]:
        sim.step(target)
    saved = sim.save_state(torch.tensor([0]))
    trajectory = []
    for target in targets[3:]:
        sim.step(target)
        trajectory.append(sim.joint_q[0].clone())
    # World 0 back to where it was, world 1 a copy of it: both replay world 0's steps bit for bit.
    sim.restore_state(saved, torch.tensor([0]))
    sim.copy_worlds(torch.tensor([0]), torch.tensor([1]))
    assert torch.equal(sim.body_pose_w[0], sim.body_pose_w[1])
    for target, expected in zip(targets[3:], trajectory):
        sim.step(target[[0, 0]])
        assert torch.equal(sim.joint_q[0], expected) and torch.equal(sim.joint_q[1], expected)


@pytest.fixture(scope="module")
def tracker():
    from tasks.tracking.sampling import SamplingTracker, SamplingTrackerConfig

    tracker = SamplingTracker(SamplingTrackerConfig(samples=48, elites=4, seed=3), threads=2)
    yield tracker
    tracker.close()


def test_mujoco_rollouts_continue_exactly_where_a_stepped_world_stopped(tracker):
    engine = tracker.engine
    clip = builtin_clips(["high_five"])[0]
    start = tracker.first_state(clip)
    targets = np.moveaxis(clip.joint_angles[:, 1:7], 0, 1)[None].repeat(3, 0) + np.random.default_rng(0).normal(0, 0.1, (3, 6, 2, NUM_DOFS))
    batch = start.take([0, 0, 0])
    rolled = engine.rollout(batch, targets)
    middle, stepped, torques = engine.advance(batch, targets[:, :3])
    assert np.array_equal(stepped, rolled[:, :3]) and np.isfinite(torques).all()
    # A rollout from the saved middle state (with its warm start) equals the uninterrupted one.
    assert np.array_equal(engine.rollout(middle, targets[:, 3:]), rolled[:, 3:])


def test_window_search_tracks_better_than_plain_reference_pd_and_replays_exactly(tracker):
    clip = _first_frames(builtin_clips(["wave_and_wave_back"])[0], 31)  # 1 s
    reference = np.moveaxis(clip.joint_angles, 0, 1).astype(np.float64)
    first = tracker.first_state(clip)
    _, plain, _ = tracker.engine.advance(first, reference[None, 1:])
    frames = np.arange(1, clip.num_frames)
    plain_cost = tracker.step_cost(plain[0], np.zeros_like(reference[1:]), clip, frames).sum()
    split_before = dict(tracker.time_split)
    result = tracker.track(clip)
    assert result.pd_targets.shape == (30, 2, NUM_DOFS) and result.physics.shape[0] == 31
    assert result.cost.sum() < plain_cost
    # Every part of the search is timed, its start and replay too.
    assert all(tracker.time_split[part] > split_before[part] for part in tracker.time_split), tracker.time_split
    # The returned states are the replay of the returned targets from the first state.
    _, replay, _ = tracker.engine.advance(first, result.pd_targets[None])
    assert np.array_equal(replay[0], result.physics[1:])
    # So are the rollout clip's poses, and the project's own simulation follows the same physics.
    assert np.allclose(result.rollout_clip.joint_angles[:, 1:], np.moveaxis(tracker.engine.coordinates(replay[0]).joint_angles, 0, 1), atol=1e-6)
    sim = PairedSimulation(SimConfig(num_worlds=1, cpu_solver="mujoco", solver=SolverConfig(iterations=10)))
    c = tracker.engine.coordinates(result.physics[:1])
    as_tensor = lambda a: torch.from_numpy(np.ascontiguousarray(a)).float()  # noqa: E731
    sim.reset_worlds(torch.tensor([0]), as_tensor(c.root_pos_w), as_tensor(c.root_quat_w), as_tensor(c.joint_angles),
                     as_tensor(c.root_lin_vel_w), as_tensor(c.root_ang_vel_w), as_tensor(c.joint_velocities))  # fmt: skip
    for t in range(10):
        sim.step(as_tensor(result.pd_targets[None, t]))
    expected = tracker.engine.coordinates(result.physics[10]).root_pos_w
    assert np.abs(sim.root_pos_w[0].numpy() - expected).max() < 1e-4  # float32 state there, float64 here


def test_backtracking_searches_again_from_earlier_states_and_still_replays_exactly():
    """A failure distance no search can hold (0.1 mm) makes every window a failure: the search goes
    back at most max_backtracks times, gives the partners up, and its result is still the exact
    replay of its targets from the first state."""
    from tasks.tracking.sampling import SamplingTracker, SamplingTrackerConfig

    clip = _first_frames(builtin_clips(["high_five"])[0], 16)
    config = SamplingTrackerConfig(samples=8, elites=2, horizon_windows=2, backtrack_windows=2, max_backtracks=2, failure_distance_m=1e-4)
    tracker = SamplingTracker(config, threads=1)
    try:
        steps = []
        result = tracker.track(clip, progress=steps.append)
        assert result.backtracks == 2 and sum(steps) == clip.num_frames - 1  # progress counts each frame once
        assert result.pd_targets.shape == (clip.num_frames - 1, 2, NUM_DOFS)
        _, replay, _ = tracker.engine.advance(tracker.first_state(clip), result.pd_targets[None])
        assert np.array_equal(replay[0], result.physics[1:])
        plain = SamplingTracker(dataclasses.replace(config, backtrack_windows=0), threads=1)
        try:
            assert plain.track(clip).backtracks == 0
        finally:
            plain.close()
    finally:
        tracker.close()


def test_plans_perturb_the_legs_and_trunk_more_than_the_arms(tracker):
    from reaction.humanoid.skeleton import dof_slice

    cfg = tracker.config
    plans = tracker._sample_plans(np.random.default_rng(0), np.zeros((2000, 7, 2, NUM_DOFS)), unperturbed=np.arange(2000) < 10)
    assert (plans[:, 0] == 0).all() and (plans[:10] == 0).all()  # from the committed knot; unperturbed rows
    std = plans[10:, 1:].std(axis=(0, 1, 2))  # (D,)
    legs_and_trunk, rest = cfg.leg_and_trunk_noise_rad, cfg.noise_rad
    expected_std = {"L_Knee": legs_and_trunk, "Spine": legs_and_trunk, "L_Elbow": rest, "Head": rest}
    for body, expected in expected_std.items():
        assert np.allclose(std[dof_slice(body)], expected, rtol=0.05), body


def test_the_reference_torques_hold_a_crouch_that_plain_pd_lets_sag(tracker):
    """Both partners stand still in a crouch: the torques the reference takes on its feet hold the
    knees against gravity, and fed forward, they keep the knees within a tenth of the sag of plain
    reference PD."""
    from reaction.humanoid.skeleton import DOF_NAMES, DOF_STIFFNESS
    from reaction.motion.grounding import grounded_clip
    from reaction.sim.inverse_dynamics import reference_joint_torques

    frames = 31
    angles = torch.zeros(2, frames, NUM_DOFS, dtype=torch.float64)
    for side in "LR":
        for hinge, angle in (("Hip_y", -0.4), ("Knee_y", 0.8), ("Ankle_y", -0.4)):  # flat feet
            angles[..., DOF_NAMES.index(f"{side}_{hinge}")] = angle
    root_pos = torch.tensor([[0.0, 0.0, 0.9], [1.5, 0.0, 0.9]], dtype=torch.float64)[:, None].repeat(1, frames, 1)
    root_quat = torch.tensor([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 1.0, 0.0]], dtype=torch.float64)[:, None].repeat(1, frames, 1)
    clip = grounded_clip(root_pos, root_quat, angles, "crouch", {}, "<test>")
    torques = reference_joint_torques(tracker.engine, clip)  # (T, H, D)
    knee = DOF_NAMES.index("L_Knee_y")
    assert torques.shape == (frames, 2, NUM_DOFS) and (torques[:, :, knee] < -20.0).all()  # knees held against gravity
    reference = np.moveaxis(clip.joint_angles, 0, 1).astype(np.float64)
    first = tracker.first_state(clip)
    knee_error = {}
    for name, targets in (("plain", reference), ("feedforward", reference + torques / DOF_STIFFNESS)):
        _, physics, _ = tracker.engine.advance(first, targets[None, 1:])
        knee_error[name] = np.abs(tracker.engine.coordinates(physics[0]).joint_angles[..., knee] - reference[1:, :, knee]).mean()
    assert knee_error["plain"] > 0.02 and knee_error["feedforward"] < 0.1 * knee_error["plain"]


def test_library_inverse_dynamics_keeps_clips_apart_and_its_gpu_path_agrees_with_mujoco(tracker):
    """Clips batched together get the torques each gets alone (differences and smoothing stop at a
    clip's ends); MuJoCo-Warp's inverse over one world per frame (the GPU path, here on the Warp
    CPU device) gives the C library's torques to float32 precision."""
    from reaction.sim.inverse_dynamics import (
        _FootSupport,
        _generalized_motion,
        _inverse_model,
        _WarpFramePhysics,
        library_joint_torques,
        reference_joint_torques,
    )

    clips = [_first_frames(clip, frames) for clip, frames in zip(builtin_clips(["high_five", "push_and_step_back"]), (40, 25))]
    together = library_joint_torques(tracker.engine, clips, frames_per_batch=4096, threads=1)
    for clip, torques in zip(clips, together):
        assert torques.shape == (clip.num_frames, 2, NUM_DOFS)
        np.testing.assert_allclose(torques, reference_joint_torques(tracker.engine, clip), rtol=0, atol=1e-9)
    support = _FootSupport(tracker.engine, corner_height_m=0.02)
    # 65 frames in launches of 32 worlds: the last launch partly filled.
    warp_physics = _WarpFramePhysics(_inverse_model(tracker.engine), support, torch.device("cpu"), frames_per_launch=32)
    warp_torques = support.hinge_torques(warp_physics(*_generalized_motion(clips, smooth_s=0.05, device=torch.device("cpu")))).numpy()
    expected = np.concatenate(together)
    assert np.abs(warp_torques - expected).max() < 1e-5 * np.abs(expected).max()


def test_a_fallen_partner_does_not_decide_which_samples_are_kept(tracker):
    """Ranked by the sum, the sample whose fallen partner is a little less far off would win; the
    ranking score keeps the one that tracks the standing partner five times better."""
    partner_cost = np.array([[100.0, 0.2], [95.0, 1.0]])  # (samples, partners)
    assert partner_cost.sum(-1).argmin() == 1
    assert tracker.ranking_score(partner_cost).argmin() == 0
    # With both partners tracking, the ranking is the sum's.
    assert tracker.ranking_score(np.array([[0.4, 0.4], [0.2, 0.4]])).argmin() == 1


def test_the_capture_point_runs_ahead_of_a_humanoid_moving_faster_than_its_reference(tracker):
    """The same poses drifting forward 1 cm per frame (0.3 m/s): the capture point moves by the
    drift plus 0.3 m/s over omega = sqrt(g / com height), ahead of where the body is."""
    clip = builtin_clips(["high_five"])[0]
    frames = np.arange(10, 20)
    pos = torch.from_numpy(np.moveaxis(clip.body_pos_w[:, frames], 0, 1)).double()  # (T, H, 24, 3)
    quat = torch.from_numpy(np.moveaxis(clip.body_quat_w[:, frames], 0, 1)).double()
    drift = 0.01 * torch.arange(len(frames), dtype=torch.float64)[:, None, None, None] * torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    lead = tracker._capture_point(pos + drift, quat, clip.fps) - tracker._capture_point(pos, quat, clip.fps) - drift[:, :, 0, :2]
    com_height = pos[..., 0, 2]  # the pelvis, within a few cm of the centre of mass standing
    np.testing.assert_allclose(lead[..., 0].numpy(), (0.3 * torch.sqrt(com_height / 9.81)).numpy(), rtol=0.1)
    np.testing.assert_allclose(lead[..., 1].numpy(), 0.0, atol=1e-9)


def test_the_sole_corners_lie_on_the_ground_standing_and_rise_as_the_body_tilts(tracker):
    """Standing flat, every sole corner of both feet is on the ground (the sole cost's reference);
    one person turned toes-up by 10 deg about a line 1 m behind its rearmost body origin lifts each
    corner by about 1 m * sin(10 deg) or more, and the other person's corners do not move."""
    from reaction.math import quat_apply, quat_mul

    clip = builtin_clips(["high_five"])[0]
    pos = torch.from_numpy(clip.body_pos_w[:, 0]).double()  # (H, 24, 3), standing still
    quat = torch.from_numpy(clip.body_quat_w[:, 0]).double()
    flat = tracker._sole_corners_z(pos, quat)  # (H, 16)
    np.testing.assert_allclose(flat.numpy(), 0.0, atol=0.01)
    angle = np.radians(10.0)
    turn = torch.tensor([0.0, -np.sin(angle / 2), 0.0, np.cos(angle / 2)], dtype=torch.float64)  # toes up
    pivot = torch.tensor([pos[0, :, 0].min() - 1.0, 0.0, 0.0], dtype=torch.float64)
    turned_pos = pos.clone()
    turned_pos[0] = pivot + quat_apply(turn.expand(24, 4), pos[0] - pivot)
    turned_quat = quat.clone()
    turned_quat[0] = quat_mul(turn.expand(24, 4), quat[0])
    turned = tracker._sole_corners_z(turned_pos, turned_quat)
    np.testing.assert_allclose(turned[1].numpy(), flat[1].numpy(), atol=1e-12)  # the other person is unchanged
    assert (turned[0] > flat[0] + 0.9 * np.sin(angle)).all()  # heels stick out a few cm behind the body origins


def test_mujoco_rollout_contact_forces_are_the_paired_simulations():
    """Both backends sort contacts into the same per-body partner and ground forces (the demo
    datasets record them from either): arm in arm, the hands touch in the first step."""
    from reaction.humanoid import skeleton as sk
    from reaction.sim.mujoco_rollout import MujocoRollout

    config = SimConfig(num_worlds=1, partner_offset_m=(0.0, 1.70, 0.0), solver=SolverConfig(iterations=10))
    sim = PairedSimulation(config)
    engine = MujocoRollout(config, threads=1)
    try:
        start = engine.initial_state(sim.root_pos_w[0].numpy(), sim.root_quat_w[0].numpy(), sim.joint_angles[0].numpy())
        _, _, _, forces = engine.advance(start, np.repeat(sim.joint_angles[0].numpy()[None, None], 3, 1).astype(np.float64), contact_forces=True)
    finally:
        engine.close()
    hand = sk.body_index("L_Hand")
    assert np.linalg.norm(forces.partner_force_w[0, 0, 0, hand]) > 1.0  # the touch
    assert np.abs(forces.partner_force_w[0, 0].sum((0, 1))).max() < 1e-6  # third law across partners
    for t in range(3):
        sim.step()
        for name in ("partner_force_w", "ground_force_w"):
            simulated = getattr(sim, name)[0].numpy()
            assert np.abs(getattr(forces, name)[0, t] - simulated).max() < 0.01 * max(1.0, np.abs(simulated).max()), (name, t)
    # Standing, the ground carries about both humanoids' weight (the first steps still settle).
    assert 0.5 < forces.ground_force_w[0, -1, ..., 2].sum() / (engine.model.body_mass.sum() * 9.81) < 1.5


def test_the_batched_simulation_engine_follows_mujoco_and_its_search_replays_exactly():
    """The GPU engine (one world per sample of PairedSimulation), here on the Warp CPU device."""
    from tasks.tracking.sampling import SamplingTracker, SamplingTrackerConfig

    clip = _first_frames(builtin_clips(["wave_and_wave_back"])[0], 10)
    config, sim = SamplingTrackerConfig(samples=8, elites=2), SimConfig(num_worlds=1, cpu_solver="mujoco", solver=SolverConfig(iterations=10))
    on_mujoco = SamplingTracker(config, sim=sim, threads=1)
    batched = SamplingTracker(config, sim=sim, engine="simulation", clips_at_once=2)
    reference = np.moveaxis(clip.joint_angles, 0, 1)[None, 1:].astype(np.float64)
    try:
        ends = []
        for tracker in (on_mujoco, batched):
            _, physics, _, forces = tracker.engine.advance(tracker.first_state(clip), reference, contact_forces=True)
            ends.append((tracker.engine.coordinates(physics[0, -1]), forces.ground_force_w[0, -1]))
        (c_mujoco, ground_mujoco), (c_batched, ground_batched) = ends
        assert np.abs(c_mujoco.root_pos_w - c_batched.root_pos_w).max() < 1e-4  # float32 there, float64 here
        assert np.abs(c_mujoco.joint_angles - c_batched.joint_angles).max() < 1e-3
        assert np.abs(c_mujoco.root_lin_vel_w - c_batched.root_lin_vel_w).max() < 1e-2
        assert np.abs(ground_mujoco.sum((0, 1)) - ground_batched.sum((0, 1))).max() < 0.01 * np.abs(ground_mujoco).sum()
        # States left on the device, and warm starts kept mid-rollout, as advance gives them.
        batch = batched.first_state(clip).take([0, 0])
        wiggled = reference.repeat(2, 0) + np.random.default_rng(1).normal(0.0, 0.05, (2, *reference.shape[1:]))
        on_device, warmstart = batched.engine.rollout_on_device(batch, wiggled, warmstart_after=3)
        middle, _, _ = batched.engine.advance(batch, wiggled[:, :3])
        assert np.array_equal(on_device.cpu().numpy(), batched.engine.rollout(batch, wiggled))
        assert np.array_equal(warmstart.cpu().numpy(), middle.warmstart)
        result = batched.track(clip)
        _, replay, _ = batched.engine.advance(batched.first_state(clip), result.pd_targets[None])
        assert np.array_equal(replay[0], result.physics[1:])
        assert abs(result.cost.sum() - on_mujoco.track(clip).cost.sum()) < 0.1 * result.cost.sum()
        # Two clips in one batch of worlds: each gets what it gets alone.
        shorter = _first_frames(clip, 7)
        together = dict(batched.track_many([(clip, None), (shorter, 1)]))
        assert np.array_equal(together[0].pd_targets, result.pd_targets)
        assert np.array_equal(together[1].pd_targets, batched.track(shorter, seed=1).pd_targets)
    finally:
        on_mujoco.close()
    with pytest.raises(ValueError, match="runs on the CPU"):
        SamplingTracker(config, device="cuda", engine="mujoco")


def test_searches_batched_together_give_what_each_gives_alone(tracker):
    """Clips of different lengths, seeds and a backtracking search, stepped in one batch per window."""
    from tasks.tracking.sampling import SamplingTracker

    attempts = [(_first_frames(builtin_clips(["high_five"])[0], 23), None), (_first_frames(builtin_clips(["wave_and_wave_back"])[0], 14), 5)]
    config = dataclasses.replace(tracker.config, samples=16, backtrack_windows=2, failure_distance_m=0.05)
    batched = SamplingTracker(config, threads=2, clips_at_once=2)
    try:
        alone = [batched.track(clip, seed=seed) for clip, seed in attempts]
        progress = []
        together = dict(batched.track_many(attempts, progress=progress.append))
    finally:
        batched.close()
    assert alone[0].backtracks > 0 and sum(progress) == 22 + 13
    for index, result in enumerate(alone):
        for name in ("pd_targets", "physics", "joint_torque", "cost"):
            assert np.array_equal(getattr(together[index], name), getattr(result, name)), (index, name)
        assert np.array_equal(together[index].contact_forces.ground_force_w, result.contact_forces.ground_force_w)
    with pytest.raises(ValueError, match="at least 2 frames"):
        next(tracker.track_many([(_first_frames(attempts[0][0], 1), None)]))


def test_a_seed_reproduces_the_search(tracker):
    from tasks.tracking.sampling import SamplingTracker

    clip = _first_frames(builtin_clips(["high_five"])[0], 20)
    first = tracker.track(clip)
    again = tracker.track(clip)
    assert np.array_equal(first.pd_targets, again.pd_targets)
    other = SamplingTracker(dataclasses.replace(tracker.config, seed=4), threads=1)
    try:
        assert not np.array_equal(other.track(clip).pd_targets, first.pd_targets)
    finally:
        other.close()


def test_track_command_writes_rollouts_that_eval_scores_and_resumes(tmp_path):
    """`physreaction track` -> rollout files with their PD targets -> `eval tracker --rollouts`."""
    import json

    from reaction.motion.clip import InteractionClip
    from tools.cli import main

    clip = _first_frames(builtin_clips(["wave_and_wave_back"])[0], 12)
    clip.save(tmp_path / "clips" / f"{clip.name}.npz")
    out = tmp_path / "tracked"
    assert main(["track", "--motions", str(tmp_path / "clips"), "--samples", "8", "--sampling.elites", "2", "--threads", "1", "--out", str(out)]) == 0
    rollout = out / "wave_and_wave_back_tracked.npz"
    extras = InteractionClip.load_extra_arrays(rollout)
    assert extras["pd_targets"].shape == (2, 11, NUM_DOFS) and InteractionClip.load(rollout).num_frames == 12
    report = json.loads((out / "track_report.json").read_text())
    assert report["clips"]["wave_and_wave_back@seed0"]["success"]
    assert report["last_run"]["clips"] == 1 and report["last_run"]["clips_per_minute"] > 0
    assert main(["eval", "tracker", "--rollouts", str(out), "--motions", str(tmp_path / "clips"), "--out", str(tmp_path / "eval.json")]) == 0
    assert json.loads((tmp_path / "eval.json").read_text())["success_rate"] == 1.0

    # Rerunning after a kill keeps what was tracked with the same settings and redoes the rest.
    written = rollout.stat().st_mtime_ns
    assert main(["track", "--motions", str(tmp_path / "clips"), "--samples", "8", "--sampling.elites", "2", "--threads", "1", "--out", str(out)]) == 0
    assert rollout.stat().st_mtime_ns == written
    assert main(["track", "--motions", str(tmp_path / "clips"), "--samples", "8", "--sampling.elites", "1", "--threads", "1", "--out", str(out)]) == 0
    assert rollout.stat().st_mtime_ns != written and InteractionClip.load(rollout).metadata["sampling"]["elites"] == 1


def test_bench_commands_write_their_json(tmp_path):
    import json

    from tools.cli import main

    assert main(["bench", "sim", "--worlds", "1", "--seconds", "0.1", "--cpu-solver", "mujoco", "--out", str(tmp_path / "sim.json")]) == 0
    assert json.loads((tmp_path / "sim.json").read_text())["pair_steps_per_s"] > 0
    assert main(["bench", "motion", "--num-envs", "64", "--repeats", "2", "--out", str(tmp_path / "motion.json")]) == 0
    assert json.loads((tmp_path / "motion.json").read_text())["queries_per_s"] > 0


def test_foot_placement_moves_the_swinging_foot_by_the_gain_times_the_capture_point_error():
    """A humanoid 3 cm ahead of its reference mid-step: the hip offsets that its perturbed children
    get move the swinging ankle (forward kinematics at the reference pose) by gain x its capture-point
    error, and leave the planted leg and each parent's unperturbed child as they were."""
    from reaction.humanoid import skeleton as sk
    from tasks.tracking.sampling import SWING_SPEED_M_S, SamplingTracker, SamplingTrackerConfig, _Search

    gain, samples = 0.8, 4
    tracker = SamplingTracker(SamplingTrackerConfig(samples=samples, elites=2, foot_placement_gain=gain), threads=1)
    try:
        clip = builtin_clips(["approach_handshake"])[0]
        ankles = [sk.body_index("L_Ankle"), sk.body_index("R_Ankle")]
        speed = np.linalg.norm(clip.body_lin_vel_w[0][:, ankles, :2], axis=-1)  # (T, foot), the actor's
        swinging = (speed > SWING_SPEED_M_S[1]) & (speed[:, ::-1] < SWING_SPEED_M_S[0])
        frame = int(np.flatnonzero(swinging.any(-1))[0]) - 1  # the step aimed at is mid-swing
        foot = int(swinging[frame + 1].argmax())
        shift = np.array([[0.03, 0.0, 0.0], [0.0, 0.0, 0.0]])
        state = tracker.engine.initial_state(
            clip.root_pos_w[:, frame] + shift, clip.root_quat_w[:, frame], clip.joint_angles[:, frame],
            clip.body_lin_vel_w[:, frame, 0], clip.body_ang_vel_w[:, frame, 0], clip.joint_velocities[:, frame],
        )  # fmt: skip
        search = _Search(index=0, clip=clip, rng=np.random.default_rng(0), base_targets=np.zeros(0), first=state,
                         elites=state.take([0, 0]), elite_plans=np.zeros(0), given_up=np.zeros(2, dtype=bool), start_time=0.0, frame=frame)  # fmt: skip
        parents = np.arange(samples)[None] % 2
        target_frames = frame + 1 + np.arange(3)[None]
        offsets = tracker._foot_placement_offsets([search], state.take([0] * samples), target_frames, np.ones((1, 3), dtype=bool), parents)
        assert offsets.shape == (1, samples, 3, 2, NUM_DOFS)
        assert not offsets[0, :2].any(), "each parent's unperturbed child keeps its plan"
        assert not offsets[0, :, :, 1].any(), "the reactor is on its reference"
        coordinates = tracker.engine.coordinates(state.physics)
        omega = np.sqrt(9.81 / clip.root_pos_w[0, frame, 2])
        capture_error = (coordinates.root_pos_w[0, 0] - clip.root_pos_w[0, frame]) + (coordinates.root_lin_vel_w[0, 0] - clip.body_lin_vel_w[0, frame, 0]) / omega
        kinematics = tracker.kinematics[0]
        pose = [torch.from_numpy(getattr(clip, name)[0, frame]).double() for name in ("root_pos_w", "root_quat_w", "joint_angles")]
        before, _ = kinematics.forward(*pose)
        after, _ = kinematics.forward(pose[0], pose[1], pose[2] + torch.from_numpy(offsets[0, 2, 0, 0]))
        moved = (after - before).numpy()
        np.testing.assert_allclose(moved[ankles[foot], :2], gain * capture_error[:2], atol=0.15 * gain * np.abs(capture_error[:2]).max())
        planted_hip = sk.dof_slice(("L_Hip", "R_Hip")[1 - foot])
        assert not offsets[0, :, 0, 0, planted_hip].any(), "the planted leg keeps its targets"
    finally:
        tracker.close()


def test_equalities_switched_per_step_roll_out_as_they_advance_and_a_hand_grip_holds():
    """``eq_active`` per control step: MuJoCo's rollout and the step-by-step advance give the same
    states, and the probe's hand grip, switched on a quarter metre before high_five's hands meet,
    pulls that pair of hands together."""
    from benchmarks.hand_grip_probe import grip_rollout, hand_pair_distance
    from reaction.humanoid.kinematics import HumanoidKinematics

    clip = builtin_clips(["high_five"])[0]
    distance = hand_pair_distance(clip.body_pos_w)  # (T, 4)
    closest, pair = np.unravel_index(distance.argmin(), distance.shape)
    frame = int(np.flatnonzero(distance[:closest, pair] > 0.25)[-1])  # the hands still a quarter metre apart
    holds = np.zeros_like(distance, dtype=bool)
    holds[:, pair] = True
    steps = 20
    ends = {}
    for grip in (False, True):
        engine = grip_rollout(holds if grip else None, threads=1)
        try:
            start = engine.initial_state(
                clip.root_pos_w[:, frame], clip.root_quat_w[:, frame], clip.joint_angles[:, frame],
                clip.body_lin_vel_w[:, frame, 0], clip.body_ang_vel_w[:, frame, 0], clip.joint_velocities[:, frame],
            )  # fmt: skip
            targets = np.moveaxis(clip.joint_angles[:, frame + 1 : frame + 1 + steps], 0, 1)[None]
            rolled = engine.rollout(start, targets)
            _, advanced, _ = engine.advance(start, targets)
            assert np.array_equal(rolled, advanced)
            c = engine.coordinates(rolled[0, -1])
            body_pos, _ = HumanoidKinematics().forward(*(torch.from_numpy(a) for a in (c.root_pos_w, c.root_quat_w, c.joint_angles)))  # (2, 24, 3)
            ends[grip] = hand_pair_distance(body_pos.numpy()[:, None])[0, pair]
        finally:
            engine.close()
    # 0.31 m apart at the start; after 0.67 s about 0.07 m held (a soft constraint against the arms'
    # PD), 0.18 m free.
    assert ends[True] < 0.1 and ends[False] > 2 * ends[True], ends
