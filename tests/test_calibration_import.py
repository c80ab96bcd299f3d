"""Calibrations from other tools: Qualisys QCA and Pose2Sim TOML in, Pose2Sim TOML out, and the tool.

The demo's QCA is checked by what matters: body keypoints triangulated from all four cameras
reproject into each camera where MediaPipe found them, the floor is at Y = 0 and up is +Y.
"""
from __future__ import annotations

import numpy as np
import pytest

from motion.capture.calibration_formats import format_pose2sim_toml, parse_pose2sim_toml, parse_qca
from motion.capture.multiview import load_camera_group, median_reprojection_px
from motion.capture.multiview import CalibrationError
from tests.demo_data import DEMO_CAMERAS, demo_calibration_path, demo_cameras, demo_tracks, demo_video_sizes
from tools.calibrate import main as calibrate_main

QCA_CAMERA = """<camera active="1" avg-residual="0.4" serial="{name}">
  <fov_video bottom="479" left="{left}" right="639" top="0"/>
  <transform r11="1" r12="0" r13="0" r21="0" r22="1" r23="0" r31="0" r32="0" r33="1" x="{x}" y="-3000" z="1500"/>
  <intrinsic centerPointU="20480" centerPointV="15360" focalLengthU="38400" focalLengthV="38400"
     radialDistortion1="0" radialDistortion2="0" radialDistortion3="0" tangentalDistortion1="0" tangentalDistortion2="0"/>
</camera>"""


def small_qca(names=("a", "b"), left=0, broken=""):
    cams = "".join(QCA_CAMERA.format(name=n, left=left, x=500 * i) for i, n in enumerate(names))
    return f"<calibration><cameras>{cams}</cameras></calibration>".replace("focalLengthV", broken or "focalLengthV")


def test_small_qca_conversion_by_hand():
    g = parse_qca(small_qca(left=10), "x.qca.txt")
    a = g.camera("a")
    # 1/64 px units; principal point relative to the video window's left edge.
    np.testing.assert_allclose(a.K, [[600, 0, 320 - 10], [0, 600, 240], [0, 0, 1]])
    assert a.size == (630, 480)
    # Identity QTM rotation: the camera looks along lab −Z (down) with image up = lab +Y.
    # In our world (+Y = lab Z) it is 1.5 m up at lab y = −3 m, i.e. world Z = +3 m, looking down.
    np.testing.assert_allclose(a.centre(), [0.0, 1.5, 3.0], atol=1e-12)
    uv, depth = a.project(np.array([[0.0, 0.0, 3.0]]))     # the floor point straight below
    np.testing.assert_allclose(uv, [[310, 240]], atol=1e-9)
    assert depth[0] == pytest.approx(1.5)
    # Lab +Y (world −Z) is image up (−v).
    uv2, _ = a.project(np.array([[0.0, 0.0, 2.0]]))
    assert uv2[0, 1] < 240


def test_demo_qca_reads_four_cameras_with_the_floor_at_zero(shared_data):
    path = demo_calibration_path(shared_data)
    g = parse_qca(path.read_text(), str(path))
    assert g.names == list(DEMO_CAMERAS)
    cam = g.camera("cam01")
    assert cam.K[0, 0] == pytest.approx(107599.671875 / 64) and cam.size == (1088, 1920)
    heights = np.array([c.centre()[1] for c in g.cameras])
    assert np.all((heights > 1.5) & (heights < 2.3))            # on stands, above the floor
    for c in g.cameras:                                          # each looks down at the middle
        axis = c.R[2]
        assert axis[1] < -0.1 and np.dot(axis, -c.centre()) > 0.8 * np.linalg.norm(c.centre())


def test_demo_reprojection_of_four_camera_keypoints(shared_data):
    """Keypoints triangulated from all four cameras reproject where they were detected."""
    g = demo_cameras(shared_data)
    tracks = demo_tracks(shared_data)
    kp = np.stack([tracks[n].keypoints_px for n in DEMO_CAMERAS])
    conf = np.stack([tracks[n].keypoints_conf for n in DEMO_CAMERAS])
    # Frames 41-75 of cam02 have the limbs' left and right swapped (tested in test_multiview).
    frames = np.r_[0:40, 76:100]
    r = g.triangulate(kp[:, frames], conf[:, frames], max_reprojection_px=30)
    med = [float(np.nanmedian(r.errors[v])) for v in range(4)]
    # MediaPipe on this recording (faces pixelated, cam03 from behind) is good to ~5-15 px; a
    # wrong axis convention or the missing 1/64 gives hundreds.
    assert max(med) < 20.0, med
    assert r.valid.mean() > 0.9
    # The pair cam01 + cam02 (most consistent detections) agrees to a few px.
    pair = g.subset(["cam01", "cam02"]).triangulate(kp[:2, frames], conf[:2, frames], max_reprojection_px=1e9)
    assert float(np.nanmedian(pair.errors)) < 5.0
    # Up is +Y and the floor is Y = 0: ankles a little above it, the nose about 1.5 m higher.
    names = tracks["cam01"].keypoint_names
    ankles = r.points[:, [names.index("left_ankle"), names.index("right_ankle")], 1]
    assert 0.0 < np.nanmedian(ankles) < 0.25
    assert 1.2 < np.nanmedian(r.points[:, names.index("nose"), 1]) - np.nanmedian(ankles) < 1.9


def test_qualisys_yaml_pose2sim_yaml_round_trip(shared_data, tmp_path):
    src = demo_calibration_path(shared_data)
    y1, toml, y2 = tmp_path / "a.yaml", tmp_path / "b.toml", tmp_path / "c.yaml"
    sizes = [f"--image-size={n}={w}x{h}" for n, (w, h) in demo_video_sizes(shared_data).items()]
    assert calibrate_main(["import", "--from", "qualisys", str(src), "--cameras", "cam01,cam02,cam03,cam04",
                           "--crop", "topleft", *sizes, "--out", str(y1)]) == 0
    assert calibrate_main(["import", "--to", "pose2sim", str(y1), "--out", str(toml)]) == 0
    assert calibrate_main(["import", "--from", "pose2sim", str(toml), "--out", str(y2)]) == 0
    a, b = load_camera_group(y1), load_camera_group(y2)
    assert a.names == b.names == list(DEMO_CAMERAS)
    for ca, cb in zip(a.cameras, b.cameras):
        assert ca.size == cb.size
        for k in ("K", "D", "R", "t"):
            np.testing.assert_allclose(getattr(cb, k), getattr(ca, k), atol=1e-9, err_msg=f"{ca.name} {k}")
    assert [c.size for c in a.cameras] == [(1080, 1920), (1080, 1920), (1088, 1920), (1088, 1920)]
    # The same file is a stereo calibration of cam01 + cam02 for the two-camera nodes.
    assert load_camera_group(y1).stereo(0, 1).cameras[0].size == (1080, 1920)
    # The exported TOML is Pose2Sim's layout, world +Z up: cam01's centre is at lab z ≈ 1.9 m.
    import tomllib
    doc = tomllib.loads(toml.read_text())
    import cv2
    R, _ = cv2.Rodrigues(np.array(doc["cam_01"]["rotation"]))
    centre_lab = -R.T @ np.array(doc["cam_01"]["translation"])
    np.testing.assert_allclose(centre_lab, [1.4602, -1.9092, 1.8965], atol=1e-3)


def test_anipose_style_toml_reads():
    text = """
[cam_0]
name = "A"
size = [ 640, 480,]
matrix = [ [ 600.0, 0.0, 320.0,], [ 0.0, 600.0, 240.0,], [ 0.0, 0.0, 1.0,],]
distortions = [ -0.1, 0.01, 0.0, 0.0, 0.0,]
rotation = [ 0.0, 0.0, 0.0,]
translation = [ 0.0, 0.0, 3.0,]

[cam_1]
name = "B"
size = [ 640, 480,]
matrix = [ [ 600.0, 0.0, 320.0,], [ 0.0, 600.0, 240.0,], [ 0.0, 0.0, 1.0,],]
distortions = [ 0.0, 0.0, 0.0, 0.0,]
rotation = [ 0.0, 0.5, 0.0,]
translation = [ 1.0, 0.0, 3.0,]

[metadata]
adjusted = true
error = 0.7
"""
    g = parse_pose2sim_toml(text, "anipose.toml")
    assert g.names == ["A", "B"] and g.rms == pytest.approx(0.7) and g.camera("A").size == (640, 480)
    again = parse_pose2sim_toml(format_pose2sim_toml(g), "again")
    for ca, cb in zip(g.cameras, again.cameras):
        np.testing.assert_allclose(cb.R, ca.R, atol=1e-12)
        np.testing.assert_allclose(cb.t, ca.t, atol=1e-12)
    assert parse_pose2sim_toml(text, "anipose.toml", ["B", "A"]).names == ["B", "A"]


def test_errors_name_the_file_the_camera_and_the_field(tmp_path):
    with pytest.raises(CalibrationError, match=r"x\.qca\.txt: no camera 'cam9'; the file has a, b"):
        parse_qca(small_qca(), "x.qca.txt", ["a", "cam9"])
    with pytest.raises(CalibrationError, match=r"x\.qca\.txt: not valid XML at line 1"):
        parse_qca(small_qca()[:-20], "x.qca.txt")
    with pytest.raises(CalibrationError, match=r"x\.qca\.txt: camera 'a': <intrinsic> has no attribute 'focalLengthV'"):
        parse_qca(small_qca(broken="focalLengthW"), "x.qca.txt")
    with pytest.raises(CalibrationError, match=r"y\.toml: not valid TOML \(.*line 2"):
        parse_pose2sim_toml('[cam_01]\nname = "a\n', "y.toml")
    bad = format_pose2sim_toml(parse_qca(small_qca(), "x")).replace("matrix = [ [ 600.0, 0.0, 320.0], ", "matrix = [ ", 1)
    with pytest.raises(CalibrationError, match=r"y\.toml: \[cam_01\] matrix must have shape \(3, 3\)"):
        parse_pose2sim_toml(bad, "y.toml")
    no_rot = "\n".join(line for line in format_pose2sim_toml(parse_qca(small_qca(), "x")).splitlines()
                       if not line.startswith("rotation"))
    with pytest.raises(CalibrationError, match=r"y\.toml: \[cam_01\] missing key 'rotation'"):
        parse_pose2sim_toml(no_rot, "y.toml")
    with pytest.raises(CalibrationError, match=r"y\.toml: no camera 'z'; the file has a, b"):
        parse_pose2sim_toml(format_pose2sim_toml(parse_qca(small_qca(), "x")), "y.toml", ["z", "a"])


def test_tool_errors_are_one_line_exit_2(tmp_path, capsys):
    qca = tmp_path / "c.qca.txt"
    qca.write_text(small_qca())
    out = tmp_path / "o.yaml"
    assert calibrate_main(["import", "--from", "qualisys", str(qca), "--cameras", "a,q", "--out", str(out)]) == 2
    assert f"{qca}: no camera 'q'; the file has a, b" in capsys.readouterr().err
    assert calibrate_main(["import", "--from", "qualisys", str(qca), "--image-size", "a=600x480",
                           "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{qca}: camera 'a' was calibrated at 640x480 px but its images are 600x480 px" in err and "--crop" in err
    assert not out.exists()
    assert calibrate_main(["import", "--from", "qualisys", str(qca), "--image-size", "a=600x480",
                           "--crop", "centre", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "taken as the centre 600x480 crop of the sensor (principal point moved by -20, 0 px)" in printed
    assert load_camera_group(out).camera("a").K[0, 2] == pytest.approx(300.0)
    assert calibrate_main(["import", "--from", "pose2sim", str(qca), "--out", str(out)]) == 2
    assert "not valid TOML" in capsys.readouterr().err
    assert calibrate_main(["import", "--from", "qualisys", str(tmp_path / "none.qca"), "--out", str(out)]) == 2
    assert "file not found" in capsys.readouterr().err


def test_refine_on_half_the_demo_makes_the_views_agree_on_the_other_half(shared_data, tmp_path, capsys):
    """`calibrate refine`: the principal points fitted on frames 0-49 of the four demo videos; on
    frames 50-99, which it never saw, every camera reprojects the four-camera keypoints closer."""
    pytest.importorskip("mediapipe", reason="calibrate refine detects the person with MediaPipe (the pose extra)")
    from tests.demo_data import demo_left_right, demo_video

    calib, out = tmp_path / "calib.yaml", tmp_path / "refined.yaml"
    demo_cameras(shared_data).save(calib)
    videos = [f"--video={n}={demo_video(shared_data, n)}" for n in DEMO_CAMERAS]
    assert calibrate_main(["refine", str(calib), *videos, "--frames", "50", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert printed.count("principal point moved by") == 4 and f"wrote {out}" in printed
    group, _, lr = demo_left_right(shared_data)
    refined = load_camera_group(out)
    assert refined.names == group.names
    for a, b in zip(group.cameras, refined.cameras):      # only the principal points move
        np.testing.assert_allclose(a.R, b.R)
        np.testing.assert_allclose(a.t, b.t)
        np.testing.assert_allclose(a.K[[0, 1], [0, 1]], b.K[[0, 1], [0, 1]])
        assert 0 < np.hypot(*(b.K[:2, 2] - a.K[:2, 2])) < 30

    held_out = (lr.points_px[:, 50:], lr.confidence[:, 50:])
    before, after = median_reprojection_px(group, *held_out), median_reprojection_px(refined, *held_out)
    print("held-out median reprojection error per camera (px), before:", np.round(before, 1), "after:", np.round(after, 1))
    assert (after < before).all() and after.max() < 0.75 * before.max(), (before, after)


def test_refine_bad_input_is_one_line_exit_2(tmp_path, capsys):
    qca = tmp_path / "c.qca.txt"
    qca.write_text(small_qca(("a", "b", "c")))
    calib, out = tmp_path / "calib.yaml", tmp_path / "o.yaml"
    assert calibrate_main(["import", "--from", "qualisys", str(qca), "--out", str(calib)]) == 0
    capsys.readouterr()
    vids = [f"--video={n}={tmp_path / (n + '.mp4')}" for n in ("a", "b", "c")]
    cases = [
        ([str(calib), *vids[:2]], "give 3 or more cameras' videos"),
        ([str(calib), *vids[:2], f"--video=q={tmp_path / 'q.mp4'}"], f"--video names q, not among the cameras of {calib} (a, b, c)"),
        ([str(calib), *vids], f"--video a={tmp_path / 'a.mp4'}: file not found"),
        ([str(calib), *vids, "--video", "a"], "--video 'a': expected CAMERA=VIDEO"),
        ([str(calib), *vids, f"--video=a={tmp_path / 'x.mp4'}"], "--video: a camera is named twice"),
        ([str(tmp_path / "none.yaml"), *vids], "none.yaml: file not found"),
    ]
    for args, message in cases:
        assert calibrate_main(["refine", *args, "--out", str(out)]) == 2, args
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, (args, err)
    assert not out.exists()


def test_with_cameras_replaces_by_name():
    g = parse_qca(small_qca(("a", "b", "c")), "x")
    moved = g.camera("c").cropped(-5, 0, 640, 480)
    out = g.with_cameras([moved])
    assert out.names == ["a", "b", "c"] and out.camera("c") is moved and out.camera("a") is g.camera("a")


def _video(path, size, n=2):
    import cv2

    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, size)
    for _ in range(n):
        w.write(np.full((size[1], size[0], 3), 90, np.uint8))
    w.release()
    return path


def test_import_with_the_videos_checks_their_size_when_it_writes(tmp_path, capsys):
    """Issue #17: --video NAME=FILE takes a camera's image size from its video; a calibration that
    would not fit it is one line naming the video, the camera and both sizes, and no file."""
    qca = tmp_path / "c.qca.txt"
    qca.write_text(small_qca())
    out = tmp_path / "o.yaml"
    small, fits = _video(tmp_path / "a.mp4", (600, 480)), _video(tmp_path / "b.mp4", (640, 480))
    assert calibrate_main(["import", "--from", "qualisys", str(qca), "--video", f"a={small}", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{qca}: camera 'a' was calibrated at 640x480 px but its images are 600x480 px" in err and not out.exists()
    assert calibrate_main(["import", "--from", "qualisys", str(qca), "--video", f"a={small}", "--video", f"b={fits}",
                           "--crop", "topleft", "--out", str(out)]) == 0
    group = load_camera_group(out)
    assert (group.camera("a").width, group.camera("b").width) == (600, 640)
    capsys.readouterr()
    assert calibrate_main(["import", "--from", "qualisys", str(qca), "--video", f"a={small}",
                           "--image-size", "a=640x480", "--out", str(out)]) == 2
    assert f"--video a={small} is 600x480 px but --image-size says 640x480" in capsys.readouterr().err
    assert calibrate_main(["import", "--from", "qualisys", str(qca), "--video", f"z={small}", "--out", str(out)]) == 2
    assert "--video names z, not among the cameras a, b" in capsys.readouterr().err
