"""Per-edge integration tests of the positions path, on real mocap data.

Each test runs one node of graphs/positions.yaml alone in a real process (bus.harness.feed_edge:
`python -m bus.run`, the real transport), feeds it what its upstream node really sends (the
upstream's own output, from the previous edge, when that is cheap) and checks its output against
the motion.* function the node is meant to be a thin wrapper of, and against the truth of the
clip where there is one. Clip: CMU 16_36 (a run, the shortest clip), corrupted with a fixed seed.
"""
from __future__ import annotations

import numpy as np
import pytest
import yaml

from bus.harness import feed_edge
from motion.body.model import forward_kinematics
from motion.formats.bvh import clip_effector_tracks, parse_bvh
from motion.body.ik import solve_ik
from motion.curves.outliers import detect_outliers
from motion.body.scaling import estimate_actor_head_height
from motion.curves.splines import fit_positions
from msgs import Flag
from nodes.common import effector_frame, joint_frame, parse_body
from motion.body.limits import limit_and_refit
from tests.conftest import ROOT, noisy_clip

GRAPH = ROOT / "graphs" / "positions.yaml"


def cat(msgs, name):
    return np.concatenate([np.asarray(getattr(m, name)) for m in msgs])


def frames(t, pos, valid, flags=None, block=40, scale=float("nan")):
    out = []
    for a in range(0, len(t), block):
        sl = slice(a, a + block)
        out.append(effector_frame(t[sl], pos[sl], valid[sl], flags=None if flags is None else flags[sl], scale=scale))
    return out


@pytest.fixture(scope="module")
def clip(mocap_clips, tmp_path_factory):
    path = next(p for p in mocap_clips if p.stem == "16_36")
    out = noisy_clip(path, 1003, tmp_path_factory.mktemp("edges"))
    # node parameters travel as JSON: paths as strings
    return {**out, "csv": str(out["csv"]), "character_path": str(out["character_path"])}


@pytest.fixture(scope="module")
def source_out(clip):
    run = feed_edge(GRAPH, "source", {}, params={"path": clip["csv"], "block": 50})
    assert run.returncode == 0, run.log
    return run.outputs["effectors"]


@pytest.fixture(scope="module")
def outliers_out(clip, source_out):
    run = feed_edge(GRAPH, "outliers", {"effectors": source_out})
    assert run.returncode == 0, run.log
    return run.outputs["effectors"]


def test_source_publishes_the_csv_in_blocks(clip, source_out):
    t = clip["tracks"].times
    assert [len(m.stamps) for m in source_out] == [min(50, len(t) - a) for a in range(0, len(t), 50)]
    np.testing.assert_array_equal(cat(source_out, "stamps"), t)
    np.testing.assert_array_equal(cat(source_out, "valid"), clip["valid"])
    pos = cat(source_out, "positions")
    np.testing.assert_array_equal(pos[clip["valid"]], clip["noisy"][clip["valid"]])
    assert np.isnan(pos[~clip["valid"]]).all()
    assert (cat(source_out, "flags")[~clip["valid"]] == Flag.MISSING).all()


def test_source_to_outlier_filter_finds_the_bursts(clip, source_out, outliers_out):
    t = cat(outliers_out, "stamps")
    np.testing.assert_array_equal(t, clip["tracks"].times)
    flagged = cat(outliers_out, "flags") == Flag.OUTLIER
    # The node is motion.curves.outliers.detect_outliers over the whole clip, nothing else.
    expected = detect_outliers(t, cat(source_out, "positions"), cat(source_out, "valid"))
    np.testing.assert_array_equal(flagged, expected)
    truth, seen = clip["truth"], clip["valid"]
    assert (flagged & truth).sum() >= 0.99 * truth.sum()
    assert (flagged & ~truth).sum() <= 0.01 * (seen & ~truth).sum()
    valid = cat(outliers_out, "valid")
    assert not (valid & flagged).any() and np.isnan(cat(outliers_out, "positions")[flagged]).all()


def test_outlier_filter_to_scaler_scales_by_head_height(clip, outliers_out):
    run = feed_edge(GRAPH, "scaler", {"effectors": outliers_out}, params={"character": clip["character_path"],
                                                                          "retarget": "head_height"})
    assert run.returncode == 0, run.log
    out = run.outputs["effectors"]
    pos_in, valid_in = cat(outliers_out, "positions"), cat(outliers_out, "valid")
    scale = clip["character"].head_height / estimate_actor_head_height(pos_in, valid_in)
    assert {m.scale for m in out} == {scale}
    # the actor's own character: the scale of the noisy clip is within 2 % of 1
    assert abs(scale - 1.0) < 0.02
    np.testing.assert_array_equal(cat(out, "positions")[valid_in], pos_in[valid_in] * scale)
    np.testing.assert_array_equal(cat(out, "flags"), cat(outliers_out, "flags"))
    np.testing.assert_array_equal(cat(out, "stamps"), cat(outliers_out, "stamps"))
    # every message says which body it is on: the named character, the estimated actor, the mode
    body = parse_body(out[0].character)
    assert {m.character for m in out} == {out[0].character} and body["retarget"] == "head_height"
    assert body["character"] == clip["character"] and body["actor"] is not None and body["noise_m"] > 0


def test_scaler_auto_estimates_the_actor_and_leaves_the_positions_alone(clip, outliers_out):
    from motion.body.actor import estimate_actor

    run = feed_edge(GRAPH, "scaler", {"effectors": outliers_out})
    assert run.returncode == 0, run.log
    out = run.outputs["effectors"]
    pos_in, valid_in = cat(outliers_out, "positions"), cat(outliers_out, "valid")
    assert {m.scale for m in out} == {1.0}
    np.testing.assert_array_equal(cat(out, "positions")[valid_in], pos_in[valid_in])
    body = parse_body(out[0].character)
    est = estimate_actor(cat(outliers_out, "stamps"), pos_in, valid_in)
    assert body["character"] == body["actor"] == est.character and body["retarget"] == "auto"
    assert body["noise_m"] == pytest.approx(float(np.max(est.noise_m[1:])))


@pytest.mark.parametrize("live", [False, True])
def test_scaler_heading_auto_turns_a_take_that_faces_elsewhere_back_to_face_plus_z(clip, live):
    """A real clip (facing +Z) turned 70 deg about +Y, as a camera's world would have it: heading
    auto turns it back (offline from the clip, live from the warm-up), and says by how much."""
    from motion.body.model import rotation_about_y

    tracks = clip["tracks"]
    t, pos = tracks.times, tracks.positions
    valid = np.isfinite(pos).all(axis=-1)
    turned = pos @ rotation_about_y(70.0).T
    msgs = frames(t, turned, valid, block=1 if live else 40)
    run = feed_edge(GRAPH, "scaler", {"effectors": msgs}, params={"heading": "auto", "live": live})
    assert run.returncode == 0, run.log
    out = run.outputs["effectors"]
    body = parse_body(out[0].character)
    # the hands' and feet's average left-right direction: within a few degrees of the skeleton's
    # shoulders and hips, which turned the BVH (this run: 4.6 deg apart)
    assert body["heading_deg"] == pytest.approx(-70.0, abs=6.0), body["heading_deg"]
    assert "turned by" in run.log, run.log
    back = cat(out, "positions")
    np.testing.assert_allclose(back[valid], (turned @ rotation_about_y(body["heading_deg"]).T)[valid], atol=1e-9)
    # keep (the default) leaves the world alone
    run = feed_edge(GRAPH, "scaler", {"effectors": frames(t, turned, valid)})
    np.testing.assert_array_equal(cat(run.outputs["effectors"], "positions")[valid], turned[valid])
    assert np.isnan(parse_body(run.outputs["effectors"][0].character)["heading_deg"])


def test_the_live_scaler_streams_on_only_the_fresh_end_of_its_warm_up(caplog):
    """Live with a capture clock, the warm-up's frames grabbed longer ago than WARMUP_STREAM_S are
    not published on when the body is measured mid-stream (a backlog the later stages never caught
    up on), and the log says which; at the take's end, or with no clock (a replay fed flat out), or
    offline, every held frame is."""
    import logging
    import time

    from nodes.scaler import WARMUP_STREAM_S, Scaler

    t = np.arange(90) / 30.0                   # 3 s of warm-up at 30 fps
    node = Scaler({"id": "scaler", "type": "scaler", "params": {"live": True}})
    node.flushing = False
    node._clock = {"origin": time.monotonic() - 3.0, "speed": 1.0}   # frame t grabbed at origin + t
    with caplog.at_level(logging.INFO):
        keep = node._streamed(t)
    assert keep[-1] and keep.sum() == pytest.approx(WARMUP_STREAM_S * 30, abs=2)
    assert not keep[: -int(WARMUP_STREAM_S * 30) - 2].any()
    assert "not streamed on" in caplog.text
    node._clock = {"origin": time.monotonic() - 6.0, "speed": 0.5}   # played at half speed: 6 s of wall time
    assert node._streamed(t).sum() == pytest.approx(WARMUP_STREAM_S * 30 * 0.5, abs=2)
    node.flushing = True                       # the take's end: nothing is live any more
    assert node._streamed(t).all()
    node.flushing, node._clock = False, None
    node._clock_checked = time.monotonic()     # no clock (not looked for again in this test)
    assert node._streamed(t).all()
    offline = Scaler({"id": "scaler", "type": "scaler", "params": {"live": False}})
    offline.flushing = False
    offline._clock = {"origin": time.monotonic() - 3.0, "speed": 1.0}
    assert offline._streamed(t).all()


def test_scaler_to_length_check_rejects_only_what_the_limbs_cannot_reach(clip):
    tracks, ch = clip["tracks"], clip["character"]
    valid = np.ones(tracks.positions.shape[:2], bool)
    msgs = frames(tracks.times, tracks.positions, valid, scale=1.0)
    run = feed_edge(GRAPH, "lengths", {"effectors": msgs}, params={"character": clip["character_path"]})
    assert run.returncode == 0, run.log
    assert not (cat(run.outputs["effectors"], "flags") == Flag.LENGTH).any()   # clean motion, the actor's limbs
    # A character with legs 10 % shorter: the feet that reach further are rejected, exactly as
    # motion.body.lengths says, and nothing else changes.
    short = dict(ch.to_dict(), thigh=0.9 * ch.thigh, shin=0.9 * ch.shin)
    path = clip["work"] / "short_legs.yaml"
    path.write_text(yaml.safe_dump(short))
    run = feed_edge(GRAPH, "lengths", {"effectors": msgs}, params={"character": str(path)})
    out = run.outputs["effectors"]
    from motion.body.model import Character
    from motion.body.lengths import clamp_limb_lengths
    # no jitter measured (no scaler upstream): the node's unknown-noise tolerance, 3 cm
    pulled, clamped, expected = clamp_limb_lengths(tracks.positions, valid, Character(**short), 0.03)
    assert expected[:, 3:].mean() > 0.1 and not expected[:, :3].any() and clamped[:, 3:].any()
    np.testing.assert_array_equal(cat(out, "flags") == Flag.LENGTH, expected)
    np.testing.assert_array_equal(cat(out, "flags") == Flag.CLAMPED, clamped)
    np.testing.assert_array_equal(cat(out, "valid"), ~expected)
    np.testing.assert_allclose(cat(out, "positions")[clamped], pulled[clamped], atol=1e-12)


def test_spline_fitter_to_ik_solver(clip, outliers_out):
    run = feed_edge(GRAPH, "spline", {"effectors": outliers_out})
    assert run.returncode == 0, run.log
    spline_out = run.outputs["effectors"]
    t_in = cat(outliers_out, "stamps")
    fitted, ok = fit_positions(t_in, cat(outliers_out, "positions"), cat(outliers_out, "valid"), t_in)
    np.testing.assert_array_equal(cat(spline_out, "stamps"), t_in)   # rate_hz 0: the input's own times
    np.testing.assert_array_equal(cat(spline_out, "positions")[ok], fitted[ok])
    assert ok.mean() > 0.99   # the dropouts (<= 12 frames) are bridged
    # against the clean clip: the fit is within 15 mm RMS of the truth (noise 5-15 mm, outliers removed)
    err = np.linalg.norm(fitted - clip["tracks"].positions, axis=-1)[ok]
    assert np.sqrt(np.mean(err ** 2)) < 0.015

    run = feed_edge(GRAPH, "ik", {"effectors": spline_out}, params={"character": clip["character_path"]})
    assert run.returncode == 0, run.log
    joints = run.outputs["joints"]
    sol = solve_ik(cat(spline_out, "positions"), cat(spline_out, "valid"), clip["character"])
    np.testing.assert_array_equal(cat(joints, "values"), sol.joints)     # offline: one call, bit-identical
    np.testing.assert_array_equal(cat(joints, "valid"), sol.valid)
    unreachable = (cat(joints, "flags")[:, 3:].reshape(-1, 4, 3) == Flag.UNREACHABLE).all(axis=2)
    np.testing.assert_array_equal(unreachable, sol.unreachable)
    # FK of the angles puts every reachable hand and foot back where the spline put it
    eff = forward_kinematics(sol.joints, clip["character"])
    reach = ok[:, 1:] & ~sol.unreachable
    d = np.linalg.norm(eff[:, 1:] - fitted[:, 1:], axis=-1)[reach]
    assert d.max() < 1e-9

    # live: message by message, θ1 carried across messages: the same angles to rounding
    single = [effector_frame(m.stamps[i:i + 1], m.positions[i:i + 1], m.valid[i:i + 1], scale=m.scale)
              for m in spline_out for i in range(len(m.stamps))]
    run = feed_edge(GRAPH, "ik", {"effectors": single}, params={"character": clip["character_path"], "live": True})
    live = run.outputs["joints"]
    assert len(live) == len(single)
    np.testing.assert_allclose(cat(live, "values"), sol.joints, atol=1e-9, equal_nan=True)


def test_ik_solver_to_limit_filter(clip):
    tracks = clip["tracks"]
    valid = np.ones(tracks.positions.shape[:2], bool)
    sol = solve_ik(tracks.positions, valid, clip["character"])
    flags = np.where(sol.valid, Flag.OK, Flag.MISSING).astype(np.uint8)
    # an elbow bent backwards in 5 frames of the right arm: the limit filter must reject them
    values = sol.joints.copy()
    values[60:65, 8] = -40.0
    msgs = [joint_frame(tracks.times[a:a + 40], values[a:a + 40], sol.valid[a:a + 40], flags[a:a + 40], 1.0)
            for a in range(0, len(values), 40)]
    run = feed_edge(GRAPH, "limits", {"joints": msgs})
    assert run.returncode == 0, run.log
    checked, joints = run.outputs["checked"], run.outputs["joints"]
    ok, rejected, fitted, fit_ok = limit_and_refit(tracks.times, values, sol.valid, "human", 1 / 120, tracks.times)
    assert rejected[60:65, 8].all()
    np.testing.assert_array_equal(cat(checked, "flags") == Flag.JOINT_LIMIT, rejected)
    np.testing.assert_array_equal(cat(checked, "valid"), ok)
    np.testing.assert_array_equal(cat(joints, "values"), fitted)
    np.testing.assert_array_equal(cat(joints, "stamps"), tracks.times)
    # the re-fit fills the rejected frames from their neighbours: close to the true elbow again
    assert np.abs(cat(joints, "values")[60:65, 8] - sol.joints[60:65, 8]).max() < 5.0

    # live: one frame a message, `lag_s` late; the same rejections, the same curves where the
    # angles were kept (the re-fit passes through them) and close ones across the filled gap
    single = [joint_frame(tracks.times[i:i + 1], values[i:i + 1], sol.valid[i:i + 1], flags[i:i + 1], 1.0)
              for i in range(len(values))]
    run = feed_edge(GRAPH, "limits", {"joints": single}, params={"live": True})
    assert run.returncode == 0, run.log
    live_checked, live_joints = run.outputs["checked"], run.outputs["joints"]
    assert len(live_joints) == len(live_checked) == len(values)
    assert all(len(m.stamps) == 1 for m in live_joints)
    np.testing.assert_array_equal(cat(live_checked, "flags"), cat(checked, "flags"))
    np.testing.assert_allclose(cat(live_joints, "values")[ok], fitted[ok], atol=1e-9)
    assert np.abs(cat(live_joints, "values")[60:65, 8] - fitted[60:65, 8]).max() < 0.5


def test_outlier_filter_live_decides_each_frame_once_with_a_lag(clip, source_out):
    single = [effector_frame(m.stamps[i:i + 1], m.positions[i:i + 1], m.valid[i:i + 1])
              for m in source_out for i in range(len(m.stamps))]
    run = feed_edge(GRAPH, "outliers", {"effectors": single}, params={"live": True})
    assert run.returncode == 0, run.log
    out = run.outputs["effectors"]
    assert [len(m.stamps) for m in out] == [1] * len(single)
    np.testing.assert_array_equal(cat(out, "stamps"), clip["tracks"].times)
    flagged = cat(out, "flags") == Flag.OUTLIER
    truth, seen = clip["truth"], clip["valid"]
    assert (flagged & truth).sum() >= 0.97 * truth.sum()
    assert (flagged & ~truth).sum() <= 0.02 * (seen & ~truth).sum()


def test_source_reads_a_bvh_clip_in_the_shared_frame(mocap_clips):
    path = next(p for p in mocap_clips if p.stem == "07_03")
    run = feed_edge(GRAPH, "source", {}, params={"path": str(path), "block": 100})
    assert run.returncode == 0, run.log
    out = run.outputs["effectors"]
    tracks = clip_effector_tracks(parse_bvh(path.read_text(), str(path)), str(path))
    t, pos = cat(out, "stamps"), cat(out, "positions")
    np.testing.assert_array_equal(pos, tracks.positions)     # exactly motion.formats.bvh's tracks
    np.testing.assert_array_equal(t, tracks.times)
    # the Daz clips' 4 glitched leading frames are dropped; the times start at 0 at 120 fps
    header = path.read_text().split("MOTION", 1)[1].split()
    assert len(t) == int(header[header.index("Frames:") + 1]) - 4 and t[0] == 0.0
    assert np.allclose(np.diff(t), 1 / 120, rtol=1e-4)
    # metres, +Y up, floor at 0 under the planted ankle, walking towards +Z with the actor's left on +X
    assert 1.3 < np.median(pos[:, 0, 1]) < 1.7
    planted = np.percentile(np.minimum(pos[:, 3, 1], pos[:, 4, 1]), 5)
    assert 0.06 < planted < 0.09
    assert pos[-1, 0, 2] - pos[0, 0, 2] > 2.0 and abs(pos[-1, 0, 0] - pos[0, 0, 0]) < 0.5
    assert np.mean(pos[:, 1, 0] - pos[:, 2, 0]) > 0.2 and np.mean(pos[:, 3, 0] - pos[:, 4, 0]) > 0.05


def test_limit_filter_to_csv_sink_writes_what_it_receives(clip, tmp_path):
    tracks, ch = clip["tracks"], clip["character"]
    n = tracks.n_frames
    sol = solve_ik(tracks.positions, np.ones((n, 5), bool), ch)
    valid = sol.valid.copy()
    valid[50:53, 3:6] = False                       # a left arm the filter could not fill
    jflags = np.where(valid, Flag.OK, Flag.MISSING).astype(np.uint8)
    jflags[20, 9:12] = Flag.JOINT_LIMIT
    eflags = np.zeros((n, 5), np.uint8)
    eflags[5, 1], eflags[6, 2], eflags[7, 0] = Flag.OUTLIER, Flag.LENGTH, Flag.MISSING
    feed = []
    for a in range(0, n, 60):
        sl = slice(a, a + 60)
        feed.append(("joints", joint_frame(tracks.times[sl], sol.joints[sl], valid[sl], scale=0.97)))
        feed.append(("checked", joint_frame(tracks.times[sl], sol.joints[sl], valid[sl], jflags[sl], 0.97)))
        feed.append(("flags", effector_frame(tracks.times[sl], tracks.positions[sl], eflags[sl] != Flag.MISSING,
                                             flags=eflags[sl], scale=0.97)))
    out = tmp_path / "sink"
    run = feed_edge(GRAPH, "sink", feed, params={"dir": str(out), "character": clip["character_path"]})
    assert run.returncode == 0, run.log
    from motion.formats.tables import parse_joints_csv, parse_positions_csv
    t, joints = parse_joints_csv((out / "joints.csv").read_text())
    np.testing.assert_array_equal(t, tracks.times)
    np.testing.assert_array_equal(joints, np.where(valid, sol.joints, np.nan))
    te, eff, _, _ = parse_positions_csv((out / "effectors.csv").read_text())
    np.testing.assert_array_equal(eff, forward_kinematics(np.where(valid, sol.joints, np.nan), ch))
    assert np.isnan(eff[50:53, 1]).all() and np.isfinite(eff[50:53, 2]).all()
    lines = (out / "flags.csv").read_text().splitlines()
    assert lines[0] == "time,Head,LeftHand,RightHand,LeftFoot,RightFoot" and len(lines) == n + 1
    assert lines[6].split(",")[2] == "outlier" and lines[7].split(",")[3] == "length"
    assert lines[8].split(",")[1] == "missing" and lines[9].split(",")[1:] == ["ok"] * 5
    import json
    s = json.loads((out / "summary.json").read_text())
    contacts = s.pop("contacts")       # each foot's planted frames, as contacts.csv has them (issue #27)
    planted = [[c == "1" for c in r.split(",")[1:]] for r in (out / "contacts.csv").read_text().splitlines()[1:]]
    assert [contacts[f]["planted_frames"] for f in ("LeftFoot", "RightFoot")] == np.sum(planted, axis=0).tolist()
    assert s == {"frames_in": n, "frames_out": n, "scale": 0.97, "missing": 1,
                 "rejected": {"outlier": 1, "length": 1, "joint_limit": 1}, "clamped": 0, "character": ch.to_dict(),
                 "actor": None, "noise_m": None, "retarget": None, "heading_deg": None, "floor": None,
                 "joint_centres": None, "actor_fields": None, "faults": [], "live": None}


def test_a_clip_buffer_joins_its_blocks_and_keeps_them_whole():
    """A live take comes one frame a message: the buffer joins every COMPACT_PARTS blocks into one
    array (no small array, nor the received message it views, kept per frame), the clip unchanged."""
    from nodes.common import ClipBuffer

    rng = np.random.default_rng(5)
    blocks = [rng.normal(size=(1, 19, 3)) for _ in range(1000)]
    received = [np.frombuffer(b.tobytes(), dtype=np.float64).reshape(b.shape) for b in blocks]   # views, as decoded
    buf = ClipBuffer()
    for k, r in enumerate(received):
        buf.add(stamps=np.array([k / 30.0]), rotations=r)
    assert len(buf) == 1000
    assert all(len(p) <= ClipBuffer.COMPACT_PARTS + 1 for p in buf.parts.values())
    np.testing.assert_array_equal(buf.get("rotations"), np.concatenate(blocks))
    np.testing.assert_array_equal(buf.get("stamps"), np.arange(1000) / 30.0)
    assert buf.parts["rotations"][0].base is None or buf.parts["rotations"][0].flags.owndata
