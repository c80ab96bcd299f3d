"""Multi-person footage for tests and benchmarks, built from the Pose2Sim demo (../shared/data), computed once per process.

- `demo_people(shared_data, camera, frames)`: motion.capture.people.PeopleDetector over the first
  `frames` frames of a demo camera: a list of ViewPeople, one per frame. cam01 and cam02 see the
  demo's own bystander (a woman standing at the back of the room) besides the actor.
- `composited_people(shared_data, camera, beside, frames)`: the same on the camera's frames with
  another camera's (`beside`) pasted to their right (media.composite.side_by_side): a second, larger
  person whom no other camera sees where this one does.
- `composited_pair(shared_data, left, right)`: the CameraGroup of two demo
  cameras whose images are widened to hold such a canvas (media.composite.widened_camera).
"""
from __future__ import annotations

import functools
from pathlib import Path

import pytest

from tests.demo_data import demo_cameras, demo_video


def _detect(images):
    people = pytest.importorskip("motion.capture.people", reason="motion.capture.people (mediapipe) is not importable")
    out = []
    with people.PeopleDetector() as det:
        for img in images:
            out.append(people.ViewPeople.of(det.detect(img), img.shape[1], img.shape[0]))
    return out


@functools.cache
def demo_people(shared_data: Path, camera: str, frames: int = 30) -> list:
    from media.composite import read_frames

    return _detect(read_frames(demo_video(shared_data, camera), frames))


@functools.cache
def composited_frames(shared_data: Path, camera: str, beside: str, frames: int = 30) -> list:
    from media.composite import read_frames, side_by_side

    a = read_frames(demo_video(shared_data, camera), frames)
    b = read_frames(demo_video(shared_data, beside), frames)
    return [side_by_side(x, y) for x, y in zip(a, b)]


@functools.cache
def composited_people(shared_data: Path, camera: str, beside: str, frames: int = 30) -> list:
    return _detect(composited_frames(shared_data, camera, beside, frames))


@functools.cache
def composited_pair(shared_data: Path, left: str, right: str, width: int):
    from media.composite import widened_camera

    group = demo_cameras(shared_data).subset([left, right])
    wide = group.with_cameras([widened_camera(c, width) for c in group.cameras])
    return wide
