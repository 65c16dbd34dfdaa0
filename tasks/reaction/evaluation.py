"""The reaction evaluation: the paper's table for any method that produces rollouts.

A method's rollouts (two-person clips, the reactor simulated or predicted) are scored against the
recorded clips they react to: FVD and diversity of the reactor's motion features (the frozen
encoder of reaction.metrics.features, named in every result), ground distance, interpenetration
with the actor, falls, error to the recorded reactor, jitter, and the method's speed. Scoring the
recorded clips themselves gives the table's "real" row.
"""

from __future__ import annotations

import numpy as np
import torch

from reaction.humanoid.geometry import collision_capsules_b, collision_points_b
from reaction.metrics.features import MotionEncoder, motion_features, reaction_windows
from reaction.metrics.interaction import diversity, frechet_distance, ground_distance_mm, interpenetration
from reaction.metrics.motion import fall_frame, mean_jerk, mpjpe_mm
from reaction.motion.clip import InteractionClip

DIVERSITY_PAIRS = 300


def score_rollouts(method: str, rollouts: list[InteractionClip], references: list[InteractionClip], encoder: MotionEncoder, encoder_version: str,
                   actor_index: int = 0, speed: dict | None = None) -> dict:  # fmt: skip
    """{"method", "encoder", "summary", "clips"} for rollouts[i] reacting to references[i]."""
    if len(rollouts) != len(references):
        raise ValueError(f"{len(rollouts)} rollouts for {len(references)} reference clips")
    reactor = 1 - actor_index
    points_b, radius_b = collision_points_b(dtype=torch.float64)
    ends_b, capsule_radius_b = collision_capsules_b(dtype=torch.float64)
    ends_pair, radius_pair = ends_b.expand(2, -1, -1, -1), capsule_radius_b.expand(2, -1)
    per_clip, generated, real = {}, [], []
    for rollout, reference in zip(rollouts, references):
        frames = min(rollout.num_frames, reference.num_frames)
        pos, quat = rollout.body_pos_w[:, :frames], rollout.body_quat_w[:, :frames]
        gd, still = ground_distance_mm(pos[reactor], quat[reactor], points_b, radius_b, rollout.fps)
        depth, volume = interpenetration(np.moveaxis(pos, 0, 1), np.moveaxis(quat, 0, 1), ends_pair, radius_pair)
        fell = fall_frame(pos[reactor])
        per_clip[reference.name] = {
            "frames": frames, "gd_mm": gd, "gd_still_frames": still,
            "id_mm": float(1000.0 * depth.max()), "iv_cm3": float(1e6 * volume.mean()),
            "reactor_fell": fell is not None, "standing_s": (frames if fell is None else fell) / rollout.fps,
            "mpjpe_mm": mpjpe_mm(pos[reactor], reference.body_pos_w[reactor, :frames]),
            "jerk_m_per_s3": mean_jerk(pos[reactor], rollout.fps),
        }  # fmt: skip
        generated.append(reaction_windows(pos, quat, actor_index))
        real.append(reaction_windows(reference.body_pos_w[:, :frames], reference.body_quat_w[:, :frames], actor_index))
    generated_features = motion_features(encoder, np.concatenate(generated))
    real_features = motion_features(encoder, np.concatenate(real))
    values = list(per_clip.values())
    summary = {
        "fvd": frechet_distance(generated_features, real_features) if min(len(generated_features), len(real_features)) > 1 else None,
        "diversity": diversity(generated_features, DIVERSITY_PAIRS) if len(generated_features) > 1 else None,
        "diversity_pairs": DIVERSITY_PAIRS, "windows": len(generated_features),
        "gd_mm": float(np.mean([v["gd_mm"] for v in values])), "iv_cm3": float(np.mean([v["iv_cm3"] for v in values])),
        "id_mm": float(np.mean([v["id_mm"] for v in values])), "fall_rate": float(np.mean([v["reactor_fell"] for v in values])),
        "standing_s": float(np.mean([v["standing_s"] for v in values])),
        "mpjpe_mm": float(np.mean([v["mpjpe_mm"] for v in values])), "jerk_m_per_s3": float(np.mean([v["jerk_m_per_s3"] for v in values])),
        "fps": None if speed is None else speed.get("fps"),
    }  # fmt: skip
    return {"method": method, "encoder": encoder_version, "summary": summary, "clips": per_clip, "speed": speed or {}}


REPORT_COLUMNS = (("fvd", "FVD", "{:.2f}"), ("diversity", "Div", "{:.2f}"), ("gd_mm", "GD (mm)", "{:.1f}"), ("iv_cm3", "IV (cm^3)", "{:.2f}"),
                  ("id_mm", "ID (mm)", "{:.1f}"), ("fall_rate", "falls", "{:.0%}"), ("standing_s", "up (s)", "{:.1f}"), ("mpjpe_mm", "MPJPE (mm)", "{:.0f}"), ("fps", "fps", "{:.0f}"))  # fmt: skip


def report_table(results: list[dict]) -> str:
    """The paper's table as Markdown, one row per result (as score_rollouts returns them)."""
    encoders = sorted({r["encoder"] for r in results})
    header = "| method | " + " | ".join(title for _, title, _ in REPORT_COLUMNS) + " |"
    lines = [header, "|" + "---|" * (len(REPORT_COLUMNS) + 1)]
    for result in results:
        cells = []
        for key, _, form in REPORT_COLUMNS:
            value = result["summary"].get(key)
            cells.append("-" if value is None else form.format(value))
        lines.append(f"| {result['method']} | " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(
        f"Motion features: encoder {', '.join(encoders)}; diversity over {results[0]['summary']['diversity_pairs']} random pairs."
    )
    return "\n".join(lines) + "\n"
