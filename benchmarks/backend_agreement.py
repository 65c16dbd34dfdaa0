"""Do Newton's SolverMuJoCo and MuJoCo's own stepping agree on the same model?

    python -m benchmarks.backend_agreement --json benchmarks/results/cpu_backend_agreement.json

Both humanoids start at rest, the reactor turned by each ``--yaws`` angle about the vertical, and
the same noisy PD targets (``--sigma`` rad, fixed seed) drive them for ``--steps`` control steps:
once through ``PairedSimulation(cpu_solver="mujoco")`` (Newton pushes its state into MuJoCo's data,
steps, and pulls it back every substep) and once through ``MujocoRollout`` (MuJoCo's data stepped
alone, float64). Reported: the largest root-position difference of each humanoid, per yaw. They
agree to float32 rounding (about 1e-6 m over 20 steps) at every heading; before the fix of
``reset_worlds`` (which halved the rotation angle of the worlds it reset), a turned reactor drifted
0.18-0.38 m apart within those 20 steps.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from reaction.io.files import atomic_write_text


@dataclass
class BackendAgreementArgs:
    yaws: tuple[float, ...] = (0.0, 0.5, 1.5708, 3.1416)
    """reactor heading at the start (rad)"""
    steps: int = 20
    sigma: float = 0.3
    """per-step target noise (rad)"""
    height: float = 0.0
    """lift both humanoids by this much (m): > 1 keeps them in the air, without contacts"""
    json: Path | None = None


def run(args: BackendAgreementArgs) -> dict:
    from reaction.sim import PairedSimulation, SimConfig, SolverConfig
    from reaction.sim.mujoco_rollout import MujocoRollout

    config = SimConfig(num_worlds=1, cpu_solver="mujoco", solver=SolverConfig(iterations=10))
    engine = MujocoRollout(config, threads=1)
    rows = []
    for yaw in args.yaws:
        sim = PairedSimulation(config)
        state = sim.default_reset_state()
        state["root_quat_w"][0, 1] = torch.tensor([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])
        state["root_pos_w"][0, 1, 0] = 2.0
        state["root_pos_w"][0, :, 2] += args.height
        sim.reset_worlds(torch.tensor([0]), **state)
        start = engine.initial_state(*(state[k][0].double().numpy() for k in ("root_pos_w", "root_quat_w", "joint_angles")))
        rng = np.random.default_rng(0)
        targets = state["joint_angles"][0].double().numpy()[None] + args.sigma * rng.normal(size=(args.steps, 2, 69))
        _, physics, _ = engine.advance(start, targets[None])
        mujoco_root = engine.coordinates(physics[0]).root_pos_w  # (T, 2, 3)
        difference = np.zeros((args.steps, 2))
        for step in range(args.steps):
            sim.step(torch.from_numpy(targets[step][None]).float())
            difference[step] = np.abs(sim.root_pos_w[0].double().numpy() - mujoco_root[step]).max(-1)
        row = {"reactor_yaw_rad": yaw, "max_root_difference_m": {"actor": float(difference[:, 0].max()), "reactor": float(difference[:, 1].max())},
               "first_step_reactor_over_1mm": int(np.argmax(difference[:, 1] > 1e-3)) if (difference[:, 1] > 1e-3).any() else None}  # fmt: skip
        print(json.dumps(row))
        rows.append(row)
    engine.close()
    result = {"steps": args.steps, "sigma_rad": args.sigma, "height_m": args.height, "rows": rows}
    if args.json is not None:
        atomic_write_text(args.json, json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    import tyro

    run(tyro.cli(BackendAgreementArgs))
