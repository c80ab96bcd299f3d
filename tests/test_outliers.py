"""Outlier detection: bursts found, clean samples kept, on the real clips corrupted by motion.curves.noise."""
from __future__ import annotations

import numpy as np
import pytest

from motion.curves.noise import corrupt_tracks
from motion.curves.outliers import OutlierError, detect_outliers, running_repeated_median, settle_lag_samples
from tests.conftest import clip_tracks


def _swing(n=480, rate=120.0, seed=0, sigma=0.01):
    """Five effectors swinging like limbs (up to ~3 m/s), with Gaussian noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    phase = 2 * np.pi * 1.1 * t
    pos = np.zeros((n, 5, 3))
    for e in range(5):
        pos[:, e, 0] = 0.1 * e + 0.05 * np.sin(phase + e)
        pos[:, e, 1] = 1.0 - 0.2 * e + 0.15 * np.cos(2 * phase + e)
        pos[:, e, 2] = 1.3 * t + 0.35 * np.sin(phase + 0.5 * e)
    return t, pos + rng.normal(0, sigma, pos.shape)


def test_bursts_anywhere_are_found_and_clean_samples_kept():
    t, pos = _swing()
    valid = np.ones((t.size, 5), dtype=bool)
    truth = np.zeros_like(valid)
    # single spikes, 4-frame bursts, two bursts one frame apart, bursts at both ends of the clip
    for e, (a, b) in [(0, (0, 4)), (0, (200, 201)), (1, (100, 104)), (1, (105, 109)), (2, (476, 480)),
                      (3, (50, 53)), (4, (300, 304)), (4, (10, 11))]:
        pos[a:b, e] += np.array([0.12, -0.08, 0.05]) * (1 + e % 2)
        truth[a:b, e] = True
    mask = detect_outliers(t, pos, valid)
    np.testing.assert_array_equal(mask & truth, truth)
    assert (mask & ~truth).sum() <= 2


def test_clean_track_has_no_outliers_and_inputs_are_not_modified():
    t, pos = _swing(seed=1)
    valid = np.ones((t.size, 5), dtype=bool)
    before = pos.copy()
    mask = detect_outliers(t, pos, valid)
    assert mask.sum() <= 2
    np.testing.assert_array_equal(pos, before)


def test_invalid_and_missing_samples_are_never_marked():
    t, pos = _swing(seed=2)
    valid = np.ones((t.size, 5), dtype=bool)
    pos[100:103, 1] += 0.3           # an outlier burst, but reported invalid already
    valid[100:103, 1] = False
    pos[200:230, 2] = np.nan         # a dropout (NaN, flagged invalid)
    valid[200:230, 2] = False
    pos[300, 3] = np.nan             # NaN but claimed valid: treated as missing
    mask = detect_outliers(t, pos, valid)
    assert not mask[100:103, 1].any() and not mask[200:230, 2].any() and not mask[300, 3]
    assert mask.sum() <= 2


def test_repeated_median_follows_motion_and_ignores_a_minority():
    t = np.arange(60) / 120.0
    line = np.stack([2.5 * t, -1.0 * t + 1, 0.3 + 0 * t], axis=1)
    np.testing.assert_allclose(running_repeated_median(t, line, 8), line, atol=1e-12)
    dirty = line.copy()
    dirty[20:24] += 0.3              # a 4-frame burst
    dirty[26:30] -= 0.2              # and another one nearby: 8 of a 17-sample window
    ref = running_repeated_median(t, dirty, 8)
    # exact away from the bursts; near them pulled a little, but far less than the bursts are off
    np.testing.assert_allclose(ref[:12], line[:12], atol=1e-12)
    np.testing.assert_allclose(ref[38:], line[38:], atol=1e-12)
    assert np.abs(ref - line).max() < 0.07
    assert np.linalg.norm(dirty - ref, axis=1)[[20, 21, 22, 23, 26, 27, 28, 29]].min() > 0.25


def test_window_decisions_settle_like_the_whole_clip(mocap_clips):
    """Live use: a sliding 1 s window decides like the whole clip once a sample is settled."""
    tracks = clip_tracks(mocap_clips[0])
    noisy, valid, truth = corrupt_tracks(tracks.times, tracks.positions, seed=5)
    whole = detect_outliers(tracks.times, noisy, valid)
    lag = settle_lag_samples()
    width, disagree, judged = 120, 0, 0
    for end in range(width, tracks.n_frames + 1, 7):
        sl = slice(end - width, end)
        window = detect_outliers(tracks.times[sl], noisy[sl], valid[sl])
        i = width - 1 - lag
        disagree += int((window[i] != whole[end - width + i]).sum())
        judged += 5
    assert disagree <= 0.01 * judged


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_real_clips_recall_and_false_positive_targets(mocap_clips, seed):
    """Target: recall >= 99 % and false positives <= 1 % of clean samples, per clip."""
    for path in mocap_clips:
        tracks = clip_tracks(path)
        noisy, valid, truth = corrupt_tracks(tracks.times, tracks.positions, seed=seed)
        mask = detect_outliers(tracks.times, noisy, valid)
        clean = valid & ~truth
        recall = (mask & truth).sum() / truth.sum()
        fp_rate = (mask & clean).sum() / clean.sum()
        assert recall >= 0.99, f"{path.name} seed {seed}: recall {recall:.4f}"
        assert fp_rate <= 0.01, f"{path.name} seed {seed}: false positives {fp_rate:.4f}"
        assert not (mask & ~valid).any()


def test_bad_input_is_named():
    t, pos = _swing(n=40)
    valid = np.ones((40, 5), dtype=bool)
    with pytest.raises(OutlierError, match="positions"):
        detect_outliers(t, pos[..., :2], valid)
    with pytest.raises(OutlierError, match="valid"):
        detect_outliers(t, pos, valid[:, :3])
    with pytest.raises(OutlierError, match="times"):
        detect_outliers(t[:-1], pos, valid)
    with pytest.raises(OutlierError, match="max_burst"):
        detect_outliers(t, pos, valid, max_burst=0)
    with pytest.raises(OutlierError, match="floor_m"):
        detect_outliers(t, pos, valid, floor_m=-1)


def _demo_limbs(shared_data):
    """The Pose2Sim demo's cam02 + cam04 shoulders, elbows, hips and knees triangulated as triangulate
    does (MediaPipe, the left/right fix): (times (100,), points (100, 8, 3) NaN where not, the triangulation)."""
    from motion.capture.pose import left_right_of_views, limb_points, swap_limb_points
    from tests.demo_data import DEMO_FPS, demo_cameras, demo_points

    views = [1, 3]                                           # cam02, cam04
    group = demo_cameras(shared_data).subset(["cam02", "cam04"])
    px, conf, kpx, kconf = (a[views] for a in demo_points(shared_data))
    lr = left_right_of_views(group, px, conf, kpx, kconf)
    limb_px, limb_conf = swap_limb_points(*limb_points(px, conf, kpx, kconf), lr.swapped)
    r = group.triangulate(limb_px[:, :, 5:], limb_conf[:, :, 5:], max_reprojection_px=15.0)
    pos = np.where(r.valid[..., None], r.points, np.nan)
    return np.arange(len(pos)) / DEMO_FPS, pos, r


def test_samples_at_the_edges_of_a_long_gap_are_judged_by_their_own_side(shared_data):
    """The Pose2Sim demo's cam02 + cam04 (MediaPipe, the left/right fix), its shoulders, elbows, hips and
    knees triangulated as triangulate does: with the person out of view in frames 40-59 (the
    issue #17 fault "person leaves"), the samples beside the gap are outliers only where they are in
    the whole take. (A line drawn across the gap set aside hip and knee samples of frames 62-65:
    the spline then bridged 39 -> 66 through them, 0.1 m from where they were.)"""
    t, pos, r = _demo_limbs(shared_data)
    whole = detect_outliers(t, pos, r.valid)
    gap = np.zeros(len(t), dtype=bool)
    gap[40:60] = True
    cut = detect_outliers(t, np.where(gap[:, None, None], np.nan, pos), r.valid & ~gap[:, None])
    beside = np.r_[32:40, 60:68]
    assert r.valid[beside].mean() > 0.8                      # the edges are there to be judged
    extra = cut[beside] & ~whole[beside]
    assert not extra.any(), [(int(beside[i]), int(k)) for i, k in zip(*np.nonzero(extra))]
    assert not cut[gap].any()
