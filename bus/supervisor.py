"""The supervisor: one process (and process group) per node, respawn, shutdown, progress, summary.

It starts every node with `python -m bus.run SPEC.json` (the nodes of a graph's `process: NAME` in one
process, `NAME.json`: bus.container; a node's `nice:` applied as its process starts), prefixes each
node's log lines with its id, and listens on a control socket for the nodes' reports (ready, stats, first message, done).
- A node that dies is respawned with backoff (0.5 s doubling to 5 s, at most `max_restarts`).
  Each node keeps its seq counters in a small shared file (`bus.node.SeqState`), so even after a
  SIGKILL its outputs continue at the exact next seq and the input messages it lost while down
  are reported as a gap (a `[supervisor] gap:` line and the summary). Its upstream waits for it
  to subscribe again before sending end-of-stream; if the upstream has already finished, the new
  process is told so and that input ends at once (the lost tail is reported as a gap too).
- The run ends when every node has finished: sources send end-of-stream, every node flushes and
  passes it on, sinks finish last.
- Ctrl-C / SIGTERM: stop the sources and let the take's end flow down the graph: every node
  flushes and finishes in turn, as when a video ends. While a node is flushing (it said so: a long
  live take's stages and sink may need a minute), or still handles messages (a backlog on a
  loaded machine), the run waits for it; `grace_s` after the last flush or message with nodes
  still running (or on a second Ctrl-C), SIGTERM every group, then SIGKILL. A node that has
  finished is never waited for again (its publishers are told it is gone). No process is left behind: nodes are killed with their
  process groups at exit, and each node dies with the supervisor (PR_SET_PDEATHSIG) even when
  the supervisor itself is killed.
- While it runs, the run is announced in `bus.registry` (run dir, endpoints, pids) for tools.
- A node that ends with status 2 (its configuration or its input cannot work, e.g. a calibration
  that does not fit the video) stops the graph: the sources are stopped as on Ctrl-C.
- Faults a node reports (`Node.fault`: a camera that stopped, frames lost, a limb never seen) and
  nodes that died and were respawned make the take degraded: listed at the end
  (`[supervisor] faults:`).
- Exit status (launch.py's docstring): 0 a complete take, every node finished cleanly; 3 a
  degraded take (every node finished, but with faults or a respawn); 2 a node's configuration
  error (ended with 2); 1 a node failed otherwise; after a clean shutdown on a signal, 128 + the
  signal (130 for Ctrl-C, 143 for SIGTERM).
"""
from __future__ import annotations

import atexit
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import zmq

from . import registry
from .graph import BUS_NODE_TYPES, Graph, endpoints, keys_dir, node_runtime_spec
from .node import SeqState, append_fault
from .run import node_command
from .transport import LATEST, RELIABLE, CurveKeys, InputStats

_print_lock = threading.Lock()


def say(line: str, stream=None) -> None:
    with _print_lock:
        print(line, file=stream or sys.stderr, flush=True)


@dataclass
class Child:
    id: str
    spec: dict
    respawn: bool = True
    proc: subprocess.Popen | None = None
    restarts: int = 0
    next_start: float = 0.0
    finished: bool = False
    failed: bool = False
    setup_failed: bool = False
    died: int = 0
    flushing: bool = False      # said "flushing" and not finished yet
    handled: int = -1           # messages received and sent, as last reported
    progress_t: float = 0.0     # when that count last grew (the take's end still draining through it)
    stats: dict = field(default_factory=dict)
    last_input_seq: dict = field(default_factory=dict)
    seq_start: dict = field(default_factory=dict)
    reader: threading.Thread | None = None
    group: str | None = None    # the graph's `process:`: one process for its nodes (bus.container)


class Supervisor:
    def __init__(self, graph: Graph, record: str | None = None, record_topics: list[str] | None = None,
                 only: list[str] | None = None, progress: bool = True, grace_s: float = 5.0,
                 max_restarts: int = 5, extra_specs: dict | None = None, quiet: bool = False):
        self.graph = graph
        self.progress, self.grace_s, self.max_restarts, self.quiet = progress, grace_s, max_restarts, quiet
        self.children: dict[str, Child] = {}
        self.gaps: list[str] = []
        self.faults: list[str] = []
        self.config_error = False
        self.outputs: list[str] = []
        self._stop_requested = 0
        self._stop_signal = 0
        self._t0 = time.monotonic()
        self._started = time.time()
        ids = only or list(graph.nodes)
        self.only = set(ids)
        for name, members in graph.processes().items():
            if self.only & set(members) and not set(members) <= self.only:
                # their messages to one another are handed over in the process: none go on the wire
                raise ValueError(f"--only: nodes {members} share process {name!r} ({graph.path}): "
                                 f"run all of them here or none")
        rec_inputs = {}
        extra_subs: dict = {}
        if record:
            topics = record_topics or [f"{n.id}/{o}" for n in graph.nodes.values() for o in n.outputs if n.id in ids]
            for i, topic in enumerate(topics):
                nid, _, out = topic.partition("/")
                if nid not in graph.nodes or out not in graph.nodes[nid].outputs:
                    raise ValueError(f"--record: no topic {topic!r} in {graph.path}")
                extra_subs.setdefault(topic, {}).setdefault(RELIABLE, 0)
                extra_subs[topic][RELIABLE] += 1
                rec_inputs[f"t{i}"] = topic
        self.keys = keys_dir(graph)
        if self.keys:  # made once here, before any node starts, so that all of them share it
            CurveKeys.load_or_create(self.keys)
        self.run_dir = tempfile.mkdtemp(prefix="mocap-", dir="/tmp")
        self.control_ep = f"ipc://{self.run_dir}/control"
        self.extra_subs = extra_subs
        # A tcp graph started in parts (`--only` on two hosts, or two launches on one): a publisher
        # waits for the graph's consumers wherever they are launched (up to SUBSCRIBER_WAIT_S), so
        # the first messages are not sent before the other part has subscribed. An ipc run's
        # endpoints are its own: only the consumers started here can subscribe.
        awaited = set(graph.nodes) if graph.transport == "tcp" else self.only
        for nid in ids:
            spec = node_runtime_spec(graph, nid, self.run_dir, self.control_ep, extra_subs, running=awaited)
            spec.update((extra_specs or {}).get(nid, {}))
            group = graph.nodes[nid].process
            # a process of several nodes is not respawned (bus.container's docstring)
            self.children[nid] = Child(nid, spec, respawn=graph.nodes[nid].respawn and not group, group=group)
        if record:
            spec = {"id": "_recorder", "type": "recorder", "class": BUS_NODE_TYPES["recorder"], "params": {},
                    "outputs": {}, "endpoints": None,
                    "control": self.control_ep, "record_path": str(record), "keys": self.keys,
                    "record_types": {n: graph.nodes[t.split("/")[0]].outputs[t.split("/")[1]] for n, t in rec_inputs.items()},
                    "inputs": {n: {"topic": t, "endpoint": endpoints(graph, t.split("/")[0], self.run_dir)[RELIABLE],
                                   "mode": RELIABLE, "queue": 2} for n, t in rec_inputs.items()}}
            self.children["_recorder"] = Child("_recorder", spec, respawn=False)
        for c in self.children.values():
            c.spec["supervisor_pid"] = os.getpid()
            c.spec["state"] = str(Path(self.run_dir) / f"{c.id}.state")
            c.spec["gone_dir"] = self.run_dir
            if record:  # the recorder is a consumer of every recorded topic
                for ospec in c.spec.get("outputs", {}).values():
                    if ospec["topic"] in extra_subs:
                        ospec.setdefault("consumers", {}).setdefault(RELIABLE, []).append("_recorder")
        self.external = sorted({i.topic for nid in ids for i in graph.nodes[nid].inputs.values()
                                if i.source_node not in self.only})
        atexit.register(self._kill_all)

    # ---- processes ----------------------------------------------------------------------
    def _start(self, c: Child) -> None:
        if c.group:
            return self._start_group(c.group)
        c.flushing = False
        spec = dict(c.spec)
        if c.restarts:
            spec["seq_start"] = dict(c.seq_start)
            spec["resume"] = dict(c.last_input_seq)
            spec["incarnation"] = c.restarts
            ended = self._ended_inputs(c)
            if ended:
                spec["ended_inputs"] = ended
        path = Path(self.run_dir) / f"{c.id}.json"
        path.write_text(json.dumps(spec))
        argv, env = node_command(str(path))
        c.proc = subprocess.Popen(argv, cwd=os.getcwd(), env=env,
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                  start_new_session=True)
        c.reader = threading.Thread(target=self._pump, args=(c.id, c.proc), daemon=True)
        c.reader.start()

    def _start_group(self, group: str) -> None:
        """One process for the nodes of a graph's `process: group` (bus.container), upstream first."""
        order = self.graph.topological_order()
        members = sorted((m for m in self.children.values() if m.group == group), key=lambda m: order.index(m.id))
        spec = {"process": group, "members": [m.spec for m in members], "nice": members[0].spec.get("nice", 0),
                "supervisor_pid": os.getpid()}
        path = Path(self.run_dir) / f"{group}.json"
        path.write_text(json.dumps(spec))
        argv, env = node_command(str(path))
        proc = subprocess.Popen(argv, cwd=os.getcwd(), env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True)
        reader = threading.Thread(target=self._pump, args=(group, proc, True), daemon=True)
        reader.start()
        for m in members:
            m.flushing, m.proc, m.reader = False, proc, reader

    def _ended_inputs(self, c: Child) -> dict:
        """Inputs of a respawning node whose publisher has already finished: {input: its last seq}."""
        out = {}
        for name, ispec in c.spec.get("inputs", {}).items():
            up_id, _, oname = ispec["topic"].partition("/")
            up = self.children.get(up_id)
            if up is None or not up.finished:
                continue
            last = self._read_state(up).get("outputs", {}).get(oname, 0) - 1
            out[name] = last
            self._gap(c, name, ispec["topic"], c.last_input_seq.get(name, -1), last + 1,
                      f"(its publisher {up_id} finished while {c.id} was down)")
        return out

    def _read_state(self, c: Child) -> dict:
        path = c.spec.get("state")
        if not path or not os.path.exists(path):
            return {}
        try:
            st = SeqState(path, c.spec.get("inputs", {}), c.spec.get("outputs", {}), create=False)
        except (OSError, ValueError):
            return {}
        try:
            return st.read()
        finally:
            st.close()

    def _pump(self, nid: str, proc: subprocess.Popen, group: bool = False) -> None:
        for raw in iter(proc.stdout.readline, b""):
            if not self.quiet:
                line = raw.decode('utf-8', 'replace').rstrip()
                # a process of several nodes names the node on each of its log lines itself
                say(line if group and line.startswith("[") else f"[{nid}] {line}")
        proc.stdout.close()

    def _signal_group(self, c: Child, sig) -> None:
        if c.proc is not None and c.proc.poll() is None:
            try:
                os.killpg(c.proc.pid, sig)
            except (ProcessLookupError, PermissionError):
                pass

    def _kill_all(self) -> None:
        for c in self.children.values():
            self._signal_group(c, signal.SIGKILL)
        for c in self.children.values():
            if c.proc is not None:
                try:
                    c.proc.wait(timeout=2)
                except subprocess.TimeoutExpired:
                    pass

    # ---- announcing the run (for tools.topic and tools.bag) ------------------------------
    def run_info(self) -> dict:
        g = self.graph
        nodes = {nid: {"type": n.type, "running": nid in self.children,
                       "pid": self.children[nid].proc.pid if nid in self.children and self.children[nid].proc else None}
                 for nid, n in g.nodes.items()}
        topics = {}
        for nid, n in g.nodes.items():
            ep = endpoints(g, nid, self.run_dir)
            for oname, tname in n.outputs.items():
                topic = f"{nid}/{oname}"
                consumers = {RELIABLE: 0, LATEST: 0}
                for cid, spec in g.consumers(nid, oname):
                    if cid in self.only:
                        consumers[spec.mode] += 1
                for mode, k in self.extra_subs.get(topic, {}).items():
                    consumers[mode] += k
                topics[topic] = {"type": tname, "node": nid, "published_here": nid in self.children,
                                 "consumers": consumers, **ep}
        return {"pid": os.getpid(), "graph": str(Path(g.path).resolve()), "name": g.name, "run_dir": self.run_dir,
                "transport": g.transport, "keys": self.keys, "started": self._started, "nodes": nodes,
                "topics": topics, "external_inputs": self.external}

    def _announce(self) -> None:
        try:
            registry.announce(self.run_info())
        except OSError as e:
            say(f"[supervisor] cannot announce the run in {registry.home()}: {e}")

    # ---- control reports --------------------------------------------------------------
    def _on_report(self, rep: dict) -> None:
        c = self.children.get(rep.get("node"))
        if c is None:
            return
        ev = rep.get("event")
        if ev == "flushing":
            c.flushing = True
        if ev in ("stats", "done"):
            c.stats = rep
            handled = (sum(int(st.get("received", 0)) for st in rep.get("inputs", {}).values())
                       + sum(int(st.get("sent", 0)) for st in rep.get("outputs", {}).values()))
            if handled != c.handled:
                c.handled, c.progress_t = handled, time.monotonic()
            c.flushing = c.flushing and ev != "done"
        elif ev == "first" and c.restarts and isinstance(rep.get("seq"), int):
            self._gap(c, rep.get("input"), rep.get("topic"), c.last_input_seq.get(rep.get("input"), -1), rep["seq"])
        elif ev == "failed" and rep.get("phase") in ("setup", "flush"):
            # its configuration, or its whole input at end of stream: a respawn would fail the same way
            c.setup_failed = True
        elif ev == "fault":
            self.faults.append(f"{c.id}: {rep.get('text', '')}")
        elif ev == "outputs":
            self.outputs.extend(rep.get("paths", []))

    def _gap(self, c: Child, name, topic, last_seen: int, next_seq: int, why: str = "") -> None:
        missed = next_seq - last_seen - 1
        if missed > 0:
            msg = (f"{c.id} missed {missed} message(s) on {topic} while down (seq {last_seen + 1}..{next_seq - 1})"
                   + (f" {why}" if why else ""))
            self.gaps.append(msg)
            say(f"[supervisor] gap: {msg}")
            self._record_fault("supervisor", f"gap: {msg}")

    # ---- the run ------------------------------------------------------------------------
    def _on_signal(self, signum, frame) -> None:
        self._stop_requested += 1
        self._stop_signal = self._stop_signal or signum
        say(f"[supervisor] {signal.Signals(signum).name}: stopping"
            + (" (again: escalating)" if self._stop_requested > 1 else ""))

    def _progress_line(self) -> str | None:
        total = sum((c.stats.get("total") or 0) for c in self.children.values()
                    if not c.spec.get("inputs") and c.stats)
        # Frames done: what the sources' direct consumers have taken in (offline stages further
        # down hold the clip until its end, so they would show nothing until then).
        src_topics = {ospec["topic"] for c in self.children.values() if not c.spec.get("inputs")
                      for ospec in c.spec.get("outputs", {}).values()}
        firsts = [c for c in self.children.values() if c.id != "_recorder"
                  and any(i["topic"] in src_topics for i in c.spec.get("inputs", {}).values())]
        if not firsts:
            return None
        done = min(max((st.get("frames", 0) for st in c.stats.get("inputs", {}).values()
                        if st.get("topic") in src_topics), default=0) if c.stats else 0 for c in firsts)
        el = time.monotonic() - self._t0
        rate = done / el if el > 0 else 0.0
        if total:
            left = (total - done) / rate if rate > 0 else float("inf")
            return f"[progress] {done}/{total} frames ({100 * done / total:.0f}%), {rate:.0f} frames/s, " \
                   f"{'?' if left == float('inf') else f'{max(left, 0):.0f} s'} left"
        return f"[progress] {done} frames, {rate:.0f} frames/s"

    def run(self) -> int:
        ctx = zmq.Context.instance()
        ctl = ctx.socket(zmq.PULL)
        ctl.bind(self.control_ep)
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            for c in self.children.values():
                if c.proc is None:      # a process of several nodes is started with its first
                    self._start(c)
            self._announce()
            if self.external:
                say(f"[supervisor] inputs from outside this run: {', '.join(self.external)} "
                    f"(feed them, e.g. python -m tools.bag play LOG.mcap --run {os.getpid()})")
            phase, phase_t = 0, 0.0
            said_busy: list = []
            last_progress = 0.0
            while True:
                while ctl.poll(50):
                    try:
                        self._on_report(json.loads(ctl.recv()))
                    except ValueError:
                        pass
                now = time.monotonic()
                for c in self.children.values():
                    self._reap(c, now, stopping=phase > 0)
                if all(c.finished or c.failed for c in self.children.values()):
                    break
                if (self._stop_requested or self.config_error) and phase == 0:
                    phase, phase_t = 1, now
                    for c in self.children.values():
                        if not c.spec.get("inputs"):
                            self._signal_group(c, signal.SIGTERM)
                if phase == 1 and self._stop_requested < 2:
                    running = [c for c in self.children.values() if not (c.finished or c.failed)]
                    # a node still working through its backlog (reliable inputs under load) is the
                    # take's end on its way down too: the grace counts from its last message
                    phase_t = max([phase_t] + [c.progress_t for c in running])
                    busy = [c.id for c in running if c.flushing]
                    if busy:
                        phase_t = now       # the take's end is flowing down: the grace counts from its last flush
                        if busy != said_busy:
                            say(f"[supervisor] waiting for {', '.join(busy)} to flush the take "
                                "(Ctrl-C again to stop now, losing it)")
                            said_busy = busy
                if phase == 1 and (now - phase_t > self.grace_s or self._stop_requested > 1):
                    phase, phase_t = 2, now
                    for c in self.children.values():
                        self._signal_group(c, signal.SIGTERM)
                if phase == 2 and (now - phase_t > 3.0 or self._stop_requested > 2):
                    phase = 3
                    say("[supervisor] nodes still running after SIGTERM: SIGKILL")
                    self._kill_all()
                if self.progress and now - last_progress > 1.0:
                    last_progress = now
                    line = self._progress_line()
                    if line:
                        say(line)
            while ctl.poll(100):
                try:
                    self._on_report(json.loads(ctl.recv()))
                except ValueError:
                    pass
        finally:
            for s, h in old.items():
                signal.signal(s, h)
            self._kill_all()
            registry.withdraw(os.getpid())
            for c in self.children.values():
                if c.reader is not None:
                    c.reader.join(timeout=2)
            ctl.close(linger=0)
            shutil.rmtree(self.run_dir, ignore_errors=True)
        self._summary()
        if self.config_error:
            return 2
        if any(c.failed for c in self.children.values()):
            return 1
        if self._stop_signal:
            return 128 + int(self._stop_signal)
        return 3 if self.faults or any(c.died for c in self.children.values()) else 0

    def _reap(self, c: Child, now: float, stopping: bool) -> None:
        if c.finished or c.failed:
            return
        if c.proc is None:
            if now >= c.next_start and not stopping:
                say(f"[supervisor] respawning {c.id} (restart {c.restarts})")
                self._start(c)
                self._announce()
            elif stopping:
                c.failed = True
                self._mark_gone(c)
            return
        rc = c.proc.poll()
        if rc is None:
            return
        if rc == 0:
            c.finished = True
            self._mark_gone(c)  # it will not subscribe again: its publishers need not wait for it
            return
        how = f"signal {signal.Signals(-rc).name}" if rc < 0 else f"status {rc}"
        c.died += 1
        if (stopping or not c.respawn or c.restarts >= self.max_restarts or rc == 2 or c.setup_failed
                or not c.spec.get("inputs")):
            say(f"[supervisor] {c.id} ended with {how}" + ("" if stopping else "; not respawned")
                + ("; stopping the graph (a configuration error)" if rc == 2 and not stopping else ""))
            c.failed = True
            self.config_error = self.config_error or (rc == 2 and not stopping)
            self._mark_gone(c)
            return
        state = self._read_state(c)  # what the dead process had really handled and sent
        c.last_input_seq.update(state.get("inputs", {}))
        c.seq_start.update(state.get("outputs", {}))
        c.restarts += 1
        backoff = min(0.5 * 2 ** (c.restarts - 1), 5.0)
        say(f"[supervisor] {c.id} died ({how}); respawning in {backoff:.1f} s")
        self._record_fault("supervisor", f"{c.id} died ({how}) and was respawned (restart {c.restarts})")
        c.proc = None
        c.next_start = now + backoff

    def _record_fault(self, node: str, text: str) -> None:
        """A fault the supervisor saw itself, in the run's faults file for the sinks' reports (Node.run_faults)."""
        try:
            append_fault(self.run_dir, node, text)
        except OSError:
            pass

    def _mark_gone(self, c: Child) -> None:
        """Tell its publishers not to wait for this node any more (see Node._wait_consumers)."""
        try:
            (Path(self.run_dir) / f"{c.id}.gone").touch()
        except OSError:
            pass

    def _summary(self) -> None:
        lines = []
        for c in self.children.values():
            for name, st in c.stats.get("inputs", {}).items():
                issues = [f"{k} {st[k]}" for k in InputStats.ISSUES if st.get(k)]
                if issues:
                    lines.append(f"  {c.id}.{name} ({st['topic']}): received {st['received']}, " + ", ".join(issues))
            if c.stats.get("errors"):
                lines.append(f"  {c.id}: {c.stats['errors']} message(s) rejected with an error")
            if c.died:
                lines.append(f"  {c.id}: died {c.died} time(s), restarted {c.restarts}")
        lines += [f"  gap: {g}" for g in self.gaps]
        say("[supervisor] drops and gaps:\n" + "\n".join(lines) if lines else "[supervisor] no drops, no gaps")
        if self.faults:
            say("[supervisor] faults (a degraded take, exit status 3 unless a node failed):\n"
                + "\n".join(f"  {f}" for f in self.faults))
