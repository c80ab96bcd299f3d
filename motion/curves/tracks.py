"""Effector tracks as every curve stage takes them: times, positions and validity, checked once."""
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
