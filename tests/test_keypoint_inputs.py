"""Inputs with more than five points: BVH clips' whole-body points, positions CSVs with extra triples,
TRC marker files (Pose2Sim's layout, mm, Z-up) and their bad input.

The BVH clips are the real ones in ../shared/data/mocap (skipped without them); the CSV and TRC
files are written here from a real clip's points (or by hand for the bad cases).
"""
from __future__ import annotations


import numpy as np
import pytest

from motion.body.model import EFFECTORS
from motion.formats.bvh import BvhError, clip_effector_tracks, find_head_points, parse_bvh
from motion.body.full import BODY_POINTS, KEYPOINTS
from motion.formats.keypoints import ALL_KEYPOINTS, LIMB_POINTS, WHOLE_BODY_POINTS
from motion.formats.tables import (TableError, format_keypoints_csv, format_positions_csv, parse_keypoints_csv,
                                   parse_positions_csv)
from motion.formats.trc import TrcError, format_trc, parse_trc, trc_keypoints
from tests.test_bvh import DAZ_RIGS, XIA_RIGS, renamed

# Each limb point's BVH joint and the joint its bone to the next point ends at, per rig family.
BONES = {  # (from point, to point): (Daz joint of the "to" end, Xia joint of the "to" end)
    ("LeftShoulder", "LeftElbow"): ("lForeArm", "LeftForeArm"), ("LeftElbow", "LeftHand"): ("lHand", "LeftHand"),
    ("RightShoulder", "RightElbow"): ("rForeArm", "RightForeArm"), ("RightElbow", "RightHand"): ("rHand", "RightHand"),
    ("LeftHip", "LeftKnee"): ("lShin", "LeftLeg"), ("LeftKnee", "LeftFoot"): ("lFoot", "LeftFoot"),
    ("RightHip", "RightKnee"): ("rShin", "RightLeg"), ("RightKnee", "RightFoot"): ("rFoot", "RightFoot"),
}


@pytest.fixture(scope="module")
def clips(mocap_clips):
    return {p.name: (p, parse_bvh(p.read_text(), p.name)) for p in mocap_clips}


def test_the_names_are_the_conventions():
    assert KEYPOINTS[:5] == EFFECTORS and len(BODY_POINTS) == 11 and LIMB_POINTS == BODY_POINTS[:8]
    assert BODY_POINTS == ("LeftShoulder", "RightShoulder", "LeftElbow", "RightElbow", "LeftHip", "RightHip",
                           "LeftKnee", "RightKnee", "Nose", "LeftEar", "RightEar")
    assert WHOLE_BODY_POINTS == BODY_POINTS + ("LeftHeel", "RightHeel", "LeftToe", "RightToe")


def test_every_clip_gives_all_eight_limb_points(clips):
    assert len(clips) == 5
    for name, (_, clip) in clips.items():
        tracks = clip_effector_tracks(clip)
        points = tracks.keypoints()
        assert points.names == EFFECTORS + LIMB_POINTS, name
        assert points.valid.all() and points.positions.shape == (tracks.n_frames, 13, 3), name
        at = {n: points.positions[:, k] for k, n in enumerate(points.names)}
        np.testing.assert_array_equal(points.positions[:, :5], tracks.positions)
        for k, limb_point in enumerate(("LeftShoulder", "RightShoulder", "LeftHip", "RightHip")):
            np.testing.assert_array_equal(at[limb_point], tracks.bases[:, k])
        for k, limb_point in enumerate(("LeftElbow", "RightElbow", "LeftKnee", "RightKnee")):
            np.testing.assert_array_equal(at[limb_point], tracks.middles[:, k])
        # Independently of how they were found: each bone is rigid and as long as the file's OFFSET
        # of the joint it ends at, and the points are on the sides and heights of a person.
        daz = name != "xia_neutral_walk_01.bvh"
        for (a, b), joints in BONES.items():
            length = np.linalg.norm(at[b] - at[a], axis=1)
            want = np.linalg.norm(clip.offsets[clip.index(joints[0 if daz else 1])]) * tracks.unit_m
            np.testing.assert_allclose(length, want, rtol=1e-9, err_msg=f"{name} {a}-{b}")
        for side in ("Shoulder", "Elbow", "Hip", "Knee"):
            assert np.median(at[f"Left{side}"][:, 0]) > np.median(at[f"Right{side}"][:, 0]), (name, side)
        height = {n: np.median(at[n][:, 1]) for n in points.names}
        assert height["Head"] > height["LeftShoulder"] > height["LeftHip"] > height["LeftKnee"] > height["LeftFoot"]
        assert points.notes and "no joint for Nose, LeftEar, RightEar" in points.notes[0], name
        assert f"its head is the one joint {tracks.joint_names['Head']!r}" in points.notes[0]


@pytest.mark.parametrize("clip_name, rigs", [("xia_neutral_walk_01.bvh", XIA_RIGS), ("07_03.bvh", DAZ_RIGS)])
def test_every_rig_naming_gives_the_same_whole_body(clips, clip_name, rigs):
    path, clip = clips[clip_name]
    original = clip_effector_tracks(clip).keypoints()
    for rig, names in rigs.items():
        points = clip_effector_tracks(parse_bvh(renamed(path.read_text(), names), f"{rig}.bvh")).keypoints()
        assert points.names == original.names, rig
        np.testing.assert_array_equal(points.positions, original.positions, err_msg=rig)
        assert "no joint for Nose, LeftEar, RightEar" in points.notes[0], rig


def test_head_points_come_from_joints_of_those_names_or_joints(clips):
    path, clip = clips["07_03.bvh"]
    text = renamed(path.read_text(), {"leftEye": "LeftEar", "rightEye": "r_ear"})
    eared = parse_bvh(text, "eared.bvh")
    assert find_head_points(eared) == {"LeftEar": "LeftEar", "RightEar": "r_ear"}
    tracks = clip_effector_tracks(eared)
    points = tracks.keypoints()
    assert points.names == EFFECTORS + LIMB_POINTS + ("LeftEar", "RightEar")
    assert "no joint for Nose" in points.notes[0]
    # The ears are where the eye joints are in the original, in the same world frame.
    original = clip_effector_tracks(clip)
    np.testing.assert_array_equal(points.positions[:, :13], original.keypoints().positions)
    eyes = np.linalg.norm(points.positions[:, -2] - points.positions[:, -1], axis=1)
    assert 0.02 < np.median(eyes) < 0.12
    named = clip_effector_tracks(clip, joints={"Nose": "leftEye"}).keypoints()
    assert named.names[-1] == "Nose"
    np.testing.assert_array_equal(named.positions[:, -1], points.positions[:, -2])
    with pytest.raises(BvhError, match="Nose=snout: the file has no joint 'snout'"):
        clip_effector_tracks(clip, joints={"Nose": "snout"})


# ---- positions CSV with the whole body's triples ----------------------------------------------------

def _clip_points(clips, name="xia_neutral_walk_01.bvh"):
    return clip_effector_tracks(clips[name][1]).keypoints()


def test_a_csv_with_extra_triples_round_trips(clips):
    points = _clip_points(clips)
    keep = ("LeftShoulder", "RightShoulder", "LeftKnee")
    names = EFFECTORS + keep
    pos = points.positions[:, [points.names.index(n) for n in names]].copy()
    pos[10, 5, 1] = np.nan                      # one coordinate missing: the point is missing
    text = format_keypoints_csv(points.times, names, pos)
    back = parse_keypoints_csv(text, "body.csv")
    assert back.names == names and back.has_body_points
    np.testing.assert_array_equal(back.times, points.times)
    assert not back.valid[10, 5] and back.valid.sum() == back.valid.size - 1
    np.testing.assert_array_equal(back.positions[back.valid], pos[back.valid])
    assert np.isnan(back.positions[10, 5]).all()
    # Any column order: the points come back in the conventions' order.
    header, *rows = text.splitlines()
    cols = header.split(",")
    order = [0] + list(range(16, len(cols)))[::-1] + list(range(1, 16))
    shuffled = "\n".join(",".join(r.split(",")[i] for i in order) for r in [header] + rows) + "\n"
    again = parse_keypoints_csv(shuffled, "shuffled.csv")
    assert again.names == names
    np.testing.assert_array_equal(again.positions, back.positions)


def test_a_five_point_csv_stays_the_seeds_body(clips):
    points = _clip_points(clips)
    text = format_positions_csv(points.times, points.positions[:, :5])
    five = parse_keypoints_csv(text, "five.csv")
    assert five.names == EFFECTORS and not five.has_body_points
    t, pos, valid, _ = parse_positions_csv(text)
    np.testing.assert_array_equal(five.positions, pos)
    # A triple that is not a whole-body point is an extra column, ignored as before.
    header, *rows = text.splitlines()
    odd = "\n".join([header + ",LeftEyeX,LeftEyeY,LeftEyeZ"] + [r + ",1,2,3" for r in rows]) + "\n"
    assert parse_keypoints_csv(odd, "odd.csv").names == EFFECTORS


@pytest.mark.parametrize("edit, line, column, what", [
    (lambda h: h + ",LeftElbowX", 1, "LeftElbowX", "the header names LeftElbowX 2 times (columns 20, 26)"),
    (lambda h: h + ",HeadY", 1, "HeadY", "the header names HeadY 2 times (columns 3, 26)"),
    (lambda h: h.replace(",LeftElbowZ", ""), 1, "LeftElbowZ",
     "half a point: LeftElbowX, LeftElbowY (columns 20, 21) without LeftElbowZ"),
    (lambda h: h.replace(",RightKneeY,RightKneeZ", ""), 1, "RightKneeY",
     "half a point: RightKneeX (column 23) without RightKneeY, RightKneeZ"),
])
def test_a_keypoint_column_twice_or_half_a_triple_names_file_line_and_column(clips, edit, line, column, what):
    points = _clip_points(clips)
    names = EFFECTORS + ("LeftShoulder", "LeftElbow", "RightKnee")
    pos = points.positions[:5, [points.names.index(n) for n in names]]
    header, rest = format_keypoints_csv(points.times[:5], names, pos).split("\n", 1)
    text = edit(header) + "\n" + rest
    with pytest.raises(TableError) as e:
        parse_keypoints_csv(text, "body.csv")
    assert (e.value.source, e.value.line, e.value.column) == ("body.csv", line, column)
    assert str(e.value).startswith(f"body.csv:{line} column {column}: {what}"), str(e.value)


def test_text_in_a_body_cell_names_its_line_and_column(clips):
    points = _clip_points(clips)
    names = EFFECTORS + ("LeftHip",)
    pos = points.positions[:5, [points.names.index(n) for n in names]]
    lines = format_keypoints_csv(points.times[:5], names, pos).splitlines()
    cells = lines[3].split(",")
    cells[17] = "oops"
    lines[3] = ",".join(cells)
    with pytest.raises(TableError, match=r"^body.csv:4 column LeftHipY: 'oops' is not a number"):
        parse_keypoints_csv("\n".join(lines) + "\n", "body.csv")


# ---- TRC, as Pose2Sim writes it ---------------------------------------------------------------------

# Pose2Sim's HALPE_26 markers, in its order, and the whole-body point each is (None: not one).
HALPE_26 = {"Hip": None, "RHip": "RightHip", "RKnee": "RightKnee", "RAnkle": "RightFoot", "RBigToe": "RightToe",
            "RSmallToe": None, "RHeel": "RightHeel", "LHip": "LeftHip", "LKnee": "LeftKnee", "LAnkle": "LeftFoot",
            "LBigToe": "LeftToe", "LSmallToe": None, "LHeel": "LeftHeel", "Neck": None, "Head": None, "Nose": "Nose",
            "RShoulder": "RightShoulder", "RElbow": "RightElbow", "RWrist": "RightHand",
            "LShoulder": "LeftShoulder", "LElbow": "LeftElbow", "LWrist": "LeftHand", "LEye": None,
            "REye": None, "LEar": "LeftEar", "REar": "RightEar"}


def halpe_markers(points) -> dict:
    """Every HALPE_26 marker of a real clip's points, +Y up metres (N, 3) each: the whole-body points
    where they are one, the others placed about the body (the ears 8 cm either side of the head joint
    along the shoulders, the nose 10 cm in front of it, toes and heels about the ankles)."""
    at = {n: points.positions[:, k] for k, n in enumerate(points.names)}
    left = at["LeftShoulder"] - at["RightShoulder"]
    left /= np.linalg.norm(left, axis=1, keepdims=True)
    up = np.array([0.0, 1.0, 0.0])
    front = np.cross(left, up)
    at["LeftEar"], at["RightEar"] = at["Head"] + 0.08 * left, at["Head"] - 0.08 * left
    at["Nose"] = at["Head"] + 0.10 * front + 0.02 * up
    out = {}
    for marker, point in HALPE_26.items():
        if point is not None and point in at:
            out[marker] = at[point]
            continue
        foot = at["LeftFoot" if marker[0] == "L" else "RightFoot"]
        out[marker] = {"Hip": 0.5 * (at["LeftHip"] + at["RightHip"]),
                       "Neck": 0.5 * (at["LeftShoulder"] + at["RightShoulder"]), "Head": at["Head"] + 0.12 * up,
                       "LEye": at["Head"] + 0.08 * front + 0.03 * left + 0.05 * up,
                       "REye": at["Head"] + 0.08 * front - 0.03 * left + 0.05 * up}.get(
            marker, foot + (0.15 * front if "Toe" in marker else -0.06 * front) - 0.06 * up)
    return out


def pose2sim_trc(markers: dict, times, units: str = "mm", up: str = "Z", missing=()) -> str:
    """TRC text as Pose2Sim writes it (motion.formats.trc.format_trc, whose layout the next test pins)
    from +Y-up metres, in a Z-up lab's frame by default; ``missing``: (frame, marker) cells left empty."""
    names = list(markers)
    pos = np.stack([markers[n] for n in names], axis=1).copy()
    for frame, marker in missing:
        pos[frame, names.index(marker)] = np.nan
    return format_trc(times, names, pos, units, up, "Demo_SinglePerson_0-100.trc")


def test_format_trc_writes_pose2sims_layout():
    world = [[[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]], [[6.0, 7.0, 8.0], [np.nan] * 3]]
    assert format_trc([0.0, 0.5], ["Nose", "LEar"], world, "m", "Y", "x.trc").splitlines() == [
        "PathFileType\t4\t(X/Y/Z)\tx.trc",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        "2.0\t2.0\t2\t2\tm\t2.0\t0\t2",
        "Frame#\tTime\tNose\t\t\tLEar\t\t\t",
        "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\t",
        "1\t0.0\t0.0\t1.0\t2.0\t3.0\t4.0\t5.0",
        "2\t0.5\t6.0\t7.0\t8.0\t\t\t"]
    # A Z-up lab: Pose2Sim's turn to Y-up is X->Z, Y->X, Z->Y, so the world's (x, y, z) is the lab's (z, x, y).
    assert format_trc([0.0, 0.5], ["Nose", "LEar"], world, "mm", "Z").splitlines()[5] == \
        "1\t0.0\t2000.0\t0.0\t1000.0\t5000.0\t3000.0\t4000.0"


@pytest.fixture(scope="module")
def halpe(clips):
    points = _clip_points(clips)
    return points, halpe_markers(points)


def test_a_pose2sim_trc_in_mm_and_z_up_reads_into_the_whole_body(halpe):
    points, markers = halpe
    text = pose2sim_trc(markers, points.times, missing=[(7, "LWrist"), (9, "REar")])
    table = parse_trc(text, "demo.trc")
    assert table.units == "mm" and table.rate == pytest.approx(1 / 0.008333) and table.markers == tuple(HALPE_26)
    assert table.positions.shape == (points.positions.shape[0], 26, 3)
    got = trc_keypoints(table)
    assert got.names == ALL_KEYPOINTS
    np.testing.assert_array_equal(got.times, points.times)
    want = {n: markers[m] for m, n in HALPE_26.items() if n}
    want["Head"] = points.positions[:, 0]                  # the ears' midpoint is the head joint
    for k, name in enumerate(got.names):
        ok = got.valid[:, k]
        np.testing.assert_allclose(got.positions[ok, k], want[name][ok], atol=2e-9, err_msg=name)
    assert not got.valid[7, 1] and not got.valid[9, KEYPOINTS.index("RightEar")] and not got.valid[9, 0]
    assert got.valid.sum() == got.valid.size - 3
    assert any("+Z is up" in n for n in got.notes), got.notes
    assert any("Head=LEar+REar" in n and "LeftHand=LWrist" in n for n in got.notes), got.notes
    # The same take written in metres and Y up (Pose2Sim's own output) reads the same; up=Z forced too.
    metres = trc_keypoints(parse_trc(pose2sim_trc(markers, points.times, "m", "Y"), "demo_m.trc"))
    ok = got.valid
    np.testing.assert_allclose(metres.positions[ok], got.positions[ok], atol=2e-6)
    assert any("+Y is up" in n for n in metres.notes)
    forced = trc_keypoints(table, up="Z")
    np.testing.assert_array_equal(forced.positions, got.positions)
    # OpenSim's own files have a blank line after the X1 Y1 Z1 row.
    lines = text.splitlines()
    opensim = trc_keypoints(parse_trc("\n".join(lines[:5] + [""] + lines[5:]) + "\n", "opensim.trc"))
    np.testing.assert_array_equal(opensim.positions, got.positions)


def test_trc_names_of_other_writers_and_joint_centres(halpe):
    points, markers = halpe
    opensim = {"Top.Head": markers["Head"], "L.Ear": markers["LEar"], "R.Ear": markers["REar"],
               "l_wrist": markers["LWrist"], "R_Wrist": markers["RWrist"],
               "left_ankle": markers["LAnkle"], "right_ankle": markers["RAnkle"],
               # a knee joint centre from a lateral and a medial marker (the marker augmenter's names)
               "r_knee_study": markers["RKnee"] + [0.05, 0, 0], "r_mknee_study": markers["RKnee"] - [0.05, 0, 0],
               "LHJC_study": markers["LHip"]}
    got = trc_keypoints(parse_trc(pose2sim_trc(opensim, points.times, "m", "Y"), "opensim.trc"), up="Y")
    assert got.names == EFFECTORS + ("LeftHip", "RightKnee", "LeftEar", "RightEar")
    np.testing.assert_allclose(got.positions[:, 0], points.positions[:, 0], atol=2e-6)
    np.testing.assert_allclose(got.positions[:, got.names.index("RightKnee")], markers["RKnee"], atol=2e-6)
    assert any("no marker for LeftShoulder, RightShoulder, LeftElbow, RightElbow, RightHip, LeftKnee, Nose"
               in n for n in got.notes), got.notes
    # Pose2Sim's augmented TRC: the detector's keypoints and the augmenter's markers side by side;
    # the keypoints are the points, the study markers only fill what they lack.
    augmented = {**markers, "r_knee_study": opensim["r_knee_study"] + [0, 0.01, 0],
                 "r_mknee_study": opensim["r_mknee_study"], "RHJC_study": markers["RHip"] + 0.02}
    both = trc_keypoints(parse_trc(pose2sim_trc(augmented, points.times), "augmented.trc"))
    assert both.names == ALL_KEYPOINTS
    for name in ("RightKnee", "RightHip"):
        marker = next(m for m, p in HALPE_26.items() if p == name)
        np.testing.assert_allclose(both.positions[:, both.names.index(name)], markers[marker], atol=1e-9)


def test_a_trc_with_unknown_marker_names_lists_the_names_it_has(halpe):
    _, markers = halpe
    anon = {f"M{i:02d}": v for i, v in enumerate(markers.values())}
    table = parse_trc(pose2sim_trc(anon, np.arange(len(anon["M00"])) / 60), "anon.trc")
    with pytest.raises(TrcError) as e:
        trc_keypoints(table)
    msg = str(e.value)
    assert msg.startswith("anon.trc: unknown marker names: no marker for Head, LeftHand, RightHand, LeftFoot, "
                          "RightFoot"), msg
    assert "The file's markers: M00, M01, M02" in msg and "M25" in msg
    # Named outright, they read.
    named = {"LeftHand": "M21", "RightHand": "M18", "LeftFoot": "M09", "RightFoot": "M03", "Head": "M24+M25"}
    got = trc_keypoints(table, named)
    assert got.names == EFFECTORS
    with pytest.raises(TrcError, match="LeftHand=M99: the file has no marker 'M99'"):
        trc_keypoints(table, {**named, "LeftHand": "M99"})


def _cell(line: str, i: int, value: str) -> str:
    cells = line.split("\t")
    cells[i] = value
    return "\t".join(cells)


@pytest.mark.parametrize("edit, what", [
    (lambda ls: ls[:1] + ["DataRate\tNumMarkers"] + ls[2:], "anon.trc, line 3, Units: '' is not one of m, cm, mm"),
    (lambda ls: ls[:2] + [ls[2].replace("\tmm\t", "\tinches\t")] + ls[3:], "line 3, Units: 'inches'"),
    (lambda ls: ls[:3] + [ls[3].replace("LWrist", "LEar")] + ls[4:], "line 4: marker 'LEar' is named twice"),
    (lambda ls: ls[:3] + [ls[3].replace("\t\t\tLWrist", "")] + ls[4:],
     "line 3, NumMarkers: the header says 26, line 4 names 25 markers"),
    (lambda ls: ls[:8] + [_cell(ls[8], 2, "1.5e")] + ls[9:], "anon.trc, line 9, Hip X: '1.5e' is not a number"),
    (lambda ls: ls[:8] + [_cell(ls[8], 1, "")] + ls[9:], "anon.trc, line 9, Time: missing"),
    (lambda ls: ls[:9] + [ls[7]] + ls[10:],
     "line 10, Time: 0.025 does not increase (previous row 0.03333333333333333)"),
    (lambda ls: ["Frame#\tTime"] + ls[1:], "line 1: not a TRC file"),
])
def test_bad_trc_names_the_line_and_the_column(halpe, edit, what):
    _, markers = halpe
    lines = pose2sim_trc({m: v[:6] for m, v in markers.items()}, np.arange(1, 7) / 120).splitlines()
    with pytest.raises(TrcError) as e:
        parse_trc("\n".join(edit(lines)) + "\n", "anon.trc")
    assert what in str(e.value), str(e.value)


def test_an_undecidable_up_axis_is_an_error_naming_the_setting(halpe):
    _, markers = halpe
    c = np.sqrt(0.5)
    tilted = np.array([[c, -c, 0.0], [c, c, 0.0], [0.0, 0.0, 1.0]])       # 45 degrees about Z: up is X+Y
    lying = {m: v @ tilted.T for m, v in markers.items()}
    with pytest.raises(TrcError, match="cannot tell which axis is up .* set up=Y or up=Z"):
        trc_keypoints(parse_trc(pose2sim_trc(lying, np.arange(len(lying["Hip"])) / 60, up="Y"), "lying.trc"))


def test_wrong_units_or_up_axis_are_errors_not_a_giant(halpe):
    points, markers = halpe
    text = pose2sim_trc(markers, points.times, "mm", "Z")
    in_metres = text.replace("\tmm\t", "\tm\t", 1)
    with pytest.raises(TrcError, match=r"with Units m and \+Z up the head stands 1.\d\de\+03 m above the ankles, "
                                       r"not a person.s 0.3-3.0 m"):
        trc_keypoints(parse_trc(in_metres, "demo.trc"))
    with pytest.raises(TrcError, match=r"with Units mm and \+Y up the head stands -?0.0\d+ m above the ankles"):
        trc_keypoints(parse_trc(text, "demo.trc"), up="Y")
