"""triangulate: marker detection in both views and triangulation into world-frame end-effectors.

Detectors (`detector`): `color` (motion.markers.ColorMarkerDetector, HSV ranges per effector,
searching near the last position first) or `aruco` (motion.markers.ArucoMarkerDetector,
DICT_4X4_50, ids 0-4). Then motion.stereo.StereoCalibration: undistort, triangulate, reprojection
error, the epipolar check and the world transform. An effector not seen in both views, farther
than `max_epipolar_px` from its epipolar line, or with a reprojection error above
`max_reprojection_px` is invalid (NaN, flag MISSING), never zero; each reason is counted per
effector and summed up in the log at the end and in the status reports.

The calibration (`calibration`) is read at the first pair, so a synthetic capture can write it in
its setup. A calibration that is missing, unreadable or incomplete stops the node with a clear
error (end of stream downstream, exit status 2: a configuration error is not respawned). A pair
whose images do not have the calibrated size is an error naming the pair, counted and skipped.
"""
from __future__ import annotations

import numpy as np

from bus.node import Node, main
from bus.params import Param
from motion.stereo import INVALID_REASONS, triangulate_pair
from msgs import EffectorFrame, Flag, StereoDetections, StereoFrame

from .common import effector_frame

class Triangulate(Node):
    """Detects the five markers in a stereo pair and triangulates them."""

    type_name = "triangulate"
    fatal: str | None = None     # set when the calibration cannot be used: the node stops
    inputs = {"frames": StereoFrame}
    outputs = {"effectors": EffectorFrame, "detections": StereoDetections}
    params = {
        "calibration": Param(str, "out/calib.yaml", "stereo calibration YAML (conventions' format)"),
        "detector": Param(str, "color", "marker detector", ("color", "aruco")),
        "hues": Param(dict, {}, "color: OpenCV hue per effector name, overriding the conventions' colours"),
        "min_fill": Param(float, None, "color: blobs less disc-like than this (a partly hidden marker, whose "
                                       "centre is biased) are not used; unset: the colour detector's own "
                                       "bar (bench/RESULTS.md measures the trade-off)"),
        "max_reprojection_px": Param(float, 3.0, "larger reprojection errors make the effector invalid"),
        "max_epipolar_px": Param(float, 4.0, "farther from the epipolar line makes the effector invalid"),
    }

    def setup(self) -> None:
        from motion.markers import ArucoMarkerDetector, ColorMarkerDetector, HsvRange

        for name in ("max_reprojection_px", "max_epipolar_px"):
            if not self.p[name] > 0:
                raise ValueError(f"parameter {name} must be > 0, got {self.p[name]}")
        if self.p["detector"] == "aruco":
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
        from motion.stereo import load_calibration

        try:
            self.calib = load_calibration(self.p["calibration"])
        except ValueError as e:   # CalibrationError: names the file and what is wrong
            self.fatal = str(e)
            self.log.error("cannot triangulate: %s", e)
            self.report("failed", reason=self.fatal)
            self.stopping = True
            return False
        self.log.info("calibration %s: %dx%d px, baseline %.3f m, rms %.3f px", self.p["calibration"],
                      self.calib.image_width, self.calib.image_height, self.calib.baseline, self.calib.rms)
        return True

    def on_message(self, input_name: str, msg: StereoFrame) -> None:
        if self.fatal is not None or (self.calib is None and not self._load_calibration()):
            return
        for side, img in (("left", msg.left), ("right", msg.right)):
            h, w = img.shape[:2]
            if (w, h) != self.calib.image_size:
                raise ValueError(f"pair {msg.frame_index} ({msg.source}, topic {self._subs[input_name].topic} seq "
                                 f"{msg.seq}): the {side} image is {w}x{h} px but {self.p['calibration']} was "
                                 f"calibrated at {self.calib.image_width}x{self.calib.image_height} px; pair skipped")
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

    def counts(self) -> dict:
        """Per effector: pairs valid and invalid by reason."""
        from motion.body import EFFECTORS

        return {e: {"valid": int(self.valid_count[i]),
                    **{why: int(self.invalid_count[k, i]) for k, why in enumerate(INVALID_REASONS)}}
                for i, e in enumerate(EFFECTORS)}

    def stats(self) -> dict:
        s = super().stats()
        if hasattr(self, "valid_count"):
            s["effectors"] = self.counts()
        return s

    def on_end(self) -> None:
        if self.fatal is not None or not self.pairs:
            return
        parts = []
        for e, c in self.counts().items():
            why = ", ".join(f"{k} {v}" for k, v in c.items() if k != "valid" and v)
            parts.append(f"{e} {c['valid']}/{self.pairs}" + (f" ({why})" if why else ""))
        self.log.info("%d pairs; valid per effector: %s", self.pairs, "; ".join(parts))

    def serve(self) -> int:
        rc = super().serve()
        return 2 if self.fatal is not None and rc == 0 else rc


if __name__ == "__main__":
    raise SystemExit(main(Triangulate))
