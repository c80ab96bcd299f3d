"""motion.capture.pose: MediaPipe Pose -> the conventions' five end-effectors (a real demo frame, an empty
image, the keypoint -> effector mapping, the two-people continuity rule)."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from motion.capture import pose
from motion.capture.pose import (KEYPOINT_NAMES, LOW_CONFIDENCE, NO_PERSON, OK, OTHER_PERSON, OUTSIDE_IMAGE,
                         PersonContinuity, PoseDetector, effectors_from_keypoints)

K = {n: i for i, n in enumerate(KEYPOINT_NAMES)}


def demo_frame(shared_data, cam: str = "cam01", index: int = 0) -> np.ndarray:
    path = shared_data / "pose2sim_demo" / "videos" / f"{cam}.mp4"
    if not path.exists():
        pytest.skip(f"{path} not found")
    cap = cv2.VideoCapture(str(path))
    cap.set(cv2.CAP_PROP_POS_FRAMES, index)
    ok, img = cap.read()
    cap.release()
    assert ok, f"{path}: frame {index} unreadable"
    return img


def test_real_demo_frame_five_effectors_on_the_person(shared_data):
    img = demo_frame(shared_data)
    with PoseDetector(video=False) as det:
        r = det.detect(img)
    assert r.person
    assert (r.effectors_reason == OK).all(), r.effectors_reason
    assert np.isfinite(r.effectors_px).all() and (r.effectors_conf >= 0.5).all()
    # The subject stands in the left-middle of cam01's portrait frame (the bystander at the far left
    # is smaller): every effector lies inside the box around him, none at zero.
    x, y = r.effectors_px[:, 0], r.effectors_px[:, 1]
    assert ((x > 150) & (x < 750) & (y > 250) & (y < 1300)).all(), r.effectors_px
    head, lh, rh, lf, rf = r.effectors_px
    # The head above the hands above the feet; he faces the camera, so his own left is image right.
    assert head[1] < min(lh[1], rh[1]) < max(lh[1], rh[1]) < min(lf[1], rf[1])
    assert lh[0] > rh[0]
    # Head = the ears' midpoint; the shoulders and hips are kept for later stages.
    ears = r.keypoints_px[[K["left_ear"], K["right_ear"]]]
    np.testing.assert_allclose(head, ears.mean(axis=0))
    for name in ("left_shoulder", "right_shoulder", "left_hip", "right_hip"):
        assert np.isfinite(r.keypoints_px[K[name]]).all(), name


def test_blank_image_everything_missing_never_zero():
    with PoseDetector() as det:
        for _ in range(3):
            r = det.detect(np.full((480, 640, 3), 90, np.uint8))
            assert not r.person
            assert np.isnan(r.effectors_px).all() and np.isnan(r.keypoints_px).all()
            assert (r.effectors_reason == NO_PERSON).all() and not r.found.any()
            assert (r.effectors_conf == 0).all()


def test_bad_image_is_a_clear_error():
    with PoseDetector() as det:
        with pytest.raises(ValueError, match="BGR uint8"):
            det.detect(np.zeros((10, 10), np.uint8))
    with pytest.raises(ValueError, match="min_visibility"):
        PoseDetector(min_visibility=1.5)


def _keypoints(dx: float = 0.0):
    px = np.full((len(KEYPOINT_NAMES), 2), 100.0)
    px[K["left_ear"]], px[K["right_ear"]] = (110 + dx, 50), (90 + dx, 50)
    px[K["left_wrist"]], px[K["right_wrist"]] = (140 + dx, 150), (60 + dx, 150)
    px[K["left_ankle"]], px[K["right_ankle"]] = (115 + dx, 300), (85 + dx, 300)
    px[K["left_shoulder"]], px[K["right_shoulder"]] = (120 + dx, 80), (80 + dx, 80)
    px[K["left_hip"]], px[K["right_hip"]] = (115 + dx, 180), (85 + dx, 180)
    return px


def test_effector_mapping_threshold_and_bounds():
    px = _keypoints()
    conf = np.full(len(KEYPOINT_NAMES), 0.9, np.float32)
    conf[K["right_ear"]] = 0.3           # one ear hidden: the head is missing, not half an ear off
    px[K["left_ankle"]] = (115, 400)     # below a 320 px high image
    r = effectors_from_keypoints(px, conf, 200, 320, 0.5)
    assert r.effectors_reason.tolist() == [LOW_CONFIDENCE, OK, OK, OUTSIDE_IMAGE, OK]
    assert np.isnan(r.effectors_px[[0, 3]]).all()
    np.testing.assert_allclose(r.effectors_px[1], (140, 150))   # LeftHand = the person's left wrist
    np.testing.assert_allclose(r.effectors_px[4], (85, 300))
    assert r.effectors_conf[0] == pytest.approx(0.3)            # head = min of the ears
    conf[K["right_ear"]] = 0.9
    r = effectors_from_keypoints(px, conf, 200, 320, 0.5)
    np.testing.assert_allclose(r.effectors_px[0], (100, 50))    # the ears' midpoint


def test_continuity_rejects_a_jump_to_another_person_then_reacquires():
    c = PersonContinuity(max_jump=1.5, reacquire_frames=3)
    assert c.check(_keypoints())
    assert c.check(_keypoints(20))          # small motion: same person
    far = _keypoints(600)                   # someone else across the image (torso 100 px long)
    assert not c.check(far) and not c.check(far)
    assert c.check(_keypoints(30))          # back to the subject: the candidate is forgotten
    assert [c.check(far) for _ in range(3)] == [False, False, True]   # stays there: accepted
    assert c.switches == 1


def test_other_person_result_is_all_missing():
    r = pose.empty_result(OTHER_PERSON)
    assert (r.effectors_reason == OTHER_PERSON).all() and np.isnan(r.effectors_px).all()


def test_real_person_jumping_across_the_image_is_taken_for_another_then_reacquired(shared_data):
    # The demo's subject cut out and pasted at two places of a grey image: a detection that
    # suddenly sits 530 px (over two torso lengths) away is another person until it stays there.
    crop = demo_frame(shared_data)[250:1250, 150:700]

    def canvas(*xs):
        c = np.full((1920, 1080, 3), 128, np.uint8)
        for x in xs:
            c[400:1400, x:x + 550] = crop
        return c

    a, b, both = canvas(0), canvas(530), canvas(0, 530)
    with PoseDetector(reacquire_frames=3) as det:
        first = [det.detect(im) for im in (a, a)]
        jumped = [det.detect(b) for _ in range(6)]
        two = [det.detect(both) for _ in range(2)]
    assert all(r.found.all() and np.nanmean(r.keypoints_px[:, 0]) < 540 for r in first)
    seen = [r for r in jumped if r.person]
    assert seen and (seen[0].effectors_reason == OTHER_PERSON).all()        # the first sight of "someone else"
    accepted = [k for k, r in enumerate(jumped) if r.found.all()]
    assert accepted and accepted[0] <= 4                                   # ... who stays: accepted
    assert np.nanmean(jumped[accepted[0]].keypoints_px[:, 0]) > 540
    # Two people in view: MediaPipe keeps tracking the one it has, the continuity agrees.
    for r in two:
        assert r.found.all() and np.nanmean(r.keypoints_px[:, 0]) > 540
    assert det.continuity.switches == 1


def test_draw_keypoints_bones_effectors_and_missing_reasons():
    from viz.video import SIDE_COLOURS, VideoInputError, draw_keypoints

    img = np.full((480, 320, 3), 60, np.uint8)
    kp = _keypoints()
    found = np.array([True, True, True, True, False])
    centres = np.array([kp[K["left_ear"]] * 0.5 + kp[K["right_ear"]] * 0.5, kp[K["left_wrist"]], kp[K["right_wrist"]],
                        kp[K["left_ankle"]], (np.nan, np.nan)])
    out = draw_keypoints(img, kp, KEYPOINT_NAMES, centres, found, ["", "", "", "", "low conf"])
    assert out.shape == img.shape and (img == 60).all()                       # a copy, the input untouched
    # The person's left shin (knee (100, 100) -> ankle (115, 300)) in the left side's colour.
    window = out[198:203, 104:111].reshape(-1, 3).astype(int)
    assert np.abs(window - SIDE_COLOURS["left"]).sum(axis=1).min() < 60, window
    assert (out[440:475, :200] != 60).any()                                   # "not found: RF (low conf)"
    with pytest.raises(VideoInputError, match="keypoints_px must have shape"):
        draw_keypoints(img, kp[:3], KEYPOINT_NAMES, centres, found)


# ---- the left/right decision, each limb whole (motion.capture.pose.left_right_of_views) -----------------

def test_limb_points_append_the_chains_keypoints_missing_as_zero_confidence():
    kpx = np.arange(2 * len(KEYPOINT_NAMES) * 2, dtype=float).reshape(2, len(KEYPOINT_NAMES), 2)
    kpx[1, K["left_knee"]] = np.nan
    kconf = np.full((2, len(KEYPOINT_NAMES)), 0.8)
    px, conf = pose.limb_points(np.zeros((2, 5, 2)), np.ones((2, 5)), kpx, kconf)
    assert px.shape == (2, 13, 2) and conf.shape == (2, 13)
    # Each swap group: the effector pair, then the chain's pairs, left first (the hands: shoulders, elbows).
    (hand, sh, el), (foot, hip, knee) = pose.LIMB_SWAP_GROUPS
    assert hand == (1, 2) and foot == (3, 4)
    np.testing.assert_array_equal(px[0, list(sh)], kpx[0, [K["left_shoulder"], K["right_shoulder"]]])
    np.testing.assert_array_equal(px[0, list(el)], kpx[0, [K["left_elbow"], K["right_elbow"]]])
    np.testing.assert_array_equal(px[0, list(hip)], kpx[0, [K["left_hip"], K["right_hip"]]])
    np.testing.assert_array_equal(px[0, list(knee)], kpx[0, [K["left_knee"], K["right_knee"]]])
    assert conf[1, knee[0]] == 0.0 and conf[0, knee[0]] == pytest.approx(0.8)
    assert (pose.LIMB_LEFT_RIGHT["point_weights"][:5] == 1).all()
    assert (pose.LIMB_LEFT_RIGHT["point_weights"][5:] == pose.LIMB_KEYPOINT_WEIGHT).all()


def test_swap_view_labels_moves_the_hips_with_the_leg_or_on_their_own():
    # Two groups (the live decision): the leg's swap takes its hips, knees, ankles, heels and toes and
    # the foot effectors. Four (left_right_of_views): the arm below the shoulder, the leg below the
    # hip, the shoulders and the hips each on their own.
    k = len(KEYPOINT_NAMES)
    px, conf, reason = np.arange(10.0).reshape(5, 2), np.arange(5.0), np.arange(5)
    kpx, kconf = np.arange(2.0 * k).reshape(k, 2), np.arange(float(k))
    hips, knees = [K["left_hip"], K["right_hip"]], [K["left_knee"], K["right_knee"]]
    shoulders, elbows = [K["left_shoulder"], K["right_shoulder"]], [K["left_elbow"], K["right_elbow"]]
    p2, c2, r2, kp2, kc2 = pose.swap_view_labels([False, True], px, conf, reason, kpx, kconf)
    np.testing.assert_array_equal(p2[[3, 4]], px[[4, 3]])
    np.testing.assert_array_equal(r2, [0, 1, 2, 4, 3])
    np.testing.assert_array_equal(kp2[hips], kpx[hips[::-1]])
    np.testing.assert_array_equal(kc2[knees], kconf[knees[::-1]])
    p4, _, _, kp4, _ = pose.swap_view_labels([False, True, False, False], px, conf, reason, kpx, kconf)
    np.testing.assert_array_equal(p4, p2)
    np.testing.assert_array_equal(kp4[hips], kpx[hips])                    # the hips keep their labels
    np.testing.assert_array_equal(kp4[knees], kpx[knees[::-1]])
    p4, c4, _, kp4, _ = pose.swap_view_labels([True, False, True, False], px, conf, reason, kpx, kconf)
    np.testing.assert_array_equal(p4[[1, 2]], px[[2, 1]])
    np.testing.assert_array_equal(kp4[elbows], kpx[elbows[::-1]])
    np.testing.assert_array_equal(kp4[shoulders], kpx[shoulders[::-1]])    # the shoulders on their own
    p4, c4, _, kp4, _ = pose.swap_view_labels([False, False, False, True], px, conf, reason, kpx, kconf)
    np.testing.assert_array_equal(p4, px)
    np.testing.assert_array_equal(c4, conf)
    np.testing.assert_array_equal(kp4[hips], kpx[hips[::-1]])
    np.testing.assert_array_equal(np.delete(kp4, hips, 0), np.delete(kpx, hips, 0))


def _standing_person(T=30):
    """(T, K, 3) keypoints of a person facing +Z (+X their left), feet 12 cm apart, the left knee bent."""
    body = {"nose": (0, 1.62, 0.1), "left_ear": (0.08, 1.6, 0), "right_ear": (-0.08, 1.6, 0),
            "left_shoulder": (0.18, 1.4, 0), "right_shoulder": (-0.18, 1.4, 0), "left_elbow": (0.22, 1.1, 0),
            "right_elbow": (-0.22, 1.1, 0), "left_wrist": (0.25, 0.85, 0.05), "right_wrist": (-0.25, 0.85, -0.05),
            "left_hip": (0.1, 0.95, 0), "right_hip": (-0.1, 0.95, 0), "left_knee": (0.1, 0.47, 0.22),
            "right_knee": (-0.1, 0.52, -0.03), "left_ankle": (0.06, 0.08, 0.05), "right_ankle": (-0.06, 0.08, 0.0),
            "left_heel": (0.06, 0.03, -0.01), "right_heel": (-0.06, 0.03, -0.06),
            "left_foot_index": (0.07, 0.02, 0.2), "right_foot_index": (-0.07, 0.02, 0.15)}
    sway = 0.01 * np.sin(np.arange(T) / 5.0)
    return np.array([body[n] for n in KEYPOINT_NAMES])[None] + np.c_[sway, 0 * sway, 0 * sway][:, None]


def test_crossed_ankles_that_fit_two_views_are_not_taken_when_knees_and_hips_disagree():
    # The demo's cam02 + cam03 (frames 71-99): both feet near each other and each ankle detected
    # 15-25 px off, so that the crossed pairing fits the two views' epipolar geometry better than the
    # right one. Built here exactly: view 2's ankles moved (19 px) onto the crossed epipolar lines,
    # nothing swapped by the detector. The ankles alone take the crossing; with the knees and hips
    # (the same limb, detected right) the labels stay as detected.
    from motion.capture.multiview import resolve_left_right_offline
    from tests.test_multiview import ring

    g = ring().subset(["c1", "c2"])
    X = _standing_person()
    T, k = X.shape[:2]
    kpx = g.project(X.reshape(-1, 3)).reshape(2, T, k, 2)
    cam = g.cameras[0]
    la, ra = K["left_ankle"], K["right_ankle"]

    def on_ray_nearest(px0, target):        # view 1's ray through px0, the point of it nearest `target` in view 2
        d = cam.R.T @ np.r_[cam.normalise(px0[None])[0], 1.0]
        ray = cam.centre() + np.linspace(2.0, 7.0, 5001)[:, None] * d / np.linalg.norm(d)
        proj = g.project(ray)[1]
        return proj[np.argmin(np.linalg.norm(proj - target, axis=1))]

    moved = []
    for t in range(T):
        left, right = on_ray_nearest(kpx[0, t, ra], kpx[1, t, la]), on_ray_nearest(kpx[0, t, la], kpx[1, t, ra])
        moved += [np.linalg.norm(left - kpx[1, t, la]), np.linalg.norm(right - kpx[1, t, ra])]
        kpx[1, t, la], kpx[1, t, ra] = left, right
    assert 10 < min(moved) and max(moved) < 25              # a detector's error, not a mislabel
    kconf = np.full((2, T, k), 0.9)
    heads = (kpx[:, :, K["left_ear"]] + kpx[:, :, K["right_ear"]]) / 2
    px = np.stack([heads] + [kpx[:, :, K[n]] for n in ("left_wrist", "right_wrist", "left_ankle", "right_ankle")], axis=2)
    conf = np.full((2, T, 5), 0.9)
    ankles_alone = resolve_left_right_offline(g, px, conf, kpx[:, :, K["nose"]], kconf[:, :, K["nose"]])
    assert ankles_alone.swapped[:, :, 1].any(axis=0).all()   # the crossing, every frame
    whole = pose.left_right_of_views(g, px, conf, kpx, kconf)
    assert not whole.swapped.any()
    assert whole.points_px.shape == (2, T, 5, 2) and whole.points.shape == (T, 5, 3)
    np.testing.assert_allclose(whole.points[:, 1:3], X[:, [K["left_wrist"], K["right_wrist"]]], atol=1e-6)
    # The feet, triangulated from the detected (19 px off) ankles, stay on their own side.
    assert (whole.points[:, 3, 0] > whole.points[:, 4, 0]).all()


def test_demo_every_pair_labels_as_the_four_cameras_do(shared_data):
    # Each pair's left/right decision against the four cameras' (which geometry alone settles):
    # with the ankles alone cam02 + cam03 mislabelled 40 of its 400 view-frame-limb decisions
    # (cam02's feet crossed from frame 71 to the end); each limb whole, 5 (bench/RESULTS.md).
    from itertools import combinations

    from tests.demo_data import DEMO_CAMERAS, demo_left_right, demo_points

    group, _, ref = demo_left_right(shared_data)
    px, conf, kpx, kconf = demo_points(shared_data)
    wrong = {}
    for a, b in combinations(range(len(DEMO_CAMERAS)), 2):
        sub = group.subset([DEMO_CAMERAS[a], DEMO_CAMERAS[b]])
        lr = pose.left_right_of_views(sub, px[[a, b]], conf[[a, b]], kpx[[a, b]], kconf[[a, b]])
        wrong[DEMO_CAMERAS[a] + "+" + DEMO_CAMERAS[b]] = int((lr.swapped != ref.swapped[[a, b]]).sum())
    print("left/right decisions differing from the four cameras':", wrong)
    assert max(wrong.values()) <= 10, wrong
    assert sum(wrong.values()) <= 20, wrong


def _demo_pair_limbs(shared_data, names, max_reprojection_px):
    """A demo pair with left and right fixed: (its cameras, its effectors' triangulation, its
    `limb_points` with the swaps applied)."""
    from tests.demo_data import DEMO_CAMERAS, demo_cameras, demo_points

    idx = [DEMO_CAMERAS.index(n) for n in names]
    sub = demo_cameras(shared_data).subset(names)
    px, conf, kpx, kconf = (a[idx] for a in demo_points(shared_data))
    lr = pose.left_right_of_views(sub, px, conf, kpx, kconf)
    tri = sub.triangulate(lr.points_px, lr.confidence, max_reprojection_px=max_reprojection_px)
    return sub, tri, pose.swap_limb_points(*pose.limb_points(px, conf, kpx, kconf), lr.swapped)


def test_demo_head_and_hands_holding_bone_lengths_where_two_cameras_face_each_other(shared_data):
    # cam02 + cam04 and cam01 + cam03 face each other (157 and 161 degrees at the person): depth along
    # their common line is poorly seen, and the take's head-to-shoulder and arm lengths hold it
    # (measured, median / p95 mm from the four cameras: cam02 + cam04's right hand 53 / 154 -> 34 / 84,
    # its head 22 / 77 -> 20 / 55; cam01 + cam03's head 38 / 136 -> 26 / 113); on the tuning pairs,
    # which see depth well, the head and hands move a few mm either way.
    from tests.demo_data import demo_left_right

    group, _, ref_lr = demo_left_right(shared_data)
    ref = group.triangulate(ref_lr.points_px, ref_lr.confidence, max_reprojection_px=20.0).points

    def upper_body_mm(names):
        """(median, p95) (3,) mm of the head and hands, plain and holding the bones."""
        sub, tri, limbs = _demo_pair_limbs(shared_data, names, 20.0)
        held, lengths = pose.effectors_holding_bone_lengths(sub, *limbs, tri.points, tri.valid, max_reprojection_px=20.0)
        upper, legs = lengths[:len(pose.UPPER_BODY_BONES)], lengths[len(pose.UPPER_BODY_BONES):]
        assert ((upper > 0.15) & (upper < 0.35)).all() and ((legs > 0.3) & (legs < 0.5)).all(), lengths  # a person's, in metres
        np.testing.assert_array_equal(np.isfinite(held).all(-1), tri.valid)     # nothing gained or lost
        np.testing.assert_array_equal(held[:, 3:], tri.points[:, 3:])           # the feet as triangulated
        out = []
        for pts in (tri.points, held):
            d = 1000 * np.linalg.norm(pts[:, :3] - ref[:, :3], axis=-1)
            out.append((np.nanmedian(d, axis=0), np.nanpercentile(d, 95, axis=0)))
        return out

    (med0, p950), (med1, p951) = upper_body_mm(["cam02", "cam04"])
    print("cam02 + cam04 head and hands, plain -> holding the bones (median, p95 mm):", med0, p950, med1, p951)
    assert med1[2] < 0.8 * med0[2] and p951[2] < 0.8 * p950[2] and p951[0] < 0.85 * p950[0]
    (med0, p950), (med1, p951) = upper_body_mm(["cam01", "cam03"])
    assert med1[0] < 0.8 * med0[0] and p951[0] < 0.9 * p950[0], (med0, p950, med1, p951)
    for names in (["cam01", "cam02"], ["cam03", "cam04"]):
        (m0, q0), (m1, q1) = upper_body_mm(names)
        assert (m1 < m0 + 5).all() and (q1 < q0 + 10).all(), (names, m0, q0, m1, q1)


def _demo_arms_reference(shared_data):
    """(all four demo cameras, their shoulders and elbows (T, 4, 3) triangulated with the left/right fix, NaN where not)."""
    from tests.demo_data import demo_left_right, demo_points

    group, _, ref_lr = demo_left_right(shared_data)
    ref_px, ref_conf = pose.swap_limb_points(*pose.limb_points(*demo_points(shared_data)), ref_lr.swapped)
    ref = group.triangulate(ref_px[:, :, 5:9], ref_conf[:, :, 5:9], max_reprojection_px=20.0)
    return group, np.where(ref.valid[..., None], ref.points, np.nan)


def _median_p95_mm(points, reference):
    """(median, p95) per point (mm) of the distances of points (T, P, 3) from reference, NaN ignored."""
    d = 1000 * np.linalg.norm(points - reference, axis=-1)
    return np.nanmedian(d, axis=0), np.nanpercentile(d, 95, axis=0)


def test_demo_shoulders_and_elbows_holding_bone_lengths_where_two_cameras_face_each_other(shared_data):
    # The bone hold moves the shoulders and elbows with the head and hands (limbs_holding_bone_lengths);
    # body_points_of publishes them. Where cam02 and cam04 face each other the elbows' and the right
    # shoulder's depth is held as the hands' is (measured, p95 mm from the four cameras: right shoulder
    # 122 -> 83, elbows 144 / 166 -> 107 / 154); on the tuning pairs they move a few mm either way.
    group, ref = _demo_arms_reference(shared_data)

    def arms_mm(names):
        """(median, p95) (4,) mm of the shoulders and elbows, plain and holding the bones."""
        sub, tri, (limb_px, limb_conf) = _demo_pair_limbs(shared_data, names, 15.0)
        moved, lengths = pose.limbs_holding_bone_lengths(sub, limb_px, limb_conf, tri.points, tri.valid)
        r = sub.triangulate(limb_px[:, :, 5:], limb_conf[:, :, 5:], max_reprojection_px=15.0)
        plain = np.where(r.valid[..., None], r.points, np.nan)                  # shoulders, elbows, hips, knees
        assert np.isfinite(moved[:, 5:]).all(-1)[r.valid].all()               # nothing lost (the hold may recover)
        return [_median_p95_mm(pts, ref) for pts in (plain[:, :4], np.where(r.valid[:, :4, None], moved[:, 5:9], np.nan))]

    (m0, q0), (m1, q1) = arms_mm(["cam02", "cam04"])
    print("cam02 + cam04 shoulders and elbows, plain -> holding the bones (median, p95 mm):", m0, q0, m1, q1)
    assert q1[1] < 0.8 * q0[1] and q1[2] < 0.85 * q0[2] and q1[3] < 0.95 * q0[3], (q0, q1)
    for names in (["cam01", "cam02"], ["cam03", "cam04"]):
        (m0, q0), (m1, q1) = arms_mm(names)
        assert (m1 < m0 + 5).all() and (q1 < q0 + 10).all(), (names, m0, q0, m1, q1)


def test_demo_live_shoulders_and_elbows_holding_bone_lengths_once_measured(shared_data):
    # Live (graphs/live_pose.yaml's triangulate, frame by frame): once each bone's length is measured
    # over its first frames, the shoulders and elbows are held with the head and hands, as over a take.
    # Where cam02 and cam04 face each other (measured, frames after the warm-up, p95 mm from the four
    # cameras: right shoulder 124 -> 85, elbows 169 / 202 -> 120 / 154); on the tuning pairs they move
    # a few mm either way (the most: cam01 + cam02's right elbow 19 / 35 -> 25 / 46, where the whole
    # take's lengths give 21 / 44; bench/live_body.py); before the warm-up they are as triangulated.
    from motion.capture.pose import LOW_CONFIDENCE, OK, LivePoseTriangulation
    from tests.demo_data import DEMO_CAMERAS, demo_points

    group, ref = _demo_arms_reference(shared_data)
    warmup = 30

    def arms_mm(names):
        """(median, p95) (4,) mm of the shoulders and elbows after the warm-up, plain and held live."""
        idx = [DEMO_CAMERAS.index(n) for n in names]
        sub = group.subset(names)
        px, conf, kpx, kconf = (a[idx] for a in demo_points(shared_data))
        reason = np.where(np.isfinite(px).all(-1), OK, LOW_CONFIDENCE).astype(np.uint8)
        live = LivePoseTriangulation(sub, bone_warmup=warmup)
        plain, held = [], []
        for t in range(px.shape[1]):
            r = live.push(px[:, t], conf[:, t], reason[:, t], kpx[:, t], kconf[:, t])
            tri, _, _ = pose.body_points_of(sub, [r])
            moved, _, _ = pose.body_points_of(sub, [r], held=live.held_limbs[None])
            plain.append(tri[0, :4])
            held.append(moved[0, :4])
            if not np.isfinite(live.bones.lengths).any():
                np.testing.assert_array_equal(moved, tri)
        plain, held = np.array(plain), np.array(held)
        assert not np.isnan(held)[~np.isnan(plain)].any()                     # nothing lost (the hold may recover)
        held = np.where(np.isnan(plain), np.nan, held)                         # scored where both are
        late = np.arange(len(plain)) >= warmup + 5
        return [_median_p95_mm(pts[late], ref[late]) for pts in (plain, held)]

    (m0, q0), (m1, q1) = arms_mm(["cam02", "cam04"])
    print("live cam02 + cam04 shoulders and elbows, plain -> holding the bones (median, p95 mm):", m0, q0, m1, q1)
    assert q1[1] < 0.8 * q0[1] and q1[2] < 0.85 * q0[2] and q1[3] < 0.9 * q0[3], (q0, q1)
    for names in (["cam01", "cam02"], ["cam03", "cam04"]):
        (m0, q0), (m1, q1) = arms_mm(names)
        print("live", " + ".join(names), "(median, p95 mm):", m0, q0, m1, q1)
        assert (m1 < m0 + 8).all() and (q1 < q0 + 15).all(), (names, m0, q0, m1, q1)


def test_demo_bone_lengths_solved_in_blocks_as_at_once(shared_data):
    # Frames are independent: a long take is solved a block at a time (one solve per frame would
    # cost minutes), and the blocks give what one solve over the clip gives — but for a rare frame:
    # the problem is not convex (a wrist may settle on either side of its elbow), and the solver's
    # steps, taken over a block, can settle it in the other basin (4 of 1500 coordinates here).
    sub, tri, limbs = _demo_pair_limbs(shared_data, ["cam02", "cam04"], 15.0)
    whole, lengths = pose.effectors_holding_bone_lengths(sub, *limbs, tri.points, tri.valid)
    blocks, same = pose.effectors_holding_bone_lengths(sub, *limbs, tri.points, tri.valid, block=7)
    np.testing.assert_array_equal(lengths, same)
    np.testing.assert_array_equal(np.isnan(blocks), np.isnan(whole))
    close = np.abs(blocks - whole)[np.isfinite(whole)] < 1e-3
    assert close.mean() > 0.99, close.mean()
    assert pose.take_holding_bone_lengths(sub, [])[0].shape == (0, 5, 3)
    assert pose.take_holding_bone_lengths(sub, [])[2].shape == (0, 8, 3)


def facing_cameras_take(T=60):
    """Two cameras facing each other across a standing person (the demo's cam02 + cam04), the right
    forearm held out sideways along their common line (where depth is poorly seen and a length sees
    it), swinging up and down; on every third frame view 2 detects the right wrist 20 px off, which
    both views still fit within a few px but which lands centimetres deep. Returns (the pair,
    truth (T, K, 3), keypoints px (2, T, K, 2) and conf, effectors px (2, T, 5, 2), conf and
    reason, the frames off (T,))."""
    from tests.test_multiview import ring

    group = ring(n=2).stereo("c1", "c2")
    X = _standing_person(T)
    a = 0.5 + 0.3 * np.sin(2 * np.pi * 0.8 * np.arange(T) / 30.0)
    X[:, K["right_elbow"]] = (-0.35, 1.25, 0.0)
    X[:, K["right_wrist"]] = X[:, K["right_elbow"]] + 0.25 * np.c_[-np.cos(a), -np.sin(a), 0 * a]
    k = X.shape[1]
    kpx = group.project(X.reshape(-1, 3)).reshape(2, T, k, 2) + np.random.default_rng(5).normal(0, 0.7, (2, T, k, 2))
    off = np.arange(T) % 3 == 1
    kpx[1, off, K["right_wrist"], 0] += 20.0
    kpx[:, 40 % T, K["left_wrist"]] = np.nan                                # a hand neither view sees
    kconf = np.where(np.isfinite(kpx).all(-1), 0.9, 0.0)
    heads = (kpx[:, :, K["left_ear"]] + kpx[:, :, K["right_ear"]]) / 2
    px = np.stack([heads] + [kpx[:, :, K[n]] for n in ("left_wrist", "right_wrist", "left_ankle", "right_ankle")], axis=2)
    conf = np.where(np.isfinite(px).all(-1), 0.9, 0.0)
    reason = np.where(conf > 0, OK, LOW_CONFIDENCE).astype(np.uint8)
    return group, X, kpx, kconf, px, conf, reason, off


def test_live_bone_hold_measures_each_bone_over_its_first_frames_then_pulls_back_a_deep_wrist():
    # Live (graphs/live_pose.yaml): no take to measure the bones over. Each bone's median over its
    # first frames is the person's; from then on it pulls the deep wrist back (47 -> 32 mm median
    # on the frames off).
    T, warmup = 60, 20
    group, X, kpx, kconf, px, conf, reason, off = facing_cameras_take(T)
    hold = pose.BoneLengthHold(group, warmup, max_reprojection_px=15.0)
    plain, held, limbs = [], [], []
    for f in range(T):
        r = pose.triangulate_pose_views(group, px[:, f], conf[:, f], reason[:, f], kpx[:, f], kconf[:, f],
                                        None, 15.0, 30.0, False)
        plain.append(r.positions)
        positions, arms = hold.hold(r)
        held.append(positions)
        limbs.append(arms)
        if f < warmup - 1:
            assert np.isnan(hold.lengths).all()
    plain, held, limbs = np.array(plain), np.array(held), np.array(limbs)
    # The shoulders and elbows: none before the bones are known (the triangulated ones are kept), then
    # moved by the same solve, close to the person's.
    assert np.isnan(limbs[:warmup - 1]).all() and np.isfinite(limbs[warmup:]).all()
    names = ("left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_hip", "right_hip", "left_knee",
             "right_knee")                                                   # HELD_LIMB_POINTS
    arm_truth = X[warmup:, [K[n] for n in names]]
    assert np.median(np.linalg.norm(limbs[warmup:] - arm_truth, axis=-1)) < 0.02
    assert abs(hold.lengths[5] - 0.25) < 0.01, hold.lengths                    # the person's forearm
    assert ((hold.lengths > 0.15) & (hold.lengths < 0.55)).all(), hold.lengths
    # Before a bone is known, the frame is as triangulated; the feet always are.
    np.testing.assert_array_equal(held[:warmup - 1], plain[:warmup - 1])
    np.testing.assert_array_equal(held[:, 3:], plain[:, 3:])
    np.testing.assert_array_equal(np.isnan(held), np.isnan(plain))          # nothing gained or lost
    assert np.isnan(held[40, 1]).all()

    def wrist_mm(pts, frames):
        return 1000 * np.median(np.linalg.norm(pts[frames, 2] - X[frames, K["right_wrist"]], axis=-1))

    late_off = off & (np.arange(T) >= warmup)
    print("right wrist 20 px off, plain -> held (median mm):", wrist_mm(plain, late_off), wrist_mm(held, late_off))
    assert wrist_mm(plain, late_off) > 40 and wrist_mm(held, late_off) < 0.75 * wrist_mm(plain, late_off), \
        (wrist_mm(plain, late_off), wrist_mm(held, late_off))
    late_on = ~off & (np.arange(T) >= warmup)
    assert wrist_mm(held, late_on) < wrist_mm(plain, late_on) + 5
    with pytest.raises(ValueError, match="warmup must be >= 1"):
        pose.BoneLengthHold(group, 0)


def test_body_points_of_triangulates_the_whole_body_exactly_and_never_zero():
    """Projections of known body points into the synthetic rig's two views come back exactly
    (motion.capture.pose.body_points_of, in the conventions' order); a point one view does not see
    is missing (NaN, invalid, confidence 0), never zero."""
    from motion.capture.pose import BODY_POINT_KEYPOINTS, body_points_of, triangulate_pose_views
    from motion.capture.synthetic import default_rig, generated_walk
    from motion.formats.keypoints import WHOLE_BODY_POINTS

    assert tuple(BODY_POINT_KEYPOINTS) == WHOLE_BODY_POINTS
    rig = default_rig()
    group = rig.calibration
    _, _, truth = generated_walk(5 / 30, 30.0, 1)
    rng = np.random.default_rng(7)
    n, k = len(truth), len(KEYPOINT_NAMES)
    body = truth[:, :1] + rng.uniform(-0.3, 0.3, (n, 15, 3)) - [0, 0.6, 0]        # below and around the head
    results = []
    for t in range(n):
        kp3 = np.zeros((k, 3))
        for i, name in enumerate(BODY_POINT_KEYPOINTS.values()):
            kp3[KEYPOINT_NAMES.index(name)] = body[t, i]
        pl, pr = group.project(np.vstack([truth[t], kp3]))
        kpx = np.stack([pl[5:], pr[5:]])
        kconf = np.full((2, k), 0.9, np.float32)
        if t == 2:                                   # the right view lost the left elbow
            kpx[1, KEYPOINT_NAMES.index("left_elbow")] = np.nan
            kconf[1, KEYPOINT_NAMES.index("left_elbow")] = 0.0
        results.append(triangulate_pose_views(group, np.stack([pl[:5], pr[:5]]), np.full((2, 5), 0.9),
                                              np.zeros((2, 5), np.uint8), kpx, kconf,
                                              fix_left_right=False))   # random points: no anatomy to decide by
    pts, valid, conf = body_points_of(group, results, 3.0)
    e = list(BODY_POINT_KEYPOINTS).index("LeftElbow")
    expect = np.ones((n, 15), bool)
    expect[2, e] = False
    np.testing.assert_array_equal(valid, expect)
    np.testing.assert_allclose(pts[valid], body[valid], atol=1e-6)
    assert np.isnan(pts[2, e]).all() and conf[2, e] == 0 and (conf[valid] > 0).all()
    # The bone hold's shoulders, elbows, hips and knees (take_holding_bone_lengths) replace the
    # triangulated ones; where the hold has none (NaN) the triangulated point stays, and a point the
    # hold recovered where the gate gave none is taken, valid, with its views' confidence.
    held = body[:, :8] + 0.01
    held[3, 0] = np.nan
    held[2, e] = np.nan
    moved, moved_valid, moved_conf = body_points_of(group, results, 3.0, held=held)
    np.testing.assert_array_equal(moved_valid, valid)
    np.testing.assert_array_equal(moved_conf, conf)
    np.testing.assert_allclose(moved[:, 8:], pts[:, 8:])
    use = valid[:, :8] & np.isfinite(held).all(-1)
    np.testing.assert_allclose(moved[:, :8][use], held[use])
    np.testing.assert_allclose(moved[3, 0], pts[3, 0])
    assert np.isnan(moved[2, e]).all()
    held[2, e] = body[2, e]
    moved, moved_valid, moved_conf = body_points_of(group, results, 3.0, held=held)
    assert moved_valid[2, e] and np.allclose(moved[2, e], body[2, e]) and 0 < moved_conf[2, e] <= 1
    with pytest.raises(ValueError, match="held must be"):
        body_points_of(group, results, 3.0, held=held[:, :3])


def test_bones_refuse_a_track_choice_that_breaks_the_bones_to_its_neighbours(shared_data):
    """The walk render's exact joints (limb_points' order): a knee the track moved off its hip and ankle
    (a track fitted to a run of wrong frames next to it) is refused; a knee it moved from a ghost back
    between them is kept; a point with no neighbour triangulated is not judged."""
    clip = shared_data / "render" / "walk"
    if not (clip / "truth.csv").is_file():
        pytest.skip(f"the walk render's truth not found in {clip}")
    from bench.truth import load_truth

    truth = load_truth(clip)[:, :13]
    before, after = truth.copy(), truth.copy()
    chosen = np.zeros((len(truth), 8), bool)
    after[50, 12] += np.array([0.0, 0.0, 0.2])          # right knee (limb point 12, the 8th of the limbs)
    before[60, 12] += np.array([0.3, 0.0, 0.0])         # a ghost the track put back
    before[70, 11] = after[70, 11] + np.array([0.0, 0.3, 0.0])
    before[70, [9, 3]] = after[70, [9, 3]] = np.nan     # the left knee's hip and ankle not triangulated
    chosen[[50, 60, 70], [7, 7, 6]] = True
    refuse = pose._bones_refuse(before, after, chosen, offset=5)
    assert refuse[50, 7] and not refuse[60, 7] and not refuse[70, 6]
    assert not refuse[~chosen].any()
