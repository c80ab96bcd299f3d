"""The transport in real processes: the per-edge harness, bad input, delivery modes, tcp + CURVE."""
from __future__ import annotations

import re

import numpy as np
import pytest
import zmq

from bus.harness import GraphProcess, feed_edge
from bus.record import log_summary, read_log
from bus.transport import LATEST, CurveKeys, Subscription
from motion.formats.tables import format_positions_csv
from msgs import EffectorFrame, JointFrame, decode, encode, topic_frame
from nodes.common import effector_frame
from tests.conftest import free_base_port

N_FRAMES = 240


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """A small synthetic positions CSV: times, positions, its path."""
    d = tmp_path_factory.mktemp("clip")
    t = np.arange(N_FRAMES) / 60.0
    pos = np.cumsum(np.random.default_rng(7).normal(scale=0.01, size=(N_FRAMES, 5, 3)), axis=0)
    pos[10, 2] = np.nan  # a missing effector travels as NaN
    (d / "walk.csv").write_text(format_positions_csv(t, pos))
    return t, pos, d / "walk.csv"


def chain_graph(tmp_path, csv, extra: str = "", source_params: str = "block: 1") -> str:
    p = tmp_path / "graph.yaml"
    p.write_text(f"""\
{extra}nodes:
  - id: src
    type: positions_source
    params: {{path: {csv}, {source_params}}}
    outputs: {{effectors: EffectorFrame}}
  - id: smooth
    type: smoother
    params: {{method: none}}
    inputs: {{effectors: src/effectors}}
    outputs: {{effectors: EffectorFrame}}
""")
    return str(p)


def frames_of(t, pos, n):
    valid = np.isfinite(pos).all(axis=2)
    return [effector_frame(t[i:i + 1], pos[i:i + 1], valid[i:i + 1], source="walk.csv") for i in range(n)]


# ---- the per-edge harness ------------------------------------------------------------------------

def test_feed_edge_runs_one_node_of_a_graph_in_a_real_process(tmp_path, clip):
    t, pos, csv = clip
    run = feed_edge(chain_graph(tmp_path, csv), "smooth", {"effectors": frames_of(t, pos, 30)})
    assert run.returncode == 0, run.log
    out = run.outputs["effectors"]
    assert [m.seq for m in out] == list(range(30))
    got = np.concatenate([m.positions for m in out])
    np.testing.assert_array_equal(got, pos[:30])  # NaN where missing, bit for bit elsewhere
    assert not out[0].valid[0].all() or not out[10].valid[0, 2]
    assert run.eos["effectors"].last_seq == 29
    st = run.input_stats("effectors")
    assert st["received"] == 30 and st["missing"] == 0 and st["eos"]
    assert "done: in effectors (src/effectors): received 30" in run.log


def test_feed_edge_reports_a_node_that_cannot_start(tmp_path, clip):
    t, pos, csv = clip
    run = feed_edge(chain_graph(tmp_path, csv), "smooth", {"effectors": frames_of(t, pos, 3)},
                    params={"live": True, "method": "butterworth"})
    assert run.returncode == 1
    assert "looks at future samples" in run.log
    with pytest.raises(KeyError, match="no input"):
        feed_edge(chain_graph(tmp_path, csv), "smooth", {"position": []})


def test_feed_edge_keeps_given_seq_to_test_gaps(tmp_path, clip):
    t, pos, csv = clip
    msgs = frames_of(t, pos, 5)
    for m, s in zip(msgs, (0, 1, 4, 5, 9)):
        m.seq = s
    run = feed_edge(chain_graph(tmp_path, csv), "smooth", {"effectors": msgs}, renumber=False)
    st = run.input_stats("effectors")
    assert (st["received"], st["gaps"], st["missing"]) == (5, 2, 5)
    assert "2 message(s) missing before seq 4" in run.log


# ---- ten thousand malformed messages -------------------------------------------------------------

def malformed(topic: str, good: EffectorFrame, n: int, seed: int = 3) -> list[list[bytes]]:
    """n bad frame lists of every kind, cycled: random bytes, wrong dtype, wrong shape, truncated,
    wrong fingerprint, wrong type, bad bool, too few frames."""
    rng = np.random.default_rng(seed)
    tf = topic_frame(topic)
    ok = [bytes(memoryview(f)) for f in encode(good, topic)]
    prefix, body = ok[1][:20], ok[1][20:]
    joint = JointFrame(stamps=np.zeros(1), values=np.zeros((1, 15)), valid=np.ones((1, 15), bool),
                       flags=np.zeros((1, 15), np.uint8))
    kinds = [
        lambda: [tf, rng.bytes(int(rng.integers(0, 200)))],
        lambda: [tf] + [rng.bytes(int(rng.integers(0, 64))) for _ in range(int(rng.integers(2, 6)))],
        lambda: [tf, prefix + body.replace(b'"float64",[1,5,3]', b'"float32",[1,5,3]'), ok[2]],
        lambda: [tf, prefix + body.replace(b"[1,5,3]", b"[1,5,4]"), ok[2]],
        lambda: [tf, ok[1], ok[2][:int(rng.integers(0, len(ok[2])))]],
        lambda: [tf, prefix + re.sub(rb'"fp":"[0-9a-f]+"', b'"fp":"00000000deadbeef"', body), ok[2]],
        lambda: [tf] + [bytes(memoryview(f)) for f in encode(joint, topic)][1:],
        lambda: [tf, ok[1], ok[2][:128] + b"\x07" * 5 + ok[2][133:]],  # valid: 8 + 120 bytes in
        lambda: [tf, ok[1]],
    ]
    return [kinds[i % len(kinds)]() for i in range(n)]


def test_ten_thousand_malformed_messages_are_counted_and_survived(tmp_path, clip):
    t, pos, csv = clip
    good = frames_of(t, pos, 50)
    bad = malformed("src/effectors", good[0], 10_000)
    run = feed_edge(chain_graph(tmp_path, csv), "smooth", {"effectors": good},
                    raw_feed=[("effectors", fr) for fr in bad], timeout_s=120)
    assert run.returncode == 0, run.log[-3000:]
    st = run.input_stats("effectors")
    assert st["malformed"] == 10_000
    assert st["received"] == 50 and st["missing"] == 0
    out = run.outputs["effectors"]
    assert len(out) == 50
    np.testing.assert_array_equal(np.concatenate([m.positions for m in out]), pos[:50])
    assert "malformed message #1 on input effectors" in run.log
    assert "malformed message #10000 on input effectors" in run.log
    assert "received 50, malformed 10000" in run.log
    for what in ("dtype float32 is not float64", "expected shape", "fingerprint", "expected EffectorFrame, got "
                 "JointFrame", "bool array holds", "magic"):
        assert what in run.log, what


# ---- graphs: first message, delivery modes, tcp --------------------------------------------------

def test_the_first_message_of_a_fresh_graph_arrives(tmp_path, clip):
    """No slow-joiner loss: the source publishes at once, and still seq 0 reaches every consumer."""
    t, pos, csv = clip
    log = tmp_path / "run.mcap"
    graph = chain_graph(tmp_path, csv, source_params="block: 60")
    with GraphProcess(graph, "--record", str(log), "--no-progress", home=tmp_path / "home") as g:
        assert g.wait(120) == 0, g.output()
        out = g.output()
    firsts = {}
    for lm in read_log(str(log)):
        firsts.setdefault(lm.topic, lm.msg.seq)
    assert firsts == {"src/effectors": 0, "smooth/effectors": 0}
    s = log_summary(str(log))["topics"]
    assert s["src/effectors"]["count"] == s["smooth/effectors"]["count"] == N_FRAMES // 60
    assert "done: in effectors (src/effectors): received 4; out smooth/effectors: sent 4" in out
    assert "no drops, no gaps" in out


@pytest.fixture(scope="module")
def modes_run(tmp_path_factory):
    """One graph, both modes: src -> fast -> fast2 (reliable) and src -> slow (latest, 5 ms/msg)."""
    d = tmp_path_factory.mktemp("modes")
    n = 3000
    t = np.arange(n) / 60.0
    (d / "long.csv").write_text(format_positions_csv(t, np.random.default_rng(2).normal(size=(n, 5, 3))))
    (d / "graph.yaml").write_text(f"""\
nodes:
  - id: src
    type: positions_source
    params: {{path: {d / 'long.csv'}, block: 1}}
    outputs: {{effectors: EffectorFrame}}
  - id: fast
    type: relay
    inputs: {{in: src/effectors}}
    outputs: {{out: EffectorFrame}}
  - id: fast2
    type: relay
    inputs: {{in: fast/out}}
    outputs: {{out: EffectorFrame}}
  - id: slow
    type: relay
    params: {{delay_s: 0.005}}
    inputs:
      in: {{source: src/effectors, mode: latest, queue: 2}}
    outputs: {{out: EffectorFrame}}
""")
    log = d / "modes.mcap"
    with GraphProcess(d / "graph.yaml", "--record", str(log), "--topics", "src/effectors,fast2/out",
                      "--no-progress", home=d / "home") as g:
        status = g.wait(180)
        out = g.output()
    return n, status, out, log_summary(str(log))


def test_reliable_mode_loses_nothing_at_full_speed(modes_run):
    n, status, out, summary = modes_run
    assert status == 0, out
    for topic in ("src/effectors", "fast2/out"):
        t = summary["topics"][topic]
        assert (t["count"], t["gaps"], t["missing"], t["eos"]) == (n, 0, 0, 1), topic
    assert f"[fast2] INFO done: in in (fast/out): received {n}; out fast2/out: sent {n}" in out


def test_latest_mode_drops_the_oldest_and_counts_every_drop(modes_run):
    n, status, out, _ = modes_run
    m = re.search(r"\[slow\] INFO done: in in \(src/effectors\): received (\d+)(?:, missing (\d+))?"
                  r"(?:, dropped (\d+))?", out)
    assert m, out
    received, missing, dropped = (int(x or 0) for x in m.groups())
    assert received < n and missing + dropped > 0
    assert received + missing + dropped == n  # every message is accounted for
    assert re.search(rf"slow\.in \(src/effectors\): received {received}, .*(missing|dropped)", out)  # summary
    assert "fast.in" not in out and "fast2.in" not in out  # reliable consumers: nothing to report


def test_tcp_with_curve_end_to_end_and_no_plaintext_listener(tmp_path, clip):
    t, pos, csv = clip
    base = free_base_port(6)
    graph = chain_graph(tmp_path, csv, extra=f"transport: tcp\nbase_port: {base}\n", source_params="block: 1, speed: 1.0")
    log = tmp_path / "tcp.mcap"
    ctx = zmq.Context()
    try:
        with GraphProcess(graph, "--record", str(log), "--no-progress", home=tmp_path / "home") as g:
            info = g.wait_announced()
            assert info["transport"] == "tcp" and info["topics"]["src/effectors"]["latest"] == f"tcp://127.0.0.1:{base + 1}"
            keys = CurveKeys.load_or_create(str(tmp_path / ".keys"))
            trusted = Subscription(ctx, "t", "src/effectors", f"tcp://127.0.0.1:{base + 1}", LATEST, 50, keys)
            plain = ctx.socket(zmq.SUB)
            plain.connect(f"tcp://127.0.0.1:{base + 1}")
            plain.setsockopt(zmq.SUBSCRIBE, b"")
            got = []
            while len(got) < 5:
                assert trusted.socket.poll(30_000), g.output()
                got += [decode(f, EffectorFrame, "src/effectors") for f in trusted.recv_ready()]
            assert plain.poll(300) == 0  # no CURVE handshake, no data
            trusted.close()  # (a latest subscriber that stays would hold the source up to 10 s at its end)
            plain.close(linger=0)
            assert g.wait(120) == 0, g.output()
            out = g.output()
        s = log_summary(str(log))["topics"]
        assert s["src/effectors"]["count"] == s["smooth/effectors"]["count"] == N_FRAMES
        assert "no drops, no gaps" in out
        np.testing.assert_array_equal(got[0].positions, pos[got[0].seq:got[0].seq + 1])
    finally:
        ctx.destroy(linger=0)


def test_a_node_that_fails_setup_ends_its_consumers_streams(tmp_path, clip):
    """smooth cannot start (a non-causal method live): its consumer still finishes, nothing hangs,
    the run fails, and a configuration error is not respawned over and over."""
    t, pos, csv = clip
    graph = chain_graph(tmp_path, csv)
    text = open(graph).read().replace("params: {method: none}", "params: {method: butterworth, live: true}")
    text += """\
  - id: sink
    type: relay
    inputs: {in: smooth/effectors}
    outputs: {out: EffectorFrame}
"""
    open(graph, "w").write(text)
    with GraphProcess(graph, "--no-progress", home=tmp_path / "home") as g:
        status = g.wait(120)
        out = g.output()
    assert status == 1, out
    assert "[smooth] ERROR setup failed: ValueError: method 'butterworth' looks at future samples" in out
    assert "[supervisor] smooth ended with status 1; not respawned" in out
    assert "respawning smooth" not in out
    assert "[sink] INFO done: in in (smooth/effectors): received 0" in out


def test_a_publisher_waits_out_a_port_held_for_a_moment_and_names_one_that_stays_taken():
    """A tcp port can be held briefly by someone else's outgoing connection when a node binds it
    (CI once lost a run to that): the bind waits for it; a port that stays taken is named."""
    import socket
    import threading

    import zmq

    from bus.transport import bind_with_retry

    port = free_base_port(1)
    holder = socket.socket()
    holder.bind(("127.0.0.1", port))
    holder.listen()
    threading.Timer(0.5, holder.close).start()
    ctx = zmq.Context.instance()
    s = ctx.socket(zmq.XPUB)
    try:
        bind_with_retry(s, f"tcp://127.0.0.1:{port}")      # free after 0.5 s: bound
        t = ctx.socket(zmq.XPUB)
        with pytest.raises(zmq.ZMQError, match=f"cannot bind tcp://127.0.0.1:{port}"):
            bind_with_retry(t, f"tcp://127.0.0.1:{port}", wait_s=0.3)   # ours now: stays taken
        t.close(linger=0)
    finally:
        s.close(linger=0)


def test_the_graph_check_notes_tcp_ports_in_the_ephemeral_range(tmp_path):
    from bus.graph import ephemeral_port_range, load_graph, ports_in_ephemeral_range

    low, high = ephemeral_port_range()
    csv = tmp_path / "in.csv"
    csv.write_text("")
    inside = load_graph(str(chain_graph(tmp_path, csv, extra=f"transport: tcp\nbase_port: {low + 100}\n")))
    assert ports_in_ephemeral_range(inside) and all(low <= p <= high for p in ports_in_ephemeral_range(inside))
    below = load_graph(str(chain_graph(tmp_path, csv, extra=f"transport: tcp\nbase_port: {low - 1000}\n")))
    assert ports_in_ephemeral_range(below) == []
