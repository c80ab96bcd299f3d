"""Back views' left and right (issue #25): the offline left/right decision of each limb against the truth.

The renders (../shared/data/render walk and dance), each pair of the four cameras, MediaPipe's
precomputed landmarks (mediapipe/camK.npy, as tests/test_truth.py feeds them):
motion.capture.pose.left_right_of_views over the whole clip, then each frame's limbs triangulated
with the labels it chose (a plain DLT, no gate) and judged against the truth: a limb-frame is
wrong where its points (shoulder, elbow, wrist; hip, knee, ankle) lie nearer the truth's other
side's than their own (mean over the three). The anatomy term is weighed per frame by
motion.capture.pose.LIMB_ANATOMY_PER_SINE times the sine between the views' rays to the head
(motion.capture.multiview.resolve_left_right_offline's `anatomy_per_sine`), chosen on the **dance**,
where the defect was (cam2 + cam3: cam3 sees the dancer from behind); the walk is held out.
Before (main): the anatomy weighed 0.02 in every frame (`anatomy_per_sine=None`).

Then, given two bench/truth.py `--json` files of the same logged detections replayed through main's
stages and this branch's (`--before`, `--after`), each joint's median / p95 mm after the per-joint
offset, per pair, before -> after.

    python bench/back_views.py                                  # the grid; prints the tables
    python bench/back_views.py --before A.json --after B.json --write   # ... and the section in RESULTS
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import datetime
import itertools
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402
from bench.renders import CAMERAS, RENDER, render_keypoints  # noqa: E402
from bench.truth import APART_RANGE, azimuth_apart_deg, load_truth  # noqa: E402
from bench.whole_body import POINTS  # noqa: E402
from motion.capture.multiview import load_camera_group  # noqa: E402
from motion.capture.pose import (KEYPOINT_NAMES, LIMB_ANATOMY_PER_SINE, LIMB_SWAP_GROUPS, left_right_of_views,  # noqa: E402
                                 limb_points, swap_limb_points)

SECTION = "Back views' left and right"
TUNING_CLIP, HELD_OUT = "dance", "walk"
WEIGHTS = (None, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0)          # None: before (0.02 in every frame)
LIMBS = ("arms", "legs")


def render_views(clip: str, cameras, root: Path = RENDER):
    """(effectors_px, effectors_conf, keypoints_px, keypoints_conf) of the cameras' precomputed
    landmarks, (V, T, ...): the effectors the ears' midpoint, the wrists and the ankles."""
    k = {n: i for i, n in enumerate(KEYPOINT_NAMES)}
    out = []
    for cam in cameras:
        kp, kc = render_keypoints(clip, cam, root=root)
        eff = np.stack([(kp[:, k["left_ear"]] + kp[:, k["right_ear"]]) / 2] +
                       [kp[:, k[n]] for n in ("left_wrist", "right_wrist", "left_ankle", "right_ankle")], axis=1)
        ec = np.stack([np.minimum(kc[:, k["left_ear"]], kc[:, k["right_ear"]])] +
                      [kc[:, k[n]] for n in ("left_wrist", "right_wrist", "left_ankle", "right_ankle")], axis=1)
        out.append((eff, ec, kp, kc))
    return tuple(np.stack([v[f] for v in out]) for f in range(4))


def crossed_limbs(group, limb_px, limb_conf, truth) -> np.ndarray:
    """(T, 2) arms, legs: the limb's triangulated points lie nearer the truth's other side's than their own."""
    X = group.triangulate(limb_px, limb_conf, max_reprojection_px=np.inf).points
    out = []
    for pairs in LIMB_SWAP_GROUPS:
        own = np.mean([np.linalg.norm(X[:, a] - truth[:, a], axis=-1) + np.linalg.norm(X[:, b] - truth[:, b], axis=-1)
                       for a, b in pairs], axis=0)
        other = np.mean([np.linalg.norm(X[:, a] - truth[:, b], axis=-1) + np.linalg.norm(X[:, b] - truth[:, a], axis=-1)
                         for a, b in pairs], axis=0)
        out.append(other < own)
    return np.stack(out, axis=-1)


def grid(root: Path = RENDER, weights=WEIGHTS) -> dict:
    """{clip: {pair: {weight: {"arms": frames, "legs": frames, "legs_frames": [...]}}}} and each pair's apart."""
    out, apart = {}, {}
    for clip in (TUNING_CLIP, HELD_OUT):
        full = load_camera_group(root / clip / "calib.yaml")
        truth = load_truth(root / clip)[:, :13]
        views = render_views(clip, CAMERAS, root)
        out[clip], apart[clip] = {}, {}
        for a, b in itertools.combinations(range(len(CAMERAS)), 2):
            pair = f"{CAMERAS[a]}+{CAMERAS[b]}"
            apart[clip][pair] = azimuth_apart_deg(full, a, b)
            g = full.subset([CAMERAS[a], CAMERAS[b]])
            E, C, K, KC = (v[[a, b]] for v in views)
            px, conf = limb_points(E, C, K, KC)
            out[clip][pair] = {}
            for w in weights:
                lr = left_right_of_views(g, E, C, K, KC, track_max_px=15.0, anatomy_per_sine=w)
                c = crossed_limbs(g, *swap_limb_points(px, conf, lr.swapped), truth)
                out[clip][pair][str(w)] = {"arms": int(c[:, 0].sum()), "legs": int(c[:, 1].sum()),
                                           "legs_frames": np.where(c[:, 1])[0].tolist()}
    return {"grid": out, "apart": apart}


def _scored(apart: float) -> bool:
    return APART_RANGE[0] <= apart <= APART_RANGE[1]


def format_grid(g: dict) -> list[str]:
    L = ["### Limb-frames decided wrong (arms / legs, 120 frames), by the anatomy term's weight per unit sine", "",
         "| clip | pair | apart | " + " | ".join("before (0.02)" if w is None else
                                                   (f"**{w}**" if w == LIMB_ANATOMY_PER_SINE else str(w)) for w in WEIGHTS) + " |",
         "|---|---|---:|" + "---:|" * len(WEIGHTS)]
    for clip, pairs in g["grid"].items():
        role = "tuning" if clip == TUNING_CLIP else "held out"
        for pair, by_w in pairs.items():
            apart = g["apart"][clip][pair]
            tag = "" if _scored(apart) else " *facing*"
            L.append(f"| {clip} ({role}) | {pair}{tag} | {apart:.0f}° | " +
                     " | ".join(f"{by_w[str(w)]['arms']} / {by_w[str(w)]['legs']}" for w in WEIGHTS) + " |")
        tot = {str(w): [sum(p[str(w)][k] for pr, p in pairs.items() if _scored(g["apart"][clip][pr])) for k in LIMBS]
               for w in WEIGHTS}
        L.append(f"| {clip} | sum, pairs 60-150° | | " + " | ".join(f"{a} / {b}" for a, b in tot.values()) + " |")
    return L


def _rows(path: Path) -> dict:
    r = json.loads(Path(path).read_text())
    return {(row["clip"], "+".join(row["pair"])): row for row in r["rows"] if row["graph"] == "video"}


def format_before_after(before: Path, after: Path) -> list[str]:
    A, B = _rows(before), _rows(after)
    L = ["### Before (main) and after (this change): the same logged detections replayed through the stages "
         "(bench/truth.py --detections), motion.bvh, each joint's median / p95 mm after the per-joint offset", "",
         "| clip | pair | " + " | ".join(POINTS) + " |", "|---|---|" + "---|" * len(POINTS)]
    worst = []
    for key in sorted(A, key=lambda k: (k[0] != TUNING_CLIP, k[1])):
        if key not in B:
            continue
        a, b = A[key]["budget"]["bvh"], B[key]["budget"]["bvh"]
        cells = []
        for p in POINTS:
            cells.append(f"{a[p]['median_offset']:.0f}→{b[p]['median_offset']:.0f} / {a[p]['p95_offset']:.0f}→{b[p]['p95_offset']:.0f}")
            worst.append((b[p]["p95_offset"] - a[p]["p95_offset"], key, p))
        role = "tuning" if key[0] == TUNING_CLIP else "held out"
        L.append(f"| {key[0]} ({role}) | {key[1]} | " + " | ".join(cells) + " |")
    L += ["", "Mean over the 13 joints, median / p95 mm, before → after:", ""]
    for key in sorted(A, key=lambda k: (k[0] != TUNING_CLIP, k[1])):
        if key not in B:
            continue
        a, b = A[key]["budget"]["bvh"], B[key]["budget"]["bvh"]
        ma, mb = (np.mean([d[p]["median_offset"] for p in POINTS]) for d in (a, b))
        pa, pb = (np.mean([d[p]["p95_offset"] for p in POINTS]) for d in (a, b))
        L.append(f"- {key[0]} {key[1]}: {ma:.1f} / {pa:.1f} → {mb:.1f} / {pb:.1f}")
    w = max(worst)
    L += ["", f"The largest p95 increase of any joint on any pair: {w[0]:+.1f} mm ({w[1][0]} {w[1][1]} {w[2]})."]
    return L


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--render", type=Path, default=RENDER)
    ap.add_argument("--before", type=Path, default=None, help="bench/truth.py --json of main's stages")
    ap.add_argument("--after", type=Path, default=None, help="bench/truth.py --json of this branch's stages")
    ap.add_argument("--notes", type=Path, default=None, help="text appended to the section (the run's commands, what it says)")
    ap.add_argument("--write", action="store_true", help=f"write the {SECTION!r} section of bench/RESULTS.md")
    args = ap.parse_args(argv)
    if not (args.render / "dance" / "truth.csv").exists():
        print(f"bench/back_views.py: the rendered clips are not at {args.render}", file=sys.stderr)
        return 2
    t0 = datetime.datetime.now()
    g = grid(args.render)
    L = [f"## {SECTION}", "",
         f"`python bench/back_views.py --before A.json --after B.json --notes NOTES --write`, {t0:%Y-%m-%d %H:%M}; "
         f"{results.machine()}. The left/right decision over a take (motion.capture.pose.left_right_of_views) on "
         f"the renders' precomputed MediaPipe landmarks, judged against the truth (bench/back_views.py's docstring). "
         f"The anatomy weight was chosen on the **{TUNING_CLIP}**; the **{HELD_OUT}** is held out.", ""]
    L += format_grid(g)
    if args.before and args.after:
        L += [""] + format_before_after(args.before, args.after)
    if args.notes:
        L += ["", args.notes.read_text().rstrip()]
    results.print_and_write(SECTION, "\n".join(L), args.write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
