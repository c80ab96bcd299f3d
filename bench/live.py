"""Benchmark of the live graph into an app (issue #28): graphs/live_pose.yaml with recorded videos
played as cameras (capture.source=video, capture.speed=1: each frame published at its own time,
the detectors' `mode: latest` dropping what they cannot keep up with, as with a camera), its poses
sent over the VMC protocol to a receiver in this process (tools.vmc_listen.VmcReceiver, as an app).

Per take: the poses the app received, glass-to-pose latency p50/p95 and the rate of the steady
stream (nodes.common.LiveMeter: the poses of frames grabbed after the first pose came out), where
vmc_sender sends (its log) and where the sink takes them (summary.json's live), the camera frames
that became no pose, each detector's frames taken of those played, and the wait for the first pose
(the live warm-ups). The takes: the render walk and dance (cam1 + cam2, 640x480 and 540x960 at
30 fps) and the Pose2Sim demo (cam01 + cam02, 1080x1920 at 60 fps), at their own size, as the graph
ships; the render takes again with a short warm-up (the heading from the first 0.5 s, the body given:
the scaler's estimate from the render's true keypoints), and the dance so again at a quarter speed (a
16 s take: long enough for a steady stream on a loaded machine; every lag in the stream's time is then
four times as long in wall time).
csv_sink takes the renderer's place (the graph's other nodes and settings are its own).

    python bench/live.py            # prints the section
    python bench/live.py --write    # ... and writes the "Live into an app (VMC)" section of bench/RESULTS.md

The looped takes (`--looped`, capture.loop: LOOP_S of stream, long enough for a steady stream after the
warm-ups): the walk at 640x480, the demo at its own 1080x1920 and at 640 wide (copies downscaled
beforehand, the calibration scaled: the capture has no size parameter), where the time goes (each
stage's output recorded, with the graph's holds and the shortest) and MediaPipe's time per frame.
The soak (`--soak`): the walk looped for --minutes (10), per minute the poses the receiver got, their
glass-to-app latency and each process's RSS; no node may restart. The section "Live: against the
truth, looped, 1080x1920, the soak" joins them with bench/live_truth.py's figures:

    python bench/live.py --soak --rows soak.json      # the soak (both cores for 10 minutes)
    python bench/live.py --looped --rows looped.json
    python bench/live_truth.py --json truth.json
    python bench/live_truth.py --section soak.json truth.json looped.json --write

Times depend on the machine and its load (2 shared cores): the load average is written beside them.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402
from motion.formats import vmc  # noqa: E402
from tools.vmc_listen import VmcReceiver  # noqa: E402

SECTION = "Live into an app (VMC)"
SHORT_WARMUP_S = 0.5        # the second run of a render take: its heading from the first 0.5 s, its body given
SLOW = 0.25                 # the dance again at this speed (a 7.5 fps camera): a 16 s take
SHARED = ROOT.parent / "shared" / "data"
_DETECTOR = re.compile(r"\[(pose_left|pose_right)\] INFO done: in image \(\S+\): received (\d+)")
_VMC_LIVE = re.compile(r"\[vmc\] INFO live: (\{.*\})")
_VMC_SENT = re.compile(r"\[vmc\] INFO vmc: (\d+) frame\(s\) sent")


def live_graph(work: Path, out_dir: Path, detectors_reliable: bool = False, tree: Path = ROOT,
               graph: str = "live_pose") -> Path:
    """graphs/live_pose.yaml with csv_sink writing `out_dir` in the renderer's place (its video and
    BVH are not what is measured), written to `work`. `detectors_reliable`: the detectors and the
    stages take every frame, none skipped as stale (tests: what comes through then does not depend
    on the machine's speed; the vmc sender and the view keep their newest poses). `tree`: the checkout
    whose graph it is (bench/live_delay.py compares two), `graph` its graphs/NAME.yaml."""
    import yaml

    g = yaml.safe_load((tree / "graphs" / f"{graph}.yaml").read_text())
    for n in g["nodes"]:
        if detectors_reliable and n["type"] not in ("vmc_sender", "live_view") and n.get("inputs"):
            n["inputs"] = {k: v["source"] if isinstance(v, dict) else v for k, v in n["inputs"].items()}
    g["nodes"] = [n for n in g["nodes"] if n["id"] != "renderer"] + [{
        "id": "sink", "type": "csv_sink", "params": {"dir": str(out_dir)},
        "inputs": {"body": "limits/body", "checked_body": "limits/checked_body",
                   "keypoint_flags": "lengths/keypoints", "flags": "lengths/effectors"}}]
    path = work / "live_vmc.yaml"
    path.write_text(yaml.safe_dump(g, sort_keys=False))
    return path


def run_live(work: Path, left: Path, right: Path, calibration: Path, cameras, port: int, sets=(),
             detectors_reliable: bool = False, kept: dict | None = None, graph: str = "live_pose"):
    """Run the live graph (live_graph) on two videos played as cameras, its vmc node sending to
    `port`; returns (exit status, log, the sink's folder). `kept`: filled with the run's capture
    clock ("clock": Node.share_clock's, read from the run's folder while it runs). `graph`: graphs/NAME.yaml."""
    out = work / "out"
    cmd = [sys.executable, "launch.py", str(live_graph(work, out, detectors_reliable, graph=graph)), "--no-progress",
           "--set", "capture.source=video",
           "--set", "capture.speed=1", "--set", f"capture.left={left}", "--set", f"capture.right={right}",
           "--set", f"triangulate.calibration={calibration}", "--set", f"triangulate.cameras=[{', '.join(cameras)}]",
           "--set", f"vmc.port={port}", *sets]
    log_path = work / "launch.log"
    with open(log_path, "w") as log_file:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=log_file, stderr=subprocess.STDOUT, text=True,
                                env={**os.environ, "MOCAP_HOME": str(work)})
        deadline = time.monotonic() + 900
        while proc.poll() is None:
            if kept is not None and "clock" not in kept:
                kept.update(_run_clock(proc.pid))
            if time.monotonic() > deadline:
                proc.kill()
            time.sleep(0.2)
    return proc.returncode, log_path.read_text(), out


def _run_clock(launch_pid: int) -> dict:
    """{"clock": the running launch's capture clock (its run folder's clock.json)}, {} while it has none."""
    import psutil

    try:
        run_dir = _graph_processes(launch_pid).get("run_dir")
        path = Path(run_dir) / "clock.json" if run_dir else None
        return {"clock": json.loads(path.read_text())} if path and path.exists() else {}
    except (psutil.Error, OSError, ValueError):
        return {}


def truth_actor(truth_csv: Path, work: Path) -> Path:
    """actor.yaml (with the full body's bone lengths) of a render's true keypoints: graphs/play_vmc.yaml
    on its truth.csv (the scaler's estimate, offline; its vmc sends flat out to the discard port 9, never
    to an app's)."""
    out = work / "truth_body"
    res = subprocess.run([sys.executable, "launch.py", "graphs/play_vmc.yaml", "--no-progress",
                          "--set", f"source.path={truth_csv}", "--set", f"sink.dir={out}", "--set", "vmc.speed=0",
                          "--set", "vmc.port=9"],
                         cwd=ROOT, capture_output=True, text=True, timeout=600, env={**os.environ, "MOCAP_HOME": str(work)})
    if res.returncode != 0:
        raise SystemExit(f"bench/live.py: the body of {truth_csv} could not be estimated:\n{res.stdout[-2000:]}{res.stderr[-2000:]}")
    return out / "actor.yaml"


def takes(shared: Path, work: Path) -> list[dict]:
    from bench.video import demo_cameras

    out = []
    for clip, size in (("walk", "640x480"), ("dance", "540x960")):
        d = shared / "render" / clip
        take = {"take": f"render {clip}", "pair": "cam1 + cam2", "size": f"{size} @ 30 fps", "frames": 120,
                "left": d / "videos" / "cam1.mp4", "right": d / "videos" / "cam2.mp4",
                "calibration": d / "calib.yaml", "cameras": ("cam1", "cam2"), "warm-up": "the graph's", "sets": ()}
        actor = truth_actor(d / "truth.csv", work / clip)
        short = ("--set", f"scaler.actor={actor}", "--set", f"scaler.warmup_s={SHORT_WARMUP_S}")
        out += [take, {**take, "warm-up": "0.5 s, body given", "sets": short}]
        if clip == "dance":   # slowed down: the take lasts long enough for a steady stream on a loaded machine
            out.append({**take, "size": f"{size}, played at {SLOW:g}x",
                        "warm-up": "0.5 s, body given", "sets": short + ("--set", f"capture.speed={SLOW:g}")})
    demo = shared / "pose2sim_demo"
    group, _ = demo_cameras(demo, ("cam01", "cam02"))
    calib = work / "demo_calib.yaml"
    group.save(calib)
    out.append({"take": "Pose2Sim demo", "pair": "cam01 + cam02", "size": "1080x1920 @ 60 fps", "frames": 100,
                "left": demo / "videos" / "cam01.mp4", "right": demo / "videos" / "cam02.mp4",
                "calibration": calib, "cameras": ("cam01", "cam02"), "warm-up": "the graph's", "sets": ()})
    return out


LOOP_S = 60.0        # the looped takes' length (stream seconds): a steady stream after the warm-ups
SMALL_WIDTH = 640    # the demo's copy downscaled to this width


def downscaled_video(src: Path, dst: Path, width: int) -> tuple[int, int]:
    """`src` written again to `dst` (MP4) scaled to `width` px wide, its aspect kept (cv2 INTER_AREA):
    what a camera set to that size gives. Returns (width, height)."""
    import cv2

    cap = cv2.VideoCapture(str(src))
    fps, w, h = cap.get(cv2.CAP_PROP_FPS), cap.get(cv2.CAP_PROP_FRAME_WIDTH), cap.get(cv2.CAP_PROP_FRAME_HEIGHT)
    size = (width, int(round(h * width / w)))
    out = cv2.VideoWriter(str(dst), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    try:
        while True:
            ok, img = cap.read()
            if not ok:
                break
            out.write(cv2.resize(img, size, interpolation=cv2.INTER_AREA))
    finally:
        cap.release()
        out.release()
    return size


def scaled_group(group, sizes: dict):
    """The camera group for its images scaled to `sizes` {camera: (width, height)}: K's focal lengths
    and principal point scaled (pixel centres at integers, as OpenCV's: c' = (c + 0.5) s - 0.5)."""
    from dataclasses import replace

    cams = []
    for cam in group.cameras:
        w, h = sizes.get(cam.name, cam.size)
        sx, sy = w / cam.width, h / cam.height
        K = cam.K.copy()
        K[0, 0], K[0, 1], K[0, 2] = K[0, 0] * sx, K[0, 1] * sx, (K[0, 2] + 0.5) * sx - 0.5
        K[1, 1], K[1, 2] = K[1, 1] * sy, (K[1, 2] + 0.5) * sy - 0.5
        cams.append(replace(cam, K=K, width=w, height=h))
    return replace(group, cameras=tuple(cams))


def looped_takes(shared: Path, work: Path, seconds: float = LOOP_S) -> list[dict]:
    """The takes looped (capture.loop) for `seconds` of stream, long enough for a steady stream: the
    render walk (two 640x480 videos at 30 fps, the issue's targets'), the Pose2Sim demo at its own
    1080x1920 (60 fps) and the demo's videos downscaled to SMALL_WIDTH wide (the capture has no size
    parameter: copies written by downscaled_video, the calibration scaled with them, scaled_group)."""
    from bench.video import demo_cameras
    from media.recordings import video_size

    d = shared / "render" / "walk"
    loop = ("--set", "capture.loop=true")
    out = [{"take": "render walk", "pair": "cam1 + cam2", "size": "640x480 @ 30 fps", "frames": int(seconds * 30),
            "left": d / "videos" / "cam1.mp4", "right": d / "videos" / "cam2.mp4", "calibration": d / "calib.yaml",
            "cameras": ("cam1", "cam2"), "warm-up": "the graph's", "sets": loop + ("--set", f"capture.max_frames={int(seconds * 30)}")}]
    demo = shared / "pose2sim_demo"
    names = ("cam01", "cam02")
    group, _ = demo_cameras(demo, names)
    calib = work / "demo_calib.yaml"
    group.save(calib)
    n = int(seconds * 60)
    take = {"take": "Pose2Sim demo", "pair": "cam01 + cam02", "frames": n, "cameras": names, "warm-up": "the graph's",
            "sets": loop + ("--set", f"capture.max_frames={n}")}
    out.append({**take, "size": "1080x1920 @ 60 fps", "left": demo / "videos" / "cam01.mp4",
                "right": demo / "videos" / "cam02.mp4", "calibration": calib})
    small = work / "demo_small"
    small.mkdir(parents=True, exist_ok=True)
    sizes = {c: downscaled_video(demo / "videos" / f"{c}.mp4", small / f"{c}.mp4", SMALL_WIDTH) for c in names}
    assert all(video_size(str(small / f"{c}.mp4")) == sizes[c] for c in names)
    small_calib = work / "demo_calib_small.yaml"
    scaled_group(group, sizes).save(small_calib)
    w, h = sizes[names[0]]
    out.append({**take, "size": f"{w}x{h} @ 60 fps (downscaled copies)", "left": small / "cam01.mp4",
                "right": small / "cam02.mp4", "calibration": small_calib})
    return out


def bench(take_list: list[dict], work: Path) -> list[dict]:
    rows = []
    for i, t in enumerate(take_list):
        run_dir = work / f"run{i}"
        run_dir.mkdir(parents=True)
        kept: dict = {}
        with VmcReceiver() as rx:
            code, log, out = run_live(run_dir, t["left"], t["right"], t["calibration"], t["cameras"], rx.port,
                                      t["sets"], kept=kept)
            m = _VMC_SENT.search(log)
            sent = int(m.group(1)) if m else 0
            frames = rx.wait_for(sent)
        summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
        m = _VMC_LIVE.search(log)
        rows.append({**{k: t[k] for k in ("take", "pair", "size", "frames", "warm-up")}, "exit": code, "sent": sent,
                     "received": len(frames), "whole": sum(rx.whole(f) for f in frames), "bad": len(rx.bad),
                     "vmc": json.loads(m.group(1)) if m else None, "sink": summary.get("live"),
                     "detectors": {k: int(v) for k, v in _DETECTOR.findall(log)}, "clock": kept.get("clock")})
        print(f"{t['take']} (warm-up {t['warm-up']}): exit {code}, {sent} sent, {len(frames)} received; vmc {rows[-1]['vmc']}; "
              f"sink {rows[-1]['sink']}", flush=True)
    return rows


def _ms(live: dict, key: str) -> str:
    v = live.get(key)
    return "-" if v is None else f"{v:.0f}"


def designed_lag_s(fps: float = 30.0) -> tuple[float, float]:
    """(shortest, longest) lag of a frame that graphs/live_pose.yaml's stages hold by design, in the
    stream's seconds at `fps`: outlier_filter's settle to settle + stride - 1 frames, spline_fitter's
    lag (lag_frames at `fps`, else lag_s) and limit_filter's lag_s (their node defaults where the graph
    sets none; the spline's none with live_filter one_euro, which sends each frame as it comes)."""
    from bus.graph import load_graph
    from motion.curves.outliers import settle_lag_samples
    from nodes.limit_filter import LimitFilter
    from nodes.outlier_filter import OutlierFilter
    from nodes.spline_fitter import SplineFitter

    nodes = load_graph(ROOT / "graphs" / "live_pose.yaml", check=False).nodes

    def param(node, cls, key):
        return nodes[node].params.get(key, cls.params[key].default)

    settle = settle_lag_samples(param("outliers", OutlierFilter, "max_burst"))
    stride = param("outliers", OutlierFilter, "stride")
    spline = (0.0 if param("spline", SplineFitter, "live_filter") == "one_euro" else
              param("spline", SplineFitter, "lag_frames") / fps or param("spline", SplineFitter, "lag_s"))
    fixed = spline + param("limits", LimitFilter, "lag_s")
    return fixed + settle / fps, fixed + (settle + stride - 1) / fps


# ---- the soak: one take looped, its rate, latency and memory over time ---------------------------
SOAK_SECTION = "Live soak"
SOAK_MINUTES = 10.0
_RESPAWN = re.compile(r"\[supervisor\] respawning (\S+)")
_NODE_SPEC = re.compile(r"(/tmp/mocap-[^/\s]+)/([^/\s]+)\.json$")


class TimedReceiver(VmcReceiver):
    """tools.vmc_listen.VmcReceiver that also keeps (arrival time.monotonic(), the pose's stamp) of each
    bundle as its /VMC/Ext/T arrives: the glass-to-app latency, with the capture's clock."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.arrivals: list[tuple[float, float]] = []

    def _on_message(self, address, *args):
        if address == vmc.TIME_ADDRESS and args:
            self.arrivals.append((time.monotonic(), float(args[0])))
        super()._on_message(address, *args)


def _graph_processes(launch_pid: int) -> dict:
    """{node id: psutil.Process} of a launch's node processes (python -m bus.run <run dir>/<id>.json),
    and 'supervisor' (launch.py itself); the run's folder under 'run_dir'."""
    import psutil

    sup = psutil.Process(launch_pid)
    out = {"supervisor": sup}
    # the supervisor's own children only: a process a node forks carries the node's command line,
    # and was taken for the node restarted (a new pid)
    for c in sup.children(recursive=False):
        try:
            m = _NODE_SPEC.search(" ".join(c.cmdline()))
        except psutil.Error:
            continue
        if m:
            out[m.group(2)] = c
            out["run_dir"] = m.group(1)
    return out


def soak(work: Path, left: Path, right: Path, calibration: Path, cameras, seconds: float, bin_s: float = 60.0,
         sample_s: float = 5.0, sets=()) -> dict:
    """The live graph (live_graph) on two videos played as cameras and looped (capture.loop) for
    `seconds` after its first pose reached the VMC receiver, then ended as Ctrl-C ends it. Per bin of
    `bin_s` from the first pose: the poses the receiver got (rate), their glass-to-app latency (the
    arrival less the grab time of the pose's frames: the capture's clock, Node.share_clock), and each
    process's RSS at the bin's end (psutil, sampled every `sample_s`); the nodes respawned (the
    supervisor's log, and a node process whose pid changed)."""
    import psutil

    out = work / "out"
    rx = TimedReceiver()
    cmd = [sys.executable, "launch.py", str(live_graph(work, out)), "--no-progress", "--set", "capture.source=video",
           "--set", "capture.speed=1", "--set", "capture.loop=true", "--set", f"capture.left={left}",
           "--set", f"capture.right={right}", "--set", f"triangulate.calibration={calibration}",
           "--set", f"triangulate.cameras=[{', '.join(cameras)}]", "--set", f"vmc.port={rx.port}", *sets]
    lines: list[tuple[float, str]] = []
    samples: list[tuple[float, dict]] = []      # (time, {process: RSS bytes})
    pids: dict[str, set] = {}
    loads: list[tuple[float, float]] = []       # (time, the 1-minute load average): the other agents' load
    with rx:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                env={**os.environ, "MOCAP_HOME": str(work), "PYTHONUNBUFFERED": "1"})

        def pump():
            for line in proc.stdout:
                lines.append((time.monotonic(), line.rstrip("\n")))
        reader = threading.Thread(target=pump, daemon=True)
        reader.start()
        start = time.monotonic()
        first = end = None
        run_dir = clock = None
        while proc.poll() is None:
            now = time.monotonic()
            if first is None and rx.arrivals:
                first = rx.arrivals[0][0]
                end = first + seconds
            if end is not None and now >= end:
                break
            if first is None and now - start > 300:
                break       # no pose in 5 minutes: ended below, reported as such
            try:
                procs = _graph_processes(proc.pid)
            except psutil.Error:
                break
            run_dir = procs.pop("run_dir", run_dir)
            if clock is None and run_dir and (Path(run_dir) / "clock.json").exists():
                try:    # read while the run's folder is there (the supervisor removes it at the end)
                    clock = json.loads((Path(run_dir) / "clock.json").read_text())
                except (OSError, ValueError):
                    pass
            rss = {}
            for name, pr in procs.items():
                try:
                    rss[name] = pr.memory_info().rss
                    pids.setdefault(name, set()).add(pr.pid)
                except psutil.Error:
                    pass
            samples.append((now, rss))
            loads.append((now, os.getloadavg()[0]))
            time.sleep(sample_s)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)     # as Ctrl-C ends a take
        try:
            code = proc.wait(timeout=300)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = proc.wait()
        reader.join(timeout=10)
        time.sleep(0.5)
        arrivals = np.array(rx.arrivals, np.float64).reshape(-1, 2)
        whole = sum(rx.whole(f) for f in list(rx.frames))
        bad = len(rx.bad)
    log = "\n".join(t for _, t in lines)
    restarts = sorted({m.group(1) for m in _RESPAWN.finditer(log)} | {n for n, s in pids.items() if len(s) > 1})
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    r = {"exit": code, "seconds": seconds, "bin_s": bin_s, "restarts": restarts,
            "first_pose_s": None if first is None else first - start, "received": int(len(arrivals)),
            "whole": whole, "bad": bad, "vmc": (json.loads(m.group(1)) if (m := _VMC_LIVE.search(log)) else None),
            "sink": summary.get("live"), "frames_out": summary.get("frames_out"),
            "detectors": {k: int(v) for k, v in _DETECTOR.findall(log)}, "log_tail": log[-3000:],
            "clock": clock, "start": start, "first": first, "arrivals": arrivals.tolist(),
            "samples": [[t, {k: v / 2 ** 20 for k, v in rss.items()}] for t, rss in samples],
            "log": [[t - start, line] for t, line in lines], "loads": loads}
    r["bins"] = soak_bins(r)
    return r


_VMC_SECOND = re.compile(r"\[vmc\] INFO live: [\d.]+ poses sent/s, glass-to-pose p50 (\d+) ms")


def clock_from_log(r: dict) -> tuple[float, float, int] | None:
    """(origin, spread s, windows) of a soak's capture clock recovered from vmc's once-a-second lines
    where the clock file was not kept (soak's first version read it after the run, when the run's
    folder was gone): in each 1 s window (the line's arrival at the benchmark, less 1 s) the median of
    (arrival - stamp / speed) over the bundles the receiver got is the origin plus the window's p50
    latency vmc logged (the receiver is on the same machine: its arrival is vmc's send within ~1 ms).
    The median over the windows; spread: their interquartile range."""
    arr = np.asarray(r["arrivals"], np.float64).reshape(-1, 2)
    est = []
    for t, line in r["log"]:
        m = _VMC_SECOND.search(line)
        if not m:
            continue
        hi = r["start"] + t
        inside = (arr[:, 0] >= hi - 1.0) & (arr[:, 0] < hi)
        if inside.sum() >= 5:
            est.append(float(np.median(arr[inside, 0] - arr[inside, 1])) - int(m.group(1)) / 1000.0)
    if not est:
        return None
    q1, q3 = np.percentile(est, [25, 75])
    return float(np.median(est)), float(q3 - q1), len(est)


def soak_bins(r: dict) -> list[dict]:
    """Per bin of r["bin_s"] from the first pose: poses received (rate), glass-to-app latency p50/p95
    of the steady stream (frames grabbed after the first pose came out, as nodes.common.LiveMeter),
    each process's RSS (MB) at the bin's end. The clock: the run's (kept while it ran), else
    clock_from_log's origin at speed 1."""
    arrivals = np.asarray(r["arrivals"], np.float64).reshape(-1, 2)
    first = r["first"]
    if first is None or not len(arrivals):
        return []
    if r.get("clock"):
        origin, speed = r["clock"]["origin"], r["clock"]["speed"]
    else:
        got = clock_from_log(r)
        if got is None:
            return []
        origin, speed = got[0], 1.0
        r["clock_recovered"] = {"origin": got[0], "spread_ms": got[1] * 1000, "windows": got[2]}
    grabbed = origin + arrivals[:, 1] / speed
    latency = (arrivals[:, 0] - grabbed) * 1000.0
    bins = []
    for b in range(int(round(r["seconds"] / r["bin_s"]))):
        lo, hi = first + b * r["bin_s"], first + (b + 1) * r["bin_s"]
        inside = (arrivals[:, 0] >= lo) & (arrivals[:, 0] < hi)
        lat = latency[inside & (grabbed >= first)]
        rss = [v for t, v in r["samples"] if t < hi]
        load = [v for t, v in r.get("loads", []) if lo <= t < hi]
        bins.append({"minute": b + 1, "poses": int(inside.sum()), "rate_hz": float(inside.sum()) / r["bin_s"],
                     "load": float(np.mean(load)) if load else None,
                     "p50_ms": float(np.percentile(lat, 50)) if len(lat) else None,
                     "p95_ms": float(np.percentile(lat, 95)) if len(lat) else None,
                     "rss_mb": dict(rss[-1]) if rss else {}})
    return bins


def soak_verdict(r: dict, ref: int = 0) -> dict:
    """The issue's soak targets against bin `ref` (the first: the issue's): every later bin's rate and
    p50/p95 latency within 10 %, the memory growth (last bin's RSS less the first's, MB) of every
    process and all of them together <= 50 MB, no node restarted."""
    bins = [b for b in r["bins"] if b["poses"]][ref:]
    if len(bins) < 2:
        return {"met": False, "why": "fewer than two bins with poses"}
    b0, last = bins[0], bins[-1]

    def within(key):
        ref = b0[key]
        vals = [b[key] for b in bins[1:] if b[key] is not None]
        return ref is not None and all(abs(v - ref) <= 0.1 * ref for v in vals), \
            max((abs(v - ref) / ref for v in vals), default=0.0) if ref else None

    growth = {k: last["rss_mb"].get(k, np.nan) - v for k, v in b0["rss_mb"].items()}
    total = float(np.nansum(list(growth.values())))
    out = {"rate": within("rate_hz"), "p50": within("p50_ms"), "p95": within("p95_ms"),
           "growth_mb": growth, "growth_total_mb": total, "restarts": r["restarts"]}
    out["met"] = (out["rate"][0] and out["p50"][0] and out["p95"][0] and total <= 50.0 and not r["restarts"])
    return out


def format_soak(r: dict, meta: dict) -> str:
    v = soak_verdict(r)
    procs = sorted({k for b in r["bins"] for k in b["rss_mb"]})
    lines = [f"### The soak: {meta['take']} looped for {r['seconds'] / 60:g} minutes", "",
             f"`{meta['command']}` on {meta['date']}, {meta['machine']}; load average {meta['load']} at the start, "
             f"{meta.get('load_end', '-')} at the end. graphs/live_pose.yaml (csv_sink in the renderer's place), "
             "capture.source=video, capture.speed=1, capture.loop=true (the take played again from its start as it "
             "ends, the stamps going on), vmc sending to a receiver in the benchmark's process. Bins of "
             f"{r['bin_s']:g} s from the first pose the receiver got ({r['first_pose_s']:.1f} s after the start): "
             "the poses received, glass-to-app latency (the arrival less the pose's frames' grab time, the "
             "capture's clock), each process's RSS at the bin's end (psutil, every 5 s).", "",
             "| minute | poses/s | p50 ms | p95 ms | RSS all processes MB | load average (1 min) |",
             "|---:|---:|---:|---:|---:|---:|"]
    for b in r["bins"]:
        lines.append(f"| {b['minute']} | {b['rate_hz']:.1f} | {_num(b['p50_ms'])} | {_num(b['p95_ms'])} | "
                     f"{sum(b['rss_mb'].values()):.0f} | {_num(b.get('load'), 1)} |")
    if r["bins"]:
        b0, bl = r["bins"][0], r["bins"][-1]
        lines += ["", "| process | RSS minute 1 MB | RSS last minute MB | growth MB |", "|---|---:|---:|---:|"]
        for k in procs:
            a, z = b0["rss_mb"].get(k), bl["rss_mb"].get(k)
            lines.append(f"| {k} | {_num(a)} | {_num(z)} | {_num(None if a is None or z is None else z - a, 1)} |")
    det = r["detectors"]
    lines += ["", f"Exit {r['exit']}; {r['received']} poses received ({r['whole']} whole, {r['bad']} bad); the "
              f"detectors took {det.get('pose_left', '-')} and {det.get('pose_right', '-')} frames; nodes restarted: "
              f"{', '.join(r['restarts']) or 'none'}."]
    killed = [n for n in re.findall(r"\[supervisor\] (\S+) ended with signal SIGKILL", r["log_tail"])]
    if killed:
        lines.append(f"At the end (SIGINT, as Ctrl-C) {', '.join(killed)} had not finished within the supervisor's grace "
                     "(bus.supervisor grace_s, 5 s) and was killed: " + (
                         "the take's files were not written (no summary.json)." if not r.get("frames_out") else
                         "its files are as it left them."))
    if r.get("clock_recovered"):
        c = r["clock_recovered"]
        lines.append(f"The capture's clock (for the latency) was recovered from vmc's once-a-second latency lines "
                     f"(bench.live.clock_from_log: {c['windows']} windows, their interquartile range {c['spread_ms']:.0f} ms): "
                     "this run's benchmark read the clock file after the run, when it was gone (fixed since).")
    if "rate" in v:
        def ok(flag):
            return "met" if flag else "not met"
        others = [g for k, g in v["growth_mb"].items() if k != "sink" and np.isfinite(g)]
        lines.append(
            "Targets against the first minute: rate within {:.0%} (10 %: {}), p50 within {:.0%} and p95 within {:.0%} "
            "(10 %: {}); memory growth {:+.0f} MB all processes together (<= 50 MB: {}; the sink {:+.0f} MB, the take it "
            "keeps to write at the end, every other process {:+.1f} to {:+.1f} MB); nodes restarted during the soak: "
            "{} ({}).".format(
                v["rate"][1] or 0, ok(v["rate"][0]), v["p50"][1] or 0, v["p95"][1] or 0, ok(v["p50"][0] and v["p95"][0]),
                v["growth_total_mb"], ok(v["growth_total_mb"] <= 50.0), v["growth_mb"].get("sink", float("nan")),
                min(others, default=0.0), max(others, default=0.0), len(r["restarts"]), ok(not r["restarts"])))
        v2 = soak_verdict(r, ref=1)
        if "rate" in v2:
            lines.append("Against minute 2 instead (the first holds the start's backlog): rate within {:.0%}, p50 within "
                         "{:.0%}, p95 within {:.0%}.".format(v2["rate"][1] or 0, v2["p50"][1] or 0, v2["p95"][1] or 0))
    return "\n".join(lines) + "\n"


def _num(x, digits=0) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


# ---- where the time goes --------------------------------------------------------------------------
STAGE_TOPICS = ("pose_left/keypoints", "pose_right/keypoints", "triangulate/keypoints", "outliers/keypoints",
                "scaler/keypoints", "lengths/keypoints", "spline/keypoints", "ik/body", "limits/body")


def stage_latency(log: Path, clock: dict, wall_minus_mono: float) -> dict:
    """{topic: (median ms, p95 ms, messages)}: each stage's output, from its frames' grab time to the
    run's recorder receiving it (`launch.py --record`: its log time, wall clock, turned to the capture's
    monotonic clock by `wall_minus_mono`), over the frames grabbed after the first limits/body pose came
    out (the steady stream, as nodes.common.LiveMeter)."""
    from bus.record import read_log
    from msgs import EndOfStream

    got: dict = {t: [] for t in STAGE_TOPICS}
    for m in read_log(str(log), set(STAGE_TOPICS)):
        if isinstance(m.msg, EndOfStream) or not len(getattr(m.msg, "stamps", ())):
            continue
        arrived = m.log_time_ns / 1e9 - wall_minus_mono
        for st in np.asarray(m.msg.stamps, np.float64):
            got[m.topic].append((arrived, clock["origin"] + st / clock["speed"]))
    first_pose = min((a for a, _ in got["limits/body"]), default=None)
    out = {}
    for t, v in got.items():
        lat = np.array([(a - g) * 1000.0 for a, g in v if first_pose is not None and g >= first_pose])
        out[t] = (float(np.median(lat)) if len(lat) else None, float(np.percentile(lat, 95)) if len(lat) else None,
                  int(len(lat)))
    return out


def detector_ms(video: Path, frames: int = 60) -> dict:
    """MediaPipe Pose (motion.capture.pose.PoseDetector, as pose_detector runs it) on the first `frames`
    of `video`, decoded beforehand: per frame, the median wall and CPU (every thread's) milliseconds,
    after the first 5 (the model's warm-up)."""
    import cv2

    from motion.capture.pose import PoseDetector

    cap = cv2.VideoCapture(str(video))
    imgs = []
    while len(imgs) < frames:
        ok, img = cap.read()
        if not ok:
            break
        imgs.append(img)
    cap.release()
    det = PoseDetector()
    wall, cpu = [], []
    for img in imgs:
        w0, c0 = time.perf_counter(), time.process_time()
        det.detect(img)
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    h, w = imgs[0].shape[:2]
    return {"video": str(video), "size": f"{w}x{h}", "frames": len(imgs),
            "wall_ms": float(np.median(wall[5:]) * 1000), "cpu_ms": float(np.median(cpu[5:]) * 1000)}


def stage_run(take: dict, work: Path, sets=()) -> dict:
    """One looped take (looped_takes) with the stages' outputs recorded: stage_latency, and the
    receiver's and sink's figures as `bench`."""
    work.mkdir(parents=True)
    log = work / "stages.mcap"
    row = bench([{**take, "sets": take["sets"] + tuple(sets) + ("--record", str(log), "--topics", ",".join(STAGE_TOPICS))}],
                work)[0]
    clock = row.get("clock")
    row["stages"] = stage_latency(log, clock, time.time() - time.monotonic()) if clock and log.exists() else {}
    return row


def take_table(rows) -> list[str]:
    """The runs' table: poses sent and received, rate, latency at vmc and the sink, the first pose,
    the frames without a pose, the frames the detectors took."""
    lines = ["| take | size | warm-up | exit | poses sent / received whole | rate (poses/s) | p50 ms vmc / sink | "
             "p95 ms vmc / sink | first pose after | frames without a pose | frames taken by the detectors (L, R) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        v, s, det = r["vmc"] or {}, r["sink"] or {}, r["detectors"]
        rate = "-" if v.get("rate_hz") is None else f"{v['rate_hz']:.1f}"
        first = "-" if s.get("first_pose_s") is None else f"{s['first_pose_s']:.1f} s"
        dropped = "-" if s.get("dropped") is None else s["dropped"]
        lines.append(
            f"| {r['take']} ({r['pair']}) | {r['size']} | {r['warm-up']} | {r['exit']} | {r['sent']} / {r['whole']} | {rate} | "
            f"{_ms(v, 'latency_ms_p50')} / {_ms(s, 'latency_ms_p50')} | {_ms(v, 'latency_ms_p95')} / "
            f"{_ms(s, 'latency_ms_p95')} | {first} | {dropped} of {r['frames']} | "
            f"{det.get('pose_left', '-')}, {det.get('pose_right', '-')} of {r['frames']} |")
    return lines


def format_section(rows, meta) -> str:
    lines = [f"## {SECTION}", "",
             f"`python bench/live.py --write` on {meta['date']}, {meta['machine']}; load average {meta['load']} at "
             "the start (five agents share the 2 cores: the times are this run's, not the machine's best). "
             "graphs/live_pose.yaml, each take's two videos played as cameras at their own rate "
             "(capture.source=video, capture.speed=1), csv_sink in the renderer's place (the live view `view` kept, drawing at most 15 poses/s), vmc_sender sending to a "
             "VMC receiver in the benchmark's process (tools.vmc_listen.VmcReceiver). Each render take also runs with a "
             f"short warm-up: scaler.warmup_s={SHORT_WARMUP_S} (the heading) and the body given (scaler.actor: the "
             "scaler's estimate from the render's true keypoints, so no live body estimate holds frames back), the dance "
             f"so also played at {SLOW:g}x (capture.speed: the same stamps, {1 / SLOW:g} times as far apart in wall time). "
             "Latency: glass-to-pose "
             "of the steady stream (the poses of frames grabbed after the first pose came out), at vmc as it "
             "sends / at the sink as it takes them (nodes.common.LiveMeter); nothing was tuned.", "",
             *take_table(rows)]
    whole = all(r["whole"] == r["received"] == r["sent"] and not r["bad"] for r in rows)
    steady = [r for r in rows if (r["sink"] or {}).get("steady_poses")]
    taken = [n / r["frames"] for r in rows for n in r["detectors"].values()]
    firsts = [r["sink"]["first_pose_s"] for r in rows if (r["sink"] or {}).get("first_pose_s") is not None]
    lines += ["", ("Every pose vmc sent arrived whole at the receiver (the root, the 19 bones, OK and T in one bundle)."
                   if whole else "Not every pose vmc sent arrived whole at the receiver: see the counts."),
              f"The detectors took {min(taken):.0%}-{max(taken):.0%} of the frames played (`mode: latest`)." if taken
              else "",
              ("No run had a steady stream: no pose was of a frame grabbed after the first pose came out (that took "
               f"{min(firsts):.1f}-{max(firsts):.1f} s from the first frame: the warm-ups, and the detectors' first "
               "frames on a loaded machine, held the stream back past the takes' end), so no latency or rate is "
               "measured here: a longer take, or a quieter machine, is needed for the issue's targets."
               if not steady and firsts else "No run gave a pose." if not steady else
               f"{len(steady)} of {len(rows)} runs had a steady stream; the first pose waits for the live warm-ups "
               "(and, on a loaded machine, the detectors' first frames)."),
              "The stages hold each frame by design {:.2f}-{:.2f} s of the stream's time (outlier_filter's settle "
              "and stride, spline_fitter's and limit_filter's lag_s; bench.live.designed_lag_s), a take played at "
              "0.25x four times that in wall time: the steady latency is that lag and, beyond it, the loaded "
              "machine's queueing.".format(*designed_lag_s())]
    return "\n".join(lines) + "\n"


REPORT_SECTION = "Live: against the truth, looped, 1080x1920, the soak"
# The stages' shortest holds (where the time goes: their lag by design against the graph's):
# outlier_filter judging every frame with the shortest burst, limit_filter not re-fitting
# (a rejected angle left invalid; bench/RESULTS.md "Live outlier stage", "Live limit stage").
SHORTEST_HOLDS = ("--set", "outliers.max_burst=1", "--set", "outliers.stride=1", "--set", "limits.lag_s=0")


def format_looped(r: dict) -> str:
    m = r["meta"]
    lines = ["### Looped takes: the walk at 640x480, the demo at 1080x1920 and 640 wide", "",
             f"`{m['command']}` on {m['date']}, {m['machine']}; load average {m['load']} at the start, "
             f"{m.get('load_end', '-')} at the end. graphs/live_pose.yaml (csv_sink in the renderer's place), each take "
             f"played as cameras at speed 1 and looped (capture.loop=true, capture.max_frames: {LOOP_S:g} s of stream) "
             "so that a steady stream follows the warm-ups; columns as in \"Live into an app (VMC)\". The capture has "
             f"no size parameter: the demo's {SMALL_WIDTH}-wide takes are copies of its videos downscaled beforehand "
             "(cv2 INTER_AREA, bench.live.downscaled_video), the calibration scaled with them (bench.live.scaled_group): "
             f"what two cameras set to that size give.", "", *take_table(r["rows"]), ""]
    behind = [f"{x['take']} {x['size']}" for x in r["rows"] if ((x["vmc"] or {}).get("latency_ms_p50") or 0) > 10000]
    if behind:
        lines += [f"Latencies of minutes ({', '.join(behind)}): the capture itself fell behind the stream's clock (it "
                  "decodes both videos and publishes every pair, sleeping only when ahead: Node.pace), so a frame's "
                  "\"grab time\" by that clock came long before it was read; a camera would drop those frames instead. "
                  "The rate is what came through.", ""]
    det = r["detector"]
    lines.append("MediaPipe Pose's time per frame (motion.capture.pose.PoseDetector in one process, the frames decoded "
                 "beforehand, median after 5 frames, this run's load): " + "; ".join(
                     f"{d['size']} {d['wall_ms']:.0f} ms wall, {d['cpu_ms']:.0f} ms CPU" for d in det)
                 + ". Two cameras at 30 fps need 2 x 30 x the CPU time a second of the detectors alone, on 2 shared cores.")
    st = r["stages"]
    if st.get("graph", {}).get("stages"):
        lo, hi = designed_lag_s()
        lines += ["", "Where the time goes: the walk looped again with each stage's output recorded (launch.py --record: "
                  "the time the recorder got it, less the frames' grab time; the steady stream), with the graph's "
                  f"holds (by design {lo * 1000:.0f}-{hi * 1000:.0f} ms: bench.live.designed_lag_s) and with the "
                  "stages' shortest (outliers.max_burst=1, outliers.stride=1, limits.lag_s=0: by design 67 ms, the "
                  "outlier filter's settle; a rejected angle left invalid).", "",
                  "| stage output | graph's holds: p50 / p95 ms | shortest holds: p50 / p95 ms |", "|---|---:|---:|"]
        g, sh = st["graph"]["stages"], st.get("shortest", {}).get("stages", {})
        for t in STAGE_TOPICS:
            a, b = g.get(t, (None, None, 0)), sh.get(t, (None, None, 0))
            lines.append(f"| {t} | {_num(a[0])} / {_num(a[1])} | {_num(b[0])} / {_num(b[1])} |")
        lines.append("")
        for label, stg in (("graph's holds", g), ("shortest holds", sh)):
            steps = [(STAGE_TOPICS[i - 1].split("/")[0], t.split("/")[0], stg[t][0] - stg[STAGE_TOPICS[i - 1]][0])
                     for i, t in enumerate(STAGE_TOPICS) if i >= 2 and stg.get(t) and stg.get(STAGE_TOPICS[i - 1])
                     and stg[t][0] is not None and stg[STAGE_TOPICS[i - 1]][0] is not None]
            if steps:
                a, b, d = max(steps, key=lambda x: x[2])
                first = stg.get("pose_left/keypoints", (None,))[0]
                lines.append(f"With the {label}: the detectors' keypoints come out {_num(first)} ms (p50) after the grab "
                             f"(the capture's and the detector's queue and time, MediaPipe's CPU time above); the largest "
                             f"step is {a} to {b}, +{d:.0f} ms (its queue: a stage that cannot keep up on the shared cores).")
        lines.append("")
        for k in ("graph", "shortest"):
            v = st.get(k, {}).get("vmc") or {}
            lines.append(f"At vmc ({'the graph' if k == 'graph' else 'shortest holds'}): {_num(v.get('rate_hz'), 1)} poses/s, "
                         f"p50 {_num(v.get('latency_ms_p50'))} ms, p95 {_num(v.get('latency_ms_p95'))} ms.")
    return "\n".join(lines) + "\n"


def soak_take(shared: Path) -> dict:
    """The soak's take: the render walk's cam1 + cam2 (two 640x480 videos at 30 fps, the issue's targets')."""
    d = shared / "render" / "walk"
    return {"take": "render walk (cam1 + cam2, 640x480 @ 30 fps, 4 s)", "left": d / "videos" / "cam1.mp4",
            "right": d / "videos" / "cam2.mp4", "calibration": d / "calib.yaml", "cameras": ("cam1", "cam2")}


def _meta(command: str) -> dict:
    return {"date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "machine": results.machine("mediapipe 0.10.21"), "command": command,
            "load": ", ".join(f"{x:.1f}" for x in os.getloadavg())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help="write the section of bench/RESULTS.md")
    ap.add_argument("--shared", default=str(SHARED), help="the shared data folder (render/, pose2sim_demo/)")
    ap.add_argument("--rows", help="keep the runs' figures in this JSON file (with --format-only: read them)")
    ap.add_argument("--format-only", action="store_true", help="format the --rows file's figures, run nothing")
    ap.add_argument("--soak", action="store_true", help="the soak: the walk looped for --minutes (its figures in "
                                                        "--rows, default soak.json)")
    ap.add_argument("--minutes", type=float, default=SOAK_MINUTES, help="the soak's length after the first pose")
    ap.add_argument("--looped", action="store_true", help="the looped takes (the walk, the demo at 1080x1920 and "
                                                          "640 wide), where the time goes, the detector's time; "
                                                          "figures in --rows, default looped.json")
    a = ap.parse_args(argv)
    if a.soak:
        rows = Path(a.rows or "soak.json")
        if not a.format_only:
            t = soak_take(Path(a.shared))
            meta = {**_meta(f"python bench/live.py --soak --minutes {a.minutes:g}"), "take": t["take"]}
            with tempfile.TemporaryDirectory() as tmp:
                r = soak(Path(tmp), t["left"], t["right"], t["calibration"], t["cameras"], a.minutes * 60.0)
            meta["load_end"] = ", ".join(f"{x:.1f}" for x in os.getloadavg())
            rows.write_text(json.dumps({"soak": r, "meta": meta}, indent=1, default=str))
        saved = json.loads(rows.read_text())
        saved["soak"]["bins"] = soak_bins(saved["soak"])
        print(format_soak(saved["soak"], saved["meta"]))
        return 0
    if a.looped:
        rows = Path(a.rows or "looped.json")
        meta = _meta("python bench/live.py --looped")
        with tempfile.TemporaryDirectory() as tmp:
            work = Path(tmp)
            take_list = looped_takes(Path(a.shared), work)
            det = [detector_ms(take_list[0]["left"]), detector_ms(take_list[1]["left"]), detector_ms(take_list[2]["left"])]
            print(f"detector: {det}", flush=True)
            looped = bench(take_list, work / "takes")
            stages = {"graph": stage_run(take_list[0], work / "stages_graph"),
                      "shortest": stage_run(take_list[0], work / "stages_shortest", SHORTEST_HOLDS)}
        meta["load_end"] = ", ".join(f"{x:.1f}" for x in os.getloadavg())
        rows.write_text(json.dumps({"rows": looped, "detector": det, "stages": stages, "meta": meta}, indent=1,
                                   default=str))
        print(format_looped(json.loads(rows.read_text())))
        return 0
    if a.format_only:
        saved = json.loads(Path(a.rows).read_text())
        results.print_and_write(SECTION, format_section(saved["rows"], saved["meta"]), a.write)
        return 0
    shared = Path(a.shared)
    if not (shared / "render").is_dir() or not (shared / "pose2sim_demo").is_dir():
        print(f"bench/live.py: the takes are not at {shared} (render/, pose2sim_demo/)", file=sys.stderr)
        return 2
    meta = _meta("python bench/live.py --write")
    with tempfile.TemporaryDirectory() as tmp:
        rows = bench(takes(shared, Path(tmp)), Path(tmp))
    if a.rows:
        Path(a.rows).write_text(json.dumps({"rows": rows, "meta": meta}, indent=1, default=str))
    results.print_and_write(SECTION, format_section(rows, meta), a.write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
