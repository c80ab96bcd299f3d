"""The humanoid BVH of the full-body skeleton: every joint where full_body_fk puts it, read back by
an independent parser (bvhio), by this project's own reader and by Blender's own importer."""
from __future__ import annotations

import json
import re
import shutil
import subprocess

import bvhio
import numpy as np
import pytest

from motion.body.full import (HUMANOID_JOINTS, LIMB_KEYPOINTS, estimate_full_body, full_body_fk,
                              keypoints_from_limbs, solve_full_body)
from motion.formats.bvh import bvh_world_positions, parse_bvh
from motion.formats.humanoid_bvh import HumanoidBvhError, write_humanoid_bvh
from tests.conftest import ROOT, clip_tracks
from tests.test_full_body import BODY, synthetic_take

TOL_M = 1e-3   # the seed body's bar (tests/test_character_bvh.py): 1 mm


def real_pose(mocap_clips, every=4):
    path = next(p for p in mocap_clips if p.name == "07_03.bvh")
    tracks = clip_tracks(path)
    kp = keypoints_from_limbs(tracks.positions, tracks.bases, tracks.middles)[::every]
    valid = np.ones(kp.shape[:2], bool)
    body = estimate_full_body(kp, valid, names=LIMB_KEYPOINTS)
    pose = solve_full_body(kp, valid, body, names=LIMB_KEYPOINTS)
    return tracks.times[::every], pose, body


def bvhio_positions(text, tmp_path):
    path = tmp_path / "humanoid.bvh"
    path.write_text(text)
    root = bvhio.readAsHierarchy(str(path))
    frames = bvhio.readAsBvh(str(path)).FrameCount
    joints = [root.filter(n, isEqual=True, caseSensitive=True) for n in HUMANOID_JOINTS]
    assert all(len(j) == 1 for j in joints)
    out = np.empty((frames, len(HUMANOID_JOINTS), 3))
    for i in range(frames):
        root.loadPose(i)
        out[i] = [np.array(j[0].PositionWorld) for j in joints]
    return out


def test_independent_reader_puts_every_joint_where_fk_does(tmp_path):
    t, root, rot = synthetic_take(40)
    rot[:10, :, 0] += 170.0                      # angles beyond ±180 once unwrapped
    text = write_humanoid_bvh(t, root, rot, BODY)
    fk = full_body_fk(root, rot, BODY)
    assert np.abs(bvhio_positions(text, tmp_path) - fk).max() < TOL_M
    # this project's own reader agrees too
    clip = parse_bvh(text, "humanoid.bvh")
    assert np.abs(bvh_world_positions(clip, HUMANOID_JOINTS) - fk).max() < 1e-5


def test_real_clip_pose_round_trips(tmp_path, mocap_clips):
    t, pose, body = real_pose(mocap_clips)
    text = write_humanoid_bvh(t, pose.root_position, pose.rotations, body)
    fk = full_body_fk(pose.root_position, pose.rotations, body)
    assert np.abs(bvhio_positions(text, tmp_path) - fk).max() < TOL_M


def test_hierarchy_names_channels_and_end_sites():
    t, root, rot = synthetic_take(12)
    text = write_humanoid_bvh(t, root, rot, BODY)
    assert text.startswith("HIERARCHY\nROOT Hips\n{\n  OFFSET 0.000000 0.000000 0.000000\n"
                           "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n")
    assert tuple(re.findall(r"(?:ROOT|JOINT) (\S+)", text)) == HUMANOID_JOINTS
    ends = re.findall(r"JOINT (\S+)\n\s*\{\n\s*OFFSET[^\n]*\n\s*CHANNELS[^\n]*\n\s*End Site", text)
    assert sorted(ends) == sorted(["Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot"])
    assert re.search(r"^Frames: 12$", text, re.M) and re.search(r"^Frame Time: 0\.0333333333$", text, re.M)
    rows = text.split("Frame Time:")[1].splitlines()[1:]
    assert all(len(r.split()) == 6 + 3 * (len(HUMANOID_JOINTS) - 1) for r in rows)
    # a T-pose rest: the left arm's chain along +X, the legs down
    clip = parse_bvh(text)
    assert np.allclose(clip.offsets[clip.index("LeftForeArm")], [BODY.left_upper_arm, 0, 0], atol=1e-6)
    assert np.allclose(clip.offsets[clip.index("RightLeg")], [0, -BODY.right_thigh, 0], atol=1e-6)


@pytest.mark.parametrize("bad, message", [
    (lambda t, p, r: (t, p, r[:, :18]), r"rotations must have shape \(N >= 1, 19, 3\)"),
    (lambda t, p, r: (t, p[:-1], r), r"root_position must have shape \(6, 3\)"),
    (lambda t, p, r: (t, p, np.where(np.arange(19)[None, :, None] == 7, np.nan, r)),
     r"rotations frame 0, joint 'LeftForeArm', Zrotation is not finite"),
    (lambda t, p, r: (t[::-1], p, r), r"stamps must increase"),
    (lambda t, p, r: (t[:-1], p, r), r"stamps must have shape \(6,\)"),
])
def test_bad_input_is_named(bad, message):
    t, root, rot = synthetic_take(6)
    with pytest.raises(HumanoidBvhError, match=message):
        write_humanoid_bvh(*bad(t, root, rot), BODY)
    with pytest.raises(HumanoidBvhError, match="FullBody"):
        write_humanoid_bvh(t, root, rot, {"neck": 0.2})


def test_blender_imports_every_joint_where_fk_puts_it(tmp_path, mocap_clips):
    """Blender's own BVH importer at its defaults (Y up, -Z forward, scale 1), no option changed."""
    blender = shutil.which("blender")
    if blender is None:
        pytest.skip("Blender is not installed (apt-get install blender); .ci/run installs it")
    t, pose, body = real_pose(mocap_clips, every=8)
    path = tmp_path / "motion.bvh"
    path.write_text(write_humanoid_bvh(t, pose.root_position, pose.rotations, body))
    dump = tmp_path / "blender.json"
    res = subprocess.run([blender, "-b", "--factory-startup", "--python", str(ROOT / "tests" / "blender_probe.py"),
                          "--", str(path), str(dump), ",".join(HUMANOID_JOINTS)],
                         capture_output=True, text=True, timeout=300)
    assert dump.exists(), res.stdout[-2000:] + res.stderr[-2000:]
    got = json.loads(dump.read_text())
    assert set(HUMANOID_JOINTS) <= set(got["bones"])
    assert len(got["pos"]) == len(t)
    fk = full_body_fk(pose.root_position, pose.rotations, body)
    worst = 0.0
    for i, frame in enumerate(got["pos"]):
        for j, name in enumerate(HUMANOID_JOINTS):
            x, y, z = frame[name]                        # Blender is Z up: (x, -z, y) of the BVH's Y-up frame
            worst = max(worst, float(np.abs(np.array([x, z, -y]) - fk[i, j]).max()))
    assert worst < TOL_M, f"Blender puts a joint {worst * 1000:.3f} mm from full_body_fk"
