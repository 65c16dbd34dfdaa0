"""`physreaction demo`: the main job on a built-in interaction pair.

Writes into the output folder: the USD scene, a contact-sheet picture and a JSON of metrics.
Until a trained tracker checkpoint is available the pair is played kinematically from the
reference (the JSON says so in "mode").
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

from reaction.io.files import atomic_write_text
from reaction.io.render import render_motion
from reaction.io.usd import export_usd
from reaction.motion.procedural import BUILTIN_INTERACTIONS


@dataclass
class DemoArgs:
    """Simulate (or play) a built-in two-person interaction and write scene, picture, metrics."""

    interaction: str = "approach_handshake"
    """one of: approach_handshake, high_five, wave_and_wave_back, push_and_step_back"""
    out: Path = Path("physreaction_demo")
    """output folder"""


def run_demo(args: DemoArgs) -> int:
    if args.interaction not in BUILTIN_INTERACTIONS:
        raise SystemExit(f"unknown interaction {args.interaction!r}; choose from {', '.join(BUILTIN_INTERACTIONS)}")
    start = time.perf_counter()
    clip = BUILTIN_INTERACTIONS[args.interaction]()
    args.out.mkdir(parents=True, exist_ok=True)
    mode = "kinematic-reference"
    print(f"demo: {clip.name} ({clip.duration_s:.1f} s, 2 persons); no tracker checkpoint yet, so the reference is played kinematically")
    clip_path = clip.save(args.out / f"{clip.name}.npz")
    scene = export_usd(args.out / f"{clip.name}.usd", clip.body_pos_w, clip.body_quat_w, clip.fps, source=f"builtin:{clip.name}")
    picture = render_motion(clip.body_pos_w, clip.body_quat_w, clip.fps, f"{clip.name} ({mode})", args.out / f"{clip.name}.png")
    metrics = {
        "interaction": clip.name,
        "mode": mode,
        "frames": clip.num_frames,
        "fps": clip.fps,
        "motion": clip.describe(),
        "files": {"clip": str(clip_path), "usd": str(scene), "picture": str(picture)},
        "seconds": round(time.perf_counter() - start, 2),
    }
    atomic_write_text(args.out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    print(f"demo: wrote {scene.name}, {picture.name}, metrics.json into {args.out.resolve()}")
    return 0
