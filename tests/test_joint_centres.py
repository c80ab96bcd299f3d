"""motion.body.joint_centres: the model of where the joint centres lie from a detector's landmarks,
its fit on the rendered walk, and the scaler that applies it (issue #25)."""
from __future__ import annotations

import numpy as np
import pytest

from motion.body.joint_centres import (EXACT_CENTRES, MEDIAPIPE_CENTRES, JointCentreError, JointCentreModel,
                                       fit_joint_centres, joint_centres, model_for_source, pelvis_frames, shin_frames,
                                       take_joint_centres)
from nodes.common import keypoint_frame
from tests.conftest import ROOT

NAMES = ("Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot", "LeftShoulder", "RightShoulder", "LeftElbow",
         "RightElbow", "LeftHip", "RightHip", "LeftKnee", "RightKnee")
I = {n: k for k, n in enumerate(NAMES)}


def standing(T=4, knee_bend_deg=0.0, facing_deg=0.0):
    """A person standing at the origin facing +Z turned by facing_deg about +Y; the left knee bent
    (shin swung back) by knee_bend_deg."""
    p = np.zeros((T, len(NAMES), 3))
    p[:, I["Head"]] = [0, 1.6, 0]
    for side, x in (("Left", 0.1), ("Right", -0.1)):
        p[:, I[side + "Hip"]] = [x, 0.9, 0]
        p[:, I[side + "Knee"]] = [x, 0.5, 0]
        p[:, I[side + "Foot"]] = [x, 0.1, 0]
        p[:, I[side + "Shoulder"]] = [x * 1.8, 1.4, 0]
        p[:, I[side + "Elbow"]] = [x * 2, 1.1, 0]
        p[:, I[side + "Hand"]] = [x * 2, 0.85, 0]
    b = np.radians(knee_bend_deg)
    p[:, I["LeftFoot"]] = p[:, I["LeftKnee"]] + 0.4 * np.array([0, -np.cos(b), -np.sin(b)])
    c, s = np.cos(np.radians(facing_deg)), np.sin(np.radians(facing_deg))
    R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return p @ R.T, R


def test_frames_are_right_handed_and_point_where_the_docstring_says():
    p, _ = standing(knee_bend_deg=30)
    for side, out in (("Left", 1.0), ("Right", -1.0)):
        F = pelvis_frames(p[:, I["LeftHip"]], p[:, I["RightHip"]], side)
        np.testing.assert_allclose(F[0].T @ F[0], np.eye(3), atol=1e-12)
        np.testing.assert_allclose(F[0][:, 0], [out, 0, 0], atol=1e-12)      # outward
        np.testing.assert_allclose(F[0][:, 2], [0, 0, 1], atol=1e-12)        # forward: +Z, the way she faces
        S = shin_frames(p[:, I["LeftHip"]], p[:, I["RightHip"]], p[:, I[side + "Knee"]], p[:, I[side + "Foot"]], side)
        np.testing.assert_allclose(S[0].T @ S[0], np.eye(3), atol=1e-12)
        np.testing.assert_allclose(S[0][:, 2], [out, 0, 0], atol=1e-12)
    # the bent left shin: along it down and back, its forward square to it and ahead of the knee
    b = np.radians(30)
    np.testing.assert_allclose(S[0][:, 0], [0, -1, 0], atol=1e-12)           # right shin straight
    L = shin_frames(p[:, I["LeftHip"]], p[:, I["RightHip"]], p[:, I["LeftKnee"]], p[:, I["LeftFoot"]], "Left")[0]
    np.testing.assert_allclose(L[:, 0], [0, -np.cos(b), -np.sin(b)], atol=1e-12)
    np.testing.assert_allclose(L[:, 1], [0, -np.sin(b), np.cos(b)], atol=1e-12)


@pytest.mark.parametrize("facing_deg", [0.0, 75.0, -160.0])
def test_the_model_moves_hips_in_the_pelvis_and_knees_along_the_shin_whatever_the_heading(facing_deg):
    model = JointCentreModel("test", hip=(0.01, 0.2, -0.1), knee=(-0.2, 0.05, 0.03))
    p, R = standing(knee_bend_deg=40, facing_deg=facing_deg)
    valid = np.ones(p.shape[:2], bool)
    out, moved = joint_centres(p, valid, NAMES, model)
    assert moved.all()
    thigh = 0.4
    # in the person's own frame (R back): the left hip outward (+X), up, back; the right hip outward (-X)
    local = (out - p) @ R
    np.testing.assert_allclose(local[0, I["LeftHip"]], [0.01 * thigh, 0.2 * thigh, -0.1 * thigh], atol=1e-12)
    np.testing.assert_allclose(local[0, I["RightHip"]], [-0.01 * thigh, 0.2 * thigh, -0.1 * thigh], atol=1e-12)
    # the right knee's shin is straight down: up the shin 0.2 thighs, forward 0.05, outward 0.03
    np.testing.assert_allclose(local[0, I["RightKnee"]], [-0.03 * thigh, 0.2 * thigh, 0.05 * thigh], atol=1e-12)
    # the bent left knee: up its shin (forward and up), its forward turned with it
    b = np.radians(40)
    along, fwd = np.array([0, -np.cos(b), -np.sin(b)]), np.array([0, -np.sin(b), np.cos(b)])
    np.testing.assert_allclose(local[0, I["LeftKnee"]], thigh * (-0.2 * along + 0.05 * fwd + [0.03, 0, 0]), atol=1e-12)
    # nothing else moves
    others = [k for n, k in I.items() if n not in ("LeftHip", "RightHip", "LeftKnee", "RightKnee")]
    np.testing.assert_array_equal(out[:, others], p[:, others])


def test_a_point_the_model_cannot_read_is_left_as_it_came_and_said():
    p, _ = standing(T=3)
    valid = np.ones(p.shape[:2], bool)
    valid[0, I["LeftFoot"]] = False          # no left ankle: the left knee's shin is unknown
    valid[1, I["RightHip"]] = False          # no hips' line: neither hip nor knee of either side
    p[1, I["RightHip"]] = np.nan
    out, moved = joint_centres(p, valid, NAMES, MEDIAPIPE_CENTRES)
    assert moved[0].tolist() == [True, True, False, True]
    assert not moved[1].any() and moved[2].all()
    np.testing.assert_array_equal(out[0, I["LeftKnee"]], p[0, I["LeftKnee"]])
    np.testing.assert_array_equal(out[1, [I["LeftHip"], I["LeftKnee"], I["RightKnee"]]],
                                  p[1, [I["LeftHip"], I["LeftKnee"], I["RightKnee"]]])
    assert np.isnan(out[1, I["RightHip"]]).all()


def test_exact_points_and_other_sources_are_left_alone():
    p, _ = standing()
    out, moved = joint_centres(p, np.ones(p.shape[:2], bool), NAMES, EXACT_CENTRES)
    np.testing.assert_array_equal(out, p)
    assert not moved.any()
    assert model_for_source("auto", "pose") is MEDIAPIPE_CENTRES
    assert model_for_source("auto", "walk.csv") is EXACT_CENTRES
    assert model_for_source("exact", "pose") is EXACT_CENTRES
    with pytest.raises(JointCentreError, match="'openpose' is not a model"):
        model_for_source("openpose", "pose")
    with pytest.raises(JointCentreError, match="no LeftFoot"):
        joint_centres(p[:, 4:], np.ones((4, 9), bool), NAMES[4:], MEDIAPIPE_CENTRES)


def test_fit_recovers_a_known_model_and_mirrors_the_sides():
    """Landmarks made from the truth by a known model's inverse (the offsets laid off in the
    landmarks' own frames), the fit gives the model back."""
    true_model = JointCentreModel("t", hip=(0.02, 0.19, -0.08), knee=(-0.2, -0.01, 0.06))
    rng = np.random.default_rng(3)
    frames = []
    for bend in np.linspace(0, 70, 15):
        truth, _ = standing(T=1, knee_bend_deg=bend, facing_deg=rng.uniform(-180, 180))
        lm = truth.copy()
        for _ in range(30):          # fixed point: landmarks whose model puts the joints on the truth
            out, _ = joint_centres(lm, np.ones(lm.shape[:2], bool), NAMES, true_model)
            lm = lm - (out - truth)
        frames.append((lm, truth))
    lm, truth = (np.concatenate(x) for x in zip(*frames))
    fit = fit_joint_centres(lm, truth, NAMES, "t")
    np.testing.assert_allclose(fit.hip, true_model.hip, atol=1e-3)
    np.testing.assert_allclose(fit.knee, true_model.knee, atol=1e-3)


def test_the_mediapipe_table_is_its_fit_on_the_walk_and_helps_the_held_out_dance(shared_data):
    """Fitted again on the walk's four-camera DLT of MediaPipe's landmarks, the table's coefficients
    come back; on the dance (held out) the model brings the knee's flexion and the shin's length
    closer to the truth (loose bounds: 14.0 -> 7.5 degrees, shin 0.421 -> 0.490 m of 0.472 when fitted)."""
    from bench.joint_centres import bench, fit_walk

    render = shared_data / "render"
    if not (render / "walk" / "truth_joints.csv").exists():
        pytest.skip(f"the rendered clips are not at {render}")
    m = fit_walk(render)
    assert m.hip == MEDIAPIPE_CENTRES.hip and m.knee == MEDIAPIPE_CENTRES.knee
    rows = {(r["clip"], r["cameras"]): r for r in bench(render)}
    for clip in ("walk", "dance"):
        r = rows[(clip, "cam1+cam2+cam3+cam4")]
        assert r["model"]["knee"] < r["raw"]["knee"] - 2.0
        assert abs(r["model"]["shin"] - r["truth"]["shin"]) < abs(r["raw"]["shin"] - r["truth"]["shin"]) / 2
        assert r["model"]["Hip median"] < r["raw"]["Hip median"] - 15
    assert rows[("dance", "cam1+cam2+cam3+cam4")]["model"]["knee"] < 10.0


def test_the_scaler_moves_the_detectors_hips_and_knees_and_leaves_a_files_alone(shared_data):
    """graphs/video.yaml's scaler on the walk's DLT points: from the pose detector (source `pose`)
    the hips and knees leave moved by the mediapipe model on the take's pelvis (pelvis_window 1: each
    frame's own line) and the body text names it; from another
    source (a positions file) or with joint_centres exact, as they came."""
    from bench.joint_centres import dlt_points
    from bus.harness import feed_edge
    from nodes.common import keypoint_frame, parse_body

    clip = shared_data / "render" / "walk"
    if not (clip / "mediapipe").is_dir():
        pytest.skip(f"the walk render is not at {clip}")
    pts = dlt_points(clip, ("cam1", "cam2", "cam3", "cam4"))[:60]
    valid = np.isfinite(pts).all(-1)
    t = np.arange(len(pts)) / 30.0

    def run(source, params):
        msgs = [keypoint_frame(NAMES, t[i:i + 20], pts[i:i + 20], valid[i:i + 20], np.ones(valid[i:i + 20].shape),
                               source=source) for i in range(0, len(t), 20)]
        r = feed_edge(ROOT / "graphs" / "video.yaml", "scaler", {"keypoints": msgs}, params={"heading": "keep", **params})
        assert r.returncode == 0, r.log
        out = r.outputs["keypoints"]
        return np.concatenate([m.positions for m in out]), parse_body(out[0].character), r.log

    # offline: the take's pelvis over every frame (the scaler holds the take: heading keep, no actor file)
    want, moved = take_joint_centres(pts, valid, NAMES, MEDIAPIPE_CENTRES)
    got, body, log = run("pose", {})
    assert moved.mean() > 0.95
    np.testing.assert_allclose(got, want, atol=1e-9)
    assert body["joint_centres"] == "mediapipe" and "joint centres: mediapipe" in log
    got, _, _ = run("pose", {"pelvis_window": 1})                            # each frame's own line
    np.testing.assert_allclose(got, take_joint_centres(pts, valid, NAMES, MEDIAPIPE_CENTRES, window=1)[0], atol=1e-9)
    assert np.abs(got - want).max() > 1e-4
    for source, params in (("walk.csv", {}), ("pose", {"joint_centres": "exact"})):
        got, body, _ = run(source, params)
        np.testing.assert_allclose(got, pts, atol=1e-12)
        assert body["joint_centres"] == "exact"


def test_a_hip_whose_knee_is_missing_moves_by_the_thigh_given_and_stays_level_with_the_other():
    """Without the knee the hip's offset has no thigh to scale by: left at its landmark it sits ~7 cm
    below the other, moved, hip (the pelvis through them tilted). With `thigh` it moves as with the knee."""
    p, _ = standing(T=2)
    valid = np.ones(p.shape[:2], bool)
    valid[1, I["LeftKnee"]] = False
    p[1, I["LeftKnee"]] = np.nan
    full, _ = joint_centres(p[:1], valid[:1], NAMES, MEDIAPIPE_CENTRES)
    out, moved = joint_centres(p, valid, NAMES, MEDIAPIPE_CENTRES)
    assert moved[1].tolist() == [False, True, False, True]
    assert out[1, I["RightHip"], 1] - out[1, I["LeftHip"], 1] > 0.06          # the tilt
    out, moved = joint_centres(p, valid, NAMES, MEDIAPIPE_CENTRES, thigh=[0.4, np.nan])
    assert moved[1].tolist() == [True, True, False, True]
    np.testing.assert_allclose(out[1, [I["LeftHip"], I["RightHip"]]], full[0, [I["LeftHip"], I["RightHip"]]], atol=1e-12)
    assert np.isnan(out[1, I["LeftKnee"]]).all()
    np.testing.assert_array_equal(joint_centres(p, valid, NAMES, MEDIAPIPE_CENTRES, thigh=[np.nan, np.nan])[0],
                                  joint_centres(p, valid, NAMES, MEDIAPIPE_CENTRES)[0])
    with pytest.raises(JointCentreError, match="thigh"):
        joint_centres(p, valid, NAMES, MEDIAPIPE_CENTRES, thigh=[0.4])


def test_the_leg_track_gives_the_median_thigh_and_the_last_shin_for_a_few_frames():
    from motion.body.joint_centres import LegTrack

    p, _ = standing(T=3, knee_bend_deg=20.0)
    valid = np.ones(p.shape[:2], bool)
    track = LegTrack(frames=4, hold_frames=2)
    thigh, shin = track.update(p[:0], valid[:0], NAMES)
    assert np.isnan(thigh).all() and np.isnan(shin).all()
    thigh, shin = track.update(p, valid, NAMES)
    np.testing.assert_allclose(thigh, [0.4, 0.4])
    q = p.copy()
    q[:, I["LeftKnee"], 1] = 0.4                     # a longer left thigh, 0.5 m, in the next 3 frames
    valid[0, I["RightKnee"]] = False
    thigh, shin = track.update(q, valid, NAMES)
    np.testing.assert_allclose(thigh, [0.5, 0.4])   # the last 4 left: 3 of 0.5
    # the left ankle lost: its shin as last seen for hold_frames frames, then none
    seen = shin[0].copy()
    gone = valid.copy()
    gone[:, I["LeftFoot"]] = False
    _, shin = track.update(q[:2], gone[:2], NAMES)
    np.testing.assert_allclose(shin[0], seen, atol=1e-12)
    assert np.isfinite(shin[1]).all()
    _, shin = track.update(q[:1], gone[:1], NAMES)
    assert np.isnan(shin[0]).all()
    # a knee whose ankle is missing moved along the shin given, as with the ankle
    want, _ = joint_centres(q[:1], np.ones((1, len(NAMES)), bool), NAMES, MEDIAPIPE_CENTRES)
    lost = np.ones((1, len(NAMES)), bool)
    lost[0, I["LeftFoot"]] = False
    got, moved = joint_centres(q[:1], lost, NAMES, MEDIAPIPE_CENTRES, shin=np.stack([seen, seen]))
    assert moved[0].all()
    np.testing.assert_allclose(got[0, I["LeftKnee"]], want[0, I["LeftKnee"]], atol=1e-12)
    assert not joint_centres(q[:1], lost, NAMES, MEDIAPIPE_CENTRES)[1][0, 2]
    with pytest.raises(JointCentreError, match="shin"):
        joint_centres(q[:1], lost, NAMES, MEDIAPIPE_CENTRES, shin=seen)


def test_the_live_scaler_moves_a_hip_whose_knee_is_missing_where_the_frame_alone_does_not(shared_data):
    """graphs/live_fast.yaml's scaler (live) on the walk's two-camera DLT points with a knee knocked out
    in every 4th frame after the warm-up: those frames' hips are moved by the thigh of the frames
    before, level with each other as where the knee is seen; an ankle knocked out in every 8th: its
    knee moved along the shin before (joint_centres by the frame alone: neither moved)."""
    from bench.joint_centres import dlt_points
    from bus.harness import feed_edge

    clip = shared_data / "render" / "walk"
    if not (clip / "mediapipe").is_dir():
        pytest.skip(f"the walk render is not at {clip}")
    pts = dlt_points(clip, ("cam1", "cam2"))[:100]
    valid = np.isfinite(pts).all(-1)
    knocked = np.zeros(len(pts), bool)
    knocked[64::4] = True
    valid[knocked, I["LeftKnee"]] = False
    no_ankle = np.zeros(len(pts), bool)
    no_ankle[66::8] = True
    valid[no_ankle, I["LeftFoot"]] = False
    t = np.arange(len(pts)) / 30.0
    both = valid[:, I["LeftHip"]] & valid[:, I["RightHip"]]
    msgs = [keypoint_frame(NAMES, t[i:i + 1], pts[i:i + 1], valid[i:i + 1], np.ones((1, len(NAMES))), source="pose")
            for i in range(len(t))]
    r = feed_edge(ROOT / "graphs" / "live_fast.yaml", "scaler", {"keypoints": msgs},
                  params={"heading": "keep", "joint_centres": "auto"})
    assert r.returncode == 0, r.log
    out = r.outputs["keypoints"]
    got = np.concatenate([m.positions for m in out])
    st = np.round(np.concatenate([m.stamps for m in out]) * 30).astype(int)
    want, _ = joint_centres(pts, valid, NAMES, MEDIAPIPE_CENTRES)           # by the frame alone: knocked frames' left hip unmoved
    gap = lambda x: np.abs(x[:, I["LeftHip"], 1] - x[:, I["RightHip"], 1])  # noqa: E731
    k = knocked[st] & both[st]
    assert k.sum() >= 5
    assert np.median(gap(want[st][k])) > 0.05                                 # the frame alone: the hips ~7 cm apart in height
    assert np.median(gap(got[k])) < np.median(gap(got[~knocked[st] & both[st]])) + 0.02
    np.testing.assert_allclose(got[~knocked[st]][:, I["RightHip"]], want[st][~knocked[st]][:, I["RightHip"]], atol=1e-9)
    # a knee whose ankle is missing moved along the shin of the frame before (~7 cm), where offline it is not
    a = no_ankle[st] & valid[st][:, I["LeftKnee"]] & valid[st - 1][:, I["LeftFoot"]] & both[st]
    assert a.sum() >= 3
    np.testing.assert_array_equal(want[st][a][:, I["LeftKnee"]], pts[st][a][:, I["LeftKnee"]])
    assert (np.linalg.norm(got[a][:, I["LeftKnee"]] - pts[st][a][:, I["LeftKnee"]], axis=-1) > 0.04).all()


def _walk_truth_with_scatter(shared_data, sigma_m=0.02, seed=0):
    """The rendered walk's true joints (POINTS) and a copy with every coordinate scattered by `sigma_m`."""
    from bench.truth import load_truth

    clip = shared_data / "render" / "walk"
    if not (clip / "truth_joints.csv").exists():
        pytest.skip(f"the walk render is not at {clip}")
    truth = load_truth(clip)
    return truth, truth + np.random.default_rng(seed).normal(0.0, sigma_m, truth.shape)


def test_the_steady_hips_line_keeps_the_walks_turn_and_averages_the_scatter(shared_data):
    """On the rendered walk's true hips (a 290-degree circle in 4 s: 2.4 degrees a frame) scattered by 2 cm,
    the line averaged over 9 frames is 2x nearer the true line than each frame's own, and with no
    scatter within 2 degrees of it (median; 5 at most, at the ends: the turn kept); window 1 is each frame's own; a frame no window
    frame saw is NaN."""
    from motion.body.joint_centres import hips_line, steady_hips_line

    truth, noisy = _walk_truth_with_scatter(shared_data)
    L, R = I["LeftHip"], I["RightHip"]
    true_line = hips_line(truth[:, L], truth[:, R])
    err = lambda u: np.degrees(np.arccos(np.clip(np.einsum("ti,ti->t", u, true_line), -1, 1)))  # noqa: E731
    one = steady_hips_line(noisy[:, L], noisy[:, R], 1)
    np.testing.assert_array_equal(one, hips_line(noisy[:, L], noisy[:, R]))
    nine = steady_hips_line(noisy[:, L], noisy[:, R], 9)
    assert np.median(err(nine)) < np.median(err(one)) / 2
    still = err(steady_hips_line(truth[:, L], truth[:, R], 9))
    assert np.median(still) < 2.0 and still.max() < 5.0     # the most at the take's ends (a one-sided window)
    gap = noisy.copy()
    gap[40:60, L] = np.nan
    u = steady_hips_line(gap[:, L], gap[:, R], 9)
    assert np.isnan(u[45:55]).all() and np.isfinite(u[:44]).all() and np.isfinite(u[56:]).all()
    with pytest.raises(JointCentreError, match="window"):
        steady_hips_line(noisy[:, L], noisy[:, R], 0)


def test_the_takes_pelvis_steadies_the_hips_of_the_walks_pair(shared_data):
    """The walk's cam1+cam2 and cam1+cam4 plain DLT of MediaPipe's landmarks: the model on the take's
    pelvis (the hips' line over 9 frames, the take's thighs) against each frame's own: the hips' p95
    from the truth after the per-joint offset at least 3 mm lower, their median and the knees' no more
    than 1 mm higher; a hip whose knee is missing moves too (the take's thigh); window 1 moves the
    points as each frame's own does but for the thigh (within 5 mm, median; 4 cm at most)."""
    from bench.joint_centres import dlt_points
    from bench.truth import body_frames, load_truth, point_scores
    from motion.body.joint_centres import take_joint_centres

    clip = shared_data / "render" / "walk"
    if not (clip / "mediapipe").is_dir() or not (clip / "truth_joints.csv").exists():
        pytest.skip(f"the walk render is not at {clip}")
    truth = load_truth(clip)
    hips, knees = ("LeftHip", "RightHip"), ("LeftKnee", "RightKnee")
    mean = lambda s, js, k: np.mean([s[j][k] for j in js])  # noqa: E731
    for cams in (("cam1", "cam2"), ("cam1", "cam4")):
        pts = dlt_points(clip, cams)
        valid = np.isfinite(pts).all(-1)
        frame, _ = joint_centres(pts, valid, NAMES, MEDIAPIPE_CENTRES)
        take, moved = take_joint_centres(pts, valid, NAMES, MEDIAPIPE_CENTRES, window=9)
        s0, s1 = (point_scores(x, truth, body_frames(truth)) for x in (frame, take))
        assert mean(s1, hips, "p95_offset") < mean(s0, hips, "p95_offset") - 3
        assert mean(s1, hips, "median_offset") < mean(s0, hips, "median_offset") + 1
        assert mean(s1, knees, "median_offset") < mean(s0, knees, "median_offset") + 1
    knocked = valid.copy()
    knocked[::5, I["LeftKnee"]] = False
    _, m = take_joint_centres(pts, knocked, NAMES, MEDIAPIPE_CENTRES)
    both = knocked[:, I["LeftHip"]] & knocked[:, I["RightHip"]]
    assert (m[::5, 0] == both[::5]).all() and not m[::5, 2].any()
    plain, _ = take_joint_centres(pts, valid, NAMES, MEDIAPIPE_CENTRES, window=1)
    gap = np.linalg.norm(plain - frame, axis=-1)
    assert np.nanmedian(gap[:, [I[j] for j in hips + knees]]) < 0.005 and np.nanmax(gap) < 0.04
    np.testing.assert_array_equal(take_joint_centres(pts, valid, NAMES, EXACT_CENTRES)[0], pts)
