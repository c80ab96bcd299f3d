"""Why the triangulate stage puts a point farther from the truth than a plain DLT of the same keypoints (issue #25).

bench/truth.py lists, per pair, the points whose character is farther from the truth than the plain
DLT's. This takes one of them frame by frame, at the triangulate stage (motion.capture.take's
`triangulate_take` in-process, as graphs/video.yaml sets it) fed a truth run's logged detections
(`--detections`: the folder of bench/truth.py's `--work`, MediaPipe not run again): per frame, mm
from the truth after the per-point offset (bench/truth.py's) of the stage as the graph runs it, of
the gates alone (no bone hold, no rescue) and of the plain DLT; each view's reprojection error of
the DLT and of the stage's point (px), each view's detector score, and the point's bones (m) in the
stage, the DLT and the truth. The frames where the stage is farthest from the DLT first; `--set`
gives triangulate_take's options (e.g. hold_score_floor=1, head_bone_sigma=0.06).

    python bench/dlt_points.py --clip walk --pair cam1+cam2 --point RightElbow --detections /work/notes/det/pairs
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.renders import RENDER  # noqa: E402
from bench.truth import (POINTS, _blocks, body_frames, detection_topics, detector_views, distances_mm,  # noqa: E402
                         load_truth, per_point_offsets)
from motion.capture.multiview import load_camera_group  # noqa: E402
from motion.capture.pose import HELD_BONES  # noqa: E402
from motion.capture.take import triangulate_take  # noqa: E402

GRAPH_TAKE = {"max_reprojection_px": 15.0, "max_epipolar_px": 30.0, "hold_bone_lengths": True, "rescue_by_track": True}


def logged_take(log: Path, pair) -> list:
    """A pair's logged CameraKeypoints as the triangulate node's take [(frame, {camera: row})]."""
    topics = detection_topics(pair)
    b = _blocks(log, topics)
    take: dict = {}
    for cam, topic in zip(pair, topics):
        for m in b[topic]:
            for k in range(len(m.stamps)):
                take.setdefault(int(m.frame_index[k]), {})[cam] = {
                    "stamp": float(m.stamps[k]), "px": m.effectors_px[k], "conf": m.effectors_conf[k],
                    "reason": m.effectors_reason[k], "kpx": m.keypoints_px[k], "kconf": m.keypoints_conf[k],
                    "names": list(m.keypoint_names), "people": None}
    return sorted(take.items())


def take_points(group, take, frames: int, **kw) -> np.ndarray:
    """(frames, 13, 3) the triangulate stage's POINTS (NaN where not given) of `triangulate_take(**kw)`."""
    t = triangulate_take(group, take, list(group.names), **{**GRAPH_TAKE, **kw})
    out = np.full((frames, 13, 3), np.nan)
    for (idx, _), r, b in zip(take, t.results, t.body):
        if r is not None and idx < frames:
            out[idx] = np.where(np.r_[r.valid, b[1][:8]][:, None], np.vstack([r.positions, b[0][:8]]), np.nan)
    return out


def frames_table(clip: str, pair, point: str, detections: Path, rows: int = 25, **kw) -> dict:
    """The point's frames (see the module docstring): {"summary": lines, "rows": lines}."""
    clip_dir = RENDER / clip
    group = load_camera_group(clip_dir / "calib.yaml").subset(list(pair))
    truth = load_truth(clip_dir)
    T, k = len(truth), POINTS.index(point)
    log = detections / f"{clip}_{'_'.join(pair)}_video.mcap"
    take = logged_take(log, pair)
    px, conf = detector_views([_blocks(log, detection_topics(pair))[t] for t in detection_topics(pair)], T)
    dlt = group.triangulate(px, None, max_reprojection_px=np.inf)
    pts = {"stage": take_points(group, take, T, **kw),
           "gates": take_points(group, take, T, **{**kw, "hold_bone_lengths": False, "rescue_by_track": False}),
           "DLT": np.where(dlt.valid[..., None], dlt.points, np.nan)[:, :13]}
    frames = body_frames(truth)
    err = {n: distances_mm(per_point_offsets(p, truth[:, :13], frames), truth[:, :13])[:, k] for n, p in pts.items()}
    reproj = {n: np.linalg.norm(group.project(pts[n]) - px, axis=-1)[:, :, k] for n in ("stage", "DLT")}
    bones = [(a, b) for a, b in HELD_BONES if k in (a, b)]

    def bone(p, t, a, b):
        return np.linalg.norm(p[t, a] - p[t, b])

    summary = [f"{clip} {'+'.join(pair)} {point}: " + ", ".join(
        f"{n} {np.nanmedian(e):.1f} / {np.nanpercentile(e, 95):.0f} mm ({np.isfinite(e).mean():.0%} of frames)"
        for n, e in err.items())]
    order = np.argsort(-np.nan_to_num(err["stage"] - err["DLT"], nan=-np.inf))[:rows]
    head = (f"| frame | stage mm | gates mm | DLT mm | DLT px ({', '.join(pair)}) | stage px | score | "
            + " | ".join(f"{POINTS[a]}-{POINTS[b]} m (stage / DLT / truth)" for a, b in bones) + " |")
    lines = [head, "|" + "---|" * (7 + len(bones))]
    for t in sorted(order):
        lines.append(f"| {t} | {err['stage'][t]:.0f} | {err['gates'][t]:.0f} | {err['DLT'][t]:.0f} | "
                     f"{' / '.join(f'{x:.1f}' for x in reproj['DLT'][:, t])} | "
                     f"{' / '.join(f'{x:.1f}' for x in reproj['stage'][:, t])} | "
                     f"{' / '.join(f'{x:.2f}' for x in conf[:, t, k])} | "
                     + " | ".join(f"{bone(pts['stage'], t, a, b):.3f} / {bone(pts['DLT'], t, a, b):.3f} / "
                                  f"{bone(truth, t, a, b):.3f}" for a, b in bones) + " |")
    return {"summary": summary, "rows": lines}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clip", default="walk")
    ap.add_argument("--pair", default="cam1+cam2")
    ap.add_argument("--point", default="RightElbow", choices=POINTS)
    ap.add_argument("--detections", type=Path, required=True, help="bench/truth.py's --work folder of the runs")
    ap.add_argument("--rows", type=int, default=25)
    ap.add_argument("--set", action="append", default=[], dest="sets", help="triangulate_take option=value")
    a = ap.parse_args(argv)
    kw = {}
    for s in a.sets:
        name, _, value = s.partition("=")
        kw[name] = float(value)
    out = frames_table(a.clip, a.pair.split("+"), a.point, a.detections, a.rows, **kw)
    print("\n".join(out["summary"] + [""] + out["rows"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
