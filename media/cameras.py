"""Live cameras: devices (an index such as 0, or a path or URL OpenCV opens: /dev/video2, a network
stream, a video file standing in for a camera) opened together, grabbed in step, and reopened when
one is lost.

This module owns the device side of a live capture: the one-frame driver buffer (the newest frame,
never a queue of old ones), a grab on every camera before any is decoded (their exposures as close
as they can be), the grab time on the monotonic clock, and the cycle of a camera that cannot be
opened or stops delivering (`live_frames`: said as events, retried every few seconds, until the
caller stops). What is logged, counted and reported about it is the node's (stereo_capture); what
is decided about the frames (re-pairing, the frame shift) motion.capture.streams'. Like
media.recordings it imports nothing of the project.
"""
from __future__ import annotations

import time
from typing import Callable, Iterator, NamedTuple

import cv2
import numpy as np


def device_of(name) -> int | str:
    """What cv2.VideoCapture opens for a device parameter: an index ("0", " 2 ") as an int, else the
    path or URL as given (stripped)."""
    s = str(name).strip()
    return int(s) if s.lstrip("-").isdigit() else s


def pair_devices(left: str, right: str) -> tuple[list[str], str]:
    """A live pair's devices and the name the log and reports give it: two devices (`left`, empty:
    "0"; `right`), "left+right", or one side-by-side device (`right` empty), "left (side-by-side)"."""
    left = left or "0"
    return ([left, right], f"{left}+{right}") if right else ([left], f"{left} (side-by-side)")


class LiveCameras:
    """Cameras opened together (`open`), grabbed in step (`grab`), released together (`release`)."""

    def __init__(self, captures: list):
        self.captures = captures

    @classmethod
    def open(cls, devices, fps: float) -> LiveCameras | None:
        """Every device of `devices` opened with a one-frame buffer at `fps` asked for (a driver may
        refuse both); None, with those opened released, when one cannot be opened."""
        caps = []
        for name in devices:
            cap = cv2.VideoCapture(device_of(name))
            if not cap.isOpened():
                for c in caps + [cap]:
                    c.release()
                return None
            # The newest frame, not a queue of old ones; ask for the rate.
            cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
            cap.set(cv2.CAP_PROP_FPS, fps)
            caps.append(cap)
        return cls(caps)

    def __len__(self) -> int:
        return len(self.captures)

    def grab(self) -> tuple[float, list[np.ndarray]] | tuple[None, list[int]]:
        """(grab time on time.monotonic(), each camera's image, contiguous), or (None, the indices of
        the cameras that delivered nothing)."""
        # Grab on every camera first, then decode: the exposures stay as close as possible.
        grabbed = [c.grab() for c in self.captures]
        stamp = time.monotonic()
        got = [c.retrieve() if g else (False, None) for c, g in zip(self.captures, grabbed)]
        bad = [k for k, (ok, img) in enumerate(got) if not ok or img is None]
        return (None, bad) if bad else (stamp, [np.ascontiguousarray(img) for _, img in got])

    def release(self) -> None:
        for c in self.captures:
            c.release()
        self.captures = []


def wait(seconds: float, stopping: Callable[[], bool]) -> None:
    """Sleep `seconds`, in steps of 50 ms at most, or until `stopping()`."""
    end = time.monotonic() + seconds
    while not stopping() and time.monotonic() < end:
        time.sleep(min(0.05, max(end - time.monotonic(), 0.0)))


class CameraEvent(NamedTuple):
    """What happened to the live cameras (live_frames):

    - "unavailable": they could not be opened; `attempts` failed openings in a row, this one counted;
    - "open": they are open, after `attempts` failed openings;
    - "lost": the cameras of index `lost` delivered nothing (all are released, then reopened);
    - "frames": one grab, `images` one per device, `stamp` its grab time less the start (s)."""
    kind: str
    attempts: int = 0
    stamp: float = 0.0
    images: list = []
    lost: tuple = ()


def live_frames(devices, fps: float, retry_s: float, stopping: Callable[[], bool],
                start: float | None = None) -> Iterator[CameraEvent]:
    """The live cameras `devices` (LiveCameras.open at `fps`) grabbed until `stopping()` or the caller
    stops iterating (close the generator: the cameras are released): CameraEvents. A failed opening is
    retried after `retry_s`; cameras that stop delivering are released and reopened after
    min(retry_s, 0.2) s. `start`: the time.monotonic() the stamps count from (default: now)."""
    start = time.monotonic() if start is None else start
    cams, attempts = None, 0
    try:
        while not stopping():
            if cams is None:
                cams = LiveCameras.open(devices, fps)
                if cams is None:
                    attempts += 1
                    yield CameraEvent("unavailable", attempts)
                    wait(retry_s, stopping)
                    continue
                yield CameraEvent("open", attempts)
                attempts = 0
            stamp, got = cams.grab()
            if stamp is None:
                cams.release()
                cams = None
                yield CameraEvent("lost", lost=tuple(got))
                wait(min(retry_s, 0.2), stopping)
                continue
            yield CameraEvent("frames", stamp=stamp - start, images=got)
    finally:
        if cams is not None:
            cams.release()
