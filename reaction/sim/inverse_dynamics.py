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

A library's clips go through in batches of frames: ``mj_inverse`` per frame from MuJoCo's C
library on the CPU (threads over batches), MuJoCo-Warp's ``inverse`` with one world per frame on a
GPU; the rest, differencing, smoothing and the foot support, is computed for a whole batch at once.

Shapes: T frames, H = 2 humanoids, D = 69 hinges.
"""

from __future__ import annotations

import copy
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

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


@dataclass
class _FramePhysics:
    """What ``mj_inverse`` gives per frame and the foot support needs (torch, float64, N frames)."""

    qfrc_inverse: torch.Tensor  # (N, nv)
    cdof: torch.Tensor  # (N, nv, 6) MuJoCo's com-based dof motions: rotation, translation
    subtree_com: torch.Tensor  # (N, H, 3) each humanoid's centre of mass
    foot_pos: torch.Tensor  # (N, H, 4, 3) foot box centres
    foot_rot: torch.Tensor  # (N, H, 4, 3, 3) foot box rotations


class _FootSupport:
    """The paired model's foot boxes and kinematic chains, the constant part of the foot support."""

    def __init__(self, engine: MujocoRollout, corner_height_m: float):
        model = engine.model
        H = HUMANOIDS_PER_WORLD
        self.foot_geoms = _foot_box_geoms(engine)  # (H, 4) geom ids
        self.root_bodies = model.body_rootid[model.geom_bodyid[self.foot_geoms[:, 0]]]  # (H,)
        self.root_dofs = np.arange(H)[:, None] * VELOCITIES + np.arange(6)  # (H, 6)
        self.hinge_dofs = np.arange(H)[:, None] * VELOCITIES + 6 + np.arange(sk.NUM_DOFS)  # (H, D)
        self.humanoid_dofs = np.arange(H)[:, None] * VELOCITIES + np.arange(VELOCITIES)  # (H, 6 + D)
        # Which of its humanoid's dofs move each foot body (the body's chain up to the root).
        chain = np.zeros((H, self.foot_geoms.shape[1], VELOCITIES), dtype=bool)
        for h, geoms in enumerate(self.foot_geoms):
            for g, geom in enumerate(geoms):
                body = model.geom_bodyid[geom]
                while body > 0:
                    first = model.body_dofadr[body]
                    chain[h, g, first - h * VELOCITIES : first - h * VELOCITIES + model.body_dofnum[body]] = True
                    body = model.body_parentid[body]
        self.hinge_chain = torch.from_numpy(chain[:, :, 6:].swapaxes(-1, -2).copy())  # (H, D, 4)
        corner_signs = np.array([[sx, sy, sz] for sx in (-1.0, 1.0) for sy in (-1.0, 1.0) for sz in (-1.0, 1.0)])  # (8, 3)
        self.corners_b = torch.from_numpy(corner_signs * model.geom_size[self.foot_geoms][:, :, None, :])  # (H, 4, 8, 3)
        self.corner_height_m = corner_height_m

    def hinge_torques(self, frames: _FramePhysics) -> torch.Tensor:
        """(N, H, D) N*m: qfrc_inverse on the hinges less J^T f of the foot forces that carry the
        roots' wrenches, every frame at once on the frames' device."""
        device = frames.qfrc_inverse.device
        N, H = frames.qfrc_inverse.shape[0], HUMANOIDS_PER_WORLD
        # The bottom corners of each foot box: (N, H, 4 boxes, 8, 3), the 4 nearest the ground kept.
        corners = frames.foot_pos[..., None, :] + torch.einsum("hgcj,nhgij->nhgci", self.corners_b.to(device), frames.foot_rot)
        lowest = corners[..., 2].argsort(dim=-1)[..., :CORNERS_PER_FOOT_BOX]
        corners = corners.gather(-2, lowest[..., None].expand(*lowest.shape, 3))  # (N, H, 4, 4, 3)
        # A point's Jacobian as mj_jac makes it: column j = translation_j + rotation_j x (point -
        # subtree com) over the dofs of the body's chain.
        motion = frames.cdof[:, torch.from_numpy(self.humanoid_dofs).to(device)]  # (N, H, 6 + D, 6)
        offset = (corners - frames.subtree_com[:, :, None, None, :]).reshape(N, H, -1, 3)  # (N, H, P, 3), P = 16 corners
        root_motion = motion[:, :, :6]  # the root's dofs move every foot
        to_root = root_motion[:, :, None, :, 3:] + torch.cross(root_motion[:, :, None, :, :3], offset[:, :, :, None, :].expand(-1, -1, -1, 6, -1), dim=-1)  # (N, H, P, 6, 3)
        weight = torch.exp(-corners[..., 2].reshape(N, H, -1).clamp(min=0.0) / self.corner_height_m)  # (N, H, P), by corner height
        # Weighted least-norm forces f_p with sum_p J_p^T f_p = the root's wrench.
        to_root = to_root.permute(0, 1, 3, 2, 4).reshape(N, H, 6, -1)  # (N, H, 6, 3P)
        weight = weight.repeat_interleave(3, dim=-1)[:, :, None, :]  # (N, H, 1, 3P)
        gram = (to_root * weight) @ to_root.transpose(-1, -2) + 1e-9 * torch.eye(6, dtype=to_root.dtype, device=device)
        root_wrench = frames.qfrc_inverse[:, torch.from_numpy(self.root_dofs).to(device)]  # (N, H, 6)
        multipliers = torch.linalg.solve(gram, root_wrench[..., None])  # (N, H, 6, 1)
        forces = (weight * (multipliers.transpose(-1, -2) @ to_root)).reshape(N, H, -1, CORNERS_PER_FOOT_BOX, 3)  # (N, H, 4, 4, 3)
        # On the hinges, J^T f per foot box is its force and moment about the subtree com through the
        # chain's dof motions: translation . F + rotation . M.
        force = forces.sum(3)  # (N, H, 4, 3)
        moment = torch.cross(offset.reshape(forces.shape), forces, dim=-1).sum(3)  # (N, H, 4, 3)
        hinge_motion = motion[:, :, 6:]  # (N, H, D, 6)
        through_feet = hinge_motion[..., 3:] @ force.transpose(-1, -2) + hinge_motion[..., :3] @ moment.transpose(-1, -2)  # (N, H, D, 4)
        hinge_qfrc = frames.qfrc_inverse[:, torch.from_numpy(self.hinge_dofs).to(device)]
        return hinge_qfrc - (through_feet * self.hinge_chain.to(device)).sum(-1)


def _generalized_motion(clips: list[InteractionClip], smooth_s: float, device: torch.device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(N, nq), (N, nv), (N, nv) float64 on ``device``, N the clips' frames one after the other:
    the paired model's coordinates of ``clips`` (one frame rate) and their velocities and
    accelerations, differenced and smoothed in time within each clip. On a GPU the differences and
    the smoothing (a gather per kernel tap) are the card's: on the host they took 0.28 s of every
    16,384 frames (this project's 2-core CPU), most of a whole library's inverse dynamics there."""
    for clip in clips:
        if clip.num_persons != HUMANOIDS_PER_WORLD:
            raise ValueError(f"{clip.name}: inverse dynamics of the paired world takes two persons, got {clip.num_persons}")
    fps = clips[0].fps
    if any(clip.fps != fps for clip in clips):
        raise ValueError("the clips of one batch share a frame rate")
    H, dt = HUMANOIDS_PER_WORLD, 1.0 / fps

    def gather(name: str) -> torch.Tensor:
        return torch.from_numpy(np.concatenate([getattr(clip, name) for clip in clips], axis=1)).to(device, torch.float64)

    root_pos_w, root_quat_w, joint_angles = gather("root_pos_w"), gather("root_quat_w"), gather("joint_angles")  # (H, N, ...), x, y, z, w
    N = root_pos_w.shape[1]
    qpos = torch.cat([root_pos_w, root_quat_w[..., [3, 0, 1, 2]], joint_angles], dim=-1)  # (H, N, COORDS)
    qpos = qpos.transpose(0, 1).reshape(N, H * COORDS)
    # Each frame's clip bounds, so that differences and the smoothing never reach into a neighbour.
    lengths = np.array([clip.num_frames for clip in clips])
    first = np.repeat(np.cumsum(lengths) - lengths, lengths)
    last = first + np.repeat(lengths, lengths) - 1
    frames = np.arange(N)
    before, after = np.maximum(frames - 1, first), np.minimum(frames + 1, last)
    span_s = torch.from_numpy(np.maximum(after - before, 1)[:, None] * dt).to(device)  # (N, 1)
    before, after = torch.from_numpy(before).to(device), torch.from_numpy(after).to(device)

    def difference(values: torch.Tensor) -> torch.Tensor:  # central inside a clip, one-sided at its ends (np.gradient's)
        return (values[after] - values[before]) / span_s

    def smooth(values: torch.Tensor) -> torch.Tensor:
        return smooth_in_time(values, smooth_s * fps, lengths)

    # Velocities in MuJoCo's tangent space (root linear in the world frame, angular in the body
    # frame, as mj_differentiatePos gives them), central differences.
    turn_b = quat_to_axis_angle(quat_mul(quat_conjugate(root_quat_w[:, before]), root_quat_w[:, after]))
    qvel = torch.cat([root_pos_w[:, after] - root_pos_w[:, before], turn_b, joint_angles[:, after] - joint_angles[:, before]], dim=-1)  # (H, N, VELOCITIES)
    qvel = smooth(qvel.transpose(0, 1).reshape(N, H * VELOCITIES) / span_s)
    qacc = smooth(difference(qvel))
    return qpos, qvel, qacc


def _inverse_model(engine: MujocoRollout) -> mujoco.MjModel:
    model = copy.deepcopy(engine.model)
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT  # the feet are added by hand
    return model


def _mujoco_frame_physics(model: mujoco.MjModel, support: _FootSupport, qpos: np.ndarray, qvel: np.ndarray, qacc: np.ndarray) -> _FramePhysics:
    """MuJoCo's C ``mj_inverse``, one frame at a time. The Python around each call holds the GIL
    (about 25 us of the 0.1 ms a frame on this project's CPU), so it copies whole rows and leaves
    the gathering to the batched rest."""
    data = mujoco.MjData(model)
    T = qpos.shape[0]
    qfrc, cdof = np.zeros((T, model.nv)), np.zeros((T, model.nv, 6))
    subtree_com, geom_xpos, geom_xmat = np.zeros((T, model.nbody, 3)), np.zeros((T, model.ngeom, 3)), np.zeros((T, model.ngeom, 9))
    for t in range(T):
        data.qpos[:], data.qvel[:], data.qacc[:] = qpos[t], qvel[t], qacc[t]
        mujoco.mj_inverse(model, data)
        qfrc[t], cdof[t], subtree_com[t], geom_xpos[t], geom_xmat[t] = data.qfrc_inverse, data.cdof, data.subtree_com, data.geom_xpos, data.geom_xmat
    feet = support.foot_geoms
    return _FramePhysics(
        torch.from_numpy(qfrc), torch.from_numpy(cdof), torch.from_numpy(subtree_com[:, support.root_bodies]),
        torch.from_numpy(geom_xpos[:, feet]), torch.from_numpy(geom_xmat[:, feet].reshape(T, *feet.shape, 3, 3)),
    )  # fmt: skip


class _WarpFramePhysics:
    """MuJoCo-Warp's ``inverse`` with one world per frame: a whole library's frames in a few
    launches on a GPU (float32; the C library's float64 agrees to about 1e-6 of the torques)."""

    def __init__(self, model: mujoco.MjModel, support: _FootSupport, device: torch.device, frames_per_launch: int):
        import mujoco_warp
        import warp as wp

        self._wp, self._mjw, self.support, self.frames_per_launch = wp, mujoco_warp, support, frames_per_launch
        self.device = device
        with wp.ScopedDevice(str(device)):
            self.model = mujoco_warp.put_model(model)
            self.model.opt.run_collision_detection = False  # constraints are off: nothing touches
            self.data = mujoco_warp.make_data(model, nworld=frames_per_launch, nconmax=0, njmax=0)  # about 120 kB a world
        wp.synchronize_device(str(device))  # made on Warp's stream, used on Torch's

    def __call__(self, qpos: torch.Tensor, qvel: torch.Tensor, qacc: torch.Tensor) -> _FramePhysics:
        wp = self._wp
        if self.device.type != "cuda":
            return self._solve(qpos, qvel, qacc)
        # Warp's launches on Torch's stream, ordered with the copies in and out.
        with wp.ScopedStream(wp.stream_from_torch(torch.cuda.current_stream(self.device)), sync_enter=False):
            return self._solve(qpos, qvel, qacc)

    def _solve(self, qpos: torch.Tensor, qvel: torch.Tensor, qacc: torch.Tensor) -> _FramePhysics:
        wp, support, N = self._wp, self.support, self.frames_per_launch
        feet = torch.from_numpy(support.foot_geoms).to(self.device)
        roots = torch.from_numpy(support.root_bodies).to(self.device)
        parts: list[list[torch.Tensor]] = [[] for _ in range(5)]
        for first in range(0, qpos.shape[0], N):
            count = min(N, qpos.shape[0] - first)
            for field, values in (("qpos", qpos), ("qvel", qvel), ("qacc", qacc)):
                target = wp.to_torch(getattr(self.data, field))
                target[:count] = values[first : first + count]
            self._mjw.inverse(self.model, self.data)
            fields = ("qfrc_inverse", "cdof", "subtree_com", "geom_xpos", "geom_xmat")
            qfrc, cdof, com, xpos, xmat = (wp.to_torch(getattr(self.data, f))[:count].double() for f in fields)
            for part, value in zip(parts, (qfrc, cdof, com[:, roots], xpos[:, feet], xmat[:, feet])):
                part.append(value.clone())
        return _FramePhysics(*(torch.cat(part) for part in parts))


def library_joint_torques(
    engine: MujocoRollout,
    clips: list[InteractionClip],
    device: str | torch.device = "cpu",
    smooth_s: float = 0.05,
    corner_height_m: float = 0.02,
    frames_per_batch: int | None = None,
    threads: int | None = None,
) -> list[np.ndarray]:
    """Per clip (T, H, D) N*m: the hinge torques that produce it (both partners) on the feet.

    ``smooth_s``: Gaussian sigma on the velocities and accelerations; ``corner_height_m``: a foot
    corner at height z carries weight in proportion to exp(-max(z, 0) / corner_height_m).
    On CUDA, the clips' frames go through MuJoCo-Warp's inverse dynamics ``frames_per_batch``
    (default 16,384) at a time; on the CPU, through MuJoCo's C library, batches of 1,024 frames on
    ``threads`` threads (default: the cores; MuJoCo and Torch release the GIL)."""
    device = torch.device(device)
    if frames_per_batch is None:
        frames_per_batch = 16384 if device.type == "cuda" else 1024
    support = _FootSupport(engine, corner_height_m)
    model = _inverse_model(engine)
    # Clips in batches of about frames_per_batch frames of one frame rate (a longer clip alone).
    batches: list[list[int]] = [[]]
    frames_in_batch = 0
    for index, clip in enumerate(clips):
        if batches[-1] and (frames_in_batch + clip.num_frames > frames_per_batch or clip.fps != clips[batches[-1][0]].fps):
            batches.append([])
            frames_in_batch = 0
        batches[-1].append(index)
        frames_in_batch += clip.num_frames
    frame_physics = None
    if device.type == "cuda":  # as many worlds as the largest batch has frames, not the cap: 120 kB each
        largest = max((sum(clips[i].num_frames for i in batch) for batch in batches), default=1)
        frame_physics = _WarpFramePhysics(model, support, device, largest)

    def batch_torques(batch: list[int]) -> list[np.ndarray]:
        if frame_physics is not None:
            physics = frame_physics(*_generalized_motion([clips[i] for i in batch], smooth_s, device))
        else:
            motion = _generalized_motion([clips[i] for i in batch], smooth_s, torch.device("cpu"))
            physics = _mujoco_frame_physics(model, support, *(values.numpy() for values in motion))
        torques = support.hinge_torques(physics).cpu().numpy()
        return np.split(torques, np.cumsum([clips[i].num_frames for i in batch])[:-1])

    if frame_physics is not None or len(batches) == 1:
        per_batch = [batch_torques(batch) for batch in batches if batch]
    else:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
        with ThreadPoolExecutor(max_workers=min(len(batches), threads or cores)) as pool:
            per_batch = list(pool.map(batch_torques, batches))
    return [torques for batch in per_batch for torques in batch]


def reference_joint_torques(
    engine: MujocoRollout, clip: InteractionClip, smooth_s: float = 0.05, corner_height_m: float = 0.02
) -> np.ndarray:
    """(T, H, D) N*m: ``library_joint_torques`` of one clip, on the CPU."""
    return library_joint_torques(engine, [clip], "cpu", smooth_s, corner_height_m)[0]


def library_pd_feedforward(
    engine: MujocoRollout | None, clips: list[InteractionClip], torque_share: float = 1.0, velocity_share: float = 1.0,
    device: str | torch.device = "cpu",
) -> list[np.ndarray]:
    """Per clip (T, H, D) rad to add to its reference angles as PD targets, so that the PD produces
    the reference's torques on the reference state: ``torque_share`` * tau / kp (tau of
    ``library_joint_torques``, on ``device``) + ``velocity_share`` * kd / kp * reference hinge
    velocity (the damping then acts on the velocity error, not against the motion). ``engine``
    may be None where ``torque_share`` is 0."""
    stiffness = sk.DOF_STIFFNESS.astype(np.float64)
    offsets = [np.zeros((clip.num_frames, clip.num_persons, sk.NUM_DOFS)) for clip in clips]
    if velocity_share:
        for clip_offsets, clip in zip(offsets, clips):
            clip_offsets += velocity_share * (sk.DOF_DAMPING / stiffness) * np.moveaxis(clip.joint_velocities, 0, 1)
    if torque_share:
        for clip_offsets, torques in zip(offsets, library_joint_torques(engine, clips, device)):
            clip_offsets += torque_share * torques / stiffness
    return offsets


def reference_pd_feedforward(
    engine: MujocoRollout | None, clip: InteractionClip, torque_share: float = 1.0, velocity_share: float = 1.0
) -> np.ndarray:
    """(T, H, D) rad: ``library_pd_feedforward`` of one clip, on the CPU."""
    return library_pd_feedforward(engine, [clip], torque_share, velocity_share)[0]


def _foot_box_geoms(engine: MujocoRollout) -> np.ndarray:
    """(H, 4) the MuJoCo geom of each foot body (skeleton.FEET_BODY_NAMES order), per humanoid."""
    rows = {int(row): geom for geom, row in enumerate(engine._geom_row) if row >= 0}
    wanted = [[h * sk.NUM_BODIES + sk.BODY_NAMES.index(name) for name in sk.FEET_BODY_NAMES] for h in range(HUMANOIDS_PER_WORLD)]
    geoms = np.array([[rows[row] for row in per_humanoid] for per_humanoid in wanted])
    if not (engine.model.geom_type[geoms] == mujoco.mjtGeom.mjGEOM_BOX).all():
        raise RuntimeError("expected one box geom per foot body")
    return geoms
