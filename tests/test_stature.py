"""The person's stature from the top of their silhouette (issue #29): motion.capture.pose.head_top_px on
masks, motion.capture.self_calibration.stature_from_silhouette on a scene of known heights, and on the
walk render against its truth (../shared/data/render; skipped without it, or without mediapipe).
The figures: bench/RESULTS.md "Scale from the stated height: the top of the head (issue #29)"."""
from __future__ import annotations

import numpy as np
import pytest

from motion.capture.multiview import Camera, CameraGroup
from motion.capture.pose import head_top_px
from motion.capture.self_calibration import (SOLE_KEYPOINT_ABOVE_FLOOR_M, head_top_heights,
                                             stature_from_silhouette)


def _landmarks(cx, cy, half=6.0):
    lm = np.full((33, 2), np.nan)
    lm[:11] = np.c_[np.linspace(cx - half, cx + half, 11), np.full(11, cy)]
    return lm


def test_head_top_is_the_masks_highest_crossing_to_a_fraction_of_a_pixel():
    mask = np.zeros((100, 80), np.float32)
    mask[40:, 30:50] = 1.0
    mask[39, 30:50] = 0.25                 # the outline's soft edge: level 0.1 crossed 0.6 px above row 39
    mask[20:, 70:] = 1.0                   # something else, far outside the head's columns
    x, y = head_top_px(mask, _landmarks(40, 50))
    assert x == pytest.approx(39.5) and y == pytest.approx(38.0 + 0.1 / 0.25)
    assert head_top_px(mask, _landmarks(40, 50), level=0.5)[1] == pytest.approx(39.0 + 0.25 / 0.75)


def test_head_top_missing_when_the_head_or_the_mask_is():
    mask = np.zeros((60, 60), np.float32)
    assert np.isnan(head_top_px(mask, _landmarks(30, 30))).all()       # no one in the mask
    lm = _landmarks(30, 30)
    lm[3] = np.nan
    mask[10:, :] = 1.0
    assert np.isnan(head_top_px(mask, lm)).all()                        # a head landmark missing


def _ring(n=4, radius=4.0, height=1.4):
    cams = []
    for k, az in enumerate(np.radians(np.arange(n) * 360.0 / n + 20)):
        c = np.array([radius * np.sin(az), height, radius * np.cos(az)])
        z = -c / np.linalg.norm(c)
        z[1] = -0.1
        z /= np.linalg.norm(z)
        x = np.cross([0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])
        K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
        cams.append(Camera(f"cam{k + 1}", K, np.zeros(5), R, -R @ c, 640, 480))
    return CameraGroup(tuple(cams))


def test_stature_of_a_walker_whose_head_top_and_soles_are_known():
    """A person 1.75 m tall walking a line: the top of the head 0.12 m above the ears' midpoint, bobbing
    3 cm below upright; the soles' keypoints SOLE_KEYPOINT_ABOVE_FLOOR_M above the floor where planted."""
    g = _ring()
    T = 90
    t = np.arange(T) / 30.0
    bob = 0.015 * (np.cos(2 * np.pi * 2 * t) - 1)                      # 0 .. -3 cm, two steps a second
    walk = np.c_[np.linspace(-0.6, 0.6, T), np.zeros(T), np.zeros(T)]
    head = walk + np.c_[np.zeros(T), 1.75 - 0.12 + bob, np.zeros(T)]
    top = head + [0.0, 0.12, 0.0]
    tops = np.stack([c.project(top)[0] for c in g.cameras])
    soles = np.zeros((T, 4, 3))
    for k, dz in enumerate((0.1, -0.1, 0.1, -0.1)):                     # heels and toes, each foot planted half the time
        planted = ((np.arange(T) // 15) % 2 == k % 2)
        x = np.where(planted, np.round(walk[:, 0] / 0.3) * 0.3, walk[:, 0])
        soles[:, k] = np.c_[x, np.where(planted, 0.0, 0.08) + (0.015 if k < 2 else 0.0) + SOLE_KEYPOINT_ABOVE_FLOOR_M,
                            np.full(T, dz)]
    sole_px = np.stack([c.project(soles)[0] for c in g.cameras])
    heights = head_top_heights(g, tops, head)
    assert np.allclose(heights, top[:, 1], atol=1e-6)
    st = stature_from_silhouette(g, tops, head, sole_px, np.ones(sole_px.shape[:3]), rate_hz=30.0)
    assert st.views == 4 and st.frames == T
    stature = st.top - st.floor + SOLE_KEYPOINT_ABOVE_FLOOR_M
    assert 1.74 <= stature <= 1.751, st                                # the top of the bob, not its mean
    # No top in most frames: no stature (the caller falls back to the ear rule).
    few = tops.copy()
    few[:, 5:] = np.nan
    assert stature_from_silhouette(g, few, head, sole_px, np.ones(sole_px.shape[:3])) is None


@pytest.fixture(scope="module")
def walk_detections(shared_data, tmp_path_factory):
    pytest.importorskip("mediapipe", reason="the silhouette needs mediapipe 0.10.21 (pip install -e '.[pose]')")
    from bench.height import detections
    from bench.renders import CAMERAS

    root = shared_data / "render"
    if not all((root / "walk" / "videos" / f"{c}.mp4").is_file() for c in CAMERAS):
        pytest.skip(f"the walk render's videos are not at {root / 'walk' / 'videos'}")
    return detections("walk", tmp_path_factory.mktemp("height"), root)


def test_the_walks_stature_with_the_true_cameras(walk_detections, shared_data):
    from bench.height import HEIGHT_M, true_stature

    t = true_stature("walk", walk_detections, root=shared_data / "render")
    assert t["views"] == 4
    assert abs(t["stature_m"] / HEIGHT_M - 1) < 0.02, t                  # the ear rule: +5.3 %
    assert abs(t["ear_rule_m"] / HEIGHT_M - 1) > 0.04, t


def test_the_person_calibration_scales_by_the_silhouette_and_says_so(walk_detections, shared_data):
    from bench.height import person_scale

    after = person_scale("walk", walk_detections, silhouette=True, root=shared_data / "render")
    assert "as the top of the head (the silhouette in 4 views" in after["note"], after
    before = person_scale("walk", walk_detections, silhouette=False, root=shared_data / "render")
    assert "by the ear rule (no silhouette)" in before["note"], before
    assert max(abs(x) for x in after["scale"]) < max(abs(x) for x in before["scale"]), (before, after)
