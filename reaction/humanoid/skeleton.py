"""The SMPL-topology humanoid: body table, joint layout and PD gains.

The numbers are the SMPL neutral mean shape (see the project's humanoid spec); the character
faces +x in its rest pose with left = +y. Body b > 0 owns three hinges about its parent-frame
x, y, z axes applied in that order (intrinsic XYZ Euler), so DoF index = 3 * (b - 1) + axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NUM_BODIES = 24
NUM_DOFS = 69

BODY_NAMES: tuple[str, ...] = (
    "Pelvis",
    "L_Hip", "L_Knee", "L_Ankle", "L_Toe",
    "R_Hip", "R_Knee", "R_Ankle", "R_Toe",
    "Torso", "Spine", "Chest", "Neck", "Head",
    "L_Thorax", "L_Shoulder", "L_Elbow", "L_Wrist", "L_Hand",
    "R_Thorax", "R_Shoulder", "R_Elbow", "R_Wrist", "R_Hand",
)  # fmt: skip

MIRRORED_BODY: tuple[int, ...] = tuple(
    BODY_NAMES.index({"L_": "R_", "R_": "L_"}[name[:2]] + name[2:]) if name[:2] in ("L_", "R_") else index
    for index, name in enumerate(BODY_NAMES)
)
"""the body each body becomes in the left-right mirror image (L_* <-> R_*, central bodies stay)"""
MIRRORED_HINGE_SIGN: tuple[float, float, float] = (-1.0, 1.0, -1.0)
"""A mirror across the x-z plane (y negated) turns a body's hinges Rx(a) Ry(b) Rz(c) into
Rx(-a) Ry(b) Rz(-c) of its twin: the body frames are aligned with the root's at rest, and the
right side's joint ranges mirror the left's."""

PARENT_INDICES: tuple[int, ...] = (-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 12, 11, 14, 15, 16, 17, 11, 19, 20, 21, 22)

# Offset of each body's origin from its parent's origin, in the parent frame at rest (metres).
BODY_OFFSETS = np.array(
    [
        [0.0, 0.0, 0.0],
        [-0.0068, 0.0695, -0.0914], [-0.0045, 0.0343, -0.3752], [-0.0437, -0.0136, -0.3980], [0.1193, 0.0264, -0.0558],
        [-0.0043, -0.0677, -0.0905], [-0.0089, -0.0383, -0.3826], [-0.0423, 0.0158, -0.3984], [0.1233, -0.0254, -0.0481],
        [-0.0267, -0.0025, 0.1090], [0.0011, 0.0055, 0.1352], [0.0254, 0.0015, 0.0529], [-0.0429, -0.0028, 0.2139],
        [0.0513, 0.0052, 0.0650],
        [-0.0341, 0.0788, 0.1217], [-0.0089, 0.0910, 0.0305], [-0.0275, 0.2596, -0.0128], [-0.0012, 0.2492, 0.0090],
        [-0.0149, 0.0840, -0.0082],
        [-0.0386, -0.0818, 0.1188], [-0.0091, -0.0960, 0.0326], [-0.0214, -0.2537, -0.0133], [-0.0056, -0.2553, 0.0078],
        [-0.0103, -0.0846, -0.0061],
    ],
    dtype=np.float64,
)  # fmt: skip


@dataclass(frozen=True)
class BoxGeom:
    half_extents: tuple[float, float, float]
    center: tuple[float, float, float]


@dataclass(frozen=True)
class CapsuleGeom:
    """Capsule along the segment from the body origin towards ``toward_child`` (a body index)."""

    radius: float
    toward_child: int
    start_fraction: float = 0.2
    end_fraction: float = 0.8


GEOMETRY: tuple[BoxGeom | CapsuleGeom, ...] = (
    BoxGeom((0.083, 0.107, 0.072), (-0.006, 0.0, -0.012)),
    CapsuleGeom(0.0615, 2), CapsuleGeom(0.0541, 3),
    BoxGeom((0.085, 0.048, 0.046), (0.024, 0.023, -0.024)), BoxGeom((0.050, 0.048, 0.020), (0.025, -0.003, 0.006)),
    CapsuleGeom(0.0606, 6), CapsuleGeom(0.0541, 7),
    BoxGeom((0.087, 0.048, 0.048), (0.026, -0.021, -0.017)), BoxGeom((0.049, 0.048, 0.022), (0.023, 0.004, 0.005)),
    # Trunk capsules are short (nearly spheres) so that the spine can bend without self-contact.
    CapsuleGeom(0.077, 10, 0.4, 0.6), CapsuleGeom(0.076, 11, 0.4, 0.6), CapsuleGeom(0.100, 12, 0.35, 0.5),
    CapsuleGeom(0.044, 13),
    BoxGeom((0.076, 0.061, 0.115), (-0.012, -0.004, 0.088)),
    CapsuleGeom(0.052, 15), CapsuleGeom(0.052, 16), CapsuleGeom(0.041, 17), CapsuleGeom(0.032, 18),
    BoxGeom((0.054, 0.059, 0.016), (0.0, 0.03, 0.0)),
    CapsuleGeom(0.051, 20), CapsuleGeom(0.053, 21), CapsuleGeom(0.041, 22), CapsuleGeom(0.033, 23),
    BoxGeom((0.055, 0.057, 0.016), (0.0, -0.03, 0.0)),
)  # fmt: skip

DENSITY_KG_M3: tuple[float, ...] = tuple(
    2040.0 if name in ("L_Hip", "R_Hip", "Torso", "Spine", "Chest") else 1235.0 if "Knee" in name else 1000.0
    for name in BODY_NAMES
)

# Non-adjacent body pairs that never collide with each other (adjacent pairs are always excluded).
SELF_COLLISION_EXCLUDES: tuple[tuple[str, str], ...] = (
    ("Torso", "Chest"),
    ("Head", "Chest"),
    ("L_Shoulder", "Chest"),
    ("R_Shoulder", "Chest"),
    ("L_Knee", "R_Ankle"), ("L_Knee", "R_Toe"), ("L_Knee", "R_Knee"),
    ("R_Knee", "L_Ankle"), ("R_Knee", "L_Toe"),
    ("L_Knee", "L_Toe"), ("R_Knee", "R_Toe"),
    ("L_Hip", "R_Hip"),
)  # fmt: skip


def _gains_for(name: str) -> tuple[float, float]:
    if any(part in name for part in ("Hip", "Knee", "Ankle")):
        return 800.0, 80.0
    if "Toe" in name:
        return 500.0, 50.0
    if name in ("Torso", "Spine", "Chest"):
        return 1000.0, 100.0
    if any(part in name for part in ("Wrist", "Hand")):
        return 300.0, 30.0
    return 500.0, 50.0  # Neck, Head, Thorax, Shoulder, Elbow


# (69,) PD gains in DoF order: stiffness (N*m/rad) and damping (N*m*s/rad).
DOF_STIFFNESS = np.repeat([_gains_for(n)[0] for n in BODY_NAMES[1:]], 3).astype(np.float32)
DOF_DAMPING = np.repeat([_gains_for(n)[1] for n in BODY_NAMES[1:]], 3).astype(np.float32)
EFFORT_LIMIT_NM = 500.0
ARMATURE = 0.02

# Anatomical hinge ranges in degrees, (lower, upper) for the x, y, z hinge of each left-side or
# central body (axes as in the rest pose: x forward, y left, z up). They follow human joint
# mobility loosely and serve two ends: retargeting keeps its solution inside them (the XYZ
# decomposition has a second, non-anatomical solution (a + pi, pi - b, c + pi) that an
# unconstrained IK can drift into, e.g. an ankle at -2.96 rad flipping to +3.10), and the
# simulated humanoid uses them as joint limits. Middle (y) hinges stay within +-100 deg, which
# excludes that second solution everywhere except within 10 deg of gimbal lock.
_LEFT_AND_CENTRAL_RANGES_DEG: dict[str, tuple[tuple[float, float], tuple[float, float], tuple[float, float]]] = {
    "L_Hip": ((-45, 80), (-150, 45), (-60, 60)),  # y < 0: flexion (thigh forward)
    "L_Knee": ((-15, 15), (-10, 165), (-25, 25)),  # y > 0: flexion (shin backward)
    "L_Ankle": ((-35, 35), (-50, 70), (-35, 35)),  # y < 0: dorsiflexion (toes up)
    "L_Toe": ((-20, 20), (-70, 45), (-20, 20)),
    "Torso": ((-35, 35), (-35, 50), (-40, 40)),  # y > 0: bending forward
    "Spine": ((-35, 35), (-35, 50), (-40, 40)),
    "Chest": ((-35, 35), (-35, 50), (-40, 40)),
    "Neck": ((-45, 45), (-50, 60), (-60, 60)),
    "Head": ((-40, 40), (-45, 45), (-60, 60)),
    "L_Thorax": ((-25, 45), (-30, 30), (-35, 25)),  # x > 0: shrug
    "L_Shoulder": ((-180, 180), (-100, 100), (-180, 180)),  # x: raise the arm sideways; y: twist
    "L_Elbow": ((-30, 30), (-100, 100), (-160, 10)),  # z < 0: flexion; y: forearm twist
    "L_Wrist": ((-60, 60), (-90, 90), (-80, 80)),
    "L_Hand": ((-40, 40), (-40, 40), (-40, 40)),
}  # fmt: skip


def _hinge_ranges_deg(name: str) -> tuple[tuple[float, float], ...]:
    """Ranges of a body's three hinges; right-side bodies mirror their left twin across the
    sagittal (x-z) plane, which flips the sign of the x and z rotations."""
    if name.startswith("R_"):
        (x_lo, x_hi), y_range, (z_lo, z_hi) = _LEFT_AND_CENTRAL_RANGES_DEG["L_" + name[2:]]
        return (-x_hi, -x_lo), y_range, (-z_hi, -z_lo)
    return _LEFT_AND_CENTRAL_RANGES_DEG[name]


# (69,) lower and upper hinge limits in radians, in DoF order.
DOF_LOWER_RAD = np.radians([r[0] for n in BODY_NAMES[1:] for r in _hinge_ranges_deg(n)]).astype(np.float32)
DOF_UPPER_RAD = np.radians([r[1] for n in BODY_NAMES[1:] for r in _hinge_ranges_deg(n)]).astype(np.float32)

DOF_NAMES: tuple[str, ...] = tuple(f"{name}_{axis}" for name in BODY_NAMES[1:] for axis in "xyz")

# Bodies that early termination and success checks ignore (they legitimately deviate most).
FEET_BODY_NAMES = ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe")
HAND_BODY_NAMES = ("L_Hand", "R_Hand")


def body_index(name: str) -> int:
    try:
        return BODY_NAMES.index(name)
    except ValueError:
        raise KeyError(f"unknown body {name!r}; bodies are {', '.join(BODY_NAMES)}") from None


def dof_slice(name: str) -> slice:
    """The three DoF indices (x, y, z hinges) of a non-root body."""
    b = body_index(name)
    if b == 0:
        raise KeyError("the Pelvis is the free root and has no hinge DoFs")
    return slice(3 * (b - 1), 3 * b)


def children_of(index: int) -> list[int]:
    return [b for b, p in enumerate(PARENT_INDICES) if p == index]
