"""graphs/live_camera.yaml end to end, its camera swapped for the synthetic rig played in real time.

Every stage runs in its live form and triangulate's input is `latest` (it may drop pairs if it
falls behind, and says so); the run must still end cleanly with the renderer's files written.
"""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from motion.formats.tables import parse_joints_csv
from tests.conftest import ROOT


def test_live_graph_on_a_real_time_synthetic_capture(tmp_path):
    cmd = [sys.executable, "launch.py", str(ROOT / "graphs" / "live_camera.yaml"), "--no-progress",
           "--set", "capture.source=synthetic", "--set", "capture.duration_s=3", "--set", "capture.speed=1",
           "--set", f"capture.calibration_out={tmp_path}/calib.yaml",
           "--set", f"triangulate.calibration={tmp_path}/calib.yaml", "--set", f"renderer.out_dir={tmp_path}",
           "--set", "renderer.video=false"]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    # 90 pairs at 30 fps; pairs the latest queue drops show in the supervisor's summary
    assert 60 < summary["frames_in"] <= 90
    if "no drops, no gaps" in res.stderr + res.stdout:
        assert summary["frames_in"] == 90
    t, joints = parse_joints_csv((tmp_path / "joints.csv").read_text(), "joints.csv")
    assert len(t) > 0.8 * summary["frames_in"]            # the lagged stages flush their tails at the end
    assert np.isfinite(joints[:, :3]).all(axis=1).mean() > 0.9
    assert np.all(np.diff(t) > 0)
