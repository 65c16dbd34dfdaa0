"""Sampling-tracker settings side by side on the first seconds of a few clips (the README's "4-s test").

    python -m benchmarks.sampling_variants --motions outputs/salsa --clips 60_01 60_02 60_05 60_10 \\
        --seconds 4 --variant default= rollouts_256="samples=256" hz_240="physics_hz=240" --json OUT.json

Every variant tracks the first ``--seconds`` of every clip with the sampling tracker (on MuJoCo's C
library, or with ``--device cuda`` on the batched simulation, all of a variant's clips and seeds
searched together) and reports the seconds each partner stays within 0.5 m of its reference (the success
criterion of ``eval tracker``, ``reaction.metrics.tracking``), their mean, and the wall time. A
variant is NAME=OVERRIDES, the overrides space-separated KEY=VALUE pairs of
``SamplingTrackerConfig`` fields, ``physics_hz`` of the simulation or ``friction`` (both humanoids and
the ground); ``default=`` runs the defaults.
Every clip is tracked once per ``--seeds`` seed (the search's perturbations). With ``--alone`` each
partner is tracked on its own: the other is replaced by a still copy of the tracked one's first
frame 20 m away, so the search's whole choice is on one partner (is sharing it what makes them fall?).
The short window is what makes a comparison affordable on a 2-core CPU: most salsa clips lose a
partner within their first 2-3 s, so the first 4 s already tell settings apart. The JSON is
rewritten after every clip.
"""

from __future__ import annotations

import dataclasses
import json
import platform
from dataclasses import dataclass, field
from datetime import date
from pathlib import Path

import numpy as np

from reaction.io.files import atomic_write_text

SIM_KEYS = ("physics_hz", "friction")


@dataclass
class SamplingVariantsArgs:
    motions: Path = Path("outputs/salsa")
    """folder of canonical clips (``physreaction data convert``)"""
    clips: tuple[str, ...] = ("60_01", "60_02", "60_05", "60_10")
    seconds: float = 4.0
    """the length of each clip that is tracked, from its first frame"""
    variant: tuple[str, ...] = field(default_factory=lambda: ("default=",))
    """NAME=KEY=VALUE KEY=VALUE ...: overrides of SamplingTrackerConfig fields (or physics_hz, friction)"""
    samples: int = 128
    """rollouts per window where a variant does not set ``samples`` (the README's sampling numbers use 128)"""
    seeds: tuple[int, ...] = (0,)
    """search seeds per clip: which partner falls first changes from seed to seed, so comparing
    settings closer than about 0.3 s of the mean takes several"""
    alone: bool = False
    """track each partner on its own (the other a still copy 20 m away); the mean is over the tracked partners"""
    threads: int = 1
    """MuJoCo rollout threads (1 leaves the other core to a second run beside this one)"""
    device: str = "cpu"
    """cpu: rollouts on MuJoCo's C library; cuda: worlds of the batched simulation"""
    clips_at_once: int | None = None
    """(clip, seed) searches stepped together; None: 1 on the CPU, all of a variant's elsewhere"""
    json: Path | None = None


def parse_variant(text: str) -> tuple[str, dict, dict]:
    """(name, tracker overrides, simulation overrides) of ``NAME=KEY=VALUE KEY=VALUE``."""
    from reaction.humanoid.mjcf import HumanoidConfig
    from reaction.sim.paired import SimConfig
    from tasks.tracking.sampling import SamplingTrackerConfig

    name, sep, overrides = text.partition("=")
    if not sep or not name:
        raise ValueError(f"a variant is NAME=OVERRIDES (OVERRIDES may be empty), got {text!r}")
    tracker_defaults = {f.name: f.default for f in dataclasses.fields(SamplingTrackerConfig)}
    sim_defaults = {f.name: f.default for f in dataclasses.fields(SimConfig) if f.name in SIM_KEYS}
    sim_defaults["friction"] = HumanoidConfig().friction
    tracker, sim = {}, {}
    for pair in overrides.split():
        key, sep, value = pair.partition("=")
        if not sep:
            raise ValueError(f"variant {name!r}: {pair!r} is not KEY=VALUE")
        defaults, target = (tracker_defaults, tracker) if key in tracker_defaults else (sim_defaults, sim)
        if key not in defaults:
            raise ValueError(f"variant {name!r}: {key!r} is neither a SamplingTrackerConfig field nor one of {SIM_KEYS}")
        target[key] = type(defaults[key])(value)
    return name, tracker, sim


def simulation_config(overrides: dict):
    """The one-world MuJoCo C simulation of a variant; ``friction`` sets both humanoids' geoms and
    the ground (``HumanoidConfig.friction``), the other keys are SimConfig fields."""
    from reaction.humanoid.mjcf import HumanoidConfig
    from reaction.sim.paired import SimConfig

    overrides = dict(overrides)
    if "friction" in overrides:
        humanoid = HumanoidConfig(friction=overrides.pop("friction"))
        overrides.update(actor=humanoid, reactor=humanoid)
    return SimConfig(num_worlds=1, cpu_solver="mujoco", **overrides)


def alone_clip(clip, person: int):
    """``clip`` with the partner of ``person`` replaced by a still copy of person's first frame,
    20 m away along x: two humanoids that never meet, one of them to track."""
    arrays = {key: getattr(clip, key).copy() for key in CLIP_ARRAYS}
    other = 1 - person
    for key, values in arrays.items():
        values[other] = 0.0 if key in ("body_lin_vel_w", "body_ang_vel_w", "joint_velocities") else values[person, :1]
    arrays["root_pos_w"][other, :, 0] += 20.0
    arrays["body_pos_w"][other, :, :, 0] += 20.0
    return dataclasses.replace(clip, **arrays)


CLIP_ARRAYS = ("root_pos_w", "root_quat_w", "joint_angles", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w", "joint_velocities", "foot_contact")


def run(args: SamplingVariantsArgs) -> dict:
    from reaction.motion.clip import InteractionClip
    from tasks.tracking.evaluation import score_rollouts, trim_clip
    from tasks.tracking.sampling import SamplingTracker, SamplingTrackerConfig

    variants = [parse_variant(text) for text in args.variant]  # all parsed before anything runs
    paths = [args.motions / f"{name}.npz" for name in args.clips]
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"clips not found: {', '.join(missing)} (convert them with `physreaction data convert`)")
    references = [InteractionClip.load(p) for p in paths]
    references = [trim_clip(c, min(c.num_frames, int(round(args.seconds * c.fps)) + 1)) for c in references]
    # (clip to track, the partner it is scored on: None for both)
    tasks = [(alone_clip(c, person), person) for c in references for person in (0, 1)] if args.alone else [(c, None) for c in references]
    report = {
        "date": date.today().isoformat(),
        "cpu": platform.processor() or platform.machine(),
        "threads": args.threads,
        "device": args.device,
        "samples_unless_overridden": args.samples,
        "seconds": args.seconds,
        "seeds": list(args.seeds),
        "clips": list(args.clips),
        "alone": args.alone,
        "variants": {},
    }
    for name, tracker_overrides, sim_overrides in variants:
        config = SamplingTrackerConfig(**{"samples": args.samples, **tracker_overrides})
        sim = simulation_config(sim_overrides)
        attempts = [(reference, person, seed) for reference, person in tasks for seed in args.seeds]
        clips_at_once = args.clips_at_once or (1 if args.device == "cpu" else len(attempts))
        tracker = SamplingTracker(config, sim=sim, threads=args.threads, device=args.device, clips_at_once=clips_at_once)
        rows = []
        try:
            for index, result in tracker.track_many([(reference, seed) for reference, _, seed in attempts]):
                reference, person, seed = attempts[index]
                metrics = score_rollouts([reference], [result.rollout_clip]).metrics
                rows.append({
                    "clip": reference.name,
                    **({} if person is None else {"alone": person}),
                    "seed": seed,
                    "tracked_s_per_partner": [round(float(v), 3) for v in metrics["tracked_s"]],
                    "wall_s": round(result.wall_s, 1),  # with several searches at once, theirs too
                })  # fmt: skip
                tracked = [v for row in rows for h, v in enumerate(row["tracked_s_per_partner"]) if row.get("alone", h) == h]
                report["variants"][name] = {
                    "overrides": {**tracker_overrides, **sim_overrides},
                    "mean_tracked_s_per_partner": float(np.mean(tracked)),
                    "per_clip": rows,
                }
                print(f"{name} {reference.name}{'' if person is None else f' partner {person} alone'} seed {seed}: {rows[-1]['tracked_s_per_partner']} s tracked, {rows[-1]['wall_s']} s", flush=True)
                if args.json is not None:
                    atomic_write_text(args.json, json.dumps(report, indent=1))
        finally:
            tracker.close()
        print(f"{name}: mean {report['variants'][name]['mean_tracked_s_per_partner']:.2f} s tracked per partner", flush=True)
    return report


def main() -> None:
    import tyro

    run(tyro.cli(SamplingVariantsArgs))


if __name__ == "__main__":
    main()
