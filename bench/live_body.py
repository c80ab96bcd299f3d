"""Benchmark of the live bone hold's shoulders and elbows (issue #16): every pair of the Pose2Sim
demo as the live graph's triangulate takes it (frame by frame: nodes.triangulate.live_pose_triangulation
with graphs/live_pose.yaml's settings), the shoulders and elbows published (motion.capture.pose.body_points_of)
plain, holding the bones live (motion.capture.pose.BoneLengthHold: each bone's median over its first
`bone_warmup` frames seen whole, then fixed; LivePoseTriangulation.held_limbs) and holding the whole
take's lengths (what a recorded take gets: motion.capture.pose.limbs_holding_bone_lengths), against the
same points from all four cameras (bench.whole_body.reference_points), on the frames after the warm-up
(+5). The tuning pairs are bench/whole_body.py's (cam01+cam02, cam03+cam04); the others are held out.

    python bench/live_body.py            # prints the table
    python bench/live_body.py --write    # ... and writes the "Whole body, live" section of bench/RESULTS.md
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import itertools
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402
from bench.video import CAMERAS, demo_section_main, load_demo, stacked, triangulate  # noqa: E402
from bench.whole_body import TUNING, reference_points  # noqa: E402

SECTION = "Whole body, live"
ARMS = ("LeftShoulder", "RightShoulder", "LeftElbow", "RightElbow")
AFTER_WARMUP = 5            # frames after the warm-up before scoring (the last bones' lengths settle)


def arm_distances(points, reference, frames) -> tuple[list, list]:
    """(median, p95) mm per ARMS point over `frames`."""
    d = 1000.0 * np.linalg.norm(points[frames] - reference[frames], axis=-1)
    return ([float(np.nanmedian(d[:, i])) for i in range(d.shape[1])],
            [float(np.nanpercentile(d[:, i], 95)) for i in range(d.shape[1])])


def bench(demo: Path) -> dict:
    from bus.params import resolve_params
    from motion.capture.pose import (LOW_CONFIDENCE, OK, body_points_of, left_right_of_views, limb_points,
                                     limbs_holding_bone_lengths, swap_limb_points)
    from nodes.triangulate import Triangulate, live_pose_triangulation

    group, _, tracks, _ = load_demo(demo)
    st = stacked(tracks, CAMERAS)
    reference = reference_points(group, st, triangulate(group, st, fix=True))[:, 5:9]
    given = results.graph_params("live_pose.yaml", "triangulate", ("max_reprojection_px", "max_epipolar_px"))
    params = resolve_params(Triangulate.params, given, "bench triangulate")
    rows = []
    for a, b in itertools.combinations(range(len(CAMERAS)), 2):
        names = (CAMERAS[a], CAMERAS[b])
        pair = group.subset(list(names))
        v = st.views((a, b))
        reason = np.where(np.isfinite(v.px).all(-1), OK, LOW_CONFIDENCE).astype(np.uint8)
        live = live_pose_triangulation(pair, params)
        plain, held = [], []
        for t in range(v.px.shape[1]):
            r = live.push(v.px[:, t], v.conf[:, t], reason[:, t], v.kpx[:, t], v.kconf[:, t])
            plain.append(body_points_of(pair, [r], params["max_reprojection_px"])[0][0, :4])
            held.append(body_points_of(pair, [r], params["max_reprojection_px"], held=live.held_limbs[None])[0][0, :4])
        # A recorded take: the left/right fix and the bone lengths over the whole take.
        lr = left_right_of_views(pair, v.px, v.conf, v.kpx, v.kconf)
        gate = params["max_reprojection_px"]
        fit = pair.triangulate(lr.points_px, lr.confidence, max_reprojection_px=gate)
        limb_px, limb_conf = swap_limb_points(*limb_points(v.px, v.conf, v.kpx, v.kconf), lr.swapped)
        take, _ = limbs_holding_bone_lengths(pair, limb_px, limb_conf, fit.points, fit.valid, None, gate)
        frames = np.arange(v.px.shape[1]) >= params["bone_warmup"] + AFTER_WARMUP
        row = {"pair": list(names), "tuning": names in TUNING, "frames": int(frames.sum()),
               "lengths_live": live.bones.lengths.tolist()}
        for key, pts in (("plain", np.array(plain)), ("live", np.array(held)), ("take", take[:, 5:9])):
            row[key] = arm_distances(pts, reference, frames)
        rows.append(row)
        print(" + ".join(names), "done", flush=True)
    return {"bone_warmup": params["bone_warmup"], "pairs": rows}


def format_section(r: dict, meta: dict) -> str:
    lines = [f"## {SECTION}", "",
             f"`python bench/live_body.py --write` on {meta['date']}, {meta['machine']}; load average {meta['load']} "
             "at the start (no times are measured). The shoulders and elbows of every demo pair as the live graph's "
             "triangulate publishes them (graphs/live_pose.yaml's settings, frame by frame): plain, holding the bones "
             f"live (each bone's median over its first {r['bone_warmup']} frames seen whole, then fixed: "
             "motion.capture.pose.BoneLengthHold), and, for comparison, holding the whole take's lengths (what a "
             "recorded take gets offline), against the same points from all four cameras (bench/whole_body.py's "
             f"reference), on the frames from {r['bone_warmup'] + AFTER_WARMUP} on. Tuning pairs cam01+cam02 and "
             "cam03+cam04 (bench/whole_body.py's); the others held out. mm, median / p95, "
             + ", ".join(ARMS) + ":", "",
             "| pair | set | plain | live hold | whole-take hold |", "|---|---|---|---|---|"]
    for p in r["pairs"]:
        cells = [" · ".join(f"{m:.0f}/{q:.0f}" for m, q in zip(*p[k])) for k in ("plain", "live", "take")]
        lines.append(f"| {' + '.join(p['pair'])} | {'tuning' if p['tuning'] else 'held out'} | " + " | ".join(cells) + " |")
    def count(key, than, pairs, stat):
        """Cells (pair x point) of `pairs` whose `stat` (0 median, 1 p95) under `key` is below `than`'s."""
        return sum(x < y for p in pairs for x, y in zip(p[key][stat], p[than][stat]))

    tuning = [p for p in r["pairs"] if p["tuning"]]
    held_out = [p for p in r["pairs"] if not p["tuning"]]
    worst = max((x - y, " + ".join(p["pair"]), ARMS[i]) for p in tuning
                for i, (x, y) in enumerate(zip(p["live"][0], p["plain"][0])))
    lines += ["", f"The live hold lowers the p95 in {count('live', 'plain', tuning, 1)} of {4 * len(tuning)} cells on "
              f"the tuning pairs and {count('live', 'plain', held_out, 1)} of {4 * len(held_out)} held out; its "
              f"median is below the whole-take hold's in {count('live', 'take', r['pairs'], 0)} of "
              f"{4 * len(r['pairs'])} cells. The largest rise of a median on a tuning pair: {worst[0]:+.0f} mm "
              f"({worst[1]}, {worst[2]})."]
    return "\n".join(lines)


def main(argv=None) -> int:
    return demo_section_main(argv, __doc__, "bench/live_body.py", SECTION, bench, format_section)


if __name__ == "__main__":
    raise SystemExit(main())
