"""BVH reading (plain, .xz, .gz) and forward kinematics of the file's own skeleton.

Any joint set is read; :mod:`reaction.motion.skeleton_maps` says which source joints stand for
which humanoid bodies. Everything wrong with a file stops with :class:`MotionDataError`.
"""

from __future__ import annotations

import gzip
import lzma
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reaction.motion.errors import MotionDataError

_ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
_POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
_MAX_JOINTS = 1024
_MAX_DEPTH = 128
_MAX_FRAMES = 10_000_000


@dataclass
class BvhMotion:
    """A parsed BVH file.

    joint_names (J,) with End Sites named ``<parent>_end``; parents (J,) (-1 for the root);
    offsets (J, 3) in file units; channels: per joint the channel names it owns; frames (T, C)
    raw channel values (degrees for rotations); frame_time_s seconds per frame.
    """

    source: str
    joint_names: list[str]
    parents: list[int]
    offsets: np.ndarray
    channels: list[list[str]]
    frames: np.ndarray
    frame_time_s: float

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time_s

    @property
    def num_frames(self) -> int:
        return self.frames.shape[0]

    def joint_positions(self) -> np.ndarray:
        """(T, J, 3) world positions of every joint (file units and axes)."""
        num_frames, num_joints = self.num_frames, len(self.joint_names)
        rotations = np.empty((num_frames, num_joints, 3, 3))
        positions = np.empty((num_frames, num_joints, 3))
        column = 0
        for joint, names in enumerate(self.channels):
            local_rot = np.broadcast_to(np.eye(3), (num_frames, 3, 3)).copy()
            local_pos = np.broadcast_to(self.offsets[joint], (num_frames, 3)).copy()
            for name in names:
                values = self.frames[:, column]
                column += 1
                if name in _POSITION_CHANNELS:
                    # A position channel replaces the offset on that axis (the usual convention).
                    local_pos[:, _POSITION_CHANNELS.index(name)] = values
                else:
                    local_rot = local_rot @ _axis_rotation(_ROTATION_CHANNELS.index(name), np.radians(values))
            parent = self.parents[joint]
            if parent < 0:
                rotations[:, joint] = local_rot
                positions[:, joint] = local_pos
            else:
                rotations[:, joint] = rotations[:, parent] @ local_rot
                positions[:, joint] = positions[:, parent] + np.einsum("tij,tj->ti", rotations[:, parent], local_pos)
        return positions

    def rest_positions(self) -> np.ndarray:
        """(J, 3) joint positions with all rotations zero and the root at the origin."""
        positions = np.zeros((len(self.joint_names), 3))
        for joint, parent in enumerate(self.parents):
            if parent >= 0:
                positions[joint] = positions[parent] + self.offsets[joint]
        return positions


def _axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    m = np.zeros((angle.shape[0], 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m[:, axis, axis] = 1.0
    m[:, i, i] = c
    m[:, j, j] = c
    m[:, i, j] = -s
    m[:, j, i] = s
    return m


def read_text(path: str | os.PathLike) -> str:
    """File text, decompressing .xz / .gz by suffix."""
    path = Path(path)
    try:
        if path.suffix == ".xz":
            raw = lzma.open(path).read()
        elif path.suffix == ".gz":
            raw = gzip.open(path).read()
        else:
            raw = path.read_bytes()
    except FileNotFoundError:
        raise MotionDataError(path, "file does not exist") from None
    except (lzma.LZMAError, OSError, EOFError) as error:
        raise MotionDataError(path, f"cannot decompress or read the file ({error})") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        try:
            return raw.decode("latin-1")
        except UnicodeDecodeError:  # pragma: no cover - latin-1 decodes any byte string
            raise MotionDataError(path, "file is not text") from None


def load_bvh(path: str | os.PathLike) -> BvhMotion:
    return parse_bvh(read_text(path), source=str(path))


class _Tokens:
    def __init__(self, text: str, source: str):
        self.items = text.split()
        self.index = 0
        self.source = source

    def next(self, what: str) -> str:
        if self.index >= len(self.items):
            raise MotionDataError(self.source, f"file ends early: expected {what}")
        token = self.items[self.index]
        self.index += 1
        return token

    def expect(self, literal: str) -> None:
        token = self.next(repr(literal))
        if token != literal:
            raise MotionDataError(self.source, f"expected {literal!r}, found {token[:40]!r} (token {self.index})")

    def number(self, what: str) -> float:
        token = self.next(what)
        try:
            value = float(token)
        except ValueError:
            raise MotionDataError(self.source, f"expected a number for {what}, found {token[:40]!r}") from None
        if not math.isfinite(value):
            raise MotionDataError(self.source, f"{what} is not finite ({token[:40]!r})")
        return value

    def integer(self, what: str) -> int:
        token = self.next(what)
        try:
            return int(token)
        except ValueError:
            raise MotionDataError(self.source, f"expected an integer for {what}, found {token[:40]!r}") from None


def parse_bvh(text: str, source: str = "<text>") -> BvhMotion:
    tokens = _Tokens(text, source)
    tokens.expect("HIERARCHY")
    keyword = tokens.next("ROOT")
    if keyword != "ROOT":
        raise MotionDataError(source, f"expected 'ROOT', found {keyword[:40]!r}")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[tuple[float, float, float]] = []
    channels: list[list[str]] = []
    _parse_joint(tokens, tokens.next("root joint name"), -1, names, parents, offsets, channels, is_end=False)
    if len(set(names)) != len(names):
        duplicate = next(n for n in names if names.count(n) > 1)
        raise MotionDataError(source, f"joint name {duplicate!r} appears twice")

    tokens.expect("MOTION")
    tokens.expect("Frames:")
    num_frames = tokens.integer("the frame count")
    if not (1 <= num_frames <= _MAX_FRAMES):
        raise MotionDataError(source, f"frame count {num_frames} is out of range")
    tokens.expect("Frame")
    tokens.expect("Time:")
    frame_time = tokens.number("the frame time")
    if not (0.0 < frame_time < 10.0):
        raise MotionDataError(source, f"frame time {frame_time} s is not a positive duration")
    num_channels = sum(len(c) for c in channels)
    if num_channels == 0:
        raise MotionDataError(source, "the hierarchy declares no channels")
    values = tokens.items[tokens.index :]
    expected = num_frames * num_channels
    if len(values) < expected:
        complete = len(values) // num_channels
        raise MotionDataError(source, f"truncated: {num_frames} frames of {num_channels} channels declared, only {complete} complete frames present")
    if len(values) > expected:
        raise MotionDataError(source, f"{len(values) - expected} values after the declared {num_frames} frames")
    try:
        frames = np.array(values, dtype=np.float64).reshape(num_frames, num_channels)
    except ValueError:
        bad = next((i for i, v in enumerate(values) if not _is_float(v)), 0)
        raise MotionDataError(source, f"non-numeric value {values[bad][:40]!r} in frame {bad // num_channels}") from None
    if not np.isfinite(frames).all():
        frame = int(np.nonzero(~np.isfinite(frames).all(axis=1))[0][0])
        raise MotionDataError(source, f"frame {frame} contains NaN or infinite values")
    return BvhMotion(source, names, parents, np.array(offsets, dtype=np.float64), channels, frames, frame_time)


def _is_float(token: str) -> bool:
    try:
        float(token)
        return True
    except ValueError:
        return False


def _parse_joint(tokens, name, parent, names, parents, offsets, channels, is_end: bool, depth: int = 0) -> None:
    if depth > _MAX_DEPTH:
        raise MotionDataError(tokens.source, f"joints nest deeper than {_MAX_DEPTH} levels")
    if len(names) >= _MAX_JOINTS:
        raise MotionDataError(tokens.source, f"more than {_MAX_JOINTS} joints")
    index = len(names)
    names.append(name)
    parents.append(parent)
    tokens.expect("{")
    tokens.expect("OFFSET")
    offsets.append(tuple(tokens.number(f"an OFFSET of {name!r}") for _ in range(3)))
    joint_channels: list[str] = []
    if not is_end:
        tokens.expect("CHANNELS")
        count = tokens.integer(f"the channel count of {name!r}")
        if not (0 <= count <= 6):
            raise MotionDataError(tokens.source, f"joint {name!r} declares {count} channels (0 to 6 allowed)")
        for _ in range(count):
            channel = tokens.next(f"a channel of {name!r}")
            if channel not in _ROTATION_CHANNELS + _POSITION_CHANNELS:
                raise MotionDataError(tokens.source, f"joint {name!r} has unknown channel {channel[:40]!r}")
            joint_channels.append(channel)
    channels.append(joint_channels)
    while True:
        token = tokens.next(f"'}}' closing {name!r}")
        if token == "}":
            return
        if is_end:
            raise MotionDataError(tokens.source, f"End Site of {names[parent]!r} must only hold an OFFSET")
        if token == "JOINT":
            _parse_joint(tokens, tokens.next("a joint name"), index, names, parents, offsets, channels, False, depth + 1)
        elif token == "End":
            tokens.expect("Site")
            _parse_joint(tokens, f"{name}_end", index, names, parents, offsets, channels, True, depth + 1)
        else:
            raise MotionDataError(tokens.source, f"unexpected {token[:40]!r} inside joint {name!r}")
