"""`physreaction demo`: the main job on a built-in interaction pair.

Writes into the output folder: the USD scene, a contact-sheet picture and a JSON of metrics.
With the tracker checkpoint (assets/tracker/tracker.pt by default) both partners are simulated
in one Newton world and tracked; the reference appears in the scene as a translucent ghost.
Without one the pair is played kinematically from the reference (the JSON says so in "mode").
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

DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[1] / "assets" / "tracker" / "tracker.pt"


@dataclass
class DemoArgs:
    """Simulate (or play) a built-in two-person interaction and write scene, picture, metrics."""

    interaction: str = "approach_handshake"
    """one of: approach_handshake, high_five, wave_and_wave_back, push_and_step_back"""
    out: Path = Path("physreaction_demo")
    """output folder"""
    checkpoint: Path = DEFAULT_CHECKPOINT
    """tracker checkpoint; missing means kinematic playback"""
    device: str = "cpu"


def run_demo(args: DemoArgs) -> int:
    if args.interaction not in BUILTIN_INTERACTIONS:
        raise SystemExit(f"unknown interaction {args.interaction!r}; choose from {', '.join(BUILTIN_INTERACTIONS)}")
    start = time.perf_counter()
    clip = BUILTIN_INTERACTIONS[args.interaction]()
    args.out.mkdir(parents=True, exist_ok=True)
    clip_path = clip.save(args.out / f"{clip.name}.npz")
    ghost = {}
    tracking = None
    if args.checkpoint.is_file():
        from tasks.tracking.evaluation import summarize
        from tools.tracker import track_clips

        mode = "tracked-simulation"
        print(f"demo: {clip.name} ({clip.duration_s:.1f} s): tracking both partners in Newton with {args.checkpoint}")
        rollout = track_clips(args.checkpoint, [clip], args.device)
        shown = rollout.recorded[0]
        shown.save(args.out / f"{shown.name}.npz")
        ghost = {"reference_body_pos_w": clip.body_pos_w, "reference_body_quat_w": clip.body_quat_w}
        tracking = summarize(rollout)
    else:
        mode = "kinematic-reference"
        shown = clip
        print(f"demo: {clip.name} ({clip.duration_s:.1f} s): no tracker checkpoint at {args.checkpoint}, so the reference is played kinematically")
    scene = export_usd(args.out / f"{clip.name}.usd", shown.body_pos_w, shown.body_quat_w, clip.fps, source=f"builtin:{clip.name}", **ghost)
    picture = render_motion(shown.body_pos_w, shown.body_quat_w, clip.fps, f"{clip.name} ({mode})", args.out / f"{clip.name}.png")
    metrics = {
        "interaction": clip.name,
        "mode": mode,
        "frames": clip.num_frames,
        "fps": clip.fps,
        "tracking": tracking,
        "motion": shown.describe(),
        "files": {"reference_clip": str(clip_path), "usd": str(scene), "picture": str(picture)},
        "seconds": round(time.perf_counter() - start, 2),
    }
    atomic_write_text(args.out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    print(f"demo: wrote {scene.name}, {picture.name}, metrics.json into {args.out.resolve()}")
    return 0
