"""The live limit stage's lag: what lowering limit_filter's lag_s loses, on the renders.

The full body of a render (walk, dance), as the live graph makes it: MediaPipe's landmarks of the
live pair (cam1+cam2) triangulated with the true cameras, outliers removed
(motion.curves.outliers.detect_outliers), the live One Euro filter (graphs/live_pose.yaml's
spline settings), the body measured over the take (motion.body.full.estimate_full_body) and
solved per frame (solve_full_body). graphs/live_pose.yaml's `limits` node itself (bus.harness.feed_edge,
one frame a message, live) takes it at each lag_s. Per lag: the frames whose angles it rejected
(a frame's check does not look at its neighbours, so these do not change with the lag), and on
those the re-fitted angles' difference from the whole-take (offline) re-fit, deg (median and
max over the rejected joint-frames), and the rejected joint-frames left invalid (not bridged).
Kept frames leave the stage unchanged at every lag. Chosen on the walk (the least lag whose
largest difference is within 2 deg of the old 0.2 s's, none left invalid more), the dance held out.
    python bench/live_limits.py [--write]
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
from bench.one_euro import DATA, VIEWS, renders_section_main  # noqa: E402

GRAPH = ROOT / "graphs" / "live_pose.yaml"
LAGS = (0.2, 0.1, 0.067, 0.034, 0.0)
SECTION = "Live limit stage: its lag against the re-fit"
# motion.body.full.KEYPOINTS -> MediaPipe landmark(s) (averaged)
MP = {"Head": (7, 8), "LeftHand": (15,), "RightHand": (16,), "LeftFoot": (27,), "RightFoot": (28,),
      "LeftShoulder": (11,), "RightShoulder": (12,), "LeftElbow": (13,), "RightElbow": (14,), "LeftHip": (23,),
      "RightHip": (24,), "LeftKnee": (25,), "RightKnee": (26,), "Nose": (0,), "LeftEar": (7,), "RightEar": (8,)}


def live_body(clip: str):
    """(times, root (N, 3), rotations (N, J, 3), valid (N, J), body) of the render as the live chain makes it."""
    from bus.graph import load_graph
    from motion.body.full import KEYPOINTS, estimate_full_body, solve_full_body
    from motion.capture.multiview import load_camera_group
    from motion.curves.filters import one_euro_filter
    from motion.curves.outliers import detect_outliers

    root = DATA / "render" / clip
    group = load_camera_group(root / "calib.yaml").subset(list(VIEWS))
    idx = sorted({i for v in MP.values() for i in v})
    lm = np.stack([np.load(root / "mediapipe" / f"{v}.npy") for v in VIEWS])[:, :, idx]
    tri = group.triangulate(lm[..., :2], lm[..., 3], max_reprojection_px=15.0)
    col = {i: k for k, i in enumerate(idx)}
    pts = np.stack([np.mean([tri.points[:, col[i]] for i in MP[n]], axis=0) for n in KEYPOINTS], axis=1)
    ok = np.stack([np.all([tri.valid[:, col[i]] for i in MP[n]], axis=0) for n in KEYPOINTS], axis=1)
    times = np.genfromtxt(root / "truth.csv", delimiter=",", names=True)["time"]
    pts = np.where(ok[..., None], pts, np.nan)
    ok = ok & ~detect_outliers(times, pts, ok)
    pts = np.where(ok[..., None], pts, np.nan)
    p = load_graph(GRAPH, check=False).nodes["spline"].params
    pts, ok = one_euro_filter(times, pts, ok, min_cutoff=p["min_cutoff"], beta=p["beta"], d_cutoff=p["d_cutoff"])
    body = estimate_full_body(pts, ok)
    pose = solve_full_body(pts, ok, body)
    return times, pose.root_position, pose.rotations, pose.valid, body


def run_limits(times, root, rot, valid, body, lag_s: float):
    """The live limits node's body output (rotations (N, J, 3), valid) and checked_body's valid at lag_s."""
    from bus.harness import feed_edge
    from nodes.ik_solver import body_pose_frame, full_body_text

    text = full_body_text(body)
    flags = np.zeros(valid.shape, np.uint8)
    msgs = [body_pose_frame(times[i:i + 1], root[i:i + 1], rot[i:i + 1], valid[i:i + 1], flags[i:i + 1], text)
            for i in range(len(times))]
    run = feed_edge(GRAPH, "limits", {"body": msgs}, params={"lag_s": lag_s})
    if run.returncode != 0:
        raise RuntimeError(run.log[-2000:])
    out, checked = run.outputs["body"], run.outputs["checked_body"]
    return (np.concatenate([m.rotations for m in out]), np.concatenate([m.valid for m in out]),
            np.concatenate([m.valid for m in checked]))


def rows(clip: str) -> dict:
    from motion.body.full import limit_and_refit_full, rotation_difference_deg

    times, root, rot, valid, body = live_body(clip)
    offline, off_ok, _ = limit_and_refit_full(times, rot, valid, max_gap_s=0.25)
    out = {}
    for lag in LAGS:
        r, ok, kept = run_limits(times, root, rot, valid, body, lag)
        rejected = valid & ~kept
        diff = rotation_difference_deg(r, offline)
        d = diff[rejected & ok & off_ok]
        out[lag] = {"rejected": int(rejected.sum()), "frames": int(rejected.any(axis=1).sum()), "n": len(times),
                    "median": float(np.median(d)) if d.size else float("nan"),
                    "max": float(d.max()) if d.size else float("nan"),
                    "left_invalid": int((rejected & ~ok).sum()),
                    "kept_same": bool(np.allclose(np.where(kept[..., None], r - rot, 0), 0, atol=1e-6))}
    return out


def choose(walk: dict) -> float:
    old = walk[0.2]
    ok = [lag for lag, r in walk.items() if np.isfinite(r["max"]) and r["max"] <= old["max"] + 2.0
          and r["left_invalid"] <= old["left_invalid"]]
    return min(ok) if ok else 0.2


def section() -> str:
    by = {c: rows(c) for c in ("walk", "dance")}
    chosen = choose(by["walk"])
    lines = [f"## {SECTION}", "", f"Run {datetime.date.today().isoformat()}, {results.machine()}; `python bench/live_limits.py --write`.",
             "", " ".join(__doc__.split("\n\n")[1].split("    python")[0].split()), "",
             f"Chosen on the walk: lag_s {chosen} (graphs/live_pose.yaml); the dance held out.", "",
             "| lag_s | walk: joint-frames rejected (frames) | re-fit vs offline, median / max deg | left invalid "
             "| dance (held out): rejected (frames) | median / max deg | left invalid |", "|---|---|---|---|---|---|---|"]
    for lag in LAGS:
        w, d = by["walk"][lag], by["dance"][lag]
        mark = " **(chosen)**" if lag == chosen else (" (the old)" if lag == 0.2 else "")
        lines.append(f"| {lag}{mark} | {w['rejected']} ({w['frames']} of {w['n']}) | {w['median']:.1f} / {w['max']:.1f} | "
                     f"{w['left_invalid']} | {d['rejected']} ({d['frames']} of {d['n']}) | {d['median']:.1f} / "
                     f"{d['max']:.1f} | {d['left_invalid']} |")
    same = all(r["kept_same"] for c in by.values() for r in c.values())
    lines += ["", f"Few frames decide: {by['walk'][0.2]['rejected']} rejected joint-frames on the walk, "
              f"{by['dance'][0.2]['rejected']} on the dance (so the dance cannot check the choice)."]
    lines += ["Kept joint-frames left the stage unchanged at every lag." if same else
              "Kept joint-frames changed with the lag in some runs (see bench/live_limits.py)."]
    return "\n".join(lines)


def main(argv=None) -> int:
    return renders_section_main(argv, __doc__, SECTION, section)


if __name__ == "__main__":
    raise SystemExit(main())
