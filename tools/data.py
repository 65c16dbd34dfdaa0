"""`physreaction data convert | info | builtin`: motion sources into canonical clips."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import tyro

from reaction.io.files import atomic_write_text, is_temp_file, remove_stale_temp_files
from reaction.motion.clip import InteractionClip
from reaction.motion.errors import MotionDataError
from reaction.motion.loaders import FORMATS, LoadOptions
from reaction.motion.retarget import RetargetConfig
from tools import checks

Format = Literal[tuple(FORMATS)]  # the registered formats (reaction.motion.loaders.registry)


@dataclass
class ConvertArgs:
    """Convert motion files into canonical clips, one output file per clip.

    INPUTS are files or folders of them (data-set roots for interhuman). Formats:
    amass: AMASS SMPL(-H/-X) parameter .npz files, one person each.
    bvh: BVH files (.bvh, .bvh.xz, .bvh.gz); files differing only in the subject prefix (60_01 / 61_01) form a pair.
    chi3d: Chi3D SMPL-X parameter .json files, two persons.
    chi3d-joints: Chi3D 3D joint .json files, two persons (retargeted by IK).
    interhuman: InterHuman data set roots (processed joint arrays, retargeted by IK; --split).
    interhuman-raw: InterHuman raw SMPL .pkl files (read without running code).
    """

    inputs: Annotated[tuple[Path, ...], tyro.conf.Positional]
    """motion files or folders of them (data-set roots for interhuman)"""
    format: Format = "bvh"
    out: Path = Path("clips")
    """output folder: one clip file per clip, and conversion_report.json (merged with an earlier one)"""
    split: str = "all"
    """InterHuman split: train, val, test or all"""
    single: bool = False
    """BVH: one person per file, no pairing"""
    skeleton: str | None = None
    """BVH skeleton family (daz, cmu, smpl, humanoid); detected from joint names by default"""
    device: str = "cpu"
    """device for the retargeting IK"""
    retarget: RetargetConfig = field(default_factory=RetargetConfig)

    def check(self) -> None:
        checks.usable_device("--device", self.device)
        if self.format not in ("interhuman",):
            for path in self.inputs:
                if not path.exists():
                    raise FileNotFoundError(f"{path}: no such file or folder")


@dataclass
class InfoArgs:
    """Describe canonical clip files."""

    files: Annotated[tuple[Path, ...], tyro.conf.Positional]


@dataclass
class BuiltinArgs:
    """Write the built-in procedural interactions as clip files."""

    out: Path = Path("clips/builtin")
    """output folder"""


def run_convert(args: ConvertArgs) -> int:
    from dataclasses import replace

    from tqdm import tqdm

    retarget = replace(args.retarget, device=args.device)
    remove_stale_temp_files(args.out)  # left by a killed earlier run
    motion_format = FORMATS[args.format]
    options = LoadOptions(retarget=retarget, skeleton=args.skeleton, single=args.single, split=args.split)
    if motion_format.endings:
        inputs = [p for p in _expand(args.inputs) if p.name.endswith(motion_format.endings) and not is_temp_file(p)]
    else:
        inputs = list(args.inputs)
    jobs = [(job.name, job.load) for job in motion_format.jobs(inputs, options)]
    if not jobs:
        raise MotionDataError(", ".join(map(str, args.inputs)), f"no {args.format} inputs found")
    report = []
    failures = 0
    for name, job in tqdm(jobs, desc=f"converting {args.format}", unit="clip"):
        try:
            clip, quality = job()
        except MotionDataError as error:
            failures += 1
            report.append({"name": name, "error": str(error)})
            tqdm.write(f"skipped: {error}")
            continue
        out = clip.save(args.out / f"{clip.name}.npz")
        entry = {"name": clip.name, "file": str(out), "frames": clip.num_frames, "persons": clip.num_persons, "joint_motion": clip.joint_motion()}
        for warning in clip.joint_motion_warnings():
            tqdm.write(f"warning: {clip.name}: {warning}")
        if quality is not None:
            entry.update(quality)
            tqdm.write(f"{clip.name}: mean {entry['mean_error_mm']:.1f} mm, max {entry['max_error_mm']:.1f} mm")
        report.append(entry)
    converted = [r for r in report if "error" not in r]
    if converted or args.out.is_dir():
        _merge_report(args.out / "conversion_report.json", args.format, report)
    print(f"converted {len(converted)} clips into {args.out} ({failures} failed); report: {args.out / 'conversion_report.json'}")
    if failures and not converted:
        first = report[0]["error"]
        raise MotionDataError(", ".join(map(str, args.inputs)), first if failures == 1 else f"none of the {failures} inputs converted; the first: {first}")
    return 0


def _merge_report(path: Path, format: str, entries: list[dict]) -> None:
    """conversion_report.json: this run's entries replace earlier ones of the same clip, others stay."""
    previous = json.loads(path.read_text()) if path.is_file() else {}
    clips = {entry["name"]: entry for entry in previous.get("clips", [])}
    clips.update({entry["name"]: {**entry, "format": format} for entry in entries})
    merged = sorted(clips.values(), key=lambda entry: entry["name"])
    converted = [entry for entry in merged if "error" not in entry]
    summary = {"converted": len(converted), "failed": len(merged) - len(converted), "clips": merged}
    errors = [entry["mean_error_mm"] for entry in converted if "mean_error_mm" in entry]
    if errors:
        summary["mean_error_mm"] = sum(errors) / len(errors)
        summary["worst_error_mm"] = max(entry["max_error_mm"] for entry in converted if "max_error_mm" in entry)
    atomic_write_text(path, json.dumps(summary, indent=2) + "\n")


def _expand(inputs) -> list[Path]:
    """Files named directly, plus the files inside named folders (not recursive)."""
    files = []
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            files.extend(sorted(p for p in path.iterdir() if p.is_file()))
        elif path.exists():
            files.append(path)
        else:
            raise MotionDataError(path, "no such file or folder")
    return files


def run_info(args: InfoArgs) -> int:
    if not args.files:
        raise MotionDataError("<none>", "give at least one clip file")
    for path in args.files:
        clip = InteractionClip.load(path)
        print(json.dumps({"file": str(path), **clip.describe()}, indent=2))
        for warning in clip.joint_motion_warnings():
            print(f"warning: {clip.name}: {warning}", file=sys.stderr)
    return 0


def run_builtin(args: BuiltinArgs) -> int:
    from reaction.motion.procedural import builtin_clips

    for clip in builtin_clips():
        print(f"wrote {clip.save(args.out / f'{clip.name}.npz')} ({clip.num_frames} frames)")
    return 0
