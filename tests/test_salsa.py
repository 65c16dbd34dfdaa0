"""Real two-person mocap (CMU salsa) onto the humanoid; skipped where ../shared/data is absent."""

from __future__ import annotations

import numpy as np
import torch

from reaction.math import quat_conjugate, quat_from_euler_xyz, quat_mul
from reaction.motion.loaders.bvh_pairs import convert_bvh_group, pair_bvh_files
from reaction.motion.retarget import RetargetConfig


def test_all_salsa_pairs_convert_with_small_error_and_partners_in_one_frame(salsa_dir):
    pairs = pair_bvh_files(sorted(salsa_dir.glob("*.bvh.xz")))
    assert len(pairs) == 9 and all(len(p) == 2 for p in pairs)
    assert all(p[0].name.startswith("60_") for p in pairs)  # the lead (actor) first
    means = []
    for pair in pairs:
        clip, report = convert_bvh_group(pair, retarget=RetargetConfig(adam_iterations=100, lbfgs_iterations=80))
        assert clip.num_persons == 2 and clip.metadata["skeleton_family"] == "daz"
        means.append(report.mean_error_mm)
        assert report.mean_error_mm < 45.0, report.summary()
        # One scale for both: the partners' distance is the source's.
        gap = np.abs(report.source_partner_distance_m - report.clip_partner_distance_m)
        assert gap.mean() < 0.03, report.summary()
        assert clip.body_pos_w[..., 2].min() > -0.05  # nobody sinks into the floor
        # Rotations the joint positions do not show (a neck's twist) stay smooth: hardly a frame step
        # turns a joint by more than 0.5 rad (15 rad/s); before the smoothing weights, 40% did.
        local_quat = quat_from_euler_xyz(torch.from_numpy(clip.joint_angles).double().reshape(2, clip.num_frames, 23, 3))
        step = quat_mul(quat_conjugate(local_quat[:, :-1]), local_quat[:, 1:])
        turn = 2 * torch.atan2(step[..., :3].norm(dim=-1), step[..., 3].abs())
        assert (turn > 0.5).any(-1).double().mean() < 0.02, clip.name
        # Continuous hinges inside the humanoid's anatomical ranges: no wrap, no flipped solution.
        motion = clip.joint_motion()
        assert motion["max_jump_rad"] < 1.0 and motion["values_outside_range"] == 0, (clip.name, motion)
    assert np.mean(means) < 40.0
