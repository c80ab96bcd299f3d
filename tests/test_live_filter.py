"""The live filter (graphs/live_pose.yaml's spline with live_filter: one_euro): its lag and jitter on a
synthetic signal and on the renders' MediaPipe landmarks against the truth (bench/one_euro.py's
measures), and the node filtering frame by frame as the frames come."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bench.one_euro import clip_inputs, score, spline_output
from bus.graph import load_graph
from bus.harness import feed_edge
from motion.curves.filters import one_euro_filter
from nodes.common import keypoint_frame

ROOT = Path(__file__).resolve().parents[1]
GRAPH = ROOT / "graphs" / "live_pose.yaml"
LIVE = {k: load_graph(GRAPH).nodes["spline"].params[k] for k in ("min_cutoff", "beta", "d_cutoff")}
FRAME_S = 1 / 30


def synthetic(seed=0, n=300):
    """A point swinging 0.3 m at 1.2 Hz and drifting, 30 fps, with 15 mm of noise: (t, noisy, truth)."""
    t = np.arange(n) * FRAME_S
    truth = np.stack([0.3 * np.sin(2 * np.pi * 1.2 * t), 1.0 + 0.1 * t, 0.05 * np.cos(2 * np.pi * 0.5 * t)], 1)[:, None]
    noisy = truth + np.random.default_rng(seed).normal(0, 0.015, truth.shape)
    return t, noisy, truth


def test_the_live_setting_on_a_synthetic_swing_lags_under_two_frames_and_removes_most_jitter():
    t, noisy, truth = synthetic()
    valid = np.ones(noisy.shape[:2], bool)
    out, ok = one_euro_filter(t, noisy, valid, **LIVE)
    s, raw = score(t, out, truth), score(t, noisy, truth)
    assert ok.all()
    assert s["lag_ms"] <= 2 * 1000 * FRAME_S, s
    assert s["jitter"] < 0.5 * raw["jitter"], (s, raw)
    # a filter that did nothing would have no lag and all the jitter; one that smooths hard, much lag
    hard, _ = one_euro_filter(t, noisy, valid, min_cutoff=0.3, beta=0.0)
    assert score(t, hard, truth)["lag_ms"] > 3 * s["lag_ms"]


@pytest.mark.parametrize("clip", ["walk", "dance"])
def test_the_live_setting_on_the_renders_is_as_smooth_as_the_live_spline_with_a_fraction_of_its_lag(shared_data, clip):
    """Chosen on the walk (bench/one_euro.py); the dance held out."""
    times, pts, valid, truth = clip_inputs(clip)
    out, _ = one_euro_filter(times, pts, valid, **LIVE)
    s = score(times, out, truth)
    spline = score(times, spline_output(times, pts, valid), truth, emit_delay_s=0.2)
    raw = score(times, pts, truth)
    assert s["lag_ms"] <= 2.5 * 1000 * FRAME_S, s           # 36 ms walk, 61 ms dance
    assert s["lag_ms"] < 0.4 * spline["lag_ms"], (s, spline)
    assert s["jitter"] <= 1.05 * spline["jitter"], (s, spline)
    assert s["jitter"] < 0.6 * raw["jitter"], (s, raw)
    assert s["error_mm"] <= spline["error_mm"] + 2.0, (s, spline)


def test_the_live_spline_node_with_one_euro_sends_each_frame_as_it_comes_as_the_filter_over_the_take():
    t, noisy, _ = synthetic(n=90)
    names = ["Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot", "left_knee"]
    pts = np.concatenate([noisy + 0.1 * k for k in range(6)], axis=1)
    valid = np.ones((len(t), 6), bool)
    valid[40:43, 1] = False                 # a short loss: the filter holds its state, no value filled
    msgs = [keypoint_frame(names, t[i:i + 1], pts[i:i + 1], valid[i:i + 1]) for i in range(len(t))]
    run = feed_edge(GRAPH, "spline", {"keypoints": msgs})
    assert run.returncode == 0, run.log[-2000:]
    got = run.outputs["keypoints"]
    assert len(got) == len(t)               # one frame out per frame in: none held back
    stamps = np.concatenate([m.stamps for m in got])
    np.testing.assert_array_equal(stamps, t)
    want, _ = one_euro_filter(t, pts, valid, **LIVE)
    got_pos = np.concatenate([m.positions for m in got])
    got_ok = np.concatenate([m.valid for m in got])
    np.testing.assert_array_equal(got_ok, valid)
    np.testing.assert_allclose(got_pos[valid], want[valid], atol=1e-9)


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
