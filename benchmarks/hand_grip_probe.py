"""A probe, not a feature: would a grip between the partners' hands let the sampling search follow
the salsa pairs once their hands meet?

    python -m benchmarks.hand_grip_probe --motions outputs/salsa --json OUT.json

After the hands first meet, the salsa references leave their feet: 52-87% of each dancer's frames
have the zero-moment point more than 5 cm outside the soles (``benchmarks.reference_balance``), so
the dancers hold and pull each other, which the simulated hands (boxes that can push) cannot. Here
the paired MuJoCo model gets four connect constraints, one per pair of an actor hand and a reactor
hand, with their contacts excluded; a pair holds (its constraint is active) during the control
steps where the reference hands are within ``grip_m`` of each other, and then the two hand origins
are held together, with no limit on the force. The project's simulation has no grip: this module
adds one for the measurement alone, by wrapping the paired world's builder while ``MujocoRollout``
builds its model, and runs the sampling tracker on a window of each clip that starts where its
hands meet, with the grip and with the project's own model (the hands' contacts on), one core per
run. It reports the seconds each partner stays within 0.5 m of its reference and the simulated
hand distance while a pair holds.
"""

from __future__ import annotations

import dataclasses
import json
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from datetime import date
from pathlib import Path

import numpy as np

from reaction.humanoid import skeleton as sk
from reaction.io.files import atomic_write_text

HAND_BODIES = (sk.body_index("L_Hand"), sk.body_index("R_Hand"))
HAND_PAIRS = [(actor, reactor) for actor in HAND_BODIES for reactor in HAND_BODIES]
"""(actor hand, reactor hand) body indices, in the order of the grip constraints"""


@dataclass
class HandGripProbeArgs:
    motions: Path = Path("outputs/salsa")
    clips: tuple[str, ...] = ("60_01", "60_02", "60_05")
    seconds: float = 4.0
    """the length tracked from the frame where the hands first meet"""
    hands_meet_m: float = 0.15
    """hand distance at which the window starts (``benchmarks.reference_balance``)"""
    grip_m: float = 0.12
    """reference hand distance below which a pair holds"""
    samples: int = 128
    seeds: tuple[int, ...] = (0, 1)
    processes: int = 2
    json: Path | None = None


def hand_pair_distance(body_pos_w: np.ndarray) -> np.ndarray:
    """(T, 4) m between the hands of each pair (``HAND_PAIRS``) of two-person body positions (2, T, 24, 3)."""
    hands = body_pos_w[:, :, list(HAND_BODIES)]  # (2, T, 2, 3)
    return np.linalg.norm(hands[0][:, :, None] - hands[1][:, None, :], axis=-1).reshape(body_pos_w.shape[1], len(HAND_PAIRS))


def grip_rollout(holds: np.ndarray | None, threads: int = 1):
    """A ``MujocoRollout`` of the paired model with four hand-to-hand connects, active at the clip
    frames where ``holds`` (T, 4) says (none where None); the frame of a start state is its time."""
    import newton

    import reaction.sim.paired as paired
    from reaction.sim.mujoco_rollout import MujocoRollout

    plain_builder = paired.build_pair_builder

    def builder_with_grips(config):
        builder = plain_builder(config)
        shapes: dict[int, list[int]] = {}
        for shape, body in enumerate(builder.shape_body):
            shapes.setdefault(body, []).append(shape)
        for actor, reactor in HAND_PAIRS:
            reactor_body = sk.NUM_BODIES + reactor
            newton.solvers.mujoco.add_equality_connect(builder, actor, reactor_body, anchor=(0.0, 0.0, 0.0), enabled=False)
            builder.shape_collision_filter_pairs.extend((a, b) for a in shapes.get(actor, []) for b in shapes.get(reactor_body, []))
        return builder

    class GripRollout(MujocoRollout):
        def eq_active(self, start, steps: int) -> np.ndarray:
            """(B, steps, neq): the grips of each control step from each start state's clip frame."""
            active = np.broadcast_to(self.model.eq_active0, (len(start), steps, self.model.neq)).copy()
            if holds is not None:
                first = np.rint(start.physics[:, 0] * self.config.control_hz).astype(int)
                active[..., : len(HAND_PAIRS)] = holds[np.minimum(first[:, None] + 1 + np.arange(steps), len(holds) - 1)]
            return active

        def rollout(self, start, pd_targets, eq_active=None):
            return super().rollout(start, pd_targets, self.eq_active(start, pd_targets.shape[1]))

        def advance(self, start, pd_targets, contact_forces=False, eq_active=None):
            return super().advance(start, pd_targets, contact_forces, self.eq_active(start, pd_targets.shape[1]))

    paired.build_pair_builder = builder_with_grips
    try:
        engine = GripRollout(threads=threads)
    finally:
        paired.build_pair_builder = plain_builder
    # The compiler put each second anchor where the first sits at the rest pose (the partners 1 m
    # apart); a grip holds the two hand origins together.
    engine.model.eq_data[: len(HAND_PAIRS), 3:6] = 0.0
    return engine


def track_window(args: HandGripProbeArgs, name: str, seed: int, grip: bool) -> dict:
    from reaction.motion.clip import InteractionClip
    from tasks.tracking.evaluation import score_rollouts
    from tasks.tracking.sampling import SamplingTracker, SamplingTrackerConfig

    from .reference_balance import hands_meet_frame
    from .sampling_variants import CLIP_ARRAYS

    clip = InteractionClip.load(args.motions / f"{name}.npz")
    first = hands_meet_frame(clip, args.hands_meet_m)
    frames = min(clip.num_frames - first, int(round(args.seconds * clip.fps)) + 1)
    window = dataclasses.replace(clip, **{key: getattr(clip, key)[:, first : first + frames] for key in CLIP_ARRAYS})
    holds = hand_pair_distance(window.body_pos_w) < args.grip_m
    tracker = SamplingTracker(SamplingTrackerConfig(samples=args.samples, seed=seed), threads=1)
    try:
        if grip:  # without it, the project's own model: the hands touch and push as always
            tracker.engine.close()
            tracker.engine = grip_rollout(holds)
        result = tracker.track(window)
    finally:
        tracker.close()
    held = hand_pair_distance(result.rollout_clip.body_pos_w)[holds]
    return {
        "clip": name, "seed": seed, "grip": grip, "start_s": round(first / clip.fps, 3), "held_share": float(holds.any(-1).mean()),
        "tracked_s_per_partner": [round(float(v), 3) for v in score_rollouts([window], [result.rollout_clip]).metrics["tracked_s"]],
        "sim_hand_distance_while_held_m": float(np.median(held)) if held.size else None, "wall_s": round(result.wall_s, 1),
    }  # fmt: skip


def run(args: HandGripProbeArgs) -> dict:
    jobs = [(name, seed, grip) for name in args.clips for seed in args.seeds for grip in (False, True)]
    with ProcessPoolExecutor(max_workers=args.processes) as pool:
        rows = list(pool.map(track_window, [args] * len(jobs), *zip(*jobs)))
    report = {"date": date.today().isoformat(), "command": "python -m benchmarks.hand_grip_probe", "samples": args.samples, "seconds": args.seconds,
              "grip_m": args.grip_m, "hands_meet_m": args.hands_meet_m, "runs": rows}  # fmt: skip
    for grip in (False, True):
        tracked = [v for row in rows if row["grip"] == grip for v in row["tracked_s_per_partner"]]
        report["grip" if grip else "no_grip"] = {"mean_tracked_s_per_partner": float(np.mean(tracked))}
        for person, role in enumerate(("actor", "reactor")):
            report["grip" if grip else "no_grip"][f"mean_tracked_s_{role}"] = float(np.mean([row["tracked_s_per_partner"][person] for row in rows if row["grip"] == grip]))
    print(json.dumps({k: v for k, v in report.items() if k != "runs"}, indent=1))
    if args.json is not None:
        atomic_write_text(args.json, json.dumps(report, indent=1) + "\n")
    return report


if __name__ == "__main__":
    import tyro

    run(tyro.cli(HandGripProbeArgs))
