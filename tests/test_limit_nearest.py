"""The no-lag limit stage's nearest rotation inside the limits (motion.body.full.nearest_within_limits,
limit_and_refit_full's ``nearest``; graphs/live_fast.yaml's limits): a rejected joint at a live window's
newest frame, with no frame after it to re-fit it from, is set at the nearest pose its range allows and the
limb stays at its keypoints, where holding the last kept angles leaves it behind."""
from __future__ import annotations

import json

import numpy as np
from scipy.spatial.transform import Rotation

from motion.body.full import (FULL_BODY_LIMITS, HUMANOID_JOINTS, HUMANOID_PARENTS, LIMB_KEYPOINTS,
                              check_full_body_limits, estimate_full_body, euler_zxy_matrix, full_body_fk,
                              limit_and_refit_full, nearest_within_limits, solve_full_body)
from msgs.types import Flag

J = {n: i for i, n in enumerate(HUMANOID_JOINTS)}


def _walk(shared_data):
    """(stamps, root, rotations, valid, body) of the rendered walk's true joints solved (motion.body.full)."""
    data = np.genfromtxt(shared_data / "render" / "walk" / "truth.csv", delimiter=",", names=True)
    kp = np.stack([np.stack([data[f"{n}{c}"] for c in "XYZ"], axis=1) for n in LIMB_KEYPOINTS], axis=1)
    ok = np.ones(kp.shape[:2], bool)
    body = estimate_full_body(kp, ok, names=LIMB_KEYPOINTS)
    pose = solve_full_body(kp, ok, body, names=LIMB_KEYPOINTS)
    return data["time"], pose.root_position, pose.rotations, pose.valid, body


def _newest(t, rot, valid, i, **kw):
    """limit_and_refit_full as the live stage with no lag runs it: the 0.5 s up to frame i, that frame used."""
    w = slice(max(0, i - 15), i + 1)
    needed = np.zeros(w.stop - w.start, bool)
    needed[-1] = True
    out, ok, flags = limit_and_refit_full(t[w], rot[w], valid[w], needed=needed, refit_unposed=False, **kw)
    return out[-1], ok[-1], flags[-1]


def _bent_the_other_way(rot, i):
    """rot with frame i's left leg bent the other way: the knee's angle negated, the thigh turned half a
    turn about itself (the same knee and ankle; the solver's other way to bend, as its twist hysteresis
    can keep it)."""
    bad = rot.copy()
    thigh = euler_zxy_matrix(rot[i, J["LeftUpLeg"]][None])[0]
    half = 2.0 * np.outer([0.0, -1.0, 0.0], [0.0, -1.0, 0.0]) - np.eye(3)      # half a turn about the thigh
    z, x, y = Rotation.from_matrix(thigh @ half).as_euler("ZXY", degrees=True)
    bad[i, J["LeftUpLeg"]] = [z, x, y]
    bad[i, J["LeftLeg"], 1] = -rot[i, J["LeftLeg"], 1]
    return bad


def _world(rot):
    loc = euler_zxy_matrix(rot[None])[0]
    w = np.empty_like(loc)
    for j, p in enumerate(HUMANOID_PARENTS):
        w[j] = loc[j] if p < 0 else w[p] @ loc[j]
    return w


def test_the_nearest_rotation_is_inside_the_limits_and_leaves_what_was_inside():
    rng = np.random.default_rng(7)
    rot = rng.uniform(-180.0, 180.0, (500, len(HUMANOID_JOINTS), 3))
    for h in ("LeftForeArm", "RightForeArm"):    # hinges turn about their one axis (motion.body.full.HINGE_CHANNEL)
        rot[:, J[h], :2] = 0.0
    for h in ("LeftLeg", "RightLeg"):
        rot[:, J[h], [0, 2]] = 0.0
    inside = check_full_body_limits(rot)
    out, ok = nearest_within_limits(rot, ~inside)
    assert ok[~inside].all() and not ok[inside].any()
    assert check_full_body_limits(out).all()
    same, _ = nearest_within_limits(rot, inside)
    np.testing.assert_allclose(same, rot, atol=1e-9)       # a joint inside its range is its own nearest


def test_an_upper_arm_through_the_chest_is_turned_out_to_the_cones_edge_the_least_way():
    """The left upper arm 10° from straight medial (its forbidden cone is 25°): set on the cone's edge,
    in the plane through the cone's axis and the arm (the least turn), its twist kept."""
    rot = np.zeros((1, len(HUMANOID_JOINTS), 3))
    rot[0, J["LeftArm"]] = [170.0, 0.0, 0.0]      # +X turned 170° about Z: 10° from -X, towards +Y
    which = np.zeros(rot.shape[:2], bool)
    which[0, J["LeftArm"]] = True
    assert not check_full_body_limits(rot)[0, J["LeftArm"]]
    out, ok = nearest_within_limits(rot, which)
    assert ok[0, J["LeftArm"]]
    v = euler_zxy_matrix(out[0, J["LeftArm"]][None])[0] @ np.array([1.0, 0.0, 0.0])
    assert abs(np.degrees(np.arccos(-v[0])) - 25.0) < 0.01 and abs(v[2]) < 1e-9 and v[1] > 0


def test_a_knee_bent_the_wrong_way_at_the_newest_frame_keeps_the_foot_where_the_ik_put_it(shared_data):
    """The rendered walk's truth solved; in a frame with the left knee bent more than 60°, the leg given the
    other way to bend (the knee backwards, the thigh turned half a turn: the same knee and ankle, as a
    detector's wrong branch gives). Rejected at a live window's newest frame: with `nearest`, the leg is
    bent the right way again, valid, its knee and ankle where the truth's are; held at its last kept
    angles (the default) it lags the walk."""
    t, root, rot, valid, body = _walk(shared_data)
    sign = np.sign(np.median(rot[:, J["LeftLeg"], 1]))
    i = int(np.flatnonzero(sign * rot[:, J["LeftLeg"], 1] > 60.0)[0])
    assert i > 5
    bad = _bent_the_other_way(rot, i)
    X0 = full_body_fk(root[i:i + 1], rot[i:i + 1], body)[0]
    np.testing.assert_allclose(full_body_fk(root[i:i + 1], bad[i:i + 1], body)[0], X0, atol=1e-9)
    near, ok, flags = _newest(t, bad, valid, i, nearest=True)
    held, held_ok, _ = _newest(t, bad, valid, i)
    assert flags[J["LeftLeg"]] == Flag.JOINT_LIMIT and ok[J["LeftLeg"]] and ok[J["LeftUpLeg"]]
    assert check_full_body_limits(near[None])[0].all()
    knee, ankle = J["LeftLeg"], J["LeftFoot"]
    X = full_body_fk(root[i:i + 1], near[None], body)[0]
    assert np.linalg.norm(X[[knee, ankle]] - X0[[knee, ankle]], axis=1).max() < 1e-6
    assert not held_ok[J["LeftLeg"]]
    Xh = full_body_fk(root[i:i + 1], held[None], body)[0]
    assert np.linalg.norm(Xh[ankle] - X0[ankle]) > 0.02


def test_a_clavicle_rejected_at_the_newest_frame_leaves_the_arm_pointing_where_the_ik_put_it(shared_data):
    """The rendered walk's truth solved; at one frame the right clavicle swung 80° (past its 45°), the arm
    under it as the IK solved it. With `nearest` the clavicle is brought inside its range (valid) and the
    arm keeps the IK's world rotation, its elbow bend included: the hand moves with the shoulder point
    only. Held, the clavicle's last kept angles (the default)."""
    t, root, rot, valid, body = _walk(shared_data)
    i = 60
    bad = rot.copy()
    bad[i, J["RightShoulder"]] = [0.0, 0.0, 80.0]
    assert not check_full_body_limits(bad[i:i + 1])[0, J["RightShoulder"]]
    near, ok, flags = _newest(t, bad, valid, i, nearest=True)
    assert flags[J["RightShoulder"]] == Flag.JOINT_LIMIT and ok[J["RightShoulder"]]
    assert check_full_body_limits(near[None])[0].all()
    w0, w = _world(bad[i]), _world(near)
    for joint in ("RightArm", "RightForeArm"):
        np.testing.assert_allclose(w[J[joint]], w0[J[joint]], atol=1e-9)
    X0 = full_body_fk(root[i:i + 1], bad[i:i + 1], body)[0]
    X = full_body_fk(root[i:i + 1], near[None], body)[0]
    shoulder, hand = J["RightArm"], J["RightHand"]
    np.testing.assert_allclose(X[hand] - X[shoulder], X0[hand] - X0[shoulder], atol=1e-9)


def test_the_fast_graphs_limit_stage_sets_a_rejected_limb_at_its_nearest_pose(shared_data):
    """graphs/live_fast.yaml's limits node itself, fed the walk's solved truth frame by frame with the
    left leg bent the other way in one frame: that frame leaves valid, inside the limits, its knee and
    ankle where they came (nearest); no other frame rejected."""
    from bus.harness import feed_edge
    from nodes.ik_solver import body_pose_frame
    from tests.conftest import ROOT

    t, root, rot, valid, body = _walk(shared_data)
    sign = np.sign(np.median(rot[:, J["LeftLeg"], 1]))
    i = int(np.flatnonzero(sign * rot[:, J["LeftLeg"], 1] > 60.0)[0])
    n = i + 10
    bad = _bent_the_other_way(rot, i)[:n]
    text = json.dumps({"full_body": body.to_dict()}, sort_keys=True)
    msgs = [body_pose_frame(t[k:k + 1], root[k:k + 1], bad[k:k + 1], valid[k:k + 1],
                            np.zeros((1, len(HUMANOID_JOINTS)), np.uint8), text) for k in range(n)]
    for k, m in enumerate(msgs):
        m.seq = k
    run = feed_edge(ROOT / "graphs" / "live_fast.yaml", "limits", {"body": msgs})
    out = run.outputs["body"]
    assert len(out) == n
    r = np.concatenate([np.asarray(m.rotations) for m in out])
    ok = np.concatenate([np.asarray(m.valid) for m in out])
    flags = np.concatenate([np.asarray(m.flags) for m in out])
    assert flags[i, J["LeftLeg"]] == Flag.JOINT_LIMIT and ok[i, J["LeftLeg"]] and (ok[i] == valid[i]).all()
    assert check_full_body_limits(r[i:i + 1])[0].all()
    # bent the other way (the thigh half a turn about itself): the knee and ankle where the IK put them
    X0, X = (full_body_fk(root[i:i + 1], x[i:i + 1], body)[0] for x in (bad, r))
    assert np.linalg.norm(X[[J["LeftLeg"], J["LeftFoot"]]] - X0[[J["LeftLeg"], J["LeftFoot"]]], axis=1).max() < 1e-6
    keep = np.ones(n, bool)
    keep[i] = False
    assert (flags[keep] != Flag.JOINT_LIMIT).all()


def test_the_stagger_bench_detects_each_view_on_alternate_frames_and_predicts_the_others(shared_data):
    """bench/live_stagger.py on the rendered walk's logged landmarks: each view keeps its own detections on
    its frames; between them, the interpolated view is the midpoint of its detections either side and the
    linear one extrapolates its last two; staggering costs the triangulation something without delay."""
    from bench.live_stagger import staggered, triangulated
    from bench import truth
    from motion.capture.multiview import load_camera_group

    root = shared_data / "render" / "walk"
    lm = np.stack([np.load(root / "mediapipe" / f"{v}.npy") for v in ("cam1", "cam2")])
    mid, lin = staggered(lm, "interpolated"), staggered(lm, "linear")
    np.testing.assert_array_equal(mid[0, ::2], lm[0, ::2])
    np.testing.assert_array_equal(mid[1, 1::2], lm[1, 1::2])
    np.testing.assert_allclose(mid[0, 5, :, :2], 0.5 * (lm[0, 4, :, :2] + lm[0, 6, :, :2]))
    np.testing.assert_allclose(lin[1, 6, :, :2], lm[1, 5, :, :2] + 0.5 * (lm[1, 5, :, :2] - lm[1, 3, :, :2]))
    assert np.isnan(mid[1, 0]).all()          # the second view's first frame: nothing detected before it
    group = load_camera_group(root / "calib.yaml").subset(["cam1", "cam2"])
    gt = truth.load_truth(root)
    err = {m: np.mean([s["median_offset"] for s in truth.point_scores(triangulated(group, x), gt,
                                                                       truth.body_frames(gt)).values()])
           for m, x in (("every", lm), ("linear", lin), ("hold", staggered(lm, "hold")))}
    assert err["every"] < err["linear"] < err["hold"]
