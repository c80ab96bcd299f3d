"""Benchmark of the readers of inputs with more than five points: what each costs and that each gives
the clip's own points back.

Input: every real clip in ../shared/data/mocap, each as its whole-body points (the five effectors
and the shoulders, elbows, hips and knees: motion.formats.bvh's EffectorTracks.keypoints) written
four ways: the seed's five-column positions CSV (motion.formats.tables.format_positions_csv, the
baseline), a CSV with the eight limb triples after the fifteen columns (format_keypoints_csv), a
TRC in Pose2Sim's layout with its marker names, in mm and a Z-up lab's frame
(motion.formats.trc.format_trc), and the BVH file itself. Each is read from text to points (best
of 3 runs, one process, interleaved); the figures are frames per second and the ratio to the
five-column CSV in the same run, and the largest distance of the read points from the clip's.

    python bench/readers.py            # prints the table
    python bench/readers.py --write    # ... and writes its section of bench/RESULTS.md
"""
from __future__ import annotations

import argparse
import datetime
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402
from motion.formats.bvh import clip_effector_tracks, parse_bvh  # noqa: E402
from motion.formats.tables import (format_keypoints_csv, format_positions_csv, parse_keypoints_csv,  # noqa: E402
                                   parse_positions_csv)
from motion.formats.trc import format_trc, parse_trc, trc_keypoints  # noqa: E402

SECTION = "Whole-body readers"
MOCAP = ROOT.parent / "shared" / "data" / "mocap"
# Pose2Sim's marker names of the points a BVH clip gives (its Head marker: no ears in a clip).
POSE2SIM = {"Head": "Head", "LeftHand": "LWrist", "RightHand": "RWrist", "LeftFoot": "LAnkle", "RightFoot": "RAnkle",
            "LeftShoulder": "LShoulder", "RightShoulder": "RShoulder", "LeftElbow": "LElbow", "RightElbow": "RElbow",
            "LeftHip": "LHip", "RightHip": "RHip", "LeftKnee": "LKnee", "RightKnee": "RKnee"}


def readers(path: Path):
    """{reader: (read function of no argument -> (N, K, 3), the points it should give)} for one clip."""
    bvh = path.read_text()
    points = clip_effector_tracks(parse_bvh(bvh, path.name)).keypoints()
    five = format_positions_csv(points.times, points.positions[:, :5])
    body = format_keypoints_csv(points.times, points.names, points.positions)
    trc = format_trc(points.times, [POSE2SIM[n] for n in points.names], points.positions, "mm", "Z")
    return points, {
        "five-column CSV": (lambda: parse_positions_csv(five, "five.csv")[1], points.positions[:, :5]),
        "whole-body CSV (13 points)": (lambda: parse_keypoints_csv(body, "body.csv").positions, points.positions),
        "TRC, mm, Z-up (13 markers)": (lambda: trc_keypoints(parse_trc(trc, "p.trc")).positions, points.positions),
        "BVH (13 points by FK)": (lambda: clip_effector_tracks(parse_bvh(bvh, path.name)).keypoints().positions,
                                  points.positions),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help="write the section of bench/RESULTS.md")
    ap.add_argument("--runs", type=int, default=3)
    a = ap.parse_args()
    clips = sorted(MOCAP.glob("*.bvh"))
    if not clips:
        print(f"no clips in {MOCAP}", file=sys.stderr)
        return 1
    load = os.getloadavg()
    rows = []
    for path in clips:
        points, fns = readers(path)
        best = {name: np.inf for name in fns}
        for _ in range(a.runs):
            for name, (read, _) in fns.items():
                t = time.perf_counter()
                read()
                best[name] = min(best[name], time.perf_counter() - t)
        for name, (read, want) in fns.items():
            err_mm = 1000 * float(np.nanmax(np.abs(read() - want)))
            n = points.times.shape[0]
            rows.append((path.name, name, n, best[name], n / best[name], best["five-column CSV"] / best[name], err_mm))
    load_after = os.getloadavg()
    lines = [f"## {SECTION}", "",
             f"`python bench/readers.py --write` ({datetime.date.today().isoformat()}; {results.machine()}; "
             f"load average {load[0]:.1f} before, {load_after[0]:.1f} after: the 2 cores shared with other work, "
             f"so compare the ratios, measured in the same run, not the seconds). Each clip's whole-body points "
             f"written four ways and read back from text, best of {a.runs} runs; method: bench/readers.py's "
             f"docstring.", "",
             "| clip | reader | frames | best (s) | frames/s | speed vs five-column CSV | largest error (mm) |",
             "|---|---|---:|---:|---:|---:|---:|"]
    for clip, name, n, t, fps, ratio, err in rows:
        lines.append(f"| {clip} | {name} | {n} | {t:.3f} | {fps:.0f} | {ratio:.2f} | {err:.2g} |")
    by_reader: dict[str, list[float]] = {}
    for _, name, _, _, _, ratio, _ in rows:
        by_reader.setdefault(name, []).append(ratio)
    lines += ["", "Median speed against the five-column CSV over the clips: "
              + "; ".join(f"{name} {np.median(r):.2f}" for name, r in by_reader.items()) + "."]
    text = "\n".join(lines) + "\n"
    results.print_and_write(SECTION, text, a.write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
