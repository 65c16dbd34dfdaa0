"""`physreaction export reactor | tracker`: a policy as ONNX, for runtimes without Torch."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from tools import checks


@dataclass
class ExportReactorArgs:
    """Write the reactor policy as ONNX: input s_sim (batch, 432) = actor now, reactor now, actor
    next (reaction.learning.states), output pd_targets (batch, 69) rad, the policy's mean action."""

    checkpoint: Path = Path("assets/reactor/reactor.pt")
    out: Path = Path("reactor.onnx")

    def check(self) -> None:
        checks.existing_file("--checkpoint", self.checkpoint)


@dataclass
class ExportTrackerArgs:
    """Write the tracker's actor as ONNX: input obs (batch, features) in the tracking task's
    observation layout, output actions (batch, 69): the residual the task scales and adds to the
    reference joint angles (tasks/tracking/config.py)."""

    checkpoint: Path = Path("assets/tracker/in_progress/tracker.pt")
    out: Path = Path("tracker.onnx")

    def check(self) -> None:
        checks.existing_file("--checkpoint", self.checkpoint)


def run_export_reactor(args: ExportReactorArgs) -> int:
    from reaction.io.onnx_export import export_onnx
    from reaction.learning.states import SIM_INPUT_FEATURES
    from tasks.reaction.training import load_reactor_policy

    policy, _ = load_reactor_policy(args.checkpoint)
    path, difference = export_onnx(policy, SIM_INPUT_FEATURES, args.out, "s_sim", "pd_targets")
    print(f"wrote {path} (ONNX Runtime vs Torch: max difference {difference:.1e})")
    return 0


def run_export_tracker(args: ExportTrackerArgs) -> int:
    from reaction.io.onnx_export import export_onnx
    from tasks.tracking.policy import tracker_export_module

    module, features = tracker_export_module(args.checkpoint)
    path, difference = export_onnx(module, features, args.out, "obs", "actions")
    print(f"wrote {path} (ONNX Runtime vs Torch: max difference {difference:.1e})")
    return 0
