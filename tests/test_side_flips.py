"""motion.body.ik.side_flips / beside_side_flips: the truth's own elbow/knee side flips that accuracy
figures leave out (issue #10's definition: the limb-frames on either side of each flip)."""
from __future__ import annotations

import numpy as np

from motion.formats.bvh import clip_effector_tracks, fit_character_to_actor, parse_bvh
from motion.body.ik import beside_side_flips, pose_angle_difference, side_flips, solve_ik
from motion.capture.synthetic import generated_walk


def test_a_walks_flips_are_side_changes_and_two_frames_each(mocap_clips):
    path = next(p for p in mocap_clips if p.stem == "07_03")
    tracks = clip_effector_tracks(parse_bvh(path.read_text(), path.name))
    joints = solve_ik(tracks.positions, np.ones(tracks.positions.shape[:2], bool), fit_character_to_actor(tracks)).joints
    flips = side_flips(joints)
    assert 3 <= flips.sum() <= 30, flips.sum()             # a few per stride, not every frame
    step = pose_angle_difference(joints[1:], joints[:-1]).reshape(-1, 4, 3)
    f, limb = np.nonzero(flips)
    theta3 = joints[:-1, 3:].reshape(-1, 4, 3)[f, limb, 2]
    assert np.all(theta3 * (theta3 + step[f, limb, 2]) < 0)   # the elbow or knee changes side
    beside = beside_side_flips(joints)
    assert beside.shape == (len(joints), 4)
    for i, j in zip(f, limb):
        assert beside[i, j] and beside[i + 1, j]
    assert beside.sum() <= 2 * flips.sum()


def test_a_fast_swing_at_a_low_frame_rate_is_not_a_flip():
    _, joints, _ = generated_walk(6.0, 30, seed=0)
    step = pose_angle_difference(joints[1:], joints[:-1]).reshape(-1, 4, 3)
    assert np.abs(step[..., 2]).max() > 20.0                  # the knee extends > 20° in one frame
    assert not side_flips(joints).any() and not beside_side_flips(joints).any()
    assert beside_side_flips(joints[:1]).shape == (1, 4) and beside_side_flips(joints[:0]).shape == (0, 4)
