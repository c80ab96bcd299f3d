"""One focal length shared by cameras of one model (calibrate_from_person's same_cameras, issue #29)."""
from __future__ import annotations

import numpy as np

from motion.capture.self_calibration import calibrate_from_person, focal_from_fov, focal_groups
from tests.test_no_equipment import (F_TRUE, H, RIG, W, _relative, _rotation_deg, _stacked, demo_four_calibrated,
                                     synthetic_take)  # noqa: F401


def test_cameras_of_one_image_size_share_a_focal():
    """The demo's one model writes 1080 and 1088 rows (the codec's padding): one group; a camera of
    another size its own; without same_cameras every camera its own."""
    sizes = [(1080, 1920), (1080, 1920), (1088, 1920), (1920, 1080), (640, 480)]
    assert focal_groups(sizes, True).tolist() == [0, 0, 0, 1, 2]
    assert focal_groups(sizes, False).tolist() == [0, 1, 2, 3, 4]


def test_shared_focal_refined_toward_the_truth_on_the_synthetic_walk(synthetic_take):
    """Two identical cameras started at different focal lengths (the default's -10 % and +5 %): one
    focal comes out, for both, nearer the truth than either start, the rotation within a degree."""
    lpx, lconf, kw = _stacked(synthetic_take)
    f0 = focal_from_fov(65.0, W, H)
    res = calibrate_from_person(lpx, lconf, [(W, H)] * 2, ["a", "b"], [f0, 1.05 * F_TRUE], baseline_m=8.0,
                                same_cameras=True, **kw)
    f = res.group.focal_lengths()
    assert f[0] == f[1]
    assert abs(f[0] / F_TRUE - 1) < 0.05, f
    assert "shared" in res.focal_note
    assert _rotation_deg(_relative(RIG)[0], _relative(res.group)[0]) < 1.0


def test_demo_four_cameras_share_one_focal(shared_data):
    """The demo's four cameras are one model (the lab's focal lengths 1674-1682 px): from the 65 deg
    default, 10 % short, the shared focal comes within 2 % of every lab camera's (0.3 % measured),
    which the take alone does not determine for each camera (kept at the default)."""
    lab, res = demo_four_calibrated(shared_data, same_cameras=True)
    f = res.group.focal_lengths()
    assert np.ptp(f) == 0.0
    np.testing.assert_array_less(np.abs(f / lab.focal_lengths() - 1), 0.02)
    a, A = lab.cameras[0], res.group.cameras[0]
    for b, B in zip(lab.cameras[1:], res.group.cameras[1:]):
        assert _rotation_deg(b.R @ a.R.T, B.R @ A.R.T) < 2.5, b.name


def test_principal_points_held_at_the_centre_by_default_and_a_bad_prior_refused(synthetic_take):
    """Without principal_sigma_px the principal points stay at the image centre; with it they move
    (within a few px: the prior); a prior that is not a positive number of px is refused by name."""
    import pytest

    from motion.capture.self_calibration import pinhole
    from motion.capture.stereo import CalibrationError

    centre = pinhole(F_TRUE, W, H)[:2, 2]
    lpx, lconf, kw = _stacked(synthetic_take)
    held = calibrate_from_person(lpx, lconf, [(W, H)] * 2, ["a", "b"], [F_TRUE, F_TRUE], baseline_m=8.0, **kw)
    for c in held.group.cameras:
        np.testing.assert_allclose(c.K[:2, 2], centre)
    freed = calibrate_from_person(lpx, lconf, [(W, H)] * 2, ["a", "b"], [F_TRUE, F_TRUE], baseline_m=8.0,
                                  principal_sigma_px=2.0, **kw)
    moved = [float(np.linalg.norm(c.K[:2, 2] - centre)) for c in freed.group.cameras]
    assert max(moved) > 0.0 and max(moved) < 20.0, moved
    assert _rotation_deg(_relative(RIG)[0], _relative(freed.group)[0]) < 1.0
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(CalibrationError, match="principal points' prior must be a positive number of px"):
            calibrate_from_person(lpx, lconf, [(W, H)] * 2, ["a", "b"], [F_TRUE, F_TRUE], baseline_m=8.0,
                                  principal_sigma_px=bad, **kw)
