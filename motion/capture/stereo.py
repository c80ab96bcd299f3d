"""A stereo pair — the two-camera case of motion.capture.multiview.CameraGroup — and what is done with it.

This module owns what is particular to a pair of cameras: calibrating one from board views both
cameras saw (`calibrate_stereo`), the two ways of placing the world (``design/CONVENTIONS.md``:
+Y up, floor Y = 0, the character faces +Z) — a board lying on the floor
(`world_from_floor_board`) or a floor fitted to the feet of a recording (`world_from_feet`) —,
and one pair of marker images detected and triangulated (`triangulate_pair`; a stream of them told by
`PairTally` and `valid_per_effector_text`). The camera model,
the calibration file, its checks and the triangulation are motion.capture.multiview's; a pair's
camera 0 is its left camera and the placement of the world is given, as in the file, by the left
camera: a point x in its frame is R_world·x + t_world in the world.
"""
from __future__ import annotations

from typing import NamedTuple, Sequence

import cv2
import numpy as np

from motion.body.model import EFFECTORS, Character
from motion.capture.multiview import DEFAULT_PAIR_NAMES, CalibrationError, Camera, CameraGroup

# Provisional world when no floor is known: the left camera assumed level, +Y up, and an actor
# facing the camera faces +Z (camera -Z); the origin stays at the left camera (floor unknown).
FACING_CAMERA_ROTATION = np.diag([1.0, -1.0, -1.0])


# ---- calibration from board detections ----------------------------------------------------
def calibrate_stereo(object_points: Sequence[np.ndarray], img_points_left: Sequence[np.ndarray],
                     img_points_right: Sequence[np.ndarray], image_size: tuple[int, int],
                     refine_intrinsics: bool = False) -> tuple[CameraGroup, np.ndarray, float]:
    """Calibrate both cameras and the pair from board views seen by both cameras.

    object_points[i] (M_i, 3) board points (metres), img_points_left/right[i] (M_i, 2) the same
    points in each image. Each camera is calibrated alone first (cv2.calibrateCamera), then the
    pair with those intrinsics fixed (cv2.stereoCalibrateExtended; OpenCV's advice, which stays
    stable with few views) or jointly refined with refine_intrinsics. Returns (the pair, cameras
    "left" and "right", in the provisional world FACING_CAMERA_ROTATION, per-view RMS (views, 2)
    px for left/right, overall stereo RMS px).
    """
    n = len(object_points)
    if n != len(img_points_left) or n != len(img_points_right):
        raise CalibrationError(
            f"calibrate_stereo: {n} object point sets but {len(img_points_left)} left and "
            f"{len(img_points_right)} right image point sets")
    if n < 3:
        raise CalibrationError(f"calibrate_stereo: needs at least 3 board views seen by both cameras, got {n}")
    obj, L, R = [], [], []
    for i, (o, a, b) in enumerate(zip(object_points, img_points_left, img_points_right)):
        o = np.asarray(o, np.float32).reshape(-1, 3)
        a = np.asarray(a, np.float32).reshape(-1, 2)
        b = np.asarray(b, np.float32).reshape(-1, 2)
        if not (len(o) == len(a) == len(b)) or len(o) < 6:
            raise CalibrationError(f"calibrate_stereo: view {i} has {len(o)} board, {len(a)} left and "
                                   f"{len(b)} right points (need the same number, at least 6)")
        obj.append(o)
        L.append(a.reshape(-1, 1, 2))
        R.append(b.reshape(-1, 1, 2))
    size = (int(image_size[0]), int(image_size[1]))
    _, K1, D1, _, _ = cv2.calibrateCamera(obj, L, size, None, None)
    _, K2, D2, _, _ = cv2.calibrateCamera(obj, R, size, None, None)
    flags = cv2.CALIB_USE_INTRINSIC_GUESS if refine_intrinsics else cv2.CALIB_FIX_INTRINSIC
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-6)
    rms, K1, D1, K2, D2, Rm, T, _, _, _, _, per_view = cv2.stereoCalibrateExtended(
        obj, L, R, K1, D1, K2, D2, size, None, None, flags=flags, criteria=criteria)
    if np.linalg.norm(T) == 0:
        raise CalibrationError("calibrate_stereo: the two cameras came out at the same place (T = 0)")
    R1 = FACING_CAMERA_ROTATION.T            # the left camera at the world's origin
    left = Camera(DEFAULT_PAIR_NAMES[0], K1, D1, R1, np.zeros(3), *size)
    right = Camera(DEFAULT_PAIR_NAMES[1], K2, D2, Rm @ R1, np.asarray(T, np.float64).reshape(3), *size)
    calib = CameraGroup((left, right), rms=float(rms), source="calibrate_stereo")
    return calib, np.asarray(per_view, dtype=np.float64).reshape(n, 2), float(rms)


def triangulate_in_left(pair: CameraGroup, points_left, points_right) -> np.ndarray:
    """(N, 3) points in the left camera's frame from a pair's pixels (N, 2) each (NaN where either
    is), none dropped for its reprojection error: what places a world (a board, the feet)."""
    in_left = pair.with_world(np.eye(3), np.zeros(3))
    return in_left.triangulate(np.stack([np.asarray(points_left, np.float64).reshape(-1, 2),
                                         np.asarray(points_right, np.float64).reshape(-1, 2)]),
                               max_reprojection_px=np.inf).points


def rigid_fit(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares rotation and translation with dst ≈ R·src + t (Kabsch); returns RMS residual."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    H = (src - cs).T @ (dst - cd)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    Rm = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    t = cd - Rm @ cs
    res = dst - (src @ Rm.T + t)
    return Rm, t, float(np.sqrt(np.mean(np.sum(res ** 2, axis=1))))


def _world_from_floor_frame(up_cam: np.ndarray, forward_cam: np.ndarray, origin_cam: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray]:
    """Left camera -> world for a floor with normal up_cam, a forward (+Z) direction and an origin
    on the floor, all given in the left camera frame."""
    y = up_cam / np.linalg.norm(up_cam)
    z = forward_cam - np.dot(forward_cam, y) * y
    nz = np.linalg.norm(z)
    if nz < 1e-6:
        raise CalibrationError("forward direction is vertical: cannot choose the world's +Z")
    z = z / nz
    x = np.cross(y, z)               # +X = Y × Z: the character's left when facing +Z
    R_world = np.stack([x, y, z])    # rows: world axes in camera coordinates
    t_world = -R_world @ origin_cam
    return R_world, t_world


def world_from_floor_board(calibration: CameraGroup, object_points: np.ndarray,
                           img_points_left: np.ndarray, img_points_right: np.ndarray,
                           forward: str = "toward_camera", board_thickness: float = 0.0
                           ) -> tuple[np.ndarray, np.ndarray, float]:
    """World placement from one pair showing a board lying flat on the floor.

    The board's corners are triangulated in the left camera frame and fitted rigidly to the
    board's own points; the floor is the board plane lowered by board_thickness, +Y its normal on
    the cameras' side, the origin under the board's centre (independent of the corner order,
    which a chessboard leaves ambiguous by 180°). forward picks +Z among the board's axes:
    "toward_camera" (default: the axis nearest the horizontal direction from the board to the
    middle of the cameras — an actor facing the cameras faces +Z), "away_from_camera",
    "x_toward_camera" / "y_toward_camera" (the board's x axis — along its rows of corners — or
    y axis, signed toward the cameras: what to use when the actor walks along a known board edge),
    or "+x", "-x", "+y", "-y" (exact board axes: only for ChArUco boards, a chessboard's sign is
    ambiguous). Returns (R_world, t_world, rigid-fit RMS residual, m):
    a residual of more than a few mm means the calibration and the board's square size disagree.
    """
    obj = np.asarray(object_points, np.float64).reshape(-1, 3)
    pts_c = triangulate_in_left(calibration, img_points_left, img_points_right)
    good = np.all(np.isfinite(pts_c), axis=1)
    if good.sum() < 4:
        raise CalibrationError(f"world_from_floor_board: only {int(good.sum())} board corners triangulated (need 4)")
    R_bc, t_bc, residual = rigid_fit(obj[good], pts_c[good])   # board -> camera
    normal = R_bc[:, 2]
    centre = R_bc @ obj.mean(axis=0) + t_bc
    if np.dot(-centre, normal) < 0:   # the camera (origin) must be above the floor
        normal = -normal
    origin = centre - board_thickness * normal
    # Horizontal direction from the board to the middle of the two cameras.
    cams = calibration.with_world(np.eye(3), np.zeros(3)).centres()[:2].mean(axis=0)   # in the left's frame
    to_cam = (cams - centre) - np.dot(cams - centre, normal) * normal
    axes = {"+x": R_bc[:, 0], "-x": -R_bc[:, 0], "+y": R_bc[:, 1], "-y": -R_bc[:, 1]}
    if forward in ("toward_camera", "away_from_camera"):
        sign = 1.0 if forward == "toward_camera" else -1.0
        fwd = max(axes.values(), key=lambda a: sign * float(np.dot(a, to_cam)))
    elif forward in ("x_toward_camera", "y_toward_camera"):
        a = axes["+" + forward[0]]
        fwd = a if np.dot(a, to_cam) >= 0 else -a
    elif forward in axes:
        fwd = axes[forward]
    else:
        raise CalibrationError(f"world_from_floor_board: forward={forward!r}; expected 'toward_camera', "
                               "'away_from_camera', 'x_toward_camera', 'y_toward_camera', '+x', '-x', '+y' or '-y'")
    R_world, t_world = _world_from_floor_frame(normal, fwd, origin)
    return R_world, t_world, residual


def stance_frames(track: np.ndarray, stance_fraction: float = 0.4) -> np.ndarray:
    """(F,) bool: the frames of a foot's track (F, 3) (NaN unseen) among its slowest stance_fraction
    (its least move to the frame before or after): a planted foot barely moves. None with fewer than
    3 frames of speed."""
    track = np.asarray(track, np.float64)
    d = np.linalg.norm(np.diff(track, axis=0), axis=1)
    speed = np.full(len(track), np.nan)
    speed[1:] = d
    speed[:-1] = np.fmin(speed[:-1], d)
    ok = np.isfinite(speed) & np.all(np.isfinite(track), axis=1)
    if ok.sum() < 3:
        return np.zeros(len(track), bool)
    return ok & (speed <= np.quantile(speed[ok], stance_fraction))


def world_from_feet(foot_points_camera: np.ndarray, stance_height: float | None = None,
                    stance_fraction: float = 0.4, forward_camera: np.ndarray | None = None,
                    min_travel_m: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """World placement from the feet of a recording when no floor board was filmed.

    foot_points_camera: (frames, feet, 3) (or (frames, 3)) foot positions in the left camera
    frame, NaN where unseen. Per foot, the slowest stance_fraction of frames are taken as stance
    (a planted foot barely moves); a plane fitted to them (SVD, one pass of outlier rejection) is
    the floor lifted by stance_height (the foot marker's height standing; default: the default
    Character's head_height − hip_drop − thigh − shin). +Y is the plane's normal on the camera's
    side. +Z is the direction of travel — the least-squares velocity of the mean foot position
    over the frames, projected on the floor — unless forward_camera gives it; a recording whose
    feet travel less than min_travel_m gives no heading and is an error. The origin is on the
    floor under the mean of all stance points. Returns (R_world, t_world).
    """
    P = np.asarray(foot_points_camera, dtype=np.float64)
    if P.ndim == 2:
        P = P[:, None, :]
    if P.ndim != 3 or P.shape[-1] != 3:
        raise ValueError(f"world_from_feet: expected (frames, feet, 3) foot positions, got {np.shape(foot_points_camera)}")
    if stance_height is None:
        c = Character()
        stance_height = c.head_height - c.hip_drop - c.thigh - c.shin
    stance = [P[stance_frames(P[:, k, :], stance_fraction), k, :] for k in range(P.shape[1])]
    pts = np.concatenate(stance) if stance else np.zeros((0, 3))
    if len(pts) < 6:
        raise CalibrationError(f"world_from_feet: only {len(pts)} stance foot positions (need at least 6)")
    def fit(p):
        centre = p.mean(axis=0)
        _, sv, vt = np.linalg.svd(p - centre, full_matrices=False)
        return centre, sv, vt[2]
    c, s, normal = fit(pts)
    # One pass of outlier rejection: a swing frame slow enough to pass as stance is off the plane.
    dist = (pts - c) @ normal
    mad = np.median(np.abs(dist - np.median(dist)))
    keep = np.abs(dist - np.median(dist)) <= max(3.0 * 1.4826 * mad, 2e-3)
    if 6 <= keep.sum() < len(pts):
        pts = pts[keep]
        c, s, normal = fit(pts)
    if s[1] < 1e-3 * max(s[0], 1e-12) or s[1] < 1e-4:
        raise CalibrationError("world_from_feet: the stance foot positions lie on a line; the floor plane is undetermined")
    if np.dot(-c, normal) < 0:
        normal = -normal
    if forward_camera is None:
        # Frames with every foot seen, so a foot dropping out does not shift the mean sideways.
        mean_foot = P.mean(axis=1)
        ok = np.all(np.isfinite(mean_foot), axis=1)
        if ok.sum() < 2:
            raise CalibrationError("world_from_feet: fewer than 2 frames with a foot seen: no direction of travel")
        t = np.nonzero(ok)[0].astype(np.float64)
        m = mean_foot[ok]
        tc = t - t.mean()
        velocity = (tc[:, None] * (m - m.mean(axis=0))).sum(axis=0) / np.sum(tc ** 2)
        horizontal = velocity - np.dot(velocity, normal) * normal
        travel = np.linalg.norm(horizontal) * (t[-1] - t[0])
        if travel < min_travel_m:
            raise CalibrationError(f"world_from_feet: the feet travel only {travel:.2f} m (< {min_travel_m} m): "
                                   "no direction of travel for +Z; pass forward_camera")
        forward = horizontal
    else:
        forward = np.asarray(forward_camera, dtype=np.float64).reshape(3)
    origin = c - stance_height * normal
    return _world_from_floor_frame(normal, forward, origin)


# ---- one stereo pair of marker images -------------------------------------------------------

# Why an effector of a pair is invalid, in the order they are checked.
INVALID_REASONS = ("not_in_left", "not_in_right", "off_epipolar", "reprojection")


class PairTriangulation(NamedTuple):
    """One pair's markers: world positions (5, 3) (NaN when invalid), valid (5,), confidence (5,),
    pixel centres and found flags per view, reprojection error (5,) px (NaN unless seen in both),
    epipolar distance (5,) px, and the invalid reason per effector (index into INVALID_REASONS, -1: valid)."""

    positions: np.ndarray
    valid: np.ndarray
    confidence: np.ndarray
    left_px: np.ndarray
    right_px: np.ndarray
    found_left: np.ndarray
    found_right: np.ndarray
    reprojection_error: np.ndarray
    epipolar_px: np.ndarray
    reason: np.ndarray


def triangulate_pair(calibration: CameraGroup, detectors, left: np.ndarray, right: np.ndarray,
                     max_reprojection_px: float, max_epipolar_px: float) -> PairTriangulation:
    """Detect the five markers in both images (one detector per camera) and triangulate them with
    the pair's calibration (the group's triangulation, none of its views dropped; the reprojection
    error is the mean of both views')."""
    (cl, fl, kl), (cr, fr, kr) = detectors[0].detect(left), detectors[1].detect(right)
    both = fl & fr
    ml = np.where(both[:, None], cl, np.nan)
    mr = np.where(both[:, None], cr, np.nan)
    fit = calibration.triangulate(np.stack([ml, mr]), max_reprojection_px=np.inf)
    pts, err = fit.points, fit.mean_error()
    epi = calibration.epipolar_distance(ml, mr)
    off_line = both & ~(epi <= max_epipolar_px)
    bad_fit = both & ~off_line & ~(err <= max_reprojection_px)    # NaN error (behind a camera) too
    valid = both & ~off_line & ~bad_fit & np.isfinite(pts).all(axis=1)
    reason = np.select([~fl, ~fr, off_line, bad_fit | ~valid], [0, 1, 2, 3], -1)
    pts = np.where(valid[:, None], pts, np.nan)
    conf = np.where(valid, np.minimum(kl, kr), 0.0).astype(np.float32)
    return PairTriangulation(pts, valid, conf, cl, cr, fl, fr, np.where(both, err, np.nan), epi, reason)


class PairTally:
    """What a stream of marker pairs was (`add` each PairTriangulation): pairs, effectors valid and
    invalid per INVALID_REASONS reason."""

    def __init__(self):
        self.pairs = 0
        self.valid = np.zeros(5, np.int64)
        self.invalid = np.zeros((len(INVALID_REASONS), 5), np.int64)

    def add(self, r: PairTriangulation) -> None:
        self.pairs += 1
        self.valid += r.valid
        for k in range(len(INVALID_REASONS)):
            self.invalid[k] += r.reason == k

    def counts(self) -> dict:
        """Per effector: pairs valid and invalid by reason ({effector: {"valid": n, reason: n}})."""
        return {e: {"valid": int(self.valid[i]), **{why: int(self.invalid[k, i]) for k, why in enumerate(INVALID_REASONS)}}
                for i, e in enumerate(EFFECTORS)}


def valid_per_effector_text(counts: dict, frames: int) -> str:
    """'Head 118/120 (off_epipolar 2); ...': per effector its frames valid of `frames` and, where
    any, the reasons it was not (`counts` as PairTally.counts or motion.capture.take.TakeTally.counts)."""
    parts = []
    for e, c in counts.items():
        why = ", ".join(f"{k} {v}" for k, v in c.items() if k != "valid" and v)
        parts.append(f"{e} {c['valid']}/{frames}" + (f" ({why})" if why else ""))
    return "; ".join(parts)
