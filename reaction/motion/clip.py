"""The canonical paired-motion clip: one file per interaction, on the project's humanoid, 30 fps.

File format (``.npz``, version 1). Arrays have a leading person axis P (2 for interactions:
0 actor, 1 reactor; 1 for single-person sources such as AMASS), then time T:

    root_pos_w      (P, T, 3)      pelvis origin, m
    root_quat_w     (P, T, 4)      pelvis rotation, x y z w
    joint_angles    (P, T, 69)     hinge angles, rad (3 per body, intrinsic XYZ)
    body_pos_w      (P, T, 24, 3)  body origins, m
    body_quat_w     (P, T, 24, 4)  body rotations, x y z w
    body_lin_vel_w  (P, T, 24, 3)  body origin velocities, m/s
    body_ang_vel_w  (P, T, 24, 3)  body angular velocities, rad/s
    joint_velocities(P, T, 69)     hinge rates, rad/s
    foot_contact    (P, T, 4)      L_Ankle, L_Toe, R_Ankle, R_Toe on the ground (bool)
    metadata        ()             JSON text: format_version, name, fps, roles, subjects, source, ...

Body quantities are derived from the root and joint angles by the humanoid's forward kinematics
(:meth:`InteractionClip.from_joint_angles`), so every clip is exactly reproducible by the humanoid.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from reaction.humanoid import skeleton as sk
from reaction.humanoid.kinematics import HumanoidKinematics
from reaction.humanoid.mjcf import HumanoidConfig
from reaction.io.files import atomic_path
from reaction.math import quat_conjugate, quat_mul, quat_to_axis_angle
from reaction.motion.errors import MotionDataError

FORMAT_VERSION = 1
CANONICAL_FPS = 30.0
FOOT_BODIES = tuple(sk.body_index(n) for n in sk.FEET_BODY_NAMES)  # L_Ankle, L_Toe, R_Ankle, R_Toe
# Body-origin heights (m) under which ankle / toe may touch the ground (rest: 0.072 / 0.016).
FOOT_CONTACT_HEIGHT_M = (0.10, 0.05, 0.10, 0.05)
FOOT_CONTACT_SPEED_M_S = 0.35

_ARRAYS: dict[str, tuple[int | None, ...]] = {
    "root_pos_w": (3,),
    "root_quat_w": (4,),
    "joint_angles": (sk.NUM_DOFS,),
    "body_pos_w": (sk.NUM_BODIES, 3),
    "body_quat_w": (sk.NUM_BODIES, 4),
    "body_lin_vel_w": (sk.NUM_BODIES, 3),
    "body_ang_vel_w": (sk.NUM_BODIES, 3),
    "joint_velocities": (sk.NUM_DOFS,),
    "foot_contact": (len(FOOT_BODIES),),
}


@dataclass
class InteractionClip:
    """One clip of P persons on the humanoid; arrays as in the module docstring (numpy)."""

    root_pos_w: np.ndarray
    root_quat_w: np.ndarray
    joint_angles: np.ndarray
    body_pos_w: np.ndarray
    body_quat_w: np.ndarray
    body_lin_vel_w: np.ndarray
    body_ang_vel_w: np.ndarray
    joint_velocities: np.ndarray
    foot_contact: np.ndarray
    fps: float = CANONICAL_FPS
    name: str = "clip"
    metadata: dict = field(default_factory=dict)

    @property
    def num_persons(self) -> int:
        return self.root_pos_w.shape[0]

    @property
    def num_frames(self) -> int:
        return self.root_pos_w.shape[1]

    @property
    def duration_s(self) -> float:
        return (self.num_frames - 1) / self.fps

    # ------------------------------------------------------------------------------------------
    @classmethod
    def from_joint_angles(
        cls,
        root_pos_w: np.ndarray | torch.Tensor,
        root_quat_w: np.ndarray | torch.Tensor,
        joint_angles: np.ndarray | torch.Tensor,
        fps: float = CANONICAL_FPS,
        name: str = "clip",
        metadata: dict | None = None,
        humanoid: HumanoidConfig | tuple[HumanoidConfig, ...] = HumanoidConfig(),
        source: str = "<memory>",
    ) -> InteractionClip:
        """Build a clip from (P, T, 3) root positions, (P, T, 4) rotations, (P, T, 69) angles;
        ``humanoid`` is the body of every person, or one per person (partners of other sizes)."""
        root_pos = torch.as_tensor(np.asarray(root_pos_w), dtype=torch.float64)
        root_quat = torch.as_tensor(np.asarray(root_quat_w), dtype=torch.float64)
        angles = torch.as_tensor(np.asarray(joint_angles), dtype=torch.float64)
        if root_pos.dim() != 3 or root_pos.shape[-1] != 3:
            raise MotionDataError(source, f"root positions must have shape (persons, frames, 3), got {tuple(root_pos.shape)}")
        persons, frames = root_pos.shape[:2]
        if tuple(root_quat.shape) != (persons, frames, 4):
            raise MotionDataError(source, f"root rotations must have shape {(persons, frames, 4)}, got {tuple(root_quat.shape)}")
        if tuple(angles.shape) != (persons, frames, sk.NUM_DOFS):
            raise MotionDataError(source, f"joint angles must have shape {(persons, frames, sk.NUM_DOFS)}, got {tuple(angles.shape)}")
        if frames < 2:
            raise MotionDataError(source, f"a clip needs at least 2 frames, got {frames}")
        for label, value in (("root positions", root_pos), ("root rotations", root_quat), ("joint angles", angles)):
            if not torch.isfinite(value).all():
                bad = int((~torch.isfinite(value)).reshape(persons, frames, -1).any(-1).nonzero()[0, 1])
                raise MotionDataError(source, f"{label} contain NaN or infinite values (first at frame {bad})")
        root_quat = root_quat / root_quat.norm(dim=-1, keepdim=True)
        bodies = (humanoid,) * persons if isinstance(humanoid, HumanoidConfig) else tuple(humanoid)
        if len(bodies) != persons:
            raise ValueError(f"{len(bodies)} humanoid configs for {persons} persons")
        per_person = [
            HumanoidKinematics(body, dtype=torch.float64).forward(root_pos[p : p + 1], root_quat[p : p + 1], angles[p : p + 1])
            for p, body in enumerate(bodies)
        ]  # fmt: skip
        body_pos = torch.cat([pos for pos, _ in per_person])
        body_quat = torch.cat([quat for _, quat in per_person])
        dt = 1.0 / fps
        body_lin_vel = _finite_difference(body_pos, dt)
        joint_velocities = _finite_difference(angles, dt)
        body_ang_vel = _angular_velocity(body_quat, dt)
        foot_contact = _foot_contact(body_pos, body_lin_vel)
        return cls(
            root_pos_w=root_pos.float().numpy(),
            root_quat_w=root_quat.float().numpy(),
            joint_angles=angles.float().numpy(),
            body_pos_w=body_pos.float().numpy(),
            body_quat_w=body_quat.float().numpy(),
            body_lin_vel_w=body_lin_vel.float().numpy(),
            body_ang_vel_w=body_ang_vel.float().numpy(),
            joint_velocities=joint_velocities.float().numpy(),
            foot_contact=foot_contact.numpy(),
            fps=float(fps),
            name=name,
            metadata=dict(metadata or {}),
        )

    def mirrored(self) -> InteractionClip:
        """The clip's left-right mirror image across the world's x-z plane (y negated), every
        person with left and right swapped: more training data of the same physics for a
        symmetric humanoid. Built from the mirrored root and hinge angles by the humanoid's
        kinematics, so it is as reproducible as any clip; SMPL's neutral body is not exactly
        symmetric, so its bodies lie within about 2 cm of the mirrored bodies of this clip."""
        root_quat = self.root_quat_w.astype(np.float64) * np.array([-1.0, 1.0, -1.0, 1.0])  # M R M, M = diag(1, -1, 1)
        hinges = self.joint_angles.astype(np.float64).reshape(self.num_persons, self.num_frames, sk.NUM_BODIES - 1, 3)
        twin = [body - 1 for body in sk.MIRRORED_BODY[1:]]  # hinge triples are numbered from body 1
        angles = (hinges[:, :, twin] * np.array(sk.MIRRORED_HINGE_SIGN)).reshape(self.joint_angles.shape)
        root_pos = self.root_pos_w.astype(np.float64) * np.array([1.0, -1.0, 1.0])
        metadata = {**self.metadata, "mirrored_from": self.name}
        return InteractionClip.from_joint_angles(root_pos, root_quat, angles, self.fps, f"{self.name}_mirrored", metadata, source=self.name)

    # ------------------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike, extra_arrays: dict[str, np.ndarray] | None = None) -> Path:
        """Write the clip (compressed npz, written atomically). ``extra_arrays`` ride along under
        the prefix ``extra_`` (e.g. a rollout's PD targets); ``load`` ignores them,
        ``load_extra_arrays`` reads them."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(".npz")
        meta = {"format_version": FORMAT_VERSION, "name": self.name, "fps": self.fps, **self.metadata}
        arrays = {key: getattr(self, key) for key in _ARRAYS}
        arrays.update({f"{EXTRA_PREFIX}{key}": np.asarray(value) for key, value in (extra_arrays or {}).items()})
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as handle:
                np.savez_compressed(handle, metadata=np.array(json.dumps(meta)), **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> InteractionClip:
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                contents = {key: data[key] for key in data.files}
        except FileNotFoundError:
            raise MotionDataError(path, "file does not exist") from None
        except Exception as error:
            raise MotionDataError(path, f"not a readable clip file ({error})") from None
        if "metadata" not in contents:
            raise MotionDataError(path, "missing 'metadata'")
        meta = json.loads(str(contents.pop("metadata")))
        version = meta.get("format_version")
        if version != FORMAT_VERSION:
            raise MotionDataError(path, f"clip format version {version} is not supported (this code reads {FORMAT_VERSION})")
        missing = [key for key in _ARRAYS if key not in contents]
        if missing:
            raise MotionDataError(path, f"missing arrays: {', '.join(missing)}")
        persons, frames = contents["root_pos_w"].shape[:2]
        for key, tail in _ARRAYS.items():
            if contents[key].shape != (persons, frames, *tail):
                raise MotionDataError(path, f"'{key}' has shape {contents[key].shape}, expected {(persons, frames, *tail)}")
            if key != "foot_contact" and not np.isfinite(contents[key]).all():
                raise MotionDataError(path, f"'{key}' contains NaN or infinite values")
        fps = float(meta.pop("fps"))
        name = str(meta.pop("name", path.stem))
        meta.pop("format_version")
        return cls(**{key: contents[key] for key in _ARRAYS}, fps=fps, name=name, metadata=meta)

    @staticmethod
    def load_extra_arrays(path: str | os.PathLike) -> dict[str, np.ndarray]:
        """The ``extra_arrays`` a clip file was saved with (empty if none)."""
        try:
            with np.load(path, allow_pickle=False) as data:
                return {key[len(EXTRA_PREFIX) :]: data[key] for key in data.files if key.startswith(EXTRA_PREFIX)}
        except FileNotFoundError:
            raise MotionDataError(path, "file does not exist") from None
        except Exception as error:
            raise MotionDataError(path, f"not a readable clip file ({error})") from None

    def describe(self) -> dict:
        """Summary numbers of the clip (what `physreaction data info` prints)."""
        pelvis = self.body_pos_w[:, :, 0]
        info = {
            "name": self.name,
            "persons": self.num_persons,
            "frames": self.num_frames,
            "fps": self.fps,
            "duration_s": round(self.duration_s, 3),
            "pelvis_height_m": {"min": float(pelvis[..., 2].min()), "max": float(pelvis[..., 2].max())},
            "lowest_body_origin_m": float(self.body_pos_w[..., 2].min()),
            "max_body_speed_m_s": float(np.linalg.norm(self.body_lin_vel_w, axis=-1).max()),
            "foot_contact_fraction": float(self.foot_contact.mean()),
        }
        if self.num_persons == 2:
            distance = np.linalg.norm(pelvis[0, :, :2] - pelvis[1, :, :2], axis=-1)
            info["partner_distance_m"] = {"min": float(distance.min()), "mean": float(distance.mean()), "max": float(distance.max())}
        info["joint_motion"] = self.joint_motion()
        info["balance"] = self.balance()
        info.update({k: v for k, v in self.metadata.items() if isinstance(v, (str, int, float, bool, list))})
        return info

    def joint_motion(self) -> dict:
        """How the hinge angles move: the largest frame-to-frame jump (rad) and joint speed
        (rad/s), with the DoF and frame where each occurs, and how many hinge values lie outside
        the humanoid's anatomical range (by more than 1 mrad). A jump near 2 pi is a wrapped angle;
        a jump over ``MAX_JOINT_JUMP_RAD`` is no human motion at 30 fps and no tracker follows it."""
        angles = self.joint_angles.astype(np.float64)
        jump = np.abs(np.diff(angles, axis=1)) if self.num_frames > 1 else np.zeros((self.num_persons, 1, sk.NUM_DOFS))
        person, frame, dof = np.unravel_index(int(jump.argmax()), jump.shape)
        speed = np.abs(self.joint_velocities)
        speed_at = np.unravel_index(int(speed.argmax()), speed.shape)
        outside = (angles < sk.DOF_LOWER_RAD - 1e-3) | (angles > sk.DOF_UPPER_RAD + 1e-3)
        return {
            "max_jump_rad": round(float(jump.max()), 4),
            "max_jump_at": {"person": int(person), "frame": int(frame), "dof": sk.DOF_NAMES[dof]},
            "max_speed_rad_s": round(float(speed.max()), 3),
            "max_speed_dof": sk.DOF_NAMES[int(speed_at[2])],
            "frame_steps_over_jump_limit": int((jump > MAX_JOINT_JUMP_RAD).sum()),
            "values_outside_range": int(outside.sum()),
        }

    def balance(self) -> list[dict]:
        """Per person, how far the zero-moment point leaves the feet (reaction.metrics.balance): a
        humanoid on its own feet cannot follow a motion whose ZMP lies outside its soles, as where
        partners hold and pull each other."""
        from reaction.metrics.balance import balance_report

        # The soles are the default humanoid's: a clip keeps its bodies' poses, not their sizes.
        return [balance_report(self.body_pos_w[p], self.body_quat_w[p], self.foot_contact[p], self.fps) for p in range(self.num_persons)]

    def joint_motion_warnings(self) -> list[str]:
        """Human-readable problems found by ``joint_motion`` (empty when the clip is fine)."""
        motion = self.joint_motion()
        warnings = []
        if motion["frame_steps_over_jump_limit"]:
            at = motion["max_jump_at"]
            warnings.append(
                f"{motion['frame_steps_over_jump_limit']} frame steps turn a hinge by more than {MAX_JOINT_JUMP_RAD:g} rad "
                f"(largest {motion['max_jump_rad']:.2f} rad: {at['dof']} of person {at['person']} at frame {at['frame']})"
            )
        if motion["values_outside_range"]:
            warnings.append(f"{motion['values_outside_range']} hinge values lie outside the humanoid's anatomical range")
        return warnings

    def person(self, index: int) -> InteractionClip:
        """A one-person clip of person ``index``."""
        arrays = {key: getattr(self, key)[index : index + 1] for key in _ARRAYS}
        return InteractionClip(**arrays, fps=self.fps, name=f"{self.name}#{index}", metadata=dict(self.metadata))


EXTRA_PREFIX = "extra_"
MAX_JOINT_JUMP_RAD = 1.0
"""A hinge turning more than this in one frame (30 rad/s at 30 fps) is flagged by ``data convert``."""


def _finite_difference(values: torch.Tensor, dt: float) -> torch.Tensor:
    """Central differences along time (axis 1), one-sided at the ends."""
    velocity = torch.empty_like(values)
    velocity[:, 1:-1] = (values[:, 2:] - values[:, :-2]) / (2 * dt)
    velocity[:, 0] = (values[:, 1] - values[:, 0]) / dt
    velocity[:, -1] = (values[:, -1] - values[:, -2]) / dt
    return velocity


def _angular_velocity(quat: torch.Tensor, dt: float) -> torch.Tensor:
    delta = quat_mul(quat[:, 1:], quat_conjugate(quat[:, :-1]))
    omega = quat_to_axis_angle(delta) / dt  # (P, T-1, ...) between frames
    result = torch.empty(*quat.shape[:-1], 3, dtype=quat.dtype)
    result[:, 1:-1] = 0.5 * (omega[:, 1:] + omega[:, :-1])
    result[:, 0] = omega[:, 0]
    result[:, -1] = omega[:, -1]
    return result


def _foot_contact(body_pos: torch.Tensor, body_lin_vel: torch.Tensor) -> torch.Tensor:
    feet = list(FOOT_BODIES)
    low = body_pos[..., feet, 2] < torch.tensor(FOOT_CONTACT_HEIGHT_M, dtype=body_pos.dtype)
    slow = body_lin_vel[..., feet, :].norm(dim=-1) < FOOT_CONTACT_SPEED_M_S
    return low & slow
