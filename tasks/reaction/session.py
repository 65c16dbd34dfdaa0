"""Online reaction synthesis, one step at a time (the product's streaming interface).

The caller owns the actor's motion: at every control step it hands over the actor's next
kinematic state (from a file, or a live source; nothing beyond the next step is needed). Both
humans are simulated in one world. The actor is driven toward the given state by PD targets equal
to its joint angles (or by PD targets the caller gives, e.g. a demo's recorded actions), the
reactor by the reactor policy reading s_sim_t = (actor now, reactor now, actor next). One pair runs
on MuJoCo's C library (``reaction.sim.mujoco_rollout``), far faster than real time on one core.

    session = ReactorSession.from_checkpoint("assets/reactor/reactor.pt")
    session.reset(actor=clip_state(clip, 0, person=0), reactor=clip_state(clip, 0, person=1))
    for frame in range(1, clip.num_frames):
        step = session.step(clip_state(clip, frame, person=0))
        step.reactor_pd_targets, step.body_pos_w  # (69,) rad, (2, 24, 3) m
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import torch

from reaction.humanoid import skeleton as sk
from reaction.learning.models import ReactorPolicy
from reaction.learning.states import policy_input
from reaction.motion.clip import InteractionClip
from reaction.sim.mujoco_rollout import STATE_SPEC, MujocoRollout
from reaction.sim.paired import SimConfig

_LOWER, _UPPER = np.asarray(sk.DOF_LOWER_RAD, dtype=np.float64), np.asarray(sk.DOF_UPPER_RAD, dtype=np.float64)
COORDINATE_SHAPES = {"root_pos_w": (3,), "root_quat_w": (4,), "joint_angles": (sk.NUM_DOFS,),
                     "root_lin_vel_w": (3,), "root_ang_vel_w": (3,), "joint_velocities": (sk.NUM_DOFS,)}  # fmt: skip
"""A human's kinematic state: root pose (m, xyzw), hinge angles (rad), root velocities in the world
(m/s of the pelvis origin, rad/s) and hinge rates (rad/s)."""


def clip_state(clip: InteractionClip, frame: int, person: int) -> dict[str, np.ndarray]:
    """One person's kinematic state at one frame of a canonical clip."""
    return {
        "root_pos_w": clip.root_pos_w[person, frame], "root_quat_w": clip.root_quat_w[person, frame],
        "joint_angles": clip.joint_angles[person, frame], "root_lin_vel_w": clip.body_lin_vel_w[person, frame, 0],
        "root_ang_vel_w": clip.body_ang_vel_w[person, frame, 0], "joint_velocities": clip.joint_velocities[person, frame],
    }  # fmt: skip


def check_state(name: str, state: dict) -> dict[str, np.ndarray]:
    """The state as float64 arrays of the documented shapes; a clear error for anything else."""
    missing = sorted(set(COORDINATE_SHAPES) - set(state))
    if missing:
        raise ValueError(f"{name}: missing {', '.join(missing)}")
    checked = {}
    for key, shape in COORDINATE_SHAPES.items():
        value = np.asarray(state[key], dtype=np.float64)
        if value.shape != shape:
            raise ValueError(f"{name}: {key} has shape {value.shape}, expected {shape}")
        if not np.isfinite(value).all():
            raise ValueError(f"{name}: {key} holds NaN or infinite values")
        checked[key] = value
    return checked


@dataclass
class ReactionStep:
    """What one control step produced."""

    reactor_pd_targets: np.ndarray  # (69,) rad, the policy's action
    actor_pd_targets: np.ndarray  # (69,) rad
    body_pos_w: np.ndarray  # (2, 24, 3) m, both humans after the step (actor first if actor_index 0)
    physics: np.ndarray  # MuJoCo's full physics state after the step


class ReactorSession:
    """One actor-reactor pair stepped online on the CPU (MuJoCo C backend)."""

    def __init__(
        self,
        policy: ReactorPolicy,
        actor_index: int = 0,
        sim_config: SimConfig | None = None,
        stochastic: bool = False,
        seed: int = 0,
    ):
        if actor_index not in (0, 1):
            raise ValueError(f"actor index must be 0 or 1, got {actor_index}")
        self.policy = policy.eval()
        self.actor, self.reactor = actor_index, 1 - actor_index
        self.engine = MujocoRollout(sim_config or SimConfig(num_worlds=1, cpu_solver="mujoco"), threads=1)
        model = self.engine.model
        self.data, self._scratch = mujoco.MjData(model), mujoco.MjData(model)
        # Body k + 1 of MuJoCo's model is body k % 24 of humanoid k // 24 (the world body is 0).
        if model.nbody != 1 + 2 * sk.NUM_BODIES:
            raise RuntimeError(f"unexpected MuJoCo body count {model.nbody}")
        self._root_of_body = model.body_rootid[1:]
        self.stochastic = stochastic
        self.generator = torch.Generator().manual_seed(seed)
        self._ready = False

    @classmethod
    def from_checkpoint(cls, path, **kwargs) -> ReactorSession:
        from tasks.reaction.training import load_reactor_policy

        policy, _ = load_reactor_policy(path)
        return cls(policy, **kwargs)

    def close(self) -> None:
        self.engine.close()

    def _people(self, actor: dict, reactor: dict) -> np.ndarray:
        """MuJoCo's physics state of the two humans given as kinematic states."""
        people = [None, None]
        people[self.actor], people[self.reactor] = actor, reactor
        return self.engine.initial_state(**{key: np.stack([p[key] for p in people]) for key in COORDINATE_SHAPES}).physics[0]

    def _bodies(self, data) -> tuple[np.ndarray, np.ndarray]:
        """Body origins (2, 24, 3) and their linear velocities (2, 24, 3) of ``data``'s state.
        MuJoCo's spatial velocities (cvel) are about each tree's centre of mass: moved to the
        body origins they equal the forward kinematics' derivative the demos' features use."""
        mujoco.mj_kinematics(self.engine.model, data)
        mujoco.mj_comPos(self.engine.model, data)
        mujoco.mj_comVel(self.engine.model, data)
        positions = data.xpos[1:]
        angular, linear = data.cvel[1:, :3], data.cvel[1:, 3:]
        velocities = linear + np.cross(angular, positions - data.subtree_com[self._root_of_body])
        return positions.reshape(2, sk.NUM_BODIES, 3), velocities.reshape(2, sk.NUM_BODIES, 3)

    def reset(self, actor: dict, reactor: dict) -> None:
        """Place both humans (kinematic states as ``clip_state`` gives them), at rest in the solver."""
        physics = self._people(check_state("actor", actor), check_state("reactor", reactor))
        mujoco.mj_resetData(self.engine.model, self.data)
        mujoco.mj_setState(self.engine.model, self.data, physics, STATE_SPEC)
        self._ready = True

    @property
    def physics(self) -> np.ndarray:
        """MuJoCo's full physics state of the pair now."""
        physics = np.empty(self.engine.state_size)
        mujoco.mj_getState(self.engine.model, self.data, physics, STATE_SPEC)
        return physics

    @torch.no_grad()
    def step(self, actor_next: dict, actor_pd_targets: np.ndarray | None = None) -> ReactionStep:
        """One control step: the reactor acts on (actor now, reactor now, ``actor_next``), the
        actor is driven toward ``actor_next`` (or by ``actor_pd_targets`` (69,) rad if given)."""
        if not self._ready:
            raise RuntimeError("reset the session before stepping it")
        actor_next = check_state("actor_next", actor_next)
        a, r = self.actor, self.reactor
        body_pos, body_vel = self._bodies(self.data)
        # The actor's next state through the same kinematics: a scratch copy with the actor moved.
        mujoco.mj_setState(self.engine.model, self._scratch, self._people(actor_next, actor_next), STATE_SPEC)
        next_pos, next_vel = self._bodies(self._scratch)
        root = self.data.qpos.reshape(2, -1)[r]
        s_sim = policy_input(*(torch.from_numpy(x) for x in (body_pos[a], body_vel[a], body_pos[r], body_vel[r], next_pos[a], next_vel[a])),
                             torch.from_numpy(root[:3].copy()), torch.from_numpy(root[[4, 5, 6, 3]].copy()))  # fmt: skip
        s_sim = s_sim.float()[None]
        self.last_observation = s_sim[0]  # (432,): what the policy saw, for inspection and tests
        action = self.policy.sample(s_sim, self.generator) if self.stochastic else self.policy(s_sim)
        # Targets past a hinge's range only push it into its limit: they are held at the range.
        reactor_targets = np.clip(action[0].double().numpy(), _LOWER, _UPPER)
        if actor_pd_targets is None:
            actor_targets = actor_next["joint_angles"]
        else:
            actor_targets = np.asarray(actor_pd_targets, dtype=np.float64)
            if actor_targets.shape != (sk.NUM_DOFS,) or not np.isfinite(actor_targets).all():
                raise ValueError(f"actor PD targets must be {sk.NUM_DOFS} finite angles, got shape {actor_targets.shape}")
        control = self.data.ctrl.reshape(2, sk.NUM_DOFS)
        control[a], control[r] = actor_targets, reactor_targets
        for _ in range(self.engine.decimation):
            mujoco.mj_step(self.engine.model, self.data)
        positions, _ = self._bodies(self.data)
        return ReactionStep(reactor_targets, actor_targets, positions.copy(), self.physics)


@dataclass
class ReactionRollout:
    clip: InteractionClip
    """the simulated motion of both humans, in the canonical clip format"""
    reactor_pd_targets: np.ndarray  # (T - 1, 69) rad
    metrics: dict


def react_clip(
    session: ReactorSession, clip: InteractionClip, steps: int | None = None, actor_pd_targets: np.ndarray | None = None
) -> ReactionRollout:
    """The reactor reacting to the clip's actor (person ``session.actor``) from the clip's first
    frame, for ``steps`` control steps (default: the whole clip). ``actor_pd_targets``
    (T - 1, 69) rad drive the actor instead of its reference angles (a demo's recorded actions)."""
    import time

    if abs(clip.fps - session.engine.config.control_hz) > 1e-6:
        raise ValueError(
            f"{clip.name}: clip is at {clip.fps:g} fps, the controller steps at {session.engine.config.control_hz:g} Hz"
        )
    if clip.num_persons != 2:
        raise ValueError(f"{clip.name}: a reaction needs a two-person clip (actor and reactor), this one has {clip.num_persons}")
    steps = clip.num_frames - 1 if steps is None else steps
    if not 1 <= steps <= clip.num_frames - 1:
        raise ValueError(
            f"{clip.name}: {steps} steps asked, the clip has {clip.num_frames - 1} (it is {clip.num_frames} frames long)"
        )
    a, r = session.actor, session.reactor
    session.reset(actor=clip_state(clip, 0, a), reactor=clip_state(clip, 0, r))
    physics = [session.physics]
    reactor_targets = np.empty((steps, sk.NUM_DOFS))
    start = time.perf_counter()
    for t in range(steps):  # online: each step sees the actor's next state only
        step = session.step(clip_state(clip, t + 1, a), None if actor_pd_targets is None else actor_pd_targets[t])
        physics.append(step.physics)
        reactor_targets[t] = step.reactor_pd_targets
    wall = time.perf_counter() - start
    c = session.engine.coordinates(np.stack(physics))  # (T, 2, ...)
    rollout = InteractionClip.from_joint_angles(
        np.moveaxis(c.root_pos_w, 0, 1), np.moveaxis(c.root_quat_w, 0, 1), np.moveaxis(c.joint_angles, 0, 1), fps=clip.fps,
        name=f"{clip.name}_reaction", metadata={"source_format": "rollout", "reference": clip.name, "actor_index": a, "roles": ["actor", "reactor"] if a == 0 else ["reactor", "actor"]},
    )  # fmt: skip
    metrics = reaction_metrics(rollout, clip, a)
    metrics["control_steps_per_s"] = steps / wall
    return ReactionRollout(rollout, reactor_targets, metrics)


def reaction_metrics(rollout: InteractionClip, clip: InteractionClip, actor_index: int) -> dict:
    """Falls, errors to the clip, jitter and closeness of a reaction rollout (its frames are the
    clip's first ones)."""
    from reaction.metrics.motion import fall_frame, mean_jerk, mpjpe_mm, partner_distance

    a, r = actor_index, 1 - actor_index
    frames = rollout.num_frames
    reactor_pos, actor_pos = rollout.body_pos_w[r], rollout.body_pos_w[a]
    fell = fall_frame(reactor_pos)
    gap = partner_distance(actor_pos, reactor_pos)
    return {
        "clip": clip.name, "steps": frames - 1, "seconds": (frames - 1) / clip.fps,
        "reactor_fell": fell is not None, "reactor_fall_s": None if fell is None else fell / clip.fps,
        "actor_fell": fall_frame(actor_pos) is not None,
        "reactor_mpjpe_to_reference_mm": mpjpe_mm(reactor_pos, clip.body_pos_w[r, :frames]),
        "actor_mpjpe_to_reference_mm": mpjpe_mm(actor_pos, clip.body_pos_w[a, :frames]),
        "reactor_jerk_m_per_s3": mean_jerk(reactor_pos, clip.fps),
        "reference_reactor_jerk_m_per_s3": mean_jerk(clip.body_pos_w[r, :frames], clip.fps),
        "min_partner_distance_m": float(gap.min()), "partner_proximity_share": float((gap < 0.15).mean()),
    }  # fmt: skip
