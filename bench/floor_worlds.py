"""Benchmark of the floor under the person when the calibration's floor is not the person's (issue #27):
the floor found from the feet and the planted feet's sink, on the renders, in their true world and in
worlds raised by 0.3 m and tilted by 5 degrees about X or about Z.

For each clip (../shared/data/render: walk, dance), each pair of cameras 60-150 degrees apart
(bench.truth.camera_pairs) and each world (WORLDS: a true point p is R·p + lift there; every camera's
extrinsics moved alike, bench.soles.tilted_calibration), graphs/video.yaml's stages from triangulate
on are fed the truth bench's logged MediaPipe detections of that pair (bench.truth.replay_stages: the
triangulate stage runs again with the moved calibration; MediaPipe is not run again) with
`scaler.floor=feet` and planting on (`ik.plant=true`); the same run's logged spline keypoints solved
again without planting (bench.planting.replay) give the unplanted figures.

- floor: the largest height difference between the found floor (summary.json's, in the scaler's
  turned world) and the true floor moved alike, over the truth's planted feet (bench.soles.floor_scores);
- sink below the floor (the animator's view: the person's frame, the floor Y = 0): per truth contact
  (bench.contacts.render_truth) the deepest frame of the truth ankle's height above the true floor
  less the character's ankle height above its floor (motion.bvh, divided by the scale), at least 0;
  the median over the contacts (target <= 10 mm) and the p90; with the median signed height
  difference of the planted ankles (character - truth) over the contacts' frames. No offset is taken
  out: a floor found too high sinks the feet in it;
- travel and sink as bench/planting.py measures them (per-point offset; the character's points taken
  back to the truth's world through the run's own heading and floor).

    python bench/floor_worlds.py --detections /work/notes/det/final2 --work DIR --json out.json
    python bench/floor_worlds.py --from-json out.json --write     # the section in bench/RESULTS.md
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import datetime
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.contacts import raise_and_tilt, render_points, render_truth  # noqa: E402
from bench.planting import FEET, foot_measures, replay, scored_pairs  # noqa: E402
from bench.renders import RENDER  # noqa: E402
from bench.soles import floor_scores, tilted_calibration  # noqa: E402
from bench.truth import detections_of, load_truth, replay_stages  # noqa: E402
from bench.whole_body import run_joints  # noqa: E402
from motion.body.contacts import FloorPlane, contact_stretches  # noqa: E402
from motion.body.model import rotation_about_y  # noqa: E402

CLIPS = ("walk", "dance")
TUNING_CLIP = "walk"
# name: (raise m, tilt degrees, tilt axis degrees from +X toward +Z)
WORLDS = {"true": (0.0, 0.0, 0.0), "raised 0.3 m, tilted 5° about X": (0.3, 5.0, 0.0),
          "raised 0.3 m, tilted 5° about Z": (0.3, 5.0, 90.0)}
TARGET_FLOOR_MM, TARGET_SINK_MM = 10.0, 10.0


def to_truth_world(points: np.ndarray, summary: dict, R: np.ndarray, lift: np.ndarray) -> np.ndarray:
    """The character's points of run_joints (scaled back, heading turned back; still on the run's floor)
    in the true world: the run's floor put back (FloorPlane.leveled's inverse), the heading turned back,
    the world's move undone."""
    turn = rotation_about_y(summary.get("heading_deg") or 0.0)
    q = points @ turn.T                                  # the scaler's world: turned, on its floor
    found = summary.get("floor") or {}
    if found.get("from") == "feet":
        f = FloorPlane.from_summary(found)
        q = q @ f.rotation() + np.array([0.0, f.offset_m, 0.0])
    return ((q @ turn) - lift) @ R


def floor_sink(points: np.ndarray, truth: np.ndarray, planted: np.ndarray) -> dict:
    """Sink below the floor in the person's frame (the module's docstring): points, truth (T, 13, 3)
    each on its own floor (Y = 0)."""
    sink, diff = [], []
    for f, k in enumerate(FEET):
        for a, b in contact_stretches(planted[:, f]):
            if b - a < 2:
                continue
            d = points[a:b, k, 1] - truth[a:b, k, 1]
            if np.isfinite(d).any():
                sink.append(1000 * max(0.0, float(-np.nanmin(d))))
                diff.append(1000 * float(np.nanmedian(d)))
    sink = np.array(sink)
    return {"sink_floor_median": float(np.median(sink)) if len(sink) else None,
            "sink_floor_p90": float(np.percentile(sink, 90)) if len(sink) else None,
            "height_diff_median": float(np.median(diff)) if diff else None}


def landmark_detections(clip: str, pair, template: Path, out: Path) -> Path:
    """A detections log for `run_stages` with the render's precomputed MediaPipe landmarks (mediapipe/
    camK.npy: every keypoint, heels and foot indices too) in the place of each of `template`'s detector
    messages (a logged run of the same pair, bench.truth.detections_of: its timing, cameras and ends)."""
    from bus.record import McapLog, read_log
    from motion.capture.pose import _MP_INDEX, effectors_from_keypoints
    from msgs.types import CameraKeypoints
    from nodes.pose_detector import keypoints_message

    lm = {side: np.load(RENDER / clip / "mediapipe" / f"{cam}.npy") for side, cam in zip(("left", "right"), pair)}
    w = McapLog(str(out))
    try:
        for m in read_log(str(template), None):
            msg = m.msg
            if isinstance(msg, CameraKeypoints) and m.topic.startswith("pose_"):
                k = int(msg.frame_index[0])
                frame = lm[m.topic.split("/")[0][len("pose_"):]][k]
                result = effectors_from_keypoints(frame[_MP_INDEX, :2], frame[_MP_INDEX, 3],
                                                  msg.image_width, msg.image_height, 0.0)
                msg = keypoints_message(result, msg.stamp, k, msg.camera, msg.source, msg.image_width, msg.image_height)
            w.write(m.topic, msg, m.log_time_ns)
    finally:
        w.close()
    return out


def bench_run(clip: str, pair, world: str, det: Path, work: Path, floor_up: str = "calibration") -> dict:
    clip_dir = RENDER / clip
    raise_m, tilt, axis = WORLDS[world]
    R, lift, floor = raise_and_tilt(raise_m, tilt, axis)
    times, pts = render_points(clip)
    planted = render_truth(times, pts)
    truth = load_truth(clip_dir)
    tag = f"w{WORLDS_KEYS.index(world)}"
    calib = tilted_calibration(clip_dir, work / f"{clip}_{tag}_calib.yaml", R, lift)
    t0 = time.time()
    up = [] if floor_up == "calibration" else [f"scaler.floor_up={calib}"]
    out, log, _ = replay_stages(clip_dir, pair, "video", det, work,
                                [f"triangulate.calibration={calib}", "scaler.floor=feet", "ik.plant=true", *up],
                                name=f"{tag}_plant" + ("" if floor_up == "calibration" else "_up"))
    summary = json.loads((out / "summary.json").read_text())
    row = {"clip": clip, "pair": "+".join(pair), "world": world, "floor_up": floor_up, "seconds": time.time() - t0,
           "floor": floor_scores(out, log, floor, pts["ankle"] @ R.T + lift, planted),
           "summary_floor": summary.get("floor")}
    on = run_joints(out, summary, len(truth), True)
    off = replay(log, clip, None)      # the same spline keypoints, unplanted (heading turned back, on the floor)
    for label, p in (("on", on), ("off", off)):
        row[label] = {**floor_sink(p, truth, planted), **foot_measures(to_truth_world(p, summary, R, lift), truth, planted)}
    return row


WORLDS_KEYS = list(WORLDS)


def format_section(rows: list[dict], meta: dict) -> str:
    def f(x, d=0):
        return "-" if x is None else f"{x:.{d}f}"

    lines = [f"## The floor when the calibration's is not the person's: raised 0.3 m, tilted 5° (issue #27)", "",
             f"`{meta['command']}` ({meta['date']}; {meta['machine']}; load {meta['load']}). "
             "graphs/video.yaml's stages from triangulate on fed logged MediaPipe detections (`--detections`; "
             "`--landmarks`: the render's camK.npy in their place; triangulate runs again with each world's calibration), "
             "`scaler.floor=feet`, "
             "`ik.plant=true`; unplanted: the same run's spline keypoints solved again without planting "
             "(bench.planting.replay). Worlds: a true point p at R·p + lift (every camera's extrinsics moved alike). "
             "Nothing tuned here: the floor's and contacts' settings are render/walk's (the earlier sections); "
             "render/dance is held out.", "",
             "| clip | pair | world | floor_up | floor error mm (target <= 10) | found offset m, tilt ° (fit, footprints) | "
             "calibration's floor error mm | sink below the floor mm, median / p90: planted (off) | "
             "planted ankle - truth's, mm | travel mm (planted / off) | sink mm, per-point offset (planted / off) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        tag = " (tuning)" if r["clip"] == TUNING_CLIP else " (held out)"
        fl, sf = r["floor"], r["summary_floor"] or {}
        on, off = r["on"], r["off"]
        lines.append(
            f"| render/{r['clip']}{tag} | {r['pair']} | {r['world']} | {r.get('floor_up', 'calibration')} | **{f(fl['graph_mm'])}** | "
            f"{f(sf.get('offset_m'), 3)}, {f(sf.get('tilt_deg'), 2)} ({sf.get('tilt_fit')}, {sf.get('footprints')}) | "
            f"{f(fl['calibration_mm'])} | **{f(on['sink_floor_median'], 1)}** / {f(on['sink_floor_p90'], 1)} "
            f"({f(off['sink_floor_median'], 1)} / {f(off['sink_floor_p90'], 1)}) | {f(on['height_diff_median'], 1)} | "
            f"{f(on['travel_median'], 1)} / {f(off['travel_median'], 1)} | {f(on['sink_median'], 1)} / {f(off['sink_median'], 1)} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--detections", type=Path, default=None, help="the truth bench's logged runs (--work of bench/truth.py)")
    ap.add_argument("--work", type=Path, default=Path("/tmp/floor_worlds"))
    ap.add_argument("--clips", default=",".join(CLIPS))
    ap.add_argument("--pairs", default=None, help="cam1+cam2,... (default: every pair 60-150 degrees apart)")
    ap.add_argument("--worlds", default=None, help="indices into WORLDS, comma-separated (default: all)")
    ap.add_argument("--landmarks", action="store_true",
                    help="the render's precomputed landmarks (mediapipe/camK.npy, with the heels and toes) in the "
                         "place of the logged detections (whose detector may have kept 15 keypoints)")
    ap.add_argument("--floor-up", default="calibration", choices=("calibration", "cameras"),
                    help="scaler.floor_up: the calibration's +Y, or the moved calibration's cameras' level")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--from-json", default=None, help="format these scores (comma-separated files)")
    ap.add_argument("--write", action="store_true", help="append the section to bench/RESULTS.md")
    a = ap.parse_args(argv)
    if a.from_json:
        data = [json.loads(Path(p).read_text()) for p in a.from_json.split(",")]
        rows, meta = [r for d in data for r in d["rows"]], data[0]["meta"]
    else:
        if a.detections is None:
            ap.error("--detections DIR (or --from-json)")
        a.work.mkdir(parents=True, exist_ok=True)
        worlds = [WORLDS_KEYS[int(i)] for i in a.worlds.split(",")] if a.worlds else WORLDS_KEYS
        rows = []
        for clip in a.clips.split(","):
            pairs = [tuple(p.split("+")) for p in a.pairs.split(",")] if a.pairs else scored_pairs(clip)
            for pair in pairs:
                tag = f"{clip}_{pair[0]}_{pair[1]}_video"
                logged = a.detections / f"{tag}.mcap"
                if not logged.is_file():
                    raise FileNotFoundError(f"--detections: no run of {clip} {'+'.join(pair)} at {logged}")
                det = detections_of(logged, a.work / f"{tag}_detections.mcap")
                if a.landmarks:
                    det = landmark_detections(clip, pair, det, a.work / f"{tag}_landmarks.mcap")
                for world in worlds:
                    r = bench_run(clip, pair, world, det, a.work, a.floor_up)
                    print(f"{clip} {r['pair']} {world}: floor {r['floor']['graph_mm']:.0f} mm, sink "
                          f"{r['on']['sink_floor_median']:.1f} mm (off {r['off']['sink_floor_median']:.1f}), "
                          f"{r['seconds']:.0f} s", flush=True)
                    rows.append(r)
        meta = {"date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
                "machine": f"nproc {os.cpu_count()} AMD EPYC, Python {sys.version.split()[0]}",
                "load": " ".join(f"{x:.1f}" for x in os.getloadavg()),
                "command": "python bench/floor_worlds.py " + " ".join(argv if argv is not None else sys.argv[1:])}
        if a.json:
            a.json.write_text(json.dumps({"rows": rows, "meta": meta}, indent=1))
    text = format_section(rows, meta)
    print(text)
    if a.write:
        with open(ROOT / "bench" / "RESULTS.md", "a") as fh:
            fh.write("\n" + text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
