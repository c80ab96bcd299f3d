"""Multi-person test footage made from single-person takes: two videos' frames side by side.

A camera's take with another take's frames pasted beside it (at the right of the canvas, the take's
own image where it was, so a calibration widened to the canvas, `widened_camera`, still fits its
person) gives that camera a second person who is nowhere in the other cameras' views: a bystander
the actor must never be confused with. Used by tests/test_people.py and bench/people.py.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Iterable

import cv2
import numpy as np


def side_by_side(image: np.ndarray, beside: np.ndarray) -> np.ndarray:
    """`image` with `beside` to its right, cropped or padded (black) to `image`'s height."""
    h = image.shape[0]
    b = beside[:h]
    if len(b) < h:
        b = np.vstack([b, np.zeros((h - len(b),) + b.shape[1:], b.dtype)])
    return np.hstack([image, b])


def read_frames(path: str | Path, max_frames: int = 0, flip: bool = False) -> list[np.ndarray]:
    """A video's frames (BGR), at most `max_frames` (0: all), mirrored left-right when `flip`."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise ValueError(f"{path}: cannot be opened as a video")
    out = []
    try:
        while not max_frames or len(out) < max_frames:
            ok, img = cap.read()
            if not ok:
                break
            out.append(img[:, ::-1].copy() if flip else img)
    finally:
        cap.release()
    if not out:
        raise ValueError(f"{path}: no frame could be read")
    return out


def write_video(path: str | Path, frames: Iterable[np.ndarray], fps: float) -> int:
    """Frames written as an MP4 (mp4v) at `fps`; returns how many."""
    writer, n = None, 0
    for img in frames:
        if writer is None:
            writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (img.shape[1], img.shape[0]))
            if not writer.isOpened():
                raise ValueError(f"{path}: cannot be written as a video")
        writer.write(img)
        n += 1
    if writer is not None:
        writer.release()
    return n


def widened_camera(camera, width: int):
    """A motion.capture.multiview.Camera whose image is `width` px wide, its own image at the left
    (intrinsics and pose unchanged): the calibration of a `side_by_side` canvas."""
    return replace(camera, width=int(width))
