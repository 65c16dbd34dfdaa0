"""Demonstrations from the RL tracker: many (clip, attempt) pairs at once, one per world.

Every world tracks one (clip, attempt) pair, both partners together, from the attempt's start
frame; once an attempt is over (its clip has ended, or a partner has left the reference, after which
nothing more of it could be kept) its world is reset to the next attempt of the queue. The queue is
the job's attempts ordered by the frames each covers, and the attempts are written in that order,
whatever order they end in. Worlds are checked every ``check_every`` control steps (on a GPU
every ``STOP_CHECK_STEPS``, since a check waits for the device; on the CPU, where a check costs
nothing beside a step, every step), so an attempt may run a few steps past its end; those are
dropped. With ``check_lead`` L a check sees the failures as of L steps before it, from a copy
started then without waiting, so that it need not wait for the steps queued since. The rows of
the attempts that are over are copied to the host beside the next step (on a GPU into pinned
memory, without waiting). Attempts differ by the policy's exploration: each action is
the actor's mean plus ``action_noise`` times its learned std times a Gaussian draw from the
attempt's own generator, seeded by the job seed and the attempt's place in the job, so an attempt
is the same whatever ran beside it or before it in its world (a reset clears the solver's warm
start). Which world it runs in changes it at float rounding (about 1e-7 after a step), so a job
rerun after a kill replays the uninterrupted run's schedule (the steps each written attempt ran
and the check interval are in the dataset) and reproduces its shards bit for bit. An attempt starts from a reference
frame, not perturbed: the clip's first, or with ``staggered_starts`` attempt a of A starts a/A of
the way into the clip (leaving room for the shortest kept window), so that a tracker that holds a
pair for a second or two still yields demonstrations from the whole clip. What is kept follows
``kept_window`` as for the sampling tracker, and every kept item records the simulated states
before each step, the PD targets applied at it and the partner and ground contact forces during it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from reaction.demos import DemoItem, DemoWriter
from reaction.demos.dataset import CONTACT_ARRAYS, FORCE_LIMIT_N, RANK_FOLDER, REFERENCE_FRAME, STEP_ARRAYS
from reaction.math import device_indices
from reaction.metrics.tracking import SUCCESS_BODIES
from reaction.motion.clip import InteractionClip
from tasks.tracking.demos import DemoJobConfig, kept_window
from tasks.tracking.policy import learned_action_std, load_tracker, read_checkpoint

if TYPE_CHECKING:
    from reaction.sim.paired import PairedSimulation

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
    progress: Callable[[str, int, int], None] | None = None,
    stop_after_attempts: int | None = None,
    rank: int = 0,
    world_size: int = 1,
    staggered_starts: bool = False,
    timings: dict[str, float] | None = None,
    on_step: Callable[[PairedSimulation], None] | None = None,
    check_every: int | None = None,
    check_lead: int | None = None,
) -> DemoWriter:
    """Track every (clip, attempt) not yet in ``out`` with the RL tracker and write what it keeps
    (arguments as ``generate_demos``; ``stop_after_attempts`` ends early, as a kill would, once
    that many attempts have been handed to the writer). ``timings``, if given, accumulates where
    the wall time went (seconds): setup_s (tracker, environment), simulate_s (the control steps and
    resets on the device), to_host_s (the checks' waits for the device and for the recorded steps' copies to the host) and
    writer_wait_s (waiting for the writer thread); inside simulate_s, physics_s is the solver's own
    time (``PairedSimulation.time_physics``) over simulated_pair_steps (worlds x control steps,
    steps past an attempt's end and idle worlds at the job's end included); attempt_pair_steps
    counts the steps the attempts themselves ran, to their clip's end or until they left the
    reference. ``on_step``, if given, is called with the simulation after every control step (a
    profiler's step, solver statistics).
    ``check_every``: control steps between the checks for attempts that are over (None: every step
    on the CPU, ``STOP_CHECK_STEPS`` on a GPU); not part of the job, which it leaves the same.
    ``check_lead``: control steps before each check at which the check's view of which attempts
    left their reference is copied to the host, without waiting, so that on a GPU the check need
    not wait for the steps queued since (None: ``STOP_CHECK_LEAD_STEPS`` on a GPU, at most
    ``check_every`` - 1, and 0 on the CPU, where a check reads at once); a failure in those last
    steps is then seen at the following check. Below ``check_every``; a resumed job keeps both
    values it began with, which its schedule depends on."""
    config.check()
    if num_worlds < 1 or action_noise < 0:
        raise ValueError(f"--num-worlds must be at least 1 and --action-noise non-negative, got {num_worlds}, {action_noise}")
    if check_every is not None and check_every < 1:
        raise ValueError(f"check_every must be at least 1, got {check_every}")
    if check_lead is not None and (check_lead < 0 or (check_every is not None and check_lead >= check_every)):
        raise ValueError(f"check_lead must be non-negative and below check_every, got {check_lead} and {check_every}")
    saved = read_checkpoint(checkpoint)  # refuses a file of another format with a clear error
    # "exploration": how attempts draw their noise; datasets of the earlier per-chunk draws are another job.
    job = {"job": dataclasses.asdict(config), "tracker_source": "rl", "action_noise": action_noise, "num_worlds": num_worlds,
           "exploration": "per-attempt", "fps": clips[0].fps if clips else 30.0, **({"staggered_starts": True} if staggered_starts else {})}  # fmt: skip
    if world_size > 1:
        job["partition"] = {"rank": rank, "world_size": world_size}
        clips, out = clips[rank::world_size], Path(out) / RANK_FOLDER.format(rank)
    writer = DemoWriter(out, job, rl_tracker_identity(checkpoint), [clip.name for clip in clips], config.shard_steps)
    done, done_steps = writer.attempts_done(), writer.attempt_steps_done()
    starts = [[start_frame(clip, a, config, staggered_starts) for a in range(config.attempts)] for clip in clips]
    # Long attempts first would leave the job's end to them alone; short ones first leave it to
    # the longest, which also end together. The order is fixed by the clips alone.
    attempts = sorted(((c, a) for c in range(len(clips)) for a in range(config.attempts)),
                      key=lambda pair: (clips[pair[0]].num_frames - starts[pair[0]][pair[1]], pair))  # fmt: skip
    # A resumed job keeps the done attempts in the queue, with the steps they ran, so that the
    # attempts left go into the worlds the uninterrupted run gave them (see _RefillingRollout);
    # done attempts of a dataset that did not record their steps are left out.
    queue = [
        _Attempt(c, a, key, starts[c][a], clips[c].num_frames - 1 - starts[c][a], config.seed * 1_000_003 + order, done_steps.get(key))
        for order, (c, a) in enumerate(attempts)
        if (key := f"{clips[c].name}#{a}") not in done or key in done_steps
    ]  # fmt: skip
    if all(attempt.replayed_steps is not None for attempt in queue):
        writer.close()
        return writer
    timings = {} if timings is None else timings
    for key in ("setup_s", "simulate_s", "physics_s", "to_host_s", "writer_wait_s", "simulated_pair_steps", "attempt_pair_steps"):
        timings.setdefault(key, 0.0)
    setup_start = time.perf_counter()
    # Sized by the whole job, not what is left of it: a rerun then steps its attempts in batches of
    # the same size, and the policy's matrix products round as they did in the uninterrupted run.
    worlds = min(num_worlds, len(attempts))
    loaded = load_tracker(checkpoint, clips, worlds, device, random_start=False, hard_motion_sampling=False)
    std = learned_action_std(saved, loaded.env.device)
    if check_every is None:
        # On a GPU a check drains the device's queue of launches; on the CPU it costs next to
        # nothing beside a step, and an attempt over its end idles until the next one. A resumed
        # job keeps the interval it began with, which its schedule depends on.
        check_every = writer.manifest.get("schedule", {}).get("check_every") or (1 if loaded.env.device.type == "cpu" else STOP_CHECK_STEPS)
    if check_lead is None:
        schedule = writer.manifest.get("schedule", {})
        if "check_lead" in schedule or "check_every" in schedule:  # datasets from before check_lead read at the check
            check_lead = schedule.get("check_lead", 0)
        else:
            check_lead = 0 if loaded.env.device.type == "cpu" else min(STOP_CHECK_LEAD_STEPS, check_every - 1)
    if check_lead >= check_every:
        raise ValueError(f"check_lead ({check_lead}) must be below check_every ({check_every})")
    writer.record("schedule", {"check_every": check_every, "check_lead": check_lead})
    rollout = _RefillingRollout(loaded.env, loaded.vec_env, loaded.actor, std, clips, action_noise, config.threshold_m, timings, on_step, check_every, check_lead)
    timings["setup_s"] += time.perf_counter() - setup_start

    writer_failed = []

    def keep(attempt: _Attempt, recorded: dict[str, np.ndarray]) -> None:
        if writer_failed:  # what is written stays a prefix of the queue, as a rerun expects
            return
        try:
            items = _kept_items(clips[attempt.clip], attempt.attempt, attempt.first_frame, recorded, config)
            steps = _steps_run(recorded["distance"], config.threshold_m)
            writer.add_attempt(attempt.key, items, steps=steps)
        except BaseException:
            writer_failed.append(attempt.key)
            raise
        if progress is not None:
            progress(attempt.key, len(items), steps)

    # One writer thread: attempts are cut, checked, hashed and written while the device steps on.
    # They are handed over in the queue's order, so the shards are those of a job without the
    # thread; at most ``worlds`` wait for it. Attempts that end before an earlier one still running
    # wait in ``finished`` (host memory: their own rows).
    with ThreadPoolExecutor(max_workers=1) as background:
        writing: deque = deque()

        def collect(limit: int) -> None:
            wait_start = time.perf_counter()
            while writing and (writing[0].done() or len(writing) > limit):
                writing.popleft().result()  # raises what the writer raised
            timings["writer_wait_s"] += time.perf_counter() - wait_start

        finished: dict[int, tuple[_Attempt, dict[str, np.ndarray]]] = {}
        handed, pending = 0, sum(attempt.replayed_steps is None for attempt in queue)
        for order, attempt, recorded in rollout.run(queue):
            finished[order] = (attempt, recorded)
            while handed in finished and (stop_after_attempts is None or handed < stop_after_attempts):
                writing.append(background.submit(keep, *finished.pop(handed)))
                handed += 1
                collect(worlds)
            if stop_after_attempts is not None and handed >= stop_after_attempts:
                break
        collect(0)
    if handed == pending:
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
"""control steps between the checks for attempts that are over on a GPU (each check waits for the device)"""
STOP_CHECK_LEAD_STEPS = 2
"""control steps before a GPU check at which its copy of the failures starts. On an H200 (1,000
clips x 10 attempts kept whole, 4096 worlds, benchmarks/results/h200_demo_scale_1000_keepall_lead*.json)
the job took 51.8 s with 2 against 55.9 s reading at the check: the checks' waits fell from 7.1 to
2.1 s, the simulation's own time rose by 3.8 s"""


@dataclasses.dataclass(frozen=True)
class _Attempt:
    clip: int
    attempt: int
    key: str
    first_frame: int
    steps: int
    """control steps from the start frame to the clip's last frame"""
    seed: int
    """of the attempt's own noise generator"""
    replayed_steps: int | None = None
    """for an attempt already in the dataset: the control steps it ran (``_steps_run``); it is
    not simulated again, its world is only held as long as it was"""


def _steps_run(distance: np.ndarray, threshold_m: float) -> int:
    """The control steps an attempt ran before it was over: to the step after which a partner was
    first off the reference (``distance`` (T + 1, H) m, as recorded), or all T."""
    off = (distance[1:] >= threshold_m).any(-1)
    return int(off.argmax()) + 1 if off.any() else distance.shape[0] - 1


class _RefillingRollout:
    """The tracker stepping every world at once, each world's attempt replaced by the next one of
    the queue at the first check after it is over. What a world records goes into its row of
    device buffers (W, steps, ...) at the attempt's own step, so a check copies the rows of the
    attempts that are over to the host in one transfer per array."""

    def __init__(self, env, vec_env, actor, std, clips, action_noise, threshold_m, timings, on_step, check_every: int, check_lead: int = 0):
        self.env, self.vec_env, self.actor, self.std, self.clips = env, vec_env, actor, std, clips
        self.action_noise, self.threshold_m, self.timings, self.on_step = action_noise, threshold_m, timings, on_step
        self.check_every, self.check_lead = check_every, check_lead
        self.success_bodies = device_indices(tuple(SUCCESS_BODIES), env.device)

    @torch.inference_mode()
    def run(self, queue: list[_Attempt]):
        """Yield (place among the attempts of ``queue`` to simulate, attempt, recorded arrays) as
        attempts end, in any order. Arrays [i] belong to frame first_frame + i: the states before
        each step, its PD targets and contact forces (T, H, ...), and the distance to the
        reference (T + 1, H), T the steps the attempt ran before it was over. Attempts with
        ``replayed_steps`` only hold a world for as long as they ran."""
        env, sim, device = self.env, self.env.sim, self.env.device
        worlds = env.num_worlds
        self.simulate_start = time.perf_counter()
        # One slot past the longest attempt: where steps past an attempt's end (until the next
        # check) write, never read.
        self.horizon = max(attempt.steps for attempt in queue if attempt.replayed_steps is None) + 1
        self.noise = torch.zeros(worlds, self.horizon, 2, self.std.shape[-1], device=device)  # each attempt's own draws
        self.buffers: dict[str, torch.Tensor] = {}  # (W, horizon, ...) per recorded array, made at the first step
        self.distance = torch.zeros(worlds, self.horizon + 1, 2, device=device)
        self.attempt_step = torch.zeros(worlds, dtype=torch.long, device=device)
        self.world_ids = torch.arange(worlds, device=device)
        self.left_reference = torch.zeros(worlds, dtype=torch.bool, device=device)
        # The physics totals are kept up to date at every check, so that a job killed on its way
        # (a benchmark's time limit) has reported its solver time so far.
        self.physics_before = self.timings["physics_s"], self.timings["simulated_pair_steps"]
        with sim.time_physics() as timer:
            try:
                yield from self._run(queue, timer)
            finally:  # also when the consumer stops early (the generator is closed at a yield)
                if device.type == "cuda":
                    torch.cuda.synchronize(device)
                if self.simulate_start is not None:
                    self.timings["simulate_s"] += time.perf_counter() - self.simulate_start
                self._report_physics(timer, timer.seconds())

    def _report_physics(self, timer, seconds: float) -> None:
        physics_s, pair_steps = self.physics_before
        self.timings["physics_s"] = physics_s + seconds
        self.timings["simulated_pair_steps"] = pair_steps + timer.folded_steps * self.env.num_worlds

    def _run(self, queue: list[_Attempt], timer):
        """The control steps and checks of ``run``; ``timer`` is the simulation's physics timer.

        An attempt's result depends on the world it runs in at float rounding (about 1e-7 after a
        step; the simulation rounds by world index), so a resumed job replays the uninterrupted
        run's schedule: an attempt already written holds a world for the steps it ran, as it did
        then, and the attempts left go into the worlds they went into then, bit for bit the same.
        Its world is not simulated for it (the world steps whatever it held, which no other world
        feels), and steps where no world holds an attempt to simulate are skipped."""
        worlds = self.env.num_worlds
        holding: list[tuple[int, _Attempt, int] | None] = [None] * worlds  # (place to yield, attempt, global step it began)
        clip_end = np.full(worlds, -1)  # the global step at which each world's attempt reaches its clip's end (-1: none)
        places = np.cumsum([attempt.replayed_steps is None for attempt in queue]) - 1
        simulated = np.zeros(worlds, dtype=bool)  # the world holds an attempt to simulate
        next_in_queue, step = 0, 0
        handing: list[tuple[int, _Attempt]] = []  # (place to yield, attempt) of the rows being copied to the host
        transfer = None
        snapshot = None  # (host copy of left_reference, its copy's event) taken check_lead steps before the next check
        while True:
            if self.check_lead and (step + self.check_lead) % self.check_every == 0 and simulated.any():
                snapshot = self._left_reference_to_host()
            if step % self.check_every == 0 or (clip_end <= step).all():
                # A check: the attempts that are over leave their worlds, the next ones start there.
                copy_start = time.perf_counter()
                self.timings["simulate_s"] += copy_start - self.simulate_start
                # Which worlds left their reference: read here (a wait for the device; none to wait
                # for while only written attempts hold worlds), or the snapshot taken check_lead
                # steps ago (a wait only for the steps before it). A check that all worlds' clip
                # ends brought forward needs neither: every simulated attempt is over.
                if not simulated.any() or step % self.check_every != 0:
                    left = np.zeros(worlds, dtype=bool)
                elif self.check_lead == 0:
                    left = self.left_reference.cpu().numpy()
                    self._report_physics(timer, timer.seconds())  # the device has caught up: no wait
                else:
                    left = self._read_snapshot(snapshot, worlds)
                    self._report_physics(timer, timer.finished_seconds())
                snapshot = None
                ended = [w for w, held in enumerate(holding) if simulated[w] and (clip_end[w] <= step or left[w])]
                replayed = [w for w, held in enumerate(holding) if held is not None and not simulated[w] and step - held[2] >= self._steps_held(held[1])]
                lengths = [min(step - holding[w][2], holding[w][1].steps) for w in ended]
                self.timings["attempt_pair_steps"] += sum(lengths)
                transfer = self._copy_to_host(ended, lengths)
                handing = [holding[w][:2] for w in ended]
                self.timings["to_host_s"] += time.perf_counter() - copy_start
                self.simulate_start = time.perf_counter()
                for w in replayed + ended:
                    holding[w], clip_end[w], simulated[w] = None, -1, False
                idle = [w for w, held in enumerate(holding) if held is None]
                refill = idle[: len(queue) - next_in_queue]
                for w in refill:
                    holding[w] = (places[next_in_queue], queue[next_in_queue], step)
                    clip_end[w] = step + queue[next_in_queue].steps
                    simulated[w] = queue[next_in_queue].replayed_steps is None
                    next_in_queue += 1
                if not simulated.any() and next_in_queue == len(queue):
                    yield from self._hand_over(handing, transfer)
                    return
                started = [w for w in refill if simulated[w]]
                if started:
                    self._start(started, [holding[w][1] for w in started])
            if simulated.any():
                self._step()
            if handing:  # after the step is launched: on a GPU the copy completes beside it
                yield from self._hand_over(handing, transfer)
                handing, transfer = [], None
            step += 1

    def _steps_held(self, attempt: _Attempt) -> int:
        """How long a written attempt held its world before the check that ended it was due: to
        its clip's end, or past the step after which a partner left the reference by the
        ``check_lead`` steps a check's view of the failures lags behind it."""
        if attempt.replayed_steps >= attempt.steps:
            return attempt.steps
        return min(attempt.steps, attempt.replayed_steps + self.check_lead)

    def _to_device(self, values: list, dtype: torch.dtype = torch.long) -> torch.Tensor:
        """Host numbers onto the device without waiting for it: a copy from pageable memory waits
        for the device's queue, one from pinned memory is queued like a launch."""
        host = torch.tensor(values, dtype=dtype)
        if self.env.device.type != "cuda":
            return host
        return host.pin_memory().to(self.env.device, non_blocking=True)

    def _left_reference_to_host(self):
        """Start copying which worlds left their reference to the host: (host tensor, event or None)."""
        if self.env.device.type != "cuda":
            return self.left_reference.clone(), None
        host = torch.empty(self.left_reference.shape, dtype=torch.bool, pin_memory=True)
        host.copy_(self.left_reference, non_blocking=True)
        event = torch.cuda.Event()
        event.record()
        return host, event

    @staticmethod
    def _read_snapshot(snapshot, worlds: int) -> np.ndarray:
        if snapshot is None:  # no world held an attempt to simulate when it was due
            return np.zeros(worlds, dtype=bool)
        host, event = snapshot
        if event is not None:
            event.synchronize()
        return host.numpy().copy()

    def _start(self, worlds: list[int], attempts: list[_Attempt]) -> None:
        env, device = self.env, self.env.device
        ids = self._to_device(worlds)
        mask = torch.zeros(env.num_worlds, dtype=torch.bool, device=device)
        mask[ids] = True
        clip_ids = env.clip_ids.clone()
        clip_ids[ids] = self._to_device([a.clip for a in attempts])
        times = env.clip_time.clone()
        times[ids] = self._to_device([a.first_frame / self.clips[a.clip].fps for a in attempts], dtype=times.dtype)
        self.obs = env.start_clips(clip_ids, times, world_mask=mask)
        for world, attempt in zip(worlds, attempts):  # one draw per attempt: its noise does not depend on its world
            generator = torch.Generator(device=device).manual_seed(attempt.seed)
            self.noise[world, : attempt.steps] = torch.randn((attempt.steps, *self.noise.shape[2:]), generator=generator, device=device)
        self.attempt_step[ids] = 0
        self.left_reference[ids] = False
        self.distance[ids, 0] = 0.0  # the attempt starts on its reference

    def _record(self, name: str, value: torch.Tensor, slot: torch.Tensor) -> None:
        if name not in self.buffers:
            self.buffers[name] = torch.zeros((self.env.num_worlds, self.horizon, *value.shape[1:]), dtype=value.dtype, device=value.device)
        self.buffers[name][self.world_ids, slot] = value

    def _step(self) -> None:
        env, sim = self.env, self.env.sim
        slot = self.attempt_step.clamp(max=self.horizon - 1)
        state = {"root_pos_w": sim.root_pos_w, "root_quat_w": sim.root_quat_w, "root_lin_vel_w": sim.body_lin_vel_w[:, :, 0],
                 "root_ang_vel_w": sim.body_ang_vel_w[:, :, 0], "joint_angles": sim.joint_angles, "joint_velocities": sim.joint_velocities}  # fmt: skip
        for name, value in state.items():
            self._record(name, value, slot)
        mean = self.actor(self.vec_env.flatten_observations(self.obs)).view(env.num_worlds, 2, -1)
        env.advance(mean + self.action_noise * self.std * self.noise[self.world_ids, slot])  # the job scores itself: no rewards or terminations
        self.obs = env.observations()
        self._record("pd_targets", sim.pd_target, slot)
        # Forces are kept on the device in their stored precision.
        for name in CONTACT_ARRAYS:
            self._record(name, getattr(sim, name).clamp(-FORCE_LIMIT_N, FORCE_LIMIT_N).half(), slot)
        error = (sim.body_pos_w - env.reference(0).body_pos_w)[:, :, self.success_bodies].norm(dim=-1).mean(-1)
        self.distance[self.world_ids, slot + 1] = error
        self.left_reference |= (error >= self.threshold_m).any(-1)
        self.attempt_step += 1
        if self.on_step is not None:
            self.on_step(sim)

    def _copy_to_host(self, worlds: list[int], lengths: list[int]):
        """Start copying the recorded rows of the attempts in ``worlds``, which ran ``lengths``
        steps, to the host: (host arrays by name, the copy's event or None, ``lengths``). On a GPU the rows are
        gathered and copied into pinned memory without waiting, in stream order before the steps
        that overwrite them, and ``_hand_over`` waits for the copy."""
        if not worlds:
            return None
        device = self.env.device
        ids = self._to_device(worlds)
        longest = max(lengths)
        rows = {name: values[ids, :longest] for name, values in self.buffers.items()}
        rows["distance"] = self.distance[ids, : longest + 1]
        if device.type != "cuda":
            return {name: values.numpy() for name, values in rows.items()}, None, lengths
        host = {name: torch.empty(values.shape, dtype=values.dtype, pin_memory=True) for name, values in rows.items()}
        for name, values in rows.items():
            host[name].copy_(values, non_blocking=True)
        event = torch.cuda.Event()
        event.record()
        return host, event, lengths

    def _hand_over(self, handing: list[tuple[int, _Attempt]], transfer):
        """Yield (place, attempt, recorded arrays) of the attempts whose rows ``transfer`` copies."""
        if not handing:
            return
        wait_start = time.perf_counter()
        self.timings["simulate_s"] += wait_start - self.simulate_start
        host, event, lengths = transfer
        if event is not None:
            event.synchronize()
        rows = {name: values if isinstance(values, np.ndarray) else values.numpy() for name, values in host.items()}
        # Copies: an attempt waiting to be written keeps its own rows, not the whole batch's.
        recorded = [{name: values[i, : length + (name == "distance")].copy() for name, values in rows.items()} for i, length in enumerate(lengths)]
        self.timings["to_host_s"] += time.perf_counter() - wait_start
        self.simulate_start = None  # handing over: the writer's time is not the simulation's
        for (order, attempt), arrays in zip(handing, recorded):
            yield order, attempt, arrays
        self.simulate_start = time.perf_counter()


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
