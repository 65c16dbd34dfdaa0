"""USD scenes of clips and rollouts: both humanoids as their simulation shapes, time-sampled.

Stage layout (z-up, metres, time codes = frames at the clip's fps):

    /World/Ground                      a thin box
    /World/<Role>/<Body>               Xform, time-sampled translate + orient (the body frame)
    /World/<Role>/<Body>/Shape         Capsule or Cube in the body frame (static)
    /World/Reference/<Role>/...        optional translucent ghost of the kinematic reference
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from reaction.humanoid import skeleton as sk
from reaction.io.files import atomic_path
from reaction.io.render import PERSON_COLORS, body_primitives

ROLE_NAMES = ("Actor", "Reactor")


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quaternion (x, y, z, w) of the minimal rotation taking unit a to unit b."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    axis = np.cross(a, b)
    w = 1.0 + float(a @ b)
    if w < 1e-8:  # opposite: any perpendicular axis
        axis = np.cross(a, [1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.cross(a, [0.0, 1.0, 0.0])
        w = 0.0
    q = np.array([*axis, w])
    return q / np.linalg.norm(q)


def _add_person(stage, root_path: str, body_pos_w: np.ndarray, body_quat_w: np.ndarray, color, opacity: float, start: int):
    from pxr import Gf, Sdf, UsdGeom

    UsdGeom.Xform.Define(stage, root_path)
    prims = body_primitives()
    for body, name in enumerate(sk.BODY_NAMES):
        xform = UsdGeom.Xform.Define(stage, f"{root_path}/{name}")
        translate = xform.AddTranslateOp(precision=UsdGeom.XformOp.PrecisionDouble)
        orient = xform.AddOrientOp(precision=UsdGeom.XformOp.PrecisionDouble)
        positions, quats = body_pos_w[:, body].astype(np.float64), body_quat_w[:, body].astype(np.float64)
        for frame in range(positions.shape[0]):
            time = float(start + frame)
            translate.Set(Gf.Vec3d(*positions[frame]), time)
            x, y, z, w = quats[frame]
            orient.Set(Gf.Quatd(w, Gf.Vec3d(x, y, z)), time)
        prim = prims[body]
        if prim[0] == "capsule":
            p0, p1, radius = prim[1], prim[2], prim[3]
            shape = UsdGeom.Capsule.Define(stage, f"{root_path}/{name}/Shape")
            shape.CreateAxisAttr("Z")
            shape.CreateRadiusAttr(float(radius))
            shape.CreateHeightAttr(float(np.linalg.norm(p1 - p0)))
            q = _rotation_between(np.array([0.0, 0.0, 1.0]), p1 - p0)
            shape.AddTranslateOp().Set(Gf.Vec3d(*(0.5 * (p0 + p1))))
            shape.AddOrientOp().Set(Gf.Quatf(float(q[3]), Gf.Vec3f(*map(float, q[:3]))))
        else:
            center, half = prim[1], prim[2]
            shape = UsdGeom.Cube.Define(stage, f"{root_path}/{name}/Shape")
            shape.CreateSizeAttr(2.0)
            shape.AddTranslateOp().Set(Gf.Vec3d(*center))
            shape.AddScaleOp().Set(Gf.Vec3f(*map(float, half)))
        shape.CreateDisplayColorAttr([Gf.Vec3f(*(c / 255.0 for c in color))])
        if opacity < 1.0:
            shape.CreateDisplayOpacityAttr([float(opacity)])
        shape.GetPrim().CreateAttribute("physreaction:body", Sdf.ValueTypeNames.String).Set(name)


def export_usd(
    out: str | os.PathLike,
    body_pos_w: np.ndarray,
    body_quat_w: np.ndarray,
    fps: float,
    source: str,
    reference_body_pos_w: np.ndarray | None = None,
    reference_body_quat_w: np.ndarray | None = None,
    roles: tuple[str, ...] = ROLE_NAMES,
) -> Path:
    """Write a USD (.usd, .usda or .usdc) scene of P persons over T frames; atomically.

    body_pos_w (P, T, 24, 3) m and body_quat_w (P, T, 24, 4) xyzw; the optional reference arrays
    of the same shape become a translucent ghost.
    """
    from pxr import Sdf, Usd, UsdGeom

    out = Path(out)
    if out.suffix not in (".usd", ".usda", ".usdc"):
        raise ValueError(f"USD output must end in .usd, .usda or .usdc, got {out.name!r}")
    body_pos_w, body_quat_w = np.asarray(body_pos_w), np.asarray(body_quat_w)
    if body_pos_w.ndim != 4 or body_pos_w.shape[2:] != (sk.NUM_BODIES, 3) or body_pos_w.shape[1] < 1:
        raise ValueError(f"body positions must have shape (persons, frames>=1, 24, 3), got {body_pos_w.shape}")
    if body_quat_w.shape != (*body_pos_w.shape[:3], 4):
        raise ValueError(f"body rotations must have shape {(*body_pos_w.shape[:3], 4)}, got {body_quat_w.shape}")
    if not (np.isfinite(body_pos_w).all() and np.isfinite(body_quat_w).all()):
        raise ValueError("body poses contain NaN or infinite values")
    persons, frames = body_pos_w.shape[:2]
    with atomic_path(out) as tmp:
        layer = Sdf.Layer.CreateNew(str(tmp), args={"format": "usda" if out.suffix == ".usda" else "usdc"})
        stage = Usd.Stage.Open(layer)
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
        UsdGeom.SetStageMetersPerUnit(stage, 1.0)
        stage.SetTimeCodesPerSecond(fps)
        stage.SetFramesPerSecond(fps)
        stage.SetStartTimeCode(0)
        stage.SetEndTimeCode(frames - 1)
        world = UsdGeom.Xform.Define(stage, "/World")
        stage.SetDefaultPrim(world.GetPrim())
        layer.customLayerData = {"physreaction:source": str(source), "physreaction:persons": persons, "physreaction:fps": float(fps)}
        ground = UsdGeom.Cube.Define(stage, "/World/Ground")
        ground.CreateSizeAttr(1.0)
        ground.AddTranslateOp().Set((0.0, 0.0, -0.01))
        ground.AddScaleOp().Set((20.0, 20.0, 0.02))
        ground.CreateDisplayColorAttr([(0.8, 0.8, 0.78)])
        for person in range(persons):
            role = roles[person] if person < len(roles) else f"Person{person}"
            _add_person(stage, f"/World/{role}", body_pos_w[person], body_quat_w[person], PERSON_COLORS[min(person, 1)], 1.0, 0)
        if reference_body_pos_w is not None:
            UsdGeom.Xform.Define(stage, "/World/Reference")
            for person in range(reference_body_pos_w.shape[0]):
                role = roles[person] if person < len(roles) else f"Person{person}"
                _add_person(stage, f"/World/Reference/{role}", np.asarray(reference_body_pos_w[person]), np.asarray(reference_body_quat_w[person]), PERSON_COLORS[2], 0.3, 0)
        layer.Save()
    return out
