"""media.recordings: two videos paired by time stamp (different rates, different lengths), a video
that ends before its header's frame count, one that is not a video; and stereo_capture's video
source over them (the mismatch said in the log, the stream ending cleanly)."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from bus.harness import run_isolated
from media.recordings import VideoPairReader, VideoReader


def write_video(path, n, fps, size=(160, 120), fourcc="mp4v", first=0):
    """Frame k shows the level first + k as the grey of a bar (x 10), to tell frames apart."""
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, size)
    assert w.isOpened()
    for k in range(n):
        img = np.full((size[1], size[0], 3), 40, np.uint8)
        img[:, : size[0] // 2] = min(10 * (first + k), 250)
        w.write(img)
    w.release()
    return path


def level(img) -> int:
    return int(round(float(img[:, : img.shape[1] // 4].mean()) / 10))


def test_videos_of_two_rates_pair_by_time_stamp(tmp_path):
    write_video(tmp_path / "slow.mp4", 8, 10.0)
    write_video(tmp_path / "fast.mp4", 16, 20.0)
    r = VideoPairReader(str(tmp_path / "slow.mp4"), str(tmp_path / "fast.mp4"))
    assert any("10.000 fps" in n and "20.000 fps" in n and "paired by time stamp" in n for n in r.notes), r.notes
    pairs = list(r.pairs())
    r.close()
    assert len(pairs) == 8
    np.testing.assert_allclose([p[0] for p in pairs], np.arange(8) / 10.0, atol=1e-6)
    assert [p[3] for p in pairs] == [(k, 2 * k) for k in range(8)]            # the fast camera's frame 2k
    assert [level(p[1]) for p in pairs] == list(range(8))
    assert [level(p[2]) for p in pairs] == [2 * k for k in range(8)]


def test_the_faster_camera_on_the_left_is_paired_the_same_way(tmp_path):
    write_video(tmp_path / "fast.mp4", 12, 30.0)
    write_video(tmp_path / "slow.mp4", 4, 10.0)
    r = VideoPairReader(str(tmp_path / "fast.mp4"), str(tmp_path / "slow.mp4"))
    pairs = list(r.pairs())
    r.close()
    assert [p[3] for p in pairs] == [(3 * k, k) for k in range(4)]


def test_videos_of_two_lengths_end_with_the_shorter(tmp_path):
    write_video(tmp_path / "a.mp4", 9, 10.0)
    write_video(tmp_path / "b.mp4", 5, 10.0)
    r = VideoPairReader(str(tmp_path / "a.mp4"), str(tmp_path / "b.mp4"))
    assert any("has 9 frames" in n and "has 5" in n for n in r.notes), r.notes
    assert r.expected_pairs() == 5
    pairs = list(r.pairs())
    r.close()
    assert [p[3] for p in pairs] == [(k, k) for k in range(5)]
    assert r.ended == f"{tmp_path / 'b.mp4'} ended after 5 frames"


def test_the_unpaired_tail_is_the_other_videos_frames_after_the_last_pair(tmp_path):
    """Which video ended the pairs and the other's frames left after them, by time (its rate and
    offset), not by frame counts: the same span at two rates leaves nothing over."""
    def tail(left, right, offset=0.0):
        r = VideoPairReader(str(tmp_path / left), str(tmp_path / right), right_offset_s=offset)
        pairs = list(r.pairs())
        r.close()
        got = r.unpaired_tail(pairs[-1][0])
        return len(pairs), r.ended_video.path, None if got is None else (got[0].path, got[1])

    write_video(tmp_path / "slow.mp4", 8, 10.0)
    write_video(tmp_path / "fast.mp4", 16, 20.0)
    assert tail("slow.mp4", "fast.mp4")[2] is None
    write_video(tmp_path / "a.mp4", 9, 10.0)
    write_video(tmp_path / "b.mp4", 5, 10.0)
    assert tail("a.mp4", "b.mp4") == (5, str(tmp_path / "b.mp4"), (str(tmp_path / "a.mp4"), range(5, 9)))
    write_video(tmp_path / "l.mp4", 12, 10.0)
    write_video(tmp_path / "r.mp4", 12, 10.0)        # started 0.3 s late: its last 3 frames come after the left's
    assert tail("l.mp4", "r.mp4", -0.3) == (9, str(tmp_path / "l.mp4"), (str(tmp_path / "r.mp4"), range(9, 12)))


def test_a_video_that_ends_before_its_frame_count_is_named_with_the_frame(tmp_path):
    full = write_video(tmp_path / "full.avi", 20, 10.0, fourcc="MJPG")
    data = full.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: int(len(data) * 0.6)])          # the header still says 20 frames
    v = VideoReader(str(cut), "left")
    n = 0
    while v.read() is not None:
        n += 1
    assert 0 < n < 20
    assert v.ended_early() == (f"{cut}: frame {n} cannot be read (the video ends or is damaged there; its header "
                               "says 20 frames)")
    v.close()


def test_not_a_video_and_no_file_are_named(tmp_path):
    bad = tmp_path / "notes.mp4"
    bad.write_text("hello")
    with pytest.raises(ValueError, match=f"{bad}: cannot be opened as a video \\(right camera\\)"):
        VideoReader(str(bad), "right")
    with pytest.raises(ValueError, match="nope.mp4: left video file not found"):
        VideoPairReader(str(tmp_path / "nope.mp4"), str(bad))


def test_capture_node_pairs_two_rates_and_stops_cleanly_at_a_cut_video(tmp_path):
    write_video(tmp_path / "slow.mp4", 6, 10.0)
    write_video(tmp_path / "fast.mp4", 12, 20.0)
    res = run_isolated("stereo_capture", "cap", {"source": "video", "left": str(tmp_path / "slow.mp4"),
                                                 "right": str(tmp_path / "fast.mp4")}, [], {}, timeout_s=60)
    assert res.returncode == 0, res.log
    assert "paired by time stamp" in res.log
    assert "fault:" not in res.log          # the same span at two rates: no camera stopped
    left, right = res.outputs["left"], res.outputs["right"]
    assert [m.frame_index for m in left] == [m.frame_index for m in right] == list(range(6))
    assert [level(m.image) for m in right] == [2 * k for k in range(6)]
    assert all(m.camera == "left" and m.source == str(tmp_path / "slow.mp4") for m in left)
    np.testing.assert_allclose([m.stamp for m in res.outputs["frames"]], np.arange(6) / 10.0, atol=1e-6)

    full = write_video(tmp_path / "full.avi", 20, 10.0, fourcc="MJPG")
    (tmp_path / "cut.avi").write_bytes(full.read_bytes()[: int(full.stat().st_size * 0.6)])
    res = run_isolated("stereo_capture", "cap", {"source": "video", "left": str(full),
                                                 "right": str(tmp_path / "cut.avi")}, [], {}, timeout_s=60)
    assert res.returncode == 0, res.log
    n = len(res.outputs["frames"])
    assert 0 < n < 20 and set(res.eos) >= {"frames", "left", "right"}
    assert f"{tmp_path / 'cut.avi'}: frame {n} cannot be read" in res.log and f"ends after {n} pairs" in res.log
    assert res.stats["errors"] == 1


def test_camera_frames_are_recorded_as_wire_frames_and_read_back(tmp_path):
    from bus.record import McapLog, read_log
    from msgs.types import CameraFrame

    img = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    log = McapLog(str(tmp_path / "cams.mcap"))
    log.write("capture/left", CameraFrame(seq=0, stamp=0.5, image=img, frame_index=7, camera="left", source="a.mp4"))
    log.close()
    from mcap.reader import make_reader

    with open(tmp_path / "cams.mcap", "rb") as f:
        channels = {c.topic: c.message_encoding for c in make_reader(f).get_summary().channels.values()}
    assert channels == {"capture/left": "x-mocap-frames"}      # the image as bytes, not a JSON list
    (m,) = [x.msg for x in read_log(str(tmp_path / "cams.mcap"))]
    assert m.frame_index == 7 and m.camera == "left" and np.array_equal(m.image, img)
    assert (tmp_path / "cams.mcap").stat().st_size < 3 * img.nbytes
