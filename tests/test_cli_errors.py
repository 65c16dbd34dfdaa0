"""Every command meets bad input with one line naming the problem: non-zero exit, no traceback,
nothing written; a killed conversion leaves nothing that later commands trip over."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from motion_fixtures import humanoid_bvh

from tools.cli import main

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """Inputs of every kind a user can get wrong: missing, empty, truncated, random, wrong kind."""
    from reaction.motion.procedural import high_five

    root = tmp_path_factory.mktemp("inputs")
    clip = high_five().save(root / "high_five.npz")
    truncated = root / "truncated.npz"
    truncated.write_bytes(clip.read_bytes()[: clip.stat().st_size // 3])
    (root / "random.pt").write_bytes(os.urandom(4096))
    (root / "text.npz").write_text("not a clip\n")
    (root / "empty.npz").write_bytes(b"")
    (root / "empty.pt").write_bytes(b"")
    (root / "empty").mkdir()
    (root / "empty.bvh").write_text("")
    (root / "bvh").mkdir()
    bvh = humanoid_bvh(root / "bvh" / "lonely_01.bvh")  # a BVH without its partner
    runs = root / "run"
    runs.mkdir()
    (runs / "scalars.jsonl").write_text("")
    return {"clip": clip, "truncated": truncated, "random": root / "random.pt", "text": root / "text.npz", "empty_dir": root / "empty",
            "empty_bvh": root / "empty.bvh", "empty_npz": root / "empty.npz", "empty_pt": root / "empty.pt", "lonely_bvh": bvh, "empty_run": runs, "missing": root / "missing.npz"}  # fmt: skip


# (command words, arguments with {placeholders}, a word the message must contain)
BAD_INPUTS = [
    ("data convert", "{missing}", "no such file"),
    ("data convert", "{empty_dir}", "no bvh inputs"),
    ("data convert", "{lonely_bvh}", "partner"),
    ("data convert", "{empty_bvh} --single", "empty.bvh"),
    ("data convert", "{clip} --device cuda", "no CUDA"),
    ("data convert", "{clip} --device tpu", "not a device"),
    ("data info", "", "at least one"),
    ("data info", "{missing}", "does not exist"),
    ("data info", "{truncated}", "not a readable clip"),
    ("data info", "{text}", "not a readable clip"),
    ("data info", "{empty_npz}", "not a readable clip"),
    ("data info", "{empty_dir}", "not a readable clip"),
    ("data convert", "{truncated} --format amass", "not a readable"),
    ("data convert", "{empty_npz} --format amass", "not a readable"),
    ("data convert", "{text} --format interhuman-raw", "no interhuman-raw inputs"),
    ("export usd", "{missing}", "no such file"),
    ("export usd", "{truncated}", "not a readable clip"),
    ("export usd", "{empty_dir}", "not a file"),
    ("render", "{clip} --width 0", "--width"),
    ("render", "{clip} --height -5", "--height"),
    ("render", "{text}", "not a readable clip"),
    ("render", "{missing}", "no such file"),
    ("render", "{empty_npz}", "not a readable clip"),
    ("export usd", "{text}", "not a readable clip"),
    ("eval tracker", "--checkpoint {missing} --builtin", "no such file"),
    ("eval tracker", "--checkpoint {random} --builtin", "not a readable tracker checkpoint"),
    ("eval tracker", "--checkpoint {clip} --builtin", "not a readable tracker checkpoint"),
    ("eval tracker", "--checkpoint {empty_pt} --builtin", "not a readable tracker checkpoint"),
    ("eval tracker", "--checkpoint {empty_dir} --builtin", "not a file"),
    ("eval tracker", "--motions {truncated}", "not a readable clip"),
    ("eval tracker", "--checkpoint {random} --builtin --device cuda", "no CUDA"),
    ("eval tracker", "--rollouts {clip} --motions {clip}", "not a tracked rollout"),
    ("train tracker", "--num-envs 0", "--num-envs"),
    ("train tracker", "--num-envs -4", "--num-envs"),
    ("train tracker", "--num-envs 3", "even"),
    ("train tracker", "--max-iterations 0", "--max-iterations"),
    ("train tracker", "--max-minutes 0", "--max-minutes"),
    ("train tracker", "--device cuda", "no CUDA"),
    ("train tracker", "--resume {missing}", "no such file"),
    ("train tracker", "--resume {random}", "not a readable tracker checkpoint"),
    ("train tracker", "--motions {truncated}", "not a readable clip"),
    ("train tracker", "--motions {empty_dir}", "no clip files"),
    ("train tracker", "--resume {empty_pt}", "not a readable tracker checkpoint"),
    ("bench sim", "--worlds 0", "--worlds"),
    ("bench sim", "--seconds 0", "--seconds"),
    ("bench sim", "--worlds -3", "--worlds"),
    ("bench sim", "--device cuda", "no CUDA"),
    ("bench motion", "--num-envs 0", "--num-envs"),
    ("bench motion", "--device cuda", "no CUDA"),
    ("track", "--samples 0 --builtin", "--samples"),
    ("track", "--samples -1 --builtin", "--samples"),
    ("track", "--threads 0 --builtin", "--threads"),
    ("track", "--motions {empty_dir}", "no clip files"),
    ("track", "", "nothing to track"),
    ("track", "--motions {missing}", "no such file"),
    ("track", "--motions {truncated}", "not a readable clip"),
    ("demo", "--checkpoint {missing}", "no such file"),
    ("demo", "--interaction juggling", "unknown interaction"),
    ("demo", "--checkpoint {random}", "not a readable tracker checkpoint"),
    ("demo", "--device cuda", "no CUDA"),
    ("demos generate", "", "nothing to track"),
    ("demos generate", "--builtin --samples 0", "--samples"),
    ("demos generate", "--builtin --job.attempts 0", "attempts"),
    ("demos generate", "--motions {truncated}", "not a readable clip"),
    ("demos generate", "--motions {missing}", "no such file"),
    ("demos generate", "--builtin --rank 2 --world-size 2", "--rank"),
    ("demos generate", "--builtin --world-size 0", "--rank"),
    ("demos merge", "{empty_dir}", "no rank_"),
    ("demos generate", "--builtin --tracker {missing}", "no such file"),
    ("demos generate", "--builtin --tracker {random}", "not a readable tracker checkpoint"),
    ("demos generate", "--builtin --tracker {random} --num-worlds 0", "--num-worlds"),
    ("demos generate", "--builtin --tracker {random} --device cuda", "no CUDA"),
    ("demos info", "{missing}", "no manifest.json"),
    ("demos info", "{empty_dir}", "no manifest.json"),
    ("train reactor", "--demos {missing}", "no such folder"),
    ("train reactor", "--demos {clip}", "not a folder"),
    ("train reactor", "--demos {empty_dir}", "no manifest.json"),
    ("train reactor", "--demos {empty_dir} --device cuda", "no CUDA"),
    ("train reactor", "--demos {empty_dir} --policy.fdm-horizons 0", "horizons"),
    ("train reactor", "--demos {empty_dir} --stage policy", "no manifest.json"),
    ("react", "--reactor {random}", "nothing to react to"),
    ("react", "--builtin --reactor {missing}", "no such file"),
    ("react", "--builtin --reactor {random}", "not a readable reactor checkpoint"),
    ("react", "--builtin --reactor {empty_pt}", "not a readable reactor checkpoint"),
    ("react", "--builtin --reactor {random} --steps 0", "--steps"),
    ("react", "--builtin --reactor {random} --device cuda", "no CUDA"),
    ("react", "--actor {truncated} --reactor {random}", "not a readable"),
    ("eval reactor", "--real", "nothing to evaluate"),
    ("eval reactor", "--builtin", "exactly one"),
    ("eval reactor", "--builtin --real --reactor {random}", "exactly one"),
    ("eval reactor", "--builtin --reactor {missing}", "no such file"),
    ("eval reactor", "--builtin --kinematic {random}", "not a readable kinematic baseline"),
    ("eval reactor", "--builtin --real --encoder {missing}", "no such file"),
    ("eval reactor", "--builtin --real --tracker {random}", "give --kinematic too"),
    ("eval reactor", "--builtin --real --encoder {random}", "not a readable motion encoder"),
    ("train motion-encoder", "", "nothing to train on"),
    ("train motion-encoder", "--builtin --steps 0", "--steps"),
    ("train kinematic-baseline", "--motions {truncated}", "not a readable clip"),
    ("report", "", "at least one"),
    ("report", "{missing}", "no such file"),
    ("report", "{text}", "not an `eval reactor` result"),
    ("plot training", "{missing}", "no such scalars file"),
    ("plot training", "{empty_run}", "no episode"),
]
OUTPUT_OPTION = {"data convert": "--out", "data info": None, "export usd": "--out", "render": "--out", "eval tracker": "--out",
                 "train tracker": "--out", "bench sim": "--out", "bench motion": "--out", "track": "--out", "demo": "--out", "demos generate": "--out", "demos info": None, "demos merge": None, "train reactor": "--out", "react": "--out", "eval reactor": "--json", "train motion-encoder": "--out", "train kinematic-baseline": "--out", "report": "--out",
                 "plot training": "--out"}  # fmt: skip


@pytest.mark.parametrize(("command", "arguments", "expected"), BAD_INPUTS, ids=[f"{c}:{a}" for c, a, _ in BAD_INPUTS])
def test_bad_input_gives_one_line_and_writes_nothing(command, arguments, expected, files, tmp_path, capsys):
    out = tmp_path / "out"
    argv = command.split() + arguments.format(**{k: str(v) for k, v in files.items()}).split()
    option = OUTPUT_OPTION[command]
    if option is not None:
        argv += [option, str(out / "result.json") if command in ("eval tracker", "bench sim", "bench motion") else str(out)]
    code = main(argv)
    captured = capsys.readouterr()
    progress = ("%|", "Warp", "Module ", "   ")  # progress bars and Warp's start-up lines are not messages
    lines = [line for line in captured.err.splitlines() if line.strip() and not any(p in line for p in progress)]
    assert code != 0
    assert "Traceback" not in captured.err + captured.out
    assert len(lines) == 1 and expected in lines[0], captured.err
    assert not out.exists(), sorted(out.rglob("*"))


def test_a_killed_conversion_leaves_nothing_that_breaks_the_next_commands(tmp_path):
    """SIGKILL `data convert` once its first clip is written; then `eval tracker --motions` on the
    folder and the same conversion again both succeed, and no temp file remains."""
    sources, out = tmp_path / "bvh", tmp_path / "clips"
    sources.mkdir()
    for take, seed in (("01", 0), ("02", 1)):
        for subject in ("60", "61"):
            humanoid_bvh(sources / f"{subject}_{take}.bvh", frames=24, seed=seed + int(subject))
    out.mkdir()
    (out / ".60_02.npz.k1ll3d.tmp.npz").write_bytes(b"half a clip")  # what a kill during a write leaves
    command = [sys.executable, "-m", "tools.cli", "data", "convert", str(sources), "--out", str(out)]
    converting = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while not (out / "60_01.npz").exists() and converting.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    converting.send_signal(signal.SIGKILL)
    converting.wait(timeout=30)
    assert (out / "60_01.npz").is_file()
    checkpoint = ROOT / "assets" / "tracker" / "in_progress" / "tracker.pt"
    assert main(["eval", "tracker", "--checkpoint", str(checkpoint), "--motions", str(out), "--out", str(tmp_path / "eval.json")]) == 0
    assert main(["data", "convert", str(sources), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["60_01.npz", "60_02.npz", "conversion_report.json"]


def test_help_into_a_reader_that_leaves_early_exits_cleanly():
    # `physreaction --help | head` closes the pipe before the listing ends.
    process = subprocess.Popen([sys.executable, "-m", "tools.cli", "--help"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    process.stdout.close()
    assert process.wait(timeout=60) == 0
    assert b"Traceback" not in process.stderr.read()
