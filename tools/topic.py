"""Look at the topics of a running graph, without ever slowing it down.

    python -m tools.topic list [--run PID|GRAPH]
    python -m tools.topic echo TOPIC [-n N] [--json] [--run PID|GRAPH]
    python -m tools.topic hz TOPIC [--window S] [-n REPORTS] [--run PID|GRAPH]

The graph is found through bus.registry (the newest run, or --run). `echo` and `hz` subscribe to
the publisher's *latest* endpoint: a slow terminal loses messages (counted and shown), the graph
never waits for it. Both end at the topic's end-of-stream, after -n, or on Ctrl-C.
"""
from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bus import registry  # noqa: E402


def _run(which):
    try:
        return registry.find_run(which)
    except registry.NoRunError as e:
        print(e, file=sys.stderr)
        return None


def cmd_list(which) -> int:
    run = _run(which)
    if run is None:
        return 1
    print(f"{run['graph']} (supervisor {run['pid']}, {run['transport']}, run dir {run['run_dir']})")
    topics = run["topics"]
    w = max((len(t) for t in topics), default=5)
    for t, d in sorted(topics.items()):
        where = "running" if d["published_here"] else "not started here (fed from outside)"
        cons = ", ".join(f"{k} {v}" for k, v in d["consumers"].items() if v) or "none"
        print(f"  {t:<{w}}  {d['type']:<16} publisher {d['node']} ({where}); consumers: {cons}; latest {d['latest']}")
    return 0


class _Tap:
    """A latest-mode subscription to one topic of a running graph."""

    def __init__(self, run: dict, topic: str, queue: int = 100):
        import zmq

        from bus.transport import LATEST, CurveKeys, Subscription

        d = run["topics"][topic]
        keys = CurveKeys.load_or_create(run["keys"]) if run.get("keys") else None
        self.ctx = zmq.Context()
        self.sub = Subscription(self.ctx, "tap", topic, d["latest"], LATEST, queue=queue, keys=keys)
        self.poller = zmq.Poller()
        self.poller.register(self.sub.socket, zmq.POLLIN)
        self.topic = topic
        from msgs import MESSAGE_TYPES

        self.type = MESSAGE_TYPES[d["type"]]

    def messages(self, stop, timeout_ms: int = 100):
        """Decoded messages as they come (None when nothing came within timeout_ms)."""
        from msgs import EndOfStream, MessageError, decode

        while not stop():
            if not self.poller.poll(timeout_ms):
                yield None
                continue
            for frames in self.sub.recv_ready():
                try:
                    m = decode(frames, self.type, self.topic)
                except MessageError as e:
                    self.sub.stats.malformed += 1
                    print(f"malformed: {e}", file=sys.stderr)
                    continue
                if self.sub.stats.eos:
                    continue
                st = self.sub.stats
                if st.received == 0 and st.first_seq < 0:  # joining a running stream is no loss
                    st.first_seq = st.last_seq = m.seq - 1
                st.observe(m.seq, self.sub.discarded)
                self.sub.discarded = 0
                if isinstance(m, EndOfStream):
                    self.sub.stats.eos = True
                    self.sub.unsubscribe()
                yield m
                if self.sub.stats.eos:
                    return

    def close(self):
        self.sub.close()
        self.ctx.destroy(linger=0)


def _check_topic(run, topic) -> bool:
    if topic not in run["topics"]:
        print(f"no topic {topic!r} in {run['graph']} (topics: {sorted(run['topics'])})", file=sys.stderr)
        return False
    return True


def _stopper():
    state = {"stop": False}

    def on_signal(signum, frame):
        state["stop"] = True

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    return lambda: state["stop"]


def cmd_echo(which, topic: str, count: int | None, as_json: bool) -> int:
    from msgs import EndOfStream, to_json

    run = _run(which)
    if run is None or not _check_topic(run, topic):
        return 1
    stop = _stopper()
    tap = _Tap(run, topic)
    n = 0
    try:
        for m in tap.messages(stop):
            if m is None:
                continue
            if isinstance(m, EndOfStream):
                print(f"end of stream on {topic} (last seq {m.last_seq}, {m.reason})", flush=True)
                break
            print(to_json(m).decode() if as_json else repr(m), flush=True)
            n += 1
            if count and n >= count:
                break
    finally:
        st = tap.sub.stats
        if st.missing or st.dropped:
            print(f"({st.missing + st.dropped} message(s) not shown: this terminal was slower than {topic})",
                  file=sys.stderr)
        tap.close()
    return 0


def cmd_hz(which, topic: str, window: float, reports: int | None) -> int:
    from msgs import EndOfStream

    run = _run(which)
    if run is None or not _check_topic(run, topic):
        return 1
    stop = _stopper()
    tap = _Tap(run, topic)
    times, frames, done = [], 0, 0
    seq0 = None
    t_report = time.monotonic() + window
    try:
        for m in tap.messages(stop):
            now = time.monotonic()
            if m is not None and not isinstance(m, EndOfStream):
                times.append(now)
                frames += m.frames()
                if seq0 is None:
                    seq0 = m.seq
                last_seq = m.seq
            ended = isinstance(m, EndOfStream)
            if now >= t_report or ended:
                if len(times) > 1:
                    span = times[-1] - times[0]
                    gaps = [b - a for a, b in zip(times, times[1:])]
                    published = last_seq - seq0  # the seq range tells what the publisher sent meanwhile
                    print(f"{topic}: {published / span if span > 0 else 0:.1f} msg/s published, "
                          f"{(len(times) - 1) / span if span > 0 else 0:.1f} received here "
                          f"({frames} frames), interval min {min(gaps) * 1e3:.1f} ms max {max(gaps) * 1e3:.1f} ms, "
                          f"window {len(times)} msgs", flush=True)
                else:
                    print(f"{topic}: {len(times)} message(s) in the last {window:.1f} s", flush=True)
                times, frames, seq0 = [], 0, None
                done += 1
                t_report = now + window
                if ended:
                    print(f"end of stream on {topic}", flush=True)
                    break
                if reports and done >= reports:
                    break
    finally:
        tap.close()
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.topic", description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", help="the running graph: supervisor pid or graph path (default: the newest)")
    sub = ap.add_subparsers(dest="cmd", required=True)
    ls = sub.add_parser("list", help="the topics of the running graph")
    e = sub.add_parser("echo", help="print a topic's messages")
    e.add_argument("topic")
    e.add_argument("-n", type=int, help="stop after N messages")
    e.add_argument("--json", action="store_true", help="each message in full, as its JSON form")
    h = sub.add_parser("hz", help="a topic's rate")
    h.add_argument("topic")
    h.add_argument("--window", type=float, default=1.0, help="seconds per report")
    h.add_argument("-n", type=int, help="stop after N reports")
    for p in (ls, e, h):
        p.add_argument("--run", dest="run_sub", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    which = getattr(a, "run_sub", None) or a.run
    if a.cmd == "list":
        return cmd_list(which)
    if a.cmd == "echo":
        return cmd_echo(which, a.topic, a.n, a.json)
    return cmd_hz(which, a.topic, a.window, a.n)


if __name__ == "__main__":
    sys.exit(main())
