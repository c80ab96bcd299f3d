"""A hand one view puts on the other arm, refused at the triangulate stage over a take of two cameras
(issue #25; motion.capture.pose.hands_on_other_hand, motion.capture.take.hands_refused, the triangulate
node's refuse_other_hand, on in graphs/video.yaml with the bone hold's score floor judged by the bones;
bench/RESULTS.md "The hands: a wrist on the other arm refused at the triangulate stage")."""
import numpy as np

from motion.capture.pose import _K, OTHER_HAND, PAIR_STATUS, hands_on_other_hand
from tests.conftest import ROOT

RUN = range(21, 29)                   # the logged walk cam3 + cam4's run: cam4's right wrist on the left arm


def _arrays(T=12):
    """A take of T frames: shoulders 0.4 m apart (left at +x), the hands 0.5 m apart at the sides, and two
    views whose wrists are 80 px apart on a 100 px torso."""
    shoulders = np.tile([[[0.2, 1.4, 0.0], [-0.2, 1.4, 0.0]]], (T, 1, 1))
    hands = np.tile([[[0.25, 0.9, 0.0], [-0.25, 0.9, 0.0]]], (T, 1, 1))
    wrists = np.tile([[[300.0, 400.0], [380.0, 400.0]]], (2, T, 1, 1))
    return hands, shoulders, wrists, np.full((2, T), 100.0)


def test_a_hand_at_the_other_hand_on_its_side_is_refused_and_the_run_its_view_gives_one_wrist_for_two():
    hands, shoulders, wrists, torso = _arrays()
    assert not hands_on_other_hand(hands, shoulders, wrists, torso).any()          # apart: nothing
    # Frame 5: the right hand 5 cm from the left one, on the left of the body; view 1 gives one wrist
    # for both in frames 3-8 (frame 6 the hand not triangulated: the run goes on across it).
    hands[5, 1] = hands[5, 0] + [0.0, 0.05, 0.0]
    hands[6, 1] = np.nan
    wrists[1, 3:9, 1] = wrists[1, 3:9, 0] + [4.0, 0.0]
    got = hands_on_other_hand(hands, shoulders, wrists, torso)
    assert not got[:, 0].any()                                                     # the left hand kept
    np.testing.assert_array_equal(np.nonzero(got[:, 1])[0], [3, 4, 5, 7, 8])
    # Hands together at the body's middle (each on its own side): kept; the right arm across the body, its
    # hand on the left but far from the left hand: kept.
    for left, right in (([0.02, 1.1, 0.3], [-0.02, 1.1, 0.3]), ([0.25, 0.9, 0.0], [0.15, 1.2, 0.4])):
        h = _arrays()[0]
        h[5] = left, right
        assert not hands_on_other_hand(h, shoulders, wrists, torso).any(), (left, right)


def _injected_take(render, cams):
    """The walk's cam3 + cam4 take of the render's precomputed landmarks, cam4's right elbow and wrist put
    2 px off its left ones (score 0.3) in RUN: the run the logged detections have there."""
    from tests.test_cameras import _render_take

    take = _render_take(render, cams)
    for i, got in take:
        if i in RUN:
            r = got["cam4"]
            for f in ("kpx", "kconf", "px", "conf", "reason"):
                r[f] = np.array(r[f]).copy()
            for a, b in (("right_wrist", "left_wrist"), ("right_elbow", "left_elbow")):
                r["kpx"][_K[a]], r["kconf"][_K[a]] = r["kpx"][_K[b]] + 2.0, 0.3
            r["px"][2], r["conf"][2], r["reason"][2] = r["kpx"][_K["right_wrist"]], 0.3, 0
    return take


def test_the_walks_wrong_right_wrist_run_is_refused_and_nothing_else(shared_data):
    from bench.cameras import truth
    from motion.capture.multiview import load_camera_group
    from motion.capture.take import triangulate_take
    from tests.test_cameras import _render_take

    render = shared_data / "render" / "walk"
    cams = ("cam3", "cam4")
    group = load_camera_group(render / "calib.yaml").subset(cams)
    tr = truth(render)
    take = _injected_take(render, cams)
    plain, refused = (triangulate_take(group, take, cams, 15.0, 30.0, True, True, other_hand=on) for on in (False, True))

    def right_hand_mm(t):
        return {i: 1000 * np.linalg.norm(r.positions[2] - tr[i, 2]) for i, r in enumerate(t.results) if r.valid[2]}

    before, after = right_hand_mm(plain), right_hand_mm(refused)
    wrong = [i for i in RUN if before.get(i, 0) > 150]
    assert len(wrong) >= 4, before                         # without the refusal the run reaches the stages
    assert not set(wrong) & set(after)                     # with it, refused ...
    said = [(i, h) for i, r in enumerate(refused.results) for h in range(5) if r.status[h] == OTHER_HAND]
    assert said and all(h == 2 and i in RUN for i, h in said), said        # ... there alone, and said why
    assert PAIR_STATUS[OTHER_HAND] == "on the other hand"
    for i, r in enumerate(refused.results):                # every other hand as it was
        if i not in RUN:
            np.testing.assert_array_equal(r.valid[:3], plain.results[i].valid[:3])
    # The take as the detector gave it (no such run): the refusal changes nothing.
    clean = _render_take(render, cams)
    a, b = (triangulate_take(group, clean, cams, 15.0, 30.0, True, True, other_hand=on) for on in (False, True))
    for ra, rb in zip(a.results, b.results):
        np.testing.assert_array_equal(ra.status, rb.status)
        np.testing.assert_allclose(ra.positions, rb.positions, equal_nan=True)


def test_the_video_graph_refuses_a_hand_on_the_other_arm_and_weighs_the_chain_by_its_bones():
    from bus.graph import load_graph
    from nodes.triangulate import Triangulate

    p = load_graph(ROOT / "graphs" / "video.yaml").nodes["triangulate"].params
    assert p["refuse_other_hand"] is True
    # With the run refused, the bone hold's score floor where the plain DLT keeps the bones (issue #25).
    assert (p["hold_score_floor"], p["hold_floor_bone_tolerance"]) == (1.0, 0.05)
    # The node's own defaults (other graphs, live): as they were.
    assert Triangulate.params["refuse_other_hand"].default is False
    assert (Triangulate.params["hold_score_floor"].default, Triangulate.params["hold_floor_bone_tolerance"].default) == (0.0, 0.0)
