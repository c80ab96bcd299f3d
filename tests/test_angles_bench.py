"""bench/angles.py: where the elbow-flexion and trunk-twist errors come from (issue #25): the angle
errors' measures, the arm's frames and offsets, the landmarks' floor on the rendered walk, and the
stage-by-stage rows of a bench/truth.py run."""
from __future__ import annotations

import numpy as np
import pytest

from bench import angles as A
from bench import truth as T


@pytest.fixture(scope="module")
def walk(shared_data):
    clip = shared_data / "render" / "walk"
    if not (clip / "mediapipe" / "cam1.npy").exists():
        pytest.skip(f"the rendered walk's precomputed landmarks are not at {clip / 'mediapipe'}")
    return clip, T.load_truth(clip)


def test_the_truth_against_itself_has_no_error(walk):
    _, truth = walk
    for angle in A.FOCUS:
        e = A.angle_errors(truth, truth, angle)
        assert e["rmse"] == 0.0 and e["median_abs"] == 0.0 and e["residual"] < 1e-9, (angle, e)
        assert e["slope"] == pytest.approx(1.0) and abs(e["intercept"]) < 1e-9
        assert all(b == 0.0 for b in e["bias"])


def test_an_arm_offset_moves_the_point_in_the_arms_own_frame(walk):
    _, truth = walk
    i = {n: k for k, n in enumerate(T.POINTS)}
    moved = A.apply_arm_model(truth, {"Elbow": (0.1, 0.0, 0.0), "Hand": (0.0, 0.05, 0.0)})
    for side in A.SIDES:
        s, e, w = (truth[:, i[side + n]] for n in A.ARM_POINTS)
        length = np.linalg.norm(e - s, axis=-1, keepdims=True)
        # along the upper arm, a tenth of its length further from the shoulder
        np.testing.assert_allclose(moved[:, i[side + "Elbow"]], e + 0.1 * (e - s), atol=1e-12)
        # the wrist square to the forearm, along the upper arm's direction, 5 % of the upper arm
        d = moved[:, i[side + "Hand"]] - w
        np.testing.assert_allclose(np.linalg.norm(d, axis=-1, keepdims=True), 0.05 * length, rtol=1e-9)
        np.testing.assert_allclose(np.einsum("ti,ti->t", d, w - e), 0.0, atol=1e-12)
        assert (np.einsum("ti,ti->t", d, e - s) > 0).all()
    # the points a model does not name, and the truth's own offsets, are zero
    np.testing.assert_array_equal(moved[:, i["LeftShoulder"]], truth[:, i["LeftShoulder"]])
    for n, v in A.arm_offsets(truth, truth).items():
        assert len(v) == 2 * len(truth) and np.abs(v).max() < 1e-12, n


def test_the_landmarks_floor_on_the_walk_four_cameras(walk):
    """MediaPipe's elbows on the rendered walk (bench/RESULTS.md "Elbow flexion and trunk twist against
    the truth"): with all four cameras 8.8° RMSE, a bias under 2° a side, the bend compressed (slope 0.68)."""
    clip, truth = walk
    p = A.dlt_points(clip, T.CAMERAS)
    e = A.angle_errors(p, truth, "elbow flexion")
    assert 5.0 < e["rmse"] < 13.0, e
    assert all(abs(b) < 4.0 for b in e["bias"]), e
    assert 0.5 < e["slope"] < 0.85, e
    # the elbow landmark lies along the upper arm past the joint, hardly to either side of the bend:
    # a constant offset moves it along the bone and leaves the angle as it was (no model to fit)
    off = A.arm_offsets(p, truth)["Elbow"].mean(0)
    assert 0.05 < off[0] < 0.2 and abs(off[1]) < 0.04, off


def test_stage_rows_read_a_truth_runs_angles_stage_by_stage():
    names = [n for n, _ in T.FULL_STAGES]
    row = {"clip": "walk", "pair": ["cam1", "cam2"], "scored": True,
           "angles_dlt": {a: 15.0 for a in T.ANGLES}, "angles": {a: 8.0 for a in T.ANGLES},
           "angles_stages": {n: {a: float(k) for a in T.ANGLES} for k, n in enumerate(names)}}
    old = dict(row, angles_stages={})          # a run of before this version: no stage angles
    rows = A.stage_rows({"rows": [row, old]})
    assert len(rows) == 1
    assert rows[0]["elbow flexion"] == [15.0, *map(float, range(len(names))), 8.0]
    table = A.stage_table(rows, "trunk twist")
    assert "| walk | cam1+cam2 | 15.0 | 0.0 |" in table and table.count("\n") == 2
