"""Where live latency goes (issue #28): the message timing traces (bus.trace), the per-stage breakdown,
a latest input taking the newest message, the outlier stage's causal setting and graphs/live_fast.yaml.
No assertion here is on wall-clock durations: only on the order of events and on counts."""
from __future__ import annotations

import time

import numpy as np
import pytest
import zmq

from bus.graph import load_graph
from bus.harness import run_isolated
from bus.trace import TRACE_ENV, Trace, read_trace, stage_breakdown
from bus.transport import LATEST, Publisher, Subscription, topic_frame
from msgs import EffectorFrame, Flag
from tests.conftest import ROOT, clip_tracks


# ---- the trace and its breakdown --------------------------------------------------------------
def _write(folder, node, events):
    tr = Trace(str(folder), node)
    for e in events:
        tr._add(e)
    tr.close()


def test_the_breakdown_splits_each_frame_into_queue_handling_and_hold(tmp_path):
    """A source, a stage that publishes each frame as it handles it, and one that holds each frame
    until the next has come (as the outlier stage's settle): the figures are those of the events."""
    grab = lambda s: 100.0 + s   # noqa: E731  (the capture clock: origin 100, speed 1)
    n = 10
    src, det, hold = [], [], []
    for k in range(n):
        s = k / 30
        src.append(["out", "left", [s], grab(s) + 0.002])
        det.append(["in", "image", [s], grab(s) + 0.010, grab(s) + 0.012, grab(s) + 0.032, False])
        det.append(["out", "keypoints", [s], grab(s) + 0.030])
        hold.append(["in", "keypoints", [s], grab(s) + 0.040, grab(s) + 0.041, grab(s) + 0.043, False])
        if k:   # the previous frame leaves while this one is handled
            hold.append(["out", "keypoints", [(k - 1) / 30], grab(s) + 0.042])
    det.append(["in", "image", [n / 30], grab(n / 30), grab(n / 30), grab(n / 30), True])   # a stale one: not timed
    _write(tmp_path, "capture", src)
    _write(tmp_path, "pose", det)
    _write(tmp_path, "outliers", hold)
    nodes = read_trace(tmp_path)
    stages = [{"name": "capture/left", "node": "capture", "input": None, "output": "left", "after": []},
              {"node": "pose", "input": "*", "output": "keypoints", "after": ["capture/left"]},
              {"node": "outliers", "input": "*", "output": "keypoints", "after": ["pose"]}]
    rows = {r["stage"]: r for r in stage_breakdown(nodes, stages, grab)}
    assert all(r["frames"] == n - 1 for r in rows.values())     # the last frame never left the holding stage
    assert rows["capture/left"]["queue_ms"][0] == pytest.approx(2.0)
    assert rows["pose"]["queue_ms"][0] == pytest.approx(10.0)          # 0.012 started less 0.002 published
    assert rows["pose"]["handle_ms"][0] == pytest.approx(18.0)         # to its publish at 0.030
    assert rows["pose"]["hold_ms"][0] == pytest.approx(0.0)
    assert rows["outliers"]["queue_ms"][0] == pytest.approx(11.0)      # 0.041 less 0.030
    assert rows["outliers"]["handle_ms"][0] == pytest.approx(2.0)      # its own message: 0.041 to 0.043
    # published at the next frame's 0.042, 1/30 s later: held that long less its own handling's end
    assert rows["outliers"]["hold_ms"][0] == pytest.approx(1000 / 30 - 1.0)
    assert rows["outliers"]["glass_to_out_ms"][0] == pytest.approx(1000 / 30 + 42.0)
    # only the frames grabbed from `since` on
    later = stage_breakdown(nodes, stages, grab, since=grab(5 / 30))
    assert later[-1]["frames"] == 4


def test_a_trace_is_off_without_its_folder_and_skips_broken_lines(tmp_path, monkeypatch):
    monkeypatch.delenv(TRACE_ENV, raising=False)
    tr = Trace.from_env("x")
    assert not tr.on
    tr.published("out", type("M", (), {"stamp": 0.5})())   # a no-op
    assert Trace.stamps_of(type("M", (), {"stamp": 0.5})()) == [0.5]
    _write(tmp_path, "n", [["out", "o", [0.5], 1.0]])
    with open(tmp_path / "n.jsonl", "a") as f:
        f.write('["out", "o", [0.6')      # a node killed mid-line
    assert read_trace(tmp_path)["n"]["out"]["o"] == [((0.5,), 1.0)]


# ---- a node traced in its own process; the outlier stage's settle ----------------------------
def _effector_feed(tracks, n, spike_at):
    pos = tracks.positions[:n].copy()
    pos[spike_at, 2] += (0.0, 0.4, 0.0)           # the right hand 40 cm off in one frame
    return [("tri/effectors", EffectorFrame(seq=i, stamp=i / 30, stamps=np.array([i / 30]), positions=pos[i:i + 1],
                                            valid=np.ones((1, 5), bool), confidence=np.ones((1, 5), np.float32),
                                            flags=np.zeros((1, 5), np.uint8), scale=1.0, source="mocap"))
            for i in range(n)]


def _run_traced(tmp_path, monkeypatch, name, params, feed):
    folder = tmp_path / name
    monkeypatch.setenv(TRACE_ENV, str(folder))
    out = run_isolated("outlier_filter", "outliers", params, feed, {"effectors": "tri/effectors"}, timeout_s=120)
    assert out.returncode == 0, out.log
    return out, read_trace(folder)["outliers"]


def test_the_causal_outlier_stage_publishes_each_frame_while_handling_it(shared_data, tmp_path, monkeypatch):
    """settle 0, stride 1: every frame leaves during its own message's handling (the trace's order of
    events) and a one-frame spike at the newest end is still caught; the default settle publishes each
    frame while a later one is handled."""
    tracks = clip_tracks(sorted((shared_data / "mocap").glob("*.bvh"))[0])
    n, spike = 60, 45
    feed = _effector_feed(tracks, n, spike)
    out, tr = _run_traced(tmp_path, monkeypatch, "causal",
                          {"live": True, "max_burst": 2, "stride": 1, "settle": 0, "window_s": 0.5}, feed)
    flags = np.concatenate([m.flags for m in out.outputs["effectors"]])
    assert len(flags) == n and flags[spike, 2] == Flag.OUTLIER
    assert (flags == Flag.OUTLIER).sum() <= 3
    handled = {st[0]: (t0, t1) for st, _, t0, t1, skipped in tr["in"]["effectors"] if not skipped}
    published = {st[0]: t for st, t in tr["out"]["effectors"]}
    assert len(handled) == len(published) == n
    assert all(handled[s][0] <= published[s] <= handled[s][1] for s in published)

    _, tr = _run_traced(tmp_path, monkeypatch, "settled", {"live": True, "max_burst": 2, "stride": 2}, feed)
    handled = {st[0]: (t0, t1) for st, _, t0, t1, skipped in tr["in"]["effectors"] if not skipped}
    published = {st[0]: t for st, t in tr["out"]["effectors"]}
    assert all(published[s] > handled[s][1] for s in published)      # every frame waited for later ones


def test_an_outlier_settle_below_minus_one_is_refused():
    out = run_isolated("outlier_filter", "outliers", {"live": True, "settle": -2}, [], {"effectors": "tri/effectors"},
                       timeout_s=60)
    assert out.returncode == 1 and "settle must be -1" in out.log


# ---- a latest input takes the newest message -------------------------------------------------
def test_a_latest_input_of_queue_one_gets_the_newest_of_a_burst(tmp_path):
    """Ten messages sent while the subscriber is busy: it then finds the tenth waiting, not one of the
    first few (its socket used to hold one message, the publisher's pipe four more, and the newer
    ones were dropped at the publisher)."""
    ctx = zmq.Context()
    topic = "capture/left"
    pub = Publisher(ctx, f"ipc://{tmp_path}/p.r", f"ipc://{tmp_path}/p.l")
    sub = Subscription(ctx, "image", topic, f"ipc://{tmp_path}/p.l", LATEST, queue=1)
    try:
        assert not pub.wait_for({(topic, LATEST): 1}, 10.0)
        for i in range(10):   # image-sized messages, at a camera's pace (a burst fills the publisher's pipe)
            pub.send(topic, [topic_frame(topic), bytes([i]) * 200_000])
            time.sleep(0.03)
        got = []
        for _ in range(200):       # until the tenth has come (or 2 s: the assertion then says what did)
            got += [bytes(f[1])[0] for f in sub.recv_ready()]
            if got and got[-1] == 9:
                break
            time.sleep(0.01)
        assert got and got[-1] == 9, got
        assert sub.stats.dropped + len(got) == 10 and len(got) < 10
    finally:
        sub.close()
        for s in pub.sockets.values():
            s.close(linger=0)
        ctx.term()


# ---- graphs/live_fast.yaml --------------------------------------------------------------------
def test_the_fast_graph_is_the_live_graph_with_no_stage_holding_a_frame():
    fast = load_graph(ROOT / "graphs" / "live_fast.yaml")
    live = load_graph(ROOT / "graphs" / "live_pose.yaml")
    assert set(fast.nodes) == set(live.nodes)
    for nid, n in fast.nodes.items():
        assert n.type == live.nodes[nid].type
        assert {k: (i.source_node, i.source_output, i.mode) for k, i in n.inputs.items()} == \
               {k: (i.source_node, i.source_output, i.mode) for k, i in live.nodes[nid].inputs.items()}, nid
    p = {nid: n.params for nid, n in fast.nodes.items()}
    assert p["outliers"]["settle"] == 0 and p["outliers"]["stride"] == 1
    assert p["spline"]["live_filter"] == "spline" and p["spline"]["lag_s"] == 0 and p["spline"]["lag_frames"] == 0
    assert p["limits"]["lag_s"] == 0 and p["limits"]["nearest"] is True     # a rejected limb at its nearest pose
    assert "joint_centres" not in p["scaler"]           # the centres (auto) as every graph: the knees nearer
    for nid in ("ik", "lengths", "scaler", "spline", "limits"):   # the rest as the live graph
        for k, v in live.nodes[nid].params.items():
            if k not in ("lag_s", "lag_frames", "cutoff_hz"):
                assert p[nid].get(k) == v, (nid, k)
    # every input live_pose bounds at 0.25 s is bounded at 0.1 s; the others (the renderer's) as there
    lags = {(nid, k): (i.max_lag_s, live.nodes[nid].inputs[k].max_lag_s)
            for nid, n in fast.nodes.items() for k, i in n.inputs.items()}
    assert {v for v in lags.values()} == {(0.1, 0.25), (None, None)}
    assert lags[("triangulate", "left")] == lags[("limits", "body")] == (0.1, 0.25)


def test_the_breakdown_follows_the_fast_graph_from_the_cameras_to_the_vmc_sender():
    from bench.live_delay import vmc_chain

    chain = vmc_chain(ROOT / "graphs" / "live_fast.yaml")
    names = [s["name"] for s in chain]
    assert names[-1] == "vmc" and names.index("capture/left") < names.index("pose_left") < names.index("triangulate")
    assert [s["name"] for s in chain[-7:]] == ["outliers", "scaler", "lengths", "spline", "ik", "limits", "vmc"]
    assert next(s for s in chain if s["name"] == "triangulate")["after"] == ["pose_left", "pose_right"]
