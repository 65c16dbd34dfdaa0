"""`physreaction train reactor`: the reactor's learning stages from a demonstration dataset."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Literal

from tasks.reaction.training import STAGES, ReactorTrainingConfig
from tools import checks


@dataclass
class TrainReactorArgs(ReactorTrainingConfig):
    """Learn the reactor from demonstrations (no reward): state/action VAEs, the contrastive
    forward dynamics model, the FDM-guided policy, then generalist-specialist rounds. Checkpoints,
    metrics.json, scalars.jsonl and TensorBoard events go to --out; OUT/reactor.pt is the result."""

    stage: Literal["vae", "fdm", "policy", "igsl", "all"] = "all"
    """one stage (the ones before it are read from --out) or all of them"""
    resume: bool = False
    """continue in --out: finished stages of the same config and data are kept, a partial one goes on"""
    threads: int | None = None
    """CPU threads for Torch; None: Torch's default"""

    def check(self) -> None:
        checks.existing_dir("--demos", self.demos)
        checks.usable_device("--device", self.device)
        checks.at_least("--threads", self.threads, 1)
        super().check()


def run_train_reactor(args: TrainReactorArgs) -> int:
    import torch
    from tqdm import tqdm

    from envs.rsl_rl_env import ScalarLogWriter
    from tasks.reaction.training import train_reactor

    if args.threads is not None:
        torch.set_num_threads(args.threads)
    bars: list[tqdm] = []

    def progress(label: str, total: int):
        for bar in bars:
            bar.close()
        bars[:] = [tqdm(total=total, desc=label, unit="step", leave=False)]
        return bars[0].update

    class LazyLog:
        """Opens the log in --out at the first scalar: input refused before training writes nothing."""

        writer: ScalarLogWriter | None = None

        def add_scalar(self, tag: str, value: float, step: int) -> None:
            if self.writer is None:
                self.writer = ScalarLogWriter(str(args.out))
            self.writer.add_scalar(tag, value, step)

    stages = STAGES if args.stage == "all" else (args.stage,)
    log = LazyLog()
    try:
        results = train_reactor(args, stages=stages, resume=args.resume, log_writer=log, progress=progress)
    finally:
        for bar in bars:
            bar.close()
        if log.writer is not None:
            log.writer.stop()
    print(json.dumps(results, indent=2))
    if (args.out / "reactor.pt").is_file():
        print(f"reactor: {args.out / 'reactor.pt'}")
    return 0
