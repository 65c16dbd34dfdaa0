"""The evaluation commands: an encoder is fitted and named, the real clips score FVD 0 against
themselves, a reactor is scored through the same path, and the report renders from JSONs alone."""

from __future__ import annotations

import json

import pytest

from tools.cli import main


@pytest.fixture(scope="module")
def encoder(tmp_path_factory):
    path = tmp_path_factory.mktemp("encoder") / "encoder.pt"
    assert main(["train", "motion-encoder", "--builtin", "--steps", "50", "--out", str(path)]) == 0
    return path


def test_the_real_clips_score_fvd_zero_and_the_result_names_its_encoder(encoder, tmp_path):
    from reaction.metrics.features import load_motion_encoder

    out = tmp_path / "real.json"
    assert main(["eval", "reactor", "--real", "--builtin", "--encoder", str(encoder), "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["method"] == "real" and result["encoder"] == load_motion_encoder(encoder)[1]
    summary = result["summary"]
    assert summary["fvd"] == pytest.approx(0.0, abs=1e-3) and summary["diversity"] > 0
    assert summary["mpjpe_mm"] == 0.0 and set(result["clips"]) == {"approach_handshake", "high_five", "wave_and_wave_back", "push_and_step_back"}


def test_the_report_renders_the_table_and_plots_from_fixture_jsons(tmp_path):
    runs = []
    for method, fvd, gd in (("real", 0.0, 3.0), ("ours", 1.5, 0.4), ("kinematic", 4.0, 25.0)):
        summary = {"fvd": fvd, "diversity": 10.0, "diversity_pairs": 300, "gd_mm": gd, "iv_cm3": 0.1, "id_mm": 2.0, "fall_rate": 0.0,
                   "mpjpe_mm": 80.0, "jerk_m_per_s3": 100.0, "fps": None}  # fmt: skip
        path = tmp_path / f"{method}.json"
        path.write_text(json.dumps({"method": method, "encoder": "motion-ae-1:test", "summary": summary}))
        runs.append(str(path))
    assert main(["report", *runs, "--out", str(tmp_path / "report")]) == 0
    table = (tmp_path / "report" / "table.md").read_text()
    assert "| ours | 1.50 |" in table and "| kinematic | 4.00 |" in table and "motion-ae-1:test" in table
    assert (tmp_path / "report" / "metrics.png").stat().st_size > 5000
    (tmp_path / "broken.json").write_text('{"method": "x"}')
    assert main(["report", str(tmp_path / "broken.json"), "--out", str(tmp_path / "broken_report")]) == 1
    assert not (tmp_path / "broken_report").exists()


def test_fvd_and_diversity_over_seeds_draw_windows_and_are_reproducible():
    import numpy as np

    from tasks.reaction.evaluation import seeded_feature_scores

    rng = np.random.default_rng(0)
    real = rng.normal(size=(300, 8))
    same = seeded_feature_scores(real, real, seeds=4, samples=1000)  # fewer windows than samples: all of them
    assert same["fvd"] == pytest.approx(0.0, abs=1e-6) and same["fvd_std"] == pytest.approx(0.0, abs=1e-6) and same["fvd_samples"] == 300
    shifted = seeded_feature_scores(real + 0.5, real, seeds=4, samples=100)  # 100 of 300 per seed: the seeds differ
    assert shifted["fvd"] > 1.0 and shifted["fvd_std"] > 0 and shifted["diversity_std"] > 0
    assert seeded_feature_scores(real + 0.5, real, seeds=4, samples=100) == shifted
    assert seeded_feature_scores(real[:1], real)["fvd"] is None


def test_a_perturbed_start_changes_only_the_first_frame():
    import numpy as np

    from reaction.motion.procedural import high_five
    from tasks.reaction.evaluation import perturbed_start

    clip = high_five()
    a, b = perturbed_start(clip, 0.01, seed=0), perturbed_start(clip, 0.01, seed=1)
    np.testing.assert_array_equal(a.joint_angles[:, 1:], clip.joint_angles[:, 1:])
    assert 0.005 < np.abs(a.joint_angles[:, 0] - clip.joint_angles[:, 0]).mean() < 0.02
    assert not np.array_equal(a.joint_angles[:, 0], b.joint_angles[:, 0])
    np.testing.assert_array_equal(perturbed_start(clip, 0.01, seed=0).joint_angles, a.joint_angles)


def test_the_report_plots_fvd_over_training_noise_per_family(tmp_path):
    runs = []
    for method, noise, fvd in (("ours", 0.0, 1.0), ("ours_n1", 0.01, 1.2), ("insactor", 0.0, 2.0), ("insactor_n1", 0.01, 3.0)):
        summary = {"fvd": fvd, "fvd_std": 0.1, "diversity": 10.0, "diversity_pairs": 300, "fvd_seeds": 10, "fvd_samples": 400, "windows": 400}
        path = tmp_path / f"{method}.json"
        path.write_text(json.dumps({"method": method, "encoder": "motion-ae-1:test", "summary": summary, "training_pose_noise": noise}))
        runs.append(str(path))
    out = tmp_path / "report"
    assert main(["report", *runs, "--out", str(out), "--noise-series", "ours=ours,ours_n1", "insactor=insactor,insactor_n1"]) == 0
    assert (out / "noise.png").stat().st_size > 5000 and "| ours | 1.00 ± 0.10 |" in (out / "table.md").read_text()
    assert main(["report", *runs, "--out", str(tmp_path / "bad"), "--noise-series", "ours=ours,missing"]) == 1


def test_the_kinematic_baseline_predicts_online_and_is_scored_like_any_method(encoder, tmp_path):
    import numpy as np

    from reaction.motion.procedural import high_five
    from tasks.reaction.baselines import load_kinematic_baseline, predict_reaction

    model_path = tmp_path / "kinematic.pt"
    assert main(["train", "kinematic-baseline", "--builtin", "--steps", "20", "--pose-noise", "0.01", "--out", str(model_path)]) == 0
    clip = high_five()
    prediction = predict_reaction(load_kinematic_baseline(model_path), clip)
    assert prediction.num_frames == clip.num_frames
    np.testing.assert_allclose(prediction.body_pos_w[0], clip.body_pos_w[0], atol=1e-5)  # the actor is the recording
    np.testing.assert_allclose(prediction.body_pos_w[1, 0], clip.body_pos_w[1, 0], atol=1e-4)  # the reactor starts from it
    assert np.isfinite(prediction.body_pos_w).all() and not np.allclose(prediction.body_pos_w[1, -1], clip.body_pos_w[1, -1], atol=1e-3)
    out = tmp_path / "kinematic.json"
    assert main(["eval", "reactor", "--kinematic", str(model_path), "--builtin", "--encoder", str(encoder), "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["summary"]["fps"] > 0 and result["training_pose_noise"] == 0.01  # read back from the checkpoint
    # Seeded rollouts: each starts from a perturbed first frame; means over seeds, with their std.
    out = tmp_path / "kinematic_seeds.json"
    assert main(["eval", "reactor", "--kinematic", str(model_path), "--builtin", "--encoder", str(encoder), "--json", str(out), "--seeds", "2"]) == 0
    seeded = json.loads(out.read_text())
    summary = seeded["summary"]
    assert summary["rollout_seeds"] == 2 and len(seeded["per_seed"]) == 2 and seeded["rollout_noise_rad"] == 0.01
    assert seeded["per_seed"][0]["mpjpe_mm"] != seeded["per_seed"][1]["mpjpe_mm"]
    assert summary["mpjpe_mm"] == pytest.approx(np.mean([s["mpjpe_mm"] for s in seeded["per_seed"]])) and summary["mpjpe_mm_std"] > 0
    assert main(["eval", "reactor", "--real", "--builtin", "--encoder", str(encoder), "--json", str(tmp_path / "x.json"), "--seeds", "2"]) == 1
    # InsActor-style: the prediction tracked in simulation by the committed tracker.
    from pathlib import Path

    tracker = Path(__file__).resolve().parents[1] / "assets" / "tracker" / "in_progress" / "tracker.pt"
    clip_path = clip.save(tmp_path / "high_five.npz")
    out = tmp_path / "insactor.json"
    assert main(["eval", "reactor", "--kinematic", str(model_path), "--tracker", str(tracker), "--motions", str(clip_path), "--encoder", str(encoder), "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["method"] == "kinematic baseline, tracked" and result["clips"]["high_five"]["frames"] == clip.num_frames
