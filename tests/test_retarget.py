"""Retargeting onto a character of other proportions (motion.body.retarget), and the scaler node's modes."""
from __future__ import annotations

import numpy as np
import pytest

from bus.harness import feed_edge
from motion.body.actor import estimate_actor
from motion.body.model import Character, forward_kinematics, limb_bases
from motion.body.lengths import limb_reach_ratio
from motion.body.retarget import RetargetError, retarget_positions
from nodes.common import DEFAULT_CHARACTER, load_character, parse_body
from tests.conftest import ROOT
from tests.conftest import clip_tracks
from tests.test_pipeline_edges import cat, frames

ACTOR = Character(head_height=1.45, shoulder_half_width=0.12, shoulder_drop=0.12, hip_half_width=0.085,
                  hip_drop=0.58, upper_arm=0.28, forearm=0.24, thigh=0.37, shin=0.45)
HERO = Character(head_height=1.9, shoulder_half_width=0.25, shoulder_drop=0.2, hip_half_width=0.12,
                 hip_drop=0.7, upper_arm=0.4, forearm=0.3, thigh=0.55, shin=0.5)   # long legs, long arms


def _poses(n=300, seed=0, actor=ACTOR):
    rng = np.random.default_rng(seed)
    joints = np.zeros((n, 15))
    joints[:, 0:3] = rng.normal([0, 1.4, 0], [1.0, 0.05, 1.0], (n, 3))
    joints[:, 3:] = rng.uniform(-180, 180, (n, 12))
    return forward_kinematics(joints, actor)


def test_reach_fraction_and_direction_from_the_base_are_kept_on_the_character():
    pos = _poses()
    out, s = retarget_positions(pos, ACTOR, HERO)
    assert s == pytest.approx(1.9 / 1.45)
    np.testing.assert_allclose(out[:, 0], pos[:, 0] * s)
    np.testing.assert_allclose(limb_reach_ratio(out, HERO), limb_reach_ratio(pos, ACTOR), atol=1e-12)
    va = pos[:, 1:] - limb_bases(pos[:, 0], ACTOR)
    vc = out[:, 1:] - limb_bases(out[:, 0], HERO)
    np.testing.assert_allclose(vc / np.linalg.norm(vc, axis=-1, keepdims=True),
                               va / np.linalg.norm(va, axis=-1, keepdims=True), atol=1e-12)
    # the seed's scaling instead: out of reach wherever the proportions differ
    seed, _ = retarget_positions(pos, ACTOR, HERO, "head_height")
    np.testing.assert_allclose(seed, pos * s)
    assert np.abs(limb_reach_ratio(seed, HERO) - limb_reach_ratio(pos, ACTOR)).max() > 0.05


def test_the_actor_onto_itself_is_the_identity_and_nan_stays_nan():
    pos = _poses(n=20)
    pos[3, 2] = np.nan
    out, s = retarget_positions(pos, ACTOR, ACTOR)
    assert s == 1.0
    np.testing.assert_allclose(out, pos, atol=1e-12)
    assert np.isnan(out[3, 2]).all() and np.isfinite(out[3, [0, 1, 3, 4]]).all()


def test_retarget_bad_input_is_named():
    with pytest.raises(RetargetError, match="positions"):
        retarget_positions(np.zeros((3, 4, 3)), ACTOR, HERO)
    with pytest.raises(RetargetError, match="mode"):
        retarget_positions(np.zeros((3, 5, 3)), ACTOR, HERO, "bones")
    with pytest.raises(RetargetError, match="character"):
        retarget_positions(np.zeros((3, 5, 3)), ACTOR, {"thigh": 1})


def _feed(clip, block=60):
    return frames(clip.times, clip.positions, np.ones((len(clip.times), 5), bool), block=block)


def test_scaler_retargets_a_real_clip_onto_a_named_character_limb_by_limb(mocap_clips, tmp_path):
    tracks = clip_tracks(mocap_clips[0])
    hero = tmp_path / "hero.yaml"
    hero.write_text("\n".join(f"{k}: {v}" for k, v in HERO.to_dict().items()))
    graph = ROOT / "graphs" / "positions.yaml"
    run = feed_edge(graph, "scaler", {"effectors": _feed(tracks)}, params={"character": str(hero)})
    assert run.returncode == 0, run.log
    out = run.outputs["effectors"]
    body = parse_body(out[0].character)
    actor = estimate_actor(tracks.times, tracks.positions, np.ones((tracks.n_frames, 5), bool)).character
    assert body["retarget"] == "limbs" and body["character"] == HERO and body["actor"] == actor
    expected, s = retarget_positions(tracks.positions, actor, HERO)
    np.testing.assert_allclose(cat(out, "positions"), expected, atol=1e-12)
    assert {m.scale for m in out} == {s}
    # an actor file from an earlier take: no estimate, the same body
    actor_file = tmp_path / "actor.yaml"
    actor_file.write_text("\n".join(f"{k}: {v!r}" for k, v in actor.to_dict().items()))
    run = feed_edge(graph, "scaler", {"effectors": _feed(tracks)}, params={"character": str(hero),
                                                                           "actor": str(actor_file), "live": True})
    assert run.returncode == 0, run.log
    assert len(run.outputs["effectors"]) == tracks.n_frames          # live: one frame a message, no warm-up
    assert "actor:" not in run.log                                     # nothing estimated
    np.testing.assert_allclose(cat(run.outputs["effectors"], "positions"), expected, atol=1e-12)


def test_a_bad_character_or_actor_file_names_the_file_and_the_field(tmp_path):
    graph = ROOT / "graphs" / "positions.yaml"
    data = load_character(DEFAULT_CHARACTER).to_dict()
    bad = tmp_path / "negative.yaml"
    bad.write_text("\n".join(f"{k}: {-v if k == 'forearm' else v}" for k, v in data.items()))
    for param in ("character", "actor"):
        run = feed_edge(graph, "scaler", {"effectors": []}, params={param: str(bad)})
        assert run.returncode == 1 and str(bad) in run.log and "field 'forearm' must be a positive" in run.log, run.log
    missing = tmp_path / "missing.yaml"
    missing.write_text("\n".join(f"{k}: {v}" for k, v in data.items() if k != "hip_drop"))
    for node in ("lengths", "ik", "sink"):
        run = feed_edge(graph, node, {}, params={"character": str(missing)})
        assert run.returncode == 1 and str(missing) in run.log and "missing character field(s) ['hip_drop']" in run.log


def test_a_frame_without_its_head_keeps_its_hands_and_feet_by_the_seeds_scaling():
    pos = _poses(n=10)
    pos[4, 0] = np.nan
    out, s = retarget_positions(pos, ACTOR, HERO)
    np.testing.assert_allclose(out[4, 1:], pos[4, 1:] * s)
    assert np.isnan(out[4, 0]).all() and np.isfinite(out[[3, 5]]).all()


def test_pose_mode_puts_the_actors_joint_angles_on_the_character():
    from motion.body.ik import pose_angle_difference, solve_ik

    pos = _poses(n=200, seed=3)
    out, s = retarget_positions(pos, ACTOR, HERO, "pose")
    valid = np.ones((200, 5), bool)
    a = solve_ik(pos, valid, ACTOR).joints
    c = solve_ik(out, valid, HERO).joints
    np.testing.assert_allclose(c[:, 0:3], a[:, 0:3] * s, atol=1e-12)
    assert np.nanmax(np.abs(pose_angle_difference(c, a))) < 1e-6
    # beyond the actor's reach: beyond the character's by the same fraction
    far = pos.copy()
    base = limb_bases(far[:, 0], ACTOR)[:, 3]
    far[:, 4] = base + (far[:, 4] - base) / np.linalg.norm(far[:, 4] - base, axis=1, keepdims=True) * 1.1 * 0.82
    out, _ = retarget_positions(far, ACTOR, HERO, "pose")
    np.testing.assert_allclose(limb_reach_ratio(out, HERO)[:, 3], 1.1, atol=1e-9)
