"""Benchmark: the joint-centre model of MediaPipe's landmarks (motion.body.joint_centres), fitted on
the rendered walk and scored on the held-out dance.

Each render's precomputed MediaPipe landmarks (../shared/data/render/CLIP/mediapipe/camK.npy) are
triangulated by a plain DLT (no gate, no weight: what the detector gave) from all four cameras and
from every pair with the true calibration; the model is fitted on the walk's four-camera points
against truth_joints.csv (`--fit` prints it: the table in motion/body/joint_centres.py is that) and
applied to every set of cameras of both clips. Scored as bench/truth.py scores (its functions):
knee and hip flexion RMSE, the hips' and knees' median distance to the truth raw and after one
constant offset per point in the body's frame, the thigh's and shin's median lengths.

    python bench/joint_centres.py            # the table (walk: fitted on; dance: held out)
    python bench/joint_centres.py --fit      # the model fitted again on the walk
    python bench/joint_centres.py --demo [--work DIR]   # the Pose2Sim demo's cam01+cam02 through
        graphs/video.yaml with joint_centres exact and auto, against the four cameras (bench/whole_body.py's
        reference and scoring) with their hips and knees as landmarks and as the model's joint centres
"""
from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.renders import CAMERAS, CLIPS, RENDER  # noqa: E402
from bench.truth import angle_rmse, body_frames, load_truth, point_scores  # noqa: E402
from bench.whole_body import POINTS  # noqa: E402
from motion.body.joint_centres import (EXACT_CENTRES, MEDIAPIPE_CENTRES, JointCentreModel, fit_joint_centres,  # noqa: E402
                                       joint_centres)
from motion.capture.multiview import load_camera_group  # noqa: E402

FIT_CLIP = "walk"
# MediaPipe's landmark for each of bench/truth.py's points (the head: the ears' midpoint).
LANDMARK = {"LeftHand": 15, "RightHand": 16, "LeftFoot": 27, "RightFoot": 28, "LeftShoulder": 11,
            "RightShoulder": 12, "LeftElbow": 13, "RightElbow": 14, "LeftHip": 23, "RightHip": 24,
            "LeftKnee": 25, "RightKnee": 26}
EARS = (7, 8)


def dlt_points(clip_dir: Path, cameras) -> np.ndarray:
    """(T, 13, 3) POINTS of the clip's MediaPipe landmarks triangulated from `cameras` (plain DLT; NaN: not seen)."""
    group = load_camera_group(clip_dir / "calib.yaml", list(cameras))
    lm = np.stack([np.load(clip_dir / "mediapipe" / f"{c}.npy") for c in cameras]).astype(np.float64)
    idx = [*EARS, *(LANDMARK[p] for p in POINTS[1:])]
    X = group.triangulate(lm[:, :, idx, :2], None, max_reprojection_px=np.inf).points
    return np.concatenate([(X[:, :1] + X[:, 1:2]) / 2, X[:, 2:]], axis=1)


def fit_walk(render: Path = RENDER) -> JointCentreModel:
    """The mediapipe model fitted again on the walk's four cameras (what the module's table holds)."""
    d = render / FIT_CLIP
    return fit_joint_centres(dlt_points(d, CAMERAS), load_truth(d), POINTS, "mediapipe",
                             MEDIAPIPE_CENTRES.fitted)


def scores(points: np.ndarray, truth: np.ndarray) -> dict:
    """Knee / hip flexion RMSE, hips' and knees' medians (raw, after the offset), thigh and shin lengths."""
    a = angle_rmse(points, truth)
    s = point_scores(points, truth, body_frames(truth))
    i = {n: k for k, n in enumerate(POINTS)}

    def length(p, a_, b_):
        return float(np.nanmedian(np.linalg.norm(p[:, [i["Left" + b_], i["Right" + b_]]]
                                                 - p[:, [i["Left" + a_], i["Right" + a_]]], axis=-1)))
    return {"knee": a["knee flexion"], "hip": a["hip flexion"],
            **{f"{j} {k}": float(np.mean([s[side + j][k] for side in ("Left", "Right")]))
               for j in ("Hip", "Knee") for k in ("median", "median_offset")},
            "thigh": length(points, "Hip", "Knee"), "shin": length(points, "Knee", "Foot")}


def bench(render: Path = RENDER, model: JointCentreModel = MEDIAPIPE_CENTRES) -> list[dict]:
    rows = []
    for clip in CLIPS:
        d = render / clip
        truth = load_truth(d)
        sets = [tuple(CAMERAS)] + list(itertools.combinations(CAMERAS, 2))
        for cams in sets:
            raw = dlt_points(d, cams)
            moved, _ = joint_centres(raw, np.isfinite(raw).all(-1), POINTS, model)
            rows.append({"clip": clip, "cameras": "+".join(cams), "raw": scores(raw, truth),
                         "model": scores(moved, truth), "truth": scores(truth, truth)})
    return rows


def table(rows: list[dict]) -> str:
    L = ["| clip | cameras | knee flexion RMSE ° | hip flexion RMSE ° | knees mm: median (after the offset) "
         "| hips mm: median (after the offset) | thigh / shin m (truth) |",
         "|---|---|---|---|---|---|---|"]
    for r in rows:
        a, b, t = r["raw"], r["model"], r["truth"]
        L.append(f"| {r['clip']}{' (fit)' if r['clip'] == FIT_CLIP else ' (held out)'} | {r['cameras']} | "
                 f"{a['knee']:.1f} → {b['knee']:.1f} | {a['hip']:.1f} → {b['hip']:.1f} | "
                 f"{a['Knee median']:.0f} ({a['Knee median_offset']:.0f}) → {b['Knee median']:.0f} ({b['Knee median_offset']:.0f}) | "
                 f"{a['Hip median']:.0f} ({a['Hip median_offset']:.0f}) → {b['Hip median']:.0f} ({b['Hip median_offset']:.0f}) | "
                 f"{a['thigh']:.3f} / {a['shin']:.3f} → {b['thigh']:.3f} / {b['shin']:.3f} ({t['thigh']:.3f} / {t['shin']:.3f}) |")
    return "\n".join(L) + "\n"


def demo(work: Path, shared: Path = RENDER.parent) -> list[str]:
    """The demo pair with joint_centres exact and auto against the four cameras (no truth: consistency)."""
    import json

    from bench.video import stacked, triangulate
    from bench.whole_body import joint_distances, reference_points, run_joints, trunk_angles, without_rigid_motion
    from bench.accuracy import launch_graph
    from tests.demo_data import DEMO_CAMERAS, demo_cameras, demo_tracks, demo_video

    work.mkdir(parents=True, exist_ok=True)
    calib = work / "calib.yaml"
    group = demo_cameras(shared)
    group.save(calib)
    st = stacked(demo_tracks(shared), DEMO_CAMERAS)
    ref = triangulate(group, st, fix=True)
    refs = {m.name: reference_points(group, st, ref, m) for m in (EXACT_CENTRES, MEDIAPIPE_CENTRES)}
    lines = []
    for setting in ("exact", "auto"):
        out = work / setting
        res = launch_graph(ROOT / "graphs" / "video.yaml",
                           [f"capture.left={demo_video(shared, 'cam01')}", f"capture.right={demo_video(shared, 'cam02')}",
                            f"triangulate.calibration={calib}", "triangulate.cameras=[cam01, cam02]",
                            f"renderer.out_dir={out}", "renderer.video=false", f"scaler.joint_centres={setting}"],
                           timeout_s=900)
        if res.returncode not in (0, 3):
            raise RuntimeError(f"the demo with joint_centres {setting}: launch.py exited {res.returncode}: "
                               f"{res.stderr[-2000:]}")
        summary = json.loads((out / "summary.json").read_text())
        for name, r in refs.items():
            pts = without_rigid_motion(run_joints(out, summary, len(r), True), r)
            d = joint_distances(pts, r)
            lines.append(f"joint_centres {setting} against the four cameras' {name} points, median / p95 mm: "
                         + ", ".join(f"{k} {v[0]:.0f} / {v[1]:.0f}" for k, v in d.items())
                         + f"; trunk axis {trunk_angles(pts, r)[0]:.1f} deg")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--render", type=Path, default=RENDER)
    ap.add_argument("--fit", action="store_true", help="fit the model again on the walk and print it")
    ap.add_argument("--demo", action="store_true", help="the Pose2Sim demo's pair, exact and auto (MediaPipe live)")
    ap.add_argument("--work", type=Path, default=None, help="--demo: keep the runs here")
    args = ap.parse_args(argv)
    if not (args.render / FIT_CLIP / "truth_joints.csv").exists():
        print(f"bench/joint_centres.py: the rendered clips are not at {args.render}", file=sys.stderr)
        return 2
    if args.demo:
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            print("\n".join(demo(args.work or Path(tmp))))
        return 0
    if args.fit:
        m = fit_walk(args.render)
        print(f"hip={m.hip}, knee={m.knee}; the table: hip={MEDIAPIPE_CENTRES.hip}, knee={MEDIAPIPE_CENTRES.knee}")
        return 0
    print(f"raw → with the {MEDIAPIPE_CENTRES.name} model (hip {MEDIAPIPE_CENTRES.hip}, knee {MEDIAPIPE_CENTRES.knee}); "
          f"{EXACT_CENTRES.name} leaves the points as they are\n")
    print(table(bench(args.render)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
