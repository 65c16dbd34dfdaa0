"""`physreaction train motion-encoder | eval reactor | report`: the reaction evaluation."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from reaction.io.files import atomic_write_text
from tools import checks

ASSETS = Path(__file__).resolve().parents[1] / "assets"
PACKAGED_ENCODER = ASSETS / "eval" / "motion_encoder.pt"


@dataclass
class _TrainOnClipsArgs:
    """What the evaluation's own models are fitted on: recorded clips (the training split)."""

    motions: tuple[Path, ...] = ()
    """canonical two-person clip files or folders"""
    builtin: bool = False
    """also the built-in interactions"""
    steps: int = 2000
    seed: int = 0

    def check(self) -> None:
        checks.at_least("--steps", self.steps, 1)
        if not self.motions and not self.builtin:
            raise ValueError("nothing to train on: give --motions or --builtin")


@dataclass
class TrainMotionEncoderArgs(_TrainOnClipsArgs):
    """Fit the motion feature encoder behind FVD and diversity on the training clips' recorded
    reactions (2-s windows, both role assignments), and write it frozen."""

    out: Path = PACKAGED_ENCODER


def run_train_motion_encoder(args: TrainMotionEncoderArgs) -> int:
    import numpy as np

    from reaction.metrics.features import encoder_version, reaction_windows, save_motion_encoder, train_motion_encoder
    from tasks.tracking.clips import load_clips

    clips = load_clips(args.motions, args.builtin)
    windows = np.concatenate([reaction_windows(c.body_pos_w, c.body_quat_w, actor) for c in clips for actor in (0, 1)])
    if len(windows) < 2:
        raise ValueError(f"{len(windows)} windows of 2 s in these clips: too few to fit an encoder")
    encoder, loss = train_motion_encoder(windows, args.steps, args.seed)
    save_motion_encoder(encoder, args.out, [c.name for c in clips])
    print(f"wrote {args.out}: encoder {encoder_version(encoder)}, {len(windows)} windows, reconstruction loss {loss:.4f}")
    return 0


@dataclass
class TrainKinematicBaselineArgs(_TrainOnClipsArgs):
    """Fit the kinematic baseline (a transformer from both humans' last second and the actor's
    next frame to the reactor's next pose, no physics) on the training clips' recorded reactions."""

    out: Path = ASSETS / "eval" / "kinematic_baseline.pt"
    pose_noise: float = 0.0
    """std of Gaussian noise on the training poses (m and rad): the noisy-data analysis (0.01, 0.05)"""


def run_train_kinematic_baseline(args: TrainKinematicBaselineArgs) -> int:
    from tasks.reaction.baselines import KinematicBaselineConfig, save_kinematic_baseline, train_kinematic_baseline
    from tasks.tracking.clips import load_clips

    clips = load_clips(args.motions, args.builtin)
    checks.at_least("--pose-noise", args.pose_noise, 0.0)
    config = KinematicBaselineConfig(steps=args.steps, seed=args.seed, pose_noise=args.pose_noise)
    model, loss = train_kinematic_baseline(clips, config)
    save_kinematic_baseline(model, config, args.out, [c.name for c in clips])
    print(f"wrote {args.out}: trained on {len(clips)} clips, final loss {loss:.4f} (standardised units)")
    return 0


@dataclass
class EvalReactorArgs:
    """Score a method's reactions to the clips' actors: FVD, diversity, GD, IV, ID, falls, MPJPE,
    jitter, speed (JSON). The method is the reactor checkpoint (--reactor, simulated online on the
    CPU), rollouts another method wrote (--rollouts), or the recorded clips themselves (--real)."""

    motions: tuple[Path, ...] = ()
    builtin: bool = False
    reactor: Path | None = None
    rollouts: Path | None = None
    """a folder of <clip>_reaction.npz rollouts (e.g. `physreaction react --out`)"""
    real: bool = False
    kinematic: Path | None = None
    """a kinematic baseline checkpoint (`physreaction train kinematic-baseline`): predicted, not simulated"""
    tracker: Path | None = None
    """with --kinematic: track its predictions (both humans) in simulation with this RL tracker
    checkpoint, the InsActor-style pipeline"""
    name: str | None = None
    """the method's name in the table (default: from the source)"""
    encoder: Path = PACKAGED_ENCODER
    json: Path = Path("outputs/eval_reactor.json")
    actor_index: int = 0
    seeds: int = 1
    """rollouts per clip, seed s starting with noise of std --initial-noise-rad on both humans'
    first-frame hinge angles (1: the recorded first frame, no noise); numbers are means over seeds, with their std"""
    initial_noise_rad: float = 0.01

    def check(self) -> None:
        if not self.motions and not self.builtin:
            raise ValueError("nothing to evaluate on: give --motions or --builtin")
        if sum((self.reactor is not None, self.rollouts is not None, self.real, self.kinematic is not None)) != 1:
            raise ValueError("give exactly one of --reactor, --kinematic, --rollouts and --real")
        checks.existing_file("--reactor", self.reactor)
        checks.existing_file("--kinematic", self.kinematic)
        checks.existing_file("--tracker", self.tracker)
        if self.tracker is not None and self.kinematic is None:
            raise ValueError("--tracker tracks the kinematic baseline's predictions: give --kinematic too")
        if not self.encoder.is_file():
            raise FileNotFoundError(f"--encoder {self.encoder}: no such file (`physreaction train motion-encoder` writes one)")
        checks.at_least("--seeds", self.seeds, 1)
        checks.at_least("--initial-noise-rad", self.initial_noise_rad, 0.0)
        if self.seeds > 1 and (self.real or self.rollouts is not None):
            raise ValueError("--seeds reruns a method from perturbed first frames: not for --real or --rollouts")


def run_eval_reactor(args: EvalReactorArgs) -> int:
    from reaction.metrics.features import load_motion_encoder
    from tasks.reaction.evaluation import combine_seeds, perturbed_start, score_rollouts
    from tasks.tracking.clips import load_clips

    clips = load_clips(args.motions, args.builtin)
    encoder, version = load_motion_encoder(args.encoder)
    name, training_noise, react, close = _reaction_method(args)
    results, frames, seconds = [], 0, 0.0
    try:
        for seed in range(args.seeds):
            inputs = clips if args.seeds == 1 else [perturbed_start(c, args.initial_noise_rad, 1000 * seed + i) for i, c in enumerate(clips)]
            rollouts, elapsed = react(inputs)
            frames, seconds = frames + sum(c.num_frames - 1 for c in clips), seconds + elapsed
            results.append(score_rollouts(name, rollouts, clips, encoder, version, args.actor_index))
    finally:
        close()
    result = combine_seeds(results)
    if seconds > 0:
        result["speed"] = {"fps": frames / seconds, "device": "cpu, one pair (MuJoCo C backend)" if args.reactor is not None else "cpu"}
        result["summary"]["fps"] = result["speed"]["fps"]
    result["clips_evaluated"] = [clip.name for clip in clips]
    result["training_pose_noise"] = training_noise
    if args.seeds > 1:
        result["rollout_noise_rad"] = args.initial_noise_rad
    atomic_write_text(args.json, json.dumps(result, indent=2) + "\n")
    print(json.dumps(result["summary"], indent=2))
    print(f"wrote {args.json} (encoder {version})")
    return 0


def _reaction_method(args: EvalReactorArgs):
    """(name, training pose noise or None, react(clips) -> (rollouts, seconds), close()) of the
    method the arguments name; seconds is 0 for what is not generated (recorded clips, rollouts)."""
    import time

    from reaction.motion.clip import InteractionClip

    if args.real:
        return args.name or "real", None, lambda clips: (clips, 0.0), lambda: None
    if args.rollouts is not None:

        def read(clips):
            paths = [args.rollouts / f"{clip.name}_reaction.npz" for clip in clips]
            missing = [str(p) for p in paths if not p.is_file()]
            if missing:
                raise FileNotFoundError(f"no rollouts for: {', '.join(missing)}")
            return [InteractionClip.load(p) for p in paths], 0.0

        return args.name or args.rollouts.name, None, read, lambda: None
    if args.kinematic is not None:
        from tasks.reaction.baselines import load_kinematic_baseline, predict_reaction

        model = load_kinematic_baseline(args.kinematic)

        def predict(clips):
            start = time.perf_counter()
            rollouts = [predict_reaction(model, clip, args.actor_index) for clip in clips]
            if args.tracker is not None:  # InsActor-style: the prediction becomes the tracker's reference
                from tasks.tracking.policy import track_clips

                rollouts = track_clips(args.tracker, rollouts, "cpu").recorded
            return rollouts, time.perf_counter() - start

        default = "kinematic baseline, tracked" if args.tracker is not None else "kinematic baseline"
        return args.name or default, model.config.pose_noise, predict, lambda: None
    from tasks.reaction.session import ReactorSession, react_clip
    from tasks.reaction.training import load_reactor_policy

    session = ReactorSession.from_checkpoint(args.reactor, actor_index=args.actor_index)
    training_noise = load_reactor_policy(args.reactor)[1]["config"]["data"]["pose_noise_m"]

    def simulate(clips):
        start = time.perf_counter()
        rollouts = [react_clip(session, clip).clip for clip in clips]
        return rollouts, time.perf_counter() - start

    return args.name or f"reactor ({args.reactor})", training_noise, simulate, session.close


@dataclass
class ReportArgs:
    """The paper's table (Markdown) and a bar chart per metric from `eval reactor` JSONs."""

    runs: Annotated[tuple[Path, ...], tyro.conf.Positional]
    out: Path = Path("outputs/report")
    noise_series: tuple[str, ...] = ()
    """LABEL=METHOD,METHOD,...: methods (table names) of one family trained on noisier and noisier
    poses; each series is a line of FVD over the training noise in OUT/noise.png"""

    def check(self) -> None:
        if not self.runs:
            raise ValueError("give at least one `eval reactor` JSON")
        for path in self.runs:
            checks.existing_file("run", path)
        for series in self.noise_series:
            label, _, methods = series.partition("=")
            if not label or not methods:
                raise ValueError(f"--noise-series {series!r}: expected LABEL=METHOD,METHOD,...")


def run_report(args: ReportArgs) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tasks.reaction.evaluation import REPORT_COLUMNS, report_table

    results = []
    for path in args.runs:
        try:
            result = json.loads(path.read_text())
        except json.JSONDecodeError as error:
            raise ValueError(f"{path}: not an `eval reactor` result (not JSON: {error})") from None
        if not isinstance(result, dict) or not all(key in result for key in ("summary", "method", "encoder")):
            raise ValueError(f"{path}: not an `eval reactor` result (it needs summary, method and encoder)")
        results.append(result)
    args.out.mkdir(parents=True, exist_ok=True)
    table = report_table(results)
    atomic_write_text(args.out / "table.md", table)
    columns = [(key, title) for key, title, _ in REPORT_COLUMNS if any(r["summary"].get(key) is not None for r in results)]
    per_row = min(3, len(columns))
    grid_rows = -(-len(columns) // per_row)
    width = max(3.0, 0.28 * len(results) + 1.0)  # room for every method's label
    figure, axes = plt.subplots(grid_rows, per_row, figsize=(width * per_row, 3.4 * grid_rows), squeeze=False)
    names = [r["method"] for r in results]
    colors = plt.get_cmap("tab20").colors
    for axis, (key, title) in zip(axes.flat, columns):
        axis.bar(range(len(results)), [r["summary"].get(key) or 0.0 for r in results], color=[colors[i % len(colors)] for i in range(len(results))])
        axis.set_title(title, fontsize=9)
        axis.set_xticks(range(len(results)), names, rotation=60, ha="right", fontsize=7)
    for axis in list(axes.flat)[len(columns):]:
        axis.set_visible(False)
    figure.tight_layout()
    figure.savefig(args.out / "metrics.png", dpi=120)
    plt.close(figure)
    print(table)
    print(f"wrote {args.out / 'table.md'} and {args.out / 'metrics.png'}")
    if args.noise_series:
        _plot_noise_series(results, args.noise_series, args.out / "noise.png")
        print(f"wrote {args.out / 'noise.png'}")
    return 0


def _plot_noise_series(results: list[dict], series: tuple[str, ...], path: Path) -> None:
    """FVD (mean and std over seeds) against the training pose noise, one line per family."""
    import matplotlib.pyplot as plt

    by_method = {r["method"]: r for r in results}
    figure, axis = plt.subplots(figsize=(4.2, 3.2))
    for index, entry in enumerate(series):
        label, _, methods = entry.partition("=")
        points = []
        for method in methods.split(","):
            if method not in by_method:
                raise ValueError(f"--noise-series {label}: no result named {method!r} (names: {', '.join(by_method)})")
            result = by_method[method]
            if result.get("training_pose_noise") is None:
                raise ValueError(f"--noise-series {label}: {method} has no training pose noise (a reactor or kinematic baseline run)")
            points.append((result["training_pose_noise"], result["summary"]["fvd"], result["summary"].get("fvd_std") or 0.0))
        noise, fvd, spread = zip(*sorted(points))
        axis.errorbar(noise, fvd, yerr=spread, marker="o", capsize=3, color=f"C{index}", label=label)
    axis.set_xlabel("pose noise on the training data (std)")
    axis.set_ylabel("FVD")
    axis.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
