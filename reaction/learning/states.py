"""The human state the reactor's models see (method spec, "Quantities").

A human's state is its 24 body origins and their linear velocities, expressed in a frame on the
ground: the frame's root position with the height kept (x, y removed) and the frame's heading
(rotation about z) removed. Features, in this order: positions (24 x 3, m), then velocities
(24 x 3, m/s): STATE_FEATURES = 144 per human.

Which frame:
- the policy's input s_sim_t = (actor at t, reactor at t, actor at t + 1) is in the reactor's frame
  at t, so the partner's relative position is visible;
- the VAEs and the forward dynamics model see one human in its own frame at the same time (its
  canonical state). The paper's FDM maps s_t to s_t+1 of one human; giving s_t+1 in its own frame
  too makes F a map between states of one kind, so that F can be chained over K steps (the
  forecasting ablation) without frames drifting apart. The root's motion is still in the state:
  in the body velocities.
"""

from __future__ import annotations

import torch

from reaction.humanoid import skeleton as sk
from reaction.humanoid.kinematics import HumanoidKinematics
from reaction.math import quat_mul
from reaction.math.rotations import heading_angle

FEATURES_VERSION = "body-pos-vel-1"
"""what a reactor checkpoint records of the features it was trained on"""
STATE_FEATURES = 2 * 3 * sk.NUM_BODIES
"""per human: body positions and velocities, (24 x 3) each"""
SIM_INPUT_FEATURES = 3 * STATE_FEATURES
"""the policy's input: actor now, reactor now, actor next"""


def body_states(
    kinematics: HumanoidKinematics,
    root_pos_w: torch.Tensor,
    root_quat_w: torch.Tensor,
    root_lin_vel_w: torch.Tensor,
    root_ang_vel_w: torch.Tensor,
    joint_angles: torch.Tensor,
    joint_velocities: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Body origins (..., 24, 3) m and their linear velocities (..., 24, 3) m/s, world frame, from
    generalised coordinates (root pose (..., 3), (..., 4) xyzw; world-frame root velocities; 69 hinge
    angles and rates). The velocities are exact: the forward kinematics' derivative along the
    coordinates' rates (a Jacobian-vector product), not a finite difference."""
    zero = torch.zeros_like(root_ang_vel_w[..., :1])
    # d/dt q = 0.5 * (omega_w, 0) * q for a world-frame angular velocity.
    root_quat_rate = 0.5 * quat_mul(torch.cat([root_ang_vel_w, zero], dim=-1), root_quat_w)

    def positions(pos, quat, angles):
        return kinematics.forward(pos, quat, angles)[0]

    body_pos_w, body_vel_w = torch.func.jvp(
        positions, (root_pos_w, root_quat_w, joint_angles), (root_lin_vel_w, root_quat_rate, joint_velocities)
    )
    return body_pos_w, body_vel_w


def human_state(
    body_pos_w: torch.Tensor, body_vel_w: torch.Tensor, frame_pos_w: torch.Tensor, frame_quat_w: torch.Tensor
) -> torch.Tensor:
    """A human's state (..., 144) in a ground frame: body_pos_w, body_vel_w (..., 24, 3); the frame
    is at frame_pos_w (..., 3) (its height ignored) with the heading of frame_quat_w (..., 4)."""
    return _in_heading_frame(body_pos_w[..., None, :, :], body_vel_w[..., None, :, :], frame_pos_w, frame_quat_w)[..., 0, :]


def _in_heading_frame(
    body_pos_w: torch.Tensor, body_vel_w: torch.Tensor, frame_pos_w: torch.Tensor, frame_quat_w: torch.Tensor
) -> torch.Tensor:
    """The states (..., K, 144) of K humans (..., K, 24, 3) in one ground frame per leading index
    (frame_pos_w (..., 3), frame_quat_w (..., 4)). The heading frame differs from the world by a
    rotation about z, applied as a 2-D rotation of x and y: a few operations on the whole batch,
    which matters in the synthesis loop, where every small operation is a kernel launch."""
    heading = heading_angle(frame_quat_w)[..., None, None]  # (..., 1, 1)
    cos, sin = torch.cos(heading), torch.sin(heading)
    offset = body_pos_w - torch.nn.functional.pad(frame_pos_w[..., None, None, :2], (0, 1))  # the height is kept

    def to_frame(vectors: torch.Tensor) -> torch.Tensor:
        x, y, z = vectors.unbind(-1)
        return torch.stack([cos * x + sin * y, cos * y - sin * x, z], dim=-1).flatten(-2)

    return torch.cat([to_frame(offset), to_frame(body_vel_w)], dim=-1)


def state_positions(state: torch.Tensor) -> torch.Tensor:
    """The body positions (..., 24, 3) of states (..., 144)."""
    return state[..., : 3 * sk.NUM_BODIES].unflatten(-1, (sk.NUM_BODIES, 3))


_MIRRORED_BODY = list(sk.MIRRORED_BODY)  # a list: Torch reads a tuple index as one index per dimension


def mirror_state(state: torch.Tensor) -> torch.Tensor:
    """The left-right mirror image of states (..., 144k): every block of 144 features is a human
    in a heading frame (x forward, y left), mirrored across its x-z plane: y negated, left and
    right bodies swapped. Exact for a left-right symmetric humanoid; SMPL's neutral body is
    symmetric to about a centimetre (14 mm at the head, at rest)."""
    blocks = state.unflatten(-1, (-1, 2, sk.NUM_BODIES, 3))[..., _MIRRORED_BODY, :]
    sign = torch.tensor([1.0, -1.0, 1.0], dtype=state.dtype, device=state.device)
    return (blocks * sign).flatten(-4)


def mirror_action(action: torch.Tensor) -> torch.Tensor:
    """The mirror image of hinge angles or PD targets (..., 69): the body frames are aligned with
    the root's at rest, so mirroring across the x-z plane turns Rx(a) Ry(b) Rz(c) into
    Rx(-a) Ry(b) Rz(-c) of the twin body (as the right side's joint ranges mirror the left's)."""
    hinges = action.unflatten(-1, (sk.NUM_BODIES - 1, 3))
    twin = [body - 1 for body in _MIRRORED_BODY[1:]]  # hinge triples are numbered from body 1
    sign = torch.tensor(sk.MIRRORED_HINGE_SIGN, dtype=action.dtype, device=action.device)
    return (hinges[..., twin, :] * sign).flatten(-2)


def policy_input(
    actor_pos_w: torch.Tensor,
    actor_vel_w: torch.Tensor,
    reactor_pos_w: torch.Tensor,
    reactor_vel_w: torch.Tensor,
    actor_next_pos_w: torch.Tensor,
    actor_next_vel_w: torch.Tensor,
    reactor_root_pos_w: torch.Tensor,
    reactor_root_quat_w: torch.Tensor,
) -> torch.Tensor:
    """s_sim_t (..., 432): the actor now, the reactor now and the actor next, in the reactor's
    frame now. Body positions and velocities (..., 24, 3) in the world; the reactor's root
    (..., 3), (..., 4) xyzw. Training (from demos) and synthesis (from the simulation) both call
    this, so the policy sees the same features in both."""
    humans_pos_w = torch.stack([actor_pos_w, reactor_pos_w, actor_next_pos_w], dim=-3)  # (..., 3, 24, 3)
    humans_vel_w = torch.stack([actor_vel_w, reactor_vel_w, actor_next_vel_w], dim=-3)
    return _in_heading_frame(humans_pos_w, humans_vel_w, reactor_root_pos_w, reactor_root_quat_w).flatten(-2)
