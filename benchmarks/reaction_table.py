"""The paper's table on our data: every method, baseline and ablation scored by `eval reactor`,
then `report` (table, bars, FVD over training noise). One command for every row:

    python -m benchmarks.reaction_table --motions clips/salsa/60_10.npz clips/salsa/60_11.npz \\
        --reactors runs/reactor --out benchmarks/results/cpu_eval_reactor

Methods (a row is skipped, with a line saying so, where its checkpoint is missing):
- real: the recorded clips;
- ours: REACTORS/main/reactor.pt (all stages, IGSL included); ours_no_igsl: its policy stage;
- the ablations of `python -m benchmarks.reactor_ablations` (REACTORS/NAME/reactor.pt, trained up
  to the policy stage, so they compare with ours_no_igsl);
- ours_<NAME> for each --other-demos NAME=DIR: DIR/main/reactor.pt, the pipeline on other
  demonstrations (by default the RL tracker's, from first frames and with staggered starts);
- FDM forecasting 50 steps, which needs demos of 51 steps and more: --forecast-50's policy stage
  and its two forecasting ablations (`reactor_ablations --forecast-steps 50` on the staggered RL demos);
- kinematic (the transformer predictor) and insactor (its predictions tracked by --tracker), each
  also trained on noisy poses (--noisy-kinematic, `train kinematic-baseline --pose-noise`).
The evaluation runs on the built-in interactions too, every method from --seeds perturbed first
frames (the InsActor-style rows from --insactor-seeds); ``--jobs`` processes share the cores, one
Torch thread each, so fps is measured with that many evaluations running at once.
"""

from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

ABLATION_ROWS = ("no_fdm", "l2", "pose_noise_0.01", "pose_noise_0.05", "data_20pct", "forecast_k", "forecast_1_and_k")
NOISE_LEVELS = ("0.01", "0.05")


@dataclass
class ReactionTableArgs:
    motions: tuple[Path, ...] = (Path("outputs/salsa/60_10.npz"), Path("outputs/salsa/60_11.npz"))
    """held-out clips (the built-in interactions are added)"""
    reactors: Path = Path("runs/reactor")
    other_demos: tuple[str, ...] = ("rl_demos=runs/reactor_rl", "rl_staggered_demos=runs/reactor_rl_staggered")
    """NAME=DIR: reactors trained (reactor_ablations --part main) on other demonstrations"""
    forecast_50: Path = Path("runs/reactor_rl_staggered")
    """reactor_ablations OUT with --forecast-steps 50 on demos long enough for it (the staggered RL
    demos): rows for its policy stage and its two forecasting ablations"""
    kinematic: Path = Path("assets/eval/kinematic_baseline.pt")
    noisy_kinematic: Path = Path("runs/eval_models")
    """folder of kinematic_noise_<level>.pt"""
    tracker: Path = Path("assets/tracker/in_progress/tracker.pt")
    out: Path = Path("runs/eval_table")
    jobs: int = 2
    seeds: int = 10
    """rollout seeds per clip (`eval reactor --seeds`), each from a perturbed first frame"""
    insactor_seeds: int = 3
    """seeds of the InsActor-style rows, whose tracker runs on the Warp CPU device (about 20 fps)"""
    initial_noise_rad: float = 0.01


def rows(args: ReactionTableArgs) -> list[tuple[str, list[str], Path]]:
    """(name, `eval reactor` arguments, the checkpoint the row needs) of every row, in table order."""
    listed = [("real", ["--real"], Path(__file__))]
    listed.append(("ours", ["--reactor", str(args.reactors / "main" / "reactor.pt")], args.reactors / "main" / "reactor.pt"))
    listed.append(("ours_no_igsl", ["--reactor", str(args.reactors / "main" / "policy.pt")], args.reactors / "main" / "policy.pt"))
    for name in ABLATION_ROWS:
        path = args.reactors / name / "reactor.pt"
        listed.append((name, ["--reactor", str(path)], path))
    for entry in args.other_demos:
        name, _, folder = entry.partition("=")
        path = Path(folder) / "main" / "reactor.pt"
        listed.append((f"ours_{name}", ["--reactor", str(path)], path))
    for name, path in (("rl_staggered_no_igsl", args.forecast_50 / "main" / "policy.pt"),
                       ("rl_staggered_forecast_50", args.forecast_50 / "forecast_k" / "reactor.pt"),
                       ("rl_staggered_forecast_1_and_50", args.forecast_50 / "forecast_1_and_k" / "reactor.pt")):  # fmt: skip
        listed.append((name, ["--reactor", str(path)], path))
    kinematic = [("", args.kinematic)] + [(f"_noise_{level}", args.noisy_kinematic / f"kinematic_noise_{level}.pt") for level in NOISE_LEVELS]
    for suffix, path in kinematic:
        listed.append((f"kinematic{suffix}", ["--kinematic", str(path)], path))
    for suffix, path in kinematic:
        listed.append((f"insactor{suffix}", ["--kinematic", str(path), "--tracker", str(args.tracker)], path))
    return listed


def run(args: ReactionTableArgs) -> int:
    args.out.mkdir(parents=True, exist_ok=True)
    todo, skipped = [], []
    for name, extra, needed in rows(args):
        (todo if needed.is_file() else skipped).append((name, extra))
    for name, _ in skipped:
        print(f"skipping {name}: its checkpoint is missing", file=sys.stderr)

    def evaluate(row: tuple[str, list[str]]) -> tuple[str, int]:
        name, extra = row
        seeds = 1 if name == "real" else args.insactor_seeds if name.startswith("insactor") else args.seeds
        command = [sys.executable, "-m", "tools.cli", "eval", "reactor", "--motions", *map(str, args.motions), "--builtin",
                   *extra, "--name", name, "--json", str(args.out / f"{name}.json"), "--seeds", str(seeds),
                   "--initial-noise-rad", str(args.initial_noise_rad)]  # fmt: skip
        # Parallel evaluations each get one Torch thread: oversubscribed cores would distort fps.
        env = {**os.environ, "OMP_NUM_THREADS": "1"} if args.jobs > 1 else None
        with open(args.out / f"{name}.log", "w") as log:
            code = subprocess.run(command, stdout=log, stderr=subprocess.STDOUT, env=env).returncode
        print(f"{name}: {'done' if code == 0 else f'failed (see {args.out / name}.log)'}", flush=True)
        return name, code

    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        results = list(pool.map(evaluate, todo))
    done = [name for name, code in results if code == 0]
    series = []
    if {"ours_no_igsl", "pose_noise_0.01", "pose_noise_0.05"} <= set(done):
        series.append("ours (policy stage)=ours_no_igsl,pose_noise_0.01,pose_noise_0.05")
    insactor = ["insactor"] + [f"insactor_noise_{level}" for level in NOISE_LEVELS]
    if set(insactor) <= set(done):
        series.append("InsActor-style=" + ",".join(insactor))
    report = [sys.executable, "-m", "tools.cli", "report", *(str(args.out / f"{name}.json") for name in done), "--out", str(args.out / "report")]
    if series:
        report += ["--noise-series", *series]
    subprocess.run(report, check=True)
    return 0 if len(done) == len(todo) else 1


if __name__ == "__main__":
    import tyro

    sys.exit(run(tyro.cli(ReactionTableArgs)))
