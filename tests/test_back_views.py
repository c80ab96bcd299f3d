"""The rendered people's back views (../shared/data/render): the offline left/right decision of the
legs against the truth, where a back view crosses them (motion.capture.multiview.resolve_left_right_offline,
motion.capture.pose.left_right_of_views)."""
from __future__ import annotations

import numpy as np
import pytest

from bench import truth as T


def _views(render, clip, cameras):
    """Each camera's precomputed MediaPipe landmarks as the triangulate node's views: the effectors
    (the ears' midpoint, wrists, ankles) and the keypoints, visibility as confidence."""
    from bench.renders import render_keypoints
    from motion.capture.pose import KEYPOINT_NAMES

    k = {n: i for i, n in enumerate(KEYPOINT_NAMES)}
    out = []
    for cam in cameras:
        kp, kc = render_keypoints(clip, cam, root=render)
        eff = np.stack([(kp[:, k["left_ear"]] + kp[:, k["right_ear"]]) / 2] +
                       [kp[:, k[n]] for n in ("left_wrist", "right_wrist", "left_ankle", "right_ankle")], axis=1)
        ec = np.stack([np.minimum(kc[:, k["left_ear"]], kc[:, k["right_ear"]])] +
                      [kc[:, k[n]] for n in ("left_wrist", "right_wrist", "left_ankle", "right_ankle")], axis=1)
        out.append((eff, ec, kp, kc))
    return [np.stack([v[f] for v in out]) for f in range(4)]


def _legs_crossed(group, limb_px, limb_conf, truth):
    """(T,) the triangulated hips, knees and ankles lie nearer the truth's other side's than their own."""
    from motion.capture.pose import LIMB_SWAP_GROUPS

    X = group.triangulate(limb_px, limb_conf, max_reprojection_px=np.inf).points
    legs = LIMB_SWAP_GROUPS[1]
    own = np.mean([np.linalg.norm(X[:, a] - truth[:, a], axis=-1) + np.linalg.norm(X[:, b] - truth[:, b], axis=-1)
                   for a, b in legs], axis=0)
    other = np.mean([np.linalg.norm(X[:, a] - truth[:, b], axis=-1) + np.linalg.norm(X[:, b] - truth[:, a], axis=-1)
                     for a, b in legs], axis=0)
    return other < own


def test_a_back_views_crossed_legs_are_undone(shared_data):
    """Dance, cam2 + cam3 (cam3 sees the dancer from behind): in frames 20-24 MediaPipe crosses cam3's
    hips, knees and ankles, while cam2 sees the legs one behind the other; the geometry fits the
    crossed legs, and with the anatomy weighed as before (0.02, every frame alike) the legs reached
    the spline crossed in frames 20-28. Now every frame's legs of 15-40 lie on their own side."""
    from motion.capture.multiview import load_camera_group
    from motion.capture.pose import left_right_of_views, limb_points, swap_limb_points

    render = shared_data / "render"
    if not (render / "dance" / "truth.csv").exists():
        pytest.skip(f"the rendered dance is not at {render / 'dance'}")
    pair = ["cam2", "cam3"]
    group = load_camera_group(render / "dance" / "calib.yaml", pair)
    truth = T.load_truth(render / "dance")[:, :13]
    E, C, K, KC = _views(render, "dance", pair)
    px, conf = limb_points(E, C, K, KC)
    before = left_right_of_views(group, E, C, K, KC, track_max_px=15.0, anatomy_per_sine=None)
    after = left_right_of_views(group, E, C, K, KC, track_max_px=15.0)
    crossed_before = _legs_crossed(group, *swap_limb_points(px, conf, before.swapped), truth)
    crossed = _legs_crossed(group, *swap_limb_points(px, conf, after.swapped), truth)
    assert crossed_before[15:40].sum() >= 5, np.where(crossed_before)[0]      # the defect is in this data
    assert not crossed[15:40].any(), np.where(crossed)[0]
    assert crossed.sum() <= crossed_before.sum() - 5, np.where(crossed)[0]
