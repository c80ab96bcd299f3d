"""Several nodes in one process (a graph's `process: NAME`, as ROS 2's component containers).

The supervisor starts one process for the nodes of one `process:` name (`python -m bus.run
NAME.json`, a spec with their specs under "members", upstream first). Each node keeps its class,
params, topics, seq counters (its own SeqState file), trace, stats and reports, and publishes every
output on the wire as always, for any consumer outside the process (recorder, live view, replay,
tools.topic). A message from one node of the process to another does not go on the wire: its
publisher hands the encoded frames over (`hand_over`), and the consumer decodes and checks them
with the one codec and counts them as any input (bus.node.Node._handle), after the publisher's own
handler has returned, in the order they were published. So one wake-up carries a pose from the
first stage to the last on one thread, with no socket, no copy between processes and no other
process to be scheduled in between (the point: on 2 busy cores each hop otherwise waits for its
process to get a core).

End of stream passes the same way: a node whose inputs have all ended flushes, and its
end-of-stream is handed to its consumers here (and sent on the wire), which then finish in turn.
A composed node that raises in `on_message` is logged and counted by its own base, as alone.
SIGINT / SIGTERM stop every node of the process: each flushes, upstream first.
A process of several nodes is not respawned when it dies (the graph's nodes with `process:` are
run with respawn off): its nodes' seq counters survive, but restarting a chain in mid-stream
is not built.
"""
from __future__ import annotations

import collections
import gc
import logging
import os
import signal
import sys
import time

import zmq

from msgs import peek_stamp

from .node import Node
from .params import ParamError


class Container:
    """The nodes of one process, run on one thread."""

    def __init__(self, name: str, nodes: list[Node]):
        self.name, self.nodes = name, nodes
        self.log = logging.getLogger(name)
        by_id = {n.id: n for n in nodes}
        for n in nodes:
            n._container = self
            for o, ospec in n.spec.get("outputs", {}).items():
                for cid, iname in ospec.get("local", []):
                    if cid in by_id:
                        n._local_out.setdefault(o, []).append((by_id[cid], iname))
        self.status: dict = {}      # node id -> exit status, once it has finished
        self._pending: collections.deque = collections.deque()
        self._pumping = False

    @property
    def stopping(self) -> bool:
        return any(n.stopping for n in self.nodes)

    def hand_over(self, consumers, frames) -> None:
        """A message published to consumers in this process: handled once the handler that published
        it returns (`pump`), in publish order."""
        t = time.monotonic()
        for node, iname in consumers:
            self._pending.append((node, iname, frames, t))

    def pump(self) -> None:
        """Handle every message handed over, and every message those handlers hand over in turn."""
        if self._pumping:
            return
        self._pumping = True
        try:
            while self._pending:
                node, iname, frames, t = self._pending.popleft()
                if node.id in self.status:
                    continue
                node._handle(iname, node._subs[iname], frames, None, t)
                self.after_handled(node)
        finally:
            self._pumping = False

    def after_handled(self, node: Node) -> None:
        if node.id not in self.status and node._subs and all(s.stats.eos for s in node._subs.values()):
            self.finish(node, "stopped" if node.stopping else "done")

    def finish(self, node: Node, reason: str) -> None:
        self.status[node.id] = 0        # finishing: nothing more is handed to it
        self.status[node.id] = node._end_run(reason)

    def _on_signal(self, signum, frame) -> None:
        for n in self.nodes:
            n._on_signal(signum, frame)

    def _loop(self) -> None:
        poller = zmq.Poller()
        by_socket = {}
        for n in self.nodes:
            for name, sub in n._subs.items():
                if sub.socket is not None:
                    poller.register(sub.socket, zmq.POLLIN)
                    by_socket[sub.socket] = (n, name, sub)
        for n in self.nodes:
            n._end_inputs_ended_upstream()
            self.after_handled(n)
        self.pump()
        while not self.stopping and len(self.status) < len(self.nodes):
            for sock, _ in poller.poll(100):
                n, name, sub = by_socket[sock]
                batch = sub.recv_ready()
                t_recv = time.monotonic()
                newest = peek_stamp(batch[-1]) if len(batch) > 1 and name in n._max_lag else None
                for k, frames in enumerate(batch):
                    if n.id in self.status:
                        break
                    n._handle(name, sub, frames, None if k + 1 == len(batch) else newest, t_recv)
                    self.after_handled(n)
                    self.pump()
            for n in self.nodes:
                if n.id not in self.status:
                    n._maybe_report()

    def serve(self) -> int:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)
        failed = [n for n in self.nodes if not n._setup()]
        gc.freeze()
        for n in self.nodes:
            n._wait_for_subscribers()
        for n in failed:     # its consumers, here and outside, are told (end-of-stream "failed")
            self.status[n.id] = 1
            n._finish("failed", flush=False)
        self.pump()
        for n in self.nodes:
            if n.id not in self.status:
                n.report("ready")
        try:
            self._loop()
        except zmq.Again:
            pass
        except Exception as e:
            for n in self.nodes:
                if n.id not in self.status:
                    self.status[n.id] = 1
                    n._crashed(e)
            self.pump()
        # stopped (a signal): every node left flushes, upstream first, its end handed down as it goes
        for n in self.nodes:
            if n.id not in self.status:
                self.finish(n, "stopped" if n.stopping else "done")
                self.pump()
        for n in self.nodes:
            n.close()
        return max(self.status.values(), default=0)


def run_container(spec: dict, classes: dict) -> int:
    """Run the nodes of a process spec (bus.run); `classes`: node id -> its class."""
    logging.basicConfig(level=os.environ.get("MOCAP_LOG", "INFO"), stream=sys.stderr,
                        format="[%(name)s] %(levelname)s %(message)s")
    nodes = []
    for ns in spec["members"]:
        try:
            nodes.append(classes[ns["id"]](ns))
        except (ParamError, OSError, zmq.ZMQError, ValueError) as e:   # as bus.node.run_spec
            logging.getLogger(ns["id"]).error("cannot start: %s", e)
            return 2
    return Container(spec["process"], nodes).serve()
