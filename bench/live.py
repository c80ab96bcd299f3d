"""Benchmark of the live graph into an app (issue #28): graphs/live_pose.yaml with recorded videos
played as cameras (capture.source=video, capture.speed=1: each frame published at its own time,
the detectors' `mode: latest` dropping what they cannot keep up with, as with a camera), its poses
sent over the VMC protocol to a receiver in this process (tools.vmc_listen.VmcReceiver, as an app).

Per take: the poses the app received, glass-to-pose latency p50/p95 and the rate of the steady
stream (nodes.common.LiveMeter: the poses of frames grabbed after the first pose came out), where
vmc_sender sends (its log) and where the sink takes them (summary.json's live), the camera frames
that became no pose, each detector's frames taken of those played, and the wait for the first pose
(the live warm-ups). The takes: the render walk and dance (cam1 + cam2, 640x480 and 540x960 at
30 fps) and the Pose2Sim demo (cam01 + cam02, 1080x1920 at 60 fps), at their own size. csv_sink
takes the renderer's place (the graph's other nodes and settings are its own).

    python bench/live.py            # prints the section
    python bench/live.py --write    # ... and writes the "Live into an app (VMC)" section of bench/RESULTS.md

Times depend on the machine and its load (2 shared cores): the load average is written beside them.
Not here yet (the issue's bench/live.py): the 10-minute soak and 640x480 copies of the larger takes.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402

SECTION = "Live into an app (VMC)"
SHARED = ROOT.parent / "shared" / "data"
_DETECTOR = re.compile(r"\[(pose_left|pose_right)\] INFO done: in image \(\S+\): received (\d+)")
_VMC_LIVE = re.compile(r"\[vmc\] INFO live: (\{.*\})")
_VMC_SENT = re.compile(r"\[vmc\] INFO vmc: (\d+) frame\(s\) sent")


def live_graph(work: Path, out_dir: Path, detectors_reliable: bool = False) -> Path:
    """graphs/live_pose.yaml with csv_sink writing `out_dir` in the renderer's place (its video and
    BVH are not what is measured), written to `work`. `detectors_reliable`: the detectors take every
    frame (tests: what comes through then does not depend on the machine's speed)."""
    import yaml

    g = yaml.safe_load((ROOT / "graphs" / "live_pose.yaml").read_text())
    for n in g["nodes"]:
        if detectors_reliable and n["type"] == "pose_detector":
            n["inputs"] = {k: v["source"] if isinstance(v, dict) else v for k, v in n["inputs"].items()}
    g["nodes"] = [n for n in g["nodes"] if n["id"] != "renderer"] + [{
        "id": "sink", "type": "csv_sink", "params": {"dir": str(out_dir)},
        "inputs": {"body": "limits/body", "checked_body": "limits/checked_body",
                   "keypoint_flags": "lengths/keypoints", "flags": "lengths/effectors"}}]
    path = work / "live_vmc.yaml"
    path.write_text(yaml.safe_dump(g, sort_keys=False))
    return path


def run_live(work: Path, left: Path, right: Path, calibration: Path, cameras, port: int, sets=(),
             detectors_reliable: bool = False):
    """Run the live graph (live_graph) on two videos played as cameras, its vmc node sending to
    `port`; returns (exit status, log, the sink's folder)."""
    out = work / "out"
    cmd = [sys.executable, "launch.py", str(live_graph(work, out, detectors_reliable)), "--no-progress", "--set", "capture.source=video",
           "--set", "capture.speed=1", "--set", f"capture.left={left}", "--set", f"capture.right={right}",
           "--set", f"triangulate.calibration={calibration}", "--set", f"triangulate.cameras=[{', '.join(cameras)}]",
           "--set", f"vmc.port={port}", *sets]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=900,
                         env={**os.environ, "MOCAP_HOME": str(work)})
    return res.returncode, res.stdout + res.stderr, out


def takes(shared: Path, work: Path) -> list[dict]:
    from bench.video import demo_cameras

    out = []
    for clip, size in (("walk", "640x480"), ("dance", "540x960")):
        d = shared / "render" / clip
        out.append({"take": f"render {clip}", "pair": "cam1 + cam2", "size": f"{size} @ 30 fps", "frames": 120,
                    "left": d / "videos" / "cam1.mp4", "right": d / "videos" / "cam2.mp4",
                    "calibration": d / "calib.yaml", "cameras": ("cam1", "cam2")})
    demo = shared / "pose2sim_demo"
    group, _ = demo_cameras(demo, ("cam01", "cam02"))
    calib = work / "demo_calib.yaml"
    group.save(calib)
    out.append({"take": "Pose2Sim demo", "pair": "cam01 + cam02", "size": "1080x1920 @ 60 fps", "frames": 100,
                "left": demo / "videos" / "cam01.mp4", "right": demo / "videos" / "cam02.mp4",
                "calibration": calib, "cameras": ("cam01", "cam02")})
    return out


def bench(shared: Path, work: Path) -> list[dict]:
    from tools.vmc_listen import VmcReceiver

    rows = []
    for i, t in enumerate(takes(shared, work)):
        run_dir = work / f"run{i}"
        run_dir.mkdir()
        with VmcReceiver() as rx:
            code, log, out = run_live(run_dir, t["left"], t["right"], t["calibration"], t["cameras"], rx.port)
            m = _VMC_SENT.search(log)
            sent = int(m.group(1)) if m else 0
            frames = rx.wait_for(sent)
        summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
        m = _VMC_LIVE.search(log)
        rows.append({**{k: t[k] for k in ("take", "pair", "size", "frames")}, "exit": code, "sent": sent,
                     "received": len(frames), "whole": sum(rx.whole(f) for f in frames), "bad": len(rx.bad),
                     "vmc": json.loads(m.group(1)) if m else None, "sink": summary.get("live"),
                     "detectors": {k: int(v) for k, v in _DETECTOR.findall(log)}})
        print(f"{t['take']}: exit {code}, {sent} sent, {len(frames)} received; vmc {rows[-1]['vmc']}; "
              f"sink {rows[-1]['sink']}", flush=True)
    return rows


def _ms(live: dict, key: str) -> str:
    v = live.get(key)
    return "-" if v is None else f"{v:.0f}"


def format_section(rows, meta) -> str:
    lines = [f"## {SECTION}", "",
             f"`python bench/live.py --write` on {meta['date']}, {meta['machine']}; load average {meta['load']} at "
             "the start (five agents share the 2 cores: the times are this run's, not the machine's best). "
             "graphs/live_pose.yaml, each take's two videos played as cameras at their own rate "
             "(capture.source=video, capture.speed=1), csv_sink in the renderer's place, vmc_sender sending to a "
             "VMC receiver in the benchmark's process (tools.vmc_listen.VmcReceiver). Latency: glass-to-pose "
             "of the steady stream (the poses of frames grabbed after the first pose came out), at vmc as it "
             "sends / at the sink as it takes them (nodes.common.LiveMeter); nothing was tuned.", "",
             "| take | size | exit | poses sent / received whole | rate (poses/s) | p50 ms vmc / sink | "
             "p95 ms vmc / sink | first pose after | frames without a pose | frames taken by the detectors (L, R) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        v, s, det = r["vmc"] or {}, r["sink"] or {}, r["detectors"]
        rate = "-" if v.get("rate_hz") is None else f"{v['rate_hz']:.1f}"
        first = "-" if s.get("first_pose_s") is None else f"{s['first_pose_s']:.1f} s"
        dropped = "-" if s.get("dropped") is None else s["dropped"]
        lines.append(
            f"| {r['take']} ({r['pair']}) | {r['size']} | {r['exit']} | {r['sent']} / {r['whole']} | {rate} | "
            f"{_ms(v, 'latency_ms_p50')} / {_ms(s, 'latency_ms_p50')} | {_ms(v, 'latency_ms_p95')} / "
            f"{_ms(s, 'latency_ms_p95')} | {first} | {dropped} of {r['frames']} | "
            f"{det.get('pose_left', '-')}, {det.get('pose_right', '-')} of {r['frames']} |")
    lines += ["", "Every pose vmc sent arrived whole at the receiver (the root, the 19 bones, OK, T in one bundle) "
              "where the two counts agree. The first pose waits for the live warm-ups (the scaler's body estimate "
              "holds the frames back until each hand and foot has been seen often enough): on these 4-second takes "
              "that is most of the take, so the steady stream is short and its figures few."]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help="write the section of bench/RESULTS.md")
    ap.add_argument("--shared", default=str(SHARED), help="the shared data folder (render/, pose2sim_demo/)")
    a = ap.parse_args(argv)
    shared = Path(a.shared)
    if not (shared / "render").is_dir() or not (shared / "pose2sim_demo").is_dir():
        print(f"bench/live.py: the takes are not at {shared} (render/, pose2sim_demo/)", file=sys.stderr)
        return 2
    meta = {"date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "machine": results.machine("mediapipe 0.10.21"),
            "load": ", ".join(f"{x:.1f}" for x in os.getloadavg())}
    with tempfile.TemporaryDirectory() as tmp:
        rows = bench(shared, Path(tmp))
    results.print_and_write(SECTION, format_section(rows, meta), a.write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
