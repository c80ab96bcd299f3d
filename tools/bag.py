"""Look into an MCAP log and play it into a running graph.

    python -m tools.bag info FILE.mcap [--json]
    python -m tools.bag play FILE.mcap [--topics T1,T2] [--speed X] [--run PID|GRAPH] [--wait S]

`info` lists every topic with its message type, message count, rate, seq gaps and the log's
duration. `play` stands in for the publishers of the logged topics in a running graph: it finds
the graph through bus.registry (the newest run, or --run), binds those publishers' endpoints in
that run, waits for their consumers to subscribe, then sends the logged messages (with their
logged seq) at the logged timing times --speed (0 = as fast as the graph takes them, lossless)
and ends each topic with its end-of-stream. Start the part of the graph to feed with
`python launch.py GRAPH --only n1,n2`: the nodes whose publishers are not started wait for it.
Exit status: 0 done, 1 the run or the log does not fit, 2 bad command line.
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bus import registry  # noqa: E402
from bus.record import log_summary, read_log  # noqa: E402


def info(path: str, as_json: bool = False) -> int:
    try:
        s = log_summary(path)
    except (OSError, ValueError) as e:
        print(f"{path}: cannot read the log ({e})", file=sys.stderr)
        return 1
    if as_json:
        print(json.dumps(s, indent=1))
        return 0
    topics = s["topics"]
    print(f"{path}: {len(topics)} topic(s), {sum(t['count'] for t in topics.values())} message(s), "
          f"duration {s['duration_s']:.3f} s")
    if not topics:
        return 0
    w = max(len(t) for t in topics)
    print(f"  {'topic':<{w}}  {'type':<16} {'count':>7} {'rate Hz':>9} {'gaps':>5} {'missing':>8}  end")
    for name, t in sorted(topics.items()):
        print(f"  {name:<{w}}  {t['type']:<16} {t['count']:>7} {t['rate_hz']:>9.2f} {t['gaps']:>5} "
              f"{t['missing']:>8}  {'end-of-stream' if t['eos'] else 'no end-of-stream'}")
    return 0


def play(path: str, topics: list[str] | None, speed: float, which: str | None, wait_s: float) -> int:
    import zmq

    from bus.transport import LATEST, RELIABLE, CurveKeys, Publisher, stop_authenticator
    from msgs import EndOfStream, encode

    try:
        run = registry.find_run(which)
    except registry.NoRunError as e:
        print(e, file=sys.stderr)
        return 1
    try:
        summary = log_summary(path)["topics"]
    except (OSError, ValueError) as e:
        print(f"{path}: cannot read the log ({e})", file=sys.stderr)
        return 1
    wanted = topics or sorted(summary)
    problems = []
    for t in wanted:
        if t not in summary:
            problems.append(f"{path} has no topic {t!r} (topics: {sorted(summary)})")
        elif t not in run["topics"]:
            problems.append(f"the running graph {run['graph']} has no topic {t!r}")
        elif run["topics"][t]["published_here"]:
            problems.append(f"{t}: its publisher {run['topics'][t]['node']!r} is running in {run['graph']}; start "
                            f"the graph with --only and without that node to feed it from the log")
        elif summary[t]["count"] and run["topics"][t]["type"] != summary[t]["type"]:   # a topic logged empty: its end
            problems.append(f"{t}: the log holds {summary[t]['type']}, the graph expects {run['topics'][t]['type']}")
    if problems:
        for p in problems:
            print(p, file=sys.stderr)
        return 1
    keys = CurveKeys.load_or_create(run["keys"]) if run.get("keys") else None
    ctx = zmq.Context()
    pubs: dict[str, Publisher] = {}
    for t in wanted:
        nid = run["topics"][t]["node"]
        if nid not in pubs:
            ep = run["topics"][t]
            try:
                pubs[nid] = Publisher(ctx, ep["bind_reliable"], ep["bind_latest"], keys)
            except zmq.ZMQError as e:
                print(f"cannot bind the endpoints of {nid} ({ep['bind_reliable']}): {e}", file=sys.stderr)
                return 1
    stop = {"n": 0}

    def on_signal(signum, frame):
        stop["n"] += 1

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    for p in pubs.values():
        p.stop_requested = lambda: stop["n"] > 0
    for nid, p in pubs.items():
        expected = {(t, mode): run["topics"][t]["consumers"].get(mode, 0) for t in wanted
                    if run["topics"][t]["node"] == nid for mode in (RELIABLE, LATEST)}
        expected = {k: v for k, v in expected.items() if v}
        short = p.wait_for(expected, wait_s, lambda: stop["n"] > 0)
        if short:
            print(f"[bag] playing without every consumer: missing {short}", file=sys.stderr)
    print(f"[bag] playing {', '.join(wanted)} from {path} into {run['graph']} (supervisor {run['pid']}) "
          f"at speed {speed or 'flat out'}", file=sys.stderr)
    sent = {t: 0 for t in wanted}
    last_seq = {t: -1 for t in wanted}
    ended = set()
    t0 = time.monotonic()
    first_ns = None
    try:
        for lm in read_log(path, set(wanted)):
            if stop["n"]:
                break
            if first_ns is None:
                first_ns = lm.log_time_ns
            if speed > 0:
                target = t0 + (lm.log_time_ns - first_ns) / 1e9 / speed
                while not stop["n"] and (left := target - time.monotonic()) > 0:
                    time.sleep(min(left, 0.05))     # one reading of the clock: it moves between two
            pub = pubs[run["topics"][lm.topic]["node"]]
            frames = encode(lm.msg, lm.topic)
            if isinstance(lm.msg, EndOfStream):
                pub.send_final(lm.topic, frames)
                ended.add(lm.topic)
            else:
                pub.send(lm.topic, frames)
                sent[lm.topic] += 1
                last_seq[lm.topic] = lm.msg.seq
    except zmq.Again:
        pass  # stopped while the graph pushed back
    for t in wanted:  # a log cut short (or a stop) still ends every stream
        if t not in ended:
            pub = pubs[run["topics"][t]["node"]]
            pub.send_final(t, encode(EndOfStream(seq=last_seq[t] + 1, last_seq=last_seq[t],
                                                 reason="stopped" if stop["n"] else "done"), t))
    for p in pubs.values():
        p.stop_requested = lambda: stop["n"] > 1
    for nid, p in pubs.items():
        left = p.drain([t for t in wanted if run["topics"][t]["node"] == nid], lambda: stop["n"] > 1)
        if left:
            print(f"[bag] {left} still subscribed at exit", file=sys.stderr)
        p.close(linger_ms=0 if left else 1000)
    stop_authenticator(ctx)
    ctx.destroy(linger=0)
    el = time.monotonic() - t0
    for t in wanted:
        print(f"[bag] {t}: {sent[t]} message(s) played in {el:.2f} s", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.bag", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    a_info = sub.add_parser("info", help="topics, types, counts, rates, duration, gaps")
    a_info.add_argument("log")
    a_info.add_argument("--json", action="store_true", help="machine-readable")
    a_play = sub.add_parser("play", help="play a log into a running graph")
    a_play.add_argument("log")
    a_play.add_argument("--topics", help="comma-separated topics (default: every topic of the log)")
    a_play.add_argument("--speed", type=float, default=1.0, help="1 = logged timing, 0 = flat out")
    a_play.add_argument("--run", help="the running graph: supervisor pid or graph path (default: the newest)")
    a_play.add_argument("--wait", type=float, default=30.0, help="seconds to wait for the consumers to subscribe")
    a = ap.parse_args(argv)
    if a.cmd == "info":
        return info(a.log, a.json)
    if a.speed < 0:
        ap.error("--speed must be >= 0")
    topics = [t for t in a.topics.split(",") if t] if a.topics else None
    return play(a.log, topics, a.speed, a.run, a.wait)


if __name__ == "__main__":
    sys.exit(main())
