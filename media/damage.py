"""Damaged copies of a video, for fault-injection tests and benchmarks (issue #17): what goes wrong
with real footage, made from a good recording with OpenCV.

    write_damaged_copy(src, dst, *, stop_after=None, black=(), noise=(), empty=(), seed=0) -> int

writes `dst` (mp4v, the source's rate and size) from `src`'s frames and returns the frames written:
- stop_after N: the camera stops after N frames (the copy has N frames; its header says so);
- black: frames the camera dropped, delivered black (as a capture card fills a frame it lost);
- noise: corrupt frames (their pixels garbage: uniform noise in 16 x 16 px blocks, as a broken
  stream decodes);
- empty: frames with nobody in view (the person left): the frame's own mean colour, flat.
Frame numbers count from 0. Like the rest of media/, it imports nothing of the project.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

__all__ = ["write_damaged_copy"]


def write_damaged_copy(src, dst, *, stop_after: int | None = None, black=(), noise=(), empty=(), seed: int = 0) -> int:
    cap = cv2.VideoCapture(str(src))
    if not cap.isOpened():
        raise ValueError(f"{src}: cannot be opened as a video")
    fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
    w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    Path(dst).parent.mkdir(parents=True, exist_ok=True)
    out = cv2.VideoWriter(str(dst), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    if not out.isOpened():
        cap.release()
        raise ValueError(f"{dst}: cannot be written as an mp4v video")
    rng = np.random.default_rng(seed)
    black, noise, empty = set(black), set(noise), set(empty)
    n = 0
    try:
        while stop_after is None or n < stop_after:
            ok, img = cap.read()
            if not ok or img is None:
                break
            if n in black:
                img = np.zeros_like(img)
            elif n in noise:
                blocks = rng.integers(0, 256, size=(-(-h // 16), -(-w // 16), 3), dtype=np.uint8)
                img = np.ascontiguousarray(np.repeat(np.repeat(blocks, 16, axis=0), 16, axis=1)[:h, :w])
            elif n in empty:
                img = np.full_like(img, img.reshape(-1, 3).mean(axis=0).astype(np.uint8))
            out.write(img)
            n += 1
    finally:
        cap.release()
        out.release()
    return n
