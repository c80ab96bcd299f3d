"""Baseline smoothers that the accuracy benchmark swaps in for the seed's outliers -> splines stage.

Each is a plain function over effector tracks, ``f(times, positions (N, E, 3), valid (N, E), ...)
-> (positions_out (N, E, 3), valid_out (N, E))``, with NaN wherever valid_out is False:

- :func:`hampel_filter`: Pose2Sim's outlier replacement (window 7, 2 sigma); replaces, never fills.
- :func:`butterworth_zero_phase`: gaps up to ``max_gap_s`` filled by cubic interpolation, then a
  Butterworth low-pass run forwards and backwards (scipy ``sosfiltfilt``) per segment.
- :func:`one_euro_filter`: the One Euro filter (Casiez, Roussel and Vogel, CHI 2012), causal;
  :class:`OneEuroFilter` is its live, stateful form.
- :func:`kalman_rts_smoother`: a constant-velocity Kalman filter per coordinate with a
  Rauch-Tung-Striebel backward pass; missing samples are predicted through.
- :func:`oracle_filter`: the bound no real smoother can beat by knowing less: drop the *known*
  outliers, fill, Butterworth.

These filters assume a uniform sample rate (rows stay in place for missing samples); resample
first (:mod:`motion.curves.splines`) if the input's rate is not uniform.
"""
from __future__ import annotations

import warnings

import numpy as np
from scipy.signal import butter, sosfiltfilt

from motion.curves.tracks import check_tracks
from motion.curves.splines import fit_bspline, valid_segments

__all__ = [
    "FilterError", "hampel_filter", "butterworth_zero_phase", "OneEuroFilter", "one_euro_filter",
    "kalman_rts_smoother", "oracle_filter",
]

_MAD_TO_SIGMA = 1.4826


class FilterError(ValueError):
    """Bad input to a baseline filter (shapes, times or parameters)."""


def _check_tracks(times, positions, valid):
    return check_tracks(times, positions, valid, FilterError)


def _sample_rate(times: np.ndarray) -> float:
    """The uniform rate of ``times``; an error if the steps vary by more than a quarter."""
    if times.size < 2:
        raise FilterError("times: need at least 2 samples to know the sample rate")
    steps = np.diff(times)
    step = float(np.median(steps))
    worst = int(np.argmax(np.abs(steps - step)))
    if abs(steps[worst] - step) > 0.25 * step:
        raise FilterError(f"times: not uniformly sampled (step {steps[worst]:.6g} s at index {worst + 1} vs median "
                          f"{step:.6g} s); resample first (motion.curves.splines.resample_uniform)")
    return 1.0 / step


def hampel_filter(times, positions, valid, window: int = 7, n_sigma: float = 2.0):
    """Replace each coordinate that is more than n_sigma robust sigmas from its running median.

    window: samples in the centred window (Pose2Sim's default 7, i.e. 3 each side; cut at the
    ends); sigma = 1.4826 x the window's median absolute deviation. Invalid samples are ignored
    in the statistics and stay invalid; valid_out == valid.
    """
    times, positions, valid = _check_tracks(times, positions, valid)
    if int(window) != window or window < 3:
        raise FilterError(f"window: expected a whole number of samples >= 3, got {window!r}")
    if not (np.isfinite(n_sigma) and n_sigma > 0):
        raise FilterError(f"n_sigma: expected a positive number, got {n_sigma!r}")
    n, e, _ = positions.shape
    half = int(window) // 2
    x = np.where(valid[..., None], positions, np.nan).reshape(n, 3 * e)
    padded = np.pad(x, ((half, half), (0, 0)), constant_values=np.nan)
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1, axis=0)  # (N, D, W)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # windows with no valid sample
        med = np.nanmedian(windows, axis=-1)
        mad = np.nanmedian(np.abs(windows - med[..., None]), axis=-1)
    replace = np.abs(x - med) > n_sigma * _MAD_TO_SIGMA * mad
    out = np.where(replace, med, x).reshape(n, e, 3)
    out[~valid] = np.nan
    return out, valid.copy()


def butterworth_zero_phase(times, positions, valid, order: int = 4, cutoff_hz: float = 6.0,
                           max_gap_s: float = 0.25):
    """Zero-phase Butterworth low-pass of each coordinate, after filling gaps up to max_gap_s.

    order is the *effective* order of the forward-backward pass, as in Pose2Sim: a Butterworth of
    order/2 is designed and run twice (so the magnitude is that of an order-`order` filter,
    -6 dB at cutoff_hz). Each segment of samples bridged by the fill (gaps <= max_gap_s) is
    filtered on its own; the rest stays invalid. valid_out marks the segments' samples.
    """
    times, positions, valid = _check_tracks(times, positions, valid)
    if int(order) != order or order < 2 or order % 2:
        raise FilterError(f"order: expected an even whole number >= 2 (forward-backward order), got {order!r}")
    fs = _sample_rate(times)
    if not (np.isfinite(cutoff_hz) and 0 < cutoff_hz < fs / 2):
        raise FilterError(f"cutoff_hz: expected 0 < cutoff < Nyquist ({fs / 2:g} Hz), got {cutoff_hz!r}")
    sos = butter(int(order) // 2, cutoff_hz, btype="low", fs=fs, output="sos")
    n, e, _ = positions.shape
    out = np.full_like(positions, np.nan)
    ok_out = np.zeros((n, e), dtype=bool)
    for k in range(e):
        # cubic (natural spline) interpolation across gaps <= max_gap_s, as Pose2Sim fills before filtering
        filled, covered = fit_bspline(times, positions[:, k], valid[:, k], times, smoothing=None,
                                      max_gap_s=max_gap_s)
        for seg in _runs(covered):
            block = filled[seg]
            # Short segments: shrink the edge padding so filtfilt still runs.
            pad = min(3 * (2 * sos.shape[0] + 1), block.shape[0] - 1)
            out[seg, k] = sosfiltfilt(sos, block, axis=0, padlen=pad) if block.shape[0] > 1 else block
            ok_out[seg, k] = True
    return out, ok_out


def _runs(mask: np.ndarray) -> list[np.ndarray]:
    """Index arrays of the runs of True in a 1-D mask."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return []
    return np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)


class OneEuroFilter:
    """The One Euro filter (Casiez et al. 2012) over a vector of D independent coordinates.

    For each new sample x at time t, with dt since the last valid sample:
        alpha(fc) = 1 / (1 + 1 / (2*pi*fc*dt))
        dx_hat    = low-pass of (x - x_hat_prev) / dt with cut-off d_cutoff
        fc        = min_cutoff + beta * |dx_hat|
        x_hat     = low-pass of x with cut-off fc
    A slow effector is smoothed hard (min_cutoff, Hz), a fast one follows with little lag
    (beta, Hz per m/s). Missing samples output NaN and leave the state as it was, so the next
    valid sample sees the whole elapsed dt.
    """

    def __init__(self, min_cutoff: float = 1.0, beta: float = 1.0, d_cutoff: float = 1.0):
        for name, v in (("min_cutoff", min_cutoff), ("d_cutoff", d_cutoff)):
            if not (np.isfinite(v) and v > 0):
                raise FilterError(f"{name}: expected a positive frequency in Hz, got {v!r}")
        if not (np.isfinite(beta) and beta >= 0):
            raise FilterError(f"beta: expected a number >= 0, got {beta!r}")
        self.min_cutoff, self.beta, self.d_cutoff = float(min_cutoff), float(beta), float(d_cutoff)
        self._t = None      # (D,) time of each coordinate's last valid sample
        self._x = None      # (D,) filtered value
        self._dx = None     # (D,) filtered derivative

    @staticmethod
    def _alpha(cutoff, dt):
        return 1.0 / (1.0 + 1.0 / (2.0 * np.pi * cutoff * dt))

    def step(self, t: float, x, valid=True) -> np.ndarray:
        """Filter one sample (D,); valid is a flag or (D,). Returns the filtered (D,), NaN where invalid."""
        x = np.atleast_1d(np.asarray(x, dtype=np.float64))
        ok = np.broadcast_to(np.asarray(valid, dtype=bool), x.shape) & np.isfinite(x)
        if self._x is None:
            self._t = np.full(x.shape, np.nan)
            self._x = np.full(x.shape, np.nan)
            self._dx = np.zeros(x.shape)
        first = ok & np.isnan(self._t)
        self._x[first] = x[first]
        self._dx[first] = 0.0
        self._t[first] = t
        upd = ok & ~first
        if upd.any():
            dt = t - self._t[upd]
            if np.any(dt <= 0):
                raise FilterError(f"time {t!r} does not follow the previous sample")
            dx = (x[upd] - self._x[upd]) / dt
            self._dx[upd] += self._alpha(self.d_cutoff, dt) * (dx - self._dx[upd])
            cutoff = self.min_cutoff + self.beta * np.abs(self._dx[upd])
            self._x[upd] += self._alpha(cutoff, dt) * (x[upd] - self._x[upd])
            self._t[upd] = t
        return np.where(ok, self._x, np.nan)


def one_euro_filter(times, positions, valid, min_cutoff: float = 6.0, beta: float = 2.0, d_cutoff: float = 1.0):
    """The One Euro filter run causally over whole tracks (per coordinate); valid_out == valid.

    min_cutoff in Hz, beta in Hz per (m/s), d_cutoff in Hz. Defaults tuned on the mocap clips
    corrupted by :mod:`motion.curves.noise` (see bench/), not the paper's pointer-device values.
    """
    times, positions, valid = _check_tracks(times, positions, valid)
    n, e, _ = positions.shape
    flt = OneEuroFilter(min_cutoff, beta, d_cutoff)
    x = positions.reshape(n, 3 * e)
    ok = np.repeat(valid, 3, axis=1)
    out = np.stack([flt.step(times[i], x[i], ok[i]) for i in range(n)]) if n else x.copy()
    return out.reshape(n, e, 3), valid.copy()


def kalman_rts_smoother(times, positions, valid, accel_psd: float = 1.0, meas_std: float = 0.03,
                        max_gap_s: float = 0.25):
    """Constant-velocity Kalman filter + Rauch-Tung-Striebel smoother per coordinate.

    State (position, velocity); process noise: white acceleration with spectral density
    accel_psd (m^2/s^3), Q = accel_psd * [[dt^3/3, dt^2/2], [dt^2/2, dt]]; measurement noise
    meas_std (m). Missing samples are predicted through. The smoothed estimate is reported
    (valid_out) inside each run of valid samples with gaps <= max_gap_s, like the spline fit.
    """
    times, positions, valid = _check_tracks(times, positions, valid)
    if not (np.isfinite(accel_psd) and accel_psd > 0):
        raise FilterError(f"accel_psd: expected a positive spectral density (m^2/s^3), got {accel_psd!r}")
    if not (np.isfinite(meas_std) and meas_std > 0):
        raise FilterError(f"meas_std: expected positive metres, got {meas_std!r}")
    n, e, _ = positions.shape
    d = 3 * e
    z = positions.reshape(n, d)
    ok = np.repeat(valid, 3, axis=1)
    r = meas_std ** 2
    xf = np.zeros((n, d, 2))          # filtered states
    pf = np.zeros((n, d, 2, 2))       # filtered covariances
    xp = np.zeros((n, d, 2))          # predicted states
    pp = np.zeros((n, d, 2, 2))       # predicted covariances
    # A vague prior (position and velocity unknown): the first measurement of each coordinate
    # sets its position, the second its velocity.
    x = np.zeros((d, 2))
    p = np.tile(np.eye(2) * 1e6, (d, 1, 1))
    for i in range(n):
        if i > 0:
            dt = times[i] - times[i - 1]
            f = np.array([[1.0, dt], [0.0, 1.0]])
            q = accel_psd * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
            x = x @ f.T
            p = f @ p @ f.T + q
        xp[i], pp[i] = x, p
        m = ok[i]
        if m.any():
            s = p[m, 0, 0] + r
            k = p[m, :, 0] / s[:, None]                       # Kalman gain (K, 2)
            innov = z[i, m] - x[m, 0]
            x[m] = x[m] + k * innov[:, None]
            p[m] = p[m] - k[:, :, None] * p[m, 0, :][:, None, :]
        xf[i], pf[i] = x, p
    xs = xf.copy()
    for i in range(n - 2, -1, -1):
        dt = times[i + 1] - times[i]
        f = np.array([[1.0, dt], [0.0, 1.0]])
        # C = P_f F^T P_pred^-1 (2x2 per coordinate)
        c = pf[i] @ f.T @ np.linalg.inv(pp[i + 1])
        xs[i] = xf[i] + np.einsum("dij,dj->di", c, xs[i + 1] - xp[i + 1])
    out = xs[..., 0].reshape(n, e, 3)
    ok_out = np.zeros((n, e), dtype=bool)
    for k in range(e):
        for seg in valid_segments(times, valid[:, k], max_gap_s):
            ok_out[seg[0]:seg[-1] + 1, k] = True
    out[~ok_out] = np.nan
    return out, ok_out


def oracle_filter(times, positions, valid, truth_outlier_mask, order: int = 4, cutoff_hz: float = 6.0,
                  max_gap_s: float = 0.25):
    """Drop the known outliers, fill gaps, zero-phase Butterworth: the benchmark's reference bound."""
    truth_outlier_mask = np.asarray(truth_outlier_mask, dtype=bool)
    if truth_outlier_mask.shape != np.shape(valid):
        raise FilterError(f"truth_outlier_mask: expected shape {np.shape(valid)} like valid, "
                          f"got {truth_outlier_mask.shape}")
    keep = np.asarray(valid, dtype=bool) & ~truth_outlier_mask
    return butterworth_zero_phase(times, positions, keep, order=order, cutoff_hz=cutoff_hz, max_gap_s=max_gap_s)
