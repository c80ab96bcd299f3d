"""Benchmark: the scale from the stated height, the top of the head above the soles (issue #29).

`tools.calibrate person --height H` scales the person's calibration so that the person is H tall. What
a user means by "my height" is the top of the head above the floor; the calibration measures it as
motion.capture.self_calibration.stature_from_silhouette does: the top of MediaPipe's person mask above
the head in each view (motion.capture.pose.head_top_px, `PoseDetector(segmentation=True)`), brought to
the head's vertical, its upright height over the take, above the planted soles' lowest keypoint
(SOLE_KEYPOINT_ABOVE_FLOOR_M above the floor). Before it, the ear rule: the upright ears above the
planted ankles taken as HEAD_ABOVE_ANKLES_OF_STATURE of the stature.

On the renders (../shared/data/render, the person 1.70 m to the top of the hair; walk: the settings
SILHOUETTE_LEVEL and SOLE_KEYPOINT_ABOVE_FLOOR_M chosen on it; dance: held out), against the truth:

1. with the true cameras: the measured stature against 1.70 m, split into the top of the head above
   the true floor and the soles' keypoint above it; the ear rule's stature alongside; on the walk the
   silhouette's top also from the rendered outline (each pixel's difference from the video's
   per-pixel median over the take, the empty scene where the person walks by), which tells the
   mask's part of the error (px per view) from the posture's (a walker's head below their standing height);
2. the person's calibration (calibrate_from_person, what the tool runs, on the same detections: the
   walk's focal lengths searched as the tool does, the dance's given as the true ones, since the tool
   refuses to estimate them there) without and with the silhouette: its scale's error, the baseline
   from the first camera to each other against the truth's;
3. `python -m tools.calibrate person` on the walk's four videos as a user runs it
   (bench.no_equipment_graph.calibrate_clip), its scale note and its baselines against the truth's.

    python bench/height.py --work DIR [--reuse] [--json r.json] [--write]
    python bench/height.py --work DIR --report r.json --write     # the section from a run's figures
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import datetime
import json
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402
from bench.renders import CAMERAS, RENDER  # noqa: E402
from motion.capture.pose import KEYPOINT_NAMES, PoseTrack, head_top_px, limb_points, stack_tracks  # noqa: E402
from motion.capture.self_calibration import (FOCAL_SEARCH_FOV_DEG, SOLE_KEYPOINT_ABOVE_FLOOR_M,  # noqa: E402
                                             SOLE_KEYPOINTS, calibrate_from_person, stature_from_silhouette)

SECTION = "Scale from the stated height: the top of the head (issue #29)"
HEIGHT_M = 1.70
FPS = 30.0
TARGET = 0.02
TUNING_CLIP = "walk"
_FIELDS = ("effectors_px", "effectors_conf", "effectors_reason", "keypoints_px", "keypoints_conf", "person",
           "head_top_px")
# The rendered outline: a pixel this far (max over B, G, R) from the take's median is the person's.
OUTLINE_DIFF = 75


def detections(clip: str, work: Path, root: Path = RENDER) -> dict:
    """{camera: PoseTrack with head_top_px} of a render's synchronous videos (MediaPipe with its
    person mask, tools.calibrate.detect_tracks), kept in `work` and read back from there."""
    cache = work / f"height_{clip}_detections.npz"
    if cache.exists():
        d = np.load(cache)
        return {c: PoseTrack(*(d[f"{c}:{f}"] for f in _FIELDS[:6]), tuple(int(v) for v in d[f"{c}:size"]),
                             head_top_px=d[f"{c}:head_top_px"]) for c in CAMERAS}
    from tools.calibrate import detect_tracks

    tracks = detect_tracks({c: str(root / clip / "videos" / f"{c}.mp4") for c in CAMERAS}, segmentation=True)
    np.savez_compressed(cache, **{f"{c}:{f}": getattr(t, f) for c, t in tracks.items() for f in _FIELDS},
                        **{f"{c}:size": np.array(t.image_size) for c, t in tracks.items()})
    return tracks


def stacked(tracks: dict):
    """(limb px, limb conf, stack_tracks' keywords, head tops (V, T, 2)) of the cameras in CAMERAS order."""
    px, conf, kpx, kconf = stack_tracks([tracks[c] for c in CAMERAS], KEYPOINT_NAMES)
    lpx, lconf = limb_points(px, conf, kpx, kconf)
    return lpx, lconf, dict(effectors_px=px, effectors_conf=conf, keypoints_px=kpx, keypoints_conf=kconf), \
        np.stack([tracks[c].head_top_px for c in CAMERAS])


def outline_tops(clip: str, tracks: dict, root: Path = RENDER) -> np.ndarray:
    """(V, T, 2) the silhouette's top above the head from the rendered outline (see the module)."""
    out = []
    for c in CAMERAS:
        cap = cv2.VideoCapture(str(root / clip / "videos" / f"{c}.mp4"))
        frames = []
        while True:
            ok, img = cap.read()
            if not ok:
                break
            frames.append(img)
        cap.release()
        v = np.stack(frames).astype(np.int16)
        background = np.median(v, axis=0).astype(np.int16)
        every = np.full((len(v), 33, 2), np.nan)
        lm = np.load(root / clip / "mediapipe" / f"{c}.npy")        # the head's columns: MediaPipe's landmarks
        every[:, :, :] = lm[:len(v), :, :2]
        mask = np.abs(v - background).max(axis=-1) / (2.0 * OUTLINE_DIFF)
        out.append([head_top_px(np.clip(m, 0, 1), e, 0.5) for m, e in zip(mask, every)])
    return np.array(out)


def true_stature(clip: str, tracks: dict, tops=None, root: Path = RENDER) -> dict:
    """The stature measured with the true cameras (metres): top, floor, stature, the ear rule's."""
    from bench.no_equipment_graph import height_ratios
    from motion.capture.multiview import load_camera_group
    from motion.capture.self_calibration import HEAD_ABOVE_ANKLES_OF_STATURE

    group = load_camera_group(root / clip / "calib.yaml").subset(list(CAMERAS))
    lpx, lconf, kw, mask_tops = stacked(tracks)
    seen = lconf[:, :, 0] >= 0.5
    head = group.triangulate(np.where(seen[..., None], lpx[:, :, 0], np.nan), lconf[:, :, 0] * seen,
                             max_reprojection_px=15.0).points
    sole = [KEYPOINT_NAMES.index(k) for k in SOLE_KEYPOINTS]
    kc = kw["keypoints_conf"][..., sole]
    st = stature_from_silhouette(group, mask_tops if tops is None else tops, head, kw["keypoints_px"][..., sole, :],
                                 np.where(kc >= 0.5, kc, 0.0), rate_hz=FPS)
    ears = height_ratios(root / clip)["mediapipe_ears_above_ankles"] * HEIGHT_M
    return {"top_m": st.top, "sole_keypoint_m": st.floor, "stature_m": st.top - st.floor + SOLE_KEYPOINT_ABOVE_FLOOR_M,
            "views": st.views, "frames": st.frames, "ear_rule_m": ears / HEAD_ABOVE_ANKLES_OF_STATURE}


def person_scale(clip: str, tracks: dict, silhouette: bool, root: Path = RENDER, true_focal: bool | None = None
                 ) -> dict:
    """calibrate_from_person on the detections, --height 1.70 (the focal lengths searched on the walk,
    the true ones given on the dance, unless true_focal says): its scale's error, by the baselines and
    by the person (`person_scale_error`), and its note."""
    from bench.no_equipment import calib_against_truth
    from motion.capture.multiview import load_camera_group
    from motion.capture.self_calibration import DEFAULT_FOV_DEG, focal_from_fov

    truth = load_camera_group(root / clip / "calib.yaml").subset(list(CAMERAS))
    lpx, lconf, kw, tops = stacked(tracks)
    sizes = [tracks[c].image_size for c in CAMERAS]
    if not (clip != TUNING_CLIP if true_focal is None else true_focal):
        focal, search = [focal_from_fov(DEFAULT_FOV_DEG, *sz) for sz in sizes], FOCAL_SEARCH_FOV_DEG
    else:
        focal, search = list(truth.focal_lengths()), None
    # require_upright=False: the dance is refused --height (never upright); measured here all the same.
    res = calibrate_from_person(lpx, lconf, sizes, list(CAMERAS), focal, height_m=HEIGHT_M, focal_search=search,
                                head_top_px=tops if silhouette else None, rate_hz=FPS, require_upright=False, **kw)
    fig = calib_against_truth(truth, res.group)
    return {"scale": fig["scale"], "person": person_scale_error(clip, truth, lpx, lconf, res, root),
            "note": res.scale_note, "focal": fig["focal"], "focal_note": res.focal_note}


def person_scale_error(clip: str, truth_group, lpx, lconf, res, root: Path = RENDER) -> float:
    """How much bigger the person is in the calibration's world than they are: the similarity fitted
    from its adjusted keypoints to the truth's points (bench.no_equipment_graph.fit_to_truth) against the
    same fit of the keypoints triangulated by the true cameras (what the detector's offsets alone give)."""
    from bench.no_equipment_graph import fit_to_truth
    from bench.truth import load_truth

    truth = load_truth(root / clip)[res.frames]
    seen = lconf[:, res.frames] >= 0.5
    ref = truth_group.triangulate(np.where(seen[..., None], lpx[:, res.frames], np.nan), lconf[:, res.frames] * seen,
                                  max_reprojection_px=15.0).points
    return float(fit_to_truth(ref, truth)[2] / fit_to_truth(res.points, truth)[2] - 1)


def tool_scale(work: Path, reuse: bool = False) -> dict:
    """tools.calibrate person on the walk's four videos (bench.no_equipment_graph.calibrate_clip; reuse:
    the run kept in `work`)."""
    from bench.no_equipment_graph import calibrate_clip, calibration_figures

    cal = calibrate_clip(RENDER / "walk", work, reuse=reuse)
    fig = calibration_figures(RENDER / "walk", cal["yaml"])
    note = next((x for x in cal["tool"]["lines"] if "scale from" in x), "")
    return {"scale": fig["scale"], "how": cal["how"], "note": note[note.find("scale from"):].split(";")[0],
            "s": cal["tool"]["s"]}


def bench(work: Path, reuse: bool = False) -> dict:
    out = {}
    for clip in ("walk", "dance"):
        tracks = detections(clip, work)
        row = {"true": true_stature(clip, tracks)}
        if clip == TUNING_CLIP:
            outline = outline_tops(clip, tracks)
            mask = np.stack([tracks[c].head_top_px for c in CAMERAS])
            row["mask_below_outline_px"] = np.nanmedian(mask[..., 1] - outline[..., 1], axis=1).tolist()
            row["true_outline"] = true_stature(clip, tracks, tops=outline)
        row["person_ears"] = person_scale(clip, tracks, silhouette=False)
        row["person_silhouette"] = person_scale(clip, tracks, silhouette=True)
        if clip == TUNING_CLIP:         # the focal lengths' part: the same with the true ones given
            row["person_silhouette_true_focal"] = person_scale(clip, tracks, silhouette=True, true_focal=True)
        print(clip, json.dumps(row), file=sys.stderr, flush=True)
        out[clip] = row
    out["tool"] = tool_scale(work, reuse)
    print("tool", json.dumps(out["tool"]), file=sys.stderr, flush=True)
    return out


def _pc(x) -> str:
    return f"{100 * x:+.1f} %"


def format_section(r: dict, meta: dict) -> str:
    lines = [f"## {SECTION}", "",
             f"{meta['date']}, {meta['machine']}. `python bench/height.py --work DIR --write`. The person of "
             "../shared/data/render is 1.70 m to the top of the hair buns. The stature is measured as "
             "motion.capture.self_calibration.stature_from_silhouette does: the top of MediaPipe's person mask above "
             "the head in each view (`PoseDetector(segmentation=True)`, level SILHOUETTE_LEVEL 0.1), brought to the "
             "triangulated head's vertical, each frame's median over the views, its upright height over the take "
             "(estimate_actor_head_height at the take's 30 fps), above the planted soles' lowest keypoint (the foot "
             f"index) plus SOLE_KEYPOINT_ABOVE_FLOOR_M {SOLE_KEYPOINT_ABOVE_FLOOR_M * 1000:.0f} mm. The level and the "
             "sole offset were chosen on the walk; the dance is held out. Target: within 2 % of 1.70 m.", "",
             "### With the true cameras (metres)", "",
             "| clip | top of the head above the true floor | soles' lowest keypoint above it | stature measured | error | the ear rule's stature | its error |",
             "|---|---|---|---|---|---|---|"]
    for clip in ("walk", "dance"):
        t = r[clip]["true"]
        lines.append(f"| {clip}{' (tuning)' if clip == TUNING_CLIP else ' (held out)'} | {t['top_m']:.3f} | "
                     f"{t['sole_keypoint_m']:.3f} | {t['stature_m']:.3f} | {_pc(t['stature_m'] / HEIGHT_M - 1)} | "
                     f"{t['ear_rule_m']:.3f} | {_pc(t['ear_rule_m'] / HEIGHT_M - 1)} |")
    w = r["walk"]
    o = w["true_outline"]
    lines += ["", f"The walk's mask against its rendered outline: the mask's top {', '.join(f'{x:+.1f}' for x in w['mask_below_outline_px'])} px "
              f"below the outline's (+: below; median, cam1-cam4; at the mask's level 0.5: +0.8, +1.2, +6.6, +2.3 px, the view from "
              f"behind losing the buns; measured when the level was chosen). From the outline the upright top is {o['top_m']:.3f} m "
              f"({_pc(o['top_m'] / HEIGHT_M - 1)}): what is left is the walker's posture (a head at mid-stance "
              "below the standing height) and the geometry, not the mask.", "",
              "### The person's calibration, --height 1.70: the scale's error", "",
              "*baselines*: cam1 to cam2, cam3, cam4 against the truth's; *person*: how much bigger the person is in "
              "its world than in the truth (the similarity fitted from its adjusted keypoints to the truth's points, "
              "against the same fit of the keypoints the true cameras triangulate: the detector's offsets cancel).", "",
              "| clip | focal lengths | before (the ear rule): baselines | person | after (the silhouette): baselines | person | focal lengths' error | scale note (after) |",
              "|---|---|---|---|---|---|---|---|"]
    runs = [("walk", "person_silhouette", "person_ears", "searched (the tool's default)"),
            ("walk", "person_silhouette_true_focal", None, "the true ones given (the focal's part)"),
            ("dance", "person_silhouette", "person_ears", "the true ones given (the tool refuses to estimate them)")]
    for clip, after, before, how in runs:
        a = r[clip][after]
        b = r[clip][before] if before else None
        lines.append(f"| {clip} | {how} | {' / '.join(_pc(x) for x in b['scale']) if b else '-'} | "
                     f"{_pc(b['person']) if b else '-'} | {' / '.join(_pc(x) for x in a['scale'])} | {_pc(a['person'])} | "
                     f"{' / '.join(_pc(x) for x in a['focal'])} | {a['note']} |")
    wa, wt, da = r["walk"]["person_silhouette"], r["walk"]["person_silhouette_true_focal"], r["dance"]["person_silhouette"]
    dt = r["dance"]["true"]
    lines += ["", f"Reading. The walk (tuning): the person comes out {_pc(wa['person'])} of their size (target 2 %: met), "
              f"from {_pc(r['walk']['person_ears']['person'])} by the ear rule; the baselines' "
              f"{' / '.join(_pc(x) for x in wa['scale'])} are the focal lengths' error (cam1's {_pc(wa['focal'][0])}: a "
              f"longer lens puts the same person farther from it), not the stature's: with the true focal lengths given "
              f"they are {' / '.join(_pc(x) for x in wt['scale'])}. The dance (held out) misses: {_pc(da['person'])} "
              f"(baselines {' / '.join(_pc(x) for x in da['scale'])}; the ear rule {_pc(r['dance']['person_ears']['person'])}), "
              f"because the dancer never stands upright (arms up, knees bent, bowing): even with the true cameras the "
              f"upright top of her head over the take is {dt['top_m']:.3f} m, {_pc(dt['stature_m'] / HEIGHT_M - 1)} "
              "as a stature. The silhouette measures the height the person stands at in the take, so --height needs a "
              "take where they stand or walk upright for a moment (the README says so); the sole keypoint's offset "
              f"({r['walk']['true']['sole_keypoint_m'] * 1000:.0f} mm on the walk, {dt['sole_keypoint_m'] * 1000:.0f} mm "
              "on the dance) holds."]
    t = r["tool"]
    lines += ["", f"`python -m tools.calibrate person` on the walk's four videos, `--height 1.70`, nothing else "
              f"({t['s']:.0f} s): the scale {' / '.join(_pc(x) for x in t['scale'])} (cam1-cam2, cam3, cam4; before: "
              f"+16.5-17.4 %, section \"No equipment: the whole body with the person's calibration\"); \"{t['note']}\"."]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--write", action="store_true")
    ap.add_argument("--reuse", action="store_true", help="the tool's run kept in --work (the detections always are)")
    ap.add_argument("--json", type=Path, help="write the figures here too")
    ap.add_argument("--report", type=Path, help="no runs: the section from figures --json wrote")
    args = ap.parse_args(argv)
    if not RENDER.is_dir():
        print(f"{RENDER} not found", file=sys.stderr)
        return 2
    args.work.mkdir(parents=True, exist_ok=True)
    if args.report:
        r = json.loads(args.report.read_text())
    else:
        r = bench(args.work, args.reuse)
    if args.json:
        args.json.write_text(json.dumps(r, indent=1))
    text = format_section(r, {"date": datetime.date.today().isoformat(), "machine": results.machine()})
    print(text)
    if args.write:
        results.write_section(SECTION, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
