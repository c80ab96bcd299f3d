"""Per-edge integration tests of the whole-body path of graphs/video.yaml, on the Pose2Sim demo.

Each stage runs alone in a real process (bus.harness.feed_edge), fed what its upstream node really
sends (the previous edge's output): triangulate (detector pose) on cam01 + cam02's MediaPipe
keypoints -> outlier_filter -> scaler -> length_check -> spline_fitter on KeypointFrames (K = 16:
the five effectors, then the whole-body points) -> ik_solver (body: full) -> limit_filter on
BodyPoseFrames. Each output is checked against the motion.* function the node wraps, and a
keypoint missing in a frame is held and flagged, never zero. Skips without ../shared.
"""
from __future__ import annotations

import numpy as np
import pytest

from bus.harness import feed_edge
from motion.body.model import EFFECTORS
from msgs import Flag
from msgs.types import CameraKeypoints
from tests.conftest import ROOT

GRAPH = ROOT / "graphs" / "video.yaml"
PAIR = ("cam01", "cam02")


def cat(msgs, name):
    return np.concatenate([np.asarray(getattr(m, name)) for m in msgs])


def camera_messages(track, camera: str, fps: float = 60.0) -> list[CameraKeypoints]:
    """A detector's messages for a PoseTrack (what pose_detector publishes, one frame each)."""
    from motion.capture.pose import LOW_CONFIDENCE, OK

    out = []
    for i in range(len(track)):
        seen = np.isfinite(track.keypoints_px[i]).all(-1)
        out.append(CameraKeypoints(
            stamp=i / fps, stamps=np.array([i / fps]), frame_index=np.array([i]), camera=camera,
            source=f"{camera}.mp4", image_width=track.image_size[0], image_height=track.image_size[1],
            effectors_px=track.effectors_px[i][None], effectors_conf=track.effectors_conf[i][None].astype(np.float32),
            effectors_reason=track.effectors_reason[i][None], keypoint_names=list(track.keypoint_names),
            keypoints_px=track.keypoints_px[i][None], keypoints_conf=track.keypoints_conf[i][None].astype(np.float32),
            keypoints_reason=np.where(seen, OK, LOW_CONFIDENCE).astype(np.uint8)[None]))
    return out


@pytest.fixture(scope="module")
def demo(shared_data, tmp_path_factory):
    from tests.demo_data import demo_cameras, demo_tracks

    calib = tmp_path_factory.mktemp("whole-body") / "calib.yaml"
    demo_cameras(shared_data).save(calib)
    tracks = demo_tracks(shared_data)
    return {"calib": str(calib), "left": camera_messages(tracks[PAIR[0]], "left"),
            "right": camera_messages(tracks[PAIR[1]], "right")}


def edge(node, messages, **params):
    run = feed_edge(GRAPH, node, messages, params=params, timeout_s=180)
    assert run.returncode == 0, run.log[-4000:]
    return run


@pytest.fixture(scope="module")
def triangulated(demo):
    return edge("triangulate", {"left": demo["left"], "right": demo["right"]}, calibration=demo["calib"],
                cameras=list(PAIR))


@pytest.fixture(scope="module")
def outliers(triangulated):
    return edge("outliers", {"keypoints": triangulated.outputs["keypoints"]})


@pytest.fixture(scope="module")
def scaled(outliers):
    return edge("scaler", {"keypoints": outliers.outputs["keypoints"]})


@pytest.fixture(scope="module")
def checked(scaled):
    return edge("lengths", {"keypoints": scaled.outputs["keypoints"]})


@pytest.fixture(scope="module")
def fitted(checked):
    return edge("spline", {"keypoints": checked.outputs["keypoints"]})


@pytest.fixture(scope="module")
def solved(fitted):
    return edge("ik", {"keypoints": fitted.outputs["keypoints"]})


def test_triangulate_publishes_the_whole_body_beside_the_effectors(triangulated):
    from motion.formats.keypoints import ALL_KEYPOINTS as KEYPOINTS     # the heels and toes too

    kp, eff = triangulated.outputs["keypoints"], triangulated.outputs["effectors"]
    assert len(kp) == len(eff) == 100
    assert list(kp[0].names) == list(KEYPOINTS)
    pos, valid = cat(kp, "positions"), cat(kp, "valid")
    # The five are the effectors output, exactly; the rest are triangulated in most frames.
    np.testing.assert_array_equal(pos[:, :5], cat(eff, "positions"))
    np.testing.assert_array_equal(valid[:, :5], cat(eff, "valid"))
    assert valid[:, 5:].mean() > 0.8, valid[:, 5:].mean(axis=0)
    # Missing is NaN and flagged, never zero.
    assert np.isnan(pos[~valid]).all() and (cat(kp, "flags")[~valid] == Flag.MISSING).all()
    assert not (pos[valid] == 0).all(axis=-1).any()
    # A person: the upper arm and thigh of a human size (the issue: about 0.28 and 0.39 m).
    names = list(KEYPOINTS)
    upper = np.linalg.norm(pos[:, names.index("LeftShoulder")] - pos[:, names.index("LeftElbow")], axis=-1)
    thigh = np.linalg.norm(pos[:, names.index("LeftHip")] - pos[:, names.index("LeftKnee")], axis=-1)
    assert 0.2 < np.nanmedian(upper) < 0.36 and 0.3 < np.nanmedian(thigh) < 0.5
    assert "whole-body points triangulated per frame: LeftShoulder" in triangulated.log


def test_outlier_filter_is_detect_outliers_over_every_point(triangulated, outliers):
    from motion.curves.outliers import detect_outliers

    src = triangulated.outputs["keypoints"]
    out = outliers.outputs["keypoints"]
    t = cat(out, "stamps")
    expected = detect_outliers(t, cat(src, "positions"), cat(src, "valid"))
    np.testing.assert_array_equal(cat(out, "flags") == Flag.OUTLIER, expected)
    np.testing.assert_array_equal(cat(out, "valid"), cat(src, "valid") & ~expected)
    # The five go out on effectors too, the same values.
    np.testing.assert_array_equal(cat(outliers.outputs["effectors"], "flags"), cat(out, "flags")[:, :5])


def test_scaler_turns_every_point_and_measures_the_full_body(outliers, scaled):
    from motion.body.full import FullBody, estimate_full_body
    from motion.body.joint_centres import model_for_source, take_joint_centres
    from motion.body.model import rotation_about_y
    from nodes.common import full_body_of, parse_body

    src, out = outliers.outputs["keypoints"], scaled.outputs["keypoints"]
    body = parse_body(out[0].character)
    R = rotation_about_y(body["heading_deg"])
    pos_in, valid = cat(src, "positions"), cat(src, "valid")
    # the detector's hips and knees moved to the joints' centres first (the scaler's joint_centres: auto),
    # offline on the take's pelvis
    model = model_for_source("auto", src[0].source)
    assert not model.identity and body["joint_centres"] == model.name
    pos_in, _ = take_joint_centres(pos_in, valid, list(src[0].names), model)
    np.testing.assert_allclose(cat(out, "positions")[valid], (pos_in @ R.T)[valid], atol=1e-12)
    full = full_body_of(body)
    assert isinstance(full, FullBody)
    expect = estimate_full_body(pos_in @ R.T, valid, list(src[0].names))
    for k in FullBody.length_fields():
        assert getattr(full, k) == pytest.approx(getattr(expect, k))
    # The person's own limbs (the issue: the five-point body read 0.35 / 0.48 m for them).
    assert 0.22 < full.left_upper_arm < 0.33 and 0.3 < full.left_thigh < 0.46
    assert "full body: " in scaled.log


def test_length_check_judges_every_bone(scaled, checked):
    from motion.body.lengths import HIP_FACING_DEG, bone_lengths_of_body, check_bone_lengths
    from nodes.common import full_body_of, parse_body

    src, out = scaled.outputs["keypoints"], checked.outputs["keypoints"]
    bones = bone_lengths_of_body(full_body_of(parse_body(src[0].character)))
    pos, valid = cat(src, "positions"), cat(src, "valid")
    flags = cat(out, "flags")
    # graphs/video.yaml's length_check: facing_widths, so the hips' width judged by the facing
    off, _ = check_bone_lengths(pos, valid, list(src[0].names), bones, 0.25, 0.0, HIP_FACING_DEG)
    # Every bone-rejected point is flagged LENGTH (the noise floor may spare a borderline one).
    assert (flags[:, 5:][off[:, 5:]] == Flag.LENGTH).all() or not off[:, 5:].any()
    assert not cat(out, "valid")[flags == Flag.LENGTH].any()
    # Most of the body survives the check.
    assert cat(out, "valid")[:, 5:].mean() > 0.7


def test_length_check_judges_the_hips_line_by_the_facing_when_asked(scaled, checked):
    """length_check's facing_line_deg (off in every graph): the hips whose line lies more than that from
    the person's left of the facing are rejected (flag LENGTH) on top of graphs/video.yaml's checks, and
    nothing else changes (motion.body.lengths.widths_against_facing)."""
    from motion.body.lengths import FACING_WIDTHS, widths_against_facing

    lined = edge("lengths", {"keypoints": scaled.outputs["keypoints"]}, facing_line_deg=30.0)
    names = list(scaled.outputs["keypoints"][0].names)
    before, after = cat(checked.outputs["keypoints"], "valid"), cat(lined.outputs["keypoints"], "valid")
    turned = widths_against_facing(cat(checked.outputs["keypoints"], "positions"), before, names, FACING_WIDTHS, 30.0)
    assert turned.any(), "the demo has no hips 30 degrees off the facing to judge"
    np.testing.assert_array_equal(after, before & ~turned)
    assert (cat(lined.outputs["keypoints"], "flags")[turned] == Flag.LENGTH).all()
    assert "hips turned against the facing" in lined.log


def test_spline_fitter_fits_every_point(checked, fitted):
    from bus.graph import load_graph
    from motion.curves.splines import fit_positions

    src, out = checked.outputs["keypoints"], fitted.outputs["keypoints"]
    t = cat(src, "stamps")
    params = load_graph(GRAPH).nodes["spline"].params
    cutoff = params.get("cutoff_hz") or None   # the graph's (0: GCV)
    assert params.get("robust_k", 0) > 0       # the graph's Huber weights (the node passes them on)
    expect, ok = fit_positions(t, cat(src, "positions"), cat(src, "valid"), t, max_gap_s=0.5, smoothing="gcv",
                               cutoff_hz=cutoff, robust_k=params["robust_k"])
    np.testing.assert_array_equal(cat(out, "valid"), ok)
    np.testing.assert_allclose(cat(out, "positions")[ok], expect[ok], atol=1e-9)
    np.testing.assert_array_equal(cat(fitted.outputs["effectors"], "positions"), cat(out, "positions")[:, :5])


def test_ik_solves_the_full_body_and_limits_refit_it(fitted, solved):
    from motion.body.full import HUMANOID_JOINTS, full_body_fk, limit_and_refit_full, solve_full_body
    from nodes.common import full_body_of, parse_body

    src, out = fitted.outputs["keypoints"], solved.outputs["body"]
    assert not solved.outputs["joints"]
    assert list(out[0].joints) == list(HUMANOID_JOINTS)
    full = full_body_of(parse_body(src[0].character))
    # ik_solver's default: the feet not planted (tests/test_planting.py runs the node with plant on)
    sol = solve_full_body(cat(src, "positions"), cat(src, "valid"), full, list(src[0].names))
    np.testing.assert_allclose(cat(out, "rotations"), sol.rotations, atol=1e-9)
    np.testing.assert_allclose(cat(out, "root_position"), sol.root_position, atol=1e-12)
    # FK of the solution puts the hands where the fitted keypoints are (the lengths held).
    X = full_body_fk(sol.root_position, sol.rotations, full)
    hand = np.linalg.norm(X[:, HUMANOID_JOINTS.index("LeftHand")] - cat(src, "positions")[:, 1], axis=-1)
    assert np.nanmedian(hand) < 0.03
    lim = edge("limits", {"body": out})
    rot, valid, flags = limit_and_refit_full(cat(out, "stamps"), cat(out, "rotations"), cat(out, "valid"),
                                             max_gap_s=0.25)
    np.testing.assert_allclose(cat(lim.outputs["body"], "rotations"), rot, atol=1e-9)
    checked_flags = cat(lim.outputs["checked_body"], "flags")
    np.testing.assert_array_equal(checked_flags == Flag.JOINT_LIMIT, flags == Flag.JOINT_LIMIT)


def test_a_keypoint_missing_in_frames_is_held_and_flagged_never_zero(fitted):
    """The left elbow lost for 10 frames mid-take: the arm still reaches the wrist with its bend plane
    held from the frames around (motion.body.full's rule), its joints flagged MISSING and invalid there,
    no angle zero, every frame published; the elbow it puts there stays near the one that was removed."""
    from motion.body.full import HUMANOID_JOINTS, full_body_fk
    from nodes.common import full_body_of, keypoint_frame, parse_body

    msgs = fitted.outputs["keypoints"]
    names = list(msgs[0].names)
    pos, valid, conf, flags = (cat(msgs, k).copy() for k in ("positions", "valid", "confidence", "flags"))
    t = cat(msgs, "stamps")
    gap = slice(40, 50)
    e = names.index("LeftElbow")
    removed = pos[gap, e].copy()
    valid[gap, e] = False
    pos[gap, e] = np.nan
    flags[gap, e] = Flag.MISSING
    feed = [keypoint_frame(names, t[i:i + 20], pos[i:i + 20], valid[i:i + 20], conf[i:i + 20], flags[i:i + 20],
                           msgs[0].scale, msgs[0].source, msgs[0].character) for i in range(0, len(t), 20)]
    out = edge("ik", {"keypoints": feed}).outputs["body"]
    rot, ok, fl = cat(out, "rotations"), cat(out, "valid"), cat(out, "flags")
    assert len(rot) == len(t) and np.isfinite(rot).all()
    arm = HUMANOID_JOINTS.index("LeftArm")
    assert not ok[gap, arm].any() and (fl[gap, arm] == Flag.MISSING).all()
    assert ok[:gap.start, arm].any() and not (rot[gap, arm] == 0).all(axis=-1).any()
    X = full_body_fk(cat(out, "root_position"), rot, full_body_of(parse_body(msgs[0].character)))
    elbow = np.linalg.norm(X[gap, HUMANOID_JOINTS.index("LeftForeArm")] - removed, axis=-1)
    assert np.nanmax(elbow) < 0.10, elbow


def test_scaler_takes_the_full_body_from_an_actor_file(outliers, scaled, tmp_path):
    """An earlier take's actor.yaml (the actor's fields and its `full_body:` section, as csv_sink
    writes it) gives the scaler both bodies: nothing is estimated, the messages carry the file's."""
    import yaml

    from motion.body.actor import character_yaml
    from nodes.common import full_body_of, parse_body

    body = parse_body(scaled.outputs["keypoints"][0].character)
    path = tmp_path / "actor.yaml"
    path.write_text(character_yaml(body["actor"]) + yaml.safe_dump({"full_body": body["full_body"]}))
    run = edge("scaler", {"keypoints": outliers.outputs["keypoints"]}, actor=str(path))
    got = parse_body(run.outputs["keypoints"][0].character)
    assert full_body_of(got) == full_body_of(body)
    assert "full body: " not in run.log and "actor: " not in run.log       # nothing estimated


def test_ik_live_frame_by_frame_is_the_whole_take(fitted, solved):
    """ik_solver live (one frame a message, the previous pose carried: solve_full_body's previous)
    gives the offline solve's pose wherever a joint is solved (a held one differs only where the
    offline solve holds it from a later frame, which live has not seen yet)."""
    from nodes.common import keypoint_frame

    msgs = fitted.outputs["keypoints"]
    names = list(msgs[0].names)
    arrays = [cat(msgs, k) for k in ("stamps", "positions", "valid", "confidence", "flags")]
    feed = [keypoint_frame(names, *(a[i:i + 1] for a in arrays), msgs[0].scale, msgs[0].source, msgs[0].character)
            for i in range(len(arrays[0]))]
    live = edge("ik", {"keypoints": feed}, live=True).outputs["body"]
    assert len(live) == len(feed)
    offline = edge("ik", {"keypoints": msgs}, plant=False)     # live plants no feet (a hold needs the frames after it)
    ok = cat(offline.outputs["body"], "valid")
    np.testing.assert_array_equal(cat(live, "valid"), ok)
    np.testing.assert_allclose(cat(live, "rotations")[ok], cat(offline.outputs["body"], "rotations")[ok], atol=1e-6)


def test_live_length_stage_one_frame_a_message_keeps_hips_on_the_facing(scaled):
    """graphs/live_pose.yaml's length stage fed the scaled demo one frame per message (as live): each
    frame judged as the whole take is with facing_widths (check_bone_lengths by the facing, crossed hips
    rejected), so hips off their width but on the facing keep their pose."""
    from bus.harness import feed_edge
    from motion.body.lengths import (HIP_FACING_DEG, bone_lengths_of_body, check_bone_lengths, clamp_tolerance,
                                       widths_against_facing)
    from msgs import KeypointFrame
    from nodes.common import full_body_of, parse_body
    from tests.conftest import ROOT as _ROOT

    src = scaled.outputs["keypoints"]
    names = list(src[0].names)
    frames = [KeypointFrame(stamp=float(m.stamps[i]), names=names, stamps=m.stamps[i:i + 1],
                            positions=m.positions[i:i + 1], valid=m.valid[i:i + 1], confidence=m.confidence[i:i + 1],
                            flags=m.flags[i:i + 1], scale=m.scale, source=m.source, character=m.character)
              for m in src for i in range(len(m.stamps))]
    run = feed_edge(_ROOT / "graphs" / "live_pose.yaml", "lengths", {"keypoints": frames}, timeout_s=180)
    assert run.returncode == 0, run.log[-4000:]
    out = run.outputs["keypoints"]
    assert len(out) == len(frames) and all(len(m.stamps) == 1 for m in out)
    body = parse_body(src[0].character)
    bones, tol = bone_lengths_of_body(full_body_of(body)), clamp_tolerance(body["noise_m"], 3.0, 0.005, 0.03)
    pos, valid = cat(src, "positions"), cat(src, "valid")
    hips = [names.index("LeftHip"), names.index("RightHip")]
    by_length, _ = check_bone_lengths(pos, valid, names, bones, 0.25, tol)
    by_facing, _ = check_bone_lengths(pos, valid, names, bones, 0.25, tol, HIP_FACING_DEG)
    kept = by_length[:, hips].any(1) & ~by_facing[:, hips].any(1) & ~widths_against_facing(pos, valid, names)[:, hips].any(1)
    assert kept.any(), "the demo has no hips off their width but on the facing to judge"   # 2 frames
    got = cat(out, "valid")
    assert got[kept][:, hips].all()
    np.testing.assert_array_equal(got[:, hips], valid[:, hips] & ~by_facing[:, hips]
                                  & ~widths_against_facing(pos, valid & ~by_facing, names)[:, hips])
