"""bench/no_equipment_graph.py: the person's calibration's world put into the truth's (the fit), the
four-camera runs' settings and topics of bench/truth.py, and the principal points' refinement of the
person's calibration. The figures: bench/RESULTS.md "No equipment: the whole body with the person's
calibration"."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bench import no_equipment_graph as G
from bench import truth as T


def _walker(frames=50, seed=0):
    rng = np.random.default_rng(seed)
    base = rng.normal(0.0, 0.3, (1, 13, 3)) + [0.0, 1.0, 0.0]
    path = np.stack([np.cos(np.linspace(0, 4, frames)), np.zeros(frames), np.sin(np.linspace(0, 4, frames))], 1)
    return base + path[:, None, :]


def test_the_fit_recovers_a_similarity_despite_outliers():
    truth = _walker()
    R = Rotation.from_euler("yxz", [70.0, 2.0, -1.0], degrees=True).as_matrix()
    s, t = 1.16, np.array([0.4, -0.1, 2.0])
    run = ((truth - t) @ R) / s                      # truth = s R run + t
    run[5, 3] += 2.0                                 # a wrong point
    run[7] = np.nan                                  # a frame without points
    R2, t2, s2 = G.fit_to_truth(run, truth)
    assert s2 == pytest.approx(s, rel=1e-6)
    assert np.allclose(R2, R, atol=1e-6) and np.allclose(t2, t, atol=1e-6)
    rigid = G.fit_to_truth(run, truth, scale=False)
    assert rigid[2] == 1.0


def test_the_fit_refuses_too_few_points():
    with pytest.raises(ValueError, match="points to fit"):
        G.fit_to_truth(np.full((3, 13, 3), np.nan), _walker(3))


def test_the_world_of_a_run_is_mapped_from_its_triangulation():
    truth = _walker()
    R = Rotation.from_euler("y", 30.0, degrees=True).as_matrix()
    run = truth @ R / 1.1
    fits = []
    to_truth = G.world_fitted(truth, True, fits)({"triangulate": run, "bvh": run})
    assert np.allclose(to_truth(run), truth, atol=1e-9)
    assert fits[0]["scale"] == pytest.approx(1.1) and fits[0]["rotation_deg"] == pytest.approx(30.0)


def test_four_cameras_run_as_capture_videos_with_their_own_detector_topics(tmp_path):
    clip = Path("/data/walk")
    sets = T._graph_sets(clip, ("cam1", "cam2", "cam3", "cam4"), tmp_path, calibration=tmp_path / "person.yaml")
    assert sets[0] == "capture.videos=[" + ", ".join(str(clip / "videos" / f"cam{k}.mp4") for k in (1, 2, 3, 4)) + "]"
    assert f"triangulate.calibration={tmp_path / 'person.yaml'}" in sets
    assert T.detection_topics(("cam1", "cam2", "cam3")) == ("pose_cam1/keypoints", "pose_cam2/keypoints",
                                                            "pose_cam3/keypoints")
    # a pair as before: capture.left/right, the true calibration
    pair = T._graph_sets(clip, ("cam1", "cam3"), tmp_path)
    assert pair[:3] == [f"capture.left={clip / 'videos' / 'cam1.mp4'}", f"capture.right={clip / 'videos' / 'cam3.mp4'}",
                        f"triangulate.calibration={clip / 'calib.yaml'}"]
    assert T.detection_topics(("cam1", "cam3")) == T.DETECTION_TOPICS


def test_the_ratio_is_the_persons_over_the_truths():
    row = {"true": {"pooled_median": 20.0, "pooled_p95": 80.0, "medians": [10.0, 20.0]},
           "person similarity": {"pooled_median": 22.0, "pooled_p95": 100.0, "medians": [15.0, 20.0]}}
    q = G.ratios(row)
    assert q == {"median": pytest.approx(1.1), "p95": pytest.approx(1.25), "worst joint median": pytest.approx(1.5)}


def test_the_demo_section_names_the_calibrations_options():
    """A --demo-graph run with --same-cameras says so in its command, and the default run's findings
    (written of the 65 deg default's calibration) are not put under it."""
    from bench.no_equipment_graph import DEMO_FINDINGS, format_demo_section

    calib = {"rotation_deg": [1.9, 1.8, 2.1], "baseline_dir_deg": [1.0, 0.8, 1.4], "scale": [0.0, 0.01, 0.02],
             "focal": [-0.003, 0.001, -0.003, 0.0], "reprojection_px": [6.2, 5.8, 7.3, 6.6],
             "focal_note": "shared", "scale_note": "baseline"}
    five = {"median": [10.0, 11.0, 19.0, 24.0, 16.0], "p95": [20.0] * 5, "all5": 1.0}
    row = {"cameras": ["cam01", "cam02"], "lab": five, "lab similarity": five, "person": five,
           "person similarity": five, "person four's world": five, "fit": {"scale": 0.99, "rotation_deg": 1.0}}
    meta = {"when": "now", "machine": "m", "load": "l", "seconds": 1.0}
    text = format_demo_section({"calibration": {**calib, "options": {"same_cameras": True}}, "rows": [row]}, meta)
    assert "--demo-graph --same-cameras --work" in text and DEMO_FINDINGS[0] not in text
    assert "| cam01+cam02 |" in text and "| 1.00 / 1.00 |" in text
    plain = format_demo_section({"calibration": calib, "rows": [row]}, meta)
    assert "--demo-graph --work" in plain and DEMO_FINDINGS[0] in plain
