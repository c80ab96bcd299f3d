"""The stereo front end's two nodes, each alone in a real process (bus.harness.run_isolated):
stereo_capture's four sources (synthetic walk and BVH clip, image folder, two video files, a camera
that disconnects or is absent) and triangulate (colour and ArUco markers, markers missing from a
view, a wrong blob off its epipolar line, bad calibration files, images of the wrong size)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import zmq

from bus.harness import run_isolated
from bus.transport import RELIABLE, Subscription
from media.recordings import list_recording
from motion.body.model import Character
from motion.capture.multiview import load_camera_group
from motion.capture.synthetic import SyntheticTake, default_rig, render_stereo_pair
from msgs import EndOfStream, Flag, StereoFrame, decode
from nodes.stereo_capture import synthetic_motion

ROOT = Path(__file__).resolve().parents[1]
FPS = 12.0
N_PAIRS = 12


def stereo_frames(pairs, stamps=None, source="test") -> list[tuple[str, StereoFrame]]:
    stamps = np.arange(len(pairs)) / 30.0 if stamps is None else stamps
    return [("cap/frames", StereoFrame(seq=i, stamp=float(stamps[i]), left=l, right=r, frame_index=i, source=source))
            for i, (l, r) in enumerate(pairs)]


def triangulate(calibration: Path, feed, **params):
    return run_isolated("triangulate", "tri", {"calibration": str(calibration), **params}, feed,
                        {"frames": "cap/frames"}, timeout_s=60)


def rendered_walk(n: int, noise_sigma: float = 2.0, seed: int = 3, markers=None):
    """n pairs of the generated walk as the synthetic source renders them: (rig, stamps, truth, pairs).
    markers(i, truth_i) -> (left markers, right markers) lets a test move or hide markers per view."""
    character = Character()
    take = SyntheticTake(default_rig(character=character), *synthetic_motion("", 30.0, n / 30.0, seed, character),
                         noise_sigma=noise_sigma, seed=seed)
    if markers is None:
        pairs = [take.pair(i) for i in range(n)]
    else:
        pairs = []
        for i in range(n):
            # Per-view markers, which a take does not draw: each view rendered with its own (same rng).
            ml, mr = markers(i, take.truth[i])
            left, right = render_stereo_pair(take.rig, take.body(i), ml, take.marker_radius_m, noise_sigma, take.rng)
            if mr is not None:
                _, right = render_stereo_pair(take.rig, take.body(i), mr, take.marker_radius_m, noise_sigma, take.rng)
            pairs.append((left, right))
    return take.rig, take.stamps[:n], take.truth[:n], pairs


# ---- stereo_capture: synthetic ----------------------------------------------------------------

@pytest.fixture(scope="module")
def synthetic_run():
    d = Path(tempfile.mkdtemp(prefix="stereo-nodes-"))
    params = {"source": "synthetic", "duration_s": N_PAIRS / FPS, "fps": FPS, "seed": 5, "noise_sigma": 2.0,
              "calibration_out": str(d / "calib" / "calib.yaml"), "save_dir": str(d / "rec")}
    res = run_isolated("stereo_capture", "cap", params, [], {}, timeout_s=90)
    assert res.returncode == 0, res.log
    yield d, res
    import shutil
    shutil.rmtree(d, ignore_errors=True)


def test_synthetic_source_publishes_pairs_truth_calibration_and_a_recording(synthetic_run):
    d, res = synthetic_run
    frames, truth, joints = res.outputs["frames"], res.outputs["truth"], res.outputs["truth_joints"]
    assert len(frames) == len(truth) == len(joints) == N_PAIRS
    assert set(res.eos) == {"frames", "left", "right", "preview", "preview_left", "preview_right", "truth", "truth_joints"}
    assert [m.frame_index for m in frames] == list(range(N_PAIRS))
    np.testing.assert_allclose([m.stamp for m in frames], np.arange(N_PAIRS) / FPS)
    assert all(m.left.shape == (480, 640, 3) and m.right.shape == (480, 640, 3) for m in frames)
    # The truth is the generated walk of the same seed; the calibration is the rig's.
    stamps, want, _, want_joints = synthetic_motion("", FPS, N_PAIRS / FPS, 5, Character())
    np.testing.assert_allclose(np.concatenate([m.positions for m in truth]), want)
    np.testing.assert_allclose(np.concatenate([m.values for m in joints]), want_joints)
    calib, rig = load_camera_group(d / "calib" / "calib.yaml").file_values(), default_rig().calibration.file_values()
    for key in ("K1", "K2", "R", "T", "R_world", "t_world"):
        np.testing.assert_allclose(calib[key], rig[key], atol=1e-9, err_msg=key)
    assert not [p for p in (d / "calib").iterdir() if p.name != "calib.yaml"], "temporary calibration left over"
    # save_dir: a stereo recording folder that reads back pixel for pixel, with its timestamps.
    left, right, ts = list_recording(str(d / "rec"))
    assert len(left) == len(right) == N_PAIRS
    np.testing.assert_allclose(ts, np.arange(N_PAIRS) / FPS)
    for k in (0, N_PAIRS - 1):
        assert np.array_equal(cv2.imread(str(left[k])), frames[k].left)
        assert np.array_equal(cv2.imread(str(right[k])), frames[k].right)


def test_synthetic_source_renders_a_real_bvh_clip_in_view(mocap_clips, tmp_path):
    clip = mocap_clips[0]
    params = {"source": "synthetic", "motion": str(clip), "fps": 30.0, "max_frames": 3, "noise_sigma": 0.0,
              "calibration_out": str(tmp_path / "calib.yaml")}
    res = run_isolated("stereo_capture", "cap", params, [], {}, timeout_s=90)
    assert res.returncode == 0, res.log
    assert len(res.outputs["frames"]) == len(res.outputs["truth"]) == 3
    assert res.outputs["truth_joints"] == [] and "truth_joints" in res.eos     # no joint truth for a clip
    np.testing.assert_allclose([m.stamp for m in res.outputs["frames"]], np.arange(3) / 30.0, atol=1e-4)
    # The whole clip, re-centred on the walkway, stays inside both images.
    _, truth, body, _ = synthetic_motion(str(clip), 30.0, 0.0, 0, Character())
    calib = load_camera_group(tmp_path / "calib.yaml")
    (uvl, uvr), depth = calib.project(truth.reshape(-1, 3)), calib.depths(truth.reshape(-1, 3))
    for uv in (uvl, uvr):
        assert (uv >= 0).all() and (uv[:, 0] < 640).all() and (uv[:, 1] < 480).all()
    assert (depth > 3.0).all()
    np.testing.assert_allclose(res.outputs["truth"][2].positions[0], truth[2])
    assert {"LeftShoulder", "RightHip", "LeftElbow", "RightKnee"} <= set(body)   # the actor's own body
    # A marker of every effector is drawn in the first left image (its hue at the projected centre).
    hsv = cv2.cvtColor(res.outputs["frames"][0].left, cv2.COLOR_BGR2HSV)
    visible = [hsv[int(round(v)), int(round(u)), 1] > 200 for u, v in uvl[:5]]
    assert sum(visible) >= 3


def test_synthetic_source_names_a_bad_motion_file(tmp_path):
    bad = tmp_path / "walk.bvh"
    bad.write_text("HIERARCHY\nROOT hip\n{\n")
    res = run_isolated("stereo_capture", "cap", {"source": "synthetic", "motion": str(bad),
                                                 "calibration_out": str(tmp_path / "c.yaml")}, [], {}, timeout_s=60)
    assert res.returncode == 1 and "setup failed" in res.log and str(bad) in res.log
    assert res.outputs["frames"] == []


# ---- stereo_capture: image folder -------------------------------------------------------------

def test_images_source_replays_a_recording_losslessly(synthetic_run):
    d, synth = synthetic_run
    res = run_isolated("stereo_capture", "cap", {"source": "images", "path": str(d / "rec")}, [], {}, timeout_s=60)
    assert res.returncode == 0, res.log
    frames = res.outputs["frames"]
    assert len(frames) == N_PAIRS and res.outputs["truth"] == []
    np.testing.assert_allclose([m.stamp for m in frames], np.arange(N_PAIRS) / FPS)   # from timestamps.csv
    for a, b in zip(frames, synth.outputs["frames"]):
        assert a.frame_index == b.frame_index and a.source == "images"
        assert np.array_equal(a.left, b.left) and np.array_equal(a.right, b.right)


def _copy_recording(src: Path, dst: Path, n: int) -> Path:
    for side in ("left", "right"):
        (dst / side).mkdir(parents=True)
        for p in sorted((src / side).iterdir())[:n]:
            (dst / side / p.name).write_bytes(p.read_bytes())
    return dst


def test_images_source_skips_bad_pairs_and_goes_on(synthetic_run, tmp_path):
    d, _ = synthetic_run
    rec = _copy_recording(d / "rec", tmp_path / "rec", 5)
    (rec / "right" / "000001.png").write_bytes(b"\x89PNG\r\n\x1a\n not really a png")
    small = cv2.resize(cv2.imread(str(rec / "left" / "000003.png")), (320, 240))
    cv2.imwrite(str(rec / "left" / "000003.png"), small)
    res = run_isolated("stereo_capture", "cap", {"source": "images", "path": str(rec), "fps": 10.0}, [], {},
                       timeout_s=60)
    assert res.returncode == 0, res.log
    assert [m.frame_index for m in res.outputs["frames"]] == [0, 2, 4]
    np.testing.assert_allclose([m.stamp for m in res.outputs["frames"]], [0.0, 0.2, 0.4])  # no timestamps.csv
    assert f"{rec / 'right' / '000001.png'}: unreadable image" in res.log
    assert "pair 3" in res.log and "320x240" in res.log and "640x480" in res.log


@pytest.mark.parametrize("case", ["counts", "no_right", "empty", "timestamps"])
def test_images_source_rejects_a_bad_folder_by_name(synthetic_run, tmp_path, case):
    d, _ = synthetic_run
    rec = _copy_recording(d / "rec", tmp_path / "rec", 3)
    expect = {"counts": "left/ has 3 images but right/ has 2", "no_right": "no right/ folder",
              "empty": "no images in left/ and right/", "timestamps": "timestamps.csv:3: expected an integer frame"}
    if case == "counts":
        (rec / "right" / "000002.png").unlink()
    elif case == "no_right":
        for p in (rec / "right").iterdir():
            p.unlink()
        (rec / "right").rmdir()
    elif case == "empty":
        for p in list((rec / "left").iterdir()) + list((rec / "right").iterdir()):
            p.unlink()
    else:
        (rec / "timestamps.csv").write_text("frame,time\n0,0.0\none,0.1\n2,0.2\n")
    res = run_isolated("stereo_capture", "cap", {"source": "images", "path": str(rec)}, [], {}, timeout_s=60)
    assert res.returncode == 1, res.log
    assert "setup failed" in res.log and str(rec) in res.log and expect[case] in res.log
    assert res.outputs["frames"] == []


# ---- stereo_capture: video files and cameras ----------------------------------------------------

def _write_video(path: Path, n: int, size=(160, 120), fps: float = 10.0, shift: int = 0) -> list[np.ndarray]:
    """An MP4 of a bright square moving across a grey field; returns the frames written."""
    w, h = size
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    assert out.isOpened(), "this OpenCV build cannot write MP4 (mp4v)"
    frames = []
    for i in range(n):
        img = np.full((h, w, 3), 90, np.uint8)
        x = 10 + 8 * i + shift
        cv2.rectangle(img, (x, 40), (x + 30, 70), (40, 200, 240), -1)
        out.write(img)
        frames.append(img)
    out.release()
    return frames


def test_video_source_reads_two_files_in_step(tmp_path):
    lw = _write_video(tmp_path / "left.mp4", 8)
    rw = _write_video(tmp_path / "right.mp4", 8, shift=12)
    res = run_isolated("stereo_capture", "cap", {"source": "video", "left": str(tmp_path / "left.mp4"),
                                                 "right": str(tmp_path / "right.mp4")}, [], {}, timeout_s=60)
    assert res.returncode == 0, res.log
    frames = res.outputs["frames"]
    assert [m.frame_index for m in frames] == list(range(8))
    np.testing.assert_allclose([m.stamp for m in frames], np.arange(8) / 10.0, atol=1e-6)
    for m, a, b in zip(frames, lw, rw):
        assert m.left.shape == (120, 160, 3) and m.source == "video"
        # Lossy codec: close to what was written, and the right file is the right file.
        assert np.abs(m.left.astype(int) - a).mean() < 6 and np.abs(m.right.astype(int) - b).mean() < 6
        assert np.abs(m.left.astype(int) - b).mean() > np.abs(m.left.astype(int) - a).mean() + 2


def test_video_source_names_a_missing_file(tmp_path):
    _write_video(tmp_path / "left.mp4", 2)
    res = run_isolated("stereo_capture", "cap", {"source": "video", "left": str(tmp_path / "left.mp4"),
                                                 "right": str(tmp_path / "nope.mp4")}, [], {}, timeout_s=60)
    assert res.returncode == 1 and f"{tmp_path / 'nope.mp4'}: right video file not found" in res.log


def test_video_source_loops_with_the_stamps_going_on(tmp_path):
    # loop: the pair again from its start, the stamps and indices going on (a soak on a short take),
    # until max_frames; each pass the same images as the first
    lw = _write_video(tmp_path / "left.mp4", 5)
    _write_video(tmp_path / "right.mp4", 5, shift=12)
    res = run_isolated("stereo_capture", "cap", {"source": "video", "left": str(tmp_path / "left.mp4"),
                                                 "right": str(tmp_path / "right.mp4"), "loop": True,
                                                 "max_frames": 13}, [], {}, timeout_s=60)
    assert res.returncode == 0, res.log
    frames = res.outputs["frames"]
    assert [m.frame_index for m in frames] == list(range(13))
    np.testing.assert_allclose([m.stamp for m in frames], np.arange(13) / 10.0, atol=1e-6)
    for i, m in enumerate(frames):
        assert np.abs(m.left.astype(int) - lw[i % 5]).mean() < 6
    # only the pair of videos loops; elsewhere the parameter is an error naming the source
    res = run_isolated("stereo_capture", "cap", {"source": "synthetic", "loop": True}, [], {}, timeout_s=60)
    assert res.returncode != 0 and "parameter loop works with source video" in res.log


def test_camera_that_disconnects_is_reopened_and_the_stream_goes_on(tmp_path):
    # A device that delivers 5 frames and then nothing, as an unplugged camera: a video file opened
    # through the camera path; side-by-side (right empty), so each frame splits into two halves.
    written = _write_video(tmp_path / "sbs.mp4", 5, size=(320, 120))
    res = run_isolated("stereo_capture", "cap", {"source": "camera", "left": str(tmp_path / "sbs.mp4"),
                                                 "max_frames": 12, "retry_s": 0.05}, [], {}, timeout_s=60)
    assert res.returncode == 0, res.log
    frames = res.outputs["frames"]
    assert [m.frame_index for m in frames] == list(range(12))
    assert all(m.left.shape == (120, 160, 3) and m.right.shape == (120, 160, 3) for m in frames)
    assert np.all(np.diff([m.stamp for m in frames]) >= 0)
    assert res.log.count("stopped delivering") == 2 and "(disconnect 2); reopening" in res.log
    # After each reconnect the device starts again from its first frame.
    for k in (0, 5, 10):
        assert np.abs(frames[k].left.astype(int) - written[0][:, :160]).mean() < 6
        assert np.abs(frames[k].right.astype(int) - written[0][:, 160:]).mean() < 6


def test_camera_pair_of_two_devices(tmp_path):
    # Two "devices" (files opened through the camera path): grabbed together, one pair per grab.
    lw = _write_video(tmp_path / "a.mp4", 6)
    rw = _write_video(tmp_path / "b.mp4", 6, shift=12)
    res = run_isolated("stereo_capture", "cap", {"source": "camera", "left": str(tmp_path / "a.mp4"),
                                                 "right": str(tmp_path / "b.mp4"), "max_frames": 4}, [], {},
                       timeout_s=60)
    assert res.returncode == 0, res.log
    frames = res.outputs["frames"]
    assert len(frames) == 4 and all(m.source == "camera" for m in frames)
    for m, a, b in zip(frames, lw, rw):
        assert np.abs(m.left.astype(int) - a).mean() < 6 and np.abs(m.right.astype(int) - b).mean() < 6


def test_absent_camera_is_retried_until_the_node_is_stopped(tmp_path):
    """No such device: the node reports it and keeps retrying (the graph keeps running) until SIGTERM,
    then ends its streams with an end-of-stream and exits 0."""
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    ctx = zmq.Context()
    sub = Subscription(ctx, "frames", "cam/frames", f"ipc://{run_dir}/cam.r", RELIABLE, hwm=0)
    log = open(tmp_path / "node.log", "w+b")
    proc = subprocess.Popen([sys.executable, "-m", "nodes.stereo_capture", "--id", "cam", "--run-dir", str(run_dir),
                             "--set", "source=camera", "--set", f"left={tmp_path / 'no-such-camera'}",
                             "--set", "right=", "--set", "retry_s=0.1"],
                            stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, cwd=ROOT,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)), start_new_session=True)
    try:
        deadline = time.monotonic() + 30
        text = ""
        while text.count("not available") < 3 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.1)
            text = (tmp_path / "node.log").read_text(errors="replace")
        assert proc.poll() is None, f"the node gave up instead of retrying:\n{text}"
        assert "not available (attempt 3)" in text, text
        proc.send_signal(signal.SIGTERM)
        eos = None
        end = time.monotonic() + 20
        while eos is None and time.monotonic() < end:
            if sub.socket.poll(100):
                for frames in sub.recv_ready():
                    m = decode(frames, None, "cam/frames")
                    assert isinstance(m, EndOfStream), "an absent camera published a pair"
                    eos = m
        sub.close()                      # the node exits once its consumers have their end-of-stream
        rc = proc.wait(timeout=20)
        text = (tmp_path / "node.log").read_text(errors="replace")
        assert rc == 0, text
        assert eos is not None and eos.reason == "stopped" and eos.last_seq == -1
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        sub.close()
        ctx.destroy(linger=0)


# ---- triangulate ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def calibration_file():
    d = Path(tempfile.mkdtemp(prefix="stereo-calib-"))
    default_rig().calibration.save(d / "calib.yaml")
    yield d / "calib.yaml"
    import shutil
    shutil.rmtree(d, ignore_errors=True)


def test_triangulate_colour_markers_of_rendered_pairs(calibration_file):
    rig, stamps, truth, pairs = rendered_walk(10)
    res = triangulate(calibration_file, stereo_frames(pairs, stamps))
    assert res.returncode == 0, res.log
    eff, det = res.outputs["effectors"], res.outputs["detections"]
    assert len(eff) == len(det) == 10 and set(res.eos) == {"effectors", "detections"}
    pos = np.concatenate([m.positions for m in eff])
    valid = np.concatenate([m.valid for m in eff])
    flags = np.concatenate([m.flags for m in eff])
    conf = np.concatenate([m.confidence for m in eff])
    np.testing.assert_allclose([m.stamp for m in eff], stamps)
    assert valid.mean() > 0.7
    err = np.linalg.norm(pos - truth, axis=-1)
    assert np.median(err[valid]) < 0.003 and err[valid].max() < 0.08      # world frame, metres
    assert np.isnan(pos[~valid]).all() and (flags[~valid] == Flag.MISSING).all() and (conf[~valid] == 0).all()
    assert (flags[valid] == Flag.OK).all() and (conf[valid] > 0).all()
    found_both = np.concatenate([m.found_left & m.found_right for m in det])
    assert (valid <= found_both).all()
    rep = np.concatenate([m.reprojection_error for m in det])
    assert np.isnan(rep[~found_both]).all() and (rep[valid] < 3.0).all()
    assert "10 pairs; valid per effector" in res.log


def test_triangulate_invalidates_markers_missing_from_a_view_or_off_the_epipolar_line(calibration_file):
    def markers(i, t):
        right = t.copy()
        if i in (1, 2):
            right[2] = np.nan            # RightHand hidden from the right camera
        if i == 3:
            right[0] += (0.0, 0.35, 0.0)  # the right camera sees a red blob 35 cm above the head
        return t, right
    rig, stamps, truth, pairs = rendered_walk(5, markers=markers)
    res = triangulate(calibration_file, stereo_frames(pairs, stamps))
    assert res.returncode == 0, res.log
    pos = np.concatenate([m.positions for m in res.outputs["effectors"]])
    valid = np.concatenate([m.valid for m in res.outputs["effectors"]])
    flags = np.concatenate([m.flags for m in res.outputs["effectors"]])
    det = res.outputs["detections"]
    assert not valid[1, 2] and not valid[2, 2] and np.isnan(pos[1:3, 2]).all()
    assert (flags[1:3, 2] == Flag.MISSING).all()
    assert det[1].found_left[0, 2] and not det[1].found_right[0, 2]
    assert not valid[3, 0] and np.isnan(pos[3, 0]).all() and det[3].found_right[0, 0]   # off its epipolar line
    assert valid[0, 0] and valid[4, 0] and valid[3, 1:].sum() >= 3
    assert "RightHand" in res.log and "not_in_right 2" in res.log and "off_epipolar 1" in res.log


def _aruco_patch(marker_id: int, side: int) -> np.ndarray:
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    marker = cv2.aruco.generateImageMarker(dictionary, marker_id, side)
    quiet = side // 3
    patch = np.full((side + 2 * quiet, side + 2 * quiet), 255, np.uint8)
    patch[quiet:quiet + side, quiet:quiet + side] = marker
    return cv2.cvtColor(patch, cv2.COLOR_GRAY2BGR)


def paste_aruco(image: np.ndarray, centres: np.ndarray, ids, side: int = 36) -> np.ndarray:
    """DICT_4X4_50 markers `ids` pasted with their centre at sub-pixel `centres` (N, 2); NaN: not pasted."""
    out = image.copy()
    h, w = out.shape[:2]
    for (u, v), marker_id in zip(centres, ids):
        if not np.isfinite([u, v]).all():
            continue
        patch = _aruco_patch(marker_id, side)
        c = (patch.shape[0] - 1) / 2.0
        M = np.array([[1.0, 0.0, u - c], [0.0, 1.0, v - c]])
        cv2.warpAffine(patch, M, (w, h), dst=out, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_TRANSPARENT)
    return out


def test_triangulate_aruco_markers_at_projected_positions(calibration_file):
    calib = load_camera_group(calibration_file)
    # An actor with arms and legs spread, facing between the two cameras (so the markers stay
    # apart in both views), moving a little per frame.
    centres = calib.centres()
    facing = centres.mean(axis=0) * (1.0, 0.0, 1.0)
    facing /= np.linalg.norm(facing)
    side = np.cross((0.0, 1.0, 0.0), facing)
    up = np.array([0.0, 1.0, 0.0])
    base = np.array([1.9 * up, 1.1 * up + 0.8 * side, 1.1 * up - 0.8 * side, 0.1 * up + 0.5 * side,
                     0.1 * up - 0.5 * side])
    rng = np.random.default_rng(1)
    truth, pairs = [], []
    for i in range(4):
        t = base + rng.normal(0, 0.02, base.shape) + 0.1 * i * facing
        uvl, uvr = calib.project(t)
        for uv in (uvl, uvr):       # the test's own premise: markers inside the image, well apart
            assert ((uv > 40) & (uv < (600, 440))).all()
            gaps = np.abs(uv[:, None] - uv[None]).max(axis=-1) + np.eye(5) * 1e3
            assert gaps.min() > 36 * 5 / 3 + 4, "pasted markers (with their white margin) would overlap"
        if i == 2:
            uvr[3] = np.nan              # LeftFoot's marker not seen by the right camera
        bg = np.full((480, 640, 3), 120, np.uint8)
        pairs.append((paste_aruco(bg, uvl, range(5)), paste_aruco(bg, uvr, range(5))))
        truth.append(t)
    truth = np.array(truth)
    res = triangulate(calibration_file, stereo_frames(pairs), detector="aruco")
    assert res.returncode == 0, res.log
    pos = np.concatenate([m.positions for m in res.outputs["effectors"]])
    valid = np.concatenate([m.valid for m in res.outputs["effectors"]])
    expect = np.ones((4, 5), bool)
    expect[2, 3] = False
    assert np.array_equal(valid, expect), res.log
    assert np.isnan(pos[2, 3]).all()
    assert np.abs(pos[valid] - truth[valid]).max() < 0.01      # through the world transform


def _write_calibration(path: Path, skip=()) -> None:
    c = default_rig().calibration
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
    for key, value in c.file_values().items():
        if key not in skip:
            fs.write(key, value)
    fs.release()


@pytest.mark.parametrize("case", ["missing", "not_yaml", "no_T"])
def test_triangulate_stops_clearly_on_a_bad_calibration(tmp_path, case):
    path = tmp_path / f"{case}.yaml"
    expect = {"missing": "calibration file not found", "not_yaml": "not an OpenCV FileStorage",
              "no_T": "missing key 'T'"}[case]
    if case == "not_yaml":
        path.write_text("K1: [1, 2\n::: {{{ this is not yaml\n")
    elif case == "no_T":
        _write_calibration(path, skip=("T",))
    img = np.full((480, 640, 3), 96, np.uint8)
    res = triangulate(path, stereo_frames([(img, img)] * 3))
    assert res.returncode == 2, res.log                   # a configuration error: not respawned
    assert f"{path}" in res.log and expect in res.log and res.log.count(expect) == 1
    assert res.outputs["effectors"] == [] and res.eos["effectors"].reason == "stopped"


def test_triangulate_skips_a_pair_of_the_wrong_size_and_goes_on(calibration_file):
    rig, stamps, truth, pairs = rendered_walk(3)
    pairs[1] = tuple(cv2.resize(img, (320, 240)) for img in pairs[1])   # a StereoFrame's two views share a size
    res = triangulate(calibration_file, stereo_frames(pairs, stamps))
    assert res.returncode == 0, res.log
    eff = res.outputs["effectors"]
    np.testing.assert_allclose([m.stamp for m in eff], stamps[[0, 2]])
    assert "pair 1" in res.log and "left image is 320x240 px" in res.log and str(calibration_file) in res.log
    assert "640x480" in res.log
    assert np.concatenate([m.valid for m in eff]).sum() >= 7
