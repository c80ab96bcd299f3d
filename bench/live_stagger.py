"""Staggered detectors, the accuracy side (issue #28's rate lever): what detecting each camera on
alternate frames would cost at the triangulation, on the renders' truth.

Two full-model MediaPipe detectors on 2 cores set the live rate; detecting each camera every other
frame halves their work per pose. The other view's keypoints at a frame are then predicted from its
own track: *hold* (its last detection), *linear* (extrapolated from its last two, no delay), or
*interpolated* (between its detections either side: one camera frame, 33 ms, of delay). Input: the
renders' logged MediaPipe landmarks (../shared/data/render/<clip>/mediapipe/camK.npy; the detector not
run), the pair triangulated with the true cameras (views off by more than 15 px dropped), the 13
points of bench/truth.py (landmarks as bench/live_limits.py's MP) scored with bench.truth.point_scores
(after the per-point offset): the mean of the 13 points' medians / the mean of their p95s, mm. The
triangulation only, not the graph's later stages, and nothing of the rate: no graph setting is built.
Nothing tuned.
    python bench/live_stagger.py
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if sys.path[0] != str(ROOT):
    sys.path.insert(0, str(ROOT))

from bench import truth  # noqa: E402
from bench.live_limits import MP  # noqa: E402
from bench.renders import RENDER  # noqa: E402

PAIRS = (("cam1", "cam2"), ("cam1", "cam4"), ("cam2", "cam3"), ("cam3", "cam4"))
MODES = ("every frame", "hold", "linear", "interpolated")


def triangulated(group, lm) -> np.ndarray:
    """(T, 13, 3) bench.truth.POINTS of the pair's landmarks lm (2, T, 33, 4), NaN where not seen."""
    idx = sorted({i for n in truth.POINTS for i in MP[n]})
    t = group.triangulate(lm[:, :, idx, :2], lm[:, :, idx, 3], max_reprojection_px=15.0)
    col = {i: k for k, i in enumerate(idx)}
    pts = np.stack([np.mean([t.points[:, col[i]] for i in MP[n]], axis=0) for n in truth.POINTS], axis=1)
    ok = np.stack([np.all([t.valid[:, col[i]] for i in MP[n]], axis=0) for n in truth.POINTS], axis=1)
    return np.where(ok[..., None], pts, np.nan)


def staggered(lm: np.ndarray, mode: str) -> np.ndarray:
    """lm (2, T, 33, 4) with view v detected on the frames f % 2 == v only, its other frames predicted
    (`mode`); a prediction's confidence is the lower of the detections it comes from."""
    out = lm.copy()
    T = lm.shape[1]
    for v in range(2):
        for f in range(1 - v, T, 2):
            a, b, c = f - 1, f - 3, f + 1          # its last detection, the one before, the next
            if a < 0:
                out[v, f] = np.nan
            elif mode == "hold" or (mode == "linear" and b < 0) or (mode == "interpolated" and c >= T):
                out[v, f] = lm[v, a]
            else:
                other = lm[v, b] if mode == "linear" else lm[v, c]
                if mode == "linear":      # two frames on from b to a: one more half that step
                    out[v, f, :, :2] = lm[v, a, :, :2] + 0.5 * (lm[v, a, :, :2] - other[:, :2])
                else:                     # halfway between a and c
                    out[v, f, :, :2] = 0.5 * (lm[v, a, :, :2] + other[:, :2])
                out[v, f, :, 2:] = np.minimum(lm[v, a, :, 2:], other[:, 2:])
    return out


def rows(clips=("walk", "dance")) -> list[tuple]:
    from motion.capture.multiview import load_camera_group

    out = []
    for clip in clips:
        root = RENDER / clip
        gt = truth.load_truth(root)
        for pair in PAIRS:
            group = load_camera_group(root / "calib.yaml").subset(list(pair))
            lm = np.stack([np.load(root / "mediapipe" / f"{v}.npy") for v in pair])
            cells = []
            for mode in MODES:
                sc = truth.point_scores(triangulated(group, lm if mode == "every frame" else staggered(lm, mode)),
                                        gt, truth.body_frames(gt))
                cells.append((np.mean([s["median_offset"] for s in sc.values()]),
                              np.mean([s["p95_offset"] for s in sc.values()])))
            out.append((clip, "+".join(pair), cells))
    return out


def table(rs) -> str:
    lines = ["| clip | pair | " + " | ".join(MODES) + " |", "|---|---|" + "---:|" * len(MODES)]
    lines += [f"| {c} | {p} | " + " | ".join(f"{m:.1f} / {q:.0f}" for m, q in cells) + " |" for c, p, cells in rs]
    return "\n".join(lines)


if __name__ == "__main__":
    if not RENDER.is_dir():
        print(f"no renders at {RENDER}", file=sys.stderr)
        raise SystemExit(2)
    print(table(rows()))
