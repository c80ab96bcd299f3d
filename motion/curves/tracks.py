"""Effector tracks as every curve stage takes them: times, positions and validity, checked once;
values at other times; the distance of tracks from a ground truth, their jitter (RMS acceleration)
and their lag behind it (the measures of issue #27's "smooth without lag")."""
from __future__ import annotations

import numpy as np

def check_tracks(times, positions, valid, error: type[Exception] = ValueError):
    """Effector tracks as the stages take them: times (N,) strictly increasing, positions (N, E, 3),
    valid (N, E). Returns float/bool arrays, with non-finite positions made invalid; a wrong shape
    or time raises `error` naming the argument."""
    times = np.asarray(times, dtype=np.float64)
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[2] != 3:
        raise error(f"positions: expected shape (N, E, 3), got {positions.shape}")
    n, e, _ = positions.shape
    if times.shape != (n,):
        raise error(f"times: expected shape ({n},) to match positions, got {times.shape}")
    if n > 1 and not np.all(np.diff(times) > 0):
        bad = int(np.flatnonzero(~(np.diff(times) > 0))[0]) + 1
        raise error(f"times: must increase strictly; index {bad} does not")
    valid = np.asarray(valid, dtype=bool)
    if valid.shape != (n, e):
        raise error(f"valid: expected shape ({n}, {e}) to match positions, got {valid.shape}")
    return times, positions, valid & np.all(np.isfinite(positions), axis=2)


def values_at(t_src, v_src, t_dst) -> np.ndarray:
    """Linear interpolation of (N, ...) values at t_dst; NaN outside t_src."""
    v_src = np.asarray(v_src, dtype=np.float64)
    flat = v_src.reshape(len(t_src), -1)
    out = np.stack([np.interp(t_dst, t_src, flat[:, c], left=np.nan, right=np.nan) for c in range(flat.shape[1])], 1)
    return out.reshape((len(t_dst),) + v_src.shape[1:])


def effector_accuracy(times, positions, truth_times, truth_positions, scale: float = 1.0) -> dict:
    """Effector positions (N, E, 3; NaN where invalid) against a ground truth at its own times, the
    truth times `scale` (a pipeline scales about the world origin): effector_rmse_mm over the samples
    both have, effector_coverage the share of the truth's samples the positions have. {} when none."""
    true = values_at(np.asarray(truth_times, dtype=np.float64), truth_positions, np.asarray(times, dtype=np.float64))
    true = true * scale
    err = np.linalg.norm(np.asarray(positions, dtype=np.float64) - true, axis=-1)
    ok = np.isfinite(err)
    if not ok.any():
        return {}
    return {"effector_rmse_mm": float(1000 * np.sqrt(np.mean(err[ok] ** 2))),
            "effector_coverage": float(ok[np.isfinite(true).all(axis=-1)].mean())}


# The largest lag (frames, either way) lag_frames looks for.
MAX_LAG_FRAMES = 6


def acceleration_rms(points, fps: float) -> np.ndarray:
    """(...,) RMS of each point's acceleration (m/s² for metres) over time (axis 0 of (T, ..., 3)),
    from second differences, over the frames where three in a row are given (NaN rows left out).
    The output's against the truth's is the jitter ratio (a ratio: the same at any frame rate)."""
    p = np.asarray(points, dtype=np.float64)
    acc = (p[2:] - 2 * p[1:-1] + p[:-2]) * fps * fps
    a = np.linalg.norm(acc, axis=-1)
    return np.sqrt(np.nanmean(a * a, axis=0))


def lag_frames(out, truth, max_lag: int = MAX_LAG_FRAMES) -> float:
    """The shift (frames; > 0: `out` late) of the largest cross-correlation of the velocities of one
    point's tracks (T, 3), each less its mean, sub-frame by a parabola through the peak; NaN without
    enough frames (more than 10 at every shift) where both are given."""
    vo, vt = np.diff(np.asarray(out, dtype=np.float64), axis=0), np.diff(np.asarray(truth, dtype=np.float64), axis=0)
    vo = vo - np.nanmean(vo, axis=0)
    vt = vt - np.nanmean(vt, axis=0)
    lags = np.arange(-max_lag, max_lag + 1)
    c = []
    for s in lags:
        a, b = (vo[s:], vt[:len(vt) - s]) if s >= 0 else (vo[:s], vt[-s:])
        ok = np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1)
        c.append(float(np.sum(a[ok] * b[ok]) / max(ok.sum(), 1)) if ok.sum() > 10 else np.nan)
    c = np.array(c)
    if not np.isfinite(c).any():
        return float("nan")
    i = int(np.nanargmax(c))
    if 0 < i < len(c) - 1 and np.isfinite(c[i - 1]) and np.isfinite(c[i + 1]):
        den = c[i - 1] - 2 * c[i] + c[i + 1]
        return float(lags[i] + (0.5 * (c[i - 1] - c[i + 1]) / den if den < 0 else 0.0))
    return float(lags[i])
