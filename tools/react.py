"""`physreaction react`: the reactor reacting in physics to the actor of each clip."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from reaction.io.files import atomic_write_text
from tools import checks

PACKAGED_REACTOR = Path(__file__).resolve().parents[1] / "assets" / "reactor" / "reactor.pt"


@dataclass
class ReactArgs:
    """Simulate both humans of every clip: the actor driven toward its recorded motion, the
    reactor by the reactor policy, online (each step sees the actor's next state only).

    Writes per clip OUT/<clip>_reaction.npz (canonical clip of both), .usd and .png, and
    OUT/react_report.json (falls, errors to the recorded reactor, jitter, closeness, speed).
    --device cpu steps one pair at a time on MuJoCo's C library; cuda steps all clips at once."""

    actor: Annotated[tuple[Path, ...], tyro.conf.arg(aliases=("--motions",))] = ()
    """two-person clip files or folders: their actor is replayed, their reactor is the reference"""
    builtin: bool = False
    """also the built-in interactions"""
    reactor: Path = PACKAGED_REACTOR
    """reactor checkpoint (reactor.pt of `physreaction train reactor`; default: the package's)"""
    out: Path = Path("outputs/react")
    device: str = "cpu"
    steps: int | None = None
    """control steps per clip (default: each clip's length)"""
    actor_index: int = 0
    """which person of the clips is the actor (the other reacts)"""
    pictures: bool = True
    """also write the USD scene and PNG of every clip"""

    def check(self) -> None:
        if not self.actor and not self.builtin:
            raise ValueError("nothing to react to: give --actor CLIP... or --builtin")
        if self.reactor == PACKAGED_REACTOR and not self.reactor.is_file():
            raise FileNotFoundError(
                f"the package holds no reactor ({PACKAGED_REACTOR}): give --reactor (`physreaction train reactor` writes OUT/reactor.pt)"
            )
        checks.existing_file("--reactor", self.reactor)
        checks.at_least("--steps", self.steps, 1)
        if self.actor_index not in (0, 1):
            raise ValueError(f"--actor-index must be 0 or 1, got {self.actor_index}")
        checks.usable_device("--device", self.device)


def run_react(args: ReactArgs) -> int:
    from reaction.io.render import render_motion
    from reaction.io.usd import export_usd
    from tasks.reaction.session import ReactorSession, react_clip, reaction_metrics
    from tasks.reaction.training import load_reactor_policy
    from tasks.tracking.clips import load_clips

    clips = load_clips(args.actor, args.builtin)
    policy, meta = load_reactor_policy(args.reactor, args.device)
    for clip in clips:
        if clip.num_frames < 2:
            raise ValueError(f"{clip.name}: {clip.num_frames} frame(s); the reactor needs the actor's next state, so at least 2")
        if args.steps is not None and args.steps > clip.num_frames - 1:
            raise ValueError(f"{clip.name}: --steps {args.steps}, but the clip has {clip.num_frames - 1} steps")
    report = {"reactor": str(args.reactor), "reactor_stage": meta.get("stage"), "device": args.device, "clips": {}}
    rollouts = []
    if args.device == "cpu":
        session = ReactorSession(policy, actor_index=args.actor_index)
        try:
            for clip in clips:
                result = react_clip(session, clip, args.steps)
                rollouts.append((clip, result.clip, result.metrics))
                print(f"{clip.name}: {result.metrics['steps']} steps, reactor fell: {result.metrics['reactor_fell']}, "
                      f"{result.metrics['control_steps_per_s']:.0f} steps/s")  # fmt: skip
        finally:
            session.close()
    else:
        from tasks.reaction.batched import react_clips_batched

        batch, timing = react_clips_batched(policy, clips, args.device, args.actor_index, args.steps)
        report["batched"] = timing
        rollouts = [(clip, rollout, reaction_metrics(rollout, clip, args.actor_index)) for clip, rollout in zip(clips, batch)]
    args.out.mkdir(parents=True, exist_ok=True)
    for clip, rollout, metrics in rollouts:
        files = {"rollout": str(rollout.save(args.out / f"{rollout.name}.npz"))}
        if args.pictures:
            frames = rollout.num_frames
            ghost = {"reference_body_pos_w": clip.body_pos_w[:, :frames], "reference_body_quat_w": clip.body_quat_w[:, :frames]}
            files["usd"] = str(
                export_usd(
                    args.out / f"{rollout.name}.usd",
                    rollout.body_pos_w,
                    rollout.body_quat_w,
                    clip.fps,
                    source=f"reaction:{clip.name}",
                    **ghost,
                )
            )
            files["picture"] = str(
                render_motion(
                    rollout.body_pos_w, rollout.body_quat_w, clip.fps, f"{clip.name}: reaction", args.out / f"{rollout.name}.png"
                )
            )
        report["clips"][clip.name] = {**metrics, "files": files}
    atomic_write_text(args.out / "react_report.json", json.dumps(report, indent=2) + "\n")
    print(f"react: wrote {len(rollouts)} rollouts and react_report.json into {args.out.resolve()}")
    return 0
