"""Motion data: canonical clips, loaders, retargeting, the motion library, built-in interactions."""

from __future__ import annotations

import gzip
import lzma

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from motion_fixtures import amass_npz, chi3d_smplx_json, cmu_bvh, humanoid_bvh, interhuman_root, smooth_motion

from reaction.humanoid import NUM_DOFS, HumanoidKinematics
from reaction.humanoid import skeleton as sk
from reaction.math import quat_apply
from reaction.motion import InteractionClip, MotionDataError
from reaction.motion.bvh import load_bvh, parse_bvh
from reaction.motion.library import MotionLibrary
from reaction.motion.loaders.amass import load_amass
from reaction.motion.loaders.bvh_pairs import convert_bvh_group
from reaction.motion.loaders.chi3d import load_chi3d_smplx
from reaction.motion.loaders.interhuman import interhuman_ids, load_interhuman_processed, load_interhuman_raw
from reaction.motion.procedural import builtin_clips
from reaction.motion.retarget import RetargetConfig, retarget_positions


def test_round_trip_angles_fk_retarget_fk_under_one_millimetre():
    root_pos, root_quat, angles = smooth_motion(persons=2, frames=24)
    fk = HumanoidKinematics()
    positions, _ = fk.forward(root_pos, root_quat, angles)
    result = retarget_positions(positions, list(range(24)), [1.0] * 24, RetargetConfig())
    again, _ = fk.forward(result.root_pos_w, result.root_quat_w, result.joint_angles)
    assert (again - positions).norm(dim=-1).mean() < 1e-3


def test_clip_save_load_round_trip_and_derived_quantities(tmp_path):
    root_pos, root_quat, angles = smooth_motion(persons=2, frames=20)
    clip = InteractionClip.from_joint_angles(root_pos, root_quat, angles, name="pair", metadata={"roles": ["actor", "reactor"]})
    loaded = InteractionClip.load(clip.save(tmp_path / "pair.npz"))
    assert loaded.name == "pair" and loaded.num_persons == 2 and loaded.num_frames == 20
    assert np.array_equal(loaded.body_pos_w, clip.body_pos_w)
    assert loaded.metadata["roles"] == ["actor", "reactor"]
    # Velocities are finite differences of positions at 30 fps.
    expected = (clip.body_pos_w[:, 6] - clip.body_pos_w[:, 4]) * 30.0 / 2
    assert np.allclose(clip.body_lin_vel_w[:, 5], expected, atol=1e-4)
    assert clip.body_pos_w.shape == (2, 20, 24, 3) and clip.foot_contact.shape == (2, 20, 4)


def test_mirrored_clip_swaps_left_and_right_and_mirrors_back_to_the_clip():
    from reaction.learning.states import mirror_action

    clip = builtin_clips(["high_five"])[0]
    mirrored = clip.mirrored()
    assert mirrored.name == "high_five_mirrored" and mirrored.metadata["mirrored_from"] == "high_five"
    # The mirrored clip's left wrist goes where the clip's right wrist went, across the x-z plane,
    # up to the SMPL body's own asymmetry (about a centimetre).
    left, right = sk.BODY_NAMES.index("L_Wrist"), sk.BODY_NAMES.index("R_Wrist")
    expected = clip.body_pos_w[:, :, right] * np.array([1.0, -1.0, 1.0])
    assert np.abs(mirrored.body_pos_w[:, :, left] - expected).max() < 0.03
    assert np.abs(mirrored.body_pos_w - clip.body_pos_w).max() > 0.3  # not the clip itself
    # Hinges follow the reactor's mirror of PD targets, and mirroring twice gives the clip back.
    np.testing.assert_array_equal(mirrored.joint_angles, mirror_action(torch.as_tensor(clip.joint_angles)).numpy())
    twice = mirrored.mirrored()
    np.testing.assert_allclose(twice.body_pos_w, clip.body_pos_w, atol=1e-5)
    np.testing.assert_allclose(twice.joint_angles, clip.joint_angles, atol=1e-6)


def test_clip_file_errors_name_the_file(tmp_path):
    root_pos, root_quat, angles = smooth_motion(persons=1, frames=5)
    with pytest.raises(MotionDataError, match="joint angles must have shape"):
        InteractionClip.from_joint_angles(root_pos, root_quat, angles[..., :60])
    bad = angles.clone()
    bad[0, 3, 7] = float("nan")
    with pytest.raises(MotionDataError, match="frame 3"):
        InteractionClip.from_joint_angles(root_pos, root_quat, bad)
    path = InteractionClip.from_joint_angles(root_pos, root_quat, angles).save(tmp_path / "c.npz")
    data = dict(np.load(path))
    data.pop("body_quat_w")
    np.savez(tmp_path / "missing.npz", **data)
    with pytest.raises(MotionDataError, match=r"missing\.npz: missing arrays: body_quat_w"):
        InteractionClip.load(tmp_path / "missing.npz")
    (tmp_path / "trunc.npz").write_bytes(path.read_bytes()[:200])
    with pytest.raises(MotionDataError, match="trunc.npz"):
        InteractionClip.load(tmp_path / "trunc.npz")


# ------------------------------------------------------------------------------------------------
# BVH
def test_bvh_reads_plain_xz_and_gz_alike(tmp_path):
    plain = humanoid_bvh(tmp_path / "p.bvh")
    text = plain.read_bytes()
    (tmp_path / "p.bvh.xz").write_bytes(lzma.compress(text))
    (tmp_path / "p.bvh.gz").write_bytes(gzip.compress(text))
    motions = [load_bvh(tmp_path / name) for name in ("p.bvh", "p.bvh.xz", "p.bvh.gz")]
    assert all(np.array_equal(m.frames, motions[0].frames) for m in motions)
    assert motions[0].num_frames == 12 and motions[0].fps == pytest.approx(120.0, rel=1e-4)
    assert len(motions[0].joint_names) == 24 + 5  # End Sites of the 5 leaves: feet, head, hands


def test_bvh_on_the_humanoid_skeleton_retargets_closely(tmp_path):
    path = humanoid_bvh(tmp_path / "h.bvh", frames=16)
    clip, report = convert_bvh_group([path], retarget=RetargetConfig(adam_iterations=100, lbfgs_iterations=150))
    assert clip.num_persons == 1 and clip.fps == 30.0
    # Same proportions, so the only error is the solver's.
    assert report.mean_error_mm < 5.0, report.summary()
    assert report.scale == pytest.approx(1.0, rel=0.02)


def test_bvh_bad_inputs_stop_with_the_projects_error(tmp_path):
    text = humanoid_bvh(tmp_path / "good.bvh").read_text()
    lines = text.splitlines()
    with_nan = "\n".join(lines[:-3] + [" ".join(["nan"] * 75)] + lines[-2:])
    cases = {
        "truncated": (text[: int(len(text) * 0.9)], "truncated"),
        "nan": (with_nan, "frame 9 contains NaN"),
        "channels": (text.replace("Zrotation Xrotation Yrotation", "Zrotation Xrotation Wrotation", 1), "unknown channel"),
        "header": ("HIERARCHY\nROOT hip\n{\nOFFSET 0 0\n", "number|ends early"),
    }
    for name, (content, message) in cases.items():
        path = tmp_path / f"{name}.bvh"
        path.write_text(content)
        with pytest.raises(MotionDataError, match=message) as info:
            load_bvh(path)
        assert str(path) in str(info.value)
    (tmp_path / "broken.bvh.xz").write_bytes(b"\xfd7zXZ\x00garbage")
    with pytest.raises(MotionDataError, match="decompress"):
        load_bvh(tmp_path / "broken.bvh.xz")


def test_unknown_joint_set_and_partner_mismatch_are_reported(tmp_path):
    names = ["root", "a", "b"]
    from motion_fixtures import write_bvh

    odd = write_bvh(tmp_path / "odd.bvh", names, [-1, 0, 1], np.eye(3), np.zeros((4, 12)))
    with pytest.raises(MotionDataError, match="unknown joint set"):
        convert_bvh_group([odd])
    first = humanoid_bvh(tmp_path / "60_01.bvh", frames=12)
    second = humanoid_bvh(tmp_path / "61_01.bvh", frames=10)
    with pytest.raises(MotionDataError, match="different lengths"):
        convert_bvh_group([first, second])


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_bvh_parser_fuzz_only_raises_motion_data_error(data, tmp_path_factory):
    base = _FUZZ_BASE.get("text")
    if base is None:
        base = humanoid_bvh(tmp_path_factory.mktemp("fuzz") / "b.bvh", frames=3).read_text()
        _FUZZ_BASE["text"] = base
    tokens = base.split()
    mode = data.draw(st.sampled_from(["random", "delete", "replace", "insert", "truncate"]))
    if mode == "random":
        text = data.draw(st.text(max_size=400))
    else:
        index = data.draw(st.integers(0, len(tokens) - 1))
        junk = data.draw(st.sampled_from(["{", "}", "JOINT", "End", "nan", "-1", "1e309", "CHANNELS", "MOTION", "Frames:", "x", "99999999"]))
        mutated = list(tokens)
        if mode == "delete":
            del mutated[index]
        elif mode == "replace":
            mutated[index] = junk
        elif mode == "insert":
            mutated.insert(index, junk)
        else:
            mutated = mutated[:index]
        text = " ".join(mutated)
    try:
        motion = parse_bvh(text, source="fuzz.bvh")
    except MotionDataError:
        return
    motion.joint_positions()  # whatever parses must also evaluate


_FUZZ_BASE: dict = {}


# ------------------------------------------------------------------------------------------------
# SMPL-parameter and joint-position sources
def test_interhuman_processed_pairs_load_with_split_and_ignore_list(tmp_path):
    root = interhuman_root(tmp_path / "interhuman", clip_ids=("1", "2"), frames=16)
    assert interhuman_ids(root, "train") == ["1"]  # "2" is in ignore_list.txt
    clip, error = load_interhuman_processed(root, "1", RetargetConfig(adam_iterations=100, lbfgs_iterations=150))
    assert clip.num_persons == 2 and clip.num_frames == 16 and error.shape == (2, 16, 22)
    assert clip.metadata["roles"] == ["actor", "reactor"] and clip.metadata["text"] == ["one greets the other"]
    assert float(error.mean()) < 0.005
    (root / "motions_processed" / "person2" / "1.npy").write_bytes(b"\x93NUMPY")
    with pytest.raises(MotionDataError, match="person2"):
        load_interhuman_processed(root, "1")
    np.save(root / "motions_processed" / "person2" / "2.npy", np.zeros((10, 491)))
    with pytest.raises(MotionDataError, match=r"expected shape \(frames, 492\)"):
        load_interhuman_processed(root, "2")


def test_interhuman_raw_pickle_gives_standing_pair(tmp_path):
    root = interhuman_root(tmp_path / "ih", clip_ids=("7",), frames=12)
    clip = load_interhuman_raw(root / "motions" / "7.pkl")
    assert clip.num_persons == 2 and clip.num_frames == 12
    assert np.allclose(clip.joint_angles, 0.0, atol=1e-6)


def test_interhuman_raw_loader_refuses_a_pickle_that_would_run_code(tmp_path):
    import os
    import pickle

    marker = tmp_path / "payload_ran"

    class Payload:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    crafted = tmp_path / "crafted.pkl"
    crafted.write_bytes(pickle.dumps({"person1": Payload(), "person2": {}}))
    with pytest.raises(MotionDataError, match="refused to load posix.system|refused to load os.system"):
        load_interhuman_raw(crafted)
    assert not marker.exists()


def test_amass_npz_maps_rotations_and_resamples_to_30fps(tmp_path):
    clip = load_amass(amass_npz(tmp_path / "walk_poses.npz", frames=61, fps=60.0))
    assert clip.num_persons == 1 and clip.num_frames == 31 and clip.fps == 30.0
    knee = sk.dof_slice("L_Knee")
    assert np.allclose(clip.joint_angles[0, :, knee], [0.0, 0.5, 0.0], atol=1e-5)  # knee flexion, our y hinge
    up = quat_apply(torch.from_numpy(clip.root_quat_w[0]), torch.tensor([0.0, 0.0, 1.0]).expand(31, 3))
    assert torch.allclose(up, torch.tensor([0.0, 0.0, 1.0]).expand(31, 3), atol=1e-5)  # stands upright
    assert clip.body_pos_w[..., 2].min() > -0.01  # on the ground, not under it
    data = dict(np.load(tmp_path / "walk_poses.npz"))
    data.pop("mocap_framerate")
    np.savez(tmp_path / "nofps.npz", **data)
    with pytest.raises(MotionDataError, match="mocap_framerate"):
        load_amass(tmp_path / "nofps.npz")


def test_chi3d_smplx_json_orders_actor_first(tmp_path):
    path = chi3d_smplx_json(tmp_path / "chi3d" / "train" / "s02" / "smplx" / "Hug 1.json", frames=50)
    clip = load_chi3d_smplx(path)
    assert clip.num_persons == 2 and clip.num_frames == 30  # 50 fps for 0.98 s -> 30 fps
    # Person 1 of the file (translated by +1 m in x) is the actor.
    assert clip.root_pos_w[0, 0, 0] - clip.root_pos_w[1, 0, 0] == pytest.approx(1.0, abs=1e-5)
    broken = tmp_path / "broken.json"
    broken.write_text('{"transl": [[0, 0, 0]]}')
    with pytest.raises(MotionDataError, match="leading person axis"):
        load_chi3d_smplx(broken)


# ------------------------------------------------------------------------------------------------
def test_motion_library_interpolates_and_samples_by_weight():
    clips = builtin_clips(["high_five", "wave_and_wave_back"])
    library = MotionLibrary(clips)
    ids = torch.tensor([0, 1, 1])
    times = torch.tensor([10 / 30, 20 / 30, 20.5 / 30])
    state = library.query(ids, times)
    assert torch.allclose(state.body_pos_w[0], torch.from_numpy(clips[0].body_pos_w[:, 10]))
    midpoint = 0.5 * (clips[1].root_pos_w[:, 20] + clips[1].root_pos_w[:, 21])
    assert torch.allclose(state.root_pos_w[2], torch.from_numpy(midpoint), atol=1e-6)
    assert state.joint_angles.shape == (3, 2, NUM_DOFS) and state.body_quat_w.shape == (3, 2, 24, 4)
    # Past the end a query holds the last frame.
    late = library.query(torch.tensor([0]), torch.tensor([100.0]))
    assert torch.allclose(late.root_pos_w[0], torch.from_numpy(clips[0].root_pos_w[:, -1]))
    library.set_weights([0.0, 1.0])
    assert (library.sample_clips(64, torch.Generator().manual_seed(0)) == 1).all()
    # Restricted start frames: clip 0 may start only at frames 3 and 7; clip 1 allows none, so keeps all.
    allowed = torch.zeros(library.total_frames, dtype=torch.bool)
    allowed[[3, 7]] = True
    library.restrict_start_frames(allowed)
    many = torch.cat([torch.zeros(500, dtype=torch.long), torch.ones(500, dtype=torch.long)])
    start_frames = (library.sample_times(many, generator=torch.Generator().manual_seed(1)) * 30).round().long()
    assert set(start_frames[:500].tolist()) == {3, 7}
    assert len(set(start_frames[500:].tolist())) > 50 and start_frames[500:].max() < clips[1].num_frames
    with pytest.raises(ValueError, match="shape"):
        library.restrict_start_frames(allowed[:-1])
    with pytest.raises(MotionDataError, match="at least one clip"):
        MotionLibrary([])
    with pytest.raises(MotionDataError, match="no such file"):
        MotionLibrary.from_paths(["/nonexistent/folder"])


def test_grounding_stands_each_partner_on_the_floor_and_keeps_their_placement():
    from reaction.humanoid import rest_root_height
    from reaction.humanoid.geometry import collision_points_b, lowest_point_z
    from reaction.motion.grounding import grounded_clip

    frames = 10
    root_pos = torch.zeros(2, frames, 3)
    root_pos[0, :, 2] = rest_root_height() + 0.05  # the actor floats 5 cm
    root_pos[1, :, 2] = rest_root_height() - 0.03  # the reactor stands 3 cm in the floor
    root_pos[1, :, 0] = 1.2
    root_quat = torch.tensor([0.0, 0.0, 0.0, 1.0]).expand(2, frames, 4)
    clip = grounded_clip(root_pos, root_quat, torch.zeros(2, frames, NUM_DOFS), "grounding", {}, "<test>")
    points, radius = collision_points_b()
    lowest = lowest_point_z(torch.from_numpy(clip.body_pos_w), torch.from_numpy(clip.body_quat_w), points, radius)
    assert torch.allclose(lowest, torch.zeros(2, frames), atol=1e-5)
    assert np.allclose(clip.root_pos_w[..., :2], root_pos[..., :2].numpy())  # only heights change


def test_grounding_turns_rolled_stance_feet_flat_and_keeps_the_rest_of_the_pose():
    """Mocap feet on the ground come rolled (about 10 deg on salsa): grounding turns them flat
    where they are near the floor, keeps a foot in the air as it is and every hinge above the
    ankles, and stands the person on the flat soles."""
    from reaction.humanoid.geometry import collision_points_b, lowest_body_points_z
    from reaction.math import quat_apply
    from reaction.motion.grounding import grounded_clip

    frames = 12
    angles = torch.zeros(2, frames, NUM_DOFS)
    angles[..., sk.DOF_NAMES.index("L_Ankle_x")] = 0.17  # rolled 10 deg
    angles[..., sk.DOF_NAMES.index("R_Ankle_y")] = -0.12  # toes up 7 deg
    angles[..., sk.DOF_NAMES.index("L_Shoulder_x")] = 0.5
    angles[1, :, sk.DOF_NAMES.index("R_Hip_y")] = -1.2  # the reactor lifts its right leg high...
    angles[1, :, sk.DOF_NAMES.index("R_Knee_y")] = 1.2
    angles[1, :, sk.DOF_NAMES.index("R_Ankle_y")] = 0.4  # ...with the foot pointed
    root_pos = torch.tensor([[0.0, 0.0, 0.95], [1.5, 0.0, 0.95]])[:, None].repeat(1, frames, 1)
    root_quat = torch.tensor([0.0, 0.0, 0.0, 1.0]).expand(2, frames, 4)
    # Without planting: SMPL's left leg is 2 mm shorter, which planting takes up at the hips and knees.
    clip = grounded_clip(root_pos, root_quat, angles, "rolled_feet", {}, "<test>", planted_feet=False)
    body_quat = torch.from_numpy(clip.body_quat_w).double()
    up = quat_apply(body_quat, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).expand(*body_quat.shape[:-1], 3))[..., 2]
    tilt_deg = torch.rad2deg(torch.acos(up.clamp(max=1.0)))  # (P, T, 24)
    foot = {name: sk.body_index(name) for name in sk.FEET_BODY_NAMES}
    assert (tilt_deg[0][:, list(foot.values())] < 0.5).all()  # the actor stands on both feet
    assert (tilt_deg[1][:, [foot["L_Ankle"], foot["L_Toe"]]] < 0.5).all()
    lifted = clip.joint_angles[1, :, sk.DOF_NAMES.index("R_Ankle_y")]
    assert np.allclose(lifted, 0.4, atol=1e-5)  # the foot in the air keeps its point
    above_ankles = [i for i, name in enumerate(sk.DOF_NAMES) if not name.startswith(("L_Ankle", "R_Ankle", "L_Toe", "R_Toe"))]
    assert np.allclose(clip.joint_angles[..., above_ankles], angles[..., above_ankles].numpy(), atol=1e-6)
    # The actor's soles stand where those of the same pose with unrolled feet stand.
    points, radius = collision_points_b()
    unrolled_angles = angles.clone()
    unrolled_angles[..., [sk.DOF_NAMES.index("L_Ankle_x"), sk.DOF_NAMES.index("R_Ankle_y")]] = 0.0
    unrolled = grounded_clip(root_pos, root_quat, unrolled_angles, "flat_feet", {}, "<test>", flat_feet=False, planted_feet=False)
    lowest, expected = (
        lowest_body_points_z(torch.from_numpy(c.body_pos_w[0]), torch.from_numpy(c.body_quat_w[0]), points, radius)[:, list(foot.values())]
        for c in (clip, unrolled)
    )  # fmt: skip
    assert torch.allclose(lowest, expected, atol=1e-5)
    unflattened = grounded_clip(root_pos, root_quat, angles, "rolled_feet", {}, "<test>", flat_feet=False, planted_feet=False)
    assert np.allclose(unflattened.joint_angles, angles.numpy(), atol=1e-6)


def test_grounding_plants_a_floating_stance_foot_and_leaves_a_swing_alone():
    """One offset per person leaves a mocap stance foot floating or sunk (salsa: a centimetre or
    two); grounding puts a slow foot near the floor on it by its hip and knee, the pelvis and the
    foot's rotation kept, and leaves a foot that moves fast near the floor (a swing) at its height."""
    from reaction.humanoid.geometry import collision_points_b, lowest_body_points_z
    from reaction.motion.feet import PLANT_TOLERANCE_M
    from reaction.motion.grounding import grounded_clip

    frames = 12
    angles = torch.zeros(2, frames, NUM_DOFS)
    # A left leg bent at hip, knee and ankle so that its flat foot ends about 3 cm above the right one's.
    bend = 0.28
    for name, value in (("L_Hip_y", -bend), ("L_Knee_y", 2 * bend), ("L_Ankle_y", -bend)):
        angles[..., sk.DOF_NAMES.index(name)] = value
    root_pos = torch.tensor([[0.0, 0.0, 0.95], [0.0, 2.0, 0.95]])[:, None].repeat(1, frames, 1)
    root_pos[1, :, 0] = torch.arange(frames) / 30.0  # the reactor glides at 1 m/s: its feet are swings
    root_quat = torch.tensor([0.0, 0.0, 0.0, 1.0]).expand(2, frames, 4)
    points, radius = collision_points_b()
    feet = [sk.body_index(name) for name in sk.FEET_BODY_NAMES]

    def sole_heights(clip):  # (P, T, 2) lowest point of the left and right foot (ankle and toe boxes)
        lowest = lowest_body_points_z(torch.from_numpy(clip.body_pos_w), torch.from_numpy(clip.body_quat_w), points, radius)
        return lowest[..., feet].reshape(2, frames, 2, 2).amin(-1)

    unplanted = grounded_clip(root_pos, root_quat, angles, "floating_foot", {}, "<test>", planted_feet=False)
    before = sole_heights(unplanted)
    assert (before[..., 0] - before[..., 1] > 0.02).all()  # the left foot floats above the right one
    clip = grounded_clip(root_pos, root_quat, angles, "floating_foot", {}, "<test>")
    after = sole_heights(clip)
    assert after[0].abs().max() < PLANT_TOLERANCE_M + 1e-4  # the actor stands on both soles
    assert torch.allclose(after[1], before[1], atol=1e-6)  # the gliding reactor's feet keep their heights
    assert np.allclose(clip.root_pos_w, unplanted.root_pos_w, atol=1e-3)  # the pelvis stays (a mm of offset at most)
    foot_quat_change = np.abs(np.abs((clip.body_quat_w[0, :, feet] * unplanted.body_quat_w[0, :, feet]).sum(-1)) - 1.0)
    assert foot_quat_change.max() < 1e-6  # the feet keep their world rotation
    legs = [i for i, name in enumerate(sk.DOF_NAMES) if name.startswith(("L_Hip", "L_Knee", "L_Ankle", "R_Hip", "R_Knee", "R_Ankle"))]
    others = [i for i in range(NUM_DOFS) if i not in legs]
    assert np.allclose(clip.joint_angles[..., others], unplanted.joint_angles[..., others], atol=1e-9)
    left_knee = sk.DOF_NAMES.index("L_Knee_y")
    assert (clip.joint_angles[0, :, left_knee] < unplanted.joint_angles[0, :, left_knee] - 0.05).all()  # the left knee straightens


def test_builtin_interactions_are_kinematically_plausible():
    from reaction.humanoid.geometry import collision_capsules_b, partner_overlap

    feet = [sk.body_index(n) for n in ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe")]
    ends_b, radius_b = collision_capsules_b()
    capsules = (torch.stack([ends_b, ends_b]), torch.stack([radius_b, radius_b]))
    # Deepest partner overlap (m) per clip, between bounds: hands grip or meet, a push presses on
    # the chest, waves stay apart.
    expected_overlap = {"approach_handshake": (0.0, 0.015), "high_five": (0.0, 0.015), "wave_and_wave_back": (-10.0, -0.5), "push_and_step_back": (0.0, 0.035)}
    for clip in builtin_clips():
        assert clip.num_persons == 2 and clip.duration_s > 3.0
        speed = np.linalg.norm(clip.body_lin_vel_w, axis=-1)
        assert speed.max() < 6.0, clip.name  # no teleporting
        assert np.linalg.norm(clip.body_lin_vel_w[:, :, 0], axis=-1).max() < 2.5, clip.name
        # Feet on the ground: the lowest foot corner touches z = 0 (toe origin sits 1.4 cm above the sole).
        assert abs(clip.body_pos_w[:, :, feet, 2].min() - 0.016) < 0.01, clip.name
        # Planted feet do not slide: total horizontal travel of contact feet per second of contact.
        moving = np.linalg.norm(np.diff(clip.body_pos_w[:, :, feet, :2], axis=1), axis=-1)
        planted = clip.foot_contact[:, 1:] & clip.foot_contact[:, :-1]
        assert moving[planted].max() < 0.03, clip.name
        # Partners never overlap.
        distance = np.linalg.norm(clip.root_pos_w[0, :, :2] - clip.root_pos_w[1, :, :2], axis=-1)
        assert distance.min() > 0.5, clip.name
        # Where hands meet, the collision geometry touches without passing through (m of overlap).
        body_pos_w, body_quat_w = (torch.from_numpy(x).float().transpose(0, 1) for x in (clip.body_pos_w, clip.body_quat_w))
        overlap = partner_overlap(body_pos_w, body_quat_w, *capsules)  # (frames,)
        deepest, touching = float(overlap.max()), int((overlap > 0).sum())
        low, high = expected_overlap[clip.name]
        assert low < deepest < high, (clip.name, deepest)
        assert (touching >= 15) == (low >= 0), (clip.name, touching)  # they touch for half a second or more


def test_cmu_skeleton_bvh_retargets_continuously_and_inside_the_anatomical_ranges(tmp_path):
    """A CMU-skeleton file of a known humanoid motion with large swings (knees and elbows bent
    far, the body turning): the retargeted hinges never jump (the IK once wrapped angles and
    drifted into the XYZ decomposition's second, non-anatomical solution) and stay in range."""
    from reaction.motion.loaders.bvh_pairs import convert_bvh_group

    path, positions = cmu_bvh(tmp_path / "cmu_01.bvh", frames=90)
    clip, report = convert_bvh_group([path], family="cmu")
    assert clip.metadata["skeleton_family"] == "cmu"
    motion = clip.joint_motion()
    assert motion["max_jump_rad"] < 1.0, motion
    assert motion["values_outside_range"] == 0, motion
    assert report.mean_error_mm < 25.0, report.summary()
