"""The whole-body point names an input file may carry beyond the five end-effectors, as the readers
(positions CSV, BVH, TRC) give them: ../shared/design/CONVENTIONS.md "The whole body".

A reader returns its points as ``names`` (K) and ``positions`` (N, K, 3): the five end-effectors
first, then the whole-body points the file carries, always in the conventions' order
(``order_keypoints``), never a point the file does not have.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motion.body.full import BODY_POINTS, SOLE_POINTS
from motion.body.model import EFFECTORS

LIMB_POINTS = BODY_POINTS[:8]        # shoulders, elbows, hips, knees
HEAD_POINTS = BODY_POINTS[8:]        # what fixes the head's orientation: nose, ears
# Every whole-body point a file may carry, in the conventions' order: the solver's, then the heels and toes.
WHOLE_BODY_POINTS = BODY_POINTS + SOLE_POINTS
ALL_KEYPOINTS = EFFECTORS + WHOLE_BODY_POINTS


def order_keypoints(names) -> tuple[str, ...]:
    """The five end-effectors, then those of ``names`` that are whole-body points, in ALL_KEYPOINTS order."""
    have = set(names)
    return EFFECTORS + tuple(p for p in WHOLE_BODY_POINTS if p in have)


def keypoint_columns(names) -> tuple[str, ...]:
    """The CSV columns of the points: ``HeadX, HeadY, HeadZ, ..., LeftShoulderX, ...``."""
    return tuple(f"{n}{a}" for n in names for a in "XYZ")


@dataclass(frozen=True)
class KeypointTracks:
    """A file's points over time, in the conventions' world frame (metres, +Y up)."""

    source: str
    times: np.ndarray          # (N,) seconds
    names: tuple               # (K,) the five end-effectors, then the whole-body points carried
    positions: np.ndarray      # (N, K, 3) NaN where missing
    valid: np.ndarray          # (N, K) bool
    nonfinite: int = 0         # cells that held inf (now missing)
    notes: tuple = ()          # what the reader decided or did not find, one line each (for the log)

    @property
    def has_body_points(self) -> bool:
        return len(self.names) > len(EFFECTORS)


def keypoint_tracks(source: str, times, names, positions, nonfinite: int = 0, notes=()) -> KeypointTracks:
    """KeypointTracks from (N, K, 3) positions (any non-finite coordinate makes the point missing),
    its points put in KEYPOINTS order."""
    positions = np.asarray(positions, dtype=np.float64)
    names = tuple(names)
    order = order_keypoints(names)
    if len(order) != len(names) or set(order) != set(names):
        raise ValueError(f"{source}: points {names} are not the five end-effectors plus whole-body points")
    positions = positions[:, [names.index(n) for n in order]]
    valid = np.isfinite(positions).all(axis=2)
    positions = np.where(valid[..., None], positions, np.nan)
    return KeypointTracks(source, np.asarray(times, dtype=np.float64), order, positions, valid, int(nonfinite),
                          tuple(notes))
