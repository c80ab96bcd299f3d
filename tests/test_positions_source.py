"""nodes.positions_source on BVHs from other rigs: found by name, `joints` for the rest, bad joints.

The node run alone (bus.harness.feed_edge on graphs/positions.yaml's `source`), fed the Xia walk
with its joints renamed the Bandai-Namco way, and with names no rig uses.
"""
from __future__ import annotations

import numpy as np
import pytest

from bus.harness import feed_edge
from motion.formats.bvh import clip_effector_tracks, find_joints, parse_bvh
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
