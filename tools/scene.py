"""`physreaction export usd` and `physreaction render`: look at clips and rollouts."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from reaction.io.render import render_motion
from reaction.io.usd import export_usd
from reaction.motion.clip import InteractionClip
from tools import checks


@dataclass
class ExportUsdArgs:
    """Write a canonical clip or a recorded rollout (.npz) as a USD scene."""

    input: Annotated[Path, tyro.conf.Positional]
    """clip or rollout file (.npz, canonical format)"""
    out: Path = Path("scene.usd")
    """output scene: .usd / .usdc (binary) or .usda (text)"""
    reference: Path | None = None
    """optional kinematic reference clip, shown as a translucent ghost"""

    def check(self) -> None:
        checks.existing_file("input", self.input)
        checks.existing_file("--reference", self.reference)


@dataclass
class RenderArgs:
    """Render a clip or rollout headless: .png contact sheet, .gif or .mp4 animation."""

    input: Annotated[Path, tyro.conf.Positional]
    out: Path = Path("clip.png")
    width: int = 1200
    height: int = 800
    title: str | None = None

    def check(self) -> None:
        checks.at_least("--width", self.width, 16)
        checks.at_least("--height", self.height, 16)
        checks.existing_file("input", self.input)


def run_export_usd(args: ExportUsdArgs) -> int:
    clip = InteractionClip.load(args.input)
    reference = InteractionClip.load(args.reference) if args.reference else None
    path = export_usd(
        args.out,
        clip.body_pos_w,
        clip.body_quat_w,
        clip.fps,
        source=str(args.input),
        reference_body_pos_w=None if reference is None else reference.body_pos_w[:, : clip.num_frames],
        reference_body_quat_w=None if reference is None else reference.body_quat_w[:, : clip.num_frames],
    )
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB, {clip.num_frames} frames at {clip.fps:g} fps)")
    return 0


def run_render(args: RenderArgs) -> int:
    clip = InteractionClip.load(args.input)
    path = render_motion(clip.body_pos_w, clip.body_quat_w, clip.fps, args.title or clip.name, args.out, (args.width, args.height))
    print(f"wrote {path}")
    return 0
