"""Benchmark of capture with no other equipment: videos synchronised and cameras calibrated from the person.

On the Pose2Sim demo (../shared/data/pose2sim_demo: four hardware-synchronised 60 fps cameras,
100 frames, a Qualisys calibration read as `tools.calibrate import --from qualisys ... --crop topleft`
does: bench.video.demo_cameras), with MediaPipe's keypoints of every camera (bench.video.load_demo):

- sync (motion.capture.sync.offset_between, what tools.sync runs): on every pair, the second
  camera's keypoint track cut by k frames at its start (k > 0: it started k frames late, the truth
  is -k/60 s) or the first's (k < 0), k up to 60 frames (1 s) both signs; the offset recovered against
  the truth, in frames, and the confidence. The cut is of the detected track, not of the video file
  (tests/test_no_equipment.py cuts a real video and runs tools.sync on it): a detector in video
  mode starting on a later frame finds nearly the same keypoints. The uncut pair's own estimate is
  reported too: the cameras' true offset if they are not quite synchronised;
- calibration from the person (motion.capture.self_calibration.calibrate_from_person, what
  `tools.calibrate person` runs), every pair, with the lab's baseline (--baseline): the relative
  rotation against the lab calibration's (degrees), the baseline's direction in the first camera
  (degrees), the focal lengths (the default 65 deg field of view, not refined: the tool's default);
  with --height instead (the person's stature as the four lab cameras measure it by the same rule,
  HEAD_ABOVE_ANKLES_OF_STATURE: what the calibration, not the anthropometry, gets right): the scale;
- the video graph (graphs/video.yaml, bench.video.run_video_graph) with each pair's calibration
  from the person and with the lab's, effectors after the pipeline against the four lab cameras'
  triangulation (bench.video's reference), the person's world put into the lab's by the first
  camera's pose (no fit to the points).

Settings (RANSAC threshold, the bone-stretch refusal, focal not refined, MIN_CONFIDENCE of
tools.sync) were chosen on cam01 + cam02 and cam03 + cam04; the other four pairs are held out.

On the renders (../shared/data/render, `--parts renders`, its own section "No equipment: renders"),
against the truth: sync of the four cameras cut as unsync/ cuts them (offsets.json; their
precomputed MediaPipe landmarks from the cut, bench.renders), every camera solved together
(motion.capture.sync.offsets_of_take) and each with cam1 alone (estimate_offset), at 30 fps, with
cameras at 15 and 60 fps (frames dropped or repeated), with the person out of cam1's view for 40
frames; and tools.sync run on the unsync videos themselves (the detector on every frame). The sync
settings (CANDIDATE_DEPTH, CANDIDATE_RATIO, OVERLAP_MARGIN) were chosen on the walk; the dance is
held out.

    python bench/no_equipment.py [--write] [--no-graph]
    python bench/no_equipment.py --parts renders [--write]
    python bench/no_equipment.py --parts adjust [--clips walk,dance] [--four] [--true-focal] [--heels-toes] [--floor-term]
    python bench/no_equipment.py --parts why [--clips walk,dance]   (the adjustment started at the true cameras)
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import datetime
import itertools
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402
from bench.video import (CAMERAS, DEMO, FPS, demo_missing, distances_mm, load_demo, machine, run_video_graph,  # noqa: E402
                         stacked, triangulate)
from motion.body.model import EFFECTORS  # noqa: E402
from motion.body.scaling import estimate_actor_head_height  # noqa: E402
from motion.capture.pose import KEYPOINT_NAMES, PoseTrack, limb_points, stack_tracks  # noqa: E402
from motion.capture.self_calibration import (DEFAULT_FOV_DEG, HEAD_ABOVE_ANKLES_OF_STATURE,  # noqa: E402
                                             calibrate_from_person, focal_from_fov)
from motion.capture.stereo import CalibrationError  # noqa: E402
from motion.capture.sync import SyncError, offset_between  # noqa: E402

SECTION = "No equipment"
TUNING = (("cam01", "cam02"), ("cam03", "cam04"))
KS = (-60, -36, -12, -3, 0, 3, 12, 36, 60)
TARGET_SYNC_FRAMES, TARGET_ROT_DEG, TARGET_FOCAL, TARGET_SCALE, TARGET_RATIO = 1.0, 2.0, 0.05, 0.03, 1.3
_FIELDS = ("effectors_px", "effectors_conf", "effectors_reason", "keypoints_px", "keypoints_conf", "person")


def cut(track: PoseTrack, k: int) -> PoseTrack:
    return PoseTrack(*(getattr(track, f)[k:] for f in _FIELDS), track.image_size)


def sync_rows(tracks) -> list[dict]:
    rows = []
    for a, b in itertools.combinations(CAMERAS, 2):
        for k in KS:
            ta, tb = (tracks[a], cut(tracks[b], k)) if k >= 0 else (cut(tracks[a], -k), tracks[b])
            t0 = time.perf_counter()
            try:
                e = offset_between(ta.keypoints_px, ta.keypoints_conf, FPS, tb.keypoints_px, tb.keypoints_conf, FPS,
                                   (a, b))
                frames, conf = e.offset_s * FPS, e.confidence
            except SyncError as exc:
                frames, conf = float("nan"), 0.0
                print(f"sync {a}+{b} k={k}: {exc}", file=sys.stderr)
            rows.append({"pair": (a, b), "k": k, "frames": frames, "error": frames + k, "confidence": conf,
                         "s": time.perf_counter() - t0})
            print(f"sync {a}+{b} k={k:+d}: {frames:+.2f} frames (error {frames + k:+.2f}), confidence {conf:.2f}",
                  flush=True)
    return rows


RENDER_SECTION = "No equipment: renders"
RENDER_VARIANTS = (("30 fps", {}, None), ("cam2 15 fps, cam3 60 fps", {"cam2": 15.0, "cam3": 60.0}, None),
                   ("cam4 15 fps, cam2 60 fps", {"cam4": 15.0, "cam2": 60.0}, None),
                   ("cam1 sees no one in frames 40-79", {}, ("cam1", slice(40, 80))))


def render_sync(root) -> list[dict]:
    """Sync on the renders against the truth (see the module); one row per clip and variant."""
    from bench.renders import CAMERAS as RCAMS, FPS as RFPS, at_rate, render_keypoints, unsync_offsets
    from motion.capture.sync import estimate_offset, offsets_of_take, usable_keypoints

    rows = []
    for clip in ("walk", "dance"):
        off = unsync_offsets(clip, root)
        for label, rates, hide in RENDER_VARIANTS:
            kps, fps, truth = [], [], {}
            for cam in RCAMS:
                px, conf = render_keypoints(clip, cam, off[cam], root)
                px, conf, rate, shift = at_rate(px, conf, rates.get(cam, RFPS))
                if hide and hide[0] == cam:
                    conf = conf.copy()
                    conf[hide[1]] = 0.0
                kps.append(usable_keypoints(px, conf, cam))
                fps.append(rate)
                truth[cam] = -off[cam] / RFPS + shift
            truth = {c: truth[c] - truth[RCAMS[0]] for c in RCAMS}
            t0 = time.perf_counter()
            take = offsets_of_take(kps, fps, list(RCAMS))
            joint_s = time.perf_counter() - t0
            alone = {}
            for k, cam in enumerate(RCAMS[1:], 1):
                try:
                    alone[cam] = (estimate_offset(kps[0], fps[0], kps[k], fps[k]).offset_s - truth[cam]) * RFPS
                except SyncError:
                    alone[cam] = float("nan")
            row = {"clip": clip, "variant": label, "s": joint_s,
                   "joint": {c: (take.offsets_s[c] - truth[c]) * RFPS for c in RCAMS[1:]}, "alone": alone,
                   "confidence": take.confidence, "ambiguous": {c: len(v) for c, v in take.ambiguous.items()},
                   "residual_max": max((abs(v) for v in take.residual_frames.values()), default=float("nan")),
                   "dropped": {f"{a}+{b}": why for (a, b), why in take.dropped.items()}}
            rows.append(row)
            print(f"renders {clip} {label}: joint {np.round(list(row['joint'].values()), 3)} frames, alone "
                  f"{np.round(list(alone.values()), 3)}, {joint_s:.1f} s", flush=True)
    return rows


def render_tool(root) -> list[dict]:
    """tools.sync on each render's four unsync videos (the detector on every frame): its offsets
    against offsets.json, in frames."""
    from bench.renders import CAMERAS as RCAMS, FPS as RFPS, unsync_offsets

    rows = []
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    for clip in ("walk", "dance"):
        unsync = Path(root) / clip / "unsync"
        off = unsync_offsets(clip, root)
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "sync.json"
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "tools.sync", *sum((["--video", f"{c}={unsync / c}.mp4"]
                                                                         for c in RCAMS), []), "--out", str(out)],
                               cwd=ROOT, env=env, capture_output=True, text=True, timeout=1800)
            wall = time.perf_counter() - t0
            if r.returncode != 0:
                rows.append({"clip": clip, "refused": r.stderr.strip().splitlines()[-1:], "s": wall})
                continue
            doc = json.loads(out.read_text())
        rows.append({"clip": clip, "s": wall, "errors": {c: doc["offsets_s"][c] * RFPS + off[c] for c in RCAMS[1:]},
                     "confidence": doc["confidence"]})
        print(f"tools.sync {clip}: {rows[-1]['errors']}", flush=True)
    return rows


def render_take(clip: str, root, cameras):
    """(limb px, limb conf, sizes, stack_tracks' keywords) of a render's synchronous landmarks."""
    from bench.renders import render_keypoints
    from motion.capture.pose import effectors_from_keypoints
    from motion.capture.multiview import load_camera_group

    truth = load_camera_group(Path(root) / clip / "calib.yaml")
    tracks = []
    for cam in cameras:
        w, h = truth.camera(cam).size
        px, conf = render_keypoints(clip, cam, 0, root)
        rows = [effectors_from_keypoints(p, c, w, h, 0.5) for p, c in zip(px, conf)]
        tracks.append(PoseTrack(*(np.stack([getattr(r, f) for r in rows]) for f in _FIELDS[:5]),
                                np.array([r.person for r in rows]), (w, h)))
    px, conf, kpx, kconf = stack_tracks(tracks, KEYPOINT_NAMES)
    lpx, lconf = limb_points(px, conf, kpx, kconf)
    return truth.subset(list(cameras)), lpx, lconf, [t.image_size for t in tracks], \
        dict(effectors_px=px, effectors_conf=conf, keypoints_px=kpx, keypoints_conf=kconf)


def calib_against_truth(truth, group) -> dict:
    """Every camera against the first, the estimate against the truth: relative rotation (deg),
    the baseline's direction in the first camera (deg), the baseline's length (relative error),
    the focal lengths (relative errors), the principal points (px from the truth's, each camera)."""
    rot, bdir, scale = [], [], []
    a, A = truth.cameras[0], group.cameras[0]
    for b, B in zip(truth.cameras[1:], group.cameras[1:]):
        rot.append(_rotation_deg(b.R @ a.R.T, B.R @ A.R.T))
        bdir.append(_angle(a.R @ (b.centre() - a.centre()), A.R @ (B.centre() - A.centre())))
        scale.append(float(np.linalg.norm(B.centre() - A.centre()) / np.linalg.norm(b.centre() - a.centre()) - 1))
    return {"rotation_deg": rot, "baseline_dir_deg": bdir, "scale": scale,
            "focal": (group.focal_lengths() / truth.focal_lengths() - 1).tolist(),
            "principal_px": [float(np.linalg.norm(B.K[:2, 2] - b.K[:2, 2])) for b, B in zip(truth.cameras, group.cameras)]}


def adjust_settings(root, clips=("walk",), camera_sets=None, true_focal=False, **adjust) -> list[str]:
    """One line per clip and camera set: calibrate_from_person on the render's precomputed landmarks
    (the focal lengths searched, or the true ones given with true_focal), --baseline the true first
    two cameras' distance, `adjust` its keywords (extra_keypoints, floor_term, f_scale_px); every
    camera against the first, against calib.yaml (bench/RESULTS.md "No equipment: the heels and toes
    and the floor in the bundle adjustment")."""
    from bench.renders import CAMERAS as RCAMS
    from motion.capture.self_calibration import FOCAL_SEARCH_FOV_DEG

    lines = []
    for clip in clips:
        for names in camera_sets or [RCAMS] + list(itertools.combinations(RCAMS, 2)):
            truth, lpx, lconf, sizes, kw = render_take(clip, root, names)
            focal = (list(truth.focal_lengths()) if true_focal else [focal_from_fov(DEFAULT_FOV_DEG, *sz) for sz in sizes])
            try:
                res = calibrate_from_person(lpx, lconf, sizes, list(names), focal, baseline_m=truth.baseline(0, 1),
                                            focal_search=None if true_focal else FOCAL_SEARCH_FOV_DEG, **adjust, **kw)
            except CalibrationError as exc:
                lines.append(f"{clip} {'+'.join(names)}: refused: {exc}")
                print(lines[-1], flush=True)
                continue
            d = calib_against_truth(truth, res.group)
            lines.append(f"{clip} {'+'.join(names)}: rotation {', '.join(f'{x:.2f}' for x in d['rotation_deg'])} deg, "
                         f"focal {', '.join(f'{100 * x:+.1f}' for x in d['focal'])} %, baseline direction "
                         f"{', '.join(f'{x:.2f}' for x in d['baseline_dir_deg'])} deg, scale "
                         f"{', '.join(f'{100 * x:+.1f}' for x in d['scale'])} %, principal points "
                         f"{', '.join(f'{x:.1f}' for x in d['principal_px'])} px off, reprojection "
                         f"{', '.join(f'{x:.1f}' for x in res.reprojection_px)} px, bones {res.bone_stretch:.1%}, "
                         f"rotation spread {', '.join(f'{x:.2f}' for x in res.rotation_spread_deg[1:])} deg")
            print(lines[-1], flush=True)
    return lines


def why_from_truth(root, clip: str, seed: int = 0) -> dict:
    """Why a render's cameras come out where they do: the bundle adjustment (focal lengths and principal
    points held: the true focal, the image centre) started at calib.yaml's cameras, on the precomputed
    landmarks after the left/right fix and on keypoints made to isolate one cause each; every camera's
    rotation against the first, deg, against the truth (bench/RESULTS.md "No equipment: why the dance's
    cameras are ten times worse"):

    exact: the truth's points projected, 1 px noise (the centred principal points' own cost);
    detector: MediaPipe's keypoints (and the spread the adjustment reports, _rotation_spread_deg);
    uncrossed: each keypoint nearer the other side's projected truth than its own moved there (an
    oracle of a perfect left/right fix); trimmed: the observations more than 20 px off the fit at the
    true cameras left out (the gross errors soft_l1 lets through); bias: the truth plus only each
    camera and keypoint's median offset from it; noise: the truth plus only the rest (MediaPipe's
    frame-to-frame error); iid: the truth plus Gaussian noise of that rms per camera; and the noise's
    correlation from one frame to the next."""
    from bench.renders import CAMERAS as RCAMS
    from bench.truth import load_truth
    from motion.capture.pose import left_right_of_views, swap_limb_points
    from motion.capture.self_calibration import LEFT_RIGHT_PAIRS, _adjust, _group, pinhole

    truth, lpx, lconf, sizes, kw = render_take(clip, root, RCAMS)
    Ks = [pinhole(c.K[0, 0], *sz) for c, sz in zip(truth.cameras, sizes)]
    Rs, ts = [c.R for c in truth.cameras], [c.t for c in truth.cameras]
    lr = left_right_of_views(truth, kw["effectors_px"], kw["effectors_conf"], kw["keypoints_px"], kw["keypoints_conf"])
    px, conf = swap_limb_points(lpx, np.nan_to_num(lconf), lr.swapped)
    ok = (conf >= 0.5) & np.isfinite(px).all(-1)
    tp = truth.project(load_truth(Path(root) / clip)[:, :13])

    def fit(p, w=conf, m=ok, spread=False):
        m = m & np.isfinite(p).all(-1)
        out = _adjust(np.where(m[..., None], p, np.nan), w, m, Ks, Rs, ts, sizes, False, 5.0, 100, spread=spread)
        g = _group(list(RCAMS), *out[:3], sizes)
        return calib_against_truth(truth, g)["rotation_deg"], g, out

    # What of MediaPipe's error is one 3D error (its keypoints triangulated with the true cameras,
    # projected back: their distance from the projected truth) and what no 3D point explains (their
    # distance from the keypoints themselves), rms px per camera.
    tri = truth.triangulate(np.where(ok[..., None], px, np.nan), conf * ok, max_reprojection_px=1e9).points
    back = truth.project(tri)
    m = ok & np.isfinite(back).all(-1)
    rms = lambda e: np.sqrt(np.nanmean(np.where(m, e, np.nan) ** 2, axis=(1, 2))).tolist()  # noqa: E731
    consistent, inconsistent = rms(np.linalg.norm(back - tp, axis=-1)), rms(np.linalg.norm(back - px, axis=-1))
    total = rms(np.linalg.norm(px - tp, axis=-1))
    rows = {}
    rng = np.random.default_rng(seed)
    rows["exact"] = fit(tp + rng.normal(0.0, 1.0, tp.shape), np.ones(ok.shape), np.ones(ok.shape, bool))[0]
    rows["detector"], g, out = fit(px, spread=True)
    spread = out[-1].tolist()
    res = np.where(ok, np.linalg.norm(g.project(out[3]) - px, axis=-1), np.nan)
    pairs = np.array(LEFT_RIGHT_PAIRS)
    mirror = np.arange(13)
    mirror[pairs[:, 0]], mirror[pairs[:, 1]] = pairs[:, 1], pairs[:, 0]
    crossed = ok & (np.linalg.norm(px - tp[:, :, mirror], axis=-1) < np.linalg.norm(px - tp, axis=-1))
    crossed &= np.isfinite(px[:, :, mirror]).all(-1)
    rows["uncrossed"] = fit(np.where(crossed[..., None], px[:, :, mirror], px))[0]
    rows["trimmed"] = fit(px, m=ok & ~(res > 20.0))[0]
    off = np.where(ok[..., None], px - tp, np.nan)
    bias = np.nanmedian(off, axis=1, keepdims=True)
    noise = off - bias
    rows["bias"] = fit(tp + bias)[0]
    rows["noise"] = fit(tp + noise)[0]
    sig = np.sqrt(np.nanmean(noise ** 2, axis=(1, 2, 3)))
    rows["iid"] = fit(tp + rng.normal(0.0, 1.0, tp.shape) * sig[:, None, None, None])[0]
    lag = np.nanmean(noise[:, 1:] * noise[:, :-1], axis=(1, 2, 3)) / np.nanmean(noise ** 2, axis=(1, 2, 3))
    return {"clip": clip, "rotation_deg": rows, "spread_deg": spread,
            "crossed_share": crossed[..., 1:].mean(axis=(1, 2)).tolist(), "trimmed_share": float(np.mean(res[ok] > 20.0)),
            "bias_rms_px": np.sqrt(np.nanmean(bias ** 2, axis=(1, 2, 3))).tolist(), "noise_rms_px": sig.tolist(),
            "noise_lag1": lag.tolist(), "error_rms_px": total, "in_3d_rms_px": consistent,
            "not_in_3d_rms_px": inconsistent}


def format_why(d: dict) -> str:
    f = lambda xs, n=2: ", ".join(f"{x:.{n}f}" for x in xs)  # noqa: E731
    lines = [f"{d['clip']}: rotation deg from the true cameras: " +
             "; ".join(f"{k} {f(v)}" for k, v in d["rotation_deg"].items()),
             f"{d['clip']}: spread {f(d['spread_deg'])} deg; crossed after the fix {f(d['crossed_share'], 3)}; "
             f"trimmed {d['trimmed_share']:.3f}; bias rms {f(d['bias_rms_px'], 1)} px, noise rms "
             f"{f(d['noise_rms_px'], 1)} px, lag-1 correlation {f(d['noise_lag1'])}",
             f"{d['clip']}: MediaPipe's error rms {f(d['error_rms_px'], 1)} px per camera, of it one 3D point's "
             f"{f(d['in_3d_rms_px'], 1)}, no 3D point's {f(d['not_in_3d_rms_px'], 1)}"]
    return "\n".join(lines)


def render_calib(root) -> list[dict]:
    """Calibration from the person on each render (the synchronous landmarks), all four cameras
    together and every pair, focal lengths searched (the tool's default), scale from the true
    baseline of the first two and from --height 1.70; against calib.yaml."""
    from bench.renders import CAMERAS as RCAMS
    from motion.capture.self_calibration import FOCAL_SEARCH_FOV_DEG

    rows = []
    for clip in ("walk", "dance"):
        for names in [RCAMS] + list(itertools.combinations(RCAMS, 2)):
            truth, lpx, lconf, sizes, kw = render_take(clip, root, names)
            prior = [focal_from_fov(DEFAULT_FOV_DEG, *sz) for sz in sizes]
            row = {"clip": clip, "cameras": list(names)}
            for key, scale in (("baseline", {"baseline_m": truth.baseline(0, 1)}), ("height", {"height_m": 1.70})):
                t0 = time.perf_counter()
                try:
                    res = calibrate_from_person(lpx, lconf, sizes, list(names), prior, focal_search=FOCAL_SEARCH_FOV_DEG,
                                                **scale, **kw)
                except CalibrationError as exc:
                    row[key] = {"refused": str(exc)}
                    continue
                row[key] = {**calib_against_truth(truth, res.group), "reprojection_px": res.reprojection_px.tolist(),
                            "stretch": res.bone_stretch, "focal_note": res.focal_note,
                            "s": time.perf_counter() - t0}
            print(f"calib {clip} {'+'.join(names)}: {row['baseline']}", flush=True)
            rows.append(row)
    return rows


def format_render_section(sync_rows_: list[dict], tool_rows: list[dict], meta: dict, calib_rows=()) -> str:
    from motion.capture.sync import CANDIDATE_DEPTH, CANDIDATE_RATIO, OVERLAP_MARGIN

    L = [f"## {RENDER_SECTION}", "",
         f"`python bench/no_equipment.py --parts renders` — {meta['date']}, {meta['machine']}, {meta['load']} "
         "(other work shares the 2 cores). Against the truth of ../shared/data/render (unsync/offsets.json: "
         "cam1 0, cam2 7, cam3 3, cam4 12 frames late). The sync settings (motion.capture.sync: CANDIDATE_DEPTH "
         f"{CANDIDATE_DEPTH:g}, CANDIDATE_RATIO {CANDIDATE_RATIO:g}, OVERLAP_MARGIN {OVERLAP_MARGIN:g}) were chosen "
         "on the **walk**; the **dance** is held out.", "",
         "### Sync from motion, the precomputed landmarks", "",
         "Each camera's MediaPipe landmarks (mediapipe/camK.npy) from its unsync cut (frame offset on); a 15 fps "
         "camera keeps every other frame, a 60 fps one shows every frame twice (scored against its frames' first "
         "showing). Errors in frames of 1/30 s, the estimate minus the truth: "
         "the four cameras' offsets as tools.sync takes them (motion.capture.sync.offsets_of_take: each camera "
         "from its pair with cam1 when that is confident, else through the others; here always the pair) and "
         "each camera with cam1 alone (estimate_offset); the other pairs refined from the offsets so implied, "
         "their largest disagreement with them (a check). Target ±0.25 frame.", "",
         "| clip | set | cameras | offsets_of_take: cam2, cam3, cam4 | with cam1 alone | within ±0.25 | "
         "other offsets said (periodic) | largest pair disagreement (frames) | s |",
         "|---|---|---|---|---|---|---|---|---|"]
    for row in sync_rows_:
        j, a = list(row["joint"].values()), list(row["alone"].values())
        ok = sum(abs(x) <= 0.25 for x in j)
        amb = ", ".join(f"{c} {n}" for c, n in row["ambiguous"].items()) or "none"
        L.append(f"| {row['clip']} | {'tuning' if row['clip'] == 'walk' else 'held out'} | {row['variant']} | "
                 f"{', '.join(f'{x:+.2f}' for x in j)} | {', '.join(f'{x:+.2f}' for x in a)} | {ok}/{len(j)} | {amb} | "
                 f"{_f(row['residual_max'], 2)} | {row['s']:.1f} |")
    allj = np.array([x for row in sync_rows_ for x in row["joint"].values()])
    alla = np.array([x for row in sync_rows_ for x in row["alone"].values()])
    L += ["", f"offsets_of_take: {int((np.abs(allj) <= 0.25).sum())} of {len(allj)} within ±0.25 frame, the largest "
              f"{np.nanmax(np.abs(allj)):.2f}; each with cam1 alone: {int((np.abs(alla) <= 0.25).sum())} of {len(alla)}, "
              f"the largest {np.nanmax(np.abs(alla)):.2f}. The pairs' disagreements of 0.6-1.3 frames are pairs with a "
              "60 fps camera of repeated frames.", ""]
    if tool_rows:
        L += ["### tools.sync on the unsync videos", "",
              "`python -m tools.sync --video cam1=unsync/cam1.mp4 ... --video cam4=unsync/cam4.mp4` (MediaPipe on every "
              "frame of the cut videos): errors in frames, the confidence.", "",
              "| clip | cam2 | cam3 | cam4 | wall s |", "|---|---|---|---|---|"]
        for row in tool_rows:
            if "refused" in row:
                L.append(f"| {row['clip']} | refused: {' '.join(row['refused'])} ||| {row['s']:.0f} |")
                continue
            L.append(f"| {row['clip']} | " + " | ".join(f"{row['errors'][c]:+.2f} ({row['confidence'][c]:.2f})"
                                                        for c in ("cam2", "cam3", "cam4")) + f" | {row['s']:.0f} |")
        L.append("")
    if calib_rows:
        L += ["### Calibration from the person (motion.capture.self_calibration, tools.calibrate person)", "",
              "The synchronous landmarks (mediapipe/camK.npy), the focal lengths searched (no --fov, no --focal-px: "
              "the tool's default), against calib.yaml: every camera against the first. `--baseline`: the true "
              "distance of the first two cameras; `--height 1.70`: the person's stated height, the first two "
              "cameras' distance's error. Targets: rotation ≤ 0.5°, focal within 2 %, baseline direction ≤ 1°, "
              "scale within 2 %.", "",
              "| clip | cameras | rotation ° | baseline direction ° | focal % | reprojection px | bones stretch | "
              "`--height` scale % | s |", "|---|---|---|---|---|---|---|---|---|"]
        for row in calib_rows:
            b, h = row["baseline"], row["height"]
            cams = " + ".join(row["cameras"])
            if "refused" in b:
                L.append(f"| {row['clip']} | {cams} | refused: {b['refused']} |||||||")
                continue
            hs = "refused" if "refused" in h else f"{100 * h['scale'][0]:+.1f}"
            L.append(f"| {row['clip']} | {cams} | {', '.join(_f(x, 2) for x in b['rotation_deg'])} | "
                     f"{', '.join(_f(x, 2) for x in b['baseline_dir_deg'])} | "
                     f"{', '.join(f'{100 * x:+.1f}' for x in b['focal'])} | "
                     f"{', '.join(_f(x) for x in b['reprojection_px'])} | {100 * b['stretch']:.1f} % | {hs} | {b['s']:.0f} |")
        L.append("")
    L += ["### What it says", "", *RENDER_FINDINGS, ""]
    return "\n".join(L)


RENDER_FINDINGS = (
    "- Sync within ±0.25 frame for every camera: met on 23 of the 24 cameras of the table (the miss, 0.29 frame, "
    "is a 60 fps camera of repeated frames) and by tools.sync on both renders' unsync videos (within 0.05 frame); "
    "the walk's stride said as fitting nearly as well for every camera, and decided by the frames paired.",
    "- Why `tools.sync` refused the walk before (confidence 0.00): each lag was fitted its own epipolar geometry "
    "and the best one taken, but a person walking a circle a stride (about 1.0 s) later is the same picture "
    "seen by a camera turned about the circle's centre, so the stride's lags fit their own geometry as well "
    "as the true one or better (cam1 + cam4: 1.1 px at 30 frames off against 1.8 px at the truth, with fewer "
    "frames): the old search took 53 frames for cam2, and its confidence, the best against the best elsewhere, "
    "was 0. No statistic of the keypoints tells these apart: the equivalence is exact for any number of "
    "cameras (each camera's wrong stride is a turned camera), so the whole take's geometry cannot either. "
    "The search now keeps every lag that fits nearly as well (the local minima of the own-geometry cost at "
    "least CANDIDATE_DEPTH as deep as the best and within CANDIDATE_RATIO of its cost, one per 0.15 s), says "
    "them (`the motion repeats: ... fit nearly as well`, SyncEstimate.alternatives_s), and takes the best fit "
    "unless another pairs more than OVERLAP_MARGIN times its frames (then that one: the cameras started and "
    "stopped closer together). That is a prior, not a measurement: cameras started more than half a stride "
    "apart *and* stopped as far apart would be taken a stride off, and the tool says that it may be so. "
    "Measured (tests/test_sync_renders.py): the walk with cam3 also stopping 30 frames early takes cam3 "
    "−29.99 frames off (the truth among the offsets said); 10 frames early, +0.07; the dance either way, "
    "within 0.05.",
    "- Sub-frame: the fine grid of linearly interpolated offsets drew the minimum toward half frames (the "
    "average of two frames' keypoints has half the noise's variance there): errors up to 0.5 frame. Moving the "
    "other camera's nearest frame along its keypoints' velocity to the target time, stepping the offset by least "
    "squares and refitting F after each step was tried next: F absorbs part of a time shift and the offset stays near its start "
    "(0.5 frame off from a start 0.9 off). Now the offset and F are adjusted together (least_squares on the "
    "Sampson residuals of keypoints moved along their velocity to the target times, no two frames averaged): "
    "0.04 from the same start on the walk. Averaging all pairs by least squares was tried and dropped: the "
    "dance's pairs with the back view (cam3) come out a frame off each (the detector's left/right swaps) and "
    "pulled cam3 0.7 frame off where its pair with cam1 is within 0.2; the other pairs are a check.",
    "- The 60 fps cameras made by repeating frames have no single true offset: each frame is shown for two "
    "periods, and the second showing is 1/60 s late; the figure is against the first showing (a 30 fps "
    "camera's frames pair with those), and the misses are of these cameras: the velocity model of "
    "refine_subframe takes a staircase for a motion. The 15/60 fps tracks are subsampled or repeated "
    "landmarks of the 30 fps detection, not a detection of 15/60 fps videos.",
    "- Why `tools.calibrate person` stopped at \"cam3: its keypoints fit no one pose against cam1 + cam2\" on "
    "the walk: the focal lengths started at the 65° default (502 px for 640 px) against the true 595-680 px "
    "(19-26 % off); cam3's PnP at that focal kept 517 of 1,226 points within 15 px (the refusal needs half); at "
    "the true focal 1,108. Now, without `--fov`/`--focal-px`, the focal lengths are searched: for each field of "
    "view of FOCAL_SEARCH_FOV_DEG the first poses and a short bundle adjustment with the focal lengths free "
    "(a wide prior), the least cost's focal lengths the start of the full adjustment (focal refined). Further "
    "cameras' PnP takes the midpoints of the left/right pairs (the dance's back view cam3 swaps left and right "
    "in 11-32 % of the frames: 42 % of its keypoints fitted a pose at its true focal).",
    "- The walk, all four together (tuning): relative rotation 0.53-0.95° (target ≤ 0.5°: **missed**), focal "
    "+5.2, +2.3, −2.1, −0.7 % (within 2 %: **missed** on cam1 and cam2), baseline direction 0.29-1.55° (≤ 1°: "
    "**missed** on cam2 and cam4), `--baseline` scale within 0.9 % (met), `--height 1.70` +16-17 % (**missed**: "
    "the height rule takes the ears' midpoint above the planted ankles as 0.89 of the stature; this character's "
    "is 1.316 m, 0.774 of its 1.70 m, whose top is the hair buns'). Converged (300 evaluations give the same); "
    "what is left: the principal points, taken at the image centre, are 2-4 px off it in calib.yaml (on "
    "purpose), which a rotation of about px / f absorbs (with the keypoints moved by the true offsets, cam2's "
    "rotation 0.73 → 0.50°, the others moved 0.12° or less), and the detector's own offsets between views. Pairs alone "
    "are worse (rotation 1.1-4.7°, focal up to 32 % off on cam2 + cam4, which face each other across the "
    "ring): two views of a walk see the focal and the depth together; four views of it pin it.",
    "- The dance (held out), a person in place 3.4-3.8 m away through a long lens: the focal is not determined "
    "(the adjustment runs to 35,000 px) and the calibration is refused with what to give (`--fov`/`--focal-px`); "
    "a pair whose person's distance from the first camera varies less than FOCAL_DEPTH_RATIO (1.3) keeps the "
    "given focal and says so (chosen on the walk, 1.6-1.9, and the demo's bowing, 1.15, where the search ran "
    "56 % long and the rotation 19° off); pairs with the back view are refused for bones stretching 6-10 %.",
    "- Not done: the floor from the planted feet inside the adjustment (the world is placed after it), the "
    "whole-body pipeline with the person's calibration against the truth's (the 1.2× target), the demo's four "
    "cameras calibrated together.",
)


def _relative(group):
    a, b = group.cameras[:2]
    return b.R @ a.R.T, a.R @ (b.centre() - a.centre())


def _angle(u, w) -> float:
    return float(np.degrees(np.arccos(np.clip(u @ w / np.linalg.norm(u) / np.linalg.norm(w), -1, 1))))


def _rotation_deg(Ra, Rb) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1))))


def stature_from_reference(ref_points) -> float:
    """The person's stature by HEAD_ABOVE_ANKLES_OF_STATURE from the lab reference (world +Y up)."""
    head, ok = ref_points[:, 0], np.isfinite(ref_points[:, 0]).all(axis=1)
    ankles = np.nanpercentile(ref_points[:, [3, 4], 1], 2)
    return (estimate_actor_head_height(np.where(ok[:, None], head, 0.0), ok) - ankles) / HEAD_ABOVE_ANKLES_OF_STATURE


def calibrate_pair(tracks, names, focal=None, **scale):
    px, conf, kpx, kconf = stack_tracks([tracks[n] for n in names], KEYPOINT_NAMES)
    lpx, lconf = limb_points(px, conf, kpx, kconf)
    sizes = [tracks[n].image_size for n in names]
    focal = [focal_from_fov(DEFAULT_FOV_DEG, *s) for s in sizes] if focal is None else focal
    return calibrate_from_person(lpx, lconf, sizes, list(names), focal,
                                 effectors_px=px, effectors_conf=conf, keypoints_px=kpx, keypoints_conf=kconf, **scale)


def to_lab(points, person_group, lab_group):
    """Points of the person's world into the lab's through the first camera (its pose in each)."""
    p, q = person_group.cameras[0], lab_group.cameras[0]
    return ((points @ p.R.T + p.t) - q.t) @ q.R


def demo_tracks(demo: Path, cache: Path | None):
    """(the lab cameras, {camera: PoseTrack}, detection seconds); `cache` (.npz) keeps the detections
    for the next run (bench parts run as separate processes share one detection)."""
    from bench.video import demo_cameras

    if cache is not None and cache.is_file():
        d = np.load(cache)
        tracks = {n: PoseTrack(*(d[f"{n}:{f}"] for f in _FIELDS), tuple(int(v) for v in d[f"{n}:size"]))
                  for n in CAMERAS}
        return demo_cameras(demo)[0], tracks, float(d["detect_s"])
    lab, _, tracks, detect_s = load_demo(demo)
    if cache is not None:
        np.savez(cache, detect_s=detect_s, **{f"{n}:{f}": getattr(t, f) for n, t in tracks.items() for f in _FIELDS},
                 **{f"{n}:size": np.array(t.image_size) for n, t in tracks.items()})
    return lab, tracks, detect_s


def bench(demo: Path, work: Path, parts=("sync", "calib", "graph"), graph_pairs=None, cache: Path | None = None,
          progress=None, lab_focal: bool = False) -> dict:
    lab, tracks, detect_s = demo_tracks(demo, cache)
    st = stacked(tracks, CAMERAS)
    ref = triangulate(lab, st, fix=True)
    stature = stature_from_reference(ref.points)
    out = {"detect_s": detect_s, "stature": stature, "sync": sync_rows(tracks) if "sync" in parts else [],
           "calib": []}
    graph = "graph" in parts
    lab_file = work / "lab.yaml"
    lab.save(lab_file)
    pairs = list(itertools.combinations(CAMERAS, 2))
    # The tuning pairs first: a run stopped early still has them.
    pairs = [p for p in pairs if p in TUNING] + [p for p in pairs if p not in TUNING]
    if graph_pairs is not None and lab_focal:
        pairs = [p for p in pairs if p in graph_pairs]
    for names in pairs if "calib" in parts else ():
        pair_lab = lab.subset(names)
        base = float(np.linalg.norm(pair_lab.cameras[0].centre() - pair_lab.cameras[1].centre()))
        focal = pair_lab.focal_lengths().tolist() if lab_focal else None
        row = {"pair": names, "baseline": base, "lab_focal": lab_focal}
        t0 = time.perf_counter()
        try:
            res = calibrate_pair(tracks, names, focal, baseline_m=base)
        except CalibrationError as exc:
            row["refused"] = str(exc)
            out["calib"].append(row)
            print(f"calib {names}: refused: {exc}", flush=True)
            continue
        row["s"] = time.perf_counter() - t0
        R_lab, b_lab = _relative(pair_lab)
        R_est, b_est = _relative(res.group)
        row.update(rotation_deg=_rotation_deg(R_lab, R_est), baseline_dir_deg=_angle(b_lab, b_est),
                   focal=(res.group.focal_lengths() / pair_lab.focal_lengths() - 1).tolist(),
                   reprojection_px=res.reprojection_px.tolist(), stretch=res.bone_stretch,
                   parallax_deg=res.parallax_deg)
        try:
            hres = calibrate_pair(tracks, names, focal, height_m=stature)
            hb = np.linalg.norm(hres.group.cameras[0].centre() - hres.group.cameras[1].centre())
            row["height_scale"] = float(hb / base - 1)
        except CalibrationError as exc:
            row["height_refused"] = str(exc)
        print(f"calib {names}: rotation {row['rotation_deg']:.2f} deg, baseline direction "
              f"{row['baseline_dir_deg']:.2f} deg, focal {np.round(np.array(row['focal']) * 100, 1)} %, "
              f"height scale {row.get('height_scale', float('nan')) * 100:+.1f} %", flush=True)
        if graph and (graph_pairs is None or names in graph_pairs):
            own = work / f"person_{names[0]}_{names[1]}.yaml"
            res.group.save(own)
            runs = {}
            for key, calib in (("person", own),) + ((("lab", lab_file),) if not lab_focal else ()):
                d = work / key
                d.mkdir(exist_ok=True)
                try:
                    _, full, summary, _, _ = run_video_graph(demo, calib, names, d, len(ref.points))
                except (RuntimeError, subprocess.TimeoutExpired) as exc:
                    print(f"graph {key} {names}: {exc}", file=sys.stderr)
                    continue
                if key == "person":
                    full = to_lab(full, res.group, pair_lab)
                med, p95, _ = distances_mm(full, ref.points)
                runs[key] = {"median": med.tolist(), "p95": p95.tolist(),
                             "all5": float(np.isfinite(full).all(-1).all(-1).mean())}
            row["graph"] = runs
            if "lab" in runs and "person" in runs:
                print(f"graph {names}: person medians {np.round(runs['person']['median'])} mm, lab "
                      f"{np.round(runs['lab']['median'])} mm", flush=True)
        out["calib"].append(row)
        if progress:
            progress(out)
    return out


def _f(x, d=1):
    return "—" if x is None or not np.isfinite(x) else f"{x:.{d}f}"


# What the tables say, and what was tried by hand on 2026-12-21 (the figures of those trials are
# the ones said; the tables above are this script's).
FINDINGS = (
    "- Sync within ±1 frame on every pair and k: **missed**. Where the pairing is found it is within 1-2 frames "
    "(sub-frame from the fixed epipolar geometry); cam03 + cam04 reads about −2.6 frames at every k, "
    "consistent with itself (see the uncut column) — the demo's cam03 is likely 2-3 frames off the others: "
    "the lab calibration reprojects the other three cameras' triangulation into cam03 best with cam03 3 frames "
    "later (29 px median against 35 px at 0), into the others best within ±2 frames. The gross misses "
    "(cam01 + cam02 at k = −60 and +36, most of cam02 + cam03) are short overlaps (40-64 of 100 frames) or "
    "cameras that face each other seeing the back (cam02 + cam03): another lag's own epipolar fit is as good, "
    "and their confidence is low (median 0.13 against 0.49; tools.sync refuses below 0.1). The "
    "cross-correlation of keypoint speeds (Pose2Sim's way) was tried first: on the demo cam02's speeds "
    "correlated with no other camera's at the true lag (r ≤ 0.3 per keypoint), and it found cam02 "
    "43 frames off; it was dropped.",
    "- Calibration from the person: relative rotation ≤ 2°: **missed** by 0.03-0.3° on the tuning pairs (2.03°, "
    "2.24°); held out, met on cam02 + cam03 (0.86°) and missed by 2.1-3.2° on the other three (4.05-5.20°); "
    "the baseline's direction within 0.65-2.4°. Focal within 5 %: **missed**, "
    "10 % (the default 65° against the demo's 59.5°): the focal is not estimated by default. Refined (with a "
    "prior, `--refine-focal`) it drifted long on the tuning pairs (cam03 + cam04 1507 → 2007-2077 px, the "
    "truth 1680, the rotation 1.9 → 8.0° off; left free, 2790 px): two views of one person bowing in place "
    "see the focal and the depth together, and the detector's keypoints, 5-15 px apart between the views "
    "(the lab calibration itself reprojects them at 8-17 px), pull it long. On the synthetic walk (2 px "
    "noise) it is refined from 10 % short to within 6 % and the rotation to < 1° (tests).",
    "- The video graph with the person's calibration: medians within 1.3× of the lab calibration's: "
    "**missed** by far (the worst effector 4.3-11×; medians 62-219 mm against 15-80 mm). The focal's 10 % is "
    "much of it where the pose is right: with the lab's focal given, cam03 + cam04's medians come to "
    "43-63 mm (the lab calibration's 18-27 mm), though only 20 % of its frames keep all five effectors; "
    "cam01 + cam02 gets worse with the true focal (rotation 4.7°): the relative pose from 100 frames of "
    "one person bowing in place is not stable to a degree or two, and a degree is 5-7 cm at the person.",
    "- `--height` scale within 3 %: met on cam01 + cam02 (+1.5 %), **missed** on the other five (−5.1 to "
    "−9.1 %) and with the lab's focal (+5.2 %, +19.4 %): the upright head height above the ankles of a "
    "person who bows through most of the take is poorly seen, and the focal error distorts it.",
    "- Refusals (tests/test_no_equipment.py): no person, a person seen by one camera only, a person standing "
    "still (sync and calibration), no parallax (cameras 5 cm apart looking the same way), different scenes "
    "(the demo's cam01 with cam02 played backwards: 39 % of the keypoints fit an essential matrix but the "
    "bones stretch 44 % from frame to frame, against 2-3 % on the real pairs; refused above 5 %).",
)


def format_section(r: dict, meta: dict) -> str:
    def held(pair):
        return "tuning" if tuple(pair) in TUNING else "held out"

    L = [f"## {SECTION}", "",
         f"`python bench/no_equipment.py` — {meta['date']}, {meta['machine']}, {meta['load']} (other work shares the 2 cores). The Pose2Sim demo "
         "(four hardware-synchronised 60 fps cameras, 100 frames), MediaPipe keypoints of every camera "
         "(motion.capture.pose.detect_video, default detector). Settings chosen on cam01 + cam02 and cam03 + cam04 (\"tuning\"); the other "
         "four pairs are held out.", "",
         "### Sync from motion (motion.capture.sync, tools.sync)", "",
         "The second camera's track cut by k frames at its start (k < 0: the first's); the error is the recovered "
         "offset minus the truth (−k frames), in frames of 1/60 s; the confidence after it. k = 0 is the uncut pair: "
         "its own estimate is the cameras' offset if they are not quite synchronised.", "",
         "| pair | set | " + " | ".join(f"k={k:+d}" for k in KS) + " | within ±1 frame | ±1 frame of the uncut |",
         "|---|---|" + "---|" * len(KS) + "---|---|"]
    by_pair = {}
    for row in r["sync"]:
        by_pair.setdefault(tuple(row["pair"]), []).append(row)
    for pair, rows in by_pair.items():
        cells = [f"{_f(x['error'], 1)} ({x['confidence']:.2f})" for x in rows]
        ok = sum(abs(x["error"]) <= TARGET_SYNC_FRAMES for x in rows if np.isfinite(x["error"]))
        e0 = next((x["error"] for x in rows if x["k"] == 0), np.nan)
        same = sum(abs(x["error"] - e0) <= TARGET_SYNC_FRAMES for x in rows if np.isfinite(x["error"]))
        L.append(f"| {pair[0]} + {pair[1]} | {held(pair)} | " + " | ".join(cells) + f" | {ok}/{len(rows)} | "
                 f"{same}/{len(rows)} |")
    errs = np.array([x["error"] for x in r["sync"]])
    conf = np.array([x["confidence"] for x in r["sync"]])
    wrong = ~(np.abs(errs) <= 3)
    L += ["", f"Within ±1 frame: {int((np.abs(errs) <= 1).sum())} of {len(errs)}; within ±3 frames: "
              f"{int((np.abs(errs) <= 3).sum())}. Confidence of the estimates off by more than 3 frames: median "
              f"{_f(np.median(conf[wrong]) if wrong.any() else np.nan, 2)}; of the others: "
              f"{_f(np.median(conf[~wrong]) if (~wrong).any() else np.nan, 2)}. Seconds per estimate (±2 s searched): "
              f"median {np.median([x['s'] for x in r['sync']]):.1f}.", "",
          "### Calibration from the person (motion.capture.self_calibration, tools.calibrate person)", "",
          f"`--baseline` from the lab calibration, the default {DEFAULT_FOV_DEG:g}° field of view (focal not refined); "
          "against the lab calibration. Height: `--height` "
          f"{r['stature']:.3f} m (the stature the four lab cameras give by the same rule), the baseline's error.", "",
          "| pair | set | rotation ° | baseline direction ° | focal % | reprojection px | bones stretch | "
          "`--height` scale % | graph medians, person (mm) | graph medians, lab (mm) | ratio (max) |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    given = [row for row in r["calib"] if row.get("lab_focal")]
    for row in (row for row in r["calib"] if not row.get("lab_focal")):
        pair = tuple(row["pair"])
        if "refused" in row:
            L.append(f"| {pair[0]} + {pair[1]} | {held(pair)} | refused: {row['refused']} |||||||||")
            continue
        g = row.get("graph", {})
        pm = g.get("person", {}).get("median")
        lm = g.get("lab", {}).get("median")
        ratio = (max(p / l for p, l in zip(pm, lm) if np.isfinite(p) and np.isfinite(l) and l > 0)
                 if pm and lm else float("nan"))
        L.append(f"| {pair[0]} + {pair[1]} | {held(pair)} | {_f(row['rotation_deg'], 2)} | {_f(row['baseline_dir_deg'], 2)} | "
                 f"{', '.join(f'{100 * f:+.1f}' for f in row['focal'])} | "
                 f"{', '.join(_f(e) for e in row['reprojection_px'])} | {100 * row['stretch']:.1f} % | "
                 f"{_f(100 * row.get('height_scale', np.nan), 1)} | "
                 f"{' / '.join(_f(m, 0) for m in pm) if pm else '—'} | {' / '.join(_f(m, 0) for m in lm) if lm else '—'} | "
                 f"{_f(ratio, 2)} |")
    done = {tuple(row["pair"]) for row in r["calib"] if not row.get("lab_focal")}
    for pair in itertools.combinations(CAMERAS, 2):
        if pair not in done:
            L.append(f"| {pair[0]} + {pair[1]} | {held(pair)} | not run (the run was stopped for time) |||||||||")
    L += ["", "Graph medians per effector (" + ", ".join(EFFECTORS) + ") after the pipeline against the four lab "
          "cameras' triangulation; the person's world put into the lab's by the first camera's pose.", ""]
    if given:
        L += ["What the focal's error costs: the same with the lab's focal lengths given (`--focal-px`):", "",
              "| pair | rotation ° | baseline direction ° | reprojection px | `--height` scale % | graph medians, person (mm) |",
              "|---|---|---|---|---|---|"]
        for row in given:
            pair, pm = tuple(row["pair"]), row.get("graph", {}).get("person", {}).get("median")
            if "refused" in row:
                L.append(f"| {pair[0]} + {pair[1]} | refused: {row['refused']} |||||")
                continue
            L.append(f"| {pair[0]} + {pair[1]} | {_f(row['rotation_deg'], 2)} | {_f(row['baseline_dir_deg'], 2)} | "
                     f"{', '.join(_f(e) for e in row['reprojection_px'])} | {_f(100 * row.get('height_scale', np.nan), 1)} | "
                     f"{' / '.join(_f(m, 0) for m in pm) if pm else '—'} |")
        L.append("")
    L += ["### Targets", "", *FINDINGS, ""]
    return "\n".join(L)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help="write the section of bench/RESULTS.md")
    ap.add_argument("--demo", default=str(DEMO))
    ap.add_argument("--work", help="keep the runs' files here (default: a temporary folder)")
    ap.add_argument("--parts", default="sync,calib,graph", help="which parts to run (comma-separated)")
    ap.add_argument("--graph-pairs", dest="graph_pairs", help="the pairs the graph runs on, e.g. cam01+cam02 "
                                                                "(default: every pair)")
    ap.add_argument("--tracks", help="an .npz keeping the demo's detections between runs")
    ap.add_argument("--json", help="write the figures to this JSON file too")
    ap.add_argument("--lab-focal", action="store_true", dest="lab_focal",
                    help="calibrate with the lab's focal lengths given (--focal-px), the graph with the person's "
                         "calibration only: what the focal's error costs")
    ap.add_argument("--report", nargs="+", help="only format (and --write) the section from these JSON files")
    ap.add_argument("--render", default=None, help="the renders' folder (default ../shared/data/render)")
    ap.add_argument("--clips", default="walk", help="--parts adjust: the renders' clips (comma-separated)")
    ap.add_argument("--four", action="store_true", help="--parts adjust: the four cameras only (default: and every pair)")
    ap.add_argument("--true-focal", action="store_true", dest="true_focal",
                    help="--parts adjust: the true focal lengths given (default: searched)")
    ap.add_argument("--heels-toes", action="store_true", dest="heels_toes",
                    help="--parts adjust: the heels and toes reprojected too (extra_keypoints=HEELS_AND_TOES)")
    ap.add_argument("--floor-term", action="store_true", dest="floor_term", help="--parts adjust: the floor term on")
    ap.add_argument("--f-scale-px", type=float, dest="f_scale_px", help="--parts adjust: the robust loss's scale (px)")
    ap.add_argument("--principal-sigma-px", type=float, dest="principal_sigma_px",
                    help="--parts adjust: the principal points adjusted about the image centre with this prior (px)")
    ap.add_argument("--same-cameras", action="store_true", dest="same_cameras",
                    help="--parts adjust: one focal shared by the cameras of one image size (same_cameras)")
    a = ap.parse_args(argv)
    if a.parts.strip() == "why":
        from bench.renders import RENDER

        for clip in a.clips.split(","):
            print(format_why(why_from_truth(Path(a.render) if a.render else RENDER, clip)), flush=True)
        return 0
    if a.parts.strip() == "adjust":
        from bench.renders import CAMERAS as RCAMS, RENDER
        from motion.capture.self_calibration import HEELS_AND_TOES

        adjust = {"floor_term": a.floor_term, "extra_keypoints": HEELS_AND_TOES if a.heels_toes else (),
                  "same_cameras": a.same_cameras}
        if a.f_scale_px is not None:
            adjust["f_scale_px"] = a.f_scale_px
        if a.principal_sigma_px is not None:
            adjust["principal_sigma_px"] = a.principal_sigma_px
        adjust_settings(Path(a.render) if a.render else RENDER, a.clips.split(","), [RCAMS] if a.four else None,
                        a.true_focal, **adjust)
        return 0
    if a.parts.strip() in ("renders", "renders-lib"):
        from bench.renders import RENDER

        if a.report:        # the section again from a run's --json
            d = json.loads(Path(a.report[0]).read_text())
            results.print_and_write(RENDER_SECTION, format_render_section(d["sync"], d["tool"], d["meta"], d["calib"]),
                                    a.write)
            return 0
        root = Path(a.render) if a.render else RENDER
        if not (root / "walk" / "mediapipe").is_dir():
            print(f"bench/no_equipment.py: the renders are not at {root}", file=sys.stderr)
            return 2
        load0 = os.getloadavg()[0]
        rows = render_sync(root)
        calib = render_calib(root)
        tool = render_tool(root) if a.parts.strip() == "renders" else []
        meta = {"date": datetime.datetime.now().strftime("%Y-%m-%d %H:%M"), "machine": machine(),
                "load": f"load {load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end"}
        if a.json:
            Path(a.json).write_text(json.dumps({"sync": rows, "tool": tool, "calib": calib, "meta": meta}, default=float))
        results.print_and_write(RENDER_SECTION, format_render_section(rows, tool, meta, calib), a.write)
        return 0
    demo = Path(a.demo)
    if demo_missing(demo, "bench/no_equipment.py"):
        return 2
    load0 = os.getloadavg()[0]
    if a.report:
        # Parts run as separate processes: merged (each keeps its own load figures).
        docs = [json.loads(Path(p).read_text()) for p in a.report]
        r = {"detect_s": docs[0]["detect_s"], "stature": docs[0]["stature"],
             "sync": [x for d in docs for x in d["sync"]], "calib": [x for d in docs for x in d["calib"]]}
        meta = {"date": docs[0]["meta"]["date"], "machine": machine(),
                "load": "; ".join(f"{'+'.join(d['meta']['parts'])}: {d['meta']['load']}" for d in docs)}
    else:
        pairs = None if not a.graph_pairs else [tuple(p.split("+")) for p in a.graph_pairs.split(",")]
        parts = tuple(p.strip() for p in a.parts.split(","))
        with tempfile.TemporaryDirectory() as tmp:
            work = Path(a.work) if a.work else Path(tmp)
            work.mkdir(parents=True, exist_ok=True)
            def save(r):
                meta = {"date": datetime.datetime.now().strftime("%Y-%m-%d %H:%M"), "machine": machine(),
                        "parts": parts, "load": f"load {load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end"}
                if a.json:
                    Path(a.json).write_text(json.dumps({**r, "meta": meta}, default=float))
                return meta
            r = bench(demo, work, parts, pairs, Path(a.tracks) if a.tracks else None, save, a.lab_focal)
        meta = save(r)
    text = format_section(r, meta)
    results.print_and_write(SECTION, text, a.write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
