"""graphs/video.yaml end to end on the whole body (the default): the demo's cam01 + cam02 -> the
full-body skeleton, its humanoid BVH, actor.yaml's full_body and the report's per-joint table; each
joint of the character (from the BVH by FK) within loose bounds of issue #16's targets against the
same points from all four cameras (bench/whole_body.py's measure). Skips without ../shared."""
from __future__ import annotations

import json

import numpy as np
import pytest

from tests.test_video_graph import run_video_graph


@pytest.fixture(scope="module")
def demo_run(shared_data, tmp_path_factory):
    from tests.demo_data import demo_cameras, demo_video

    d = tmp_path_factory.mktemp("whole-body-graph")
    calib = d / "calib.yaml"
    demo_cameras(shared_data).save(calib)
    res, log = run_video_graph(demo_video(shared_data, "cam01"), demo_video(shared_data, "cam02"), calib, d / "out",
                               "--set", "triangulate.cameras=[cam01, cam02]", "--set", "renderer.video=false",
                               timeout=600)
    assert res.returncode == 0, log[-4000:]
    return d / "out", log


def test_the_demo_pair_becomes_the_full_body(demo_run):
    from motion.body.full import HUMANOID_JOINTS, FullBody
    from motion.formats.bvh import parse_bvh
    from nodes.common import load_character, load_full_body

    out, log = demo_run
    summary = json.loads((out / "summary.json").read_text())
    assert summary["body"] == "full" and summary["frames_out"] == 100
    clip = parse_bvh((out / "motion.bvh").read_text(), "motion.bvh")
    assert clip.joint_names == HUMANOID_JOINTS and clip.n_frames == 100
    # The bones are measured (the limbs and the trunk), the end sites assumed; actor.yaml holds them
    # and is still a character file the scaler reads (--set scaler.actor=actor.yaml).
    full = FullBody.from_dict(summary["full_body"])
    assert {"left_upper_arm", "right_thigh", "shoulder_half_width", "lumbar"} <= set(full.measured)
    again = load_full_body(str(out / "actor.yaml"))        # written to 5 decimals
    assert again.measured == full.measured
    for k in FullBody.length_fields():
        assert getattr(again, k) == pytest.approx(getattr(full, k), abs=1e-5)
    assert load_character(str(out / "actor.yaml")).head_height > 1.0
    # Every joint's frames accounted for; the report has the per-joint and per-point tables.
    by_joint = summary["missing_by_joint"]
    assert list(by_joint) == list(HUMANOID_JOINTS)
    for j, c in by_joint.items():
        assert c["frames"] == 100 and sum(v for k, v in c.items() if k != "frames") == 100, (j, c)
    assert summary["missing_by_keypoint"]["LeftElbow"]["frames"] == 100
    report = (out / "report.html").read_text()
    assert "Frames per joint of the full body" in report and "Frames per whole-body point" in report
    # No zero anywhere: the held joints hold a solved pose.
    assert np.isfinite(clip.motion).all()


def test_the_demo_pairs_joints_are_near_the_four_cameras(shared_data, demo_run):
    """Loose bounds of the targets (40 / 100 mm, trunk 10 deg, bones 5 %; bench/RESULTS.md "Whole body"
    has the figures): every joint median <= 70 mm and p95 <= 160 mm, the trunk axis <= 8 deg median
    (the seed's body: 27 deg), each bone within 10 % of the four cameras' length."""
    from bench.video import stacked, triangulate
    from bench.whole_body import (reference_bones, reference_points, run_joints, joint_distances, trunk_angles,
                                  without_rigid_motion)
    from motion.body.full import FullBody
    from motion.body.lengths import bone_lengths_of_body
    from tests.demo_data import DEMO_CAMERAS, demo_cameras, demo_tracks

    out, _ = demo_run
    group = demo_cameras(shared_data)
    st = stacked(demo_tracks(shared_data), DEMO_CAMERAS)
    reference = reference_points(group, st, triangulate(group, st, fix=True))
    summary = json.loads((out / "summary.json").read_text())
    pts = without_rigid_motion(run_joints(out, summary, 100, True), reference)
    for name, (median, p95, n) in joint_distances(pts, reference).items():
        assert n >= 80 and median <= 70 and p95 <= 160, (name, median, p95, n)
    assert trunk_angles(pts, reference)[0] <= 8.0
    lengths = bone_lengths_of_body(FullBody.from_dict(summary["full_body"]))
    for bone, length in reference_bones(reference).items():
        assert abs(lengths[bone] / length - 1) <= 0.10, (bone, lengths[bone], length)
