"""motion.capture.streams, what a capture decides about its cameras' streams: the cameras' names and
the parameters that do not go together; N videos read in step by their sync offsets (written
videos whose frames say which instant they show), one that stops early and the faults' frames;
two videos' unpaired tail; a looped take's stamps; the live cameras' frame shift on the walk
render's MediaPipe landmarks (../shared/data/render) at made-up grab times, and the warm-up pairs
held until it is known; the videos' offsets from motion with the sentences the log says; the
synthetic source's motion (a BVH clip on the walkway)."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from media.recordings import VideoPairReader, VideoSetReader
from motion.capture import streams
from motion.capture.sync import SyncError
from tests.test_recordings import level, write_video

PARAMS = {"source": "video", "max_frames": 0, "speed": 0.0, "fps": 30.0, "preview_height": 0, "loop": False,
          "videos": [], "sync": "", "sync_warmup_s": 3.0, "path": "", "retry_s": 1.0, "devices": []}


# ---- names and parameters ----------------------------------------------------------------------
def test_stream_names_of_videos_devices_and_a_pair():
    assert streams.stream_names({"source": "video", "videos": ["/a/cam1.mp4", "/b/side.mp4"]}) == ["cam1", "side"]
    named = {"source": "video", "videos": ["/a/x.mp4", "/b/y.mp4"], "cameras": ["p", "q"]}
    assert streams.stream_names(named) == ["p", "q"]
    assert streams.stream_names({"source": "camera", "devices": [0, 2, "/dev/video4"]}) == ["cam1", "cam2", "cam3"]
    assert streams.stream_names({"source": "camera", "left": "0"}) == ["left", "right"]
    assert streams.stream_names({"source": "images", "videos": ["/a/x.mp4", "/b/y.mp4"]}) == ["left", "right"]
    with pytest.raises(ValueError, match="cameras repeat"):
        streams.stream_names({"source": "video", "videos": ["/a/cam1.mp4", "/b/cam1.mp4"]})
    with pytest.raises(ValueError, match="clash with the capture's own outputs"):
        streams.stream_names({"source": "video", "videos": ["/a/frames.mp4", "/b/cam1.mp4"]})
    with pytest.raises(ValueError, match="must name each of the 3 videos"):
        streams.stream_names({"source": "video", "videos": ["a.mp4", "b.mp4", "c.mp4"], "cameras": ["p", "q"]})
    with pytest.raises(ValueError, match="devices must list two or more"):
        streams.stream_names({"source": "camera", "devices": [0]})


@pytest.mark.parametrize("change, says", [
    ({"max_frames": -1}, "max_frames must be >= 0"),
    ({"speed": float("nan")}, "speed must be >= 0"),
    ({"loop": True, "videos": ["a.mp4", "b.mp4"]}, "loop works with source video and two files"),
    ({"source": "images", "sync": "motion"}, "sync works with source video or camera, not images"),
    ({"source": "camera", "sync": "sync.json"}, "must be `motion`"),
    ({"sync": " motion ", "sync_warmup_s": 0.0}, "sync_warmup_s must be > 0"),
    ({"source": "images"}, "needs parameter path"),
    ({"source": "camera", "retry_s": 0.0}, "retry_s must be > 0"),
    ({"source": "camera", "devices": [0, 1], "sync": "motion"}, "not yet with `devices`"),
])
def test_parameters_that_do_not_go_together_are_named(change, says):
    with pytest.raises(ValueError, match=says):
        streams.check_params({**PARAMS, **change})


def test_parameters_that_go_together_give_the_sync_stripped():
    assert streams.check_params({**PARAMS, "sync": "  motion "}) == "motion"
    assert streams.check_params({**PARAMS, "source": "camera", "devices": [0, 1]}) == ""


# ---- N videos in step by their offsets; a video that stops -------------------------------------
def test_videos_read_in_step_by_their_offsets_and_one_that_stops_early(tmp_path):
    """Three cameras started 0, 4 and 2 frames after the first instant: video k's frame j shows
    instant j + start[k] (its bar's level). cam2 stops first, while the other two go on; then cam3,
    which ends the take (one camera left)."""
    start, length = {"cam1": 0, "cam2": 4, "cam3": 2}, {"cam1": 20, "cam2": 9, "cam3": 14}
    paths = [str(write_video(tmp_path / f"{c}.mp4", length[c], 30.0, first=start[c])) for c in start]
    offsets = {c: -s / 30.0 for c, s in start.items()}     # event time in its video minus in cam1's
    r = VideoSetReader(paths, list(start), 30.0, offsets)
    try:
        assert r.skipped == {"cam1": 4, "cam2": 0, "cam3": 2}  # read from the instant the last one started
        got = list(r.frames())
        said_during = list(r.stopped)
    finally:
        r.close()
    for _, images in got:   # every frame read together shows one instant
        assert len({level(img) for img in images.values()}) == 1, {c: level(img) for c, img in images.items()}
    assert [level(images["cam1"]) for _, images in got] == list(range(4, 16))
    assert [sorted(images) for _, images in got[:9]] == [["cam1", "cam2", "cam3"]] * 9
    assert [sorted(images) for _, images in got[9:]] == [["cam1", "cam3"]] * 3
    assert [s[0] for s in said_during] == ["cam2", "cam3"]
    faults = streams.video_stop_faults(r.stops(), list(start), r.skipped)
    assert [f.fields for f in faults] == [{"camera": "cam2", "file": paths[1], "frames": [9]},
                                          {"camera": "cam3", "file": paths[2], "frames": [12]}]
    assert faults[0].text == (f"{paths[1]} (cam2 camera) stopped after frame 8; the take goes on with cam1 "
                              f"({paths[1]} ended after 9 frames)")
    assert "stopped after frame 11 (its own frame 13); the take goes on with cam1" in faults[1].text
    assert not any(f.error for f in faults)          # they ended where their headers say
    damaged = streams.video_stop_faults([("cam2", "b.mp4", 5, "frame 6 cannot be read", True)], ["cam1", "cam2"],
                                        {"cam2": 1})
    assert damaged[0].error and damaged[0].fields["frames"] == [5]
    assert "the take goes on with cam1 (frame 6 cannot be read)" in damaged[0].text


def test_the_unpaired_tail_of_two_videos_is_a_fault_naming_both(tmp_path):
    write_video(tmp_path / "l.mp4", 10, 30.0)
    write_video(tmp_path / "r.mp4", 16, 30.0)
    r = VideoPairReader(str(tmp_path / "l.mp4"), str(tmp_path / "r.mp4"))
    try:
        pairs = list(r.pairs())
    finally:
        r.close()
    f = streams.unpaired_tail_fault(*r.ended_and_unpaired(pairs[-1][0]), r.ended, r.damaged)
    assert f.text == (f"{tmp_path / 'l.mp4'} (left camera) stopped after frame 9: frames 10-15 of "
                      f"{tmp_path / 'r.mp4'} (right camera) have no pair")
    assert f.fields == {"camera": "left", "file": str(tmp_path / "l.mp4"), "frames": [10, 15]}
    assert streams.unpaired_tail_fault(("l.mp4", "left", 9), None, "l.mp4 ended after 10 frames", False) is None
    damaged = streams.unpaired_tail_fault(("l.mp4", "left", 4), None, "l.mp4: frame 5 cannot be read", True)
    assert damaged.text == "l.mp4 (left camera) stopped after frame 4 (l.mp4: frame 5 cannot be read)"


def test_a_looped_take_goes_on_one_frame_after_the_last_pass():
    clock = streams.LoopStamps(0.1)
    out = []
    for _ in range(3):
        clock.begin()
        for own in (0.5, 0.6, 0.7):     # the video's own stamps (it starts at 0.5 s)
            stamp = clock.stamp(own)
            out.append(stamp)
            clock.sent(stamp)
        assert clock.own_last == pytest.approx(0.7)
    assert np.allclose(out, 0.5 + 0.1 * np.arange(9))
    first = streams.LoopStamps(0.1)
    assert first.own_last is None and not first.started


# ---- live cameras --------------------------------------------------------------------------------
def _render(shared_data, camera, clip="walk"):
    from bench.renders import render_keypoints

    if not (shared_data / "render" / clip / "mediapipe").is_dir():
        pytest.skip(f"the {clip} render is not at {shared_data / 'render' / clip}")
    return render_keypoints(clip, camera, 0, shared_data / "render")


def _grab_times(n, fps, seed=0):
    """Grab times of a driver that delivers `fps` with a few ms of jitter, on a monotonic clock."""
    rng = np.random.default_rng(seed)
    return 81234.5 + np.cumsum(np.full(n, 1.0 / fps) + rng.uniform(-0.004, 0.004, n))


@pytest.mark.parametrize("shift", [3, -4])
def test_the_frame_shift_of_two_live_cameras_from_the_render(shared_data, shift):
    """The walk's cam1 on the left and cam2 on the right, the right stream `shift` frames behind
    (the instant of the left's frame i in the right's frame i + shift), grabbed at 25 fps while 30
    were asked: the shift is found in frames, at the rate the pairs came at."""
    a_px, a_conf = _render(shared_data, "cam1")
    b_px, b_conf = _render(shared_data, "cam2")
    t, s0 = 90, 10
    left = slice(s0, s0 + t)
    right = slice(s0 - shift, s0 - shift + t)
    stamps = _grab_times(t, 25.0)
    got = streams.frame_shift(stamps, a_px[left], a_conf[left], b_px[right], b_conf[right], 30.0, "0+1")
    assert got.frames == shift, got
    assert got.rate == pytest.approx(25.0, rel=0.01)
    assert got.estimate.offset_s * got.rate == pytest.approx(shift, abs=0.25)
    held = "left" if shift > 0 else "right"
    assert got.note.startswith(f"sync: estimated over the first {t} pairs ({got.rate:.1f} fps): the right camera "
                               f"is {shift:+d} frames")
    assert got.note.endswith(f"the {held} camera held back by {abs(shift)}")


def test_a_person_standing_still_gives_no_frame_shift(shared_data):
    a_px, a_conf = _render(shared_data, "cam1")
    b_px, b_conf = _render(shared_data, "cam2")
    still_a, still_b = np.repeat(a_px[:1], 60, axis=0), np.repeat(b_px[:1], 60, axis=0)
    with pytest.raises(SyncError):
        streams.frame_shift(_grab_times(60, 30.0), still_a, a_conf[:60], still_b, b_conf[:60], 30.0, "0+1")
    # Grab times that span nothing: the rate asked for is the one the offset is turned into frames by.
    sl = slice(0, 60)
    got = streams.frame_shift(np.zeros(60), a_px[sl], a_conf[sl], b_px[sl], b_conf[sl], 30.0, "0+1")
    assert got.rate == 30.0 and got.frames == 0


def test_warm_up_pairs_are_held_until_the_shift_is_known_then_re_paired():
    asked = []

    def shift_of(warm):
        asked.append([w[0] for w in warm])
        return 2

    pairs = streams.WarmedPairs(4, shift_of)
    out = []
    for i in range(8):    # the left's frame i shows instant i, the right's instant i - 2
        got = pairs.push(float(i), i, i - 2)
        out.append(got)
        if i == 2:
            pairs.reset()         # a camera reopened in the warm-up: the warm-up pairs stay
    assert asked == [[0.0, 1.0, 2.0, 3.0]]
    assert [len(g) for g in out] == [0, 0, 0, 2, 1, 1, 1, 1]
    flat = [p for g in out for p in g]
    assert all(left == right for _, left, right in flat) and [s for s, _, _ in flat] == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    pairs.reset()                 # after the warm-up: the held frames are stale
    assert pairs.push(8.0, 8, 6) == []
    as_grabbed = streams.WarmedPairs(None)
    assert as_grabbed.push(1.0, "l", "r") == [(1.0, "l", "r")]


def test_side_by_side_halves_and_which_attempts_are_said():
    img = np.arange(2 * 7 * 3).reshape(2, 7, 3)
    left, right = streams.split_side_by_side(img)
    assert left.shape == right.shape == (2, 3, 3)
    assert (left == img[:, :3]).all() and (right == img[:, 3:6]).all()
    assert [a for a in range(1, 32) if streams.said_attempt(a)] == [1, 2, 3, 10, 20, 30]
    assert streams.warmup_pairs(3.0, 30.0) == 90 and streams.warmup_pairs(0.01, 30.0) == 2


# ---- the videos' offsets from motion -------------------------------------------------------------
def test_the_offsets_of_four_unsynchronised_videos_and_what_the_log_says(shared_data):
    """The dance's unsync cut (cam2, cam3, cam4 started 7, 3 and 12 frames after cam1) from its
    precomputed landmarks over a 3 s warm-up: each camera's offset within a quarter frame, one
    sentence for each, and the pairs' check. (The walk's circle repeats within 3 s: a stride off
    fits as well, bench/RESULTS.md "Sync from motion over N cameras".)"""
    from bench.renders import render_keypoints, unsync_offsets

    _render(shared_data, "cam1", "dance")
    root = shared_data / "render"
    off = unsync_offsets("dance", root)
    cams = ["cam1", "cam2", "cam3", "cam4"]
    tracks = []
    for c in cams:
        px, conf = render_keypoints("dance", c, off[c], root)
        tracks.append(SimpleNamespace(keypoints_px=px[:90], keypoints_conf=conf[:90]))
    take, notes = streams.videos_offsets_from_motion(tracks, [30.0] * 4, cams, [f"{c}.mp4" for c in cams], 3.0)
    for c in cams:
        assert take.offsets_s[c] * 30.0 == pytest.approx(-off[c], abs=0.25), (c, take.offsets_s)
    info = [t for level, t in notes if level == "info"]
    for c in cams[1:]:
        assert any(t.startswith(f"sync: estimated from the first 3.0 s: {c} is {take.offsets_s[c]:+.4f} s against cam1")
                   for t in info), info
    assert take.residual_frames and any(
        t.startswith(f"sync: {len(take.residual_frames)} pairs of cameras checked; the largest disagreement")
        for t in info), info
    assert {level for level, _ in notes} <= {"info", "warning"}


# ---- the synthetic source's motion ---------------------------------------------------------------
def test_a_clip_on_the_walkway_is_centred_and_taken_at_the_rate(mocap_clips):
    from motion.body.model import EFFECTORS, LIMB_BASES, LIMB_MIDDLES
    from motion.capture.synthetic import clip_on_walkway
    from tests.conftest import clip_tracks

    t = clip_tracks(mocap_clips[0])
    stamps, truth, body, joints = clip_on_walkway(t.times, t.positions, t.bases, t.middles, t.fps, 30.0)
    step = max(1, int(round(t.fps / 30.0)))
    assert joints is None and len(stamps) == len(truth) == -(-t.n_frames // step)
    assert np.allclose(stamps, t.times[::step])
    every = np.concatenate([truth, *(body[n][:, None] for n in LIMB_BASES + LIMB_MIDDLES)], axis=1)
    lo, hi = np.nanmin(every.reshape(-1, 3), axis=0), np.nanmax(every.reshape(-1, 3), axis=0)
    assert abs(lo[0] + hi[0]) < 1e-9 and abs(lo[2] + hi[2]) < 1e-9     # the extent's middle on the centre
    assert np.allclose(truth[:, :, 1], t.positions[::step, :, 1])       # heights kept
    assert np.allclose(np.diff(truth[:, 0], axis=0), np.diff(t.positions[::step, 0], axis=0))   # moved as one
    assert set(body) == set(EFFECTORS + LIMB_BASES + LIMB_MIDDLES)


# ---- a recorded take played (the capture's events, in order) -----------------------------------
def test_two_videos_played_once_then_looped_their_end_said_each_pass(tmp_path):
    """10 left frames, 16 right: one pass is 10 pairs, then how it ended and the right frames
    without a pair; looped, the stamps go on and max_pairs ends it mid-pass, said no more."""
    write_video(tmp_path / "l.mp4", 10, 30.0)
    write_video(tmp_path / "r.mp4", 16, 30.0)
    r = VideoPairReader(str(tmp_path / "l.mp4"), str(tmp_path / "r.mp4"))
    try:
        once = list(streams.played_pairs(r, False, 0, lambda: False))
    finally:
        r.close()
    assert [e.kind for e in once] == ["frame"] * 10 + ["log", "fault"]
    assert [e.index for e in once[:10]] == list(range(10))
    assert [level(e.images[0]) for e in once[:10]] == [level(e.images[1]) for e in once[:10]] == list(range(10))
    assert once[10].text == f"video: 10 pairs ({tmp_path / 'l.mp4'} ended after 10 frames)" and not once[10].error
    assert once[11].text.endswith("frames 10-15 of " + str(tmp_path / "r.mp4") + " (right camera) have no pair")
    assert once[11].fields["frames"] == [10, 15]
    r = VideoPairReader(str(tmp_path / "l.mp4"), str(tmp_path / "r.mp4"))
    try:
        looped = list(streams.played_pairs(r, True, 25, lambda: False))
    finally:
        r.close()
    frames = [e for e in looped if e.kind == "frame"]
    assert [e.index for e in frames] == list(range(25))
    np.testing.assert_allclose([e.stamp for e in frames], np.arange(25) / 30.0, atol=1e-6)
    assert [e.kind for e in looped].count("log") == 2          # two whole passes said; the third stopped
    stopped = VideoPairReader(str(tmp_path / "l.mp4"), str(tmp_path / "r.mp4"))
    try:
        assert list(streams.played_pairs(stopped, True, 0, lambda: True)) == []
    finally:
        stopped.close()


def test_videos_played_in_step_say_each_stop_once_before_the_frames_after_it(tmp_path):
    start, length = {"cam1": 0, "cam2": 0, "cam3": 0}, {"cam1": 12, "cam2": 5, "cam3": 8}
    paths = [str(write_video(tmp_path / f"{c}.mp4", length[c], 30.0)) for c in start]
    r = VideoSetReader(paths, list(start), 30.0)
    try:
        played = list(streams.played_frames(r, list(start), 0, lambda: False))
    finally:
        r.close()
    kinds = [e.kind for e in played]
    assert kinds == ["frame"] * 5 + ["fault"] + ["frame"] * 3 + ["fault", "log"]   # cam3's end ends the take
    assert played[5].text.startswith(f"{paths[1]} (cam2 camera) stopped after frame 4; the take goes on with cam1, cam3")
    assert sorted(played[6].images) == ["cam1", "cam3"] and played[6].index == 5
    assert played[-2].text.startswith(f"{paths[2]} (cam3 camera) stopped after frame 7; the take goes on with cam1")
    assert played[-1].text == "videos: 8 frames"
    r = VideoSetReader(paths, list(start), 30.0)
    try:
        short = list(streams.played_frames(r, list(start), 3, lambda: False))
    finally:
        r.close()
    assert [e.kind for e in short] == ["frame"] * 3 + ["log"] and short[-1].text == "videos: 3 frames"


def test_what_a_live_capture_says_of_its_cameras():
    says = streams.LiveCameraLog("camera", "0+1", 1.5, lambda lost: f"camera(s) {lost}", "pairs")
    first = says.of("unavailable", 1, (), 0)
    assert first == (True, "warning", "camera 0+1 not available (attempt 1); retrying every 1.5 s",
                     {"state": "unavailable", "camera": "0+1", "attempts": 1})
    assert says.of("unavailable", 4, (), 0).level is None            # the fourth attempt is not told
    assert says.of("open", 4, (), 0) == (False, "info", "camera 0+1 open after 4 failed attempt(s)",
                                         {"state": "open", "camera": "0+1", "attempts": 4})
    assert says.of("open", 0, (), 0).text == "camera 0+1 open"
    lost = [says.of("lost", 0, (1,), n) for n in (30, 45)]
    assert [x.text for x in lost] == ["camera(s) (1,) stopped delivering after 30 pairs (disconnect 1); reopening",
                                      "camera(s) (1,) stopped delivering after 45 pairs (disconnect 2); reopening"]
    assert lost[1].error and lost[1].report == {"state": "disconnected", "camera": "0+1", "pairs": 45,
                                                "disconnects": 2}


def test_the_outputs_named_after_cameras_and_a_live_pair_of_two_sizes():
    assert streams.camera_streams({"source": "video", "videos": ["a/cam1.mp4", "b/cam2.mp4"]}) == ["cam1", "cam2"]
    assert streams.camera_streams({"source": "camera", "devices": [0, 2]}) == ["cam1", "cam2"]
    assert streams.camera_streams({"source": "video", "left": "l.mp4", "right": "r.mp4"}) is None
    assert streams.camera_streams({"source": "video", "videos": ["{camera}.mp4"], "cameras": "x"}) is None
    assert streams.sizes_differ_text("0+1", (480, 640, 3), (720, 1280, 3)) == (
        "camera 0+1: the left frames are 640x480 px but the right 1280x720 px: only the per-camera frames "
        "(left, right) are published, not frames/preview")


def test_a_live_shift_that_cannot_be_estimated_is_a_fault_and_no_shift():
    """No person in the warm-up pairs (grey images): shift 0, no note, the fault's sentence."""
    grey = np.full((120, 160, 3), 90, np.uint8)
    frames, note, fault = streams.camera_shift([(i / 30, grey, grey) for i in range(6)], 30.0, "0+1")
    assert (frames, note) == (0, None)
    assert fault.startswith("camera 0+1: sync from motion over the first 6 pairs failed (")
    assert fault.endswith("); the pairs go out as grabbed")


# ---- every source played as Played events --------------------------------------------------------
def _render_frames(shared_data, camera, n, clip="walk"):
    """The first `n` frames of a render's video (640x480 for the walk)."""
    import cv2

    path = shared_data / "render" / clip / "videos" / f"{camera}.mp4"
    if not path.is_file():
        pytest.skip(f"the {clip} render's video is not at {path}")
    cap = cv2.VideoCapture(str(path))
    try:
        frames = [cap.read()[1] for _ in range(n)]
    finally:
        cap.release()
    assert all(f is not None for f in frames), path
    return frames


def test_a_recording_played_pair_by_pair_says_the_unreadable_pair_and_goes_on(shared_data, tmp_path):
    """The walk's cam1/cam2 frames written as a stereo recording folder, pair 1's right image damaged:
    pairs 0 and 2 go out with their stamps and indices, pair 1 is an error line naming the file."""
    from media.recordings import StereoRecording, StereoRecordingWriter

    a, b = _render_frames(shared_data, "cam1", 3), _render_frames(shared_data, "cam2", 3)
    rec = StereoRecordingWriter(str(tmp_path))
    rec.write_timestamps([10.0, 10.04, 10.08])
    for i in range(3):
        rec.write(i, a[i], b[i])
    (tmp_path / "right" / "000001.png").write_bytes(b"not a png")
    got = list(streams.played_stereo(StereoRecording(str(tmp_path)), 3, lambda: False))
    assert [e.kind for e in got] == ["frame", "log", "frame"]
    assert [(e.stamp, e.index) for e in got if e.kind == "frame"] == [(10.0, 0), (10.08, 2)]
    assert (got[2].images[0] == a[2]).all() and (got[2].images[1] == b[2]).all()       # PNG: lossless
    assert got[1].error and got[1].level == "error" and "000001.png: unreadable image" in got[1].text
    assert [e.index for e in streams.played_stereo(StereoRecording(str(tmp_path)), 3, lambda: True)] == []


def test_live_cameras_played_their_losses_said_and_max_frames_kept(shared_data):
    """The walk's cam1 and cam2 frames as a live pair's grabs: not available, open, three pairs, camera 1
    lost, open again, pairs until max_frames (5): one index a pair across the loss, the loss said
    with the pairs sent and counted, the cameras' events closed at max_frames."""
    from media.cameras import CameraEvent

    a, b = _render_frames(shared_data, "cam1", 6), _render_frames(shared_data, "cam2", 6)
    closed = []

    def events():
        try:
            yield CameraEvent("unavailable", 1)
            yield CameraEvent("open", 1)
            for i in range(6):
                if i == 3:
                    yield CameraEvent("lost", lost=(1,))
                    yield CameraEvent("open", 0)
                yield CameraEvent("frames", stamp=i / 30, images=[a[i], b[i]])
        finally:
            closed.append(True)

    says = streams.LiveCameraLog("camera", "0+1", 1.0, lambda lost: "camera 0+1", "pairs")
    pairs = streams.LivePairs("0+1", None, 30.0)
    got = list(streams.played_live(events(), says, 5, pairs))
    assert [e.kind for e in got] == ["camera"] * 2 + ["frame"] * 3 + ["camera"] * 2 + ["frame"] * 2
    assert closed == [True] and not pairs.sizes_differ
    frames = [e for e in got if e.kind == "frame"]
    assert [e.index for e in frames] == [0, 1, 2, 3, 4]
    assert all((e.images[0] == a[e.index]).all() and (e.images[1] == b[e.index]).all() for e in frames)
    lost = got[5]
    assert lost.text == "camera 0+1 stopped delivering after 3 pairs (disconnect 1); reopening" and lost.error
    assert lost.fields == {"state": "disconnected", "camera": "0+1", "pairs": 3, "disconnects": 1}
    assert got[0].error and got[0].fields["state"] == "unavailable" and not got[1].error


def test_a_side_by_side_device_is_split_and_a_pair_of_two_sizes_said_once(shared_data):
    """One device's side-by-side frame (cam1 | cam2) is the two cameras' halves; grabs of two sizes
    (cam2 cropped) are said once as a warning, and sizes_differ from then on. Devices (no LivePairs)
    go out as grabbed."""
    from media.cameras import CameraEvent

    a, b = _render_frames(shared_data, "cam1", 3), _render_frames(shared_data, "cam2", 3)
    side = [CameraEvent("frames", stamp=0.0, images=[np.hstack([a[0], b[0]])])]
    (frame,) = streams.played_live((e for e in side), None, 0, streams.LivePairs("0", None, 30.0))
    assert (frame.images[0] == a[0]).all() and (frame.images[1] == b[0]).all()
    pairs = streams.LivePairs("0+1", None, 30.0)
    odd = [CameraEvent("frames", stamp=i / 30, images=[a[i], b[i][:240]]) for i in range(2)]
    got = list(streams.played_live((e for e in odd), None, 0, pairs))
    assert [(e.kind, e.level) for e in got] == [("log", "warning"), ("frame", "info"), ("frame", "info")]
    assert got[0].text == streams.sizes_differ_text("0+1", a[0].shape, b[0][:240].shape) and pairs.sizes_differ
    three = [CameraEvent("frames", stamp=0.5, images=[a[0], b[0], a[1]])]
    assert [(e.index, len(e.images)) for e in streams.played_live((e for e in three), None, 0)] == [(0, 3)]


def test_a_live_pair_whose_shift_cannot_be_estimated_goes_out_as_grabbed_after_the_fault():
    """sync=motion over 3 warm-up pairs of grey images (no person): the fault naming the camera pair,
    then the held pairs, as grabbed."""
    from media.cameras import CameraEvent

    grey = np.full((120, 160, 3), 90, np.uint8)
    grabs = [CameraEvent("frames", stamp=i / 30, images=[grey, grey]) for i in range(4)]
    got = list(streams.played_live((e for e in grabs), None, 0, streams.LivePairs("0+1", 3, 30.0)))
    assert [e.kind for e in got] == ["fault"] + ["frame"] * 4
    assert got[0].fields == {"camera": "0+1"}
    assert got[0].text.startswith("camera 0+1: sync from motion over the first 3 pairs failed")
    assert [(e.stamp, e.index) for e in got[1:]] == [(i / 30, i) for i in range(4)]
