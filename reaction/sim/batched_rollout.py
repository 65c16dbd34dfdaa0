"""Many short rollouts of paired worlds on the project's batched simulation, on a GPU (or the Warp CPU device).

The same interface as ``reaction.sim.mujoco_rollout.MujocoRollout`` (states as ``WorldState``,
``initial_state``, ``rollout``, ``advance``, ``coordinates``), so that the sampling tracker runs on
either; here every trajectory of a batch is one world of one ``PairedSimulation`` (MuJoCo-Warp),
so a GPU simulates thousands of them at once. A batch's start states are restored into the worlds
on the device (``PairedSimulation.restore_state``, warm starts included), so a rollout continues a
trajectory as if it had never been interrupted, and ``advance`` from the same state with the same
targets replays it (bit for bit on the CPU device).

A state here is the simulation's own: ``physics`` (B, H * 76 + H * 75) holds Newton's joint
coordinates (root position, root quaternion x, y, z, w, hinges) and rates (root COM linear
velocity in the world frame, root angular velocity, hinge rates), in float64 (exactly the float32
values the simulation holds); ``warmstart`` (B, H * 75) the solver's acceleration warm start.
Shapes: B batch of trajectories, T control steps, H = 2 humanoids, D = 69 hinges.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from reaction.humanoid import skeleton as sk
from reaction.sim.mujoco_rollout import ContactForces, HumanoidCoordinates, WorldState
from reaction.sim.paired import (
    COORDS_PER_HUMANOID,
    DOFS_PER_HUMANOID,
    HUMANOIDS_PER_WORLD,
    PairedSimulation,
    SimConfig,
    SimState,
    com_minus_origin_velocity,
)


class SimulationRollout:
    """Batched rollouts of paired worlds on ``PairedSimulation``: up to ``worlds`` trajectories per call."""

    def __init__(self, config: SimConfig, worlds: int):
        if worlds < 1:
            raise ValueError(f"worlds must be at least 1, got {worlds}")
        config = dataclasses.replace(config, num_worlds=worlds, cpu_solver="warp", check_inputs=False)
        self.config = config
        self.sim = PairedSimulation(config)
        self.worlds = worlds
        self.device = self.sim.torch_device
        H = HUMANOIDS_PER_WORLD
        self._coords = H * COORDS_PER_HUMANOID
        self.state_size = self._coords + H * DOFS_PER_HUMANOID
        self._pelvis_com_b = self.sim.body_com_b[0, :, 0].double().cpu()  # (H, 3)

    def close(self) -> None:
        pass

    # ------------------------------------------------------------------------------------------
    def initial_state(
        self,
        root_pos_w: np.ndarray,
        root_quat_w: np.ndarray,
        joint_angles: np.ndarray,
        root_lin_vel_w: np.ndarray | None = None,
        root_ang_vel_w: np.ndarray | None = None,
        joint_velocities: np.ndarray | None = None,
    ) -> WorldState:
        """One world's state from (H, ...) coordinates in the project's convention (zero warm start)."""
        H = HUMANOIDS_PER_WORLD
        as64 = lambda a, shape: torch.zeros(shape, dtype=torch.float64) if a is None else torch.as_tensor(np.asarray(a), dtype=torch.float64)  # noqa: E731
        quat = as64(root_quat_w, (H, 4))
        quat = quat / quat.norm(dim=-1, keepdim=True)
        ang_vel = as64(root_ang_vel_w, (H, 3))
        com_vel = as64(root_lin_vel_w, (H, 3)) + com_minus_origin_velocity(quat, ang_vel, self._pelvis_com_b)
        joint_q = torch.cat([as64(root_pos_w, (H, 3)), quat, as64(joint_angles, (H, sk.NUM_DOFS))], dim=-1)
        joint_qd = torch.cat([com_vel, ang_vel, as64(joint_velocities, (H, sk.NUM_DOFS))], dim=-1)
        # Through float32, as the simulation will hold them, so that states compare exactly.
        physics = torch.cat([joint_q.reshape(-1), joint_qd.reshape(-1)]).float().double().numpy()
        return WorldState(physics[None], np.zeros((1, H * DOFS_PER_HUMANOID)))

    def pose(self, physics: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Root positions (..., H, 3), root quaternions (..., H, 4), hinge angles and hinge rates
        (..., H, 69) of states (..., nstate) as views, on the states' device: what scoring a
        rollout where it ran needs (``rollout_on_device``)."""
        joint_q, joint_qd = self._split(physics)
        return joint_q[..., 0:3], joint_q[..., 3:7], joint_q[..., 7:], joint_qd[..., 6:]

    def _split(self, physics):
        """Joint coordinates (..., H, 76) and rates (..., H, 75) of states (..., nstate), numpy or Torch."""
        lead = physics.shape[:-1]
        H = HUMANOIDS_PER_WORLD
        return (physics[..., : self._coords].reshape(*lead, H, COORDS_PER_HUMANOID),
                physics[..., self._coords :].reshape(*lead, H, DOFS_PER_HUMANOID))  # fmt: skip

    def coordinates(self, physics: np.ndarray) -> HumanoidCoordinates:
        """Project-convention coordinates of states (..., nstate)."""
        lead = physics.shape[:-1]
        H = HUMANOIDS_PER_WORLD
        joint_q, joint_qd = self._split(physics)
        quat = torch.from_numpy(np.ascontiguousarray(joint_q[..., 3:7]))
        ang_vel = torch.from_numpy(np.ascontiguousarray(joint_qd[..., 3:6]))
        origin_vel = joint_qd[..., 0:3] - com_minus_origin_velocity(quat, ang_vel, self._pelvis_com_b.expand(*lead, H, 3)).numpy()
        return HumanoidCoordinates(
            root_pos_w=joint_q[..., 0:3],
            root_quat_w=joint_q[..., 3:7],
            joint_angles=joint_q[..., 7:],
            root_lin_vel_w=origin_vel,
            root_ang_vel_w=joint_qd[..., 3:6],
            joint_velocities=joint_qd[..., 6:],
        )

    # ------------------------------------------------------------------------------------------
    def _load(self, start: WorldState) -> int:
        """Restore the batch into worlds 0..B-1 (the spare worlds repeat the last state); returns B."""
        batch = len(start)
        if not 1 <= batch <= self.worlds:
            raise ValueError(f"a batch of {batch} start states for {self.worlds} worlds")
        rows = np.minimum(np.arange(self.worlds), batch - 1)
        physics = torch.from_numpy(start.physics[rows]).to(self.device, torch.float32)
        H = HUMANOIDS_PER_WORLD
        joint_q = physics[:, : self._coords].view(self.worlds, H, COORDS_PER_HUMANOID)
        zeros = torch.zeros(self.worlds, H, sk.NUM_BODIES, 3, device=self.device)
        self.sim.restore_state(
            SimState(
                joint_q=joint_q, joint_qd=physics[:, self._coords :].view(self.worlds, H, DOFS_PER_HUMANOID),
                pd_target=joint_q[..., 7:].clone(), warmstart=torch.from_numpy(start.warmstart[rows]).to(self.device, torch.float32),
                partner_force_w=zeros, ground_force_w=zeros.clone(),
            )
        )  # fmt: skip
        return batch

    def _targets(self, pd_targets: np.ndarray, t: int) -> torch.Tensor:
        batch = pd_targets.shape[0]
        rows = np.minimum(np.arange(self.worlds), batch - 1)
        return torch.from_numpy(np.ascontiguousarray(pd_targets[rows, t])).to(self.device, torch.float32)

    def _run(self, start: WorldState, pd_targets: np.ndarray, record_extras: bool, on_device: bool = False, warmstart_after: int | None = None):
        batch, steps = pd_targets.shape[:2]
        if len(start) != batch:
            raise ValueError(f"{len(start)} start states for {batch} target sequences")
        if warmstart_after is not None and not 1 <= warmstart_after <= steps:
            raise ValueError(f"warm starts after step {warmstart_after} of a {steps}-step rollout")
        self._load(start)
        sim = self.sim
        states, torques, partner, ground = [], [], [], []
        saved_warmstart = None
        for t in range(steps):  # over time; the batch steps together
            sim.step(self._targets(pd_targets, t))
            if t + 1 == warmstart_after:
                saved_warmstart = sim.save_state(torch.arange(batch, device=self.device)).warmstart.double()
            states.append(torch.cat([sim.joint_q.reshape(self.worlds, -1), sim.joint_qd.reshape(self.worlds, -1)], dim=-1)[:batch].clone())
            if record_extras:
                torques.append(sim.joint_torque[:batch].clone())
                partner.append(sim.partner_force_w[:batch].clone())
                ground.append(sim.ground_force_w[:batch].clone())
        if on_device:
            return torch.stack(states, 1).double(), saved_warmstart
        stack = lambda values, shape: torch.stack(values, 1).double().cpu().numpy() if values else np.zeros(shape)  # noqa: E731
        physics = stack(states, (batch, 0, self.state_size))
        if not record_extras:
            return physics
        H = HUMANOIDS_PER_WORLD
        extras = (stack(torques, (batch, 0, H, sk.NUM_DOFS)), stack(partner, (batch, 0, H, sk.NUM_BODIES, 3)), stack(ground, (batch, 0, H, sk.NUM_BODIES, 3)))
        warmstart = sim.save_state(torch.arange(batch, device=self.device)).warmstart.double().cpu().numpy()
        return physics, extras, warmstart

    def rollout(self, start: WorldState, pd_targets: np.ndarray) -> np.ndarray:
        """Roll every start state out under its PD targets (B, T, H, 69) rad, each held for one
        control step; returns the states after each control step (B, T, nstate)."""
        return self._run(start, pd_targets, record_extras=False)

    def rollout_on_device(self, start: WorldState, pd_targets: np.ndarray, warmstart_after: int) -> tuple[torch.Tensor, torch.Tensor]:
        """As ``rollout``, the states left on the simulation's device as a float64 tensor (B, T,
        nstate), and the solver's warm starts (B, nv) after step ``warmstart_after`` (1..T): a
        trajectory chosen afterwards continues from there as ``advance`` would, without being
        stepped again."""
        return self._run(start, pd_targets, record_extras=False, on_device=True, warmstart_after=warmstart_after)

    def advance(
        self, start: WorldState, pd_targets: np.ndarray, contact_forces: bool = False
    ) -> tuple[WorldState, np.ndarray, np.ndarray] | tuple[WorldState, np.ndarray, np.ndarray, ContactForces]:
        """As ``rollout``, and also the end states with their warm starts, the actuator torques
        (B, T, H, 69) N*m and with ``contact_forces`` the contact forces of each control step's last
        substep (``MujocoRollout.advance``)."""
        physics, (torques, partner, ground), warmstart = self._run(start, pd_targets, record_extras=True)
        end_physics = physics[:, -1] if physics.shape[1] else start.physics.copy()
        end_warmstart = warmstart if physics.shape[1] else start.warmstart.copy()
        end = WorldState(end_physics, end_warmstart)
        if not contact_forces:
            return end, physics, torques
        return end, physics, torques, ContactForces(partner, ground)
