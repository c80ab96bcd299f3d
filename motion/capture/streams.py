"""What a capture decides about its cameras' streams, over names, offsets, stamps and keypoint arrays.

The stereo_capture node opens the devices and videos (media.cameras, media.recordings) and publishes; what it
decides on the way is here, with no bus or message in sight:

- `stream_names`: the cameras a capture's parameters name (one output each): `videos`' (`cameras`,
  else the files' stems), `devices`' (`cameras`, else cam1 .. camN), else left and right
  (`camera_streams`: those named outputs, None for left and right); `check_params`: the
  parameters that do not go together.
- The videos' sync offsets, from a sync file or from motion, with the sentences the log says about
  them: `videos_sync_offsets` (N videos) and `pair_sync_offset` (two, left/right); from motion by
  `warmup_tracks` (the detector over each video's first seconds), `videos_offsets_from_motion`
  (every pair of cameras, motion.capture.sync.offsets_of_tracks) and `pair_offset_from_motion`.
- Which frames went out and when a video stopped: `video_stop_faults` (N videos read in step: each
  camera that stopped, in the take's frames), `unpaired_tail_fault` (two videos paired by time: the
  other video's frames after the last pair), `LoopStamps` (a take played again, its stamps going on);
  `played_pairs` and `played_frames`: a recorded take played through those, as `Played` events;
  `played_stereo`: a recording folder's or a synthetic take's pairs, the unreadable ones said.
- Live cameras: `ShiftedPairs` (pairs grabbed together re-paired by a fixed frame shift),
  `frame_shift` (that shift from the warm-up pairs' grab times and keypoints, `warm_keypoints`;
  `camera_shift`: it, or the fault where it cannot be estimated), `sizes_differ_text`,
  `WarmedPairs` (the warm-up pairs held until the shift is known, then the stream re-paired),
  `split_side_by_side` (one device's frame as two cameras'), `said_attempt` (which failed
  reopenings the log tells) and `LiveCameraLog` (what is said, counted and reported of the cameras'
  openings and losses); `LivePairs` (a camera pair's grabs split, checked for two sizes and
  re-paired) and `played_live` (the live cameras' events as `Played` events, max_frames honoured).

Offsets follow motion.capture.sync: event time in a camera's video minus in the reference's.
"""
from __future__ import annotations

import collections
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np

from .sync import (STAR_MIN_CONFIDENCE, SyncError, SyncEstimate, TakeSync, offset_between, offsets_from_file,
                   offsets_of_tracks, pair_offset)

# Output names of the capture itself, which a camera may not take.
OWN_OUTPUTS = ("frames", "preview", "truth")


# ---- the cameras' names -------------------------------------------------------------------------
def stream_names(params: dict) -> list[str]:
    """The cameras a capture with these parameters publishes one frame output each for: `devices`
    (source camera: `cameras`, else cam1 .. camN), `videos` (source video: `cameras`, else the
    files' stems, cam1.mp4 -> cam1), else left and right. ValueError naming the parameter."""
    devices = params.get("devices") or []
    if devices and params.get("source") == "camera":
        if not isinstance(devices, list) or len(devices) < 2:
            raise ValueError(f"parameter devices must list two or more cameras, got {devices!r}")
        names = params.get("cameras") or [f"cam{i}" for i in range(1, len(devices) + 1)]
        if not isinstance(names, list) or len(names) != len(devices) or len(set(map(str, names))) != len(names):
            raise ValueError(f"parameter cameras must name each of the {len(devices)} devices once, got {names!r}")
        return [str(n) for n in names]
    videos = params.get("videos") or []
    if not videos or params.get("source", "synthetic") != "video":
        return ["left", "right"]
    if not isinstance(videos, list) or len(videos) < 2 or not all(isinstance(v, str) and v for v in videos):
        raise ValueError(f"parameter videos must list two or more video files, got {videos!r}")
    names = params.get("cameras") or [Path(v).stem for v in videos]
    if not isinstance(names, list) or len(names) != len(videos):
        raise ValueError(f"parameter cameras must name each of the {len(videos)} videos, got {names!r}")
    names = [str(n) for n in names]
    if len(set(names)) != len(names):
        raise ValueError(f"the videos' cameras repeat: {names} (name them: capture.cameras=[...])")
    if any(n in names for n in OWN_OUTPUTS):
        raise ValueError(f"camera names {names} clash with the capture's own outputs")
    return names


def camera_streams(params: dict) -> list[str] | None:
    """The cameras a capture publishes on outputs named after them (`videos` of source video,
    `devices` of source camera: stream_names), None when its outputs are left and right or its
    cameras are not known yet (the graph's expansion names them: bus.graph.expand_each)."""
    if not ((params.get("videos") and params.get("source") == "video") or
            (params.get("devices") and params.get("source") == "camera")):
        return None
    try:
        return stream_names(params)
    except ValueError:
        return None



def check_params(p: dict) -> str:
    """A capture's parameters (stereo_capture's) checked together: ValueError naming the parameter
    that is out of range or does not go with the source. Returns the `sync` parameter stripped."""
    src = p["source"]
    if p["max_frames"] < 0:
        raise ValueError(f"parameter max_frames must be >= 0, got {p['max_frames']}")
    if p["speed"] < 0 or not np.isfinite(p["speed"]):
        raise ValueError(f"parameter speed must be >= 0, got {p['speed']}")
    if not p["fps"] > 0:
        raise ValueError(f"parameter fps must be > 0, got {p['fps']}")
    if p["preview_height"] < 0:
        raise ValueError(f"parameter preview_height must be >= 0, got {p['preview_height']}")
    if p["loop"] and (src != "video" or p["videos"]):
        raise ValueError(f"parameter loop works with source video and two files (left, right), not "
                         f"{'videos' if src == 'video' else src}")
    sync = p["sync"].strip()
    if sync and src not in ("video", "camera"):
        raise ValueError(f"parameter sync works with source video or camera, not {src}")
    if sync and src == "camera" and sync != "motion":
        raise ValueError(f"parameter sync with source camera must be `motion` (estimated in the warm-up); "
                         f"a sync file ({sync}) is for recorded videos")
    if sync == "motion" and not p["sync_warmup_s"] > 0:
        raise ValueError(f"parameter sync_warmup_s must be > 0, got {p['sync_warmup_s']}")
    if src == "images" and not p["path"]:
        raise ValueError("source images needs parameter path (a folder with left/ and right/)")
    if src == "camera" and not p["retry_s"] > 0:
        raise ValueError(f"parameter retry_s must be > 0, got {p['retry_s']}")
    if src == "camera" and p["devices"] and sync:
        raise ValueError("parameter sync works with two cameras (left, right), not yet with `devices`")
    return sync

# ---- the videos' offsets from motion ------------------------------------------------------------
def warmup_tracks(paths, rates, warmup_s: float) -> list:
    """Each video's detections (motion.capture.pose.PoseTrack) over its first `warmup_s` seconds
    at its rate (`rates`, one per path)."""
    from .pose import detect_video

    return [detect_video(path, max_frames=int(np.ceil(warmup_s * rate))) for path, rate in zip(paths, rates)]


def videos_offsets_from_motion(tracks, rates, cameras, videos, warmup_s: float) -> tuple[TakeSync, list]:
    """Every camera's offset against the first from the keypoints of the first `warmup_s` of their
    videos (`tracks`: warmup_tracks), every pair of cameras (offsets_of_tracks, as tools.sync: each
    camera from its pair with the first, or through the others where that pair is not confident,
    every other pair a check; the offsets searched within half the warm-up, 2 s at most).

    Returns (the TakeSync, [(log level "info" | "warning", sentence)]: each camera's offset, the
    offsets the motion's repeats leave open, the pairs' largest disagreement, the pairs not checked).
    SyncError (naming the camera and its video) when a camera cannot be synchronised."""
    take = offsets_of_tracks([(t.keypoints_px, t.keypoints_conf) for t in tracks], rates, cameras,
                             max_offset_s=min(2.0, 0.5 * warmup_s),
                             labels=[f"{c} ({v})" for c, v in zip(cameras, videos)])
    ref, notes = cameras[0], []
    for c in cameras[1:]:
        via = "" if (ref, c) in take.pairs and take.pairs[(ref, c)].confidence >= STAR_MIN_CONFIDENCE else \
            ", through the others"
        notes.append(("info", "sync: estimated from the first %.1f s: %s is %+.4f s against %s (confidence %.2f%s)"
                      % (warmup_s, c, take.offsets_s[c], ref, take.confidence[c], via)))
    for c, alts in take.ambiguous.items():
        notes.append(("warning", "sync: the motion repeats: %s against %s fits about as well at %s s; taken the "
                      "offset that pairs the most frames (a longer sync_warmup_s, or tools.sync over the whole take, "
                      "decides better: bench/RESULTS.md \"Sync from motion over N cameras\")"
                      % (c, ref, ", ".join(f"{a:+.3f}" for a in alts))))
    if take.residual_frames:
        (a, b), worst = max(take.residual_frames.items(), key=lambda kv: abs(kv[1]))
        notes.append(("info", "sync: %d pairs of cameras checked; the largest disagreement %+.2f frames (%s + %s)"
                      % (len(take.residual_frames), worst, a, b)))
    for (a, b), why in take.dropped.items():
        notes.append(("warning", "sync: the pair %s + %s not checked: %s" % (a, b, why)))
    return take, notes


def pair_offset_from_motion(tracks, rates, videos, warmup_s: float) -> tuple[SyncEstimate, str]:
    """Two videos (left, right): the right's offset against the left estimated from the keypoints
    of their first `warmup_s` (`tracks`: warmup_tracks; offset_between within half the warm-up,
    2 s at most), and the log's sentence about it. SyncError naming the video when it cannot be."""
    a, b = tracks
    est = offset_between(a.keypoints_px, a.keypoints_conf, rates[0], b.keypoints_px, b.keypoints_conf, rates[1],
                         tuple(videos), max_offset_s=min(2.0, 0.5 * warmup_s))
    return est, ("sync: estimated from the first %.1f s: the right video is %+.4f s against the left "
                 "(confidence %.2f)" % (warmup_s, est.offset_s, est.confidence))


def videos_sync_offsets(sync: str, cameras, videos, warmup_s: float, rate_of: Callable[[str], float]) -> tuple:
    """N videos (`videos`, one per camera of `cameras`): each camera's offset (s, event time in its
    video minus in the first's) from the sync file `sync` naming the cameras (tools.sync), or
    `sync` "motion": estimated over the first `warmup_s` of every video, every pair of cameras
    (videos_offsets_from_motion at the videos' rates, `rate_of(path)`). Returns ({camera: offset},
    [(log level, sentence)]); ValueError / SyncError naming the file or the camera."""
    if sync != "motion":
        return offsets_from_file(sync, cameras), []
    rates = [rate_of(v) for v in videos]
    take, notes = videos_offsets_from_motion(warmup_tracks(videos, rates, warmup_s), rates, cameras, videos, warmup_s)
    return dict(take.offsets_s), notes


def pair_sync_offset(sync: str, left: str, right: str, cameras, warmup_s: float,
                     rate_of: Callable[[str], float]) -> tuple[float, list]:
    """Two videos: the right's offset against the left (s) from the sync file `sync` (its cameras those
    whose videos it names, or `cameras`), estimated from motion over the first `warmup_s` (`sync`
    "motion": pair_offset_from_motion at the videos' rates, `rate_of(path)`), or 0 (`sync` empty).
    Returns (offset, [(log level, sentence)])."""
    if not sync:
        return 0.0, []
    if sync == "motion":
        videos = (left, right)
        rates = [rate_of(v) for v in videos]
        est, text = pair_offset_from_motion(warmup_tracks(videos, rates, warmup_s), rates, videos, warmup_s)
        return est.offset_s, [("info", text)]
    offset, cams = pair_offset(sync, left, right, cameras)
    return offset, [("info", "sync: %s says %s (right) is %+.4f s against %s (left)"
                     % (sync, cams[1], offset, cams[0]))]


# ---- which frames went out, and when a video stopped ---------------------------------------------
class StopFault(NamedTuple):
    """A fault of the take: its sentence, the fields it is reported with, whether it counts as an error."""
    text: str
    fields: dict
    error: bool = False


def video_stop_faults(stopped, cameras, skipped: dict) -> list[StopFault]:
    """N videos read in step (media.recordings.VideoSetReader): a fault for each camera of `stopped`
    [(camera, file, index of its last frame, why, damaged: it ended before its header's count)],
    naming the take's last frame (its own less the frames `skipped` at its start for the sync) and
    the cameras the take goes on with (those of `cameras` not stopped, counting every stop given)."""
    gone = {s[0] for s in stopped}
    left = [c for c in cameras if c not in gone]
    out = []
    for cam, path, last, why, damaged in stopped:
        frame = last - skipped[cam]          # the take's frame (the videos read in step)
        out.append(StopFault(f"{path} ({cam} camera) stopped after frame {frame}"
                             + (f" (its own frame {last})" if last != frame else "")
                             + f"; the take goes on with {', '.join(left) or 'no camera'} ({why})",
                             {"camera": cam, "file": path, "frames": [frame + 1]}, bool(damaged)))
    return out


def unpaired_tail_fault(short, tail, ended: str | None, damaged: bool) -> StopFault | None:
    """Two videos paired by time (media.recordings.VideoPairReader): the fault when the pairs ended
    while the other video went on, or the video that ended them was damaged; None when neither.
    `short` (file, camera, index of its last frame): the video whose end ended the pairs; `tail`
    (the other's file, camera, its frames after the last pair) or None; `ended`: why they ended."""
    if tail is None and not damaged:
        return None
    path, camera, index = short
    text = f"{path} ({camera} camera) stopped after frame {index}"
    fields = {}
    if tail is not None:
        other_path, other_camera, frames = tail
        text += f": frames {frames[0]}-{frames[-1]} of {other_path} ({other_camera} camera) have no pair"
        fields = {"frames": [frames[0], frames[-1]]}
    return StopFault(text + (f" ({ended})" if damaged else ""), {"camera": camera, "file": path, **fields})


class LoopStamps:
    """A take played again from its start (a soak on a short take): each pass's stamps go on from
    the last pass's, one frame period (`period_s`) after its last published stamp.

    `begin()` at each pass's start; `stamp(own)` the published stamp of a frame of the video's own
    time `own`; `sent(stamp)` once it went out; `own_last` the last sent stamp in the video's own
    time (None: none yet)."""

    def __init__(self, period_s: float):
        self.period_s = float(period_s)
        self.shift = 0.0
        self.last: float | None = None
        self.started = False

    def begin(self) -> None:
        self.started = False

    def stamp(self, own: float) -> float:
        if not self.started and self.last is not None:
            self.shift = self.last + self.period_s - own
        self.started = True
        return own + self.shift

    def sent(self, stamp: float) -> None:
        self.last = stamp

    @property
    def own_last(self) -> float | None:
        return None if self.last is None else self.last - self.shift


class Played(NamedTuple):
    """What a take's play (`played_pairs`, `played_frames`, `played_stereo`, `played_live`) gives, in
    order: "frame" (its `stamp`, `images` (left, right), {camera: image} or a live grab's list, `index`),
    "log" (`text` at `level`), "fault" (`text`, the `fields` it is reported with) or "camera" (a live
    camera's event: `text` at `level`, None: not logged; `fields` the `camera` status event's);
    `error`: it counts as one."""
    kind: str
    stamp: float = 0.0
    images: tuple | dict = ()
    index: int = 0
    text: str = ""
    level: str | None = "info"
    fields: dict = {}
    error: bool = False


def _fault(f: StopFault) -> Played:
    return Played("fault", text=f.text, fields=f.fields, error=f.error)


def played_pairs(reader, loop: bool, max_pairs: int, stopping: Callable[[], bool]):
    """Two videos paired by time (`reader`: a media.recordings.VideoPairReader, closed by the caller;
    the readers of its passes again, `loop`, by this) until `stopping()` or `max_pairs` (0: all): each
    pair, then at each pass's end how it ended (a damaged video: a warning and an error) and the
    other video's frames left without a pair (unpaired_tail_fault); `loop`: the pair again from its
    start, the stamps going on (LoopStamps)."""
    clock = LoopStamps(1.0 / reader.videos[reader.clock].fps)
    i, first = 0, reader
    try:
        while True:
            clock.begin()
            for own, left, right, _ in reader.pairs():
                stamp = clock.stamp(own)
                if stopping() or (max_pairs > 0 and i >= max_pairs):
                    return
                yield Played("frame", stamp, (left, right), i)
                i += 1
                clock.sent(stamp)
            if reader.damaged:
                yield Played("log", text=f"video: {reader.ended}; the stream ends after {i} pairs", level="warning",
                             error=True)
            else:
                yield Played("log", text=f"video: {i} pairs ({reader.ended})")
            f = unpaired_tail_fault(*reader.ended_and_unpaired(clock.own_last), reader.ended, reader.damaged)
            if f is not None:       # in the video's own time
                yield _fault(f)
            if not loop or not clock.started or stopping():
                return
            reader.close()      # the pair again from its start, as it was opened
            reader = reader.again()
    finally:
        if reader is not first:
            reader.close()


def played_frames(reader, cameras, max_frames: int, stopping: Callable[[], bool]):
    """N videos read in step (`reader`: a media.recordings.VideoSetReader of `cameras`, closed by the
    caller) until `stopping()` or `max_frames` (0: all): each instant's frames, each video that
    stopped as a fault once (video_stop_faults) and at the end the frames read."""
    i, said = 0, 0

    def stops():
        stopped = reader.stops()
        return [_fault(f) for f in video_stop_faults(stopped, cameras, reader.skipped)[said:]], len(stopped)

    for stamp, images in reader.frames():
        if stopping() or (max_frames > 0 and i >= max_frames):
            break
        faults, said = stops()
        yield from faults
        yield Played("frame", stamp, images, i)     # one frame index for the instant: the cameras' are joined by it
        i += 1
    yield from stops()[0]
    yield Played("log", text=f"videos: {i} frames")


def played_stereo(take, n: int, stopping: Callable[[], bool]):
    """A take of stamped pairs (`take.stamps`, `take.pair(i)`: a media.recordings.StereoRecording, a
    motion.capture.synthetic.SyntheticTake) played pair by pair, its first `n` until `stopping()`:
    each pair as a frame; a pair that cannot be read (ValueError: an unreadable image, two sizes, the
    file and why) as an error line, and the stream goes on."""
    for i in range(n):
        if stopping():
            return
        try:
            images = take.pair(i)
        except ValueError as e:
            yield Played("log", text=str(e), level="error", error=True)
            continue
        yield Played("frame", take.stamps[i], images, i)


# ---- live cameras -------------------------------------------------------------------------------
def split_side_by_side(img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One device's side-by-side frame as the left and right cameras' (its halves; an odd column dropped)."""
    w = img.shape[1] // 2
    return img[:, :w], img[:, w:2 * w]


def said_attempt(attempts: int) -> bool:
    """Whether the log tells of the `attempts`-th failed (re)opening in a row: the first three,
    then every tenth (a camera left unplugged does not flood the log)."""
    return attempts <= 3 or attempts % 10 == 0


class CameraSaying(NamedTuple):
    """What is said of one live-camera event: counted as an `error`, a log line (`level` None: none)
    and the `camera` status event's fields (`report`)."""
    error: bool
    level: str | None
    text: str
    report: dict


class LiveCameraLog:
    """What a live capture says of its cameras' events (media.cameras.CameraEvent's kinds
    "unavailable", "open", "lost"): `what` "camera" or "cameras", `name` the devices as the log names
    them, `retry_s` the reopening period, `who(lost)` the cameras lost (their indices) as the log
    names them, `unit` what was sent ("pairs", "frames"). Counts the disconnects."""

    def __init__(self, what: str, name: str, retry_s: float, who: Callable[[tuple], str], unit: str):
        self.what, self.name, self.retry_s, self.who, self.unit = what, name, retry_s, who, unit
        self.disconnects = 0

    def of(self, kind: str, attempts: int, lost: tuple, sent: int) -> CameraSaying:
        """The saying of an event of `kind` (`attempts` failed openings, `lost` the cameras lost), `sent`
        the pairs or frames sent so far."""
        if kind == "unavailable":
            return CameraSaying(True, "warning" if said_attempt(attempts) else None,
                                f"{self.what} {self.name} not available (attempt {attempts}); retrying every "
                                f"{self.retry_s:g} s", {"state": "unavailable", "camera": self.name, "attempts": attempts})
        if kind == "open":
            return CameraSaying(False, "info", f"{self.what} {self.name} open"
                                + (f" after {attempts} failed attempt(s)" if attempts else ""),
                                {"state": "open", "camera": self.name, "attempts": attempts})
        self.disconnects += 1
        return CameraSaying(True, "warning", f"{self.who(lost)} stopped delivering after {sent} {self.unit} "
                                             f"(disconnect {self.disconnects}); reopening",
                            {"state": "disconnected", "camera": self.name, "pairs": sent,
                             "disconnects": self.disconnects})


class FrameShift(NamedTuple):
    """The frames the right camera's stream is behind the left's, from the warm-up pairs."""
    frames: int              # round(offset x rate): ShiftedPairs' shift
    rate: float              # the rate the pairs came at (fps)
    estimate: SyncEstimate   # motion.capture.sync's, in seconds
    note: str                # the log's sentence


def warmup_pairs(warmup_s: float, fps: float) -> int:
    """How many live pairs the frame shift is estimated on: warmup_s at the requested rate, two at least."""
    return max(2, int(round(warmup_s * fps)))


def frame_shift(stamps, left_px, left_conf, right_px, right_conf, fps: float, name: str) -> FrameShift:
    """The right stream's shift in frames against the left (motion.capture.sync.offset_between over
    the warm-up pairs' keypoints (T, K, 2) and confidences (T, K), at the rate the pairs' grab
    `stamps` (T,) came at, `fps` (the one asked for) when they span no time: a driver may not give
    the one asked for, and the offset is in its seconds and turned back into frames by it).
    SyncError / ValueError when it cannot be estimated (no person, one standing still)."""
    stamps = np.asarray(stamps, np.float64)
    n = len(stamps)
    span = float(stamps[-1] - stamps[0])
    rate = (n - 1) / span if span > 0 else float(fps)
    est = offset_between(left_px, left_conf, rate, right_px, right_conf, rate, (f"{name} left", f"{name} right"),
                         max_offset_s=min(2.0, 0.5 * n / rate))
    shift = int(round(est.offset_s * rate))
    note = ("sync: estimated over the first %d pairs (%.1f fps): the right camera is %+d frames (%+.4f s) against "
            "the left (confidence %.2f); the %s camera held back by %d"
            % (n, rate, shift, est.offset_s, est.confidence, "left" if shift > 0 else "right", abs(shift)))
    return FrameShift(shift, rate, est, note)


def camera_shift(warm, fps: float, name: str) -> tuple[int, str | None, str | None]:
    """The frames the right camera's stream is behind the left's over the live warm-up pairs `warm`
    [(stamp, left, right)] of the camera pair `name` (frame_shift on warm_keypoints): (frames, the
    log's note, None), or (0, None, the fault's sentence) where it cannot be estimated."""
    keypoints = warm_keypoints(warm)
    try:
        shift = frame_shift([w[0] for w in warm], *keypoints, fps, name)
    except (SyncError, ValueError) as e:
        return 0, None, (f"camera {name}: sync from motion over the first {len(warm)} pairs failed ({e}); "
                         "the pairs go out as grabbed")
    return shift.frames, shift.note, None


def sizes_differ_text(name: str, left_shape, right_shape) -> str:
    """The warning of a live pair `name` whose cameras give frames of two sizes (image shapes)."""
    return (f"camera {name}: the left frames are {left_shape[1]}x{left_shape[0]} px but the right "
            f"{right_shape[1]}x{right_shape[0]} px: only the per-camera frames (left, right) are published, "
            "not frames/preview")


def warm_keypoints(warm) -> tuple:
    """The detector (motion.capture.pose.detect_images) over warm-up pairs [(stamp, left image,
    right image)], each camera's images: (left keypoints px, confidences, right's px, confidences),
    frame_shift's arrays."""
    from .pose import detect_images

    a = detect_images(left for _, left, _ in warm)
    b = detect_images(right for _, _, right in warm)
    return a.keypoints_px, a.keypoints_conf, b.keypoints_px, b.keypoints_conf


class ShiftedPairs:
    """Live pairs (grabbed together) re-paired so that the right camera's frame i + shift goes with the
    left camera's frame i: shift = round(offset · rate), the offset as tools.sync gives it (the time of
    an event in the right stream minus its time in the left). shift > 0 holds back the left frames,
    < 0 the right ones; `push` returns the re-paired (left stamp, left, right), or None while the
    first |shift| frames are held. `reset` after a camera is reopened (the held frames are stale)."""

    def __init__(self, shift: int):
        self.shift = int(shift)
        self._held: collections.deque = collections.deque()

    def push(self, stamp: float, left, right):
        if self.shift == 0:
            return stamp, left, right
        self._held.append((stamp, left) if self.shift > 0 else right)
        if len(self._held) <= abs(self.shift):
            return None
        if self.shift > 0:
            s, l = self._held.popleft()
            return s, l, right
        return stamp, left, self._held.popleft()

    def reset(self) -> None:
        self._held.clear()


class WarmedPairs:
    """Live pairs re-paired by a frame shift: `shift_of(warm)` (sync=motion) estimates it once on the
    first `warmup` pairs [(stamp, left, right)], which are held until then and go out re-paired
    after it; `warmup` None: paired as grabbed (shift 0). `push(stamp, left, right)` returns the
    pairs to go out now (ShiftedPairs: none while the first |shift| are held); `reset()` after a
    camera was reopened drops the held frames (the warm-up pairs are kept: they are the estimate's)."""

    def __init__(self, warmup: int | None, shift_of: Callable[[list], int] | None = None):
        self.warmup, self.shift_of = warmup, shift_of
        self.pairer = ShiftedPairs(0) if warmup is None else None
        self.warm: list = []

    def push(self, stamp: float, left, right) -> list:
        if self.pairer is None:
            self.warm.append((stamp, left, right))
            if len(self.warm) < self.warmup:
                return []
            self.pairer = ShiftedPairs(self.shift_of(self.warm))
        got = [self.pairer.push(*pair) for pair in (self.warm or [(stamp, left, right)])]
        self.warm = []
        return [g for g in got if g is not None]

    def reset(self) -> None:
        if self.pairer is not None:
            self.pairer.reset()


class LivePairs:
    """A live camera pair's grabs (two devices' images, or one side-by-side device's: split) as the
    pairs that go out, as `Played` events: `push(stamp, images)` gives the pairs to go out now
    (WarmedPairs: sync=motion's warm-up pairs held, `warmup` pairs, until the frame shift is known,
    then re-paired by it; `warmup` None: as grabbed), after what was said on the way (the first pair
    of two sizes: a warning, and `sizes_differ` from then on; the shift's note, or its fault where it
    cannot be estimated). `reset()` after a camera was reopened. `name`: the pair as the log names it."""

    def __init__(self, name: str, warmup: int | None, fps: float):
        self.name, self.fps = name, fps
        self.sizes_differ = False
        self.pairer = WarmedPairs(warmup, self._shift)
        self._said: list = []

    def _shift(self, warm: list) -> int:
        frames, note, fault = camera_shift(warm, self.fps, self.name)
        self._said.append(Played("log", text=note) if fault is None
                          else Played("fault", text=fault, fields={"camera": self.name}))
        return frames

    def push(self, stamp: float, images) -> list:
        left, right = (np.ascontiguousarray(img) for img in
                       (split_side_by_side(images[0]) if len(images) == 1 else images))
        if left.shape != right.shape and not self.sizes_differ:
            # Two different cameras (as two video files may be): each camera's frames go out on
            # `left` / `right`, which the per-camera detectors take; a StereoFrame holds one size.
            self.sizes_differ = True
            self._said.append(Played("log", text=sizes_differ_text(self.name, left.shape, right.shape),
                                     level="warning"))
        pairs = self.pairer.push(stamp, left, right)
        said, self._said = self._said, []
        return said + [Played("frame", s, (a, b)) for s, a, b in pairs]

    def reset(self) -> None:
        self.pairer.reset()


def played_live(events, says: LiveCameraLog, max_frames: int, pairs: LivePairs | None = None):
    """Live cameras' events (`events`: media.cameras.live_frames' CameraEvents, closed by this) as
    `Played` events until they end or `max_frames` (0: all) went out: each grab's images as a frame
    (`pairs`: a camera pair's, through LivePairs, what it says on the way included), one index a
    frame; the cameras' openings and losses as "camera" events (LiveCameraLog: said, counted and
    reported), `pairs` reset after a loss."""
    i = 0
    try:
        for ev in events:
            if ev.kind != "frames":
                said = says.of(ev.kind, ev.attempts, ev.lost, i)
                yield Played("camera", text=said.text, level=said.level, fields=said.report, error=said.error)
                if ev.kind == "lost" and pairs is not None:
                    pairs.reset()
                continue
            for p in ([Played("frame", ev.stamp, ev.images)] if pairs is None else pairs.push(ev.stamp, ev.images)):
                if p.kind != "frame":
                    yield p
                elif max_frames <= 0 or i < max_frames:
                    yield p._replace(index=i)
                    i += 1
            if 0 < max_frames <= i:
                return
    finally:
        events.close()
