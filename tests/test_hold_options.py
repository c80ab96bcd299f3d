"""The bone hold's options tried against the plain DLT (issue #25; both off by default, bench/RESULTS.md
"The points the stages make worse than a plain DLT"): each bone's own length_sigma
(motion.capture.multiview.refine_with_bone_lengths), the head's two bones held loosely
(`head_bone_sigma`) and the chain's views weighed by geometry (`hold_score_floor`), through
motion.capture.take.triangulate_take on the renders' precomputed MediaPipe landmarks."""
import numpy as np

from motion.capture import pose
from motion.capture.multiview import load_camera_group, refine_with_bone_lengths
from motion.capture.take import triangulate_take
from tests.test_cameras import _render_take
from tests.test_multiview import _deep_wrist


def test_each_bone_its_own_sigma_a_loose_one_holds_nothing():
    g, X, px, tri = _deep_wrist(seed=3)
    bones, lengths = ((1, 2), (2, 3)), np.array([0.28, 0.25])
    one = refine_with_bone_lengths(g, px, None, tri.points, bones, lengths, used=tri.used, length_sigma=0.03)
    each = refine_with_bone_lengths(g, px, None, tri.points, bones, lengths, used=tri.used,
                                    length_sigma=np.array([0.03, 0.03]))
    np.testing.assert_allclose(each, one, atol=1e-9)
    # The forearm held 100 times more loosely: the wrist goes where the views alone put it (its length unused).
    loose = refine_with_bone_lengths(g, px, None, tri.points, bones, lengths, used=tri.used,
                                     length_sigma=np.array([0.03, 3.0]))
    unused = refine_with_bone_lengths(g, px, None, tri.points, bones, np.array([0.28, np.nan]), used=tri.used)

    def median_mm(pts, j):
        return 1000 * np.median(np.linalg.norm(pts[:, j] - X[:, j], axis=-1))

    assert median_mm(one, 3) < 0.7 * median_mm(tri.points, 3)
    assert 1000 * np.max(np.linalg.norm(loose[:, 3] - unused[:, 3], axis=-1)) < 2.0
    assert median_mm(loose, 3) > 1.3 * median_mm(one, 3), (median_mm(loose, 3), median_mm(one, 3))


def _take(shared_data, clip, cameras, **kw):
    """(each point's error mm (T, 13) after its constant offset, the TakeTriangulation) of the graph's take."""
    from bench.cameras import truth

    render = shared_data / "render" / clip
    group = load_camera_group(render / "calib.yaml").subset(cameras)
    t = triangulate_take(group, _render_take(render, cameras), cameras, 15.0, 30.0, True, True, **kw)
    est = np.array([np.vstack([r.positions, b[0][:8]]) for r, b in zip(t.results, t.body)])
    valid = np.array([np.concatenate([r.valid, b[1][:8]]) for r, b in zip(t.results, t.body)])
    d = np.where(valid[..., None], est, np.nan) - truth(render)[:len(est), :13]
    return 1000 * np.linalg.norm(d - np.nanmedian(d, axis=0), axis=-1), t


def test_the_head_held_loosely_comes_nearer_a_head_two_views_see_well(shared_data):
    # The dance's cam1 + cam4 (90 degrees apart): its head-to-shoulder "bones" are no bones (the neck
    # bends), and held at the limbs' 3 cm they move a head both views agree on (25.8 -> 23.5 mm at 6 cm).
    e0, t0 = _take(shared_data, "dance", ("cam1", "cam4"))
    e_same, _ = _take(shared_data, "dance", ("cam1", "cam4"), head_bone_sigma=pose.BONE_LENGTH_SIGMA)
    np.testing.assert_allclose(e_same, e0, atol=1e-6, equal_nan=True)     # the limbs' sigma: the default
    e1, t1 = _take(shared_data, "dance", ("cam1", "cam4"), head_bone_sigma=0.06)
    assert np.nanmedian(e1[:, 0]) < np.nanmedian(e0[:, 0]) - 1.0, (np.nanmedian(e0[:, 0]), np.nanmedian(e1[:, 0]))
    np.testing.assert_array_equal(np.isfinite(e1), np.isfinite(e0))        # nothing gained or lost
    np.testing.assert_allclose(t1.lengths, t0.lengths)                     # the lengths measured as before


def test_the_score_floor_weighs_a_low_scored_view_as_much_as_the_other(shared_data):
    # A view scoring a chain keypoint low (below 0.7 here, the landmarks below 0.5 missing; the logged detections' hidden elbows 0.03-0.1)
    # counts less in the hold by its score: floored at 1 it counts like the other, so the held point
    # reprojects nearer it there.
    from bench.cameras import truth  # noqa: F401  (the render's data present: skipped otherwise)

    render = shared_data / "render" / "walk"
    cams = ("cam1", "cam2")
    group = load_camera_group(render / "calib.yaml").subset(cams)
    take = _render_take(render, cams)
    runs = [triangulate_take(group, take, cams, 15.0, 30.0, True, False, hold_score_floor=f) for f in (0.0, 1.0)]
    limb_px, limb_conf = pose._limb_points_of([r for r in runs[0].results])
    chain = [pose.HELD_LIMB_POINTS.index(p) for p in (7, 8)]                # the elbows
    low = (limb_conf[:, :, [7, 8]] < 0.7) & (limb_conf[:, :, [7, 8]] > 0)   # (V, T, 2)
    assert low.sum() >= 10
    errs = []
    for t in runs:
        held = np.array([b[0][chain] for b in t.body])                      # (T, 2, 3)
        errs.append(np.linalg.norm(group.project(held) - limb_px[:, :, [7, 8]], axis=-1)[low])
    assert np.nanmedian(errs[1]) < np.nanmedian(errs[0]), (np.nanmedian(errs[0]), np.nanmedian(errs[1]))


def test_the_score_floor_judged_by_the_bones_only_where_the_plain_dlt_keeps_them(shared_data):
    # hold_floor_bone_tolerance: the floor where the keypoint's plain DLT keeps its bones within that
    # share of the take's lengths. No bone is kept within a millionth: the score's weights (the default);
    # every bone within 10 times its length: the floor everywhere; 5 % between the two.
    render = shared_data / "render" / "walk"
    cams = ("cam1", "cam2")
    group = load_camera_group(render / "calib.yaml").subset(cams)
    take = _render_take(render, cams)

    def elbows(**kw):
        t = triangulate_take(group, take, cams, 15.0, 30.0, True, False, **kw)
        return np.array([b[0][[2, 3]] for b in t.body])

    score, floor = elbows(), elbows(hold_score_floor=1.0)
    np.testing.assert_allclose(elbows(hold_score_floor=1.0, hold_floor_bone_tolerance=1e-6), score, atol=1e-9)
    np.testing.assert_allclose(elbows(hold_score_floor=1.0, hold_floor_bone_tolerance=10.0), floor, atol=1e-9)
    judged = elbows(hold_score_floor=1.0, hold_floor_bone_tolerance=0.05)
    moved = lambda a, b: np.nanmax(np.linalg.norm(a - b, axis=-1), axis=-1) > 1e-6     # noqa: E731
    assert moved(floor, score).sum() > moved(judged, score).sum() > 0
