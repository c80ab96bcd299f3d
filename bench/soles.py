"""Benchmark of the heels and toes through the video graph (issue #27): contacts and the floor from the
soles MediaPipe sees (29-32) against the ankles alone, on the renders, against their truth.

For each clip (../shared/data/render: walk, dance) and pair of cameras, graphs/video.yaml as a user runs
it with the render's true calibration (bench/truth.py's command line), once whole (MediaPipe in the
graph, `floor: calibration`), then its stages alone fed that run's logged detections (bench.truth.
replay_stages) with `scaler.floor=feet`, on the true calibration and on one whose world is raised by
50 mm and tilted by 3 degrees (the calibration's floor not the person's: bench.contacts.raise_and_tilt).

- contacts: contacts.csv (heels and toes where the take has them) and, on the same run's effectors.csv,
  the ankles alone (motion.body.contacts.foot_contacts, ANKLE_SETTINGS) against the truth's
  (bench.contacts.render_truth: a sole vertex within 5 cm of the floor and slower than 0.5 m/s);
  per-frame precision, recall, F1;
- the floor: summary.json's floor (the scaler's, from the soles) and, on the scaler's input of the same
  run (outliers/keypoints, logged), find_floor from the ankles alone (the scaler's way before the soles:
  the planted ankles lowered by 0.08 m); the error is the largest height difference between the found
  plane and the true one over the truth's planted ankles' places (bench.contacts.floor_error_mm);
  `floor: calibration` on the raised and tilted world keeps the calibration's, off by the raise and tilt.

The contact settings and SOLE_POINT_HEIGHT_M were chosen on render/walk (bench/contacts.py); render/dance
is held out.

    python bench/soles.py                      # prints the section
    python bench/soles.py --write              # ... and writes it in bench/RESULTS.md
    python bench/soles.py --work DIR --reuse   # keep the runs in DIR; reuse the whole runs' detections there
    python bench/soles.py --detections /tmp/tb/final2   # earlier runs' logged detections (bench/truth.py --work)
    python bench/soles.py --pairs cam3+cam4 --json b.json; python bench/soles.py --from-json a.json,b.json --write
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
from bench.accuracy import launch_graph  # noqa: E402
from bench.contacts import floor_error_mm, raise_and_tilt, render_points, render_truth  # noqa: E402
from bench.renders import FPS, RENDER  # noqa: E402
from bench.truth import DETECTION_TOPICS, GRAPHS, _blocks, _graph_sets, detections_of, replay_stages  # noqa: E402
from motion.body.contacts import FloorPlane, contact_scores, find_floor, foot_contacts, foot_points  # noqa: E402
from motion.body.model import rotation_about_y  # noqa: E402
from motion.capture.multiview import load_camera_group  # noqa: E402
from motion.formats.tables import parse_positions_csv  # noqa: E402

SECTION = "Heels and toes through the video graph"
CLIPS = ("walk", "dance")
PAIRS = (("cam1", "cam2"), ("cam3", "cam4"))
TUNING_CLIP = "walk"


def tilted_calibration(clip_dir: Path, out: Path, R: np.ndarray | None = None, lift: np.ndarray | None = None) -> Path:
    """The render's calibration in a world where a true point p is R·p + lift (default: the raised and
    tilted world of bench.contacts.raise_and_tilt)."""
    if R is None:
        R, lift, _ = raise_and_tilt()
    group = load_camera_group(clip_dir / "calib.yaml")
    first = group.cameras[0]
    group.with_world(R @ first.R.T, R @ first.centre() + lift).save(out)
    return out


def run_contacts(out: Path, frames: int) -> np.ndarray:
    """(T, 2) contacts.csv's planted frames (False where not written or unknown)."""
    found = np.zeros((frames, 2), bool)
    for line in (out / "contacts.csv").read_text().splitlines()[1:]:
        t, left, right = line.split(",")
        k = int(round(float(t) * FPS))
        if 0 <= k < frames:
            found[k] = [left == "1", right == "1"]
    return found


def ankle_contacts(out: Path, frames: int) -> np.ndarray:
    """(T, 2) the ankles-only contacts of the run's effectors.csv (what contacts.csv was before the soles)."""
    t, pos, _, _ = parse_positions_csv((out / "effectors.csv").read_text(), str(out / "effectors.csv"))
    c = foot_contacts(t, pos[:, 3:5])
    found = np.zeros((frames, 2), bool)
    k = np.rint(t * FPS).astype(int)
    inside = (k >= 0) & (k < frames)
    found[k[inside]] = c.planted[inside]
    return found


def scaler_input(log: Path):
    """(times, names, positions (T, K, 3) NaN where invalid) of the run's outliers/keypoints."""
    msgs = _blocks(log, ["outliers/keypoints"])["outliers/keypoints"]
    names = list(msgs[0].names)
    t = np.concatenate([np.asarray(m.stamps) for m in msgs])
    pos = np.concatenate([np.where(np.asarray(m.valid)[..., None], np.asarray(m.positions), np.nan) for m in msgs])
    return t, names, pos


def floor_scores(out: Path, log: Path, true_floor: FloorPlane, feet_world: np.ndarray, planted: np.ndarray) -> dict:
    """The run's floor (summary.json, the scaler's turned world) and find_floor's from the soles and from the
    ankles alone on its logged input (the world's), each's error mm against `true_floor` over the truth's
    planted feet (`feet_world` (T, 2, 3) in the run's world)."""
    summary = json.loads((out / "summary.json").read_text())
    turn = rotation_about_y(summary.get("heading_deg") or 0.0)        # world -> the scaler's turned world
    true_turned = FloorPlane(turn @ true_floor.normal, true_floor.d)
    feet_turned = feet_world @ turn.T
    found = summary.get("floor") or {}
    row = {"from": found.get("from"), "sole_points": found.get("sole_points")}
    row["graph_mm"] = floor_error_mm(FloorPlane.from_summary(found), true_turned, feet_turned, planted) \
        if found.get("from") == "feet" else floor_error_mm(FloorPlane.level(), true_turned, feet_turned, planted)
    row["graph_tilt_deg"] = found.get("tilt_deg", 0.0)
    t, names, pos = scaler_input(log)
    feet, heels, toes = foot_points(names, pos)
    soles, _ = find_floor(t, feet, heels, toes)
    ankles, _ = find_floor(t, feet)
    k = np.rint(t * FPS).astype(int)
    row["soles_mm"] = floor_error_mm(soles, true_floor, feet_world[k], planted[k])
    row["ankles_mm"] = floor_error_mm(ankles, true_floor, feet_world[k], planted[k])
    row["ankles_tilt_deg"] = ankles.tilt_deg
    row["calibration_mm"] = floor_error_mm(FloorPlane.level(), true_floor, feet_world, planted)
    row["sole_samples"] = int(np.isfinite(heels).all(-1).sum() + np.isfinite(toes).all(-1).sum()) \
        if heels is not None and toes is not None else 0
    return row


def bench_pair(clip: str, pair, work: Path, reuse: bool, detections: Path | None = None) -> dict:
    """One clip and pair's rows. `detections`: a folder of earlier whole runs' logs (bench/truth.py --work,
    `{clip}_{cam}_{cam}_video.mcap`): their logged detections are fed to the stages alone, the
    `floor: calibration` run too, MediaPipe not run again (its detections are the same; minutes saved)."""
    clip_dir = RENDER / clip
    times, pts = render_points(clip)
    truth = render_truth(times, pts)
    frames = len(times)
    tag = f"{clip}_{pair[0]}_{pair[1]}_video"
    if detections is not None:
        logged = detections / f"{tag}.mcap"
        if not logged.is_file():
            raise FileNotFoundError(f"--detections: no run of {clip} {'+'.join(pair)} at {logged}")
        det = detections_of(logged, work / f"{tag}_detections.mcap")
        out, _, _ = replay_stages(clip_dir, pair, "video", det, work, [], name="calibration")
    else:
        out, log = work / tag, work / f"{tag}.mcap"
        if not (reuse and log.is_file() and (out / "contacts.csv").is_file()):
            res = launch_graph(ROOT / "graphs" / GRAPHS["video"], _graph_sets(clip_dir, pair, out),
                               ["--record", str(log), "--topics", ",".join(DETECTION_TOPICS)], timeout_s=1800)
            if res.returncode not in (0, 3):
                raise RuntimeError(f"{tag}: launch.py exited {res.returncode}:\n{res.stderr[-3000:]}")
        det = detections_of(log, work / f"{tag}_detections.mcap")
    row = {"clip": clip, "pair": "+".join(pair)}
    row["contacts_soles"] = contact_scores(run_contacts(out, frames), truth)
    row["contacts_ankles"] = contact_scores(ankle_contacts(out, frames), truth)
    feet_out, feet_log, _ = replay_stages(clip_dir, pair, "video", det, work, ["scaler.floor=feet"], name="feet")
    row["contacts_soles_feet"] = contact_scores(run_contacts(feet_out, frames), truth)
    row["floor_true"] = floor_scores(feet_out, feet_log, FloorPlane.level(), pts["ankle"], truth)
    R, lift, tilted_floor = raise_and_tilt()
    calib = tilted_calibration(clip_dir, work / f"{clip}_tilted_calib.yaml")
    t_out, t_log, _ = replay_stages(clip_dir, pair, "video", det, work,
                                    [f"triangulate.calibration={calib}", "scaler.floor=feet"], name="tilted_feet")
    row["floor_tilted"] = floor_scores(t_out, t_log, tilted_floor, pts["ankle"] @ R.T + lift, truth)
    row["contacts_soles_tilted"] = contact_scores(run_contacts(t_out, frames), truth)
    return row


def format_section(rows: list[dict], meta: dict) -> str:
    def c(s):
        return f"{s['precision']:.3f} | {s['recall']:.3f} | **{s['f1']:.3f}**"

    lines = [f"## {SECTION}", "",
             f"`python bench/soles.py --write` ({meta['date']}; {meta['machine']}; the pairs run one after the other, "
             "`--pairs cam1+cam2` then `--pairs cam3+cam4`, merged with `--from-json`). graphs/video.yaml on the "
             "renders' pairs with their true calibration, MediaPipe's heels and foot indices (29-32) triangulated with the other "
             "keypoints (the same gate, left/right fix and flags) and carried to contacts.csv and the scaler's "
             "`floor: feet`. Contact settings and SOLE_POINT_HEIGHT_M chosen on render/walk (\"Foot contacts and the "
             "floor\"); render/dance held out. The ankles-only figures are the same run's: contacts from its "
             "effectors.csv's ankles (ANKLE_SETTINGS), the floor from its scaler input's ankles (lowered by 0.08 m), "
             "as the graph did before the soles.", "",
             "### Contacts: per-frame F1 against the truth (target >= 0.95)", "",
             "| clip | pair | points | run | precision | recall | F1 |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        tag = " (tuning)" if r["clip"] == TUNING_CLIP else " (held out)"
        lines += [f"| render/{r['clip']}{tag} | {r['pair']} | ankles | floor: calibration | {c(r['contacts_ankles'])} |",
                  f"| render/{r['clip']}{tag} | {r['pair']} | soles | floor: calibration | {c(r['contacts_soles'])} |",
                  f"| render/{r['clip']}{tag} | {r['pair']} | soles | floor: feet | {c(r['contacts_soles_feet'])} |",
                  f"| render/{r['clip']}{tag} | {r['pair']} | soles | floor: feet, raised + tilted world | "
                  f"{c(r['contacts_soles_tilted'])} |"]
    lines += ["", "### The floor: error mm over the planted feet (target within 10 mm)", "",
              "| clip | pair | world | floor: calibration | floor: feet (graph, soles) | tilt ° | soles (same input) | "
              "ankles alone (same input) | ankles' tilt ° | sole samples |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        tag = " (tuning)" if r["clip"] == TUNING_CLIP else " (held out)"
        for world, key in (("true", "floor_true"), ("raised 50 mm, tilted 3°", "floor_tilted")):
            f = r[key]
            lines.append(f"| render/{r['clip']}{tag} | {r['pair']} | {world} | {f['calibration_mm']:.0f} | "
                         f"**{f['graph_mm']:.0f}**{'' if f['sole_points'] else ' (ankles)'} | {f['graph_tilt_deg']:.2f} | "
                         f"{f['soles_mm']:.0f} | {f['ankles_mm']:.0f} | {f['ankles_tilt_deg']:.2f} | {f['sole_samples']} |")
    lines += ["", "What this says:", *SAYS]
    return "\n".join(lines) + "\n"


MODELS_SECTION = "The floor and contacts from the detector's soles (issue #27)"


def sink_inputs(out: Path, log: Path):
    """contacts.csv's inputs of a run: (times, ankles, heels, toes) as nodes.csv_sink gives them to
    foot_contacts (effectors.csv's ankles; the heels and toes of `keypoint_flags`, lengths/keypoints,
    at the same stamps, and only for a foot effectors.csv has)."""
    t, pos, _, _ = parse_positions_csv((out / "effectors.csv").read_text(), str(out / "effectors.csv"))
    msgs = _blocks(log, ["lengths/keypoints"])["lengths/keypoints"]
    names = list(msgs[0].names)
    tk = np.concatenate([np.asarray(m.stamps) for m in msgs])
    kp = np.concatenate([np.where(np.asarray(m.valid)[..., None], np.asarray(m.positions), np.nan) for m in msgs])
    _, heels, toes = foot_points(names, kp)
    k = np.abs(tk[:, None] - t[None]).argmin(axis=0)
    keep = (np.abs(tk[k] - t) < 1e-6)[:, None, None] & np.isfinite(pos[:, 3:5]).all(axis=-1)[..., None]
    return t, pos[:, 3:5], np.where(keep, heels[k], np.nan), np.where(keep, toes[k], np.nan)


def tune(work: Path, clip: str = TUNING_CLIP) -> dict:
    """MEDIAPIPE_SOLES from the `floor: calibration` runs of `clip` in `work` (bench_pair's, true world):
    each kind's planted height (the median height above the true floor, Y = 0, of the samples the
    floor is fitted to, iterated from the model's until it holds), then the contact thresholds (a grid;
    the best mean F1 of contacts.csv's inputs over the pairs)."""
    import itertools
    from dataclasses import replace

    from motion.body import contacts as C

    times, pts = render_points(clip)
    truth = render_truth(times, pts)
    runs = []
    for pair in PAIRS:
        tag = f"{clip}_{pair[0]}_{pair[1]}_video_calibration"
        t, names, pos = scaler_input(work / f"{tag}.mcap")
        st, a, h, s = sink_inputs(work / tag, work / f"{tag}.mcap")
        runs.append(((t, *foot_points(names, pos)), (st, a, h, s, truth[np.rint(st * FPS).astype(int)])))
    model = C.MEDIAPIPE_SOLES
    for _ in range(5):
        got = {"heel": [], "toe": [], "ankle": []}
        for (t, a, h, s), _ in runs:
            _, kinds, speeds, levels, contacts, _, floor = C._detect(t, a, h, s, model.floor_settings, model)
            for (kind, p), v in zip(kinds, speeds):
                fs = model.floor_settings
                ok = contacts.planted & np.isfinite(p).all(axis=-1)
                if kind != "ankle":
                    ok &= (levels[kind].height(p) < fs.height_off_m) & (v < fs.speed_off_m_s)
                got[kind].append(p[ok][:, 1])
        heights = {k: round(float(np.median(np.concatenate(v))), 3) for k, v in got.items()}
        new = replace(model, heel_m=heights["heel"], toe_m=heights["toe"], ankle_m=heights["ankle"])
        if new == model:
            break
        model = new
    print("planted heights (m):", heights, flush=True)
    grid = itertools.product((0.3, 0.45, 0.6, 0.8), (0.6, 0.9, 1.2, 1.5), (0.02, 0.03, 0.04, 0.05), (0.04, 0.06, 0.08, 0.1),
                             (0.1, 0.2), (0.0, 0.1, 0.17), (0.067, 0.133))
    best = None
    for von, voff, hon, hoff, mc, mg, w in grid:
        if voff < von or hoff < hon:
            continue
        cs = C.ContactSettings(von, hon, voff, hoff, mc, mg, w)
        f1 = []
        for _, (t, a, h, s, tr) in runs:
            try:
                f1.append(C.contact_scores(C.foot_contacts(t, a, h, s, cs, model).planted, tr)["f1"])
            except C.ContactError:
                f1.append(0.0)
        if best is None or np.mean(f1) > best[0]:
            best = (float(np.mean(f1)), cs)
            print(f"{best[0]:.4f} {np.round(f1, 3)} {cs}", flush=True)
    return {"heights": heights, "settings": vars(best[1]), "f1": best[0]}


def _models_row(r: dict, work: Path | None, run: str) -> dict:
    """summary.json's floor of a run kept in `work` (tilt_fit, footprints), where it is."""
    if work is None:
        return {}
    f = work / f"{r['clip']}_{r['pair'].replace('+', '_')}_video_{run}" / "summary.json"
    return (json.loads(f.read_text()).get("floor") or {}) if f.is_file() else {}


def format_models_section(before: dict, after: dict, meta: dict, work: Path | None) -> str:
    """The section of the sole models: `before` (main's rule) -> `after` (the models), the same detections."""
    key = lambda r: (r["clip"], r["pair"])  # noqa: E731
    old = {key(r): r for r in before["rows"]}
    lines = [f"## {MODELS_SECTION}", "",
             f"`python bench/soles.py --detections DIR --json after.json` on main's stages (before: b828e1f's motion/ and nodes/) "
             "and on the sole models (after), "
             f"then `--from-json after.json --before before.json --write` ({meta['date']}; {meta['machine']}). "
             "The same logged MediaPipe detections (the soles bench's earlier whole runs: 19 keypoints with the heels "
             "and foot indices) fed to the stages alone for every run (`--detections`: MediaPipe not run again), "
             "graphs/video.yaml on the renders' pairs with their true calibration; `floor: feet` on it and on the "
             "calibration raised 50 mm and tilted 3°. What was tuned where: the MediaPipe model's planted heights "
             "(heel, toe, ankle) and its contact thresholds on render/walk's two pairs (`bench/soles.py --tune "
             "DIR`: the heights the floor's samples stand above the true floor, then a grid for the best mean F1); "
             "the footprints' sigma floor (5 mm) on the walk too; the tilt prior (2°) set, not tuned; "
             "render/dance held out.", "",
             "### Contacts: per-frame F1 against the truth, before -> after (target >= 0.95)", "",
             "| clip | pair | run | before P / R / F1 | after P / R / F1 |", "|---|---|---|---|---|"]

    def c(x):
        return f"{x['precision']:.3f} / {x['recall']:.3f} / **{x['f1']:.3f}**"

    for r in after["rows"]:
        b = old.get(key(r))
        tag = " (tuning)" if r["clip"] == TUNING_CLIP else " (held out)"
        for label, k in (("floor: calibration", "contacts_soles"), ("floor: feet", "contacts_soles_feet"),
                         ("floor: feet, raised + tilted", "contacts_soles_tilted")):
            lines.append(f"| render/{r['clip']}{tag} | {r['pair']} | {label} | {c(b[k]) if b else '-'} | {c(r[k])} |")
    lines += ["", "### The floor from the feet (`floor: feet`): error mm over the planted feet, before -> after "
              "(target within 10 mm)", "",
              "| clip | pair | world | floor: calibration | before mm (tilt °) | after mm (tilt °) | after: tilt fit, "
              "footprints, tilt sigma ° |", "|---|---|---|---|---|---|---|"]
    for r in after["rows"]:
        b = old.get(key(r))
        tag = " (tuning)" if r["clip"] == TUNING_CLIP else " (held out)"
        for world, k, run in (("true", "floor_true", "feet"), ("raised 50 mm, tilted 3°", "floor_tilted", "tilted_feet")):
            f, fb = r[k], (b or {}).get(k)
            s = _models_row(r, work, run)
            fit = f"{s.get('tilt_fit')}, {s.get('footprints')}, {s.get('tilt_sigma_deg') or float('nan'):.2f}" if s else "-"
            lines.append(f"| render/{r['clip']}{tag} | {r['pair']} | {world} | {f['calibration_mm']:.0f} | "
                         f"{fb['graph_mm']:.0f} ({fb['graph_tilt_deg']:.2f}) | **{f['graph_mm']:.0f}** "
                         f"({f['graph_tilt_deg']:.2f}) | {fit} |" if fb else "")
    lines += ["", "What this says:", *MODELS_SAYS]
    return "\n".join(lines) + "\n"


# Read from the tables above (the run of the date in the section), kept with them.
MODELS_SAYS = [
    "- The floor from the feet: on the tuning walk 26-27 mm -> 8-11 mm, in the true world and in the raised, tilted "
    "one (tilt 2.6-3.1° of 3; where the calibration's own floor is 123 mm off); on the held-out dance 46-59 mm -> "
    "6-20 mm: its tilts of 6-9° from the landmarks' scatter are gone. Three things: MediaPipe's planted heel, toe and "
    "ankle stand 56, 33 and 118 mm above the floor (fitted on the walk; the dance's own, measured only to say it: 71, "
    "37, 125), not the vertices' 22; the plane goes through one footprint per planted stretch of a foot (the "
    "heel's and toe's medians averaged: a foot's heel-to-toe slope and a stance's hundred correlated samples are "
    "not a tilt); and a tilt is the footprints' only where they determine it better than a 2° prior toward the "
    "calibration's up, with at least 5 footprints: the dance's cam1+cam2 has 4, so its tilt is refused "
    "(`tilt_fit: prior` in summary.json) and the 3° of the tilted world is not found (20 mm: the one row above 10 "
    "mm besides the walk's cam3+cam4 tilted, 11). The 5-footprint rule and the refusal (rather than shrinking) were "
    "added after seeing that row; neither changes a walk figure.",
    "- Contacts (contacts.csv): the walk's thresholds for MediaPipe's tracks (its planted landmark's speed over "
    "0.133 s reads up to 0.8 m/s: strict 0.8 m/s and 20 mm, loose 0.9 m/s and 40 mm above its level on the floor) "
    "lift the tuning walk from 0.751-0.851 to 0.883-0.894 F1 (recall 0.81 -> 0.99 and 0.64 -> 0.93); the held-out "
    "dance goes the other way, 0.864-0.883 -> 0.838-0.859 (precision 0.77): the dancer's feet lift for 4-5 frames at "
    "a time, a few cm, which her landmarks' tracks do not show, and the looser speed keeps those frames planted. The "
    "0.95 target is not met from a pair of MediaPipe views; a rule on each landmark's own track falls short of it "
    "on both clips (the thresholds raised by each track's own measured noise instead, tried: walk 0.877, dance "
    "0.844-0.859; the heel and toe tracks smoothed first, Savitzky-Golay over 5-9 frames: walk 0.887-0.892, dance "
    "0.836-0.856). What is left on the walk is timing: the found stances run 1-2 frames past the truth's toe-off "
    "and close the truth's own 1-2 frame gaps at heel strike (its heel vertex faster than 0.5 m/s on impact).",
    "- The default graph (`floor: calibration`, no planting) is unchanged but for contacts.csv: on the four "
    "`floor: calibration` runs its joints.csv, effectors.csv, flags.csv and motion.bvh are byte for byte the "
    "ones before, and `bench/truth.py --detections /tmp/tb/final2 --graphs video` (every pair of both clips, "
    "2026-12-24) gives the same median / worst / p95 mm, coverage and angle errors on b828e1f and on this change "
    "in all 12 pairs: the joints' accuracy is unchanged. `floor: feet` stays an option: now "
    "within 10 mm on 6 of the 8 rows, it is the choice where the calibration's floor is not the person's "
    "(`scaler.soles: vertices` for heels and toes that are points on the sole, as the renders' truth).",
]


# Read from the tables above (the run of the date in the section), kept with them. That run was before
# the sole models (RESULTS.md's section says so at its top); a run now measures the default,
# `soles: mediapipe` (as MODELS_SECTION's after): rewrite these and that note with its tables.
SAYS = [
    "- The soles go through: MediaPipe's heels and foot indices are triangulated with the other whole-body "
    "points (the same gate, left/right fix and flags), 80-89 % of their samples kept after the outlier stage "
    "(\"sole samples\", of 480), leave in `triangulate/keypoints`, are logged, written to markers.trc "
    "(`LeftHeel`, `LeftToe`, ...) and read back from a positions CSV (`LeftHeelX`, ...) and a TRC (Pose2Sim's "
    "`LHeel`, `LBigToe` too).",
    "- Contacts: the soles lift contacts.csv's F1 over the ankles alone on the tuning walk (cam1+cam2 0.806 -> "
    "0.847, cam3+cam4 0.686 -> 0.785: the toe planted from heel-off to toe-off) and on the held-out dance from "
    "behind (cam3+cam4 0.828 -> 0.867); the dance's cam1+cam2 is unchanged (0.869 -> 0.864). The 0.95 target is "
    "not met from a pair of MediaPipe views: its heel and foot index stand 3-78 mm above the floor when planted "
    "(their planted levels: walk heel 55-59, toe 33-37; dance heel 75-78, toe 3-36 mm), against the sole vertices' 22 mm "
    "the settings were chosen on (exact sole points: 0.955 / 0.978, \"Foot contacts and the floor\").",
    "- The floor: from the soles it is nearer than from the ankles alone on the walk (26-27 mm against 38-42) "
    "and on the dance's cam1+cam2 (59 against 91), alike on its cam3+cam4 (46 against 43), and it follows a "
    "raised, tilted calibration (walk: 26-27 mm where the calibration's own floor is 123 mm off). It is not "
    "within 10 mm: the walk's plane is right in tilt (0.1-0.3°) and off in height (the detector's planted sole "
    "points stand higher than the sole vertices), and the dancer in place gives tilts of 6-9° from the "
    "landmarks' scatter (fitting the heels and toes each at its own height, tried on these logs, does not "
    "remove it: 7.1° and 2.6°). On the held-out dance the soles' floor (46-59 mm) is no better than a "
    "calibration raised 50 mm and tilted 3° (57 mm); where the calibration's floor is the person's it is exact.",
    "- So `floor: feet` stays an option, not the default: the figures do not show it beating a calibration's "
    "floor, only a wrong one under a walk. It is the choice where the calibration's floor is known not to be "
    "the person's (a platform, a self-calibration), now from the soles where the take has them.",
]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clips", default=",".join(CLIPS))
    ap.add_argument("--pairs", default=",".join("+".join(p) for p in PAIRS))
    ap.add_argument("--work", type=Path, default=None)
    ap.add_argument("--reuse", action="store_true", help="reuse the whole runs already in --work")
    ap.add_argument("--detections", type=Path, default=None,
                    help="a folder of earlier whole runs (bench/truth.py --work): their logged detections fed to the "
                         "stages alone, MediaPipe not run")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--from-json", default=None, help="format these scores (comma-separated files) instead of running")
    ap.add_argument("--write", action="store_true")
    ap.add_argument("--before", type=Path, default=None,
                    help=f"with --from-json: write {MODELS_SECTION!r}, these scores (main's) before the given ones")
    ap.add_argument("--tune", type=Path, default=None,
                    help="a --work folder of --detections runs: fit MediaPipe's sole model on the walk's, print it")
    a = ap.parse_args(argv)
    if a.tune:
        print(json.dumps(tune(a.tune), indent=1))
        return 0
    if a.from_json and a.before:
        after = json.loads(Path(a.from_json).read_text())
        before = json.loads(a.before.read_text())
        results.print_and_write(MODELS_SECTION, format_models_section(before, after, after["meta"], a.work), a.write)
        return 0
    if a.from_json:
        parts = [json.loads(Path(f).read_text()) for f in str(a.from_json).split(",")]
        data = {"rows": [r for d in parts for r in d["rows"]], "meta": parts[0]["meta"]}
    else:
        work = a.work or Path(tempfile.mkdtemp(prefix="soles_"))
        work.mkdir(parents=True, exist_ok=True)
        rows = [bench_pair(clip, tuple(p.split("+")), work, a.reuse, a.detections)
                for clip in a.clips.split(",") for p in a.pairs.split(",")]
        data = {"rows": rows, "meta": {"date": datetime.date.today().isoformat(), "machine": results.machine()}}
        if a.json:
            a.json.write_text(json.dumps(data, indent=1))
    results.print_and_write(SECTION, format_section(data["rows"], data["meta"]), a.write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
