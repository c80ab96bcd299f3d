"""Message timing traces: when each node took, handled and published each frame (where live latency goes).

Off unless the environment names a folder (`MOCAP_TRACE=DIR`, inherited by every node process of a
launch): then each node appends one JSON line per event to DIR/<node id>.jsonl, on this machine's
monotonic clock (the one the capture's clock file uses, bus.node.Node.share_clock):

- ``["in", input, stamps, t_recv, t_start, t_end, skipped]``: a message of `input` taken off its
  socket at t_recv, handled from t_start to t_end (`skipped`: dropped as stale, `max_lag_s`);
- ``["out", output, stamps, t]``: a message published at t.

`stamps` are the message's frames' stream stamps, which each stage passes on, so a frame is followed
from its grab (the capture clock: origin + stamp / speed) through every stage. `stage_breakdown` turns
the files into per-stage figures: the queue a frame waited in before a stage took it, the stage's own
handling, and the hold (published after the stage had finished handling the frame: a stage that
waits for later frames by design).
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

TRACE_ENV = "MOCAP_TRACE"
FLUSH_EVERY = 512


class Trace:
    """One node's trace writer (a no-op when `folder` is empty); events are buffered and appended
    every FLUSH_EVERY events and at `close`."""

    def __init__(self, folder: str | None, node_id: str):
        self.path = Path(folder) / f"{node_id}.jsonl" if folder else None
        self._lines: list[str] = []
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)

    @classmethod
    def from_env(cls, node_id: str) -> "Trace":
        return cls(os.environ.get(TRACE_ENV, ""), node_id)

    @property
    def on(self) -> bool:
        return self.path is not None

    @staticmethod
    def stamps_of(msg) -> list[float]:
        s = getattr(msg, "stamps", None)
        return [float(x) for x in np.asarray(s, np.float64).ravel()] if s is not None else [float(msg.stamp)]

    def received(self, name: str, msg, t_recv: float, t_start: float, t_end: float, skipped: bool) -> None:
        self._add(["in", name, self.stamps_of(msg), t_recv, t_start, t_end, bool(skipped)])

    def published(self, output: str, msg) -> None:
        self._add(["out", output, self.stamps_of(msg), time.monotonic()])

    def _add(self, event: list) -> None:
        if self.path is None:
            return
        self._lines.append(json.dumps(event))
        if len(self._lines) >= FLUSH_EVERY:
            self.flush()

    def flush(self) -> None:
        if self.path is None or not self._lines:
            return
        try:
            with open(self.path, "a") as f:
                f.write("\n".join(self._lines) + "\n")
        except OSError:
            pass   # a trace is a measurement aid: never what stops a node
        self._lines.clear()

    close = flush


def read_trace(folder: Path) -> dict:
    """{node id: {"in": {input: [(stamps, t_recv, t_start, t_end, skipped)]}, "out": {output: [(stamps, t)]}}}
    from a trace folder; a line that is not a trace event is ignored (a node killed mid-write)."""
    nodes = {}
    for p in sorted(Path(folder).glob("*.jsonl")):
        n = nodes[p.stem] = {"in": {}, "out": {}}
        for line in p.read_text().splitlines():
            try:
                e = json.loads(line)
                if e[0] == "in":
                    n["in"].setdefault(e[1], []).append((tuple(e[2]), *map(float, e[3:6]), bool(e[6])))
                elif e[0] == "out":
                    n["out"].setdefault(e[1], []).append((tuple(e[2]), float(e[3])))
            except (ValueError, IndexError, TypeError):
                continue
    return nodes


def _first_out(events) -> dict:
    """{stamp: the first time a message holding that frame was published}."""
    out = {}
    for stamps, t in events:
        for s in stamps:
            out.setdefault(round(s, 6), t)
    return out


def _handled(events) -> dict:
    """{stamp: (t_recv, t_start, t_end)} of the messages handled (not skipped), the latest start kept
    where several held one frame (triangulate's cameras: the input that completed the frame)."""
    ins = {}
    for st, t_recv, t_start, t_end, skipped in events:
        if skipped:
            continue
        for s in st:
            s = round(s, 6)
            if s not in ins or t_start > ins[s][1]:
                ins[s] = (t_recv, t_start, t_end)
    return ins


def stage_breakdown(nodes: dict, stages: list[dict], grab, since: float = -np.inf) -> list[dict]:
    """Per stage, over the frames of the last stage grabbed at or after `since` (capture clock) that the
    stage handled and published ("frames").

    A stage: {"node", "name" (default: the node), "input" (an input name, "*" every input, None a source), "output" (None: the
    handling's end, a sink's), "after" (the stages it takes from, by node; empty: the grab)}. Per
    stage the median and p95 ms of: the queue (handling started less the latest of its upstream
    stages' publishes; a source: its publish less the grab, `grab(stamp)` -> monotonic time), the
    handling (its start to the frame's publish or the message's end, whichever is first), the hold
    (the publish after the handling of the frame's own message had ended: a stage waiting for later
    frames by design), and glass-to-output. A stage of several upstream stages is timed from the
    latest of those that had the frame (triangulate: the camera that completed the pair)."""
    done = {}
    for st in stages:
        n = nodes.get(st["node"], {})
        ins = None
        if st["input"] is not None:
            ev = [e for k, v in n.get("in", {}).items() if st["input"] in ("*", k) for e in v]
            ins = _handled(ev)
        if st["output"] is not None:
            out = _first_out(n.get("out", {}).get(st["output"], []))
        else:
            out = {s: v[2] for s, v in (ins or {}).items()}
        done[st.get("name", st["node"])] = (ins, out)
    frames = [s for s in done[_name(stages[-1])][1] if grab(s) >= since]
    rows = []
    for st in stages:
        ins, out = done[_name(st)]
        q, h, hold, total = [], [], [], []
        for s in frames:
            t_out = out.get(s)
            ups = [done[a][1][s] for a in st.get("after", []) if s in done[a][1]]
            if t_out is None or (ins is not None and s not in ins) or (st.get("after") and not ups):
                continue   # not this stage's frame (a frame one camera missed, one skipped as stale)
            total.append(t_out - grab(s))
            if ins is None:
                q.append(t_out - grab(s))
                continue
            _, t_start, t_end = ins[s]
            q.append(t_start - (max(ups) if ups else grab(s)))
            h.append(min(t_out, t_end) - t_start)
            hold.append(max(t_out - t_end, 0.0))
        rows.append({"stage": _name(st), "frames": len(total),
                     **{f"{key}_ms": _pct(v) for key, v in (("queue", q), ("handle", h), ("hold", hold),
                                                           ("glass_to_out", total))}})
    return rows


def _name(stage: dict) -> str:
    return stage.get("name", stage["node"])


def _pct(v) -> tuple[float, float] | None:
    if not v:
        return None
    a = np.asarray(v) * 1000.0
    return float(np.median(a)), float(np.percentile(a, 95))
