"""The heels and toes (MediaPipe 29-32, the conventions' LeftHeel, RightHeel, LeftToe, RightToe) carried
through the video graph's path (issue #27): detected, triangulated with the other whole-body points,
read from and written to the files that carry whole-body points, and used for the contacts and the floor."""
from __future__ import annotations

import json

import numpy as np
import pytest

from motion.body.contacts import SOLE_VERTICES, ContactError, FloorPlane, find_floor, foot_contacts, foot_points
from motion.capture.pose import BODY_POINT_KEYPOINTS, KEYPOINT_NAMES, KEYPOINTS

SOLES = ("LeftHeel", "RightHeel", "LeftToe", "RightToe")


def test_the_detector_keeps_mediapipes_heels_and_foot_indices_as_the_conventions_soles():
    assert [KEYPOINTS[k] for k in ("left_heel", "right_heel", "left_foot_index", "right_foot_index")] == [29, 30, 31, 32]
    assert list(BODY_POINT_KEYPOINTS)[-4:] == list(SOLES)
    assert [BODY_POINT_KEYPOINTS[s] for s in SOLES] == ["left_heel", "right_heel", "left_foot_index", "right_foot_index"]
    # the eleven points before them keep their indices (recordings and the bone hold index them)
    assert KEYPOINT_NAMES[:15] == ("nose", "left_ear", "right_ear", "left_shoulder", "right_shoulder", "left_elbow",
                                   "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee",
                                   "right_knee", "left_ankle", "right_ankle")


@pytest.fixture(scope="module")
def walk_take(shared_data):
    from motion.capture.multiview import load_camera_group
    from motion.capture.take import triangulate_take
    from tests.test_cameras import _render_take

    clip = shared_data / "render" / "walk"
    pair = ["cam1", "cam2"]
    take = _render_take(clip, pair)
    group = load_camera_group(clip / "calib.yaml").subset(pair)
    t = triangulate_take(group, take, pair, 15.0, 30.0, True)
    truth = np.genfromtxt(clip / "truth_joints.csv", delimiter=",", names=True)
    return t, truth, take


def test_the_soles_are_triangulated_with_the_whole_body_on_the_walk_render(walk_take):
    t, truth, _ = walk_take
    names = list(BODY_POINT_KEYPOINTS)
    points = np.stack([b[0] for b in t.body])
    valid = np.stack([b[1] for b in t.body])
    conf = np.stack([b[2] for b in t.body])
    assert points.shape == (120, 15, 3)
    for s in SOLES:
        k = names.index(s)
        ok = valid[:, k]
        assert ok.mean() > 0.8, (s, ok.mean())
        assert np.isfinite(points[ok, k]).all() and np.isnan(points[~ok, k]).all()     # missing is NaN, never zero
        assert (conf[ok, k] > 0).all() and (conf[~ok, k] == 0).all()
        want = np.stack([truth[f"{s}{a}"] for a in "XYZ"], axis=1)
        err = np.linalg.norm(points[ok, k] - want[ok], axis=1)
        # MediaPipe's heel and foot index are not the rig's sole vertices (25-36 mm from four views; the pair: 40-70)
        assert np.median(err) < 0.08, (s, np.median(err))
    # the heels stand lower than the ankles (the feet's effectors) in most frames
    ankles = np.stack([r.positions[3:5] for r in t.results])
    heels = points[:, [names.index("LeftHeel"), names.index("RightHeel")]]
    both = np.isfinite(ankles).all(-1) & np.isfinite(heels).all(-1)
    assert (heels[..., 1][both] < ankles[..., 1][both]).mean() > 0.9


def test_a_recording_from_before_the_soles_still_triangulates_without_them(walk_take):
    from motion.capture.take import stack_views

    _, _, take = walk_take
    idx, got = take[10]
    old = {c: {**row, "kpx": row["kpx"][:15], "kconf": row["kconf"][:15], "names": list(KEYPOINT_NAMES[:15])}
           for c, row in got.items()}
    now, before = stack_views(got, ["cam1", "cam2"]), stack_views(old, ["cam1", "cam2"])
    assert before["kpx"].shape == now["kpx"].shape == (2, len(KEYPOINT_NAMES), 2)
    np.testing.assert_array_equal(before["kpx"][:, :15], now["kpx"][:, :15])
    assert np.isnan(before["kpx"][:, 15:]).all() and (before["kconf"][:, 15:] == 0).all()
    assert np.isfinite(now["kpx"][:, 15:]).any()


def test_foot_points_pick_the_feet_and_leave_out_what_is_not_there():
    n = 10
    pos = np.arange(n * 9 * 3, dtype=float).reshape(n, 9, 3)
    names = ["Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot", "LeftHeel", "RightHeel", "LeftToe", "Nose"]
    valid = np.ones((n, 9), bool)
    valid[2, 5] = False
    feet, heels, toes = foot_points(names, pos, valid)
    np.testing.assert_array_equal(feet[:, 0], pos[:, 3])
    np.testing.assert_array_equal(heels[:, 1], pos[:, 6])
    assert np.isnan(heels[2, 0]).all() and np.isfinite(heels[3, 0]).all()
    assert np.isnan(toes[:, 1]).all() and np.isfinite(toes[:, 0]).all()     # no RightToe: NaN
    five = foot_points(names[:5], pos[:, :5])
    assert five[1] is None and five[2] is None
    never = valid.copy()
    never[:, 5:8] = False
    assert foot_points(names, pos, never)[1:] == (None, None)             # never seen: the ankles alone
    with pytest.raises(ContactError, match="lack the ankles"):
        foot_points(["Head", "LeftFoot"], pos[:, :2])
    with pytest.raises(ContactError, match=r"expected \(N, 9, 3\)"):
        foot_points(names, pos[:, :5])


def test_a_positions_csv_with_soles_reads_them_and_markers_trc_writes_them(shared_data):
    from motion.formats.keypoints import ALL_KEYPOINTS
    from motion.formats.tables import format_keypoints_csv, parse_keypoints_csv
    from motion.formats.trc import format_trc, parse_trc, trc_keypoints

    a = np.genfromtxt(shared_data / "render" / "walk" / "truth_joints.csv", delimiter=",", names=True)
    named = {"Head": None, "LeftHand": "LeftWrist", "RightHand": "RightWrist", "LeftFoot": "LeftAnkle",
             "RightFoot": "RightAnkle", **{s: s for s in SOLES}}
    cols = []
    for p, src in named.items():
        cols.append(np.stack([(a[f"LeftEar{c}"] + a[f"RightEar{c}"]) / 2 if src is None else a[f"{src}{c}"]
                              for c in "XYZ"], axis=1))
    pos = np.stack(cols, axis=1)
    pos[5, 6] = np.nan
    tracks = parse_keypoints_csv(format_keypoints_csv(a["time"], list(named), pos), "soles.csv")
    assert tracks.names == tuple(named)
    np.testing.assert_allclose(tracks.positions, pos, atol=1e-9)
    assert not tracks.valid[5, 6] and tracks.valid.sum() == tracks.valid.size - 1
    table = parse_trc(format_trc(a["time"], list(named), pos, units="mm", up="Y", file_name="markers.trc"), "markers.trc")
    back = trc_keypoints(table)
    assert back.names == tuple(p for p in ALL_KEYPOINTS if p in named)
    np.testing.assert_allclose(back.positions, pos, atol=1e-6)
    # Pose2Sim's names of the soles (HALPE_26: LHeel, LBigToe) read as the conventions' too
    p2s = format_trc(a["time"], ["LEar", "REar", "LWrist", "RWrist", "LAnkle", "RAnkle", "LHeel", "RBigToe"],
                     np.concatenate([pos[:, :1], pos[:, :1], pos[:, 1:5], pos[:, [5, 8]]], axis=1), units="m", up="Y")
    got = trc_keypoints(parse_trc(p2s, "p2s.trc"))
    assert got.names[-2:] == ("LeftHeel", "RightToe")
    np.testing.assert_allclose(got.positions[:, -2:], pos[:, [5, 8]], atol=1e-9)


def _render_soles(shared_data, clip):
    a = np.genfromtxt(shared_data / "render" / clip / "truth_joints.csv", delimiter=",", names=True)

    def both(name):
        return np.stack([np.stack([a[f"{s}{name}{c}"] for c in "XYZ"], axis=1) for s in ("Left", "Right")], axis=1)
    return a, both("Ankle"), both("Heel"), both("Toe")


def _scaler_floor(shared_data, names, lift):
    """The scaler node (`floor: feet`) fed the walk render's truth points `names` in a world raised by
    `lift` m: the floor its messages' body carries."""
    from bus.harness import run_isolated
    from nodes.common import keypoint_frame

    clip = shared_data / "render" / "walk"
    a = np.genfromtxt(clip / "truth.csv", delimiter=",", names=True)
    b = np.genfromtxt(clip / "truth_joints.csv", delimiter=",", names=True)
    pos = np.stack([np.stack([(a if f"{n}X" in a.dtype.names else b)[f"{n}{c}"] for c in "XYZ"], axis=1)
                    for n in names], axis=1) + np.array([0.0, lift, 0.0])
    valid = np.ones(pos.shape[:2], bool)
    msg = keypoint_frame(names, a["time"], pos, valid, source="walk truth")
    run = run_isolated("scaler", "scaler", {"floor": "feet", "heading": "auto", "soles": "vertices"}, [("outliers/keypoints", msg)],
                       {"keypoints": "outliers/keypoints"}, timeout_s=180)
    assert run.returncode == 0, run.log
    out = run.outputs["keypoints"]
    assert out and list(out[0].names) == list(names)
    return json.loads(out[0].character)["floor"], out


def test_the_scaler_puts_the_floor_under_the_planted_soles(shared_data):
    """The walk render's truth in a world raised 50 mm: `floor: feet` finds the floor from the soles within
    10 mm; from the ankles alone it is off by the person's ankle height against the prior's 0.08 m."""
    from motion.body.full import KEYPOINTS

    soles, out = _scaler_floor(shared_data, KEYPOINTS + SOLES, 0.05)
    assert soles["from"] == "feet" and soles["sole_points"] is True and soles["ankle_height_m"] is None
    assert abs(soles["offset_m"] - 0.05) < 0.01, soles
    # the model it took the soles for, and how the tilt was found (summary.json says these)
    assert soles["soles"] == "vertices" and soles["footprints"] >= 5 and soles["tilt_fit"] == "plane", soles
    # the soles leave the scaler on the floor: the planted heels and toes about SOLE_POINT_HEIGHT_M above Y = 0
    heels = np.concatenate([np.asarray(m.positions)[:, -4:-2, 1] for m in out])
    assert abs(np.percentile(heels, 5)) < 0.02
    ankles, _ = _scaler_floor(shared_data, KEYPOINTS, 0.05)
    assert ankles["sole_points"] is False and ankles["ankle_height_m"] == pytest.approx(0.08)
    assert abs(ankles["offset_m"] - 0.05) > 0.02, ankles


def test_find_floor_from_soles_seen_in_part_of_the_take_and_the_ankles_elsewhere(shared_data):
    """Soles hidden in half the frames: the contacts there come from the ankles, the floor from the soles seen."""
    from bench.contacts import render_truth
    from motion.body.contacts import contact_scores

    a, ankles, heels, toes = _render_soles(shared_data, "walk")
    t = a["time"]
    truth = render_truth(t, {"heel": heels, "toe": toes})
    h, s = heels.copy(), toes.copy()
    h[60:], s[60:] = np.nan, np.nan
    c = foot_contacts(t, ankles, h, s, soles=SOLE_VERTICES)
    assert c.known.all()
    full = contact_scores(foot_contacts(t, ankles, heels, toes, soles=SOLE_VERTICES).planted, truth)["f1"]
    part = contact_scores(c.planted, truth)["f1"]
    alone = contact_scores(foot_contacts(t, ankles).planted, truth)["f1"]
    assert full >= part >= alone - 0.02, (full, part, alone)
    floor, _ = find_floor(t, ankles, h, s, soles=SOLE_VERTICES)
    assert floor.source == "soles" and abs(floor.offset_m) < 0.01
    assert isinstance(floor, FloorPlane)


def test_the_sinks_contacts_take_the_soles_of_the_same_frame_and_only_for_a_foot_it_has(shared_data):
    """csv_sink's contacts.csv from the walk render's truth: effectors.csv's ankles with the keypoints'
    heels and toes matched by stamp (a frame the keypoints do not have: no soles there), a foot
    effectors.csv lacks unknown, and the F1 of the soles' contacts (0.955 from the sole vertices)."""
    from bench.contacts import render_truth
    from motion.body.contacts import contact_scores
    from nodes.common import ClipBuffer
    from nodes.csv_sink import CsvSink

    a, ankles, heels, toes = _render_soles(shared_data, "walk")
    t = a["time"]
    names = ["Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot", *SOLES]
    pos = np.zeros((len(t), 9, 3))
    pos[:, 3:5], pos[:, 5:7], pos[:, 7:9] = ankles, heels, toes
    keep = np.ones(len(t), bool)
    keep[30:40] = False                                   # the keypoints lack these frames
    sink = CsvSink.__new__(CsvSink)
    sink.bufs = {"keypoint_flags": ClipBuffer()}
    sink.bufs["keypoint_flags"].add(stamps=t[keep], positions=pos[keep], valid=np.ones((keep.sum(), 9), bool))
    sink.body_point_names = names
    sink.p = {"soles": "vertices"}                        # the render's sole vertices, not MediaPipe's landmarks
    h, s = sink.sole_points(t)
    assert np.isnan(h[30:40]).all() and np.isnan(s[30:40]).all()
    np.testing.assert_allclose(h[keep], heels[keep])
    np.testing.assert_allclose(s[keep], toes[keep])
    feet = ankles.copy()
    feet[50:60, 0] = np.nan                               # effectors.csv has no left foot there
    out = np.full((len(t), 5, 3), np.nan)
    out[:, 3:5] = feet
    sink.output_effectors = lambda: (t, out)
    _, c, entry = sink.contacts()
    assert not c.known[50:60, 0].any() and c.known[50:60, 1].all()
    truth = render_truth(t, {"heel": heels, "toe": toes})
    assert contact_scores(c.planted, truth)["f1"] > 0.9
    # the frames beside the gap have no speed either (it is taken over 0.133 s: two frames each side)
    assert len(t) - 14 <= entry["LeftFoot"]["known_frames"] <= len(t) - 10, entry
