"""`physreaction plot training`: a training run's curve as a picture and a JSON summary.

Several runs (e.g. the variants of a config sweep) go into one figure, one line each, so that
their curves compare iteration by iteration. Reads the ``scalars.jsonl`` that every training run
writes (one {"tag", "value", "step"} object per line, see envs.rsl_rl_env.ScalarLogWriter), so it
works without TensorBoard and on a run that is still going.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from envs.rsl_rl_env import THROUGHPUT_TAG, WARMUP_ITERATIONS, read_scalars, steady_steps_per_s
from reaction.io.files import atomic_path, atomic_write_text

REWARD_TAG = "Train/mean_reward"
EPISODE_LENGTH_TAG = "Train/mean_episode_length"
TERMINATION_TAG = "Termination/far_from_reference"
LEARNING_RATE_TAG = "Loss/learning_rate"
VALUE_LOSS_TAG = "Loss/value"
ACTION_STD_TAG = "Policy/mean_std"
KL_TAG = "Loss/kl"
REWARD_TERM_PREFIX = "Reward/"


@dataclass
class PlotTrainingArgs:
    """Plot reward, episode length, early terminations, env steps/s, learning rate, the updates'
    KL, value loss, action std and each reward term over iterations; summarise them as JSON."""

    runs: Annotated[tuple[Path, ...], tyro.conf.Positional]
    """training log directories, or their scalars.jsonl files; several: one line each"""
    out: Path = Path("training_curve.png")
    json: Path | None = None
    """also write the summary here (several runs: an object keyed by run name)"""


def summarize_curve(series: dict[str, list[tuple[int, float]]]) -> dict:
    """Reward and episode length at the start, a quarter, half and the end of the run; the
    steady-state throughput (median env steps/s after the warm-up iterations)."""
    if REWARD_TAG not in series:
        raise ValueError(f"no {REWARD_TAG!r} in the scalars: no episode has ended yet")

    def checkpoints(tag: str) -> list[dict]:
        points = series.get(tag, [])
        if not points:
            return []
        picks = sorted({0, len(points) // 4, len(points) // 2, len(points) - 1})
        return [{"iteration": points[i][0], "value": points[i][1]} for i in picks]

    iterations = [step for step, _ in series[REWARD_TAG]]
    return {
        "first_iteration": iterations[0],
        "last_iteration": iterations[-1],
        "mean_reward": checkpoints(REWARD_TAG),
        "max_mean_reward": max(value for _, value in series[REWARD_TAG]),
        "mean_episode_length_steps": checkpoints(EPISODE_LENGTH_TAG),
        "env_steps_per_s_median": steady_steps_per_s(series),
        "env_steps_per_s_note": f"median of Perf/total_fps over iterations after the first {WARMUP_ITERATIONS} (rsl-rl: collection + update)",
    }


def run_name(path: Path) -> str:
    """A run's label: its log directory's name."""
    return (path.parent if path.name == "scalars.jsonl" else path).name


def plot_curves(runs: dict[str, dict[str, list[tuple[int, float]]]], out: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [
        (REWARD_TAG, "mean episode reward", "linear"),
        (EPISODE_LENGTH_TAG, "mean episode length (steps)", "linear"),
        (TERMINATION_TAG, "early terminations per humanoid step", "linear"),
        (THROUGHPUT_TAG, "env steps / s", "linear"),
        (LEARNING_RATE_TAG, "learning rate (adaptive KL schedule)", "log"),
        (KL_TAG, "KL per update (summed over the actions)", "log"),
        (VALUE_LOSS_TAG, "value loss", "log"),
        (ACTION_STD_TAG, "action std (action units)", "linear"),
        (REWARD_TERM_PREFIX, "reward terms (weighted, mean per step)", "linear"),
    ]
    columns = 3
    figure, grid = plt.subplots(3, columns, figsize=(4.6 * columns, 10.8))
    axes = grid.flatten()
    styles = ("-", "--", ":", "-.")
    for axis, (tag, label, scale) in zip(axes, panels):
        for index, (name, series) in enumerate(runs.items()):
            tags = sorted(t for t in series if t.startswith(tag)) if tag == REWARD_TERM_PREFIX else [tag]
            for term in tags:
                points = series.get(term, [])
                if not points:
                    continue
                term_label = term[len(REWARD_TERM_PREFIX) :] if tag == REWARD_TERM_PREFIX else name
                if tag == REWARD_TERM_PREFIX and len(runs) > 1:
                    term_label = f"{name}: {term_label}"
                axis.plot([p[0] for p in points], [p[1] for p in points], styles[index % len(styles)] if tag == REWARD_TERM_PREFIX else "-", linewidth=1.2, label=term_label)
        axis.set_xlabel("PPO iteration")
        axis.set_title(label)
        values = [v for series in runs.values() for _, v in series.get(tag, [])]
        if scale == "log" and values and min(values) > 0:
            axis.set_yscale("log")
        axis.grid(alpha=0.3)
    if axes[-1].get_legend_handles_labels()[0]:
        axes[-1].legend(fontsize=6)
    if len(runs) > 1:
        axes[0].legend(fontsize=8)
    figure.suptitle(title)
    figure.tight_layout()
    with atomic_path(out) as tmp:
        figure.savefig(tmp, dpi=110, format=out.suffix.lstrip(".") or "png")
    plt.close(figure)
    return out


def run_plot_training(args: PlotTrainingArgs) -> dict:
    """One run: its summary. Several: {run name: summary}."""
    if not args.runs:
        raise ValueError("give at least one training run")
    names = [run_name(path) for path in args.runs]
    if len(set(names)) != len(names):
        raise ValueError(f"runs must have distinct directory names to be told apart, got {names}")
    runs = {name: read_scalars(path) for name, path in zip(names, args.runs)}
    summaries = {name: summarize_curve(series) for name, series in runs.items()}
    summary = summaries[names[0]] if len(names) == 1 else summaries
    plot_curves(runs, args.out, f"tracker training: {', '.join(names)}")  # run names: no local paths in shared pictures
    print(json.dumps(summary, indent=2))
    if args.json is not None:
        atomic_write_text(args.json, json.dumps(summary, indent=2) + "\n")
    print(f"wrote {args.out}")
    return summary
