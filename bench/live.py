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
if sys.path[0] != str(ROOT):   # first: bench/bus.py must not stand for the package bus
    sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402

SECTION = "Live into an app (VMC)"
SHORT_WARMUP_S = 0.5        # the second run of a render take: its heading from the first 0.5 s, its body given
SLOW = 0.25                 # the dance again at this speed (a 7.5 fps camera): a 16 s take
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


def bench(shared: Path, work: Path) -> list[dict]:
    from tools.vmc_listen import VmcReceiver

    rows = []
    for i, t in enumerate(takes(shared, work)):
        run_dir = work / f"run{i}"
        run_dir.mkdir()
        with VmcReceiver() as rx:
            code, log, out = run_live(run_dir, t["left"], t["right"], t["calibration"], t["cameras"], rx.port,
                                      t["sets"])
            m = _VMC_SENT.search(log)
            sent = int(m.group(1)) if m else 0
            frames = rx.wait_for(sent)
        summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
        m = _VMC_LIVE.search(log)
        rows.append({**{k: t[k] for k in ("take", "pair", "size", "frames", "warm-up")}, "exit": code, "sent": sent,
                     "received": len(frames), "whole": sum(rx.whole(f) for f in frames), "bad": len(rx.bad),
                     "vmc": json.loads(m.group(1)) if m else None, "sink": summary.get("live"),
                     "detectors": {k: int(v) for k, v in _DETECTOR.findall(log)}})
        print(f"{t['take']} (warm-up {t['warm-up']}): exit {code}, {sent} sent, {len(frames)} received; vmc {rows[-1]['vmc']}; "
              f"sink {rows[-1]['sink']}", flush=True)
    return rows


def _ms(live: dict, key: str) -> str:
    v = live.get(key)
    return "-" if v is None else f"{v:.0f}"


def designed_lag_s(fps: float = 30.0) -> tuple[float, float]:
    """(shortest, longest) lag of a frame that graphs/live_pose.yaml's stages hold by design, in the
    stream's seconds at `fps`: outlier_filter's settle to settle + stride - 1 frames, spline_fitter's
    and limit_filter's lag_s (their node defaults where the graph sets none; the spline's none with
    live_filter one_euro, which sends each frame as it comes)."""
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
    spline = 0.0 if param("spline", SplineFitter, "live_filter") == "one_euro" else param("spline", SplineFitter, "lag_s")
    fixed = spline + param("limits", LimitFilter, "lag_s")
    return fixed + settle / fps, fixed + (settle + stride - 1) / fps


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
             "| take | size | warm-up | exit | poses sent / received whole | rate (poses/s) | p50 ms vmc / sink | "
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help="write the section of bench/RESULTS.md")
    ap.add_argument("--shared", default=str(SHARED), help="the shared data folder (render/, pose2sim_demo/)")
    ap.add_argument("--rows", help="keep the runs' figures in this JSON file (with --format-only: read them)")
    ap.add_argument("--format-only", action="store_true", help="format the --rows file's figures, run nothing")
    a = ap.parse_args(argv)
    if a.format_only:
        saved = json.loads(Path(a.rows).read_text())
        results.print_and_write(SECTION, format_section(saved["rows"], saved["meta"]), a.write)
        return 0
    shared = Path(a.shared)
    if not (shared / "render").is_dir() or not (shared / "pose2sim_demo").is_dir():
        print(f"bench/live.py: the takes are not at {shared} (render/, pose2sim_demo/)", file=sys.stderr)
        return 2
    meta = {"date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "machine": results.machine("mediapipe 0.10.21"),
            "load": ", ".join(f"{x:.1f}" for x in os.getloadavg())}
    with tempfile.TemporaryDirectory() as tmp:
        rows = bench(shared, Path(tmp))
    if a.rows:
        Path(a.rows).write_text(json.dumps({"rows": rows, "meta": meta}, indent=1, default=str))
    results.print_and_write(SECTION, format_section(rows, meta), a.write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
