"""The reaction evaluation: the paper's table for any method that produces rollouts.

A method's rollouts (two-person clips, the reactor simulated or predicted) are scored against the
recorded clips they react to: FVD and diversity of the reactor's motion features (the frozen
encoder of reaction.metrics.features, named in every result), ground distance, interpenetration
with the actor, falls, error to the recorded reactor, jitter, and the method's speed. Scoring the
recorded clips themselves gives the table's "real" row.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from reaction.humanoid.geometry import collision_capsules_b, collision_points_b
from reaction.metrics.features import MotionEncoder, motion_features, reaction_windows
from reaction.metrics.interaction import diversity, frechet_distance, ground_distance_mm, interpenetration
from reaction.metrics.motion import fall_frame, foot_skating_ratio, mean_jerk, mpjpe_mm
from reaction.motion.clip import InteractionClip

DIVERSITY_PAIRS = 300
"""random pairs of generated windows per draw behind Div"""
FVD_SAMPLES = 1000
"""windows drawn (without replacement) from each of the generated and real sets per draw"""
FVD_SEEDS = 10
"""draws of windows (seeds of the window sampler, not of the rollouts) behind FVD and Div"""
WINDOW_STRIDE_FRAMES = 3
"""a 2-s window starts every 0.1 s: overlapping windows, so that a few clips still give hundreds"""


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
            "foot_skating": foot_skating_ratio(pos[reactor], rollout.fps),
        }  # fmt: skip
        generated.append(reaction_windows(pos, quat, actor_index, WINDOW_STRIDE_FRAMES))
        real.append(reaction_windows(reference.body_pos_w[:, :frames], reference.body_quat_w[:, :frames], actor_index, WINDOW_STRIDE_FRAMES))
    generated_features = motion_features(encoder, np.concatenate(generated))
    real_features = motion_features(encoder, np.concatenate(real))
    values = list(per_clip.values())
    summary = {
        **seeded_feature_scores(generated_features, real_features),
        "windows": len(generated_features), "real_windows": len(real_features),
        "gd_mm": float(np.mean([v["gd_mm"] for v in values])), "iv_cm3": float(np.mean([v["iv_cm3"] for v in values])),
        "id_mm": float(np.mean([v["id_mm"] for v in values])), "fall_rate": float(np.mean([v["reactor_fell"] for v in values])),
        "standing_s": float(np.mean([v["standing_s"] for v in values])),
        "mpjpe_mm": float(np.mean([v["mpjpe_mm"] for v in values])), "jerk_m_per_s3": float(np.mean([v["jerk_m_per_s3"] for v in values])),
        "foot_skating": float(np.mean([v["foot_skating"] for v in values])),
        "fps": None if speed is None else speed.get("fps"),
    }  # fmt: skip
    return {"method": method, "encoder": encoder_version, "summary": summary, "clips": per_clip, "speed": speed or {}}


def seeded_feature_scores(generated: np.ndarray, real: np.ndarray, seeds: int = FVD_SEEDS, samples: int = FVD_SAMPLES) -> dict:
    """FVD and Div, mean and std over ``seeds`` draws of windows: per draw, FVD between up to
    ``samples`` windows drawn without replacement from each set of (N, F) features (all of them
    where a set has fewer, so every draw gives the same FVD then), and Div over DIVERSITY_PAIRS
    random pairs of generated windows. None where a set has under 2 windows. The rollouts' own
    seeds are ``combine_seeds``'s."""
    if min(len(generated), len(real)) < 2:
        return {"fvd": None, "fvd_std": None, "diversity": None, "diversity_std": None}
    fvd, div = [], []
    for seed in range(seeds):  # over draws
        rng = np.random.default_rng(seed)
        picked_generated = np.sort(rng.permutation(len(generated))[:samples])
        picked_real = np.sort(rng.permutation(len(real))[:samples])
        fvd.append(frechet_distance(generated[picked_generated], real[picked_real]))
        div.append(diversity(generated, DIVERSITY_PAIRS, seed))
    return {"fvd": float(np.mean(fvd)), "fvd_std": float(np.std(fvd)), "diversity": float(np.mean(div)), "diversity_std": float(np.std(div)),
            "fvd_seeds": seeds, "fvd_samples": min(samples, len(generated), len(real)), "diversity_pairs": DIVERSITY_PAIRS}  # fmt: skip


def perturbed_start(clip: InteractionClip, noise_rad: float, seed: int) -> InteractionClip:
    """The clip with Gaussian noise (std ``noise_rad``) on both persons' first-frame hinge angles:
    where a seeded rollout starts. Later frames, which the actor follows, are the recording's."""
    angles = clip.joint_angles.copy()
    angles[:, 0] += np.random.default_rng(seed).normal(0.0, noise_rad, angles[:, 0].shape).astype(angles.dtype)
    return dataclasses.replace(clip, joint_angles=angles)


def combine_seeds(results: list[dict]) -> dict:
    """One result from the results of several seeds: every summary number is the mean over seeds,
    with its std over seeds as ``<key>_std`` (for FVD and Div it replaces the std over window
    draws); per-clip numbers of the first seed; all the seeds' summaries under ``per_seed``."""
    if len(results) == 1:
        return results[0]
    summaries = [r["summary"] for r in results]
    combined = dict(summaries[0])
    for key, value in summaries[0].items():
        values = [s.get(key) for s in summaries]
        if key.endswith("_std") or not isinstance(value, (int, float)) or isinstance(value, bool) or any(v is None for v in values):
            continue
        if key in ("fvd_seeds", "fvd_samples", "diversity_pairs", "windows", "real_windows", "fps"):
            continue  # settings and counts, the same for every seed (fps: measured over all of them)
        combined[key], combined[f"{key}_std"] = float(np.mean(values)), float(np.std(values))
    combined["rollout_seeds"] = len(results)
    return {**results[0], "summary": combined, "per_seed": summaries}


REPORT_COLUMNS = (("fvd", "FVD", "{:.2f}"), ("diversity", "Div", "{:.2f}"), ("gd_mm", "GD (mm)", "{:.1f}"), ("iv_cm3", "IV (cm^3)", "{:.2f}"),
                  ("id_mm", "ID (mm)", "{:.1f}"), ("fall_rate", "falls", "{:.0%}"), ("standing_s", "up (s)", "{:.1f}"), ("mpjpe_mm", "MPJPE (mm)", "{:.0f}"), ("foot_skating", "skate", "{:.0%}"), ("fps", "fps", "{:.0f}"))  # fmt: skip


REPORT_SPREAD = ("fvd", "diversity", "standing_s", "mpjpe_mm")
"""columns shown with their std (over rollout seeds, or for FVD and Div over window draws)"""


def report_table(results: list[dict]) -> str:
    """The paper's table as Markdown, one row per result (as score_rollouts returns them)."""
    encoders = sorted({r["encoder"] for r in results})
    header = "| method | " + " | ".join(title for _, title, _ in REPORT_COLUMNS) + " |"
    lines = [header, "|" + "---|" * (len(REPORT_COLUMNS) + 1)]
    for result in results:
        cells = []
        for key, _, form in REPORT_COLUMNS:
            value = result["summary"].get(key)
            spread = result["summary"].get(f"{key}_std") if key in REPORT_SPREAD else None
            cells.append("-" if value is None else form.format(value) + ("" if spread is None else " ± " + form.format(spread)))
        lines.append(f"| {result['method']} | " + " | ".join(cells) + " |")
    lines.append("")
    first = results[0]["summary"]
    if "fvd_seeds" in first:
        counts = sorted({r["summary"]["windows"] for r in results if "windows" in r["summary"]})
        windows = "-".join(str(c) for c in ((counts[0], counts[-1]) if len(counts) > 1 else counts)) or "?"
        lines.append(
            f"Motion features: encoder {', '.join(encoders)}; 2-s windows starting every 0.1 s. Each FVD is between up to "
            f"{FVD_SAMPLES} windows drawn from the generated and from the real windows (all of them where there are fewer: "
            f"{windows} windows per method here), each Div over {first['diversity_pairs']} random pairs of generated windows, "
            f"both averaged over {first['fvd_seeds']} draws."
        )
        seeds = sorted({r["summary"].get("rollout_seeds", 1) for r in results})
        if seeds != [1]:
            noise = sorted({r.get("rollout_noise_rad") for r in results if r.get("rollout_noise_rad") is not None})
            lines.append(
                f"Rollout seeds per method: {', '.join(str(x) for x in seeds)}; each seed starts from the clips' first frame with "
                f"Gaussian noise of std {', '.join(f'{n:g}' for n in noise)} rad on both humans' hinge angles, and ± is the std "
                "over the seeds (with one seed, FVD's and Div's ± is over the draws)."
            )
    else:  # results written before the seeded scores
        lines.append(f"Motion features: encoder {', '.join(encoders)}; diversity over {first.get('diversity_pairs')} random pairs.")
    return "\n".join(lines) + "\n"
