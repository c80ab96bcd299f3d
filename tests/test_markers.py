"""motion.capture.markers: colour and ArUco effector markers on synthetic images with known centres, and the
calibration boards on the real OpenCV chessboard and ChArUco images."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from motion.capture.markers import (DEFAULT_HSV_RANGES, EFFECTOR_HUES, ArucoMarkerDetector, BoardDetection,
                            BoardNotFound, CharucoTarget, ChessboardTarget, ColorMarkerDetector, HsvRange,
                            marker_bgr, match_board_views)

SHIFT = 4


def _scene(centres, radius=6.0, size=(480, 640), grey=96, hues=EFFECTOR_HUES, noise=0.0, seed=0):
    img = np.full(size + (3,), grey, np.uint8)
    for c, h in zip(centres, hues):
        if c is None:
            continue
        q = tuple(int(round(v * 16)) for v in c)
        cv2.circle(img, q, int(round(radius * 16)), marker_bgr(h), -1, cv2.LINE_AA, SHIFT)
    if noise:
        n = np.random.default_rng(seed).normal(0, noise, img.shape)
        img = np.clip(img + n, 0, 255).astype(np.uint8)
    return img


TRUE = np.array([[100.3, 80.7], [220.55, 300.1], [400.9, 120.25], [500.12, 400.6], [50.5, 430.33]])


def test_colour_markers_found_with_subpixel_centres():
    det = ColorMarkerDetector()
    centres, found, conf = det.detect(_scene(TRUE, noise=3.0))
    assert found.all()
    assert np.abs(centres - TRUE).max() < 0.1
    assert np.all(conf > 0.9)


def test_missing_marker_is_nan_not_zero():
    det = ColorMarkerDetector()
    pts = [tuple(p) for p in TRUE]
    pts[2] = None
    centres, found, conf = det.detect(_scene(pts))
    assert list(found) == [True, True, False, True, True]
    assert np.all(np.isnan(centres[2])) and conf[2] == 0.0
    assert np.abs(np.delete(centres, 2, axis=0) - np.delete(TRUE, 2, axis=0)).max() < 0.1


def test_tracking_follows_motion_and_recovers_from_jumps():
    det = ColorMarkerDetector()
    rng = np.random.default_rng(5)
    pos = TRUE.copy()
    for frame in range(30):
        pos = pos + rng.uniform(-4, 4, pos.shape)           # ordinary motion: windows follow
        if frame == 20:
            pos[1] = (600.2, 40.8)                          # a jump: found by the whole-image search
        if frame in (10, 11):
            pts = [tuple(p) for p in pos]
            pts[4] = None                                   # hidden for two frames
            centres, found, _ = det.detect(_scene(pts))
            assert not found[4] and np.isnan(centres[4]).all()
            continue
        centres, found, _ = det.detect(_scene(pos))
        assert found.all(), f"frame {frame}"
        assert np.abs(centres - pos).max() < 0.12, f"frame {frame}"
    det.reset()
    centres, found, _ = det.detect(_scene(pos))
    assert found.all()


def test_partly_hidden_marker_has_lower_confidence_or_is_dropped():
    det = ColorMarkerDetector()
    img = _scene(TRUE, radius=8.0)
    x, y = TRUE[1]
    cv2.rectangle(img, (int(x) + 2, int(y) - 20), (int(x) + 30, int(y) + 20), (150, 150, 150), -1)  # hides ~40 %
    x, y = TRUE[3]
    cv2.rectangle(img, (int(x) - 20, int(y) - 20), (int(x) + 30, int(y) + 20), (150, 150, 150), -1)  # hides all
    _, found, conf = det.detect(img)
    assert found[0] and conf[0] > 0.9
    assert (not found[1]) or conf[1] < 0.8
    assert not found[3]


def test_largest_blob_wins_and_a_rival_lowers_confidence():
    img = _scene(TRUE)
    # A small green speck elsewhere: the marker is still the big blob, with less dominance.
    cv2.circle(img, (600, 50), 3, marker_bgr(60), -1)
    centres, found, conf = ColorMarkerDetector().detect(img)
    assert found[1] and np.abs(centres[1] - TRUE[1]).max() < 0.1
    assert 0.5 < conf[1] < 0.95


def test_red_hue_wraps_and_custom_ranges():
    det = ColorMarkerDetector()
    for hue in (3, 176):
        hues = (hue,) + EFFECTOR_HUES[1:]
        centres, found, _ = det.detect(_scene(TRUE, hues=hues))
        assert found[0], f"red marker of hue {hue}"
        det.reset()
    # Another colour for the head (orange, hue 15) by parameter; red is then not the head.
    det = ColorMarkerDetector({"Head": HsvRange(15, hue_tolerance=6)})
    _, found, _ = det.detect(_scene(TRUE))
    assert not found[0] and found[1:].all()
    _, found, _ = ColorMarkerDetector({"Head": HsvRange(15, hue_tolerance=6)}).detect(
        _scene(TRUE, hues=(15,) + EFFECTOR_HUES[1:]))
    assert found.all()
    assert set(DEFAULT_HSV_RANGES) == {"Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot"}


def test_bad_detector_input():
    with pytest.raises(ValueError, match="unknown effector"):
        ColorMarkerDetector({"Tail": HsvRange(90)})
    with pytest.raises(ValueError, match="hue 200"):
        HsvRange(200)
    with pytest.raises(ValueError, match="BGR uint8 image"):
        ColorMarkerDetector().detect(np.zeros((480, 640), np.uint8))
    with pytest.raises(ValueError, match="5 distinct ids"):
        ArucoMarkerDetector(ids=(0, 1, 2, 3, 3))
    with pytest.raises(ValueError, match="unknown ArUco dictionary"):
        ArucoMarkerDetector("DICT_9X9_1")


def test_aruco_effector_markers():
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    img = np.full((480, 640), 255, np.uint8)
    corners_at = [(40, 40), (200, 60), (380, 200), (100, 300), (480, 320)]
    side = 80
    for k, (x, y) in enumerate(corners_at):
        if k == 3:
            continue                                   # LeftFoot not in the image
        img[y:y + side, x:x + side] = cv2.aruco.generateImageMarker(d, k, side)
    img[100:180, 540:620] = cv2.aruco.generateImageMarker(d, 7, side)   # an id that is not an effector
    centres, found, conf = ArucoMarkerDetector().detect(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    assert list(found) == [True, True, True, False, True]
    expect = np.array(corners_at, float) + side / 2 - 0.5
    assert np.abs(centres[found] - expect[found]).max() < 0.6
    assert np.isnan(centres[3]).all() and conf[3] == 0 and np.all(conf[found] == 1.0)


def test_charuco_board_in_the_real_photo(shared_data):
    img = cv2.imread(str(shared_data / "charuco" / "choriginal.jpg"))
    assert img is not None
    target = CharucoTarget(5, 7, 0.04, 0.02, "DICT_6X6_250")
    det = target.detect(img)
    # The data README: OpenCV finds 17 markers and 24 corners in it.
    assert det.marker_count == 17
    assert len(det) == 24 and len(set(det.ids.tolist())) == 24
    assert det.image_points.shape == (24, 2) and det.object_points.shape == (24, 3)
    # Board points are on the 4 cm grid of the 4 x 6 inner corners.
    grid = det.object_points[:, :2] / 0.04
    assert np.allclose(grid, np.round(grid), atol=1e-5) and np.all(det.object_points[:, 2] == 0)
    # Pose from these corners with the photo's intrinsics: the corners reproject within a pixel.
    fs = cv2.FileStorage(str(shared_data / "charuco" / "tutorial_camera_charuco.yml"), cv2.FILE_STORAGE_READ)
    K, D = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
    ok, rvec, tvec = cv2.solvePnP(det.object_points, det.image_points, K, D)
    proj, _ = cv2.projectPoints(det.object_points, rvec, tvec, K, D)
    assert ok and np.abs(proj.reshape(-1, 2) - det.image_points).max() < 1.0
    # The board image itself is not a photo of a board at an angle, but it is the same board.
    assert target.detect(np.full((480, 640), 255, np.uint8)) is None


def test_chessboard_in_the_real_samples(shared_data):
    board = ChessboardTarget(9, 6, 0.025)
    folder = shared_data / "stereo_chessboard"
    left = board.detect(cv2.imread(str(folder / "left01.jpg")))
    right = board.detect(cv2.imread(str(folder / "right01.jpg"), cv2.IMREAD_GRAYSCALE))
    assert len(left) == 54 and len(right) == 54
    assert left.object_points[1, 0] == pytest.approx(0.025)
    obj, L, R = match_board_views(left, right)
    # A right view whose corner order came out reversed is put back in the left's order.
    flipped = BoardDetection(right.ids, right.image_points[::-1].copy(), right.object_points, 0, True)
    _, _, R2 = match_board_views(left, flipped)
    np.testing.assert_array_equal(R2, R)
    assert board.detect(np.full((480, 640), 128, np.uint8)) is None


def test_board_matching_names_the_problem():
    board = ChessboardTarget(4, 3, 0.03)
    full = BoardDetection(np.arange(12), np.random.rand(12, 2).astype(np.float32), board.object_points(), 0, True)
    few = BoardDetection(np.arange(4), np.random.rand(4, 2).astype(np.float32), board.object_points()[:4])
    with pytest.raises(BoardNotFound, match="not found in the left image"):
        match_board_views(None, full)
    with pytest.raises(BoardNotFound, match="not found in the right image"):
        match_board_views(full, None)
    with pytest.raises(BoardNotFound, match="either image"):
        match_board_views(None, None)
    with pytest.raises(BoardNotFound, match="only 4 board corners seen in both"):
        match_board_views(full, few)
    with pytest.raises(ValueError, match="square > 0"):
        ChessboardTarget(9, 6, 0.0)
    with pytest.raises(ValueError, match="0 < marker < square"):
        CharucoTarget(5, 7, 0.04, 0.05)


def test_the_marker_detectors_a_node_asks_for_one_per_camera():
    from motion.capture.markers import marker_detectors

    aruco = marker_detectors("aruco")
    assert len(aruco) == 2 and all(isinstance(d, ArucoMarkerDetector) for d in aruco) and aruco[0] is not aruco[1]
    color = marker_detectors("color", {"Head": 10.0}, 0.5, views=3)
    assert len(color) == 3 and all(isinstance(d, ColorMarkerDetector) for d in color)
    assert color[0].min_fill == 0.5 and marker_detectors("color")[0].min_fill == ColorMarkerDetector().min_fill
    with pytest.raises(ValueError, match=r"parameter hues: Head: expected an OpenCV hue 0..179, got 10.5"):
        marker_detectors("color", {"Head": 10.5})
    with pytest.raises(ValueError, match="parameter hues: Head: expected an OpenCV hue 0..179, got True"):
        marker_detectors("color", {"Head": True})
    with pytest.raises(ValueError, match="parameter min_fill must be in 0..1, got 1.5"):
        marker_detectors("color", {}, 1.5)
