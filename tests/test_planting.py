"""Planted feet (motion.body.planting, ik_solver `plant`, issue #27): on made-up steps with noise whose
contacts are known, on the walk render's MediaPipe landmarks (its truth's contacts: the planted foot
slides without planting and holds with it), and through graphs/video.yaml's ik node."""
from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import stepping_feet
from motion.body.contacts import ContactError, contact_stretches, foot_contacts
from motion.body.planting import plant_feet


def _extent(p):
    return float(np.max(np.linalg.norm(p[:, None] - p[None], axis=-1)))


def test_noisy_planted_feet_hold_their_place_above_the_floor_and_ease_in_and_out():
    t, clean, planted = stepping_feet()
    rng = np.random.default_rng(7)
    noisy = clean + rng.normal(0.0, 0.006, clean.shape)
    c = foot_contacts(t, noisy)
    held = plant_feet(t, noisy, c.planted, blend_s=0.1)
    slid, kept = [], []
    for f in range(2):
        for a, b in contact_stretches(held.weight[:, f] >= 1.0):
            slid.append(_extent(noisy[a:b, f]))
            kept.append(_extent(held.feet[a:b, f]))
    assert len(kept) >= 6
    assert np.median(slid) > 0.015          # the noise slides the foot by centimetres ...
    assert max(kept) < 1e-9                 # ... held, it does not move at all
    # the anchors are where the feet stand: within 5 mm of the clean ankle, never below the planted level
    for f in range(2):
        for a, b, anchor in held.anchors[f]:
            assert np.linalg.norm(anchor - np.median(clean[a:b, f], axis=0)) < 0.005
    lvl = held.level.height_at(held.feet[..., [0, 2]])
    assert (held.feet[..., 1] >= lvl - 1e-12).all()
    assert (noisy[..., 1] < lvl - 0.005).any()      # the noise did go below it
    # eased: the weight changes by less than 0.5 a frame (3 frames of ramp at 60 Hz over 0.1 s ... 6)
    assert np.abs(np.diff(held.weight, axis=0)).max() < 0.5
    assert ((held.weight > 0) & (held.weight < 1)).any()
    # blend 0: a step from free to held
    assert np.abs(np.diff(plant_feet(t, noisy, c.planted, blend_s=0.0).weight, axis=0)).max() == 1.0
    # frames off every contact's ramp are untouched but for the floor
    free = held.weight == 0
    np.testing.assert_allclose(held.feet[free][:, [0, 2]], noisy[free][:, [0, 2]])


def test_a_foot_that_drifts_slowly_is_held_in_pieces_each_near_it_and_without_a_jump():
    """A foot planted 2 s while it slides 0.12 m (0.06 m/s, slower than the hold speed): one place
    would put it 6 cm off at the ends; in pieces (DRIFT_M) each is within its drift, joined smoothly."""
    from motion.body.planting import DRIFT_M, drift_segments

    rate = 60.0
    t = np.arange(180) / rate
    feet = np.zeros((180, 2, 3))
    feet[:, 0, 0], feet[:, 1, 0] = 0.1, -0.1
    feet[:, :, 1] = 0.1
    feet[30:150, 0, 2] = np.linspace(0.0, 0.12, 120)
    feet[150:, 0, 2] = 0.12
    planted = np.zeros((180, 2), bool)
    planted[30:150, 0] = True
    pieces = drift_segments(feet[30:150, 0], DRIFT_M)
    assert len(pieces) >= 2 and pieces[0][0] == 0 and pieces[-1][1] == 120
    held = plant_feet(t, feet, planted, blend_s=0.1, floor_clamp=False)
    assert len(held.anchors[0]) == len(pieces)
    inside = slice(30, 150)
    assert np.abs(held.feet[inside, 0] - feet[inside, 0]).max() < DRIFT_M + 1e-9
    one_place = plant_feet(t, feet, planted, blend_s=0.1, floor_clamp=False, drift_m=None)
    assert np.abs(one_place.feet[inside, 0] - feet[inside, 0]).max() > 0.05
    # no jump: from one piece to the next over plant_blend_s (6 frames here, the smoothstep's steepest
    # frame a quarter of the two places' distance, about two drifts), never in one frame
    steps = np.linalg.norm(np.diff(held.feet[:, 0], axis=0), axis=-1)
    gaps = [np.linalg.norm(b[2] - a[2]) for a, b in zip(held.anchors[0], held.anchors[0][1:])]
    assert steps.max() < 0.3 * max(gaps) and steps.max() < DRIFT_M / 1.5
    assert (held.weight[33:147, 0] > 0.99).all()     # held throughout but its ends' ramps (the pieces' weights add up)


def test_an_unseen_ankle_stays_unseen_and_bad_arguments_are_named():
    t, clean, planted = stepping_feet(120)
    feet = clean.copy()
    feet[30:40, 0] = np.nan
    held = plant_feet(t, feet, planted)
    assert np.isnan(held.feet[30:40, 0]).all() and (held.weight[30:40, 0] == 0).all()
    with pytest.raises(ContactError, match="feet"):
        plant_feet(t, feet[:, :1], planted)
    with pytest.raises(ContactError, match="planted"):
        plant_feet(t, feet, planted[:-1])
    with pytest.raises(ContactError, match="blend_s"):
        plant_feet(t, feet, planted, blend_s=-1.0)


def test_with_the_hips_a_held_target_keeps_its_ankles_reach_along_the_held_direction():
    """keep_reach: the held place turns the leg (its direction from the hip) and the ankle keypoint's
    distance from the hip stays the leg's reach (the knee's bend is the keypoints')."""
    from motion.body.planting import keep_reach

    t, clean, planted = stepping_feet()
    rng = np.random.default_rng(3)
    noisy = clean + rng.normal(0.0, 0.006, clean.shape)
    hips = clean + np.array([0.0, 0.8, 0.0]) + rng.normal(0.0, 0.01, clean.shape)   # above each ankle, moving
    c = foot_contacts(t, noisy)
    plain = plant_feet(t, noisy, c.planted)
    kept = plant_feet(t, noisy, c.planted, hips=hips)
    reach = np.linalg.norm(noisy - hips, axis=-1)
    np.testing.assert_allclose(np.linalg.norm(kept.feet - hips, axis=-1), reach, atol=1e-12)
    cos = np.einsum("nfi,nfi->nf", kept.feet - hips, plain.feet - hips) / (
        np.linalg.norm(kept.feet - hips, axis=-1) * np.linalg.norm(plain.feet - hips, axis=-1))
    assert cos.min() > 1 - 1e-12                              # on the line from the hip to the held place
    free = plain.feet == noisy
    np.testing.assert_array_equal(kept.feet[free.all(axis=-1)], noisy[free.all(axis=-1)])   # unmoved: untouched
    # a leg standing up from its foot: the reach is the height, the place across the floor still held
    moved = np.linalg.norm((plain.feet - noisy)[..., [0, 2]], axis=-1) > 0.003
    assert moved.sum() > 20
    assert np.abs((kept.feet - plain.feet)[..., [0, 2]]).max() < 0.001
    # an unseen hip keeps the target; shapes are checked
    hips[5:9, 0] = np.nan
    np.testing.assert_array_equal(keep_reach(plain.feet, noisy, hips)[5:9, 0], plain.feet[5:9, 0])
    with pytest.raises(ContactError, match="hips"):
        plant_feet(t, noisy, c.planted, hips=hips[:, :1])
    with pytest.raises(ContactError, match="keep_reach"):
        keep_reach(plain.feet[:, :1], noisy, hips)


# ---- the walk render: MediaPipe's landmarks of cam1 + cam2, the true cameras ------------------------
_MP = {"Head": (7, 8), "LeftHand": (15,), "RightHand": (16,), "LeftFoot": (27,), "RightFoot": (28,),
       "LeftShoulder": (11,), "RightShoulder": (12,), "LeftElbow": (13,), "RightElbow": (14,), "LeftHip": (23,),
       "RightHip": (24,), "LeftKnee": (25,), "RightKnee": (26,), "Nose": (0,), "LeftEar": (7,), "RightEar": (8,)}


def _render_keypoints(render, clip="walk"):
    """(times, keypoints (N, 16, 3), valid) of a render as the offline chain gives the IK: MediaPipe
    triangulated, outliers dropped, the B-spline fit; and the truth's ankles (N, 2, 3) and contacts."""
    from motion.capture.multiview import load_camera_group
    from motion.curves.outliers import detect_outliers
    from motion.curves.splines import fit_positions
    from motion.body.contacts import sole_contacts
    from motion.body.full import KEYPOINTS

    root = render / clip
    group = load_camera_group(root / "calib.yaml").subset(["cam1", "cam2"])
    idx = sorted({i for v in _MP.values() for i in v})
    lm = np.stack([np.load(root / "mediapipe" / f"{v}.npy") for v in ("cam1", "cam2")])[:, :, idx]
    tri = group.triangulate(lm[..., :2], lm[..., 3], max_reprojection_px=15.0)
    col = {i: k for k, i in enumerate(idx)}
    pts = np.stack([np.mean([tri.points[:, col[i]] for i in _MP[n]], axis=0) for n in KEYPOINTS], axis=1)
    ok = np.stack([np.all([tri.valid[:, col[i]] for i in _MP[n]], axis=0) for n in KEYPOINTS], axis=1)
    a = np.genfromtxt(root / "truth_joints.csv", delimiter=",", names=True)
    t = a["time"]
    pts = np.where(ok[..., None], pts, np.nan)
    ok = ok & ~detect_outliers(t, pts, ok)
    fitted, fit_ok = fit_positions(t, np.where(ok[..., None], pts, np.nan), ok, t)
    fitted[~fit_ok] = np.nan

    def pair(name):
        return np.stack([np.stack([a[f"{s}{name}{c}"] for c in "XYZ"], axis=1) for s in ("Left", "Right")], axis=1)
    truth_planted = sole_contacts(t, np.stack([pair("Heel"), pair("Toe")], axis=2), 0.05, 0.5)
    return t, fitted, fit_ok, pair("Ankle"), truth_planted


def _render_soles(render, t, clip="walk"):
    """(heels, toes) (N, 2, 3) of a render as the video graph carries them to the IK: MediaPipe's
    heels and foot indices (29-32) triangulated and B-spline fitted, NaN where unseen."""
    from motion.capture.multiview import load_camera_group
    from motion.curves.splines import fit_positions

    root = render / clip
    group = load_camera_group(root / "calib.yaml").subset(["cam1", "cam2"])
    lm = np.stack([np.load(root / "mediapipe" / f"{v}.npy") for v in ("cam1", "cam2")])[:, :, [29, 30, 31, 32]]
    tri = group.triangulate(lm[..., :2], lm[..., 3], max_reprojection_px=15.0)
    fitted, ok = fit_positions(t, np.where(tri.valid[..., None], tri.points, np.nan), tri.valid, t)
    fitted[~ok] = np.nan
    return fitted[:, :2], fitted[:, 2:]


# (clip, without planting at least, with planting at most, by at least): the median over the truth's
# contacts of the solved ankle's travel beyond the truth ankle's own, metres. With the held reach (the
# rule before keep_reach) 34 -> 15 mm on the walk, 7.8 -> 1.2-1.5 mm on the dance; with the keypoint's
# reach kept (the ik node's since) 34 -> 26 and 7.8 -> 7.0-7.5 mm: on these inputs (the landmarks
# triangulated directly, no graph) the ankle keypoint's distance from the hip scatters by centimetres,
# and that part of the slide stays (the graph's logged runs: bench/RESULTS.md "Planted feet: the
# knees' cost"). The walk's stance ankle rolls at about 0.3 m/s (its contacts are held in their slowest
# frames only, motion.body.planting.HOLD_SPEED_M_S); the dancer's feet stand.
SLIDES = (("walk", 0.025, 0.028, 0.006), ("dance", 0.005, 0.0078, 0.0002))


@pytest.mark.parametrize("soles", (False, True), ids=("ankles", "soles"))
@pytest.mark.parametrize("clip,off_at_least,on_at_most,by", SLIDES)
def test_on_the_renders_a_planted_foot_holds_where_without_planting_it_slides(shared_data, clip, off_at_least,
                                                                               on_at_most, by, soles):
    from motion.body.full import J, estimate_full_body, full_body_fk, solve_full_body

    t, pts, ok, truth_ankles, truth_planted = _render_keypoints(shared_data / "render", clip)
    body = estimate_full_body(pts, ok)
    k = [3, 4]                                   # LeftFoot, RightFoot in KEYPOINTS
    # soles: the contacts as the video graph finds them (MediaPipe's heels and toes, MEDIAPIPE_SOLES)
    heels, toes = _render_soles(shared_data / "render", t, clip) if soles else (None, None)
    c = foot_contacts(t, np.where(ok[:, k, None], pts[:, k], np.nan), heels, toes)
    hips = np.where(ok[:, [9, 10], None], pts[:, [9, 10]], np.nan)     # LeftHip, RightHip: the leg's reach kept
    held = plant_feet(t, pts[:, k], c.planted, hips=hips)
    planted_pts = pts.copy()
    planted_pts[:, k] = np.where(ok[:, k, None], held.feet, pts[:, k])
    ankles, knees = {}, {}
    for label, p in (("off", pts), ("on", planted_pts)):
        sol = solve_full_body(p, ok, body)           # as the ik node: the held ankle fitted as any other
        X = full_body_fk(sol.root_position, sol.rotations, body)
        ankles[label] = X[:, [J["LeftFoot"], J["RightFoot"]]]
        knees[label] = X[:, [J["LeftLeg"], J["RightLeg"]]]
    beyond = {"off": [], "on": []}
    for f in range(2):
        for a, b in contact_stretches(truth_planted[:, f]):
            if b - a < 4:
                continue
            for label in beyond:
                beyond[label].append(_extent(ankles[label][a:b, f]) - _extent(truth_ankles[a:b, f]))
    off, on = np.median(beyond["off"]), np.median(beyond["on"])
    assert len(beyond["on"]) >= 6
    assert off > off_at_least, off       # the detector's noise slides the stance foot beyond the truth's own
    assert on < on_at_most, on           # held, it travels less
    assert on < off - by
    # the held frames: the solved ankle is on the held target across the floor (X, Z) within 5 mm
    w1 = (held.weight >= 1.0) & ok[:, k]
    assert w1.sum() >= 10
    err = np.linalg.norm((ankles["on"] - held.feet)[..., [0, 2]], axis=-1)[w1]
    assert np.median(err) < 0.005, np.median(err)
    # and the knees no worse against the truth's than unplanted (issue #27): the held direction at the
    # keypoint's reach leaves the knee's bend to its keypoint (with the held reach: +1-4 mm on the walk)
    a = np.genfromtxt(shared_data / "render" / clip / "truth_joints.csv", delimiter=",", names=True)
    truth_knees = np.stack([np.stack([a[f"{s}Knee{c}"] for c in "XYZ"], axis=1) for s in ("Left", "Right")], axis=1)
    med = {label: np.nanmedian(np.linalg.norm(knees[label] - truth_knees, axis=-1), axis=0) for label in knees}
    assert (med["on"] <= med["off"] + 0.001).all(), med


def test_the_ik_node_plants_the_feet_unless_told_not_to(shared_data):
    from bus.harness import feed_edge
    from motion.body.full import J, KEYPOINTS, FullBody, full_body_fk
    from nodes.common import keypoint_frame
    import json
    from pathlib import Path

    t, pts, ok, _, _ = _render_keypoints(shared_data / "render")
    graph = Path(__file__).resolve().parents[1] / "graphs" / "video.yaml"
    msgs = [keypoint_frame(KEYPOINTS, t[i:i + 40], pts[i:i + 40], ok[i:i + 40]) for i in range(0, len(t), 40)]
    feet = {}
    for plant in (True, False):
        run = feed_edge(graph, "ik", {"keypoints": msgs}, params={"plant": plant})
        assert run.returncode == 0, run.log[-2000:]
        out = run.outputs["body"]
        body = FullBody.from_dict(json.loads(out[0].body)["full_body"])
        X = full_body_fk(np.concatenate([m.root_position for m in out]), np.concatenate([m.rotations for m in out]), body)
        feet[plant] = X[:, [J["LeftFoot"], J["RightFoot"]]]
        assert ("plant:" in run.log) == plant
    c = foot_contacts(t, np.where(ok[:, [3, 4], None], pts[:, [3, 4]], np.nan))
    held = plant_feet(t, pts[:, [3, 4]], c.planted)
    # across the floor (X, Z): the leg's reach (mostly up and down in a stance) is the keypoints' (keep_reach)
    steps = {p: np.linalg.norm(np.diff(feet[p][..., [0, 2]], axis=0), axis=-1)[(held.weight[1:] >= 1) & (held.weight[:-1] >= 1)]
             for p in feet}
    assert np.median(steps[False]) > 0.002          # frame to frame, the unplanted stance ankle wanders
    assert np.median(steps[True]) < 0.5 * np.median(steps[False])


def test_the_default_blend_eases_a_held_place_in_and_out_without_a_jolt():
    """A held foot's target jumps to its anchor and back over the blend: over 0.1 s (3 frames at 30 fps)
    that is a jolt where the foot creeps while planted (the dance's feet jittered 2-2.4x the truth's);
    the default (BLEND_S, chosen on the walk render) spreads it over 7-8 frames."""
    from motion.body.planting import BLEND_S

    t = np.arange(180) / 30.0
    feet = np.zeros((180, 2, 3))
    feet[..., 0] = 0.08 * t[:, None]           # a dancer's feet creeping 8 cm/s along the floor, never lifted
    feet[:, 1, 2] = 0.3
    planted = (np.arange(180) % 30 < 20)[:, None] & np.ones(2, bool)    # 20 frames planted, 10 not, in turn

    def jolt(blend_s):
        held = plant_feet(t, feet, planted, blend_s=blend_s, floor_clamp=False, hold_speed_m_s=None, drift_m=None)
        return float(np.sqrt(np.mean(np.sum(np.diff(held.feet, 2, axis=0) ** 2, axis=-1))))

    from nodes.ik_solver import IkSolver

    assert BLEND_S >= 0.2 and IkSolver.params["plant_blend_s"].default == BLEND_S    # the node's default is it
    assert jolt(BLEND_S) < 0.4 * jolt(0.1), (jolt(BLEND_S), jolt(0.1))


def test_the_benchs_blend_is_the_shortest_meeting_the_walks_targets():
    from bench.planting import BLENDS, choose_blend

    def row(clip, travel, soles=True):
        return {"clip": clip, "soles": soles,
                "blends": {str(b): {"travel_median": t, "sink_median": 1.0} for b, t in zip(BLENDS, travel)}}

    walk = [row("walk", [12, 11, 10.5, 9.7, 8, 5, 2]), row("walk", [3, 3, 3, 3, 2, 1, 0])]
    assert choose_blend(walk) == 0.25
    # the held-out clip and a log without the soles' contacts do not choose
    assert choose_blend(walk + [row("dance", [20] * 7), row("walk", [30] * 7, soles=False)]) == 0.25
    assert choose_blend([row("walk", [30] * 7)]) == BLENDS[-1]
