"""Curve plots of a run as PNG files (matplotlib's Agg canvas, no pyplot and no global backend).

``plot_effector_curves``: every end-effector's X/Y/Z as triangulated (raw), after the outlier and
length filters (filtered) and as the B-spline fit, with the rejected samples of each stage marked.
``plot_joint_curves``: every joint column before and after the joint-limit filter, rejected
samples marked. Angle curves are broken where they wrap at ±180° instead of drawing a vertical
line across the plot.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from motion.body.model import EFFECTORS, JOINT_COLUMNS

RAW_STYLE = dict(color="0.55", marker=".", markersize=3, linestyle="none", label="raw")
REJECTED_RAW_STYLE = dict(color="tab:red", marker="x", markersize=5, linestyle="none", zorder=5,
                          label="rejected (outlier)")
FILTERED_STYLE = dict(color="tab:blue", marker=".", markersize=3, linewidth=0.6, label="filtered")
REJECTED_FILTERED_STYLE = dict(color="tab:orange", marker="x", markersize=5, linestyle="none", zorder=4,
                               label="rejected (limb length)")
FIT_STYLE = dict(color="black", linewidth=1.4, label="B-spline fit")
TRUTH_STYLE = dict(color="tab:green", linewidth=1.2, linestyle="--", label="ground truth")
BEFORE_STYLE = dict(color="0.45", marker=".", markersize=3, linewidth=0.6, label="before limits")
REJECTED_JOINT_STYLE = dict(color="tab:red", marker="x", markersize=5, linestyle="none", zorder=5,
                            label="rejected (limit)")
AFTER_STYLE = dict(color="tab:blue", linewidth=1.4, label="after")
# A fixed layout: matplotlib's constrained layout would double the time of a 15-panel figure.
_GRID = dict(left=0.075, right=0.99, bottom=0.05, top=0.935, hspace=0.32, wspace=0.2)
JOINT_ROWS = ("Head", "Left shoulder / elbow", "Right shoulder / elbow", "Left hip / knee", "Right hip / knee")


class PlotInputError(ValueError):
    """Arrays that do not fit together (names the argument and the shapes)."""


def _times(t, name: str) -> np.ndarray:
    arr = np.asarray(t, dtype=np.float64)
    if arr.ndim != 1:
        raise PlotInputError(f"{name} must be a 1-D array of seconds, got shape {arr.shape}")
    return arr


def _positions(x, n: int, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.shape != (n, len(EFFECTORS), 3):
        raise PlotInputError(f"{name} must have shape ({n}, {len(EFFECTORS)}, 3) to match its times, got {arr.shape}")
    return arr


def _valid(v, n: int, name: str, per: int) -> np.ndarray:
    """A validity mask (n,) or (n, per) as (n, per) bool."""
    arr = np.asarray(v).astype(bool)
    if arr.shape == (n,):
        return np.repeat(arr[:, None], per, axis=1)
    if arr.shape != (n, per):
        raise PlotInputError(f"{name} must have shape ({n},) or ({n}, {per}), got {arr.shape}")
    return arr


def _truth(truth, t_fit: np.ndarray, per_shape: tuple, name: str):
    """truth as an array at the fit's times, or a (times, array) pair; None passes through."""
    if truth is None:
        return None
    if isinstance(truth, tuple) and len(truth) == 2:
        t = _times(truth[0], f"{name}[0]")
        arr = np.asarray(truth[1], dtype=np.float64)
    else:
        t, arr = t_fit, np.asarray(truth, dtype=np.float64)
    if arr.shape != (len(t),) + per_shape:
        raise PlotInputError(f"{name} must have shape {(len(t),) + per_shape} to match its times, got {arr.shape}")
    return t, arr


def _save(fig: Figure, path) -> Path:
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise PlotInputError(f"{path}: plots are written as .png files")
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=fig.dpi)
    return path


def _legend(fig: Figure, axes) -> None:
    handles, labels = {}, []
    for ax in np.ravel(axes):
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in handles:
                handles[lab] = h
                labels.append(lab)
    fig.legend([handles[lab] for lab in labels], labels, loc="upper center", ncol=len(labels), frameon=False)


def plot_effector_curves(path, times_raw, raw, raw_valid, times_filtered, filtered, filtered_valid,
                         times_fit, fitted, truth=None) -> Path:
    """PNG of each end-effector's X/Y/Z (m): raw, filtered, fitted (and ground truth when given).

    raw (N, 5, 3) with raw_valid (N,) or (N, 5) (False = rejected as an outlier); filtered (M, 5, 3)
    with filtered_valid (False = rejected by the limb-length check); fitted (K, 5, 3) at times_fit;
    truth: (K, 5, 3) at times_fit or a (times, (L, 5, 3)) pair. NaN = missing (drawn as a gap,
    not counted as rejected). The subplot titles count each stage's rejections.
    """
    t_raw = _times(times_raw, "times_raw")
    t_f = _times(times_filtered, "times_filtered")
    t_fit = _times(times_fit, "times_fit")
    raw = _positions(raw, len(t_raw), "raw")
    filtered = _positions(filtered, len(t_f), "filtered")
    fitted = _positions(fitted, len(t_fit), "fitted")
    ok_raw = _valid(raw_valid, len(t_raw), "raw_valid", len(EFFECTORS))
    ok_f = _valid(filtered_valid, len(t_f), "filtered_valid", len(EFFECTORS))
    truth = _truth(truth, t_fit, (len(EFFECTORS), 3), "truth")

    fig = Figure(figsize=(13, 12), dpi=90)
    axes = fig.subplots(len(EFFECTORS), 3, sharex=True, squeeze=False, gridspec_kw=_GRID)
    for e, name in enumerate(EFFECTORS):
        for a, axis in enumerate("XYZ"):
            ax = axes[e, a]
            ax.plot(t_raw[ok_raw[:, e]], raw[ok_raw[:, e], e, a], **RAW_STYLE)
            ax.plot(t_raw[~ok_raw[:, e]], raw[~ok_raw[:, e], e, a], **REJECTED_RAW_STYLE)
            ax.plot(t_f, np.where(ok_f[:, e], filtered[:, e, a], np.nan), **FILTERED_STYLE)
            ax.plot(t_f[~ok_f[:, e]], filtered[~ok_f[:, e], e, a], **REJECTED_FILTERED_STYLE)
            if truth is not None:
                ax.plot(truth[0], truth[1][:, e, a], **TRUTH_STYLE)
            ax.plot(t_fit, fitted[:, e, a], **FIT_STYLE)
            # A missing sample (NaN) is not a rejection: count only the finite samples a stage refused.
            n_out = int(np.count_nonzero(~ok_raw[:, e] & np.isfinite(raw[:, e]).all(axis=1)))
            n_len = int(np.count_nonzero(~ok_f[:, e] & np.isfinite(filtered[:, e]).all(axis=1)))
            ax.set_title(f"{name}{axis}  (rejected: {n_out} outlier, {n_len} length)", fontsize=9)
            ax.tick_params(labelsize=8)
            ax.grid(alpha=0.3)
            if a == 0:
                ax.set_ylabel("m", fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)", fontsize=9)
    _legend(fig, axes)
    return _save(fig, path)


def _break_wraps(t: np.ndarray, y: np.ndarray, is_angle: bool):
    """Insert a NaN between neighbours that jump by more than 180° (an angle wrapping at ±180°)."""
    if not is_angle or len(y) < 2:
        return t, y
    jumps = np.flatnonzero(np.abs(np.diff(y)) > 180.0)
    if jumps.size == 0:
        return t, y
    return np.insert(t, jumps + 1, np.nan), np.insert(y, jumps + 1, np.nan)


def _joints(x, n: int, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.shape != (n, len(JOINT_COLUMNS)):
        raise PlotInputError(f"{name} must have shape ({n}, {len(JOINT_COLUMNS)}) to match its times, got {arr.shape}")
    return arr


def plot_joint_curves(path, times, before, rejected_mask, times_after, after, truth=None) -> Path:
    """PNG of every JOINT_COLUMNS curve before (N, 15) and after (M, 15) the joint-limit filter.

    rejected_mask (N, 15) or (N,): True where the limit filter rejected the sample. truth: (M, 15)
    at times_after or a (times, (L, 15)) pair.
    """
    t = _times(times, "times")
    t_after = _times(times_after, "times_after")
    before = _joints(before, len(t), "before")
    after = _joints(after, len(t_after), "after")
    rejected = _valid(rejected_mask, len(t), "rejected_mask", len(JOINT_COLUMNS))
    truth = _truth(truth, t_after, (len(JOINT_COLUMNS),), "truth")

    fig = Figure(figsize=(13, 12), dpi=90)
    axes = fig.subplots(5, 3, sharex=True, squeeze=False, gridspec_kw=_GRID)
    for c, column in enumerate(JOINT_COLUMNS):
        ax = axes[c // 3, c % 3]
        is_angle = c >= 3
        ax.plot(*_break_wraps(t, np.where(rejected[:, c], np.nan, before[:, c]), is_angle), **BEFORE_STYLE)
        ax.plot(t[rejected[:, c]], before[rejected[:, c], c], **REJECTED_JOINT_STYLE)
        if truth is not None:
            ax.plot(*_break_wraps(truth[0], truth[1][:, c], is_angle), **TRUTH_STYLE)
        ax.plot(*_break_wraps(t_after, after[:, c], is_angle), **AFTER_STYLE)
        n_rej = int(np.count_nonzero(rejected[:, c] & np.isfinite(before[:, c])))
        ax.set_title(f"{column}  (rejected: {n_rej})", fontsize=9)
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.3)
        if c % 3 == 0:
            ax.set_ylabel(f"{JOINT_ROWS[c // 3]}\n{'m' if c < 3 else 'deg'}", fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)", fontsize=9)
    _legend(fig, axes)
    return _save(fig, path)
