"""How balanced a two-person reference is before and after the partners' hands first meet.

    python -m benchmarks.reference_balance --motions outputs/salsa --json OUT.json

Per clip and person: the share of frames with a foot on the ground whose zero-moment point lies
more than 5 cm outside the soles (``reaction.metrics.balance``: from the centre of mass of the
simulated bodies' masses, smoothed over 0.1 s), and its median distance outside, over the frames
before any hand of one partner first comes within ``hands_meet_m`` of a hand of the other, and over
the frames after. Before that the partners cannot hold or pull each other, so a reference that
leaves its feet there asks for a motion no humanoid on its own feet can make; after it, they may
hold hands, and the ground alone need not balance each of them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import date
from pathlib import Path

import numpy as np

from reaction.io.files import atomic_write_text

OUTSIDE_M = 0.05


@dataclass
class ReferenceBalanceArgs:
    motions: Path = Path("outputs/salsa")
    """folder of canonical two-person clips (``physreaction data convert``)"""
    hands_meet_m: float = 0.15
    """hand-to-hand distance (m) at which the partners count as able to hold each other"""
    json: Path | None = None


def hands_meet_frame(clip, distance_m: float) -> int:
    """The first frame at which a hand of one partner is within distance_m of a hand of the other
    (the clip's frame count if never)."""
    from reaction.humanoid import skeleton as sk

    hands = [sk.body_index("L_Hand"), sk.body_index("R_Hand")]
    first, second = clip.body_pos_w[0][:, hands], clip.body_pos_w[1][:, hands]  # (T, 2, 3)
    gap = np.linalg.norm(first[:, :, None] - second[:, None], axis=-1).reshape(clip.num_frames, -1).min(-1)
    close = gap < distance_m
    return int(np.argmax(close)) if close.any() else clip.num_frames


def _summary(outside_m: np.ndarray) -> dict:
    standing = np.isfinite(outside_m)
    if not standing.any():
        return {"frames": int(len(outside_m)), "foot_on_ground": 0.0, "zmp_outside_5cm": None, "zmp_median_outside_m": None}
    on_feet = outside_m[standing]
    return {"frames": int(len(outside_m)), "foot_on_ground": round(float(standing.mean()), 3),
            "zmp_outside_5cm": round(float((on_feet > OUTSIDE_M).mean()), 3), "zmp_median_outside_m": round(float(np.median(on_feet)), 3)}  # fmt: skip


def run(args: ReferenceBalanceArgs) -> dict:
    from reaction.metrics.balance import zmp_outside_soles_m
    from reaction.motion.clip import InteractionClip

    paths = sorted(args.motions.glob("*.npz"))
    if not paths:
        raise SystemExit(f"no clips (*.npz) in {args.motions}")
    clips = {}
    for path in paths:
        clip = InteractionClip.load(path)
        if clip.num_persons != 2:
            continue
        meet = hands_meet_frame(clip, args.hands_meet_m)
        persons = []
        for person in range(2):
            # The default humanoid's masses and soles, as InteractionClip.balance: a clip keeps its bodies' poses, not their sizes.
            outside = zmp_outside_soles_m(clip.body_pos_w[person], clip.body_quat_w[person], clip.foot_contact[person], clip.fps)
            persons.append({"before_hands_meet": _summary(outside[:meet]), "after": _summary(outside[meet:])})
        clips[clip.name] = {"hands_meet_s": round(meet / clip.fps, 2), "persons": persons}
        print(f"{clip.name}: hands meet at {meet / clip.fps:.1f} s; ZMP > 5 cm outside before: "
              f"{[p['before_hands_meet']['zmp_outside_5cm'] for p in persons]}, after: {[p['after']['zmp_outside_5cm'] for p in persons]}")  # fmt: skip
    result = {"date": date.today().isoformat(), "command": f"python -m benchmarks.reference_balance --motions {args.motions}",
              "hands_meet_m": args.hands_meet_m, "outside_m": OUTSIDE_M, "clips": clips}  # fmt: skip
    if args.json is not None:
        atomic_write_text(args.json, json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    import tyro

    run(tyro.cli(ReferenceBalanceArgs))
