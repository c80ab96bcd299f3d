"""motion.capture.take_stream.PoseTakeStream, the triangulate node's pose path over the cameras' rows:
a recorded take held to its end and decided whole, a live take frame by frame (bone lengths learnt,
frames without a partner said), a take that does not fit its calibration; on the walk render's
precomputed MediaPipe landmarks (../shared/data/render/walk, skips without it)."""
from __future__ import annotations

import numpy as np
import pytest

from motion.capture import take
from motion.capture.take_stream import PoseTakeStream
from tests.test_cameras import _render_take
from tests.test_take import PARAMS

CAMERAS = ("cam1", "cam2", "cam3")
STREAM_PARAMS = {**PARAMS, "person": "", "calibration": "calib.yaml"}


@pytest.fixture
def walk(shared_data):
    clip = shared_data / "render" / "walk"
    if not all((clip / "mediapipe" / f"{c}.npy").is_file() for c in CAMERAS):
        pytest.skip(f"the walk render's MediaPipe landmarks not found in {clip / 'mediapipe'}")
    from motion.capture.multiview import load_camera_group

    return load_camera_group(clip / "calib.yaml"), clip


def _fed(stream: PoseTakeStream, frames) -> list:
    """Every camera's rows added frame by frame, the events of each flush, in order."""
    events = []
    for idx, got in frames:
        for c, row in got.items():
            assert stream.join.add(c, idx, row)
        events += list(stream.flush())
    return events


def test_a_recorded_take_is_held_then_decided_whole(walk):
    """left_right_window 0: nothing out until the end; then the take's notes, every frame in order
    as triangulate_take and pose_frame give it, the summary, the fault of cam3's missing frames."""
    group, clip = walk
    group = group.subset(list(CAMERAS))
    frames = [(i, {c: r for c, r in got.items() if c != "cam3" or not 20 <= i <= 29})
              for i, got in _render_take(clip, CAMERAS)[:40]]
    stream = PoseTakeStream(CAMERAS, STREAM_PARAMS)
    stream.start(group)
    stream.sources = {c: f"{c}.mp4" for c in CAMERAS}
    assert _fed(stream, frames) == [] and len(stream.take) == 40       # every frame complete: held
    events = list(stream.end())
    kinds = [e.kind for e in events]
    assert "failed" not in kinds and "stop" not in kinds
    out = [e for e in events if e.kind == "frame"]
    assert [e.idx for e in out] == list(range(40))
    assert [e.stamp for e in out] == [i / 30 for i in range(40)]
    t = take.triangulate_take(group, frames, CAMERAS, 15.0, 30.0, True)
    assert [e.text for e in events[:len(t.notes())]] == t.notes()
    for e, r, body in zip(out, t.results, t.body):
        want = take.pose_frame(group, e.got, CAMERAS, 15.0, r, body)
        np.testing.assert_array_equal(e.frame.positions, want.positions)
        np.testing.assert_array_equal(e.frame.status, want.status)
    after = events[kinds.index("frame") + 40:]
    summary = stream.tally.summary(None, True, 15.0)
    assert [(e.level, e.text) for e in after if e.kind == "log"] == summary
    assert [e.text for e in after if e.kind == "fault"] == [
        "cam3.mp4 (cam3 camera): no frame in frames 20-29 (10 frames) while other cameras saw the person"]
    assert stream.tally.frames == 40 and stream.stats()["no_partner"] == {c: 0 for c in CAMERAS}


def test_a_live_take_goes_out_frame_by_frame(walk):
    """A trailing window: each complete frame out at its flush; the bone lengths said once they are
    learnt; a frame only the left camera gave published all missing, with a warning."""
    group, clip = walk
    pair = ("cam1", "cam2")
    frames = _render_take(clip, pair)[:40]
    frames[35] = (35, {"cam1": frames[35][1]["cam1"]})
    stream = PoseTakeStream(pair, {**STREAM_PARAMS, "left_right_window": 30, "bone_warmup": 10})
    stream.start(group.subset(list(pair)))
    events = _fed(stream, frames)
    out = [e.idx for e in events if e.kind == "frame"]
    assert out == list(range(40))            # each out once complete; 35 (cam1's only) once cam2 gave 36
    said = [e.text for e in events if e.kind == "log"]
    bones = [t for t in said if "bone lengths from their first 10 frames" in t]
    assert len(bones) >= 1 and bones[0].startswith("frame ")
    lone = [e for e in events if e.kind == "log" and e.level == "warning"]
    assert [e.text for e in lone] == ["frame 35: keypoints of the cam1 camera only (no partner frame from the "
                                      "other, 1 so far); published as missing"]
    assert not next(e for e in events if e.kind == "frame" and e.idx == 35).frame.valid.any()
    end = list(stream.end())
    assert not [e for e in end if e.kind == "frame"]
    assert ("warning", "frames with no partner frame: cam1 camera 1, cam2 camera 0") in \
        [(e.level, e.text) for e in end if e.kind == "log"]


def test_a_take_the_calibration_does_not_fit_fails_with_nothing_out(walk):
    """cam1 and cam2's keypoints triangulated with cam1 and cam3's calibration: off the epipolar
    line, one "failed" line naming the videos and the calibration, no frame."""
    group, clip = walk
    frames = [(i, {"left": got["cam1"], "right": got["cam2"]}) for i, got in _render_take(clip, ("cam1", "cam2"))[:40]]
    stream = PoseTakeStream(("left", "right"), STREAM_PARAMS)
    stream.start(group.stereo("cam1", "cam3"))
    stream.sources = {"left": "a.mp4", "right": "b.mp4"}
    _fed(stream, frames)
    events = list(stream.end())
    assert not [e for e in events if e.kind == "frame"]
    failed = [e.text for e in events if e.kind == "failed"]
    # one line: no frame went out, so "no frame could be triangulated" is not said as well
    assert len(failed) == 1 and failed[0].startswith("a.mp4 (left camera) and b.mp4 (right camera) do not fit "
                                                     "calib.yaml")
