"""People, not a person (motion.capture.people): everyone in each view, matched across two views, one
actor followed; the demo's own bystander and takes composited side by side (tests/people_data.py)."""
from __future__ import annotations

import json
import re

import numpy as np
import pytest

from motion.capture.people import (ACTOR, AMBIGUOUS_ACTOR, LOST, NOT_CHOSEN, ActorFollower, PersonChoiceError,
                                   ViewPeople, actor_results, one_to_one, parse_person, prominence, view_pairs)
from motion.capture.pose import AMBIGUOUS, KEYPOINT_NAMES, NO_PERSON, OK, OTHER_PERSON, PAIR_STATUS

K = {n: i for i, n in enumerate(KEYPOINT_NAMES)}
BODY = {"nose": (0, 1.62, 0.1), "left_ear": (0.08, 1.6, 0), "right_ear": (-0.08, 1.6, 0),
        "left_shoulder": (0.18, 1.4, 0), "right_shoulder": (-0.18, 1.4, 0), "left_elbow": (0.22, 1.1, 0),
        "right_elbow": (-0.22, 1.1, 0), "left_wrist": (0.25, 0.85, 0.05), "right_wrist": (-0.25, 0.85, -0.05),
        "left_hip": (0.1, 0.95, 0), "right_hip": (-0.1, 0.95, 0), "left_knee": (0.1, 0.47, 0.05),
        "right_knee": (-0.1, 0.52, -0.03), "left_ankle": (0.06, 0.08, 0.05), "right_ankle": (-0.06, 0.08, 0.0),
        "left_heel": (0.06, 0.03, -0.01), "right_heel": (-0.06, 0.03, -0.06), "left_foot_index": (0.07, 0.02, 0.2),
        "right_foot_index": (-0.07, 0.02, 0.15)}
BODY_XYZ = np.array([BODY[n] for n in KEYPOINT_NAMES])


def _rig():
    from tests.test_multiview import ring

    group = ring(n=4).subset(["c1", "c2"])          # 90 degrees apart, 4 m from the room's centre
    return group


def _view(group, bodies, view, hidden=()):
    """ViewPeople of one view: each body (K, 3) projected (boxes their keypoints' extent); the
    bodies whose index is in `hidden` are not seen."""
    seen = [b for i, b in enumerate(bodies) if i not in hidden]
    k = len(KEYPOINT_NAMES)
    if not seen:
        return ViewPeople(np.zeros((0, 4)), np.zeros((0, k, 2)), np.zeros((0, k), np.float32),
                          np.zeros((0, k), np.uint8), 1080, 1920)
    px = np.stack([group.project(b)[view] for b in seen])
    boxes = np.c_[px.min(1), px.max(1)]
    return ViewPeople(boxes, px, np.full(px.shape[:2], 0.9, np.float32), np.zeros(px.shape[:2], np.uint8), 1080, 1920)


def _take(T=60):
    """The actor walking slowly across the room's centre; a bystander 1.6 m away who walks towards
    where the actor is while one camera loses the actor (frames 20-29); at frames 45-47 a third
    person steps in 0.22 m beside the actor. Returns (group, frames of (left, right)
    ViewPeople, the actor's centres (T, 3))."""
    group = _rig()
    frames, centres = [], []
    for t in range(T):
        actor = BODY_XYZ + [-0.3 + 0.01 * t, 0, 0]
        by = BODY_XYZ + [1.6, 0, -1.0]
        if 20 <= t < 30:                           # walks to beside the actor's last place: 0.6 m away
            by = BODY_XYZ + [1.6 - 0.08 * (t - 19), 0, -1.0 + 0.05 * (t - 19)]
        if t >= 30:
            by = BODY_XYZ + [0.8, 0, -0.5]
        bodies = [actor, by] + ([actor + [0.2, 0, 0.1]] if 45 <= t < 48 else [])
        hidden_right = (0,) if 20 <= t < 30 else ()
        frames.append((_view(group, bodies, 0), _view(group, bodies, 1, hidden_right)))
        centres.append(actor[[K["left_shoulder"], K["right_shoulder"], K["left_hip"], K["right_hip"]]].mean(0))
    return group, frames, np.array(centres)


def test_prominence_prefers_the_central_and_the_large():
    boxes = np.array([[440, 560, 640, 1360], [0, 600, 100, 1000], [400, 760, 680, 1160]])   # as tall as the second, central
    p = prominence(boxes, 1080, 1920)
    assert p[0] > p[2] > p[1]


def test_person_setting_index_position_and_bad_input():
    assert parse_person("") == 0 and parse_person(None) == 0 and parse_person("2") == 2 and parse_person(1) == 1
    assert parse_person("540,900") == (540.0, 900.0) and parse_person("[10.5, 20]") == (10.5, 20.0)
    for bad in ("someone", "-1", "1,2,3", "1.5"):
        with pytest.raises(PersonChoiceError, match="expected an index"):
            parse_person(bad)


def test_views_matched_by_epipolar_consistency():
    group, frames, centres = _take()
    left, right = frames[0]
    right = ViewPeople(*(a[::-1] for a in (right.boxes, right.keypoints_px, right.keypoints_conf,
                                           right.keypoints_reason)), 1080, 1920)     # the other order
    pairs = view_pairs(group, left, right)
    # Cameras at one height watching upright people: another person's keypoints can lie near the
    # same epipolar lines (a phantom pair, somewhere else in the room); the true pairs fit best.
    assert sorted((p.left, p.right) for p in one_to_one(pairs)) == [(0, 1), (1, 0)]
    assert [(p.left, p.right) for p in pairs][:2] in ([(0, 1), (1, 0)], [(1, 0), (0, 1)])
    actor = next(p for p in pairs if p.left == 0)
    assert actor.epipolar_px < 1 and np.linalg.norm(actor.centre - centres[0]) < 0.01
    # A view whose detector exchanged the person's left and right (a back taken for a front) still pairs.
    from motion.capture.people import _MIRROR

    mirrored = ViewPeople(right.boxes, right.keypoints_px[:, _MIRROR], right.keypoints_conf, right.keypoints_reason,
                          1080, 1920)
    again = next(p for p in one_to_one(view_pairs(group, left, mirrored)) if p.left == 0)
    assert again.right == 1 and again.epipolar_px < 1 and np.linalg.norm(again.centre - centres[0]) < 0.01


def test_actor_followed_bystander_never_taken_lost_and_ambiguous_frames_flagged():
    group, frames, centres = _take()
    f = ActorFollower(group)
    choices = [f.push(t, *lr) for t, lr in enumerate(frames)]
    status = [c.status for c in choices]
    assert status[:20] == [ACTOR] * 20 and status[30:45] == [ACTOR] * 15 and status[48:] == [ACTOR] * 12
    assert status[20:30] == [LOST] * 10          # the bystander 0.6 m from where the actor was: not taken
    assert status[45:48] == [AMBIGUOUS_ACTOR] * 3
    assert f.counts == {ACTOR: 47, LOST: 10, AMBIGUOUS_ACTOR: 3, NOT_CHOSEN: 0}
    for t, c in enumerate(choices):
        if c.status == ACTOR:
            assert c.left == 0 and np.linalg.norm(c.pair.centre - centres[t]) < 0.01, t
    # What the triangulation is given: the actor's keypoints, or every effector missing with why.
    left, right = actor_results(*frames[25], choices[25])
    assert (left.effectors_reason == OTHER_PERSON).all() and (right.effectors_reason == OTHER_PERSON).all()
    left, right = actor_results(*frames[46], choices[46])
    assert (left.effectors_reason == AMBIGUOUS).all() and np.isnan(left.effectors_px).all()
    left, right = actor_results(*frames[5], choices[5])
    assert (left.effectors_reason == OK).all()
    np.testing.assert_allclose(left.keypoints_px, frames[5][0].keypoints_px[0])
    empty = ViewPeople(*(a[:0] for a in (left.box[None], frames[5][0].keypoints_px, frames[5][0].keypoints_conf,
                                         frames[5][0].keypoints_reason)), 1080, 1920)
    assert (actor_results(empty, empty, choices[25])[0].effectors_reason == NO_PERSON).all()
    assert "left: ambiguous" in PAIR_STATUS and "right: ambiguous" in PAIR_STATUS


def test_person_selects_the_other_one_by_index_or_position_and_a_bad_one_names_who_was_found():
    group, frames, centres = _take()
    f = ActorFollower(group, "1")
    chosen = [f.push(t, *lr) for t, lr in enumerate(frames[:20])]
    assert all(c.status == ACTOR and c.left == 1 for c in chosen)
    assert "0: left box" in f.listing and "1: left box" in f.listing
    bx = frames[0][0].boxes[1]
    f = ActorFollower(group, f"{(bx[0] + bx[2]) / 2:.0f},{(bx[1] + bx[3]) / 2:.0f}")
    assert f.push(0, *frames[0]).left == 1
    with pytest.raises(PersonChoiceError, match=r"person=2: frame 0.* has 2 \(0: left box .*; 1: left box"):
        ActorFollower(group, "2").push(0, *frames[0])
    with pytest.raises(PersonChoiceError, match=r"person=5,5: no one's box .* frame 0.*0: left box"):
        ActorFollower(group, "5,5").push(0, *frames[0])
    # Frames before anyone is seen by both cameras are not chosen yet: the choice waits for one.
    f = ActorFollower(group, "1")
    nobody = _view(group, [], 0)
    assert f.push(0, nobody, frames[0][1]).status == NOT_CHOSEN
    assert f.push(1, *frames[1]).left == 1 and f.start_frame == 1


def test_actor_chosen_over_the_first_frames_not_one_where_a_bystander_looks_bigger():
    """A bystander who, at the first frame only, is nearer the cameras' centre line and larger than the
    actor: `push` alone takes them there; `hold` chooses over the first 10 frames and takes the actor,
    the frames held until then coming out together, in order."""
    group, frames, centres = _take(30)
    closer = BODY_XYZ * [1.3, 1.3, 1.3] + [-0.3, -0.5, 0]          # frame 0: a larger someone at the centre
    first = [frames[0][0], frames[0][1]]
    for v in range(2):
        people = _view(group, [BODY_XYZ + [-0.3, 0, 0], closer], v)
        first[v] = people
    frames = [tuple(first)] + frames[1:]
    assert ActorFollower(group).push(0, *frames[0]).left == 1          # one frame decides: the bystander
    f = ActorFollower(group, choose_frames=10)
    out = [f.hold(t, *lr) for t, lr in enumerate(frames)]
    assert all(o == [] for o in out[:9]) and [t for t, _ in out[9]] == list(range(10))
    assert all(len(o) == 1 and o[0][0] == t for t, o in enumerate(out[10:], 10))
    choices = dict(c for o in out for c in o)
    for t in (0, 5, 15, 25):
        assert choices[t].status in (ACTOR, LOST) and choices[t].left in (0, None), t
    assert choices[0].status == ACTOR and np.linalg.norm(choices[0].pair.centre - centres[0]) < 0.01
    assert f.listing.startswith("0: left box") and "prominence" in f.listing and f.start_frame == 0
    # the index names the list over the first frames; a bad one names who was found, and over which frames
    # (over frames 0-9: the actor, the bystander 1.6 m away seen from frame 1 on, the larger one of frame 0)
    f = ActorFollower(group, "1")
    got = [c for t in range(10) for _, c in f.hold(t, *frames[t])]
    assert got[0].status == NOT_CHOSEN and all(c.status == ACTOR and c.left == 1 for c in got[1:])
    assert "1: left box" in f.listing and "(from frame 1)" in f.listing.split("; ")[1]
    with pytest.raises(PersonChoiceError, match=r"person=3: frame 0.* has 3 \(0: left box .*; 1: left box.*; "
                                                 r"2: left box.*\) over frames 0-9"):
        f = ActorFollower(group, "3")
        for t in range(10):
            f.hold(t, *frames[t])
    # a take shorter than the choice's frames: chosen over what there is, at its end
    f = ActorFollower(group)
    assert f.hold(0, *frames[1]) == [] and [(t, c.status) for t, c in f.release()] == [(0, ACTOR)]


# ---- the demo (../shared/data/pose2sim_demo) ------------------------------------------------------

FRAMES = 30


def _box_iou(a, b):
    x0, y0 = np.maximum(a[:2], b[:2])
    x1, y1 = np.minimum(a[2:], b[2:])
    inter = max(0, x1 - x0) * max(0, y1 - y0)
    return inter / (np.prod(a[2:] - a[:2]) + np.prod(b[2:] - b[:2]) - inter)


def test_demo_bystander_found_in_both_views_matched_and_never_the_actor(shared_data):
    # The demo's cam01 and cam02 both see a woman standing at the back of the room.
    from tests.demo_data import demo_cameras, demo_tracks
    from tests.people_data import demo_people

    left, right = demo_people(shared_data, "cam01", FRAMES), demo_people(shared_data, "cam02", FRAMES)
    group = demo_cameras(shared_data).subset(["cam01", "cam02"])
    assert sum(len(p) >= 2 for p in left) >= 0.9 * FRAMES and sum(len(p) >= 2 for p in right) >= 0.9 * FRAMES
    single = demo_tracks(shared_data)["cam01"]          # MediaPipe's own single person: the actor here
    f = ActorFollower(group)
    other = ActorFollower(group, "1")
    for t in range(FRAMES):
        c, o = f.push(t, left[t], right[t]), other.push(t, left[t], right[t])
        assert c.status == ACTOR and o.status == ACTOR, t
        kp = single.keypoints_px[t]
        mp_box = np.r_[np.nanmin(kp, 0), np.nanmax(kp, 0)]
        assert _box_iou(left[t].boxes[c.left], mp_box) > 0.6, t
        assert np.linalg.norm(o.pair.centre - c.pair.centre) > 2.0, t     # the woman, metres away
        assert left[t].boxes[o.left][2] < 200 and right[t].boxes[o.right][0] > 700, t
        assert o.pair.epipolar_px < 10
    assert len(f.bystanders) == 1
    with pytest.raises(PersonChoiceError, match=r"person=2: frame 0.* has 2 \(0: left box .*; 1: left box"):
        ActorFollower(group, "2").push(0, left[0], right[0])


def test_demo_composited_side_by_side_the_pasted_person_never_the_actor(shared_data):
    # cam01's frames with cam03's beside them, cam02's with cam04's: each view gains a person no other
    # view sees there, larger than the demo's bystander and, on the wide canvas, as central as the actor.
    from motion.capture.pose import PoseDetector, detect_images
    from tests.people_data import composited_frames, composited_pair, composited_people

    n = 20
    left, right = composited_people(shared_data, "cam01", "cam03", n), composited_people(shared_data, "cam02", "cam04", n)
    width = left[0].width
    group = composited_pair(shared_data, "cam01", "cam02", width)
    assert all(any(b[0] >= 1080 for b in p.boxes) for p in left[:n])       # the pasted person is found
    f = ActorFollower(group)
    for t in range(n):
        c = f.push(t, left[t], right[t])
        assert c.status == ACTOR, t
        assert left[t].boxes[c.left][2] < 1080 and right[t].boxes[c.right][2] < 1080, t
    # Whom MediaPipe's single person takes on these canvases (what the pair would have triangulated).
    single = detect_images(composited_frames(shared_data, "cam01", "cam03", n), PoseDetector(max_jump=0))
    assert np.isfinite(single.keypoints_px).any()


def test_demo_the_actor_chosen_over_the_first_frames_though_a_view_misses_them_at_the_first(shared_data):
    # The demo's cam01 + cam02 (the woman at the back of the room in both), and the composited takes
    # (cam01|cam03, cam02|cam04). At frame 0 the left view's detector misses the actor (their row taken
    # out): the only pair there is the woman, whom a choice made at one frame takes for the whole take.
    # Chosen over the first 10 frames (hold) it is the actor, the woman a bystander; on the composited
    # takes the pasted person is never the actor either.
    from tests.demo_data import demo_cameras
    from tests.people_data import composited_pair, composited_people, demo_people

    n = 20
    left, right = list(demo_people(shared_data, "cam01", FRAMES)), demo_people(shared_data, "cam02", FRAMES)
    group = demo_cameras(shared_data).subset(["cam01", "cam02"])
    ref = ActorFollower(group)
    actor = [ref.push(t, left[t], right[t]) for t in range(n)]
    assert all(c.status == ACTOR for c in actor)
    keep = [i for i in range(len(left[0])) if i != actor[0].left]
    v = left[0]
    left[0] = ViewPeople(v.boxes[keep], v.keypoints_px[keep], v.keypoints_conf[keep], v.keypoints_reason[keep],
                         v.width, v.height)
    one = ActorFollower(group)
    taken = [one.push(t, left[t], right[t]) for t in range(n)]
    assert all(c.status == ACTOR and np.linalg.norm(c.pair.centre - a.pair.centre) > 2.0    # the woman throughout
               for c, a in zip(taken, actor))
    f = ActorFollower(group)
    got = dict(c for t in range(n) for c in f.hold(t, left[t], right[t]))
    assert sorted(got) == list(range(n))
    assert got[0].status == NOT_CHOSEN                     # the actor is in one view only there
    for t in range(1, n):
        assert got[t].status == ACTOR and np.linalg.norm(got[t].pair.centre - actor[t].pair.centre) < 0.01, t
    assert f.listing.startswith("0: left box") and len(f.bystanders) == 1
    left, right = composited_people(shared_data, "cam01", "cam03", n), composited_people(shared_data, "cam02",
                                                                                          "cam04", n)
    f = ActorFollower(composited_pair(shared_data, "cam01", "cam02", left[0].width))
    got = dict(c for t in range(n) for c in f.hold(t, left[t], right[t]))
    assert all(got[t].status == ACTOR and left[t].boxes[got[t].left][2] < 1080 and
               right[t].boxes[got[t].right][2] < 1080 for t in range(n))


def test_three_cameras_the_actor_found_in_the_third_where_it_stands(shared_data):
    # The demo's cam01 + cam02 (the woman at the back in both) and cam03 with cam04's frames pasted to
    # its right (a second, larger person there): motion.capture.take.ActorQueue follows the actor over
    # the first two cameras and takes in cam03 the person where the actor's torso projects
    # (motion.capture.people.actor_in_view), the original one at the left of the canvas, never the
    # pasted one (the more prominent: a detector's first person).
    from media.composite import widened_camera
    from motion.capture.take import ActorQueue
    from tests.demo_data import demo_cameras
    from tests.people_data import composited_people, demo_people

    n = 20
    views = {"cam01": demo_people(shared_data, "cam01", FRAMES), "cam02": demo_people(shared_data, "cam02", FRAMES),
             "cam03": composited_people(shared_data, "cam03", "cam04", n)}
    width = views["cam03"][0].width
    pasted = [t for t in range(n) for i in range(len(views["cam03"][t])) if views["cam03"][t].boxes[i][0] > 1080]
    assert len(pasted) > 0.8 * n                      # the larger stranger is there to be taken
    group = demo_cameras(shared_data).subset(["cam01", "cam02", "cam03"])
    group = group.with_cameras([widened_camera(group.cameras[2], width)])
    q = ActorQueue(group, "", 30.0, 15.0, ("cam01", "cam02", "cam03"))
    k = len(KEYPOINT_NAMES)
    out = []
    for t in range(n):
        got = {c: {"stamp": t / 60, "px": np.full((5, 2), np.nan), "conf": np.zeros(5, np.float32),
                   "reason": np.full(5, NO_PERSON, np.uint8), "kpx": np.full((k, 2), np.nan),
                   "kconf": np.zeros(k, np.float32), "names": list(KEYPOINT_NAMES), "people": v[t]}
               for c, v in views.items()}
        out += q.push(t, got)
    out += q.release()
    assert [i for i, _ in out] == list(range(n))
    found = 0
    for t, v in out:
        kp = v["cam03"]["kpx"]
        seen = np.isfinite(kp).all(axis=1)
        if seen.sum() >= 4:
            found += 1
            assert np.nanmax(kp[seen, 0]) < 1080, t          # the person on the left, not the pasted one
        assert (v["cam01"]["reason"] == OK).any(), t
    assert found >= 0.8 * n, found


def test_video_graph_follows_the_actor_on_composited_takes_and_a_person_matching_no_one_stops_it(shared_data, tmp_path):
    # The markerless video graph end to end on cam01|cam03 and cam02|cam04 side by side (70 frames,
    # 1.2 s: the scaler's body estimate wants a second), both detectors finding people.
    from media.composite import write_video
    from tests.people_data import composited_frames, composited_pair
    from tests.test_video_graph import run_video_graph

    n = 70
    left, right = tmp_path / "left.mp4", tmp_path / "right.mp4"
    write_video(left, composited_frames(shared_data, "cam01", "cam03", n), 60.0)
    write_video(right, composited_frames(shared_data, "cam02", "cam04", n), 60.0)
    calib = tmp_path / "calib.yaml"
    composited_pair(shared_data, "cam01", "cam02", 2168).save(calib)
    people = ("--set", "pose_left.people=3", "--set", "pose_right.people=3")
    res, log = run_video_graph(left, right, calib, tmp_path / "bad", *people, "--set", "triangulate.person=4",
                               timeout=600)
    assert res.returncode != 0, log[-3000:]
    assert "person=4: frame 0" in log and "0: left box" in log, log[-3000:]
    assert not (tmp_path / "bad" / "motion.bvh").exists()
    res, log = run_video_graph(left, right, calib, tmp_path / "out", *people, timeout=900)
    assert res.returncode == 0, log[-4000:]
    assert "people seen by both cameras: 0: left box" in log
    followed = re.search(r"actor followed in (\d+) frame\(s\); lost in (\d+), ambiguous in (\d+)", log)
    assert followed and int(followed[1]) >= 0.9 * n, log[-3000:]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["frames_in"] == n


def _people_messages(frames):
    """The synthetic take's ViewPeople as two cameras' CameraKeypoints v2 streams (people_* filled,
    the other fields the first person's, as nodes.pose_detector sends them)."""
    from msgs.types import CameraKeypoints
    from nodes.pose_detector import keypoints_message

    feed = []
    for t, views in enumerate(frames):
        for cam, people in zip(("left", "right"), views):
            first = people.result(0) if len(people) else None
            if first is None:
                from motion.capture.pose import empty_result

                first = empty_result()
            m = keypoints_message(first, t / 30, t, cam, f"{cam}.mp4", 1080, 1920, people)
            assert isinstance(m, CameraKeypoints) and m.people
            feed.append((f"p{cam[0]}/keypoints", m))
    return feed


@pytest.mark.parametrize("window", [30, 0], ids=["trailing window", "whole take"])
def test_triangulate_node_follows_the_actor_flags_lost_and_ambiguous_frames_and_takes_person(tmp_path, window):
    from bus.harness import run_isolated
    group, frames, centres = _take()
    path = tmp_path / "calib.yaml"
    group.save(path)
    feed = _people_messages(frames)
    params = {"calibration": str(path), "detector": "pose", "max_epipolar_px": 30.0, "max_reprojection_px": 15.0,
              "left_right_window": window, "hold_bone_lengths": False}
    inputs = {"left": "pl/keypoints", "right": "pr/keypoints"}
    res = run_isolated("triangulate", "tri", params, feed, inputs, timeout_s=120)
    assert res.returncode == 0, res.log
    eff = res.outputs["effectors"]
    det = res.outputs["detections"]
    head = np.concatenate([m.positions[:, 0] for m in eff])
    status = np.concatenate([m.status for m in det])
    actor_head = BODY_XYZ[[K["left_ear"], K["right_ear"]]].mean(0) + np.c_[-0.3 + 0.01 * np.arange(60), 0 * centres[:, :2]]
    followed = np.r_[0:20, 30:45, 48:60]
    np.testing.assert_allclose(head[followed], actor_head[followed], atol=0.01)
    assert np.isnan(head[20:30]).all() and np.isnan(head[45:48]).all()
    assert (status[20:30] == PAIR_STATUS.index("left: other person")).all()
    assert (status[45:48] == PAIR_STATUS.index("left: ambiguous")).all()
    assert "actor followed in 47 frame(s); lost in 10, ambiguous in 3" in res.log
    assert "frame 0: people seen by both cameras: 0: left box" in res.log
    assert res.stats["actor"] == {"actor": 47, "lost": 10, "ambiguous": 3, "not chosen yet": 0}
    # The bystander by index; an index that matches no one stops the node (exit 2) naming who is there.
    res = run_isolated("triangulate", "tri", {**params, "person": "1"}, feed[:20], inputs, timeout_s=120)
    assert res.returncode == 0, res.log
    head = np.concatenate([m.positions[:, 0] for m in res.outputs["effectors"]])
    np.testing.assert_allclose(head[:10, 0], 1.6, atol=0.01)
    res = run_isolated("triangulate", "tri", {**params, "person": "3"}, feed[:20], inputs, timeout_s=120)
    assert res.returncode == 2, res.log
    assert "parameter person=3: frame 0, the first with someone seen by both cameras, has 2 (0: left box" in res.log
    res = run_isolated("triangulate", "tri", {**params, "person": "the tall one"}, feed[:4], inputs, timeout_s=120)
    assert res.returncode != 0 and "person='the tall one': expected an index" in res.log, res.log


def test_camera_keypoints_from_a_single_person_detector_carry_no_people_and_round_trip():
    # Producers that follow one person leave the people fields out (msgs.schema ArrayField.optional):
    # empty, their dimensions from the other fields; triangulate then takes the message as before.
    from msgs.codec import decode, encode
    from msgs.types import CameraKeypoints
    from nodes.pose_detector import keypoints_message
    from nodes.triangulate import _view_people

    group, frames, centres = _take(1)
    r = frames[0][0].result(0)
    single = keypoints_message(r, 0.0, 0, "left", "left.mp4", 1080, 1920)
    assert not single.people and single.people_keypoints_px.shape == (1, 0, len(KEYPOINT_NAMES), 2)
    assert _view_people(single, 0) is None
    many = decode(encode(keypoints_message(r, 0.0, 0, "left", "left.mp4", 1080, 1920, frames[0][0]), "t"),
                  CameraKeypoints)
    people = _view_people(many, 0)
    assert many.people and len(people) == 2
    np.testing.assert_array_equal(people.keypoints_px, frames[0][0].keypoints_px)
    np.testing.assert_array_equal(people.boxes, frames[0][0].boxes)
