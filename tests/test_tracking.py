"""The tracking task: pure terms against hand-computed values, the environment, PPO and checkpoints."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from reaction.humanoid import NUM_BODIES, NUM_DOFS
from reaction.humanoid.skeleton import dof_slice
from reaction.math import device_indices, quat_from_axis_angle
from reaction.motion import MotionDataError
from reaction.motion.library import MotionLibrary
from reaction.motion.procedural import builtin_clips
from tasks.tracking import terms
from tasks.tracking.config import TrackingTaskConfig, make_tracking_env_config


def _standing(n=2):
    pos = torch.zeros(n, NUM_BODIES, 3)
    pos[..., 2] = torch.linspace(0.1, 1.6, NUM_BODIES)
    quat = torch.zeros(n, NUM_BODIES, 4)
    quat[..., 3] = 1.0
    return pos, quat, torch.zeros(n, NUM_BODIES, 3), torch.zeros(n, NUM_BODIES, 3)


def test_observation_sizes_and_heading_invariance():
    pos, quat, lin, ang = _standing()
    assert terms.SELF_OBS_DIM == 358 and terms.GOAL_OBS_DIM == 576
    self_obs = terms.self_observation(pos, quat, lin, ang)
    goal = terms.goal_observation(pos, quat, lin, ang, pos + 0.1, quat, lin, ang)
    assert self_obs.shape == (2, 358) and goal.shape == (2, 576)
    # Turning and moving the whole scene changes nothing the policy sees.
    yaw = quat_from_axis_angle(torch.tensor([0.0, 0.0, 1.1])).expand(2, NUM_BODIES, 4)
    from reaction.math import quat_apply, quat_mul

    moved = quat_apply(yaw, pos) + torch.tensor([3.0, -2.0, 0.0])
    turned = quat_mul(yaw, quat)
    ref_moved = quat_apply(yaw, pos + 0.1) + torch.tensor([3.0, -2.0, 0.0])
    assert torch.allclose(terms.self_observation(moved, turned, lin, ang), self_obs, atol=1e-5)
    assert torch.allclose(terms.goal_observation(moved, turned, lin, ang, ref_moved, turned, lin, ang), goal, atol=1e-5)


def test_reward_terms_match_hand_computed_values():
    pos, quat, lin, ang = _standing(1)
    offset = pos.clone()
    offset[0, 3] += torch.tensor([0.1, 0.0, 0.0])  # one body 10 cm off in x: 0.01 m^2 over 3 components, 24 bodies
    assert terms.body_position_reward(pos, offset, k=100.0).item() == pytest.approx(math.exp(-100 * 0.01 / 3 / 24), rel=1e-5)
    rotated = quat.clone()
    rotated[0, 5] = quat_from_axis_angle(torch.tensor([0.0, 0.5, 0.0]))  # one body turned 0.5 rad
    assert terms.body_rotation_reward(quat, rotated, k=10.0).item() == pytest.approx(math.exp(-10 * 0.25 / 24), rel=1e-4)
    fast = lin.clone()
    fast[0, :, 0] = 2.0  # every body 2 m/s off in x: squared error 4 over 3 components
    assert terms.velocity_reward(lin, fast, k=0.1).item() == pytest.approx(math.exp(-0.4 / 3), rel=1e-6)
    torque = torch.full((1, NUM_DOFS), 10.0)
    velocity = torch.full((1, NUM_DOFS), -0.5)
    assert terms.power_penalty(torque, velocity).item() == pytest.approx(69 * 5.0)
    # No power penalty during an episode's first steps, the full one after them.
    steps = torch.tensor([0, 3, 4])
    skipped = terms.power_penalty(torque.expand(3, -1), velocity.expand(3, -1), steps, skip_steps=3)
    assert skipped.tolist() == pytest.approx([0.0, 0.0, 69 * 5.0])


def test_root_relative_position_reward_ignores_where_the_pair_stands_and_faces():
    pos, quat, _, _ = _standing(1)
    from reaction.math import quat_apply, quat_mul

    yaw = quat_from_axis_angle(torch.tensor([0.0, 0.0, 0.9])).expand(1, NUM_BODIES, 4)
    moved = quat_apply(yaw, pos) + torch.tensor([0.4, -0.3, 0.0])  # the whole humanoid drifted and turned
    turned = quat_mul(yaw, quat)
    assert terms.body_local_position_reward(moved, turned, pos, quat, k=100.0).item() == pytest.approx(1.0, abs=1e-5)
    assert terms.body_position_reward(moved, pos, k=100.0).item() < 0.01  # the world-frame term has no gradient left
    bent = pos.clone()
    bent[0, 20] += torch.tensor([0.1, 0.0, 0.0])  # one hand 10 cm off: 0.01 m^2 over 3 components, 24 bodies
    assert terms.body_local_position_reward(bent, quat, pos, quat, k=100.0).item() == pytest.approx(math.exp(-100 * 0.01 / 3 / 24), rel=1e-5)


def test_termination_fires_past_the_threshold_but_ignores_the_feet():
    pos, *_ = _standing(1)
    ref = pos.clone()
    ref[0, 13, 0] += 0.49  # head 49 cm off
    assert not terms.far_from_reference(pos, ref, 0.5).item()
    ref[0, 13, 0] += 0.02  # 51 cm
    assert terms.far_from_reference(pos, ref, 0.5).item()
    feet_only = pos.clone()
    feet_only[0, [3, 4, 7, 8], 0] += 1.0  # ankles and toes are excepted
    assert not terms.far_from_reference(pos, feet_only, 0.5).item()


def test_device_indices_are_made_once_and_serve_autograd_after_inference_mode():
    with torch.inference_mode():
        first = device_indices((0, 2, 5), torch.device("cpu"))  # as a rollout would first make it
    assert device_indices((0, 2, 5), torch.device("cpu")) is first
    assert first.tolist() == [0, 2, 5] and not first.is_inference()
    values = torch.arange(8.0, requires_grad=True)
    values[first].sum().backward()  # indexing saves the index for backward
    assert values.grad.tolist() == [1.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0]


# ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def env():
    from envs.paired_env import PairedMotionEnv

    library = MotionLibrary(builtin_clips(["high_five", "push_and_step_back"]))
    return PairedMotionEnv(make_tracking_env_config(TrackingTaskConfig(num_worlds=2)), library)


def test_reset_puts_both_partners_exactly_in_the_reference_state(env):
    env.start_clips(torch.tensor([0, 1]), torch.tensor([1.0, 2.0]))
    ref = env.reference(0)
    assert torch.allclose(env.body_pos_w, ref.body_pos_w, atol=1e-5)
    assert torch.allclose(env.sim.joint_angles, ref.joint_angles, atol=1e-6)
    assert torch.allclose(env.body_lin_vel_w[:, :, 0], ref.body_lin_vel_w[:, :, 0], atol=1e-4)
    obs = env.observations()["policy"]
    assert obs.shape == (2, 2, 934)
    # At the reference state the goal's position differences are zero.
    goal = obs[..., 358:].reshape(2, 2, NUM_BODIES, 24)
    assert goal[..., :3].abs().max() < 0.15  # next frame is 1/30 s ahead


def test_advance_then_observations_equals_step_and_times_the_physics(env):
    """The demo job's step (no rewards or terminations) leads to the training step's state and
    observations, and its physics timer counts the steps inside only."""
    actions = 0.3 * torch.randn(2, 2, NUM_DOFS, generator=torch.Generator().manual_seed(5))
    results = []
    for use_step in (True, False):
        env.start_clips(torch.tensor([0, 1]), torch.tensor([0.5, 1.0]))
        with env.sim.time_physics() as physics:
            for _ in range(2):
                if use_step:
                    observations = env.step(actions, auto_reset=False)[0]
                else:
                    env.advance(actions)
                    observations = env.observations()
        results.append((observations["policy"], env.sim.body_pose_w.clone(), env.clip_time.clone()))
        assert physics.steps == 2 and physics.seconds() > 0
    for stepped, advanced in zip(*results):
        assert torch.equal(stepped, advanced)
    env.sim.step()  # outside time_physics: not counted
    assert physics.steps == 2
    with env.sim.time_physics(), pytest.raises(ValueError, match="already active"):
        with env.sim.time_physics():
            pass


def test_reference_state_initialisation_skips_frames_where_the_partners_overlap(env):
    overlap = env.reference_partner_overlap()  # (frames,) m
    limit = env.config.max_start_overlap_m
    assert int((overlap > limit).sum()) == 1  # the push's hands on the shoulders (the high five and the handshake only touch)
    clip_ids = torch.arange(env.library.num_clips).repeat_interleave(500)
    times = env.library.sample_times(clip_ids, generator=torch.Generator().manual_seed(0))
    frames = env.library.clip_start[clip_ids] + (times * env.library.clip_fps[clip_ids]).round().long()
    assert (overlap[frames] <= limit).all()
    assert len(set(frames.tolist())) > 150  # still spread over the clips


def test_zero_residual_targets_are_the_reference_plus_its_torque_feedforward(env):
    from reaction.sim.inverse_dynamics import reference_pd_feedforward
    from reaction.sim.mujoco_rollout import MujocoRollout

    assert env.config.torque_feedforward == 1.0 and env.config.velocity_feedforward == 1.0  # the task's defaults
    env.start_clips(torch.tensor([0, 1]), torch.tensor([1.0, 2.0]))  # frames 30 and 60
    env.step(torch.zeros(2, 2, NUM_DOFS), auto_reset=False)
    engine = MujocoRollout(dataclasses.replace(env.config.sim, num_worlds=1, device="cpu", cpu_solver="mujoco"), threads=1)
    try:
        for world, (clip, frame) in enumerate(zip(env.library.clips, (31, 61))):
            offsets = reference_pd_feedforward(engine, clip)[frame]  # (2, 69)
            expected = torch.as_tensor(clip.joint_angles[:, frame] + offsets, dtype=torch.float32)
            assert torch.allclose(env.sim.pd_target[world], expected, atol=1e-4)
            assert np.abs(offsets[:, dof_slice("L_Knee")]).max() > 0.005  # the knees take real torque: not a no-op
    finally:
        engine.close()
    # A checkpoint trained before the feed-forward existed keeps acting without it.
    legacy = {k: v for k, v in dataclasses.asdict(TrackingTaskConfig()).items() if not k.endswith("feedforward")}
    assert TrackingTaskConfig.from_dict(legacy).torque_feedforward == 0.0
    assert TrackingTaskConfig.from_dict(dataclasses.asdict(TrackingTaskConfig())).velocity_feedforward == 1.0


def test_reset_lifts_a_reference_pose_that_sinks_into_the_ground(env):
    from reaction.humanoid.geometry import collision_points_b, lowest_point_z

    def sunk(clip, depth=0.04):  # the actor 4 cm in the floor, as noisy mocap can be
        shifted = dataclasses.replace(clip, root_pos_w=clip.root_pos_w.copy(), body_pos_w=clip.body_pos_w.copy())
        shifted.root_pos_w[0, :, 2] -= depth
        shifted.body_pos_w[0, :, :, 2] -= depth
        return shifted

    original = env.library
    env.library = MotionLibrary([sunk(c) for c in builtin_clips(["high_five", "push_and_step_back"])])
    try:
        env.start_clips(torch.tensor([0, 1]), torch.tensor([1.0, 2.0]))
        ref = env.reference(0)
        points, radius = collision_points_b()
        assert lowest_point_z(ref.body_pos_w, ref.body_quat_w, points, radius)[:, 0].max() < -0.03
        assert torch.allclose(lowest_point_z(env.body_pos_w, env.body_quat_w, points, radius), torch.zeros(2, 2), atol=1e-4)
        lift = env.body_pos_w[..., 0, 2] - ref.body_pos_w[..., 0, 2]
        assert torch.allclose(lift[:, 0], torch.full((2,), 0.04), atol=1e-4) and lift[:, 1].abs().max() < 1e-5
        assert torch.allclose(env.sim.joint_angles, ref.joint_angles, atol=1e-6)  # the pose itself is the reference
    finally:
        env.library = original


def test_nan_in_one_world_resets_that_world_only_and_is_counted(env):
    env.start_clips(torch.tensor([0, 1]))
    before = int(env.nan_resets)
    env.sim.joint_q[1, 0, 7] = float("nan")  # poison world 1's physics
    env.sim.body_pose_w[1, 0, 3, 0] = float("nan")
    obs, reward, done, time_out, log = env.step(torch.zeros(2, 2, NUM_DOFS))
    assert done.tolist() == [False, True]
    assert int(env.nan_resets) == before + 1
    assert torch.isfinite(obs["policy"]).all() and torch.isfinite(reward).all()
    assert torch.isfinite(env.sim.body_pose_w).all()


def test_start_times_follow_failures_per_time_bin_and_old_failures_fade(env):
    library = env.library
    failures = torch.zeros(library.num_bins)
    hard_bin = int(library.clip_first_bin[1]) + 2  # seconds 2-3 of the second clip
    failures[hard_bin] = 5.0
    clip_ids, times = library.sample_starts(4000, failures, uniform_fraction=0.1, generator=torch.Generator().manual_seed(0))
    in_hard_bin = (library.time_bins(clip_ids, times) == hard_bin).float().mean()
    assert 0.85 < float(in_hard_bin) < 0.95  # 90% from the failing bin, plus its share of the uniform 10%
    assert ((times >= 2.0) & (times < 3.0))[clip_ids == 1].float().mean() > 0.85
    # With no failures recorded every allowed frame is equally likely: both clips, all over.
    clip_ids, times = library.sample_starts(4000, torch.zeros(library.num_bins), generator=torch.Generator().manual_seed(1))
    assert set(clip_ids.tolist()) == {0, 1} and float(times.max()) > 3.0
    env.start_clips(torch.tensor([0, 1]))
    env.bin_failures.fill_(10.0)
    env.step(torch.zeros(2, 2, NUM_DOFS))  # from the reference state nobody fails in one step
    decay = env.config.hard_motion_decay
    assert 0.0 < decay < 1.0
    assert torch.allclose(env.bin_failures, torch.full((library.num_bins,), 10.0 * decay))


def test_two_ppo_iterations_and_the_checkpoint_reloads_to_the_same_actions(tmp_path):
    from tasks.tracking.policy import load_policy
    from tools.tracker import EvalTrackerArgs, TrainTrackerArgs, run_eval_tracker, run_train_tracker

    args = TrainTrackerArgs(num_envs=4, max_iterations=2, out=tmp_path / "run")
    args.ppo.num_steps_per_env = 4
    args.ppo.hidden_dims = (32, 32)
    assert run_train_tracker(args) == 0
    assert (tmp_path / "run" / "tracker.pt").is_file() and (tmp_path / "run" / "scalars.jsonl").stat().st_size > 0
    from envs.rsl_rl_env import read_scalars

    kl = read_scalars(tmp_path / "run")["Loss/kl"]  # what the adaptive schedule steers by, logged per update
    assert [step for step, _ in kl] == [0, 1] and all(value > 0 for _, value in kl)
    obs = {"policy": torch.randn(5, 934)}
    from tensordict import TensorDict

    obs = TensorDict(obs, batch_size=[5])
    full, _ = load_policy(tmp_path / "run" / "model_final.pt", obs, torch.device("cpu"))
    small, _ = load_policy(tmp_path / "run" / "tracker.pt", obs, torch.device("cpu"))
    assert torch.allclose(full(obs), small(obs), atol=2e-2)  # the export is half precision
    assert torch.equal(small(obs), small(obs))  # deterministic actions

    # Resuming continues the iteration count; a different config is refused.
    resumed = TrainTrackerArgs(num_envs=4, max_iterations=1, out=tmp_path / "run2", resume=tmp_path / "run" / "model_final.pt")
    resumed.ppo.num_steps_per_env = 4
    resumed.ppo.hidden_dims = (32, 32)
    resumed.ppo.save_interval = 7  # how often to save is not part of the experiment
    resumed.ppo.learning_rate, resumed.ppo.schedule = 3e-4, "fixed"  # nor is the step size: recorded, applied
    assert run_train_tracker(resumed) == 0
    saved = torch.load(tmp_path / "run2" / "model_final.pt", weights_only=True)
    assert saved["infos"]["ppo"]["learning_rate"] == 3e-4 and saved["optimizer_state_dict"]["param_groups"][0]["lr"] == 3e-4
    assert saved["infos"]["ppo_history"] == [{"until_iteration": 2, "learning_rate": 1e-3, "schedule": "adaptive", "desired_kl": 0.01}]
    # ... also from the small export that gets committed (actor and critic, no optimizer state):
    # its fresh Adam moments fill over iterations at rate 0 that leave the weights as exported,
    # then the steps start at the rate the export ended with.
    export = torch.load(tmp_path / "run" / "tracker.pt", weights_only=True)
    assert export["final_learning_rate"] == torch.load(tmp_path / "run" / "model_final.pt", weights_only=True)["optimizer_state_dict"]["param_groups"][0]["lr"]
    warm_up_only = dataclasses.replace(resumed, out=tmp_path / "run5", resume=tmp_path / "run" / "tracker.pt", max_iterations=0, ppo=args.ppo)
    assert run_train_tracker(warm_up_only) == 0
    warmed = torch.load(tmp_path / "run5" / "model_final.pt", weights_only=True)
    for name, weights in export["actor_state_dict"].items():  # the observation statistics go on
        assert "normalizer" in name or torch.equal(warmed["actor_state_dict"][name].to(weights.dtype), weights), name
    assert warmed["optimizer_state_dict"]["state"][0]["step"] == 2 * args.ppo.num_learning_epochs * args.ppo.num_mini_batches
    assert warmed["optimizer_state_dict"]["param_groups"][0]["lr"] == export["final_learning_rate"]
    from_export = dataclasses.replace(resumed, out=tmp_path / "run4", resume=tmp_path / "run" / "tracker.pt")
    assert run_train_tracker(from_export) == 0
    summary = json.loads((tmp_path / "run4" / "train_summary.json").read_text())
    assert summary["iterations_total"] == 5 and summary["warm_up_iterations"] == 2  # 2 trained, 2 at rate 0, 1 more
    other = TrainTrackerArgs(num_envs=4, max_iterations=1, out=tmp_path / "run3", resume=tmp_path / "run" / "model_final.pt")
    with pytest.raises(ValueError, match="another ppo config"):
        run_train_tracker(other)
    result = run_eval_tracker(EvalTrackerArgs(checkpoint=tmp_path / "run" / "tracker.pt", builtin=True))
    assert result["clips"] == 4 and 0.0 <= result["success_rate"] <= 1.0 and result["g_mpjpe_mm"] > 0
    assert result["successful_only"]["humanoids"] == round(8 * result["success_rate_per_person"])
    for clip in result["per_clip"]:  # a clip tracked to its end counts its whole length
        assert 0.0 < clip["tracked_fraction"] <= 1.0 + 1e-6
        assert not clip["success"] or clip["tracked_fraction"] == pytest.approx(1.0)

    # The demo simulates both partners with a checkpoint and shows the reference as a ghost.
    from tools.cli import main

    assert main(["demo", "--interaction", "high_five", "--out", str(tmp_path / "demo"), "--checkpoint", str(tmp_path / "run" / "tracker.pt")]) == 0

    metrics = json.loads((tmp_path / "demo" / "metrics.json").read_text())
    assert metrics["mode"] == "tracked-simulation" and metrics["tracking"]["clips"] == 1
    from pxr import Usd

    stage = Usd.Stage.Open(str(tmp_path / "demo" / "high_five.usd"))
    assert stage.GetPrimAtPath("/World/Reference/Actor/Head").IsValid()


def test_bad_tracker_inputs_give_clear_errors(tmp_path):
    from tasks.tracking.clips import load_clips
    from tasks.tracking.policy import load_policy

    (tmp_path / "empty").mkdir()
    with pytest.raises(MotionDataError, match="no clip files"):
        load_clips((tmp_path / "empty",), builtin=False)
    short = builtin_clips(["high_five"])[0]
    from reaction.motion.clip import InteractionClip

    tiny = InteractionClip.from_joint_angles(short.root_pos_w[:, :2], short.root_quat_w[:, :2], short.joint_angles[:, :2], name="tiny")
    tiny.save(tmp_path / "tiny.npz")
    with pytest.raises(MotionDataError, match="shorter than the observation horizon"):
        load_clips((tmp_path / "tiny.npz",), builtin=False)
    fast = InteractionClip.from_joint_angles(short.root_pos_w, short.root_quat_w, short.joint_angles, fps=60.0, name="fast")
    fast.save(tmp_path / "fast.npz")
    with pytest.raises(MotionDataError, match="60 fps"):
        load_clips((tmp_path / "fast.npz",), builtin=False)
    torch.save({"actor_state_dict": {}, "infos": {"format": "something-else"}}, tmp_path / "foreign.pt")
    with pytest.raises(ValueError, match="not a PhysReaction tracker checkpoint"):
        load_policy(tmp_path / "foreign.pt", None, torch.device("cpu"))


def test_tracking_metrics_follow_phc_definitions():
    from reaction.metrics.tracking import tracking_metrics

    T, N = 5, 2
    ref = torch.zeros(T, N, NUM_BODIES, 3)
    ref[..., 2] = torch.linspace(0.0, 1.5, NUM_BODIES)
    sim = ref.clone()
    sim[:, 0, :, 0] += 0.03  # sequence 0: every body 3 cm off, always (root-relative error zero)
    sim[3, 1, :, 0] += 0.6  # sequence 1: one frame 60 cm off -> fails (mean distance > 0.5 m)
    valid = torch.ones(T, N, dtype=torch.bool)
    metrics = tracking_metrics(sim, ref, valid)
    assert metrics["success"].tolist() == [True, False]
    assert metrics["tracked_s"].tolist() == pytest.approx([5 / 30, 3 / 30])  # all 5 frames; frames 0-2 before the failure
    assert metrics["g_mpjpe_mm"][0].item() == pytest.approx(30.0, rel=1e-4)
    assert metrics["mpjpe_mm"][0].item() == pytest.approx(0.0, abs=1e-3)
    assert metrics["velocity_error_mm"][0].item() == pytest.approx(0.0, abs=1e-3)
    # Sequence 1 jumps 0.6 m out and back: velocity error 600 mm in 2 of 4 frame pairs.
    assert metrics["velocity_error_mm"][1].item() == pytest.approx(300.0, rel=1e-4)
    # Frames past a sequence's end do not count.
    valid[3:, 1] = False
    assert tracking_metrics(sim, ref, valid)["success"].tolist() == [True, True]


def test_two_rank_training_on_the_cpu_saves_one_checkpoint_that_evaluates(tmp_path):
    """torchrun with two CPU ranks (gloo): both build their own simulation, rank 0 alone logs and saves."""
    import subprocess
    import sys

    from tools.tracker import EvalTrackerArgs, run_eval_tracker

    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", "-m", "tools.cli",
               "train", "tracker", "--num-envs", "4", "--max-iterations", "2", "--device", "cpu", "--out", str(tmp_path / "run"),
               "--ppo.num-steps-per-env", "4", "--ppo.hidden-dims", "32", "32"]  # fmt: skip
    finished = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert finished.returncode == 0, finished.stderr[-3000:]
    summary = json.loads((tmp_path / "run" / "train_summary.json").read_text())
    assert summary["world_size"] == 2 and summary["env_steps"] == 2 * 2 * 4 * 4  # ranks x iterations x steps x envs
    assert len(list((tmp_path / "run").glob("events.out.tfevents.*"))) == 1  # one writer: rank 0
    result = run_eval_tracker(EvalTrackerArgs(checkpoint=tmp_path / "run" / "tracker.pt", builtin=True))
    assert result["clips"] == 4 and result["g_mpjpe_mm"] > 0


def test_training_curve_summary_reads_a_killed_runs_scalars(tmp_path):
    from tools.curve import PlotTrainingArgs, read_scalars, run_plot_training, steady_steps_per_s

    lines = []
    for iteration in range(10):
        lines.append({"tag": "Train/mean_reward", "value": float(iteration), "step": iteration})
        lines.append({"tag": "Train/mean_episode_length", "value": 10.0 + iteration, "step": iteration})
        lines.append({"tag": "Perf/total_fps", "value": 10.0 if iteration < 3 else 100.0 + iteration, "step": iteration})
    lines.append({"tag": "Train/mean_reward", "value": 99.0, "step": 9})  # a resumed run repeats a step: later wins
    text = "\n".join(json.dumps(line) for line in lines) + '\n{"tag": "Train/mean_rew'  # killed mid-write
    (tmp_path / "scalars.jsonl").write_text(text)
    summary = run_plot_training(PlotTrainingArgs(runs=(tmp_path,), out=tmp_path / "curve.png", json=tmp_path / "curve.json"))
    assert summary["last_iteration"] == 9 and summary["max_mean_reward"] == 99.0
    assert [p["iteration"] for p in summary["mean_reward"]] == [0, 2, 5, 9]
    assert summary["env_steps_per_s_median"] == 106.0  # warm-up iterations 0-2 left out
    assert steady_steps_per_s(read_scalars(tmp_path), since_iteration=5) == 109.0  # resumed at 5: 5-7 left out, upper median of 108, 109
    assert (tmp_path / "curve.png").stat().st_size > 1000 and json.loads((tmp_path / "curve.json").read_text()) == summary

    # Two runs in one figure: the summary is keyed by directory name; equal names cannot be told apart.
    other = tmp_path / "variant"
    other.mkdir()
    (other / "scalars.jsonl").write_text("\n".join(json.dumps(line) for line in lines[:12]) + "\n")
    both = run_plot_training(PlotTrainingArgs(runs=(tmp_path, other / "scalars.jsonl"), out=tmp_path / "both.png"))
    assert set(both) == {tmp_path.name, "variant"} and both["variant"]["last_iteration"] == 3
    with pytest.raises(ValueError, match="distinct"):
        run_plot_training(PlotTrainingArgs(runs=(other, other), out=tmp_path / "same.png"))

    (tmp_path / "bad.jsonl").write_text('not json\n{"tag": "a", "value": 1, "step": 0}\n')
    with pytest.raises(ValueError, match="bad.jsonl:1"):
        read_scalars(tmp_path / "bad.jsonl")
