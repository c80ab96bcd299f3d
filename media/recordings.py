"""Readers of recordings: a stereo recording folder (`list_recording`, read pair by pair by
`StereoRecording`, written by `StereoRecordingWriter`) and two (or more) video files paired by time
stamp (`VideoPairReader`) or read in step (`VideoSetReader`). Live cameras are media.cameras'; live
pairs re-paired by a fixed frame shift are motion.capture.streams.ShiftedPairs'.

This module owns the recording formats of ``design/CONVENTIONS.md`` ("Files on disk": a folder with
`left/`, `right/` and an optional `timestamps.csv`, or two video files) and their errors: every
message names the file (and line or frame) it is about. It imports nothing of the project, so
nodes (stereo_capture), tools (floor) and benchmarks share it.

Video pairing: each frame's time is the video's own time stamp (CAP_PROP_POS_MSEC after the read;
frame index / fps when the container gives none). The camera with the lower frame rate is the
clock; each of its frames is paired with the other camera's nearest frame in time, within half a
frame period of the slower camera. Two videos of the same rate and length pair frame by frame; a
mismatch in rate or length is reported once (`VideoPairReader.notes`), frames of the faster camera
that fall between are skipped, and the pairs end with the shorter video. A video that stops before
its header's frame count is reported with its file and frame (`VideoPairReader.ended`, `damaged`).
"""
from __future__ import annotations

import csv
from pathlib import Path

import cv2
import numpy as np

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}


def list_recording(folder: str) -> tuple[list[Path], list[Path], np.ndarray | None]:
    """Left and right image paths of a stereo recording folder, and its timestamps (or None)."""
    root = Path(folder)
    if not root.is_dir():
        raise ValueError(f"{root}: stereo recording folder not found")
    sides = []
    for side in ("left", "right"):
        d = root / side
        if not d.is_dir():
            raise ValueError(f"{root}: no {side}/ folder (a stereo recording has left/ and right/)")
        sides.append(sorted(p for p in d.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES))
    left, right = sides
    if len(left) != len(right):
        raise ValueError(f"{root}: left/ has {len(left)} images but right/ has {len(right)} "
                         "(sorted names pair them: the counts must match)")
    if not left:
        raise ValueError(f"{root}: no images in left/ and right/ (suffixes {sorted(IMAGE_SUFFIXES)})")
    stamps = None
    ts = root / "timestamps.csv"
    if ts.exists():
        with open(ts, newline="") as f:
            rows = [r for r in csv.reader(f)]
        if not rows or [c.strip() for c in rows[0][:2]] != ["frame", "time"]:
            raise ValueError(f"{ts}:1: expected the header frame,time")
        stamps = np.full(len(left), np.nan)
        for lineno, row in enumerate(rows[1:], start=2):
            if not row or not "".join(row).strip():
                continue
            try:
                k, t = int(row[0]), float(row[1])
            except (ValueError, IndexError):
                raise ValueError(f"{ts}:{lineno}: expected an integer frame and a number time, got {row}") from None
            if not np.isfinite(t):
                raise ValueError(f"{ts}:{lineno}: time {row[1]!r} is not a finite number")
            if 0 <= k < len(left):
                stamps[k] = t
        if np.isnan(stamps).any():
            raise ValueError(f"{ts}: no time for frame(s) {np.flatnonzero(np.isnan(stamps))[:10].tolist()}")
        if np.any(np.diff(stamps) < 0):
            k = int(np.flatnonzero(np.diff(stamps) < 0)[0]) + 1
            raise ValueError(f"{ts}: time goes backwards at frame {k} ({stamps[k - 1]!r} -> {stamps[k]!r})")
    return left, right, stamps


class StereoRecording:
    """A stereo recording folder (list_recording) read pair by pair: `left`, `right` (the image
    paths), `stamps` (its timestamps.csv's, else frame / `default_fps`). `pair(i)` gives the two
    images; a pair that cannot be used is a ValueError saying which file and why, and that the pair
    is skipped (the recording's stream goes on past it)."""

    def __init__(self, folder: str, default_fps: float = 30.0):
        self.left, self.right, stamps = list_recording(folder)
        self.stamps = stamps if stamps is not None else np.arange(len(self.left)) / default_fps

    def __len__(self) -> int:
        return len(self.left)

    def pair(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Pair `i`'s (left, right) BGR images. ValueError naming the unreadable image (not an image
        file, or damaged) or both files when their sizes differ."""
        imgs = []
        for p in (self.left[i], self.right[i]):
            img = cv2.imread(str(p), cv2.IMREAD_COLOR)
            if img is None:
                raise ValueError(f"{p}: unreadable image (not an image file or damaged); pair {i} skipped")
            imgs.append(img)
        left, right = imgs
        if left.shape != right.shape:
            raise ValueError(f"pair {i}: {self.left[i]} is {left.shape[1]}x{left.shape[0]} px but {self.right[i]} "
                             f"is {right.shape[1]}x{right.shape[0]} px; skipped")
        return left, right


class StereoRecordingWriter:
    """A stereo recording folder written pair by pair (left/000000.png ..., right/..., timestamps.csv),
    which list_recording reads back. Opening it replaces an earlier recording's numbered images
    (`replaced`: how many), which would otherwise pair with this one's; other files are left alone."""

    def __init__(self, folder: str):
        self.root = Path(folder)
        self.replaced = 0
        for side in ("left", "right"):
            d = self.root / side
            d.mkdir(parents=True, exist_ok=True)
            for old in d.glob("[0-9][0-9][0-9][0-9][0-9][0-9].png"):
                old.unlink()
                self.replaced += 1

    def write_timestamps(self, stamps) -> None:
        """timestamps.csv: `frame,time`, one row per stamp (frame 0 first), the times exact (repr)."""
        (self.root / "timestamps.csv").write_text("frame,time\n" + "".join(
            f"{i},{float(t)!r}\n" for i, t in enumerate(stamps)))

    def write(self, i: int, left: np.ndarray, right: np.ndarray) -> None:
        """Pair `i`'s images as left/{i:06d}.png and right/{i:06d}.png; OSError naming the file."""
        for side, img in (("left", left), ("right", right)):
            path = self.root / side / f"{i:06d}.png"
            if not cv2.imwrite(str(path), img):
                raise OSError(f"{path}: cannot write the image")


class VideoReader:
    """One video file read frame by frame with its time stamps; errors name the file (and camera)."""

    def __init__(self, path: str, camera: str = "", default_fps: float = 30.0, offset_s: float = 0.0):
        self.path, self.camera = str(path), camera
        self.offset_s = float(offset_s)   # subtracted from every time stamp (a sync file's offset)
        if not path:
            raise ValueError(f"no video file given for the {camera or 'a'} camera (parameter {camera or 'path'})")
        if not Path(path).is_file():
            raise ValueError(f"{path}: {camera + ' ' if camera else ''}video file not found")
        self.cap = cv2.VideoCapture(self.path)
        if not self.cap.isOpened():
            self.cap.release()
            raise ValueError(f"{path}: cannot be opened as a video{f' ({camera} camera)' if camera else ''}")
        fps = self.cap.get(cv2.CAP_PROP_FPS)
        self.fps_known = bool(fps and np.isfinite(fps) and fps > 0)
        self.fps = float(fps) if self.fps_known else float(default_fps)
        n = int(self.cap.get(cv2.CAP_PROP_FRAME_COUNT))
        self.frame_count = n if n > 0 else None     # the header's count (None: not given)
        self.width = int(self.cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        self.height = int(self.cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        self.index = -1           # index of the last frame read
        self._last_t = -np.inf

    def read(self) -> tuple[float, np.ndarray] | None:
        """(time s, BGR image) of the next frame, or None at the end (or an undecodable frame)."""
        ok, img = self.cap.read()
        if not ok or img is None:
            return None
        self.index += 1
        t = self.cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
        # Containers without time stamps give 0 (or repeat one): fall back to the frame rate.
        if not np.isfinite(t) or (self.index > 0 and t <= self._last_t):
            t = self.index / self.fps
        self._last_t = t
        return t - self.offset_s, img

    def describe(self) -> str:
        """The video as the log says it: its file, size, rate and header's frame count."""
        return f"{self.path} ({self.width}x{self.height}, {self.fps:.3f} fps, {self.frame_count} frames)"

    def ended_early(self) -> str | None:
        """After read() returned None: a message when the video ended before its header's count."""
        got = self.index + 1
        if self.frame_count is not None and got < self.frame_count:
            return (f"{self.path}: frame {got} cannot be read (the video ends or is damaged there; its header "
                    f"says {self.frame_count} frames)")
        return None

    def close(self) -> None:
        self.cap.release()


def video_size(path: str) -> tuple[int, int]:
    """(width, height) px of a video file's frames; ValueError naming the file when it cannot be opened."""
    reader = VideoReader(path)
    try:
        return reader.width, reader.height
    finally:
        reader.close()


def video_rate(path: str) -> float:
    """Frames per second of a video file (its header's; 30 when it gives none); ValueError naming the file."""
    reader = VideoReader(path)
    try:
        return reader.fps
    finally:
        reader.close()


class VideoPairReader:
    """Two videos (left, right) paired by time stamp; `pairs()` yields (stamp, left, right, (il, ir)).

    right_offset_s: the time of an event in the right video minus its time in the left (tools.sync),
    taken off the right video's stamps so that frames pair by corrected time; the stamps are the
    left video's clock.

    `notes` holds the mismatches found at opening (rates, frame counts, sizes) as sentences for the
    log; `ended` says after the last pair which video ended and where (`ended_video`), `damaged`
    whether it ended before its header's frame count (VideoReader.ended_early); `unpaired_tail`
    the other video's frames after the last pair.
    """

    def __init__(self, left: str, right: str, default_fps: float = 30.0, right_offset_s: float = 0.0):
        self._opened = (left, right, default_fps, right_offset_s)
        self.videos = [VideoReader(left, "left", default_fps)]
        try:
            self.videos.append(VideoReader(right, "right", default_fps, right_offset_s))
        except ValueError:
            self.videos[0].close()
            raise
        l, r = self.videos
        self.notes: list[str] = []
        self.ended: str | None = None
        self.ended_video: VideoReader | None = None   # the video whose end ended the pairs
        self.damaged = False
        if abs(l.fps - r.fps) > 1e-3 * max(l.fps, r.fps):
            self.notes.append(f"{l.path} runs at {l.fps:.3f} fps but {r.path} at {r.fps:.3f} fps: frames are paired "
                              f"by time stamp, at the slower camera's rate")
        if l.frame_count and r.frame_count and l.frame_count != r.frame_count:
            self.notes.append(f"{l.path} has {l.frame_count} frames but {r.path} has {r.frame_count}: the pairs end "
                              "with the shorter")
        if (l.width, l.height) != (r.width, r.height):
            self.notes.append(f"{l.path} is {l.width}x{l.height} px but {r.path} is {r.width}x{r.height} px")
        # The slower camera is the clock; the other's nearest frame must lie within half its period.
        self.clock = 0 if l.fps <= r.fps else 1
        self.tolerance = 0.5 / min(l.fps, r.fps) + 1e-6

    def expected_pairs(self) -> int | None:
        """Pairs the headers promise (the clock camera's frames within the other's duration)."""
        c, o = self.videos[self.clock], self.videos[1 - self.clock]
        if c.frame_count is None or o.frame_count is None:
            return None
        t = np.arange(c.frame_count) / c.fps - c.offset_s
        lo, hi = -o.offset_s - self.tolerance, (o.frame_count - 1) / o.fps - o.offset_s + self.tolerance
        return int(((t >= lo) & (t <= hi)).sum())

    def pairs(self):
        c, o = self.videos[self.clock], self.videos[1 - self.clock]
        cur, nxt = o.read(), None
        if cur is not None:
            nxt = o.read()
        while True:
            got = c.read()
            if got is None:
                self._end(c)
                return
            t, img = got
            # Advance the other camera while its next frame is nearer in time.
            while cur is not None and nxt is not None and abs(nxt[0] - t) <= abs(cur[0] - t):
                cur, nxt = nxt, o.read()
            if cur is None or (nxt is None and cur[0] < t - self.tolerance):
                self._end(o)
                return
            if abs(cur[0] - t) > self.tolerance:
                continue   # no frame of the other camera near this instant (it starts later)
            other_index = o.index - (1 if nxt is not None else 0)
            imgs = (img, cur[1]) if self.clock == 0 else (cur[1], img)
            idx = (c.index, other_index) if self.clock == 0 else (other_index, c.index)
            yield t, imgs[0], imgs[1], idx

    def _end(self, v: VideoReader) -> None:
        self.ended_video = v
        early = v.ended_early()
        self.damaged = early is not None
        self.ended = early or f"{v.path} ended after {v.index + 1} frames"

    def unpaired_tail(self, last_stamp: float | None) -> tuple[VideoReader, range] | None:
        """After the pairs ended: the other video (not `ended_video`) and its frames later than the
        last pair's time `last_stamp` (None: no pair), by its header's count and its own offset and
        rate; None when it has none (or no count)."""
        if self.ended_video is None:
            return None
        other = self.videos[1 - self.videos.index(self.ended_video)]
        if other.frame_count is None:
            return None
        first = 0 if last_stamp is None else \
            int(np.floor((last_stamp + self.tolerance + other.offset_s) * other.fps)) + 1
        return (other, range(max(first, 0), other.frame_count)) if first < other.frame_count else None

    def ended_and_unpaired(self, last_stamp: float | None) -> tuple:
        """After the pairs ended: ((file, camera, index of its last frame) of the video whose end
        ended them, or None; (the other's file, camera, its frames after `last_stamp`: unpaired_tail),
        or None) -- what motion.capture.streams.unpaired_tail_fault takes."""
        short, tail = self.ended_video, self.unpaired_tail(last_stamp)
        return (None if short is None else (short.path, short.camera, short.index),
                None if tail is None else (tail[0].path, tail[0].camera, tail[1]))

    def describe(self) -> str:
        """'left.mp4 (...) + right.mp4 (...)': the two videos as the log says them (VideoReader.describe)."""
        return " + ".join(v.describe() for v in self.videos)

    @property
    def sizes_differ(self) -> bool:
        """Whether the two videos' images differ in size (they cannot go out as one stereo frame)."""
        l, r = self.videos
        return (l.width, l.height) != (r.width, r.height)

    def again(self) -> VideoPairReader:
        """A new reader of the same two videos from their start, as this one was opened (a take played
        again); close this one first."""
        return VideoPairReader(*self._opened)

    def close(self) -> None:
        for v in self.videos:
            v.close()


class VideoSetReader:
    """N synchronous videos, one camera each, read frame by frame in step (frame i of every video is
    one instant: cameras started together, or a take's cut); `frames()` yields (stamp, {camera:
    image}) with the first camera's time stamps while two or more cameras still give frames.

    Videos whose rates differ are an error naming them (pair two by time with VideoPairReader).
    A video that ends before the others leaves the take to the cameras left: `stopped` lists
    (camera, its reader, the index of its last frame, why) in the order they stopped."""

    def __init__(self, paths, cameras, default_fps: float = 30.0, offsets_s: dict | None = None):
        if len(paths) != len(cameras) or len(paths) < 2:
            raise ValueError(f"videos: {len(paths)} file(s) for {len(cameras)} camera(s); two or more, one per camera")
        self.videos: list[VideoReader] = []
        try:
            for path, cam in zip(paths, cameras):
                self.videos.append(VideoReader(path, cam, default_fps))
        except ValueError:
            self.close()
            raise
        rates = {v.path: v.fps for v in self.videos}
        if max(rates.values()) - min(rates.values()) > 1e-3 * max(rates.values()):
            self.close()
            raise ValueError("videos: the cameras' rates differ (" + ", ".join(f"{p} {r:.3f} fps" for p, r in rates.items())
                             + "); the videos are read frame for frame, so they must share one")
        self.stopped: list[tuple[str, VideoReader, int, str]] = []
        # offsets_s {camera: event time in its video minus in the reference's} (a sync file's): each
        # video's first frames before the latest-starting camera's first are skipped, so that the
        # videos are read in step from one instant on
        fps = self.videos[0].fps
        offs = {c: float((offsets_s or {}).get(c, 0.0)) for c in cameras}
        low = min(offs.values())
        self.skipped = {c: int(round((o - low) * fps)) for c, o in offs.items()}
        for v in self.videos:
            for _ in range(self.skipped[v.camera]):
                if v.read() is None:
                    break
        first = min(self.skipped.values())
        for v in self.videos:       # every video's stamps on the clock of the one that started last
            v.offset_s = (self.skipped[v.camera] - first) / fps

    def describe(self) -> str:
        """'cam1 a.mp4 (...); cam2 ...': each camera's video as the log says it (VideoReader.describe)."""
        return "; ".join(f"{v.camera} {v.describe()}" for v in self.videos)

    @property
    def sizes_differ(self) -> bool:
        """Whether the first two cameras' images (a stereo frame's) differ in size."""
        return len({(v.width, v.height) for v in self.videos[:2]}) > 1

    def expected_frames(self) -> int | None:
        """Frames while two or more videos go on, by their headers (None: a header gives no count)."""
        counts = [v.frame_count for v in self.videos]
        return None if None in counts else sorted(n - self.skipped[v.camera] for n, v in zip(counts, self.videos))[-2]

    def stops(self) -> list[tuple[str, str, int, str, bool]]:
        """`stopped` as (camera, file, index of its last frame, why, damaged: it ended before its
        header's count), what motion.capture.streams.video_stop_faults takes."""
        return [(cam, v.path, last, why, v.ended_early() is not None) for cam, v, last, why in self.stopped]

    def frames(self):
        live = list(self.videos)
        while len(live) >= 2:
            got, stamp, ended = {}, None, []
            for v in list(live):
                r = v.read()
                if r is None:
                    live.remove(v)
                    ended.append(v)
                    continue
                got[v.camera] = r[1]
                stamp = r[0] if stamp is None else stamp
            for v in ended:     # the take's end when every camera ended together, undamaged
                if got or v.ended_early() is not None:
                    self.stopped.append((v.camera, v, v.index, v.ended_early() or f"{v.path} ended after "
                                                                                 f"{v.index + 1} frames"))
            if len(got) >= 2:
                yield stamp, got

    def close(self) -> None:
        for v in self.videos:
            v.close()
