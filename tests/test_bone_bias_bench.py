"""bench/bone_bias.py: the bone-length estimators and the offset / scatter split (issue #25), on the
rendered walk's true joints with a known offset and a known scatter added."""
from __future__ import annotations

import numpy as np
import pytest

from bench import bone_bias as B
from bench import truth as T


@pytest.fixture(scope="module")
def walk(shared_data):
    clip = shared_data / "render" / "walk"
    if not (clip / "truth.csv").exists():
        pytest.skip(f"the rendered walk's truth is not at {clip / 'truth.csv'}")
    return T.load_truth(clip)[:, :13]


def _hips(truth):
    return T._I["LeftHip"], T._I["RightHip"]


def test_scatter_lengthens_a_short_bone_and_the_estimators_take_some_of_it_back(walk):
    a, b = _hips(walk)
    v = walk[:, b] - walk[:, a]
    true = B.median_length(v)
    rng = np.random.default_rng(0)
    noisy = v + rng.normal(0.0, 0.03, v.shape)           # 3 cm a component on a ~20 cm width
    assert B.median_length(noisy) > 1.03 * true           # E|v + n| > |v|: several % long
    for est in (B.smoothed_length(noisy, 9), B.scatter_subtracted_length(noisy)):
        assert abs(est / true - 1) < abs(B.median_length(noisy) / true - 1)
    # no scatter: every estimator gives the bone back (the walk's hips turn slowly enough for 9 frames)
    assert B.smoothed_length(v, 9) == pytest.approx(true, rel=0.01)
    assert B.scatter_subtracted_length(v) == pytest.approx(true, rel=0.01)


def test_offset_and_scatter_split_a_placement_from_a_noise(walk):
    a, b = _hips(walk)
    F = T.body_frames(walk)
    true = B.median_length(walk[:, b] - walk[:, a])
    points = walk.copy()
    # each hip 1 cm outward in the body's frame (columns: left, up, forward): the width 2 cm long
    points[:, a] += F[:, :, 0] * 0.01
    points[:, b] -= F[:, :, 0] * 0.01
    offset, scatter = B.offset_and_scatter(points, walk, a, b)
    assert offset == pytest.approx(true + 0.02, abs=1e-3)
    assert scatter == pytest.approx(true, abs=1e-3)
    rng = np.random.default_rng(1)
    points[:, [a, b]] += rng.normal(0.0, 0.03, points[:, [a, b]].shape)
    offset, scatter = B.offset_and_scatter(points, walk, a, b)
    assert offset == pytest.approx(true + 0.02, abs=0.01)
    assert scatter > true + 0.005                         # the noise's share: long
    points[5, a] = np.nan                                 # a frame without an end is left out
    assert np.isfinite(B.offset_and_scatter(points, walk, a, b)).all()
