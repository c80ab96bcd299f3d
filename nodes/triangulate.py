"""triangulate: the cameras' detections triangulated into world-frame end-effectors and body points.

Markers (`detector` color or aruco: motion.capture.markers, one StereoFrame input `frames`): the
pair's calibration undistorts, triangulates (motion.capture.stereo.triangulate_pair), checks the
reprojection error and the epipolar line; an effector not seen in both views, off its epipolar line
by more than `max_epipolar_px` or reprojecting worse than `max_reprojection_px` is invalid (NaN, flag
MISSING), never zero; each reason is counted per effector, logged at the end and in the status.

`pose` (markerless): one CameraKeypoints input per camera (one pose_detector node each): `left` and
`right`, or the cameras of graphs/video.yaml's `each:` (cam1 .. camN, the calibration's cameras by
those names or `cameras`). The take's logic is motion.capture.take's (its docstring says how): the
streams joined by frame index (at most `max_pending` frames wait; a frame one camera alone gave is
published all missing, "no partner frame"); several people (detectors with `people` > 1)
matched across the first two views and one actor followed (found in the other views where it stands) (`person`: an index into the people
logged, or "x,y" in the left image; one matching no one stops the node, exit 2); left/right label
swaps undone (`left_right`) over a trailing window of `left_right_window` frames
(motion.capture.pose.LivePoseTriangulation, live) or, with 0, over the whole take at its end
(motion.capture.take.triangulate_take, recorded video), then the effectors triangulated over every
view that saw them (three or more: a view that disagrees set aside per effector and frame, counted
per camera), the head, hands, shoulders, elbows and knees holding the bone lengths (`hold_bone_lengths`:
the take's, live each bone's median over its first `bone_warmup` frames) and the whole-body points
(shoulders, elbows, hips, knees, nose, ears, heels, toes) triangulated from the same views. Outputs: `effectors`,
`keypoints` (the five and the body points), `detections` (PoseDetections: the first two views'
labels after the fix and, per effector, why it is not triangulated: PAIR_STATUS), `views`
(ViewDetections: every view's, with each view's reprojection error and set-asides).

The calibration is read at the first message (a synthetic capture writes it in its setup). One that
is missing, unreadable or incomplete, or whose image size is not a camera's first frame's, stops the
node with one error naming the file and camera (exit 2: not respawned); a later frame of another
size is an error naming it, counted and skipped. A recorded take most of whose effectors are off
the epipolar line was filmed by other cameras than the calibrated ones: nothing is published, one
error, exit 1. At the end (pose) the take's faults are named (Node.fault, motion.capture.take_faults):
runs of frames a camera gave no frame or no person for while another saw the person, frames no
camera saw a person in; a take in which no frame could be triangulated is one error line with the
commonest reasons, exit status 1.
"""
from __future__ import annotations

import numpy as np

from bus.node import Node, main
from bus.params import Param
from motion.body.model import EFFECTORS
from motion.capture.stereo import INVALID_REASONS, triangulate_pair
from motion.capture.take import live_pose_triangulation  # noqa: F401 (re-exported: bench)
from msgs import EffectorFrame, Flag, StereoDetections, StereoFrame
from msgs.types import CameraKeypoints, KeypointFrame, PoseDetections, ViewDetections

from .common import effector_frame, keypoint_frame


def _detector_param(spec) -> str:
    """The `detector` parameter of a node spec (a graph's node or a process spec dict)."""
    params = getattr(spec, "params", None) if spec is not None and not isinstance(spec, dict) else \
        (spec or {}).get("params", {})
    value = (params or {}).get("detector", "color")
    return value if isinstance(value, str) else "color"


def _view_inputs(spec) -> list[str]:
    """The camera inputs of a pose triangulate node: left and right, or the cameras its graph connects
    (three or more, or two named after the calibration's cameras: the graph's `each: {camera: capture}`)."""
    inputs = getattr(spec, "inputs", None) if spec is not None and not isinstance(spec, dict) else \
        (spec or {}).get("inputs", {})
    names = list(inputs or {})
    return names if len(names) >= 2 and set(names) != {"left", "right"} else ["left", "right"]


def _view_people(msg: CameraKeypoints, k: int):
    """Frame k's people of a CameraKeypoints (motion.capture.people.ViewPeople), None when it carries none."""
    if not msg.people:
        return None
    from motion.capture.people import ViewPeople

    return ViewPeople(msg.people_box[k], msg.people_keypoints_px[k], msg.people_keypoints_conf[k],
                      msg.people_keypoints_reason[k], msg.image_width, msg.image_height)


class Triangulate(Node):
    """Detects the five markers in a stereo pair (or joins two cameras' body keypoints) and triangulates them."""

    type_name = "triangulate"
    fatal: str | None = None     # set when the calibration cannot be used: the node stops
    inputs = {"frames": StereoFrame}
    outputs = {"effectors": EffectorFrame, "detections": StereoDetections}
    params = {
        "calibration": Param(str, "out/calib.yaml", "stereo calibration YAML (conventions' format)"),
        "cameras": Param(list, [], "the calibration's camera names of the inputs, in their order: two as left and "
                                   "right (empty: cameras 1 and 2); pose with three or more inputs (empty: the "
                                   "inputs' own names, e.g. cam1 .. cam4)"),
        "detector": Param(str, "color", "marker detector; pose: body keypoints from two pose_detector nodes",
                          ("color", "aruco", "pose")),
        "max_pending": Param(int, 60, "pose: frames waiting for the other camera's keypoints at most"),
        "left_right": Param(bool, True, "pose: undo single views' left/right label swaps before triangulating"),
        "left_right_window": Param(int, 30, "pose: frames the left/right decision is made over (a trailing window, "
                                            "motion.capture.multiview.LeftRightWindow; 1: the previous frame only; 0: the "
                                            "whole take, decided at its end: recorded video)"),
        "hold_bone_lengths": Param(bool, True, "pose: the head, hands, shoulders, elbows and knees triangulated holding the "
                                               "head-to-shoulder, upper-arm, forearm, thigh and shin lengths, which decide "
                                               "their depth where the two cameras see it poorly; over the "
                                               "whole take its lengths (left_right_window 0, motion.capture.pose."
                                               "take_holding_bone_lengths), live each bone's median over its "
                                               "first bone_warmup frames (motion.capture.pose.BoneLengthHold)"),
        "bone_warmup": Param(int, 30, "pose, live: frames each bone's length is measured over before it is held"),
        "person": Param(str, "", "pose, several people: the actor, an index into the people listed at the start "
                                 "(0: the most central and largest) or 'x,y', a left-image position px"),
        "hues": Param(dict, {}, "color: OpenCV hue per effector name, overriding the conventions' colours"),
        "min_fill": Param(float, None, "color: blobs less disc-like than this (a partly hidden marker, whose "
                                       "centre is biased) are not used; unset: the colour detector's own "
                                       "bar (bench/RESULTS.md measures the trade-off)"),
        "max_reprojection_px": Param(float, 3.0, "larger reprojection errors make the effector invalid"),
        "max_epipolar_px": Param(float, 4.0, "farther from the epipolar line makes the effector invalid"),
    }

    @classmethod
    def input_types(cls, spec=None) -> dict:
        if _detector_param(spec) == "pose":
            return {name: (CameraKeypoints, True) for name in _view_inputs(spec)}
        return super().input_types(spec)

    @classmethod
    def output_types(cls, spec=None) -> dict:
        if _detector_param(spec) == "pose":
            return {"effectors": EffectorFrame, "keypoints": KeypointFrame, "detections": PoseDetections,
                    "views": ViewDetections}
        return super().output_types(spec)

    def setup(self) -> None:
        from motion.capture.markers import ArucoMarkerDetector, ColorMarkerDetector, HsvRange
        from motion.capture.take import check_params

        views = _view_inputs(self.spec) if self.p["detector"] == "pose" else ["left", "right"]
        check_params(self.p, views)
        self.pose = self.p["detector"] == "pose"
        if self.pose:
            from motion.capture.people import parse_person
            from motion.capture.take import FrameJoin, TakeTally

            parse_person(self.p["person"])      # its form checked now; whom it names, at the first frames

            self.cameras = tuple(views)
            self.join = FrameJoin(self.cameras, self.p["max_pending"])
            self.tally = TakeTally(self.cameras, whole_views=self.p["left_right_window"] == 0)
            self.live = None                            # live_pose_triangulation (at load)
            self.take = None                            # left_right_window 0: every frame, held to the end
            self.actors = None                          # several people: motion.capture.take.ActorQueue (at load)
            self.actor_listed = False                   # the people found at the start logged
            self.sources: dict[str, str] = {}           # each camera's video (CameraKeypoints.source)
            self.detectors = None
        elif self.p["detector"] == "aruco":
            self.detectors = [ArucoMarkerDetector(), ArucoMarkerDetector()]
        else:
            ranges = {}
            for name, h in self.p["hues"].items():
                if isinstance(h, bool) or not isinstance(h, (int, float)) or not float(h).is_integer():
                    raise ValueError(f"parameter hues: {name}: expected an OpenCV hue 0..179, got {h!r}")
                ranges[name] = HsvRange(int(h))
            kw = {}
            if self.p["min_fill"] is not None:
                if not 0.0 <= self.p["min_fill"] <= 1.0:
                    raise ValueError(f"parameter min_fill must be in 0..1, got {self.p['min_fill']}")
                kw["min_fill"] = self.p["min_fill"]
            self.detectors = [ColorMarkerDetector(ranges, **kw) for _ in range(2)]
        self.calib = None
        self.fatal = None
        self.pairs = 0
        self.valid_count = np.zeros(5, np.int64)
        self.invalid_count = np.zeros((len(INVALID_REASONS), 5), np.int64)

    def _load_calibration(self) -> bool:
        from motion.capture.multiview import CalibrationError, load_camera_group

        try:
            group = load_camera_group(self.p["calibration"])
            if not self.pose or self.cameras == ("left", "right"):
                self.calib = group.stereo(*(self.p["cameras"] or (0, 1)))      # the pair: left, right
            else:                                                               # the cameras of the inputs
                self.calib = group.subset(self.p["cameras"] or self.cameras)
        except ValueError as e:   # CalibrationError: names the file and what is wrong
            self.fatal = str(e)
            self.log.error("cannot triangulate: %s", e)
            self.report("failed", reason=self.fatal)
            self.stopping = True
            return False
        if self.p["detector"] == "pose":
            from motion.capture.take import ActorQueue

            self.actors = ActorQueue(self.calib, self.p["person"], self.p["max_epipolar_px"],
                                     self.p["max_reprojection_px"], self.cameras)
            if self.p["left_right"] and self.p["left_right_window"] == 0:
                # A recorded take: decided once over all of it, the frames after a hard stretch as well
                # as before it (the feet seen from the back, bench/RESULTS.md "Markerless video").
                self.take = []
            else:
                # Live: frame by frame; no take to measure the bone lengths over, each bone's from its first frames.
                self.live = live_pose_triangulation(self.calib, self.p)
        self.log.info("calibration %s (%s): %dx%d px, baseline %.3f m, rms %s", self.p["calibration"],
                      ", ".join(self.calib.names), *self.calib.cameras[0].size, self.calib.baseline(),
                      f"{self.calib.rms:.3f} px" if self.calib.rms > 0 else "unknown (not measured: an imported calibration)")
        return True

    def _size_does_not_fit(self, side: str, source: str, got, calibrated) -> None:
        """The first frame of a camera does not have the calibrated size: no frame can be
        triangulated, so the node stops at once (exit 2: the supervisor stops the graph), said once."""
        many = getattr(self, "pose", False) and self.cameras != ("left", "right")
        names = self.p["cameras"] or (list(self.cameras) if many else ["camera 1", "camera 2"])
        name = names[self.cameras.index(side) if many else 0 if side == "left" else 1]
        self.fatal = (f"{source} ({side} camera, calibrated as {name}): the image is {got[0]}x{got[1]} px but "
                      f"{self.p['calibration']} was calibrated for {name} at {calibrated[0]}x{calibrated[1]} px; "
                      "no frame can be triangulated (import the calibration with --image-size or --video "
                      "NAME=FILE, python -m tools.calibrate import)")
        self.log.error("%s", self.fatal)
        self.report("failed", reason=self.fatal)
        self.stopping = True

    def on_message(self, input_name: str, msg) -> None:
        if self.fatal is not None or (self.calib is None and not self._load_calibration()):
            return
        if self.pose:
            self._on_keypoints(input_name, msg)
            return
        for side, img in (("left", msg.left), ("right", msg.right)):
            h, w = img.shape[:2]
            size = self.calib.cameras[0].size
            if (w, h) != size and not self.pairs:
                self._size_does_not_fit(side, f"{msg.source}, pair {msg.frame_index}", (w, h), size)
                return
            if (w, h) != size:
                raise ValueError(f"pair {msg.frame_index} ({msg.source}, topic {self._subs[input_name].topic} seq "
                                 f"{msg.seq}): the {side} image is {w}x{h} px but {self.p['calibration']} was "
                                 f"calibrated at {size[0]}x{size[1]} px; pair skipped")
        r = triangulate_pair(self.calib, self.detectors, np.asarray(msg.left), np.asarray(msg.right),
                             self.p["max_reprojection_px"], self.p["max_epipolar_px"])
        self.pairs += 1
        self.valid_count += r.valid
        for k in range(len(INVALID_REASONS)):
            self.invalid_count[k] += r.reason == k
        stamps = np.array([msg.stamp])
        flags = np.where(r.valid, Flag.OK, Flag.MISSING).astype(np.uint8)
        self.publish("effectors", effector_frame(stamps, r.positions[None], r.valid[None], r.confidence[None],
                                                 flags[None], source=msg.source))
        self.publish("detections", StereoDetections(stamp=msg.stamp, stamps=stamps, left_px=r.left_px[None],
                                                    right_px=r.right_px[None], found_left=r.found_left[None],
                                                    found_right=r.found_right[None],
                                                    reprojection_error=r.reprojection_error[None]))

    # ---- pose: the cameras' keypoint streams joined by frame index (motion.capture.take) ---------
    def _on_keypoints(self, side: str, msg: CameraKeypoints) -> None:
        w, h = msg.image_width, msg.image_height
        size = self.calib.cameras[self.cameras.index(side)].size
        self.sources[side] = msg.source or self.sources.get(side, "")
        if (w, h) != size and self.join.latest[side] < 0:
            first = int(msg.frame_index[0]) if len(msg.frame_index) else 0
            self._size_does_not_fit(side, f"{msg.source or 'unknown source'}, frame {first}", (w, h), size)
            return
        if (w, h) != size:
            raise ValueError(f"{side} camera, frame {int(msg.frame_index[0]) if len(msg.frame_index) else '?'} "
                             f"({msg.source or 'unknown source'}): the image is {w}x{h} px but {self.p['calibration']} "
                             f"was calibrated at {size[0]}x{size[1]} px; skipped")
        for k in range(len(msg.stamps)):
            idx = int(msg.frame_index[k])
            row = {"stamp": float(msg.stamps[k]), "px": msg.effectors_px[k], "conf": msg.effectors_conf[k],
                   "reason": msg.effectors_reason[k], "kpx": msg.keypoints_px[k], "kconf": msg.keypoints_conf[k],
                   "names": list(msg.keypoint_names), "people": _view_people(msg, k)}
            if not self.join.add(side, idx, row):
                self.log.warning("%s camera: frame %d came after frame %d was published; dropped", side, idx,
                                 self.join.last_published)
                self.errors += 1
        self._flush()

    def on_input_end(self, input_name: str) -> None:
        if getattr(self, "pose", False):
            self.join.end(input_name)
            if self.calib is not None:
                self._flush()

    def _flush(self, everything: bool = False) -> None:
        """Publish, in frame order, every pending frame that is complete or can no longer be."""
        from motion.capture.people import PersonChoiceError
        from motion.capture.take import followed_frames

        if self.fatal is not None:      # nothing more goes out (the frames left pending stay so)
            return
        try:
            for idx, got in followed_frames(self.join, self.actors, everything):
                self._publish_followed(idx, got)
        except PersonChoiceError as e:
            self._person_matches_no_one(e)

    def _person_matches_no_one(self, e) -> None:
        self.fatal = f"parameter {e}"
        self.log.error("cannot follow the actor: %s", self.fatal)
        self.report("failed", reason=self.fatal)
        self.stopping = True

    def _publish_followed(self, idx: int, got: dict) -> None:
        if self.fatal is not None:
            return
        if self.actors.listed is not None and not self.actor_listed:
            self.actor_listed = True
            self.log.info("%s; following %s", self.actors.listed,
                          self.p["person"] or "0 (the most central and largest over the first frames)")
        if self.take is not None:
            self.take.append((idx, got))
            self.join.last_published = idx
            return
        self._emit_pose(idx, got)

    def _publish_take(self) -> None:
        """left_right_window 0: the left/right decision over the whole take (motion.capture.take), then
        every frame out in order. A take that does not fit the calibration: nothing published, one
        error line, exit 1."""
        from motion.capture.take import off_epipolar_share, off_epipolar_text, triangulate_take

        take, self.take = self.take, None
        t = triangulate_take(self.calib, take, self.cameras, self.p["max_reprojection_px"],
                             self.p["max_epipolar_px"], self.p["hold_bone_lengths"])
        for line in t.notes():
            self.log.info("%s", line)
        misfit = off_epipolar_share(t.results)
        if misfit is not None:
            self.nothing = off_epipolar_text(self.sources.get("left", "?"), self.sources.get("right", "?"),
                                             self.p["calibration"], self.p["cameras"], *misfit,
                                             self.p["max_epipolar_px"])
            self.log.error("%s", self.nothing)
            self.report("failed", reason=self.nothing, phase="flush")
            return
        for (idx, got), r, body in zip(take, t.results, t.body):
            self._emit_pose(idx, got, r, body)

    def _publish_take_or_frames(self) -> None:
        """The whole take (_publish_take); when it cannot be done, frame by frame (the live form)
        instead, said as a fault of the take (motion.capture.take.frame_by_frame_text)."""
        from motion.capture.take import frame_by_frame_text

        take = list(self.take)
        try:
            self._publish_take()
        except (ValueError, np.linalg.LinAlgError) as e:
            if self.tally.frames:           # frames already out: not a whole-take step that failed
                raise
            self.fault(frame_by_frame_text(e, len(take)))
            self.live = live_pose_triangulation(self.calib, self.p)
            for idx, got in take:
                self._emit_pose(idx, got)

    def _emit_pose(self, idx: int, got: dict, result=None, body=None) -> None:
        """Publish one frame: its effectors, its keypoints (the effectors, then the whole-body points)
        and its detections (motion.capture.take.pose_frame: from the whole take's `result` and `body`,
        else live)."""
        from motion.capture.pose import BODY_POINT_KEYPOINTS, KEYPOINT_NAMES
        from motion.capture.take import bone_lengths_text, pose_frame

        stamp = got[next(c for c in self.cameras if c in got)]["stamp"]
        bones = self.live.bones if result is None and self.live is not None else None
        known = 0 if bones is None else np.isfinite(bones.lengths).sum()
        f = pose_frame(self.calib, got, self.cameras, self.p["max_reprojection_px"], result, body, self.live)
        if bones is not None and np.isfinite(bones.lengths).sum() > known:
            self.log.info("frame %d: bone lengths from their first %d frames: %s", idx, self.p["bone_warmup"],
                          bone_lengths_text(bones.lengths))
        if f.swapped is None:
            side = next(iter(got))
            n = self.tally.no_partner[side] + 1
            if n <= 5 or n % 100 == 0:
                self.log.warning("frame %d: keypoints of the %s camera only (no partner frame from the other, "
                                 "%d so far); published as missing", idx, side, n)
        self.tally.add(idx, got, f)
        self.pairs += 1
        self.join.last_published = idx
        stamps = np.array([stamp])
        flags = np.where(f.valid, Flag.OK, Flag.MISSING).astype(np.uint8)
        self.publish("effectors", effector_frame(stamps, f.positions[None], f.valid[None], f.confidence[None],
                                                 flags[None], source="pose"))
        points, kvalid, kconf = f.points()
        self.publish("keypoints", keypoint_frame(EFFECTORS + tuple(BODY_POINT_KEYPOINTS), stamps, points[None],
                                                 kvalid[None], kconf[None],
                                                 np.where(kvalid, Flag.OK, Flag.MISSING).astype(np.uint8)[None],
                                                 source="pose"))
        names = list(KEYPOINT_NAMES)        # the views' keypoints in this order (take.stack_views)
        v = f.views
        self.publish("detections", PoseDetections(
            stamp=stamp, stamps=stamps, frame_index=np.array([idx], np.int64),
            image_width=self.calib.cameras[0].width, image_height=self.calib.cameras[0].height,
            left_px=v["px"][0][None], right_px=v["px"][1][None],
            found_left=(v["reason"][0] == 0)[None], found_right=(v["reason"][1] == 0)[None],
            reprojection_error=f.error[None], status=f.status[None], keypoint_names=names,
            left_keypoints_px=v["kpx"][0][None], right_keypoints_px=v["kpx"][1][None],
            left_keypoints_conf=v["kconf"][0][None], right_keypoints_conf=v["kconf"][1][None]))
        self._publish_views(stamp, idx, f, names)

    def _publish_views(self, stamp: float, idx: int, f, names) -> None:
        """`views` (ViewDetections): every camera's labels, reasons, set-asides and reprojection errors."""
        v = f.views
        aside, error = f.view_errors(self.calib)
        self.publish("views", ViewDetections(
            stamp=stamp, stamps=np.array([stamp]), frame_index=np.array([idx], np.int64), cameras=list(self.cameras),
            image_size=np.array([c.size for c in self.calib.cameras], np.int64), effectors_px=v["px"][None],
            reason=np.asarray(v["reason"], np.uint8)[None], reprojection_error=error[None], set_aside=aside[None],
            status=f.status[None], keypoint_names=names, keypoints_px=v["kpx"][None]))

    def _report_faults(self) -> None:
        """The take's faults (cameras that gave no frame or no person for a while), named with
        file, camera and frames; and, when no frame could be triangulated, one line why."""
        names = [f"{self.sources.get(side) or 'unknown source'} ({side} camera)" for side in self.cameras]
        for text in self.tally.faults(names):
            self.fault(text)
        nothing = self.tally.nothing_triangulated(names)
        if nothing is not None:
            self.nothing = nothing
            self.log.error("%s", self.nothing)
            self.report("failed", reason=self.nothing, phase="flush")     # not respawned: it would see the same

    def counts(self) -> dict:
        """Per effector: pairs valid and invalid by reason."""
        if getattr(self, "pose", False):
            return self.tally.counts()
        return {e: {"valid": int(self.valid_count[i]),
                    **{why: int(self.invalid_count[k, i]) for k, why in enumerate(INVALID_REASONS)}}
                for i, e in enumerate(EFFECTORS)}

    def stats(self) -> dict:
        s = super().stats()
        if hasattr(self, "valid_count"):
            s["effectors"] = self.counts()
        if getattr(self, "pose", False):
            s.update(self.tally.stats(None if getattr(self, "actors", None) is None else self.actors.follower))
        return s

    def on_end(self) -> None:
        if getattr(self, "pose", False) and self.fatal is None and self.calib is not None:
            from motion.capture.people import PersonChoiceError

            self._flush(everything=True)
            try:
                released = self.actors.release() if self.fatal is None else []
            except PersonChoiceError as e:
                self._person_matches_no_one(e)
                released = []
            for idx, got in released:
                self._publish_followed(idx, got)
            if self.take is not None and self.fatal is None:
                self._publish_take_or_frames()
            for level, line in self.tally.summary(self.actors.follower, self.p["left_right"],
                                                  self.p["max_reprojection_px"]):
                getattr(self.log, level)("%s", line)
            self._report_faults()
        if self.fatal is not None or not self.pairs:
            return
        parts = []
        for e, c in self.counts().items():
            why = ", ".join(f"{k} {v}" for k, v in c.items() if k != "valid" and v)
            parts.append(f"{e} {c['valid']}/{self.pairs}" + (f" ({why})" if why else ""))
        self.log.info("%d pairs; valid per effector: %s", self.pairs, "; ".join(parts))

    def serve(self) -> int:
        rc = super().serve()
        if rc == 0 and self.fatal is not None:
            return 2
        return 1 if rc == 0 and getattr(self, "nothing", None) else rc


if __name__ == "__main__":
    raise SystemExit(main(Triangulate))
