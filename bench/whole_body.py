"""Benchmark of the whole body on real video: the character's joints from each camera pair against all four cameras.

The Pose2Sim demo (../shared/data/pose2sim_demo, four 60 fps cameras, 100 frames; read and
detected as bench/video.py does: bench.video.load_demo). For every camera pair, graphs/video.yaml
as a user runs it (the full body, bench.video.run_video_graph: `launch.py`, a pose_detector process
per camera, no video written) and, in the same run, graphs/video_seed.yaml (the seed's 15-DOF body
on the same stages):

- the reference: the five effectors (bench.video.triangulate: all four cameras, the left/right fix)
  and the shoulders, elbows, hips and knees triangulated from all four cameras with the same fix
  (motion.capture.pose.swap_limb_points over limb_points), the hips and knees moved to the joint
  centres by the model the graph's scaler applies (motion.body.joint_centres, mediapipe);
- each joint of the character read back from the run's motion.bvh by forward kinematics
  (motion.formats.bvh.bvh_world_positions), turned back to the lab by the scaler's heading and
  divided by the run's scale, then the rigid motion between the run's frame and the reference's
  removed by one least-squares fit (Kabsch) over the whole take on the five end-effectors alone;
  the median and 95th percentile distance per joint (mm) over the frames where both exist;
- the trunk axis (mid-hip -> mid-shoulder) angle to the reference's (degrees, median and p95);
- each bone (motion.body.lengths.BONES: upper arms, forearms, thighs, shins, the shoulders' and
  hips' widths) of the run's full body (summary.json) against the four-camera median length;
- throughput: frames / wall seconds of each graph run, full against seed in the same run.
- the limbs' rules: the full body's run again with ik_solver `limbs` points and reach (fit is the default).

Targets (issue #16) on the pairs without cam03 (cam03 sees the person's back): every joint median
<= 40 mm and p95 <= 100 mm, trunk <= 10 deg median, each bone within 5 %, the five effectors no
worse than the seed's, throughput >= 0.8x the seed's. The settings (length_check.bone_tolerance,
the full-body solver's) were looked at on cam01 + cam02 and cam03 + cam04 (tuning); the other four
pairs are held out.

    python bench/whole_body.py            # prints the tables
    python bench/whole_body.py --write    # ... and writes the "Whole body" section of bench/RESULTS.md
    python bench/whole_body.py --write --json run.json; python bench/whole_body.py --from-json run.json --write
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import datetime
import itertools
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402
from bench.video import (CAMERAS, DEMO, MAX_REPROJECTION_PX, demo_missing, load_demo, run_video_graph,  # noqa: E402
                         stacked, triangulate)
from motion.body.full import JOINT_KEYPOINTS, KEYPOINTS, FullBody  # noqa: E402
from motion.body.joint_centres import MEDIAPIPE_CENTRES, joint_centres  # noqa: E402
from motion.body.lengths import BONES, bone_lengths_of_body  # noqa: E402
from motion.body.model import EFFECTORS, rotation_about_y  # noqa: E402
from motion.capture.pose import left_right_of_views, limb_points, swap_limb_points  # noqa: E402
from motion.capture.stereo import rigid_fit  # noqa: E402
from motion.formats.bvh import bvh_world_positions, parse_bvh  # noqa: E402

SECTION = "Whole body"
# The 13 points the character has a joint at: the five effectors, then the limb points of limb_points.
POINTS = KEYPOINTS[:13]
TUNING = (("cam01", "cam02"), ("cam03", "cam04"))
TARGET_MEDIAN_MM, TARGET_P95_MM, TARGET_TRUNK_DEG, TARGET_BONE, TARGET_SPEED = 40.0, 100.0, 10.0, 0.05, 0.8
# The character joint at each point: the full body's (motion.body.full.JOINT_KEYPOINTS), the seed's
# BVH (motion.formats.character_bvh) names its joints as the points are named.
FULL_JOINT = {k: j for j, k in JOINT_KEYPOINTS.items()}
BVH_FILE = "motion.bvh"
# ik_solver's limbs rule in graphs/video.yaml (its default) and the others, each run on every pair too.
LIMBS_DEFAULT, OTHER_LIMBS = "fit", ("points", "reach")


def reference_points(group, st, ref, centres=MEDIAPIPE_CENTRES) -> np.ndarray:
    """(T, 13, 3) POINTS from all four cameras: the reference's effectors (bench.video.triangulate), the
    shoulders, elbows, hips and knees triangulated from the views with the same left/right fix; the
    hips and knees then moved to the joint centres by `centres` (motion.body.joint_centres: the model
    the video graph's scaler applies to the pose detector's points, so that like is compared with like;
    EXACT_CENTRES: MediaPipe's landmarks as they are)."""
    lr = left_right_of_views(group, st.px, st.conf, st.kpx, st.kconf)
    limb_px, limb_conf = swap_limb_points(*limb_points(st.px, st.conf, st.kpx, st.kconf), lr.swapped)
    chain = group.triangulate(limb_px[:, :, 5:], limb_conf[:, :, 5:], max_reprojection_px=MAX_REPROJECTION_PX)
    pts = np.concatenate([ref.points, np.where(chain.valid[..., None], chain.points, np.nan)], axis=1)
    return joint_centres(pts, np.isfinite(pts).all(-1), POINTS, centres)[0]


def run_joints(out: Path, summary: dict, frames: int, full: bool) -> np.ndarray:
    """(frames, 13, 3) the character's joints at POINTS from the run's BVH by FK, in the lab (the
    heading turned back, divided by the scale), by frame index; NaN where the run has no frame."""
    pts = np.full((frames, len(POINTS), 3), np.nan)
    if not summary.get("frames_out"):
        return pts
    clip = parse_bvh((out / BVH_FILE).read_text(), str(out / BVH_FILE))
    names = [FULL_JOINT[p] if full else p for p in POINTS]
    X = bvh_world_positions(clip, names)
    turn_back = rotation_about_y(summary.get("heading_deg") or 0.0)
    n = min(frames, len(X))
    pts[:n] = (X[:n] / (summary.get("scale") or 1.0)) @ turn_back
    return pts


def without_rigid_motion(points: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """`points` moved by the one rigid transform that best fits their five effectors to the reference's
    over the whole take (Kabsch on every frame's effectors both have)."""
    a, b = points[:, :5].reshape(-1, 3), reference[:, :5].reshape(-1, 3)
    ok = np.isfinite(a).all(-1) & np.isfinite(b).all(-1)
    if ok.sum() < 3:
        return points
    R, t, _ = rigid_fit(a[ok], b[ok])
    return points @ R.T + t


def joint_distances(points, reference) -> dict:
    """{point: [median, p95, frames]} of the 3D distance, mm."""
    d = np.linalg.norm(points - reference, axis=-1) * 1000.0
    out = {}
    for i, name in enumerate(POINTS):
        ok = np.isfinite(d[:, i])
        out[name] = [float(np.median(d[ok, i])), float(np.percentile(d[ok, i], 95)), int(ok.sum())] if ok.any() \
            else [float("nan"), float("nan"), 0]
    return out


def trunk_axis(points) -> np.ndarray:
    """(T, 3) unit mid-hip -> mid-shoulder directions."""
    i = {n: k for k, n in enumerate(POINTS)}
    v = 0.5 * (points[:, i["LeftShoulder"]] + points[:, i["RightShoulder"]]) - \
        0.5 * (points[:, i["LeftHip"]] + points[:, i["RightHip"]])
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def trunk_angles(points, reference) -> list:
    """[median, p95] of the angle (deg) between the trunk axes, over the frames both have."""
    c = np.clip(np.sum(trunk_axis(points) * trunk_axis(reference), axis=-1), -1, 1)
    a = np.degrees(np.arccos(c))
    a = a[np.isfinite(a)]
    return [float(np.median(a)), float(np.percentile(a, 95))] if a.size else [float("nan")] * 2


def reference_bones(reference) -> dict:
    """{bone: the four-camera median length m} of BONES over the reference points."""
    i = {n: k for k, n in enumerate(POINTS)}
    out = {}
    for name, a, b, _ in BONES:
        d = np.linalg.norm(reference[:, i[a]] - reference[:, i[b]], axis=-1)
        out[name] = float(np.nanmedian(d))
    return out


def _limb_summary(joints: dict, trunk) -> dict:
    """One run's joints in a few numbers: the thirteen medians summed, the five effectors' medians summed,
    the largest p95, the trunk's median, each joint's [median, p95]."""
    return {"sum_median": float(sum(v[0] for v in joints.values())),
            "effectors_median": float(sum(joints[e][0] for e in EFFECTORS)),
            "max_p95": float(max(v[1] for v in joints.values())), "trunk_deg": trunk[0],
            "joints": {k: v[:2] for k, v in joints.items()}}


def bench(demo: Path, work: Path) -> dict:
    group, notes, tracks, detect_s = load_demo(demo)
    st = stacked(tracks, CAMERAS)
    ref = triangulate(group, st, fix=True)
    reference = reference_points(group, st, ref)
    frames = reference.shape[0]
    calibration = work / "demo_calibration.yaml"
    group.save(calibration)
    ref_bones = reference_bones(reference)
    out = {"notes": notes, "detect_s": detect_s, "frames": frames, "reference_bones": ref_bones, "pairs": [],
           "reference_seen": {p: float(np.isfinite(reference[:, i]).all(-1).mean()) for i, p in enumerate(POINTS)}}
    for a, b in itertools.combinations(range(4), 2):
        names = (CAMERAS[a], CAMERAS[b])
        row = {"pair": list(names), "tuning": names in TUNING}
        for body, graph in (("full", "video.yaml"), ("seed", "video_seed.yaml")):
            _, _, summary, run_dir, res = run_video_graph(demo, calibration, list(names), work, frames, graph=graph)
            pts = without_rigid_motion(run_joints(run_dir, summary, frames, body == "full"), reference)
            r = {"joints": joint_distances(pts, reference), "trunk_deg": trunk_angles(pts, reference),
                 "wall_s": res.wall_s, "fps": frames / res.wall_s}
            if body == "full" and summary.get("full_body"):
                lengths = bone_lengths_of_body(FullBody.from_dict(summary["full_body"]))
                r["bones"] = {k: lengths[k] / ref_bones[k] - 1.0 for k in lengths}
                r["missing_by_joint"] = summary.get("missing_by_joint", {})
            row[body] = r
            print(f"{names[0]}+{names[1]} {body}: {res.wall_s:.1f} s, trunk {r['trunk_deg'][0]:.1f} deg", flush=True)
        # The limbs' other rules (ik_solver `limbs`), the same graph otherwise.
        row["limbs"] = {LIMBS_DEFAULT: _limb_summary(row["full"]["joints"], row["full"]["trunk_deg"])}
        for limbs in OTHER_LIMBS:
            _, _, summary, run_dir, res = run_video_graph(demo, calibration, list(names), work, frames,
                                                          sets=[f"ik.limbs={limbs}"])
            pts = without_rigid_motion(run_joints(run_dir, summary, frames, True), reference)
            row["limbs"][limbs] = _limb_summary(joint_distances(pts, reference), trunk_angles(pts, reference))
        row["speed_ratio"] = row["full"]["fps"] / row["seed"]["fps"]
        out["pairs"].append(row)
    return out


def _fmt(x, digits=0) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def meets(row) -> dict:
    """The targets on one pair's full-body run."""
    f, s = row["full"], row["seed"]
    joints = [v for v in f["joints"].values()]
    eff_ok = all(f["joints"][e][0] <= s["joints"][e][0] + 2.0 for e in EFFECTORS)   # within 2 mm of the seed's
    return {"joints": all(m <= TARGET_MEDIAN_MM and p <= TARGET_P95_MM for m, p, _ in joints),
            "trunk": f["trunk_deg"][0] <= TARGET_TRUNK_DEG,
            "bones": all(abs(v) <= TARGET_BONE for v in f.get("bones", {"": np.inf}).values()),
            "effectors": eff_ok, "speed": row["speed_ratio"] >= TARGET_SPEED}


def format_section(r: dict, load: str, when: str) -> str:
    L = [f"## {SECTION}", "",
         f"`python bench/whole_body.py --write` ({when}; {results.machine()}; load average {load}). The Pose2Sim "
         f"demo ({r['frames']} frames, 60 fps; MediaPipe on all four cameras {r['detect_s']:.0f} s), every pair "
         "through graphs/video.yaml (the full body) and graphs/video_seed.yaml (the seed's 15-DOF body) as a user "
         "runs them, in the same run. Each joint of the character from the run's BVH by FK, turned back to the "
         "lab, the rigid motion between the run's frame and the reference's removed by one fit over the take on "
         "the five end-effectors alone, against the same points triangulated from all four cameras (with the "
         "left/right fix). Median / p95 mm over the frames both have. Tuning pairs (settings looked at there): "
         "cam01+cam02, cam03+cam04; the other four are held out. Targets on the pairs without cam03: every "
         "joint <= 40 / 100 mm, trunk <= 10 deg median, each bone within 5 % of the four-camera length, the "
         "effectors no worse than the seed's (here: median within 2 mm of the seed run's), throughput >= 0.8x. "
         "Settings: length_check.bone_tolerance 0.25 (looked at on the tuning pairs: a few of the 1100 "
         "body points of a take rejected, each a gross one); ik_solver's `limbs` (fit) on the tuning pairs and "
         "the BVH clips' (bench/whole_body_clips.py); the other solver and limit defaults on the BVH clips.", ""]
    head = "| pair | body | " + " | ".join(POINTS) + " | trunk deg |"
    L += [head, "|" + "---|" * (len(POINTS) + 3)]
    for row in r["pairs"]:
        tag = "+".join(row["pair"]) + (" (tuning)" if row["tuning"] else " (held out)")
        for body in ("full", "seed"):
            x = row[body]
            cells = [f"{_fmt(m)} / {_fmt(p)}" for m, p, _ in x["joints"].values()]
            L.append(f"| {tag} | {body} | " + " | ".join(cells) +
                     f" | {_fmt(x['trunk_deg'][0], 1)} / {_fmt(x['trunk_deg'][1], 1)} |")
    L += ["", "Each bone of the run's full body against the four-camera median (relative error, %); the "
              "four-camera lengths: " + ", ".join(f"{k} {v:.3f} m" for k, v in r["reference_bones"].items()) + ".", "",
          "| pair | " + " | ".join(n for n, *_ in BONES) + " |", "|" + "---|" * (len(BONES) + 1)]
    for row in r["pairs"]:
        b = row["full"].get("bones", {})
        L.append("| " + "+".join(row["pair"]) + " | " + " | ".join(_fmt(100 * b.get(n, np.nan), 1) for n, *_ in BONES) + " |")
    L += ["", f"The limbs' rules (ik_solver `limbs`; `{LIMBS_DEFAULT}` the default, the tables above; the others by "
              "`--set ik.limbs=...` on the same graph, the same run): the thirteen joints' medians summed, the five "
              "effectors' medians summed (mm), the largest p95 (mm), the trunk's median (deg):", "",
          "| pair | " + " | ".join(m for m in (LIMBS_DEFAULT, *OTHER_LIMBS)) + " |", "|" + "---|" * (2 + len(OTHER_LIMBS))]
    for row in r["pairs"]:
        tag = "+".join(row["pair"]) + (" (tuning)" if row["tuning"] else " (held out)")
        L.append(f"| {tag} | " + " | ".join(
            f"{x['sum_median']:.0f} / {x['effectors_median']:.0f} / {x['max_p95']:.0f} / {_fmt(x['trunk_deg'], 1)}"
            for x in (row["limbs"][m] for m in (LIMBS_DEFAULT, *OTHER_LIMBS))) + " |")
    targeted = [row for row in r["pairs"] if "cam03" not in row["pair"]]
    L += ["", "Each joint under the three rules on the pairs the targets are for (median / p95 mm, the same runs):", "",
          "| pair | limbs | " + " | ".join(POINTS) + " |", "|" + "---|" * (len(POINTS) + 2)]
    for row in targeted:
        for m in (LIMBS_DEFAULT, *OTHER_LIMBS):
            L.append(f"| {'+'.join(row['pair'])} | {m} | " + " | ".join(
                f"{_fmt(v[0])} / {_fmt(v[1])}" for v in row["limbs"][m]["joints"].values()) + " |")
    L += ["", "Throughput (frames / wall s of the whole graph run, both bodies in the same run) and the targets "
              "met by the full body (pairs without cam03 are the ones the targets are for):", "",
          "| pair | full fps | seed fps | full / seed | joints | trunk | bones | effectors | speed |",
          "|---|---|---|---|---|---|---|---|---|"]
    for row in r["pairs"]:
        m = meets(row)
        L.append(f"| {'+'.join(row['pair'])} | {row['full']['fps']:.2f} | {row['seed']['fps']:.2f} | "
                 f"{row['speed_ratio']:.2f} | " + " | ".join("yes" if m[k] else "no" for k in
                                                             ("joints", "trunk", "bones", "effectors", "speed")) + " |")
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help=f"write the '{SECTION}' section of bench/RESULTS.md")
    ap.add_argument("--json", help="also write the raw results here")
    ap.add_argument("--from-json", metavar="JSON", help="format (and with --write write) a run's --json again, not rerun")
    a = ap.parse_args(argv)
    if a.from_json:
        r = json.loads(Path(a.from_json).read_text())
        results.print_and_write(SECTION, format_section(r, r["load"], r["when"]), a.write)
        return 0
    if demo_missing(DEMO, "bench/whole_body.py"):
        return 2
    when = datetime.datetime.now().strftime("%Y-%m-%d %H:%M")
    start_load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    with tempfile.TemporaryDirectory(prefix="whole-body-") as d:
        r = bench(DEMO, Path(d))
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg()) + f" at the end ({start_load} at the start)"
    r["when"], r["load"] = when, load
    text = format_section(r, load, when)
    if a.json:
        Path(a.json).write_text(json.dumps(r, indent=1, default=float))
    results.print_and_write(SECTION, text, a.write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
