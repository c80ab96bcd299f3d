"""The sole models (motion.body.contacts.SoleModel, issue #27): where a detector's planted heel, toe
and ankle stand above the floor, the floor through the take's footprints with a tilt prior (a tilt
the feet do not determine refused), and the contacts judged above that floor. On made-up footprints
and on MediaPipe's landmarks of the renders (mediapipe/camK.npy triangulated: bench.contacts), where
the model was fitted on the walk and the dance is held out."""
from __future__ import annotations

import numpy as np
import pytest

from motion.body.contacts import (MEDIAPIPE_SOLES, SOLE_MODELS, TILT_PRIOR_DEG, ContactError, FloorPlane, contact_scores,
                                  find_floor, fit_footprints, foot_contacts, footprints)


def _tilted(xz, deg, height=0.03):
    """Y of points at horizontal places xz (M, 2) on a plane rising `deg` along +X from `height` at the origin."""
    return height + np.tan(np.radians(deg)) * xz[:, 0]


def test_footprints_spread_over_a_walk_give_their_tilt():
    rng = np.random.default_rng(3)
    a = np.linspace(0, 1.6 * np.pi, 10)
    xz = 1.25 * np.stack([np.cos(a), np.sin(a)], axis=1)            # a walked circle's footprints
    prints = np.column_stack([xz[:, 0], _tilted(xz, 3.0) + rng.normal(0, 0.005, 10), xz[:, 1]])
    floor = fit_footprints(prints)
    assert floor.tilt_fit == "plane" and floor.footprints >= 8
    assert floor.tilt_deg == pytest.approx(3.0, abs=0.4) and floor.tilt_sigma_deg < 0.5
    assert np.abs(floor.height_at(xz) - _tilted(xz, 3.0)).max() < 0.015


def test_footprints_in_place_give_no_tilt_from_their_scatter():
    """A dancer in place: six footprints 10 cm apart whose heights scatter by 2 cm would give a tilt of
    ~10 degrees; the feet do not determine one, so it is refused (level, the calibration's up) and said."""
    xz = np.array([[0.0, 0.0], [0.1, 0.0], [0.0, 0.1], [0.1, 0.1], [0.05, 0.0], [0.05, 0.1]])
    prints = np.column_stack([xz[:, 0], [0.0, 0.02, -0.01, 0.015, 0.012, -0.004], xz[:, 1]])
    floor = fit_footprints(prints)
    assert floor.tilt_fit == "prior" and floor.tilt_deg == pytest.approx(0.0, abs=1e-9)
    assert floor.offset_m == pytest.approx(np.mean(prints[:, 1]), abs=0.002)
    assert floor.tilt_sigma_deg > 1.0                                # uncertain: the prior's width, about
    assert floor.to_dict()["tilt_fit"] == "prior" and floor.to_dict()["footprints"] == 6
    # three footprints fit a plane exactly: no freedom to measure their scatter by, no tilt
    spread = np.array([[0.0, 0.0, 0.0], [1.0, 0.05, 0.0], [0.0, 0.0, 1.0]])
    assert fit_footprints(spread).tilt_fit == "prior" and fit_footprints(spread).tilt_deg == 0.0
    # the same footprints' plain plane (the rule before the footprints) tilts by their scatter
    from motion.body.contacts import fit_plane
    assert fit_plane(prints).tilt_deg > 5.0


def test_footprints_are_one_point_per_planted_stretch():
    planted = np.zeros((10, 2), bool)
    planted[1:4, 0] = planted[6:9, 0] = planted[2:8, 1] = True
    pts = np.zeros((10, 2, 3))
    pts[:, 0, 0] = np.arange(10)                                    # the left foot's X is the frame
    samples = [(planted.copy(), pts), (planted.copy(), pts + np.array([0.0, 0.1, 0.0]))]
    got = footprints(planted, samples)
    assert got.shape == (3, 3)
    np.testing.assert_allclose(got[:2, 0], [2.0, 7.0])               # each stretch's median place
    np.testing.assert_allclose(got[:, 1], 0.05)                      # the kinds' mean


def test_bad_footprints_and_models_are_clear_errors():
    with pytest.raises(ContactError, match="no planted footprint"):
        fit_footprints(np.full((3, 3), np.nan))
    with pytest.raises(ContactError, match="tilt_prior_deg"):
        fit_footprints(np.zeros((3, 3)), tilt_prior_deg=0.0)
    t = np.arange(30) / 30.0
    feet = np.zeros((30, 2, 3))
    with pytest.raises(ContactError, match="soles: expected a SoleModel"):
        foot_contacts(t, feet, feet, feet, soles="mediapipe")
    assert SOLE_MODELS["mediapipe"] is MEDIAPIPE_SOLES and TILT_PRIOR_DEG > 0


@pytest.fixture(scope="module")
def mediapipe_takes(shared_data):
    """{(clip, pair): (times, MediaPipe's feet points, the truth's points, truth contacts)}."""
    from bench.contacts import mediapipe_points, render_points, render_truth

    out = {}
    for clip in ("walk", "dance"):
        times, pts = render_points(clip)
        for pair in (("cam1", "cam2"), ("cam3", "cam4")):
            out[clip, pair] = times, mediapipe_points(clip, pair), pts, render_truth(times, pts)
    return out


@pytest.mark.parametrize("pair", [("cam1", "cam2"), ("cam3", "cam4")])
def test_the_floor_from_mediapipes_soles_on_the_walk_and_in_a_raised_tilted_world(mediapipe_takes, pair):
    """The walk (where the model's heights were fitted): within 10 mm, in the true world and raised 50 mm and
    tilted 3 degrees; the rule before the model (the landmarks taken for the sole vertices, 22 mm up): 25-35 mm."""
    from bench.contacts import floor_error_mm, raised_and_tilted

    times, p, pts, truth = mediapipe_takes["walk", pair]
    moved, true = raised_and_tilted(p)
    moved_truth, _ = raised_and_tilted(pts)
    for q, plane, where in ((p, FloorPlane.level(), pts["ankle"]), (moved, true, moved_truth["ankle"])):
        floor, _ = find_floor(times, q["ankle"], q["heel"], q["toe"])
        assert floor.source == "soles" and floor.tilt_fit == "plane"
        assert floor_error_mm(floor, plane, where, truth) < 10.0
        old, _ = find_floor(times, q["ankle"], q["heel"], q["toe"], soles=None)
        assert floor_error_mm(old, plane, where, truth) > 20.0


@pytest.mark.parametrize("pair", [("cam1", "cam2"), ("cam3", "cam4")])
def test_the_held_out_dancer_in_place_gets_no_tilt_from_her_landmarks_scatter(mediapipe_takes, pair):
    """The dance (held out): the rule before tilted the floor by 13-15 degrees from the landmarks' scatter
    (52-55 mm off); the footprints and the prior keep it within 3 degrees and half that error."""
    from bench.contacts import floor_error_mm

    times, p, pts, truth = mediapipe_takes["dance", pair]
    floor, _ = find_floor(times, p["ankle"], p["heel"], p["toe"])
    old, _ = find_floor(times, p["ankle"], p["heel"], p["toe"], soles=None)
    new_mm = floor_error_mm(floor, FloorPlane.level(), pts["ankle"], truth)
    old_mm = floor_error_mm(old, FloorPlane.level(), pts["ankle"], truth)
    assert old.tilt_deg > 10.0 and floor.tilt_deg < 3.0
    assert new_mm < 0.5 * old_mm, (new_mm, old_mm)


@pytest.mark.parametrize("pair", [("cam1", "cam2"), ("cam3", "cam4")])
def test_mediapipes_contacts_on_the_walk_with_its_own_thresholds(mediapipe_takes, pair):
    """The walk (tuning): the model's thresholds (a landmark's track scatters: its planted speed reads up to
    0.8 m/s) lift contacts' F1 over the vertices' settings by 0.04 or more. (0.05 until the outlier filter kept
    the right samples it extrapolates to: on cam3+cam4 a right toe sample kept closes a gap to 0.23 s, which this
    bench's spline then bridges over a landing it never saw, and the lift is 0.047; the graph's own contacts.csv
    are unchanged on that pair: bench/RESULTS.md "The outlier filter at a take's ends, landed".)"""
    times, p, _, truth = mediapipe_takes["walk", pair]
    new = contact_scores(foot_contacts(times, p["ankle"], p["heel"], p["toe"]).planted, truth)["f1"]
    old = contact_scores(foot_contacts(times, p["ankle"], p["heel"], p["toe"], soles=None).planted, truth)["f1"]
    assert new >= old + 0.04, (new, old)
