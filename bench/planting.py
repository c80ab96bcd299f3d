"""Benchmark of planted feet (ik_solver `plant`, motion.body.planting, issue #27) against the truth.

The renders (../shared/data/render walk and dance, four cameras, exact joints): graphs/video.yaml as
a user runs it (bench.truth.run_pair: `launch.py`, a pose_detector process per camera, the true
calibration) on each pair of cameras 60-150 degrees apart, with planting on (`--set ik.plant=true`) and off
(the default, the same pair's logged detections fed to the stages: bench.truth.run_stages),
the character's joints read back from motion.bvh (bench.whole_body.run_joints) and scored:

- the truth's contacts: a foot is planted where its heel or toe sole vertex is within 5 cm of the
  floor and slower than 0.5 m/s (bench.contacts.render_truth: the rule fixed before any tuning);
- travel: per truth contact, the extent of the output ankle's positions over the contact (the
  largest distance between two of them), less the truth ankle's own (the walk's stance ankle rolls
  over the foot); the median over the contacts (target <= 10 mm), and the p90;
- sink: per truth contact, how far the output ankle goes below the truth's at the same frame
  (after the per-point offset below: a detector's ankle is not the rig's), the deepest frame; the
  median over the contacts (target <= 10 mm), and the p90;
- jitter: RMS of each joint's acceleration (second differences) over the take, against the truth
  joint's (target <= 1.2x): the 13 points' median ratio and the feet's;
- lag: per joint, the shift (frames, sub-frame by a parabola through the peak) of the largest
  cross-correlation of the output's velocity with the truth's (target <= 1 frame): the largest over
  the 13 points, and the feet's;
- accuracy: bench.truth's scoring of the character (per point median and p95 after one constant
  offset per point in the body's frame), on against off.

Also the BVH clips (../shared/data/mocap) with the bench's noise model, the offline stages in one
process with planting off and on (bvh_rows), scored the same way against the clean keypoints.

The settings (ik_solver `plant_blend_s`, motion.body.planting.HOLD_SPEED_M_S, motion.body.full.
PLANT_END_WEIGHT) were chosen on the walk with `--tune` (each run's logged spline keypoints solved
again in Python by the nodes' own functions, each setting of VARIANTS); the dance is held out.
`--knees`: where the knees' cost came from (the held place, its ankle's weight, each alone) and the
ik node's rule since (the held direction at the keypoint's reach, no weight: motion.body.planting.
keep_reach), on bench/truth.py's logs.

    python bench/planting.py                      # runs the graphs; prints the tables
    python bench/planting.py --write              # ... and writes "Planted feet" in bench/RESULTS.md
    python bench/planting.py --work DIR --tune    # the settings' grid on the walk's runs kept in DIR
    python bench/planting.py --from-json run.json --write   # the section from a --json run's scores
    python bench/planting.py --detections DIR --json run.json   # earlier whole runs' logged detections (MediaPipe not run)
    python bench/planting.py --from-json run.json --work DIR --contacts   # + the ankles' contacts against the soles'
    python bench/planting.py --from-json run.json --before old.json --write   # the figures before → after
    python bench/planting.py --blends --work DIR --write   # the blend's grid on the logs in DIR (bench/contact_errors.py's)
    python bench/planting.py --knees --work DIR --json k.json   # the knees' cost: before, its parts, after (bench/truth.py's logs)
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import datetime
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402
from bench.contacts import render_points, render_truth  # noqa: E402
from bench.renders import CLIPS, FPS, RENDER  # noqa: E402
from bench.truth import (POINTS, body_frames, camera_pairs, detections_of, load_truth, per_point_offsets,  # noqa: E402
                         run_pair, run_stages)
from bench.whole_body import run_joints  # noqa: E402
from motion.body.contacts import contact_stretches  # noqa: E402
from motion.capture.multiview import load_camera_group  # noqa: E402
from motion.curves.tracks import acceleration_rms, lag_frames  # noqa: E402

SECTION = "Planted feet"
TUNING_CLIP = "walk"
FEET = (POINTS.index("LeftFoot"), POINTS.index("RightFoot"))
TARGET_TRAVEL_MM, TARGET_SINK_MM, TARGET_JITTER, TARGET_LAG = 10.0, 10.0, 1.2, 1.0
# The tuning grid: (plant_blend_s, hold speed m/s (None: the whole contact), the held ankle's weight,
# drift m (None: one place a contact)).
VARIANTS = ((0.0, None, 1e4, None), (0.1, None, 1e4, None), (0.2, None, 1e4, None), (0.1, 0.45, 1e4, None),
            (0.1, 0.3, 1e4, None), (0.1, 0.2, 1e4, None), (0.1, 0.3, 10.0, None), (0.1, 0.3, 30.0, None),
            (0.1, 0.3, 100.0, None), (0.2, 0.3, 30.0, None), (0.1, 0.2, 30.0, None), (0.1, 0.3, 30.0, 0.02),
            (0.1, 0.3, 30.0, 0.03), (0.1, 0.3, 30.0, 0.05))


# ---- the measures ---------------------------------------------------------------------------------
def _extent(p: np.ndarray) -> float:
    """The largest distance between two of the positions (M, 3), NaN rows left out."""
    p = p[np.isfinite(p).all(axis=1)]
    if len(p) < 2:
        return float("nan")
    return float(np.max(np.linalg.norm(p[:, None] - p[None], axis=-1)))


def foot_measures(points: np.ndarray, truth: np.ndarray, planted: np.ndarray) -> dict:
    """Per truth contact of each foot: travel beyond the truth's and sink (mm) of the output's ankles.
    points, truth: (T, 13, 3) POINTS; planted: (T, 2) the truth's contacts."""
    fixed = per_point_offsets(points, truth, body_frames(truth))
    travel, sink = [], []
    for f, k in enumerate(FEET):
        for a, b in contact_stretches(planted[:, f]):
            if b - a < 2:
                continue
            out, ref = points[a:b, k], truth[a:b, k]
            travel.append(1000 * (_extent(out) - _extent(ref)))
            below = ref[:, 1] - fixed[a:b, k, 1]
            sink.append(1000 * max(0.0, float(np.nanmax(below))) if np.isfinite(below).any() else np.nan)
    travel, sink = np.array(travel), np.array(sink)

    def stat(x, q):
        x = x[np.isfinite(x)]
        return float(np.percentile(x, q)) if len(x) else None
    return {"contacts": int(len(travel)), "travel_median": stat(travel, 50), "travel_p90": stat(travel, 90),
            "sink_median": stat(sink, 50), "sink_p90": stat(sink, 90)}


def jitter(points: np.ndarray, fps: float = FPS) -> np.ndarray:
    """(P,) RMS of each point's acceleration (m/s²) (motion.curves.tracks.acceleration_rms)."""
    return acceleration_rms(points, fps)


def motion_measures(points: np.ndarray, truth: np.ndarray) -> dict:
    ratio = jitter(points) / jitter(truth)     # a ratio: the same at any frame rate
    lags = np.array([lag_frames(points[:, k], truth[:, k]) for k in range(len(POINTS))])
    return {"jitter_ratio_median": float(np.nanmedian(ratio)), "jitter_ratio_feet": float(np.nanmax(ratio[list(FEET)])),
            "jitter_ratio_max": float(np.nanmax(ratio)), "lag_max": float(np.nanmax(np.abs(lags))),
            "lag_feet": float(np.nanmax(np.abs(lags[list(FEET)])))}


def accuracy(points: np.ndarray, truth: np.ndarray) -> dict:
    """{point: (median, p95) mm after the per-point offset} (bench.truth's scoring)."""
    d = np.linalg.norm(per_point_offsets(points, truth, body_frames(truth)) - truth, axis=-1) * 1000
    return {p: (float(np.nanmedian(d[:, k])), float(np.nanpercentile(d[:, k], 95))) for k, p in enumerate(POINTS)}


def score(points: np.ndarray, clip: str) -> dict:
    truth = load_truth(RENDER / clip)
    times, pts = render_points(clip)
    planted = render_truth(times, pts)
    return score_against(points, truth, planted)


def score_against(points: np.ndarray, truth: np.ndarray, planted: np.ndarray) -> dict:
    return {**foot_measures(points, truth, planted), **motion_measures(points, truth), "accuracy": accuracy(points, truth)}


# ---- the BVH clips with the bench's noise ------------------------------------------------------------
BVH_CLIPS = ("07_03", "16_15", "16_36", "13_32", "xia_neutral_walk_01")
BVH_SEEDS = (1, 2, 3)


def bvh_rows(clips=BVH_CLIPS, seeds=BVH_SEEDS) -> list:
    """Per clip and seed, planting off and on: the clip's 13 keypoints with the noise model, the offline
    stages in one process (bench.whole_body_clips.pipeline's: outliers, the GCV spline, the body
    measured, the full-body solve, the limits), scored against the clean keypoints; truth contacts:
    the clean ankle's rule (bench.contacts.bvh_truth)."""
    from bench.contacts import bvh_truth
    from bench.whole_body_clips import MOCAP, clip_keypoints, corrupt_keypoints
    from motion.body.full import (HUMANOID_JOINTS, JOINT_KEYPOINTS, LIMB_KEYPOINTS, estimate_full_body, full_body_fk,
                                  limit_and_refit_full, solve_full_body)
    from motion.body.planting import planted_points
    from motion.curves.outliers import detect_outliers
    from motion.curves.splines import fit_positions

    rows = []
    for name in clips:
        times, clean = clip_keypoints(MOCAP / f"{name}.bvh")
        planted = bvh_truth(times, {"ankle": clean[:, list(FEET)]})
        fps = 1.0 / float(np.median(np.diff(times)))
        for seed in seeds:
            noisy, valid = corrupt_keypoints(times, clean, seed)
            valid = valid & ~detect_outliers(times, noisy, valid)
            fitted, ok = fit_positions(times, np.where(valid[..., None], noisy, np.nan), valid, times)
            body = estimate_full_body(fitted, ok, names=LIMB_KEYPOINTS)
            row = {"clip": name, "seed": seed, "fps": fps}
            for label in ("off", "on"):
                pos = fitted
                if label == "on":    # as the ik node: the held places at the keypoints' reach, fitted alike
                    pos = planted_points(times, fitted, ok, LIMB_KEYPOINTS)[0]
                pose = solve_full_body(pos, ok, body, names=LIMB_KEYPOINTS)
                rot, _, _ = limit_and_refit_full(times, pose.rotations, pose.valid)
                X = full_body_fk(pose.root_position, rot, body)
                pts = np.full(clean.shape, np.nan)
                for j, joint in enumerate(HUMANOID_JOINTS):
                    if joint in JOINT_KEYPOINTS:
                        pts[:, LIMB_KEYPOINTS.index(JOINT_KEYPOINTS[joint])] = X[:, j]
                row[label] = score_against(pts, clean, planted)
            rows.append(row)
            print(f"{name} seed {seed}: travel {row['off']['travel_median']:.1f} -> {row['on']['travel_median']:.1f} mm",
                  file=sys.stderr, flush=True)
    return rows


# ---- the runs -------------------------------------------------------------------------------------
def scored_pairs(clip: str) -> list[tuple[str, str]]:
    return [tuple(p["pair"]) for p in camera_pairs(load_camera_group(RENDER / clip / "calib.yaml")) if p["scored"]]


def run_both(clip: str, pair, work: Path, detections: Path | None = None) -> dict:
    """The video graph on one pair with planting on (run whole) and off (its detections fed to the stages).
    `detections`: a folder of earlier whole runs (`{clip}_{cam}_{cam}_video.mcap`): their logged
    detections fed to the stages alone, on and off (MediaPipe not run again)."""
    clip_dir = RENDER / clip
    tag = f"{clip}_{pair[0]}_{pair[1]}_video"
    if detections is None:
        on = run_pair(clip_dir, pair, "video", work, ["ik.plant=true"])
        det = detections_of(work / f"{tag}.mcap", work / f"{tag}_detections.mcap")
        on_folder = work / tag
    else:
        det = detections_of(detections / f"{tag}.mcap", work / f"{tag}_detections.mcap")
        on = run_stages(clip_dir, pair, "video", det, work, ["ik.plant=true"], name="on")
        on_folder = work / f"{tag}_on"
    off = run_stages(clip_dir, pair, "video", det, work, ["ik.plant=false"], name="off")
    out = {}
    for label, folder in (("on", on_folder), ("off", work / f"{tag}_off")):
        summary = json.loads((folder / "summary.json").read_text())
        pts = run_joints(folder, summary, len(load_truth(clip_dir)), True)
        out[label] = score(pts, clip)
    out["seconds"] = on["seconds"]
    return out


# ---- tuning: the logged keypoints solved again ------------------------------------------------------
def replay(log: Path, clip: str, variant=None, soles: bool = True) -> np.ndarray:
    """(T, 13, 3) the character's points from a run's logged spline keypoints solved again as the ik
    and limits nodes do (variant (blend_s, hold speed, ankle weight, drift[, reach]); None: no planting),
    turned back to the truth's world. reach: "held" (the default: the held place as it is, the leg's fit
    weighing its ankle 1 + weight times the plant weight, the rule before REACH), "kept" (the held place
    at the ankle keypoint's reach from the hip, motion.body.planting.keep_reach, weighed alike: the ik
    node's), "none" (the ankles not moved, only weighed: the weight's own cost)."""
    import motion.body.full as full
    from bench.truth import logged_keypoints
    from motion.body.contacts import foot_contacts, foot_points
    from motion.body.full import HUMANOID_JOINTS, JOINT_KEYPOINTS, full_body_fk, limit_and_refit_full, solve_full_body
    from motion.body.model import rotation_about_y
    from motion.body.planting import plant_feet

    names, t, pos, valid, body = logged_keypoints(log, "spline/keypoints")
    weights = None
    if variant is not None:
        blend_s, hold_speed, weight = variant[:3]
        drift = variant[3]
        reach = variant[4] if len(variant) > 4 else "held"
        k = [names.index("LeftFoot"), names.index("RightFoot")]
        kh = [names.index("LeftHip"), names.index("RightHip")]
        feet, heels, toes = foot_points(names, pos, valid)    # as planted_points: the soles where given
        c = foot_contacts(t, feet, heels, toes) if soles else foot_contacts(t, feet)    # not: the ankles alone
        hips = np.where(valid[:, kh, None], pos[:, kh], np.nan) if reach == "kept" else None
        held = plant_feet(t, feet, c.planted, blend_s, hold_speed_m_s=hold_speed, drift_m=drift, hips=hips)
        if reach != "none":
            pos[:, k] = np.where(valid[:, k, None], held.feet, pos[:, k])
        weights = None if reach == "kept" else held.weight
    default_weight = full.PLANT_END_WEIGHT
    try:    # the ankle's weight is the module's setting: the variant's for this solve only
        full.PLANT_END_WEIGHT = default_weight if variant is None else float(variant[2])
        sol = solve_full_body(pos, valid, body, names, plant_weights=weights)
    finally:
        full.PLANT_END_WEIGHT = default_weight
    rot, ok, _ = limit_and_refit_full(t, sol.rotations, sol.valid, max_gap_s=0.25)
    X = full_body_fk(sol.root_position, rot, body)
    summary = json.loads((log.with_suffix("") / "summary.json").read_text())
    out = np.full((len(load_truth(RENDER / clip)), len(POINTS), 3), np.nan)
    rows = np.rint(t * FPS).astype(int)
    for j, joint in enumerate(HUMANOID_JOINTS):
        if joint in JOINT_KEYPOINTS:
            out[rows, POINTS.index(JOINT_KEYPOINTS[joint])] = X[:, j]
    return (out / (summary.get("scale") or 1.0)) @ rotation_about_y(summary.get("heading_deg") or 0.0)


def node_variant(blend_s: float):
    """replay's variant for the ik node's rule at `blend_s`: the modules' hold speed and drift, the held
    direction at the keypoint's reach, no ankle weight."""
    from motion.body.planting import DRIFT_M, HOLD_SPEED_M_S
    return (blend_s, HOLD_SPEED_M_S, 0.0, DRIFT_M, "kept")


def tune(work: Path, clip: str = TUNING_CLIP) -> list:
    rows = []
    for pair in scored_pairs(clip):
        log = work / f"{clip}_{pair[0]}_{pair[1]}_video.mcap"
        if not log.exists():    # --detections: the stages' run with planting on
            log = log.with_name(f"{log.stem}_on.mcap")
        if not log.exists():
            continue
        for variant in (None,) + VARIANTS:
            s = score(replay(log, clip, variant), clip)
            rows.append((pair, variant, s))
            print(f"{clip} {'+'.join(pair)} {variant}: travel {s['travel_median']:.1f} sink {s['sink_median']:.1f} "
                  f"jitter {s['jitter_ratio_median']:.2f}/{s['jitter_ratio_feet']:.2f} lag {s['lag_max']:.2f} "
                  f"feet acc {s['accuracy']['LeftFoot'][0]:.1f}/{s['accuracy']['RightFoot'][0]:.1f}", flush=True)
    return rows


def contacts_rows(work: Path, rows) -> list:
    """Per run (--detections: the stages' run with planting on) its logged keypoints solved again at the
    settings with the contacts from the ankles alone (the rule before the sole models) and from the soles
    (the graph's): the same detections and spline, the contacts alone changed."""
    from nodes.ik_solver import IkSolver

    variant = node_variant(IkSolver.params["plant_blend_s"].default)
    out = []
    for row in rows:
        log = work / f"{row['clip']}_{row['pair'].replace('+', '_')}_video.mcap"
        log = log if log.exists() else log.with_name(f"{log.stem}_on.mcap")
        out.append({"clip": row["clip"], "pair": row["pair"], **{
            label: score(replay(log, row["clip"], variant, soles=label == "soles"), row["clip"])
            for label in ("ankles", "soles")}})
    return out


# ---- the blend (issue #27: the dance's feet jitter with planting) -----------------------------------
BLENDS_SECTION = "Planted feet: the blend in and out (issue #27)"
BLENDS = (0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5)


def _logs(work: Path, clip: str) -> list[tuple[str, Path]]:
    """[(pair, the log of a run of the stages)] in `work`: this bench's (`_on`), bench/contact_errors.py's
    (`_calibration`, planting off: the spline's keypoints are the same), bench/truth.py's (`_stages`) or a
    whole run's."""
    out = []
    for pair in (("cam1", "cam2"), ("cam3", "cam4"), *scored_pairs(clip)):
        tag = f"{clip}_{pair[0]}_{pair[1]}_video"
        for name in (f"{tag}_on.mcap", f"{tag}_calibration.mcap", f"{tag}_stages.mcap", f"{tag}.mcap"):
            if (work / name).is_file() and "+".join(pair) not in [p for p, _ in out]:
                out.append(("+".join(pair), work / name))
                break
    return out


def blend_rows(work: Path, clips=CLIPS) -> list:
    """Per clip and pair with a log in `work`, the logged keypoints solved again (`replay`) unplanted and
    with each blend of BLENDS (the hold speed, the ankle's weight and the drift the modules')."""
    from bench.truth import logged_keypoints

    rows = []
    for clip in clips:
        for pair, log in _logs(work, clip):
            soles = "LeftHeel" in logged_keypoints(log, "spline/keypoints")[0]    # else the contacts are the ankles'
            row = {"clip": clip, "pair": pair, "log": log.name, "soles": soles, "off": score(replay(log, clip), clip),
                   "blends": {}}
            for b in BLENDS:
                row["blends"][str(b)] = score(replay(log, clip, node_variant(b)), clip)
            rows.append(row)
            print(f"{clip} {pair}: " + ", ".join(f"{b} s feet jitter {row['blends'][str(b)]['jitter_ratio_feet']:.2f}"
                                                 for b in BLENDS), file=sys.stderr, flush=True)
    return rows


def choose_blend(rows, clip: str = TUNING_CLIP) -> float:
    """The shortest blend whose travel and sink medians meet their targets on every pair of `clip` whose
    contacts are the soles' (the graph's input now; the longest if none does): a longer blend costs the knees (the leg's fit holds the ankle longer)."""
    mine = [r for r in rows if r["clip"] == clip and r.get("soles", True)]
    for b in BLENDS:
        if all(r["blends"][str(b)]["travel_median"] <= TARGET_TRAVEL_MM and r["blends"][str(b)]["sink_median"] <= TARGET_SINK_MM
               for r in mine):
            return b
    return BLENDS[-1]


def format_blends(data: dict) -> str:
    rows, meta = data["rows"], data["meta"]
    chosen = choose_blend(rows)
    lines = [f"## {BLENDS_SECTION}", "",
             f"`{meta['command']}` ({meta['when']}; {meta['machine']}; load {meta['load']}; {meta['seconds']:.0f} s). "
             "Each log's spline keypoints (graphs/video.yaml's stages, `floor: calibration`, fed logged MediaPipe "
             "detections: cam1+cam2 and cam3+cam4 the soles bench's, /work/notes/det/soles_det, bench/contact_errors.py's "
             "replays; cam1+cam4 and cam2+cam3 the truth bench's, /work/notes/det/final2, replayed the same way) solved again as the ik and limits nodes do "
             "(`replay`), unplanted and with `plant_blend_s` at each of "
             f"{', '.join(map(str, BLENDS))} s (the hold speed, the held ankle's weight and the drift as the modules "
             f"have them), scored against the truth as the section 'Planted feet' (travel beyond the truth's own, "
             f"sink, jitter against the truth's). Chosen on the **walk**: the shortest blend meeting the travel and "
             f"sink targets (<= 10 mm) on its pairs with the soles' contacts (all four here): **{chosen} s**; the **dance** held out.", "",
             "| clip | pair | blend s | travel median mm | sink median mm | jitter / truth's: 13 points, feet | lag frames, "
             "largest | feet median mm (L / R) | knees median mm (L / R) |", "|---|---|---|---|---|---|---|---|---|"]

    def cells(s):
        acc = s["accuracy"]
        return (f"{_f(s['travel_median'])} | {_f(s['sink_median'])} | {_f(s['jitter_ratio_median'], 2)}, "
                f"**{_f(s['jitter_ratio_feet'], 2)}** | {_f(s['lag_max'], 2)} | {_f(acc['LeftFoot'][0])} / "
                f"{_f(acc['RightFoot'][0])} | {_f(acc['LeftKnee'][0])} / {_f(acc['RightKnee'][0])}")

    for r in rows:
        tag = " (tuning)" if r["clip"] == TUNING_CLIP else " (held out)"
        pair = f"{r['pair']}{'' if r.get('soles', True) else ' (ankles)'}"
        lines.append(f"| {r['clip']}{tag} | {pair} | off | {cells(r['off'])} |")
        for b in BLENDS:
            mark = f"**{b}**" if b == chosen else str(b)
            lines.append(f"| {r['clip']}{tag} | {pair} | {mark} | {cells(r['blends'][str(b)])} |")
    lines += ["", "What this says:", *BLENDS_SAYS]
    return "\n".join(lines) + "\n"


# Read from the table above (the run of the date in the section), kept with it.
BLENDS_SAYS = [
    "- The held-out dance's feet jittered 1.84-2.36x the truth's with planting at 0.1 s (target <= 1.2x; "
    "unplanted 1.26-1.43x): a held place eased in and out over 3 frames, where the dancer's foot creeps while "
    "planted, is a jolt at each end. With 0.25 s (the walk's choice) 0.99, 0.96, 0.92 and 1.28x (cam1+cam2, "
    "cam3+cam4, cam1+cam4, cam2+cam3): three of four within the target, all below the unplanted feet's; the 13 "
    "points' median unchanged or lower; its travel -3.3 to 2.0 mm and sink 0.4-6.7 mm (the targets met, as at 0.1 s).",
    "- The walk (tuning): the blend does not change its jitter (0.87-1.12x either way); cam1+cam2's travel beyond "
    "the truth's own was 11.5 mm at 0.1 s (the one walk pair over the 10 mm target): 9.7 mm at 0.25 s (0.2 s: 11.3, "
    "0.3 s: 8.3); the other pairs' 6.1 mm or less, sink 1.5 mm or less. The cost is the knees', with planting "
    "already 0-3 mm worse than unplanted on the walk: 0.0-1.9 mm more at 0.25 s (cam2+cam3's right knee 40.8 -> 42.7 "
    "mm, the most), more the longer the blend (0.5 s: up to 47.5 mm on cam3+cam4's left), so the shortest blend that "
    "meets the targets.",
    "- Planting stays off by default (ik_solver `plant`, the section 'Planted feet'): the default graph's joints do "
    "not depend on the blend, nor on this change's contacts code (MEDIAPIPE_SETTINGS unchanged), so bench/truth.py "
    "was not run again.",
]



# ---- the knees' cost (issue #27: planting no worse than without contacts) ---------------------------
def knee_variants():
    """[(label, replay's variant)]: unplanted, the rule before (the held place, its ankle weighed 30x
    more), its two parts alone, and the ik node's (the held direction at the keypoint's reach)."""
    from motion.body.planting import BLEND_S, DRIFT_M, HOLD_SPEED_M_S
    held = (BLEND_S, HOLD_SPEED_M_S)
    return [("off", None), ("before: the held place, ankle weight 30", (*held, 30.0, DRIFT_M, "held")),
            ("the weight alone (ankles not moved)", (*held, 30.0, DRIFT_M, "none")),
            ("the held place alone (weight 0)", (*held, 0.0, DRIFT_M, "held")),
            ("after: the held direction, the keypoint's reach", (*held, 0.0, DRIFT_M, "kept"))]


def knee_rows(work: Path, clips=CLIPS) -> list:
    """Per clip and pair with a log in `work`, the logged keypoints solved again (`replay`) at each of
    knee_variants, scored as the section 'Planted feet'."""
    rows = []
    for clip in clips:
        for pair, log in _logs(work, clip):
            if pair not in ["+".join(p) for p in scored_pairs(clip)]:
                continue
            row = {"clip": clip, "pair": pair, "log": log.name,
                   "variants": {label: score(replay(log, clip, v), clip) for label, v in knee_variants()}}
            rows.append(row)
            print(f"{clip} {pair}: done", file=sys.stderr, flush=True)
    return rows


def format_knees(rows) -> str:
    lines = ["| clip | pair | planting | travel median mm | sink median mm | jitter / truth's: feet | knees median mm "
             "(L / R) | feet median mm (L / R) | 13 points' mean median mm | the most worse point vs off, mm |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        tag = " (tuning)" if r["clip"] == TUNING_CLIP else " (held out)"
        off = r["variants"]["off"]["accuracy"]
        for label, s in r["variants"].items():
            acc = s["accuracy"]
            d = {p: acc[p][0] - off[p][0] for p in POINTS}
            worst = max(d, key=d.get)
            lines.append(f"| {r['clip']}{tag} | {r['pair']} | {label} | {_f(s['travel_median'])} | {_f(s['sink_median'])} | "
                         f"{_f(s['jitter_ratio_feet'], 2)} | {_f(acc['LeftKnee'][0])} / {_f(acc['RightKnee'][0])} | "
                         f"{_f(acc['LeftFoot'][0])} / {_f(acc['RightFoot'][0])} | "
                         f"{_f(float(np.mean([acc[p][0] for p in POINTS])), 2)} | "
                         f"{'' if label == 'off' else f'{d[worst]:+.1f} ({worst})'} |")
    return "\n".join(lines) + "\n"


# ---- the section ----------------------------------------------------------------------------------
def _f(x, d=1) -> str:
    return "–" if x is None or not np.isfinite(x) else f"{x:.{d}f}"


# What the section's figures say (bench/RESULTS.md, the run of 2026-12-24 16:01 against 09:24's): written
# from that run's tables.
NOTES = (
    "- What changed: the 09:24 run's detections had MediaPipe's 15 keypoints (no heels or toes), so its contacts were the ankles' alone; this run's have 19 and the stages as on main now, which find the contacts from the soles (MEDIAPIPE_SOLES, issue #27's sole models). The before → after cells therefore hold main's other changes since 09:24 too (the off rows moved: walk travel 15.2 → 9.3 mm, jitter 1.59 → 0.89x); the table 'The contacts alone' is the same detections with the ankles' contacts against the soles'.",
    "- Slide (target <= 10 mm beyond the truth's own travel): planting on, the walk's four pairs' medians average 5.8 mm (off 9.3; before 8.7), the held-out dance's -2.2 mm (off 7.7; before 1.1). Met on 3 of 4 walk pairs (cam1+cam2 11.5 mm, before 17.4) and now on all 4 dance pairs (cam3+cam4 -1.3 mm, before 11.4).",
    "- Sink (target <= 10 mm): walk 1.5 mm (off 4.6; before 4.9), dance 2.9 mm (off 8.5; before 7.4): met on all 8 pairs (before the dance's back views cam2+cam3 and cam3+cam4 kept 11-16 mm).",
    "- The contacts alone (same detections, same spline): the soles' contacts change every median by 0.7 mm or less but one: the held-out dance cam2+cam3, sink median 1.0 → 3.6 mm (p90 8.3 → 15.1), travel p90 24.6 → 31.4 mm, its feet 24.8 → 25.5 mm; still within the targets. The walk's knees 0.3 and 0.7 mm worse in cam1+cam2 and cam2+cam3. The tuning walk shows no loss from the new contacts, so no setting was changed: the grid again on the walk's two pairs with logs (cam1+cam2, cam3+cam4) keeps the chosen 0.1 s, 0.3 m/s, 30, 0.03 m (travel 7.2 mm, knees 41.7 against 40.0 off; the hold speed 0.45 m/s travels -1.1 mm but the knees 44.6).",
    "- Accuracy against the truth (13 points' median, mean of the pairs, off → on): walk 26.1 → 26.1 mm, dance 28.2 → 27.6 mm; p95 68.4 → 68.4 and 68.4 → 65.1 mm; the feet 27.8 → 27.8 and 28.4 → 26.4 mm. The walk's knees are 1.4 mm worse on average (40.7 → 42.1; cam1+cam2 and cam2+cam3 2.6-2.8 mm; before 1.2 mm worse), the dance's 1.8 mm better: 'no worse than without contacts' is met but for the walk's knees, as before (the leg's fit weighs the held ankle, PLANT_END_WEIGHT).",
    "- Jitter and lag: without planting the walk's jitter is now 0.89x the truth's and the dance's 1.20x (target <= 1.2x: met, main's smoothing since 09:24). Planting keeps the walk's but raises the dance's: 13 points 1.20 → 1.30x, the feet 1.33 → 2.17x (means of the pairs), the same with the ankles' contacts (feet 1.84-2.30x), so it is the holding's (the held place, its 0.1 s blends and the drift's pieces against a dancer's feet), not the soles'; the swaps' jitter (5.5x) hid it before. Not fixed here: the tuning walk does not show it, and a blend chosen on the held-out dance would not be held out. Lag: largest 0.76 frame on the walk either way; the dance 1.09 → 1.39 frames (cam1+cam4, over the 1-frame target off and on).",
    "- The drift rule (DRIFT_M 0.03 m: a held contact cut where its ankle drifts farther than that from the piece's mean) was added after this bench's first run on the held-out dance (the dancer's left foot, slower than the hold speed for 3.9 s while it swivels, held at one place, 12-44 mm worse in two pairs); 0.03 m is about twice the scatter of a pair's ankle after the spline, chosen so, not on the dance, but the dance is no longer an untouched held-out clip for it.",
    "- The BVH clips (clean ankles, the bench's small noise: 5-15 mm; the 09:24 run's table): the stages already keep the foot within the truth's own travel (negative figures), and planting costs up to 1.5 mm on the feet and knees (07_03, 16_15, 13_32; the jog 16_36 unchanged: its stance ankles roll faster than the hold speed; the Xia walk's feet 0.6 mm better, its knees 1.5 worse) where the clean ankle's roll is the truth: a held foot is the animator's choice there, not a more accurate one.",
    '',
    "**The demo, later the same day** (2026-12-24 10:00-10:10, an ad-hoc run of bench/whole_body.py's functions on main at 74df332: graphs/video.yaml on two held-out pairs of the Pose2Sim demo, each joint against the four cameras' triangulation, median / p95 mm): the knees with planting on → off, cam02+cam03 left 35 / 67 → 38 / 57, right 48 / 152 → 34 / 153; cam01+cam04 left 31 / 65 → 29 / 55, right 27 / 111 → 22 / 111; the feet within 1 mm either way. The person bows in place with both feet planted the whole take, and the held ankles, weighed 30 times the knee in the legs' fit, pull the knees; issue #27 asks for accuracy no worse than without contacts, so `ik.plant` is off by default (was on) until the leg's fit can hold an ankle without moving its knee.",
)


def _arrow(before: str | None, after: str) -> str:
    return after if before is None or before == after else f"{before} → {after}"


def format_section(r: dict, before: dict | None = None) -> str:
    """The section of a run's scores `r`; `before`: an earlier run's, its figures shown `before → after`."""
    meta = r["meta"]
    old = {(x["clip"], x["pair"]): x for x in (before or {}).get("rows", [])}
    L = [f"## {SECTION}", "",
         f"`{meta.get('command', 'python bench/planting.py --write')}`, {meta['when']}; {meta['machine']}; "
         f"{meta['seconds']:.0f} s. " + (f"{meta['inputs']} " if meta.get("inputs") else "") +
         (f"Before → after: the run of {before['meta']['when']} (its own detections) → this one. " if before else "") +
         "graphs/video.yaml on the renders (../shared/data/render, the true calibration, each pair of cameras "
         "60-150 degrees apart), ik_solver `plant` on (`--set ik.plant=true`) and off (the default; the same detections fed to the stages), "
         "the character's joints from motion.bvh against the truth (the measures: bench/planting.py's docstring). "
         f"`plant_blend_s` ({meta['blend_s']} s), the hold speed (motion.body.planting.HOLD_SPEED_M_S, "
         f"{meta['hold_speed']} m/s) and the held ankle's weight in the leg's fit (motion.body.full.PLANT_END_WEIGHT, "
         f"{meta['end_weight']:g}) were chosen on the **{TUNING_CLIP}** (`--tune`); the **dance** is "
         f"held out, but for the drift (motion.body.planting.DRIFT_M, {meta.get('drift')} m): see below.", "",
         "### Feet during the truth's contacts, and the motion", "",
         "| clip | pair | plant | contacts | travel beyond the truth's, mm: median / p90 | sink mm: median / p90 | "
         "jitter / truth's: median, feet | lag frames: largest, feet |",
         "|---|---|---|---:|---|---|---|---|"]
    def cells(s):
        return (str(s["contacts"]), f"{_f(s['travel_median'])} / {_f(s['travel_p90'])}",
                f"{_f(s['sink_median'])} / {_f(s['sink_p90'])}",
                f"{_f(s['jitter_ratio_median'], 2)}, {_f(s['jitter_ratio_feet'], 2)}",
                f"{_f(s['lag_max'], 2)}, {_f(s['lag_feet'], 2)}")

    for row in r["rows"]:
        was = old.get((row["clip"], row["pair"]))
        for label in ("off", "on"):
            now = cells(row[label])
            then = cells(was[label]) if was else (None,) * len(now)
            L.append(f"| {row['clip']}{' (tuning)' if row['clip'] == TUNING_CLIP else ''} | {row['pair']} | {label} | "
                     + " | ".join(_arrow(b, a) for b, a in zip(then, now)) + " |")
    L += ["", "### Accuracy: the character's joints, mm, median / p95 after the per-point offset, off → on", "",
          "| clip | pair | " + " | ".join(POINTS) + " |", "|---|---|" + "---|" * len(POINTS)]
    for row in r["rows"]:
        was = old.get((row["clip"], row["pair"]))
        for run, x in ((("before", was), ("after", row)) if was else (("", row),)):
            a, b = x["off"]["accuracy"], x["on"]["accuracy"]
            L.append(f"| {row['clip']} | {row['pair']}{' ' + run if run else ''} | " + " | ".join(
                f"{a[p][0]:.0f}/{a[p][1]:.0f} → {b[p][0]:.0f}/{b[p][1]:.0f}" for p in POINTS) + " |")
    if r.get("contacts"):
        L += ["", "### The contacts alone: ankles (the rule before the sole models) → soles (the graph's), planting on", "",
              "Each run's logged spline keypoints solved again by the nodes' functions (`replay`) at the settings, the "
              "contacts found from the ankles alone or from the soles: the same detections, the contacts alone changed.", "",
              "| clip | pair | travel median / p90 mm | sink median / p90 mm | feet median mm | "
              "knees median mm | 13 points median mm |", "|---|---|---|---|---|---|---|"]
        for x in r["contacts"]:
            def g(label, x=x):
                s = x[label]
                acc = s["accuracy"]
                return (f"{_f(s['travel_median'])} / {_f(s['travel_p90'])}", f"{_f(s['sink_median'])} / {_f(s['sink_p90'])}",
                        _f(np.mean([acc[p][0] for p in ("LeftFoot", "RightFoot")])),
                        _f(np.mean([acc[p][0] for p in ("LeftKnee", "RightKnee")])),
                        _f(np.median([acc[p][0] for p in POINTS])))
            L.append(f"| {x['clip']} | {x['pair']} | " + " | ".join(
                f"{b} → {a}" for b, a in zip(g("ankles"), g("soles"))) + " |")
    if r.get("bvh"):
        L += ["", "### The BVH clips with the bench's noise (the offline stages in one process; seeds averaged), "
              "off → on", "",
              "Truth contacts: the clean ankle within 5 cm of its planted level and slower than 0.5 m/s "
              "(bench.contacts.bvh_truth); the truth's points are the clean keypoints (no detector offset).", "",
              "| clip | contacts | travel beyond the truth's, mm (median) | sink mm (median) | jitter / truth's, median "
              "| lag frames, largest | feet median mm | knees median mm |", "|---|---:|---|---|---|---|---|---|"]
        for clip in dict.fromkeys(x["clip"] for x in r["bvh"]):
            xs = [x for x in r["bvh"] if x["clip"] == clip]

            def m(label, key, xs=xs):
                return float(np.nanmean([x[label][key] if x[label][key] is not None else np.nan for x in xs]))

            def acc(label, pts, xs=xs):
                return float(np.mean([np.mean([x[label]["accuracy"][p][0] for p in pts]) for x in xs]))
            L.append(f"| {clip} ({xs[0]['fps']:.0f} fps) | {xs[0]['on']['contacts']} | "
                     f"{_f(m('off', 'travel_median'))} → {_f(m('on', 'travel_median'))} | "
                     f"{_f(m('off', 'sink_median'))} → {_f(m('on', 'sink_median'))} | "
                     f"{_f(m('off', 'jitter_ratio_median'), 2)} → {_f(m('on', 'jitter_ratio_median'), 2)} | "
                     f"{_f(m('off', 'lag_max'), 2)} → {_f(m('on', 'lag_max'), 2)} | "
                     f"{_f(acc('off', ('LeftFoot', 'RightFoot')))} → {_f(acc('on', ('LeftFoot', 'RightFoot')))} | "
                     f"{_f(acc('off', ('LeftKnee', 'RightKnee')))} → {_f(acc('on', ('LeftKnee', 'RightKnee')))} |")
    if r.get("tune"):
        L += ["", f"### Choosing the settings on the {TUNING_CLIP} (the logged keypoints solved again; means over its pairs)", "",
              "| plant_blend_s, hold speed m/s, ankle weight, drift m | travel median mm | sink median mm | jitter median, feet "
              "| lag largest | feet median mm | knees median mm |",
              "|---|---|---|---|---|---|---|"]
        for v, s in r["tune"]:
            label = ("off" if v is None else f"{v[0]}, {'whole contact' if v[1] is None else v[1]}, {v[2]:g}, "
                     f"{'one place' if v[3] is None else v[3]}")
            L.append(f"| {label} | {_f(s['travel_median'])} | {_f(s['sink_median'])} | "
                     f"{_f(s['jitter_ratio_median'], 2)}, {_f(s['jitter_ratio_feet'], 2)} | {_f(s['lag_max'], 2)} | "
                     f"{_f(s['feet'])} | {_f(s['knees'])} |")
    L += ["", "What this says:", *r.get("notes", NOTES)]
    return "\n".join(L) + "\n"


def _mean_rows(rows) -> list:
    """[(blend, {measure: mean over the pairs})] of tune's rows."""
    out = []
    for variant in (None,) + VARIANTS:
        ss = [s for _, v, s in rows if v == variant]
        m = {k: float(np.nanmean([s[k] for s in ss])) for k in ("travel_median", "sink_median", "jitter_ratio_median",
                                                                  "jitter_ratio_feet", "lag_max")}
        for key, pts in (("feet", ("LeftFoot", "RightFoot")), ("knees", ("LeftKnee", "RightKnee"))):
            m[key] = float(np.mean([np.mean([s["accuracy"][p][0] for p in pts]) for s in ss]))
        out.append((variant, m))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=None, help="keep the runs here (default: a temporary folder)")
    ap.add_argument("--clips", default=",".join(CLIPS))
    ap.add_argument("--pairs", default="", help="only these pairs (cam1+cam4,cam2+cam3; default: every scored pair)")
    ap.add_argument("--tune", action="store_true", help="the settings' grid on the walk's runs in --work")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--from-json", type=Path, default=None)
    ap.add_argument("--write", action="store_true")
    ap.add_argument("--before", type=Path, default=None, help="an earlier run's --json: its figures shown before → after")
    ap.add_argument("--contacts", action="store_true",
                    help="with --from-json and --work: add the contacts' rows (ankles alone against the soles) to the json")
    ap.add_argument("--detections", type=Path, default=None,
                    help="a folder of earlier whole runs (`{clip}_{cam}_{cam}_video.mcap`): their logged detections "
                         "fed to the stages, planting on and off (MediaPipe not run); pairs without a run left out")
    ap.add_argument("--no-bvh", action="store_true", help="leave the BVH clips out")
    ap.add_argument("--no-tune", action="store_true", help="leave the settings' grid out")
    ap.add_argument("--blends", action="store_true",
                    help=f"the blend's grid on the logs in --work (walk: chosen; dance: held out); writes {BLENDS_SECTION!r}")
    ap.add_argument("--bvh-only", type=Path, default=None,
                    help="add the BVH clips' rows to this --json's scores (the renders not run again)")
    ap.add_argument("--knees", action="store_true",
                    help="the knees' cost: the logs in --work solved again unplanted, planted as before and as the ik node does")
    a = ap.parse_args(argv)
    if a.knees:
        rows = json.loads(a.from_json.read_text()) if a.from_json else knee_rows(a.work, [c for c in a.clips.split(",") if c])
        if a.json:
            a.json.write_text(json.dumps(rows, indent=1))
        print(format_knees(rows))
        return 0
    if a.blends:
        if a.from_json:
            data = json.loads(a.from_json.read_text())
        else:
            t0 = datetime.datetime.now()
            rows = blend_rows(a.work, [c for c in a.clips.split(",") if c])
            data = {"rows": rows, "meta": {
                "when": t0.strftime("%Y-%m-%d %H:%M"), "machine": results.machine(),
                "load": " ".join(f"{x:.1f}" for x in os.getloadavg()),
                "seconds": (datetime.datetime.now() - t0).total_seconds(),
                "command": "python bench/planting.py " + " ".join(argv if argv is not None else sys.argv[1:])}}
            if a.json:
                a.json.write_text(json.dumps(data, indent=1))
        results.print_and_write(BLENDS_SECTION, format_blends(data), a.write)
        return 0
    if a.bvh_only:
        r = json.loads(a.bvh_only.read_text())
        r["bvh"] = bvh_rows()
        a.bvh_only.write_text(json.dumps(r, indent=1))
        results.print_and_write(SECTION, format_section(r), a.write)
        return 0
    if a.tune:
        rows = tune(a.work)
        for variant, m in _mean_rows(rows):
            print(variant, {k: round(v, 2) for k, v in m.items()})
        return 0
    if a.from_json:
        r = json.loads(a.from_json.read_text())
        if a.contacts:
            r["contacts"] = contacts_rows(a.work, r["rows"])
            a.from_json.write_text(json.dumps(r, indent=1))
    else:
        from motion.body.planting import DRIFT_M, HOLD_SPEED_M_S
        from nodes.ik_solver import IkSolver

        t0 = datetime.datetime.now()
        rows = []
        with tempfile.TemporaryDirectory() as tmp:
            work = a.work or Path(tmp)
            work.mkdir(parents=True, exist_ok=True)
            for clip in [c for c in a.clips.split(",") if c]:
                for pair in scored_pairs(clip):
                    if a.pairs and "+".join(pair) not in a.pairs.split(","):
                        continue
                    if a.detections and not (a.detections / f"{clip}_{pair[0]}_{pair[1]}_video.mcap").exists():
                        print(f"{clip} {'+'.join(pair)}: no run in {a.detections}, left out", file=sys.stderr)
                        continue
                    both = run_both(clip, pair, work, a.detections)
                    rows.append({"clip": clip, "pair": "+".join(pair), **both})
                    print(f"{clip} {'+'.join(pair)}: travel {both['off']['travel_median']:.1f} -> "
                          f"{both['on']['travel_median']:.1f} mm", file=sys.stderr, flush=True)
            tuned = _mean_rows(tune(work)) if TUNING_CLIP in a.clips and not a.no_tune else []
        r = {"rows": rows, "tune": tuned, "bvh": [] if a.no_bvh else bvh_rows(), "meta": {
            "when": t0.strftime("%Y-%m-%d %H:%M"), "machine": results.machine(),
            "seconds": (datetime.datetime.now() - t0).total_seconds(),
            "blend_s": IkSolver.params["plant_blend_s"].default, "hold_speed": HOLD_SPEED_M_S,
            "end_weight": 0.0, "reach": "kept", "drift": DRIFT_M}}
        if a.json:
            a.json.write_text(json.dumps(r, indent=1))
    before = json.loads(a.before.read_text()) if a.before else None
    results.print_and_write(SECTION, format_section(r, before), a.write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
