"""Smooth without lag (issue #27): where the video graph's jitter comes from, the spline's cut-off chosen, before and after.

The renders (../shared/data/render walk and dance, the pairs 60-150 degrees apart), graphs/video.yaml's
runs as bench/truth.py logs them (`--work`: every stage's topic and the run's motion.bvh), scored
against the truth with bench/planting.py's measures: jitter = each point's RMS acceleration against
the truth's (the 13 points' median ratio; target <= 1.2), lag = the largest over the points of the
velocity cross-correlation's peak shift (frames; target <= 1), accuracy = bench/truth.py's per-point
median and p95 mm after one constant offset per point (the mean of the 13 points' figures here).

1. Stages: each stage's logged points (triangulate ... limits, then the BVH) of the runs in `--work`.
2. The grid: each run's logged `lengths/keypoints` (what reaches the spline) fitted again in this
   process by the stages' own functions (motion.curves.splines.fit_positions at each cut-off or GCV,
   motion.body.full.solve_full_body on the run's body, limit_and_refit_full with and without
   `hold_world`), the character's points by forward kinematics (the same figures as the run's BVH:
   checked for GCV against the logged runs). The cut-off is chosen on the **walk** (the lowest mean
   of the points' medians among those with every walk pair at most 1.2x); the dance is held out.
3. Before/after: two bench/truth.py `--detections` replays (main's stages and this branch's, the same
   logged detections), their motion.bvh scored.

    python bench/smoothing.py --work DIR                           # 1 and 2 on DIR's runs
    python bench/smoothing.py --work DIR --no-grid --json J        # 1 alone: today's stages (a few seconds)
    python bench/smoothing.py --work DIR --before A --after B --write   # ... and 3, into bench/RESULTS.md
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import datetime
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402
from bench.planting import accuracy, jitter, lag_frames  # noqa: E402
from bench.renders import FPS, RENDER  # noqa: E402
from bench.truth import FULL_STAGES, TURNED, _blocks, body_points, load_truth, logged_keypoints, stage_points  # noqa: E402
from bench.whole_body import POINTS, run_joints  # noqa: E402
from motion.body.full import HUMANOID_JOINTS, JOINT_KEYPOINTS, full_body_fk, limit_and_refit_full, \
    solve_full_body  # noqa: E402
from motion.body.model import rotation_about_y  # noqa: E402
from motion.curves.splines import fit_positions  # noqa: E402

SECTION = "Smooth without lag"
TUNING_CLIP, HELD_OUT = "walk", "dance"
PAIRS = ("cam1_cam2", "cam1_cam4", "cam2_cam3", "cam3_cam4")     # 60-150 degrees apart (bench/truth.py)
CUTOFFS = (None, 8.0, 6.0, 5.5, 5.0, 4.5, 4.0, 3.5, 3.0)           # None: GCV
TARGET_JITTER, TARGET_LAG = 1.2, 1.0
MAX_GAP_S = 0.5            # graphs/video.yaml's spline max_gap_s
# The limit stage as graphs/video.yaml sets it (its hinge clamp), so the grid's limits are the graph's
LIMITS = results.graph_params("video.yaml", "limits", ["hinge_clamp_deg"])


def _log(work: Path, clip: str, pair: str) -> Path:
    """A run's log in `work`: bench/truth.py's whole run (`{tag}.mcap`) or its replay (`{tag}_stages.mcap`)."""
    for name in (f"{clip}_{pair}_video.mcap", f"{clip}_{pair}_video_stages.mcap"):
        if (work / name).exists():
            return work / name
    raise FileNotFoundError(f"no run of {clip} {pair} in {work} (bench/truth.py --work)")


def _turned_back(pts: np.ndarray, summary: dict) -> np.ndarray:
    return (pts / (summary.get("scale") or 1.0)) @ rotation_about_y(summary.get("heading_deg") or 0.0)


def measures(pts: np.ndarray, clip: str) -> dict:
    """jitter ratios (13,), their median, the largest |lag|, the points' mean median and p95 (mm)."""
    truth = load_truth(RENDER / clip)
    ratio = jitter(pts) / jitter(truth)
    lags = np.array([lag_frames(pts[:, k], truth[:, k]) for k in range(len(POINTS))])
    acc = accuracy(pts, truth)
    return {"ratios": ratio.tolist(), "jitter": float(np.nanmedian(ratio)), "lag": float(np.nanmax(np.abs(lags))),
            "median": float(np.mean([v[0] for v in acc.values()])), "p95": float(np.mean([v[1] for v in acc.values()]))}


# ---- 1. the stages ----------------------------------------------------------------------------------
def stage_rows(work: Path, clip: str) -> dict:
    """{pair: {stage: measures}} of the logged runs' stages and BVH."""
    frames = len(load_truth(RENDER / clip))
    out = {}
    for pair in PAIRS:
        log = _log(work, clip, pair)
        summary = json.loads((log.with_suffix("") / "summary.json").read_text())
        blocks = _blocks(log, [t for _, t in FULL_STAGES])
        row = {}
        for name, topic in FULL_STAGES:
            pts = body_points(blocks[topic], frames) if topic.endswith("/body") else stage_points(blocks[topic], frames, 13)[0]
            row[name] = measures(_turned_back(pts, summary) if name in TURNED else pts, clip)
        row["bvh"] = measures(run_joints(log.with_suffix(""), summary, frames, True), clip)
        out[pair] = row
    return out


# ---- 2. the grid: the logged keypoints fitted and solved again ---------------------------------------
def replay(log: Path, clip: str, cutoff_hz: float | None, hold_world: bool = True, robust_k: float = 0.0) -> np.ndarray:
    """(T, 13, 3) the character's points from a run's logged lengths/keypoints: the spline at
    `cutoff_hz` (None: GCV; `robust_k` its Huber weights, 0 none), the full-body solve on the run's body,
    the limit stage; turned back."""
    names, t, pos, valid, body = logged_keypoints(log, "lengths/keypoints")
    kw = {"robust_k": robust_k} if cutoff_hz is None else {"cutoff_hz": cutoff_hz, "robust_k": robust_k}
    fitted, ok = fit_positions(t, pos, valid, t, max_gap_s=MAX_GAP_S, **kw)
    sol = solve_full_body(fitted, ok, body, names)
    rot, _, _ = limit_and_refit_full(t, sol.rotations, sol.valid, max_gap_s=0.25, hold_world=hold_world, **LIMITS)
    X = full_body_fk(sol.root_position, rot, body)
    out = np.full((len(load_truth(RENDER / clip)), len(POINTS), 3), np.nan)
    rows = np.rint(t * FPS).astype(int)
    for j, joint in enumerate(HUMANOID_JOINTS):
        if joint in JOINT_KEYPOINTS:
            out[rows, POINTS.index(JOINT_KEYPOINTS[joint])] = X[:, j]
    return _turned_back(out, json.loads((log.with_suffix("") / "summary.json").read_text()))


def grid_rows(work: Path) -> list[dict]:
    rows = []
    for clip in (TUNING_CLIP, HELD_OUT):
        for hold_world in (False, True):
            for fc in CUTOFFS:
                per = [measures(replay(_log(work, clip, p), clip, fc, hold_world), clip) for p in PAIRS]
                rows.append({"clip": clip, "cutoff_hz": fc, "hold_world": hold_world, "pairs": per})
                print(f"{clip} {fc or 'GCV'} hold_world={hold_world}: jitter "
                      + " ".join(f"{m['jitter']:.2f}" for m in per)
                      + f" median {np.mean([m['median'] for m in per]):.1f} p95 {np.mean([m['p95'] for m in per]):.1f}",
                      file=sys.stderr, flush=True)
    return rows


def choose(rows: list[dict]):
    """The walk's cut-off (hold_world on): the lowest mean median of those with every pair <= 1.2x."""
    ok = [r for r in rows if r["clip"] == TUNING_CLIP and r["hold_world"] and r["cutoff_hz"] is not None
          and all(m["jitter"] <= TARGET_JITTER for m in r["pairs"])]
    return min(ok, key=lambda r: np.mean([m["median"] for m in r["pairs"]]))["cutoff_hz"] if ok else None


# ---- 3. before / after ------------------------------------------------------------------------------
def run_rows(work: Path) -> dict:
    """{(clip, pair): measures} of the BVHs of a bench/truth.py run folder."""
    out = {}
    for clip in (TUNING_CLIP, HELD_OUT):
        frames = len(load_truth(RENDER / clip))
        for pair in PAIRS:
            folder = _log(work, clip, pair).with_suffix("")
            summary = json.loads((folder / "summary.json").read_text())
            out[f"{clip} {pair}"] = measures(run_joints(folder, summary, frames, True), clip)
    return out


# ---- the section ------------------------------------------------------------------------------------
def _mean(per, key):
    return float(np.mean([m[key] for m in per]))


def format_section(r: dict) -> str:
    meta = r["meta"]
    L = [f"## {SECTION}", "",
         f"`python bench/smoothing.py --work DIR --before A --after B --write`, {meta['when']}; {meta['machine']}. "
         "graphs/video.yaml on the renders (../shared/data/render, the true calibration, the four pairs 60-150 "
         "degrees apart), scored against the truth (bench/smoothing.py's docstring): jitter = the 13 points' "
         "median of each point's RMS acceleration over the truth's (target <= 1.2), lag = the largest over the "
         "points of the velocity cross-correlation's shift (frames, target <= 1), median / p95 = the 13 points' "
         "mean of bench/truth.py's per-point median and p95 mm after the per-point offset. The spline's cut-off "
         f"was chosen on the **{TUNING_CLIP}**; the **{HELD_OUT}** is held out (but for `hold_world`, see below).", ""]
    if r.get("before"):
        L += ["### Before (main) and after (this change): the same logged detections replayed through the stages "
              "(bench/truth.py --detections), motion.bvh scored", "",
              "| clip | pair | jitter before → after | lag frames before → after | median mm before → after | "
              "p95 mm before → after |", "|---|---|---|---|---|---|"]
        for clip in (TUNING_CLIP, HELD_OUT):
            keys = [k for k in r["before"] if k.startswith(clip + " ")]
            for k in keys:
                b, a = r["before"][k], r["after"][k]
                L.append(f"| {clip}{' (tuning)' if clip == TUNING_CLIP else ' (held out)'} | {k.split()[1].replace('_', '+')} | "
                         f"{b['jitter']:.2f} → {a['jitter']:.2f} | {b['lag']:.2f} → {a['lag']:.2f} | "
                         f"{b['median']:.1f} → {a['median']:.1f} | {b['p95']:.1f} → {a['p95']:.1f} |")
            bb, aa = [r["before"][k] for k in keys], [r["after"][k] for k in keys]
            L.append(f"| {clip} | mean (lag: largest) | {_mean(bb, 'jitter'):.2f} → {_mean(aa, 'jitter'):.2f} | "
                     f"{max(m['lag'] for m in bb):.2f} → {max(m['lag'] for m in aa):.2f} | "
                     f"{_mean(bb, 'median'):.1f} → {_mean(aa, 'median'):.1f} | {_mean(bb, 'p95'):.1f} → {_mean(aa, 'p95'):.1f} |")
        L += [""]
    L += ["### Where the jitter comes from: each stage's points (main's runs), jitter ratio median per pair", "",
          "| clip | pair | " + " | ".join(n for n, _ in FULL_STAGES) + " | BVH | lag, BVH | worst point, BVH |",
          "|---|---|" + "---:|" * (len(FULL_STAGES) + 2) + "---|"]
    for clip in (TUNING_CLIP, HELD_OUT):
        for pair, row in r["stages"][clip].items():
            worst = int(np.nanargmax(row["bvh"]["ratios"]))
            L.append(f"| {clip} | {pair.replace('_', '+')} | " + " | ".join(f"{row[n]['jitter']:.2f}" for n, _ in FULL_STAGES)
                     + f" | {row['bvh']['jitter']:.2f} | {row['bvh']['lag']:.2f} | "
                     f"{POINTS[worst]} {row['bvh']['ratios'][worst]:.2f} |")
    if not r.get("grid"):
        return "\n".join(L) + "\n"
    L += ["", "### The grid: the logged keypoints fitted and solved again (means over the four pairs; lag: the largest)", "",
          "| clip | spline | hold_world | jitter per pair | jitter mean | lag | median mm | p95 mm |",
          "|---|---|---|---|---:|---:|---:|---:|"]
    for g in r["grid"]:
        per = g["pairs"]
        mark = " **chosen**" if g["cutoff_hz"] == r["chosen"] and g["hold_world"] else ""
        spline = "GCV" if g["cutoff_hz"] is None else f"{g['cutoff_hz']:g} Hz"
        L.append(f"| {g['clip']} | {spline}{mark} | "
                 f"{'on' if g['hold_world'] else 'off'} | " + " ".join(f"{m['jitter']:.2f}" for m in per)
                 + f" | {_mean(per, 'jitter'):.2f} | {max(m['lag'] for m in per):.2f} | {_mean(per, 'median'):.1f} | "
                 f"{_mean(per, 'p95'):.1f} |")
    L += ["", *NOTES]
    return "\n".join(L) + "\n"


# What the figures say (written from the run of 2026-12-24 12:04; bench/RESULTS.md).
NOTES = (
    ("The runs: A and B are `python bench/truth.py --clips walk,dance --pairs cam1+cam2,cam1+cam4,cam2+cam3,cam3+cam4 "
     "--graphs video --detections RUNS --work A` from main (b24653b) and from this change, back to back (2026-12-24 "
     "11:58-12:00 and 12:00-12:03), RUNS the logged detections of main's bench/truth.py run of 10:13 (MediaPipe not run again); "
     "DIR = A (the stages' logged topics and the grid's input, the same upstream of the spline on both)."),
    "",
    "What this says:",
    ("- Where the walk's jitter came from: the spline. Its output was already 1.37-1.54x the truth's, and the IK, "
     "the limits and the BVH add at most 0.27 to it. GCV chose too little smoothing: on the walk's lengths keypoints "
     "it chose a cut-off of 7.4 Hz (median over points and pairs; p25-p75 6.2-9.3 Hz), because the detector's error "
     "is correlated from frame to frame (the triangulated points' error against the truth: lag-1 autocorrelation "
     "0.80, each point's mean offset removed), and GCV takes a smooth error for motion. A fixed cut-off at 4.5 Hz "
     "(the lowest mean median of the walk's grid, every walk pair at most 1.2x) gives 0.91x, lag 0.76 frame at most, "
     "and better accuracy (median 28.2 -> 27.7 mm, p95 93.8 -> 84.3). It also takes some real acceleration away: the "
     "truth itself through the 4.5 Hz spline keeps 0.66 of its RMS acceleration (walk; dance 0.87)."),
    ("- Where the dance's 5.6x came from: the limit stage on the two back-view pairs (cam2+cam3 3.7 -> 5.9, "
     "cam3+cam4 3.1 -> 13.0 between ik and the BVH). In cam2+cam3 the detector's hips, knees and ankles are "
     "labelled the wrong way round in frames 20-27 (after the lengths stage each left point is 2-13 cm from the "
     "truth's right one and 11-42 cm from its own), the IK turns the pelvis by 90-150° in frames 16-30 to follow, the "
     "knees bend backwards there, the limit stage rejects the legs and holds them in their local angles, and the "
     "held legs swing round with the turned pelvis: the ankles stepped 0.26-0.40 m in one frame at its ends. The "
     "held limb now keeps the world rotation of the frame it holds (motion.body.full, `hold_world`, the default): "
     "dance median 31.8 -> 30.7 mm, p95 92.0 -> 85.9 at 4.5 Hz (left ankle 40.3 -> 30.0 mm), the walk within "
     "0.4 mm (p95 83.9 -> 84.3). It was found on the dance, so the dance is not an untouched held-out clip for it."),
    ("- Before -> after on the same detections: walk (tuning) jitter 1.52 -> 0.91x (every pair <= 0.95), lag "
     "<= 0.76 frame, median 28.2 -> 27.7 mm, p95 93.8 -> 84.3 mm; dance (held out) 5.62 -> 1.41x (three pairs "
     "1.01-1.16, cam2+cam3 2.35), median 32.7 -> 30.7 mm, p95 104.2 -> 85.9 mm. Per point (mean over the pairs), "
     "the walk's medians are 0.4-0.9 mm worse at the head, right hand, right elbow and right foot (the right hand "
     "2.1 mm on cam1+cam4), better at the nine others; every point's p95 is better on both clips (walk left foot "
     "-34 mm, right hand -22 mm); on the dance every median is better but the left hip's (+0.4 mm)."),
    ("- Not met: the dance's lag is 1.10 frame at most (cam1+cam4's left foot, the output 1.1 frames *early*, "
     "already 1.5 frames in the triangulated points: the dancer's nearly still foot gives the correlation little "
     "to hold; the other pairs' largest 0.56-0.73 frame). Per point the walk's right hand and right "
     "elbow keep 1.65x and 1.45x (mean over the pairs; the median over the points is the measure above): on "
     "cam3+cam4 the IK turns the near-straight right arm's bend plane over in frames 21-23 (elbow -54° to +36°, "
     "the upper arm turned by 123°), the limit stage holds it across, and the hand steps 0.3 m. Clamping such "
     "elbows up to 45° or more past their range (hinge_clamp_deg, now 30) takes the right hand to 1.22x but its p95 "
     "from 119 to 132 mm, so it stays. The dance's cam2+cam3 (2.35x) is the legs' left/right labels (above): "
     "upstream of the smoothing."),
    ("- Tried and not kept: a 0.2 s smoothstep crossover where a hold switches from one end's pose to the other's "
     "(cam2+cam3 2.35 -> 2.04x) cost p95 on both clips (walk right hand 119 -> 132 mm, dance left foot 91 -> 170 mm). "
     "graphs/video_seed.yaml (the seed's body) and the live graphs (6 Hz) keep their smoothing."),
    ("- The Pose2Sim demo (held out; against its four cameras' triangulation, a consistency check, not the truth; "
     "an ad-hoc run of bench/whole_body.py's functions, graphs/video.yaml from this change and then from main, "
     "2026-12-24 12:11-12:16): the 13 points' mean median / p95 mm, main -> this change: cam01+cam02 "
     "26.4 / 61.9 -> 26.2 / 57.8, cam01+cam04 19.1 / 52.4 -> 19.2 / 52.0, cam02+cam04 27.3 / 72.6 -> 27.7 / 70.4 "
     "(its worst single change: cam02+cam04's right knee p95 116 -> 124 mm)."),
)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, required=True, help="a bench/truth.py --work folder of graphs/video.yaml runs")
    ap.add_argument("--before", type=Path, default=None, help="a bench/truth.py --work folder: the stages before")
    ap.add_argument("--after", type=Path, default=None, help="... and after the change")
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    ap.add_argument("--from-json", type=Path, default=None, help="format these figures instead of computing them")
    ap.add_argument("--write", action="store_true", help=f"write the {SECTION!r} section of bench/RESULTS.md")
    ap.add_argument("--no-grid", action="store_true", help="the stages (and before/after) only: no grid")
    args = ap.parse_args(argv)
    if args.write and args.no_grid:
        ap.error("--write needs the grid (the section's notes are the grid's): drop --no-grid")
    if args.from_json:
        r = json.loads(args.from_json.read_text())
    else:
        t0 = datetime.datetime.now()
        r = {"stages": {c: stage_rows(args.work, c) for c in (TUNING_CLIP, HELD_OUT)},
             "grid": [] if args.no_grid else grid_rows(args.work)}
        r["chosen"] = choose(r["grid"])
        if args.before and args.after:
            r["before"], r["after"] = run_rows(args.before), run_rows(args.after)
        r["meta"] = {"when": t0.strftime("%Y-%m-%d %H:%M"), "machine": results.machine(),
                     "seconds": (datetime.datetime.now() - t0).total_seconds()}
        if args.json:
            args.json.write_text(json.dumps(r, indent=1))
    results.print_and_write(SECTION, format_section(r), args.write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
