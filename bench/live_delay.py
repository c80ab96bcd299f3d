"""Benchmark of the live graph's delay and CPU (issue #28): graphs/live_pose.yaml on the soak's take
(the render walk's cam1 + cam2, 640x480 at 30 fps, played as cameras and looped), run for --seconds
after the first pose reached a VMC receiver in this process, then ended as Ctrl-C ends it. Per run:
vmc's own figures (poses/s of the steady stream, glass-to-pose p50 / p95, the first pose's wait),
each process's CPU (cores, over the --seconds after the first pose settled) and each stage's
messages skipped as stale (an input's max_lag_s) or dropped (latest).

`--base TREE` runs another checkout of the project (its own launch.py and graphs/live_pose.yaml,
with csv_sink in the renderer's place: bench.live.live_graph) alternately with this one,
--rounds times: the machine is shared and its load moves, so the two are compared run by run.

    python bench/live_delay.py --base /work/wt-livebase --rounds 2 --json delay.json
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


def run(tree: Path, work: Path, shared: Path, seconds: float, settle_s: float = 5.0) -> dict:
    import psutil

    work.mkdir(parents=True, exist_ok=True)
    t = soak_take(shared)
    rx = TimedReceiver()
    cmd = [sys.executable, "launch.py", str(live_graph(work, work / "out", tree=tree)), "--no-progress", "--set", "capture.source=video",
           "--set", "capture.speed=1", "--set", "capture.loop=true", "--set", f"capture.left={t['left']}",
           "--set", f"capture.right={t['right']}", "--set", f"triangulate.calibration={t['calibration']}",
           "--set", f"triangulate.cameras=[{', '.join(t['cameras'])}]", "--set", f"vmc.port={rx.port}"]
    load = os.getloadavg()[0]
    with rx, open(work / "log.txt", "w") as log:
        p = subprocess.Popen(cmd, cwd=tree, stdout=log, stderr=subprocess.STDOUT,
                             env={**os.environ, "MOCAP_HOME": str(work), "PYTHONPATH": str(tree)})
        start = time.monotonic()
        while not rx.arrivals and time.monotonic() - start < 300 and p.poll() is None:
            time.sleep(0.5)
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
    return {"tree": str(tree), "exit": code, "load": load, "live": json.loads(m.group(1)) if m else None,
            "cpu": cpu, "cores": round(sum(cpu.values()), 2), "skips": skips}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", help="another checkout of the project, run alternately with this one")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--seconds", type=float, default=30.0, help="the CPU window after the first pose")
    ap.add_argument("--shared", default=str(SHARED))
    ap.add_argument("--json", help="write the runs here")
    ap.add_argument("--work", default="/tmp/live_delay")
    a = ap.parse_args(argv)
    trees = [("head", ROOT)] + ([("base", Path(a.base).resolve())] if a.base else [])
    rows = []
    for r in range(a.rounds):
        for name, tree in (trees if r % 2 == 0 else trees[::-1]):
            row = {"name": name, "round": r, **run(tree, Path(a.work) / f"{name}{r}", Path(a.shared), a.seconds)}
            rows.append(row)
            live = row["live"] or {}
            print(f"{name} round {r}: exit {row['exit']}, load {row['load']:.1f}, {live.get('rate_hz')} poses/s, "
                  f"p50 {live.get('latency_ms_p50')} ms, p95 {live.get('latency_ms_p95')} ms, "
                  f"first pose {live.get('first_pose_s')} s, {row['cores']} cores", flush=True)
            if a.json:
                Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
