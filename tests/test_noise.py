"""The benchmark's corruption model: seeded, the rates and magnitudes it promises, on real clips too."""
from __future__ import annotations

import numpy as np
import pytest

from motion.curves.noise import NoiseModelError, corrupt_tracks
from tests.conftest import clip_tracks


def _clean(n=600, rate=120.0):
    t = np.arange(n) / rate
    pos = np.zeros((n, 5, 3))
    pos[:, :, 0] = np.sin(2 * np.pi * 0.7 * t)[:, None] * np.arange(1, 6) * 0.1
    pos[:, :, 1] = 1.0 + 0.05 * np.cos(2 * np.pi * 1.3 * t)[:, None]
    pos[:, :, 2] = 1.2 * t[:, None]
    return t, pos


def _runs(mask):
    """(start, stop) of the runs of True in a 1-D mask."""
    d = np.diff(np.r_[0, mask.astype(int), 0])
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def test_same_seed_same_corruption_and_different_seed_differs():
    t, pos = _clean()
    a = corrupt_tracks(t, pos, seed=3)
    b = corrupt_tracks(t, pos, seed=3)
    c = corrupt_tracks(t, pos, seed=4)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[2], c[2])


def test_outliers_are_bursts_of_promised_length_size_and_rate():
    t, pos = _clean()
    noisy, valid, truth = corrupt_tracks(t, pos, seed=0, noise_mm=(0.0, 0.0), dropout_rate=0.0)
    assert truth.shape == valid.shape == (600, 5)
    # 4 % of each effector's samples, every one still valid (finding them is the detector's job)
    np.testing.assert_array_equal(truth.sum(axis=0), np.full(5, 24))
    assert valid[truth].all()
    shift = np.linalg.norm(noisy - pos, axis=-1)
    assert np.all(shift[~truth] == 0.0)
    assert shift[truth].min() >= 0.15 - 1e-12 and shift[truth].max() <= 0.40 + 1e-12
    for e in range(5):
        runs = _runs(truth[:, e])
        assert all(1 <= b - a <= 4 for a, b in runs)
        # a burst is one displacement held over its frames
        for a, b in runs:
            d = noisy[a:b, e] - pos[a:b, e]
            np.testing.assert_allclose(d, np.broadcast_to(d[0], d.shape), atol=1e-12)


def test_dropouts_are_nan_runs_and_never_outliers():
    t, pos = _clean()
    noisy, valid, truth = corrupt_tracks(t, pos, seed=1, dropout_rate=0.05, dropout_run=(3, 8))
    missing = ~valid
    assert np.all(np.isnan(noisy[missing])) and np.all(np.isfinite(noisy[valid]))
    np.testing.assert_array_equal(missing.sum(axis=0), np.full(5, 30))
    assert not (truth & missing).any()
    for e in range(5):
        lengths = [b - a for a, b in _runs(missing[:, e])]
        assert min(lengths) >= 1 and max(lengths) <= 8 * 2  # adjacent runs may touch


def test_noise_is_larger_along_the_depth_direction():
    t, pos = _clean(n=4000)
    noisy, _, _ = corrupt_tracks(t, pos, seed=2, noise_mm=(5.0, 15.0), depth_axis=(0.0, 0.0, 1.0),
                                 dropout_rate=0.0, outlier_rate=0.0)
    sd = (noisy - pos).reshape(-1, 3).std(axis=0) * 1000
    np.testing.assert_allclose(sd, [5.0, 5.0, 15.0], rtol=0.05)
    # a tilted camera: the large noise follows its viewing direction
    d = np.array([1.0, 0.0, 1.0]) / np.sqrt(2)
    noisy, _, _ = corrupt_tracks(t, pos, seed=2, depth_axis=d, dropout_rate=0.0, outlier_rate=0.0)
    r = (noisy - pos).reshape(-1, 3)
    assert abs((r @ d).std() * 1000 - 15.0) < 0.8
    assert abs(r[:, 1].std() * 1000 - 5.0) < 0.3


def test_missing_input_stays_missing():
    t, pos = _clean()
    pos[10:20, 2] = np.nan
    noisy, valid, truth = corrupt_tracks(t, pos, seed=0)
    assert not valid[10:20, 2].any() and not truth[10:20, 2].any()
    assert np.isnan(noisy[10:20, 2]).all()


@pytest.mark.parametrize("kwargs, word", [
    (dict(outlier_rate=0.7), "outlier_rate"),
    (dict(burst=(3, 1)), "burst"),
    (dict(depth_axis=(0, 0, 0)), "depth_axis"),
    (dict(noise_mm=(-1, 5)), "noise_mm"),
    (dict(dropout_run=(0, 3)), "dropout_run"),
])
def test_bad_parameters_are_named(kwargs, word):
    t, pos = _clean(n=50)
    with pytest.raises(NoiseModelError, match=word):
        corrupt_tracks(t, pos, seed=0, **kwargs)


def test_bad_shapes_are_named():
    t, pos = _clean(n=50)
    with pytest.raises(NoiseModelError, match="positions"):
        corrupt_tracks(t, pos[:, :4], seed=0)
    with pytest.raises(NoiseModelError, match="times"):
        corrupt_tracks(t[:-1], pos, seed=0)


def test_real_clips_corrupted_as_promised(mocap_clips):
    for path in mocap_clips:
        tracks = clip_tracks(path)
        noisy, valid, truth = corrupt_tracks(tracks.times, tracks.positions, seed=11)
        n = tracks.n_frames
        np.testing.assert_array_equal(truth.sum(axis=0), np.full(5, round(0.04 * n)), err_msg=path.name)
        clean = valid & ~truth
        err = (noisy - tracks.positions)[clean]
        # depth (world Z) noise 15 mm, across 5 mm
        np.testing.assert_allclose(err.std(axis=0) * 1000, [5, 5, 15], rtol=0.15, err_msg=path.name)
        big = np.linalg.norm(noisy - tracks.positions, axis=-1)[truth]
        assert big.min() > 0.10, path.name
