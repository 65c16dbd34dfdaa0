"""The table of motion formats `data convert` reads: each loader module registers its format.

A format turns its inputs (files, or data-set roots) into conversion jobs; a job loads one clip
and may report retargeting quality. Adding a format is a new module that calls ``register``, and
an import in ``reaction.motion.loaders``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from reaction.motion.clip import InteractionClip
from reaction.motion.retarget import RetargetConfig


@dataclass(frozen=True)
class LoadOptions:
    """What a conversion run asks of every loader (each uses what applies to it)."""

    retarget: RetargetConfig = field(default_factory=RetargetConfig)
    skeleton: str | None = None  # BVH skeleton family; None: detected from joint names
    single: bool = False  # BVH: one person per file, no pairing
    split: str = "all"  # data-set split (InterHuman)


@dataclass(frozen=True)
class ConversionJob:
    name: str
    load: Callable[[], tuple[InteractionClip, dict | None]]  # the clip and its quality numbers (or None)


@dataclass(frozen=True)
class MotionFormat:
    name: str
    description: str
    endings: tuple[str, ...]
    """file endings the format reads from the inputs; empty: the inputs are data-set roots"""
    jobs: Callable[[list[Path], LoadOptions], list[ConversionJob]]
    """(input files of these endings, or the roots) -> the jobs"""


FORMATS: dict[str, MotionFormat] = {}


def register(motion_format: MotionFormat) -> MotionFormat:
    if motion_format.name in FORMATS:
        raise ValueError(f"motion format {motion_format.name!r} is registered twice")
    FORMATS[motion_format.name] = motion_format
    return motion_format


def per_file(load: Callable[[Path, LoadOptions], InteractionClip]) -> Callable[[list[Path], LoadOptions], list[ConversionJob]]:
    """Jobs for a format that reads one clip per file, without quality numbers."""

    def jobs(paths: list[Path], options: LoadOptions) -> list[ConversionJob]:
        return [ConversionJob(path.name.split(".")[0], lambda path=path: (load(path, options), None)) for path in paths]

    return jobs
