"""graphs/video.yaml end to end: two video files -> one pose_detector per camera -> triangulate
(detector=pose) -> the offline pipeline -> the renderer's BVH, video and report.

On the Pose2Sim demo (cam01 + cam02, skips without ../shared), on rendered videos with no person
in them (everything missing, nothing zero, the graph ends cleanly; runs anywhere) and on bad input
(a file that is not a video; videos whose size is not the calibration's)."""
from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np

from motion.body.model import EFFECTORS
from motion.capture.synthetic import default_rig
from msgs import EndOfStream
from tests.conftest import ROOT


def run_video_graph(left, right, calibration, out, *extra, timeout=240, graph="video.yaml"):
    cmd = [sys.executable, "launch.py", str(ROOT / "graphs" / graph), "--no-progress",
           "--set", f"capture.left={left}", "--set", f"capture.right={right}",
           "--set", f"triangulate.calibration={calibration}", "--set", f"renderer.out_dir={out}", *extra]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    return res, res.stdout + res.stderr


def video_frames(path) -> int:
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    return n


def test_demo_two_cameras_become_a_character(shared_data, tmp_path):
    from tests.demo_data import demo_cameras, demo_video

    calib = tmp_path / "calib.yaml"
    demo_cameras(shared_data).save(calib)            # all four cameras; the graph picks the pair by name
    res, log = run_video_graph(demo_video(shared_data, "cam01"), demo_video(shared_data, "cam02"), calib,
                               tmp_path / "out", "--set", "triangulate.cameras=[cam01, cam02]")
    assert res.returncode == 0, log[-4000:]
    out = tmp_path / "out"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames_in"] == 100 and summary["frames_out"] == 100     # every frame of the demo
    bvh = (out / "motion.bvh").read_text()
    assert "HIERARCHY" in bvh and "Frames: 100" in bvh
    assert video_frames(out / "video.mp4") == 100
    cap = cv2.VideoCapture(str(out / "video.mp4"))
    assert cap.get(cv2.CAP_PROP_FRAME_HEIGHT) == 480 and cap.get(cv2.CAP_PROP_FRAME_WIDTH) > 480 + 2 * 200
    # Per effector: every frame accounted for, most of them kept, the rest with a reason.
    missing = summary["missing_by_effector"]
    assert set(missing) == set(EFFECTORS)
    for e, c in missing.items():
        assert c["frames"] == 100
        assert c["ok"] >= 40, (e, c)
        assert sum(v for k, v in c.items() if k != "frames") == 100, (e, c)   # clamped: kept, moved
    assert missing["Head"]["ok"] >= 90
    report = (out / "report.html").read_text()
    assert "Frames per effector" in report and "LeftFoot" in report
    # The detectors ran as their own processes, one per camera.
    assert "[pose_left]" in log and "[pose_right]" in log and "camera left: 100 frames" in log


def _blank_video(path, n=12, size=(640, 480), fps=30.0, seed=0):
    """An MP4 of an empty, slightly noisy room: no person anywhere."""
    rng = np.random.default_rng(seed)
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    assert w.isOpened()
    for i in range(n):
        img = np.full((size[1], size[0], 3), (96, 104, 110), np.uint8)
        cv2.rectangle(img, (0, size[1] * 2 // 3), (size[0], size[1]), (60, 70, 80), -1)   # a floor
        img = np.clip(img + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8)
        w.write(img)
    w.release()


def test_rendered_videos_with_no_person_everything_missing_nothing_zero(tmp_path):
    from bus.record import read_log

    _blank_video(tmp_path / "a.mp4", seed=1)
    _blank_video(tmp_path / "b.mp4", seed=2)
    calib = tmp_path / "calib.yaml"
    default_rig().calibration.save(calib)
    res, log = run_video_graph(tmp_path / "a.mp4", tmp_path / "b.mp4", calib, tmp_path / "out",
                               "--record", str(tmp_path / "run.mcap"))
    # no frame could be triangulated: exit 1 with one line saying why (issue #17), no CSV or BVH
    assert res.returncode == 1, log[-4000:]
    assert "no frame could be triangulated: 12 frame(s) of " in log and "left: no person 60" in log, log[-4000:]
    assert not (tmp_path / "out" / "joints.csv").exists() and "outputs written" not in log
    assert "camera left: 12 frames, no person in 12" in log and "camera right: 12 frames, no person in 12" in log
    # Every frame reaches triangulate and leaves it all missing: NaN and flagged, never zero.
    eff = [m.msg for m in read_log(str(tmp_path / "run.mcap"), {"triangulate/effectors"})
           if not isinstance(m.msg, EndOfStream)]
    assert sum(len(m.stamps) for m in eff) == 12
    for m in eff:
        assert np.isnan(m.positions).all() and not m.valid.any() and (m.confidence == 0).all()
    # The report still says why, per effector, from what triangulate measured.
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    for e in EFFECTORS:
        assert summary["missing_by_effector"][e] == {"frames": 12, "ok": 0, "left: no person": 12}, e
    assert "Frames per effector" in (tmp_path / "out" / "report.html").read_text()


def test_a_file_that_is_not_a_video_is_named_and_the_graph_ends(tmp_path):
    bad = tmp_path / "broken.mp4"
    bad.write_text("not a video")
    _blank_video(tmp_path / "b.mp4", n=3)
    calib = tmp_path / "calib.yaml"
    default_rig().calibration.save(calib)
    res, log = run_video_graph(bad, tmp_path / "b.mp4", calib, tmp_path / "out", timeout=120)
    assert res.returncode == 1, log[-3000:]
    assert f"{bad}: cannot be opened as a video (left camera)" in log
    # no run happened: no CSV, summary or report pretends one did (issue #17)
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
    assert "outputs written" not in log


def test_videos_of_another_size_than_the_calibration_are_named(tmp_path):
    _blank_video(tmp_path / "a.mp4", n=4, size=(320, 240))
    _blank_video(tmp_path / "b.mp4", n=4, size=(320, 240))
    calib = tmp_path / "calib.yaml"
    default_rig().calibration.save(calib)                        # 640x480
    res, log = run_video_graph(tmp_path / "a.mp4", tmp_path / "b.mp4", calib, tmp_path / "out", timeout=120)
    # issue #17: found at the first frame, one message naming the file, the camera and both sizes, the
    # graph stopped with exit 2, nothing written (it said 'outputs written' with empty CSVs before)
    errors = [ln for ln in log.splitlines() if "[triangulate] ERROR" in ln]
    assert len(errors) == 1, log[-3000:]
    assert any(f"{tmp_path / v}, frame 0 ({side} camera, calibrated as {cam}): the image is 320x240 px but {calib} "
               f"was calibrated for {cam} at 640x480 px" in errors[0]
               for v, side, cam in (("a.mp4", "left", "camera 1"), ("b.mp4", "right", "camera 2"))), errors
    assert res.returncode == 2, log[-3000:]
    assert "outputs written" not in log and not (tmp_path / "out" / "joints.csv").exists()


def test_live_pose_graph_on_the_demo_played_in_real_time(shared_data, tmp_path):
    """graphs/live_pose.yaml with the demo's videos standing in for the cameras, at their own 60 fps:
    each detector drops the frames it cannot keep up with (latest), the two need not drop the same
    ones; every frame triangulate sees is accounted for (a partner, or "no partner frame")."""
    from tests.demo_data import demo_cameras, demo_video

    calib = tmp_path / "calib.yaml"
    demo_cameras(shared_data).stereo("cam01", "cam02").save(calib)
    res, log = run_video_graph(demo_video(shared_data, "cam01"), demo_video(shared_data, "cam02"), calib,
                               tmp_path / "out", "--set", "capture.source=video", "--set", "capture.speed=1",
                               "--set", "renderer.video=false", graph="live_pose.yaml")
    # 1.7 s of take, shorter than the live warm-up: the body is estimated at its end (issue #17), from what
    # the detectors kept up with, complete (0) or degraded (3: a limb too seldom seen); 1 if not even
    # min_head_frames of the head came through on a loaded machine
    assert res.returncode in (0, 1, 3), log[-4000:]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    counts = summary["missing_by_effector"]["Head"]
    # How many frames the detectors keep up with depends on the machine and its load (59 of 100 here
    # idle, 34 with other work on the 2 cores), so the counts are bounded by what they must add up to,
    # not by a rate: every frame seen is either triangulated or says why not, and the demo's head,
    # always in view, is missing only for want of the other camera's frame (or hardly ever).
    assert 5 <= counts["frames"] <= 100
    assert sum(v for k, v in counts.items() if k != "frames") == counts["frames"]
    assert counts["ok"] >= 1
    # held: seen, the animation held a joint above it there (the trunk not solved: flags.csv's word)
    assert counts["ok"] + counts.get("held", 0) + counts.get("no partner frame", 0) >= 0.9 * counts["frames"], counts
    if "no partner frame" in counts:
        assert "keypoints of the" in log and "camera only (no partner frame" in log


def _four_camera_reference(shared_data):
    """The five effectors from all four demo cameras, left/right fixed over the whole clip (T, 5, 3)."""
    from tests.demo_data import demo_left_right

    group, _, lr = demo_left_right(shared_data)
    ref = group.triangulate(lr.points_px, lr.confidence)
    return np.where(ref.valid[..., None], ref.points, np.nan)


def test_a_pair_with_a_back_view_keeps_left_and_right_and_lands_near_the_four_cameras(shared_data, tmp_path):
    """cam01 + cam03: cam03 films the person's back. Decided frame by frame, one wrong early
    left/right decision used to swap the whole take (every hand and foot a metre off); decided over
    the whole take (graphs/video.yaml) the labels are the four cameras', and the character's
    effectors (turned back from the graph's heading) land within loose bounds of the four-camera result."""
    from motion.body.model import rotation_about_y
    from motion.formats.tables import parse_positions_csv
    from tests.demo_data import demo_cameras, demo_video

    calib = tmp_path / "calib.yaml"
    demo_cameras(shared_data).save(calib)
    res, log = run_video_graph(demo_video(shared_data, "cam01"), demo_video(shared_data, "cam03"), calib,
                               tmp_path / "out", "--set", "triangulate.cameras=[cam01, cam03]")
    assert res.returncode == 0, log[-4000:]
    out = tmp_path / "out"
    summary = json.loads((out / "summary.json").read_text())
    # cam03 does not see the right wrist for much of the clip: with the labels right, that is the
    # hand the pair misses (frame by frame it was the left: 44 of 100 kept)
    missing = summary["missing_by_effector"]
    assert missing["RightHand"]["ok"] < missing["LeftHand"]["ok"], missing
    _, eff, _, _ = parse_positions_csv((out / "effectors.csv").read_text())
    world = eff @ rotation_about_y(summary["heading_deg"])          # the graph turned the take to face +Z
    ref = _four_camera_reference(shared_data)
    d = np.linalg.norm(world - ref, axis=-1)                         # (T, 5), NaN where either is missing
    med = np.nanmedian(d, axis=0)
    print("cam01 + cam03 after the pipeline, median distance to the four cameras (mm):", np.round(1000 * med))
    # measured: head 39, hands 31 / 80, feet 58 / 40 mm with the graph's decision over the whole take
    # and the head and hands holding the take's bone lengths (hands 34 / 91 mm without)
    # (left_right_window 0); over a trailing window of 30 frames the feet were 101 / 362 mm (from the
    # back, the frames before a stretch cannot always tell the feet apart; the frames after it can),
    # frame by frame (left_right_window 1) the hands 1035 / 1058 mm (bench/RESULTS.md "Markerless video").
    assert "left/right decided over the whole take (100 frames seen by both cameras)" in log
    assert "bone lengths over the take: head-left shoulder 0." in log
    assert med[0] < 0.1 and med[1] < 0.15 and med[2] < 0.15 and med[3] < 0.12 and med[4] < 0.12, med
