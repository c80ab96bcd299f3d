"""Benchmark of markerless detection throughput: one pose_detector node per camera against the same
detector called in one process on both views.

Input: the Pose2Sim demo's cam01 + cam02 (../shared/data/pose2sim_demo, 100 frames of 1080x1920 at
60 fps each), its QCA calibration fitted to the videos (motion.capture.calibration_formats).

- The graph: stereo_capture (source video, flat out) -> pose_detector x2 (left, right; one process
  each) -> triangulate (detector=pose) -> the recorder, lossless. Rate = triangulated pairs / time
  between the first and the last one (the log times of triangulate/effectors, recorded alone),
  so process start-up and model loading are reported apart (launch to exit).
- In one process: the same video reader (media.recordings.VideoPairReader), two PoseDetectors
  (one per camera: each tracks its person) called one after the other on each pair, and the same
  left/right fix and triangulation (motion.capture.pose.triangulate_pose_views, the last known positions
  carried as triangulate does); timed from the first pair to the last, the detectors built beforehand.
- The two must give the same effectors (same frames, same detector in the same order per camera).

Runs alternate (graph, one process, graph, ...) so a shared machine's load hits both alike; the
ratio is the median of the per-round ratios.

    python bench/pose_throughput.py              # prints the numbers
    python bench/pose_throughput.py --write      # ... and writes its section of bench/RESULTS.md
    python bench/pose_throughput.py --rounds 1   # one round
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import datetime
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402
from bench.accuracy import launch_graph  # noqa: E402

SECTION = "Markerless detection throughput"
DEMO = Path(os.environ.get("MOCAP_SHARED_DATA", ROOT.parent / "shared" / "data")) / "pose2sim_demo"
# The live graph's triangulate thresholds (its mode: frame by frame, as here).
TRI = results.graph_params("live_pose.yaml", "triangulate", ("max_reprojection_px", "max_epipolar_px"))
TARGET = 15.0


def machine() -> str:
    import cv2

    try:
        import mediapipe
        mp = mediapipe.__version__
    except Exception:  # noqa: BLE001 - only a label
        mp = "?"
    return results.machine(f"OpenCV {cv2.__version__}", f"mediapipe {mp}")


def demo_calibration(work: Path) -> Path:
    from bench.video import demo_cameras

    group, _ = demo_cameras(DEMO, ("cam01", "cam02"))
    path = work / "calib.yaml"
    group.stereo("cam01", "cam02").save(path)
    return path


def graph_yaml(work: Path, left: Path, right: Path, calib: Path) -> Path:
    g = {"name": "pose_throughput", "nodes": [
        {"id": "capture", "type": "stereo_capture", "params": {"source": "video", "left": str(left), "right": str(right)},
         "outputs": {"left": "CameraFrame", "right": "CameraFrame"}},
        {"id": "pose_left", "type": "pose_detector", "params": {"camera": "left"}, "inputs": {"image": "capture/left"},
         "outputs": {"keypoints": "CameraKeypoints"}},
        {"id": "pose_right", "type": "pose_detector", "params": {"camera": "right"},
         "inputs": {"image": "capture/right"}, "outputs": {"keypoints": "CameraKeypoints"}},
        {"id": "triangulate", "type": "triangulate", "params": {"calibration": str(calib), "detector": "pose", **TRI},
         "inputs": {"left": "pose_left/keypoints", "right": "pose_right/keypoints"},
         "outputs": {"effectors": "EffectorFrame", "detections": "PoseDetections"}},
    ]}   # the consumer of triangulate/effectors is the recorder (--record, that topic alone)
    path = work / "pose_throughput.yaml"
    path.write_text(yaml.safe_dump(g, sort_keys=False))
    return path


def run_graph(graph: Path, work: Path) -> dict:
    from bus.record import read_log
    from msgs import EndOfStream

    mcap = work / "tri.mcap"
    res = launch_graph(graph, extra=["--record", str(mcap), "--topics", "triangulate/effectors"], timeout_s=900)
    wall = res.wall_s
    if res.returncode != 0:
        raise RuntimeError(f"graph failed ({res.returncode}):\n{res.stderr[-3000:]}")
    logged = [m for m in read_log(str(mcap), {"triangulate/effectors"}) if not isinstance(m.msg, EndOfStream)]
    times = np.array([m.log_time_ns for m in logged], np.float64) / 1e9
    pos = np.concatenate([m.msg.positions for m in logged])
    return {"pairs": len(logged), "rate": (len(times) - 1) / (times[-1] - times[0]), "wall_s": wall,
            "startup_s": wall - (times[-1] - times[0]), "positions": pos}


def run_in_process(left: Path, right: Path, calib_path: Path) -> dict:
    from bus.params import resolve_params
    from media.recordings import VideoPairReader
    from motion.capture.multiview import load_camera_group
    from motion.capture.pose import PoseDetector
    from nodes.triangulate import Triangulate, live_pose_triangulation

    # what the triangulate node does, with the graph's params
    live = live_pose_triangulation(load_camera_group(calib_path).stereo(0, 1),
                                   resolve_params(Triangulate.params, TRI, "bench triangulate"))
    detectors = [PoseDetector(), PoseDetector()]
    reader = VideoPairReader(str(left), str(right))
    out = []
    t0 = None
    try:
        for _, l_img, r_img, _ in reader.pairs():
            if t0 is None:
                t0 = time.perf_counter()
            rl, rr = detectors[0].detect(l_img), detectors[1].detect(r_img)
            out.append(live.push(*(np.stack([getattr(rl, f), getattr(rr, f)]) for f in
                                   ("effectors_px", "effectors_conf", "effectors_reason", "keypoints_px",
                                    "keypoints_conf"))).positions)
        dt = time.perf_counter() - t0
    finally:
        reader.close()
        for d in detectors:
            d.close()
    # From the first decoded pair: n pairs detected and triangulated (n - 1 further decodes) in dt.
    return {"pairs": len(out), "rate": len(out) / dt, "positions": np.stack(out)}


def section(rounds: list[dict]) -> str:
    g = np.array([r["graph"]["rate"] for r in rounds])
    p = np.array([r["process"]["rate"] for r in rounds])
    ratio = float(np.median(g / p))
    same = all(r["same"] for r in rounds)
    lines = [f"## {SECTION}", "",
             f"`python bench/pose_throughput.py --write`, {datetime.date.today().isoformat()}; {machine()} "
             "(a 2-core machine shared with other agents' work while this ran: rates vary from run to run, "
             "the ratio less).", "",
             "MediaPipe Pose (legacy solutions API, model_complexity=1, video mode, motion.capture.pose) on the Pose2Sim demo's "
             "cam01 + cam02 (100 pairs of 1080x1920 at 60 fps), flat out, lossless: the graph (stereo_capture -> "
             "pose_detector x2, one process per camera -> triangulate detector=pose -> recorder) against the same "
             "decoding, the two detectors and the triangulation called in one process, one view after the other. "
             "Graph rate: triangulated pairs over the time between the first and the last (start-up apart); "
             "one process: the same from the first decoded pair. Load: the 1-minute load average before the "
             "round (other agents' work on the same 2 cores).", "",
             "| round | load before | graph pairs/s | one process pairs/s | ratio | graph start-up s | same effectors |",
             "|---|---|---|---|---|---|---|"]
    for i, r in enumerate(rounds, 1):
        lines.append(f"| {i} | {r.get('load', float('nan')):.1f} | {r['graph']['rate']:.1f} | {r['process']['rate']:.1f} | "
                     f"{r['graph']['rate'] / r['process']['rate']:.2f}x | {r['graph']['startup_s']:.1f} | "
                     f"{'yes' if r['same'] else 'NO'} |")
    met = "met" if np.median(g) >= TARGET else "missed"
    lines += ["", f"Median: graph {np.median(g):.1f} pairs/s, one process {np.median(p):.1f} pairs/s, ratio "
                  f"{ratio:.2f}x (median of the rounds' ratios). Target >= {TARGET:.0f} pairs/s with the per-camera "
                  f"detector nodes: {met}. The graph and the one process give "
                  f"{'identical effectors' if same else 'DIFFERENT effectors'} (NaN where missing).", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--write", action="store_true", help="write the section of bench/RESULTS.md")
    a = ap.parse_args(argv)
    left, right = DEMO / "videos" / "cam01.mp4", DEMO / "videos" / "cam02.mp4"
    if not left.is_file() or not right.is_file():
        print(f"the Pose2Sim demo videos are not at {DEMO / 'videos'}", file=sys.stderr)
        return 2
    rounds = []
    with tempfile.TemporaryDirectory(prefix="pose-bench-") as tmp:
        work = Path(tmp)
        calib = demo_calibration(work)
        graph = graph_yaml(work, left, right, calib)
        for i in range(a.rounds):
            load = os.getloadavg()[0]
            g = run_graph(graph, work)
            p = run_in_process(left, right, calib)
            same = g["positions"].shape == p["positions"].shape and np.allclose(
                g["positions"], p["positions"], equal_nan=True, rtol=0, atol=1e-9)
            rounds.append({"graph": g, "process": p, "same": same, "load": load})
            print(f"round {i + 1}: graph {g['rate']:.1f} pairs/s ({g['pairs']} pairs, start-up {g['startup_s']:.1f} s), "
                  f"one process {p['rate']:.1f} pairs/s, ratio {g['rate'] / p['rate']:.2f}x, same effectors {same}",
                  flush=True)
    text = section(rounds)
    print(text)
    if a.write:
        results.write_section(SECTION, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
