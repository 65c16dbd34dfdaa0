"""Dynamic balance of a motion: where the ground reaction must act, and how far that is off the feet.

The zero-moment point (ZMP) is the point on the ground where the resultant ground reaction must act
for a motion to happen on the feet alone (no partner holding or pulling). From the centre of mass c
and its acceleration a, neglecting the bodies' own angular momentum (the cart-table model of the
linear inverted pendulum, Kajita et al. 2003):

    p_xy = c_xy - c_z * a_xy / (g + a_z)

Ground reactions act only inside the support polygon, the convex hull of the soles on the ground; a
reference whose ZMP leaves it asks a tracker for a motion no humanoid on its feet can make, and the
distance outside says by how much. Shapes: T frames; positions in m, z up.
"""

from __future__ import annotations

import numpy as np
import torch

from reaction.humanoid import skeleton as sk
from reaction.humanoid.geometry import body_mass_properties, center_of_mass_w
from reaction.humanoid.mjcf import HumanoidConfig
from reaction.math import quat_apply

GRAVITY_M_S2 = 9.81


def zero_moment_point_xy(com_w: np.ndarray, fps: float) -> np.ndarray:
    """(T, ..., 2) ZMP (m) of centre-of-mass positions com_w (T, ..., 3), accelerations by central
    differences (one-sided at the ends)."""
    velocity = np.gradient(com_w, 1.0 / fps, axis=0)
    acceleration = np.gradient(velocity, 1.0 / fps, axis=0)
    return com_w[..., :2] - com_w[..., 2:3] * acceleration[..., :2] / (GRAVITY_M_S2 + acceleration[..., 2:3])


def sole_corners_xy(body_pos_w: torch.Tensor, body_quat_w: torch.Tensor, config: HumanoidConfig = HumanoidConfig()) -> np.ndarray:
    """(..., 4, 4, 2) ground-plane corners (m) of the soles of the four foot bodies, in the order
    of skeleton.FEET_BODY_NAMES (as InteractionClip.foot_contact): the bottom face of each box,
    posed. body_pos_w (..., 24, 3), body_quat_w (..., 24, 4)."""
    corners = []
    for name in sk.FEET_BODY_NAMES:
        body = sk.body_index(name)
        geom = sk.GEOMETRY[body]
        half = torch.tensor(geom.half_extents, dtype=body_pos_w.dtype) * config.body_scale
        center = torch.tensor(geom.center, dtype=body_pos_w.dtype) * config.body_scale
        signs = torch.tensor([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]], dtype=body_pos_w.dtype)
        local = torch.cat([center[:2] + signs * half[:2], (center[2] - half[2]).expand(4, 1)], -1)  # (4, 3)
        quat = body_quat_w[..., body, None, :].expand(*body_quat_w.shape[:-2], 4, 4)
        corners.append(body_pos_w[..., body, None, :] + quat_apply(quat, local.expand(*quat.shape[:-1], 3)))
    return torch.stack(corners, -3)[..., :2].numpy()


def support_polygon_distance(point_xy: np.ndarray, corners_xy: np.ndarray, in_contact: np.ndarray) -> np.ndarray:
    """(T,) distance (m) of point_xy (T, 2) outside the convex hull of the corners (T, K, 4, 2) of
    the K foot bodies in contact (T, K) bool; 0 inside, inf where no foot is on the ground."""
    distance = np.full(len(point_xy), np.inf)
    for t in range(len(point_xy)):
        points = corners_xy[t][in_contact[t]].reshape(-1, 2)
        if len(points):
            distance[t] = _outside_convex_hull(point_xy[t], _convex_hull(points))
    return distance


def _convex_hull(points: np.ndarray) -> np.ndarray:
    """(H, 2) hull vertices, counter-clockwise (Andrew's monotone chain)."""
    points = np.unique(points, axis=0)
    if len(points) < 3:
        return points

    def half(sequence):
        hull = []
        for p in sequence:
            while len(hull) >= 2 and _cross(hull[-1] - hull[-2], p - hull[-2]) <= 0:
                hull.pop()
            hull.append(p)
        return hull[:-1]

    return np.array(half(points) + half(points[::-1]))


def _outside_convex_hull(point: np.ndarray, hull: np.ndarray) -> float:
    """Distance (m) from point (2,) to the convex polygon hull (H, 2), counter-clockwise; 0 inside."""
    edges_start, edges_end = hull, np.roll(hull, -1, axis=0)
    edge = edges_end - edges_start
    if len(hull) >= 3 and (_cross(edge, point - edges_start) >= 0).all():
        return 0.0
    length2 = np.maximum((edge**2).sum(-1), 1e-18)
    along = np.clip(((point - edges_start) * edge).sum(-1) / length2, 0.0, 1.0)
    closest = edges_start + along[:, None] * edge
    return float(np.linalg.norm(point - closest, axis=-1).min())


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z of the cross product of 2-D vectors (..., 2): positive where b is counter-clockwise of a."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def smooth_in_time(values: np.ndarray | torch.Tensor, sigma_frames: float, lengths: np.ndarray | None = None) -> np.ndarray | torch.Tensor:
    """values (T, ...) convolved along time with a Gaussian of sigma_frames (edges held): mocap
    jitter of a centimetre becomes metres of ZMP after differencing twice at 30 fps. ``lengths``:
    values of several clips one after the other, T = sum(lengths); each clip's edges are held, so
    that no clip is smoothed into its neighbour. A tensor is smoothed on its device."""
    radius = int(np.ceil(4.0 * sigma_frames))
    kernel = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma_frames) ** 2)
    kernel /= kernel.sum()
    T = values.shape[0]
    lengths = np.array([T]) if lengths is None else np.asarray(lengths)
    first = np.repeat(np.cumsum(lengths) - lengths, lengths)  # (T,) each frame's clip bounds
    last = first + np.repeat(lengths, lengths) - 1
    shifted = np.clip(np.arange(T)[None] + np.arange(-radius, radius + 1)[:, None], first, last)  # (taps, T)
    if isinstance(values, torch.Tensor):
        shifted = torch.from_numpy(shifted).to(values.device)
    return sum(float(weight) * values[rows] for rows, weight in zip(shifted, kernel))


def zmp_outside_soles_m(
    body_pos_w: np.ndarray, body_quat_w: np.ndarray, foot_contact: np.ndarray, fps: float,
    config: HumanoidConfig = HumanoidConfig(), smooth_s: float = 0.1,
) -> np.ndarray:
    """(T,) distance (m) of one person's ZMP outside the soles on the ground at every frame (<= 0
    inside, NaN with no foot on the ground): body_pos_w (T, 24, 3), body_quat_w (T, 24, 4),
    foot_contact (T, 4) bool; the centre of mass smoothed over ``smooth_s`` (Gaussian sigma) first."""
    masses, com_b = body_mass_properties(config, dtype=torch.float64)
    pos, quat = torch.as_tensor(body_pos_w, dtype=torch.float64), torch.as_tensor(body_quat_w, dtype=torch.float64)
    com = smooth_in_time(center_of_mass_w(pos, quat, masses, com_b).numpy(), smooth_s * fps)
    return support_polygon_distance(zero_moment_point_xy(com, fps), sole_corners_xy(pos, quat, config), foot_contact)


def balance_report(
    body_pos_w: np.ndarray, body_quat_w: np.ndarray, foot_contact: np.ndarray, fps: float,
    config: HumanoidConfig = HumanoidConfig(), smooth_s: float = 0.1,
) -> dict:
    """How well a motion keeps its zero-moment point on its feet, for one person (arguments as
    ``zmp_outside_soles_m``). Returns the share of frames with a foot on the ground whose ZMP lies
    more than 2 / 10 cm outside the support polygon, its median distance outside (m), and the
    share of frames with no foot on the ground."""
    outside = zmp_outside_soles_m(body_pos_w, body_quat_w, foot_contact, fps, config, smooth_s)
    standing = np.isfinite(outside)
    on_feet = outside[standing] if standing.any() else np.zeros(1)
    return {
        "zmp_outside_2cm": round(float((on_feet > 0.02).mean()), 3),
        "zmp_outside_10cm": round(float((on_feet > 0.10).mean()), 3),
        "zmp_median_outside_m": round(float(np.median(on_feet)), 3),
        "no_foot_on_ground": round(float(1.0 - standing.mean()), 3),
    }
