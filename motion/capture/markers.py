"""Finding things in one image: the five effector markers, and the calibration boards.

Marker detectors take one image and return, in EFFECTORS order, (centres (5, 2) float px,
found (5,) bool, confidence (5,) in [0, 1]); centres of markers not found are NaN (never zero).
`ColorMarkerDetector` finds the conventions' colour blobs (Head red, LeftHand green, RightHand
blue, LeftFoot yellow, RightFoot magenta) and tracks them: it looks near each marker's predicted
position first and searches the whole image only for markers it has lost, which is what makes it
fast. `ArucoMarkerDetector` finds DICT_4X4_50 markers 0-4. `ChessboardTarget` and
`CharucoTarget` find calibration boards; `match_board_views` pairs a board seen by both cameras.
One detector instance belongs to one camera (it keeps that camera's track): `marker_detectors`
makes one per camera as the triangulate node's parameters name them.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import cv2
import numpy as np

from motion.body.model import EFFECTORS

# OpenCV hues (0-179) of the conventions' marker colours, in EFFECTORS order.
EFFECTOR_HUES = (0, 60, 120, 30, 150)
ARUCO_DICTIONARY = "DICT_4X4_50"
ARUCO_IDS = (0, 1, 2, 3, 4)


def marker_bgr(hue: int) -> tuple[int, int, int]:
    """The fully saturated, bright BGR colour of an OpenCV hue (what the renderer paints)."""
    px = cv2.cvtColor(np.array([[[hue % 180, 255, 255]]], np.uint8), cv2.COLOR_HSV2BGR)[0, 0]
    return int(px[0]), int(px[1]), int(px[2])


@dataclass(frozen=True)
class HsvRange:
    """Pixels of one marker colour: hue within ±hue_tolerance of hue (wrapping at 180), S ≥ s_min, V ≥ v_min."""

    hue: int
    hue_tolerance: int = 10
    s_min: int = 100
    v_min: int = 60

    def __post_init__(self):
        if not (0 <= self.hue < 180) or not (0 < self.hue_tolerance < 90):
            raise ValueError(f"HsvRange: hue {self.hue} must be in 0..179 and hue_tolerance {self.hue_tolerance} in 1..89")
        if not (0 <= self.s_min <= 255) or not (0 <= self.v_min <= 255):
            raise ValueError(f"HsvRange: s_min {self.s_min} and v_min {self.v_min} must be in 0..255")

    def bounds(self, s_min: int | None = None, v_min: int | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
        """inRange (low, high) pairs; two of them when the hue interval wraps (red)."""
        s = self.s_min if s_min is None else s_min
        v = self.v_min if v_min is None else v_min
        lo, hi = self.hue - self.hue_tolerance, self.hue + self.hue_tolerance
        if lo < 0:
            spans = [(lo + 180, 179), (0, hi)]
        elif hi > 179:
            spans = [(lo, 179), (0, hi - 180)]
        else:
            spans = [(lo, hi)]
        return [(np.array([a, s, v], np.uint8), np.array([b, 255, 255], np.uint8)) for a, b in spans]


DEFAULT_HSV_RANGES: dict[str, HsvRange] = {name: HsvRange(h) for name, h in zip(EFFECTORS, EFFECTOR_HUES)}


def _in_range(hsv: np.ndarray, bounds) -> np.ndarray:
    mask = cv2.inRange(hsv, bounds[0][0], bounds[0][1])
    for lo, hi in bounds[1:]:
        mask |= cv2.inRange(hsv, lo, hi)
    return mask


@dataclass
class _Blob:
    centre: np.ndarray    # (2,) px, full image
    area: float
    confidence: float
    touches_edge: bool


class ColorMarkerDetector:
    """Colour-blob detector of the five effector markers with a per-marker search window.

    For each marker the largest consistent blob (area ≥ min_area_px, fill ≥ min_fill) is taken;
    its centre is the saturation-weighted centroid (image moments, sub-pixel, including the
    blended anti-aliased rim). fill = the smaller of area / (π/4 · (longest box side − 1 px)²)
    and the box's aspect (short + 1) / (long + 1), capped at 1: 1 for a whole disc, about 0.5
    for half a disc or a thin streak. A partly hidden marker's centroid is biased toward its
    visible part, hence the min_fill bar (0.7 by default: a marker more than about a quarter
    hidden is dropped; on renders of the generated walk that trades 3 % of the effectors for a
    p95 3D error halved).
    Confidence = fill × dominance, with dominance = 1 − second-largest / largest blob area of
    that colour in the searched region (the window, or the whole image). A marker found in the
    previous frame is searched first in a window around its constant-velocity prediction (a few
    radii wide); when it is not there (or touches the window's edge) the whole image is searched,
    at search_scale resolution first, then refined at full resolution.
    """

    def __init__(self, hsv_ranges: Mapping[str, HsvRange] | None = None, min_area_px: float = 6.0,
                 min_fill: float = 0.7, window_half_px: int = 16, search_scale: float = 0.5):
        ranges = dict(DEFAULT_HSV_RANGES)
        if hsv_ranges:
            unknown = sorted(set(hsv_ranges) - set(EFFECTORS))
            if unknown:
                raise ValueError(f"ColorMarkerDetector: unknown effector(s) {unknown} in hsv_ranges; expected {list(EFFECTORS)}")
            ranges.update(hsv_ranges)
        self.ranges = [ranges[name] for name in EFFECTORS]
        self._bounds = [r.bounds() for r in self.ranges]
        # The rim of a disc blends with the background: weigh it in the centroid with a lower bar.
        self._soft_bounds = [r.bounds(s_min=max(r.s_min // 3, 1), v_min=max(r.v_min // 2, 1)) for r in self.ranges]
        # At reduced resolution the blob is blended more: a lower saturation bar.
        self._coarse_bounds = [r.bounds(s_min=int(r.s_min * 0.7)) for r in self.ranges]
        if not (0 < search_scale <= 1):
            raise ValueError(f"ColorMarkerDetector: search_scale must be in (0, 1], got {search_scale}")
        self.min_area_px = float(min_area_px)
        self.min_fill = float(min_fill)
        self.window_half_px = int(window_half_px)
        self.search_scale = float(search_scale)
        self.reset()

    def reset(self) -> None:
        """Forget the track (a new recording, or a jump in the images)."""
        self._last = np.full((5, 2), np.nan)
        self._prev = np.full((5, 2), np.nan)
        self._radius = np.full(5, np.nan)

    # -- one window -----------------------------------------------------------------------------
    def _best_blob(self, image: np.ndarray, i: int, x0: int, y0: int, x1: int, y1: int) -> _Blob | None:
        roi = image[y0:y1, x0:x1]
        hsv = cv2.cvtColor(roi, cv2.COLOR_BGR2HSV)
        mask = _in_range(hsv, self._bounds[i])
        if cv2.countNonZero(mask) < self.min_area_px:
            return None
        n, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        # Few components: plain Python beats numpy's per-call overhead here.
        best, best_area, best_fill, second = None, 0.0, 0.0, 0.0
        for row in stats[1:].tolist():
            x, y, w, h, area = row
            # A disc's area from its longest side: a partly hidden disc keeps that side, loses area.
            fill = min(area / (0.7853981633974483 * max(max(w, h) - 1, 1) ** 2), (min(w, h) + 1) / (max(w, h) + 1), 1.0)
            if area >= self.min_area_px and fill >= self.min_fill:
                if area > best_area:
                    if best is not None:
                        second = max(second, best_area)
                    best, best_area, best_fill = row, float(area), fill
                    continue
            second = max(second, float(area))
        if best is None:
            return None
        dominance = 1.0 - second / best_area if second < best_area else 0.0
        bx, by, bw, bh = best[:4]
        # Saturation-weighted centroid over the blob's box grown by 1 px (its blended rim).
        ax0, ay0 = max(bx - 1, 0), max(by - 1, 0)
        ax1, ay1 = min(bx + bw + 1, roi.shape[1]), min(by + bh + 1, roi.shape[0])
        sub = hsv[ay0:ay1, ax0:ax1]
        soft = _in_range(sub, self._soft_bounds[i])
        weight = cv2.multiply(sub[:, :, 1], soft, scale=1.0 / 255.0)
        m = cv2.moments(weight)
        if m["m00"] <= 0:
            return None
        cx = m["m10"] / m["m00"] + ax0 + x0
        cy = m["m01"] / m["m00"] + ay0 + y0
        H, W = image.shape[:2]
        touches = ((bx == 0 and x0 > 0) or (by == 0 and y0 > 0) or
                   (bx + bw >= roi.shape[1] and x1 < W) or (by + bh >= roi.shape[0] and y1 < H))
        return _Blob(np.array([cx, cy]), best_area, best_fill * dominance, bool(touches))

    def _window(self, centre: np.ndarray, half: float, shape) -> tuple[int, int, int, int]:
        H, W = shape[:2]
        x0 = int(max(np.floor(centre[0] - half), 0))
        y0 = int(max(np.floor(centre[1] - half), 0))
        x1 = int(min(np.ceil(centre[0] + half) + 1, W))
        y1 = int(min(np.ceil(centre[1] + half) + 1, H))
        return x0, y0, x1, y1

    def _coarse_search(self, small_hsv: np.ndarray, i: int) -> tuple[np.ndarray, float, float] | None:
        """The largest roundish blob of colour i in the reduced image -> (full-res centre, radius,
        dominance over the other blobs of that colour) or None."""
        s = self.search_scale
        mask = _in_range(small_hsv, self._coarse_bounds[i])
        min_area = max(self.min_area_px * s * s, 1.0)
        if cv2.countNonZero(mask) < min_area:
            return None
        n, _, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
        best, best_area, second = -1, 0, 0
        for k, (x, y, w, h, area) in enumerate(stats[1:].tolist(), start=1):
            if area >= min_area and max(w, h) <= 3 * min(w, h) + 1 and area > best_area:
                second = max(second, best_area)
                best, best_area = k, area
            else:
                second = max(second, area)
        if best < 0:
            return None
        radius = 0.5 * float(max(stats[best, 2], stats[best, 3])) / s
        dominance = 1.0 - min(second / best_area, 1.0)
        return (cents[best] + 0.5) / s - 0.5, radius, dominance

    # -- one image ------------------------------------------------------------------------------
    def detect(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One BGR image (H, W, 3) uint8 -> (centres (5, 2) px, found (5,), confidence (5,))."""
        img = np.asarray(image)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"ColorMarkerDetector.detect: expected a BGR uint8 image (H, W, 3), got {img.dtype} {img.shape}")
        centres = np.full((5, 2), np.nan)
        conf = np.zeros(5)
        radius = np.full(5, np.nan)
        lost = []
        for i in range(5):
            blob = None
            if np.all(np.isfinite(self._last[i])):
                step = self._last[i] - self._prev[i] if np.all(np.isfinite(self._prev[i])) else np.zeros(2)
                guess = self._last[i] + step
                half = max(self.window_half_px, 3.0 * self._radius[i] + 4.0) + float(np.abs(step).max())
                blob = self._best_blob(img, i, *self._window(guess, half, img.shape))
                if blob is not None and blob.touches_edge:
                    blob = None
            if blob is None:
                lost.append(i)
            else:
                centres[i], conf[i], radius[i] = blob.centre, blob.confidence, np.sqrt(blob.area / np.pi)
        if lost:
            s = self.search_scale
            if s < 1.0:
                small = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
                small_hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV)
                for i in lost:
                    coarse = self._coarse_search(small_hsv, i)
                    if coarse is None:
                        continue
                    guess, r, dominance = coarse
                    blob = self._best_blob(img, i, *self._window(guess, 3.0 * r + 6.0, img.shape))
                    if blob is not None:
                        # Rivals anywhere in the image count against a marker found by searching it all.
                        centres[i], conf[i] = blob.centre, dominance * blob.confidence
                        radius[i] = np.sqrt(blob.area / np.pi)
            else:
                H, W = img.shape[:2]
                for i in lost:
                    blob = self._best_blob(img, i, 0, 0, W, H)
                    if blob is not None:
                        centres[i], conf[i], radius[i] = blob.centre, blob.confidence, np.sqrt(blob.area / np.pi)
        found = np.all(np.isfinite(centres), axis=1)
        # Track: velocity only from two consecutive sightings.
        self._prev = np.where(found[:, None] & np.all(np.isfinite(self._last), axis=1)[:, None], self._last, np.nan)
        self._last = centres.copy()
        self._radius = radius
        return centres, found, conf


def _aruco_dictionary(name: str):
    if not hasattr(cv2.aruco, name) or not name.startswith("DICT_"):
        raise ValueError(f"unknown ArUco dictionary {name!r} (e.g. DICT_4X4_50, DICT_6X6_250)")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def _grey(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 2:
        return img
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.ndim == 3 and img.shape[2] == 1:
        return img[:, :, 0]
    raise ValueError(f"expected a grey (H, W) or BGR (H, W, 3) image, got shape {img.shape}")


def _quad_centre(q: np.ndarray) -> np.ndarray:
    """Intersection of a quadrilateral's diagonals: the projected centre of a square under perspective."""
    p0, p1, p2, p3 = q
    d1, d2 = p2 - p0, p3 - p1
    A = np.array([d1, -d2]).T
    if abs(np.linalg.det(A)) < 1e-9:
        return q.mean(axis=0)
    s = np.linalg.solve(A, p1 - p0)[0]
    return p0 + s * d1


class ArucoMarkerDetector:
    """ArUco effector markers (DICT_4X4_50, ids 0-4 = EFFECTORS order by default).

    Centre: the intersection of the marker's diagonals. Confidence 1 when the id is seen once;
    seen several times, the largest is taken with confidence 0.5 (something is wrong in the scene).
    """

    def __init__(self, dictionary: str = ARUCO_DICTIONARY, ids: Sequence[int] = ARUCO_IDS):
        if len(ids) != 5 or len(set(ids)) != 5:
            raise ValueError(f"ArucoMarkerDetector: need 5 distinct ids in EFFECTORS order, got {list(ids)}")
        self.ids = tuple(int(i) for i in ids)
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        self._detector = cv2.aruco.ArucoDetector(_aruco_dictionary(dictionary), params)

    def reset(self) -> None:
        """No track to forget (every image is searched whole); here for the detectors' common interface."""

    def detect(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        corners, ids, _ = self._detector.detectMarkers(_grey(image))
        centres = np.full((5, 2), np.nan)
        conf = np.zeros(5)
        if ids is not None:
            ids = np.asarray(ids).reshape(-1)
            quads = [np.asarray(c, np.float64).reshape(4, 2) for c in corners]
            for slot, want in enumerate(self.ids):
                hits = [q for q, i in zip(quads, ids) if i == want]
                if not hits:
                    continue
                q = max(hits, key=lambda q: cv2.contourArea(q.astype(np.float32)))
                centres[slot] = _quad_centre(q)
                conf[slot] = 1.0 if len(hits) == 1 else 0.5
        return centres, np.all(np.isfinite(centres), axis=1), conf


# ---- calibration boards -----------------------------------------------------------------------

@dataclass(frozen=True)
class BoardDetection:
    """A board found in one image: corner ids, their image points (M, 2) and board points (M, 3) in metres."""

    ids: np.ndarray
    image_points: np.ndarray
    object_points: np.ndarray
    marker_count: int = 0           # ArUco markers seen (ChArUco boards)
    order_ambiguous: bool = False   # a chessboard's corner order may be reversed between views

    def __len__(self) -> int:
        return len(self.ids)


class BoardNotFound(ValueError):
    """A board view that cannot be used, with the reason."""


class ChessboardTarget:
    """A chessboard of cols × rows inner corners with square size `square` (m)."""

    def __init__(self, cols: int, rows: int, square: float):
        if cols < 2 or rows < 2 or not square > 0:
            raise ValueError(f"chessboard: needs cols, rows >= 2 and square > 0, got {cols}, {rows}, {square}")
        self.cols, self.rows, self.square = int(cols), int(rows), float(square)
        grid = np.mgrid[0:self.cols, 0:self.rows].T.reshape(-1, 2)
        self._obj = np.zeros((self.cols * self.rows, 3), np.float32)
        self._obj[:, :2] = grid * self.square

    @property
    def pattern_size(self) -> tuple[int, int]:
        return self.cols, self.rows

    def object_points(self) -> np.ndarray:
        return self._obj.copy()

    def detect(self, image: np.ndarray) -> BoardDetection | None:
        """All corners or None. The classic detector (fast) refined by cornerSubPix; the sector-based
        one (findChessboardCornersSB, slower, more robust to blur) when the classic one fails."""
        grey = _grey(image)
        ok, corners = cv2.findChessboardCorners(
            grey, self.pattern_size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if ok:
            c = corners.reshape(-1, 2)
            # Refinement window about half a square, so it never reaches the next corner.
            step = float(np.median(np.linalg.norm(np.diff(c.reshape(self.rows, self.cols, 2), axis=1), axis=2)))
            win = int(np.clip(step / 2 - 1, 2, 11))
            corners = cv2.cornerSubPix(grey, corners, (win, win), (-1, -1),
                                       (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 1e-3))
        else:
            ok, corners = cv2.findChessboardCornersSB(grey, self.pattern_size,
                                                      flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)
            if not ok:
                return None
        pts = np.asarray(corners, np.float32).reshape(-1, 2)
        return BoardDetection(np.arange(len(pts)), pts, self._obj.copy(), 0, True)


class CharucoTarget:
    """A ChArUco board: squares_x × squares_y squares of `square` m, markers of `marker` m from `dictionary`."""

    def __init__(self, squares_x: int, squares_y: int, square: float, marker: float,
                 dictionary: str = "DICT_6X6_250", legacy_pattern: bool = False):
        if squares_x < 2 or squares_y < 2 or not (0 < marker < square):
            raise ValueError(f"ChArUco board: needs squares >= 2 and 0 < marker < square, got "
                             f"{squares_x}x{squares_y}, square {square}, marker {marker}")
        self.board = cv2.aruco.CharucoBoard((int(squares_x), int(squares_y)), float(square), float(marker),
                                            _aruco_dictionary(dictionary))
        # Boards made by OpenCV < 4.6 (or calib.io) with an even number of rows need the legacy layout.
        self.board.setLegacyPattern(bool(legacy_pattern))
        self._detector = cv2.aruco.CharucoDetector(self.board)
        self._corners = np.asarray(self.board.getChessboardCorners(), np.float32).reshape(-1, 3)

    def detect(self, image: np.ndarray) -> BoardDetection | None:
        """The ChArUco corners found (interpolated from the markers), or None when there are none."""
        ch_corners, ch_ids, _, marker_ids = self._detector.detectBoard(_grey(image))
        n_markers = 0 if marker_ids is None else len(np.asarray(marker_ids).reshape(-1))
        if ch_ids is None or len(ch_ids) == 0:
            return None
        ids = np.asarray(ch_ids).reshape(-1).astype(np.int64)
        pts = np.asarray(ch_corners, np.float32).reshape(-1, 2)
        return BoardDetection(ids, pts, self._corners[ids].copy(), n_markers, False)

    def generate_image(self, width: int, height: int, margin: int = 20) -> np.ndarray:
        """The board as a grey image (for printing, or rendering synthetic views)."""
        return self.board.generateImage((int(width), int(height)), marginSize=int(margin))


def match_board_views(left: BoardDetection | None, right: BoardDetection | None, min_points: int = 6
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The board points seen in both views -> (object (M, 3), left (M, 2), right (M, 2)).

    Raises BoardNotFound naming why a view cannot be used. A chessboard's corner order can come
    out reversed in one view (its pattern is symmetric under a half turn); the right view is
    reversed when its first-to-last-corner direction opposes the left one's.
    """
    if left is None and right is None:
        raise BoardNotFound("board not found in either image")
    if left is None:
        raise BoardNotFound("board not found in the left image")
    if right is None:
        raise BoardNotFound("board not found in the right image")
    r_ids, r_pts = right.ids, right.image_points
    if left.order_ambiguous and right.order_ambiguous and len(left) == len(right):
        dl = left.image_points[-1] - left.image_points[0]
        dr = r_pts[-1] - r_pts[0]
        if float(np.dot(dl, dr)) < 0:
            r_pts = r_pts[::-1].copy()
    common, il, ir = np.intersect1d(left.ids, r_ids, return_indices=True)
    if len(common) < min_points:
        raise BoardNotFound(f"only {len(common)} board corners seen in both images (need {min_points})")
    return left.object_points[il], left.image_points[il], r_pts[ir]


def marker_detectors(kind: str, hues: Mapping | None = None, min_fill: float | None = None, views: int = 2) -> list:
    """One marker detector per camera (`views`) as the triangulate node's parameters name it: `kind`
    aruco (ArucoMarkerDetector) or color (ColorMarkerDetector, `hues` an OpenCV hue 0..179 per effector
    name overriding the conventions' colours, `min_fill` its bar, None: the detector's own).
    ValueError naming the parameter that is wrong."""
    if kind == "aruco":
        return [ArucoMarkerDetector() for _ in range(views)]
    ranges = {}
    for name, h in (hues or {}).items():
        if isinstance(h, bool) or not isinstance(h, (int, float)) or not float(h).is_integer():
            raise ValueError(f"parameter hues: {name}: expected an OpenCV hue 0..179, got {h!r}")
        ranges[name] = HsvRange(int(h))
    kw = {}
    if min_fill is not None:
        if not 0.0 <= min_fill <= 1.0:
            raise ValueError(f"parameter min_fill must be in 0..1, got {min_fill}")
        kw["min_fill"] = min_fill
    return [ColorMarkerDetector(ranges, **kw) for _ in range(views)]
