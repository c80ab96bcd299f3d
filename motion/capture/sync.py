"""Synchronisation from motion: the time offset between two cameras' videos from the person's keypoints.

Two cameras started by hand are some frames apart. The person's motion is their common clock, and
the cameras' fixed relative pose is what tells the right pairing of frames: paired at the true
offset, every keypoint of every frame (the whole body, not one joint) lies on the epipolar line of
its partner in the other view; paired at a wrong one, the person has moved in between and they do
not. `estimate_offset` therefore (1) fits each whole-frame lag within `max_offset_s` its own
fundamental matrix (RANSAC, then eight-point on the inliers) and takes the lag that fits best,
(2) holds that lag's geometry fixed and scores every lag again by the median Sampson distance (a
sharper minimum: a lag's own fit absorbs part of a wrong pairing), refitting twice, and (3) refines
the offset to sub-frame on a fine grid of offsets (the other video's keypoints interpolated
between its frames, which also pairs videos of different rates) with a parabola through the least
cost. The cross-correlation of keypoint speeds was tried first and dropped: on the demo the
cameras' speed tracks differ by viewpoint and jitter (cam02 correlated with no other camera at
the true lag), while the epipolar fit does not depend on the viewpoint.

The offset's sign: `offset_s` = the time of an event in camera b's video minus the time of the same
event in camera a's (b started 0.2 s late: -0.2). `confidence` (0..1) is 1 minus the ratio of the
best own-geometry fit near the offset to the best one farther than CONFIDENCE_WINDOW_S from it: a
low one says that another offset fits nearly as well and the estimate may be wrong (different
scenes, too short an overlap, a person who moves little, cameras facing each other).

Refusals (`SyncError`, naming the camera): no person in enough frames, a person standing still
(too little motion to carry a clock), too short a common stretch. Pure numpy / OpenCV on keypoint arrays
(motion.capture.pose.PoseTrack's `keypoints_px` / `keypoints_conf`); the reading of a sync file is
`load_sync` (JSON, the conventions of tools.sync).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

# The shoulders and hips (motion.capture.pose.KEYPOINT_NAMES indices) give a camera's torso length,
# the unit of its speeds.
SHOULDERS, HIPS = (3, 4), (9, 10)


REFITS = 2
# The keypoints' own scatter between two views of a 1920 px image is 5-15 px (the detector's, not the
# geometry's): the RANSAC threshold of an epipolar fit to them.
RANSAC_PX = 8.0
# The first scan fits each lag its own geometry, on every COARSE_STEP-th lag and at most
# COARSE_POINTS correspondences (RANSAC is the cost); the later scans hold one geometry fixed.
COARSE_STEP, COARSE_POINTS = 2, 600
# The confidence compares the fit within this of the offset with the best one beyond it.
CONFIDENCE_WINDOW_S = 0.15


class SyncError(ValueError):
    """A take that cannot be synchronised, with the reason."""


class SyncEstimate(NamedTuple):
    offset_s: float          # event time in b minus event time in a
    confidence: float        # 0..1
    error_px: float          # median epipolar (Sampson) distance at the best whole-frame lag
    overlap_s: float         # the common stretch at that lag


def torso_length_px(keypoints_px: np.ndarray) -> float:
    """Median shoulder-midpoint to hip-midpoint distance (px) over the frames that have all four; NaN if none."""
    kp = np.asarray(keypoints_px, np.float64)
    d = np.linalg.norm(kp[:, list(SHOULDERS)].mean(axis=1) - kp[:, list(HIPS)].mean(axis=1), axis=-1)
    d = d[np.isfinite(d)]
    return float(np.median(d)) if d.size else float("nan")


def motion_extent(keypoints_px: np.ndarray, keypoints_conf: np.ndarray, min_confidence: float = 0.5) -> float:
    """How much the person moves in one view: the median over keypoints of their positions' spread
    (RMS distance from their median position), in torso lengths (a person standing still: the
    detector's jitter, ~0.01)."""
    kp = np.where((np.asarray(keypoints_conf) >= min_confidence)[..., None], np.asarray(keypoints_px, np.float64), np.nan)
    torso = torso_length_px(kp)
    if not np.isfinite(torso) or torso <= 1.0:
        return 0.0
    spread = []
    for k in range(kp.shape[1]):
        p = kp[:, k][np.isfinite(kp[:, k]).all(axis=1)]
        if len(p) >= 3:
            spread.append(np.sqrt(np.mean(np.sum((p - np.median(p, axis=0)) ** 2, axis=1))))
    return float(np.median(spread)) / torso if spread else 0.0


def _sample(kp: np.ndarray, fps: float, times: np.ndarray) -> np.ndarray:
    """Keypoints (T, K, 2) of a video at `fps` sampled at `times` (s) by linear interpolation between
    frames; NaN outside the video or where a neighbouring frame misses the keypoint."""
    pos = times * fps
    i0 = np.floor(pos + 1e-9).astype(int)
    w = np.clip(pos - i0, 0.0, 1.0)[:, None, None]
    inside = (i0 >= 0) & (i0 <= len(kp) - 1)
    i0c = np.clip(i0, 0, len(kp) - 1)
    i1c = np.clip(i0 + 1, 0, len(kp) - 1)
    out = kp[i0c] * (1 - w) + kp[i1c] * w
    exact = w[:, 0, 0] < 1e-9
    out[exact] = kp[i0c[exact]]
    out[~inside | ((i0 + 1 > len(kp) - 1) & ~exact)] = np.nan
    return out


def _sampson_px(F: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Sampson distance (px) of correspondences x1 (N, 2) <-> x2 (N, 2) to F."""
    h1 = np.c_[x1, np.ones(len(x1))]
    h2 = np.c_[x2, np.ones(len(x2))]
    Fx1, Ftx2 = h1 @ F.T, h2 @ F
    num = np.sum(h2 * Fx1, axis=1)
    den = Fx1[:, 0] ** 2 + Fx1[:, 1] ** 2 + Ftx2[:, 0] ** 2 + Ftx2[:, 1] ** 2
    return np.abs(num) / np.sqrt(np.maximum(den, 1e-12))


def _fit_fundamental(x1: np.ndarray, x2: np.ndarray, max_points: int = 0, iterations: int = 1000) -> np.ndarray | None:
    """F from correspondences: RANSAC (RANSAC_PX; OpenCV's generator seeded, so a run repeats), then
    the eight-point fit to its inliers. A plain linear fit is no use here: a detector's left/right
    swaps in one view are outliers of tens of pixels that pull it far off (the demo's cam01 + cam02:
    17 px median against 8 px). max_points > 0: RANSAC on an even subsample of that many."""
    if len(x1) < 15:
        return None
    cv2.setRNGSeed(0)
    sub = np.linspace(0, len(x1) - 1, max_points).astype(int) if 0 < max_points < len(x1) else slice(None)
    F, mask = cv2.findFundamentalMat(x1[sub], x2[sub], cv2.FM_RANSAC, RANSAC_PX, 0.999, iterations)
    if F is None or F.shape != (3, 3):
        return None
    keep = _sampson_px(F, x1, x2) <= RANSAC_PX
    if keep.sum() >= 15:
        F2, _ = cv2.findFundamentalMat(x1[keep], x2[keep], cv2.FM_8POINT)
        if F2 is not None and F2.shape == (3, 3):
            F = F2
    return F


def _pairs(a_kp, fps_a, b_kp, fps_b, offset_s):
    """(b's keypoints at a's frames and the offset, both seen (T_a, K), frames with 4+ of them)."""
    b_at = _sample(b_kp, fps_b, np.arange(len(a_kp)) / fps_a + offset_s)
    ok = np.isfinite(a_kp).all(-1) & np.isfinite(b_at).all(-1)
    return b_at, ok, int((ok.sum(axis=1) >= 4).sum())


def epipolar_cost(a_kp: np.ndarray, fps_a: float, b_kp: np.ndarray, fps_b: float, offset_s: float,
                  min_frames: int, F: np.ndarray | None = None) -> tuple[float, int]:
    """How badly a's keypoints and b's at `offset_s` (b's time = a's + offset) fit one epipolar
    geometry: the median Sampson distance (px) to `F`, or to the fundamental matrix fitted to them
    when F is None. Returns (cost, frames compared); cost NaN when fewer than `min_frames`
    frames show the person in both."""
    b_at, ok, frames = _pairs(a_kp, fps_a, b_kp, fps_b, offset_s)
    if frames < min_frames or ok.sum() < 15:
        return float("nan"), frames
    x1, x2 = a_kp[ok], b_at[ok]
    if F is None:
        F = _fit_fundamental(x1, x2, COARSE_POINTS, 300)
        if F is None:
            return float("nan"), frames
    return float(np.median(_sampson_px(F, x1, x2))), frames


def estimate_offset(a_kp: np.ndarray, fps_a: float, b_kp: np.ndarray, fps_b: float, max_offset_s: float = 2.0,
                    min_overlap_s: float = 0.5, names=("a", "b")) -> SyncEstimate:
    """The offset of b against a from two views' keypoints (T, K, 2), NaN where missing; see the module."""
    if not (fps_a > 0 and fps_b > 0):
        raise ValueError(f"frame rates must be positive, got {fps_a}, {fps_b}")
    a_kp, b_kp = np.asarray(a_kp, np.float64), np.asarray(b_kp, np.float64)
    if a_kp.shape[1:] != b_kp.shape[1:]:
        raise ValueError(f"{names[0]} has keypoints {a_kp.shape[1:]} but {names[1]} has {b_kp.shape[1:]}")
    min_frames = max(int(np.ceil(min_overlap_s * fps_a)), 8)
    for kp, fps, name in ((a_kp, fps_a, names[0]), (b_kp, fps_b, names[1])):
        seen = int((np.isfinite(kp).all(-1).sum(axis=1) >= 4).sum())
        need = max(int(np.ceil(min_overlap_s * fps)), 8)
        if seen < need:
            raise SyncError(f"{name}: the person is seen in only {seen} frames; at least {need} "
                            f"({min_overlap_s:g} s) are needed to synchronise")
    step = 1.0 / max(fps_a, fps_b)
    n = int(np.floor(max_offset_s / step + 1e-9))
    lags = np.arange(-n, n + 1) * step

    def scan(F=None, every=1):
        cost, frames = np.full(len(lags), np.nan), np.zeros(len(lags), int)
        for i in range(0, len(lags), every):
            cost[i], frames[i] = epipolar_cost(a_kp, fps_a, b_kp, fps_b, lags[i], min_frames, F)
        return cost, frames

    # 1. Each lag its own epipolar geometry: the one the two views share fits best at the true lag.
    cost, frames = scan(every=COARSE_STEP)
    own_fit = cost.copy()
    if not np.isfinite(cost).any():
        raise SyncError(f"{names[0]} and {names[1]} share no stretch of {min_overlap_s:g} s with the person seen in "
                        f"both within ±{max_offset_s:g} s")
    # 2. The cameras do not move: the best lag's geometry held fixed, every lag again (a sharper
    # minimum: a lag's own fit absorbs part of a wrong pairing), twice.
    for _ in range(REFITS):
        best = int(np.nanargmin(cost))
        b_at, ok, _ = _pairs(a_kp, fps_a, b_kp, fps_b, lags[best])
        F = _fit_fundamental(a_kp[ok], b_at[ok])
        cost, frames = scan(F)
    best = int(np.nanargmin(cost))
    # 3. Sub-frame: the fixed geometry's cost on a fine grid about the best lag, then a parabola.
    fine = lags[best] + np.linspace(-1.0, 1.0, 21) * step
    fc = np.array([epipolar_cost(a_kp, fps_a, b_kp, fps_b, x, min_frames, F)[0] for x in fine])
    offset = float(lags[best])
    if np.isfinite(fc).sum() >= 3:
        j = int(np.nanargmin(fc))
        offset = float(fine[j])
        if 0 < j < len(fine) - 1 and np.isfinite(fc[j - 1:j + 2]).all():
            c0, c1, c2 = fc[j - 1:j + 2]
            den = c0 - 2 * c1 + c2
            if den > 0:
                offset += float(np.clip(0.5 * (c0 - c2) / den, -0.5, 0.5)) * (fine[1] - fine[0])
    # Confidence: how much better the lags about the offset fit their own geometry than any lag
    # farther away does (a second good fit elsewhere: the estimate may be that one's).
    near = np.abs(lags - offset) <= CONFIDENCE_WINDOW_S
    here = np.nanmin(own_fit[near]) if np.isfinite(own_fit[near]).any() else np.nan
    elsewhere = np.nanmin(own_fit[~near]) if np.isfinite(own_fit[~near]).any() else np.nan
    confidence = float(np.clip(1.0 - here / elsewhere, 0.0, 1.0)) if np.isfinite(here) and np.isfinite(elsewhere) else 0.0
    return SyncEstimate(offset_s=offset, confidence=confidence, error_px=float(cost[best]),
                        overlap_s=frames[best] / fps_a)


def offset_between(a_px, a_conf, fps_a: float, b_px, b_conf, fps_b: float, names=("a", "b"),
                   max_offset_s: float = 2.0, min_overlap_s: float = 0.5, min_confidence: float = 0.5,
                   min_motion: float = 0.05) -> SyncEstimate:
    """`estimate_offset` from two cameras' keypoints (T, K, 2) and confidences (T, K), refusing a
    camera with no person and a person who stands still in either view (motion_extent below
    `min_motion` torso lengths)."""
    kps = []
    for px, conf, name in ((a_px, a_conf, names[0]), (b_px, b_conf, names[1])):
        px, conf = np.asarray(px, np.float64), np.nan_to_num(np.asarray(conf, np.float64))
        if px.ndim != 3 or px.shape[-1] != 2 or conf.shape != px.shape[:2]:
            raise ValueError(f"{name}: expected keypoints (T, K, 2) and confidences (T, K), got {px.shape}, {conf.shape}")
        kp = np.where((conf >= min_confidence)[..., None], px, np.nan)
        if not np.isfinite(torso_length_px(kp)):
            raise SyncError(f"{name}: no person found (shoulders and hips never detected together in its "
                            f"{len(kp)} frames)")
        ext = motion_extent(px, conf, min_confidence)
        if ext < min_motion:
            raise SyncError(f"{name}: the person barely moves (keypoints spread {ext:.3f} torso lengths, "
                            f"< {min_motion:g}): no motion to synchronise on")
        kps.append(kp)
    return estimate_offset(kps[0], fps_a, kps[1], fps_b, max_offset_s, min_overlap_s, names)

# ---- the sync file ------------------------------------------------------------------------------
def format_sync(reference: str, offsets_s: dict, confidence: dict, videos: dict | None = None) -> str:
    """The sync JSON: {"reference", "offsets_s": {camera: s}, "confidence": {camera: 0..1}[, "videos"]}."""
    doc = {"reference": reference, "offsets_s": {k: float(v) for k, v in offsets_s.items()},
           "confidence": {k: float(v) for k, v in confidence.items()}}
    if videos:
        doc["videos"] = {k: str(v) for k, v in videos.items()}
    return json.dumps(doc, indent=2) + "\n"


def load_sync(path: str | Path) -> tuple[str, dict[str, float]]:
    """(reference camera, {camera: offset s} with the reference's 0) from a sync JSON; errors name the file and field."""
    ref, out, _ = _read_sync(path)
    return ref, out


def _read_sync(path: str | Path) -> tuple[str, dict[str, float], dict]:
    """load_sync's (reference, offsets) and the whole document."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except OSError as e:
        raise ValueError(f"{path}: cannot read the sync file ({e.strerror})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: not a sync JSON file ({e})") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: expected a JSON object with 'reference' and 'offsets_s'")
    ref = doc.get("reference")
    if not isinstance(ref, str) or not ref:
        raise ValueError(f"{path}: field 'reference' must be a camera name")
    offs = doc.get("offsets_s")
    if not isinstance(offs, dict):
        raise ValueError(f"{path}: field 'offsets_s' must be an object {{camera: seconds}}")
    out = {ref: 0.0}
    for k, v in offs.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise ValueError(f"{path}: offsets_s.{k} must be a finite number of seconds, got {v!r}")
        if k == ref and v != 0:
            raise ValueError(f"{path}: offsets_s.{k}: the reference camera's offset must be 0, got {v!r}")
        out[str(k)] = float(v)
    return ref, out, doc


def pair_offset(path: str | Path, left_video: str, right_video: str, cameras=()) -> tuple[float, list[str]]:
    """(the right video's offset against the left's (relative_offset), [left camera, right camera])
    from a sync file, read once: the cameras are `cameras` [LEFT, RIGHT] when given, else those
    whose videos the file names ("videos"), else the file's only two (its reference the left)."""
    _, offsets, doc = _read_sync(path)
    if cameras and (len(cameras) != 2 or not all(isinstance(c, str) and c for c in cameras)):
        raise ValueError(f"parameter cameras must be two camera names, got {cameras!r}")
    cams = list(cameras)
    if not cams:
        named = doc.get("videos") or {}
        by_file = {str(Path(v).resolve()): k for k, v in named.items() if isinstance(v, str)} \
            if isinstance(named, dict) else {}
        cams = [by_file.get(str(Path(v).resolve())) for v in (left_video, right_video)]
        if None in cams:
            if len(offsets) != 2:
                raise ValueError(f"{path}: names the cameras {', '.join(sorted(offsets))}; say which are the "
                                 "left and right videos with parameter cameras=[LEFT, RIGHT]")
            ref = next(iter(offsets))
            cams = [ref, next(n for n in offsets if n != ref)]
    return relative_offset(offsets, cams[0], cams[1], str(path)), cams


def relative_offset(offsets: dict[str, float], first: str, second: str, where: str = "sync") -> float:
    """Event time in `second`'s video minus in `first`'s, from a sync file's offsets (load_sync);
    a camera the file does not name is an error saying which cameras it has."""
    missing = [n for n in (first, second) if n not in offsets]
    if missing:
        raise ValueError(f"{where}: names the cameras {', '.join(sorted(offsets))} but not {', '.join(missing)} "
                         f"(the graph's cameras are {first}, {second})")
    return offsets[second] - offsets[first]


def matching_frames(frames_other: int, fps_other: float, times_s: np.ndarray, offset_s: float) -> np.ndarray:
    """Indices of another camera's frames nearest the reference's `times_s` (s) given that camera's
    offset (its event time minus the reference's); -1 where it has no frame within half a period."""
    pos = (np.asarray(times_s, np.float64) + offset_s) * fps_other
    idx = np.rint(pos).astype(int)
    return np.where((idx >= 0) & (idx < frames_other) & (np.abs(pos - idx) <= 0.5 + 1e-9), idx, -1)
