"""nodes.positions_source on BVHs from other rigs (found by name, `joints` for the rest, bad joints),
and on inputs with more than five points (the keypoints output: CSV triples, BVH limbs, TRC).

The node run alone (bus.harness.feed_edge on graphs/positions.yaml's `source`), fed the Xia walk
with its joints renamed the Bandai-Namco way, and with names no rig uses; and files written from
the Xia walk's points: a CSV with whole-body triples, a TRC laid out as Pose2Sim writes it.
"""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from bus.harness import feed_edge
from motion.body.model import EFFECTORS
from motion.formats.bvh import clip_effector_tracks, find_joints, parse_bvh
from motion.formats.keypoints import ALL_KEYPOINTS
from tests.conftest import ROOT
from tests.test_bvh import XIA_RIGS, renamed

GRAPH = ROOT / "graphs" / "positions.yaml"


@pytest.fixture(scope="module")
def xia(mocap_clips):
    path = next(p for p in mocap_clips if p.stem == "xia_neutral_walk_01")
    clip = parse_bvh(path.read_text(), path.name)
    return path.read_text(), clip, clip_effector_tracks(clip)


def published(run) -> np.ndarray:
    return np.concatenate([np.asarray(m.positions) for m in run.outputs["effectors"]])


def test_a_bandai_namco_bvh_and_an_unnamed_one_with_joints(tmp_path, xia):
    text, clip, tracks = xia
    bandai = tmp_path / "bandai.bvh"
    bandai.write_text(renamed(text, XIA_RIGS["Bandai-Namco"]))
    run = feed_edge(GRAPH, "source", {}, params={"path": str(bandai)})
    assert run.returncode == 0, run.log
    np.testing.assert_array_equal(published(run), tracks.positions)

    anon = {n: f"bone{i}" for i, n in enumerate(clip.joint_names)}
    unnamed = tmp_path / "unnamed.bvh"
    unnamed.write_text(renamed(text, anon))
    run = feed_edge(GRAPH, "source", {}, params={"path": str(unnamed)})
    assert run.returncode == 1 and "unnamed.bvh: unknown rig" in run.log and "bone0, bone1" in run.log, run.log
    assert run.eos["effectors"].reason == "failed"
    joints = ",".join(f"{role}={anon[name]}" for role, name in find_joints(clip).items())
    run = feed_edge(GRAPH, "source", {}, params={"path": str(unnamed), "joints": joints})
    assert run.returncode == 0, run.log
    np.testing.assert_array_equal(published(run), tracks.positions)


def test_joints_naming_a_joint_the_file_lacks_names_the_file_and_the_joint(tmp_path, xia):
    text, _, _ = xia
    path = tmp_path / "walk.bvh"
    path.write_text(text)
    run = feed_edge(GRAPH, "source", {}, params={"path": str(path), "joints": "LeftHand=hand_l"})
    assert run.returncode == 1, run.log
    assert "walk.bvh: joints: LeftHand=hand_l: the file has no joint 'hand_l'" in run.log, run.log
    run = feed_edge(GRAPH, "source", {}, params={"path": str(path), "joints": "LeftPaw=LeftHand"})
    assert run.returncode == 1 and "walk.bvh: parameter joints: 'LeftPaw' is not a role" in run.log, run.log
    csv = tmp_path / "walk.csv"
    csv.write_text("time\n")
    run = feed_edge(GRAPH, "source", {}, params={"path": str(csv), "joints": "LeftHand=x"})
    assert run.returncode == 1 and "walk.csv: parameter joints names BVH joints" in run.log, run.log


# ---- more than five points: the keypoints output ----------------------------------------------------

def _keypoints(run) -> tuple[tuple, np.ndarray, np.ndarray]:
    msgs = run.outputs["keypoints"]
    assert msgs and all(tuple(m.names) == tuple(msgs[0].names) for m in msgs)
    return (tuple(msgs[0].names), np.concatenate([np.asarray(m.positions) for m in msgs]),
            np.concatenate([np.asarray(m.valid) for m in msgs]))


def test_a_csv_with_body_points_publishes_keypoints_beside_the_same_effectors(tmp_path, xia):
    from motion.formats.tables import format_keypoints_csv, format_positions_csv
    from msgs import Flag

    _, _, tracks = xia
    points = tracks.keypoints()
    names = EFFECTORS + ("LeftShoulder", "RightShoulder", "LeftHip", "RightHip", "LeftKnee")
    pos = points.positions[:, [points.names.index(n) for n in names]].copy()
    pos[5, 7] = np.nan
    body = tmp_path / "body.csv"
    body.write_text(format_keypoints_csv(points.times, names, pos))
    run = feed_edge(GRAPH, "source", {}, params={"path": str(body), "block": 100})
    assert run.returncode == 0, run.log
    np.testing.assert_array_equal(published(run), tracks.positions)
    assert len(run.outputs["keypoints"]) == len(run.outputs["effectors"]) == 4
    got_names, got, valid = _keypoints(run)
    assert got_names == names
    np.testing.assert_array_equal(got, np.where(valid[..., None], pos, np.nan))
    assert valid.sum() == valid.size - 1 and not valid[5, 7]
    flags = np.concatenate([np.asarray(m.flags) for m in run.outputs["keypoints"]])
    assert flags[5, 7] == Flag.MISSING and (flags[valid] == Flag.OK).all()
    np.testing.assert_array_equal(np.concatenate([m.stamps for m in run.outputs["keypoints"]]), points.times)
    assert "keypoints LeftShoulder, RightShoulder, LeftHip, RightHip, LeftKnee (1 of" in run.log, run.log

    five = tmp_path / "five.csv"
    five.write_text(format_positions_csv(points.times, points.positions[:, :5]))
    run = feed_edge(GRAPH, "source", {}, params={"path": str(five), "block": 100})
    assert run.returncode == 0, run.log
    np.testing.assert_array_equal(published(run), tracks.positions)
    assert run.outputs["keypoints"] == [] and run.eos["keypoints"].reason != "failed"


def test_a_bvh_publishes_its_limb_points_and_says_what_its_head_lacks(tmp_path, xia):
    text, _, tracks = xia
    path = tmp_path / "walk.bvh"
    path.write_text(text)
    run = feed_edge(GRAPH, "source", {}, params={"path": str(path)})
    assert run.returncode == 0, run.log
    np.testing.assert_array_equal(published(run), tracks.positions)
    names, got, valid = _keypoints(run)
    assert names == tracks.keypoints().names and len(names) == 13 and valid.all()
    np.testing.assert_array_equal(got, tracks.keypoints().positions)
    assert "walk.bvh: the rig has no joint for Nose, LeftEar, RightEar (its head is the one joint 'Head')" in run.log


def test_a_pose2sim_trc_publishes_the_whole_body(tmp_path, xia):
    from tests.test_keypoint_inputs import HALPE_26, halpe_markers, pose2sim_trc

    _, _, tracks = xia
    markers = halpe_markers(tracks.keypoints())
    path = tmp_path / "Demo_SinglePerson_0-327.trc"
    path.write_text(pose2sim_trc(markers, tracks.times))
    run = feed_edge(GRAPH, "source", {}, params={"path": str(path), "block": 1})
    assert run.returncode == 0, run.log
    assert len(run.outputs["keypoints"]) == len(run.outputs["effectors"]) == tracks.n_frames
    names, got, valid = _keypoints(run)
    assert names == ALL_KEYPOINTS and valid.all()          # the soles too (LHeel, LBigToe, ...)
    for k, name in enumerate(names[1:], start=1):
        marker = next(m for m, p in HALPE_26.items() if p == name)
        np.testing.assert_allclose(got[:, k], markers[marker], atol=2e-9, err_msg=name)
    np.testing.assert_allclose(published(run), got[:, :5])
    np.testing.assert_allclose(got[:, 0], tracks.positions[:, 0], atol=2e-9)   # the ears' midpoint
    assert "+Z is up (the head stands above the ankles along it); turned to +Y" in run.log, run.log
    assert run.outputs["effectors"][0].source == path.name == run.outputs["keypoints"][0].source


def test_a_trc_with_unknown_markers_fails_listing_them(tmp_path, xia):
    from tests.test_keypoint_inputs import halpe_markers, pose2sim_trc

    _, _, tracks = xia
    anon = {f"marker{i}": v[:20] for i, v in enumerate(halpe_markers(tracks.keypoints()).values())}
    path = tmp_path / "anon.trc"
    path.write_text(pose2sim_trc(anon, tracks.times[:20]))
    run = feed_edge(GRAPH, "source", {}, params={"path": str(path)})
    assert run.returncode == 1, run.log
    assert "anon.trc: unknown marker names: no marker for Head, LeftHand" in run.log, run.log
    assert "The file's markers: marker0, marker1, marker2" in run.log, run.log
    assert run.eos["effectors"].reason == "failed" and run.eos["keypoints"].reason == "failed"
    run = feed_edge(GRAPH, "source", {}, params={"path": str(path), "up": "Z",
                                                 "joints": "Head=marker24+marker25,LeftHand=marker21,"
                                                           "RightHand=marker18,LeftFoot=marker9,RightFoot=marker3"})
    assert run.returncode == 0, run.log
    np.testing.assert_allclose(published(run), tracks.positions[:20], atol=2e-9)
    assert run.outputs["keypoints"] == []

    csv = tmp_path / "walk.csv"
    csv.write_text("time\n")
    run = feed_edge(GRAPH, "source", {}, params={"path": str(csv), "up": "Z"})
    assert run.returncode == 1 and "walk.csv: parameter up is for .trc files" in run.log, run.log


@pytest.mark.parametrize("declared", [True, False])
def test_in_a_graph_keypoints_go_out_where_the_graph_declares_them(tmp_path, xia, declared):
    from bus.record import log_summary, read_log
    from motion.formats.tables import format_keypoints_csv

    _, _, tracks = xia
    points = tracks.keypoints()
    body = tmp_path / "body.csv"
    body.write_text(format_keypoints_csv(points.times, points.names, points.positions))
    outputs = "{effectors: EffectorFrame" + (", keypoints: KeypointFrame}" if declared else "}")
    graph = tmp_path / "source.yaml"
    graph.write_text(f"name: source_only\nnodes:\n  - id: source\n    type: positions_source\n"
                     f"    params: {{path: {body}, block: 100}}\n    outputs: {outputs}\n")
    log = tmp_path / "run.mcap"
    res = subprocess.run([sys.executable, "launch.py", str(graph), "--no-progress", "--record", str(log)], cwd=ROOT,
                         capture_output=True, text=True, timeout=300, env={**os.environ, "MOCAP_HOME": str(tmp_path)})
    assert res.returncode == 0, res.stdout + res.stderr
    topics = log_summary(str(log))["topics"]
    assert topics["source/effectors"]["count"] == 4
    if not declared:
        assert "source/keypoints" not in topics
        return
    assert topics["source/keypoints"]["count"] == 4
    got = np.concatenate([m.msg.positions for m in read_log(str(log), {"source/keypoints"})
                          if m.msg.TYPE == "KeypointFrame"])
    np.testing.assert_array_equal(got, points.positions)
