"""stereo_capture: stereo pairs from cameras, video files, an image folder, or a synthetic rig.

Sources (`source`; what they decide over names, offsets and stamps is motion.capture.streams'):
- `synthetic`: two virtual cameras (motion.capture.synthetic.default_rig, drawn by SyntheticTake)
  render the project's own generated walk (`motion` empty) or a BVH clip (re-centred on the rig's
  walkway, drawn with the actor's own shoulders, hips, elbows and knees) with the default colour
  markers, image noise and occluders. The matching calibration is written to `calibration_out`
  (atomically) before the first pair; the true end-effectors go out on `truth`, the true joint
  values (generated walk only) on `truth_joints`; `save_dir` also writes a stereo recording folder.
- `images`: a stereo recording folder (`path`; media.recordings.StereoRecording). An unreadable
  image or a pair of two sizes is logged with its file name, counted and skipped.
- `video`: two files (`left`, `right`; media.recordings.VideoPairReader: paired by time stamp, the
  mismatches logged; `loop`; `sync` a sync JSON or `motion`) or two or more (`videos`, read in step:
  VideoSetReader; a video that ends first is a fault naming it). A video that cannot be opened, or a
  sync file that does not name the graph's cameras, stops the node at setup naming the file; one
  that ends before its header's frame count ends the stream with a warning naming file and frame.
- `camera`: two device indices or paths (`left`, `right`), one side-by-side device (`right` empty)
  or `devices` (media.cameras.live_frames). A camera that cannot be opened or stops delivering is
  reported (log and a `camera` status event) and reopened every `retry_s` seconds. `sync: motion`
  estimates the two cameras' offset over the first `sync_warmup_s` x `fps` pairs, then holds one
  camera back by that many frames (motion.capture.streams.LivePairs); where it cannot (no
  person, one standing still) the pairs go out as grabbed, and the fault says so.
Outputs: `frames` (StereoFrame, both images: not published when the two cameras' sizes differ),
`left` and `right` (CameraFrame, one camera's image each, the same `frame_index`: a per-camera
detector receives half the bytes; with `videos` or `devices` one output per camera, named after
it), `preview` and `preview_<camera>` (scaled to `preview_height` px when > 0: the renderer's
pair and tiles) and the synthetic truths. File and synthetic sources are lossless and honour
`speed`; live cameras are read as fast as they deliver and stamped on arrival: a live graph
connects the consumers of `frames` with `mode: latest`, so that old pairs are dropped, never queued.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from bus.node import Node, main
from bus.params import Param
from media.cameras import live_frames, pair_devices
from media.recordings import StereoRecording, StereoRecordingWriter, VideoPairReader, VideoSetReader, video_rate
from media.scaling import at_most_height
from motion.capture import streams
from msgs import CameraFrame, EffectorFrame, JointFrame, StereoFrame

from .common import DEFAULT_CHARACTER, effector_frame, joint_frame, load_character, spec_field

# Messages a reliable consumer's pipe holds before the capture waits for it. Images are megabytes
# (a 1080x1920 pair is 12 MB): a consumer slower than the capture (a pose detector) must hold the
# capture back after a few frames, instead of ZeroMQ queueing the whole video in memory (the
# transport's default is 1000 messages a pipe). Node.reliable_hwm sets it on the socket before it binds.
IMAGE_PIPE_MESSAGES = 4


def synthetic_motion(motion: str, fps: float, duration_s: float, seed: int, character):
    """What the synthetic source renders: (stamps (N,), truth effectors (N, 5, 3), body points
    {name: (N, 3)} for the renderer, true joints (N, 15) or None): motion empty, the generated walk
    (motion.capture.synthetic.walk_motion); a BVH path, its effector tracks
    (motion.formats.bvh.clip_effector_tracks) on the rig's walkway (motion.capture.synthetic.clip_on_walkway)."""
    from motion.capture import synthetic

    if not motion:
        return synthetic.walk_motion(duration_s, fps, seed, character)
    from motion.formats.bvh import clip_effector_tracks, parse_bvh

    try:
        text = Path(motion).read_text()
    except OSError as e:
        raise ValueError(f"{motion}: cannot read the motion ({e.strerror})") from None
    except UnicodeDecodeError:
        raise ValueError(f"{motion}: not a text (BVH) file") from None
    t = clip_effector_tracks(parse_bvh(text, motion), motion)
    return synthetic.clip_on_walkway(t.times, t.positions, t.bases, t.middles, t.fps, fps)


class StereoCapture(Node):
    """Publishes synchronised stereo pairs."""

    type_name = "stereo_capture"
    reliable_hwm = IMAGE_PIPE_MESSAGES
    outputs = {"frames": StereoFrame, "left": CameraFrame, "right": CameraFrame, "preview": StereoFrame,
               "preview_left": CameraFrame, "preview_right": CameraFrame,
               "truth": EffectorFrame, "truth_joints": JointFrame}
    params = {
        "source": Param(str, "synthetic", "where the pairs come from", ("synthetic", "images", "video", "camera")),
        "path": Param(str, "", "images: the recording folder"),
        "left": Param(str, "", "video: left file; camera: left device index or path (empty: 0)"),
        "right": Param(str, "", "video: right file; camera: right device index or path (empty: side-by-side)"),
        "devices": Param(list, [], "camera: two or more device indices or paths, one camera each (instead of "
                                   "left/right); each camera's frames go out on an output named after it: "
                                   "`cameras`, else cam1 .. camN"),
        "videos": Param(list, [], "video: two or more files, one camera each, read frame for frame (instead of "
                                  "left/right); each camera's frames go out on an output named after it: "
                                  "`cameras`, else the files' stems (cam1.mp4 -> cam1)"),
        "fps": Param(float, 30.0, "synthetic frame rate; images without timestamps.csv; camera request"),
        "speed": Param(float, 0.0, "file/synthetic sources: 1 = recorded timing, 0 = as fast as possible"),
        "motion": Param(str, "", "synthetic: a BVH clip to render; empty = the generated walk"),
        "duration_s": Param(float, 8.0, "synthetic generated walk: its length"),
        "seed": Param(int, 0, "synthetic: random seed (walk, noise, occluders)"),
        "noise_sigma": Param(float, 2.0, "synthetic: image noise (grey levels)"),
        "occluders": Param(int, 0, "synthetic: random dark rectangles per image"),
        "marker_radius_m": Param(float, 0.04, "synthetic: marker radius"),
        "character": Param(str, DEFAULT_CHARACTER, "synthetic: the walking body's dimensions"),
        "calibration_out": Param(str, "out/calib.yaml", "synthetic: where the rig's calibration is written"),
        "save_dir": Param(str, "", "synthetic: also write the pairs as a stereo recording folder"),
        "max_frames": Param(int, 0, "stop after this many pairs (0 = all)"),
        "loop": Param(bool, False, "video (left, right): play the pair again from its start when it ends, the stamps "
                                   "going on (a soak on a short take); until stopped or max_frames"),
        "retry_s": Param(float, 1.0, "camera: seconds between attempts to (re)open a camera"),
        "preview_height": Param(int, 0, "also publish the images scaled to this height on `preview` (both) and "
                                        "`preview_<camera>` (each camera) (0: not)"),
        "sync": Param(str, "", "video: the videos' offsets — a sync JSON (python -m tools.sync; with `videos` "
                               "naming every camera), or `motion` to estimate them from the person's keypoints "
                               "over the first sync_warmup_s (with `videos`: every pair of cameras, as tools.sync; camera: "
                               "`motion` only, over the first sync_warmup_s x fps pairs); empty: none"),
        "cameras": Param(list, [], "video with sync: the left and right cameras' names in the sync file (empty: "
                                   "the cameras whose videos the file names, else its only two); with `videos`: "
                                   "each video's camera name (its output's)"),
        "sync_warmup_s": Param(float, 3.0, "sync=motion: the seconds of each video (camera: x fps pairs) the offset "
                                           "is estimated on"),
    }

    @classmethod
    def stream_names(cls, spec) -> list[str]:
        """The cameras this capture publishes one CameraFrame output each for (the graph's `each:`):
        `videos`' cameras (`cameras`, else the files' stems), else left and right."""
        return streams.stream_names(spec_field(spec, "params"))

    @classmethod
    def output_types(cls, spec=None) -> dict:
        out = dict(cls.outputs)
        names = streams.camera_streams(spec_field(spec, "params"))
        if names is not None:       # each camera's own outputs instead of left and right
            del out["left"], out["right"], out["preview_left"], out["preview_right"]
            out.update({n: CameraFrame for c in names for n in (c, f"preview_{c}")})
        return out

    def setup(self) -> None:
        src, sync = self.p["source"], streams.check_params(self.p)
        self.cameras = self.stream_names({"params": self.p})
        self.sources = {cam: src for cam in self.cameras}     # where each camera's frames come from
        self.sizes_differ, self.videos, self.save, self.stamp0 = False, None, None, 0.0
        if src == "synthetic":
            self._setup_synthetic()
        elif src == "images":
            self.take = StereoRecording(self.p["path"], self.p["fps"])
            self.set_total(self._limit(len(self.take)))
        elif src == "video" and self.p["videos"]:
            offsets = self._logged(streams.videos_sync_offsets(sync, self.cameras, self.p["videos"],
                                                               self.p["sync_warmup_s"], video_rate)) if sync else None
            self.videos = VideoSetReader(self.p["videos"], self.cameras, self.p["fps"], offsets)
            if offsets:
                self.log.info("sync: %s; frames skipped at the start: %s", sync, ", ".join(
                    f"{c} {n}" for c, n in self.videos.skipped.items()))
            self.log.info("videos: %s", self.videos.describe())
            self.sources = {cam: v.path for cam, v in zip(self.cameras, self.videos.videos)}
            n = self.videos.expected_frames()
            self.set_total(self._limit(n) if n else None)
        elif src == "video":
            offset = self._logged(streams.pair_sync_offset(sync, self.p["left"], self.p["right"], self.p["cameras"],
                                                           self.p["sync_warmup_s"], video_rate))
            self.videos = VideoPairReader(self.p["left"], self.p["right"], self.p["fps"], offset)
            for note in self.videos.notes:
                self.log.warning("video: %s", note)
            self.log.info("video: %s", self.videos.describe())
            n = self.videos.expected_pairs()
            self.set_total((self.p["max_frames"] or None) if self.p["loop"] else (self._limit(n) if n else None))
            self.sources = {cam: v.path if v.path != cam else src for cam, v in zip(self.cameras, self.videos.videos)}
        if self.videos is not None:
            self.sizes_differ = self.videos.sizes_differ
        elif self.p["devices"]:
            self.sources = {cam: str(dev) for cam, dev in zip(self.cameras, self.p["devices"])}

    def _logged(self, found: tuple):
        """The offset(s) of a sync found as (offsets, [(log level, sentence)]), its sentences logged."""
        for level, text in found[1]:
            getattr(self.log, level)("%s", text)
        return found[0]

    def _limit(self, n: int) -> int:
        return min(n, self.p["max_frames"]) if self.p["max_frames"] > 0 else n

    def _setup_synthetic(self) -> None:
        from motion.capture import synthetic

        character = load_character(self.p["character"])
        self.take = synthetic.SyntheticTake(
            synthetic.default_rig(character=character),
            *synthetic_motion(self.p["motion"], self.p["fps"], self.p["duration_s"], self.p["seed"], character),
            marker_radius_m=self.p["marker_radius_m"], noise_sigma=self.p["noise_sigma"],
            occluders=self.p["occluders"], seed=self.p["seed"])
        out = self.take.rig.calibration.save_whole(self.p["calibration_out"])   # a triangulate node sees all or none
        n = self._limit(len(self.take))
        if self.p["save_dir"]:      # a stereo recording folder of the pairs (written as they go out)
            self.save = StereoRecordingWriter(self.p["save_dir"])
            if self.save.replaced:
                self.log.info("save_dir %s: replaced an earlier recording (%d images)", self.p["save_dir"],
                              self.save.replaced)
            self.save.write_timestamps(self.take.stamps[:n])
        self.set_total(n)
        self.log.info("synthetic: %d pairs at %.0f fps of %s, calibration in %s", n,
                      self.p["fps"], self.p["motion"] or "the generated walk", out)

    def run(self) -> None:
        """Every source played as motion.capture.streams.Played events: each frame published (file and
        synthetic sources paced at `speed`; live cameras as fast as they deliver), the rest said."""
        t0: list = []
        src, played = self.p["source"], self._played()
        try:
            for ev in played:
                if ev.kind != "frame":
                    self._said(ev)
                    continue
                if src != "camera":
                    self.pace(ev.stamp - self.stamp0, self.p["speed"], t0)
                if ev.index == 0 and src == "camera" and not self.p["devices"]:
                    # a stamp is its grab time less the start: the clock for the latency downstream
                    self.share_clock(self.start, 1.0, 1.0 / self.p["fps"], ev.stamp)
                elif ev.index == 0 and src == "video" and not self.p["videos"]:   # played in real time: the same
                    self.share_clock(t0[0] if t0 else None, self.p["speed"], 1.0 / self.videos.videos[0].fps, ev.stamp)
                if self.save:
                    self.save.write(ev.index, *ev.images)
                self._publish(ev)
                if src == "synthetic":
                    self._publish_truth(ev.index)
        finally:
            played.close()
            if self.videos is not None:
                self.videos.close()

    def _played(self):
        """The source's Played events (motion.capture.streams): a take of pairs (synthetic, images), two
        videos paired by time (`loop`, the end said), N videos in step (a video that ends first: a
        fault, the take going on with the cameras left while two do), or the live cameras."""
        stop, n = (lambda: self.stopping), self.p["max_frames"]
        if self.p["source"] in ("synthetic", "images"):
            self.stamp0 = self.take.stamps[0] if len(self.take) else 0.0
            return streams.played_stereo(self.take, self._limit(len(self.take)), stop)
        if self.p["source"] == "video":
            return (streams.played_frames(self.videos, self.cameras, n, stop) if self.p["videos"]
                    else streams.played_pairs(self.videos, self.p["loop"], n, stop))
        # Live cameras (media.cameras.live_frames), stamped at their grab less the start.
        self.start = time.monotonic()
        if self.p["devices"]:
            devices, name, pairs, unit = self.p["devices"], "+".join(map(str, self.p["devices"])), None, "frames"
            who = lambda lost: f"camera(s) {', '.join(self.cameras[k] for k in lost)}"  # noqa: E731
        else:   # a pair; sync=motion holds the first pairs until the offset is estimated on them
            (devices, name), unit = pair_devices(self.p["left"], self.p["right"]), "pairs"
            who = lambda lost: f"camera {name}"  # noqa: E731
            pairs = self.pairs = streams.LivePairs(name, streams.warmup_pairs(self.p["sync_warmup_s"], self.p["fps"])
                                                   if self.p["sync"].strip() == "motion" else None, self.p["fps"])
        says = streams.LiveCameraLog("cameras" if self.p["devices"] else "camera", name, self.p["retry_s"], who, unit)
        return streams.played_live(live_frames(devices, self.p["fps"], self.p["retry_s"], stop, self.start),
                                   says, n, pairs)

    def _said(self, ev) -> None:
        """A play's line for the log or fault, or a live camera's event for the log (level None: not)
        and the `camera` status event (motion.capture.streams.Played), counted when an error."""
        self.errors += ev.error
        if ev.kind == "fault":
            self.fault(ev.text, **ev.fields)
        elif ev.level is not None:
            getattr(self.log, ev.level)("%s", ev.text)
        if ev.kind == "camera":
            self.report("camera", **ev.fields)

    def _publish(self, ev) -> None:
        """Each camera's image on its output, the first two on `frames` (a StereoFrame: both present and
        of one size); preview_height > 0: each scaled on `preview_<camera>` (the renderer's tiles, any
        number of cameras) and, with `frames`, the two on `preview`."""
        stamp, index, src, h = float(ev.stamp), ev.index, self.p["source"], self.p["preview_height"]
        images = ev.images if isinstance(ev.images, dict) else dict(zip(self.cameras, ev.images))
        for cam, img in images.items():
            self.publish(cam, CameraFrame(stamp=stamp, image=img, frame_index=index, camera=cam,
                                          source=self.sources[cam]))
        small = {cam: at_most_height(img, h) for cam, img in images.items()} if h > 0 else {}
        for cam, img in small.items():
            self.publish(f"preview_{cam}", CameraFrame(stamp=stamp, image=img, frame_index=index, camera=cam,
                                                      source=src))
        a, b = self.cameras[:2]
        if src == "camera" and not self.p["devices"]:
            self.sizes_differ = self.pairs.sizes_differ
        if not self.sizes_differ and a in images and b in images and images[a].shape == images[b].shape:
            self.publish("frames", StereoFrame(stamp=stamp, left=images[a], right=images[b], frame_index=index,
                                               source=src))
            if h > 0:
                self.publish("preview", StereoFrame(stamp=stamp, left=small[a], right=small[b], frame_index=index,
                                                    source=src))

    def _publish_truth(self, i: int) -> None:
        """The synthetic take's true end-effectors (and joints, the generated walk) of its frame i."""
        take = self.take
        self.publish("truth", effector_frame(take.stamps[i:i + 1], take.truth[i:i + 1], np.ones((1, 5), bool),
                                             source="synthetic truth"))
        if take.truth_joints is not None:
            self.publish("truth_joints", joint_frame(take.stamps[i:i + 1], take.truth_joints[i:i + 1],
                                                     np.ones((1, 15), bool)))


if __name__ == "__main__":
    raise SystemExit(main(StereoCapture))
