"""Spline fitting: the smoothing spline itself, lam choice, gaps and segments, resampling, live lag."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import make_smoothing_spline

from motion.curves.filters import butterworth_zero_phase, hampel_filter
from motion.curves.noise import corrupt_tracks
from motion.curves.outliers import detect_outliers
from motion.curves.splines import (
    LaggedSplineFitter, SplineError, ambiguous_stretches, fit_bspline, fit_lagged, fit_positions, gcv_lambda,
    resample_uniform, robust_smoothing_spline, smoothing_lambda, smoothing_spline,
)
from tests.conftest import clip_tracks


def _rms_mm(a, b):
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1))) * 1000)


def test_smoothing_spline_is_scipys_smoothing_spline():
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.004, 0.012, 120))
    y = rng.standard_normal((120, 3))
    at = np.linspace(t[0], t[-1], 777)
    for lam in (0.0, 1e-7, 1e-5, 1e-3):
        ours = smoothing_spline(t, y, lam)
        ref = make_smoothing_spline(t, y, lam=lam)
        np.testing.assert_allclose(ours(at), ref(at), atol=1e-9)
        np.testing.assert_allclose(ours(at, 1), ref(at, 1), rtol=1e-7, atol=1e-7)
    # one lam per column is the same as separate fits
    per = smoothing_spline(t, y, [1e-6, 1e-4, 0.0])
    for c, lam in enumerate([1e-6, 1e-4, 0.0]):
        np.testing.assert_allclose(per(at)[:, c], smoothing_spline(t, y[:, c], lam)(at), atol=1e-12)


def test_weighted_smoothing_spline_is_scipys_weighted_spline():
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.004, 0.012, 90))
    y = rng.standard_normal((90, 3))
    w = rng.uniform(0.05, 3.0, 90)
    at = np.linspace(t[0], t[-1], 301)
    for lam in (1e-6, 1e-4):
        np.testing.assert_allclose(smoothing_spline(t, y, lam, w)(at), make_smoothing_spline(t, y, w=w, lam=lam)(at),
                                   atol=1e-8)
    # unit weights are the unweighted fit
    np.testing.assert_allclose(smoothing_spline(t, y, 1e-5, np.ones(90))(at), smoothing_spline(t, y, 1e-5)(at),
                               atol=1e-12)
    with pytest.raises(SplineError, match="weights"):
        smoothing_spline(t, y, 1e-5, np.zeros(90))
    with pytest.raises(SplineError, match="robust k"):
        robust_smoothing_spline(t, y, 1e-5, 0.0)
    with pytest.raises(SplineError, match="robust_k"):
        fit_bspline(t, y, np.ones(90, bool), t, cutoff_hz=4.5, robust_k=-1.0)


def test_robust_weights_keep_a_bad_stretch_out_of_a_real_clip(mocap_clips):
    """Real tracks with a tracker's outlier bursts left in: the Huber-weighted fit at the same cut-off is
    nearer the truth and jitters less than least squares; with no outliers it is about as accurate."""
    from motion.curves.tracks import acceleration_rms

    fps_of = lambda tr: 1.0 / float(np.median(np.diff(tr.times)))   # noqa: E731
    for path in mocap_clips[:2]:
        tracks = clip_tracks(path)
        noisy, valid, outliers = corrupt_tracks(tracks.times, tracks.positions, seed=5)
        assert outliers.any()
        plain, ok = fit_positions(tracks.times, noisy, valid, cutoff_hz=4.5)
        robust, rok = fit_positions(tracks.times, noisy, valid, cutoff_hz=4.5, robust_k=0.7)
        assert np.array_equal(ok, rok)
        err_plain, err_robust = _rms_mm(plain[ok], tracks.positions[ok]), _rms_mm(robust[ok], tracks.positions[ok])
        assert err_robust < 0.8 * err_plain, (path.name, err_robust, err_plain)
        fps = fps_of(tracks)
        truth_acc = acceleration_rms(tracks.positions, fps)
        assert np.nanmedian(acceleration_rms(robust, fps) / truth_acc) < np.nanmedian(acceleration_rms(plain, fps) / truth_acc)
        # Gaussian noise alone (no outliers, no dropouts): the weights' mean of 1 keeps the cut-off
        clean, cvalid, _ = corrupt_tracks(tracks.times, tracks.positions, seed=6, outlier_rate=0.0, dropout_rate=0.0)
        a, aok = fit_positions(tracks.times, clean, cvalid, cutoff_hz=4.5)
        b, _ = fit_positions(tracks.times, clean, cvalid, cutoff_hz=4.5, robust_k=0.7)
        ea, eb = _rms_mm(a[aok], tracks.positions[aok]), _rms_mm(b[aok], tracks.positions[aok])
        assert eb < 1.15 * ea, (path.name, eb, ea)


def test_ambiguous_stretches_are_where_far_samples_crowd():
    t = np.arange(60) / 30.0
    far = np.zeros(60, bool)
    far[[5, 40]] = True                      # lone far samples: no stretch
    assert ambiguous_stretches(t, far) == []
    far[20:27] = True                        # seven in a row: the windows (0.2 s = 6 samples each side) crowded
    (stretch,) = ambiguous_stretches(t, far)
    assert 20 - 2 * 6 <= stretch[0] <= 20 and 26 <= stretch[-1] <= 26 + 2 * 6
    np.testing.assert_array_equal(stretch, np.arange(stretch[0], stretch[-1] + 1))
    with pytest.raises(SplineError, match="departure_sigmas"):
        robust_smoothing_spline(t, np.sin(t), 1e-5, 0.7, departure_sigmas=-1.0)


def test_robust_weights_do_not_pull_the_fit_into_a_long_wrong_run(shared_data):
    """The rendered walk's cam3+cam4 right wrist (MediaPipe's precomputed landmarks, the true cameras, the
    outlier stage's detect_outliers): from frame 21 cam4's right wrist is on the left arm and the pair's
    hand is 0.1-0.47 m off for eight frames. Least squares follows the run; Huber's weights alone took the
    right samples before it (frames 15-20) for the outliers and pulled the fit into the run there; with the
    ambiguous stretch kept at weight 1 those frames are least squares' again (bench/RESULTS.md "The hands:
    the robust spline beside a long wrong run")."""
    from bench.truth import load_truth
    from motion.capture.multiview import load_camera_group

    root = shared_data / "render" / "walk"
    if not (root / "mediapipe" / "cam4.npy").exists():
        pytest.skip(f"no precomputed MediaPipe landmarks in {root / 'mediapipe'}")
    group = load_camera_group(root / "calib.yaml").subset(["cam3", "cam4"])
    lm = np.stack([np.load(root / "mediapipe" / f"{v}.npy") for v in ("cam3", "cam4")])[:, :, [16]]  # right wrist
    tri = group.triangulate(lm[..., :2], lm[..., 3], max_reprojection_px=15.0)
    t = np.genfromtxt(root / "truth.csv", delimiter=",", names=True)["time"]
    truth = load_truth(root, ["RightHand"])[:, 0]
    pts = np.where(tri.valid[..., None], tri.points, np.nan)
    valid = (tri.valid & ~detect_outliers(t, pts, tri.valid))[:, 0]
    err_in = np.linalg.norm(pts[:, 0] - truth, axis=1)
    assert valid[21:29].all() and np.all(err_in[21:29] > 0.1) and valid[30:40].all()     # the wrong run
    seg = np.flatnonzero(valid & (t < 2.0))
    assert seg[0] < 15
    tt, yy = t[seg], pts[seg, 0]
    lam = smoothing_lambda(4.5, 1 / 30)
    err = {name: dict(zip(seg, np.linalg.norm(f(tt) - truth[seg], axis=1)))
           for name, f in (("least squares", smoothing_spline(tt, yy, lam)),
                           ("huber alone", robust_smoothing_spline(tt, yy, lam, 0.7, departure_sigmas=0.0)),
                           ("robust", robust_smoothing_spline(tt, yy, lam, 0.7)))}
    before = [i for i in seg if 15 <= i <= 20]
    worst = {name: max(e[i] for i in before) for name, e in err.items()}
    assert worst["huber alone"] > worst["least squares"] + 0.05, worst       # the defect: pulled in
    assert worst["robust"] < worst["least squares"] + 0.01, worst
    after = [i for i in seg if 31 <= i <= 40]                                 # right samples stay right
    assert max(err["robust"][i] for i in after) < 0.03


@pytest.mark.parametrize("cutoff", [3.0, 6.0])
def test_cutoff_maps_to_a_second_order_butterworth_response(cutoff):
    t = np.arange(4800) / 120.0
    ratios = []
    for f in (cutoff / 2, cutoff, 2 * cutoff):
        y = np.sin(2 * np.pi * f * t)
        fitted, ok = fit_bspline(t, y, np.ones(t.size, bool), t, cutoff_hz=cutoff)
        mid = slice(1200, 3600)
        ratios.append(fitted[mid].std() / y[mid].std())
    expected = [1 / (1 + (k) ** 4) for k in (0.5, 1.0, 2.0)]
    np.testing.assert_allclose(ratios, expected, atol=2e-3)
    assert smoothing_lambda(cutoff, 1 / 120) == pytest.approx(1 / ((1 / 120) * (2 * np.pi * cutoff) ** 4))


def test_gcv_choice_is_at_least_as_good_as_scipys():
    rng = np.random.default_rng(1)
    t = np.arange(240) / 120.0
    truth = 0.3 * np.sin(2 * np.pi * 1.3 * t) + 0.1 * np.cos(2 * np.pi * 3.1 * t)
    y = truth + rng.normal(0, 0.01, t.size)
    lam = gcv_lambda(t, y)
    ours = smoothing_spline(t, y, lam)(t)
    scipy_fit = make_smoothing_spline(t, y)(t)   # scipy's own GCV search
    err_ours = np.sqrt(np.mean((ours - truth) ** 2))
    err_scipy = np.sqrt(np.mean((scipy_fit - truth) ** 2))
    assert err_ours <= 1.05 * err_scipy
    assert err_ours < 0.6 * 0.01   # well below the noise


def test_short_gaps_are_bridged_long_gaps_stay_invalid_and_segments_are_separate():
    t = np.arange(600) / 120.0
    y = np.stack([np.sin(2 * np.pi * 0.8 * t), np.cos(2 * np.pi * 0.5 * t)], axis=1)
    valid = np.ones(t.size, bool)
    valid[100:120] = False             # 0.17 s: bridged
    valid[300:360] = False             # 0.5 s: not bridged
    fitted, ok = fit_bspline(t, y, valid, t, smoothing=None, max_gap_s=0.25)
    assert ok[100:120].all() and not ok[300:360].any() and ok[:300].all() and ok[360:].all()
    np.testing.assert_allclose(fitted[100:120], y[100:120], atol=3e-3)
    assert np.isnan(fitted[300:360]).all()
    # the second segment is fitted on its own: changing the first does not touch it
    y2 = y.copy()
    y2[:300] += 5.0
    fitted2, _ = fit_bspline(t, y2, valid, t, smoothing=1e-5, max_gap_s=0.25)
    fitted1, _ = fit_bspline(t, y, valid, t, smoothing=1e-5, max_gap_s=0.25)
    np.testing.assert_allclose(fitted2[360:], fitted1[360:], atol=1e-12)


def test_per_column_validity_nan_values_and_no_extrapolation():
    t = np.arange(200) / 100.0
    y = np.stack([t, t ** 2, np.sin(t)], axis=1)
    valid = np.ones((200, 3), bool)
    valid[50:80, 1] = False            # column 1 loses 0.3 s: a long gap for it only
    y[150, 2] = np.nan                 # a NaN value counts as missing
    out_t = np.linspace(-0.5, 2.5, 301)
    fitted, ok = fit_bspline(t, y, valid, out_t, smoothing=None, max_gap_s=0.25)
    assert ok.shape == (301, 3)
    inside = (out_t >= -1e-9) & (out_t <= t[-1] + 1e-9)
    np.testing.assert_array_equal(ok[:, 0], inside)
    gap = (out_t > t[49]) & (out_t < t[80])
    assert not ok[gap, 1].any() and ok[gap, 0].all()
    np.testing.assert_allclose(fitted[inside & ~gap, 1], out_t[inside & ~gap] ** 2, atol=1e-3)
    assert ok[inside, 2].all()
    # shared validity: a row is valid only when every column is
    _, ok_rows = fit_bspline(t, y, valid[:, 0], out_t, smoothing=None)
    assert ok_rows.shape == (301,) and ok_rows[inside].all() and not ok_rows[~inside].any()


def test_too_short_segment_is_invalid():
    t = np.arange(30) / 120.0
    valid = np.zeros(30, bool)
    valid[10:14] = True                # 4 samples: below a cubic's minimum of 5
    fitted, ok = fit_bspline(t, np.ones(30), valid, t)
    assert not ok.any() and np.isnan(fitted).all()


def test_resample_uniform():
    t = np.cumsum(np.r_[0.0, np.full(99, 1 / 60)]) + 2.0
    grid = resample_uniform(t)
    np.testing.assert_allclose(grid, t, atol=1e-12)
    grid = resample_uniform(t, rate=120.0)
    assert grid[0] == 2.0 and grid[-1] <= t[-1] + 1e-12 and grid.size == 199
    np.testing.assert_allclose(np.diff(grid), 1 / 120.0)


def test_bad_input_is_named():
    t = np.arange(10) / 10.0
    with pytest.raises(SplineError, match="increase"):
        fit_bspline(t[::-1], np.zeros(10), np.ones(10, bool), t)
    with pytest.raises(SplineError, match="smoothing"):
        fit_bspline(t, np.zeros(10), np.ones(10, bool), t, smoothing="loess")
    with pytest.raises(SplineError, match="cutoff_hz"):
        fit_bspline(t, np.zeros(10), np.ones(10, bool), t, smoothing=1e-3, cutoff_hz=6)
    with pytest.raises(SplineError, match="valid"):
        fit_bspline(t, np.zeros((10, 2)), np.ones((10, 3), bool), t)
    with pytest.raises(SplineError, match="cutoff_hz"):
        smoothing_lambda(-1.0, 0.01)
    with pytest.raises(SplineError, match="does not follow"):
        f = LaggedSplineFitter(0.1)
        f.push(1.0, [0.0], True)
        f.push(1.0, [0.0], True)


def _real_piece(mocap_clips, seconds=2.5):
    tracks = clip_tracks(mocap_clips[0])
    n = min(tracks.n_frames, int(seconds * tracks.fps))
    noisy, valid, _ = corrupt_tracks(tracks.times[:n], tracks.positions[:n], seed=1, outlier_rate=0.0)
    return tracks.times[:n], noisy.reshape(n, 15), np.repeat(valid, 3, axis=1), tracks.positions[:n].reshape(n, 15)


def test_lagged_output_converges_to_offline_as_lag_grows(mocap_clips):
    t, values, valid, _ = _real_piece(mocap_clips, seconds=1.5)
    offline, ok_off = fit_bspline(t, values, valid, t, cutoff_hz=6.0)
    errors = []
    for lag in (0.0, 0.05, 0.15, 0.3):
        live, ok_live = fit_lagged(t, values, valid, lag, history_s=0.5, cutoff_hz=6.0)
        both = ok_off & ok_live
        errors.append(float(np.sqrt(np.mean((live - offline)[both] ** 2))) * 1000)
    assert all(a > b for a, b in zip(errors, errors[1:])), errors
    assert errors[0] > 1.0 and errors[-1] < 0.05, errors


def test_lagged_gcv_improves_with_lag_and_beats_the_raw_noise(mocap_clips):
    t, values, valid, truth = _real_piece(mocap_clips, seconds=1.5)
    raw = np.sqrt(np.nanmean((values - truth)[valid] ** 2)) * 1000
    err = []
    for lag in (0.0, 0.15):
        live, ok = fit_lagged(t, values, valid, lag, history_s=0.5)
        err.append(np.sqrt(np.mean((live - truth)[ok] ** 2)) * 1000)
    # at zero lag the newest sample sits on the spline's free end (worse than raw on fast feet);
    # 0.15 s of look-ahead is enough to halve the noise
    assert err[1] < 0.5 * err[0]
    assert err[1] < 0.5 * raw


def test_lagged_fitter_emits_each_sample_once_after_its_lag():
    f = LaggedSplineFitter(lag_s=0.05, history_s=0.3, cutoff_hz=5.0)
    t = np.arange(40) / 100.0
    emitted = []
    for i, ti in enumerate(t):
        for out_t, value, ok in f.push(ti, [np.sin(ti), ti], True):
            assert out_t <= ti - 0.05 + 1e-9      # never before its lag has passed
            emitted.append(out_t)
    emitted += [o[0] for o in f.flush()]
    np.testing.assert_allclose(emitted, t)


def test_outliers_then_splines_beat_raw_and_hampel_butterworth_on_real_clips(mocap_clips):
    """A loose guard of the end-to-end accuracy (bench numbers are in the report, not here)."""
    for path in mocap_clips[:3]:
        tracks = clip_tracks(path)
        noisy, valid, _ = corrupt_tracks(tracks.times, tracks.positions, seed=2)
        mask = detect_outliers(tracks.times, noisy, valid)
        fitted, ok = fit_positions(tracks.times, noisy, valid & ~mask)
        base, base_ok = butterworth_zero_phase(tracks.times, *hampel_filter(tracks.times, noisy, valid))
        common = ok & base_ok & valid
        ours = _rms_mm(fitted[common], tracks.positions[common])
        hb = _rms_mm(base[common], tracks.positions[common])
        raw = _rms_mm(noisy[common], tracks.positions[common])
        assert ours < 0.6 * hb and ours < 0.3 * raw, (path.name, ours, hb, raw)
        assert ok.mean() > 0.97
