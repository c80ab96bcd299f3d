"""Benchmark of foot contacts and the floor (motion.body.contacts, issue #27) against the truth.

Truth contacts:
- the renders (../shared/data/render/*/truth_joints.csv): a foot is planted where its heel or toe
  sole vertex (LeftHeel, LeftToe, ...) is within 5 cm of the floor (Y = 0) and slower than
  0.5 m/s (motion.body.contacts.sole_contacts), fixed before any tuning;
- the BVH clips (../shared/data/mocap/, no sole points in most rigs): the clean ankle within 5 cm
  of its planted level (the 5th percentile of both ankles' heights) and slower than 0.5 m/s. On
  these the figures measure what the noise does, not what the sole points would say.
Inputs scored:
- "clean": the truth's own points (ankles only, as the pipeline carries them; or ankles, heels and
  toes, as a detector with MediaPipe's 29-32 would give them);
- "noisy": the bench's noise model (motion.curves.noise.corrupt_tracks: 5 mm across and 15 mm along
  the depth, 2 % dropouts, 4 % gross outliers of 15-40 cm in bursts of 1-4 frames; three seeds)
  then the pipeline's stages before the sink (motion.curves.outliers.detect_outliers,
  motion.curves.splines.fit_positions with GCV), which is what the sink's positions are.
Metrics: per-frame F1 (both feet) against the truth's contacts; the floor (motion.body.contacts.
find_floor) on the renders with the take raised by 50 mm and tilted by 3° (about a horizontal
axis at 30° from X): its error is the largest distance, over the planted feet's places, between
the found plane and the true one; also the error of the found raise/tilt (the same fit on the
untouched take subtracted).

The detector's settings (ContactSettings) were chosen on render/walk alone (`--tune` runs the
grid and prints the best); render/dance and every BVH clip are held out.

    python bench/contacts.py            # prints the tables
    python bench/contacts.py --write    # ... and writes the section of bench/RESULTS.md
    python bench/contacts.py --tune     # the grid on the tuning clip
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import datetime
import itertools
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402
from bench.whole_body_clips import corrupt_keypoints  # noqa: E402
from motion.body.contacts import (ANKLE_SETTINGS, SOLE_SETTINGS, ContactSettings, FloorPlane, contact_scores, find_floor, foot_contacts,  # noqa: E402
                                  sole_contacts, HELD_OUT_CLIPS, TUNED_CLIPS)
from motion.curves.outliers import detect_outliers  # noqa: E402
from motion.curves.splines import fit_positions  # noqa: E402
from motion.formats.bvh import clip_effector_tracks, parse_bvh  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
SECTION = "Foot contacts and the floor"
SEEDS = (1, 2, 3)
TRUTH_HEIGHT_M, TRUTH_SPEED_M_S = 0.05, 0.5
RAISE_M, TILT_DEG, TILT_AXIS_DEG = 0.05, 3.0, 30.0
F1_TARGET, FLOOR_TARGET_MM = 0.95, 10.0


def render_points(clip: str):
    """(times, {"ankle", "heel", "toe"}: (N, 2, 3)) of a render's truth."""
    path = DATA / "render" / clip / "truth_joints.csv"
    a = np.genfromtxt(path, delimiter=",", names=True)
    pts = {k: np.stack([np.stack([a[f"{side}{name}{c}"] for c in "XYZ"], axis=1) for side in ("Left", "Right")], 1)
           for k, name in (("ankle", "Ankle"), ("heel", "Heel"), ("toe", "Toe"))}
    return a["time"], pts


def render_truth(times, pts) -> np.ndarray:
    return sole_contacts(times, np.stack([pts["heel"], pts["toe"]], axis=2), TRUTH_HEIGHT_M, TRUTH_SPEED_M_S)


def bvh_points(name: str):
    path = DATA / "mocap" / f"{name}.bvh"
    tracks = clip_effector_tracks(parse_bvh(path.read_text(), str(path)), str(path))
    return tracks.times, {"ankle": tracks.positions[:, 3:5].copy()}


def bvh_truth(times, pts) -> np.ndarray:
    ankle = pts["ankle"]
    level = FloorPlane.level(float(np.percentile(ankle[..., 1], 5.0)))
    return sole_contacts(times, ankle[:, :, None], TRUTH_HEIGHT_M, TRUTH_SPEED_M_S, floor=level)


def noisy(times, pts: dict, seed: int) -> dict:
    """The noise model then the pipeline's outlier and spline stages on every point."""
    kinds = list(pts)
    clean = np.concatenate([pts[k] for k in kinds], axis=1)            # (N, 2K, 3)
    nz, valid = corrupt_keypoints(times, clean, seed)
    valid = valid & ~detect_outliers(times, nz, valid)
    fitted, ok = fit_positions(times, np.where(valid[..., None], nz, np.nan), valid, times)
    fitted[~ok] = np.nan
    return {k: fitted[:, 2 * i:2 * i + 2] for i, k in enumerate(kinds)}


def inputs(times, pts):
    """[(label, points)] the clean points and each seed's noisy ones."""
    return [("clean", pts)] + [(f"noisy seed {s}", noisy(times, pts, s)) for s in SEEDS]


# This section's rule: each kind of point judged above its own planted level, the floor the plane of
# the samples lowered by SOLE_POINT_HEIGHT_M (soles=None); the sole models (MediaPipe's landmarks'
# heights, footprints, the tilt prior) are bench/soles.py's.
RULE = {"soles": None}
WHICH_RULE = ("**Which rule:** this section measures the rule before the sole models (`soles=None`: heels and toes "
              "judged as the renders' exact sole vertices, 22 mm up; ankles-only rows are the same under both rules) "
              "on points fed to motion.body.contacts, not the graph. What the default graph (`soles: mediapipe`) "
              "writes to contacts.csv and summary.json's floor is measured in [The floor and contacts from the "
              "detector's soles](#the-floor-and-contacts-from-the-detectors-soles-issue-27).")


def detect(times, pts, kinds, settings):
    return foot_contacts(times, pts["ankle"], pts.get("heel") if "heel" in kinds else None,
                         pts.get("toe") if "toe" in kinds else None, settings, **RULE)


def f1_of(times, pts, truth, kinds, settings) -> float:
    return contact_scores(detect(times, pts, kinds, settings).planted, truth)["f1"]


def tune(kinds) -> ContactSettings:
    """The grid on render/walk for one kind of input (ankles only, or with heels and toes): the
    settings with the best mean F1 over its clean and noisy inputs."""
    times, pts = render_points("walk")
    truth = render_truth(times, pts)
    cases = [p for _, p in inputs(times, pts)]
    grid = itertools.product((0.3, 0.45, 0.6), (0.5, 0.6, 0.9, 1.2), (0.02, 0.03, 0.04), (0.04, 0.05, 0.07, 0.09),
                             (0.1, 0.2), (0.0, 0.1, 0.17), (0.067, 0.133))
    best = None
    for von, voff, hon, hoff, mc, mg, w in grid:
        if voff < von or hoff < hon:
            continue
        s = ContactSettings(von, hon, voff, hoff, mc, mg, w)
        f = float(np.mean([f1_of(times, p, truth, kinds, s) for p in cases]))
        if best is None or f > best[0]:
            best = (f, s)
            print(f"{f:.4f} {s}", flush=True)
    return best[1]


def raise_and_tilt(raise_m: float = RAISE_M, tilt_deg: float = TILT_DEG,
                   axis_deg: float = TILT_AXIS_DEG) -> tuple[np.ndarray, np.ndarray, FloorPlane]:
    """(R, lift, floor): a world whose floor is raised by `raise_m` and tilted by `tilt_deg` about the
    horizontal axis `axis_deg` from +X toward +Z (0: about X, 90: about Z; a point p of the true world is
    R·p + lift there), and that floor in it."""
    a = np.radians(axis_deg)
    axis = np.array([np.cos(a), 0.0, np.sin(a)])
    th = np.radians(tilt_deg)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K
    lift = np.array([0.0, raise_m, 0.0])
    n = R @ np.array([0.0, 1.0, 0.0])
    return R, lift, FloorPlane(n, float(n @ lift))


def raised_and_tilted(pts: dict) -> tuple[dict, FloorPlane]:
    """The points in a world whose floor is raised by RAISE_M and tilted by TILT_DEG, and that floor."""
    R, lift, floor = raise_and_tilt()
    return {k: p @ R.T + lift for k, p in pts.items()}, floor


def floor_error_mm(found: FloorPlane, true: FloorPlane, feet: np.ndarray, planted: np.ndarray) -> float:
    """The largest height difference of two planes over the planted feet's horizontal places."""
    xz = feet[planted][:, [0, 2]]
    return float(1000 * np.nanmax(np.abs(found.height_at(xz) - true.height_at(xz))))


def floor_rows(clip: str):
    times, pts = render_points(clip)
    truth = render_truth(times, pts)
    rows = []
    for kinds in (("ankle", "heel", "toe"), ("ankle",)):
        for label, p in inputs(times, pts):
            moved, true = raised_and_tilted(p)

            def use(q):
                return q["ankle"], q["heel"] if "heel" in kinds else None, q["toe"] if "toe" in kinds else None

            found, _ = find_floor(times, *use(moved), **RULE)
            err = floor_error_mm(found, true, moved["ankle"], truth)
            rows.append((clip, "+".join(kinds), label, err, found.offset_m, found.tilt_deg, found.tilt_fit))
    return rows


# MediaPipe's ankle, heel and foot-index landmarks (27-32: left, right alternate).
MP_FOOT = (27, 28, 29, 30, 31, 32)
VIEW_SETS = {"cam1-cam4": ("cam1", "cam2", "cam3", "cam4"), "cam1+cam2": ("cam1", "cam2")}


def mediapipe_points(clip: str, views) -> dict:
    """MediaPipe's foot landmarks of the render (its mediapipe/camK.npy) triangulated with the true
    cameras (motion.capture.multiview, views off by more than 15 px dropped; no left/right swap
    undone), then the outlier and spline stages: {"ankle", "heel", "toe"}: (N, 2, 3)."""
    from motion.capture.multiview import load_camera_group

    root = DATA / "render" / clip
    group = load_camera_group(root / "calib.yaml").subset(list(views))
    lm = np.stack([np.load(root / "mediapipe" / f"{v}.npy") for v in views])[:, :, list(MP_FOOT)]
    tri = group.triangulate(lm[..., :2], lm[..., 3], max_reprojection_px=15.0)
    times = np.genfromtxt(root / "truth_joints.csv", delimiter=",", names=True)["time"]
    pts = np.where(tri.valid[..., None], tri.points, np.nan)
    valid = tri.valid & ~detect_outliers(times, pts, tri.valid)
    fitted, ok = fit_positions(times, np.where(valid[..., None], pts, np.nan), valid, times)
    fitted[~ok] = np.nan
    return {"ankle": fitted[:, 0:2], "heel": fitted[:, 2:4], "toe": fitted[:, 4:6]}


def mediapipe_rows():
    rows = []
    for clip in ("walk", "dance"):
        times, pts = render_points(clip)
        truth = render_truth(times, pts)
        for label, views in VIEW_SETS.items():
            p = mediapipe_points(clip, views)
            for kinds in (("ankle",), ("ankle", "heel", "toe")):
                sc = contact_scores(detect(times, p, kinds, None).planted, truth)
                floor, _ = find_floor(times, p["ankle"], p["heel"] if "heel" in kinds else None,
                                      p["toe"] if "toe" in kinds else None, **RULE)
                err = floor_error_mm(floor, FloorPlane.level(), pts["ankle"], truth)
                rows.append((f"render/{clip}", label, "+".join(kinds), sc, err, floor.tilt_deg))
    return rows


def contact_rows():
    rows = []
    for clip in ("walk", "dance"):
        times, pts = render_points(clip)
        truth = render_truth(times, pts)
        for kinds in (("ankle",), ("ankle", "heel", "toe")):
            for label, p in inputs(times, pts):
                sc = contact_scores(detect(times, p, kinds, None).planted, truth)
                rows.append((f"render/{clip}", "+".join(kinds), label, sc, truth.mean()))
    for name in ("07_03", "16_15", "16_36", "13_32", "xia_neutral_walk_01"):
        times, pts = bvh_points(name)
        truth = bvh_truth(times, pts)
        for label, p in inputs(times, pts):
            sc = contact_scores(detect(times, p, ("ankle",), None).planted, truth)
            rows.append((f"mocap/{name}", "ankle", label, sc, truth.mean()))
    return rows


def section() -> str:
    def said(s):
        return (f"strict {s.speed_on_m_s} m/s and {s.height_on_m * 1000:.0f} mm, loose {s.speed_off_m_s} m/s and "
                f"{s.height_off_m * 1000:.0f} mm, shortest contact {s.min_contact_s} s, gaps under {s.min_gap_s} s "
                f"closed, speed over {s.speed_window_s} s")

    lines = [f"## {SECTION}", "",
             WHICH_RULE, "",
             f"`python bench/contacts.py --write` ({datetime.date.today().isoformat()}; {results.machine()}). "
             "motion.body.contacts: foot contacts (issue #27) and the floor under the planted feet.",
             f"Settings chosen on {', '.join(TUNED_CLIPS)} only (`--tune`: a grid of strict/loose speed and height, "
             "shortest contact and gap, speed window; the best mean F1 over its clean and noisy inputs), one set per "
             f"input: ANKLE_SETTINGS {said(ANKLE_SETTINGS)}; SOLE_SETTINGS (with heels and toes) {said(SOLE_SETTINGS)}. "
             f"Held out: {', '.join(HELD_OUT_CLIPS)}.",
             f"Truth: the renders' heel or toe sole vertex within {TRUTH_HEIGHT_M * 100:.0f} cm of the floor and slower "
             f"than {TRUTH_SPEED_M_S} m/s; the BVH clips' clean ankle within {TRUTH_HEIGHT_M * 100:.0f} cm of its planted "
             f"level and slower than {TRUTH_SPEED_M_S} m/s (no sole points in those rigs). Noisy: the bench's noise "
             f"model (seeds {', '.join(map(str, SEEDS))}), then the outlier and spline stages.", "",
             "### Contacts: per-frame F1 against the truth (target >= 0.95)", "",
             "| clip | points | input | precision | recall | F1 | truth planted |", "|---|---|---|---|---|---|---|"]
    for clip, kinds, label, sc, share in contact_rows():
        tag = " (tuning)" if clip in TUNED_CLIPS else ""
        lines.append(f"| {clip}{tag} | {kinds} | {label} | {sc['precision']:.3f} | {sc['recall']:.3f} | "
                     f"**{sc['f1']:.3f}** | {100 * share:.0f} % |")
    lines += ["", "### A real detector: MediaPipe's landmarks of the renders", "",
              "MediaPipe's ankle, heel and foot-index landmarks (mediapipe/camK.npy) triangulated with the true "
              "cameras (views off by more than 15 px dropped, no left/right swap undone), then the outlier and "
              "spline stages; contacts F1 against the same truth, the floor's error against the true floor "
              "(Y = 0) over the planted feet's places.", "",
              "| clip | views | points | precision | recall | F1 | floor error mm | tilt ° |", "|---|---|---|---|---|---|---|---|"]
    for clip, views, kinds, sc, err, tilt in mediapipe_rows():
        tag = " (tuning)" if clip in TUNED_CLIPS else ""
        lines.append(f"| {clip}{tag} | {views} | {kinds} | {sc['precision']:.3f} | {sc['recall']:.3f} | "
                     f"**{sc['f1']:.3f}** | {err:.0f} | {tilt:.2f} |")
    lines += ["", f"### The floor: the take raised {RAISE_M * 1000:.0f} mm and tilted {TILT_DEG}° (target within "
              f"{FLOOR_TARGET_MM:.0f} mm)", "",
              "Error: the largest distance between the found plane and the true one over the planted feet's places "
              f"(the true floor: offset {RAISE_M:.3f} m, tilt {TILT_DEG:.2f}°). The fit turns and moves with the take, "
              "so the untouched take's error is the same.", "",
              "| clip | points | input | error mm | offset m | tilt ° | tilt fit |",
              "|---|---|---|---|---|---|---|"]
    for clip, kinds, label, err, off, tilt, fitted in floor_rows("walk") + floor_rows("dance"):
        tag = " (tuning)" if f"render/{clip}" in TUNED_CLIPS else ""
        lines.append(f"| render/{clip}{tag} | {kinds} | {label} | **{err:.1f}** | {off:.3f} | "
                     f"{tilt:.2f} | {fitted} |")
    lines += ["", "What this says:",
              "- Ankles alone (all the pipeline's takes carry; contacts.csv is found from them) fall short of the "
              "0.95 target on the walk (0.86-0.90): from heel-off to toe-off the toe is still planted while the "
              "ankle rises and moves at 1-2 m/s, and no speed or height rule on the ankle sees that. With the heel "
              "and toe points (MediaPipe 29-32) the walk reaches 0.87-0.96 (0.955 clean) and the held-out dance 0.96-0.98: the "
              "dancer's left foot swivels on the floor at up to 0.8 m/s at the heel (not planted by the truth) while "
              "its ankle stays under 0.45 m/s, which the ankle alone takes for planted (precision 0.78).",
              "- The BVH clips' truth is the clean ankle's own rule, so those rows measure the noise's effect (none "
              "to speak of: noisy = clean within 0.03) and the rule's misfit: 07_03's and the jog 16_36's stance "
              "ankles roll faster than 0.5 m/s (the jog's truth is planted in 8 % of its frames); the Xia walk "
              "0.94-0.95, 16_15 and the jump 13_32 0.95-0.98.",
              f"- The floor from the planted soles is within {FLOOR_TARGET_MM:.0f} mm on the walk (1-3 mm; the sole "
              "points' planted height, 22 mm, was measured there) and 13-14 mm on the held-out dance (its heel and "
              "toe vertices stand 30-37 mm up: the dancer is on her toes), tilt within 0.05° (walk) and 0.8° "
              "(dance). From the ankles alone it is off by the person's ankle height against the prior's 0.08 m: "
              "44 mm (walk: the render's ankle joint is 0.12 m above the sole) and 64 mm (dance). The scaler's "
              "`floor: feet` therefore stays an option (the default keeps the calibration's floor); the heels and "
              "toes are now triangulated with the other keypoints (\"Heels and toes through the video graph\").",
              "- A real detector: on MediaPipe's landmarks of the renders contacts reach 0.86-0.89 F1 from four "
              "views and 0.76-0.83 from the pair cam1+cam2 (the pipeline's case), its heel and foot-index adding "
              "little (they are 25-36 mm from the sole vertices the settings and SOLE_POINT_HEIGHT_M were chosen "
              "on); the floor from its soles is 25-53 mm off (ankles: 42-95 mm), and the dancer in place gives "
              "tilts of 2.5-12° from its scatter. The 0.95 target is met only with exact sole points."]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true")
    ap.add_argument("--tune", action="store_true")
    a = ap.parse_args(argv)
    if a.tune:
        for kinds in (("ankle",), ("ankle", "heel", "toe")):
            print("+".join(kinds), tune(kinds))
        return 0
    results.print_and_write(SECTION, section(), a.write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
