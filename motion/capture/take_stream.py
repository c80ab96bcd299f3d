"""The triangulate node's pose path as one object: the cameras' keypoint rows in, the take's frames out.

`PoseTakeStream` owns what the node used to hold between messages: the cameras' rows joined by
frame index (motion.capture.take.FrameJoin), the actor followed (ActorQueue), the frames held for a
recorded take decided whole (left_right_window 0: triangulate_take) or the live triangulation
(live_pose_triangulation), and the take's tally (TakeTally). Its `flush` and `end` are generators
of `TakeEvent`s, in the order the node is to act on them, so that the node only decodes, calls and
publishes:

- "frame": one frame to publish (`idx`, `got` its views, `frame` a motion.capture.take.PoseFrame,
  `stamp` its time);
- "log": a line for the log at `level`;
- "fault": a fault of the take (the node's Node.fault);
- "failed": the take cannot be (or was not) triangulated: one error line, exit status 1;
- "stop": the `person` parameter names no one: the node stops (exit 2), nothing more goes out.

The rows are FrameJoin's (motion.capture.take's docstring: "stamp", "px", "conf", "reason", "kpx",
"kconf", "names", "people").
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .people import PersonChoiceError
from .take import (ActorQueue, FrameJoin, PoseFrame, TakeTally, bone_lengths_text, followed_frames,
                   frame_by_frame_text, live_pose_triangulation, off_epipolar_share, off_epipolar_text, pose_frame,
                   triangulate_take)

# The first frames without a partner the log names one by one; after them, every hundredth.
NO_PARTNER_SAID = 5


class TakeEvent(NamedTuple):
    kind: str                       # "frame", "log", "fault", "failed", "stop"
    text: str = ""
    level: str = "info"             # "log": the log's level
    idx: int = -1                   # "frame": its index, views, PoseFrame and stamp
    got: dict | None = None
    frame: PoseFrame | None = None
    stamp: float = float("nan")


def _log(text: str, level: str = "info") -> TakeEvent:
    return TakeEvent("log", text, level)


class PoseTakeStream:
    """The pose take of `cameras` under the triangulate node's parameters `params` (its resolved
    Param table): `start(group)` once the calibration is read, `join.add` each camera's rows, then
    `flush()` after each message and `end()` at the end, acting on their events in order."""

    def __init__(self, cameras, params: dict):
        self.cameras = tuple(cameras)
        self.p = params
        self.join = FrameJoin(self.cameras, params["max_pending"])
        self.tally = TakeTally(self.cameras, whole_views=params["left_right_window"] == 0)
        self.group = None
        self.live = None                # live_pose_triangulation (at start)
        self.take = None                # left_right_window 0: every frame, held to the end
        self.actors = None              # several people: ActorQueue (at start)
        self.actor_listed = False       # the people found at the start logged
        self.stopped = False            # the person parameter matched no one
        self.sources: dict[str, str] = {}   # each camera's video (CameraKeypoints.source)

    def start(self, group) -> None:
        """The calibration read (`group`: the inputs' cameras, a motion.capture.multiview.CameraGroup)."""
        self.group = group
        self.actors = ActorQueue(group, self.p["person"], self.p["max_epipolar_px"], self.p["max_reprojection_px"],
                                 self.cameras)
        if self.p["left_right"] and self.p["left_right_window"] == 0:
            # A recorded take: decided once over all of it, the frames after a hard stretch as well
            # as before it (the feet seen from the back, bench/RESULTS.md "Markerless video").
            self.take = []
        else:
            # Live: frame by frame; no take to measure the bone lengths over, each bone's from its first frames.
            self.live = live_pose_triangulation(group, self.p)

    def flush(self, everything: bool = False):
        """Every pending frame that is complete or can no longer be, in frame order (held, for a
        whole take); a person choice that matches no one: "stop", and nothing more."""
        if self.stopped:
            return
        try:
            for idx, got in followed_frames(self.join, self.actors, everything):
                yield from self._followed(idx, got)
        except PersonChoiceError as e:
            yield self._stop(e)

    def end(self):
        """The take's end: the frames left pending and those held for the actor, the whole take
        (or, when it cannot be decided, frame by frame), the summary and the take's faults."""
        yield from self.flush(everything=True)
        released = []
        if not self.stopped:
            try:
                released = self.actors.release()
            except PersonChoiceError as e:
                yield self._stop(e)
        for idx, got in released:
            yield from self._followed(idx, got)
        if self.take is not None and not self.stopped:
            yield from self._take_or_frames()
        for level, line in self.tally.summary(self.actors.follower, self.p["left_right"],
                                              self.p["max_reprojection_px"]):
            yield _log(line, level)
        names = [f"{self.sources.get(side) or 'unknown source'} ({side} camera)" for side in self.cameras]
        for text in self.tally.faults(names):
            yield TakeEvent("fault", text)
        nothing = self.tally.nothing_triangulated(names)
        if nothing is not None:
            yield TakeEvent("failed", nothing)

    def stats(self) -> dict:
        """The take's figures for the node's status (TakeTally.stats, with the actor followed)."""
        return self.tally.stats(None if self.actors is None else self.actors.follower)

    def _stop(self, e: PersonChoiceError) -> TakeEvent:
        self.stopped = True
        return TakeEvent("stop", f"parameter {e}")

    def _followed(self, idx: int, got: dict):
        if self.stopped:
            return
        if self.actors.listed is not None and not self.actor_listed:
            self.actor_listed = True
            yield _log(f"{self.actors.listed}; following "
                       f"{self.p['person'] or '0 (the most central and largest over the first frames)'}")
        if self.take is not None:
            self.take.append((idx, got))
            self.join.last_published = idx
            return
        yield from self._frame(idx, got)

    def _whole_take(self):
        """left_right_window 0: the left/right decision over the whole take, then every frame in
        order. A take that does not fit the calibration: "failed", no frame."""
        take, self.take = self.take, None
        t = triangulate_take(self.group, take, self.cameras, self.p["max_reprojection_px"],
                             self.p["max_epipolar_px"], self.p["hold_bone_lengths"], self.p["rescue_by_track"],
                             self.p["left_right_trunk_apart"], hold_score_floor=self.p.get("hold_score_floor", 0.0),
                             head_bone_sigma=self.p.get("head_bone_sigma_m") or None,
                             hold_floor_bone_tolerance=self.p.get("hold_floor_bone_tolerance", 0.0),
                             other_hand=self.p.get("refuse_other_hand", False))
        for line in t.notes():
            yield _log(line)
        misfit = off_epipolar_share(t.results)
        if misfit is not None:
            yield TakeEvent("failed", off_epipolar_text(self.sources.get("left", "?"), self.sources.get("right", "?"),
                                                        self.p["calibration"], self.p["cameras"], *misfit,
                                                        self.p["max_epipolar_px"]))
            return
        for (idx, got), r, body in zip(take, t.results, t.body):
            yield from self._frame(idx, got, r, body)

    def _take_or_frames(self):
        """The whole take; when it cannot be decided, frame by frame (the live form) instead, said
        as a fault of the take (motion.capture.take.frame_by_frame_text)."""
        take = list(self.take)
        try:
            yield from self._whole_take()
        except (ValueError, np.linalg.LinAlgError) as e:
            if self.tally.frames:           # frames already out: not a whole-take step that failed
                raise
            yield TakeEvent("fault", frame_by_frame_text(e, len(take)))
            self.live = live_pose_triangulation(self.group, self.p)
            for idx, got in take:
                yield from self._frame(idx, got)

    def _frame(self, idx: int, got: dict, result=None, body=None):
        """One frame (motion.capture.take.pose_frame: from the whole take's `result` and `body`, else
        live), with what the log says of it: the bone lengths once learnt, a frame without a partner."""
        stamp = got[next(c for c in self.cameras if c in got)]["stamp"]
        bones = self.live.bones if result is None and self.live is not None else None
        known = 0 if bones is None else np.isfinite(bones.lengths).sum()
        f = pose_frame(self.group, got, self.cameras, self.p["max_reprojection_px"], result, body, self.live)
        if bones is not None and np.isfinite(bones.lengths).sum() > known:
            yield _log(f"frame {idx}: bone lengths from their first {self.p['bone_warmup']} frames: "
                       f"{bone_lengths_text(bones.lengths)}")
        if f.swapped is None:
            side = next(iter(got))
            n = self.tally.no_partner[side] + 1
            if n <= NO_PARTNER_SAID or n % 100 == 0:
                yield _log(f"frame {idx}: keypoints of the {side} camera only (no partner frame from the other, "
                           f"{n} so far); published as missing", "warning")
        self.tally.add(idx, got, f)
        self.join.last_published = idx
        yield TakeEvent("frame", idx=idx, got=got, frame=f, stamp=stamp)
