"""tools.calibrate: the command line on the real OpenCV stereo samples, and on synthetic ChArUco
views of a known rig (with a floor board), plus its errors and the pairs it drops."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from motion.capture.markers import CharucoTarget
from motion.capture.multiview import load_camera_group
from motion.capture.synthetic import StereoRig, render_planar_target
from tools.calibrate import _glob_regex, main, pair_images

ROOT = Path(__file__).resolve().parents[1]


def test_cli_on_the_opencv_samples(shared_data, tmp_path):
    folder = shared_data / "stereo_chessboard"
    out = tmp_path / "calib.yaml"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-m", "tools.calibrate", "--board", "chessboard", "--cols", "9", "--rows", "6",
         "--square", "0.025", "--left", str(folder / "left*.jpg"), "--right", str(folder / "right*.jpg"),
         "--out", str(out)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    assert "overall stereo RMS" in text and "left01.jpg + right01.jpg" in text
    calib = load_camera_group(out)
    assert calib.rms <= 0.5
    assert abs(calib.baseline() / 0.025 - 3.35) <= 0.05
    # Every pair is either in the per-view table or named as dropped, with a reason.
    for i in (1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14):
        assert f"left{i:02d}.jpg + right{i:02d}.jpg" in text
    for line in text.splitlines():
        if line.startswith("dropped"):
            assert ": " in line.split("jpg", 2)[-1]


def _charuco_rig():
    # A small-baseline pair 0.5 m above the floor (Y = 0), looking ahead and 45° down.
    return StereoRig.looking_at([-0.1, 0.5, 0.0], [0.1, 0.5, 0.0], [0.0, 0.0, 0.5], focal_px=600.0,
                                distortion=(-0.08, 0.02, 0.0, 0.0, 0.0))


def _board_texture(target, square, pad=40, mpp=0.0005):
    w, h = int(5 * square / mpp), int(7 * square / mpp)
    tex = cv2.copyMakeBorder(target.generate_image(w, h, margin=0), pad, pad, pad, pad,
                             cv2.BORDER_CONSTANT, value=255)
    return tex, mpp, (-pad * mpp, -pad * mpp)


@pytest.fixture(scope="module")
def charuco_set(tmp_path_factory):
    """Eight synthetic ChArUco pairs in varied poses, one empty pair, and a floor pair."""
    root = tmp_path_factory.mktemp("charuco")
    (root / "left").mkdir()
    (root / "right").mkdir()
    rig = _charuco_rig()
    target = CharucoTarget(5, 7, 0.04, 0.02, "DICT_6X6_250")
    tex, mpp, origin = _board_texture(target, 0.04)
    rng = np.random.default_rng(11)
    centre_board = np.array([0.1, 0.14, 0.0])               # the board's centre in its own frame
    to_world, left_centre = rig.calibration.cameras[0].R.T, rig.calibration.cameras[0].centre()
    for k in range(8):
        # Facing the cameras: the OpenCV board frame close to the left camera's, tilted at random.
        Rb = to_world @ cv2.Rodrigues(rng.uniform(-0.45, 0.45, 3) * [1, 1, 0.3])[0]
        centre = left_centre + to_world @ np.array([0.1 + rng.uniform(-0.06, 0.06), rng.uniform(-0.05, 0.05),
                                                    rng.uniform(0.4, 0.6)])
        left, right = render_planar_target(rig, tex, mpp, Rb, centre - Rb @ centre_board, origin,
                                           supersample=1, noise_sigma=1.5, rng=rng)
        cv2.imwrite(str(root / "left" / f"{k:03d}.png"), left)
        cv2.imwrite(str(root / "right" / f"{k:03d}.png"), right)
    blank = np.full((480, 640, 3), 96, np.uint8)
    cv2.imwrite(str(root / "left" / "008.png"), blank)
    cv2.imwrite(str(root / "right" / "008.png"), blank)
    cv2.imwrite(str(root / "left" / "009.png"), blank)          # no right partner
    # Floor: board face up on Y = 0 (its z into the floor), its y axis along world +Z.
    Rf = np.column_stack([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
    centre = np.array([0.0, 0.0, 0.5])
    left, right = render_planar_target(rig, tex, mpp, Rf, centre - Rf @ centre_board, origin, supersample=1)
    cv2.imwrite(str(root / "floor_left.png"), left)
    cv2.imwrite(str(root / "floor_right.png"), right)
    return root, rig


def test_cli_charuco_with_floor_recovers_the_rig(charuco_set, tmp_path, capsys):
    root, rig = charuco_set
    out = tmp_path / "calib.yaml"
    code = main(["--board", "charuco", "--dict", "DICT_6X6_250", "--squares-x", "5", "--squares-y", "7",
                 "--square", "0.04", "--marker", "0.02", "--left", str(root / "left" / "*.png"),
                 "--right", str(root / "right" / "*.png"), "--out", str(out),
                 "--floor-left", str(root / "floor_left.png"), "--floor-right", str(root / "floor_right.png"),
                 "--forward", "+y"])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "dropped 008.png + 008.png: board not found in either image" in text
    assert "009.png: no right image" in text
    assert "8 of 9 pairs used" in text
    calib = load_camera_group(out)
    truth = rig.calibration
    assert calib.rms < 0.5
    assert calib.baseline() == pytest.approx(truth.baseline(), rel=0.01)
    assert np.abs(calib.cameras[0].K[:2, :] - truth.cameras[0].K[:2, :]).max() < 6.0
    R, R_true = calib.relative_pose()[0], truth.relative_pose()[0]
    angle = np.degrees(np.arccos(np.clip((np.trace(R @ R_true.T) - 1) / 2, -1, 1)))
    assert angle < 0.5
    # World from the floor board: +Y up, the cameras 0.5 m above the floor, +Z = board +y = world +Z.
    heights = calib.centres()[:, 1]
    assert heights == pytest.approx([0.5, 0.5], abs=0.01)
    left, left_true = calib.cameras[0].R, truth.cameras[0].R               # world -> left camera
    assert left[:, 1] @ left_true[:, 1] > np.cos(np.radians(0.5))
    assert left[:, 2] @ left_true[:, 2] > np.cos(np.radians(1.0))
    assert "floor from the board" in text


def test_cli_errors(tmp_path, capsys, charuco_set):
    root, _ = charuco_set
    assert main(["--board", "chessboard", "--square", "0.025", "--left", str(root / "left" / "*.png"),
                 "--right", str(root / "right" / "*.png"), "--out", str(tmp_path / "c.yaml")]) == 2
    assert "needs --cols and --rows" in capsys.readouterr().err
    assert main(["--board", "chessboard", "--cols", "9", "--rows", "6", "--square", "0.025",
                 "--left", str(tmp_path / "none*.png"), "--right", str(root / "right" / "*.png"),
                 "--out", str(tmp_path / "c.yaml")]) == 2
    assert "matches no file" in capsys.readouterr().err
    # No board anywhere: every pair dropped, named, then a clear error.
    assert main(["--board", "charuco", "--squares-x", "5", "--squares-y", "7", "--square", "0.04",
                 "--marker", "0.02", "--left", str(root / "left" / "00[89].png"),
                 "--right", str(root / "right" / "00[89].png"), "--out", str(tmp_path / "c.yaml")]) == 2
    captured = capsys.readouterr()
    assert "dropped 008.png + 008.png: board not found in either image" in captured.out
    assert "only 0 usable pairs of 1" in captured.err
    assert not (tmp_path / "c.yaml").exists()
    assert main(["--board", "charuco", "--squares-x", "5", "--squares-y", "7", "--square", "0.04",
                 "--marker", "0.02", "--left", str(root / "left" / "*.png"), "--right", str(root / "right" / "*.png"),
                 "--out", str(tmp_path / "c.yaml"), "--floor-left", str(root / "floor_left.png")]) == 2
    assert "go together" in capsys.readouterr().err


def test_pairing_by_wildcard_parts(tmp_path):
    for name in ("left01.jpg", "left02.jpg", "left03.jpg", "right01.jpg", "right03.jpg", "right04.jpg"):
        (tmp_path / name).write_bytes(b"")
    pairs, notes = pair_images(str(tmp_path / "left*.jpg"), str(tmp_path / "right*.jpg"))
    assert [(Path(a).name, Path(b).name) for a, b in pairs] == [("left01.jpg", "right01.jpg"), ("left03.jpg", "right03.jpg")]
    assert any("left02.jpg: no right image" in n for n in notes)
    assert any("right04.jpg: no left image" in n for n in notes)
    assert _glob_regex("cam[01]/img?.png").match("cam1/img7.png").groups() == ("1", "7")
