"""bench/floor_worlds.py: the moved worlds, the character taken back to the truth's world, the sink
below the floor, and the detections from the render's precomputed landmarks."""
from __future__ import annotations

import numpy as np
import pytest

from bench.contacts import raise_and_tilt
from bench.floor_worlds import WORLDS, floor_sink, landmark_detections, to_truth_world
from bench.planting import FEET
from motion.body.contacts import FloorPlane
from motion.body.model import rotation_about_y


@pytest.mark.parametrize("axis_deg, fixed", [(0.0, [1.0, 0.0, 0.0]), (90.0, [0.0, 0.0, 1.0])])
def test_the_world_is_raised_and_tilted_about_the_axis_asked(axis_deg, fixed):
    R, lift, floor = raise_and_tilt(0.3, 5.0, axis_deg)
    np.testing.assert_allclose(R @ fixed, fixed, atol=1e-12)          # the axis stays
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert floor.tilt_deg == pytest.approx(5.0)
    assert floor.offset_m == pytest.approx(0.3)
    # the true floor's points (Y = 0) lie on the moved floor
    p = np.array([[0.4, 0.0, -0.7], [-1.2, 0.0, 0.3]])
    np.testing.assert_allclose(floor.height(p @ R.T + lift), 0.0, atol=1e-12)


def test_worlds_are_the_briefs():
    assert WORLDS["true"] == (0.0, 0.0, 0.0)
    assert sorted(v[2] for v in WORLDS.values() if v[1]) == [0.0, 90.0]


def test_the_character_is_taken_back_through_the_runs_heading_and_floor():
    rng = np.random.default_rng(3)
    truth = rng.normal(size=(6, 13, 3))
    R, lift, _ = raise_and_tilt(0.3, 5.0, 90.0)
    heading = 37.0
    turn = rotation_about_y(heading)
    found = FloorPlane(np.array([0.05, 0.99, -0.08]) / np.linalg.norm([0.05, 0.99, -0.08]), 0.31)
    scaler_world = found.leveled((truth @ R.T + lift) @ turn.T)     # what the scaler writes
    points = scaler_world @ turn                                     # run_joints: the heading turned back
    summary = {"heading_deg": heading, "floor": {"from": "feet", **found.to_dict()}}
    np.testing.assert_allclose(to_truth_world(points, summary, R, lift), truth, atol=1e-9)
    # the calibration's floor kept: only the heading and the world's move
    kept = {"heading_deg": heading, "floor": {"from": "calibration"}}
    np.testing.assert_allclose(to_truth_world(((truth @ R.T + lift) @ turn.T) @ turn, kept, R, lift), truth, atol=1e-9)


def test_the_sink_is_how_far_the_planted_ankle_goes_below_the_truths_above_the_floor():
    frames = 20
    truth = np.zeros((frames, 13, 3))
    truth[:, :, 1] = 0.08
    planted = np.zeros((frames, 2), bool)
    planted[2:10, 0] = True            # one contact of the left foot
    planted[12:18, 1] = True           # one of the right
    out = truth.copy()
    out[5, FEET[0], 1] -= 0.012        # the left ankle 12 mm low for a frame
    out[12:18, FEET[1], 1] += 0.004    # the right 4 mm high throughout
    s = floor_sink(out, truth, planted)
    assert s["sink_floor_median"] == pytest.approx(6.0)             # contacts: 12 and 0 mm
    assert s["sink_floor_p90"] == pytest.approx(10.8)
    assert s["height_diff_median"] == pytest.approx(2.0)            # medians 0 and +4 mm
    assert floor_sink(out, truth, np.zeros_like(planted))["sink_floor_median"] is None


def test_detections_from_the_renders_landmarks_keep_the_template_and_carry_the_soles(shared_data, tmp_path):
    from bus.record import McapLog, read_log
    from motion.capture.pose import KEYPOINT_NAMES, _MP_INDEX, empty_result
    from nodes.pose_detector import keypoints_message

    lm_file = shared_data / "render" / "walk" / "mediapipe" / "cam2.npy"
    if not lm_file.is_file():
        pytest.skip(f"no precomputed landmarks at {lm_file}")
    template = tmp_path / "template.mcap"
    w = McapLog(str(template))
    for k in range(3):
        for side, cam in (("left", "cam1"), ("right", "cam2")):
            w.write(f"pose_{side}/keypoints", keypoints_message(empty_result(), k / 30, k, cam, "video", 1920, 1080),
                    10**9 + 1_000_000 * (2 * k + (side == "right")))
    w.close()
    out = landmark_detections("walk", ("cam1", "cam2"), template, tmp_path / "landmarks.mcap")
    lm = np.load(lm_file)
    got = [(m.topic, m.msg, m.log_time_ns) for m in read_log(str(out), None)]
    assert [(t, ns) for t, _, ns in got] == [(f"pose_{s}/keypoints", 10**9 + 1_000_000 * (2 * k + (s == "right")))
                                            for k in range(3) for s in ("left", "right")]
    for topic, msg, _ in got:
        if topic == "pose_right/keypoints":
            k = int(msg.frame_index[0])
            assert list(msg.keypoint_names) == list(KEYPOINT_NAMES) and "left_heel" in msg.keypoint_names
            np.testing.assert_allclose(msg.keypoints_px[0], lm[k][_MP_INDEX, :2], rtol=1e-6)
            assert msg.camera == "cam2" and (msg.keypoints_reason[0] == 0).all()
