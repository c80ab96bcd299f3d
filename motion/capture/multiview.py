"""N calibrated cameras — the project's one camera model — and what is done with all their views.

This module owns `Camera` (one camera: intrinsics, distortion, world -> camera pose, image size),
`CameraGroup` (two or more cameras with names — the model is aniposelib's CameraGroup: one object
owns a calibration and its triangulation; a stereo pair is the group of two), the calibration
file and its checks (`load_camera_group`, `CameraGroup.save`; a node's inputs' cameras `inputs_group`
and what its log says of them, `calibration_text`, `image_size_text`: the conventions' OpenCV
FileStorage YAML — cameras 1 and 2 as K1, D1, K2, D2, R, T, camera 1 placed in the world by
R_world, t_world, cameras 3..N as `K<i>`, `D<i>`, `R<i>`, `T<i>` with `camera_count`,
`camera_names`), confidence-weighted multi-view DLT that drops views whose reprojection
disagrees (`triangulate_views`: the one triangulation, of markers and of keypoints; with three
or more views, also a view off the others' fit: `set_aside_px`; over a take, a point that leaves
its own track fitted again to the views the track chooses: `views_by_track`), the
epipolar distance of two views' matches, the undoing of left/right swaps that markerless
detectors make in single views (`resolve_left_right` on a clip, `LeftRightWindow` frame by frame
over a trailing window), the person's facing from the nose and the head (`facing_from_views`;
how far apart the views' rays to it are, `rays_apart_sine`, says how well a pair fixes it),
triangulated points held to known bone lengths where the views see their depth poorly
(`refine_with_bone_lengths`) and a check of a calibration against the body keypoints it
triangulates (`refine_principal_points`: the constant per-camera image offsets that make three or
more views agree). Pure numpy/OpenCV on arrays, except the file's reader and writer. What is
done with a pair in particular (calibrating it from board views, placing the world, a pair of
marker images) is motion.capture.stereo's.

Frames: every camera's pose is world -> camera (x_cam = R·X + t, OpenCV camera axes), the world
being the conventions' (+Y up, floor Y = 0, metres). In a pair, camera 0 is the left camera.
"""
from __future__ import annotations

import inspect
import os
from dataclasses import dataclass, field, replace
from itertools import combinations, product
from pathlib import Path
from typing import NamedTuple, Sequence

import cv2
import numpy as np

from motion.body.model import facing_from_head  # noqa: F401  (the facing, here since the left/right fix uses it)

# The keys every calibration file has (cameras 1 and 2, the world, the fit's RMS).
CALIBRATION_KEYS = ("image_width", "image_height", "K1", "D1", "K2", "D2", "R", "T", "R_world", "t_world", "rms")

# A two-camera file without camera_names names its cameras so.
DEFAULT_PAIR_NAMES = ("left", "right")

# What a size mismatch between a calibration and its images may be taken to mean (see
# CameraGroup.fit_to_images): the images are a crop of the calibrated sensor anchored at its
# centre, at its top-left corner, or at its bottom-right corner.
CROP_MODES = ("error", "centre", "topleft", "bottomright")


class CalibrationError(ValueError):
    """A calibration file or calibration input that cannot be used (names the file/field)."""


# ---- the checks of a camera's values, for a Camera and for the file's keys -----------------------
# `where` names the camera or the file, `label` the value ("K", "key 'K1'").

def _matrix(where: str, label: str, value, shape: tuple[int, ...]) -> np.ndarray:
    v = np.asarray(value, np.float64)
    if len(shape) == 1:
        v = v.reshape(-1)
    if not np.all(np.isfinite(v)):
        raise CalibrationError(f"{where}: {label} has non-finite values")
    if v.shape != shape:
        raise CalibrationError(f"{where}: {label} must be a 3x3 matrix, got shape {v.shape}" if shape == (3, 3)
                               else f"{where}: {label} must have {shape[0]} values, got {v.size}")
    return v


def _rotation(where: str, label: str, value) -> np.ndarray:
    R = _matrix(where, label, value, (3, 3))
    if np.abs(R @ R.T - np.eye(3)).max() + abs(np.linalg.det(R) - 1.0) > 1e-4:
        raise CalibrationError(f"{where}: {label} is not a rotation matrix")
    return R


def _camera_matrix(where: str, label: str, value) -> np.ndarray:
    K = _matrix(where, label, value, (3, 3))
    if not (K[0, 0] > 0 and K[1, 1] > 0 and K[2, 2] == 1.0):
        raise CalibrationError(f"{where}: {label} is not a camera matrix (fx, fy > 0, K[2,2] = 1)")
    return K


def _distortion(where: str, label: str, value) -> np.ndarray:
    D = np.asarray(value, np.float64).reshape(-1)
    if not np.all(np.isfinite(D)):
        raise CalibrationError(f"{where}: {label} has non-finite values")
    if D.size not in (0, 4, 5, 8, 12, 14):
        raise CalibrationError(f"{where}: {label} must have 4, 5, 8, 12 or 14 coefficients (or none), got {D.size}")
    return D


def _image_size(where: str, label: str, value) -> int:
    """A whole number of pixels > 0 (an int, or a float with no fraction), not a bool."""
    if isinstance(value, bool) or not float(value).is_integer() or not value > 0:
        raise CalibrationError(f"{where}: {label} must be a positive integer, got {value!r}")
    return int(value)


def _normalise(pts: np.ndarray, K: np.ndarray, D: np.ndarray) -> np.ndarray:
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    ok = np.isfinite(pts).all(axis=1)
    if ok.all():
        return cv2.undistortPoints(pts.reshape(-1, 1, 2), K, D).reshape(-1, 2)
    out = np.full(pts.shape, np.nan)
    if ok.any():
        out[ok] = cv2.undistortPoints(pts[ok].reshape(-1, 1, 2), K, D).reshape(-1, 2)
    return out


def _cross_matrix(t: np.ndarray) -> np.ndarray:
    return np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])


@dataclass(frozen=True, eq=False)
class Camera:
    """One camera: K (3, 3), D (distortion, OpenCV order), R, t world -> camera, image size px."""

    name: str
    K: np.ndarray
    D: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int

    def __post_init__(self):
        where = f"camera {self.name!r}"
        object.__setattr__(self, "K", _camera_matrix(where, "K", self.K))
        object.__setattr__(self, "D", _distortion(where, "D", self.D))
        object.__setattr__(self, "R", _rotation(where, "R", self.R))
        object.__setattr__(self, "t", _matrix(where, "t", self.t, (3,)))
        object.__setattr__(self, "width", _image_size(where, "image width", self.width))
        object.__setattr__(self, "height", _image_size(where, "image height", self.height))

    @property
    def size(self) -> tuple[int, int]:
        return self.width, self.height

    @property
    def P(self) -> np.ndarray:
        """(3, 4) world -> normalised image coordinates ([R | t])."""
        return np.hstack([self.R, self.t[:, None]])

    @property
    def focal_length(self) -> float:
        """Mean of fx, fy (px): normalised image distances times this read in pixels."""
        return 0.5 * (self.K[0, 0] + self.K[1, 1])

    def centre(self) -> np.ndarray:
        """The camera centre in the world."""
        return -self.R.T @ self.t

    def normalise(self, px: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) -> undistorted normalised coordinates (..., 2); NaN kept."""
        px = np.asarray(px, np.float64)
        return _normalise(px.reshape(-1, 2), self.K, self.D).reshape(px.shape)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points (..., 3) -> pixels (..., 2) with distortion, and depth (...) (<= 0: behind; NaN pixels)."""
        X = np.asarray(points, np.float64)
        flat = X.reshape(-1, 3)
        xc = flat @ self.R.T + self.t
        uv = np.full((len(flat), 2), np.nan)
        good = np.isfinite(xc).all(axis=1) & (xc[:, 2] > 1e-9)
        if good.any():
            p, _ = cv2.projectPoints(xc[good].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.K, self.D)
            uv[good] = p.reshape(-1, 2)
        return uv.reshape(*X.shape[:-1], 2), xc[:, 2].reshape(X.shape[:-1])

    def cropped(self, left: float, top: float, width: int, height: int) -> "Camera":
        """The same camera seeing only the width x height window whose top-left is (left, top) px."""
        K = self.K.copy()
        K[0, 2] -= left
        K[1, 2] -= top
        return replace(self, K=K, width=width, height=height)


@dataclass(frozen=True, eq=False)
class CameraGroup:
    """Two or more named cameras in one world; `triangulate` / `project` work on all of them."""

    cameras: tuple[Camera, ...]
    rms: float = 0.0
    source: str = field(default="calibration", compare=False)

    def __post_init__(self):
        cams = tuple(self.cameras)
        object.__setattr__(self, "cameras", cams)
        if len(cams) < 2:
            raise CalibrationError(f"{self.source}: a camera group needs at least 2 cameras, got {len(cams)}")
        names = [c.name for c in cams]
        if len(set(names)) != len(names):
            raise CalibrationError(f"{self.source}: camera names repeat: {names}")
        if not (np.isfinite(self.rms) and self.rms >= 0):
            raise CalibrationError(f"{self.source}: rms must be a non-negative number, got {self.rms!r}")
        object.__setattr__(self, "rms", float(self.rms))

    def __len__(self) -> int:
        return len(self.cameras)

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.cameras]

    def index(self, name: str) -> int:
        names = self.names
        if name not in names:
            raise CalibrationError(f"{self.source}: no camera {name!r}; the file has {', '.join(names)}")
        return names.index(name)

    def camera(self, name: str) -> Camera:
        return self.cameras[self.index(name)]

    def _camera_at(self, which: str | int) -> Camera:
        return self.cameras[which if isinstance(which, int) else self.index(which)]

    def subset(self, names: Sequence[str]) -> "CameraGroup":
        """The cameras named, in that order (a CalibrationError names the file and the names it has)."""
        return replace(self, cameras=tuple(self.camera(n) for n in names))

    def with_cameras(self, cameras: Sequence[Camera]) -> "CameraGroup":
        """This group with each camera of the same name as one of `cameras` replaced by it."""
        by_name = {c.name: c for c in cameras}
        return replace(self, cameras=tuple(by_name.get(c.name, c) for c in self.cameras))

    # ---- a pair of the cameras -------------------------------------------------------------
    def stereo(self, first: str | int = 0, second: str | int = 1) -> "CameraGroup":
        """Two of the cameras (by index or name) as a pair, the first one its left camera."""
        return replace(self, cameras=(self._camera_at(first), self._camera_at(second)))

    def relative_pose(self, first: str | int = 0, second: str | int = 1) -> tuple[np.ndarray, np.ndarray]:
        """(R, T) of two cameras: a point x in the first camera's frame is R·x + T in the second's."""
        a, b = self._camera_at(first), self._camera_at(second)
        R = b.R @ a.R.T
        return R, b.t - R @ a.t

    def baseline(self, first: str | int = 0, second: str | int = 1) -> float:
        """Distance between two cameras' centres (world units, metres)."""
        return float(np.linalg.norm(self._camera_at(first).centre() - self._camera_at(second).centre()))

    def centres(self) -> np.ndarray:
        """(V, 3) world positions of the camera centres."""
        return np.stack([c.centre() for c in self.cameras])

    def with_world(self, R_world: np.ndarray, t_world: np.ndarray) -> "CameraGroup":
        """The same cameras in another world, placed by the first camera: a point x in its frame is
        R_world·x + t_world in the new world (the file's R_world, t_world)."""
        Rw, tw = np.asarray(R_world, np.float64), np.asarray(t_world, np.float64).reshape(3)
        first = self.cameras[0]
        # New world -> old world: X_old = A·X + b (through the first camera's frame).
        A = first.R.T @ Rw.T
        b = -first.R.T @ (Rw.T @ tw + first.t)
        return replace(self, cameras=tuple(replace(c, R=c.R @ A, t=c.R @ b + c.t) for c in self.cameras))

    def check_image_size(self, width: int, height: int, where: str = "images", camera: str | int = 0) -> None:
        """A clear error when a camera's images (by index or name; in a pair 0 is the left camera, 1
        the right one) do not have its calibrated size."""
        i = camera if isinstance(camera, int) else self.index(camera)
        cam = self.cameras[i]
        if (int(width), int(height)) != cam.size:
            which = ("left camera", "right camera")[i] if len(self) == 2 else f"camera {cam.name!r}"
            raise CalibrationError(
                f"image size mismatch: {where} are {width}x{height} px but {self.source} was calibrated "
                f"at {cam.width}x{cam.height} px ({which})")

    def epipolar_distance(self, pts_first: np.ndarray, pts_second: np.ndarray, first: str | int = 0,
                          second: str | int = 1) -> np.ndarray:
        """(...) symmetric distance (px, undistorted) of matched pixels (..., 2) of two cameras to each
        other's epipolar line: a correct match of one point is near 0, a wrong one in a view far off."""
        a, b = self._camera_at(first), self._camera_at(second)
        pa, pb = np.asarray(pts_first, np.float64), np.asarray(pts_second, np.float64)
        R, T = self.relative_pose(first, second)
        E = _cross_matrix(T) @ R
        ha = np.concatenate([a.normalise(pa).reshape(-1, 2), np.ones((pa[..., 0].size, 1))], axis=1)
        hb = np.concatenate([b.normalise(pb).reshape(-1, 2), np.ones((pb[..., 0].size, 1))], axis=1)
        line_b = ha @ E.T          # epipolar lines in the second (normalised) image
        line_a = hb @ E            # and in the first one
        num = np.abs(np.sum(hb * line_b, axis=1))
        # Scaled by each camera's focal length, the distance reads in pixels.
        d_b = num / np.hypot(line_b[:, 0], line_b[:, 1]) * b.focal_length
        d_a = num / np.hypot(line_a[:, 0], line_a[:, 1]) * a.focal_length
        return (0.5 * (d_a + d_b)).reshape(pa.shape[:-1])

    # ---- images ----------------------------------------------------------------------------
    def fit_to_images(self, sizes: dict[str, tuple[int, int]], crop: str = "error",
                      where: str = "images") -> tuple["CameraGroup", list[str]]:
        """The group for images of the given sizes {camera name: (width, height)}.

        A camera whose images differ from its calibrated size is an error naming the file, the
        camera and both sizes unless `crop` says what the images are: "centre" (the images are the
        sensor's central window: the principal point moves by half the difference), "topleft"
        (the sensor's top-left window: nothing moves) or "bottomright" (it moves by the whole
        difference). Larger images than calibrated are always an error. Returns the group and one
        note per camera changed, saying what was done.
        """
        if crop not in CROP_MODES:
            raise CalibrationError(f"crop={crop!r}; expected one of {', '.join(CROP_MODES)}")
        cams, notes = [], []
        for cam in self.cameras:
            if cam.name not in sizes:
                cams.append(cam)
                continue
            w, h = (int(v) for v in sizes[cam.name])
            if (w, h) == cam.size:
                cams.append(cam)
                continue
            msg = (f"{self.source}: camera {cam.name!r} was calibrated at {cam.width}x{cam.height} px but its "
                   f"{where} are {w}x{h} px")
            if crop == "error" or w > cam.width or h > cam.height:
                raise CalibrationError(msg + ("; if they are a crop of the sensor, say which window "
                                              "(--crop / crop=topleft, centre or bottomright)" if crop == "error" else
                                              "; images larger than the calibrated sensor cannot be a crop of it"))
            frac = {"centre": 0.5, "topleft": 0.0, "bottomright": 1.0}[crop]
            left, top = frac * (cam.width - w), frac * (cam.height - h)
            cams.append(cam.cropped(left, top, w, h))
            notes.append(msg + f": taken as the {crop} {w}x{h} crop of the sensor (principal point moved by "
                               f"{-left + 0.0:g}, {-top + 0.0:g} px)")
        return replace(self, cameras=tuple(cams)), notes

    # ---- geometry ------------------------------------------------------------------------
    def project(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) -> pixels (V, ..., 2) in every camera (NaN behind a camera)."""
        return np.stack([c.project(points)[0] for c in self.cameras])

    def depths(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) -> (V, ...) their depth along each camera's optical axis (<= 0: behind it)."""
        X = np.asarray(points, np.float64)
        return np.stack([X @ c.R[2] + c.t[2] for c in self.cameras])

    def normalise(self, points_px: np.ndarray) -> np.ndarray:
        """Pixels (V, ..., 2) -> undistorted normalised coordinates (V, ..., 2)."""
        pts = np.asarray(points_px, np.float64)
        self._check_views(pts)
        return np.stack([c.normalise(p) for c, p in zip(self.cameras, pts)])

    def _check_views(self, pts: np.ndarray) -> None:
        if pts.ndim < 2 or pts.shape[0] != len(self) or pts.shape[-1] != 2:
            raise ValueError(f"{self.source}: expected points of shape ({len(self)} views, ..., 2), got {pts.shape}")

    def triangulate(self, points_px: np.ndarray, confidence: np.ndarray | None = None,
                    max_reprojection_px: float = 20.0, min_views: int = 2,
                    min_confidence: float = 0.0, set_aside_px=None) -> "MultiViewPoints":
        """Pixels (V, ..., 2) (NaN: not seen) and confidence (V, ...) -> world points; see triangulate_views
        (set_aside_px: three or more views, None: not used)."""
        pts = np.asarray(points_px, np.float64)
        self._check_views(pts)
        return triangulate_views(self.normalise(pts), self.projections(), self.focal_lengths(), confidence,
                                 max_reprojection_px, min_views, min_confidence, set_aside_px)

    def projections(self) -> np.ndarray:
        """(V, 3, 4) world -> normalised coordinates of every camera."""
        return np.stack([c.P for c in self.cameras])

    def focal_lengths(self) -> np.ndarray:
        """(V,) focal length px (mean of fx, fy): normalised distances times this read in pixels."""
        return np.array([c.focal_length for c in self.cameras])

    # ---- files -----------------------------------------------------------------------------
    def file_values(self) -> dict:
        """The calibration file's keys and their values, in the file's order (what `save` writes):
        cameras 1 and 2 as the pair's keys, 3..N as K<i>, D<i>, R<i>, T<i> (from camera 1's frame).

        A pair named "left", "right" (the file's default names) has no camera_count and
        camera_names: the two-camera file as it always was.
        """
        first, second = self.cameras[:2]
        R, T = self.relative_pose(0, 1)
        values = {"image_width": first.width, "image_height": first.height, "K1": first.K, "D1": first.D.reshape(1, -1),
                  "K2": second.K, "D2": second.D.reshape(1, -1), "R": R, "T": T.reshape(3, 1),
                  "R_world": first.R.T, "t_world": first.centre().reshape(3, 1), "rms": float(self.rms)}
        if self.names != list(DEFAULT_PAIR_NAMES):
            values["camera_count"] = len(self)
            values["camera_names"] = self.names
        for i, cam in enumerate(self.cameras[1:], start=2):
            if i >= 3:
                R, T = self.relative_pose(0, i - 1)
                values.update({f"K{i}": cam.K, f"D{i}": cam.D.reshape(1, -1), f"R{i}": R, f"T{i}": T.reshape(3, 1)})
            if cam.size != first.size:
                # Camera 2's own size too (an addition to the conventions' i = 3..N).
                values[f"image_width{i}"], values[f"image_height{i}"] = cam.width, cam.height
        return values

    def save_whole(self, path: str | Path) -> Path:
        """`save` to a file beside `path` (its folder made), then renamed onto it: a reader sees the
        whole file or none (a triangulate node reading it while a capture writes it). Returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        self.save(tmp)
        os.replace(tmp, path)
        return path

    def save(self, path: str | Path) -> None:
        """Write the conventions' calibration YAML (cv2.FileStorage) of `file_values`."""
        path = str(path)
        fs = cv2.FileStorage(path, cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
        if not fs.isOpened():
            raise CalibrationError(f"{path}: cannot open for writing")
        try:
            for key, value in self.file_values().items():
                if isinstance(value, list):
                    fs.startWriteStruct(key, cv2.FileNode_SEQ)
                    for item in value:
                        fs.write("", item)
                    fs.endWriteStruct()
                else:
                    fs.write(key, value)
        finally:
            fs.release()


def load_camera_group(path: str | Path, cameras: Sequence[str] | None = None) -> CameraGroup:
    """Read the conventions' calibration YAML with any number of cameras (2 when it has no camera_count).

    Cameras are named by `camera_names` (default "left", "right" for a two-camera file, "cam<i>"
    beyond); `cameras`: the names of those to keep, in that order (default all). A missing file,
    an unparsable one, a missing key or a value that cannot be a camera's is a CalibrationError
    naming the file and the key.
    """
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
    where = str(path)

    def missing(key):
        return (f"{path}: missing key {key!r} (expected keys {list(CALIBRATION_KEYS)})" if key in CALIBRATION_KEYS
                else f"{path}: missing key {key!r} (camera_count says there is such a camera)")

    try:
        def number(key, default=None):
            node = fs.getNode(key)
            if node.empty() or node.isNone():
                if default is None:
                    raise CalibrationError(missing(key))
                return default
            if not (node.isInt() or node.isReal()):
                raise CalibrationError(f"{path}: key {key!r} must be a number")
            return node.real()

        def matrix(key):
            node = fs.getNode(key)
            if node.empty() or node.isNone():
                raise CalibrationError(missing(key))
            mat = node.mat() if node.isMap() else None
            if mat is None:
                raise CalibrationError(f"{path}: key {key!r} must be an opencv-matrix")
            return np.asarray(mat, np.float64)

        raw = {key: number(key) if key in ("image_width", "image_height", "rms") else matrix(key)
               for key in CALIBRATION_KEYS}
        R = _rotation(where, "key 'R'", raw["R"])
        T = _matrix(where, "key 'T'", raw["T"], (3,))
        R_world = _rotation(where, "key 'R_world'", raw["R_world"])
        t_world = _matrix(where, "key 't_world'", raw["t_world"], (3,))
        if np.linalg.norm(T) == 0:
            raise CalibrationError(f"{path}: key 'T' is zero: the two cameras cannot be at the same place")
        if not (np.isfinite(raw["rms"]) and raw["rms"] >= 0):
            raise CalibrationError(f"{path}: key 'rms' must be a non-negative number, got {raw['rms']!r}")

        count = number("camera_count", 2)
        if not float(count).is_integer() or count < 2:
            raise CalibrationError(f"{path}: key 'camera_count' must be an integer >= 2, got {count!r}")
        count = int(count)
        names_node = fs.getNode("camera_names")
        if names_node.empty() or names_node.isNone():
            names = list(DEFAULT_PAIR_NAMES) if count == 2 else [f"cam{i}" for i in range(1, count + 1)]
        else:
            if not names_node.isSeq():
                raise CalibrationError(f"{path}: key 'camera_names' must be a list of names")
            names = [names_node.at(i).string() for i in range(names_node.size())]
            if len(names) != count or not all(names):
                raise CalibrationError(f"{path}: key 'camera_names' has {len(names)} names ({names}) "
                                       f"but camera_count is {count}")

        # Camera 1's world -> camera pose from its placement; camera i's (R<i>, T<i>) are from camera 1's frame.
        R1 = R_world.T
        t1 = -R1 @ t_world
        size = (_image_size(where, "key 'image_width'", raw["image_width"]),
                _image_size(where, "key 'image_height'", raw["image_height"]))
        cams = []
        for i in range(1, count + 1):
            K, D = (raw[f"K{i}"], raw[f"D{i}"]) if i <= 2 else (matrix(f"K{i}"), matrix(f"D{i}"))
            Ri, Ti = (np.eye(3), np.zeros(3)) if i == 1 else (R, T) if i == 2 else \
                (_rotation(where, f"key 'R{i}'", matrix(f"R{i}")), _matrix(where, f"key 'T{i}'", matrix(f"T{i}"), (3,)))
            w = size[0] if i == 1 else _image_size(where, f"key 'image_width{i}'", number(f"image_width{i}", size[0]))
            h = size[1] if i == 1 else _image_size(where, f"key 'image_height{i}'", number(f"image_height{i}", size[1]))
            cams.append(Camera(names[i - 1], _camera_matrix(where, f"key 'K{i}'", K), _distortion(where, f"key 'D{i}'", D),
                               Ri @ R1, Ri @ t1 + Ti, w, h))
    finally:
        fs.release()
    group = CameraGroup(tuple(cams), rms=raw["rms"], source=str(path))
    return group if cameras is None else group.subset(cameras)


def inputs_group(group: CameraGroup, inputs: Sequence[str], names: Sequence[str | int] = ()) -> CameraGroup:
    """The cameras of a node's camera `inputs` in their order: `inputs` left and right, the pair of
    the cameras `names` (two names or indices; empty: the first two); else the cameras `names`
    (empty: the inputs' own names)."""
    if tuple(inputs) == ("left", "right"):
        return group.stereo(*(names or (0, 1)))
    return group.subset(names or inputs)


def image_size_text(source: str, side: str, name: str, got, calibrated, calibration: str) -> str:
    """The error of a camera's first frame (`source`, input `side`, calibrated as camera `name`) whose
    size `got` (width, height) px is not the calibrated one's in the file `calibration`: what to do."""
    return (f"{source} ({side} camera, calibrated as {name}): the image is {got[0]}x{got[1]} px but "
            f"{calibration} was calibrated for {name} at {calibrated[0]}x{calibrated[1]} px; "
            "no frame can be triangulated (import the calibration with --image-size or --video "
            "NAME=FILE, python -m tools.calibrate import)")


def calibration_text(path: str, group: CameraGroup) -> str:
    """The log's line of a calibration read: its cameras, first camera's size, baseline, RMS."""
    return (f"calibration {path} ({', '.join(group.names)}): {group.cameras[0].width}x{group.cameras[0].height} "
            f"px, baseline {group.baseline():.3f} m, rms "
            f"{f'{group.rms:.3f} px' if group.rms > 0 else 'unknown (not measured: an imported calibration)'}")


# ---- multi-view triangulation ------------------------------------------------------------------

class MultiViewPoints(NamedTuple):
    """Triangulated points: world positions (..., 3) (NaN unless `valid`), valid (...), per view
    (V, ...): reprojection error px against the final point (NaN where not seen or not valid),
    `used` (in the final fit) and `dropped` (seen, but its reprojection disagreed and it was left out)."""

    points: np.ndarray
    valid: np.ndarray
    errors: np.ndarray
    used: np.ndarray
    dropped: np.ndarray

    def dropped_per_view(self) -> np.ndarray:
        """(V,) how many observations of each view were dropped."""
        return self.dropped.reshape(len(self.dropped), -1).sum(axis=1)

    def mean_error(self) -> np.ndarray:
        """(...) each point's reprojection error px averaged over the views it was fitted to (NaN unless valid)."""
        fitted = np.isfinite(self.errors) & self.used
        n = fitted.sum(axis=0)
        total = np.where(fitted, self.errors, 0.0).sum(axis=0)
        return np.where(n > 0, total / np.maximum(n, 1), np.nan)


def _dlt(norm: np.ndarray, P: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Weighted homogeneous DLT: norm (V, N, 2), P (V, 3, 4), weights (V, N) (0: unused) -> (N, 3)."""
    V, N = w.shape
    x = np.nan_to_num(norm)
    rows = np.empty((N, 2 * V, 4))
    # Each view gives x·P[2] - P[0] and y·P[2] - P[1], scaled by its weight.
    rows[:, 0::2] = (x[..., 0:1] * P[:, None, 2] - P[:, None, 0]).transpose(1, 0, 2) * w.T[..., None]
    rows[:, 1::2] = (x[..., 1:2] * P[:, None, 2] - P[:, None, 1]).transpose(1, 0, 2) * w.T[..., None]
    out = np.full((N, 3), np.nan)
    enough = (w > 0).sum(axis=0) >= 2
    if enough.any():
        _, _, vt = np.linalg.svd(rows[enough])
        h = vt[:, -1]
        with np.errstate(divide="ignore", invalid="ignore"):
            out[enough] = h[:, :3] / h[:, 3:4]
    return out


def _view_errors(X: np.ndarray, norm: np.ndarray, P: np.ndarray, focal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reprojection error px (V, N) (undistorted, normalised distance times focal) and depth (V, N)."""
    xc = np.einsum("vij,nj->vni", P[:, :, :3], X) + P[:, None, :, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        proj = xc[..., :2] / xc[..., 2:3]
    err = np.linalg.norm(proj - norm, axis=-1) * focal[:, None]
    return err, xc[..., 2]


# triangulate_views' set-aside: a left-out view's fit off by more than max_reprojection_px ranks
# after every one within it (an MSAC cost is at most the views' confidences summed: V)
_OFF_FIT = 1e6


def triangulate_views(normalised: np.ndarray, projections: np.ndarray, focal: np.ndarray,
                      confidence: np.ndarray | None = None, max_reprojection_px: float = 20.0,
                      min_views: int = 2, min_confidence: float = 0.0, set_aside_px=None) -> MultiViewPoints:
    """Confidence-weighted multi-view DLT that drops the views that disagree.

    normalised (V, ..., 2): undistorted normalised image points (NaN: not seen); projections
    (V, 3, 4) world -> normalised; focal (V,) px; confidence (V, ...) (default 1; a view is used
    where its confidence is > min_confidence). Every seen view is triangulated together, rows
    weighted by confidence; while the worst view's reprojection error exceeds max_reprojection_px
    and more than min_views remain, the view whose removal leaves the smallest worst error is
    dropped. A point still off by more than that, seen by fewer than min_views, or behind a used
    camera is invalid (NaN), never zero.

    set_aside_px (a number or (V,): each view's; three or more views): a view is dropped, too, where
    its error against the fit of the views left (it left out) exceeds its set_aside_px, the view to
    leave out being the one whose leaving leaves the fit every view agrees with best (each view's
    error capped at its set_aside_px, squared, weighted by its confidence: MSAC). None: only by
    max_reprojection_px, as above (a pair is never dropped from, either way).
    """
    norm = np.asarray(normalised, np.float64)
    P = np.asarray(projections, np.float64)
    focal = np.asarray(focal, np.float64).reshape(-1)
    V = norm.shape[0]
    if norm.shape[-1] != 2 or P.shape != (V, 3, 4) or focal.shape != (V,):
        raise ValueError(f"triangulate_views: points {norm.shape}, projections {P.shape} and focal {focal.shape} "
                         f"must be (V, ..., 2), (V, 3, 4), (V,)")
    if min_views < 2:
        raise ValueError(f"triangulate_views: min_views must be >= 2, got {min_views}")
    lead = norm.shape[1:-1]
    n2 = norm.reshape(V, -1, 2)
    N = n2.shape[1]
    if confidence is None:
        conf = np.ones((V, N))
    else:
        conf = np.asarray(confidence, np.float64)
        if conf.shape != (V, *lead):
            raise ValueError(f"triangulate_views: confidence {conf.shape} must be {(V, *lead)}")
        conf = np.nan_to_num(conf.reshape(V, N), nan=0.0)
    seen = np.isfinite(n2).all(axis=-1) & (conf > min_confidence)
    w = np.where(seen, np.maximum(conf, 1e-6), 0.0)
    X = _dlt(n2, P, w)
    err, depth = _view_errors(X, n2, P, focal)
    used = seen.copy()
    # set_aside_px: a view also goes when its error against the others' fit (it left out) exceeds it
    # (3 or more views): a wrong keypoint shares its error with the right ones in a fit of all of
    # them, so that none is off by much; against the others alone it stands out.
    loo = set_aside_px is not None
    if loo:
        aside_px = np.broadcast_to(np.asarray(set_aside_px, np.float64).reshape(-1, 1), (V, 1))  # each view's
    open_ = np.ones(X.shape[0], bool)
    for _ in range(max(0, V - min_views)):
        worst = np.where(used, err, -np.inf).max(axis=0)
        todo = open_ & (used.sum(axis=0) > min_views) & ((worst > max_reprojection_px) | loo)
        if not todo.any():
            break
        idx = np.nonzero(todo)[0]
        best_err = np.full(len(idx), np.inf)
        best_v = np.full(len(idx), -1)
        best_X = np.full((len(idx), 3), np.nan)
        best_out = np.full(len(idx), np.nan)       # the left-out view's own error against the others' fit
        for v in range(V):
            cand = used[v, idx]
            if not cand.any():
                continue
            wv = w[:, idx][:, cand] * used[:, idx][:, cand]
            wv[v] = 0.0
            Xv = _dlt(n2[:, idx][:, cand], P, wv)
            ev, _ = _view_errors(Xv, n2[:, idx][:, cand], P, focal)
            m = np.where(wv > 0, ev, -np.inf).max(axis=0)
            m = np.where(np.isfinite(m), m, np.inf)
            if loo:
                # which view to leave out: the fit of the rest that every kept view, the left-out one
                # included, agrees with best, each view's error capped at set_aside_px and weighted
                # by its confidence (MSAC): two views that happen to agree with each other along
                # their epipolar line do not outvote a third, surer one
                wu = w[:, idx][:, cand] * used[:, idx][:, cand]
                capped = np.minimum(np.where(np.isfinite(ev), ev, np.inf) / aside_px, 1.0) ** 2
                cost = (wu * np.where(wu > 0, capped, 0.0)).sum(axis=0)
                # a fit of the rest within max_reprojection_px before any that is not (it would lose the point)
                m = np.where(m <= max_reprojection_px, cost, np.where(np.isfinite(m), _OFF_FIT + m, np.inf))
            sel = np.nonzero(cand)[0]
            better = m < best_err[sel]
            best_err[sel[better]] = m[better]
            best_v[sel[better]] = v
            best_X[sel[better]] = Xv[better]
            best_out[sel[better]] = ev[v][better]
        ok = best_v >= 0
        if loo:
            ok &= (worst[idx] > max_reprojection_px) | (best_out > aside_px[np.maximum(best_v, 0), 0])
            open_[idx[~ok]] = False
        used[best_v[ok], idx[ok]] = False
        X[idx[ok]] = best_X[ok]
        e2, d2 = _view_errors(X[idx], n2[:, idx], P, focal)
        err[:, idx], depth[:, idx] = e2, d2
    worst = np.where(used, err, -np.inf).max(axis=0)
    behind = (used & ~(depth > 0)).any(axis=0)
    valid = (used.sum(axis=0) >= min_views) & (worst <= max_reprojection_px) & ~behind & np.isfinite(X).all(axis=1)
    dropped = seen & ~used & valid[None]
    used &= valid[None]
    X[~valid] = np.nan
    errors = np.where(seen & valid[None], err, np.nan)
    return MultiViewPoints(X.reshape(*lead, 3), valid.reshape(lead), errors.reshape(V, *lead),
                           used.reshape(V, *lead), dropped.reshape(V, *lead))


# refine_with_bone_lengths solves a problem of at most this many unknowns with a dense Jacobian.
DENSE_BONE_UNKNOWNS = 120


def refine_with_bone_lengths(group: "CameraGroup", points_px: np.ndarray, confidence: np.ndarray | None,
                             points: np.ndarray, bones: Sequence[tuple[int, int]], lengths: np.ndarray,
                             used: np.ndarray | None = None, reprojection_px: float = 10.0,
                             length_sigma=0.03) -> np.ndarray:
    """Triangulated points moved to agree with known bone lengths as well as with their views.

    points_px (V, T, J, 2) (NaN: not seen), confidence (V, T, J) (default 1), points (T, J, 3) their
    triangulation (NaN: not triangulated — left out and left NaN), bones: (a, b) index pairs into
    J, lengths (B,) m (NaN: that bone unused), used (V, T, J): the observations the triangulation
    kept (default: every seen one). Each frame's points minimise, robustly (soft L1, so one bad
    keypoint cannot drag a limb), every used observation's reprojection error in units of
    `reprojection_px` weighted by sqrt(confidence), plus each bone's length error (both ends
    triangulated) in units of `length_sigma` m (one for every bone, or (B,): each bone's). Where two
    views' rays are near parallel (cameras facing each other) the depth along them costs the views
    little, and the bones decide it.
    Only points in a bone and seen by two views or more move; other known points hold the bones
    they end. Returns (T, J, 3): the refined points, the others as given (NaN where `points` is).
    Frames are independent, so a clip, a window or one frame (T = 1) are the same call.
    """
    from scipy.optimize import least_squares
    from scipy.sparse import coo_matrix

    pts = np.asarray(points_px, np.float64)
    V, T, J = pts.shape[:3]
    X0 = np.asarray(points, np.float64)
    if X0.shape != (T, J, 3) or pts.shape != (V, T, J, 2) or V != len(group):
        raise ValueError(f"refine_with_bone_lengths: points_px {pts.shape} and points {X0.shape} must be "
                         f"({len(group)}, T, J, 2) and (T, J, 3)")
    lengths = np.asarray(lengths, np.float64).reshape(-1)
    if len(lengths) != len(bones):
        raise ValueError(f"refine_with_bone_lengths: {len(bones)} bones but {len(lengths)} lengths")
    conf = np.ones((V, T, J)) if confidence is None else np.nan_to_num(np.asarray(confidence, np.float64))
    norm = group.normalise(pts)
    known = np.isfinite(X0).all(-1)                                          # (T, J)
    obs = np.isfinite(norm).all(-1) & (conf > 0) & known[None]
    if used is not None:
        obs &= np.asarray(used, bool)
    in_bone = np.isin(np.arange(J), np.asarray(bones, int).reshape(-1))
    # Free: in a bone and seen by two views or more; other known points hold the bones they end.
    free = known & in_bone[None] & (obs.sum(axis=0) >= 2)
    a_end, b_end = (np.array([bone[k] for bone in bones], int) for k in (0, 1))
    sigma = np.broadcast_to(np.asarray(length_sigma, np.float64), lengths.shape)
    # A bone counts in a frame where its length is known, both ends are known and one of them moves.
    counts = np.isfinite(lengths)[None] & known[:, a_end] & known[:, b_end] & (free[:, a_end] | free[:, b_end])
    bt, bi = np.nonzero(counts)                                            # (frame, bone) of each bone term
    out = X0.copy()
    if not len(bt):
        return out
    flat = np.flatnonzero(free.ravel())                                    # the moving points, as t * J + j
    obs &= free[None]
    ov, ot, oj = np.nonzero(obs)
    P, focal = group.projections(), group.focal_lengths()
    w = np.sqrt(conf[ov, ot, oj]) * focal[ov] / reprojection_px
    io, ia, ib = ot * J + oj, bt * J + a_end[bi], bt * J + b_end[bi]

    R_obs, t_obs, seen_obs = P[ov, :, :3], P[ov, :, 3], norm[ov, ot, oj]

    def residuals(x):
        X = X0.reshape(-1, 3).copy()
        X[flat] = x.reshape(-1, 3)
        xc = np.einsum("nij,nj->ni", R_obs, X[io]) + t_obs
        r_obs = ((xc[:, :2] / xc[:, 2:3] - seen_obs) * w[:, None]).ravel()
        r_bone = (np.linalg.norm(X[ia] - X[ib], axis=-1) - lengths[bi]) / sigma[bi]
        return np.concatenate([r_obs, r_bone])

    # The Jacobian, analytic: an observation's row is its projection's derivative at its own point,
    # a bone's the unit vector between its ends at each moving end. rows/cols: its one pattern
    # (dense for a few frames, sparse for many); jacobian() fills the values in that order.
    var = np.full(T * J, -1)
    var[flat] = np.arange(len(flat))
    k, n_obs = np.arange(3), 2 * len(ov)
    moving_a, moving_b = var[ia] >= 0, var[ib] >= 0
    rows = np.concatenate([np.repeat(np.arange(n_obs), 3), np.repeat(n_obs + np.flatnonzero(moving_a), 3),
                           np.repeat(n_obs + np.flatnonzero(moving_b), 3)])
    cols = np.concatenate([(3 * np.repeat(var[io], 2)[:, None] + k).ravel(), (3 * var[ia[moving_a]][:, None] + k).ravel(),
                           (3 * var[ib[moving_b]][:, None] + k).ravel()])
    shape = (n_obs + len(bt), 3 * len(flat))

    def jacobian(x):
        X = X0.reshape(-1, 3).copy()
        X[flat] = x.reshape(-1, 3)
        xc = np.einsum("nij,nj->ni", R_obs, X[io]) + t_obs
        uv = xc[:, :2] / xc[:, 2:3]
        # d(x/z)/dX = (R_x - (x/z) R_z) / z, likewise y; times the observation's weight.
        d_obs = (R_obs[:, :2] - uv[:, :, None] * R_obs[:, 2:3]) * (w / xc[:, 2])[:, None, None]
        diff = X[ia] - X[ib]
        dist = np.linalg.norm(diff, axis=-1, keepdims=True)
        unit = np.divide(diff, dist, out=np.zeros_like(diff), where=dist > 0) / sigma[bi, None]
        data = np.concatenate([d_obs.ravel(), unit[moving_a].ravel(), -unit[moving_b].ravel()])
        if dense:
            jac = np.zeros(shape)
            jac[rows, cols] = data
            return jac
        return coo_matrix((data, (rows, cols)), shape=shape).tocsr()

    # A few frames (live: one frame, ~21 unknowns) are solved dense: 3x faster than through the
    # sparse solver (4-8 against 12-25 ms a frame on the demo's pairs), the same points.
    dense = 3 * len(flat) <= DENSE_BONE_UNKNOWNS
    fit = least_squares(residuals, X0.reshape(-1, 3)[flat].ravel(), jac=jacobian,
                        loss="soft_l1", x_scale="jac", method="trf")
    out.reshape(-1, 3)[flat] = fit.x.reshape(-1, 3)
    return out


# ---- left/right confusion ----------------------------------------------------------------------

# Swap groups of the five end-effectors (Head, LeftHand, RightHand, LeftFoot, RightFoot): the hands
# and the feet are swapped independently (a detector often confuses only the legs). The head is
# the ears' midpoint, which a left/right swap does not move.
EFFECTOR_SWAP_GROUPS = (((1, 2),), ((3, 4),))


class LeftRight(NamedTuple):
    """The left/right decision: `points_px` (V, T, J, 2) and `confidence` (V, T, J) with the swaps
    undone; `swapped` (V, T, G): the view's group g was swapped at that frame (input labels were
    wrong); `points` (T, J, 3) the group points triangulated after the fix (NaN where unknown)."""

    points_px: np.ndarray
    confidence: np.ndarray
    swapped: np.ndarray
    points: np.ndarray

    def swaps_per_view(self) -> np.ndarray:
        """(V,) frames where a view had at least one group swapped."""
        return self.swapped.any(axis=2).sum(axis=1)


def _swap(arr: np.ndarray, pairs, mask: np.ndarray) -> np.ndarray:
    """arr (T, J, ...) with each pair's two joints exchanged where mask (T,) is set."""
    mask = np.asarray(mask, bool)
    if not mask.any():
        return arr.copy()
    if mask.all():          # every frame (one state of resolve_left_right): one reindexing
        order = np.arange(arr.shape[1])
        for a, b in pairs:
            order[a], order[b] = b, a
        return arr[:, order]
    out = arr.copy()
    for a, b in pairs:
        out[mask, a], out[mask, b] = arr[mask, b], arr[mask, a]
    return out


def resolve_left_right(group: CameraGroup, points_px: np.ndarray, confidence: np.ndarray | None = None,
                       swap_groups=EFFECTOR_SWAP_GROUPS, facing: np.ndarray | None = None,
                       previous: np.ndarray | None = None, cap_px: float = 40.0,
                       reprojection_weight: float = 0.5, anatomy_weight: float = 0.02,
                       up: Sequence[float] = (0.0, 1.0, 0.0), view_continuity_weight: float = 1.0,
                       previous_px: np.ndarray | None = None, track_max_px: float | None = 20.0,
                       point_weights: np.ndarray | None = None, swap_cost=1e-3) -> LeftRight:
    """Undo left/right swaps of single views, and decide which of the two tracks is the person's left.

    points_px (V, T, J, 2) pixels (NaN: not seen), confidence (V, T, J); swap_groups: per group,
    the (left joint, right joint) index pairs that one swap exchanges (default: hands, feet).
    Works on a whole clip (offline) and on one frame or a short block (live: pass `previous`,
    the (J, 3) world points of the frame before, already resolved, and `previous_px`, the (V, J, 2)
    pixels of the frame before with its swaps undone (`LeftRight.points_px[:, -1]`, NaN where a
    view did not see a point), as the continuity references).

    Per group, every frame has 2^V states (which views are swapped). A state's points are its
    DLT triangulation; the labelling over the clip minimises, solved exactly by Viterbi, a cost
    in metres-equivalent:
    - geometry: reprojection_weight per observation times (min(error, cap_px) / cap_px)^2 — a
      swapped view in three or four disagrees, and so does one of two unless the crossed points
      happen to lie on each other's epipolar lines;
    - continuity: the distance (m, mean over the group's points) they move from the previous
      frame's points (their last known positions across gaps; `previous` before the first frame)
      — what decides when two views' geometry cannot, and the only cue for a swap in every view;
    - view continuity: view_continuity_weight times the mean over the views of how far (m, in the
      image plane at the view's median depth: normalised distance times depth; mean over the
      group's points seen now and within the last VIEW_TRACK_MAX_GAP frames)
      the view's relabelled points move from the previous frame. A detector's swap exchanges two
      image tracks from one frame to the next; following it costs nothing here, ignoring it
      costs the jump. It decides where two views' crossed and uncrossed points both triangulate
      and move plausibly in 3D (feet close together, one view swapping at mid-stance). An
      observation that no labelling fits within `track_max_px` (default: CameraGroup.triangulate's
      own 20 px; a caller passes its triangulation's threshold; None: no check) is a wrong match,
      not a track: left out of its view's track, it cannot make the next frame's right labelling
      look like a jump;
    - anatomy: anatomy_weight times how far (m, up to 0.3) the left points lie on the person's
      right, along up × facing (`facing` (T, 3): the person's horizontal facing direction, e.g.
      `facing_from_head`), which over many frames decides which track is the person's left
      (anatomy_weight (T,): each frame its own, e.g. as good as the facing: resolve_left_right_offline).
    A swapped view costs `swap_cost` (m, per frame and view; default 1 mm; or one per swap group) more,
    so ties keep the detector's labels; a larger one asks a swap to earn its place by that much in every
    frame. point_weights (J,): each
    point's share of every term (the geometry's sum, the motions' and the anatomy's means; default
    1 — e.g. a limb's other keypoints, grouped with its effector, lighter than the effector:
    motion.capture.pose.LIMB_LEFT_RIGHT).
    """
    return _resolve_left_right(group, points_px, confidence, swap_groups, facing, previous, cap_px,
                               reprojection_weight, anatomy_weight, up, view_continuity_weight, previous_px,
                               track_max_px, point_weights, swap_cost)[0]


def _resolve_left_right(group, points_px, confidence, swap_groups, facing, previous, cap_px, reprojection_weight,
                        anatomy_weight, up, view_continuity_weight, previous_px, track_max_px, point_weights,
                        swap_cost, known=None):
    """resolve_left_right, and its per-frame terms (per swap group, `_state_terms` over the T frames):
    known, the terms of the leading frames (a previous call's over the same frames, the same
    options) is taken as it is, the rest computed (LeftRightWindow: each frame's once)."""
    pts = np.asarray(points_px, np.float64)
    V, T, J = pts.shape[:3]
    if pts.shape != (V, T, J, 2) or V != len(group):
        raise ValueError(f"resolve_left_right: expected points ({len(group)} views, T, J, 2), got {pts.shape}")
    conf = np.ones((V, T, J)) if confidence is None else np.nan_to_num(np.asarray(confidence, np.float64))
    if conf.shape != (V, T, J):
        raise ValueError(f"resolve_left_right: confidence {conf.shape} must be {(V, T, J)}")
    norm = group.normalise(pts)
    P, focal = group.projections(), group.focal_lengths()
    up = np.asarray(up, np.float64)
    left_dir = None if facing is None else np.cross(up, np.asarray(facing, np.float64).reshape(T, 3))
    states = np.array(list(product((False, True), repeat=V)), bool)       # (S, V)
    swapped = np.zeros((V, T, len(swap_groups)), bool)
    out_pts, out_conf = pts.copy(), conf.copy()
    world = np.full((T, J, 3), np.nan)
    prev_norm = None
    if previous_px is not None:
        prev_norm = group.normalise(np.asarray(previous_px, np.float64).reshape(V, 1, J, 2))[:, 0]
    terms = []
    costs = np.broadcast_to(np.asarray(swap_cost, np.float64), (len(swap_groups),))
    for g, pairs in enumerate(swap_groups):
        joints = [j for p in pairs for j in p]
        local = [(2 * k, 2 * k + 1) for k in range(len(pairs))]
        sub_n, sub_c = norm[:, :, joints], conf[:, :, joints]
        sub_n = np.where((sub_c > 0)[..., None], sub_n, np.nan)
        jw = np.ones(len(joints)) if point_weights is None else np.asarray(point_weights, np.float64)[joints]
        check_tracks = track_max_px is not None and view_continuity_weight > 0    # only the view tracks use it
        # Each frame's state terms are its own: the frames `known` already holds are not computed again.
        done = 0 if known is None else known[g][1].shape[1]
        aw = np.asarray(anatomy_weight, np.float64)           # one weight, or each frame's (T,)
        new = _state_terms(sub_n[:, done:], sub_c[:, done:], P, focal, states, local, jw,
                           None if left_dir is None else left_dir[done:], check_tracks, cap_px,
                           reprojection_weight, costs[g], aw[done:] if aw.ndim else aw)
        if done:
            new = tuple(np.concatenate([old, fresh], axis=1) for old, fresh in zip(known[g], new))
        terms.append(new)
        Xs, unary, best_err = new
        step = None
        if view_continuity_weight > 0:
            track_n = sub_n
            if check_tracks:
                # seen in one view only (no labelling triangulates it): kept, nothing says it is wrong
                fits = (best_err <= track_max_px) | ~np.isfinite(best_err)
                track_n = np.where(fits[..., None], sub_n, np.nan)
            step = view_continuity_weight * _view_steps(
                track_n, local, Xs, P, None if prev_norm is None else prev_norm[:, joints],
                None if previous is None else np.asarray(previous, np.float64)[joints], jw)
        choice = _viterbi(Xs, unary, None if previous is None else
                          np.asarray(previous, np.float64)[joints], states, step, jw)
        total = states[choice].T                                             # (V, T)
        swapped[:, :, g] = total
        for v in range(V):
            out_pts[v] = _swap(out_pts[v], pairs, total[v])
            out_conf[v] = _swap(out_conf[v], pairs, total[v])
        world[:, joints] = Xs[choice, np.arange(T)]
    return LeftRight(out_pts, out_conf, swapped, world), terms


def _state_terms(sub_n, sub_c, P, focal, states, local, jw, left_dir, check_tracks, cap_px,
                 reprojection_weight, swap_cost, anatomy_weight):
    """resolve_left_right's per-frame terms of one swap group over T frames: every state's points
    Xs (S, T, K, 3), its unary cost (S, T) (geometry, anatomy, swap cost) and the best reprojection
    error px any labelling gives each observation (V, T, K). Frame by frame independent."""
    V, T = sub_n.shape[:2]
    K = sub_n.shape[2]
    Xs, unary = [], []
    best_err = np.full(sub_n.shape[:3], np.inf)          # (V, T, K) px: the best any labelling gives
    for st in states:
        n_s = np.stack([_swap(sub_n[v], local, np.full(T, st[v])) for v in range(V)])
        c_s = np.stack([_swap(sub_c[v], local, np.full(T, st[v])) for v in range(V)])
        w = (np.isfinite(n_s).all(axis=-1) & (c_s > 0)).reshape(V, -1)
        X = _dlt(n_s.reshape(V, -1, 2), P, np.where(w, np.maximum(c_s.reshape(V, -1), 1e-6), 0.0))
        e, _ = _view_errors(X, n_s.reshape(V, -1, 2), P, focal)
        if check_tracks:
            # per observation as detected (one swap exchanges the pair both ways)
            e_det = np.stack([_swap(e.reshape(V, T, -1)[v], local, np.full(T, st[v])) for v in range(V)])
            best_err = np.fmin(best_err, np.where(np.isfinite(e_det), e_det, np.inf))
        e = np.where(w, np.minimum(np.nan_to_num(e, nan=cap_px), cap_px) / cap_px, 0.0) ** 2
        X = X.reshape(T, K, 3)
        u = reprojection_weight * (e.reshape(V, T, -1) * jw).sum(axis=(0, 2)) + swap_cost * st.sum()
        if left_dir is not None:
            with np.errstate(invalid="ignore"):
                side = np.einsum("tkc,tc->tk", X[:, 0::2] - X[:, 1::2], left_dir)
            side = _weighted_mean(side, jw[0::2])
            u = u + np.asarray(anatomy_weight, np.float64) * np.maximum(-np.clip(side, -0.3, 0.3), 0.0)
        Xs.append(X)
        unary.append(u)
    return np.stack(Xs), np.stack(unary), best_err


# Frames a view's last position of a point is kept for the view-track term of resolve_left_right.
VIEW_TRACK_MAX_GAP = 5


def _weighted_mean(d: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Mean of d over its last axis, weighted (K,) and leaving NaN out; 0 where all are NaN."""
    ok = np.isfinite(d)
    w = np.where(ok, 1.0 if weights is None else np.asarray(weights, np.float64), 0.0)
    total = w.sum(-1)
    # d where finite, else 0 (np.nan_to_num's values wherever the weight is not 0, without its cost)
    return np.where(total > 0, (w * np.where(ok, d, 0.0)).sum(-1) / np.where(total > 0, total, 1.0), 0.0)


def _view_steps(norm: np.ndarray, local, X: np.ndarray, P: np.ndarray,
                previous: np.ndarray | None, previous_world: np.ndarray | None = None,
                weights: np.ndarray | None = None) -> np.ndarray:
    """(V, T, 2, 2) cost (m) of view v going from labelling a (0: as detected, 1: swapped) at the
    frame before to labelling b at frame t: the mean image-plane motion of the view's points.

    norm (V, T, K, 2) normalised points of the group (NaN: not seen), local: the index pairs one
    swap exchanges, X (S, T, K, 3) the states' triangulations (for each view's median depth; where
    there are none, the depth of previous_world (K, 3), the points before frame 0; else 1 m),
    previous (V, K, 2) normalised points before frame 0 (as detected there) or None. A point's last
    known position is carried across gaps of up to VIEW_TRACK_MAX_GAP frames (over longer ones the
    hands or feet may have crossed); a point with no position that recent, or unseen now, adds nothing.
    weights (K,): each point's share of the mean (default equal).
    """
    V, T, K = norm.shape[:3]

    def median_depth(pts):
        z = np.einsum("vj,nj->vn", P[:, 2, :3], pts.reshape(-1, 3)) + P[:, 2, 3:4]
        z = np.where(z > 0, z, np.nan)
        ok = np.isfinite(z)
        return np.array([np.median(z[v, ok[v]]) if ok[v].any() else np.nan for v in range(V)])

    depth = median_depth(X)
    if previous_world is not None:
        depth = np.where(np.isfinite(depth), depth, median_depth(np.asarray(previous_world, np.float64)))
    depth = np.where(np.isfinite(depth), depth, 1.0)
    lab = np.stack([norm, np.stack([_swap(norm[v], local, np.ones(T, bool)) for v in range(V)])], axis=2)
    # Last known positions, as detected, before each frame (V, T, K, 2).
    seed = np.full((V, K, 2), np.nan) if previous is None else np.asarray(previous, np.float64)
    last = np.empty_like(norm)
    cur = seed.copy()
    age = np.where(np.isfinite(cur).all(-1), 0, VIEW_TRACK_MAX_GAP + 1)
    for t in range(T):
        last[:, t] = np.where((age <= VIEW_TRACK_MAX_GAP)[..., None], cur, np.nan)
        seen = np.isfinite(norm[:, t]).all(-1)
        cur = np.where(seen[..., None], norm[:, t], cur)
        age = np.where(seen, 0, age + 1)
    last_lab = np.stack([last, np.stack([_swap(last[v], local, np.ones(T, bool)) for v in range(V)])], axis=2)
    # d[v, t, a, b, k]: labelling b now against labelling a before.
    d = np.linalg.norm(lab[:, :, None] - last_lab[:, :, :, None], axis=-1)
    return _weighted_mean(d, weights) * depth[:, None, None, None]


def _viterbi(X: np.ndarray, unary: np.ndarray, previous: np.ndarray | None, states: np.ndarray | None = None,
             step: np.ndarray | None = None, weights: np.ndarray | None = None) -> np.ndarray:
    """(T,) state per frame minimising unary (S, T) plus the points' motion between frames.

    X (S, T, K, 3): each state's points; motion is the mean distance (m) from the previous
    frame's points of the chosen state (weighted by `weights` (K,), default equal), each point's
    last known position carried across gaps. step (V, T, 2, 2) with states (S, V): per view, the cost of its labelling from one frame to
    the next (`_view_steps`), averaged over the views (frame 0: against the labelling as detected).
    """
    S, T = unary.shape
    trans = None
    if step is not None:
        si = states.astype(int)                                             # (S, V)
        V = si.shape[1]
        # trans[t, p, s] = mean over views of step[v, t, state p's bit, state s's bit]
        trans = np.stack([step[v][:, si[:, v]][:, :, si[:, v]] for v in range(V)]).mean(axis=0)
        unary = unary.copy()
        unary[:, 0] += trans[0, 0]          # frame 0 from the previous frame's (resolved) labels

    def moved(refs, cur):
        """(S_prev, S) mean distance of each state's points cur (S, K, 3) from each reference (S_prev, K, 3)."""
        return _weighted_mean(np.linalg.norm(cur[None] - refs[:, None], axis=-1), weights)

    cost = unary[:, 0].copy()
    if previous is not None:
        cost += moved(previous[None], X[:, 0])[0]
        refs = np.where(np.isfinite(X[:, 0]), X[:, 0], previous[None])
    else:
        refs = X[:, 0].copy()
    back = np.zeros((T, S), int)
    every = np.arange(S)
    # All states at once: cand[p, s] is state s now after state p before.
    for t in range(1, T):
        cand = cost[:, None] + moved(refs, X[:, t])
        if trans is not None:
            cand = cand + trans[t]
        p = np.argmin(cand, axis=0)
        back[t] = p
        cost = cand[p, every] + unary[:, t]
        refs = np.where(np.isfinite(X[:, t]), X[:, t], refs[p])
    path = np.zeros(T, int)
    s = int(np.argmin(cost))
    for t in range(T - 1, -1, -1):
        path[t] = s
        s = back[t, s]
    return path


class LeftRightWindow:
    """The left/right fix frame by frame (live), decided over a trailing window of frames.

    Frame by frame with only the previous frame as reference, one wrong first decision (a facing
    read from a back view's guessed nose) is kept by continuity for the rest of the take; over a
    window the anatomy and geometry of many frames outvote it. `push` takes one frame's pixels
    (V, J, 2), confidences (V, J) and facing (3,) (or None), runs resolve_left_right over the last
    `window` frames and returns the LeftRight of the newest frame (T = 1). Options of
    resolve_left_right pass through `resolve_kw`.
    """

    def __init__(self, group: CameraGroup, window: int = 30, **resolve_kw):
        if window < 1:
            raise ValueError(f"LeftRightWindow: window must be >= 1 frame, got {window}")
        self.group, self.window, self.resolve_kw = group, int(window), resolve_kw
        self._px, self._conf, self._facing = [], [], []
        self._terms = None        # _resolve_left_right's per-frame terms of the frames before this push

    def push(self, points_px: np.ndarray, confidence: np.ndarray | None = None,
             facing: np.ndarray | None = None) -> LeftRight:
        px = np.asarray(points_px, np.float64)
        V = len(self.group)
        if px.ndim != 3 or px.shape[0] != V or px.shape[2] != 2:
            raise ValueError(f"LeftRightWindow.push: expected points ({V} views, J, 2), got {px.shape}")
        conf = np.ones(px.shape[:2]) if confidence is None else np.asarray(confidence, np.float64)
        self._px.append(px)
        self._conf.append(conf)
        self._facing.append(np.full(3, np.nan) if facing is None else np.asarray(facing, np.float64).reshape(3))
        dropped = 0
        if len(self._px) > self.window:
            del self._px[0], self._conf[0], self._facing[0]
            dropped = 1
        # resolve_left_right over the window, each frame's state terms computed once (when pushed):
        # the older frames' are the previous push's.
        call = inspect.signature(resolve_left_right).bind(self.group, np.stack(self._px, axis=1),
                                                          np.stack(self._conf, axis=1),
                                                          facing=np.stack(self._facing), **self.resolve_kw)
        call.apply_defaults()
        known = None
        if self._terms is not None:
            known = [tuple(a[:, dropped:] for a in group_terms) for group_terms in self._terms]
        lr, self._terms = _resolve_left_right(**call.arguments, known=known)
        return LeftRight(lr.points_px[:, -1:], lr.confidence[:, -1:], lr.swapped[:, -1:], lr.points[-1:])

    def reset(self) -> None:
        self._px, self._conf, self._facing = [], [], []
        self._terms = None


def facing_from_views(group: CameraGroup, head_px: np.ndarray, head_confidence: np.ndarray | None,
                      nose_px: np.ndarray, nose_confidence: np.ndarray | None = None,
                      max_reprojection_px: float = 20.0) -> np.ndarray:
    """(T, 3) the person's horizontal facing (`facing_from_head`) from the head (the ears' midpoint)
    and the nose seen in the views: head_px, nose_px (V, T, 2) (NaN: not seen), confidences (V, T)
    (the nose's default: 1 where seen), each triangulated on its own."""
    nose = np.asarray(nose_px, np.float64)
    if nose_confidence is None:
        nose_confidence = np.isfinite(nose).all(axis=-1) * 1.0
    nose3 = group.triangulate(nose[:, :, None], np.asarray(nose_confidence)[:, :, None],
                              max_reprojection_px=max_reprojection_px).points[:, 0]
    head3 = group.triangulate(np.asarray(head_px, np.float64)[:, :, None],
                              None if head_confidence is None else np.asarray(head_confidence)[:, :, None],
                              max_reprojection_px=max_reprojection_px).points[:, 0]
    return facing_from_head(nose3, head3)


def rays_apart_sine(group: CameraGroup, point: np.ndarray, seen_px: np.ndarray) -> np.ndarray:
    """(T,) the sine of the widest angle between two views' rays to a point (T, 3) that both see
    (seen_px (V, T, 2), NaN: not seen); 0 where fewer than two views see it or it is unknown. How
    well a pair fixes the point's depth: views facing each other (170-180 degrees apart) see the
    person along one line, and the depth along it — a nose in front of or behind the head — is noise."""
    X = np.asarray(point, np.float64)
    seen = np.isfinite(np.asarray(seen_px, np.float64)).all(-1) & np.isfinite(X).all(-1)[None]   # (V, T)
    with np.errstate(invalid="ignore", divide="ignore"):
        rays = group.centres()[:, None, :] - X[None]
        rays = rays / np.linalg.norm(rays, axis=-1, keepdims=True)
    best = np.zeros(X.shape[0])
    V = len(group)
    for a in range(V):
        for b in range(a + 1, V):
            s = np.linalg.norm(np.cross(rays[a], rays[b]), axis=-1)
            best = np.where(seen[a] & seen[b] & np.isfinite(s), np.maximum(best, s), best)
    return best


def resolve_left_right_offline(group: CameraGroup, points_px: np.ndarray, confidence: np.ndarray | None,
                               nose_px: np.ndarray, nose_confidence: np.ndarray | None = None,
                               anatomy_per_sine: float | None = None, **resolve_kw) -> LeftRight:
    """`resolve_left_right` over a whole clip, the person's facing from the nose and the head.

    points_px (V, T, 5, 2) effectors in the conventions' order (Head first), confidence (V, T, 5),
    nose_px (V, T, 2) (NaN: not seen) and nose_confidence (V, T) (default: 1 where seen). The nose
    and the ears' midpoint do not move when a detector swaps left and right, so their facing
    (`facing_from_head`) decides which track is the person's left. anatomy_per_sine: the anatomy
    term's weight per frame is this times `rays_apart_sine` at the head (the facing is as good as
    the views' depth of the nose against the head: nothing from views facing each other); None:
    resolve_left_right's `anatomy_weight` in every frame.
    """
    head_px = np.asarray(points_px, np.float64)[:, :, 0]
    head_conf = None if confidence is None else np.asarray(confidence)[:, :, 0]
    facing = facing_from_views(group, head_px, head_conf, nose_px, nose_confidence)
    if anatomy_per_sine is not None:
        head = group.triangulate(head_px[:, :, None], None if head_conf is None else head_conf[:, :, None],
                                 max_reprojection_px=20.0).points[:, 0]
        resolve_kw["anatomy_weight"] = anatomy_per_sine * rays_apart_sine(group, head, head_px)
    return resolve_left_right(group, points_px, confidence, facing=facing, **resolve_kw)


class PrincipalPointRefinement(NamedTuple):
    """`group`: the cameras with their principal points moved by `offsets` (V, 2) px; the median
    reprojection error per view (V,) px before and after (all views in every point, none dropped)."""

    group: CameraGroup
    offsets: np.ndarray
    error_before: np.ndarray
    error_after: np.ndarray


def median_reprojection_px(group: CameraGroup, points_px: np.ndarray, confidence: np.ndarray | None = None) -> np.ndarray:
    """(V,) each camera's median reprojection error (px) of the points triangulated from every view
    that sees them (none dropped): how well the views agree on points_px (V, ..., 2)."""
    pts = np.asarray(points_px, np.float64)
    r = group.triangulate(pts, confidence, max_reprojection_px=np.inf)
    e = np.linalg.norm(pts - group.project(r.points), axis=-1).reshape(len(group), -1)
    return np.array([np.nanmedian(e[v]) for v in range(len(group))])


def refine_principal_points(group: CameraGroup, points_px: np.ndarray, confidence: np.ndarray | None = None,
                            iterations: int = 15) -> PrincipalPointRefinement:
    """The constant image offset per camera that best makes its views agree on the points they see.

    points_px (V, ..., 2) (NaN: not seen; labels already fixed, e.g. `LeftRight.points_px`),
    confidence (V, ...). Alternates: triangulate with every view (confidence-weighted, none
    dropped), then move each camera's principal point by the median of its residuals (detected
    minus reprojected). A constant offset in one view is what an error in that camera's pose or
    principal point (or a detector bias of that view) leaves; keypoint noise averages out.
    Offsets that a translation of all the points would explain equally are removed at the end
    (a least-squares 3D shift at the points' median, through each camera's projection Jacobian),
    so what is left is the part the views disagree on. Needs 3 or more views: with two, every
    offset across the epipolar lines is one a 3D shift explains, and along them nothing is seen.
    """
    pts = np.asarray(points_px, np.float64)
    group._check_views(pts)
    V = len(group)
    if V < 3:
        raise ValueError(f"refine_principal_points: needs 3 or more views, got {V}")

    def residuals(g):
        r = g.triangulate(pts, confidence, max_reprojection_px=np.inf)
        proj = g.project(r.points)
        res = (pts - proj).reshape(V, -1, 2)
        return res, r.points

    def shifted(off):
        return replace(group, cameras=tuple(c.cropped(-o[0], -o[1], c.width, c.height)
                                            for c, o in zip(group.cameras, off)))

    before = median_reprojection_px(group, pts, confidence)
    off = np.zeros((V, 2))
    for _ in range(iterations):
        res, X = residuals(shifted(off))
        step = np.array([np.nanmedian(res[v], axis=0) if np.isfinite(res[v]).all(-1).any() else np.zeros(2)
                         for v in range(V)])
        off += np.nan_to_num(step)
    # Remove what a common translation explains: o_v ~ J_v d for one 3D shift d.
    centre = np.nanmedian(np.asarray(X, np.float64).reshape(-1, 3), axis=0)
    if np.isfinite(centre).all():
        g = shifted(off)
        h = 1e-3
        J = np.zeros((V, 2, 3))
        for k in range(3):
            e = np.zeros(3)
            e[k] = h
            J[:, :, k] = (g.project(centre + e) - g.project(centre - e)) / (2 * h)
        d, *_ = np.linalg.lstsq(J.reshape(-1, 3), off.reshape(-1), rcond=None)
        off = off - (J @ d)
    refined = shifted(off)
    return PrincipalPointRefinement(refined, off, before, median_reprojection_px(refined, pts, confidence))


def view_reprojection_px(group: CameraGroup, points: np.ndarray, points_px: np.ndarray, used: np.ndarray) -> np.ndarray:
    """Each view's reprojection error (V, P) px of world points (P, 3) against its pixels (V, P, 2),
    NaN where `used` (V, P) is False or the point is not known (what the report gives per camera)."""
    err = np.linalg.norm(group.project(points) - np.asarray(points_px, np.float64), axis=-1)
    return np.where(np.asarray(used, bool) & np.isfinite(err), err, np.nan)


# Three or more views of a recorded take: a point with a view left out that lies more than
# OFF_TRACK_JUMPS x TRACK_JUMP_M (m) from its own track (the line through its neighbours' points,
# TRACK_WINDOW frames either side) has its views chosen again by the track, a set of views whose point
# lies within TRACK_JUMP_M of it (`views_by_track`; the effectors: motion.capture.take.effectors_by_track,
# the shoulders, elbows, hips and knees: motion.capture.pose's bone hold). A foot striking the floor
# leaves the line by up to 0.11 m on the walk, a ghost of two views by 0.25-0.45 m. Chosen on the walk
# (the jump 0.06-0.25 m on the take alone; 1x and 2x through the graph), the dance held out:
# bench/RESULTS.md "N views: two views that outvote the right one, told by the track (issue #26)".
TRACK_JUMP_M = 0.10
TRACK_WINDOW = 3
OFF_TRACK_JUMPS = 2.0


class TrackChoice(NamedTuple):
    """`views_by_track`'s result: points (T, P, 3) (NaN unless valid), valid (T, P), used (V, T, P)
    the views each point is fitted to, and `chosen` (T, P): the points whose views the track chose."""

    points: np.ndarray
    valid: np.ndarray
    used: np.ndarray
    chosen: np.ndarray


def track_prediction(points: np.ndarray, window: int = TRACK_WINDOW, trusted: np.ndarray | None = None,
                     reject_m: float | None = None) -> np.ndarray:
    """(T, P, 3) each frame's point as its neighbours within `window` frames on either side (not
    the frame itself, only `trusted` (T, P) frames, default every finite one) put it: a straight
    line in time fitted to them (one neighbour: its position), NaN with none. reject_m: the
    line fitted again without the neighbours farther than this from it (one wrong neighbour does
    not carry the prediction with it)."""
    X = np.asarray(points, np.float64)
    T, P = X.shape[:2]
    ok = np.isfinite(X).all(axis=-1) if trusted is None else np.asarray(trusted, bool) & np.isfinite(X).all(axis=-1)
    pred = np.full_like(X, np.nan)
    for t in range(T):
        lo, hi = max(0, t - window), min(T, t + window + 1)
        dt = np.arange(lo, hi) - t
        for p in range(P):
            m = ok[lo:hi, p] & (dt != 0)
            if not m.any():
                continue
            for _ in range(2 if reject_m is not None else 1):
                if m.sum() == 1 or np.ptp(dt[m]) == 0:
                    fit = X[lo:hi, p][m].mean(axis=0)
                    line = np.broadcast_to(fit, (hi - lo, 3))
                else:
                    A = np.stack([np.ones(m.sum()), dt[m]], axis=1)
                    coef, *_ = np.linalg.lstsq(A, X[lo:hi, p][m], rcond=None)
                    fit = coef[0]
                    line = coef[0] + dt[:, None] * coef[1]
                if reject_m is None:
                    break
                keep = m & (np.linalg.norm(X[lo:hi, p] - line, axis=-1) <= reject_m)
                if keep.sum() == m.sum() or not keep.any():
                    break
                m = keep
            pred[t, p] = fit
    return pred


def views_by_track(group: CameraGroup, points_px: np.ndarray, confidence: np.ndarray | None, points: np.ndarray,
                   used: np.ndarray, max_reprojection_px: float, jump_m: float = TRACK_JUMP_M, window: int = TRACK_WINDOW,
                   rounds: int = 2) -> TrackChoice:
    """Three or more views over a take: where a point leaves its own track, the views it is fitted to
    chosen again by the track.

    points_px (V, T, P, 2) (NaN: not seen), confidence (V, T, P), points (T, P, 3) and used
    (V, T, P) a first triangulation's (e.g. `triangulate_views`, its views set aside by their
    reprojection). Two views that agree with each other along their epipolar line can outvote a
    third, right one: every view's reprojection is then about as good, and the point they make lies
    off its track. A point that a seen view was left out of, farther than OFF_TRACK_JUMPS x jump_m
    from its neighbours' line (`track_prediction`, the frames within `window`; a foot striking the
    floor leaves that line by ~jump_m, a ghost by more), is fitted again from every set of two or
    more of its seen views whose fit is within max_reprojection_px in each of them; the set whose
    point lies within jump_m of the track is taken, the most views first, then the nearest. None near
    it: the point is left as it was (a stage after this one judges it). `rounds`: the track predicted again from the points chosen."""
    pts_px = np.asarray(points_px, np.float64)
    V, T, P = pts_px.shape[:3]
    conf = np.ones((V, T, P)) if confidence is None else np.nan_to_num(np.asarray(confidence, np.float64))
    X = np.array(points, np.float64)
    used = np.array(used, bool)
    seen = np.isfinite(pts_px).all(axis=-1) & (conf > 0)
    chosen = np.zeros((T, P), bool)
    if V < 3:
        return TrackChoice(X, np.isfinite(X).all(axis=-1), used, chosen)
    norm = group.normalise(pts_px)
    Pm, focal = group.projections(), group.focal_lengths()
    for _ in range(rounds):
        valid = np.isfinite(X).all(axis=-1)
        pred = track_prediction(X, window, reject_m=jump_m)
        # only a point some seen view was left out of: where every view agrees the track does not overrule them
        off = valid & np.isfinite(pred).all(axis=-1) & (np.linalg.norm(X - pred, axis=-1) > OFF_TRACK_JUMPS * jump_m) \
            & (used.sum(axis=0) < seen.sum(axis=0))
        if not off.any():
            break
        ts, ps = np.nonzero(off)
        got, best_X, best_used = _nearest_subset_fit(norm, seen, conf, Pm, focal, ts, ps, max_reprojection_px,
                                                     lambda Xs: np.linalg.norm(Xs - pred[ts, ps], axis=-1), jump_m)
        X[ts[got], ps[got]] = best_X[got]
        used[:, ts[got], ps[got]] = best_used[:, got]
        chosen[ts[got], ps[got]] = True
    return TrackChoice(X, np.isfinite(X).all(axis=-1), used, chosen)


def _nearest_subset_fit(norm, seen, conf, Pm, focal, ts, ps, max_reprojection_px, distance, within, by_fit=False):
    """The points (ts, ps) of a take (norm (V, T, P, 2) normalised views, seen and conf (V, T, P)) each
    fitted again to every set of two or more of its seen views whose fit is within max_reprojection_px
    in each of them and in front of them: of the fits whose `distance(X (M, 3)) -> (M,)` is within
    `within` (m or (M,)), the most views first, then the nearest (by_fit: the one whose views agree
    best, its worst reprojection error the least). Returns (got (M,), X (M, 3), used (V, M))."""
    V = norm.shape[0]
    n = norm[:, ts, ps]                                         # (V, M, 2)
    s_ok = seen[:, ts, ps]
    w_all = np.where(s_ok, np.maximum(conf[:, ts, ps], 1e-6), 0.0)
    best_k = np.zeros(len(ts), int)
    best_d = np.full(len(ts), np.inf)
    best_X = np.full((len(ts), 3), np.nan)
    best_used = np.zeros((V, len(ts)), bool)
    for k in range(V, 1, -1):
        for s in combinations(range(V), k):
            member = np.zeros(V, bool)
            member[list(s)] = True
            have = s_ok[member].all(axis=0)
            if not have.any():
                continue
            w = np.where(member[:, None], w_all, 0.0)
            Xs = _dlt(n, Pm, w)
            e, depth = _view_errors(Xs, n, Pm, focal)
            worst = np.where(member[:, None], e, 0.0).max(axis=0)
            fits = have & (worst <= max_reprojection_px) & (np.where(member[:, None], depth, 1.0) > 0).all(axis=0)
            d = distance(Xs)
            rank = worst if by_fit else d
            take = fits & (d <= within) & ((k > best_k) | ((k == best_k) & (rank < best_d)))
            best_k[take], best_d[take], best_X[take] = k, rank[take], Xs[take]
            best_used[:, take] = member[:, None]
    return best_k > 0, best_X, best_used


# A hand of three or more views further from its elbow than BONE_CHOICE_TOLERANCE x its forearm's
# length over the take (two views that agree with each other along their epipolar line, the third
# right, over a run of frames longer than the track's window) has its views chosen again by the
# forearm (`views_by_bone`). Chosen on the walk (0.2-0.5 on the take alone: 0.2 and 0.3 mend its
# cam1+cam2+cam4 left hand, frames 6-10, 0.3 the fewer frames touched, 0.4 not), the dance held out:
# bench/RESULTS.md "N views: a hand told by its forearm (issue #26)".
BONE_CHOICE_TOLERANCE = 0.3


def views_by_bone(group: CameraGroup, points_px: np.ndarray, confidence: np.ndarray | None, points: np.ndarray,
                  used: np.ndarray, anchors: np.ndarray, max_reprojection_px: float,
                  tolerance: float = BONE_CHOICE_TOLERANCE) -> TrackChoice:
    """Three or more views over a take: where a point lies off its bone to an anchor (a hand from its
    elbow), the views it is fitted to chosen again by the bone.

    points_px (V, T, P, 2) (NaN: not seen), confidence (V, T, P), points (T, P, 3) and used (V, T, P)
    a first triangulation's; anchors (T, P, 3) each point's other end of its bone (NaN: unknown). The
    bone's length is its median over the take. A point seen by three or more views whose distance to
    its anchor is off that length by more than `tolerance` x it is fitted again from every set of two
    or more of its seen views whose fit is within max_reprojection_px in each of them; of the sets
    whose point is within the tolerance, the most views first, then the one whose views agree best (a
    right view and a ghost's fit at the length by chance, not by agreeing). None: the
    point is left as it was. A pair is never changed (`views_by_track`'s reasons: with two views
    there is nothing to choose)."""
    pts_px = np.asarray(points_px, np.float64)
    V, T, P = pts_px.shape[:3]
    conf = np.ones((V, T, P)) if confidence is None else np.nan_to_num(np.asarray(confidence, np.float64))
    X = np.array(points, np.float64)
    used = np.array(used, bool)
    chosen = np.zeros((T, P), bool)
    A = np.asarray(anchors, np.float64)
    d = np.linalg.norm(X - A, axis=-1)                          # NaN where either end is unknown
    ok = np.isfinite(d)
    if V < 3 or not ok.any():
        return TrackChoice(X, np.isfinite(X).all(axis=-1), used, chosen)
    length = np.array([np.median(d[ok[:, p], p]) if ok[:, p].any() else np.nan for p in range(P)])
    seen = np.isfinite(pts_px).all(axis=-1) & (conf > 0)
    off = ok & (np.abs(d - length) > tolerance * length) & (seen.sum(axis=0) >= 3)
    if not off.any():
        return TrackChoice(X, np.isfinite(X).all(axis=-1), used, chosen)
    ts, ps = np.nonzero(off)
    got, best_X, best_used = _nearest_subset_fit(
        group.normalise(pts_px), seen, conf, group.projections(), group.focal_lengths(), ts, ps, max_reprojection_px,
        lambda Xs: np.abs(np.linalg.norm(Xs - A[ts, ps], axis=-1) - length[ps]), tolerance * length[ps], by_fit=True)
    X[ts[got], ps[got]] = best_X[got]
    used[:, ts[got], ps[got]] = best_used[:, got]
    chosen[ts[got], ps[got]] = True
    return TrackChoice(X, np.isfinite(X).all(axis=-1), used, chosen)
