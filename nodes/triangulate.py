"""triangulate: the cameras' detections triangulated into world-frame end-effectors and body points.

Markers (`detector` color or aruco: motion.capture.markers, one StereoFrame input `frames`): the
pair's calibration undistorts, triangulates (motion.capture.stereo.triangulate_pair), checks the
reprojection error and the epipolar line; an effector not seen in both views, off its epipolar line
by more than `max_epipolar_px` or reprojecting worse than `max_reprojection_px` is invalid (NaN, flag
MISSING), never zero; each reason is counted per effector, logged at the end and in the status.

`pose` (markerless): one CameraKeypoints input per camera (one pose_detector node each): `left` and
`right`, or the cameras of graphs/video.yaml's `each:` (cam1 .. camN, the calibration's cameras by
those names or `cameras`). The take is motion.capture.take_stream.PoseTakeStream's (motion.capture.take's
docstring says how): the streams joined by frame index (`max_pending`; a frame one camera alone gave
is published all missing, "no partner frame"), one actor followed among several people (`person`;
one matching no one stops the node, exit 2), left/right label swaps undone (`left_right`) over a
trailing window (`left_right_window`, live) or, with 0, over the whole take at its end (recorded
video), the effectors triangulated over every view that saw them (three or more: a view that
disagrees set aside), holding the bone lengths (`hold_bone_lengths`, `bone_warmup`), a recorded pair's
refused heads, feet, hips and knees let back in by their track and bones (`rescue_by_track`), and the
whole-body points. Outputs: `effectors`, `keypoints` (the five and the body points), `detections`
(PoseDetections: the first two views' labels after the fix and, per effector, why it is not
triangulated: PAIR_STATUS), `views` (ViewDetections: every view's, with its reprojection errors and set-asides).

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
from motion.capture.stereo import PairTally, triangulate_pair, valid_per_effector_text
from motion.capture.take import live_pose_triangulation  # noqa: F401 (re-exported: bench)
from msgs import EffectorFrame, Flag, StereoDetections, StereoFrame
from msgs.types import CameraKeypoints, KeypointFrame, PoseDetections, ViewDetections

from .common import effector_frame, keypoint_frame, spec_field


def _detector_param(spec) -> str:
    """The `detector` parameter of a node spec (a graph's node or a process spec dict)."""
    value = spec_field(spec, "params").get("detector", "color")
    return value if isinstance(value, str) else "color"


def _view_inputs(spec) -> list[str]:
    """The camera inputs of a pose triangulate node: left and right, or the cameras its graph connects
    (three or more, or two named after the calibration's cameras: the graph's `each: {camera: capture}`)."""
    names = list(spec_field(spec, "inputs"))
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
        "rescue_by_track": Param(bool, False, "pose, a recorded take of two cameras holding its bone lengths: a head, "
                                              "foot, hip or knee the gates refused let back in where its "
                                              "plain triangulation lies near its own track through the kept frames "
                                              "and its bones keep the take's lengths (motion.capture.pose."
                                              "rescued_by_track)"),
        "left_right_trunk_apart": Param(bool, False, "pose, a recorded take (left_right_window 0): the shoulders and "
                                                     "hips decided left/right apart from their arms and legs "
                                                     "(motion.capture.pose.left_right_of_views trunk_apart; off: the "
                                                     "output worse on some pairs, bench/RESULTS.md issue #25)"),
        "refuse_other_hand": Param(bool, False, "pose, a recorded take of two cameras: a hand one view puts on the "
                                                 "other arm (jumped to near the other hand, on its side of the body) and the run "
                                                 "that view's two wrists stay together refused, status 'on the other "
                                                 "hand' (motion.capture.pose.hands_on_other_hand; bench/RESULTS.md issue #25)"),
        "hold_score_floor": Param(float, 0.0, "pose, a recorded take holding its bone lengths: the shoulders', elbows', hips' "
                                              "and knees' views weigh at least this in the hold (1: alike, by geometry; 0: "
                                              "by the detector's score; motion.capture.pose; bench/RESULTS.md issue #25)"),
        "hold_floor_bone_tolerance": Param(float, 0.0, "pose, with hold_score_floor: the floor only where the "
                                                        "keypoint's plain DLT keeps its bones within this share of "
                                                        "the take's lengths (0: everywhere)"),
        "head_bone_sigma_m": Param(float, 0.0, "pose, a recorded take holding its bone lengths: how loosely the head's two "
                                                "bones (to the shoulders) are held, m (0: as the limbs', 0.03; "
                                                "motion.capture.pose; bench/RESULTS.md issue #25)"),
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
        from motion.capture.markers import marker_detectors
        from motion.capture.take import check_params

        self.pose = self.p["detector"] == "pose"
        self.cameras = tuple(_view_inputs(self.spec) if self.pose else ["left", "right"])
        check_params(self.p, self.cameras)
        if self.pose:
            from motion.capture.people import parse_person
            from motion.capture.take_stream import PoseTakeStream

            parse_person(self.p["person"])      # its form checked now; whom it names, at the first frames
            self.take = PoseTakeStream(self.cameras, self.p)
        else:
            self.detectors = marker_detectors(self.p["detector"], self.p["hues"], self.p["min_fill"])
            self.tally = PairTally()
        self.calib = None
        self.fatal = None
        self.pairs = 0

    def _load_calibration(self) -> bool:
        from motion.capture.multiview import calibration_text, inputs_group, load_camera_group

        try:
            self.calib = inputs_group(load_camera_group(self.p["calibration"]), self.cameras, self.p["cameras"])
        except ValueError as e:   # CalibrationError: names the file and what is wrong
            self._stop("cannot triangulate: %s", str(e))
            return False
        if self.pose:
            self.take.start(self.calib)
        self.log.info("%s", calibration_text(self.p["calibration"], self.calib))
        return True

    def _stop(self, say: str, fatal: str) -> None:
        """The node cannot go on (exit 2: not respawned): said once, reported, stopped."""
        self.fatal = fatal
        self.log.error(say, fatal)
        self.report("failed", reason=fatal)
        self.stopping = True

    def _failed(self, text: str) -> None:
        """Nothing (more) to triangulate: one error line, exit status 1 (not respawned: it would see the same)."""
        self.nothing = text
        self.log.error("%s", text)
        self.report("failed", reason=text, phase="flush")

    def _size_fits(self, side: str, got, first: bool, source: str, what: str, skipped: str) -> bool:
        """A camera's image size against its calibrated one: a first frame that does not fit stops
        the node (no frame can be triangulated); a later one is an error naming `what`, `skipped`."""
        from motion.capture.multiview import image_size_text

        # markers: a StereoFrame's two images have one size, the pair's first camera's
        size = self.calib.cameras[self.cameras.index(side) if self.pose else 0].size
        if got == size:
            return True
        if first:
            many = self.pose and self.cameras != ("left", "right")
            name = (self.p["cameras"] or (list(self.cameras) if many else ["camera 1", "camera 2"]))[self.cameras.index(side)]
            self._stop("%s", image_size_text(source, side, name, got, size, self.p["calibration"]))
            return False
        raise ValueError(f"{what} is {got[0]}x{got[1]} px but {self.p['calibration']} was calibrated at "
                         f"{size[0]}x{size[1]} px; {skipped}")

    def on_message(self, input_name: str, msg) -> None:
        if self.fatal is not None or (self.calib is None and not self._load_calibration()):
            return
        if self.pose:
            self._on_keypoints(input_name, msg)
            return
        for side, img in (("left", msg.left), ("right", msg.right)):
            h, w = img.shape[:2]
            if not self._size_fits(side, (w, h), not self.pairs, f"{msg.source}, pair {msg.frame_index}",
                                   f"pair {msg.frame_index} ({msg.source}, topic {self._subs[input_name].topic} seq "
                                   f"{msg.seq}): the {side} image", "pair skipped"):
                return
        r = triangulate_pair(self.calib, self.detectors, np.asarray(msg.left), np.asarray(msg.right),
                             self.p["max_reprojection_px"], self.p["max_epipolar_px"])
        self.pairs += 1
        self.tally.add(r)
        stamps = np.array([msg.stamp])
        flags = np.where(r.valid, Flag.OK, Flag.MISSING).astype(np.uint8)
        self.publish("effectors", effector_frame(stamps, r.positions[None], r.valid[None], r.confidence[None],
                                                 flags[None], source=msg.source))
        self.publish("detections", StereoDetections(stamp=msg.stamp, stamps=stamps, left_px=r.left_px[None],
                                                    right_px=r.right_px[None], found_left=r.found_left[None],
                                                    found_right=r.found_right[None],
                                                    reprojection_error=r.reprojection_error[None]))

    # ---- pose: the cameras' keypoint streams (motion.capture.take_stream) ----------------------
    def _on_keypoints(self, side: str, msg: CameraKeypoints) -> None:
        take = self.take
        take.sources[side] = msg.source or take.sources.get(side, "")
        first = int(msg.frame_index[0]) if len(msg.frame_index) else None
        source = msg.source or "unknown source"
        if not self._size_fits(side, (msg.image_width, msg.image_height), take.join.latest[side] < 0,
                               f"{source}, frame {first or 0}",
                               f"{side} camera, frame {'?' if first is None else first} ({source}): the image",
                               "skipped"):
            return
        for k in range(len(msg.stamps)):
            idx = int(msg.frame_index[k])
            row = {"stamp": float(msg.stamps[k]), "px": msg.effectors_px[k], "conf": msg.effectors_conf[k],
                   "reason": msg.effectors_reason[k], "kpx": msg.keypoints_px[k], "kconf": msg.keypoints_conf[k],
                   "names": list(msg.keypoint_names), "people": _view_people(msg, k)}
            if not take.join.add(side, idx, row):
                self.log.warning("%s camera: frame %d came after frame %d was published; dropped", side, idx,
                                 take.join.last_published)
                self.errors += 1
        self._act(take.flush())

    def on_input_end(self, input_name: str) -> None:
        if getattr(self, "pose", False):
            self.take.join.end(input_name)
            if self.calib is not None and self.fatal is None:
                self._act(self.take.flush())

    def _act(self, events) -> None:
        """The take's events (motion.capture.take_stream.TakeEvent) in order: frames published, lines logged,
        faults, a take that failed, a person that matches no one."""
        for ev in events:
            if ev.kind == "frame":
                self._publish_pose(ev.idx, ev.stamp, ev.frame)
            elif ev.kind == "log":
                getattr(self.log, ev.level)("%s", ev.text)
            elif ev.kind == "fault":
                self.fault(ev.text)
            elif ev.kind == "failed":
                self._failed(ev.text)
            else:
                self._stop("cannot follow the actor: %s", ev.text)

    def _publish_pose(self, idx: int, stamp: float, f) -> None:
        """One frame out: its effectors, its keypoints (the effectors, then the whole-body points),
        its detections (the first two views) and `views` (every camera's labels, reasons, set-asides
        and reprojection errors)."""
        from motion.capture.pose import BODY_POINT_KEYPOINTS, KEYPOINT_NAMES

        self.pairs += 1
        stamps, frame_index = np.array([stamp]), np.array([idx], np.int64)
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
            stamp=stamp, stamps=stamps, frame_index=frame_index,
            image_width=self.calib.cameras[0].width, image_height=self.calib.cameras[0].height,
            left_px=v["px"][0][None], right_px=v["px"][1][None],
            found_left=(v["reason"][0] == 0)[None], found_right=(v["reason"][1] == 0)[None],
            reprojection_error=f.error[None], status=f.status[None], keypoint_names=names,
            left_keypoints_px=v["kpx"][0][None], right_keypoints_px=v["kpx"][1][None],
            left_keypoints_conf=v["kconf"][0][None], right_keypoints_conf=v["kconf"][1][None]))
        aside, error = f.view_errors(self.calib)
        self.publish("views", ViewDetections(
            stamp=stamp, stamps=stamps, frame_index=frame_index, cameras=list(self.cameras),
            image_size=np.array([c.size for c in self.calib.cameras], np.int64), effectors_px=v["px"][None],
            reason=np.asarray(v["reason"], np.uint8)[None], reprojection_error=error[None], set_aside=aside[None],
            status=f.status[None], keypoint_names=names, keypoints_px=v["kpx"][None]))

    def counts(self) -> dict:
        """Per effector: pairs (pose: frames) valid and invalid by reason."""
        return self.take.tally.counts() if getattr(self, "pose", False) else self.tally.counts()

    def stats(self) -> dict:
        s = super().stats()
        if hasattr(self, "tally") or hasattr(self, "take"):
            s["effectors"] = self.counts()
        if getattr(self, "pose", False) and hasattr(self, "take"):
            s.update(self.take.stats())
        return s

    def on_end(self) -> None:
        if getattr(self, "pose", False) and self.fatal is None and self.calib is not None:
            self._act(self.take.end())
        if self.fatal is not None or not self.pairs:
            return
        self.log.info("%d pairs; valid per effector: %s", self.pairs, valid_per_effector_text(self.counts(), self.pairs))

    def serve(self) -> int:
        rc = super().serve()
        if rc == 0 and self.fatal is not None:
            return 2
        return 1 if rc == 0 and getattr(self, "nothing", None) else rc


if __name__ == "__main__":
    raise SystemExit(main(Triangulate))
