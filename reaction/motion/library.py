"""MotionLibrary: many clips packed on one device, answering batched (clip, time) queries.

Frames of all clips are concatenated along one axis; a query gathers the two frames around each
requested time and blends them (linear for positions, velocities and angle differences, slerp for
rotations). No Python loop runs over clips or environments in a query.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from reaction.humanoid import skeleton as sk
from reaction.io.files import is_temp_file
from reaction.math import quat_slerp
from reaction.motion.clip import InteractionClip
from reaction.motion.errors import MotionDataError

_BLENDED = ("root_pos_w", "body_pos_w", "body_lin_vel_w", "body_ang_vel_w", "joint_velocities")
_SLERPED = ("root_quat_w", "body_quat_w")
START_BIN_S = 1.0


@dataclass
class MotionState:
    """Reference state of every person for a batch of queries; each tensor is (N, P, ...)."""

    root_pos_w: torch.Tensor
    root_quat_w: torch.Tensor
    joint_angles: torch.Tensor
    joint_velocities: torch.Tensor
    body_pos_w: torch.Tensor
    body_quat_w: torch.Tensor
    body_lin_vel_w: torch.Tensor
    body_ang_vel_w: torch.Tensor
    foot_contact: torch.Tensor
    pd_feedforward: torch.Tensor | None = None
    """(N, P, 69) rad added to the reference angles as PD targets (``MotionLibrary.set_pd_feedforward``); None: not set"""


def find_clip_files(inputs: list[str | os.PathLike]) -> list[Path]:
    """Canonical clip files from files and folders (searched recursively for *.npz)."""
    files: list[Path] = []
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            found = sorted(p for p in path.rglob("*.npz") if not is_temp_file(p))
            if not found:
                raise MotionDataError(path, "folder holds no clip files (*.npz)")
            files.extend(found)
        elif path.is_file():
            files.append(path)
        else:
            raise MotionDataError(path, "no such file or folder")
    if not files:
        raise MotionDataError(", ".join(map(str, inputs)) or "<none>", "no motion clips given")
    return files


class MotionLibrary:
    def __init__(self, clips: list[InteractionClip], device: str | torch.device = "cpu", weights: list[float] | None = None):
        if not clips:
            raise MotionDataError("<library>", "a motion library needs at least one clip")
        persons = {clip.num_persons for clip in clips}
        if len(persons) != 1:
            raise MotionDataError("<library>", f"clips mix person counts {sorted(persons)}; use clips of one kind")
        self.device = torch.device(device)
        self.num_persons = persons.pop()
        self.names = [clip.name for clip in clips]
        self.num_clips = len(clips)
        lengths = np.array([clip.num_frames for clip in clips])
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        self.clip_start = torch.as_tensor(starts, dtype=torch.long, device=self.device)
        self.clip_frames = torch.as_tensor(lengths, dtype=torch.long, device=self.device)
        self.clip_fps = torch.as_tensor([clip.fps for clip in clips], dtype=torch.float32, device=self.device)
        self.clip_duration_s = (self.clip_frames - 1).float() / self.clip_fps
        # Packed frames: (total_frames, P, ...) per quantity.
        self.frames: dict[str, torch.Tensor] = {}
        for key in (*_BLENDED, *_SLERPED, "joint_angles", "foot_contact"):
            stacked = np.concatenate([np.swapaxes(getattr(clip, key), 0, 1) for clip in clips], axis=0)
            self.frames[key] = torch.as_tensor(stacked, device=self.device)
        self.set_weights(weights)
        self._start_frames: torch.Tensor | None = None
        self._start_allowed = torch.ones(self.total_frames, dtype=torch.bool, device=self.device)
        # Time bins of START_BIN_S per clip, numbered across the library: start-time sampling by
        # failures works on them (see sample_starts).
        clip_of_frame = torch.repeat_interleave(torch.arange(self.num_clips, device=self.device), self.clip_frames)
        frame_in_clip = torch.arange(self.total_frames, device=self.device) - self.clip_start[clip_of_frame]
        bin_in_clip = (frame_in_clip.float() / self.clip_fps[clip_of_frame] / START_BIN_S).long()
        bins_per_clip = torch.zeros(self.num_clips, dtype=torch.long, device=self.device).scatter_reduce_(0, clip_of_frame, bin_in_clip + 1, "amax")
        self.clip_first_bin = torch.cumsum(bins_per_clip, 0) - bins_per_clip
        self.num_bins = int(bins_per_clip.sum())
        self.frame_bin = self.clip_first_bin[clip_of_frame] + bin_in_clip
        self.frame_clip = clip_of_frame
        self.frame_time_s = frame_in_clip.float() / self.clip_fps[clip_of_frame]
        self.clips = list(clips)  # the source of per-clip quantities computed later (set_pd_feedforward)

    @classmethod
    def from_paths(cls, inputs: list[str | os.PathLike], device: str | torch.device = "cpu") -> MotionLibrary:
        return cls([InteractionClip.load(path) for path in find_clip_files(inputs)], device=device)

    def set_pd_feedforward(self, per_clip: list[np.ndarray]) -> None:
        """Per clip (T, P, 69) rad (``reaction.sim.inverse_dynamics.reference_pd_feedforward``),
        blended like the joint velocities in every later query."""
        if len(per_clip) != self.num_clips:
            raise ValueError(f"feed-forward for {len(per_clip)} clips, the library holds {self.num_clips}")
        for clip, offsets in zip(self.clips, per_clip):
            if offsets.shape != (clip.num_frames, self.num_persons, sk.NUM_DOFS):
                raise ValueError(f"{clip.name}: feed-forward of shape {offsets.shape}, expected {(clip.num_frames, self.num_persons, sk.NUM_DOFS)}")
        self.frames["pd_feedforward"] = torch.as_tensor(np.concatenate(per_clip, axis=0), dtype=torch.float32, device=self.device)

    @property
    def total_frames(self) -> int:
        return int(self.frames["root_pos_w"].shape[0])

    # ------------------------------------------------------------------------------------------
    def set_weights(self, weights: list[float] | torch.Tensor | None) -> None:
        """Per-clip sampling weights (non-negative, not all zero); None means uniform."""
        if weights is None:
            weights = torch.ones(self.num_clips, device=self.device)
        weights = torch.as_tensor(weights, dtype=torch.float32, device=self.device)
        if weights.shape != (self.num_clips,):
            raise ValueError(f"weights must have shape ({self.num_clips},), got {tuple(weights.shape)}")
        if bool((weights < 0).any()) or not bool(weights.sum() > 0):
            raise ValueError("weights must be non-negative and not all zero")
        self.weights = weights / weights.sum()

    def sample_clips(self, count: int, generator: torch.Generator | None = None) -> torch.Tensor:
        return torch.multinomial(self.weights, count, replacement=True, generator=generator)

    def restrict_start_frames(self, allowed: torch.Tensor | None) -> None:
        """Let sample_times start only at frames where ``allowed`` (total_frames,) bool holds; None: anywhere.

        A clip none of whose frames is allowed keeps all of them, so that every clip can still start."""
        if allowed is None:
            self._start_frames = None
            self._start_allowed = torch.ones(self.total_frames, dtype=torch.bool, device=self.device)
            return
        allowed = torch.as_tensor(allowed, dtype=torch.bool, device=self.device)
        if allowed.shape != (self.total_frames,):
            raise ValueError(f"allowed start frames must have shape ({self.total_frames},), got {tuple(allowed.shape)}")
        clip_of_frame = torch.repeat_interleave(torch.arange(self.num_clips, device=self.device), self.clip_frames)
        allowed_per_clip = torch.zeros(self.num_clips, dtype=torch.long, device=self.device).index_add_(0, clip_of_frame, allowed.long())
        allowed = allowed | (allowed_per_clip == 0)[clip_of_frame]
        self._start_frame_count = torch.zeros(self.num_clips, dtype=torch.long, device=self.device).index_add_(0, clip_of_frame, allowed.long())
        self._start_frame_offset = torch.cumsum(self._start_frame_count, 0) - self._start_frame_count
        self._start_frames = torch.nonzero(allowed).squeeze(-1)  # packed frame indices, sorted, so grouped by clip
        self._start_allowed = allowed

    def sample_times(self, clip_ids: torch.Tensor, end_margin_s: float = 0.0, generator: torch.Generator | None = None) -> torch.Tensor:
        """Uniform start times in [0, duration - end_margin_s] (clamped at 0).

        After restrict_start_frames: a uniformly drawn allowed frame of each clip instead (its time,
        clamped to the same span)."""
        span = (self.clip_duration_s[clip_ids] - end_margin_s).clamp_min(0.0)
        uniform = torch.rand(clip_ids.shape, device=self.device, generator=generator)
        if self._start_frames is None:
            return uniform * span
        count = self._start_frame_count[clip_ids]
        choice = torch.minimum((uniform * count).long(), count - 1)
        frame = self._start_frames[self._start_frame_offset[clip_ids] + choice] - self.clip_start[clip_ids]
        return torch.minimum(frame.float() / self.clip_fps[clip_ids], span)

    def time_bins(self, clip_ids: torch.Tensor, times_s: torch.Tensor) -> torch.Tensor:
        """(N,) library-wide index of the START_BIN_S time bin that ``times_s`` falls in."""
        frame = (times_s * self.clip_fps[clip_ids]).long().clamp(min=torch.zeros_like(clip_ids), max=self.clip_frames[clip_ids] - 1)
        return self.frame_bin[self.clip_start[clip_ids] + frame]

    def sample_starts(
        self,
        count: int,
        bin_failures: torch.Tensor,
        uniform_fraction: float = 0.1,
        end_margin_s: float = 0.0,
        generator: torch.Generator | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Start (clip ids, times) for ``count`` episodes, drawn where the policy fails.

        A start frame is drawn with probability ``uniform_fraction`` uniformly over all allowed
        frames, else from a time bin chosen in proportion to ``bin_failures`` (num_bins,) (recent
        failure counts) and uniformly within it. With no failures recorded it is uniform over frames.
        Per-clip failure rates cannot tell apart the segments of long clips whose every episode fails
        somewhere; bins of one second can (mjlab's adaptive sampling)."""
        valid = self._start_allowed & (self.frame_time_s <= (self.clip_duration_s - end_margin_s).clamp_min(0.0)[self.frame_clip])
        valid = valid | (self.frame_time_s == 0)  # every clip keeps a start
        frame_weight = valid.float()
        frames_per_bin = torch.zeros(self.num_bins, device=self.device).index_add_(0, self.frame_bin, frame_weight)
        failures = bin_failures.clamp_min(0.0) * (frames_per_bin > 0)
        total_failures = failures.sum()
        failure_share = torch.where(total_failures > 0, failures / total_failures.clamp_min(1e-12), frames_per_bin / frames_per_bin.sum())
        per_frame = (1.0 - uniform_fraction) * failure_share[self.frame_bin] / frames_per_bin.clamp_min(1.0)[self.frame_bin]
        per_frame = frame_weight * (per_frame + uniform_fraction / frame_weight.sum())
        frames = torch.multinomial(per_frame, count, replacement=True, generator=generator)
        return self.frame_clip[frames], self.frame_time_s[frames]

    # ------------------------------------------------------------------------------------------
    def query(self, clip_ids: torch.Tensor, times_s: torch.Tensor) -> MotionState:
        """Interpolated reference states at ``times_s`` (N,) seconds of clips ``clip_ids`` (N,).

        Times are clamped into each clip's duration.
        """
        frame_float = (times_s * self.clip_fps[clip_ids]).clamp_min(0.0)
        last = self.clip_frames[clip_ids] - 1
        lower = torch.minimum(frame_float.floor().long(), last)
        upper = torch.minimum(lower + 1, last)
        blend = (frame_float - lower.float()).clamp(0.0, 1.0)
        index0 = self.clip_start[clip_ids] + lower
        index1 = self.clip_start[clip_ids] + upper
        out = {}
        for key in _BLENDED:
            a, b = self.frames[key][index0], self.frames[key][index1]
            out[key] = torch.lerp(a, b, _expand(blend, a))
        for key in _SLERPED:
            a, b = self.frames[key][index0], self.frames[key][index1]
            out[key] = quat_slerp(a, b, _expand(blend, a[..., 0]))
        a, b = self.frames["joint_angles"][index0], self.frames["joint_angles"][index1]
        # Blend along the shorter way round so that angles near +-pi do not sweep the circle.
        difference = torch.remainder(b - a + torch.pi, 2 * torch.pi) - torch.pi
        out["joint_angles"] = a + difference * _expand(blend, a)
        if "pd_feedforward" in self.frames:
            a, b = self.frames["pd_feedforward"][index0], self.frames["pd_feedforward"][index1]
            out["pd_feedforward"] = torch.lerp(a, b, _expand(blend, a))
        nearest = torch.where(blend[:, None, None] < 0.5, self.frames["foot_contact"][index0], self.frames["foot_contact"][index1])
        return MotionState(**out, foot_contact=nearest)


def _expand(blend: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    return blend.reshape(-1, *([1] * (like.dim() - 1)))
