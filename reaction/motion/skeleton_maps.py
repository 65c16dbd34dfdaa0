"""Which source joints stand for which humanoid bodies, one table per skeleton family.

Each entry maps a humanoid body to a source joint name and a weight for retargeting; loosely
corresponding joints (spine segments, collars, foot tips) get lower weights. Detection picks the
first family whose required joints are all in the file.
"""

from __future__ import annotations

from dataclasses import dataclass

from reaction.humanoid import skeleton as sk
from reaction.motion.errors import MotionDataError


@dataclass(frozen=True)
class SkeletonMap:
    family: str
    # humanoid body name -> (source joint name, weight)
    joints: dict[str, tuple[str, float]]
    # source axes: "y_up" files are rotated into the project's z-up frame
    up_axis: str = "y_up"
    description: str = ""

    def required(self) -> set[str]:
        return {source for source, _ in self.joints.values()}


def _sided(template: dict[str, tuple[str, float]]) -> dict[str, tuple[str, float]]:
    """Expand '{S}' body templates into L_/R_ entries; joints use {s} (l), {side} (Left), {lower} (left)."""
    out = {}
    for body, (joint, weight) in template.items():
        if "{S}" in body:
            for side_body, side_joint in (("L", {"s": "l", "side": "Left", "lower": "left"}), ("R", {"s": "r", "side": "Right", "lower": "right"})):
                out[body.replace("{S}", side_body)] = (joint.format(**side_joint), weight)
        else:
            out[body] = (joint, weight)
    return out


DAZ = SkeletonMap(
    family="daz",
    description="Daz-style BVH skeletons, e.g. the CMU salsa conversion (hip, abdomen, chest, lThigh, ...)",
    joints=_sided(
        {
            # Daz's hip root sits ~10 cm from SMPL's pelvis joint, and its abdomen joint matches no
            # SMPL spine joint: the hip is a weak hint only and the abdomen is left out. Matching the
            # abdomen to the Spine (weight 0.3) bent the torso against its range in 98% of salsa 60_01's
            # frames, for a 118 mm mean error on that joint and 35.8 mm over all (32.7 mm without).
            "Pelvis": ("hip", 0.05),
            "{S}_Hip": ("{s}Thigh", 1.0),
            "{S}_Knee": ("{s}Shin", 1.0),
            "{S}_Ankle": ("{s}Foot", 1.0),
            "{S}_Toe": ("{s}Foot_end", 0.3),
            "Chest": ("chest", 0.3),
            "Neck": ("neck", 1.0),
            "Head": ("head", 1.0),
            "{S}_Thorax": ("{s}Collar", 0.3),
            "{S}_Shoulder": ("{s}Shldr", 1.0),
            "{S}_Elbow": ("{s}ForeArm", 1.0),
            "{S}_Wrist": ("{s}Hand", 1.0),
            # The middle finger base fixes the wrist's twist, which the wrist position cannot.
            "{S}_Hand": ("{s}Mid1", 0.5),
        }
    ),
)

CMU = SkeletonMap(
    family="cmu",
    description="CMU's standard ASF-derived BVH skeleton (Hips, LeftUpLeg, LeftLeg, LeftFoot, ...)",
    joints=_sided(
        {
            "Pelvis": ("Hips", 1.0),
            "{S}_Hip": ("{side}UpLeg", 1.0),
            "{S}_Knee": ("{side}Leg", 1.0),
            "{S}_Ankle": ("{side}Foot", 1.0),
            "{S}_Toe": ("{side}ToeBase", 0.5),
            "Spine": ("Spine", 0.3),
            "Chest": ("Spine1", 0.3),
            "Neck": ("Neck1", 0.5),
            "Head": ("Head", 1.0),
            "{S}_Thorax": ("{side}Shoulder", 0.3),
            "{S}_Shoulder": ("{side}Arm", 1.0),
            "{S}_Elbow": ("{side}ForeArm", 1.0),
            "{S}_Wrist": ("{side}Hand", 1.0),
            "{S}_Hand": ("{side}FingerBase", 0.5),
        }
    ),
)

SMPL_NAMES = SkeletonMap(
    family="smpl",
    description="SMPL joint names (pelvis, left_hip, left_knee, ...)",
    joints=_sided(
        {
            "Pelvis": ("pelvis", 1.0),
            "{S}_Hip": ("{lower}_hip", 1.0),
            "{S}_Knee": ("{lower}_knee", 1.0),
            "{S}_Ankle": ("{lower}_ankle", 1.0),
            "{S}_Toe": ("{lower}_foot", 1.0),
            "Torso": ("spine1", 1.0),
            "Spine": ("spine2", 1.0),
            "Chest": ("spine3", 1.0),
            "Neck": ("neck", 1.0),
            "Head": ("head", 1.0),
            "{S}_Thorax": ("{lower}_collar", 1.0),
            "{S}_Shoulder": ("{lower}_shoulder", 1.0),
            "{S}_Elbow": ("{lower}_elbow", 1.0),
            "{S}_Wrist": ("{lower}_wrist", 1.0),
        }
    ),
)

HUMANOID = SkeletonMap(
    family="humanoid",
    description="this project's own body names (Pelvis, L_Hip, ...), z-up",
    joints={name: (name, 1.0) for name in sk.BODY_NAMES},
    up_axis="z_up",
)

FAMILIES: tuple[SkeletonMap, ...] = (DAZ, CMU, SMPL_NAMES, HUMANOID)


def detect_skeleton(joint_names: list[str], source: str, family: str | None = None) -> SkeletonMap:
    """The skeleton map for a file's joints (by name, or the named family)."""
    if family is not None:
        matches = [m for m in FAMILIES if m.family == family]
        if not matches:
            raise MotionDataError(source, f"unknown skeleton family {family!r}; known: {', '.join(m.family for m in FAMILIES)}")
        candidates = matches
    else:
        candidates = list(FAMILIES)
    present = set(joint_names)
    for mapping in candidates:
        if mapping.required() <= present:
            return mapping
    closest = min(candidates, key=lambda m: len(m.required() - present))
    missing = sorted(closest.required() - present)
    raise MotionDataError(
        source,
        f"unknown joint set: no skeleton family matches (closest {closest.family!r} lacks {', '.join(missing[:8])}); "
        f"joints in file: {', '.join(joint_names[:12])}{' ...' if len(joint_names) > 12 else ''}",
    )
