"""Headless pictures of both humanoids: contact sheets (PNG) and animations (GIF, MP4).

Bodies are drawn as their simulation shapes (capsules and boxes), projected orthographically
from a few viewpoints, painted back to front; no display or GPU is needed.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from reaction.humanoid import skeleton as sk
from reaction.io.files import atomic_path

PERSON_COLORS = ((52, 110, 200), (226, 120, 40), (120, 120, 120))  # actor, reactor, ghost
BACKGROUND = (246, 246, 242)
GROUND_LINE = (200, 200, 196)


@dataclass(frozen=True)
class View:
    name: str
    azimuth_deg: float  # camera direction around z, 0 looks along +y (sees the x-z plane)
    elevation_deg: float


DEFAULT_VIEWS = (View("front", 0.0, 12.0), View("three-quarter", 40.0, 20.0), View("top", 0.0, 80.0))


def _rotation(view: View) -> np.ndarray:
    """Rows: screen right, screen up, depth (towards the viewer)."""
    az, el = math.radians(view.azimuth_deg), math.radians(view.elevation_deg)
    forward = np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), -math.sin(el)])  # looking direction
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return np.stack([right, up, -forward])


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def body_primitives(scale: float = 1.0):
    """Per body: ('capsule', p0, p1, radius) or ('box', center, half_extents), in the body frame."""
    prims = []
    for body, geom in enumerate(sk.GEOMETRY):
        if isinstance(geom, sk.BoxGeom):
            prims.append(("box", np.array(geom.center) * scale, np.array(geom.half_extents) * scale))
        else:
            segment = sk.BODY_OFFSETS[geom.toward_child] * scale
            prims.append(("capsule", segment * geom.start_fraction, segment * geom.end_fraction, geom.radius * scale))
    return prims


_BOX_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)


def _hull(points: np.ndarray) -> list[tuple[float, float]]:
    """Convex hull of 2D points (monotone chain), counter-clockwise."""
    pts = sorted(map(tuple, points))
    if len(pts) <= 2:
        return pts

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return lower[:-1] + upper[:-1]


def _shade(color: tuple[int, int, int], amount: float) -> tuple[int, int, int]:
    return tuple(int(np.clip(c * amount, 0, 255)) for c in color)


@dataclass(frozen=True)
class Framing:
    """Where a view looks: the scene point at the image centre and the scale."""

    center_w: np.ndarray
    pixels_per_m: float


def frame_scene(body_pos_w: np.ndarray, view: View, size: tuple[int, int], margin: float = 0.12) -> Framing:
    """Framing that keeps every body of every frame (and the ground below them) in view."""
    points = body_pos_w.reshape(-1, 3)
    points = np.concatenate([points, points * np.array([1.0, 1.0, 0.0])])  # their ground shadows
    camera = points @ _rotation(view).T
    low, high = camera.min(0), camera.max(0)
    span = np.maximum(high - low, 1e-3) + 0.3  # + body thickness
    pixels_per_m = (1.0 - 2 * margin) * min(size[0] / span[0], size[1] / span[1])
    center_camera = 0.5 * (low + high)
    return Framing(center_camera @ _rotation(view), pixels_per_m)


def draw_frame(
    body_pos_w: np.ndarray,
    body_quat_w: np.ndarray,
    view: View,
    size: tuple[int, int],
    framing: Framing,
    colors: tuple[tuple[int, int, int], ...] = PERSON_COLORS,
    label: str | None = None,
) -> Image.Image:
    """One view of all persons at one frame; body_pos_w (P, 24, 3), body_quat_w (P, 24, 4)."""
    width, height = size
    image = Image.new("RGB", size, BACKGROUND)
    draw = ImageDraw.Draw(image)
    rotation = _rotation(view)
    pixels_per_m = framing.pixels_per_m

    def project(points_w: np.ndarray) -> np.ndarray:
        camera = (points_w - framing.center_w) @ rotation.T
        return np.stack([width / 2 + camera[..., 0] * pixels_per_m, height / 2 - camera[..., 1] * pixels_per_m, camera[..., 2]], -1)

    # Ground grid, 0.5 m spacing, around the scene.
    origin = np.round(framing.center_w[:2] * 2) / 2
    span = max(width, height) / pixels_per_m
    ticks = np.arange(-math.ceil(span), math.ceil(span) + 0.25, 0.5)
    for k in ticks:
        for a, b in (((k, -span), (k, span)), ((-span, k), (span, k))):
            ends = project(np.array([[origin[0] + a[0], origin[1] + a[1], 0.0], [origin[0] + b[0], origin[1] + b[1], 0.0]]))
            draw.line([tuple(ends[0, :2]), tuple(ends[1, :2])], fill=GROUND_LINE, width=1)

    shapes = []
    prims = body_primitives()
    rotations = _quat_matrix(body_quat_w)  # (P, 24, 3, 3)
    for person in range(body_pos_w.shape[0]):
        color = colors[min(person, len(colors) - 1)]
        for body, prim in enumerate(prims):
            R, p = rotations[person, body], body_pos_w[person, body]
            if prim[0] == "capsule":
                ends = project(np.stack([p + R @ prim[1], p + R @ prim[2]]))
                shapes.append((ends[:, 2].mean(), "capsule", ends, prim[3] * pixels_per_m, color))
            else:
                corners = project(p + (prim[1] + _BOX_CORNERS * prim[2]) @ R.T)
                shapes.append((corners[:, 2].mean(), "box", corners, 0.0, color))
    depths = np.array([s[0] for s in shapes]) if shapes else np.zeros(1)
    near, far = depths.max(), depths.min()
    for depth, kind, points, radius, color in sorted(shapes, key=lambda s: s[0]):
        # Nearer shapes are lighter, so overlapping limbs stay readable.
        fill = _shade(color, 0.75 + 0.35 * (depth - far) / max(near - far, 1e-6))
        outline = _shade(color, 0.55)
        if kind == "capsule":
            (x0, y0), (x1, y1) = points[0, :2], points[1, :2]
            r = max(radius, 1.0)
            draw.line([(x0, y0), (x1, y1)], fill=outline, width=int(2 * r + 2))
            for x, y in ((x0, y0), (x1, y1)):
                draw.ellipse([x - r - 1, y - r - 1, x + r + 1, y + r + 1], fill=outline)
            draw.line([(x0, y0), (x1, y1)], fill=fill, width=max(int(2 * r - 1), 1))
            for x, y in ((x0, y0), (x1, y1)):
                draw.ellipse([x - r + 0.5, y - r + 0.5, x + r - 0.5, y + r - 0.5], fill=fill)
        else:
            draw.polygon(_hull(points[:, :2]), fill=fill, outline=outline)
    if label:
        draw.text((6, 4), label, fill=(40, 40, 40), font=_font(max(10, height // 18)))
    return image


def _font(size: int):
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1 has no sized default font
        return ImageFont.load_default()


def contact_sheet(
    body_pos_w: np.ndarray,
    body_quat_w: np.ndarray,
    fps: float,
    title: str,
    size: tuple[int, int] = (1200, 800),
    num_frames: int = 5,
    views: tuple[View, ...] = DEFAULT_VIEWS[:2],
) -> Image.Image:
    """Rows = viewpoints, columns = evenly spaced frames; body_pos_w (P, T, 24, 3)."""
    width, height = size
    title_height = max(24, height // 14)
    frames = np.linspace(0, body_pos_w.shape[1] - 1, num_frames).round().astype(int)
    cell = (width // num_frames, (height - title_height) // len(views))
    sheet = Image.new("RGB", size, BACKGROUND)
    for row, view in enumerate(views):
        framing = frame_scene(body_pos_w, view, cell)
        for column, frame in enumerate(frames):
            image = draw_frame(body_pos_w[:, frame], body_quat_w[:, frame], view, cell, framing, label=f"{view.name}  t={frame / fps:.2f}s")
            sheet.paste(image, (column * cell[0], title_height + row * cell[1]))
    draw = ImageDraw.Draw(sheet)
    draw.text((8, 4), title, fill=(20, 20, 20), font=_font(int(title_height * 0.6)))
    legend_x = width - 260
    for person, name in enumerate(("actor", "reactor")[: body_pos_w.shape[0]]):
        draw.rectangle([legend_x + person * 120, 8, legend_x + person * 120 + 14, 22], fill=PERSON_COLORS[person])
        draw.text((legend_x + person * 120 + 20, 6), name, fill=(20, 20, 20), font=_font(int(title_height * 0.5)))
    return sheet


def animation_frames(
    body_pos_w: np.ndarray,
    body_quat_w: np.ndarray,
    fps: float,
    title: str,
    size: tuple[int, int] = (640, 360),
    views: tuple[View, ...] = DEFAULT_VIEWS[:2],
    max_frames: int = 150,
) -> tuple[list[Image.Image], float]:
    """Frames of an animation with the views side by side, and their frame rate."""
    cell = (size[0] // len(views), size[1])
    framings = [frame_scene(body_pos_w, view, cell) for view in views]
    stride = max(1, int(math.ceil(body_pos_w.shape[1] / max_frames)))
    images = []
    for t in range(0, body_pos_w.shape[1], stride):
        image = Image.new("RGB", size, BACKGROUND)
        for column, (view, framing) in enumerate(zip(views, framings)):
            label = f"{title}  t={t / fps:.2f}s" if column == 0 else view.name
            image.paste(draw_frame(body_pos_w[:, t], body_quat_w[:, t], view, cell, framing, label=label), (column * cell[0], 0))
        images.append(image)
    return images, fps / stride


def render_motion(body_pos_w: np.ndarray, body_quat_w: np.ndarray, fps: float, title: str, out: str | os.PathLike, size: tuple[int, int] | None = None) -> Path:
    """Write a PNG contact sheet, a GIF or an MP4 (by the suffix of ``out``), atomically."""
    out = Path(out)
    suffix = out.suffix.lower()
    if body_pos_w.ndim != 4 or body_pos_w.shape[2] != sk.NUM_BODIES or body_pos_w.shape[1] < 1:
        raise ValueError(f"expected body positions of shape (persons, frames, 24, 3), got {body_pos_w.shape}")
    if suffix == ".png":
        image = contact_sheet(body_pos_w, body_quat_w, fps, title, size or (1200, 800))
        with atomic_path(out) as tmp:
            image.save(tmp, format="PNG")
    elif suffix == ".gif":
        images, frame_rate = animation_frames(body_pos_w, body_quat_w, fps, title, size or (640, 360))
        with atomic_path(out) as tmp:
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / frame_rate), loop=0)
    elif suffix == ".mp4":
        try:
            import imageio.v2 as imageio
        except ImportError:
            raise RuntimeError("MP4 output needs imageio and imageio-ffmpeg: pip install imageio imageio-ffmpeg (or write .gif)") from None
        images, frame_rate = animation_frames(body_pos_w, body_quat_w, fps, title, size or (640, 360))
        with atomic_path(out) as tmp:
            imageio.mimwrite(tmp, [np.asarray(im) for im in images], fps=frame_rate, format="FFMPEG", codec="libx264")
    else:
        raise ValueError(f"unsupported picture format {suffix!r}: use .png, .gif or .mp4")
    return out
