"""The markerless nodes alone in real processes (bus.harness.run_isolated): pose_detector on a real
demo frame, a blank one and a mis-wired camera; triangulate (detector=pose) joining two keypoint
streams by frame index — projections of known points, a frame missing from one camera, a frame
off its epipolar line, images whose size is not the calibration's."""
from __future__ import annotations

import numpy as np
import pytest

from bus.harness import run_isolated
from motion.capture.pose import KEYPOINT_NAMES, LOW_CONFIDENCE, NO_PARTNER, OFF_EPIPOLAR, OK, PAIR_STATUS
from motion.capture.synthetic import default_rig, generated_walk
from msgs import Flag
from msgs.types import CameraFrame, CameraKeypoints
from tests.test_pose import demo_frame


def test_pose_detector_node_on_a_real_frame_a_blank_one_and_a_miswired_camera(shared_data):
    img = demo_frame(shared_data, "cam02", 10)
    blank = np.full_like(img, 100)
    feed = [("cap/right", CameraFrame(seq=i, stamp=i / 60, image=im, frame_index=i, camera=cam, source="cam02.mp4"))
            for i, (im, cam) in enumerate(((img, "right"), (blank, "right"), (img, "left"), (img, "right")))]
    res = run_isolated("pose_detector", "pose_right", {"camera": "right"}, feed, {"image": "cap/right"},
                       timeout_s=90)
    assert res.returncode == 0, res.log
    out = res.outputs["keypoints"]
    # The mis-wired frame (camera "left" into the right detector) is named, counted and skipped.
    assert [int(m.frame_index[0]) for m in out] == [0, 1, 3]
    assert "frame 2 (cam02.mp4): the image is from camera 'left' but this detector watches 'right'" in res.log
    assert res.stats["errors"] == 1
    real, empty = out[0], out[1]
    assert real.camera == "right" and (real.image_width, real.image_height) == (1080, 1920)
    assert list(real.keypoint_names) == list(KEYPOINT_NAMES)
    assert (real.effectors_reason[0] == OK).all() and np.isfinite(real.effectors_px).all()
    assert real.stamps[0] == pytest.approx(0.0)
    assert np.isnan(empty.effectors_px).all() and np.isnan(empty.keypoints_px).all()
    assert (empty.effectors_reason != OK).all() and not (empty.effectors_px == 0).any()
    np.testing.assert_allclose(out[2].effectors_px, real.effectors_px, atol=40)   # the same image again


def _keypoints(cam, idx, stamp, px, reason=None, size=(640, 480), kpx=None):
    """One camera's frame: effectors px (5, 2) (reason != 0: missing), keypoints kpx (K, 2) (NaN:
    missing, low confidence; default all at (50, 50))."""
    k = len(KEYPOINT_NAMES)
    reason = np.zeros(5, np.uint8) if reason is None else np.asarray(reason, np.uint8)
    kpx = np.full((k, 2), 50.0) if kpx is None else np.asarray(kpx, np.float64)
    seen = np.isfinite(kpx).all(-1)
    return CameraKeypoints(stamp=stamp, stamps=np.array([stamp]), frame_index=np.array([idx]), camera=cam,
                           source=f"{cam}.mp4", image_width=size[0], image_height=size[1],
                           effectors_px=np.where(reason[:, None] == 0, px, np.nan)[None],
                           effectors_conf=np.where(reason == 0, 0.9, 0.1).astype(np.float32)[None],
                           effectors_reason=reason[None], keypoint_names=list(KEYPOINT_NAMES),
                           keypoints_px=kpx[None], keypoints_conf=np.where(seen, 0.9, 0.0).astype(np.float32)[None],
                           keypoints_reason=np.where(seen, OK, LOW_CONFIDENCE).astype(np.uint8)[None])


@pytest.fixture(scope="module", params=[30, 0], ids=["trailing window", "whole take"])
def rig_run(tmp_path_factory, request):
    d = tmp_path_factory.mktemp("pose-tri")
    rig = default_rig()
    calib = d / "calib.yaml"
    rig.calibration.save(calib)
    stamps, _, truth = generated_walk(10 / 30, 30.0, 1)
    n = len(stamps)
    pl, pr = rig.calibration.project(truth.reshape(-1, 3))
    pl, pr = pl.reshape(n, 5, 2), pr.reshape(n, 5, 2)
    left = [("pl/keypoints", _keypoints("left", i, stamps[i], pl[i])) for i in range(n)]
    right = []
    for i in range(n):
        if i == 4:
            continue                                      # the right camera lost frame 4
        p, reason = pr[i].copy(), None
        if i == 6:
            p[1] += (0, 40)                               # right: LeftHand 40 px off (a wrong match)
        if i == 7:
            reason = [0, 0, LOW_CONFIDENCE, 0, 0]         # right: RightHand below threshold
        if i == 8:
            p[[1, 2]] = p[[2, 1]]                          # right: the hands' labels swapped
        right.append(("pr/keypoints", _keypoints("right", i, stamps[i], p, reason)))
    right.append(("pr/keypoints", _keypoints("right", n, stamps[-1] + 1 / 30, pr[-1], size=(320, 240))))
    # Interleaved as two live streams would be, the right camera a little behind.
    feed = []
    for k in range(max(len(left), len(right))):
        feed += left[k:k + 1] + right[k - 2:k - 1] if k >= 2 else left[k:k + 1]
    feed += right[len(left) - 2:]
    res = run_isolated("triangulate", "tri", {"calibration": str(calib), "detector": "pose",
                                              "max_epipolar_px": 4.0, "max_reprojection_px": 3.0,
                                              "left_right_window": request.param},
                       feed, {"left": "pl/keypoints", "right": "pr/keypoints"}, timeout_s=90)
    return res, stamps, truth, request.param


def test_triangulate_pose_joins_by_frame_index_and_says_why_missing(rig_run):
    """The same with the left/right decision over a trailing window (live) and over the whole take
    (left_right_window 0, recorded video: every frame held to the end, then out in frame order)."""
    res, stamps, truth, window = rig_run
    assert res.returncode == 0, res.log
    eff, det = res.outputs["effectors"], res.outputs["detections"]
    n = len(stamps)
    assert len(eff) == len(det) == n
    assert [int(m.frame_index[0]) for m in det] == list(range(n))
    np.testing.assert_allclose([m.stamps[0] for m in eff], stamps)
    pos = np.concatenate([m.positions for m in eff])
    valid = np.concatenate([m.valid for m in eff])
    status = np.concatenate([m.status for m in det])
    expect = np.zeros((n, 5), np.uint8)
    expect[4] = NO_PARTNER
    expect[6, 1] = OFF_EPIPOLAR
    expect[7, 2] = PAIR_STATUS.index("right: low confidence")
    np.testing.assert_array_equal(status, expect)
    np.testing.assert_array_equal(valid, expect == 0)
    np.testing.assert_allclose(pos[valid], truth[valid], atol=1e-6)
    assert np.isnan(pos[~valid]).all()
    flags = np.concatenate([m.flags for m in eff])
    assert (flags[~valid] == Flag.MISSING).all()
    assert "frame 4: keypoints of the left camera only" in res.log
    # A right image of another size: named with camera, frame, source and both sizes; skipped.
    assert (f"right camera, frame {n} (right.mp4): the image is 320x240 px but" in res.log
            and "calibrated at 640x480 px" in res.log)
    # Frame 8's swapped hands in the right view were undone: valid and at the truth (above), and counted.
    assert res.stats["left_right_swaps"] == {"left": 0, "right": 1}
    assert res.stats["effectors"]["LeftHand"]["no partner frame"] == 1
    assert res.stats["effectors"]["LeftHand"]["off epipolar line"] == 1
    # Detections keep both views' keypoints (shoulders, hips ... for the renderer).
    assert list(det[0].keypoint_names) == list(KEYPOINT_NAMES)
    assert det[0].left_keypoints_px.shape == (1, len(KEYPOINT_NAMES), 2)
    assert ("left/right decided over the whole take (9 frames seen by both cameras)" in res.log) == (window == 0)


def test_renderer_counts_per_effector_why_frames_are_missing(tmp_path):
    """The renderer alone, fed flags (lengths/effectors), pose detections and joints: the summary
    and the report say per effector how many frames were kept and why the others are missing."""
    from motion.body.model import EFFECTORS
    from msgs.types import PoseDetections
    from nodes.common import effector_frame, joint_frame

    n, k = 6, len(KEYPOINT_NAMES)
    stamps = np.arange(n) / 30.0
    flags = np.full((n, 5), Flag.OK, np.uint8)
    status = np.zeros((n, 5), np.uint8)
    flags[0, :], status[0, :] = Flag.MISSING, NO_PARTNER
    flags[1, 1], status[1, 1] = Flag.MISSING, PAIR_STATUS.index("left: low confidence")
    flags[2, 3], status[2, 3] = Flag.MISSING, OFF_EPIPOLAR
    flags[3, 4] = Flag.OUTLIER
    pos = np.where((flags == Flag.OK)[..., None], np.full((n, 5, 3), 0.5), np.nan)
    feed = [("lengths/effectors", effector_frame(stamps, pos, flags == Flag.OK, flags=flags))]
    for i in range(n):
        feed.append(("tri/detections", PoseDetections(
            seq=i, stamp=stamps[i], stamps=stamps[i:i + 1], frame_index=np.array([i]), image_width=640,
            image_height=480, left_px=np.full((1, 5, 2), 10.0), right_px=np.full((1, 5, 2), 10.0),
            found_left=np.ones((1, 5), bool), found_right=np.ones((1, 5), bool),
            reprojection_error=np.ones((1, 5)), status=status[i:i + 1], keypoint_names=list(KEYPOINT_NAMES),
            left_keypoints_px=np.full((1, k, 2), 10.0), right_keypoints_px=np.full((1, k, 2), 10.0),
            left_keypoints_conf=np.ones((1, k), np.float32), right_keypoints_conf=np.ones((1, k), np.float32))))
    feed.append(("limits/joints", joint_frame(stamps, np.zeros((n, 15)), np.ones((n, 15), bool))))
    res = run_isolated("renderer", "renderer", {"out_dir": str(tmp_path), "video": False, "plots": False}, feed,
                       {"flags": "lengths/effectors", "pose": "tri/detections", "joints": "limits/joints"},
                       timeout_s=90)
    assert res.returncode == 0, res.log
    import json

    got = json.loads((tmp_path / "summary.json").read_text())["missing_by_effector"]
    assert got["Head"] == {"frames": 6, "ok": 5, "no partner frame": 1}
    assert got["LeftHand"] == {"frames": 6, "ok": 4, "no partner frame": 1, "left: low confidence": 1}
    assert got["LeftFoot"] == {"frames": 6, "ok": 4, "no partner frame": 1, "off epipolar line": 1}
    assert got["RightFoot"] == {"frames": 6, "ok": 4, "no partner frame": 1, "outlier": 1}
    assert set(got) == set(EFFECTORS)
    report = (tmp_path / "report.html").read_text()
    assert "left: low confidence" in report and "no partner frame" in report


def test_triangulate_live_holds_bone_lengths_after_each_bones_first_frames(tmp_path):
    """Live (a trailing left/right window): the node measures each bone over its first
    `bone_warmup` frames, logs the lengths, then holds them (the head and hands it publishes as
    effectors, and the shoulders and elbows among its keypoints); `hold_bone_lengths=false`
    triangulates plainly."""
    from tests.test_pose import K, facing_cameras_take

    T, warmup = 30, 10
    group, X, kpx, kconf, px, conf, reason, off = facing_cameras_take(T)
    path = tmp_path / "calib.yaml"
    group.save(path)
    size = group.cameras[0].size
    feed = [(f"p{cam[0]}/keypoints", _keypoints(cam, f, f / 30, px[v, f], reason[v, f], size, kpx[v, f]))
            for f in range(T) for v, cam in enumerate(("left", "right"))]

    def run(hold: bool):
        res = run_isolated("triangulate", "tri", {"calibration": str(path), "detector": "pose",
                                                  "max_reprojection_px": 15.0, "max_epipolar_px": 30.0,
                                                  "left_right_window": 30, "bone_warmup": warmup,
                                                  "hold_bone_lengths": hold},
                           feed, {"left": "pl/keypoints", "right": "pr/keypoints"}, timeout_s=90)
        assert res.returncode == 0, res.log
        return res, np.concatenate([m.positions for m in res.outputs["effectors"]])

    held_run, held = run(True)
    plain_run, plain = run(False)
    arms = ("LeftShoulder", "RightShoulder", "LeftElbow", "RightElbow")
    held_arms, plain_arms = ([np.concatenate([m.positions[:, [m.names.index(n) for n in arms]]
                                              for m in r.outputs["keypoints"]]) for r in (held_run, plain_run)])
    arm_truth = X[:, [K[n] for n in ("left_shoulder", "right_shoulder", "left_elbow", "right_elbow")]]
    np.testing.assert_array_equal(held_arms[:warmup - 1], plain_arms[:warmup - 1])
    assert np.isfinite(held_arms[warmup:]).all() and (np.abs(held_arms[warmup:] - plain_arms[warmup:]) > 1e-6).any()
    assert np.median(np.linalg.norm(held_arms[warmup:] - arm_truth[warmup:], axis=-1)) < 0.02
    assert f"frame {warmup - 1}: bone lengths from their first {warmup} frames: head-left shoulder 0." in held_run.log
    assert "right forearm 0.2" in held_run.log and "bone lengths" not in plain_run.log
    np.testing.assert_array_equal(held[:warmup - 1], plain[:warmup - 1])
    np.testing.assert_array_equal(np.isnan(held), np.isnan(plain))
    late = off & (np.arange(T) >= warmup)
    err = [1000 * np.median(np.linalg.norm(p[late, 2] - X[late, K["right_wrist"]], axis=-1)) for p in (plain, held)]
    assert err[0] > 40 and err[1] < 0.75 * err[0], err
