"""Smooth without lag (issue #27): the jitter and lag measures (motion.curves.tracks), and the video
graph's spline cut-off on the rendered walk's real detections against its truth."""
from __future__ import annotations

import numpy as np
import pytest
import yaml

from motion.curves.outliers import detect_outliers
from motion.curves.splines import fit_positions
from motion.curves.tracks import acceleration_rms, lag_frames
from tests.conftest import ROOT

FPS = 30.0
# MediaPipe landmark index -> the truth's point (truth.csv; wrists are the hands, ankles the feet)
LANDMARKS = {0: "Nose", 11: "LeftShoulder", 12: "RightShoulder", 13: "LeftElbow", 14: "RightElbow",
             15: "LeftHand", 16: "RightHand", 23: "LeftHip", 24: "RightHip", 25: "LeftKnee", 26: "RightKnee",
             27: "LeftFoot", 28: "RightFoot"}


def _walk(shared_data):
    """(times, MediaPipe's cam1+cam2 landmarks triangulated with the true cameras, outliers removed
    (NaN), valid, the truth's same points)."""
    from motion.capture.multiview import load_camera_group

    root = shared_data / "render" / "walk"
    group = load_camera_group(root / "calib.yaml").subset(["cam1", "cam2"])
    lm = np.stack([np.load(root / "mediapipe" / f"{v}.npy") for v in ("cam1", "cam2")])[:, :, list(LANDMARKS)]
    tri = group.triangulate(lm[..., :2], lm[..., 3], max_reprojection_px=15.0)
    a = np.genfromtxt(root / "truth.csv", delimiter=",", names=True)
    truth = np.stack([np.stack([a[f"{n}{c}"] for c in "XYZ"], axis=1) for n in LANDMARKS.values()], axis=1)
    pts = np.where(tri.valid[..., None], tri.points, np.nan)
    valid = tri.valid & ~detect_outliers(a["time"], pts, tri.valid)
    return a["time"], np.where(valid[..., None], pts, np.nan), valid, truth


def test_lag_is_found_where_the_walk_is_shifted(shared_data):
    _, _, _, truth = _walk(shared_data)
    for k in (1, 3, 9):
        assert abs(lag_frames(truth[:, k], truth[:, k])) < 1e-9
        late = np.r_[truth[:2, k], truth[:-2, k]]               # two frames late
        assert lag_frames(late, truth[:, k]) == pytest.approx(2.0, abs=0.25)
        assert lag_frames(truth[:, k], late) == pytest.approx(-2.0, abs=0.25)


def test_jitter_of_noise_on_the_walk(shared_data):
    _, _, _, truth = _walk(shared_data)
    base = acceleration_rms(truth, FPS)
    assert np.all(base > 3.0) and np.all(base < 40.0)           # m/s²: a walk's joints
    noisy = truth + np.random.default_rng(1).normal(0.0, 0.005, truth.shape)
    # white noise of sigma per coordinate adds sqrt(6) sigma fps² per coordinate in quadrature, three
    # of them: sqrt(18) sigma fps² (19 m/s² for 5 mm at 30 fps)
    expected = np.sqrt(base ** 2 + (np.sqrt(18.0) * 0.005 * FPS ** 2) ** 2)
    assert np.allclose(acceleration_rms(noisy, FPS), expected, rtol=0.15)
    held = truth.copy()
    held[50:60] = np.nan                                        # gaps are left out, not counted as zero
    assert np.allclose(acceleration_rms(held, FPS), base, rtol=0.25)


def test_the_video_graphs_cutoff_smooths_the_walks_detections_without_lag(shared_data):
    """The rendered walk's real MediaPipe detections (cam1+cam2): the spline at graphs/video.yaml's
    cut-off brings each point's jitter to at most 1.3x the truth's (1.2x the points' median) from
    GCV's 1.9x, with at most one frame of lag and no larger error than GCV's."""
    graph = yaml.safe_load((ROOT / "graphs" / "video.yaml").read_text())
    spline = next(n for n in graph["nodes"] if n["id"] == "spline")["params"]
    assert spline.get("cutoff_hz", 0) > 0
    t, pts, valid, truth = _walk(shared_data)
    base = acceleration_rms(truth, FPS)
    out = {}
    for name, kw in (("gcv", {}), ("graph", {"cutoff_hz": spline["cutoff_hz"]})):
        fitted, ok = fit_positions(t, pts, valid, t, max_gap_s=spline["max_gap_s"], **kw)
        err = fitted - truth
        err -= np.nanmean(err, axis=0)                          # a landmark is not the rig's joint
        out[name] = {"ratio": acceleration_rms(fitted, FPS) / base,
                     "lag": np.array([lag_frames(fitted[:, k], truth[:, k]) for k in range(len(LANDMARKS))]),
                     "error": np.nanmedian(np.linalg.norm(err, axis=-1), axis=0)}
    g, c = out["gcv"], out["graph"]
    assert np.median(g["ratio"]) > 1.5                         # GCV leaves the detector's jitter
    assert np.median(c["ratio"]) <= 1.2 and np.all(c["ratio"] <= 1.3)
    assert np.all(np.abs(c["lag"]) <= 1.0)
    assert np.mean(c["error"]) <= np.mean(g["error"])         # the points' medians, on average
    assert np.all(c["error"] <= g["error"] + 0.003)             # no point more than 3 mm worse
