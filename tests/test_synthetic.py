"""motion.capture.synthetic: the generated walk is exact FK of plausible angles, the rig sees the walkway,
and the renderer draws what the cameras would see (positions, depth order, noise, occluders)."""
from __future__ import annotations

import numpy as np
import pytest

from motion.body.model import Character, forward_kinematics, skeleton_points
from motion.capture.markers import ColorMarkerDetector, marker_bgr, EFFECTOR_HUES
from motion.capture.synthetic import (SyntheticTake, body_from_effectors, default_rig, generated_walk,
                                      render_stereo_pair, walk_motion)


def test_generated_walk_is_the_fk_of_its_angles():
    t, joints, pos = generated_walk(4.0, 50, seed=0)
    assert t.shape == (200,) and joints.shape == (200, 15) and pos.shape == (200, 5, 3)
    assert t[1] - t[0] == pytest.approx(0.02) and t[0] == 0
    np.testing.assert_array_equal(pos, forward_kinematics(joints, Character()))
    np.testing.assert_array_equal(joints[:, 0:3], pos[:, 0])


def test_generated_walk_is_a_plausible_walk():
    t, joints, pos = generated_walk(6.0, 60, seed=1)
    ch = Character()
    head = pos[:, 0]
    speed = (head[-1, 2] - head[0, 2]) / (t[-1] - t[0])
    assert 0.8 < speed < 1.2                                   # forward along +Z
    assert np.ptp(head[:, 0]) == 0 and abs(head[:, 2].mean()) < 0.1   # straight, centred on the origin
    bob = np.ptp(head[:, 1])
    assert 0.02 < bob < 0.06 and head[:, 1].max() < ch.head_height
    feet = pos[:, 3:5]
    ankle = ch.head_height - ch.hip_drop - ch.thigh - ch.shin
    assert feet[..., 1].min() == pytest.approx(ankle, abs=1e-6)     # on the floor in stance
    assert 0.04 < feet[..., 1].max() - ankle < 0.12                 # lifted in swing
    foot_speed = np.linalg.norm(np.diff(feet, axis=0), axis=2) * 60
    planted = (foot_speed < 1e-6).mean(axis=0)
    assert np.all(planted > 0.35), f"planted fraction {planted}"    # stance (less heel rise): the foot does not slide
    # Legs and arms alternate: left foot forward while the left hand is back.
    rel = pos[:, :, 2] - head[:, None, 2]
    assert np.corrcoef(rel[:, 3], rel[:, 4])[0, 1] < -0.5
    assert np.corrcoef(rel[:, 1], rel[:, 3])[0, 1] < -0.5
    # The angle conventions it uses: knees bend back (θ3 ≤ 0), elbows forward (θ3 > 0).
    assert np.all(joints[:, [11, 14]] <= 0) and np.all(joints[:, [5, 8]] > 0)
    # Limb lengths hold: every limb end within reach.
    lengths = ch.limb_lengths().sum(axis=1)
    from motion.body.model import limb_bases
    reach = np.linalg.norm(pos[:, 1:] - limb_bases(head, ch), axis=2)
    assert np.all(reach <= lengths + 1e-9)


def test_generated_walk_seeds_and_arguments():
    a = generated_walk(2.0, 30, seed=7)[1]
    np.testing.assert_array_equal(a, generated_walk(2.0, 30, seed=7)[1])
    assert np.abs(a - generated_walk(2.0, 30, seed=8)[1]).max() > 1.0
    tall = Character(head_height=1.75, thigh=0.5, shin=0.48, hip_drop=0.66)
    _, j, p = generated_walk(2.0, 30, seed=0, character=tall)
    np.testing.assert_array_equal(p, forward_kinematics(j, tall))
    with pytest.raises(ValueError, match="positive"):
        generated_walk(0.0, 30)
    with pytest.raises(ValueError, match="positive"):
        generated_walk(1.0, -5)


def test_default_rig_sees_the_whole_walk():
    rig = default_rig()
    c = rig.calibration
    assert [cam.size for cam in c.cameras] == [(640, 480)] * 2
    assert c.relative_pose()[1][0] < 0               # right camera on the left camera's right
    assert 6.5 < c.baseline() < 7.5                    # 2 · 5.5 m · sin 40°
    centres = c.centres()
    assert np.all(np.abs(np.linalg.norm(centres[:, [0, 2]], axis=1) - 5.5) < 1e-9)
    _, _, pos = generated_walk(5.0, 30, seed=0)
    (ul, ur), depth = c.project(pos.reshape(-1, 3)), c.depths(pos.reshape(-1, 3))
    for uv in (ul, ur):
        assert np.all((uv > 20) & (uv < np.array([620, 460])))
    assert np.all(depth > 2.5) and np.all(depth < 9)


def _colour_mask(img, effector):
    import cv2
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    h = EFFECTOR_HUES[effector]
    lo, hi = (h - 8) % 180, (h + 8) % 180
    if lo < hi:
        m = cv2.inRange(hsv, (lo, 120, 80), (hi, 255, 255))
    else:
        m = cv2.inRange(hsv, (lo, 120, 80), (179, 255, 255)) | cv2.inRange(hsv, (0, 120, 80), (hi, 255, 255))
    return m > 0


def test_render_draws_markers_where_the_cameras_see_them():
    rig = default_rig()
    t, joints, pos = generated_walk(2.0, 30, seed=3)
    skel = skeleton_points(joints, Character())
    i = 20
    left, right = render_stereo_pair(rig, {k: v[i] for k, v in skel.items()}, pos[i])
    assert left.shape == (480, 640, 3) and left.dtype == np.uint8
    (ul, ur), depth = rig.calibration.project(pos[i]), rig.calibration.depths(pos[i]).T
    seen = 0
    for img, uv, d in ((left, ul, depth[:, 0]), (right, ur, depth[:, 1])):
        for e in range(5):
            m = _colour_mask(img, e)
            if m.sum() < 0.8 * np.pi * (0.05 * 554.0 / d[e]) ** 2:
                continue                               # (partly) hidden behind the body in this view
            ys, xs = np.nonzero(m)
            assert np.hypot(xs.mean() - uv[e, 0], ys.mean() - uv[e, 1]) < 3.0
            seen += 1
        head = _colour_mask(img, 0)
        # Disc sized by depth: area ≈ π (r f / z)².
        expect = np.pi * (0.05 * 554.0 / d[0]) ** 2
        assert 0.6 * expect < head.sum() < 1.4 * expect
    assert seen >= 6                                   # most markers are fully visible
    # The grey body is there: pixels lighter than the background around the torso.
    assert (left[..., 0] > 140).sum() > 300


def test_render_painter_order_hides_a_marker_behind_the_head():
    rig = default_rig()
    c = rig.calibration
    head = np.array([0.0, 1.5, 0.0])
    cam = c.centres()[0]
    behind = head + 0.3 * (head - cam) / np.linalg.norm(head - cam)     # straight behind, seen from the left camera
    markers = np.array([head, behind, [0.3, 1.0, 0.0], [0.1, 0.08, 0.0], [-0.1, 0.08, 0.0]])
    left, right = render_stereo_pair(rig, None, markers)
    assert _colour_mask(left, 1).sum() == 0            # hidden by the head
    assert _colour_mask(right, 1).sum() > 10           # the other camera sees it
    missing = markers.copy()
    missing[2] = np.nan
    left, _ = render_stereo_pair(rig, None, missing)
    assert _colour_mask(left, 2).sum() == 0 and _colour_mask(left, 0).sum() > 10
    with pytest.raises(ValueError, match=r"must be \(5, 3\)"):
        render_stereo_pair(rig, None, markers[:4])


def test_render_noise_occluders_and_determinism():
    rig = default_rig()
    _, _, pos = generated_walk(1.0, 30, seed=0)
    clean, _ = render_stereo_pair(rig, None, pos[0])
    noisy, _ = render_stereo_pair(rig, None, pos[0], noise_sigma=5.0, rng=np.random.default_rng(2))
    again, _ = render_stereo_pair(rig, None, pos[0], noise_sigma=5.0, rng=np.random.default_rng(2))
    np.testing.assert_array_equal(noisy, again)
    diff = noisy.astype(float) - clean
    assert 4.0 < diff[:100, :100].std() < 6.0
    occluded, _ = render_stereo_pair(rig, None, pos[0], occluders=6, rng=np.random.default_rng(4))
    dark = (occluded[..., 0] < 75) & (clean[..., 0] >= 75)
    assert dark.sum() > 6 * 20 * 20
    assert set(body_from_effectors(pos[0], Character())) >= {"Head", "LeftShoulder", "RightHip", "LeftFoot"}


def test_renders_of_an_arbitrary_track_are_detectable():
    """Any effector track renders (the benchmarks render mocap clips): a still pose, hands out."""
    rig = default_rig()
    markers = np.array([[0, 1.5, 0.5], [0.6, 1.3, 0.5], [-0.6, 1.3, 0.5], [0.1, 0.08, 0.5], [-0.1, 0.08, 0.5]])
    left, right = render_stereo_pair(rig, None, markers, marker_radius_m=0.06)
    cl, fl, _ = ColorMarkerDetector().detect(left)
    cr, fr, _ = ColorMarkerDetector().detect(right)
    X = rig.calibration.triangulate(np.stack([cl, cr]), max_reprojection_px=np.inf).points
    seen = fl & fr
    assert seen.sum() >= 4
    assert np.abs(X[seen] - markers[seen]).max() < 0.01
    assert marker_bgr(0) == (0, 0, 255) and marker_bgr(120) == (255, 0, 0)


def test_synthetic_take_draws_each_frame_as_the_renderer_would():
    """SyntheticTake (the stereo_capture node's synthetic source): pair i is frame i's body and markers
    drawn by render_stereo_pair, one generator seeded `seed` over the pairs in order; the markers
    detected in pair i triangulate to frame i's truth."""
    ch = Character()
    rig = default_rig(character=ch)
    stamps, truth, bodies, joints = walk_motion(1.0, 30, 3, ch)
    take = SyntheticTake(rig, stamps, truth, bodies, joints, marker_radius_m=0.05, noise_sigma=2.0,
                         occluders=1, seed=7)
    assert len(take) == len(stamps) == 30 and take.truth_joints is joints
    rng = np.random.default_rng(7)
    again = SyntheticTake(rig, stamps, truth, bodies, joints, marker_radius_m=0.05, noise_sigma=2.0,
                          occluders=1, seed=7)
    for i in (0, 1, 2):
        left, right = take.pair(i)
        want = render_stereo_pair(rig, {k: v[i] for k, v in bodies.items()}, truth[i], 0.05, 2.0, rng, 1)
        np.testing.assert_array_equal(left, want[0])
        np.testing.assert_array_equal(right, want[1])
        np.testing.assert_array_equal(again.pair(i)[0], left)
    cl, fl, _ = ColorMarkerDetector().detect(left)
    cr, fr, _ = ColorMarkerDetector().detect(right)
    X = rig.calibration.triangulate(np.stack([cl, cr]), max_reprojection_px=np.inf).points
    seen = fl & fr
    assert seen.sum() >= 3
    assert np.abs(X[seen] - truth[2][seen]).max() < 0.02
    assert take.body(2)["Head"].shape == (3,)
