"""The benchmark's corruption model: what a stereo tracker does to clean effector tracks.

This module owns the seeded noise that turns clean positions (a mocap clip's effectors) into
the kind of input the pipeline gets from two cameras, together with the truth of which samples
are gross outliers, so that outlier detection and smoothing can be scored against it:

- per-coordinate Gaussian noise, anisotropic: ``noise_mm[0]`` across the camera's viewing
  direction, ``noise_mm[1]`` along it (triangulation is worst in depth);
- dropouts: runs of frames where an effector is not seen (NaN, valid False);
- gross outliers: bursts of consecutive frames in which the detector locks onto something else,
  displaced by a fixed random vector (15-40 cm) for the whole burst. They stay *valid*: finding
  them is the outlier stage's job, and ``truth_outlier_mask`` says where they are.

Everything is drawn from ``np.random.default_rng(seed)``, so one seed gives one corruption.
"""
from __future__ import annotations

import numpy as np

__all__ = ["corrupt_tracks", "NoiseModelError"]


class NoiseModelError(ValueError):
    """A parameter or an input array of the corruption model is wrong."""


def _depth_direction(depth_axis) -> np.ndarray:
    if isinstance(depth_axis, (int, np.integer)) and not isinstance(depth_axis, bool):
        if depth_axis not in (0, 1, 2):
            raise NoiseModelError(f"depth_axis: an axis index must be 0, 1 or 2, got {depth_axis}")
        d = np.zeros(3)
        d[depth_axis] = 1.0
        return d
    d = np.asarray(depth_axis, dtype=np.float64)
    if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) == 0:
        raise NoiseModelError(f"depth_axis: expected an axis index or a non-zero 3-vector, got {depth_axis!r}")
    return d / np.linalg.norm(d)


def _check_range(name: str, value, integer: bool = False, minimum: float = 0.0) -> tuple:
    try:
        lo, hi = value
    except (TypeError, ValueError):
        raise NoiseModelError(f"{name}: expected a (low, high) pair, got {value!r}") from None
    if integer and (int(lo) != lo or int(hi) != hi):
        raise NoiseModelError(f"{name}: expected whole numbers of frames, got {value!r}")
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo < minimum or hi < lo:
        raise NoiseModelError(f"{name}: expected {minimum} <= low <= high, got {value!r}")
    return (int(lo), int(hi)) if integer else (float(lo), float(hi))


def _place_runs(rng, free: np.ndarray, count: int, length_range: tuple[int, int],
                guard: int) -> list[tuple[int, int]]:
    """Place non-overlapping runs [start, stop) on ``free`` samples until ``count`` are covered.

    A run needs ``guard`` free samples on each side too (so two bursts never merge into one
    longer than the model allows). The last run is shortened to hit ``count`` exactly; if the
    track is too crowded the runs placed so far are returned.
    """
    n = free.size
    taken = ~free.copy()
    runs: list[tuple[int, int]] = []
    covered = 0
    attempts = 0
    while covered < count and attempts < 50 * max(count, 1):
        attempts += 1
        length = int(rng.integers(length_range[0], length_range[1] + 1))
        length = min(length, count - covered)
        if length <= 0 or length > n:
            break
        start = int(rng.integers(0, n - length + 1))
        lo, hi = max(0, start - guard), min(n, start + length + guard)
        if taken[lo:hi].any():
            continue
        taken[start:start + length] = True
        runs.append((start, start + length))
        covered += length
    return runs


def corrupt_tracks(times, positions, seed, noise_mm=(5.0, 15.0), depth_axis=(0.0, 0.0, 1.0),
                   dropout_rate=0.02, dropout_run=(2, 12), outlier_rate=0.04, burst=(1, 4),
                   displacement_m=(0.15, 0.40)):
    """Corrupt clean effector tracks like a stereo tracker would.

    times (N,) s; positions (N, 5, 3) m (NaN where the clean track itself is missing).
    noise_mm = (sigma across the depth direction, sigma along it) in millimetres, per coordinate.
    depth_axis: the camera's viewing direction in the world frame (a 3-vector or an axis index;
    default +Z, a camera in front of the actor). dropout_rate / outlier_rate: fraction of each
    effector's samples lost / displaced; dropout_run and burst: run lengths in frames (inclusive);
    displacement_m: range of the outlier displacement's length (uniform direction).

    Returns (noisy (N, 5, 3), valid (N, 5), truth_outlier_mask (N, 5)). Dropped samples are NaN
    and invalid; outliers are valid and marked in the truth mask; dropouts and outliers never
    overlap, and outlier bursts are separated by at least one clean frame.
    """
    times = np.asarray(times, dtype=np.float64)
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[1:] != (5, 3):
        raise NoiseModelError(f"positions: expected shape (N, 5, 3), got {positions.shape}")
    if times.shape != (positions.shape[0],):
        raise NoiseModelError(f"times: expected shape ({positions.shape[0]},) to match positions, got {times.shape}")
    try:
        sigma_across, sigma_depth = (float(v) for v in noise_mm)
    except (TypeError, ValueError):
        raise NoiseModelError(f"noise_mm: expected (across, along depth) millimetres, got {noise_mm!r}") from None
    if not (sigma_across >= 0 and sigma_depth >= 0 and np.isfinite(sigma_across + sigma_depth)):
        raise NoiseModelError(f"noise_mm: expected non-negative millimetres, got {noise_mm!r}")
    dropout_run = _check_range("dropout_run", dropout_run, integer=True, minimum=1)
    burst = _check_range("burst", burst, integer=True, minimum=1)
    displacement_m = _check_range("displacement_m", displacement_m)
    for name, rate in (("dropout_rate", dropout_rate), ("outlier_rate", outlier_rate)):
        if not (0.0 <= rate < 0.5):
            raise NoiseModelError(f"{name}: expected a fraction in [0, 0.5), got {rate!r}")
    depth = _depth_direction(depth_axis)

    rng = np.random.default_rng(seed)
    n = positions.shape[0]

    # Anisotropic noise: z ~ N(0, I) scaled so that its component along the depth direction
    # has sigma_depth and the two components across it have sigma_across.
    z = rng.standard_normal((n, 5, 3))
    along = np.einsum("nec,c->ne", z, depth)[..., None] * depth
    noisy = positions + (sigma_across * (z - along) + sigma_depth * along) / 1000.0

    valid = np.all(np.isfinite(positions), axis=-1)
    truth = np.zeros((n, 5), dtype=bool)
    for e in range(5):
        n_drop = int(round(dropout_rate * n))
        for a, b in _place_runs(rng, valid[:, e], n_drop, dropout_run, guard=0):
            valid[a:b, e] = False
        n_out = int(round(outlier_rate * n))
        for a, b in _place_runs(rng, valid[:, e], n_out, burst, guard=1):
            direction = rng.standard_normal(3)
            direction /= np.linalg.norm(direction)
            length = rng.uniform(*displacement_m)
            noisy[a:b, e] += length * direction
            truth[a:b, e] = True
    noisy[~valid] = np.nan
    return noisy, valid, truth
