"""motion.body.ik: exact inverse of fk_limb, the elbow/knee decision, θ1 continuity, streaming."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motion.body.model import LIMBS, Character, fk_limb, forward_kinematics
from motion.formats.bvh import clip_effector_tracks, fit_character_to_actor, parse_bvh
from motion.body.ik import BEND_PLANE_CENTRE_DEG, solve_ik, solve_limb_ik, wrap180
from motion.capture.synthetic import generated_walk

finite = dict(allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(base=st.tuples(*[st.floats(-3, 3, **finite)] * 3),
       direction=st.tuples(*[st.floats(-1, 1, **finite)] * 3).filter(lambda v: np.linalg.norm(v) > 1e-3),
       l1=st.floats(0.05, 1.0, **finite), l2=st.floats(0.05, 1.0, **finite),
       reach=st.floats(0.0, 1.0, **finite), limb=st.sampled_from(LIMBS + ("arm", "leg")),
       prev=st.one_of(st.none(), st.floats(-720, 720, **finite)))
def test_fk_of_ik_is_the_target_for_every_reachable_target(base, direction, l1, l2, reach, limb, prev):
    b = np.asarray(base)
    d = np.asarray(direction) / np.linalg.norm(direction)
    r = abs(l1 - l2) + reach * (l1 + l2 - abs(l1 - l2))
    target = (b + r * d)[None]
    sol = solve_limb_ik(b[None], target, l1, l2, limb, prev)
    assert sol.reachable.all()
    _, end = fk_limb(b, l1, l2, sol.theta)
    assert np.abs(end - target).max() < 1e-9
    assert np.all(sol.theta > -180) and np.all(sol.theta <= 180)


def test_fk_of_ik_over_many_random_targets_measures_the_error():
    rng = np.random.default_rng(1)
    worst = 0.0
    for k in range(200):
        l1, l2 = rng.uniform(0.05, 1.0, 2)
        base = rng.normal(size=(64, 3))
        d = rng.normal(size=(64, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        target = base + d * rng.uniform(abs(l1 - l2), l1 + l2, (64, 1))
        sol = solve_limb_ik(base, target, l1, l2, LIMBS[k % 4])
        worst = max(worst, float(np.abs(fk_limb(base, l1, l2, sol.theta)[1] - target).max()))
    assert worst < 1e-12, worst


@pytest.mark.parametrize("l1, l2", [(0.3, 0.25), (0.2, 0.35)])
def test_unreachable_and_too_close_targets_are_flagged_and_pointed_at(l1, l2):
    base = np.zeros((4, 3))
    d = np.array([[0.6, -0.8, 0.0], [0.0, 0.6, 0.8], [0.6, -0.8, 0.0], [0.0, 0.0, 1.0]])
    r = np.array([l1 + l2 + 0.2, 2.0, 0.5 * abs(l1 - l2), 0.2 * abs(l1 - l2)])
    target = d * r[:, None]
    sol = solve_limb_ik(base, target, l1, l2, "arm")
    assert not sol.reachable.any()
    _, end = fk_limb(base, l1, l2, sol.theta)
    far = r > l1 + l2
    # Straight limb pointing at a far target; fully folded limb pointing at a too-close one.
    np.testing.assert_allclose(end[far], d[far] * (l1 + l2), atol=1e-12)
    np.testing.assert_allclose(sol.theta[far, 2], 0.0, atol=1e-9)
    np.testing.assert_allclose(end[~far], d[~far] * abs(l1 - l2), atol=1e-12)
    np.testing.assert_allclose(np.abs(sol.theta[~far, 2]), 180.0, atol=1e-9)


def test_theta1_holds_when_the_foot_passes_straight_under_the_hip():
    # A foot swinging from behind to in front of the hip, exactly in the sagittal plane.
    z = np.linspace(-0.3, 0.3, 61)
    target = np.stack([np.zeros_like(z), -0.75 + 0.1 * np.abs(z), z], axis=1)
    sol = solve_limb_ik(np.zeros((61, 3)), target, 0.43, 0.42, "leg", side="left")
    np.testing.assert_allclose(sol.theta[:, 0], -90.0, atol=1e-9)   # one plane throughout
    assert sol.held[30] and sol.held.sum() == 1                     # z = 0: right under the hip
    assert (sol.theta[:, 2] <= 0).all()                             # the knee keeps bending forward
    _, end = fk_limb(np.zeros(3), 0.43, 0.42, sol.theta)
    np.testing.assert_allclose(end, target, atol=1e-12)


def test_target_under_the_base_with_no_history_uses_the_canonical_plane():
    sol = solve_limb_ik(np.zeros((1, 3)), np.array([[0.0, -0.5, 0.0]]), 0.29, 0.26, "RightArm")
    assert sol.theta[0, 0] == pytest.approx(BEND_PLANE_CENTRE_DEG["RightArm"])
    sol = solve_limb_ik(np.zeros((1, 3)), np.array([[0.0, -0.5, 0.0]]), 0.29, 0.26, "RightArm", theta1_prev=-120.0)
    assert sol.theta[0, 0] == pytest.approx(-120.0)


def test_hold_radius_trades_exactness_for_a_steady_plane():
    # Noise around a hand hanging under the shoulder turns the azimuth at random.
    rng = np.random.default_rng(3)
    target = np.array([0.0, -0.5, 0.0]) + rng.normal(scale=0.005, size=(200, 3))
    base = np.zeros((200, 3))
    exact = solve_limb_ik(base, target, 0.29, 0.26, "arm")
    held = solve_limb_ik(base, target, 0.29, 0.26, "arm", hold_radius=0.03)
    assert np.ptp(exact.theta[:, 0]) > 90 and held.held.all()
    assert np.ptp(held.theta[:, 0]) == 0.0
    err = np.linalg.norm(fk_limb(base, 0.29, 0.26, held.theta)[1] - target, axis=1)
    rho = np.hypot(target[:, 0], target[:, 2])
    assert (err <= rho + 1e-12).all()   # the error is at most the horizontal distance


def test_theta1_is_continuous_modulo_180_and_never_jumps():
    # A hand circling its shoulder horizontally: θ1 follows it without a 180° jump.
    a = np.radians(np.arange(0, 720, 3.0))
    target = np.stack([0.3 * np.cos(a), -0.3 + 0 * a, -0.3 * np.sin(a)], axis=1)
    sol = solve_limb_ik(np.zeros_like(target), target, 0.29, 0.26, "LeftArm")
    assert np.abs(wrap180(np.diff(sol.theta[:, 0]))).max() <= 3.0 + 1e-9
    np.testing.assert_allclose(fk_limb(np.zeros(3), 0.29, 0.26, sol.theta)[1], target, atol=1e-12)


def test_windows_with_state_equal_the_whole_clip():
    _, joints, positions = generated_walk(3.0, 60.0, seed=4)
    ch = Character()
    valid = np.ones(positions.shape[:2], dtype=bool)
    valid[50:70, 1] = False
    whole = solve_ik(positions, valid, ch)
    state, parts = None, []
    for s in range(0, len(positions), 37):
        part = solve_ik(positions[s:s + 37], valid[s:s + 37], ch, state)
        state = part.theta1_last
        parts.append(part.joints)
    np.testing.assert_allclose(np.concatenate(parts), whole.joints, atol=1e-9, equal_nan=True)


def test_solve_ik_recovers_the_generated_walks_angles_exactly():
    _, joints, positions = generated_walk(4.0, 50.0, seed=2)
    sol = solve_ik(positions, np.ones(positions.shape[:2], bool), Character())
    assert sol.valid.all() and not sol.unreachable.any()
    # Same representation as the generator (legs θ1 = −90°, knees θ3 ≤ 0; arms elbows θ3 > 0).
    np.testing.assert_allclose(wrap180(sol.joints[:, 3:] - joints[:, 3:]), 0.0, atol=1e-7)
    np.testing.assert_allclose(forward_kinematics(sol.joints, Character()), positions, atol=1e-12)


def test_solve_ik_validity_and_shapes():
    _, _, positions = generated_walk(1.0, 30.0, seed=0)
    valid = np.ones(positions.shape[:2], bool)
    valid[3, 0] = False      # no head: no root, no limb
    valid[5, 4] = False      # no right foot: only the right leg
    positions = positions.copy()
    positions[7, 2] = np.nan  # NaN counts as missing
    sol = solve_ik(positions, valid, Character())
    assert sol.joints.shape == (30, 15) and sol.valid.shape == (30, 15) and sol.unreachable.shape == (30, 4)
    assert not sol.valid[3].any() and np.isnan(sol.joints[3]).all()
    assert sol.valid[5, :12].all() and not sol.valid[5, 12:].any()
    assert not sol.valid[7, 6:9].any() and sol.valid[7, 3:6].all()
    with pytest.raises(ValueError, match=r"effectors must be \(N, 5, 3\)"):
        solve_ik(positions[:, :4], valid[:, :4], Character())
    with pytest.raises(ValueError, match="limb must be"):
        solve_limb_ik(np.zeros((1, 3)), np.ones((1, 3)), 0.3, 0.3, "tail")
    with pytest.raises(ValueError, match="l2 must be a positive length"):
        solve_limb_ik(np.zeros((1, 3)), np.ones((1, 3)), 0.3, -1.0, "arm")


def _perpendicular(base, end, point):
    d = end - base
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    v = point - base
    return v - (v * d).sum(axis=1, keepdims=True) * d


@pytest.fixture(scope="module")
def real_tracks(mocap_clips):
    return {p.name: clip_effector_tracks(parse_bvh(p.read_text(), p.name)) for p in mocap_clips}


def test_real_clips_on_the_actors_bases_knees_forward_elbows_back_no_jumps(real_tracks):
    worst, naive_jumps = 0.0, 0.0
    for name, tr in real_tracks.items():
        for i, limb in enumerate(LIMBS):
            b, m, p = tr.bases[:, i], tr.middles[:, i], tr.positions[:, i + 1]
            l1 = np.median(np.linalg.norm(m - b, axis=1))
            l2 = np.median(np.linalg.norm(p - m, axis=1))
            sol = solve_limb_ik(b, p, l1, l2, limb)
            mid, end = fk_limb(b, l1, l2, sol.theta)
            worst = max(worst, float(np.abs(end - p).max()))
            assert sol.reachable.all(), (name, limb)
            # No 180° jumps: θ1 changes by well under 180° between frames, over the whole clip,
            # where the bare azimuth (the seed's θ1 with α ≥ 0) flips by ~180° under the hip.
            assert np.abs(wrap180(np.diff(sol.theta[:, 0]))).max() < 90.0, (name, limb)
            if limb.endswith("Leg"):
                azimuth = np.degrees(np.arctan2(-(p - b)[:, 2], (p - b)[:, 0]))
                naive_jumps = max(naive_jumps, np.abs(wrap180(np.diff(azimuth))).max())
            side = _perpendicular(b, p, mid)     # where the model's elbow/knee sits off the line
            actual = _perpendicular(b, p, m)
            if limb.endswith("Leg"):
                assert side[:, 2].min() > -1e-9, (name, limb)   # knee in front of the hip-ankle line
                bent = np.linalg.norm(actual, axis=1) > 0.05
                agree = ((side * actual).sum(axis=1) > 0)[bent].mean()
                assert agree > 0.9, (name, limb, agree)         # on the actor's knee's side
            else:
                # Elbow behind or below the shoulder-wrist line, never in front and above it.
                assert not ((side[:, 2] > 1e-9) & (side[:, 1] > 1e-9)).any(), (name, limb)
    assert worst < 1e-12, worst
    assert naive_jumps > 150.0, naive_jumps


def test_real_clips_on_the_fitted_character(real_tracks):
    for name, tr in real_tracks.items():
        ch = fit_character_to_actor(tr)
        sol = solve_ik(tr.positions, np.ones(tr.positions.shape[:2], bool), ch)
        assert sol.unreachable.mean() < 0.01, name
        fk = forward_kinematics(sol.joints, ch)
        ok = ~sol.unreachable
        err = np.linalg.norm(fk[:, 1:] - tr.positions[:, 1:], axis=-1)
        assert err[ok].max() < 1e-9, name
        assert np.abs(wrap180(np.diff(sol.joints[:, 3::3], axis=0))).max() < 90.0, name
