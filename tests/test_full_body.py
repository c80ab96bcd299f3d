"""The full-body skeleton: solver round trip, lengths over a take, missing points, limits, continuity."""
from __future__ import annotations

import numpy as np
import pytest

from motion.body.full import (BODY_POINTS, FULL_BODY_LIMITS, HUMANOID_JOINTS, HUMANOID_PARENTS, KEYPOINTS,
                              LIMB_KEYPOINTS, FullBody, FullBodyError, check_full_body_limits,
                              estimate_full_body, euler_zxy_matrix, full_body_fk, full_body_keypoints, keypoints_from_limbs,
                              fit_limb_angle, limit_and_refit_full, rotation_difference_deg, solve_full_body,
                              solve_live)
from motion.body.model import EFFECTORS
from msgs.types import Flag
from tests.conftest import ROOT, clip_tracks

J = {n: i for i, n in enumerate(HUMANOID_JOINTS)}
BODY = FullBody(hip_half_width=0.1, lumbar=0.11, chest=0.17, upper_chest=0.23, neck=0.19, shoulder_half_width=0.19,
                left_upper_arm=0.30, right_upper_arm=0.29, left_forearm=0.26, right_forearm=0.255,
                left_thigh=0.45, right_thigh=0.44, left_shin=0.43, right_shin=0.435)
HINGES = ("LeftForeArm", "RightForeArm", "LeftLeg", "RightLeg")


def synthetic_take(n=80, fps=30.0):
    """A walk-like pose sequence with known angles: every joint moving, limbs bent 12-60°."""
    t = np.arange(n) / fps
    w = 2 * np.pi * 0.8 * t
    rot = np.zeros((n, len(HUMANOID_JOINTS), 3))

    def wave(*amp):
        return np.stack([a + b * np.sin(w + k) for k, (a, b) in enumerate(zip(amp[::2], amp[1::2]))], axis=1)

    root = np.stack([0.05 * np.sin(w), 0.95 + 0.02 * np.cos(2 * w), 1.2 * t], axis=1)
    rot[:, J["Hips"]] = wave(0, 4, 5, 6, 10, 15)
    rot[:, J["Spine"]] = wave(0, 3, 12, 5, 0, 6)
    rot[:, J["Chest"]] = wave(0, 2, 8, 4, 0, 8)
    rot[:, J["Neck"]] = wave(0, 4, -6, 3, 0, 5)
    rot[:, J["Head"]] = wave(0, 8, 5, 8, 0, 20)
    rot[:, J["LeftArm"]] = wave(-75, 8, 0, 20, 5, 10)
    rot[:, J["RightArm"]] = wave(75, 8, 0, -20, -5, 10)
    rot[:, J["LeftForeArm"], 2] = -(30 + 18 * np.sin(w))
    rot[:, J["RightForeArm"], 2] = 30 + 18 * np.cos(w)
    rot[:, J["LeftUpLeg"]] = wave(3, 4, -10, 25, 5, 5)
    rot[:, J["RightUpLeg"]] = wave(-3, 4, -10, -25, -5, 5)
    rot[:, J["LeftLeg"], 1] = 35 + 23 * np.sin(w)
    rot[:, J["RightLeg"], 1] = 35 + 23 * np.cos(w)
    return t, root, rot


@pytest.mark.parametrize("limbs", ["points", "reach", "fit"])
def test_synthetic_body_round_trips_exactly(limbs):
    _, root, rot = synthetic_take()
    kp = full_body_keypoints(root, rot, BODY)
    # the default shrinks a chest bend of a few degrees (the bend of noise): about a millimetre off
    soft = solve_full_body(kp, np.ones(kp.shape[:2], bool), BODY, limbs=limbs)
    assert np.abs(full_body_keypoints(soft.root_position, soft.rotations, BODY) - kp).max() < 2e-3
    pose = solve_full_body(kp, np.ones(kp.shape[:2], bool), BODY, limbs=limbs, spine_soft_bend_deg=0.0)
    assert pose.valid.all() and (pose.flags == Flag.OK).all()
    again = full_body_keypoints(pose.root_position, pose.rotations, BODY)
    assert np.abs(again - kp).max() < 1e-9
    # The hinges' angles are the input's; the pelvis's left axis is the input's (its up is the trunk's).
    for h in HINGES:
        assert np.abs(pose.rotations[:, J[h]] - rot[:, J[h]]).max() < 1e-8, h
    assert np.allclose(euler_zxy_matrix(pose.rotations[:, J["Hips"]])[:, :, 0],
                       euler_zxy_matrix(rot[:, J["Hips"]])[:, :, 0], atol=1e-12)
    # The lengths are held: each joint's distance from its parent is its rest offset's.
    pos = full_body_fk(pose.root_position, pose.rotations, BODY)
    offsets = BODY.rest_offsets()
    for j, name in enumerate(HUMANOID_JOINTS[1:], start=1):
        d = np.linalg.norm(pos[:, j] - pos[:, HUMANOID_PARENTS[j]], axis=1)
        assert np.abs(d - np.linalg.norm(offsets[name])).max() < 1e-12, name
    # Solving the solution's own keypoints gives the same angles.
    twice = solve_full_body(again, np.ones(kp.shape[:2], bool), BODY, limbs=limbs, spine_soft_bend_deg=0.0)
    assert np.abs(rotation_difference_deg(twice.rotations, pose.rotations)).max() < 1e-6



LIMB_POINTS = ("LeftElbow", "RightElbow", "LeftKnee", "RightKnee", "LeftHand", "RightHand", "LeftFoot", "RightFoot")


@pytest.mark.parametrize("noise_m", [0.005, 0.02])
def test_fit_limbs_are_nearest_their_keypoints_with_noise(noise_m):
    """limbs="fit": with noisy keypoints (the lengths no longer fit them), the elbows, knees, hands and
    feet are together nearer their keypoints (summed squared distance) than either analytic rule
    puts them, frame by frame and limb by limb never farther."""
    _, root, rot = synthetic_take()
    kp = full_body_keypoints(root, rot, BODY)
    noisy = kp + np.random.default_rng(7).normal(0.0, noise_m, kp.shape)
    valid = np.ones(kp.shape[:2], bool)
    idx = [KEYPOINTS.index(k) for k in LIMB_POINTS]
    sq = {}
    for limbs in ("points", "reach", "fit"):
        pose = solve_full_body(noisy, valid, BODY, limbs=limbs)
        got = full_body_keypoints(pose.root_position, pose.rotations, BODY)
        sq[limbs] = np.sum((got - noisy)[:, idx] ** 2, axis=2)   # (N, 8)
    per_limb = {k: v[:, :4] + v[:, 4:] for k, v in sq.items()}  # middle + end, per limb and frame
    for other in ("points", "reach"):
        assert sq["fit"].sum() < sq[other].sum(), other
        assert (per_limb["fit"] <= per_limb[other] + 1e-12).all(), other
    # and the hands and feet nearer than "points" puts them, the elbows and knees nearer than "reach"
    assert sq["fit"][:, 4:].sum() < sq["points"][:, 4:].sum() and sq["fit"][:, :4].sum() < sq["reach"][:, :4].sum()


def test_fit_limb_angle_is_the_least_squares_angle():
    """fit_limb_angle against a fine search of the same cost (middle and end, the lengths held)."""
    rng = np.random.default_rng(3)
    n, l1, l2 = 400, 0.30, 0.26
    m_along, m_across, end = rng.uniform(-0.1, 0.35, n), rng.uniform(0.0, 0.3, n), rng.uniform(0.05, 0.6, n)
    phi = fit_limb_angle(m_along, m_across, end, l1, l2)

    def cost(a):
        elbow = l1 * np.stack([np.cos(a), np.sin(a)], axis=-1)
        tip = np.stack([end, np.zeros(n)], axis=-1)[:, None] if np.ndim(a) == 2 else np.stack([end, np.zeros(n)], -1)
        m = np.stack([m_along, m_across], axis=-1)[:, None] if np.ndim(a) == 2 else np.stack([m_along, m_across], -1)
        to_tip = np.linalg.norm(tip - elbow, axis=-1)
        return np.sum((elbow - m) ** 2, axis=-1) + (to_tip - l2) ** 2

    search = cost(np.broadcast_to(np.linspace(0.0, np.pi, 20001), (n, 20001))).min(axis=1)
    assert (cost(phi) <= search + 1e-9).all()
    # keypoints that fit the lengths: the exact angle
    a0 = rng.uniform(0.2, 2.5, n)
    elbow = l1 * np.stack([np.cos(a0), np.sin(a0)], axis=1)
    b = rng.uniform(0.0, np.pi, n)
    tip = elbow + l2 * np.stack([np.cos(b), np.sin(b)], axis=1)
    ang = np.arctan2(tip[:, 1], tip[:, 0])           # rotate so the tip lies on the along axis
    c, s = np.cos(-ang), np.sin(-ang)
    e_rot = np.stack([c * elbow[:, 0] - s * elbow[:, 1], s * elbow[:, 0] + c * elbow[:, 1]], axis=1)
    e_rot[:, 1] = np.abs(e_rot[:, 1])
    exact = fit_limb_angle(e_rot[:, 0], e_rot[:, 1], np.linalg.norm(tip, axis=1), l1, l2)
    assert np.abs(exact - np.arctan2(e_rot[:, 1], e_rot[:, 0])).max() < 1e-9
    assert np.isnan(fit_limb_angle(np.array([np.nan]), np.array([0.1]), np.array([0.3]), l1, l2)).all()

def test_fk_puts_joints_at_their_keypoints():
    _, root, rot = synthetic_take(10)
    pos = full_body_fk(root, rot, BODY)
    kp = full_body_keypoints(root, rot, BODY)
    assert np.allclose(pos[:, J["Hips"]], 0.5 * (kp[:, KEYPOINTS.index("LeftHip")] + kp[:, KEYPOINTS.index("RightHip")]))
    assert np.allclose(pos[:, J["Neck"]], 0.5 * (kp[:, KEYPOINTS.index("LeftShoulder")]
                                                 + kp[:, KEYPOINTS.index("RightShoulder")]))
    assert np.allclose(pos[:, J["LeftForeArm"]], kp[:, KEYPOINTS.index("LeftElbow")])
    assert np.allclose(pos[:, J["RightFoot"]], kp[:, KEYPOINTS.index("RightFoot")])
    # The rest pose: a T-pose facing +Z, left arm along +X, legs down.
    rest = full_body_fk(np.zeros((1, 3)), np.zeros((1, len(HUMANOID_JOINTS), 3)), BODY)[0]
    assert rest[J["LeftHand"], 0] > rest[J["LeftArm"], 0] > 0 > rest[J["RightHand"], 0]
    assert np.allclose(rest[J["LeftHand"], 1:], rest[J["LeftArm"], 1:])
    assert rest[J["LeftFoot"], 1] < rest[J["LeftLeg"], 1] < 0 < rest[J["Head"], 1]


def test_estimate_measures_the_lengths_of_a_take():
    _, root, rot = synthetic_take()
    kp = full_body_keypoints(root, rot, BODY)
    est = estimate_full_body(kp, np.ones(kp.shape[:2], bool))
    for f in ("hip_half_width", "shoulder_half_width", "neck", "left_upper_arm", "right_upper_arm", "left_forearm",
              "right_forearm", "left_thigh", "right_thigh", "left_shin", "right_shin"):
        assert getattr(est, f) == pytest.approx(getattr(BODY, f), abs=1e-9), f
        assert f in est.measured
    trunk = est.lumbar + est.chest + est.upper_chest
    assert trunk == pytest.approx(BODY.lumbar + BODY.chest + BODY.upper_chest, rel=0.03)   # the spine bends
    assert "head" not in est.measured and "hand" not in est.measured
    assert FullBody.from_dict(est.to_dict()) == est


def test_a_limb_never_seen_takes_the_prior_scaled_and_says_so():
    _, root, rot = synthetic_take()
    kp = full_body_keypoints(root, rot, BODY)
    keep = [k for k in KEYPOINTS if k not in ("LeftElbow", "LeftHand")]
    idx = [KEYPOINTS.index(k) for k in keep]
    prior = FullBody()
    est = estimate_full_body(kp[:, idx], np.ones((len(kp), len(idx)), bool), names=keep, prior=prior)
    assert "left_upper_arm" not in est.measured and "left_forearm" not in est.measured
    # the other side's measured bones stand in for an unseen side
    assert est.left_upper_arm == pytest.approx(BODY.right_upper_arm)
    # with both arms unseen the prior is scaled by the measured bones' median ratio
    keep2 = [k for k in keep if k not in ("RightElbow", "RightHand")]
    idx2 = [KEYPOINTS.index(k) for k in keep2]
    est2 = estimate_full_body(kp[:, idx2], np.ones((len(kp), len(idx2)), bool), names=keep2, prior=prior)
    ratios = [getattr(est2, f) / getattr(prior, f) for f in est2.measured]
    assert not {"left_upper_arm", "right_upper_arm", "left_forearm", "right_forearm"} & set(est2.measured)
    assert est2.right_forearm / prior.right_forearm == pytest.approx(np.median(
        [r for f, r in zip(est2.measured, ratios) if f not in ("lumbar", "chest", "upper_chest")] + [ratios[1]]), rel=0.05)
    assert est2.head / prior.head == pytest.approx(est2.right_forearm / prior.right_forearm)
    # ... and the solver still places the unseen arm (from the rest pose), flagged
    pose = solve_full_body(kp[:, idx2], np.ones((len(kp), len(idx2)), bool), est2, names=keep2)
    assert (pose.flags[:, J["LeftForeArm"]] == Flag.MISSING).all() and not pose.valid[:, J["LeftForeArm"]].any()
    assert np.isfinite(pose.rotations).all()


def test_missing_points_hold_the_joint_and_flag_it_never_zero():
    _, root, rot = synthetic_take()
    kp = full_body_keypoints(root, rot, BODY)
    valid = np.ones(kp.shape[:2], bool)
    gone = slice(20, 26)
    valid[gone, KEYPOINTS.index("LeftHand")] = False        # the wrist: the elbow's flexion is held
    valid[gone, KEYPOINTS.index("RightKnee")] = False       # the knee: the hip's swivel is held
    valid[40, KEYPOINTS.index("LeftHip")] = False           # a hip: the pelvis is held
    valid[50:53, KEYPOINTS.index("LeftEar")] = False        # an ear: the head is held
    kp = np.where(valid[..., None], kp, np.nan)
    pose = solve_full_body(kp, valid, BODY)
    assert np.isfinite(pose.rotations).all() and np.isfinite(pose.root_position).all()
    for joint, frames in (("LeftForeArm", gone), ("RightUpLeg", gone), ("Hips", [40]), ("Head", slice(50, 53))):
        assert (pose.flags[frames, J[joint]] == Flag.MISSING).all(), joint
        assert not pose.valid[frames, J[joint]].any(), joint
    held = pose.rotations[gone, J["LeftForeArm"]]
    assert np.allclose(held[:3], pose.rotations[19, J["LeftForeArm"]]) and np.allclose(held[3:], pose.rotations[26, J["LeftForeArm"]])
    # the pelvis of a frame between two that see their hips: between those two (not held from one)
    assert np.allclose(pose.root_position[40], (pose.root_position[39] + pose.root_position[41]) / 2)
    # the right leg still reaches its seen ankle; the knee is where the held swivel puts it
    pos = full_body_fk(pose.root_position, pose.rotations, BODY)
    assert np.abs(pos[gone, J["RightFoot"]] - kp[gone, KEYPOINTS.index("RightFoot")]).max() < 1e-9
    # other joints in those frames are solved as usual
    assert pose.valid[gone, J["RightForeArm"]].all() and pose.valid[40, J["LeftForeArm"]]


def test_a_pelvis_unseen_between_two_seen_frames_is_interpolated_not_held():
    """The walk's cam1+cam3 lost both hips for 18 frames (0.6 s) while the knees and ankles were seen:
    the pelvis held from the nearer seen frame put the legs solved from those knees and ankles on a
    pelvis 0.2-0.4 m behind the walker (knee flexion 27 degrees RMSE there against 9 elsewhere).
    Between two frames that see the hips the pelvis is interpolated (still invalid, flagged)."""
    _, root, rot = synthetic_take()                      # walking 1.2 m/s
    kp = full_body_keypoints(root, rot, BODY)
    valid = np.ones(kp.shape[:2], bool)
    gap = slice(30, 48)
    valid[gap, [KEYPOINTS.index("LeftHip"), KEYPOINTS.index("RightHip")]] = False
    pose = solve_full_body(np.where(valid[..., None], kp, np.nan), valid, BODY)
    assert not pose.valid[gap, J["Hips"]].any() and (pose.flags[gap, J["Hips"]] == Flag.MISSING).all()
    assert pose.valid[gap, J["LeftLeg"]].all() and pose.valid[gap, J["RightLeg"]].all()
    got, truth = full_body_fk(pose.root_position, pose.rotations, BODY), full_body_fk(root, rot, BODY)
    off = {j: np.linalg.norm(got[gap, J[j]] - truth[gap, J[j]], axis=-1).max()
           for j in ("Hips", "LeftLeg", "RightLeg", "LeftFoot", "RightFoot")}
    # held: the pelvis 0.37 m off, the knees 0.24 and 0.22 m, the left foot 0.23 m, the knees' flexion 53 and 35 degrees
    assert off["Hips"] < 0.05 and off["LeftLeg"] < 0.05 and off["RightLeg"] < 0.05, off
    assert off["LeftFoot"] < 0.03 and off["RightFoot"] < 0.03, off
    for knee in ("LeftLeg", "RightLeg"):
        assert np.abs(pose.rotations[gap, J[knee], 1] - rot[gap, J[knee], 1]).max() < 10.0, knee
    # the frames that see the hips: the pelvis and legs exactly
    seen, legs = np.r_[0:30, 48:len(kp)], [J[j] for j in ("Hips", "LeftLeg", "RightLeg", "LeftFoot", "RightFoot")]
    assert np.abs(got[seen][:, legs] - truth[seen][:, legs]).max() < 1e-9


@pytest.mark.parametrize("call, message", [
    (lambda kp, v: solve_full_body(kp[:, :5], v, BODY), r"points must be \(N, 16, 3\)"),
    (lambda kp, v: solve_full_body(kp, v[:, :3], BODY), r"valid must be"),
    (lambda kp, v: solve_full_body(kp, v, BODY, names=KEYPOINTS[:-1] + ("Tail",)), r"names has unknown point"),
    (lambda kp, v: solve_full_body(kp, v, BODY, names=KEYPOINTS[:-1] + ("Nose",)), r"names lists \['Nose'\]"),
    (lambda kp, v: solve_full_body(kp, v, {"neck": 0.2}), r"body must be a FullBody"),
    (lambda kp, v: solve_full_body(kp, v, BODY, limbs="ik"), r"limbs must be one of"),
    (lambda kp, v: solve_full_body(kp, v, BODY, swivel_full_bend_deg=-1), r"swivel_full_bend_deg must be"),
    (lambda kp, v: estimate_full_body(kp[..., :2], v), r"points must be"),
    (lambda kp, v: estimate_full_body(kp, np.zeros_like(v)), r"no bone is seen"),
    (lambda kp, v: full_body_fk(np.zeros((4, 3)), np.zeros((4, 18, 3)), BODY), r"rotations must be \(N, 19, 3\)"),
    (lambda kp, v: full_body_fk(np.zeros((3, 3)), np.zeros((4, 19, 3)), BODY), r"root_position must be \(4, 3\)"),
    (lambda kp, v: FullBody(neck=-0.1), r"FullBody.neck must be a positive"),
    (lambda kp, v: FullBody.from_dict({"neck": 0.2}), r"missing field"),
    (lambda kp, v: FullBody.from_dict({**FullBody().to_dict(), "tail": 1.0}), r"unknown field"),
    (lambda kp, v: limit_and_refit_full(np.arange(3.0), np.zeros((4, 19, 3)), np.ones((4, 19))), r"stamps must be"),
])
def test_bad_input_is_named(call, message):
    _, root, rot = synthetic_take(4)
    kp = full_body_keypoints(root, rot, BODY)
    with pytest.raises(FullBodyError, match=message):
        call(kp, np.ones(kp.shape[:2], bool))


def _backwards(joint, channel, value):
    _, root, rot = synthetic_take(30)
    rot[:, J[joint]] = 0.0
    rot[:, J[joint], channel] = value
    kp = full_body_keypoints(root, rot, BODY)
    return solve_full_body(kp, np.ones(kp.shape[:2], bool), BODY)


@pytest.mark.parametrize("joint, channel, value", [
    ("LeftLeg", 1, -30.0), ("RightLeg", 1, -40.0), ("LeftForeArm", 2, 35.0), ("RightForeArm", 2, -35.0)])
def test_limits_reject_an_elbow_or_knee_bent_backwards(joint, channel, value):
    pose = _backwards(joint, channel, value)
    ok = check_full_body_limits(pose.rotations)
    assert not ok[:, J[joint]].any(), f"{joint} bent {value}° the wrong way passed"
    others = [j for j in range(len(HUMANOID_JOINTS)) if j != J[joint]]
    assert ok[:, others].all()
    # the same limb bent the right way passes
    assert check_full_body_limits(_backwards(joint, channel, -value).rotations)[:, J[joint]].all()


def _world_rotations(rotations) -> np.ndarray:
    """(N, J, 3, 3) each joint's world rotation of local Z, X, Y rotations (N, J, 3)."""
    loc = euler_zxy_matrix(rotations)
    w = np.empty_like(loc)
    for j, p in enumerate(HUMANOID_PARENTS):
        w[:, j] = loc[:, j] if p < 0 else w[:, p] @ loc[:, j]
    return w


def test_limit_and_refit_bridges_rejected_frames():
    t, root, rot = synthetic_take(60)
    kp = full_body_keypoints(root, rot, BODY)
    pose = solve_full_body(kp, np.ones(kp.shape[:2], bool), BODY)
    bad = pose.rotations.copy()
    bad[30:33, J["LeftLeg"], 1] = -50.0             # a knee bent backwards for three frames
    out, valid, flags = limit_and_refit_full(t, bad, pose.valid)
    assert (flags[30:33, J["LeftLeg"]] == Flag.JOINT_LIMIT).all()
    assert (flags[30:33, J["LeftUpLeg"]] == Flag.JOINT_LIMIT).all()    # the limb is rejected whole
    assert (flags[:30] == Flag.OK).all() and valid.all()
    assert np.abs(out[30:33, J["LeftLeg"]] - pose.rotations[30:33, J["LeftLeg"]]).max() < 1.0
    assert np.abs(rotation_difference_deg(out[30:33, J["LeftUpLeg"]], pose.rotations[30:33, J["LeftUpLeg"]])).max() < 1.0
    keep = np.ones(len(t), bool)
    keep[30:33] = False
    assert np.array_equal(out[keep], bad[keep])
    # across a gap whose ends are different poses the limb holds the nearer end's, never sweeps
    turned = pose.rotations.copy()
    turned[33:, J["LeftUpLeg"], 2] += 120.0
    turned[30:33, J["LeftLeg"], 1] = -50.0
    out, _, _ = limit_and_refit_full(t, turned, pose.valid)
    w, w0 = _world_rotations(out), _world_rotations(turned)    # held in the world (hold_world)
    assert np.allclose(w[30:32, J["LeftUpLeg"]], w0[29, J["LeftUpLeg"]])
    assert np.allclose(w[32, J["LeftUpLeg"]], w0[33, J["LeftUpLeg"]])
    out, _, _ = limit_and_refit_full(t, turned, pose.valid, hold_world=False)
    assert np.allclose(out[30:32, J["LeftUpLeg"]], turned[29, J["LeftUpLeg"]])
    assert np.allclose(out[32, J["LeftUpLeg"]], turned[33, J["LeftUpLeg"]])
    # a gap longer than max_gap_s stays invalid, held, never zero
    bad[10:30, J["LeftLeg"], 1] = -50.0
    out, valid, flags = limit_and_refit_full(t, bad, pose.valid, max_gap_s=0.2)
    assert not valid[10:33, J["LeftLeg"]].any() and (np.abs(out[10:33, J["LeftLeg"], 1]) > 1.0).all()


def test_limit_and_refit_over_the_needed_frames_only_gives_them_unchanged():
    """Live, only a window's newest frame is published: fitting only the joints that need it there
    gives that frame exactly as the whole fit does, wherever it falls (a joint missing, rejected,
    under a rejected parent, or kept)."""
    t, root, rot = synthetic_take(60)
    kp = full_body_keypoints(root, rot, BODY)
    pose = solve_full_body(kp, np.ones(kp.shape[:2], bool), BODY)
    bad = pose.rotations.copy()
    bad[30:33, J["LeftLeg"], 1] = -50.0             # a knee bent backwards for three frames
    bad[20:24, J["Spine"], 2] = 170.0               # the trunk twisted past its range
    valid = pose.valid.copy()
    valid[40:43, J["RightForeArm"]] = False          # a forearm not seen
    full = limit_and_refit_full(t, bad, valid)
    refitted = 0
    for i in range(len(t)):
        needed = np.zeros(len(t), bool)
        needed[i] = True
        part = limit_and_refit_full(t, bad, valid, needed=needed)
        for a, b in zip(full, part):
            np.testing.assert_array_equal(a[i], b[i])
        refitted += not np.array_equal(full[0], part[0], equal_nan=True)
    assert refitted > 50    # the other frames were left unfitted: the saving is real


def mocap_keypoints(path):
    tracks = clip_tracks(path)
    return tracks, keypoints_from_limbs(tracks.positions, tracks.bases, tracks.middles)


def test_real_clips_pass_the_limits_and_the_solver_meets_their_joints(mocap_clips):
    for path in mocap_clips:
        tracks, kp = mocap_keypoints(path)
        valid = np.ones(kp.shape[:2], bool)
        body = estimate_full_body(kp, valid, names=LIMB_KEYPOINTS)
        assert "left_thigh" in body.measured and "head" not in body.measured
        pose = solve_full_body(kp, valid, body, names=LIMB_KEYPOINTS)
        ok = check_full_body_limits(pose.rotations)
        assert ok.all(), f"{path.name}: {dict((HUMANOID_JOINTS[j], int((~ok[:, j]).sum())) for j in range(19))}"
        got = full_body_keypoints(pose.root_position, pose.rotations, body)[:, :len(LIMB_KEYPOINTS)]
        err = np.linalg.norm(got - kp, axis=2)
        # the rig's bones are rigid: only the neck (several joints in the rig) and a straight limb's
        # swivel (turned towards the zero-twist plane) cost anything
        assert np.median(err) < 5e-4 and err.max() < 0.015, f"{path.name}: {err.max() * 1000:.1f} mm"
        # the head's orientation is not seen in these clips: held at rest and flagged
        assert (pose.flags[:, J["Head"]] == Flag.MISSING).all()


@pytest.mark.parametrize("clip", ["07_03.bvh", "16_15.bvh", "16_36.bvh", "13_32.bvh"])
def test_angles_are_continuous_over_a_clip(mocap_clips, clip):
    """No gimbal trouble and no branch flips in normal poses: at 120 fps no joint's Euler angle
    steps by more than 10° between frames (wrapping counted as continuous)."""
    path = next((p for p in mocap_clips if p.name == clip), None)
    if path is None:
        pytest.skip(f"{clip} not in the shared mocap clips")
    _, kp = mocap_keypoints(path)
    valid = np.ones(kp.shape[:2], bool)
    pose = solve_full_body(kp, valid, estimate_full_body(kp, valid, names=LIMB_KEYPOINTS), names=LIMB_KEYPOINTS)
    step = np.abs(np.diff(pose.rotations, axis=0))
    step = np.minimum(step, 360.0 - step)
    worst = step.max(axis=(0, 2))
    assert worst.max() < 10.0, {HUMANOID_JOINTS[j]: round(float(worst[j]), 1) for j in np.flatnonzero(worst >= 10)}
    assert (np.abs(pose.rotations[:, J["LeftArm"], 1]) < 80).all()   # far from the Z-X-Y lock at X = ±90°


def test_flag_codes_are_the_messages():
    from motion.body import full

    for name in ("OK", "MISSING", "JOINT_LIMIT", "UNREACHABLE", "CLAMPED"):
        assert getattr(full.Flag, name) == getattr(Flag, name)


def test_names_and_limits_cover_the_skeleton():
    assert KEYPOINTS == EFFECTORS + BODY_POINTS and len(KEYPOINTS) == 16
    assert all(HUMANOID_PARENTS[j] < j for j in range(len(HUMANOID_JOINTS)))
    assert set(FULL_BODY_LIMITS) <= set(HUMANOID_JOINTS)
    assert FULL_BODY_LIMITS["RightArm"].forbidden[0][0] == (1.0, 0.0, 0.0)


def test_euler_angles_stay_continuous_through_the_z_x_y_lock():
    from motion.body.full import matrix_euler_zxy

    x = np.linspace(0.0, 170.0, 60)
    rot = np.stack([20.0 + 0 * x, x, -30.0 + 0 * x], axis=1)       # X sweeps through 90°
    got = matrix_euler_zxy(euler_zxy_matrix(rot))
    assert np.allclose(euler_zxy_matrix(got), euler_zxy_matrix(rot), atol=1e-9)
    step = np.abs(np.diff(got, axis=0))
    step = np.minimum(step, 360.0 - step)
    assert step.max() < 10.0


def test_limit_and_refit_can_smooth_the_angle_curves():
    t, root, rot = synthetic_take(90)
    kp = full_body_keypoints(root, rot, BODY)
    pose = solve_full_body(kp, np.ones(kp.shape[:2], bool), BODY)
    rng = np.random.default_rng(3)
    noisy = pose.rotations + np.where(pose.rotations != 0, rng.normal(0, 2.0, pose.rotations.shape), 0.0)
    out, valid, _ = limit_and_refit_full(t, noisy, pose.valid, cutoff_hz=3.0)
    assert valid.all()
    err_in = np.median(rotation_difference_deg(noisy, pose.rotations))
    err_out = np.median(rotation_difference_deg(out, pose.rotations))
    assert err_out < 0.6 * err_in


def test_frame_by_frame_with_the_previous_pose_matches_the_whole_take(mocap_clips):
    """A live node solves one frame at a time, passing the last pose on: the limbs keep their way of
    bending and the Euler triples their branch, as over the whole take; a joint never seen in a
    window holds the previous window's rotation, not the rest pose."""
    path = next(p for p in mocap_clips if p.name == "16_15.bvh")
    _, kp = mocap_keypoints(path)
    kp = kp[::3][:80]
    valid = np.ones(kp.shape[:2], bool)
    body = estimate_full_body(kp, valid, names=LIMB_KEYPOINTS)
    whole = solve_full_body(kp, valid, body, names=LIMB_KEYPOINTS)
    prev, rows = None, []
    for f in range(len(kp)):
        pose = solve_full_body(kp[f:f + 1], valid[f:f + 1], body, names=LIMB_KEYPOINTS, previous=prev)
        rows.append(pose.rotations[0])
        prev = pose
    live = np.array(rows)
    assert np.abs(rotation_difference_deg(live, whole.rotations)).max() < 1e-6
    step = np.abs(np.diff(live, axis=0))
    assert np.minimum(step, 360.0 - step).max() < 30.0
    blind = np.zeros_like(valid[:1])
    held = solve_full_body(kp[:1], blind, body, names=LIMB_KEYPOINTS, previous=prev)
    assert np.allclose(held.rotations[0], live[-1]) and np.allclose(held.root_position[0], prev.root_position[0])
    with pytest.raises(FullBodyError, match="previous must be a FullPose"):
        solve_full_body(kp[:1], valid[:1], body, names=LIMB_KEYPOINTS, previous=prev._replace(rotations=live[:0]))


def test_live_a_frame_without_its_hips_holds_the_pelvis_only_while_fresh():
    """Live, a frame whose hips are not seen holds the pelvis from the last frame that saw them only
    within max_hold_s; past it the frame has no pose. solve_full_body's plain `previous` held it from
    the last message however old: on a loaded machine (frames dropped, the last message a second
    back) the walker's knees and feet were placed where she had been, a metre behind (the live walk
    at 1x: 201 mm against the truth against 48 before the IK)."""
    t, root, rot = synthetic_take()
    kp = full_body_keypoints(root, rot, BODY)
    names = list(KEYPOINTS[:kp.shape[1]])
    valid = np.ones(kp.shape[:2], bool)
    no_hips = valid.copy()
    no_hips[:, [names.index("LeftHip"), names.index("RightHip")]] = False
    knees = [J["LeftLeg"], J["RightLeg"]]

    def knees_off(pose, f):   # the knees' distance from the take's own (m)
        return np.linalg.norm(full_body_fk(pose.root_position, pose.rotations, BODY)[0, knees]
                              - full_body_fk(root[f:f + 1], rot[f:f + 1], BODY)[0, knees], axis=-1).max()

    # the last pose one frame back: held, the knees near (the walker moved 4 cm)
    live = solve_live(kp[9:10], valid[9:10], t[9:10], BODY, names)
    assert live.root_seen == t[9] and live.pose.valid[0].all()
    held = solve_live(kp[10:11], no_hips[10:11], t[10:11], BODY, names, live.pose, live.root_seen)
    assert held.pose.valid[0, knees].all() and knees_off(held.pose, 10) < 0.06
    assert held.root_seen == t[9]                        # the pelvis still last seen at frame 9
    # the last pose 1.5 s back (45 frames dropped): no pose, not one placed 1.8 m behind
    stale = solve_live(kp[55:56], no_hips[55:56], t[55:56], BODY, names, live.pose, live.root_seen)
    assert not stale.pose.valid.any() and (stale.pose.flags == Flag.MISSING).all()
    old = solve_full_body(kp[55:56], no_hips[55:56], BODY, names, previous=live.pose)
    assert old.valid[0, knees].all()
    assert knees_off(old, 55) > 1.0                     # the defect: valid knees a metre and more off
    # a stale previous is not carried into a frame that sees its hips: solved as a first frame
    fresh = solve_live(kp[55:56], valid[55:56], t[55:56], BODY, names, live.pose, live.root_seen)
    first = solve_full_body(kp[55:56], valid[55:56], BODY, names)
    assert np.allclose(fresh.pose.rotations, first.rotations) and fresh.root_seen == t[55]
    # a window of frames: the hold counts from the last frame that saw the hips, inside the window too
    w = no_hips[20:30].copy()
    w[0] = True
    win = solve_live(kp[20:30], w, t[20:30], BODY, names)
    assert win.pose.valid[:4, J["LeftLeg"]].all() and not win.pose.valid[4:].any()   # 0.1 s = 3 frames
    with pytest.raises(FullBodyError, match="max_hold_s"):
        solve_live(kp[:1], valid[:1], t[:1], BODY, names, max_hold_s=-1.0)


def test_scaled_multiplies_every_length_and_keeps_what_was_measured():
    half = BODY.scaled(0.5)
    assert all(getattr(half, k) == pytest.approx(getattr(BODY, k) * 0.5) for k in FullBody.length_fields())
    assert half.measured == BODY.measured and BODY.scaled(1.0) is BODY


def test_ik_solver_offers_every_limb_rule_and_defaults_to_the_librarys():
    import inspect

    from motion.body.full import LIMB_MODES
    from nodes.ik_solver import IkSolver

    limbs = IkSolver.params["limbs"]
    assert set(limbs.choices) == set(LIMB_MODES)
    assert limbs.default == inspect.signature(solve_full_body).parameters["limbs"].default == "fit"


def test_a_rejected_trunk_does_not_swing_the_limbs_the_ik_placed():
    """The Spine twisted past its range for four frames is re-fitted; the arms and the head under it
    keep their world rotations (their local rotations recomputed), so each hand stays where the IK
    put it up to the shoulders' move, not swung with the trunk."""
    t, root, rot = synthetic_take(60)
    kp = full_body_keypoints(root, rot, BODY)
    pose = solve_full_body(kp, np.ones(kp.shape[:2], bool), BODY)
    bad = pose.rotations.copy()
    bad[30:34, J["Spine"], 2] += 70.0                # twisted 70° more: beyond the Spine's 50°
    before = full_body_fk(root, bad, BODY)
    out, valid, flags = limit_and_refit_full(t, bad, pose.valid)
    assert (flags[30:34, J["Spine"]] == Flag.JOINT_LIMIT).all() and valid.all()
    after = full_body_fk(root, out, BODY)

    def world(r):
        loc = euler_zxy_matrix(r)
        w = np.empty_like(loc)
        for j, p in enumerate(HUMANOID_PARENTS):
            w[:, j] = loc[:, j] if p < 0 else w[:, p] @ loc[:, j]
        return w
    wb, wa = world(bad), world(out)
    for name in ("LeftArm", "RightForeArm", "Head", "LeftHand"):
        assert np.allclose(wa[30:34, J[name]], wb[30:34, J[name]], atol=1e-9), name
    # a hand moves with its shoulder only, far less than the 70° swing would carry it
    hand, shoulder = J["LeftHand"], J["LeftArm"]
    moved = np.linalg.norm(after[30:34, hand] - before[30:34, hand], axis=-1)
    assert np.allclose(moved, np.linalg.norm(after[30:34, shoulder] - before[30:34, shoulder], axis=-1), atol=1e-9)
    kept = np.ones(len(t), bool)
    kept[30:34] = False
    assert np.array_equal(out[kept], bad[kept])     # frames with nothing rejected are as solved


def test_a_limb_bridged_near_the_z_x_y_lock_follows_its_rotation_not_its_euler_angles():
    """A gap in an arm's rotations where it turns past X = 86° (its Euler Z and Y swing by a hundred
    degrees in four frames while the arm turns 3° a frame): the re-fit follows the rotation within a
    degree, where a spline or a hold of the Euler angles puts it 7-100° off (on the rendered walk a
    hand 0.5 m from the IK's; bench/RESULTS.md "Against the truth: what changed")."""
    from scipy.spatial.transform import Rotation

    from motion.body.full import matrix_euler_zxy

    n = 30
    t = np.arange(n) / 30.0
    start = euler_zxy_matrix(np.array([10.0, 86.0, -20.0]))
    turn = np.radians(np.arange(n) * 3.0 - 45.0)
    arm = matrix_euler_zxy(np.stack([Rotation.from_rotvec([0.0, a, 0.0]).as_matrix() @ start for a in turn]))
    rot = np.zeros((n, len(HUMANOID_JOINTS), 3))
    rot[:, J["LeftArm"]] = arm
    valid = np.ones((n, len(HUMANOID_JOINTS)), bool)
    valid[14:18, J["LeftArm"]] = False
    assert np.abs(wrap(arm[18, 0] - arm[13, 0])) > 90.0          # the ends' Euler Z a hundred degrees apart
    out, out_valid, _ = limit_and_refit_full(t, rot, valid, limits={})
    assert out_valid[14:18, J["LeftArm"]].all()
    assert rotation_difference_deg(out[14:18, J["LeftArm"]], arm[14:18]).max() < 1.0


def wrap(deg):
    return (np.asarray(deg) + 180.0) % 360.0 - 180.0


def test_a_hinge_a_little_past_its_range_is_set_at_its_end_and_the_limb_keeps_its_reach():
    """An elbow and a knee bent backwards 10° past their range by the IK (a near-straight limb's bend
    plane is noise): set at the range's end, flag CLAMPED, valid, the upper joint turned so the hand
    and the foot stay within 2 cm (the span's change) and 1.5° of where the IK put them (a re-fit from the neighbours
    moved the rendered walk's hands 10-50 cm); far past the range (35°) the limb is rejected."""
    from motion.body.full import HINGE_CHANNEL, clamp_hinges

    t, root, rot = synthetic_take(60)
    kp = full_body_keypoints(root, rot, BODY)
    pose = solve_full_body(kp, np.ones(kp.shape[:2], bool), BODY)
    ik = pose.rotations.copy()
    for hinge, upper in (("LeftForeArm", "LeftArm"), ("LeftLeg", "LeftUpLeg")):
        channel, sign = HINGE_CHANNEL[hinge]
        ik[30:33, J[hinge], channel] = sign * -25.0           # the range starts at -15
    assert not check_full_body_limits(ik)[30:33, [J["LeftForeArm"], J["LeftLeg"]]].any()
    out, valid, flags = limit_and_refit_full(t, ik, pose.valid)
    assert valid.all()
    for hinge, upper, end in (("LeftForeArm", "LeftArm", "LeftHand"), ("LeftLeg", "LeftUpLeg", "LeftFoot")):
        channel, sign = HINGE_CHANNEL[hinge]
        assert np.allclose(sign * out[30:33, J[hinge], channel], -15.0)
        assert (flags[30:33, [J[hinge], J[upper]]] == Flag.CLAMPED).all()
        X0, X1 = full_body_fk(root, ik, BODY)[30:33], full_body_fk(root, out, BODY)[30:33]
        assert np.linalg.norm(X1[:, J[end]] - X0[:, J[end]], axis=-1).max() < 0.02, hinge     # the span's change
        d0, d1 = X0[:, J[end]] - X0[:, J[upper]], X1[:, J[end]] - X1[:, J[upper]]
        cos = np.einsum("ij,ij->i", d0, d1) / np.linalg.norm(d0, axis=1) / np.linalg.norm(d1, axis=1)
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 1.5, hinge                   # its direction
    assert check_full_body_limits(out).all()
    # the hand's own orientation kept in the world (its local rotation under the turned forearm)
    assert (flags[:30] == Flag.OK).all() and (flags[33:] == Flag.OK).all()
    far = pose.rotations.copy()
    far[30:33, J["LeftLeg"], 1] = -50.0
    _, clamped = clamp_hinges(far, pose.valid)
    assert not clamped.any()
    # hinge_clamp_deg 0 (limit_filter's `hinge_clamp_deg`): rejected and re-fitted, as the seed does
    _, _, flags = limit_and_refit_full(t, ik, pose.valid, hinge_clamp_deg=0.0)
    assert (flags[30:33, [J["LeftForeArm"], J["LeftArm"], J["LeftLeg"], J["LeftUpLeg"]]] == Flag.JOINT_LIMIT).all()


def test_the_video_graphs_hinge_clamp_rejects_a_clear_backward_bend():
    """graphs/video.yaml's limits.hinge_clamp_deg (20°, chosen on the rendered dance: bench/RESULTS.md
    "Elbow flexion and trunk twist against the truth"): an elbow bent 40° backwards (25° past its -15°)
    is a bend the IK took the wrong way, not a near-straight limb's noise: rejected and re-fitted from
    its neighbours' forward bend, where the function's default 30° clamps it at -15°; 10° past is
    still clamped."""
    import yaml

    from motion.body.full import HINGE_CHANNEL

    graph = yaml.safe_load((ROOT / "graphs" / "video.yaml").read_text())
    clamp = next(n for n in graph["nodes"] if n["id"] == "limits")["params"]["hinge_clamp_deg"]
    assert clamp == 20.0
    t, root, rot = synthetic_take(60)
    kp = full_body_keypoints(root, rot, BODY)
    pose = solve_full_body(kp, np.ones(kp.shape[:2], bool), BODY)
    channel, sign = HINGE_CHANNEL["LeftForeArm"]
    h, u = J["LeftForeArm"], J["LeftArm"]
    forward = sign * pose.rotations[30:33, h, channel]
    assert (forward > 5.0).all()                          # the take's elbow is bent forwards there
    ik = pose.rotations.copy()
    ik[30:33, h, channel] = sign * -40.0
    out, valid, flags = limit_and_refit_full(t, ik, pose.valid, hinge_clamp_deg=clamp)
    assert (flags[30:33, [h, u]] == Flag.JOINT_LIMIT).all() and valid[30:33, h].all()
    np.testing.assert_allclose(sign * out[30:33, h, channel], forward, atol=3.0)
    out30, _, flags30 = limit_and_refit_full(t, ik, pose.valid)
    assert (flags30[30:33, h] == Flag.CLAMPED).all() and np.allclose(sign * out30[30:33, h, channel], -15.0)
    ik[30:33, h, channel] = sign * -25.0
    _, _, flags = limit_and_refit_full(t, ik, pose.valid, hinge_clamp_deg=clamp)
    assert (flags[30:33, h] == Flag.CLAMPED).all()


def _walk_truth_solved(shared_data):
    """(stamps, FullPose, FullBody) of the rendered walk's true joints solved (motion.body.full)."""
    data = np.genfromtxt(shared_data / "render" / "walk" / "truth.csv", delimiter=",", names=True)
    kp = np.stack([np.stack([data[f"{n}{c}"] for c in "XYZ"], axis=1) for n in LIMB_KEYPOINTS], axis=1)
    ok = np.ones(kp.shape[:2], bool)
    body = estimate_full_body(kp, ok, names=LIMB_KEYPOINTS)
    return data["time"], solve_full_body(kp, ok, body, names=LIMB_KEYPOINTS), body


def test_a_held_limb_keeps_its_world_rotation_under_a_turned_pelvis(shared_data):
    """The rendered walk's truth solved, then its pelvis turned 130° for 16 frames (the dance's back
    views: the detector's hips swapped) with the left knee bent backwards there (rejected; 0.53 s,
    longer than the re-fit bridges: held). The held thigh keeps the world rotation of the frame it
    holds (hold_world, the default), so the ankle moves with the hip joint only; held in its local
    angles it swings round with the pelvis (the dance's feet: 0.4 m in a frame)."""
    t, pose, body = _walk_truth_solved(shared_data)
    bad = pose.rotations.copy()
    gap = slice(40, 56)
    bad[gap, J["Hips"], 2] += 130.0
    bent = np.sign(np.median(bad[:, J["LeftLeg"], 1]))
    bad[gap, J["LeftLeg"], 1] = -70.0 * bent          # the knee bent 70° backwards: past its range
    out, valid, flags = limit_and_refit_full(t, bad, pose.valid)
    assert (flags[gap, J["LeftLeg"]] == Flag.JOINT_LIMIT).all() and not valid[gap, J["LeftLeg"]].any()
    local, _, _ = limit_and_refit_full(t, bad, pose.valid, hold_world=False)
    w = _world_rotations(out)
    thigh = J["LeftUpLeg"]
    assert np.allclose(w[40:48, thigh], w[39, thigh], atol=1e-9)   # the nearer end's, in the world
    assert np.allclose(w[48:56, thigh], w[56, thigh], atol=1e-9)
    ankle, hip = J["LeftFoot"], J["LeftUpLeg"]
    X, Y = full_body_fk(pose.root_position, out, body), full_body_fk(pose.root_position, local, body)
    jump = lambda P, j: np.linalg.norm(P[[40, 56], j] - P[[39, 55], j], axis=-1)   # noqa: E731
    assert np.all(jump(X, ankle) <= jump(X, hip) + 0.03)            # the leg's own step: the walk's 1-2 cm a frame
    assert np.all(jump(Y, ankle) > 2 * jump(X, ankle))


def test_the_live_ik_node_gives_no_pose_for_a_frame_whose_pelvis_is_a_second_old():
    """graphs/live_pose.yaml's ik node: after frames dropped (a loaded machine), a frame without its
    hips has no pose (every joint invalid), not the last message's pelvis with the limbs hung on it;
    one frame after the hips were seen, it holds them."""
    from pathlib import Path

    from bus.harness import feed_edge
    from nodes.common import keypoint_frame

    t, root, rot = synthetic_take(n=150)
    kp = full_body_keypoints(root, rot, BODY)
    names = list(KEYPOINTS[:kp.shape[1]])
    valid = np.ones(kp.shape[:2], bool)
    valid[[70, 115, 116], names.index("LeftHip")] = False
    frames = list(range(70)) + [70, 115, 116, 117]          # 70: one frame on; 115: 45 frames dropped
    msgs = [keypoint_frame(names, t[i:i + 1], kp[i:i + 1], valid[i:i + 1]) for i in frames]
    run = feed_edge(Path(__file__).resolve().parents[1] / "graphs" / "live_pose.yaml", "ik", {"keypoints": msgs})
    assert run.returncode == 0, run.log[-2000:]
    out = {float(m.stamps[k]): (m.valid[k], m.flags[k]) for m in run.outputs["body"] for k in range(len(m.stamps))}
    assert len(out) == len(frames)
    knees = [J["LeftLeg"], J["RightLeg"]]
    assert out[t[70]][0][knees].all() and not out[t[70]][0][J["Hips"]]      # held one frame
    for i in (115, 116):                                                    # 1.5 s stale: no pose
        assert not out[t[i]][0].any() and (out[t[i]][1] == Flag.MISSING).all()
    assert out[t[117]][0].all()


def test_limit_and_refit_full_leaves_an_unposed_frame_unposed_when_asked():
    """refit_unposed=False (the live limit stage): a frame with no valid joint is not bridged."""
    from motion.body.full import limit_and_refit_full
    n = 9
    t = np.arange(n) / 30.0
    rot = np.zeros((n, len(HUMANOID_JOINTS), 3))
    valid = np.ones((n, len(HUMANOID_JOINTS)), bool)
    valid[4] = False
    _, ok_bridged, _ = limit_and_refit_full(t, rot, valid)
    _, ok, flags = limit_and_refit_full(t, rot, valid, refit_unposed=False)
    assert ok_bridged[4].all() and not ok[4].any() and (flags[4] == 1).all()
    assert ok[[3, 5]].all()


def test_the_effectors_of_a_pose_are_where_every_joint_above_them_is_solved():
    """effectors_where_solved: the FK's Head, hands and feet, NaN where a joint of the chain above one
    is not solved or the root is unknown; the Head placed by the neck also where the head is not solved."""
    from motion.body.full import effectors_where_solved

    rng = np.random.default_rng(0)
    n, J = 4, len(HUMANOID_JOINTS)
    root = rng.normal(size=(n, 3))
    root[3] = np.nan
    rot = rng.uniform(-20, 20, (n, J, 3))
    pos = full_body_fk(np.nan_to_num(root), rot, BODY)
    valid = np.ones((n, J), bool)
    valid[1, HUMANOID_JOINTS.index("LeftForeArm")] = False         # above the left hand
    valid[2, HUMANOID_JOINTS.index("Head")] = False                # the head's own turn: the Head point stays
    got = effectors_where_solved(root, valid, pos)
    idx = [HUMANOID_JOINTS.index(e) for e in EFFECTORS]
    np.testing.assert_array_equal(got[0], pos[0, idx])
    assert np.isnan(got[1, 1]).all() and np.isfinite(np.delete(got[1], 1, axis=0)).all()
    np.testing.assert_array_equal(got[2], pos[2, idx])
    assert np.isnan(got[3]).all()


def test_what_the_bvh_does_with_each_joint_sums_to_the_frames():
    """joint_behaviour: solved (straight where UNREACHABLE), filled by the spline (a value, not solved),
    held (no value, solved elsewhere in the take), at rest (never solved)."""
    from motion.body.full import JOINT_WORDS, joint_behaviour

    n, J = 5, len(HUMANOID_JOINTS)
    solved, valid = np.ones((n, J), bool), np.ones((n, J), bool)
    flags = np.zeros((n, J), np.uint8)
    arm, head, leg = (HUMANOID_JOINTS.index(j) for j in ("LeftForeArm", "Head", "LeftLeg"))
    flags[0, arm] = Flag.UNREACHABLE
    solved[1, arm] = False                          # bridged by the spline: a value
    solved[2, arm], valid[2, arm] = False, False    # held
    solved[:, head], valid[:, head] = False, False  # never solved: at rest
    got = joint_behaviour(valid, solved, flags)
    assert list(got) == list(HUMANOID_JOINTS)
    assert got["LeftForeArm"] == {"frames": 5, JOINT_WORDS[0]: 2, JOINT_WORDS[1]: 1, JOINT_WORDS[2]: 1, JOINT_WORDS[3]: 1}
    assert got["Head"] == {"frames": 5, JOINT_WORDS[4]: 5}
    assert got[HUMANOID_JOINTS[leg]] == {"frames": 5, JOINT_WORDS[0]: 5}
    assert joint_behaviour(valid, valid)["LeftForeArm"] == {"frames": 5, JOINT_WORDS[0]: 4, JOINT_WORDS[3]: 1}


def test_a_neck_twisted_past_its_range_is_set_at_its_end_and_the_head_stays():
    """clamp_twists: a neck twisted past its range (here 100-180°) with its swing in range is set at
    the range's end, its swing kept: the head (on the neck's twist axis) does not move; a neck whose
    swing is out of range is left to the check; a limb's upper joint is never clamped."""
    from motion.body.full import clamp_twists

    n = 5
    rot = np.zeros((n, len(HUMANOID_JOINTS), 3))
    rot[:, J["Neck"]] = [[0.0, 10.0, 100.0 + 20.0 * i] for i in range(n)]     # Z, X, Y: a nod, then the twist
    rot[4, J["Neck"], 1] = 95.0                                                # swung past its 80°
    rot[:, J["LeftArm"], 2] = 170.0                                            # a limb's twist: not clamped
    valid = np.ones(rot.shape[:2], bool)
    out, clamped = clamp_twists(rot, valid)
    assert clamped[:4, J["Neck"]].all() and not clamped[4].any() and not clamped[:, J["LeftArm"]].any()
    assert check_full_body_limits(out)[:4, J["Neck"]].all()
    body = FullBody()
    head = HUMANOID_JOINTS.index("Head")
    before, after = full_body_fk(np.zeros((n, 3)), rot, body), full_body_fk(np.zeros((n, 3)), out, body)
    assert np.allclose(after[:, head], before[:, head], atol=1e-9)
    assert np.array_equal(out[4], rot[4])


def test_a_back_views_nose_behind_the_head_leaves_the_head_where_its_ears_are(shared_data):
    """The rendered walk's truth with its face read the other way round for 20 frames (0.67 s, longer
    than the re-fit bridges): the nose behind the head and the ears swapped, as the rendered dance's
    back views guess them; the facing turns the neck by half a turn. Rejected (clamp_twist=False,
    before), the neck held the nearer end's rotation and carried the head (the ears' midpoint) off its
    keypoint (up to 2 cm); set at its range's end, the head stays within 1 mm of where the solver put
    it, and the neck is valid (flag CLAMPED)."""
    clip = shared_data / "render" / "walk"
    if not (clip / "truth.csv").is_file():
        pytest.skip(f"no rendered walk at {clip}")
    data = np.genfromtxt(clip / "truth.csv", delimiter=",", names=True)
    t = data["time"]
    kp = np.stack([np.stack([data[f"{n}{c}"] for c in "XYZ"], axis=1) for n in KEYPOINTS], axis=1)
    nose, head = KEYPOINTS.index("Nose"), KEYPOINTS.index("Head")
    left, right = KEYPOINTS.index("LeftEar"), KEYPOINTS.index("RightEar")
    gap = slice(40, 60)
    kp[gap, nose] = 2 * kp[gap, head] - kp[gap, nose]                  # mirrored through the ears' midpoint
    kp[gap, left], kp[gap, right] = kp[gap, right].copy(), kp[gap, left].copy()
    ok = np.ones(kp.shape[:2], bool)
    body = estimate_full_body(kp, ok)
    pose = solve_full_body(kp, ok, body)
    h = HUMANOID_JOINTS.index("Head")
    solved = full_body_fk(pose.root_position, pose.rotations, body)[:, h]
    out, valid, flags = limit_and_refit_full(t, pose.rotations, pose.valid)
    old, _, old_flags = limit_and_refit_full(t, pose.rotations, pose.valid, clamp_twist=False)
    moved = lambda r: np.linalg.norm(full_body_fk(pose.root_position, r, body)[:, h] - solved, axis=-1)  # noqa: E731
    neck = J["Neck"]
    assert (old_flags[gap, neck] == Flag.JOINT_LIMIT).sum() >= 15           # the defect is in this data
    assert moved(old)[gap].max() > 0.01 and np.median(moved(old)[gap]) > 0.005
    assert moved(out)[gap].max() < 1e-3
    assert (flags[gap, neck] == Flag.CLAMPED).sum() >= 15 and valid[gap, neck].all()


def test_a_limb_whose_ik_changed_its_branch_across_a_gap_is_bridged_not_held(shared_data):
    """The rendered walk's truth solved; in frames 8-11 the left arm is the IK's other branch (the
    elbow's angle negated, the upper arm turned half a turn about itself: the same elbow and hand,
    inside its range here with the upper arm's twist let go round), and in frames 5-7 it is bent 70°
    backwards (rejected). The gap's two ends differ by half a turn, so the re-fit's frames were held:
    the nearer end's angles, the hand stepping from frame 4's place to frame 8's in one frame. The two
    ends are one motion in two branches (bridge_branches, the default): the gap goes from frame 4's pose
    to frame 8's other branch, the hand within a few mm of the truth's and moving as the truth's does."""
    from dataclasses import replace

    from motion.body.full import HINGE_CHANNEL, _flip_limbs

    t, pose, body = _walk_truth_solved(shared_data)
    limits = {**FULL_BODY_LIMITS, "LeftArm": replace(FULL_BODY_LIMITS["LeftArm"], twist=(-180.0, 180.0))}
    arm, elbow, hand = J["LeftArm"], J["LeftForeArm"], J["LeftHand"]
    which = np.zeros(pose.rotations.shape[:2], bool)
    which[8:12, [arm, elbow]] = True
    ik = _flip_limbs(pose.rotations, which, limits)
    channel, sign = HINGE_CHANNEL["LeftForeArm"]
    ik[5:8, elbow, channel] = sign * -70.0
    assert check_full_body_limits(ik[8:12], limits)[:, [arm, elbow]].all()
    assert rotation_difference_deg(ik[8, [arm]], ik[4, [arm]]).max() > 90.0     # a pose change, as the limit stage sees it
    truth = full_body_fk(pose.root_position, pose.rotations, body)[:, hand]
    np.testing.assert_allclose(full_body_fk(pose.root_position, ik, body)[8:12, hand], truth[8:12], atol=1e-9)
    out, valid, flags = limit_and_refit_full(t, ik, pose.valid, limits=limits)
    held, _, _ = limit_and_refit_full(t, ik, pose.valid, limits=limits, bridge_branches=False)
    assert (flags[5:8, [arm, elbow]] == Flag.JOINT_LIMIT).all() and valid[5:8, [arm, elbow]].all()
    np.testing.assert_allclose(out[[4, 8]], ik[[4, 8]], atol=1e-9)              # the kept ends unchanged
    X, H = (full_body_fk(pose.root_position, r, body)[:, hand] for r in (out, held))
    err, err_held = (np.linalg.norm(P[3:10] - truth[3:10], axis=1) for P in (X, H))
    assert err.max() < 0.005 and err_held.max() > 2 * err.max()
    step, step_truth = (np.linalg.norm(np.diff(P[3:10], axis=0), axis=1) for P in (X, truth))
    assert np.all(step <= step_truth + 0.003)


def test_the_live_solve_gives_the_same_bits_whatever_the_heap():
    """solve_live frame by frame, twice, with other allocations between the frames (as a node's
    messages make them): the same rotations to the bit. numpy's arctan2 takes its SIMD or its scalar
    loop (which differ in the last bit) by where its output lies against a strided input's span, so a
    rotation matrix's elements read as views of the pose made the IK's output differ run to run."""
    t, root, rot = synthetic_take(n=60)
    kp = full_body_keypoints(root, rot, BODY) + np.random.default_rng(3).normal(0.0, 0.01, (60, len(KEYPOINTS), 3))
    valid = np.random.default_rng(4).random(kp.shape[:2]) > 0.05

    def solve(seed):
        churn, held = np.random.default_rng(seed), []
        prev, seen, out = None, None, []
        for i in range(len(t)):
            held.extend(np.empty(int(churn.integers(1, 200))) for _ in range(int(churn.integers(0, 6))))
            pose, seen = solve_live(kp[i:i + 1].copy(), valid[i:i + 1].copy(), t[i:i + 1], BODY, KEYPOINTS,
                                    prev, seen)
            prev = pose
            out.append(np.asarray(pose.rotations).copy())
        return np.concatenate(out)

    first = solve(0)
    for seed in (1, 2, 3):
        again = solve(seed)
        assert np.array_equal(again, first, equal_nan=True), np.nanmax(np.abs(again - first))
