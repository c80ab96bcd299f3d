"""The seed's limb-length check (eq. 1): reachable poses pass, overstretched limbs are flagged."""
from __future__ import annotations

import numpy as np
import pytest

from motion.body.model import Character, forward_kinematics, limb_bases
from motion.formats.bvh import fit_character_to_actor
from motion.body.lengths import LengthCheckError, check_limb_lengths, clamp_limb_lengths, limb_reach_ratio
from motion.curves.noise import corrupt_tracks
from tests.conftest import clip_tracks

CHAR = Character()


def _poses(n=500, seed=0):
    """Random reachable poses through the conventions' FK (head 1.5 m up, angles anywhere)."""
    rng = np.random.default_rng(seed)
    joints = np.zeros((n, 15))
    joints[:, 0:3] = [0.0, 1.5, 0.0]
    joints[:, 3:] = rng.uniform(-180, 180, (n, 12))
    return forward_kinematics(joints, CHAR)


def test_reachable_poses_pass_and_straight_limbs_sit_at_ratio_one():
    pos = _poses()
    valid = np.ones(pos.shape[:2], dtype=bool)
    assert not check_limb_lengths(pos, valid, CHAR).any()
    straight = np.zeros((1, 15))
    straight[0, 0:3] = [0, 1.5, 0]
    straight[0, 4::3] = -90.0       # every limb hanging straight down (theta3 = 0)
    np.testing.assert_allclose(limb_reach_ratio(forward_kinematics(straight, CHAR), CHAR), 1.0)


@pytest.mark.parametrize("stretch, flagged", [(1.03, False), (1.08, True)])
def test_overstretched_effectors_are_flagged_beyond_the_tolerance(stretch, flagged):
    pos = _poses(n=50, seed=1)
    bases = limb_bases(pos[:, 0], CHAR)
    full = CHAR.limb_lengths().sum(axis=1)
    # put the right foot (limb 3) exactly `stretch` x its full length from its hip
    d = pos[:, 4] - bases[:, 3]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pos[:, 4] = bases[:, 3] + stretch * full[3] * d
    mask = check_limb_lengths(pos, np.ones((50, 5), bool), CHAR, tolerance=0.05)
    assert mask[:, 4].all() == flagged and mask[:, 4].any() == flagged
    assert not mask[:, :4].any()


def test_head_never_flagged_and_unjudgeable_samples_left_alone():
    pos = _poses(n=20, seed=2)
    pos[:, 1] += [5.0, 0.0, 0.0]            # every left hand far away
    valid = np.ones((20, 5), dtype=bool)
    valid[:5, 1] = False                     # invalid hand: not judged
    valid[5:10, 0] = False                   # head unknown, so the base is unknown: not judged
    pos[10, 0] = np.nan                      # NaN head claimed valid: not judged either
    mask = check_limb_lengths(pos, valid, CHAR)
    assert not mask[:, 0].any()
    assert not mask[:11, 1].any() and mask[11:, 1].all()


def test_window_and_single_frame_forms():
    pos = _poses(n=10, seed=3)
    pos[4, 2] += [0.0, -3.0, 0.0]
    valid = np.ones((10, 5), dtype=bool)
    whole = check_limb_lengths(pos, valid, CHAR)
    one = check_limb_lengths(pos[4], valid[4], CHAR)
    assert one.shape == (5,)
    np.testing.assert_array_equal(one, whole[4])


def test_bad_input_is_named():
    pos = _poses(n=3)
    with pytest.raises(LengthCheckError, match="positions"):
        check_limb_lengths(pos[:, :4], np.ones((3, 4), bool), CHAR)
    with pytest.raises(LengthCheckError, match="valid"):
        check_limb_lengths(pos, np.ones((3, 4), bool), CHAR)
    with pytest.raises(LengthCheckError, match="tolerance"):
        check_limb_lengths(pos, np.ones((3, 5), bool), CHAR, tolerance=-0.1)
    with pytest.raises(LengthCheckError, match="character"):
        check_limb_lengths(pos, np.ones((3, 5), bool), {"thigh": 0.4})


def test_real_clips_within_reach_of_the_actors_character(mocap_clips):
    """Real motion fits its own actor's limbs; triangulation noise alone rarely breaks the 5 %."""
    for path in mocap_clips:
        tracks = clip_tracks(path)
        actor = fit_character_to_actor(tracks)
        valid = np.ones((tracks.n_frames, 5), dtype=bool)
        assert check_limb_lengths(tracks.positions, valid, actor).mean() <= 0.002, path.name
        noisy, nvalid, _ = corrupt_tracks(tracks.times, tracks.positions, seed=3, outlier_rate=0.0)
        assert check_limb_lengths(noisy, nvalid, actor)[:, 1:].mean() <= 0.01, path.name


def test_real_outliers_that_overstretch_are_caught(mocap_clips):
    """Outliers pulling a hand or foot away from its limb base are flagged; others need outliers.py."""
    for path in mocap_clips:
        tracks = clip_tracks(path)
        actor = fit_character_to_actor(tracks)
        noisy, valid, truth = corrupt_tracks(tracks.times, tracks.positions, seed=6)
        mask = check_limb_lengths(noisy, valid, actor)
        clean_head = ~truth[:, :1]
        ratio = limb_reach_ratio(noisy, actor)
        stretched = truth[:, 1:] & clean_head & (ratio > 1.15)
        assert stretched.any(), path.name
        assert mask[:, 1:][stretched].all(), path.name
        # a wrong head moves every base: flags then fall on limbs whose effector is fine
        judged_clean = ~truth[:, 1:] & clean_head & valid[:, 1:]
        assert mask[:, 1:][judged_clean].mean() <= 0.01, path.name


# --- the length check that knows the noise (clamp_limb_lengths) -------------------------------

def _stretched(stretch_m, limb=3, n=40, seed=4):
    """Reachable poses with one limb's effector put `stretch_m` beyond its full reach."""
    pos = _poses(n=n, seed=seed)
    bases = limb_bases(pos[:, 0], CHAR)
    full = CHAR.limb_lengths().sum(axis=1)
    d = pos[:, limb + 1] - bases[:, limb]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pos[:, limb + 1] = bases[:, limb] + (full[limb] + stretch_m) * d
    return pos, d, bases


def test_within_the_tolerance_an_effector_is_pulled_onto_the_reach_sphere_along_its_direction():
    pos, d, bases = _stretched(0.012)
    valid = np.ones((len(pos), 5), bool)
    out, clamped, rejected = clamp_limb_lengths(pos, valid, CHAR, tolerance_m=0.02)
    assert clamped[:, 4].all() and not clamped[:, :4].any() and not rejected.any()
    full = CHAR.limb_lengths().sum(axis=1)[3]
    np.testing.assert_allclose(out[:, 4], bases[:, 3] + full * d, atol=1e-12)
    np.testing.assert_array_equal(out[:, :4], pos[:, :4])
    np.testing.assert_allclose(limb_reach_ratio(out, CHAR)[:, 3], 1.0, atol=1e-12)


def test_beyond_the_tolerance_it_is_rejected_and_left_where_it_was():
    pos, _, _ = _stretched(0.05, limb=0)
    valid = np.ones((len(pos), 5), bool)
    out, clamped, rejected = clamp_limb_lengths(pos, valid, CHAR, tolerance_m=[0.02, 0.02, 0.02, 0.02])
    assert rejected[:, 1].all() and not rejected[:, [0, 2, 3, 4]].any() and not clamped.any()
    np.testing.assert_array_equal(out, pos)
    # the seed's rule is the tolerance 0 (anything beyond reach is rejected)
    _, c0, r0 = clamp_limb_lengths(_stretched(0.001)[0], valid, CHAR, 0.0)
    assert r0[:, 4].all() and not c0.any()


def test_reachable_and_unjudgeable_samples_are_untouched():
    pos = _poses(n=50, seed=7)
    valid = np.ones((50, 5), bool)
    out, clamped, rejected = clamp_limb_lengths(pos, valid, CHAR, 0.01)
    np.testing.assert_array_equal(out, pos)
    assert not clamped.any() and not rejected.any()
    far, _, _ = _stretched(0.5)
    valid[:10, 0] = False                      # no head: base unknown
    valid[10:20, 4] = False                    # the foot itself invalid
    _, clamped, rejected = clamp_limb_lengths(far[:40], valid[:40], CHAR, 0.01)
    assert not rejected[:20].any() and rejected[20:, 4].all() and not clamped.any()


def test_clamp_bad_input_is_named():
    pos = _poses(n=3)
    valid = np.ones((3, 5), bool)
    with pytest.raises(LengthCheckError, match="tolerance_m"):
        clamp_limb_lengths(pos, valid, CHAR, -0.01)
    with pytest.raises(LengthCheckError, match="tolerance_m"):
        clamp_limb_lengths(pos, valid, CHAR, [0.01, np.nan, 0.0, 0.0])
    with pytest.raises(LengthCheckError, match="character"):
        clamp_limb_lengths(pos, valid, None, 0.01)


def test_real_noisy_clips_are_clamped_not_rejected_within_three_sigma_of_their_jitter(mocap_clips):
    """The actor estimated from the noisy clip itself, the tolerance 3 sigma of its measured jitter:
    noise alone rejects (almost) no hand or foot of a clean pose."""
    from motion.body.actor import estimate_actor
    from motion.curves.outliers import detect_outliers

    for path in mocap_clips:
        tracks = clip_tracks(path)
        noisy, valid, truth = corrupt_tracks(tracks.times, tracks.positions, seed=3, outlier_rate=0.0)
        valid = valid & ~detect_outliers(tracks.times, noisy, valid)
        est = estimate_actor(tracks.times, noisy, valid)
        tol = 3.0 * float(np.max(est.noise_m[1:]))
        _, clamped, rejected = clamp_limb_lengths(noisy, valid, est.character, tol)
        seed_rule = check_limb_lengths(noisy, valid, est.character, tolerance=0.0)
        print(path.stem, f"tolerance {1000 * tol:.0f} mm: clamped {clamped.mean():.2%}, rejected {rejected.mean():.2%}"
              f" (seed rule at the same lengths {seed_rule.mean():.2%})")
        assert rejected[:, 1:].mean() <= 0.005, path.stem
        assert clamped.any(), path.stem


def test_every_bone_of_the_whole_body_is_judged_against_the_full_bodys_lengths():
    """check_bone_lengths on the full body's own FK (motion.body.full; the clavicles level, which the
    shoulders' width assumes): nothing off in any pose; a
    forearm stretched rejects the wrist alone, a shoulder moved sideways both shoulders (a width),
    a rejected elbow leaves its forearm unjudged, an invalid point is never rejected."""
    from motion.body.full import HUMANOID_JOINTS, JOINT_KEYPOINTS, KEYPOINTS, FullBody, full_body_fk
    from motion.body.lengths import BONES, bone_lengths_of_body, check_bone_lengths

    body = FullBody()
    lengths = bone_lengths_of_body(body)
    assert lengths["left upper arm"] == pytest.approx(body.left_upper_arm)
    assert lengths["shoulder width"] == pytest.approx(2 * body.shoulder_half_width)
    rng = np.random.default_rng(3)
    rot = rng.uniform(-40, 40, (20, len(HUMANOID_JOINTS), 3))
    rot[:, [HUMANOID_JOINTS.index("LeftShoulder"), HUMANOID_JOINTS.index("RightShoulder")]] = 0.0   # clavicles level
    X = full_body_fk(rng.normal(0, 1, (20, 3)), rot, body)
    at = {k: X[:, HUMANOID_JOINTS.index(j)] for j, k in JOINT_KEYPOINTS.items()}
    names = [k for k in KEYPOINTS if k in at]
    pts = np.stack([at[k] for k in names], axis=1)
    valid = np.ones(pts.shape[:2], bool)
    off, counts = check_bone_lengths(pts, valid, names, lengths, 0.1)
    assert not off.any() and counts == {}, counts
    i = {n: k for k, n in enumerate(names)}
    bad = pts.copy()
    bad[0, i["LeftHand"]] += 0.5 * (bad[0, i["LeftHand"]] - bad[0, i["LeftElbow"]])      # forearm x 1.5
    bad[1, i["RightShoulder"]] += (bad[1, i["RightShoulder"]] - bad[1, i["LeftShoulder"]]) * 0.5
    bad[2, i["LeftElbow"]] += [0.0, 0.2, 0.0]                                          # upper arm off
    v = valid.copy()
    v[3, i["LeftKnee"]] = False
    bad[3, i["LeftKnee"]] += 5.0                                                         # invalid: not judged
    off, counts = check_bone_lengths(bad, v, names, lengths, 0.1)
    assert np.argwhere(off[0]).ravel().tolist() == [i["LeftHand"]]
    assert set(np.argwhere(off[1]).ravel()) == {i["LeftShoulder"], i["RightShoulder"]}
    assert np.argwhere(off[2]).ravel().tolist() == [i["LeftElbow"]]                  # not its wrist too
    assert not off[3].any()
    assert counts["left forearm"] == 1 and counts["shoulder width"] == 1 and counts["left upper arm"] == 1
    assert {b[0] for b in BONES} == set(lengths)
    with pytest.raises(LengthCheckError, match="expected"):
        check_bone_lengths(pts[:, :3], valid, names, lengths)


def test_a_whole_bodys_hands_and_feet_are_judged_from_their_measured_limb_bases(shared_data):
    """clamp_limb_reach on the rendered walk's exact joints (a person walking a circle, issue #25):
    no true hand or foot is rejected, where the seed's head model (its shoulders and hips at fixed
    offsets from the head, facing one way) rejects true ones as the person turns; a foot moved
    beyond its leg's reach is rejected when its knee is not measured, and left to the bones when it is."""
    from bench.truth import POINTS, load_truth, truth_bones
    from motion.body.lengths import LIMB_CHAINS, clamp_limb_reach
    from motion.body.model import Character

    clip = shared_data / "render" / "walk"
    if not (clip / "truth.csv").is_file():
        pytest.skip(f"no rendered walk at {clip}")
    X = load_truth(clip)
    lengths = truth_bones(X)
    valid = np.ones(X.shape[:2], bool)
    out, clamped, rejected, judged = clamp_limb_reach(X, valid, POINTS, lengths, tolerance_m=0.01)
    assert judged.all() and not rejected.any() and not clamped.any()        # the knees and elbows are there
    no_middles = valid.copy()
    no_middles[:, [POINTS.index(c[2]) for c in LIMB_CHAINS]] = False
    out, clamped, rejected, judged = clamp_limb_reach(X, no_middles, POINTS, lengths, tolerance_m=0.01)
    assert judged.all() and not rejected.any()
    # the seed's head model, its limbs as long as the truth's, the bases' offsets from the head
    # measured on the first frame: as the person turns its bases leave the real ones
    head = X[:, POINTS.index("Head")]
    off = {c[1]: X[0, POINTS.index(c[1])] - head[0] for c in LIMB_CHAINS}
    ch = Character(head_height=float(head[0, 1]), shoulder_half_width=float(abs(off["LeftShoulder"][0])),
                   shoulder_drop=float(-off["LeftShoulder"][1]), hip_half_width=float(abs(off["LeftHip"][0])),
                   hip_drop=float(-off["LeftHip"][1]), upper_arm=lengths["left upper arm"],
                   forearm=lengths["left forearm"], thigh=lengths["left thigh"], shin=lengths["left shin"])
    five = X[:, [POINTS.index(n) for n in ("Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot")]]
    _, _, seed_rejected = clamp_limb_lengths(five, np.ones(five.shape[:2], bool), ch, 0.01)
    assert seed_rejected[:, 1:].mean() > 0.02, seed_rejected[:, 1:].mean()
    # a foot 30 % of its leg beyond reach: rejected without its knee, left to the bones with it
    foot, hip = POINTS.index("LeftFoot"), POINTS.index("LeftHip")
    far = X.copy()
    far[10, foot] = X[10, hip] + (X[10, foot] - X[10, hip]) / np.linalg.norm(X[10, foot] - X[10, hip]) * 1.3 * (
        lengths["left thigh"] + lengths["left shin"])
    _, _, rejected, _ = clamp_limb_reach(far, no_middles, POINTS, lengths, tolerance_m=0.01)
    assert np.argwhere(rejected).tolist() == [[10, foot]]
    _, _, rejected, _ = clamp_limb_reach(far, valid, POINTS, lengths, tolerance_m=0.01)
    assert not rejected.any()
    # just beyond reach, within the noise: pulled onto the sphere along its direction
    near = X.copy()
    leg = lengths["left thigh"] + lengths["left shin"]
    d = (X[20, foot] - X[20, hip]) / np.linalg.norm(X[20, foot] - X[20, hip])
    near[20, foot] = X[20, hip] + d * (leg + 0.005)
    out, clamped, rejected, _ = clamp_limb_reach(near, no_middles, POINTS, lengths, tolerance_m=0.01)
    assert clamped[20, foot] and not rejected.any()
    assert np.linalg.norm(out[20, foot] - X[20, hip]) == pytest.approx(leg)
    with pytest.raises(LengthCheckError, match="expected"):
        clamp_limb_reach(X[:, :3], valid, POINTS, lengths)


def _rendered_hips(shared_data, clip, pair):
    """The rendered `clip` seen by `pair`: the plain DLT of MediaPipe's precomputed hips, nose and ears
    (names, points (T, 5, 3), valid (T, 5)), the hips' width over the take (m) and each hip's distance
    to the truth after its constant offset in the body's frame (T, 2) mm (bench/truth.py's scoring)."""
    from bench import truth as T
    from bench.renders import render_keypoints
    from motion.capture.multiview import load_camera_group
    from motion.capture.pose import KEYPOINT_NAMES

    render = shared_data / "render"
    if not (render / clip / "truth.csv").exists():
        pytest.skip(f"the rendered {clip} is not at {render / clip}")
    kp = [render_keypoints(clip, cam, root=render)[0] for cam in pair]
    names = ["LeftHip", "RightHip", "Nose", "LeftEar", "RightEar"]
    k = [KEYPOINT_NAMES.index(n) for n in ("left_hip", "right_hip", "nose", "left_ear", "right_ear")]
    group = load_camera_group(render / clip / "calib.yaml", list(pair))
    r = group.triangulate(np.stack([p[:, k] for p in kp]), None, max_reprojection_px=np.inf)
    X = np.where(r.valid[..., None], r.points, np.nan)
    truth = T.load_truth(render / clip)
    hips = np.full(truth.shape, np.nan)
    hips[:, [T.POINTS.index("LeftHip"), T.POINTS.index("RightHip")]] = X[:, :2]
    err = T.distances_mm(T.per_point_offsets(hips, truth, T.body_frames(truth)), truth)
    width = float(np.nanmedian(np.linalg.norm(X[:, 0] - X[:, 1], axis=-1)))
    return names, X, r.valid, width, err[:, [T.POINTS.index("LeftHip"), T.POINTS.index("RightHip")]]


@pytest.mark.filterwarnings("ignore:Mean of empty slice")      # the truth's other points have no DLT here
@pytest.mark.parametrize("clip", ["walk", "dance"])
def test_hips_off_their_width_but_on_the_facing_are_kept(shared_data, clip):
    """The rendered walk (where HIP_FACING_DEG was chosen) and dance (held out), cam3 + cam4 (85° apart):
    the hips' width is 10-14 cm, 25 % of it less than two landmarks' scatter, and the width check
    rejected both hips in frames where both were within 50 mm of the truth (walk 16, dance 45 of the
    plain DLT's 120 frames). Judged by the facing, at most 40 % of those are rejected (4 and 16), and
    every frame whose hips' line lies more than 90° from the facing (crossed) still is."""
    from motion.body.lengths import HIP_FACING_DEG, check_bone_lengths, widths_from_facing_deg

    names, X, valid, width, err = _rendered_hips(shared_data, clip, ["cam3", "cam4"])
    lengths = {"hip width": width}
    before, _ = check_bone_lengths(X, valid, names, lengths)
    after, _ = check_bone_lengths(X, valid, names, lengths, facing_deg=HIP_FACING_DEG)
    right = (err <= 50.0).all(axis=1)
    crossed = widths_from_facing_deg(X, valid, names, "LeftHip", "RightHip") > 90.0
    assert (before[:, 0] & right).sum() >= 8
    assert (after[:, 0] & right).sum() <= 0.4 * (before[:, 0] & right).sum()
    assert np.array_equal(after[:, 0], after[:, 1])                       # a width rejects both ends
    assert not (after & ~before).any()                                    # the facing only keeps
    off = before[:, 0]
    assert (after[:, 0] | ~(off & crossed)).all()


def test_a_width_is_off_only_beyond_two_landmarks_scatter():
    """check_bone_lengths(width_tolerance_m=...): a width (shoulders, hips) off its length by less than
    the tolerance is kept whatever its fraction, one off by more is rejected at both ends as before;
    the bones that are not widths keep their relative tolerance alone."""
    from motion.body.lengths import WIDTH_TOLERANCE_M, check_bone_lengths

    names = ["LeftShoulder", "RightShoulder", "LeftElbow"]
    lengths = {"shoulder width": 0.15, "left upper arm": 0.25}
    X = np.zeros((3, 3, 3))
    X[:, 1, 0] = -np.array([0.15 + 0.05, 0.15 + 0.09, 0.15])      # width 5 cm (33 %) and 9 cm off, then right
    X[:, 2] = [0.0, -0.25, 0.0]
    X[2, 2] = [0.0, -0.32, 0.0]                                     # upper arm 7 cm (28 %) off
    valid = np.ones((3, 3), bool)
    before, _ = check_bone_lengths(X, valid, names, lengths)
    after, counts = check_bone_lengths(X, valid, names, lengths, width_tolerance_m=WIDTH_TOLERANCE_M)
    assert before[0, :2].all() and before[1, :2].all() and before[2, 2]
    assert not after[0].any()                                       # within two landmarks' scatter
    assert after[1, :2].all() and not after[1, 2]                   # beyond it: both ends, as before
    assert after[2, 2] and not after[2, :2].any()                   # not a width: its fraction alone
    assert counts == {"shoulder width": 1, "left upper arm": 1}
    # the hips judged by the facing keep that rule alone: a width 5 cm off, its line turned 90°, rejected
    hips = ["LeftHip", "RightHip", "Nose", "LeftEar", "RightEar"]
    H = np.array([[[0.0, 1.0, 0.0], [0.0, 1.0, 0.17], [0.0, 1.7, 0.1], [0.08, 1.6, 0.0], [-0.08, 1.6, 0.0]]])
    ok = np.ones((1, 5), bool)
    for facing, out in ((None, False), (45.0, True)):
        off, _ = check_bone_lengths(H, ok, hips, {"hip width": 0.12}, facing_deg=facing,
                                    width_tolerance_m=WIDTH_TOLERANCE_M)
        assert off[0, :2].all() == out and off[0, :2].any() == out
    with pytest.raises(LengthCheckError, match="width_tolerance_m"):
        check_bone_lengths(X, valid, names, lengths, width_tolerance_m=-0.01)


def _rendered_shoulders(shared_data, pair):
    """The rendered dance seen by `pair`: the plain DLT of MediaPipe's precomputed shoulders (points
    (T, 2, 3), valid (T, 2)), their width over the take (m) and each one's distance to the truth
    after its constant offset in the body's frame (T, 2) mm (bench/truth.py's scoring)."""
    from bench import truth as T
    from bench.renders import render_keypoints
    from motion.capture.multiview import load_camera_group
    from motion.capture.pose import KEYPOINT_NAMES

    render = shared_data / "render"
    if not (render / "dance" / "truth.csv").exists():
        pytest.skip(f"the rendered dance is not at {render / 'dance'}")
    k = [KEYPOINT_NAMES.index(n) for n in ("left_shoulder", "right_shoulder")]
    kp = [render_keypoints("dance", cam, root=render)[0][:, k] for cam in pair]
    r = load_camera_group(render / "dance" / "calib.yaml", list(pair)).triangulate(np.stack(kp), None,
                                                                                   max_reprojection_px=np.inf)
    X = np.where(r.valid[..., None], r.points, np.nan)
    truth = T.load_truth(render / "dance")
    at = [T.POINTS.index("LeftShoulder"), T.POINTS.index("RightShoulder")]
    pts = np.full(truth.shape, np.nan)
    pts[:, at] = X
    err = T.distances_mm(T.per_point_offsets(pts, truth, T.body_frames(truth)), truth)[:, at]
    return X, r.valid, float(np.nanmedian(np.linalg.norm(X[:, 0] - X[:, 1], axis=-1))), err


@pytest.mark.filterwarnings("ignore:Mean of empty slice")      # the truth's other points have no DLT here
def test_shoulders_within_two_landmarks_scatter_of_their_width_are_kept(shared_data):
    """The rendered dance's back views (issue #25): its shoulders' width over the take is MediaPipe's,
    short of the truth's, and 25 % of it rejected both shoulders where both lay within 50 mm of the
    truth (cam3 + cam4: 7 frames of the plain DLT's 120); within WIDTH_TOLERANCE_M at most 2 are. The
    shoulders a view threw far off (cam2 + cam3: one more than 150 mm from the truth, 7 frames) are
    still rejected."""
    from motion.body.lengths import WIDTH_TOLERANCE_M, check_bone_lengths

    names = ["LeftShoulder", "RightShoulder"]
    X, valid, width, err = _rendered_shoulders(shared_data, ["cam3", "cam4"])
    right = (err <= 50.0).all(axis=1)
    before, _ = check_bone_lengths(X, valid, names, {"shoulder width": width})
    after, _ = check_bone_lengths(X, valid, names, {"shoulder width": width}, width_tolerance_m=WIDTH_TOLERANCE_M)
    assert (before[:, 0] & right).sum() >= 5
    assert (after[:, 0] & right).sum() <= 2
    assert not (after & ~before).any()                                    # the tolerance only keeps
    X, valid, width, err = _rendered_shoulders(shared_data, ["cam2", "cam3"])
    gross = (err > 150.0).any(axis=1)
    after, _ = check_bone_lengths(X, valid, names, {"shoulder width": width}, width_tolerance_m=WIDTH_TOLERANCE_M)
    assert gross.sum() >= 5 and after[gross, 0].all()


def _trunk(turn_deg, facing_seen=True):
    """Frames of a person facing +Z (left +X) whose shoulders' and hips' lines have turned by
    `turn_deg` about the vertical from the person's left: names, points (N, 7, 3), valid (N, 7)."""
    names = ["LeftShoulder", "RightShoulder", "LeftHip", "RightHip", "Nose", "LeftEar", "RightEar"]
    a = np.radians(np.asarray(turn_deg, dtype=float))
    u = np.stack([np.cos(a), np.zeros_like(a), np.sin(a)], axis=1)
    X = np.zeros((len(a), 7, 3))
    X[:, 0], X[:, 1] = [0, 1.4, 0] + 0.09 * u, [0, 1.4, 0] - 0.09 * u
    X[:, 2], X[:, 3] = [0, 0.9, 0] + 0.06 * u, [0, 0.9, 0] - 0.06 * u
    X[:, 4], X[:, 5], X[:, 6] = [0, 1.6, 0.1], [0.07, 1.6, 0], [-0.07, 1.6, 0]
    valid = np.ones((len(a), 7), dtype=bool)
    if not facing_seen:
        valid[:, 4] = False
    return names, X, valid


def test_the_shoulders_and_hips_lines_turned_from_the_facing_are_rejected():
    """widths_against_facing: below 90° (max_deg, FACING_LINES) a width whose line lies farther than
    that from the person's left of the facing is rejected (both points) whatever its length; the
    default (the hips, beyond 90°) is the crossed test as before; unseen faces and invalid points are
    never judged; bad degrees are named."""
    from motion.body.lengths import FACING_LINE_DEG, FACING_LINES, widths_against_facing

    turns = [0, -40, 54, -56, 80, 100, -170]
    names, X, valid = _trunk(turns)
    lines = widths_against_facing(X, valid, names, FACING_LINES, FACING_LINE_DEG)
    assert FACING_LINE_DEG == 55.0
    assert lines[:, :4].tolist() == [[abs(t) > 55] * 4 for t in turns]
    assert not lines[:, 4:].any()                                           # the head is never rejected
    crossed = widths_against_facing(X, valid, names)
    assert crossed[:, 2].tolist() == [abs(t) > 90 for t in turns] and not crossed[:, :2].any()
    names, X, valid = _trunk(turns, facing_seen=False)
    assert not widths_against_facing(X, valid, names, FACING_LINES, 10.0).any()
    names, X, valid = _trunk(turns)
    valid[:, 1] = False                                                     # a shoulder not measured
    out = widths_against_facing(X, valid, names, FACING_LINES, 55.0)
    assert not out[:, :2].any() and out[:, 2].tolist() == [abs(t) > 55 for t in turns]
    with pytest.raises(LengthCheckError, match="max_deg"):
        widths_against_facing(X, valid, names, FACING_LINES, 200.0)


def _line_error_deg(X, truth, names, a, b):
    from bench import truth as T

    d = X[:, names.index(a)] - X[:, names.index(b)]
    e = truth[:, T.POINTS.index(a)] - truth[:, T.POINTS.index(b)]
    x = np.degrees(np.arctan2(d[:, 2], d[:, 0]) - np.arctan2(e[:, 2], e[:, 0]))
    return np.abs((x + 180.0) % 360.0 - 180.0)


@pytest.mark.parametrize("apart", [False, True])
def test_lines_turned_from_the_facing_are_the_farther_from_the_truth(shared_data, apart):
    """The rendered walk (where FACING_LINE_DEG was chosen) on its four pairs 75-105° apart and the
    dance's cam3 + cam4 (held out), MediaPipe's precomputed landmarks, left and right decided over the
    take (the limbs whole, or the shoulders and hips apart: the triangulate node's
    left_right_trunk_apart): the shoulders' and hips' lines rejected at 55° (and not crossed) lie
    farther from the truth's line than the kept ones (median), and the walk loses at most 12 of its
    120 frames of either."""
    from bench import truth as T
    from bench.back_views import render_views
    from motion.body.lengths import FACING_LINE_DEG, FACING_LINES, widths_against_facing
    from motion.capture.multiview import load_camera_group
    from motion.capture.pose import KEYPOINT_NAMES, left_right_of_views, limb_points, swap_limb_points

    render = shared_data / "render"
    head = [KEYPOINT_NAMES.index(n) for n in ("nose", "left_ear", "right_ear")]
    names = ["LeftShoulder", "RightShoulder", "LeftHip", "RightHip", "Nose", "LeftEar", "RightEar"]
    runs = [("walk", p) for p in (["cam1", "cam2"], ["cam1", "cam4"], ["cam2", "cam3"], ["cam3", "cam4"])]
    for clip, pair in runs + [("dance", ["cam3", "cam4"])]:
        if not (render / clip / "truth.csv").exists():
            pytest.skip(f"the rendered {clip} is not at {render / clip}")
        truth = T.load_truth(render / clip)
        views = render_views(clip, pair, render)
        cams = load_camera_group(render / clip / "calib.yaml", pair)
        px, conf = swap_limb_points(*limb_points(*views), left_right_of_views(
            cams, *views, trunk_apart=apart, track_max_px=15.0).swapped)
        parts = [(px[:, :, 5:7], conf[:, :, 5:7]), (px[:, :, 9:11], conf[:, :, 9:11]),
                 (views[2][:, :, head], views[3][:, :, head])]
        X = np.concatenate([cams.triangulate(u, c).points for u, c in parts], axis=1)
        ok = np.isfinite(X).all(-1)
        turned = widths_against_facing(X, ok, names, FACING_LINES, FACING_LINE_DEG) & \
            ~widths_against_facing(X, ok, names)
        for a, b in FACING_LINES:
            i, j = names.index(a), names.index(b)
            err = _line_error_deg(X, truth, names, a, b)
            out, kept = turned[:, i], ok[:, i] & ok[:, j] & ~turned[:, i]
            if clip == "walk":
                assert out.sum() <= 12, (pair, a, out.sum())
            if out.sum() >= 3:
                assert np.median(err[out]) > np.median(err[kept]), (clip, pair, a, np.where(out)[0])
