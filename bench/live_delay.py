"""Benchmark of the live graph's delay and CPU (issue #28): graphs/live_pose.yaml on the soak's take
(the render walk's cam1 + cam2, 640x480 at 30 fps, played as cameras and looped), run for --seconds
after the first pose reached a VMC receiver in this process, then ended as Ctrl-C ends it. Per run:
vmc's own figures (poses/s of the steady stream, glass-to-pose p50 / p95, the first pose's wait),
each process's CPU (cores, over the --seconds after the first pose settled) and each stage's
messages skipped as stale (an input's max_lag_s) or dropped (latest).

`--base TREE` runs another checkout of the project (its own launch.py and graphs/NAME.yaml, NAME the first of --graphs,
with csv_sink in the renderer's place: bench.live.live_graph) alternately with this one,
--rounds times: the machine is shared and its load moves, so the two are compared run by run.
`--graphs A,B` runs this checkout's graphs/A.yaml and graphs/B.yaml alternately the same way.
`--trace`: every node's message timings (bus.trace) and, per run, where glass-to-pose goes:
each stage's queue, handling and hold from the frames' grab to the pose sent (`breakdown`).

    python bench/live_delay.py --base /work/wt-livebase --rounds 2 --json delay.json
    python bench/live_delay.py --graphs live_pose,live_fast --rounds 2 --trace --json delay.json
"""
from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.live import SHARED, TimedReceiver, _graph_processes, live_graph, soak_take  # noqa: E402

_VMC_LIVE = re.compile(r"\[vmc\] INFO live: (\{.*\})")
_SKIPS = re.compile(r"^  (\S+) \(\S+\): received (\d+)(.*)$")


def vmc_chain(graph_path: Path, sink: str = "vmc") -> list[dict]:
    """bus.trace.stage_breakdown's stages from the capture to `sink` (the VMC sender), upstream first,
    following each node's inputs back through the graph."""
    from bus.graph import load_graph

    nodes = load_graph(graph_path, check=False).nodes
    order: list[dict] = []

    def visit(nid: str, output: str | None) -> str:
        name = nid if nodes[nid].inputs else f"{nid}/{output}"     # a source: one stage an output
        if any(st["name"] == name for st in order):
            return name
        after = [visit(i.source_node, i.source_output) for i in nodes[nid].inputs.values()]
        order.append({"name": name, "node": nid, "input": "*" if nodes[nid].inputs else None,
                      "output": output, "after": after})
        return name

    visit(sink, None)
    return order


def breakdown(trace_dir: Path, graph_path: Path, clock: dict, since: float) -> list[dict]:
    """Where glass-to-pose goes in a traced run (bus.trace.stage_breakdown over vmc_chain)."""
    from bus.trace import read_trace, stage_breakdown

    def grab(s):
        return clock["origin"] + s / clock["speed"]

    return stage_breakdown(read_trace(trace_dir), vmc_chain(graph_path), grab, since)


def run(tree: Path, work: Path, shared: Path, seconds: float, settle_s: float = 5.0, graph: str = "live_pose",
        trace: bool = False) -> dict:
    import psutil

    from bench.live import _run_clock

    work.mkdir(parents=True, exist_ok=True)
    t = soak_take(shared)
    rx = TimedReceiver()
    gpath = live_graph(work, work / "out", tree=tree, graph=graph)
    env = {**os.environ, "MOCAP_HOME": str(work), "PYTHONPATH": str(tree)}
    if trace:
        env["MOCAP_TRACE"] = str(work / "trace")
    cmd = [sys.executable, "launch.py", str(gpath), "--no-progress", "--set", "capture.source=video",
           "--set", "capture.speed=1", "--set", "capture.loop=true", "--set", f"capture.left={t['left']}",
           "--set", f"capture.right={t['right']}", "--set", f"triangulate.calibration={t['calibration']}",
           "--set", f"triangulate.cameras=[{', '.join(t['cameras'])}]", "--set", f"vmc.port={rx.port}"]
    load = os.getloadavg()[0]
    with rx, open(work / "log.txt", "w") as log:
        p = subprocess.Popen(cmd, cwd=tree, stdout=log, stderr=subprocess.STDOUT, env=env)
        start = time.monotonic()
        kept: dict = {}
        while not rx.arrivals and time.monotonic() - start < 300 and p.poll() is None:
            kept = kept or _run_clock(p.pid)
            time.sleep(0.5)
        first_pose = time.monotonic()
        kept = kept or _run_clock(p.pid)
        time.sleep(settle_s)
        procs = _graph_processes(p.pid)
        procs.pop("run_dir", None)
        c0 = {k: sum(pr.cpu_times()[:2]) for k, pr in procs.items()}
        t0 = time.monotonic()
        time.sleep(seconds)
        dt = time.monotonic() - t0
        cpu = {}
        for k, pr in procs.items():
            try:
                cpu[k] = round((sum(pr.cpu_times()[:2]) - c0[k]) / dt, 3)
            except psutil.Error:
                pass
        p.send_signal(signal.SIGINT)
        try:
            code = p.wait(timeout=300)
        except subprocess.TimeoutExpired:
            p.kill()
            code = p.wait()
    text = (work / "log.txt").read_text()
    m = _VMC_LIVE.search(text)
    skips = {}
    for line in text.split("[supervisor] drops and gaps:")[-1].splitlines():
        g = _SKIPS.match(line)
        if g:
            skips[g.group(1)] = {"received": int(g.group(2)), **{k: int(v) for k, v in
                                                                 re.findall(r"(stale|dropped|missing) (\d+)", g.group(3))}}
    out = {"tree": str(tree), "graph": graph, "exit": code, "load": load,
           "live": json.loads(m.group(1)) if m else None, "cpu": cpu, "cores": round(sum(cpu.values()), 2),
           "skips": skips}
    if trace and kept.get("clock") and (work / "trace").exists():
        # the steady stream: frames grabbed after the first pose arrived and the settling
        out["breakdown"] = breakdown(work / "trace", gpath, kept["clock"], first_pose + settle_s)
    return out


def format_stage(b: dict) -> str:
    def ms(key):
        v = b.get(key)
        return "-" if v is None else f"{v[0]:.0f} / {v[1]:.0f}"

    return (f"| {b['stage']} | {ms('queue_ms')} | {ms('handle_ms')} | {ms('hold_ms')} | {ms('glass_to_out_ms')} | "
            f"{b['frames']} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", help="another checkout of the project, run alternately with this one")
    ap.add_argument("--graphs", default="live_pose", help="graphs/NAME.yaml of this checkout, comma-separated, "
                                                          "run alternately")
    ap.add_argument("--trace", action="store_true", help="trace the nodes' message timings: each run's breakdown")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--seconds", type=float, default=30.0, help="the CPU window after the first pose")
    ap.add_argument("--shared", default=str(SHARED))
    ap.add_argument("--json", help="write the runs here")
    ap.add_argument("--work", default="/tmp/live_delay")
    a = ap.parse_args(argv)
    graphs = a.graphs.split(",")
    trees = [(g if len(graphs) > 1 else "head", ROOT, g) for g in graphs]
    # the base runs this checkout's graph by its name (the first of --graphs)
    trees += [("base", Path(a.base).resolve(), graphs[0])] if a.base else []
    rows = []
    for r in range(a.rounds):
        for name, tree, graph in (trees if r % 2 == 0 else trees[::-1]):
            row = {"name": name, "round": r, **run(tree, Path(a.work) / f"{name}{r}", Path(a.shared), a.seconds,
                                                   graph=graph, trace=a.trace)}
            rows.append(row)
            live = row["live"] or {}
            print(f"{name} round {r}: exit {row['exit']}, load {row['load']:.1f}, {live.get('rate_hz')} poses/s, "
                  f"p50 {live.get('latency_ms_p50')} ms, p95 {live.get('latency_ms_p95')} ms, "
                  f"first pose {live.get('first_pose_s')} s, {row['cores']} cores", flush=True)
            for b in row.get("breakdown", []):
                print("   ", format_stage(b), flush=True)
            if a.json:
                Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
