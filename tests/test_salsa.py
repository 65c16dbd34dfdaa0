"""Real two-person mocap (CMU salsa) onto the humanoid; skipped where ../shared/data is absent."""

from __future__ import annotations

import numpy as np

from reaction.motion.loaders.bvh_pairs import convert_bvh_group
from reaction.motion.retarget import RetargetConfig
from tools.data import pair_bvh_files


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
    assert np.mean(means) < 40.0
