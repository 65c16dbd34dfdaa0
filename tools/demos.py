"""`physreaction demos info`: what a demonstration dataset holds, and whether it is whole."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from reaction.demos import DemoDataError, DemoDataset


@dataclass
class DemosInfoArgs:
    """Items, steps and hours per clip of a demonstration dataset; verifies every shard's checksum."""

    folder: Annotated[Path, tyro.conf.Positional]
    """the dataset folder (holding manifest.json)"""


def run_demos_info(args: DemosInfoArgs) -> int:
    dataset = DemoDataset(args.folder)
    fps = float(dataset.manifest["config"].get("fps", 30.0))
    per_clip: dict[str, dict] = {}
    for shard in dataset.shards:
        for item in shard["items"]:
            entry = per_clip.setdefault(item["clip"], {"items": 0, "steps": 0, "attempts": set()})
            entry["items"] += 1
            entry["steps"] += item["steps"]
            entry["attempts"].add(item["attempt"])
    summary = {
        "folder": str(args.folder),
        "tracker": dataset.manifest["tracker"],
        "shards": len(dataset.shards),
        "steps": dataset.steps,
        "hours": dataset.steps / fps / 3600.0,
        "clips": {clip: {"items": e["items"], "attempts_kept": len(e["attempts"]), "seconds": e["steps"] / fps} for clip, e in sorted(per_clip.items())},
        "clips_without_demos": sorted(set(dataset.manifest["clips"]) - set(per_clip)),
    }
    print(json.dumps(summary, indent=2))
    problems = dataset.verify()
    if problems:
        raise DemoDataError(f"{args.folder}: {len(problems)} damaged shards ({'; '.join(problems)}); rerun the generating command to rewrite them")
    return 0
