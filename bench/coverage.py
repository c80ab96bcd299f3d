"""Coverage against the truth: at which stage each point's uncovered frames are lost, and whether the
keypoints thrown away were right (issue #25).

Reads the runs `bench/truth.py --work DIR` kept (the whole graph's `{tag}.mcap` or the stages'
replays `{tag}_stages.mcap`, graphs/video.yaml) and, per pair and point (bench.truth.POINTS), over
the frames where the detector gives the point in both views (the first two views' labels after the
left/right fix, triangulate/detections):

- *covered*: the length check's flags say ok or clamped (bench/truth.py's coverage);
- lost at **triangulate** (not valid there: its epipolar and reprojection gates), at **outliers**
  (flag OUTLIER), at **lengths** (flag LENGTH: a bone, a width, the reach, the hips against the
  facing); held by **limits** (covered, but the joint whose rotation places the point flagged
  JOINT_LIMIT in limits/body: re-fitted, not the IK's);
- whether the keypoints lost were right: the plain DLT of the same two views' keypoints (no gate,
  no weight) in those frames, its distance to the truth after one constant offset per point in the
  body's frame (bench.truth.per_point_offsets, fitted on the DLT's own frames), against the same
  distance in the frames kept. A lost keypoint counts as *right* when that distance is within
  max(60 mm, twice the kept frames' median) of the truth.

    python bench/coverage.py --work DIR                   # every run in DIR: the tables
    python bench/coverage.py --work DIR --json J          # ... and the figures
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import truth as T  # noqa: E402
from bench.renders import RENDER  # noqa: E402
from motion.body.full import HUMANOID_JOINTS, HUMANOID_PARENTS, JOINT_KEYPOINTS  # noqa: E402
from motion.capture.multiview import load_camera_group  # noqa: E402
from msgs import Flag  # noqa: E402

STAGES = ("triangulate", "outliers", "lengths", "limits")
# A lost keypoint is right within this of the truth (mm, after the per-point offset), or within
# twice the kept frames' median where that is larger.
RIGHT_MM = 60.0
# Each point's MediaPipe keypoints (the head: the ears' midpoint), as bench.truth.POINTS names them.
POINT_KEYPOINTS = {"Head": ("left_ear", "right_ear"), "LeftHand": ("left_wrist",), "RightHand": ("right_wrist",),
                   "LeftFoot": ("left_ankle",), "RightFoot": ("right_ankle",),
                   "LeftShoulder": ("left_shoulder",), "RightShoulder": ("right_shoulder",),
                   "LeftElbow": ("left_elbow",), "RightElbow": ("right_elbow",), "LeftHip": ("left_hip",),
                   "RightHip": ("right_hip",), "LeftKnee": ("left_knee",), "RightKnee": ("right_knee",)}
# The joint whose rotation places each point: its own joint's parent.
PLACED_BY = {JOINT_KEYPOINTS[j]: HUMANOID_PARENTS[k] for k, j in enumerate(HUMANOID_JOINTS) if j in JOINT_KEYPOINTS}


def fixed_views(msgs, frames: int) -> np.ndarray:
    """(2, T, 13, 2) px of the points in the first two views, labels after the left/right fix
    (triangulate/detections' PoseDetections), NaN where a view does not give them."""
    names = list(msgs[0].keypoint_names)
    px = np.full((2, frames, len(T.POINTS), 2), np.nan)
    for m in msgs:
        rows, inside = T._rows(m.stamps, frames)
        for v, view in enumerate((np.asarray(m.left_keypoints_px), np.asarray(m.right_keypoints_px))):
            for k, p in enumerate(T.POINTS):
                px[v, rows[inside], k] = np.mean([view[inside, names.index(n)] for n in POINT_KEYPOINTS[p]], axis=0)
    return px


def point_field(msgs, frames: int, field: str, fill, dtype) -> np.ndarray:
    """(T, 13) one per-point field of a KeypointFrame topic (`flags`, `valid`) at the points, `fill`
    where a frame is not there."""
    out = np.full((frames, len(T.POINTS)), fill, dtype)
    for m in msgs:
        rows, inside = T._rows(m.stamps, frames)
        cols = [list(m.names).index(p) for p in T.POINTS]
        out[rows[inside]] = np.asarray(getattr(m, field))[inside][:, cols]
    return out


def point_flags(msgs, frames: int) -> np.ndarray:
    """(T, 13) the flags at the points (255 where a frame is not there)."""
    return point_field(msgs, frames, "flags", 255, np.uint8)


def valid_points(msgs, frames: int) -> np.ndarray:
    """(T, 13) valid at the points."""
    return point_field(msgs, frames, "valid", False, bool)


def joint_flags(msgs, frames: int) -> np.ndarray:
    """(T, J) a BodyPoseFrame topic's flags."""
    out = np.zeros((frames, len(HUMANOID_JOINTS)), np.uint8)
    for m in msgs:
        rows, inside = T._rows(m.stamps, frames)
        out[rows[inside]] = np.asarray(m.flags)[inside]
    return out


def stage_losses(clip_dir: Path, pair, log: Path) -> dict:
    """{point: {"given", "covered", "kept": stats, stage: stats}} of one logged run; stats = {"frames",
    "right", "median_mm", "p95_mm", "at": [frame, ...], "mm": [...]} of the plain DLT's distance to the
    truth there."""
    truth = T.load_truth(clip_dir)
    frames = len(truth)
    group = load_camera_group(clip_dir / "calib.yaml", list(pair))
    b = T._blocks(log, ["triangulate/detections", "triangulate/keypoints", "outliers/keypoints",
                        "lengths/keypoints", "limits/body"])
    px = fixed_views(b["triangulate/detections"], frames)
    given = np.isfinite(px).all(-1).all(0)                                       # (T, 13)
    dlt = group.triangulate(px, None, max_reprojection_px=np.inf)
    X = np.where(dlt.valid[..., None], dlt.points, np.nan)
    err = T.distances_mm(T.per_point_offsets(X, truth, T.body_frames(truth)), truth)
    tri = valid_points(b["triangulate/keypoints"], frames)
    out_f, len_f = point_flags(b["outliers/keypoints"], frames), point_flags(b["lengths/keypoints"], frames)
    lim = joint_flags(b["limits/body"], frames)
    covered = given & np.isin(len_f, (Flag.OK, Flag.CLAMPED))
    res = {}
    for k, p in enumerate(T.POINTS):
        held = covered[:, k] & (lim[:, PLACED_BY[p]] == Flag.JOINT_LIMIT)
        lost = {"triangulate": given[:, k] & ~tri[:, k],
                "outliers": given[:, k] & tri[:, k] & (out_f[:, k] == Flag.OUTLIER),
                "lengths": given[:, k] & tri[:, k] & (out_f[:, k] != Flag.OUTLIER) & (len_f[:, k] == Flag.LENGTH),
                "limits": held}
        kept = covered[:, k] & ~held
        d_kept = err[kept, k][np.isfinite(err[kept, k])]
        limit = max(RIGHT_MM, 2.0 * float(np.median(d_kept))) if len(d_kept) else RIGHT_MM

        def stats(m):
            d = err[m, k][np.isfinite(err[m, k])]
            return {"frames": int(m.sum()), "right": int((d <= limit).sum()),
                    "median_mm": float(np.median(d)) if len(d) else None,
                    "p95_mm": float(np.percentile(d, 95)) if len(d) else None, "at": np.flatnonzero(m).tolist(),
                    "mm": [round(float(x), 1) for x in d]}
        res[p] = {"given": int(given[:, k].sum()), "covered": int(covered[:, k].sum()), "kept": stats(kept),
                  **{s: stats(m) for s, m in lost.items()}}
    return res


def bench(work: Path, render: Path = RENDER) -> list[dict]:
    """Every graphs/video.yaml run kept in `work` (bench/truth.py --work): its pair's losses."""
    rows = []
    for log in sorted(work.glob("*_video*.mcap")):
        tag = log.name[:-len(".mcap")]
        if not tag.endswith(("_video", "_video_stages")):
            continue
        clip, a, b = tag.split("_")[:3]
        rows.append({"clip": clip, "pair": [a, b], "points": stage_losses(render / clip, (a, b), log)})
    return rows


def format_tables(rows: list[dict]) -> str:
    """Per pair: each stage's losses summed over the 13 points (frames, of them right, the plain DLT's
    median distance to the truth over them), and the least-covered point's."""
    L = ["| clip | pair | least covered | triangulate | outliers | lengths | limits (held) | kept: DLT median |",
         "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        pts = r["points"]
        cells = []
        for s in STAGES:
            d = [x for v in pts.values() for x in v[s]["mm"]]
            n, right = sum(v[s]["frames"] for v in pts.values()), sum(v[s]["right"] for v in pts.values())
            cells.append(f"{n} ({right} right; {np.median(d):.0f} mm)" if d else "–")
        least = min(pts, key=lambda p: pts[p]["covered"] / max(pts[p]["given"], 1))
        lp = pts[least]
        why = ", ".join(f"{s} {lp[s]['frames']} ({lp[s]['right']} right)" for s in STAGES[:3] if lp[s]["frames"])
        kept = np.median([x for v in pts.values() for x in v["kept"]["mm"]])
        L.append(f"| {r['clip']} | {'+'.join(r['pair'])} | {least} {lp['covered'] / max(lp['given'], 1):.0%}: {why or '–'} | "
                 + " | ".join(cells) + f" | {kept:.0f} mm |")
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, required=True, help="a bench/truth.py --work folder")
    ap.add_argument("--render", type=Path, default=RENDER)
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = ap.parse_args(argv)
    rows = bench(args.work, args.render)
    if not rows:
        print(f"bench/coverage.py: no graphs/video.yaml runs (*_video.mcap, *_video_stages.mcap) in {args.work}",
              file=sys.stderr)
        return 2
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    print(format_tables(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
