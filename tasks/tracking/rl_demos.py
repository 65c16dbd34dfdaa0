"""Demonstrations from the RL tracker: many (clip, attempt) pairs at once, one per world.

The (clip, attempt) pairs of the job, ordered by how many frames each attempt covers, are cut into
chunks of ``num_worlds``; a chunk runs in one batched rollout of the tracker from every attempt's
start frame (the last chunk fills its spare worlds with repeats whose results are dropped). Attempts differ by the policy's
exploration: each action is the actor's mean plus ``action_noise`` times its learned std times a
Gaussian draw, from a generator seeded by the job seed and the chunk, so a chunk rerun after a
kill reproduces itself and its shards. An attempt starts from a reference frame, not perturbed:
the clip's first, or with ``staggered_starts`` attempt a of A starts a/A of the way into the clip
(leaving room for the shortest kept window), so that a tracker that holds a pair for a second or
two still yields demonstrations from the whole clip. What is kept follows ``kept_window`` as for
the sampling tracker, and every kept item records the simulated states before each step, the
PD targets applied at it and the partner and ground contact forces during it. A chunk stops once
every world in it has left the reference or reached its clip's end: nothing later could be kept.
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import torch

from reaction.demos import DemoItem, DemoWriter
from reaction.demos.dataset import CONTACT_ARRAYS, FORCE_LIMIT_N, RANK_FOLDER, REFERENCE_FRAME, STEP_ARRAYS
from reaction.math import device_indices
from reaction.metrics.tracking import SUCCESS_BODIES
from reaction.motion.clip import InteractionClip
from tasks.tracking.demos import DemoJobConfig, kept_window
from tasks.tracking.policy import load_tracker, read_checkpoint

RECORDED = tuple(STEP_ARRAYS)


def rl_tracker_identity(checkpoint: Path) -> str:
    return f"rl:{hashlib.sha256(Path(checkpoint).read_bytes()).hexdigest()[:16]}"


def generate_demos_rl(
    clips: list[InteractionClip],
    out: Path,
    config: DemoJobConfig,
    checkpoint: Path,
    device: str = "cpu",
    num_worlds: int = 64,
    action_noise: float = 1.0,
    progress: Callable[[str, int], None] | None = None,
    stop_after_chunks: int | None = None,
    rank: int = 0,
    world_size: int = 1,
    staggered_starts: bool = False,
    timings: dict[str, float] | None = None,
    on_step: Callable[[], None] | None = None,
) -> DemoWriter:
    """Track every (clip, attempt) not yet in ``out`` with the RL tracker and write what it keeps
    (arguments as ``generate_demos``; ``stop_after_chunks`` ends early as a kill would). ``timings``,
    if given, accumulates where the wall time went (seconds): setup_s (tracker, environment),
    simulate_s (the chunks' steps on the device), to_host_s (their arrays copied to the host) and
    writer_wait_s (waiting for the writer thread to finish the previous chunk); inside simulate_s,
    physics_s is the solver's own time (``PairedSimulation.time_physics``) over
    simulated_pair_steps (worlds x control steps, a chunk's idle worlds included). ``on_step``, if
    given, is called after every control step of every chunk (a profiler's step, say)."""
    config.check()
    if num_worlds < 1 or action_noise < 0:
        raise ValueError(f"--num-worlds must be at least 1 and --action-noise non-negative, got {num_worlds}, {action_noise}")
    saved = read_checkpoint(checkpoint)  # refuses a file of another format with a clear error
    job = {"job": dataclasses.asdict(config), "tracker_source": "rl", "action_noise": action_noise, "num_worlds": num_worlds,
           "fps": clips[0].fps if clips else 30.0, **({"staggered_starts": True} if staggered_starts else {})}  # fmt: skip
    if world_size > 1:
        job["partition"] = {"rank": rank, "world_size": world_size}
        clips, out = clips[rank::world_size], Path(out) / RANK_FOLDER.format(rank)
    writer = DemoWriter(out, job, rl_tracker_identity(checkpoint), [clip.name for clip in clips], config.shard_steps)
    done = writer.attempts_done()
    # Attempts of similar length share a chunk: a chunk runs as long as its longest attempt, so
    # mixing 3 s and 10 s clips would leave a third of the worlds idle. The order is fixed by the clips alone.
    starts = [[start_frame(clip, a, config, staggered_starts) for a in range(config.attempts)] for clip in clips]
    attempts = sorted(((c, a) for c in range(len(clips)) for a in range(config.attempts)),
                      key=lambda pair: (clips[pair[0]].num_frames - starts[pair[0]][pair[1]], pair))  # fmt: skip
    chunks = [attempts[i : i + num_worlds] for i in range(0, len(attempts), num_worlds)]
    todo = [(i, chunk) for i, chunk in enumerate(chunks) if not all(f"{clips[c].name}#{a}" in done for c, a in chunk)]
    if not todo:
        writer.close()
        return writer
    timings = {} if timings is None else timings
    for key in ("setup_s", "simulate_s", "physics_s", "to_host_s", "writer_wait_s", "simulated_pair_steps"):
        timings.setdefault(key, 0.0)
    setup_start = time.perf_counter()
    worlds = min(num_worlds, len(attempts))
    loaded = load_tracker(checkpoint, clips, worlds, device, random_start=False, hard_motion_sampling=False)
    env, vec_env, actor = loaded.env, loaded.vec_env, loaded.actor
    std_key = next(k for k in saved["actor_state_dict"] if k.startswith("distribution.") and "std" in k)
    std = saved["actor_state_dict"][std_key].float().to(env.device)
    std = std.exp() if "log_std" in std_key else std
    timings["setup_s"] += time.perf_counter() - setup_start

    def keep(chunk, recorded) -> None:
        for world, (c, a) in enumerate(chunk):  # in the job's order
            key = f"{clips[c].name}#{a}"
            if key in done:
                continue
            items = _kept_items(clips[c], a, starts[c][a], {k: v[:, world] for k, v in recorded.items()}, config)
            writer.add_attempt(key, items)
            if progress is not None:
                progress(key, len(items))

    # One writer thread: a chunk's items are cut, checked, hashed and written while the next chunk
    # simulates, so the device does not wait for the disk. Chunks are written in order, so the
    # shards are those of a job without the thread.
    with ThreadPoolExecutor(max_workers=1) as background:
        pending = None
        for ran, (chunk_index, chunk) in enumerate(todo):
            if stop_after_chunks is not None and ran == stop_after_chunks:
                break
            chunk_starts = [starts[c][a] for c, a in chunk]
            recorded = _run_chunk(env, vec_env, actor, std, clips, chunk, chunk_starts, worlds, action_noise, config.threshold_m,
                                  config.seed * 1_000_003 + chunk_index, timings, on_step)  # fmt: skip
            wait_start = time.perf_counter()
            if pending is not None:
                pending.result()  # raises what the writer raised
            timings["writer_wait_s"] += time.perf_counter() - wait_start
            pending = background.submit(keep, chunk, recorded)
        if pending is not None:
            pending.result()
    if stop_after_chunks is None or len(todo) <= stop_after_chunks:
        writer.close()
    return writer


def start_frame(clip: InteractionClip, attempt: int, config: DemoJobConfig, staggered: bool) -> int:
    """The reference frame an attempt starts from: 0, or a/A of the way into the frames that leave
    the shortest kept window (and its margin) before the clip's end."""
    if not staggered:
        return 0
    room = clip.num_frames - 1 - int(round((config.min_window_s + config.margin_s) * clip.fps))
    return max(0, room) * attempt // config.attempts


STOP_CHECK_STEPS = 15
"""steps between the chunk's checks whether every world is done (each check waits for the device)"""


@torch.inference_mode()
def _run_chunk(env, vec_env, actor, std, clips, chunk, chunk_starts, worlds, action_noise, threshold_m, seed, timings, on_step=None) -> dict[str, np.ndarray]:
    """Arrays (T, W, ...) of one chunk's batched rollout; states before each step, the PD targets
    applied at it, the contact forces during it, and the per-frame distance to the reference
    (T + 1, W, 2). T is the longest attempt's steps, or fewer once every world has left the
    reference or ended its clip."""
    device = env.device
    simulate_start = time.perf_counter()
    clip_ids = [c for c, _ in chunk] + [chunk[-1][0]] * (worlds - len(chunk))
    first = list(chunk_starts) + [chunk_starts[-1]] * (worlds - len(chunk))
    frames_left = torch.as_tensor([clips[c].num_frames - f for c, f in zip(clip_ids, first)], device=device)
    steps = int(frames_left.max()) - 1
    generator = torch.Generator(device=device).manual_seed(seed)
    times = torch.as_tensor([f / clips[c].fps for c, f in zip(clip_ids, first)], dtype=torch.float32, device=device)
    obs = env.start_clips(torch.as_tensor(clip_ids, device=device), times)
    buffers = {name: [] for name in RECORDED}
    distance = [torch.zeros(worlds, 2, device=device)]
    with env.sim.time_physics() as physics:
        _step_chunk(env, vec_env, actor, std, obs, steps, frames_left, action_noise, threshold_m, generator, buffers, distance, on_step)
    if device.type == "cuda":
        torch.cuda.synchronize(device)  # once per chunk: the device's share of the time ends here
    copy_start = time.perf_counter()
    timings["simulate_s"] += copy_start - simulate_start
    timings["physics_s"] += physics.seconds()
    timings["simulated_pair_steps"] += physics.steps * worlds
    arrays = {name: torch.stack(values).cpu().numpy() for name, values in buffers.items()}
    arrays["distance"] = torch.stack(distance).cpu().numpy()
    timings["to_host_s"] += time.perf_counter() - copy_start
    return arrays


def _step_chunk(env, vec_env, actor, std, obs, steps, frames_left, action_noise, threshold_m, generator, buffers, distance, on_step) -> None:
    """Up to ``steps`` control steps from observations ``obs``: each appends the state before it,
    its PD targets and contact forces to ``buffers``, and the partners' distance to the reference
    after it to ``distance``; ends early once every world has left the reference or its clip."""
    device, sim, worlds = env.device, env.sim, env.num_worlds
    left_reference = torch.zeros(worlds, dtype=torch.bool, device=device)
    success_bodies = device_indices(tuple(SUCCESS_BODIES), device)
    for step in range(steps):  # over time
        state = {"root_pos_w": sim.root_pos_w, "root_quat_w": sim.root_quat_w, "root_lin_vel_w": sim.body_lin_vel_w[:, :, 0],
                 "root_ang_vel_w": sim.body_ang_vel_w[:, :, 0], "joint_angles": sim.joint_angles, "joint_velocities": sim.joint_velocities}  # fmt: skip
        for name, value in state.items():
            buffers[name].append(value.clone())
        mean = actor(vec_env.flatten_observations(obs)).view(worlds, 2, -1)
        noise = torch.randn(mean.shape, generator=generator, device=device)
        env.advance(mean + action_noise * std * noise)  # the job scores itself: no rewards or terminations
        obs = env.observations()
        buffers["pd_targets"].append(sim.pd_target.clone())
        # Forces are kept on the device in their stored precision (a chunk holds T x W of them).
        for name in CONTACT_ARRAYS:
            buffers[name].append(getattr(sim, name).clamp(-FORCE_LIMIT_N, FORCE_LIMIT_N).half())
        error = (sim.body_pos_w - env.reference(0).body_pos_w)[:, :, success_bodies].norm(dim=-1).mean(-1)
        distance.append(error)
        left_reference |= (error >= threshold_m).any(-1)
        if on_step is not None:
            on_step()
        if (step + 1) % STOP_CHECK_STEPS == 0 and bool((left_reference | (step + 2 >= frames_left)).all()):
            break


def _kept_items(clip: InteractionClip, attempt: int, first: int, arrays: dict[str, np.ndarray], config: DemoJobConfig) -> list[DemoItem]:
    """The item an attempt started at reference frame ``first`` keeps (none or one); arrays[k][i]
    belongs to frame first + i."""
    frames = clip.num_frames - first
    window = kept_window(arrays["distance"][:frames], clip.fps, config)
    if window is None:
        return []
    start, end = window
    distance = arrays["distance"][start:end]
    steps = {name: np.ascontiguousarray(arrays[name][start:end], dtype=STEP_ARRAYS[name][1]) for name in RECORDED}
    steps[REFERENCE_FRAME] = np.arange(first + start, first + end, dtype=np.int32)
    quality = {"mean_distance_m": float(distance.mean()), "max_distance_m": float(distance.max()), "full_clip": first == 0 and end == frames - 1}
    return [DemoItem(clip.name, attempt, first + start, steps, quality)]
