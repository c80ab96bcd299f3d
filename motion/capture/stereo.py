"""The stereo pair: its calibration, triangulation into the world frame and the world's placement.

This module owns `StereoCalibration` — the one object that holds both cameras, their relative pose
and the left-camera -> world transform (``design/CONVENTIONS.md``: +Y up, floor Y = 0, the
character faces +Z) — with its file format (OpenCV FileStorage YAML), triangulation of matched
image points, the epipolar check, stereo calibration over detected board corners, and the two ways
of placing the world: a board lying on the floor, or a floor fitted to the feet of a recording.
Nothing downstream of `StereoCalibration.triangulate` sees a camera frame. Files with more than
two cameras are motion.capture.multiview's (`CameraGroup`, `load_camera_group`); `load_calibration(path,
cameras=(a, b))` picks a pair of them by name.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple, Sequence

import cv2
import numpy as np

from motion.body.model import Character

CALIBRATION_KEYS = ("image_width", "image_height", "K1", "D1", "K2", "D2", "R", "T", "R_world", "t_world", "rms")

# Provisional world when no floor is known: the left camera assumed level, +Y up, and an actor
# facing the camera faces +Z (camera -Z); the origin stays at the left camera (floor unknown).
FACING_CAMERA_ROTATION = np.diag([1.0, -1.0, -1.0])


class CalibrationError(ValueError):
    """A calibration file or calibration input that cannot be used (names the file/field)."""


def _rotation_error(R: np.ndarray) -> float:
    return float(np.abs(R @ R.T - np.eye(3)).max() + abs(np.linalg.det(R) - 1.0))


def _is_camera_matrix(K: np.ndarray) -> bool:
    """fx, fy > 0 and K[2,2] = 1 (K finite, 3x3); shared with motion.capture.multiview.Camera."""
    return K[0, 0] > 0 and K[1, 1] > 0 and K[2, 2] == 1.0


def _is_positive_int(v) -> bool:
    """A whole number > 0 (an int, or a float with no fraction), not a bool."""
    return not isinstance(v, bool) and float(v).is_integer() and v > 0


@dataclass(frozen=True, eq=False)
class StereoCalibration:
    """Both cameras of the pair (OpenCV conventions) and the left camera -> world transform.

    K1, D1 / K2, D2: intrinsics and distortion of the left / right camera. R, T: a point x in the
    left camera frame is R·x + T in the right one (metres). R_world, t_world: left camera frame ->
    world, X = R_world·x + t_world. rms: the calibration's reprojection RMS (px). image_size2: the
    right camera's (width, height) when it differs from the left one's; None: the same.
    """

    image_width: int
    image_height: int
    K1: np.ndarray
    D1: np.ndarray
    K2: np.ndarray
    D2: np.ndarray
    R: np.ndarray
    T: np.ndarray
    R_world: np.ndarray = field(default_factory=lambda: FACING_CAMERA_ROTATION.copy())
    t_world: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rms: float = 0.0
    source: str = field(default="calibration", compare=False)
    image_size2: tuple[int, int] | None = None

    def __post_init__(self):
        src = self.source
        shapes = {"K1": (3, 3), "K2": (3, 3), "R": (3, 3), "R_world": (3, 3)}
        for name in ("K1", "D1", "K2", "D2", "R", "T", "R_world", "t_world"):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if name in ("D1", "D2", "T", "t_world"):
                value = value.reshape(-1)
            if not np.all(np.isfinite(value)):
                raise CalibrationError(f"{src}: key {name!r} has non-finite values")
            if name in shapes and value.shape != shapes[name]:
                raise CalibrationError(f"{src}: key {name!r} must be a 3x3 matrix, got shape {value.shape}")
            if name in ("T", "t_world") and value.shape != (3,):
                raise CalibrationError(f"{src}: key {name!r} must have 3 values, got {value.size}")
            if name in ("D1", "D2") and value.size not in (0, 4, 5, 8, 12, 14):
                raise CalibrationError(f"{src}: key {name!r} must have 4, 5, 8, 12 or 14 coefficients, got {value.size}")
            object.__setattr__(self, name, value)
        for name in ("R", "R_world"):
            if _rotation_error(getattr(self, name)) > 1e-4:
                raise CalibrationError(f"{src}: key {name!r} is not a rotation matrix")
        for name in ("K1", "K2"):
            K = getattr(self, name)
            if not _is_camera_matrix(K):
                raise CalibrationError(f"{src}: key {name!r} is not a camera matrix (fx, fy > 0, K[2,2] = 1)")
        for name in ("image_width", "image_height"):
            v = getattr(self, name)
            if not _is_positive_int(v):
                raise CalibrationError(f"{src}: key {name!r} must be a positive integer, got {v!r}")
            object.__setattr__(self, name, int(v))
        if not np.isfinite(self.rms) or self.rms < 0:
            raise CalibrationError(f"{src}: key 'rms' must be a non-negative number, got {self.rms!r}")
        object.__setattr__(self, "rms", float(self.rms))
        if self.image_size2 is not None:
            size2 = tuple(self.image_size2)
            if len(size2) != 2 or not all(_is_positive_int(v) for v in size2):
                raise CalibrationError(f"{src}: keys 'image_width2', 'image_height2' must be positive integers, "
                                       f"got {self.image_size2!r}")
            size2 = (int(size2[0]), int(size2[1]))
            object.__setattr__(self, "image_size2", None if size2 == (self.image_width, self.image_height) else size2)
        if np.linalg.norm(self.T) == 0:
            raise CalibrationError(f"{src}: key 'T' is zero: the two cameras cannot be at the same place")
        # Derived, cached for the per-frame path.
        object.__setattr__(self, "_P_right", np.hstack([self.R, self.T[:, None]]))

    # ---- geometry -------------------------------------------------------------------------
    @property
    def image_size(self) -> tuple[int, int]:
        return self.image_width, self.image_height

    @property
    def right_image_size(self) -> tuple[int, int]:
        """(width, height) of the right camera's images."""
        return self.image_size2 if self.image_size2 is not None else self.image_size

    @property
    def baseline(self) -> float:
        """Distance between the camera centres (the units of T, metres)."""
        return float(np.linalg.norm(self.T))

    def camera_centres_world(self) -> np.ndarray:
        """(2, 3) world positions of the left and right camera centres."""
        right_in_left = -self.R.T @ self.T
        return np.stack([self.t_world, self.R_world @ right_in_left + self.t_world])

    def with_world(self, R_world: np.ndarray, t_world: np.ndarray) -> "StereoCalibration":
        return dataclasses.replace(self, R_world=np.asarray(R_world, float), t_world=np.asarray(t_world, float))

    def check_image_size(self, width: int, height: int, where: str = "images", camera: int = 1) -> None:
        """A clear error when images of camera 1 (left) or 2 (right) do not have their calibrated size."""
        size = self.image_size if camera == 1 else self.right_image_size
        if (int(width), int(height)) != size:
            which = "" if self.image_size2 is None else f" ({'left' if camera == 1 else 'right'} camera)"
            raise CalibrationError(
                f"image size mismatch: {where} are {width}x{height} px but {self.source} was calibrated "
                f"at {size[0]}x{size[1]} px{which}")

    def fundamental_matrix(self) -> np.ndarray:
        """F with x_right^T F x_left = 0 in (distorted-free) pixel coordinates."""
        t = self.T
        tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
        F = np.linalg.inv(self.K2).T @ tx @ self.R @ np.linalg.inv(self.K1)
        return F / np.linalg.norm(F)

    def undistort(self, pts_left: np.ndarray, pts_right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel points (N, 2) of each camera -> normalised image coordinates (N, 2), NaN kept."""
        return _normalise(pts_left, self.K1, self.D1), _normalise(pts_right, self.K2, self.D2)

    def epipolar_distance(self, pts_left: np.ndarray, pts_right: np.ndarray) -> np.ndarray:
        """(N,) symmetric distance (px, undistorted) of each match to the other's epipolar line.

        A correct match of one marker is near 0; a wrong blob in one view is far off its line.
        """
        nl, nr = self.undistort(pts_left, pts_right)
        return self._epipolar_from_normalised(nl, nr)

    def _epipolar_from_normalised(self, nl: np.ndarray, nr: np.ndarray) -> np.ndarray:
        t = self.T
        tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
        E = tx @ self.R
        hl = np.column_stack([nl, np.ones(len(nl))])
        hr = np.column_stack([nr, np.ones(len(nr))])
        line_r = hl @ E.T          # epipolar lines in the right (normalised) image
        line_l = hr @ E            # and in the left one
        num = np.abs(np.sum(hr * line_r, axis=1))
        # Scale by focal length so the distance reads in pixels of each camera.
        fr = 0.5 * (self.K2[0, 0] + self.K2[1, 1])
        fl = 0.5 * (self.K1[0, 0] + self.K1[1, 1])
        d_r = num / np.hypot(line_r[:, 0], line_r[:, 1]) * fr
        d_l = num / np.hypot(line_l[:, 0], line_l[:, 1]) * fl
        return 0.5 * (d_l + d_r)

    def triangulate_camera(self, pts_left: np.ndarray, pts_right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Matched pixel points (N, 2) -> points in the left camera frame (N, 3) and reprojection error (N,).

        The error is the mean over both views of the distance (px, undistorted) between the
        observed point and the projection of the triangulated point. A row with a NaN in either
        view gives NaN in both outputs.
        """
        nl, nr = self.undistort(pts_left, pts_right)
        return self._triangulate_normalised(nl, nr)

    def _triangulate_normalised(self, nl: np.ndarray, nr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X = np.full((len(nl), 3), np.nan)
        err = np.full(len(nl), np.nan)
        ok = np.isfinite(nl).all(axis=1) & np.isfinite(nr).all(axis=1)
        if not ok.any():
            return X, err
        a, b = nl[ok], nr[ok]
        P2 = self._P_right
        # Linear (DLT) triangulation, batched. Left view P1 = [I | 0] gives the rows
        # (-1, 0, x, 0) and (0, -1, y, 0); the right view x·P2[2] - P2[0], y·P2[2] - P2[1].
        m = len(a)
        A = np.zeros((m, 4, 4))
        A[:, 0, 0] = -1.0
        A[:, 0, 2] = a[:, 0]
        A[:, 1, 1] = -1.0
        A[:, 1, 2] = a[:, 1]
        A[:, 2] = b[:, 0:1] * P2[2] - P2[0]
        A[:, 3] = b[:, 1:2] * P2[2] - P2[1]
        # Inhomogeneous least squares (X, 1): the normal equations of the 4x3 system.
        M = A[:, :, :3]
        Mt = M.transpose(0, 2, 1)
        pts = np.linalg.solve(Mt @ M, -(Mt @ A[:, :, 3:4]))[:, :, 0]
        pr = pts @ self.R.T + self.T
        with np.errstate(divide="ignore", invalid="ignore"):
            el = np.hypot(pts[:, 0] / pts[:, 2] - a[:, 0], pts[:, 1] / pts[:, 2] - a[:, 1]) * self.K1[0, 0]
            er = np.hypot(pr[:, 0] / pr[:, 2] - b[:, 0], pr[:, 1] / pr[:, 2] - b[:, 1]) * self.K2[0, 0]
        e = 0.5 * (el + er)
        # A point behind either camera is no observation of anything real.
        behind = (pts[:, 2] <= 0) | (pr[:, 2] <= 0)
        pts[behind] = np.nan
        e[behind] = np.nan
        X[ok] = pts
        err[ok] = e
        return X, err

    def triangulate(self, pts_left: np.ndarray, pts_right: np.ndarray,
                    max_epipolar_px: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Matched pixel points (N, 2) in both views -> (world points (N, 3), reprojection error px (N,)).

        Points not seen in a view are NaN there and come out NaN (never zero). With
        max_epipolar_px, a match farther than that from its epipolar line is also NaN (a wrong
        blob in one view). Works on a whole clip as well: (T, N, 2) -> (T, N, 3), (T, N).
        """
        pl = np.asarray(pts_left, dtype=np.float64)
        pr = np.asarray(pts_right, dtype=np.float64)
        if pl.shape != pr.shape or pl.shape[-1] != 2:
            raise ValueError(f"triangulate: left {pl.shape} and right {pr.shape} must both be (..., 2) and match")
        lead = pl.shape[:-1]
        nl, nr = self.undistort(pl.reshape(-1, 2), pr.reshape(-1, 2))
        Xc, err = self._triangulate_normalised(nl, nr)
        if max_epipolar_px is not None:
            far = self._epipolar_from_normalised(nl, nr) > max_epipolar_px
            Xc[far] = np.nan
            err[far] = np.nan
        Xw = Xc @ self.R_world.T + self.t_world
        return Xw.reshape(*lead, 3), err.reshape(lead)

    def project(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World points (N, 3) -> pixels in the left and right image (N, 2) each (with distortion),
        and depths (N, 2) along each camera's optical axis (<= 0: behind the camera)."""
        Xw = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
        xl = (Xw - self.t_world) @ self.R_world      # = R_world^T (X - t)
        xr = xl @ self.R.T + self.T
        out = []
        for x, K, D in ((xl, self.K1, self.D1), (xr, self.K2, self.D2)):
            uv = np.full((len(x), 2), np.nan)
            good = np.all(np.isfinite(x), axis=1) & (x[:, 2] > 1e-9)
            if good.any():
                p, _ = cv2.projectPoints(x[good].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
                uv[good] = p.reshape(-1, 2)
            out.append(uv)
        return out[0], out[1], np.column_stack([xl[:, 2], xr[:, 2]])

    # ---- files ----------------------------------------------------------------------------
    def save_calibration(self, path: str | Path) -> None:
        """Write the conventions' calibration YAML (cv2.FileStorage)."""
        path = str(path)
        fs = cv2.FileStorage(path, cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
        if not fs.isOpened():
            raise CalibrationError(f"{path}: cannot open for writing")
        try:
            fs.write("image_width", int(self.image_width))
            fs.write("image_height", int(self.image_height))
            for name in ("K1", "D1", "K2", "D2", "R"):
                fs.write(name, np.asarray(getattr(self, name), dtype=np.float64).reshape(
                    (3, 3) if name in ("K1", "K2", "R") else (1, -1)))
            fs.write("T", self.T.reshape(3, 1))
            fs.write("R_world", self.R_world)
            fs.write("t_world", self.t_world.reshape(3, 1))
            fs.write("rms", float(self.rms))
            if self.image_size2 is not None:
                fs.write("image_width2", int(self.image_size2[0]))
                fs.write("image_height2", int(self.image_size2[1]))
        finally:
            fs.release()


def _normalise(pts: np.ndarray, K: np.ndarray, D: np.ndarray) -> np.ndarray:
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    ok = np.isfinite(pts).all(axis=1)
    if ok.all():
        return cv2.undistortPoints(pts.reshape(-1, 1, 2), K, D).reshape(-1, 2)
    out = np.full(pts.shape, np.nan)
    if ok.any():
        out[ok] = cv2.undistortPoints(pts[ok].reshape(-1, 1, 2), K, D).reshape(-1, 2)
    return out


def load_calibration(path: str | Path, cameras: Sequence[str] | None = None) -> StereoCalibration:
    """Read a calibration YAML; a missing file, unparsable file or missing key is a CalibrationError.

    cameras: two camera names of a file with more (camera_names; motion.capture.multiview.load_camera_group)
    to use as the left and right camera; default cameras 1 and 2.
    """
    if cameras is not None:
        from motion.capture.multiview import load_camera_group   # the N-camera file; imports this module

        if len(cameras) != 2:
            raise CalibrationError(f"{path}: a stereo pair is two cameras, got {list(cameras)}")
        return load_camera_group(path).stereo(cameras[0], cameras[1])
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"{path}: calibration file not found")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except Exception as exc:  # cv2 raises SystemError wrapping cv2.error on a parse error
        cause = exc.__cause__ if exc.__cause__ is not None else exc
        detail = str(cause).strip().splitlines()[-1] if str(cause).strip() else type(cause).__name__
        raise CalibrationError(f"{path}: not an OpenCV FileStorage YAML calibration ({detail})") from None
    if not fs.isOpened():
        raise CalibrationError(f"{path}: cannot be opened as an OpenCV FileStorage YAML calibration")
    try:
        values = {}
        for key in CALIBRATION_KEYS:
            node = fs.getNode(key)
            if node.empty() or node.isNone():
                raise CalibrationError(f"{path}: missing key {key!r} (expected keys {list(CALIBRATION_KEYS)})")
            if key in ("image_width", "image_height", "rms"):
                if not (node.isInt() or node.isReal()):
                    raise CalibrationError(f"{path}: key {key!r} must be a number")
                values[key] = node.real()
            else:
                mat = node.mat() if node.isMap() else None
                if mat is None:
                    raise CalibrationError(f"{path}: key {key!r} must be an opencv-matrix")
                values[key] = mat
        # The right camera's own size (written when it differs; absent in most files).
        w2, h2 = fs.getNode("image_width2"), fs.getNode("image_height2")
        if not (w2.empty() or w2.isNone() or h2.empty() or h2.isNone()):
            if not ((w2.isInt() or w2.isReal()) and (h2.isInt() or h2.isReal())):
                raise CalibrationError(f"{path}: keys 'image_width2', 'image_height2' must be numbers")
            values["image_size2"] = (w2.real(), h2.real())
    finally:
        fs.release()
    return StereoCalibration(source=str(path), **values)


# ---- calibration from board detections ----------------------------------------------------
def calibrate_stereo(object_points: Sequence[np.ndarray], img_points_left: Sequence[np.ndarray],
                     img_points_right: Sequence[np.ndarray], image_size: tuple[int, int],
                     refine_intrinsics: bool = False) -> tuple[StereoCalibration, np.ndarray, float]:
    """Calibrate both cameras and the pair from board views seen by both cameras.

    object_points[i] (M_i, 3) board points (metres), img_points_left/right[i] (M_i, 2) the same
    points in each image. Each camera is calibrated alone first (cv2.calibrateCamera), then the
    pair with those intrinsics fixed (cv2.stereoCalibrateExtended; OpenCV's advice, which stays
    stable with few views) or jointly refined with refine_intrinsics. Returns (calibration with
    the provisional world FACING_CAMERA_ROTATION, per-view RMS (views, 2) px for left/right,
    overall stereo RMS px).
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
    calib = StereoCalibration(image_width=size[0], image_height=size[1], K1=K1, D1=D1, K2=K2, D2=D2,
                              R=Rm, T=T, rms=float(rms), source="calibrate_stereo")
    return calib, np.asarray(per_view, dtype=np.float64).reshape(n, 2), float(rms)


def _rigid_fit(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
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


def world_from_floor_board(calibration: StereoCalibration, object_points: np.ndarray,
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
    pts_c, _ = calibration.triangulate_camera(np.asarray(img_points_left, np.float64).reshape(-1, 2),
                                              np.asarray(img_points_right, np.float64).reshape(-1, 2))
    good = np.all(np.isfinite(pts_c), axis=1)
    if good.sum() < 4:
        raise CalibrationError(f"world_from_floor_board: only {int(good.sum())} board corners triangulated (need 4)")
    R_bc, t_bc, residual = _rigid_fit(obj[good], pts_c[good])   # board -> camera
    normal = R_bc[:, 2]
    centre = R_bc @ obj.mean(axis=0) + t_bc
    if np.dot(-centre, normal) < 0:   # the camera (origin) must be above the floor
        normal = -normal
    origin = centre - board_thickness * normal
    # Horizontal direction from the board to the middle of the two cameras.
    cams = 0.5 * (np.zeros(3) + (-calibration.R.T @ calibration.T))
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
    stance = []
    for k in range(P.shape[1]):
        track = P[:, k, :]
        speed = np.full(len(track), np.nan)
        d = np.linalg.norm(np.diff(track, axis=0), axis=1)
        speed[1:] = d
        speed[:-1] = np.where(np.isfinite(speed[:-1]), np.fmin(speed[:-1], d), d)
        ok = np.isfinite(speed) & np.all(np.isfinite(track), axis=1)
        if ok.sum() < 3:
            continue
        thr = np.quantile(speed[ok], stance_fraction)
        stance.append(track[ok & (speed <= thr)])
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


def save_calibration(calibration: StereoCalibration, path: str | Path) -> None:
    """Write `calibration` to `path` as the conventions' YAML (same as calibration.save_calibration)."""
    calibration.save_calibration(path)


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


def triangulate_pair(calibration, detectors, left: np.ndarray, right: np.ndarray,
                     max_reprojection_px: float, max_epipolar_px: float) -> PairTriangulation:
    """Detect the five markers in both images (one detector per camera) and triangulate them."""
    (cl, fl, kl), (cr, fr, kr) = detectors[0].detect(left), detectors[1].detect(right)
    both = fl & fr
    ml = np.where(both[:, None], cl, np.nan)
    mr = np.where(both[:, None], cr, np.nan)
    pts, err = calibration.triangulate(ml, mr)
    epi = calibration.epipolar_distance(ml, mr)
    off_line = both & ~(epi <= max_epipolar_px)
    bad_fit = both & ~off_line & ~(err <= max_reprojection_px)    # NaN error (behind a camera) too
    valid = both & ~off_line & ~bad_fit & np.isfinite(pts).all(axis=1)
    reason = np.select([~fl, ~fr, off_line, bad_fit | ~valid], [0, 1, 2, 3], -1)
    pts = np.where(valid[:, None], pts, np.nan)
    conf = np.where(valid, np.minimum(kl, kr), 0.0).astype(np.float32)
    return PairTriangulation(pts, valid, conf, cl, cr, fl, fr, np.where(both, err, np.nan), epi, reason)
