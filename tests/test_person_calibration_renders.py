"""Calibration from the person against the rendered truth (../shared/data/render; skipped without
it): the walk's four cameras together from their precomputed MediaPipe landmarks with the focal
lengths estimated (they were the 65-degree default, 19-26 % off, and cam3's PnP refused), the
dancer in place refused for a focal length the take does not determine, and `tools.calibrate
person` on the walk's four videos. The figures against the targets: bench/RESULTS.md "No
equipment: renders"; the bounds here are the figures' with a margin."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bench.no_equipment import calib_against_truth, render_take
from bench.renders import CAMERAS
from motion.capture.multiview import load_camera_group
from motion.capture.self_calibration import DEFAULT_FOV_DEG, FOCAL_SEARCH_FOV_DEG, calibrate_from_person, focal_from_fov
from motion.capture.stereo import CalibrationError

ROOT = Path(__file__).resolve().parents[1]


def _render(shared_data, clip):
    root = shared_data / "render"
    if not (root / clip / "mediapipe").is_dir():
        pytest.skip(f"the {clip} render is not at {root / clip}")
    return root


def _calibrate(root, clip, names=CAMERAS, **scale):
    truth, lpx, lconf, sizes, kw = render_take(clip, root, names)
    prior = [focal_from_fov(DEFAULT_FOV_DEG, *sz) for sz in sizes]
    res = calibrate_from_person(lpx, lconf, sizes, list(names), prior, focal_search=FOCAL_SEARCH_FOV_DEG,
                                **(scale or {"baseline_m": truth.baseline(0, 1)}), **kw)
    return truth, res


def test_the_walks_four_cameras_with_their_focal_lengths_estimated(shared_data):
    truth, res = _calibrate(_render(shared_data, "walk"), "walk")
    s = calib_against_truth(truth, res.group)
    assert max(s["rotation_deg"]) < 1.2, s
    assert max(s["baseline_dir_deg"]) < 2.0, s
    assert max(abs(f) for f in s["focal"]) < 0.08, s            # from 19-26 % off (the default)
    assert max(abs(x) for x in s["scale"]) < 0.02, s
    assert "focal lengths estimated" in res.focal_note
    assert np.all(res.reprojection_px < 3.0) and res.bone_stretch < 0.03


def test_a_person_in_place_does_not_determine_the_focal(shared_data):
    """The dance (in place, a long lens): refused, saying why and what to give."""
    with pytest.raises(CalibrationError, match="does not determine its focal length.*--fov.*--focal-px"):
        _calibrate(_render(shared_data, "dance"), "dance")


def test_tools_calibrate_person_on_the_walks_four_videos(shared_data, tmp_path):
    root = _render(shared_data, "walk")
    videos = root / "walk" / "videos"
    out = tmp_path / "calib.yaml"
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-m", "tools.calibrate", "person",
                        *sum((["--video", f"{c}={videos / c}.mp4"] for c in CAMERAS), []), "--height", "1.7",
                        "--out", str(out)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    assert "focal lengths estimated" in r.stdout and "the bones stretch" in r.stdout
    group = load_camera_group(out)
    truth = load_camera_group(root / "walk" / "calib.yaml")
    assert group.names == list(CAMERAS)
    s = calib_against_truth(truth, group)
    assert max(s["rotation_deg"]) < 1.2 and max(abs(f) for f in s["focal"]) < 0.08, s
    # --height as the top of the head (the person's mask): +2.4-3.2 % (the ear rule +16.5-17.4 %).
    assert "as the top of the head (the silhouette in 4 views" in r.stdout, r.stdout
    assert max(abs(x) for x in s["scale"]) < 0.05, s


def test_the_adjustment_is_unbiased_and_the_walks_error_is_the_detectors(shared_data):
    """Started at the true cameras: with the truth's own points projected (1 px noise) the adjustment
    stays within 0.1 deg and 1 % (with the principal points at the image centre 0.5-0.7 deg); with MediaPipe's keypoints it runs 0.4-1 deg off, to where it runs from
    the search (bench/RESULTS.md "No equipment: the whole body with the person's calibration")."""
    from bench.truth import load_truth
    from motion.capture.pose import left_right_of_views, swap_limb_points
    from motion.capture.self_calibration import FOCAL_SEARCH_SIGMA, _adjust, _group, pinhole

    root = _render(shared_data, "walk")
    truth, lpx, lconf, sizes, kw = render_take("walk", root, CAMERAS)
    Ks = [pinhole(c.K[0, 0], *sz) for c, sz in zip(truth.cameras, sizes)]
    Rs, ts = [c.R for c in truth.cameras], [c.t for c in truth.cameras]

    def adjusted(px, conf, ok, K0):
        K2, R2, t2, *_ = _adjust(px, conf, ok, K0, Rs, ts, sizes, True, 5.0, 100, FOCAL_SEARCH_SIGMA)
        return calib_against_truth(truth, _group(list(CAMERAS), K2, R2, t2, sizes))

    points = load_truth(root / "walk")
    tp = truth.project(points) + np.random.default_rng(0).normal(0.0, 1.0, (4,) + points.shape[:2] + (2,))
    ones = np.ones(tp.shape[:3])
    exact = adjusted(tp, ones, ones.astype(bool), [c.K for c in truth.cameras])
    assert max(exact["rotation_deg"]) < 0.1 and max(abs(f) for f in exact["focal"]) < 0.01, exact
    # The principal points at the image centre, as the calibration takes them (calib.yaml's are 2-4 px
    # off it): the exact points' relative rotations run past 0.5 deg (0.56, 0.21, 0.52), the focal stays.
    centred = adjusted(tp, ones, ones.astype(bool), Ks)
    assert 0.5 < max(centred["rotation_deg"]) < 0.7 and max(abs(f) for f in centred["focal"]) < 0.01, centred
    lr = left_right_of_views(truth, kw["effectors_px"], kw["effectors_conf"], kw["keypoints_px"], kw["keypoints_conf"])
    px, conf = swap_limb_points(lpx, np.nan_to_num(lconf), lr.swapped)
    detector = adjusted(px, conf, (conf >= 0.5) & np.isfinite(px).all(-1), Ks)
    assert 0.4 < max(detector["rotation_deg"]) < 1.2, detector


def test_posture_finds_the_walks_upright_moments_and_none_in_the_dance(shared_data):
    """The truth's joints: the walker's knees both near straight every half stride with the trunk
    upright (the worse knee 9 deg at the straightest); the dancer's never (36 deg)."""
    from bench.truth import load_truth
    from motion.capture.self_calibration import MIN_UPRIGHT_FRAMES, posture

    root = _render(shared_data, "walk")
    _render(shared_data, "dance")
    walk = posture(load_truth(root / "walk")[:, :13])
    dance = posture(load_truth(root / "dance")[:, :13])
    assert walk.upright.sum() >= 10 * MIN_UPRIGHT_FRAMES and np.nanmin(walk.knee_bend_deg) < 15
    assert not dance.upright.any() and np.nanmin(dance.knee_bend_deg) > 30


def test_height_refused_where_the_person_is_never_upright(shared_data):
    """--height on the dance (never upright: even the true cameras measure her 7.3 % short) is refused,
    saying why and what to give instead; the same take with --baseline calibrates, and the walk with
    --height does (the true focal lengths given, the precomputed landmarks)."""
    root = _render(shared_data, "dance")
    _render(shared_data, "walk")
    truth, lpx, lconf, sizes, kw = render_take("dance", root, CAMERAS)
    focal = list(truth.focal_lengths())
    with pytest.raises(CalibrationError, match=r"--height 1\.7: the person is never upright in the take \(0 of "
                                               r".*knees bend 3\d deg.*Give --baseline.*standing or walking upright"):
        calibrate_from_person(lpx, lconf, sizes, list(CAMERAS), focal, height_m=1.7, **kw)
    res = calibrate_from_person(lpx, lconf, sizes, list(CAMERAS), focal, baseline_m=truth.baseline(0, 1), **kw)
    assert res.bone_stretch < 0.05 and "baseline" in res.scale_note
    measured = calibrate_from_person(lpx, lconf, sizes, list(CAMERAS), focal, height_m=1.7, require_upright=False, **kw)
    assert "height" in measured.scale_note           # the benches can still measure what it would give
    truth, lpx, lconf, sizes, kw = render_take("walk", root, CAMERAS)
    walk = calibrate_from_person(lpx, lconf, sizes, list(CAMERAS), list(truth.focal_lengths()), height_m=1.7, **kw)
    assert max(abs(x) for x in calib_against_truth(truth, walk.group)["scale"]) < 0.2     # the ear rule: +15-20 %


def test_stance_finds_the_walks_planted_ankles(shared_data):
    """The slowest frames of the truth's ankle tracks (_stance, what the adjustment's floor term takes as
    planted) are the low ones: near the floor, where the swing frames are not."""
    from bench.truth import load_truth
    from motion.capture.self_calibration import FEET, _stance

    points = load_truth(_render(shared_data, "walk") / "walk")
    for foot in FEET:
        track = points[:, foot]
        planted = _stance(track)
        assert 0.3 < planted.mean() < 0.5
        # Planted: within 3 cm of the foot's lowest; the others reach higher.
        low = track[:, 1] - np.min(track[:, 1])
        assert np.median(low[planted]) < 0.03 < np.percentile(low[~planted], 75), (low[planted], low[~planted])


def test_the_floor_term_puts_the_planted_soles_on_one_plane(shared_data):
    """Started at the true cameras with MediaPipe's keypoints and the heels and toes: the floor term
    (soles) brings the planted ankles, heels and toes onto one plane each (their spread about it shrinks)
    while the cameras stay where the keypoints put them."""
    from motion.capture.pose import left_right_of_views, swap_limb_points
    from motion.capture.self_calibration import (FEET, FOCAL_SEARCH_SIGMA, HEELS_AND_TOES, SOLE_KIND, _adjust,
                                                 _extra_keypoints, _group, _stance, pinhole)

    root = _render(shared_data, "walk")
    truth, lpx, lconf, sizes, kw = render_take("walk", root, CAMERAS)
    Ks = [pinhole(c.K[0, 0], *sz) for c, sz in zip(truth.cameras, sizes)]
    Rs, ts = [c.R for c in truth.cameras], [c.t for c in truth.cameras]
    lr = left_right_of_views(truth, kw["effectors_px"], kw["effectors_conf"], kw["keypoints_px"], kw["keypoints_conf"])
    px, conf = swap_limb_points(lpx, np.nan_to_num(lconf), lr.swapped)
    epx, econf = _extra_keypoints(kw["keypoints_px"], kw["keypoints_conf"], lr.swapped, HEELS_AND_TOES)
    px, conf = np.concatenate([px, epx], axis=2), np.concatenate([conf, econf], axis=2)
    ok = (conf >= 0.5) & np.isfinite(px).all(-1)
    soles = [(p, 0) for p in FEET] + [(13 + i, SOLE_KIND[n]) for i, (n, _) in enumerate(HEELS_AND_TOES)]

    def spread_and_cameras(soles_):
        K2, R2, t2, X, *_ = _adjust(px, conf, ok, Ks, Rs, ts, sizes, True, 5.0, 100, FOCAL_SEARCH_SIGMA, soles_)
        ankles = np.concatenate([X[_stance(X[:, p]), p] for p in FEET])
        ankles = ankles[np.isfinite(ankles).all(axis=1)]
        centred = ankles - ankles.mean(axis=0)
        normal = np.linalg.svd(centred, full_matrices=False)[2][2]
        spread = float(np.median(np.abs(centred @ normal)))
        return spread, calib_against_truth(truth, _group(list(CAMERAS), K2, R2, t2, sizes))

    without, cams_without = spread_and_cameras(None)
    with_floor, cams_with = spread_and_cameras(soles)
    assert with_floor < 0.7 * without, (with_floor, without)
    assert np.allclose(cams_with["rotation_deg"], cams_without["rotation_deg"], atol=0.15), (cams_with, cams_without)
    assert max(cams_with["rotation_deg"]) < 1.2, cams_with


def test_principal_points_freed_found_from_exact_points_not_from_the_detectors(shared_data):
    """The principal points adjusted about the image centre (principal_sigma_px 3), started at the
    true cameras with the centre: with the truth's own points projected (1 px noise) the walk's motion
    finds them (nearer calib.yaml's than the centre is, the rotations within 0.3 deg, from 0.56 held at
    the centre); with MediaPipe's keypoints they run off (a camera's > 8 px from the truth's, where the
    centre is 2-5 px) and the rotations come out worse than held at the centre: the detector's offsets
    between views hide them (bench/RESULTS.md "No equipment: the principal points in the bundle
    adjustment")."""
    from bench.truth import load_truth
    from motion.capture.pose import left_right_of_views, swap_limb_points
    from motion.capture.self_calibration import FOCAL_SEARCH_SIGMA, _adjust, _group, pinhole

    root = _render(shared_data, "walk")
    truth, lpx, lconf, sizes, kw = render_take("walk", root, CAMERAS)
    Ks = [pinhole(c.K[0, 0], *sz) for c, sz in zip(truth.cameras, sizes)]
    Rs, ts = [c.R for c in truth.cameras], [c.t for c in truth.cameras]
    centre_off = [float(np.linalg.norm(c.K[:2, 2] - K[:2, 2])) for c, K in zip(truth.cameras, Ks)]

    def adjusted(px, conf, ok, sigma):
        K2, R2, t2, *_ = _adjust(px, conf, ok, Ks, Rs, ts, sizes, True, 5.0, 100, FOCAL_SEARCH_SIGMA,
                                 principal_sigma_px=sigma)
        return calib_against_truth(truth, _group(list(CAMERAS), K2, R2, t2, sizes))

    points = load_truth(root / "walk")
    tp = truth.project(points) + np.random.default_rng(0).normal(0.0, 1.0, (4,) + points.shape[:2] + (2,))
    ones = np.ones(tp.shape[:3])
    exact = adjusted(tp, ones, ones.astype(bool), 3.0)
    assert max(exact["rotation_deg"]) < 0.3, exact
    assert np.mean(exact["principal_px"]) < 0.6 * np.mean(centre_off), (exact, centre_off)
    lr = left_right_of_views(truth, kw["effectors_px"], kw["effectors_conf"], kw["keypoints_px"], kw["keypoints_conf"])
    px, conf = swap_limb_points(lpx, np.nan_to_num(lconf), lr.swapped)
    ok = (conf >= 0.5) & np.isfinite(px).all(-1)
    held, freed = adjusted(px, conf, ok, None), adjusted(px, conf, ok, 3.0)
    assert max(freed["principal_px"]) > 8.0 and max(centre_off) < 5.0, (freed, centre_off)
    assert max(freed["rotation_deg"]) > max(held["rotation_deg"]) + 0.1, (freed, held)


def test_the_calibration_says_how_well_the_take_determines_each_camera(shared_data):
    """The rotation spread (_rotation_spread_deg: the adjustment's covariance, the points marginalised,
    the residuals' frame-to-frame correlation counted): the walk through the space determines its
    cameras' rotations to under 1 deg, the dancer in place (a 1 m space, a long lens) only to 2-6 deg,
    and says so; each take's actual errors against calib.yaml are of the size it says (the true focal
    lengths given; bench/RESULTS.md "No equipment: why the dance's cameras are ten times worse")."""
    root = _render(shared_data, "walk")
    _render(shared_data, "dance")
    spreads = {}
    for clip in ("walk", "dance"):
        truth, lpx, lconf, sizes, kw = render_take(clip, root, CAMERAS)
        res = calibrate_from_person(lpx, lconf, sizes, list(CAMERAS), list(truth.focal_lengths()),
                                    baseline_m=truth.baseline(0, 1), **kw)
        err = np.array(calib_against_truth(truth, res.group)["rotation_deg"])
        sd = res.rotation_spread_deg
        assert sd.shape == (4,) and sd[0] == 0.0 and np.all(sd[1:] > 0), sd
        # The errors are of the size the spread says: none beyond 3 sd, and not all far inside it.
        assert np.all(err < 3 * sd[1:] + 0.5) and np.sqrt(np.mean(err ** 2)) > 0.3 * np.sqrt(np.mean(sd[1:] ** 2)), (clip, err, sd)
        spreads[clip] = (sd[1:], res.spread_note)
    walk, dance = spreads["walk"], spreads["dance"]
    assert walk[0].max() < 1.0 and walk[1] == "", walk
    assert dance[0].min() > 2.0 and dance[0].max() < 6.0, dance
    assert "a person in one place" in dance[1] and "walk through the space" in dance[1], dance
    assert dance[0].min() > 4 * walk[0].max(), (walk, dance)
