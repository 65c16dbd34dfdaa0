"""MJCF generation for the SMPL humanoid, from the body table in :mod:`reaction.humanoid.skeleton`.

PD gains are deliberately not written as MJCF stiffness/damping (those are passive springs in
MuJoCo and would apply the PD twice); :mod:`reaction.sim` puts them on Newton's joint targets.
"""

from __future__ import annotations

from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

import numpy as np

from reaction.humanoid import skeleton as sk


@dataclass(frozen=True)
class HumanoidConfig:
    """Shape of one simulated humanoid.

    body_scale: uniform scale of all offsets and geometry (1.0 = SMPL neutral, ~1.65 m tall);
        mass scales with its cube. Use it for per-subject sizes.
    friction: sliding friction coefficient of every geom (the ground uses the same).
    """

    body_scale: float = 1.0
    friction: float = 1.0
    anatomical_limits: bool = True
    """hinge limits from ``skeleton.DOF_LOWER_RAD`` / ``DOF_UPPER_RAD``; False: +-pi on every hinge"""

    def __post_init__(self) -> None:
        if not (0.3 <= self.body_scale <= 3.0):
            raise ValueError(f"body_scale must be within [0.3, 3.0], got {self.body_scale}")
        if self.friction <= 0:
            raise ValueError(f"friction must be positive, got {self.friction}")


def joint_range(config: HumanoidConfig, dof: int) -> tuple[float, float]:
    """(lower, upper) limit in radians of hinge ``dof``."""
    if not config.anatomical_limits:
        return -float(np.pi), float(np.pi)
    return float(sk.DOF_LOWER_RAD[dof]), float(sk.DOF_UPPER_RAD[dof])


def _vec(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def scaled_offsets(config: HumanoidConfig) -> np.ndarray:
    """(24, 3) parent-frame body offsets in metres for this config."""
    return sk.BODY_OFFSETS * config.body_scale


def _geom_xml(body: int, config: HumanoidConfig, prefix: str) -> str:
    geom = sk.GEOMETRY[body]
    s = config.body_scale
    density = sk.DENSITY_KG_M3[body]
    common = f'name="{prefix}{sk.BODY_NAMES[body]}_geom" density="{density:g}" friction="{config.friction:g} 0.005 0.0001"'
    if isinstance(geom, sk.BoxGeom):
        return f'<geom type="box" size="{_vec(np.array(geom.half_extents) * s)}" pos="{_vec(np.array(geom.center) * s)}" {common}/>'
    segment = sk.BODY_OFFSETS[geom.toward_child] * s
    start, end = segment * geom.start_fraction, segment * geom.end_fraction
    return f'<geom type="capsule" size="{geom.radius * s:.6g}" fromto="{_vec(start)} {_vec(end)}" {common}/>'


def _body_xml(body: int, config: HumanoidConfig, prefix: str, root_pos: np.ndarray, depth: int) -> list[str]:
    pad = "  " * depth
    name = sk.BODY_NAMES[body]
    pos = root_pos if body == 0 else sk.BODY_OFFSETS[body] * config.body_scale
    lines = [f'{pad}<body name="{prefix}{name}" pos="{_vec(pos)}">']
    if body == 0:
        lines.append(f'{pad}  <freejoint name="{prefix}{name}_root"/>')
    else:
        for axis, axis_vec in zip("xyz", ("1 0 0", "0 1 0", "0 0 1")):
            lower, upper = joint_range(config, 3 * (body - 1) + "xyz".index(axis))
            lines.append(
                f'{pad}  <joint name="{prefix}{name}_{axis}" type="hinge" axis="{axis_vec}" range="{lower:.6g} {upper:.6g}" '
                f'armature="{sk.ARMATURE:g}" limited="true"/>'
            )
    lines.append(f"{pad}  {_geom_xml(body, config, prefix)}")
    for child in sk.children_of(body):
        lines.extend(_body_xml(child, config, prefix, root_pos, depth + 1))
    lines.append(f"{pad}</body>")
    return lines


def rest_root_height(config: HumanoidConfig = HumanoidConfig()) -> float:
    """Pelvis height (m) at which the rest-pose feet boxes just touch the ground."""
    offsets = scaled_offsets(config)
    positions = np.zeros((sk.NUM_BODIES, 3))
    for b in range(1, sk.NUM_BODIES):
        positions[b] = positions[sk.PARENT_INDICES[b]] + offsets[b]
    lowest = 0.0
    for name in sk.FEET_BODY_NAMES:
        b = sk.body_index(name)
        geom = sk.GEOMETRY[b]
        bottom = positions[b, 2] + (geom.center[2] - geom.half_extents[2]) * config.body_scale
        lowest = min(lowest, bottom)
    return float(-lowest)


def humanoid_mjcf(
    configs: tuple[HumanoidConfig, ...] = (HumanoidConfig(),),
    prefixes: tuple[str, ...] = ("",),
    root_positions: tuple[tuple[float, float, float], ...] | None = None,
) -> str:
    """MJCF text with one free-floating humanoid per (config, prefix), e.g. an actor and a reactor.

    Body names are ``prefix + BODY_NAMES[b]``; bodies appear in the table's order, humanoid after
    humanoid, so body index = humanoid * 24 + b in the built model.
    """
    if len(configs) != len(prefixes):
        raise ValueError(f"got {len(configs)} configs for {len(prefixes)} prefixes")
    if len(set(prefixes)) != len(prefixes):
        raise ValueError(f"humanoid prefixes must be distinct, got {prefixes}")
    if root_positions is None:
        root_positions = tuple((0.0, 1.5 * i, rest_root_height(c)) for i, c in enumerate(configs))
    lines = [
        '<mujoco model="smpl_humanoid">',
        '  <compiler angle="radian" autolimits="true"/>',
        "  <worldbody>",
    ]
    for config, prefix, root in zip(configs, prefixes, root_positions):
        lines.extend(_body_xml(0, config, prefix, np.asarray(root, dtype=np.float64), 2))
    lines.append("  </worldbody>")
    lines.append("  <contact>")
    for prefix in prefixes:
        for a, b in sk.SELF_COLLISION_EXCLUDES:
            lines.append(f"    <exclude body1={quoteattr(prefix + a)} body2={quoteattr(prefix + b)}/>")
    lines.append("  </contact>")
    lines.append("</mujoco>")
    return "\n".join(lines) + "\n"
