"""Benchmark of markerless capture on real video: each camera pair of the Pose2Sim demo against all four.

The demo (../shared/data/pose2sim_demo: four synchronised 60 fps cameras, 100 frames, a Qualisys
calibration) is read with motion.capture.calibration_formats.parse_qca and fitted to the videos (cam01/cam02
are 1080 px wide, calibrated at 1088: the top-left window, motion.capture.multiview.CameraGroup.fit_to_images).
MediaPipe (motion.capture.pose.detect_video, default PoseDetector) finds the keypoints in every camera.

- reference: the five effectors triangulated from all four cameras (motion.capture.multiview: confidence-
  weighted DLT dropping views that disagree) after the left/right fix (motion.capture.pose.left_right_of_views,
  each limb whole, facing from the four-camera nose and head);
- each of the six pairs: the same from the pair's two views alone, raw (detector labels) and with
  the left/right fix (facing from the pair's own nose and head) and the head and hands holding the
  take's bone lengths (motion.capture.pose.effectors_holding_bone_lengths, what the graph's triangulate does);
- the whole pipeline: the fixed pair's effectors as a positions CSV through graphs/positions.yaml
  (`python launch.py` in a subprocess, its default character handling), turned about +Y so that the
  person faces +Z as the body model does (motion.body.model.heading_rotation from the set's own
  triangulated shoulders and hips; the conventions' "heading of real clips") and turned back after;
  the character's effectors (effectors.csv) divided by the run's scale (summary.json) back to the
  actor's size. The same runs in the lab's heading are kept for the coverage comparison;
- the graph, as a user runs it: graphs/video.yaml on each pair's two videos (`launch.py`, a
  pose_detector process per camera, triangulate's own left/right fix and thresholds, the scaler's
  heading turn), read from its recorded triangulate/effectors and its effectors.csv. The targets
  are scored on these rows (and, separately, on the library path's);
- what `tools.calibrate refine` buys, held out: every camera's principal point moved by the
  constant offset that makes the four views agree (motion.capture.multiview.refine_principal_points),
  fitted on the first half of the clip and measured on the second half.

Per pair and effector: median and 95th percentile of the 3D distance to the reference (mm, frames
where both exist), the share of frames with all five effectors, the frames without all five after
the pipeline by the stage that lost them (flags.csv, effectors.csv), the left/right swaps found per
camera; the reference's reprojection error and dropped observations per camera.

    python bench/video.py            # prints the tables
    python bench/video.py --write    # ... and writes the "Markerless video" section of bench/RESULTS.md
    python bench/video.py --detector video=false --min-visibility 0.3   # other detector settings
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import datetime
import itertools
import json
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402
from bench.accuracy import launch, launch_graph  # noqa: E402
from motion.body.model import EFFECTORS, heading_rotation, rotation_about_y  # noqa: E402
from motion.capture.calibration_formats import parse_qca  # noqa: E402
from motion.capture.multiview import MultiViewPoints, median_reprojection_px, refine_principal_points  # noqa: E402
from motion.capture.pose import (LIMB_SWAP_GROUPS, effectors_holding_bone_lengths, left_right_of_views, limb_points,  # noqa: E402
                         swap_limb_points)
from motion.formats.tables import format_positions_csv, parse_positions_csv  # noqa: E402

SECTION = "Markerless video"
DEMO = ROOT.parent / "shared" / "data" / "pose2sim_demo"
CAMERAS = ("cam01", "cam02", "cam03", "cam04")
FPS = 60.0
CROP = "topleft"
MAX_REPROJECTION_PX = 20.0
TARGET_MEDIAN_MM, TARGET_P95_MM, TARGET_ALL5 = 40.0, 120.0, 0.95


def demo_missing(demo: Path, script: str) -> bool:
    """True (saying so on stderr, naming `script`) when the Pose2Sim demo is not at `demo`."""
    if (demo / "calibration" / "Calib.qca.txt").is_file():
        return False
    print(f"{script}: the Pose2Sim demo is not at {demo}", file=sys.stderr)
    return True


def demo_section_main(argv, doc: str, script: str, section: str, bench, format_section) -> int:
    """The command line of a demo benchmark that writes one section of bench/RESULTS.md: --write and
    --demo; `bench(demo)` measures, `format_section(result, meta)` writes (meta: date, load, machine).
    Exit 2 when the demo is absent (demo_missing says so)."""
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help="write the section of bench/RESULTS.md")
    ap.add_argument("--demo", default=str(DEMO))
    a = ap.parse_args(argv)
    demo = Path(a.demo)
    if demo_missing(demo, script):
        return 2
    meta = {"date": datetime.datetime.now().strftime("%Y-%m-%d %H:%M"),
            "load": ", ".join(f"{x:.1f}" for x in os.getloadavg()), "machine": results.machine("mediapipe 0.10.21")}
    results.print_and_write(section, format_section(bench(demo), meta), a.write)
    return 0


def demo_cameras(demo: Path, names=CAMERAS):
    """(the demo's QCA calibration of `names` fitted to their videos, the notes of what was fitted):
    cam01/cam02 are 1080 px wide, calibrated at 1088 — the sensor's top-left window (CROP)."""
    from media.recordings import video_size

    qca = demo / "calibration" / "Calib.qca.txt"
    group = parse_qca(qca.read_text(), str(qca), list(names))
    sizes = {n: video_size(str(demo / "videos" / f"{n}.mp4")) for n in names}
    return group.fit_to_images(sizes, crop=CROP, where="videos")


def load_demo(demo: Path, min_visibility: float = 0.5, detector_kw: dict | None = None):
    """(camera group fitted to the videos, notes, {camera: PoseTrack}, detection seconds);
    detector_kw: further motion.capture.pose.PoseDetector options (video, smooth, min_detection_confidence, ...)."""
    from motion.capture.pose import detect_video

    group, notes = demo_cameras(demo)
    t0 = time.perf_counter()
    tracks = {name: detect_video(str(demo / "videos" / f"{name}.mp4"), min_visibility=min_visibility,
                                 **(detector_kw or {})) for name in CAMERAS}
    return group, notes, tracks, time.perf_counter() - t0


class Stacked(NamedTuple):
    px: np.ndarray       # (V, T, 5, 2) effector pixels, NaN missing
    conf: np.ndarray     # (V, T, 5), 0 where missing
    kpx: np.ndarray      # (V, T, K, 2) every keypoint (motion.capture.pose.KEYPOINT_NAMES), NaN missing
    kconf: np.ndarray    # (V, T, K), 0 where missing

    def views(self, idx) -> "Stacked":
        return Stacked(*(a[list(idx)] for a in self))


def stacked(tracks, names) -> Stacked:
    from motion.capture.pose import KEYPOINT_NAMES, stack_tracks

    return Stacked(*stack_tracks([tracks[n] for n in names], KEYPOINT_NAMES))


class Triangulated(NamedTuple):
    points: np.ndarray   # (T, 5, 3) world, NaN where invalid
    valid: np.ndarray    # (T, 5)
    swaps: np.ndarray    # (V,) frames with a swap per view
    rotation: np.ndarray  # (3, 3) heading_rotation from the set's own shoulders and hips
    points_px: np.ndarray  # (V, T, 5, 2) the effector pixels with the left/right fix applied
    confidence: np.ndarray  # (V, T, 5)
    fit: MultiViewPoints   # the triangulation of points_px (per view errors, dropped observations)


def triangulate(group, s: Stacked, fix: bool, hold_bones: bool = False) -> Triangulated:
    """One camera set's effectors, raw or with the left/right fix, and its heading; hold_bones: the
    head and hands holding the take's bone lengths as well (triangulate's hold_bone_lengths)."""
    raw = group.triangulate(s.px, s.conf, max_reprojection_px=MAX_REPROJECTION_PX)
    swapped = np.zeros((len(group), s.px.shape[1], 2), bool)
    fit, fixed_px, fixed_conf = raw, s.px, s.conf
    points = raw.points
    if fix:
        lr = left_right_of_views(group, s.px, s.conf, s.kpx, s.kconf)
        fit = group.triangulate(lr.points_px, lr.confidence, max_reprojection_px=MAX_REPROJECTION_PX)
        swapped, fixed_px, fixed_conf = lr.swapped, lr.points_px, lr.confidence
        points = fit.points
    limb_px, limb_conf = swap_limb_points(*limb_points(s.px, s.conf, s.kpx, s.kconf), swapped)
    if fix and hold_bones:
        points, _ = effectors_holding_bone_lengths(group, limb_px, limb_conf, fit.points, fit.valid, None,
                                                   MAX_REPROJECTION_PX)
    # The heading from the shoulders and hips (left minus right), swapped with their limbs.
    torso = [*LIMB_SWAP_GROUPS[0][1], *LIMB_SWAP_GROUPS[1][1]]      # the shoulders, the hips (left, right)
    t3 = group.triangulate(limb_px[:, :, torso], limb_conf[:, :, torso], max_reprojection_px=MAX_REPROJECTION_PX).points
    rot = heading_rotation((t3[:, 0] - t3[:, 1]) + (t3[:, 2] - t3[:, 3]))
    return Triangulated(points, fit.valid, swapped.any(axis=2).sum(axis=1), rot, fixed_px, fixed_conf, fit)


def distances_mm(points, reference, only=None):
    """(median (5,), p95 (5,), frames compared (5,)) of the 3D distance, mm; `only` (T, 5): compare
    those samples alone (e.g. the frames where another stage has the effector too)."""
    d = np.linalg.norm(points - reference, axis=-1) * 1000.0
    if only is not None:
        d = np.where(only, d, np.nan)
    med, p95, n = np.full(5, np.nan), np.full(5, np.nan), np.zeros(5, int)
    for e in range(5):
        ok = np.isfinite(d[:, e])
        n[e] = ok.sum()
        if ok.any():
            med[e], p95[e] = np.median(d[ok, e]), np.percentile(d[ok, e], 95)
    return med, p95, n


def read_run_effectors(out: Path, summary: dict, frames: int, turn_back: np.ndarray,
                       on_frame_times: bool = False) -> np.ndarray:
    """A run's effectors.csv as (frames, 5, 3) by frame index (NaN where missing): divided by the
    run's scale and turned back by `turn_back` (positions @ turn_back). A run that wrote no frames
    (e.g. the scaler could not estimate the body) is all missing. on_frame_times: only rows whose
    time is a frame's exactly."""
    full = np.full((frames, 5, 3), np.nan)
    if not summary.get("frames_out"):
        return full
    et, eff, _, _ = parse_positions_csv((out / "effectors.csv").read_text(), str(out / "effectors.csv"))
    rows = np.rint(et * FPS).astype(int)
    keep = (rows >= 0) & (rows < frames)
    if on_frame_times:
        keep &= np.abs(rows / FPS - et) < 1e-6
    full[rows[keep]] = (eff[keep] / (summary.get("scale") or 1.0)) @ turn_back
    return full


def run_pipeline(points, work: Path, name: str, rotation=None):
    """The positions graph on these effectors, turned by `rotation` (the heading: the body model
    faces +Z) on the way in and back on the way out; (actor-size world effectors (T, 5, 3), the
    run's summary, the run's folder)."""
    rot = np.eye(3) if rotation is None else np.asarray(rotation, np.float64)
    times = np.arange(len(points)) / FPS
    csv_path = work / f"{name}.csv"
    csv_path.write_text(format_positions_csv(times, points @ rot.T))
    out = work / name
    res = launch(ROOT / "graphs" / "positions.yaml", csv_path, out, timeout_s=600)
    if res.returncode not in (0, 3):      # 3: a degraded take, outputs written (launch.py)
        raise RuntimeError(f"{name}: launch.py exited {res.returncode}:\n{res.stderr[-3000:]}")
    summary = json.loads((out / "summary.json").read_text())
    return read_run_effectors(out, summary, len(points), rot, on_frame_times=True), summary, out


def _video_graph_files(names, work: Path, graph: str = "video.yaml") -> tuple[Path, Path]:
    """(the run's folder, its log) of run_video_graph on these cameras."""
    tag = f"graph_{'_'.join(names)}" + ("" if graph == "video.yaml" else f"_{Path(graph).stem}")
    return work / tag, work / f"{tag}.mcap"


def run_video_graph(demo: Path, calibration: Path, names, work: Path, frames: int, sets=(), graph: str = "video.yaml",
                    reuse: bool = False):
    """graphs/video.yaml (or `graph`) on one pair (or more cameras) as a user runs it (`launch.py`, a pose_detector process per
    camera, triangulate's left/right fix, the scaler's heading turn), no video written.
    (the triangulate node's effectors (T, 5, 3), the character's effectors turned back to the lab and
    divided by the run's scale (T, 5, 3), the run's summary, the run's folder, the launch); NaN where missing.
    reuse: a run kept in `work` read again (the launch None)."""
    out, log = _video_graph_files(names, work, graph)
    if reuse and (out / "summary.json").exists() and log.exists():
        return (*read_video_graph(out, log, frames), out, None)
    tag = out.name
    videos = [demo / "videos" / f"{n}.mp4" for n in names]
    # A pair as capture.left/right; more cameras as capture.videos (one detector each).
    capture = ([f"capture.left={videos[0]}", f"capture.right={videos[1]}"] if len(names) == 2 else
               [f"capture.videos=[{', '.join(str(v) for v in videos)}]"])
    sets = [*capture, f"triangulate.calibration={calibration}", f"triangulate.cameras=[{', '.join(names)}]",
            f"renderer.out_dir={out}", "renderer.video=false", *sets]
    res = launch_graph(ROOT / "graphs" / graph, sets,
                       ["--record", str(log), "--topics", "triangulate/effectors"], timeout_s=900)
    if res.returncode not in (0, 3):      # 3: a degraded take, outputs written (launch.py)
        raise RuntimeError(f"{tag}: launch.py exited {res.returncode}:\n{res.stderr[-3000:]}")
    return (*read_video_graph(out, log, frames), out, res)


def read_video_graph(out: Path, log: Path, frames: int):
    """(triangulate's effectors, the character's effectors, the summary) of a run_video_graph run's files."""
    from bus.record import read_log
    from msgs import EndOfStream

    tri = np.full((frames, 5, 3), np.nan)
    for m in read_log(str(log), {"triangulate/effectors"}):
        if isinstance(m.msg, EndOfStream):
            continue
        rows = np.rint(np.asarray(m.msg.stamps) * FPS).astype(int)
        ok = (rows >= 0) & (rows < frames)
        tri[rows[ok]] = np.where(m.msg.valid[ok][..., None], m.msg.positions[ok], np.nan)
    summary = json.loads((out / "summary.json").read_text())
    full = read_run_effectors(out, summary, frames, rotation_about_y(summary.get("heading_deg", 0.0)))
    return tri, full, summary


def stage_losses(run_dir: Path, summary: dict, points: np.ndarray, output: np.ndarray) -> dict:
    """Why a run's frames lack one of the five effectors: each such frame counted once, by the first
    stage that lost one of its effectors — `triangulation` (missing in the input `points`), then
    `outlier` and `length` (flags.csv), then `limits` (flagged ok but missing from the run's
    `output` (T, 5, 3): the joint-limit filter rejected that limb)."""
    import csv
    import io

    out = {"triangulation": 0, "outlier": 0, "length": 0, "limits": 0, "no output": 0}
    if not summary.get("frames_out"):
        out["no output"] = len(points)
        return out
    rows = list(csv.reader(io.StringIO((run_dir / "flags.csv").read_text())))[1:]
    flags = np.array([r[1:] for r in rows])
    have = np.isfinite(output).all(-1)
    inp = np.isfinite(points).all(-1)
    for t in np.nonzero(~have.all(axis=1))[0]:
        lost = ~have[t]
        f = set(flags[t][lost]) if t < len(flags) else set()
        key = ("triangulation" if (~inp[t] & lost).any() else "outlier" if "outlier" in f else
               "length" if "length" in f else "limits")
        out[key] += 1
    return out


def ray_angle_deg(group, a: int, b: int, point: np.ndarray) -> float:
    """Angle (degrees) at `point` between the directions to cameras a and b (180: facing each other)."""
    u, w = group.cameras[a].centre() - point, group.cameras[b].centre() - point
    return float(np.degrees(np.arccos(np.clip(u @ w / np.linalg.norm(u) / np.linalg.norm(w), -1, 1))))


def bench(demo: Path, work: Path, min_visibility: float = 0.5, heading: bool = True,
          detector_kw: dict | None = None) -> dict:
    from motion.body.model import heading_deg

    group, notes, tracks, detect_s = load_demo(demo, min_visibility, detector_kw)
    st = stacked(tracks, CAMERAS)
    ref = triangulate(group, st, fix=True)
    fit = ref.fit
    centre = np.nanmedian(ref.points[:, 0], axis=0)
    out = {"notes": notes, "detect_s": detect_s, "frames": int(st.px.shape[1]), "min_visibility": min_visibility,
           "detector": dict(detector_kw or {}),
           "reference_error_px": [float(np.nanmedian(e)) for e in fit.errors.reshape(len(group), -1)],
           "reference_error_p95_px": [float(np.nanpercentile(e, 95)) for e in fit.errors.reshape(len(group), -1)],
           "reference_dropped": (fit.dropped_per_view() / np.maximum((ref.confidence > 0).reshape(len(group), -1)
                                                                    .sum(axis=1), 1)).tolist(),
           "heading": heading, "reference_all5": float(ref.valid.all(axis=1).mean()),
           "reference_swaps": dict(zip(CAMERAS, ref.swaps.tolist())), "pairs": [],
           "detected": {n: np.isfinite(st.px[i]).all(-1).mean(axis=0).tolist() for i, n in enumerate(CAMERAS)},
           "reference_heading_deg": heading_deg(ref.rotation)}
    ref_pipe, ref_summary, ref_dir = run_pipeline(ref.points, work, "reference", ref.rotation if heading else None)
    med, p95, _ = distances_mm(ref_pipe, ref.points)
    out["reference_pipeline"] = {"median": med.tolist(), "p95": p95.tolist(), "scale": ref_summary.get("scale") or 1.0,
                                 "all5": float(np.isfinite(ref_pipe).all(-1).all(-1).mean()),
                                 "lost": stage_losses(ref_dir, ref_summary, ref.points, ref_pipe)}
    calibration = work / "demo_calibration.yaml"
    group.save(calibration)          # all four; each graph run picks its pair by name
    pairs = list(itertools.combinations(range(4), 2))
    fixed_by_pair = {(a, b): triangulate(group.subset([CAMERAS[a], CAMERAS[b]]), st.views((a, b)), fix=True,
                                         hold_bones=True)
                     for a, b in pairs}
    for a, b in pairs:
        names = [CAMERAS[a], CAMERAS[b]]
        raw = triangulate(group.subset(names), st.views((a, b)), fix=False)
        fixed = fixed_by_pair[(a, b)]
        pipe, summary, run_dir = run_pipeline(fixed.points, work, f"{names[0]}_{names[1]}",
                                              fixed.rotation if heading else None)
        row = {"pair": names, "swaps": dict(zip(names, fixed.swaps.tolist())),
               "lost": stage_losses(run_dir, summary, fixed.points, pipe), "angle_deg": ray_angle_deg(group, a, b, centre),
               "heading_deg": heading_deg(fixed.rotation)}
        for key, pts, valid in (("raw", raw.points, raw.valid), ("fixed", fixed.points, fixed.valid),
                                ("pipeline", pipe, None)):
            med, p95, n = distances_mm(pts, ref.points)
            ok = np.isfinite(pts).all(axis=-1) if valid is None else valid
            row[key] = {"median": med.tolist(), "p95": p95.tolist(), "n": n.tolist(),
                        "all5": float(ok.all(axis=1).mean())}
        # As a user runs it: graphs/video.yaml, the detectors and the left/right fix in the nodes.
        g_tri, g_pipe, g_summary, g_dir, g_res = run_video_graph(demo, calibration, names, work, out["frames"])
        have = np.isfinite(g_tri).all(axis=-1)
        row["graph_wall_s"] = g_res.wall_s
        row["graph_heading_deg"] = float(g_summary.get("heading_deg", 0.0))
        row["graph_lost"] = stage_losses(g_dir, g_summary, g_tri, g_pipe)
        for key, pts in (("graph_triangulated", g_tri), ("graph", g_pipe)):
            med, p95, n = distances_mm(pts, ref.points)
            row[key] = {"median": med.tolist(), "p95": p95.tolist(), "n": n.tolist(),
                        "all5": float(np.isfinite(pts).all(axis=-1).all(axis=1).mean())}
        # "Never farther than the pair": both on the samples that triangulate and the pipeline
        # have, so that the frames the pipeline adds (gaps bridged) count as coverage, not distance.
        both = have & np.isfinite(g_pipe).all(axis=-1)
        for key, pts in (("graph_triangulated_common", g_tri), ("graph_common", g_pipe)):
            med, p95, n = distances_mm(pts, ref.points, only=both)
            row[key] = {"median": med.tolist(), "p95": p95.tolist(), "n": n.tolist()}
        # Against the other two cameras alone: their detections share nothing with the pair's, so
        # E|X - R|^2 = E|X - T|^2 + E|R - T|^2 - 2 b_X.b_R for either stage X (T the truth, b the constant
        # biases, which smoothing keeps): the difference of the two stages' mean squared distances
        # to R is their difference to the truth, which the four-camera reference (half of whose
        # views are the pair's own) cannot give.
        complement = tuple(i for i in range(4) if i not in (a, b))
        others = [CAMERAS[i] for i in complement]
        ind = fixed_by_pair[complement].fit.points        # their plain triangulation, holding nothing
        common = both & np.isfinite(ind).all(axis=-1)
        with np.errstate(invalid="ignore"):
            row["independent"] = {"cameras": others, "n": common.sum(axis=0).tolist(), **{
                key: [float(np.sqrt(np.mean(np.sum((pts[common[:, e], e] - ind[common[:, e], e]) ** 2, axis=-1))) * 1000)
                      if common[:, e].any() else float("nan") for e in range(5)]
                for key, pts in (("triangulated_rms", g_tri), ("pipeline_rms", g_pipe))}}
        if heading:
            # The same run in the lab's heading, for the coverage the heading turn buys.
            lab, lab_summary, lab_dir = run_pipeline(fixed.points, work, f"lab_heading_{names[0]}_{names[1]}")
            row["lab_heading"] = {"all5": float(np.isfinite(lab).all(-1).all(-1).mean()),
                                  "lost": stage_losses(lab_dir, lab_summary, fixed.points, lab)}
        row["_arrays"] = (fixed.points, pipe)          # for the held-out refinement rows; not printed
        out["pairs"].append(row)
    if heading:
        lab, lab_summary, lab_dir = run_pipeline(ref.points, work, "lab_heading_reference")
        out["reference_pipeline"]["lab_heading"] = {"all5": float(np.isfinite(lab).all(-1).all(-1).mean()),
                                                    "lost": stage_losses(lab_dir, lab_summary, ref.points, lab)}
    out["refined"] = refined_diagnostic(group, st, ref, work, heading, out["pairs"])
    out["live"] = live_diagnostic(group, st, ref)
    return out


def live_diagnostic(group, st: Stacked, ref: Triangulated) -> dict:
    """Each pair as the live graph's triangulate node takes it (graphs/live_pose.yaml's params,
    every frame, lossless: nodes.triangulate.live_pose_triangulation): frame by frame, the left/right
    decision over its trailing window, plain and with the head and hands holding each bone's length
    after its first `bone_warmup` frames (motion.capture.pose.BoneLengthHold); the time per frame of each,
    frame after frame in the same run."""
    from bus.params import resolve_params
    from motion.capture.pose import LOW_CONFIDENCE, OK
    from nodes.triangulate import Triangulate, live_pose_triangulation

    given = results.graph_params("live_pose.yaml", "triangulate", ("max_reprojection_px", "max_epipolar_px"))
    defaults = resolve_params(Triangulate.params, given, "bench triangulate")
    rows = []
    for a, b in itertools.combinations(range(4), 2):
        names = [CAMERAS[a], CAMERAS[b]]
        pair = group.stereo(*names)
        runs = {"plain": live_pose_triangulation(pair, {**defaults, "hold_bone_lengths": False}),
                "held": live_pose_triangulation(pair, defaults)}
        v = st.views((a, b))
        reason = np.where(np.isfinite(v.px).all(-1), OK, LOW_CONFIDENCE).astype(np.uint8)
        out, secs, known = {k: [] for k in runs}, dict.fromkeys(runs, 0.0), None
        for t in range(v.px.shape[1]):
            for key, live in runs.items():
                t0 = time.perf_counter()
                out[key].append(live.push(v.px[:, t], v.conf[:, t], reason[:, t], v.kpx[:, t], v.kconf[:, t]).positions)
                secs[key] += time.perf_counter() - t0
            if known is None and np.isfinite(runs["held"].bones.lengths).all():
                known = t
        frames = v.px.shape[1]
        row = {"pair": names, "frames": frames, "all_known_at": known, "frame_ms": 1000 * secs["plain"] / frames,
               "hold_ms": 1000 * (secs["held"] - secs["plain"]) / frames}
        for key, pts in out.items():
            med, p95, n = distances_mm(np.array(pts), ref.points)
            row[key] = {"median": med.tolist(), "p95": p95.tolist(), "n": n.tolist()}
        rows.append(row)
    return {"bone_warmup": defaults["bone_warmup"], "left_right_window": defaults["left_right_window"],
            "pairs": rows}


def refined_diagnostic(group, st: Stacked, ref: Triangulated, work: Path, heading: bool, pairs: list) -> dict:
    """What `python -m tools.calibrate refine` buys, held out: every camera's principal point moved by
    the constant image offset that makes the four views agree (motion.capture.multiview.refine_principal_points
    on the reference's left/right-fixed keypoints) fitted on the first half of the clip; the pairs and
    the reference with those cameras, measured on the second half only, beside the same frames with
    the calibration as given (`pairs`: the main rows, with their arrays)."""
    half = st.px.shape[1] // 2
    fit_on = slice(0, half)
    rf = refine_principal_points(group, ref.points_px[:, fit_on], ref.confidence[:, fit_on])
    g2 = rf.group
    ref2 = triangulate(g2, st, fix=True)
    later = np.zeros(st.px.shape[1], bool)
    later[half:] = True

    def dist(pts, reference):
        med, p95, _ = distances_mm(pts, reference, only=np.broadcast_to(later[:, None], pts.shape[:2]))
        return {"median": med.tolist(), "p95": p95.tolist(),
                "all5": float(np.isfinite(pts[later]).all(-1).all(-1).mean())}

    out = {"offsets": rf.offsets.tolist(), "fit_frames": [0, half], "held_out_frames": [half, len(later)],
           "pairs": []}
    held = (ref.points_px[:, later], ref.confidence[:, later])
    out["held_out_error_before"] = median_reprojection_px(group, *held).tolist()
    out["held_out_error_after"] = median_reprojection_px(g2, *held).tolist()
    for (a, b), row in zip(itertools.combinations(range(4), 2), pairs):
        names = [CAMERAS[a], CAMERAS[b]]
        fixed = triangulate(g2.subset(names), st.views((a, b)), fix=True, hold_bones=True)
        pipe, _, _ = run_pipeline(fixed.points, work, f"refined_{names[0]}_{names[1]}",
                                  fixed.rotation if heading else None)
        given_fixed, given_pipe = row["_arrays"]
        out["pairs"].append({"pair": names, "given_fixed": dist(given_fixed, ref.points),
                             "given_pipeline": dist(given_pipe, ref.points),
                             "fixed": dist(fixed.points, ref2.points), "pipeline": dist(pipe, ref2.points)})
    return out


def _f(x, digits=0):
    return "—" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def targets(r: dict, key: str = "graph") -> list[tuple[str, bool, str]]:
    """The issue's targets on the rows `key`: "graph" (graphs/video.yaml as a user runs it; "never
    farther" against its own triangulate node on the samples both have) or "pipeline" (the library
    path; "never farther" against the raw pair, each on its own frames)."""
    base, cmp = ("graph_triangulated_common", "graph_common") if key == "graph" else ("raw", "pipeline")
    pipe_med = np.array([p[key]["median"] for p in r["pairs"]])
    pipe_p95 = np.array([p[key]["p95"] for p in r["pairs"]])
    cmp_med = np.array([p[cmp]["median"] for p in r["pairs"]])
    cmp_p95 = np.array([p[cmp]["p95"] for p in r["pairs"]])
    raw_med = np.array([p[base]["median"] for p in r["pairs"]])
    raw_p95 = np.array([p[base]["p95"] for p in r["pairs"]])
    all5 = np.array([p[key]["all5"] for p in r["pairs"]])
    names = [" + ".join(p["pair"]) for p in r["pairs"]]
    never = ("the pipeline never farther from the reference than the pair after triangulate (median and p95, "
             "per effector, on the samples both have)" if key == "graph" else
             "the pipeline never farther from the reference than the raw pair (median and p95, per effector)")

    def by(ok):
        met = [n for n, o in zip(names, ok) if o]
        return "; met by " + (", ".join(met) if met else "none")

    with np.errstate(invalid="ignore"):
        med_ok = np.nanmax(pipe_med, axis=1) <= TARGET_MEDIAN_MM
        p95_ok = np.nanmax(pipe_p95, axis=1) <= TARGET_P95_MM
        aim_ok = np.nanmax(pipe_med, axis=1) <= 25.0
    never_ok = np.all(cmp_med <= raw_med + 1e-9, axis=1) & np.all(cmp_p95 <= raw_p95 + 1e-9, axis=1)
    return [
        (f"every effector's median ≤ {TARGET_MEDIAN_MM:.0f} mm after the pipeline, every pair",
         bool(np.nanmax(pipe_med) <= TARGET_MEDIAN_MM), f"worst {_f(np.nanmax(pipe_med))} mm" + by(med_ok)),
        (f"every effector's p95 ≤ {TARGET_P95_MM:.0f} mm after the pipeline, every pair",
         bool(np.nanmax(pipe_p95) <= TARGET_P95_MM), f"worst {_f(np.nanmax(pipe_p95))} mm" + by(p95_ok)),
        (f"≥ {TARGET_ALL5:.0%} of frames with all five effectors after the pipeline", bool(all5.min() >= TARGET_ALL5),
         f"lowest {all5.min():.0%}" + by(all5 >= TARGET_ALL5)),
        (never, bool(never_ok.all()),
         f"{int((cmp_med > raw_med + 1e-9).sum())} medians and {int((cmp_p95 > raw_p95 + 1e-9).sum())} p95s of 30 "
         f"farther (by at most {_f(np.nanmax(cmp_med - raw_med))} / {_f(np.nanmax(cmp_p95 - raw_p95))} mm)"
         + by(never_ok)),
        ("aim: every median ≤ 25 mm after the pipeline", bool(np.nanmax(pipe_med) <= 25.0),
         f"worst {_f(np.nanmax(pipe_med))} mm" + by(aim_ok)),
    ]


def _cells(s: dict) -> list[str]:
    return [f"{_f(m)} / {_f(q)}" for m, q in zip(s["median"], s["p95"])]


def _lost(d: dict) -> str:
    parts = [f"{k} {v}" for k, v in d.items() if v]
    return ", ".join(parts) if parts else "—"


def format_section(r: dict, meta: dict) -> str:
    short = {"Head": "Head", "LeftHand": "LHand", "RightHand": "RHand", "LeftFoot": "LFoot", "RightFoot": "RFoot"}
    eff = " | ".join(short[e] for e in EFFECTORS)
    det = ", ".join(f"{k}={v}" for k, v in r.get("detector", {}).items()) or "default PoseDetector"
    rp = r["reference_pipeline"]
    lines = [f"## {SECTION}", "",
             f"Measured on {meta['date']} on {meta['machine']}; "
             f"`python bench/video.py --write`. The Pose2Sim demo's four 60 fps cameras, {r['frames']} frames; "
             f"MediaPipe Pose (motion.capture.pose, {det}, min_visibility {r['min_visibility']:g}) in every camera "
             f"({r['detect_s']:.0f} s for the {4 * r['frames']} images). The QCA calibration through "
             "motion.capture.calibration_formats, cam01/cam02 taken as the top-left 1080 px of their 1088 px sensor.", "",
             "Reference: the five effectors triangulated from all four cameras (confidence-weighted DLT, a view "
             f"more than {MAX_REPROJECTION_PX:.0f} px off dropped) after the left/right fix; "
             f"{r['reference_all5']:.0%} of its frames have all five. Its reprojection error per camera, median / p95: "
             + ", ".join(f"{n} {m:.0f} / {q:.0f} px" for n, m, q in zip(CAMERAS, r["reference_error_px"],
                                                                        r["reference_error_p95_px"]))
             + "; observations dropped: " + ", ".join(f"{n} {d:.0%}" for n, d in zip(CAMERAS, r["reference_dropped"]))
             + ". Left/right swaps it found per camera: "
             + ", ".join(f"{k} {v}" for k, v in r["reference_swaps"].items())
             + " (cam02's detector swaps hands and feet in frames 41–75).", "",
             "Each pair (in brackets the angle at the person between its two cameras — near 180° they face each "
             "other and depth along their line is poorly seen — and the heading turn of its own): triangulated from its two views alone, raw "
             "(the detector's labels) and with the left/right fix (motion.capture.pose.left_right_of_views: "
             "motion.capture.multiview.resolve_left_right on each limb whole, the facing from the pair's own nose and "
             "head) and the head and hands holding the take's bone lengths (motion.capture.pose."
             "effectors_holding_bone_lengths, as triangulate's hold_bone_lengths does; the reference holds "
             "nothing); then the fixed pair through `graphs/positions.yaml` (`launch.py`, "
             "default character handling), turned about +Y so that the person faces +Z as the body model does "
             "(motion.body.model.heading_rotation from the pair's own shoulders and hips: "
             + f"{r['reference_heading_deg']:.0f}° on the reference; the lab's person faces +X) and turned back, the "
             "character's effectors divided by the run's scale. 3D distance to the reference, mm, median / p95; "
             "`lost` counts the frames without all five after the pipeline by the first stage that lost one "
             "(triangulation: not triangulated; outlier and length: flags.csv; limits: the joint-limit filter):", "",
             f"| pair | stage | {eff} | all five | lost | L/R swaps found |",
             "|" + "---|" * (len(EFFECTORS) + 5)]
    for p in r["pairs"]:
        for key, label in (("raw", "triangulated, raw"), ("fixed", "triangulated, L/R fixed"), ("pipeline", "pipeline"),
                           ("graph_triangulated", "**graph**: triangulate node"),
                           ("graph", f"**graph**: pipeline (turned {p['graph_heading_deg']:.0f}°)")):
            s = p[key]
            swaps = ", ".join(f"{k} {v}" for k, v in p["swaps"].items()) if key == "fixed" else ""
            pair = " + ".join(p["pair"]) + f" ({p['angle_deg']:.0f}°; turned {p['heading_deg']:.0f}°)" if key == "raw" else ""
            lost = _lost(p["lost"]) if key == "pipeline" else _lost(p["graph_lost"]) if key == "graph" else ""
            lines.append(f"| {pair} | {label} | " + " | ".join(_cells(s)) + f" | {s['all5']:.0%} | {lost} | {swaps} |")
    lines += ["", "**graph** rows: `graphs/video.yaml` as a user runs it (`launch.py`; a pose_detector process per "
              "camera; triangulate's left/right fix over the whole take (the graph's left_right_window 0), the facing from the pair's nose; the "
              "scaler's `heading: auto`, the turn in brackets, undone here), read from its recorded "
              "`triangulate/effectors` and its effectors.csv. "
              + f"{sum(p['graph_wall_s'] for p in r['pairs']):.0f} s for the six runs. On the samples where both the "
              "triangulate node and the pipeline have the effector (the frames the pipeline adds by bridging gaps "
              "are coverage, not distance), median / p95 mm:", "",
              f"| pair | stage | {eff} |", "|" + "---|" * (len(EFFECTORS) + 2)]
    for p in r["pairs"]:
        for key, label in (("graph_triangulated_common", "triangulate node"), ("graph_common", "pipeline")):
            pair = " + ".join(p["pair"]) if key == "graph_triangulated_common" else ""
            lines.append(f"| {pair} | {label} | " + " | ".join(_cells(p[key])) + " |")
    lines += ["", "The pipeline on the reference itself (what the body model and filters change, the same "
              "measure): " + ", ".join(f"{short[e]} {_f(m)} / {_f(q)}" for e, m, q in zip(EFFECTORS, rp["median"], rp["p95"]))
              + f" mm (scale {rp['scale']:.3f}); all five in {rp['all5']:.0%} of frames."]
    if "lab_heading" in rp:
        lines += ["", "Without the heading turn (`--no-heading`: the lab's heading, the person facing the body "
                  "model's side), frames with all five after the pipeline: reference "
                  f"{rp['lab_heading']['all5']:.0%} (lost: {_lost(rp['lab_heading']['lost'])}); "
                  + "; ".join(f"{' + '.join(p['pair'])} {p['lab_heading']['all5']:.0%} ({_lost(p['lab_heading']['lost'])})"
                              for p in r["pairs"] if "lab_heading" in p)
                  + ". The fixed shoulder and hip offsets of the model then point along the person's front and back "
                  "and the joint-limit and length filters reject real poses."]
    ind_t = np.array([p["independent"]["triangulated_rms"] for p in r["pairs"]])
    ind_p = np.array([p["independent"]["pipeline_rms"] for p in r["pairs"]])
    lines += ["", "Is the pipeline closer to the person, or only to the four cameras? Half of the reference's views "
              "are the pair's own, so it shares the pair's detection noise, and a stage that removes that noise "
              "looks farther from it. Against the other two cameras alone (independent detections; their own "
              "error and constant bias add the same to both stages), the RMS distance (mm) of the graph's "
              "triangulate node → its pipeline, on the samples all three have:", "",
              f"| pair | other two | {eff} |", "|" + "---|" * (len(EFFECTORS) + 2)]
    for p in r["pairs"]:
        ind = p["independent"]
        lines.append(f"| {' + '.join(p['pair'])} | {' + '.join(ind['cameras'])} | " + " | ".join(
            f"{_f(t)} → {_f(q)} ({n})" for t, q, n in zip(ind["triangulated_rms"], ind["pipeline_rms"], ind["n"])) + " |")
    with np.errstate(invalid="ignore"):
        closer, farther = int((ind_p < ind_t).sum()), int((ind_p > ind_t).sum())
    lines += ["", f"The pipeline is closer to the independent cameras in {closer} and farther in {farther} of the "
              f"{int(np.isfinite(ind_t - ind_p).sum())} cells (samples in brackets)."]
    for key, head in (("graph", "The targets, as a user runs it (the **graph** rows):"),
                      ("pipeline", "The same on the library path (the bench's own triangulation, the `pipeline` rows):")):
        lines += ["", head, "", "| target | met | result |", "|---|---|---|"]
        for name, ok, detail in targets(r, key):
            lines.append(f"| {name} | {'yes' if ok else 'no'} | {detail} |")
    lv = r["live"]
    lines += ["", "Live, as `graphs/live_pose.yaml`'s triangulate takes a pair (its thresholds, every frame): frame "
              f"by frame, the left/right decision over a trailing {lv['left_right_window']}-frame window, plain and "
              "with the head and hands holding each bone's length once it is measured (motion.capture.pose.BoneLengthHold: "
              f"the median over the bone's first {lv['bone_warmup']} frames seen whole, then fixed; on this "
              "100-frame clip the frames before are plain; nodes.triangulate.live_pose_triangulation, the node's own). "
              "Head and hands, mm, median / p95; ms per frame of the plain run (the left/right window and the "
              "triangulation) and what the hold adds, the two runs frame after frame in the same loop:", "", "| pair | stage | Head | LHand | RHand | every bone held from frame | ms per frame |",
              "|---|---|---|---|---|---|---|"]
    for p in lv["pairs"]:
        for key in ("plain", "held"):
            s = p[key]
            cells = [f"{_f(m)} / {_f(q)}" for m, q in zip(s["median"][:3], s["p95"][:3])]
            extra = (["", f"{p['frame_ms']:.1f}"] if key == "plain"
                     else ["—" if p["all_known_at"] is None else str(p["all_known_at"]), f"+{p['hold_ms']:.1f}"])
            lines.append(f"| {' + '.join(p['pair']) if key == 'plain' else ''} | {key} | " + " | ".join(cells + extra) + " |")
    rf = r["refined"]
    h0, h1 = rf["held_out_frames"]
    lines += ["", "What limits a pair — the calibration's agreement with these videos, then the pair's geometry, "
              "then the detector. The four views disagree by a constant image offset per camera. "
              "`python -m tools.calibrate refine` (3+ cameras; motion.capture.multiview.refine_principal_points) moves each "
              f"camera's principal point by the offset that makes the views agree; fitted here on frames "
              f"{rf['fit_frames'][0]}–{rf['fit_frames'][1] - 1} only (offsets "
              + ", ".join(f"{n} ({o[0]:+.0f}, {o[1]:+.0f}) px" for n, o in zip(CAMERAS, rf["offsets"]))
              + ", after the part a common 3D shift explains is removed), it takes the four-camera median "
              f"reprojection error per camera on the held-out frames {h0}–{h1 - 1} from "
              + ", ".join(f"{b:.1f}" for b in rf["held_out_error_before"]) + " to "
              + ", ".join(f"{a:.1f}" for a in rf["held_out_error_after"]) + " px. On those held-out frames, each pair "
              "with the calibration as given (against the reference as given) and refined (pair and reference "
              "both with the refined cameras: what a user with 3+ cameras gets by refining once, then filming "
              "with any two):", "",
              f"| pair | calibration | stage | {eff} | all five |", "|" + "---|" * (len(EFFECTORS) + 4)]
    for p in rf["pairs"]:
        for key, cal, label in (("given_fixed", "as given", "triangulated, L/R fixed"),
                                ("given_pipeline", "", "pipeline"),
                                ("fixed", "refined", "triangulated, L/R fixed"), ("pipeline", "", "pipeline")):
            s = p[key]
            pair = " + ".join(p["pair"]) if key == "given_fixed" else ""
            lines.append(f"| {pair} | {cal} | {label} | " + " | ".join(_cells(s)) + f" | {s['all5']:.0%} |")
    lines += ["", "So most of a well-placed pair's distance from the reference is a constant bias of its two "
              "cameras against the other two, not noise the filters could remove; what remains on the pairs whose "
              "cameras face each other is depth along their common line. The effectors found per camera (Head, "
              "LHand, RHand, LFoot, RFoot): "
              + "; ".join(f"{n} " + "/".join(f"{v:.0%}" for v in d) for n, d in r["detected"].items())
              + " — cam03 films the person from behind and does not see the right wrist in the frames missing "
              "from every pair with cam03 (at the start and the end of the clip, where no gap filling can "
              "reach); a lower visibility threshold admits MediaPipe's guesses of the hidden wrist, which fail the "
              "pair's reprojection check or, where the cameras face each other, pass it and add error.", ""]
    for n in r["notes"]:
        lines.append(f"- {n}")
    return "\n".join(lines) + "\n"


def machine() -> str:
    return results.machine(platform.system(), f"OpenCV {cv2.__version__}")


def detector_options(items) -> dict:
    """["video=false", "min_detection_confidence=0.3"] -> {"video": False, "min_detection_confidence": 0.3}."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"bench/video.py: --detector wants KEY=VALUE, got {item!r}")
        low = value.strip().lower()
        out[key.strip()] = True if low == "true" else False if low == "false" else float(value)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help="write the section of bench/RESULTS.md")
    ap.add_argument("--demo", default=str(DEMO), help="the pose2sim_demo folder")
    ap.add_argument("--work", help="keep the runs' files here (default: a temporary folder)")
    ap.add_argument("--min-visibility", type=float, default=0.5, dest="min_visibility",
                    help="PoseDetector's keypoint visibility threshold (default 0.5, the detector's own)")
    ap.add_argument("--detector", action="append", default=[], metavar="KEY=VALUE",
                    help="a motion.capture.pose.PoseDetector option, e.g. video=false, smooth=true, "
                         "min_detection_confidence=0.3 (repeatable)")
    ap.add_argument("--no-heading", action="store_false", dest="heading",
                    help="feed the pipeline the lab's heading instead of turning each camera set's person to face +Z")
    a = ap.parse_args(argv)
    demo = Path(a.demo)
    if demo_missing(demo, "bench/video.py"):
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(a.work) if a.work else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        r = bench(demo, work, a.min_visibility, a.heading, detector_options(a.detector))
    meta = {"date": datetime.date.today().isoformat(), "machine": machine()}
    text = format_section(r, meta)
    print(text)
    if a.write:
        results.write_section(SECTION, text)
        print(f"wrote the {SECTION!r} section of {results.RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
