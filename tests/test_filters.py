"""The baseline smoothers: each does what its definition says, on synthetic and on real tracks."""
from __future__ import annotations

import numpy as np
import pytest

from motion.curves.filters import (
    FilterError, OneEuroFilter, butterworth_zero_phase, hampel_filter, kalman_rts_smoother, one_euro_filter,
    oracle_filter,
)
from motion.curves.noise import corrupt_tracks
from tests.conftest import clip_tracks

RATE = 120.0


def _tone(freq_hz, n=2400, amp=0.1):
    t = np.arange(n) / RATE
    pos = np.zeros((n, 5, 3))
    pos[:, :, 0] = amp * np.sin(2 * np.pi * freq_hz * t)[:, None]
    pos[:, :, 1] = 1.0
    return t, pos, np.ones((n, 5), dtype=bool)


def _gain(out, pos):
    mid = slice(out.shape[0] // 4, 3 * out.shape[0] // 4)
    return out[mid, 0, 0].std() / pos[mid, 0, 0].std()


def test_hampel_replaces_spikes_by_the_window_median_only():
    t, pos, valid = _tone(0.5, n=200)
    dirty = pos.copy()
    dirty[50, 1, 0] += 0.3
    dirty[120, 3, 2] -= 0.2
    out, ok = hampel_filter(t, dirty, valid)
    np.testing.assert_array_equal(ok, valid)
    np.testing.assert_allclose(out[50, 1, 0], np.median(dirty[47:54, 1, 0]))
    assert abs(out[120, 3, 2]) < 1e-12
    # away from the spikes a smooth track is left almost as it was
    keep = np.ones(200, bool)
    keep[[50, 120]] = False
    assert np.abs(out[keep] - pos[keep]).max() < 2e-3


def test_butterworth_response_is_the_zero_phase_order_4_one():
    for f, expected in [(3.0, 1 / (1 + (3 / 6) ** 4)), (6.0, 0.5), (12.0, 1 / (1 + 2.0 ** 4))]:
        t, pos, valid = _tone(f)
        out, ok = butterworth_zero_phase(t, pos, valid, order=4, cutoff_hz=6.0)
        assert ok.all()
        # |H|^2 of a 2nd-order Butterworth, applied forward and backward
        assert _gain(out, pos) == pytest.approx(expected, abs=0.01)
    # zero phase: the filtered sine is not shifted in time
    t, pos, valid = _tone(2.0)
    out, _ = butterworth_zero_phase(t, pos, valid)
    lag = np.argmax(np.correlate(out[600:1800, 0, 0], pos[600:1800, 0, 0], "full")) - 1199
    assert lag == 0


def test_butterworth_fills_short_gaps_and_leaves_long_ones():
    t, pos, valid = _tone(1.0, n=600)
    valid[100:110, 2] = False            # 83 ms
    valid[300:400, 2] = False            # 0.83 s
    pos[~valid] = np.nan
    out, ok = butterworth_zero_phase(t, pos, valid, max_gap_s=0.25)
    assert ok[100:110, 2].all() and not ok[300:400, 2].any()
    assert np.isnan(out[300:400, 2]).all()
    truth = 0.1 * np.sin(2 * np.pi * 1.0 * t[100:110])
    np.testing.assert_allclose(out[100:110, 2, 0], truth, atol=3e-3)


def test_filters_reject_non_uniform_times():
    t, pos, valid = _tone(1.0, n=100)
    t = t.copy()
    t[50:] += 0.05
    with pytest.raises(FilterError, match="uniformly"):
        butterworth_zero_phase(t, pos, valid)


def test_one_euro_is_causal_and_follows_with_little_lag_when_fast():
    t, pos, valid = _tone(1.0, n=480)
    out, ok = one_euro_filter(t, pos, valid, min_cutoff=1.0, beta=5.0)
    changed = pos.copy()
    changed[300:] += 1.0
    out2, _ = one_euro_filter(t, changed, valid, min_cutoff=1.0, beta=5.0)
    np.testing.assert_array_equal(out[:300], out2[:300])   # the future does not leak back
    # a constant track is left exactly alone
    const = np.ones_like(pos)
    out3, _ = one_euro_filter(t, const, valid)
    np.testing.assert_allclose(out3, const)
    # higher beta -> less lag on the moving coordinate
    slow, _ = one_euro_filter(t, pos, valid, min_cutoff=0.5, beta=0.0)
    quick, _ = one_euro_filter(t, pos, valid, min_cutoff=0.5, beta=20.0)
    assert np.abs(quick - pos)[120:, 0, 0].mean() < 0.5 * np.abs(slow - pos)[120:, 0, 0].mean()


def test_one_euro_holds_its_state_over_missing_samples():
    flt = OneEuroFilter(min_cutoff=1.0, beta=0.0)
    a = flt.step(0.0, [1.0, 2.0])
    b = flt.step(0.1, [np.nan, 3.0], [True, True])
    assert np.isnan(b[0]) and np.isfinite(b[1])
    c = flt.step(0.2, [2.0, 3.0])
    # coordinate 0 was last seen at t=0: it filters with dt = 0.2
    alpha = 1 / (1 + 1 / (2 * np.pi * 1.0 * 0.2))
    assert c[0] == pytest.approx(1.0 + alpha * (2.0 - 1.0))
    np.testing.assert_allclose(a, [1.0, 2.0])


def test_kalman_rts_is_exact_on_constant_velocity_and_bridges_gaps():
    n = 300
    t = np.arange(n) / RATE
    pos = np.zeros((n, 5, 3))
    pos[..., 0] = (0.5 + 1.5 * t)[:, None]
    pos[..., 2] = (-2.0 * t)[:, None]
    valid = np.ones((n, 5), bool)
    valid[100:120, 1] = False
    dirty = pos.copy()
    dirty[~valid] = np.nan
    out, ok = kalman_rts_smoother(t, dirty, valid)
    assert ok.all()
    np.testing.assert_allclose(out, pos, atol=1e-6)
    # noise is reduced on a moving track
    rng = np.random.default_rng(0)
    t2, tone, v2 = _tone(1.0, n=600)
    noisy = tone + rng.normal(0, 0.01, tone.shape)
    sm, _ = kalman_rts_smoother(t2, noisy, v2, accel_psd=1.0, meas_std=0.01)
    assert np.sqrt(np.mean((sm - tone) ** 2)) < 0.5 * 0.01


def test_oracle_is_butterworth_without_the_known_outliers():
    t, pos, valid = _tone(1.0, n=400)
    mask = np.zeros_like(valid)
    mask[200:203, 4] = True
    dirty = pos.copy()
    dirty[mask] += 0.3
    out, ok = oracle_filter(t, dirty, valid, mask)
    ref, ref_ok = butterworth_zero_phase(t, pos, valid & ~mask)
    np.testing.assert_allclose(out, ref, atol=1e-12)
    np.testing.assert_array_equal(ok, ref_ok)
    with pytest.raises(FilterError, match="truth_outlier_mask"):
        oracle_filter(t, dirty, valid, mask[:, :3])


@pytest.mark.parametrize("call, word", [
    (lambda t, p, v: hampel_filter(t, p, v, window=2), "window"),
    (lambda t, p, v: butterworth_zero_phase(t, p, v, order=3), "order"),
    (lambda t, p, v: butterworth_zero_phase(t, p, v, cutoff_hz=80.0), "cutoff_hz"),
    (lambda t, p, v: one_euro_filter(t, p, v, min_cutoff=0.0), "min_cutoff"),
    (lambda t, p, v: kalman_rts_smoother(t, p, v, meas_std=-1.0), "meas_std"),
    (lambda t, p, v: kalman_rts_smoother(t, p, v[:, :2]), "valid"),
])
def test_bad_parameters_are_named(call, word):
    t, pos, valid = _tone(1.0, n=50)
    with pytest.raises(FilterError, match=word):
        call(t, pos, valid)


def test_baselines_reduce_noise_on_real_clips(mocap_clips):
    """Noise only (no outliers): every smoother must beat the raw noisy tracks on real motion."""
    for path in mocap_clips[:3]:
        tr = clip_tracks(path)
        noisy, valid, truth = corrupt_tracks(tr.times, tr.positions, seed=4, outlier_rate=0.0)
        raw = np.sqrt(np.mean(np.sum((noisy - tr.positions)[valid] ** 2, axis=-1)))
        for name, (out, ok) in {
            "butterworth": butterworth_zero_phase(tr.times, noisy, valid),
            "hampel": hampel_filter(tr.times, noisy, valid),
            # the defaults are tuned for tracks with outliers; without them a fast-following beta wins
            "one_euro": one_euro_filter(tr.times, noisy, valid, min_cutoff=6.0, beta=30.0),
            "kalman": kalman_rts_smoother(tr.times, noisy, valid, accel_psd=10.0, meas_std=0.01),
            "oracle": oracle_filter(tr.times, noisy, valid, truth),
        }.items():
            err = np.sqrt(np.mean(np.sum((out - tr.positions)[ok & valid] ** 2, axis=-1)))
            limit = {"hampel": 1.0, "one_euro": 0.9}.get(name, 0.7)
            assert err < limit * raw, (path.name, name, err, raw)
            assert ok[valid].mean() > 0.97, (path.name, name)
