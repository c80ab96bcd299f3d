"""tools.floor: the world frame from the feet of a recording, checked against a known rig."""
from __future__ import annotations

import subprocess
import sys

import numpy as np

from motion.capture.multiview import load_camera_group
from tests.conftest import ROOT


def test_world_from_the_feet_of_a_rendered_walk_matches_the_rig(tmp_path):
    from motion.capture.synthetic import default_rig, generated_walk, render_stereo_pair
    from motion.body.model import Character, skeleton_points
    import cv2

    rig = default_rig()
    t, joints, pos = generated_walk(4.0, 15, seed=2)
    pts = skeleton_points(joints, Character())
    rng = np.random.default_rng(0)
    for side in ("left", "right"):
        (tmp_path / "rec" / side).mkdir(parents=True)
    for i in range(len(t)):
        left, right = render_stereo_pair(rig, {k: v[i] for k, v in pts.items()}, pos[i], 0.04, 2.0, rng)
        cv2.imwrite(str(tmp_path / "rec" / "left" / f"{i:06d}.png"), left)
        cv2.imwrite(str(tmp_path / "rec" / "right" / f"{i:06d}.png"), right)
    # A calibration whose world is unknown (the provisional camera-level frame).
    provisional = rig.calibration.with_world(np.diag([1.0, -1.0, -1.0]), np.zeros(3))
    provisional.save(tmp_path / "calib.yaml")
    res = subprocess.run([sys.executable, "-m", "tools.floor", "--calibration", str(tmp_path / "calib.yaml"),
                          "--recording", str(tmp_path / "rec"), "--out", str(tmp_path / "world.yaml")],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    got = load_camera_group(tmp_path / "world.yaml").cameras[0]
    true = rig.calibration.cameras[0]
    up_got, up_true = got.R[:, 1], true.R[:, 1]                # world +Y in the left camera frame
    assert np.degrees(np.arccos(np.clip(up_got @ up_true, -1, 1))) < 1.0
    fwd_got, fwd_true = got.R[:, 2], true.R[:, 2]              # world +Z: the direction of travel
    assert np.degrees(np.arccos(np.clip(fwd_got @ fwd_true, -1, 1))) < 3.0
    # The floor is where it was: the left camera's height above it within a centimetre.
    assert abs(got.centre()[1] - true.centre()[1]) < 0.01


def test_floor_tool_names_a_missing_calibration(tmp_path):
    res = subprocess.run([sys.executable, "-m", "tools.floor", "--calibration", str(tmp_path / "nope.yaml"),
                          "--recording", str(tmp_path)], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "nope.yaml" in res.stderr and "not found" in res.stderr
