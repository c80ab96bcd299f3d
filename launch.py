#!/usr/bin/env python3
"""Check, launch, record and replay a node graph.

    python launch.py [GRAPH] [--set node.param=value]... [--record FILE.mcap] [--only NODE[,NODE]]
                     [--replay FILE.mcap] [--speed X] [--compose] [--check]

GRAPH defaults to graph.yaml beside this file. Exit status:
  0    a complete take: every node finished cleanly (a replay: outputs identical to its log)
  1    a node failed, or nothing came out (e.g. no frame could be triangulated; a replay differs)
  2    the graph or the command line is wrong, or a node's configuration does not fit its input
       (a calibration whose image size is not the video's): the graph is stopped at once
  3    a degraded take: outputs were written, but with faults (a camera that stopped, frames
       dropped or damaged, a node respawned, a limb never seen), each named in the log's
       `[supervisor] faults:` and in the report
  130/143  128 + the signal after a clean shutdown on Ctrl-C or SIGTERM
"outputs written to" is printed only when an output with frames was written.

`--compose` runs the graph's stages in one process (bus.graph.compose: every node but the sources,
the detectors and nodes with their own `process:`, `host:` or `nice:`), which costs less CPU
offline (bench/RESULTS.md); the default is one process a node.

`--only` starts part of a graph; the inputs of those nodes whose publishers are not started are
fed from outside, e.g. by `python -m tools.bag play LOG.mcap` (the running graph is found through
bus.registry). `python -m tools.topic list|echo|hz` looks at a running graph.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))

from bus.graph import GraphError, ephemeral_port_range, load_graph, ports_in_ephemeral_range  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="launch.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("graph", nargs="?", default=str(ROOT / "graph.yaml"))
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE", help="override a parameter")
    ap.add_argument("--record", metavar="FILE.mcap", help="record topics to MCAP")
    ap.add_argument("--topics", metavar="T1,T2", help="with --record: only these topics")
    ap.add_argument("--only", metavar="NODE[,NODE]", help="start only these nodes (with --replay: one node)")
    ap.add_argument("--replay", metavar="FILE.mcap", help="with --only NODE: feed it its logged inputs and compare")
    ap.add_argument("--speed", type=float, help="source / replay speed: 1 = recorded timing, 0 = flat out")
    ap.add_argument("--compose", action="store_true",
                    help="the graph's stages (not its sources or detectors) in one process (bus.graph.compose)")
    ap.add_argument("--check", action="store_true", help="check the graph and exit")
    ap.add_argument("--quiet", action="store_true", help="hide the nodes' log lines")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    overrides = list(a.set)
    if a.compose and a.replay:
        print("--compose with --replay: a replay runs one node alone", file=sys.stderr)
        return 2
    try:
        g = load_graph(a.graph, overrides, composed=a.compose)
        if a.speed is not None and not a.replay:
            from bus.graph import node_class

            for n in g.nodes.values():
                if not n.inputs and "speed" in node_class(n.type).params and "speed" not in n.params:
                    n.params["speed"] = a.speed
    except GraphError as e:
        print(f"graph check failed ({len(e.problems)} problem(s)):", file=sys.stderr)
        for p in e.problems:
            print(f"  {p}", file=sys.stderr)
        return 2
    if a.check:
        edges = sum(len(n.inputs) for n in g.nodes.values())
        print(f"{a.graph}: OK ({len(g.nodes)} nodes, {edges} edges, transport {g.transport})")
        for name, ids in g.processes().items():
            print(f"  process {name}: {', '.join(ids)}")
        risky = ports_in_ephemeral_range(g)
        if risky:
            low, high = ephemeral_port_range()
            print(f"  note: ports {min(risky)}..{max(risky)} lie in this machine's ephemeral range {low}-{high}: "
                  "an outgoing connection can hold one when its node binds (base_port below it is safer)")
        return 0
    only = [s for s in a.only.split(",") if s] if a.only else None
    for nid in only or []:
        if nid not in g.nodes:
            print(f"--only: no node {nid!r} in {a.graph} (nodes: {list(g.nodes)})", file=sys.stderr)
            return 2
    if a.replay:
        if not only or len(only) != 1:
            print("--replay needs --only NODE (one node)", file=sys.stderr)
            return 2
        from bus.harness import replay_node

        status, report = replay_node(g, only[0], a.replay, speed=a.speed or 0.0, record=a.record)
        if status == 0:
            print(f"replay of {only[0]} from {a.replay}: outputs identical to the log")
        else:
            print(f"replay of {only[0]} from {a.replay}: outputs differ from the log" if status == 1
                  else "replay failed:")
            for line in report:
                print(f"  {line}")
        return status
    from bus.supervisor import Supervisor

    try:
        sup = Supervisor(g, record=a.record, record_topics=a.topics.split(",") if a.topics else None, only=only,
                         progress=not a.no_progress, quiet=a.quiet)
    except ValueError as e:
        print(e, file=sys.stderr)
        return 2
    status = sup.run()
    if a.record:
        print(f"[launch] recorded to {a.record}", file=sys.stderr)
    if sup.outputs:
        print(f"outputs written to: {', '.join(dict.fromkeys(sup.outputs))}")
    return status


if __name__ == "__main__":
    sys.exit(main())
