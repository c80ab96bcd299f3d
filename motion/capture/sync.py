"""Synchronisation from motion: the time offset between two cameras' videos from the person's keypoints.

Two cameras started by hand are some frames apart. The person's motion is their common clock, and
the cameras' fixed relative pose is what tells the right pairing of frames: paired at the true
offset, every keypoint of every frame (the whole body, not one joint) lies on the epipolar line of
its partner in the other view; paired at a wrong one, the person has moved in between and they do
not. `estimate_offset` therefore (1) fits each whole-frame lag within `max_offset_s` its own
fundamental matrix (RANSAC, then eight-point on the inliers), (2) keeps the lags that fit nearly
as well as the best (_candidates: a periodic motion fits a stride later as well, and nothing in
the keypoints tells them apart, see CANDIDATE_DEPTH) and takes the best fit unless another pairs
clearly more frames, reporting the others (`alternatives_s`), (3) holds that lag's geometry fixed
and scores the lags about it again by the median Sampson distance (a sharper minimum), refitting
twice, and (4) adjusts the offset to a fraction of a frame together with the geometry
(refine_subframe: keypoints moved along their velocity, no interpolation between frames, which
also pairs videos of different rates). `offsets_of_take` does it for any number of cameras: each
against the first, through the others where a camera never sees the person with the first, every
other pair a check. The cross-correlation of keypoint speeds was tried first and dropped: on the
demo the cameras' speed tracks differ by viewpoint and jitter (cam02 correlated with no other
camera at the true lag), while the epipolar fit does not depend on the viewpoint.

The offset's sign: `offset_s` = the time of an event in camera b's video minus the time of the same
event in camera a's (b started 0.2 s late: -0.2). `confidence` (0..1) is 1 minus the ratio of the
best own-geometry fit near the offset to the best one farther than CONFIDENCE_WINDOW_S from it and
from the other candidates: a low one says that another offset fits nearly as well and the estimate may be wrong (different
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
# The first scan fits every lag its own geometry on at most COARSE_POINTS correspondences (RANSAC
# is the cost; every lag, not every other: the walk's minima are 3-4 frames wide); the later scans
# hold one geometry fixed.
COARSE_POINTS = 600
# A pair whose keypoints fit worse than this times their own best at the offset the other pairs
# imply is named (its own offset disagrees: a wrong candidate, a mistake).
JOINT_MISFIT = 2.0
# A camera's pair with the reference gives its offset when at least this confident (tools.sync's
# refusal threshold); below, the camera is reached through the others.
STAR_MIN_CONFIDENCE = 0.1
# Rounds of the sub-frame refinement at most (refine_subframe; it settles in 1-2 on the renders).
SUBFRAME_ITERATIONS = 4
# A local minimum of the own-geometry cost is a candidate offset when its depth below the curve's
# median is at least CANDIDATE_DEPTH of the deepest one's and its cost at most CANDIDATE_RATIO
# times the least. A person walking a circle a stride later is the same picture seen by a camera
# turned about the circle's centre: the stride's offsets fit one (other) epipolar geometry as well
# as the true one (the walk render: the true offsets' errors 1.5-2.0 px, a stride away 1.1-2.1 px,
# up to 1.63 times better), and so fit any number of cameras. Nothing in the keypoints tells them
# apart; of the candidates the one pairing more than OVERLAP_MARGIN times the best fit's frames is
# taken (the cameras started and stopped closer together) and the others are reported. Chosen on
# the walk render; on the dance the nearest other minima are 1.5-1.9 times the true one's, with
# 40 % fewer frames; on the demo's noisy 100 frames of bowing, 2.4 times.
CANDIDATE_DEPTH, CANDIDATE_RATIO, OVERLAP_MARGIN = 0.5, 1.8, 1.1
# The confidence compares the fit within this of the offset with the best one beyond it.
CONFIDENCE_WINDOW_S = 0.15


class SyncError(ValueError):
    """A take that cannot be synchronised, with the reason."""


class SyncEstimate(NamedTuple):
    offset_s: float          # event time in b minus event time in a
    confidence: float        # 0..1
    error_px: float          # median epipolar (Sampson) distance at the best whole-frame lag
    overlap_s: float         # the common stretch at that lag
    # Other offsets that fit nearly as well (a periodic motion: a step or stride later), with their
    # epipolar errors (px) and common stretches (s); empty when the offset stands alone.
    alternatives_s: tuple = ()
    alternatives_px: tuple = ()
    alternatives_overlap_s: tuple = ()
    variance_s2: float = float("inf")   # the sub-frame offset's variance (refine_subframe's Jacobian), s^2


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


def _moving_pairs(a_kp, fps_a, b_kp, fps_b, offset_s):
    """a's keypoints with b's nearest frame to each of a's frame times + offset, b's keypoints'
    velocity there (central difference, px/s) and the time left from that frame to the target (s):
    b's keypoint at the target time + d is about x_b + (tau + d)·v. No two frames are averaged, so
    the keypoints' noise does not depend on the offset's fraction of a frame (a linear interpolation
    halves its variance at half a frame, and a cost's minimum is drawn there). Returns (x_a, x_b,
    v, tau), one row per keypoint seen in both."""
    target = np.arange(len(a_kp)) / fps_a + offset_s
    j = np.rint(target * fps_b).astype(int)
    inside = (j >= 1) & (j <= len(b_kp) - 2)
    jc = np.clip(j, 1, max(len(b_kp) - 2, 1))
    v = (b_kp[np.minimum(jc + 1, len(b_kp) - 1)] - b_kp[jc - 1]) * (fps_b / 2.0)
    tau = np.broadcast_to((target - jc / fps_b)[:, None], a_kp.shape[:2])
    ok = inside[:, None] & np.isfinite(a_kp).all(-1) & np.isfinite(b_kp[jc]).all(-1) & np.isfinite(v).all(-1)
    return a_kp[ok], b_kp[jc][ok], v[ok], tau[ok]


def refine_subframe(a_kp, fps_a, b_kp, fps_b, offset_s: float, F: np.ndarray,
                    iterations: int = SUBFRAME_ITERATIONS) -> tuple[float, float]:
    """The offset to a fraction of a frame: from `offset_s` (within about a frame) and the geometry
    F fitted there, the offset and F adjusted together (scipy.optimize.least_squares, soft_l1) to
    the Sampson residuals of a's keypoints against b's moved along their velocity to the target
    times (_moving_pairs; the pairs off F by more than RANSAC_PX at the start left out), repeated
    from the new offset while it moves by more than a hundredth of a frame. Adjusting F and the
    offset one after the other does not do: F absorbs part of a time shift and the offset stays
    near its start (the walk render: 0.5 frame off from a start 0.9 frame off, 0.04 jointly).
    Returns (offset s, its variance s^2 from the adjustment's Jacobian: a weight; inf when no
    adjustment could be made)."""
    from scipy.optimize import least_squares

    variance = float("inf")
    for _ in range(iterations):
        x1, xb, v, tau = _moving_pairs(a_kp, fps_a, b_kp, fps_b, offset_s)
        if len(x1) < 15:
            break
        keep = _sampson_px(F, x1, xb + tau[:, None] * v) <= RANSAC_PX
        if keep.sum() < 15:
            break
        x1, xb, v, tau = x1[keep], xb[keep], v[keep], tau[keep]
        # Hartley's normalisation of the pixel coordinates, for the conditioning of F's entries.
        m, sc = np.r_[x1, xb].mean(axis=0), float(np.r_[x1, xb].std())
        N = np.array([[1 / sc, 0, -m[0] / sc], [0, 1 / sc, -m[1] / sc], [0, 0, 1.0]])
        Fn = np.linalg.inv(N).T @ F @ np.linalg.inv(N)
        Fn /= np.linalg.norm(Fn)
        h1 = np.c_[(x1 - m) / sc, np.ones(len(x1))]

        def residuals(p):
            G, d = p[:9].reshape(3, 3), p[9]
            h2 = np.c_[(xb + (tau + d)[:, None] * v - m) / sc, np.ones(len(xb))]
            Gx1, Gtx2 = h1 @ G.T, h2 @ G
            den = np.sqrt(np.maximum(Gx1[:, 0] ** 2 + Gx1[:, 1] ** 2 + Gtx2[:, 0] ** 2 + Gtx2[:, 1] ** 2, 1e-18))
            return np.r_[np.sum(h2 * Gx1, axis=1) / den * sc, (np.sum(p[:9] ** 2) - 1.0) * 100.0]

        sol = least_squares(residuals, np.r_[Fn.ravel(), 0.0], loss="soft_l1", f_scale=2.0, x_scale="jac")
        d = float(sol.x[9])
        F = N.T @ sol.x[:9].reshape(3, 3) @ N
        offset_s += d
        J = sol.jac
        try:
            cov = np.linalg.pinv(J.T @ J) * float(np.mean(sol.fun[:-1] ** 2))
            variance = float(cov[9, 9])
        except np.linalg.LinAlgError:
            variance = float("inf")
        if abs(d) * max(fps_a, fps_b) < 0.01:
            break
    return float(offset_s), variance


def _local_minima(cost: np.ndarray) -> np.ndarray:
    """Indices of the finite local minima of a cost curve (NaN neighbours count as higher)."""
    c = np.where(np.isfinite(cost), cost, np.inf)
    left, right = np.r_[np.inf, c[:-1]], np.r_[c[1:], np.inf]
    return np.nonzero(np.isfinite(c) & (c <= left) & (c <= right))[0]


def _candidates(lags, own_fit, frames):
    """The lags that fit their own geometry nearly as well as the best one (CANDIDATE_DEPTH,
    CANDIDATE_RATIO), one per stretch of CONFIDENCE_WINDOW_S (the best fit of it); the chosen one
    first: the best fit, unless another pairs more than OVERLAP_MARGIN times its frames (then the
    one pairing the most frames), the others after it by fit."""
    finite = own_fit[np.isfinite(own_fit)]
    typical, best = float(np.median(finite)), float(finite.min())
    deep = [int(i) for i in _local_minima(own_fit)
            if typical - own_fit[i] >= CANDIDATE_DEPTH * (typical - best) and own_fit[i] <= CANDIDATE_RATIO * best]
    kept = []
    for i in sorted(deep, key=lambda i: own_fit[i]):
        if all(abs(lags[i] - lags[k]) > CONFIDENCE_WINDOW_S for k in kept):
            kept.append(i)
    most = max(kept, key=lambda i: (frames[i], -own_fit[i]))
    chosen = kept[0] if frames[kept[0]] * OVERLAP_MARGIN >= frames[most] else most
    return [chosen] + [i for i in kept if i != chosen]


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

    def scan(F=None, where=slice(None)):
        cost, frames = np.full(len(lags), np.nan), np.zeros(len(lags), int)
        for i in np.arange(len(lags))[where]:
            cost[i], frames[i] = epipolar_cost(a_kp, fps_a, b_kp, fps_b, lags[i], min_frames, F)
        return cost, frames

    # 1. Each lag its own epipolar geometry: the one the two views share fits best at the true lag,
    # and so may others (a periodic motion: see CANDIDATE_DEPTH).
    own_fit, frames = scan()
    if not np.isfinite(own_fit).any():
        raise SyncError(f"{names[0]} and {names[1]} share no stretch of {min_overlap_s:g} s with the person seen in "
                        f"both within ±{max_offset_s:g} s")
    cands = _candidates(lags, own_fit, frames)
    chosen = cands[0]
    # 2. The cameras do not move: the chosen lag's geometry held fixed, the lags about it again (a
    # sharper minimum: a lag's own fit absorbs part of a wrong pairing), twice.
    near_chosen = np.abs(lags - lags[chosen]) <= CONFIDENCE_WINDOW_S
    best = chosen
    for _ in range(REFITS):
        b_at, ok, _ = _pairs(a_kp, fps_a, b_kp, fps_b, lags[best])
        F = _fit_fundamental(a_kp[ok], b_at[ok])
        cost, _ = scan(F, near_chosen)
        best = int(np.nanargmin(cost))
    # 3. Sub-frame: the offset and the geometry adjusted together (refine_subframe).
    offset, variance = refine_subframe(a_kp, fps_a, b_kp, fps_b, float(lags[best]), F)
    # Confidence: how much better the lags about the offset fit their own geometry than any lag
    # farther away from it and from the other candidates does (a second good fit elsewhere, not
    # explained as the motion repeating: the estimate may be that one's).
    others = [float(lags[i]) for i in cands[1:]]
    near = np.abs(lags - offset) <= CONFIDENCE_WINDOW_S
    away = ~near
    for x in others:
        away &= np.abs(lags - x) > CONFIDENCE_WINDOW_S
    here = np.nanmin(own_fit[near]) if np.isfinite(own_fit[near]).any() else np.nan
    elsewhere = np.nanmin(own_fit[away]) if np.isfinite(own_fit[away]).any() else np.nan
    confidence = float(np.clip(1.0 - here / elsewhere, 0.0, 1.0)) if np.isfinite(here) and np.isfinite(elsewhere) else 0.0
    return SyncEstimate(offset_s=offset, confidence=confidence, error_px=float(own_fit[chosen]),
                        overlap_s=frames[chosen] / fps_a, alternatives_s=tuple(others),
                        alternatives_px=tuple(float(own_fit[i]) for i in cands[1:]),
                        alternatives_overlap_s=tuple(frames[i] / fps_a for i in cands[1:]), variance_s2=variance)


def usable_keypoints(px, conf, name: str, min_confidence: float = 0.5, min_motion: float = 0.05) -> np.ndarray:
    """A camera's keypoints (T, K, 2), NaN below `min_confidence`; SyncError for a camera with no
    person and a person who stands still (motion_extent below `min_motion` torso lengths)."""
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
    return kp


def offset_between(a_px, a_conf, fps_a: float, b_px, b_conf, fps_b: float, names=("a", "b"),
                   max_offset_s: float = 2.0, min_overlap_s: float = 0.5, min_confidence: float = 0.5,
                   min_motion: float = 0.05) -> SyncEstimate:
    """`estimate_offset` from two cameras' keypoints (T, K, 2) and confidences (T, K), refusing a
    camera with no person and a person who stands still in either view (usable_keypoints)."""
    kps = [usable_keypoints(px, conf, name, min_confidence, min_motion)
           for px, conf, name in ((a_px, a_conf, names[0]), (b_px, b_conf, names[1]))]
    return estimate_offset(kps[0], fps_a, kps[1], fps_b, max_offset_s, min_overlap_s, names)


class TakeSync(NamedTuple):
    """Every camera's offset against the first (event time in it minus in the first, s)."""
    offsets_s: dict           # {camera: s}, the reference's 0
    confidence: dict          # {camera: 0..1}: its pair with the reference's, else the weakest on its path
    pairs: dict               # {(a, b): SyncEstimate} of every pair that could be estimated
    residual_frames: dict     # {(a, b): the pair's offset refined from the implied one minus it, in a's frames}
    ambiguous: dict           # {camera: other offsets (s) that fit about as well (periodic motion)}
    dropped: dict             # {(a, b): why the pair could not be checked (or estimated)}


def offsets_of_take(kps, rates, names, max_offset_s: float = 2.0, min_overlap_s: float = 0.5) -> TakeSync:
    """The offsets of any number of cameras from their usable keypoints (usable_keypoints) and rates.

    Every pair of cameras is estimated (estimate_offset; a pair that shares too little is left
    out). Each camera takes its offset from its pair with the first camera (the reference) when
    that pair's confidence is at least STAR_MIN_CONFIDENCE; the others are joined along the most
    confident pairs (a camera that never sees the person at the same time as the reference is
    reached through the others). Every other pair is then refined from the offset so implied
    (refine_subframe) and its disagreement with it reported (`residual_frames`): a check, not
    averaged in. Averaging the pairs by least squares was tried: on the dance render the pairs
    with the back view (cam3) come out a frame off each (the detector's left/right swaps) and
    pulled cam3 0.7 frame off where its pair with cam1 alone is within 0.2. A pair whose own fit at
    the implied offset is far off its best (more than JOINT_MISFIT times its error) is named in
    `dropped`."""
    n = len(names)
    if n < 2:
        raise ValueError(f"give 2 or more cameras, got {n}")
    pairs, failed = {}, {}
    for i in range(n):
        for j in range(i + 1, n):
            try:
                pairs[(i, j)] = estimate_offset(kps[i], rates[i], kps[j], rates[j], max_offset_s, min_overlap_s,
                                                (names[i], names[j]))
            except SyncError as e:
                failed[(i, j)] = str(e)
    offset, conf, joined = {0: 0.0}, {0: 1.0}, {0}
    for k in range(1, n):
        est = pairs.get((0, k))
        if est is not None and est.confidence >= STAR_MIN_CONFIDENCE:
            offset[k], conf[k] = est.offset_s, est.confidence
            joined.add(k)
    # The rest along the most confident pairs (Prim's tree from the cameras joined).
    while len(joined) < n:
        edges = [(est.confidence, i, j) for (i, j), est in pairs.items() if (i in joined) != (j in joined)]
        if not edges:
            lost = [names[k] for k in range(n) if k not in joined]
            why = "; ".join(failed.get((0, k), "") for k in range(n) if k not in joined)
            raise SyncError(f"{', '.join(lost)}: no stretch shared with {names[0]} or a camera synchronised to it "
                            f"({why})" if why else f"{', '.join(lost)}: shares no stretch with the other cameras")
        c, i, j = max(edges)
        est = pairs[(i, j)]
        if i in joined:
            offset[j], conf[j] = offset[i] + est.offset_s, min(conf[i], c)
            joined.add(j)
        else:
            offset[i], conf[i] = offset[j] - est.offset_s, min(conf[j], c)
            joined.add(i)
    residual, dropped = {}, {}
    for (i, j), est in pairs.items():
        implied = offset[j] - offset[i]
        b_at, ok, _ = _pairs(kps[i], rates[i], kps[j], rates[j], implied)
        F = _fit_fundamental(kps[i][ok], b_at[ok])
        if F is None:
            dropped[(names[i], names[j])] = "no epipolar geometry at the implied offset"
            continue
        fit = float(np.median(_sampson_px(F, kps[i][ok], b_at[ok])))
        if fit > JOINT_MISFIT * est.error_px:
            dropped[(names[i], names[j])] = (f"its keypoints fit {fit:.1f} px at the offset the others imply, "
                                             f"against {est.error_px:.1f} px at its own")
            continue
        d, _ = refine_subframe(kps[i], rates[i], kps[j], rates[j], implied, F)
        residual[(names[i], names[j])] = (d - implied) * rates[i]
    ambiguous = {names[k]: tuple(pairs[(0, k)].alternatives_s) for k in range(1, n)
                 if (0, k) in pairs and pairs[(0, k)].alternatives_s}
    return TakeSync({names[k]: offset[k] for k in range(n)}, {names[k]: conf[k] for k in range(1, n)},
                    {(names[i], names[j]): e for (i, j), e in pairs.items()}, residual, ambiguous,
                    {**dropped, **{(names[i], names[j]): why for (i, j), why in failed.items()}})


def offsets_of_tracks(tracks, rates, names, min_confidence: float = 0.5, max_offset_s: float = 2.0,
                      min_overlap_s: float = 0.5, labels=None) -> TakeSync:
    """offsets_of_take from each camera's detector output: `tracks` [(keypoints px (T, K, 2),
    confidences (T, K))], one per camera of `names` (the first the reference), its usable keypoints
    only (usable_keypoints: a camera with no person or a person standing still is a SyncError naming
    it, or its `labels` entry: camera and file)."""
    kps = [usable_keypoints(px, conf, label, min_confidence) for (px, conf), label in zip(tracks, labels or names)]
    return offsets_of_take(kps, rates, names, max_offset_s, min_overlap_s)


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



def offsets_from_file(path: str | Path, cameras) -> dict[str, float]:
    """Each of `cameras`' offset against the first (relative_offset) from a sync file (load_sync);
    a camera the file does not name is an error saying which cameras it has."""
    _, offsets = load_sync(path)
    return {c: relative_offset(offsets, cameras[0], c, str(path)) for c in cameras}

def matching_frames(frames_other: int, fps_other: float, times_s: np.ndarray, offset_s: float) -> np.ndarray:
    """Indices of another camera's frames nearest the reference's `times_s` (s) given that camera's
    offset (its event time minus the reference's); -1 where it has no frame within half a period."""
    pos = (np.asarray(times_s, np.float64) + offset_s) * fps_other
    idx = np.rint(pos).astype(int)
    return np.where((idx >= 0) & (idx < frames_other) & (np.abs(pos - idx) <= 0.5 + 1e-9), idx, -1)
