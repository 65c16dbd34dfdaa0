"""The `physreaction` command: one entry point, subcommands as typed dataclasses (tyro).

Each subcommand is a pair (arguments dataclass, runner); the runner lives in its own module and
is imported only when that subcommand runs, so `physreaction --help` stays instant.
"""

from __future__ import annotations

import importlib
import os
import sys
from dataclasses import dataclass


@dataclass(frozen=True)
class Command:
    words: tuple[str, ...]
    module: str
    args_class: str
    runner: str
    summary: str


COMMANDS: tuple[Command, ...] = (
    Command(("demo",), "tools.demo", "DemoArgs", "run_demo", "main job: a built-in interaction pair, simulated, exported and pictured"),
    Command(("bench", "sim"), "tools.bench", "BenchSimArgs", "run_bench_sim", "throughput of the paired simulation vs the bare solver (JSON)"),
    Command(("bench", "motion"), "tools.bench_motion", "BenchMotionArgs", "run_bench_motion", "motion library queries per second (JSON)"),
    Command(("data", "convert"), "tools.data", "ConvertArgs", "run_convert", "convert InterHuman/Chi3D/AMASS/BVH into canonical paired clips"),
    Command(("data", "info"), "tools.data", "InfoArgs", "run_info", "describe a canonical clip file"),
    Command(("data", "builtin"), "tools.data", "BuiltinArgs", "run_builtin", "write the built-in procedural interactions as clips"),
    Command(("train", "tracker"), "tools.tracker", "TrainTrackerArgs", "run_train_tracker", "train the motion tracker with rsl-rl PPO (torchrun for several GPUs)"),
    Command(("train", "reactor"), "tools.reactor", "TrainReactorArgs", "run_train_reactor", "learn the reactor from demonstrations: VAEs, contrastive FDM, FDM-guided policy, IGSL"),
    Command(("react",), "tools.react", "ReactArgs", "run_react", "the reactor reacting in physics to each clip's actor, online: rollouts, USD, pictures, metrics"),
    Command(("track",), "tools.track", "TrackArgs", "run_track", "track clips without training (sampling-based) and write the rollouts and PD targets"),
    Command(("demos", "generate"), "tools.demos", "DemosGenerateArgs", "run_demos_generate", "track every clip several times, keep what stays on the reference: a sharded, resumable dataset"),
    Command(("demos", "merge"), "tools.demos", "DemosMergeArgs", "run_demos_merge", "join the rank datasets of a demo job split over several processes into one"),
    Command(("demos", "info"), "tools.demos", "DemosInfoArgs", "run_demos_info", "items, hours and kept attempts per clip of a demonstration dataset; verifies its shards"),
    Command(("eval", "tracker"), "tools.tracker", "EvalTrackerArgs", "run_eval_tracker", "track every clip to its end; success, G-MPJPE, MPJPE, acc/vel errors (JSON)"),
    Command(("eval", "reactor"), "tools.evaluate", "EvalReactorArgs", "run_eval_reactor", "score a method's reactions: FVD, diversity, GD, IV, ID, falls, MPJPE, jitter, speed (JSON)"),
    Command(("train", "motion-encoder"), "tools.evaluate", "TrainMotionEncoderArgs", "run_train_motion_encoder", "fit the frozen motion feature encoder behind FVD and diversity"),
    Command(("train", "kinematic-baseline"), "tools.evaluate", "TrainKinematicBaselineArgs", "run_train_kinematic_baseline", "fit the kinematic reaction predictor (transformer, no physics) the evaluation compares against"),
    Command(("report",), "tools.evaluate", "ReportArgs", "run_report", "the paper's table (Markdown) and bar charts from eval reactor JSONs"),
    Command(("plot", "training"), "tools.curve", "PlotTrainingArgs", "run_plot_training", "a training run's reward, episode length and steps/s: PNG + JSON summary"),
    Command(("export", "reactor"), "tools.export", "ExportReactorArgs", "run_export_reactor", "the reactor policy as ONNX (s_sim -> PD targets), checked against Torch"),
    Command(("export", "tracker"), "tools.export", "ExportTrackerArgs", "run_export_tracker", "the tracker's actor as ONNX (observations -> actions), checked against Torch"),
    Command(("export", "usd"), "tools.scene", "ExportUsdArgs", "run_export_usd", "write a clip or rollout as a USD scene"),
    Command(("render",), "tools.scene", "RenderArgs", "run_render", "render a clip or rollout to PNG / GIF / MP4"),
)


def _usage() -> str:
    lines = ["usage: physreaction COMMAND [--help] [--debug] [ARGS]", "", "--debug: show the traceback of an error", "", "commands:"]
    width = max(len(" ".join(c.words)) for c in COMMANDS)
    for command in COMMANDS:
        lines.append(f"  {' '.join(command.words):<{width}}  {command.summary}")
    return "\n".join(lines)


# What a command raises for bad input or an unusable machine: one line on stderr, no traceback
# (give --debug for it). Anything else is a bug and keeps its traceback.
def _user_errors() -> tuple[type[BaseException], ...]:
    from reaction.demos import DemoDataError
    from reaction.motion.errors import MotionDataError
    from reaction.sim import SimulationInputError

    return (DemoDataError, MotionDataError, SimulationInputError, ValueError, FileNotFoundError, FileExistsError, IsADirectoryError, NotADirectoryError, PermissionError, RuntimeError)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    if not argv or argv[0] in ("-h", "--help", "help"):
        try:
            print(_usage(), flush=True)
        except BrokenPipeError:  # `physreaction --help | head`: the reader left early, which is fine
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    for command in sorted(COMMANDS, key=lambda c: -len(c.words)):
        n = len(command.words)
        if tuple(argv[:n]) == command.words:
            import tyro

            module = importlib.import_module(command.module)
            args_class = getattr(module, command.args_class)
            name = f"physreaction {' '.join(command.words)}"
            args = tyro.cli(args_class, args=argv[n:], prog=name, description=command.summary)
            try:
                check = getattr(args, "check", None)
                if check is not None:
                    check()  # arguments are checked before any work starts and any output exists
                result = getattr(module, command.runner)(args)
            except _user_errors() as error:
                if debug:
                    raise
                message = " ".join(str(error).split()) or type(error).__name__
                print(f"{name}: error: {message}", file=sys.stderr)
                return 1
            except KeyboardInterrupt:
                print(f"{name}: interrupted", file=sys.stderr)
                return 130
            return result if isinstance(result, int) else 0
    print(f"physreaction: unknown command {' '.join(argv[:2])!r}\n", file=sys.stderr)
    print(_usage(), file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
