"""`physreaction demo`: the main job on a built-in interaction pair.

Writes into the output folder: the USD scene, a contact-sheet picture and a JSON of metrics.
With the package's reactor (assets/reactor/reactor.pt) the built-in actor motion is replayed in
physics and the reactor reacts to it online, both in one MuJoCo world on the CPU (mode
"reaction"). Without one (or with --no-reactor) it says so and shows the tracked reference: with a
tracker checkpoint (the package's assets/tracker/tracker.pt, else its in-progress one)
both partners are simulated in one Newton world and tracked; the reference appears in the scene
as a translucent ghost. With --kinematic, or where the package holds no checkpoint, the pair is
played from the reference without simulation (the JSON says which in "mode").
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
from tools import checks

ASSETS = Path(__file__).resolve().parents[1] / "assets" / "tracker"
REACTOR = Path(__file__).resolve().parents[1] / "assets" / "reactor" / "reactor.pt"


@dataclass
class DemoArgs:
    """Simulate (or play) a built-in two-person interaction and write scene, picture, metrics."""

    interaction: str = "approach_handshake"
    """one of: approach_handshake, high_five, wave_and_wave_back, push_and_step_back"""
    out: Path = Path("outputs/demo")
    """output folder"""
    checkpoint: Path | None = None
    """tracker checkpoint (default: the package's tracker.pt, else its in-progress one); --kinematic plays the reference instead"""
    kinematic: bool = False
    """play the reference clip without simulation"""
    reactor: bool = True
    """react with the package's reactor where it has one (--no-reactor: the tracked reference)"""
    device: str = "cpu"

    def check(self) -> None:
        if self.interaction not in BUILTIN_INTERACTIONS:
            raise ValueError(f"unknown interaction {self.interaction!r}; choose from {', '.join(BUILTIN_INTERACTIONS)}")
        if self.checkpoint is not None and not self.checkpoint.is_file():
            raise FileNotFoundError(f"--checkpoint {self.checkpoint}: no such file")
        checks.usable_device("--device", self.device)

    def resolved_checkpoint(self) -> Path | None:
        """The checkpoint the demo simulates with; None: kinematic playback."""
        if self.kinematic:
            return None
        if self.checkpoint is not None:
            return self.checkpoint
        return next((p for p in (ASSETS / "tracker.pt", ASSETS / "in_progress" / "tracker.pt") if p.is_file()), None)


def run_reaction_demo(args: DemoArgs, clip, start: float) -> int:
    from tasks.reaction.session import ReactorSession, react_clip

    print(f"demo: {clip.name} ({clip.duration_s:.1f} s): the actor replayed in physics, the reactor ({REACTOR}) reacting online")
    session = ReactorSession.from_checkpoint(REACTOR)
    try:
        result = react_clip(session, clip)
    finally:
        session.close()
    rollout = result.clip
    clip_path = clip.save(args.out / f"{clip.name}.npz")
    rollout_path = rollout.save(args.out / f"{rollout.name}.npz")
    ghost = {"reference_body_pos_w": clip.body_pos_w, "reference_body_quat_w": clip.body_quat_w}
    scene = export_usd(
        args.out / f"{clip.name}.usd", rollout.body_pos_w, rollout.body_quat_w, clip.fps, source=f"builtin:{clip.name}", **ghost
    )
    picture = render_motion(
        rollout.body_pos_w, rollout.body_quat_w, clip.fps, f"{clip.name} (reaction)", args.out / f"{clip.name}.png"
    )
    metrics = {
        "interaction": clip.name, "mode": "reaction", "reactor": str(REACTOR), "frames": clip.num_frames, "fps": clip.fps,
        "reaction": result.metrics, "motion": rollout.describe(),
        "files": {"reference_clip": str(clip_path), "rollout": str(rollout_path), "usd": str(scene), "picture": str(picture)},
        "seconds": round(time.perf_counter() - start, 2),
    }  # fmt: skip
    atomic_write_text(args.out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    print(f"demo: reactor fell: {result.metrics['reactor_fell']}, {result.metrics['control_steps_per_s']:.0f} control steps/s")
    print(f"demo: wrote {scene.name}, {picture.name}, metrics.json into {args.out.resolve()}")
    return 0


def run_demo(args: DemoArgs) -> int:
    start = time.perf_counter()
    clip = BUILTIN_INTERACTIONS[args.interaction]()
    if args.reactor and not args.kinematic and args.checkpoint is None:
        if REACTOR.is_file():
            return run_reaction_demo(args, clip, start)
        print(f"demo: the package holds no reactor ({REACTOR}); showing the tracked reference instead")
    checkpoint = args.resolved_checkpoint()
    ghost = {}
    tracking = None
    if checkpoint is not None:
        from tasks.tracking.evaluation import summarize
        from tasks.tracking.policy import track_clips

        mode = "tracked-simulation"
        print(f"demo: {clip.name} ({clip.duration_s:.1f} s): simulating both partners in Newton, tracked by {checkpoint}")
        rollout = track_clips(checkpoint, [clip], args.device)
        shown = rollout.recorded[0]
        ghost = {"reference_body_pos_w": clip.body_pos_w, "reference_body_quat_w": clip.body_quat_w}
        tracking = summarize(rollout)
    else:
        mode = "kinematic-reference"
        shown = clip
        print(f"demo: {clip.name} ({clip.duration_s:.1f} s): playing the reference kinematically (no simulation)")
    clip_path = clip.save(args.out / f"{clip.name}.npz")
    if shown is not clip:
        shown.save(args.out / f"{shown.name}.npz")
    scene = export_usd(
        args.out / f"{clip.name}.usd", shown.body_pos_w, shown.body_quat_w, clip.fps, source=f"builtin:{clip.name}", **ghost
    )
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
