"""bench/truth.py: the scores against the rendered truth, and the video graph scored by them (loose bounds).

The scoring functions are checked on made-up poses whose angles and offsets are known; the graph on
one pair of the rendered walk (../shared/data/render, skipped where absent) against bounds far from
what it gives today and far from what it gave before the detector's score stopped gating keypoints
(right hand 237 mm median, given in 11 % of the frames)."""
from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from bench import truth as T
from motion.body.full import KEYPOINTS

POINTS = T.POINTS


def standing(frames: int = 4) -> np.ndarray:
    """(T, 13, 3) a person standing straight facing +Z, arms hanging, at the origin."""
    at = {"Head": (0, 1.6, 0), "LeftShoulder": (0.18, 1.4, 0), "RightShoulder": (-0.18, 1.4, 0),
          "LeftElbow": (0.18, 1.12, 0), "RightElbow": (-0.18, 1.12, 0), "LeftHand": (0.18, 0.88, 0),
          "RightHand": (-0.18, 0.88, 0), "LeftHip": (0.09, 0.9, 0), "RightHip": (-0.09, 0.9, 0),
          "LeftKnee": (0.09, 0.5, 0), "RightKnee": (-0.09, 0.5, 0), "LeftFoot": (0.09, 0.08, 0),
          "RightFoot": (-0.09, 0.08, 0)}
    return np.repeat(np.array([at[p] for p in POINTS], float)[None], frames, axis=0)


def test_points_are_the_truths_thirteen_in_the_conventions_order():
    assert POINTS == KEYPOINTS[:13]


def test_joint_angles_of_a_standing_person_are_zero():
    a = T.joint_angles(standing())
    for k in ("knee flexion", "elbow flexion", "hip flexion", "hip abduction", "shoulder elevation",
              "trunk lean", "trunk twist"):
        assert np.allclose(a[k], 0.0, atol=1e-6), k


def test_joint_angles_of_known_bends():
    p = standing(1)
    i = {n: k for k, n in enumerate(POINTS)}
    # left knee bent 90 degrees backwards (shin horizontal, towards -Z), right thigh lifted 90 degrees forward
    p[0, i["LeftFoot"]] = p[0, i["LeftKnee"]] + (0, 0, -0.42)
    p[0, i["RightKnee"]] = p[0, i["RightHip"]] + (0, 0, 0.4)
    p[0, i["RightFoot"]] = p[0, i["RightKnee"]] + (0, -0.42, 0)
    # left arm raised sideways to horizontal, elbow straight
    p[0, i["LeftElbow"]] = p[0, i["LeftShoulder"]] + (0.28, 0, 0)
    p[0, i["LeftHand"]] = p[0, i["LeftElbow"]] + (0.24, 0, 0)
    a = T.joint_angles(p)
    assert a["knee flexion"][0, 0] == pytest.approx(90.0)
    assert a["hip flexion"][0, 1] == pytest.approx(90.0)
    assert a["knee flexion"][0, 1] == pytest.approx(90.0)
    assert a["shoulder elevation"][0, 0] == pytest.approx(90.0)
    assert a["elbow flexion"][0, 0] == pytest.approx(0.0, abs=1e-6)


def test_trunk_lean_and_twist():
    p = standing(1)
    i = {n: k for k, n in enumerate(POINTS)}
    # shoulders turned 30 degrees about vertical, then the whole upper body leaned forward 20 degrees
    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    for n in ("LeftShoulder", "RightShoulder"):
        x = p[0, i[n]].copy()
        p[0, i[n]] = (x[0] * c, x[1], -x[0] * s)
    mid = (p[0, i["LeftShoulder"]] + p[0, i["RightShoulder"]]) / 2
    hip = (p[0, i["LeftHip"]] + p[0, i["RightHip"]]) / 2
    h = mid[1] - hip[1]
    shift = np.array([0, 0, h * np.tan(np.radians(20))])
    for n in ("LeftShoulder", "RightShoulder"):
        p[0, i[n]] += shift
    a = T.joint_angles(p)
    assert a["trunk lean"][0, 0] == pytest.approx(20.0, abs=1e-6)
    assert abs(a["trunk twist"][0, 0]) == pytest.approx(30.0, abs=1e-6)


def test_a_constant_offset_in_the_body_frame_is_removed_and_nothing_else():
    rng = np.random.default_rng(3)
    truth = standing(50) + rng.normal(0, 0.05, (1, 13, 3))
    # the person turns about vertical over the take
    for t in range(len(truth)):
        a = np.radians(7.0 * t)
        R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        truth[t] = truth[t] @ R.T
    frames = T.body_frames(truth)
    offset = rng.normal(0, 1, (13, 3))
    offset *= 0.05 / np.linalg.norm(offset, axis=-1, keepdims=True)      # 5 cm each, any direction
    points = truth + np.einsum("tij,pj->tpi", frames, offset)
    assert np.allclose(T.per_point_offsets(points, truth, frames), truth, atol=1e-9)
    noisy = points + rng.normal(0, 0.005, points.shape)
    s = T.point_scores(noisy, truth, frames)
    assert all(v["median"] > 40 for v in s.values())            # the raw offset is there...
    assert all(v["median_offset"] < 15 for v in s.values())      # ... and goes, leaving the noise
    missing = points.copy()
    missing[:10, 2] = np.nan
    assert T.point_scores(missing, truth, frames)["RightHand"]["given"] == pytest.approx(0.8)


def _scored_row(clip, pair, median_mm, knee_deg, coverage=1.0):
    """A bench row as bench.truth's --json holds it, every point at `median_mm` (p95 three times it)."""
    pts = lambda m: {p: {"median": m, "p95": 3 * m, "median_offset": m, "p95_offset": 3 * m, "given": 1.0}  # noqa: E731
                     for p in POINTS}
    return {"clip": clip, "pair": pair, "graph": "video", "coverage": {p: coverage for p in POINTS},
            "angles": {a: knee_deg if a == "knee flexion" else 5.0 for a in T.ANGLES},
            "budget": {"bvh": pts(median_mm), "plain DLT": pts(30.0)}, "pooled": {}}


def test_two_runs_compared_say_what_moved_and_nothing_else(tmp_path, capsys):
    base = {"rows": [_scored_row("walk", ["cam1", "cam2"], 25.0, 8.3), _scored_row("walk", ["cam3", "cam4"], 25.0, 7.9),
                     _scored_row("dance", ["cam1", "cam2"], 25.0, 6.0)], "meta": {}}
    head = {"rows": [_scored_row("walk", ["cam1", "cam2"], 25.0, 8.3), _scored_row("walk", ["cam3", "cam4"], 25.0, 7.9),
                     _scored_row("walk", ["cam1", "cam4"], 20.0, 6.0)], "meta": {}}
    head["rows"][1]["budget"]["bvh"]["LeftKnee"]["median_offset"] = 40.0           # one joint moved
    head["rows"][1]["angles"]["knee flexion"] = 7.4
    text = T.format_comparison(base, head)
    lines = text.splitlines()
    same = next(x for x in lines if x.startswith("| walk | cam1+cam2 "))
    moved = next(x for x in lines if x.startswith("| walk | cam3+cam4 "))
    assert "**" not in same and "8.3" in same
    assert "**7.9 → 7.4**" in moved and "**25.0 → 26.2**" in moved and "**25.0 → 40.0**" in moved
    assert [x for x in lines if x.startswith("- walk")] == ["- walk cam3+cam4 LeftKnee: 25 / 75 → 40 / 75 mm"]
    assert "- only in the base: dance cam1+cam2 video" in lines and "- only in the head: walk cam1+cam4 video" in lines
    # from the command line, and a base that is not a bench's json named plainly
    (tmp_path / "b.json").write_text(json.dumps(base))
    (tmp_path / "h.json").write_text(json.dumps(head))
    assert T.main(["--from-json", str(tmp_path / "h.json"), "--against", str(tmp_path / "b.json")]) == 0
    assert "**7.9 → 7.4**" in capsys.readouterr().out
    (tmp_path / "bad.json").write_text("{ not json")
    assert T.main(["--from-json", str(tmp_path / "h.json"), "--against", str(tmp_path / "bad.json")]) == 2
    assert "bad.json" in capsys.readouterr().err


def test_pairs_are_classified_by_where_the_cameras_stand(shared_data):
    from motion.capture.multiview import load_camera_group

    pairs = T.camera_pairs(load_camera_group(shared_data / "render" / "walk" / "calib.yaml"))
    apart = {"+".join(p["pair"]): round(p["apart_deg"]) for p in pairs}
    assert apart == {"cam1+cam2": 75, "cam1+cam3": 180, "cam1+cam4": 95, "cam2+cam3": 105, "cam2+cam4": 170,
                     "cam3+cam4": 85}                           # render/README.md's placement
    assert [p["scored"] for p in pairs] == [True, False, True, True, False, True]


def test_left_right_fix_keeps_the_detectors_labels_it_should(shared_data):
    """On MediaPipe's landmarks of the walk (where LIMB_SWAP_COST_M was chosen), the left/right fix
    of every pair against the truth's own swaps (which labelling of each view's limb lies nearer the
    projected truth): with the old 1 mm a swap, 115 limb-frames were decided wrong. The shoulders and
    hips decided apart from their limbs (trunk_apart): the arm below the shoulder 23, the leg below the hip 16, the
    shoulders and hips where the view sees them 15 px apart or more 10 and 14 view-frames."""
    from bench.renders import render_keypoints
    from motion.capture.multiview import load_camera_group
    from motion.capture.pose import KEYPOINT_NAMES, LIMB_SWAP_GROUPS_APART, left_right_of_views, limb_points

    clip = shared_data / "render" / "walk"
    truth = T.load_truth(clip)
    full = load_camera_group(clip / "calib.yaml")
    k = {n: i for i, n in enumerate(KEYPOINT_NAMES)}
    views = []
    for cam in T.CAMERAS:
        kp, kc = render_keypoints("walk", cam, root=shared_data / "render")
        eff = np.stack([(kp[:, k["left_ear"]] + kp[:, k["right_ear"]]) / 2] +
                       [kp[:, k[n]] for n in ("left_wrist", "right_wrist", "left_ankle", "right_ankle")], axis=1)
        ec = np.stack([np.minimum(kc[:, k["left_ear"]], kc[:, k["right_ear"]])] +
                      [kc[:, k[n]] for n in ("left_wrist", "right_wrist", "left_ankle", "right_ankle")], axis=1)
        views.append((eff, ec, kp, kc))
    wrong = np.zeros(4, int)
    for a, b in itertools.combinations(range(4), 2):
        g = full.subset([T.CAMERAS[a], T.CAMERAS[b]])
        E, C, K, KC = (np.stack([views[a][f], views[b][f]]) for f in range(4))
        px, _ = limb_points(E, C, K, KC)
        tp = g.project(truth)
        swapped = left_right_of_views(g, E, C, K, KC, trunk_apart=True, track_max_px=15.0).swapped
        for v in range(2):
            for gi, grp in enumerate(LIMB_SWAP_GROUPS_APART):   # arm, leg below, shoulders, hips
                left, right = [q[0] for q in grp], [q[1] for q in grp]
                straight = np.nanmean(np.linalg.norm(px[v][:, left + right] - tp[v][:, left + right], axis=-1), axis=1)
                crossed = np.nanmean(np.linalg.norm(px[v][:, left + right] - tp[v][:, right + left], axis=-1), axis=1)
                # the shoulders' and hips' labels in a view that sees them one behind the other (a side
                # view: 2-7 px apart) are the detector's noise, not a swap: judged where 15 px apart or more
                apart = np.linalg.norm(tp[v][:, left] - tp[v][:, right], axis=-1).min(axis=1)
                seen_apart = apart >= 15 if gi >= 2 else True
                wrong[gi] += int((((crossed < straight) != swapped[v, :, gi]) & seen_apart).sum())
    print("limb-frames decided wrong (arms below the shoulders, legs below the hips, shoulders, hips):", wrong)
    assert wrong[:2].sum() <= 60 and wrong[2:].sum() <= 40, wrong


@pytest.fixture(scope="module")
def walk_run(tmp_path_factory, request):
    shared = request.getfixturevalue("shared_data")
    pytest.importorskip("mediapipe", reason="the pose extra (mediapipe) is not installed")
    clip = shared / "render" / "walk"
    if not (clip / "truth.csv").exists():
        pytest.skip(f"the rendered walk is not at {clip}")
    return T.run_pair(clip, ("cam1", "cam2"), "video", tmp_path_factory.mktemp("truth"))


def test_the_video_graph_on_the_walk_against_the_truth(walk_run):
    r = walk_run
    assert r["status"] == 0 and r["frames_out"] == 120
    b = r["budget"]["bvh"]
    # Far from today's figures (worst median 41 mm, p95 166 mm after the offset), and from before (237 mm)
    for p in POINTS:
        assert b[p]["median_offset"] <= 60.0, (p, b[p])
        assert b[p]["p95_offset"] <= 260.0, (p, b[p])
        assert b[p]["given"] == 1.0, p                      # every frame has every joint
        assert r["coverage"][p] >= 0.7, (p, r["coverage"][p])
    # the stages do not undo what the detector gave: the hands and elbows near the plain DLT's median
    dlt = r["budget"]["plain DLT"]
    for p in ("LeftHand", "RightHand", "LeftElbow", "RightElbow"):
        assert b[p]["median"] <= dlt[p]["median"] + 15.0, (p, b[p]["median"], dlt[p]["median"])
    assert set(r["budget"]) == {"plain DLT", "triangulate", "outliers", "scaler", "lengths", "spline", "ik",
                                "limits", "bvh"}
    assert all(2.0 < d["median_px"] < 8.0 for d in r["detector"].values()), r["detector"]
    assert r["angles"]["trunk lean"] < 8.0 and r["angles"]["knee flexion"] < 20.0, r["angles"]
    # the angles stage by stage (bench/angles.py): every stage's, and the stages no worse than the
    # plain DLT at the elbow (today 8.5° against 15.2)
    assert set(r["angles_stages"]) == {n for n, _ in T.FULL_STAGES}
    assert r["angles"]["elbow flexion"] <= r["angles_dlt"]["elbow flexion"] + 2.0, (r["angles"], r["angles_dlt"])
    assert all(abs(v) < 0.2 for v in r["bones"].values()), r["bones"]
