"""Metrics of a generated motion on its own (no reference needed), over sequences (T, ...) at fps.

Positions are body origins (T, 24, 3) in metres, z up.
"""

from __future__ import annotations

import numpy as np

from reaction.humanoid import skeleton as sk

FALL_PELVIS_HEIGHT_M = 0.4
"""a human whose pelvis is below this has fallen (standing: about 0.93 m; a deep squat stays above)"""


def fall_frame(body_pos_w: np.ndarray, threshold_m: float = FALL_PELVIS_HEIGHT_M) -> int | None:
    """The first frame at which the pelvis (body 0) is below ``threshold_m``; None if it never is."""
    below = np.nonzero(body_pos_w[:, 0, 2] < threshold_m)[0]
    return int(below[0]) if below.size else None


def mean_jerk(body_pos_w: np.ndarray, fps: float) -> float:
    """Mean magnitude of the third finite difference of body positions (m/s^3): jitter."""
    if body_pos_w.shape[0] < 4:
        return 0.0
    jerk = np.diff(body_pos_w, n=3, axis=0) * fps**3
    return float(np.linalg.norm(jerk, axis=-1).mean())


def partner_distance(body_pos_a: np.ndarray, body_pos_b: np.ndarray) -> np.ndarray:
    """(T,) smallest distance between any body origin of one human and any of the other (m)."""
    gaps = np.linalg.norm(body_pos_a[:, :, None, :] - body_pos_b[:, None, :, :], axis=-1)
    return gaps.min(axis=(1, 2))


def mpjpe_mm(body_pos_w: np.ndarray, ref_body_pos_w: np.ndarray) -> float:
    """Mean per-joint position error in the world (G-MPJPE), mm."""
    return float(1000.0 * np.linalg.norm(body_pos_w - ref_body_pos_w, axis=-1).mean())


FOOT_BODIES = tuple(sk.BODY_NAMES.index(name) for name in ("L_Toe", "R_Toe"))
"""the bodies whose skidding counts (toe origins: 1.6 cm above the floor when standing)"""


def foot_skating_ratio(body_pos_w: np.ndarray, fps: float, contact_height_m: float = 0.05, skid_speed_m_s: float = 0.5) -> float:
    """Share of frame steps in which a foot skids: its toe within ``contact_height_m`` of the floor
    at both ends of the step while moving horizontally faster than ``skid_speed_m_s``. The defaults
    are the foot-skating ratio of GMD (Karunratanakul et al. 2023): 2.5 cm per frame at 20 fps
    while within 5 cm of the ground."""
    if body_pos_w.shape[0] < 2:
        return 0.0
    toes = body_pos_w[:, FOOT_BODIES]  # (T, 2, 3)
    speed = np.linalg.norm(np.diff(toes[..., :2], axis=0), axis=-1) * fps  # (T - 1, 2)
    low = (toes[1:, :, 2] < contact_height_m) & (toes[:-1, :, 2] < contact_height_m)
    return float((low & (speed > skid_speed_m_s)).any(-1).mean())
