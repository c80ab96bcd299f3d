"""Sync from the person's motion against the rendered truth (../shared/data/render; skipped without
it): the walk's and the dance's four cameras cut as unsync/ cuts them (offsets.json), their
precomputed MediaPipe landmarks (bench.renders), every camera within a quarter frame; at other
frame rates; a person out of one camera's view for a while; the walk's periodic ambiguity said; and
tools.sync run on the walk's four unsync videos (the detector on every frame)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bench.renders import CAMERAS, FPS, at_rate, render_keypoints, unsync_offsets
from motion.capture.sync import SyncError, offsets_of_take, usable_keypoints

ROOT = Path(__file__).resolve().parents[1]


def _take(shared_data, clip, rates=None, hide=None):
    """(keypoints, rates, truth offsets s) of the clip's unsync cut; rates {camera: 15|60}: that
    camera's track at another rate; hide {camera: frames}: no person in those frames."""
    root = shared_data / "render"
    if not (root / clip / "mediapipe").is_dir():
        pytest.skip(f"the {clip} render is not at {root / clip}")
    off = unsync_offsets(clip, root)
    kps, fps, truth = [], [], {}
    for cam in CAMERAS:
        px, conf = render_keypoints(clip, cam, off[cam], root)
        px, conf, rate, shift = at_rate(px, conf, (rates or {}).get(cam, FPS))
        if hide and cam in hide:
            conf = conf.copy()
            conf[hide[cam]] = 0.0
        kps.append(usable_keypoints(px, conf, cam))
        fps.append(rate)
        truth[cam] = -off[cam] / FPS + shift
    return kps, fps, {c: truth[c] - truth[CAMERAS[0]] for c in CAMERAS}


def _errors_frames(sync, truth):
    return {c: (sync.offsets_s[c] - truth[c]) * FPS for c in CAMERAS}


@pytest.mark.parametrize("clip", ["walk", "dance"])
def test_four_unsynchronised_renders_within_a_quarter_frame(shared_data, clip):
    kps, fps, truth = _take(shared_data, clip)
    sync = offsets_of_take(kps, fps, list(CAMERAS))
    err = _errors_frames(sync, truth)
    assert all(abs(e) <= 0.25 for e in err.values()), err
    assert not sync.dropped, sync.dropped
    assert all(abs(r) < 0.5 for r in sync.residual_frames.values()), sync.residual_frames


@pytest.mark.parametrize("clip", ["walk", "dance"])
def test_cameras_at_15_and_60_fps(shared_data, clip):
    """cam2 at 15 fps (every other frame dropped), cam3 at 60 (every frame twice: scored against
    its frames' first showing)."""
    kps, fps, truth = _take(shared_data, clip, rates={"cam2": 15.0, "cam3": 60.0})
    err = _errors_frames(offsets_of_take(kps, fps, list(CAMERAS)), truth)
    assert all(abs(e) <= 0.25 for e in err.values()), err


def test_walk_out_of_the_reference_view_for_a_while(shared_data):
    """cam1 (the reference) sees no one in 40 of its frames: still every camera within a quarter frame."""
    kps, fps, truth = _take(shared_data, "walk", hide={"cam1": slice(40, 80)})
    err = _errors_frames(offsets_of_take(kps, fps, list(CAMERAS)), truth)
    assert all(abs(e) <= 0.25 for e in err.values()), err


def test_the_walks_stride_is_said_to_fit_nearly_as_well(shared_data):
    """A circle walked a stride (~1 s) later is the same picture seen by a camera turned about the
    circle's centre: the other offsets are reported, and the one pairing the most frames taken."""
    kps, fps, truth = _take(shared_data, "walk")
    sync = offsets_of_take(kps, fps, list(CAMERAS))
    for cam in CAMERAS[1:]:
        alts = np.array(sync.ambiguous.get(cam, ()))
        assert alts.size, (cam, sync.ambiguous)
        strides = np.abs(alts - sync.offsets_s[cam])
        assert np.any((strides > 0.8) & (strides < 1.2)), (cam, alts)


def test_a_camera_sharing_no_time_with_the_others_is_refused(shared_data):
    kps, fps, _ = _take(shared_data, "walk")
    far = kps[:]
    far[3] = far[3][:10]                           # 10 frames: too short to synchronise
    with pytest.raises(SyncError, match="cam4: no stretch shared with cam1 .*cam4: the person is seen in only 10 frames"):
        offsets_of_take(far, fps, list(CAMERAS))


def test_tools_sync_on_the_walks_unsync_videos(shared_data, tmp_path):
    unsync = shared_data / "render" / "walk" / "unsync"
    if not (unsync / "cam4.mp4").is_file():
        pytest.skip(f"the walk's unsync videos are not at {unsync}")
    out = tmp_path / "sync.json"
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-m", "tools.sync", *sum((["--video", f"{c}={unsync / c}.mp4"] for c in CAMERAS), []),
                        "--out", str(out)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    truth = json.loads((unsync / "offsets.json").read_text())
    doc = json.loads(out.read_text())
    assert doc["reference"] == "cam1"
    for cam in CAMERAS[1:]:
        assert abs(doc["offsets_s"][cam] * FPS + truth[cam]) <= 0.25, (cam, doc["offsets_s"], truth)
    assert "the motion repeats" in r.stdout and "checked" in r.stdout


def test_a_stride_that_the_frames_cannot_decide_is_said(shared_data):
    """cam3 also stops 30 frames (a stride) early: the true offset and the stride's pair as many
    frames, and the stride's fits its own geometry better, so the stride's is taken; the truth is
    among the offsets said to fit nearly as well (what tools.sync prints), a stride (~1 s) away."""
    kps, fps, truth = _take(shared_data, "walk")
    kps[2] = kps[2][:-30]
    sync = offsets_of_take(kps, fps, list(CAMERAS))
    got = sync.offsets_s["cam3"]
    if abs(got - truth["cam3"]) * FPS > 0.25:
        assert 0.8 < abs(got - truth["cam3"]) < 1.2, got
        alts = np.array(sync.ambiguous["cam3"])
        assert np.min(np.abs(alts - truth["cam3"])) * FPS <= 1.0, (alts, truth["cam3"])
    for cam in ("cam2", "cam4"):
        assert abs(sync.offsets_s[cam] - truth[cam]) * FPS <= 0.25
