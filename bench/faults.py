"""Benchmark of faults injected into real footage (issue #17): each fault on two demo pairs, the
graph as a user runs it (graphs/video.yaml), against the four-camera result (bench/video.py's).

The faults, made from the Pose2Sim demo's videos (100 frames at 60 fps) by media.damage (OpenCV
copies in a temporary folder) or done to the running graph:

    camera stops       the right camera's video ends after frame 59 (60 of 100 frames)
    frames dropped     the right camera delivers frames 30-35 black
    corrupt frame      the right camera's frame 50 is garbage (noise blocks)
    detector killed    the right camera's pose_detector is SIGKILLed after 40 frames (respawned)
    person leaves      both cameras see nobody in frames 40-59 (the frames flat)
    other calibration  the calibration of two other cameras (cam03+cam04 for cam01+cam02: other
                       image sizes; cam01+cam03 for cam02+cam04: the same sizes)

Per fault and pair: the exit status, whether a BVH was written (and its frames), the share of
frames flagged (any effector not ok in flags.csv), the faults the run named (summary.json) and
whether one of them names the damaged file, its camera and the injected frames, and the
median distance to the four-camera reference (bench.whole_body.reference_points: all four cameras,
left/right fixed over the take) on the frames kept outside the fault's frames, against the clean
take's on the same frames, of the character's effectors (effectors.csv) and of its shoulders,
elbows, hips and knees (motion.bvh by FK, as bench/whole_body.py reads them). Each run's log is
kept in the work folder (--work). Targets: every fault but the calibration yields a BVH (a
calibration for other cameras can give nothing: it stops the run, exit 2, or exits 1); outside
the fault no effector and no joint farther than in the clean take + 5 mm; the message names
file, camera and frames. The injected frames were chosen on cam01+cam02; cam02+cam04 is held out.

Beside them: every run scored against the two cameras the pair does not use (their detections a
fault does not change); the stages alone (the clean take's detections logged and played into the
graph from triangulate on, with each fault done to them: what the stages do, the detector's state
after a fault left out; --no-stages skips them), and the same with the right camera's detections
gone for each of DOWN_FRAMES from frame 40 (a killed detector's gap at set lengths: its own is the
respawn's time, not the same from run to run); and the detector's own part (tracker_state).

    python bench/faults.py            # prints the table
    python bench/faults.py --write    # ... and writes the "Faults" section of bench/RESULTS.md
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import datetime
import json
import re
import signal
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import NamedTuple

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import results  # noqa: E402
from bench.video import DEMO, demo_missing  # noqa: E402

SECTION = "Faults"
FRAMES = 100
TUNED_PAIR, HELD_OUT_PAIR = ("cam01", "cam02"), ("cam02", "cam04")
OTHER_CAMERAS = {TUNED_PAIR: ("cam03", "cam04"), HELD_OUT_PAIR: ("cam01", "cam03")}
KILL_AFTER = 40
TARGET_MM = 5.0


class Fault(NamedTuple):
    name: str
    left: dict          # media.damage.write_damaged_copy options for the left video ({}: as it is)
    right: dict
    frames: tuple       # the frames the fault is in (injected), for scoring outside it
    camera: str         # the camera a message must name: "left", "right", "" both, "either" one of them


FAULTS = (
    Fault("clean", {}, {}, (), ""),
    Fault("camera stops", {}, {"stop_after": 60}, tuple(range(60, FRAMES)), "right"),
    Fault("frames dropped", {}, {"black": tuple(range(30, 36))}, tuple(range(30, 36)), "right"),
    Fault("corrupt frame", {}, {"noise": (50,)}, (50,), "right"),
    Fault("detector killed", {}, {}, (), "right"),
    Fault("person leaves", {"empty": tuple(range(40, 60))}, {"empty": tuple(range(40, 60))}, tuple(range(40, 60)), ""),
    Fault("other calibration", {}, {}, (), "either"),
)
FAULT_NAMES = tuple(f.name for f in FAULTS)


class TakeRun(NamedTuple):
    returncode: int
    log: str
    out: Path
    left: Path
    right: Path


def fault(name: str) -> Fault:
    return FAULTS[FAULT_NAMES.index(name)]


def _slug(name: str) -> str:
    return name.replace(" ", "_")


def _tag(pair, name: str) -> str:
    """A run's name in the work folder: its pair and its fault ("cam01_cam02_frames_dropped")."""
    return f"{pair[0]}_{pair[1]}_{_slug(name)}"


def damaged_copy_path(f: Fault, camera: str, work: Path) -> Path:
    """Where the camera's copy with the fault's damage is written (faulty_videos) and found (reuse)."""
    return work / f"{camera}_{_slug(f.name)}.mp4"


def _saved(saved: Path, log: str, status: int) -> str:
    """A run's log kept beside its outputs, its exit status last (what `_reread` finds)."""
    saved.write_text(log + f"\nexit status {status}\n")
    return log


def _reread(saved: Path, out: Path, left: Path, right: Path) -> TakeRun:
    """A run kept in the work folder (`_saved`), read again instead of run (--reuse)."""
    text = saved.read_text()
    return TakeRun(int(re.search(r"^exit status (\d+)$", text, re.M).group(1)), text, out, left, right)


def _launch_video_graph(args: list[str], timeout_s: float) -> subprocess.CompletedProcess:
    """graphs/video.yaml through launch.py with `args`, as a user runs it."""
    return subprocess.run([sys.executable, str(ROOT / "launch.py"), str(ROOT / "graphs" / "video.yaml"), *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=timeout_s)


def faulty_videos(f: Fault, videos: Path, pair, work: Path) -> tuple[Path, Path]:
    """The pair's two videos with the fault's damage written into copies in `work` (media.damage)."""
    from media.damage import write_damaged_copy

    paths = []
    for name, damage in zip(pair, (f.left, f.right)):
        src = videos / f"{name}.mp4"
        if not damage:
            paths.append(src)
            continue
        dst = damaged_copy_path(f, name, work)
        write_damaged_copy(src, dst, **damage)
        paths.append(dst)
    return paths[0], paths[1]


def run_take(f: Fault, videos: Path, calibration: Path, pair, work: Path, video: bool = False,
             timeout_s: float = 900.0, reuse: bool = False) -> TakeRun:
    """graphs/video.yaml on the pair with the fault (launch.py, as a user runs it); the calibration
    holds every demo camera, picked by name (the fault "other calibration": other cameras').
    reuse: a run already in `work` (its log and outputs) is read, not run again."""
    from bus.harness import GraphProcess

    tag = _tag(pair, f.name)
    out = work / tag
    saved = work / f"{tag}.log"
    if reuse and saved.exists():
        left, right = (damaged_copy_path(f, n, work) if d else videos / f"{n}.mp4"
                       for n, d in zip(pair, (f.left, f.right)))
        return _reread(saved, out, left, right)
    left, right = faulty_videos(f, videos, pair, work)
    cameras = OTHER_CAMERAS[tuple(pair)] if f.name == "other calibration" else pair
    args = ["--set", f"capture.left={left}", "--set", f"capture.right={right}",
            *_graph_args(calibration, cameras, out, video)]
    if f.name != "detector killed":
        res = _launch_video_graph(args, timeout_s)
        return TakeRun(res.returncode, _saved(saved, res.stdout + res.stderr, res.returncode), out, left, right)
    with GraphProcess(ROOT / "graphs" / "video.yaml", *args, home=work / f"{tag}_home") as g:
        info = g.wait_announced()
        g.wait_until(lambda: g.sent("pose_right", "keypoints") >= KILL_AFTER, timeout_s=timeout_s,
                     what=f"pose_right's {KILL_AFTER}th frame")
        os.kill(info["nodes"]["pose_right"]["pid"], signal.SIGKILL)
        status = g.wait(timeout_s)
        return TakeRun(status, _saved(saved, g.output(), status), out, left, right)


# The stages alone: graphs/video.yaml from triangulate on, fed the clean take's own detections with
# the fault done to them (a frame the damaged video shows without a person: no person; a frame the
# stopped camera or the killed detector never delivered: no message), so the detector's state after
# the fault (tracker_state) is not in what is scored.
STAGES = ("triangulate", "outliers", "scaler", "lengths", "spline", "ik", "limits", "renderer")
DETECTIONS = {"left": "pose_left/keypoints", "right": "pose_right/keypoints"}
# the renderer's camera images (graphs/video.yaml's view_left, view_right): logged and played too (its inputs must end)
PREVIEWS = ("capture/preview_left", "capture/preview_right")


def _graph_args(calibration: Path, cameras, out: Path, video: bool = False) -> list[str]:
    return ["--no-progress", "--set", f"triangulate.calibration={calibration}",
            "--set", f"triangulate.cameras=[{cameras[0]}, {cameras[1]}]",
            "--set", f"renderer.out_dir={out}", "--set", f"renderer.video={'true' if video else 'false'}"]


def recorded_detections(videos: Path, calibration: Path, pair, work: Path, timeout_s: float = 900.0) -> Path:
    """The clean take's pose_detector outputs, logged by launch.py --record (kept in `work`)."""
    log = work / f"{_tag(pair, 'detections')}.mcap"
    if not log.exists():
        args = ["--set", f"capture.left={videos / (pair[0] + '.mp4')}", "--set", f"capture.right={videos / (pair[1] + '.mp4')}",
                *_graph_args(calibration, pair, work / _tag(pair, "detections run")),
                "--record", str(log), "--topics", ",".join([*DETECTIONS.values(), *PREVIEWS])]
        res = _launch_video_graph(args, timeout_s)
        if res.returncode != 0:
            raise RuntimeError(f"the clean take's detections could not be recorded (exit {res.returncode}):\n"
                               f"{res.stderr[-2000:]}")
    return log


def faulted_detections(f: Fault, log: Path, frames, out: Path) -> Path:
    """`log` with fault `f` done to the detections of `frames`: the damaged frames without a person
    (frames dropped, corrupt frame, person leaves), the frames never delivered gone (camera stops,
    detector killed); the messages' end-of-stream kept."""
    import copy

    from bus.record import McapLog, read_log
    from motion.capture.pose import NO_PERSON

    sides = ["left", "right"] if not f.camera else [f.camera]
    topics = {DETECTIONS[s] for s in sides}
    gone = f.name in ("camera stops", "detector killed")
    frames = set(frames)
    w = McapLog(str(out))
    try:
        for lm in read_log(str(log)):
            m = lm.msg
            hit = lm.topic in topics and hasattr(m, "frame_index") and frames & set(np.asarray(m.frame_index).tolist())
            if hit and gone:
                continue
            if hit:
                m = copy.copy(m)
                for name in ("effectors_px", "keypoints_px"):
                    setattr(m, name, np.full_like(getattr(m, name), np.nan))
                for name in ("effectors_conf", "keypoints_conf"):
                    setattr(m, name, np.zeros_like(getattr(m, name)))
                for name in ("effectors_reason", "keypoints_reason"):
                    setattr(m, name, np.full_like(getattr(m, name), NO_PERSON))
            w.write(lm.topic, m, lm.log_time_ns)
    finally:
        w.close()
    return out


def run_stages(name: str, log: Path, calibration: Path, pair, work: Path, timeout_s: float = 900.0,
               reuse: bool = False) -> TakeRun:
    """graphs/video.yaml's STAGES fed `log` (launch.py --only, python -m tools.bag play at the logged
    timing: played flat out, one camera's messages can run ahead of the other's by more than
    triangulate's join holds, which no real run does); reuse: a run already in `work` is read, not
    run again."""
    from bus.harness import GraphProcess

    tag = _tag(pair, f"{name} stages")
    out, home, saved = work / tag, work / f"{tag}_home", work / f"{tag}.log"
    if reuse and saved.exists():
        return _reread(saved, out, log, log)
    with GraphProcess(ROOT / "graphs" / "video.yaml", *_graph_args(calibration, pair, out), "--only", ",".join(STAGES),
                      home=home) as g:
        g.wait_announced()
        play = subprocess.run([sys.executable, "-m", "tools.bag", "play", str(log), "--speed", "1"], cwd=ROOT,
                              capture_output=True, text=True, timeout=timeout_s,
                              env=dict(os.environ, MOCAP_HOME=str(home)))
        if play.returncode != 0:
            raise RuntimeError(f"{tag}: tools.bag play exited {play.returncode}: {play.stderr[-2000:]}")
        status = g.wait(timeout_s)
        return TakeRun(status, _saved(saved, g.output(), status), out, log, log)


def stages_alone(demo: Path, calibration: Path, pair, work: Path, rows: list, reference, independent,
                 reuse: bool = False) -> dict:
    """{fault: its row, scored as `score` does} of the STAGES on the clean take's detections with each
    fault of `rows` (the graph's own runs: the detector killed's frames are those its run lost) done
    to them, beside the same stages on the detections untouched ("clean")."""
    log = recorded_detections(demo / "videos", calibration, pair, work)
    replayed = run_stages("clean", log, calibration, pair, work, reuse=reuse)
    clean = score(fault("clean"), replayed, reference, None, independent)
    clean_run = work / _tag(pair, "clean")
    # the stages on the untouched detections give the graph's own clean take, file for file
    clean["reproduces"] = all((replayed.out / n).exists() and (clean_run / n).exists()
                              and (replayed.out / n).read_bytes() == (clean_run / n).read_bytes()
                              for n in ("motion.bvh", "effectors.csv", "joints.csv", "flags.csv"))
    out = {"clean": clean}
    for row in rows:
        f = fault(row["fault"])
        if f.name not in ("clean", "other calibration"):
            out[f.name] = _stages_with_fault(f, fault_frames(f, row["faults"]), f.name, log, calibration, pair, work,
                                             reference, clean, independent, reuse)
    return out


def _stages_with_fault(f: Fault, frames, name: str, log: Path, calibration: Path, pair, work: Path, reference,
                       clean: dict, independent, reuse: bool) -> dict:
    """The STAGES fed `log` with fault `f` done to `frames` (faulted_detections), scored against `clean`."""
    damaged = faulted_detections(f, log, frames, work / f"{_tag(pair, name)}.mcap")
    row = score(f, run_stages(name, damaged, calibration, pair, work, reuse=reuse), reference, clean, independent)
    print(f"{pair[0]}+{pair[1]} {name}, stages alone: exit {row['status']}", file=sys.stderr)
    return row


# The killed detector's gap is the respawn's time, which is not the same from run to run (17-45 frames
# seen); the stages alone are also run with it down for each of these lengths from frame KILL_AFTER.
DOWN_FRAMES = (20, 26, 31, 36, 45)


def detector_down(demo: Path, calibration: Path, pair, work: Path, reference, independent, clean: dict,
                  reuse: bool = False) -> dict:
    """{frames: row} of the STAGES on the clean take's logged detections with the right camera's gone
    for each length of DOWN_FRAMES from frame KILL_AFTER (a killed detector's gap, its length fixed),
    scored as `score` does against `clean` (the stages on the detections untouched)."""
    log = recorded_detections(demo / "videos", calibration, pair, work)
    out = {}
    for n in DOWN_FRAMES:
        f = fault("detector killed")._replace(frames=tuple(range(KILL_AFTER, KILL_AFTER + n)))
        out[n] = _stages_with_fault(f, f.frames, f"detector down {n}", log, calibration, pair, work, reference, clean,
                                    independent, reuse)
    return out


def fault_frames(f: Fault, faults: list[str]) -> set[int]:
    """The frames a fault touches: those it was injected into and those its run's messages name
    (the killed detector's gap, which only its run knows)."""
    return set(f.frames).union(*(named_frames(t) for t in faults))


def named_frames(text: str) -> set[int]:
    """The frames a fault's message names ("frames 30-35, 50 (7 frames)", "frame 59", "frames 60-99")."""
    out: set[int] = set()
    for m in re.finditer(r"frames? ((?:\d+(?:-\d+)?(?:, )?)+)", text):
        for part in m.group(1).split(","):
            a, _, b = part.strip().partition("-")
            if a:
                out.update(range(int(a), int(b or a) + 1))
    return out


def _medians(d: np.ndarray, outside: np.ndarray) -> list:
    """Per column of d (T, N) mm: the median over the frames `outside` where it exists (None: none)."""
    return [float(np.nanmedian(d[outside & np.isfinite(d[:, e]), e])) if np.isfinite(d[outside, e]).any()
            else None for e in range(d.shape[1])]


def _vs_clean(d: np.ndarray, clean: np.ndarray, outside: np.ndarray) -> list:
    """Per column: the median over the frames outside the fault both runs have, minus the clean take's there."""
    both = outside[:, None] & np.isfinite(d) & np.isfinite(clean)
    return [float(np.median(d[both[:, e], e]) - np.median(clean[both[:, e], e])) if both[:, e].any() else None
            for e in range(d.shape[1])]


def _distances(effectors: np.ndarray, joints: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(effectors (T, 5) mm, joints (T, 8) mm) from `reference` (T, 13, 3): the effectors as they are (in
    the lab), the joints (the frames scored only, NaN elsewhere) with the one rigid fit on their
    effectors to the reference removed (bench.whole_body.without_rigid_motion)."""
    from bench.whole_body import without_rigid_motion

    d = np.linalg.norm(effectors - reference[:, :5], axis=-1) * 1000.0     # NaN where either is missing
    dj = np.linalg.norm(without_rigid_motion(joints, reference)[:, 5:] - reference[:, 5:], axis=-1) * 1000.0
    return d, dj


def score(f: Fault, run: TakeRun, reference: np.ndarray, clean: dict | None,
          independent: np.ndarray | None = None) -> dict:
    """One run's row: what came out, what it said, how far from the four cameras outside the fault.
    reference: (T, 13, 3) bench.whole_body.POINTS from the four cameras; clean: the clean run's row;
    independent: the same points from the two cameras the pair does not use (their detections are not
    the pair's, so a fault's changed detections are not scored against the clean take's own), scored
    beside the reference."""
    from bench.video import read_run_effectors
    from bench.whole_body import run_joints
    from motion.body.model import rotation_about_y

    summary_path = run.out / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    bvh = run.out / "motion.bvh"
    bvh_frames = 0
    if bvh.exists():
        m = re.search(r"Frames:\s*(\d+)", bvh.read_text())
        bvh_frames = int(m.group(1)) if m else 0
    flagged = None
    flags_path = run.out / "flags.csv"
    if flags_path.exists():
        rows = [r.split(",")[1:] for r in flags_path.read_text().splitlines()[1:]]
        flagged = float(np.mean([any(c != "ok" for c in r) for r in rows])) if rows else None
    faults = list(summary.get("faults") or [])
    files = {"left": str(run.left), "right": str(run.right)}
    sides = ["left", "right"] if f.camera == "either" else [f.camera]
    lines = faults if faults else [ln for ln in run.log.splitlines() if "ERROR" in ln]
    # a message naming the file, the camera and the frames (the detector's gap: whatever it names;
    # the calibration: either camera's first frame, whichever came first)
    named = any((all(d in t for d in files.values()) if not f.camera else
                 any(files[s] in t and f"{s} camera" in t for s in sides))
                and set(f.frames) <= named_frames(t) for t in lines) if f.name != "clean" else None
    eff = (read_run_effectors(run.out, summary, FRAMES, rotation_about_y(summary.get("heading_deg") or 0.0))
           if summary.get("frames_out") else np.full((FRAMES, 5, 3), np.nan))
    touched = fault_frames(f, faults)
    outside = np.array([i not in touched for i in range(FRAMES)])
    # the joints as bench/whole_body.py reads them: the BVH by FK, the one rigid fit on the effectors
    # removed, fitted on the frames scored (outside the fault: the bridge through it is not what is measured)
    joints = np.where(outside[:, None, None], run_joints(run.out, summary, FRAMES, full=True), np.nan)
    d, dj = _distances(eff, joints, reference)
    row = {"fault": f.name, "status": run.returncode, "bvh_frames": bvh_frames, "flagged": flagged,
           "faults": faults, "said": lines, "named": named, "outside_frames": int(outside.sum()),
           "median_mm": _medians(d, outside), "joints_mm": _medians(dj, outside),
           "distances": d, "joint_distances": dj}
    if clean is not None:
        row["vs_clean_mm"] = _vs_clean(d, clean["distances"], outside)
        row["joints_vs_clean_mm"] = _vs_clean(dj, clean["joint_distances"], outside)
    if independent is not None:
        row["independent_distances"], row["independent_joint_distances"] = _distances(eff, joints, independent)
        if clean is not None:
            row["independent_vs_clean_mm"] = _vs_clean(row["independent_distances"], clean["independent_distances"],
                                                       outside)
            row["independent_joints_vs_clean_mm"] = _vs_clean(row["independent_joint_distances"],
                                                              clean["independent_joint_distances"], outside)
    return row


TRACKER_CAMERA, TRACKER_GAP, TRACKER_AFTER = "cam02", tuple(range(30, 36)), 45


def tracker_state(demo: Path) -> dict:
    """What MediaPipe's video mode does after a gap, on one camera of the demo alone (the default
    detector, motion.capture.pose.PoseDetector): its keypoints in the TRACKER_AFTER frames after black
    frames TRACKER_GAP against the clean video's, (a) the black frames given to it (it loses the
    person and detects afresh: the 'frames dropped' fault) and (b) not given to it (its track from
    the frame before the gap kept), and (c) the clean video twice (is it deterministic?). Per case:
    the median over those frames of each frame's median keypoint distance (px), and the frames
    more than 20 px off."""
    from media.composite import read_frames
    from motion.capture.pose import PoseDetector

    frames = read_frames(demo / "videos" / f"{TRACKER_CAMERA}.mp4", FRAMES)

    def keypoints(black: set, fed: bool) -> np.ndarray:
        with PoseDetector() as det:
            out = []
            for i, img in enumerate(frames):
                if i in black and not fed:
                    out.append(None)
                    continue
                out.append(det.detect(np.zeros_like(img) if i in black else img).keypoints_px)
        k = next(x for x in out if x is not None).shape
        return np.stack([np.full(k, np.nan) if x is None else x for x in out])

    clean = keypoints(set(), True)
    after = slice(TRACKER_GAP[-1] + 1, TRACKER_GAP[-1] + 1 + TRACKER_AFTER)
    out = {"camera": TRACKER_CAMERA, "gap": [TRACKER_GAP[0], TRACKER_GAP[-1]], "after": TRACKER_AFTER}
    for key, black, fed in (("reset", set(TRACKER_GAP), True), ("kept", set(TRACKER_GAP), False),
                            ("again", set(), True)):
        per_frame = np.nanmedian(np.linalg.norm(keypoints(black, fed) - clean, axis=-1), axis=1)[after]
        out[key] = {"median_px": float(np.nanmedian(per_frame)), "over_20px": int((per_frame > 20).sum())}
    return out


def tracker_text(t: dict) -> str:
    r, k, a = t["reset"], t["kept"], t["again"]
    return (f"The detector's own part, measured in this run ({t['camera']} alone, the default detector, the "
            f"{t['after']} frames after black frames {t['gap'][0]}-{t['gap'][1]}, each frame's median keypoint "
            f"distance from the clean video's): the black frames given to it (it detects afresh) "
            f"{r['median_px']:.1f} px median, {r['over_20px']} frames over 20 px; not given to it (its track from "
            f"the frame before the gap kept) {k['median_px']:.1f} px, {k['over_20px']} over 20 px; the clean video "
            f"run twice {a['median_px']:.1f} px. MediaPipe's tracking is deterministic but follows its own state: "
            "the same images after a gap do not bring back the clean take's keypoints, whether or not it lost "
            "the person, so a few mm outside a fault are the detector's, not a stage's.")


def bench(demo: Path, work: Path, pairs=(TUNED_PAIR, HELD_OUT_PAIR), names=FAULT_NAMES, reuse: bool = False,
          stages: bool = True) -> dict:
    from bench.video import CAMERAS, demo_cameras, load_demo, stacked, triangulate
    from bench.whole_body import reference_points

    def others(pair):
        return tuple(c for c in CAMERAS if c not in pair)

    kept = {"four": work / "reference_points.npy"} | {
        pair: work / f"reference_points_{'_'.join(others(pair))}.npy" for pair in pairs}
    if reuse and all(k.exists() for k in kept.values()):
        refs = {key: np.load(path) for key, path in kept.items()}
    else:
        group, _, tracks, _ = load_demo(demo)
        refs = {}
        for key in kept:                # the four cameras, then each pair's other two, (T, 13, 3)
            cams = CAMERAS if key == "four" else others(key)
            sub, st = group.subset(list(cams)), stacked(tracks, cams)
            refs[key] = reference_points(sub, st, triangulate(sub, st, fix=True))
            np.save(kept[key], refs[key])
    reference = refs["four"]
    calibration = work / "demo_calibration.yaml"
    demo_cameras(demo)[0].save(calibration)
    out = {"pairs": {}}
    for pair in pairs:
        rows, clean = [], None
        for name in names:
            run = run_take(fault(name), demo / "videos", calibration, pair, work, reuse=reuse)
            row = score(fault(name), run, reference, clean, refs[pair])
            if name == "clean":
                clean = row
            rows.append(row)
            print(f"{pair[0]}+{pair[1]} {name}: exit {row['status']}, BVH {row['bvh_frames']} frames, "
                  f"named {row['named']}, {row['faults']}", file=sys.stderr)
        out["pairs"][f"{pair[0]}+{pair[1]}"] = rows
        if stages:
            out.setdefault("stages", {})[f"{pair[0]}+{pair[1]}"] = stages_alone(
                demo, calibration, pair, work, rows, reference, refs[pair], reuse)
        if stages and "detector killed" in names:
            out.setdefault("down", {})[f"{pair[0]}+{pair[1]}"] = detector_down(
                demo, calibration, pair, work, reference, refs[pair], out["stages"][f"{pair[0]}+{pair[1]}"]["clean"], reuse)
        out.setdefault("independent", {})[f"{pair[0]}+{pair[1]}"] = "+".join(others(pair))
    if "frames dropped" in names:
        out["tracker"] = tracker_state(demo)
    return out


def _worst(values) -> float | None:
    vs = [v for v in values or [] if v is not None]
    return max(vs) if vs else None


def _worst_vs_clean(row: dict, prefix: str = "") -> float | None:
    """The worst effector or joint against the clean take outside the fault (prefix "independent_":
    against the other two cameras); None when the run has none."""
    return _worst([_worst(row.get(f"{prefix}vs_clean_mm")), _worst(row.get(f"{prefix}joints_vs_clean_mm"))])


def targets(row: dict) -> dict:
    """Per row: BVH (every fault but the calibration), outside the fault the effectors and the joints
    each within the clean take + 5 mm, named."""
    if row["fault"] == "clean":
        return {"bvh": row["bvh_frames"] > 0, "complete": row["status"] == 0 and not row["faults"]}
    worst = _worst_vs_clean(row)
    return {"bvh": row["bvh_frames"] > 0 if row["fault"] != "other calibration" else row["bvh_frames"] == 0,
            "outside": (worst <= TARGET_MM) if worst is not None else row["fault"] == "other calibration",
            "named": row["named"] in (None, True)}


FARTHER_MM = 20.0           # a frame "farther" in the misses' list: this much farther than the clean take


def _frame_ranges(frames) -> str:
    """'40-47, 56-58' for sorted frame indices."""
    out, start = [], None
    for i, f in enumerate(frames):
        if start is None:
            start = f
        if i + 1 == len(frames) or frames[i + 1] != f + 1:
            out.append(f"{start}" if start == f else f"{start}-{f}")
            start = None
    return ", ".join(out)


def misses(r: dict) -> list[str]:
    """Per faulted run that misses the +5 mm target outside the fault: its worst point, by how much,
    and the frames where that point is more than FARTHER_MM farther than in the clean take."""
    from bench.whole_body import POINTS          # the five effectors, then the joints scored

    parts = (("vs_clean_mm", "distances", POINTS[:5]), ("joints_vs_clean_mm", "joint_distances", POINTS[5:]))
    out = []
    for pair, rows in r["pairs"].items():
        clean = next(row for row in rows if row["fault"] == "clean")
        for row in rows:
            if row["fault"] == "clean" or targets(row).get("outside", True):
                continue
            v, name, i, vs, dist = max((v, names[i], i, vs, dist) for vs, dist, names in parts
                                       for i, v in enumerate(row.get(vs) or []) if v is not None)
            d, c = np.asarray(row[dist], float)[:, i], np.asarray(clean[dist], float)[:, i]
            far = [t for t in range(len(d)) if np.isfinite(d[t]) and np.isfinite(c[t]) and d[t] - c[t] > FARTHER_MM]
            ind = (row.get("independent_" + vs) or [None] * (i + 1))[i]
            out.append(f"{pair} '{row['fault']}': {name} {v:+.1f} mm, more than {FARTHER_MM:.0f} mm "
                       f"farther than the clean take in frames {_frame_ranges(far) or '(none)'}"
                       + ("" if ind is None else f"; against the other two cameras {ind:+.1f} mm"))
    return out


# What the stages-alone runs found, what was tried and what fixed it (2026-12-21).
STAGES_TRIED = (
    "Found with the stages alone and fixed (2026-12-21): on cam02+cam04 with the right camera's detections gone "
    "for 26 frames (40-65, a killed detector's gap), the feet's and the left hip's samples 66-68 lie between "
    "the lost frames and their own next miss; the outlier filter's first reference line, its window shifted "
    "to keep 17 samples, reached 0.37 s past them and missed the moving leg by 6-9 cm, so they were set "
    "aside, the gap grew past what the spline bridges and the leg was held through 40-74 (the stages "
    "alone, before the fix: +11.7 mm outside the fault). Now a point's few samples beside a stretch of "
    "lost frames (no point seen for longer than max_gap_s: a camera or its detector down, the person out "
    "of view) are judged by the spline, each with itself left out (motion/curves/outliers.py); a point "
    "the detector misses on its own, the other points seen, keeps the line's judgement. (The rule tried "
    "first exempted every sparse sample and kept two wrong left-foot samples of cam01+cam02, 70-71, in a "
    "stretch where the detector misses the foot every few frames: that foot's p95 78 -> 170 mm.) On the "
    "triangulate node's keypoints of all six demo pairs the clean takes' outliers are the same as before "
    "the fix, so bench/whole_body.py's figures stand; bench/accuracy.py's rows are unchanged. What is left "
    "beyond 30 frames down is the whole-take estimates: the thigh and shin, the heading and the joint limits' "
    "work come from the frames the fault leaves (cam02+cam04, 45 frames down: thigh 0.435 m against 0.495, "
    "heading -84 deg against -98).")


# Why the takes that miss do: looked at on the runs' per-frame distances (--json) and on the graph's
# stages fed the demo's own keypoints with the fault's frames taken out (bus.harness.feed_edge), which
# tells the detector's part from the pipeline's. Written for the run of 2026-12-21 14:31-14:39 (the
# faults17 branch); its figures are that run's.
WHY = ("Why the misses miss (looked at on the runs of 2026-12-21 14:31-14:39, the figures in this paragraph "
       "theirs: per-frame distances of the runs, --json, and the graph's stages fed the demo's "
       "own keypoints with the fault's frames taken out, which tells the detector's part from the pipeline's): "
       "(1) the detector: MediaPipe's video mode follows the person from the previous frame's landmarks, and "
       "after frames without a person (black or noisy frames, a respawned detector) it detects afresh and its "
       "keypoints differ from the clean take's for about 45 frames (cam02 after the black frames 30-35: 3-40 px, "
       "against 1-2 px before them from the re-encoding alone), so cam01+cam02 'frames dropped' has its left hip "
       "20-67 mm farther in frames 40-47 and 56-58; fed the same keypoints with frames 30-35 gone, the stages "
       "move the joints there by under 25 mm. (2) whole-take estimates from the frames the fault leaves: "
       "cam01+cam02 'camera stops' (60 frames) has its head height 1.509 m against 1.556 and its heading -85 "
       "deg against -94, the head effector +5.2 mm; the outlier filter's noise scale is one per track over the "
       "take, so a few samples near its threshold flip far from the fault. The respawned detector's gap is not the same from run to run (17-34 frames here); "
       "one longer than the spline's max_gap_s (0.5 s) is not bridged. Fixed for this run: the outlier "
       "filter's first reference line was drawn across gaps longer than its max_gap_s, so the samples at the "
       "edge of a long gap were set aside (cam02+cam04 with frames 40-59 gone, the same keypoints: hip and knee "
       "samples 62-65 rejected, the spline's bridge through them 0.1-0.17 m off; now judged by their own side); "
       "on these runs that is within the run-to-run spread (the same runs before the fix, measured the same "
       "way: 8 of 12 met, cam02+cam04 'detector killed' +6.8 mm with a 26-frame gap, cam01+cam02 +2.7). The "
       "joints' rigid fit is made on the frames scored: made over every frame (the first version of this "
       "section's code) the spline's bridge through a fault (up to 0.2 m from the reference) dragged it and "
       "every frame with it (an earlier run with the fix: cam02+cam04 'person leaves' +11.2 mm and 'detector "
       "killed' +15.9 so, +4.0 and +4.5 with the fit on the frames scored).")


def format_section(r: dict, meta: dict) -> str:
    lines = [f"## {SECTION}", "",
             f"{meta['date']}, {meta['machine']}, load {meta['load']}. `python bench/faults.py --write`: each "
             "fault of issue #17 injected into the Pose2Sim demo (100 frames, 60 fps) and run through "
             "graphs/video.yaml (the full body) as a user runs it (launch.py; media.damage writes the damaged "
             f"copies). The injected frames were chosen on {'+'.join(TUNED_PAIR)} (tuned); {'+'.join(HELD_OUT_PAIR)} "
             "is held out. Distances to the four-camera result (bench/whole_body.py's reference: bench/video.py's "
             "effectors and the limb points with the same left/right fix), median over the frames kept outside "
             "the fault's frames, mm: the effectors from effectors.csv turned back to the lab; the joints "
             "(shoulders, elbows, hips, knees) from motion.bvh by FK with the one rigid fit on the effectors "
             "of the frames scored removed (bench.whole_body.run_joints, without_rigid_motion). 'vs clean' the same frames' median "
             "minus the clean take's, the worst effector and the worst joint (target <= +5 mm each). Exit "
             "status 0 a complete take, 3 a degraded one, 2 a configuration that cannot fit, 1 nothing came out.",
             "", "| pair | fault | exit | BVH frames | frames flagged | named (file, camera, frames) | "
             "effectors mm H/LH/RH/LF/RF | joints mm LS/RS/LE/RE/LH/RH/LK/RK | vs clean mm effectors / joints (worst) "
             "| targets | vs clean against the other two cameras (worst) |", "|---|---|---|---|---|---|---|---|---|---|---|"]

    def worst_pair(row, prefix=""):
        we, wj = _worst(row.get(f"{prefix}vs_clean_mm")), _worst(row.get(f"{prefix}joints_vs_clean_mm"))
        return "-" if we is None and wj is None else " / ".join("-" if w is None else f"{w:+.1f}" for w in (we, wj))

    def cells(values):
        return "/".join("-" if v is None else f"{v:.0f}" for v in values)

    for pair, rows in r["pairs"].items():
        group = "tuned" if pair == "+".join(TUNED_PAIR) else "held out"
        for row in rows:
            ok = ", ".join(k for k, v in targets(row).items() if not v)
            flagged = "-" if row["flagged"] is None else f"{100 * row['flagged']:.0f} %"
            lines.append(f"| {pair} ({group}) | {row['fault']} | {row['status']} | {row['bvh_frames']} | {flagged} | "
                         f"{'-' if row['named'] is None else 'yes' if row['named'] else 'no'} | "
                         f"{cells(row['median_mm'])} | {cells(row['joints_mm'])} | {worst_pair(row)} | "
                         f"{'met' if not ok else 'missed: ' + ok} | {worst_pair(row, 'independent_')} |")
    met = sum(not any(not v for v in targets(row).values()) for rows in r["pairs"].values() for row in rows
              if row["fault"] != "clean")
    total = sum(row["fault"] != "clean" for rows in r["pairs"].values() for row in rows)
    missed = misses(r)
    independent = [_worst_vs_clean(row, "independent_") for rows in r["pairs"].values() for row in rows
                   if row["fault"] != "clean"]
    within = [w <= TARGET_MM for w in independent if w is not None]
    lines += ["", f"{met} of {total} faulted runs meet every target. Scored instead against the two cameras each "
              "pair does not use (" + ", ".join(f"{k}: {v}" for k, v in r.get("independent", {}).items())
              + "; their own detections, which a fault does not change, so a detector that finds the person "
              f"afresh after the fault is not scored against the clean take's own keypoints), {sum(within)} of "
              f"{len(within)} runs with frames are within +{TARGET_MM:.0f} mm of the clean take outside the fault."]
    if missed:
        lines += ["", "Where this run's misses are:", ""] + [f"- {m}" for m in missed]
    if r.get("stages"):
        lines += ["", "The stages alone (graphs/video.yaml from triangulate on, `launch.py --only` fed by "
                  "`python -m tools.bag play`): the clean take's own detections, logged, with each fault done to them "
                  "(the damaged frames without a person; the frames the stopped camera or the killed detector did not "
                  "deliver gone: the killed detector's frames those its run above lost), against the same stages on the "
                  "detections untouched. The detector's state after a fault is then not in what is scored: what is "
                  "left is what the stages do with the frames the fault takes away: the whole-take estimates (the bone "
                  "lengths, the head height, the heading) are made from the frames it leaves, which moves every frame "
                  "a little, and a gap longer than the spline's max_gap_s (0.5 s, 30 frames) is not bridged (the limb "
                  "is held through it and flagged).", "",
                  "| pair | fault | exit | BVH frames | vs clean mm effectors / joints (worst) | outside | "
                  "vs clean against the other two cameras (worst) |", "|---|---|---|---|---|---|---|"]
        def stage_rows(runs_by_pair):
            return [f"| {pair} | {name} | {row['status']} | {row['bvh_frames']} | {worst_pair(row)} | "
                    f"{'met' if targets(row)['outside'] else 'missed'} | {worst_pair(row, 'independent_')} |"
                    for pair, runs in runs_by_pair.items() for name, row in runs.items() if name != "clean"]

        lines += stage_rows(r["stages"])
        alone = [targets(row)["outside"] for runs in r["stages"].values() for n, row in runs.items() if n != "clean"]
        down = [targets(row)["outside"] for runs in r.get("down", {}).values() for row in runs.values()]
        same = [p for p, runs in r["stages"].items() if runs["clean"].get("reproduces")]
        if r.get("down"):
            lines += ["", f"The stages alone with the detector down for a set number of frames from frame {KILL_AFTER} (the "
                      "right camera's detections gone, as a killed detector's are; its own gap is its respawn's time, "
                      "which is not the same from run to run):", "",
                      "| pair | frames down | exit | BVH frames | vs clean mm effectors / joints (worst) | outside | "
                      "vs clean against the other two cameras (worst) |", "|---|---|---|---|---|---|---|"]
            lines += stage_rows(r["down"])
        lines += ["", STAGES_TRIED]
        lines += ["", f"The stages alone: {sum(alone)} of {len(alone)} faulted runs within +{TARGET_MM:.0f} mm of "
                  "their clean take outside the fault. On the untouched detections the stages give the graph's own "
                  "clean take's motion.bvh, effectors.csv, joints.csv and flags.csv byte for byte on "
                  f"{', '.join(same) if same else 'no pair'} of {len(r['stages'])} pairs."
                  + (f" With the detector down for a set number of frames: {sum(down)} of {len(down)}." if down else "")]
    if r.get("tracker"):
        lines += ["", tracker_text(r["tracker"])]
    lines += ["", meta.get("why") or WHY, "",
              "What each run said (summary.json's faults, or its one error line):", ""]
    for pair, rows in r["pairs"].items():
        for row in rows:
            if row["fault"] == "clean":
                continue
            said = row["faults"] or [ln.split("ERROR ", 1)[-1] for ln in row["said"]] or ["(nothing said)"]
            lines.append(f"- {pair} {row['fault']}: " + " | ".join(said))
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help="write the section of bench/RESULTS.md")
    ap.add_argument("--demo", default=str(DEMO))
    ap.add_argument("--work", help="keep the runs' files here (default: a temporary folder)")
    ap.add_argument("--faults", default=",".join(FAULT_NAMES), help="comma-separated faults to run (clean first)")
    ap.add_argument("--reuse", action="store_true", help="with --work: score the runs already there instead of "
                                                         "running them again (and the reference kept there, reference_points.npy)")
    ap.add_argument("--no-stages", action="store_true", help="skip the stages-alone runs (the clean take's "
                    "detections with each fault done to them)")
    ap.add_argument("--json", help="also write the rows (with the per-frame distances) here")
    ap.add_argument("--runs-load", default="unknown", help="with --reuse: the load while the runs ran (for the section)")
    a = ap.parse_args(argv)
    demo = Path(a.demo)
    if demo_missing(demo, "bench/faults.py"):
        return 2
    load = f"{os.getloadavg()[0]:.1f}"
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(a.work) if a.work else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        r = bench(demo, work, names=tuple(n.strip() for n in a.faults.split(",") if n.strip()), reuse=a.reuse,
                  stages=not a.no_stages)
    load = f"{load} at the start, {os.getloadavg()[0]:.1f} at the end (1-minute averages)"
    if a.reuse:
        load = f"{a.runs_load} while the runs ran; scored again from the runs' files at load {load}"
    from bench.video import machine

    meta = {"date": datetime.datetime.now().strftime("%Y-%m-%d %H:%M"), "machine": machine(), "load": load}
    if a.json:
        Path(a.json).write_text(json.dumps(r, default=lambda x: np.where(np.isfinite(x), x, None).tolist()))
    results.print_and_write(SECTION, format_section(r, meta), a.write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
