"""The rendered clips (../shared/data/render: walk, dance) for benchmarks and tests: their precomputed
MediaPipe landmarks as the project's keypoints, the unsynchronised cut of them, frame-rate variants.

- `render_dir(clip, root)`: the clip's folder (FileNotFoundError naming it when absent).
- `render_keypoints(clip, camera, start=0, root=...)`: (px (T, K, 2), visibility (T, K)) of
  mediapipe/camK.npy from frame `start` (motion.capture.pose.KEYPOINTS' landmarks): the unsync
  video of a camera whose offset is k is the render cut to start k frames late, so its landmarks
  are about the synchronous ones from frame k.
- `unsync_offsets(clip)`: {camera: frames} of unsync/offsets.json (frame i of unsync/camK.mp4 is
  scene frame i + offset).
- `at_rate(px, conf, fps, phase)`: a 30 fps track as a 15 fps one (every other frame dropped, from
  frame `phase`) or a 60 fps one (every frame shown twice), and how much later (s) the scene's
  events come in the new video than in the old, added to the truth an offset is scored against:
  -phase/30 for 15 fps; 0 for 60 fps, whose frames' content is taken at their first showing (a
  30 fps camera's frames pair with those; the second showing is 1/60 s late).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from motion.capture.pose import KEYPOINTS

ROOT = Path(__file__).resolve().parents[1]
RENDER = ROOT.parent / "shared" / "data" / "render"
CLIPS = ("walk", "dance")
CAMERAS = ("cam1", "cam2", "cam3", "cam4")
FPS = 30.0
_LANDMARKS = np.array(list(KEYPOINTS.values()))


def render_dir(clip: str, root: Path = RENDER) -> Path:
    d = Path(root) / clip
    if not (d / "mediapipe").is_dir() or not (d / "calib.yaml").is_file():
        raise FileNotFoundError(f"the {clip} render is not at {d} (mediapipe/, calib.yaml)")
    return d


def render_keypoints(clip: str, camera: str, start: int = 0, root: Path = RENDER) -> tuple[np.ndarray, np.ndarray]:
    lm = np.load(render_dir(clip, root) / "mediapipe" / f"{camera}.npy")[start:]
    return lm[:, _LANDMARKS, :2].astype(np.float64), np.nan_to_num(lm[:, _LANDMARKS, 3].astype(np.float64))


def unsync_offsets(clip: str, root: Path = RENDER) -> dict[str, int]:
    return {k: int(v) for k, v in json.loads((render_dir(clip, root) / "unsync" / "offsets.json").read_text()).items()}


def at_rate(px: np.ndarray, conf: np.ndarray, fps: float, phase: int = 0):
    """(px, conf, fps, shift s) of a 30 fps track at 15 fps (frames phase, phase + 2, ...) or 60 fps
    (each frame twice); 30: unchanged. shift: see the module."""
    if fps == FPS:
        return px, conf, fps, 0.0
    if fps == FPS / 2:
        return px[phase::2], conf[phase::2], fps, -phase / FPS
    if fps == FPS * 2:
        return np.repeat(px, 2, axis=0), np.repeat(conf, 2, axis=0), fps, 0.0
    raise ValueError(f"a render's track is at {FPS:g} fps; give 15, 30 or 60, got {fps:g}")
