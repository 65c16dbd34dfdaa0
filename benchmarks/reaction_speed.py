"""How fast the reactor reacts: one pair on this CPU, and many pairs at once on a GPU.

    python -m benchmarks.reaction_speed --json benchmarks/results/cpu_reaction_speed.json
    python -m benchmarks.reaction_speed --device cuda --pairs 1024 4096 --json ...

CPU: ``ReactorSession`` (MuJoCo's C library and the policy, one pair, one thread) over the
built-in interactions, in control steps per second, beside MuJoCo stepping the same pair with no
policy (the floor the session's overhead is measured against). GPU: ``ReactionEnv`` over W pairs
(the actor's states and the policy on the device), in pair control steps per second, beside the
bare paired simulation's rate on the same card in the same run. The policy is of the default size
(its weights do not change the cost).
"""

from __future__ import annotations

import json
import platform
import time
from dataclasses import dataclass
from datetime import date
from pathlib import Path

import numpy as np
import torch

from reaction.io.files import atomic_write_text


@dataclass
class ReactionSpeedArgs:
    device: str = "cpu"
    batched: bool = False
    """on the CPU: the batched environment on the Warp CPU device instead of the one-pair session"""
    pairs: tuple[int, ...] = (1024, 4096)
    """GPU: worlds of each batched run"""
    steps: int = 300
    """control steps per measurement"""
    json: Path | None = None
    graph: bool = True
    """GPU: also measure the environment with the work around its physics step recorded as CUDA
    graphs (``ReactionEnv(cuda_graph=True)``), and how far its reactor targets are from the
    step-by-step environment's over the first 10 steps"""
    profile: Path | None = None
    """GPU: also write the Torch profiler's table (CUDA and CPU time per operation and kernel) over
    20 reaction steps at the largest size, to see where the time above the bare simulation goes"""


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _policy():
    from reaction.learning.models import ReactorPolicy
    from reaction.learning.states import SIM_INPUT_FEATURES

    torch.manual_seed(0)
    policy = ReactorPolicy(SIM_INPUT_FEATURES, 69)
    policy.action_normalizer.std.fill_(0.05)  # actions near the rest pose: the pair stays up
    return policy.eval()


def run_cpu(args: ReactionSpeedArgs) -> dict:
    import mujoco

    from reaction.motion.procedural import builtin_clips
    from tasks.reaction.session import ReactorSession, clip_state

    torch.set_num_threads(1)
    session = ReactorSession(_policy())
    results = {}
    for clip in builtin_clips():
        steps = min(args.steps, clip.num_frames - 1)
        session.reset(actor=clip_state(clip, 0, 0), reactor=clip_state(clip, 0, 1))
        states = [clip_state(clip, t + 1, 0) for t in range(steps)]
        start = time.perf_counter()
        for state in states:
            session.step(state)
        session_rate = steps / (time.perf_counter() - start)
        # MuJoCo alone on the same pair and targets: the cost without features and policy.
        session.reset(actor=clip_state(clip, 0, 0), reactor=clip_state(clip, 0, 1))
        model, data = session.engine.model, session.data
        start = time.perf_counter()
        for state in states:
            data.ctrl[:69] = state["joint_angles"]
            for _ in range(session.engine.decimation):
                mujoco.mj_step(model, data)
        bare_rate = steps / (time.perf_counter() - start)
        results[clip.name] = {"steps": steps, "session_steps_per_s": session_rate, "mujoco_alone_steps_per_s": bare_rate}
    session.close()
    rates = [r["session_steps_per_s"] for r in results.values()]
    return {"device": "cpu", "cpu": _cpu_name(), "threads": 1, "per_clip": results, "session_steps_per_s_mean": float(np.mean(rates)),
            "mujoco_alone_steps_per_s_mean": float(np.mean([r["mujoco_alone_steps_per_s"] for r in results.values()])), "target_steps_per_s": 300}  # fmt: skip


def _sync(sim) -> None:
    if sim.torch_device.type == "cuda":
        torch.cuda.synchronize(sim.torch_device)


def _write_profile(env, frames, path: Path) -> None:
    from torch.profiler import ProfilerActivity, profile

    on_gpu = env.sim.torch_device.type == "cuda"
    with profile(activities=[ProfilerActivity.CPU, ProfilerActivity.CUDA] if on_gpu else [ProfilerActivity.CPU]) as prof:
        for t in range(20):
            env.step(frames[t])
        _sync(env.sim)
    averages = prof.key_averages()
    sort_keys = ["self_cuda_time_total", "self_cpu_time_total"] if on_gpu else ["self_cpu_time_total"]
    atomic_write_text(path, "\n\n".join(averages.table(sort_by=key, row_limit=40) for key in sort_keys) + "\n")


def run_batched(args: ReactionSpeedArgs) -> dict:
    from envs.reaction_env import ReactionEnv
    from reaction.motion.procedural import builtin_clips
    from reaction.sim import PairedSimulation, SimConfig
    from tasks.reaction.batched import clip_states

    base = builtin_clips()
    results = {}
    card = torch.cuda.get_device_name() if args.device.startswith("cuda") else _cpu_name()
    for pairs in args.pairs:
        clips = [base[i % len(base)] for i in range(pairs)]
        sim = PairedSimulation(SimConfig(num_worlds=pairs, device=args.device, check_inputs=False))
        policy = _policy()
        env = ReactionEnv(sim, policy)
        every = torch.ones(pairs, dtype=torch.bool, device=sim.torch_device)
        zero = np.zeros(pairs, dtype=np.int64)
        start_states = (clip_states(clips, 0, zero, sim.torch_device), clip_states(clips, 1, zero, sim.torch_device))
        frames = [clip_states(clips, 0, np.full(pairs, 1 + t % 100), sim.torch_device) for t in range(100)]

        def rate(environment) -> float:
            environment.reset(every, *start_states)
            for t in range(min(20, args.steps)):  # warm-up: kernels compiled, graphs recorded
                environment.step(frames[t])
            _sync(environment.sim)
            start = time.perf_counter()
            for t in range(args.steps):
                environment.step(frames[t % 100])
            _sync(environment.sim)
            return pairs * args.steps / (time.perf_counter() - start)

        react_rate = rate(env)
        graphed = {}
        if args.graph and sim.torch_device.type == "cuda":
            try:
                graph_env = ReactionEnv(sim, policy, cuda_graph=True)
                graphed["reaction_graph_pair_steps_per_s"] = rate(graph_env)
                # The same 10 steps from the same reset, step by step and replayed.
                outputs = []
                for environment in (env, graph_env):
                    environment.reset(every, *start_states)
                    outputs.append(torch.stack([environment.step(frames[t]) for t in range(10)]))
                graphed["graph_max_target_difference_rad"] = float((outputs[0] - outputs[1]).abs().max())
            except Exception as error:  # a failed recording still leaves the step-by-step numbers
                graphed["graph_error"] = f"{type(error).__name__}: {error}"
        targets = sim.pd_target.clone()
        start = time.perf_counter()
        for _ in range(args.steps):
            sim.step(targets)
        _sync(sim)
        bare_rate = pairs * args.steps / (time.perf_counter() - start)
        results[str(pairs)] = {
            "reaction_pair_steps_per_s": react_rate,
            "bare_sim_pair_steps_per_s": bare_rate,
            "share_of_bare": react_rate / bare_rate,
            **graphed,
        }
        if "reaction_graph_pair_steps_per_s" in graphed:
            results[str(pairs)]["graph_share_of_bare"] = graphed["reaction_graph_pair_steps_per_s"] / bare_rate
        if args.profile is not None and pairs == max(args.pairs):
            _write_profile(env, frames, args.profile)
        del env, sim
        if args.json is not None:  # each size as it finishes: a run cut short keeps what it measured
            atomic_write_text(args.json, json.dumps({"device": args.device, "card": card, "per_pairs": results, "finished": False}, indent=2) + "\n")
    return {"device": args.device, "card": card, "per_pairs": results, "target_share_of_bare": 0.8}


def run(args: ReactionSpeedArgs) -> dict:
    result = run_cpu(args) if args.device == "cpu" and not args.batched else run_batched(args)
    command = f"python -m benchmarks.reaction_speed --device {args.device} --steps {args.steps}"
    if args.device != "cpu" or args.batched:
        command += f"{' --batched' if args.batched else ''} --pairs {' '.join(map(str, args.pairs))}"
    result.update({"date": date.today().isoformat(), "command": command})
    print(json.dumps(result, indent=2))
    if args.json is not None:
        atomic_write_text(args.json, json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    import tyro

    run(tyro.cli(ReactionSpeedArgs))
