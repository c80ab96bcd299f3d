"""bench/live_truth.py's scoring of a live run against the truth: a pose that trails the render's
truth by two frames scores least against the truth two frames earlier; a looped run's passes are
scored each at its own frames."""
from __future__ import annotations

import numpy as np


def test_a_trailing_pose_scores_least_at_its_lag(shared_data):
    from bench import truth
    from bench.live_truth import lagged_scores

    gt = truth.load_truth(shared_data / "render" / "walk")
    trailing = np.concatenate([gt[:2], gt[:-2]])           # each frame shows the truth 2 frames earlier
    looped = np.concatenate([trailing, trailing])           # two passes of a looped take
    by_lag = lagged_scores(looped, gt)
    assert min(by_lag, key=by_lag.get) == "2" and by_lag["2"] < 1e-6
    assert by_lag["0"] > 10.0      # the walk moves: two frames behind is centimetres off after the offset


def test_a_looped_run_s_passes_are_scored_at_their_own_frames(shared_data, tmp_path):
    from bench import truth
    from bench.live_truth import _Shifted, stage_points

    class Msg:   # a logged KeypointFrame of one frame, as bench.truth.stage_points reads it
        def __init__(self, t, pos):
            self.stamps, self.positions = np.array([t]), pos[None]
            self.names = list(truth.POINTS)
            self.valid = np.ones((1, len(truth.POINTS)), bool)
            self.flags = np.zeros((1, len(truth.POINTS)), np.uint32)

    gt = truth.load_truth(shared_data / "render" / "dance")
    period = len(gt) / truth.FPS
    # pass 2's frame 5 (stamp period + 5/30) is scored at pass 2's row 5, not outside the take
    msgs = [Msg(5 / truth.FPS, gt[5]), Msg(period + 5 / truth.FPS, gt[5])]
    pts = stage_points(msgs, "triangulate", "triangulate/keypoints", {}, len(gt), passes=2)
    assert pts.shape == (2 * len(gt), len(truth.POINTS), 3)
    given = np.flatnonzero(np.isfinite(pts).all(-1).any(-1))
    assert list(given) == [5, len(gt) + 5]
    np.testing.assert_allclose(pts[len(gt) + 5], gt[5])
    assert _Shifted(msgs[1], period).names == msgs[1].names
