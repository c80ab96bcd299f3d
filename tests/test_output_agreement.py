"""Every output file of a run agrees with the others about every frame (issue #27, "one validity").

A take of the renders' walk (cam1 + cam2 videos, graphs/video.yaml: MediaPipe, the whole body) is
run once; then, frame by frame: the same frames and times in flags.csv, effectors.csv, joints.csv,
contacts.csv, markers.trc, the BVH and the video; a point flags.csv keeps (ok, clamped) has a value
in effectors.csv and markers.trc, an empty effectors.csv cell has flags.csv's reason for it, the
summary counts flags.csv's words, and its per-joint counts say what the BVH does (solved, filled,
held, at rest) in as many frames as effectors.csv's gaps need. Skips without ../shared or MediaPipe.
"""
from __future__ import annotations

import csv
import io
import json
from collections import Counter

import numpy as np
import pytest

from motion.body.model import EFFECTORS
from tests.test_video_graph import run_video_graph, video_frames

KEPT = ("ok", "clamped")                        # flags.csv's words for a point the animation keeps
MEASURED = KEPT + ("held", "joint_limit")       # ... for a point the take measured (markers.trc has it)


@pytest.fixture(scope="module")
def walk_run(shared_data, tmp_path_factory):
    pytest.importorskip("motion.capture.pose", reason="motion.capture.pose (mediapipe) is not importable")
    walk = shared_data / "render" / "walk"
    if not (walk / "videos" / "cam1.mp4").is_file():
        pytest.skip(f"the renders' walk is not at {walk}")
    out = tmp_path_factory.mktemp("walk") / "out"
    res, log = run_video_graph(walk / "videos" / "cam1.mp4", walk / "videos" / "cam2.mp4", walk / "calib.yaml", out,
                               "--set", "triangulate.cameras=[cam1, cam2]")
    assert res.returncode == 0, log[-4000:]
    return out


def _rows(path):
    rows = list(csv.reader(io.StringIO(path.read_text())))
    return rows[0], rows[1:]


def check_outputs_agree(out) -> dict:
    """Asserts the agreement of the run's files in `out`; returns flags.csv's words (N, 5) and the times."""
    from motion.body.full import HUMANOID_JOINTS, HUMANOID_PARENTS
    from motion.formats.bvh import parse_bvh
    from motion.formats.tables import parse_positions_csv
    from motion.formats.trc import parse_trc

    summary = json.loads((out / "summary.json").read_text())
    header, flags = _rows(out / "flags.csv")
    assert header == ["time", *EFFECTORS]
    t = np.array([float(r[0]) for r in flags])
    words = np.array([r[1:] for r in flags], dtype=object)
    n = len(t)
    assert n == summary["frames_in"] == summary["frames_out"] > 0
    # The same frames everywhere.
    te, eff, eff_ok, _ = parse_positions_csv((out / "effectors.csv").read_text())
    _, joints = _rows(out / "joints.csv")
    _, contacts = _rows(out / "contacts.csv")
    trc = parse_trc((out / "markers.trc").read_text(), "markers.trc")
    bvh = parse_bvh((out / "motion.bvh").read_text(), "motion.bvh")
    np.testing.assert_allclose(te, t, atol=1e-9)
    np.testing.assert_allclose([float(r[0]) for r in joints], t, atol=1e-9)
    np.testing.assert_allclose([float(r[0]) for r in contacts], t, atol=1e-9)
    np.testing.assert_allclose(trc.times - trc.times[0], t - t[0], atol=1e-3)
    assert bvh.n_frames == n and np.isfinite(bvh.motion).all()         # the BVH: a pose in every frame
    assert np.isfinite(np.array([[float(c) for c in r[1:]] for r in joints])).all()   # as joints.csv has it
    assert video_frames(out / "video.mp4") == n
    # A point kept has a value in effectors.csv and markers.trc; an empty effectors.csv cell has its reason.
    kept = np.isin(words, KEPT)
    bad = np.argwhere(kept & ~eff_ok)
    assert not len(bad), [(int(k), EFFECTORS[i], words[k, i]) for k, i in bad[:10]]
    assert set(np.unique(words[~eff_ok])) <= {"missing", "outlier", "length", "joint_limit", "held"}
    marker = np.isfinite(trc.positions[:, [trc.markers.index(e) for e in EFFECTORS]]).all(axis=2)
    measured = np.isin(words, MEASURED)
    bad = np.argwhere(measured != marker)
    assert not len(bad), [(int(k), EFFECTORS[i], words[k, i], bool(marker[k, i])) for k, i in bad[:10]]
    # The heels and toes (MediaPipe 29-32) are markers too, in the conventions' names.
    from motion.body.full import SOLE_POINTS

    assert set(SOLE_POINTS) <= set(trc.markers), trc.markers
    assert np.isfinite(trc.positions[:, [trc.markers.index(p) for p in SOLE_POINTS]]).all(axis=2).any(axis=0).all()
    # contacts.csv knows a foot only where effectors.csv has it.
    known = np.array([[c != "" for c in r[1:]] for r in contacts])
    assert not (known & ~eff_ok[:, 3:5]).any()
    # The summary counts flags.csv's words (a "missing" split by the detections' reason).
    by_effector = summary["missing_by_effector"]
    for i, e in enumerate(EFFECTORS):
        c, w = dict(by_effector[e]), Counter(words[:, i])
        assert c.pop("frames") == n
        for word in ("ok", "outlier", "length", "clamped", "held", "joint_limit"):
            assert c.pop(word, 0) == w.get(word, 0), (e, word, by_effector[e], w)
        assert sum(c.values()) == w.get("missing", 0), (e, by_effector[e], w)   # the reasons of "missing"
    # Per joint: what the BVH does there, every frame once; a joint at rest has zero angles in the BVH.
    from nodes.csv_sink import JOINT_WORDS

    by_joint = summary["missing_by_joint"]
    assert list(by_joint) == list(HUMANOID_JOINTS)
    for j, c in by_joint.items():
        assert c["frames"] == n and set(c) - {"frames"} <= set(JOINT_WORDS), (j, c)
        assert sum(v for k, v in c.items() if k != "frames") == n, (j, c)
        if c.get(JOINT_WORDS[4]) == n:
            k = bvh.channel_start[bvh.joint_names.index(j)]
            assert np.all(bvh.motion[:, k:k + 3] == 0), j
    # An empty effectors.csv cell: a joint above it neither solved nor filled (held or at rest), so
    # the joints' held frames cover the effectors' gaps, each at most the frames of the chain's.
    for i, e in enumerate(EFFECTORS):
        chain, j = [], HUMANOID_PARENTS[HUMANOID_JOINTS.index(e)]
        while j >= 0:
            chain.append(HUMANOID_JOINTS[j])
            j = HUMANOID_PARENTS[j]
        lost = [by_joint[j].get(JOINT_WORDS[3], 0) + by_joint[j].get(JOINT_WORDS[4], 0) for j in chain]
        assert max(lost) <= int((~eff_ok[:, i]).sum()) <= sum(lost), (e, dict(zip(chain, lost)))
    # The words are flags.csv's everywhere: none of the old spellings.
    text = (out / "summary.json").read_text()
    assert '"joint limit"' not in text and '"unreachable"' not in text
    return {"t": t, "words": words}


def test_every_output_of_the_walk_agrees_frame_by_frame(walk_run):
    got = check_outputs_agree(walk_run)
    # The walk's head is in both views throughout: never missing nor held for another point (where
    # ok, in every file). Measured: ok 98 of 120, joint_limit 22 (the neck's twist from the ears).
    head = Counter(got["words"][:, 0])
    assert head["ok"] + head["joint_limit"] == len(got["t"]) and head["ok"] >= 0.75 * len(got["t"]), head


def test_every_output_of_the_demo_agrees_and_keeps_its_head(shared_data, tmp_path):
    """The issue's take: the demo's cam01 + cam02. Its head is seen in both views in every frame; its
    turn (ears and nose) is not in 40-74, which once emptied effectors.csv's Head there."""
    pytest.importorskip("motion.capture.pose", reason="motion.capture.pose (mediapipe) is not importable")
    from tests.demo_data import demo_cameras, demo_video

    calib = tmp_path / "calib.yaml"
    demo_cameras(shared_data).save(calib)
    out = tmp_path / "out"
    res, log = run_video_graph(demo_video(shared_data, "cam01"), demo_video(shared_data, "cam02"), calib, out,
                               "--set", "triangulate.cameras=[cam01, cam02]")
    assert res.returncode == 0, log[-4000:]
    got = check_outputs_agree(out)
    assert (got["words"][:, 0] == "ok").all(), Counter(got["words"][:, 0])    # so in effectors.csv too
    head = json.loads((out / "summary.json").read_text())["missing_by_joint"]["Head"]
    assert head["solved"] + head.get("held (nearest solved pose)", 0) == 100, head     # the BVH holds its turn
