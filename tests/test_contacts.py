"""Foot contacts and the floor (motion.body.contacts, issue #27): on made-up steps whose contacts and
floor are known, on the renders' truth (walk: the tuning clip; dance: held out) with the floor raised
and tilted, and through the positions graph (contacts.csv, markers.trc and summary.json agree)."""
from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

from tests.conftest import stepping_feet
from motion.body.contacts import (SOLE_VERTICES, ContactError, FloorPlane, contact_scores, contact_stretches, find_floor, fit_plane,
                                  foot_contacts, sole_contacts)
from motion.curves.tracks import values_at
from motion.formats.trc import parse_trc, trc_keypoints


def _rotation(axis, deg):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    th = np.radians(deg)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def test_made_up_steps_give_their_contacts_and_their_tilted_floor():
    t, feet, planted = stepping_feet()
    R = _rotation([1.0, 0.0, 0.5], 4.0)
    moved = feet @ R.T + np.array([0.0, 0.07, 0.0])
    c = foot_contacts(t, moved)
    assert contact_scores(c.planted, planted)["f1"] > 0.97
    # one stretch a step (the right foot's 0.1 s of stance at the take's start is shorter than a contact)
    assert [len(c.stretches(f)) for f in range(2)] == [4, 4]
    floor, _ = find_floor(t, moved, ankle_height_m=0.1)
    assert floor.tilt_deg == pytest.approx(4.0, abs=0.1)
    assert floor.offset_m == pytest.approx(0.07, abs=0.003)
    assert floor.source == "ankles" and floor.tilt_fit == "plane"
    # leveled, the planted ankles stand their height above Y = 0
    level = floor.leveled(moved)
    assert np.abs(level[planted][:, 1] - 0.1).max() < 0.003


def test_unseen_frames_are_not_planted_and_not_known():
    t, feet, planted = stepping_feet()
    feet[50:70, 0] = np.nan
    c = foot_contacts(t, feet)
    assert not c.planted[52:68, 0].any() and not c.known[52:68, 0].any()
    assert c.known[:, 1].all()


def test_a_take_in_place_gives_a_level_floor_and_bad_input_is_named():
    t = np.arange(100) / 30.0
    feet = np.zeros((100, 2, 3))
    feet[:, 0, 0], feet[:, 1, 0] = 0.1, -0.1
    feet[..., 1] = 0.09 + 0.001 * np.sin(t)[:, None]
    floor, c = find_floor(t, feet, ankle_height_m=0.09)
    assert c.planted.all()
    # two spots: the tilt along the line between the feet only
    assert floor.tilt_fit == "line" and floor.tilt_deg < 0.05 and abs(floor.offset_m) < 0.002
    spot = fit_plane(np.array([[0.0, 0.1, 0.0], [0.01, 0.11, 0.0], [0.0, 0.1, 0.02], [0.02, 0.1, 0.01]]))
    assert spot.tilt_fit == "level" and spot.tilt_deg == 0.0 and spot.offset_m == pytest.approx(0.1)
    with pytest.raises(ContactError, match="feet: expected shape"):
        foot_contacts(t, feet[:, :1])
    with pytest.raises(ContactError, match="times"):
        foot_contacts(t[::-1], feet)
    running = feet.copy()
    running[..., 2] = 3.0 * t[:, None]                    # never slower than 3 m/s
    with pytest.raises(ContactError, match="planted ankle sample"):
        foot_contacts(t, running)
    with pytest.raises(ContactError, match="at least 3"):
        fit_plane(np.zeros((2, 3)))


def _render(shared_data, clip):
    a = np.genfromtxt(shared_data / "render" / clip / "truth_joints.csv", delimiter=",", names=True)
    pts = {k: np.stack([np.stack([a[f"{s}{name}{c}"] for c in "XYZ"], axis=1) for s in ("Left", "Right")], 1)
           for k, name in (("ankle", "Ankle"), ("heel", "Heel"), ("toe", "Toe"))}
    truth = sole_contacts(a["time"], np.stack([pts["heel"], pts["toe"]], axis=2))
    return a["time"], pts, truth


@pytest.mark.parametrize("clip, sole_f1, ankle_f1", [("walk", 0.95, 0.88), ("dance", 0.95, 0.85)])
def test_render_truth_contacts(shared_data, clip, sole_f1, ankle_f1):
    """walk tuned the settings, dance is held out; the truth: a heel or toe vertex within 5 cm of the
    floor and slower than 0.5 m/s. Ankles alone (what the pipeline carries) miss the toe-off."""
    t, pts, truth = _render(shared_data, clip)
    with_soles = foot_contacts(t, pts["ankle"], pts["heel"], pts["toe"], soles=SOLE_VERTICES)
    assert contact_scores(with_soles.planted, truth)["f1"] >= sole_f1
    assert contact_scores(foot_contacts(t, pts["ankle"]).planted, truth)["f1"] >= ankle_f1


@pytest.mark.parametrize("clip, within_mm", [("walk", 10.0), ("dance", 20.0)])
def test_render_floor_raised_and_tilted(shared_data, clip, within_mm):
    """The floor raised 5 cm and tilted 3°: found from the planted soles within 10 mm on the walk (the
    sole points' height above the floor was measured there), 14 mm on the held-out dance."""
    t, pts, truth = _render(shared_data, clip)
    R = _rotation([np.cos(0.5), 0.0, np.sin(0.5)], 3.0)
    moved = {k: p @ R.T + np.array([0.0, 0.05, 0.0]) for k, p in pts.items()}
    true = FloorPlane(R @ np.array([0.0, 1.0, 0.0]), float((R @ np.array([0.0, 1.0, 0.0]))[1] * 0.05))
    floor, _ = find_floor(t, moved["ankle"], moved["heel"], moved["toe"], soles=SOLE_VERTICES)
    xz = moved["ankle"][truth][:, [0, 2]]
    assert np.abs(floor.height_at(xz) - true.height_at(xz)).max() < within_mm / 1000
    assert floor.tilt_deg == pytest.approx(3.0, abs=1.0)
    # leveled, the truth's soles are back on Y = 0 (as in the untouched take)
    level = floor.leveled(moved["heel"])
    assert np.abs(level[truth][:, 1] - pts["heel"][truth][:, 1]).max() < within_mm / 1000 + 0.005


@pytest.fixture(scope="module")
def positions_run(mocap_clips, tmp_path_factory):
    from tests.test_positions_graph import launch

    path = next(p for p in mocap_clips if p.stem == "16_15")
    return launch("positions.yaml", path, tmp_path_factory.mktemp("contacts") / "out", None)


def test_the_sink_writes_contacts_and_markers_that_agree_with_its_other_files(positions_run):
    out = positions_run
    eff = list(csv.reader(io.StringIO((out / "effectors.csv").read_text())))
    rows = list(csv.reader(io.StringIO((out / "contacts.csv").read_text())))
    assert rows[0] == ["time", "LeftFoot", "RightFoot"]
    assert [r[0] for r in rows[1:]] == [r[0] for r in eff[1:]]          # effectors.csv's frames
    planted = np.array([[c == "1" for c in r[1:]] for r in rows[1:]])
    summary = json.loads((out / "summary.json").read_text())
    for k, foot in enumerate(("LeftFoot", "RightFoot")):
        assert summary["contacts"][foot]["planted_frames"] == planted[:, k].sum()
        assert summary["contacts"][foot]["stretches"] == len(contact_stretches(planted[:, k]))
    # a walk: each foot planted about half the time, in one stretch a step
    assert 0.3 < planted.mean() < 0.7 and summary["contacts"]["LeftFoot"]["stretches"] >= 3
    # markers.trc: flags.csv's frames, the conventions' names, millimetres, read back by the project's reader
    flags = list(csv.reader(io.StringIO((out / "flags.csv").read_text())))
    table = parse_trc((out / "markers.trc").read_text(), "markers.trc")
    assert table.units == "mm" and table.markers == ("Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot")
    assert np.allclose(table.times, [float(r[0]) for r in flags[1:]])
    tracks = trc_keypoints(table)
    effectors = np.array([[float(v) if v else np.nan for v in r[1:]] for r in eff[1:]]).reshape(-1, 5, 3)
    effectors = values_at(np.array([float(r[0]) for r in eff[1:]]), effectors, table.times)
    # the markers are the flags' samples, before the spline: within a few cm of the final effectors
    ok = np.isfinite(tracks.positions[:, :5]).all(axis=-1)
    assert ok.mean() > 0.9
    assert np.nanmedian(np.linalg.norm(tracks.positions[:, :5] - effectors, axis=-1)) < 0.03


def test_the_scaler_puts_the_floor_under_the_planted_feet(mocap_clips, tmp_path):
    """16_15 with its floor raised 10 cm and tilted 2°: `--set scaler.floor=feet` finds that plane
    (said in summary.json; live from the warm-up) and the planted ankles stand their height above
    Y = 0 again; the default keeps the calibration's floor."""
    from motion.formats.bvh import clip_effector_tracks, parse_bvh
    from motion.formats.tables import format_positions_csv
    from tests.test_positions_graph import launch

    path = next(p for p in mocap_clips if p.stem == "16_15")
    tracks = clip_effector_tracks(parse_bvh(path.read_text(), str(path)), str(path))
    R = _rotation([1.0, 0.0, 0.3], 2.0)
    moved = tracks.positions @ R.T + np.array([0.0, 0.10, 0.0])
    csv_path = tmp_path / "raised.csv"
    csv_path.write_text(format_positions_csv(tracks.times, moved))
    base, _ = find_floor(tracks.times, tracks.positions[:, 3:5])      # the untouched clip's (its own floor)
    runs = {"feet": launch("positions.yaml", csv_path, tmp_path / "feet", None, "scaler.floor=feet"),
            "calibration": launch("positions.yaml", csv_path, tmp_path / "calibration", None)}
    # live: the floor from the warm-up's 2 s, then held
    live = json.loads((launch("positions_live.yaml", csv_path, tmp_path / "live", None, "scaler.floor=feet")
                       / "summary.json").read_text())["floor"]
    heights = {}
    for name, out in runs.items():
        summary = json.loads((out / "summary.json").read_text())
        eff = np.array([[float(v) if v else np.nan for v in r[1:]]
                        for r in list(csv.reader(io.StringIO((out / "effectors.csv").read_text())))[1:]]).reshape(-1, 5, 3)
        rows = list(csv.reader(io.StringIO((out / "contacts.csv").read_text())))[1:]
        planted = np.array([[c == "1" for c in r[1:]] for r in rows])
        heights[name] = eff[:, 3:5][planted][:, 1]
        if name == "feet":
            floor = summary["floor"]
            assert floor["from"] == "feet" and floor["tilt_fit"] in ("plane", "line")
            # the untouched clip's plane, raised and tilted: the fit turns and moves with the take
            assert floor["offset_m"] == pytest.approx(base.offset_m + 0.10, abs=0.005)
            assert abs(base.offset_m) < 0.02        # the clip's planted ankle against the default 0.08 m
            assert floor["tilt_deg"] == pytest.approx(2.0, abs=0.3)
            assert live["from"] == "feet" and live["offset_m"] == pytest.approx(floor["offset_m"], abs=0.015)
            assert live["tilt_deg"] == pytest.approx(2.0, abs=0.6)
        else:
            assert summary["floor"] == {"from": "calibration"}
    assert np.median(heights["feet"]) == pytest.approx(0.08, abs=0.015)

    def spread(h):
        return np.percentile(h, 95) - np.percentile(h, 5)

    # on the tilted floor the planted ankles climb along the walk; on the found one they stay as level
    # as in the untouched clip (a planted ankle itself rises 3 cm from heel strike to toe-off)
    clean = tracks.positions[:, 3:5][foot_contacts(tracks.times, tracks.positions[:, 3:5]).planted][:, 1]
    assert spread(heights["calibration"]) > 0.08 and spread(heights["feet"]) < spread(clean) + 0.005


def test_contacts_csv_writes_planted_not_and_unknown():
    from motion.formats.tables import format_contacts_csv

    planted = np.array([[True, False], [False, False], [True, True]])
    known = np.array([[True, True], [False, True], [True, False]])
    assert format_contacts_csv(np.array([0.0, 1 / 30, 0.1]), planted, known) == (
        f"time,LeftFoot,RightFoot\n0.0,1,0\n{1 / 30!r},,0\n0.1,1,\n")
    assert format_contacts_csv([0.5], None, None) == "time,LeftFoot,RightFoot\n0.5,,\n"


def test_a_tilt_the_feet_do_not_determine_is_held_near_the_up_given():
    """A take in place (two spots along X) on a floor tilted 5° about X: the tilt along Z is refused;
    held near the calibration's +Y the floor is level there, held near the up given (find_floor's
    ``up``, e.g. the cameras' level) it is that up's plane."""
    t = np.arange(100) / 30.0
    feet = np.zeros((100, 2, 3))
    feet[:, 0, 0], feet[:, 1, 0] = 0.1, -0.1
    feet[:, :, 2] = 0.4
    feet[..., 1] = 0.09
    R = _rotation([1.0, 0.0, 0.0], 5.0)
    moved = feet @ R.T + np.array([0.0, 0.3, 0.0])
    up = R @ np.array([0.0, 1.0, 0.0])
    kept, _ = find_floor(t, moved, ankle_height_m=0.09)
    held, c = find_floor(t, moved, ankle_height_m=0.09, up=up)
    assert c.planted.all() and held.tilt_fit == kept.tilt_fit == "line"
    assert kept.tilt_deg < 0.05
    np.testing.assert_allclose(held.normal, up, atol=1e-6)
    np.testing.assert_allclose(held.height(moved[:, :, :] - 0.09 * up), 0.0, atol=1e-6)   # the soles on it
    with pytest.raises(ContactError, match="up"):
        find_floor(t, moved, ankle_height_m=0.09, up=[0.0, -1.0, 0.0])


def test_the_cameras_level_is_their_image_rows_up(shared_data):
    """The renders' four cameras (rolled 0.3-1.0°) give +Y within 1.5°, and in a world raised and
    tilted 5° that world's up alike; parallel rows give none (a clear error)."""
    from bench.contacts import raise_and_tilt
    from motion.body.contacts import cameras_up
    from motion.capture.multiview import load_camera_group

    group = load_camera_group(shared_data / "render" / "walk" / "calib.yaml")
    up = cameras_up([c.R[0] for c in group.cameras])
    assert np.degrees(np.arccos(up[1])) < 1.5
    R, lift, _ = raise_and_tilt(0.3, 5.0, 90.0)
    first = group.cameras[0]
    moved = group.with_world(R @ first.R.T, R @ first.centre() + lift)
    np.testing.assert_allclose(cameras_up([c.R[0] for c in moved.cameras]), R @ up, atol=1e-9)
    with pytest.raises(ContactError, match="parallel"):
        cameras_up([[1.0, 0.0, 0.0], [2.0, 0.0, 0.001]])
    with pytest.raises(ContactError, match="two or more"):
        cameras_up([[1.0, 0.0, 0.0]])


def test_the_scaler_holds_the_floor_near_the_cameras_level_when_asked(mocap_clips, shared_data, tmp_path):
    """`--set scaler.floor_up=CALIB`: 16_15 raised 10 cm and tilted 2°, the render's cameras moved alike:
    the floor found as with the calibration's up (a walk determines its tilt), said in summary.json
    (`up: cameras`); a file that is not a calibration is named."""
    import subprocess
    import sys

    from bench.soles import tilted_calibration
    from motion.formats.bvh import clip_effector_tracks, parse_bvh
    from motion.formats.tables import format_positions_csv
    from tests.conftest import ROOT
    from tests.test_positions_graph import launch

    path = next(p for p in mocap_clips if p.stem == "16_15")
    tracks = clip_effector_tracks(parse_bvh(path.read_text(), str(path)), str(path))
    R, lift = _rotation([1.0, 0.0, 0.3], 2.0), np.array([0.0, 0.10, 0.0])
    csv_path = tmp_path / "raised.csv"
    csv_path.write_text(format_positions_csv(tracks.times, tracks.positions @ R.T + lift))
    calib = tilted_calibration(shared_data / "render" / "walk", tmp_path / "calib.yaml", R, lift)
    base, _ = find_floor(tracks.times, tracks.positions[:, 3:5])
    out = launch("positions.yaml", csv_path, tmp_path / "feet", None, "scaler.floor=feet", f"scaler.floor_up={calib}")
    floor = json.loads((out / "summary.json").read_text())["floor"]
    assert floor["from"] == "feet" and floor["up"] == "cameras"
    assert floor["offset_m"] == pytest.approx(base.offset_m + 0.10, abs=0.005)
    # the ankles of a walk along one line: the tilt across it is the cameras' level's (theirs 1° off +Y)
    from motion.body.contacts import CAMERAS_TILT_PRIOR_DEG, cameras_up
    from motion.capture.multiview import load_camera_group

    up = cameras_up([c.R[0] for c in load_camera_group(calib).cameras])
    alone, _ = find_floor(tracks.times, (tracks.positions @ R.T + lift)[:, 3:5], up=up,
                          tilt_prior_deg=CAMERAS_TILT_PRIOR_DEG)
    assert floor["tilt_deg"] == pytest.approx(alone.tilt_deg, abs=0.05)
    assert floor["tilt_deg"] == pytest.approx(2.0, abs=1.0)
    bad = tmp_path / "not_a_calibration.yaml"
    bad.write_text("cameras: 3\n")
    res = subprocess.run([sys.executable, "launch.py", "graphs/positions.yaml", "--no-progress", "--set",
                          f"source.path={csv_path}", "--set", f"sink.dir={tmp_path / 'bad'}", "--set", "scaler.floor=feet",
                          "--set", f"scaler.floor_up={bad}"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode != 0 and "floor_up" in res.stdout + res.stderr
