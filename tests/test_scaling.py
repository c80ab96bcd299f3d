"""Head-height scaling: a robust actor height, on real walks, a run and a jump, clean and corrupted."""
from __future__ import annotations

import numpy as np
import pytest

from motion.curves.noise import corrupt_tracks
from motion.body.scaling import ScalingError, estimate_actor_head_height, head_height_scale, scale_positions
from tests.conftest import clip_tracks


def _head_track(n=1200, height=1.70, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 120.0
    y = height + 0.02 * np.sin(2 * np.pi * 1.8 * t) + rng.normal(0, 0.01, n)   # walking bob + noise
    y[300:500] -= np.linspace(0, 0.5, 200) * np.sin(np.linspace(0, np.pi, 200))  # a crouch
    y[700:760] += 0.35 * np.sin(np.linspace(0, np.pi, 60))                      # a jump
    out = rng.random(n) < 0.05
    y[out] += rng.uniform(-0.4, 0.4, out.sum())                                  # gross outliers
    pos = np.zeros((n, 5, 3))
    pos[:, 0, 1] = y
    return pos, np.ones((n, 5), dtype=bool)


def test_head_height_is_the_top_of_the_bob_despite_crouch_jump_and_outliers():
    pos, valid = _head_track()
    est = estimate_actor_head_height(pos, valid)
    top = 1.70 + 0.02                                   # the walking bob's top: the upright height
    assert est == pytest.approx(top, abs=0.008)
    assert abs(np.median(pos[:, 0, 1]) - top) > 2 * abs(est - top)   # the median is pulled more
    # invalid samples do not count: mark the upright part invalid and the estimate moves
    valid2 = valid.copy()
    valid2[np.abs(pos[:, 0, 1] - 1.70) < 0.05, 0] = False
    assert abs(estimate_actor_head_height(pos, valid2) - top) > 0.03


def test_head_only_form_and_too_few_samples():
    pos, valid = _head_track()
    assert estimate_actor_head_height(pos[:, 0], valid[:, 0]) == estimate_actor_head_height(pos, valid)
    valid[:, 0] = False
    valid[:5, 0] = True
    with pytest.raises(ScalingError, match="only 5 valid"):
        estimate_actor_head_height(pos, valid)


def test_scale_positions_keeps_the_floor_and_missing_values():
    pos = np.array([[[0.1, 0.0, 0.2], [np.nan, np.nan, np.nan], [1.0, 1.5, -1.0], [0, 0, 0], [2, 2, 2]]])
    out = scale_positions(pos, 1.2)
    np.testing.assert_allclose(out[0, 0], [0.12, 0.0, 0.24])
    assert np.isnan(out[0, 1]).all()
    np.testing.assert_allclose(out[0, 2], [1.2, 1.8, -1.2])
    assert head_height_scale(1.55, 1.40) == pytest.approx(1.55 / 1.40)
    for bad in (0.0, -1.0, np.nan):
        with pytest.raises(ScalingError, match="scale"):
            scale_positions(pos, bad)
    with pytest.raises(ScalingError, match="actor_head_height"):
        head_height_scale(1.55, 0.0)


def test_jump_clip_gives_the_standing_height_not_the_median(mocap_clips, shared_data):
    tracks = clip_tracks(shared_data / "mocap" / "13_32.bvh")
    head_y = tracks.positions[:, 0, 1]
    standing = 0.5 * (head_y[:10].mean() + head_y[-10:].mean())   # stands still before and after
    valid = np.ones((tracks.n_frames, 5), dtype=bool)
    est = estimate_actor_head_height(tracks.positions, valid)
    # the flight (23 cm above standing) stays out; the estimate errs a little high, the safe side
    assert standing - 0.005 <= est <= standing + 0.06
    assert abs(np.median(head_y) - standing) > 0.03


def test_real_clips_estimate_is_robust_to_corruption_and_scales(mocap_clips):
    for path in mocap_clips:
        tracks = clip_tracks(path)
        valid = np.ones((tracks.n_frames, 5), dtype=bool)
        clean = estimate_actor_head_height(tracks.positions, valid)
        head_y = tracks.positions[:, 0, 1]
        lo, hi = np.percentile(head_y, [10, 100])
        assert lo <= clean <= hi, path.name
        for seed in (0, 1):
            noisy, nvalid, _ = corrupt_tracks(tracks.times, tracks.positions, seed=seed)
            assert estimate_actor_head_height(noisy, nvalid) == pytest.approx(clean, abs=0.015), path.name
        # scaling to a character: the scaled actor's head height is the character's
        s = head_height_scale(1.55, clean)
        assert estimate_actor_head_height(scale_positions(tracks.positions, s), valid) == pytest.approx(1.55, abs=0.01)


def test_live_warm_up_window_agrees_with_the_whole_walk(mocap_clips, shared_data):
    # steady walks; in 07_03 the head rises 8 cm over the clip, so its first seconds read lower
    # (a warm-up window is only as upright as the actor during it)
    for name in ("16_15.bvh", "xia_neutral_walk_01.bvh"):
        tracks = clip_tracks(shared_data / "mocap" / name)
        valid = np.ones((tracks.n_frames, 5), dtype=bool)
        whole = estimate_actor_head_height(tracks.positions, valid)
        warm = int(1.5 * tracks.fps)
        early = estimate_actor_head_height(tracks.positions[:warm], valid[:warm])
        assert early == pytest.approx(whole, abs=0.03), name
