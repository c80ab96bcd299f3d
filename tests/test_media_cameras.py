"""media.cameras (live cameras opened, grabbed in step, lost and reopened) and the recording I/O
stereo_capture reads through media.recordings (a stereo folder read and written pair by pair, a
video pair played again, the stops of videos read in step) and motion.capture.streams' sync offsets
from a file: on the renders' videos and the stereo chessboard of ../shared/data (skip without them).
A video file opened as a device stands in for a camera (cv2.VideoCapture opens both), so a camera
that "stops delivering" is a clip's end, and reopening it starts it again."""
from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from media.cameras import CameraEvent, LiveCameras, device_of, live_frames, pair_devices, wait
from media.composite import read_frames, write_video
from media.recordings import (StereoRecording, StereoRecordingWriter, VideoPairReader, VideoReader, VideoSetReader,
                              list_recording, video_rate)
from motion.capture import streams


@pytest.fixture
def walk_videos(shared_data):
    d = shared_data / "render" / "walk" / "videos"
    paths = [d / f"cam{k}.mp4" for k in (1, 2, 3)]
    if not all(p.is_file() for p in paths):
        pytest.skip(f"the walk render's videos not found in {d}")
    return [str(p) for p in paths]


@pytest.fixture
def chessboard(shared_data):
    d = shared_data / "stereo_chessboard"
    pairs = [(d / f"left0{k}.jpg", d / f"right0{k}.jpg") for k in (1, 2, 3)]
    if not all(a.is_file() and b.is_file() for a, b in pairs):
        pytest.skip(f"the stereo chessboard images not found in {d}")
    return [(cv2.imread(str(a)), cv2.imread(str(b))) for a, b in pairs]


def first_frames(path: str, n: int) -> list[np.ndarray]:
    """The first `n` frames of a video as VideoReader decodes them."""
    r = VideoReader(path)
    try:
        return [r.read()[1] for _ in range(n)]
    finally:
        r.close()


def clip(src: str, dst, n: int) -> str:
    """The first `n` frames of a real video written as a short one (a camera that stops after n)."""
    write_video(dst, read_frames(src, n), video_rate(src))
    return str(dst)


# ---- devices ------------------------------------------------------------------------------------
def test_a_device_is_an_index_or_a_path_and_a_pair_is_named_as_the_log_says():
    assert device_of("0") == 0 and device_of(" 2 ") == 2 and device_of(3) == 3 and device_of("-1") == -1
    assert device_of(" /dev/video2 ") == "/dev/video2" and device_of("rtsp://cam/1") == "rtsp://cam/1"
    assert pair_devices("", "2") == (["0", "2"], "0+2")
    assert pair_devices("/dev/video4", "") == (["/dev/video4"], "/dev/video4 (side-by-side)")


def test_cameras_are_grabbed_in_step_and_one_that_cannot_be_opened_opens_none(walk_videos, tmp_path):
    import time

    before = time.monotonic()
    cams = LiveCameras.open(walk_videos[:2], 30.0)
    assert cams is not None and len(cams) == 2
    try:
        stamp, images = cams.grab()
    finally:
        cams.release()
    assert before <= stamp <= time.monotonic()
    for path, img in zip(walk_videos, images):
        assert img.flags["C_CONTIGUOUS"] and img.shape == (480, 640, 3)
        np.testing.assert_array_equal(img, first_frames(path, 1)[0])
    assert LiveCameras.open([walk_videos[0], str(tmp_path / "no_such_camera.mp4")], 30.0) is None


def test_a_camera_that_stops_delivering_is_lost_and_reopened(walk_videos, tmp_path):
    """Two cameras, one of which delivers 3 frames: three grabs, the lost camera named by its index,
    then both reopened and grabbed from their start again."""
    short = clip(walk_videos[1], tmp_path / "short.mp4", 3)
    want = [first_frames(walk_videos[0], 3), first_frames(short, 3)]
    events = []
    gen = live_frames([walk_videos[0], short], 30.0, 0.01, lambda: len(events) >= 10)
    for ev in gen:
        events.append(ev)
    assert [e.kind for e in events] == ["open"] + ["frames"] * 3 + ["lost", "open"] + ["frames"] * 3 + ["lost"]
    assert events[4].lost == (1,) and events[5].attempts == 0
    frames = [e for e in events if e.kind == "frames"]
    for k, ev in enumerate(frames):        # the pass again from its start after the reopening
        for cam in (0, 1):
            np.testing.assert_array_equal(ev.images[cam], want[cam][k % 3])
    stamps = [e.stamp for e in frames]
    assert stamps[0] >= 0 and np.all(np.diff(stamps) > 0)


def test_a_camera_that_cannot_be_opened_is_retried_and_said_each_attempt(walk_videos, tmp_path):
    events: list[CameraEvent] = []
    gone = str(tmp_path / "unplugged.mp4")
    for ev in live_frames([walk_videos[0], gone], 30.0, 0.01, lambda: len(events) >= 3):
        events.append(ev)
    assert events == [CameraEvent("unavailable", 1), CameraEvent("unavailable", 2), CameraEvent("unavailable", 3)]
    shutil.copy(walk_videos[1], gone)       # plugged in: open after three failed attempts
    events = []
    gen = live_frames([walk_videos[0], gone], 30.0, 0.01, lambda: False)
    events.append(next(gen))
    gen.close()                             # the cameras released when the caller stops
    assert events == [CameraEvent("open", 0)]


def test_a_wait_ends_when_stopping():
    import time

    t = time.monotonic()
    wait(30.0, lambda: True)
    assert time.monotonic() - t < 5.0       # not 30 s: a generous bound, the point is that it returns


# ---- a stereo recording folder ------------------------------------------------------------------
def test_a_recording_written_pair_by_pair_reads_back_exactly(chessboard, tmp_path):
    rec = tmp_path / "rec"
    (rec / "left").mkdir(parents=True)
    cv2.imwrite(str(rec / "left" / "000007.png"), chessboard[0][0])   # an earlier recording's
    (rec / "left" / "notes.txt").write_text("kept")
    w = StereoRecordingWriter(str(rec))
    assert w.replaced == 1
    stamps = np.array([0.0, 1 / 3, 0.7])
    w.write_timestamps(stamps)
    for i, (left, right) in enumerate(chessboard):
        w.write(i, left, right)
    assert (rec / "left" / "notes.txt").read_text() == "kept"
    r = StereoRecording(str(rec))
    assert len(r) == 3 and r.stamps.tolist() == stamps.tolist()        # the times exact (repr)
    assert [p.name for p in r.left] == ["000000.png", "000001.png", "000002.png"]
    for i, (left, right) in enumerate(chessboard):
        got = r.pair(i)
        np.testing.assert_array_equal(got[0], left)
        np.testing.assert_array_equal(got[1], right)
    (rec / "timestamps.csv").unlink()
    np.testing.assert_allclose(StereoRecording(str(rec), 10.0).stamps, [0.0, 0.1, 0.2])
    assert list_recording(str(rec))[2] is None


def test_a_pair_that_cannot_be_used_names_the_file_and_is_skipped(chessboard, tmp_path):
    w = StereoRecordingWriter(str(tmp_path))
    left, right = chessboard[0]
    w.write(0, left, right)
    w.write(1, left, right)
    w.write(2, left, cv2.resize(right, (right.shape[1] // 2, right.shape[0] // 2)))
    damaged = tmp_path / "right" / "000001.png"
    damaged.write_bytes(damaged.read_bytes()[:40])
    r = StereoRecording(str(tmp_path))
    r.pair(0)
    with pytest.raises(ValueError) as e:
        r.pair(1)
    assert str(e.value) == f"{damaged}: unreadable image (not an image file or damaged); pair 1 skipped"
    with pytest.raises(ValueError) as e:
        r.pair(2)
    h, wd = left.shape[:2]
    assert str(e.value) == (f"pair 2: {tmp_path / 'left' / '000002.png'} is {wd}x{h} px but "
                            f"{tmp_path / 'right' / '000002.png'} is {wd // 2}x{h // 2} px; skipped")


def test_writing_into_a_file_that_is_not_a_folder_names_it(chessboard, tmp_path):
    w = StereoRecordingWriter(str(tmp_path))
    (tmp_path / "left" / "000000.png").mkdir()       # a folder where the image goes
    with pytest.raises(OSError, match="000000.png: cannot write the image"):
        w.write(0, *chessboard[0])


# ---- videos: a pair played again, its unpaired tail; N videos' stops ---------------------------
def test_a_video_pair_played_again_and_its_unpaired_tail(walk_videos, tmp_path):
    short = clip(walk_videos[1], tmp_path / "short.mp4", 10)
    r = VideoPairReader(walk_videos[0], short)
    assert r.videos[0].describe() == f"{walk_videos[0]} (640x480, 30.000 fps, 120 frames)"
    first = list(r.pairs())
    assert len(first) == 10 and r.ended == f"{short} ended after 10 frames"
    last = first[-1][0]
    ended, tail = r.ended_and_unpaired(last)
    assert ended == (short, "right", 9) and tail == (walk_videos[0], "left", range(10, 120))
    f = streams.unpaired_tail_fault(ended, tail, r.ended, r.damaged)
    assert f.text == f"{short} (right camera) stopped after frame 9: frames 10-119 of {walk_videos[0]} " \
                     "(left camera) have no pair"
    r.close()
    again = r.again()
    try:
        second = list(again.pairs())
    finally:
        again.close()
    assert [p[3] for p in second] == [p[3] for p in first]
    for a, b in zip(first, second):
        assert a[0] == b[0]
        np.testing.assert_array_equal(a[1], b[1])


def test_the_stops_of_videos_read_in_step_are_the_faults_input(walk_videos, tmp_path):
    short = clip(walk_videos[2], tmp_path / "cam3.mp4", 5)
    r = VideoSetReader([walk_videos[0], walk_videos[1], short], ["cam1", "cam2", "cam3"])
    try:
        n = sum(1 for _ in zip(range(8), r.frames()))
    finally:
        r.close()
    assert n == 8 and r.stops() == [("cam3", short, 4, f"{short} ended after 5 frames", False)]
    f, = streams.video_stop_faults(r.stops(), ["cam1", "cam2", "cam3"], r.skipped)
    assert f.fields == {"camera": "cam3", "file": short, "frames": [5]} and not f.error


# ---- the sync offsets the capture applies to its readers ---------------------------------------
def test_sync_offsets_from_a_file_for_n_videos_and_a_pair(walk_videos, tmp_path):
    sync = tmp_path / "sync.json"
    sync.write_text(json.dumps({"reference": "cam1", "offsets_s": {"cam2": 0.2, "cam3": -0.1},
                                "videos": {"cam1": walk_videos[0], "cam2": walk_videos[1], "cam3": walk_videos[2]}}))
    rates: list = []

    def rate_of(path):          # the rates are read only to estimate from motion
        rates.append(path)
        return video_rate(path)

    offsets, notes = streams.videos_sync_offsets(str(sync), ["cam1", "cam2", "cam3"], walk_videos, 3.0, rate_of)
    assert offsets == pytest.approx({"cam1": 0.0, "cam2": 0.2, "cam3": -0.1}) and notes == [] and rates == []
    offset, notes = streams.pair_sync_offset(str(sync), walk_videos[1], walk_videos[2], [], 3.0, rate_of)
    assert offset == pytest.approx(-0.3)
    assert notes == [("info", f"sync: {sync} says cam3 (right) is -0.3000 s against cam2 (left)")]
    assert streams.pair_sync_offset("", walk_videos[0], walk_videos[1], [], 3.0, rate_of) == (0.0, [])
    with pytest.raises(ValueError, match="not cam9"):
        streams.videos_sync_offsets(str(sync), ["cam1", "cam9"], walk_videos[:2], 3.0, rate_of)
    r = VideoSetReader(walk_videos, ["cam1", "cam2", "cam3"], 30.0, offsets)
    r.close()
    assert r.skipped == {"cam1": 3, "cam2": 9, "cam3": 0}        # read in step from cam3's start
