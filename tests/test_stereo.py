"""The stereo pair (motion.capture.stereo, a two-camera motion.capture.multiview.CameraGroup): calibration
on the real OpenCV stereo samples, the calibration file, triangulation (exact on the synthetic rig,
and through detection on renders of the generated walk), the epipolar check and the two ways of
placing the world (floor board, feet)."""
from __future__ import annotations

import numpy as np
import pytest

from motion.body.model import EFFECTORS, Character, skeleton_points
from motion.capture.markers import ChessboardTarget, ColorMarkerDetector, match_board_views
from motion.capture.multiview import CALIBRATION_KEYS, CalibrationError, load_camera_group
from motion.capture.stereo import calibrate_stereo, world_from_feet, world_from_floor_board
from motion.capture.synthetic import (StereoRig, chessboard_texture, default_rig, generated_walk,
                              render_planar_target, render_stereo_pair)

PAIRS = [1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14]


@pytest.fixture(scope="module")
def sample_views(shared_data):
    import cv2
    folder = shared_data / "stereo_chessboard"
    board = ChessboardTarget(9, 6, 1.0)      # square unknown: work in squares
    views = []
    for i in PAIRS:
        a = cv2.imread(str(folder / f"left{i:02d}.jpg"), cv2.IMREAD_GRAYSCALE)
        b = cv2.imread(str(folder / f"right{i:02d}.jpg"), cv2.IMREAD_GRAYSCALE)
        assert a is not None and b is not None, f"cannot read pair {i} in {folder}"
        views.append(match_board_views(board.detect(a), board.detect(b)))
    return views


@pytest.fixture(scope="module")
def sample_calibration(sample_views):
    obj, L, R = zip(*sample_views)
    return calibrate_stereo(obj, L, R, (640, 480))


def test_calibration_of_the_opencv_samples(sample_calibration):
    calib, per_view, rms = sample_calibration
    assert rms <= 0.5, f"stereo RMS {rms:.3f} px"
    assert per_view.shape == (len(PAIRS), 2) and np.all(per_view > 0)
    # The README's measurement: baseline about 3.35 squares along -X, fx about 536 px.
    assert abs(calib.baseline() - 3.35) <= 0.05, f"baseline {calib.baseline():.3f} squares"
    T = calib.relative_pose()[1]
    assert T[0] < 0 and abs(T[0]) > 0.99 * calib.baseline()
    assert 520 < calib.cameras[0].K[0, 0] < 550 and 520 < calib.cameras[1].K[0, 0] < 550
    assert calib.rms == pytest.approx(rms)


def test_triangulated_board_has_the_board_geometry(sample_views, sample_calibration):
    """The real check of metric triangulation: adjacent corners one square apart, in 3D."""
    calib = sample_calibration[0]
    obj, L, R = sample_views[0]
    fit = calib.triangulate(np.stack([L, R]), max_reprojection_px=np.inf)
    pts, err = fit.points, fit.mean_error()
    grid = pts.reshape(6, 9, 3)
    steps = np.concatenate([np.linalg.norm(np.diff(grid, axis=1), axis=2).ravel(),
                            np.linalg.norm(np.diff(grid, axis=0), axis=2).ravel()])
    assert np.median(steps) == pytest.approx(1.0, abs=0.01)
    assert np.percentile(steps, 95) < 1.03 and np.percentile(steps, 5) > 0.97
    assert np.all(err < 1.5)
    # Epipolar: true matches are near their lines, a shuffled match is not.
    d_true = calib.epipolar_distance(L, R)
    d_wrong = calib.epipolar_distance(L, R[::-1])
    assert np.median(d_true) < 0.5 and np.median(d_wrong) > 10


def test_save_and_load_round_trip(tmp_path, sample_calibration):
    calib = sample_calibration[0]
    path = tmp_path / "calib.yaml"
    calib.save(path)
    text = path.read_text()
    assert text.startswith("%YAML")
    for key in CALIBRATION_KEYS:
        assert f"{key}:" in text
    back = load_camera_group(path)
    assert back.source == str(path)
    for key in ("K1", "D1", "K2", "D2", "R", "T", "R_world", "t_world"):
        np.testing.assert_allclose(back.file_values()[key], calib.file_values()[key], rtol=0, atol=1e-12)
    assert back.cameras[0].size == (640, 480) and back.rms == pytest.approx(calib.rms)


def _write_partial(path, calib, skip=(), override=None):
    import cv2
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
    values = calib.file_values()
    values.update(override or {})
    for k, v in values.items():
        if k not in skip:
            fs.write(k, v)
    fs.release()


def test_bad_calibration_files(tmp_path):
    calib = default_rig().calibration
    with pytest.raises(CalibrationError, match="not found") as e:
        load_camera_group(tmp_path / "nope.yaml")
    assert "nope.yaml" in str(e.value)

    garbage = tmp_path / "garbage.yaml"
    garbage.write_text("hello: [1, 2\n::: {{{ not yaml\n")
    with pytest.raises(CalibrationError, match="garbage.yaml.*not an OpenCV FileStorage"):
        load_camera_group(garbage)

    for key in ("R_world", "K2", "rms", "image_width"):
        p = tmp_path / f"no_{key}.yaml"
        _write_partial(p, calib, skip=(key,))
        with pytest.raises(CalibrationError, match=f"no_{key}.yaml: missing key '{key}'"):
            load_camera_group(p)

    p = tmp_path / "not_rotation.yaml"
    _write_partial(p, calib, override={"R": calib.file_values()["R"] * 2})
    with pytest.raises(CalibrationError, match="not_rotation.yaml: key 'R' is not a rotation"):
        load_camera_group(p)
    p = tmp_path / "short_T.yaml"
    _write_partial(p, calib, override={"T": np.array([[1.0], [2.0]])})
    with pytest.raises(CalibrationError, match="short_T.yaml: key 'T' must have 3 values"):
        load_camera_group(p)
    p = tmp_path / "text_K1.yaml"
    _write_partial(p, calib, override={"K1": "camera"})
    with pytest.raises(CalibrationError, match="text_K1.yaml: key 'K1'"):
        load_camera_group(p)


def test_image_size_mismatch_is_a_clear_error():
    calib = default_rig().calibration
    calib.check_image_size(640, 480)
    with pytest.raises(CalibrationError, match=r"image size mismatch: frames are 1280x720 px .* 640x480"):
        calib.check_image_size(1280, 720, "frames")


def test_calibrate_stereo_rejects_bad_input():
    obj = [np.zeros((10, 3))] * 2
    with pytest.raises(CalibrationError, match="at least 3 board views"):
        calibrate_stereo(obj, [np.zeros((10, 2))] * 2, [np.zeros((10, 2))] * 2, (640, 480))
    with pytest.raises(CalibrationError, match="view 1 has 10 board, 9 left"):
        calibrate_stereo([np.zeros((10, 3))] * 3, [np.zeros((10, 2)), np.zeros((9, 2)), np.zeros((10, 2))],
                         [np.zeros((10, 2))] * 3, (640, 480))


def test_triangulation_is_exact_on_the_rig_with_distortion():
    rig = default_rig(distortion=(-0.12, 0.03, 0.001, -0.001, 0.0))
    c = rig.calibration
    rng = np.random.default_rng(3)
    X = rng.uniform([-1, 0, -2], [1, 1.8, 2], (200, 3))
    (ul, ur), depth = c.project(X), c.depths(X)
    assert np.all(depth > 1)
    fit = c.triangulate(np.stack([ul, ur]))
    Y, err = fit.points, fit.mean_error()
    assert np.abs(Y - X).max() < 1e-6 and np.nanmax(err) < 1e-6
    # A point unseen in one view is NaN, never zero; whole clips keep their shape.
    ul[5] = np.nan
    fit = c.triangulate(np.stack([ul.reshape(40, 5, 2), ur.reshape(40, 5, 2)]))
    Y, err = fit.points, fit.mean_error()
    assert Y.shape == (40, 5, 3) and err.shape == (40, 5)
    assert np.all(np.isnan(Y[1, 0])) and np.isnan(err[1, 0])
    assert np.isfinite(Y).sum() == (200 - 1) * 3
    # A wrong blob in one view: off its epipolar line, rejected by the check.
    ur_bad = ur.copy()
    ur_bad[7] += (0.0, 25.0)
    epi = c.epipolar_distance(ul, ur_bad)
    assert not epi[7] <= 3.0 and (epi[8:] <= 3.0).all()
    with pytest.raises(ValueError, match="expected points of shape"):
        c.triangulate(np.stack([ul, ur])[:, :, None, 0])


def test_calibration_validates_its_fields(tmp_path):
    c = default_rig().calibration
    for name, override, message in (("T", {"T": np.zeros((3, 1))}, "'T' is zero"),
                                    ("width", {"image_width": -1}, "'image_width' must be a positive integer"),
                                    ("D1", {"D1": np.zeros((1, 3))}, "'D1' must have 4, 5, 8")):
        p = tmp_path / f"bad_{name}.yaml"
        _write_partial(p, c, override=override)
        with pytest.raises(CalibrationError, match=message):
            load_camera_group(p)


@pytest.fixture(scope="module")
def walk_renders():
    """Detection + triangulation over renders of 3 s of the generated walk, clean and noisy."""
    t, joints, truth = generated_walk(3.0, 30, seed=4)
    rig = default_rig()
    skel = skeleton_points(joints, Character())
    out = {}
    for noise in (0.0, 4.0):
        rng = np.random.default_rng(1)
        det_l, det_r = ColorMarkerDetector(), ColorMarkerDetector()
        pts, conf = [], []
        for i in range(len(t)):
            left, right = render_stereo_pair(rig, {k: v[i] for k, v in skel.items()}, truth[i],
                                             noise_sigma=noise, rng=rng)
            cl, fl, ql = det_l.detect(left)
            cr, fr, qr = det_r.detect(right)
            X = rig.calibration.triangulate(np.stack([cl, cr]), max_reprojection_px=np.inf).points
            assert np.array_equal(np.isfinite(X).all(axis=1), fl & fr)
            pts.append(X)
            conf.append(np.minimum(ql, qr))
        out[noise] = (np.array(pts), np.array(conf))
    return truth, out


@pytest.mark.parametrize("noise", [0.0, 4.0])
def test_triangulation_of_detected_markers_on_renders(walk_renders, noise):
    truth, results = walk_renders
    pts, conf = results[noise]
    err = np.linalg.norm(pts - truth, axis=2)
    valid = np.isfinite(err)
    assert valid.mean() > 0.8, f"only {valid.mean():.2f} of effectors valid"
    assert valid[:, 0].all(), "the head marker is never hidden in this walk"
    assert np.median(err[valid]) < 0.003, f"median 3D error {np.median(err[valid]) * 1000:.1f} mm"
    sure = valid & (conf >= 0.9)
    assert np.percentile(err[sure], 95) < 0.01
    # Invalid effectors are NaN, never zeros.
    assert not np.any(pts[~valid] == 0)


def test_world_from_floor_board_recovers_the_rig_world():
    # Cameras mounted high, as a floor board needs (seen at a grazing angle it cannot be found).
    a = np.radians([25.0, 70.0])
    rig = StereoRig.looking_at([-4 * np.sin(a[0]), 2.8, 4 * np.cos(a[0])], [-4 * np.sin(a[1]), 2.8, 4 * np.cos(a[1])],
                               [0, 0, 0], distortion=(-0.05, 0.01, 0, 0, 0))
    square = 0.12
    board = ChessboardTarget(9, 6, square)
    tex, offset = chessboard_texture(9, 6, 40, 40)
    # Board face up on the floor (OpenCV board z into it), its y along world -Z.
    Rb = np.column_stack([[-1.0, 0, 0], [0, 0, -1.0], [0, -1.0, 0]])
    tb = np.array([4 * square, 0.0, 2.5 * square])       # board centre at the world origin
    left, right = render_planar_target(rig, tex, square / 40, Rb, tb, (offset * square,) * 2, supersample=1)
    obj, L, R = match_board_views(board.detect(left), board.detect(right))
    R_world, t_world, residual = world_from_floor_board(rig.calibration, obj, L, R, forward="y_toward_camera")
    truth = rig.calibration
    truth_R_world, truth_t_world = truth.cameras[0].R.T, truth.cameras[0].centre()   # left camera -> world
    angle = np.degrees(np.arccos(np.clip((np.trace(R_world @ truth_R_world.T) - 1) / 2, -1, 1)))
    assert angle < 0.3, f"world rotation off by {angle:.2f} deg"
    assert np.abs(t_world - truth_t_world).max() < 0.01
    assert residual < 0.003
    placed = truth.with_world(R_world, t_world)
    assert placed.centres()[:, 1] == pytest.approx([2.8, 2.8], abs=0.01)
    # The default choice, the board axis nearest the cameras' direction, is a floor axis too.
    R2, _, _ = world_from_floor_board(rig.calibration, obj, L, R)
    assert R2[1] == pytest.approx(R_world[1], abs=1e-9)
    assert max(abs(R2[2] @ R_world[0]), abs(R2[2] @ R_world[2])) == pytest.approx(1.0, abs=1e-9)
    with pytest.raises(CalibrationError, match="forward='sideways'"):
        world_from_floor_board(rig.calibration, obj, L, R, forward="sideways")


def test_world_from_feet_of_the_generated_walk():
    t, joints, truth = generated_walk(4.0, 60, seed=2)
    left = default_rig().calibration.cameras[0]
    feet_world = truth[:, 3:5, :]
    feet_cam = feet_world @ left.R.T + left.t                   # world -> left camera frame
    noisy = feet_cam + np.random.default_rng(0).normal(0, 0.002, feet_cam.shape)
    noisy[::7, 0] = np.nan                                      # dropped detections
    R_world, t_world = world_from_feet(noisy)
    up_err = np.degrees(np.arccos(np.clip(R_world[1] @ left.R[:, 1], -1, 1)))        # R_world = left.R^T
    fwd_err = np.degrees(np.arccos(np.clip(R_world[2] @ left.R[:, 2], -1, 1)))
    assert up_err < 0.5 and fwd_err < 2.0, (up_err, fwd_err)
    heights = (feet_cam @ R_world.T + t_world)[..., 1]
    assert np.abs(heights - feet_world[..., 1]).max() < 0.02
    assert np.median(np.abs(heights - feet_world[..., 1])) < 0.005
    # Standing still gives no heading; a handful of points gives no floor.
    still = np.repeat(feet_cam[:1], 50, axis=0)
    still = still + np.random.default_rng(1).normal(0, 0.01, still.shape)
    with pytest.raises(CalibrationError, match="travel only"):
        world_from_feet(still)
    with pytest.raises(CalibrationError, match="stance foot positions"):
        world_from_feet(feet_cam[:2])
    with pytest.raises(ValueError, match="expected \\(frames, feet, 3\\)"):
        world_from_feet(np.zeros((10, 2, 2)))


def test_a_stream_of_pairs_tallied_and_said_per_effector():
    from motion.capture.stereo import INVALID_REASONS, PairTally, PairTriangulation, valid_per_effector_text

    def pair(reason):
        reason = np.array(reason)
        n = np.full(5, np.nan)
        return PairTriangulation(np.zeros((5, 3)), reason < 0, np.ones(5), n, n, reason != 0, reason != 1, n, n, reason)

    tally = PairTally()
    tally.add(pair([-1, -1, 2, 0, -1]))
    tally.add(pair([-1, 3, 2, 1, -1]))
    counts = tally.counts()
    assert tally.pairs == 2 and list(counts) == list(EFFECTORS)
    assert counts["Head"] == {"valid": 2, **{why: 0 for why in INVALID_REASONS}}
    assert counts["RightHand"]["off_epipolar"] == 2 and counts["LeftFoot"]["not_in_left"] == 1
    assert valid_per_effector_text(counts, tally.pairs) == (
        "Head 2/2; LeftHand 1/2 (reprojection 1); RightHand 0/2 (off_epipolar 2); LeftFoot 0/2 (not_in_left 1, "
        "not_in_right 1); RightFoot 2/2")
