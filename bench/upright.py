"""Benchmark: an upright moment for --height (issue #29): which takes show the person upright.

The scale from the stated height (motion.capture.self_calibration, `tools.calibrate person --height`)
measures the height the person stands at in the take, so a take where they never stand or walk
upright scales them small (the dance render: -7.3 % even with the true cameras, bench/RESULTS.md
"Scale from the stated height: the top of the head"). calibrate_from_person refuses such a take
(self_calibration.posture: a frame is upright when both knees bend less than UPRIGHT_KNEE_DEG from
straight and the trunk leans less than UPRIGHT_TRUNK_DEG from the vertical; MIN_UPRIGHT_FRAMES
needed). Per take, the worse knee's bend at its straightest, the trunk's lean, and the upright
frames, over:

- the truth's joints (renders: truth.csv's hips, knees, ankles, shoulders);
- MediaPipe's keypoints (the precomputed landmarks) triangulated by the true (lab) cameras;
- the person's calibration's adjusted keypoints (calibrate_from_person, require_upright=False so
  that the posture is measured where it would be refused; the walk's focal lengths searched as the
  tool does, the dance's given as the true ones, the demo's the 65-degree default, --baseline);
- the synthetic walker the tests film (motion.capture.synthetic.generated_walk, its keypoints exactly);

and whether calibrate_from_person with --height accepts the take. The thresholds were chosen on
the walks (the walk render and the synthetic walker); the dance render and the Pose2Sim demo (a
step, then bowing on the spot) are held out.

    python bench/upright.py [--demo-cache demo.npz] [--write]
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

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402
from bench.renders import CAMERAS, RENDER  # noqa: E402
from motion.capture.self_calibration import (MIN_UPRIGHT_FRAMES, UPRIGHT_KNEE_DEG, UPRIGHT_TRUNK_DEG,  # noqa: E402
                                             posture)
from motion.capture.stereo import CalibrationError  # noqa: E402

SECTION = "No equipment: an upright moment for --height (issue #29)"
TUNING = ("walk", "synthetic walker")


def figures(points) -> dict:
    p = posture(points)
    knee = p.knee_bend_deg
    return {"knee_min": float(np.nanmin(knee)), "knee_p5": float(np.nanpercentile(knee, 5)),
            "lean_median": float(np.nanmedian(p.trunk_lean_deg)), "upright": int(p.upright.sum()),
            "frames": int(len(knee))}


def _triangulated(group, lpx, lconf):
    seen = lconf >= 0.5
    return group.triangulate(np.where(seen[..., None], lpx, np.nan), lconf * seen, max_reprojection_px=15.0).points


def _person(lpx, lconf, sizes, names, focal, kw, **opts):
    """(figures of the person's calibration's keypoints, what --height gives: 'accepted' or the refusal)."""
    from motion.capture.self_calibration import calibrate_from_person

    measured = calibrate_from_person(lpx, lconf, sizes, names, focal, require_upright=False, **opts, **kw)
    height = {k: v for k, v in opts.items() if k != "baseline_m"}
    try:
        calibrate_from_person(lpx, lconf, sizes, names, focal, height_m=1.70, **height, **kw)
        verdict = "accepted"
    except CalibrationError as exc:
        verdict = f"refused: {exc}"
    return figures(measured.points), verdict


def render_rows(root: Path = RENDER) -> list[dict]:
    from bench.no_equipment import render_take
    from bench.truth import load_truth
    from motion.capture.self_calibration import DEFAULT_FOV_DEG, FOCAL_SEARCH_FOV_DEG, focal_from_fov

    rows = []
    for clip in ("walk", "dance"):
        truth, lpx, lconf, sizes, kw = render_take(clip, root, CAMERAS)
        row = {"take": clip, "truth": figures(load_truth(root / clip)[:, :13]),
               "true cameras": figures(_triangulated(truth, lpx, lconf))}
        if clip == "walk":      # the tool's way: the focal lengths searched
            opts = {"focal_search": FOCAL_SEARCH_FOV_DEG}
            focal = [focal_from_fov(DEFAULT_FOV_DEG, *sz) for sz in sizes]
        else:                   # the tool refuses to search them here: the true ones given
            opts, focal = {}, list(truth.focal_lengths())
        row["person"], row["height"] = _person(lpx, lconf, sizes, list(CAMERAS), focal, kw,
                                               baseline_m=truth.baseline(0, 1), **opts)
        rows.append(row)
        print(row, file=sys.stderr, flush=True)
    return rows


def synthetic_row() -> dict:
    """The synthetic walker (motion.capture.synthetic.generated_walk, what tests/test_no_equipment.py
    films): its keypoints exactly (its calibration with --height is the test's)."""
    from motion.capture import synthetic
    from motion.capture.pose import KEYPOINT_NAMES

    _, joints, _ = synthetic.generated_walk(6.0, 30.0, seed=1)
    X = synthetic.body_keypoints(joints)
    names = ("nose", "left_wrist", "right_wrist", "left_ankle", "right_ankle", "left_shoulder", "right_shoulder",
             "left_elbow", "right_elbow", "left_hip", "right_hip", "left_knee", "right_knee")
    return {"take": "synthetic walker", "truth": figures(X[:, [KEYPOINT_NAMES.index(n) for n in names]]),
            "true cameras": None, "person": None,
            "height": "accepted (tests/test_no_equipment.py::test_height_sets_the_scale_on_the_synthetic_walk)"}


def demo_row(cache: Path | None) -> dict:
    from bench.no_equipment import CAMERAS as DEMO_CAMERAS, DEMO, demo_tracks
    from motion.capture.pose import KEYPOINT_NAMES, left_right_of_views, limb_points, stack_tracks, swap_limb_points
    from motion.capture.self_calibration import DEFAULT_FOV_DEG, focal_from_fov

    lab, tracks, _ = demo_tracks(Path(DEMO), cache)
    px, conf, kpx, kconf = stack_tracks([tracks[c] for c in DEMO_CAMERAS], KEYPOINT_NAMES)
    lpx, lconf = limb_points(px, conf, kpx, kconf)
    lr = left_right_of_views(lab, px, conf, kpx, kconf)
    fixed_px, fixed_conf = swap_limb_points(lpx, np.nan_to_num(lconf), lr.swapped)
    kw = dict(effectors_px=px, effectors_conf=conf, keypoints_px=kpx, keypoints_conf=kconf)
    sizes = [tracks[c].image_size for c in DEMO_CAMERAS]
    person, verdict = _person(lpx, lconf, sizes, list(DEMO_CAMERAS), [focal_from_fov(DEFAULT_FOV_DEG, *s) for s in sizes],
                              kw, baseline_m=float(lab.baseline(0, 1)))
    return {"take": "Pose2Sim demo", "truth": None, "true cameras": figures(_triangulated(lab, fixed_px, fixed_conf)),
            "person": person, "height": verdict}


READING = (
    "- **The walks** (tuning): the walk render's worse knee straightens to 5-9 deg (the truth 9), upright in 44-54 of "
    "120 frames, in runs of 2-7 frames every half stride; the synthetic walker the tests film never straightens "
    "its knees below 20 deg (19 of 180 frames within 25): it sets the knee's threshold (20 deg would refuse it).",
    "- **The dance** (held out): the knees 31-37 deg at their straightest, never upright: refused. Its stature "
    "was -7.3 % with the true cameras and the person's calibration's scale +8.2 % off (section \"Scale from the "
    "stated height: the top of the head\"): what the refusal stops.",
    "- **The Pose2Sim demo** (held out; a step onto the platform, then bowing): the knees straighten to 22 deg "
    "while the trunk leans (median 17-27 deg): 0 and 2 upright frames, fewer than 3: refused. Its --height scale was "
    "5-9 % off (the ear rule, section \"No equipment\"); the margin is thin there (one more upright frame would "
    "pass it).",
    "- **Refused, not warned**: the calibration is a file every later run reads; a warning printed once is lost "
    "while its scale, several % off, stays in every output. --baseline gives the scale without the posture, and the "
    "refusal says so; every earlier refusal still comes first where it applies (the dance's focal lengths).",
)


def _cell(f) -> str:
    if f is None:
        return "–"
    return f"{f['knee_min']:.0f} / {f['knee_p5']:.0f} / {f['lean_median']:.0f} / {f['upright']} of {f['frames']}"


def format_section(rows, meta) -> str:
    L = [f"## {SECTION}", "",
         f"`python bench/upright.py --write` — {meta['when']}, {meta['machine']}, {meta['load']}. The method: the "
         f"bench's docstring. A frame is upright when both knees bend less than {UPRIGHT_KNEE_DEG:g} deg from straight "
         f"and the trunk leans less than {UPRIGHT_TRUNK_DEG:g} deg from the vertical; --height needs "
         f"{MIN_UPRIGHT_FRAMES} such frames (motion.capture.self_calibration.posture). Chosen on the walks (the walk "
         "render, the synthetic walker); the dance render and the Pose2Sim demo are held out. No detector score is "
         "used: the keypoints' geometry alone.", "",
         "Each cell: the worse knee's bend at its straightest / its 5th percentile / the trunk's median lean (deg) / "
         "upright frames.", "",
         "| take | set | truth's joints | MediaPipe, true cameras | the person's calibration | --height |",
         "|---|---|---|---|---|---|"]
    for r in rows:
        verdict = r["height"].split(":")[0] if r["height"].startswith("refused") else r["height"]
        L.append(f"| {r['take']} | {'tuning' if r['take'] in TUNING else 'held out'} | {_cell(r['truth'])} | "
                 f"{_cell(r['true cameras'])} | {_cell(r['person'])} | {verdict} |")
    refused = [r for r in rows if r["height"].startswith("refused")]
    L += ["", *READING]
    if refused:
        L += ["", f"The refusal ({refused[0]['take']}): \"{refused[0]['height'][len('refused: '):]}\""]
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demo-cache", type=Path, help="the demo's detections kept here (bench.no_equipment.demo_tracks)")
    ap.add_argument("--write", action="store_true")
    ap.add_argument("--json", type=Path, help="keep the rows here")
    ap.add_argument("--report", type=Path, help="no runs: the section from the rows --json kept")
    a = ap.parse_args(argv)
    if a.report:
        d = json.loads(a.report.read_text())
        results.print_and_write(SECTION, format_section(d["rows"], d["meta"]), a.write)
        return 0
    if not (RENDER / "walk" / "truth.csv").exists():
        print(f"bench/upright.py: the renders are not at {RENDER}", file=sys.stderr)
        return 2
    t0, load0 = datetime.datetime.now(), os.getloadavg()[0]
    rows = render_rows()
    rows.insert(1, synthetic_row())
    rows.append(demo_row(a.demo_cache))
    meta = {"when": t0.strftime("%Y-%m-%d %H:%M"), "machine": results.machine(),
            "load": f"load {load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end"}
    if a.json:
        a.json.write_text(json.dumps({"rows": rows, "meta": meta}))
    results.print_and_write(SECTION, format_section(rows, meta), a.write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
