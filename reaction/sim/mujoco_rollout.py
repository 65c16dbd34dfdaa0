"""Many short open-loop rollouts of one paired world on MuJoCo's C library, on all CPU cores.

The model is the one Newton builds for ``PairedSimulation(cpu_solver="mujoco")``, so the physics is
the project's (same bodies, gains, limits, contacts, solver settings); only the stepping differs:
``mujoco.rollout`` runs a batch of trajectories on a thread pool, which is several times faster
than stepping worlds one by one through Newton, and the state stays in float64. Both follow the
same trajectory to about 1e-6 m over 20 noisy control steps, at any heading
(``python -m benchmarks.backend_agreement``).

A state here is MuJoCo's full physics state (``mjSTATE_FULLPHYSICS``: time, qpos, qvel) plus the
solver's warm start (``qacc_warmstart``), which the constraint solver starts from; with both, a
rollout continues a trajectory exactly as if it had never been interrupted. Coordinates convert to
the project's convention (quaternions x, y, z, w; root angular velocity in the world frame).

Shapes: B batch of trajectories, T control steps, H = 2 humanoids, D = 69 hinges.
"""

from __future__ import annotations

import copy
import dataclasses
import os
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from reaction.humanoid import skeleton as sk
from reaction.sim.paired import HUMANOIDS_PER_WORLD, PairedSimulation, SimConfig

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
"""the physics state a WorldState holds: time, qpos, qvel"""
COORDS = 7 + sk.NUM_DOFS  # qpos per humanoid: root position, root quaternion (w, x, y, z), hinges
VELOCITIES = 6 + sk.NUM_DOFS  # qvel per humanoid: root linear (world), root angular (body frame), hinges


@dataclass
class WorldState:
    """Physics states of B paired worlds: ``physics`` (B, nstate) and ``warmstart`` (B, nv)."""

    physics: np.ndarray
    warmstart: np.ndarray

    def __len__(self) -> int:
        return self.physics.shape[0]

    def take(self, indices) -> WorldState:
        """The states at ``indices`` (copies): cloning a world into several is taking it repeatedly."""
        indices = np.asarray(indices)
        return WorldState(self.physics[indices].copy(), self.warmstart[indices].copy())

    @staticmethod
    def concatenate(states: Sequence[WorldState]) -> WorldState:
        """One batch of the states of several batches, in order."""
        return WorldState(np.concatenate([s.physics for s in states]), np.concatenate([s.warmstart for s in states]))


@dataclass
class HumanoidCoordinates:
    """Generalised coordinates of both humanoids, project convention, leading shape (..., H)."""

    root_pos_w: np.ndarray  # (..., H, 3) m
    root_quat_w: np.ndarray  # (..., H, 4) x, y, z, w
    joint_angles: np.ndarray  # (..., H, 69) rad
    root_lin_vel_w: np.ndarray  # (..., H, 3) m/s of the pelvis origin
    root_ang_vel_w: np.ndarray  # (..., H, 3) rad/s, world frame
    joint_velocities: np.ndarray  # (..., H, 69) rad/s


@dataclass
class ContactForces:
    """Contact forces on each body (N, world frame), (..., H, 24, 3): from the partner and from the ground."""

    partner_force_w: np.ndarray
    ground_force_w: np.ndarray


class MujocoRollout:
    """Batched rollouts of one paired world (actor + reactor) on MuJoCo's C library."""

    def __init__(self, config: SimConfig = SimConfig(num_worlds=1, cpu_solver="mujoco"), threads: int | None = None):
        config = dataclasses.replace(config, num_worlds=1, device="cpu", cpu_solver="mujoco", use_cuda_graph=False)
        self.config = config
        # Newton converts the paired model into MuJoCo's (and sets its options); the timestep is
        # handed to each step call there, so it is set here.
        solver = PairedSimulation(config).solver
        self.model = copy.deepcopy(solver.mj_model)
        # Per geom: the body row (humanoid * 24 + body) it belongs to, -1 for the ground.
        self._geom_row = solver.mjc_body_to_newton.numpy()[0][self.model.geom_bodyid]
        self.model.opt.timestep = config.physics_dt
        self.decimation = config.decimation
        if self.model.nq != HUMANOIDS_PER_WORLD * COORDS or self.model.nv != HUMANOIDS_PER_WORLD * VELOCITIES:
            raise RuntimeError(f"unexpected MuJoCo layout: nq {self.model.nq}, nv {self.model.nv}")
        if self.model.nu != HUMANOIDS_PER_WORLD * sk.NUM_DOFS:
            raise RuntimeError(f"expected one position actuator per hinge, got {self.model.nu} actuators")
        # Actuator k drives the hinge at qpos address (actuator_trnid -> jnt_qposadr); the layout is
        # checked once so that ctrl = PD targets in the project's DoF order.
        hinge_qpos = self.model.jnt_qposadr[self.model.actuator_trnid[:, 0]]
        expected = np.concatenate([h * COORDS + 7 + np.arange(sk.NUM_DOFS) for h in range(HUMANOIDS_PER_WORLD)])
        if not np.array_equal(hinge_qpos, expected):
            raise RuntimeError("MuJoCo actuators are not in the humanoid's DoF order")
        self.threads = threads or max(1, os.cpu_count() or 1)
        self._datas = [mujoco.MjData(self.model) for _ in range(self.threads)]
        self._scratch = mujoco.MjData(self.model)
        self.state_size = mujoco.mj_stateSize(self.model, STATE_SPEC)
        self._pool = mj_rollout.Rollout(nthread=self.threads)

    def close(self) -> None:
        self._pool.close()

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
        zeros3 = np.zeros((H, 3))
        root_lin_vel_w = zeros3 if root_lin_vel_w is None else np.asarray(root_lin_vel_w, np.float64)
        root_ang_vel_w = zeros3 if root_ang_vel_w is None else np.asarray(root_ang_vel_w, np.float64)
        joint_velocities = np.zeros((H, sk.NUM_DOFS)) if joint_velocities is None else np.asarray(joint_velocities, np.float64)
        quat_xyzw = np.asarray(root_quat_w, np.float64)
        quat_xyzw = quat_xyzw / np.linalg.norm(quat_xyzw, axis=-1, keepdims=True)
        quat_wxyz = quat_xyzw[:, [3, 0, 1, 2]]
        qpos = np.concatenate([np.asarray(root_pos_w, np.float64), quat_wxyz, np.asarray(joint_angles, np.float64)], axis=-1).reshape(-1)
        # MuJoCo's free joint takes the angular velocity in the body frame.
        ang_vel_b = _rotate(_conjugate(quat_xyzw), root_ang_vel_w)
        qvel = np.concatenate([root_lin_vel_w, ang_vel_b, joint_velocities], axis=-1).reshape(-1)
        data = self._scratch
        mujoco.mj_resetData(self.model, data)
        data.qpos[:] = qpos
        data.qvel[:] = qvel
        physics = np.empty(self.state_size)
        mujoco.mj_getState(self.model, data, physics, STATE_SPEC)
        return WorldState(physics[None], np.zeros((1, self.model.nv)))

    def coordinates(self, physics: np.ndarray) -> HumanoidCoordinates:
        """Project-convention coordinates of states (..., nstate)."""
        lead = physics.shape[:-1]
        H = HUMANOIDS_PER_WORLD
        qpos = physics[..., 1 : 1 + self.model.nq].reshape(*lead, H, COORDS)
        qvel = physics[..., 1 + self.model.nq : 1 + self.model.nq + self.model.nv].reshape(*lead, H, VELOCITIES)
        quat_xyzw = qpos[..., [4, 5, 6, 3]]
        return HumanoidCoordinates(
            root_pos_w=qpos[..., 0:3],
            root_quat_w=quat_xyzw,
            joint_angles=qpos[..., 7:],
            root_lin_vel_w=qvel[..., 0:3],
            root_ang_vel_w=_rotate(quat_xyzw, qvel[..., 3:6]),
            joint_velocities=qvel[..., 6:],
        )

    # ------------------------------------------------------------------------------------------
    def rollout(self, start: WorldState, pd_targets: np.ndarray, eq_active: np.ndarray | None = None) -> np.ndarray:
        """Roll every start state out under its PD targets (B, T, H, 69) rad, each held for one
        control step; returns the physics states after each control step (B, T, nstate).
        ``eq_active`` (B, T, neq) bool, if given, switches the model's equality constraints per
        control step (a model built with constraints that switch, such as a grip between the
        partners' hands); such a model takes it on every call, since the threads' data keep the
        last values.

        The end states' warm starts are not returned by MuJoCo's rollout: continue a chosen
        trajectory with ``advance``, which replays it and returns the full ``WorldState``."""
        batch, steps = pd_targets.shape[:2]
        if len(start) != batch:
            raise ValueError(f"{len(start)} start states for {batch} target sequences")
        control = pd_targets.reshape(batch, steps, -1).astype(np.float64)
        spec = mujoco.mjtState.mjSTATE_CTRL
        if eq_active is not None:
            control = np.concatenate([control, eq_active.astype(np.float64)], axis=-1)
            spec |= mujoco.mjtState.mjSTATE_EQ_ACTIVE
        states, _ = self._pool.rollout(
            [self.model] * batch, self._datas, start.physics, np.repeat(control, self.decimation, axis=1),
            initial_warmstart=start.warmstart, control_spec=spec,
        )  # fmt: skip
        return states[:, self.decimation - 1 :: self.decimation]

    def advance(
        self, start: WorldState, pd_targets: np.ndarray, contact_forces: bool = False, eq_active: np.ndarray | None = None
    ) -> tuple[WorldState, np.ndarray, np.ndarray] | tuple[WorldState, np.ndarray, np.ndarray, ContactForces]:
        """Step each world (B) through its targets (B, T, H, 69) one substep at a time, carrying the
        warm start: the exact continuation of ``rollout`` (``eq_active`` as there). Returns the end
        states, the physics state after each control step (B, T, nstate) and the actuator torques
        (B, T, H, 69) N*m, and with ``contact_forces`` the contact forces of each control step's
        last substep."""
        batch, steps = pd_targets.shape[:2]
        H, B = HUMANOIDS_PER_WORLD, sk.NUM_BODIES
        data = self._scratch
        physics = np.empty((batch, steps, self.state_size))
        torques = np.empty((batch, steps, H * sk.NUM_DOFS))
        forces = ContactForces(np.zeros((batch, steps, H * B, 3)), np.zeros((batch, steps, H * B, 3))) if contact_forces else None
        end_physics = np.empty((batch, self.state_size))
        end_warmstart = np.empty((batch, self.model.nv))
        for b in range(batch):
            mujoco.mj_setState(self.model, data, start.physics[b], STATE_SPEC)
            data.qacc_warmstart[:] = start.warmstart[b]
            for t in range(steps):
                data.ctrl[:] = pd_targets[b, t].reshape(-1)
                if eq_active is not None:
                    data.eq_active[:] = eq_active[b, t]
                for _ in range(self.decimation):
                    mujoco.mj_step(self.model, data)
                mujoco.mj_getState(self.model, data, physics[b, t], STATE_SPEC)
                torques[b, t] = data.actuator_force
                if forces is not None:
                    self._sort_contact_forces(data, forces.partner_force_w[b, t], forces.ground_force_w[b, t])
            end_physics[b] = physics[b, -1] if steps else start.physics[b]
            end_warmstart[b] = data.qacc_warmstart
        end = WorldState(end_physics, end_warmstart)
        torques = torques.reshape(batch, steps, H, sk.NUM_DOFS)
        if forces is None:
            return end, physics, torques
        return end, physics, torques, ContactForces(*(f.reshape(batch, steps, H, B, 3) for f in (forces.partner_force_w, forces.ground_force_w)))

    def _sort_contact_forces(self, data: mujoco.MjData, partner_force_w: np.ndarray, ground_force_w: np.ndarray) -> None:
        """Add the forces of ``data``'s active contacts onto the bodies they act on (rows of (H * 24, 3),
        world frame, N), as ``PairedSimulation`` sorts them: ground, partner, self (dropped)."""
        wrench = np.empty(6)
        rows = self._geom_row
        for i in range(data.ncon):
            contact = data.contact[i]
            if contact.efc_address < 0:  # excluded or inactive: carries no force
                continue
            mujoco.mj_contactForce(self.model, data, i, wrench)
            # The contact frame's first axis is the normal from geom1 to geom2, and the returned
            # normal force pushes them apart: geom2 receives +f, geom1 -f.
            force_on_2 = contact.frame.reshape(3, 3).T @ wrench[:3]
            row1, row2 = rows[contact.geom1], rows[contact.geom2]
            if row1 < 0 or row2 < 0:
                if row2 >= 0:
                    ground_force_w[row2] += force_on_2
                elif row1 >= 0:
                    ground_force_w[row1] -= force_on_2
            elif row1 // sk.NUM_BODIES != row2 // sk.NUM_BODIES:
                partner_force_w[row2] += force_on_2
                partner_force_w[row1] -= force_on_2


def _conjugate(quat_xyzw: np.ndarray) -> np.ndarray:
    return quat_xyzw * np.array([-1.0, -1.0, -1.0, 1.0])


def _rotate(quat_xyzw: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Rotate (..., 3) vectors by (..., 4) unit quaternions (x, y, z, w)."""
    axis, w = quat_xyzw[..., :3], quat_xyzw[..., 3:4]
    t = 2.0 * np.cross(axis, vectors)
    return vectors + w * t + np.cross(axis, t)
