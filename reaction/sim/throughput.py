"""Throughput of the paired simulation against the bare solver (`physreaction bench sim`)."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import warp as wp

from reaction.io.files import atomic_write_text


@dataclass
class SimThroughputConfig:
    """Hold both humanoids of every world at their rest pose under PD and time it."""

    worlds: int = 16
    """number of paired worlds W"""
    seconds: float = 2.0
    """simulated seconds per timed run"""
    device: str = "cpu"
    """Warp device: cpu, cuda, cuda:N"""
    out: Path | None = None
    """where to write the result JSON (printed either way)"""
    physics_hz: float = 120.0
    control_hz: float = 30.0
    cuda_graph: bool = True
    cpu_solver: str = "warp"
    """on the CPU: warp (MuJoCo-Warp kernels, any worlds) or mujoco (MuJoCo's C library, 1 world)"""

    def check(self) -> None:
        if self.worlds < 1:
            raise ValueError(f"--worlds must be at least 1, got {self.worlds}")
        if not self.seconds > 0:
            raise ValueError(f"--seconds must be positive, got {self.seconds:g}")
        if self.device.startswith("cuda"):
            import torch

            if not torch.cuda.is_available():
                raise ValueError(f"--device {self.device}: this machine has no CUDA device")


def _synchronize(device) -> None:
    wp.synchronize_device(device)


def measure_sim_throughput(args: SimThroughputConfig) -> dict:
    from reaction.sim import PairedSimulation, SimConfig

    config = SimConfig(
        num_worlds=args.worlds,
        device=args.device,
        physics_hz=args.physics_hz,
        control_hz=args.control_hz,
        use_cuda_graph=args.cuda_graph,
        check_inputs=False,
        cpu_solver=args.cpu_solver,
    )
    build_start = time.perf_counter()
    sim = PairedSimulation(config)
    build_s = time.perf_counter() - build_start
    control_steps = max(1, int(round(args.seconds * config.control_hz)))

    # Warm-up: first launches compile kernels (minutes on a fresh machine).
    sim.step()
    _synchronize(sim.device)
    all_worlds = torch.arange(sim.num_worlds, device=sim.torch_device)
    sim.reset_worlds(all_worlds, **sim.default_reset_state())

    min_pelvis = torch.full((), float("inf"), device=sim.torch_device)
    any_nan = torch.zeros((), dtype=torch.bool, device=sim.torch_device)
    max_partner_contacts = torch.zeros((), dtype=torch.int32, device=sim.torch_device)
    sim.cross_world_contacts.zero_()
    target = sim.pd_target.clone()
    _synchronize(sim.device)
    start = time.perf_counter()
    for _ in range(control_steps):
        sim.step(target)
        # Running reductions stay on the device: no host sync inside the timed loop.
        min_pelvis = torch.minimum(min_pelvis, sim.body_pos_w[..., 0, 2].min())
        any_nan |= torch.isnan(sim.body_pose_w).any()
        max_partner_contacts = torch.maximum(max_partner_contacts, sim.partner_contacts_per_world.max())
    _synchronize(sim.device)
    elapsed = time.perf_counter() - start

    raw_elapsed = _time_bare_solver(sim, control_steps)
    pair_steps_per_s = sim.num_worlds * control_steps / elapsed
    raw_steps_per_s = sim.num_worlds * control_steps / raw_elapsed
    result = {
        "worlds": sim.num_worlds,
        "device": str(sim.device),
        "device_name": _device_name(sim.device),
        "physics_hz": config.physics_hz,
        "control_hz": config.control_hz,
        "substeps": config.decimation,
        "simulated_seconds": control_steps * config.control_dt,
        "cuda_graph": sim.graph is not None,
        "cpu_solver": config.cpu_solver if not sim.device.is_cuda else None,
        "build_seconds": build_s,
        "pair_steps_per_s": pair_steps_per_s,
        "humanoid_steps_per_s": 2 * pair_steps_per_s,
        "raw_solver_steps_per_s": raw_steps_per_s,
        "overhead_fraction": max(0.0, elapsed / raw_elapsed - 1.0),
        "realtime_factor": pair_steps_per_s / config.control_hz,
        "min_pelvis_height_m": float(min_pelvis),
        "partner_contacts": int(max_partner_contacts),
        "cross_world_contacts": int(sim.cross_world_contacts[0]),
        "nan": bool(any_nan),
    }
    if args.out is not None:
        atomic_write_text(args.out, json.dumps(result, indent=2) + "\n")
    return result


def _time_bare_solver(sim, control_steps: int) -> float:
    """Seconds for the same model and states stepped by the bare solver, nothing of ours around it."""
    state_a, state_b = sim.state_0, sim.state_1
    dt = sim.config.physics_dt

    def substeps():
        nonlocal state_a, state_b
        for _ in range(sim.config.decimation):
            sim.solver.step(state_a, state_b, sim.control, None, dt)
            state_a, state_b = state_b, state_a

    graph = None
    with wp.ScopedDevice(sim.device):
        if sim.graph is not None:
            with wp.ScopedCapture() as capture:
                substeps()
            graph = capture.graph
        substeps() if graph is None else wp.capture_launch(graph)
        _synchronize(sim.device)
        start = time.perf_counter()
        for _ in range(control_steps):
            if graph is None:
                substeps()
            else:
                wp.capture_launch(graph)
        _synchronize(sim.device)
    return time.perf_counter() - start


def _device_name(device) -> str:
    if device.is_cuda:
        return torch.cuda.get_device_name(device.ordinal)
    import platform

    return platform.processor() or platform.machine()
