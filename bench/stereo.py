"""Benchmark of the stereo front end: marker detection + triangulation, speed and accuracy.

Speed: 640x480 pairs rendered by the synthetic rig (the generated walk), detected with the colour
detector and triangulated exactly as the triangulate node does (motion.capture.stereo.triangulate_pair),
in one process; beside it, in the same run and interleaved pass by pass, the floor of a bare
cv2.cvtColor(BGR2HSV) + cv2.inRange over both full images. Reported: pairs/s of each and their
ratio (the median of the per-pass ratios, which a shared machine's load changes less).

Accuracy: the real mocap clips rendered by the synthetic source's own code
(nodes.stereo_capture.synthetic_motion drawn by motion.capture.synthetic.SyntheticTake: 640x480, the
wide-baseline rig at about 5.5 m, markers of `marker_radius_m`), with and without image noise;
median and 95th percentile 3D error of the valid effectors against the truth, and the fraction
of effectors valid.

    python bench/stereo.py                 # full run, prints the numbers
    python bench/stereo.py --write         # ... and writes the "Stereo" section of bench/RESULTS.md
    python bench/stereo.py --quick         # a small run (what the tests call)
"""
from __future__ import annotations

import argparse
import datetime
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from motion.body.model import Character  # noqa: E402
from motion.capture.markers import ColorMarkerDetector, DEFAULT_HSV_RANGES  # noqa: E402
from motion.capture.synthetic import SyntheticTake, default_rig  # noqa: E402
from nodes.stereo_capture import synthetic_motion  # noqa: E402
from motion.capture.stereo import triangulate_pair  # noqa: E402
from bench import results  # noqa: E402

MAX_REPROJECTION_PX = 3.0     # the triangulate node's defaults
MAX_EPIPOLAR_PX = 4.0
MIN_FILL = None               # the triangulate node's default: the colour detector's own
SHARED_DATA = Path(os.environ.get("MOCAP_SHARED_DATA", ROOT.parent / "shared" / "data"))



def render_sequence(motion: str = "", n: int | None = None, fps: float = 30.0, duration_s: float = 8.0,
                    noise_sigma: float = 2.0, marker_radius_m: float = 0.04, seed: int = 0,
                    occluders: int = 0):
    """(rig, stamps, truth (N, 5, 3), pairs [(left, right)]) as the synthetic source renders them."""
    character = Character()
    take = SyntheticTake(default_rig(character=character), *synthetic_motion(motion, fps, duration_s, seed, character),
                         marker_radius_m=marker_radius_m, noise_sigma=noise_sigma, occluders=occluders, seed=seed)
    n = len(take) if n is None else min(n, len(take))
    return take.rig, take.stamps[:n], take.truth[:n], [take.pair(i) for i in range(n)]


def run_pipeline(calibration, pairs, min_fill: float | None = MIN_FILL) -> tuple[np.ndarray, np.ndarray]:
    """Fresh detectors (a new recording), every pair through triangulate_pair: (positions, valid)."""
    kw = {} if min_fill is None else {"min_fill": min_fill}
    detectors = [ColorMarkerDetector(**kw), ColorMarkerDetector(**kw)]
    pos = np.empty((len(pairs), 5, 3))
    valid = np.empty((len(pairs), 5), bool)
    for i, (left, right) in enumerate(pairs):
        r = triangulate_pair(calibration, detectors, left, right, MAX_REPROJECTION_PX, MAX_EPIPOLAR_PX)
        pos[i], valid[i] = r.positions, r.valid
    return pos, valid


def floor_pass(pairs) -> int:
    """The bare per-pixel work any colour detector needs: HSV conversion and one inRange per image."""
    lo, hi = DEFAULT_HSV_RANGES["LeftHand"].bounds()[0]
    total = 0
    for left, right in pairs:
        for img in (left, right):
            total += int(cv2.inRange(cv2.cvtColor(img, cv2.COLOR_BGR2HSV), lo, hi)[0, 0])
    return total


def throughput(n_pairs: int = 240, passes: int = 5, noise_sigma: float = 2.0) -> dict:
    rig, _, _, pairs = render_sequence(n=n_pairs, noise_sigma=noise_sigma)
    calib = rig.calibration
    run_pipeline(calib, pairs[:10])          # warm-up (imports, first allocations)
    floor_pass(pairs[:10])
    pipe, floor = [], []
    for _ in range(passes):
        t0 = time.perf_counter()
        run_pipeline(calib, pairs)
        pipe.append(len(pairs) / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        floor_pass(pairs)
        floor.append(len(pairs) / (time.perf_counter() - t0))
    pipe, floor = np.array(pipe), np.array(floor)
    return {"pairs": len(pairs), "passes": passes, "pipeline_pairs_s": float(np.median(pipe)),
            "pipeline_best_pairs_s": float(pipe.max()), "floor_pairs_s": float(np.median(floor)),
            "ratio": float(np.median(pipe / floor))}


def accuracy(clips: list[Path], noise_levels=(0.0, 2.0), fps: float = 30.0, marker_radius_m: float = 0.04,
             max_frames: int | None = None, min_fill_alternatives=()) -> dict:
    """{noise: {clip name: {...}, "all": {...}}} with median/p95 error (mm), fraction valid, frames;
    each of min_fill_alternatives adds "all, min_fill X" per noise level, from the same renders."""
    out = {}
    if not clips:
        return out
    for noise in noise_levels:
        per, errs_all, valid_all = {}, [], []
        alt = {m: ([], []) for m in min_fill_alternatives}
        for clip in clips:
            rig, _, truth, pairs = render_sequence(str(clip), n=max_frames, fps=fps, noise_sigma=noise,
                                                   marker_radius_m=marker_radius_m)
            pos, valid = run_pipeline(rig.calibration, pairs)
            err = np.linalg.norm(pos - truth, axis=-1)[valid] * 1000.0
            per[clip.name] = _summary(err, valid)
            errs_all.append(err)
            valid_all.append(valid)
            for m, (e, v) in alt.items():
                pos, valid = run_pipeline(rig.calibration, pairs, m)
                e.append(np.linalg.norm(pos - truth, axis=-1)[valid] * 1000.0)
                v.append(valid)
        per["all"] = _summary(np.concatenate(errs_all), np.concatenate(valid_all))
        for m, (e, v) in alt.items():
            per[f"all, min_fill {m:g}"] = _summary(np.concatenate(e), np.concatenate(v))
        out[noise] = per
    return out


def _summary(err_mm: np.ndarray, valid: np.ndarray) -> dict:
    return {"median_mm": float(np.median(err_mm)) if err_mm.size else float("nan"),
            "p95_mm": float(np.percentile(err_mm, 95)) if err_mm.size else float("nan"),
            "valid": float(np.mean(valid)), "frames": int(valid.shape[0])}


def machine() -> str:
    return results.machine(f"OpenCV {cv2.__version__}")


def section(speed: dict, acc: dict, marker_radius_m: float, fps: float) -> str:
    calib = default_rig().calibration
    distance = float(np.mean(np.linalg.norm(calib.centres()[:, [0, 2]], axis=1)))
    min_fill = ColorMarkerDetector().min_fill if MIN_FILL is None else MIN_FILL
    lines = ["## Stereo", "",
             f"`python bench/stereo.py --write`, {datetime.date.today().isoformat()}; {machine()} "
             "(a 2-core machine shared with other work: rates vary from run to run, the ratio less).", "",
             "Detection (colour markers, tracking windows) + triangulation (undistort, DLT, reprojection "
             "error, epipolar check, world transform) as `nodes/triangulate.py` runs it, one process, "
             f"{speed['pairs']} rendered 640x480 pairs of the generated walk (noise sigma 2), "
             f"{speed['passes']} passes; floor = bare `cv2.cvtColor(BGR2HSV)` + `cv2.inRange` over both "
             "full images, interleaved with the pipeline in the same run.", "",
             "| | pairs/s |", "|---|---|",
             f"| detection + triangulation (median pass) | {speed['pipeline_pairs_s']:.0f} |",
             f"| detection + triangulation (best pass) | {speed['pipeline_best_pairs_s']:.0f} |",
             f"| floor: cvtColor + inRange, both images | {speed['floor_pairs_s']:.0f} |",
             f"| ratio pipeline / floor (median of passes) | {speed['ratio']:.2f} |", "",
             f"Target >= 200 pairs/s: {'met' if speed['pipeline_pairs_s'] >= 200 else 'NOT met'} "
             f"(median pass {speed['pipeline_pairs_s']:.0f} pairs/s).", "",
             f"Accuracy: the real clips of shared/data/mocap rendered by the synthetic source (640x480, "
             f"f = {calib.cameras[0].K[0, 0]:.0f} px, the default rig: cameras {distance:.1f} m from the walkway centre, "
             f"baseline {calib.baseline():.1f} m; markers of radius {marker_radius_m * 100:.0f} cm; clips taken "
             f"at {fps:.0f} fps and re-centred on the walkway). 3D error of the valid effectors against the "
             "truth; valid = fraction of all effector samples that came out valid (the rest: hidden in a "
             "view, partly hidden (below min_fill), off the epipolar line or a reprojection error above "
             f"{MAX_REPROJECTION_PX:g} px). The triangulate node's defaults (min_fill {min_fill:g} = the colour "
             f"detector's default, max_epipolar_px {MAX_EPIPOLAR_PX:g}, max_reprojection_px "
             f"{MAX_REPROJECTION_PX:g}); rows \"all, min_fill X\" are the same renders with another min_fill "
             "(the p95 tail is partly hidden markers, whose centroids are biased).", "",
             "| clip | frames | noise sigma | median mm | p95 mm | valid |", "|---|---|---|---|---|---|"]
    for noise, per in acc.items():
        for name, s in per.items():
            label = f"**{name}**" if name.startswith("all") else name
            lines.append(f"| {label} | {s['frames']} | {noise:g} | {s['median_mm']:.2f} | {s['p95_mm']:.1f} | "
                         f"{100 * s['valid']:.1f} % |")
    return "\n".join(lines) + "\n"


def write_section(text: str, path: Path = results.RESULTS) -> None:
    """Replace (or append) this benchmark's section of RESULTS.md, leaving the other sections alone."""
    results.write_section("Stereo", text, path)

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a small run: few pairs, one clip, few frames")
    ap.add_argument("--write", action="store_true", help="write the Stereo section of bench/RESULTS.md")
    ap.add_argument("--marker-radius", type=float, default=0.04, help="marker radius (m)")
    ap.add_argument("--fps", type=float, default=30.0, help="frame rate the clips are rendered at")
    a = ap.parse_args(argv)
    clips = sorted((SHARED_DATA / "mocap").glob("*.bvh"))
    if not clips:
        print(f"no BVH clips in {SHARED_DATA / 'mocap'}: accuracy skipped", file=sys.stderr)
    if a.quick:
        speed = throughput(n_pairs=30, passes=2)
        acc = accuracy(clips[:1], max_frames=20, fps=a.fps, marker_radius_m=a.marker_radius)
    else:
        speed = throughput()
        acc = accuracy(clips, noise_levels=(0.0, 2.0, 6.0), fps=a.fps, marker_radius_m=a.marker_radius,
                       min_fill_alternatives=(0.5, 0.85))
    text = section(speed, acc, a.marker_radius, a.fps)
    print(text)
    if a.write:
        write_section(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
