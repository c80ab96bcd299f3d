"""motion.formats.bvh: parsing, FK with per-joint channel orders, the clips' world frame, bad input."""
from __future__ import annotations

import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from motion.body.model import limb_bases
from motion.formats.bvh import (UNITS_M, BvhError, bvh_world_positions, clip_effector_tracks, find_joints,
                        fit_character_to_actor, parse_bvh, parse_joint_map)

# The README's table of the real clips: frames, and the skeleton's joint count.
CLIPS = {
    "07_03.bvh": (416, 43, "walk"),
    "16_15.bvh": (472, 43, "walk"),
    "16_36.bvh": (190, 43, "run"),
    "13_32.bvh": (337, 43, "jump"),
    "xia_neutral_walk_01.bvh": (327, 31, "walk"),
}

SMALL = """HIERARCHY
ROOT hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT head
    {
      OFFSET 0 5 2
      CHANNELS 3 Yrotation Zrotation Xrotation
      End Site
      {
        OFFSET 0 3 0
      }
    }
  }
  JOINT leg
  {
    OFFSET 3 -1 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 -9 0
    }
  }
}
MOTION
Frames:\t2
Frame Time: 0.01
1 2 3 0 0 0 0 0 0 0 0 0 0 0 0
0.5 -1 2 10 20 30 40 50 60 -70 80 -90 15 25 35
"""


def _read(path):
    return parse_bvh(path.read_text(), path.name)


@pytest.fixture(scope="module")
def clips(mocap_clips):
    return {p.name: (p, _read(p)) for p in mocap_clips}


# ---- synthetic -------------------------------------------------------------------------------

def test_parse_small_hierarchy_and_channel_orders():
    clip = parse_bvh(SMALL, "small.bvh")
    assert clip.joint_names == ("hips", "spine", "head", "leg")
    assert clip.parents == (-1, 0, 1, 0)
    assert clip.channels[1] == ("Zrotation", "Xrotation", "Yrotation")
    assert clip.channels[2] == ("Yrotation", "Zrotation", "Xrotation")
    assert clip.channel_start == (0, 6, 9, 12)
    assert clip.n_frames == 2 and clip.fps == pytest.approx(100.0)
    np.testing.assert_allclose(clip.end_sites[2], [0, 3, 0])


def test_fk_matches_scipy_rotations_in_each_joints_own_order():
    clip = parse_bvh(SMALL, "small.bvh")
    w = bvh_world_positions(clip, ["hips", "spine", "head", "leg"])
    f = clip.motion[1]

    def rot(order, angles):  # intrinsic rotations, R = R_first R_second R_third
        return Rotation.from_euler(order, angles, degrees=True).as_matrix()

    r_hips = rot("ZYX", f[3:6])
    r_spine = r_hips @ rot("ZXY", f[6:9])
    p_hips = f[0:3]
    p_spine = p_hips + r_hips @ [0, 10, 0]
    p_head = p_spine + r_spine @ [0, 5, 2]
    p_leg = p_hips + r_hips @ [3, -1, 0]
    np.testing.assert_allclose(w[1], [p_hips, p_spine, p_head, p_leg], atol=1e-12)
    np.testing.assert_allclose(w[0], [[1, 2, 3], [1, 12, 3], [1, 17, 5], [4, 1, 3]], atol=1e-12)


@pytest.mark.parametrize("edit, where, what", [
    (lambda t: t.rsplit("\n", 2)[0] + "\n", "line 33", "file ends after 1 of the 2 frames"),           # truncated
    (lambda t: t.replace("0.5 -1 2 10", "0.5 -1 2 ten"), "line 34, value 4 (channel hips.Zrotation)", "'ten' is not a number"),
    (lambda t: t.replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 3 Zrotation Xrotation"),
     "line 10", "CHANNELS 3 (line 9) lists only 2"),
    (lambda t: t.replace("35\n", "35 36\n"), "line 34", "has 16 values, the hierarchy declares 15"),
    (lambda t: t.replace("OFFSET 0 5 2", "OFFSET 0 five 2"), "line 12", "joint 'head' OFFSET: 'five' is not a number"),
    (lambda t: t.replace("Frames:\t2", "Frames: two"), "line 31", "frame count 'two'"),
    (lambda t: t.replace("MOTION", "MOTON"), "line", "no MOTION section"),
    (lambda t: t + "1 2 3 0 0 0 0 0 0 0 0 0 0 0 0\n", "line 35", "more frame lines"),
])
def test_bad_input_names_source_line_and_problem(edit, where, what):
    with pytest.raises(BvhError) as e:
        parse_bvh(edit(SMALL), "small.bvh")
    msg = str(e.value)
    assert "small.bvh" in msg and where in msg and what in msg, msg


def test_missing_effector_joint_is_named():
    clip = parse_bvh(SMALL, "small.bvh")
    with pytest.raises(BvhError, match=r"small.bvh: unknown rig: .* no joint for LeftHand \(lHand\).* The file's "
                                       r"joints: hips, spine, head, leg\."):
        clip_effector_tracks(clip)


# ---- the real clips --------------------------------------------------------------------------

def test_real_clips_parse_with_the_readme_frame_counts(clips):
    assert set(CLIPS) <= set(clips), f"expected the README's clips, found {sorted(clips)}"
    for name, (frames, joints, _) in CLIPS.items():
        clip = clips[name][1]
        assert clip.n_frames == frames, name
        assert sum(1 for c in clip.channels if c) == joints, name
        assert clip.fps == pytest.approx(120.0, rel=1e-3), name
        # Channel order changes from joint to joint (README): more than one rotation order.
        orders = {tuple(ch for ch in c if ch.endswith("rotation")) for c in clip.channels if c}
        assert len(orders) >= 2 or name.startswith("xia"), name


def test_fk_agrees_with_bvhio(clips):
    bvhio = pytest.importorskip("bvhio")
    for name, (path, clip) in clips.items():
        root = bvhio.readAsHierarchy(str(path))
        names = [j.Name for j, _, _ in root.layout()]
        world = bvh_world_positions(clip, names)
        for frame in (0, clip.n_frames // 2, clip.n_frames - 1):
            root.loadPose(frame)
            theirs = np.array([[j.PositionWorld.x, j.PositionWorld.y, j.PositionWorld.z] for j, _, _ in root.layout()])
            err = np.abs(theirs - world[frame]).max()
            assert err < 2e-4, f"{name} frame {frame}: {err} units from bvhio"


def test_units_are_decided_from_the_skeleton(clips):
    for name, (_, clip) in clips.items():
        tracks = clip_effector_tracks(clip)
        expected = UNITS_M["cmu"] if name.startswith("xia") else UNITS_M["cm"]
        assert tracks.unit_m == pytest.approx(expected), name
    # The same skeleton written in metres is recognised as metres.
    clip = clips["07_03.bvh"][1]
    motion = clip.motion.copy()
    motion[:, :3] *= 0.01  # the root's position channels
    scaled = type(clip)(**{**clip.__dict__, "offsets": clip.offsets * 0.01, "motion": motion})
    assert clip_effector_tracks(scaled).unit_m == 1.0


def test_heading_floor_and_glitches(clips):
    for name, (_, clip) in clips.items():
        tr = clip_effector_tracks(clip)
        kind = CLIPS[name][2]
        # The actor's left is +X: shoulders and hips.
        assert np.mean(tr.bases[:, 0, 0] - tr.bases[:, 1, 0]) > 0.15, name
        assert np.mean(tr.bases[:, 2, 0] - tr.bases[:, 3, 0]) > 0.08, name
        travel = 0.5 * (tr.bases[-1, 2] + tr.bases[-1, 3]) - 0.5 * (tr.bases[0, 2] + tr.bases[0, 3])
        if kind in ("walk", "run"):
            assert travel[2] > 2.0 and abs(travel[0]) < 0.3 * travel[2], (name, travel)
        else:
            assert travel[2] > 0.5, (name, travel)  # a forward jump
        # Floor: the planted ankle a few cm above Y = 0 (in the character's proportion); no foot below it.
        low = np.minimum(tr.positions[:, 3, 1], tr.positions[:, 4, 1])
        planted = np.percentile(low, 5)
        assert planted == pytest.approx(0.08 / 1.47 * (np.median(tr.positions[:, 0, 1]) - planted), abs=1e-9), name
        assert 0.06 < planted < 0.09 and low.min() > 0.03, name
        assert 1.2 < np.median(tr.positions[:, 0, 1]) < 1.6, name
        # Leading glitches (Daz clips: 4 frames at 20-70 m/s) are dropped, nothing else is.
        assert tr.first_frame == (0 if name.startswith("xia") else 4), name
        assert tr.n_frames == clip.n_frames - tr.first_frame
        speed = np.linalg.norm(np.diff(tr.positions[:10], axis=0), axis=-1) / clip.frame_time
        assert speed.max() < 8.0, name
        np.testing.assert_allclose(np.diff(tr.times), clip.frame_time)
        assert tr.times[0] == 0.0 and tr.fps == pytest.approx(120.0, rel=1e-3)


def test_glitch_frames_are_really_fast_in_the_raw_daz_clips(clips):
    clip = clips["07_03.bvh"][1]
    raw = clip_effector_tracks(clip, max_speed=np.inf)
    speed = np.linalg.norm(np.diff(raw.positions[:6], axis=0), axis=-1).max(axis=1) / clip.frame_time
    assert raw.first_frame == 0 and (speed[:4] > 15).all() and speed[4] < 8, speed


def test_character_fitted_to_the_actor(clips):
    for name, (_, clip) in clips.items():
        tr = clip_effector_tracks(clip)
        ch = fit_character_to_actor(tr)
        bones = fit_character_to_actor(tr, reach_quantile=None)
        assert 1.2 < ch.head_height < 1.6 and 0.08 < ch.shoulder_half_width < 0.25, (name, ch)
        assert 0.05 < ch.hip_half_width < 0.12 and 0.4 < ch.hip_drop < 0.7, (name, ch)
        # Bone lengths are the actor's, and lengthening for reach stays small.
        seg = np.linalg.norm(tr.middles - tr.bases, axis=-1)
        assert bones.thigh == pytest.approx(np.median(seg[:, 2:], axis=0).max(), rel=1e-9)
        for a, b in ((ch.upper_arm, bones.upper_arm), (ch.thigh, bones.thigh)):
            assert 1.0 <= a / b < 1.07, (name, a, b)
        # The clean clip passes the length check (5 % tolerance) from the character's own bases.
        reach = np.linalg.norm(tr.positions[:, 1:] - limb_bases(tr.positions[:, 0], ch), axis=-1)
        ratio = reach / ch.limb_lengths().sum(axis=1)
        assert ratio.max() < 1.05, (name, ratio.max(axis=0))
        assert (ratio > 1.0).mean() < 0.01, name


def test_bad_real_file_is_reported_with_its_line(clips):
    path, _ = clips["07_03.bvh"]
    lines = path.read_text().splitlines(keepends=True)
    with pytest.raises(BvhError, match=r"07_03.bvh, line 300, value 7 \(channel abdomen.Zrotation\): 'x1' is not"):
        broken = lines.copy()
        values = broken[299].split()
        values[6] = "x1"
        broken[299] = " ".join(values) + "\n"
        parse_bvh("".join(broken), "07_03.bvh")
    with pytest.raises(BvhError, match=r"07_03.bvh, line \d+: file ends after 99 of the 416 frames"):
        parse_bvh("".join(lines[:275 + 99]), "07_03.bvh")


# ---- the rigs people have: joints found by name ----------------------------------------------

def renamed(text: str, names) -> str:
    """The BVH text with its joints renamed: ``names`` a dict (old -> new, others kept) or a function."""
    rename = names if callable(names) else (lambda n: names.get(n, n))
    return re.sub(r"^(\s*(?:ROOT|JOINT)\s+)(\S+)", lambda m: m.group(1) + rename(m.group(2)), text, flags=re.M)


def sided(pairs: dict) -> dict:
    """Left-side renames plus the same for the right side (Left->Right, L->R, l->r in the new name)."""
    out = dict(pairs)
    for old, new in pairs.items():
        r_old = old.replace("Left", "Right").replace("LThumb", "RThumb").replace("LHip", "RHip")
        r_new = (new.replace("Left", "Right").replace("_L", "_R").replace("_l", "_r").replace("L_", "R_")
                 .replace(".L", ".R"))
        out[r_old] = r_new
    return out


# Xia's HumanIK names (LeftShoulder is the clavicle, LeftArm the shoulder joint, LeftToeBase the toe,
# LeftFingerBase the fingers) renamed in each family's own way, traps included: Bandai-Namco and
# Unreal have a clavicle too, SMPL's L_Hand / L_Foot are the fingers / the toes.
XIA_RIGS = {
    "Mixamo": lambda n: "mixamorig:" + n,
    "MotionBuilder with a character prefix": lambda n: "Character1_" + n,
    "HumanIK in lower case": str.lower,
    "Bandai-Namco": sided({"LeftShoulder": "Shoulder_L", "LeftArm": "UpperArm_L", "LeftForeArm": "LowerArm_L",
                           "LeftHand": "Hand_L", "LeftFingerBase": "Fingers_L", "LeftUpLeg": "UpperLeg_L",
                           "LeftLeg": "LowerLeg_L", "LeftFoot": "Foot_L", "LeftToeBase": "Toes_L"}),
    "Unreal": sided({"Hips": "pelvis", "Head": "head", "Neck": "neck_01", "LeftShoulder": "clavicle_l",
                     "LeftArm": "upperarm_l", "LeftForeArm": "lowerarm_l", "LeftHand": "hand_l",
                     "LeftUpLeg": "thigh_l", "LeftLeg": "calf_l", "LeftFoot": "foot_l", "LeftToeBase": "ball_l"}),
    "Blender Rigify": sided({"Head": "head", "LeftArm": "upper_arm.L", "LeftForeArm": "forearm.L",
                             "LeftHand": "hand.L", "LeftUpLeg": "thigh.L", "LeftLeg": "shin.L", "LeftFoot": "foot.L"}),
    "SMPL": sided({"Hips": "Pelvis", "LeftShoulder": "L_Collar", "LeftArm": "L_Shoulder", "LeftForeArm": "L_Elbow",
                   "LeftHand": "L_Wrist", "LeftFingerBase": "L_Hand", "LeftUpLeg": "L_Hip", "LeftLeg": "L_Knee",
                   "LeftFoot": "L_Ankle", "LeftToeBase": "L_Foot"}),
    "Unity humanoid": sided({"LeftArm": "LeftUpperArm", "LeftForeArm": "LeftLowerArm", "LeftUpLeg": "LeftUpperLeg",
                             "LeftLeg": "LeftLowerLeg"}),
    "this project's anatomical names": sided({"LeftShoulder": "LeftCollar", "LeftArm": "LeftShoulder",
                                              "LeftForeArm": "LeftElbow", "LeftHand": "LeftWrist",
                                              "LeftUpLeg": "LeftHip", "LeftLeg": "LeftKnee",
                                              "LeftFoot": "LeftAnkle"}),
}
DAZ_RIGS = {
    "Daz in upper case": str.upper,
    "Daz with a namespace": lambda n: "Armature|" + n,
}


def _same_tracks(a, b, renamer):
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.bases, b.bases)
    np.testing.assert_array_equal(a.middles, b.middles)
    assert a.unit_m == b.unit_m and a.first_frame == b.first_frame
    assert b.joint_names == {role: renamer(name) for role, name in a.joint_names.items()}


@pytest.mark.parametrize("clip_name, rigs", [("xia_neutral_walk_01.bvh", XIA_RIGS), ("07_03.bvh", DAZ_RIGS)])
def test_every_rig_naming_gives_the_original_tracks(clips, clip_name, rigs):
    path, clip = clips[clip_name]
    text = path.read_text()
    original = clip_effector_tracks(clip)
    for rig, names in rigs.items():
        renamer = names if callable(names) else (lambda n, d=names: d.get(n, n))
        other = clip_effector_tracks(parse_bvh(renamed(text, names), f"{rig}.bvh"))
        try:
            _same_tracks(original, other, renamer)
        except AssertionError as e:
            raise AssertionError(f"{rig}: {e}") from None


def test_an_unknown_rig_fails_naming_the_joints_it_has(clips):
    path, clip = clips["xia_neutral_walk_01.bvh"]
    anon = {n: f"j{i}" for i, n in enumerate(clip.joint_names)}
    with pytest.raises(BvhError) as e:
        clip_effector_tracks(parse_bvh(renamed(path.read_text(), anon), "anon.bvh"))
    msg = str(e.value)
    assert msg.startswith("anon.bvh: unknown rig") and "j0, j1, j2" in msg and "j30" in msg, msg
    assert "joints=" in msg and "LeftHand=" in msg, msg


def test_joints_name_any_rig_role_by_role(clips):
    path, clip = clips["xia_neutral_walk_01.bvh"]
    anon = {n: f"j{i}" for i, n in enumerate(clip.joint_names)}
    original = clip_effector_tracks(clip)
    text = "".join(f"{role}={anon[name]}," for role, name in find_joints(clip).items())
    mapping = parse_joint_map(text)
    other = clip_effector_tracks(parse_bvh(renamed(path.read_text(), anon), "anon.bvh"), joints=mapping)
    _same_tracks(original, other, anon.get)
    # Only some roles named: the rest still found by the rig's naming.
    prefixed = parse_bvh(renamed(path.read_text(), {"LeftHand": "wristL", "RightHand": "wristR"}), "two.bvh")
    with pytest.raises(BvhError, match="two.bvh: unknown rig.*nearest MotionBuilder/HumanIK/Mixamo: no joint for "
                                       r"LeftHand \(LeftHand\), RightHand \(RightHand\)"):
        clip_effector_tracks(prefixed)
    other = clip_effector_tracks(prefixed, joints=parse_joint_map("LeftHand=wristL, RightHand=wristR"))
    _same_tracks(original, other, lambda n: {"LeftHand": "wristL", "RightHand": "wristR"}.get(n, n))


def test_bad_joints_name_the_file_the_field_and_the_joint(clips):
    clip = clips["07_03.bvh"][1]
    with pytest.raises(BvhError, match=r"07_03.bvh: joints: LeftHand=lhnd: the file has no joint 'lhnd' "
                                       r"\(did you mean lHand.*\); its joints: hip, abdomen"):
        clip_effector_tracks(clip, joints={"LeftHand": "lhnd"})
    # Case is forgiven when it picks one joint; a limb that is not a chain is not.
    assert clip_effector_tracks(clip, joints={"LeftHand": "LHAND"}).joint_names["LeftHand"] == "lHand"
    with pytest.raises(BvhError, match=r"joints: LeftShoulder=lForeArm, LeftElbow=lShldr, LeftHand=lHand are not "
                                       "one limb"):
        clip_effector_tracks(clip, joints={"LeftShoulder": "lForeArm", "LeftElbow": "lShldr"})
    for text, what in (("LeftHand", "'LeftHand' is not ROLE=JOINT"), ("LeftToe=x", "'LeftToe' is not a role"),
                       ("LeftHand=a,LeftHand=b", "LeftHand is given twice"), ("=x", "'=x' is not ROLE=JOINT")):
        with pytest.raises(BvhError, match=f"^f.bvh: parameter joints: {what}"):
            parse_joint_map(text, "f.bvh: parameter joints")
    assert parse_joint_map("LeftArm.base=a, LeftLeg.middle=b") == {"LeftShoulder": "a", "LeftKnee": "b"}


def test_two_joints_for_one_role_is_an_error_not_a_guess(clips):
    path, _ = clips["xia_neutral_walk_01.bvh"]
    text = renamed(path.read_text(), lambda n: "B_LeftHand" if n == "LeftFingerBase" else "A_" + n)
    with pytest.raises(BvhError, match=r"more than one joint for LeftHand \(A_LeftHand or B_LeftHand\)"):
        clip_effector_tracks(parse_bvh(text, "two_hands.bvh"))
