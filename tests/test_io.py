"""USD export, rendering and the demo command."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from reaction.humanoid import BODY_NAMES
from reaction.io.render import render_motion
from reaction.io.usd import export_usd
from reaction.motion.procedural import high_five
from tools.cli import main


@pytest.fixture(scope="module")
def clip():
    return high_five()


def test_usd_scene_matches_the_clip(tmp_path, clip):
    from pxr import Usd, UsdGeom

    path = export_usd(tmp_path / "scene.usda", clip.body_pos_w, clip.body_quat_w, clip.fps, source="builtin:high_five",
                      reference_body_pos_w=clip.body_pos_w, reference_body_quat_w=clip.body_quat_w)  # fmt: skip
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == clip.fps
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0, clip.num_frames - 1)
    assert stage.GetRootLayer().customLayerData["physreaction:source"] == "builtin:high_five"
    shapes = [p for p in stage.Traverse() if p.GetName() == "Shape"]
    assert len(shapes) == 2 * 24 * 2  # two persons, and their ghost reference
    assert {p.GetTypeName() for p in shapes} == {"Capsule", "Cube"}
    for time in (0, 17, clip.num_frames - 1):
        for person, role in enumerate(("Actor", "Reactor")):
            for body in (0, 13, 23):
                prim = stage.GetPrimAtPath(f"/World/{role}/{BODY_NAMES[body]}")
                matrix = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(time)
                assert np.allclose(matrix.ExtractTranslation(), clip.body_pos_w[person, time, body], atol=1e-5)
                q = matrix.ExtractRotationQuat()
                usd_quat = np.array([*q.GetImaginary(), q.GetReal()])
                expected = clip.body_quat_w[person, time, body]
                assert min(np.abs(usd_quat - expected).max(), np.abs(usd_quat + expected).max()) < 1e-5


def test_usd_export_rejects_bad_input_and_leaves_no_file(tmp_path, clip):
    out = tmp_path / "bad.usd"
    with pytest.raises(ValueError, match="shape"):
        export_usd(out, clip.body_pos_w[:, :, :10], clip.body_quat_w, clip.fps, source="x")
    with pytest.raises(ValueError, match="frames>=1"):
        export_usd(out, clip.body_pos_w[:, :0], clip.body_quat_w[:, :0], clip.fps, source="x")
    broken = clip.body_pos_w.copy()
    broken[0, 3, 4, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        export_usd(out, broken, clip.body_quat_w, clip.fps, source="x")
    assert list(tmp_path.iterdir()) == []


def test_render_writes_requested_size_and_real_content(tmp_path, clip):
    png = render_motion(clip.body_pos_w, clip.body_quat_w, clip.fps, "high five", tmp_path / "sheet.png", (640, 360))
    image = np.asarray(Image.open(png).convert("RGB"))
    assert image.shape == (360, 640, 3)
    colours = np.unique(image.reshape(-1, 3), axis=0)
    assert len(colours) > 20
    # Both persons' colours appear (actor blue-ish, reactor orange-ish).
    assert ((image[..., 2] > image[..., 0] + 60)).sum() > 200
    assert ((image[..., 0] > image[..., 2] + 60)).sum() > 200
    gif = render_motion(clip.body_pos_w[:, :20], clip.body_quat_w[:, :20], clip.fps, "t", tmp_path / "a.gif", (160, 90))
    with Image.open(gif) as animation:
        assert animation.size == (160, 90) and animation.n_frames == 20
    mp4 = render_motion(clip.body_pos_w[:, :12], clip.body_quat_w[:, :12], clip.fps, "t", tmp_path / "a.mp4", (160, 96))
    import imageio.v2 as imageio

    frames = imageio.mimread(mp4, memtest=False)
    assert len(frames) == 12 and frames[0].shape == (96, 160, 3) and frames[0].std() > 1.0
    with pytest.raises(ValueError, match="unsupported"):
        render_motion(clip.body_pos_w, clip.body_quat_w, clip.fps, "t", tmp_path / "x.bmp")


def test_demo_writes_scene_picture_and_metrics(tmp_path):
    assert main(["demo", "--out", str(tmp_path / "demo"), "--kinematic"]) == 0
    metrics = json.loads((tmp_path / "demo" / "metrics.json").read_text())
    assert metrics["mode"] == "kinematic-reference"
    assert (tmp_path / "demo" / "approach_handshake.usd").stat().st_size > 10_000
    assert Image.open(tmp_path / "demo" / "approach_handshake.png").size == (1200, 800)


def test_cli_data_builtin_info_export_render(tmp_path, capsys):
    assert main(["data", "builtin", "--out", str(tmp_path / "clips")]) == 0
    clip_file = tmp_path / "clips" / "wave_and_wave_back.npz"
    assert main(["data", "info", str(clip_file)]) == 0
    assert '"persons": 2' in capsys.readouterr().out
    assert main(["export", "usd", str(clip_file), "--out", str(tmp_path / "w.usd")]) == 0
    assert main(["render", str(clip_file), "--out", str(tmp_path / "w.png"), "--width", "400", "--height", "300"]) == 0
    assert Image.open(tmp_path / "w.png").size == (400, 300)
    assert main(["no-such-command"]) == 2


def test_demo_reacts_with_the_packaged_reactor(tmp_path):
    from tools.demo import REACTOR

    if not REACTOR.is_file():
        pytest.skip("the package holds no reactor")
    assert main(["demo", "--interaction", "high_five", "--out", str(tmp_path / "demo")]) == 0
    metrics = json.loads((tmp_path / "demo" / "metrics.json").read_text())
    assert metrics["mode"] == "reaction" and metrics["reaction"]["steps"] == metrics["frames"] - 1
    assert (tmp_path / "demo" / "high_five.usd").is_file() and (tmp_path / "demo" / "high_five_reaction.npz").is_file()
