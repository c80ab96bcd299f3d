"""Benchmark: graphs/video.yaml with 2, 3 and 4 cameras of a render, against the render's truth (issue #26).

For each render of ../shared/data/render/ (walk, dance) and each set of its cameras (every pair,
every three, all four), the video graph is run as a user runs it (launch.py, `capture.videos=[...]`,
one pose_detector process per camera), its triangulate node's keypoints recorded (--record
triangulate/keypoints) and compared with truth.csv frame for frame: per point, the error (mm)
after the point's own constant offset in the body's frame over the take (its median error vector
there: the detector's keypoint is not the rig's joint centre; and raw), median and p95, pooled over
the twelve joints (shoulders, elbows, wrists, hips, knees, ankles). These are
the triangulation's figures (before the outlier filter, the splines and the IK); nothing here was
tuned: the triangulate settings are the graph's own (chosen on the Pose2Sim demo).

    python bench/cameras.py [--clips walk,dance] [--sets 2,3,4] [--work DIR]   # prints the tables
    python bench/cameras.py --work DIR --reuse        # the takes logged in DIR scored again
"""
from __future__ import annotations

import argparse
import itertools
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

RENDERS = ROOT.parent / "shared" / "data" / "render"
POINTS = ("Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot", "LeftShoulder", "RightShoulder", "LeftElbow",
          "RightElbow", "LeftHip", "RightHip", "LeftKnee", "RightKnee", "Nose", "LeftEar", "RightEar")
TOPIC = "triangulate/keypoints"


def run_take(clip: Path, cameras, work: Path, timeout_s: float = 900.0) -> tuple[int, Path, str]:
    """graphs/video.yaml on the clip's videos of `cameras` (launch.py); (exit status, the MCAP log, its output)."""
    tag = "_".join(cameras)
    log = work / f"{clip.name}_{tag}.mcap"
    videos = ",".join(str(clip / "videos" / f"{c}.mp4") for c in cameras)
    res = subprocess.run([sys.executable, str(ROOT / "launch.py"), str(ROOT / "graphs" / "video.yaml"),
                          "--no-progress", "--quiet", "--set", f"capture.videos=[{videos}]",
                          "--set", f"triangulate.calibration={clip / 'calib.yaml'}",
                          "--set", f"renderer.out_dir={work / (clip.name + '_' + tag)}",
                          "--set", "renderer.video=false", "--record", str(log), "--topics", TOPIC],
                         cwd=ROOT, capture_output=True, text=True, timeout=timeout_s)
    return res.returncode, log, res.stdout + res.stderr


def logged_keypoints(log: Path) -> dict:
    """{frame: (16, 3) positions in POINTS order} of the logged triangulate keypoints (NaN: missing)."""
    from bus.record import read_log

    out, n = {}, 0
    for lm in read_log(str(log)):
        if lm.topic != TOPIC or not hasattr(lm.msg, "positions"):
            continue
        m = lm.msg
        order = [list(m.names).index(p) for p in POINTS]
        for k in range(len(m.stamps)):
            out[n] = np.where(m.valid[k][order][:, None], m.positions[k][order], np.nan)
            n += 1
    return out


def truth(clip: Path) -> np.ndarray:
    """(T, 16, 3) the clip's truth.csv in POINTS order."""
    from bench.truth import load_truth

    return load_truth(clip, POINTS)


def errors_mm(positions: dict, true: np.ndarray, offset: bool = True) -> np.ndarray:
    """(T, 16) each point's error (mm), after its own constant offset in the body's frame fitted over
    the take (its median; `offset` False: raw); NaN where missing."""
    est = np.full_like(true, np.nan)
    for i, x in positions.items():
        if i < len(true):
            est[i] = x
    from bench.truth import body_frames

    d = np.einsum("tji,tkj->tki", body_frames(true), est - true)          # in the body's frame
    if offset:
        d = d - np.nanmedian(d, axis=0)
    return 1000.0 * np.linalg.norm(d, axis=-1)


# the twelve joints the figures pool (wrists = hands, ankles = feet)
JOINTS = ("LeftShoulder", "RightShoulder", "LeftElbow", "RightElbow", "LeftHand", "RightHand", "LeftHip", "RightHip",
          "LeftKnee", "RightKnee", "LeftFoot", "RightFoot")


def score(e: np.ndarray) -> dict:
    """{point: (median, p95, frames seen)} and 'pooled' (over JOINTS)."""
    out = {p: (float(np.nanmedian(e[:, j])), float(np.nanpercentile(e[:, j], 95)), int(np.isfinite(e[:, j]).sum()))
           if np.isfinite(e[:, j]).any() else (np.nan, np.nan, 0) for j, p in enumerate(POINTS)}
    j = e[:, [POINTS.index(p) for p in JOINTS]]
    flat = j[np.isfinite(j)]
    out["pooled"] = (float(np.median(flat)), float(np.percentile(flat, 95)), int(flat.size))
    return out


def camera_sets(names, sizes) -> list[tuple[str, ...]]:
    return [c for n in sizes for c in itertools.combinations(names, n)]


def bench(clips, sizes, work: Path, reuse: bool = False) -> dict:
    """{(clip, cameras): {"offset": score, "raw": score}}; reuse: a take's log already in `work` is scored again."""
    rows = {}
    for name in clips:
        clip = RENDERS / name
        true = truth(clip)
        for cams in camera_sets(("cam1", "cam2", "cam3", "cam4"), sizes):
            log = work / f"{clip.name}_{'_'.join(cams)}.mcap"
            status = "kept"
            if not (reuse and log.exists()):
                status, log, text = run_take(clip, cams, work)
                if status not in (0, 3):
                    raise RuntimeError(f"{name} {cams}: exit {status}\n{text[-2000:]}")
            kp = logged_keypoints(log)
            rows[(name, cams)] = {"offset": score(errors_mm(kp, true)), "raw": score(errors_mm(kp, true, False))}
            s = rows[(name, cams)]["offset"]["pooled"]
            print(f"{name} {'+'.join(cams)}: exit {status}, pooled median {s[0]:.1f} mm, p95 {s[1]:.1f} mm",
                  file=sys.stderr)
    return rows


def table(rows: dict, kind: str = "offset") -> str:
    head = "| clip | cameras | " + " | ".join(POINTS) + " | pooled (12 joints) |"
    lines = [head, "|" + "---|" * (len(POINTS) + 3)]
    for (clip, cams), both in rows.items():
        s = both[kind]
        lines.append(f"| {clip} | {'+'.join(cams)} | " + " | ".join(
            f"{s[p][0]:.0f} / {s[p][1]:.0f}" if s[p][2] else "-" for p in (*POINTS, "pooled")) + " |")
    return "\n".join(lines)


def bench_demo(sizes, work: Path, reuse: bool = False) -> dict:
    """The Pose2Sim demo (no truth): each set of its cameras against all four (the same graph), per
    point median / p95 mm and pooled over the twelve joints: a consistency figure, not accuracy."""
    from tests.conftest import SHARED_DATA
    from tests.demo_data import demo_cameras, demo_video

    calib = work / "demo_calib.yaml"
    demo_cameras(SHARED_DATA).save(calib)
    logs = {}
    for cams in [c for n in sorted(set(sizes) | {4}) for c in itertools.combinations(("cam01", "cam02", "cam03",
                                                                                       "cam04"), n)]:
        log = work / f"demo_{'_'.join(cams)}.mcap"
        if not (reuse and log.exists()):
            videos = ",".join(str(demo_video(SHARED_DATA, c)) for c in cams)
            res = subprocess.run([sys.executable, str(ROOT / "launch.py"), str(ROOT / "graphs" / "video.yaml"),
                                  "--no-progress", "--quiet", "--set", f"capture.videos=[{videos}]",
                                  "--set", f"triangulate.calibration={calib}",
                                  "--set", f"renderer.out_dir={work / ('demo_' + '_'.join(cams))}",
                                  "--set", "renderer.video=false", "--record", str(log), "--topics", TOPIC],
                                 cwd=ROOT, capture_output=True, text=True, timeout=1800)
            if res.returncode not in (0, 3):
                raise RuntimeError(f"demo {cams}: exit {res.returncode}\n{(res.stdout + res.stderr)[-2000:]}")
        logs[cams] = logged_keypoints(log)
        print(f"demo {'+'.join(cams)}: {len(logs[cams])} frames", file=sys.stderr)
    ref_kp = logs[("cam01", "cam02", "cam03", "cam04")]
    ref = np.array([ref_kp[i] for i in sorted(ref_kp)])
    rows = {}
    for cams, kp in logs.items():
        if len(cams) in sizes and len(cams) < 4:
            est = np.full_like(ref, np.nan)
            for i, x in kp.items():
                if i < len(ref):
                    est[i] = x
            e = 1000.0 * np.linalg.norm(est - ref, axis=-1)
            rows[("demo", cams)] = {"offset": score(e), "raw": score(e)}
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clips", default="walk,dance")
    ap.add_argument("--sets", default="2,3,4")
    ap.add_argument("--work", default="")
    ap.add_argument("--reuse", action="store_true", help="score the takes already logged in --work again")
    ap.add_argument("--demo", action="store_true", help="also the Pose2Sim demo's sets against its four cameras")
    a = ap.parse_args(argv)
    work = Path(a.work) if a.work else Path(tempfile.mkdtemp(prefix="bench_cameras_"))
    work.mkdir(parents=True, exist_ok=True)
    rows = bench([c for c in a.clips.split(",") if c], [int(n) for n in a.sets.split(",")], work, a.reuse)
    print("median / p95 mm after each point's own offset in the body's frame, triangulate's keypoints "
          "(before the filters)")
    print(table(rows))
    print("\nraw (no offset)")
    print(table(rows, "raw"))
    if a.demo:
        demo = bench_demo([int(n) for n in a.sets.split(",")], work, a.reuse)
        print("\nthe Pose2Sim demo: each set against its own four cameras' triangulation (mm, no offset; "
              "a consistency figure)")
        print(table(demo, "raw"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
