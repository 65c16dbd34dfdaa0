"""Online reaction synthesis: the streaming session (MuJoCo C) and the batched environment (Warp CPU
device) move the reactor the same way, a broken world resets alone, and bad input is refused."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from reaction.learning.models import ReactorPolicy
from reaction.learning.states import SIM_INPUT_FEATURES
from reaction.motion.procedural import high_five
from tasks.reaction.session import ReactorSession, clip_state
from tasks.reaction.training import PolicyConfig, ReactorCheckpointError, load_reactor_policy, save_checkpoint

HIDDEN = (64, 64)


@pytest.fixture(scope="module")
def policy() -> ReactorPolicy:
    """An untrained policy whose actions stay near the rest pose (0.05 rad spread): it acts, and
    the reactor it drives stays up."""
    torch.manual_seed(0)
    policy = ReactorPolicy(SIM_INPUT_FEATURES, 69, HIDDEN)
    policy.input_normalizer.std.fill_(2.0)
    policy.action_normalizer.std.fill_(0.05)
    return policy.eval()


@pytest.fixture(scope="module")
def checkpoint(policy, tmp_path_factory):
    path = tmp_path_factory.mktemp("reactor") / "reactor.pt"
    save_checkpoint(
        path,
        {
            "stage": "policy",
            "config": {"policy": dataclasses.asdict(PolicyConfig(hidden=HIDDEN))},
            "models": {"policy": policy.state_dict()},
        },
    )
    return path


def _stacked(clip, frame, person, worlds):
    return {
        key: torch.as_tensor(np.repeat(value[None], worlds, 0), dtype=torch.float32)
        for key, value in clip_state(clip, frame, person).items()
    }


def test_session_and_batched_environment_give_the_same_reactor_motion_and_a_nan_world_resets_alone(policy):
    from envs.reaction_env import ReactionEnv
    from reaction.sim.paired import PairedSimulation, SimConfig, SimulationInputError

    clip = high_five()
    steps = 8
    session = ReactorSession(policy)
    session.reset(actor=clip_state(clip, 0, 0), reactor=clip_state(clip, 0, 1))
    streamed, observations = [], []
    for t in range(steps):
        streamed.append(session.step(clip_state(clip, t + 1, 0)).body_pos_w)
        observations.append(session.last_observation)
    session.close()

    sim = PairedSimulation(SimConfig(num_worlds=2, device="cpu"))
    # The recorded step graph is a CUDA path: on the CPU it is switched off, and asking for a
    # recording says why.
    assert not ReactionEnv(sim, policy, cuda_graph=True).use_cuda_graph
    with pytest.raises(SimulationInputError, match="CUDA"), sim.record_graph(None):
        pass
    env = ReactionEnv(sim, policy)
    env.reset(torch.ones(2, dtype=torch.bool), _stacked(clip, 0, 0, 2), _stacked(clip, 0, 1, 2))
    for t in range(steps):
        actor_next = _stacked(clip, t + 1, 0, 2)
        if t == steps - 1:
            actor_next["joint_angles"][1, 7] = float("nan")  # world 1's input breaks at the last step
        else:  # the policy sees the same features in both
            torch.testing.assert_close(env.observation(actor_next), observations[t].expand(2, -1), atol=2e-3, rtol=0)
        env.step(actor_next)
        if t < steps - 1:
            batched = sim.body_pos_w.numpy()
            for world in range(2):
                # MuJoCo-Warp in float32 vs MuJoCo in float64: the same physics to about 1e-6 m
                # per step, and the policy sees the same features.
                np.testing.assert_allclose(batched[world], streamed[t], atol=2e-3)
    assert int(env.nonfinite_resets) == 1
    np.testing.assert_allclose(sim.body_pos_w.numpy()[0], streamed[-1], atol=2e-3)  # world 0 went on
    np.testing.assert_allclose(sim.root_pos_w.numpy()[1], clip.root_pos_w[:, 0], atol=1e-6)  # world 1 restarted
    assert sim.body_pos_w[0, 1, 0, 2] > 0.7  # the reactor stands


def test_the_reactor_checkpoint_reloads_to_the_same_actions_and_refuses_another_humanoid(policy, checkpoint, tmp_path):
    loaded, meta = load_reactor_policy(checkpoint)
    inputs = torch.randn(5, SIM_INPUT_FEATURES, generator=torch.Generator().manual_seed(1))
    assert torch.equal(loaded(inputs), policy(inputs)) and meta["stage"] == "policy"
    payload = torch.load(checkpoint, weights_only=True)
    payload["humanoid"]["dofs"] = 35
    other = tmp_path / "other.pt"
    torch.save(payload, other)
    with pytest.raises(ReactorCheckpointError, match="another humanoid"):
        load_reactor_policy(other)
    (tmp_path / "random.pt").write_bytes(np.random.default_rng(0).bytes(1000))
    with pytest.raises(ReactorCheckpointError, match="not a readable reactor checkpoint"):
        load_reactor_policy(tmp_path / "random.pt")


def test_the_session_refuses_nan_and_unset_states(policy):
    clip = high_five()
    session = ReactorSession(policy)
    with pytest.raises(RuntimeError, match="reset"):
        session.step(clip_state(clip, 1, 0))
    session.reset(actor=clip_state(clip, 0, 0), reactor=clip_state(clip, 0, 1))
    broken = clip_state(clip, 1, 0)
    broken["root_pos_w"] = np.array([0.0, np.nan, 1.0])
    with pytest.raises(ValueError, match="NaN"):
        session.step(broken)
    with pytest.raises(ValueError, match="shape"):
        session.step({**clip_state(clip, 1, 0), "joint_angles": np.zeros(23)})
    session.close()


def test_react_writes_rollouts_pictures_and_metrics_and_refuses_a_one_frame_clip(checkpoint, tmp_path):
    from tools.cli import main

    clip = high_five()
    clip_path = clip.save(tmp_path / "high_five.npz")
    out = tmp_path / "out"
    assert main(["react", "--actor", str(clip_path), "--reactor", str(checkpoint), "--out", str(out), "--steps", "6"]) == 0
    report = json.loads((out / "react_report.json").read_text())
    entry = report["clips"]["high_five"]
    assert entry["steps"] == 6 and not entry["reactor_fell"] and entry["control_steps_per_s"] > 0
    assert all((out / f"high_five_reaction.{suffix}").is_file() for suffix in ("npz", "usd", "png"))
    short = dataclasses.replace(clip, **{k: getattr(clip, k)[:, :1] for k in ("root_pos_w", "root_quat_w", "joint_angles", "body_pos_w", "body_quat_w",
                                                                              "body_lin_vel_w", "body_ang_vel_w", "joint_velocities", "foot_contact")})  # fmt: skip
    short_path = short.save(tmp_path / "short.npz")
    assert main(["react", "--actor", str(short_path), "--reactor", str(checkpoint), "--out", str(tmp_path / "short_out")]) == 1
    assert not (tmp_path / "short_out").exists()


def test_onnx_exports_act_like_torch(checkpoint, policy, tmp_path):
    onnxruntime = pytest.importorskip("onnxruntime")
    from reaction.io.onnx_export import export_onnx
    from tools.cli import main

    assert main(["export", "reactor", "--checkpoint", str(checkpoint), "--out", str(tmp_path / "reactor.onnx")]) == 0
    clip = high_five()
    session = ReactorSession(policy)
    session.reset(actor=clip_state(clip, 0, 0), reactor=clip_state(clip, 0, 1))
    observations = []
    for t in range(4):
        session.step(clip_state(clip, t + 1, 0))
        observations.append(session.last_observation)
    session.close()
    inputs = torch.stack(observations)  # real features, not random draws
    ort = onnxruntime.InferenceSession(str(tmp_path / "reactor.onnx"), providers=["CPUExecutionProvider"])
    got = ort.run(["pd_targets"], {"s_sim": inputs.numpy()})[0]
    np.testing.assert_allclose(got, policy(inputs).detach().numpy(), atol=1e-5, rtol=0)
    # The committed tracker's actor, observations of its training scale.
    from tasks.tracking.policy import tracker_export_module

    module, features = tracker_export_module(Path(__file__).resolve().parents[1] / "assets" / "tracker" / "in_progress" / "tracker.pt")
    normalizer = module.obs_normalizer  # draws of the observation statistics it was trained on
    obs = normalizer._mean + normalizer._std * torch.randn(6, features, generator=torch.Generator().manual_seed(2))
    _, difference = export_onnx(module, features, tmp_path / "tracker.onnx", "obs", "actions", check_inputs=obs)
    assert difference < 1e-5
