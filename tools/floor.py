"""Place the world frame of a calibration from the feet of a recording (no floor board filmed).

    python -m tools.floor --calibration calib.yaml --recording DIR [--out calib.yaml]
                          [--detector color|aruco] [--stance-height M]

Detects the foot markers in every pair of the stereo recording folder DIR (left/, right/),
triangulates them in the left camera frame, fits the floor to the planted feet and takes +Z
along the direction of travel (motion.capture.stereo.world_from_feet), and writes the calibration with
that R_world, t_world. The actor should walk a few steps in a straight line.
"""
from __future__ import annotations

import argparse
import sys

import cv2
import numpy as np

from motion.capture.markers import ArucoMarkerDetector, ColorMarkerDetector
from motion.capture.multiview import CalibrationError, load_camera_group
from motion.capture.stereo import triangulate_in_left, world_from_feet
from media.recordings import list_recording

FEET = (3, 4)  # LeftFoot, RightFoot in EFFECTORS order


def feet_in_camera(calib, left_paths, right_paths, detector: str = "color") -> tuple[np.ndarray, int]:
    """(frames, 2, 3) foot positions in the left camera frame (NaN unseen), and unreadable pairs;
    calib: the camera group, its first two cameras the recording's left and right."""
    pair = calib.stereo(0, 1)
    make = ArucoMarkerDetector if detector == "aruco" else ColorMarkerDetector
    dl, dr = make(), make()
    out = np.full((len(left_paths), 2, 3), np.nan)
    bad = 0
    for i, (lp, rp) in enumerate(zip(left_paths, right_paths)):
        left, right = cv2.imread(str(lp), cv2.IMREAD_COLOR), cv2.imread(str(rp), cv2.IMREAD_COLOR)
        if left is None or right is None:
            print(f"{lp if left is None else rp}: unreadable image, pair {i} skipped", file=sys.stderr)
            bad += 1
            continue
        calib.check_image_size(left.shape[1], left.shape[0], str(lp))
        cl, fl, _ = dl.detect(left)
        cr, fr, _ = dr.detect(right)
        both = (fl & fr)[list(FEET), None]
        out[i] = triangulate_in_left(pair, np.where(both, cl[list(FEET)], np.nan), np.where(both, cr[list(FEET)], np.nan))
    return out, bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.floor", description=__doc__.split("\n\n")[0])
    ap.add_argument("--calibration", required=True, help="the stereo calibration YAML")
    ap.add_argument("--recording", required=True, help="a stereo recording folder (left/, right/)")
    ap.add_argument("--out", help="where to write (default: overwrite --calibration)")
    ap.add_argument("--detector", choices=("color", "aruco"), default="color")
    ap.add_argument("--stance-height", type=float, default=None, dest="stance_height",
                    help="height of a planted foot marker above the floor, m (default: the default character's)")
    a = ap.parse_args(argv)
    try:
        calib = load_camera_group(a.calibration)
        left, right, _ = list_recording(a.recording)
        feet, bad = feet_in_camera(calib, left, right, a.detector)
        seen = np.isfinite(feet).all(axis=2).sum(axis=0)
        R_world, t_world = world_from_feet(feet, stance_height=a.stance_height)
    except (CalibrationError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = a.out or a.calibration
    calib.with_world(R_world, t_world).save(out)
    up = R_world.T @ np.array([0.0, 1.0, 0.0])
    print(f"{len(left)} pairs ({bad} unreadable); feet seen in {seen[0]} (left) and {seen[1]} (right) of them")
    print(f"floor: +Y up is {np.round(up, 4).tolist()} in the left camera frame; left camera "
          f"{np.round(t_world, 3).tolist()} m in the world")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
