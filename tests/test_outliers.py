"""Outlier detection: bursts found, clean samples kept, on the real clips corrupted by motion.curves.noise."""
from __future__ import annotations

import numpy as np
import pytest

from motion.curves.noise import corrupt_tracks
from motion.curves.outliers import (OutlierError, detect_outliers, lost_frame_edges, running_repeated_median,
                                   settle_lag_samples)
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


def test_judging_the_decided_frames_only_gives_their_mask_unchanged():
    """Live, each window decides its newest frames: judging only the points seen there gives
    those frames' mask exactly as judging every point does."""
    t, pos = _swing(seed=3)
    valid = np.random.default_rng(3).random((t.size, 5)) > 0.2
    for e, (a, b) in [(0, (40, 43)), (2, (41, 42)), (4, (90, 94))]:
        pos[a:b, e] += 0.2
    valid[38:46, 1] = False      # a point not seen in the frames decided: not judged
    whole = detect_outliers(t, pos, valid, max_burst=2)
    assert whole[40:44].sum() >= 2          # bursts inside the frames decided
    judged = np.zeros(t.size, bool)
    judged[40:44] = True
    part = detect_outliers(t, pos, valid, max_burst=2, judged=judged)
    np.testing.assert_array_equal(part[judged], whole[judged])
    assert not part[:, 1].any()              # not seen in the frames decided: not judged at all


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


def _demo_limbs(shared_data, cameras=("cam02", "cam04"), effectors=False):
    """The Pose2Sim demo's shoulders, elbows, hips and knees (the five effectors first with
    `effectors`) of a camera pair triangulated as triangulate does (MediaPipe, the left/right fix):
    (times (100,), points (100, 8 or 13, 3) NaN where not, the triangulation)."""
    from motion.capture.pose import left_right_of_views, limb_points, swap_limb_points
    from tests.demo_data import DEMO_CAMERAS, DEMO_FPS, demo_cameras, demo_points

    views = [DEMO_CAMERAS.index(c) for c in cameras]
    group = demo_cameras(shared_data).subset(list(cameras))
    px, conf, kpx, kconf = (a[views] for a in demo_points(shared_data))
    lr = left_right_of_views(group, px, conf, kpx, kconf)
    limb_px, limb_conf = swap_limb_points(*limb_points(px, conf, kpx, kconf), lr.swapped)
    first = 0 if effectors else 5
    r = group.triangulate(limb_px[:, :, first:], limb_conf[:, :, first:], max_reprojection_px=15.0)
    pos = np.where(r.valid[..., None], r.points, np.nan)
    return np.arange(len(pos)) / DEMO_FPS, pos, r


def _lose_frames(pos, valid, frames):
    """The take with nothing seen in `frames` (a camera or its detector down): (positions, valid)."""
    valid = valid.copy()
    valid[frames] = False
    return np.where(valid[..., None], pos, np.nan), valid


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


def test_lost_frames_are_stretches_where_no_point_was_seen():
    t = np.arange(100) / 60.0
    valid = np.ones((100, 5), dtype=bool)
    valid[:4] = False                   # a start shorter than max_gap_s (0.25 s = 15 frames): not lost
    valid[30:60, 2] = False             # one point missed for 30 frames, the others seen: not lost
    valid[40:66] = False                # 26 frames with nothing seen: lost, between frames 39 and 66
    valid[80:] = False                  # the last 20 frames (a camera that stops): lost after frame 79
    assert np.allclose(lost_frame_edges(t, valid, 0.25) * 60.0, [39, 66, 79])
    assert lost_frame_edges(t, np.zeros_like(valid), 0.25).size == 0
    assert lost_frame_edges(t, np.ones_like(valid), 0.25).size == 0


def test_a_few_samples_beside_lost_frames_are_not_judged_by_a_line_across_them(shared_data):
    """The demo's cam02 + cam04 with frames 40-65 lost (issue #17's "detector killed": its 26-frame
    gap): the feet's and the left hip's samples 66-68 sit between the lost frames and their own next
    miss. The line's window, shifted to keep its 17 samples, reached 0.37 s past them and missed the
    moving leg; set aside, they widened the gap past what the spline bridges, and the leg was held
    through frames 40-74 (bench/faults.py, the stages alone: +11.7 mm outside the fault). Beside
    the lost frames, the spline judges them: kept, as in the whole take. (The price: a sample at
    the lost frames' edge is judged by its side's trend alone, so this take's right shoulder at
    frame 66, 3 cm from where four cameras put it, goes where its next samples, 5-7 cm off, lead.)"""
    t, pos, r = _demo_limbs(shared_data, effectors=True)
    leg = [3, 4, 9]                                          # LeftFoot, RightFoot, LeftHip
    whole = detect_outliers(t, pos, r.valid)
    cut_pos, cut_valid = _lose_frames(pos, r.valid, np.r_[40:66])
    cut_valid[69:75, 9] = False                              # the left hip's own short gap, as in that run
    cut = detect_outliers(t, np.where(cut_valid[..., None], cut_pos, np.nan), cut_valid)
    after = np.r_[66:69]
    assert cut_valid[np.ix_(after, leg)].all() and not whole[np.ix_(after, leg)].any()
    assert not cut[np.ix_(after, leg)].any(), np.argwhere(cut[np.ix_(after, leg)]).tolist()


def test_a_wrong_sample_beside_lost_frames_is_still_found_and_spotty_stretches_keep_the_line(shared_data):
    """The demo's cam01 + cam02: MediaPipe misses the left foot every few frames after frame 65, and
    its samples 70-71 are wrong (17-24 cm from where all four cameras put it; outliers in the whole
    take). With frames 40-70 lost, sample 71 is the foot's first after them and, beside them, is
    judged by the spline with itself left out: still an outlier (a spline through it passes through
    it). In the whole take nothing is lost, so the spotty stretch keeps the line's judgement
    (exempting every sparse sample kept 70-71 and took the foot's p95 from 78 to 170 mm)."""
    t, pos, r = _demo_limbs(shared_data, ("cam01", "cam02"), effectors=True)
    foot = 3                                                 # LeftFoot
    assert lost_frame_edges(t, r.valid, 0.25).size == 0
    whole = detect_outliers(t, pos, r.valid)
    assert whole[70, foot] and whole[71, foot]
    cut_pos, cut_valid = _lose_frames(pos, r.valid, np.r_[40:71])
    assert cut_valid[71, foot] and not cut_valid[72:75, foot].any()
    cut = detect_outliers(t, cut_pos, cut_valid)
    assert cut[71, foot]


def test_the_reference_at_a_few_samples_is_the_whole_reference_there():
    """The leave-one-out fits beside lost frames evaluate the reference at one sample: only the
    segments within max_gap_s of it are fitted (the cost stays linear in a long take with many lost
    stretches), and the value is the one the whole evaluation gives."""
    from motion.curves.outliers import _reference_spline

    t, pos = _swing(n=900)
    x = pos[:, 0]
    keep = np.ones(t.size, dtype=bool)
    keep[200:260] = False                   # a gap longer than max_gap_s: two segments
    keep[400:404] = False                   # a short one, bridged
    keep[::7] = False
    fallback = np.zeros_like(x)
    whole = _reference_spline(t, x, keep, 10.0, 0.25, fallback)
    at = np.array([0, 199, 230, 261, 402, 899])
    assert np.allclose(_reference_spline(t, x, keep, 10.0, 0.25, fallback, at=at), whole[at], rtol=0, atol=1e-12)


def _walking_foot(n=90, rate=30.0, seed=0, phase=0.15):
    """Five copies of a walking foot at 30 fps (stride 1.4 m every 1.1 s, 40 % of it a swing that eases
    into the stance), 10 mm of noise each; the take starts `phase` of a step in, mid-swing (5-6 m/s)."""
    t = np.arange(n) / rate
    steps = t / 1.1 + phase
    u = np.clip((steps % 1.0) / 0.4, 0, 1)                    # through the swing 0 -> 1, 1 in stance
    ease = u ** 3 * (10 - 15 * u + 6 * u ** 2)
    pos = np.zeros((n, 5, 3))
    pos[..., 0] = 0.1 * np.arange(5)
    pos[..., 1] = (0.08 + 0.12 * np.sin(np.pi * u))[:, None]
    pos[..., 2] = (1.4 * (np.floor(steps) + ease))[:, None]
    return t, pos + np.random.default_rng(seed).normal(0, 0.01, pos.shape)


@pytest.mark.parametrize("reverse", [False, True])
def test_a_foot_swinging_at_the_takes_end_keeps_its_right_samples(reverse):
    """A foot swinging at the take's start (or, reversed, its end) is no line over the 17 samples of the
    first reference, whose window is shifted inward there: the line set the right first samples aside
    (0-4 here; walk cam1 + cam2's and cam1 + cam4's left foot 0-1, 30-59 mm from the truth) and the
    spline, extrapolated over the swing, missed them by far more than its own noise scale. Judged at
    the line's scale where the spline extrapolates, they are kept; a wrong sample in mid-take is still
    caught."""
    t, pos = _walking_foot()
    if reverse:
        pos = pos[::-1].copy()
    wrong = 40 if reverse else 50
    pos[wrong, 0] += [0.0, 0.1, 0.25]
    mask = detect_outliers(t, pos, np.ones((t.size, 5), dtype=bool))
    assert np.flatnonzero(mask[:, 0]).tolist() == [wrong]
    assert not mask[:, 1:].any()
    # off (a causal live window, whose newest end is no end of the take): the extrapolation at its own scale
    off = detect_outliers(t, pos, np.ones((t.size, 5), dtype=bool), ends_at_line_scale=False)
    ends = slice(85, None) if reverse else slice(0, 5)
    assert off[wrong, 0] and off[ends, 0].any()
