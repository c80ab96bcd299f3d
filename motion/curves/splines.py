"""Cubic B-spline fitting of sampled tracks: gap filling, smoothing, resampling, and its live form.

This module owns the seed's "fit B-splines to the valid samples" step (for positions and, later,
for joint angles): one smoothing cubic spline per column and per *segment* of valid data. A
segment ends where the valid samples are more than ``max_gap_s`` apart; gaps shorter than that
are bridged by the spline, longer ones stay invalid in the output (nothing is invented across
them). The splines are cubic smoothing splines (natural cubic splines with a knot at every
sample, the solution scipy's ``make_smoothing_spline`` computes; here by Reinsch's banded
algorithm, :func:`smoothing_spline`), minimising

    sum_i (y_i - f(t_i))^2 + lam * integral f''(t)^2 dt.

How ``lam`` is chosen:

- ``smoothing="gcv"``: generalised cross-validation, per column and per segment
  (:func:`gcv_lambda`: the same criterion as scipy's lam=None, computed exactly and faster).
- ``cutoff_hz=fc``: for samples spaced h apart the penalised fit acts like the linear filter
  H(f) = 1 / (1 + lam * h * (2*pi*f)^4) (the sum over samples is ~ integral / h; solve in
  Fourier). That is exactly the magnitude of a 2nd-order Butterworth low-pass run forwards and
  backwards (Woltring 1986), with H(fc) = 1/2; so lam = 1 / (h * (2*pi*fc)^4). See
  :func:`smoothing_lambda`.
- ``smoothing=<float>``: that lam; ``smoothing=None``: lam = 0, the interpolating natural spline.

Robust fitting (``robust_k`` > 0, :func:`robust_smoothing_spline`): the same spline with a weight per
sample, sum_i w_i (y_i - f(t_i))^2 + lam * integral f''^2, the weights Huber's (1 within ``robust_k``
robust sigmas of the fit, sigma = 1.4826 x the residuals' median; k sigma / |r| beyond) re-chosen
from the fit ROBUST_ITERATIONS times and scaled to a mean of 1, so that lam keeps its cut-off and only
a sample far off its neighbours (a detector's bad stretch the earlier stages kept) counts less: a
video detector's error is heavy-tailed, and one bad sample pulls a least-squares fit into a bump.
The weights judge a sample by its distance from the fit, so they can only tell a bad run from the
right samples beside it while the run is short against the spline's reach: a run of wrong samples
as long as the fit's own width (six frames at 4.5 Hz and 30 fps) is followed by the least-squares
fit, the right samples beside it are then the ones far off, and the weights take *them* for the
outliers and pull the fit further into the run. Where that happens, the samples in it
(:func:`ambiguous_stretches`: stretches where most samples within AMBIGUOUS_HALF_WINDOW_S are far
off, AMBIGUOUS_FAR_WEIGHT, and the weighted fit has left the least-squares one by more than
AMBIGUOUS_DEPARTURE_SIGMAS robust sigmas) keep weight 1: there the fit is least squares'
(bench/RESULTS.md "The hands: the robust spline beside a long wrong run (issue #25)").

Live use (:class:`LaggedSplineFitter`, :func:`fit_lagged`): the output for a sample time t is the
same kind of fit computed only from the samples in [t - history_s, t + lag_s], so it is available
``lag_s`` seconds after t. It differs from the offline fit by (1) the natural end condition
(f'' = 0) imposed just ``lag_s`` after t instead of at the end of the clip, (2) the history
cut ``history_s`` before t, (3) with GCV, lam chosen per window from fewer samples (a fixed
``cutoff_hz`` keeps lam constant, which makes the live output steadier). As lag_s and history_s
grow the live output converges to the offline one (tests/test_splines.py measures this).
``lag_frames`` > 0 counts the lag in samples instead: the output for t once that many samples after
it have come, fitted with them (a camera's stamps jitter around its frame period; a lag in seconds
of one period then waits for one frame or two, a lag of one frame waits for one).
"""
from __future__ import annotations

from collections import deque

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.linalg import solveh_banded
from scipy.optimize import minimize_scalar

__all__ = [
    "SplineError", "smoothing_lambda", "fit_bspline", "fit_positions", "resample_uniform",
    "LaggedSplineFitter", "fit_lagged", "valid_segments", "gcv_lambda", "smoothing_spline",
    "robust_smoothing_spline", "ambiguous_stretches",
]

# Fewest samples a segment needs for a cubic smoothing spline (scipy needs at least 5).
MIN_SEGMENT_SAMPLES = 5
# GCV works on blocks of at most this many samples (its cost grows with the cube of the block).
GCV_BLOCK_SAMPLES = 600
# GCV looks at no more than this many blocks of a segment (evenly spread; see gcv_lambda).
GCV_MAX_BLOCKS = 4
# Robust fitting: how many times the Huber weights are re-chosen from the fit (its change after the
# third is small: the weights of a bad sample have settled).
ROBUST_ITERATIONS = 3
# ... and the least weight a sample keeps (the banded solve divides by it).
ROBUST_MIN_WEIGHT = 1e-3
# A stretch where the weights are not to be trusted (robust_smoothing_spline): more than
# AMBIGUOUS_FRACTION of the samples within AMBIGUOUS_HALF_WINDOW_S of a sample far off the fit (Huber
# weight below AMBIGUOUS_FAR_WEIGHT: beyond k / 0.15 robust sigmas, 4.7 at the video graph's k 0.7),
# and the weighted fit there more than AMBIGUOUS_DEPARTURE_SIGMAS from least squares' (chosen on the
# rendered walk, the dance held out: bench/RESULTS.md "The hands: the robust spline beside a long wrong run").
AMBIGUOUS_HALF_WINDOW_S = 0.2
AMBIGUOUS_FRACTION = 0.4
AMBIGUOUS_FAR_WEIGHT = 0.15
AMBIGUOUS_DEPARTURE_SIGMAS = 4.0
# Output times this close to a segment's first/last sample still belong to it (float round-off).
_TIME_TOL = 1e-9


class SplineError(ValueError):
    """Bad input to a spline fit: shapes, times or parameters."""


def smoothing_lambda(cutoff_hz: float, sample_interval_s: float) -> float:
    """lam of the smoothing spline whose response is 1/(1 + (f/fc)^4), i.e. 1/2 at ``cutoff_hz``."""
    if not (np.isfinite(cutoff_hz) and cutoff_hz > 0):
        raise SplineError(f"cutoff_hz: expected a positive frequency in Hz, got {cutoff_hz!r}")
    if not (np.isfinite(sample_interval_s) and sample_interval_s > 0):
        raise SplineError(f"sample interval: expected a positive number of seconds, got {sample_interval_s!r}")
    return 1.0 / (sample_interval_s * (2.0 * np.pi * cutoff_hz) ** 4)


def _check_times(times: np.ndarray, name: str = "times") -> np.ndarray:
    times = np.asarray(times, dtype=np.float64)
    if times.ndim != 1:
        raise SplineError(f"{name}: expected a 1-D array of seconds, got shape {times.shape}")
    if not np.all(np.isfinite(times)):
        bad = int(np.flatnonzero(~np.isfinite(times))[0])
        raise SplineError(f"{name}: non-finite time at index {bad}")
    if times.size > 1 and np.any(np.diff(times) <= 0):
        bad = int(np.flatnonzero(np.diff(times) <= 0)[0]) + 1
        raise SplineError(f"{name}: times must increase strictly; index {bad} ({times[bad]!r}) "
                          f"does not follow {times[bad - 1]!r}")
    return times


def valid_segments(times: np.ndarray, valid: np.ndarray, max_gap_s: float) -> list[np.ndarray]:
    """Indices of the valid samples, split where consecutive valid samples are > max_gap_s apart."""
    idx = np.flatnonzero(valid)
    if idx.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(times[idx]) > max_gap_s + _TIME_TOL) + 1
    return np.split(idx, breaks)


def smoothing_spline(times, values, lam, weights=None) -> CubicSpline:
    """The cubic smoothing spline of values (n, D) or (n,) at strictly increasing times (n >= 3).

    Minimises sum_i (y_i - f(t_i))^2 + lam * integral f''^2, the same problem and solution as
    scipy's make_smoothing_spline(t, y, lam=lam) (a natural cubic spline with a knot at every
    sample), solved by Reinsch's O(n) banded algorithm (Green and Silverman 1994, sec. 2.3.3):
    (R + lam Q^T Q) gamma = Q^T y, fitted knot values g = y - lam Q gamma. The result is the
    natural cubic interpolant of g, returned as a CubicSpline (evaluate it like a BSpline).
    lam: a scalar, or one value per column. scipy's version costs ~10x more per call (Python loops),
    which matters for the live fitter that refits a window at every sample.
    weights (n,) > 0, optional: minimise sum_i w_i (y_i - f(t_i))^2 + lam * integral f''^2 instead
    (Green and Silverman sec. 3.5: W^-1 in place of the identity, (R + lam Q^T W^-1 Q) gamma = Q^T y,
    g = y - lam W^-1 Q gamma).
    """
    t = np.asarray(times, dtype=np.float64)
    y = np.asarray(values, dtype=np.float64)
    one = y.ndim == 1
    y2 = y[:, None] if one else y.reshape(y.shape[0], -1)
    n = t.size
    if n < 3 or y2.shape[0] != n:
        raise SplineError(f"smoothing_spline: need at least 3 samples matching times ({n}), got shape {y.shape}")
    lam = np.broadcast_to(np.asarray(lam, dtype=np.float64), (y2.shape[1],))
    if np.any(~np.isfinite(lam)) or np.any(lam < 0):
        raise SplineError(f"smoothing_spline: lam must be finite and >= 0, got {lam!r}")
    if weights is None:
        inv_w = np.ones(n)
    else:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (n,) or not np.all(np.isfinite(w)) or np.any(w <= 0):
            raise SplineError(f"smoothing_spline: weights must be {n} finite numbers > 0, got shape {w.shape}")
        inv_w = 1.0 / w
    h = np.diff(t)
    # Columns of Q (second divided differences): rows j, j+1, j+2 hold q0, q1, q2.
    q0, q2 = 1.0 / h[:-1], 1.0 / h[1:]
    q1 = -q0 - q2
    qty = q0[:, None] * y2[:-2] + q1[:, None] * y2[1:-1] + q2[:, None] * y2[2:]     # Q^T y (n-2, D)
    # Upper banded storage of the symmetric pentadiagonal Q^T Q and tridiagonal R.
    qtq = np.zeros((3, n - 2))    # Q^T W^-1 Q
    qtq[2] = q0 ** 2 * inv_w[:-2] + q1 ** 2 * inv_w[1:-1] + q2 ** 2 * inv_w[2:]
    qtq[1, 1:] = q1[:-1] * q0[1:] * inv_w[1:-2] + q2[:-1] * q1[1:] * inv_w[2:-1]
    qtq[0, 2:] = q2[:-2] * q0[2:] * inv_w[2:-2]
    r = np.zeros((3, n - 2))
    r[2] = (h[:-1] + h[1:]) / 3.0
    r[1, 1:] = h[1:-1] / 6.0
    g = y2.copy()
    for value in np.unique(lam):
        if value == 0.0:
            continue  # interpolation: g = y
        cols = np.flatnonzero(lam == value)
        gamma = solveh_banded(r + value * qtq, qty[:, cols])
        lq = value * gamma
        # g = y - lam W^-1 Q gamma
        g[:-2, cols] -= (q0 * inv_w[:-2])[:, None] * lq
        g[1:-1, cols] -= (q1 * inv_w[1:-1])[:, None] * lq
        g[2:, cols] -= (q2 * inv_w[2:])[:, None] * lq
    g = g[:, 0] if one else g.reshape(y.shape)
    return CubicSpline(t, g, axis=0, bc_type="natural")


def ambiguous_stretches(times, far, half_window_s: float = AMBIGUOUS_HALF_WINDOW_S,
                        fraction: float = AMBIGUOUS_FRACTION) -> list[np.ndarray]:
    """Index arrays of the stretches of samples where far-off samples crowd: every sample within
    ``half_window_s`` of a sample whose window (the samples within half_window_s of it, itself
    included) holds more than ``fraction`` far ones (``far`` (n,) bool), joined where they touch."""
    t = np.asarray(times, dtype=np.float64)
    far = np.asarray(far, dtype=bool)
    lo = np.searchsorted(t, t - half_window_s - _TIME_TOL, side="left")
    hi = np.searchsorted(t, t + half_window_s + _TIME_TOL, side="right")
    count = np.concatenate([[0], np.cumsum(far)])
    dense = (count[hi] - count[lo]) > fraction * (hi - lo)
    cover = np.zeros(t.size + 1, dtype=int)
    np.add.at(cover, lo[dense], 1)
    np.add.at(cover, hi[dense], -1)
    idx = np.flatnonzero(np.cumsum(cover)[:-1] > 0)
    return [] if idx.size == 0 else np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)


def robust_smoothing_spline(times, values, lam, k: float, iterations: int = ROBUST_ITERATIONS,
                            departure_sigmas: float = AMBIGUOUS_DEPARTURE_SIGMAS) -> CubicSpline:
    """smoothing_spline with Huber weights per sample, re-chosen from the fit ``iterations`` times.

    A sample's residual is its row's distance from the fit (values (n, D): the norm over the D
    columns, one point's coordinates); sigma = 1.4826 x the residuals' median; its weight is 1 within
    k sigma and k sigma / |r| beyond (Huber), at least ROBUST_MIN_WEIGHT, the weights scaled to a
    mean of 1 (lam keeps its meaning: the cut-off of smoothing_lambda). k > 0.
    A stretch where far-off samples crowd (:func:`ambiguous_stretches` of the samples below
    AMBIGUOUS_FAR_WEIGHT) and the weighted fit has left the least-squares fit by more than
    ``departure_sigmas`` sigmas keeps weight 1 from then on (a wrong run as long as the fit's width:
    the weights would take the right samples beside it for the outliers; the module docstring).
    departure_sigmas 0: no such stretch (Huber's weights alone).
    """
    if not (np.isfinite(k) and k > 0):
        raise SplineError(f"robust k: expected a positive number of robust sigmas, got {k!r}")
    if not (np.isfinite(departure_sigmas) and departure_sigmas >= 0):
        raise SplineError(f"departure_sigmas: expected robust sigmas >= 0 (0: off), got {departure_sigmas!r}")
    y = np.asarray(values, dtype=np.float64)
    y2 = y[:, None] if y.ndim == 1 else y.reshape(y.shape[0], -1)
    t = np.asarray(times, dtype=np.float64)
    w = np.ones(t.size)
    kept = np.zeros(t.size, dtype=bool)     # samples of an ambiguous stretch: weight 1
    least_squares = None
    for _ in range(int(iterations)):
        fit = smoothing_spline(t, y2, lam, w)(t)
        if least_squares is None:
            least_squares = fit
        r = np.linalg.norm(y2 - fit, axis=1)
        sigma = 1.4826 * float(np.median(r))
        if not sigma > 0:
            break     # an exact fit at half the samples or more: nothing to weigh
        huber = np.minimum(1.0, k * sigma / np.maximum(r, 1e-300))
        if departure_sigmas > 0:
            departure = np.linalg.norm(fit - least_squares, axis=1)
            for stretch in ambiguous_stretches(t, huber < AMBIGUOUS_FAR_WEIGHT):
                if departure[stretch].max() > departure_sigmas * sigma:
                    kept[stretch] = True
            huber[kept] = 1.0
        w = np.maximum(huber, ROBUST_MIN_WEIGHT)
        w /= w.mean()
    return smoothing_spline(t, y, lam, w)


def _penalty_eigen(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigen-decomposition (k, U) of the natural cubic spline's penalty matrix K = Q R^-1 Q^T.

    The smoothing spline's values at the knots are g = (I + lam K)^-1 y (Green and Silverman's
    Reinsch form: Q holds the second divided differences, R the tridiagonal Gram matrix of the
    second derivatives), so in K's eigenbasis every lam is a diagonal shrinkage.
    """
    h = np.diff(t)
    n = t.size
    q = np.zeros((n, n - 2))
    j = np.arange(n - 2)
    q[j, j] = 1.0 / h[:-1]
    q[j + 1, j] = -1.0 / h[:-1] - 1.0 / h[1:]
    q[j + 2, j] = 1.0 / h[1:]
    r = np.diag((h[:-1] + h[1:]) / 3.0) + np.diag(h[1:-1] / 6.0, 1) + np.diag(h[1:-1] / 6.0, -1)
    k_matrix = q @ np.linalg.solve(r, q.T)
    k, u = np.linalg.eigh(0.5 * (k_matrix + k_matrix.T))
    return np.clip(k, 0.0, None), u


def _gcv_block(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """GCV-optimal lam per column of y (n, D) for one block of samples at times t."""
    n = t.size
    k, u = _penalty_eigen(t)
    z2 = (u.T @ y) ** 2                                   # (n, D) squared coordinates in K's basis
    h = float(np.median(np.diff(t)))

    def score(log_lam: float, col: slice | int = slice(None)):
        lk = np.exp(log_lam) * k
        shrink = lk / (1.0 + lk)                          # 1 - the hat matrix's eigenvalues
        rss = (shrink ** 2) @ z2[:, col] / n
        dof_left = np.sum(shrink) / n                     # 1 - trace(A) / n
        return rss / dof_left ** 2

    # Search the lam of cut-offs between 0.05 Hz and the Nyquist frequency, in log lam.
    lo = np.log(smoothing_lambda(0.5 / h, h))
    hi = np.log(smoothing_lambda(0.05, h))
    grid = np.linspace(lo, hi, 97)
    scores = np.stack([score(g) for g in grid])           # (G, D)
    out = np.empty(y.shape[1])
    for c in range(y.shape[1]):
        i = int(np.argmin(scores[:, c]))
        a, b = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
        best = minimize_scalar(lambda g: score(g, c), bounds=(a, b), method="bounded",
                               options={"xatol": 1e-4})
        out[c] = np.exp(best.x if best.fun <= scores[i, c] else grid[i])
    return out


def gcv_lambda(times, values) -> np.ndarray:
    """Generalised cross-validation choice of lam for each column of values (N, D) or (N,).

    Minimises GCV(lam) = n * RSS(lam) / (n - trace A(lam))^2 over the natural cubic smoothing
    spline with a knot at every sample (the spline make_smoothing_spline fits), exactly, from one
    eigen-decomposition of the penalty matrix, on a log-lam grid refined by a bounded search.
    (scipy's own lam=None search does the same criterion with a linear-scale bound of (0, n) and a
    slow pure-Python trace; this is faster and resolves the small lam of densely sampled data.)
    Long inputs are cut into blocks of GCV_BLOCK_SAMPLES and the choices of at most
    GCV_MAX_BLOCKS of them, evenly spread, are combined by their median in log lam: lam reflects
    the signal and noise spectra, not the clip's length.
    """
    t = _check_times(times)
    y = np.asarray(values, dtype=np.float64)
    one = y.ndim == 1
    y = y[:, None] if one else y
    if y.shape[0] != t.size or t.size < MIN_SEGMENT_SAMPLES:
        raise SplineError(f"values: need at least {MIN_SEGMENT_SAMPLES} rows matching times ({t.size}), "
                          f"got shape {np.shape(values)}")
    blocks = max(1, int(round(t.size / GCV_BLOCK_SAMPLES)))
    edges = np.linspace(0, t.size, blocks + 1).astype(int)
    # At most GCV_MAX_BLOCKS of them, spread evenly over the input: the cost of a long clip stays
    # that of a few blocks (each is O(block^3)), and lam is a median over them anyway.
    pick = np.unique(np.linspace(0, blocks - 1, min(blocks, GCV_MAX_BLOCKS)).round().astype(int))
    logs = np.stack([np.log(_gcv_block(t[edges[k]:edges[k + 1]], y[edges[k]:edges[k + 1]])) for k in pick])
    lam = np.exp(np.median(logs, axis=0))
    return lam[0] if one else lam


def _resolve_lambda(smoothing, cutoff_hz):
    """What the fit uses for lam: None (GCV per segment), "cutoff", a float, or a (D,) array."""
    if cutoff_hz is not None:
        if not (isinstance(smoothing, str) and smoothing == "gcv"):
            raise SplineError("cutoff_hz sets the smoothing itself; leave smoothing at 'gcv' when giving it "
                              f"(got smoothing={smoothing!r})")
        smoothing_lambda(cutoff_hz, 1.0)  # validates the frequency
        return "cutoff"
    if smoothing is None:
        return 0.0
    if isinstance(smoothing, str):
        if smoothing != "gcv":
            raise SplineError(f"smoothing: expected 'gcv', a non-negative number or None, got {smoothing!r}")
        return None
    lam = np.asarray(smoothing, dtype=np.float64)
    if lam.ndim > 1 or not np.all(np.isfinite(lam)) or np.any(lam < 0):
        raise SplineError(f"smoothing: a numeric lam must be finite and >= 0 (a number or one per column), "
                          f"got {smoothing!r}")
    return float(lam) if lam.ndim == 0 else lam


def _fit_columns(times, values, valid_rows, out_times, lam_spec, cutoff_hz, max_gap_s, fitted, ok, cols,
                 robust_k=0.0):
    """Fit columns ``cols`` that share the validity ``valid_rows``; write into fitted/ok."""
    for seg in valid_segments(times, valid_rows, max_gap_s):
        if seg.size < MIN_SEGMENT_SAMPLES:
            continue  # too short for a cubic; its output stays invalid
        t = times[seg]
        inside = (out_times >= t[0] - _TIME_TOL) & (out_times <= t[-1] + _TIME_TOL)
        if not inside.any():
            continue
        y = values[np.ix_(seg, cols)]
        if isinstance(lam_spec, str):
            lam = smoothing_lambda(cutoff_hz, float(np.median(np.diff(t))))
        elif lam_spec is None:
            lam = gcv_lambda(t, y)
        elif np.ndim(lam_spec) == 1:
            lam = lam_spec[cols]
        else:
            lam = lam_spec
        at = np.clip(out_times[inside], t[0], t[-1])
        spline = robust_smoothing_spline(t, y, lam, robust_k) if robust_k > 0 else smoothing_spline(t, y, lam)
        fitted[np.ix_(inside, cols)] = spline(at)
        ok[np.ix_(inside, cols)] = True


def fit_bspline(times, values, valid, out_times, smoothing="gcv", cutoff_hz=None, max_gap_s=0.25, robust_k=0.0):
    """Fit cubic smoothing B-splines to the valid samples and evaluate them at ``out_times``.

    times (N,) s, strictly increasing; values (N, D) or (N,); valid (N,) shared by all columns, or
    (N, D) per column (NaN values count as invalid either way); out_times (M,) s.
    smoothing: "gcv" | lam >= 0 (or one per column, shape (D,)) | None (interpolate); cutoff_hz: choose lam from a cut-off
    frequency instead (see the module docstring). max_gap_s: the longest run without valid
    samples that the spline may bridge. robust_k > 0: Huber weights (robust_smoothing_spline), a
    sample's residual the norm over the columns fitted together (those of one validity pattern).

    Returns (fitted, valid_out): fitted has values' trailing shape with M rows (NaN where
    invalid); valid_out is (M,) when valid was (N,) and (M, D) when it was (N, D). An output time
    is valid when it lies within a segment (first to last valid sample, no gap > max_gap_s) of at
    least MIN_SEGMENT_SAMPLES samples; the spline is never extrapolated.
    """
    times = _check_times(times)
    out_times = np.atleast_1d(np.asarray(out_times, dtype=np.float64))
    if out_times.ndim != 1 or not np.all(np.isfinite(out_times)):
        raise SplineError(f"out_times: expected a 1-D array of finite seconds, got shape {out_times.shape}")
    values = np.asarray(values, dtype=np.float64)
    one_column = values.ndim == 1
    if one_column:
        values = values[:, None]
    if values.ndim != 2 or values.shape[0] != times.size:
        raise SplineError(f"values: expected shape ({times.size},) or ({times.size}, D), got {values.shape}")
    n, d = values.shape
    valid = np.asarray(valid, dtype=bool)
    shared = valid.ndim == 1
    if shared and valid.shape != (n,) or not shared and valid.shape != (n, d):
        raise SplineError(f"valid: expected shape ({n},) or ({n}, {d}), got {valid.shape}")
    if not (np.isfinite(max_gap_s) and max_gap_s >= 0):
        raise SplineError(f"max_gap_s: expected seconds >= 0, got {max_gap_s!r}")
    if not (np.isfinite(robust_k) and robust_k >= 0):
        raise SplineError(f"robust_k: expected robust sigmas >= 0 (0: least squares), got {robust_k!r}")
    lam_spec = _resolve_lambda(smoothing, cutoff_hz)
    if np.ndim(lam_spec) == 1 and lam_spec.shape != (d,):
        raise SplineError(f"smoothing: one lam per column needs {d} values, got {lam_spec.shape[0]}")

    finite = np.isfinite(values)
    per_column = (valid[:, None] if shared else valid) & finite
    m = out_times.size
    fitted = np.full((m, d), np.nan)
    ok = np.zeros((m, d), dtype=bool)
    # Columns with the same validity pattern (the three coordinates of an effector) share the
    # segments and are fitted in one batched call.
    patterns: dict[bytes, list[int]] = {}
    for c in range(d):
        patterns.setdefault(np.packbits(per_column[:, c]).tobytes(), []).append(c)
    for cols in patterns.values():
        _fit_columns(times, values, per_column[:, cols[0]], out_times, lam_spec, cutoff_hz, max_gap_s,
                     fitted, ok, cols, robust_k)

    if shared:
        # A row is valid only if every column could be fitted there (NaN columns poison it).
        ok_rows = ok.all(axis=1)
        fitted[~ok_rows] = np.nan
        ok_out = ok_rows
    else:
        ok_out = ok
    if one_column:
        return fitted[:, 0], (ok_out if shared else ok_out[:, 0])
    return fitted, ok_out


def fit_positions(times, positions, valid, out_times=None, smoothing="gcv", cutoff_hz=None, max_gap_s=0.25,
                  robust_k=0.0):
    """fit_bspline for effector tracks: positions (N, 5, 3), valid (N, 5) -> ((M, 5, 3), (M, 5)).

    Each effector's three coordinates share its validity. out_times defaults to ``times``.
    robust_k > 0: each point fitted with its own Huber weights (robust_smoothing_spline: its residual
    the distance from its fit), not batched with the points that share its validity.
    """
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[2] != 3:
        raise SplineError(f"positions: expected shape (N, E, 3), got {positions.shape}")
    n, e, _ = positions.shape
    valid = np.asarray(valid, dtype=bool)
    if valid.shape != (n, e):
        raise SplineError(f"valid: expected shape ({n}, {e}) to match positions, got {valid.shape}")
    out_times = np.asarray(times if out_times is None else out_times, dtype=np.float64)
    if robust_k > 0:
        # one point at a time: its weights are its own (fit_bspline weighs the columns it fits together)
        parts = [fit_bspline(times, positions[:, k], valid[:, k], out_times, smoothing=smoothing,
                             cutoff_hz=cutoff_hz, max_gap_s=max_gap_s, robust_k=robust_k) for k in range(e)]
        fitted = np.stack([f for f, _ in parts], axis=1)
        ok = np.stack([o for _, o in parts], axis=1)     # fit_bspline left NaN where not ok
        return fitted, ok
    fitted, ok = fit_bspline(times, positions.reshape(n, 3 * e), np.repeat(valid, 3, axis=1), out_times,
                             smoothing=smoothing, cutoff_hz=cutoff_hz, max_gap_s=max_gap_s)
    ok = ok.reshape(-1, e, 3).all(axis=2)
    fitted = fitted.reshape(-1, e, 3)
    fitted[~ok] = np.nan
    return fitted, ok


def resample_uniform(times, rate=None) -> np.ndarray:
    """A uniform time grid from times[0] over the span of ``times`` at ``rate`` Hz.

    The default rate is the input's median sample rate. The grid starts at times[0] and ends at
    the last grid point not after times[-1].
    """
    times = _check_times(times)
    if times.size < 2:
        raise SplineError(f"times: need at least 2 samples to resample, got {times.size}")
    if rate is None:
        rate = 1.0 / float(np.median(np.diff(times)))
    if not (np.isfinite(rate) and rate > 0):
        raise SplineError(f"rate: expected a positive number of Hz, got {rate!r}")
    count = int(np.floor((times[-1] - times[0]) * rate + 1e-9)) + 1
    return times[0] + np.arange(count) / rate


class LaggedSplineFitter:
    """The spline fit as a live stage with a fixed lag.

    Push samples as they arrive; the output for a sample time t is emitted once a sample at or
    after t + lag_s has arrived, computed from the buffered samples in [t - history_s, t + lag_s]
    only (see the module docstring for how this differs from the offline fit). ``flush`` emits
    the outputs still pending at the end of a stream, from the samples there are.
    Each output is (t, fitted (D,), valid (D,) or bool) with valid shaped as pushed.
    ``lag_frames`` > 0: due once that many samples after t have come instead (lag_s unused),
    fitted from t - history_s to the newest. ``pass_short``: a valid sample the fit gives no value
    for (its stretch in the window shorter than MIN_SEGMENT_SAMPLES: a stream that drops frames)
    leaves as it came, not invalid.

    With GCV smoothing, lam (one per column) is re-chosen from the current window every
    ``gcv_interval_s`` seconds of output and held in between (0: at every output), so that the
    cost per sample is one banded solve, not a GCV search.
    """

    def __init__(self, lag_s: float, history_s: float = 1.0, smoothing="gcv", cutoff_hz=None,
                 max_gap_s: float = 0.25, gcv_interval_s: float = 0.5, lag_frames: int = 0,
                 pass_short: bool = False):
        if not (np.isfinite(lag_s) and lag_s >= 0):
            raise SplineError(f"lag_s: expected seconds >= 0, got {lag_s!r}")
        if int(lag_frames) != lag_frames or lag_frames < 0:
            raise SplineError(f"lag_frames: expected a whole number of samples >= 0, got {lag_frames!r}")
        self.lag_frames = int(lag_frames)
        self.pass_short = bool(pass_short)
        if not (np.isfinite(history_s) and history_s > 0):
            raise SplineError(f"history_s: expected seconds > 0, got {history_s!r}")
        _resolve_lambda(smoothing, cutoff_hz)  # fail early on bad smoothing parameters
        self.lag_s, self.history_s = float(lag_s), float(history_s)
        self.smoothing, self.cutoff_hz, self.max_gap_s = smoothing, cutoff_hz, float(max_gap_s)
        self._times: deque = deque()
        self._values: deque = deque()
        self._valid: deque = deque()
        self._pending: deque = deque()  # sample times still waiting for their output
        self._shared: bool | None = None
        if not (np.isfinite(gcv_interval_s) and gcv_interval_s >= 0):
            raise SplineError(f"gcv_interval_s: expected seconds >= 0, got {gcv_interval_s!r}")
        self.gcv_interval_s = float(gcv_interval_s)
        self._gcv = cutoff_hz is None and isinstance(smoothing, str) and smoothing == "gcv"
        self._lam: np.ndarray | None = None   # held GCV lam per column
        self._lam_time = -np.inf

    def push(self, time: float, values, valid) -> list:
        """Add one sample; returns the outputs that became due (possibly none)."""
        values = np.atleast_1d(np.asarray(values, dtype=np.float64))
        valid = np.asarray(valid, dtype=bool)
        shared = valid.ndim == 0
        if self._shared is None:
            self._shared = shared
        elif shared != self._shared:
            raise SplineError("valid: every push must give the same form (one flag or one per column)")
        if self._times and not time > self._times[-1]:
            raise SplineError(f"time {time!r} does not follow the previous sample at {self._times[-1]!r}")
        if self._values and values.shape != self._values[0].shape:
            raise SplineError(f"values: expected shape {self._values[0].shape}, got {values.shape}")
        self._times.append(float(time))
        self._values.append(values)
        self._valid.append(valid)
        self._pending.append(float(time))
        out = []
        # every sample pushed after the first pending one is pending too (outputs leave in order)
        while self._pending and (len(self._pending) > self.lag_frames if self.lag_frames
                                 else self._pending[0] + self.lag_s <= time + _TIME_TOL):
            out.append(self._emit(self._pending.popleft()))
        self._forget(time)
        return out

    def flush(self) -> list:
        """Outputs for the samples still pending (end of stream)."""
        out = [self._emit(t) for t in self._pending]
        self._pending.clear()
        return out

    def _forget(self, newest: float) -> None:
        oldest_needed = (self._pending[0] if self._pending else newest) - self.history_s
        while self._times and self._times[0] < oldest_needed - _TIME_TOL:
            self._times.popleft()
            self._values.popleft()
            self._valid.popleft()

    def _emit(self, t: float):
        times = np.fromiter(self._times, dtype=np.float64)
        keep = times >= t - self.history_s - _TIME_TOL
        if not self.lag_frames:    # lag_frames: every sample up to the newest
            keep &= times <= t + self.lag_s + _TIME_TOL
        values = np.stack(list(self._values))[keep]
        valid = np.stack(list(self._valid))[keep]
        smoothing = self.smoothing
        if self._gcv:
            if self._lam is None or t - self._lam_time >= self.gcv_interval_s - _TIME_TOL:
                lam = self._window_gcv(times[keep], values, valid)
                if lam is not None:
                    self._lam, self._lam_time = lam, t
            if self._lam is not None:
                smoothing = self._lam
        fitted, ok = fit_bspline(times[keep], values, valid, np.array([t]), smoothing=smoothing,
                                 cutoff_hz=self.cutoff_hz, max_gap_s=self.max_gap_s)
        fitted, ok = fitted[0], ok[0]
        if self.pass_short:
            at = int(np.flatnonzero(np.abs(times[keep] - t) <= _TIME_TOL)[0])
            own = np.broadcast_to(valid[at], ok.shape) & np.isfinite(values[at])
            fitted, ok = np.where(ok, fitted, np.where(own, values[at], fitted)), ok | own
        return t, fitted, (bool(np.all(ok)) if self._shared else ok)


    def _window_gcv(self, times, values, valid):
        """GCV lam per column from the longest segment of each column in the window, or None."""
        d = values.shape[1]
        per_column = (valid[:, None] if valid.ndim == 1 else valid) & np.isfinite(values)
        lam = np.full(d, np.nan) if self._lam is None else self._lam.copy()
        # Columns with one validity pattern (an effector's coordinates) share one GCV search.
        groups: dict[bytes, list[int]] = {}
        for c in range(d):
            groups.setdefault(np.packbits(per_column[:, c]).tobytes(), []).append(c)
        for cols in groups.values():
            segs = [s for s in valid_segments(times, per_column[:, cols[0]], self.max_gap_s)
                    if s.size >= MIN_SEGMENT_SAMPLES]
            if segs:
                seg = max(segs, key=len)
                lam[cols] = gcv_lambda(times[seg], values[np.ix_(seg, cols)])
        if np.all(np.isnan(lam)):
            return None
        # A column never seen yet borrows the typical lam of the others.
        lam[np.isnan(lam)] = np.exp(np.nanmedian(np.log(lam)))
        return lam


def fit_lagged(times, values, valid, lag_s, history_s=1.0, smoothing="gcv", cutoff_hz=None, max_gap_s=0.25,
               gcv_interval_s=0.5, lag_frames=0, pass_short=False):
    """What the live stage outputs over a whole recording: (fitted (N, D), valid_out like valid).

    Feeds the samples one by one to a :class:`LaggedSplineFitter` and collects its outputs at the
    input times (including the flushed tail), so it can be compared with :func:`fit_bspline`.
    """
    times = _check_times(times)
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 2 or values.shape[0] != times.size:
        raise SplineError(f"values: expected shape ({times.size}, D), got {values.shape}")
    valid = np.asarray(valid, dtype=bool)
    if valid.shape not in ((times.size,), values.shape):
        raise SplineError(f"valid: expected shape ({times.size},) or {values.shape}, got {valid.shape}")
    fitter = LaggedSplineFitter(lag_s, history_s, smoothing, cutoff_hz, max_gap_s, gcv_interval_s, lag_frames,
                                pass_short)
    outputs = []
    for i in range(times.size):
        outputs.extend(fitter.push(times[i], values[i], valid[i]))
    outputs.extend(fitter.flush())
    fitted = np.stack([o[1] for o in outputs])
    ok = np.array([o[2] for o in outputs], dtype=bool)
    return fitted, ok
