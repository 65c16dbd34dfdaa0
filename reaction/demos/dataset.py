"""The demonstration dataset: state-action trajectories of both partners, in shards.

Layout of a dataset folder:
    manifest.json             format, the generating config, the tracker's identity, the clip list,
                              and per shard: its items, step count and checksum
    shard_00000/ ...          one folder per shard, one uncompressed .npy per array

An item is one kept stretch of one tracking attempt: per control step t (leading axis T) and
person (axis H = 2), the simulated state before the step, the PD targets applied at it, the contact
forces on each body during it (from the partner and from the ground, the step's last physics
substep), and the reference frame it tracked. Shards hold whole items, in the order they were
added, and close once they hold ``shard_steps`` steps. Why .npy folders: a reader memory-maps them (no decompression, no
loading of what a batch does not touch), and a shard is written in a temporary folder that is
renamed into place, so a killed job never leaves half a shard under a shard's name.

Resuming: a writer opened on an existing folder checks that the config and tracker are the same,
drops temporary folders and shards whose checksum fails (their items are pending again), and
reports which items are done; items added again in the same order give the same shards.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from reaction.humanoid import skeleton as sk
from reaction.io.files import atomic_write_text

FORMAT = "physreaction-demos-2"
READABLE_FORMATS = ("physreaction-demos-1", FORMAT)
"""formats a reader opens; version 1 has no contact forces (``DemoDataset.has_contact_forces``)"""
MANIFEST = "manifest.json"
# Per-step arrays of an item: name -> shape after (T, H), and dtype.
STATE_ARRAYS: dict[str, tuple[tuple[int, ...], str]] = {
    "root_pos_w": ((3,), "float32"),  # m
    "root_quat_w": ((4,), "float32"),  # x, y, z, w
    "root_lin_vel_w": ((3,), "float32"),  # m/s of the pelvis origin
    "root_ang_vel_w": ((3,), "float32"),  # rad/s
    "joint_angles": ((sk.NUM_DOFS,), "float32"),  # rad
    "joint_velocities": ((sk.NUM_DOFS,), "float32"),  # rad/s
}
CONTACT_ARRAYS: dict[str, tuple[tuple[int, ...], str]] = {
    "partner_force_w": ((sk.NUM_BODIES, 3), "float16"),  # N on each body from the partner, during step t
    "ground_force_w": ((sk.NUM_BODIES, 3), "float16"),  # N on each body from the ground, during step t
}
STEP_ARRAYS: dict[str, tuple[tuple[int, ...], str]] = {
    **STATE_ARRAYS,
    "pd_targets": ((sk.NUM_DOFS,), "float32"),  # rad, the action applied at step t
    **CONTACT_ARRAYS,
}
REFERENCE_FRAME = "reference_frame"  # (T,) int32: the clip frame of the state at step t
FORCE_LIMIT_N = 65000.0
"""contact forces are stored in float16 (relative precision 1e-3; float32 would make a stored step
a quarter larger) and saturate at this magnitude per component, under float16's largest value"""


class DemoDataError(ValueError):
    """A demonstration dataset that cannot be used as asked (foreign, mixed or damaged)."""


@dataclass
class DemoItem:
    clip: str
    attempt: int
    start_frame: int
    arrays: dict[str, np.ndarray]  # STEP_ARRAYS names -> (T, H, ...); REFERENCE_FRAME -> (T,)
    quality: dict = field(default_factory=dict)  # e.g. mean tracking error (m), success

    @property
    def steps(self) -> int:
        return int(self.arrays[REFERENCE_FRAME].shape[0])

    def check(self) -> None:
        steps = self.steps
        for name, (tail, _) in STEP_ARRAYS.items():
            if name not in self.arrays:
                raise DemoDataError(f"item {self.key}: missing array {name!r}")
            if self.arrays[name].shape != (steps, 2, *tail):
                raise DemoDataError(f"item {self.key}: {name!r} has shape {self.arrays[name].shape}, expected {(steps, 2, *tail)}")
            if not np.isfinite(self.arrays[name]).all():
                raise DemoDataError(f"item {self.key}: {name!r} holds NaN or infinite values")

    @property
    def key(self) -> str:
        return item_key(self.clip, self.attempt, self.start_frame)


def item_key(clip: str, attempt: int, start_frame: int) -> str:
    return f"{clip}#{attempt}@{start_frame}"


def _shard_name(index: int) -> str:
    return f"shard_{index:05d}"


def _folder_checksum(folder: Path) -> str:
    digest = hashlib.sha256()
    for path in sorted(folder.iterdir()):
        digest.update(path.name.encode())
        with open(path, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


def _manifest_text(manifest: dict, shard_texts: dict[str, str] | None = None) -> str:
    """The manifest as JSON, its entries one per line and each shard compact on a line of its own.
    ``shard_texts`` caches each shard's line by name: a job rewrites its manifest after every
    shard, and at InterHuman scale (463 shards, 26 MB of items) encoding it whole every time took
    343 s of the writer thread over the job on this project's CPU (quadratic in the shards, and
    holding the GIL the job's main thread needs), its new shard's line alone about a millisecond."""
    shard_texts = {} if shard_texts is None else shard_texts
    lines = []
    for shard in manifest["shards"]:
        if shard["name"] not in shard_texts:
            shard_texts[shard["name"]] = json.dumps(shard, separators=(",", ":"))
        lines.append(shard_texts[shard["name"]])
    header = json.dumps({key: value for key, value in manifest.items() if key != "shards"}, indent=1)
    return header[: -len("\n}")] + ',\n "shards": [\n' + ",\n".join(lines) + "\n ]\n}\n"


class DemoWriter:
    """Adds items to a dataset folder shard by shard; reopening the folder resumes it."""

    def __init__(self, out: str | os.PathLike, config: dict, tracker: str, clips: list[str], shard_steps: int = 4096):
        if shard_steps < 1:
            raise ValueError(f"shard_steps must be at least 1, got {shard_steps}")
        self.out = Path(out)
        self.shard_steps = shard_steps
        self.manifest = {"format": FORMAT, "config": json.loads(json.dumps(config)), "tracker": tracker, "clips": list(clips), "shard_steps": shard_steps, "shards": []}
        self._buffer: list[DemoItem] = []
        self._buffered_attempts: list[str] = []
        self._buffered_attempt_steps: dict[str, int] = {}
        self._shard_texts: dict[str, str] = {}  # each written shard's manifest line (_manifest_text)
        self.dropped: list[str] = []
        for stale in self.out.glob(".shard_*"):  # a shard being written when the job died
            shutil.rmtree(stale, ignore_errors=True)
        path = self.out / MANIFEST
        if path.is_file():
            self._resume(json.loads(path.read_text()))

    def _resume(self, existing: dict) -> None:
        if existing.get("format") != FORMAT:
            raise DemoDataError(f"{self.out}: holds a dataset of format {existing.get('format')!r}, this version writes {FORMAT!r}; give a new output folder")
        for key in ("config", "tracker", "clips", "shard_steps"):
            if existing.get(key) != self.manifest[key]:
                raise DemoDataError(f"{self.out}: holds a dataset of another {key}; give a new output folder")
        kept = []
        for shard in existing["shards"]:
            folder = self.out / shard["name"]
            if folder.is_dir() and _folder_checksum(folder) == shard["sha256"]:
                kept.append(shard)
            else:
                self.dropped.append(shard["name"])
                shutil.rmtree(folder, ignore_errors=True)
        self.manifest["shards"] = kept
        for key, value in existing.items():  # what the job records beside the shards (``manifest``'s other keys) stays
            self.manifest.setdefault(key, value)
        self._write_manifest()

    def record(self, key: str, value) -> None:
        """Keep ``value`` (JSON) under ``key`` in the manifest beside the shards, now and across resumes."""
        if key in ("format", "config", "tracker", "clips", "shard_steps", "shards"):
            raise ValueError(f"{key!r} is the writer's own manifest entry")
        self.manifest[key] = json.loads(json.dumps(value))
        self._write_manifest()

    def done(self) -> set[str]:
        """Keys of the items already in the dataset (item_key)."""
        return {item["key"] for shard in self.manifest["shards"] for item in shard["items"]}

    def attempts_done(self) -> set[str]:
        """The attempts (``add_attempt`` keys) whose items are all in written shards."""
        return {attempt for shard in self.manifest["shards"] for attempt in shard.get("attempts", [])}

    def attempt_steps_done(self) -> dict[str, int]:
        """The control steps each attempt in ``attempts_done`` ran, where ``add_attempt`` was told."""
        return {attempt: steps for shard in self.manifest["shards"] for attempt, steps in shard.get("attempt_steps", {}).items()}

    def add_attempt(self, attempt: str, items: list[DemoItem], steps: int | None = None) -> None:
        """The items one attempt kept (possibly none); the attempt counts as done once they are
        written. ``steps``, if given, is recorded with it (the control steps it ran: a resumed job
        replays its schedule from them)."""
        for item in items:
            item.check()
        self._buffer.extend(items)
        self._buffered_attempts.append(attempt)
        if steps is not None:
            self._buffered_attempt_steps[attempt] = int(steps)
        if sum(i.steps for i in self._buffer) >= self.shard_steps:
            self.flush()

    def add(self, item: DemoItem) -> None:
        item.check()
        self._buffer.append(item)
        if sum(i.steps for i in self._buffer) >= self.shard_steps:
            self.flush()

    def flush(self) -> None:
        """Write the buffered items as one shard (nothing if the buffer is empty; attempts that
        kept no item are then recorded with the last shard)."""
        if not self._buffer:
            if self._buffered_attempts and self.manifest["shards"]:
                self.manifest["shards"][-1].setdefault("attempts", []).extend(self._buffered_attempts)
                self.manifest["shards"][-1].setdefault("attempt_steps", {}).update(self._buffered_attempt_steps)
                self._shard_texts.pop(self.manifest["shards"][-1]["name"], None)  # its line changed
                self._buffered_attempts, self._buffered_attempt_steps = [], {}
                self._write_manifest()
            return
        index = self._next_index()
        name = _shard_name(index)
        self.out.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{name}.", dir=self.out))
        try:
            for array in (*STEP_ARRAYS, REFERENCE_FRAME):
                dtype = "int32" if array == REFERENCE_FRAME else STEP_ARRAYS[array][1]
                # One copy of the data (the concatenation), clipped in place: the writer moves GBs.
                values = np.concatenate([i.arrays[array] for i in self._buffer]).astype(dtype, copy=False)
                if array in CONTACT_ARRAYS:
                    np.clip(values, -FORCE_LIMIT_N, FORCE_LIMIT_N, out=values)
                np.save(tmp / f"{array}.npy", values, allow_pickle=False)
            checksum = _folder_checksum(tmp)
            os.replace(tmp, self.out / name)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        offset, items = 0, []
        for item in self._buffer:
            items.append({"key": item.key, "clip": item.clip, "attempt": item.attempt, "start_frame": item.start_frame,
                          "offset": offset, "steps": item.steps, "quality": item.quality})  # fmt: skip
            offset += item.steps
        shard = {"name": name, "index": index, "steps": offset, "sha256": checksum, "items": items, "attempts": self._buffered_attempts}
        if self._buffered_attempt_steps:
            shard["attempt_steps"] = self._buffered_attempt_steps
        self.manifest["shards"].append(shard)
        self._buffered_attempts, self._buffered_attempt_steps = [], {}
        self.manifest["shards"].sort(key=lambda shard: shard["index"])
        self._write_manifest()
        self._buffer = []

    def _next_index(self) -> int:
        used = {shard["index"] for shard in self.manifest["shards"]}
        index = 0
        while index in used:
            index += 1
        return index

    def _write_manifest(self) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.out / MANIFEST, _manifest_text(self.manifest, self._shard_texts))

    def close(self) -> None:
        self.flush()


class DemoDataset:
    """Reads a dataset folder without loading it: shards are memory-mapped on first use."""

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)
        path = self.folder / MANIFEST
        if not path.is_file():
            raise DemoDataError(f"{self.folder}: no {MANIFEST} (not a demonstration dataset)")
        self.manifest = json.loads(path.read_text())
        if self.manifest.get("format") not in READABLE_FORMATS:
            raise DemoDataError(
                f"{self.folder}: not a demonstration dataset this version reads (format {self.manifest.get('format')!r}; reads {', '.join(READABLE_FORMATS)})"
            )
        self.shards = self.manifest["shards"]
        self._open: dict[str, dict[str, np.ndarray]] = {}

    @property
    def has_contact_forces(self) -> bool:
        """Whether the items carry CONTACT_ARRAYS (datasets of format 1 do not)."""
        return self.manifest["format"] != READABLE_FORMATS[0]

    @property
    def step_arrays(self) -> tuple[str, ...]:
        """The STEP_ARRAYS names this dataset's items hold."""
        return tuple(name for name in STEP_ARRAYS if self.has_contact_forces or name not in CONTACT_ARRAYS)

    @property
    def steps(self) -> int:
        return sum(shard["steps"] for shard in self.shards)

    def verify(self) -> list[str]:
        """Problems found: missing or damaged shards (empty when the dataset is whole)."""
        problems = []
        for shard in self.shards:
            folder = self.folder / shard["name"]
            if not folder.is_dir():
                problems.append(f"{shard['name']}: missing")
            elif _folder_checksum(folder) != shard["sha256"]:
                problems.append(f"{shard['name']}: checksum mismatch (truncated or changed)")
        return problems

    def shard_arrays(self, shard: dict) -> dict[str, np.ndarray]:
        if shard["name"] not in self._open:
            folder = self.folder / shard["name"]
            self._open[shard["name"]] = {p.stem: np.load(p, mmap_mode="r", allow_pickle=False) for p in sorted(folder.glob("*.npy"))}
        return self._open[shard["name"]]

    def items(self) -> Iterator[tuple[dict, dict[str, np.ndarray]]]:
        """(item record, its arrays as views (T, H, ...)) in dataset order."""
        for shard in self.shards:
            arrays = self.shard_arrays(shard)
            for item in shard["items"]:
                window = slice(item["offset"], item["offset"] + item["steps"])
                yield item, {name: array[window] for name, array in arrays.items()}

    def transitions(self, batch_size: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """A batch of (s_t, a_t, s_t+1) of both persons, drawn uniformly over all transitions:
        for every step array ``name`` (``step_arrays``), ``name`` (B, H, ...) at t and ``next_name``
        at t + 1, as stored (contact forces in float16)."""
        spans = [(shard, item) for shard in self.shards for item in shard["items"] if item["steps"] > 1]
        if not spans:
            raise DemoDataError(f"{self.folder}: no item has two steps")
        counts = np.array([item["steps"] - 1 for _, item in spans], dtype=np.int64)
        picks = rng.choice(len(spans), size=batch_size, p=counts / counts.sum())
        steps = (rng.random(batch_size) * counts[picks]).astype(np.int64)
        batch: dict[str, list[np.ndarray]] = {}
        for (shard, item), step in zip((spans[i] for i in picks), steps):
            arrays = self.shard_arrays(shard)
            t = item["offset"] + step
            for name in self.step_arrays:
                batch.setdefault(name, []).append(arrays[name][t])
                batch.setdefault(f"next_{name}", []).append(arrays[name][t + 1])
        return {name: np.stack(values) for name, values in batch.items()}


RANK_FOLDER = "rank_{:03d}"
"""where rank r of a job split over several processes writes its part (inside the job's folder)"""


def merge_ranks(folder: str | os.PathLike) -> dict:
    """Merge the rank datasets folder/rank_*/ of one job into one dataset at ``folder``: a manifest
    whose shards point into the rank folders (nothing is copied). Every rank 0..W-1 must be there,
    whole, and of the same config and tracker. Returns the merged manifest."""
    folder = Path(folder)
    ranks = sorted(folder.glob("rank_*/" + MANIFEST))
    if not ranks:
        raise DemoDataError(f"{folder}: no rank_*/{MANIFEST} to merge")
    parts = [json.loads(path.read_text()) for path in ranks]
    world_size = parts[0]["config"].get("partition", {}).get("world_size")
    found = sorted(part["config"].get("partition", {}).get("rank", -1) for part in parts)
    if world_size is None or found != list(range(world_size)):
        raise DemoDataError(f"{folder}: rank datasets {found} of a job over {world_size} ranks: wait for every rank, or rerun the missing ones")
    base = {k: v for k, v in parts[0]["config"].items() if k != "partition"}
    for path, part in zip(ranks, parts):
        if part.get("format") != FORMAT or {k: v for k, v in part["config"].items() if k != "partition"} != base or part["tracker"] != parts[0]["tracker"]:
            raise DemoDataError(f"{path.parent}: a rank dataset of another format, config or tracker")
        problems = DemoDataset(path.parent).verify()
        if problems:
            raise DemoDataError(f"{path.parent}: damaged ({'; '.join(problems)}); rerun that rank to rewrite it")
    by_rank = {part["config"]["partition"]["rank"]: (path.parent.name, part) for path, part in zip(ranks, parts)}
    clips = [None] * sum(len(part["clips"]) for part in parts)
    shards = []
    for rank in range(world_size):
        name, part = by_rank[rank]
        clips[rank::world_size] = part["clips"]  # rank r tracked clips r, r + W, ... of the job's list
        for shard in part["shards"]:
            shards.append({**shard, "name": f"{name}/{shard['name']}", "index": len(shards)})
    manifest = {"format": FORMAT, "config": {**base, "merged_ranks": world_size}, "tracker": parts[0]["tracker"], "clips": clips,
                "shard_steps": parts[0]["shard_steps"], "shards": shards}  # fmt: skip
    atomic_write_text(folder / MANIFEST, _manifest_text(manifest))
    return manifest
