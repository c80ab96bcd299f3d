"""triangulate: marker detection in both views and triangulation into world-frame end-effectors.

Detectors (`detector`): `color` (motion.markers.ColorMarkerDetector, HSV ranges per effector,
searching near the last position first) or `aruco` (DICT_4X4_50, ids 0-4). Then
motion.stereo.StereoCalibration.triangulate: undistort, triangulate, reprojection error, the
epipolar check and the world transform. An effector not seen in both views, off its epipolar
line or with a reprojection error above `max_reprojection_px` is invalid (NaN), never zero.
The calibration is read at the first pair (a synthetic capture writes it in its setup).
"""
from __future__ import annotations

import numpy as np

from bus.node import Node, main
from bus.params import Param
from msgs import EffectorFrame, Flag, StereoDetections, StereoFrame

from .common import effector_frame


class Triangulate(Node):
    """Detects the five markers in a stereo pair and triangulates them."""

    type_name = "triangulate"
    inputs = {"frames": StereoFrame}
    outputs = {"effectors": EffectorFrame, "detections": StereoDetections}
    params = {
        "calibration": Param(str, "out/calib.yaml", "stereo calibration YAML (conventions' format)"),
        "detector": Param(str, "color", "marker detector", ("color", "aruco")),
        "hues": Param(dict, {}, "color: OpenCV hue per effector name, overriding the conventions' colours"),
        "max_reprojection_px": Param(float, 3.0, "larger reprojection errors make the effector invalid"),
        "max_epipolar_px": Param(float, 4.0, "farther from the epipolar line makes the effector invalid"),
    }

    def setup(self) -> None:
        from motion.markers import ArucoMarkerDetector, ColorMarkerDetector, HsvRange

        if self.p["detector"] == "aruco":
            self.detectors = [ArucoMarkerDetector(), ArucoMarkerDetector()]
        else:
            ranges = {name: HsvRange(int(h)) for name, h in self.p["hues"].items()}
            self.detectors = [ColorMarkerDetector(ranges), ColorMarkerDetector(ranges)]
        self.calib = None

    def _calibration(self):
        if self.calib is None:
            from motion.stereo import load_calibration

            self.calib = load_calibration(self.p["calibration"])
            self.log.info("calibration %s: baseline %.3f m, rms %.3f px", self.p["calibration"],
                          self.calib.baseline, self.calib.rms)
        return self.calib

    def on_message(self, input_name: str, msg: StereoFrame) -> None:
        calib = self._calibration()
        h, w = msg.left.shape[:2]
        calib.check_image_size(w, h, f"topic {self._subs[input_name].topic} seq {msg.seq}")
        (cl, fl, kl), (cr, fr, kr) = (d.detect(np.asarray(img)) for d, img in
                                      zip(self.detectors, (msg.left, msg.right)))
        both = fl & fr
        pts, err = calib.triangulate(np.where(both[:, None], cl, np.nan), np.where(both[:, None], cr, np.nan),
                                     max_epipolar_px=self.p["max_epipolar_px"])
        valid = both & np.isfinite(pts).all(axis=1) & (np.nan_to_num(err, nan=np.inf) <= self.p["max_reprojection_px"])
        flags = np.where(valid, Flag.OK, Flag.MISSING).astype(np.uint8)
        conf = np.where(valid, np.minimum(kl, kr), 0.0)
        stamps = np.array([msg.stamp])
        self.publish("effectors", effector_frame(stamps, pts[None], valid[None], conf[None], flags[None],
                                                 source=msg.source))
        self.publish("detections", StereoDetections(stamp=msg.stamp, stamps=stamps, left_px=cl[None],
                                                    right_px=cr[None], found_left=fl[None], found_right=fr[None],
                                                    reprojection_error=np.where(both, err, np.nan)[None]))


if __name__ == "__main__":
    raise SystemExit(main(Triangulate))
