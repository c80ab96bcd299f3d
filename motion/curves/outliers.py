"""Gross-outlier detection on effector tracks: which samples are not where the effector was.

This module owns the seed's "remove points far from the trajectory" step, made robust: per
effector, a sample is an outlier when it lies far from a *robust reference trajectory* built
from its neighbours in time, not from the clip as a whole. A detector that locks onto the wrong
blob produces bursts of several consecutive wrong frames, so the reference must ignore bursts:

1. A running repeated-median line over ``4 * max_burst + 1`` valid samples (two bursts in one
   window are still less than half of it) gives a first reference that bursts cannot drag and
   that follows a moving effector without lag; samples far from it are set aside.
   The line is drawn within each piece of the track between gaps longer than ``max_gap_s``, so
   the samples at the edge of a long gap are judged by their own side of it.
2. A smoothing cubic spline (cut-off ``reference_cutoff_hz``, :mod:`motion.curves.splines`) is fitted
   to the samples not set aside and every valid sample is tested against it again, so samples
   the first reference set aside wrongly come back, and bursts it missed show up.
   This repeats until the set of outliers stops changing (at most ``max_iter`` times).
   A sample outside the span of the kept samples (before the first or after the last of its
   piece: a take's first or last frames, the edge of a long gap) is *extrapolated* there, and the
   spline's own noise scale, which measures how closely it passes through the samples it was fitted
   to (a few millimetres at 30 fps), says nothing of how far it misses beyond them: such a sample is
   judged at the larger of that scale and the first reference's (the line's residuals, how far a
   local model misses this track). (At a take's start a foot swinging at 5 m/s and slowing to its
   stance is no line over 17 samples: the line set its right first frames aside and the spline,
   extrapolated one or two frames over the swing, missed them by 0.1-0.15 m, far beyond its 3-5 mm.)
   The line's scale is the whole track's, over all its samples: a scale over the line's own kept
   samples (or its window's near the end) was tried and is wrong both ways: the right swinging
   samples the line sets aside are exactly what it cannot follow, so leaving them out shrinks the
   scale that judges them, and a window's scale near a swing or burst grows with it and lets the
   burst through. A live window whose newest frame is decided on arrival (settle 0) turns the rule
   off (``ends_at_line_scale``): its newest end is no end of the take. A right sample kept at a
   gap's edge can make the gap short enough for the output spline to bridge (bench/RESULTS.md,
   "The outlier filter at a take's ends, landed").

Beside a stretch of *lost frames* (longer than ``max_gap_s`` in which no point at all was seen: a
camera or its detector down, the person out of view), a point often has only a few samples before
its own next miss. The line's window, shifted to keep its size, then reaches far past them and
misses a moving effector by centimetres, so the first reference does not judge those samples
(fewer than half a window within half a window's time, within that reach of the lost stretch);
the spline judges each of them with itself left out (a spline through a lone sample at a
track's edge passes through it, right or wrong). A point the detector misses on its own, with the
other points seen, is not beside lost frames: its spotty stretches keep the first reference.

A sample is an outlier when its residual, scaled per coordinate by a robust noise scale (1.4826
x MAD of the inliers' residuals), has a length above ``n_sigma`` AND its length in metres is
above ``floor_m`` (so a very clean track does not make every small wobble an outlier).

Outliers are *marked* (returned as a mask for the caller to clear from ``valid``); no frame is
dropped and no value is overwritten. Works on a whole clip or on a window; in a live window the
decisions for the last ``max_burst + 1`` samples are provisional (the samples after them that
would expose a burst have not arrived yet), so a live node should settle a sample's decision
only once it is that far behind the window's newest sample.
"""
from __future__ import annotations

import functools

import numpy as np

from motion.curves.tracks import check_tracks
from motion.curves.splines import MIN_SEGMENT_SAMPLES, smoothing_lambda, smoothing_spline, valid_segments

__all__ = ["OutlierError", "detect_outliers", "lost_frame_edges", "running_repeated_median", "settle_lag_samples"]

# Robust scale of a Gaussian from its median absolute deviation.
_MAD_TO_SIGMA = 1.4826
# Rows of the running repeated median computed at once (bounds its memory for long clips).
_RRM_CHUNK_ROWS = 256


class OutlierError(ValueError):
    """Bad input to outlier detection (shapes or parameters)."""


def _window_starts(n: int, width: int) -> np.ndarray:
    """Start index of each sample's window of ``width`` rows: centred, shifted inward at the ends."""
    return np.clip(np.arange(n) - width // 2, 0, max(n - width, 0))


@functools.lru_cache(maxsize=64)
def _others(width: int) -> np.ndarray:
    """Pairs (i, j) with j != i: for each i, the other width-1 samples of the window (W, W-1)."""
    out = np.array([[j for j in range(width) if j != i] for i in range(width)], dtype=np.intp)
    out.flags.writeable = False
    return out


def running_repeated_median(times: np.ndarray, values: np.ndarray, half_width: int) -> np.ndarray:
    """Robust local line through (N, D) ``values``, evaluated at each sample's own time.

    Each sample gets the repeated-median regression line (Siegel: slope = median over i of the
    median over j of the pairwise slopes; intercept = median of the detrended values) of the
    2*half_width+1 samples around it; at the ends the window is shifted inward, not cut, so it
    always holds that many samples. It breaks down only when half a window is wrong, and unlike a
    running median it follows a moving effector without lagging (the robust filter of Davies,
    Fried and Gather 2004 for on-line signals). Assumes finite values.
    """
    times = np.asarray(times, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    n = times.size
    width = min(2 * half_width + 1, n)
    starts = _window_starts(n, width)
    others = _others(width)
    intercept = np.empty(values.shape, dtype=np.float64)
    # Rows in chunks: the pairwise slopes are (rows, W, W-1, D), so a long clip in one piece would
    # need hundreds of MB; chunks keep them in cache (twice as fast) with the same result.
    for a in range(0, n, _RRM_CHUNK_ROWS):
        b = min(a + _RRM_CHUNK_ROWS, n)
        idx = starts[a:b, None] + np.arange(width)                    # (C, W)
        tw = times[idx] - times[a:b, None]                            # times relative to the sample
        yw = values[idx]                                              # (C, W, D)
        dt = tw[:, others] - tw[:, :, None]                           # (C, W, W-1): t_j - t_i
        dy = yw[:, others, :] - yw[:, :, None, :]                     # (C, W, W-1, D)
        slope = _small_median(_small_median(dy / dt[..., None], axis=2), axis=1)   # (C, D)
        intercept[a:b] = _small_median(yw - slope[:, None, :] * tw[..., None], axis=1)
    return intercept  # the line at t = the sample's own time


def settle_lag_samples(max_burst: int = 4) -> int:
    """How many samples behind the newest one a live window's decision becomes final."""
    return int(max_burst) + 1


def _small_median(a: np.ndarray, axis: int = 0) -> np.ndarray:
    """np.median(a, axis) of a small array, the same values bit for bit (the middle one, or the two
    middle ones' sum halved), by one sort instead of np.median's partition and checks (a live window
    calls it ~100 times a frame; np.median's overhead was most of it). A NaN: np.median's."""
    s = np.sort(a, axis=axis)
    k = s.shape[axis]
    if k == 0 or np.isnan(np.take(s, -1, axis)).any():
        return np.median(a, axis=axis)
    if k % 2:
        return np.take(s, k // 2, axis)
    return (np.take(s, k // 2 - 1, axis) + np.take(s, k // 2, axis)) / 2


def _robust_sigma(residuals: np.ndarray, minimum: float) -> np.ndarray:
    """Per-coordinate noise scale of (K, 3) residuals: 1.4826 * MAD, never below ``minimum``."""
    med = _small_median(residuals)
    sigma = _MAD_TO_SIGMA * _small_median(np.abs(residuals - med))
    return np.maximum(sigma, minimum)


def _reference_spline(t, x, keep, cutoff_hz, max_gap_s, fallback, at=None):
    """Smoothing-spline reference through the kept samples, evaluated at every sample time (or
    only at the samples ``at``, an index array: the segments farther than max_gap_s from all of
    them are not fitted; the values there are the same as the whole evaluation's).

    Unlike the output fit, the reference is extrapolated from the nearest segment over the
    samples set aside at a segment's ends (the first frames of a clip are tested too); samples
    more than max_gap_s from any segment keep the ``fallback`` reference.
    """
    at = np.arange(t.size) if at is None else np.asarray(at)
    ta = t[at]
    reference = fallback[at].copy()
    distance = np.full(ta.size, np.inf)
    for seg in valid_segments(t, keep, max_gap_s):
        if seg.size < MIN_SEGMENT_SAMPLES:
            continue
        ts = t[seg]
        d = np.maximum(ts[0] - ta, 0.0) + np.maximum(ta - ts[-1], 0.0)
        use = (d < distance) & (d <= max_gap_s)
        if use.any():
            lam = smoothing_lambda(cutoff_hz, float(_small_median(np.diff(ts))))
            reference[use] = smoothing_spline(ts, x[seg], lam)(ta[use])
            distance[use] = d[use]
    return reference


def _spanned(t: np.ndarray, keep: np.ndarray, max_gap_s: float) -> np.ndarray:
    """(M,) the samples (at times ``t``) within the time span of a piece of the ``keep`` samples that
    _reference_spline fits (its gaps no longer than max_gap_s, at least MIN_SEGMENT_SAMPLES): where the
    spline interpolates; elsewhere it is extrapolated (or not fitted)."""
    inside = np.zeros(t.size, dtype=bool)
    for seg in valid_segments(t, keep, max_gap_s):
        if seg.size >= MIN_SEGMENT_SAMPLES:
            inside |= (t >= t[seg[0]]) & (t <= t[seg[-1]])
    return inside


def lost_frame_edges(times: np.ndarray, valid: np.ndarray, max_gap_s: float) -> np.ndarray:
    """Times of the frames beside each stretch of lost frames: the last frame seen before and the
    first seen after a stretch longer than ``max_gap_s`` in which no point of ``valid`` (N, E) was
    seen, the take's ends included (a camera that starts late or stops early)."""
    seen = valid.any(axis=1)
    if not seen.any():
        return np.empty(0)
    # the pieces of the take between such stretches (the splines' own gap rule); its first and last
    # rows join in, so that a lost start or end is a gap too, but are no frame that was seen
    bounded = seen.copy()
    bounded[[0, -1]] = True
    pieces = valid_segments(times, bounded, max_gap_s)
    beside = [p[-1] for p in pieces[:-1]] + [p[0] for p in pieces[1:]]
    return np.unique(times[[i for i in beside if seen[i]]])


def _beside_lost_frames(t, edges, max_burst):
    """Samples (at times ``t``) within the first reference's reach of a stretch of lost frames
    (``edges``: lost_frame_edges) with fewer than half a window of samples in that reach: the line's
    window, shifted to keep its size, then reaches far past them."""
    if edges.size == 0 or t.size < 2:
        return np.zeros(t.size, dtype=bool)
    reach = 2 * max_burst * float(np.median(np.diff(t))) * (1 + 1e-6)      # half a window's time
    near = np.searchsorted(t, t + reach, side="right") - np.searchsorted(t, t - reach, side="left")
    beside = np.abs(t[:, None] - edges[None, :]).min(axis=1) <= reach
    return beside & (near < 2 * max_burst + 1)


def _detect_group(times, tracks, ok, max_burst, n_sigma, floor_m, reference_cutoff_hz, max_iter, max_gap_s,
                  lost_edges=np.empty(0), ends_at_line_scale=True):
    """Outlier mask (N, G) for G points' (N, G, 3) tracks seen in the same frames ``ok`` (N,);
    ``lost_edges``: the times beside stretches of lost frames (lost_frame_edges).

    Each point is judged alone (the module docstring), the G at once: every step is column by column
    (the line's medians, the spline's banded solves, the noise scale's medians), so a point's mask is
    the one it gets by itself, bit for bit; the points whose samples set aside agree share each
    spline fit. A live window of ~20 points seen in the same frames costs one point's Python steps."""
    n, g = tracks.shape[:2]
    mask = np.zeros((n, g), dtype=bool)
    idx = np.flatnonzero(ok)
    if idx.size < 2 * max_burst + 3:
        return mask  # too few samples to tell a burst from the motion
    x = tracks[idx]                     # (M, G, 3)
    t = times[idx]
    m = idx.size
    # Tiny scale floor so that a noise-free track does not divide by zero.
    sigma_floor = 1e-4

    def classify(residual, inliers, beyond=None, sigma_beyond=None):
        """(M, g) outliers of (M, g, 3) residuals, the g points sharing their inliers (M,); the samples
        `beyond` (M,) judged at no less than the (g, 3) scale `sigma_beyond`."""
        sigma = _robust_sigma(residual[inliers] if inliers.sum() >= 8 else residual, sigma_floor)
        if beyond is not None:
            sigma = np.where(beyond[:, None, None], np.maximum(sigma, sigma_beyond), sigma)
        scaled = np.linalg.norm(residual / sigma, axis=-1)
        metres = np.linalg.norm(residual, axis=-1)
        return (scaled > n_sigma) & (metres > floor_m)

    # 1. running repeated-median line over the valid samples only (a window wide enough that
    #    two bursts in it are still fewer than half its samples), within each piece of the track
    #    between gaps longer than max_gap_s: a line drawn across such a gap (the person out of
    #    view, a camera or its detector down) joins motion it knows nothing of, and the samples at
    #    the gap's edges would be set aside for not lying on it. A piece too short to tell a burst
    #    in alone keeps the line through its neighbours.
    flat = x.reshape(m, -1)
    reference = running_repeated_median(t, flat, 2 * max_burst)
    for seg in valid_segments(t, np.ones(t.size, dtype=bool), max_gap_s):
        if 0 < seg[0] or seg[-1] < t.size - 1:
            if seg.size >= 2 * max_burst + 3:
                reference[seg] = running_repeated_median(t[seg], flat[seg], 2 * max_burst)
    reference = reference.reshape(x.shape)
    outlier = classify(x - reference, np.ones(m, dtype=bool))          # (M, G)
    line_sigma = _robust_sigma(x - reference, sigma_floor)              # (G, 3): how far the line misses
    # the few samples beside lost frames are left to step 2 (module docstring)
    sparse = _beside_lost_frames(t, lost_edges, max_burst)
    outlier &= ~sparse[:, None]

    # 2. spline reference from the inliers; re-test every sample; each point until its outliers stop
    #    changing (at most max_iter fits), the points with the same samples set aside fitted together.
    active = np.ones(g, dtype=bool)
    for _ in range(max_iter):
        cols = np.flatnonzero(active)
        if cols.size == 0:
            break
        patterns: dict = {}
        for c in cols:
            patterns.setdefault(outlier[:, c].tobytes(), []).append(c)
        for members in patterns.values():
            members = np.array(members)
            keep = ~outlier[:, members[0]]
            xs, ref = x[:, members], reference[:, members]
            fitted = _reference_spline(t, xs, keep, reference_cutoff_hz, max_gap_s, ref)
            for i in np.flatnonzero(sparse & keep):         # each judged with itself left out
                alone = keep.copy()
                alone[i] = False
                fitted[i] = _reference_spline(t, xs, alone, reference_cutoff_hz, max_gap_s, ref, at=[i])[0]
            # the samples the spline extrapolates to are judged at the line's scale too (module docstring)
            beyond = ~_spanned(t, keep, max_gap_s) if ends_at_line_scale else None
            new = classify(xs - fitted, keep, beyond, line_sigma[members])
            same = (new == outlier[:, members]).all(axis=0)
            active[members[same]] = False
            outlier[:, members[~same]] = new[:, ~same]
    mask[idx] = outlier
    return mask


def detect_outliers(times, positions, valid, max_burst: int = 4, n_sigma: float = 5.0,
                    floor_m: float = 0.05, reference_cutoff_hz: float = 10.0, max_iter: int = 5,
                    max_gap_s: float = 0.25, judged=None, ends_at_line_scale: bool = True) -> np.ndarray:
    """Mask (N, 5) of gross outliers among the valid samples of effector tracks.

    times (N,) s strictly increasing; positions (N, E, 3) m (NaN where missing); valid (N, E).
    max_burst: the longest run of consecutive wrong frames the reference must ignore.
    n_sigma: threshold on the residual scaled by the robust noise scale; floor_m: minimum
    residual in metres for an outlier. reference_cutoff_hz: smoothing of the reference spline.
    max_gap_s: gaps the reference spline may bridge. Invalid samples are never marked.
    judged (N,) bool: the frames whose mask is used (a live window's frames being decided); a
    point with no valid sample there is not judged (its mask there is all False anyway).
    ends_at_line_scale: the samples the reference spline extrapolates to judged at no less than the
    first reference's scale (the module docstring); a live window whose frames are decided before the
    samples that would expose a burst have come (its newest end no end of the take) turns it off.
    """
    times, positions, valid = check_tracks(times, positions, valid, OutlierError)
    n, e, _ = positions.shape
    if int(max_burst) != max_burst or max_burst < 1:
        raise OutlierError(f"max_burst: expected a whole number of frames >= 1, got {max_burst!r}")
    for name, v in (("n_sigma", n_sigma), ("reference_cutoff_hz", reference_cutoff_hz)):
        if not (np.isfinite(v) and v > 0):
            raise OutlierError(f"{name}: expected a positive number, got {v!r}")
    if not (np.isfinite(floor_m) and floor_m >= 0):
        raise OutlierError(f"floor_m: expected metres >= 0, got {floor_m!r}")
    ok = valid  # check_tracks has already made non-finite positions invalid
    mask = np.zeros((n, e), dtype=bool)
    lost = lost_frame_edges(times, ok, float(max_gap_s))
    points = range(e) if judged is None else np.flatnonzero(ok[np.asarray(judged, bool)].any(axis=0))
    groups: dict = {}       # the points seen in the same frames, judged together (_detect_group)
    for k in points:
        groups.setdefault(ok[:, k].tobytes(), []).append(k)
    for members in groups.values():
        mask[:, members] = _detect_group(times, positions[:, members], ok[:, members[0]], int(max_burst),
                                         float(n_sigma), float(floor_m), float(reference_cutoff_hz), int(max_iter),
                                         float(max_gap_s), lost, bool(ends_at_line_scale))
    return mask
