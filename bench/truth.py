"""Benchmark against the truth: the video graph as a user runs it on the rendered people, scored against their exact joints.

../shared/data/render/ (its README): a person walking a circle (640x480) and dancing in place
(540x960), four synchronous 30 fps cameras in a ring, the exact cameras (calib.yaml) and every
joint centre of every frame (truth.csv). For every pair of cameras of each clip, graphs/video.yaml
(the whole body) and graphs/video_seed.yaml (the seed's 15-DOF body) as a user runs them
(`launch.py`, one pose_detector process per camera, the true calibration, `triangulate.cameras`
naming the pair), every stage's output logged (`--record --topics`) and scored:

- the points: Head (the ears' midpoint), wrists, ankles, shoulders, elbows, hips, knees, as the
  truth names them (truth.csv's first 13 columns); the character's from the run's motion.bvh by
  forward kinematics, turned back to the cameras' world by the scaler's heading (the true
  calibration's world is the truth's: nothing is fitted);
- each point's median and p95 distance (mm), raw, and after one constant offset per point in the
  body's own frame (the truth's hips give it: X the hips' line made horizontal, Y up) fitted over
  the take: a detector's landmark is not a rig's joint centre (MediaPipe's hips and knees lie a
  few cm below the rig's);
- coverage: the share of frames a point is given from seen keypoints (the flags say ok), and of
  frames the run gives it at all;
- angles (one function, `joint_angles`, for the run's and the truth's points): knee and elbow
  flexion, hip flexion and abduction in the pelvis frame, shoulder elevation from the trunk, trunk
  lean from vertical and twist (shoulders' line against the hips' about vertical); RMSE degrees;
- bones: the run's body (summary.json's full_body) against the truth's median lengths (%);
- the error budget, stage by stage, on the same points: the detector's 2D error per camera (px,
  the run's own keypoints against the projected truth), a plain DLT of the pair's keypoints (no
  gate, no weight: what the detector gave), then the outputs of triangulate, outliers, scaler,
  lengths, spline, ik and limits (their topics, turned back), and the BVH.

Pairs: every pair of the four cameras; "apart" is how far apart they stand around the ring's
centre (75-105 degrees for neighbours). The targets (issue #25) are on the pairs 60-150 degrees
apart; the two facing pairs (170 and 180 degrees) are reported. Settings are chosen on the walk; the dance is
held out (and the Pose2Sim demo: bench/whole_body.py, bench/video.py).

Sets of 3 and 4 cameras (issue #26, `--cameras 3,4`; 2 is the pairs, the default): the same graph on
every set of 3 and all 4 cameras (`capture.videos=[...]`, a detector process per camera), the same
scores, in a section of their own with each set against the best of its pairs at each joint (the
character's median and p95 after the offset, each best over the set's pairs, facing ones included):
the pairs' rows of the same run (`--cameras 2,3,4`) or of another run's scores (`--pairs-json`).
`--work` keeps each run's log (its detectors' topics), which `--detections` feeds to the stages again.

    python bench/truth.py                         # every clip, pair and graph; prints the tables
    python bench/truth.py --write                 # ... and writes "Against the truth" in bench/RESULTS.md
    python bench/truth.py --clips walk --pairs cam1+cam2 --graphs video --json run.json
    python bench/truth.py --from-json run.json --write
    python bench/truth.py --cameras 3,4 --graphs video --work sets/ --json sets.json --pairs-json pairs.json --write
    python bench/truth.py --cameras 3,4 --graphs video --detections sets/ --work again/   # the stages alone
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import datetime
import itertools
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
from bench.renders import CAMERAS, CLIPS, FPS, RENDER  # noqa: E402
from bench.whole_body import FULL_JOINT, POINTS, run_joints  # noqa: E402
from motion.body.full import HUMANOID_JOINTS, JOINT_KEYPOINTS, FullBody, full_body_fk  # noqa: E402
from motion.body.lengths import BONES, bone_lengths_of_body  # noqa: E402
from motion.body.model import EFFECTORS, rotation_about_y  # noqa: E402
from motion.capture.multiview import load_camera_group  # noqa: E402
from motion.capture.pose import limb_points  # noqa: E402
from msgs import Flag  # noqa: E402

SECTION = "Against the truth"
TUNING_CLIP = "walk"
GRAPHS = {"video": "video.yaml", "seed": "video_seed.yaml"}
# The pairs the targets hold on: this far apart around the ring (degrees); the others face each other.
APART_RANGE = (60.0, 150.0)
# Stages, in the order a frame goes through them, and the topic each is read from.
FULL_STAGES = (("triangulate", "triangulate/keypoints"), ("outliers", "outliers/keypoints"),
               ("scaler", "scaler/keypoints"), ("lengths", "lengths/keypoints"), ("spline", "spline/keypoints"),
               ("ik", "ik/body"), ("limits", "limits/body"))
SEED_STAGES = (("triangulate", "triangulate/effectors"), ("outliers", "outliers/effectors"),
               ("scaler", "scaler/effectors"), ("lengths", "lengths/effectors"), ("spline", "spline/effectors"))
# The stages after the scaler's turn: their points are turned back by its heading.
TURNED = {"scaler", "lengths", "spline", "ik", "limits"}
ANGLES = ("knee flexion", "elbow flexion", "hip flexion", "hip abduction", "shoulder elevation",
          "trunk lean", "trunk twist")
# Targets (issue #25)
TARGET_MEDIAN_MM, TARGET_P95_MM = 30.0, 90.0
TARGET_FLEXION_DEG, TARGET_TRUNK_DEG, TARGET_BONE, TARGET_COVERAGE = 5.0, 3.0, 0.03, 0.98
# Targets of 3 and 4 cameras (issue #26): all four cameras every joint's median / p95 after the offset,
# every angle's RMSE; three and four cameras better than the best of their pairs at every joint.
SETS_SECTION = "Against the truth: 3 and 4 cameras through the graph (issue #26)"
TARGET_SET_MEDIAN_MM, TARGET_SET_P95_MM, TARGET_SET_ANGLE_DEG = 20.0, 60.0, 4.0
_I = {n: k for k, n in enumerate(POINTS)}


# ---- the truth ----------------------------------------------------------------------------------
def load_truth(clip_dir: Path, points=POINTS) -> np.ndarray:
    """(T, P, 3) the truth's `points` (truth.csv: Head = the ears' midpoint, hands = wrists, feet = ankles)."""
    with open(clip_dir / "truth.csv") as f:
        header = f.readline().strip().split(",")
    data = np.loadtxt(clip_dir / "truth.csv", delimiter=",", skiprows=1, ndmin=2)
    col = {n: i for i, n in enumerate(header)}
    return np.stack([data[:, [col[p + a] for a in "XYZ"]] for p in points], axis=1)


def body_frames(truth: np.ndarray) -> np.ndarray:
    """(T, 3, 3) the body's own frame per frame (columns: left, up, forward) from the truth's hips
    (points in POINTS order, any more after them)."""
    x = truth[:, _I["LeftHip"]] - truth[:, _I["RightHip"]]
    x[:, 1] = 0.0
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.broadcast_to([0.0, 1.0, 0.0], x.shape)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def azimuth_apart_deg(group, a: int, b: int) -> float:
    """How far apart cameras a and b stand around the vertical axis through the origin (degrees, 0-180):
    the ring's placement (render/README.md), whatever the person does inside it."""
    az = [np.degrees(np.arctan2(c[0], c[2])) for c in group.centres()[[a, b]]]
    return float(abs((az[0] - az[1] + 180.0) % 360.0 - 180.0))


def camera_pairs(group) -> list[dict]:
    """Every pair of the group's cameras, with how far apart they stand and whether the targets hold on it."""
    out = []
    for a, b in itertools.combinations(range(len(group)), 2):
        apart = azimuth_apart_deg(group, a, b)
        out.append({"pair": (group.names[a], group.names[b]), "apart_deg": apart,
                    "scored": APART_RANGE[0] <= apart <= APART_RANGE[1]})
    return out


def camera_sets(group, size: int) -> list[dict]:
    """Every set of `size` of the group's cameras (issue #26; 2: `camera_pairs`), with the pairs inside it."""
    if size == 2:
        return camera_pairs(group)
    if not 2 <= size <= len(group):
        raise ValueError(f"--cameras {size}: the clip has {len(group)} cameras (give 2..{len(group)})")
    return [{"pair": tuple(group.names[k] for k in ks), "apart_deg": None, "scored": True,
             "pairs": [list(q) for q in itertools.combinations((group.names[k] for k in ks), 2)]}
            for ks in itertools.combinations(range(len(group)), size)]


# ---- scores -------------------------------------------------------------------------------------
def distances_mm(points: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(T, P) distances mm, NaN where the run has no point."""
    return np.linalg.norm(points - truth, axis=-1) * 1000.0


def per_point_offsets(points: np.ndarray, truth: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """`points` less one constant offset per point in the body's frame (the mean over the take)."""
    local = np.einsum("tji,tpj->tpi", frames, points - truth)        # R^T (p - g)
    offset = np.nanmean(np.where(np.isfinite(local), local, np.nan), axis=0)
    offset = np.where(np.isfinite(offset), offset, 0.0)
    return points - np.einsum("tij,pj->tpi", frames, offset)


def point_scores(points: np.ndarray, truth: np.ndarray, frames: np.ndarray) -> dict:
    """{point: {median, p95, median_offset, p95_offset, given}} (mm; given = share of frames with a value)."""
    raw = distances_mm(points, truth)
    fixed = distances_mm(per_point_offsets(points, truth, frames), truth)
    out = {}
    for k, name in enumerate(POINTS[:points.shape[1]]):
        d, e = raw[:, k], fixed[:, k]
        ok = np.isfinite(d)
        out[name] = {"median": _stat(d, 50), "p95": _stat(d, 95), "median_offset": _stat(e, 50),
                     "p95_offset": _stat(e, 95), "given": float(ok.mean())}
    return out


# The twelve joints the peer's figures pool (issue #25: Pose2Sim's triangulation and filter on the same
# keypoints): every point but the head.
PEER_JOINTS = POINTS[1:]


def pooled_scores(points: np.ndarray, truth: np.ndarray, frames: np.ndarray) -> dict:
    """{median, p95, median_offset, p95_offset}: mm over every frame of PEER_JOINTS pooled together."""
    k = [POINTS.index(p) for p in PEER_JOINTS if POINTS.index(p) < points.shape[1]]
    raw = distances_mm(points[:, k], truth[:, k])
    fixed = distances_mm(per_point_offsets(points, truth, frames), truth)[:, k]
    return {"median": _stat(raw, 50), "p95": _stat(raw, 95), "median_offset": _stat(fixed, 50),
            "p95_offset": _stat(fixed, 95)}


def _stat(d: np.ndarray, q: float):
    d = d[np.isfinite(d)]
    return float(np.percentile(d, q)) if len(d) else None


def _angle(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1)
    return np.degrees(np.arccos(np.clip(np.einsum("...i,...i", u, v) / n, -1.0, 1.0)))


def joint_angles(p: np.ndarray) -> dict:
    """{angle: (T, 2) left and right (trunk: (T, 1))} degrees, of points (T, 13, 3) in POINTS order.

    One definition for the run's points and the truth's: knee flexion = the angle between thigh and
    shin, elbow flexion = upper arm and forearm; hip flexion / abduction = the thigh in the pelvis's
    frame (X the hips' line made horizontal, Y up, Z forward): forward of straight down in the
    sagittal plane, outward of straight down in the frontal plane; shoulder elevation = the upper arm
    against the trunk's downward axis; trunk lean = the trunk (mid-hip to mid-shoulder) from
    vertical; twist = the shoulders' line against the hips' about vertical, signed."""
    g = {n: p[:, k] for k, n in enumerate(POINTS)}
    mid_hip = (g["LeftHip"] + g["RightHip"]) / 2
    mid_sh = (g["LeftShoulder"] + g["RightShoulder"]) / 2
    trunk = mid_sh - mid_hip
    x = g["LeftHip"] - g["RightHip"]
    x = x * np.array([1.0, 0.0, 1.0])
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.broadcast_to([0.0, 1.0, 0.0], x.shape)
    z = np.cross(x, y)
    out = {a: [] for a in ANGLES[:5]}
    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        hip, knee, ankle = g[side + "Hip"], g[side + "Knee"], g[side + "Foot"]
        sh, el, wr = g[side + "Shoulder"], g[side + "Elbow"], g[side + "Hand"]
        thigh = knee - hip
        out["knee flexion"].append(_angle(thigh, ankle - knee))
        out["elbow flexion"].append(_angle(el - sh, wr - el))
        down = -np.einsum("ti,ti->t", thigh, y)
        out["hip flexion"].append(np.degrees(np.arctan2(np.einsum("ti,ti->t", thigh, z), down)))
        out["hip abduction"].append(np.degrees(np.arctan2(sign * np.einsum("ti,ti->t", thigh, x), down)))
        out["shoulder elevation"].append(_angle(el - sh, -trunk))
    angles = {k: np.stack(v, axis=1) for k, v in out.items()}
    angles["trunk lean"] = _angle(trunk, y)[:, None]
    sl, hl = g["LeftShoulder"] - g["RightShoulder"], g["LeftHip"] - g["RightHip"]
    twist = np.arctan2(sl[:, 2], sl[:, 0]) - np.arctan2(hl[:, 2], hl[:, 0])
    angles["trunk twist"] = np.degrees((twist + np.pi) % (2 * np.pi) - np.pi)[:, None]
    return angles


def angle_rmse(points: np.ndarray, truth: np.ndarray) -> dict:
    """{angle: RMSE degrees} over the frames where both have the angle."""
    a, b = joint_angles(points), joint_angles(truth)
    out = {}
    for k in ANGLES:
        d = a[k] - b[k]
        d = d[np.isfinite(d)]
        out[k] = float(np.sqrt(np.mean(d * d))) if len(d) else None
    return out


def truth_bones(truth: np.ndarray) -> dict:
    """{bone: the truth's median length m} of motion.body.lengths.BONES."""
    return {name: float(np.median(np.linalg.norm(truth[:, _I[a]] - truth[:, _I[b]], axis=-1)))
            for name, a, b, _ in BONES}


def bone_errors(summary: dict, truth: np.ndarray) -> dict:
    """{bone: (run - truth) / truth} of the run's full body (summary.json), {} when it has none."""
    fb = summary.get("full_body")
    if not isinstance(fb, dict):
        return {}
    mine = bone_lengths_of_body(FullBody.from_dict(fb, "summary.json full_body"))
    ref = truth_bones(truth)
    return {k: (mine[k] - ref[k]) / ref[k] for k in ref}


# ---- one run ------------------------------------------------------------------------------------
def _blocks(log: Path, topics) -> dict:
    """{topic: [message, ...]} of the log, end-of-stream markers left out."""
    from bus.record import read_log
    from msgs import EndOfStream

    out: dict = {t: [] for t in topics}
    for m in read_log(str(log), set(topics)):
        if not isinstance(m.msg, EndOfStream):
            out[m.topic].append(m.msg)
    return out


def logged_keypoints(log: Path, topic: str):
    """(names, stamps (T,), positions (T, K, 3) NaN where not valid, valid (T, K), the run's FullBody)
    of a logged run's keypoints topic (e.g. lengths/keypoints, spline/keypoints) and its ik/body's body:
    what a bench feeds the later stages again."""
    from motion.body.full import FullBody

    b = _blocks(log, [topic, "ik/body"])
    msgs = b[topic]
    t = np.concatenate([m.stamps for m in msgs])
    pos = np.concatenate([m.positions for m in msgs]).astype(float)
    valid = np.concatenate([m.valid for m in msgs]).astype(bool) & np.isfinite(pos).all(-1)
    pos[~valid] = np.nan
    return list(msgs[0].names), t, pos, valid, FullBody.from_dict(json.loads(b["ik/body"][0].body)["full_body"])


def _rows(stamps, frames: int) -> tuple[np.ndarray, np.ndarray]:
    rows = np.rint(np.asarray(stamps) * FPS).astype(int)
    return rows, (rows >= 0) & (rows < frames)


def stage_points(msgs, frames: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """((T, n, 3) POINTS[:n] of a KeypointFrame or EffectorFrame topic, NaN where invalid; (T, n) flags ok)."""
    pts, ok = np.full((frames, n, 3), np.nan), np.zeros((frames, n), bool)
    for m in msgs:
        names = list(getattr(m, "names", None) or EFFECTORS)
        rows, inside = _rows(m.stamps, frames)
        for k, name in enumerate(POINTS[:n]):
            if name not in names:
                continue
            j = names.index(name)
            valid = np.asarray(m.valid)[:, j]
            pts[rows[inside], k] = np.where(valid[inside, None], np.asarray(m.positions)[inside, j], np.nan)
            # given from seen keypoints: valid and ok, or pulled onto the reach sphere (CLAMPED, valid)
            ok[rows[inside], k] = np.isin(np.asarray(m.flags)[:, j], (Flag.OK, Flag.CLAMPED))[inside] & valid[inside]
    return pts, ok


def body_points(msgs, frames: int) -> np.ndarray:
    """(T, 13, 3) POINTS of a BodyPoseFrame topic by forward kinematics (full_body_fk), NaN where invalid."""
    pts = np.full((frames, len(POINTS), 3), np.nan)
    for m in msgs:
        body = json.loads(m.body).get("full_body") if m.body else None
        if not body:
            continue
        X = full_body_fk(np.asarray(m.root_position), np.asarray(m.rotations), FullBody.from_dict(body, "body"))
        rows, inside = _rows(m.stamps, frames)
        valid = np.asarray(m.valid)
        for j, joint in enumerate(HUMANOID_JOINTS):
            if joint in JOINT_KEYPOINTS:
                k = _I[JOINT_KEYPOINTS[joint]]
                pts[rows[inside], k] = np.where(valid[inside, j, None], X[inside, j], np.nan)
    return pts


def detector_views(msgs_by_side, frames: int) -> tuple[np.ndarray, np.ndarray]:
    """((V, T, 13, 2) px, (V, T, 13) confidence) of the cameras' CameraKeypoints topics (NaN missing)."""
    V = len(msgs_by_side)
    px, conf = np.full((V, frames, 13, 2), np.nan), np.zeros((V, frames, 13))
    for v, msgs in enumerate(msgs_by_side):
        for m in msgs:
            rows, inside = _rows(m.stamps, frames)
            lp, lc = limb_points(np.asarray(m.effectors_px), np.asarray(m.effectors_conf),
                                 np.asarray(m.keypoints_px), np.asarray(m.keypoints_conf))
            px[v, rows[inside]] = lp[inside]
            conf[v, rows[inside]] = lc[inside]
    return px, conf


DETECTION_TOPICS = ("pose_left/keypoints", "pose_right/keypoints")


def detection_topics(cameras) -> tuple[str, ...]:
    """The detectors' topics of a run on `cameras`: a pair as capture.left/right, more as capture.videos
    (one detector per camera, named after its video)."""
    return DETECTION_TOPICS if len(cameras) == 2 else tuple(f"pose_{c}/keypoints" for c in cameras)


def _graph_sets(clip_dir: Path, pair, out: Path, sets=(), calibration: Path | None = None) -> list[str]:
    calib = calibration or clip_dir / "calib.yaml"
    if len(pair) == 2:
        capture = [f"capture.left={clip_dir / 'videos' / (pair[0] + '.mp4')}",
                   f"capture.right={clip_dir / 'videos' / (pair[1] + '.mp4')}"]
    else:
        capture = [f"capture.videos=[{', '.join(str(clip_dir / 'videos' / (c + '.mp4')) for c in pair)}]"]
    return [*capture, f"triangulate.calibration={calib}", f"triangulate.cameras=[{', '.join(pair)}]",
            f"renderer.out_dir={out}", "renderer.video=false", *sets]


def _stage_topics(graph: str, cameras=("left", "right")) -> list[str]:
    return [*detection_topics(cameras), "triangulate/detections"] + [t for _, t in (FULL_STAGES if graph == "video" else SEED_STAGES)]


def run_pair(clip_dir: Path, pair, graph: str, work: Path, sets=(), timeout_s: float = 900.0) -> dict:
    """One graph on one pair (or more cameras) of one clip as a user runs it, every stage scored against the truth."""
    tag = f"{clip_dir.name}_{'_'.join(pair)}_{graph}"
    out, log = work / tag, work / f"{tag}.mcap"
    res = launch_graph(ROOT / "graphs" / GRAPHS[graph], _graph_sets(clip_dir, pair, out, sets),
                       ["--record", str(log), "--topics", ",".join(_stage_topics(graph, pair))], timeout_s=timeout_s)
    if res.returncode not in (0, 3):
        raise RuntimeError(f"{tag}: launch.py exited {res.returncode}:\n{res.stderr[-3000:]}")
    return score_run(clip_dir, pair, graph, out, log, res.returncode, res.wall_s)


def preview_topics(cameras) -> tuple[str, ...]:
    """The capture's previews of a run on `cameras` (the renderer's camera images): a pair's
    capture/preview_left and _right, more cameras' capture/preview_{camera}."""
    from bench.faults import PREVIEWS

    return PREVIEWS if len(cameras) == 2 else tuple(f"capture/preview_{c}" for c in cameras)


def detections_of(run_log: Path, out: Path, topics=DETECTION_TOPICS, previews=None) -> Path:
    """The detectors' messages of a run's log (`topics`, their ends), and the end of the
    capture's previews (`previews`, default a pair's: the renderer waits for them), for `run_stages`."""
    from bus.record import McapLog, read_log
    from msgs import EndOfStream

    w = McapLog(str(out))
    last_ns = 0
    try:
        for lm in read_log(str(run_log), set(topics)):
            w.write(lm.topic, lm.msg, lm.log_time_ns)
            last_ns = max(last_ns, lm.log_time_ns)
        for topic in previews or preview_topics(("left", "right")):
            w.write(topic, EndOfStream(last_seq=-1, reason="done"), last_ns + 1)
    finally:
        w.close()
    return out


def run_stages(clip_dir: Path, pair, graph: str, detections: Path, work: Path, sets=(), timeout_s: float = 600.0,
               name: str = "stages", calibration: Path | None = None, world=None) -> dict:
    """The graph's stages from triangulate on fed a run's logged detections (`detections_of`; launch.py
    --only, python -m tools.bag play at the logged timing), scored as `run_pair`: settings explored
    without running the detector again (untouched, the same files as the whole graph's run).
    `calibration`: another calibration than the clip's true one; `world`: score_run's."""
    out, log, status = replay_stages(clip_dir, pair, graph, detections, work, sets, timeout_s, name, calibration)
    return score_run(clip_dir, pair, graph, out, log, status, float("nan"), detections, world)


def replay_stages(clip_dir: Path, pair, graph: str, detections: Path, work: Path, sets=(), timeout_s: float = 600.0,
                  name: str = "stages", calibration: Path | None = None) -> tuple[Path, Path, int]:
    """`run_stages`' run alone: (the output folder, the stages' log, launch.py's exit status)."""
    import os
    import subprocess

    from bus.harness import GraphProcess

    tag = f"{clip_dir.name}_{'_'.join(pair)}_{graph}_{name}"
    out, log, home = work / tag, work / f"{tag}.mcap", work / f"{tag}_home"
    only = ["triangulate", "outliers", "scaler", "lengths", "spline", "ik", "limits", "renderer"]
    topics = [t for t in _stage_topics(graph, pair) if t not in detection_topics(pair)]
    args = [a for s in _graph_sets(clip_dir, pair, out, sets, calibration) for a in ("--set", s)]
    with GraphProcess(ROOT / "graphs" / GRAPHS[graph], *args, "--only", ",".join(only), "--record", str(log),
                      "--topics", ",".join(topics), home=home) as g:
        g.wait_announced()
        play = subprocess.run([sys.executable, "-m", "tools.bag", "play", str(detections), "--speed", "1"],
                              cwd=ROOT, capture_output=True, text=True, timeout=timeout_s,
                              env=dict(os.environ, MOCAP_HOME=str(home)))
        if play.returncode != 0:
            raise RuntimeError(f"{tag}: tools.bag play exited {play.returncode}: {play.stderr[-2000:]}")
        status = g.wait(timeout_s)
        if status not in (0, 3):
            raise RuntimeError(f"{tag}: launch.py exited {status}:\n{g.output()[-3000:]}")
    return out, log, status


def score_run(clip_dir: Path, pair, graph: str, out: Path, log: Path, status: int, seconds: float,
              detections: Path | None = None, world=None) -> dict:
    """A run's files and logged topics scored against the truth (the module's docstring). `world`:
    for a run whose calibration has a world of its own (calibrated from the person), a function
    `world(stage_points: {stage: (T, n, 3)}) -> (T, n, 3) -> (T, n, 3)` that is given every stage's
    points in the run's world and returns the map into the truth's (bench/no_equipment_graph.py)."""
    truth = load_truth(clip_dir)
    frames = len(truth)
    full = graph == "video"
    stages = FULL_STAGES if full else SEED_STAGES
    summary = json.loads((out / "summary.json").read_text())
    blocks = _blocks(log, [t for _, t in stages])
    blocks.update(_blocks(detections or log, detection_topics(pair)))
    group = load_camera_group(clip_dir / "calib.yaml", list(pair))
    frames_xyz = body_frames(truth)
    turn_back = rotation_about_y(summary.get("heading_deg") or 0.0)
    scale = summary.get("scale") or 1.0
    n = 13 if full else 5

    # The detector: each view's keypoints against the projected truth; the plain DLT of both.
    px, conf = detector_views([blocks[t] for t in detection_topics(pair)], frames)
    truth_px = group.project(truth)
    err_px = np.linalg.norm(px - truth_px, axis=-1)
    detector = {pair[v]: {"median_px": _stat(err_px[v], 50), "p95_px": _stat(err_px[v], 95),
                          "seen": float(np.isfinite(err_px[v]).mean())} for v in range(len(pair))}
    dlt = group.triangulate(px, None, max_reprojection_px=np.inf)
    dlt_points = np.where(dlt.valid[..., None], dlt.points, np.nan)

    budget = {"plain DLT": point_scores(dlt_points[:, :n], truth[:, :n], frames_xyz)}
    given_ok, stage_pts = {}, {}
    for name, topic in stages:
        if topic.endswith("/body"):
            pts = body_points(blocks[topic], frames)
        else:
            pts, ok = stage_points(blocks[topic], frames, n)
            given_ok[name] = ok
        if name in TURNED:
            pts = (pts / scale) @ turn_back
        stage_pts[name] = pts[:, :n]
    character = run_joints(out, summary, frames, full)[:, :n]
    to_truth = world(stage_pts) if world is not None else (lambda p: p)
    for name, pts in stage_pts.items():
        budget[name] = point_scores(to_truth(pts), truth[:, :n], frames_xyz)
    character = to_truth(character)
    budget["bvh"] = point_scores(character, truth[:, :n], frames_xyz)
    pooled = {"plain DLT": pooled_scores(dlt_points, truth, frames_xyz),
              "bvh": pooled_scores(character, truth[:, :n], frames_xyz)} if full else {}
    # coverage: frames each point is given from seen keypoints (the last keypoint stage's flags say ok)
    ok = given_ok.get("lengths", np.zeros((frames, n), bool))
    coverage = {POINTS[k]: float(ok[:, k].mean()) for k in range(n)}
    both_views = {POINTS[k]: float(np.isfinite(px[:, :, k, 0]).all(0).mean()) for k in range(n)}
    return {"clip": clip_dir.name, "pair": list(pair), "graph": graph, "frames": frames,
            "frames_out": summary.get("frames_out"), "status": status, "seconds": seconds,
            "detector": detector, "budget": budget, "pooled": pooled, "coverage": coverage,
            "detector_both_views": both_views,
            "angles": angle_rmse(character, truth[:, :n]) if full else {},
            "angles_dlt": angle_rmse(dlt_points, truth) if full else {},
            # the angles stage by stage (each over the frames the stage gives): which stage moves an angle
            "angles_stages": {name: angle_rmse(to_truth(pts), truth) for name, pts in stage_pts.items()} if full else {},
            "bones": bone_errors(summary, truth) if full else {}}


# ---- the bench ----------------------------------------------------------------------------------
def bench(render: Path, work: Path, clips=CLIPS, pairs=None, graphs=tuple(GRAPHS), sets=(),
          detections: Path | None = None, sizes=(2,)) -> dict:
    """Every clip, pair and graph scored, and every set of each of `sizes` cameras (2: the pairs; 3, 4:
    capture.videos, issue #26); `pairs` names the pairs or sets to run ("cam1+cam2", "cam1+cam2+cam3").
    With `detections` (a folder of earlier runs' logs, as --work keeps them) the stages alone are fed
    those runs' detections instead of running the graph whole."""
    rows, pair_info, set_info = [], {}, {}
    for clip in clips:
        clip_dir = render / clip
        group = load_camera_group(clip_dir / "calib.yaml")
        pair_info[clip] = camera_pairs(group)
        for size in sizes:
            info = camera_sets(group, size)
            if size != 2:
                set_info.setdefault(clip, []).extend(info)
            for p in info:
                cams = p["pair"]
                name = "+".join(cams)
                if pairs and name not in pairs:
                    continue
                for graph in graphs:
                    tag = f"{clip}_{'_'.join(cams)}_{graph}"
                    if detections is not None:
                        det = detections_of(detections / f"{tag}.mcap", work / f"{tag}_detections.mcap",
                                            detection_topics(cams), preview_topics(cams))
                        row = run_stages(clip_dir, cams, graph, det, work, sets)
                    else:
                        row = run_pair(clip_dir, cams, graph, work, sets)
                    row.update(apart_deg=p["apart_deg"], scored=p["scored"])
                    rows.append(row)
                    print(f"{clip} {name} {graph}: {_brief(row)}", file=sys.stderr, flush=True)
    out = {"rows": rows, "pairs": pair_info}
    if set_info:
        out["sets"] = set_info
    return out


def rescore(render: Path, work: Path, earlier: dict | None = None) -> dict:
    """The runs kept in `work` (run_pair's, by tag) scored again; `earlier`'s meta and timings kept."""
    rows, pair_info = [], {}
    old = {(x["clip"], tuple(x["pair"]), x["graph"]): x for x in (earlier or {}).get("rows", [])}
    for clip in CLIPS:
        clip_dir = render / clip
        info = camera_pairs(load_camera_group(clip_dir / "calib.yaml"))
        pair_info[clip] = info
        for p in info:
            for graph in GRAPHS:
                tag = f"{clip}_{p['pair'][0]}_{p['pair'][1]}_{graph}"
                if not (work / tag / "summary.json").exists():
                    continue
                was = old.get((clip, tuple(p["pair"]), graph), {})
                row = score_run(clip_dir, p["pair"], graph, work / tag, work / f"{tag}.mcap", was.get("status", 0),
                                was.get("seconds", float("nan")))
                row.update(apart_deg=p["apart_deg"], scored=p["scored"])
                rows.append(row)
    return {"rows": rows, "pairs": pair_info, "meta": (earlier or {}).get("meta") or
            {"when": "rescored", "machine": results.machine(), "seconds": float("nan")}}


def _brief(row: dict) -> str:
    f = _row_figures(row)
    return (f"worst median {f['worst median']:.0f} mm, worst p95 {f['worst p95']:.0f} mm (offset), "
            f"coverage min {f['least coverage']:.0%}")


def _f(x, digits=0, pct=False) -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "–"
    return f"{x * 100:+.{digits}f} %" if pct else f"{x:.{digits}f}"



def _pooled(budget, stage, names=POINTS) -> str:
    """A stage's mean of the points' medians / its largest p95 (mm) over `names`, as the tables write it."""
    med = [budget[stage][p]["median"] for p in names if budget[stage][p]["median"] is not None]
    p95 = [budget[stage][p]["p95"] for p in names if budget[stage][p]["p95"] is not None]
    return f"{_f(float(np.mean(med)) if med else None)} / {_f(max(p95) if p95 else None)}"


def _worse_than_dlt(budget) -> list:
    """The points whose character (BVH) is farther from the truth than the plain DLT's, median or p95."""
    b, d = budget["bvh"], budget["plain DLT"]
    return [p for p in POINTS if b[p]["median"] is None or d[p]["median"] is None
            or b[p]["median"] > d[p]["median"] or b[p]["p95"] > d[p]["p95"]]


def _angles_bones_cells(x) -> str:
    """A row's angle cells (the plain DLT's in brackets), its worst bone and how many are within TARGET_BONE."""
    worst = max(x["bones"].items(), key=lambda kv: abs(kv[1])) if x["bones"] else None
    inside = sum(abs(v) <= TARGET_BONE for v in x["bones"].values())
    return (" | ".join(f"{_f(x['angles'][a], 1)} ({_f(x['angles_dlt'][a], 1)})" for a in ANGLES)
            + f" | {worst[0] + ' ' + _f(worst[1], 1, pct=True) if worst else '–'} | {inside} of {len(x['bones'])} |")


def targets(row: dict) -> dict:
    """Which of issue #25's targets one full-body row meets (True / False), by target."""
    b, dlt = row["budget"]["bvh"], row["budget"]["plain DLT"]
    out = {
        "median": all(v["median_offset"] is not None and v["median_offset"] <= TARGET_MEDIAN_MM for v in b.values()),
        "p95": all(v["p95_offset"] is not None and v["p95_offset"] <= TARGET_P95_MM for v in b.values()),
        "flexion": all((row["angles"].get(k) or 1e9) <= TARGET_FLEXION_DEG
                       for k in ("knee flexion", "elbow flexion", "hip flexion")),
        "trunk": all((row["angles"].get(k) or 1e9) <= TARGET_TRUNK_DEG for k in ("trunk lean", "trunk twist")),
        "bones": bool(row["bones"]) and all(abs(v) <= TARGET_BONE for v in row["bones"].values()),
        "vs DLT": all(b[k]["median"] is not None and dlt[k]["median"] is not None
                      and b[k]["median"] <= dlt[k]["median"] + 1e-9 and b[k]["p95"] <= dlt[k]["p95"] + 1e-9
                      for k in b),
        "coverage": all(row["coverage"][k] >= TARGET_COVERAGE for k in row["coverage"]
                        if row["detector_both_views"][k] >= TARGET_COVERAGE),
    }
    return out


# ---- 3 and 4 cameras against their pairs ---------------------------------------------------------
def pair_rows(rows) -> dict:
    """{(clip, graph, frozenset(pair)): row} of the rows of two cameras."""
    return {(x["clip"], x["graph"], frozenset(x["pair"])): x for x in rows if len(x["pair"]) == 2}


def versus_pairs(row: dict, pairs: dict) -> dict | None:
    """One row of 3 or more cameras against the best of its pairs (`pair_rows`), per point of the
    character (the BVH, after the per-point offset): {point: {median, p95, best_median, best_median_pair,
    best_p95, best_p95_pair, better}}; `better`: both the median and the p95 below the best pair's (each
    best taken over the pairs separately); None when none of its pairs was scored. "pairs_missing": the
    pairs not found."""
    cams = row["pair"]
    mine, missing = [], []
    for q in itertools.combinations(cams, 2):
        x = pairs.get((row["clip"], row["graph"], frozenset(q)))
        (mine if x is not None else missing).append((q, x))
    if not mine:
        return None
    out = {}
    for point, v in row["budget"]["bvh"].items():
        best = {}
        for stat in ("median", "p95"):
            cands = [(x["budget"]["bvh"][point][stat + "_offset"], "+".join(q)) for q, x in mine
                     if x["budget"]["bvh"][point][stat + "_offset"] is not None]
            best[stat] = min(cands) if cands else (None, None)
        m, p95 = v["median_offset"], v["p95_offset"]
        better = (m is not None and p95 is not None
                  and (best["median"][0] is None or m < best["median"][0])
                  and (best["p95"][0] is None or p95 < best["p95"][0]))
        out[point] = {"median": m, "p95": p95, "best_median": best["median"][0], "best_median_pair": best["median"][1],
                      "best_p95": best["p95"][0], "best_p95_pair": best["p95"][1], "better": bool(better)}
    return {"points": out, "pairs_missing": ["+".join(q) for q, _ in missing]}


def set_targets(row: dict, versus: dict | None) -> dict:
    """Which of issue #26's targets one full-body row of 3 or 4 cameras meets (True / False), by target."""
    b = row["budget"]["bvh"]
    return {
        "median": all(v["median_offset"] is not None and v["median_offset"] <= TARGET_SET_MEDIAN_MM for v in b.values()),
        "p95": all(v["p95_offset"] is not None and v["p95_offset"] <= TARGET_SET_P95_MM for v in b.values()),
        "angles": bool(row["angles"]) and all(v is not None and v <= TARGET_SET_ANGLE_DEG for v in row["angles"].values()),
        "vs best pair": versus is not None and not versus["pairs_missing"]
                        and all(v["better"] for v in versus["points"].values()),
    }


def _why_missed(row: dict, versus: dict | None, key: str) -> str:
    """` (the joints or angles that miss a set's target)`, for the targets table."""
    b = row["budget"]["bvh"]
    if key in ("median", "p95"):
        limit = TARGET_SET_MEDIAN_MM if key == "median" else TARGET_SET_P95_MM
        bad = [f"{p} {_f(v[key + '_offset'])}" for p, v in b.items() if v[key + "_offset"] is None or v[key + "_offset"] > limit]
    elif key == "angles":
        bad = [f"{a} {_f(v, 1)}" for a, v in row["angles"].items() if v is None or v > TARGET_SET_ANGLE_DEG]
    elif versus is None:
        return " (no pairs scored)"
    else:
        bad = [p for p, v in versus["points"].items() if not v["better"]] + \
              [f"pair {q} missing" for q in versus["pairs_missing"]]
    return f" ({', '.join(bad)})" if bad else ""


def format_sets_section(r: dict, meta: dict, pairs_from: dict | None = None, pairs_note: str = "") -> str:
    """The section of the rows of 3 and more cameras: the pairs' tables, and each set against the best
    of its pairs (the pairs' rows of `r`, or of `pairs_from`: another run's scores)."""
    sets = [x for x in r["rows"] if x["graph"] == "video" and len(x["pair"]) > 2]
    pairs = pair_rows((pairs_from or r)["rows"])
    versus = {id(x): versus_pairs(x, pairs) for x in sets}

    def name(x):
        return "+".join(x["pair"])
    L = [f"## {SETS_SECTION}", "",
         f"`{meta.get('command') or 'python bench/truth.py --cameras 3,4 --graphs video --write'}`, {meta['when']}; "
         f"{meta['machine']}{'; ' + meta['load'] if meta.get('load') else ''}; {meta['seconds']:.0f} s. "
         "graphs/video.yaml as a user runs it on 3 and 4 cameras "
         "(`capture.videos=[...]`, "
         + ("the logged detections of an earlier run fed to the stages, MediaPipe not run again"
            if "--detections" in (meta.get("command") or "") else "a pose_detector process per camera, MediaPipe live")
         + ", the true calibration, "
         "`triangulate.cameras` naming the set) on every set of 3 and all 4 cameras of the rendered clips, scored "
         f"as the pairs (bench/truth.py's docstring). Settings were chosen on the **{TUNING_CLIP}** (with pairs); "
         f"the dance is held out. The best pair: {pairs_note or 'the pairs of the same run'}.", "",
         "### The character's joints (motion.bvh), mm: median / p95 after the per-point offset (raw median)", "",
         "| clip | cameras | " + " | ".join(POINTS) + " |", "|---|---|" + "---:|" * len(POINTS)]
    for x in sets:
        b = x["budget"]["bvh"]
        L.append(f"| {x['clip']} | {name(x)} | " + " | ".join(
            f"{_f(b[p]['median_offset'])} / {_f(b[p]['p95_offset'])} ({_f(b[p]['median'])})" for p in POINTS) + " |")
    L += ["", "### Against the best of its pairs at each joint: median / p95 after the offset, the set's (the best pair's)",
          "", "| clip | cameras | " + " | ".join(POINTS) + " | joints better (median and p95) |",
          "|---|---|" + "---:|" * len(POINTS) + "---|"]
    for x in sets:
        vs = versus[id(x)]
        if vs is None:
            L.append(f"| {x['clip']} | {name(x)} | " + " | ".join("–" for _ in POINTS) + " | no pairs scored |")
            continue
        pts = vs["points"]
        cells = [f"{'' if pts[p]['better'] else '**'}{_f(pts[p]['median'])} / {_f(pts[p]['p95'])} "
                 f"({_f(pts[p]['best_median'])} / {_f(pts[p]['best_p95'])}){'' if pts[p]['better'] else '**'}"
                 for p in POINTS]
        worse = [p for p in POINTS if not pts[p]["better"]]
        L.append(f"| {x['clip']} | {name(x)} | " + " | ".join(cells) + f" | {len(POINTS) - len(worse)} of {len(POINTS)}"
                 + (f"; pairs missing: {', '.join(vs['pairs_missing'])}" if vs["pairs_missing"] else "") + " |")
    L += ["", "Bold: not better than the best pair (the median or the p95 not below the best of its pairs', each "
          "best over the set's pairs, the facing ones included)."]
    L += ["", "### Pooled, coverage, the detector", "",
          "| clip | cameras | plain DLT | triangulate | lengths | spline | BVH | twelve joints pooled, raw; after the offsets "
          "(plain DLT's) | points worse than the DLT | coverage min | detector px per camera |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for x in sets:
        bud = x["budget"]
        worse = _worse_than_dlt(bud)
        pc, pd = x.get("pooled", {}).get("bvh") or {}, x.get("pooled", {}).get("plain DLT") or {}
        L.append(f"| {x['clip']} | {name(x)} | " + " | ".join(_pooled(bud, st) for st in ("plain DLT", "triangulate", "lengths",
                                                                                       "spline", "bvh"))
                 + f" | {_f(pc.get('median'))} / {_f(pc.get('p95'))}; {_f(pc.get('median_offset'))} / "
                 f"{_f(pc.get('p95_offset'))} ({_f(pd.get('median'))} / {_f(pd.get('p95'))}; {_f(pd.get('median_offset'))} / "
                 f"{_f(pd.get('p95_offset'))}) | {', '.join(worse) or 'none'} | {min(x['coverage'].values()):.0%} | "
                 + ", ".join(_f(x["detector"][c]["median_px"], 1) for c in x["pair"]) + " |")
    L += ["", "Pooled (stages): the mean of the 13 points' medians / the largest p95, raw. The peer (issue #26): "
          "Pose2Sim 0.10 on the walk's four cameras, 21 / 56 mm pooled over the twelve joints, elbow flexion 6.0°."]
    L += ["", "### Angles (RMSE, degrees) and bones (% of the truth's length)", "",
          "| clip | cameras | " + " | ".join(ANGLES) + " | bones (worst) | bones within 3 % |",
          "|---|---|" + "---:|" * len(ANGLES) + "---|---:|"]
    for x in sets:
        L.append(f"| {x['clip']} | {name(x)} | " + _angles_bones_cells(x))
    L += ["", "In brackets: the same angles of the plain DLT's points."]
    L += ["", "### Targets (issue #26)", "", "| target | on | met on | missed on |", "|---|---|---|---|"]
    four = [x for x in sets if len(x["pair"]) == 4]
    three = [x for x in sets if len(x["pair"]) == 3]
    for key, what, on in (("median", f"every joint's median <= {TARGET_SET_MEDIAN_MM:.0f} mm after the offset", four),
                          ("p95", f"every joint's p95 <= {TARGET_SET_P95_MM:.0f} mm after the offset", four),
                          ("angles", f"every angle's RMSE <= {TARGET_SET_ANGLE_DEG:.0f}°", four),
                          ("vs best pair", "better than the best pair at every joint", four),
                          ("vs best pair", "better than the best pair at every joint", three)):
        if not on:
            continue
        met = [f"{x['clip']} {name(x)}" for x in on if set_targets(x, versus[id(x)])[key]]
        miss = [f"{x['clip']} {name(x)}{_why_missed(x, versus[id(x)], key)}" for x in on
                if not set_targets(x, versus[id(x)])[key]]
        L.append(f"| {what} | {len(on[0]['pair'])} cameras | {len(met)} of {len(on)} | {', '.join(miss) or '–'} |")
    return "\n".join(L) + "\n"


def format_section(r: dict, meta: dict) -> str:
    rows = r["rows"]
    full = [x for x in rows if x["graph"] == "video" and len(x["pair"]) == 2]
    seed = {(x["clip"], tuple(x["pair"])): x for x in rows if x["graph"] == "seed"}
    L = [f"## {SECTION}", "",
         f"`python bench/truth.py --write`, {meta['when']}; {meta['machine']}; {meta['seconds']:.0f} s. "
         "graphs/video.yaml (the whole body) and graphs/video_seed.yaml (the seed's 15-DOF body) as a user runs "
         "them (`launch.py`, a pose_detector process per camera, the true calibration) on every pair of cameras of "
         "the rendered clips in ../shared/data/render (walk: 640x480; dance: 540x960; 120 frames at 30 fps), "
         "every stage's output logged and scored against the exact joints (the method: bench/truth.py's "
         f"docstring). Settings were chosen on the **{TUNING_CLIP}**; the other clip is held out. "
         f"Targets (issue #25) on the pairs {APART_RANGE[0]:.0f}-{APART_RANGE[1]:.0f} degrees apart; the facing "
         "pairs are reported (marked *facing*).", ""]
    # 1. each point, the character (BVH) after the per-point offset, and raw
    L += ["### The character's joints (motion.bvh), mm: median / p95 after the per-point offset (raw median)", "",
          "| clip | pair | apart | " + " | ".join(POINTS) + " |",
          "|---|---|---:|" + "---:|" * len(POINTS)]
    for x in full:
        b = x["budget"]["bvh"]
        cells = [f"{_f(b[p]['median_offset'])} / {_f(b[p]['p95_offset'])} ({_f(b[p]['median'])})" for p in POINTS]
        L.append(f"| {x['clip']} | {'+'.join(x['pair'])}{'' if x['scored'] else ' *facing*'} | "
                 f"{x['apart_deg']:.0f}° | " + " | ".join(cells) + " |")
    # 2. against the plain DLT
    L += ["", "### The character against a plain DLT of the same keypoints, mm: median / p95 (raw), pooled over the "
          "13 points; coverage", "",
          "| clip | pair | plain DLT | triangulate | outliers | lengths | spline | ik | limits | BVH | seed BVH (5 ends) "
          "| points worse than the DLT | coverage min | detector px (left / right) |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for x in full:
        bud = x["budget"]
        s = seed.get((x["clip"], tuple(x["pair"])))

        worse = _worse_than_dlt(bud)
        det = x["detector"]
        L.append(f"| {x['clip']} | {'+'.join(x['pair'])}{'' if x['scored'] else ' *facing*'} | "
                 + " | ".join(_pooled(bud, st) for st in ("plain DLT", "triangulate", "outliers", "lengths", "spline",
                                                         "ik", "limits", "bvh"))
                 + f" | {_pooled(s['budget'], 'bvh', EFFECTORS) if s else '–'} | {', '.join(worse) or 'none'} | "
                 f"{min(x['coverage'].values()):.0%} | {_f(det[x['pair'][0]]['median_px'], 1)} / "
                 f"{_f(det[x['pair'][1]]['median_px'], 1)} |")
    L += ["", "Pooled: the mean of the 13 points' medians / the largest p95. *seed BVH*: graphs/video_seed.yaml's "
          "character, its five end-effectors (its body has no other joints at the truth's points)."]
    # 3. angles and bones
    L += ["", "### Angles (RMSE, degrees) and bones (% of the truth's length)", "",
          "| clip | pair | " + " | ".join(ANGLES) + " | bones (worst) | bones within 3 % |",
          "|---|---|" + "---:|" * len(ANGLES) + "---|---:|"]
    for x in full:
        L.append(f"| {x['clip']} | {'+'.join(x['pair'])}{'' if x['scored'] else ' *facing*'} | " + _angles_bones_cells(x))
    L += ["", "In brackets: the same angles of the plain DLT's points."]
    # 4. targets
    scored = [x for x in full if x["scored"]]
    L += ["", "### Targets on the pairs 60-150 degrees apart", "", "| target | met on | missed on |", "|---|---|---|"]
    for name, what in (("median", f"every joint's median <= {TARGET_MEDIAN_MM:.0f} mm after the offset"),
                       ("p95", f"every joint's p95 <= {TARGET_P95_MM:.0f} mm after the offset"),
                       ("flexion", f"knee, elbow, hip flexion RMSE <= {TARGET_FLEXION_DEG:.0f}°"),
                       ("trunk", f"trunk lean and twist RMSE <= {TARGET_TRUNK_DEG:.0f}°"),
                       ("bones", f"every bone within {TARGET_BONE:.0%}"),
                       ("vs DLT", "every joint no farther than the plain DLT (median and p95)"),
                       ("coverage", f"coverage >= {TARGET_COVERAGE:.0%} where the detector gives both views")):
        met = [f"{x['clip']} {'+'.join(x['pair'])}" for x in scored if targets(x)[name]]
        miss = [f"{x['clip']} {'+'.join(x['pair'])}" for x in scored if not targets(x)[name]]
        L.append(f"| {what} | {len(met)} of {len(scored)} | {', '.join(miss) or '–'} |")
    # 5. the peer's pooling
    L += ["", "### Pooled like the peer: the twelve joints (all but the head), every frame together, mm", "",
          "| clip | pair | character median / p95 | after the offsets | plain DLT median / p95 | after the offsets |",
          "|---|---|---|---|---|---|"]
    for x in full:
        pc, pd = x.get("pooled", {}).get("bvh"), x.get("pooled", {}).get("plain DLT")
        if not pc:
            continue
        L.append(f"| {x['clip']} | {'+'.join(x['pair'])}{'' if x['scored'] else ' *facing*'} | "
                 f"{_f(pc['median'])} / {_f(pc['p95'])} | {_f(pc['median_offset'])} / {_f(pc['p95_offset'])} | "
                 f"{_f(pd['median'])} / {_f(pd['p95'])} | {_f(pd['median_offset'])} / {_f(pd['p95_offset'])} |")
    L += ["", "The peer (issue #25, measured on the walk with the same MediaPipe keypoints and the true cameras): "
          "Pose2Sim 0.10's triangulation and filter over the four pairs 74-104 degrees apart, 31 mm median and "
          "350 mm p95 pooled over the twelve joints (29 / 131 mm on the 90 % of frames it accepts)."]
    return "\n".join(L) + "\n"


# A change worth naming in a comparison: a joint's median moved this much (mm), or its p95 this much.
COMPARE_MEDIAN_MM, COMPARE_P95_MM = 1.0, 5.0


def _row_figures(row: dict) -> dict:
    """The comparison's columns of one scored row (the character's BVH; mm after the offset, degrees)."""
    b = row["budget"]["bvh"]
    med = [v["median_offset"] for v in b.values() if v["median_offset"] is not None]
    p95 = [v["p95_offset"] for v in b.values() if v["p95_offset"] is not None]
    pooled = (row.get("pooled") or {}).get("bvh") or {}
    out = {"mean of medians": float(np.mean(med)) if med else None, "worst median": max(med, default=None),
           "worst p95": max(p95, default=None), "pooled median": pooled.get("median_offset"),
           "pooled p95": pooled.get("p95_offset"), "least coverage": min(row["coverage"].values(), default=None)}
    out.update({k: row["angles"].get(k) for k in ANGLES})
    out["worse than DLT"] = len(_worse_than_dlt(row["budget"]))
    return out


def _moved(a, b, digits: int, pct: bool = False) -> str:
    """`a -> b` in bold where they differ as written, else the one figure."""
    fa, fb = (f"{x * 100:.{digits}f} %" if pct and x is not None else _f(x, digits) for x in (a, b))
    return fa if fa == fb else f"**{fa} → {fb}**"


def format_comparison(base: dict, head: dict) -> str:
    """Two bench runs' scores (this module's --json) side by side, base → head: every row the two share
    (clip, cameras, graph) with the figures that moved in bold, then each joint whose median (after the
    offset) moved by COMPARE_MEDIAN_MM or more or its p95 by COMPARE_P95_MM; the rows only one has said."""
    key = lambda r: (r["clip"], "+".join(r["pair"]), r["graph"])                          # noqa: E731
    old, new = {key(r): r for r in base["rows"]}, {key(r): r for r in head["rows"]}
    cols = ["mean of medians", "worst median", "worst p95", "pooled median", "pooled p95", "least coverage",
            *ANGLES, "worse than DLT"]
    whole = {"worst p95", "pooled median", "pooled p95", "worse than DLT"}     # the rest to one decimal
    L = ["| clip | cameras | graph | " + " | ".join(cols) + " |", "|" + "---|" * (len(cols) + 3)]
    joints = []
    for k in [k for k in new if k in old]:
        a, b = _row_figures(old[k]), _row_figures(new[k])
        L.append(f"| {k[0]} | {k[1]} | {k[2]} | " + " | ".join(
            _moved(a[c], b[c], 0 if c in whole else 1, pct=c == "least coverage") for c in cols) + " |")
        ba, bb = old[k]["budget"]["bvh"], new[k]["budget"]["bvh"]
        for p in bb:
            x, y = ba.get(p, {}), bb[p]
            dm = abs((y["median_offset"] or 0) - (x.get("median_offset") or 0))
            dp = abs((y["p95_offset"] or 0) - (x.get("p95_offset") or 0))
            if (y["median_offset"] is None) != (x.get("median_offset") is None) or dm >= COMPARE_MEDIAN_MM \
                    or dp >= COMPARE_P95_MM:
                joints.append(f"- {k[0]} {k[1]} {p}: {_f(x.get('median_offset'))} / {_f(x.get('p95_offset'))} → "
                              f"{_f(y['median_offset'])} / {_f(y['p95_offset'])} mm")
    only = [f"- only in the base: {' '.join(k)}" for k in old if k not in new]
    only += [f"- only in the head: {' '.join(k)}" for k in new if k not in old]
    L += ["", f"Joints that moved (median / p95 mm after the offset; median by {COMPARE_MEDIAN_MM:g} mm or p95 by "
          f"{COMPARE_P95_MM:g} mm or more):", *(joints or ["- none"]), *([""] + only if only else [])]
    return "\n".join(L) + "\n"


def _scores_file(flag: str, path: Path) -> dict | None:
    """An earlier run's scores (its --json), or None with why said on stderr (a missing or broken file)."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        print(f"bench/truth.py: {flag} {path}: {e}", file=sys.stderr)
        return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--render", type=Path, default=RENDER)
    ap.add_argument("--clips", default=",".join(CLIPS))
    ap.add_argument("--pairs", default="", help="e.g. cam1+cam2,cam3+cam4 (default: every pair); also sets, cam1+cam2+cam3")
    ap.add_argument("--cameras", default="2",
                    help="how many cameras per run: 2 (the pairs), 3,4 (every set of 3 and all 4, through "
                         "capture.videos), 2,3,4 (all of them)")
    ap.add_argument("--graphs", default=",".join(GRAPHS))
    ap.add_argument("--set", action="append", default=[], dest="sets",
                    help="NODE.PARAM=VALUE for every run (exploring a setting; the section is of the graphs as they are)")
    ap.add_argument("--detections", type=Path, default=None,
                    help="a --work folder of an earlier run: feed its logged detections to the stages alone")
    ap.add_argument("--work", type=Path, default=None, help="keep the runs here (default: a temporary folder)")
    ap.add_argument("--json", type=Path, default=None, help="write the scores here")
    ap.add_argument("--rescore", type=Path, default=None,
                    help="score again the runs a --work folder kept (the graphs not run again)")
    ap.add_argument("--from-json", type=Path, default=None, help="format these scores instead of running")
    ap.add_argument("--pairs-json", type=Path, default=None,
                    help="the sets of 3 and 4 cameras against the best of their pairs in these scores "
                         "(default: the pairs' rows of the same run)")
    ap.add_argument("--write", action="store_true", help=f"write the {SECTION!r} section of bench/RESULTS.md")
    ap.add_argument("--against", type=Path, default=None,
                    help="an earlier run's --json: print base (it) -> head (this run, or --from-json) side by side")
    args = ap.parse_args(argv)
    try:
        sizes = tuple(int(c) for c in args.cameras.split(",") if c)
    except ValueError:
        ap.error(f"--cameras {args.cameras!r}: give numbers of cameras, e.g. 3,4")
    if args.from_json:
        r = _scores_file("--from-json", args.from_json)
        if r is None:
            return 2
    elif args.rescore:
        r = rescore(args.render, args.rescore, json.loads(args.json.read_text()) if args.json and args.json.exists() else None)
        if args.json:
            args.json.write_text(json.dumps(r, indent=1))
    else:
        if not (args.render / "walk" / "truth.csv").exists():
            print(f"bench/truth.py: the rendered clips are not at {args.render} (../shared/data/render)", file=sys.stderr)
            return 2
        t0 = datetime.datetime.now()
        with tempfile.TemporaryDirectory() as tmp:
            work = args.work or Path(tmp)
            work.mkdir(parents=True, exist_ok=True)
            r = bench(args.render, work, [c for c in args.clips.split(",") if c],
                      [p for p in args.pairs.split(",") if p] or None, [g for g in args.graphs.split(",") if g], args.sets, args.detections,
                      sizes)
        r["meta"] = {"when": t0.strftime("%Y-%m-%d %H:%M"), "machine": results.machine(),
                     "seconds": (datetime.datetime.now() - t0).total_seconds(),
                     "command": " ".join(["python bench/truth.py", *(sys.argv[1:] if argv is None else argv)])}
        if args.json:
            args.json.write_text(json.dumps(r, indent=1))
    if not r["rows"]:
        print(f"bench/truth.py: nothing scored: no clip, camera set (--cameras {args.cameras}) and graph matched "
              f"--pairs {args.pairs!r}", file=sys.stderr)
        return 2
    if args.against:
        base = _scores_file("--against", args.against)
        if base is None:
            return 2
        print(format_comparison(base, r))
        return 0
    if any(len(x["pair"]) == 2 for x in r["rows"]):
        results.print_and_write(SECTION, format_section(r, r["meta"]), args.write)
    if any(len(x["pair"]) > 2 for x in r["rows"]):
        earlier = json.loads(args.pairs_json.read_text()) if args.pairs_json else None
        note = (f"{args.pairs_json.name}'s pairs ({(earlier.get('meta') or {}).get('when', '?')})" if earlier else "")
        results.print_and_write(SETS_SECTION, format_sets_section(r, r["meta"], earlier, note), args.write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
