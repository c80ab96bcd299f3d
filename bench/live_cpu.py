"""The live graph's Python stages' CPU per message, node by node, on a logged live take (issue #28).

    python bench/live_cpu.py --log take.mcap [--base ../wt-base] [--rounds 3] [--profile ik] [--json J]

Each stage of graphs/live_fast.yaml (triangulate, outliers, scaler, lengths, spline, ik, limits, vmc)
is built in this process as its own node class with the graph's parameters (no sockets: inputs
handed over as bus.container does, so each message is decoded by the one codec, handled, and its
outputs encoded by Node.publish), then fed its inputs as logged in `--log` (a run of live_fast at
capture.speed=0 with the stages' topics recorded: every frame through every stage, nothing skipped),
in log order. Measured: the process CPU time (time.process_time) of each message's decode +
on_message + publish, summed over the take and divided by the messages; the node's setup is left
out (once a take). Deterministic in what is done (the same messages, the same work), not in how
long the machine takes to do it: compare checkouts in one run (`--base TREE`: the same stages of
another checkout, each in its own process with PYTHONPATH = that tree, alternating --rounds times;
each stage in a process of its own, the two checkouts' back to back; figures are per-round ratios).

Each node's outputs are compared with the ones logged for its topics (field by field): the
printout's "same as logged" column says identical, or the largest difference where floats differ. `--profile NODE`: cProfile of that node's
handler, the top functions by cumulative time.

How to record the take (the render walk's cam1 + cam2, 120 frames looped 3 times):
    python -c "..."   # see bench.live.run_live with ("--set", "capture.speed=0", "--record", LOG, "--topics", ...)
or `python bench/live_cpu.py --record DIR` (the same, into DIR/live.mcap).
"""
from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import pstats
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path and "--worker" not in sys.argv:   # a worker: its checkout's, by PYTHONPATH
    sys.path.insert(0, str(ROOT))

STAGES = ("triangulate", "outliers", "scaler", "lengths", "spline", "ik", "limits", "vmc")
TOPICS = ("pose_left/keypoints,pose_right/keypoints,triangulate/keypoints,triangulate/effectors,"
          "triangulate/detections,outliers/keypoints,outliers/effectors,scaler/keypoints,scaler/effectors,"
          "lengths/keypoints,lengths/effectors,spline/keypoints,spline/effectors,ik/body,limits/body,"
          "limits/checked_body")


def record(work: Path, passes: int = 3) -> Path:
    """A live_fast take at capture.speed=0 (the render walk's cam1 + cam2, looped `passes` times) with
    the stages' topics logged: work/live.mcap."""
    from bench.live import run_live
    from bench.renders import RENDER

    clip = RENDER / "walk"
    work.mkdir(parents=True, exist_ok=True)
    log = work / "live.mcap"
    params = {"triangulate": {"calibration": str(clip / "calib.yaml"), "cameras": ["cam1", "cam2"]}}
    code, text, _ = run_live(work, clip / "videos" / "cam1.mp4", clip / "videos" / "cam2.mp4", clip / "calib.yaml",
                             ("cam1", "cam2"), 9, ("--set", "capture.speed=0", "--set", "capture.loop=true",
                                                   "--set", f"capture.max_frames={120 * passes}",
                                                   "--record", str(log), "--topics", TOPICS),
                             graph="live_fast", detectors_reliable=True)
    if code != 0 or not log.exists():
        raise SystemExit(f"the recording failed ({code}): {text[-2000:]}")
    params_file(log).write_text(json.dumps(params))
    return log


def params_file(log) -> Path:
    """The run's parameters set on the command line (the calibration, the cameras), beside its log."""
    return Path(str(log) + ".params.json")


def _node(graph, nid: str, sets: dict):
    """The node `nid` of the graph built in this process, its inputs local (no sockets), its outputs
    collected: (node, {input: topic}, collected {output: [Message]})."""
    from bus.graph import node_class

    n = graph.nodes[nid]
    cls = node_class(n.type, graph.types)
    params = {**n.params, **sets.get(nid, {})}
    if n.type == "vmc_sender":
        params["port"] = 9          # the discard port: nobody listens, as bench.live's runs
    spec = {"id": nid, "params": params,
            "inputs": {i: {"topic": s.topic, "local": True} for i, s in n.inputs.items()}}
    node = cls(spec)
    got: dict = {o: [] for o in node._out_types}
    publish = node.publish

    def collect(output, msg):
        publish(output, msg)
        got[output].append(msg)

    node.publish = collect
    if not node._setup():
        raise RuntimeError(f"{nid}: setup failed")
    return node, {i: s.topic for i, s in n.inputs.items()}, got


def worker(log: str, stages, profile: str | None = None) -> dict:
    """Each stage fed its logged inputs: CPU s, messages, and whether its outputs match the log's."""
    import logging

    from bus.graph import load_graph
    from bus.harness import compare_streams
    from bus.record import read_log
    from msgs import EndOfStream, encode

    logging.disable(logging.WARNING)
    sets = json.loads(params_file(log).read_text()) if params_file(log).exists() else {}
    import bus

    tree = Path(bus.__file__).resolve().parents[1]         # the checkout measured (PYTHONPATH)
    graph = load_graph(tree / "graphs" / "live_fast.yaml", check=False)
    logged: dict = {}
    for m in read_log(log):
        if not isinstance(m.msg, EndOfStream):
            logged.setdefault(m.topic, []).append(m.msg)
    order = [(m.topic, m.msg) for m in read_log(log) if not isinstance(m.msg, EndOfStream)]
    out = {}
    for nid in stages:
        node, topics, got = _node(graph, nid, sets)
        by_topic = {t: i for i, t in topics.items()}
        feed = [(by_topic[t], encode(msg, t)) for t, msg in order if t in by_topic]
        prof = cProfile.Profile() if profile == nid else None
        cpu = 0.0
        for name, frames in feed:
            sub = node._subs[name]
            c0 = time.process_time()
            if prof:
                prof.enable()
            node._handle(name, sub, frames)
            if prof:
                prof.disable()
            cpu += time.process_time() - c0
        c0 = time.process_time()
        node.on_end()
        cpu_end = time.process_time() - c0
        diffs = []
        for o, msgs in got.items():
            topic = f"{nid}/{o}"
            if topic in logged:
                diffs += compare_streams(logged[topic], msgs, topic)
        worst = max([float(d.split("max difference ")[1].split(",")[0]) if "max difference" in d else float("inf")
                     for d in diffs], default=0.0)
        out[nid] = {"cpu_s": cpu, "end_cpu_s": cpu_end, "messages": len(feed), "errors": node.errors,
                    "identical": not diffs, "same": worst <= 1e-9, "max_diff": worst, "diffs": diffs[:5],
                    "compared": sorted(o for o in got if f"{nid}/{o}" in logged)}
        if prof:
            s = io.StringIO()
            pstats.Stats(prof, stream=s).sort_stats(os.environ.get("LIVE_CPU_SORT", "cumulative")).print_stats(35)
            out[nid]["profile"] = s.getvalue()
    return out


def run_tree(tree: Path, log: str, stages, profile: str | None = None) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "OPENBLAS_NUM_THREADS": "1", "PYTHONDONTWRITEBYTECODE": "1"}
    cmd = [sys.executable, str(ROOT / "bench" / "live_cpu.py"), "--worker", "--log", log, "--stages", ",".join(stages)]
    if profile:
        cmd += ["--profile", profile]
    r = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    if r.returncode == 0 and "tree " + str(tree) not in r.stderr:
        raise RuntimeError(f"{tree}: the worker ran another checkout: {r.stderr[-500:]}")
    if r.returncode != 0:
        raise RuntimeError(f"{tree}: {r.stderr[-3000:]}")
    return json.loads(r.stdout.splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--log", help="a logged live_fast take (capture.speed=0, the stages' topics)")
    ap.add_argument("--record", metavar="DIR", help="record such a take into DIR/live.mcap first")
    ap.add_argument("--base", help="another checkout to compare with, in the same rounds")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--stages", default=",".join(STAGES))
    ap.add_argument("--profile", metavar="NODE")
    ap.add_argument("--json")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    stages = a.stages.split(",")
    if a.worker:      # this checkout's stages (PYTHONPATH), in this process: one JSON line
        import bus

        print(f"tree {Path(bus.__file__).resolve().parents[1]}", file=sys.stderr)
        print(json.dumps(worker(a.log, stages, a.profile)))
        return 0
    log = str(record(Path(a.record))) if a.record else a.log
    if not log:
        ap.error("--log or --record")
    trees = {"head": ROOT} | ({"base": Path(a.base).resolve()} if a.base else {})
    rounds = []
    for r in range(a.rounds):
        # stage by stage, the checkouts back to back (their order alternating): the machine's load moves
        rounds.append({n: {} for n in trees})
        for k, stage in enumerate(stages):
            names = list(trees) if (r + k) % 2 == 0 else list(trees)[::-1]
            for n in names:
                rounds[-1][n].update(run_tree(trees[n], log, [stage], a.profile))
        rounds[-1]["load"] = os.getloadavg()[0]
    print(f"{'stage':<12} {'msgs':>5} " + " ".join(f"{n + ' ms/msg r' + str(k):>16}" for k in range(len(rounds))
                                                    for n in trees) + "  same as logged (head, base)")
    for s in stages:
        row = f"{s:<12} {rounds[0]['head'][s]['messages']:>5} "
        row += " ".join(f"{1000 * rd[n][s]['cpu_s'] / max(rd[n][s]['messages'], 1):>16.2f}" for rd in rounds for n in trees)
        row += "  " + ", ".join("identical" if rounds[0][n][s]["identical"] else f"max diff {rounds[0][n][s]['max_diff']:.2g}"
                                for n in trees)
        if a.base:
            row += "  ratio head/base: " + ", ".join(f"{rd['head'][s]['cpu_s'] / max(rd['base'][s]['cpu_s'], 1e-9):.3f}"
                                                      for rd in rounds)
        print(row)
        for n in trees:
            if rounds[0][n][s]["diffs"]:
                print(f"   {n}: {rounds[0][n][s]['diffs']}")
            if "profile" in rounds[0][n][s]:
                print(f"--- {n} {s} profile ---\n{rounds[0][n][s]['profile']}")
    tot = {n: [sum(rd[n][s]["cpu_s"] for s in stages) / rounds[0][n][stages[-1]]["messages"] * 1000 for rd in rounds]
           for n in trees}
    print("all stages, ms per pose:", {n: [round(x, 2) for x in v] for n, v in tot.items()},
          "loads:", [round(rd["load"], 1) for rd in rounds])
    if a.json:
        Path(a.json).write_text(json.dumps({"log": log, "rounds": rounds}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
