"""Benchmark of the demo's soles (issue #27): on the Pose2Sim demo (../shared/data/pose2sim_demo, a
barefoot person stepping on an instrumented platform, the lab's calibration), are a pair's output soles on the platform
the four cameras see, and do the run's files agree about every frame?

For each pair, graphs/video.yaml as the README's demo command runs it (the four cameras' QCA calibration
fitted to the videos, tests/demo_data.demo_cameras; `triangulate.cameras=[A, B]`), with
`scaler.floor=feet` and with the default (`calibration`). Then:

- the output's soles: markers.trc's heels and toes (the take's keypoints in the output's world, the
  BVH's: its LeftFoot/RightFoot by FK are checked against markers.trc's ankles) lowered by the sole
  model's heights (motion.body.contacts.MEDIAPIPE_SOLES: heel 56, toe 33 mm above the sole), per foot
  and frame the lower of the two;
- the reference: a plain DLT of all four cameras' MediaPipe heels and toes (CameraGroup.triangulate,
  every view), turned by the run's heading (summary.json's heading_deg) and moved by its floor
  (summary.json's floor: FloorPlane.leveled) into the output's world, lowered the same way; its
  "lowest points": per foot, the median over the output's planted frames (contacts.csv) of that sole;
- the figure: per foot, the output's sole level (the same median) minus the reference's, mm (target
  |.| <= 15); besides, each level's height above the output's Y = 0 (floor: feet puts the platform
  there) and the four cameras' heel-toe and ankle-heel height differences against the sole model's
  (23 and 62 mm: fitted on render/walk), which say whether the model fits this person's shoes;
- agreement: tests.test_output_agreement.check_outputs_agree on each run's folder.

Nothing is tuned here; the sole model and contact settings were chosen on render/walk. --write
rewrites the section's table (the reading under it in RESULTS.md is written by hand: keep it). No unit
test: a run takes 2-3 minutes here (four pairs twice, and MediaPipe on the four videos).

    python bench/demo_soles.py                               # cam01+cam02 and cam03+cam04
    python bench/demo_soles.py --pairs cam01+cam02 --work /tmp/demosole --reuse --write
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
from motion.body.contacts import MEDIAPIPE_SOLES, FloorPlane  # noqa: E402
from motion.body.model import rotation_about_y  # noqa: E402

SECTION = "The demo's soles on the platform (issue #27)"
SHARED = ROOT.parent / "shared" / "data"
PAIRS = (("cam01", "cam02"), ("cam03", "cam04"))
FLOORS = ("feet", "calibration")
FPS = 60.0
FEET = ("Left", "Right")
TARGET_MM = 15.0


def run_pair(pair, floor: str, calib: Path, work: Path, reuse: bool) -> Path:
    """graphs/video.yaml on the demo's `pair` with `scaler.floor=floor`; its output folder."""
    out = work / f"{'_'.join(pair)}_{floor}"
    if reuse and (out / "summary.json").is_file():
        return out
    videos = SHARED / "pose2sim_demo" / "videos"
    res = launch_graph(ROOT / "graphs" / "video.yaml",
                       [f"capture.left={videos / (pair[0] + '.mp4')}", f"capture.right={videos / (pair[1] + '.mp4')}",
                        f"triangulate.calibration={calib}", f"triangulate.cameras=[{', '.join(pair)}]",
                        f"scaler.floor={floor}", f"renderer.out_dir={out}"], timeout_s=1200)
    if res.returncode not in (0, 3):
        raise RuntimeError(f"{out.name}: launch.py exited {res.returncode}:\n{res.stderr[-3000:]}")
    return out


def four_camera_feet(shared: Path, cameras=None) -> dict:
    """{point: (100, 3)} the DLT of each foot's ankle, heel and toe from the four cameras (or only
    `cameras`, a pair's plain DLT: no gate, left/right fix or smoothing), calibration world."""
    from motion.capture.pose import KEYPOINT_NAMES
    from tests.demo_data import DEMO_CAMERAS, demo_cameras, demo_points

    group = demo_cameras(shared)
    _, _, kpx, kconf = demo_points(shared)
    if cameras is not None:
        views = [DEMO_CAMERAS.index(c) for c in cameras]
        group, kpx, kconf = group.subset(list(cameras)), kpx[views], kconf[views]
    pts = group.triangulate(kpx, kconf).points           # (100, K, 3), NaN where not found
    out = {}
    for foot in FEET:
        s = foot.lower()
        for name, kp in (("Foot", "ankle"), ("Heel", "heel"), ("Toe", "foot_index")):
            out[foot + name] = pts[:, KEYPOINT_NAMES.index(f"{s}_{kp}")]
    return out


def to_output_world(p: np.ndarray, summary: dict) -> np.ndarray:
    """Calibration-world points (..., 3) in the run's output world: its heading, then its floor."""
    q = p @ rotation_about_y(summary["heading_deg"]).T
    floor = summary.get("floor") or {}
    if floor.get("from") == "feet":
        q = FloorPlane.from_summary(floor).leveled(q)
    return q


def soles_of(points: dict) -> np.ndarray:
    """(N, 2) per foot the lower of its heel and toe lowered by the sole model (Y, metres)."""
    return np.stack([np.fmin(points[f + "Heel"][:, 1] - MEDIAPIPE_SOLES.heel_m,
                             points[f + "Toe"][:, 1] - MEDIAPIPE_SOLES.toe_m) for f in FEET], axis=1)


def score_run(out: Path, ref_calib_world: dict, pair_calib_world: dict) -> dict:
    from motion.formats.bvh import bvh_world_positions, parse_bvh
    from motion.formats.trc import parse_trc
    from tests.test_output_agreement import check_outputs_agree

    summary = json.loads((out / "summary.json").read_text())
    trc = parse_trc((out / "markers.trc").read_text(), str(out / "markers.trc"))
    scale = {"mm": 1e-3, "m": 1.0, "cm": 1e-2}[str(getattr(trc, "units", "mm")).lower()]
    frames = np.rint((trc.times - trc.times[0]) * FPS).astype(int)
    got = {m: trc.positions[:, trc.markers.index(m)] * scale for f in FEET for m in (f + "Foot", f + "Heel", f + "Toe")}
    ref = {m: to_output_world(p[frames], summary) for m, p in ref_calib_world.items()}
    # The BVH's ankles by FK in the same world as markers.trc's (the BVH carries no heel or toe).
    bvh = parse_bvh((out / "motion.bvh").read_text(), "motion.bvh")
    fk = bvh_world_positions(bvh, [f + "Foot" for f in FEET])
    bvh_vs_trc = np.nanmedian(np.linalg.norm(fk - np.stack([got[f + "Foot"] for f in FEET], axis=1), axis=-1))
    rows = [line.split(",") for line in (out / "contacts.csv").read_text().splitlines()[1:]]
    planted = np.array([[c == "1" for c in r[1:3]] for r in rows])
    out_soles, ref_soles = soles_of(got), soles_of(ref)
    feet = {}
    for i, f in enumerate(FEET):
        m = planted[:, i] & np.isfinite(out_soles[:, i]) & np.isfinite(ref_soles[:, i])
        hr = np.array([ref[f + "Heel"][m, 1] - ref[f + "Toe"][m, 1], ref[f + "Foot"][m, 1] - ref[f + "Heel"][m, 1]])
        # the pair's own plain DLT against the four cameras' (Y, heel and toe): what the pair's geometry
        # puts on the soles before any stage of the graph
        raw = [float(1e3 * np.nanmedian(pair_calib_world[f + k][frames][m, 1] - ref_calib_world[f + k][frames][m, 1]))
               for k in ("Heel", "Toe")]
        lvl_out, lvl_ref = float(np.median(out_soles[m, i])), float(np.median(ref_soles[m, i]))
        feet[f] = {"planted": int(m.sum()), "output_mm": 1e3 * lvl_out, "four_mm": 1e3 * lvl_ref,
                   "diff_mm": 1e3 * (lvl_out - lvl_ref),
                   "frame_p95_mm": float(1e3 * np.percentile(np.abs(out_soles[m, i] - ref_soles[m, i]), 95)),
                   "heel_toe_mm": float(1e3 * np.median(hr[0])), "ankle_heel_mm": float(1e3 * np.median(hr[1])),
                   # the BVH's own foot (its ankle): its height over the four cameras' ankle, planted frames
                   "bvh_ankle_mm": float(1e3 * np.nanmedian(fk[m, i, 1] - ref[f + "Foot"][m, 1])),
                   "pair_dlt_heel_toe_mm": raw}
    try:
        check_outputs_agree(out)
        agree = "agree"
    except AssertionError as e:
        agree = f"disagree: {str(e).splitlines()[0][:200]}"
    floor = summary.get("floor") or {}
    return {"feet": feet, "agree": agree, "bvh_vs_trc_mm": float(1e3 * bvh_vs_trc),
            "floor": {k: floor.get(k) for k in ("from", "offset_m", "tilt_deg", "tilt_fit", "footprints")},
            "heading_deg": summary["heading_deg"]}


def section(scores: dict, stamp: str, command: str) -> str:
    lines = [f"## {SECTION}", "", f"`{command}` ({stamp}). The Pose2Sim demo (100 frames at 60 fps, a barefoot person stepping on "
             "an instrumented platform), graphs/video.yaml on each pair with the lab's four-camera calibration "
             "(tests/demo_data.demo_cameras), `scaler.floor=feet` and the default. The reference: a plain DLT of "
             "all four cameras' MediaPipe heels and toes, put in each run's output world by its summary.json "
             "(heading_deg, floor). A sole: the lower of heel - 56 mm and toe - 33 mm (MEDIAPIPE_SOLES, fitted "
             "on render/walk; nothing tuned on the demo). Levels: medians over the run's planted frames "
             "(contacts.csv); target: output minus four cameras within 15 mm.", "",
             "| pair | floor | foot | planted | output sole mm above Y=0 | four cameras' mm | output - four mm | "
             "per-frame p95 mm | BVH ankle - four cameras' mm | the pair's plain DLT - four cameras', heel / toe Y mm | four cameras' heel-toe / ankle-heel mm (model 23 / 62) | floor (offset m, tilt °, fit) | files |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for key, s in scores.items():
        pair, floor = key.split("/")
        fl = s["floor"]
        ftxt = (f"{fl['offset_m']:.3f}, {fl['tilt_deg']:.2f}, {fl['tilt_fit']}" if fl.get("from") == "feet"
                else "calibration's")
        for f, v in s["feet"].items():
            lines.append(f"| {pair} | {floor} | {f} | {v['planted']} | {v['output_mm']:.0f} | {v['four_mm']:.0f} | "
                         f"**{v['diff_mm']:+.0f}** | {v['frame_p95_mm']:.0f} | {v['bvh_ankle_mm']:+.0f} | "
                         f"{v['pair_dlt_heel_toe_mm'][0]:+.0f} / {v['pair_dlt_heel_toe_mm'][1]:+.0f} | {v['heel_toe_mm']:.0f} / "
                         f"{v['ankle_heel_mm']:.0f} | {ftxt} | {s['agree']} (BVH ankles to markers.trc's: "
                         f"median {s['bvh_vs_trc_mm']:.0f} mm) |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", default="cam01+cam02,cam03+cam04")
    ap.add_argument("--work", type=Path, default=None, help="keep the runs here (default: a temporary folder)")
    ap.add_argument("--reuse", action="store_true", help="reuse runs already in --work")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--write", action="store_true", help="write the section in bench/RESULTS.md")
    a = ap.parse_args(argv)
    if not (SHARED / "pose2sim_demo" / "calibration" / "Calib.qca.txt").is_file():
        print(f"the Pose2Sim demo is not at {SHARED / 'pose2sim_demo'}", file=sys.stderr)
        return 1
    from tests.demo_data import demo_cameras

    work = a.work or Path(tempfile.mkdtemp(prefix="demo_soles_"))
    work.mkdir(parents=True, exist_ok=True)
    calib = work / "calib4.yaml"
    if not calib.is_file():
        demo_cameras(SHARED).save(calib)
    ref = four_camera_feet(SHARED)
    scores = {}
    for p in a.pairs.split(","):
        pair = tuple(p.split("+"))
        raw = four_camera_feet(SHARED, pair)
        for floor in FLOORS:
            out = run_pair(pair, floor, calib, work, a.reuse)
            scores[f"{'+'.join(pair)}/{floor}"] = s = score_run(out, ref, raw)
            print(f"{'+'.join(pair)} floor={floor}: " + "; ".join(
                f"{f} output {v['output_mm']:.0f} mm, four cameras {v['four_mm']:.0f} mm, diff {v['diff_mm']:+.0f} mm"
                f" (p95 {v['frame_p95_mm']:.0f}; heel-toe {v['heel_toe_mm']:.0f}, ankle-heel {v['ankle_heel_mm']:.0f})"
                for f, v in s["feet"].items()) + f"; {s['agree']}; floor {s['floor']}", flush=True)
    if a.json:
        a.json.write_text(json.dumps(scores, indent=1))
    stamp = f"{datetime.date.today().isoformat()}; {results.machine(f'load {os.getloadavg()[0]:.1f} at the end')}"
    text = section(scores, stamp, "python bench/demo_soles.py " + " ".join(argv if argv is not None else sys.argv[1:]))
    results.print_and_write(SECTION, text, a.write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
