"""Benchmark: the whole-body video graph with the cameras calibrated from the person, against the truth (issue #29).

For each render of ../shared/data/render (walk: tuning; dance: held out):

1. the four cameras calibrated together from the person: `python -m tools.calibrate person` on the
   four synchronous videos with `--height 1.70` (the person's stated height) and nothing else, as a
   user runs it (MediaPipe on every frame, the focal lengths searched). The dance's long lenses and a
   person in place do not determine the focal lengths and the tool refuses it (it says why); there the
   library (motion.capture.self_calibration.calibrate_from_person, the tool's call) is given the true
   focal lengths, as `--focal-px CAM=PX` gives them; --height is refused there too (the dancer is never
   upright: self_calibration.posture), so the scale comes from --baseline (the true cam1-cam2 distance),
   as the refusal asks;
2. graphs/video.yaml on every pair and all four cameras, first as a user runs it with the true
   calibration (bench.truth.run_pair: the detectors live, every stage logged), then its stages alone
   fed the logged detections (bench.truth.run_stages: the detector not run again) once with the true
   calibration and once with the person's, both scored by bench.truth.score_run (the character's
   joints after each point's constant offset in the body's frame, the twelve joints pooled);
3. the person's calibration has a world of its own (its floor from the planted feet, +Z the
   direction of travel, the origin under the planted feet's mean, the scale from --height): it is put
   into the truth's by a transform fitted over the take, from the run's triangulate keypoints to the
   truth's points (every frame, the 13 points, least squares; points more than 3x the median
   residual left out and the fit redone), applied to every stage's points and the character alike:
   a *similarity* (rotation, translation, scale: the figures are of the calibration's shape, its
   rotations and focal lengths) and a *rigid* one (the scale kept as --height made it: what a user
   who measures in metres gets). The fit is on the triangulation, not the output, so the stages after it
   are scored as they are; the same fit on the true calibration's run is reported as a check of what
   the fit alone gains.

    python bench/no_equipment_graph.py --work DIR [--clips walk,dance] [--write]
    python bench/no_equipment_graph.py --work DIR --reuse --write    # the runs kept in DIR scored again
    python bench/no_equipment_graph.py --work DIR --clips walk --json walk.json   # a clip alone (also --sets)
    python bench/no_equipment_graph.py --report walk.json dance.json --write      # clips run apart, one section
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import datetime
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
from bench.renders import CAMERAS, RENDER  # noqa: E402
from bench.truth import (POINTS, detection_topics, detections_of, load_truth, preview_topics, run_pair,  # noqa: E402
                         run_stages, score_run)
from motion.capture.stereo import rigid_fit  # noqa: E402

# Re-run with the stature from the top of the head (the first run, with the ear rule, keeps its section:
# "No equipment: the whole body with the person's calibration").
SECTION = "No equipment: the whole body with the person's calibration, the top of the head (issue #29)"
TUNING_CLIP = "walk"
HEIGHT_M = 1.70                 # the person's stated height (render/README.md)
TARGET_RATIO = 1.2              # issue #29: within 1.2x of the true calibration's figures
SETS = [("cam1", "cam2"), ("cam1", "cam3"), ("cam1", "cam4"), ("cam2", "cam3"), ("cam2", "cam4"), ("cam3", "cam4"),
        CAMERAS]
TRIM = 3.0                      # the fit's second pass leaves out points this many times the median residual off


# ---- the world of the person's calibration into the truth's ---------------------------------------
def fit_to_truth(points: np.ndarray, truth: np.ndarray, scale: bool = True):
    """(R, t, s) with truth ≈ s R points + t over every finite point of (T, P, 3) arrays (least squares,
    then again without the points more than TRIM times the median residual off)."""
    a, b = points.reshape(-1, 3), truth[:, :points.shape[1]].reshape(-1, 3)
    ok = np.isfinite(a).all(1) & np.isfinite(b).all(1)
    if ok.sum() < 10:
        raise ValueError(f"only {int(ok.sum())} points to fit the world by (need 10)")
    keep = ok
    for _ in range(2):
        R, _, _ = rigid_fit(a[keep], b[keep])
        ca, cb = a[keep].mean(0), b[keep].mean(0)
        s = float(np.sum((b[keep] - cb) * ((a[keep] - ca) @ R.T)) / np.sum((a[keep] - ca) ** 2)) if scale else 1.0
        t = cb - s * R @ ca
        res = np.linalg.norm(b - (s * a @ R.T + t), axis=1)
        keep = ok & (res <= TRIM * np.median(res[ok]))
    return R, t, s


def world_fitted(truth: np.ndarray, scale: bool, fits: list):
    """score_run's `world`: the map fitted on the run's triangulate keypoints (fit_to_truth), kept in `fits`."""
    def world(stage_points: dict):
        R, t, s = fit_to_truth(stage_points["triangulate"], truth, scale)
        fits.append({"scale": s, "rotation_deg": float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))),
                     "R": R.tolist(), "t": t.tolist()})
        return world_given(fits[-1])(stage_points)
    return world


def world_given(fit: dict):
    """score_run's `world`: a map fitted before (world_fitted's `fits`), e.g. the four cameras' run's for a pair's."""
    R, t, s = np.asarray(fit["R"]), np.asarray(fit["t"]), fit["scale"]
    return lambda stage_points: (lambda p: s * p @ R.T + t)


# ---- the calibrations ---------------------------------------------------------------------------
def calibrate_clip(clip_dir: Path, work: Path, reuse: bool) -> dict:
    """{"yaml": the person's calibration, "how": ..., "tool": the tool's last lines or its refusal}."""
    out = work / f"{clip_dir.name}_person.yaml"
    cmd = [sys.executable, "-m", "tools.calibrate", "person",
           *[a for c in CAMERAS for a in ("--video", f"{c}={clip_dir / 'videos' / (c + '.mp4')}")],
           "--height", f"{HEIGHT_M:g}", "--out", str(out)]
    log = work / f"{clip_dir.name}_person.txt"
    if not (reuse and log.exists()):
        t0 = time.perf_counter()
        res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
        lines = [x for x in (res.stdout + res.stderr).splitlines() if x and not x.startswith(("W0000", "I0000", "INFO"))]
        log.write_text(json.dumps({"status": res.returncode, "lines": lines[-8:], "s": time.perf_counter() - t0}))
    tool = json.loads(log.read_text())
    if tool["status"] == 0:
        return {"yaml": out, "how": f"tools.calibrate person --height {HEIGHT_M:g} (focal lengths searched)",
                "tool": tool}
    # Refused (the dance: the focal lengths): the library given the true focal lengths, what --focal-px would
    # give per camera; --height is refused there too (never upright: self_calibration.posture), so the
    # scale from --baseline, the true cam1-cam2 distance (what the refusal asks for).
    given = work / f"{clip_dir.name}_person_true_focal.yaml"
    note = work / f"{clip_dir.name}_person_true_focal.txt"
    if not (reuse and given.exists() and note.exists()):
        from bench.no_equipment import render_take
        from motion.capture.self_calibration import calibrate_from_person
        from motion.capture.stereo import CalibrationError

        truth, lpx, lconf, sizes, kw = render_take(clip_dir.name, clip_dir.parent, CAMERAS)
        focal = list(truth.focal_lengths())
        try:
            res = calibrate_from_person(lpx, lconf, sizes, list(CAMERAS), focal, height_m=HEIGHT_M, **kw)
            how = f"--height {HEIGHT_M:g}"
        except CalibrationError as exc:
            res = calibrate_from_person(lpx, lconf, sizes, list(CAMERAS), focal, baseline_m=truth.baseline(0, 1), **kw)
            how = (f"--height {HEIGHT_M:g} refused too ({exc}); --baseline {truth.baseline(0, 1):.3f} (the true "
                   "cam1-cam2 distance)")
        res.group.save(given)
        note.write_text(how)
    return {"yaml": given, "how": "refused by the tool; calibrate_from_person with the true focal lengths given, "
                                  f"{note.read_text()} (the precomputed landmarks)", "tool": tool}


def calibration_figures(clip_dir: Path, yaml: Path) -> dict:
    from bench.no_equipment import calib_against_truth
    from motion.capture.multiview import load_camera_group

    return calib_against_truth(load_camera_group(clip_dir / "calib.yaml"), load_camera_group(yaml))


def height_ratios(clip_dir: Path) -> dict:
    """What --height's rule (motion.capture.self_calibration.HEAD_ABOVE_ANKLES_OF_STATURE: the ears'
    upright height above the planted ankles, motion.body.scaling.estimate_actor_head_height) measures
    on the render, as a fraction of the person's stated 1.70 m: of the truth's ears (truth.csv's Head,
    the ears' midpoint) and of MediaPipe's triangulated by the true cameras (the four views); the
    ankles at their 2nd percentile height. And the ears above the floor (the truth's)."""
    from bench.no_equipment import render_take
    from motion.body.scaling import estimate_actor_head_height

    def upright(points):
        ok = np.isfinite(points[:, 0]).all(axis=1)
        head = estimate_actor_head_height(np.where(ok[:, None], points[:, 0], 0.0), ok, min_samples=10)
        return head, float(np.nanpercentile(points[:, [3, 4], 1], 2))

    truth = load_truth(clip_dir)
    group, lpx, lconf, _, _ = render_take(clip_dir.name, clip_dir.parent, CAMERAS)
    seen = lconf >= 0.5
    mp = group.triangulate(np.where(seen[..., None], lpx, np.nan), lconf * seen, max_reprojection_px=15.0).points
    (th, ta), (mh, ma) = upright(truth), upright(mp)
    return {"truth_ears_above_floor": th / HEIGHT_M, "truth_ears_above_ankles": (th - ta) / HEIGHT_M,
            "truth_ankles_above_floor": ta / HEIGHT_M, "mediapipe_ears_above_ankles": (mh - ma) / HEIGHT_M,
            "truth_ears_m": th, "truth_ankles_m": ta}


# ---- the runs -----------------------------------------------------------------------------------
def _summary(row: dict) -> dict:
    """The figures the table compares: the twelve joints pooled (after the offsets), the 13 points' medians."""
    b = row["budget"]["bvh"]
    med = [b[p]["median_offset"] for p in POINTS]
    p95 = [b[p]["p95_offset"] for p in POINTS]
    pooled = row["pooled"]["bvh"]
    return {"pooled_median": pooled["median_offset"], "pooled_p95": pooled["p95_offset"],
            "pooled_raw_median": pooled["median"], "pooled_raw_p95": pooled["p95"],
            "medians": med, "p95s": p95, "mean_median": float(np.mean([m for m in med if m is not None])),
            "frames_out": row["frames_out"], "bones": row["bones"]}


def bench(clips, work: Path, reuse: bool = False, sets=SETS) -> dict:
    rows, calibs = [], {}
    for clip in clips:
        clip_dir = RENDER / clip
        cal = calibrate_clip(clip_dir, work, reuse)
        calibs[clip] = {"how": cal["how"], "tool": cal["tool"], **calibration_figures(clip_dir, cal["yaml"])}
        print(f"{clip}: {cal['how']}: {calibs[clip]}", file=sys.stderr, flush=True)
        truth = load_truth(clip_dir)
        four = None                     # the four cameras' run's similarity: one world for the calibration
        for cams in sorted(sets, key=lambda c: -len(c)):
            tag = f"{clip}_{'_'.join(cams)}_video"
            if not (reuse and (work / f"{tag}.mcap").exists()):
                run_pair(clip_dir, cams, "video", work)
            det = work / f"{tag}_detections.mcap"
            if not (reuse and det.exists()):
                detections_of(work / f"{tag}.mcap", det, detection_topics(cams), preview_topics(cams))
            row = {"clip": clip, "cameras": list(cams)}
            for name, calibration, variants in (("true", None, (("true", None), ("true similarity", True))),
                                                ("person", cal["yaml"], (("person similarity", True),
                                                                         ("person rigid", False)))):
                out, log = work / f"{tag}_{name}", work / f"{tag}_{name}.mcap"
                if not (reuse and (out / "summary.json").exists()):
                    run_stages(clip_dir, cams, "video", det, work, name=name, calibration=calibration)
                for key, scale in variants:
                    fits = []
                    r = score_run(clip_dir, cams, "video", out, log, 0, float("nan"), det,
                                  None if scale is None else world_fitted(truth, scale, fits))
                    row[key] = {**_summary(r), "fit": fits[0] if fits else None}
                if name == "person":
                    four = four or (row["person similarity"]["fit"] if len(cams) == len(CAMERAS) else None)
                    if four is not None:
                        r = score_run(clip_dir, cams, "video", out, log, 0, float("nan"), det, world_given(four))
                        row["person four's world"] = {**_summary(r), "fit": four}
            rows.append(row)
            t, p = row["true"], row["person similarity"]
            print(f"{clip} {'+'.join(cams)}: true {t['pooled_median']:.0f} / {t['pooled_p95']:.0f}, person "
                  f"{p['pooled_median']:.0f} / {p['pooled_p95']:.0f} mm (scale {p['fit']['scale']:.3f}), rigid "
                  f"{row['person rigid']['pooled_median']:.0f} / {row['person rigid']['pooled_p95']:.0f}",
                  file=sys.stderr, flush=True)
    rows.sort(key=lambda x: (list(clips).index(x["clip"]), SETS.index(tuple(x["cameras"]))
                             if tuple(x["cameras"]) in SETS else len(SETS)))
    return {"rows": rows, "calibrations": calibs}


# ---- the section --------------------------------------------------------------------------------
def _f(x, d=0):
    return "–" if x is None or not np.isfinite(x) else f"{x:.{d}f}"


def ratios(row: dict, key: str = "person similarity") -> dict | None:
    """The person's figures over the true calibration's: pooled median, pooled p95, the worst joint's median."""
    if key not in row:
        return None
    t, p = row["true"], row[key]
    worst = max(pm / tm for pm, tm in zip(p["medians"], t["medians"]) if pm is not None and tm)
    return {"median": p["pooled_median"] / t["pooled_median"], "p95": p["pooled_p95"] / t["pooled_p95"],
            "worst joint median": worst}


# What the figures say: written from the run (bench/RESULTS.md; the first run's, with the ear rule, stay in
# its own section).
FINDINGS = (
    "- **What changed since the first run** (section \"No equipment: the whole body with the person's "
    "calibration\"): the stature from the top of the head (the person's mask) for --height, not the ear rule; "
    "--height refused where the person is never upright (the dance); the graph's stages as they are today (the "
    "soles' floor, the back views' left and right, the hips against the facing). Every video run afresh (the "
    "detectors live); both clips' four-camera runs and calibrations were kept from a first launch of this code "
    "whose four-camera replays stopped on a bench bug (the capture's previews of four cameras: "
    "bench.truth.preview_topics), everything else run after the fix.",
    "- **The walk** (tuning), `tools.calibrate person --height 1.7` as a user runs it, in the four's world: the "
    "twelve joints pooled 0.97-1.12x of the true calibration's (median) and 0.88-1.13x (p95) on every pair and all "
    "four: **met**; the worst joint's median within 1.2x on five of the six pairs (1.08-1.18) and **missed** on "
    "cam2+cam4 (1.23: the left elbow 56 -> 67 mm) and all four (1.30: the right hand and elbow 15 -> 19 mm, the left "
    "foot 18 -> 23; before 1.28). The scale is what changed: the similarity's scale 0.991-0.995 (the person 0.5-0.9 % "
    "large), and with the scale kept (rigid) the pooled medians are the similarity's, 1.0x of the true "
    "calibration's (19-54 mm; with the ear rule 43-86 mm, 1.2-2.5x). The cameras' distances +2.4-3.2 % are the focal "
    "lengths' (cam1 +5.5 %), not the stature's.",
    "- **The dance** (held out): the tool refuses its focal lengths and --height (never upright) as it should; given "
    "the true focal lengths and --baseline, as the refusals ask (rotations 1.26, 5.35, 3.01 deg off, as before), in "
    "the four's world: pooled 0.86-1.19x (median) and 0.75-1.28x (p95); every figure within 1.2x on cam1+cam2 "
    "(1.13), cam2+cam3 (1.06) and all four (1.02 / 1.06 / 1.15); **missed** on cam1+cam4 (the right hand 22 -> 28 mm, "
    "1.27), cam3+cam4 (the left hand 39 -> 67 mm, 1.69), and the facing pairs cam2+cam4 (1.25, though its pooled "
    "figures are better than the true calibration's: 0.86 / 0.75) and cam1+cam3 (1.67, its similarity's scale "
    "0.847: cam3's 5.35 deg).",
    "- **Target** (within 1.2x of the true calibration's figures, every pair and all four): the pooled medians and "
    "p95s met on every set of the walk and on all but two pairs of the dance (cam1+cam3's p95 1.28, cam3+cam4's "
    "1.24); the worst of the thirteen joints' medians missed on the walk's cam2+cam4 and all four and on four of "
    "the dance's six pairs. What is left is the calibration's rotations (0.4-0.8 deg on the walk, the detector's landmarks: "
    "section \"No equipment: the whole body with the person's calibration\"; 1.3-5.4 deg on the dance), not the scale.",
)


def _four(x: dict) -> str:
    q, f = ratios(x, "person four's world"), x.get("person four's world")
    if q is None:
        return "– | – | –"
    return (f"{_f(f['pooled_median'])} / {_f(f['pooled_p95'])} | {q['median']:.2f} / {q['p95']:.2f} / "
            f"{q['worst joint median']:.2f} | {'yes' if max(q.values()) <= TARGET_RATIO else 'no'}")


def format_section(r: dict, meta: dict) -> str:
    L = [f"## {SECTION}", "",
         f"{meta.get('commands', '`python bench/no_equipment_graph.py --work DIR --write`')} — {meta['when']}, "
         f"{meta['machine']}, {meta['load']}; "
         f"{meta['seconds']:.0f} s. The method: the bench's docstring. The **{TUNING_CLIP}** is where the person's "
         "calibration's settings were chosen (bench/RESULTS.md \"No equipment: renders\"); the **dance** is held out. "
         "Nothing in the graph was changed.", "", "### The calibrations (every camera against cam1, against calib.yaml)",
         "", "| clip | how | rotation ° | baseline direction ° | cam1-camK distance % | focal % |", "|---|---|---|---|---|---|"]
    for clip, c in r["calibrations"].items():
        refusal = "" if c["tool"]["status"] == 0 else f" (the tool: {c['tool']['lines'][-1]})"
        L.append(f"| {clip} | {c['how']}{refusal} | {', '.join(_f(x, 2) for x in c['rotation_deg'])} | "
                 f"{', '.join(_f(x, 2) for x in c['baseline_dir_deg'])} | "
                 f"{', '.join(f'{100 * x:+.1f}' for x in c['scale'])} | {', '.join(f'{100 * x:+.1f}' for x in c['focal'])} |")
    L += ["", "### The character's twelve joints pooled, mm: median / p95 after the per-joint offsets", "",
          "*true*: the true calibration (the stages fed the logged detections, no fit); *true, fitted*: the same run "
          "put into the truth by the similarity fitted as the person's is (what the fit alone gains); *person*: the "
          "person's calibration, by the similarity (its scale in brackets: the --height scale's error) and by a "
          "rigid fit (the scale kept); *the four's world*: the four cameras' run's similarity applied to this run. "
          "Ratio: the person's over the true calibration's, pooled median, pooled p95 and the worst of the 13 joints' "
          "medians (the first by each run's own similarity, the last by the four's world); target ≤ 1.2.", "",
          "| clip | cameras | true | true, fitted | person, similarity (scale) | person, rigid | ratio median / p95 / "
          "worst joint | within 1.2x | person, the four's world | its ratio | within 1.2x |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for x in r["rows"]:
        t, tf, ps, pr = x["true"], x["true similarity"], x["person similarity"], x["person rigid"]
        q = ratios(x)
        L.append(f"| {x['clip']} | {'+'.join(x['cameras'])} | {_f(t['pooled_median'])} / {_f(t['pooled_p95'])} | "
                 f"{_f(tf['pooled_median'])} / {_f(tf['pooled_p95'])} | {_f(ps['pooled_median'])} / "
                 f"{_f(ps['pooled_p95'])} ({ps['fit']['scale']:.3f}) | {_f(pr['pooled_median'])} / {_f(pr['pooled_p95'])} | "
                 f"{q['median']:.2f} / {q['p95']:.2f} / {q['worst joint median']:.2f} | "
                 f"{'yes' if max(q.values()) <= TARGET_RATIO else 'no'} | " + _four(x) + " |")
    L += ["", "### Per joint, median mm after the offset: true / person (similarity)", "",
          "| clip | cameras | " + " | ".join(POINTS) + " |", "|---|---|" + "---|" * len(POINTS)]
    for x in r["rows"]:
        L.append(f"| {x['clip']} | {'+'.join(x['cameras'])} | " + " | ".join(
            f"{_f(a)} / {_f(b)}" for a, b in zip(x["true"]["medians"], x["person similarity"]["medians"])) + " |")
    if FINDINGS:
        L += ["", "### What it says", "", *FINDINGS]
    return "\n".join(L) + "\n"


def demo_four() -> dict:
    """The Pose2Sim demo's four cameras calibrated together from the person (bench.no_equipment's
    calibrate_pair with all four: the default 65 deg field of view, the lab's cam01-cam02 baseline),
    every camera against cam01 against the lab calibration; and with the lab's focal lengths given."""
    from bench.no_equipment import CAMERAS as DEMO_CAMERAS, DEMO, calib_against_truth, calibrate_pair, demo_tracks

    lab, tracks, _ = demo_tracks(Path(DEMO), None)
    out = {}
    for label, focal in (("65 deg default", None), ("the lab's focal lengths given", lab.focal_lengths().tolist())):
        res = calibrate_pair(tracks, DEMO_CAMERAS, focal, baseline_m=float(lab.baseline(0, 1)))
        out[label] = {**calib_against_truth(lab, res.group), "reprojection_px": res.reprojection_px.tolist()}
    return out


DEMO_SECTION = "No equipment: the demo's four cameras from the person through the graph (issue #29)"
DEMO_TARGET_PAIR, DEMO_TARGET_FOUR = 2.0, 1.5      # issue #29: of the lab calibration's medians
DEMO_FINDINGS = (
    "- **Through cam01's pose** (the person's world taken as metres): 4.3-12.9x the lab's worst effector, "
    "63-128 mm medians: the focal lengths are the 65 deg default, 10 % short (the take, a step and bowing on the "
    "spot, does not determine them: focal_note), so the person comes out 11 % large (the similarity's scale "
    "0.896-0.903 on every set, with the lab's baseline given); the same as the pairs calibrated alone "
    "(section \"No equipment\": 4-11x). --height is refused on this take (never upright, section \"No equipment: an "
    "upright moment for --height\"), so the scale here is the lab's baseline.",
    "- **By the similarity** (the gauge and the scale out, as on the renders; against the lab's runs with the same "
    "fit): every pair within 1.27-1.60x (worst effector; the five's mean 0.92-1.21x); in the four's world "
    "1.33-1.71x (mean 1.02-1.38x): the pairs' target, 2x, **met** on all six. All four: 1.63x the worst effector "
    "(the right hand 12 -> 19 mm, the feet 17-18 -> 21-25 mm), 1.34x the mean: the 1.5x target **missed** on the "
    "worst effector, met on the mean. What is left is the focal lengths' 10 % (a scale the similarity takes out, "
    "and the distortion of the shape it does not) and the rotations 0.5-1.1 deg off.",
)


def demo_graph(work: Path, cache: Path | None = None, reuse: bool = False, **calibration) -> dict:
    """The Pose2Sim demo's four cameras calibrated together from the person (calibrate_pair with all
    four: the 65 deg default field of view, which the take does not refine, and the lab's cam01-cam02
    baseline: --height is refused there, the person never upright; `calibration`: calibrate_from_person's
    keywords, as same_cameras=True, principal_sigma_px), then graphs/video.yaml on every pair
    and all four with that calibration and with the lab's (bench.video.run_video_graph, the detectors
    live), each character's effectors against the four lab cameras' triangulation (the reference of
    bench/no_equipment.py); the person's world put into the lab's by cam01's pose in each."""
    import itertools

    from bench.no_equipment import CAMERAS as DEMO_CAMERAS, DEMO, calib_against_truth, calibrate_pair, demo_tracks, to_lab
    from bench.video import distances_mm, run_video_graph, stacked, triangulate

    lab, tracks, _ = demo_tracks(Path(DEMO), cache)
    ref = triangulate(lab, stacked(tracks, DEMO_CAMERAS), fix=True).points
    res = calibrate_pair(tracks, DEMO_CAMERAS, None, baseline_m=float(lab.baseline(0, 1)), **calibration)
    person, lab_file = work / "demo_person.yaml", work / "demo_lab.yaml"
    res.group.save(person)
    lab.save(lab_file)
    out = {"calibration": {**calib_against_truth(lab, res.group), "reprojection_px": res.reprojection_px.tolist(),
                           "focal_note": res.focal_note, "scale_note": res.scale_note,
                           "options": {k: v for k, v in calibration.items() if v}}, "rows": []}
    print(f"demo: {out['calibration']}", file=sys.stderr, flush=True)
    four = None          # the four cameras' run's similarity into the lab's world, applied to every set
    for names in [tuple(DEMO_CAMERAS), *itertools.combinations(DEMO_CAMERAS, 2)]:
        row = {"cameras": list(names)}
        for key, calib in (("lab", lab_file), ("person", person)):
            d = work / key
            d.mkdir(exist_ok=True)
            try:
                tri, full, summary, _, _ = run_video_graph(Path(DEMO), calib, names, d, len(ref), reuse=reuse)
            except (RuntimeError, subprocess.TimeoutExpired) as exc:
                row[key] = {"failed": str(exc)[-500:]}
                continue
            variants = {key: full}
            if key == "lab":     # the same fit on the lab's run: what the fit alone gains
                R, t, sc = fit_to_truth(tri, ref)
                variants["lab similarity"] = sc * full @ R.T + t
            if key == "person":
                tri, full = to_lab(tri, res.group, lab), to_lab(full, res.group, lab)
                variants = {"person": full}
                # The similarity fitted on the run's triangulation (the renders' method: the gauge and the scale out).
                R, t, sc = fit_to_truth(tri, ref)
                variants["person similarity"] = sc * full @ R.T + t
                row["fit"] = {"scale": sc, "rotation_deg": float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))}
                four = four or ((R, t, sc) if len(names) == len(DEMO_CAMERAS) else None)
                if four is not None:
                    variants["person four's world"] = four[2] * full @ four[0].T + four[1]
            for k, pts in variants.items():
                med, p95, _ = distances_mm(pts, ref)
                row[k] = {"median": med.tolist(), "p95": p95.tolist(), "all5": float(np.isfinite(pts).all(-1).all(-1).mean())}
        out["rows"].append(row)
        print(f"demo {'+'.join(names)}: " + ", ".join(f"{k} {np.round(v['median'])}" for k, v in row.items()
                                                     if isinstance(v, dict) and "median" in v), file=sys.stderr, flush=True)
    return out


def format_demo_section(r: dict, meta: dict) -> str:
    c = r["calibration"]
    opts = "".join(f" --{k.replace('_', '-')}" + ("" if v is True else f" {v}") for k, v in c.get("options", {}).items())
    L = [f"## {DEMO_SECTION}", "",
         f"`python bench/no_equipment_graph.py --demo-graph{opts} --work DIR --write` — {meta['when']}, {meta['machine']}, "
         f"{meta['load']}; {meta['seconds']:.0f} s. The method: bench.no_equipment_graph.demo_graph's docstring. The "
         "four cameras calibrated together from the person at the 65 deg default field of view with the lab's "
         f"cam01-cam02 baseline ({c['focal_note']}): every camera against cam01, rotation "
         f"{', '.join(f'{x:.2f}' for x in c['rotation_deg'])} deg, baseline direction "
         f"{', '.join(f'{x:.2f}' for x in c['baseline_dir_deg'])} deg, distance "
         f"{', '.join(f'{100 * x:+.1f}' for x in c['scale'])} %, focal {', '.join(f'{100 * x:+.1f}' for x in c['focal'])} %, "
         f"reprojection {', '.join(f'{x:.1f}' for x in c['reprojection_px'])} px. Nothing was tuned on the demo.", "",
         "Medians per effector (Head, LeftHand, RightHand, LeftFoot, RightFoot), mm, of the graph's character against "
         "the four lab cameras' triangulation; ratio: the person's over the lab's, the worst effector and the five's "
         f"mean median; targets {DEMO_TARGET_PAIR:g}x per pair, {DEMO_TARGET_FOUR:g}x all four.", "",
         "*person*: its world put into the lab's by cam01's pose; *similarity*: by the similarity fitted from the run's "
         "triangulation to the reference (the renders' method: the gauge and the scale out; its scale in brackets), "
         "the same fit applied to the lab's run (*lab, fitted*: what the fit alone gains, the ratio's denominator for "
         "the similarity); *the four's world*: the four cameras' run's similarity applied to this run (against the lab, "
         "fitted). Ratio: the worst effector's and the five's mean median.", "",
         "| cameras | lab | lab, fitted | person, by cam01 | person, similarity (scale) | person, the four's world | "
         "ratio by cam01 / lab | similarity / lab fitted | the four's / lab fitted | within target (the four's) |",
         "|---|---|---|---|---|---|---|---|---|---|"]

    def ratio(mb, ma):
        return f"{float(np.nanmax(mb / ma)):.2f} / {float(np.nanmean(mb) / np.nanmean(ma)):.2f}"

    for x in r["rows"]:
        if "median" not in x.get("lab", {}) or "median" not in x.get("person", {}):
            L.append(f"| {'+'.join(x['cameras'])} | {x.get('lab', {}).get('failed', '')} | – | "
                     f"{x.get('person', {}).get('failed', '')} | – | – | – | – | – | – |")
            continue
        m = {k: np.array(v["median"]) for k, v in x.items() if isinstance(v, dict) and "median" in v}
        target = DEMO_TARGET_FOUR if len(x["cameras"]) > 2 else DEMO_TARGET_PAIR
        four = m.get("person four's world")
        cells = [" / ".join(_f(v) for v in m[k]) if k in m else "–"
                 for k in ("lab", "lab similarity", "person", "person similarity", "person four's world")]
        cells[3] += f" ({x['fit']['scale']:.3f})"
        L.append(f"| {'+'.join(x['cameras'])} | {' | '.join(cells)} | {ratio(m['person'], m['lab'])} | "
                 f"{ratio(m['person similarity'], m['lab similarity'])} | "
                 f"{'–' if four is None else ratio(four, m['lab similarity'])} | "
                 f"{'–' if four is None else ('yes' if np.nanmax(four / m['lab similarity']) <= target else 'no')} |")
    if DEMO_FINDINGS and not c.get("options"):      # the findings are of the default calibration's run
        L += ["", *DEMO_FINDINGS]
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", default="walk,dance")
    ap.add_argument("--work", type=Path, default=None, help="keep the runs here (default: a temporary folder)")
    ap.add_argument("--reuse", action="store_true", help="the runs and calibrations kept in --work scored again")
    ap.add_argument("--sets", default="", help="e.g. cam1+cam2,cam1+cam2+cam3+cam4 (default: every pair and all four)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--write", action="store_true", help=f"write the {SECTION!r} section of bench/RESULTS.md")
    ap.add_argument("--report", nargs="+", type=Path, help="only format (and --write) the section from these --json "
                                                           "files (clips run as separate processes), merged")
    ap.add_argument("--demo", action="store_true", help="only the demo's four cameras calibrated together (no graph)")
    ap.add_argument("--demo-graph", action="store_true", dest="demo_graph",
                    help="the demo's four cameras calibrated together, every pair and all four through the graph")
    ap.add_argument("--demo-cache", type=Path, dest="demo_cache", help="the demo's detections kept here")
    ap.add_argument("--same-cameras", action="store_true", dest="same_cameras",
                    help="--demo-graph: the four calibrated as one camera model (calibrate_from_person's same_cameras)")
    ap.add_argument("--principal-sigma-px", type=float, dest="principal_sigma_px",
                    help="--demo-graph: the principal points adjusted about the image centre with this prior (px)")
    a = ap.parse_args(argv)
    if a.demo_graph:
        t0, load0 = datetime.datetime.now(), os.getloadavg()[0]
        if a.report:
            d = json.loads(a.report[0].read_text())
        else:
            a.work.mkdir(parents=True, exist_ok=True)
            d = demo_graph(a.work, a.demo_cache, a.reuse, same_cameras=a.same_cameras,
                           principal_sigma_px=a.principal_sigma_px)
            d["meta"] = {"when": t0.strftime("%Y-%m-%d %H:%M"), "machine": results.machine(),
                         "load": f"load {load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end",
                         "seconds": (datetime.datetime.now() - t0).total_seconds()}
            if a.json:
                a.json.write_text(json.dumps(d, default=str))
        results.print_and_write(DEMO_SECTION, format_demo_section(d, d["meta"]), a.write)
        return 0
    if a.demo:
        for label, c in demo_four().items():
            print(f"demo, four cameras together, {label}: rotation {', '.join(f'{x:.2f}' for x in c['rotation_deg'])} "
                  f"deg, baseline direction {', '.join(f'{x:.2f}' for x in c['baseline_dir_deg'])} deg, focal "
                  f"{', '.join(f'{100 * x:+.1f}' for x in c['focal'])} %, reprojection "
                  f"{', '.join(f'{x:.1f}' for x in c['reprojection_px'])} px")
        return 0
    if a.report:
        docs = [json.loads(f.read_text()) for f in a.report]
        r = {"rows": [x for d in docs for x in d["rows"]],
             "calibrations": {k: v for d in docs for k, v in d["calibrations"].items()}}
        meta = {**docs[0]["meta"], "load": "; ".join(d["meta"]["load"] for d in docs),
                "seconds": sum(d["meta"]["seconds"] for d in docs),
                "commands": "`python bench/no_equipment_graph.py --work DIR --clips walk --json walk.json`, the same "
                            "for the dance (run apart), `--report walk.json dance.json --write`"}
        results.print_and_write(SECTION, format_section(r, meta), a.write)
        return 0
    if not (RENDER / "walk" / "truth.csv").exists():
        print(f"bench/no_equipment_graph.py: the renders are not at {RENDER}", file=sys.stderr)
        return 2
    t0, load0 = datetime.datetime.now(), os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        work = a.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        sets = [tuple(x.split("+")) for x in a.sets.split(",") if x] or SETS
        r = bench([c for c in a.clips.split(",") if c], work, a.reuse, sets)
    meta = {"when": t0.strftime("%Y-%m-%d %H:%M"), "machine": results.machine(),
            "load": f"load {load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end",
            "seconds": (datetime.datetime.now() - t0).total_seconds()}
    if a.json:
        a.json.write_text(json.dumps({**r, "meta": meta}, default=str))
    results.print_and_write(SECTION, format_section(r, meta), a.write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
