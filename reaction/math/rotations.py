"""Rotations in the project's one convention.

Quaternions are (x, y, z, w), unit norm, Hamilton product, and rotate column vectors:
``v_w = quat_apply(q_wb, v_b)`` takes a body-frame vector into the world frame. Euler angles are
intrinsic XYZ (the three hinges of every humanoid joint, applied x first): R = Rx(a) @ Ry(b) @ Rz(c).
All functions are batched over arbitrary leading dimensions and differentiable.
"""

from __future__ import annotations

import torch

_EPS = 1e-8


def quat_normalize(q: torch.Tensor) -> torch.Tensor:
    return q / q.norm(dim=-1, keepdim=True).clamp_min(_EPS)


def quat_conjugate(q: torch.Tensor) -> torch.Tensor:
    return torch.cat([-q[..., :3], q[..., 3:]], dim=-1)


def quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product a * b of (..., 4) xyzw quaternions (apply b first, then a)."""
    ax, ay, az, aw = a.unbind(-1)
    bx, by, bz, bw = b.unbind(-1)
    return torch.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        dim=-1,
    )


def quat_apply(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate (..., 3) vectors by (..., 4) quaternions."""
    xyz, w = q[..., :3], q[..., 3:]
    t = 2.0 * torch.cross(xyz, v, dim=-1)
    return v + w * t + torch.cross(xyz, t, dim=-1)


def quat_apply_inverse(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    return quat_apply(quat_conjugate(q), v)


def quat_from_axis_angle(axis_angle: torch.Tensor) -> torch.Tensor:
    """(..., 3) rotation vectors (axis * angle, radians) -> (..., 4) quaternions."""
    angle = axis_angle.norm(dim=-1, keepdim=True)
    half = 0.5 * angle
    # sin(x/2)/x with its Taylor series near zero keeps gradients finite.
    small = angle < 1e-6
    scale = torch.where(small, 0.5 - angle * angle / 48.0, torch.sin(half) / angle.clamp_min(1e-12))
    return torch.cat([axis_angle * scale, torch.cos(half)], dim=-1)


def quat_to_axis_angle(q: torch.Tensor) -> torch.Tensor:
    q = quat_normalize(q)
    q = torch.where(q[..., 3:] < 0, -q, q)
    sin_half = q[..., :3].norm(dim=-1, keepdim=True)
    angle = 2.0 * torch.atan2(sin_half, q[..., 3:])
    scale = torch.where(sin_half < 1e-7, 2.0 + angle * 0.0, angle / sin_half.clamp_min(1e-12))
    return q[..., :3] * scale


def quat_from_matrix(m: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrices -> (..., 4) quaternions (numerically robust branch choice)."""
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    trace = m00 + m11 + m22
    candidates = torch.stack(
        [
            torch.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1], 1 + trace], -1),
            torch.stack([1 + m00 - m11 - m22, m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0], m[..., 2, 1] - m[..., 1, 2]], -1),
            torch.stack([m[..., 0, 1] + m[..., 1, 0], 1 - m00 + m11 - m22, m[..., 1, 2] + m[..., 2, 1], m[..., 0, 2] - m[..., 2, 0]], -1),
            torch.stack([m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], 1 - m00 - m11 + m22, m[..., 1, 0] - m[..., 0, 1]], -1),
        ],
        dim=-2,
    )
    # Pick the candidate with the largest magnitude: it is the best conditioned.
    diag = torch.stack([trace, m00, m11, m22], dim=-1)
    best = diag.argmax(dim=-1, keepdim=True)
    q = torch.gather(candidates, -2, best[..., None].expand(*best.shape[:-1], 1, 4)).squeeze(-2)
    return quat_normalize(q)


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    x, y, z, w = quat_normalize(q).unbind(-1)
    return torch.stack(
        [
            torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            torch.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            torch.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        dim=-2,
    )


def quat_from_euler_xyz(euler: torch.Tensor) -> torch.Tensor:
    """Intrinsic XYZ Euler angles (..., 3) -> quaternions: q = qx(a) * qy(b) * qz(c)."""
    half = 0.5 * euler
    c, s = torch.cos(half), torch.sin(half)
    zeros = torch.zeros_like(half[..., 0])
    qx = torch.stack([s[..., 0], zeros, zeros, c[..., 0]], -1)
    qy = torch.stack([zeros, s[..., 1], zeros, c[..., 1]], -1)
    qz = torch.stack([zeros, zeros, s[..., 2], c[..., 2]], -1)
    return quat_mul(quat_mul(qx, qy), qz)


def matrix_to_euler_xyz(m: torch.Tensor) -> torch.Tensor:
    """Rotation matrices -> intrinsic XYZ Euler angles in (-pi, pi]; b in [-pi/2, pi/2]."""
    # R = Rx(a) Ry(b) Rz(c): R[0,2] = sin b, R[1,2] = -sin a cos b, R[2,2] = cos a cos b,
    # R[0,1] = -cos b sin c, R[0,0] = cos b cos c.
    sin_b = m[..., 0, 2].clamp(-1.0, 1.0)
    a = torch.atan2(-m[..., 1, 2], m[..., 2, 2])
    b = torch.asin(sin_b)
    c = torch.atan2(-m[..., 0, 1], m[..., 0, 0])
    return torch.stack([a, b, c], dim=-1)


def quat_to_euler_xyz(q: torch.Tensor) -> torch.Tensor:
    return matrix_to_euler_xyz(quat_to_matrix(q))


def quat_to_tan_norm(q: torch.Tensor) -> torch.Tensor:
    """6D rotation feature: the rotated x (tangent) and z (normal) axes, (..., 6)."""
    ref_x = torch.zeros_like(q[..., :3])
    ref_x[..., 0] = 1.0
    ref_z = torch.zeros_like(q[..., :3])
    ref_z[..., 2] = 1.0
    return torch.cat([quat_apply(q, ref_x), quat_apply(q, ref_z)], dim=-1)


def matrix_to_rot6d(m: torch.Tensor) -> torch.Tensor:
    """First two columns of the rotation matrix, (..., 6) as [col0, col1]."""
    return torch.cat([m[..., :, 0], m[..., :, 1]], dim=-1)


def rot6d_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    """Gram-Schmidt of two columns back to a rotation matrix (..., 3, 3)."""
    a1, a2 = d6[..., :3], d6[..., 3:6]
    b1 = a1 / a1.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    b2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = b2 / b2.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def quat_angle_between(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Geodesic angle (radians, in [0, pi]) between rotations a and b, shape (...)."""
    dot = (quat_normalize(a) * quat_normalize(b)).sum(-1).abs().clamp(max=1.0)
    return 2.0 * torch.acos(dot)


def heading_angle(q: torch.Tensor) -> torch.Tensor:
    """Yaw (radians) of the body's x axis projected on the ground plane."""
    # x axis of R(q) is its first column: (1 - 2(y^2 + z^2), 2(xy + zw), .)
    x, y, z, w = q.unbind(-1)
    return torch.atan2(2.0 * (x * y + z * w), 1.0 - 2.0 * (y * y + z * z))


def heading_quat(q: torch.Tensor) -> torch.Tensor:
    """Rotation about z by the heading angle of q (the heading frame), (..., 4)."""
    return yaw_quat(heading_angle(q))


def heading_quat_inverse(q: torch.Tensor) -> torch.Tensor:
    return quat_conjugate(heading_quat(q))


def quat_slerp(a: torch.Tensor, b: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Spherical interpolation between (..., 4) quaternions with weight t (...,) or (..., 1)."""
    if t.dim() == a.dim() - 1:
        t = t[..., None]
    dot = (a * b).sum(-1, keepdim=True)
    b = torch.where(dot < 0, -b, b)
    dot = dot.abs().clamp(max=1.0)
    theta = torch.acos(dot)
    sin_theta = torch.sin(theta)
    near = sin_theta < 1e-6
    w_a = torch.where(near, 1.0 - t, torch.sin((1.0 - t) * theta) / sin_theta.clamp_min(1e-12))
    w_b = torch.where(near, t, torch.sin(t * theta) / sin_theta.clamp_min(1e-12))
    return quat_normalize(w_a * a + w_b * b)


def quat_to_angular_velocity(q_prev: torch.Tensor, q_next: torch.Tensor, dt: float) -> torch.Tensor:
    """World-frame angular velocity (rad/s) that turns q_prev into q_next over dt seconds."""
    delta = quat_mul(q_next, quat_conjugate(q_prev))
    return quat_to_axis_angle(delta) / dt


def yaw_quat(yaw: torch.Tensor) -> torch.Tensor:
    zeros = torch.zeros_like(yaw)
    return torch.stack([zeros, zeros, torch.sin(0.5 * yaw), torch.cos(0.5 * yaw)], dim=-1)


def unwrap_angles(angles: torch.Tensor, dim: int = 1) -> torch.Tensor:
    """Angles made continuous along ``dim``: every step is taken modulo 2 pi into [-pi, pi)
    (numpy.unwrap's rule), so an angle that crosses +-pi keeps going instead of jumping by 2 pi."""
    steps = angles.diff(dim=dim)
    wrapped = torch.remainder(steps + torch.pi, 2 * torch.pi) - torch.pi
    correction = torch.cumsum(wrapped - steps, dim=dim)
    first = angles.narrow(dim, 0, 1)
    return torch.cat([first, angles.narrow(dim, 1, angles.shape[dim] - 1) + correction], dim=dim)
