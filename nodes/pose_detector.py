"""pose_detector: one camera's images -> its 2D body keypoints and five end-effectors (motion.capture.pose).

One node per camera, so the cameras' detectors run in parallel processes (MediaPipe tracks one
person per stream, so each camera needs its own detector anyway). Input `image` (CameraFrame:
stereo_capture's `left` or `right` output, so the node receives only its own camera's image);
output `keypoints` (CameraKeypoints, one frame per message, the input's stamp and frame_index),
which `triangulate` (detector=pose) joins with the other camera's by frame index.

`camera` names the camera (left, right, or a name of a multi-camera calibration); an image
whose own `camera` label says otherwise is an error naming both, counted and skipped (a miswired
graph would otherwise triangulate one view against itself). A missing keypoint is NaN with its
reason (no person, low confidence, outside the image, another person), never zero.

`people` > 1: every person in view, up to that many (motion.capture.people.PeopleDetector), in the
message's `people_*` fields, the most central and largest first (and in its other fields);
`triangulate` matches them across the cameras and follows one actor. 1: the one person MediaPipe
follows, with its jump rule (`max_jump`).
"""
from __future__ import annotations

import numpy as np

from bus.node import Node, main
from bus.params import Param
from bus.transport import RELIABLE
from msgs.types import CameraFrame, CameraKeypoints


def keypoints_message(result, stamp: float, frame_index: int, camera: str, source: str, width: int,
                      height: int, people=None) -> CameraKeypoints:
    """A one-frame CameraKeypoints from a motion.capture.pose.PoseResult (and, `people`, a
    motion.capture.people.ViewPeople: everyone found)."""
    extra = {} if people is None else {
        "people": True, "people_box": people.boxes[None], "people_keypoints_px": people.keypoints_px[None],
        "people_keypoints_conf": people.keypoints_conf[None], "people_keypoints_reason": people.keypoints_reason[None]}
    return CameraKeypoints(stamp=float(stamp), stamps=np.array([stamp], np.float64),
                           frame_index=np.array([frame_index], np.int64), camera=camera, source=source,
                           image_width=int(width), image_height=int(height),
                           effectors_px=result.effectors_px[None], effectors_conf=result.effectors_conf[None],
                           effectors_reason=result.effectors_reason[None], keypoint_names=list(result.keypoint_names),
                           keypoints_px=result.keypoints_px[None], keypoints_conf=result.keypoints_conf[None],
                           keypoints_reason=result.keypoints_reason[None], **extra)


class PoseDetectorNode(Node):
    """Detects one person's body keypoints in one camera's images."""

    type_name = "pose_detector"
    # a process of its own under --compose: each camera's MediaPipe runs beside the others' on its own core
    composable = False
    inputs = {"image": CameraFrame}
    outputs = {"keypoints": CameraKeypoints}
    params = {
        "camera": Param(str, "left", "the camera this node watches (left, right or a calibration's camera name)"),
        # 0: no keypoint is dropped for its score. A partly hidden wrist scores about 0.6 or less while
        # it lies within a few px; the score weights the keypoint and its geometry judges it
        # (bench/RESULTS.md "Against the truth").
        "min_visibility": Param(float, 0.0, "keypoints below this MediaPipe visibility are missing (0: none)"),
        "max_jump": Param(float, 1.5, "a detection whose torso centre jumps farther than this many torso lengths "
                                      "is another person (0: off)"),
        "reacquire_frames": Param(int, 5, "frames a jumped-to person must persist to be accepted"),
        "smooth": Param(bool, False, "MediaPipe's own temporal smoothing (off: the pipeline filters in 3D)"),
        "people": Param(int, 1, "people found per image at most (motion.capture.people.PeopleDetector); "
                                "1: the one MediaPipe follows"),
        "search_every": Param(int, 30, "people > 1: frames between looks for people not yet found"),
    }

    def setup(self) -> None:
        from motion.capture.pose import PoseDetector

        if not self.p["camera"]:
            raise ValueError("parameter camera must name the camera (left, right, ...)")
        # Two images queued here at most (plus the capture's few, nodes.stereo_capture): a detector
        # slower than the video's decoding holds the capture back instead of buffering the video.
        for sub in self._subs.values():
            if sub.mode == RELIABLE:
                sub.socket.rcvhwm = 2
        if self.p["people"] < 1:
            raise ValueError(f"parameter people must be >= 1, got {self.p['people']}")
        if self.p["people"] > 1:
            from motion.capture.people import PeopleDetector

            self.people = PeopleDetector(self.p["min_visibility"], self.p["people"], self.p["search_every"])
            self.detector = None
        else:
            self.people = None
            self.detector = PoseDetector(min_visibility=self.p["min_visibility"], smooth=self.p["smooth"],
                                         max_jump=self.p["max_jump"], reacquire_frames=self.p["reacquire_frames"])
        self.frames = 0
        self.missing = np.zeros(5, np.int64)
        self.no_person = 0

    def on_message(self, input_name: str, msg: CameraFrame) -> None:
        cam = self.p["camera"]
        if msg.camera and msg.camera != cam:
            raise ValueError(f"frame {msg.frame_index} ({msg.source}): the image is from camera {msg.camera!r} but "
                             f"this detector watches {cam!r} (check the graph's edge); skipped")
        img = np.asarray(msg.image)
        people = None
        if self.people is not None:
            from motion.capture.people import ViewPeople
            from motion.capture.pose import empty_result

            found = self.people.detect(img)
            people = ViewPeople.of(found, img.shape[1], img.shape[0])
            r = found[0] if found else empty_result()
        else:
            r = self.detector.detect(img)
        self.frames += 1
        self.missing += ~r.found
        self.no_person += not r.person
        self.publish("keypoints", keypoints_message(r, msg.stamp, msg.frame_index, cam, msg.source,
                                                    img.shape[1], img.shape[0], people))

    def stats(self) -> dict:
        s = super().stats()
        if hasattr(self, "missing"):
            from motion.body.model import EFFECTORS

            s["detections"] = {"frames": self.frames, "no_person": self.no_person,
                               "missing": {e: int(self.missing[i]) for i, e in enumerate(EFFECTORS)}}
        return s

    def on_end(self) -> None:
        if getattr(self, "people", None) is not None:
            if self.frames:
                self.log.info("camera %s: %d frames, people looked for %d times, %.1f pose runs a frame",
                              self.p["camera"], self.frames, self.people.searches, self.people.poses / self.frames)
            self.people.close()
            self.people = None
        if getattr(self, "detector", None) is None:
            return
        from motion.body.model import EFFECTORS

        if self.frames:
            self.log.info("camera %s: %d frames, no person in %d; missing per effector: %s", self.p["camera"],
                          self.frames, self.no_person,
                          ", ".join(f"{e} {int(self.missing[i])}" for i, e in enumerate(EFFECTORS)))
        if self.detector.continuity is not None and self.detector.continuity.switches:
            self.log.info("camera %s: the tracked person changed %d time(s) after a jump", self.p["camera"],
                          self.detector.continuity.switches)
        self.detector.close()
        self.detector = None


if __name__ == "__main__":
    raise SystemExit(main(PoseDetectorNode))
