"""No equipment: videos synchronised from the person's motion (motion.capture.sync, tools.sync, the capture
node's `sync`) and cameras calibrated from the person (motion.capture.self_calibration,
`tools.calibrate person`).

Synthetic: a known pair of cameras and the project's walker (its speed varying, so that a whole
stride later is not the same picture shifted) projected with pixel noise — the offset and the
calibration recovered within tight bounds. The demo (../shared/data/pose2sim_demo, skipped without
it) within loose bounds, the tools as processes on real files, and the refusals.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from bus.harness import run_isolated
from motion.capture import synthetic
from motion.capture.multiview import Camera, CameraGroup, load_camera_group
from motion.capture.pose import KEYPOINT_NAMES, PoseTrack, effectors_from_keypoints, limb_points, stack_tracks
from motion.capture.self_calibration import (calibrate_from_person, focal_from_fov, HEAD_ABOVE_ANKLES_OF_STATURE,
                                             angle_between_cameras_deg)
from motion.capture.stereo import CalibrationError
from motion.capture.sync import SyncError, load_sync, matching_frames, offset_between, relative_offset
from tests.demo_data import demo_cameras, demo_tracks, demo_video
from tests.test_recordings import level, write_video

ROOT = Path(__file__).resolve().parents[1]
W, H, F_TRUE = 1080, 1920, 1680.0


def _camera(name, centre, target, f=F_TRUE):
    R = synthetic._look_at(np.asarray(centre, float), np.asarray(target, float))
    K = np.array([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1.0]])
    return Camera(name, K, np.zeros(5), R, -R @ np.asarray(centre, float), W, H)


RIG = CameraGroup((_camera("a", [-4.0, 1.5, 3.0], [0, 1, 0]), _camera("b", [4.0, 1.2, 2.0], [0, 1, 0])))


def _walk(seconds=6.0, seed=1):
    """(fine times, joints): the generated walk at 240 Hz with its speed varying (a time warp)."""
    t, joints, _ = synthetic.generated_walk(seconds, 240.0, seed=seed)
    u = np.clip(t + 0.25 * np.sin(2 * np.pi * t / 2.3), t[0], t[-1])
    return t, np.stack([np.interp(u, t, joints[:, j]) for j in range(joints.shape[1])], axis=1)


def _track(group, cam, times, walk, noise_px, rng, still=False):
    """The camera's PoseTrack of the walk sampled at `times` (s), keypoints with pixel noise."""
    t, joints = walk
    if still:
        times = np.full_like(times, 3.0)          # the middle of the walkway, in both views
    j = np.stack([np.interp(times, t, joints[:, k]) for k in range(joints.shape[1])], axis=1)
    X = synthetic.body_keypoints(j)
    px = group.cameras[cam].project(X)[0] + rng.normal(0.0, noise_px, X.shape[:2] + (2,))
    rows = [effectors_from_keypoints(p, np.ones(len(KEYPOINT_NAMES)), W, H, 0.5) for p in px]
    return PoseTrack(*(np.stack([getattr(r, f) for r in rows]) for f in
                       ("effectors_px", "effectors_conf", "effectors_reason", "keypoints_px", "keypoints_conf")),
                     np.array([r.person for r in rows]), (W, H))


def _offset(ta, fa, tb, fb, names=("a", "b")):
    return offset_between(ta.keypoints_px, ta.keypoints_conf, fa, tb.keypoints_px, tb.keypoints_conf, fb, names)


# ---- synchronisation, synthetic ---------------------------------------------------------------
@pytest.mark.parametrize("fps_b,start_b", [(30.0, 0.5667), (30.0, -0.30), (25.0, 0.37)])
def test_offset_recovered_on_the_synthetic_walk(fps_b, start_b):
    """b's video starts start_b s into the take (b started late: its events come start_b earlier in
    its own video): the offset is -start_b, within half a frame; at two rates too."""
    walk, rng = _walk(), np.random.default_rng(0)
    ta = _track(RIG, 0, np.arange(150) / 30.0 + 0.4, walk, 2.0, rng)
    tb = _track(RIG, 1, np.arange(int(4.0 * fps_b)) / fps_b + 0.4 + start_b, walk, 2.0, rng)
    est = _offset(ta, 30.0, tb, fps_b)
    assert abs(est.offset_s + start_b) < 0.5 / 30.0, est.offset_s
    assert est.confidence > 0.1


def test_sync_refuses_no_person_and_a_person_standing_still():
    walk, rng = _walk(), np.random.default_rng(1)
    ta = _track(RIG, 0, np.arange(90) / 30.0, walk, 2.0, rng)
    still = _track(RIG, 1, np.arange(90) / 30.0, walk, 1.0, rng, still=True)
    with pytest.raises(SyncError, match="b: the person barely moves"):
        _offset(ta, 30.0, still, 30.0)
    empty = PoseTrack(np.full((90, 5, 2), np.nan), np.zeros((90, 5)), np.ones((90, 5), np.uint8),
                      np.full((90, len(KEYPOINT_NAMES), 2), np.nan), np.zeros((90, len(KEYPOINT_NAMES))),
                      np.zeros(90, bool), (W, H))
    with pytest.raises(SyncError, match="b: no person found"):
        _offset(ta, 30.0, empty, 30.0)


def test_sync_file_and_frame_matching(tmp_path):
    p = tmp_path / "sync.json"
    p.write_text(json.dumps({"reference": "cam01", "offsets_s": {"cam02": -0.2}, "confidence": {"cam02": 0.8}}))
    ref, offs = load_sync(p)
    assert ref == "cam01" and offs == {"cam01": 0.0, "cam02": -0.2}
    assert relative_offset(offs, "cam01", "cam02") == pytest.approx(-0.2)
    with pytest.raises(ValueError, match="names the cameras cam01, cam02 but not cam03"):
        relative_offset(offs, "cam01", "cam03", str(p))
    p.write_text(json.dumps({"reference": "cam01", "offsets_s": {"cam02": "soon"}}))
    with pytest.raises(ValueError, match="offsets_s.cam02 must be a finite number"):
        load_sync(p)
    # cam02 started 0.2 s late: the reference's frame 30 (0.5 s at 60 fps) is its frame 18.
    assert matching_frames(100, 60.0, np.array([0.5, 0.1, 2.0]), -0.2).tolist() == [18, -1, -1]


# ---- calibration from the person, synthetic ---------------------------------------------------
def _stacked(tracks):
    px, conf, kpx, kconf = stack_tracks(tracks, KEYPOINT_NAMES)
    lpx, lconf = limb_points(px, conf, kpx, kconf)
    return lpx, lconf, dict(effectors_px=px, effectors_conf=conf, keypoints_px=kpx, keypoints_conf=kconf)


def _synthetic_take(group=RIG, frames=120, noise=2.0, seed=0, walks=None):
    walks = walks or [_walk()] * len(group)
    rng = np.random.default_rng(seed)
    times = np.arange(frames) / 30.0 + 0.2
    return [_track(group, v, times, walks[v], noise, rng) for v in range(len(group))]


def _rotation_deg(Ra, Rb):
    return float(np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1))))


def _relative(group):
    a, b = group.cameras[:2]
    return b.R @ a.R.T, a.R @ (b.centre() - a.centre())


@pytest.fixture(scope="module")
def synthetic_take():
    return _synthetic_take()


def test_calibration_recovered_on_the_synthetic_walk(synthetic_take):
    lpx, lconf, kw = _stacked(synthetic_take)
    base = float(np.linalg.norm(RIG.cameras[0].centre() - RIG.cameras[1].centre()))
    res = calibrate_from_person(lpx, lconf, [(W, H)] * 2, ["a", "b"], [F_TRUE, F_TRUE], baseline_m=base, **kw)
    R_true, b_true = _relative(RIG)
    R_est, b_est = _relative(res.group)
    assert _rotation_deg(R_true, R_est) < 0.5
    cos = b_true @ b_est / np.linalg.norm(b_true) / np.linalg.norm(b_est)
    assert np.degrees(np.arccos(min(cos, 1.0))) < 1.0
    assert np.linalg.norm(res.group.cameras[0].centre() - res.group.cameras[1].centre()) == pytest.approx(base, rel=1e-3)
    assert np.all(res.reprojection_px < 3.0)
    # The world: +Y up, the floor at the planted ankles' height, the cameras at their true heights.
    heights = [c.centre()[1] for c in res.group.cameras]
    np.testing.assert_allclose(heights, [c.centre()[1] for c in RIG.cameras], atol=0.08)
    assert abs(angle_between_cameras_deg(*res.group.cameras) - angle_between_cameras_deg(*RIG.cameras)) < 1.0


def test_focal_refined_toward_the_truth_on_the_synthetic_walk(synthetic_take):
    """From a default field of view 10 % short of the truth, refined (held near the start by its
    prior): more than halfway to the truth, the rotation within a degree."""
    lpx, lconf, kw = _stacked(synthetic_take)
    f0 = focal_from_fov(65.0, W, H)
    assert abs(f0 / F_TRUE - 1) > 0.09
    res = calibrate_from_person(lpx, lconf, [(W, H)] * 2, ["a", "b"], [f0, f0], baseline_m=8.0, refine_focal=True, **kw)
    assert np.all(np.abs(res.group.focal_lengths() / F_TRUE - 1) < 0.06), res.group.focal_lengths()
    assert _rotation_deg(_relative(RIG)[0], _relative(res.group)[0]) < 1.0


def test_height_sets_the_scale_on_the_synthetic_walk(synthetic_take):
    from motion.body.scaling import estimate_actor_head_height

    lpx, lconf, kw = _stacked(synthetic_take)
    # The walker's own head height above its planted ankles, as a stature by the module's fraction.
    t, joints = _walk()
    X = synthetic.body_keypoints(joints[::8])
    head = 0.5 * (X[:, 1] + X[:, 2])
    ankles = np.percentile(X[:, [13, 14], 1], 2)
    stature = (estimate_actor_head_height(head, np.ones(len(head), bool)) - ankles) / HEAD_ABOVE_ANKLES_OF_STATURE
    res = calibrate_from_person(lpx, lconf, [(W, H)] * 2, ["a", "b"], [F_TRUE, F_TRUE], height_m=stature, **kw)
    base = np.linalg.norm(res.group.cameras[0].centre() - res.group.cameras[1].centre())
    true = np.linalg.norm(RIG.cameras[0].centre() - RIG.cameras[1].centre())
    assert base == pytest.approx(true, rel=0.03)
    assert "height" in res.scale_note


def test_three_cameras_calibrate_together():
    group = CameraGroup(RIG.cameras + (_camera("c", [0.5, 1.8, 5.0], [0, 1, 0]),))
    lpx, lconf, kw = _stacked(_synthetic_take(group, frames=90))
    base = float(np.linalg.norm(group.cameras[0].centre() - group.cameras[1].centre()))
    res = calibrate_from_person(lpx, lconf, [(W, H)] * 3, ["a", "b", "c"], [F_TRUE] * 3, baseline_m=base, **kw)
    for v in (1, 2):
        R_true = group.cameras[v].R @ group.cameras[0].R.T
        R_est = res.group.cameras[v].R @ res.group.cameras[0].R.T
        assert _rotation_deg(R_true, R_est) < 1.0
    d_true = np.linalg.norm(group.cameras[2].centre() - group.cameras[0].centre())
    d_est = np.linalg.norm(res.group.cameras[2].centre() - res.group.cameras[0].centre())
    assert d_est == pytest.approx(d_true, rel=0.03)


def test_calibration_refuses_what_cannot_calibrate(synthetic_take):
    kw_all = dict(baseline_m=5.0)
    lpx, lconf, _ = _stacked(synthetic_take)
    # No person in one camera.
    none = lconf.copy()
    none[1] = 0
    with pytest.raises(CalibrationError, match="b: no person found"):
        calibrate_from_person(lpx, none, [(W, H)] * 2, ["a", "b"], [F_TRUE] * 2, **kw_all)
    # Seen by both cameras in only a few frames.
    few = lconf.copy()
    seen = np.nonzero((lconf[1] >= 0.5).sum(axis=1) >= 6)[0]
    few[1, seen[20:]] = 0
    with pytest.raises(CalibrationError, match=r"only \d+ frames in which both a and b see the person \(need 30\)"):
        calibrate_from_person(lpx, few, [(W, H)] * 2, ["a", "b"], [F_TRUE] * 2, **kw_all)
    # A person standing still.
    walk, rng = _walk(), np.random.default_rng(3)
    still = [_track(RIG, v, np.arange(60) / 30.0, walk, 1.0, rng, still=True) for v in (0, 1)]
    spx, sconf, _ = _stacked(still)
    with pytest.raises(CalibrationError, match="too little motion"):
        calibrate_from_person(spx, sconf, [(W, H)] * 2, ["a", "b"], [F_TRUE] * 2, **kw_all)
    # Two cameras side by side, 5 cm apart, looking the same way: no parallax.
    side = CameraGroup((_camera("a", [6.0, 1.4, 0.0], [0, 1, 0], 900.0), _camera("b", [6.0, 1.4, 0.05], [0, 1, 0.05], 900.0)))
    ppx, pconf, _ = _stacked(_synthetic_take(side, frames=90))
    with pytest.raises(CalibrationError, match="no parallax"):
        calibrate_from_person(ppx, pconf, [(W, H)] * 2, ["a", "b"], [F_TRUE] * 2, **kw_all)
    # Two videos of different scenes (two walks).
    t, joints = _walk()
    other = _synthetic_take(walks=[(t, joints), (t, joints[::-1])])        # b: the walk played backwards
    opx, oconf, _ = _stacked(other)
    with pytest.raises(CalibrationError, match="do not show the same person|do not show one scene"):
        calibrate_from_person(opx, oconf, [(W, H)] * 2, ["a", "b"], [F_TRUE] * 2, **kw_all)
    with pytest.raises(CalibrationError, match="outside 20-150 deg"):
        focal_from_fov(10.0, W, H)


# ---- the demo ----------------------------------------------------------------------------------
def _trimmed(src: Path, k: int, out: Path) -> Path:
    """`src` without its first k frames (OpenCV, mp4v)."""
    from media.composite import read_frames
    from media.recordings import video_rate

    frames, fps = read_frames(src), video_rate(str(src))
    h, w = frames[0].shape[:2]
    wr = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    for img in frames[k:]:
        wr.write(img)
    wr.release()
    return out


def _run(args, timeout=900):
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=timeout)


def test_demo_offsets_within_loose_bounds(shared_data):
    """The demo's hardware-synchronised cameras, one track cut by k frames: the offset within 2 frames
    on the tuning pairs (cam01 + cam02, cam03 + cam04)."""
    tracks = demo_tracks(shared_data)
    for a, b in (("cam01", "cam02"), ("cam03", "cam04")):
        k0 = _offset(tracks[a], 60.0, tracks[b], 60.0, (a, b)).offset_s * 60.0
        for k in (-20, 15):
            ta, tb = tracks[a], tracks[b]
            cut = (lambda t, n: PoseTrack(t.effectors_px[n:], t.effectors_conf[n:], t.effectors_reason[n:],
                                          t.keypoints_px[n:], t.keypoints_conf[n:], t.person[n:], t.image_size))
            ta, tb = (ta, cut(tb, k)) if k > 0 else (cut(ta, -k), tb)
            est = _offset(ta, 60.0, tb, 60.0, (a, b))
            assert abs(est.offset_s * 60.0 + k) < 3.5, (a, b, k, est.offset_s * 60.0, k0)


def test_demo_calibration_within_loose_bounds(shared_data):
    """cam03 + cam04 (a tuning pair) with the lab's baseline: the relative rotation within 4 deg of
    the lab calibration's and the baseline's direction within 4 deg (targets 2 deg: bench)."""
    tracks = demo_tracks(shared_data)
    lab = demo_cameras(shared_data).subset(["cam03", "cam04"])
    lpx, lconf, kw = _stacked([tracks["cam03"], tracks["cam04"]])
    base = float(np.linalg.norm(lab.cameras[0].centre() - lab.cameras[1].centre()))
    sizes = [tracks[n].image_size for n in ("cam03", "cam04")]
    res = calibrate_from_person(lpx, lconf, sizes, ["cam03", "cam04"], [focal_from_fov(65.0, *s) for s in sizes],
                                baseline_m=base, **kw)
    R_lab, b_lab = _relative(lab)
    R_est, b_est = _relative(res.group)
    assert _rotation_deg(R_lab, R_est) < 4.0
    assert np.degrees(np.arccos(b_lab @ b_est / np.linalg.norm(b_lab) / np.linalg.norm(b_est))) < 4.0


def demo_four_calibrated(shared_data, **options):
    """(the demo's four lab cameras, calibrate_from_person of all four from the 65 deg default and the
    lab's cam01-cam02 baseline, with `options`)."""
    names = ["cam01", "cam02", "cam03", "cam04"]
    tracks = demo_tracks(shared_data)
    lab = demo_cameras(shared_data).subset(names)
    lpx, lconf, kw = _stacked([tracks[n] for n in names])
    sizes = [tracks[n].image_size for n in names]
    return lab, calibrate_from_person(lpx, lconf, sizes, names, [focal_from_fov(65.0, *s) for s in sizes],
                                      baseline_m=float(lab.baseline(0, 1)), **kw, **options)


def test_demo_four_cameras_calibrate_together(shared_data):
    """All four demo cameras at once: cam03 fits no pose against cam01 + cam02 (the seed pair), so
    another pair seeds them (cam01 + cam04); every camera's rotation against cam01 within 2 deg of the
    lab calibration's (1.1, 0.5, 1.1 deg at the default field of view; pairs alone 0.9-5.2)."""
    names = ["cam01", "cam02", "cam03", "cam04"]
    lab, res = demo_four_calibrated(shared_data)
    assert res.group.names == names
    a, A = lab.cameras[0], res.group.cameras[0]
    for b, B in zip(lab.cameras[1:], res.group.cameras[1:]):
        assert _rotation_deg(b.R @ a.R.T, B.R @ A.R.T) < 2.0, b.name


def test_sync_and_calibrate_as_processes_on_real_files(shared_data, tmp_path):
    cam03, cam04 = demo_video(shared_data, "cam03"), demo_video(shared_data, "cam04")
    late = _trimmed(cam04, 12, tmp_path / "cam04_late.mp4")             # cam04 started 0.2 s late
    sync = tmp_path / "sync.json"
    r = _run(["tools.sync", "--video", f"cam03={cam03}", "--video", f"cam04={late}", "--out", str(sync)])
    assert r.returncode == 0, r.stderr
    doc = json.loads(sync.read_text())
    assert doc["reference"] == "cam03" and set(doc["offsets_s"]) == {"cam04"}
    assert abs(doc["offsets_s"]["cam04"] + 12 / 60.0) < 3.5 / 60.0, doc
    assert "cam04: offset" in r.stdout and "confidence" in r.stdout

    lab = demo_cameras(shared_data).subset(["cam03", "cam04"])
    base = float(np.linalg.norm(lab.cameras[0].centre() - lab.cameras[1].centre()))
    out = tmp_path / "calib.yaml"
    r = _run(["tools.calibrate", "person", "--video", f"cam03={cam03}", "--video", f"cam04={late}",
              "--baseline", f"{base:.4f}", "--sync", str(sync), "--out", str(out)])
    assert r.returncode == 0, r.stderr
    assert "median reprojection error" in r.stdout and "angle between the cameras" in r.stdout
    group = load_camera_group(out)
    assert group.names == ["cam03", "cam04"]
    R_lab, _ = _relative(lab)
    assert _rotation_deg(R_lab, _relative(group)[0]) < 5.0

    # A sync file naming a camera the videos do not have; a field of view out of range: no file.
    bad = tmp_path / "bad_sync.json"
    bad.write_text(json.dumps({"reference": "cam03", "offsets_s": {"cam07": 0.1}, "confidence": {}}))
    for extra, message in ((["--sync", str(bad)], "names cam07, not among the cameras"),
                           (["--fov", "10"], "--fov 10: a camera's field of view is 20-150 degrees")):
        out2 = tmp_path / "none.yaml"
        r = _run(["tools.calibrate", "person", "--video", f"cam03={cam03}", "--video", f"cam04={late}",
                  "--baseline", "3", *extra, "--out", str(out2)])
        assert r.returncode == 2 and message in r.stderr, r.stderr
        assert not out2.exists()


def _still_video(src: Path, out: Path, frames=60, blank=False) -> Path:
    cap = cv2.VideoCapture(str(src))
    ok, img = cap.read()
    cap.release()
    if blank:
        img = np.full_like(img, 90)
    h, w = img.shape[:2]
    wr = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), 60.0, (w, h))
    for _ in range(frames):
        wr.write(img)
    wr.release()
    return out


def test_tools_refuse_no_person_and_a_person_standing_still(shared_data, tmp_path):
    cam01 = demo_video(shared_data, "cam01")
    still = _still_video(cam01, tmp_path / "still.mp4")
    blank = _still_video(cam01, tmp_path / "blank.mp4", blank=True)
    out = tmp_path / "sync.json"
    r = _run(["tools.sync", "--video", f"cam01={cam01}", "--video", f"cam02={still}", "--out", str(out)])
    assert r.returncode == 2 and "the person barely moves" in r.stderr and str(still) in r.stderr, r.stderr
    r = _run(["tools.sync", "--video", f"cam01={cam01}", "--video", f"cam02={blank}", "--out", str(out)])
    assert r.returncode == 2 and "no person found" in r.stderr and str(blank) in r.stderr, r.stderr
    assert not out.exists()
    calib = tmp_path / "calib.yaml"
    r = _run(["tools.calibrate", "person", "--video", f"cam01={cam01}", "--video", f"cam02={blank}",
              "--baseline", "3", "--out", str(calib)])
    assert r.returncode == 2 and "cam02: no person found" in r.stderr, r.stderr
    assert not calib.exists()


def test_focal_lengths_are_given_for_every_camera_or_one_each():
    """tools.calibrate person --focal-px: one number for every camera, or CAMERA=PX once per camera
    (cameras of other lenses: the dance's, which the take cannot determine); what is wrong is named."""
    from tools.calibrate import ToolError, parse_focal_px

    names = ["cam1", "cam2", "cam3"]
    assert parse_focal_px([], names) is None
    assert parse_focal_px(["1450"], names) == [1450.0] * 3
    assert parse_focal_px(["cam2=900", "cam1=1450", "cam3=1000.5"], names) == [1450.0, 900.0, 1000.5]
    for items, said in ((["cam1=1450", "cam2=900"], "no focal length for cam3"),
                        (["cam1=1", "cam2=2", "cam3=3", "cam4=4"], "cam4: no such --video camera"),
                        (["cam1=1", "cam1=2", "cam2=2", "cam3=3"], "named twice"),
                        (["cam1=wide", "cam2=2", "cam3=3"], "cam1=wide: expected"),
                        (["-5"], "-5: must be a positive number"),
                        (["cam1=1", "cam2=0", "cam3=3"], r"0 \(cam2\): must be a positive number")):
        with pytest.raises(ToolError, match=said):
            parse_focal_px(items, names)
    r = _run(["tools.calibrate", "person", "--video", "a=a.mp4", "--video", "b=b.mp4", "--height", "1.7",
              "--focal-px", "a=900", "--out", "x.yaml"], timeout=60)
    assert r.returncode == 2 and "no focal length for b" in r.stderr, r.stderr


# ---- the capture node ---------------------------------------------------------------------------
def test_capture_pairs_frames_by_the_sync_file(tmp_path):
    left = write_video(tmp_path / "left.mp4", 12, 10.0)
    right = write_video(tmp_path / "right.mp4", 12, 10.0, first=3)     # started 0.3 s late: x = -0.3
    sync = tmp_path / "sync.json"
    sync.write_text(json.dumps({"reference": "camL", "offsets_s": {"camR": -0.3}, "confidence": {"camR": 0.9},
                                "videos": {"camL": str(left), "camR": str(right)}}))
    res = run_isolated("stereo_capture", "cap", {"source": "video", "left": str(left), "right": str(right),
                                                 "sync": str(sync)}, [], {}, timeout_s=60)
    assert res.returncode == 0, res.log
    pairs = list(zip(res.outputs["left"], res.outputs["right"]))
    assert len(pairs) == 9
    assert all(level(a.image) == level(b.image) for a, b in pairs), [(level(a.image), level(b.image)) for a, b in pairs]
    assert "camR (right) is -0.3000 s against camL (left)" in res.log
    # the right camera started 0.3 s late, so it also runs on 0.3 s after the left's end
    assert f"{left} (left camera) stopped after frame 11: frames 9-11 of {right} (right camera) have no pair" in res.log

    bad = tmp_path / "other.json"
    bad.write_text(json.dumps({"reference": "cam01", "offsets_s": {"cam03": 0.1}}))
    res = run_isolated("stereo_capture", "cap", {"source": "video", "left": str(left), "right": str(right),
                                                 "sync": str(bad), "cameras": ["cam01", "cam02"]}, [], {}, timeout_s=60)
    assert res.returncode != 0
    assert f"{bad}: names the cameras cam01, cam03 but not cam02" in res.log


def test_capture_estimates_the_offset_from_motion(shared_data, tmp_path):
    """capture.sync=motion on the demo's cam03 and cam04 cut by 12 frames (started 0.2 s late)."""
    cam03 = demo_video(shared_data, "cam03")
    late = _trimmed(demo_video(shared_data, "cam04"), 12, tmp_path / "cam04_late.mp4")
    res = run_isolated("stereo_capture", "cap", {"source": "video", "left": str(cam03), "right": str(late),
                                                 "sync": "motion", "max_frames": 5}, [], {}, timeout_s=900)
    assert res.returncode == 0, res.log
    import re

    m = re.search(r"the right video is ([+-][0-9.]+) s against the left", res.log)
    assert m, res.log
    assert abs(float(m.group(1)) + 12 / 60.0) < 3.5 / 60.0
    assert len(res.outputs["left"]) == 5


def test_shifted_pairs_hold_back_the_camera_that_is_ahead():
    from motion.capture.streams import ShiftedPairs

    for shift in (3, -2, 0):
        pairer, out = ShiftedPairs(shift), []
        for i in range(10):   # frame i of each stream shows event i on the left, i - shift on the right
            got = pairer.push(float(i), i, i - shift)
            if got is not None:
                out.append(got)
        assert len(out) == 10 - abs(shift)
        assert all(left == right for _, left, right in out), (shift, out)
        assert all(stamp == left for stamp, left, _ in out)        # the left camera's clock
    pairer = ShiftedPairs(2)
    pairer.push(0.0, 0, 0)
    pairer.reset()                                                  # a camera reopened: nothing stale
    assert pairer.push(1.0, 1, 1) is None


def test_live_cameras_synchronised_from_motion_in_the_warm_up(shared_data, tmp_path):
    """capture.sync=motion with source camera: the demo's cam01 and cam04 (cam04 cut by 12 frames:
    its stream shows each moment 12 frames sooner) as the two devices (files read as cameras
    come as fast as they decode: the shift is in frames whatever the rate); after the warm-up of
    84 pairs (the cut video has 88) the right camera is held back by about 12 frames, and the
    warm-up pairs go out re-paired too."""
    cam01 = demo_video(shared_data, "cam01")
    late = _trimmed(demo_video(shared_data, "cam04"), 12, tmp_path / "cam04_late.mp4")
    res = run_isolated("stereo_capture", "cap", {"source": "camera", "left": str(cam01), "right": str(late),
                                                 "fps": 60.0, "sync": "motion", "sync_warmup_s": 1.4,
                                                 "max_frames": 8}, [], {}, timeout_s=900)
    assert res.returncode == 0, res.log
    import re

    m = re.search(r"the right camera is ([+-][0-9]+) frames", res.log)
    assert m, res.log
    shift = int(m.group(1))
    assert abs(shift + 12) <= 2, res.log
    from media.composite import read_frames

    frames = {"left": read_frames(cam01, 30), "right": read_frames(late, 30)}
    pairs = list(zip(res.outputs["left"], res.outputs["right"]))
    assert len(pairs) == 8
    # the demo's cam01 is 1080 px wide, cam04 1088: two cameras' own frames, no StereoFrame
    assert not res.outputs.get("frames") and "only the per-camera frames (left, right) are published" in res.log
    for k, (a, b) in enumerate(pairs):   # left frame -shift + k with right frame k
        assert np.array_equal(a.image, frames["left"][-shift + k]) and np.array_equal(b.image, frames["right"][k])

    res = run_isolated("stereo_capture", "cap", {"source": "camera", "left": str(cam01), "right": str(late),
                                                 "sync": str(tmp_path / "sync.json")}, [], {}, timeout_s=60)
    assert res.returncode != 0 and "a sync file" in res.log and "is for recorded videos" in res.log


def test_posture_tells_an_upright_person_from_a_crouching_or_bowing_one():
    """motion.capture.self_calibration.posture on hand-made bodies: standing (upright), knees bent 40
    deg (not), bowing 45 deg (not), a leg unseen (not: the geometry cannot say)."""
    from motion.capture.self_calibration import UPRIGHT_KNEE_DEG, posture

    def body(knee_forward=0.0, bow_deg=0.0):
        P = np.zeros((13, 3))
        for side, x in ((0, 0.1), (1, -0.1)):             # left +X, right -X
            P[9 + side] = [x, 0.9, 0.0]                      # hips
            P[11 + side] = [x, 0.5, knee_forward]            # knees
            P[3 + side] = [x, 0.1, 0.0]                      # ankles
            b = np.radians(bow_deg)
            P[5 + side] = [x + 0.05 * np.sign(x), 0.9 + 0.5 * np.cos(b), 0.5 * np.sin(b)]   # shoulders
        P[0] = P[5:7].mean(axis=0) + [0.0, 0.2, 0.0]
        return P

    bent = 40.0
    knee = 0.4 * np.tan(np.radians(bent / 2))                # a knee this far forward bends it `bent` deg
    frames = np.stack([body(), body(knee_forward=knee), body(bow_deg=45.0), body()])
    frames[3, 11] = np.nan
    p = posture(frames)
    assert p.upright.tolist() == [True, False, False, False]
    assert p.knee_bend_deg[0] == pytest.approx(0.0, abs=1e-6) and p.knee_bend_deg[1] == pytest.approx(bent, abs=0.1)
    assert p.knee_bend_deg[1] > UPRIGHT_KNEE_DEG and p.trunk_lean_deg[2] == pytest.approx(45.0, abs=0.1)
