"""The hinge torques a reference motion takes: inverse dynamics with the weight carried by the feet.

PD control alone lags a motion: a hinge carrying load only makes torque kp * (target - q) once it
has sagged away from its target (a stance knee holding half the body bends by about a tenth of a
radian at kp 800). Targets ``q_ref + tau / kp``, with ``tau`` the torques the reference motion takes,
make the PD produce those torques on the reference itself.

MuJoCo's inverse dynamics (``mj_inverse``, constraints off) gives the generalised forces the motion
takes with nothing touching: on the hinges, and on each free root a wrench (6) that gravity and the
motion's momentum ask of the world. On the ground that wrench comes through the feet: it is spread
over the bottom corners of the four foot boxes (weighted least norm, lower corners carrying more, as
in contact-aware inverse dynamics for motion capture), and the torques those forces cause on the
hinges through the legs are taken off: tau = qfrc_inverse - J^T f. Where the reference floats (a
hop, or mocap feet above the ground), the lowest corners still carry it: the torques are what
feet-only support would take. Mocap velocities and accelerations come from differences of
positions at 30 fps, so both are smoothed in time first.

Shapes: T frames, H = 2 humanoids, D = 69 hinges.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from reaction.humanoid import skeleton as sk
from reaction.metrics.balance import smooth_in_time
from reaction.motion.clip import InteractionClip
from reaction.sim.mujoco_rollout import COORDS, VELOCITIES, MujocoRollout
from reaction.sim.paired import HUMANOIDS_PER_WORLD

CORNERS_PER_FOOT_BOX = 4
"""the bottom corners of each foot box that can carry weight"""


def reference_joint_torques(
    engine: MujocoRollout, clip: InteractionClip, smooth_s: float = 0.05, corner_height_m: float = 0.02
) -> np.ndarray:
    """(T, H, D) N*m: the hinge torques that produce ``clip`` (30 fps, both partners) on the feet.

    ``smooth_s``: Gaussian sigma on the velocities and accelerations; ``corner_height_m``: a foot
    corner at height z carries weight in proportion to exp(-max(z, 0) / corner_height_m)."""
    if clip.num_persons != HUMANOIDS_PER_WORLD:
        raise ValueError(f"{clip.name}: inverse dynamics of the paired world takes two persons, got {clip.num_persons}")
    model = copy.deepcopy(engine.model)
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT  # the feet are added by hand
    data = mujoco.MjData(model)
    T, H, D = clip.num_frames, HUMANOIDS_PER_WORLD, sk.NUM_DOFS
    dt = 1.0 / clip.fps
    quat_wxyz = clip.root_quat_w[..., [3, 0, 1, 2]].astype(np.float64)
    qpos = np.concatenate([clip.root_pos_w, quat_wxyz, clip.joint_angles], axis=-1).astype(np.float64)  # (H, T, COORDS)
    qpos = np.moveaxis(qpos, 0, 1).reshape(T, H * COORDS)
    # Velocities in MuJoCo's tangent space (root angular velocity in the body frame), central differences.
    qvel = np.zeros((T, model.nv))
    for t in range(T):
        before, after = max(t - 1, 0), min(t + 1, T - 1)
        mujoco.mj_differentiatePos(model, qvel[t], (after - before) * dt, qpos[before], qpos[after])
    qvel = smooth_in_time(qvel, smooth_s * clip.fps)
    qacc = smooth_in_time(np.gradient(qvel, dt, axis=0), smooth_s * clip.fps)

    foot_geoms = _foot_box_geoms(engine)  # (H, 4) geom ids
    root_dofs = np.arange(H)[:, None] * VELOCITIES + np.arange(6)  # (H, 6)
    hinge_dofs = np.arange(H)[:, None] * VELOCITIES + 6 + np.arange(D)  # (H, D)
    corner_signs = np.array([[sx, sy, sz] for sx in (-1.0, 1.0) for sy in (-1.0, 1.0) for sz in (-1.0, 1.0)])  # (8, 3)
    jacobian = np.zeros((3, model.nv))
    torques = np.zeros((T, H, D))
    for t in range(T):
        data.qpos[:], data.qvel[:], data.qacc[:] = qpos[t], qvel[t], qacc[t]
        mujoco.mj_inverse(model, data)
        for h in range(H):
            points, jacobians = [], []
            for geom in foot_geoms[h]:
                rotation = data.geom_xmat[geom].reshape(3, 3)
                corners = data.geom_xpos[geom] + (corner_signs * model.geom_size[geom]) @ rotation.T  # (8, 3)
                corners = corners[np.argsort(corners[:, 2])[:CORNERS_PER_FOOT_BOX]]  # the face nearest the ground
                for corner in corners:
                    mujoco.mj_jac(model, data, jacobian, None, corner, model.geom_bodyid[geom])
                    points.append(corner)
                    jacobians.append(jacobian.copy())
            points, jacobians = np.array(points), np.array(jacobians)  # (P, 3), (P, 3, nv)
            weight = np.repeat(np.exp(-np.clip(points[:, 2], 0.0, None) / corner_height_m), 3)  # (3P,)
            to_root = jacobians[:, :, root_dofs[h]].transpose(2, 0, 1).reshape(6, -1)  # (6, 3P)
            wrench = data.qfrc_inverse[root_dofs[h]]
            # Weighted least-norm forces f with to_root f = wrench.
            gram = (to_root * weight) @ to_root.T + 1e-9 * np.eye(6)
            forces = weight * (to_root.T @ np.linalg.solve(gram, wrench))  # (3P,)
            to_hinges = jacobians[:, :, hinge_dofs[h]].transpose(2, 0, 1).reshape(D, -1)  # (D, 3P)
            torques[t, h] = data.qfrc_inverse[hinge_dofs[h]] - to_hinges @ forces
    return torques


def reference_pd_feedforward(
    engine: MujocoRollout | None, clip: InteractionClip, torque_share: float = 1.0, velocity_share: float = 1.0
) -> np.ndarray:
    """(T, H, D) rad to add to the reference angles of ``clip`` as PD targets, so that the PD
    produces the reference's torques on the reference state: ``torque_share`` * tau / kp (tau of
    ``reference_joint_torques``) + ``velocity_share`` * kd / kp * reference hinge velocity (the
    damping then acts on the velocity error, not against the motion). ``engine`` may be None
    where ``torque_share`` is 0."""
    offsets = np.zeros((clip.num_frames, clip.num_persons, sk.NUM_DOFS))
    stiffness = sk.DOF_STIFFNESS.astype(np.float64)
    if velocity_share:
        offsets += velocity_share * (sk.DOF_DAMPING / stiffness) * np.moveaxis(clip.joint_velocities, 0, 1)
    if torque_share:
        offsets += torque_share * reference_joint_torques(engine, clip) / stiffness
    return offsets


def _foot_box_geoms(engine: MujocoRollout) -> np.ndarray:
    """(H, 4) the MuJoCo geom of each foot body (skeleton.FEET_BODY_NAMES order), per humanoid."""
    rows = {int(row): geom for geom, row in enumerate(engine._geom_row) if row >= 0}
    wanted = [[h * sk.NUM_BODIES + sk.BODY_NAMES.index(name) for name in sk.FEET_BODY_NAMES] for h in range(HUMANOIDS_PER_WORLD)]
    geoms = np.array([[rows[row] for row in per_humanoid] for per_humanoid in wanted])
    if not (engine.model.geom_type[geoms] == mujoco.mjtGeom.mjGEOM_BOX).all():
        raise RuntimeError("expected one box geom per foot body")
    return geoms
