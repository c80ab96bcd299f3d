"""motion.capture.take, what the triangulate node (detector pose) decides over arrays: its parameters
checked together, the live triangulation they set, the joined frames through the actor queue, a
frame's points and each view's errors, the take's tally (counts, stats, faults, why nothing was
triangulated), the sentences of the whole take and the legs' left/right swap cost; on the walk
render's precomputed MediaPipe landmarks (../shared/data/render/walk; the legs: the dance's cam2 +
cam3; skips without them)."""
from __future__ import annotations

import functools

import numpy as np
import pytest

from motion.body.model import EFFECTORS
from motion.capture import take
from tests.test_cameras import _render_take

PARAMS = {"max_reprojection_px": 15.0, "max_epipolar_px": 30.0, "cameras": [], "left_right_window": 0,
          "bone_warmup": 30, "max_pending": 60, "left_right": True, "hold_bone_lengths": True,
          "rescue_by_track": False, "left_right_trunk_apart": False}
CAMERAS = ("cam1", "cam2", "cam3")


@pytest.fixture
def walk(shared_data):
    clip = shared_data / "render" / "walk"
    if not all((clip / "mediapipe" / f"{c}.npy").is_file() for c in CAMERAS):
        pytest.skip(f"the walk render's MediaPipe landmarks not found in {clip / 'mediapipe'}")
    from motion.capture.multiview import load_camera_group

    return load_camera_group(clip / "calib.yaml").subset(list(CAMERAS)), _render_take(clip, CAMERAS)[:60]


@pytest.mark.parametrize("change, says", [
    ({"max_reprojection_px": 0.0}, "max_reprojection_px must be > 0"),
    ({"max_epipolar_px": -1.0}, "max_epipolar_px must be > 0"),
    ({"cameras": ["cam1", "cam2"]}, r"cameras must be 3 camera names \(one per input: \['a', 'b', 'c'\]\)"),
    ({"cameras": ["cam1", "cam2", 3]}, "cameras must be 3 camera names"),
    ({"left_right_window": -1}, "left_right_window must be >= 0"),
    ({"bone_warmup": 0}, "bone_warmup must be >= 1 frame"),
    ({"max_pending": 0}, "max_pending must be >= 1"),
])
def test_parameters_out_of_range_are_named(change, says):
    with pytest.raises(ValueError, match=says):
        take.check_params({**PARAMS, **change}, ["a", "b", "c"])
    take.check_params({**PARAMS, "cameras": ["x", "y", "z"]}, ["a", "b", "c"])


def test_the_live_triangulation_is_the_pairs_or_every_views(walk):
    from motion.capture.pose import LivePoseTriangulation

    group, _ = walk
    three = take.live_pose_triangulation(group, {**PARAMS, "left_right_window": 30})
    two = take.live_pose_triangulation(group.subset(["cam1", "cam2"]), {**PARAMS, "left_right_window": 30})
    assert type(three) is take.LiveViewsTriangulation and type(two) is LivePoseTriangulation


def test_joined_frames_go_through_the_actor_queue_in_order(walk):
    group, frames = walk
    join = take.FrameJoin(CAMERAS, 60)
    for idx, got in frames[:5]:
        for c in ("cam2", "cam3", "cam1") if idx % 2 else CAMERAS:
            join.add(c, idx, got[c])
    join.add("cam1", 5, frames[5][1]["cam1"])          # cam2 and cam3 may still give frame 5
    actors = take.ActorQueue(group, "", 30.0, 15.0, CAMERAS)
    out = list(take.followed_frames(join, actors))
    assert [i for i, _ in out] == [0, 1, 2, 3, 4] and all(list(g) == list(CAMERAS) for _, g in out)
    assert [i for i, _ in take.followed_frames(join, actors, everything=True)] == [5]


def test_a_take_tallied_frame_by_frame(walk):
    """The whole take's frames as the node publishes them, cam3 giving no frame in 20-29: each frame's
    points and view errors, the tally's counts and stats, the fault naming cam3's frames."""
    from motion.capture.multiview import view_reprojection_px
    from motion.capture.pose import BODY_POINT_KEYPOINTS

    group, frames = walk
    frames = [(i, {c: r for c, r in got.items() if c != "cam3" or not 20 <= i <= 29}) for i, got in frames]
    t = take.triangulate_take(group, frames, CAMERAS, 15.0, 30.0, True)
    notes = t.notes()
    assert notes[0] == "left/right decided over the whole take (60 frames seen by both cameras)"
    assert notes[1].startswith("bone lengths over the take: ") and notes[1].count(" m") == len(t.lengths)
    tally = take.TakeTally(CAMERAS, whole_views=True)
    for (idx, got), r, body in zip(frames, t.results, t.body):
        f = take.pose_frame(group, got, CAMERAS, 15.0, r, body)
        points, valid, conf = f.points()
        assert points.shape == (5 + len(BODY_POINT_KEYPOINTS), 3) and valid.shape == conf.shape == (len(points),)
        np.testing.assert_array_equal(points[:5], f.positions)
        np.testing.assert_array_equal(points[5:], body[0])
        np.testing.assert_array_equal(valid, np.r_[f.valid, body[1]])
        aside, error = f.view_errors(group)
        assert aside.shape == (3, 5) and aside.dtype == bool
        used = f.valid[None] & (f.views["reason"] == 0) & ~aside
        np.testing.assert_array_equal(error, view_reprojection_px(group, f.positions, f.views["px"], used))
        assert np.isfinite(error[used]).all()
        tally.add(idx, got, f)
    counts = tally.counts()
    assert list(counts) == list(EFFECTORS)
    assert [c["valid"] for c in counts.values()] == tally.valid.tolist()
    assert all(sum(c.values()) == 60 for c in counts.values())          # every frame valid or a reason
    assert tally.valid.min() >= 40           # most frames valid (47 of 60 for the left hand, the worst)
    stats = tally.stats(None)
    assert list(stats) == ["left_right_swaps", "no_partner", "set_aside", "chosen_by_track", "chosen_by_forearm"]
    assert set(stats["set_aside"]) == set(CAMERAS) and list(stats["chosen_by_track"]) == list(EFFECTORS)
    assert list(stats["chosen_by_forearm"]) == ["LeftHand", "RightHand"]
    names = [f"{c}.mp4 ({c} camera)" for c in CAMERAS]
    assert tally.faults(names) == ["cam3.mp4 (cam3 camera): no frame in frames 20-29 (10 frames) while other "
                                   "cameras saw the person"]
    assert tally.nothing_triangulated(names) is None


def test_a_take_nothing_could_be_triangulated_in_says_why(walk):
    group, frames = walk
    pair = ("cam1", "cam2")
    tally = take.TakeTally(pair, whole_views=False)
    for idx, got in frames[:3]:             # the left camera alone: no partner frame
        one = {"cam1": got["cam1"]}
        tally.add(idx, one, take.pose_frame(group.subset(list(pair)), one, pair, 15.0))
    assert tally.faults(["a", "b"]) == []   # live: no whole-view record
    text = tally.nothing_triangulated(["a.mp4 (cam1 camera)", "b.mp4 (cam2 camera)"])
    assert text.startswith("no frame could be triangulated: 3 frame(s) of a.mp4 (cam1 camera) and b.mp4 (cam2 "
                           "camera), effectors missing for: ")
    assert "no partner frame 15" in text
    assert take.TakeTally(pair, whole_views=False).nothing_triangulated(["a", "b"]) is None     # no frames


def test_the_whole_takes_sentences():
    assert take.frame_by_frame_text(ValueError("too few frames"), 12) == (
        "the whole-take left/right decision and bone lengths failed (ValueError: too few frames); the 12 frames "
        "are triangulated frame by frame instead")
    assert take.off_epipolar_text("l.mp4", "r.mp4", "calib.yaml", [], 30, 40, 4.0) == (
        "l.mp4 (left camera) and r.mp4 (right camera) do not fit calib.yaml (its cameras 1 and 2): 30 of the 40 "
        "effectors both cameras saw are off the epipolar line by more than 4 px; nothing triangulated "
        "(a calibration of other cameras?)")
    assert "(cam01 and cam03)" in take.off_epipolar_text("l", "r", "c.yaml", ["cam01", "cam03"], 30, 40, 4.5)


def test_a_view_that_disagrees_is_set_aside_by_the_takes_own_scatter(walk, shared_data, monkeypatch):
    """Three or more views of a recorded take: each view's threshold is its own scatter over the take
    times SET_ASIDE_SCATTERS (a pair has none); the effectors a view gave that disagree are set aside
    and left out of the bone hold too (pose._effectors_used); on the walk's four cameras no effector's
    p95 is worse for it and their sum is better (the precomputed landmarks, raw errors)."""
    from bench.truth import load_truth
    from motion.capture.multiview import load_camera_group
    from motion.capture.pose import _effectors_used
    from tests.test_cameras import _render_take

    group, rows = walk
    views = [take.stack_views(got, CAMERAS) for _, got in rows]
    px, conf, reason = (np.stack([v[k] for v in views], axis=1) for k in ("px", "conf", "reason"))
    aside = take.views_set_aside_px(group, px, conf, reason)
    assert aside.shape == (3,) and (aside > take.SET_ASIDE_SCATTERS * 1.0).all() and (aside < 30).all()
    assert take.views_set_aside_px(group.stereo(0, 1), px[:2], conf[:2], reason[:2]) is None

    clip = shared_data / "render" / "walk"
    cams = ("cam1", "cam2", "cam3", "cam4")
    if not (clip / "mediapipe" / "cam4.npy").is_file():
        pytest.skip(f"the walk render's cam4 landmarks not found in {clip / 'mediapipe'}")
    four, rows4 = load_camera_group(clip / "calib.yaml").subset(list(cams)), _render_take(clip, cams)
    truth = load_truth(clip)[:len(rows4), :5]

    def p95_mm():
        t = take.triangulate_take(four, rows4, cams, 15.0, 30.0, True)
        d = 1000 * np.linalg.norm(np.array([r.positions for r in t.results]) - truth, axis=-1)
        return np.nanpercentile(d, 95, axis=0), t

    with_aside, t = p95_mm()
    set_aside = np.array([r.set_aside for r in t.results])                       # (T, V, 5)
    assert set_aside.any()
    np.testing.assert_array_equal(_effectors_used(t.results), ~set_aside.transpose(1, 0, 2))
    monkeypatch.setattr(take, "views_set_aside_px", lambda *a: None)
    without, t0 = p95_mm()
    assert np.array([r.set_aside for r in t0.results]).sum() < set_aside.sum()
    assert (with_aside <= without + 2.0).all() and with_aside.sum() < without.sum()


def test_a_take_decides_the_shoulders_and_hips_apart_when_asked(walk, monkeypatch):
    """trunk_apart (the triangulate node's left_right_trunk_apart, off by default): the take's left/right
    decision has four groups a view (the arm below the shoulder, the leg below the hip, the shoulders,
    the hips) and every frame is triangulated with it; off, four too (the knees decided apart from the hips,
    the shoulders with the arm: motion.capture.pose.TAKE_KNEE_SWAP_COST_M)."""
    group, frames = walk
    real, shapes = take.left_right_over_take, []

    def recorded(*a, **kw):
        out = real(*a, **kw)
        shapes.append(out.shape)
        return out

    monkeypatch.setattr(take, "left_right_over_take", recorded)
    off = take.triangulate_take(group, frames, CAMERAS, 15.0, 30.0, True)
    on = take.triangulate_take(group, frames, CAMERAS, 15.0, 30.0, True, trunk_apart=True)
    assert shapes == [(3, 60, 4), (3, 60, 4)]       # the knees decided apart by default, the trunk when asked
    assert sum(r is not None for r in on.results) == sum(r is not None for r in off.results) == 60
    assert all(np.isfinite(r.positions).any() for r in on.results)


def _take_views(clip, cams):
    from motion.capture.multiview import load_camera_group
    from tests.test_cameras import _render_take

    views = [take.stack_views(got, cams) for _, got in _render_take(clip, cams)]
    fields = (np.stack([v[k] for v in views], axis=1) for k in ("px", "conf", "reason", "kpx", "kconf"))
    return load_camera_group(clip / "calib.yaml").subset(list(cams)), *fields


def _left_leg_crossed(swapped, kpx, truth_px, v) -> set:
    """The frames where view v's decided left knee and ankle (its leg's column of swapped (V, T, G)
    applied to keypoints kpx (V, T, K, 2)) lie nearer the truth's projected right leg (truth_px
    (V, T, 13, 2), bench.whole_body.POINTS) by 10 px, where its feet are 15 px apart in that view."""
    from bench.whole_body import POINTS
    from motion.capture.pose import _K

    at = {n: k for k, n in enumerate(POINTS)}
    s, tp = swapped[v, :, 1][:, None], truth_px[v]
    ankle = np.where(s, kpx[v][:, _K["right_ankle"]], kpx[v][:, _K["left_ankle"]])
    knee = np.where(s, kpx[v][:, _K["right_knee"]], kpx[v][:, _K["left_knee"]])
    own = (np.linalg.norm(ankle - tp[:, at["LeftFoot"]], axis=-1)
           + np.linalg.norm(knee - tp[:, at["LeftKnee"]], axis=-1))
    other = (np.linalg.norm(ankle - tp[:, at["RightFoot"]], axis=-1)
             + np.linalg.norm(knee - tp[:, at["RightKnee"]], axis=-1))
    apart = np.linalg.norm(tp[:, at["LeftFoot"]] - tp[:, at["RightFoot"]], axis=-1) > 15
    return set(np.flatnonzero((other + 10 < own) & apart).tolist())


def test_the_takes_knees_and_ankles_are_swapped_without_their_hips(shared_data, monkeypatch):
    """Over a take a view's knees and ankles are taken as swapped apart from its hips where that earns
    pose.TAKE_KNEE_SWAP_COST_M a frame (3 cm, the default), in the frames where every view sees its legs
    apart, the hips keeping the whole leg's decision (TAKE_LEG_SWAP_COST_M, the arm's 5 cm): on the
    rendered dance's cam2 + cam3 (its precomputed landmarks) cam2's legs crossed in frames 21 and 31 with
    the leg whole (knee_swap_cost None) are crossed in 21 alone with the knees' own decision in every
    frame (against the truth's projected knees and ankles) and in both by default (in frame 31 a view's legs
    lie within a fifth of its torso of each other), the hips' and arms' decisions the leg whole's; a knee
    cost past any gain swaps no knee without its hip. The whole leg at 2 cm a frame (tried:
    resolve_left_right's cost per group) uncrosses both, its hips with it."""
    from bench.truth import load_truth
    from motion.capture import pose

    clip = shared_data / "render" / "dance"
    cams = ("cam2", "cam3")
    if not all((clip / "mediapipe" / f"{c}.npy").is_file() for c in cams):
        pytest.skip(f"the dance render's MediaPipe landmarks not found in {clip / 'mediapipe'}")
    group, px, conf, reason, kpx, kconf = _take_views(clip, cams)
    tp = group.project(load_truth(clip))

    def crossed(swapped):
        return [sorted(_left_leg_crossed(swapped, kpx, tp, v)) for v in range(2)]

    def decided():
        return take.left_right_over_take(group, px, conf, reason, kpx, kconf, 15.0)

    assert pose.TAKE_LEG_SWAP_COST_M == pose.LIMB_SWAP_COST_M and pose.TAKE_KNEE_SWAP_COST_M == 0.03
    now = decided()                                            # the default: the knees apart
    monkeypatch.setattr(pose, "TAKE_KNEE_SWAP_COST_M", None)
    whole = decided()                                          # each limb whole (main's before)
    assert whole.shape == (2, len(kpx[0]), 2)
    monkeypatch.setattr(pose, "TAKE_KNEE_SWAP_COST_M", 0.03)
    assert now.shape == (2, len(kpx[0]), 4)                    # arm below the shoulder, knees, shoulders, hips
    assert crossed(whole) == [[21, 31], []] and crossed(now) == [[21, 31], []]
    monkeypatch.setattr(pose, "KNEES_APART_TORSO", 0.0)       # the knees' own decision in every frame
    everywhere = decided()
    assert crossed(everywhere) == [[21], []]                   # frame 31: a view's legs under a fifth of its torso apart
    assert (everywhere[:, :, 1] != everywhere[:, :, 3]).any()
    for col, of_whole in ((0, 0), (2, 0), (3, 1)):
        np.testing.assert_array_equal(now[:, :, col], whole[:, :, of_whole])
        np.testing.assert_array_equal(everywhere[:, :, col], whole[:, :, of_whole])
    monkeypatch.setattr(pose, "TAKE_KNEE_SWAP_COST_M", 100.0)
    held = decided()                                           # (the knees' own decision in every frame)
    assert not held[:, :, 1].any() and whole[:, :, 1].any()
    np.testing.assert_array_equal(held[:, :, 3], whole[:, :, 1])
    monkeypatch.setattr(pose, "TAKE_KNEE_SWAP_COST_M", None)
    monkeypatch.setattr(pose, "TAKE_LEG_SWAP_COST_M", 0.02)
    cheap = decided()
    assert crossed(cheap) == [[], []]
    np.testing.assert_array_equal(cheap[:, :, 0], whole[:, :, 0])


@functools.lru_cache(maxsize=2)
def _detected_take(clip, cams):
    """The render's videos through the graph's own detector (motion.capture.pose.detect_video with
    pose_detector's defaults: the same keypoints to the pixel as graphs/video.yaml's run logs; the
    render's precomputed landmarks differ from them in the legs' labels of the frames tested below),
    as the triangulate node's take [(frame, {camera: row})]."""
    from motion.capture.pose import PoseDetector, detect_video

    got = {}
    for cam in cams:
        track = detect_video(str(clip / "videos" / f"{cam}.mp4"),
                             PoseDetector(min_visibility=0.0, smooth=False, max_jump=1.5, reacquire_frames=5))
        for i in range(len(track)):
            got.setdefault(i, {})[cam] = {
                "stamp": i / 30, "px": track.effectors_px[i], "conf": track.effectors_conf[i],
                "reason": track.effectors_reason[i], "kpx": track.keypoints_px[i], "kconf": track.keypoints_conf[i],
                "names": list(track.keypoint_names), "people": None}
    return sorted(got.items())



def _detected_walk_cam1_cam4(shared_data):
    """(truth, the take's frames as the graph's detector gives them, the pair's camera group) of the rendered
    walk's cam1 + cam4; skips without its videos, truth or MediaPipe."""
    from bench.truth import load_truth
    from motion.capture.multiview import load_camera_group

    clip, cams = shared_data / "render" / "walk", ("cam1", "cam4")
    if not all((clip / "videos" / f"{c}.mp4").is_file() for c in cams) or not (clip / "truth.csv").is_file():
        pytest.skip(f"the rendered walk's videos of cam1 + cam4 or its truth not found in {clip}")
    pytest.importorskip("mediapipe", reason="the graph's pose detector (MediaPipe) is not installed")
    truth = load_truth(clip)
    return truth, _detected_take(clip, cams)[:len(truth)], load_camera_group(clip / "calib.yaml").subset(list(cams))


def test_a_pairs_crossed_legs_are_uncrossed_where_both_views_see_the_legs_apart(shared_data, monkeypatch):
    """The rendered walk's cam1 + cam4 as the graph's MediaPipe sees it (_detected_take): in frames
    107-112 cam4 carries both legs' labels across (each knee and ankle label on the other leg, the legs
    39-106 px apart in its image) and the pair's geometry fits either labelling; decided whole (knee_swap_cost
    None: the hips with them) they stay crossed and the take's left ankle is 27-53 cm off the truth. The
    knees' own decision (the default) uncrosses them where both views see the legs apart (107-109 and 112:
    the ankle within 3 cm in 107-109); in 110-111 cam1's own leg labels lie on each other and the whole
    leg's decision is kept. In frames 2-12 cam1 puts both its leg labels on one leg (its knee or ankle labels
    under a fifth of its torso apart): it says nothing of which leg is which, and there the knees keep the
    whole leg's decision too (the knees' own, taken in every frame, crossed cam4's right labels in 8-10 to
    fit cam1's)."""
    from bench.whole_body import POINTS
    from motion.capture import pose

    cams = ("cam1", "cam4")
    truth, frames, group = _detected_walk_cam1_cam4(shared_data)
    views = [take.stack_views(got, cams) for _, got in frames]
    px, conf, reason, kpx, kconf = (np.stack([v[k] for v in views], axis=1) for k in take.VIEW_FIELDS)
    at = {n: k for k, n in enumerate(POINTS)}
    tp = group.project(truth)

    def crossed(swapped, v):
        return _left_leg_crossed(swapped, kpx, tp, v)

    def left_ankle_cm():
        t = take.triangulate_take(group, frames, cams, 15.0, 30.0, True)
        est = np.array([r.positions[3] for r in t.results])
        return 100 * np.linalg.norm(est - truth[:, at["LeftFoot"]], axis=-1)

    def decided():
        return take.left_right_over_take(group, px, conf, reason, kpx, kconf, 15.0)

    crossing, collapsed = set(range(107, 113)), np.arange(2, 12)
    default = decided()
    assert default.shape == (2, len(truth), 4)
    # 110-111: cam1's own leg labels on each other (under a fifth of its torso apart), the whole leg's kept
    assert crossed(default, 1) & crossing == {110, 111} and not crossed(default, 1) & {8, 9, 10}
    assert not pose.legs_apart_in_view(kpx[0, [110, 111]]).any()
    assert (~pose.legs_apart_in_view(kpx[0, collapsed])).sum() >= 6        # cam1's labels on one leg
    np.testing.assert_array_equal(default[..., 0], default[..., 2])       # the arms as decided whole
    now = left_ankle_cm()
    monkeypatch.setattr(pose, "TAKE_KNEE_SWAP_COST_M", None)
    whole = decided()
    assert crossed(whole, 1) >= crossing                                   # the defect is in this data
    np.testing.assert_array_equal(default[..., 3], whole[..., 1])          # the hips as decided whole
    before = left_ankle_cm()
    fixed = [107, 108, 109, 112]               # 112: cam4's left ankle label 30 px from either leg's truth
    assert np.nanmin(before[fixed]) > 25 and np.nanmax(now[fixed[:3]]) < 10 and now[112] < before[112] - 10, \
        (before[fixed].round(), now[fixed].round())
    monkeypatch.setattr(pose, "TAKE_KNEE_SWAP_COST_M", 0.03)
    monkeypatch.setattr(pose, "KNEES_APART_TORSO", 0.0)                   # the knees' own in every frame
    assert crossed(decided(), 1) & {8, 9, 10}


def test_a_foot_both_of_whose_views_say_nothing_is_refused_where_it_leaves_its_track(shared_data):
    """The rendered walk's cam1 + cam4 as the graph's MediaPipe sees it (_detected_take): in frames 2-12
    cam1 puts both leg labels on the right leg and in 3-4, 7 and 11-12 cam4's two ankle labels lie on each
    other between the legs, so no labelling is right and the left ankle triangulates 26-46 cm off with its
    bones right. Refused where some view's legs lie together and the foot leaves its own track
    (motion.capture.take.feet_refused_by_track, the default): frame 7 (46 cm off, a trusted frame on either
    side: 1 and 13) is; the right frames around it (1-2, 5, 10, 13) are kept; every refused foot lies in a
    frame where some view's legs lie together, reason "ambiguous", few are and nearly all of them wrong (the take's
    110-111)."""
    from bench.whole_body import POINTS
    from motion.capture import pose

    cams = ("cam1", "cam4")
    truth, frames, group = _detected_walk_cam1_cam4(shared_data)
    feet = [POINTS.index("LeftFoot"), POINTS.index("RightFoot")]

    def feet_cm(**kw):
        t = take.triangulate_take(group, frames, cams, 15.0, 30.0, True, **kw)
        est = np.array([r.positions[3:5] for r in t.results])
        return 100 * np.linalg.norm(est - truth[:, feet], axis=-1), t

    before, _ = feet_cm(feet_track=False)
    after, t = feet_cm()
    right = [1, 2, 5, 10, 13]
    assert before[7, 0] > 30, before[:14, 0].round()                         # the defect is in this data
    assert not np.isfinite(after[7, 0]), after[:14, 0].round()
    assert np.isfinite(after[right, 0]).all() and np.nanmax(after[right, 0]) < 10, after[:14, 0].round()
    refused = np.isfinite(before) & ~np.isfinite(after)                      # (T, 2)
    kpx = np.stack([take.stack_views(got, cams)["kpx"] for _, got in frames], axis=1)
    assert not pose.legs_apart_in_view(kpx).all(0)[refused.any(1)].any()
    assert refused.sum() <= 0.05 * np.isfinite(before).sum()                 # a few frames, not a stretch
    assert (before[refused] > 20).sum() >= refused.sum() - 2, before[refused].round()   # nearly all wrong
    assert all(pose.PAIR_STATUS[r.status[e]].endswith("ambiguous")
               for r, m in zip(t.results, refused) for e, x in zip((3, 4), m) if x)


def test_a_foot_off_its_track_where_its_views_say_nothing():
    """motion.capture.pose.feet_off_their_track on a foot planted then swinging: a point 30 cm off in a
    frame whose views say nothing is refused; the same point where every view tells the legs apart, and a
    right point where they say nothing, are kept."""
    from motion.capture import pose

    t = np.arange(40)
    X = np.stack([np.clip(t - 20, 0, None) * 0.1, np.zeros(40), 0.1 + 0.002 * np.sin(t)], axis=1)
    X[10, 1] += 0.3
    X[30, 1] += 0.3
    told = np.ones(40, bool)
    told[[10, 25]] = False
    out = pose.feet_off_their_track(X, np.ones(40, bool), told)
    assert out.tolist() == [i == 10 for i in t]


def test_refusals_that_would_leave_a_short_piece_between_them_are_not_made():
    """motion.capture.pose.feet_off_their_track on a foot whose views say nothing in 7, 11 and 12 near the
    take's start, each 30 cm off: refusing the three would leave the right 8-10 alone between holes (a
    piece the later outlier filter's line reaches past: walk cam3 + cam4's start), so none of them is
    refused (stretches_leaving_short_runs); a burst of two (24-25) and a lone point (33) still are.
    Kept frames between refusals count, frames already invalid do not."""
    from motion.capture import pose

    t = np.arange(40)
    X = np.stack([np.clip(t - 20, 0, None) * 0.1, np.zeros(40), 0.1 + 0.002 * np.sin(t)], axis=1)
    wrong = [7, 11, 12, 24, 25, 33]
    X[wrong, 1] += 0.3
    told = np.ones(40, bool)
    told[wrong] = False
    out = pose.feet_off_their_track(X, np.ones(40, bool), told)
    assert np.flatnonzero(out).tolist() == [24, 25, 33]

    refused = np.isin(t, wrong)
    assert np.flatnonzero(pose.stretches_leaving_short_runs(np.ones(40, bool), refused)).tolist() == [7, 11, 12]
    valid = ~np.isin(t, [8, 9, 10])                 # nothing kept between 7 and 11: no piece left
    assert not pose.stretches_leaving_short_runs(valid, refused).any()
