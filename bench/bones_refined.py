"""Benchmark: does a refined calibration bring a pair's bones to the four cameras' lengths? (issue #16)

Each bone (motion.body.lengths.BONES) as a demo pair triangulates its keypoints (the median over
the take, left and right fixed: bench.whole_body.reference_points on the pair), against the same
median from all four cameras, with the lab calibration as given and after the principal-point
refinement that `python -m tools.calibrate refine` makes with 3+ cameras
(motion.capture.multiview.refine_principal_points on all four cameras' left/right-fixed effectors;
issue #9's accepted remedy for a calibration that disagrees: refine once with 3+ cameras, then film
with two). The reference is re-triangulated with each calibration. The graph's own bone lengths
(bench/whole_body.py, the scaler's estimate) follow the pair's triangulation within a point or two.

    python bench/bones_refined.py            # prints the table
    python bench/bones_refined.py --write    # ... and writes its section of bench/RESULTS.md
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import itertools
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.video import CAMERAS, demo_section_main, load_demo, stacked, triangulate  # noqa: E402
from bench.whole_body import TARGET_BONE, TUNING, reference_bones, reference_points  # noqa: E402

SECTION = "Whole body, bones and the calibration"


def bone_errors(group, st, names, reference: dict) -> dict:
    """{bone: the pair's median length / the reference's - 1} for camera `names` of `group`."""
    idx = [CAMERAS.index(n) for n in names]
    sub, views = group.subset(list(names)), st.views(idx)
    lengths = reference_bones(reference_points(sub, views, triangulate(sub, views, fix=True)))
    return {k: lengths[k] / reference[k] - 1.0 for k in lengths}


def bench(demo: Path) -> dict:
    from motion.capture.multiview import refine_principal_points

    group, _, tracks, _ = load_demo(demo)
    st = stacked(tracks, CAMERAS)
    ref = triangulate(group, st, fix=True)
    refined = refine_principal_points(group, ref.points_px, ref.confidence)
    out = {"offsets_px": refined.offsets.tolist(), "pairs": []}
    calibrations = {"as given": group, "refined": refined.group}
    references = {k: reference_bones(reference_points(g, st, triangulate(g, st, fix=True)))
                  for k, g in calibrations.items()}
    for a, b in itertools.combinations(range(len(CAMERAS)), 2):
        names = (CAMERAS[a], CAMERAS[b])
        out["pairs"].append({"pair": list(names), "tuning": names in TUNING, "cam03": "cam03" in names,
                             **{k: bone_errors(g, st, names, references[k]) for k, g in calibrations.items()}})
    return out


def format_section(r: dict, meta: dict) -> str:
    bones = list(r["pairs"][0]["as given"])
    lines = [f"## {SECTION}", "",
             f"`python bench/bones_refined.py --write` on {meta['date']}, {meta['machine']}; load average "
             f"{meta['load']} at the start (no times are measured). Each bone as the pair triangulates it (the "
             "median over the take) against the four cameras' median, with the lab calibration as given and after "
             "`tools.calibrate refine`'s principal-point offsets (fitted on all four cameras: "
             + ", ".join(f"{n} ({o[0]:+.0f}, {o[1]:+.0f}) px" for n, o in zip(CAMERAS, r["offsets_px"]))
             + "), the reference re-triangulated with each. %, as given → refined; the target is within "
             f"{100 * TARGET_BONE:.0f} % on the pairs without cam03.", "",
             "| pair | set | " + " | ".join(bones) + " | worst |", "|---|---|" + "---|" * (len(bones) + 1)]
    for p in r["pairs"]:
        worst = [max(abs(v) for v in p[k].values()) for k in ("as given", "refined")]
        cells = [f"{100 * p['as given'][b]:+.1f} → {100 * p['refined'][b]:+.1f}" for b in bones]
        lines.append(f"| {' + '.join(p['pair'])} | {'tuning' if p['tuning'] else 'held out'} | " + " | ".join(cells)
                     + f" | {100 * worst[0]:.1f} → {100 * worst[1]:.1f} |")
    front = [p for p in r["pairs"] if not p["cam03"]]
    met = {k: sum(max(abs(v) for v in p[k].values()) <= TARGET_BONE for p in front) for k in ("as given", "refined")}
    lines += ["", f"Pairs without cam03 with every bone within {100 * TARGET_BONE:.0f} %: {met['as given']} of "
              f"{len(front)} as given, {met['refined']} of {len(front)} refined."]
    return "\n".join(lines)


def main(argv=None) -> int:
    return demo_section_main(argv, __doc__, "bench/bones_refined.py", SECTION, bench, format_section)


if __name__ == "__main__":
    raise SystemExit(main())
