"""The rendered people's back views (../shared/data/render): the offline left/right decision of the
legs against the truth, where a back view crosses them (motion.capture.multiview.resolve_left_right_offline,
motion.capture.pose.left_right_of_views; bench/back_views.py measures every pair)."""
from __future__ import annotations

import numpy as np
import pytest

from bench import truth as T


def _dance_pair(shared_data, pair):
    """The dance seen by `pair`: its cameras, truth (T, 13, 3), the views' precomputed landmarks
    (effectors and keypoints) and their limb_points (pixels, confidences)."""
    from bench.back_views import render_views
    from motion.capture.multiview import load_camera_group
    from motion.capture.pose import limb_points

    render = shared_data / "render"
    if not (render / "dance" / "truth.csv").exists():
        pytest.skip(f"the rendered dance is not at {render / 'dance'}")
    views = render_views("dance", pair, render)
    return (load_camera_group(render / "dance" / "calib.yaml", pair), T.load_truth(render / "dance")[:, :13],
            views, *limb_points(*views))


def _whole_leg(group, E, C, K, KC, **kw) -> np.ndarray:
    """(V, T, 2) the left/right decision with each leg whole, its hips with it (motion.capture.pose.
    LIMB_LEFT_RIGHT, the take's leg cost TAKE_LEG_SWAP_COST_M, as left_right_of_views decided before the
    hips were decided apart)."""
    from motion.capture.multiview import resolve_left_right_offline
    from motion.capture.pose import (KEYPOINT_NAMES, LIMB_ANATOMY_PER_SINE, LIMB_LEFT_RIGHT, LIMB_SWAP_COST_M,
                                     TAKE_LEG_SWAP_COST_M, limb_points)

    nose = KEYPOINT_NAMES.index("nose")
    return resolve_left_right_offline(group, *limb_points(E, C, K, KC), K[:, :, nose], KC[:, :, nose],
                                      **{**LIMB_LEFT_RIGHT, "swap_cost": (LIMB_SWAP_COST_M, TAKE_LEG_SWAP_COST_M),
                                         "anatomy_per_sine": LIMB_ANATOMY_PER_SINE, "track_max_px": 15.0,
                                         **kw}).swapped


def test_a_back_views_crossed_legs_are_undone(shared_data):
    """Dance, cam2 + cam3 (cam3 sees the dancer from behind): in frames 20-24 MediaPipe crosses cam3's
    hips, knees and ankles, while cam2 sees the legs one behind the other; the geometry fits the
    crossed legs, and with the leg decided whole and the anatomy weighed as before (0.02, every
    frame alike) the legs reached the spline crossed in frames 20-28. Weighed by how well the views
    fix the facing (LIMB_ANATOMY_PER_SINE), and the hips decided apart, every frame's legs of 15-40
    lie on their own side."""
    from bench.back_views import crossed_limbs
    from motion.capture.pose import LIMB_SWAP_COST_M, left_right_of_views, swap_limb_points

    group, truth, (E, C, K, KC), px, conf = _dance_pair(shared_data, ["cam2", "cam3"])
    # as before: the leg whole at the arm's cost (the whole leg at 2 cm, tried, undoes most of these too)
    before = _whole_leg(group, E, C, K, KC, anatomy_per_sine=None, swap_cost=LIMB_SWAP_COST_M)
    after = left_right_of_views(group, E, C, K, KC, trunk_apart=True, track_max_px=15.0)
    crossed_before = crossed_limbs(group, *swap_limb_points(px, conf, before), truth)[:, 1]
    crossed = crossed_limbs(group, *swap_limb_points(px, conf, after.swapped), truth)[:, 1]
    assert crossed_before[15:40].sum() >= 5, np.where(crossed_before)[0]      # the defect is in this data
    assert not crossed[15:40].any(), np.where(crossed)[0]
    assert crossed.sum() <= crossed_before.sum() - 5, np.where(crossed)[0]


def test_views_facing_each_other_give_the_anatomy_nothing(shared_data):
    """Dance, cam1 + cam3 (180 degrees apart: the nose's depth against the head is along their common
    line, the facing read from it wrong in half the frames): the anatomy weighed per unit sine leaves
    their decision as it was; weighed 0.2 in every frame it crossed the arms in 30-40 frames."""
    from bench.back_views import crossed_limbs
    from motion.capture.multiview import rays_apart_sine
    from motion.capture.pose import left_right_of_views, swap_limb_points

    group, truth, (E, C, K, KC), px, conf = _dance_pair(shared_data, ["cam1", "cam3"])
    head = group.triangulate(E[:, :, :1], C[:, :, :1], max_reprojection_px=20.0).points[:, 0]
    assert np.nanmedian(rays_apart_sine(group, head, E[:, :, 0])) < 0.15
    wrong = {}
    for name, kw in {"before": {"anatomy_per_sine": None}, "now": {},
                     "flat": {"anatomy_per_sine": None, "anatomy_weight": 0.2}}.items():
        lr = left_right_of_views(group, E, C, K, KC, track_max_px=15.0, **kw)
        wrong[name] = crossed_limbs(group, *swap_limb_points(px, conf, lr.swapped), truth).sum(axis=0)
    assert (wrong["now"] <= wrong["before"] + 1).all(), wrong
    assert wrong["flat"][0] >= wrong["before"][0] + 10, wrong          # what the scaling prevents


def test_hips_crossed_against_the_facing_are_rejected(shared_data):
    """Dance, cam2 + cam3, labels fixed with the leg decided whole (its hips with it): in frames 27-31
    cam3's knees and ankles collapse onto one leg while its hips are crossed, and the leg decided
    whole keeps them crossed (28-29 on the graph's run). motion.body.lengths.widths_against_facing
    (the nose against the ears' midpoint, triangulated) rejects the crossed hips (8 of the dance
    pair's 9 rejections, 19 the other), and on the walk's pairs at most two right pairs of hips each
    (left_right_of_views, the hips decided apart: none of the dance's crossed)."""
    from bench.back_views import render_views
    from motion.body.lengths import widths_against_facing
    from motion.capture.multiview import load_camera_group
    from motion.capture.pose import KEYPOINT_NAMES, left_right_of_views, limb_points, swap_limb_points

    k = {n: i for i, n in enumerate(KEYPOINT_NAMES)}
    names = ["LeftHip", "RightHip", "Nose", "LeftEar", "RightEar"]
    for clip, pairs in (("dance", [["cam2", "cam3"]]), ("walk", [["cam1", "cam2"], ["cam1", "cam4"],
                                                                  ["cam2", "cam3"], ["cam3", "cam4"]])):
        render = shared_data / "render"
        if not (render / clip / "truth.csv").exists():
            pytest.skip(f"the rendered {clip} is not at {render / clip}")
        truth = T.load_truth(render / clip)
        for pair in pairs:
            group = load_camera_group(render / clip / "calib.yaml", pair)
            E, C, K, KC = render_views(clip, pair, render)
            lr = left_right_of_views(group, E, C, K, KC, trunk_apart=True, track_max_px=15.0)
            px, conf = swap_limb_points(*limb_points(E, C, K, KC), lr.swapped if clip == "walk" else
                                        _whole_leg(group, E, C, K, KC))
            head_px = K[:, :, [k["nose"], k["left_ear"], k["right_ear"]]]
            X = np.concatenate([group.triangulate(px[:, :, 9:11], conf[:, :, 9:11]).points,
                                group.triangulate(head_px, KC[:, :, [k["nose"], k["left_ear"], k["right_ear"]]]).points], axis=1)
            ok = np.isfinite(X).all(-1)
            rejected = widths_against_facing(X, ok, names).any(axis=1)
            L, R = T.POINTS.index("LeftHip"), T.POINTS.index("RightHip")
            own = np.linalg.norm(X[:, 0] - truth[:, L], axis=-1) + np.linalg.norm(X[:, 1] - truth[:, R], axis=-1)
            other = np.linalg.norm(X[:, 0] - truth[:, R], axis=-1) + np.linalg.norm(X[:, 1] - truth[:, L], axis=-1)
            crossed = other < own
            # the facing is an estimate: at most two right pairs of hips rejected per pair of cameras
            # (walk cam3 + cam4's 96 and 100, right since the hips are decided apart, were crossed before)
            assert (rejected & ~crossed).sum() <= 2, (clip, pair, np.where(rejected & ~crossed)[0])
            if clip == "dance":     # 26-31 and 43-44 crossed, as the truth says
                assert (rejected & crossed).sum() >= 6, (np.where(rejected)[0], np.where(crossed)[0])


def _hips_crossed(group, px, conf, truth) -> np.ndarray:
    """(T,) the hips triangulated from limb_points px, conf lie nearer the truth's other hip than their own."""
    X = group.triangulate(px[:, :, 9:11], conf[:, :, 9:11], max_reprojection_px=np.inf).points
    own = np.linalg.norm(X[:, 0] - truth[:, 9], axis=-1) + np.linalg.norm(X[:, 1] - truth[:, 10], axis=-1)
    other = np.linalg.norm(X[:, 0] - truth[:, 10], axis=-1) + np.linalg.norm(X[:, 1] - truth[:, 9], axis=-1)
    return other < own


@pytest.mark.parametrize("clip,pair", [("walk", ["cam2", "cam3"]), ("walk", ["cam3", "cam4"]),
                                       ("dance", ["cam1", "cam2"]), ("dance", ["cam2", "cam3"])])
def test_the_hips_keep_their_labels_where_a_view_crosses_the_legs_below_them(shared_data, clip, pair):
    """In a side view MediaPipe crosses the knees and ankles where the legs pass each other while its
    hips stay right (walk cam2 + cam3 and cam3 + cam4, frames 96-113; dance cam1 + cam2, 101-109):
    the leg's swap, applied to the hips too, crossed them in 4-8 frames where the plain DLT's were
    right. Decided apart (LIMB_SWAP_GROUPS_APART, trunk_apart), the hips are crossed in no more frames than
    the DLT's, the dance's back view cam2 + cam3 (cam3 crosses its hips with the legs) in fewer, and
    the legs below them as before."""
    from bench.back_views import crossed_limbs, render_views
    from motion.capture.multiview import load_camera_group
    from motion.capture.pose import left_right_of_views, limb_points, swap_limb_points

    render = shared_data / "render"
    if not (render / clip / "truth.csv").exists():
        pytest.skip(f"the rendered {clip} is not at {render / clip}")
    group, truth = load_camera_group(render / clip / "calib.yaml", pair), T.load_truth(render / clip)[:, :13]
    E, C, K, KC = render_views(clip, pair, render)
    px, conf = limb_points(E, C, K, KC)
    lr = left_right_of_views(group, E, C, K, KC, trunk_apart=True, track_max_px=15.0)
    assert lr.swapped.shape == (2, len(truth), 4)
    # each limb whole, the hips with the leg, as before the option
    whole = left_right_of_views(group, E, C, K, KC, track_max_px=15.0, knee_swap_cost=None).swapped
    np.testing.assert_array_equal(whole, _whole_leg(group, E, C, K, KC))
    # the default: the knees and ankles on their own where every view sees the legs apart, the arms and
    # hips as decided whole
    knees_apart = left_right_of_views(group, E, C, K, KC, track_max_px=15.0).swapped
    np.testing.assert_array_equal(knees_apart[..., [0, 3]], whole)
    dlt = _hips_crossed(group, px, conf, truth)
    apart = _hips_crossed(group, *swap_limb_points(px, conf, lr.swapped), truth)
    with_leg = _hips_crossed(group, *swap_limb_points(px, conf, lr.swapped[..., :2]), truth)   # each limb whole
    assert apart.sum() <= dlt.sum(), (np.where(apart)[0], np.where(dlt)[0])
    if clip == "dance" and pair == ["cam2", "cam3"]:
        assert apart.sum() <= dlt.sum() - 10, (np.where(apart)[0], np.where(dlt)[0])
    else:
        assert (with_leg & ~dlt).sum() >= 3, np.where(with_leg)[0]          # the defect is in this data
    legs = crossed_limbs(group, *swap_limb_points(px, conf, lr.swapped), truth)[:, 1]
    assert legs.sum() <= 1, np.where(legs)[0]
