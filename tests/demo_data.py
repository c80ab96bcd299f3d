"""The Pose2Sim demo (../shared/data/pose2sim_demo) for tests and benchmarks, computed once per process.

- `demo_dir(shared_data)`: the demo folder, or pytest.skip with a reason when it is absent.
- `DEMO_CAMERAS`, `demo_video(shared_data, name)`, `demo_calibration_path(shared_data)`.
- `demo_cameras(shared_data)`: the QCA calibration of all four cameras fitted to the videos
  (cam01/cam02 are 1080 px wide, calibrated at 1088: taken as the top-left 1080 columns of the sensor, principal point unchanged — see
  motion.capture.multiview.CameraGroup.fit_to_images; reprojection picks it, tests/test_calibration_import.py).
- `demo_tracks(shared_data)`: MediaPipe keypoints (motion.capture.pose.detect_video, default
  PoseDetector) of the 100 frames of every camera, {name: PoseTrack}; about 15 s of CPU once.
- `demo_points(shared_data)`: the same stacked for multi-view use: effector pixels (4, 100, 5, 2),
  confidences (4, 100, 5) (0 where missing), every keypoint's pixels (4, 100, K, 2) and
  confidences (4, 100, K) (motion.capture.pose.KEYPOINT_NAMES).
- `demo_left_right(shared_data)`: all four cameras' effectors triangulated raw and with the
  left/right fix over the whole clip (motion.capture.pose.left_right_of_views: each limb whole, the facing
  from the nose and the head): (the cameras, raw MultiViewPoints, LeftRight).

Everything is cached with functools, so every test module of a session shares one detection.
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

DEMO_CAMERAS = ("cam01", "cam02", "cam03", "cam04")
DEMO_FPS = 60.0
DEMO_CROP = "topleft"


def demo_dir(shared_data: Path) -> Path:
    d = Path(shared_data) / "pose2sim_demo"
    if not (d / "calibration" / "Calib.qca.txt").is_file() or not (d / "videos").is_dir():
        pytest.skip(f"the Pose2Sim demo is not at {d} (calibration/Calib.qca.txt and videos/)")
    return d


def demo_calibration_path(shared_data: Path) -> Path:
    return demo_dir(shared_data) / "calibration" / "Calib.qca.txt"


def demo_video(shared_data: Path, name: str) -> Path:
    return demo_dir(shared_data) / "videos" / f"{name}.mp4"


@functools.cache
def demo_video_sizes(shared_data: Path) -> dict[str, tuple[int, int]]:
    from media.recordings import video_size

    return {name: video_size(str(demo_video(shared_data, name))) for name in DEMO_CAMERAS}


@functools.cache
def demo_cameras(shared_data: Path, crop: str = DEMO_CROP):
    from motion.capture.calibration_formats import parse_qca

    path = demo_calibration_path(shared_data)
    group = parse_qca(path.read_text(), str(path), list(DEMO_CAMERAS))
    fitted, _ = group.fit_to_images(demo_video_sizes(shared_data), crop=crop, where="videos")
    return fitted


@functools.cache
def demo_tracks(shared_data: Path) -> dict:
    pose = pytest.importorskip("motion.capture.pose", reason="motion.capture.pose (mediapipe) is not importable")
    return {name: pose.detect_video(str(demo_video(shared_data, name))) for name in DEMO_CAMERAS}


@functools.cache
def demo_points(shared_data: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    from motion.capture.pose import KEYPOINT_NAMES, stack_tracks

    tracks = demo_tracks(shared_data)
    return stack_tracks([tracks[n] for n in DEMO_CAMERAS], KEYPOINT_NAMES)


@functools.cache
def demo_left_right(shared_data: Path):
    from motion.capture.pose import left_right_of_views

    group = demo_cameras(shared_data)
    px, conf, kpx, kconf = demo_points(shared_data)
    return group, group.triangulate(px, conf), left_right_of_views(group, px, conf, kpx, kconf)
