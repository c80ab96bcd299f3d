"""The pair gate's second test (issue #25): a point the fixed gates refused let back in by its own
track and bones (motion.capture.pose.rescued_by_track, take_rescued_by_track; triangulate_take's
rescue_by_track, graphs/video.yaml's): on the renders' precomputed MediaPipe landmarks."""
import numpy as np

from motion.capture.multiview import load_camera_group
from motion.capture.pose import HELD_BONES, TRACK_POINTS, rescued_by_track
from motion.capture.take import triangulate_take
from tests.test_cameras import _render_take

LEGS = (3, 4, 11, 12)           # the feet and knees, limb_points order
ARMS = (1, 2, 7, 8)             # the hands and elbows: never let in


def _take_points(clip, cameras, rescue, **kw):
    """(valid (T, 13), error mm (T, 13) after each point's constant offset, the TakeTriangulation);
    kw: triangulate_take's options."""
    from bench.cameras import truth

    group = load_camera_group(clip / "calib.yaml").subset(cameras)
    t = triangulate_take(group, _render_take(clip, cameras), cameras, 15.0, 30.0, True, rescue, **kw)
    est = np.array([np.vstack([r.positions, b[0][:8]]) for r, b in zip(t.results, t.body)])
    valid = np.array([np.concatenate([r.valid, b[1][:8]]) for r, b in zip(t.results, t.body)])
    d = np.where(valid[..., None], est, np.nan) - truth(clip)[:len(est), :13]
    return valid, 1000 * np.linalg.norm(d - np.nanmedian(d, axis=0), axis=-1), t


def test_a_point_near_its_track_with_its_bones_comes_back_and_one_off_them_does_not():
    T = 12
    kept = np.full((T, 13, 3), np.nan)
    t = np.arange(T)[:, None]
    kept[:, 9] = np.hstack([0.1 + 0.0 * t, 0.9 + 0.0 * t, 0.01 * t])          # left hip, still
    kept[:, 11] = kept[:, 9] + [0.0, -0.4, 0.02]                              # left knee, a 0.4 m thigh
    kept[:, 3] = kept[:, 11] + [0.0, -0.45, -0.02]                            # left foot, a 0.45 m shin
    lengths = np.full(len(HELD_BONES), np.nan)
    lengths[HELD_BONES.index((9, 11))] = np.linalg.norm([0.0, -0.4, 0.02])
    lengths[HELD_BONES.index((11, 3))] = np.linalg.norm([0.0, -0.45, -0.02])
    cand = np.full_like(kept, np.nan)
    truth_knee = kept[:, 11].copy()
    kept[4:8, 11] = np.nan                                                   # a run of four refused knees
    cand[4, 11] = truth_knee[4] + [0.02, 0.0, 0.0]                           # right: 2 cm off
    cand[5, 11] = truth_knee[5] + [0.0, 0.0, 0.02]
    cand[6, 11] = truth_knee[6] + [0.3, 0.0, 0.0]                            # the other leg's: off its track
    cand[7, 11] = truth_knee[7] + [0.0, 0.03, 0.0]
    r = rescued_by_track(kept, cand, lengths, max_off_track_m=0.06, bone_tolerance=0.2)
    assert r[4, 11] and r[5, 11] and r[7, 11] and not r[6, 11]
    assert r.sum() == 3
    # The same candidates with a shin the take never had (the foot 0.2 m off): refused by the bone.
    kept2 = kept.copy()
    kept2[7, 3] = truth_knee[7] + [0.0, -0.2, 0.0]
    assert not rescued_by_track(kept2, cand, lengths, max_off_track_m=0.06, bone_tolerance=0.2)[7, 11]
    # A point not among those judged (a hand) stays out however near its track.
    cand_hand = np.full_like(kept, np.nan)
    kept[:, 1] = kept[:, 9] + [0.3, 0.0, 0.0]
    kept[5, 1] = np.nan
    cand_hand[5, 1] = kept[4, 1]
    assert 1 not in TRACK_POINTS and not rescued_by_track(kept, cand_hand, lengths)[5, 1]


def test_the_dance_gets_its_right_legs_back_and_its_arms_are_untouched(shared_data):
    dance = shared_data / "render" / "dance"
    v0, e0, _ = _take_points(dance, ("cam3", "cam4"), False)
    v1, e1, t = _take_points(dance, ("cam3", "cam4"), True)
    assert t.rescued is not None and t.rescued[:, list(LEGS)].sum() >= 20
    assert any("let back in by their track and bones" in line for line in t.notes())
    new = v1 & ~v0
    assert not (v0 & ~v1).any()                            # nothing the gate kept is lost
    assert not new[:, list(ARMS)].any()                    # the arms' refused keypoints stay out
    legs = new[:, list(LEGS)]
    right = (legs & (e1[:, list(LEGS)] < 60)).sum()
    wrong = (legs & (e1[:, list(LEGS)] > 100)).sum()
    assert right >= 3 * max(wrong, 1) and right >= 15, (right, wrong)


def test_the_walk_whose_gate_refuses_wrong_keypoints_lets_few_in(shared_data):
    walk = shared_data / "render" / "walk"
    # the rescue alone against the gates alone: the feet's track refusals (feet_track) left out of both,
    # as they are no part of what is tested (they move the gates' own left foot p95 by 1 mm, the margin
    # below being the rescue's)
    v0, e0, _ = _take_points(walk, ("cam1", "cam2"), False, feet_track=False)
    v1, e1, _ = _take_points(walk, ("cam1", "cam2"), True, feet_track=False)
    new = v1 & ~v0
    assert not (v0 & ~v1).any() and not new[:, list(ARMS)].any()
    assert (new & (e1 > 100)).sum() <= 2
    for p in LEGS:                                          # the legs' p95 within 10 mm of the gate's alone
        assert np.nanpercentile(e1[:, p], 95) <= np.nanpercentile(e0[:, p], 95) + 10.0
