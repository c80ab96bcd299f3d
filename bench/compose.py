"""Benchmark of `launch.py --compose` (a graph's stages in one process, bus.graph.compose) offline.

A small session of video takes (graphs/video.yaml, MediaPipe run: the detectors stay in processes
of their own): the Pose2Sim demo's pair cam01+cam02 with the lab calibration imported (as
bench/batch.py builds it) and the renders' walk cam1+cam2 with its true calibration. Each take is
run plain and composed, alternating (the order swapped each round), with the very settings
tools.batch gives it: wall time, CPU seconds of launch.py and every node process (they are reaped,
so RUSAGE_CHILDREN counts them), and whether every output file is byte-identical to the plain
run's (all but bench/batch.py's NOT_COMPARED: log, video, images, report). With `--batch`, the same
session (or with `--mixed`, bench/batch.py's session of takes of different lengths: BVH clips,
three demo pairs, the renders' walk with 4 cameras and dance with 3) through tools.batch with
`--compose` and `--no-compose`, alternating, the outputs compared between the two.

    python bench/compose.py --rounds 2 [--batch 2] [--json OUT.json]
    python bench/compose.py --rounds 0 --batch 1 --mixed
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.batch import ENV, SHARED, batch, build_session, children_cpu_s, differing, mixed_session  # noqa: E402
from tools.batch import OUTPUT_PARAM, find_takes, launch_argv  # noqa: E402


def session(folder: Path) -> Path:
    """bench/batch.py's session cut to the demo's cam01+cam02, and the renders' walk cam1+cam2."""
    build_session(folder, clips=0)
    for extra in ("demo_cam03_cam04", "demo_cam01_cam04"):
        for f in (folder / extra).iterdir():
            f.unlink()
        (folder / extra).rmdir()
    take = folder / "render_walk2"
    take.mkdir()
    for cam in ("cam1", "cam2"):
        (take / f"{cam}.mp4").symlink_to(SHARED / "render" / "walk" / "videos" / f"{cam}.mp4")
    (take / "calib.yaml").symlink_to(SHARED / "render" / "walk" / "calib.yaml")
    return folder


def run_take(take, out: Path, compose: bool) -> dict:
    argv = launch_argv(ROOT / "launch.py", ROOT / take.graph, take.sets + [f"{OUTPUT_PARAM[take.graph]}={out / take.name}"],
                       compose)
    load = os.getloadavg()[0]
    cpu0, t0 = children_cpu_s(), time.perf_counter()
    with open(out / f"{take.name}.log", "wb") as log:
        code = subprocess.run(argv, cwd=ROOT, env=ENV, stdout=log, stderr=subprocess.STDOUT).returncode
    return {"wall": time.perf_counter() - t0, "cpu": children_cpu_s() - cpu0, "exit": code, "load": load}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--batch", type=int, default=0, metavar="ROUNDS", help="tools.batch on and off, this many rounds")
    ap.add_argument("--mixed", action="store_true", help="--batch on bench/batch.py's session of mixed lengths")
    ap.add_argument("--composed-first", action="store_true", help="--batch's first round composed first")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--keep", type=Path, help="a folder for the runs (default: a temporary one)")
    a = ap.parse_args(argv)
    work = a.keep or Path(tempfile.mkdtemp(prefix="compose-bench-"))
    sess = mixed_session(work / "session") if a.mixed else session(work / "session")
    takes, _ = find_takes(sess)
    rows, same = [], {}
    for r in range(a.rounds):
        for take in takes:
            for compose in ((False, True) if r % 2 == 0 else (True, False)):
                out = work / f"r{r}_{'composed' if compose else 'plain'}"
                out.mkdir(exist_ok=True)
                row = {"round": r, "take": take.name, "composed": compose, **run_take(take, out, compose)}
                rows.append(row)
                print(json.dumps(row), flush=True)
        ref = work / f"r{r}_plain"
        same[r] = differing(ref, work / f"r{r}_composed") + differing(work / "r0_plain", ref)
        print(f"round {r}: files differing from plain: {same[r] or 'none'}", flush=True)
    batches = []
    for r in range(a.batch):
        for compose in ((False, True) if (r + a.composed_first) % 2 == 0 else (True, False)):
            out = work / f"batch{r}_{'composed' if compose else 'plain'}"
            load = os.getloadavg()[0]
            cpu0 = children_cpu_s()
            wall, code, _ = batch(sess, out, "--force", "--compose" if compose else "--no-compose")
            row = {"round": r, "composed": compose, "wall": wall, "cpu": children_cpu_s() - cpu0, "exit": code,
                   "load": load}
            other = work / f"batch{r}_{'plain' if compose else 'composed'}"
            if other.exists():
                row["differing"] = differing(other, out)
            batches.append(row)
            print(json.dumps(row), flush=True)
    if a.json:
        a.json.write_text(json.dumps({"takes": rows, "differing": same, "batch": batches}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
