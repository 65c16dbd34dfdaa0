"""The demonstration dataset: shards round-trip, a resumed writer reproduces an uninterrupted one,
a damaged shard is found and rewritten, and a folder of another config is refused."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from reaction.demos import DemoDataError, DemoDataset, DemoItem, DemoWriter
from reaction.demos.dataset import CONTACT_ARRAYS, REFERENCE_FRAME, STATE_ARRAYS, STEP_ARRAYS

CONFIG = {"attempts": 2, "min_window_s": 2.0}
HUMANOID_WEIGHT_N = 640.0  # the default humanoid's mass (65.2 kg) times g


def _assert_contact_forces_are_physical(items: list[dict]) -> None:
    """Recorded items' contact forces: stored in float16, the ground carries each humanoid's weight
    on average, and the partners' forces on each other cancel (third law). The forces are the last
    substep's, which swing between 0 and 2.5 times the weight in the first steps after a reset (the
    feet settle), so the weight is checked over every item's steps after the first 0.1 s."""
    settled = []
    for arrays in items:
        for name in CONTACT_ARRAYS:
            assert arrays[name].dtype == np.float16 and arrays[name].shape == (arrays["joint_angles"].shape[0], 2, 24, 3)
        settled.append(arrays["ground_force_w"][3:, :, :, 2].astype(np.float64).sum(-1))  # (T - 3, H) N
        partner = arrays["partner_force_w"].astype(np.float64)
        assert np.abs(partner.sum((1, 2))).max() <= 1.0 + 2e-3 * np.abs(partner).max()
    support = np.concatenate(settled).mean(0)  # (H,) N
    assert (np.abs(support / HUMANOID_WEIGHT_N - 1.0) < 0.35).all(), support


def _items(count: int = 7) -> list[DemoItem]:
    rng = np.random.default_rng(0)
    items = []
    for i in range(count):
        steps = 5 + 3 * i
        arrays = {name: rng.normal(size=(steps, 2, *tail)).astype(dtype) for name, (tail, dtype) in STEP_ARRAYS.items()}
        arrays[REFERENCE_FRAME] = np.arange(steps, dtype=np.int32) + 10 * i
        items.append(DemoItem(clip=f"clip{i % 3}", attempt=i // 3, start_frame=10 * i, arrays=arrays, quality={"mean_error_m": 0.01 * i}))
    return items


def _write(folder, items, shard_steps=20, stop_after=None) -> DemoWriter:
    writer = DemoWriter(folder, CONFIG, tracker="sha256:abc", clips=["clip0", "clip1", "clip2"], shard_steps=shard_steps)
    done = writer.done()
    for n, item in enumerate(i for i in items if i.key not in done):
        if stop_after is not None and n == stop_after:
            return writer  # killed: the buffer is lost, written shards stay
        writer.add(item)
    writer.close()
    return writer


def _checksums(folder) -> list[str]:
    return [shard["sha256"] for shard in json.loads((folder / "manifest.json").read_text())["shards"]]


def test_items_round_trip_and_transitions_pair_consecutive_steps(tmp_path):
    items = _items()
    _write(tmp_path / "demos", items)
    dataset = DemoDataset(tmp_path / "demos")
    assert dataset.verify() == [] and dataset.steps == sum(i.steps for i in items)
    read = list(dataset.items())
    assert [record["key"] for record, _ in read] == [i.key for i in items]
    for (record, arrays), item in zip(read, items):
        for name in (*STEP_ARRAYS, REFERENCE_FRAME):
            assert np.array_equal(arrays[name], item.arrays[name])
    batch = dataset.transitions(64, np.random.default_rng(1))
    assert batch["joint_angles"].shape == (64, 2, 69) and batch["next_pd_targets"].shape == (64, 2, 69)
    # Every pair is two consecutive steps of one item.
    rows = {tuple(item.arrays["joint_angles"][t, 0, :3]): (k, t) for k, item in enumerate(items) for t in range(item.steps)}
    for now, after in zip(batch["joint_angles"], batch["next_joint_angles"]):
        (k, t), (k2, t2) = rows[tuple(now[0, :3])], rows[tuple(after[0, :3])]
        assert k == k2 and t2 == t + 1


@pytest.mark.parametrize("kill_after", [1, 2, 3, 4, 6])
def test_a_killed_and_resumed_writer_gives_the_same_shards(tmp_path, kill_after):
    items = _items()
    _write(tmp_path / "whole", items)
    _write(tmp_path / "resumed", items, stop_after=kill_after)
    (tmp_path / "resumed" / ".shard_00009.half").mkdir(parents=True)  # a shard being written when the job died
    _write(tmp_path / "resumed", items)
    assert _checksums(tmp_path / "resumed") == _checksums(tmp_path / "whole")
    assert not list((tmp_path / "resumed").glob(".shard_*"))


def test_the_manifest_on_disk_is_the_writers_after_every_shard_and_every_attempt_without_items(tmp_path):
    """The manifest is rewritten from cached shard lines: what is on disk must still be the
    writer's whole manifest, also once an attempt that kept nothing is added to the last shard."""
    writer = DemoWriter(tmp_path / "demos", CONFIG, tracker="sha256:abc", clips=["clip0", "clip1", "clip2"], shard_steps=20)

    def on_disk() -> dict:
        return json.loads((tmp_path / "demos" / "manifest.json").read_text())

    for n, item in enumerate(_items()):
        writer.add_attempt(f"attempt{n}", [item], steps=item.steps)
        if writer.manifest["shards"]:
            assert on_disk() == writer.manifest
    writer.close()
    writer.add_attempt("failed", [], steps=3)  # kept nothing: recorded with the last shard
    writer.close()
    assert on_disk() == writer.manifest and "failed" in on_disk()["shards"][-1]["attempts"]
    assert len(on_disk()["shards"]) >= 3 and DemoDataset(tmp_path / "demos").verify() == []


def test_a_damaged_shard_is_found_and_rewritten_on_resume(tmp_path):
    items = _items()
    _write(tmp_path / "demos", items)
    expected = _checksums(tmp_path / "demos")
    damaged = tmp_path / "demos" / "shard_00001" / "joint_angles.npy"
    damaged.write_bytes(damaged.read_bytes()[:100])  # truncated
    assert DemoDataset(tmp_path / "demos").verify() == ["shard_00001: checksum mismatch (truncated or changed)"]
    writer = _write(tmp_path / "demos", items)
    assert writer.dropped == ["shard_00001"]
    assert DemoDataset(tmp_path / "demos").verify() == []
    assert sorted(_checksums(tmp_path / "demos")) == sorted(expected)


def test_a_folder_of_another_config_or_tracker_is_refused(tmp_path):
    _write(tmp_path / "demos", _items(3))
    with pytest.raises(DemoDataError, match="another config"):
        DemoWriter(tmp_path / "demos", {**CONFIG, "attempts": 10}, tracker="sha256:abc", clips=["clip0", "clip1", "clip2"], shard_steps=20)
    with pytest.raises(DemoDataError, match="another tracker"):
        DemoWriter(tmp_path / "demos", CONFIG, tracker="sha256:other", clips=["clip0", "clip1", "clip2"], shard_steps=20)
    bad = _items(1)[0]
    bad.arrays["pd_targets"] = bad.arrays["pd_targets"][:, :, :10]
    with pytest.raises(DemoDataError, match="pd_targets"):
        DemoWriter(tmp_path / "other", CONFIG, tracker="t", clips=[]).add(bad)
    assert not (tmp_path / "other").exists()


def test_a_dataset_of_format_1_is_read_without_contact_forces_but_never_resumed(tmp_path):
    items = _items(3)
    for item in items:
        for name in CONTACT_ARRAYS:
            del item.arrays[name]
    folder = tmp_path / "v1"
    for index, item in enumerate(items):  # what a writer of format 1 left: no force arrays
        shard = folder / f"shard_{index:05d}"
        shard.mkdir(parents=True)
        for name, values in item.arrays.items():
            np.save(shard / f"{name}.npy", values)
    manifest = {"format": "physreaction-demos-1", "config": CONFIG, "tracker": "sha256:abc", "clips": ["clip0", "clip1", "clip2"], "shard_steps": 20,
                "shards": [{"name": f"shard_{i:05d}", "index": i, "steps": item.steps, "sha256": "", "attempts": [],
                            "items": [{"key": item.key, "clip": item.clip, "attempt": item.attempt, "start_frame": item.start_frame, "offset": 0,
                                       "steps": item.steps, "quality": {}}]} for i, item in enumerate(items)]}  # fmt: skip
    (folder / "manifest.json").write_text(json.dumps(manifest))
    dataset = DemoDataset(folder)
    assert not dataset.has_contact_forces and "ground_force_w" not in dataset.step_arrays
    batch = dataset.transitions(8, np.random.default_rng(0))
    assert batch["next_joint_angles"].shape == (8, 2, 69) and "partner_force_w" not in batch
    with pytest.raises(DemoDataError, match="format 'physreaction-demos-1'.*new output folder"):
        DemoWriter(folder, CONFIG, tracker="sha256:abc", clips=["clip0", "clip1", "clip2"], shard_steps=20)


def test_demos_info_reports_the_dataset_and_fails_on_a_damaged_shard(tmp_path, capsys):
    from tools.cli import main

    _write(tmp_path / "demos", _items())
    assert main(["demos", "info", str(tmp_path / "demos")]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["clips"]["clip0"]["items"] == 3 and summary["steps"] == sum(i.steps for i in _items())
    assert summary["contact_forces"] and summary["clips"]["clip0"]["partner_contact_share"] == 1.0  # random forces of ~1.7 N norm
    (tmp_path / "demos" / "shard_00000" / "pd_targets.npy").write_bytes(b"")
    assert main(["demos", "info", str(tmp_path / "demos")]) == 1
    assert "shard_00000" in capsys.readouterr().err
    assert main(["demos", "info", str(tmp_path)]) == 1  # no manifest: not a dataset


@pytest.fixture(scope="module")
def short_clips():
    import dataclasses

    from reaction.motion.procedural import builtin_clips

    keys = ("root_pos_w", "root_quat_w", "joint_angles", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w", "joint_velocities", "foot_contact")
    return [dataclasses.replace(c, **{k: getattr(c, k)[:, :10] for k in keys}) for c in builtin_clips(["wave_and_wave_back", "high_five"])]


def _generate(out, clips, **kwargs):
    from tasks.tracking.demos import DemoJobConfig, generate_demos
    from tasks.tracking.sampling import SamplingTrackerConfig

    config = DemoJobConfig(attempts=2, min_window_s=0.1, margin_s=0.0, shard_steps=20)
    return generate_demos(clips, out, config, SamplingTrackerConfig(samples=8, elites=2), threads=1, **kwargs)


ROOT = Path(__file__).resolve().parents[1]


def _cli_job(tmp_path, clips, out, attempts: int) -> list[str]:
    """The `demos generate` command line of _generate's config (attempts aside), on the clips
    written to files: what the subprocess tests run."""
    folder = tmp_path / "clips"
    for clip in clips:
        clip.save(folder / f"{clip.name}.npz")
    return [sys.executable, "-m", "tools.cli", "demos", "generate", "--motions", str(folder), "--out", str(out), "--samples", "8",
            "--sampling.elites", "2", "--threads", "1", "--job.attempts", str(attempts), "--job.min-window-s", "0.1", "--job.margin-s", "0",
            "--job.shard-steps", "20"]  # fmt: skip


def test_generated_demos_replay_exactly_and_a_killed_job_resumes_to_the_same_shards(tmp_path, short_clips):
    from tasks.tracking.demos import DemoJobConfig, kept_window
    from tasks.tracking.sampling import SamplingTracker, SamplingTrackerConfig

    reported = []  # what the progress bar is fed: attempt, items kept, control steps searched
    _generate(tmp_path / "whole", short_clips, progress=lambda key, items, steps: reported.append((key, items, steps)))
    dataset = DemoDataset(tmp_path / "whole")
    records = list(dataset.items())
    assert len(records) == 4 and dataset.verify() == []  # 2 clips x 2 attempts, each tracked to its end here
    assert reported == [(f"{clip.name}#{attempt}", 1, clip.num_frames - 1) for clip in short_clips for attempt in (0, 1)]
    # A demo replays exactly: its actions from its first state give its states.
    tracker = SamplingTracker(SamplingTrackerConfig(samples=8, elites=2), threads=1)
    record, arrays = records[0]
    _assert_contact_forces_are_physical([arrays for _, arrays in records])
    first = tracker.engine.initial_state(**{k: np.asarray(arrays[k][0], np.float64) for k in STATE_ARRAYS})
    _, physics, _ = tracker.engine.advance(first, np.asarray(arrays["pd_targets"], np.float64)[None, :-1])
    replayed = tracker.engine.coordinates(physics[0])
    assert np.allclose(replayed.joint_angles, arrays["joint_angles"][1:], atol=1e-5)
    assert np.allclose(replayed.root_pos_w, arrays["root_pos_w"][1:], atol=1e-5)
    tracker.close()
    # Killed after 1 and after 3 attempts, then rerun: the same shards. So are those of attempts
    # searched three at a time (finishing out of order), killed or not.
    for kill in (1, 3):
        _generate(tmp_path / f"killed{kill}", short_clips, stop_after_attempts=kill)
        _generate(tmp_path / f"killed{kill}", short_clips)
        assert _checksums(tmp_path / f"killed{kill}") == _checksums(tmp_path / "whole")
    _generate(tmp_path / "batched", short_clips, clips_at_once=3, stop_after_attempts=1)
    _generate(tmp_path / "batched", short_clips, clips_at_once=3)
    assert _checksums(tmp_path / "batched") == _checksums(tmp_path / "whole")
    # Kept windows never include a frame past the threshold, and end before the failure.
    config = DemoJobConfig(threshold_m=0.5, min_window_s=1.0, margin_s=0.5)
    distance = np.zeros((100, 2))
    distance[70:, 1] = 0.6
    assert kept_window(distance, 30.0, config) == (0, 55)
    assert kept_window(distance[:40].copy(), 30.0, config) == (0, 39)
    distance[20:, 0] = 0.7
    assert kept_window(distance, 30.0, config) is None


def test_two_ranks_in_two_processes_merge_into_the_one_process_dataset(tmp_path, short_clips):
    from tools.cli import main

    out = tmp_path / "ranks"
    command = [*_cli_job(tmp_path, short_clips, out, attempts=2), "--world-size", "2"]
    processes = [subprocess.Popen([*command, "--rank", str(rank)], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) for rank in (0, 1)]
    for process in processes:
        assert process.wait(timeout=600) == 0, process.stderr.read().decode()[-2000:]
    assert main(["demos", "merge", str(out)]) == 0
    # The same clips, attempts and steps as one process over all clips, and the same arrays.
    _generate(tmp_path / "single", sorted(short_clips, key=lambda c: c.name))
    merged, single = DemoDataset(out), DemoDataset(tmp_path / "single")
    assert merged.verify() == [] and sorted(merged.manifest["clips"]) == sorted(single.manifest["clips"])

    def items(dataset):
        return {(r["clip"], r["attempt"], r["start_frame"], r["steps"]): a for r, a in dataset.items()}

    merged_items, single_items = items(merged), items(single)
    assert sorted(merged_items) == sorted(single_items)
    for key, arrays in single_items.items():
        assert all(np.array_equal(arrays[name], merged_items[key][name]) for name in arrays), key
    (out / "rank_001" / "manifest.json").unlink()
    assert main(["demos", "merge", str(out)]) == 1  # a missing rank is refused


def test_rl_tracker_demos_are_batched_and_a_killed_job_resumes_to_the_same_shards(tmp_path, short_clips):

    from tasks.tracking.demos import DemoJobConfig
    from tasks.tracking.rl_demos import generate_demos_rl

    checkpoint = ROOT / "assets" / "tracker" / "in_progress" / "tracker.pt"
    config = DemoJobConfig(attempts=2, min_window_s=0.1, margin_s=0.0, shard_steps=20)

    def run(out, **kwargs):
        return generate_demos_rl(short_clips, out, config, checkpoint, "cpu", num_worlds=3, **kwargs)

    timings: dict[str, float] = {}
    during: list[tuple[float, float]] = []  # the physics totals as the job runs (a killed job's last report)
    reported: dict[str, int] = {}  # each attempt's control steps, as the progress bar is fed them
    writer = run(tmp_path / "whole", timings=timings, on_step=lambda sim: during.append((timings["physics_s"], timings["simulated_pair_steps"])),
                 progress=lambda key, items, steps: reported.__setitem__(key, steps))  # fmt: skip
    # The solver's own time is part of the simulate loop's; 4 attempts in chunks of 3 worlds.
    assert 0 < timings["physics_s"] < timings["simulate_s"]
    assert timings["simulated_pair_steps"] > 0 and timings["simulated_pair_steps"] % 3 == 0
    assert 0 < during[len(during) // 2][0] < timings["physics_s"] and during == sorted(during)
    assert during[len(during) // 2][1] == 3 * (len(during) // 2)  # the steps before that step's check
    dataset = DemoDataset(tmp_path / "whole")
    assert dataset.manifest["tracker"].startswith("rl:") and dataset.verify() == []
    assert reported == writer.attempt_steps_done() and len(reported) == 4
    records = list(dataset.items())
    assert {(r["clip"], r["attempt"]) for r, _ in records} <= {(c.name, a) for c in short_clips for a in (0, 1)} and records
    # Attempts of one clip differ by the exploration noise.
    by_attempt = {(r["clip"], r["attempt"]): a for r, a in records}
    clip = short_clips[0].name
    assert (clip, 0) in by_attempt and (clip, 1) in by_attempt, sorted(by_attempt)
    assert not np.array_equal(by_attempt[(clip, 0)]["pd_targets"], by_attempt[(clip, 1)]["pd_targets"])
    _assert_contact_forces_are_physical(list(by_attempt.values()))
    run(tmp_path / "killed", stop_after_attempts=2)  # 4 attempts in 3 worlds: killed after two were written
    run(tmp_path / "killed")
    assert _checksums(tmp_path / "killed") == _checksums(tmp_path / "whole")
    with pytest.raises(ValueError, match="not a readable tracker checkpoint"):
        (tmp_path / "random.pt").write_bytes(b"\x00" * 100)
        generate_demos_rl(short_clips, tmp_path / "bad", config, tmp_path / "random.pt")
    assert not (tmp_path / "bad").exists()


@pytest.mark.parametrize(("schedule", "threshold_m", "kill_after"), [({}, 0.03, 5), ({"check_every": 4, "check_lead": 3}, 0.06, 4)], ids=["every_step", "lead_snapshot"])
def test_a_resumed_rl_job_replays_the_schedule_so_attempts_keep_their_worlds(tmp_path, monkeypatch, schedule, threshold_m, kill_after):
    """Attempts that end at failures refill their worlds at uneven times; killed after five of
    eight were handed over (four written), the rerun must put the ones left into the worlds the
    uninterrupted run gave them, since a world's index changes the simulation's rounding. A rerun
    that simply refilled the idle worlds gave another second shard here (killed after 4, 5 or 6).
    Also with checks every 4 steps that see failures as of 3 steps before them (the GPU's way of
    not waiting at a check), where a written attempt holds its world 3 steps past its failure
    (held only to its failure, two attempts swapped worlds here): the rerun takes both from the
    dataset. Worlds can round alike, so the worlds each attempt ran in are compared too."""
    import dataclasses

    from reaction.motion.procedural import builtin_clips
    from tasks.tracking import rl_demos
    from tasks.tracking.demos import DemoJobConfig
    from tasks.tracking.rl_demos import generate_demos_rl

    keys = ("root_pos_w", "root_quat_w", "joint_angles", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w", "joint_velocities", "foot_contact")
    names, frames = ("wave_and_wave_back", "high_five", "approach_handshake", "push_and_step_back"), (14, 20, 26, 32)
    clips = [dataclasses.replace(c, **{k: getattr(c, k)[:, :n] for k in keys}) for c, n in zip(builtin_clips(list(names)), frames)]
    checkpoint = ROOT / "assets" / "tracker" / "in_progress" / "tracker.pt"
    config = DemoJobConfig(attempts=2, threshold_m=threshold_m, min_window_s=0.0, margin_s=0.0, shard_steps=10)
    worlds: dict[str, dict[str, int]] = {}
    start = rl_demos._RefillingRollout._start

    def recording_start(rollout, started, attempts):
        worlds.setdefault(run_name, {}).update({attempt.key: world for world, attempt in zip(started, attempts)})
        return start(rollout, started, attempts)

    monkeypatch.setattr(rl_demos._RefillingRollout, "_start", recording_start)

    def run(out, **kwargs):
        nonlocal run_name
        run_name = out.name
        return generate_demos_rl(clips, out, config, checkpoint, "cpu", num_worlds=3, **kwargs)

    run_name = ""
    run(tmp_path / "whole", **schedule)
    run(tmp_path / "killed", stop_after_attempts=kill_after, **schedule)
    manifest = json.loads((tmp_path / "killed" / "manifest.json").read_text())
    assert manifest["schedule"] == {"check_every": schedule.get("check_every", 1), "check_lead": schedule.get("check_lead", 0)}
    shards = manifest["shards"]
    steps_run = {attempt: steps for shard in shards for attempt, steps in shard["attempt_steps"].items()}
    assert 0 < len(steps_run) < 8 and steps_run.keys() == {attempt for shard in shards for attempt in shard["attempts"]}
    assert min(steps_run.values()) < min(frames) - 1, "no attempt ended at a failure"
    worlds.pop("killed")
    run(tmp_path / "killed")  # the schedule from the dataset
    assert _checksums(tmp_path / "killed") == _checksums(tmp_path / "whole")
    assert worlds["killed"] and all(worlds["whole"][key] == world for key, world in worlds["killed"].items())
    if schedule:
        with pytest.raises(ValueError, match="check_lead"):
            run(tmp_path / "bad_lead", check_every=4, check_lead=4)
        assert not (tmp_path / "bad_lead").exists()


def test_staggered_rl_attempts_start_inside_the_clip_at_its_reference_state(tmp_path, short_clips):
    from tasks.tracking.demos import DemoJobConfig
    from tasks.tracking.rl_demos import generate_demos_rl, start_frame

    checkpoint = ROOT / "assets" / "tracker" / "in_progress" / "tracker.pt"
    config = DemoJobConfig(attempts=2, min_window_s=0.1, margin_s=0.0, shard_steps=20)
    assert [start_frame(short_clips[0], a, config, True) for a in (0, 1)] == [0, 3]  # 10 frames, 3 kept at least
    generate_demos_rl(short_clips, tmp_path / "staggered", config, checkpoint, "cpu", num_worlds=4, staggered_starts=True)
    dataset = DemoDataset(tmp_path / "staggered")
    assert dataset.manifest["config"]["staggered_starts"] is True and dataset.verify() == []
    by_clip = {clip.name: clip for clip in short_clips}
    late = [(record, arrays) for record, arrays in dataset.items() if record["attempt"] == 1]
    assert late, "the late attempts kept nothing"
    for record, arrays in late:
        assert record["start_frame"] == 3 and arrays["reference_frame"][0] == 3
        clip = by_clip[record["clip"]]
        # The attempt began at the reference state of its first frame (both partners, hinges exact).
        np.testing.assert_allclose(arrays["joint_angles"][0], clip.joint_angles[:, 3], atol=1e-5)
    with pytest.raises(ValueError, match="another config"):  # the setting is part of the job
        generate_demos_rl(short_clips, tmp_path / "staggered", config, checkpoint, "cpu", num_worlds=4)


def test_refilling_a_world_when_its_attempt_fails_keeps_what_running_it_to_the_end_keeps(tmp_path, short_clips, monkeypatch):
    """Checked every step, a world takes the next attempt as soon as its own leaves the reference;
    checked only once every world's clip has ended, every attempt runs to its end. Either way each attempt draws its own
    noise from a reset world, so the datasets are the same."""
    from tasks.tracking import rl_demos
    from tasks.tracking.demos import DemoJobConfig

    checkpoint = ROOT / "assets" / "tracker" / "in_progress" / "tracker.pt"
    # A tight threshold: attempts leave the reference within the clip, so they can end early.
    config = DemoJobConfig(attempts=2, threshold_m=0.02, min_window_s=0.0, margin_s=0.0, shard_steps=20)
    recorded_steps = []
    kept_items = rl_demos._kept_items

    def counting(clip, attempt, first, arrays, job):
        recorded_steps.append(arrays["distance"].shape[0])
        return kept_items(clip, attempt, first, arrays, job)

    monkeypatch.setattr(rl_demos, "_kept_items", counting)
    for name, check_every in (("full", 10_000), ("early", 1)):
        rl_demos.generate_demos_rl(short_clips, tmp_path / name, config, checkpoint, "cpu", num_worlds=2, check_every=check_every)  # 4 attempts: refilled
    full, early = recorded_steps[: len(recorded_steps) // 2], recorded_steps[len(recorded_steps) // 2 :]
    assert min(early) < min(full), "no attempt ended early"
    assert list(DemoDataset(tmp_path / "early").items()) and _checksums(tmp_path / "early") == _checksums(tmp_path / "full")


def test_sigkill_at_five_points_then_rerun_gives_the_uninterrupted_dataset(tmp_path, short_clips):
    import os
    import signal
    import time

    from tasks.tracking.demos import DemoJobConfig, generate_demos
    from tasks.tracking.sampling import SamplingTrackerConfig

    out = tmp_path / "killed"
    command = _cli_job(tmp_path, short_clips, out, attempts=4)
    delays = np.random.default_rng(7).uniform(3.0, 9.0, size=5)  # seconds after start: imports, set-up or generation
    for delay in delays:
        process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        time.sleep(delay)
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    finished = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=600, check=False)
    assert finished.returncode == 0, finished.stderr[-2000:]
    config = DemoJobConfig(attempts=4, min_window_s=0.1, margin_s=0.0, shard_steps=20)
    generate_demos(sorted(short_clips, key=lambda c: c.name), tmp_path / "whole", config, SamplingTrackerConfig(samples=8, elites=2), threads=1)
    assert _checksums(out) == _checksums(tmp_path / "whole")
    assert DemoDataset(out).verify() == []
