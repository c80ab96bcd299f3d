"""The VMC protocol out (motion.formats.vmc, nodes/vmc_sender.py), received by a real OSC server.

A python-osc ThreadingOSCUDPServer on 127.0.0.1 (an ephemeral port: tools.vmc_listen.VmcReceiver) receives what the node sends
and rebuilds the pose as an app would: world joint positions by FK from the received local
rotations and positions, the local rotations back in our frame. They must be the graph's own pose
(csv_sink's joints.csv of the same run, its bone lengths from summary.json) within 1 mm and 0.5°.
The graph: graphs/play_vmc.yaml on the Xia walk (../shared/data/mocap; skips without it); the node
alone: graphs/live_pose.yaml's `vmc`, fed that run's poses one frame a message, as live.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from motion.body.full import HUMANOID_JOINTS, FullBody, full_body_fk, rotation_difference_deg
from motion.formats import vmc
from tests.conftest import ROOT
from tools.vmc_listen import VmcReceiver as Receiver

CLIP = "xia_neutral_walk_01.bvh"


def read_pose(out_dir):
    """csv_sink's full-body joints.csv and its bone lengths: times, root (N, 3), rotations (N, J, 3), body."""
    from motion.formats.tables import parse_table
    from nodes.csv_sink import body_pose_columns

    table = parse_table((out_dir / "joints.csv").read_text(), body_pose_columns(), str(out_dir / "joints.csv"))
    summary = json.loads((out_dir / "summary.json").read_text())
    body = FullBody.from_dict(summary["full_body"])
    return table.times, table.values[:, :3], table.values[:, 3:].reshape(len(table.times), -1, 3), body


def assert_same_pose(frames, times, root, rotations, body):
    """The received frames are the pose: the same times, the joints within 1 mm, rotations within 0.5°."""
    got_t = np.array([f.time_s for f in frames])
    np.testing.assert_allclose(got_t, times, atol=1e-5)   # /VMC/Ext/T: float32 seconds
    world = np.stack([vmc.vmc_world_positions(f) for f in frames])
    expected = full_body_fk(root, rotations, body)
    err_mm = np.linalg.norm(world - expected, axis=-1) * 1000
    assert err_mm.max() < 1.0, err_mm.max()
    got_root, got_rot, offsets = vmc.pose_from_vmc(frames)
    assert np.abs(got_root - root).max() < 1e-3
    err_deg = rotation_difference_deg(got_rot, rotations)
    assert err_deg.max() < 0.5, err_deg.max()
    rest = body.rest_offsets()
    np.testing.assert_allclose(offsets[:, 1:], np.broadcast_to([rest[j] for j in HUMANOID_JOINTS[1:]],
                                                               offsets[:, 1:].shape), atol=1e-6)
    return err_mm, err_deg


# ---- the pure mapping ----------------------------------------------------------------------------

def test_the_bones_are_unitys_humanoid_names_and_the_frame_is_unitys():
    from scipy.spatial.transform import Rotation

    assert set(vmc.UNITY_BONES) == set(HUMANOID_JOINTS)
    assert vmc.BONE_NAMES[:9] == ("Hips", "Spine", "Chest", "Neck", "Head", "LeftShoulder", "LeftUpperArm",
                                  "LeftLowerArm", "LeftHand")
    assert {"LeftUpperLeg", "LeftLowerLeg", "LeftFoot", "RightUpperArm", "RightLowerLeg"} <= set(vmc.BONE_NAMES)
    body = FullBody()
    rest = vmc.vmc_pose([[0.3, 0.95, -0.2]], np.zeros((1, len(HUMANOID_JOINTS), 3)), body)
    bones = dict(zip(vmc.BONE_NAMES, rest.bone_position[0]))
    # A Unity humanoid faces +Z with its left at -X: the left arm and hip are at -X, the right at +X.
    assert bones["LeftUpperArm"][0] < 0 < bones["RightUpperArm"][0]
    assert bones["LeftUpperLeg"][0] < 0 < bones["RightUpperLeg"][0]
    np.testing.assert_allclose(rest.bone_rotation[0], np.tile([0, 0, 0, 1.0], (len(HUMANOID_JOINTS), 1)))
    # The root on the floor under the hips (mirrored), the hips' height above it.
    np.testing.assert_allclose(rest.root_position[0], [-0.3, 0.0, -0.2])
    np.testing.assert_allclose(bones["Hips"], [0.0, 0.95, 0.0])
    # Turned 90° about +Y in our frame the body faces +X, its left: in Unity, its left is -X.
    turn = np.zeros((1, len(HUMANOID_JOINTS), 3))
    turn[0, 0, 2] = 90.0
    q = vmc.vmc_pose([[0, 1, 0]], turn, body).bone_rotation[0, 0]
    np.testing.assert_allclose(Rotation.from_quat(q).apply([0, 0, 1]), [-1, 0, 0], atol=1e-12)
    # The left forearm bent (elbow flexion towards +Z): its hand goes forward in Unity too.
    bend = np.zeros((1, len(HUMANOID_JOINTS), 3))
    bend[0, HUMANOID_JOINTS.index("LeftForeArm"), 2] = -90.0
    frame = vmc.read_frame(vmc.frame_messages(vmc.vmc_pose([[0, 1, 0]], bend, body), 0, 0.0))
    hand, elbow = (vmc.vmc_world_positions(frame)[HUMANOID_JOINTS.index(j)] for j in ("LeftHand", "LeftForeArm"))
    expected = full_body_fk([[0, 1, 0]], bend, body)[0]
    np.testing.assert_allclose(vmc.vmc_world_positions(frame), expected, atol=1e-12)
    assert hand[2] - elbow[2] > 0.2   # forward, in our frame as the FK says


def test_random_poses_go_there_and_back_through_float32():
    rng = np.random.default_rng(7)
    n, body = 200, FullBody().scaled(1.1)
    rot = rng.uniform(-180, 180, (n, len(HUMANOID_JOINTS), 3))
    rot[..., 1] = rng.uniform(-89, 89, rot[..., 1].shape)
    root = rng.normal(0, 1, (n, 3)) + [0, 1, 0]
    pose = vmc.vmc_pose(root, rot, body)
    # what OSC carries: 32-bit floats
    frames = [vmc.read_frame([(a, tuple(float(np.float32(v)) if isinstance(v, float) else v for v in args))
                              for a, args in vmc.frame_messages(pose, i, i / 30)]) for i in range(n)]
    err_mm, err_deg = assert_same_pose(frames, np.arange(n) / 30, root, rot, body)
    assert err_mm.max() < 0.01 and err_deg.max() < 0.01


def test_bad_poses_and_bad_messages_name_what_is_wrong():
    body = FullBody()
    rot = np.zeros((2, len(HUMANOID_JOINTS), 3))
    with pytest.raises(vmc.VmcError, match=r"frame 1: the root position .* is not finite"):
        vmc.vmc_pose([[0, 1, 0], [np.nan, 1, 0]], rot, body)
    with pytest.raises(vmc.VmcError, match="rotations must be"):
        vmc.vmc_pose([[0, 1, 0]], np.zeros((1, 5, 3)), body)
    rot[0, HUMANOID_JOINTS.index("LeftHand"), 1] = np.nan
    msgs = vmc.frame_messages(vmc.vmc_pose([[0, 1, 0]] * 2, rot, body), 0, 0.5)
    assert [a for a, _ in msgs] == ([vmc.ROOT_ADDRESS] + [vmc.BONE_ADDRESS] * (len(HUMANOID_JOINTS) - 1)
                                    + [vmc.OK_ADDRESS, vmc.TIME_ADDRESS])
    assert "LeftHand" not in [args[0] for a, args in msgs if a == vmc.BONE_ADDRESS]
    with pytest.raises(vmc.VmcError, match=r"/VMC/Ext/Bone/Pos 'Head': arguments 2-8 must be floats"):
        vmc.read_frame([(vmc.BONE_ADDRESS, ("Head", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1)), (vmc.TIME_ADDRESS, (0.0,))])
    with pytest.raises(vmc.VmcError, match="has 3 argument"):
        vmc.read_frame([(vmc.ROOT_ADDRESS, ("root", 0.0, 1.0))])
    with pytest.raises(vmc.VmcError, match="no /VMC/Ext/T"):
        vmc.read_frame([(vmc.OK_ADDRESS, (1,))])
    # unknown addresses and extra arguments are ignored (the protocol's rule)
    f = vmc.read_frame([("/VMC/Ext/Blend/Val", ("A", 1.0)), (vmc.TIME_ADDRESS, (2.0, 7))])
    assert f.time_s == 2.0 and f.bones == {}


# ---- the graph and the node ----------------------------------------------------------------------

@pytest.fixture(scope="module")
def played(shared_data, tmp_path_factory):
    """graphs/play_vmc.yaml on the Xia walk, into a receiver: the frames it got and the run's pose."""
    work = tmp_path_factory.mktemp("play_vmc")
    out = work / "out"
    with Receiver() as rx:
        res = subprocess.run(
            [sys.executable, "launch.py", "graphs/play_vmc.yaml", "--no-progress",
             "--set", f"source.path={shared_data / 'mocap' / CLIP}", "--set", f"sink.dir={out}",
             "--set", f"vmc.port={rx.port}", "--set", "vmc.speed=2"],
            cwd=ROOT, capture_output=True, text=True, timeout=600, env={**os.environ, "MOCAP_HOME": str(work)})
        assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
        times, root, rotations, body = read_pose(out)
        frames = rx.wait_for(len(times))
    return {"frames": frames, "rx": rx, "times": times, "root": root, "rotations": rotations, "body": body,
            "log": res.stdout + res.stderr}


def test_a_take_played_into_a_receiver_is_the_graphs_pose(played):
    rx, frames = played["rx"], played["frames"]
    assert not rx.bad, rx.bad[:3]
    n = len(played["times"])
    assert n == 327 and len(frames) == n, (len(frames), n)
    assert f"vmc: {n} frame(s) sent to 127.0.0.1:{rx.port}, 0 skipped, 0 send error(s)" in played["log"]
    # one bundle per frame: root, every bone, OK, T
    assert all(a == [vmc.ROOT_ADDRESS] + [vmc.BONE_ADDRESS] * len(HUMANOID_JOINTS) + [vmc.OK_ADDRESS, vmc.TIME_ADDRESS]
               for a in rx.addresses)
    assert set(frames[0].bones) == set(vmc.BONE_NAMES)
    err_mm, err_deg = assert_same_pose(frames, played["times"], played["root"], played["rotations"], played["body"])
    # the body moves: a walk, not a held pose
    hips = np.array([vmc.vmc_world_positions(f)[0] for f in frames])
    assert np.ptp(hips[:, [0, 2]], axis=0).max() > 1.0


def test_the_live_node_sends_each_pose_and_survives_bad_input(played):
    from bus.harness import feed_edge
    from msgs.codec import topic_frame
    from nodes.ik_solver import body_pose_frame, full_body_text

    times, root, rot, body = (played[k] for k in ("times", "root", "rotations", "body"))
    n = 60
    valid = np.ones((1, len(HUMANOID_JOINTS)), bool)
    flags = np.zeros((1, len(HUMANOID_JOINTS)), np.uint8)
    good = [body_pose_frame(times[i:i + 1], root[i:i + 1], rot[i:i + 1], valid, flags, full_body_text(body))
            for i in range(n)]
    wrong_joints = body_pose_frame(times[30:31], root[30:31], rot[30:31], valid, flags, full_body_text(body))
    wrong_joints.joints = list(HUMANOID_JOINTS[::-1])
    bad_body = body_pose_frame(times[30:31], root[30:31], rot[30:31], valid, flags, "{not json")
    half = root[30:32].copy()
    half[0] = np.nan      # frame 30 without its root: skipped; frame 31 of the same message goes out
    two = body_pose_frame(times[30:32], half, rot[30:32], np.ones((2, 19), bool), np.zeros((2, 19), np.uint8),
                          full_body_text(body))
    garbage = [topic_frame("limits/body"), b"not a message", b"\x00\x01"]
    with Receiver() as rx:
        run = feed_edge(ROOT / "graphs" / "live_pose.yaml", "vmc",
                        [("body", m) for m in good[:30]] + [("body", wrong_joints), ("body", bad_body), ("body", two)]
                        + [("body", m) for m in good[32:]],
                        params={"port": rx.port}, raw_feed=[("body", garbage)], timeout_s=120)
        assert run.returncode == 0, run.log[-3000:]
        frames = rx.wait_for(n - 1)
    st = run.input_stats("body")
    assert st["malformed"] == 1 and st["received"] == n - 2 + 3, st
    assert run.stats["errors"] == 2, run.stats
    assert "topic limits/body seq 31: JSONDecodeError" in run.log, run.log[-3000:]
    assert "joints ['RightFoot'" in run.log and "are not the humanoid skeleton's" in run.log
    assert f"1 frame(s) without a root position skipped (first at {times[30]:.3f} s)" in run.log
    assert "malformed message #1 on input body" in run.log
    assert f"vmc: {n - 1} frame(s) sent to 127.0.0.1:{rx.port}, 1 skipped, 0 send error(s)" in run.log
    # every good pose arrived whole, frame 31 of the half-good message too
    assert len(frames) == n - 1 and not rx.bad
    kept = [i for i in range(n) if i != 30]
    assert_same_pose(frames, times[kept], root[kept], rot[kept], body)


def test_no_receiver_costs_nothing(played, tmp_path):
    """UDP: with nobody on the port every pose is still sent, nothing fails or waits."""
    import socket

    from bus.harness import feed_edge
    from nodes.ik_solver import body_pose_frame, full_body_text

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()   # a port nobody listens on
    times, root, rot, body = (played[k] for k in ("times", "root", "rotations", "body"))
    msg = body_pose_frame(times, root, rot, np.ones(rot.shape[:2], bool), np.zeros(rot.shape[:2], np.uint8),
                          full_body_text(body))
    run = feed_edge(ROOT / "graphs" / "live_pose.yaml", "vmc", {"body": [msg]}, params={"port": port})
    assert run.returncode == 0, run.log[-3000:]
    assert f"vmc: {len(times)} frame(s) sent to 127.0.0.1:{port}, 0 skipped, 0 send error(s)" in run.log


def test_bad_parameters_fail_setup_with_the_parameter_named():
    from bus.harness import feed_edge

    run = feed_edge(ROOT / "graphs" / "live_pose.yaml", "vmc", {"body": []}, params={"port": 70000})
    assert run.returncode == 1 and "parameter port must be 1..65535, got 70000" in run.log, run.log[-2000:]
    run = feed_edge(ROOT / "graphs" / "live_pose.yaml", "vmc", {"body": []}, params={"host": "no-such-host.invalid"})
    assert run.returncode == 1 and "parameter host 'no-such-host.invalid'" in run.log, run.log[-2000:]


# ---- latency: the capture's clock and the meter ------------------------------------------------

class _Node:
    """What LiveMeter asks of its node: the capture clock and a log."""

    def __init__(self, clock):
        import logging

        self.clock, self.log = clock, logging.getLogger("live-test")

    def capture_clock(self):
        return self.clock


def test_the_live_meter_measures_the_steady_stream_from_the_captures_clock(monkeypatch, caplog):
    import logging

    from nodes.common import LiveMeter

    now = [0.0]
    monkeypatch.setattr(time, "monotonic", lambda: now[0])
    node = _Node({"origin": 100.0, "speed": 1.0, "frame_period_s": 1 / 30, "first_stamp": 0.0})
    meter = LiveMeter(node)
    # a warm-up held frames 0-14 back: they come out together at 100.6 s (not the steady stream)
    now[0] = 100.6
    meter.observe(np.arange(15) / 30)
    # then frame k (k >= 15) 80 ms after its grab, every third frame from 30 on lost
    kept = [k for k in range(15, 90) if k < 30 or k % 3]
    with caplog.at_level(logging.INFO, logger="live-test"):
        for k in kept:
            now[0] = 100.0 + k / 30 + 0.080 + (0.040 if k % 10 == 0 else 0.0)
            meter.observe([k / 30])
    s = meter.summary()
    assert s["poses"] == 15 + len(kept) and s["dropped"] == 90 - s["poses"] == 20
    assert s["steady_poses"] == len([k for k in kept if 100.0 + k / 30 >= 100.6])
    assert s["latency_ms_p50"] == pytest.approx(80.0, abs=1e-6)
    assert s["latency_ms_p95"] == pytest.approx(120.0, abs=1e-6)
    assert s["first_pose_s"] == pytest.approx(0.6)
    steady = [k for k in kept if 100.0 + k / 30 >= 100.6]
    span = (steady[-1] - steady[0]) / 30 + (0.04 if steady[-1] % 10 == 0 else 0) - (0.04 if steady[0] % 10 == 0 else 0)
    assert s["rate_hz"] == pytest.approx((len(steady) - 1) / span, abs=0.01)
    assert "live: " in caplog.text and "glass-to-pose p50 80 ms" in caplog.text
    # no capture clock (offline, another machine): nothing measured
    offline = LiveMeter(_Node(None))
    offline.observe([0.0, 0.1])
    assert offline.summary() is None


def test_a_node_shares_and_reads_the_capture_clock(tmp_path):
    from bus.node import CLOCK_FILE, Node

    spec = {"id": "capture", "gone_dir": str(tmp_path)}
    src, reader = Node(spec), Node({"id": "vmc", "gone_dir": str(tmp_path)})
    assert reader.capture_clock() is None
    src.share_clock(None, 1.0, 1 / 30)      # played flat out: no clock
    src.share_clock(12.5, 0.0, 1 / 30)
    assert not (tmp_path / CLOCK_FILE).exists()
    src.share_clock(12.5, 2.0, 1 / 30, first_stamp=0.25)
    reader._clock_checked = -1e9            # looked for again at most every CLOCK_RECHECK_S
    assert reader.capture_clock() == {"node": "capture", "origin": 12.5, "speed": 2.0,
                                      "frame_period_s": pytest.approx(1 / 30), "first_stamp": 0.25}


def test_the_live_graph_sends_the_render_walk_played_as_cameras_and_measures_its_latency(shared_data, tmp_path):
    """graphs/live_pose.yaml with the render walk's cam1 and cam2 (640x480, 30 fps) played as
    cameras (capture.speed=1; csv_sink in the renderer's place; the detectors take every frame, so
    that what comes through is not the loaded machine's speed): every pose vmc sends arrives whole
    and is the sink's pose of that frame; the run measures itself (summary.json's live, vmc's log)."""
    from bench.live import run_live

    walk = shared_data / "render" / "walk"
    with Receiver() as rx:
        code, log, out = run_live(tmp_path, walk / "videos" / "cam1.mp4", walk / "videos" / "cam2.mp4",
                                  walk / "calib.yaml", ("cam1", "cam2"), rx.port, detectors_reliable=True)
        # 0, or 3: a degraded take (a limb too seldom seen)
        assert code in (0, 3), log[-4000:]
        sent = int(log.split("[vmc] INFO vmc: ")[1].split(" frame(s) sent")[0])
        frames = rx.wait_for(sent)
    assert sent > 0 and len(frames) == sent and not rx.bad, (sent, len(frames), rx.bad[:3])
    times, root, rotations, body = read_pose(out)
    # vmc takes the newest poses (latest): each one it sent is the sink's pose of that frame
    rows = [int(np.argmin(np.abs(times - f.time_s))) for f in frames]
    assert_same_pose(frames, times[rows], root[rows], rotations[rows], body)
    live = json.loads((out / "summary.json").read_text())["live"]
    assert live["poses"] == len(times) and live["dropped"] >= 0 and live["first_pose_s"] > 0, live
    # 120 frames played: up to the last pose, each became a pose or is counted as dropped
    assert live["poses"] + live["dropped"] <= 120, live
    if live["steady_poses"]:
        assert 0 < live["latency_ms_p50"] <= live["latency_ms_p95"], live
    assert '[vmc] INFO live: {"rate_hz"' in log
