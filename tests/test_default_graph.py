"""The whole seed graph end to end (graph.yaml): pixels in, a character animation out.

Runs `python launch.py` on a short generated walk (no outside file needed) and checks what a user
gets: the BVH (read back by the independent parser bvhio: its head, hand and foot joints sit
where effectors.csv says), the CSVs, the video, the plots, the report and the accuracy against
the synthetic truth.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pytest

from motion.body.model import EFFECTORS
from motion.formats.tables import parse_joints_csv, parse_positions_csv
from tests.conftest import ROOT


def launch_default(out, *sets):
    cmd = [sys.executable, "launch.py", "--no-progress",
           "--set", "capture.duration_s=3", "--set", f"capture.calibration_out={out}/calib.yaml",
           "--set", f"triangulate.calibration={out}/calib.yaml", "--set", f"renderer.out_dir={out}"]
    for s in sets:
        cmd += ["--set", s]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    return out, res


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    return launch_default(tmp_path_factory.mktemp("seed"))


@pytest.fixture(scope="module")
def known_actor_run(tmp_path_factory):
    """The same walk with the walker's own body given (the synthetic actor is characters/default.yaml)."""
    body = ROOT / "characters" / "default.yaml"
    sets = [f"scaler.actor={body}"] + [f"{n}.character={body}" for n in ("scaler", "lengths", "ik", "renderer")]
    return launch_default(tmp_path_factory.mktemp("known"), "renderer.video=false", *sets)


# Issue #10's targets for the default run: joint angles pose-matched without the limb-frames
# beside the truth's own elbow/knee side flips (nodes/renderer.py accuracy()).
JOINT_TARGET_DEG, EFFECTOR_TARGET_MM = 4.0, 8.0


def test_default_graph_writes_every_output(default_run):
    out, res = default_run
    for name in ("motion.bvh", "joints.csv", "effectors.csv", "flags.csv", "summary.json", "video.mp4",
                 "effectors.png", "joints.png", "report.html", "calib.yaml"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert f"outputs written to: {out}" in res.stdout.strip().splitlines()[-1]


def test_default_graph_is_accurate_against_the_synthetic_truth(default_run):
    out, _ = default_run
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames_in"] == 90 and summary["frames_out"] == 90
    assert 0.9 < summary["scale"] < 1.1
    acc = summary["accuracy"]
    # The rendered markers are triangulated to a millimetre or two, and the hands pass in front
    # of the hips (not hidden behind them): the character's end-effectors stay within millimetres
    # of the truth in nearly every frame (before: 14 mm, the hands bridged while hidden).
    assert acc["effector_rmse_mm"] <= EFFECTOR_TARGET_MM and acc["effector_coverage"] >= 0.95, acc
    assert acc["knee_frames_straight_where_bent"] == 0, acc
    # The generated walk's truth has no elbow or knee side flip: every limb-frame is compared.
    assert acc["joint_flip_limb_frames"] == 0 and acc["joint_rmse_all_deg"] == acc["joint_rmse_deg"], acc
    t, joints = parse_joints_csv((out / "joints.csv").read_text(), "joints.csv")
    assert np.isfinite(joints).all(axis=1).mean() > 0.95


def test_default_graph_knowing_the_actor_meets_the_angle_target(known_actor_run):
    out, _ = known_actor_run
    summary = json.loads((out / "summary.json").read_text())
    acc = summary["accuracy"]
    assert summary["scale"] == 1.0, summary["scale"]
    assert acc["joint_rmse_deg"] <= JOINT_TARGET_DEG and acc["effector_rmse_mm"] <= EFFECTOR_TARGET_MM, acc
    assert acc["knee_frames_straight_where_bent"] == 0, acc


@pytest.mark.xfail(strict=True, reason="the body estimated from the tracks (character: auto, motion.body.actor) is "
                   "not the walker's: shoulder_half_width -35 %, shin +15 %, thigh -9 %; the angles of a body even "
                   "2 % off each way are 5.6 deg from the truth's (knees 11 deg)")
def test_default_graph_meets_the_angle_target(default_run):
    out, _ = default_run
    acc = json.loads((out / "summary.json").read_text())["accuracy"]
    assert acc["joint_rmse_deg"] <= JOINT_TARGET_DEG, acc


def test_bvh_joints_sit_where_effectors_csv_says(default_run, tmp_path):
    bvhio = pytest.importorskip("bvhio")
    out, _ = default_run
    t, eff, valid, _ = parse_positions_csv((out / "effectors.csv").read_text(), "effectors.csv")
    root = bvhio.readAsHierarchy(str(out / "motion.bvh"))
    frames = bvhio.readAsBvh(str(out / "motion.bvh")).FrameCount
    assert frames == len(t)
    joints = {n: root.filter(n, isEqual=True, caseSensitive=True)[0] for n in EFFECTORS}
    worst = 0.0
    for i in range(frames):
        root.loadPose(i)
        for k, n in enumerate(EFFECTORS):
            if valid[i, k]:
                worst = max(worst, float(np.abs(np.array(joints[n].PositionWorld) - eff[i, k]).max()))
    assert worst < 1e-3, f"BVH joint off effectors.csv by {worst * 1000:.3f} mm"


def test_video_has_a_frame_per_output_frame(default_run):
    out, _ = default_run
    cap = cv2.VideoCapture(str(out / "video.mp4"))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, frame = cap.read()
    cap.release()
    assert ok and n == 90
    assert frame.shape[1] > frame.shape[0]  # skeleton beside the two camera views


def test_blender_imports_the_bvh_with_joints_where_effectors_csv_says(default_run, tmp_path):
    """Blender's own BVH importer at its defaults (Y up, -Z forward, scale 1): no fixing needed."""
    blender = shutil.which("blender")
    if blender is None:
        pytest.skip("Blender is not installed (apt-get install blender); .ci/run installs it")
    out, _ = default_run
    dump = tmp_path / "blender.json"
    res = subprocess.run([blender, "-b", "--factory-startup", "--python", str(ROOT / "tests" / "blender_probe.py"),
                          "--", str(out / "motion.bvh"), str(dump)], capture_output=True, text=True, timeout=300)
    assert dump.exists(), res.stdout[-2000:] + res.stderr[-2000:]
    got = json.loads(dump.read_text())["pos"]
    t, eff, valid, _ = parse_positions_csv((out / "effectors.csv").read_text(), "effectors.csv")
    assert len(got) == len(t)
    worst = 0.0
    for i, frame in enumerate(got):
        for k, name in enumerate(EFFECTORS):
            if valid[i, k]:
                x, y, z = frame[name]                     # Blender is Z up: (x, -z, y) of the BVH's Y-up frame
                worst = max(worst, float(np.abs(np.array([x, z, -y]) - eff[i, k]).max()))
    assert worst < 1e-3, f"Blender puts a joint {worst * 1000:.3f} mm off effectors.csv"


def test_the_projects_own_bvh_reads_back_as_a_source(default_run):
    """motion.formats.bvh finds this project's own joint names (the anatomical family) in motion.bvh, and
    the tracks it reads are effectors.csv's (up to the source's floor and origin shift)."""
    from motion.formats.bvh import clip_effector_tracks, parse_bvh

    out, _ = default_run
    tracks = clip_effector_tracks(parse_bvh((out / "motion.bvh").read_text(), "motion.bvh"))
    assert tracks.joint_names["LeftArm.base"] == "LeftShoulder" and tracks.joint_names["LeftLeg.middle"] == "LeftKnee"
    _, eff, valid, _ = parse_positions_csv((out / "effectors.csv").read_text(), "effectors.csv")
    rows = valid.all(axis=1)[tracks.first_frame:]
    got = (tracks.positions - tracks.positions[:, :1])[rows]
    want = (eff - eff[:, :1])[tracks.first_frame:][rows]
    assert np.abs(got - want).max() < 1e-3
