"""stereo_capture: stereo pairs from cameras, video files, an image folder, or a synthetic rig.

Sources (`source`):
- `synthetic`: two virtual cameras (motion.synthetic.default_rig) render a motion — the project's
  own generated walk (`motion` empty) or a BVH clip (`motion` = path) — with the default colour
  markers over a simple body, image noise and occluders. It writes the matching calibration to
  `calibration_out` before the first pair, publishes the true end-effectors on `truth` and the
  true joint values (generated walk only) on `truth_joints`; `save_dir` also writes the pairs as a
  stereo recording folder.
- `images`: a stereo recording folder (`path` with left/ and right/, sorted names pair them,
  optional timestamps.csv `frame,time`).
- `video`: two video files (`left`, `right`).
- `camera`: two device indices (`left`, `right`), or one side-by-side device (`left`, `right`
  empty) split in half. A camera that disconnects is reported and reopened every second.
File and synthetic sources are lossless and honour `speed`; live cameras are read as fast as they
deliver (the graph's `latest` inputs drop old pairs downstream).
"""
from __future__ import annotations

import csv
import time
from pathlib import Path

import cv2
import numpy as np

from bus.node import Node, main
from bus.params import Param
from msgs import EffectorFrame, JointFrame, StereoFrame

from .common import DEFAULT_CHARACTER, effector_frame, joint_frame, load_character

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}


def list_recording(folder: str) -> tuple[list[Path], list[Path], np.ndarray | None]:
    """Left and right image paths of a stereo recording folder, and its timestamps (or None)."""
    root = Path(folder)
    sides = []
    for side in ("left", "right"):
        d = root / side
        if not d.is_dir():
            raise ValueError(f"{root}: no {side}/ folder (a stereo recording has left/ and right/)")
        sides.append(sorted(p for p in d.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES))
    left, right = sides
    if len(left) != len(right):
        raise ValueError(f"{root}: left/ has {len(left)} images but right/ has {len(right)}")
    if not left:
        raise ValueError(f"{root}: no images in left/ and right/")
    stamps = None
    ts = root / "timestamps.csv"
    if ts.exists():
        with open(ts, newline="") as f:
            rows = list(csv.reader(f))
        if not rows or [c.strip() for c in rows[0][:2]] != ["frame", "time"]:
            raise ValueError(f"{ts}:1: expected the header frame,time")
        stamps = np.full(len(left), np.nan)
        for lineno, row in enumerate(rows[1:], start=2):
            try:
                k, t = int(row[0]), float(row[1])
            except (ValueError, IndexError):
                raise ValueError(f"{ts}:{lineno}: expected an integer frame and a number time, got {row}") from None
            if 0 <= k < len(left):
                stamps[k] = t
        if np.isnan(stamps).any():
            raise ValueError(f"{ts}: no time for frame(s) {np.flatnonzero(np.isnan(stamps))[:10].tolist()}")
    return left, right, stamps


class StereoCapture(Node):
    """Publishes synchronised stereo pairs."""

    type_name = "stereo_capture"
    outputs = {"frames": StereoFrame, "truth": EffectorFrame, "truth_joints": JointFrame}
    params = {
        "source": Param(str, "synthetic", "where the pairs come from", ("synthetic", "images", "video", "camera")),
        "path": Param(str, "", "images: the recording folder"),
        "left": Param(str, "", "video: left file; camera: left device index"),
        "right": Param(str, "", "video: right file; camera: right device index (empty: side-by-side)"),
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
    }

    def setup(self) -> None:
        src = self.p["source"]
        self.count = 0
        if src == "synthetic":
            self._setup_synthetic()
        elif src == "images":
            if not self.p["path"]:
                raise ValueError("source images needs parameter path (a folder with left/ and right/)")
            self.left_paths, self.right_paths, stamps = list_recording(self.p["path"])
            n = len(self.left_paths)
            self.stamps = stamps if stamps is not None else np.arange(n) / self.p["fps"]
            self.set_total(self._limit(n))
        elif src == "video":
            self.caps = [self._open_video(self.p["left"]), self._open_video(self.p["right"])]
            n = int(min(c.get(cv2.CAP_PROP_FRAME_COUNT) for c in self.caps))
            self.set_total(self._limit(n) if n > 0 else None)
        else:
            self.caps = None

    def _limit(self, n: int) -> int:
        return min(n, self.p["max_frames"]) if self.p["max_frames"] > 0 else n

    def _open_video(self, path: str):
        if not path or not Path(path).is_file():
            raise ValueError(f"video source: file {path!r} not found (set parameters left and right)")
        cap = cv2.VideoCapture(path)
        if not cap.isOpened():
            raise ValueError(f"{path}: cannot be opened as a video")
        return cap

    def _setup_synthetic(self) -> None:
        from motion import synthetic
        from motion.body import skeleton_points

        character = load_character(self.p["character"])
        self.rig = synthetic.default_rig(character=character)
        self.truth_joints = None
        if self.p["motion"]:
            from motion.bvh import clip_effector_tracks, parse_bvh

            path = self.p["motion"]
            try:
                text = Path(path).read_text()
            except OSError as e:
                raise ValueError(f"{path}: cannot read the motion ({e.strerror})") from None
            tracks = clip_effector_tracks(parse_bvh(text, path), path)
            keep = np.arange(0, tracks.n_frames, max(1, int(round(tracks.fps / self.p["fps"]))))
            self.stamps = tracks.times[keep]
            self.truth = tracks.positions[keep]
            self.bodies = [None] * len(keep)
        else:
            self.stamps, self.truth_joints, self.truth = synthetic.generated_walk(
                self.p["duration_s"], self.p["fps"], self.p["seed"], character)
            pts = skeleton_points(self.truth_joints, character)
            self.bodies = [{k: v[i] for k, v in pts.items()} for i in range(len(self.stamps))]
        out = Path(self.p["calibration_out"])
        out.parent.mkdir(parents=True, exist_ok=True)
        self.rig.calibration.save_calibration(out)
        self.rng = np.random.default_rng(self.p["seed"])
        if self.p["save_dir"]:
            for side in ("left", "right"):
                (Path(self.p["save_dir"]) / side).mkdir(parents=True, exist_ok=True)
        self.set_total(self._limit(len(self.stamps)))
        self.log.info("synthetic: %d pairs at %.0f fps, calibration in %s", self._limit(len(self.stamps)),
                      self.p["fps"], out)

    def run(self) -> None:
        {"synthetic": self._run_synthetic, "images": self._run_images,
         "video": self._run_video, "camera": self._run_camera}[self.p["source"]]()

    def _pair(self, stamp: float, left, right, index: int) -> None:
        self.publish("frames", StereoFrame(stamp=float(stamp), left=left, right=right, frame_index=index,
                                           source=self.p["source"]))

    def _run_synthetic(self) -> None:
        from motion.synthetic import render_stereo_pair

        t0: list = []
        n = self._limit(len(self.stamps))
        save = Path(self.p["save_dir"]) if self.p["save_dir"] else None
        if save:
            (save / "timestamps.csv").write_text("frame,time\n" + "".join(
                f"{i},{self.stamps[i]!r}\n" for i in range(n)))
        for i in range(n):
            if self.stopping:
                return
            self.pace(self.stamps[i] - self.stamps[0], self.p["speed"], t0)
            left, right = render_stereo_pair(self.rig, self.bodies[i], self.truth[i], self.p["marker_radius_m"],
                                             self.p["noise_sigma"], self.rng, self.p["occluders"])
            if save:
                cv2.imwrite(str(save / "left" / f"{i:06d}.png"), left)
                cv2.imwrite(str(save / "right" / f"{i:06d}.png"), right)
            self._pair(self.stamps[i], left, right, i)
            self.publish("truth", effector_frame(self.stamps[i:i + 1], self.truth[i:i + 1], np.ones((1, 5), bool),
                                                 source="synthetic truth"))
            if self.truth_joints is not None:
                self.publish("truth_joints", joint_frame(self.stamps[i:i + 1], self.truth_joints[i:i + 1],
                                                         np.ones((1, 15), bool)))

    def _run_images(self) -> None:
        t0: list = []
        for i in range(self._limit(len(self.left_paths))):
            if self.stopping:
                return
            self.pace(self.stamps[i] - self.stamps[0], self.p["speed"], t0)
            imgs = []
            for p in (self.left_paths[i], self.right_paths[i]):
                img = cv2.imread(str(p), cv2.IMREAD_COLOR)
                if img is None:
                    self.errors += 1
                    self.log.error("%s: unreadable image; pair %d skipped", p, i)
                    break
                imgs.append(img)
            if len(imgs) != 2:
                continue
            if imgs[0].shape != imgs[1].shape:
                self.errors += 1
                self.log.error("pair %d: %s is %s but %s is %s; skipped", i, self.left_paths[i].name,
                               imgs[0].shape[:2], self.right_paths[i].name, imgs[1].shape[:2])
                continue
            self._pair(self.stamps[i], imgs[0], imgs[1], i)

    def _run_video(self) -> None:
        t0: list = []
        fps = self.caps[0].get(cv2.CAP_PROP_FPS) or self.p["fps"]
        i = 0
        while not self.stopping and (self.p["max_frames"] <= 0 or i < self.p["max_frames"]):
            ok_l, left = self.caps[0].read()
            ok_r, right = self.caps[1].read()
            if not (ok_l and ok_r):
                break
            self.pace(i / fps, self.p["speed"], t0)
            self._pair(i / fps, left, right, i)
            i += 1

    def _open_cameras(self):
        def dev(s):
            return int(s) if s.strip().lstrip("-").isdigit() else s
        if self.p["right"]:
            caps = [cv2.VideoCapture(dev(self.p["left"] or "0")), cv2.VideoCapture(dev(self.p["right"]))]
        else:
            caps = [cv2.VideoCapture(dev(self.p["left"] or "0"))]
        if not all(c.isOpened() for c in caps):
            for c in caps:
                c.release()
            return None
        return caps

    def _run_camera(self) -> None:
        start = time.monotonic()
        i = 0
        while not self.stopping and (self.p["max_frames"] <= 0 or i < self.p["max_frames"]):
            if self.caps is None:
                self.caps = self._open_cameras()
                if self.caps is None:
                    self.errors += 1
                    self.log.warning("camera %s/%s not available; retrying in 1 s", self.p["left"] or "0",
                                     self.p["right"] or "(side-by-side)")
                    time.sleep(1.0)
                    continue
            frames = [c.read() for c in self.caps]
            if not all(ok for ok, _ in frames):
                self.log.warning("camera disconnected after %d pairs; reopening", i)
                for c in self.caps:
                    c.release()
                self.caps = None
                continue
            if len(frames) == 1:
                img = frames[0][1]
                w = img.shape[1] // 2
                left, right = img[:, :w], img[:, w:2 * w]
            else:
                left, right = frames[0][1], frames[1][1]
            self._pair(time.monotonic() - start, np.ascontiguousarray(left), np.ascontiguousarray(right), i)
            i += 1


if __name__ == "__main__":
    raise SystemExit(main(StereoCapture))
