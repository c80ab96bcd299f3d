"""Scaling the actor to the character by head height (the seed's scale = character / actor Head Y).

This module owns how tall the actor is, measured from the tracks themselves, and the scaling of
positions. The seed takes the Head Y of the capture; the character's head_height is its
*upright* (standing) head height, so the actor's must be measured upright too. A single frame or
the clip's median is pulled by crouches, jumps, outliers and missing frames, and the head of a
walking or running actor spends most of its time 2-3 % below its upright height (the knees are
bent except at mid-stance). A scale that comes out too big by even 1 % puts nearly straight
limbs out of reach (the IK then straightens them: knee angles off by 10-20 degrees), while one too
small only bends them a little more; so the estimator aims at the top of the head's bob.

Estimator (:func:`estimate_actor_head_height`), over the valid Head Y samples in time order:

1. a running median over ``smooth_samples`` (17; with ``rate_hz``, the same 0.14 s at that rate)
   samples removes outlier bursts (up to 8 frames at 120 Hz)
   and most of the triangulation noise, which would otherwise push a high quantile up;
2. the mode of the smoothed heights (a Gaussian kernel density, bandwidth ``bandwidth_m`` 4 cm,
   on a 1 mm grid) is where the head spends most of its time; 4 cm rather than less because a
   run's heights are bimodal (the two ends of its bob) and a narrower kernel lets the mode jump
   between them when one sample comes or goes (16_36: 1.5 % of scale from one head sample);
3. the ``upper_quantile`` (98 %) of the smoothed heights from ``window_m`` (25 cm) below the mode
   to ``above_m`` (10 cm) above it is the upright height: the top of a walk's or run's bob (a
   run bobs ~13 cm), the standing height of a clip that stands. The cap keeps most of a jump's
   flight out (13_32: 1.42 m against 1.39 m standing, on the safe high side; without the
   cap 1.61 m), and a crouch is below the mode.

Measured on the five mocap clips, corrupted by motion.curves.noise (seeds 1000-1003, outliers removed by
motion.curves.outliers): against the clean clip the estimate moves by at most 0.17 % on the walks and
the run, and by at most 0.19 % when any one head sample is dropped; the jump (13_32: 1.42 m) is
the weak case, 1.5 % and 0.4 %, because its flight begins near the cap. The lengths above are for
a head at 1.4 m (``REFERENCE_HEAD_M``) and scale with the actor's median head height, so the
estimate is scale-equivariant. Offline it is run over the whole clip; live, over a warm-up window
of the first seconds (the estimate can only be as upright as the window: in clip 07_03 the head
rises 8 cm over the clip, and its first 1.5 s read 4.5 cm low).
"""
from __future__ import annotations

import warnings

import numpy as np

REFERENCE_HEAD_M = 1.4  # the head height the estimator's lengths are given for
SMOOTH_S = 17 / 120.0   # the running median's span: 17 samples of 120 Hz mocap

__all__ = ["ScalingError", "estimate_actor_head_height", "head_height_scale", "scale_positions"]


class ScalingError(ValueError):
    """Bad input to head-height estimation or scaling."""


def running_statistic(y: np.ndarray, width: int, fn) -> np.ndarray:
    """Centred running statistic `fn` (e.g. np.nanmedian) over `width` samples of (N, ...) along
    axis 0, cut at the ends, NaN skipped (an all-NaN window gives NaN)."""
    half = width // 2
    if half == 0:
        return y.copy()
    pad = [(half, half)] + [(0, 0)] * (y.ndim - 1)
    w = np.lib.stride_tricks.sliding_window_view(np.pad(y, pad, constant_values=np.nan), 2 * half + 1, axis=0)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # all-NaN windows (gaps) give NaN, as meant
        return fn(w, axis=-1)


def _running_median(y: np.ndarray, width: int) -> np.ndarray:
    """Centred running median over ``width`` samples (cut at the ends)."""
    return running_statistic(y, width, np.nanmedian)


# Fewer head samples than this and estimate_actor_head_height's mode and upper quantile are noise.
MIN_HEAD_HEIGHT_SAMPLES = 10


def estimate_actor_head_height(positions, valid, bandwidth_m: float = 0.04, min_samples: int = MIN_HEAD_HEIGHT_SAMPLES,
                               upper_quantile: float = 0.98, window_m: float = 0.25, above_m: float = 0.10,
                               smooth_samples: int = 17, rate_hz: float | None = None) -> float:
    """The actor's upright head height (m): the top of Head Y's bob near its mode (see the module).

    positions (N, 5, 3) in EFFECTORS order, or (N, 3) head positions, in time order; valid (N, 5)
    or (N,). Raises ScalingError when fewer than ``min_samples`` valid head samples are given.
    """
    positions = np.asarray(positions, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    if positions.ndim == 3 and positions.shape[2] == 3:
        head, ok = positions[:, 0, 1], (valid[:, 0] if valid.ndim == 2 else valid)
    elif positions.ndim == 2 and positions.shape[1] == 3:
        head, ok = positions[:, 1], valid
    else:
        raise ScalingError(f"positions: expected shape (N, 5, 3) or (N, 3), got {positions.shape}")
    if ok.shape != head.shape:
        raise ScalingError(f"valid: expected {head.shape[0]} head flags to match positions, got shape {valid.shape}")
    for name, v in (("bandwidth_m", bandwidth_m), ("window_m", window_m), ("above_m", above_m)):
        if not (np.isfinite(v) and v > 0):
            raise ScalingError(f"{name}: expected positive metres, got {v!r}")
    if not (0.0 < upper_quantile <= 1.0):
        raise ScalingError(f"upper_quantile: expected a fraction in (0, 1], got {upper_quantile!r}")
    if rate_hz is not None:
        # The smoothing is 17 samples at 120 Hz: the same 0.14 s at any rate (odd, at least 1).
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ScalingError(f"rate_hz: expected a positive rate, got {rate_hz!r}")
        smooth_samples = max(1, int(round(SMOOTH_S * rate_hz)) | 1)
    if int(smooth_samples) != smooth_samples or smooth_samples < 1:
        raise ScalingError(f"smooth_samples: expected a whole number >= 1, got {smooth_samples!r}")
    y = head[ok & np.isfinite(head)]
    if y.size < min_samples:
        raise ScalingError(f"head height: only {y.size} valid Head samples, need at least {min_samples}")
    y = _running_median(y, int(smooth_samples))
    # The lengths are for an actor whose head is at REFERENCE_HEAD_M; they scale with the actor
    # (by the median height), so scaling the tracks scales the estimate by the same factor.
    k = float(np.median(y)) / REFERENCE_HEAD_M
    bandwidth_m, window_m, above_m = bandwidth_m * k, window_m * k, above_m * k
    grid = np.arange(y.min() - bandwidth_m, y.max() + bandwidth_m, 0.001 * k)
    # Kernel density in chunks of the grid keeps memory at (chunk x N) for long clips.
    density = np.concatenate([
        np.exp(-0.5 * ((g[:, None] - y[None, :]) / bandwidth_m) ** 2).sum(axis=1)
        for g in np.array_split(grid, max(1, grid.size // 256))
    ])
    mode = grid[int(np.argmax(density))]
    near = y[(y >= mode - window_m) & (y <= mode + above_m)]
    return float(np.quantile(near, upper_quantile)) if near.size else float(mode)


def head_height_scale(character_head_height: float, actor_head_height: float) -> float:
    """The seed's scale factor: character head height / actor head height."""
    for name, v in (("character_head_height", character_head_height), ("actor_head_height", actor_head_height)):
        if not (np.isfinite(v) and v > 0):
            raise ScalingError(f"{name}: expected a positive height in metres, got {v!r}")
    return float(character_head_height) / float(actor_head_height)


def scale_positions(positions, scale: float) -> np.ndarray:
    """All positions (..., 3) multiplied by ``scale`` about the world origin.

    The origin is on the floor (Y = 0), so the floor stays at Y = 0 and heights scale with the
    actor; X and Z scale about the origin too, which keeps strides in proportion. NaN stays NaN.
    """
    if not (np.isfinite(scale) and scale > 0):
        raise ScalingError(f"scale: expected a positive number, got {scale!r}")
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim == 0 or positions.shape[-1] != 3:
        raise ScalingError(f"positions: expected a last axis of 3 coordinates, got shape {positions.shape}")
    return positions * float(scale)
