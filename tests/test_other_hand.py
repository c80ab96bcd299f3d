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
    # Hands brought together (a clap, a clasp): the right hand comes across to 5 cm of the left one over
    # frames 0-5 and stays, each view giving one wrist for two: it came there, it did not jump: kept.
    h, w = _arrays()[0], wrists.copy()
    target = h[0, 0] + [-0.03, 0.05, 0.0]                   # the left hand's side of the middle, 6 cm from it
    for t in range(12):
        h[t, 1] = h[0, 1] + min(t, 5) / 5 * (target - h[0, 1])          # 0.1 m a frame, then held
    w[:, 5:, 1] = w[:, 5:, 0] + [4.0, 0.0]
    assert np.linalg.norm(h[5:, 0] - h[5:, 1], axis=-1).max() < 0.15
    assert not hands_on_other_hand(h, shoulders, w, torso).any()


def test_the_walks_wrong_right_wrist_run_is_refused_and_nothing_else(shared_data):
    """The rendered walk's cam3 + cam4 as the graph's detector sees it (tests/test_take._detected_take):
    cam4's right wrist on the left arm from frame 21 (RUN) is refused there and said why; every other hand
    as it was."""
    import pytest

    from bench.cameras import truth
    from motion.capture.multiview import load_camera_group
    from motion.capture.take import triangulate_take
    from tests.test_take import _detected_take

    render = shared_data / "render" / "walk"
    cams = ("cam3", "cam4")
    if not all((render / "videos" / f"{c}.mp4").is_file() for c in cams):
        pytest.skip(f"the rendered walk's videos of cam3 + cam4 not found in {render / 'videos'}")
    pytest.importorskip("mediapipe", reason="the graph's pose detector (MediaPipe) is not installed")
    group = load_camera_group(render / "calib.yaml").subset(cams)
    tr = truth(render)
    take = _detected_take(render, cams)[:len(tr)]
    plain, refused = (triangulate_take(group, take, cams, 15.0, 30.0, True, True, other_hand=on) for on in (False, True))

    def right_hand_mm(t):
        return {i: 1000 * np.linalg.norm(r.positions[2] - tr[i, 2]) for i, r in enumerate(t.results) if r.valid[2]}

    before, after = right_hand_mm(plain), right_hand_mm(refused)
    wrong = [i for i in RUN if before.get(i, 0) > 150]
    assert len(wrong) >= 4, before                         # without the refusal the run reaches the stages
    # with it, refused (but 22, where cam4 gives two wrists 0.49 of its torso apart: the run stops there) ...
    assert set(wrong) & set(after) <= {22}, (wrong, after)
    said = [(i, h) for i, r in enumerate(refused.results) for h in range(5) if r.status[h] == OTHER_HAND]
    assert said and all(h == 2 and i in RUN for i, h in said), said        # ... there alone, and said why
    assert PAIR_STATUS[OTHER_HAND] == "on the other hand"
    for i, r in enumerate(refused.results):                # every other hand as it was
        if i not in RUN:
            np.testing.assert_array_equal(r.valid[:3], plain.results[i].valid[:3])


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
