"""Run one node in a real process, fed from here: per-edge tests and single-node replay.

`feed_edge` is the helper for per-edge integration tests: it takes a node of a graph file (its
type, parameters and input topics from the graph), starts it alone in a real process
(`python -m bus.run`, exactly as the supervisor would), plays the given messages into its
inputs over the real transport, and returns everything the node published until its
end-of-stream, with its log, exit status and final input/output statistics:

    from bus.harness import feed_edge
    from nodes.common import effector_frame

    def test_outlier_filter_edge(tmp_path):
        frames = [effector_frame([i / 60], positions[i:i + 1], valid[i:i + 1]) for i in range(10)]
        run = feed_edge(ROOT / "graphs" / "positions.yaml", "outliers", {"effectors": frames},
                        params={...})                          # overrides of the graph's params
        assert run.returncode == 0, run.log
        out = run.outputs["effectors"]                         # list of messages, in order
        assert run.input_stats("effectors")["received"] == 10  # also missing, malformed, eos

For a whole graph in a subprocess (fault tests, tools), `GraphProcess` below runs launch.py in
its own MOCAP_HOME and gives its announced run (run dir, pids) and the nodes' seq counters.

Messages are given per input name ({input: [msg, ...]}, sent input after input) or as one
interleaved list [(input, msg), ...]; their seq is renumbered per input from 0 (renumber=False
keeps yours, e.g. to test gap handling), and end-of-stream follows on every input. `raw_feed`
[(input, frames)] sends hand-made (possibly malformed) wire frames first. A node that fails in
setup comes back with its non-zero `returncode` and its `log`, not an exception.

`run_isolated` is the same by node type and topics (no graph needed); `replay_node` feeds a node
its inputs logged in an MCAP file and compares its outputs with the logged ones, field by field.
"""
from __future__ import annotations

import copy
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zmq

from msgs import EndOfStream, Message, decode, encode
from msgs.schema import ArrayField

from .graph import Graph, load_graph, node_class, node_target
from .run import node_command
from .transport import RELIABLE, Publisher, Subscription

ROOT = Path(__file__).resolve().parents[1]


@dataclass
class IsolatedRun:
    outputs: dict                 # output name -> list of Message (end-of-stream excluded)
    returncode: int | None        # None: still running at the timeout (then killed)
    log: str                      # the node's stdout and stderr
    eos: dict = field(default_factory=dict)    # output name -> EndOfStream received
    stats: dict = field(default_factory=dict)  # the node's last report: inputs (received, missing,
    #                                            malformed, ...), outputs (sent), errors

    def input_stats(self, name: str) -> dict:
        return self.stats.get("inputs", {}).get(name, {})


def run_isolated(node_type: str, node_id: str, params: dict, feed: list[tuple[str, Message]],
                 input_topics: dict[str, str], speed: float = 0.0, log_times_ns: list[int] | None = None,
                 timeout_s: float = 120.0, send_eos: bool = True, raw_feed: list[tuple[str, list]] | None = None,
                 types=None) -> IsolatedRun:
    """Feed `feed` [(topic, msg)] to a node whose inputs are `input_topics` {input: topic}.

    `raw_feed` [(topic, frames)] sends pre-encoded (possibly malformed) frames first. With
    `speed` > 0 and `log_times_ns` (one per feed message) the feed keeps its logged timing.
    `types`: a node type registry instead of the registered ones (bus.graph).
    """
    cls = node_class(node_type, types)
    out_names = list(cls.output_types({"id": node_id, "params": params}))
    run_dir = tempfile.mkdtemp(prefix="mocap-h-", dir="/tmp")
    ctx = zmq.Context()
    pubs: dict[str, Publisher] = {}
    proc = None
    logf = None
    reports: list[dict] = []
    try:
        for topic in set(input_topics.values()):
            up = topic.split("/")[0]
            if up not in pubs:
                pubs[up] = Publisher(ctx, f"ipc://{run_dir}/{up}.r", f"ipc://{run_dir}/{up}.l")
        # hwm 0 = unbounded: the collector must never push back on the node it watches
        collectors = {o: Subscription(ctx, o, f"{node_id}/{o}", f"ipc://{run_dir}/{node_id}.r", RELIABLE, hwm=0)
                      for o in out_names}
        control = ctx.socket(zmq.PULL)
        control.bind(f"ipc://{run_dir}/control")
        spec = {"id": node_id, "type": node_type, "class": node_target(node_type, types), "params": params,
                "inputs": {i: {"topic": t, "endpoint": f"ipc://{run_dir}/{t.split('/')[0]}.r", "mode": RELIABLE,
                               "queue": 2} for i, t in input_topics.items()},
                "outputs": {o: {"topic": f"{node_id}/{o}", "expect": {RELIABLE: 1}} for o in out_names},
                "endpoints": {k: f"ipc://{run_dir}/{node_id}.{m}" for k, m in
                              (("reliable", "r"), ("latest", "l"), ("bind_reliable", "r"), ("bind_latest", "l"))},
                "control": f"ipc://{run_dir}/control", "supervisor_pid": os.getpid()}
        spec_path = Path(run_dir) / "spec.json"
        spec_path.write_text(json.dumps(spec))
        argv, env = node_command(str(spec_path))
        logf = open(Path(run_dir) / "node.log", "w+b")
        proc = subprocess.Popen(argv, stdout=logf,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env, start_new_session=True)
        deadline = time.monotonic() + timeout_s

        def reports_in() -> None:
            while True:
                try:
                    reports.append(json.loads(control.recv(zmq.NOBLOCK)))
                except zmq.Again:
                    return
                except ValueError:
                    pass

        def last_stats() -> dict:
            reports_in()
            st = [r for r in reports if r.get("event") in ("stats", "done")]
            return st[-1] if st else {}

        for up, pub in pubs.items():
            want = {(t, RELIABLE): list(input_topics.values()).count(t)
                    for t in set(input_topics.values()) if t.split("/")[0] == up}
            short = pub.wait_for(want, max(deadline - time.monotonic(), 0.1), lambda: proc.poll() is not None)
            if short:
                if proc.poll() is not None:  # it ended before subscribing (bad params, setup failed)
                    return IsolatedRun({o: [] for o in out_names}, proc.returncode, _read(logf), {}, last_stats())
                raise RuntimeError(f"{node_id} never subscribed to {short}: {_read(logf)}")
        outputs = {o: [] for o in out_names}
        eos: dict = {}
        poller = zmq.Poller()
        for c in collectors.values():
            poller.register(c.socket, zmq.POLLIN)
        by_sock = {c.socket: c for c in collectors.values()}

        def drain(wait_ms: int) -> None:
            for sock, _ in poller.poll(wait_ms):
                c = by_sock[sock]
                for frames in c.recv_ready(limit=1000):
                    m = decode(frames, None, c.topic)
                    if isinstance(m, EndOfStream):
                        eos[c.name] = m
                        c.unsubscribe()
                    else:
                        outputs[c.name].append(_own(m))

        seqs: dict[str, int] = {}
        t0 = time.monotonic()
        for topic, frames in raw_feed or []:
            pubs[topic.split("/")[0]].send(topic, frames)
            drain(0)
        for k, (topic, msg) in enumerate(feed):
            if speed > 0 and log_times_ns:
                target = t0 + (log_times_ns[k] - log_times_ns[0]) / 1e9 / speed
                while time.monotonic() < target:
                    drain(int(max(0, min(10, (target - time.monotonic()) * 1000))))
            pubs[topic.split("/")[0]].send(topic, encode(msg, topic))
            seqs[topic] = msg.seq
            drain(0)
        if send_eos:
            for topic in set(input_topics.values()):
                if not any(t == topic and isinstance(m, EndOfStream) for t, m in feed):
                    last = seqs.get(topic, -1)
                    pubs[topic.split("/")[0]].send_final(topic, encode(EndOfStream(seq=last + 1, last_seq=last),
                                                                       topic))
        while len(eos) < len(out_names) and time.monotonic() < deadline:
            drain(100)
            if proc.poll() is not None:
                drain(200)
                break
        rc = None
        try:
            rc = proc.wait(timeout=max(1.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
        time.sleep(0.01)
        return IsolatedRun(outputs, rc, _read(logf), eos, last_stats())
    finally:
        if proc is not None and proc.poll() is None:
            os.killpg(proc.pid, 9)
            proc.wait()
        if logf is not None:
            logf.close()
        for p in pubs.values():
            p.close(linger_ms=0)
        ctx.destroy(linger=0)
        shutil.rmtree(run_dir, ignore_errors=True)


def feed_edge(graph_path, node_id: str, messages, params: dict | None = None, renumber: bool = True,
              raw_feed: list[tuple[str, list]] | None = None, timeout_s: float = 60.0) -> IsolatedRun:
    """Run node `node_id` of the graph file alone and feed its inputs (see the module docstring).

    messages: {input name: [Message, ...]} or [(input name, Message), ...].
    params: overrides of the node's graph parameters. raw_feed: [(input name, frames)] first.
    """
    g = graph_path if isinstance(graph_path, Graph) else load_graph(graph_path)
    if node_id not in g.nodes:
        raise KeyError(f"no node {node_id!r} in {g.path} (nodes: {list(g.nodes)})")
    n = g.nodes[node_id]
    topics = {i: s.topic for i, s in n.inputs.items()}
    pairs = [(i, m) for i, ms in messages.items() for m in ms] if isinstance(messages, dict) else list(messages)
    named = (set(messages) if isinstance(messages, dict) else {i for i, _ in pairs}) | {i for i, _ in raw_feed or []}
    unknown = sorted(named - set(topics))
    if unknown:
        raise KeyError(f"node {node_id!r} has no input(s) {unknown} (inputs: {sorted(topics)})")
    next_seq: dict[str, int] = {}
    feed = []
    for i, m in pairs:
        if renumber:
            m = copy.copy(m)
            m.seq = next_seq.get(i, 0)
            next_seq[i] = m.seq + 1
        feed.append((topics[i], m))
    merged = {**n.params, **(params or {})}
    return run_isolated(n.type, node_id, merged, feed, topics, timeout_s=timeout_s,
                        raw_feed=[(topics[i], fr) for i, fr in raw_feed or []], types=g.types)


def _read(f) -> str:
    f.flush()
    f.seek(0)
    return f.read().decode("utf-8", "replace")


def _own(m: Message) -> Message:
    """Copy received arrays out of the socket's buffers so the message outlives them."""
    for f in m.array_fields():
        setattr(m, f.name, np.array(getattr(m, f.name)))
    return m


# ---- comparing two runs ---------------------------------------------------------------------

def compare_streams(expected: list[Message], got: list[Message], topic: str) -> list[str]:
    """Per-field report (max difference, first differing seq); empty when identical."""
    report = []
    if len(expected) != len(got):
        report.append(f"{topic}: {len(got)} message(s), the log has {len(expected)}")
    worst: dict[str, list] = {}
    for e, g in zip(expected, got):
        if type(e) is not type(g):
            report.append(f"{topic} seq {e.seq}: type {g.TYPE}, the log has {e.TYPE}")
            break
        for name, diff in _field_diffs(e, g):
            w = worst.setdefault(name, [0.0, e.seq])
            if diff > w[0]:
                w[0] = diff
    for name, (diff, first) in sorted(worst.items()):
        report.append(f"{topic} field {name}: max difference {diff:.6g}, first differing seq {first}")
    return report


def _field_diffs(e: Message, g: Message):
    if e.seq != g.seq:
        yield "seq", float(abs(e.seq - g.seq))
    if not (e.stamp == g.stamp or (np.isnan(e.stamp) and np.isnan(g.stamp))):
        yield "stamp", abs(e.stamp - g.stamp)
    for f in e.FIELDS:
        a, b = getattr(e, f.name), getattr(g, f.name)
        if isinstance(f, ArrayField):
            a, b = np.asarray(a), np.asarray(b)
            if a.shape != b.shape:
                yield f.name, float("inf")
            elif a.dtype.kind == "f":
                nan_a, nan_b = np.isnan(a), np.isnan(b)
                if (nan_a != nan_b).any():
                    yield f.name, float("inf")
                elif not np.array_equal(a[~nan_a], b[~nan_b]):
                    yield f.name, float(np.max(np.abs(a[~nan_a] - b[~nan_b])))
            elif not np.array_equal(a, b):
                yield f.name, float(np.max(np.abs(a.astype(np.float64) - b.astype(np.float64))))
        elif a != b and not (isinstance(a, float) and isinstance(b, float) and np.isnan(a) and np.isnan(b)):
            yield f.name, float(abs(a - b)) if isinstance(a, (int, float)) and isinstance(b, (int, float)) else float("inf")


def replay_node(graph: Graph, node_id: str, log_path: str, speed: float = 0.0,
                record: str | None = None) -> tuple[int, list[str]]:
    """Feed a node its logged inputs, compare its outputs with the logged ones: (status, report)."""
    from .record import McapLog, read_log

    n = graph.nodes[node_id]
    in_topics = {i: s.topic for i, s in n.inputs.items()}
    out_topics = {f"{node_id}/{o}": o for o in n.outputs}
    feed, times, expected = [], [], {t: [] for t in out_topics}
    for lm in read_log(log_path, set(in_topics.values()) | set(out_topics)):
        if lm.topic in out_topics:
            if not isinstance(lm.msg, EndOfStream):
                expected[lm.topic].append(lm.msg)
        else:
            feed.append((lm.topic, lm.msg))
            times.append(lm.log_time_ns)
    missing = [t for t in in_topics.values() if not any(ft == t for ft, _ in feed)]
    if missing:
        return 2, [f"{log_path}: no messages on {missing}, the inputs of {node_id}"]
    res = run_isolated(n.type, node_id, n.params, feed, in_topics, speed=speed, log_times_ns=times, types=graph.types)
    report = []
    if res.returncode not in (0, None):
        report.append(f"{node_id} exited with status {res.returncode}:\n{res.log}")
    for topic, oname in out_topics.items():
        report += compare_streams(expected[topic], res.outputs.get(oname, []), topic)
    if record:
        log = McapLog(record)
        for topic, oname in out_topics.items():
            for m in res.outputs.get(oname, []):
                log.write(topic, m)
        log.close()
    return (1 if report else 0), report


# ---- a whole graph as a subprocess (fault and tool tests) -------------------------------------

class GraphProcess:
    """`python launch.py GRAPH ARGS...` in a process of its own, announced in its own MOCAP_HOME.

        with GraphProcess(graph_path, "--record", str(log), home=tmp_path / "home") as g:
            info = g.wait_announced()          # bus.registry's record: run dir, topics, pids
            g.wait_until(lambda: g.sent("a", "effectors") >= 10)
            os.kill(info["nodes"]["a"]["pid"], signal.SIGKILL)
            status = g.wait()                  # exit status; g.output() is its stdout + stderr

    The launcher and its nodes are killed (process group) on leaving the block if still running.
    `env` adds variables (every node inherits them: a tag there finds the run's processes).
    """

    def __init__(self, graph_path, *args: str, home, env: dict | None = None):
        self.home = Path(home)
        self.home.mkdir(parents=True, exist_ok=True)
        self._log = open(self.home / f"launch-{os.getpid()}-{id(self)}.log", "w+b")
        full_env = dict(os.environ, MOCAP_HOME=str(self.home), PYTHONUNBUFFERED="1", **(env or {}))
        self.proc = subprocess.Popen([sys.executable, str(ROOT / "launch.py"), str(graph_path), *args],
                                     stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=full_env, start_new_session=True)
        self.info: dict | None = None

    def __enter__(self) -> "GraphProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.kill()

    def output(self) -> str:
        return _read(self._log)

    def wait_announced(self, timeout_s: float = 60.0) -> dict:
        """The run's record in bus.registry, once the supervisor has started every node."""
        path = self.home / "runs" / f"{self.proc.pid}.json"
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if path.exists():
                try:
                    self.info = json.loads(path.read_text())
                    return self.info
                except ValueError:
                    pass  # being replaced: read again
            if self.proc.poll() is not None:
                raise RuntimeError(f"launch.py exited with {self.proc.returncode} before announcing:\n{self.output()}")
            time.sleep(0.02)
        raise TimeoutError(f"launch.py did not announce its run within {timeout_s} s:\n{self.output()}")

    def refresh(self) -> dict:
        path = self.home / "runs" / f"{self.proc.pid}.json"
        try:
            self.info = json.loads(path.read_text())
        except (OSError, ValueError):
            pass
        return self.info

    def state(self, node_id: str) -> dict:
        """A running node's seq counters (bus.node.SeqState): {"inputs": {..}, "outputs": {..}}."""
        from .node import SeqState

        info = self.info or self.wait_announced()
        path = Path(info["run_dir"]) / f"{node_id}.state"
        if not path.exists():
            return {"inputs": {}, "outputs": {}}
        spec = json.loads((Path(info["run_dir"]) / f"{node_id}.json").read_text())
        st = SeqState(str(path), spec.get("inputs", {}), spec.get("outputs", {}), create=False)
        try:
            return st.read()
        finally:
            st.close()

    def sent(self, node_id: str, output: str) -> int:
        """Messages a node has published on an output so far."""
        try:
            return self.state(node_id)["outputs"].get(output, 0)
        except (OSError, ValueError):
            return 0

    def wait_until(self, cond, timeout_s: float = 60.0, what: str = "the condition") -> None:
        deadline = time.monotonic() + timeout_s
        while not cond():
            if self.proc.poll() is not None:
                raise RuntimeError(f"launch.py ended ({self.proc.returncode}) before {what}:\n{self.output()}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"no {what} within {timeout_s} s:\n{self.output()}")
            time.sleep(0.02)

    def wait_sent(self, node_id: str, output: str, n: int, timeout_s: float = 60.0) -> None:
        """Wait until a node has published n messages on an output."""
        self.wait_until(lambda: self.sent(node_id, output) >= n, timeout_s, f"{node_id}'s {n}th message on {output}")

    def interrupt(self, timeout_s: float = 120.0) -> int:
        """Ctrl-C the run (SIGINT to launch.py, as a terminal does) and wait for its exit status."""
        self.proc.send_signal(signal.SIGINT)
        return self.wait(timeout_s)

    def wait(self, timeout_s: float = 120.0) -> int:
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise TimeoutError(f"launch.py still running after {timeout_s} s:\n{self.output()}") from None

    def kill(self) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, 9)
            except ProcessLookupError:
                pass
            self.proc.wait()
        self._log.close()
