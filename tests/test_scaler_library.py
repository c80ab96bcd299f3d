"""The scaler's estimates as motion's pure functions (the node only decodes, keeps state and publishes):
the floor under the feet (motion.body.contacts.floor_under_feet, floor_record, describe_floor), the
heading's angle (motion.body.model.heading_deg), the actor's jitter, fields and shortfall
(motion.body.actor), the retarget plan and mapping (motion.body.retarget.retarget_plan,
onto_character) and the live joint centres (motion.body.joint_centres.LegTrack.joint_centres), on the
renders' truth and the mocap clips."""
from __future__ import annotations

import numpy as np
import pytest

from motion.body.actor import assumed_fields, body_shortfall, estimate_actor, never_seen
from motion.body.contacts import (CAMERAS_TILT_PRIOR_DEG, MEDIAPIPE_SOLES, SOLE_VERTICES, ContactError, describe_floor,
                                  find_floor, floor_record, floor_under_feet, foot_points)
from motion.body.joint_centres import (MEDIAPIPE_CENTRES, NEEDED, EXACT_CENTRES, LegTrack, hips_and_knees_given,
                                       joint_centres)
from motion.body.model import Character, facing_rotation, heading_deg, rotation_about_y
from motion.body.retarget import onto_character, retarget_plan, retarget_pose, retarget_positions
from tests.conftest import clip_tracks
from tests.test_joint_centres import NAMES, standing

FOOT_NAMES = ("LeftFoot", "RightFoot", "LeftHeel", "RightHeel", "LeftToe", "RightToe")


def _render_feet(shared_data, clip="walk"):
    """The render's truth ankles, heels and toes as named points (N, 6, 3), the floor raised 4 cm."""
    a = np.genfromtxt(shared_data / "render" / clip / "truth_joints.csv", delimiter=",", names=True)
    cols = ("LeftAnkle", "RightAnkle", "LeftHeel", "RightHeel", "LeftToe", "RightToe")
    pts = np.stack([np.stack([a[f"{c}{x}"] for x in "XYZ"], axis=1) for c in cols], axis=1)
    return a["time"], pts + [0.0, 0.04, 0.0]


def test_the_floor_under_the_feet_is_find_floors_on_the_named_points(shared_data):
    """walk's truth soles (raised 4 cm): the same plane as find_floor on foot_points, the raise found;
    ankles alone are lowered by the ankle height given; no planted foot is a ContactError."""
    t, pts = _render_feet(shared_data)
    valid = np.ones(pts.shape[:2], bool)
    valid[::7, 2] = False                                   # some heels unseen
    floor = floor_under_feet(t, pts, valid, FOOT_NAMES, 0.08, SOLE_VERTICES)
    feet, heels, toes = foot_points(FOOT_NAMES, pts, valid)
    same, _ = find_floor(t, feet, heels, toes, ankle_height_m=0.08, soles=SOLE_VERTICES)
    np.testing.assert_array_equal(floor.normal, same.normal)
    assert floor.d == same.d and floor.source == "soles"
    assert floor.offset_m == pytest.approx(0.04, abs=0.01) and floor.tilt_deg < 1.0
    ankles = floor_under_feet(t, pts[:, :2], valid[:, :2], FOOT_NAMES[:2], 0.07, SOLE_VERTICES)
    assert ankles.source == "ankles"
    lower = floor_under_feet(t, pts[:, :2], valid[:, :2], FOOT_NAMES[:2], 0.0, SOLE_VERTICES)
    assert ankles.offset_m == pytest.approx(lower.offset_m - 0.07, abs=1e-6)   # the floor 7 cm below the ankles
    negative = floor_under_feet(t, pts[:, :2], valid[:, :2], FOOT_NAMES[:2], -0.5, SOLE_VERTICES)
    assert negative.offset_m == lower.offset_m              # a negative ankle height is taken as 0
    running = pts.copy()
    running[..., 2] += 3.0 * t[:, None]                    # never slower than 3 m/s
    with pytest.raises(ContactError):
        floor_under_feet(t, running, valid, FOOT_NAMES, 0.08, SOLE_VERTICES)


def test_a_cameras_up_holds_the_tilt_by_the_tighter_prior(shared_data):
    t, pts = _render_feet(shared_data)
    valid = np.ones(pts.shape[:2], bool)
    up = np.array([0.0, 1.0, 0.02]) / np.linalg.norm([0.0, 1.0, 0.02])
    held = floor_under_feet(t, pts, valid, FOOT_NAMES, 0.08, MEDIAPIPE_SOLES, up=up)
    feet, heels, toes = foot_points(FOOT_NAMES, pts, valid)
    same, _ = find_floor(t, feet, heels, toes, ankle_height_m=0.08, soles=MEDIAPIPE_SOLES, up=up,
                         tilt_prior_deg=CAMERAS_TILT_PRIOR_DEG)
    np.testing.assert_array_equal(held.normal, same.normal)
    assert held.d == same.d


def test_the_floor_record_and_line_say_what_it_was_found_from(shared_data):
    t, pts = _render_feet(shared_data)
    valid = np.ones(pts.shape[:2], bool)
    soles = floor_under_feet(t, pts, valid, FOOT_NAMES, 0.08, MEDIAPIPE_SOLES)
    rec = floor_record(soles, MEDIAPIPE_SOLES, 0.08, "calibration")
    assert rec["from"] == "feet" and rec["sole_points"] and rec["soles"] == MEDIAPIPE_SOLES.name
    assert rec["ankle_height_m"] is None and rec["up"] == "calibration" and "source" not in rec
    assert rec["offset_m"] == soles.to_dict()["offset_m"]
    line = describe_floor(soles, MEDIAPIPE_SOLES, 0.08, "calibration")
    assert line.startswith(f"under the planted heels and toes ({soles.points} samples, {MEDIAPIPE_SOLES.name}'s heel")
    assert f"offset {soles.offset_m:.3f} m" in line and line.endswith("the take is moved so that it is Y = 0")
    ankles = floor_under_feet(t, pts[:, :2], valid[:, :2], FOOT_NAMES[:2], 0.07, MEDIAPIPE_SOLES)
    rec = floor_record(ankles, MEDIAPIPE_SOLES, 0.07, "cameras")
    assert not rec["sole_points"] and rec["soles"] is None and rec["ankle_height_m"] == 0.07 and rec["up"] == "cameras"
    assert "under the planted ankles" in describe_floor(ankles, MEDIAPIPE_SOLES, 0.07, "cameras")


def test_the_heading_angle_is_the_turn_about_y_and_the_ankle_height_is_the_standing_legs():
    for deg in (0.0, 37.5, -120.0, 179.0):
        assert heading_deg(rotation_about_y(deg)) == pytest.approx(deg, abs=1e-9)
    c = Character()
    assert c.ankle_height() == pytest.approx(c.head_height - c.hip_drop - c.thigh - c.shin)


def test_the_actors_jitter_fields_and_shortfall_on_a_real_clip(mocap_clips):
    """16_36 (a whole clip: nothing short, its arms assumed, they never stretch) and its first 0.4 s with the feet
    never seen (a partial estimate: the legs assumed, the feet named)."""
    clip = next(c for c in mocap_clips if c.stem == "16_36")
    tracks = clip_tracks(clip)
    t, pos, valid = tracks.times, tracks.positions, np.ones((tracks.n_frames, 5), bool)
    est = estimate_actor(t, pos, valid)
    assert est.jitter_m == pytest.approx(float(np.nanmax(est.noise_m[1:])))
    fields = est.fields()
    assert set(fields) == set(est.measured) and fields["head_height"] == fields["thigh"] == "measured"
    assert {k for k, v in fields.items() if v == "assumed"} == set(assumed_fields(est.measured)) == {"upper_arm", "forearm"}
    assert body_shortfall(est, valid) == ("", []) and never_seen(valid) == []
    n = int(0.4 / np.median(np.diff(t)))
    sparse = valid[:n].copy()
    sparse[:, 3:5] = False
    short = estimate_actor(t[:n], pos[:n], sparse, partial=True)
    fields = short.fields()
    assert {k for k, v in fields.items() if v == "assumed"} == set(assumed_fields(short.measured)) != set()
    text, never = body_shortfall(short, sparse)
    assert never == never_seen(sparse) == ["LeftFoot", "RightFoot"]
    assert f"flagged missing in all {n} frames: LeftFoot, RightFoot" in text
    assert (f"too few usable frames of the {', '.join(short.short)} ({n} frames)" in text) == bool(short.short)


def test_the_retarget_plan_and_mapping_are_the_modes_the_node_offered(mocap_clips):
    clip = next(c for c in mocap_clips if c.stem == "16_36")
    tracks = clip_tracks(clip)
    t, pos, valid = tracks.times, tracks.positions, np.ones((tracks.n_frames, 5), bool)
    actor = estimate_actor(t, pos, valid).character
    hero = Character(head_height=1.8, thigh=0.5, shin=0.5)
    assert retarget_plan(None, actor, 0.0, "limbs") == (actor, 1.0, "")
    ch, scale, mode = retarget_plan(hero, actor, 0.0, "limbs")
    assert ch is hero and mode == "limbs" and scale == pytest.approx(1.8 / actor.head_height)
    assert retarget_plan(hero, actor, 0.0, "pose", whole_body=True)[2] == "head_height"
    assert retarget_plan(hero, None, 1.5, "limbs")[1:] == (pytest.approx(1.2), "head_height")
    p = pos[:200]
    out, th = onto_character(p, actor, None, "", 1.0, "carried")
    assert out is p and th == "carried"
    out, _ = onto_character(p, None, hero, "head_height", 1.2)
    np.testing.assert_array_equal(out, p * 1.2)
    np.testing.assert_array_equal(onto_character(p, actor, hero, "limbs", scale)[0],
                                  retarget_positions(p, actor, hero, "limbs")[0])
    got, theta1 = onto_character(p, actor, hero, "pose", scale)
    want, _, want_theta1 = retarget_pose(p, actor, hero, None)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(theta1, want_theta1)
    assert heading_deg(facing_rotation(p, valid[:200])) == pytest.approx(
        float(np.degrees(np.arctan2(*facing_rotation(p, valid[:200])[0, [2, 0]]))))


def test_the_live_joint_centres_are_legtracks_thighs_and_shins_applied():
    """Frame by frame with a knee and an ankle missing now and then: the same points as LegTrack.update
    fed to joint_centres; the identity model moves nothing and tracks nothing."""
    p, _ = standing(T=12, knee_bend_deg=25)
    valid = np.ones(p.shape[:2], bool)
    valid[3:5, NAMES.index("LeftKnee")] = False
    valid[6, NAMES.index("RightFoot")] = False
    a, b = LegTrack(), LegTrack()
    for k in range(0, 12, 3):
        got, moved = a.joint_centres(p[k:k + 3], valid[k:k + 3], NAMES, MEDIAPIPE_CENTRES)
        thigh, shin = b.update(p[k:k + 3], valid[k:k + 3], NAMES)
        want, want_moved = joint_centres(p[k:k + 3], valid[k:k + 3], NAMES, MEDIAPIPE_CENTRES, thigh=thigh, shin=shin)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(moved, want_moved)
    assert a.joint_centres(p, valid, NAMES, MEDIAPIPE_CENTRES)[1].any()
    track = LegTrack()
    same, moved = track.joint_centres(p, valid, NAMES, EXACT_CENTRES)
    np.testing.assert_array_equal(same, p)
    assert not moved.any() and all(len(s) == 0 for s in track.seen)
    assert hips_and_knees_given(valid, NAMES) == 4 * 12 - 2
    assert hips_and_knees_given(valid[:, [NAMES.index(n) for n in NEEDED]], NEEDED) == 4 * 12 - 2


def _clip_angles(mocap_clips, stem="16_36"):
    """A real clip's seed angles (N, 15): its effectors through the IK on its own fitted body."""
    from motion.body.ik import solve_ik
    from motion.formats.bvh import fit_character_to_actor

    tracks = clip_tracks(next(c for c in mocap_clips if c.stem == stem))
    sol = solve_ik(tracks.positions, np.ones((tracks.n_frames, 5), bool), fit_character_to_actor(tracks))
    return sol.joints


def test_the_joint_angle_accuracy_is_zero_on_the_truth_and_counts_straight_knees(mocap_clips):
    """The renderer's accuracy (motion.body.ik.joint_angle_accuracy) on 16_36's own angles: zero against
    themselves; an elbow 4 degrees off everywhere is 4 / sqrt(12) degrees RMSE over the 12 limb angles
    (where no flip is beside); knees held straight count where the truth bends them by 15 or more."""
    from motion.body.ik import beside_side_flips, joint_angle_accuracy

    true = _clip_angles(mocap_clips)
    same = joint_angle_accuracy(true, true)
    assert same["joint_rmse_deg"] == same["joint_rmse_all_deg"] == 0.0
    assert same["knee_frames_straight_where_bent"] == 0
    assert same["joint_flip_limb_frames"] == int(beside_side_flips(true).sum())
    off = true.copy()
    off[:, 5] += 4.0                                        # the left elbow
    flip = beside_side_flips(true)
    want = np.sqrt(16.0 * (~flip[:, 0]).sum() / (3 * (~flip).sum()))
    assert joint_angle_accuracy(off, true)["joint_rmse_deg"] == pytest.approx(want, rel=1e-9)
    straight = true.copy()
    straight[:, [11, 14]] = 0.0
    bent = int((np.abs(true[:, [11, 14]]) >= 15.0).sum())
    assert bent > 0 and joint_angle_accuracy(straight, true)["knee_frames_straight_where_bent"] == bent
    assert list(same) == ["joint_rmse_deg", "joint_rmse_all_deg", "joint_rmse_flip_frames_deg"][:len(same) - 2] + [
        "joint_flip_limb_frames", "knee_frames_straight_where_bent"]


def test_the_contacts_summary_counts_each_foots_planted_frames_and_stretches(shared_data):
    from motion.body.contacts import contact_stretches, foot_contacts

    t, pts = _render_feet(shared_data)
    c = foot_contacts(t, pts[:, :2], pts[:, 2:4], pts[:, 4:6], soles=SOLE_VERTICES)
    s = c.summary()
    assert list(s) == ["LeftFoot", "RightFoot"]
    for k, foot in enumerate(s):
        assert s[foot] == {"planted_frames": int(c.planted[:, k].sum()),
                           "stretches": len(contact_stretches(c.planted[:, k])), "known_frames": int(c.known[:, k].sum())}
        assert s[foot]["stretches"] >= 3 and 0 < s[foot]["planted_frames"] < len(t)


def test_an_effector_is_limit_rejected_by_its_own_chains_joints_not_the_trunks():
    from motion.body.full import HUMANOID_JOINTS, effectors_limit_rejected

    J = len(HUMANOID_JOINTS)
    rej = np.zeros((4, J), bool)
    rej[0, HUMANOID_JOINTS.index("Spine")] = True          # the trunk: no effector's
    rej[1, HUMANOID_JOINTS.index("LeftLeg")] = True        # the left knee: the left foot's
    rej[2, HUMANOID_JOINTS.index("RightShoulder")] = True  # the right hand's
    rej[3, HUMANOID_JOINTS.index("Neck")] = True           # the head's
    out = effectors_limit_rejected(rej)
    names = ["Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot"]
    assert [[names[i] for i in np.nonzero(r)[0]] for r in out] == [[], ["LeftFoot"], ["RightHand"], ["Head"]]


def test_the_full_bodys_line_names_its_lengths_and_what_was_assumed():
    from motion.body.full import FullBody

    body = FullBody()
    assert body.assumed() == list(body.length_fields())
    line = body.describe()
    assert line.startswith(f"{body.length_fields()[0]} {getattr(body, body.length_fields()[0]):.3f}, ")
    assert line.endswith("from the priors scaled by what was: " + ", ".join(body.length_fields()))
    measured = FullBody(measured=body.length_fields())
    assert measured.assumed() == [] and "not seen" not in measured.describe()
