"""The live filter's settings: the One Euro filter's jitter against its lag on the renders' truth.

Input: MediaPipe's landmarks of a render (../shared/data/render/<clip>/mediapipe/camK.npy) of the
live graph's pair of cameras (cam1+cam2) triangulated with the true cameras (views off by more than
15 px dropped) and the outliers removed (motion.curves.outliers.detect_outliers), the project's keypoints (motion.capture.pose.KEYPOINTS) but the ears, against the
truth's same points (truth.csv; wrists against LeftHand/RightHand, ankles against LeftFoot/RightFoot).
For each setting of motion.curves.filters.one_euro_filter (min_cutoff, beta, d_cutoff):
- lag (ms): the shift of the truth that best matches the output (each point's constant offset
  from the truth removed: a landmark is not the rig's joint), searched in 1 ms steps, plus the
  time the output leaves after its input (0 for the One Euro filter; the live spline's lag_s);
- jitter: RMS acceleration (m/s^2) of the output minus the truth shifted by that lag (what the
  filter adds to the motion's own acceleration; the truth's own RMS acceleration is given beside);
- error: RMS distance to the lag-shifted truth (mm, offsets removed).
The setting is chosen on the walk (the least lag among the settings whose jitter is at most
JITTER_OF_SPLINE times the live spline's at 6 Hz, the graph's old live filter), and the dance is
reported held out. Beside them: no filter, and the live spline (lag_s 0.2 s, 6 Hz).
    python bench/one_euro.py [--write]
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import datetime
import itertools
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402
from motion.curves.filters import one_euro_filter  # noqa: E402
from motion.curves.outliers import detect_outliers  # noqa: E402
from motion.curves.splines import fit_lagged  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
VIEWS = ("cam1", "cam2")
# MediaPipe landmark index -> truth.csv point
POINTS = {0: "Nose", 11: "LeftShoulder", 12: "RightShoulder", 13: "LeftElbow", 14: "RightElbow",
          15: "LeftHand", 16: "RightHand", 23: "LeftHip", 24: "RightHip", 25: "LeftKnee", 26: "RightKnee",
          27: "LeftFoot", 28: "RightFoot"}
MIN_CUTOFF = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0)
BETA = (0.0, 0.5, 1.0, 2.0, 4.0, 8.0)
D_CUTOFF = (1.0, 2.0)
JITTER_OF_SPLINE = 1.0
SPLINE_LAG_S, SPLINE_CUTOFF_HZ = 0.2, 6.0
SECTION = "Live filter (One Euro): jitter against lag"


def clip_inputs(clip: str):
    """(times (N,), triangulated (N, P, 3) NaN where not seen, valid (N, P), truth (N, P, 3))."""
    from motion.capture.multiview import load_camera_group

    root = DATA / "render" / clip
    group = load_camera_group(root / "calib.yaml").subset(list(VIEWS))
    lm = np.stack([np.load(root / "mediapipe" / f"{v}.npy") for v in VIEWS])[:, :, list(POINTS)]
    tri = group.triangulate(lm[..., :2], lm[..., 3], max_reprojection_px=15.0)
    a = np.genfromtxt(root / "truth.csv", delimiter=",", names=True)
    truth = np.stack([np.stack([a[f"{n}{c}"] for c in "XYZ"], axis=1) for n in POINTS.values()], axis=1)
    # the outlier stage's decisions (offline: the live stage's converge to them), so that the
    # filters are compared on what reaches them
    valid = tri.valid & ~detect_outliers(a["time"], np.where(tri.valid[..., None], tri.points, np.nan), tri.valid)
    return a["time"], np.where(valid[..., None], tri.points, np.nan), valid, truth


def score(times, out, truth, emit_delay_s: float = 0.0, max_lag_s: float = 0.4) -> dict:
    """lag_ms, jitter (m/s^2), error_mm of a filter's output against the truth (see the module docstring)."""
    dt = float(np.median(np.diff(times)))
    best = None
    for lag in np.arange(0.0, max_lag_s + 1e-9, 0.001):
        shifted = np.stack([np.interp(times - lag, times, truth[:, p, c]) for p in range(truth.shape[1])
                            for c in range(3)], axis=1).reshape(truth.shape)
        usable = np.isfinite(out).all(axis=2) & (times - lag >= times[0])[:, None]
        d = np.where(usable[..., None], out - shifted, np.nan)
        d = d - np.nanmean(d, axis=0)   # each point's constant offset
        rms = float(np.sqrt(np.nanmean(np.sum(d ** 2, axis=2))))
        if best is None or rms < best[1]:
            best = (lag, rms, d)
    lag, rms, d = best
    acc = np.diff(d, n=2, axis=0) / dt ** 2
    jitter = float(np.sqrt(np.nanmean(np.sum(acc ** 2, axis=2))))
    return {"lag_ms": 1000 * (lag + emit_delay_s), "jitter": jitter, "error_mm": 1000 * rms}


def truth_accel(times, truth) -> float:
    dt = float(np.median(np.diff(times)))
    return float(np.sqrt(np.mean(np.sum((np.diff(truth, n=2, axis=0) / dt ** 2) ** 2, axis=2))))


def spline_output(times, pts, valid):
    n, p, _ = pts.shape
    out, ok = fit_lagged(times, pts.reshape(n, 3 * p), np.repeat(valid, 3, axis=1), SPLINE_LAG_S,
                         history_s=0.5, cutoff_hz=SPLINE_CUTOFF_HZ)
    return np.where(ok, out, np.nan).reshape(n, p, 3)


def grid_rows(clip: str):
    times, pts, valid, truth = clip_inputs(clip)
    rows = []
    for mc, beta, dc in itertools.product(MIN_CUTOFF, BETA, D_CUTOFF):
        out, _ = one_euro_filter(times, pts, valid, min_cutoff=mc, beta=beta, d_cutoff=dc)
        rows.append(((mc, beta, dc), score(times, out, truth)))
    return rows, {"none": score(times, pts, truth), "spline": score(times, spline_output(times, pts, valid), truth,
                                                                       emit_delay_s=SPLINE_LAG_S),
                  "truth_accel": truth_accel(times, truth)}


def choose(rows, spline) -> tuple:
    ok = [r for r in rows if r[1]["jitter"] <= JITTER_OF_SPLINE * spline["jitter"]]
    return min(ok, key=lambda r: (r[1]["lag_ms"], r[1]["jitter"]))[0] if ok else min(rows, key=lambda r: r[1]["jitter"])[0]


def section() -> str:
    walk_rows, walk_ref = grid_rows("walk")
    chosen = choose(walk_rows, walk_ref["spline"])
    dance_rows, dance_ref = grid_rows("dance")
    by = {"walk": dict(walk_rows), "dance": dict(dance_rows)}
    ref = {"walk": walk_ref, "dance": dance_ref}
    # the chosen setting's neighbours on the walk's Pareto front, for the reader
    front = sorted(walk_rows, key=lambda r: r[1]["lag_ms"])
    pareto, best_j = [], np.inf
    for r in front:
        if r[1]["jitter"] < best_j:
            pareto.append(r[0])
            best_j = r[1]["jitter"]
    lines = [f"## {SECTION}", "", f"Run {datetime.date.today().isoformat()}, {results.machine()}; `python bench/one_euro.py --write`.",
             "", "MediaPipe's landmarks of the renders (cam1+cam2, the live graph's pair) triangulated with the true "
             "cameras, outliers removed, 13 points (nose, shoulders, elbows, wrists, hips, knees, ankles) against the truth. "
             "lag: the truth's shift that best matches the output (each point's constant offset removed) plus "
             "the time the output leaves after its input; jitter: RMS acceleration of the output minus the "
             "shifted truth, m/s^2; error: RMS distance to the shifted truth, mm. "
             f"Chosen on the walk: the least lag with jitter <= {JITTER_OF_SPLINE}x the live spline's "
             f"(lag_s {SPLINE_LAG_S}, {SPLINE_CUTOFF_HZ} Hz); the dance held out. Grid: min_cutoff {list(MIN_CUTOFF)} Hz, "
             f"beta {list(BETA)}, d_cutoff {list(D_CUTOFF)} Hz.", "",
             f"Chosen: min_cutoff {chosen[0]} Hz, beta {chosen[1]}, d_cutoff {chosen[2]} Hz.", "",
             "| filter | walk lag ms | jitter | error mm | dance (held out) lag ms | jitter | error mm |",
             "|---|---|---|---|---|---|---|"]

    def cells(s):
        return f"{s['lag_ms']:.0f} | {s['jitter']:.1f} | {s['error_mm']:.1f}"
    lines.append(f"| none (triangulated) | {cells(ref['walk']['none'])} | {cells(ref['dance']['none'])} |")
    lines.append(f"| live spline lag_s {SPLINE_LAG_S}, {SPLINE_CUTOFF_HZ} Hz | {cells(ref['walk']['spline'])} | "
                 f"{cells(ref['dance']['spline'])} |")
    for k in pareto:
        mark = " **(chosen)**" if k == chosen else ""
        lines.append(f"| One Euro {k[0]} Hz, beta {k[1]}, d {k[2]}{mark} | {cells(by['walk'][k])} | {cells(by['dance'][k])} |")
    if chosen not in pareto:
        lines.append(f"| One Euro {chosen[0]} Hz, beta {chosen[1]}, d {chosen[2]} **(chosen)** | "
                     f"{cells(by['walk'][chosen])} | {cells(by['dance'][chosen])} |")
    lines += ["", f"The rows: the walk's Pareto front (no other setting has both less lag and less jitter). "
              "The lag measure's own error shows in the unfiltered row (0 and 13 ms for no lag at all). "
              "The chosen filter is as smooth as the live spline with a fifth (walk) to a third (dance) of its lag; "
              "the error against the truth is mostly the landmarks' own (the unfiltered row's), which no filter removes. "
              f"The truth's own RMS acceleration: walk {ref['walk']['truth_accel']:.1f}, "
              f"dance {ref['dance']['truth_accel']:.1f} m/s^2."]
    return "\n".join(lines)


def renders_section_main(argv, doc: str, section_name: str, section) -> int:
    """The command line of a render benchmark that writes one section of bench/RESULTS.md (--write);
    `section()` measures and formats it. Exit 2 when the renders are absent."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="write the section into bench/RESULTS.md")
    args = ap.parse_args(argv)
    if not (DATA / "render" / "walk").is_dir():
        print(f"no renders at {DATA / 'render'}", file=sys.stderr)
        return 2
    results.print_and_write(section_name, section(), args.write)
    return 0


def main(argv=None) -> int:
    return renders_section_main(argv, __doc__, SECTION, section)


if __name__ == "__main__":
    raise SystemExit(main())
