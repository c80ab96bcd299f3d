"""The live outlier stage's lag: what its settle (max_burst + 1 frames) and stride cost and what
lowering them loses, on the renders' MediaPipe landmarks against the truth.

graphs/live_pose.yaml's `outliers` node itself (bus.harness.feed_edge, one frame a message, live)
is fed MediaPipe's landmarks of the live pair (cam1+cam2) triangulated with the true cameras
(bench.one_euro.clip_inputs before its outlier step; 13 points, the five effectors first), with
each setting of max_burst and stride. Per setting:
- lag: the frames a frame is held (settle to settle + stride - 1), in ms at 30 fps;
- gross kept: samples it let through that are farther than 0.15 m from the truth (each point's
  median offset from the truth removed: a landmark is not the rig's joint), of those the
  triangulation gave; good removed: samples it marked that were within 0.05 m of the truth;
- detections a frame: 1 / stride (each one a detection over the 1 s window: the stage's CPU).
The graph's setting was chosen on the walk (the least lag that keeps no more gross samples than
the old setting, max_burst 4, stride 12, removes at most twice its good ones and detects at most
every other frame); the dance is held out. Two 4 s takes: a few samples decide.
    python bench/live_outliers.py [--write]
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import datetime
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if sys.path[0] != str(ROOT):
    sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402
from bench.one_euro import DATA, POINTS, VIEWS, renders_section_main  # noqa: E402

GRAPH = ROOT / "graphs" / "live_pose.yaml"
SETTINGS = ((4, 12), (4, 4), (4, 2), (3, 2), (2, 2), (2, 1), (1, 2), (1, 1))
GROSS_M, GOOD_M = 0.15, 0.05
SECTION = "Live outlier stage: its lag against what it catches"
# the five effectors first (KeypointFrame), the nose standing for the head
ORDER = ("Nose", "LeftHand", "RightHand", "LeftFoot", "RightFoot", "LeftShoulder", "RightShoulder", "LeftElbow",
         "RightElbow", "LeftHip", "RightHip", "LeftKnee", "RightKnee")
NAMES = ["Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot", "left_shoulder", "right_shoulder", "left_elbow",
         "right_elbow", "left_hip", "right_hip", "left_knee", "right_knee"]


def raw_inputs(clip: str):
    """(times, triangulated (N, 13, 3) NaN where not seen, valid (N, 13), truth (N, 13, 3)), ORDER's points."""
    from motion.capture.multiview import load_camera_group

    root = DATA / "render" / clip
    group = load_camera_group(root / "calib.yaml").subset(list(VIEWS))
    by_name = {v: k for k, v in POINTS.items()}
    lm = np.stack([np.load(root / "mediapipe" / f"{v}.npy") for v in VIEWS])[:, :, [by_name[n] for n in ORDER]]
    tri = group.triangulate(lm[..., :2], lm[..., 3], max_reprojection_px=15.0)
    a = np.genfromtxt(root / "truth.csv", delimiter=",", names=True)
    truth = np.stack([np.stack([a[f"{n}{c}"] for c in "XYZ"], axis=1) for n in ORDER], axis=1)
    return a["time"], np.where(tri.valid[..., None], tri.points, np.nan), tri.valid, truth


def live_mask(times, pts, valid, max_burst: int, stride: int) -> np.ndarray:
    """The live node's outlier marks (N, P) with these settings (its own code, run alone)."""
    from bus.harness import feed_edge
    from nodes.common import keypoint_frame

    msgs = [keypoint_frame(NAMES, times[i:i + 1], pts[i:i + 1], valid[i:i + 1]) for i in range(len(times))]
    run = feed_edge(GRAPH, "outliers", {"keypoints": msgs}, params={"max_burst": max_burst, "stride": stride})
    if run.returncode != 0:
        raise RuntimeError(run.log[-2000:])
    out = run.outputs["keypoints"]
    kept = np.concatenate([m.valid for m in out])
    if kept.shape != valid.shape:
        raise RuntimeError(f"{len(kept)} frames out of {len(valid)}")
    return valid & ~kept


def rows(clip: str):
    times, pts, valid, truth = raw_inputs(clip)
    off = np.nanmedian(np.where(valid[..., None], pts - truth, np.nan), axis=0)
    dist = np.linalg.norm(pts - off - truth, axis=2)
    gross, good = valid & (dist > GROSS_M), valid & (dist < GOOD_M)
    out = {}
    for mb, stride in SETTINGS:
        mask = live_mask(times, pts, valid, mb, stride)
        settle = mb + 1
        out[(mb, stride)] = {"lag_ms": (1000 * settle / 30, 1000 * (settle + stride - 1) / 30),
                             "gross_kept": int((gross & ~mask).sum()), "gross": int(gross.sum()),
                             "good_removed": int((good & mask).sum()), "good": int(good.sum()),
                             "marked": int(mask.sum()), "per_frame": 1 / stride}
    return out


def choose(walk: dict) -> tuple:
    old = walk[(4, 12)]["gross_kept"]
    ok = [k for k, r in walk.items() if r["gross_kept"] <= old and r["per_frame"] <= 0.5
          and r["good_removed"] <= 2 * walk[(4, 12)]["good_removed"]]
    return min(ok, key=lambda k: (walk[k]["lag_ms"][1], walk[k]["good_removed"])) if ok else (4, 12)


def section() -> str:
    by = {c: rows(c) for c in ("walk", "dance")}
    chosen = choose(by["walk"])
    lines = [f"## {SECTION}", "", f"Run {datetime.date.today().isoformat()}, {results.machine()}; `python bench/live_outliers.py --write`.",
             "", " ".join(__doc__.split("\n\n")[1].split("    python")[0].split()), "",
             f"Chosen on the walk: max_burst {chosen[0]}, stride {chosen[1]} (graphs/live_pose.yaml); the dance held out.",
             "", "| max_burst, stride | lag ms | detections a frame | walk: gross kept | good removed | marked "
                 "| dance (held out): gross kept | good removed | marked |", "|---|---|---|---|---|---|---|---|---|"]
    for k in SETTINGS:
        w, d = by["walk"][k], by["dance"][k]
        mark = " **(chosen)**" if k == chosen else (" (the old)" if k == (4, 12) else "")
        lines.append(f"| {k[0]}, {k[1]}{mark} | {w['lag_ms'][0]:.0f}-{w['lag_ms'][1]:.0f} | {w['per_frame']:.2f} | "
                     f"{w['gross_kept']} of {w['gross']} | {w['good_removed']} of {w['good']} | {w['marked']} | "
                     f"{d['gross_kept']} of {d['gross']} | {d['good_removed']} of {d['good']} | {d['marked']} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    return renders_section_main(argv, __doc__, SECTION, section)


if __name__ == "__main__":
    raise SystemExit(main())
