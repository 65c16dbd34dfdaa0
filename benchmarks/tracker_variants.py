"""Tracker training variants side by side on one GPU, each from scratch for the same wall time,
so that their curves compare at (about) equal env steps.

    python -m benchmarks.tracker_variants --out runs/variants --minutes 20 --num-envs 4096 \\
        --salsa ../shared/data/cmu_salsa [--variant NAME="ARGS" ...]

Converts the CMU salsa pairs into OUT/clips on the GPU while a short warm-up run compiles the
kernels, then trains every variant on salsa 01-07 plus the built-in interactions (logs, curves and
the exported tracker in OUT/NAME), and plots them together (OUT/variants.png, .json). Without
--variant it compares the current settings with the candidates in DEFAULT_VARIANTS.
"""

from __future__ import annotations

import shlex
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

DEFAULT_VARIANTS = (
    "chosen=",
    # positions relative to the pelvis, as mjlab and ProtoMotions reward them: a drifted root no longer zeroes the pose's reward
    "chosen_local=--task.rewards.local-position-weight 0.2 --task.rewards.position-weight 0.3",
    "mirror=--mirror",
    # at -1e-4 about two thirds of the power penalty is the exploration noise's (cpu_tracker_failures_noise_872.json)
    "low_power=--task.rewards.power-weight -0.00002",
)


@dataclass
class TrackerVariantsArgs:
    out: Path = Path("runs/variants")
    minutes: float = 20.0
    """wall time of every variant's training"""
    num_envs: int = 4096
    """humanoids per variant"""
    salsa: Path = Path("../shared/data/cmu_salsa")
    device: str = "cuda"
    save_interval: int = 50
    """iterations between training checkpoints (OUT/NAME/model_*.pt): a lost machine costs only these"""
    variant: tuple[str, ...] = field(default_factory=lambda: DEFAULT_VARIANTS)
    """NAME=ARGS: extra `train tracker` arguments of each variant"""


def _cli(*words: str) -> list[str]:
    return [sys.executable, "-m", "tools.cli", *words]


def run(args: TrackerVariantsArgs) -> int:
    clips = args.out / "clips"
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "convert.log", "w") as log:
        convert = subprocess.Popen(_cli("data", "convert", "--format", "bvh", "--device", args.device, "--out", str(clips), str(args.salsa)), stdout=log, stderr=subprocess.STDOUT)
        with open(args.out / "warmup.log", "w") as warmup_log:  # compiles the kernels meanwhile
            subprocess.run(_cli("train", "tracker", "--device", args.device, "--num-envs", "64", "--max-iterations", "2", "--out", str(args.out / "warmup")),
                           stdout=warmup_log, stderr=subprocess.STDOUT, check=True)  # fmt: skip
        if convert.wait() != 0:
            raise RuntimeError(f"the conversion failed: see {args.out / 'convert.log'}")
    train_clips = [str(p) for p in sorted(clips.glob("60_0[1-7].npz"))]
    runs = []
    for variant in args.variant:
        name, _, extra = variant.partition("=")
        command = _cli("train", "tracker", "--motions", *train_clips, "--device", args.device, "--num-envs", str(args.num_envs),
                       "--max-iterations", "100000", "--max-minutes", str(args.minutes), "--out", str(args.out / name),
                       "--ppo.save-interval", str(args.save_interval), *shlex.split(extra))  # fmt: skip
        log = open(args.out / f"{name}.log", "w")
        runs.append((name, subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT), log))
    failed = []
    for name, process, log in runs:
        if process.wait() != 0:
            failed.append(name)
        log.close()
    finished = [str(args.out / name) for name, _, _ in runs if name not in failed]
    if finished:
        subprocess.run(_cli("plot", "training", *finished, "--out", str(args.out / "variants.png"), "--json", str(args.out / "variants.json")), check=False)
    if failed:
        print(f"variants that failed: {', '.join(failed)} (see their logs in {args.out})", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    import tyro

    sys.exit(run(tyro.cli(TrackerVariantsArgs)))
