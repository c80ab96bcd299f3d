"""The node base class and its process runtime.

A node is a small class (like rclpy's minimal publisher/subscriber): it declares `inputs`,
`outputs` and typed `params`, gets `on_message(input, msg)` per message, calls `publish`, and
flushes in `on_end()` at end of stream. A source overrides `run()` instead and returns when its
stream ends. The base does the rest: sockets, waiting for subscribers, decoding and checking every
message (a malformed one is logged, counted and skipped), seq bookkeeping, end-of-stream
propagation, SIGINT/SIGTERM (stop, flush, send end-of-stream; a second signal gives up waiting),
and status reports to the supervisor.

The end of a stream, in order: the node flushes (`on_end`), waits (bounded) for any consumer that
is down to subscribe again, sends end-of-stream on every output, and exits only once every
consumer has taken it (a consumer unsubscribes from a topic on its end-of-stream; see
`Publisher.drain`), so nothing still queued is lost at exit. A node whose `setup` fails sends
end-of-stream with reason "failed", so its consumers finish instead of waiting. The seq counters
live in a small shared file (`SeqState`) that outlives a SIGKILL, for exact gap accounting.

Every node module ends with `if __name__ == "__main__": main(TheNode)`, so any node can be
started alone: `python -m nodes.scaler --id scaler --set warmup_s=2 --input effectors=length/effectors`.
"""
from __future__ import annotations

import argparse
import gc
import json
import logging
import mmap
import os
import signal
import struct
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import zmq

from msgs import EndOfStream, Message, MessageError, decode, encode, peek_stamp

from .params import ParamError, parse_value, resolve_params
from .trace import Trace
from .transport import (LATEST, RELIABLE, RELIABLE_HWM, CurveKeys, InputStats, LocalSubscription, Publisher,
                        Subscription)

STATS_PERIOD_S = 0.5
SUBSCRIBER_WAIT_S = 60.0
EOS_WAIT_S = 15.0
# In the run's folder: the faults the nodes report (Node.fault), one JSON object a line.
FAULTS_FILE = "faults.jsonl"
# In the run's folder: the capture's clock (Node.share_clock, Node.capture_clock), JSON.
CLOCK_FILE = "clock.json"
CLOCK_RECHECK_S = 0.5


def append_fault(run_dir: str, node: str, text: str, **data) -> None:
    """One fault as a JSON line of the run's faults file (what Node.run_faults reads); OSError when
    it cannot be written."""
    with open(Path(run_dir) / FAULTS_FILE, "a") as f:
        f.write(json.dumps({"node": node, "text": text, **data}) + "\n")


_Q = struct.Struct("<q")  # at the end, how long to wait for a (respawning) consumer to subscribe again


class SeqState:
    """The seq counters of a running node in a small shared file (mmap), updated per message.

    One int64 per input (the last seq fully handled) then one per output (messages sent), in
    name order. A node killed with SIGKILL cannot report anything, but the kernel keeps what it
    wrote to a shared mapping: the supervisor reads this file to restart the node's outputs at
    the right seq and to report exactly which input messages were lost while it was down.
    """

    def __init__(self, path: str, inputs, outputs, create: bool = True):
        self.inputs, self.outputs = sorted(inputs), sorted(outputs)
        self.slot = {("in", n): i for i, n in enumerate(self.inputs)}
        self.slot.update({("out", n): len(self.inputs) + i for i, n in enumerate(self.outputs)})
        self.size = 8 * max(len(self.slot), 1)
        flags = os.O_RDWR | (os.O_CREAT if create else 0)
        fd = os.open(path, flags, 0o600)
        try:
            if os.fstat(fd).st_size != self.size:
                os.ftruncate(fd, self.size)
            self._mm = mmap.mmap(fd, self.size)
        finally:
            os.close(fd)

    def set(self, kind: str, name: str, value: int) -> None:
        _Q.pack_into(self._mm, 8 * self.slot[(kind, name)], value)

    def read(self) -> dict:
        vals = struct.unpack_from(f"<{len(self.slot)}q", self._mm, 0) if self.slot else ()
        return {"inputs": {n: vals[i] for (k, n), i in self.slot.items() if k == "in"},
                "outputs": {n: vals[i] for (k, n), i in self.slot.items() if k == "out"}}

    def close(self) -> None:
        self._mm.close()


@dataclass(frozen=True)
class Input:
    """An input declaration: its message type and whether the graph must connect it."""

    type: type
    required: bool = True


class Node:
    type_name: ClassVar[str] = "node"
    inputs: ClassVar[dict] = {}    # name -> Message subclass or Input
    outputs: ClassVar[dict] = {}   # name -> Message subclass
    params: ClassVar[dict] = {}    # name -> Param
    # Messages a reliable consumer's pipe holds before publish waits for it (a node of large
    # messages, e.g. images, lowers it so a slow consumer holds it back early).
    reliable_hwm: ClassVar[int] = RELIABLE_HWM
    # `--compose` (bus.graph.compose) may put it in one process with the graph's other stages
    composable: ClassVar[bool] = True

    # ---- declarations (overridable for nodes whose ports depend on the graph) ----------
    @classmethod
    def input_types(cls, spec=None) -> dict:
        return {k: (v.type, v.required) if isinstance(v, Input) else (v, True) for k, v in cls.inputs.items()}

    @classmethod
    def output_types(cls, spec=None) -> dict:
        return dict(cls.outputs)

    # ---- hooks ---------------------------------------------------------------------------
    def setup(self) -> None:
        """Called once before the graph goes live (open files, load calibration)."""

    def on_message(self, input_name: str, msg: Message) -> None:
        """One decoded, checked message on `input_name`."""

    def on_input_end(self, input_name: str) -> None:
        """End of stream on one input."""

    def on_end(self) -> None:
        """Every input has ended (or the node is stopping): flush what is buffered."""

    def run(self) -> None:
        """Sources only: produce the stream, publish, return at its end. Check `self.stopping`."""

    # ---- runtime ---------------------------------------------------------------------------
    def __init__(self, spec: dict, context: zmq.Context | None = None):
        self.spec = spec
        self.id = spec["id"]
        self.log = logging.getLogger(self.id)
        self.p = resolve_params(self.params, spec.get("params", {}), f"node {self.id!r}")
        self.ctx = context or zmq.Context.instance()
        self.stopping = False
        self.errors = 0
        self._in_types = self.input_types(spec)
        self._out_types = self.output_types(spec)
        self._seq = {o: int(spec.get("seq_start", {}).get(o, 0)) for o in self._out_types}
        self._frames_out = {o: 0 for o in self._out_types}
        self._topics = {o: spec.get("outputs", {}).get(o, {}).get("topic", f"{self.id}/{o}") for o in self._out_types}
        self._keys = CurveKeys.load_or_create(spec["keys"]) if spec.get("keys") else None
        self._signals = 0
        ep = spec.get("endpoints")
        self._publisher = None
        if ep and self._out_types:
            self._publisher = Publisher(self.ctx, ep["bind_reliable"], ep["bind_latest"], self._keys,
                                        self.reliable_hwm)
            self._publisher.stop_requested = lambda: self.stopping
        self._subs: dict[str, Subscription] = {}
        self._max_lag = {n: float(i["max_lag_s"]) for n, i in spec.get("inputs", {}).items() if i.get("max_lag_s")}
        resume = spec.get("resume", {})
        # A node composed with others in one process (bus.container): the container sets these; its
        # inputs from them have no socket, its outputs to them are handed over in the process.
        self._container = None
        self._local_out: dict = {}     # output -> [(consumer Node, input name)]
        for name, ispec in spec.get("inputs", {}).items():
            if ispec.get("local"):
                self._subs[name] = sub = LocalSubscription(name, ispec["topic"], ispec.get("mode", RELIABLE))
            else:
                sub = self._subs[name] = Subscription(self.ctx, name, ispec["topic"], ispec["endpoint"],
                                                      ispec.get("mode", RELIABLE), ispec.get("queue", 2),
                                                      self._keys)
            last = resume.get(name)
            if isinstance(last, int) and last >= 0:  # a respawn: go on from where the last one stopped
                sub.stats.first_seq = sub.stats.last_seq = last
        self._state = None
        self._handling = None  # (input, seq) of the message on_message is handling
        if spec.get("state"):
            self._state = SeqState(spec["state"], self._subs, self._out_types)
            for o in self._out_types:
                self._state.set("out", o, self._seq[o])
            for n, sub in self._subs.items():
                self._state.set("in", n, sub.stats.last_seq)
        self._control = None
        if spec.get("control"):
            self._control = self.ctx.socket(zmq.PUSH)
            self._control.linger = 2000
            self._control.sndhwm = 100
            self._control.connect(spec["control"])
        self._last_stats = 0.0
        self._malformed_logged = 0
        self._error_logged = 0
        self._total: int | None = None
        self._trace = Trace.from_env(self.id)   # off unless MOCAP_TRACE names a folder (bus.trace)

    def publish(self, output: str, msg: Message) -> None:
        """Send `msg` on an output; its seq is set here (per-topic, from 0, no gaps).

        A message that does not fit its schema raises MessageError and uses up no seq. Arrays
        of more than 64 KiB (images) go out from their own memory: do not modify them afterwards.
        """
        seq = msg.seq = self._seq[output]
        topic = self._topics[output]
        frames = encode(msg, topic)
        self._seq[output] = seq + 1
        if self._state is not None:
            # Written before the send, with the input message being handled: a SIGKILL between
            # the two then loses this seq (a gap downstream) rather than sending it twice, and the
            # input message counts as handled, not also as missed while the node was down.
            self._state.set("out", output, self._seq[output])
            if self._handling is not None:
                self._state.set("in", *self._handling)
        if self._publisher is not None:
            self._publisher.send(topic, frames)
        if self._trace.on:
            self._trace.published(output, msg)
        self._frames_out[output] += msg.frames()
        if output in self._local_out:   # consumers in this process: the same frames, decoded there
            self._container.hand_over(self._local_out[output], frames)
        self._maybe_report()

    def set_total(self, frames: int | None) -> None:
        """Sources: how many frames the stream will have (progress display)."""
        self._total = frames

    def pace(self, stamp: float, speed: float, t0: list) -> None:
        """Sleep until `stamp` (seconds of the stream) at `speed` (0 = no waiting); t0 = [start]."""
        if speed <= 0:
            return
        if not t0:
            t0.append(time.monotonic() - stamp / speed)
        delay = t0[0] + stamp / speed - time.monotonic()
        while delay > 0 and not self.stopping:
            time.sleep(min(delay, 0.1))
            delay = t0[0] + stamp / speed - time.monotonic()

    def report(self, event: str, **data) -> None:
        if self._control is None:
            return
        try:
            self._control.send(json.dumps({"node": self.id, "event": event, "pid": os.getpid(), **data}).encode(),
                               zmq.NOBLOCK)
        except zmq.Again:
            pass

    def fault(self, text: str, **data) -> None:
        """A fault of the take that the run goes on through, degraded (a camera that stopped,
        frames lost, a limb never seen): logged as a warning, reported to the supervisor (the
        run's exit status is then 3 unless something failed) and appended to the run's faults
        file (FAULTS_FILE, JSON lines: append_fault), which a sink reads for its report
        (`run_faults`). `text` names the file, camera and frames."""
        self.log.warning("fault: %s", text)
        self.report("fault", text=text, **data)
        d = self.spec.get("gone_dir")
        if d:
            try:
                append_fault(d, self.id, text, **data)
            except OSError as e:
                self.log.warning("cannot append to the run's faults file: %s", e)

    def run_faults(self) -> list[dict]:
        """The faults the run's nodes have reported so far ({"node", "text", ...}; see `fault`)."""
        d = self.spec.get("gone_dir")
        path = Path(d) / FAULTS_FILE if d else None
        if path is None or not path.exists():
            return []
        out = []
        for line in path.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except ValueError:
                pass
        return out

    def share_clock(self, origin: float | None, speed: float, frame_period_s: float | None,
                    first_stamp: float = 0.0) -> None:
        """A live source: where its stream's time 0 is on this machine's monotonic clock
        (time.monotonic, one clock for every process of the machine) and the speed its stamps run
        at, written to the run's folder (CLOCK_FILE) so that a later node can tell when a frame of a
        given stamp was grabbed (`capture_clock`; glass-to-pose latency). `frame_period_s`: the
        stream's frame period in its own seconds (None: not known); `first_stamp`: its first frame's
        stamp. A stream played flat out
        (speed 0, origin None) has no clock and writes none."""
        d = self.spec.get("gone_dir")
        if not d or origin is None or speed <= 0:
            return
        path = Path(d) / CLOCK_FILE
        try:
            self._shared_clock = {"node": self.id, "origin": float(origin), "speed": float(speed),
                                  "frame_period_s": None if frame_period_s is None else float(frame_period_s),
                                  "first_stamp": float(first_stamp)}
            self._write_clock(path, self._shared_clock)
        except OSError as e:
            self.log.warning("cannot write the run's clock file: %s", e)

    @staticmethod
    def _write_clock(path: Path, clock: dict) -> None:
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(clock))
        os.replace(tmp, path)   # a reader sees the whole file or none

    def _end_clock(self) -> None:
        """A source that shared the capture clock has finished: its file says so (`capture_ended`)."""
        clock = getattr(self, "_shared_clock", None)
        if clock is None or clock.get("ended"):
            return
        clock["ended"] = True
        try:
            self._write_clock(Path(self.spec["gone_dir"]) / CLOCK_FILE, clock)
        except OSError as e:
            self.log.warning("cannot write the run's clock file: %s", e)

    def _behind(self, msg, newest: float, max_lag_s: float) -> bool:
        """Live: the message is more than `max_lag_s` (wall seconds) of the stream behind the newest one
        of its input already waiting (an input's `max_lag_s`), while the capture still runs. A live
        stage behind its cameras on a loaded machine then skips such frames, as the detectors do,
        instead of queueing them (with every stage taking every frame the glass-to-pose delay grew
        without end); the newest is never skipped, so a slow machine still gets its poses. Once the
        capture has ended (the take's end flowing down) nothing is skipped, and without a capture
        clock (offline, a replay fed flat out) never."""
        clock = self.capture_clock()
        if clock is None or self.capture_ended():
            return False
        return (newest - float(msg.stamp)) / clock["speed"] > max_lag_s

    def _read_clock_file(self, checked: str) -> dict | None:
        """The run's clock file (CLOCK_FILE) as a mapping, read at most every CLOCK_RECHECK_S per
        caller (`checked`: the attribute holding when that caller last looked); None when there is
        none, it is not time to look again, or it cannot be read."""
        now = time.monotonic()
        d = self.spec.get("gone_dir")
        if not d or now - getattr(self, checked, -1e9) < CLOCK_RECHECK_S:
            return None
        setattr(self, checked, now)
        try:
            c = json.loads((Path(d) / CLOCK_FILE).read_text())
        except (OSError, ValueError):
            return None
        return c if isinstance(c, dict) else None

    def capture_ended(self) -> bool:
        """The live source that shares the capture clock has finished (its clock file says so)."""
        if not getattr(self, "_clock_ended", False):
            c = self._read_clock_file("_ended_checked")
            self._clock_ended = bool(c and c.get("ended"))
        return self._clock_ended

    def capture_clock(self) -> dict | None:
        """The run's capture clock ({"origin", "speed", "frame_period_s", "first_stamp"}, see `share_clock`), None
        while there is none: an offline run, a capture on another machine, or not started yet
        (looked for again at most every CLOCK_RECHECK_S)."""
        if getattr(self, "_clock", None) is None:
            c = self._read_clock_file("_clock_checked")
            if c and all(isinstance(c.get(k), (int, float)) for k in ("origin", "speed")) and c["speed"] > 0:
                self._clock = c
        return getattr(self, "_clock", None)

    def stats(self) -> dict:
        return {"inputs": {n: s.stats.as_dict() for n, s in self._subs.items()},
                "outputs": {self._topics[o]: {"sent": self._seq[o], "last_seq": self._seq[o] - 1,
                                              "frames": self._frames_out[o]} for o in self._out_types},
                "errors": self.errors, "total": self._total}

    def _maybe_report(self, force: bool = False) -> None:
        now = time.monotonic()
        if force or now - self._last_stats > STATS_PERIOD_S:
            self._last_stats = now
            self.report("stats", **self.stats())

    def _on_signal(self, signum, frame):
        self._signals += 1
        if self._signals > 1:
            self.stopping = True  # again: give up waiting (back-pressure, end-of-stream delivery)
            return
        self.stopping = True
        self.log.info("stopping on %s: flushing", signal.Signals(signum).name)

    def _expected_subscribers(self) -> dict:
        expected = {}
        for o, ospec in self.spec.get("outputs", {}).items():
            for mode in (RELIABLE, LATEST):
                k = ospec.get("expect", {}).get(mode, 0)
                if k:
                    expected[(ospec["topic"], mode)] = k
        return expected

    def _gone(self) -> set:
        """Consumers the supervisor has given up on (failed, not respawned): nobody to wait for."""
        d = self.spec.get("gone_dir")
        if not d:
            return set()
        try:
            return {f[:-5] for f in os.listdir(d) if f.endswith(".gone")}
        except OSError:
            return set()

    def _wait_consumers(self, timeout: float, stop) -> dict:
        """Wait until each output has its expected subscribers, except those of consumers that are
        gone for good; returns the shortfall left."""
        expected = self._expected_subscribers()
        if self._publisher is None or not expected:
            return {}
        consumers = {ospec["topic"]: ospec.get("consumers", {}) for ospec in self.spec.get("outputs", {}).values()}
        deadline = time.monotonic() + timeout
        while True:
            short = self._publisher.wait_for(expected, min(0.2, max(deadline - time.monotonic(), 0)), stop)
            if short:
                gone = self._gone()
                if gone:
                    for (topic, mode), n in list(short.items()):
                        k = sum(1 for c in consumers.get(topic, {}).get(mode, []) if c in gone)
                        if k >= n:
                            del short[(topic, mode)]
            if not short or stop() or time.monotonic() >= deadline:
                return short

    def _wait_for_subscribers(self) -> None:
        short = self._wait_consumers(self.spec.get("subscriber_wait_s", SUBSCRIBER_WAIT_S), lambda: self.stopping)
        if short and not self.stopping:
            self.log.warning("going live without every subscriber: missing %s", short)

    def _handle(self, name: str, sub: Subscription, frames, newest: float | None = None,
                t_recv: float | None = None) -> None:
        """One message of input `name`; `newest`: the stamp of a newer one of it already waiting;
        `t_recv`: when it was taken off its socket (the trace's, bus.trace)."""
        if sub.stats.eos:  # still in flight after end-of-stream (a repeated one on latest): ignore
            return
        t_start = time.monotonic() if self._trace.on else 0.0
        itype = self._in_types[name][0]
        try:
            msg = decode(frames, itype, sub.topic)
        except Exception as e:  # MessageError; anything else would be a codec bug: never fatal
            sub.stats.malformed += 1
            if self._malformed_logged < 20 or sub.stats.malformed % 1000 == 0:
                self._malformed_logged += 1
                detail = "" if isinstance(e, MessageError) else f" (unexpected {type(e).__name__})"
                self.log.warning("malformed message #%d on input %s: %s%s", sub.stats.malformed, name, e, detail)
            return
        first = sub.stats.received == 0
        skipped = sub.stats.observe(msg.seq, sub.discarded)
        sub.discarded = 0
        if first:
            self.report("first", input=name, topic=sub.topic, seq=msg.seq)
        if skipped:
            self.log.warning("input %s (%s): %d message(s) missing before seq %d", name, sub.topic, skipped, msg.seq)
        if isinstance(msg, EndOfStream):
            # The marker takes the seq after the last data message, so observe() has already
            # counted any lost tail; it is not data itself.
            sub.stats.received -= 1
            sub.stats.last_seq = msg.last_seq
            sub.stats.eos = True
            sub.unsubscribe()
            if self._state is not None:
                self._state.set("in", name, msg.last_seq)
            self.on_input_end(name)
            return
        if newest is not None and self._behind(msg, newest, self._max_lag[name]):
            sub.stats.received -= 1
            sub.stats.stale += 1
            if self._state is not None:
                self._state.set("in", name, msg.seq)
            if self._trace.on:
                self._trace.received(name, msg, t_recv or t_start, t_start, time.monotonic(), True)
            return
        sub.stats.frames += msg.frames()
        self._handling = (name, msg.seq)
        try:
            self.on_message(name, msg)
        except Exception as e:  # a bad message or a bug: log, count, go on
            self.errors += 1
            if self._error_logged < 20:
                self._error_logged += 1
                detail = "" if isinstance(e, ValueError) else "\n" + traceback.format_exc()
                self.log.error("input %s topic %s seq %d: %s: %s%s", name, sub.topic, msg.seq,
                               type(e).__name__, e, detail)
        self._handling = None
        if self._trace.on:
            self._trace.received(name, msg, t_recv or t_start, t_start, time.monotonic(), False)
        if self._state is not None:
            self._state.set("in", name, msg.seq)
        self._maybe_report()

    def _end_inputs_ended_upstream(self) -> None:
        """A respawn whose upstream already finished: that input will never see its end-of-stream."""
        for name, last in self.spec.get("ended_inputs", {}).items():
            sub = self._subs.get(name)
            if sub is None or sub.stats.eos:
                continue
            lost = max(int(last) - sub.stats.last_seq, 0)
            if lost:
                sub.stats.gaps += 1
                sub.stats.missing += lost
                self.log.warning("input %s (%s): its publisher finished while this node was down; "
                                 "%d message(s) missing after seq %d", name, sub.topic, lost, sub.stats.last_seq)
            sub.stats.last_seq = max(sub.stats.last_seq, int(last))
            sub.stats.eos = True
            self.on_input_end(name)

    def _loop(self) -> None:
        poller = zmq.Poller()
        for s in self._subs.values():
            poller.register(s.socket, zmq.POLLIN)
        by_socket = {s.socket: (n, s) for n, s in self._subs.items()}
        subs = list(self._subs.values())
        self._end_inputs_ended_upstream()
        while not self.stopping and not all(s.stats.eos for s in subs):
            events = poller.poll(100)
            for sock, _ in events:
                name, sub = by_socket[sock]
                batch = sub.recv_ready()
                t_recv = time.monotonic()
                newest = peek_stamp(batch[-1]) if len(batch) > 1 and name in self._max_lag else None
                for k, frames in enumerate(batch):
                    self._handle(name, sub, frames, None if k + 1 == len(batch) else newest, t_recv)
            self._maybe_report()

    def _await_consumers(self) -> None:
        """Before end-of-stream: a consumer that is down (being respawned) gets time to come back."""
        expected = self._expected_subscribers()
        if self._publisher is None or not expected:
            return
        self._publisher.poll_subscriptions()
        if all(self._publisher.count(*k) >= n for k, n in expected.items()):
            return
        short = self._wait_consumers(0.0, lambda: self._signals > 1)  # the gone ones aside
        if not short:
            return
        self.log.info("waiting up to %.0f s for %s to subscribe again before end-of-stream", EOS_WAIT_S, short)
        short = self._wait_consumers(EOS_WAIT_S, lambda: self._signals > 1)
        if short:
            self.log.warning("sending end-of-stream without %s", short)

    def _finish(self, reason: str, flush: bool = True) -> str | None:
        """Flush, then end-of-stream on every output; returns why the flush failed (None: it did not)."""
        failed = None
        self._end_clock()
        if flush:
            self.report("flushing")     # the supervisor waits for a flush in progress (a take's end)
            try:
                self.on_end()
            except Exception as e:
                self.errors += 1
                failed = f"{type(e).__name__}: {e}"
                # bad input (ValueError, OSError) is said plainly; anything else is a bug: with its traceback
                plain = isinstance(e, (ValueError, OSError))
                self.log.error("flush failed: %s%s", failed, "" if plain else "\n" + traceback.format_exc())
        ends = {o: encode(EndOfStream(seq=self._seq[o], stamp=0.0, last_seq=self._seq[o] - 1, reason=reason),
                          self._topics[o]) for o in self._out_types}
        for o in self._local_out:       # consumers in this process (bus.container)
            self._container.hand_over(self._local_out[o], ends[o])
        if self._publisher is None:
            return failed
        # Let end-of-stream through back-pressure; only a second signal gives up on it.
        stopping, self.stopping = self.stopping, self._signals > 1
        try:
            self._await_consumers()
            for o in self._out_types:
                self._publisher.send_final(self._topics[o], ends[o])
        except zmq.Again:
            self.log.warning("stopped again: end-of-stream not sent to every consumer")
        self.stopping = stopping
        return failed

    def summary_line(self) -> str:
        """One line of what went in and out (logged at the end; tests and people read it)."""
        parts = []
        for n, s in self._subs.items():
            st = s.stats
            extra = "".join(f", {k} {getattr(st, k)}" for k in InputStats.ISSUES if getattr(st, k))
            parts.append(f"in {n} ({st.topic}): received {st.received}{extra}")
        for o in self._out_types:
            parts.append(f"out {self._topics[o]}: sent {self._seq[o]}")
        if self.errors:
            parts.append(f"errors {self.errors}")
        return "; ".join(parts) or "no inputs or outputs"

    def serve(self) -> int:
        """Run the node to the end of its stream; returns the process exit status."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)
        if not self._setup():
            # The consumers are told too (end-of-stream, reason "failed"), so they finish instead
            # of waiting for a stream that will never come.
            self._wait_for_subscribers()
            self._finish("failed", flush=False)
            self.close()
            return 1
        # Everything made so far (modules, the clip, calibration) lives as long as the process:
        # keep the garbage collector from walking it again and again on the message path.
        gc.freeze()
        self._wait_for_subscribers()
        self.report("ready")
        reason = "done"
        try:
            if self._subs:
                self._loop()
            else:
                self.run()
            if self.stopping:
                reason = "stopped"
        except zmq.Again:
            reason = "stopped"
        except Exception as e:
            self._crashed(e)
            return 1
        status = self._end_run(reason)
        self.close()
        return status

    def _setup(self) -> bool:
        """`setup`, a failure logged and reported (phase "setup"); False when it failed."""
        try:
            self.setup()
        except Exception as e:
            self.log.error("setup failed: %s: %s", type(e).__name__, e)
            if not isinstance(e, (ValueError, OSError)):
                self.log.error("%s", traceback.format_exc())
            self.report("failed", reason=str(e), phase="setup")
            return False
        return True

    def _crashed(self, e: Exception) -> None:
        """The node's loop raised (a bug, not a bad message): logged, reported, end-of-stream "failed"."""
        self.log.error("%s: %s\n%s", type(e).__name__, e, traceback.format_exc())
        self.report("failed", reason=str(e))
        self._finish("failed")

    def _end_run(self, reason: str) -> int:
        """The end of the node's stream: flush, end-of-stream, its summary and report; the exit status."""
        # An offline stage works at its flush: one that fails there has lost the whole clip, which
        # is a failed node (exit 1), not a counted bad message.
        failed = self._finish(reason)
        self.log.info("%s: %s", reason, self.summary_line())
        self._maybe_report(force=True)
        if failed is not None:
            self.report("failed", reason=failed, phase="flush")
            return 1
        self.report("done", reason=reason, **self.stats())
        return 0

    def close(self) -> None:
        self._trace.close()
        if self._publisher is not None:
            # Exit only once every consumer has taken its end-of-stream (or gone).
            left = self._publisher.drain(list(self._topics.values()), lambda: self._signals > 1)
            if left:
                self.log.warning("exiting while %s still subscribe (end-of-stream may not have reached them)", left)
            self._publisher.close(linger_ms=0 if left else 1000)
        for s in self._subs.values():
            s.close()
        if self._control is not None:
            self._control.close()
        if self._state is not None:
            self._state.close()


def setup_logging(node_id: str) -> None:
    logging.basicConfig(level=os.environ.get("MOCAP_LOG", "INFO"), stream=sys.stderr,
                        format="%(levelname)s %(message)s")


def run_spec(cls: type[Node], spec: dict) -> int:
    setup_logging(spec["id"])
    try:
        node = cls(spec)
    except (ParamError, OSError, zmq.ZMQError, ValueError) as e:
        logging.getLogger(spec["id"]).error("cannot start: %s", e)
        return 2
    return node.serve()


def main(cls: type[Node], argv=None) -> int:
    """Start one node alone: its parameters with --set, its inputs with --input."""
    ap = argparse.ArgumentParser(prog=f"python -m nodes.{cls.type_name}",
                                 description=(cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else None,
                                 epilog="parameters:\n" + "\n".join(
                                     f"  {n} ({p.type.__name__}, default {p.default!r}) {p.help}"
                                     for n, p in cls.params.items()),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--id", default=cls.type_name, help="node id (its topics are ID/output)")
    ap.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE")
    ap.add_argument("--input", action="append", default=[], metavar="NAME=NODE/OUTPUT[@ENDPOINT]",
                    help="connect an input; the endpoint defaults to NODE's ipc endpoint in --run-dir")
    ap.add_argument("--mode", choices=[RELIABLE, LATEST], default=RELIABLE)
    ap.add_argument("--run-dir", default=os.environ.get("MOCAP_RUN_DIR", f"/tmp/mocap-{os.getuid()}"))
    ap.add_argument("--wait-subscribers", type=int, default=0,
                    help="wait for this many subscribers on each output before going live")
    a = ap.parse_args(argv)
    os.makedirs(a.run_dir, exist_ok=True)
    params = {}
    for s in a.set:
        k, eq, v = s.partition("=")
        if not eq:
            ap.error(f"--set {s!r}: expected PARAM=VALUE")
        params[k] = parse_value(v)
    inputs = {}
    for s in a.input:
        name, eq, src = s.partition("=")
        src, at, ep = src.partition("@")
        if not eq or src.count("/") != 1:
            ap.error(f"--input {s!r}: expected NAME=NODE/OUTPUT")
        node = src.split("/")[0]
        suffix = ".r" if a.mode == RELIABLE else ".l"
        inputs[name] = {"topic": src, "endpoint": ep or f"ipc://{a.run_dir}/{node}{suffix}", "mode": a.mode, "queue": 2}
    base = f"ipc://{a.run_dir}/{a.id}"
    spec = {"id": a.id, "type": cls.type_name, "params": params, "inputs": inputs,
            "outputs": {o: {"topic": f"{a.id}/{o}", "expect": {RELIABLE: a.wait_subscribers}}
                        for o in cls.output_types()},
            "endpoints": {"reliable": base + ".r", "latest": base + ".l",
                          "bind_reliable": base + ".r", "bind_latest": base + ".l"},
            "control": None}
    return run_spec(cls, spec)
