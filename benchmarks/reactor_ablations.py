"""The reactor's learning pipeline and its ablations on one demo dataset, validation numbers side by side.

    python -m benchmarks.reactor_ablations --demos outputs/demos_salsa --out runs/reactor \\
        --validation-clips 60_10 60_11 --json benchmarks/results/cpu_reactor_ablations.json

``main`` runs every stage (VAEs, FDM, policy, IGSL) into OUT/main. Each ablation changes one
switch and trains up to the policy stage (no IGSL rounds, so it compares with main's policy
stage), reusing main's VAE and FDM checkpoints where its data and their configs are the same.
Reported per run, on the validation clips only: VAE reconstruction error (mm), FDM top-1 accuracy
of the true next state among the batch, and the policy's action error (rad). ``--part`` runs only
the main pipeline or only the ablations (two processes use two cores).
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import torch

from reaction.io.files import atomic_write_text
from tasks.reaction.data import ReactorDataConfig
from tasks.reaction.training import FdmConfig, IgslConfig, PolicyConfig, ReactorTrainingConfig, VaeConfig, train_reactor

ABLATIONS: dict[str, dict] = {
    "no_fdm": {"policy": {"fd_weight": 0.0}},
    "l2": {"fdm": {"loss": "l2"}, "policy": {"loss": "l2"}},
    "pose_noise_0.01": {"data": {"pose_noise_m": 0.01}},
    "pose_noise_0.05": {"data": {"pose_noise_m": 0.05}},
    "data_20pct": {"data": {"training_fraction": 0.2}},
    # The forecasting runs' own reference: the main FDM term (one step ahead) at their policy steps.
    "forecast_1": {"policy": {"fdm_horizons": (1,)}},
    "forecast_k": {"policy": {"fdm_horizons": "K"}},
    "forecast_1_and_k": {"policy": {"fdm_horizons": "1K"}},
}


@dataclass
class ReactorAblationsArgs:
    demos: Path
    out: Path = Path("runs/reactor")
    validation_clips: tuple[str, ...] = ()
    part: Literal["all", "main", "ablations"] = "all"
    vae_steps: int = 2000
    fdm_steps: int = 3000
    policy_steps: int = 2000
    igsl_rounds: int = 2
    specialist_steps: int = 150
    distill_steps: int = 300
    forecast_steps: int = 50
    """K of the forecasting ablations (the paper's 50); items shorter than K + 1 steps cannot take part"""
    forecast_policy_steps: int | None = None
    """policy steps of the forecasting ablations (each chains the policy K times; default: --policy-steps)"""
    batch_size: int = 1024
    mirror: bool = False
    """every run also trains on the left-right mirrored training items (`train reactor --data.mirror`)"""
    threads: int = 1
    ablations: tuple[str, ...] = field(default_factory=lambda: tuple(ABLATIONS))
    json: Path | None = None


def _config(args: ReactorAblationsArgs, out: Path, igsl_rounds: int) -> ReactorTrainingConfig:
    return ReactorTrainingConfig(
        demos=args.demos, out=out, data=ReactorDataConfig(validation_clips=args.validation_clips, mirror=args.mirror),
        vae=VaeConfig(steps=args.vae_steps, batch_size=args.batch_size), fdm=FdmConfig(steps=args.fdm_steps, batch_size=args.batch_size),
        policy=PolicyConfig(steps=args.policy_steps, batch_size=args.batch_size),
        igsl=IgslConfig(rounds=igsl_rounds, specialist_steps=args.specialist_steps, distill_steps=args.distill_steps),
    )  # fmt: skip


def _ablated(config: ReactorTrainingConfig, changes: dict, k: int) -> ReactorTrainingConfig:
    for section, values in changes.items():
        values = {key: ((k,) if value == "K" else (1, k) if value == "1K" else value) for key, value in values.items()}
        config = dataclasses.replace(config, **{section: dataclasses.replace(getattr(config, section), **values)})
    return config


def _progress(run: str):
    """A progress bar per stage of one run (train_reactor's progress hook)."""
    from tqdm import tqdm

    def stage(label: str, total: int):
        bar = tqdm(total=total, desc=f"{run}: {label}", unit="step", leave=False)

        def advance(steps: int) -> None:
            bar.update(steps)
            if bar.n >= total:
                bar.close()

        return advance

    return stage


def _row(results: dict, seconds: float) -> dict:
    policy = results.get("igsl", results["policy"])
    return {"vae_position_error_mm": results["vae"]["state_position_error_mm"], "vae_action_error_rad": results["vae"]["action_error_rad"],
            "fdm_top1": results["fdm"]["top1_next_state"], "policy_action_error_rad": policy["action_error_rad"],
            "policy_stage_action_error_rad": results["policy"]["action_error_rad"], "wall_s": seconds}  # fmt: skip


def run(args: ReactorAblationsArgs) -> dict:
    torch.set_num_threads(args.threads)
    rows: dict[str, dict] = {}
    main = _config(args, args.out / "main", args.igsl_rounds)
    if args.part in ("all", "main"):
        start = time.perf_counter()
        rows["main"] = _row(train_reactor(main, resume=True, progress=_progress("main")), time.perf_counter() - start)
        print(json.dumps({"main": rows["main"]}))
    if args.part in ("all", "ablations"):
        base = _config(args, args.out / "main", 0)
        for name in args.ablations:
            config = dataclasses.replace(_ablated(base, ABLATIONS[name], args.forecast_steps), out=args.out / name)
            if name.startswith("forecast") and args.forecast_policy_steps is not None:
                config = dataclasses.replace(config, policy=dataclasses.replace(config.policy, steps=args.forecast_policy_steps))
            config.out.mkdir(parents=True, exist_ok=True)
            for stage in ("vae", "fdm"):  # reused when this ablation leaves them as they are (checked on load)
                if (main.out / f"{stage}.pt").is_file() and not (config.out / f"{stage}.pt").exists():
                    shutil.copy2(main.out / f"{stage}.pt", config.out / f"{stage}.pt")
            start = time.perf_counter()
            try:
                results = train_reactor(config, resume=True, progress=_progress(name))
            except ValueError as error:  # e.g. no item long enough for a K-step forecast
                rows[name] = {"error": str(error)}
                print(json.dumps({name: rows[name]}))
                continue
            rows[name] = _row(results, time.perf_counter() - start)
            print(json.dumps({name: rows[name]}))
    result = {"demos": str(args.demos), "validation_clips": list(args.validation_clips), "device": "cpu", "threads": args.threads, "runs": rows}
    if args.json is not None:
        existing = json.loads(args.json.read_text()) if args.json.is_file() else {"runs": {}}
        result["runs"] = {**existing.get("runs", {}), **rows}
        atomic_write_text(args.json, json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    import tyro

    run(tyro.cli(ReactorAblationsArgs))
