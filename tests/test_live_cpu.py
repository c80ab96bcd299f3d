"""The live stages' cheaper arithmetic (issue #28) against the straightforward way, on the rendered walk.

- motion.curves.outliers._small_median against np.median;
- motion.curves.outliers.detect_outliers (the points seen in the same frames judged together,
  _detect_group) against each point judged alone (the reference below: the per-point detection as it
  was written before, step for step), on the render's true keypoints with noise, bursts and missing
  samples: live as graphs/live_fast.yaml's outlier stage does it (each frame judged from the 0.5 s
  window before it) and offline (the whole take at once); and that node itself (graphs/live_fast.yaml's
  outliers in its own process) flagging each frame as each point judged alone would.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
WALK = ROOT.parent / "shared" / "data" / "render" / "walk" / "truth.csv"

pytestmark = pytest.mark.skipif(not WALK.exists(), reason=f"the rendered walk's truth is not there ({WALK})")


def _walk():
    """(t (N,), points (N, K, 3)) the render's true keypoints."""
    data = np.genfromtxt(WALK, delimiter=",", names=True)
    t = data["time"]
    cols = [c for c in data.dtype.names if c != "time"]
    pts = np.stack([data[c] for c in cols], axis=1).reshape(len(t), -1, 3)
    return t, pts


def _damaged(seed: int):
    """The walk with 5 mm noise, bursts of 1-3 frames 10-40 cm off and missing samples (some points
    missing together, as a frame without a partner loses all)."""
    rng = np.random.default_rng(seed)
    t, pts = _walk()
    pts = pts + rng.normal(0.0, 0.005, pts.shape)
    n, k, _ = pts.shape
    for _ in range(25):
        f, p, length = rng.integers(0, n - 3), rng.integers(0, k), rng.integers(1, 4)
        pts[f:f + length, p] += rng.normal(0.0, 0.25, 3)
    valid = rng.random((n, k)) > 0.05
    valid[rng.random(n) < 0.05] = False          # lost frames: every point
    return t, np.where(valid[..., None], pts, np.nan), valid


# ---- the straightforward reference: each point alone (the module's per-point loop before issue #28) ----

def _reference_one(times, track, ok, max_burst, n_sigma, floor_m, reference_cutoff_hz, max_iter, max_gap_s,
                   lost_edges, ends_at_line_scale=True):
    from motion.curves.outliers import _beside_lost_frames, _reference_spline, running_repeated_median
    from motion.curves.splines import MIN_SEGMENT_SAMPLES, valid_segments

    n = track.shape[0]
    mask = np.zeros(n, dtype=bool)
    idx = np.flatnonzero(ok)
    if idx.size < 2 * max_burst + 3:
        return mask
    x, t = track[idx], times[idx]

    def scale(r):
        med = np.median(r, axis=0)
        return np.maximum(1.4826 * np.median(np.abs(r - med), axis=0), 1e-4)

    def classify(residual, inliers, beyond=None, sigma_beyond=None):
        sigma = np.broadcast_to(scale(residual[inliers] if inliers.sum() >= 8 else residual), residual.shape)
        if beyond is not None:      # the samples the spline extrapolates to: at no less than the line's scale
            sigma = np.where(beyond[:, None], np.maximum(sigma, sigma_beyond), sigma)
        return (np.linalg.norm(residual / sigma, axis=1) > n_sigma) & (np.linalg.norm(residual, axis=1) > floor_m)

    def extrapolated(keep):
        """The samples outside the time span of every piece of the kept samples the spline fits."""
        inside = np.zeros(t.size, dtype=bool)
        for seg in valid_segments(t, keep, max_gap_s):
            if seg.size >= MIN_SEGMENT_SAMPLES:
                inside[(t >= t[seg[0]]) & (t <= t[seg[-1]])] = True
        return ~inside

    reference = running_repeated_median(t, x, 2 * max_burst)
    for seg in valid_segments(t, np.ones(t.size, dtype=bool), max_gap_s):
        if (0 < seg[0] or seg[-1] < t.size - 1) and seg.size >= 2 * max_burst + 3:
            reference[seg] = running_repeated_median(t[seg], x[seg], 2 * max_burst)
    outlier = classify(x - reference, np.ones(idx.size, dtype=bool))
    line_sigma = scale(x - reference)
    sparse = _beside_lost_frames(t, lost_edges, max_burst)
    outlier &= ~sparse
    for _ in range(max_iter):
        keep = ~outlier
        fitted = _reference_spline(t, x, keep, reference_cutoff_hz, max_gap_s, reference)
        for i in np.flatnonzero(sparse & keep):
            alone = keep.copy()
            alone[i] = False
            fitted[i] = _reference_spline(t, x, alone, reference_cutoff_hz, max_gap_s, reference, at=[i])[0]
        if ends_at_line_scale:
            new = classify(x - fitted, keep, extrapolated(keep), line_sigma)
        else:
            new = classify(x - fitted, keep)
        if np.array_equal(new, outlier):
            break
        outlier = new
    mask[idx[outlier]] = True
    return mask


def _reference(times, positions, valid, judged=None, max_burst=4, n_sigma=5.0, floor_m=0.05,
               reference_cutoff_hz=10.0, max_iter=5, max_gap_s=0.25, ends_at_line_scale=True):
    from motion.curves.outliers import lost_frame_edges

    positions = np.asarray(positions, np.float64)
    ok = np.asarray(valid, bool) & np.isfinite(positions).all(axis=-1)
    mask = np.zeros(ok.shape, bool)
    lost = lost_frame_edges(times, ok, max_gap_s)
    points = range(ok.shape[1]) if judged is None else np.flatnonzero(ok[judged].any(axis=0))
    for k in points:
        mask[:, k] = _reference_one(times, positions[:, k], ok[:, k], max_burst, n_sigma, floor_m,
                                    reference_cutoff_hz, max_iter, max_gap_s, lost, ends_at_line_scale)
    return mask


def _node_ends(p) -> bool:
    """The outlier node's ends_at_line_scale for its params (nodes/outlier_filter.py: off live where a frame
    is decided no more than max_burst frames behind the newest, the window's newest end no end of the take)."""
    settle = p["max_burst"] + 1 if p.get("settle", -1) < 0 else p["settle"]
    return not p.get("live", False) or settle > p["max_burst"]


# ---- _small_median ------------------------------------------------------------------------

def test_small_median_is_numpys():
    from motion.curves.outliers import _small_median

    _, pts = _walk()
    for k in (1, 2, 7, 8, 15, 16):
        a = pts[:k, :4]
        for axis in range(a.ndim):
            assert np.array_equal(_small_median(a, axis), np.median(a, axis=axis))
    a = pts[:9, :2].copy()
    a[3, 1, 2] = np.nan
    assert np.array_equal(_small_median(a), np.median(a, axis=0), equal_nan=True)


# ---- detect_outliers against each point alone ------------------------------------------------------

def test_outliers_live_windows_as_each_point_alone():
    """graphs/live_fast.yaml's outlier stage: each frame judged from the window_s before it, the
    points seen in that frame, max_burst 2, the extrapolated samples at the spline's scale as the node
    judges them (settle 0: ends_at_line_scale off); the same masks as each point judged alone, and
    outliers found; with the rule on too (the offline stage's), the same as each point alone."""
    from motion.curves.outliers import detect_outliers

    g = yaml.safe_load((ROOT / "graphs" / "live_fast.yaml").read_text())
    p = next(n for n in g["nodes"] if n["id"] == "outliers")["params"]
    assert p["live"] and p["settle"] == 0 and p["stride"] == 1
    assert _node_ends(p) is False
    found = {False: 0, True: 0}
    for ends in (False, True):
        kw = {"max_burst": p["max_burst"], "ends_at_line_scale": ends}
        for seed in (0, 1):
            t, pts, valid = _damaged(seed)
            for i in range(10, len(t)):
                a = int(np.searchsorted(t, t[i] - p["window_s"], side="left"))
                judged = np.zeros(i + 1 - a, bool)
                judged[-1] = True
                w = slice(a, i + 1)
                got = detect_outliers(t[w], pts[w], valid[w], judged=judged, **kw)
                ref = _reference(t[w], pts[w], valid[w], judged=judged, **kw)
                assert np.array_equal(got, ref), (ends, seed, i)
                found[ends] += int(got[-1].sum())
    assert found[False] >= 10 and found[True] >= 10, found


def test_outliers_offline_as_each_point_alone():
    """The whole take at once (graphs/video.yaml's stage, max_burst 4, the extrapolated samples at no less
    than the line's scale): the same masks; the rule off, too."""
    from motion.curves.outliers import detect_outliers

    for seed in (2, 3):
        t, pts, valid = _damaged(seed)
        got = detect_outliers(t, pts, valid)
        assert np.array_equal(got, _reference(t, pts, valid)) and got.sum() >= 10
        off = detect_outliers(t, pts, valid, ends_at_line_scale=False)
        assert np.array_equal(off, _reference(t, pts, valid, ends_at_line_scale=False)) and off.sum() >= 10
        # every point seen in every frame: one group of all, still each point's own mask
        full = np.where(np.isfinite(pts), pts, _walk()[1])
        every = np.ones_like(valid)
        got = detect_outliers(t, full, every)
        assert np.array_equal(got, _reference(t, full, every)) and got.sum() >= 10


def test_the_live_outlier_node_flags_as_each_point_alone():
    """graphs/live_fast.yaml's outlier node in its own process, fed the damaged walk frame by frame
    (bus.harness.feed_edge): each frame's OUTLIER flags are those of each point judged alone over the
    window the node holds when the frame arrives (the frames within window_s of the one before it), the
    extrapolated samples judged as the node judges them (settle 0: at the spline's own scale)."""
    from bus.harness import feed_edge
    from msgs import Flag
    from nodes.common import keypoint_frame

    data_names = np.genfromtxt(WALK, delimiter=",", names=True, max_rows=1).dtype.names
    names = [c[:-1] for c in data_names[1::3]]
    t, pts, valid = _damaged(4)
    g = yaml.safe_load((ROOT / "graphs" / "live_fast.yaml").read_text())
    p = next(n for n in g["nodes"] if n["id"] == "outliers")["params"]
    window_s = p["window_s"]
    frames = [keypoint_frame(names, t[i:i + 1], pts[i:i + 1], valid[i:i + 1], np.ones((1, len(names))))
              for i in range(len(t))]
    run = feed_edge(ROOT / "graphs" / "live_fast.yaml", "outliers", {"keypoints": frames})
    assert run.returncode == 0, run.log
    out = run.outputs["keypoints"]
    assert len(out) == len(t)
    found = 0
    for i, m in enumerate(out):
        a = 0 if i == 0 else int(np.searchsorted(t, t[i - 1] - window_s - 1e-9, side="left"))
        while a < i and t[i - 1] - t[a] > window_s:
            a += 1
        judged = np.zeros(i + 1 - a, bool)
        judged[-1] = True
        ref = _reference(t[a:i + 1], pts[a:i + 1], valid[a:i + 1], judged=judged, max_burst=p["max_burst"],
                         ends_at_line_scale=_node_ends(p))[-1]
        got = np.asarray(m.flags)[0] == Flag.OUTLIER
        assert np.array_equal(got, ref), i
        assert np.array_equal(np.asarray(m.valid)[0], valid[i] & ~ref), i
        found += int(got.sum())
    assert found >= 10
