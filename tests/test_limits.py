"""motion.body.limits: presets on real clips, impossible poses, circular averaging and re-fitting."""
from __future__ import annotations

import numpy as np
import pytest

from motion.body.model import LIMBS
from motion.formats.bvh import clip_effector_tracks, fit_character_to_actor, parse_bvh
from motion.body.ik import solve_ik, solve_limb_ik
from motion.body.limits import (JointLimits, apply_joint_limits, average_intervals, limb_limit_violations,
                           refit_joint_curves, rejected_limb_fraction)
from motion.capture.synthetic import generated_walk


def _one_limb(limb: str, theta) -> tuple[np.ndarray, np.ndarray]:
    joints = np.zeros((len(theta), 15))
    joints[:, 3:] = [-90.0, -90.0, 10.0] * 2 + [-90.0, -90.0, -10.0] * 2   # limbs hanging, slightly bent
    i = LIMBS.index(limb)
    joints[:, 3 + 3 * i: 6 + 3 * i] = theta
    return joints, np.ones_like(joints, dtype=bool)


def _other(theta):
    """The other representation of the same limb pose."""
    t = np.asarray(theta, dtype=float)
    return np.stack([t[:, 0] + 180.0, 180.0 - t[:, 1], -t[:, 2]], axis=1)


def _both(limb, theta, preset):
    lim = JointLimits.preset(preset).per_limb[LIMBS.index(limb)]
    a = limb_limit_violations(np.asarray(theta, float), limb, lim).any(axis=1)
    b = limb_limit_violations(_other(theta), limb, lim).any(axis=1)
    assert (a == b).all(), "a pose must pass or fail whatever its representation"
    return a


def test_bent_backwards_knee_and_elbow_are_rejected_by_both_presets():
    # Thigh straight down in the sagittal plane (θ1 = −90°): θ3 = −40° bends the knee forward,
    # +40° bends it backwards (the foot in front of the knee, the knee behind the line).
    knee = [[-90.0, -90.0, -40.0], [-90.0, -90.0, 40.0], [-90.0, -80.0, -5.0], [-90.0, -80.0, 5.0]]
    for limb in ("LeftLeg", "RightLeg"):
        for preset in ("human", "seed"):
            assert _both(limb, knee, preset).tolist() == [False, True, False, preset == "seed"]
    # Arm hanging forward-down, elbow bent backwards (θ3 < 0 with the plane facing forward).
    elbow = [[-90.0, -80.0, 40.0], [-90.0, -80.0, -40.0]]
    assert _both("LeftArm", elbow, "human").tolist() == [False, True]
    assert _both("RightArm", elbow, "human").tolist() == [False, True]
    joints, valid = _one_limb("LeftLeg", knee)
    valid_out, rejected = apply_joint_limits(joints, valid)
    assert rejected[1, 11] and not rejected[1, 9:11].any()      # the knee angle is the culprit
    assert not valid_out[1, 9:12].any() and valid_out[0].all()  # the whole limb goes
    assert valid_out[1, :9].all() and valid_out[1, 12:].all()


def test_limbs_through_the_torso_are_rejected_by_human():
    cases = {
        # (θ1, θ2, θ3) -> rejected; upper arm / thigh directions in the world frame (+X = left).
        # medial, forward, lateral, medial-down; the cone's edge: 24° and 26° below straight medial
        "LeftArm": ([[180.0, 0.0, 30.0], [-90.0, 0.0, 30.0], [0.0, 0.0, 30.0], [170.0, -20.0, 20.0],
                     [180.0, -24.0, -30.0], [180.0, -26.0, -30.0]],
                    [True, False, False, True, True, False]),
        "RightArm": ([[0.0, 0.0, 30.0], [-90.0, 0.0, 30.0]], [True, False]),
        "LeftLeg": ([[-90.0, 75.0, -90.0], [-90.0, 40.0, -120.0], [180.0, -10.0, -30.0], [90.0, -20.0, -10.0]],
                    [True, False, True, True]),                     # up, tucked, medial, far behind
        "RightLeg": ([[0.0, -10.0, -30.0], [180.0, -10.0, -30.0]], [True, False]),  # medial, lateral
    }
    for limb, (theta, expected) in cases.items():
        assert _both(limb, theta, "human").tolist() == expected, limb


def test_seed_preset_is_table_1_read_literally():
    # Left arm: θ1 within −135…45 and θ2 within ±90 in some representation.
    arm = [[-90.0, -60.0, 30.0], [44.0, -60.0, 30.0], [50.0, -60.0, 30.0], [-90.0, -95.0, 30.0]]
    assert _both("LeftArm", arm, "seed").tolist() == [False, False, True, True]
    # The right arm mirrors it: θ1 → 180 − θ1.
    mirrored = [[180.0 - a, b, c] for a, b, c in arm]
    assert _both("RightArm", mirrored, "seed").tolist() == [False, False, True, True]
    # Legs: the foot in front of the hip only.
    leg = [[-90.0, -60.0, -20.0], [-90.0, -100.0, -20.0]]
    assert _both("LeftLeg", leg, "seed").tolist() == [False, True]
    assert _both("LeftLeg", leg, "human").tolist() == [False, False]
    with pytest.raises(ValueError, match="unknown joint-limit preset 'robot'"):
        JointLimits.preset("robot")


def test_generated_walk_passes_human():
    _, joints, _ = generated_walk(4.0, 30.0, seed=1)
    _, rejected = apply_joint_limits(joints, np.ones_like(joints, dtype=bool), "human")
    assert not rejected.any()


def _actor_joints(tr):
    """IK on the actor's own shoulders, hips and bone lengths."""
    n = tr.n_frames
    joints = np.zeros((n, 15))
    joints[:, :3] = tr.positions[:, 0]
    for i, limb in enumerate(LIMBS):
        b, m, p = tr.bases[:, i], tr.middles[:, i], tr.positions[:, i + 1]
        l1 = np.median(np.linalg.norm(m - b, axis=1))
        l2 = np.median(np.linalg.norm(p - m, axis=1))
        joints[:, 3 + 3 * i: 6 + 3 * i] = solve_limb_ik(b, p, l1, l2, limb).theta
    return joints, np.ones((n, 15), dtype=bool)


@pytest.fixture(scope="module")
def real_joints(mocap_clips):
    out = {}
    for p in mocap_clips:
        tr = clip_effector_tracks(parse_bvh(p.read_text(), p.name))
        ch = fit_character_to_actor(tr)
        sol = solve_ik(tr.positions, np.ones(tr.positions.shape[:2], bool), ch)
        out[p.name] = (_actor_joints(tr), (sol.joints, sol.valid), tr.times)
    return out


def test_presets_on_the_real_clips(real_joints):
    report = {}
    for name, ((joints, valid), (cjoints, cvalid), _) in real_joints.items():
        human = rejected_limb_fraction(apply_joint_limits(joints, valid, "human")[1])
        seed = rejected_limb_fraction(apply_joint_limits(joints, valid, "seed")[1])
        human_char = rejected_limb_fraction(apply_joint_limits(cjoints, cvalid, "human")[1])
        report[name] = (human.mean(), seed.mean(), human_char.mean())
        assert human.mean() <= 0.01 and human.max() <= 0.01, (name, human)
        # The literal table rejects much of real motion (the back swing of hands and feet).
        assert seed.mean() > 0.2 and seed[:2].mean() > 0.4, (name, seed)
        # On the fitted character's fixed bases (what the pipeline sees) human still passes nearly
        # all: the bound for clean clips, 1 % of limb-frames.
        assert human_char.mean() <= 0.01, (name, human_char)
    assert len(report) == 5, report


def test_average_intervals_is_circular_safe():
    times = np.array([0.00, 0.01, 0.02, 0.03, 0.10, 0.11])
    joints = np.zeros((6, 15))
    joints[:, 0] = [1, 2, 3, 4, 5, 6]                        # HeadX: plain mean
    joints[:, 3] = [179, -179, 179, -179, 10, 20]            # θ1 across ±180
    joints[:, 5] = [-170, -175, 178, 172, 0, 0]
    valid = np.ones_like(joints, dtype=bool)
    valid[3, 0] = False
    t_mid, mean, ok = average_intervals(times, joints, valid, 0.05)
    np.testing.assert_allclose(t_mid, [0.015, 0.105])
    assert abs(mean[0, 3]) == pytest.approx(180.0) and mean[0, 3] == pytest.approx(180.0)
    assert mean[1, 3] == pytest.approx(15.0)
    np.testing.assert_allclose(mean[0, 5], -178.75)                  # mean of 190, 185, 178, 172 = 181.25
    np.testing.assert_allclose(mean[:, 0], [2.0, 5.5])              # frame 3 not valid for HeadX
    assert ok.all()
    # Two samples only: 179 and −179 average to ±180, not 0.
    _, m2, _ = average_intervals(np.array([0.0, 0.01]), np.array([[0, 0, 0, 179.0] + [0] * 11,
                                                                  [0, 0, 0, -179.0] + [0] * 11]),
                                 np.ones((2, 15), bool), 1.0)
    assert abs(m2[0, 3]) == pytest.approx(180.0)


def test_average_intervals_validity_and_alignment():
    times = np.arange(0.0, 1.0, 0.01)
    joints = np.tile(np.arange(15.0), (100, 1))
    valid = np.ones_like(joints, dtype=bool)
    valid[:20, 4] = False
    t_mid, mean, ok = average_intervals(times, joints, valid, 0.1, min_samples=5)
    assert t_mid.size == 10 and not ok[:2, 4].any() and ok[2:, 4].all() and np.isnan(mean[:2, 4]).all()
    # A window starting mid-stream averages the same intervals (aligned to origin_s).
    t2, m2, _ = average_intervals(times[30:], joints[30:], valid[30:], 0.1)
    np.testing.assert_allclose(t2, t_mid[3:])
    with pytest.raises(ValueError, match="interval_s must be a positive"):
        average_intervals(times, joints, valid, 0.0)


def test_refit_wraps_back_and_follows_a_rotation_through_180():
    times = np.arange(0.0, 2.0, 1 / 120)
    truth = 150.0 + 40.0 * times                        # 150° … 230°: crosses ±180
    joints = np.zeros((times.size, 15))
    joints[:, 0] = np.sin(times)
    joints[:, 3:] = ((truth[:, None] + 180.0) % 360.0) - 180.0
    valid = np.ones_like(joints, dtype=bool)
    t_mid, mean, ok = average_intervals(times, joints, valid, 0.05)
    out_t = np.linspace(0.1, 1.9, 50)
    fitted, fok = refit_joint_curves(t_mid, mean, ok, out_t)
    assert fok.all()
    assert (fitted[:, 3:] > -180).all() and (fitted[:, 3:] <= 180).all()
    err = ((fitted[:, 3:] - (150.0 + 40.0 * out_t)[:, None] + 180.0) % 360.0) - 180.0
    assert np.abs(err).max() < 1e-6
    np.testing.assert_allclose(fitted[:, 0], np.sin(out_t), atol=2e-4)  # box mean of sin: bias h²/24
    # A long gap in the samples is not bridged.
    ok2 = ok.copy()
    ok2[10:20, 3] = False
    _, fok2 = refit_joint_curves(t_mid, mean, ok2, out_t)
    gap = (out_t > t_mid[9] + 1e-9) & (out_t < t_mid[20] - 1e-9)
    assert not fok2[gap, 3].any() and fok2[~gap, 3].all() and fok2[:, 4].all()


def test_limits_then_average_then_refit_on_a_real_walk(real_joints):
    (joints, valid), _, times = real_joints["16_15.bvh"]
    valid_out, _ = apply_joint_limits(joints, valid)
    t_mid, mean, ok = average_intervals(times, joints, valid_out, 1 / 30)
    fitted, fok = refit_joint_curves(t_mid, mean, ok, times)
    inside = fok.all(axis=1)
    assert inside.mean() > 0.9
    err = ((fitted[inside, 3:] - joints[inside, 3:] + 180.0) % 360.0) - 180.0
    assert np.median(np.abs(err)) < 2.0     # 30 Hz averages keep a walk's angle curves


def test_apply_joint_limits_bad_shapes():
    with pytest.raises(ValueError, match=r"joints must be \(N, 15\)"):
        apply_joint_limits(np.zeros((3, 14)), np.ones((3, 14), bool))
    with pytest.raises(ValueError, match=r"valid must be \(3, 15\)"):
        apply_joint_limits(np.zeros((3, 15)), np.ones((3, 14), bool))
    # Invalid inputs are never 'rejected' and stay invalid.
    joints, valid = _one_limb("LeftLeg", [[-90.0, -90.0, 40.0]])
    valid[0, 9:12] = False
    valid_out, rejected = apply_joint_limits(joints, valid)
    assert not rejected.any() and not valid_out[0, 9:12].any()


def test_a_gap_between_two_different_poses_is_held_not_swept():
    """A knee that flips side across a stretch the limits rejected (θ3 −80° before, +80° after):
    a spline through the gap would straighten it and swing the thigh through poses neither end
    has; the fit holds the nearer end's pose instead. A gap between two nearby poses is still
    bridged by the spline, and frames outside any gap are untouched."""
    from motion.body.limits import hold_across_pose_changes, refit_joint_curves

    t = np.arange(30) / 60.0
    values = np.zeros((30, 15))
    values[:, 0:3] = [0.0, 1.6, 0.0]
    leg = slice(9, 12)                                   # LeftLeg θ1, θ2, θ3
    values[:, leg] = [-90.0, -30.0, -80.0]
    values[14:, leg] = [-95.0, -140.0, 80.0]           # the other pose, after the gap
    arm = slice(3, 6)                                    # LeftArm: one motion through its gap
    values[:, arm] = np.linspace([-45.0, -80.0, 10.0], [-45.0, -50.0, 30.0], 30)
    valid = np.ones((30, 15), bool)
    valid[10:14, leg] = False                            # rejected by the limits
    valid[10:14, arm] = False
    fitted, ok = refit_joint_curves(t, values, valid, t, max_gap_s=0.25)
    assert ok[10:14, leg].all() and np.abs(fitted[12, 11]) < 60.0     # the sweep: the knee nearly straight
    held = hold_across_pose_changes(t, values, valid, t, fitted, ok)
    np.testing.assert_allclose(held[10:12, leg], np.tile([-90.0, -30.0, -80.0], (2, 1)))   # nearer: before
    np.testing.assert_allclose(held[12:14, leg], np.tile([-95.0, -140.0, 80.0], (2, 1)))   # nearer: after
    np.testing.assert_allclose(held[:, arm], fitted[:, arm])                                # bridged as before
    assert -80.0 < held[12, 4] < -50.0
    np.testing.assert_allclose(held[:10], fitted[:10])
    np.testing.assert_allclose(held[14:], fitted[14:])
