"""Reactor learning on a tiny dataset of simulated demos: the losses, the features, every stage's
training, IGSL, checkpoints and resuming, and the errors for unusable demos."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest
import torch

from reaction.demos import DemoDataError
from reaction.demos.dataset import _folder_checksum
from reaction.learning.losses import info_nce
from tasks.reaction.data import ReactorDataConfig, load_reactor_data
from tasks.reaction.training import (
    FdmConfig,
    IgslConfig,
    PolicyConfig,
    ReactorTrainingConfig,
    VaeConfig,
    cluster_windows,
    load_checkpoint,
    load_reactor_policy,
    train_reactor,
)

VALIDATION = ("high_five",)


def test_info_nce_equals_the_hand_computed_value_for_three_samples():
    prediction = torch.tensor([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0]])
    positive = torch.tensor([[2.0, 0.0], [1.0, 1.0], [0.0, -1.0]])
    extra = torch.tensor([[-1.0, 0.0]])
    tau = 0.07
    unit = lambda v: v / np.linalg.norm(v, axis=-1, keepdims=True)  # noqa: E731
    candidates = unit(np.concatenate([positive.numpy(), extra.numpy()]))
    logits = unit(prediction.numpy()) @ candidates.T / tau
    expected = np.mean([np.log(np.exp(logits[i]).sum()) - logits[i, i] for i in range(3)])
    assert float(info_nce(prediction, positive, extra, tau)) == pytest.approx(expected, rel=1e-5)
    # Without extra negatives the candidates are the positives only.
    logits = logits[:, :3]
    expected = np.mean([np.log(np.exp(logits[i]).sum()) - logits[i, i] for i in range(3)])
    assert float(info_nce(prediction, positive, temperature=tau)) == pytest.approx(expected, rel=1e-5)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    """The built-in interactions tracked by plain reference PD (the sampling tracker with one
    sample and no feed-forward): a few seconds of physically simulated demos of both partners, in
    4 clips."""
    from reaction.motion.procedural import builtin_clips
    from tasks.tracking.demos import DemoJobConfig, generate_demos
    from tasks.tracking.sampling import SamplingTrackerConfig

    folder = tmp_path_factory.mktemp("demos") / "demos"
    config = DemoJobConfig(attempts=1, min_window_s=0.3, margin_s=0.0, shard_steps=200)
    generate_demos(builtin_clips(), folder, config, SamplingTrackerConfig(samples=1, elites=1, torque_feedforward=0.0, velocity_feedforward=0.0), threads=1)
    return folder


def _config(demos, out, steps=200, **changes) -> ReactorTrainingConfig:
    config = ReactorTrainingConfig(
        demos=demos,
        out=out,
        data=ReactorDataConfig(validation_clips=VALIDATION),
        # 300-step VAEs on a few demos: at the default KL weight (1e-5, chosen for millimetre
        # latents on real data) F ranked 39-48% of this test's validation samples first, at 1e-3
        # more than half.
        vae=VaeConfig(steps=steps, batch_size=128, hidden=(128, 128), state_latent=32, action_latent=16, kl_weight=1e-3),
        fdm=FdmConfig(steps=steps, batch_size=128, hidden=(128, 128)),
        policy=PolicyConfig(steps=steps, batch_size=128, hidden=(128, 128), fdm_horizons=(1, 3)),
        igsl=IgslConfig(rounds=1, clusters=2, specialist_steps=steps // 4, distill_steps=steps // 4),
        log_interval=10,
        checkpoint_interval=50,
        validation_batches=1,
    )
    return dataclasses.replace(config, **changes)


class Scalars:
    def __init__(self):
        self.series: dict[str, list[float]] = {}

    def add_scalar(self, tag, value, step):
        self.series.setdefault(tag, []).append(value)


def test_body_velocities_are_the_derivative_of_forward_kinematics():
    from reaction.humanoid.kinematics import HumanoidKinematics
    from reaction.learning.states import body_states
    from reaction.math import quat_from_axis_angle, quat_mul

    generator = torch.Generator().manual_seed(0)
    draw = lambda *shape: torch.randn(*shape, generator=generator, dtype=torch.float64)  # noqa: E731
    kinematics = HumanoidKinematics(dtype=torch.float64)
    pos, quat, angles = draw(4, 3), torch.nn.functional.normalize(draw(4, 4), dim=-1), 0.3 * draw(4, 69)
    lin_vel, ang_vel, rates = draw(4, 3), draw(4, 3), draw(4, 69)
    body_pos, body_vel = body_states(kinematics, pos, quat, lin_vel, ang_vel, angles, rates)
    dt = 1e-6
    later = kinematics.forward(pos + dt * lin_vel, quat_mul(quat_from_axis_angle(dt * ang_vel), quat), angles + dt * rates)[0]
    assert torch.allclose((later - body_pos) / dt, body_vel, atol=1e-4)


def test_features_are_split_by_clip_and_in_the_persons_frames(demos):
    data = load_reactor_data(demos, ReactorDataConfig(validation_clips=VALIDATION))
    train_clips = {data.train.clips[i] for i in data.train.clip_index.tolist()}
    validation_clips = {data.validation.clips[i] for i in data.validation.clip_index.tolist()}
    assert validation_clips == set(VALIDATION) and not train_clips & validation_clips
    positions = data.train.state[..., :72].unflatten(-1, (24, 3))
    assert positions[:, :, 0, :2].abs().max() < 1e-5  # the pelvis is on its frame's vertical axis
    assert positions[:, :, 0, 2].min() > 0.5  # and keeps its height above the ground
    has_next = data.train.steps_left > 0
    sim = data.train.sim_input[has_next]
    assert torch.allclose(sim[..., 144:288], data.train.state[has_next], atol=1e-6)  # the reactor part is its own state
    assert not torch.equal(sim[..., :144], data.train.state[has_next].flip(1))  # the actor is in the reactor's frame


def test_mirrored_features_are_the_features_of_the_mirrored_pose():
    from reaction.humanoid import skeleton as sk
    from reaction.humanoid.kinematics import HumanoidKinematics
    from reaction.learning.states import body_states, human_state, mirror_action, mirror_state

    generator = torch.Generator().manual_seed(1)
    draw = lambda *shape: torch.randn(*shape, generator=generator, dtype=torch.float64)  # noqa: E731
    lower, upper = (torch.from_numpy(limit).double() for limit in (sk.DOF_LOWER_RAD, sk.DOF_UPPER_RAD))
    angles, rates = torch.minimum(torch.maximum(0.4 * draw(4, 69), lower), upper), draw(4, 69)
    yaw = 0.5 * draw(4, 1)
    quat = torch.cat([torch.zeros(4, 2, dtype=torch.float64), torch.sin(yaw / 2), torch.cos(yaw / 2)], dim=-1)
    pos, lin_vel, ang_vel = draw(4, 3), draw(4, 3), draw(4, 3)
    kinematics = HumanoidKinematics(dtype=torch.float64)
    state = human_state(*body_states(kinematics, pos, quat, lin_vel, ang_vel, angles, rates), pos, quat)
    # The same motion mirrored in the world (across its x-z plane): y of vectors negated, and of
    # rotations x and z (axial vectors).
    flip_vector, flip_axial = torch.tensor([1.0, -1.0, 1.0]).double(), torch.tensor([-1.0, 1.0, -1.0]).double()
    quat_mirrored = quat * torch.cat([flip_axial, torch.ones(1).double()])
    mirrored_pose = body_states(kinematics, pos * flip_vector, quat_mirrored, lin_vel * flip_vector, ang_vel * flip_axial,
                                mirror_action(angles), mirror_action(rates))  # fmt: skip
    expected = human_state(*mirrored_pose, pos * flip_vector, quat_mirrored)
    # SMPL's neutral body is symmetric to about a centimetre (14 mm at the head, at rest); a pose
    # mirrored without mirroring its hinges is off by decimetres.
    error = (mirror_state(state) - expected)[:, :72].abs()
    assert error.max() < 0.02 and error.mean() < 0.005
    unmirrored_hinges = body_states(
        kinematics, pos * flip_vector, quat_mirrored, lin_vel * flip_vector, ang_vel * flip_axial, angles, rates
    )
    assert (mirror_state(state) - human_state(*unmirrored_hinges, pos * flip_vector, quat_mirrored))[:, :72].abs().max() > 0.1
    assert torch.equal(mirror_state(mirror_state(state)), state) and torch.equal(mirror_action(mirror_action(angles)), angles)


def test_training_items_enter_twice_once_mirrored(demos):
    from reaction.learning.states import mirror_state

    plain = load_reactor_data(demos, ReactorDataConfig(validation_clips=VALIDATION, mirror=False))
    data = load_reactor_data(demos, ReactorDataConfig(validation_clips=VALIDATION, mirror=True))
    assert data.train.steps == 2 * plain.train.steps and data.validation.steps == plain.validation.steps
    assert not data.validation.mirrored.any() and int(data.train.mirrored.sum()) == plain.train.steps
    assert torch.equal(data.train.state[data.train.mirrored], mirror_state(plain.train.state))
    assert torch.equal(data.train.step_in_item[data.train.mirrored], plain.train.step_in_item)


def test_every_stage_learns_and_the_checkpoint_reloads_to_the_same_actions(demos, tmp_path):
    scalars = Scalars()
    config = _config(demos, tmp_path / "run", steps=300)
    config = dataclasses.replace(config, fdm=dataclasses.replace(config.fdm, steps=1000))
    results = train_reactor(config, log_writer=scalars)

    def falls(tag):
        values = scalars.series[tag]
        return np.mean(values[-5:]) < 0.8 * np.mean(values[:3])

    assert falls("vae/total") and falls("fdm/total") and falls("policy/total")
    assert falls("policy/bc") and falls("policy/fd")
    # F ranks the true next state first among the batch's next states for most validation samples.
    assert results["fdm"]["top1_next_state"] > 0.5, results["fdm"]
    # IGSL: one round with two clusters, members saved for inspection.
    assert len(results["igsl"]["rounds"]) == 1 and results["igsl"]["clusters"] == 2
    clusters = json.loads((config.out / "igsl" / "clusters.json").read_text())
    assert sorted(clusters) == ["0", "1"] and all(members for members in clusters.values())
    # The reactor checkpoint reloads (weights only) to the same actions, and a resumed run keeps
    # every finished stage as it is.
    data = load_reactor_data(demos, config.data)
    inputs = data.validation.sim_input[data.validation.steps_left > 0][:, 0]
    policy, meta = load_reactor_policy(config.out / "reactor.pt")
    assert meta["stage"] == "igsl"
    before = policy(inputs)
    stage_ids = {stage: load_checkpoint(config.out / f"{stage}.pt")["id"] for stage in ("vae", "fdm", "policy", "igsl")}
    train_reactor(config, resume=True)
    assert stage_ids == {stage: load_checkpoint(config.out / f"{stage}.pt")["id"] for stage in stage_ids}
    assert torch.equal(load_reactor_policy(config.out / "reactor.pt")[0](inputs), before)
    with pytest.raises(FileExistsError, match="--resume"):
        train_reactor(config)


def test_a_killed_stage_resumes_to_the_same_weights(demos, tmp_path):
    whole = _config(demos, tmp_path / "whole", steps=120)
    train_reactor(whole, stages=("vae",))

    killed = dataclasses.replace(whole, out=tmp_path / "killed")

    class Killed(Exception):
        pass

    def progress(label, total):
        done = [0]

        def advance(steps):
            done[0] += steps
            if done[0] == 70:  # after the partial checkpoint of step 50
                raise Killed

        return advance

    with pytest.raises(Killed):
        train_reactor(killed, stages=("vae",), progress=progress)
    assert (killed.out / "vae.partial.pt").is_file() and not (killed.out / "vae.pt").exists()
    train_reactor(killed, stages=("vae",), resume=True)
    assert not (killed.out / "vae.partial.pt").exists()
    expected, got = load_checkpoint(whole.out / "vae.pt")["models"], load_checkpoint(killed.out / "vae.pt")["models"]
    for model in expected:
        for name, value in expected[model].items():
            assert torch.equal(value, got[model][name]), (model, name)


def test_ablation_switches_train(demos, tmp_path):
    for name, policy in {"l2": dict(loss="l2"), "no_fdm": dict(fd_weight=0.0), "forecast": dict(fdm_horizons=(5,))}.items():
        config = _config(demos, tmp_path / name, steps=20)
        config = dataclasses.replace(config, policy=dataclasses.replace(config.policy, **policy))
        if name == "l2":
            config = dataclasses.replace(config, fdm=dataclasses.replace(config.fdm, loss="l2"))
        config = dataclasses.replace(config, igsl=dataclasses.replace(config.igsl, rounds=0))
        results = train_reactor(config)
        assert np.isfinite(results["policy"]["action_error_rad"]), name
        if name == "no_fdm":
            assert results["policy"]["loss_fd"] == 0.0  # the switch removes the term
        else:
            assert results["policy"]["loss_fd"] > 0.0


def test_kmeans_assignment_is_deterministic_for_a_seed():
    features = torch.as_tensor(np.random.default_rng(0).normal(size=(40, 8)), dtype=torch.float32)
    assert np.array_equal(cluster_windows(features, 4, seed=3), cluster_windows(features, 4, seed=3))


def test_unusable_demos_give_clear_errors(demos, tmp_path):
    with pytest.raises(DemoDataError, match="no manifest.json"):
        load_reactor_data(tmp_path)
    other = tmp_path / "other_version"
    shutil.copytree(demos, other)
    manifest = json.loads((other / "manifest.json").read_text())
    (other / "manifest.json").write_text(json.dumps({**manifest, "format": "physreaction-demos-0"}))
    with pytest.raises(DemoDataError, match="format"):
        load_reactor_data(other)
    # NaN in a shard whose checksum is made to match: found by the reader, not only by the checksum.
    poisoned = tmp_path / "nan"
    shutil.copytree(demos, poisoned)
    shard = manifest["shards"][0]
    path = poisoned / shard["name"] / "joint_angles.npy"
    array = np.load(path)
    array[3, 1, 5] = np.nan
    np.save(path, array)
    manifest["shards"][0]["sha256"] = _folder_checksum(poisoned / shard["name"])
    (poisoned / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DemoDataError, match="NaN"):
        load_reactor_data(poisoned, ReactorDataConfig(validation_clips=VALIDATION))
    with pytest.raises(DemoDataError, match="not in the demos"):
        load_reactor_data(demos, ReactorDataConfig(validation_clips=("juggling",)))
