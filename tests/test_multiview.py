"""N-camera groups, multi-view triangulation and the left/right fix (motion.capture.multiview).

Synthetic rigs run anywhere; the demo tests (the Pose2Sim recording's cam02 swaps the person's
left and right hands and feet in frames 41-75) skip without ../shared/data.
"""
from __future__ import annotations

import numpy as np
import pytest

from motion.body.model import heading_rotation
from motion.capture.multiview import (EFFECTOR_SWAP_GROUPS, CalibrationError, Camera, CameraGroup, LeftRightWindow,
                                      facing_from_head, load_camera_group, refine_principal_points, resolve_left_right)


def look_at(centre, target=(0.0, 1.0, 0.0)):
    """World -> OpenCV camera rotation and translation for a camera at `centre` looking at `target`."""
    c = np.asarray(centre, float)
    z = np.asarray(target, float) - c
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 1.0, 0.0])     # image right; image down = z × x
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ c


def ring(n=4, radius=4.0, sizes=None):
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + 0.3
        R, t = look_at([radius * np.cos(a), 1.8, radius * np.sin(a)])
        w, h = (sizes or {}).get(i, (1080, 1920))
        K = np.array([[1500.0 + 20 * i, 0, w / 2 - 5 * i], [0, 1502.0, h / 2 + 3 * i], [0, 0, 1]])
        D = np.array([-0.05 + 0.01 * i, 0.02, 0.001, -0.0005, 0.0])
        cams.append(Camera(f"c{i + 1}", K, D, R, t, w, h))
    return CameraGroup(tuple(cams), rms=0.3, source="synthetic")


def body_clip(T=60, seed=0):
    """(T, 5, 3) Head, LeftHand, RightHand, LeftFoot, RightFoot of a person facing +Z walking along +Z,
    and (T, 3) their nose (ahead of the head), in the conventions' world (+X the person's left)."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / 60.0
    z = 0.8 * t - 0.4
    swing = 0.25 * np.sin(2 * np.pi * 1.0 * t)
    pts = np.zeros((T, 5, 3))
    pts[:, 0] = np.c_[np.zeros(T), np.full(T, 1.6), z]
    pts[:, 1] = np.c_[np.full(T, 0.22), np.full(T, 0.85), z - swing]
    pts[:, 2] = np.c_[np.full(T, -0.22), np.full(T, 0.85), z + swing]
    pts[:, 3] = np.c_[np.full(T, 0.10), 0.08 + 0.05 * np.maximum(swing, 0), z + swing]
    pts[:, 4] = np.c_[np.full(T, -0.10), 0.08 + 0.05 * np.maximum(-swing, 0), z - swing]
    pts += rng.normal(0, 0.002, pts.shape)
    nose = pts[:, 0] + [0.0, 0.0, 0.1]
    return pts, nose


def test_exact_recovery_in_four_views_and_per_view_errors():
    g = ring()
    X = np.random.default_rng(1).uniform([-0.8, 0, -0.8], [0.8, 2, 0.8], (50, 3))
    px = g.project(X)
    assert px.shape == (4, 50, 2)
    r = g.triangulate(px)
    np.testing.assert_allclose(r.points, X, atol=1e-6)
    assert r.valid.all() and r.used.all() and not r.dropped.any()
    assert np.nanmax(r.errors) < 1e-3


def test_corrupted_view_is_dropped_and_counted():
    g = ring()
    X = np.random.default_rng(2).uniform([-0.5, 0.2, -0.5], [0.5, 1.8, 0.5], (40, 3))
    px = g.project(X)
    px[2, :10] += [60.0, -45.0]          # a wrong detection in view 3 for 10 points
    r = g.triangulate(px, max_reprojection_px=10)
    np.testing.assert_allclose(r.points, X, atol=1e-6)
    assert r.dropped[2, :10].all() and not r.dropped[:, 10:].any() and not r.dropped[[0, 1, 3]].any()
    assert r.dropped_per_view().tolist() == [0, 0, 10, 0]
    assert (r.errors[2, :10] > 50).all()           # the dropped view's disagreement is reported


def test_confidence_weights_the_views():
    g = ring()
    X = np.array([[0.1, 1.0, 0.2]])
    px = g.project(X)
    px[1] += [8.0, 0.0]                   # a small error, under the drop threshold
    even = g.triangulate(px, max_reprojection_px=50).points
    conf = np.array([[1.0], [0.05], [1.0], [1.0]])
    weighted = g.triangulate(px, conf, max_reprojection_px=50).points
    assert np.linalg.norm(weighted - X) < 0.3 * np.linalg.norm(even - X)


def test_missing_disagreeing_and_behind_are_nan_never_zero():
    g = ring(n=2)
    X = np.array([[0.0, 1.0, 0.0], [0.2, 1.2, 0.1], [0.3, 0.5, -0.2]])
    px = g.project(X)
    px[0, 0] = np.nan                     # seen by one view only
    px[1, 1] += [40.0, 0.0]               # two views that disagree: nothing says which is wrong
    conf = np.ones((2, 3))
    conf[1, 2] = 0.0                      # zero confidence = not seen
    r = g.triangulate(px, conf, max_reprojection_px=10)
    assert not r.valid.any() and np.isnan(r.points).all()
    # Rays that meet behind camera 1 (its pixel is that of the point mirrored through its centre).
    c = g.cameras[0].centre()
    behind = c + (c - np.array([0.0, 1.0, 0.0])) * 0.5
    assert np.isnan(g.project(behind[None])[0]).all()
    rays = np.stack([g.cameras[0].project((2 * c - behind)[None])[0], g.cameras[1].project(behind[None])[0]])
    r = g.triangulate(rays)
    assert not r.valid[0] and np.isnan(r.points).all()


def test_group_file_round_trip_and_two_camera_reader(tmp_path):
    g = ring(n=4, sizes={2: (1088, 1920), 1: (1088, 1920)})
    path = tmp_path / "calib.yaml"
    g.save(path)
    back = load_camera_group(path)
    assert back.names == g.names and back.rms == pytest.approx(0.3)
    for a, b in zip(g.cameras, back.cameras):
        assert a.size == b.size
        for k in ("K", "D", "R", "t"):
            np.testing.assert_allclose(getattr(b, k), getattr(a, k), atol=1e-9)
    st = back.stereo()                        # the pair: cameras 1 and 2
    assert len(st) == 2 and st.cameras[0].size == (1080, 1920)
    assert st.cameras[1].size == (1088, 1920)                   # image_width2 / image_height2
    st.check_image_size(1088, 1920, "right frames", camera=1)
    with pytest.raises(CalibrationError, match=r"right frames are 1080x1920 px .* at 1088x1920 px \(right camera\)"):
        st.check_image_size(1080, 1920, "right frames", camera=1)
    picked = load_camera_group(path, cameras=["c3", "c1"])     # a pair by name from the N-camera file
    assert picked.cameras[0].size == (1088, 1920) and picked.cameras[1].size == (1080, 1920)
    X = np.array([[0.1, 1.1, -0.2], [0.0, 0.3, 0.4]])
    px = g.project(X)
    np.testing.assert_allclose(st.triangulate(px[:2]).points, X, atol=1e-6)
    # A pair picked by name triangulates the same points.
    pair = back.stereo("c4", "c3")
    np.testing.assert_allclose(pair.triangulate(px[[3, 2]]).points, X, atol=1e-6)
    np.testing.assert_allclose(picked.triangulate(px[[2, 0]]).points, X, atol=1e-6)
    pair.save(tmp_path / "pair.yaml")                           # a pair keeps both sizes
    assert load_camera_group(tmp_path / "pair.yaml").cameras[1].size == (1088, 1920)
    sub = back.subset(["c3", "c1"])
    np.testing.assert_allclose(sub.triangulate(px[[2, 0]]).points, X, atol=1e-6)
    with pytest.raises(CalibrationError, match=r"no camera 'c9'; the file has c1, c2, c3, c4"):
        back.subset(["c1", "c9"])


def test_a_left_right_pair_is_the_two_camera_file(tmp_path):
    from dataclasses import replace

    g = ring(n=2)
    pair = CameraGroup(tuple(replace(c, name=n) for c, n in zip(g.cameras, ("left", "right"))), source="pair")
    pair.save(tmp_path / "pair.yaml")
    text = (tmp_path / "pair.yaml").read_text()
    assert "camera_count" not in text and "camera_names" not in text
    g2 = load_camera_group(tmp_path / "pair.yaml")
    X = np.array([[0.2, 1.4, 0.1]])
    np.testing.assert_allclose(g2.project(X), g.project(X), atol=1e-6)
    assert g2.names == ["left", "right"]


def test_size_mismatch_is_an_error_unless_the_crop_is_given():
    g = ring(n=2, sizes={0: (1088, 1920), 1: (1088, 1920)})
    with pytest.raises(CalibrationError, match=r"synthetic: camera 'c1' was calibrated at 1088x1920 px but its "
                                               r"videos are 1080x1920 px.*crop"):
        g.fit_to_images({"c1": (1080, 1920)}, where="videos")
    for crop, shift in (("topleft", 0.0), ("centre", 4.0), ("bottomright", 8.0)):
        fitted, notes = g.fit_to_images({"c1": (1080, 1920)}, crop=crop)
        assert fitted.cameras[0].size == (1080, 1920) and fitted.cameras[1].size == (1088, 1920)
        assert fitted.cameras[0].K[0, 2] == pytest.approx(g.cameras[0].K[0, 2] - shift)
        assert len(notes) == 1 and crop in notes[0] and "c1" in notes[0]
        # A point seen in the cropped image is where the crop puts it.
        X = np.array([[0.0, 1.0, 0.0]])
        assert fitted.cameras[0].project(X)[0][0, 0] == pytest.approx(g.cameras[0].project(X)[0][0, 0] - shift)
    with pytest.raises(CalibrationError, match="larger than the calibrated"):
        g.fit_to_images({"c1": (1920, 1920)}, crop="centre")


def swap_views(px, view, frames, groups=EFFECTOR_SWAP_GROUPS):
    out = px.copy()
    for pairs in groups:
        for a, b in pairs:
            out[view, frames, a], out[view, frames, b] = px[view, frames, b], px[view, frames, a]
    return out


def test_swapped_view_is_detected_in_four_views():
    g = ring()
    pts, nose = body_clip()
    px = g.project(pts)
    bad = swap_views(px, 1, slice(20, 35))
    head = pts[:, 0]
    lr = resolve_left_right(g, bad, facing=facing_from_head(nose, head))
    expect = np.zeros((4, 60), bool)
    expect[1, 20:35] = True
    np.testing.assert_array_equal(lr.swapped[:, :, 0], expect)
    np.testing.assert_array_equal(lr.swapped[:, :, 1], expect)
    assert lr.swaps_per_view().tolist() == [0, 15, 0, 0]
    np.testing.assert_allclose(lr.points_px, px)
    np.testing.assert_allclose(lr.points[:, 1:], pts[:, 1:], atol=1e-6)


def test_two_views_single_swap_and_whole_clip_flip():
    g = ring(n=2)
    pts, nose = body_clip()
    px = g.project(pts)
    facing = facing_from_head(nose, pts[:, 0])
    # One view swapped (hands only): geometry sees it; the anatomy says which view it was.
    bad = swap_views(px, 0, slice(10, 30), groups=(EFFECTOR_SWAP_GROUPS[0],))
    lr = resolve_left_right(g, bad, facing=facing)
    assert lr.swapped[0, 10:30, 0].all() and lr.swapped[:, :, 0].sum() == 20 and not lr.swapped[:, :, 1].any()
    # Both views swapped for the whole clip: invisible to geometry, undone by the anatomy.
    both = swap_views(swap_views(px, 0, slice(None)), 1, slice(None))
    lr = resolve_left_right(g, both, facing=facing)
    assert lr.swapped.all()
    np.testing.assert_allclose(lr.points_px, px)
    # Without the facing, a flip in both views in the middle of the clip is undone by continuity.
    mid = swap_views(swap_views(px, 0, slice(25, 45)), 1, slice(25, 45))
    lr = resolve_left_right(g, mid)
    assert lr.swapped[:, 25:45].all() and lr.swapped.sum() == 2 * 20 * 2


def test_frame_by_frame_with_the_previous_frame_as_reference():
    g = ring(n=2)
    pts, _ = body_clip()
    px = g.project(pts)
    both = swap_views(swap_views(px, 0, slice(30, None)), 1, slice(30, None))
    previous, swapped = None, []
    for t in range(60):
        lr = resolve_left_right(g, both[:, t:t + 1], previous=previous)
        swapped.append(lr.swapped[:, 0])
        previous = lr.points[0]
    swapped = np.array(swapped)                  # (T, V, G)
    assert not swapped[:30].any() and swapped[30:].all()


def test_a_swap_while_the_other_view_is_blind_is_placed_by_the_view_track():
    # View 1 loses the hands in frames 20-40; view 0 alone sees them, and its detector swaps them
    # from frame 30 on. No 3D point exists in 20-40, so only view 0's own image tracks (the labels
    # jumping between the hands at frame 30) say where the swap began.
    g = ring(n=2)
    pts, nose = body_clip()
    px = g.project(pts)
    conf = np.ones(px.shape[:3])
    conf[1, 20:41, 1:3] = 0.0
    bad = swap_views(px, 0, slice(30, None), groups=(EFFECTOR_SWAP_GROUPS[0],))
    facing = facing_from_head(nose, pts[:, 0])
    lr = resolve_left_right(g, bad, conf, facing=facing)
    expect = np.zeros(60, bool)
    expect[30:] = True
    np.testing.assert_array_equal(lr.swapped[0, :, 0], expect)
    assert not lr.swapped[1].any() and not lr.swapped[:, :, 1].any()
    np.testing.assert_allclose(lr.points_px[0, :, 1:3], px[0, :, 1:3])
    # Without the view-track term the frames before view 1 comes back keep the detector's labels.
    blind = resolve_left_right(g, bad, conf, facing=facing, view_continuity_weight=0.0)
    assert not blind.swapped[0, 30:41, 0].any() and blind.swapped[0, 41:, 0].all()
    # Frame by frame (live), `previous_px` carries the view's track across the blind frames.
    previous, previous_px, live = None, None, []
    for t in range(60):
        one = resolve_left_right(g, bad[:, t:t + 1], conf[:, t:t + 1], facing=facing[t:t + 1],
                                 previous=previous, previous_px=previous_px)
        live.append(one.swapped[0, 0, 0])
        previous = np.where(np.isfinite(one.points[0]), one.points[0], previous if previous is not None else np.nan)
        previous_px = np.where(conf[:, t, :, None] > 0, one.points_px[:, 0], previous_px if previous_px is not None
                               else np.nan)
    np.testing.assert_array_equal(np.array(live), expect)


def test_live_window_outvotes_a_wrong_first_facing_that_frame_by_frame_keeps():
    # The labels are right throughout, but the facing of the first 5 frames is backwards (a back
    # view's guessed nose). Frame by frame with the previous frame as reference, the first
    # decision (both views swapped: the anatomy says so) is kept for the whole take; over a
    # 30-frame window the later frames outvote it.
    g = ring(n=2)
    pts, nose = body_clip()
    px = g.project(pts)
    facing = facing_from_head(nose, pts[:, 0])
    facing[:5] *= -1
    previous, chained = None, []
    window, windowed = LeftRightWindow(g, window=30), []
    for t in range(60):
        one = resolve_left_right(g, px[:, t:t + 1], facing=facing[t:t + 1], previous=previous)
        chained.append(one.swapped[:, 0].all())
        previous = one.points[0]
        windowed.append(window.push(px[:, t], None, facing[t]).swapped[:, 0])
    windowed = np.array(windowed)                              # (T, V, G)
    assert all(chained)
    assert windowed[:3].all() and not windowed[15:].any()
    with pytest.raises(ValueError, match="expected points"):
        window.push(np.zeros((3, 5, 2)))


def test_heading_rotation_turns_the_left_to_plus_x():
    # A person facing +X has their left towards -Z.
    left = np.array([[0.0, 0.0, -0.3], [0.02, 0.05, -0.25], [np.nan, np.nan, np.nan]])
    R = heading_rotation(left)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[1], [0, 1, 0])
    out = left[:2] @ R.T
    assert (out[:, 0] > 0.24).all() and np.abs(out[:, 2]).max() < 0.03
    np.testing.assert_allclose(np.array([[1.0, 0.0, 0.0]]) @ R.T @ R, [[1.0, 0.0, 0.0]], atol=1e-12)
    with pytest.raises(ValueError, match="no finite"):
        heading_rotation(np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="cancel"):
        heading_rotation(np.array([[1.0, 0, 0], [-1.0, 0, 0]]))


def test_principal_point_refinement_finds_constant_view_offsets():
    g = ring()
    pts, _ = body_clip(T=40)
    px = g.project(pts)
    rng = np.random.default_rng(3)
    shift = np.array([[12.0, 0.0], [0.0, 0.0], [0.0, -9.0], [0.0, 0.0]])
    seen = px + shift[:, None, None] + rng.normal(0, 0.7, px.shape)
    rf = refine_principal_points(g, seen)
    assert (rf.error_before > 3.0).any() and (rf.error_after < 1.5).all()

    def pairs_vs_all_mm(group):
        ref = group.triangulate(seen, max_reprojection_px=np.inf).points
        return [np.median(np.linalg.norm(group.subset([group.names[a], group.names[b]]).triangulate(
            seen[[a, b]], max_reprojection_px=np.inf).points - ref, axis=-1)) * 1000
            for a, b in [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]]

    # Each pair sees a different share of the offsets: unrefined, pairs and all four disagree by
    # centimetres; refined, by what the 0.7 px noise leaves.
    assert min(pairs_vs_all_mm(g)) > 10.0 and max(pairs_vs_all_mm(rf.group)) < 8.0
    with pytest.raises(ValueError, match="3 or more"):
        refine_principal_points(g.subset(["c1", "c2"]), seen[:2])


def test_bad_shapes_are_clear_errors():
    g = ring(n=3)
    with pytest.raises(ValueError, match=r"expected points of shape \(3 views"):
        g.triangulate(np.zeros((2, 5, 2)))
    with pytest.raises(ValueError, match="resolve_left_right"):
        resolve_left_right(g, np.zeros((3, 5, 2)))


# ---- the real demo ------------------------------------------------------------------------------

def test_demo_cam02_swap_is_found(shared_data):
    from tests.demo_data import demo_left_right

    g, raw, lr = demo_left_right(shared_data)
    cam02 = lr.swapped[1]
    # Hands and feet of cam02 in frames 41-75 (the detector's confusion), hardly anything else.
    assert cam02[41:75, 0].mean() >= 0.8 and cam02[41:75, 1].mean() >= 0.7
    others = lr.swapped.copy()
    others[1, 41:76] = False
    assert others.sum() <= 8
    fixed = g.triangulate(lr.points_px, lr.confidence)
    # After the fix cam02 is no longer the view that gets dropped most.
    assert fixed.dropped_per_view()[1] < 0.5 * raw.dropped_per_view()[1]


def test_demo_views_agree_after_refining_principal_points(shared_data):
    # The demo's four views disagree by a constant offset per camera (up to ~15 px): refining the
    # principal points from the keypoints lowers every camera's median reprojection error (8-16 px
    # -> 6-7 px; the worst camera's by half), and the pair cam01 + cam04 then lands nearer the
    # four-camera result (bench/RESULTS.md, "Markerless video").
    from tests.demo_data import demo_left_right

    g, raw, lr = demo_left_right(shared_data)
    rf = refine_principal_points(g, lr.points_px, lr.confidence)
    assert (rf.error_after < 0.85 * rf.error_before).all() and (rf.error_after < 9.0).all()
    assert rf.error_after.max() < 0.6 * rf.error_before.max()
    assert np.abs(rf.offsets).max() < 30.0

    def head_mm(group):
        ref = group.triangulate(lr.points_px, lr.confidence).points[:, 0]
        pair = group.subset(["cam01", "cam04"]).triangulate(lr.points_px[[0, 3]], lr.confidence[[0, 3]]).points[:, 0]
        return np.nanmedian(np.linalg.norm(pair - ref, axis=-1)) * 1000

    before, after = head_mm(g), head_mm(rf.group)
    assert after < 0.7 * before, (before, after)


def test_demo_person_faces_lab_plus_x(shared_data):
    # The demo's person walks facing about +X of the world (their left is -Z): the body model,
    # which faces +Z, needs the clip turned by about -90 degrees (bench/video.py does this).
    from motion.capture.pose import stack_tracks
    from tests.demo_data import demo_cameras, demo_tracks, DEMO_CAMERAS

    g = demo_cameras(shared_data)
    tracks = demo_tracks(shared_data)
    _, _, kp, kc = stack_tracks([tracks[n] for n in DEMO_CAMERAS],
                                ("left_shoulder", "right_shoulder", "left_hip", "right_hip"))
    t3 = g.triangulate(kp, kc).points
    R = heading_rotation((t3[:, 0] - t3[:, 1]) + (t3[:, 2] - t3[:, 3]))
    angle = np.degrees(np.arctan2(R[0, 2], R[0, 0]))
    assert -120 < angle < -60, angle


def test_a_wrong_match_is_no_image_track_for_the_left_right_decision():
    """A horizontal stereo rig (crossed hands at one height triangulate consistently, so only the
    tracks can tell), the right view's hands swapped at frame 8, its left hand a wrong match 40 px
    off at frame 6 and its right hand unseen at frame 7. Over the whole take, with the wrong match
    taken as the left hand's last image position, frame 7's right labelling looked like a jump and
    the frames before it came out swapped; left out of the track (it fits no labelling within
    track_max_px), only frame 8 is swapped."""
    from motion.capture.synthetic import default_rig, generated_walk

    rig = default_rig()
    stamps, _, truth = generated_walk(10 / 30, 30.0, 1)
    n = len(stamps)
    pl, pr = rig.calibration.project(truth.reshape(-1, 3))
    px = np.stack([pl.reshape(n, 5, 2), pr.reshape(n, 5, 2)])
    px[1, 8, [1, 2]] = px[1, 8, [2, 1]]
    px[1, 6, 1] += (0, 40)
    px[1, 7, 2] = np.nan
    conf = np.where(np.isfinite(px).all(-1), 0.9, 0.0)
    g = rig.calibration
    expect = np.zeros(n, int)
    expect[8] = 1
    fixed = resolve_left_right(g, px, conf, track_max_px=3.0)
    np.testing.assert_array_equal(fixed.swapped[1, :, 0], expect)
    assert not fixed.swapped[0].any()
    followed = resolve_left_right(g, px, conf, track_max_px=None)      # the wrong match as a track
    assert followed.swapped[1, :6, 0].all()


# ---- bone lengths -------------------------------------------------------------------------------

def _arm_clip(T=40):
    """(T, 4, 3): a head (in no bone), a shoulder, an elbow and a wrist swinging; bones 1-2, 2-3."""
    t = np.arange(T) / 30.0
    a = 0.6 * np.sin(2 * np.pi * 0.7 * t)
    shoulder = np.c_[np.full(T, 0.2), np.full(T, 1.4), np.zeros(T)]
    elbow = shoulder + 0.28 * np.c_[0.3 * np.ones(T), -np.cos(a), np.sin(a)] / np.hypot(0.3, 1.0)
    wrist = elbow + 0.25 * np.c_[np.zeros(T), -np.cos(2 * a), np.sin(2 * a)]
    head = np.c_[np.zeros(T), np.full(T, 1.6), np.zeros(T)]
    return np.stack([head, shoulder, elbow, wrist], axis=1)


def _deep_wrist(seed):
    """(group, truth (T, 4, 3), pixels (2, T, 4, 2), their triangulation): `_arm_clip` seen by two
    cameras facing each other, 1 px noise, the wrist 20 px off in view 2, the head of frame 5 unseen there."""
    g = ring(n=2)
    X = _arm_clip()
    T = len(X)
    px = g.project(X.reshape(-1, 3)).reshape(2, T, 4, 2) + np.random.default_rng(seed).normal(0, 1.0, (2, T, 4, 2))
    px[1, :, 3, 0] += 20.0
    px[1, 5, 0] = np.nan                            # a head seen by one view only: not triangulated
    return g, X, px, g.triangulate(px, max_reprojection_px=50)


def test_bone_lengths_pull_back_a_wrist_two_facing_cameras_put_deep():
    # Two cameras facing each other across the person (the demo's cam02 + cam04): a wrist detected
    # 20 px off in one view stays within a few px of both views' rays, but lands centimetres off in
    # depth along their common line. The elbow and shoulder (seen right) and the forearm's length
    # pull it back; nothing else moves.
    from motion.capture.multiview import refine_with_bone_lengths

    g, X, px, tri = _deep_wrist(seed=3)
    assert not tri.valid[5, 0] and np.nanmedian(tri.errors[:, :, 3]) < 12      # the views cannot tell
    bones = ((1, 2), (2, 3))
    held = refine_with_bone_lengths(g, px, None, tri.points, bones, np.array([0.28, 0.25]), used=tri.used)

    def median_mm(pts, j):
        return 1000 * np.median(np.linalg.norm(pts[:, j] - X[:, j], axis=-1))

    assert median_mm(tri.points, 3) > 40 and median_mm(held, 3) < 0.7 * median_mm(tri.points, 3), \
        (median_mm(tri.points, 3), median_mm(held, 3))
    assert median_mm(held, 1) < 15 and median_mm(held, 2) < 15
    assert abs(np.median(np.linalg.norm(held[:, 2] - held[:, 3], axis=-1)) - 0.25) < 0.01
    # A point in no bone stays as triangulated, a missing one missing.
    np.testing.assert_array_equal(held[:, 0], tri.points[:, 0])
    assert np.isnan(held[5, 0]).all()
    # Bones of unknown length hold nothing.
    np.testing.assert_array_equal(refine_with_bone_lengths(g, px, None, tri.points, bones, [np.nan, np.nan]),
                                  tri.points)


def test_bone_lengths_one_frame_solved_dense_as_in_a_clip():
    # A frame alone (live) is solved with a dense Jacobian, a clip with a sparse one: the same points.
    from motion.capture.multiview import DENSE_BONE_UNKNOWNS, refine_with_bone_lengths

    g, X, px, tri = _deep_wrist(seed=4)
    T = len(X)
    bones, lengths = ((1, 2), (2, 3)), np.array([0.28, 0.25])
    assert 3 * 3 * T > DENSE_BONE_UNKNOWNS >= 3 * 3                       # the clip sparse, a frame dense
    clip = refine_with_bone_lengths(g, px, None, tri.points, bones, lengths, used=tri.used)
    frames = np.concatenate([refine_with_bone_lengths(g, px[:, t:t + 1], None, tri.points[t:t + 1], bones, lengths,
                                                      used=tri.used[:, t:t + 1]) for t in range(T)])
    np.testing.assert_allclose(frames, clip, atol=5e-4)                     # within the solver's tolerance (0.1 mm)


def test_bone_lengths_bad_shapes_are_named():
    from motion.capture.multiview import refine_with_bone_lengths

    g = ring(n=2)
    with pytest.raises(ValueError, match="refine_with_bone_lengths"):
        refine_with_bone_lengths(g, np.zeros((2, 3, 4, 2)), None, np.zeros((3, 5, 3)), ((0, 1),), [0.3])
    with pytest.raises(ValueError, match="2 bones but 1 lengths"):
        refine_with_bone_lengths(g, np.zeros((2, 3, 4, 2)), None, np.zeros((3, 4, 3)), ((0, 1), (1, 2)), [0.3])


def test_a_nodes_inputs_cameras_and_what_its_log_says_of_them(tmp_path):
    """inputs_group: left/right inputs the pair (the first two, or the two named), other inputs the
    cameras named after them (or `names`), in their order; save_whole writes the file whole (its
    folder made, no temporary left); the calibration's and a misfit image size's sentences."""
    from motion.capture.multiview import calibration_text, image_size_text, inputs_group

    g = ring(n=4)
    path = g.save_whole(tmp_path / "new" / "calib.yaml")
    assert path == tmp_path / "new" / "calib.yaml" and [p.name for p in path.parent.iterdir()] == ["calib.yaml"]
    back = load_camera_group(path)
    assert inputs_group(back, ("left", "right")).names == ["c1", "c2"]
    assert inputs_group(back, ("left", "right"), ["c4", "c2"]).names == ["c4", "c2"]
    assert inputs_group(back, ("c3", "c1", "c2")).names == ["c3", "c1", "c2"]
    assert inputs_group(back, ("a", "b", "c"), ["c2", "c3", "c4"]).names == ["c2", "c3", "c4"]
    with pytest.raises(CalibrationError, match="no camera 'a'"):
        inputs_group(back, ("a", "b", "c"))
    pair = inputs_group(back, ("left", "right"))
    assert calibration_text("calib.yaml", pair) == (
        f"calibration calib.yaml (c1, c2): 1080x1920 px, baseline {pair.baseline():.3f} m, rms 0.300 px")
    assert calibration_text("x.yaml", CameraGroup(pair.cameras, rms=0.0)).endswith(
        "rms unknown (not measured: an imported calibration)")
    assert image_size_text("a.mp4, frame 0", "left", "c1", (640, 480), (1080, 1920), "calib.yaml") == (
        "a.mp4, frame 0 (left camera, calibrated as c1): the image is 640x480 px but calib.yaml was calibrated "
        "for c1 at 1080x1920 px; no frame can be triangulated (import the calibration with --image-size or "
        "--video NAME=FILE, python -m tools.calibrate import)")


def _walk_wrists(shared_data, cams=("cam1", "cam2", "cam3")):
    clip = shared_data / "render" / "walk"
    if not (clip / "truth.csv").is_file():
        pytest.skip(f"the walk render's truth not found in {clip}")
    from bench.truth import load_truth

    true = load_truth(clip)
    return load_camera_group(clip / "calib.yaml").subset(list(cams)), true[:, 1], true[:, 2]


def test_a_wrist_on_the_other_arm_is_set_aside_against_the_others_fit(shared_data):
    """The walk render's cameras see its left wrist (exactly, plus 2 px of scatter); cam2 puts it on
    the right wrist (a side view's hidden arm) wherever that is 30 px away or more. In a fit of every
    view the error is shared (with three views, in many frames no view is off by 15 px; the point is
    cm off); against
    the others' fit the wrong view stands out: with four views it is set aside in every such frame;
    with three, two views that happen to agree along their epipolar line may outvote the third, but
    the wrist is still far nearer."""
    for cams, share, near_mm in ((("cam1", "cam2", "cam3", "cam4"), 0.99, 20), (("cam1", "cam2", "cam3"), 0.6, 60)):
        g, left, right = _walk_wrists(shared_data, cams)
        V = len(cams)
        px = g.project(left) + np.random.default_rng(3).normal(0, 2.0, (V, len(left), 2))
        wrong = np.linalg.norm(g.project(right)[1] - g.project(left)[1], axis=-1) > 30
        px[1, wrong] = g.project(right)[1, wrong]
        plain = g.triangulate(px, max_reprojection_px=15.0)
        aside = g.triangulate(px, max_reprojection_px=15.0, set_aside_px=[13.0] * V)
        off = lambda r: 1000 * np.linalg.norm(r.points - left, axis=-1)                   # noqa: E731
        assert wrong.sum() >= 10
        shared = plain.valid & wrong & ~plain.dropped[1]           # the wrong view kept by the 15 px alone
        if V == 3:
            assert shared.sum() >= 10 and np.median(off(plain)[shared]) > 40
        assert aside.dropped[1, wrong].mean() >= share, cams
        assert np.median(off(aside)[wrong]) < near_mm, cams
        # where no view is wrong the set-aside leaves (almost) every view in: scatter is not disagreement
        assert aside.dropped[:, ~wrong].mean() < 0.02, cams


def test_set_aside_is_nothing_for_a_pair(shared_data):
    g, left, right = _walk_wrists(shared_data, ("cam1", "cam2"))
    px = g.project(left)
    px[1, ::3] = g.project(right)[1, ::3]
    a, b = g.triangulate(px, max_reprojection_px=15.0), g.triangulate(px, max_reprojection_px=15.0, set_aside_px=5.0)
    for f in a._fields:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


def test_two_views_that_outvote_the_right_two_are_told_by_the_track(shared_data):
    """The walk render's left ankle seen by its four cameras (2 px of scatter); in eight frames two of
    them, the surer by their scores, put it on one ghost 0.4 m away (they agree with each other
    exactly, as two views do along their epipolar line): the reprojection's set-aside keeps the two
    that agree and their score, and the point is the ghost. The track (the ankle's own line through
    its neighbours) says where it is, and the right two views' fit is taken there."""
    from motion.capture.multiview import views_by_track

    clip = shared_data / "render" / "walk"
    if not (clip / "truth.csv").is_file():
        pytest.skip(f"the walk render's truth not found in {clip}")
    from bench.truth import load_truth

    g = load_camera_group(clip / "calib.yaml")
    ankle = load_truth(clip)[:, 3:4]                                               # (T, 1, 3) LeftFoot
    T = len(ankle)
    px = g.project(ankle) + np.random.default_rng(5).normal(0, 2.0, (4, T, 1, 2))
    conf = np.full((4, T, 1), 0.6)
    ghost_frames = np.array([10, 11, 30, 47, 48, 49, 80, 101])
    ghost = ankle[ghost_frames] + np.array([0.4, 0.0, 0.0])
    px[:2, ghost_frames] = g.project(ghost)[:2]
    conf[:2, ghost_frames] = 0.95
    first = g.triangulate(px, conf, max_reprojection_px=15.0, set_aside_px=[13.0] * 4)
    off = lambda X: 1000 * np.linalg.norm(X - ankle, axis=-1)[:, 0]                # noqa: E731
    won = off(first.points)[ghost_frames] > 300
    assert won.sum() >= 6                                                          # the ghost won (mostly)
    c = views_by_track(g, px, conf, first.points, first.used, 15.0)
    assert c.chosen[ghost_frames[won], 0].all()
    assert (off(c.points)[ghost_frames] < 60).all()                               # two views of 2 px scatter
    np.testing.assert_array_equal(c.used[:, ghost_frames[won], 0], np.array([[False, False, True, True]] * won.sum()).T)
    # elsewhere the track leaves almost every point as it was; where it does not (a foot striking the
    # floor leaves the line through its neighbours by up to 0.11 m) it takes views that fit as well
    rest = np.setdiff1d(np.arange(T), ghost_frames)
    assert c.chosen[rest].mean() < 0.1
    kept = rest[~c.chosen[rest, 0]]
    np.testing.assert_array_equal(c.points[kept], first.points[kept])
    assert (off(c.points)[rest] <= off(first.points)[rest] + 20).all()


def test_the_track_chooses_nothing_for_a_pair_and_leaves_a_point_it_cannot_place(shared_data):
    from motion.capture.multiview import track_prediction, views_by_track

    g, left, right = _walk_wrists(shared_data, ("cam1", "cam2"))
    px = g.project(left[:, None])
    px[1, 40] = g.project(right[:, None])[1, 40]
    r = g.triangulate(px, max_reprojection_px=np.inf)
    c = views_by_track(g, px, None, r.points, r.used, 15.0)
    assert not c.chosen.any()
    np.testing.assert_array_equal(c.points, r.points)
    # three views, all wrong together in one frame: no set of them near the track, left for the stages after
    g3, left3, _ = _walk_wrists(shared_data, ("cam1", "cam2", "cam3"))
    px3 = g3.project(left3[:, None])
    px3[:, 40] = g3.project(left3[40:41, None] + np.array([0.0, 0.4, 0.0]))[:, 0]
    r3 = g3.triangulate(px3, max_reprojection_px=15.0)
    c3 = views_by_track(g3, px3, None, r3.points, r3.used, 15.0)
    assert not c3.chosen[40].any()
    np.testing.assert_array_equal(c3.points[40], r3.points[40])
    # the track: a straight line through the neighbours, not the frame itself; one wrong neighbour set aside
    line = np.arange(10, dtype=float)[:, None, None] * np.array([0.1, 0.0, 0.0])
    line[4] += np.array([1.0, 0.0, 0.0])
    pred = track_prediction(line, window=3, reject_m=0.1)
    np.testing.assert_allclose(pred[4], line[4] - np.array([1.0, 0.0, 0.0]), atol=1e-9)
    np.testing.assert_allclose(pred[5], line[5], atol=1e-9)


def test_a_run_of_ghost_hands_longer_than_the_track_is_told_by_the_forearm(shared_data):
    """The walk render's left wrist seen by its four cameras (2 px of scatter); over six frames in a
    row (longer than the track's window, so its track runs through the ghost) two views, the surer by
    their scores, put it on one ghost 0.25 m further down the forearm (they agree with each other
    exactly) and the first fit has them alone. Its elbow (the truth's) says the forearm is 0.47 m
    there, not 0.22: the views whose fit lies at the forearm's length are taken, the right two. A
    point with no elbow, a pair, and the frames whose forearm fits are left as they were. (A ghost
    0.15 m off is not told so: a right view's fit with one ghost view is then within 15 px and 30 %
    of the forearm, and three views come before two.)"""
    from motion.capture.multiview import views_by_bone, views_by_track

    clip = shared_data / "render" / "walk"
    if not (clip / "truth.csv").is_file():
        pytest.skip(f"the walk render's truth not found in {clip}")
    from bench.truth import load_truth

    g = load_camera_group(clip / "calib.yaml")
    truth = load_truth(clip)
    wrist, elbow = truth[:, 1:2], truth[:, 7:8]                                    # (T, 1, 3) LeftHand, LeftElbow
    T = len(wrist)
    px = g.project(wrist) + np.random.default_rng(7).normal(0, 2.0, (4, T, 1, 2))
    conf = np.full((4, T, 1), 0.6)
    run = np.arange(40, 46)
    down = (wrist - elbow) / np.linalg.norm(wrist - elbow, axis=-1, keepdims=True)
    ghost = wrist[run] + 0.25 * down[run]
    px[1:3, run] = g.project(ghost)[1:3]
    conf[1:3, run] = 0.95
    first = g.triangulate(px, conf, max_reprojection_px=15.0)
    X, used = first.points.copy(), first.used.copy()
    X[run] = g.subset(["cam2", "cam3"]).triangulate(px[1:3, run], max_reprojection_px=15.0).points
    used[:, run] = np.array([False, True, True, False])[:, None, None]
    off = lambda P: 1000 * np.linalg.norm(P - wrist, axis=-1)[:, 0]                # noqa: E731
    assert (off(X)[run] > 200).all()
    # the track through the run's own points does not tell its middle
    assert not views_by_track(g, px, conf, X, used, 15.0).chosen[run[2:4], 0].any()
    c = views_by_bone(g, px, conf, X, used, elbow, 15.0)
    assert c.chosen[run, 0].all()
    assert (off(c.points)[run] < 40).all()                                         # two views of 2 px scatter
    np.testing.assert_array_equal(c.used[:, run, 0], np.array([[True, False, False, True]] * len(run)).T)
    rest = np.setdiff1d(np.arange(T), run)
    assert not c.chosen[rest].any()
    np.testing.assert_array_equal(c.points[rest], X[rest])
    # no elbow: nothing to judge by; a pair: nothing to choose from
    none = views_by_bone(g, px, conf, X, used, np.full_like(elbow, np.nan), 15.0)
    assert not none.chosen.any()
    np.testing.assert_array_equal(none.points, X)
    g2 = g.subset(["cam2", "cam3"])
    pair = views_by_bone(g2, px[1:3], conf[1:3], X, used[1:3], elbow, 15.0)
    assert not pair.chosen.any()
