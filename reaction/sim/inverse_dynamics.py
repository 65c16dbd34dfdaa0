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
import torch

from reaction.humanoid import skeleton as sk
from reaction.math.rotations import quat_conjugate, quat_mul, quat_to_axis_angle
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
    # Velocities in MuJoCo's tangent space (root linear in the world frame, angular in the body
    # frame, as mj_differentiatePos gives them), central differences.
    frames = np.arange(T)
    before, after = np.maximum(frames - 1, 0), np.minimum(frames + 1, T - 1)
    span_s = np.maximum(after - before, 1)[:, None] * dt  # (T, 1)
    root_quat_w = torch.as_tensor(clip.root_quat_w, dtype=torch.float64)  # (H, T, 4) x, y, z, w
    turn_b = quat_to_axis_angle(quat_mul(quat_conjugate(root_quat_w[:, before]), root_quat_w[:, after])).numpy()
    root_pos_w, joint_angles = clip.root_pos_w.astype(np.float64), clip.joint_angles.astype(np.float64)
    qvel = np.concatenate([root_pos_w[:, after] - root_pos_w[:, before], turn_b, joint_angles[:, after] - joint_angles[:, before]], axis=-1)  # (H, T, VELOCITIES)
    qvel = smooth_in_time(np.moveaxis(qvel, 0, 1).reshape(T, H * VELOCITIES) / span_s, smooth_s * clip.fps)
    qacc = smooth_in_time(np.gradient(qvel, dt, axis=0), smooth_s * clip.fps)

    foot_geoms = _foot_box_geoms(engine)  # (H, 4) geom ids
    root_dofs = np.arange(H)[:, None] * VELOCITIES + np.arange(6)  # (H, 6)
    hinge_dofs = np.arange(H)[:, None] * VELOCITIES + 6 + np.arange(D)  # (H, D)
    humanoid_dofs = np.arange(H)[:, None] * VELOCITIES + np.arange(VELOCITIES)  # (H, 6 + D)
    # Which of its humanoid's dofs move each foot body (the body's chain up to the root).
    chain = np.zeros((H, foot_geoms.shape[1], VELOCITIES), dtype=bool)
    for h, geoms in enumerate(foot_geoms):
        for g, geom in enumerate(geoms):
            body = model.geom_bodyid[geom]
            while body > 0:
                first = model.body_dofadr[body]
                chain[h, g, first - h * VELOCITIES : first - h * VELOCITIES + model.body_dofnum[body]] = True
                body = model.body_parentid[body]
    root_bodies = model.body_rootid[model.geom_bodyid[foot_geoms[:, 0]]]  # (H,)
    # mj_inverse per frame (the only per-frame call), its outputs gathered for the batched rest.
    qfrc = np.zeros((T, model.nv))
    cdof = np.zeros((T, model.nv, 6))  # MuJoCo's com-based dof motions: rotation, translation
    subtree_com = np.zeros((T, H, 3))
    geom_pos = np.zeros((T, *foot_geoms.shape, 3))
    geom_rot = np.zeros((T, *foot_geoms.shape, 3, 3))
    for t in range(T):
        data.qpos[:], data.qvel[:], data.qacc[:] = qpos[t], qvel[t], qacc[t]
        mujoco.mj_inverse(model, data)
        qfrc[t], cdof[t], subtree_com[t] = data.qfrc_inverse, data.cdof, data.subtree_com[root_bodies]
        geom_pos[t], geom_rot[t] = data.geom_xpos[foot_geoms], data.geom_xmat[foot_geoms].reshape(*foot_geoms.shape, 3, 3)
    # The bottom corners of each foot box: (T, H, 4 boxes, 8, 3), the 4 nearest the ground kept.
    corner_signs = np.array([[sx, sy, sz] for sx in (-1.0, 1.0) for sy in (-1.0, 1.0) for sz in (-1.0, 1.0)])  # (8, 3)
    corners_b = corner_signs * model.geom_size[foot_geoms][:, :, None, :]  # (H, 4, 8, 3) in the box's frame
    corners = geom_pos[..., None, :] + np.einsum("hgcj,thgij->thgci", corners_b, geom_rot)
    lowest = np.argsort(corners[..., 2], axis=-1)[..., :CORNERS_PER_FOOT_BOX]
    corners = np.take_along_axis(corners, lowest[..., None], axis=-2)  # (T, H, 4, 4, 3)
    # A point's Jacobian as mj_jac makes it: column j = translation_j + rotation_j x (point - subtree
    # com) over the dofs of the body's chain (MuJoCo's com-based dof motions, cdof).
    motion = cdof[:, humanoid_dofs]  # (T, H, 6 + D, 6)
    offset = (corners - subtree_com[:, :, None, None, :]).reshape(T, H, -1, 3)  # (T, H, P, 3), P = 16 corners
    root_motion = motion[:, :, :6]  # the root's dofs move every foot
    to_root = root_motion[:, :, None, :, 3:] + np.cross(root_motion[:, :, None, :, :3], offset[:, :, :, None, :])  # (T, H, P, 6, 3)
    weight = np.exp(-np.clip(corners[..., 2].reshape(T, H, -1), 0.0, None) / corner_height_m)  # (T, H, P), by corner height
    # Weighted least-norm forces f_p with sum_p J_p^T f_p = the root's wrench.
    to_root = to_root.transpose(0, 1, 3, 2, 4).reshape(T, H, 6, -1)  # (T, H, 6, 3P)
    weight = np.repeat(weight, 3, axis=-1)[:, :, None, :]  # (T, H, 1, 3P)
    gram = (to_root * weight) @ to_root.swapaxes(-1, -2) + 1e-9 * np.eye(6)
    multipliers = np.linalg.solve(gram, qfrc[:, root_dofs][..., None])  # (T, H, 6, 1)
    forces = (weight * (multipliers.swapaxes(-1, -2) @ to_root)).reshape(T, H, -1, 3)  # (T, H, P, 3)
    # On the hinges, J^T f per foot box is its force and moment about the subtree com through the
    # chain's dof motions: translation . F + rotation . M.
    forces_box = forces.reshape(T, H, foot_geoms.shape[1], CORNERS_PER_FOOT_BOX, 3)
    force = forces_box.sum(3)  # (T, H, 4, 3)
    moment = np.cross(offset.reshape(forces_box.shape), forces_box).sum(3)  # (T, H, 4, 3)
    hinge_motion = motion[:, :, 6:]  # (T, H, D, 6)
    through_feet = hinge_motion[..., 3:] @ force.swapaxes(-1, -2) + hinge_motion[..., :3] @ moment.swapaxes(-1, -2)  # (T, H, D, 4)
    return qfrc[:, hinge_dofs] - (through_feet * chain[None, :, :, 6:].swapaxes(-1, -2)).sum(-1)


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
