"""The live filter (graphs/live_pose.yaml's spline: the lagged spline one frame late, lag_frames 1):
on the renders' MediaPipe landmarks against the truth at the same instant, against the One Euro
filter it replaced (bench/one_euro.py's measures); the One Euro filter's own setting (the node's
defaults) on a synthetic swing; the node sending each frame once the next came."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bench.one_euro import clip_inputs, score
from bus.graph import load_graph
from bus.harness import feed_edge
from motion.curves.filters import one_euro_filter
from motion.curves.splines import fit_lagged
from nodes.common import keypoint_frame
from nodes.spline_fitter import SplineFitter

ROOT = Path(__file__).resolve().parents[1]
GRAPH = ROOT / "graphs" / "live_pose.yaml"
SPLINE = load_graph(GRAPH).nodes["spline"].params
# the One Euro filter's setting (bench/RESULTS.md "Live filter (One Euro)"): the node's defaults
ONE_EURO = {k: SplineFitter.params[k].default for k in ("min_cutoff", "beta", "d_cutoff")}
FRAME_S = 1 / 30


def live_spline(times, pts, valid):
    """The graph's live spline over a take (motion.curves.splines.fit_lagged), NaN where it gives none."""
    n, p, _ = pts.shape
    out, ok = fit_lagged(times, pts.reshape(n, 3 * p), np.repeat(valid, 3, axis=1), 0.0, history_s=0.5,
                         cutoff_hz=SPLINE["cutoff_hz"], lag_frames=SPLINE["lag_frames"], pass_short=SPLINE["pass_short"])
    return np.where(ok, out, np.nan).reshape(n, p, 3)


def synthetic(seed=0, n=300):
    """A point swinging 0.3 m at 1.2 Hz and drifting, 30 fps, with 15 mm of noise: (t, noisy, truth)."""
    t = np.arange(n) * FRAME_S
    truth = np.stack([0.3 * np.sin(2 * np.pi * 1.2 * t), 1.0 + 0.1 * t, 0.05 * np.cos(2 * np.pi * 0.5 * t)], 1)[:, None]
    noisy = truth + np.random.default_rng(seed).normal(0, 0.015, truth.shape)
    return t, noisy, truth


def test_the_one_euro_setting_on_a_synthetic_swing_lags_under_two_frames_and_removes_most_jitter():
    t, noisy, truth = synthetic()
    valid = np.ones(noisy.shape[:2], bool)
    out, ok = one_euro_filter(t, noisy, valid, **ONE_EURO)
    s, raw = score(t, out, truth), score(t, noisy, truth)
    assert ok.all()
    assert s["lag_ms"] <= 2 * 1000 * FRAME_S, s
    assert s["jitter"] < 0.5 * raw["jitter"], (s, raw)
    # a filter that did nothing would have no lag and all the jitter; one that smooths hard, much lag
    hard, _ = one_euro_filter(t, noisy, valid, min_cutoff=0.3, beta=0.0)
    assert score(t, hard, truth)["lag_ms"] > 3 * s["lag_ms"]


@pytest.mark.parametrize("clip", ["walk", "dance"])
def test_the_live_spline_on_the_renders_is_nearer_the_truth_at_the_same_instant_than_the_one_euro(shared_data, clip):
    """Chosen on the walk, the dance held out. The One Euro filter sent each frame at once but trailed
    the truth by 36 ms (walk) and 61 ms (dance) all the same: against the truth at the same instant
    83 and 64 mm where the live spline, one frame late, is 55 and 38 (the landmarks' own: 56 and 39),
    about as smooth (walk 18.4 against 16.4 m/s^2, dance 8.0 against 9.0)."""
    times, pts, valid, truth = clip_inputs(clip)
    out = live_spline(times, pts, valid)
    euro, _ = one_euro_filter(times, pts, valid, **ONE_EURO)
    now, euro_now, raw = (score(times, x, truth, max_lag_s=0.0) for x in (out, euro, pts))
    assert now["error_mm"] < 0.75 * euro_now["error_mm"], (now, euro_now)
    assert now["error_mm"] <= raw["error_mm"] + 1.0, (now, raw)
    assert now["jitter"] <= 1.15 * euro_now["jitter"], (now, euro_now)
    assert now["jitter"] < 0.6 * raw["jitter"], (now, raw)
    assert score(times, out, truth)["lag_ms"] <= 0.5 * 1000 * FRAME_S      # no trailing beyond its frame
    assert np.isfinite(out).all(-1).mean() > 0.93


def test_the_live_spline_node_sends_each_frame_once_the_next_came_as_the_fit_over_the_take():
    t, noisy, _ = synthetic(n=90)
    names = ["Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot", "left_knee"]
    pts = np.concatenate([noisy + 0.1 * k for k in range(6)], axis=1)
    valid = np.ones((len(t), 6), bool)
    valid[40:43, 1] = False                 # a short loss: bridged by the fit
    # the stamps a camera gives: jittered about its period (a lag in seconds of one period would wait
    # for one frame or two); one frame late all the same
    t = t + np.random.default_rng(1).uniform(-0.004, 0.004, len(t))
    msgs = [keypoint_frame(names, t[i:i + 1], pts[i:i + 1], valid[i:i + 1]) for i in range(len(t))]
    run = feed_edge(GRAPH, "spline", {"keypoints": msgs})
    assert run.returncode == 0, run.log[-2000:]
    got = run.outputs["keypoints"]
    assert len(got) == len(t)               # one frame out per frame in, the last at the end
    stamps = np.concatenate([m.stamps for m in got])
    np.testing.assert_array_equal(stamps, t)
    want = live_spline(t, pts, valid)
    got_pos = np.concatenate([m.positions for m in got])
    got_ok = np.concatenate([m.valid for m in got])
    np.testing.assert_array_equal(got_ok, np.isfinite(want).all(-1))
    # the loss bridged once the frame after it came (never extrapolated): frame 42, not 40 and 41
    assert [tuple(x) for x in np.argwhere(~got_ok)] == [(40, 1), (41, 1)]
    np.testing.assert_allclose(got_pos[got_ok], want[got_ok], atol=1e-9)
    # a fit needs 5 frames (frame 3's comes with frame 4): the first 3 leave as they came (pass_short)
    np.testing.assert_allclose(got_pos[:3], pts[:3], atol=1e-6)
    assert np.abs(got_pos[3] - pts[3]).max() > 1e-4
    # each frame fitted with the next one: not the fit that ends at its own frame
    alone = fit_lagged(t, pts.reshape(len(t), -1), np.repeat(valid, 3, axis=1), 0.0, history_s=0.5,
                       cutoff_hz=SPLINE["cutoff_hz"])[0].reshape(pts.shape)
    assert np.nanmax(np.abs(alone - want)[:-1]) > 1e-3


def test_a_stamp_that_goes_back_is_logged_and_counted_not_fatal():
    t, noisy, _ = synthetic(n=10)
    names = ["Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot"]
    pts = np.repeat(noisy, 5, axis=1)
    msgs = [keypoint_frame(names, t[i:i + 1], pts[i:i + 1], np.ones((1, 5), bool)) for i in range(10)]
    msgs.insert(5, keypoint_frame(names, t[2:3], pts[2:3], np.ones((1, 5), bool)))
    run = feed_edge(GRAPH, "spline", {"keypoints": msgs})
    assert run.returncode == 0, run.log[-2000:]
    assert len(run.outputs["keypoints"]) == 10
    assert "does not follow" in run.log
